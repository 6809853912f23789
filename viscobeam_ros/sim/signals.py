"""Input signals: functions of time giving the input vector, held over each step.

Every signal has a ``drive`` (which actuator it feeds, see
:data:`viscobeam_ros.model.system.DRIVES`) and ``switch_times`` (where it jumps).  How a
signal is sampled and held: docs/model.md; the excitation signals (chirp, PRBS, multisine):
docs/identification.md.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np
import scipy.signal

from ..errors import SignalError

#: An input signal definition or file is not acceptable (the package's :class:`SignalError`).
InputError = SignalError


# -- input signals (functions of time returning the input vector) ---------------------------
@dataclass(frozen=True)
class TorquePulse:
    """Hub torque ``amplitude`` (N m) for ``0 <= t < width`` (s), then zero (Section 5)."""

    amplitude: float
    width: float
    drive = "torque"

    def __call__(self, t: float) -> np.ndarray:
        return np.array([self.amplitude if t < self.width else 0.0])

    def samples(self, times: np.ndarray, dt: float) -> np.ndarray:
        """The held inputs at ``times`` (s), shape (len(times), 1) (vectorised)."""
        return np.where(times < self.width, self.amplitude, 0.0)[:, None]

    @property
    def switch_times(self) -> tuple[float, ...]:
        return (self.width,)


@dataclass(frozen=True)
class VoltageSquare:
    """``+amplitude`` V for ``half_period`` s, then ``-amplitude`` (Section 6), repeating."""

    amplitude: float
    half_period: float
    drive = "motor"

    def __call__(self, t: float) -> np.ndarray:
        phase = math.floor(t / self.half_period + 1e-9)
        return np.array([self.amplitude if phase % 2 == 0 else -self.amplitude, 0.0])

    def samples(self, times: np.ndarray, dt: float) -> np.ndarray:
        """The held inputs at ``times`` (s), shape (len(times), 2) (vectorised)."""
        phase = np.floor(times / self.half_period + 1e-9)
        out = np.zeros((times.size, 2))
        out[:, 0] = np.where(phase % 2 == 0, self.amplitude, -self.amplitude)
        return out

    @property
    def switch_times(self) -> tuple[float, ...]:
        return (self.half_period,)


@dataclass(frozen=True)
class VoltageTable:
    """Piecewise-constant voltage: ``voltage[k]`` from ``times[k]`` until ``times[k+1]``.

    Before ``times[0]`` the voltage is zero; after the last time the last value holds.
    """

    times: np.ndarray
    voltage: np.ndarray
    drive = "motor"

    def __call__(self, t: float) -> np.ndarray:
        k = int(np.searchsorted(self.times, t + 1e-12, side="right")) - 1
        return np.array([self.voltage[k] if k >= 0 else 0.0, 0.0])

    def samples(self, times: np.ndarray, dt: float) -> np.ndarray:
        """The held inputs at ``times`` (s), shape (len(times), 2) (vectorised)."""
        k = np.searchsorted(self.times, times + 1e-12, side="right") - 1
        out = np.zeros((times.size, 2))
        out[:, 0] = np.where(k >= 0, np.asarray(self.voltage, dtype=float)[np.maximum(k, 0)],
                             0.0)
        return out

    @property
    def switch_times(self) -> tuple[float, ...]:
        return tuple(self.times)


@dataclass(frozen=True)
class SpinUpProfile:
    """Prescribed hub motion of Kane, Ryan & Banerjee (1987) (drive ``"prescribed"``).

    ``theta(t) = (W/T) [t^2/2 + (T/2 pi)^2 (cos(2 pi t/T) - 1)]`` for ``t <= T``, then
    ``W (t - T/2)``: the hub spins up smoothly to ``W = omega`` rad/s in ``T = period`` s.
    The input is the hub acceleration; :meth:`held_value` gives its mean over a step, so the
    hub rate is exact at every step point.
    """

    omega: float
    period: float
    drive = "prescribed"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.omega) and math.isfinite(self.period) and self.period > 0):
            raise InputError(f"spin-up needs a finite rate and a period > 0, got "
                             f"{self.omega!r}, {self.period!r}")

    def theta(self, t: float) -> float:
        """Hub angle, rad."""
        w, p = self.omega, self.period
        if t >= p:
            return w * (t - p / 2)
        k = 2 * math.pi / p
        return w / p * (t * t / 2 + (math.cos(k * t) - 1) / (k * k))

    def rate(self, t: float) -> float:
        """Hub rate, rad/s."""
        w, p = self.omega, self.period
        if t >= p:
            return w
        return w / p * (t - p / (2 * math.pi) * math.sin(2 * math.pi * t / p))

    def __call__(self, t: float) -> np.ndarray:
        w, p = self.omega, self.period
        return np.array([w / p * (1 - math.cos(2 * math.pi * t / p)) if t < p else 0.0])

    def held_value(self, t: float, dt: float) -> np.ndarray:
        """Mean hub acceleration over ``[t, t + dt]``, rad/s^2."""
        return np.array([(self.rate(t + dt) - self.rate(t)) / dt])

    @property
    def switch_times(self) -> tuple[float, ...]:
        return ()


# -- excitation signals (identification: docs/identification.md) ---------------------------
#: Width of the input vector of each drive an excitation signal can feed (the motor's
#: second input, the load torque, stays zero).
EXCITATION_WIDTH = {"motor": 2, "torque": 1}
#: Shortest and longest PRBS register (bits): a period of 2^n - 1 bits.
PRBS_MIN_ORDER = 3
PRBS_MAX_ORDER = 24
#: Most lines of a multisine; a longer run holds several whole periods instead.
MULTISINE_MAX_LINES = 2000
#: Grid points per cycle of a multisine's highest line on which its peak is found (the true
#: peak is at most 1 - cos(pi / 64) = 0.12 % above it) and the largest such grid.
MULTISINE_PEAK_GRID = 64
MULTISINE_MAX_GRID = 2 ** 22
#: Times are evaluated in chunks of this many (bounds a multisine's times x lines array to
#: 16 MB).
_CHUNK = 1024


class _Excitation(ABC):
    """Shared protocol of the excitation signals: ``offset + waveform(t)`` on
    ``0 <= t < duration``, zero outside, in the first input of ``drive``."""

    amplitude: float
    duration: float
    offset: float
    drive: str

    def _check_common(self, name: str) -> None:
        if self.drive not in EXCITATION_WIDTH:
            raise InputError(f"{name}: drive must be one of {', '.join(EXCITATION_WIDTH)}, "
                             f"got {self.drive!r}")
        values = (self.amplitude, self.duration, self.offset)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise InputError(f"{name}: amplitude, duration and offset must be finite numbers, "
                             f"got {values!r}")
        if self.duration <= 0:
            raise InputError(f"{name}: duration must be > 0 s, got {self.duration!r}")

    @abstractmethod
    def waveform(self, times: np.ndarray) -> np.ndarray:
        """The signal without its offset at ``times`` (s, within the duration)."""

    def samples(self, times: np.ndarray, dt: float) -> np.ndarray:
        """The held inputs at ``times`` (s), shape (len(times), width of the drive)."""
        times = np.asarray(times, dtype=float).reshape(-1)
        out = np.zeros((times.size, EXCITATION_WIDTH[self.drive]))
        inside = (times >= 0) & (times < self.duration)
        for start in range(0, times.size, _CHUNK):
            part = slice(start, start + _CHUNK)
            chunk = times[part]
            out[part, 0] = np.where(inside[part], self.offset + self.waveform(chunk), 0.0)
        return out

    def __call__(self, t: float) -> np.ndarray:
        return self.samples(np.array([float(t)]), 0.0)[0]

    def value(self, t: float) -> float:
        """The signal at ``t`` (s): V on the motor, N m on the torque drive."""
        return float(self(t)[0])


@dataclass(frozen=True)
class Chirp(_Excitation):
    """Swept sine ``offset + amplitude sin(phi(t))`` from ``f_start`` to ``f_end`` (Hz) over
    ``duration`` (s): linear, ``f(t) = f0 + (f1 - f0) t / T``, or logarithmic,
    ``f(t) = f0 (f1 / f0)^(t / T)`` (``scipy.signal.chirp``); zero outside ``[0, T)``."""

    amplitude: float
    f_start: float
    f_end: float
    duration: float
    log: bool = False
    offset: float = 0.0
    drive: str = "motor"

    def __post_init__(self) -> None:
        self._check_common("chirp")
        if not all(math.isfinite(f) and (f > 0 or (f == 0 and not self.log))
                   for f in (self.f_start, self.f_end)):
            kind = "> 0 Hz (logarithmic)" if self.log else ">= 0 Hz"
            raise InputError(f"chirp: start and end frequency must be finite and {kind}, got "
                             f"{self.f_start!r}, {self.f_end!r}")

    def waveform(self, times: np.ndarray) -> np.ndarray:
        method = "logarithmic" if self.log else "linear"
        if self.log and self.f_start == self.f_end:  # scipy's log sweep needs f0 != f1
            method = "linear"
        # phi = -90 degrees: sin, so the sweep starts at zero without a jump
        return self.amplitude * scipy.signal.chirp(times, self.f_start, self.duration,
                                                   self.f_end, method=method, phi=-90.0)

    def frequency(self, t: float) -> float:
        """Instantaneous frequency at ``t`` (s), Hz (the closed form of the sweep)."""
        f0, f1, T = self.f_start, self.f_end, self.duration
        if self.log:
            return f0 * (f1 / f0) ** (t / T)
        return f0 + (f1 - f0) * t / T

    @property
    def switch_times(self) -> tuple[float, ...]:
        return ()


@dataclass(frozen=True)
class Prbs(_Excitation):
    """Pseudo-random binary sequence: ``offset +/- amplitude``, one bit per ``bit_period``
    (s), from the maximal-length shift register of ``scipy.signal.max_len_seq``.

    ``order`` (bits of the register) sets the period, ``2^order - 1`` bits; by default the
    shortest register whose period covers ``duration``.  ``seed`` picks the register's
    (non-zero) initial state, so another seed gives a shifted sequence.
    """

    amplitude: float
    bit_period: float
    duration: float
    seed: int = 0
    order: int | None = None
    offset: float = 0.0
    drive: str = "motor"

    def __post_init__(self) -> None:
        self._check_common("PRBS")
        if not (math.isfinite(self.bit_period) and self.bit_period > 0):
            raise InputError(f"PRBS: bit period must be a finite number > 0 s, got "
                             f"{self.bit_period!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise InputError(f"PRBS: seed must be an integer >= 0, got {self.seed!r}")
        if self.order is not None and not (
                isinstance(self.order, int) and PRBS_MIN_ORDER <= self.order <= PRBS_MAX_ORDER):
            raise InputError(f"PRBS: order must be an integer in [{PRBS_MIN_ORDER}, "
                             f"{PRBS_MAX_ORDER}], got {self.order!r}")
        if self.register_order > PRBS_MAX_ORDER:
            raise InputError(f"PRBS: {self.duration:g} s of {self.bit_period:g} s bits need a "
                             f"register of more than {PRBS_MAX_ORDER} bits; use a longer bit "
                             f"period")

    @property
    def register_order(self) -> int:
        """Bits of the shift register: the period is ``2^order - 1`` bits."""
        if self.order is not None:
            return self.order
        bits = math.ceil(self.duration / self.bit_period - 1e-9)
        return max(PRBS_MIN_ORDER, math.ceil(math.log2(bits + 1)))

    @cached_property
    def bits(self) -> np.ndarray:
        """One period of the sequence, 0 or 1 (``2^order - 1`` values)."""
        order = self.register_order
        state = np.random.default_rng(self.seed).integers(0, 2, order)
        if not state.any():
            state[0] = 1  # the all-zero state is the register's fixed point
        sequence, _ = scipy.signal.max_len_seq(order, state=state)
        return sequence.astype(np.int8)

    def waveform(self, times: np.ndarray) -> np.ndarray:
        index = np.floor(times / self.bit_period + 1e-9).astype(np.int64) % self.bits.size
        return self.amplitude * (2.0 * self.bits[index] - 1.0)

    @property
    def switch_times(self) -> tuple[float, ...]:
        return (self.bit_period,)


@dataclass(frozen=True)
class Multisine(_Excitation):
    """Sum of equal cosines at the harmonics of ``1/period`` within ``[f_start, f_end]``
    (Hz), with Schroeder's phases ``-pi k (k - 1) / K`` (a low crest factor), scaled so the
    peak is ``amplitude``, plus ``offset``.

    The period is ``duration``, or ``duration / m`` (``m`` whole periods in the run) with the
    smallest ``m`` that keeps the lines at most :data:`MULTISINE_MAX_LINES`.  ``seed`` shifts
    the signal in time by a random fraction of its period (the same lines, amplitudes and
    crest factor, another realisation).
    """

    amplitude: float
    f_start: float
    f_end: float
    duration: float
    seed: int = 0
    offset: float = 0.0
    drive: str = "motor"

    def __post_init__(self) -> None:
        self._check_common("multisine")
        if not (math.isfinite(self.f_start) and math.isfinite(self.f_end)
                and 0 <= self.f_start <= self.f_end):
            raise InputError(f"multisine: the band needs finite 0 <= F0 <= F1 Hz, got "
                             f"{self.f_start!r}, {self.f_end!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise InputError(f"multisine: seed must be an integer >= 0, got {self.seed!r}")
        if self.harmonics.size == 0:
            raise InputError(f"multisine: the band [{self.f_start:g}, {self.f_end:g}] Hz holds "
                             f"no harmonic of 1/{self.duration:g} s (no line at 0 Hz); widen "
                             f"the band or lengthen the run")

    @cached_property
    def period(self) -> float:
        """Period of the signal, s: ``duration`` over a whole number of periods."""
        periods = max(1, math.ceil((self.f_end - self.f_start) * self.duration
                                   / (MULTISINE_MAX_LINES - 1)))
        while _harmonic_range(self.f_start, self.f_end, self.duration / periods).size \
                > MULTISINE_MAX_LINES:
            periods += 1
        return self.duration / periods

    @cached_property
    def harmonics(self) -> np.ndarray:
        """Harmonic numbers ``k`` of the lines (frequencies ``k / period``)."""
        return _harmonic_range(self.f_start, self.f_end, self.period)

    @property
    def frequencies(self) -> np.ndarray:
        """Frequencies of the lines, Hz."""
        return self.harmonics / self.period

    @cached_property
    def phases(self) -> np.ndarray:
        """Phase of each line, rad: Schroeder's, shifted by the seed's time shift."""
        count = self.harmonics.size
        index = np.arange(1, count + 1)
        shift = np.random.default_rng(self.seed).uniform(0.0, 1.0)  # fraction of a period
        return np.mod(-np.pi * index * (index - 1) / count
                      + 2 * np.pi * self.harmonics * shift, 2 * np.pi)

    @cached_property
    def line_amplitude(self) -> float:
        """Amplitude of each cosine: the peak over one period is ``amplitude``."""
        points = int(min(MULTISINE_MAX_GRID, 2 ** math.ceil(math.log2(
            MULTISINE_PEAK_GRID * (int(self.harmonics[-1]) + 1)))))
        spectrum = np.zeros(points // 2 + 1, dtype=complex)
        spectrum[self.harmonics] = np.exp(1j * self.phases) * points / 2
        peak = float(np.max(np.abs(np.fft.irfft(spectrum, points))))
        return self.amplitude / peak

    def waveform(self, times: np.ndarray) -> np.ndarray:
        cycles = np.mod(np.multiply.outer(times / self.period, self.harmonics), 1.0)
        return self.line_amplitude * np.sum(np.cos(2 * np.pi * cycles + self.phases), axis=1)

    @property
    def switch_times(self) -> tuple[float, ...]:
        return ()


def _harmonic_range(f_start: float, f_end: float, period: float) -> np.ndarray:
    """Harmonic numbers ``k >= 1`` with ``f_start <= k / period <= f_end``."""
    first = max(1, math.ceil(f_start * period - 1e-9))
    last = math.floor(f_end * period + 1e-9)
    return np.arange(first, last + 1) if last >= first else np.zeros(0, dtype=int)


#: The excitation signals by their name (the exciter node's ``signal``, the CLI options).
EXCITATIONS = {"chirp": Chirp, "prbs": Prbs, "multisine": Multisine}


#: A signal: ``signal(t) -> u`` (shape (n_inputs,)), optionally with ``held_value(t, dt)``.
InputSignal = Callable[[float], np.ndarray]


def held_input(signal: InputSignal, t: float, dt: float) -> np.ndarray:
    """The input held on ``[t, t + dt)``: the signal's step mean if it defines one
    (``held_value``), else its value at ``t`` (zero-order hold of a sampled signal)."""
    held = getattr(signal, "held_value", None)
    return np.asarray(held(t, dt) if held else signal(t), dtype=float)


def sample_inputs(signal: InputSignal, times: np.ndarray, dt: float) -> np.ndarray:
    """The inputs :func:`held_input` gives at each of ``times`` (s), shape
    (len(times), number of inputs): one vectorised call for the signals that define
    ``samples(times, dt)``, else one :func:`held_input` per time (the same values)."""
    times = np.asarray(times, dtype=float)
    samples = getattr(signal, "samples", None)
    if samples is not None:
        return np.ascontiguousarray(samples(times, dt), dtype=float)
    rows = [held_input(signal, float(t), dt) for t in times]
    return np.ascontiguousarray(np.array(rows, dtype=float).reshape(len(rows), -1))


def off_grid_switches(signal: InputSignal, dt: float, duration: float) -> list[float]:
    """Switch times of ``signal`` within the run that are not multiples of ``dt``."""
    times = getattr(signal, "switch_times", ())
    return [s for s in times if 0 < s < duration and abs(s / dt - round(s / dt)) > 1e-6]
