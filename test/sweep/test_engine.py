"""The sweep engine in this process: rows, failures, batching, result files and resume."""

import json
import math

import pytest

from viscobeam_ros import __version__
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.sim.signals import TorquePulse, VoltageSquare
from viscobeam_ros.sweep.definition import SweepDefinition, make_vary
from viscobeam_ros.sweep import engine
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
