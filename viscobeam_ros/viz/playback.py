"""``viscobeam view RUN``: a recording drawn as the live page draws the ROS graph.

:func:`load_recording` reads a bag (directory or ``.mcap``) with
:func:`~viscobeam_ros.io.runs.read_run` and, if the bag has it, the true deflection profile
``beam/deflection``; :class:`Playback` is the page's frame source, with a clock that plays,
pauses, changes speed and seeks.  docs/view.md, "A recording".
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BagError
from ..io import topics
from ..io.runs import _match_topic, bag_files, read_run
from ..io.tables import RunTable
from ..view.live import (PLOT_POINTS, PLOT_WINDOW, Frame, PlaybackActions, PlotData,
                         first_mode_shape, node_positions, sample_hold)

#: Nodes of the link drawn from the tip deflection and the first mode shape.
MODE_SHAPE_NODES = 21
#: Most ``beam/deflection`` messages kept from a bag (evenly thinned beyond).
MAX_PROFILES = 20_000
_NS = 1e9


@dataclass(frozen=True)
class Recording:
    """A recorded run for the page.

    Attributes
    ----------
    run : RunTable
        The recorded columns on the ``joint_states`` time axis (s from its first stamp).
    profile_t : ndarray or None
        Times of the ``beam/deflection`` messages on the same axis, s.
    profile_w : ndarray or None
        Their deflections, one row per message, m.
    """

    run: RunTable
    profile_t: np.ndarray | None = None
    profile_w: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """Last time of the run, s."""
        return float(self.run.t[-1]) if len(self.run) else 0.0


def load_recording(path: Path) -> Recording:
    """Read the run of ``path`` and its deflection profiles, if recorded.

    Raises
    ------
    RunLogError, BagError
        For a path that is not a readable recording (the message names it).
    """
    run = read_run(path)
    if run.kind == "csv":
        return Recording(run)
    profile_t, profile_w = _profiles(path, run.t0)
    return Recording(run, profile_t, profile_w)


def _profiles(path: Path, t0: float) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The ``beam/deflection`` messages of the bag at ``path``, times relative to ``t0``."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    bag_files(path)
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            names = [c.topic for c in reader.connections if c.msgtype == topics.JOINT_STATE]
            name = _match_topic(names, topics.PROFILE)
            if name is None:
                return None, None
            conns = [c for c in reader.connections if c.topic == name]
            total = sum(c.msgcount for c in conns)
            every = max(1, math.ceil(total / MAX_PROFILES))
            stamps, rows = [], []
            for k, (conn, _, data) in enumerate(reader.messages(connections=conns)):
                if k % every:
                    continue
                msg = reader.deserialize(data, conn.msgtype)
                if len(msg.position) < 2:
                    continue
                stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec / _NS - t0)
                rows.append(np.asarray(msg.position, dtype=float))
    except Exception as exc:  # noqa: BLE001 - any reader failure on a damaged bag
        raise BagError(f"cannot read beam/deflection of bag {path}: {exc}") from None
    if not rows or len({row.size for row in rows}) != 1:
        return None, None
    order = np.argsort(stamps, kind="stable")
    return np.asarray(stamps)[order], np.vstack(rows)[order]


class Playback:
    """The page's frame source over a :class:`Recording`, and its playback clock.

    Parameters
    ----------
    recording : Recording
        What to play.
    hub_radius, length : float
        Geometry of the drawn link, m.
    window : float
        Seconds of the plots.
    speed : float
        Initial speed, times real time.
    """

    def __init__(self, recording: Recording, hub_radius: float, length: float,
                 window: float = PLOT_WINDOW, speed: float = 1.0) -> None:
        self.recording = recording
        self.window = window
        self._speed = speed
        self._playing = True
        self._position = 0.0
        self._anchor = time.monotonic()
        self._lock = threading.Lock()
        self.hub_radius, self.length = hub_radius, length
        run = recording.run
        self._t = run.t
        self._columns = {"theta": run["theta"], "omega": run["omega"],
                         "tip_measured": run["tip_deflection"], "voltage": run["voltage"],
                         "current": run["current"],
                         "reference": run[topics.REFERENCE_NAME] if run.has(
                             topics.REFERENCE_NAME) else np.full(len(run), math.nan)}
        if recording.profile_t is not None:
            self._columns["tip_true"] = np.interp(self._t, recording.profile_t,
                                                  recording.profile_w[:, -1])
        else:
            self._columns["tip_true"] = np.full(len(run), math.nan)
        self._last_position: float | None = None

    # -- the clock ------------------------------------------------------------------------
    def position(self) -> float:
        """Playback time on the run's axis, s (the end stops the clock)."""
        with self._lock:
            if self._playing:
                now = time.monotonic()
                self._position += (now - self._anchor) * self._speed
                self._anchor = now
                if self._position >= self.recording.duration:
                    self._position = self.recording.duration
                    self._playing = False
            return self._position

    def playing(self) -> bool:
        """Whether the clock runs."""
        self.position()
        return self._playing

    def play(self, on: bool) -> None:
        """Play (from the start again if at the end) or pause."""
        self.position()
        with self._lock:
            if on and self._position >= self.recording.duration:
                self._position = 0.0
            self._playing, self._anchor = bool(on), time.monotonic()

    def speed(self, value: float) -> None:
        """Set the speed, times real time (a finite positive value; others ignored)."""
        if math.isfinite(value) and value > 0:
            self.position()
            with self._lock:
                self._speed = float(value)

    def seek(self, value: float) -> None:
        """Jump to ``value`` s (clipped to the run)."""
        if math.isfinite(value):
            with self._lock:
                self._position = min(max(0.0, float(value)), self.recording.duration)
                self._anchor = time.monotonic()

    def actions(self) -> PlaybackActions:
        """The page's playback controls bound to this clock."""
        return PlaybackActions(self.recording.duration, self.play, self.speed, self.seek,
                               self.position, self.playing)

    # -- frames ---------------------------------------------------------------------------
    def frame(self) -> Frame | None:
        """The recorded state at the playback time."""
        if not len(self.recording.run):
            return None
        at = self.position()
        k = max(0, int(np.searchsorted(self._t, at, side="right")) - 1)
        theta = float(self._columns["theta"][k])
        if not math.isfinite(theta):
            theta = 0.0
        tip = float(self._columns["tip_measured"][k])
        rec = self.recording
        if rec.profile_t is not None:
            j = max(0, int(np.searchsorted(rec.profile_t, at, side="right")) - 1)
            ws, from_profile = rec.profile_w[j], True
        else:
            shape = first_mode_shape(np.linspace(0.0, 1.0, MODE_SHAPE_NODES))
            ws, from_profile = (tip if math.isfinite(tip) else 0.0) * shape, False
        xs = node_positions(self.hub_radius, self.length, ws.size - 1)
        plots = None
        if at != self._last_position:
            grid = np.linspace(at - self.window, at, PLOT_POINTS)
            plots = PlotData(grid, {key: np.where(grid <= at, sample_hold(self._t, v, grid),
                                                  math.nan)
                                    for key, v in self._columns.items()})
            self._last_position = at
        return Frame(float(self._t[k]), theta, xs, ws, from_profile,
                     tip if math.isfinite(tip) else None, plots,
                     topics.PROFILE if from_profile else topics.JOINT_STATES)

    def status(self) -> str:
        """The status line: the recording, the time, the speed, the link's source."""
        rec = self.recording
        state = "playing" if self.playing() else "paused"
        link = ("link from beam/deflection" if rec.profile_t is not None else
                "**no beam/deflection in the recording**: link drawn from the tip deflection "
                "with the first mode shape")
        return (f"recording `{rec.run.source}` · t = {self.position():.2f} / "
                f"{rec.duration:.2f} s · speed {self._speed:g}x · {state} · {link}")
