"""Offline tests of the constrained MPC (:mod:`viscobeam_ros.control.mpc`,
:class:`~viscobeam_ros.control.controllers.MPCController`); its command line in
test/cli/test_cli_mpc.py.  No ROS.  docs/control.md, "Constrained MPC"."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import osqp
import pytest

from viscobeam_ros.control.closed_loop import closed_loop
from viscobeam_ros.control.controllers import LQGController, MPCController, make_controller
from viscobeam_ros.control.design import Measurement, MPCDesign
from viscobeam_ros.control.mpc import SLACK_UNIT, ConstrainedMPC, MPCBounds
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model.parameters import ParameterError
from viscobeam_ros.model.system import ArmSystem

REPO = Path(__file__).resolve().parents[2]
SOFT_ARM = REPO / "config" / "soft_arm.yaml"
#: Bounds that never bind in these states (V, V per sample, m): the unconstrained MPC.
LOOSE = MPCBounds(voltage=1e6, slew=1e6, tip=1e3, tip_penalty=1e4)
#: A QP solved to double-ish accuracy: OSQP with this tolerance and polishing (an exact
#: solve of the active set's KKT system, here no active constraints).
EXACT = dict(max_iterations=100_000, tolerance=1e-7)
#: The constrained run: a 6 V bound, 1 V per sample of slew (design values), and its length, s.
TIGHT = {"voltage_limit": 6.0, "slew_limit": 100.0}
TIGHT_RUN = 1.0
#: A bent link for the slack test: this voltage (V) held for this many samples from rest.
BENDING_VOLTAGE, BENDING_SAMPLES = 10.0, 10
#: Samples the optimal plan needs to bring that tip within a third of its deflection
#: (regression snapshot of the solve; the slack = violation identity is the check).
UNBENDING_SAMPLES = 4


@pytest.fixture(scope="module")
def soft():
    return load_config(SOFT_ARM)


@pytest.fixture(scope="module")
def lqr(soft):
    """The LQR of the MPC's default weights (its own Riccati solution and gain)."""
    return LQGController(soft, MPCDesign())


def _states(ctl: LQGController) -> list[np.ndarray]:
    """Deviations from a reference: a 0.1 rad hub error, a bent link, a moving hub."""
    lay = ctl.system.layout
    a = ctl.system.rest_state(-0.1)
    b = ctl.system.rest_state(0.05)
    b[lay.tip] = 2e-3
    b[lay.omega] = -0.3
    return [a, b]


def _qp(ctl: LQGController, terminal: np.ndarray, horizon: int, bounds: MPCBounds,
        **solver) -> ConstrainedMPC:
    tip_row = np.zeros(ctl.system.layout.size)
    tip_row[ctl.system.layout.tip] = 1.0
    mpc = ConstrainedMPC(ctl._a, ctl._bv, ctl.state_weights, ctl.design.voltage_weight,
                         terminal, tip_row, horizon, bounds, **(solver or EXACT))
    mpc._solver.update_settings(polishing=True)
    return mpc


def _first_voltage(mpc: ConstrainedMPC, x: np.ndarray, previous: float = 0.0) -> float:
    refs = np.zeros((mpc.horizon + 1, mpc.n))
    return mpc.command(x, previous, refs, np.zeros(mpc.horizon), math.nan)


# -- the unconstrained MPC is the LQR --------------------------------------------------------
def test_unconstrained_mpc_with_a_long_horizon_equals_the_lqr(lqr):
    """Independent of the Riccati solution: terminal cost the stage weight only, horizon
    1.5 s; the finite-horizon Riccati solution converges to the infinite one as the square
    of the closed loop's decay (slowest LQR mode -2.9 1/s: e^-8.8 over 1.5 s), so the
    optimum's first input is the infinite-horizon LQR's ``-K x``."""
    slowest = float(np.max(lqr.closed_loop_eigenvalues().real))
    horizon = 150
    assert math.exp(2.0 * slowest * horizon * lqr.period) < 1e-3
    mpc = _qp(lqr, lqr.state_weights, horizon, LOOSE, max_iterations=100_000, tolerance=1e-5)
    for x in _states(lqr):
        expected = -float(lqr.gain @ x)
        # 1e-4 V: the truncated tail (e^-8.8 of a few volts) and the polished solution's
        # error (measured 4e-8 V) are below it, a wrong gain, weight or dynamics row far
        # above (volts)
        assert abs(_first_voltage(mpc, x) - expected) <= 1e-4 * max(1.0, abs(expected)), x
        assert mpc.failures == 0


