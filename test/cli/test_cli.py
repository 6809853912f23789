"""Tests of the ``viscobeam`` command line (:mod:`viscobeam_ros.cli.main`) and the progress bar.

Most runs call :func:`viscobeam_ros.cli.main` in-process (``capsys`` captures stdout and
stderr); a few start the real console script as a subprocess to check what a user sees: exit
status 2, exactly one line on stderr, no traceback.
"""

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import tqdm.std

from cli_helpers import assert_usage_error, read_csv, run
from viscobeam_ros.cli import main as cli
from viscobeam_ros.cli import simulate as simulate_command
from viscobeam_ros.cli.outputs import progress
from viscobeam_ros.io.config import load_config
from viscobeam_ros.io.modelfiles import SUFFIXES, load
from viscobeam_ros.sim.sensors import MEASURED_COLUMNS
from viscobeam_ros.sim.simulator import RESULT_COLUMNS

#: Columns the CSV must have at least (the brief of the ``simulate`` command).
REQUIRED_COLUMNS = ("t", "theta", "omega", "tip_deflection", "current", "voltage",
                    "hub_torque", "energy")
#: A short, valid torque-pulse run (50 steps of the default 1 ms).
PULSE = ["simulate", "--torque-pulse", "0.55,0.02", "--duration", "0.05"]
#: Number of beam segments of the default parameters (sizes of the state-space model).
SEGMENTS = load_config().beam.segments


# -- simulate: good runs -------------------------------------------------------------------
def test_torque_pulse_writes_csv_and_summary(capsys, tmp_path):
    out_csv = tmp_path / "pulse.csv"
    status, out, err = run(capsys, *PULSE, "--output", out_csv)
    assert status == 0, err
    assert err == ""  # no warning, and no progress bar: stderr is not a terminal here
    header, data = read_csv(out_csv)
    assert header == list(RESULT_COLUMNS + MEASURED_COLUMNS)
    assert set(REQUIRED_COLUMNS) <= set(header)
    assert data.shape == (round(0.05 / 1e-3) + 1, len(header))
    col = {name: data[:, k] for k, name in enumerate(header)}
    np.testing.assert_allclose(col["t"], np.arange(51) * 1e-3, atol=1e-12)
    # ideal sensors (the default): the measured columns are the true ones, exactly
    true_columns = ("theta", "omega", "tip_deflection", "current")
    for measured, true in zip(MEASURED_COLUMNS, true_columns):
        np.testing.assert_array_equal(col[measured], col[true])
    assert np.all(col["hub_torque"][:20] == 0.55) and np.all(col["hub_torque"][20:] == 0.0)
    assert np.all(col["current"] == 0.0) and np.all(col["voltage"] == 0.0)  # torque drive
    for label in ("final state", "theta =", "theta_dot =", "peak tip deflection",
                  "energy balance", "relative residual", "steps", "wall time",
                  "real-time factor", str(out_csv)):
        assert label in out, label
    # the printed final angle is the last CSV row
    theta_text = out.split("theta = ")[1].split(" rad")[0]
    assert float(theta_text) == pytest.approx(col["theta"][-1], rel=1e-5)


def test_negative_torque_amplitude_is_a_value_not_an_option(capsys, tmp_path):
    status, _, err = run(capsys, "simulate", "--torque-pulse", "-0.5,0.01",
                         "--duration", "0.02", "--output", tmp_path / "neg.csv")
    assert status == 0, err
    _, data = read_csv(tmp_path / "neg.csv")
    assert data[0, RESULT_COLUMNS.index("hub_torque")] == -0.5


def test_voltage_square_drives_the_motor_model(capsys, tmp_path):
    out_csv = tmp_path / "square.csv"
    status, out, err = run(capsys, "simulate", "--voltage-square", "6,0.01",
                           "--duration", "0.04", "--dt", "0.002", "--output", out_csv)
    assert status == 0, err
    assert "drive motor" in out
    header, data = read_csv(out_csv)
    assert data.shape[0] == 21
    volts = data[:, header.index("voltage")]
    np.testing.assert_array_equal(volts[:5], 6.0)
    np.testing.assert_array_equal(volts[5:10], -6.0)
    assert np.all(data[1:, header.index("current")] != 0.0)


