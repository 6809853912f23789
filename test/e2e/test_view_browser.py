"""``viscobeam view`` in a real browser: the installed simulator and view as processes, a
headless Chromium (test/browser.py) on the page, its screenshots checked by their pixels.

Assertions by pixels, stamps and draw counts (never by wall-clock time): the link's colour
lies along the ray of the hub angle the page reports, the manual voltage turns the hub and
the picture changes where the link is, pause freezes the drawn stamp and the plots while the
page keeps redrawing, reset brings the hub back to 0, the reference control turns a
controlled hub, a reload picks up again, and a bag is played back.  docs/view.md, "Tests".
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import browser  # noqa: E402 - test/browser.py, beside the test tiers
from recordings import write_run  # noqa: E402

from viscobeam_ros.viz.page import (LINK_FILL, PLOTS, REFERENCE_STEP,  # noqa: E402
                                    VOLTAGE_STEP)

BIN = Path(sys.executable).parent
#: A link pixel is bluer than red by this many units of 255 (the link's colour is
#: LINK_RGB, blue 210 over red; white, grey and the red tip have none).
HUE_MARGIN = 8
#: Largest distance (px) of a link pixel from the ray of the hub angle: half the 5 px line
#: plus the antialiasing and the drawn deflection of a link at rest (< 1 px).
RAY_TOLERANCE = 6.0
#: Share of the link's pixels that must lie on the ray.
ON_RAY_SHARE = 0.95
#: Hub angle (rad) the manual voltage has to turn the hub by before the picture is compared:
#: the link then leaves its old pixels (5 px wide) beyond ~0.05 of its length.
MOVE = 0.3
#: Draws the page must make while paused with the stamp and the plots unchanged.
PAUSED_DRAWS = 20
#: |theta| after reset: the encoder's resolution (docs/simulator.md) is far below this.
RESET_TOLERANCE = 1e-3
#: Presses of the reference's ``]`` (each REFERENCE_STEP) and how near the controlled hub
#: must come to the reference: a PD hold settles to within the encoder's resolution, far
#: inside this (the link then lies on a ray 0.5 rad from its start).
REFERENCE_STEPS = 5
REFERENCE_TOLERANCE = 0.02
#: ``--speed`` of the playback test: its 2 s recording plays in 20 s.
PLAYBACK_SPEED = 0.1

pytestmark = pytest.mark.skipif(bool(browser.browser_missing()) and not browser.in_ci(),
                                reason=browser.browser_missing() or "browser present")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(argv, log: Path) -> subprocess.Popen:
    with open(log, "wb") as fh:
        return subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


def stop(proc: subprocess.Popen) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait()


def serving(port: int) -> bool:
    """Whether something accepts connections on ``port`` (the view, once it serves)."""
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def open_page(driver, port: int, log: Path) -> None:
    """Load the page of the view on ``port`` once it serves."""
    assert browser.wait_for(lambda: serving(port)), log.read_text()
    driver.get(f"http://127.0.0.1:{port}/")


def link_mask(pixels: np.ndarray) -> np.ndarray:
    """Pixels of the link's hue: blue over red and green by at least :data:`HUE_MARGIN`
    (viser fades a new scene in from white, so the first frames show the link pale; the
    hub ring is grey, the tip red, the background white; the dark blue-grey text of viser's
    notices is grey: its blue excess is under a quarter of its distance from white)."""
    p = pixels.astype(int)
    r, g, b = p[..., 0], p[..., 1], p[..., 2]
    blue = b - r
    return (blue >= HUE_MARGIN) & (b - g >= HUE_MARGIN // 2) & (4 * blue >= 255 - r)


def canvas_pixels(driver) -> np.ndarray:
    """The three.js canvas's part of a screenshot (the panel's blue buttons left out)."""
    left, top, width, height = browser.canvas_box(driver)
    return browser.page_pixels(driver)[top:top + height, left:left + width]


def link_geometry(driver) -> tuple[np.ndarray, np.ndarray, float]:
    """The offsets (x right, y up) of the canvas's link pixels from its centre (the hub
    axis), px, and the radius at which the tip is expected, px."""
    pixels = canvas_pixels(driver)
    height, width = pixels.shape[:2]
    ys, xs = np.nonzero(link_mask(pixels))
    return xs - width / 2.0, height / 2.0 - ys, LINK_FILL * height / 2.0


def on_ray(dx: np.ndarray, dy: np.ndarray, theta: float) -> tuple[float, float]:
    """Share of the pixels within :data:`RAY_TOLERANCE` of the ray at ``theta`` from the
    centre, and the farthest one's distance along it, px."""
    along = dx * math.cos(theta) + dy * math.sin(theta)
    across = -dx * math.sin(theta) + dy * math.cos(theta)
    near = (np.abs(across) <= RAY_TOLERANCE) & (along >= -RAY_TOLERANCE)
    return float(np.mean(near)) if near.size else 0.0, float(along.max()) if along.size else 0.0


