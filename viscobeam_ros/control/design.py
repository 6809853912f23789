"""Controller design parameters and the measurement they consume, ROS-free.

:class:`PDDesign` and :class:`LQGDesign` are frozen dataclasses validated when built; every
field has a default, unit, description and range in its metadata, exposed as
:class:`~viscobeam_ros.model.parameters.ParameterSpec` objects by ``specs()`` (the ROS nodes
declare their parameters from them).  The design rules: docs/control.md.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from ..model.parameters import ParameterError, ParameterSpec
from ..model.system import ArmSystem

#: Controller names accepted by :func:`make_controller` (and ``viscobeam control``).
CONTROLLERS = ("pd", "lqg", "mpc")
#: Default controller rate, Hz: 34 samples per period of the soft arm's first mode (2.96 Hz)
#: and 10 simulator steps (1 ms) per sample.
DEFAULT_RATE_HZ = 100.0
#: Highest controller rate accepted, Hz.
MAX_RATE_HZ = 10000.0
#: Default voltage limit of both controllers, V (below the simulator's 24 V).
DEFAULT_VOLTAGE_LIMIT = 10.0


# -- measurements ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Measurement:
    """What the sensors report at one sample.

    Attributes
    ----------
    theta : float
        Hub angle, rad.
    tip_deflection : float
        Tip deflection ``w_n``, m.
    theta_dot : float, optional
        Hub rate, rad/s (``nan``: not measured).
    current : float, optional
        Armature current, A (``nan``: not measured).
    """

    theta: float
    tip_deflection: float
    theta_dot: float = math.nan
    current: float = math.nan

    #: Measurement attribute of each output name of :data:`viscobeam_ros.model.statespace.OUTPUTS`.
    OUTPUT_FIELDS: ClassVar[dict[str, str]] = {
        "theta": "theta", "tip_deflection": "tip_deflection", "omega": "theta_dot",
        "current": "current"}

    @classmethod
    def from_state(cls, system: ArmSystem, x: np.ndarray) -> "Measurement":
        """The noise-free measurement of state ``x`` (shape ``(system.layout.size,)``)."""
        lay = system.layout
        return cls(theta=float(x[lay.theta]), tip_deflection=float(x[lay.tip]),
                   theta_dot=float(x[lay.omega]),
                   current=float(x[0]) if lay.has_current else math.nan)

    def vector(self, outputs: Sequence[str]) -> np.ndarray:
        """The values of the named outputs (names of ``statespace.OUTPUTS``), shape (p,).

        Raises
        ------
        ValueError
            If one of them is not finite (not measured, or a bad sensor value).
        """
        values = np.array([getattr(self, self.OUTPUT_FIELDS[name]) for name in outputs],
                          dtype=float)
        if not np.all(np.isfinite(values)):
            bad = [name for name, v in zip(outputs, values) if not math.isfinite(v)]
            raise ValueError(f"measurement of {', '.join(bad)} is missing or not finite")
        return values


# -- design parameters -----------------------------------------------------------------------
def _design_field(default: Any, unit: str, description: str, **limits: Any) -> Any:
    """Declare one design parameter: its default plus the spec metadata."""
    return field(default=default, metadata={"unit": unit, "description": description,
                                            **limits})


class _Design:
    """Mixin of the design dataclasses: validation against the field specs, copies."""

    #: Controller name (``"pd"`` or ``"lqg"``).
    CONTROLLER: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for name, spec in self.specs().items():
            object.__setattr__(self, name, spec.check(getattr(self, name)))
        self._check_combination()

    def _check_combination(self) -> None:
        """Checks involving several fields (raise :class:`ParameterError`)."""

    @classmethod
    def specs(cls) -> dict[str, ParameterSpec]:
        """Spec (default, unit, description, range) of every field, by field name."""
        specs = {}
        for f in dataclasses.fields(cls):
            meta = dict(f.metadata)
            specs[f.name] = ParameterSpec(key=f.name, default=f.default, kind=type(f.default),
                                          unit=meta.pop("unit"),
                                          description=meta.pop("description"), **meta)
        return specs

    def with_values(self, values: Mapping[str, Any]):
        """Copy with the named fields replaced (validated).

        Raises
        ------
        ParameterError
            For an unknown name (with the closest known one) or an invalid value.
        """
        specs = self.specs()
        for key in values:
            if key not in specs:
                close = difflib.get_close_matches(key, list(specs), n=1)
                hint = f" (did you mean {close[0]}?)" if close else ""
                raise ParameterError(f"unknown {self.CONTROLLER} design parameter '{key}'"
                                     f"{hint}; known: {', '.join(specs)}")
        return dataclasses.replace(self, **values)

    def to_flat(self) -> dict[str, Any]:
        """``{field name: value}`` of every design parameter."""
        return {name: getattr(self, name) for name in self.specs()}

    @property
    def period(self) -> float:
        """Sample period ``1 / rate_hz``, s."""
        return 1.0 / self.rate_hz  # type: ignore[attr-defined]


#: Finite bounds of the design fields: rates from 0.1 Hz; gains, weights and noise levels
#: over 12 decades, beyond any design that makes sense for a rig of this size.
MIN_RATE_HZ = 0.1
_RATE = dict(low=MIN_RATE_HZ, high=MAX_RATE_HZ)
_POSITIVE = dict(low=1e-12, high=1e12)
_NONNEGATIVE = dict(low=0.0, high=1e12)


@dataclass(frozen=True)
class PDDesign(_Design):
    """Design parameters of :class:`PDController` (defaults tuned for ``config/soft_arm.yaml``).

    With the motor's electrical lag and the link's flexibility neglected, the arm under PD
    control obeys ``J theta'' + (b + g kd) theta' + g kp theta = g kp theta_ref`` with
    ``g = N K_m / R`` (N m/V) and ``b = (N K_m)^2 / R`` (N m s).  On the soft arm (``J`` =
    0.181 kg m^2, ``g`` = 0.5 N m/V, ``b`` = 0.3 N m s) the defaults give ``omega_n`` =
    4.6 rad/s and ``zeta`` = 1.0: rest to rest over 1 rad in about 1.4 s with a 7.6 V peak.
    """

    CONTROLLER: ClassVar[str] = "pd"
    rate_hz: float = _design_field(DEFAULT_RATE_HZ, "Hz", "controller sample rate", **_RATE)
    voltage_limit: float = _design_field(DEFAULT_VOLTAGE_LIMIT, "V",
                                         "output voltage saturation +-voltage_limit",
                                         **_POSITIVE)
    kp: float = _design_field(7.6, "V/rad", "proportional gain on the hub-angle error",
                              **_POSITIVE)
    kd: float = _design_field(2.8, "V s/rad", "derivative gain on the measured hub rate",
                              **_NONNEGATIVE)
    ki: float = _design_field(0.0, "V/(rad s)",
                              "integral gain on the hub-angle error (0: PD; the integral "
                              "is frozen while the output saturates)", **_NONNEGATIVE)


@dataclass(frozen=True)
class LQGDesign(_Design):
    """Design parameters of :class:`LQGController` (defaults tuned for ``config/soft_arm.yaml``).

    LQR cost ``sum_k (x_k - x_ref)^T Q (x_k - x_ref) + voltage_weight V_k^2`` with ``Q``
    diagonal on the hub angle, the hub rate, the tip deflection and the tip rate (Bryson's
    rule: a weight ``1 / s^2`` for an acceptable excursion ``s``; the defaults accept 0.1 rad,
    1 rad/s, 1 cm, 0.3 m/s and 5 V).  Kalman filter: piecewise-constant white noise on the two
    model inputs, voltage (``voltage_noise``) and hub disturbance torque (``torque_noise``),
    and white measurement noise of standard deviation ``*_noise`` on each measured output
    (defaults: a 4096-count encoder, a 0.1 mm tip sensor, a 0.01 rad/s rate, 10 mA).
    """

    CONTROLLER: ClassVar[str] = "lqg"
    rate_hz: float = _design_field(DEFAULT_RATE_HZ, "Hz", "controller sample rate", **_RATE)
    voltage_limit: float = _design_field(DEFAULT_VOLTAGE_LIMIT, "V",
                                         "output voltage saturation +-voltage_limit",
                                         **_POSITIVE)
    theta_weight: float = _design_field(100.0, "1/rad^2", "LQR weight of the hub-angle error",
                                        **_POSITIVE)
    rate_weight: float = _design_field(1.0, "s^2/rad^2", "LQR weight of the hub rate",
                                       **_NONNEGATIVE)
    tip_weight: float = _design_field(1.0e4, "1/m^2", "LQR weight of the tip deflection",
                                      **_NONNEGATIVE)
    tip_rate_weight: float = _design_field(10.0, "s^2/m^2", "LQR weight of the tip rate",
                                           **_NONNEGATIVE)
    voltage_weight: float = _design_field(0.04, "1/V^2", "LQR weight of the voltage",
                                          **_POSITIVE)
    voltage_noise: float = _design_field(0.1, "V",
                                         "Kalman process noise: std of the voltage input",
                                         **_NONNEGATIVE)
    torque_noise: float = _design_field(0.01, "N m",
                                        "Kalman process noise: std of the hub disturbance "
                                        "torque", **_NONNEGATIVE)
    theta_noise: float = _design_field(4.4e-4, "rad",
                                       "Kalman measurement noise: std of the hub angle",
                                       **_POSITIVE)
    tip_noise: float = _design_field(1.0e-4, "m",
                                     "Kalman measurement noise: std of the tip deflection",
                                     **_POSITIVE)
    rate_noise: float = _design_field(0.01, "rad/s",
                                      "Kalman measurement noise: std of the hub rate",
                                      **_POSITIVE)
    current_noise: float = _design_field(0.01, "A",
                                         "Kalman measurement noise: std of the armature "
                                         "current", **_POSITIVE)
    use_hub_rate: bool = _design_field(True, "", "the estimator uses the measured hub rate "
                                                 "(joint_states velocity)")
    use_current: bool = _design_field(False, "", "the estimator uses the measured armature "
                                                 "current (motor/current)")

    def _check_combination(self) -> None:
        if self.voltage_noise == 0.0 and self.torque_noise == 0.0:
            raise ParameterError("voltage_noise and torque_noise are both 0: the Kalman "
                                 "filter needs process noise on at least one input "
                                 "(allowed: > 0 for one of them)")

    @property
    def measured_outputs(self) -> tuple[str, ...]:
        """Output names (of ``statespace.OUTPUTS``) the estimator uses, in order."""
        return (("theta", "tip_deflection") + (("omega",) if self.use_hub_rate else ())
                + (("current",) if self.use_current else ()))

    @property
    def measurement_noise(self) -> np.ndarray:
        """Standard deviations of :attr:`measured_outputs`, shape (p,), SI units."""
        std = {"theta": self.theta_noise, "tip_deflection": self.tip_noise,
               "omega": self.rate_noise, "current": self.current_noise}
        return np.array([std[name] for name in self.measured_outputs])


#: MPC horizons accepted, samples: from one sample to 5 s at the default rate (the QP grows
#: linearly with it; 500 samples of the 19-state soft arm are a 10^4-variable QP).
MPC_HORIZON_RANGE = dict(low=1, high=500)
#: OSQP's iteration budget per sample: at least a couple of ADMM steps, at most 10^5.
MPC_ITERATION_RANGE = dict(low=2, high=100_000)
#: OSQP tolerances accepted (``eps_abs = eps_rel``): 10^-10 (near double rounding of the
#: QP's O(1) data) to 10^-1.
MPC_TOLERANCE_RANGE = dict(low=1e-10, high=0.1)


@dataclass(frozen=True)
class MPCDesign(LQGDesign):
    """Design parameters of :class:`~viscobeam_ros.control.controllers.MPCController`.

    The LQG's fields give the stage cost (``Q``, ``voltage_weight``) and the Kalman filter;
    the constraints are ``|V_k| <= voltage_limit``, ``|V_k - V_{k-1}| <= slew_limit *
    period`` and ``|w_tip| <= tip_limit + s_k`` with a slack ``s_k >= 0`` charged
    ``tip_penalty * s_k`` (an exact penalty: above the constraint's multiplier the slack is 0
    whenever the bound can be met).  Solver: OSQP, at most ``max_iterations`` per sample,
    and in real time (the timer-driven node) at most ``time_limit`` s.  docs/control.md,
    "Constrained MPC".
    """

    CONTROLLER: ClassVar[str] = "mpc"
    # the LQG's weights but for more damping (rate weight 6 s^2/rad^2 against 1, angle
    # 150 1/rad^2 against 100): 0.2 % overshoot on the soft arm's 1 rad step, where the
    # LQG's defaults give 3.7 % (docs/control.md, "Constrained MPC")
    theta_weight: float = _design_field(150.0, "1/rad^2", "cost weight of the hub-angle "
                                        "error", **_POSITIVE)
    rate_weight: float = _design_field(6.0, "s^2/rad^2", "cost weight of the hub rate",
                                       **_NONNEGATIVE)
    horizon: int = _design_field(20, "samples", "prediction horizon (terminal cost: the LQR's "
                                 "Riccati solution)", **MPC_HORIZON_RANGE)
    slew_limit: float = _design_field(500.0, "V/s", "bound on the voltage slew |dV/dt| "
                                      "(per sample: slew_limit / rate_hz)", **_POSITIVE)
    tip_limit: float = _design_field(0.05, "m", "soft bound on the tip deflection |w_tip|",
                                     **_POSITIVE)
    tip_penalty: float = _design_field(1.0e4, "1/m", "exact-penalty weight of the tip "
                                       "bound's slack (cost per metre beyond tip_limit)",
                                       **_POSITIVE)
    max_iterations: int = _design_field(100, "", "OSQP iteration budget per sample (a fixed "
                                        "budget: the same command on any machine)",
                                        **MPC_ITERATION_RANGE)
    tolerance: float = _design_field(1.0e-3, "", "OSQP absolute and relative tolerance "
                                     "(eps_abs = eps_rel)", **MPC_TOLERANCE_RANGE)
    time_limit: float = _design_field(0.003, "s", "OSQP time limit per sample in real time "
                                      "(timer-driven node; 0: none); lock-step and offline "
                                      "runs use the iteration budget only",
                                      low=0.0, high=1.0 / MIN_RATE_HZ)

    def _check_combination(self) -> None:
        super()._check_combination()
        horizon_time = self.horizon * self.period
        if self.slew_limit * horizon_time < self.voltage_limit:
            raise ParameterError(
                f"slew_limit = {self.slew_limit:g} V/s cannot reach voltage_limit = "
                f"{self.voltage_limit:g} V within the horizon ({self.horizon} samples = "
                f"{horizon_time:g} s): an infeasible constraint set (allowed: slew_limit >= "
                f"{self.voltage_limit / horizon_time:g} V/s, or a longer horizon)")
        if self.time_limit >= self.period:
            raise ParameterError(f"time_limit = {self.time_limit:g} s is not below the sample "
                                 f"period {self.period:g} s (allowed: 0 <= time_limit < "
                                 f"1 / rate_hz)")


_DESIGNS = {"pd": PDDesign, "lqg": LQGDesign, "mpc": MPCDesign}


def design_class(name: str) -> type:
    """The design dataclass of controller ``name`` (one of :data:`CONTROLLERS`)."""
    if name not in _DESIGNS:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {name!r}")
    return _DESIGNS[name]
