"""The compiled core behind its typed interface (issue 23): first compile and cost per step,
this branch against its base.

The base is main before issue 23 changed the step (:data:`BASE`; ``--base`` names
another), its package tree unpacked by ``git archive`` and
run with ``PYTHONPATH`` on it in the same venv (as ``bench_startup.py``); the two trees
alternate, each measurement in a fresh process, CPU seconds (the machine is shared: CPU is
steadier than wall time, and both are kept):

* *first compile*: an empty ``NUMBA_CACHE_DIR``, the kernels of one ``Simulator.step`` and
  one recorded run, for the exponential step (n = 8, tabulated) and the midpoint step
  (n = 80, banded), motor drive;
* *per step*: with that cache warm, ``Simulator.step`` (one compiled ``advance`` a call,
  the node's tick) and ``simulate`` (the recorded loop) of 20 s at 1 ms, median of five in
  the process.

* *instructions of the first compile*: callgrind's count of a process on an empty cache
  minus that of the same process on the cache it filled;
* *instructions per step*: the same two loops counted by valgrind's callgrind (a count of
  executed instructions, which does not depend on the machine's load: the number two runs
  of the same code agree on), per step as the difference of a long and a short run over
  their difference in steps (the start-up cancels).  valgrind decodes no AVX-512, so both
  trees compile for ``NUMBA_CPU_NAME=generic`` there; skipped without valgrind.

The verdict: the branch within 5 % of its base (the issue's bound) on the median of the
processes; the ranges beside show how far one tree's processes spread.  Docs:
docs/benchmarks.md; the core: docs/model.md, "Compiled core".
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import common
from bench_startup import trees

#: main before issue 23 changed the step (the base of its typed step program and Stepper
#: protocol: every change of sim/ for the issue came after it).
BASE = "0ed3483b41"
#: Processes per tree for the first compile and for the cost per step (full, quick): one
#: tree's first compile varies by +-25 % between processes on this shared machine (the
#: same code measured 12.9 to 18.7 CPU s), hence more of them.
COMPILE_REPEATS = (7, 1)
REPEATS = (3, 1)
#: The bound of the issue: the branch at most 5 % above its base.
TOLERANCE = 1.05
#: Steps per timed repeat of the per-step measurement (full, quick).
STEPS = (20000, 2000)

#: The measuring side, in a process on one tree: ``compile`` or ``step STEPS``.
_PROBE = r"""
import json, statistics, sys, time
import numpy as np
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import VoltageSquare
from viscobeam_ros.sim.simulator import Simulator, simulate

def case(integrator, n):
    system = ArmSystem(ArmParameters().with_values({"beam.segments": n}), "motor")
    return system, Simulator(system, 1e-3, integrator, track_energy=True)

def first_runs(system, sim, integrator):
    sim.warm_up()
    simulate(system, VoltageSquare(4.0, 0.1), 0.01, 1e-3, integrator)

out = {}
for integrator, n in (("exponential", 8), ("midpoint", 80)):
    system, sim = case(integrator, n)
    if sys.argv[1] == "compile":
        cpu = time.process_time()
        first_runs(system, sim, integrator)
        out[integrator] = time.process_time() - cpu
        out["total"] = out.get("total", 0.0) + out[integrator]
        continue
    first_runs(system, sim, integrator)
    steps, stepped, recorded = int(sys.argv[2]), [], []
    u = np.array([4.0, 0.0])
    for _ in range(5):
        sim.reset()
        cpu = time.process_time()
        for _ in range(steps):
            sim.step(u)
        stepped.append((time.process_time() - cpu) / steps * 1e6)
        cpu = time.process_time()
        simulate(system, VoltageSquare(4.0, 0.1), steps * 1e-3, 1e-3, integrator)
        recorded.append((time.process_time() - cpu) / steps * 1e6)
    out[integrator] = [statistics.median(stepped), statistics.median(recorded)]
print(json.dumps(out))
"""

#: Steps of the short and the long counted run (full, quick): the long one adds 20,000
#: steps, some 2e8 instructions at n = 8, against a start-up of 3.3e9 that two runs count
#: alike to about 1e6 (one BLAS thread: idle threads would spin and count), 0.5 % of it.
COUNTED_STEPS = ((1000, 21000), (200, 5200))

#: The counted side, in a process under callgrind: ``INTEGRATOR N step|run STEPS``.
_COUNT_PROBE = r"""
import sys
import numpy as np
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import VoltageSquare
from viscobeam_ros.sim.simulator import Simulator, simulate