def link_drawn_at(driver, theta: float) -> bool:
    """Whether the link's colour lies along the ray at ``theta`` out to the tip."""
    dx, dy, radius = link_geometry(driver)
    if dx.size < radius:  # fewer pixels than one pixel per pixel of length: not drawn yet
        return False
    share, reach = on_ray(dx, dy, theta)
    # the tip: within the line's half width plus 3 % of the radius (the drawn tip sits at
    # r + L, the camera frames r + L at LINK_FILL of the half height)
    return share >= ON_RAY_SHARE and abs(reach - radius) <= RAY_TOLERANCE + 0.03 * radius


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """A simulator (no controller; ideal sensors, its default), a view, a browser."""
    from conftest import reserved_domain
    tmp = tmp_path_factory.mktemp("view")
    with reserved_domain() as domain:
        saved = os.environ.get("ROS_DOMAIN_ID")
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        port = free_port()
        sim = start([str(BIN / "viscobeam-simulator")], tmp / "simulator.log")
        view = start([str(BIN / "viscobeam"), "view", "--port", str(port)], tmp / "view.log")
        driver = browser.chromium()
        live_state = {"sim": sim}
        try:
            open_page(driver, port, tmp / "view.log")
            live_state = {"driver": driver, "port": port, "tmp": tmp, "view": view, "sim": sim,
                          "domain": domain}
            yield live_state
        finally:
            browser.quit_browser(driver)
            stop(view)
            stop(live_state["sim"])
            if saved is None:
                os.environ.pop("ROS_DOMAIN_ID", None)
            else:
                os.environ["ROS_DOMAIN_ID"] = saved


def press(driver, *keys: str) -> None:
    """Press ``keys`` on the page: ``keydown`` events at the document, where the page's
    shortcut handler listens (as a key pressed while no input field has the focus; a
    WebDriver key action costs seconds of a loaded browser's time per key)."""
    for key in keys:
        driver.execute_script(
            "document.dispatchEvent(new KeyboardEvent('keydown', "
            "{key: arguments[0], bubbles: true}));", key)


def press_and_see(driver, key: str, text: str) -> None:
    """Press ``key`` and wait for ``text`` on the page (what its action said).  One press at
    a time: viser's page sends at most one control update per 50 ms, the latest."""
    press(driver, key)
    assert browser.wait_for(lambda: text in browser.page_text(driver)), \
        browser.page_text(driver)


def wait_draws(driver, draws: int):
    """The page's (theta, draws, stamp) once it has drawn ``draws`` times."""
    return browser.wait_for(lambda: (lambda s: s if s and s[1] >= draws else None)(
        browser.drawn(driver)))


def plot_pictures(driver) -> list[str]:
    """The pixels of the page's uPlot plots (their canvases as PNG data URLs: wherever the
    panel is scrolled)."""
    return driver.execute_script(
        "return Array.from(document.querySelectorAll('.uplot canvas'))"
        ".map(function (c) { return c.toDataURL(); });")


