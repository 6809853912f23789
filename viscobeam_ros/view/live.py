"""The numbers behind ``viscobeam view``: the bent link in the hub's plane, the first mode
shape, and the plots' bounded, decimated histories.

ROS-free and browser-free: the page (:mod:`viscobeam_ros.viz.page`) draws each :class:`Frame`
that the ROS node (:mod:`viscobeam_ros.ros.view_node`) or a recording
(:mod:`viscobeam_ros.viz.playback`) makes; what the page shows: docs/view.md.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

#: First root of the clamped-free beam's frequency equation ``1 + cos(b) cosh(b) = 0``.
FIRST_MODE_BETA = 1.8751040687119611
#: Seconds of the scrolling plots by default, and the longest window allowed.
PLOT_WINDOW = 10.0
MAX_PLOT_WINDOW = 120.0
#: Points per plotted series (the plots are decimated to this many, whatever the rate).
PLOT_POINTS = 200
#: Samples kept per plot window and series: twice the plotted points (a sample is kept
#: only if it is at least ``window / KEPT_PER_WINDOW`` s after the last one kept).
KEPT_PER_WINDOW = 2 * PLOT_POINTS
#: A stamp this far (s) before the newest one means a new run (a restarted simulator):
#: the histories start again.
RESTART_BACKSTEP = 0.5
#: The plotted series, in the order of :meth:`History.series`: (key, label, unit).
SERIES = (("theta", "hub angle", "rad"), ("reference", "reference", "rad"),
          ("omega", "hub rate", "rad/s"), ("tip_measured", "tip (measured)", "mm"),
          ("tip_true", "tip (true)", "mm"), ("voltage", "voltage command", "V"),
          ("current", "motor current", "A"))
#: Millimetres per metre (the tip plots are in mm).
MM_PER_M = 1000.0
#: When the live view reads the simulator's per-tick sensor topics (``--measured``): while
#: another node subscribes to them (the simulator publishes them then anyway), or always.
MEASURED_SHARED, MEASURED_ALWAYS = "shared", "always"


def first_mode_shape(xi: np.ndarray) -> np.ndarray:
    """First mode shape of a clamped-free uniform beam, scaled to 1 at the free end.

    ``phi(xi) = cosh(b xi) - cos(b xi) - s (sinh(b xi) - sin(b xi))`` with ``b`` =
    :data:`FIRST_MODE_BETA` and ``s = (cosh b + cos b) / (sinh b + sin b)``, divided by its
    value at ``xi = 1``.

    Parameters
    ----------
    xi : ndarray
        Position along the link over its length, 0 (root) to 1 (tip), dimensionless.

    Returns
    -------
    ndarray
        The shape at ``xi`` (0 and flat at the root, 1 at the tip), dimensionless.
    """
    b = FIRST_MODE_BETA
    s = (math.cosh(b) + math.cos(b)) / (math.sinh(b) + math.sin(b))
    bx = b * np.asarray(xi, dtype=float)
    shape = np.cosh(bx) - np.cos(bx) - s * (np.sinh(bx) - np.sin(bx))
    tip = math.cosh(b) - math.cos(b) - s * (math.sinh(b) - math.sin(b))
    return shape / tip


def node_positions(hub_radius: float, length: float, segments: int) -> np.ndarray:
    """Distances of the ``segments + 1`` finite-difference nodes from the hub axis, m.

    Node ``i`` at ``r + i L / n`` (docs/simulator.md, "Deflection profile").
    """
    return hub_radius + length * np.arange(segments + 1) / segments


def link_points(xs: np.ndarray, ws: np.ndarray, theta: float, scale: float = 1.0
                ) -> np.ndarray:
    """The bent link in the hub's plane: node ``i`` at ``R(theta) (x_i, scale w_i)``.

    Parameters
    ----------
    xs, ws : ndarray
        Node distances from the hub axis and their deflections (hub frame), m.
    theta : float
        Hub angle, rad.
    scale : float
        Deflection scale (1: true size), dimensionless.

    Returns
    -------
    ndarray, shape (len(xs), 3)
        World points, m (z = 0: the hub's plane).
    """
    c, s = math.cos(theta), math.sin(theta)
    ws = scale * np.asarray(ws, dtype=float)
    xs = np.asarray(xs, dtype=float)
    return np.column_stack((c * xs - s * ws, s * xs + c * ws, np.zeros(xs.size)))


def segments_of(points: np.ndarray) -> np.ndarray:
    """Consecutive points as line segments, shape ``(N - 1, 2, 3)``."""
    return np.stack((points[:-1], points[1:]), axis=1)


def sample_hold(t: np.ndarray, v: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The last value of ``v`` (at increasing times ``t``) at or before each ``grid`` time;
    ``nan`` before the first sample (decimates and aligns a series onto the plot's axis)."""
    if t.size == 0:
        return np.full(grid.size, math.nan)
    index = np.searchsorted(t, grid, side="right") - 1
    out = v[np.clip(index, 0, t.size - 1)].astype(float)
    out[index < 0] = math.nan
    return out


class Channel:
    """One plotted quantity: a ring of (stamp, value) pairs, at most one per spacing.

    Parameters
    ----------
    capacity : int
        Samples kept.
    spacing : float
        Least stamp difference between two kept samples, s (the decimation at insertion:
        a 1 kHz topic costs a comparison per message and the memory of ``capacity``).
    """

    def __init__(self, capacity: int, spacing: float) -> None:
        self._t = np.zeros(capacity)
        self._v = np.zeros(capacity)
        self.spacing = spacing
        self.count = 0  # samples kept since the last clear
        self.received = 0  # samples offered since the last clear

    def clear(self) -> None:
        """Forget every sample."""
        self.count = self.received = 0

    def append(self, stamp: float, value: float) -> None:
        """Offer a sample (kept if ``spacing`` after the last kept one, and finite)."""
        self.received += 1
        if not math.isfinite(value) or not math.isfinite(stamp):
            return
        cap = self._t.size
        if self.count and stamp - self._t[(self.count - 1) % cap] < self.spacing:
            return
        self._t[self.count % cap] = stamp
        self._v[self.count % cap] = value
        self.count += 1

    @property
    def last(self) -> float:
        """Stamp of the newest kept sample, s (``-inf``: none)."""
        return float(self._t[(self.count - 1) % self._t.size]) if self.count else -math.inf

    def wants(self, stamp: float) -> bool:
        """Whether :meth:`append` would keep a sample at ``stamp`` (s): decode only then."""
        last = self.last
        return not self.count or stamp - last >= self.spacing or stamp < last

    def ordered(self) -> tuple[np.ndarray, np.ndarray]:
        """Kept stamps and values, oldest first (copies)."""
        cap = self._t.size
        if self.count <= cap:
            return self._t[:self.count].copy(), self._v[:self.count].copy()
        start = self.count % cap
        return (np.concatenate((self._t[start:], self._t[:start])),
                np.concatenate((self._v[start:], self._v[:start])))


@dataclass(frozen=True)
class PlotData:
    """The plots of one redraw: a time axis and one array per :data:`SERIES` key."""

    t: np.ndarray
    values: dict[str, np.ndarray]


class History:
    """The scrolling plots' samples of a live run (thread-safe: ROS callbacks append, the
    redraw reads).

    Parameters
    ----------
    window : float
        Seconds shown, s.
    points : int
        Points per plotted series.
    """

    def __init__(self, window: float = PLOT_WINDOW, points: int = PLOT_POINTS) -> None:
        self.window = window
        self.points = points
        spacing = window / KEPT_PER_WINDOW
        self.channels = {key: Channel(KEPT_PER_WINDOW + 2, spacing) for key, _, _ in SERIES}
        self.newest = -math.inf  # newest stamp appended, s
        self.restarts = 0
        self._lock = threading.Lock()

    def append(self, key: str, stamp: float, value: float) -> None:
        """Add a sample of series ``key`` at ``stamp`` (s); a stamp more than
        :data:`RESTART_BACKSTEP` before the newest starts the histories again."""
        with self._lock:
            if stamp < self.newest - RESTART_BACKSTEP:
                for channel in self.channels.values():
                    channel.clear()
                self.newest = -math.inf
                self.restarts += 1
            if stamp > self.newest:
                self.newest = stamp
            self.channels[key].append(stamp, value)

    def plot(self, end: float | None = None) -> PlotData:
        """The series on a common axis of :attr:`points` times over the last
        :attr:`window` s up to ``end`` (default: the newest stamp)."""
        with self._lock:
            data = {key: channel.ordered() for key, channel in self.channels.items()}
            newest = self.newest
        end = newest if end is None else end
        if not math.isfinite(end):
            end = 0.0
        grid = np.linspace(end - self.window, end, self.points)
        return PlotData(grid, {key: sample_hold(t, v, grid) for key, (t, v) in data.items()})


@dataclass(frozen=True)
class Frame:
    """What one redraw shows.

    Attributes
    ----------
    stamp : float
        Stamp of the drawn hub angle (``beam/joint_states`` or ``joint_states``), s.
    theta : float
        Hub angle, rad.
    xs, ws : ndarray
        Node distances from the hub axis and deflections, m.
    from_profile : bool
        ``ws`` is a deflection profile (else the tip deflection spread by the first mode
        shape).
    tip_measured : float or None
        Measured tip deflection, m.
    plots : PlotData or None
        The plots (``None``: unchanged since the last frame).
    source : str
        The topic of the drawn stamp and profile, for the page's label.
    """

    stamp: float
    theta: float
    xs: np.ndarray
    ws: np.ndarray
    from_profile: bool
    tip_measured: float | None
    plots: PlotData | None
    source: str


class FrameSource(Protocol):
    """What the page draws from: the ROS graph or a recording."""

    def frame(self) -> Frame | None:
        """The newest frame (``None``: nothing received yet)."""

    def status(self) -> str:
        """The status lines (markdown)."""


@dataclass
class LiveActions:
    """The live controls; each returns the one line to show under the controls."""

    reset: Callable[[], str]
    pause: Callable[[bool], str]
    step: Callable[[], str]
    reference: Callable[[float], str]
    voltage: Callable[[float | None], str]
    voltage_limit: float = 12.0


@dataclass
class PlaybackActions:
    """The playback controls of a recording."""

    duration: float
    play: Callable[[bool], None]
    speed: Callable[[float], None]
    seek: Callable[[float], None]
    position: Callable[[], float]
    playing: Callable[[], bool]
