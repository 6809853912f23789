"""The constrained linear MPC's quadratic program, solved by OSQP, ROS-free.

:class:`ConstrainedMPC` holds the sparse QP of one horizon on a discrete state space
(states and inputs stacked, the dynamics as equality rows), bounds on the voltage and its
slew, a soft bound on the tip deflection, and the fallback when a solve fails; the
controller around it (Kalman filter, references) is
:class:`~viscobeam_ros.control.controllers.MPCController`.  Formulation, determinism and the
fallback: docs/control.md, "Constrained MPC".
"""

from __future__ import annotations

import collections
import math
import signal
import time
from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse

#: OSQP settings that make a solve a pure function of its data: a fixed step-size
#: adaptation interval (OSQP's default 0 adapts by measured set-up time, so by machine
#: load); termination checked every 5 iterations (a warm-started sample converges in 5-15);
#: no polishing (its extra factorisation is not needed at these tolerances).
DETERMINISTIC_SETTINGS = dict(adaptive_rho_interval=25, check_termination=5, polishing=False,
                              verbose=False)
#: OSQP's "no time limit" (its default, 10^10 s: it refuses 0).
NO_TIME_LIMIT = 1e10
#: Unit of the slack variables in the QP, m (a millimetre: slacks of order 1, which OSQP's
#: ADMM converges on in far fewer iterations than on slacks in metres).
SLACK_UNIT = 1e-3
#: Solve times kept for the percentiles of :meth:`ConstrainedMPC.statistics`, samples.
SOLVE_TIME_WINDOW = 10_000
#: Percentile of the solve time reported (diagnostics, bench/bench_mpc.py).
SOLVE_TIME_PERCENTILE = 99.0


@dataclass(frozen=True)
class MPCBounds:
    """The constraint set of :class:`ConstrainedMPC` (SI units).

    Attributes
    ----------
    voltage : float
        ``|V_k| <= voltage``, V.
    slew : float
        ``|V_k - V_{k-1}| <= slew`` per sample, V.
    tip : float
        Soft bound ``|w_tip| <= tip + s_k``, m.
    tip_penalty : float
        Cost per metre of slack ``s_k`` (exact penalty), 1/m.
    """

    voltage: float
    slew: float
    tip: float
    tip_penalty: float