def test_voltage_csv_input(capsys, tmp_path):
    table = tmp_path / "volts.csv"
    table.write_text("t,voltage\n0,2\n0.01,-3\n")
    out_csv = tmp_path / "run.csv"
    status, _, err = run(capsys, "simulate", "--voltage-csv", table, "--duration", "0.02",
                         "--output", out_csv)
    assert status == 0, err
    header, data = read_csv(out_csv)
    volts = data[:, header.index("voltage")]
    np.testing.assert_array_equal(volts[:10], 2.0)
    np.testing.assert_array_equal(volts[10:], -3.0)


def test_config_set_substeps_and_explicit_integrator(capsys, tmp_path):
    config = tmp_path / "arm.yaml"
    config.write_text("beam:\n  segments: 4\n  viscosity: 0.0\n")
    out_csv = tmp_path / "cd.csv"
    status, out, err = run(capsys, *PULSE, "--config", config, "--set", "beam.length=0.8",
                           "--integrator", "central-difference", "--substeps", "20",
                           "--output", out_csv)
    assert status == 0, err
    # 1 ms / 20 is below the explicit stability limit: no stability warning (the first-order
    # scheme's power balance does miss by ~1e-3, and the run says so)
    assert "stability limit" not in err
    assert "4 segments" in out and "central-difference" in out and "20 substeps" in out
    assert read_csv(out_csv)[1].shape[0] == 51


def test_off_grid_switch_warns_on_one_stderr_line(capsys):
    status, out, err = run(capsys, "simulate", "--torque-pulse", "0.5,0.0105",
                           "--duration", "0.03")
    assert status == 0
    assert "final state" in out
    lines = err.splitlines()
    assert len(lines) == 1
    assert "warning" in lines[0] and "0.0105" in lines[0] and "held" in lines[0]


def test_diverging_explicit_run_warns_then_fails_with_status_1(capsys, tmp_path):
    target = tmp_path / "never.csv"
    status, out, err = run(capsys, "simulate", "--torque-pulse", "0.5,0.01", "--duration",
                           "0.3", "--integrator", "central-difference", "--output", target)
    assert status == 1 and out == "" and not target.exists()
    warning, error = err.splitlines()  # exactly two lines, no RuntimeWarning noise
    assert "warning" in warning and "stability limit" in warning and "--substeps" in warning
    assert "error: integration failed" in error and "non-finite" in error


def test_help_and_version_exit_zero(capsys):
    status, out, _ = run(capsys, "simulate", "--help")
    assert status == 0
    for option in ("--torque-pulse", "--voltage-square", "--voltage-csv", "--config",
                   "--set", "--duration", "--dt", "--integrator", "--substeps", "--output"):
        assert option in out
    status, out, _ = run(capsys, "--help")
    assert status == 0 and "simulate" in out and "statespace" in out
    assert run(capsys, "--version")[0] == 0


def test_registry_builds_one_subparser_per_command():
    names = [command.name for command in cli.COMMANDS]
    assert {"simulate", "statespace"} <= set(names) and len(names) == len(set(names))
    actions = [a for a in cli.build_parser()._actions if a.dest == "command"]
    assert list(actions[0].choices) == names


# -- simulate: bad input, one test per case ------------------------------------------------
def test_unknown_option(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--bogus"), "unrecognized arguments", "--bogus",
                       "viscobeam simulate")


def test_unknown_subcommand(capsys):
    assert_usage_error(*run(capsys, "simulat"), "invalid choice", "simulat")


def test_torque_pulse_without_width(capsys):
    assert_usage_error(*run(capsys, "simulate", "--torque-pulse", "0.5", "--duration", "1"),
                       "--torque-pulse", "AMP,WIDTH", "'0.5'")


def test_torque_pulse_not_a_number(capsys):
    assert_usage_error(*run(capsys, "simulate", "--torque-pulse", "abc,2", "--duration", "1"),
                       "--torque-pulse", "AMP", "'abc'", "not a number")


def test_torque_pulse_nan(capsys):
    assert_usage_error(*run(capsys, "simulate", "--torque-pulse", "nan,2", "--duration", "1"),
                       "--torque-pulse", "finite")


