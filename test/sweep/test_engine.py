"""The sweep engine in this process: rows, failures, batching, result files and resume."""

import errno
import json
import math
import os

import pytest

from cli_helpers import DiskFull

from viscobeam_ros import __version__
from viscobeam_ros.io import files
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.sim.signals import TorquePulse, VoltageSquare
from viscobeam_ros.sweep.definition import SweepDefinition, make_vary
from viscobeam_ros.sweep import engine, output
from viscobeam_ros.sweep.engine import batches, run_points
from viscobeam_ros.sweep.output import (META_DEFINITION, META_VERSION, OutputError,
                                        ResultStore, parse_spec_line, read_results)
from viscobeam_ros.sweep.runner import METRICS, run_batch

BASE = ArmParameters().to_flat()


def definition(**changes):
    values = dict(base=BASE, varies=(make_vary("beam.viscosity", "10,40,70"),
                                     make_vary("motor.torque_constant", "0.04,0.06")),
                  duration=0.1, dt=1e-3, signal=VoltageSquare(6.0, 0.05))
    values.update(changes)
    return SweepDefinition(**values)


def _same(a, b):
    """Rows equal value by value (nan equals nan; floats exactly)."""
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
        for k in a)


@pytest.fixture(scope="module")
def grid_rows():
    d = definition()
    return d, run_points(d.points(), run_batch, d.plan(), batch=4)


def test_one_row_per_point_sorted_with_the_values(grid_rows):
    d, rows = grid_rows
    assert [r["run"] for r in rows] == list(range(6))
    assert [(r["beam.viscosity"], r["motor.torque_constant"]) for r in rows] == [
        (10.0, 0.04), (10.0, 0.06), (40.0, 0.04), (40.0, 0.06), (70.0, 0.04), (70.0, 0.06)]
    for r in rows:
        assert r["error"] == "" and not r["diverged"]
        finite = ("peak_tip", "tip_rms", "peak_voltage", "peak_current", "dissipated_energy")
        assert all(math.isfinite(r[m]) for m in finite)
        assert math.isnan(r["settling_time"])               # open loop: no manoeuvre
        assert r["peak_voltage"] == 6.0


def test_batch_size_does_not_change_a_row(grid_rows):
    d, rows = grid_rows
    assert run_points(d.points(), run_batch, d.plan(), batch=1) == rows
    assert [len(b) for b in batches(d.points(), 4)] == [4, 2]


def test_a_failed_run_is_a_row_and_never_stops_the_sweep():
    # normal(1e6, 1.5e6): some samples are negative Young's moduli (out of range)
    d = definition(varies=(make_vary("beam.youngs_modulus", "normal(1e6,1.5e6)"),),
                   samples=8, seed=2)
    rows = run_points(d.points(), run_batch, d.plan(), batch=3)
    bad = [r for r in rows if r["error"]]
    good = [r for r in rows if not r["error"]]
    assert bad and good
    for r in bad:
        assert r["beam.youngs_modulus"] <= 0 and "beam.youngs_modulus" in r["error"]
        assert all(math.isnan(r[m]) for m in METRICS) and not r["diverged"]
    assert all(r["beam.youngs_modulus"] > 0 and math.isfinite(r["peak_tip"]) for r in good)


def test_divergence_is_reported_per_run():
    # the explicit scheme at 5 ms is within its stability limit for the undamped soft beam
    # (6.6 ms at E = 1e3 Pa) and far beyond it for a stiff one (21 us at E = 1e8 Pa)
    d = definition(base={**BASE, "beam.viscosity": 0.0},
                   varies=(make_vary("beam.youngs_modulus", "1e3,1e8"),),
                   signal=TorquePulse(0.55, 2.0), dt=5e-3, duration=1.0,
                   integrator="central-difference")
    soft, stiff = run_points(d.points(), run_batch, d.plan())
    assert not soft["diverged"] and soft["error"] == ""
    assert stiff["diverged"] and "non-finite" in stiff["error"]


