"""Speed of the compiled core (issue 13): end to end against MuJoCo, solve_ivp and main.

Every comparison is measured in this run, each side the best of its repeats:

* ``viscobeam simulate`` end to end (in a fresh process, timed around ``cli.main.main``
  after one warm-up call, so the process start and the JIT load are excluded), this branch
  against the same command of the branch's base commit (``git archive`` of
  ``git merge-base HEAD main`` into a temporary directory, run with ``PYTHONPATH`` on it),
  the MuJoCo virtual-link chain (``bench/mujoco_peer.py``, optional: ``pip install
  mujoco``) and ``scipy.integrate.solve_ivp(Radau, rtol=1e-3)`` on ``ArmSystem.f``;
* n = 4096: set-up time and memory, real-time factor;
* ``simulate_batch`` against one ``simulate`` per arm;
* the simulator node: CPU per tick at 1 kHz with every output subscribed, the unpaced
  rate with and without a subscriber for ``publish_every`` 1, 10, 100, before (the base
  commit) and after;
* JIT compile and cached load times, node start-up to the first ``joint_states``;
* a recorded run of 1e7 steps streamed to CSV: peak memory;
* the CSV's cells: the compiled formatter against Arrow's CSV writer and Python's ``repr``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import common

#: Targets of the issue.
TARGET_MUJOCO = 20.0           # x the MuJoCo chain's RTF, n = 8, dt = 1 ms, 60 s
TARGET_RADAU = 200.0           # x solve_ivp(Radau, rtol=1e-3)
TARGET_MAIN = 10.0             # x main's end-to-end RTF at n = 64 and 256
TARGET_SETUP_4096 = 2.0        # s
TARGET_MEMORY_4096 = 100e6     # bytes
TARGET_RTF_4096 = 1.0
TARGET_BATCH = 3.0             # x faster per arm than single compiled runs
TARGET_NODE_START = 3.0        # s, process start to the first joint_states
TARGET_CSV_SHARE = 0.5         # the CSV's part of an end-to-end run with --output

PULSE = ["--torque-pulse", "0.55,2"]
#: (segments, simulated seconds of the end-to-end runs): the issue's 60 s at n = 8; the
#: larger arms shorter, the same for both trees.
END_TO_END = ((8, 60.0), (64, 20.0), (256, 10.0))
QUICK_END_TO_END = ((8, 10.0), (64, 2.0), (256, 1.0))
REPEATS = (3, 1)
BATCH_ARMS = (1000, 50)
BATCH_SECONDS = 5.0
#: Fresh processes per side of the batch comparison, alternating, each side's best.  Each
#: side starts with untouched memory and keeps its results: measured in one process, the
#: side measured second paid for the first side's gigabyte of results (page faults on
#: fresh memory cost about 10 us a page on this virtual machine), which made an earlier
#: version of this benchmark report 4.6x where the fair ratio was 2.0x.
BATCH_CALLS = 2
STREAM_STEPS = (10_000_000, 200_000)
PUBLISH_EVERY = (1, 10, 100)

#: The timing side of a subprocess: ``main(argv)`` after a warm-up call, best of repeats.
_RUNNER = r"""
import contextlib, io, json, sys, time
from viscobeam_ros.cli.main import main
argv, repeats, warm = json.loads(sys.argv[1]), int(sys.argv[2]), json.loads(sys.argv[3])
with contextlib.redirect_stdout(io.StringIO()):
    main(warm)
    times = []
    for _ in range(repeats):
        t = time.perf_counter(); status = main(argv); times.append(time.perf_counter() - t)
print(json.dumps({"times": times, "status": status}))
"""


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=common.REPO_ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()


def base_commit() -> str:
    """The issue's "today's": main just before the compiled core (``sim/kernels.py``)
    arrived -- the first parent of main's first commit with it, once main has it; before
    that, the branch's base (``git merge-base HEAD main``)."""
    arrivals = _git("rev-list", "--first-parent", "--reverse", "main", "--",
                    "viscobeam_ros/sim/kernels.py").split()
    if arrivals:
        return _git("rev-parse", f"{arrivals[0]}^1")
    return _git("merge-base", "HEAD", "main")


