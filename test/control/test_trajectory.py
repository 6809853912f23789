"""Trajectories and the model's feed-forward (:mod:`viscobeam_ros.control.trajectory`), offline.

The minimum-jerk profile and the interpolation are checked against their defining boundary
conditions and numerical derivatives; the feed-forward voltage against the rigid-body closed
form and the quasi-static deflection against the cantilever under its own inertial load; the
closed loops against the claims of docs/control.md, "Trajectories".
"""

from pathlib import Path

import numpy as np
import pytest

from viscobeam_ros.cli import main as cli
from viscobeam_ros.control.closed_loop import closed_loop
from viscobeam_ros.control.controllers import PDController, make_controller
from viscobeam_ros.control.design import Measurement, PDDesign
from viscobeam_ros.control.trajectory import (Feedforward, MinimumJerk, PointTrajectory,
                                              ReferenceSample, parse_profile)
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model.system import ArmSystem

ROOT = Path(__file__).resolve().parents[2]
SOFT_ARM = ROOT / "config" / "soft_arm.yaml"


def derivatives(traj, t, h=1e-6):
    """Central differences of theta, theta_dot and theta_ddot (error O(h^2))."""
    s = [traj.sample(t + k * h) for k in (-1, 1)]
    return ((s[1].theta - s[0].theta) / (2 * h), (s[1].theta_dot - s[0].theta_dot) / (2 * h),
            (s[1].theta_ddot - s[0].theta_ddot) / (2 * h))


def test_minimum_jerk_is_rest_to_rest_and_consistent():
    mj = MinimumJerk(0.2, 1.2, 1.5, t0=0.5)
    assert mj.sample(0.5) == ReferenceSample(0.2) and mj.sample(2.0) == ReferenceSample(1.2)
    mid = mj.sample(1.25)
    assert mid.theta == pytest.approx(0.7)             # symmetric: half way at half time
    assert mid.theta_dot == pytest.approx(1.875 / 1.5)  # peak rate 15/8 d/T
    assert mid.theta_ddot == pytest.approx(0.0, abs=1e-12)
    for t in (0.6, 1.0, 1.7, 1.95):
        s = mj.sample(t)
        numeric = derivatives(mj, t)
        assert (s.theta_dot, s.theta_ddot, s.theta_dddot) == pytest.approx(numeric, rel=1e-6,
                                                                           abs=1e-6)
    with pytest.raises(ValueError, match="duration"):
        MinimumJerk(0.0, 1.0, 0.0)


@pytest.mark.parametrize("text, expected", [("step", ("step", None)),
                                            ("minimum-jerk:1.5", ("minimum-jerk", 1.5))])
def test_parse_profile(text, expected):
    assert parse_profile(text) == expected


@pytest.mark.parametrize("text", ["minimum-jerk", "minimum-jerk:0", "minimum-jerk:x", "ramp:1",
                                  "step:2"])
def test_parse_profile_refuses(text):
    with pytest.raises(ValueError):
        parse_profile(text)


@pytest.mark.parametrize("vel, acc, order", [
    ((), (), 1), ((0.5, 0.0), (), 3), ((0.5, 0.0), (0.1, 0.0), 5)])
def test_point_trajectory_meets_its_points(vel, acc, order):
    start = ReferenceSample(0.1, 0.0)
    traj = PointTrajectory(10.0, [0.5, 1.5], [0.6, 1.0], vel, acc, start)
    assert traj.order == order and traj.end_time == 11.5
    assert traj.sample(10.0).theta == pytest.approx(0.1)          # from the reference
    assert traj.sample(10.5).theta == pytest.approx(0.6)
    assert traj.sample(11.5).theta == pytest.approx(1.0)
    assert traj.sample(20.0) == ReferenceSample(1.0)               # held after the end
    if order >= 3:
        assert traj.sample(10.5 - 1e-9).theta_dot == pytest.approx(0.5, abs=1e-6)
        assert traj.sample(10.5 + 1e-9).theta_dot == pytest.approx(0.5, abs=1e-6)
        for t in (10.2, 10.9, 11.3):
            s = traj.sample(t)
            assert (s.theta_dot, s.theta_ddot) == pytest.approx(derivatives(traj, t)[:2],
                                                                rel=1e-5, abs=1e-5)
    if order == 5:
        assert traj.sample(10.5 + 1e-9).theta_ddot == pytest.approx(0.1, abs=1e-5)


