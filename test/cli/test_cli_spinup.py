"""``viscobeam simulate --hub-angle-profile spinup:OMEGA,T``: the prescribed hub motion input.

Bad values must end the command with exit status 2 and one ``viscobeam simulate: error:``
line naming the option, like every other input error of the CLI (test/test_cli.py).
"""

import math

import numpy as np
import pytest

from cli_helpers import read_columns, read_csv, run

from viscobeam_ros.cli.simulate import hub_profile
from viscobeam_ros.sim.signals import SpinUpProfile
from viscobeam_ros.sim.sensors import MEASURED_COLUMNS
from viscobeam_ros.sim.simulator import RESULT_COLUMNS

#: A short valid spin-up run on the default arm: 0.2 s of a 2 rad/s spin-up in 1 s.
SPINUP = ["simulate", "--hub-angle-profile", "spinup:2,1", "--duration", "0.2"]


def assert_usage_error(status, out, err, *needles):
    """Exit 2, nothing on stdout, one ``viscobeam simulate: error:`` line naming needles."""
    assert status == 2, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("viscobeam simulate: error: "), err
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"


def test_spinup_profile_drives_the_prescribed_hub(capsys, tmp_path):
    out_csv = tmp_path / "spin.csv"
    status, out, err = run(capsys, *SPINUP, "--output", out_csv)
    assert status == 0, err
    assert err == ""
    assert "drive prescribed" in out and "spin-up to 2 rad/s in 1 s" in out
    header, _ = read_csv(out_csv)
    assert header == list(RESULT_COLUMNS + MEASURED_COLUMNS)
    col = read_columns(out_csv)
    profile = SpinUpProfile(2.0, 1.0)
    # the held input is the step mean of the acceleration: the rate is exact at each step
    # (to the 10 significant digits of the CSV) and the angle second order in dt
    expected_rate = [profile.rate(t) for t in col["t"]]
    np.testing.assert_allclose(col["omega"], expected_rate, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(col["theta"], [profile.theta(t) for t in col["t"]],
                               atol=1e-6)
    assert np.all(col["hub_torque"][1:] > 0)      # the hub must push to spin the arm up
    assert np.all(col["voltage"] == 0) and np.all(col["current"] == 0)


def test_negative_rate_spins_the_other_way(capsys, tmp_path):
    out_csv = tmp_path / "neg.csv"
    status, _, err = run(capsys, "simulate", "--hub-angle-profile", "spinup:-3,0.5",
                         "--duration", "0.6", "--output", out_csv)
    assert status == 0, err
    data = np.loadtxt(out_csv, delimiter=",", skiprows=1)
    assert data[-1, RESULT_COLUMNS.index("omega")] == pytest.approx(-3.0, rel=1e-9)


def test_help_documents_the_profile(capsys):
    status, out, _ = run(capsys, "simulate", "--help")
    assert status == 0
    assert "--hub-angle-profile" in out and "spinup:OMEGA,T" in out
    assert "Kane" in out and "prescribed" in out


@pytest.mark.parametrize("value, needles", [
    ("6,15", ("--hub-angle-profile", "spinup:OMEGA,T", "'6,15'")),       # no profile name
    ("spin:6,15", ("--hub-angle-profile", "spinup:OMEGA,T", "'spin:6,15'")),
    ("ramp:6,15", ("--hub-angle-profile", "'ramp:6,15'")),               # unknown profile
    ("spinup:6", ("--hub-angle-profile", "two numbers", "'spinup:6'")),
    ("spinup:6,15,2", ("--hub-angle-profile", "two numbers")),
    ("spinup:", ("--hub-angle-profile", "two numbers")),
    ("spinup:,15", ("--hub-angle-profile", "two numbers")),
    ("spinup:fast,15", ("--hub-angle-profile", "OMEGA", "'fast'", "not a number")),
    ("spinup:6,slow", ("--hub-angle-profile", "T", "'slow'", "not a number")),
    ("spinup:6,0", ("--hub-angle-profile", "T must be > 0")),
    ("spinup:6,-15", ("--hub-angle-profile", "T must be > 0")),
    ("spinup:nan,15", ("--hub-angle-profile", "OMEGA must be a finite number")),
    ("spinup:inf,15", ("--hub-angle-profile", "OMEGA must be a finite number")),
    ("spinup:6,inf", ("--hub-angle-profile", "T must be a finite number")),
])
def test_bad_profile_is_one_line_usage_error(capsys, value, needles):
    status, out, err = run(capsys, "simulate", "--hub-angle-profile", value,
                           "--duration", "0.1")
    assert_usage_error(status, out, err, *needles)


def test_profile_excludes_the_other_inputs(capsys):
    status, out, err = run(capsys, *SPINUP, "--torque-pulse", "0.55,2")
    assert_usage_error(status, out, err, "not allowed with", "--hub-angle-profile")
    status, out, err = run(capsys, *SPINUP, "--voltage-square", "5,2.5")
    assert_usage_error(status, out, err, "not allowed with")


def test_profile_needs_a_value(capsys):
    status, out, err = run(capsys, "simulate", "--duration", "0.1", "--hub-angle-profile")
    assert_usage_error(status, out, err, "--hub-angle-profile", "expected one argument")


def test_hub_profile_parser_returns_the_profile():
    profile = hub_profile(" Spinup:4, 15 ")
    assert isinstance(profile, SpinUpProfile)
    assert (profile.omega, profile.period) == (4.0, 15.0)
    assert profile.drive == "prescribed"
    assert profile.theta(20.0) == pytest.approx(4.0 * (20.0 - 7.5))
    assert math.isclose(profile.rate(15.0), 4.0)
