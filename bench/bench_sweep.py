"""Throughput of ``viscobeam sweep``: runs per second for 1 and 2 Dask workers and tasks of 1,
10 and 100 runs, the per-run and per-task costs, and what a cluster of k workers would give.

``python bench/bench_sweep.py [--quick]`` prints the Markdown section; :func:`run` returns it
(``bench/run_all.py`` protocol, see ``bench/common.py``).
"""

from __future__ import annotations

import sys

import common
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.sim.signals import TorquePulse
from viscobeam_ros.sweep.definition import SweepDefinition, make_vary
from viscobeam_ros.sweep.engine import DaskExecutor, InProcess, run_points
from viscobeam_ros.sweep.runner import run_batch

#: Simulated seconds of each run (the Table 1 arm, n = 8, torque pulse, 1 ms steps).
RUN_DURATION = 1.0
#: Runs per measurement (full / quick).
RUNS = {False: 200, True: 40}
#: Empty tasks timed to measure the scheduler's cost per task (full / quick).
EMPTY_TASKS = {False: 400, True: 100}
#: Worker counts and batch sizes measured.
WORKERS = (1, 2)
BATCHES = (1, 10, 100)
#: Cluster sizes of the extrapolation.
CLUSTER_SIZES = (1, 2, 8, 32, 128, 512)


def _definition(runs: int) -> SweepDefinition:
    return SweepDefinition(base=ArmParameters().to_flat(),
                           varies=(make_vary("beam.viscosity", f"0:200:{runs}"),),
                           duration=RUN_DURATION, dt=1e-3, signal=TorquePulse(0.55, 2.0))


def _empty_task_cost(executor: DaskExecutor, tasks: int, plan) -> float:
    """Wall seconds per empty task (submit, schedule, run nothing, return) at full load."""
    client = executor.client
    start = common.clock()
    futures = [client.submit(run_batch, [], plan, pure=False) for _ in range(tasks)]
    client.gather(futures)
    return (common.clock() - start) / tasks


def run(quick: bool) -> str:
    n = RUNS[quick]
    definition = _definition(n)
    points, plan = definition.points(), definition.plan()
    run_points(points[:5], run_batch, plan)                        # warm-up (imports, caches)
    serial, _ = common.timed(lambda: run_points(points, run_batch, plan, InProcess()))
    results, startup, empty = {}, {}, {}
    for workers in WORKERS:
        wall, executor = common.timed(lambda: DaskExecutor.local(workers))
        startup[workers] = wall
        try:
            run_points(points[:2 * workers], run_batch, plan, executor)   # workers warm
            empty[workers] = _empty_task_cost(executor, EMPTY_TASKS[quick], plan)
            for batch in BATCHES:
                wall, _ = common.timed(lambda: run_points(points, run_batch, plan, executor,
                                                          batch))
                results[workers, batch] = n / wall
        finally:
            executor.close()
    # cost of one run in a worker: 1 worker, the largest tasks (the least overhead per run)
    per_run = 1.0 / results[1, max(BATCHES)]
    rows = [(w, b, f"**{common.fmt(results[w, b])}**",
             common.fmt(results[w, b] * serial / n),
             common.fmt(results[w, b] / results[1, b]) if w > 1 else "1")
            for w in WORKERS for b in BATCHES]
    overhead = empty[1]
    cap = 1.0 / empty[max(WORKERS)]
    predicted = []
    for k in CLUSTER_SIZES:
        cells = [k]
        for batch in (10, 100):
            per_worker = batch / (batch * per_run + overhead)      # runs/s of one worker
            cells.append(common.fmt(min(k * per_worker, batch * cap)))
        cells.append(common.fmt(k / per_run))
        predicted.append(cells)
    lines = [
        "## Sweep throughput on Dask (`bench/bench_sweep.py`)", "",
        f"How measured: {n} runs of `viscobeam sweep`'s default task (`run_batch`): the "
        f"Table 1 arm (n = 8, torque drive, 0.55 N m pulse), {RUN_DURATION:g} s at 1 ms "
        "with the default integrator, beam.viscosity over 0..200 Pa s, metrics as in the "
        "result file.  In-process baseline: the same runs one after another in this process "
        f"({common.fmt(serial)} s, {common.fmt(1e3 * serial / n)} ms per run; this process "
        "uses the default BLAS threads, the Dask workers one thread each, so on a busy "
        "machine a worker can be faster than this process).  Per-run cost in a worker: 1 "
        f"worker, tasks of {max(BATCHES)} runs: **{common.fmt(1e3 * per_run)} ms per run**.  "
        "Dask: an embedded `LocalCluster` (processes, 1 thread each, loopback) started once "
        "per worker count (startup "
        + ", ".join(f"{w} worker(s): {common.fmt(startup[w])} s" for w in WORKERS)
        + ", not in the rates), warmed with a few runs, then one sweep per batch size; "
        "runs/s = runs / wall time of `run_points`.  The machine has 2 cores and was shared "
        "with other work during the run: compare the ratios, not the absolute rates.", "",
        common.table(("workers", "runs per task", "runs/s", "x in-process",
                      "x 1 worker"), rows),
        "", f"Scheduler cost per task: {EMPTY_TASKS[quick]} empty tasks (`run_batch` of no "
        "run) submitted at once and gathered: "
        + ", ".join(f"{common.fmt(1e3 * empty[w])} ms per task with {w} worker(s)"
                    for w in WORKERS)
        + f", i.e. the scheduler turns over at most about {common.fmt(cap)} tasks/s here.",
        "",
        "What a cluster of k workers would give (extrapolated, not measured): each worker "
        f"makes B / (B x {common.fmt(1e3 * per_run)} ms + {common.fmt(1e3 * overhead)} ms) "
        "runs/s (the measured per-run cost and per-task overhead, B runs per task), and the "
        f"scheduler caps the total at B x {common.fmt(cap)} tasks/s (its measured turnover; "
        "a dedicated scheduler machine does better, a remote one adds network latency to "
        "the per-task cost).", "",
        common.table(("k workers", "runs/s, B = 10", "runs/s, B = 100",
                      "ideal k / per-run cost"), predicted),
        "", "No target is set for this section; the default `--batch 10` comes from it: at "
        "B = 10 the per-task overhead is a small fraction of a task's work.",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(run("--quick" in sys.argv))
