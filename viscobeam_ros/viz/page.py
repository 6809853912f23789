"""The page of ``viscobeam view``: a viser server with the bent link, plots, status, controls.

:class:`ViewPage` owns the :class:`viser.ViserServer` (its built three.js/uPlot web client is
served from the wheel: no internet), draws a :class:`Frame` at most :data:`REDRAW_HZ` times
a second and turns the controls into calls of :class:`LiveActions` (the ROS side) or
:class:`PlaybackActions` (a recording).  Layout, controls and shortcuts: docs/view.md.
"""

from __future__ import annotations

import html
import json
import math
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..view.live import (MM_PER_M, SERIES, Frame, FrameSource, LiveActions, PlaybackActions,
                         PlotData, link_points, segments_of)

#: Most redraws per second (each sends the link), and most plot updates per second (when
#: new samples came): a browser without a GPU draws five plots far more slowly than a line.
REDRAW_HZ = 30.0
PLOT_HZ = 10.0
#: Colours (RGB 0-255): the link, the measured tip, the hub.  Distinct hues, so the browser
#: tests find each by its pixels.
LINK_RGB = (20, 90, 230)
TIP_RGB = (230, 40, 30)
HUB_RGB = (60, 60, 60)
#: Screen width of the link line, px, and diameter of the measured tip, m.
LINK_PIXELS = 5.0
TIP_SIZE = 0.035
#: Vertical field of view of the camera, rad, and the share of the half-height the link's
#: length fills.
CAMERA_FOV = math.radians(40.0)
LINK_FILL = 0.8
#: Hub drawn as a polygon of this many sides, of this share of the link length as radius.
HUB_SIDES = 24
HUB_SHARE = 0.04
#: Steps of the keyboard's reference and voltage buttons, rad and V.
REFERENCE_STEP = 0.1
VOLTAGE_STEP = 0.5
#: Range of the deflection scale.
MAX_DEFLECTION_SCALE = 1000.0
#: Range of the playback speed, times real time.
MIN_SPEED, MAX_SPEED = 0.05, 20.0
#: Plots: (title, series keys).
PLOTS = (("hub angle [rad]", ("theta", "reference")), ("hub rate [rad/s]", ("omega",)),
         ("tip deflection [mm]", ("tip_measured", "tip_true")),
         ("voltage command [V]", ("voltage",)), ("motor current [A]", ("current",)))
#: Line colours of the plotted series (CSS).
SERIES_COLOURS = {"theta": "#1f5ae6", "reference": "#888888", "omega": "#1f5ae6",
                  "tip_measured": "#e6281e", "tip_true": "#1f5ae6", "voltage": "#2a9d3a",
                  "current": "#9b3ac2"}
_LABELS = {key: label for key, label, _ in SERIES}


def _unit(key: str) -> float:
    """Plotted unit over SI unit of series ``key`` (the tip in mm)."""
    return MM_PER_M if key.startswith("tip") else 1.0


class PortInUseError(OSError):
    """The page's port is taken (by another view, or any server)."""


