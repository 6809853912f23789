"""Lock-step closed-loop speed: simulated seconds per wall second, PD and LQG, against the
paced run (docs/simulator.md, "Lock-step").

Each controller closes the loop around the soft arm through ROS, the simulator and the
controller as separate processes (loopback discovery, a reserved domain), with the runner
of the tests (``test/lockstep_runs.py``, so that the benchmark measures exactly what the
tests check): once in lock-step (simulator ``lockstep``, unpaced; controller ``lockstep``),
once paced (``real_time_factor`` 1, the controller on its timer).  Speed is the simulated
time between the first and the last recorded tick over the wall time between their
arrivals at a recorder process-side node.  The machine is shared: ratios within one run.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import common

sys.path.insert(0, str(common.REPO_ROOT / "test"))
from lockstep_runs import SOFT_ARM, lockstep_run  # noqa: E402

from viscobeam_ros.ros.domains import reserve_domain  # noqa: E402

#: Simulated seconds per run (full, quick).
DURATION = {False: 4.0, True: 1.0}
#: Runs per mode and controller (the median is reported).
REPEATS = {False: 3, True: 1}
CONTROLLERS = ("pd", "lqg")


def run(quick: bool = False) -> str:
    """Measure and return the Markdown section."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                          str(common.REPO_ROOT / "config" / "fastdds_loopback.xml"))
    duration = DURATION[quick]
    load = [os.getloadavg()[0]]
    speeds: dict[tuple[str, str], list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp, reserve_domain() as reservation:
        for _ in range(REPEATS[quick]):
            for kind in CONTROLLERS:
                for mode in ("lock-step", "paced"):
                    out = lockstep_run(kind, reservation.domain, Path(tmp), duration,
                                       ["-p", f"config_file:={SOFT_ARM}"],
                                       paced=mode == "paced")
                    speeds.setdefault((kind, mode), []).append(out["speed"])
    load.append(os.getloadavg()[0])
    rows = []
    for kind in CONTROLLERS:
        lock, paced = (common.median(speeds[kind, m]) for m in ("lock-step", "paced"))
        rows.append((kind.upper(), common.fmt(lock), common.fmt(paced),
                     common.fmt(lock / paced), ", ".join(common.fmt(v) for v in
                                                         speeds[kind, "lock-step"])))
    return (
        "## Lock-step closed loop: simulated s per wall s (`bench/bench_lockstep.py`)\n\n"
        f"Soft arm, 1 rad reference from t = 0, simulator at 1 kHz, controller at 100 Hz "
        f"(lock-step period 10 ticks), {duration:g} s simulated per run, "
        f"{REPEATS[quick]} run(s) per case, median; simulator, controller and a recording "
        f"node as three processes on the shared 2-core machine (load average "
        f"{load[0]:.2f} before, {load[1]:.2f} after, these runs included; other "
        f"sessions may share it).  "
        "Paced: `real_time_factor` 1, the controller on its timer (the baseline, 1 by "
        "design).  The lock-step run is also exact: it equals `viscobeam control` sample "
        "for sample (test/e2e/test_lockstep_determinism.py).\n\n"
        + common.table(("controller", "lock-step (sim s / wall s)", "paced", "ratio",
                        "lock-step runs"), rows)
        + "\n\nThe lock-step loop is bounded by the round trip simulator -> controller -> "
          "simulator every 10 ticks and by publishing 1000 sensor sets per simulated second "
          "from Python; it runs as fast as both allow, and never faster than the controller "
          "answers.\n")