@contextlib.contextmanager
def base_tree(commit: str | None = None):
    """The package tree of ``commit`` (default :func:`base_commit`) in a temporary
    directory; yields it and the commit's short hash."""
    commit = commit or base_commit()
    directory = Path(tempfile.mkdtemp(prefix="viscobeam-main-"))
    try:
        archive = subprocess.run(["git", "archive", commit], cwd=common.REPO_ROOT,
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(directory)], input=archive, check=True)
        yield directory, commit[:10]
    finally:
        shutil.rmtree(directory, ignore_errors=True)


def _env(tree: Path, **extra: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), **extra)
    return env


def cli_seconds(tree: Path, argv: list[str], repeats: int) -> float:
    """Best wall time of ``viscobeam ARGV`` in a process on ``tree`` (warm), s."""
    warm = argv[:argv.index("--duration")] + ["--duration", "0.01"]
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", _RUNNER, json.dumps(argv), str(repeats),
                              json.dumps(warm)], env=_env(tree), cwd=tmp,
                             capture_output=True, text=True, timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(f"viscobeam {' '.join(argv)} failed: {out.stderr[-500:]}")
    return min(json.loads(out.stdout.splitlines()[-1])["times"])


def radau_rtf(seconds: float) -> float:
    """RTF of ``solve_ivp(Radau, rtol=1e-3)`` on the Table 1 arm's ``f`` (torque pulse,
    split at the switch), output on the 1 ms grid."""
    from scipy.integrate import solve_ivp

    from viscobeam_ros.model.parameters import ArmParameters
    from viscobeam_ros.model.system import ArmSystem
    system = ArmSystem(ArmParameters(), "torque")
    x0 = system.rest_state()
    start = time.perf_counter()
    for t0, t1, torque in ((0.0, 2.0, 0.55), (2.0, seconds, 0.0)):
        u = np.array([torque])
        grid = np.arange(round(t0 * 1000), round(t1 * 1000) + 1) * 1e-3
        sol = solve_ivp(lambda t, x: system.f(t, x, u), (t0, t1), x0, method="Radau",
                        rtol=1e-3, t_eval=grid)
        x0 = sol.y[:, -1]
    return seconds / (time.perf_counter() - start)


def mujoco_rtf(quick: bool) -> tuple[float, float, str]:
    """The MuJoCo chain's RTF at its stable step (implicitfast, per-step loop), the step,
    and the version; NaN without mujoco."""
    import mujoco_peer as peer
    if not peer.MUJOCO_AVAILABLE:
        return math.nan, math.nan, "not installed"
    import mujoco
    dt = peer.aligned_step(peer.stable_step(8, "implicitfast"))
    model = peer.build_model(8, integrator="implicitfast")
    rtf = peer.real_time_factor(model, dt, duration=10.0 if quick else 60.0,
                                repeats=REPEATS[quick])
    return rtf, dt, mujoco.__version__


_LARGE = r"""
import json, sys, time, tracemalloc
import numpy as np
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import TorquePulse
from viscobeam_ros.sim.simulator import Simulator, simulate
n, seconds = int(sys.argv[1]), float(sys.argv[2])
params = ArmParameters().with_values({"beam.segments": n})
simulate(ArmSystem(ArmParameters().with_values({"beam.segments": 8}), "torque"),
         TorquePulse(0.55, 2.0), 0.01, 1e-3)                 # loads the JIT cache
tracemalloc.start()
start = time.perf_counter()
sim = Simulator(ArmSystem(params, "torque"), 1e-3, track_energy=True)
setup = time.perf_counter() - start
peak = tracemalloc.get_traced_memory()[1]
tracemalloc.stop()
start = time.perf_counter()
simulate(ArmSystem(params, "torque"), TorquePulse(0.55, 2.0), seconds, 1e-3)
wall = time.perf_counter() - start
print(json.dumps({"setup": setup, "peak": peak, "rtf": seconds / wall}))
"""


def large_arm(tree: Path, n: int, seconds: float) -> dict:
    out = subprocess.run([sys.executable, "-c", _LARGE, str(n), str(seconds)],
                         env=_env(tree), capture_output=True, text=True, timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-500:])
    return json.loads(out.stdout.splitlines()[-1])


