"""Targets of ``viscobeam identify`` (issue 24): a hidden "rig" recorded on the ROS graph
and identified from config/lab_arm.yaml, the coverage of its 95 % intervals over many noise
seeds on the sweep engine, the held-out fit, and the time to identify a 20 s bag.

The rig is the lab arm with E, eta, I_H, K_m and R changed by 12-20 % (the worked
example's ``RIG``, viscobeam_ros/studies/identification.py; in no config file).  It runs
in the simulator node (lock-step, the lab arm's sensors: quantised encoder, noisy strain
gauge and current, one tick of delay) driven by a PRBS from the exciter node (lock-step;
test/excitation_runs.py), recorded by the recorder process, and identified with the
``viscobeam identify`` process (timed, wall and CPU).  The
held-out run is a second graph recording with a chirp.  The coverage study fits :data:`SEEDS`
offline runs of the same rig and signal, one per noise seed (lock-step runs equal offline
ones sample for sample: test/e2e/test_lockstep_determinism.py), as tasks of
:func:`viscobeam_ros.sweep.engine.run_points`.

``python bench/bench_identify.py [--quick]`` prints the Markdown section; :func:`run` returns
it (``bench/run_all.py`` protocol, see ``bench/common.py``).
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import common

sys.path.insert(0, str(common.REPO_ROOT / "test"))
from excitation_runs import record_excitation, signal_parameters  # noqa: E402

from viscobeam_ros.identify.data import FitData  # noqa: E402
from viscobeam_ros.identify.fit import identify  # noqa: E402
from viscobeam_ros.io.config import find_config, load_config, render_config_yaml  # noqa: E402
from viscobeam_ros.model.system import ArmSystem  # noqa: E402
from viscobeam_ros.ros.domains import reserve_domain  # noqa: E402
from viscobeam_ros.sim.signals import Prbs  # noqa: E402
from viscobeam_ros.sim.simulator import simulate  # noqa: E402
from viscobeam_ros.studies.identification import RIG  # noqa: E402  (the worked example's)
from viscobeam_ros.sweep.engine import run_points  # noqa: E402
from viscobeam_ros.sweep.runner import Point  # noqa: E402

LAB = find_config("lab_arm.yaml")
KEYS = tuple(RIG)
#: Targets: relative error of each key, held-out fit (%) per channel, seconds to identify.
TOLERANCE = {"beam.youngs_modulus": 0.02, "beam.viscosity": 0.20, "hub.inertia": 0.02,
             "motor.torque_constant": 0.02, "motor.resistance": 0.02}
HELD_OUT = {"theta": 95.0, "tip": 85.0}
IDENTIFY_SECONDS = 60.0
COVERAGE = 0.90
#: The estimation signal: a PRBS of 3 V with 50 ms bits (the first mode, 2.96 Hz at the
#: start, is 6.8 bits long); the held-out one: a chirp of 2 V from 0.5 to 20 Hz.
AMPLITUDE, BIT = 3.0, 0.05
CHIRP = (2.0, 0.5, 20.0)
#: Simulated seconds of the estimation and held-out graph runs (full, quick).
DURATION = {False: 20.0, True: 3.0}
HELD_OUT_DURATION = {False: 5.0, True: 2.0}
#: Noise seeds of the coverage study and the seconds of each of its runs (full, quick).
SEEDS = {False: 50, True: 4}
COVERAGE_DURATION = 3.0
DT = 1e-3


def rig_parameters(seed: int = 11):
    """The rig with its sensors' noise seed."""
    return load_config(LAB).with_values(dict(RIG, **{"sensors.seed": seed}))


def coverage_task(points, duration: float) -> list[dict]:
    """A sweep task: per point (its value the noise seed), fit the offline rig run and say
    which keys' 95 % intervals cover the rig's value."""
    rows = []
    base = load_config(LAB)
    signal = Prbs(AMPLITUDE, BIT, duration, seed=1)
    for point in points:
        result = simulate(ArmSystem(rig_parameters(int(point.values[0]))), signal, duration,
                          DT)
        names = ("theta", "omega", "tip", "current")
        channels = {c: result.measured[f"measured_{c}"] for c in names}
        fit = identify(base, FitData(DT, result.column("voltage"), True, channels,
                                     f"seed {point.values[0]}"), KEYS)
        row = {"run": point.run}
        for estimate in fit.estimates[:len(KEYS)]:
            row[estimate.name] = estimate.low <= RIG[estimate.name] <= estimate.high
        row["scale"] = fit.scale
        rows.append(row)
    return rows


