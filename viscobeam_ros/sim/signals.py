"""Input signals: functions of time giving the input vector, held over each step.

Every signal has a ``drive`` (which actuator it feeds, see
:data:`viscobeam_ros.model.system.DRIVES`) and ``switch_times`` (where it jumps).  How a
signal is sampled and held: docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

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


#: A signal: ``signal(t) -> u`` (shape (n_inputs,)), optionally with ``held_value(t, dt)``.
InputSignal = Callable[[float], np.ndarray]


class DrivenSignal(Protocol):
    """A signal that names the actuator it feeds (every signal class of this module):
    what builds an arm from parameters needs it (``ArmSystem(params, signal.drive)``)."""

    @property
    def drive(self) -> str:
        """``"motor"``, ``"torque"`` or ``"prescribed"``."""

    def __call__(self, t: float) -> np.ndarray:
        """The input vector at ``t`` (s)."""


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
