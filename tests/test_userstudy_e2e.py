"""End to end: a 4-participant simulated study through `vlink study` setup, sessions (the
human-operator model in simulation, the TLX from the answer model), analyze and report,
with the report's numbers recomputed here from the raw files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import stats

from vlink.cli import main
from vlink.userstudy.tlx import PAIRS, SUBSCALES

CONFIG = {
    "participants": [
        {"id": "S1", "skill": "skilled"},
        {"id": "N1", "skill": "non-skilled"},
        {"id": "S2", "skill": "skilled"},
        {"id": "N2", "skill": "non-skilled"},
    ],
    "trials": 1,
    "practice_trials": 0,
    "seed": 4,
    "human": {"time_scale": 0.2},
}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("userstudy")
    cfg = root / "study.yaml"
    cfg.write_text(yaml.safe_dump(CONFIG))
    folder = root / "STUDY"
    assert main(["study", "setup", str(cfg), "--out", str(folder)]) == 0
    for p in CONFIG["participants"]:
        assert main(["study", "run", str(folder), "--participant", p["id"]]) == 0
    assert main(["study", "analyze", str(folder)]) == 0
    return folder


def _raw(folder: Path):
    """Per participant: skill, mean time by condition, TLX by condition (raw JSON only)."""
    out = {}
    for p in CONFIG["participants"]:
        d = folder / "participants" / p["id"]
        times, coll = {}, {}
        for f in sorted((d / "trials").glob("*.json")):
            r = json.loads(f.read_text())
            times.setdefault(r["condition"], []).append(r["completion_time_s"])
            coll[r["condition"]] = coll.get(r["condition"], 0) + int(r["collisions"] > 0)
        tlx = {f.stem: json.loads(f.read_text()) for f in (d / "tlx").glob("*.json")}
        out[p["id"]] = {"skill": p["skill"], "times": times, "coll": coll, "tlx": tlx}
    return out


def _by_hand(answer: dict) -> float:
    """Σ w_i r_i / 15 with w_i counted from the 15 raw picks."""
    w = dict.fromkeys(SUBSCALES, 0)
    assert len(answer["choices"]) == 15
    for key, pick in answer["choices"].items():
        assert pick in key.split("|")
        w[pick] += 1
    assert sum(w.values()) == 15
    return sum(w[s] * answer["ratings"][s] for s in SUBSCALES) / 15


def test_every_participant_ran_both_conditions_in_a_counterbalanced_order(study):
    raw = _raw(study)
    orders = []
    for pid, r in raw.items():
        assert set(r["times"]) == {"with", "without"} and set(r["tlx"]) == {"with", "without"}
        assert all(t is not None for ts in r["times"].values() for t in ts)
        orders.append(
            json.loads((study / "participants" / pid / "session.json").read_text())["order"][0]
        )
        for ans in r["tlx"].values():
            assert [tuple(p) for p in ans["order"]] != list(PAIRS)
    assert orders.count("without") == 2 and orders.count("with") == 2
    assert all(r["coll"]["with"] == 0 for r in raw.values())  # the avoidance keeps it off


def test_the_report_matches_the_raw_data(study):
    raw = _raw(study)
    analysis = json.loads((study / "analysis" / "analysis.json").read_text())
    report = (study / "analysis" / "report.md").read_text()
    res = analysis["result"]
    ids = list(raw)
    tw = [float(np.mean(raw[p]["times"]["without"])) for p in ids]
    tt = [float(np.mean(raw[p]["times"]["with"])) for p in ids]
    ch = res["change"]["time"]
    assert ch["mean_without"] == pytest.approx(np.mean(tw))
    assert ch["relative_change"] == pytest.approx(np.mean(tt) / np.mean(tw) - 1)
    assert ch["t_p"] == pytest.approx(stats.ttest_rel(tw, tt).pvalue)
    assert ch["wilcoxon_p"] == pytest.approx(stats.wilcoxon(tw, tt).pvalue)
    assert f"**{100 * (np.mean(tt) / np.mean(tw) - 1):+.2f} %**" in report
    ow = [_by_hand(raw[p]["tlx"]["without"]) for p in ids]
    ot = [_by_hand(raw[p]["tlx"]["with"]) for p in ids]
    for c, o in (("without", ow), ("with", ot)):
        assert res["tlx"][c]["overall"]["all"]["mean"] == pytest.approx(np.mean(o))
    t = res["change"]["tlx_overall"]
    assert t["relative_change"] == pytest.approx(np.mean(ot) / np.mean(ow) - 1)
    assert t["t_p"] == pytest.approx(stats.ttest_rel(ow, ot).pvalue)
    assert t["wilcoxon_p"] == pytest.approx(stats.wilcoxon(ow, ot).pvalue)
    assert f"**{100 * (np.mean(ot) / np.mean(ow) - 1):+.2f} %**" in report
    for s in SUBSCALES:  # per subscale and skill group, raw ratings
        for g in ("skilled", "non-skilled"):
            m = np.mean([raw[p]["tlx"]["with"]["ratings"][s] for p in ids if raw[p]["skill"] == g])
            assert res["tlx"]["with"]["subscales"][s][g]["mean"] == pytest.approx(m)
    for row in res["collisions"]:
        want = sum(
            raw[p]["coll"][row["condition"]]
            for p in ids
            if row["group"] in ("all", raw[p]["skill"])
        )
        assert row["collided"] == want
        assert row["reached"] == sum(
            t is not None
            for p in ids
            if row["group"] in ("all", raw[p]["skill"])
            for t in raw[p]["times"][row["condition"]]
        )
    # the mixed model of time has an EMM per cell; the figures exist as PNG files
    assert {(e["condition"], e["skill"]) for e in analysis["models"]["time"]["emm"]} == {
        (c, g) for c in ("with", "without") for g in ("skilled", "non-skilled")
    }
    for name in (
        "fig9b_collisions_emm",
        "fig10a_time",
        "fig10b_time_emm",
        "fig11a_subscales",
        "fig11b_overall",
        "fig11c_tlx_emm",
    ):
        assert (study / "analysis" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_input_on_the_command_line_is_one_line(study, tmp_path, capsys):
    bad = tmp_path / "dup.yaml"
    bad.write_text(
        yaml.safe_dump(
            {"participants": [{"id": "P1", "skill": "skilled"}, {"id": "P1", "skill": "skilled"}]}
        )
    )
    assert main(["study", "setup", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "participant id 'P1' is given twice" in err
    assert main(["study", "setup", "--out", str(tmp_path / "y"), "conditions=[with,shared]"]) == 2
    assert "unknown condition 'shared'" in capsys.readouterr().err
    assert main(["study", "run", str(study), "--participant", "P99"]) == 2
    assert "unknown participant 'P99'" in capsys.readouterr().err
    session = study / "participants" / "S1" / "session.json"
    good = session.read_bytes()
    try:
        session.write_text("{not json")
        assert main(["study", "run", str(study), "--participant", "S1"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and str(session) in err and "corrupt" in err
    finally:
        session.write_bytes(good)
    assert main(["study", "bogus"]) == 2
    assert "unknown study command 'bogus'" in capsys.readouterr().err
