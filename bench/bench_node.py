"""Benchmark of the simulator node: pacing, drift, CPU, command latency, top speed.

The simulator runs as its own process (``python -m viscobeam_ros.ros.simulator_node``, the code of
the installed ``simulator`` executable); this process is the separate subscriber that
measures it.  Both keep DDS on the loopback interface in a ROS domain of their own.

``python bench/bench_node.py [--quick]`` prints a Markdown section; :func:`run` returns it
(``bench/run_all.py`` collects the sections into ``docs/benchmarks.md``).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import time
from contextlib import contextmanager

import numpy as np

#: Targets of issue 3.
TARGET_RATE_ERROR = 0.005      # mean rate within 0.5 % of the nominal rate
TARGET_P99_PERIOD = 1.5e-3     # s
TARGET_DRIFT = 1.0e-3          # s per minute
TARGET_CPU = 0.5               # fraction of one core, n = 8
TARGET_LATENCY_TICKS = 2
TARGET_RTF_UNPACED = 20.0      # with real_time_factor 0, n = 8

RATE_HZ = 1000
SEGMENTS = 8
#: Seconds of paced running measured (full run / --quick).
PACED_SECONDS = (60.0, 10.0)
#: Seconds of unpaced (real_time_factor 0) running measured.
UNPACED_SECONDS = (10.0, 5.0)
#: Command-latency trials.
LATENCY_TRIALS = (30, 10)
#: Window at each end of the paced run over which the stamp offset is averaged, s.
DRIFT_WINDOW = 2.0
NS = 1_000_000_000
#: Outputs the paced run subscribes to (all of them, so that all are published).
ALL_OUTPUTS = ("joint_states", "tip_deflection", "motor/current", "beam/deflection",
               "beam/marker", "/clock")
#: Unpaced cases: name -> outputs subscribed.
UNPACED_CASES = {"no output subscribers": (), "joint_states + /clock subscribed":
                 ("joint_states", "/clock")}


def _domain_id() -> int:
    """A domain id outside the tests' range 1..200 (conftest.py), distinct per process."""
    return 201 + os.getpid() % 31