@pytest.mark.parametrize("args, words", [
    (([], []), "no point"),
    (([0.5, 0.5], [1, 2]), "increasing"),
    (([-0.1], [1]), ">= 0"),
    (([0.5], [1, 2]), "positions"),
    (([0.5], [1], [0.1, 0.2]), "velocities"),
    (([0.5], [1], [], [0.1]), "without velocities"),
    (([0.5], [float("nan")]), "finite"),
])
def test_point_trajectory_refuses_bad_points(args, words):
    with pytest.raises(ValueError, match=words):
        PointTrajectory(0.0, *args)


def test_feedforward_voltage_is_the_rigid_body_closed_form():
    """V = R J theta''/(N K_m) + L' J theta'''/(N K_m) + N K_m theta' (J: rigid hub-axis
    inertia) for any link: exact up to rounding (1e-12 relative)."""
    for params in (load_config(), load_config(SOFT_ARM)):
        system = ArmSystem(params)
        ff, m = Feedforward(system), params.motor
        ref = ReferenceSample(0.3, 0.7, 2.0, 5.0)
        g, j = m.torque_gain, system.hub_inertia
        exact = (m.resistance * j * ref.theta_ddot + m.inductance * j * ref.theta_dddot) / g \
            + g * ref.theta_dot
        assert ff.voltage(ref) == pytest.approx(exact, rel=1e-12)
        x = ff.state(ref)
        assert x[0] == pytest.approx(j * ref.theta_ddot / g, rel=1e-12)  # the current


def test_feedforward_deflection_is_the_cantilever_under_its_inertial_load():
    """At n = 64 the quasi-static tip deflection for a hub acceleration a is the clamped
    beam's under q(s) = -rho a (r + s): -rho a (r L^4 / 8 + 11 L^5 / 120) / EI; the finite
    differences converge as h^2 (0.03 % measured at n = 64; 0.5 % allowed)."""
    params = load_config(SOFT_ARM).with_values({"beam.segments": 64})
    beam = params.beam
    system = ArmSystem(params)
    x = Feedforward(system).state(ReferenceSample(0.0, 0.0, 1.0))
    exact = -beam.mass_per_length * (beam.hub_radius * beam.length ** 4 / 8
                                     + 11 * beam.length ** 5 / 120) / beam.flexural_rigidity
    assert x[system.layout.tip] == pytest.approx(exact, rel=5e-3)


def test_pd_tracks_the_rate_of_the_trajectory():
    pd = PDController(PDDesign(kp=2.0, kd=0.5))
    pd.reset()
    pd.set_trajectory(MinimumJerk(0.0, 1.0, 1.0))
    ref = MinimumJerk(0.0, 1.0, 1.0).sample(0.3)
    volts = pd.update(0.3, Measurement(theta=0.1, tip_deflection=0.0, theta_dot=0.2))
    assert volts == pytest.approx(2.0 * (ref.theta - 0.1) + 0.5 * (ref.theta_dot - 0.2))
    assert pd.reference == ref.theta
    pd.set_reference(0.5)  # a step ends the trajectory
    assert pd.trajectory is None


def test_lqg_follows_a_minimum_jerk_move_closely_with_its_feedforward():
    """During a 1.5 s move the LQG (feed-forward and reference state) stays within 1.5 % of
    the step of the moving reference (measured 0.79 %); the PD (no model) lags by more than
    10 % (measured 12.6 %)."""
    params = load_config(SOFT_ARM)
    system = ArmSystem(params)
    move = MinimumJerk(0.0, 1.0, 1.5)
    lag = {}
    for kind in ("pd", "lqg"):
        result = closed_loop(system, make_controller(kind, params), move, 2.0)
        during = result.t <= move.end_time
        lag[kind] = np.max(np.abs(result.theta - result.reference)[during])
    assert lag["lqg"] < 0.015 < 0.1 < lag["pd"], lag


def test_cli_control_profile(capsys):
    status = cli.main(["control", "--controller", "pd", "--config", str(SOFT_ARM), "--target",
                       "1", "--duration", "2", "--profile", "minimum-jerk:1"])
    out = capsys.readouterr().out
    assert status == 0 and "(minimum-jerk:1)" in out
    status = cli.main(["control", "--controller", "pd", "--target", "1", "--duration", "2",
                       "--profile", "minimum-jerk:-1"])
    err = capsys.readouterr().err
    assert status == 2 and "--profile" in err and len(err.strip().splitlines()) == 1