def test_terminal_riccati_cost_makes_a_short_horizon_exact(lqr):
    """With the LQR's Riccati solution as terminal cost any horizon gives ``-K x`` (the
    dynamic-programming identity); 1e-6 V: the polished QP's rounding is ~1e-9 V."""
    mpc = _qp(lqr, lqr.riccati, 5, LOOSE)
    for x in _states(lqr):
        assert _first_voltage(mpc, x) == pytest.approx(-float(lqr.gain @ x), abs=1e-6)


# -- constraints -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tight_run(soft):
    """1 rad on the soft arm with a 6 V bound and 1 V per sample of slew, 1 s (through the
    saturated transient)."""
    ctl = make_controller("mpc", soft, TIGHT)
    return ctl, closed_loop(ArmSystem(soft), ctl, 1.0, TIGHT_RUN)


def test_voltage_and_slew_bounds_hold_at_every_sample(tight_run):
    ctl, result = tight_run
    commands = result.voltage[::10]  # the held voltage of each sample (ideal amplifier)
    assert np.all(np.isfinite(commands))
    # exact: the command is clipped to both bounds after the QP (the float max/min)
    assert np.max(np.abs(commands)) <= 6.0
    assert np.max(np.abs(np.diff(commands))) <= 1.0 + 1e-12  # 1e-12: 6 V's rounding, ~1e-15
    # and both bind: the bounds shape the run, they are not vacuous
    assert np.max(np.abs(commands)) == pytest.approx(6.0, abs=1e-9)
    assert np.max(np.abs(np.diff(commands))) == pytest.approx(1.0, abs=1e-6)
    assert ctl.mpc.solves > 0


def test_slack_is_zero_while_the_tip_bound_is_met(lqr):
    bounds = MPCBounds(voltage=1e6, slew=1e6, tip=0.5, tip_penalty=1e4)
    mpc = _qp(lqr, lqr.riccati, 20, bounds)
    for x in _states(lqr):
        _first_voltage(mpc, x)
        slack = mpc.last_solution[mpc._s_start:] * SLACK_UNIT
        # 1e-9 m: the polished solution's rounding (slacks in mm of order 0)
        assert np.max(np.abs(slack)) <= 1e-9


def test_slack_activates_only_where_the_bound_cannot_be_met(lqr):
    """A bent link and a bound of a third of its deflection: it cannot unbend in one sample, so
    the first predicted tips exceed the bound; an exact penalty makes each slack the
    violation ``max(0, |tip_k| - bound)`` and 0 where the tip is within it."""
    lay = lqr.system.layout
    x = lqr.system.rest_state(0.0)
    for _ in range(BENDING_SAMPLES):  # 10 V for 0.1 s bends the link (model's own dynamics)
        x = lqr._a @ x + lqr._bv * BENDING_VOLTAGE
    # 3e4 1/m: above the bound's multiplier here (at 1e4 a 0.5 mm violation at k = 13
    # is cheaper than meeting it: the penalty is exact only above the multiplier)
    bounds = MPCBounds(voltage=1e6, slew=1e6, tip=abs(x[lay.tip]) / 3, tip_penalty=3e4)
    mpc = _qp(lqr, lqr.riccati, 20, bounds, max_iterations=30_000, tolerance=1e-4)
    _first_voltage(mpc, x)
    z = mpc.last_solution
    tips = z[:mpc.n * (mpc.horizon + 1)].reshape(mpc.horizon + 1, mpc.n)[1:, lay.tip]
    slack = z[mpc._s_start:] * SLACK_UNIT
    violation = np.maximum(np.abs(tips) - bounds.tip, 0.0)
    assert mpc.last_status == "solved"
    # 1e-8 m against slacks of tens of mm: the polished solve's rounding is ~1e-10 m
    np.testing.assert_allclose(slack, violation, rtol=0, atol=1e-8)
    assert np.all(slack[:UNBENDING_SAMPLES] > 1e-3)       # needed at once: > 1 mm
    assert np.all(slack[UNBENDING_SAMPLES:] <= 1e-8)      # and nowhere after


