"""Exact frequencies of the continuous arm: the independent reference of the extensions.

The Euler-Bernoulli link clamped at radius ``r`` to a hub, with a tip payload (mass ``M``,
rotary inertia ``J``) and, optionally, a flexible joint to a motor-side inertia: its natural
frequencies are the roots of a transcendental frequency equation, solved here without any
discretisation (a 4 x 4 or 5 x 5 determinant in ``beta L``, bracketed and refined by
:func:`scipy.optimize.brentq`).  Nothing here uses the finite-difference model; the
validation (docs/validation.md) compares the two.  Derivation: docs/model.md, "Extensions".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..model.parameters import ArmParameters

#: Grid points per unit of ``beta L`` of the root bracketing (roots of the arm are at least
#: ~1 apart in ``beta L``; a much finer grid than that cannot miss a simple root).
GRID_PER_UNIT = 200
#: Smallest ``beta L`` of the scan (``beta L = 0`` is the free hub's rigid rotation).
BETA_MIN = 1e-3


@dataclass(frozen=True)
class ContinuumArm:
    """The continuous arm in the nondimensional numbers of its frequency equation.

    Attributes
    ----------
    radius : float
        ``r / L``.
    tip_mass : float
        ``M / (rho L)``.
    tip_inertia : float
        ``J / (rho L^3)``.
    hub_inertia : float or None
        ``I_H / (rho L^3)``; ``None`` for a hub held fixed (clamped root).
    motor_inertia : float
        ``J_r / (rho L^3)`` of the motor side of a flexible joint (0: rigid joint).
    joint_stiffness : float
        ``k_j L^2 / EI`` of the flexible joint (ignored without a motor side).
    """

    radius: float = 0.0
    tip_mass: float = 0.0
    tip_inertia: float = 0.0
    hub_inertia: float | None = None
    motor_inertia: float = 0.0
    joint_stiffness: float = 0.0

    @classmethod
    def from_parameters(cls, params: ArmParameters, clamped: bool = False,
                        motor_side: float = 0.0) -> "ContinuumArm":
        """The arm of ``params``: its hub (``clamped``: held fixed), payload and, if
        ``params.joint.flexible``, the joint to a motor side of inertia ``motor_side``
        (kg m^2, e.g. ``N^2 J_m``); with a rigid joint ``motor_side`` is added to the hub."""
        beam = params.beam
        rho, length, ei = beam.mass_per_length, beam.length, beam.flexural_rigidity
        unit = rho * length ** 3
        flexible = params.joint.flexible and motor_side > 0.0
        hub = None if clamped else (params.hub.inertia + (0.0 if flexible else motor_side))
        return cls(radius=beam.hub_radius / length, tip_mass=params.payload.mass / (rho * length),
                   tip_inertia=params.payload.inertia / unit,
                   hub_inertia=None if hub is None else hub / unit,
                   motor_inertia=motor_side / unit if flexible else 0.0,
                   joint_stiffness=params.joint.stiffness * length ** 2 / ei if flexible
                   else 0.0)

    def determinant(self, b: float) -> float:
        """The frequency equation at ``b = beta L`` (zero at each natural frequency).

        Unknowns ``Y(xi) = A cos b xi + B sin b xi + C cosh b xi + D sinh b xi`` (``xi`` the
        distance from the root over ``L``) and the hub angle ``Theta`` (as ``L Theta``).
        Rows: ``Y(0) = r Theta``, ``Y'(0) = Theta`` (clamped to the hub); at the tip
        ``Y'' = b^4 j Y'`` (the payload's rotary inertia turns with the slope) and
        ``Y''' = -b^4 mu Y`` (its mass); the hub's angular momentum
        ``b^4 iota_eff Theta = (r/L) Y'''(0) - Y''(0)`` with, for a flexible joint,
        ``iota_eff = iota_H + k J_r / (k - omega^2 J_r)`` (multiplied out: no poles).
        Columns are scaled by ``1 / cosh b`` for the hyperbolic terms.
        """
        c, s, ch, sh = math.cos(b), math.sin(b), math.cosh(b), math.sinh(b)
        scale = 1.0 / ch
        b2, b3, b4 = b * b, b ** 3, b ** 4
        # value and derivatives d^k/dxi^k of the four functions at xi = 0 and xi = 1
        at0 = np.array([[1.0, 0.0, scale, 0.0],
                        [0.0, b, 0.0, b * scale],
                        [-b2, 0.0, b2 * scale, 0.0],
                        [0.0, -b3, 0.0, b3 * scale]])
        at1 = np.array([[c, s, 1.0, sh * scale],
                        [-b * s, b * c, b * sh * scale, b],
                        [-b2 * c, -b2 * s, b2, b2 * sh * scale],
                        [b3 * s, -b3 * c, b3 * sh * scale, b3]])
        tip = np.array([at1[2] - b4 * self.tip_inertia * at1[1],
                        at1[3] + b4 * self.tip_mass * at1[0]])
        if self.hub_inertia is None:
            return float(np.linalg.det(np.vstack([at0[0], at0[1], tip])))
        m = np.zeros((5, 5))
        m[0, :4], m[0, 4] = at0[0], -self.radius
        m[1, :4], m[1, 4] = at0[1], -1.0
        m[2:4, :4] = tip
        # omega^2 J_r / k = b^4 (J_r / rho L^3) / (k L^2 / EI)
        detune = 1.0
        hub = self.hub_inertia
        if self.motor_inertia > 0.0:
            detune = 1.0 - b4 * self.motor_inertia / self.joint_stiffness
            hub = self.hub_inertia * detune + self.motor_inertia
        m[4, :4] = -detune * (self.radius * at0[3] - at0[2])
        m[4, 4] = b4 * hub
        return float(np.linalg.det(m))

    def roots(self, count: int = 3, beta_max: float | None = None) -> np.ndarray:
        """The first ``count`` roots ``beta_k L`` (ascending), shape (count,).

        Raises
        ------
        ValueError
            If fewer than ``count`` roots lie below ``beta_max`` (default ``3 (count + 1)``).
        """
        top = beta_max if beta_max is not None else 3.0 * (count + 1)
        grid = np.linspace(BETA_MIN, top, int(GRID_PER_UNIT * top) + 1)
        values = np.array([self.determinant(b) for b in grid])
        found = []
        for k in np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]:
            found.append(brentq(self.determinant, grid[k], grid[k + 1], xtol=1e-14,
                                rtol=4 * np.finfo(float).eps, maxiter=200))
            if len(found) == count:
                return np.array(found)
        raise ValueError(f"only {len(found)} roots below beta L = {top:g}")


def frequencies(params: ArmParameters, count: int = 3, clamped: bool = False,
                motor_side: float = 0.0) -> np.ndarray:
    """First ``count`` natural frequencies (rad/s) of the continuous arm of ``params``
    (undamped; see :meth:`ContinuumArm.from_parameters` for ``clamped`` and ``motor_side``)."""
    arm = ContinuumArm.from_parameters(params, clamped, motor_side)
    beam = params.beam
    scale = math.sqrt(beam.flexural_rigidity / (beam.mass_per_length * beam.length ** 4))
    return arm.roots(count) ** 2 * scale


def two_inertia_frequency(stiffness: float, motor_side: float, hub_side: float) -> float:
    """Closed form of a rigid link on a flexible joint: ``sqrt(k (1/J_m + 1/J_h))``, rad/s
    (``k`` in N m/rad, inertias in kg m^2)."""
    return math.sqrt(stiffness * (1.0 / motor_side + 1.0 / hub_side))
