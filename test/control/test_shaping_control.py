"""The controllers with an input shaper (:meth:`Controller.set_shaper`), offline: the shaped
reference they track, the closed loop's record of it and its effect on the soft arm.

The shaper's own closed forms: test/control/test_shaping.py; the ROS nodes:
test/ros/test_shaping_node.py; the 10x target: bench/bench_shaping.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from viscobeam_ros.control.closed_loop import closed_loop, manoeuvre_metrics
from viscobeam_ros.control.controllers import make_controller
from viscobeam_ros.control.design import CONTROLLERS, Measurement
from viscobeam_ros.control.shaping import shaper_for_model
from viscobeam_ros.control.trajectory import MinimumJerk
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model.system import ArmSystem

SOFT_ARM = Path(__file__).resolve().parents[2] / "config" / "soft_arm.yaml"
#: Simulator step and run length, s (a 1 rad step settles in ~1.6 s with ZVD).
DT, DURATION = 1e-3, 3.0
#: Residual window, s: after both runs have settled (docs/control.md).
RESIDUAL_FROM = 2.0
#: Sums of three impulses' amplitudes: float rounding ~1e-16.
EXACT = 1e-12


@pytest.fixture(scope="module")
def soft():
    params = load_config(SOFT_ARM)
    return params, ArmSystem(params)


@pytest.fixture(scope="module")
def pd_runs(soft):
    """PD alone and PD + ZVD, 1 rad step on the soft arm: {name: (result, metrics)}."""
    params, system = soft
    runs = {}
    for name in ("none", "zvd"):
        controller = make_controller("pd", params)
        controller.set_shaper(shaper_for_model(params, name))
        result = closed_loop(system, controller, 1.0, DURATION, DT)
        runs[name] = (result, manoeuvre_metrics(result.t, result.theta, result.tip_deflection,
                                                result.voltage, 1.0, RESIDUAL_FROM), controller)
    return runs


def test_shaped_reference_is_the_staircase_held_between_samples(pd_runs):
    result, _, controller = pd_runs["zvd"]
    shaper = controller.shaper
    period = controller.period
    # the controller samples at t_k = k period and holds: at any t the shaped reference is
    # the staircase sum A_i [t_i <= t_k] of the last sample (1 rad from 0)
    sample_t = np.floor(result.t / period + 1e-9) * period
    expected = np.array([shaper.amplitudes[shaper.times <= tk + 1e-12].sum() for tk in sample_t])
    np.testing.assert_allclose(result.shaped_reference, expected, rtol=0, atol=EXACT)
    assert np.all(result.reference == 1.0)  # the commanded reference is the step itself
    columns = list(result.columns())
    assert columns.index("shaped_reference") == columns.index("reference") + 1
    assert pd_runs["none"][0].shaped_reference is None
    assert "shaped_reference" not in pd_runs["none"][0].columns()


def test_zvd_cuts_the_pd_arms_residual_vibration(pd_runs):
    plain, shaped = pd_runs["none"][1], pd_runs["zvd"][1]
    period = 1.0 / pd_runs["zvd"][2].shaper.modes[0].frequency_hz
    factor = plain.residual_rms / shaped.residual_rms
    print(f"residual RMS {plain.residual_rms:.3g} -> {shaped.residual_rms:.3g} m ({factor:.3g}x),"
          f" settling {plain.settling_time:.3f} -> {shaped.settling_time:.3f} s")
    # bench/bench_shaping.py measures 12.6x over t >= 2 s of 4 s; the 2-3 s window of this
    # shorter run is the same physics: the 10x holds here too
    assert factor >= 10.0
    assert shaped.settling_time - plain.settling_time <= period
    assert shaped.tip_peak < 0.5 * plain.tip_peak  # the move itself bends the link less
    assert abs(shaped.final_error) < 1e-3


def test_no_shaper_is_the_unshaped_loop_bit_for_bit(soft):
    params, system = soft
    runs = []
    for shaper in (False, True):
        controller = make_controller("lqg", params)
        if shaper:
            controller.set_shaper(shaper_for_model(params, "none"))
        runs.append(closed_loop(system, controller, 0.5, 0.3, DT).table())
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_reset_restarts_the_shaping_at_the_measured_angle(soft, kind):
    params, _ = soft
    controller = make_controller(kind, params)
    controller.set_shaper(shaper_for_model(params, "zv"))
    a1 = controller.shaper.amplitudes[0]
    controller.set_reference(1.0)
    controller.reset(Measurement(theta=0.3, tip_deflection=0.0, theta_dot=0.0, current=0.0))
    controller.update(0.0, Measurement(theta=0.3, tip_deflection=0.0, theta_dot=0.0,
                                       current=0.0))
    assert controller.shaped_reference == pytest.approx(0.3 + 0.7 * a1, abs=EXACT)
    assert controller.reference == 1.0
    # a new step later is shaped on its own, from the reference in force
    t_late = 1.0
    controller.set_reference(-1.0)
    controller.update(t_late, Measurement(theta=1.0, tip_deflection=0.0, theta_dot=0.0,
                                          current=0.0))
    assert controller.shaped_reference == pytest.approx(1.0 - 2.0 * a1, abs=EXACT)


def test_lqg_tracks_a_shaped_minimum_jerk_move(soft):
    params, system = soft
    controller = make_controller("lqg", params)
    controller.set_shaper(shaper_for_model(params, "ei"))
    move = MinimumJerk(0.0, 1.0, 1.0)
    result = closed_loop(system, controller, move, 2.0, DT)
    metrics = manoeuvre_metrics(result.t, result.theta, result.tip_deflection, result.voltage,
                                1.0, 1.8)
    # the shaped move ends a shaper duration after the move: 1.34 s, then the reference is 1
    assert result.shaped_reference[-1] == pytest.approx(1.0, abs=EXACT)
    assert metrics.final_error < 0.01 and math.isfinite(metrics.settling_time)
    # each sample is the sum of the move's shifted copies (at t = 0.5 s, a sample time)
    shaper = controller.shaper
    expected = sum(a * move.sample(0.5 - ti).theta
                   for a, ti in zip(shaper.amplitudes, shaper.times))
    assert result.shaped_reference[int(round(0.5 / DT))] == pytest.approx(expected, abs=EXACT)
