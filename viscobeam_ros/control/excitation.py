"""The exciter: an open-loop excitation on the motor voltage, with an optional PD hold and
the safety limits of a real rig, behind the controllers' interface (ROS-free).

:class:`ExcitationController` is a :class:`~viscobeam_ros.control.controllers.Controller`:
the ``exciter`` node (:mod:`viscobeam_ros.ros.exciter_node`) runs it like the PD and LQG
controllers, in lock-step or on its timer.  Its signal is the one of
:mod:`viscobeam_ros.sim.signals` that ``viscobeam simulate --voltage-*`` uses, evaluated on
the exciter's sample grid, so a run on the graph equals the offline run.
docs/identification.md, "Excitation and frequency response".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from ..model.parameters import ParameterError
from ..sim.signals import EXCITATIONS, InputError, VoltageSquare
from .controllers import Controller
from .design import MAX_RATE_HZ, MIN_RATE_HZ, Measurement, _Design, _design_field

#: Signals of the exciter's ``signal`` parameter.
SIGNALS = (*EXCITATIONS, "square")
#: Default sample rate of the exciter, Hz (the simulator's step: lock-step period 1).
DEFAULT_EXCITER_RATE = 1000.0
#: Largest amplitude, offset and voltage limit, V (the simulator's ``voltage_limit`` range).
MAX_EXCITER_VOLTAGE = 1000.0
#: Longest excitation, s.
MAX_EXCITER_DURATION = 1e6
#: Largest PRBS/multisine seed (a ROS integer parameter fits it).
MAX_SEED = 2 ** 31 - 1


@dataclass(frozen=True)
class ExciterDesign(_Design):
    """Parameters of the exciter (its ROS parameters, by name).

    The signal is ``signal`` (chirp, PRBS, multisine of :mod:`viscobeam_ros.sim.signals`, or
    the square wave of ``viscobeam simulate --voltage-square`` at ``f_start``) on ``offset``
    for ``duration`` s from the first sample, then nothing for ``rest`` s; with ``hold_kp``
    or ``hold_kd`` set, the PD term ``hold_kp (theta_0 - theta) - hold_kd theta_dot`` around
    the start angle ``theta_0`` is added throughout; the sum is clipped to
    ``+-voltage_limit``.
    """

    CONTROLLER: ClassVar[str] = "exciter"
    rate: float = _design_field(DEFAULT_EXCITER_RATE, "Hz",
                                "sample and publication rate of the excitation",
                                low=MIN_RATE_HZ, high=MAX_RATE_HZ)
    signal: str = _design_field("chirp", "", "excitation signal", choices=SIGNALS)
    amplitude: float = _design_field(1.0, "V", "amplitude (a multisine's peak)", low=0.0,
                                     high=MAX_EXCITER_VOLTAGE)
    f_start: float = _design_field(0.5, "Hz", "chirp start, multisine band start, square "
                                   "wave frequency", low=0.0, high=MAX_RATE_HZ)
    f_end: float = _design_field(20.0, "Hz", "chirp end, multisine band end", low=0.0,
                                 high=MAX_RATE_HZ)
    logarithmic: bool = _design_field(False, "", "chirp: logarithmic sweep (else linear)")
    bit_period: float = _design_field(0.01, "s", "PRBS bit period", low=0.0, low_open=True,
                                      high=MAX_EXCITER_DURATION)
    offset: float = _design_field(0.0, "V", "constant added to the signal",
                                  low=-MAX_EXCITER_VOLTAGE, high=MAX_EXCITER_VOLTAGE)
    seed: int = _design_field(0, "", "PRBS register state, multisine time shift", low=0,
                              high=MAX_SEED)
    duration: float = _design_field(10.0, "s", "length of the excitation; then the rest, 0 V "
                                    "and exit 0", low=0.0, low_open=True,
                                    high=MAX_EXCITER_DURATION)
    rest: float = _design_field(0.0, "s", "after the excitation, samples of no signal (the "
                                "hold goes on) for this long before the exit, so that a "
                                "recording keeps the ring-down and a sweep's end "
                                "(docs/identification.md)", low=0.0,
                                high=MAX_EXCITER_DURATION)
    voltage_limit: float = _design_field(10.0, "V", "the command is clipped to "
                                         "+-voltage_limit", low=0.0, low_open=True,
                                         high=MAX_EXCITER_VOLTAGE)
    angle_limit: float = _design_field(1.5, "rad", "largest hub excursion from the start "
                                       "angle; past it 0 V and exit 1", low=0.0,
                                       low_open=True, high=1e4)
    rate_limit: float = _design_field(20.0, "rad/s", "largest hub rate; past it 0 V and "
                                      "exit 1", low=0.0, low_open=True, high=1e4)
    hold_kp: float = _design_field(0.0, "V/rad", "PD hold around the start angle, "
                                   "proportional gain (0: no hold)", low=0.0, high=1e6)
    hold_kd: float = _design_field(0.0, "V s/rad", "PD hold, gain on the measured hub rate",
                                   low=0.0, high=1e6)

    @property
    def period(self) -> float:
        """Sample period ``1 / rate``, s."""
        return 1.0 / self.rate

    def _check_combination(self) -> None:
        if self.amplitude + abs(self.offset) > self.voltage_limit:
            raise ParameterError(f"parameters amplitude + |offset| = "
                                 f"{self.amplitude + abs(self.offset):g} V exceed "
                                 f"voltage_limit {self.voltage_limit:g} V")
        nyquist = self.rate / 2
        if self.signal in ("chirp", "multisine") and max(self.f_start, self.f_end) >= nyquist:
            raise ParameterError(f"parameters f_start/f_end: {max(self.f_start, self.f_end):g} "
                                 f"Hz reaches the Nyquist frequency rate / 2 = {nyquist:g} Hz")
        if self.signal == "prbs" and self.bit_period < self.period * (1 - 1e-9):
            raise ParameterError(f"parameter bit_period {self.bit_period:g} s is shorter than "
                                 f"the sample period 1 / rate = {self.period:g} s")
        if self.signal == "square" and not 0 < self.f_start < nyquist:
            raise ParameterError(f"parameter f_start: a square wave needs 0 < f_start < rate / "
                                 f"2 = {nyquist:g} Hz, got {self.f_start:g}")
        excitation_signal(self)  # the signal's own checks


def excitation_signal(design: ExciterDesign):
    """The signal of ``design``: an object of :mod:`viscobeam_ros.sim.signals` (drive motor).

    Raises
    ------
    ParameterError
        If the signal refuses the values (e.g. a multisine band without a harmonic).
    """
    try:
        if design.signal == "square":
            return VoltageSquare(design.amplitude, 0.5 / design.f_start)
        if design.signal == "chirp":
            return EXCITATIONS["chirp"](design.amplitude, design.f_start, design.f_end,
                                        design.duration, log=design.logarithmic,
                                        offset=design.offset)
        if design.signal == "prbs":
            return EXCITATIONS["prbs"](design.amplitude, design.bit_period, design.duration,
                                       seed=design.seed, offset=design.offset)
        return EXCITATIONS["multisine"](design.amplitude, design.f_start, design.f_end,
                                        design.duration, seed=design.seed,
                                        offset=design.offset)
    except InputError as exc:
        raise ParameterError(f"parameter signal = {design.signal}: {exc}") from None


class ExcitationController(Controller):
    """The excitation as a controller: ``update`` returns the signal at the sample's time on
    the exciter's grid (plus the hold), see :class:`ExciterDesign`.

    The excitation's time is ``k / rate`` at the ``k``-th sample period after the first
    update (``k = round((t - t_first) rate)``): exactly the times ``k dt`` of an offline run
    whose step is ``1 / rate``.  :meth:`reset` (a stale measurement) keeps that origin and
    the start angle: the signal goes on where the clock is.

    Parameters
    ----------
    design : ExciterDesign, optional
        The parameters (default: :class:`ExciterDesign` defaults).
    """

    name: ClassVar[str] = "exciter"

    def __init__(self, design: ExciterDesign | None = None) -> None:
        self.signal = excitation_signal(design or ExciterDesign())
        #: Time of the first update, s (``None`` before it) and the start angle, rad.
        self.t_first: float | None = None
        self.start_angle: float | None = None
        super().__init__(design or ExciterDesign())

    def reset(self, measurement: Measurement | None = None) -> None:
        """Nothing to forget: the excitation's origin and start angle stay."""

    def excitation_time(self, t: float) -> float:
        """The excitation's time at the sample taken at ``t`` (s): on the ``1 / rate`` grid."""
        if self.t_first is None:
            return 0.0
        return round((t - self.t_first) * self.design.rate) * self.design.period

    def signal_value(self, time: float) -> float:
        """The signal (without the hold) at excitation time ``time`` (s), V: 0 outside
        ``[0, duration)``."""
        d = self.design
        if not 0.0 <= time < d.duration:
            return 0.0
        value = float(self.signal(time)[0])
        return value + d.offset if d.signal == "square" else value

    def finished(self, t: float) -> bool:
        """Whether the sample at ``t`` (s) is at or past the end of ``duration + rest``."""
        d = self.design
        return self.t_first is not None and self.excitation_time(t) >= d.duration + d.rest

    def limit_violation(self, measurement: Measurement) -> str | None:
        """Why ``measurement`` is past a safety limit (one line), or ``None``."""
        d = self.design
        rate = float(measurement.theta_dot)
        if math.isfinite(rate) and abs(rate) > d.rate_limit:
            return f"hub rate {rate:.6g} rad/s is past rate_limit {d.rate_limit:g} rad/s"
        theta = float(measurement.theta)
        if not math.isfinite(theta):
            return f"hub angle {theta!r} is not finite"
        if self.start_angle is not None and abs(theta - self.start_angle) > d.angle_limit:
            return (f"hub angle {theta:.6g} rad is {abs(theta - self.start_angle):.6g} rad from "
                    f"the start angle {self.start_angle:.6g} rad, past angle_limit "
                    f"{d.angle_limit:g} rad")
        return None

    def update(self, t: float, measurement: Measurement) -> float:
        """The command at the sample taken at ``t`` (s): signal plus hold, saturated (V).

        Raises
        ------
        ValueError
            If the hold needs a hub rate (``hold_kd > 0``) and none is measured, or the
            hub angle is not finite.
        """
        d = self.design
        theta = float(measurement.theta)
        if not math.isfinite(theta):
            raise ValueError(f"measurement of theta is not finite: {theta!r}")
        if self.t_first is None:
            self.t_first = t
            self.start_angle = theta
        hold = 0.0
        if d.hold_kp or d.hold_kd:
            rate = float(measurement.theta_dot)
            if d.hold_kd and not math.isfinite(rate):
                raise ValueError("the hold's hold_kd needs a measured hub rate")
            target = self.reference_sample(t).theta  # a trajectory's sample, or the constant
            hold = d.hold_kp * (target - theta) - (d.hold_kd * rate if d.hold_kd else 0.0)
        return self.saturate(self.signal_value(self.excitation_time(t)) + hold)
