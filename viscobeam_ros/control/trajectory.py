"""Hub-angle trajectories and the feed-forward the model gives for them, ROS-free.

A trajectory is anything with ``sample(t) -> ReferenceSample`` (hub angle and its first three
derivatives at time ``t``) and ``end_time``: :class:`MinimumJerk` (the rest-to-rest move
``10 s^3 - 15 s^4 + 6 s^5``) and :class:`PointTrajectory` (the points of a
``trajectory_msgs/JointTrajectory``, interpolated as ros2_control's joint_trajectory_controller
does).  :class:`Feedforward` turns a sample into the reference state ``x_ref`` (hub angle and
rate, the armature current and the link's quasi-static deflection that carry that motion) and
the voltage that holds it.  Equations: docs/control.md, "Trajectories".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

from ..model import statespace
from ..model.system import ArmSystem

#: Name of the minimum-jerk profile in ``--profile minimum-jerk:T``.
MINIMUM_JERK = "minimum-jerk"
#: Profiles of ``viscobeam control --profile``.
PROFILES = ("step", MINIMUM_JERK)


@dataclass(frozen=True)
class ReferenceSample:
    """The hub-angle reference and its derivatives at one time (rad, rad/s, rad/s^2, rad/s^3)."""

    theta: float
    theta_dot: float = 0.0
    theta_ddot: float = 0.0
    theta_dddot: float = 0.0


class Trajectory(Protocol):
    """What the controllers track: a reference sample at any time, s."""

    end_time: float

    def sample(self, t: float) -> ReferenceSample:  # pragma: no cover - protocol
        ...


@dataclass(frozen=True)
class MinimumJerk:
    """Rest-to-rest move ``start -> target`` in ``duration`` s from ``t0``.

    ``theta = start + (target - start) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = (t - t0) /
    duration``: zero rate and acceleration at both ends (Flash and Hogan's minimum-jerk
    profile); before ``t0`` it is ``start``, after the end ``target``.
    """

    start: float
    target: float
    duration: float
    t0: float = 0.0

    def __post_init__(self) -> None:
        for name in ("start", "target", "t0"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"minimum-jerk {name} must be finite, got "
                                 f"{getattr(self, name)!r}")
        if not (math.isfinite(self.duration) and self.duration > 0.0):
            raise ValueError(f"minimum-jerk duration must be > 0 s, got {self.duration!r}")

    @property
    def end_time(self) -> float:
        return self.t0 + self.duration

    def sample(self, t: float) -> ReferenceSample:
        s = (t - self.t0) / self.duration
        if s <= 0.0:
            return ReferenceSample(self.start)
        if s >= 1.0:
            return ReferenceSample(self.target)
        d, T = self.target - self.start, self.duration
        return ReferenceSample(
            self.start + d * s ** 3 * (10 - 15 * s + 6 * s * s),
            d / T * 30 * s * s * (1 - s) ** 2,
            d / T ** 2 * 60 * s * (1 - s) * (1 - 2 * s),
            d / T ** 3 * 60 * (1 - 6 * s + 6 * s * s))


def parse_profile(text: str) -> tuple[str, float | None]:
    """``"step"`` or ``"minimum-jerk:T"`` (T in s) as ``(name, T)``.

    Raises
    ------
    ValueError
        For anything else (the message says what is accepted).
    """
    name, sep, value = text.partition(":")
    if name == "step" and not sep:
        return name, None
    if name == MINIMUM_JERK and sep:
        try:
            duration = float(value)
        except ValueError:
            duration = math.nan
        if math.isfinite(duration) and duration > 0.0:
            return name, duration
        raise ValueError(f"{text!r}: the duration T of minimum-jerk:T must be a number > 0 s")
    raise ValueError(f"{text!r} is not a profile: use step or minimum-jerk:T (T in s)")


class PointTrajectory:
    """The points of a joint trajectory for the hub, from the current reference.

    Parameters
    ----------
    t0 : float
        Start time, s (the message's ``header.stamp``, or its arrival when that is 0).
    times : sequence of float
        ``time_from_start`` of the points, s: increasing, the first >= 0.
    positions : sequence of float
        Hub angle of each point, rad.
    velocities, accelerations : sequence of float, optional
        Rates (rad/s) and accelerations (rad/s^2) at the points: empty or one per point.
    start : ReferenceSample
        The reference in force at ``t0``; the trajectory leaves it smoothly towards the first
        point (unless that point is at ``time_from_start`` 0, which replaces it).

    Raises
    ------
    ValueError
        For no point, times not increasing or negative, arrays of the wrong length or
        non-finite values; the message names the problem.

    Notes
    -----
    Between two points, as joint_trajectory_controller interpolates: linear with positions
    only, cubic Hermite with positions and velocities, quintic with accelerations too.  After
    the last point the last position is held (rate 0).
    """

    def __init__(self, t0: float, times: Sequence[float], positions: Sequence[float],
                 velocities: Sequence[float] = (), accelerations: Sequence[float] = (),
                 start: ReferenceSample = ReferenceSample(0.0)) -> None:
        times = np.asarray(times, dtype=float)
        n = times.size
        if n == 0:
            raise ValueError("trajectory has no point")
        arrays = {"positions": positions, "velocities": velocities,
                  "accelerations": accelerations}
        values = {}
        for name, seq in arrays.items():
            arr = np.asarray(seq, dtype=float)
            if arr.size not in ((n,) if name == "positions" else (0, n)):
                raise ValueError(f"trajectory {name}: {arr.size} values for {n} points")
            values[name] = arr
        if values["accelerations"].size and not values["velocities"].size:
            raise ValueError("trajectory accelerations without velocities")
        for name, arr in {"time_from_start": times, **values}.items():
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"trajectory {name} must be finite")
        if not math.isfinite(t0):
            raise ValueError(f"trajectory start time must be finite, got {t0!r}")
        if times[0] < 0.0 or np.any(np.diff(times) <= 0.0):
            raise ValueError("trajectory time_from_start must be >= 0 and strictly increasing")
        order = 1 + (values["velocities"].size > 0) * 2 + (values["accelerations"].size > 0) * 2
        self.t0 = float(t0)
        self.order = order  # polynomial degree between points: 1, 3 or 5
        self.end_time = self.t0 + float(times[-1])
        knots = [(0.0, start)] if times[0] > 0.0 else []
        for k in range(n):
            knots.append((float(times[k]), ReferenceSample(
                float(values["positions"][k]),
                float(values["velocities"][k]) if values["velocities"].size else 0.0,
                float(values["accelerations"][k]) if values["accelerations"].size else 0.0)))
        self._knots = knots

    def sample(self, t: float) -> ReferenceSample:
        tau = t - self.t0
        knots = self._knots
        if tau <= knots[0][0]:
            return knots[0][1]
        if tau >= knots[-1][0]:
            return ReferenceSample(knots[-1][1].theta)
        k = max(i for i in range(len(knots) - 1) if knots[i][0] <= tau)
        (ta, a), (tb, b) = knots[k], knots[k + 1]
        return _segment(a, b, tb - ta, tau - ta, self.order)


def _segment(a: ReferenceSample, b: ReferenceSample, T: float, t: float,
             order: int) -> ReferenceSample:
    """The polynomial of degree ``order`` from ``a`` to ``b`` over ``T`` s, sampled at ``t``."""
    if order == 1:
        rate = (b.theta - a.theta) / T
        return ReferenceSample(a.theta + rate * t, rate)
    if order == 3:  # cubic Hermite: positions and rates at both ends
        coeffs = [a.theta, a.theta_dot,
                  (3 * (b.theta - a.theta) - (2 * a.theta_dot + b.theta_dot) * T) / T ** 2,
                  (2 * (a.theta - b.theta) + (a.theta_dot + b.theta_dot) * T) / T ** 3]
    else:  # quintic: positions, rates and accelerations at both ends
        d = b.theta - a.theta
        c0, c1, c2 = a.theta, a.theta_dot, a.theta_ddot / 2
        c3 = (20 * d - (8 * b.theta_dot + 12 * a.theta_dot) * T
              - (3 * a.theta_ddot - b.theta_ddot) * T * T) / (2 * T ** 3)
        c4 = (-30 * d + (14 * b.theta_dot + 16 * a.theta_dot) * T
              + (3 * a.theta_ddot - 2 * b.theta_ddot) * T * T) / (2 * T ** 4)
        c5 = (12 * d - 6 * (b.theta_dot + a.theta_dot) * T
              - (a.theta_ddot - b.theta_ddot) * T * T) / (2 * T ** 5)
        coeffs = [c0, c1, c2, c3, c4, c5]
    p = np.polynomial.Polynomial(coeffs)
    return ReferenceSample(float(p(t)), float(p.deriv(1)(t)), float(p.deriv(2)(t)),
                           float(p.deriv(3)(t)))


class Feedforward:
    """Reference state and voltage of a hub motion for the motor-driven arm.

    For a hub motion ``theta(t)`` the link is taken quasi-static in the rotating frame (its
    nodal accelerations and rates relative to the hub 0 in the linear model at rest):
    the hub-rate and link rows of ``x' = A x + B u`` then give the armature current and the
    deflection linearly in ``theta'`` and ``theta''``, and the armature row the voltage::

        [i; w] = G_1 theta' + G_2 theta''
        V = L' i' + R i + N K_m theta'      (i' = G_1,i theta'' + G_2,i theta''')

    which for any link is ``V = R J theta''/(N K_m) + L' J theta'''/(N K_m) + N K_m theta'``
    with ``J`` the rigid hub-axis inertia (the link's bending adds no hub torque while it is
    not accelerating relative to the hub), and ``w = -K^-1 M x theta''``: the static
    deflection under the link's own inertial load.  A flexible joint is quasi-static the
    same way: the motor side turns with the hub (``phi'' = theta''``), ahead of it by the
    twist ``phi - theta`` that transmits the hub's torque, solved for with the current and
    the deflection (the motor-rate row added); its rate is the twist's derivative plus
    ``theta'``.

    Parameters
    ----------
    system : ArmSystem
        The plant (motor drive).
    """

    def __init__(self, system: ArmSystem) -> None:
        if not system.layout.has_current:
            raise ValueError("the feed-forward is for the motor drive")
        lay = system.layout
        model = statespace.linearize(system)
        a, b = np.asarray(model.A), np.asarray(model.B)
        # with a flexible joint: the motor-rate row, and the twist as an unknown (its column
        # is phi's: the angles enter A only through the twist phi - theta)
        motor = [lay.motor_rate] if lay.flexible_joint else []
        rows = [lay.omega, *motor, *range(lay.wdot.start, lay.wdot.stop)]
        cols = [0, *([lay.motor_angle] if lay.flexible_joint else []),
                *range(lay.w.start, lay.w.stop)]
        m = a[np.ix_(rows, cols)]
        rhs_rate = -a[rows, lay.omega]          # from theta' x A
        if lay.flexible_joint:
            rhs_rate = rhs_rate - a[rows, lay.motor_rate]   # phi' = theta' as well
        rhs_acc = np.zeros(len(rows))
        rhs_acc[:1 + len(motor)] = 1.0          # theta'' (and phi'') on the rate rows
        self._unknowns = cols
        self._beam = 1 + len(motor)             # where the deflections start in the unknowns
        self._g_rate = np.linalg.solve(m, rhs_rate)
        self._g_acc = np.linalg.solve(m, rhs_acc)
        self._a_i, self._b_i = a[0], b[0, 0]
        self._layout = lay
        self._size = lay.size

    def state(self, ref: ReferenceSample) -> np.ndarray:
        """``x_ref``: hub angle and rate, armature current, deflection and its rate."""
        lay = self._layout
        x = np.zeros(self._size)
        x[self._unknowns] = self._g_rate * ref.theta_dot + self._g_acc * ref.theta_ddot
        x[lay.theta], x[lay.omega] = ref.theta, ref.theta_dot
        rates = self._g_rate * ref.theta_ddot + self._g_acc * ref.theta_dddot
        x[lay.wdot] = rates[self._beam:]
        if lay.flexible_joint:                  # phi = theta + twist, phi' = theta' + twist'
            x[lay.motor_angle] += ref.theta
            x[lay.motor_rate] = ref.theta_dot + rates[1]
        return x

    def voltage(self, ref: ReferenceSample) -> float:
        """The voltage that holds the motion, V (not saturated)."""
        di = self._g_rate[0] * ref.theta_ddot + self._g_acc[0] * ref.theta_dddot
        return float((di - self._a_i @ self.state(ref)) / self._b_i)
