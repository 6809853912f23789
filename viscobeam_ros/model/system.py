"""The flexible arm as one ODE system ``dx/dt = f(t, x, u)``: equations of motion and energy.

:class:`ArmSystem` couples hub, viscoelastic link and, for the ``"motor"`` drive, the DC
motor (state ``[i, theta, w, theta_dot, w_dot]``, input ``[V, T_dist]``); the ``"torque"``
drive takes a hub torque and ``"prescribed"`` imposes the hub acceleration.  Accelerations
cost O(n) (arrow mass matrix); with ``eta = 0`` and no input :meth:`ArmSystem.energy` is an
exact invariant.  Equations and drives: docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .beam import BeamHubModel
from .parameters import NUMERIC_ERRORS, ArmParameters, ParameterError, build_error

#: Drives: which actuator turns the hub.
DRIVES = ("motor", "torque", "prescribed")


@dataclass(frozen=True)
class StateLayout:
    """Index map of the state vector.

    Attributes
    ----------
    n : int
        Number of beam unknowns.
    has_current : bool
        ``True`` for the motor drive (armature current first).
    """

    n: int
    has_current: bool

    @property
    def offset(self) -> int:
        return 1 if self.has_current else 0

    @property
    def size(self) -> int:
        return 2 * self.n + 2 + self.offset

    @property
    def current(self) -> int | None:
        return 0 if self.has_current else None

    @property
    def theta(self) -> int:
        return self.offset

    @property
    def w(self) -> slice:
        return slice(self.offset + 1, self.offset + 1 + self.n)

    @property
    def omega(self) -> int:
        return self.offset + 1 + self.n

    @property
    def wdot(self) -> slice:
        return slice(self.offset + 2 + self.n, self.size)

    @property
    def q(self) -> slice:
        """Generalised coordinates ``[theta, w]``."""
        return slice(self.offset, self.offset + 1 + self.n)

    @property
    def v(self) -> slice:
        """Generalised velocities ``[theta_dot, w_dot]``."""
        return slice(self.offset + 1 + self.n, self.size)

    @property
    def tip(self) -> int:
        return self.offset + self.n

    def names(self) -> list[str]:
        """State names with units, in order."""
        names = ["current"] if self.has_current else []
        names += ["theta"] + [f"w_{i}" for i in range(1, self.n + 1)]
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
        self.beam = BeamHubModel.from_parameters(params)
        self.layout = StateLayout(self.beam.n, drive == "motor")
        motor = params.motor
        reflected = motor.gear_ratio ** 2 * motor.rotor_inertia if drive == "motor" else 0.0
        #: Hub-axis inertia with the beam undeformed, kg m^2.
        self.hub_inertia = self.beam.rigid_inertia + reflected
        if drive != "prescribed":        # a prescribed hub's inertia plays no role
            self.beam.check_hub_inertia(params, reflected)
        # Schur complement of the mass matrix at w = 0: J_0 - b^T M_w^-1 b.
        self._schur0 = self.hub_inertia - float(np.sum(self.beam.coupling * self.beam.x))
        scales = (self.hub_inertia, self._schur0, self.beam.damping_factor,
                  float(np.max(self.beam.stiffness.diagonals[0])))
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

    def rest_state(self, theta: float = 0.0) -> np.ndarray:
        """State at rest with hub angle ``theta`` (rad)."""
        x = np.zeros(self.layout.size)
        x[self.layout.theta] = theta
        return x

    # -- dynamics ----------------------------------------------------------------------
    def hub_torque(self, x: np.ndarray, u: np.ndarray) -> float:
        """Torque applied to the hub by the actuator, N m.

        ``N K_m i`` (motor), ``T`` (torque), or for a prescribed motion the torque that
        produces it: ``J(w) theta'' + b^T w'' + 2 theta' w^T S w'``.
        """
        if self.drive == "motor":
            return self.params.motor.torque_gain * x[0]
        if self.drive == "prescribed":
            lay, beam = self.layout, self.beam
            w, om, wd = x[lay.w], x[lay.omega], x[lay.wdot]
            sw = beam.spin.matvec(w)
            acc = self.accelerations(x, u)
            return float((self.hub_inertia + w @ sw) * acc[0] + beam.coupling @ acc[1:]
                         + 2.0 * om * (wd @ sw))
        return float(u[0])

    def external_hub_torque(self, x: np.ndarray, u: np.ndarray) -> float:
        """All torque on the hub: actuator plus disturbance, N m (not for ``prescribed``)."""
        if self.drive == "motor":
            return self.params.motor.torque_gain * x[0] + float(u[1])
        return float(u[0])

    def accelerations(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Generalised accelerations ``[theta'', w'']``, shape (n+1,), O(n)."""
        lay, beam = self.layout, self.beam
        w, om, wd = x[lay.w], x[lay.omega], x[lay.wdot]
        sw = beam.spin.matvec(w)
        tau_w = om * om * sw - beam.stiffness.matvec(w + beam.damping_factor * wd)
        if self.drive == "prescribed":
            theta_dd = float(u[0])
        else:
            tau_theta = self.external_hub_torque(x, u) - 2.0 * om * float(wd @ sw)
            schur = self._schur0 + float(w @ sw)
            theta_dd = (tau_theta - float(beam.x @ tau_w)) / schur
        acc = np.empty(beam.n + 1)
        acc[0] = theta_dd
        acc[1:] = tau_w / beam.mass - beam.x * theta_dd
        return acc

    def f(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Right-hand side ``dx/dt`` for state ``x`` (shape (2n+2|3,)) and input ``u``.

        ``t`` (s) is accepted for the ``f(t, x, u)`` contract; the system is autonomous.
        """
        lay = self.layout
        dx = np.empty_like(x, dtype=float)
        dx[lay.q] = x[lay.v]
        dx[lay.v] = self.accelerations(x, u)
        if lay.has_current:
            m = self.params.motor
            dx[0] = (u[0] - m.resistance * x[0] - m.torque_gain * x[lay.omega]) / m.inductance
        return dx

    # -- energy ------------------------------------------------------------------------
    def energy(self, x: np.ndarray) -> float:
        """Total stored energy, J: kinetic + bending + magnetic ``L' i^2 / 2``."""
        lay, beam = self.layout, self.beam
        w, om, wd = x[lay.w], x[lay.omega], x[lay.wdot]
        j = self.hub_inertia + float(w @ beam.spin.matvec(w))
        kinetic = 0.5 * j * om * om + om * float(beam.coupling @ wd) \
            + 0.5 * float(wd @ (beam.mass * wd))
        bending = 0.5 * float(w @ beam.stiffness.matvec(w))
        magnetic = 0.5 * self.params.motor.inductance * x[0] ** 2 if lay.has_current else 0.0
        return kinetic + bending + magnetic

    def input_power(self, x: np.ndarray, u: np.ndarray) -> float:
        """Power delivered by the inputs, W (``V i + T_dist theta'``, else hub torque times
        ``theta'``)."""
        om = x[self.layout.omega]
        if self.drive == "motor":
            return float(u[0]) * x[0] + float(u[1]) * om
        return self.hub_torque(x, u) * om

    def dissipation(self, x: np.ndarray) -> float:
        """Power dissipated by Kelvin-Voigt damping and armature resistance, W (>= 0)."""
        wd = x[self.layout.wdot]
        power = self.beam.damping_factor * float(wd @ self.beam.stiffness.matvec(wd))
        if self.layout.has_current:
            power += self.params.motor.resistance * x[0] ** 2
        return power

    # -- outputs -----------------------------------------------------------------------
    def outputs(self, x: np.ndarray) -> np.ndarray:
        """Measured outputs ``Y = [theta, w_tip]`` (Eq. 45), rad and m."""
        return np.array([x[self.layout.theta], x[self.layout.tip]])

    def deflection_profile(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Node positions from the hub axis (m) and deflections (m), root node included."""
        xs = np.concatenate(([self.params.beam.hub_radius], self.beam.x))
        return xs, np.concatenate(([0.0], x[self.layout.w]))


def make_system(params: ArmParameters | None = None, drive: str = "motor") -> ArmSystem:
    """Convenience: the arm with ``params`` (defaults: the paper's system)."""
    return ArmSystem(params or ArmParameters(), drive)