def _environment() -> tuple[int, dict[str, str]]:
    """A domain of this benchmark's own and the environment of its processes (loopback
    discovery); this process's environment is set to the same."""
    domain = _domain_id()
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    return domain, dict(os.environ)


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` (and its finished children), s."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return sum(int(f) for f in fields[11:15]) / os.sysconf("SC_CLK_TCK")


class _Probe:
    """Subscriber side: joint_states receive times and stamps, diagnostics, commands."""

    def __init__(self, domain: int, outputs: tuple[str, ...]) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64
        from std_srvs.srv import Trigger

        self.rclpy = rclpy
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("viscobeam_bench_probe", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.recv: list[int] = []
        self.stamps: list[int] = []
        self.effort: list[float] = []
        self.diag: list[dict[str, str]] = []
        self.Float64 = Float64
        self.Trigger = Trigger
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState as Profile
        from visualization_msgs.msg import Marker

        # The node skips the topics nobody subscribes to: subscribe to the ``outputs``.
        self.others = 0
        for msg_type, topic in ((Float64, "tip_deflection"), (Float64, "motor/current"),
                                (Profile, "beam/deflection"), (Marker, "beam/marker"),
                                (Clock, "/clock")):
            if topic in outputs:
                self.node.create_subscription(msg_type, topic, self._on_other, 100)
        if "joint_states" in outputs:
            self.node.create_subscription(JointState, "joint_states", self._on_joint, 100)
        self.node.create_subscription(DiagnosticArray, "diagnostics", self._on_diag, 10)
        self.pub = self.node.create_publisher(Float64, "motor/voltage", 10)
        self.reset = self.node.create_client(Trigger, "viscobeam_simulator/reset")

    def _on_joint(self, msg) -> None:
        self.recv.append(time.monotonic_ns())
        self.stamps.append(msg.header.stamp.sec * NS + msg.header.stamp.nanosec)
        self.effort.append(msg.effort[0])

    def _on_other(self, msg) -> None:
        self.others += 1

    def _on_diag(self, msg) -> None:
        self.diag.append({kv.key: kv.value for kv in msg.status[0].values})

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def clear(self) -> None:
        self.recv, self.stamps, self.effort, self.diag = [], [], [], []

    def call_reset(self) -> None:
        future = self.reset.call_async(self.Trigger.Request())
        self.executor.spin_until_future_complete(future, timeout_sec=5.0)
        if not future.done():
            raise RuntimeError("~/reset did not answer within 5 s")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _start_simulator(env: dict, **params) -> subprocess.Popen:
    """The simulator node as ``python -m``, in the tree ``env``'s ``PYTHONPATH`` names if it
    names one: ``-m`` puts the working directory first on ``sys.path``, and the bench's own
    would shadow the tree under comparison (bench_speed, bench_startup)."""
    args = [sys.executable, "-m", "viscobeam_ros.ros.simulator_node", "--ros-args"]
    for key, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else repr(value)
        args += ["-p", f"{key}:={text}"]
    first = env.get("PYTHONPATH", "").split(os.pathsep)[0]
    tree = first if first and os.path.isdir(os.path.join(first, "viscobeam_ros")) else None
    return subprocess.Popen(args, env=env, cwd=tree, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _paced(probe: _Probe, proc: subprocess.Popen, seconds: float) -> dict:
    """Rate, periods, drift and CPU over ``seconds``."""
    if not probe.spin_until(lambda: len(probe.recv) > 100, 30.0):
        raise RuntimeError("no joint_states from the simulator within 30 s")
    probe.spin_for(1.0)  # let start-up transients pass
    probe.clear()
    cpu0, wall0 = _cpu_seconds(proc.pid), time.monotonic()
    probe.spin_for(seconds)
    cpu = (_cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)
    diag = probe.diag[1:] or probe.diag   # the first window may straddle the start
    recv = np.array(probe.recv, dtype=np.int64)
    stamps = np.array(probe.stamps, dtype=np.int64)
    periods = np.diff(recv) / NS
    span = (recv[-1] - recv[0]) / NS
    ticks = (stamps[-1] - stamps[0]) * RATE_HZ / NS
    offset = (recv - stamps) / NS
    t = (recv - recv[0]) / NS
    # The smallest offset of a window is the delivery latency without any backlog: queueing
    # (in the subscriber or after a stall) only adds to it.
    early = offset[t <= DRIFT_WINDOW].min()
    late = offset[t >= t[-1] - DRIFT_WINDOW].min()
    mid_span = t[-1] - DRIFT_WINDOW
    result = {
        "seconds": span, "received": recv.size, "ticks": ticks,
        # ticks over the wall time they took, the wall span corrected by the change of the
        # delivery latency (the same robust minima as the drift)
        "rate": (recv.size - 1) / span,
        "tick_rate": ticks / ((stamps[-1] - stamps[0]) / NS + late - early),
        "p50": np.percentile(periods, 50), "p99": np.percentile(periods, 99),
        "max": periods.max(), "drift_per_min": (late - early) / mid_span * 60.0,
        "cpu": cpu,
        "loop_p99": np.median([float(d["period_p99_ms"]) for d in diag]) / 1e3,
        "busy": np.median([float(d["tick_busy_mean_ms"]) for d in diag]) / 1e3,
        "overruns": int(diag[-1]["overruns_total"]) - int(diag[0]["overruns_total"]),
        "slips": int(diag[-1]["slips_total"]),
    }
    return result


def _latency(probe: _Probe, trials: int) -> dict:
    """Command latency: ticks (by stamps) and wall time from publication to the first
    ``joint_states`` reflecting the command; also the node's tick busy time meanwhile."""
    if not probe.spin_until(lambda: len(probe.recv) > 100, 30.0):
        raise RuntimeError("no joint_states from the simulator within 30 s")
    probe.diag.clear()
    ticks, wall = [], []
    for _ in range(trials):
        probe.call_reset()
        probe.spin_until(lambda: probe.effort and probe.effort[-1] == 0.0, 2.0)
        probe.spin_for(0.05)
        seen = probe.stamps[-1]
        n_before = len(probe.stamps)
        sent = time.monotonic_ns()
        probe.pub.publish(probe.Float64(data=1.0))
        probe.spin_until(lambda: any(e != 0.0 for e in probe.effort[n_before:]), 2.0)
        first = next(i for i in range(n_before, len(probe.effort)) if probe.effort[i] != 0.0)
        ticks.append(round((probe.stamps[first] - seen) * RATE_HZ / NS))
        wall.append((probe.recv[first] - sent) / NS)
        probe.pub.publish(probe.Float64(data=0.0))
    probe.spin_until(lambda: len(probe.diag) > 1, 3.0)
    return {"ticks": np.array(ticks), "wall": np.array(wall),
            "busy": np.median([float(d["tick_busy_mean_ms"]) for d in probe.diag]) / 1e3}


def _unpaced(probe: _Probe, seconds: float) -> dict:
    """Real-time factor from the node's diagnostics (median of its 1 s windows) and, when
    ``joint_states`` is subscribed, from the stamps received."""
    if not probe.spin_until(lambda: len(probe.diag) > 1, 30.0):
        raise RuntimeError("no diagnostics from the simulator within 30 s")
    probe.clear()
    probe.spin_for(seconds)
    result = {"rtf_node": float(np.median([float(d["real_time_factor_achieved"])
                                           for d in probe.diag])),
              "received": len(probe.recv), "rtf": math.nan}
    if len(probe.recv) > 1:
        span = (probe.recv[-1] - probe.recv[0]) / NS
        result["rtf"] = (probe.stamps[-1] - probe.stamps[0]) / NS / span
    return result


def run(quick: bool = False) -> str:
    """Run the benchmark; return a Markdown section (heading, how measured, table)."""
    k = 1 if quick else 0
    domain, env = _environment()
    load = [os.getloadavg()[0]]
    common = {"rate_hz": RATE_HZ, "beam.segments": SEGMENTS}
    with _simulator(env, command_timeout=0.0, marker_rate_hz=30.0, **common) as proc:
        with _probe(domain, ALL_OUTPUTS) as probe:
            paced = _paced(probe, proc, PACED_SECONDS[k])
        with _probe(domain, ("joint_states",)) as probe:
            paced["latency"] = _latency(probe, LATENCY_TRIALS[k])
    unpaced = {}
    for name, outputs in UNPACED_CASES.items():
        with _probe(domain, outputs) as probe, \
                _simulator(env, real_time_factor=0.0, publish_clock=True, **common):
            unpaced[name] = _unpaced(probe, UNPACED_SECONDS[k])
    load.append(os.getloadavg()[0])
    return _report(paced, unpaced, quick, load)


@contextmanager
def _probe(domain: int, outputs: tuple[str, ...]):
    probe = _Probe(domain, outputs)
    try:
        yield probe
    finally:
        probe.close()


@contextmanager
def _simulator(env: dict, **params):
    proc = _start_simulator(env, **params)
    try:
        yield proc
    finally:
        _stop(proc)


def _report(p: dict, unpaced: dict, quick: bool, load: list[float]) -> str:
    lat = p["latency"]["ticks"]
    lat_ms = p["latency"]["wall"] * 1e3
    rate_err = abs(p["tick_rate"] - RATE_HZ) / RATE_HZ
    rows = [
        ("mean rate: ticks per wall second (stamps, latency-corrected)",
         f"{p['tick_rate']:.2f} Hz",
         f"within {TARGET_RATE_ERROR:.1%} of {RATE_HZ} Hz",
         f"error {rate_err:.3%} = {rate_err / TARGET_RATE_ERROR:.2f} x allowed"),
        ("joint_states received per second", f"{p['rate']:.2f} Hz", "-",
         f"{1 - p['received'] / (p['ticks'] + 1):.2%} of the ticks not delivered"),
        ("period p50 (subscriber)", f"{p['p50'] * 1e3:.3f} ms", "-", "-"),
        ("period p99 (subscriber)", f"{p['p99'] * 1e3:.3f} ms",
         f"<= {TARGET_P99_PERIOD * 1e3:g} ms", f"{p['p99'] / TARGET_P99_PERIOD:.2f} x target"),
        ("period max (subscriber)", f"{p['max'] * 1e3:.2f} ms", "-", "-"),
        ("period p99 (node loop, median of its 1 s windows)", f"{p['loop_p99'] * 1e3:.3f} ms",
         f"<= {TARGET_P99_PERIOD * 1e3:g} ms",
         f"{p['loop_p99'] / TARGET_P99_PERIOD:.2f} x target"),
        ("tick busy time (step + 5 publications, median)", f"{p['busy'] * 1e3:.3f} ms",
         "-", f"{p['busy'] * RATE_HZ:.0%} of the period"),
        ("overruns / slips (node, measured window)", f"{p['overruns']} / {p['slips']}",
         "counted, reported", f"{p['overruns'] / p['ticks']:.2%} of ticks"),
        ("sim-vs-wall drift", f"{p['drift_per_min'] * 1e3:+.3f} ms/min",
         f"<= {TARGET_DRIFT * 1e3:g} ms/min",
         f"{abs(p['drift_per_min']) / TARGET_DRIFT:.2f} x target"),
        ("simulator process CPU", f"{p['cpu']:.1%} of one core",
         f"<= {TARGET_CPU:.0%}", f"{p['cpu'] / TARGET_CPU:.2f} x target"),
        ("command latency (ticks) median / max", f"{np.median(lat):.0f} / {lat.max()}",
         f"<= {TARGET_LATENCY_TICKS}",
         f"{np.mean(lat <= TARGET_LATENCY_TICKS):.0%} of {lat.size} trials within"),
        ("command latency, wall time publish -> receive, median / max",
         f"{np.median(lat_ms):.2f} / {lat_ms.max():.2f} ms", "-",
         f"{np.median(lat_ms) * RATE_HZ / 1e3:.1f} periods"),
        ("tick busy time, only joint_states subscribed (median)",
         f"{p['latency']['busy'] * 1e3:.3f} ms", "-",
         f"{p['latency']['busy'] * RATE_HZ:.0%} of the period"),
    ]
    for name, u in unpaced.items():
        rows.append((f"real-time factor, real_time_factor 0, {name} (node diagnostics)",
                     f"{u['rtf_node']:.1f} x", f">= {TARGET_RTF_UNPACED:g} x",
                     f"{u['rtf_node'] / TARGET_RTF_UNPACED:.2f} x target"))
        if not math.isnan(u["rtf"]):
            rows.append((f"same, from received stamps ({u['received']} messages)",
                         f"{u['rtf']:.1f} x", "-", "-"))
    how = (
        f"How measured: the simulator (`python -m viscobeam_ros.ros.simulator_node`, n = "
        f"{SEGMENTS}, {RATE_HZ} Hz, marker 30 Hz) runs in its own process; this benchmark's "
        f"process subscribes to `joint_states` and records the receive time "
        f"(`CLOCK_MONOTONIC`) and stamp of every message for {p['seconds']:.0f} s "
        f"({p['received']} messages). Periods are differences of receive times, so they "
        f"include the subscriber's own scheduling jitter. Drift is the change of the smallest "
        f"receive-time-minus-stamp offset (pure delivery latency; queueing only adds to it) "
        f"from the first to the last {DRIFT_WINDOW:g} s, per minute. CPU is the simulator's "
        f"user+system time from `/proc` over the same window. Latency (then, same "
        f"simulator, this process subscribed to `joint_states` only so that its own backlog "
        f"does not count): "
        f"`~/reset`, then 1 V is published; ticks from the newest stamp seen at publication "
        f"to the first `joint_states` with non-zero effort (hub torque), and the wall time "
        f"from publication to its reception, {lat.size} trials. Unpaced: "
        f"`real_time_factor` 0 with `publish_clock`, "
        f"simulated over wall seconds as the node reports it (median of its 1 s windows), "
        f"once with no subscriber to the per-tick outputs (the node skips them: pure "
        f"simulation speed) and once with this process subscribed to `joint_states` and "
        f"`/clock` (it cannot keep up; the publisher does not wait for it). "
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python "
        f"{platform.python_version()}, load average {load[0]:.2f} before and {load[1]:.2f} "
        f"after{'; quick run' if quick else ''}. Wall-clock numbers vary with the machine's "
        f"load; they are never asserted in tests.")
    table = ["| quantity | measured | target | relative |", "|---|---|---|---|"]
    table += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    return "\n".join(["## Simulator node (`bench/bench_node.py`)", "", how, "", *table, ""])


# -- the loop-design study (docs/simulator.md, "How the loop is driven") -----------------------
#: Loop variants compared by ``--loop-study``.
LOOP_VARIANTS = ("sleep", "timer", "thread", "thread+switch")


def _loop_variant(variant: str, seconds: float) -> dict:
    """Run one 1 kHz loop variant in this process; statistics of its tick start times."""
    import threading  # noqa: F401  (the thread variants run the node's own loop thread)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    import viscobeam_ros.ros.simulator_node as sn
    from viscobeam_ros.rig.loop_stats import LoopStats
    from viscobeam_ros.model.parameters import ArmParameters
    from viscobeam_ros.sim.simulator import Simulator
    from viscobeam_ros.model.system import ArmSystem

    if variant == "thread+switch":
        sys.setswitchinterval(sn.SWITCH_INTERVAL)
    starts: list[int] = []
    cpu0 = time.process_time()
    if variant == "sleep":  # the floor: absolute deadlines, no ROS at all
        first = time.monotonic_ns() + NS // RATE_HZ
        for k in range(int(seconds * RATE_HZ)):
            remaining = (first + k * NS // RATE_HZ - time.monotonic_ns()) / NS
            if remaining > 0:
                time.sleep(remaining)
            starts.append(time.monotonic_ns())
    else:
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
        executor = SingleThreadedExecutor(context=ctx)
        if variant == "timer":  # the tick's work in an rclpy timer callback
            node = rclpy.create_node("timer_variant", context=ctx)
            sim = Simulator(ArmSystem(ArmParameters()), 1.0 / RATE_HZ)
            lay = sim.system.layout
            joint = node.create_publisher(JointState, "joint_states", 10)
            floats = [node.create_publisher(Float64, t, 10)
                      for t in ("tip_deflection", "motor/current")]
            profile = node.create_publisher(JointState, "beam/deflection", 10)
            u = np.array([1.0, 0.0])

            def tick():
                starts.append(time.monotonic_ns())
                x = sim.step(u)
                joint.publish(JointState(name=["hub"], position=[x[lay.theta]],
                                         velocity=[x[lay.omega]], effort=[x[0]]))
                for pub in floats:
                    pub.publish(Float64(data=float(x[0])))
                profile.publish(JointState(position=[0.0, *x[lay.w]]))

            node.create_timer(1.0 / RATE_HZ, tick)
            node.create_subscription(Float64, "motor/voltage", lambda msg: None, 10)
        else:  # the node itself: dedicated thread, absolute deadlines
            original = LoopStats.record

            def record(self, start, busy):
                starts.append(start)
                original(self, start, busy)

            LoopStats.record = record
            node = sn.SimulatorNode(context=ctx, parameter_overrides=[
                Parameter("command_timeout", value=0.0)])
        executor.add_node(node)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=sn.IDLE_POLL)
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=ctx)
    cpu = (time.process_time() - cpu0) / seconds
    s = np.array(starts[RATE_HZ // 5:], dtype=np.int64)  # skip the start-up transient
    periods = np.diff(s) / NS
    return {"rate": (s.size - 1) / ((s[-1] - s[0]) / NS), "p50": np.percentile(periods, 50),
            "p99": np.percentile(periods, 99), "max": periods.max(), "cpu": cpu}


def _controller_load(domain: int, seconds: float) -> None:
    """A second process like a controller: subscribes joint_states, commands at 50 Hz."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("study_controller", context=ctx)
    node.create_subscription(JointState, "joint_states", lambda msg: None, 10)
    pub = node.create_publisher(Float64, "motor/voltage", 10)
    node.create_timer(0.02, lambda: pub.publish(Float64(data=1.0)))
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    rclpy.try_shutdown(context=ctx)


def loop_study(seconds: float = 10.0, repeats: int = 2) -> str:
    """Compare the loop variants, interleaved, each with a controller-like second process."""
    rows = ["| variant | load | ticks per wall s | period p50 | p99 | max | CPU |",
            "|---|---|---|---|---|---|---|"]
    for _ in range(repeats):
        for variant in LOOP_VARIANTS:
            env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                       ROS_DOMAIN_ID=str(_domain_id()))
            me = [sys.executable, os.path.abspath(__file__)]
            load = subprocess.Popen([*me, "--controller-load", str(seconds + 3)], env=env)
            out = subprocess.run([*me, "--loop-variant", variant, str(seconds)], env=env,
                                 capture_output=True, text=True, check=True).stdout
            load.wait()
            r = dict(zip(("rate", "p50", "p99", "max", "cpu"), map(float, out.split())))
            rows.append(f"| {variant} | {os.getloadavg()[0]:.2f} | {r['rate']:.2f} | "
                        f"{r['p50'] * 1e3:.3f} ms | {r['p99'] * 1e3:.2f} ms | "
                        f"{r['max'] * 1e3:.1f} ms | {r['cpu']:.0%} |")
    return "\n".join(rows) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"{PACED_SECONDS[1]:g} s paced instead of {PACED_SECONDS[0]:g} s")
    parser.add_argument("--loop-study", action="store_true",
                        help="compare loop designs (bare sleep, rclpy timer, the node's "
                             "thread) instead")
    parser.add_argument("--loop-variant", nargs=2, metavar=("VARIANT", "SECONDS"),
                        help=argparse.SUPPRESS)
    parser.add_argument("--controller-load", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.loop_variant:
        r = _loop_variant(args.loop_variant[0], float(args.loop_variant[1]))
        print(" ".join(repr(float(r[k])) for k in ("rate", "p50", "p99", "max", "cpu")))
    elif args.controller_load:
        _controller_load(int(os.environ["ROS_DOMAIN_ID"]), args.controller_load)
    elif args.loop_study:
        print(loop_study(seconds=3.0 if args.quick else 10.0))
    else:
        print(run(quick=args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
