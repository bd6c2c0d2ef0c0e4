"""The NASA-TLX form in a real headless browser (chromium through Selenium, tests/browser.py):
each of the 15 pairs shown once in a random order, weights summing to 15, a half-filled
form refused by the browser and by the server, and a closed tab losing nothing."""

from __future__ import annotations

import urllib.error
import urllib.parse
import urllib.request

import numpy as np
import pytest
from browser import chromium, wait_for

from vlink.userstudy.form import TLXForm
from vlink.userstudy.tlx import PAIRS, SUBSCALES, pair_key, pair_order


@pytest.fixture(scope="module")
def browser():
    yield from chromium()


RATINGS = {
    "mental": 65,
    "physical": 15,
    "temporal": 40,
    "performance": 25,
    "effort": 55,
    "frustration": 80,
}


def _shown_pairs(drv) -> list[tuple[str, str]]:
    return [
        tuple(x)
        for x in drv.execute_script(
            "return [...document.querySelectorAll('fieldset.pair')].map("
            "f => [f.dataset.left, f.dataset.right]);"
        )
    ]


def _click(drv, element_id: str) -> None:
    drv.execute_script(f"document.getElementById('{element_id}').click();")


def _fill_ratings(drv, which=SUBSCALES) -> None:
    for s in which:
        _click(drv, f"rating-{s}-{RATINGS[s]}")


def test_each_pair_once_in_random_order_and_the_weights_sum_to_15(browser):
    orders = []
    for seed in (11, 12):
        order = pair_order(np.random.default_rng(seed))
        got = []
        with TLXForm(order, got.append, "after: without") as form:
            browser.get(form.url)
            shown = _shown_pairs(browser)
            assert shown == order  # the server's random order, sides included
            assert sorted(pair_key(*p) for p in shown) == sorted(pair_key(*p) for p in PAIRS)
            assert len(shown) == 15 and len({pair_key(*p) for p in shown}) == 15
            orders.append(shown)
            _fill_ratings(browser)
            for a, b in shown:  # pick the subscale rated higher, as a participant might
                pick = a if RATINGS[a] >= RATINGS[b] else b
                _click(browser, f"pair-{pair_key(a, b)}-{pick}")
            _click(browser, "submit")
            wait_for(browser, "document.getElementById('done')")
            ans = form.wait(5)
        assert got == [ans] and ans is not None
        assert ans.ratings == RATINGS
        assert sum(ans.weights.values()) == 15
        ranked = sorted(SUBSCALES, key=RATINGS.get, reverse=True)
        assert [ans.weights[s] for s in ranked] == [5, 4, 3, 2, 1, 0]
        assert ans.overall == pytest.approx(
            sum(ans.weights[s] * RATINGS[s] for s in SUBSCALES) / 15
        )
        assert list(ans.order) == order
    assert orders[0] != orders[1] and orders[0] != list(PAIRS)


def test_a_half_filled_form_cannot_be_submitted(browser):
    order = pair_order(np.random.default_rng(3))
    got = []
    with TLXForm(order, got.append) as form:
        browser.get(form.url)
        _fill_ratings(browser, SUBSCALES[:3])
        for a, b in order[:7]:
            _click(browser, f"pair-{pair_key(a, b)}-{a}")
        _click(browser, "submit")
        assert not browser.execute_script("return document.getElementById('tlx').checkValidity()")
        assert browser.execute_script("return document.getElementById('done')") is None
        assert browser.current_url == form.url and not got and form.answer is None
        # the server refuses it as well (a browser that skips the check, a crafted post)
        fields = {f"rating-{s}": RATINGS[s] for s in SUBSCALES[:3]}
        fields.update({f"pair-{pair_key(a, b)}": a for a, b in order})
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(form.url + "submit", urllib.parse.urlencode(fields).encode())
        assert e.value.code == 400 and b"rating performance is not answered" in e.value.read()
        fields.update({f"rating-{s}": RATINGS[s] for s in SUBSCALES})
        fields["rating-effort"] = 105
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(form.url + "submit", urllib.parse.urlencode(fields).encode())
        assert e.value.code == 400 and b"effort=105 is out of range" in e.value.read()
        assert not got
        # a closed tab loses nothing: the same form again, then filled and submitted
        browser.get("about:blank")
        browser.get(form.url)
        assert _shown_pairs(browser) == order
        _fill_ratings(browser)
        for a, b in order:
            _click(browser, f"pair-{pair_key(a, b)}-{b}")
        _click(browser, "submit")
        wait_for(browser, "document.getElementById('done')")
    assert len(got) == 1 and sum(got[0].weights.values()) == 15


def test_vlink_study_tlx_saves_the_persons_answer(browser, tmp_path):
    import json
    import re
    import subprocess
    import sys

    from vlink.userstudy.config import UserStudyConfig
    from vlink.userstudy.store import StudyStore

    cfg = UserStudyConfig(participants=[{"id": "P01", "skill": "skilled"}])
    store = StudyStore.setup(cfg, tmp_path / "S")
    cmd = [sys.executable, "-m", "vlink.cli", "study", "tlx", str(store.folder),
           "--participant", "P01", "--condition", "with", "--port", "0"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        url = re.search(r"open (http://127\.0\.0\.1:\d+/)", line).group(1)
        browser.get(url)
        shown = _shown_pairs(browser)
        _fill_ratings(browser)
        for a, b in shown:
            _click(browser, f"pair-{pair_key(a, b)}-{a}")
        _click(browser, "submit")
        wait_for(browser, "document.getElementById('done')")
        assert proc.wait(30) == 0
    finally:
        proc.kill()
        proc.stdout.close()
    saved = json.loads(store.tlx_path("P01", "with").read_text())
    assert saved["ratings"] == RATINGS and sum(saved["weights"].values()) == 15
    assert [tuple(p) for p in saved["order"]] == shown
    assert store.tlx("P01")["with"].overall == pytest.approx(saved["overall"])


def test_the_form_listens_on_this_machine_only():
    import socket

    form = TLXForm(pair_order(np.random.default_rng(0)), lambda a: None).start()
    try:
        assert form.url.startswith("http://127.0.0.1:")
        with socket.create_connection(("127.0.0.1", form.port), timeout=5):
            pass
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.connect(("10.255.255.255", 1))  # no packet is sent: the route's own address
            ip = s.getsockname()[0]
        except OSError:
            ip = "127.0.0.1"
        finally:
            s.close()
        if ip.startswith("127."):
            pytest.skip("this machine has no other interface to try")
        with pytest.raises(OSError):
            socket.create_connection((ip, form.port), timeout=2).close()
    finally:
        form.close()
