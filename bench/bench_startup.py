"""What a user waits for (issue 22): start-up, first-run compile and the run of each command.

For ``viscobeam simulate``, ``control``, ``sweep`` and ``demo`` and the simulator node, on
this branch and on its base (``git merge-base HEAD main``, its tree unpacked by ``git
archive`` and run with ``PYTHONPATH`` on it, in the same venv), the two trees alternately:

* *start-up*: a fresh process of the command's shortest case (10 ms simulated) with a warm
  numba cache, wall and CPU (user + system) time, best of the repeats; the node: process
  start to its first stepped ``joint_states`` (the bench's probe subscribed first);
* *first-run compile*: the same with an empty ``NUMBA_CACHE_DIR`` (numba compiles every
  kernel the case uses), minus the warm start-up;
* *the run*: a longer case in a process that already ran the short one (``cli.main.main``
  timed in it; the node: CPU per tick at 1 kHz; the demo: its recorded seconds, real time
  by design).

Baselines in the same run: the interpreter alone and the import of the libraries every
stepping command needs (numpy, scipy.linalg, numba).  ``viscobeam warm-up`` on an empty
cache and the first process of each case after it.  A portable numba cache
(``NUMBA_CPU_NAME=generic``): its compile, its run and whether its CSV is the host build's,
byte for byte.  Targets and verdicts: docs/benchmarks.md.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import common

#: Targets of the issue, s.
TARGET_HELP = 0.3
TARGET_SIMULATE = 0.6
TARGET_NODE = 0.8
TARGET_FIRST_RUN = 3.0

PULSE = ["--torque-pulse", "0.55,2"]
#: The command line cases: name -> (words, simulated s of the short and of the long case).
#: ``{out}`` is a fresh path in the process's directory for every call.
CASES = {
    "simulate": (["simulate", *PULSE], 0.01, 10.0),
    "control": (["control", "--controller", "lqg", "--target", "0.5"], 0.01, 5.0),
    "sweep": (["sweep", "--vary", "beam.viscosity=1e5,2e5,4e5,8e5", *PULSE, "--workers", "0",
               "--output", "{out}.csv"], 0.01, 2.0),
}
#: Seconds the demo records (its real-time run), and its long case's.
DEMO_SECONDS = 1.0
#: Warm repeats (full, quick); the cold case runs once per tree.
REPEATS = (5, 2)
#: Seconds of the node's paced run whose CPU per tick is measured (full, quick).
NODE_RUN_SECONDS = (10.0, 3.0)
#: Processes of the baselines.
INTERPRETER = "pass"
LIBRARIES = "import numpy, scipy.linalg, numba"

#: ``cli.main.main`` of the words after the program, as the ``viscobeam`` script runs it.
_MAIN = "import sys; from viscobeam_ros.cli.main import main; sys.exit(main(sys.argv[1:]))"
#: The run: the short case once (its kernels loaded), then the long one timed, in one process.
_RUNNER = r"""
import contextlib, io, json, sys, time
from viscobeam_ros.cli.main import main
short, long = json.loads(sys.argv[1]), json.loads(sys.argv[2])
with contextlib.redirect_stdout(io.StringIO()):
    main(short)
    start = time.perf_counter()
    status = main(long)