def test_definition_round_trips_through_json(grid_rows):
    d, _ = grid_rows
    again = SweepDefinition.from_dict(json.loads(d.to_json()))
    assert again.to_json() == d.to_json() and again.points() == d.points()


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_results_read_back_exactly_with_their_metadata(tmp_path, grid_rows, suffix):
    d, rows = grid_rows
    path = tmp_path / f"r{suffix}"
    store = ResultStore(path, d, resume=False)
    store.add(rows[3:])
    store.add(rows[:3])
    specs = [parse_spec_line("peak_tip<=1e-3")]
    finished = store.finish(specs)
    assert not store.journal.exists()
    meta, back = read_results(path)
    assert meta[META_VERSION] == __version__
    assert json.loads(meta[META_DEFINITION]) == json.loads(d.to_json())
    assert len(back) == len(finished)
    assert all(_same(a, b) for a, b in zip(back, finished))   # every float exactly
    assert [r["run"] for r in back] == list(range(6)) and all(r["passed"] for r in back)


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_resume_skips_finished_runs_and_refuses_another_definition(tmp_path, grid_rows,
                                                                   suffix):
    d, rows = grid_rows
    path = tmp_path / f"r{suffix}"
    first = ResultStore(path, d, resume=False)
    first.add(rows[:2])
    first.finish()
    with pytest.raises(OutputError, match="exists; use --resume"):
        ResultStore(path, d, resume=False)
    again = ResultStore(path, d, resume=True)
    assert again.done() == {0, 1}
    again.add(rows[2:4])                       # ... and the process is killed: no finish()
    third = ResultStore(path, d, resume=True)  # the journal is read back too
    assert third.done() == {0, 1, 2, 3}
    third.add(rows[4:])
    assert all(_same(a, b) for a, b in zip(third.finish(), rows))
    other = definition(duration=0.2)
    with pytest.raises(OutputError, match=r"different sweep definition \(differs in duration"):
        ResultStore(path, other, resume=True)


def test_a_file_that_is_not_a_sweep_is_not_resumed(tmp_path, grid_rows):
    d, _ = grid_rows
    path = tmp_path / "other.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(OutputError, match="no viscobeam sweep definition"):
        ResultStore(path, d, resume=True)


def test_closed_loop_rows_use_the_manoeuvre_metrics():
    d = SweepDefinition(base=BASE, varies=(make_vary("design.kp", "4,8", "pd"),),
                        duration=0.3, dt=1e-3, controller="pd", target=0.3)
    rows = run_points(d.points(), run_batch, d.plan())
    for r in rows:
        assert r["error"] == "" and r["theta_error"] == abs(r["final_theta"] - 0.3)
        assert r["dissipated_energy"] > 0 and r["peak_current"] > 0
    assert rows[1]["peak_voltage"] > rows[0]["peak_voltage"]   # larger gain, larger voltage


def test_lqg_is_designed_on_the_nominal_model_unless_asked_otherwise():
    values = dict(base=BASE, varies=(make_vary("motor.torque_constant", "0.04,0.06"),),
                  duration=0.2, dt=1e-3, controller="lqg", target=0.3)
    nominal = run_points(SweepDefinition(**values).points(), run_batch,
                         SweepDefinition(**values).plan())
    each = SweepDefinition(**values, design_on="run")
    own = run_points(each.points(), run_batch, each.plan())
    assert nominal[0]["final_theta"] != own[0]["final_theta"]
    # a run whose model is the nominal one is the same either way
    same = dict(values, varies=(make_vary("motor.torque_constant", "0.05"),))
    a, b = (run_points(d.points(), run_batch, d.plan())[0] for d in (
        SweepDefinition(**same), SweepDefinition(**same, design_on="run")))
    assert a["final_theta"] == b["final_theta"] and a["peak_tip"] == b["peak_tip"]


def test_an_embedded_cluster_beyond_the_machine_is_refused_before_it_starts(monkeypatch):
    limit = engine.local_worker_limit()
    assert limit.workers == max(1, min(limit.by_cores, limit.by_memory))
    assert limit.by_cores == engine.WORKERS_PER_CORE * limit.cores
    assert limit.by_memory == limit.available // engine.WORKER_MEMORY
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)  # never imported
    for workers in (0, limit.workers + 1):
        with pytest.raises(engine.ExecutionError, match=f"^{workers} worker processes: "
                           f"this machine runs 1 to {limit.workers} "):
            engine.DaskExecutor.local(workers)


# -- the journal of a sweep that stopped, and a full disk (issue 22, item 5) ---------------------
def _header(d, tmp_path):
    """The journal's first line for ``d`` (a store that added nothing, not finished)."""
    store = ResultStore(tmp_path / "header.csv", d, resume=False)
    data = store.journal.read_bytes()
    store.discard()
    assert not store.journal.exists()  # discard removes a journal without rows
    return data