#: One side of the batch comparison in a fresh process: ``simulate_batch`` of every arm, or
#: one ``simulate`` per arm (a system built once per parameter set, as a user's loop would),
#: after one short warm-up run of each (the JIT load); the results are kept, as a study
#: keeps them.  Prints the wall time and a digest of every arm's recorded rows.
_BATCH = r"""
import hashlib, json, sys, time
import numpy as np
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import TorquePulse
from viscobeam_ros.sim.batch import simulate_batch
from viscobeam_ros.sim.simulator import simulate
side, case, arms, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
rng = np.random.default_rng(13)
base = ArmParameters()
if case == "inputs":
    params = [base] * arms
    signals = [TorquePulse(float(a), 2.0) for a in rng.uniform(0.1, 1, arms)]
else:
    params = [base.with_values({"beam.viscosity": float(v)})
              for v in rng.uniform(20.0, 50.0, arms)]
    signals = [TorquePulse(0.55, 2.0)] * arms
warm = TorquePulse(0.55, 2.0)
simulate_batch([base] * 2, warm, 0.01, 1e-3)
simulate_batch(params[:2], warm, 0.01, 1e-3)
simulate(ArmSystem(base, "torque"), warm, 0.01, 1e-3)
start = time.perf_counter()
if side == "batch":
    results = simulate_batch(params, signals, seconds, 1e-3)
else:
    systems, results = {}, []
    for p, s in zip(params, signals):
        if p not in systems:
            systems[p] = ArmSystem(p, s.drive)
        results.append(simulate(systems[p], s, seconds, 1e-3))
wall = time.perf_counter() - start
digests = [hashlib.sha1(np.ascontiguousarray(r.data).tobytes()).hexdigest() for r in results]
print(json.dumps({"wall": wall, "digests": digests}))
"""
#: The batch cases: name -> the case argument of :data:`_BATCH`.
BATCH_CASES = {"one parameter set, random pulse amplitudes (Monte Carlo over the input)":
               "inputs",
               "random eta (a parameter sweep: one set-up per arm)": "eta"}