# -- fallback --------------------------------------------------------------------------------
def test_a_failed_solve_falls_back_to_the_shifted_plan_then_the_lqr(soft):
    ctl = MPCController(soft, MPCDesign(horizon=5, max_iterations=10_000))
    mpc = ctl.mpc
    x = ctl.system.rest_state(-0.02)
    refs = np.zeros((6, mpc.n))
    first = mpc.command(x, 0.0, refs, np.zeros(5), 0.0)
    assert mpc.solves == 1 and mpc.fallbacks == 0
    plan = mpc._plan.copy()
    real_solve = mpc._solver.solve
    # the solver fails (as at its iteration budget) from now on
    failed = SimpleNamespace(x=np.full(mpc._size, np.nan), info=SimpleNamespace(
        status="maximum iterations reached", iter=2,
        status_val=osqp.SolverStatus.OSQP_MAX_ITER_REACHED))
    mpc._solver.solve = lambda **_: failed
    try:
        previous = first
        for age in range(1, 5):
            command = mpc.command(x, previous, refs, np.zeros(5), 123.0)
            assert command == pytest.approx(float(np.clip(plan[age], previous - mpc.bounds.slew,
                                                          previous + mpc.bounds.slew)))
            previous = command
        assert mpc.plan_fallbacks == 4 and mpc.lqr_fallbacks == 0
        # the plan is used up: the LQR's command, within the bounds
        command = mpc.command(x, previous, refs, np.zeros(5), 123.0)
        assert mpc.lqr_fallbacks == 1 and command == min(10.0, previous + mpc.bounds.slew)
        assert mpc.failures == 5 and mpc.statistics()["plan_fallbacks"] == 4
    finally:
        mpc._solver.solve = real_solve


def test_a_solve_interrupted_by_osqp_gives_the_interrupt_back(soft):
    """OSQP catches SIGINT while it solves (its status then: interrupted) and the process's
    own handler never runs: the MPC raises the signal again, so Ctrl-C (or a node's stop
    signal) still stops the program (Python's default handler: KeyboardInterrupt)."""
    ctl = MPCController(soft, MPCDesign(horizon=5))
    mpc = ctl.mpc
    interrupted = SimpleNamespace(x=None, info=SimpleNamespace(
        status="interrupted", iter=3, status_val=osqp.SolverStatus.OSQP_SIGINT))
    mpc._solver.solve = lambda **_: interrupted
    x = ctl.system.rest_state(-0.02)
    with pytest.raises(KeyboardInterrupt):
        mpc.command(x, 0.0, np.zeros((6, mpc.n)), np.zeros(5), 0.0)


def test_a_starved_solver_fails_and_the_run_stays_bounded(soft):
    """OSQP itself failing: two iterations per sample cannot converge; every sample falls
    back, none publishes a NaN or leaves the bounds."""
    ctl = make_controller("mpc", soft, {"max_iterations": 2})
    result = closed_loop(ArmSystem(soft), ctl, 1.0, 0.5)
    assert ctl.mpc.failures > 0 and ctl.mpc.fallbacks == ctl.mpc.failures
    assert "maximum iterations" in ctl.mpc.last_status
    assert np.all(np.isfinite(result.voltage)) and np.max(np.abs(result.voltage)) <= 10.0
    assert ctl.diagnostics()["lqr_fallbacks"] == str(ctl.mpc.lqr_fallbacks)


# -- determinism and the time limit -------------------------------------------------------
def test_offline_runs_are_repeatable_and_use_no_time_limit(soft, tight_run):
    ctl, result = tight_run
    assert ctl.mpc.time_limit == 0.0
    again = closed_loop(ArmSystem(soft), make_controller("mpc", soft, TIGHT), 1.0, TIGHT_RUN)
    np.testing.assert_array_equal(again.voltage, result.voltage)
    ctl2 = make_controller("mpc", soft)
    ctl2.set_real_time(True)
    assert ctl2.mpc.time_limit == ctl2.design.time_limit == 0.003
    ctl2.set_real_time(False)
    assert ctl2.mpc.time_limit == 0.0


# -- bad input -------------------------------------------------------------------------------
@pytest.mark.parametrize("values, needles", [
    ({"horizon": 0}, ("horizon", "out of range")),
    ({"horizon": 501}, ("horizon", "<= 500")),
    ({"horizon": 2.5}, ("horizon", "integer")),
    ({"tip_penalty": 0.0}, ("tip_penalty",)),
    ({"theta_weight": -1.0}, ("theta_weight",)),
    ({"voltage_limit": 0.0}, ("voltage_limit",)),
    ({"tip_limit": -1e-3}, ("tip_limit",)),
    ({"slew_limit": 10.0}, ("slew_limit", "cannot reach voltage_limit", "infeasible")),
    ({"time_limit": 0.01}, ("time_limit", "sample period")),
    ({"max_iterations": 1}, ("max_iterations",)),
])
def test_bad_design_is_one_line_naming_it(soft, values, needles):
    with pytest.raises(ParameterError) as info:
        make_controller("mpc", soft, values)
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message


def test_a_missing_measurement_is_refused_not_commanded(soft):
    ctl = make_controller("mpc", soft)
    ctl.reset()
    with pytest.raises(ValueError, match="tip_deflection"):
        ctl.update(0.0, Measurement(theta=0.0, tip_deflection=math.nan, theta_dot=0.0))
