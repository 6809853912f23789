"""Benchmark of ``viscobeam view``: what the view costs the simulator, and how the page keeps up.

The simulator (1 kHz) runs as its own process, alone, with the view process, and with the
view and a headless Chromium on its page, in that order and back (both orders); this
process only listens to the simulator's ``/diagnostics`` (its p99 tick period over each 1 s
window, and the overrun count).  In the runs with the page, a script in the browser notes, at
every animation frame, the drawn stamp the page shows (``beam/joint_states``): frames per
second, redraws per second, and the delay from a stamp (the simulator's stamps track the wall clock
at ``real_time_factor`` 1 without ``/clock``) to the frame that shows it.

``python bench/bench_view.py [--quick]`` prints a Markdown section; :func:`run` returns it
(``bench/run_all.py`` collects it into docs/benchmarks.md).  docs/view.md, "Performance".
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
import browser  # noqa: E402 - test/browser.py: the headless Chromium of the tests
import common  # noqa: E402 - bench/common.py (this script's folder is on sys.path)

#: Seconds of each run (full, quick) after the first diagnostics, and the runs in order:
#: alone, the view process only, the view with a browser on its page (and back).
SECONDS = (20.0, 8.0)
ALONE, VIEW, PAGE = "alone", "view process", "view + browser"
ORDER = (ALONE, VIEW, PAGE, PAGE, VIEW, ALONE)
#: Wall seconds every run waits after its processes have started (the view's port open,
#: the page drawn) before its window: start-up is not the steady state measured.
SETTLE = 3.0
#: Allowed change of p99 and overruns with the view (the issue's 5 %).
ALLOWED = 0.05
#: Level of the interval of the overrun rates' ratio.  Overruns are rare (a few per
#: thousand ticks at most) and come in bursts of scheduling delay on a shared machine, so
#: their counts carry Poisson noise and more: a 5 % difference needs thousands of them.
INTERVAL_LEVEL = 0.95
#: The simulator's status on /diagnostics.
STATUS = "/viscobeam_simulator: simulation loop"
#: The script that records (performance time ms, Date.now() ms, drawn stamp text) per frame.
RECORDER = """
window.vbFrames = [];
function vbTick() {
  var e = document.getElementById('vb-drawn');
  var m = e && /stamp (-?[\\d.]+) s/.exec(e.textContent);
  window.vbFrames.push([performance.now(), Date.now(), m ? parseFloat(m[1]) : null]);
  requestAnimationFrame(vbTick);
}
requestAnimationFrame(vbTick);
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Diagnostics:
    """This process's listener to the simulator's status."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("bench_view_probe", context=self.context)
        self.windows: list[dict[str, str]] = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - the context shut down under it
            pass

    def _on(self, msg) -> None:
        for status in msg.status:
            if status.name == STATUS:
                self.windows.append({kv.key: kv.value for kv in status.values})

    def close(self) -> None:
        import rclpy
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)


def _one_run(env: dict, domain: int, seconds: float, mode: str) -> dict:
    """One simulator run, alone, with the view, or with the view and a browser on it."""
    bin_dir = Path(sys.executable).parent
    procs = [subprocess.Popen([str(bin_dir / "viscobeam-simulator")], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    driver, frames = None, []
    probe = _Diagnostics(domain)
    try:
        if mode != ALONE:
            port = _free_port()
            procs.append(subprocess.Popen([str(bin_dir / "viscobeam"), "view", "--port",
                                           str(port)], env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
            with socket.socket() as s:
                while s.connect_ex(("127.0.0.1", port)) != 0:
                    time.sleep(0.2)
        if mode == PAGE:
            driver = browser.chromium()
            driver.get(f"http://127.0.0.1:{port}/")
            browser.wait_for(lambda: browser.drawn(driver))
            driver.execute_script(RECORDER)
        # the steady state: past the start-up of every process (the view's discovery, its
        # geometry request to the simulator), in every mode alike
        time.sleep(SETTLE)
        while not probe.windows:
            time.sleep(0.1)
        start = len(probe.windows)
        time.sleep(seconds)
        windows = probe.windows[start:]
        if driver is not None:
            frames = driver.execute_script("return window.vbFrames;")
    finally:
        if driver is not None:
            browser.quit_browser(driver)
        for proc in reversed(procs):
            proc.send_signal(2)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        probe.close()
    p99 = [float(w["period_p99_ms"]) for w in windows]
    overruns = [int(w["overruns_in_window"]) for w in windows]
    out = {"p99_ms": float(np.median(p99)) if p99 else float("nan"),
           "overruns": int(sum(overruns)), "windows": len(windows)}
    if frames:
        out.update(_page(frames))
    return out


def _page(frames: list) -> dict:
    """Frames per second, redraws per second and stamp-to-draw delays of the page."""
    perf = np.array([f[0] for f in frames]) / 1e3
    wall = np.array([f[1] for f in frames]) / 1e3
    stamps = [f[2] for f in frames]
    span = perf[-1] - perf[0]
    changes = [k for k in range(1, len(stamps))
               if stamps[k] is not None and stamps[k] != stamps[k - 1]]
    delay = np.array([wall[k] - stamps[k] for k in changes]) * 1e3
    return {"fps": (len(frames) - 1) / span if span > 0 else float("nan"),
            "redraws": len(changes) / span if span > 0 else float("nan"),
            "delay_p50_ms": float(np.median(delay)) if delay.size else float("nan"),
            "delay_p95_ms": float(np.percentile(delay, 95)) if delay.size else float("nan")}


def run(quick: bool = False) -> str:
    """Run the benchmark; return a Markdown section."""
    from viscobeam_ros.ros.domains import reserve_domain
    missing = browser.browser_missing()
    if missing:
        return f"## The live view (`bench/bench_view.py`)\n\nnot measured: {missing}\n"
    seconds = SECONDS[1 if quick else 0]
    load = [os.getloadavg()[0]]
    with reserve_domain() as reservation:
        env = dict(os.environ, ROS_DOMAIN_ID=str(reservation.domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   FASTRTPS_DEFAULT_PROFILES_FILE=str(ROOT / "config" /
                                                      "fastdds_loopback.xml"))
        os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE",
                                               "FASTRTPS_DEFAULT_PROFILES_FILE")})
        runs = [(mode, _one_run(env, reservation.domain, seconds, mode)) for mode in ORDER]
    load.append(os.getloadavg()[0])
    return _report(runs, seconds, load)


def rate_ratio_interval(events: int, baseline: int,
                        level: float = INTERVAL_LEVEL) -> tuple[float, float]:
    """The ``level`` interval of the ratio of two Poisson rates over equal times, from
    ``events`` and ``baseline`` counts (Clopper-Pearson on ``events`` of the total, which
    is binomial given the total: ``ratio = p / (1 - p)``); ``(0, inf)`` with no events."""
    from scipy import stats
    total = events + baseline
    if total == 0:
        return 0.0, math.inf
    tail = (1 - level) / 2
    low = stats.beta.ppf(tail, events, baseline + 1) if events else 0.0
    high = stats.beta.ppf(1 - tail, events + 1, baseline) if baseline else 1.0
    return (low / (1 - low), high / (1 - high) if high < 1 else math.inf)


def _ratio(events: int, baseline: int) -> str:
    return f"{events / baseline:.2f}" if baseline else "-"


def _report(runs: list, seconds: float, load: list[float]) -> str:
    def mean(mode: str, key: str) -> float:
        return float(np.mean([r[key] for m, r in runs if m == mode]))
    p99_alone = mean(ALONE, "p99_ms")
    rows = ["| run | with | p99 tick period | overruns | page fps | redraws/s | "
            "stamp → draw p50 / p95 |", "|---|---|---|---|---|---|---|"]
    for k, (mode, r) in enumerate(runs, 1):
        page = (f"{r['fps']:.1f} | {r['redraws']:.1f} | {r['delay_p50_ms']:.0f} / "
                f"{r['delay_p95_ms']:.0f} ms" if "fps" in r else "- | - | -")
        rows.append(f"| {k} | {mode} | {r['p99_ms']:.3f} ms | {r['overruns']} | {page} |")
    verdicts = []
    total_alone = sum(r["overruns"] for m, r in runs if m == ALONE)
    for mode in (VIEW, PAGE):
        p99 = mean(mode, "p99_ms")
        ratio = p99 / p99_alone if p99_alone > 0 else float("nan")
        total = sum(r["overruns"] for m, r in runs if m == mode)
        low, high = rate_ratio_interval(total, total_alone)
        p99_ok = abs(ratio - 1) <= ALLOWED
        overruns = ("more overruns with it" if low > 1 else
                    "fewer overruns with it" if high < 1 else
                    "within 5 %" if low >= 1 - ALLOWED and high <= 1 + ALLOWED else
                    "no difference the runs can resolve: the interval holds 1 but is wider "
                    "than 5 %")
        verdicts.append(f"{mode}: p99 {p99:.3f} ms vs {p99_alone:.3f} ms alone (ratio "
                        f"{ratio:.3f}, {'within' if p99_ok else 'NOT within'} the 5 % of "
                        f"issue 25); overruns {total} vs {total_alone} alone over the same "
                        f"time, rate ratio {_ratio(total, total_alone)} (95 % interval "
                        f"{low:.2f}-{high:.2f}): {overruns}.")
    how = (f"The simulator at 1 kHz (its own process), {seconds:g} s per run, beginning "
           f"{SETTLE:g} s after every process of the run has started (its steady state): "
           f"alone, with the `viscobeam view` process, and with the view plus a headless "
           f"Chromium (software WebGL: no GPU) on its page, in the order {', '.join(ORDER)} "
           f"(one run of this script: both orders). p99: "
           f"median over the runs' 1 s diagnostics windows of `period_p99_ms`; overruns: "
           f"`overruns_in_window` summed (a tick begun a period or more late), compared as "
           f"the ratio of two Poisson rates with its {INTERVAL_LEVEL:.0%} interval. Page: "
           f"animation frames per second in the browser, redraws per second (the drawn "
           f"stamp changed), and the delay from a `beam/joint_states` stamp (the drawn "
           f"one) to the first frame showing it. Load "
           f"average {load[0]:.1f} before, {load[1]:.1f} after (2 cores, shared).")
    summary = " ".join(verdicts)
    return "\n".join(["## The live view (`bench/bench_view.py`)", "", how, "", *rows, "",
                      summary, ""])


def main(argv: list[str] | None = None) -> int:
    return common.script_main(run, __doc__, "shorter runs", argv)


if __name__ == "__main__":
    sys.exit(main())
