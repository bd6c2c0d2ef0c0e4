"""A real headless browser for page tests: Debian's chromium through Selenium.

Nothing is downloaded: Selenium is handed ``/usr/bin/chromedriver`` and
``/usr/bin/chromium`` (``scripts/system_deps.sh`` installs both), so selenium-manager
never runs. A test module makes its fixture from :func:`chromium` (tests/ is on the
path)::

    from browser import chromium

    @pytest.fixture(scope="module")
    def browser():
        yield from chromium()

    def test_page(browser):
        browser.get(url)
        assert browser.execute_script("return document.title") == "..."

``inject(browser, js)`` runs ``js`` in every page before its own scripts (a stub of a
browser API, such as the Gamepad API); ``wait_for(browser, js, timeout_s)`` polls a JS
expression until it is truthy and returns its value.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from typing import Any

import pytest

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"


def open_browser(width: int = 1100, height: int = 900) -> Any:
    """A headless chromium (Selenium WebDriver). Where it is not installed the test skips,
    except in CI (``CI`` set, as ``.ci/run`` does), where `make` must have installed it."""
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    for path in (CHROMIUM, CHROMEDRIVER):
        if not os.access(path, os.X_OK):
            why = f"{path} is not installed (scripts/system_deps.sh installs it)"
            if os.environ.get("CI"):
                pytest.fail(why)
            pytest.skip(why)
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={width},{height}", "--disable-background-timer-throttling",
                "--disable-renderer-backgrounding", "--disable-backgrounding-occluded-windows",
                "--no-first-run", "--disable-extensions"):  # fmt: skip
        opts.add_argument(arg)
    return webdriver.Chrome(options=opts, service=Service(CHROMEDRIVER))


def chromium() -> Iterator[Any]:
    """A fixture's body: one headless chromium, quit when the fixture ends."""
    driver = open_browser()
    try:
        yield driver
    finally:
        driver.quit()


def inject(driver: Any, js: str) -> None:
    """Run ``js`` in every page of ``driver`` before the page's own scripts."""
    driver.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": js})


def wait_for(driver: Any, js: str, timeout_s: float = 20.0, every_s: float = 0.05) -> Any:
    """Poll ``return (js)`` until truthy; its value, or an AssertionError after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while True:
        value = driver.execute_script(f"return ({js});")
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"{js!r} still falsy after {timeout_s:g} s (last: {value!r})")
        time.sleep(every_s)
