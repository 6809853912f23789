"""Input shapers (ZV, ZVD, EI, 2-hump EI) and the shaped hub reference, ROS-free.

A shaper is a train of impulses ``A_i`` at ``t_i`` (``sum A_i = 1``); convolved with a
reference it cancels the residual vibration of the modes it was designed for.
:func:`design` builds one from modes (:class:`ShaperMode`: frequency and damping, from the
model's state space with :func:`model_modes`, or given by hand), convolving one shaper per
mode; :meth:`Shaper.residual` is the residual-vibration (sensitivity) curve and
:meth:`Shaper.insensitivity` the band where it stays under a tolerance;
:class:`ShapedReference` filters a controller's reference.  Formulas, sources and the ROS
interface: docs/control.md, "Input shaping".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..model import statespace
from ..model.parameters import ArmParameters, ParameterError, ParameterSpec
from ..model.system import ArmSystem
from .trajectory import ReferenceSample, Trajectory

#: Shaper names of the ``shaper`` parameter and ``--shaper`` / ``--type``.
NONE = "none"
SHAPER_TYPES = (NONE, "zv", "zvd", "ei", "ei2")
#: Default vibration tolerance V of the EI shapers and of the insensitivity, fraction of the
#: unshaped residual vibration (5 %, Singhose's usual choice).
DEFAULT_TOLERANCE = 0.05
#: Largest tolerance accepted (the EI fit's range; a larger V is no longer "insensitive").
MAX_TOLERANCE = 0.15
#: Damping range of Singhose's curve fits for damped EI and 2-hump EI shapers (the range
#: over which they were fitted, see :func:`ei_impulses`).
FIT_MAX_DAMPING = 0.3
#: The one tolerance of the published damped 2-hump EI fit.
EI2_FIT_TOLERANCE = 0.05
#: Default modes of ``shaper_modes``: the first flexible mode (1-based).
DEFAULT_MODES = "1"
#: Frequency grid of :meth:`Shaper.insensitivity`: points per design frequency and how far
#: the search reaches (fraction of the design frequency) before it is refined by bisection.
BAND_GRID = 4000
BAND_REACH = 1.0
#: The runs under the tolerance that count as the band begin within this fraction of the
#: design frequency (EI's zeros lie ~10 %, 2-hump EI's outer humps ~20 % away).
BAND_CORE = 0.3
#: Imaginary part below which a root of the 2-hump EI band's cubic counts as real.
ROOT_IMAG_TOLERANCE = 1e-9
#: Bisection steps refining each band edge (2^-60 of a grid cell: below float rounding).
BAND_BISECTIONS = 60

#: The ROS / design parameters of the shaper (the controller nodes declare them).
SHAPER_SPECS = (
    ParameterSpec("shaper", NONE, str, "",
                  "input shaper of the hub reference: none, zv, zvd, ei (tolerance "
                  "shaper_tolerance) or ei2 (2-hump EI), designed on the model's modes",
                  choices=SHAPER_TYPES),
    ParameterSpec("shaper_modes", DEFAULT_MODES, str, "",
                  "flexible modes of the model the shaper cancels, 1-based, comma-separated "
                  "(e.g. 1,2): one shaper per mode, convolved; a string (one mode on the "
                  "command line: -p shaper_modes:=\"'2'\")"),
    ParameterSpec("shaper_tolerance", DEFAULT_TOLERANCE, float, "",
                  "vibration tolerance V of the EI shapers (fraction of the unshaped "
                  "residual vibration)", low=0.0, low_open=True, high=MAX_TOLERANCE),
)


@dataclass(frozen=True)
class ShaperMode:
    """One vibration mode a shaper is designed for.

    Attributes
    ----------
    frequency_hz : float
        Undamped natural frequency, Hz (> 0).
    damping : float
        Damping ratio, in [0, 1).
    """

    frequency_hz: float
    damping: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0.0):
            raise ParameterError(f"mode frequency {self.frequency_hz!r} Hz: a shaper needs a "
                                 f"frequency > 0 Hz")
        if not (math.isfinite(self.damping) and 0.0 <= self.damping < 1.0):
            raise ParameterError(f"mode damping {self.damping!r}: a shaper needs an "
                                 f"oscillating mode, damping ratio in [0, 1)")

    @property
    def omega(self) -> float:
        """Undamped natural frequency, rad/s."""
        return 2.0 * math.pi * self.frequency_hz

    @property
    def damped_period(self) -> float:
        """Damped period ``2 pi / (omega sqrt(1 - zeta^2))``, s."""
        return 2.0 * math.pi / (self.omega * math.sqrt(1.0 - self.damping ** 2))

    @property
    def decay(self) -> float:
        """``K = exp(-zeta pi / sqrt(1 - zeta^2))``: the decay over half a damped period."""
        z = self.damping
        return math.exp(-z * math.pi / math.sqrt(1.0 - z * z))


@dataclass(frozen=True)
class Shaper:
    """A train of impulses: amplitudes ``amplitudes[i]`` at ``times[i]`` (s, from 0).

    Attributes
    ----------
    kind : str
        One of :data:`SHAPER_TYPES` (besides ``none``).
    modes : tuple of ShaperMode
        The modes it was designed for.
    times : ndarray
        Impulse times, s, increasing, the first 0.
    amplitudes : ndarray
        Impulse amplitudes (dimensionless, summing to 1).
    tolerance : float
        Vibration tolerance V of its design (EI) and of :meth:`insensitivity`.
    """

    kind: str
    modes: tuple[ShaperMode, ...]
    times: np.ndarray
    amplitudes: np.ndarray
    tolerance: float = DEFAULT_TOLERANCE

    @property
    def duration(self) -> float:
        """Time of the last impulse, s: the delay the shaper adds to a move."""
        return float(self.times[-1])

    def residual(self, frequency_hz: np.ndarray | float, damping: float) -> np.ndarray:
        """Residual vibration of a mode after the impulse train, relative to one unit impulse.

        ``V = exp(-zeta w t_N) |sum_i A_i exp(zeta w t_i) exp(j w_d t_i)|`` (Singer and
        Seering 1990, eq. 5), ``w = 2 pi f``, ``w_d = w sqrt(1 - zeta^2)``: the amplitude of
        the vibration left after the last impulse over that of a single impulse.

        Parameters
        ----------
        frequency_hz : float or ndarray
            Natural frequency of the mode, Hz.
        damping : float
            Its damping ratio, in [0, 1).
        """
        w = 2.0 * math.pi * np.asarray(frequency_hz, dtype=float)[..., None]
        wd = w * math.sqrt(1.0 - damping ** 2)
        t = self.times
        terms = self.amplitudes * np.exp(damping * w * (t - t[-1])) * np.exp(1j * wd * t)
        return np.abs(terms.sum(axis=-1))

    def insensitivity(self, mode: ShaperMode | None = None,
                      tolerance: float | None = None) -> tuple[float, float]:
        """The frequency band around ``mode`` where :meth:`residual` stays <= ``tolerance``.

        Evaluated numerically at the mode's damping on a grid of :data:`BAND_GRID` points per
        design frequency out to :data:`BAND_REACH` of it on either side: on each side the
        outermost run of grid points under the tolerance that begins within
        :data:`BAND_CORE` of the design frequency, its end refined by bisection to float
        precision.  (An EI fit's hump, which may exceed V by the fit's error, ~1 % of V, so
        stays inside the band; another mode's band of a convolved shaper lies beyond the
        core.)

        Parameters
        ----------
        mode : ShaperMode, optional
            The design mode (default the first).
        tolerance : float, optional
            Default :attr:`tolerance`.

        Returns
        -------
        (f_low, f_high) : tuple of float
            Band edges, Hz (``nan`` for an edge beyond the search reach, or both if no
            frequency near the design one is under the tolerance).
        """
        mode = mode or self.modes[0]
        limit = self.tolerance if tolerance is None else tolerance
        f0, zeta = mode.frequency_hz, mode.damping

        def excess(f: float) -> float:
            return float(self.residual(f, zeta)[()]) - limit

        edges = []
        core = int(round(BAND_CORE / BAND_REACH * BAND_GRID))
        for side in (-1.0, 1.0):
            grid = f0 * (1.0 + side * np.linspace(0.0, BAND_REACH, BAND_GRID + 1))
            grid = grid[grid > 0.0]
            under = self.residual(grid, zeta) <= limit
            inside = np.nonzero(under[:core + 1])[0]
            if inside.size == 0:
                return math.nan, math.nan
            end = int(inside[-1])
            while end + 1 < grid.size and under[end + 1]:
                end += 1
            edges.append(math.nan if end + 1 == grid.size
                         else _bisect(excess, float(grid[end]), float(grid[end + 1])))
        return edges[0], edges[1]

    def convolve(self, other: "Shaper") -> "Shaper":
        """The shaper of both in series (impulse times added, amplitudes multiplied)."""
        times = (self.times[:, None] + other.times[None, :]).ravel()
        amps = (self.amplitudes[:, None] * other.amplitudes[None, :]).ravel()
        order = np.argsort(times, kind="stable")
        times, amps = times[order], amps[order]
        # merge coincident impulses (equal times of different pairs)
        keep = np.concatenate(([True], np.diff(times) > 0.0))
        merged = np.add.reduceat(amps, np.nonzero(keep)[0])
        return Shaper(self.kind, self.modes + other.modes, times[keep], merged,
                      self.tolerance)


def _bisect(excess: Callable[[float], float], inside: float, outside: float) -> float:
    """The crossing of ``excess`` between ``inside`` (<= 0) and ``outside`` (> 0)."""
    for _ in range(BAND_BISECTIONS):
        middle = 0.5 * (inside + outside)
        if middle in (inside, outside):
            break
        if excess(middle) > 0.0:
            outside = middle
        else:
            inside = middle
    return 0.5 * (inside + outside)


# -- the closed forms ------------------------------------------------------------------------
def zv_impulses(mode: ShaperMode) -> tuple[list[float], list[float]]:
    """ZV shaper (Singer and Seering 1990): exact for any damping.

    ``A = [1, K] / (1 + K)`` at ``t = [0, T_d / 2]``, ``K = exp(-zeta pi / sqrt(1 -
    zeta^2))``, ``T_d`` the damped period: zero residual vibration at the mode.
    """
    k, half = mode.decay, mode.damped_period / 2.0
    return [0.0, half], [1.0 / (1.0 + k), k / (1.0 + k)]


def zvd_impulses(mode: ShaperMode) -> tuple[list[float], list[float]]:
    """ZVD shaper (Singer and Seering 1990): exact for any damping.

    ``A = [1, 2K, K^2] / (1 + K)^2`` at ``t = [0, T_d / 2, T_d]``: zero residual vibration
    and zero derivative of it with respect to the frequency at the mode.
    """
    k, half = mode.decay, mode.damped_period / 2.0
    s = (1.0 + k) ** 2
    return [0.0, half, 2.0 * half], [1.0 / s, 2.0 * k / s, k * k / s]


def ei_impulses(mode: ShaperMode, tolerance: float) -> tuple[list[float], list[float]]:
    """Extra-insensitive (EI) shaper: residual ``tolerance`` at the mode, zero either side.

    Undamped (``zeta = 0``) the closed form is exact (Singhose, Seering and Singer 1994,
    "Residual vibration reduction using vector diagrams to generate shaping inputs", ASME
    J. Mech. Des. 116): ``A = [(1 + V) / 4, (1 - V) / 2, (1 + V) / 4]`` at ``t = [0, T / 2,
    T]``.  Damped, Singhose's curve fits in ``V`` and ``zeta`` (same paper; as tabulated in
    Singhose 1997, "Command generation for flexible systems", MIT thesis): ``A_1, A_3`` and
    ``t_2 / T_d`` quadratic/cubic in ``zeta``, ``t_3 = T_d``; a fit, valid for ``0 <= zeta <=``
    :data:`FIT_MAX_DAMPING` and ``V <=`` :data:`MAX_TOLERANCE` (refused outside).
    """
    z, v, period = mode.damping, tolerance, mode.damped_period
    if z == 0.0:
        return [0.0, period / 2.0, period], [(1 + v) / 4, (1 - v) / 2, (1 + v) / 4]
    _check_fit_range("ei", z)
    a1 = 0.24968 + 0.24961 * v + (0.80008 + 1.23328 * v) * z + (0.49599 + 3.17316 * v) * z * z
    a3 = 0.25149 + 0.21474 * v + (-0.83249 + 1.41498 * v) * z + (0.85181 - 4.90094 * v) * z * z
    t2 = (0.4999 + (0.46159 + 8.57843 * v) * v * z + (4.26169 - 108.644 * v) * v * z * z
          + (1.75601 + 336.989 * v) * v * z ** 3)
    return [0.0, t2 * period, period], [a1, 1.0 - a1 - a3, a3]


#: Singhose's damped 2-hump EI fit (V = 5 %): per impulse, the coefficients of the
#: amplitude and of ``t_i f`` (f the undamped frequency in Hz) as cubics in ``zeta``
#: (Singhose, Porter, Tuttle and Singer 1997, "Vibration reduction using multi-hump input
#: shapers", ASME J. Dyn. Syst. Meas. Control 119; the coefficients as Klipper's
#: ``shaper_defs.py`` uses them).
_EI2_FIT_AMPLITUDES = ((0.16054, 0.76699, 2.26560, -1.22750),
                       (0.33911, 0.45081, -2.58080, 1.73650),
                       (0.34089, -0.61533, -0.68765, 0.42261),
                       (0.15997, -0.60246, 1.00280, -0.93145))
_EI2_FIT_TIMES = ((0.0, 0.0, 0.0, 0.0),
                  (0.49890, 0.16270, -0.54262, 6.16180),
                  (0.99748, 0.18382, -1.58270, 8.17120),
                  (1.49920, -0.09297, -0.28338, 1.85710))


def ei2_impulses(mode: ShaperMode, tolerance: float) -> tuple[list[float], list[float]]:
    """2-hump EI shaper: zero residual at the mode, humps of height ``tolerance`` either side.

    Undamped the closed form is exact (Singhose et al. 1997, see
    :data:`_EI2_FIT_AMPLITUDES`): ``A_1 = A_4 = (3 X^2 + 2 X + 3 V^2) / (16 X)``, ``A_2 =
    A_3 = 1/2 - A_1``, ``X = (V^2 (sqrt(1 - V^2) + 1))^(1/3)``, at ``t = [0, 1/2, 1, 3/2] T``.
    Damped, the published cubic fits in ``zeta`` (for V = 5 % only, valid for ``0 <= zeta
    <=`` :data:`FIT_MAX_DAMPING`; refused otherwise), the amplitudes scaled to sum to 1
    (the fit's sum to within ~1e-3: a shaper of any other gain would leave a steady-state
    error).
    """
    z, v, period = mode.damping, tolerance, mode.damped_period
    if z == 0.0:
        x = (v * v * (math.sqrt(1.0 - v * v) + 1.0)) ** (1.0 / 3.0)
        a1 = (3 * x * x + 2 * x + 3 * v * v) / (16 * x)
        return ([0.0, period / 2, period, 1.5 * period], [a1, 0.5 - a1, 0.5 - a1, a1])
    _check_fit_range("ei2", z)
    if v != EI2_FIT_TOLERANCE:
        raise ParameterError(f"shaper ei2: a damped mode (damping {z:g}) needs tolerance "
                             f"{EI2_FIT_TOLERANCE:g} (the published fit's); got {v:g}")
    powers = z ** np.arange(4)
    amps = [float(np.dot(c, powers)) for c in _EI2_FIT_AMPLITUDES]
    total = sum(amps)  # the fit's amplitudes sum to 1 within ~1e-3: made exactly 1
    amps = [a / total for a in amps]
    times = [float(np.dot(c, powers)) / mode.frequency_hz for c in _EI2_FIT_TIMES]
    return times, amps


def _check_fit_range(kind: str, damping: float) -> None:
    if damping > FIT_MAX_DAMPING:
        raise ParameterError(f"shaper {kind}: mode damping {damping:g} is beyond the range of "
                             f"Singhose's curve fits (damping <= {FIT_MAX_DAMPING:g}); use zv "
                             f"or zvd (exact for any damping)")


_IMPULSES = {"zv": lambda mode, v: zv_impulses(mode), "zvd": lambda mode, v: zvd_impulses(mode),
             "ei": ei_impulses, "ei2": ei2_impulses}


def design(kind: str, modes: Sequence[ShaperMode],
           tolerance: float = DEFAULT_TOLERANCE) -> Shaper | None:
    """The shaper ``kind`` for ``modes`` (one per mode, convolved); ``None`` for ``none``.

    Raises
    ------
    ParameterError
        For an unknown kind, no mode, a tolerance out of (0, :data:`MAX_TOLERANCE`] or a
        mode outside a fit's range (one line naming it).
    """
    if kind not in SHAPER_TYPES:
        raise ParameterError(f"shaper {kind!r} is not one of {', '.join(SHAPER_TYPES)}")
    if kind == NONE:
        return None
    if not modes:
        raise ParameterError(f"shaper {kind}: no mode to design for")
    if not (math.isfinite(tolerance) and 0.0 < tolerance <= MAX_TOLERANCE):
        raise ParameterError(f"shaper tolerance {tolerance!r}: allowed > 0 and <= "
                             f"{MAX_TOLERANCE:g}")
    shaper = None
    for mode in modes:
        times, amps = _IMPULSES[kind](mode, tolerance)
        one = Shaper(kind, (mode,), np.array(times, dtype=float), np.array(amps, dtype=float),
                     tolerance)
        shaper = one if shaper is None else shaper.convolve(one)
    return shaper


def closed_form_insensitivity(kind: str, tolerance: float = DEFAULT_TOLERANCE
                              ) -> tuple[float, float]:
    """Band edges ``(f_low, f_high) / f`` where the undamped shaper's residual <= tolerance.

    From the residual as a function of ``r = f / f_design`` (undamped, exact): ZV
    ``|cos(pi r / 2)|``; ZVD ``cos^2(pi r / 2)``; EI ``|(1 - V) / 2 + (1 + V) / 2 cos(pi
    r)|``; 2-hump EI ``|2 A_1 cos(3 u) + 2 A_2 cos u|``, ``u = pi r / 2``, whose edges are
    roots of the cubic ``8 A_1 c^3 + (2 A_2 - 6 A_1) c = +-V`` in ``c = cos u``.
    """
    v = tolerance
    if kind == "zv":
        low = 2.0 / math.pi * math.acos(v)
    elif kind == "zvd":
        low = 2.0 / math.pi * math.acos(math.sqrt(v))
    elif kind == "ei":
        low = math.acos((3 * v - 1) / (1 + v)) / math.pi
    elif kind == "ei2":
        amps = ei2_impulses(ShaperMode(1.0, 0.0), v)[1]
        a1, a2 = amps[0], amps[1]
        # g(c) = 8 A_1 c^3 + (2 A_2 - 6 A_1) c falls from 0 at c = 0 (the design frequency)
        # to its hump -V, back through 0 (the outer zero) and up to 1 at c = 1 (r = 0): the
        # band's edge is the largest root of g(c) = +V in (0, 1]
        roots = [c.real for c in np.roots([8 * a1, 0.0, 2 * a2 - 6 * a1, -v])
                 if abs(c.imag) < ROOT_IMAG_TOLERANCE and 0.0 < c.real <= 1.0]
        low = 2.0 / math.pi * math.acos(max(roots))
    else:
        raise ParameterError(f"shaper {kind!r} has no closed-form insensitivity")
    return low, 2.0 - low


# -- modes of the model ----------------------------------------------------------------------
def model_modes(params: ArmParameters) -> list[ShaperMode]:
    """The oscillating flexible modes of the motor-driven arm at rest, lowest first.

    From :func:`~viscobeam_ros.model.statespace.modal_summary` of the linearised model (the
    modes ``viscobeam statespace`` prints): frequency ``|lambda| / 2 pi`` and damping ratio.
    """
    system = ArmSystem(params, drive="motor")
    modes = statespace.modal_summary(statespace.linearize(system))
    return [ShaperMode(m.frequency_hz, m.damping_ratio) for m in modes if m.oscillatory
            and 0.0 <= m.damping_ratio < 1.0]


def parse_mode_numbers(text: str) -> list[int]:
    """``"1,2"`` as ``[1, 2]``: 1-based mode numbers, distinct.

    Raises
    ------
    ParameterError
        For anything but comma-separated integers >= 1 (the message says what is accepted).
    """
    numbers = []
    for item in str(text).split(","):
        item = item.strip()
        if not item.isdigit() or int(item) < 1:
            raise ParameterError(f"shaper modes {text!r}: expected mode numbers >= 1 separated "
                                 f"by commas, e.g. 1 or 1,2")
        if int(item) in numbers:
            raise ParameterError(f"shaper modes {text!r}: mode {item} is given twice")
        numbers.append(int(item))
    return numbers


def select_modes(available: Sequence[ShaperMode], numbers: Sequence[int]) -> list[ShaperMode]:
    """The modes ``numbers`` (1-based) of ``available``.

    Raises
    ------
    ParameterError
        For a mode the model does not have (naming how many it has).
    """
    missing = [n for n in numbers if n > len(available)]
    if missing:
        raise ParameterError(f"shaper modes: the model has {len(available)} oscillating "
                             f"flexible mode(s), no mode {missing[0]}")
    return [available[n - 1] for n in numbers]


def shaper_for_model(params: ArmParameters, kind: str, modes: str = DEFAULT_MODES,
                     tolerance: float = DEFAULT_TOLERANCE) -> Shaper | None:
    """:func:`design` on the model's modes ``modes`` (``"1,2"``); ``None`` for ``none``.

    Raises
    ------
    ParameterError
        As :func:`design`, :func:`parse_mode_numbers` and :func:`select_modes`.
    """
    if kind not in SHAPER_TYPES:
        raise ParameterError(f"shaper {kind!r} is not one of {', '.join(SHAPER_TYPES)}")
    if kind == NONE:
        return None
    numbers = parse_mode_numbers(modes)
    return design(kind, select_modes(model_modes(params), numbers), tolerance)


# -- the shaped reference --------------------------------------------------------------------
class ShapedReference:
    """The reference a controller was given, through a shaper: ``sum_i A_i r(t - t_i)``.

    The commanded reference ``r`` is a history of segments, each a constant hub angle or a
    :class:`~viscobeam_ros.control.trajectory.Trajectory`, in force from its start time on;
    the shaped sample (angle and its derivatives, all linear in ``r``) sums the history's
    samples at the impulse times before ``t``.  Segments no impulse can reach any more are
    dropped.

    Parameters
    ----------
    shaper : Shaper
        The impulse train.
    initial : float
        Hub angle in force before the first segment, rad.
    """

    def __init__(self, shaper: Shaper, initial: float) -> None:
        self.shaper = shaper
        self._segments: list[tuple[float, float | Trajectory]] = [(-math.inf, float(initial))]

    def switch(self, t: float, source: float | Trajectory) -> None:
        """From ``t`` (s) on the commanded reference is ``source`` (rad, or a trajectory)."""
        self._segments.append((float(t), source))

    def _raw(self, t: float) -> ReferenceSample:
        source = self._segments[0][1]
        for begin, item in self._segments:
            if begin > t:
                break
            source = item
        if isinstance(source, float):
            return ReferenceSample(source)
        return source.sample(t)

    def sample(self, t: float) -> ReferenceSample:
        """The shaped reference at ``t``, s (angle rad and its first three derivatives)."""
        parts = np.zeros(4)
        for a, ti in zip(self.shaper.amplitudes, self.shaper.times):
            r = self._raw(t - ti)
            parts += a * np.array((r.theta, r.theta_dot, r.theta_ddot, r.theta_dddot))
        oldest = t - self.shaper.duration
        while len(self._segments) > 1 and self._segments[1][0] <= oldest:
            self._segments.pop(0)
        return ReferenceSample(*(float(p) for p in parts))
