"""The amplifier between a command and the armature, ROS-free.

:class:`ActuatorModel` (frozen: the ``actuator.*`` parameters, the tick, the supply limit and
the motor's ``R``, ``L'``, ``N K_m``) with a small mutable :class:`ActuatorState` (the
command delay line).  Voltage mode: the latched voltage, clipped to the supply, quantised by
the DAC and delayed, per tick (:meth:`ActuatorModel.step`) or as a transform of a whole input
sequence (:meth:`ActuatorModel.transform`).  Current mode: the command is a current, and
:func:`current_drive_voltage` is the drive's per-tick law (plain float arithmetic, so that it
can be compiled with the step).  Why this law: docs/simulator.md, "Sensor and actuator
models".
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from functools import cached_property
from typing import overload

import numpy as np

from ..model.arrays import FloatArray
from ..model.parameters import ArmParameters, ParameterError

#: Default supply limit of the amplifier, V: the simulator node's ``voltage_limit`` default
#: and the offline loops' (one value for both, so that they agree).
SUPPLY_VOLTAGE_LIMIT = 24.0
#: Highest current-loop bandwidth the tick resolves, as a fraction of the tick rate
#: (Nyquist: a sampled first-order loop of a higher bandwidth has no meaning at the tick).
MAX_BANDWIDTH_FRACTION = 0.5


def current_drive_voltage(i_cmd: float, current: float, rate: float, command_decay: float,
                          motor_decay: float, resistance: float, torque_gain: float,
                          current_limit: float, voltage_limit: float) -> float:
    """Voltage of the current-mode drive over one tick (V), plain float arithmetic.

    The drive makes the armature current follow the first-order response of its loop to the
    command within the tick: from ``i_k`` the target is ``i* = i_c + (i_k - i_c) e^{-w_c dt}``
    (``i_c`` the command clipped to ``+-current_limit``).  With the hub rate held over the
    tick, ``L' di/dt = V - R i - N K_m rate`` reaches ``i*`` after ``dt`` under the constant
    voltage ``V = R (i* - i_k e^{-R dt / L'}) / (1 - e^{-R dt / L'}) + N K_m rate`` (the
    back-emf compensated, as a drive's integral action does); ``V`` is clipped to the supply
    ``+-voltage_limit``, where the current then lags, as on a real drive.

    Parameters
    ----------
    i_cmd : float
        Current command, A.
    current : float
        Armature current at the start of the tick, A.
    rate : float
        Gearbox-output rate (the hub rate with a rigid joint), rad/s.
    command_decay, motor_decay : float
        ``exp(-2 pi f_c dt)`` and ``exp(-R dt / L')``.
    resistance, torque_gain : float
        ``R`` (ohm) and ``N K_m`` (V s/rad).
    current_limit, voltage_limit : float
        Limits of the command (A) and of the output (V).
    """
    command = min(max(i_cmd, -current_limit), current_limit)
    target = command + (current - command) * command_decay
    voltage = (resistance * (target - current * motor_decay) / (1.0 - motor_decay)
               + torque_gain * rate)
    return min(max(voltage, -voltage_limit), voltage_limit)


@dataclass
class ActuatorState:
    """Mutable state of the amplifier: commands latched but not yet acting (oldest first)."""

    pending: deque[float] = field(default_factory=deque)


@dataclass(frozen=True)
class ActuatorModel:
    """The amplifier of ``params`` at the tick ``dt``.

    Parameters
    ----------
    params : ArmParameters
        The arm (``actuator.*`` and, for the current mode, ``motor.*``).
    dt : float
        Tick, s.
    voltage_limit : float, optional
        Supply limit, V (the simulator's ``voltage_limit``).

    Raises
    ------
    ParameterError
        In current mode, for a bandwidth above half the tick rate (named).
    """

    params: ArmParameters
    dt: float
    voltage_limit: float = SUPPLY_VOLTAGE_LIMIT

    def __post_init__(self) -> None:
        a = self.params.actuator
        if a.mode == "current" and a.current_bandwidth_hz * self.dt > MAX_BANDWIDTH_FRACTION:
            raise ParameterError(
                f"actuator.current_bandwidth_hz = {a.current_bandwidth_hz:g} is above half the "
                f"tick rate ({MAX_BANDWIDTH_FRACTION / self.dt:g} Hz at dt = {self.dt:g} s): "
                f"the drive's voltage is held over a tick; raise the rate or lower the "
                f"bandwidth")

    @property
    def mode(self) -> str:
        """``"voltage"`` or ``"current"``."""
        return self.params.actuator.mode

    @property
    def delay(self) -> int:
        """Ticks between latching a command and its action."""
        return self.params.actuator.delay_ticks

    @property
    def identity(self) -> bool:
        """``True`` if the voltage acting is the command itself (voltage mode, no supply
        limit, no DAC, no delay)."""
        a = self.params.actuator
        return (a.mode == "voltage" and not a.voltage_resolution and not a.delay_ticks
                and math.isinf(self.voltage_limit))

    def new_state(self) -> ActuatorState:
        """Fresh state: nothing latched yet."""
        return ActuatorState()

    @overload
    def quantise(self, voltage: float) -> np.float64: ...

    @overload
    def quantise(self, voltage: FloatArray) -> FloatArray: ...

    def quantise(self, voltage: float | FloatArray) -> np.float64 | FloatArray:
        """``voltage`` (float or ndarray, V) clipped to the supply and, with a DAC, rounded
        to a whole number of steps within the supply."""
        limit = self.voltage_limit
        clipped = np.clip(voltage, -limit, limit)
        q = self.params.actuator.voltage_resolution
        if not q:
            return clipped
        steps = np.rint(clipped / q)
        steps = np.where(np.abs(steps * q) > limit, steps - np.sign(steps), steps)
        quantised: np.float64 | FloatArray = steps * q
        return quantised

    def delayed(self, state: ActuatorState, command: float) -> float:
        """The command latched :attr:`delay` ticks ago (0 before), after latching
        ``command`` now."""
        state.pending.append(float(command))
        return state.pending.popleft() if len(state.pending) > self.delay else 0.0

    def step(self, state: ActuatorState, command: float) -> float:
        """Voltage mode, per tick: the voltage acting on this tick for the latched
        ``command`` (V).  Current mode: the current command acting on it (A)."""
        if self.mode == "voltage":
            command = float(self.quantise(command))
        return self.delayed(state, command)

    def transform(self, commands: np.ndarray,
                  state: ActuatorState | None = None) -> np.ndarray:
        """:meth:`step` over a command sequence, vectorised: from a fresh state, or
        continuing ``state`` (the chunks of a streamed run).

        Parameters
        ----------
        commands : ndarray, shape (N,)
            The command latched at each tick.
        state : ActuatorState, optional
            Continued and updated (its delay line holds the last :attr:`delay` commands).
        """
        values: FloatArray = np.asarray(commands, dtype=float)
        if self.mode == "voltage":
            values = self.quantise(values)
        d = self.delay
        if not d:
            return np.array(values, dtype=float)
        pending = state.pending if state is not None else ()
        # what acts next: the latched commands, behind zeros for the ticks before the first
        line: FloatArray = np.concatenate((np.zeros(d - len(pending)), np.fromiter(pending, float),
                                           values))
        if state is not None:
            state.pending = deque(line[values.size:].tolist())
        acting: FloatArray = line[:values.size].copy()    # (numpy types copy() as Any)
        return acting

    # -- current mode ----------------------------------------------------------------------
    @cached_property
    def law_constants(self) -> tuple[float, float, float, float, float, float]:
        """``(command_decay, motor_decay, R, N K_m, current_limit, voltage_limit)``: the
        constant arguments of :func:`current_drive_voltage`."""
        a, m = self.params.actuator, self.params.motor
        return (math.exp(-2.0 * math.pi * a.current_bandwidth_hz * self.dt),
                math.exp(-m.resistance * self.dt / m.inductance), m.resistance,
                m.torque_gain, a.current_limit, self.voltage_limit)

    def drive_voltage(self, i_cmd: float, current: float, rate: float) -> float:
        """Current mode: the drive's voltage for this tick (:func:`current_drive_voltage`)."""
        decay_c, decay_m, r, g, i_lim, v_lim = self.law_constants
        return current_drive_voltage(i_cmd, current, rate, decay_c, decay_m, r, g, i_lim,
                                     v_lim)
