"""``viscobeam sweep`` in this process (``--workers 0``): rows against ``simulate`` and
``control``, plots, bad input, Ctrl-C and ``--resume``.  The Dask executions: test/e2e."""

import errno
import json
import math
import os
import resource
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import DiskFull, read_columns, run

from viscobeam_ros.cli import main as cli
from viscobeam_ros.cli import sweep as sweep_command
from viscobeam_ros.control.closed_loop import manoeuvre_metrics
from viscobeam_ros.io import files
from viscobeam_ros.sweep import engine
from viscobeam_ros.sweep import output as sweep_output
from viscobeam_ros.sweep.output import read_results

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: The console scripts of this environment.
BIN = Path(sys.executable).parent
#: Longest a ``viscobeam sweep`` process of a few runs may take before the test fails, s
#: (a hang guard, not a timing: such a process needs a few seconds).
SUBPROCESS_TIMEOUT = 120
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


# -- a full disk, a cut journal, a read-only folder (issue 22, items 5 and 7) --------------------
#: OPEN in tasks of one run (a journal write per run).
OPEN_BY_RUN = [*OPEN, "--batch", "1"]


def _no_room(*args, **kwargs):
    """``os.fdopen`` of a full disk: the output's temporary file cannot take a byte."""
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_full_disk_during_a_sweep_is_one_line_and_resume_completes(capsys, tmp_path,
                                                                     monkeypatch, suffix):
    reference = tmp_path / f"ref{suffix}"
    assert run(capsys, "sweep", *OPEN_BY_RUN, "--output", reference)[0] == 0
    out = tmp_path / f"r{suffix}"
    journal = tmp_path / f"r{suffix}.part"
    # the journal's first line and two runs fit, the third run's line is cut by the disk
    monkeypatch.setattr(sweep_output, "open", DiskFull(4, part=30).open, raising=False)
    monkeypatch.setattr(files.os, "fdopen", _no_room)
    status, text, err = run(capsys, "sweep", *OPEN_BY_RUN, "--output", out)
    assert status == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err == (f"viscobeam sweep: error: argument --output: cannot write {journal}: No "
                   f"space left on device; 2 of 4 runs kept in {journal} (cannot write {out}: "
                   f"No space left on device) (--resume continues once there is room)\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([reference.name, journal.name])
    monkeypatch.undo()                        # room again
    status, text, err = run(capsys, "sweep", *OPEN_BY_RUN, "--output", out, "--resume")
    assert status == 0 and "(2 already in" in text and err == "", err
    assert repr(read_results(out)) == repr(read_results(reference))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([reference.name, out.name])


def test_a_full_disk_at_the_end_keeps_every_run_in_the_journal(capsys, tmp_path, monkeypatch):
    out, journal = tmp_path / "r.parquet", tmp_path / "r.parquet.part"
    monkeypatch.setattr(files.os, "fdopen", _no_room)
    status, _, err = run(capsys, "sweep", *OPEN, "--output", out)
    assert status == 2 and err.count("\n") == 1, err
    assert (f"argument --output: cannot write {out}: No space left on device; 4 of 4 runs "
            f"kept in {journal} (--resume writes {out} once there is room)") in err
    monkeypatch.undo()
    monkeypatch.setattr(sweep_command, "run_batch", None)  # nothing is run again
    status, text, err = run(capsys, "sweep", *OPEN, "--output", out, "--resume")
    assert status == 0 and "(4 already in" in text, err
    assert len(read_results(out)[1]) == 4 and not journal.exists()


def _file_size_limit(limit):
    """``preexec_fn`` of a process that may write files of at most ``limit`` bytes (EFBIG
    beyond; Python ignores SIGXFSZ)."""
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def _journal_sizes(tmp_path):
    """Bytes of OPEN's journal before its first row, and of its longest row line."""
    args = cli.build_parser("sweep").parse_args(["sweep", *OPEN, "--output", "x.csv"])
    store = sweep_output.ResultStore(tmp_path / "probe.csv",
                                     sweep_command.build_definition(args), resume=False)
    head = store.journal.stat().st_size
    store.discard()
    _, rows = read_results(tmp_path / "ref.parquet")
    return head, max(len(json.dumps(row)) + 1 for row in rows)


def test_a_journal_cut_by_a_file_size_limit_resumes_or_restarts(capsys, tmp_path):
    """The real write path in a process whose files may not grow beyond a limit (EFBIG, as
    ENOSPC for a full disk): the journal's end is cut (and the Parquet output does not fit),
    then resumed without deleting anything."""
    assert run(capsys, "sweep", *OPEN_BY_RUN, "--output", tmp_path / "ref.parquet")[0] == 0
    head, row = _journal_sizes(tmp_path)
    out, journal = tmp_path / "r.parquet", tmp_path / "r.parquet.part"
    argv = [str(BIN / "viscobeam"), "sweep", *OPEN_BY_RUN, "--output", str(out)]
    for limit, kept in ((head // 2, None), (head + 2 * row + row // 2, 2)):
        done = subprocess.run(argv, capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT,
                              preexec_fn=_file_size_limit(limit))
        lines = done.stderr.splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert f"cannot write {journal}: File too large" in lines[0]
        if kept is None:   # not even the first line: refused, nothing left behind
            assert not journal.exists() and not out.exists()
            continue
        assert f"{kept} of 4 runs kept in {journal}" in lines[0]
        assert journal.read_bytes().count(b"\n") == 1 + kept      # ends after a whole line
        assert journal.read_bytes().endswith(b"\n")
    status, text, err = run(capsys, "sweep", *OPEN_BY_RUN, "--output", out, "--resume")
    assert status == 0 and "(2 already in" in text and err == "", err
    assert repr(read_results(out)) == repr(read_results(tmp_path / "ref.parquet"))


@pytest.mark.parametrize("content, note", [
    (b"", "a sweep journal without a finished run"),
    (b'{"meta": {"viscobeam_ros.vers', "a sweep journal without a finished run")])
@pytest.mark.parametrize("resume", [[], ["--resume"]])
def test_an_empty_or_cut_journal_is_removed_with_one_line(capsys, tmp_path, content, note,
                                                          resume):
    out = tmp_path / "r.parquet"
    journal = tmp_path / "r.parquet.part"
    journal.write_bytes(content)
    status, text, err = run(capsys, "sweep", *OPEN, "--output", out, *resume)
    assert status == 0, err
    assert err == f"viscobeam sweep: note: removed {journal}: {note} (its sweep stopped " \
                  f"before writing one); nothing is lost\n"
    assert "4 runs (0 already in" in text and len(read_results(out)[1]) == 4


def test_a_journal_cut_inside_a_row_resumes_with_one_line(capsys, tmp_path, monkeypatch):
    out = tmp_path / "r.csv"
    journal = tmp_path / "r.csv.part"
    real = sweep_command.run_batch        # killed (no finish) during the third task
    monkeypatch.setattr(sweep_command, "run_batch", _Wrapped(real, stop_at=3))
    monkeypatch.setattr(sweep_output.ResultStore, "finish", _killed)
    assert run(capsys, "sweep", *OPEN_BY_RUN, "--output", out)[0] == 130
    monkeypatch.undo()
    journal.write_bytes(journal.read_bytes()[:-5])          # its last line cut
    status, text, err = run(capsys, "sweep", *OPEN_BY_RUN, "--output", out, "--resume")
    assert status == 0 and "(1 already in" in text, err
    assert err == (f"viscobeam sweep: note: {journal}: left out its end, cut when its sweep "
                   f"stopped; 1 finished runs taken from it\n")
    assert [row["run"] for row in read_results(out)[1]] == [0, 1, 2, 3]


def _killed(store, specs=()):
    """``ResultStore.finish`` of a process killed before it could write the output."""
    raise KeyboardInterrupt


@pytest.mark.parametrize("where", ["/sys", "read-only"])
def test_an_output_folder_that_cannot_be_written_is_refused_before_any_run(
        capsys, tmp_path, monkeypatch, where):
    if where == "/sys":  # sysfs refuses new files, to root as well
        folder = Path("/sys")
        if not folder.is_dir() or os.access(folder, os.W_OK) and os.geteuid() != 0:
            pytest.skip("no /sys that refuses new files")
        reason = ("Permission denied", "Read-only file system")
    else:
        folder = tmp_path

        def read_only(*args, **kwargs):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        monkeypatch.setattr(sweep_output, "open", read_only, raising=False)
        reason = ("Read-only file system",)
    monkeypatch.setattr(sweep_command, "run_batch", None)   # reaching a run fails the test
    status, out, err = run(capsys, "sweep", *OPEN, "--output", folder / "r.parquet")
    assert status == 2 and out == "" and err.count("\n") == 1, err
    assert f"argument --output: cannot write {folder / 'r.parquet.part'}: " in err
    assert any(text in err for text in reason), err