def _batch_side(side: str, case: str, arms: int) -> dict:
    out = subprocess.run([sys.executable, "-c", _BATCH, side, case, str(arms),
                          str(BATCH_SECONDS)], env=_env(common.REPO_ROOT),
                         capture_output=True, text=True, timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(f"batch {side} {case} failed: {out.stderr[-500:]}")
    return json.loads(out.stdout.splitlines()[-1])


def batch(arms: int) -> dict:
    """``simulate_batch`` against a loop of ``simulate``, each side in a fresh process that
    keeps its results, alternately :data:`BATCH_CALLS` times, each side's best: per case,
    (batch s per arm, single s per arm, bitwise equal)."""
    rows = {}
    for name, case in BATCH_CASES.items():
        times: dict[str, list[float]] = {"batch": [], "single": []}
        digests = {}
        for _ in range(BATCH_CALLS):
            for side in times:
                run = _batch_side(side, case, arms)
                times[side].append(run["wall"] / arms)
                digests[side] = run["digests"]
        rows[name] = (min(times["batch"]), min(times["single"]),
                      digests["batch"] == digests["single"])
    return rows


#: ``viscobeam ARGV`` in a child that reports its own peak resident memory: the kernel's
#: ``VmHWM`` of the process after its exec (``ru_maxrss`` would carry the high-water mark
#: of the parent it was spawned from -- this benchmark's process, gigabytes after the
#: batch runs).
_PEAK = r"""
import json, sys
from viscobeam_ros.cli.main import main
status = main(json.loads(sys.argv[1]))
with open("/proc/self/status") as f:
    peak = [int(line.split()[1]) * 1024 for line in f if line.startswith("VmHWM")][0]
print(json.dumps({"status": status, "peak": peak}))
"""


def stream_memory(steps: int) -> tuple[float, float, float]:
    """Peak RSS (bytes) and wall time of ``viscobeam simulate`` of ``steps`` steps with
    ``--output`` in a child process, and the CSV's size."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.csv"
        argv = ["simulate", *PULSE, "--duration", f"{steps * 1e-3:g}", "--output", str(out)]
        start = time.perf_counter()
        run = subprocess.run([sys.executable, "-c", _PEAK, json.dumps(argv)],
                             env=_env(common.REPO_ROOT), capture_output=True, text=True,
                             check=True, timeout=7200)
        wall = time.perf_counter() - start
        size = out.stat().st_size
    return json.loads(run.stdout.splitlines()[-1])["peak"], wall, size


_JIT = r"""
import json, sys, time
start = time.perf_counter()
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import TorquePulse
from viscobeam_ros.sim.simulator import Simulator, simulate
imported = time.perf_counter()
system = ArmSystem(ArmParameters(), "torque")
times = {"import": imported - start}
for first in sys.argv[1].split(","):
    begin = time.perf_counter()
    if first == "step":                 # the node's kernel (Simulator.warm_up)
        Simulator(system, 1e-3).step([0.1])
    else:                               # the recorded loop (viscobeam simulate)
        simulate(system, TorquePulse(0.55, 2.0), 0.01, 1e-3)
    times[first] = time.perf_counter() - begin
print(json.dumps(times))
"""


def jit_times() -> dict:
    """First-call times of the single step (the node's kernel) and then the recorded loop,
    with an empty cache (compiling) and with the cache of the first process (loading); and
    the recorded loop alone with an empty cache (a first ``viscobeam simulate``)."""
    result = {}
    for label, order in (("cold", "step,run"), ("warm", "step,run"), ("cold, run alone", "run")):
        if label != "warm":
            cache = tempfile.mkdtemp(prefix="viscobeam-numba-")
        out = subprocess.run([sys.executable, "-c", _JIT, order],
                             env=_env(common.REPO_ROOT, NUMBA_CACHE_DIR=cache),
                             capture_output=True, text=True, check=True, timeout=1800)
        result[label] = json.loads(out.stdout.splitlines()[-1])
        if label != "cold":
            shutil.rmtree(cache, ignore_errors=True)
    return result


def _node_env(tree: Path, domain: int, **extra: str) -> dict:
    return _env(tree, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
                **extra)


def node_startup(domain: int) -> dict:
    """Process start to the first joint_states of a stepped tick (stamp > 0 with
    ``publish_clock``; the node publishes its start state before it steps), cache cold and
    warm, s."""
    import bench_node as bn
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    result = {}
    with tempfile.TemporaryDirectory() as cache:
        for label in ("cold", "warm"):
            env = _node_env(common.REPO_ROOT, domain, NUMBA_CACHE_DIR=cache)
            with bn._probe(domain, ("joint_states",)) as probe:
                start = time.monotonic()
                with bn._simulator(env, rate_hz=1000, publish_clock=True,
                                   **{"beam.segments": 8}):
                    ok = probe.spin_until(lambda: any(probe.stamps), 120.0)
                    result[label] = time.monotonic() - start if ok else math.nan
    return result


def node_rates(tree: Path, domain: int, quick: bool, publish_every: bool) -> dict:
    """CPU per tick at 1 kHz (every output subscribed) and unpaced RTFs."""
    import bench_node as bn
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    env = _node_env(tree, domain)
    base = {"rate_hz": 1000, "beam.segments": 8, "command_timeout": 0.0}
    result = {}
    with bn._simulator(env, marker_rate_hz=30.0, **base) as proc:
        with bn._probe(domain, bn.ALL_OUTPUTS) as probe:
            paced = bn._paced(probe, proc, 5.0 if quick else 20.0)
    result["cpu_per_tick"] = paced["cpu"] / paced["tick_rate"]
    seconds = 3.0 if quick else 8.0
    for k in (PUBLISH_EVERY if publish_every else (1,)):
        extra = {"publish_every": k} if publish_every else {}
        for name, outputs in (("no subscriber", ()),
                              ("joint_states subscribed", ("joint_states",))):
            with bn._probe(domain, outputs) as probe, \
                    bn._simulator(env, real_time_factor=0.0, **base, **extra):
                result[(k, name)] = bn._unpaced(probe, seconds)["rtf_node"]
    return result


def csv_formatting(quick: bool) -> dict[str, float]:
    """Nanoseconds per cell of the n = 8 run's table (60 s: 60,001 rows of 15 columns) as
    CSV text: ``io.tables`` (the compiled formatter), Arrow's CSV writer (what the tables
    used before) and Python's ``repr``; best of 3 each, in this process."""
    import io

    import pyarrow as pa
    import pyarrow.csv as pa_csv

    from viscobeam_ros.io.tables import _NumericRows
    from viscobeam_ros.model.parameters import ArmParameters
    from viscobeam_ros.model.system import ArmSystem
    from viscobeam_ros.sim.signals import TorquePulse
    from viscobeam_ros.sim.simulator import simulate_stream
    run = simulate_stream(ArmSystem(ArmParameters(), "torque"), TorquePulse(0.55, 2.0),
                          10.0 if quick else 60.0, 1e-3, chunk_rows=10 ** 6)
    columns = [np.array(v) for v in next(run.chunks()).values()]
    cells = columns[0].size * len(columns)
    options = pa_csv.WriteOptions(include_header=False, quoting_style="none")
    formatter = _NumericRows()
    sides = {
        "compiled (io.float_text)": lambda: formatter.text(columns),
        "Arrow CSV writer": lambda: pa_csv.write_csv(
            pa.table({str(k): pa.array(c) for k, c in enumerate(columns)}), io.BytesIO(),
            options),
        "Python repr": lambda: "\n".join(",".join(map(repr, row))
                                         for row in np.column_stack(columns).tolist())}
    result = {}
    for name, call in sides.items():
        call()
        best = math.inf
        for _ in range(3):
            start = time.perf_counter()
            call()
            best = min(best, time.perf_counter() - start)
        result[name] = best / cells * 1e9
    return result


def structure(quick: bool) -> list[tuple]:
    """Compiled step (no recording) per integrator at n <= 64: us per step."""
    from viscobeam_ros.model.parameters import ArmParameters
    from viscobeam_ros.model.system import ArmSystem
    from viscobeam_ros.sim import kernels
    from viscobeam_ros.sim.signals import sample_inputs, TorquePulse
    from viscobeam_ros.sim.simulator import Simulator
    rows = []
    steps = 5000 if quick else 30000
    inputs = sample_inputs(TorquePulse(0.55, 2.0), np.arange(steps + 1) * 1e-3, 1e-3)
    for n in (8, 16, 32, 64):
        system = ArmSystem(ArmParameters().with_values({"beam.segments": n}), "torque")
        cells = [n]
        for integrator, solver in (("exponential", "dense"), ("midpoint", "dense"),
                                   ("midpoint", "banded")):
            sim = Simulator(system, 1e-3, integrator, track_energy=True)
            if sim.stepper.solver != solver:
                sim.stepper = type(sim.stepper)(system, 1e-3, solver=solver)
                sim.stepper.enable_energy_ledger()
            c = sim.stepper.program
            best = math.inf
            for _ in range(3):
                x = system.rest_state()
                data = np.empty((steps + 1, 11))
                start = time.perf_counter()
                kernels.run(c.ints, c.floats, c.mem, c.counts, x, inputs, steps, 0, data,
                            np.empty((0, x.size)), c.buf, *c.flags)
                best = min(best, time.perf_counter() - start)
            cells.append(f"{best / steps * 1e6:.2f}")
        rows.append(tuple(cells))
    return rows


def run(quick: bool = False) -> str:
    q = int(quick)
    load = [os.getloadavg()[0]]
    lines = ["## Speed of the compiled core (`bench/bench_speed.py`)", ""]
    domain = 201 + os.getpid() % 31
    with base_tree() as (main_tree, commit):
        e2e, argvs = {}, {}
        for n, seconds in (QUICK_END_TO_END if quick else END_TO_END):
            argv = argvs[n] = ["simulate", *PULSE, "--duration", f"{seconds:g}",
                               "--set", f"beam.segments={n}"]
            e2e[n] = {tree: seconds / cli_seconds(path, argv, REPEATS[q])
                      for tree, path in (("branch", common.REPO_ROOT), ("main", main_tree))}
            with tempfile.TemporaryDirectory() as tmp:
                csv = argv + ["--output", str(Path(tmp) / "run.csv")]
                e2e[n]["branch csv"] = seconds / cli_seconds(common.REPO_ROOT, csv, REPEATS[q])
        n8_seconds = (QUICK_END_TO_END if quick else END_TO_END)[0][1]
        radau = radau_rtf(min(n8_seconds, 10.0 if quick else 60.0))
        # MuJoCo and the branch's n = 8 run alternate twice, each side's best counted: the
        # load of a shared machine changes over the minutes between the two
        mj, mj_dt, mj_version = mujoco_rtf(quick)
        e2e[8]["branch"] = max(e2e[8]["branch"], n8_seconds / cli_seconds(
            common.REPO_ROOT, argvs[8], REPEATS[q]))
        mj = max(mj, mujoco_rtf(quick)[0])
        large = large_arm(common.REPO_ROOT, 4096, 0.5 if quick else 2.0)
        nodes = {"main": node_rates(main_tree, domain, quick, False),
                 "branch": node_rates(common.REPO_ROOT, domain, quick, True)}
    startup = node_startup(domain)
    batches = batch(BATCH_ARMS[q])
    jit = jit_times()
    structures = structure(quick)
    peak, stream_wall, stream_size = stream_memory(STREAM_STEPS[q])
    formatting = csv_formatting(quick)
    load.append(os.getloadavg()[0])

    def verdict(ok: bool) -> str:
        return "**met**" if ok else "**missed**"

    def csv_share(rates: dict) -> float:
        return 1.0 - rates["branch csv"] / rates["branch"]

    rtf8 = e2e[8]["branch"]
    lines += [
        f"Base commit for \"today's\": `{commit}` (main just before the compiled core "
        "arrived: `bench_speed.base_commit`), its tree "
        "unpacked by `git archive` and run with `PYTHONPATH` on it, in the same venv. "
        "End to end = `cli.main.main(argv)` of `viscobeam simulate --torque-pulse 0.55,2` "
        "in a fresh process after one 10 ms warm-up call (the process start and the JIT "
        f"load excluded), best of {REPEATS[q]}; dt = 1 ms, Table 1 arm (drive torque, the "
        f"integrator `auto`); the n = 8 run and the MuJoCo chain twice each, alternately, "
        f"each side's best. Load average {load[0]:.2f} -> {load[1]:.2f} on "
        f"{os.cpu_count()} shared cores: best-of numbers, ratios within this run.", "",
        common.table(("n", "simulated s", "RTF branch", "RTF branch, with CSV", "CSV share",
                      "RTF main", "branch / main"),
                     [(n, f"{s:g}", f"{e2e[n]['branch']:.0f}", f"{e2e[n]['branch csv']:.0f}",
                       f"{csv_share(e2e[n]):.0%}", f"{e2e[n]['main']:.1f}",
                       f"{e2e[n]['branch'] / e2e[n]['main']:.1f}x")
                      for n, s in (QUICK_END_TO_END if quick else END_TO_END)]), "",
        "*CSV share*: the part of the run with `--output` that writing the CSV adds, "
        "1 - (RTF with CSV) / (RTF without); the issue's \"dominated by the loop, not by "
        f"writing the CSV\" is a share below {TARGET_CSV_SHARE:.0%}: " + ", ".join(
            f"n = {n} {verdict(csv_share(e2e[n]) < TARGET_CSV_SHARE)}"
            for n, _ in (QUICK_END_TO_END if quick else END_TO_END)) + ". The cells of the "
        "n = 8 run's table (15 columns), ns per cell, best of 3 in one process: " + ", ".join(
            f"{name} {ns:.0f}" for name, ns in formatting.items()) + ".", "",
        common.table(("baseline (n = 8)", "RTF", "branch / baseline", "target", "verdict"), [
            (f"MuJoCo {mj_version} chain, implicitfast at its stable step "
             f"{mj_dt:.4g} s, per-step loop", f"{mj:.1f}",
             f"{rtf8 / mj:.1f}x" if mj == mj else "n/a", f">= {TARGET_MUJOCO:g}x",
             verdict(rtf8 / mj >= TARGET_MUJOCO) if mj == mj else "not measured"),
            ("solve_ivp(Radau, rtol=1e-3) on ArmSystem.f, 1 ms output", f"{radau:.2f}",
             f"{rtf8 / radau:.0f}x", f">= {TARGET_RADAU:g}x",
             verdict(rtf8 / radau >= TARGET_RADAU)),
            ("main, n = 64", f"{e2e[64]['main']:.1f}",
             f"{e2e[64]['branch'] / e2e[64]['main']:.1f}x", f">= {TARGET_MAIN:g}x",
             verdict(e2e[64]['branch'] / e2e[64]['main'] >= TARGET_MAIN)),
            ("main, n = 256", f"{e2e[256]['main']:.1f}",
             f"{e2e[256]['branch'] / e2e[256]['main']:.1f}x", f">= {TARGET_MAIN:g}x",
             verdict(e2e[256]['branch'] / e2e[256]['main'] >= TARGET_MAIN))]), "",
        f"n = 4096 (a fresh process, JIT loaded): set-up (`Simulator`) {large['setup']:.3f} s "
        f"(target <= {TARGET_SETUP_4096:g} s: {verdict(large['setup'] <= TARGET_SETUP_4096)}),"
        f" peak traced memory {large['peak'] / 1e6:.1f} MB (target < 100 MB: "
        f"{verdict(large['peak'] < TARGET_MEMORY_4096)}), RTF {large['rtf']:.2f} at dt = "
        f"1 ms (target >= 1: {verdict(large['rtf'] >= TARGET_RTF_4096)}).", ""]
    lines += ["Batched (`simulate_batch`, n = 8, 5 s each, "
              f"{BATCH_ARMS[q]} arms) against one `simulate` per arm (a system built once "
              "per parameter set), per arm; each side in a fresh process that keeps its "
              f"results, {BATCH_CALLS} times alternately, each side's best; *bitwise equal*: "
              "every arm's recorded rows have the same SHA-1 on both sides. The target is "
              "the issue's (1,000 arms in one call); the sweep row is reported beside it:",
              "",
              common.table(("arms", "batch, ms/arm", "single, ms/arm", "ratio",
                            "bitwise equal", f"target >= {TARGET_BATCH:g}x"),
                           [(name, f"{b * 1e3:.2f}", f"{s * 1e3:.2f}", f"{s / b:.2f}x",
                             str(same), verdict(s / b >= TARGET_BATCH) if case == "inputs"
                             else "reported")
                            for (name, (b, s, same)), case in zip(batches.items(),
                                                                  BATCH_CASES.values())]),
              ""]
    node_rows = [("CPU per tick at 1 kHz, every output subscribed",
                  f"{nodes['main']['cpu_per_tick'] * 1e6:.0f} us",
                  f"{nodes['branch']['cpu_per_tick'] * 1e6:.0f} us")]
    for name in ("no subscriber", "joint_states subscribed"):
        node_rows.append((f"unpaced RTF, {name}, publish_every 1",
                          f"{nodes['main'][(1, name)]:.0f}",
                          f"{nodes['branch'][(1, name)]:.0f}"))
        for k in PUBLISH_EVERY[1:]:
            node_rows.append((f"unpaced RTF, {name}, publish_every {k}", "n/a",
                              f"{nodes['branch'][(k, name)]:.0f}"))
    lines += ["Simulator node (n = 8; CPU from /proc over the run, unpaced RTF from the "
              "node's diagnostics):", "",
              common.table(("", "main (before)", "branch (after)"), node_rows, align="lrr"),
              "",
              f"Node start-up, process start to the first joint_states: cache cold "
              f"{startup['cold']:.2f} s, warm {startup['warm']:.2f} s (target <= "
              f"{TARGET_NODE_START:g} s: warm {verdict(startup['warm'] <= TARGET_NODE_START)}"
              f", cold {verdict(startup['cold'] <= TARGET_NODE_START)}).", "",
              "JIT (numba `cache=True`; an empty `NUMBA_CACHE_DIR`, then the same cache in a "
              "second process): " + "; ".join(
                  f"{label}: import {t['import']:.2f} s"
                  + (f", first single step {t['step']:.2f} s" if "step" in t else "")
                  + (f", then first recorded run {t['run']:.2f} s" if "step" in t else
                     f", first recorded run {t['run']:.2f} s")
                  for label, t in jit.items()) + ".",
              "",
              "Compiled step at n <= 64 (recorded loop, us per step; torque drive):", "",
              common.table(("n", "exponential (dense)", "midpoint (dense)",
                            "midpoint (banded)"), structures), "",
              f"Streamed CSV: {STREAM_STEPS[q]:.0e} steps with `--output` in "
              f"{stream_wall:.1f} s, peak RSS {peak / 1e6:.0f} MB for a "
              f"{stream_size / 1e9:.2f} GB file.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run("--quick" in sys.argv))