def check_port(host: str, port: int) -> None:
    """Raise :class:`PortInUseError` if ``host:port`` cannot be bound now.

    viser itself would move on to the next free port; the user asked for this one.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise PortInUseError(str(exc.strerror or exc)) from None


@dataclass
class _Shortcuts:
    keys: list[tuple[str, str, str]] = field(default_factory=list)  # key, what, button uuid


class ViewPage:
    """The viser server and its page.

    Parameters
    ----------
    host : str
        Address to serve on.
    port : int
        TCP port (must be free: :func:`check_port`).
    link_length : float
        Hub axis to tip, m (frames the camera).
    title : str
        Heading of the page.
    live, playback : LiveActions or PlaybackActions
        The controls (one of them).
    deflection_scale : float
        Initial deflection scale.
    """

    def __init__(self, host: str, port: int, link_length: float, title: str,
                 live: LiveActions | None = None, playback: PlaybackActions | None = None,
                 deflection_scale: float = 1.0) -> None:
        import viser  # the web server: imported by the view alone
        self._viser = viser
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        if self.server.get_port() != port:  # taken between the check and the bind
            self.server.stop()
            raise PortInUseError(f"port {port} was taken meanwhile")
        self.host, self.port = host, self.server.get_port()
        self.draws = 0
        self._pending: PlotData | None = None  # plots not sent yet
        self._shortcuts = _Shortcuts()
        self._scale = deflection_scale
        self._link_length = link_length
        self._build_scene(link_length)
        gui = self.server.gui
        gui.configure_theme(control_layout="fixed", control_width="large", show_logo=False,
                            show_share_button=False)
        gui.add_markdown(f"**{html.escape(title)}**")
        self._status = gui.add_markdown("starting")
        self._drawn = gui.add_markdown("nothing drawn yet")
        self._message = gui.add_markdown("")
        if live is not None:
            self._build_live(live)
        if playback is not None:
            self._build_playback(playback)
        scale = gui.add_number("deflection scale (drawn w / true w)", deflection_scale,
                               min=1.0, max=MAX_DEFLECTION_SCALE, step=1.0)
        scale.on_update(lambda event: self._set_scale(scale.value))
        self._plots = [gui.add_uplot(*self._plot_args(keys), title=title_text, aspect=2.5)
                       for title_text, keys in PLOTS]
        self._build_shortcuts()

    # -- the scene ------------------------------------------------------------------------
    def _build_scene(self, length: float) -> None:
        scene = self.server.scene
        scene.set_up_direction("+y")
        distance = length / (LINK_FILL * math.tan(CAMERA_FOV / 2))
        camera = self.server.initial_camera
        camera.fov = CAMERA_FOV
        camera.position = (0.0, 0.0, distance)
        camera.look_at = (0.0, 0.0, 0.0)
        camera.up = (0.0, 1.0, 0.0)
        angles = np.linspace(0.0, 2 * math.pi, HUB_SIDES + 1)
        ring = HUB_SHARE * length * np.column_stack((np.cos(angles), np.sin(angles),
                                                     np.zeros(angles.size)))
        scene.add_line_segments("/hub", segments_of(ring), HUB_RGB, thickness=2.0,
                                thickness_units="screen")
        rest = link_points(np.array([0.0, length]), np.zeros(2), 0.0)
        self._link = scene.add_line_segments("/link", segments_of(rest), LINK_RGB,
                                             thickness=LINK_PIXELS, thickness_units="screen")
        self._tip = scene.add_point_cloud("/tip_measured", rest[-1:], TIP_RGB,
                                          point_size=TIP_SIZE, point_shape="circle")
        self._tip.visible = False

    def _set_scale(self, value: float) -> None:
        if math.isfinite(value) and 1.0 <= value <= MAX_DEFLECTION_SCALE:
            self._scale = float(value)

    # -- controls -------------------------------------------------------------------------
    def _button(self, label: str, key: str, what: str, action: Callable[[], None]):
        button = self.server.gui.add_button(label)
        button.on_click(lambda event: action())
        self._shortcuts.keys.append((key, what, button._impl.uuid))
        return button

    def _say(self, text: str) -> None:
        self._message.content = html.escape(text)

    def _build_live(self, live: LiveActions) -> None:
        gui = self.server.gui
        with gui.add_folder("Simulator"):
            pause = {"on": False}

            def toggle() -> None:
                pause["on"] = not pause["on"]
                self._say(live.pause(pause["on"]))
                self._pause.label = "resume" if pause["on"] else "pause"
            self._pause = self._button("pause", "p", "pause / resume", toggle)
            self._button("step (while paused)", "s", "one tick while paused",
                         lambda: self._say(live.step()))
            self._button("reset", "r", "reset to rest at the initial angle",
                         lambda: self._say(live.reset()))
        with gui.add_folder("Controller reference"):
            ref = gui.add_number("hub reference [rad]", 0.0, min=-10.0, max=10.0, step=0.01)
            # the nudges step from the reference last sent, not from the field, which the
            # browser's number input may send back with an older value
            sent = {"value": 0.0}

            def send(value: float) -> None:
                sent["value"] = value
                self._say(live.reference(value))

            def send_reference() -> None:
                send(float(ref.value))

            def nudge_reference(delta: float) -> None:
                value = round(sent["value"] + delta, 6)
                ref.value = value
                send(value)
            self._button("send reference", "Enter", "send the hub reference", send_reference)
            self._button(f"reference +{REFERENCE_STEP:g} rad", "]",
                         f"reference +{REFERENCE_STEP:g} rad",
                         lambda: nudge_reference(REFERENCE_STEP))
            self._button(f"reference -{REFERENCE_STEP:g} rad", "[",
                         f"reference -{REFERENCE_STEP:g} rad",
                         lambda: nudge_reference(-REFERENCE_STEP))
        with gui.add_folder("Manual voltage (no controller)"):
            gui.add_markdown("Publishes **motor/voltage** itself: only for runs without a "
                             "controller (a running controller fights it). Off until "
                             "switched on.")
            on = gui.add_checkbox("manual voltage ON", False)
            limit = live.voltage_limit
            volts = gui.add_slider("voltage [V]", -limit, limit, 0.1, 0.0, disabled=True)

            def apply() -> None:
                volts.disabled = not on.value
                self._say(live.voltage(float(volts.value) if on.value else None))
            on.on_update(lambda event: apply())
            volts.on_update(lambda event: apply() if on.value else None)

            def toggle_manual() -> None:
                on.value = not on.value  # its on_update applies it

            def nudge_voltage(delta: float) -> None:
                if on.value:
                    volts.value = max(-limit, min(limit, round(volts.value + delta, 3)))
            self._button("manual voltage on / off", "v", "manual voltage on / off",
                         toggle_manual)
            self._button(f"voltage +{VOLTAGE_STEP:g} V", "=", f"voltage +{VOLTAGE_STEP:g} V",
                         lambda: nudge_voltage(VOLTAGE_STEP))
            self._button(f"voltage -{VOLTAGE_STEP:g} V", "-", f"voltage -{VOLTAGE_STEP:g} V",
                         lambda: nudge_voltage(-VOLTAGE_STEP))
            self._button("voltage 0 V", "0", "voltage 0 V",
                         lambda: setattr(volts, "value", 0.0) if on.value else None)

    def _build_playback(self, playback: PlaybackActions) -> None:
        gui = self.server.gui
        with gui.add_folder("Playback"):
            def toggle() -> None:
                playback.play(not playback.playing())
                self._play.label = "pause" if playback.playing() else "play"
            self._play = self._button("pause" if playback.playing() else "play", " ",
                                      "play / pause (space)", toggle)
            speed = gui.add_number("speed [x real time]", 1.0, min=MIN_SPEED, max=MAX_SPEED,
                                   step=0.05)
            speed.on_update(lambda event: playback.speed(float(speed.value)))

            def scale_speed(factor: float) -> None:
                speed.value = max(MIN_SPEED, min(MAX_SPEED, round(speed.value * factor, 3)))
            self._button("slower (x 1/2)", ",", "half the speed", lambda: scale_speed(0.5))
            self._button("faster (x 2)", ".", "double the speed", lambda: scale_speed(2.0))
            self._time = gui.add_slider("time [s]", 0.0, max(playback.duration, 1e-3), 0.01,
                                        0.0)
            self._seeking = False

            def seek() -> None:
                if not self._seeking:  # the user moved it (not the redraw)
                    playback.seek(float(self._time.value))
            self._time.on_update(lambda event: seek())
            self._button("back 1 s", "ArrowLeft", "back 1 s",
                         lambda: playback.seek(max(0.0, playback.position() - 1.0)))
            self._button("forward 1 s", "ArrowRight", "forward 1 s",
                         lambda: playback.seek(min(playback.duration,
                                                   playback.position() + 1.0)))
            self._playback = playback

    def _build_shortcuts(self) -> None:
        """The list of shortcuts on the page, and the key handler that clicks the buttons.

        viser has no keyboard API; its HTML element inserts the markup as ``innerHTML``
        (no ``<script>`` runs then), so the handler is installed by an image's ``onerror``
        once per page: a key clicks the button of the same action (``id`` = its uuid).
        """
        keys = self._shortcuts.keys
        names = {" ": "Space", "Enter": "Enter", "ArrowLeft": "←", "ArrowRight": "→"}
        lines = "".join(f"<li><kbd>{html.escape(names.get(k, k))}</kbd> {html.escape(w)}</li>"
                        for k, w, _ in keys)
        keymap = json.dumps({k: uuid for k, _, uuid in keys})
        script = ("if(!window.vbKeys){window.vbKeys=1;var m=" + keymap + ";"
                  "document.addEventListener('keydown',function(e){var t=e.target;"
                  "if(t&&(t.tagName==='INPUT'||t.tagName==='TEXTAREA'))return;"
                  "var b=m[e.key]&&document.getElementById(m[e.key]);"
                  "if(b){e.preventDefault();b.click();}});}")
        self.server.gui.add_html(
            f"<div id='vb-shortcuts'><b>Keyboard shortcuts</b> (Tab also moves through every "
            f"control)<ul>{lines}</ul></div>"
            f"<img alt='' style='display:none' src='data:,' "
            f"onerror=\"{html.escape(script, quote=True)}\">")

    # -- drawing --------------------------------------------------------------------------
    def _plot_args(self, keys: tuple[str, ...]):
        uplot = self._viser.uplot
        series = (uplot.Series(label="t [s]"),
                  *(uplot.Series(label=_LABELS[k], stroke=SERIES_COLOURS[k], width=2)
                    for k in keys))
        empty = tuple(np.zeros(2) for _ in range(len(keys) + 1))
        return empty, series

    def draw(self, frame: Frame | None, status: str) -> None:
        """Show ``frame`` (and ``status``) on every connected page."""
        with self.server.atomic():
            self._status.content = status
            self._sync_playback()
            if frame is None:
                return
            points = link_points(frame.xs, frame.ws, frame.theta, self._scale)
            self._link.points = segments_of(points)
            if frame.tip_measured is not None and math.isfinite(frame.tip_measured):
                tip = link_points(frame.xs[-1:], np.array([frame.tip_measured]), frame.theta,
                                  self._scale)
                self._tip.points = tip.astype(np.float32)
                self._tip.visible = True
            source = (frame.source if frame.from_profile else
                      f"tip deflection × first mode shape (no deflection profile; angle of "
                      f"{frame.source})")
            self.draws += 1
            self._drawn.content = (f"<span id='vb-drawn'>link from {source} · "
                                   f"{frame.source} stamp {frame.stamp:.6f} s · θ = "
                                   f"{frame.theta:.4f} rad · draw {self.draws}</span>")
            if frame.plots is not None:
                self._pending = frame.plots
            if self._pending is not None and self.draws % round(REDRAW_HZ / PLOT_HZ) == 0:
                plots, self._pending = self._pending, None
                for handle, (_, keys) in zip(self._plots, PLOTS):
                    handle.data = (plots.t, *(plots.values[k] * _unit(k) for k in keys))

    def _sync_playback(self) -> None:
        """Move the time slider and the play button with the playback."""
        playback = getattr(self, "_playback", None)
        if playback is None:
            return
        self._seeking = True
        try:
            self._time.value = round(playback.position(), 3)
        finally:
            self._seeking = False
        self._play.label = "pause" if playback.playing() else "play"

    def run(self, source: FrameSource, stop: threading.Event,
            rate: float = REDRAW_HZ) -> None:
        """Redraw from ``source`` at most ``rate`` times a second until ``stop`` is set;
        while no page is connected nothing is drawn (a page that connects gets the scene,
        then the next redraw)."""
        period = 1.0 / rate
        next_at = time.monotonic()
        while not stop.is_set():
            if self.server.get_clients():
                self.draw(source.frame(), source.status())
            next_at = max(next_at + period, time.monotonic())
            stop.wait(max(0.0, next_at - time.monotonic()))

    def close(self) -> None:
        """Stop the server (its thread and sockets)."""
        self.server.stop()