integrator, n, kind, steps = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
system = ArmSystem(ArmParameters().with_values({"beam.segments": n}), "motor")
sim = Simulator(system, 1e-3, integrator, track_energy=True)
sim.warm_up()
simulate(system, VoltageSquare(4.0, 0.1), 0.01, 1e-3, integrator)
if kind == "step":
    u = np.array([4.0, 0.0])
    for _ in range(steps):
        sim.step(u)
else:
    simulate(system, VoltageSquare(4.0, 0.1), steps * 1e-3, 1e-3, integrator)
"""

#: Rows of the instruction counts: (label, integrator, n, loop).
COUNTED = (("instructions per `Simulator.step`, exponential n = 8", "exponential", 8, "step"),
           ("instructions per recorded step, exponential n = 8", "exponential", 8, "run"),
           ("instructions per `Simulator.step`, midpoint n = 80", "midpoint", 80, "step"),
           ("instructions per recorded step, midpoint n = 80", "midpoint", 80, "run"))

#: Rows of the compile counts: (label, integrator, n): a cold-cache process's instructions
#: minus a warm-cache one's of the same short run (the compile; the rest cancels).
COMPILED = (("instructions of the first compile, exponential n = 8", "exponential", 8),
            ("instructions of the first compile, midpoint n = 80", "midpoint", 80))

#: Rows of the report: (label, measurement, case, index in the probe's value or None, unit).
#: (The exponential case compiles first, with it the kernels both cases share; the total
#: of a process is the comparison that does not depend on that order.)
ROWS = (("first compile, exponential n = 8", "compile", "exponential", None, "s"),
        ("first compile, midpoint n = 80", "compile", "midpoint", None, "s"),
        ("first compile, both (total)", "compile", "total", None, "s"),
        ("`Simulator.step`, exponential n = 8", "step", "exponential", 0, "us"),
        ("recorded run, exponential n = 8", "step", "exponential", 1, "us"),
        ("`Simulator.step`, midpoint n = 80", "step", "midpoint", 0, "us"),
        ("recorded run, midpoint n = 80", "step", "midpoint", 1, "us"))


def probe(tree: Path, cache: Path, args: list[str]) -> dict:
    """The probe's numbers in a fresh process on ``tree`` with numba's cache ``cache``."""
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(cache))
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", _PROBE, *args], env=env, cwd=tmp,
                             capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        raise RuntimeError(f"probe {' '.join(args)} failed: {out.stderr.strip()[-400:]}")
    return json.loads(out.stdout)


def _rounds(paths: dict[str, Path], repeats: int):
    """``repeats`` rounds of ``(round, side, tree)``, the sides' order reversed every other
    round (neither always runs first)."""
    sides = list(paths.items())
    for k in range(repeats):
        for side, tree in (sides if k % 2 == 0 else sides[::-1]):
            yield k, side, tree


def measure(paths: dict[str, Path], compile_repeats: int, repeats: int, steps: int) -> dict:
    """``{side: {"compile": [probe], "step": [probe]}}``, the sides alternating."""
    results: dict[str, dict[str, list]] = {side: {"compile": [], "step": []} for side in paths}
    with tempfile.TemporaryDirectory() as caches:
        warm = {side: Path(caches, f"{side}-warm") for side in paths}
        for k, side, tree in _rounds(paths, compile_repeats):
            cold = Path(caches, f"{side}-{k}")
            results[side]["compile"].append(probe(tree, cold, ["compile"]))
            if k == 0:
                cold.rename(warm[side])
        for _, side, tree in _rounds(paths, repeats):
            results[side]["step"].append(probe(tree, warm[side], ["step", str(steps)]))
    return results


def instructions(tree: Path, cache: Path, args: list[str]) -> int:
    """Instructions callgrind counts in a process of ``_COUNT_PROBE ARGS`` on ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(cache),
               NUMBA_CPU_NAME="generic", PYTHONHASHSEED="0", OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(["valgrind", "--tool=callgrind", "--trace-children=yes",
                              f"--callgrind-out-file={tmp}/callgrind.%p", sys.executable,
                              "-c", _COUNT_PROBE, *args], env=env, cwd=tmp,
                             capture_output=True, text=True, timeout=3600)
    counts = re.findall(r"Collected : (\d+)", out.stderr)
    if out.returncode != 0 or not counts:
        raise RuntimeError(f"callgrind {' '.join(args)} failed: {out.stderr.strip()[-400:]}")
    return sum(int(c) for c in counts)


