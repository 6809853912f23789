"""The hub-angle controllers, PD (PID) and LQG, behind one interface, ROS-free.

Both drive the motor voltage from what the hardware measures; :class:`Controller` is used
alike by the offline closed loop (:mod:`viscobeam_ros.control.closed_loop`) and the ROS nodes
(:mod:`viscobeam_ros.ros.controller_nodes`).  The control laws, the estimator and the choice
of measured outputs: docs/control.md.
"""

from __future__ import annotations

import abc
import math
from typing import Any, Callable, ClassVar, Mapping

import numpy as np
from scipy.linalg import solve_discrete_are

from ..model import statespace
from ..model.parameters import NUMERIC_ERRORS, ArmParameters, ParameterError, build_error
from ..model.system import ArmSystem
from .design import LQGDesign, Measurement, PDDesign, design_class
from .shaping import ShapedReference, Shaper
from .trajectory import Feedforward, ReferenceSample, Trajectory

#: Most sample periods the LQG estimate is propagated over when updates were skipped; a
#: longer gap is a stale measurement (the nodes reset the controller).
MAX_CATCH_UP_PERIODS = 100


class Controller(abc.ABC):
    """Common interface of the hub-angle controllers.

    Parameters
    ----------
    design : PDDesign or LQGDesign
        Validated design parameters.

    Notes
    -----
    Call :meth:`update` once per :attr:`period` (the controllers are discrete-time); the
    returned voltage is meant to be held until the next call.
    """

    #: Controller name (``"pd"`` or ``"lqg"``).
    name: ClassVar[str] = ""

    def __init__(self, design: PDDesign | LQGDesign) -> None:
        self.design = design
        self._reference = 0.0
        self._trajectory: Trajectory | None = None
        #: Voltage before saturation at the last :meth:`update`, V.
        self.unsaturated_voltage = 0.0
        self._shaper: Shaper | None = None
        self._shaped: ShapedReference | None = None
        self._pending: float | Trajectory | None = None
        self._tracked = 0.0
        self.reset()

    @property
    def period(self) -> float:
        """Sample period, s."""
        return self.design.period

    @property
    def voltage_limit(self) -> float:
        """Saturation of the output, V."""
        return self.design.voltage_limit

    @property
    def reference(self) -> float:
        """Hub-angle reference ``theta_ref``, rad (of a trajectory: at the last sample)."""
        return self._reference

    @property
    def trajectory(self) -> Trajectory | None:
        """The trajectory being tracked, or ``None`` for a constant reference."""
        return self._trajectory

    def set_reference(self, theta_ref: float) -> None:
        """Set a constant hub-angle reference (a step), rad; ends any trajectory.

        Raises
        ------
        ValueError
            If ``theta_ref`` is not a finite number.
        """
        value = float(theta_ref)
        if not math.isfinite(value):
            raise ValueError(f"reference must be a finite hub angle in rad, got {theta_ref!r}")
        self._reference = value
        self._trajectory = None
        self._pending = value

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Track ``trajectory`` (``sample(t)`` at each update's ``t``) from now on."""
        self._trajectory = trajectory
        self._pending = trajectory

    # -- input shaping -----------------------------------------------------------------------
    @property
    def shaper(self) -> Shaper | None:
        """The input shaper of the reference, or ``None`` (docs/control.md, "Input shaping")."""
        return self._shaper

    def set_shaper(self, shaper: Shaper | None) -> None:
        """Shape the reference with ``shaper`` from the next :meth:`reset` on (``None``: off).

        With a shaper, the control law tracks ``sum_i A_i r(t - t_i)``
        (:class:`~viscobeam_ros.control.shaping.ShapedReference`) of the commanded reference
        ``r``: each new reference or trajectory takes effect at the next :meth:`update`, and
        a reset restarts the history at the measured hub angle (the arm at rest there).
        """
        self._shaper = shaper
        self._shaped = None

    @property
    def shaped_reference(self) -> float:
        """Hub angle the control law tracked at the last update, rad (the reference itself
        without a shaper)."""
        return self._tracked

    def _restart_shaping(self, measurement: Measurement | None) -> None:
        """Reset: the shaped history starts over at the measured hub angle (0 without one);
        the commanded reference takes effect at the next update."""
        if self._shaper is None:
            return
        theta = 0.0 if measurement is None else float(measurement.theta)
        self._shaped = ShapedReference(self._shaper, theta if math.isfinite(theta) else 0.0)
        self._pending = self._trajectory if self._trajectory is not None else self._reference

    def raw_reference_sample(self, t: float) -> ReferenceSample:
        """The commanded reference at ``t`` (unshaped): the trajectory's sample, or the
        constant reference."""
        if self._trajectory is None:
            return ReferenceSample(self._reference)
        ref = self._trajectory.sample(t)
        self._reference = ref.theta
        return ref

    def reference_sample(self, t: float) -> ReferenceSample:
        """The reference the control law tracks at ``t``: :meth:`raw_reference_sample`, or
        through the shaper (a reference set since the last call taking effect at ``t``)."""
        raw = self.raw_reference_sample(t)
        if self._shaped is None:
            self._tracked = raw.theta
            return raw
        if self._pending is not None:
            self._shaped.switch(t, self._pending)
            self._pending = None
        ref = self._shaped.sample(t)
        self._tracked = ref.theta
        return ref

    def saturate(self, voltage: float) -> float:
        """``voltage`` clipped to ``+-voltage_limit`` (V); remembers the unclipped value."""
        self.unsaturated_voltage = float(voltage)
        limit = self.design.voltage_limit
        return min(max(float(voltage), -limit), limit)

    @abc.abstractmethod
    def reset(self, measurement: Measurement | None = None) -> None:
        """Forget the past; ``measurement`` (if given) is the arm at rest where it is now."""

    @abc.abstractmethod
    def update(self, t: float, measurement: Measurement) -> float:
        """One sample: the voltage (V, within the limit) to hold until the next sample.

        Parameters
        ----------
        t : float
            Time of the measurement, s.
        measurement : Measurement
            Latest sensor values.
        """


class PDController(Controller):
    """PD (PID with ``ki > 0``) control of the hub angle, see the module docstring.

    Parameters
    ----------
    design : PDDesign, optional
        Gains, rate and limit (default: :class:`PDDesign` defaults).
    """

    name: ClassVar[str] = "pd"

    def __init__(self, design: PDDesign | None = None) -> None:
        super().__init__(design or PDDesign())

    def reset(self, measurement: Measurement | None = None) -> None:
        """Clear the integral and the rate-estimate history (and restart the shaping)."""
        self._restart_shaping(measurement)
        #: Integral term (already multiplied by ``ki``), V.
        self.integral = 0.0
        self._previous: tuple[float, float] | None = None

    def update(self, t: float, measurement: Measurement) -> float:
        """``kp e + kd (theta_dot_ref - theta_dot) + I``, saturated; ``I += ki e dt`` unless
        that winds up (``e = theta_ref - theta``; ``theta_dot_ref`` is 0 for a step).

        Without a measured hub rate (``nan``), the backward difference of the hub angle over
        the time since the previous call is used instead.
        """
        d = self.design
        theta = float(measurement.theta)
        if not math.isfinite(theta):
            raise ValueError(f"measurement of theta is not finite: {theta!r}")
        dt = d.period
        rate = float(measurement.theta_dot)
        if self._previous is not None:
            elapsed = t - self._previous[0]
            if elapsed > 0.0:
                dt = elapsed
                if not math.isfinite(rate):
                    rate = (theta - self._previous[1]) / elapsed
        if not math.isfinite(rate):
            rate = 0.0
        self._previous = (t, theta)
        ref = self.reference_sample(t)
        error = ref.theta - theta
        voltage = self.saturate(d.kp * error + d.kd * (ref.theta_dot - rate) + self.integral)
        if d.ki > 0.0:
            winding_up = (voltage != self.unsaturated_voltage
                          and math.copysign(1.0, error) == math.copysign(1.0, voltage))
            if not winding_up:
                self.integral += d.ki * error * dt
        return voltage


class LQGController(Controller):
    """Discrete LQR plus steady-state Kalman filter on the linearised arm at rest.

    Parameters
    ----------
    params : ArmParameters
        The plant model (must match the arm it controls: same config as the simulator).
    design : LQGDesign, optional
        Weights, noise levels, rate and limit (default: :class:`LQGDesign` defaults).

    Raises
    ------
    ParameterError
        If the Riccati equations have no stabilising solution for these parameters.

    Attributes
    ----------
    model : viscobeam_ros.model.statespace.StateSpaceModel
        Discrete (ZOH, ``dt = period``) model, inputs ``[V, T_dist]``, outputs the
        :attr:`LQGDesign.measured_outputs`.
    gain : ndarray, shape (n,)
        State-feedback gain ``K`` (V per unit of each state), ``V = -K (x_hat - x_ref)``.
    estimator_gain : ndarray, shape (n, p)
        Kalman gain ``L`` of the measurement update ``x_post = x_prior + L (y - C x_prior)``.

    Notes
    -----
    Per sample ``k``: measurement update, control ``V_k = sat(V_ff - K (x_post - x_ref))``,
    time update ``x_prior = A x_post + B_V V_k`` with the saturated voltage.  For a constant
    reference ``x_ref`` is the arm at rest at ``theta_ref`` (a flexible joint untwisted,
    ``phi = theta_ref``) and ``V_ff = 0``; for a trajectory both come from
    :class:`~viscobeam_ros.control.trajectory.Feedforward` at the sample's time.  If ``t``
    shows that ``m > 1`` periods have passed since the previous update (a late or skipped
    sample), the estimate is first propagated over the ``m - 1`` missed periods with the
    voltage that was held meanwhile (at most :data:`MAX_CATCH_UP_PERIODS`).  The model is in
    deviations about rest at ``theta = 0`` with ``V = 0``; the dynamics do not depend on
    ``theta``, so the deviation of the hub angle is the hub angle itself.  The plant may
    carry the model extensions: a payload and a flexible joint are designed for (the joint's
    motor-side angle and rate are estimated); of friction the design sees the viscous part
    (the linearisation, docs/model.md), so Coulomb friction leaves a stuck offset that only
    integral action would remove.
    """

    name: ClassVar[str] = "lqg"

    def __init__(self, params: ArmParameters, design: LQGDesign | None = None) -> None:
        design = design or LQGDesign()
        self.system = ArmSystem(params, drive="motor")
        self.outputs = design.measured_outputs
        try:
            with np.errstate(over="raise", divide="raise", invalid="raise"):
                continuous = statespace.linearize(self.system, outputs=self.outputs)
                self.model = statespace.discretize(continuous, design.period)
        except NUMERIC_ERRORS as exc:
            raise build_error(params, "the LQG design model", exc) from None
        a, b, c = (np.asarray(m) for m in (self.model.A, self.model.B, self.model.C))
        self._a, self._bv, self._c = a, b[:, 0], c
        self.gain = _lqr_gain(a, b[:, :1], _state_weights(self.system, design),
                              design.voltage_weight)
        process = b @ np.diag([design.voltage_noise ** 2, design.torque_noise ** 2]) @ b.T
        self.estimator_gain = _kalman_gain(a, c, process,
                                           np.diag(design.measurement_noise ** 2))
        self.feedforward = Feedforward(self.system)
        super().__init__(design)

    # -- design facts ------------------------------------------------------------------------
    def closed_loop_eigenvalues(self) -> np.ndarray:
        """Continuous-equivalent eigenvalues ``log(z) / dt`` of ``A - B_V K``, 1/s."""
        return _continuous(np.linalg.eigvals(self._a - np.outer(self._bv, self.gain)),
                           self.period)

    def estimator_eigenvalues(self) -> np.ndarray:
        """Continuous-equivalent eigenvalues of the estimation error ``A - L C A``, 1/s."""
        return _continuous(np.linalg.eigvals(self._a - self.estimator_gain @ self._c @ self._a),
                           self.period)

    @property
    def state_estimate(self) -> np.ndarray:
        """Copy of the current (a-priori) state estimate, shape (n,), SI units."""
        return self._x_prior.copy()

    # -- interface ---------------------------------------------------------------------------
    def reset(self, measurement: Measurement | None = None) -> None:
        """Estimate: at rest, at the measured hub angle (0 without a measurement); the
        shaping restarts there."""
        self._restart_shaping(measurement)
        theta = 0.0 if measurement is None else float(measurement.theta)
        self._x_prior = self.system.rest_state(theta if math.isfinite(theta) else 0.0)
        self._last: tuple[float, float] | None = None  # (t, voltage) of the last update
        #: Sample periods the estimate was propagated over without an update (late calls).
        self.missed_periods = 0

    def update(self, t: float, measurement: Measurement) -> float:
        """Measurement update, saturated LQR voltage, time update with that voltage."""
        y = measurement.vector(self.outputs)
        if self._last is not None:
            missed = min(int(round((t - self._last[0]) / self.period)) - 1,
                         MAX_CATCH_UP_PERIODS)
            for _ in range(missed):
                self._x_prior = self._a @ self._x_prior + self._bv * self._last[1]
            self.missed_periods += max(missed, 0)
        x_post = self._x_prior + self.estimator_gain @ (y - self._c @ self._x_prior)
        ref = self.reference_sample(t)
        x_ref = self.feedforward.state(ref)
        v_ff = self.feedforward.voltage(ref) if self.trajectory is not None else 0.0
        voltage = self.saturate(v_ff - float(self.gain @ (x_post - x_ref)))
        self._x_prior = self._a @ x_post + self._bv * voltage
        self._last = (float(t), voltage)
        return voltage


def _state_weights(system: ArmSystem, design: LQGDesign) -> np.ndarray:
    """Diagonal ``Q`` (n, n) of the LQR cost on hub angle, hub rate, tip and tip rate."""
    lay = system.layout
    q = np.zeros(lay.size)
    q[lay.theta] = design.theta_weight
    q[lay.omega] = design.rate_weight
    q[lay.tip] = design.tip_weight
    q[lay.wdot.stop - 1] = design.tip_rate_weight
    return np.diag(q)


def _solve_are(what: str, solve: Callable[[], np.ndarray]) -> np.ndarray:
    try:
        solution = solve()
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ParameterError(f"LQG design: the {what} Riccati equation has no stabilising "
                             f"solution for these parameters ({exc})") from None
    if not np.all(np.isfinite(solution)):
        raise ParameterError(f"LQG design: the {what} Riccati solution is not finite")
    return solution


def _lqr_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float) -> np.ndarray:
    """Discrete LQR gain ``K = (r + B^T P B)^-1 B^T P A``, shape (n,)."""
    rr = np.array([[r]])
    p = _solve_are("LQR", lambda: solve_discrete_are(a, b, q, rr))
    return np.linalg.solve(rr + b.T @ p @ b, b.T @ p @ a)[0]


def _kalman_gain(a: np.ndarray, c: np.ndarray, w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Steady-state Kalman gain (current-estimator form) ``L = P C^T (C P C^T + V)^-1``."""
    p = _solve_are("Kalman filter", lambda: solve_discrete_are(a.T, c.T, w, v))
    return np.linalg.solve(c @ p @ c.T + v, c @ p).T


def _continuous(z: np.ndarray, dt: float) -> np.ndarray:
    return np.log(z.astype(complex)) / dt


def make_controller(name: str, params: ArmParameters | None = None,
                    values: Mapping[str, Any] | None = None) -> Controller:
    """Build controller ``name`` with design ``values`` (field name -> value) over defaults.

    Parameters
    ----------
    name : {"pd", "lqg"}
        Controller.
    params : ArmParameters, optional
        Plant model of the LQG design (default: the paper's arm); unused by PD.
    values : mapping, optional
        Design parameters to change.

    Raises
    ------
    ParameterError
        For an unknown or invalid design parameter (named) or a failed design.
    """
    design = design_class(name)().with_values(values or {})
    if name == "pd":
        return PDController(design)
    return LQGController(params or ArmParameters(), design)