def _identify(bag: Path, out: Path, validate: Path) -> tuple[float, float, str]:
    """``viscobeam identify`` of ``bag`` as a process: wall s, CPU s, its stdout."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    script = Path(sys.executable).with_name("viscobeam")
    command = [str(script), "identify", str(bag), "--config", str(LAB), "--fit",
               ",".join(KEYS), "--output", str(out / "fitted.yaml"), "--report",
               str(out / "report.md")]
    wall, proc = common.timed(lambda: subprocess.run(
        command + (["--validate", str(validate)] if validate else []), capture_output=True,
        text=True, check=False))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"viscobeam identify failed: {proc.stderr.strip()}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), \
        proc.stdout


def run(quick: bool = False) -> str:
    """Measure and return the Markdown section."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                          str(common.REPO_ROOT / "config" / "fastdds_loopback.xml"))
    duration, held = DURATION[quick], HELD_OUT_DURATION[quick]
    load = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as tmp, reserve_domain() as reservation:
        tmp = Path(tmp)
        rig = tmp / "rig.yaml"
        rig.write_text(render_config_yaml(rig_parameters()))
        prbs = signal_parameters("prbs", amplitude=AMPLITUDE, bit_period=BIT, seed=1)
        recorded = record_excitation(reservation.domain, tmp, rig, prbs, duration,
                                     tmp / "estimation")
        rig.write_text(render_config_yaml(rig_parameters(12)))
        chirp = signal_parameters("chirp", amplitude=CHIRP[0], f_start=CHIRP[1],
                                  f_end=CHIRP[2])
        record_excitation(reservation.domain, tmp, rig, chirp, held, tmp / "held_out")
        wall, cpu, _ = _identify(tmp / "estimation", tmp, None)
        _, _, _ = _identify(tmp / "estimation", tmp, tmp / "held_out")
        fitted = load_config(tmp / "fitted.yaml").to_flat()
        report = (tmp / "report.md").read_text()
    load.append(os.getloadavg()[0])
    points = [Point(k, (100 + k,)) for k in range(SEEDS[quick])]
    coverage_wall, rows = common.timed(lambda: run_points(points, coverage_task,
                                                          COVERAGE_DURATION, batch=5))
    load.append(os.getloadavg()[0])
    fits = _report_fits(report)
    key_rows = []
    for key in KEYS:
        error = fitted[key] / RIG[key] - 1.0
        covered = sum(bool(r[key]) for r in rows) / len(rows)
        key_rows.append((f"`{key}`", common.fmt(RIG[key], 4), common.fmt(fitted[key], 6),
                         f"{error * 100:+.3f} %", f"{TOLERANCE[key] * 100:g} %",
                         "met" if abs(error) <= TOLERANCE[key] else "**missed**",
                         f"{covered:.2f}"))
    every = sum(all(r[k] for k in KEYS) for r in rows) / len(rows)
    per_key = sum(bool(r[k]) for r in rows for k in KEYS) / (len(rows) * len(KEYS))
    fit_rows = [(channel, f"{fits[channel][0]:.2f}", f"{fits[channel][1]:.2f}",
                 f">= {HELD_OUT[channel]:g}" if channel in HELD_OUT else "-",
                 ("met" if fits[channel][1] >= HELD_OUT[channel] else "**missed**")
                 if channel in HELD_OUT else "-") for channel in fits]
    return (
        "## Identification: a hidden rig recorded on the graph (`bench/bench_identify.py`)"
        "\n\n"
        f"The lab arm with E, eta, I_H, K_m and R changed by 12-20 % (in no config file), "
        f"run by the simulator node in lock-step through the lab arm's sensors, driven by a "
        f"PRBS of {AMPLITUDE:g} V with {BIT * 1e3:g} ms bits for {duration:g} s from the "
        f"exciter node (lock-step; test/excitation_runs.py), "
        f"recorded by the recorder process ({recorded['wall']:.0f} s of wall time for the "
        f"recording at this load), identified with `viscobeam identify` from "
        f"config/lab_arm.yaml (5 keys); held-out: a second graph recording, a chirp of "
        f"{CHIRP[0]:g} V from {CHIRP[1]:g} to {CHIRP[2]:g} Hz for {held:g} s with other "
        f"noise.  Coverage: {len(rows)} offline runs of {COVERAGE_DURATION:g} s of the same "
        f"rig and PRBS, one per noise seed, each fitted, on the sweep engine (`run_points`, "
        f"in this process; {coverage_wall:.0f} s).  Shared 2-core machine, load average "
        f"{load[0]:.1f} before, {load[1]:.1f} after the graph runs, {load[2]:.1f} after "
        f"the coverage study.\n\n"
        + common.table(("key", "rig", "identified", "error", "target", "verdict",
                        f"95 % interval covers (of {len(rows)} seeds)"), key_rows)
        + f"\n\nAll five intervals cover the rig in {every:.2f} of the seeds; a key's "
          f"interval covers its value in {per_key:.2f} of the key-seed pairs (target: at "
          f"least {COVERAGE:.2f}; "
          f"{'met' if per_key >= COVERAGE else '**missed**'}).\n\n"
        + common.table(("channel", "estimation fit %", "held-out fit %", "target",
                        "verdict"), fit_rows)
        + f"\n\nTime to identify the {duration:g} s bag at 1 kHz (5 keys; the "
          f"`viscobeam identify` process, reading the bag included): {wall:.1f} s wall, "
          f"{cpu:.1f} s CPU; target <= {IDENTIFY_SECONDS:g} s: "
          f"{'met' if wall <= IDENTIFY_SECONDS else '**missed**'}.\n")


def _report_fits(report: str) -> dict[str, tuple[float, float]]:
    """Estimation and validation fit per channel from the report's table."""
    out = {}
    section = report.split("## Fit per channel", 1)[1].split("##", 1)[0]
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0] in ("theta", "omega", "tip", "current"):
            out[cells[0]] = (float(cells[2]), float(cells[3]) if cells[3] != "-"
                             else float("nan"))
    return out


if __name__ == "__main__":
    print(run(quick="--quick" in sys.argv))
