"""Benchmark: input shaping on the soft arm and the shapers' insensitivity (issue 26).

Two measurements, both in one run:

* PD alone against PD + ZV, ZVD, EI and 2-hump EI (designed on the model's first mode) on
  the soft arm (``config/soft_arm.yaml``), a 1 rad step: residual tip vibration (RMS and
  peak over ``t >= RESIDUAL_FROM``), settling time, peak tip deflection and voltage; the
  target: PD + ZVD leaves >= 10x less residual vibration for no more than one period of the
  first mode added to the settling time.  The cost of shaping: the wall time of the shaped
  closed loop over the unshaped one's, same run, median of ``REPEATS``.
* The band where each undamped shaper's residual vibration stays under 5 %, measured in the
  time domain (an oscillator driven by the shaped step, integrated by ``solve_ivp``, the
  residual amplitude from its final state, edges by bisection on the frequency) against the closed
  form (:func:`~viscobeam_ros.control.shaping.closed_form_insensitivity`); the target:
  within 1 %.  And the same band of the damped shaper (soft arm's 1.6 %), measured against
  the library's numeric band (no closed form there).

    python bench/bench_shaping.py [--quick]

or ``bench/run_all.py --only shaping`` (writes its section of docs/benchmarks.md).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402  (bench/ helper, found through sys.path)
from common import fmt, table  # noqa: E402

from viscobeam_ros.control.closed_loop import closed_loop, manoeuvre_metrics  # noqa: E402
from viscobeam_ros.control.controllers import make_controller  # noqa: E402
from viscobeam_ros.control.shaping import (DEFAULT_TOLERANCE, ShaperMode,  # noqa: E402
                                           closed_form_insensitivity, design,
                                           shaper_for_model)
from viscobeam_ros.io.config import load_config  # noqa: E402
from viscobeam_ros.model.system import ArmSystem  # noqa: E402

SOFT_ARM = common.REPO_ROOT / "config" / "soft_arm.yaml"
KINDS = ("zv", "zvd", "ei", "ei2")
#: The manoeuvre: 1 rad step, simulated length and residual window (s), simulator step (s).
TARGET, DURATION, RESIDUAL_FROM, DT = 1.0, 5.0, 2.0, 1e-3
#: Repeats of the timed closed loops (median), after a warm-up run of this length (s).
REPEATS = 3
WARM_UP = 0.1
#: The issue's targets.
RESIDUAL_FACTOR_TARGET = 10.0
BAND_AGREEMENT_TARGET = 0.01
#: Time-domain measurement of the residual: periods simulated after the last impulse, the
#: integrator's tolerances (its error ~1e-10 of the unit step, far below the 5 % crossed),
#: bisection steps per edge (2^-30 of a bracket of ~0.02 f: 2e-11 f).
PERIODS = 2
RTOL, ATOL = 1e-11, 1e-13
BISECTIONS = 30
#: The soft arm's first-mode damping (for the damped band), and the ``--quick`` settings.
SOFT_DAMPING = 0.016
QUICK = {"DURATION": 3.0, "REPEATS": 1, "BISECTIONS": 12}


def manoeuvres(duration: float, repeats: int) -> list[dict]:
    """PD alone and with each shaper: metrics and the median wall time of the loop."""
    params = load_config(SOFT_ARM)
    system = ArmSystem(params)
    # compile the kernels before anything is timed (numba's first call)
    closed_loop(system, make_controller("pd", params), TARGET, WARM_UP, DT)
    rows = []
    for kind in ("none",) + KINDS:
        shaper = shaper_for_model(params, kind)

        def run():
            controller = make_controller("pd", params)
            controller.set_shaper(shaper)
            return closed_loop(system, controller, TARGET, duration, DT)
        times, result = common.repeat_timed(run, repeats)
        metrics = manoeuvre_metrics(result.t, result.theta, result.tip_deflection,
                                    result.voltage, TARGET, RESIDUAL_FROM)
        rows.append({"kind": kind, "metrics": metrics, "wall": common.median(times),
                     "duration": 0.0 if shaper is None else shaper.duration,
                     "period": 1.0 / shaper_for_model(params, "zv").modes[0].frequency_hz})
    return rows


def simulated_residual(shaper, frequency_hz: float, damping: float) -> float:
    """Residual amplitude of ``x'' + 2 zeta w x' + w^2 x = w^2 u`` after the shaped unit step
    ``u`` (constant between impulses), over the unshaped step's: integrated numerically
    (``solve_ivp``, DOP853) segment by segment, the amplitude from the final state."""
    w = 2 * math.pi * frequency_hz
    wd = w * math.sqrt(1 - damping ** 2)
    x = np.zeros(2)
    level = 0.0
    ends = list(shaper.times[1:]) + [shaper.duration + PERIODS * 2 * math.pi / wd]
    for start, end, amp in zip(shaper.times, ends, shaper.amplitudes):
        level += amp

        def rhs(_t, y, u=level):
            return [y[1], w * w * (u - y[0]) - 2 * damping * w * y[1]]
        if end > start:
            x = solve_ivp(rhs, (start, end), x, method="DOP853", rtol=RTOL,
                          atol=ATOL).y[:, -1]
    e, rate = x[0] - 1.0, x[1]
    amplitude = math.hypot(e, (rate + damping * w * e) / wd) * math.exp(
        damping * w * (ends[-1] - shaper.duration))
    # the unshaped unit step leaves amplitude 1 / sqrt(1 - zeta^2) at its start
    return amplitude * math.sqrt(1 - damping ** 2)


def measured_band(shaper, damping: float, bisections: int,
                  guess: tuple[float, float]) -> tuple[float, float]:
    """Band edges (Hz) where :func:`simulated_residual` crosses the tolerance, by bisection from
    brackets around ``guess`` (+-10 % of each edge)."""
    edges = []
    f0 = shaper.modes[0].frequency_hz
    for edge in guess:
        inside, outside = f0 + 0.9 * (edge - f0), f0 + 1.1 * (edge - f0)
        for _ in range(bisections):
            middle = 0.5 * (inside + outside)
            if simulated_residual(shaper, middle, damping) > shaper.tolerance:
                outside = middle
            else:
                inside = middle
        edges.append(0.5 * (inside + outside))
    return edges[0], edges[1]


def bands(bisections: int) -> list[dict]:
    rows = []
    for kind in KINDS:
        undamped = design(kind, [ShaperMode(1.0, 0.0)], DEFAULT_TOLERANCE)
        closed = closed_form_insensitivity(kind, DEFAULT_TOLERANCE)
        measured = measured_band(undamped, 0.0, bisections, closed)
        damped = design(kind, [ShaperMode(1.0, SOFT_DAMPING)], DEFAULT_TOLERANCE)
        numeric = damped.insensitivity()
        measured_damped = measured_band(damped, SOFT_DAMPING, bisections, numeric)
        rows.append({"kind": kind, "closed": closed, "measured": measured, "numeric": numeric,
                     "measured_damped": measured_damped})
    return rows


def _width(band: tuple[float, float]) -> float:
    return band[1] - band[0]


def _edge_error(measured: tuple[float, float], reference: tuple[float, float]) -> float:
    """The larger edge difference as a fraction of the reference band's width."""
    return max(abs(m - r) for m, r in zip(measured, reference)) / _width(reference)


