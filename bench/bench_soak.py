"""Soak and load benchmark of the simulator node (issue 10): long run, recorder, flood.

Processes, each its own (a ROS domain of their own, loopback discovery):

* the simulator (``python -m viscobeam_ros.ros.simulator_node``) at 1 kHz, n = 8, paced;
* the recorder (``python -m viscobeam_ros.ros.recorder_main``) with its defaults (keep-all
  subscriptions) recording its default topics (``joint_states``, ``tip_deflection``,
  ``motor/voltage``, ``motor/current``) into a bag; the simulator's per-tick publishers with
  the depth docs/recording.md recommends for lossless recording (:data:`SIM_DEPTH`);
* this process: a subscriber counting every ``joint_states`` stamp (and its receive time),
  a 100 Hz ``motor/voltage`` command publisher, the ``/diagnostics`` reader, and every 10 s
  the resident set size (``VmRSS``) of each process;
* a flood publisher (this module with ``--flood``): ``motor/voltage`` as fast as it can for
  10 s in the middle of the run.

Measured: ``joint_states`` received against the stamps' span (missing, duplicated, gaps),
overruns and slips from the simulator's diagnostics, CPU of each process, RSS growth, the bag's
message counts against what was published and against what the recorder counted lost (its
bag's ``custom_data``), how long after the flood the simulator is back at
1.0x real time (its messages' lag behind their stamps back within :data:`RECOVERED_LAG` of the
lag before the flood), and the time from SIGINT to exit of the simulator and the recorder.

``python bench/bench_soak.py [--quick]`` prints the Markdown section (the full run takes
10 minutes, ``--quick`` one); :func:`run` returns it for ``bench/run_all.py``
(``./dev bench --only soak`` writes it into docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_node import _cpu_seconds, _environment
from common import fmt, table
from viscobeam_ros.ros.composition import (LOSSLESS_DEPTH, SIMULATOR_STREAMS,
                                           lossless_publishers)
from viscobeam_ros.io.rosbag2.storage import LOST_KEY
from viscobeam_ros.io.rosbag2.recovery import recorded_losses

#: Goals of issue 10.
TARGET_RSS_GROWTH = 5 * 2 ** 20      # B, over the run, each process
TARGET_RECOVERY = 3.0                # s after the flood, back at 1.0x real time
RATE_HZ = 1000
SEGMENTS = 8
#: Run length (full, quick), s, counted from the first joint_states received.
DURATION = (600.0, 60.0)
#: When the flood starts (full, quick), s into the run; it lasts FLOOD_SECONDS.
FLOOD_AT = (300.0, 25.0)
FLOOD_SECONDS = 10.0
#: Rate of the regular command publisher, Hz.
COMMAND_HZ = 100.0
#: Interval of the RSS samples, s.
SAMPLE_EVERY = 10.0
#: The simulator is back at real time when its lag (receive time - stamp) is within this of
#: the median lag of the 10 s before the flood, s (a 1 ms tick and scheduler noise).
RECOVERED_LAG = 5e-3
#: How long after the flood the recovery is looked for, s, in bins of RECOVERY_BIN s.
RECOVERY_WINDOW = 20.0
RECOVERY_BIN = 0.1
#: History depth of the publishers and subscriptions of this benchmark (deep enough that a
#: reliable writer never overwrites an unacknowledged sample during the flood).
DEPTH = 1000
#: The recorder's options beyond its output: none, its defaults (keep-all subscriptions).
RECORDER_ARGS: tuple[str, ...] = ()
#: History depth of the simulator's per-tick publishers here (its QoS override parameters;
#: the default is 100, 0.1 s at 1 kHz): what a composition that records gives them, the
#: setting docs/recording.md recommends for lossless recording (measured before: the default
#: lost 108 joint_states in the bag of a quick run at load 3, 1000 lost 28 in the full run at
#: load 3.2; none at the subscriber of this process).
SIM_DEPTH = LOSSLESS_DEPTH
#: Longest wait for the graph to form (the recorder subscribed, the simulator publishing), s.
STARTUP_TIMEOUT = 60.0
NS = 1_000_000_000
DT_NS = NS // RATE_HZ


def _rss_bytes(pid: int) -> int | None:
    """Resident set size of ``pid``, B (``None`` once it has exited)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _spawn(argv: list[str], log: Path, env: dict) -> subprocess.Popen:
    with open(log, "wb") as fh:
        return subprocess.Popen(argv, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


def _sigint_exit(proc: subprocess.Popen) -> tuple[int | None, float]:
    """SIGINT, then wait: ``(status, seconds to exit)`` (killed after 30 s: status None)."""
    start = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        status = proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        status = None
    return status, time.monotonic() - start


class _Soak:
    """This process's node: the stamp counter, the command publisher, the diagnostics."""

    def __init__(self, domain: int, capacity: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        self.rclpy = rclpy
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("viscobeam_soak", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        # preallocated and touched (np.full): the RSS of this process measures no growth
        # of its own bookkeeping, and a callback costs two stores
        self._stamps = np.full(capacity, -1, dtype=np.int64)
        self._recv = np.full(capacity, -1, dtype=np.int64)
        self.count = 0
        self.diag: list[tuple[int, dict[str, str]]] = []
        self.Float64 = Float64
        self.node.create_subscription(JointState, "joint_states", self._on_joint, DEPTH)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 100)
        self.commands = self.node.create_publisher(Float64, "motor/voltage",
                                                   QoSProfile(depth=DEPTH))
        self.sent = 0

    def _on_joint(self, msg) -> None:
        k = self.count
        if k < self._stamps.size:
            self._recv[k] = time.time_ns()  # the stamps are on the system clock too
            self._stamps[k] = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        self.count = k + 1

    @property
    def stamps(self) -> np.ndarray:
        return self._stamps[:min(self.count, self._stamps.size)]

    @property
    def recv(self) -> np.ndarray:
        return self._recv[:min(self.count, self._recv.size)]

    def _on_diag(self, msg) -> None:
        status = msg.status[0]
        if "simulation loop" in status.name:
            self.diag.append((time.monotonic_ns(), {kv.key: kv.value for kv in status.values}))

    def command(self) -> None:
        self.commands.publish(self.Float64(data=0.5 if self.sent % 2 else -0.5))
        self.sent += 1

    def spin_until(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _flood(seconds: float, at_ns: int) -> int:
    """Child mode: publish ``motor/voltage`` as fast as possible for ``seconds`` from
    CLOCK_MONOTONIC ``at_ns`` (once the simulator and the recorder subscribed); prints and
    returns the count."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile
    from std_msgs.msg import Float64

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("viscobeam_flood", context=ctx)
    # reliable, keep all: a reader that falls behind slows the writer down instead of
    # losing samples (the flood is as fast as the slowest reliable reader, the recorder)
    pub = node.create_publisher(Float64, "motor/voltage",
                                QoSProfile(depth=DEPTH, history=HistoryPolicy.KEEP_ALL))
    deadline = time.monotonic() + STARTUP_TIMEOUT
    while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(max(0.0, (at_ns - time.monotonic_ns()) / NS))
    end = time.monotonic_ns() + int(seconds * NS)
    count = refused = 0
    msg = Float64(data=0.25)
    while time.monotonic_ns() < end:
        try:
            pub.publish(msg)
        except RuntimeError:  # rclpy's RCLError: the writer stayed full (max_blocking_time)
            refused += 1
            continue
        count += 1
    # every sample the writer took must reach the readers before the node goes (destroying
    # it drops the unacknowledged rest of a keep-all history)
    acked = pub.wait_for_all_acked(Duration(seconds=STARTUP_TIMEOUT))
    print(f"acknowledged {str(acked).lower()}", flush=True)
    print(f"refused {refused}", flush=True)
    print(f"published {count}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return count


def run(quick: bool = False) -> str:
    """The soak: a Markdown section (heading, method, tables, goals met or missed)."""
    k = 1 if quick else 0
    domain, env = _environment()
    with tempfile.TemporaryDirectory(prefix="viscobeam-soak-") as tmp:
        return _soak(Path(tmp), env, domain, DURATION[k], FLOOD_AT[k], quick)


def _soak(tmp: Path, env: dict, domain: int, duration: float, flood_at: float,
          quick: bool) -> str:
    bag = tmp / "bag"
    load = [os.getloadavg()[0]]
    depth = [a for key, value in lossless_publishers(SIMULATOR_STREAMS, depth=SIM_DEPTH).items()
             for a in ("-p", f"{key}:={value}")]
    sim = _spawn([sys.executable, "-m", "viscobeam_ros.ros.simulator_node", "--ros-args",
                  "-p", f"rate_hz:={RATE_HZ}", "-p", f"beam.segments:={SEGMENTS}", *depth],
                 tmp / "simulator.log", env)
    rec = _spawn([sys.executable, "-m", "viscobeam_ros.ros.recorder_main", "-o", str(bag),
                  *RECORDER_ARGS], tmp / "recorder.log", env)
    soak = _Soak(domain, int((duration + 2 * STARTUP_TIMEOUT) * RATE_HZ))
    flood = None
    try:
        ready = soak.spin_until(lambda: soak.commands.get_subscription_count() >= 2
                                and soak.count > 100, STARTUP_TIMEOUT)
        if not ready:
            raise RuntimeError("the simulator and the recorder did not come up: "
                               + (tmp / "simulator.log").read_text()[-500:]
                               + (tmp / "recorder.log").read_text()[-500:])
        start = time.monotonic_ns()
        flood_ns = start + int(flood_at * NS)
        flood = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--flood",
                                  str(FLOOD_SECONDS), "--at", str(flood_ns)], env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        pids = {"simulator": sim.pid, "recorder": rec.pid, "subscriber + commands":
                os.getpid()}
        cpu0 = {name: _cpu_seconds(pid) for name, pid in pids.items()}
        rss = {name: [] for name in pids}
        next_command = next_sample = start
        end = start + int(duration * NS)
        flood_wall = None
        while (now := time.monotonic_ns()) < end:
            if now >= next_command:
                soak.command()
                next_command += int(NS / COMMAND_HZ)
            if now >= next_sample:
                for name, pid in pids.items():
                    rss[name].append(_rss_bytes(pid))
                next_sample += int(SAMPLE_EVERY * NS)
            if flood_wall is None and now >= flood_ns:
                flood_wall = time.time_ns() - (now - flood_ns)
            soak.executor.spin_once(timeout_sec=min(0.005, max(0.0, (next_command - now) / NS)))
        wall = (time.monotonic_ns() - start) / NS
        cpu = {name: (_cpu_seconds(pid) - cpu0[name]) / wall for name, pid in pids.items()}
        flood_out, _ = flood.communicate(timeout=60)
        if "published" not in flood_out:
            raise RuntimeError(f"the flood publisher failed: {flood_out[-800:]}")
        flooded = int(flood_out.strip().split()[-1])
        refused = int(flood_out.split("refused ")[1].split()[0])
        soak.spin_until(lambda: False, 1.0)  # the last messages in flight
        sim_exit = _sigint_exit(sim)
        rec_exit = _sigint_exit(rec)
        load.append(os.getloadavg()[0])
        return _report(soak, rss, cpu, wall, (flooded, refused), flood_wall, bag, sim_exit,
                       rec_exit, load, duration, flood_at, quick)
    finally:
        for proc in (sim, rec, flood):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
        soak.close()


def _stamp_figures(stamps: np.ndarray) -> dict:
    unique = np.unique(stamps)
    expected = int((unique[-1] - unique[0]) // DT_NS) + 1
    steps = np.diff(unique) // DT_NS
    return {"received": int(stamps.size), "expected": expected,
            "missing": expected - int(unique.size), "duplicates": int(stamps.size - unique.size),
            "gaps": int(np.sum(steps > 1)), "largest_gap": int(steps.max() - 1) if steps.size
            else 0, "in_order": bool(np.all(np.diff(stamps) > 0))}


def _recovery(stamps: np.ndarray, recv: np.ndarray, flood_wall: int) -> dict:
    """Lag (receive - stamp) before, during and after the flood; when it is back: the end of
    the first :data:`RECOVERY_BIN` after the flood whose median lag is within
    :data:`RECOVERED_LAG` of the median of the 10 s before it (a constant offset -- the
    start-up between the stamps' origin and the schedule's anchor, the delivery -- cancels)."""
    lag = (recv - stamps) / NS
    flood_end = flood_wall + int(FLOOD_SECONDS * NS)
    before = lag[(recv >= flood_wall - 10 * NS) & (recv < flood_wall)]
    during = (recv >= flood_wall) & (recv < flood_end)
    base = float(np.median(before)) if before.size else math.nan
    back = math.nan
    edges = flood_end + np.arange(0, RECOVERY_WINDOW, RECOVERY_BIN) * NS
    for edge in edges.astype(np.int64):
        in_bin = lag[(recv >= edge) & (recv < edge + int(RECOVERY_BIN * NS))]
        if in_bin.size and np.median(in_bin) <= base + RECOVERED_LAG:
            back = (edge - flood_end) / NS + RECOVERY_BIN
            break
    after = (recv >= flood_end) & (recv < flood_end + 3 * NS)
    rate_after = math.nan
    if np.count_nonzero(after) > 1:
        s, r = stamps[after], recv[after]
        rate_after = (s[-1] - s[0]) / (r[-1] - r[0])
    rate_during = math.nan
    if np.count_nonzero(during) > 1:
        s, r = stamps[during], recv[during]
        rate_during = (s[-1] - s[0]) / (r[-1] - r[0])
    return {"base_lag": base, "max_lag": float(lag[during].max()) if during.any()
            else math.nan, "recovered_after": back, "rtf_3s_after": rate_after,
            "flood_ticks_rate": rate_during}


def _bag_counts(bag: Path) -> tuple[dict[str, int], int, list[float]]:
    """Messages per topic of the bag, the stamps missing within its ``joint_states`` span
    (the reader's own count) and where the gaps are (s after its first stamp)."""
    from viscobeam_ros.io.runs import read_run
    run = read_run(bag)
    t = np.asarray(run.t)
    where = t[1:][np.diff(t) > 1.5 / RATE_HZ] if t.size > 1 else t[:0]
    return ({topic: count for topic, (_, count) in run.topics.items()}, int(run.gaps),
            [float(v) for v in where[:10]])


def _lost_total(lost: str) -> int:
    """The sum of a ``"/a 3, /b 1"`` count list."""
    return sum(int(item.split()[-1]) for item in lost.split(",") if item.strip())


def _report(soak: _Soak, rss: dict, cpu: dict, wall: float, flood: tuple[int, int],
            flood_wall,
            bag: Path, sim_exit, rec_exit, load, duration: float, flood_at: float,
            quick: bool) -> str:
    flooded, refused = flood
    stamps, recv = soak.stamps, soak.recv
    figures = _stamp_figures(stamps)
    recovery = _recovery(stamps, recv, flood_wall) if flood_wall else {}
    counts, bag_missing, gaps_at = _bag_counts(bag)
    lost = recorded_losses(bag)
    diag = soak.diag[-1][1] if soak.diag else {}
    published = soak.sent + flooded
    bagged = counts.get("/motor/voltage", 0)
    growth = {}
    for name, samples in rss.items():
        values = [v for v in samples if v is not None]
        growth[name] = (values[-1] - values[0]) if len(values) > 1 else math.nan
    lines = [
        f"## Soak and load: `bench/bench_soak.py`{' (quick)' if quick else ''}",
        "",
        f"The simulator at {RATE_HZ} Hz (n = {SEGMENTS}, paced) for {duration:.0f} s with "
        f"the recorder recording its default topics with its defaults (keep-all "
        f"subscriptions) and the simulator's per-tick publishers with the depth "
        f"docs/recording.md recommends for lossless recording (`qos_overrides./TOPIC."
        f"publisher.depth:={SIM_DEPTH}`, {SIM_DEPTH / RATE_HZ:g} s at {RATE_HZ} Hz, instead "
        f"of the default 100), a subscriber counting every "
        f"`joint_states` stamp and a {COMMAND_HZ:.0f} Hz `motor/voltage` publisher in this "
        f"process, and a flood publisher (`motor/voltage` as fast as one Python process "
        f"can, reliable, keep-all: as fast as the slowest reliable reader, the recorder, "
        f"takes it) for {FLOOD_SECONDS:.0f} s from t = {flood_at:.0f} s; every process its "
        f"own, loopback discovery, a domain of their own. Load average {load[0]:.2f} at the "
        f"start, {load[-1]:.2f} at the end (a shared 2-core machine: other sessions' work "
        f"included).",
        "",
        table(["quantity", "measured", "goal", "verdict"], [
            ("`joint_states` received / expected from the stamps' span",
             f"{figures['received']} / {figures['expected']}", "all",
             "**met**" if figures["missing"] == 0 else "**missed**"),
            ("missing, duplicated, gaps (largest, ticks)",
             f"{figures['missing']}, {figures['duplicates']}, {figures['gaps']} "
             f"({figures['largest_gap']})", "0", ""),
            ("stamps in order", str(figures["in_order"]).lower(), "true", ""),
            ("overruns / slips (simulator diagnostics, whole run)",
             f"{diag.get('overruns_total', '-')} / {diag.get('slips_total', '-')} of "
             f"{diag.get('ticks', '-')} ticks (max lateness {diag.get('max_lateness_ms', '-')}"
             f" ms)", "counted", "reported"),
            ("commands published (100 Hz + flood) / in the bag",
             f"{soak.sent} + {flooded} = {published} / {bagged}", "equal",
             "**met**" if bagged == published else "**missed**"),
            ("flood publications refused by a full writer (not sent, not counted)",
             str(refused), "-", ""),
            ("messages the recorder counted lost (its bag's `custom_data` "
             f"`{LOST_KEY}`: sequence gaps, DDS message-lost status)", lost or "none",
             "equal to what the bag misses", "**met**" if _lost_total(lost) == bag_missing
             + (published - bagged) else "**missed**"),
            ("bag: messages per topic (the simulator publishes its three topics in every "
             "tick)", ", ".join(f"{t} {n}" for t, n in sorted(counts.items())), "-", ""),
            ("bag `joint_states`: messages, missing within its span",
             f"{counts.get('/joint_states', 0)}, {bag_missing}"
             + (f" (gaps at t = {', '.join(f'{v:.1f}' for v in gaps_at)} s of the bag; the "
                f"flood from {flood_at:.0f} s of the run)" if gaps_at else ""), "0 missing",
             "**met**" if bag_missing == 0 else "**missed**"),
            ("simulator lag behind its stamps: before / max during the flood",
             f"{fmt(recovery.get('base_lag', math.nan) * 1e3)} / "
             f"{fmt(recovery.get('max_lag', math.nan) * 1e3)} ms", "-", ""),
            ("ticks per wall second during the flood / in the 3 s after",
             f"{fmt(recovery.get('flood_ticks_rate', math.nan), 4)} / "
             f"{fmt(recovery.get('rtf_3s_after', math.nan), 4)} x real time", "1.0", ""),
            ("back at 1.0x real time after the flood (median lag of a "
             f"{RECOVERY_BIN * 1e3:.0f} ms bin within {RECOVERED_LAG * 1e3:.0f} ms of before)",
             f"{fmt(recovery.get('recovered_after', math.nan))} s", f"<= {TARGET_RECOVERY:g} s",
             "**met**" if recovery.get("recovered_after", math.inf) <= TARGET_RECOVERY
             else "**missed**"),
            ("SIGINT to exit: simulator / recorder (status)",
             f"{sim_exit[1]:.2f} s ({sim_exit[0]}) / {rec_exit[1]:.2f} s ({rec_exit[0]})",
             "exit 0", "**met**" if sim_exit[0] == 0 and rec_exit[0] == 0 else "**missed**"),
        ]),
        "",
        "Resident set size every 10 s (MB) and CPU (fraction of one core over the run):",
        "",
        table(["process", "CPU", "first", "last", "max", "growth", "goal", "verdict"], [
            (name, f"{cpu[name]:.2f}", *(fmt(v / 2 ** 20, 4) for v in (
                rss[name][0] or math.nan, rss[name][-1] or math.nan,
                max(v for v in rss[name] if v) if any(rss[name]) else math.nan)),
             fmt(growth[name] / 2 ** 20, 3), f"< {TARGET_RSS_GROWTH / 2 ** 20:.0f} MB",
             "**met**" if growth[name] < TARGET_RSS_GROWTH else "**missed**")
            for name in rss]),
        "",
        "RSS samples (MB): " + "; ".join(
            f"{name}: " + " ".join(fmt(v / 2 ** 20, 4) if v else "-" for v in samples)
            for name, samples in rss.items()),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one minute instead of ten")
    parser.add_argument("--flood", type=float, metavar="SECONDS",
                        help=argparse.SUPPRESS)  # the flood publisher's child mode
    parser.add_argument("--at", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.flood is not None:
        _flood(args.flood, args.at)
        return 0
    print(run(args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
