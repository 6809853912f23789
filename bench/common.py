"""Shared helpers of the ``bench/bench_*.py`` scripts: timing, machine description, Markdown.

Protocol of a bench module (``bench/run_all.py`` relies on it)::

    def run(quick: bool) -> str
        Measure, and return one Markdown section: a ``## `` heading, how it was measured,
        the table(s), and for every target whether it is met or missed and by which factor.

Rules (machines are shared and noisy): time repeated runs and report the best or the median,
report ratios against a baseline measured in the same run, and never put a wall-clock
threshold in a test.  Timing code lives in ``bench/`` only.
"""

from __future__ import annotations

import datetime
import math
import os
import platform
import statistics
import subprocess
import time
from pathlib import Path
from typing import Callable, Iterable, Sequence

#: Repository root (the parent of ``bench/``).
REPO_ROOT = Path(__file__).resolve().parent.parent


# -- timing ---------------------------------------------------------------------------------
def script_main(run: Callable[[bool], str], doc: str | None,
                quick_help: str = "smoke run (not representative)",
                argv: Sequence[str] | None = None) -> int:
    """The command line of a benchmark module run as a script: ``--quick`` (help
    ``quick_help``) and its section on stdout; the description is ``doc``'s first line."""
    import argparse
    parser = argparse.ArgumentParser(description=(doc or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=quick_help)
    print(run(parser.parse_args(argv).quick))
    return 0


def clock() -> float:
    """Monotonic wall clock with the best available resolution, s."""
    return time.perf_counter()


def timed(func: Callable[[], object]) -> tuple[float, object]:
    """Call ``func()`` once; return ``(wall seconds, its result)``."""
    start = clock()
    result = func()
    return clock() - start, result


def repeat_timed(func: Callable[[], object], repeats: int) -> tuple[list[float], object]:
    """Call ``func()`` ``repeats`` times; return all wall times (s) and the last result."""
    times, result = [], None
    for _ in range(repeats):
        elapsed, result = timed(func)
        times.append(elapsed)
    return times, result


def median(values: Iterable[float]) -> float:
    return float(statistics.median(list(values)))


def spread(values: Sequence[float]) -> float:
    """Relative spread ``(max - min) / median`` of repeated timings (noise indicator)."""
    mid = median(values)
    return (max(values) - min(values)) / mid if mid > 0 else float("nan")


# -- verdicts -------------------------------------------------------------------------------
def verdict(measured: float, target: float, higher_is_better: bool = True) -> str:
    """``"met (2.3x the target)"`` / ``"missed (0.41x the target)"`` for a ratio target."""
    if not (math.isfinite(measured) and target > 0):
        return "not measured"
    factor = measured / target
    ok = factor >= 1.0 if higher_is_better else factor <= 1.0
    return f"{'**met**' if ok else '**missed**'} ({factor:.2g}x the target)"


# -- Markdown -------------------------------------------------------------------------------
# the Markdown table and compact numbers are the generated documents' (io/markdown.py)
from viscobeam_ros.io.markdown import fmt, table  # noqa: E402,F401 - bench modules use these


# -- machine description --------------------------------------------------------------------
def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _blas_description() -> str:
    import numpy as np
    parts = []
    try:
        import threadpoolctl  # optional, not a dependency
        for info in threadpoolctl.threadpool_info():
            parts.append(f"{info.get('internal_api')} {info.get('version')} "
                         f"({info.get('num_threads')} threads, {info.get('architecture')})")
    except Exception:  # noqa: BLE001 - absent or broken: fall back to numpy's build info
        pass
    if not parts:
        try:
            deps = np.show_config(mode="dicts")["Build Dependencies"]
            blas = deps.get("blas", {})
            parts.append(f"{blas.get('name', '?')} {blas.get('version', '?')} "
                         f"(numpy build info; threadpoolctl not installed)")
        except Exception:  # noqa: BLE001 - older numpy without mode="dicts"
            parts.append("unknown (numpy build info unavailable)")
    threads = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                          "MKL_NUM_THREADS") if k in os.environ}
    if threads:
        parts.append(", ".join(f"{k}={v}" for k, v in threads.items()))
    return "; ".join(parts)


def machine_header() -> list[tuple[str, str]]:
    """``(label, value)`` pairs describing this run: date, machine, versions, git state."""
    import numpy as np
    import scipy
    rows = [("date", datetime.datetime.now().astimezone().isoformat(timespec="seconds")),
            ("machine", platform.platform()),
            ("processor", _cpu_model() or platform.processor() or platform.machine()),
            ("CPUs", str(os.cpu_count())),
            ("Python", f"{platform.python_implementation()} {platform.python_version()}"),
            ("numpy / scipy", f"{np.__version__} / {scipy.__version__}"),
            ("BLAS", _blas_description())]
    try:
        load = os.getloadavg()
        rows.append(("load average at start (1/5/15 min)",
                     " / ".join(f"{v:.2f}" for v in load)))
    except OSError:
        pass
    rev = _git("rev-parse", "--short", "HEAD")
    if rev is not None:
        dirty = _git("status", "--porcelain", "--untracked-files=no")
        rows.append(("git", rev + (" + uncommitted changes" if dirty else "")))
    return rows


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def write_between_markers(doc: Path, begin: str, end: str, text: str) -> bool:
    """Replace what lies between the lines ``begin`` and ``end`` of ``doc`` by ``text``;
    ``False`` (and a message on stderr) if the markers are missing."""
    import sys
    content = doc.read_text(encoding="utf-8")
    if begin not in content or end not in content:
        print(f"{doc}: no {begin.strip()} ... {end} markers", file=sys.stderr)
        return False
    head, rest = content.split(begin, 1)
    doc.write_text(head + begin + text + end + rest.split(end, 1)[1], encoding="utf-8")
    return True