def report(runs: list[dict], band_rows: list[dict], duration: float, repeats: int,
           quick: bool) -> str:
    base = runs[0]
    base_m, base_wall = base["metrics"], base["wall"]
    lines = ["## Input shaping on the soft arm (`bench/bench_shaping.py`)", ""]
    if quick:
        lines += ["*Quick run: shorter, fewer samples; numbers not representative.*", ""]
    lines += [f"PD (the defaults) alone and with each shaper on the model's first mode "
              f"({1 / base['period']:.4g} Hz, period {base['period']:.4g} s), a "
              f"{TARGET:g} rad step, {duration:g} s at dt = {DT * 1e3:g} ms; residual "
              f"vibration over t >= {RESIDUAL_FROM:g} s; wall time of the closed loop over "
              f"PD alone's, same run, median of {repeats}.", ""]
    rows = []
    for r in runs:
        m = r["metrics"]
        added = m.settling_time - base_m.settling_time
        rows.append([("PD" if r["kind"] == "none" else f"PD + {r['kind'].upper()}"),
                     fmt(r["duration"]), fmt(m.settling_time), fmt(added),
                     fmt(1e3 * m.tip_peak), fmt(1e3 * m.residual_rms),
                     fmt(base_m.residual_rms / m.residual_rms), fmt(1e3 * m.residual_peak),
                     fmt(m.voltage_peak), fmt(r["wall"] / base_wall)])
    lines.append(table(["controller", "shaper s", "settling s", "added s", "tip peak mm",
                        "residual RMS mm", "RMS reduction", "residual peak mm", "peak V",
                        "wall / PD"], rows))
    zvd = next(r for r in runs if r["kind"] == "zvd")
    factor = base_m.residual_rms / zvd["metrics"].residual_rms
    added = zvd["metrics"].settling_time - base_m.settling_time
    lines += ["", f"Target: PD + ZVD >= {RESIDUAL_FACTOR_TARGET:g}x less residual tip RMS: "
              f"{fmt(factor)}x, {common.verdict(factor, RESIDUAL_FACTOR_TARGET)}; settling "
              f"time added {fmt(added)} s for at most one period {fmt(base['period'])} s: "
              f"{common.verdict(added, base['period'], higher_is_better=False)}.", ""]
    lines += [f"Insensitivity: the band of mode frequencies (fraction of the design "
              f"frequency) where the residual vibration stays <= "
              f"{100 * DEFAULT_TOLERANCE:g} %, measured in the time domain (the oscillator "
              f"integrated by scipy's solve_ivp, DOP853, rtol {RTOL:g}; edges by bisection) "
              f"against the undamped closed form, and for damping "
              f"{SOFT_DAMPING:g} against the library's numeric band.", ""]
    rows, worst = [], 0.0
    for r in band_rows:
        error = _edge_error(r["measured"], r["closed"])
        worst = max(worst, error)
        damped_error = _edge_error(r["measured_damped"], r["numeric"])
        rows.append([r["kind"].upper(), f"{r['closed'][0]:.4f} .. {r['closed'][1]:.4f}",
                     f"{r['measured'][0]:.4f} .. {r['measured'][1]:.4f}",
                     f"{100 * error:.2g} %", fmt(_width(r["numeric"])),
                     fmt(_width(r["measured_damped"])), f"{100 * damped_error:.2g} %"])
    lines.append(table(["shaper", "closed form", "measured", "edge error / width",
                        f"numeric width (zeta {SOFT_DAMPING:g})", "measured width",
                        "edge error / width"], rows))
    lines += ["", f"Target: measured band within {100 * BAND_AGREEMENT_TARGET:g} % of the "
              f"closed form: worst {100 * worst:.2g} %, "
              f"{common.verdict(worst, BAND_AGREEMENT_TARGET, higher_is_better=False)}.", ""]
    return "\n".join(lines)


def run(quick: bool) -> str:
    duration, repeats, bisections = DURATION, REPEATS, BISECTIONS
    if quick:
        duration, repeats, bisections = QUICK["DURATION"], QUICK["REPEATS"], QUICK["BISECTIONS"]
    return report(manoeuvres(duration, repeats), bands(bisections), duration, repeats, quick)


def main(argv: list[str] | None = None) -> int:
    return common.script_main(run, __doc__, argv=argv)


if __name__ == "__main__":
    sys.exit(main())