def count(paths: dict[str, Path], steps: tuple[int, int]) -> dict[str, list[float]] | None:
    """``{side: [instructions per step, one per COUNTED row, then the instructions of a
    first compile, one per COMPILED row]}``, or ``None`` without valgrind.  Each tree fills
    its own generic-CPU cache: counted for the COMPILED cases (cold minus warm), then for the
    rest uncounted."""
    if shutil.which("valgrind") is None:
        return None
    short, long = steps
    out: dict[str, list[float]] = {side: [] for side in paths}
    with tempfile.TemporaryDirectory() as caches:
        for side, tree in paths.items():
            compiles = []
            for k, (_, integrator, n) in enumerate(COMPILED):
                cold = Path(caches, f"{side}-compile-{k}")
                args = [integrator, str(n), "run", "10"]
                first = instructions(tree, cold, args)
                compiles.append(first - instructions(tree, cold, args))
            cache = Path(caches, side)
            for _, integrator, n, kind in COUNTED:
                subprocess.run([sys.executable, "-c", _COUNT_PROBE, integrator, str(n), kind,
                                "1"], env=dict(os.environ, PYTHONPATH=str(tree),
                                               NUMBA_CACHE_DIR=str(cache),
                                               NUMBA_CPU_NAME="generic"),
                               check=True, capture_output=True, timeout=1800)
            for _, integrator, n, kind in COUNTED:
                a, b = (instructions(tree, cache, [integrator, str(n), kind, str(k)])
                        for k in (short, long))
                out[side].append((b - a) / (long - short))
            out[side].extend(compiles)
    return out


def report(results: dict, commit: str, repeats: tuple[int, int], load: list[float],
           counted: dict[str, list[float]] | None = None) -> str:
    rows = []
    for label, kind, case, index, unit in ROWS:
        values = {}
        for side in ("main", "branch"):
            samples = [p[case] if index is None else p[case][index]
                       for p in results[side][kind]]
            values[side] = (common.median(samples), min(samples), max(samples))
        ratio = values["branch"][0] / values["main"][0]
        rows.append((label, *(f"{mid:.3g} {unit} ({low:.3g}-{high:.3g})"
                              for mid, low, high in (values["main"], values["branch"])),
                     f"{ratio:.3f}", common.verdict(ratio, TOLERANCE, higher_is_better=False)))
    if counted is not None:
        for k, (label, *_) in enumerate(COUNTED + COMPILED):
            base, branch = counted["main"][k], counted["branch"][k]
            rows.append((label, f"{base:,.0f}", f"{branch:,.0f}", f"{branch / base:.3f}",
                         common.verdict(branch / base, TOLERANCE, higher_is_better=False)))
    return "\n".join([
        "## The compiled core behind its typed interface (`bench/bench_program.py`)", "",
        f"This branch against its base `{commit}`, CPU time, median (and range) of "
        f"{repeats[0]} fresh processes per tree for the first compile and {repeats[1]} for "
        f"the cost per step (the trees alternating, in turn first); load average "
        f"{load[0]:.2f} -> {load[1]:.2f}. "
        "First compile: an empty numba cache, one `Simulator.step` and one recorded run; "
        "per step: a warm cache, median of five repeats in the process. Target: the "
        "branch at most 5 % above its base. Instructions: callgrind's count per step "
        "(a long run minus a short one), one process per run, the kernels compiled for "
        "`NUMBA_CPU_NAME=generic`; counts do not depend on the machine's load. First "
        "compile in instructions: a process on an empty cache minus one on the cache it "
        "filled, the same 10-step run.", "",
        common.table(("measure", "base", "branch", "branch / base", "verdict"), rows,
                     "lrrrl"), ""])


def run(quick: bool = False, base: str = BASE) -> str:
    q = int(quick)
    load = [os.getloadavg()[0]]
    with trees(base) as (paths, commit):
        results = measure(paths, COMPILE_REPEATS[q], REPEATS[q], STEPS[q])
        counted = count(paths, COUNTED_STEPS[q])
    load.append(os.getloadavg()[0])
    return report(results, commit, (COMPILE_REPEATS[q], REPEATS[q]), load, counted)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run (not representative)")
    parser.add_argument("--base", metavar="COMMIT", default=BASE,
                        help=f"the tree to compare with (default {BASE}: main before "
                             f"issue 23)")
    args = parser.parse_args(argv)
    sys.stdout.write(run(args.quick, args.base))
    return 0


if __name__ == "__main__":
    sys.exit(main())