@pytest.mark.parametrize("width", ["-2", "0"])
def test_torque_pulse_width_not_positive(capsys, width):
    assert_usage_error(*run(capsys, "simulate", f"--torque-pulse=0.5,{width}",
                            "--duration", "1"), "--torque-pulse", "WIDTH", "> 0")


def test_voltage_square_half_period_negative(capsys):
    assert_usage_error(*run(capsys, "simulate", "--voltage-square", "6,-1", "--duration", "1"),
                       "--voltage-square", "HALF_PERIOD")


def test_negative_duration(capsys):
    assert_usage_error(*run(capsys, "simulate", "--torque-pulse", "1,1", "--duration", "-1"),
                       "--duration", "> 0")


def test_nan_duration(capsys):
    assert_usage_error(*run(capsys, "simulate", "--torque-pulse", "1,1", "--duration", "nan"),
                       "--duration", "finite")


def test_negative_dt(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--dt", "-1e-3"), "--dt", ">= 1e-09")


def test_duration_shorter_than_one_step(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--dt", "0.2"), "--duration", "one step")


def test_absurd_number_of_steps(capsys):
    # the run streams (no memory bound): its number of steps is bounded instead
    assert_usage_error(*run(capsys, "simulate", "--torque-pulse", "1,1", "--duration", "1e6",
                            "--dt", "1e-6"), "--duration", "steps")


def test_zero_substeps(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--substeps", "0"), "--substeps", ">= 1")


def test_unknown_integrator(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--integrator", "rk4"), "--integrator", "rk4")


def test_missing_input(capsys):
    assert_usage_error(*run(capsys, "simulate", "--duration", "1"), "--torque-pulse",
                       "--voltage-square", "--voltage-csv", "required")


def test_two_inputs(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--voltage-square", "6,1"), "--voltage-square",
                       "not allowed")


def test_missing_duration(capsys):
    assert_usage_error(*run(capsys, "simulate", "--torque-pulse", "1,1"), "--duration")


def test_unknown_set_key(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--set", "beam.lenght=2"), "--set",
                       "beam.lenght", "did you mean beam.length")


def test_bad_set_value(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--set", "beam.length=-1"), "--set",
                       "beam.length", "out of range")


def test_non_numeric_set_value(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--set", "beam.segments=many"),
                       "beam.segments", "integer")


def test_set_without_equals(capsys):
    assert_usage_error(*run(capsys, *PULSE, "--set", "beam.length"), "--set", "KEY=VALUE",
                       "beam.length")


def test_missing_config_file(capsys, tmp_path):
    missing = tmp_path / "nope.yaml"
    assert_usage_error(*run(capsys, *PULSE, "--config", missing), str(missing),
                       "No such file")


def test_unreadable_config_file(capsys, tmp_path):
    # a directory cannot be read as a file, also for root (for whom chmod 000 does not count)
    assert_usage_error(*run(capsys, *PULSE, "--config", tmp_path), str(tmp_path),
                       "cannot read")


def test_bad_yaml(capsys, tmp_path):
    config = tmp_path / "bad.yaml"
    config.write_text("beam: [length: 1\n")
    assert_usage_error(*run(capsys, *PULSE, "--config", config), str(config), "YAML")


def test_unknown_key_in_config(capsys, tmp_path):
    config = tmp_path / "typo.yaml"
    config.write_text("beam:\n  viscosty: 3\n")
    assert_usage_error(*run(capsys, *PULSE, "--config", config), str(config),
                       "beam.viscosty")


def test_missing_voltage_csv(capsys, tmp_path):
    missing = tmp_path / "volts.csv"
    assert_usage_error(*run(capsys, "simulate", "--voltage-csv", missing, "--duration", "1"),
                       "--voltage-csv", str(missing))


def test_malformed_voltage_csv(capsys, tmp_path):
    table = tmp_path / "volts.csv"
    table.write_text("time,volts\n0,1\n")
    assert_usage_error(*run(capsys, "simulate", "--voltage-csv", table, "--duration", "1"),
                       "--voltage-csv", str(table), "header")


def test_voltage_csv_not_text(capsys, tmp_path):
    table = tmp_path / "volts.csv"
    table.write_bytes(b"t,voltage\n0,\xff\xfe\n")
    assert_usage_error(*run(capsys, "simulate", "--voltage-csv", table, "--duration", "1"),
                       "--voltage-csv", str(table))


def test_unknown_output_suffix(capsys, tmp_path):
    assert_usage_error(*run(capsys, *PULSE, "--output", tmp_path / "run.txt"), "--output",
                       ".txt", ".csv")


def test_output_directory_missing(capsys, tmp_path):
    target = tmp_path / "no" / "such" / "run.csv"
    assert_usage_error(*run(capsys, *PULSE, "--output", target), "--output", str(target),
                       "does not exist")


def test_output_write_failure(capsys, tmp_path, monkeypatch):
    # a failure at write time (disk full, permissions) is reported like a bad path

    def fail(path, columns):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(simulate_command, "write_table", fail)
    target = tmp_path / "run.csv"
    assert_usage_error(*run(capsys, *PULSE, "--output", target), "--output", str(target),
                       "No space left")


# -- statespace ----------------------------------------------------------------------------
STATES = {"motor": 2 * SEGMENTS + 3, "torque": 2 * SEGMENTS + 2}
INPUTS = {"motor": 2, "torque": 1}


def load_model(path):
    """``{key: array or list}`` from a ``.npz``, ``.mat`` or ``.json`` model file."""
    if path.suffix == ".npz":
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    if path.suffix == ".mat":
        return scipy.io.loadmat(path)
    return json.loads(path.read_text())


@pytest.mark.parametrize("suffix,drive", [(".npz", "motor"), (".mat", "motor"),
                                          (".json", "torque")])
def test_statespace_writes_matrices_that_load_back(capsys, tmp_path, suffix, drive):
    path = tmp_path / f"model{suffix}"
    status, out, err = run(capsys, "statespace", "--drive", drive, "--dt", "1e-3",
                           "--output", path)
    assert status == 0, err
    n, m, p = STATES[drive], INPUTS[drive], 2
    data = load_model(path)
    shapes = {"A": (n, n), "B": (n, m), "C": (p, n), "D": (p, m), "Ad": (n, n), "Bd": (n, m)}
    for key, shape in shapes.items():
        assert np.asarray(data[key], dtype=float).shape == shape, key
    ad = np.asarray(data["Ad"], dtype=float)
    assert np.all(np.abs(np.linalg.eigvals(ad)) <= 1.0 + 1e-9)  # stable sampled system
    assert "freq [rad/s]" in out and "freq [Hz]" in out and "damping" in out
    assert f"{n} states" in out and str(path) in out


def test_statespace_without_dt_has_no_discrete_matrices(capsys, tmp_path):
    path = tmp_path / "model.npz"
    status, out, err = run(capsys, "statespace", "--output", path)
    assert status == 0, err
    data = load_model(path)
    assert data["A"].shape == (STATES["motor"],) * 2
    assert "Ad" not in data and "Bd" not in data


def test_statespace_file_still_reads_as_the_continuous_model(capsys, tmp_path):

    for suffix in SUFFIXES:
        path = tmp_path / f"model{suffix}"
        assert run(capsys, "statespace", "--dt", "0.01", "--output", path)[0] == 0
        model = load(path)
        assert model.dt is None and model.A.shape == (STATES["motor"],) * 2
        assert float(np.asarray(load_model(path)["sample_time"]).ravel()[0]) == 0.01


def test_statespace_about_a_steady_spin(capsys, tmp_path):
    path = tmp_path / "spin.npz"
    status, out, err = run(capsys, "statespace", "--drive", "torque", "--omega", "20",
                           "--output", path)
    assert status == 0, err
    assert "theta_dot = 20 rad/s" in out
    with np.load(path) as data:
        omega = list(data["state_names"]).index("theta_dot")
        assert data["x_eq"][omega] == 20.0


def test_statespace_unknown_suffix(capsys, tmp_path):
    assert_usage_error(*run(capsys, "statespace", "--output", tmp_path / "model.xlsx"),
                       "viscobeam statespace", "--output", ".xlsx", ".npz")


def test_statespace_suffix_is_case_sensitive(capsys, tmp_path):
    # numpy and scipy would append ".npz" / ".mat" to "model.NPZ": refuse it up front
    assert_usage_error(*run(capsys, "statespace", "--output", tmp_path / "model.NPZ"),
                       "--output", ".NPZ")


def test_statespace_requires_output(capsys):
    assert_usage_error(*run(capsys, "statespace"), "viscobeam statespace", "--output")


def test_statespace_bad_omega_and_drive(capsys, tmp_path):
    target = tmp_path / "m.npz"
    assert_usage_error(*run(capsys, "statespace", "--omega", "inf", "--output", target),
                       "--omega")
    assert_usage_error(*run(capsys, "statespace", "--drive", "hydraulic", "--output",
                            target), "--drive", "hydraulic")


def test_statespace_bad_set(capsys, tmp_path):
    assert_usage_error(*run(capsys, "statespace", "--set", "hub.inertia=0", "--output",
                            tmp_path / "m.npz"), "viscobeam statespace", "hub.inertia")


# -- the real console script ---------------------------------------------------------------
def _script():
    exe = Path(sys.executable).with_name("viscobeam")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("viscobeam")
    return [found] if found else [sys.executable, "-m", "viscobeam_ros.cli.main"]


@pytest.mark.parametrize("argv,needle", [
    (["simulate", "--torque-pulse", "0.5", "--duration", "1"], "--torque-pulse"),
    (PULSE + ["--set", "beam.lenght=2"], "beam.lenght"),
    (PULSE + ["--config", "/nonexistent/arm.yaml"], "/nonexistent/arm.yaml"),
    (["statespace", "--output", "model.txt"], ".txt"),
])
def test_console_script_bad_input(tmp_path, argv, needle):
    proc = subprocess.run(_script() + argv, cwd=tmp_path, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("viscobeam") and needle in lines[0]


def test_module_entry_point_good_run(tmp_path):
    env = dict(os.environ, PYTHONWARNINGS="error")
    proc = subprocess.run([sys.executable, "-m", "viscobeam_ros.cli.main", *PULSE,
                           "--output", "out.csv"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=60, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # a pipe: no progress bar
    assert "final state" in proc.stdout
    assert read_csv(tmp_path / "out.csv")[1].shape == (51, len(RESULT_COLUMNS + MEASURED_COLUMNS))


# -- progress bar (tqdm behind outputs.progress) ---------------------------------------------
class FakeTTY(io.StringIO):
    """A text stream that claims to be a terminal."""

    def isatty(self):
        return True


def drive(monkeypatch, stream, seconds_per_step, total=1000, calls=50):
    """Report progress ``calls`` times over ``total`` steps at a constant (fake) rate;
    return what was written to ``stream`` standing in for stderr."""
    clock = [100.0]
    monkeypatch.setattr(tqdm.std, "time", lambda: clock[0])
    monkeypatch.setattr(sys, "stderr", stream)
    with progress("sim") as report:
        for k in range(calls + 1):
            done = total * k // calls
            clock[0] = 100.0 + done * seconds_per_step
            report(done, total)
    return stream.getvalue()


def test_progress_shown_on_a_terminal_for_a_long_run(monkeypatch):
    text = drive(monkeypatch, FakeTTY(), seconds_per_step=3e-3)  # 3 s
    assert "sim" in text and "%" in text and "\r" in text


def test_progress_silent_for_a_short_run_on_a_terminal(monkeypatch):
    assert drive(monkeypatch, FakeTTY(), seconds_per_step=0.5e-3) == ""  # 0.5 s


def test_progress_never_written_to_a_pipe_or_file(monkeypatch):
    assert drive(monkeypatch, io.StringIO(), seconds_per_step=1.0) == ""  # 1000 s, a pipe


@pytest.mark.parametrize("integrator, warned", [("auto", False), ("exponential", True)])
def test_simulate_checks_its_own_power_balance(capsys, integrator, warned):
    # eta = 1e15 Pa s: the exponential integrator loses accuracy (auto avoids it); the run
    # that misses its power balance says so instead of printing a silently wrong result
    status, out, err = run(capsys, "simulate", "--voltage-square", "5,0.5", "--duration", "1",
                           "--set", "beam.viscosity=1e15", "--integrator", integrator)
    assert status == 0
    assert ("power balance misses" in err) == warned
