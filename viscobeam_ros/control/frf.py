"""Frequency response from a recorded run: the H1 estimate with its coherence, the model's
response from its state space, and modal frequencies and damping ratios from the peaks.

ROS-free; ``viscobeam frf`` (:mod:`viscobeam_ros.cli.frf`) reads the run and writes the
table and figure.  The estimator and the modal fit: docs/identification.md, "Excitation and
frequency response".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import scipy.signal

from ..model import statespace
from ..model.system import ArmSystem
from ..errors import InvalidInputError

#: Channels of the response, from the voltage command: column -> (what, unit of H).
CHANNELS = {"theta": ("hub angle", "rad/V"), "omega": ("hub rate", "rad/(s V)"),
            "tip_deflection": ("tip deflection", "m/V"), "current": ("current", "A/V")}
#: The channel whose peaks give the modes (the link's own deflection).
MODE_CHANNEL = "tip_deflection"
#: Fewest samples per Welch segment and fewest segments of a run.
MIN_SEGMENT_SAMPLES = 64
#: Default Welch segments of a run (50 % overlap: ``2 * DEFAULT_SEGMENTS - 1`` averages):
#: 20 s of a 60 s chirp, long against the ringing of the lab arm's first mode (1 / (zeta
#: omega) = 3.4 s), five averages for the coherence (docs/benchmarks.md, FRF).
DEFAULT_SEGMENTS = 3
#: Without a band given, the band is where the input's spectrum is above this fraction of
#: its peak (-13 dB).  A sweep's first and last seconds lie under the tapered ends of the
#: first and last Welch segments, so their frequencies fall below it though excited: give
#: the excitation's band instead (docs/identification.md, "Excitation and frequency
#: response").
BAND_FLOOR = 0.05
#: A given band's ends are matched to the estimate's frequencies within this fraction of
#: the resolution.
BAND_SLACK = 1e-6
#: A peak must stand this many times above its surroundings on the magnitude (prominence
#: of ``log10 |H|``: a factor of 10 ** 0.1 = 1.26; the lab arm's second mode stands 1.5
#: above the tip's response below it, its antiresonance close above).
PEAK_PROMINENCE = 0.1
#: Peaks are looked for this fraction of the band inside its ends, where a sweep's start
#: and end ripple the estimate.
EDGE_MARGIN = 0.1
#: The modal fit uses the full-record points within this fraction of the peak's frequency
#: (about 1.6 half-power bandwidths of the lab arm's first mode, 0.9 of its second), at
#: least :data:`MIN_FIT_POINTS`.
FIT_HALF_WIDTH = 0.05
MIN_FIT_POINTS = 7
#: Degree of the modal fit's numerator: the mode and a cubic in ``s`` for the neighbours'
#: share, which curves across the window (the lab arm's second mode sits on the slope of an
#: antiresonance just above it).  With degree 3 (the mode and a line) the fit of the
#: model's exact response read that mode's damping 8.4 % high; with 5, 0.08 %
#: (test/control/test_frf.py).
NUMERATOR_DEGREE = 5
#: Sanathanan-Koerner iterations of the rational fit (each reweights Levy's linear fit by
#: the previous denominator; three settle to the fourth digit).
FIT_ITERATIONS = 5


class FrfError(InvalidInputError):
    """A run cannot give a frequency response (no command, too short, constant input)."""


class BandError(FrfError):
    """The band asked for does not fit the run (beyond its Nyquist frequency, or narrower
    than its resolution)."""


@dataclass(frozen=True)
class FrequencyResponse:
    """An estimated (or modelled) frequency response from the voltage command.

    Attributes
    ----------
    frequency : ndarray
        Frequencies, Hz.
    response : dict of str to ndarray
        Complex ``H(f)`` per channel of :data:`CHANNELS` (units there).
    coherence : dict of str to ndarray
        Magnitude-squared coherence per channel (empty for a model).
    segment : float
        Welch segment length, s (0 for a model).
    averages : int
        Segments averaged (0 for a model).
    """

    frequency: np.ndarray
    response: dict[str, np.ndarray]
    coherence: dict[str, np.ndarray]
    segment: float = 0.0
    averages: int = 0


@dataclass(frozen=True)
class ModalEstimate:
    """One mode from a peak of the response.

    Attributes
    ----------
    frequency_hz : float
        Undamped natural frequency, Hz.
    damping_ratio : float
        Damping ratio.
    peak_hz : float
        Frequency of the peak in the estimate, Hz.
    points : int
        Points of the estimate the fit used.
    """

    frequency_hz: float
    damping_ratio: float
    peak_hz: float
    points: int


def h1_estimate(voltage: np.ndarray, outputs: Mapping[str, np.ndarray], dt: float,
                segment: float | None = None,
                band: tuple[float, float] | None = None) -> FrequencyResponse:
    """The H1 estimate ``H = P_uy / P_uu`` (Welch, Hann window, 50 % overlap, linear
    detrend per segment: ``scipy.signal.csd`` and ``welch``) and the coherence
    ``|P_uy|^2 / (P_uu P_yy)`` from ``voltage`` (V) to each output.

    Parameters
    ----------
    voltage : ndarray
        The command as applied, one sample per ``dt``.
    outputs : mapping of str to ndarray
        Measured channels (keys of :data:`CHANNELS`), the same length; a channel holding a
        non-finite value is left out.
    dt : float
        Sample interval, s.
    segment : float, optional
        Segment length, s (default: the run over :data:`DEFAULT_SEGMENTS`).
    band : (float, float), optional
        The excitation's band, Hz: the estimate is given at the frequencies in
        ``[band[0], band[1]]`` (default: where the input's spectrum is above
        :data:`BAND_FLOOR` of its peak).

    Raises
    ------
    FrfError
        For a command that is not finite or constant, a run too short for one segment of
        :data:`MIN_SEGMENT_SAMPLES`, or a segment longer than the run; :class:`BandError`
        for a band not within ``(0, 1 / (2 dt)]`` or without a frequency of the estimate.
    """
    u = np.asarray(voltage, dtype=float)
    if u.size < MIN_SEGMENT_SAMPLES or not np.all(np.isfinite(u)):
        raise FrfError(f"the voltage command needs at least {MIN_SEGMENT_SAMPLES} finite "
                       f"samples, got {u.size}" + ("" if np.all(np.isfinite(u)) else
                                                   " with gaps (nan)"))
    if np.ptp(u) == 0.0:
        raise FrfError("the voltage command is constant: it excites nothing")
    n = u.size
    per = n // DEFAULT_SEGMENTS if segment is None else int(round(segment / dt))
    if per < MIN_SEGMENT_SAMPLES or per > n:
        raise FrfError(f"a segment of {per} samples ({per * dt:g} s) for a run of {n} "
                       f"samples ({n * dt:g} s): it needs {MIN_SEGMENT_SAMPLES} to {n}")
    fs = 1.0 / dt
    kw = dict(fs=fs, window="hann", nperseg=per, noverlap=per // 2, detrend="linear")
    freq, puu = scipy.signal.welch(u, **kw)
    response, coherence = {}, {}
    for name, values in outputs.items():
        y = np.asarray(values, dtype=float)
        if y.shape != u.shape or not np.all(np.isfinite(y)):
            continue
        _, puy = scipy.signal.csd(u, y, **kw)
        _, pyy = scipy.signal.welch(y, **kw)
        with np.errstate(divide="ignore", invalid="ignore"):
            response[name] = puy / puu
            coherence[name] = np.where(pyy > 0, np.abs(puy) ** 2 / (puu * pyy), 0.0)
    averages = 1 + (n - per) // (per - per // 2)
    keep = _band_mask(freq, puu, band, fs / 2)
    return FrequencyResponse(freq[keep], {k: v[keep] for k, v in response.items()},
                             {k: v[keep] for k, v in coherence.items()}, per * dt, averages)


def full_record_response(voltage: np.ndarray, outputs: Mapping[str, np.ndarray],
                         dt: float, band: tuple[float, float] | None = None
                         ) -> FrequencyResponse:
    """The ratio of the whole run's cross- and auto-spectra (one segment, rectangular window,
    linear detrend): the finest resolution, ``1 / T``, and no window smoothing, which biases
    the damping of a light mode in a Welch estimate whose segments are not much longer
    than its ringing (docs/identification.md); no averages, so no coherence.  ``band`` as
    in :func:`h1_estimate`."""
    u = np.asarray(voltage, dtype=float)
    kw = dict(fs=1.0 / dt, window="boxcar", nperseg=u.size, detrend="linear")
    freq, puu = scipy.signal.welch(u, **kw)
    response = {}
    for name, values in outputs.items():
        y = np.asarray(values, dtype=float)
        if y.shape == u.shape and np.all(np.isfinite(y)):
            with np.errstate(divide="ignore", invalid="ignore"):
                response[name] = scipy.signal.csd(u, y, **kw)[1] / puu
    keep = _band_mask(freq, puu, band, 0.5 / dt)
    return FrequencyResponse(freq[keep], {k: v[keep] for k, v in response.items()}, {},
                             u.size * dt, 1)


def _band_mask(freq: np.ndarray, puu: np.ndarray, band: tuple[float, float] | None,
               nyquist: float) -> np.ndarray:
    """The frequencies of the estimate: in ``band`` (Hz), or where ``puu`` is above
    :data:`BAND_FLOOR` of its peak; never 0 Hz (each segment's trend was removed)."""
    if band is None:
        keep = puu > BAND_FLOOR * np.max(puu)
    else:
        low, high = band
        if not (0.0 < low < high <= nyquist):
            raise BandError(f"the band {low:g} to {high:g} Hz must have 0 < low < high <= "
                            f"{nyquist:g} Hz (the Nyquist frequency)")
        # a dt read from stamps or a CSV's times is off by rounding: a band end that is a
        # frequency of the estimate stays in
        slack = BAND_SLACK * float(freq[1])
        keep = (freq >= low - slack) & (freq <= high + slack)
    keep[0] = False
    if not np.any(keep):
        where = "" if band is None else f" {band[0]:g} to {band[1]:g} Hz"
        error = FrfError if band is None else BandError
        raise error(f"no frequency of the estimate in the band{where} (resolution "
                    f"{float(freq[1]):g} Hz)")
    return keep


def model_response(system: ArmSystem, frequency: np.ndarray) -> FrequencyResponse:
    """The linear model's ``C (j w I - A)^-1 B + D`` from the voltage at ``frequency`` (Hz),
    linearised at rest (:func:`~viscobeam_ros.model.statespace.linearize`)."""
    outputs = tuple(name for name in CHANNELS if name != "current" or system.drive == "motor")
    model = statespace.linearize(system, outputs=outputs)
    b = model.B[:, 0]
    identity = np.eye(model.n_states)
    values = np.empty((len(outputs), frequency.size), dtype=complex)
    for k, f in enumerate(np.asarray(frequency, dtype=float)):
        x = np.linalg.solve(2j * math.pi * f * identity - model.A, b)
        values[:, k] = model.C @ x + model.D[:, 0]
    return FrequencyResponse(np.asarray(frequency, dtype=float),
                             {name: values[i] for i, name in enumerate(outputs)}, {})


def model_modes(system: ArmSystem) -> list[statespace.Mode]:
    """The oscillatory modes of the model linearised at rest, by frequency."""
    model = statespace.linearize(system)
    return [m for m in statespace.modal_summary(model) if m.damping_ratio < 1.0]


def modes_from_peaks(estimate: FrequencyResponse, fine: FrequencyResponse, count: int,
                     channel: str = MODE_CHANNEL) -> list[ModalEstimate]:
    """The first ``count`` modes from the peaks of ``|H|`` of ``channel``.

    The peaks are those of the Welch estimate (local maxima of ``log10 |H|`` of prominence
    :data:`PEAK_PROMINENCE`, :data:`EDGE_MARGIN` inside the band).  Each is fitted on the
    full-record response ``fine`` (:func:`full_record_response`) within
    :data:`FIT_HALF_WIDTH` of its frequency, with one mode plus the neighbours' share,
    ``H(s) = N(s) / (s^2 + a1 s + a0)`` with ``N`` of degree :data:`NUMERATOR_DEGREE` (the
    mode and a cubic in ``s``), by linear least squares
    (Levy) reweighted by the last denominator (Sanathanan-Koerner): ``f_n = sqrt(a0) /
    2 pi``, ``zeta = a1 / (2 sqrt(a0))``.

    Raises
    ------
    FrfError
        If the channel was not measured.
    """
    if channel not in estimate.response or channel not in fine.response:
        raise FrfError(f"no {CHANNELS[channel][0]} ({channel}) measured: no modes")
    freq = estimate.frequency
    magnitude = np.log10(np.maximum(np.abs(estimate.response[channel]),
                                    np.finfo(float).tiny))
    peaks, _ = scipy.signal.find_peaks(magnitude, prominence=PEAK_PROMINENCE)
    low, high = freq[0] * (1 + EDGE_MARGIN), freq[-1] * (1 - EDGE_MARGIN)
    peaks = [p for p in peaks if low <= freq[p] <= high]
    modes = []
    for peak in peaks[:count]:
        window = _fit_window(fine.frequency, float(freq[peak]))
        fn, zeta = _fit_mode(fine.frequency[window], fine.response[channel][window])
        if math.isfinite(fn) and math.isfinite(zeta):
            modes.append(ModalEstimate(fn, zeta, float(freq[peak]), int(window.size)))
    return modes


def estimated_modes(voltage: np.ndarray, outputs: Mapping[str, np.ndarray], dt: float,
                    count: int, segment: float | None = None,
                    band: tuple[float, float] | None = None) -> list[ModalEstimate]:
    """The first ``count`` modes of a recorded run as ``viscobeam frf`` estimates them: the
    H1 estimate (:func:`h1_estimate`), the full-record response and
    :func:`modes_from_peaks` of the tip deflection.

    Parameters
    ----------
    voltage : ndarray, shape (n,)
        The voltage command, V.
    outputs : mapping of str to ndarray, shape (n,)
        The measured channels (:data:`CHANNELS`); the tip deflection is needed.
    dt : float
        Sample interval, s.
    count : int
        Modes wanted (fewer are returned if the response shows fewer peaks).
    segment : float, optional
        Welch segment, s (default: :func:`h1_estimate`'s).
    band : (float, float), optional
        The excitation's band, Hz (default: :func:`h1_estimate`'s).

    Raises
    ------
    FrfError
        For a run without the tip deflection, or an estimate that cannot be made.
    """
    estimate = h1_estimate(voltage, outputs, dt, segment, band)
    return modes_from_peaks(estimate, full_record_response(voltage, outputs, dt, band), count)


def _fit_window(freq: np.ndarray, peak_hz: float) -> np.ndarray:
    """Indices of the points of ``freq`` within :data:`FIT_HALF_WIDTH` of ``peak_hz`` (at
    least the :data:`MIN_FIT_POINTS` nearest)."""
    inside = np.nonzero(np.abs(freq - peak_hz) <= FIT_HALF_WIDTH * peak_hz)[0]
    if inside.size < MIN_FIT_POINTS:
        inside = np.sort(np.argsort(np.abs(freq - peak_hz))[:MIN_FIT_POINTS])
    return inside


def _fit_mode(freq: np.ndarray, h: np.ndarray) -> tuple[float, float]:
    """``(f_n, zeta)`` of the one-mode rational fit of :func:`modes_from_peaks`."""
    s = 2j * math.pi * freq
    denominator = np.ones(freq.size, dtype=complex)
    scale = 2 * math.pi * float(np.mean(freq))  # scaled s: a well-conditioned problem
    z = s / scale
    a0 = a1 = math.nan
    for _ in range(FIT_ITERATIONS):
        # the mode plus a cubic is N(z) / (z^2 + a1 z + a0) with N = n0 + ... + n5 z^5:
        # h z^2 = -a1 z h - a0 h + n0 + n1 z + ... + n5 z^5, linear in a and n
        columns = np.column_stack([-z * h, -h,
                                   *(z ** k for k in range(NUMERATOR_DEGREE + 1))])
        rhs = h * z ** 2
        w = 1.0 / np.abs(denominator)
        rows = np.vstack([(columns * w[:, None]).real, (columns * w[:, None]).imag])
        target = np.concatenate([(rhs * w).real, (rhs * w).imag])
        solution, *_ = np.linalg.lstsq(rows, target, rcond=None)
        a1, a0 = float(solution[0]), float(solution[1])
        denominator = z ** 2 + a1 * z + a0
    if not a0 > 0:
        return math.nan, math.nan
    wn = math.sqrt(a0) * scale
    return wn / (2 * math.pi), a1 / (2 * math.sqrt(a0))