@pytest.mark.parametrize("cut", ["empty", "inside the first line", "after the first line"])
@pytest.mark.parametrize("resume", [False, True])
def test_a_journal_without_a_row_is_removed_and_the_sweep_starts(tmp_path, grid_rows, cut,
                                                                 resume):
    d, rows = grid_rows
    header = _header(d, tmp_path)
    path = tmp_path / "r.parquet"
    journal = path.with_name(path.name + ".part")
    journal.write_bytes({"empty": b"", "inside the first line": header[:len(header) // 2],
                         "after the first line": header}[cut])
    store = ResultStore(path, d, resume=resume)
    assert store.notes == [f"removed {journal}: a sweep journal without a finished run (its "
                           f"sweep stopped before writing one); nothing is lost"]
    assert store.done() == set() and journal.read_bytes() == header
    store.add(rows)
    assert all(_same(a, b) for a, b in zip(store.finish(), rows))
    assert not journal.exists()


def test_a_journal_cut_inside_a_row_resumes_after_its_last_complete_row(tmp_path, grid_rows):
    d, rows = grid_rows
    path = tmp_path / "r.csv"
    first = ResultStore(path, d, resume=False)
    first.add(rows[:2])
    first.add(rows[2:3])
    first.discard()                                  # killed: no finish()
    data = first.journal.read_bytes()
    first.journal.write_bytes(data[:-7])             # ... while it wrote run 2's line
    second = ResultStore(path, d, resume=True)
    assert second.done() == {0, 1}
    assert second.notes == [f"{first.journal}: left out its end, cut when its sweep stopped; "
                            f"2 finished runs taken from it"]
    assert first.journal.read_bytes() == data[:data.rindex(b"\n", 0, -1) + 1]  # cut dropped
    second.add(rows[2:4])                            # killed again
    second.discard()
    third = ResultStore(path, d, resume=True)        # the rows after the cut are read back
    assert third.done() == {0, 1, 2, 3} and third.notes == []
    third.add(rows[4:])
    assert all(_same(a, b) for a, b in zip(third.finish(), rows))


def test_a_file_that_is_not_a_journal_is_refused_and_kept(tmp_path, grid_rows):
    d, _ = grid_rows
    path = tmp_path / "r.csv"
    journal = path.with_name("r.csv.part")
    for text in (b"notes of mine", b"[1, 2]\n{\"run\": 0}\n"):
        journal.write_bytes(text)
        with pytest.raises(OutputError, match="not a viscobeam sweep journal"):
            ResultStore(path, d, resume=True)
        assert journal.read_bytes() == text


@pytest.mark.parametrize("fill, kept", [(1, None), (2, 0), (3, 2)])
def test_a_full_disk_keeps_the_complete_rows_in_the_journal(tmp_path, grid_rows, monkeypatch,
                                                            fill, kept):
    d, rows = grid_rows
    path = tmp_path / "r.parquet"
    journal = path.with_name("r.parquet.part")
    monkeypatch.setattr(output, "open", DiskFull(fill, part=40).open, raising=False)
    if kept is None:  # its first line does not fit: refused, and no journal left behind
        with pytest.raises(OutputError, match=f"cannot write {journal}: No space left"):
            ResultStore(path, d, resume=False)
        assert list(tmp_path.iterdir()) == []
        return
    store = ResultStore(path, d, resume=False)
    if fill == 3:
        store.add(rows[:2])
    with pytest.raises(OutputError, match=f"^cannot write {journal}: No space left on device$"):
        store.add(rows[2:4])
    assert store.kept_text(4) == (f"2 of 4 runs kept in {journal}" if kept else
                                  "0 of 4 runs kept")
    assert journal.exists() == bool(kept)   # a journal without rows is not left behind
    monkeypatch.undo()
    again = ResultStore(path, d, resume=True)  # no cut line: the end was dropped at once
    assert again.done() == set(range(kept)) and again.notes == []
    again.add([row for row in rows if row["run"] >= kept])
    assert all(_same(a, b) for a, b in zip(again.finish(), rows))


def test_an_output_that_cannot_be_written_keeps_the_journal(tmp_path, grid_rows, monkeypatch):
    d, rows = grid_rows
    path = tmp_path / "r.parquet"
    store = ResultStore(path, d, resume=False)
    store.add(rows)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(files.os, "fdopen", full)  # the atomic output's file
    with pytest.raises(OutputError, match=f"^cannot write {path}: No space left on device$"):
        store.finish()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.parquet.part"]  # no temporary
    assert store.kept_text(6) == f"6 of 6 runs kept in {store.journal}"
    monkeypatch.undo()
    again = ResultStore(path, d, resume=True)
    assert again.done() == set(range(len(rows)))
    assert all(_same(a, b) for a, b in zip(again.finish(), rows))


def test_a_journal_line_that_is_not_a_row_ends_what_is_taken_from_it(tmp_path, grid_rows):
    d, rows = grid_rows
    path = tmp_path / "r.csv"
    first = ResultStore(path, d, resume=False)
    first.add(rows[:2])
    first.discard()
    with first.journal.open("ab") as fh:  # JSON, but no row: [1, 2], then a real row
        fh.write(b"[1, 2]\n" + json.dumps(rows[2]).encode() + b"\n")
    again = ResultStore(path, d, resume=True)
    assert again.done() == {0, 1} and "left out its end" in again.notes[0]
    again.add(rows[2:])
    assert all(_same(a, b) for a, b in zip(again.finish(), rows))
