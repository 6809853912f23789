"""The CLI with the model extensions: ``simulate``, ``statespace`` and ``control``."""

import json
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import read_columns, run

SOFT_ARM = Path(__file__).resolve().parents[2] / "config" / "soft_arm.yaml"

FLEXIBLE = ["--set", "joint.flexible=true", "--set", "joint.stiffness=300",
            "--set", "payload.mass=0.5"]


def test_simulate_writes_the_motor_side_columns(capsys, tmp_path):
    path = tmp_path / "run.csv"
    status, out, err = run(capsys, "simulate", "--voltage-square", "5,0.05", "--duration",
                           "0.1", *FLEXIBLE, "--set", "friction.coulomb=0.02", "--output",
                           path)
    assert status == 0, err
    columns = read_columns(path)
    assert "motor_angle" in columns and "motor_rate" in columns
    assert f"{len(columns)} columns" in out
    # the motor side leads the hub through the joint: both turn, by different amounts
    assert columns["motor_angle"][-1] != columns["theta"][-1] != 0.0
    assert np.all(np.isfinite(columns["motor_rate"]))
    assert "relative residual" in out and not err


def test_statespace_names_the_new_states_and_says_what_friction_keeps(capsys, tmp_path):
    path = tmp_path / "model.json"
    status, out, err = run(capsys, "statespace", *FLEXIBLE, "--set", "friction.coulomb=0.1",
                           "--set", "friction.viscous=0.01", "--output", path)
    assert status == 0, err
    names = json.loads(path.read_text())["state_names"]
    assert names[:3] == ["current", "motor_angle", "theta"] and "motor_angle_dot" in names
    assert "viscous part" in out and "not in A, B" in out


def test_inconsistent_extension_values_are_one_line_errors(capsys):
    status, out, err = run(capsys, "simulate", "--torque-pulse", "0.5,0.01", "--duration",
                           "0.02", "--set", "friction.coulomb=0.5", "--set",
                           "friction.stiction=0.2")
    assert status == 2 and "friction.stiction" in err and len(err.strip().splitlines()) == 1
    status, out, err = run(capsys, "simulate", "--torque-pulse", "0.5,0.01", "--duration",
                           "0.02", "--integrator", "central-difference", "--dt", "1e-5",
                           "--set", "friction.coulomb=0.5")
    assert status == 2 and "central-difference" in err


def test_control_runs_the_lqg_on_the_extended_soft_arm(capsys):
    status, out, err = run(capsys, "control", "--controller", "lqg", "--config",
                           SOFT_ARM, "--set", "joint.flexible=true", "--set",
                           "joint.stiffness=20", "--set", "payload.mass=0.1", "--target", "1",
                           "--duration", "4", "--residual-from", "3")
    assert status == 0, err
    final = [line for line in out.splitlines() if line.startswith("final angle")][0]
    assert float(final.split()[2]) == pytest.approx(1.0, abs=1e-2)
