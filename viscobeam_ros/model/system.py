"""The flexible arm as one ODE system ``dx/dt = f(t, x, u)``: equations of motion and energy.

:class:`ArmSystem` couples hub, viscoelastic link and, for the ``"motor"`` drive, the DC
motor (state ``[i, theta, w, theta_dot, w_dot]``, input ``[V, T_dist]``); the ``"torque"``
drive takes a hub torque and ``"prescribed"`` imposes the hub acceleration.  Options: a tip
payload, a flexible joint (motor-side angle and rate join the state) and friction at the
gearbox output.  Accelerations cost O(n) (arrow mass matrix); with ``eta = 0``, no joint
damping, no friction and no input :meth:`ArmSystem.energy` is an exact invariant.  Equations,
drives and extensions: docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arrays import FloatArray
from .beam import BeamHubModel
from .parameters import NUMERIC_ERRORS, ArmParameters, ParameterError, build_error

#: Drives: which actuator turns the hub.
DRIVES = ("motor", "torque", "prescribed")
#: Largest payload, in units of the link's own mass rho L (``payload.mass``) and of rho L^3
#: (``payload.inertia``).  Beyond it the link is a massless spring under the payload and
#: the rotational forces (treated as weak) dominate: a 5 ms, 0.5 N m pulse on the softest
#: links in range, at 1 ms, balances its energy to 4e-6 at 100 rho L, 4e-5 at 1000 rho L and
#: 1e-4 at 5e4 rho L (the power-balance bound of every run, sim/simulator.py).
PAYLOAD_MAX_RATIO = 100.0


@dataclass(frozen=True)
class StateLayout:
    """Index map of the state vector.

    ``X = [i, phi, theta, w_1..w_n, phi_dot, theta_dot, w_dot_1..w_dot_n]``: the armature
    current (motor drive only), then the generalised coordinates ``q`` and their rates ``v``.
    ``q = [phi, theta, w]`` with a flexible joint (``phi``: the motor-side angle, i.e. the
    gearbox output), ``[theta, w]`` with a rigid one.  ``q[0]`` is always the gearbox output,
    where the actuator torque and the friction act.

    Attributes
    ----------
    n : int
        Number of beam unknowns.
    has_current : bool
        ``True`` for the motor drive (armature current first).
    flexible_joint : bool
        ``True`` if the motor-side angle ``phi`` and rate are states.
    """

    n: int
    has_current: bool
    flexible_joint: bool = False

    @property
    def offset(self) -> int:
        """Index of the first generalised coordinate."""
        return 1 if self.has_current else 0

    @property
    def hub(self) -> int:
        """Position of ``theta`` in ``q`` (0 rigid, 1 with a flexible joint)."""
        return 1 if self.flexible_joint else 0

    @property
    def coordinates(self) -> int:
        """Number of generalised coordinates, ``n + 1`` (rigid) or ``n + 2``."""
        return self.n + 1 + self.hub

    @property
    def size(self) -> int:
        return 2 * self.coordinates + self.offset

    @property
    def current(self) -> int | None:
        return 0 if self.has_current else None

    @property
    def motor_angle(self) -> int | None:
        """Index of the motor-side angle ``phi`` (``None`` with a rigid joint)."""
        return self.offset if self.flexible_joint else None

    @property
    def motor_rate(self) -> int | None:
        """Index of the motor-side rate ``phi_dot`` (``None`` with a rigid joint)."""
        return self.offset + self.coordinates if self.flexible_joint else None

    @property
    def theta(self) -> int:
        return self.offset + self.hub

    @property
    def w(self) -> slice:
        return slice(self.theta + 1, self.theta + 1 + self.n)

    @property
    def omega(self) -> int:
        return self.offset + self.coordinates + self.hub

    @property
    def wdot(self) -> slice:
        return slice(self.omega + 1, self.size)

    @property
    def q(self) -> slice:
        """Generalised coordinates ``[phi, theta, w]`` (``[theta, w]`` rigid)."""
        return slice(self.offset, self.offset + self.coordinates)

    @property
    def v(self) -> slice:
        """Generalised velocities ``[phi_dot, theta_dot, w_dot]`` (``[theta_dot, w_dot]``)."""
        return slice(self.offset + self.coordinates, self.size)

    @property
    def output_angle(self) -> int:
        """Index of the gearbox-output angle ``q[0]`` (``phi``, or ``theta`` if rigid)."""
        return self.offset

    @property
    def output_rate(self) -> int:
        """Index of the gearbox-output rate ``v[0]``, where friction acts."""
        return self.offset + self.coordinates

    @property
    def tip(self) -> int:
        return self.theta + self.n

    def names(self) -> list[str]:
        """State names, in order."""
        names = ["current"] if self.has_current else []
        motor = ["motor_angle"] if self.flexible_joint else []
        names += motor + ["theta"] + [f"w_{i}" for i in range(1, self.n + 1)]
        names += [f"{m}_dot" for m in motor]
        names += ["theta_dot"] + [f"w_dot_{i}" for i in range(1, self.n + 1)]
        return names


class ArmSystem:
    """Coupled hub, viscoelastic link and (optionally) DC motor.

    Parameters
    ----------
    params : ArmParameters
        Validated parameters.
    drive : {"motor", "torque", "prescribed"}
        Actuator, see the module docstring.

    Raises
    ------
    ParameterError
        For parameters no model can be built from, e.g. a flexible joint without a
        motor-side inertia or with a prescribed hub motion.

    Notes
    -----
    The object is immutable after construction; the state lives outside it (a plain
    array), so one system serves any number of integrators.
    """

    OUTPUT_NAMES = ("theta", "tip_deflection")

    def __init__(self, params: ArmParameters, drive: str = "motor") -> None:
        if drive not in DRIVES:
            raise ValueError(f"drive must be one of {', '.join(DRIVES)}, got {drive!r}")
        self.params = params
        self.drive = drive
        try:
            with np.errstate(over="raise", divide="raise", invalid="raise"):
                self._build(params, drive)
        except ParameterError:
            raise
        except NUMERIC_ERRORS as exc:
            raise build_error(params, "the arm's matrices", exc) from None

    def _build(self, params: ArmParameters, drive: str) -> None:
        _check_payload(params)
        self.beam = BeamHubModel.from_parameters(params)
        joint, motor, friction = params.joint, params.motor, params.friction
        self.flexible = joint.flexible
        self.layout = StateLayout(self.beam.n, drive == "motor", self.flexible)
        reflected = motor.gear_ratio ** 2 * motor.rotor_inertia
        if self.flexible:
            if drive == "prescribed":
                raise ParameterError("joint.flexible = true needs a free hub (drive motor or "
                                     "torque): a prescribed hub motion leaves the joint "
                                     "nothing to do")
            if reflected <= 0.0:
                raise ParameterError("joint.flexible = true needs a motor-side inertia: "
                                     "motor.rotor_inertia must be > 0 (the motor side is "
                                     "N^2 J_m)")
        #: Motor-side (gearbox output) inertia ``N^2 J_m`` of a flexible joint, kg m^2.
        self.motor_inertia = reflected if self.flexible else 0.0
        #: Joint stiffness and damping (0 with a rigid joint), N m/rad and N m s/rad.
        self.joint_stiffness = joint.stiffness if self.flexible else 0.0
        self.joint_damping = joint.damping if self.flexible else 0.0
        #: Friction at the gearbox output: Coulomb and breakaway torque (N m), viscous
        #: coefficient (N m s/rad).
        self.coulomb, self.breakaway = friction.coulomb, friction.breakaway
        self.viscous_friction = friction.viscous
        #: ``True`` if Coulomb friction or stiction make the friction torque set-valued.
        self.set_valued_friction = friction.set_valued
        rigid_motor = drive == "motor" and not self.flexible
        extra = reflected if rigid_motor else 0.0
        #: Hub-axis inertia with the beam undeformed (the motor side excluded with a
        #: flexible joint), kg m^2.
        self.hub_inertia = self.beam.rigid_inertia + extra
        if drive != "prescribed":        # a prescribed hub's inertia plays no role
            self.beam.check_hub_inertia(params, extra)
        # Schur complement of the mass matrix at w = 0: J_0 - b^T M_w^-1 b.
        self._schur0 = self.hub_inertia - float(np.sum(self.beam.coupling * self.beam.x))
        scales = (self.hub_inertia, self._schur0, self.beam.damping_factor,
                  float(np.max(self.beam.stiffness.diagonals[0])),
                  float(np.max(self.beam.beam_mass.diagonals[0])))
        if not all(math.isfinite(v) for v in scales):
            raise FloatingPointError("a matrix entry is not finite")

    # -- description -------------------------------------------------------------------
    @property
    def input_names(self) -> tuple[str, ...]:
        return {"motor": ("voltage", "disturbance_torque"), "torque": ("hub_torque",),
                "prescribed": ("hub_acceleration",)}[self.drive]

    @property
    def n_inputs(self) -> int:
        return len(self.input_names)

    def rest_state(self, theta: float = 0.0) -> FloatArray:
        """State at rest with hub angle ``theta`` (rad); a flexible joint unloaded
        (``phi = theta``)."""
        x = np.zeros(self.layout.size)
        x[self.layout.theta] = theta
        if self.flexible:
            x[self.layout.motor_angle] = theta
        return x

    # -- dynamics ----------------------------------------------------------------------
    def actuator_torque(self, x: FloatArray, u: FloatArray) -> float:
        """Torque of the drive at the gearbox output, N m: ``N K_m i`` (motor) or ``T``
        (torque); for a prescribed motion the torque that produces it (:meth:`hub_torque`)."""
        if self.drive == "motor":
            current: float = x[0]
            return self.params.motor.torque_gain * current
        if self.drive == "prescribed":
            return self.hub_torque(x, u)
        return float(u[0])

    def joint_torque(self, x: FloatArray) -> float:
        """Torque of a flexible joint on the hub, ``k_j (phi - theta) + c_j (phi' - theta')``,
        N m (0 with a rigid joint)."""
        if not self.flexible:
            return 0.0
        angle, rate = self._motor_side(x)
        hub_angle: float = x[self.layout.theta]
        hub_rate: float = x[self.layout.omega]
        return self.joint_stiffness * (angle - hub_angle) + self.joint_damping * (rate - hub_rate)

    def _motor_side(self, x: FloatArray) -> tuple[float, float]:
        """Motor-side angle ``phi`` (rad) and rate ``phi'`` (rad/s) of a flexible joint."""
        lay = self.layout
        assert lay.motor_angle is not None and lay.motor_rate is not None, \
            "a rigid joint has no motor side"
        angle: float = x[lay.motor_angle]
        rate: float = x[lay.motor_rate]
        return angle, rate

    def hub_torque(self, x: FloatArray, u: FloatArray) -> float:
        """Torque the drive applies to the hub, N m (friction and disturbance excluded).

        ``N K_m i`` (motor) or ``T`` (torque) with a rigid joint, the joint torque with a
        flexible one; for a prescribed motion the torque that produces it,
        ``J(w) theta'' + b^T w'' + 2 theta' w^T S w'`` plus what overcomes the friction.
        """
        if self.flexible:
            return self.joint_torque(x)
        if self.drive == "motor":
            current: float = x[0]
            return self.params.motor.torque_gain * current
        if self.drive == "prescribed":
            lay, beam = self.layout, self.beam
            w, om, wd = x[lay.w], x[lay.omega], x[lay.wdot]
            sw = beam.spin.matvec(w)
            acc = self.accelerations(x, u)
            torque = float((self.hub_inertia + w @ sw) * acc[0] + beam.coupling @ acc[1:]
                           + 2.0 * om * (wd @ sw))
            return torque - self.sliding_friction(om)
        return float(u[0])

    def external_hub_torque(self, x: FloatArray, u: FloatArray) -> float:
        """All torque on the hub but friction: drive (or joint) plus disturbance, N m (not
        for ``prescribed``)."""
        if self.flexible:
            torque = self.joint_torque(x)
            return torque + float(u[1]) if self.drive == "motor" else torque
        if self.drive == "motor":
            current: float = x[0]
            return self.params.motor.torque_gain * current + float(u[1])
        return float(u[0])

    def sliding_friction(self, rate: float) -> float:
        """Friction torque at a gearbox-output rate ``rate`` (rad/s) that is not zero,
        ``-T_c sign(rate) - c_v rate`` (0 at rest), N m."""
        if rate == 0.0:
            return 0.0
        return -math.copysign(self.coulomb, rate) - self.viscous_friction * rate

    def friction_torque(self, rate: float, driving: float) -> float:
        """Friction torque at the gearbox output, N m (docs/model.md, "Friction").

        Sliding (``rate != 0``): :meth:`sliding_friction`.  At rest it holds the output while
        the torque ``driving`` that would otherwise accelerate it stays within the breakaway
        torque ``T_s`` (returns ``-driving``), and opposes it with ``T_c`` beyond.

        Parameters
        ----------
        rate : float
            Gearbox-output rate, rad/s.
        driving : float
            Generalised force on the output without friction, N m (per unit of the
            output's effective inertia, it is the acceleration friction has to cancel).
        """
        if rate != 0.0:
            return self.sliding_friction(rate)
        if abs(driving) <= self.breakaway:
            return -driving
        return -math.copysign(self.coulomb, driving)

    def accelerations(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Generalised accelerations ``q''`` (``[phi'', theta'', w'']`` or
        ``[theta'', w'']``), shape (coordinates,), O(n)."""
        lay, beam = self.layout, self.beam
        w, om, wd = x[lay.w], x[lay.omega], x[lay.wdot]
        sw = beam.spin.matvec(w)
        tau_w = om * om * sw - beam.stiffness.matvec(w + beam.damping_factor * wd)
        acc = np.empty(lay.coordinates)
        hub = lay.hub
        if self.drive == "prescribed":
            theta_dd = float(u[0])
        else:
            tau_theta = self.external_hub_torque(x, u) - 2.0 * om * float(wd @ sw)
            schur = self._schur0 + float(w @ sw)
            driving = tau_theta - float(beam.x @ tau_w)
            if self.flexible:
                motor = self.actuator_torque(x, u) - self.joint_torque(x)
                if self.viscous_friction or self.set_valued_friction:
                    motor += self.friction_torque(self._motor_side(x)[1], motor)
                acc[0] = motor / self.motor_inertia
            elif self.viscous_friction or self.set_valued_friction:
                driving += self.friction_torque(om, driving)
            theta_dd = driving / schur
        acc[hub] = theta_dd
        acc[hub + 1:] = beam.mass_solve(tau_w) - beam.x * theta_dd
        return acc

    def f(self, t: float, x: FloatArray, u: FloatArray) -> FloatArray:
        """Right-hand side ``dx/dt`` for state ``x`` (shape ``(layout.size,)``) and input ``u``.

        ``t`` (s) is accepted for the ``f(t, x, u)`` contract; the system is autonomous.
        """
        lay = self.layout
        dx = np.empty_like(x, dtype=float)
        dx[lay.q] = x[lay.v]
        dx[lay.v] = self.accelerations(x, u)
        if lay.has_current:
            m = self.params.motor
            dx[0] = (u[0] - m.resistance * x[0]
                     - m.torque_gain * x[lay.output_rate]) / m.inductance
        return dx

    # -- generalised matrices ------------------------------------------------------------
    def mass_matrix(self, w: FloatArray) -> FloatArray:
        """Dense mass matrix ``M(q)`` of all generalised coordinates (the motor side's
        ``N^2 J_m`` first with a flexible joint), shape (coordinates, coordinates)."""
        beam = self.beam
        inner = beam.mass_matrix(w, self.hub_inertia - beam.rigid_inertia)
        if not self.flexible:
            return inner
        m = np.zeros((self.layout.coordinates,) * 2)
        m[0, 0] = self.motor_inertia
        m[1:, 1:] = inner
        return m

    # -- energy ------------------------------------------------------------------------
    def energy(self, x: FloatArray) -> float:
        """Total stored energy, J: kinetic + bending + magnetic ``L' i^2 / 2`` (+ motor side
        ``N^2 J_m phi'^2 / 2`` and joint spring ``k_j (phi - theta)^2 / 2``)."""
        lay, beam = self.layout, self.beam
        w, wd = x[lay.w], x[lay.wdot]
        om: float = x[lay.omega]
        j = self.hub_inertia + float(w @ beam.spin.matvec(w))
        kinetic = 0.5 * j * om * om + om * float(beam.coupling @ wd) \
            + 0.5 * float(wd @ beam.mass_matvec(wd))
        bending = 0.5 * float(w @ beam.stiffness.matvec(w))
        current: float = x[0] if lay.has_current else 0.0
        magnetic = 0.5 * self.params.motor.inductance * current ** 2
        total = kinetic + bending + magnetic
        if self.flexible:
            motor_angle, motor_rate = self._motor_side(x)
            hub_angle: float = x[lay.theta]
            twist = motor_angle - hub_angle
            total += 0.5 * (self.motor_inertia * motor_rate ** 2
                            + self.joint_stiffness * twist * twist)
        return total

    def input_power(self, x: FloatArray, u: FloatArray) -> float:
        """Power delivered by the inputs, W (``V i + T_dist theta'``, else the drive torque
        times the gearbox-output rate)."""
        om: float = x[self.layout.omega]
        if self.drive == "motor":
            current: float = x[0]
            return float(u[0]) * current + float(u[1]) * om
        if self.drive == "prescribed":
            return self.hub_torque(x, u) * om
        rate: float = x[self.layout.output_rate]
        return float(u[0]) * rate

    def dissipation_parts(self, x: FloatArray, coulomb: bool = True) -> dict[str, float]:
        """Dissipated power by mechanism, W (each >= 0).

        Keys: ``viscoelastic`` (Kelvin-Voigt), ``resistive`` (armature), ``joint`` (joint
        damper), ``friction`` (viscous, plus sliding Coulomb ``T_c |rate|`` if
        ``coulomb``; the integrators book the Coulomb work of each step themselves).
        """
        lay, beam = self.layout, self.beam
        wd = x[lay.wdot]
        parts: dict[str, float] = {
            "viscoelastic": beam.damping_factor * float(wd @ beam.stiffness.matvec(wd)),
            "resistive": self.params.motor.resistance * x[0] ** 2 if lay.has_current else 0.0,
            "joint": 0.0, "friction": 0.0}
        if self.flexible:
            parts["joint"] = self.joint_damping * (self._motor_side(x)[1] - x[lay.omega]) ** 2
        rate = x[lay.output_rate]
        parts["friction"] = self.viscous_friction * rate * rate \
            + (self.coulomb * abs(rate) if coulomb else 0.0)
        return parts

    def dissipation(self, x: FloatArray, coulomb: bool = True) -> float:
        """Power dissipated by damping, armature resistance and friction, W (>= 0); see
        :meth:`dissipation_parts`."""
        wd = x[self.layout.wdot]
        power = self.beam.damping_factor * float(wd @ self.beam.stiffness.matvec(wd))
        if self.layout.has_current:
            power += self.params.motor.resistance * x[0] ** 2
        if self.flexible or self.viscous_friction or self.set_valued_friction:
            parts = self.dissipation_parts(x, coulomb)
            power += parts["joint"] + parts["friction"]
        return power

    # -- outputs -----------------------------------------------------------------------
    def outputs(self, x: FloatArray) -> FloatArray:
        """Measured outputs ``Y = [theta, w_tip]`` (Eq. 45), rad and m."""
        return np.array([x[self.layout.theta], x[self.layout.tip]])

    def deflection_profile(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Node positions from the hub axis (m) and deflections (m), root node included."""
        xs = np.concatenate(([self.params.beam.hub_radius], self.beam.x))
        return xs, np.concatenate(([0.0], x[self.layout.w]))


def _check_payload(params: ArmParameters) -> None:
    """Raise ParameterError for a payload beyond :data:`PAYLOAD_MAX_RATIO` times the link's."""
    beam, payload = params.beam, params.payload
    link = beam.mass_per_length * beam.length
    for key, value, unit, scale in (("payload.mass", payload.mass, "kg", link),
                                    ("payload.inertia", payload.inertia, "kg m^2",
                                     link * beam.length ** 2)):
        if value > PAYLOAD_MAX_RATIO * scale:
            raise ParameterError(
                f"{key} = {value:g} {unit} is more than {PAYLOAD_MAX_RATIO:g} times the "
                f"link's own (rho L{'^3' if unit != 'kg' else ''} = {scale:.4g} {unit}, from "
                f"beam.mass_per_length and beam.length): the model's link is then a massless "
                f"spring under the payload; allowed: <= {PAYLOAD_MAX_RATIO * scale:.4g} {unit}")