def test_link_drawn_along_the_hub_angle(live):
    driver = live["driver"]
    state = browser.wait_for(lambda: browser.drawn(driver))
    assert state is not None, browser.page_text(driver)
    assert browser.wait_for(lambda: link_drawn_at(driver, browser.drawn(driver)[0]))
    text = browser.page_text(driver)
    assert "link from beam/joint_states" in text
    assert "Keyboard shortcuts" in text and "pause / resume" in text


def test_manual_voltage_turns_the_hub_and_the_picture(live):
    driver = live["driver"]
    theta0 = browser.drawn(driver)[0]
    before = canvas_pixels(driver)
    press_and_see(driver, "v", "manual voltage 0 V on")  # on (keyboard shortcuts)
    for k in range(1, 5):  # 4 x 0.5 V
        press_and_see(driver, "=", f"manual voltage {k * VOLTAGE_STEP:g} V on")
    moved = browser.wait_for(lambda: abs(browser.drawn(driver)[0] - theta0) > MOVE)
    assert moved, browser.page_text(driver)
    press_and_see(driver, "v", "manual voltage off")  # 0 V once, then nothing published
    theta = browser.drawn(driver)[0]
    assert browser.wait_for(lambda: link_drawn_at(driver, browser.drawn(driver)[0]))
    after = canvas_pixels(driver)
    # where the link was at theta0 the picture changed: its old pixels lost the colour
    old = link_mask(before) & ~link_mask(after)
    assert old.sum() > 0.5 * link_mask(before).sum()
    assert not link_drawn_at(driver, theta0) or abs(theta - theta0) < MOVE
    shot = os.environ.get("VISCOBEAM_VIEW_SCREENSHOT")
    if shot:  # docs/figures/view.png is taken here (docs/view.md)
        driver.save_screenshot(shot)


def test_pause_stops_the_plots_and_resume_goes_on(live):
    driver = live["driver"]
    press(driver, "p")
    assert browser.wait_for(lambda: "paused true" in browser.page_text(driver))
    _, draws, stamp = browser.wait_for(lambda: browser.drawn(driver))
    settled = wait_draws(driver, draws + PAUSED_DRAWS)  # updates sent before the pause in
    assert settled is not None and settled[2] == stamp
    first = plot_pictures(driver)
    assert len(first) == len(PLOTS)
    later = wait_draws(driver, settled[1] + PAUSED_DRAWS)
    assert later is not None and later[2] == stamp  # redrawn, the same stamp
    assert plot_pictures(driver) == first  # and not one plot's pixel moved
    press(driver, "p")
    assert browser.wait_for(lambda: browser.drawn(driver)[2] > stamp)


def test_reset_brings_the_hub_back_to_zero(live):
    driver = live["driver"]
    assert abs(browser.drawn(driver)[0]) > MOVE  # turned by the manual voltage
    press(driver, "r")
    assert browser.wait_for(lambda: abs(browser.drawn(driver)[0]) < RESET_TOLERANCE)
    assert browser.wait_for(lambda: link_drawn_at(driver, 0.0))


def test_the_reference_control_moves_a_controlled_hub(live):
    """A PD controller joins the graph: the page's reference control (``Enter`` sends the
    number, ``]`` steps 0.1 rad from the reference sent and sends) reaches it, and the hub,
    and the picture, turn to the reference."""
    driver = live["driver"]
    controller = start([str(BIN / "viscobeam-pd-controller")], live["tmp"] / "pd.log")
    try:
        # until the view has found the controller's reference topic, Enter sends nothing
        found = browser.wait_for(lambda: press(driver, "Enter") or (
            "sent on /pd_controller/reference" in browser.page_text(driver)))
        assert found, browser.page_text(driver)
        for k in range(1, REFERENCE_STEPS + 1):
            press_and_see(driver, "]", f"reference {round(k * REFERENCE_STEP, 6):g} rad sent")
        target = REFERENCE_STEPS * REFERENCE_STEP
        assert browser.wait_for(
            lambda: abs(browser.drawn(driver)[0] - target) < REFERENCE_TOLERANCE), \
            (browser.page_text(driver), (live["tmp"] / "pd.log").read_text())
        assert browser.wait_for(lambda: link_drawn_at(driver, browser.drawn(driver)[0]))
        assert not link_drawn_at(driver, 0.0)
    finally:
        assert stop(controller) == 0


