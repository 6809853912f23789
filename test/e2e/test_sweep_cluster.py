"""``viscobeam sweep`` on Dask: 1 worker, 2 workers and a separately started ``dask
scheduler`` + ``dask worker`` pair on 127.0.0.1 give the rows of the in-process run (the
same floats); the version check against the workers; Ctrl-C of a running sweep."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from viscobeam_ros.cli import main as cli
from viscobeam_ros.sweep import engine
from viscobeam_ros.sweep.output import read_results

#: Seconds to wait for a process of the cluster to come up (a busy machine is slow).
STARTUP_TIMEOUT = 120.0
#: A Monte Carlo sweep of 4 runs of 0.2 s, one run per task (so the workers share them).
ARGV = ["sweep", "--voltage-square", "6,0.05", "--duration", "0.2",
        "--vary", "beam.youngs_modulus=uniform(8e5,1.2e6)",
        "--vary", "motor.torque_constant=uniform(0.04,0.06)",
        "--samples", "4", "--lhs", "--seed", "7", "--batch", "1"]
BIN = Path(sys.executable).parent


def sweep(path, *extra):
    status = cli.main([*ARGV, *extra, "--output", str(path)])
    assert status == 0
    return repr(read_results(path)[1])          # repr: every float exactly, nan as nan


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return sweep(tmp_path_factory.mktemp("ref") / "r.parquet", "--workers", "0")


@pytest.mark.parametrize("workers", ["1", "2"])
def test_local_cluster_rows_equal_the_in_process_rows(tmp_path, reference, workers):
    assert sweep(tmp_path / "r.parquet", "--workers", workers) == reference


@pytest.fixture(scope="module")
def external_scheduler(tmp_path_factory):
    """A ``dask scheduler`` and one ``dask worker`` process on loopback; killed afterwards."""
    folder = tmp_path_factory.mktemp("cluster")
    scheduler_file = folder / "scheduler.json"
    common = {"cwd": folder, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    processes = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1",
                                   "--port", "0", "--dashboard-address", "127.0.0.1:0",
                                   "--scheduler-file",
                                   str(scheduler_file)], **common)]
    try:
        deadline = time.monotonic() + STARTUP_TIMEOUT
        while not scheduler_file.exists() or not scheduler_file.read_text().strip():
            assert time.monotonic() < deadline and processes[0].poll() is None
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        processes.append(subprocess.Popen(
            [str(BIN / "dask"), "worker", "--scheduler-file", str(scheduler_file), "--host",
             "127.0.0.1", "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
             "--dashboard-address", "127.0.0.1:0"], **common))
        from distributed import Client
        with Client(address, timeout=STARTUP_TIMEOUT) as client:
            client.wait_for_workers(1, timeout=STARTUP_TIMEOUT)
        yield address
    finally:
        for process in reversed(processes):
            process.kill()
            process.wait()


def test_external_scheduler_rows_equal_the_in_process_rows(tmp_path, reference,
                                                           external_scheduler):
    assert sweep(tmp_path / "r.csv", "--scheduler", external_scheduler) == reference


def test_workers_of_another_version_are_refused(tmp_path, capsys, monkeypatch,
                                                external_scheduler):
    monkeypatch.setattr(engine, "__version__", "0.0.0-other")
    status = cli.main([*ARGV, "--scheduler", external_scheduler, "--output",
                       str(tmp_path / "r.csv")])
    err = capsys.readouterr().err
    assert status == 2 and "must run viscobeam_ros 0.0.0-other like this client" in err
    assert err.count("\n") == 1 and not (tmp_path / "r.csv").exists()


def _default_sigint() -> None:
    """The child's SIGINT as a terminal's Ctrl-C finds it: default, not inherited ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_stops_a_cluster_sweep_and_keeps_its_rows(tmp_path):
    """Ctrl-C: exit 130, the finished rows kept, ``--resume`` completes them.  The child
    starts with SIGINT at its default: a test runner started in the background of a
    non-interactive shell has it ignored, the child would inherit that, and Python then
    installs no KeyboardInterrupt handler (the sweep would rightly ignore the signal)."""
    argv = ["sweep", "--torque-pulse", "0.5,1", "--duration", "0.2", "--batch", "1",
            "--vary", "beam.viscosity=0:100:30"]
    out = tmp_path / "r.csv"
    process = subprocess.Popen([str(BIN / "viscobeam"), *argv, "--workers", "1",
                                "--output", str(out)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                               env={**os.environ, "PYTHONUNBUFFERED": "1"},
                               preexec_fn=_default_sigint)
    journal = tmp_path / "r.csv.part"
    deadline = time.monotonic() + STARTUP_TIMEOUT
    try:
        while not (journal.exists() and journal.read_text().count("\n") >= 3):
            assert time.monotonic() < deadline and process.poll() is None
            time.sleep(0.05)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=STARTUP_TIMEOUT)
    finally:
        process.kill()
    assert process.returncode == 130, err
    assert "--resume continues" in err and not journal.exists()
    _, kept = read_results(out)
    runs = [row["run"] for row in kept]
    assert len(runs) >= 2 and runs == sorted(runs) and len(runs) < 30
    assert cli.main([*argv, "--workers", "0", "--output", str(out), "--resume"]) == 0
    assert cli.main([*argv, "--workers", "0", "--output", str(tmp_path / "all.csv")]) == 0
    assert repr(read_results(out)[1]) == repr(read_results(tmp_path / "all.csv")[1])
