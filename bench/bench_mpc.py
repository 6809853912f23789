"""The constrained MPC's targets (issue 26): overshoot, settling and residual vibration
against the LQG's, the voltage bound at every sample, and the solve time per sample
(docs/control.md, "Constrained MPC").

Both controllers (default designs) close the loop offline around the soft arm
(``config/soft_arm.yaml``) for a 1 rad step and a 1 s minimum-jerk move, 4 s each, residual
window from 2 s.  The MPC's solves are timed per sample (wall clock and this thread's CPU
time, which leaves out what other processes took of the core on a shared machine); the
LQG's update per sample, timed in the same run, is the baseline of the ratio.
"""

from __future__ import annotations

import time

import numpy as np

import common

from viscobeam_ros.control.closed_loop import closed_loop, manoeuvre_metrics
from viscobeam_ros.control.controllers import make_controller
from viscobeam_ros.control.trajectory import MinimumJerk
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model.system import ArmSystem

SOFT_ARM = common.REPO_ROOT / "config" / "soft_arm.yaml"
#: Manoeuvre (rad), duration and residual window (s); the move's time (s).
TARGET, DURATION, RESIDUAL_FROM, MOVE_TIME = 1.0, 4.0, 2.0, 1.0
#: Targets: overshoot (fraction), solve time per sample as a fraction of the period.
MAX_OVERSHOOT = 0.005
SOLVE_FRACTION = 1.0 / 3.0
#: Repetitions of each manoeuvre (full, quick): the solve times of all are pooled.
REPEATS = {False: 3, True: 1}


def _timed_updates(controller) -> list[float]:
    """Wrap ``controller.update`` to record its wall time per sample, s."""
    times: list[float] = []
    update = controller.update

    def timed(t, measurement):
        start = time.perf_counter()
        voltage = update(t, measurement)
        times.append(time.perf_counter() - start)
        return voltage
    controller.update = timed
    return times


def run(quick: bool = False) -> str:
    """Measure and return the Markdown section."""
    params = load_config(SOFT_ARM)
    system = ArmSystem(params, drive="motor")
    metrics, updates, solves, cpu = {}, {"lqg": [], "mpc": []}, [], []
    fallbacks = failures = samples = 0
    limit = None
    for _ in range(REPEATS[quick]):
        for profile, reference in (("step", TARGET),
                                   (f"minimum-jerk {MOVE_TIME:g} s",
                                    MinimumJerk(0.0, TARGET, MOVE_TIME))):
            for kind in ("lqg", "mpc"):
                controller = make_controller(kind, params)
                times = _timed_updates(controller)
                result = closed_loop(system, controller, reference, DURATION)
                updates[kind] += times
                metrics[kind, profile] = manoeuvre_metrics(
                    result.t, result.theta, result.tip_deflection, result.voltage, TARGET,
                    RESIDUAL_FROM), float(np.max(np.abs(result.voltage)))
                if kind == "mpc":
                    solves += list(controller.mpc.solve_times())
                    cpu += list(controller.mpc.solve_times(cpu=True))
                    fallbacks += controller.mpc.fallbacks
                    failures += controller.mpc.failures
                    samples += len(times)
                    limit = controller.voltage_limit
                    period = controller.period
    rows = []
    for profile in ("step", f"minimum-jerk {MOVE_TIME:g} s"):
        for kind in ("lqg", "mpc"):
            m, peak = metrics[kind, profile]
            rows.append((kind.upper(), profile, f"{m.settling_time:.3f} s",
                         f"{100 * m.overshoot:.3g} %", f"{1e3 * m.tip_peak:.3g} mm",
                         f"{1e3 * m.residual_rms:.3g} mm", f"{peak:.4g} V"))
    step = {k: metrics[k, "step"][0] for k in ("lqg", "mpc")}
    p99_wall, p99_cpu = (float(np.percentile(v, 99)) for v in (solves, cpu))
    budget = SOLVE_FRACTION * period
    lqg_update = common.median(updates["lqg"])
    checks = [
        ("overshoot (step) <= 0.5 %", f"{100 * step['mpc'].overshoot:.3g} %",
         "**met**" if step["mpc"].overshoot <= MAX_OVERSHOOT else "**missed**"),
        ("settling (step) <= LQG's", f"{step['mpc'].settling_time:.3f} s vs "
         f"{step['lqg'].settling_time:.3f} s",
         "**met**" if step["mpc"].settling_time <= step["lqg"].settling_time else "**missed**"),
        ("residual tip RMS (step) <= LQG's", f"{1e3 * step['mpc'].residual_rms:.3g} mm vs "
         f"{1e3 * step['lqg'].residual_rms:.3g} mm",
         "**met**" if step["mpc"].residual_rms <= step["lqg"].residual_rms else "**missed**"),
        ("voltage within +-limit at every sample",
         f"peak {max(metrics['mpc', p][1] for p in ('step', f'minimum-jerk {MOVE_TIME:g} s')):.6g}"
         f" V, limit {limit:g} V",
         "**met**" if all(metrics["mpc", p][1] <= limit for p in
                          ("step", f"minimum-jerk {MOVE_TIME:g} s")) else "**missed**"),
        ("p99 solve time per sample < period / 3 (wall clock)",
         f"{1e3 * p99_wall:.3g} ms vs {1e3 * budget:.3g} ms",
         common.verdict(p99_wall, budget, higher_is_better=False)),
        ("the same, CPU time of the solving thread", f"{1e3 * p99_cpu:.3g} ms",
         common.verdict(p99_cpu, budget, higher_is_better=False)),
    ]
    return (
        "## Constrained MPC against the LQG (`bench/bench_mpc.py`)\n\n"
        f"Soft arm, offline closed loop at 100 Hz around the 1 kHz simulator, "
        f"{DURATION:g} s per run, residual window t >= {RESIDUAL_FROM:g} s, default designs "
        f"(MPC: horizon 20, OSQP at most 100 iterations per sample, no time limit). "
        f"{REPEATS[quick]} repetition(s) of each run; the solve times of "
        f"{len(solves)} samples pooled. Load average at the end "
        f"{__import__('os').getloadavg()[0]:.2g} (2 cores, shared).\n\n"
        + common.table(("controller", "reference", "settling (2 %)", "overshoot", "peak tip",
                        "residual tip RMS", "peak voltage"), rows)
        + "\n\n"
        + common.table(("target", "measured", "verdict"), checks)
        + f"\n\nMPC: {failures} failed solves of {samples} samples (iteration budget), each "
        f"commanded by the fallback ({fallbacks}: the last plan shifted or the LQR). Median "
        f"MPC solve {1e3 * common.median(solves):.3g} ms; median LQG update "
        f"{1e3 * lqg_update:.3g} ms (the same run): ratio "
        f"{common.median(updates['mpc']) / lqg_update:.3g} per sample.\n"
    )


if __name__ == "__main__":
    import sys
    print(run(quick="--quick" in sys.argv[1:]))