print(json.dumps({"seconds": time.perf_counter() - start, "status": status}))
"""

_fresh = itertools.count()


def _words(words: list[str], seconds: float, where: Path) -> list[str]:
    out = str(where / f"out{next(_fresh)}")
    return [w.format(out=out) for w in words] + ["--duration", f"{seconds:g}"]


def _env(tree: Path, cache: Path, **extra: str) -> dict:
    return dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(cache), **extra)


def process(code: str, args: list[str], env: dict, cwd: Path) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of ``python -c code args``; raises if it fails."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = common.clock()
    out = subprocess.run([sys.executable, "-c", code, *args], env=env, cwd=cwd,
                         capture_output=True, text=True, timeout=1800)
    wall = common.clock() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(args[:3])} failed ({out.returncode}): "
                           f"{out.stderr.strip()[-400:]}")
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return wall, cpu


def best(samples: list[tuple[float, float]]) -> tuple[float, float]:
    """The sample of the least wall time (its CPU beside it)."""
    return min(samples)


def cli_costs(tree: Path, words: list[str], short: float, long: float, repeats: int,
              **extra: str) -> dict:
    """Start-up (warm), first run (cold) and the run of one command line case on ``tree``."""
    with tempfile.TemporaryDirectory() as tmp:
        where, cache = Path(tmp), Path(tmp) / "numba"
        env = _env(tree, cache, **extra)
        cold = process(_MAIN, _words(words, short, where), env, where)
        warm = best([process(_MAIN, _words(words, short, where), env, where)
                     for _ in range(repeats)])
        out = subprocess.run([sys.executable, "-c", _RUNNER,
                              json.dumps(_words(words, short, where)),
                              json.dumps(_words(words, long, where))],
                             env=env, cwd=where, capture_output=True, text=True, timeout=3600)
        if out.returncode != 0:
            raise RuntimeError(f"the run of {words[0]} failed: {out.stderr.strip()[-400:]}")
        run = json.loads(out.stdout.splitlines()[-1])["seconds"]
    return {"cold": cold, "warm": warm, "run": run, "simulated": long}


def help_costs(tree: Path, repeats: int) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        return best([process(_MAIN, ["--help"], _env(tree, Path(tmp)), Path(tmp))
                     for _ in range(repeats)])


def baseline(code: str, repeats: int) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        return best([process(code, [], _env(common.REPO_ROOT, Path(tmp)), Path(tmp))
                     for _ in range(repeats)])


#: The node's parameters in every case here.
NODE_PARAMS = {"rate_hz": 1000, "publish_clock": True, "beam.segments": 8}


def first_joint_states(env: dict, domain: int) -> tuple[float, float]:
    """Process start of a simulator node to its first stepped joint_states
    (``publish_clock``: stamp > 0): wall and the node's CPU seconds by then."""
    import bench_node as bn
    with bn._probe(domain, ("joint_states",)) as probe:
        start = time.monotonic()
        with bn._simulator(env, **NODE_PARAMS) as proc:
            ok = probe.spin_until(lambda: any(probe.stamps), 120.0)
            if not ok:
                return math.nan, math.nan
            return time.monotonic() - start, bn._cpu_seconds(proc.pid)


def _node_env(tree: Path, cache: Path, domain: int) -> dict:
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    return dict(_env(tree, cache), ROS_DOMAIN_ID=str(domain))


def node_costs(tree: Path, domain: int, repeats: int, run_seconds: float) -> dict:
    """:func:`first_joint_states` with an empty and then a warm cache, and the CPU per tick
    at 1 kHz."""
    import bench_node as bn
    result = {}
    with tempfile.TemporaryDirectory() as cache:
        env = _node_env(tree, Path(cache), domain)
        result["cold"] = first_joint_states(env, domain)
        result["warm"] = best([first_joint_states(env, domain) for _ in range(repeats)])
        with bn._simulator(env, command_timeout=0.0, **NODE_PARAMS) as proc:
            with bn._probe(domain, ("joint_states",)) as probe:
                paced = bn._paced(probe, proc, run_seconds)
    result["tick"] = paced["cpu"] / paced["tick_rate"]
    return result


