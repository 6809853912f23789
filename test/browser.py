"""A headless Chromium for the tests and the bench of ``viscobeam view`` (docs/view.md).

Debian's ``chromium`` and ``chromium-driver`` through Selenium: no browser is downloaded at
run time.  :func:`browser_missing` says why there is none (the tests skip then, except under
CI, where ``.ci/run`` installs them); :func:`page_pixels` is a screenshot as an RGB array.
"""

from __future__ import annotations

import io
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

#: The system browser and its driver (Debian's packages).
CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
#: Window of the headless browser, px.
WINDOW = (1200, 800)
#: Flags: headless, and no connection of Chromium's own (this machine's network is closed);
#: WebGL through SwiftShader (no GPU).
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-unsafe-swiftshader", f"--window-size={WINDOW[0]},{WINDOW[1]}")
#: The page's line "θ = 0.1234 rad · draw 12" and the drawn stamp.
THETA_TEXT = re.compile(r"θ = (-?[\d.]+) rad · draw (\d+)")
STAMP_TEXT = re.compile(r"joint_states stamp (-?[\d.]+) s")


def browser_missing() -> str:
    """Why there is no browser to test with (``""``: there is)."""
    for path, package in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not path.exists():
            return f"{path} missing (apt-get install {package})"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium not installed (the test extra)"
    return ""


def chromium():
    """A headless Chromium driven by Selenium, with a fresh profile directory."""
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    options = Options()
    for flag in FLAGS:
        options.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="viscobeam-chromium-")
    options.add_argument(f"--user-data-dir={profile}")
    options.binary_location = str(CHROMIUM)
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    driver.profile_dir = profile
    return driver


def quit_browser(driver) -> None:
    """Close the browser and remove its profile."""
    try:
        driver.quit()
    finally:
        shutil.rmtree(driver.profile_dir, ignore_errors=True)


def page_pixels(driver) -> np.ndarray:
    """The window as an ``(height, width, 3)`` uint8 RGB array."""
    import imageio.v3 as iio
    return np.asarray(iio.imread(io.BytesIO(driver.get_screenshot_as_png())))[:, :, :3]


def canvas_box(driver) -> tuple[int, int, int, int]:
    """``(left, top, width, height)`` of the page's three.js canvas, px."""
    rect = driver.find_element("css selector", "canvas").rect
    return int(rect["x"]), int(rect["y"]), int(rect["width"]), int(rect["height"])


def page_text(driver) -> str:
    """The text of the page (``textContent``: cheaper than Selenium's visible text)."""
    # (no body yet while the page loads: empty, and a wait polls again)
    return driver.execute_script("return document.body ? document.body.textContent : '';")


def drawn(driver) -> tuple[float, int, float] | None:
    """``(theta rad, draw count, stamp s)`` the page shows, ``None`` before its first draw."""
    text = driver.execute_script(
        "var e = document.getElementById('vb-drawn'); return e ? e.textContent : '';")
    theta, stamp = THETA_TEXT.search(text), STAMP_TEXT.search(text)
    if theta is None or stamp is None:
        return None
    return float(theta.group(1)), int(theta.group(2)), float(stamp.group(1))


def wait_for(predicate, timeout: float = 90.0, poll: float = 0.2):
    """Poll ``predicate()`` until it returns a true value, which is returned; ``None`` after
    ``timeout`` s (a bound on a hung run, not a speed requirement).  A script timeout of
    the browser (its renderer starved by a loaded machine) counts as not yet."""
    from selenium.common.exceptions import TimeoutException
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            value = predicate()
        except TimeoutException:  # a script the starved renderer did not run in time
            continue
        if value:
            return value
        time.sleep(poll)
    return None


def in_ci() -> bool:
    """Whether this runs under CI (``CI=true``), where the browser tests must run."""
    return os.environ.get("CI", "").lower() == "true"
