"""Armature-controlled DC motor with gearbox driving a rigid load (paper, Section 6).

State ``[theta, omega, i]`` (load angle rad, load rate rad/s, armature current A), input
``[V, T_L]`` (armature voltage V, load torque N m), Eq. 37-38::

    J_e omega' = N K_m i - T_L,        J_e = J + N^2 J_m
    L' i'      = V - R i - N K_m omega

The model is linear and time invariant, so its response to a piecewise-constant input is
exact through the matrix exponential (:meth:`DCMotor.simulate`).  The coupled arm
(:mod:`viscobeam_ros.model.system`) uses the same electrical equation with the beam and hub in
place of the rigid load ``J``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .arrays import FloatArray
from .parameters import MotorParameters

STATE_NAMES = ("theta", "omega", "current")
INPUT_NAMES = ("voltage", "load_torque")
OUTPUT_NAMES = ("theta", "omega")


@dataclass(frozen=True)
class DCMotor:
    """Linear DC motor of Eq. 37-38.

    Parameters
    ----------
    params : MotorParameters
        Motor constants; ``load_inertia`` is the rigid load ``J``.
    """

    params: MotorParameters

    @property
    def matrices(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(A, B, C, D)`` of Eq. 37-38, shapes (3, 3), (3, 2), (2, 3), (2, 2)."""
        p = self.params
        je, g = p.effective_inertia, p.torque_gain
        a = np.array([[0.0, 1.0, 0.0],
                      [0.0, 0.0, g / je],
                      [0.0, -g / p.inductance, -p.resistance / p.inductance]])
        b = np.array([[0.0, 0.0],
                      [0.0, -1.0 / je],
                      [1.0 / p.inductance, 0.0]])
        c = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        return a, b, c, np.zeros((2, 2))

    def f(self, t: float, x: FloatArray, u: FloatArray) -> FloatArray:
        """Dynamics ``dx/dt``; ``x`` shape (3,), ``u`` shape (2,)."""
        a, b, _, _ = self.matrices
        return a @ x + b @ u

    def steady_speed(self, voltage: float) -> float:
        """Load speed with constant voltage and no load torque, rad/s: ``V / (N K_m)``."""
        return voltage / self.params.torque_gain

    @property
    def electrical_time_constant(self) -> float:
        """``L' / R`` in s."""
        return self.params.inductance / self.params.resistance

    def simulate(self, x0: FloatArray, inputs: FloatArray, dt: float) -> FloatArray:
        """Exact response to a zero-order-hold input sequence.

        Parameters
        ----------
        x0 : ndarray, shape (3,)
            Initial state.
        inputs : ndarray, shape (N, 2)
            Input held on ``[k dt, (k+1) dt)``.
        dt : float
            Hold interval, s.

        Returns
        -------
        ndarray, shape (N + 1, 3)
            States at ``t = 0, dt, .., N dt``.
        """
        a, b, _, _ = self.matrices
        ad, bd = zoh_discretise(a, b, dt)
        out = np.empty((len(inputs) + 1, 3))
        out[0] = x0
        for k, u in enumerate(inputs):
            out[k + 1] = ad @ out[k] + bd @ u
        return out


def zoh_discretise(a: FloatArray, b: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Zero-order-hold discretisation by one matrix exponential (Van Loan block form).

    Returns ``(A_d, B_d)`` with ``x[k+1] = A_d x[k] + B_d u[k]`` exact for inputs held
    constant over each interval of length ``dt`` (s).
    """
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    e = expm(block * dt)
    return e[:n, :n], e[:n, n:]