class ConstrainedMPC:
    """Sparse QP of a linear MPC over ``horizon`` samples, solved by OSQP, warm-started.

    Decision vector ``z = [x_0 .. x_N, V_0 .. V_{N-1}, s_1 .. s_N]``; cost
    ``sum_{k<N} (x_k - r_k)^T Q (x_k - r_k) + R (V_k - v_k)^2 + (x_N - r_N)^T P (x_N - r_N)
    + tip_penalty sum s_k`` with references ``r_k`` (states) and ``v_k`` (feed-forward
    voltages); rows ``x_0 = x_hat``, ``x_{k+1} = A x_k + B V_k``, the voltage and slew
    bounds, ``-tip - s_k <= c x_k <= tip + s_k`` for ``k = 1 .. N`` and ``s_k >= 0``.

    Parameters
    ----------
    a : ndarray, shape (n, n)
        Discrete state matrix.
    b : ndarray, shape (n,)
        Input column of the voltage, per V.
    q : ndarray, shape (n, n)
        Stage state weight (symmetric, positive semi-definite).
    r : float
        Voltage weight, 1/V^2.
    terminal : ndarray, shape (n, n)
        Terminal weight ``P`` (the LQR's Riccati solution makes the unconstrained MPC the
        LQR at any horizon).
    tip_row : ndarray, shape (n,)
        ``c`` with ``c x`` the tip deflection, m.
    horizon : int
        ``N``, samples.
    bounds : MPCBounds
        Constraint set.
    max_iterations : int
        OSQP iteration budget per solve.
    tolerance : float
        OSQP's ``eps_abs = eps_rel``.

    Attributes
    ----------
    solves, failures, plan_fallbacks, lqr_fallbacks : int
        Samples solved, samples whose solve failed (any status but solved, or a non-finite
        solution), of those how many took the last plan shifted and how many the LQR
        command (no plan left).
    time_limited : int
        Failures at the time limit (real-time mode).
    last_status : str
        OSQP's status text of the last solve.
    last_iterations : int
        OSQP's iterations in the last solve.
    last_solution : ndarray or None
        ``z`` of the last successful solve (slacks in :data:`SLACK_UNIT`).
    """

    def __init__(self, a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float,
                 terminal: np.ndarray, tip_row: np.ndarray, horizon: int, bounds: MPCBounds,
                 max_iterations: int, tolerance: float) -> None:
        n, big_n = a.shape[0], int(horizon)
        self.n, self.horizon, self.bounds = n, big_n, bounds
        self._q, self._r, self._p = np.asarray(q), float(r), np.asarray(terminal)
        self._x_slice = slice(0, n * (big_n + 1))
        self._u_start = n * (big_n + 1)
        self._s_start = self._u_start + big_n
        size = self._s_start + big_n
        hessian = sparse.block_diag([sparse.kron(sparse.eye(big_n), 2.0 * self._q),
                                     2.0 * self._p, 2.0 * self._r * sparse.eye(big_n),
                                     sparse.csc_matrix((big_n, big_n))], format="csc")
        rows, lower, upper = self._constraints(np.asarray(a), np.asarray(b), tip_row)
        self._lower, self._upper = lower, upper
        self._size = size
        self._q_vec = np.zeros(size)
        self._q_vec[self._s_start:] = bounds.tip_penalty * SLACK_UNIT
        self._solver = osqp.OSQP()
        self._solver.setup(sparse.triu(hessian, format="csc"), self._q_vec, rows, lower, upper,
                           max_iter=int(max_iterations), eps_abs=float(tolerance),
                           eps_rel=float(tolerance), time_limit=NO_TIME_LIMIT, warm_starting=True,
                           **DETERMINISTIC_SETTINGS)
        self._time_limit = 0.0
        self._solve_times: collections.deque[float] = collections.deque(
            maxlen=SOLVE_TIME_WINDOW)
        self._cpu_times: collections.deque[float] = collections.deque(maxlen=SOLVE_TIME_WINDOW)
        self.reset()

    def _constraints(self, a: np.ndarray, b: np.ndarray, tip_row: np.ndarray
                     ) -> tuple[sparse.csc_matrix, np.ndarray, np.ndarray]:
        """Rows and bounds of the initial state, dynamics, voltage, slew, tip and slack."""
        n, big_n, bd = self.n, self.horizon, self.bounds
        eye_n, eye_h = sparse.eye(n), sparse.eye(big_n)
        # x_0 = x_hat; A x_k + B V_k - x_{k+1} = 0
        shift = sparse.eye(big_n + 1, k=-1)
        states = sparse.kron(sparse.eye(big_n + 1), -eye_n) + sparse.kron(
            shift, sparse.csc_matrix(a))
        inputs = sparse.kron(sparse.vstack([sparse.csc_matrix((1, big_n)), eye_h]),
                             sparse.csc_matrix(b.reshape(n, 1)))
        dynamics = sparse.hstack([states, inputs, sparse.csc_matrix((n * (big_n + 1), big_n))])
        zeros_x = sparse.csc_matrix((big_n, n * (big_n + 1)))
        zeros_s = sparse.csc_matrix((big_n, big_n))
        voltage = sparse.hstack([zeros_x, eye_h, zeros_s])
        difference = eye_h - sparse.eye(big_n, k=-1)
        slew = sparse.hstack([zeros_x, difference, zeros_s])
        tip = sparse.kron(sparse.hstack([sparse.csc_matrix((big_n, 1)), eye_h]),
                          sparse.csc_matrix(np.asarray(tip_row).reshape(1, n)))
        zeros_u = sparse.csc_matrix((big_n, big_n))
        tip_upper = sparse.hstack([tip, zeros_u, -SLACK_UNIT * eye_h])
        tip_lower = sparse.hstack([tip, zeros_u, SLACK_UNIT * eye_h])
        slack = sparse.hstack([zeros_x, zeros_u, eye_h])
        rows = sparse.vstack([dynamics, voltage, slew, tip_upper, tip_lower, slack],
                             format="csc")
        inf = np.full(big_n, np.inf)
        lower = np.concatenate([np.zeros(n * (big_n + 1)), np.full(big_n, -bd.voltage),
                                np.full(big_n, -bd.slew), -inf, np.full(big_n, -bd.tip),
                                np.zeros(big_n)])
        upper = np.concatenate([np.zeros(n * (big_n + 1)), np.full(big_n, bd.voltage),
                                np.full(big_n, bd.slew), np.full(big_n, bd.tip), inf, inf])
        self._slew_row = n * (big_n + 1) + big_n
        return rows, lower, upper

    # -- modes and statistics ----------------------------------------------------------------
    def set_time_limit(self, seconds: float) -> None:
        """Limit each solve to ``seconds`` (0: none, the deterministic mode)."""
        self._time_limit = float(seconds)
        self._solver.update_settings(time_limit=self._time_limit or NO_TIME_LIMIT)

    @property
    def time_limit(self) -> float:
        """The per-solve time limit in force, s (0: none)."""
        return self._time_limit

    def reset(self) -> None:
        """Forget the plan, the warm start and the counts (the solve times are kept)."""
        self._plan: np.ndarray | None = None  # the last solved voltages V_0 .. V_{N-1}
        self._age = 0                          # samples since that plan was solved
        self._warm: np.ndarray | None = None
        self.last_solution: np.ndarray | None = None
        self.solves = self.failures = self.plan_fallbacks = self.lqr_fallbacks = 0
        self.time_limited = 0
        self.last_status = "none"
        self.last_iterations = 0

    @property
    def fallbacks(self) -> int:
        """Samples commanded by a fallback (shifted plan or LQR)."""
        return self.plan_fallbacks + self.lqr_fallbacks

    def solve_times(self, cpu: bool = False) -> np.ndarray:
        """Wall-clock time (``cpu``: this thread's CPU time, which leaves out the time other
        processes had the core) of each of the last solves (at most
        :data:`SOLVE_TIME_WINDOW`), s."""
        return np.array(self._cpu_times if cpu else self._solve_times)

    def statistics(self) -> dict[str, float]:
        """Counts and the solve-time percentile (s, ``nan`` before any solve)."""
        times = self.solve_times()
        return {"solves": self.solves, "failures": self.failures,
                "plan_fallbacks": self.plan_fallbacks, "lqr_fallbacks": self.lqr_fallbacks,
                "time_limited": self.time_limited,
                "p99_solve_s": float(np.percentile(times, SOLVE_TIME_PERCENTILE))
                if times.size else math.nan,
                "max_solve_s": float(times.max()) if times.size else math.nan}

    # -- one sample --------------------------------------------------------------------------
    def command(self, x_hat: np.ndarray, previous: float, state_refs: np.ndarray,
                voltage_refs: np.ndarray, lqr_command: float) -> float:
        """The voltage of this sample: the QP's first input, or a fallback.

        Parameters
        ----------
        x_hat : ndarray, shape (n,)
            State estimate now.
        previous : float
            Voltage held over the last period (the slew bound's start), V.
        state_refs : ndarray, shape (N + 1, n)
            Reference states ``r_0 .. r_N``.
        voltage_refs : ndarray, shape (N,)
            Feed-forward voltages ``v_0 .. v_{N-1}``, V.
        lqr_command : float
            The LQR's voltage, used when a solve fails and no plan is left, V.

        Returns
        -------
        float
            Within ``+-voltage`` and ``previous +- slew`` (V).
        """
        self._update(x_hat, previous, state_refs, voltage_refs)
        started, cpu = time.perf_counter(), time.thread_time()
        result = self._solver.solve(raise_error=False)
        self._solve_times.append(time.perf_counter() - started)
        self._cpu_times.append(time.thread_time() - cpu)
        info = result.info
        if info.status_val == osqp.SolverStatus.OSQP_SIGINT:
            # OSQP's own SIGINT handler took a Ctrl-C (or a node's stop signal) during the
            # solve: give it back to the process, whose handler would otherwise never see it
            signal.raise_signal(signal.SIGINT)
        self.last_status = str(info.status)
        self.last_iterations = int(info.iter)
        z = np.asarray(result.x, dtype=float) if result.x is not None else None
        solved = (info.status_val == osqp.SolverStatus.OSQP_SOLVED and z is not None
                  and np.all(np.isfinite(z)))
        if solved:
            self.solves += 1
            self.last_solution = z
            self._plan = z[self._u_start:self._s_start].copy()
            self._age = 0
            self._warm = self._shifted(z)
            voltage = float(self._plan[0])
        else:
            self.failures += 1
            if info.status_val == osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED:
                self.time_limited += 1
            voltage = self._fallback(lqr_command)
            self._warm = None
        return self._clip(voltage, previous)

    def _update(self, x_hat: np.ndarray, previous: float, state_refs: np.ndarray,
                voltage_refs: np.ndarray) -> None:
        """Put this sample's estimate, previous voltage and references into the QP."""
        n = self.n
        lower, upper = self._lower, self._upper
        lower[:n] = upper[:n] = -np.asarray(x_hat)   # -x_0 = -x_hat (the rows carry -I)
        lower[self._slew_row] = previous - self.bounds.slew
        upper[self._slew_row] = previous + self.bounds.slew
        refs = np.asarray(state_refs)
        q = self._q_vec
        q[:n * self.horizon] = (-2.0 * refs[:-1] @ self._q).ravel()
        q[n * self.horizon:self._u_start] = -2.0 * self._p @ refs[-1]
        q[self._u_start:self._s_start] = -2.0 * self._r * np.asarray(voltage_refs)
        self._solver.update(q=q, l=lower, u=upper)
        if self._warm is not None:
            self._solver.warm_start(x=self._warm)

    def _shifted(self, z: np.ndarray) -> np.ndarray:
        """The solution one sample on (the warm start of the next solve): every block moved
        one step earlier, its last entry repeated."""
        n, big_n = self.n, self.horizon
        x = z[self._x_slice].reshape(big_n + 1, n)
        u, s = z[self._u_start:self._s_start], z[self._s_start:]
        return np.concatenate([np.vstack([x[1:], x[-1:]]).ravel(), np.append(u[1:], u[-1]),
                               np.append(s[1:], s[-1])])

    def _fallback(self, lqr_command: float) -> float:
        """The last feasible plan one more sample on, or the LQR's command without one."""
        self._age += 1
        if self._plan is not None and self._age < self.horizon:
            self.plan_fallbacks += 1
            return float(self._plan[self._age])
        self.lqr_fallbacks += 1
        return float(lqr_command)

    def _clip(self, voltage: float, previous: float) -> float:
        """``voltage`` within the voltage bound and the slew bound from ``previous`` (the
        QP meets them to its tolerance; the command meets them exactly)."""
        bd = self.bounds
        low = max(-bd.voltage, previous - bd.slew)
        high = min(bd.voltage, previous + bd.slew)
        if low > high:   # the previous voltage was outside the bound: move towards it
            low = high = min(max(previous, -bd.voltage), bd.voltage)
        return min(max(voltage, low), high)