def demo_costs(tree: Path, domain: int) -> dict:
    """Wall of a ``viscobeam demo`` process recording :data:`DEMO_SECONDS`, with an empty
    and then a warm cache (its three processes share the cache)."""
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(tmp)
        env = dict(_env(tree, where / "numba"), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        for label in ("cold", "warm"):
            words = ["demo", "--duration", f"{DEMO_SECONDS:g}", "--outdir",
                     str(where / label), "--domain-id", str(domain)]
            result[label] = process(_MAIN, words, env, where)
    return result


def warm_up_costs(domain: int) -> dict:
    """``viscobeam warm-up`` on an empty cache, then the first process of each command line
    case and of the node on the cache it filled (branch only)."""
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(tmp)
        env = _env(common.REPO_ROOT, where / "numba")
        result = {"warm-up": process(_MAIN, ["warm-up"], env, where)}
        for name, (words, short, _) in CASES.items():
            result[name] = process(_MAIN, _words(words, short, where), env, where)
        result["node"] = first_joint_states(_node_env(common.REPO_ROOT, where / "numba",
                                                      domain), domain)
    return result


def portable_cache(repeats: int) -> dict:
    """``viscobeam simulate`` with a cache built by ``NUMBA_CPU_NAME=generic``: its first
    run, a warm process, a process of the host CPU on that cache, the run (10 s
    simulated), and whether its CSV equals the host build's byte for byte."""
    words, short, long = CASES["simulate"]
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(tmp)
        digests = {}
        for label, extra in (("generic", {"NUMBA_CPU_NAME": "generic"}), ("host", {})):
            cache = where / f"numba-{label}"
            env = _env(common.REPO_ROOT, cache, **extra)
            if label == "generic":
                result["cold"] = process(_MAIN, _words(words, short, where), env, where)
                result["warm"] = best([process(_MAIN, _words(words, short, where), env,
                                               where) for _ in range(repeats)])
                host = _env(common.REPO_ROOT, cache)
                result["host on generic cache"] = process(
                    _MAIN, _words(words, short, where), host, where)
            csv = where / f"{label}.csv"
            argv = words + ["--duration", f"{long:g}", "--output", str(csv)]
            out = subprocess.run([sys.executable, "-c", _RUNNER,
                                  json.dumps(words + ["--duration", f"{short:g}"]),
                                  json.dumps(argv)], env=env, cwd=where, capture_output=True,
                                 text=True, timeout=3600)
            if out.returncode != 0:
                raise RuntimeError(f"simulate ({label}) failed: {out.stderr.strip()[-400:]}")
            result[f"run {label}"] = json.loads(out.stdout.splitlines()[-1])["seconds"]
            digests[label] = hashlib.sha1(csv.read_bytes()).hexdigest()
        result["same"] = digests["generic"] == digests["host"]
    return result


@contextlib.contextmanager
def trees(base: str | None = None):
    """This branch's tree and its base's (``base``, default ``git merge-base HEAD main``):
    ``{"branch": path, "main": path}`` and the base's short hash."""
    import bench_speed
    base = base or subprocess.run(["git", "merge-base", "HEAD", "main"],
                                  cwd=common.REPO_ROOT, capture_output=True, text=True,
                                  check=True).stdout.strip()
    with bench_speed.base_tree(base) as (main_tree, commit):
        yield {"branch": common.REPO_ROOT, "main": main_tree}, commit


def _s(sample) -> str:
    """``wall s (CPU s)`` of a (wall, CPU) sample, or wall alone."""
    if isinstance(sample, tuple):
        return f"{sample[0]:.2f} s ({sample[1]:.2f})"
    return f"{sample:.2f} s"


def _minus(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    """``a - b`` of two (wall, CPU) samples."""
    return a[0] - b[0], a[1] - b[1]


def _ratio(a: tuple[float, float], b: tuple[float, float]) -> str:
    """``a / b`` of two (wall, CPU) samples, as ``wall x (CPU x)``."""
    return f"{a[0] / b[0]:.1f}x ({a[1] / b[1]:.1f}x)"


def _verdict(measured: float, target: float) -> str:
    return common.verdict(measured, target, higher_is_better=False)


def run(quick: bool = False) -> str:
    q = int(quick)
    repeats = REPEATS[q]
    load = [os.getloadavg()[0]]
    domain = 150 + os.getpid() % 31
    floor = {"interpreter": baseline(INTERPRETER, repeats),
             "numpy + scipy.linalg + numba": baseline(LIBRARIES, repeats)}
    results: dict[str, dict] = {}
    with trees() as (paths, commit):
        for side, tree in paths.items():
            results[side] = {"help": help_costs(tree, repeats)}
            for name, (words, short, long) in CASES.items():
                if quick:
                    long = short * 100
                results[side][name] = cli_costs(tree, words, short, long, repeats)
            results[side]["node"] = node_costs(tree, domain, repeats, NODE_RUN_SECONDS[q])
            try:
                results[side]["demo"] = demo_costs(tree, domain)
            except RuntimeError as exc:
                results[side]["demo"] = {"error": str(exc)}
    warm_up = warm_up_costs(domain)
    portable = portable_cache(repeats)
    load.append(os.getloadavg()[0])
    return report(results, floor, warm_up, portable, commit, repeats, load, quick)


def report(results: dict, floor: dict, warm_up: dict, portable: dict, commit: str,
           repeats: int, load: list[float], quick: bool) -> str:
    branch, main = results["branch"], results["main"]
    rows = [("`viscobeam --help`", _s(main["help"]), _s(branch["help"]), "-", "-", "-",
             _ratio(main["help"], branch["help"]))]
    for name in CASES:
        b, m = branch[name], main[name]
        rows.append((f"`viscobeam {name}`", _s(m["warm"]), _s(b["warm"]),
                     _s(_minus(m["cold"], m["warm"])), _s(_minus(b["cold"], b["warm"])),
                     f"{m['run']:.2f} s / {b['run']:.2f} s ({b['simulated']:g} s simulated)",
                     _ratio(m["warm"], b["warm"])))
    bn, mn = branch["node"], main["node"]
    rows.append(("simulator node, to its first joint_states", _s(mn["warm"]), _s(bn["warm"]),
                 _s(_minus(mn["cold"], mn["warm"])), _s(_minus(bn["cold"], bn["warm"])),
                 f"{mn['tick'] * 1e6:.0f} / {bn['tick'] * 1e6:.0f} us CPU per tick",
                 _ratio(mn["warm"], bn["warm"])))
    bd, md = branch["demo"], main["demo"]
    if "error" in bd or "error" in md:
        rows.append(("`viscobeam demo`", "-", "-", "-", "-", "-",
                     (bd.get("error") or md.get("error"))[:120]))
    else:
        rows.append((f"`viscobeam demo --duration {DEMO_SECONDS:g}` (the whole process)",
                     _s(md["warm"]), _s(bd["warm"]), _s(_minus(md["cold"], md["warm"])),
                     _s(_minus(bd["cold"], bd["warm"])),
                     f"{DEMO_SECONDS:g} s recorded, real time",
                     _ratio(md["warm"], bd["warm"])))
    first = branch["simulate"]["cold"][0]
    lines = [
        "## What a user waits for (`bench/bench_startup.py`)", "",
        f"Branch against its base `{commit}` (`git merge-base HEAD main`, its tree by `git "
        "archive`, run with `PYTHONPATH` on it in the same venv), each case in fresh "
        f"processes: *start-up* with a warm numba cache (best of {repeats}; wall, CPU in "
        "parentheses), *first-run compile* = the first process on an empty "
        "`NUMBA_CACHE_DIR` minus the warm one, *the run* = the longer case timed in a "
        "process that already ran the short one (main / branch). The short cases simulate "
        "10 ms (`sweep`: 4 runs in this process, `--workers 0`); the node starts at 1 kHz "
        f"with n = 8. Load average {load[0]:.2f} -> {load[1]:.2f} on {os.cpu_count()} "
        "shared cores: wall times stretch with the load, CPU times less so; ratios within "
        "this run.", "",
        common.table(("", "start-up, main", "start-up, branch", "first-run compile, main",
                      "first-run compile, branch", "the run (main / branch)",
                      "start-up main / branch, wall (CPU)"), rows, align="lllllll"), "",
        "Baselines (processes, best of {}): ".format(repeats) + "; ".join(
            f"{name} {_s(sample)}" for name, sample in floor.items()) + ". A command that "
        "steps the compiled core also pays numba's first cached load (its target context "
        "imports numba's implementation modules: about 0.2-0.3 s CPU here) before its "
        "first step.", "",
        "Targets: `--help` <= {:g} s: {}; a 10 ms `simulate` <= {:g} s: {}; the node to its "
        "first joint_states <= {:g} s: {}; the first `simulate` after a fresh install "
        "<= {:g} s: {} ({:.2f} s).".format(
            TARGET_HELP, _verdict(branch["help"][0], TARGET_HELP), TARGET_SIMULATE,
            _verdict(branch["simulate"]["warm"][0], TARGET_SIMULATE), TARGET_NODE,
            _verdict(bn["warm"][0], TARGET_NODE), TARGET_FIRST_RUN,
            _verdict(first, TARGET_FIRST_RUN), first)
        + " By CPU time (a single-threaded start's wall time on an idle machine, about): "
        "`--help` {}, `simulate` {}, the node {}, the first `simulate` {}.".format(
            _verdict(branch["help"][1], TARGET_HELP),
            _verdict(branch["simulate"]["warm"][1], TARGET_SIMULATE),
            _verdict(bn["warm"][1], TARGET_NODE),
            _verdict(branch["simulate"]["cold"][1], TARGET_FIRST_RUN)), "",
        f"`viscobeam warm-up` (what `./dev` runs after installing) on an empty cache: "
        f"{_s(warm_up['warm-up'])}; then the first process of each case on that cache: "
        + ", ".join(f"`{name}` {_s(warm_up[name])}" for name in CASES)
        + f", the node to its first joint_states {_s(warm_up['node'])} (first run after a "
        f"fresh install with the warm-up <= {TARGET_FIRST_RUN:g} s: `simulate` "
        f"{_verdict(warm_up['simulate'][0], TARGET_FIRST_RUN)}, by CPU "
        f"{_verdict(warm_up['simulate'][1], TARGET_FIRST_RUN)}).", "",
        "A portable cache (`NUMBA_CPU_NAME=generic`, `viscobeam simulate`): first run "
        f"{_s(portable['cold'])}, warm {_s(portable['warm'])}; a process without the "
        "variable on that cache (numba keys its index by CPU name and features, so it "
        f"compiles again) {_s(portable['host on generic cache'])}; the 10 s run "
        f"{portable['run generic']:.2f} s generic against {portable['run host']:.2f} s for "
        f"the host CPU; CSV byte for byte the host's: {portable['same']}.", ""]
    if quick:
        lines += ["(Quick run: the long cases are 100x the short ones.)", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run("--quick" in sys.argv))
