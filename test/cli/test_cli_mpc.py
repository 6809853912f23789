"""``viscobeam control --controller mpc`` and ``viscobeam sweep --controller mpc``: the
solver status line, bounded CSV voltages, one-line refusals of bad designs
(docs/control.md, "Constrained MPC")."""

import math
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_usage_error, read_columns, run

from viscobeam_ros.sweep.output import read_results

REPO = Path(__file__).resolve().parents[2]
SOFT_ARM = REPO / "config" / "soft_arm.yaml"


def test_cli_control_mpc_prints_its_solver_status(capsys, tmp_path):
    status, out, err = run(capsys, "control", "--controller", "mpc", "--config", SOFT_ARM,
                           "--target", "1", "--duration", "0.5", "--profile",
                           "minimum-jerk:0.4", "--output", tmp_path / "m.csv")
    assert status == 0, err
    assert "controller status:" in out and "lqr_fallbacks" in out and "p99_solve_ms" in out
    c = read_columns(tmp_path / "m.csv")
    assert np.all(np.isfinite(c["voltage"])) and np.max(np.abs(c["voltage"])) <= 10.0


@pytest.mark.parametrize("design, needle", [
    ("horizon=0", "horizon = 0"),
    ("slew_limit=1", "infeasible constraint set"),
    ("voltage_limit=-2", "voltage_limit"),
    ("tip_weight=-1", "tip_weight"),
])
def test_cli_control_mpc_bad_design_is_one_line(capsys, design, needle):
    status, out, err = run(capsys, "control", "--controller", "mpc", "--target", "1",
                           "--duration", "0.1", "--design", design)
    assert_usage_error(status, out, err, needle)


def test_sweep_runs_the_mpc(capsys, tmp_path):
    status, _, err = run(capsys, "sweep", "--controller", "mpc", "--config", SOFT_ARM,
                         "--target", "0.3", "--duration", "0.3", "--vary",
                         "design.horizon=5,10", "--workers", "0", "--output",
                         tmp_path / "s.csv")
    assert status == 0, err
    _, rows = read_results(tmp_path / "s.csv")
    assert [r["design.horizon"] for r in rows] == [5, 10]
    assert all(not r["error"] and math.isfinite(r["peak_voltage"]) for r in rows)
    status, out, err = run(capsys, "sweep", "--controller", "mpc", "--target", "0.3",
                           "--duration", "0.3", "--vary", "design.horizon=0,10",
                           "--workers", "0", "--output", tmp_path / "bad.csv")
    assert_usage_error(status, out, err, "design.horizon")
