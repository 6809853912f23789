"""The rig's sensors: encoder, rate, strain gauge and current sensor, ROS-free.

:class:`SensorModel` (frozen: the ``sensors.*`` parameters and the tick) turns the true hub
angle, hub rate, tip deflection and armature current of each tick into what the rig reports,
with the mutable part in a :class:`SensorState` (noise generator, filter state, previous
quantised angle, delay line).  Two entry points give the same numbers: :meth:`SensorModel.
measure` per tick (the simulator node, the offline closed loop) and :meth:`SensorModel.
measure_run` over a recorded run's true columns (``simulate``).  The model's state never sees
them.  Definitions and order of operations: docs/simulator.md, "Sensor and actuator models".
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ..model.parameters import SensorParameters

#: Normals drawn per tick, in this order: angle, rate, tip, current (always all four when
#: any noise is on, so one channel's setting never shifts another channel's stream).
NOISE_CHANNELS = 4
#: Names of the measured channels (the ``measured_*`` columns of a run).
MEASURED_COLUMNS = ("measured_theta", "measured_omega", "measured_tip", "measured_current")
MEASURED_UNITS = ("rad", "rad/s", "m", "A")


class SensorSample(NamedTuple):
    """One sample as published: taken at tick ``tick`` (its stamp), SI units.

    ``extra`` carries values the caller wants delayed with the sample (the node's ideal
    motor-side joint of a flexible joint).
    """

    tick: int
    theta: float
    omega: float
    tip: float
    current: float
    extra: Any = None


@dataclass
class SensorState:
    """Mutable state of the sensors of one run (see :meth:`SensorModel.new_state`)."""

    rng: np.random.Generator
    #: Quantised angle of the previous tick (encoder rate), ``None`` before the first.
    previous_angle: float | None = None
    #: Output of the tip channel's anti-alias filter, ``None`` before the first sample.
    filtered_tip: float | None = None
    #: Samples taken but not yet published (oldest first).
    pending: deque[SensorSample] = field(default_factory=deque)
    #: Ticks measured so far.
    ticks: int = 0
    #: The sample taken at the last tick (before the delay).
    last: SensorSample | None = None


@dataclass(frozen=True)
class SensorModel:
    """The sensors of ``params`` sampled every ``dt`` s.

    Parameters
    ----------
    params : SensorParameters
        The ``sensors.*`` keys.
    dt : float
        Tick, s (the encoder rate's difference interval and the filter's step).
    """

    params: SensorParameters
    dt: float

    @property
    def quantum(self) -> float:
        """Encoder count, rad (``2 pi / encoder_counts``); 0 for an ideal angle."""
        counts = self.params.encoder_counts
        return 2.0 * math.pi / counts if counts else 0.0

    @property
    def filter_pole(self) -> float:
        """``c = exp(-2 pi f dt)`` of the tip filter ``y_k = (1 - c) u_k + c y_{k-1}``
        (the exact discretisation for an input held over the tick); 0 without a filter."""
        f = self.params.tip_lowpass_hz
        return math.exp(-2.0 * math.pi * f * self.dt) if f > 0.0 else 0.0

    @property
    def noisy(self) -> bool:
        """Whether any channel has noise (the generator is drawn from only then)."""
        p = self.params
        return any(s > 0.0 for s in (p.angle_noise, p.velocity_noise, p.tip_noise,
                                     p.current_noise))

    @property
    def ideal(self) -> bool:
        """``True`` if every sample equals the true values of its tick (all models off)."""
        p = self.params
        return (not self.noisy and not p.encoder_counts and p.velocity == "ideal"
                and p.tip_bias == 0.0 and p.tip_lowpass_hz == 0.0)

    @property
    def delay(self) -> int:
        """Ticks between taking a sample and publishing it."""
        return self.params.delay_ticks

    def new_state(self) -> SensorState:
        """Fresh state: the generator ``Generator(PCG64(seed))``, empty filter and delay."""
        return SensorState(np.random.Generator(np.random.PCG64(self.params.seed)))

    # -- per tick --------------------------------------------------------------------------
    def take(self, state: SensorState, theta: float, omega: float, tip: float,
             current: float) -> tuple[float, float, float, float]:
        """The sample of this tick (before the delay): ``(theta, omega, tip, current)``."""
        p = self.params
        noise = state.rng.standard_normal(NOISE_CHANNELS) if self.noisy \
            else np.zeros(NOISE_CHANNELS)
        angle = np.float64(theta) + p.angle_noise * noise[0]
        q = self.quantum
        if q:
            angle = np.rint(angle / q) * q
        if p.velocity == "encoder":
            rate = (0.0 if state.previous_angle is None
                    else (angle - state.previous_angle) / self.dt)
            state.previous_angle = angle
        else:
            rate = np.float64(omega)
        rate = rate + p.velocity_noise * noise[1]
        c = self.filter_pole
        if c and state.filtered_tip is not None:
            state.filtered_tip = (1.0 - c) * tip + c * state.filtered_tip
        else:
            state.filtered_tip = np.float64(tip)
        strain = state.filtered_tip + p.tip_bias + p.tip_noise * noise[2]
        amps = np.float64(current) + p.current_noise * noise[3]
        return float(angle), float(rate), float(strain), float(amps)

    def measure(self, state: SensorState, theta: float, omega: float, tip: float,
                current: float, extra: Any = None) -> SensorSample | None:
        """Take this tick's sample and return the one to publish now.

        Returns
        -------
        SensorSample or None
            The sample taken :attr:`delay` ticks ago (``tick`` is when it was taken), or
            ``None`` during the first :attr:`delay` ticks.
        """
        sample = SensorSample(state.ticks, *self.take(state, theta, omega, tip, current),
                              extra)
        state.ticks += 1
        state.last = sample
        state.pending.append(sample)
        if len(state.pending) > self.delay:
            return state.pending.popleft()
        return None

    # -- a whole run -----------------------------------------------------------------------
    def measure_run(self, theta: np.ndarray, omega: np.ndarray, tip: np.ndarray,
                    current: np.ndarray) -> dict[str, np.ndarray]:
        """The samples taken at every tick of a run from a fresh state, vectorised.

        Row ``k`` is the sample *taken* at tick ``k`` (stamped ``t_k``; published
        :attr:`delay` ticks later), equal to what :meth:`measure` returns for tick ``k``.

        Parameters
        ----------
        theta, omega, tip, current : ndarray, shape (N,)
            True hub angle (rad), hub rate (rad/s), tip deflection (m), current (A).

        Returns
        -------
        dict
            :data:`MEASURED_COLUMNS` -> ndarray, shape (N,).
        """
        return self.measure_chunk(self.new_state(), theta, omega, tip, current)

    def measure_chunk(self, state: SensorState, theta: np.ndarray, omega: np.ndarray,
                      tip: np.ndarray, current: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`measure_run` of the next ticks of a run, continuing ``state`` (its noise
        stream, encoder angle and filter; the delay line is not used): the chunks of a
        streamed run together give the numbers of one :meth:`measure_run`."""
        p = self.params
        theta, omega, tip, current = (np.asarray(a, dtype=float)
                                      for a in (theta, omega, tip, current))
        n = theta.size
        if n == 0:
            return {name: np.empty(0) for name in MEASURED_COLUMNS}
        noise = (state.rng.standard_normal((n, NOISE_CHANNELS)) if self.noisy
                 else np.zeros((n, NOISE_CHANNELS)))
        angle = theta + p.angle_noise * noise[:, 0]
        q = self.quantum
        if q:
            angle = np.rint(angle / q) * q
        if p.velocity == "encoder":
            rate = np.empty(n)
            rate[0] = (0.0 if state.previous_angle is None
                       else (angle[0] - state.previous_angle) / self.dt)
            rate[1:] = (angle[1:] - angle[:-1]) / self.dt
            state.previous_angle = float(angle[-1])
        else:
            rate = omega.copy()
        rate = rate + p.velocity_noise * noise[:, 1]
        filtered = tip.copy()
        c = self.filter_pole
        if c:
            first = 1 if state.filtered_tip is None else 0
            previous = tip[0] if state.filtered_tip is None else state.filtered_tip
            if n > first:
                # imported here: scipy.signal takes 0.5 s to import (it loads scipy.stats),
                # a third of the simulator node's start, which never calls this
                from scipy.signal import lfilter
                filtered[first:], _ = lfilter([1.0 - c], [1.0, -c], tip[first:],
                                              zi=[c * previous])
        state.filtered_tip = float(filtered[-1])
        state.ticks += n
        strain = filtered + p.tip_bias + p.tip_noise * noise[:, 2]
        amps = current + p.current_noise * noise[:, 3]
        return dict(zip(MEASURED_COLUMNS, (angle, rate, strain, amps)))
