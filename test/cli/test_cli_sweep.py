"""``viscobeam sweep`` in this process (``--workers 0``): rows against ``simulate`` and
``control``, plots, bad input, Ctrl-C and ``--resume``.  The Dask executions: test/e2e."""

import math
import socket

import numpy as np
import pytest

from cli_helpers import read_columns, run

from viscobeam_ros.cli import sweep as sweep_command
from viscobeam_ros.control.closed_loop import manoeuvre_metrics
from viscobeam_ros.sweep import engine
from viscobeam_ros.sweep.output import read_results

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: A tiny open-loop grid: 2 x 2 runs of 0.2 s of the motor-driven arm.
OPEN = ["--voltage-square", "6,0.05", "--duration", "0.2", "--vary", "beam.viscosity=10,60",
        "--vary", "motor.torque_constant=0.04,0.06", "--workers", "0"]
#: A tiny closed-loop grid: PD gains on the default arm.
CLOSED = ["--controller", "pd", "--target", "0.3", "--duration", "0.4", "--vary",
          "design.kp=5,9", "--set", "beam.viscosity=20", "--workers", "0"]


def test_open_loop_rows_equal_single_simulate_runs(capsys, tmp_path):
    status, out, err = run(capsys, "sweep", *OPEN, "--output", tmp_path / "r.csv",
                           "--keep-traces", tmp_path / "traces")
    assert status == 0, err
    _, rows = read_results(tmp_path / "r.csv")
    assert len(rows) == 4
    for row in rows:
        single = tmp_path / f"single{row['run']}.csv"
        status, _, err = run(capsys, "simulate", "--voltage-square", "6,0.05", "--duration",
                             "0.2", "--set", f"beam.viscosity={row['beam.viscosity']!r}",
                             "--set", f"motor.torque_constant={row['motor.torque_constant']!r}",
                             "--output", single)
        assert status == 0, err
        c = read_columns(single)
        tip, t = c["tip_deflection"], c["t"]
        assert row["peak_tip"] == np.abs(tip).max()
        assert row["tip_rms"] == np.sqrt(np.mean(tip[t >= 0.1] ** 2))
        assert row["final_theta"] == c["theta"][-1]
        assert row["peak_voltage"] == np.abs(c["voltage"]).max()
        assert row["peak_current"] == np.abs(c["current"]).max()
        assert row["dissipated_energy"] == c["dissipated_energy"][-1]
        # --keep-traces writes the same CSV as the single run, byte for byte
        trace = tmp_path / "traces" / f"run_{row['run']:06d}.csv"
        assert trace.read_bytes() == single.read_bytes()


def test_closed_loop_rows_equal_single_control_runs(capsys, tmp_path):
    status, _, err = run(capsys, "sweep", *CLOSED, "--output", tmp_path / "r.parquet")
    assert status == 0, err
    _, rows = read_results(tmp_path / "r.parquet")
    for row in rows:
        single = tmp_path / f"c{row['run']}.csv"
        status, _, err = run(capsys, "control", "--controller", "pd", "--target", "0.3",
                             "--duration", "0.4", "--set", "beam.viscosity=20", "--design",
                             f"kp={row['design.kp']!r}", "--output", single)
        assert status == 0, err
        c = read_columns(single)
        m = manoeuvre_metrics(c["t"], c["theta"], c["tip_deflection"], c["voltage"], 0.3,
                              0.2)
        assert row["final_theta"] == c["theta"][-1] == m.final_theta
        assert row["theta_error"] == abs(c["theta"][-1] - 0.3)
        assert row["peak_tip"] == np.abs(c["tip_deflection"]).max()
        assert row["tip_rms"] == m.residual_rms
        assert row["peak_voltage"] == np.abs(c["voltage"]).max()
        assert row["peak_current"] == np.abs(c["current"]).max()
        assert row["overshoot"] == m.overshoot
        assert row["settling_time"] == m.settling_time or (
            math.isnan(row["settling_time"]) and math.isnan(m.settling_time))


@pytest.mark.parametrize("extra, panels", [
    (["--vary", "beam.viscosity=0,50,100"], "curve"),
    (["--vary", "beam.viscosity=0,100", "--vary", "motor.torque_constant=0.04,0.06"],
     "heat map"),
    (["--vary", "beam.viscosity=uniform(0,100)", "--samples", "6", "--lhs",
      "--spec", "peak_tip<=2e-4", "--spec", "tip_rms<1e-4"], "histogram")])