def test_reload_picks_up_again(live):
    driver = live["driver"]
    driver.refresh()
    assert browser.wait_for(lambda: browser.drawn(driver))
    assert browser.wait_for(lambda: link_drawn_at(driver, browser.drawn(driver)[0]))


def test_waiting_for_a_simulator_names_the_topic(live, tmp_path):
    port = free_port()
    view = start([str(BIN / "viscobeam"), "view", "--port", str(port), "--namespace",
                  "nobody"], tmp_path / "view.log")
    driver = live["driver"]
    try:
        open_page(driver, port, tmp_path / "view.log")
        assert browser.wait_for(lambda: "no publisher of /joint_states in namespace /nobody"
                                in browser.page_text(driver)), browser.page_text(driver)
    finally:
        assert stop(view) == 0
        driver.get(f"http://127.0.0.1:{live['port']}/")


def test_a_bag_is_played_back(live, tmp_path):
    bag = tmp_path / "run"
    write_run(bag, n=2000)  # 2 s at 1 kHz, no beam/deflection
    port = free_port()
    # played at a tenth of real time (20 s): a browser slowed by load still sees it turn
    # between two of its frames (at real speed it once played to the end between the check
    # for "paused" and the first drawn frame, and then never turned)
    view = start([str(BIN / "viscobeam"), "view", str(bag), "--port", str(port), "--speed",
                  str(PLAYBACK_SPEED)], tmp_path / "view.log")
    driver = live["driver"]
    try:
        open_page(driver, port, tmp_path / "view.log")
        assert browser.wait_for(lambda: "first mode shape" in browser.page_text(driver)), \
            (tmp_path / "view.log").read_text()
        if "· paused ·" in browser.page_text(driver):  # played to its end already
            press(driver, " ")  # play again, from the start
        first = browser.wait_for(lambda: browser.drawn(driver))
        # the recording's hub angle is 0.01 k rad at k ms: it turns as it plays
        assert browser.wait_for(lambda: browser.drawn(driver)[2] != first[2])
        press(driver, " ")
        assert browser.wait_for(lambda: "· paused ·" in browser.page_text(driver))
        theta, _, stamp = browser.drawn(driver)
        assert theta == pytest.approx(0.01 * round(stamp * 1000), abs=1e-4)  # 4 decimals shown
        # drawn (the recording's tip deflection, 1 mm per ms, bends it far off the ray)
        assert browser.wait_for(lambda: link_geometry(driver)[0].size > 0)
    finally:
        assert stop(view) == 0
        driver.get(f"http://127.0.0.1:{live['port']}/")


def test_port_in_use_is_one_line_and_status_2(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run([str(BIN / "viscobeam"), "view", "--port", str(port)],
                              capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"port {port}" in lines[0] and "--port" in lines[0], done.stderr


def test_a_restarted_simulator_is_picked_up(live):
    driver = live["driver"]
    _, _, stamp = browser.wait_for(lambda: browser.drawn(driver))
    assert stop(live["sim"]) == 0
    assert browser.wait_for(lambda: "no publisher of /joint_states" in
                            browser.page_text(driver))
    live["sim"] = start([str(BIN / "viscobeam-simulator")], live["tmp"] / "simulator2.log")
    # the new simulator's stamps (its node clock at start) come after the old one's
    assert browser.wait_for(lambda: browser.drawn(driver)[2] > stamp
                            and "Waiting" not in browser.page_text(driver))


def test_sigint_ends_the_view_with_status_0(live):
    assert live["view"].poll() is None
    assert stop(live["view"]) == 0
