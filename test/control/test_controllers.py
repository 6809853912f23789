"""Offline tests of the controllers (:mod:`viscobeam_ros.controllers`), the soft-arm preset
and ``viscobeam control`` (:mod:`viscobeam_ros.cli.control`).  No ROS."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp


from viscobeam_ros.cli import main as cli
from viscobeam_ros.control.closed_loop import ClosedLoopResult, closed_loop, manoeuvre_metrics
from viscobeam_ros.control.controllers import LQGController, PDController, make_controller
from viscobeam_ros.control.design import (CONTROLLERS, DEFAULT_VOLTAGE_LIMIT, LQGDesign,
                                          Measurement, PDDesign)
from viscobeam_ros.io.config import load_config, read_yaml_text, render_config_yaml
from viscobeam_ros.model.parameters import ArmParameters, ParameterError
from viscobeam_ros.model.statespace import linearize, modal_summary
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.sensors import MEASURED_COLUMNS
from viscobeam_ros.sim.simulator import Simulator

REPO = Path(__file__).resolve().parents[2]
SOFT_ARM = REPO / "config" / "soft_arm.yaml"
DEFAULT = REPO / "config" / "default.yaml"
#: The manoeuvre of issue 5: rest to rest over 1 rad, recorded for DURATION s; residual
#: vibration measured from RESIDUAL_FROM s.
TARGET = 1.0
DURATION = 4.0
RESIDUAL_FROM = 2.0
#: Lowest accepted ratio of PD to LQG residual tip RMS (measured 55, docs/control.md).
RESIDUAL_FACTOR = 20.0


@pytest.fixture(scope="module")
def soft():
    return load_config(SOFT_ARM)


@pytest.fixture(scope="module")
def manoeuvres(soft):
    """The 1 rad manoeuvre of both controllers on the soft arm: {kind: (result, metrics)}."""
    system = ArmSystem(soft)
    out = {}
    for kind in CONTROLLERS:
        result = closed_loop(system, make_controller(kind, soft), TARGET, DURATION)
        out[kind] = result, manoeuvre_metrics(result.t, result.theta, result.tip_deflection,
                                              result.voltage, TARGET, RESIDUAL_FROM)
    return out


# -- the soft-arm preset -------------------------------------------------------------------
def _keys(path: Path) -> dict:
    data = read_yaml_text(path.read_text(), "test")
    return {section: sorted(values) for section, values in data.items()}


def test_soft_arm_has_the_default_keys_and_is_generated(soft):
    assert _keys(SOFT_ARM) == _keys(DEFAULT)
    text = SOFT_ARM.read_text()
    header, sep, body = text.partition("\nbeam:\n")
    assert all(line.startswith("#") for line in header.splitlines())
    generated = render_config_yaml(soft, header=())
    assert "beam:\n" + body == generated


def test_soft_arm_differs_from_default_only_in_the_beam(soft):
    default = ArmParameters()
    assert soft.hub == default.hub and soft.motor == default.motor
    assert soft.model == default.model
    assert soft.beam != default.beam


def test_soft_arm_first_mode_is_a_few_hertz(soft):
    modes = modal_summary(linearize(ArmSystem(soft)))
    first = modes[0]
    assert first.oscillatory
    assert 2.0 < first.frequency_hz < 4.0
    assert first.damping_ratio < 0.03  # lightly damped: vibration control matters
    beam = soft.beam
    cantilever = 1.875104 ** 2 * math.sqrt(beam.flexural_rigidity
                                           / (beam.mass_per_length * beam.length ** 4))
    # the free hub raises the first frequency above the clamped cantilever's (2.57 Hz)
    assert first.frequency > cantilever


# -- design parameters ---------------------------------------------------------------------
@pytest.mark.parametrize("cls, name, value, needle", [
    (PDDesign, "kp", -1.0, "kp = -1.0 is out of range"),
    (PDDesign, "kd", math.nan, "kd = nan is not finite"),
    (PDDesign, "rate_hz", 0.0, "rate_hz = 0.0 is out of range"),
    (PDDesign, "voltage_limit", "12", "voltage_limit must be a number"),
    (LQGDesign, "voltage_weight", 0.0, "voltage_weight = 0.0 is out of range"),
    (LQGDesign, "theta_noise", -1e-3, "theta_noise"),
    (LQGDesign, "use_current", 1, "use_current must be a boolean"),
])
def test_bad_design_value_names_the_field(cls, name, value, needle):
    with pytest.raises(ParameterError, match="^" + needle.replace("(", r"\(")):
        cls(**{name: value})


def test_unknown_design_name_suggests_the_closest():
    with pytest.raises(ParameterError, match="did you mean tip_weight"):
        LQGDesign().with_values({"tip_wieght": 1.0})


def test_process_noise_needs_one_input():
    with pytest.raises(ParameterError, match="voltage_noise and torque_noise"):
        LQGDesign(voltage_noise=0.0, torque_noise=0.0)


def test_designs_are_frozen_and_specs_document_every_field():
    design = PDDesign()
    with pytest.raises(AttributeError):
        design.kp = 1.0
    for cls in (PDDesign, LQGDesign):
        for name, spec in cls.specs().items():
            assert spec.description and spec.check(spec.default) == spec.default, name


def test_make_controller_rejects_unknown_kind():
    with pytest.raises(ValueError, match="pd, lqg, mpc"):
        make_controller("hinf")


# -- LQG design ----------------------------------------------------------------------------
def test_lqg_loops_are_stable_and_its_model_is_the_zero_order_hold(soft):
    ctrl = LQGController(soft)
    system = ArmSystem(soft)
    # independent of the matrix exponential: integrate the continuous linearisation over one
    # sample period from a few states (and with a held unit voltage) with DOP853 at rtol 1e-12
    # and compare with the design model's Ad x0 + Bd u (rtol 1e-8: 1e4 x the integrator's)
    continuous = linearize(system, outputs=("theta", "tip_deflection", "omega"))
    a_c, b_c = np.asarray(continuous.A), np.asarray(continuous.B)
    period = ctrl.period
    rng = np.random.default_rng(7)
    for x0 in rng.normal(scale=1e-2, size=(3, a_c.shape[0])):
        u = np.array([1.0, 0.0])
        sol = solve_ivp(lambda t, x: a_c @ x + b_c @ u, (0.0, period), x0, method="DOP853",
                        rtol=1e-12, atol=1e-15)
        held = np.asarray(ctrl.model.A) @ x0 + np.asarray(ctrl.model.B) @ u
        np.testing.assert_allclose(held, sol.y[:, -1], rtol=1e-8, atol=1e-12)
    assert np.all(ctrl.closed_loop_eigenvalues().real < 0)
    assert np.all(ctrl.estimator_eigenvalues().real < 0)
    assert ctrl.gain.shape == (system.layout.size,)
    assert ctrl.estimator_gain.shape == (system.layout.size, 3)


def test_lqg_measured_outputs_follow_the_flags(soft):
    ctrl = LQGController(soft, LQGDesign(use_hub_rate=False, use_current=True))
    assert ctrl.outputs == ("theta", "tip_deflection", "current")
    with pytest.raises(ValueError, match="current"):
        ctrl.update(0.0, Measurement(theta=0.0, tip_deflection=0.0))


def test_kalman_filter_converges_from_a_wrong_estimate(soft):
    system = ArmSystem(soft)
    ctrl = LQGController(soft)
    ctrl.reset()  # the estimate starts at rest at theta = 0, the arm at 0.3 rad
    ctrl.set_reference(0.3)
    sim = Simulator(system, 1e-3, x0=system.rest_state(0.3))
    for k in range(3000):  # 3 s
        if k % 10 == 0:
            voltage = ctrl.update(sim.time, Measurement.from_state(system, sim.x))
        sim.step((voltage, 0.0))
    error = ctrl.state_estimate - sim.x
    assert abs(error[system.layout.theta]) < 1e-3
    assert abs(error[system.layout.tip]) < 1e-4


def test_saturated_voltage_feeds_the_estimator(soft):
    ctrl = LQGController(soft, LQGDesign(voltage_limit=2.0))
    ctrl.set_reference(1.0)
    before = ctrl.state_estimate
    m = Measurement(theta=0.0, tip_deflection=0.0, theta_dot=0.0)
    voltage = ctrl.update(0.0, m)
    assert voltage == 2.0 and ctrl.unsaturated_voltage > 2.0
    y = m.vector(ctrl.outputs)
    x_post = before + ctrl.estimator_gain @ (y - np.asarray(ctrl.model.C) @ before)
    expected = np.asarray(ctrl.model.A) @ x_post + np.asarray(ctrl.model.B)[:, 0] * 2.0
    np.testing.assert_allclose(ctrl.state_estimate, expected)


def test_lqg_with_a_tight_voltage_limit_still_settles(soft):
    system = ArmSystem(soft)
    ctrl = LQGController(soft, LQGDesign(voltage_limit=3.0))
    result = closed_loop(system, ctrl, TARGET, 6.0)
    assert np.max(np.abs(result.voltage)) <= 3.0
    assert abs(result.theta[-1] - TARGET) < 0.01 * TARGET


def test_lqg_catches_up_over_skipped_samples(soft):
    """A late call (two periods) propagates the estimate over the missed period."""
    system = ArmSystem(soft)
    a = LQGController(soft)
    b = LQGController(soft)
    for ctrl in (a, b):
        ctrl.set_reference(1.0)
    m0 = Measurement.from_state(system, system.rest_state())
    v = a.update(0.0, m0)
    assert b.update(0.0, m0) == v
    # a: sample at 0.01 s with the same (unchanged) measurement, then 0.02 s
    a.update(0.01, m0)
    skipped = a.state_estimate
    # b: the 0.01 s call is skipped: its estimate is propagated once over the missed period
    # with the voltage it held, then updated as at any sample (the filter's equations)
    prior = b.state_estimate
    a_d, b_v = np.asarray(b.model.A), np.asarray(b.model.B)[:, 0]
    propagated = a_d @ prior + b_v * v
    y = m0.vector(b.outputs)
    post = propagated + b.estimator_gain @ (y - np.asarray(b.model.C) @ propagated)
    voltage = b.update(0.02, m0)
    assert b.missed_periods == 1
    np.testing.assert_allclose(b.state_estimate, a_d @ post + b_v * voltage, rtol=1e-12,
                               atol=1e-15)
    assert np.max(np.abs(b.state_estimate - skipped)) > 1e-9   # a's path is a different one


# -- PD / PID ------------------------------------------------------------------------------
def test_pd_law_and_saturation():
    ctrl = PDController(PDDesign(kp=4.0, kd=1.0, voltage_limit=5.0))
    ctrl.set_reference(1.0)
    assert ctrl.update(0.0, Measurement(0.5, 0.0, theta_dot=0.5)) == pytest.approx(1.5)
    assert ctrl.update(0.01, Measurement(-1.0, 0.0, theta_dot=0.0)) == 5.0
    assert ctrl.unsaturated_voltage == pytest.approx(8.0)


def test_pd_differentiates_the_angle_without_a_rate():
    ctrl = PDController(PDDesign(kp=1.0, kd=2.0))
    ctrl.set_reference(0.0)
    ctrl.update(0.0, Measurement(0.0, 0.0))
    # theta rose by 0.01 rad in 0.01 s: rate 1 rad/s
    assert ctrl.update(0.01, Measurement(0.01, 0.0)) == pytest.approx(-0.01 - 2.0)


def test_pid_integral_freezes_while_saturated():
    ctrl = PDController(PDDesign(kp=100.0, kd=0.0, ki=10.0, voltage_limit=1.0))
    ctrl.set_reference(1.0)
    for k in range(100):
        ctrl.update(0.01 * k, Measurement(0.0, 0.0, theta_dot=0.0))
    assert ctrl.integral == 0.0  # saturated all along in the direction of the error
    ctrl = PDController(PDDesign(kp=1.0, kd=0.0, ki=10.0, voltage_limit=100.0))
    ctrl.set_reference(1.0)
    for k in range(10):
        ctrl.update(0.01 * k, Measurement(0.0, 0.0, theta_dot=0.0))
    assert ctrl.integral == pytest.approx(10.0 * 1.0 * 0.01 * 10)


def test_pid_removes_a_steady_disturbance(soft):
    """With a constant disturbance torque PD leaves an offset; the integral removes it."""
    system = ArmSystem(soft)

    def final_error(design):
        ctrl = PDController(design)
        ctrl.set_reference(0.5)
        sim = Simulator(system, 1e-3)
        for k in range(8000):
            if k % 10 == 0:
                voltage = ctrl.update(sim.time, Measurement.from_state(system, sim.x))
            sim.step((voltage, -0.5))
        return abs(sim.x[system.layout.theta] - 0.5)

    assert final_error(PDDesign()) > 0.01
    assert final_error(PDDesign(ki=5.0)) < 1e-3


def test_reference_must_be_finite():
    with pytest.raises(ValueError, match="reference"):
        PDController().set_reference(math.inf)


# -- the manoeuvre of issue 5 --------------------------------------------------------------
@pytest.mark.parametrize("kind", CONTROLLERS)
def test_manoeuvre_ends_within_one_percent(manoeuvres, kind):
    result, metrics = manoeuvres[kind]
    assert metrics.final_error < 0.01
    assert not math.isnan(metrics.settling_time) and metrics.settling_time < 2.0
    assert metrics.voltage_peak <= DEFAULT_VOLTAGE_LIMIT


def test_lqg_has_no_steady_state_error(manoeuvres):
    assert manoeuvres["lqg"][1].final_error < 1e-4


def test_lqg_cuts_residual_vibration(manoeuvres):
    pd, lqg = manoeuvres["pd"][1], manoeuvres["lqg"][1]
    factor = pd.residual_rms / lqg.residual_rms
    print(f"residual tip RMS (t >= {RESIDUAL_FROM} s): PD {pd.residual_rms:.3g} m, "
          f"LQG {lqg.residual_rms:.3g} m, factor {factor:.3g}")
    assert factor > RESIDUAL_FACTOR
    assert lqg.tip_peak < pd.tip_peak


def test_controllers_work_on_the_paper_arm_too():
    params = ArmParameters()
    system = ArmSystem(params)
    for kind in CONTROLLERS:
        result = closed_loop(system, make_controller(kind, params), TARGET, 5.0)
        assert abs(result.theta[-1] - TARGET) < 0.01 * TARGET, kind


def test_closed_loop_checks_its_arguments(soft):
    system = ArmSystem(soft)
    ctrl = PDController()
    with pytest.raises(ValueError, match="not a whole multiple"):
        closed_loop(system, ctrl, 1.0, 1.0, dt=3e-3)
    with pytest.raises(ValueError, match="drive must be 'motor'"):
        closed_loop(ArmSystem(soft, "torque"), ctrl, 1.0, 1.0)
    with pytest.raises(ValueError, match="measurement_delay"):
        closed_loop(system, ctrl, 1.0, 1.0, measurement_delay=-1)


def test_metrics_of_a_known_response():
    t = np.linspace(0.0, 2.0, 201)
    theta = np.where(t < 1.0, t * 1.1, 1.0)  # ramps to 1.1 at t = 1, then on target
    tip = np.where(t < 1.5, 0.01, 0.001)
    m = manoeuvre_metrics(t, theta, tip, np.ones_like(t) * 3.0, 1.0, residual_from=1.5)
    assert m.overshoot == pytest.approx(0.1 - 0.011, abs=1e-12)
    assert m.settling_time == pytest.approx(1.0)
    assert m.tip_peak == 0.01 and m.residual_rms == pytest.approx(0.001)
    assert m.voltage_peak == 3.0 and m.final_error == 0.0
    with pytest.raises(ValueError, match="no step"):
        manoeuvre_metrics(t, theta, tip, tip, 0.0, 1.0)


# -- viscobeam control ---------------------------------------------------------------------
def test_cli_control_prints_metrics_and_writes_files(capsys, tmp_path):
    out, png = tmp_path / "run.csv", tmp_path / "run.png"
    status = cli.main(["control", "--controller", "lqg", "--config", str(SOFT_ARM),
                       "--target", "1", "--duration", "2", "--output", str(out),
                       "--plot", str(png)])
    stdout, stderr = capsys.readouterr()
    assert status == 0, stderr
    for needle in ("settling time:", "overshoot:", "peak tip deflection:", "residual tip:",
                   "peak voltage:"):
        assert needle in stdout
    with open(out, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == ClosedLoopResult.COLUMNS + MEASURED_COLUMNS
    assert len(rows) == 2002
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("argv, needle", [
    (["--design", "kp=-2"], "kp = -2"),
    (["--design", "kq=1"], "unknown pd design parameter 'kq'"),
    (["--design", "rate_hz=300"], "not a whole multiple"),
    (["--set", "beam.length=0"], "beam.length"),
    (["--output", "x.txt"], "--output"),
])
def test_cli_control_bad_input_is_one_line(capsys, argv, needle):
    status = cli.main(["control", "--controller", "pd", "--target", "1", "--duration", "1",
                       *argv])
    stdout, stderr = capsys.readouterr()
    assert status == 2 and stdout == ""
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("viscobeam control: error:"), stderr
    assert needle in lines[0], lines[0]