def test_plots(capsys, tmp_path, extra, panels):
    status, out, err = run(capsys, "sweep", "--voltage-square", "6,0.05", "--duration", "0.1",
                           "--workers", "0", *extra, "--output", tmp_path / "r.csv",
                           "--plot", tmp_path / "p.png")
    assert status == 0, err
    data = (tmp_path / "p.png").read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 10_000
    if panels == "histogram":
        _, rows = read_results(tmp_path / "r.csv")
        ok = [r["peak_tip"] <= 2e-4 and r["tip_rms"] < 1e-4 for r in rows]
        assert [r["passed"] for r in rows] == ok
        assert f"{sum(ok)} of 6" in out


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("argv, words", [
    (["--vary", "beam.viscosty=1,2"], "unknown key 'beam.viscosty' (did you mean"),
    (["--vary", "beam.viscosity=1:2"], "SPEC '1:2'"),
    (["--vary", "beam.viscosity"], "expected KEY=SPEC"),
    (["--vary", "beam.viscosity=normal(35,-1)", "--samples", "4"], "sigma > 0"),
    (["--vary", "beam.viscosity=uniform(5,1)", "--samples", "4"], "a < b"),
    (["--vary", "beam.viscosity=normal(35,1)"], "needs --samples"),
    (["--vary", "beam.viscosity=1,2", "--samples", "3"], "must be a distribution"),
    (["--vary", "design.kp=1,2"], "design keys need --controller"),
    (["--vary", "beam.viscosity=1,2", "--spec", "speed<=1"], "unknown metric 'speed'"),
    (["--vary", "beam.viscosity=1,2", "--vary", "beam.length=1,2", "--vary",
      "hub.inertia=1,2", "--plot", "p.png"], "draws one or two varied keys"),
    (["--vary", "beam.viscosity=1,2", "--target", "1"], "need --controller"),
    (["--vary", "beam.viscosity=1,2", "--output", "r.txt"], "unknown suffix '.txt'"),
    (["--vary", "beam.viscosity=uniform(1,2)", "--samples", "2", "--seed", "-1"],
     "argument --seed: must be an integer >= 0, got '-1'"),
    (["--vary", "beam.viscosity=uniform(1,2)", "--samples", "2", "--seed", "nan"],
     "argument --seed: 'nan' is not an integer"),
])
def test_bad_input_is_one_line_and_status_2(capsys, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    base = ["sweep", "--torque-pulse", "0.5,1", "--duration", "0.1", "--workers", "0"]
    if "--output" not in argv:
        argv = argv + ["--output", "r.csv"]
    status, out, err = run(capsys, *base, *argv)
    assert status == 2 and words in err and err.count("\n") == 1, err
    assert not (tmp_path / "r.csv").exists()


def test_unreachable_scheduler_is_one_line(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT", 1.0)
    address = f"tcp://127.0.0.1:{_free_port()}"
    status, _, err = run(capsys, "sweep", "--torque-pulse", "0.5,1", "--duration", "0.1",
                         "--vary", "beam.viscosity=1,2", "--scheduler", address,
                         "--output", tmp_path / "r.csv")
    assert status == 2 and f"cannot reach the Dask scheduler at {address}" in err
    assert err.count("\n") == 1


def test_existing_output_needs_resume_and_the_same_definition(capsys, tmp_path):
    out = tmp_path / "r.parquet"
    assert run(capsys, "sweep", *OPEN, "--output", out)[0] == 0
    status, _, err = run(capsys, "sweep", *OPEN, "--output", out)
    assert status == 2 and "exists; use --resume" in err and err.count("\n") == 1
    status, _, err = run(capsys, "sweep", *OPEN, "--dt", "2e-3", "--output", out, "--resume")
    assert status == 2 and "different sweep definition (differs in dt)" in err
    status, text, err = run(capsys, "sweep", *OPEN, "--output", out, "--resume")
    assert status == 0 and "4 runs (4 already in" in text


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_ctrl_c_keeps_finished_rows_and_resume_completes(capsys, tmp_path, monkeypatch,
                                                         suffix):
    reference = tmp_path / f"ref{suffix}"
    argv = [*OPEN, "--batch", "1"]
    assert run(capsys, "sweep", *argv, "--output", reference)[0] == 0
    real = sweep_command.run_batch        # Ctrl-C arrives during the third task
    monkeypatch.setattr(sweep_command, "run_batch", _Wrapped(real, stop_at=3))
    out = tmp_path / f"r{suffix}"
    status, _, err = run(capsys, "sweep", *argv, "--output", out)
    assert status == 130 and "stopped: 2 of 4 runs kept" in err
    _, kept = read_results(out)
    assert [r["run"] for r in kept] == [0, 1]
    monkeypatch.setattr(sweep_command, "run_batch", real)
    status, text, err = run(capsys, "sweep", *argv, "--output", out, "--resume")
    assert status == 0 and "(2 already in" in text, err
    # the same metadata and rows (repr: every float exactly, nan as nan)
    assert repr(read_results(out)) == repr(read_results(reference))


class _Wrapped:
    """``run_batch`` that raises KeyboardInterrupt on its ``stop_at``-th call."""

    def __init__(self, func, stop_at):
        self.func, self.stop_at, self.calls = func, stop_at, 0

    def __call__(self, points, plan):
        self.calls += 1
        if self.calls == self.stop_at:
            raise KeyboardInterrupt
        return self.func(points, plan)


# -- the embedded cluster's size (issue 22, item 6) ----------------------------------------------
#: OPEN without its ``--workers 0``.
OPEN_DEFAULT_WORKERS = OPEN[:-2]


def _machine(monkeypatch, cores, available):
    """Pretend this machine has ``cores`` cores and ``available`` bytes of free memory."""
    monkeypatch.setattr(engine.os, "cpu_count", lambda: cores)
    monkeypatch.setattr("psutil.virtual_memory", lambda: type("Memory", (), {
        "available": available})())


class _RecordingExecutors:
    """Stands in for DaskExecutor: records the workers asked for, runs in this process."""

    def __init__(self):
        self.asked = []

    def local(self, workers):
        self.asked.append(workers)
        return engine.InProcess()


@pytest.mark.parametrize("cores, available, workers, words", [
    (2, 1.0e9, 4, "at most 3 (8 for its 2 cores at 4 per core, 3 in its 1 GB of available "
                  "memory at ~300 MB each)"),
    (2, 64e9, 9, "at most 8 (8 for its 2 cores"),
    (1, 1.0e8, 2, "at most 1 (4 for its 1 core at 4 per core, 0 in its 0.1 GB"),
])
def test_workers_beyond_the_machine_are_refused_before_anything_starts(
        capsys, tmp_path, monkeypatch, cores, available, workers, words):
    _machine(monkeypatch, cores, available)
    monkeypatch.setattr(sweep_command, "DaskExecutor", None)  # reaching it fails the test
    monkeypatch.setattr(sweep_command, "ResultStore", None)
    status, out, err = run(capsys, "sweep", *OPEN_DEFAULT_WORKERS, "--workers", workers,
                           "--output", tmp_path / "r.csv")
    assert status == 2 and err.count("\n") == 1 and out == "", err
    assert f"argument --workers: {workers} worker processes are more than" in err
    assert words in err and "--scheduler" in err
    assert list(tmp_path.iterdir()) == []


def test_workers_beyond_this_machine_are_refused(capsys, tmp_path):
    too_many = engine.local_worker_limit().workers + 1
    status, _, err = run(capsys, "sweep", *OPEN_DEFAULT_WORKERS, "--workers", too_many,
                         "--output", tmp_path / "r.csv")
    assert status == 2 and "argument --workers" in err and err.count("\n") == 1, err


def test_the_default_workers_are_bounded_by_memory_with_a_warning(capsys, tmp_path,
                                                                  monkeypatch):
    _machine(monkeypatch, 16, 1.0e9)
    executors = _RecordingExecutors()
    monkeypatch.setattr(sweep_command, "DaskExecutor", executors)
    status, out, err = run(capsys, "sweep", *OPEN_DEFAULT_WORKERS, "--output",
                           tmp_path / "r.csv")
    assert status == 0, err
    assert executors.asked == [3]
    assert err.splitlines() == ["viscobeam sweep: warning: starting 3 worker processes, not "
                                "one per core (16): this machine runs at most 3 (64 for its "
                                "16 cores at 4 per core, 3 in its 1 GB of available memory "
                                "at ~300 MB each)"]
    assert len(read_results(tmp_path / "r.csv")[1]) == 4


def test_the_default_workers_are_one_per_core_within_the_bound(capsys, tmp_path,
                                                               monkeypatch):
    _machine(monkeypatch, 2, 64e9)
    executors = _RecordingExecutors()
    monkeypatch.setattr(sweep_command, "DaskExecutor", executors)
    status, _, err = run(capsys, "sweep", *OPEN_DEFAULT_WORKERS, "--output",
                         tmp_path / "r.csv")
    assert status == 0 and err == "", err
    assert executors.asked == [2]
