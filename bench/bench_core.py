"""Benchmark of the ROS-free core: real-time factor of the stepping loop, accuracy vs cost.

Two measurements, all in one run, reported as ratios against baselines of the same run:

1. **Real-time factor** (simulated seconds per wall second) of
   :meth:`ImplicitMidpoint.advance <viscobeam_ros.sim.integrators.ImplicitMidpoint.advance>` in a
   bare loop at ``dt = 1 ms`` for ``n = 8 .. 256`` segments, motor drive (the product) and
   torque drive, with inputs that make the arm rotate so the nonlinear terms are active.
   Baselines: one ``system.f`` evaluation and one small numpy call, so a reader can rescale.
2. **Accuracy and cost** on the paper's Table 1 pulse case (torque drive, ``eta = 35``,
   ``n = 8``, 0.55 N m for 2 s, 5 s in all): wall time and tip-deflection error against a
   tight reference (``solve_ivp`` Radau, ``rtol = 1e-10``, cross-checked by DOP853) for the
   midpoint rule at several ``dt`` and for ``solve_ivp(method="Radau")`` with its numerical
   Jacobian at ``rtol = 1e-3, 1e-4, 1e-6``; then the speed-up of the midpoint rule over
   Radau at equal tip error (log-log interpolation of the midpoint's time-vs-error curve).

Only the public API of ``viscobeam_ros`` is used.  Run standalone::

    python bench/bench_core.py [--quick]

or through ``bench/run_all.py``, which writes ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import math
import os
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402  (bench/ helper, found through sys.path)
from common import fmt, table, verdict  # noqa: E402

from viscobeam_ros.model.parameters import ArmParameters  # noqa: E402
from viscobeam_ros.model.system import ArmSystem  # noqa: E402
from viscobeam_ros.sim.integrators import (ExponentialIntegrator, ImplicitMidpoint,  # noqa: E402
                                           make_stepper)
from viscobeam_ros.sim.signals import TorquePulse, VoltageSquare  # noqa: E402
from viscobeam_ros.sim.simulator import simulate  # noqa: E402

# -- real-time factor ----------------------------------------------------------------------
#: Segment counts of the real-time-factor table.
RTF_SEGMENTS = (8, 16, 32, 64, 128, 256)
#: Step of the real-time loop, s.
RTF_DT = 1e-3
#: Simulated time per timed repeat, s.
RTF_SECONDS = 2.0
#: Timed repeats per configuration (interleaved round-robin; the median is reported).
RTF_REPEATS = 7
#: Motor drive input: armature voltage square wave (V, half period s) -- a start, then a
#: reversal, so the hub speed, the centrifugal and the Coriolis terms are large.
RTF_VOLTAGE = VoltageSquare(12.0, 1.0)
#: Torque drive input: the Table 1 pulse shortened to half the run.
RTF_TORQUE = TorquePulse(0.55, 1.0)
#: Targets of the issue: minimum real-time factor by segment count (motor drive).
RTF_TARGETS = {8: 100.0, 64: 20.0, 256: 5.0}
#: Environment of the child process that repeats the timings with single-threaded BLAS.
SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
                     "MKL_NUM_THREADS": "1"}
#: Dense (tabulated) vs banded evaluation of the midpoint map: sizes, simulated s, repeats.
SOLVER_SEGMENTS = (32, 64, 128, 256)
SOLVER_SECONDS = 1.0
SOLVER_REPEATS = 5

# -- accuracy and cost ---------------------------------------------------------------------
#: Table 1 case (docs/paper-notes.md, reference numbers, "hub pulse"): parameters, pulse, duration.
CASE_VALUES = {"beam.viscosity": 35.0, "beam.segments": 8}
CASE_PULSE = TorquePulse(0.55, 2.0)
CASE_DURATION = 5.0
#: Spacing of the comparison grid, s.
GRID_DT = 1e-3
#: Midpoint steps, s (the small ones reach the error range of the Radau runs).
MIDPOINT_DTS = (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4, 1e-4, 5e-5, 2.5e-5)
#: Timed repeats of each midpoint run (best of).
MIDPOINT_REPEATS = 3
#: Radau runs ``(rtol, atol)``: scipy's default atol (the anchor cost of docs/paper-notes.md,
#: reference numbers), an atol
#: scaled to the deflection (``1e-4 m * rtol``) so that the tolerance governs the tip, and
#: two loose runs whose error lies in the midpoint's real-time range.
RADAU_RUNS = ((1e-3, 1e-6), (1e-4, 1e-6), (1e-6, 1e-6),
              (1e-3, 1e-7), (1e-4, 1e-8), (1e-6, 1e-10),
              (1e-2, 1e-4), (1e-2, 1e-5))
#: The runs the issue names (rtol 1e-3 and 1e-6 at scipy's default atol): the verdict.
RADAU_ISSUE_RUNS = ((1e-3, 1e-6), (1e-6, 1e-6))
#: Timed repeats of each Radau run (best of).
RADAU_REPEATS = 2
#: Tight reference and its independent cross-check ``(method, rtol, atol)``.
REFERENCE = ("Radau", 1e-10, 1e-14)
CROSS_CHECK = ("DOP853", 1e-12, 1e-16)
#: Target of the issue: speed-up over Radau at equal tip-deflection error.
SPEEDUP_TARGET = 10.0
#: Model notes' reference values at t = 2 s: theta (rad), theta_dot (rad/s), tip (m).
NOTES_AT_PULSE_END = (2.5501, 2.5501, -8.9e-5)

#: Settings of ``--quick`` (a smoke run of the same code paths, numbers not representative).
QUICK = {"RTF_SEGMENTS": (8, 64), "RTF_SECONDS": 0.25, "RTF_REPEATS": 3,
         "SOLVER_SEGMENTS": (64, 128), "SOLVER_SECONDS": 0.1, "SOLVER_REPEATS": 2,
         "MIDPOINT_DTS": (2e-3, 1e-3, 2.5e-4, 1e-4), "MIDPOINT_REPEATS": 1,
         "RADAU_RUNS": ((1e-3, 1e-6), (1e-2, 1e-4)), "RADAU_REPEATS": 1,
         "REFERENCE": ("DOP853", 1e-10, 1e-14), "CROSS_CHECK": None}


def _log(message: str) -> None:
    print(f"[bench_core] {message}", file=sys.stderr, flush=True)


@dataclass
class Settings:
    rtf_segments: tuple
    rtf_seconds: float
    rtf_repeats: int
    solver_segments: tuple
    solver_seconds: float
    solver_repeats: int
    midpoint_dts: tuple
    midpoint_repeats: int
    radau_runs: tuple
    radau_repeats: int
    reference: tuple
    cross_check: tuple | None

    @classmethod
    def make(cls, quick: bool) -> "Settings":
        values = {"RTF_SEGMENTS": RTF_SEGMENTS, "RTF_SECONDS": RTF_SECONDS,
                  "RTF_REPEATS": RTF_REPEATS, "SOLVER_SEGMENTS": SOLVER_SEGMENTS,
                  "SOLVER_SECONDS": SOLVER_SECONDS, "SOLVER_REPEATS": SOLVER_REPEATS,
                  "MIDPOINT_DTS": MIDPOINT_DTS,
                  "MIDPOINT_REPEATS": MIDPOINT_REPEATS, "RADAU_RUNS": RADAU_RUNS,
                  "RADAU_REPEATS": RADAU_REPEATS, "REFERENCE": REFERENCE,
                  "CROSS_CHECK": CROSS_CHECK}
        if quick:
            values.update(QUICK)
        return cls(**{k.lower(): v for k, v in values.items()})


class _NoGC:
    """Garbage collector off inside the timed region (as :mod:`timeit` does)."""

    def __enter__(self):
        self._was = gc.isenabled()
        gc.collect()
        gc.disable()

    def __exit__(self, *exc):
        if self._was:
            gc.enable()


# -- baselines -----------------------------------------------------------------------------
def _f_loop(calls: int):
    """A loop of ``calls`` ``system.f`` evaluations (Table 1, n = 8, rotating state)."""
    system = ArmSystem(ArmParameters().with_values(CASE_VALUES), "torque")
    x = system.rest_state()
    lay = system.layout
    x[lay.omega] = 2.5
    x[lay.w] = np.linspace(0.0, -1e-4, system.beam.n)
    u = np.array([0.55])
    f = system.f

    def f_loop():
        for _ in range(calls):
            f(0.0, x, u)
    return f_loop


def f_probe(calls: int = 500, repeats: int = 3) -> float:
    """Seconds per ``system.f`` call right now (best of ``repeats`` short loops)."""
    loop = _f_loop(calls)
    with _NoGC():
        times, _ = common.repeat_timed(loop, repeats)
    return min(times) / calls


def measure_baselines(repeats: int = 5, calls: int = 20000) -> dict[str, float]:
    """Seconds per ``system.f`` call (Table 1, n = 8, rotating state) and per small matvec."""
    f_loop = _f_loop(calls)

    rng = np.random.default_rng(0)
    mat, vec = rng.standard_normal((19, 19)), rng.standard_normal(19)

    def matvec_loop():
        for _ in range(calls):
            mat @ vec

    with _NoGC():
        f_times, _ = common.repeat_timed(f_loop, repeats)
        mv_times, _ = common.repeat_timed(matvec_loop, repeats)
    return {"f": min(f_times) / calls, "matvec": min(mv_times) / calls}


# -- real-time factor ----------------------------------------------------------------------
@dataclass
class RtfResult:
    drive: str
    n: int
    solver: str
    steps: int
    times: list
    setup: list
    f_ratios: list = None
    iterations: float = 0.0
    unconverged: int = 0
    chosen: str = ""

    @property
    def rtf(self) -> float:
        """Median real-time factor."""
        return self.steps * RTF_DT / common.median(self.times)

    @property
    def best_rtf(self) -> float:
        """Real-time factor of the fastest repeat."""
        return self.steps * RTF_DT / min(self.times)

    @property
    def step_seconds(self) -> float:
        return common.median(self.times) / self.steps

    @property
    def step_in_f(self) -> float:
        """Median over repeats of (step time / ``system.f`` time measured right after it)."""
        return common.median(self.f_ratios)


def _signal(drive: str):
    return RTF_VOLTAGE if drive == "motor" else RTF_TORQUE


def measure_rtf(configs: list[tuple[str, int, str]], seconds: float,
                repeats: int, what: str) -> list[RtfResult]:
    """Median real-time factor per ``(drive, n, solver)``; repeats interleaved round-robin
    over the configurations so slow phases of a noisy machine hit all of them alike."""
    steps = int(round(seconds / RTF_DT))
    runs = []
    for drive, n, solver in configs:
        system = ArmSystem(ArmParameters().with_values({"beam.segments": n}), drive)
        signal = _signal(drive)
        inputs = [np.asarray(signal(k * RTF_DT), dtype=float) for k in range(steps)]
        runs.append((system, inputs, RtfResult(drive, n, solver, steps, [], [], [])))

    def build(system, res):
        if res.solver == "auto":      # the product default: make_stepper's choice
            return make_stepper(system, RTF_DT)
        return ImplicitMidpoint(system, RTF_DT, solver=res.solver)

    for system, inputs, res in runs:  # untimed: loads each compiled step from numba's cache
        stepper = build(system, res)
        stepper.advance(system.rest_state(), inputs[0])
    for rep in range(repeats):
        for system, inputs, res in runs:
            elapsed, stepper = common.timed(lambda: build(system, res))
            res.setup.append(elapsed)
            res.chosen = f"{stepper.name}, {stepper.solver}"
            x0 = system.rest_state()

            def loop(stepper=stepper, inputs=inputs, x=x0):
                advance = stepper.advance
                for u in inputs:
                    x = advance(x, u)
                return x

            with _NoGC():
                elapsed, x_end = common.timed(loop)
            if not np.all(np.isfinite(x_end)):
                raise RuntimeError(f"RTF run {res.drive} n={res.n} ended non-finite")
            res.times.append(elapsed)
            res.f_ratios.append(elapsed / steps / f_probe())
            res.iterations = stepper.stats.iterations / stepper.stats.steps
            res.unconverged = stepper.stats.unconverged
        _log(f"{what}: repeat {rep + 1}/{repeats} done")
    return [res for _, _, res in runs]


def peak_hub_speed(drive: str, seconds: float) -> float:
    """Largest |theta_dot| (rad/s) of the RTF input at n = 8 (untimed, via simulate())."""
    system = ArmSystem(ArmParameters(), drive)
    return float(np.max(np.abs(simulate(system, _signal(drive), seconds,
                                        RTF_DT).column("omega"))))


# -- accuracy and cost ---------------------------------------------------------------------
def _case_system() -> ArmSystem:
    return ArmSystem(ArmParameters().with_values(CASE_VALUES), "torque")


def _grid() -> np.ndarray:
    return np.arange(int(round(CASE_DURATION / GRID_DT)) + 1) * GRID_DT


def _pieces():
    """The pulse as constant-input pieces ``(t0, t1, u)``: the edge is a piece boundary."""
    width = CASE_PULSE.width
    return ((0.0, width, CASE_PULSE(0.0)), (width, CASE_DURATION, CASE_PULSE(width)))


def solve_case(system: ArmSystem, method: str, rtol: float, atol: float,
               dense: bool = False):
    """``solve_ivp`` over the pulse piecewise; tip on the grid, f-call count, dense pieces."""
    grid = _grid()
    tip = system.layout.tip
    x = system.rest_state()
    values, sols, calls = [], [], [0]
    for k, (t0, t1, u) in enumerate(_pieces()):
        def rhs(t, y, u=u):
            calls[0] += 1
            return system.f(t, y, u)
        mask = (grid >= t0) & (grid <= t1) if k == 0 else (grid > t0) & (grid <= t1)
        t_eval = grid[mask]
        count = t_eval.size
        if t_eval[-1] != t1:  # the piece's end state is needed to start the next piece
            t_eval = np.append(t_eval, t1)
        res = solve_ivp(rhs, (t0, t1), x, method=method, rtol=rtol, atol=atol,
                        t_eval=None if dense else t_eval, dense_output=dense)
        if not res.success:
            raise RuntimeError(f"{method} rtol={rtol:g} failed: {res.message}")
        if dense:
            values.append(res.sol(grid[mask])[tip])
            sols.append(res.sol)
        else:
            values.append(res.y[tip, :count])
        x = res.y[:, -1]
    return np.concatenate(values), calls[0], sols


def run_solver(system, method, rtol, atol, repeats, dense=False):
    """Best-of-``repeats`` wall time of :func:`solve_case`; also the last result."""
    caught = []
    times = []
    result = None
    for _ in range(repeats):
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always", RuntimeWarning)
            with _NoGC():
                elapsed, result = common.timed(
                    lambda: solve_case(system, method, rtol, atol, dense))
        caught.extend(str(w.message) for w in rec)
        times.append(elapsed)
    return min(times), result, caught


#: The fixed-step integrators compared with Radau on the pulse case.
FIXED_STEP = {"exponential": ExponentialIntegrator, "midpoint": ImplicitMidpoint}


def run_midpoint(system: ArmSystem, dt: float, integrator: str = "midpoint"):
    """Tip deflection at every step of the pulse case, bare ``advance`` loop."""
    steps = int(round(CASE_DURATION / dt))
    on = int(round(CASE_PULSE.width / dt))
    u_on, u_off = CASE_PULSE(0.0), CASE_PULSE(CASE_PULSE.width)
    stepper = FIXED_STEP[integrator](system, dt)
    tip_index = system.layout.tip
    tip = np.empty(steps + 1)
    x = system.rest_state()
    tip[0] = x[tip_index]
    advance = stepper.advance
    for k in range(steps):
        x = advance(x, u_on if k < on else u_off)
        tip[k + 1] = x[tip_index]
    return tip, stepper.stats


def _errors(tip: np.ndarray, dt: float, ref: np.ndarray) -> tuple[float, float, int]:
    """Max abs and RMS error on the common grid points (the 1 ms grid, or every step when
    ``dt`` is coarser than the grid); also the number of points compared."""
    ratio = dt / GRID_DT
    if ratio <= 1.0:
        stride = int(round(GRID_DT / dt))
        err = tip[::stride] - ref
    else:
        err = tip - ref[::int(round(ratio))]
    return float(np.max(np.abs(err))), float(np.sqrt(np.mean(err ** 2))), err.size


@dataclass
class Point:
    label: str
    time: float
    err_max: float
    err_rms: float
    extra: dict


def _monotone_tail(points: list[Point], key: str) -> list[Point]:
    """Midpoint points from the smallest dt up while the error keeps growing (asymptotic
    range); coarser points, where the error no longer falls with dt, are left out."""
    ordered = sorted(points, key=lambda p: p.extra["dt"])
    kept = [ordered[0]]
    for p in ordered[1:]:
        if getattr(p, key) > getattr(kept[-1], key) and p.time < kept[-1].time:
            kept.append(p)
        else:
            break
    return kept


def time_at_error(curve: list[Point], error: float, key: str) -> tuple[float, float, str]:
    """Midpoint wall time and dt at tip error ``error`` by log-log interpolation of
    ``curve``; outside its range, extrapolation along the end segment (flagged)."""
    pts = sorted(curve, key=lambda p: getattr(p, key))
    le = np.log([getattr(p, key) for p in pts])
    lt = np.log([p.time for p in pts])
    ld = np.log([p.extra["dt"] for p in pts])
    target = math.log(error)
    if len(pts) < 2:
        return float("nan"), float("nan"), "no curve"
    if le[0] <= target <= le[-1]:
        return float(np.exp(np.interp(target, le, lt))), \
            float(np.exp(np.interp(target, le, ld))), "interpolated"
    i, j = (0, 1) if target < le[0] else (-2, -1)
    s_t = (lt[j] - lt[i]) / (le[j] - le[i])
    s_d = (ld[j] - ld[i]) / (le[j] - le[i])
    return float(np.exp(lt[i] + s_t * (target - le[i]))), \
        float(np.exp(ld[i] + s_d * (target - le[i]))), "extrapolated"


def first_mode_hz(system: ArmSystem) -> float:
    """Lowest flexible frequency (Hz) at rest: eigenvalues of a central-difference Jacobian
    of ``system.f`` (the linearisation; the hub is free)."""
    x0, u0 = system.rest_state(), np.zeros(system.n_inputs)
    size, eps = x0.size, 1e-7
    jac = np.empty((size, size))
    for j in range(size):
        dx = np.zeros(size)
        dx[j] = eps
        jac[:, j] = (system.f(0.0, x0 + dx, u0) - system.f(0.0, x0 - dx, u0)) / (2 * eps)
    imag = np.abs(np.linalg.eigvals(jac).imag)
    return float(np.min(imag[imag > 1e-6]) / (2 * math.pi))


def measure_accuracy(settings: Settings) -> dict:
    system = _case_system()
    out: dict = {"first_mode_hz": first_mode_hz(system)}
    method, rtol, atol = settings.reference
    _log(f"reference {method} rtol={rtol:g} atol={atol:g} (the slow part) ...")
    ref_time, (ref, ref_calls, ref_sols), _ = run_solver(system, method, rtol, atol, 1,
                                                         dense=True)
    at_end = ref_sols[0](CASE_PULSE.width)
    lay = system.layout
    out["reference"] = {"method": method, "rtol": rtol, "atol": atol, "time": ref_time,
                        "calls": ref_calls,
                        "at_pulse_end": (at_end[lay.theta], at_end[lay.omega],
                                         at_end[lay.tip]),
                        "tip_peak": float(np.max(np.abs(ref)))}
    _log(f"reference done in {ref_time:.1f} s")
    if settings.cross_check is not None:
        method, rtol, atol = settings.cross_check
        chk_time, (chk, chk_calls, _), _ = run_solver(system, method, rtol, atol, 1)
        out["cross_check"] = {"method": method, "rtol": rtol, "atol": atol,
                              "time": chk_time, "calls": chk_calls,
                              "diff_max": float(np.max(np.abs(chk - ref)))}
        _log(f"cross-check {method} done in {chk_time:.1f} s")

    # the bare loop must reproduce the public simulate() driver exactly
    dt_check = max(settings.midpoint_dts)
    for name in FIXED_STEP:
        loop_tip, _ = run_midpoint(system, dt_check, name)
        sim_tip = simulate(system, CASE_PULSE, CASE_DURATION, dt_check,
                           integrator=name).column("tip_deflection")
        out.setdefault("loop_vs_simulate", {})[name] = (
            dt_check, float(np.max(np.abs(loop_tip - sim_tip))))

    for name in FIXED_STEP:
        points = []
        for dt in settings.midpoint_dts:
            times = []
            for _ in range(settings.midpoint_repeats):
                with _NoGC():
                    elapsed, (tip, stats) = common.timed(
                        lambda: run_midpoint(system, dt, name))
                times.append(elapsed)
            e_max, e_rms, count = _errors(tip, dt, ref)
            points.append(Point(f"{name} dt = {dt:g} s", min(times), e_max, e_rms,
                                {"dt": dt, "iterations": stats.iterations / stats.steps,
                                 "unconverged": stats.unconverged, "points": count,
                                 "steps": stats.steps}))
            _log(f"{name} dt={dt:g}: {min(times):.3f} s, max err {e_max:.2e}")
        out[name] = points

    radau = []
    for rtol, atol in settings.radau_runs:
        best, (tip, calls, _), caught = run_solver(system, "Radau", rtol, atol,
                                                   settings.radau_repeats)
        e_max = float(np.max(np.abs(tip - ref)))
        e_rms = float(np.sqrt(np.mean((tip - ref) ** 2)))
        radau.append(Point(f"Radau rtol = {rtol:g}, atol = {atol:g}", best, e_max, e_rms,
                           {"rtol": rtol, "atol": atol, "calls": calls,
                            "warnings": len(caught)}))
        _log(f"Radau rtol={rtol:g} atol={atol:g}: {best:.2f} s, max err {e_max:.2e}")
    out["radau"] = radau
    return out


# -- report --------------------------------------------------------------------------------
def _local_orders(points: list[Point]) -> dict[float, float]:
    """Local order ``log(e_i / e_j) / log(dt_i / dt_j)`` of each midpoint run against the
    next coarser one (max error), by dt."""
    ordered = sorted(points, key=lambda p: p.extra["dt"])
    orders = {}
    for fine, coarse in zip(ordered, ordered[1:]):
        orders[fine.extra["dt"]] = math.log(coarse.err_max / fine.err_max) / \
            math.log(coarse.extra["dt"] / fine.extra["dt"])
    return orders


def _percent(fraction: float) -> str:
    return f"{fraction:.1%}" if fraction >= 1e-3 else f"{fmt(100 * fraction, 2)}%"


def report(settings: Settings, base: dict, rtf: list[RtfResult], solvers: list[RtfResult],
           single, speeds: dict, acc: dict, quick: bool) -> str:
    lines = ["## Core: real-time factor and accuracy vs cost (`bench/bench_core.py`)", ""]
    if quick:
        lines += ["> **Quick smoke run** (`--quick`): fewer sizes, repeats and runs, and a "
                  "DOP853 reference; the numbers are not representative.", ""]
    f_us, mv_us = base["f"] * 1e6, base["matvec"] * 1e6
    lines += [
        "### Same-run baselines", "",
        "To rescale to another machine, divide by these (best of 5 x 20000 calls): one "
        f"`system.f` evaluation (Table 1, torque drive, n = 8, rotating state) took "
        f"**{f_us:.2f} us**; one 19x19 numpy matrix-vector product `A @ v` took "
        f"**{mv_us:.2f} us** (mostly Python/numpy call overhead, which also dominates a "
        "small-n step).", ""]

    # real-time factor
    steps = rtf[0].steps
    lines += [
        "### Real-time factor of the stepping loop", "",
        f"How measured: the default stepper `make_stepper(system, dt={RTF_DT:g})` (the "
        "exponential integrator for n <= 64, the implicit midpoint rule above; default "
        "tolerance, `substeps=1`), a bare loop `x = stepper.advance(x, u)` over "
        f"{steps} steps ({settings.rtf_seconds:g} s simulated) from rest, inputs "
        f"precomputed. Motor drive (the product): a +/-{RTF_VOLTAGE.amplitude:g} V square "
        f"wave of half period {RTF_VOLTAGE.half_period:g} s, i.e. a start and a reversal "
        f"(peak hub speed {speeds['motor']:.1f} rad/s at n = 8, so the centrifugal, Coriolis "
        f"and stiffening terms are active); torque drive: {RTF_TORQUE.amplitude:g} N m for "
        f"{RTF_TORQUE.width:g} s (peak {speeds['torque']:.2f} rad/s). A new stepper per "
        "repeat (its construction timed separately as *setup*), garbage collector off, "
        f"{settings.rtf_repeats} repeats interleaved round-robin over all configurations. "
        "RTF = simulated seconds per wall second, **median** of the repeats (the verdicts "
        "use it) and *best* (fastest repeat; on a busy machine the noise only slows runs "
        "down); *spread* = (max - min) / median; *step / f* = one step in units of one "
        "`system.f` call (n = 8) timed right after each repeat, median of the per-repeat "
        "ratios (less sensitive to the machine load than the absolute times); *iter* = "
        "mean iterations per step (`stats.iterations / stats.steps`); *integrator* = what "
        "`auto` chose and how its step map is evaluated.", ""]
    rows = []
    for r in rtf:
        rows.append((r.drive, r.n, f"**{r.rtf:.1f}**", f"{r.best_rtf:.1f}",
                     f"{r.step_seconds * 1e6:.1f}", f"{r.step_in_f:.2f}",
                     f"{r.iterations:.2f}", r.unconverged, f"{common.spread(r.times):.0%}",
                     r.chosen, f"{common.median(r.setup) * 1e3:.1f}"))
    lines += [table(("drive", "n", "RTF (median)", "RTF (best)", "us / step", "step / f",
                     "iter", "unconverged", "spread", "integrator", "setup ms"), rows), ""]
    lines += ["Targets (motor drive, the product configuration; torque drive in brackets):", ""]
    by = {(r.drive, r.n): r for r in rtf}
    single_by = {r.n: r for r in single[0]} if single else {}
    for n, target in RTF_TARGETS.items():
        if ("motor", n) not in by:
            lines.append(f"- RTF >= {target:g} at n = {n}: not measured in this run")
            continue
        m, t = by[("motor", n)], by.get(("torque", n))
        extra = f" [torque: {t.rtf:.1f}, {verdict(t.rtf, target)}]" if t else ""
        s1 = single_by.get(n)
        if s1:
            extra += f" [single-threaded BLAS: {s1.rtf:.1f}, {verdict(s1.rtf, target)}]"
        lines.append(f"- RTF >= {target:g} at n = {n}: median {m.rtf:.1f} (best "
                     f"{m.best_rtf:.1f}), {verdict(m.rtf, target)}{extra}")
    lines.append("")

    if single:
        rows = []
        for r in single[0]:
            d = by.get(("motor", r.n))
            rows.append((r.n, f"{d.rtf:.1f}" if d else "-", f"**{r.rtf:.1f}**",
                         f"{r.best_rtf:.1f}", f"{r.rtf / d.rtf:.2f}" if d else "-",
                         f"{d.step_in_f:.2f}" if d else "-", f"{r.step_in_f:.2f}",
                         f"{common.spread(r.times):.0%}",
                         f"{common.median(d.setup) * 1e3:.1f}" if d else "-",
                         f"{common.median(r.setup) * 1e3:.1f}"))
        env = " ".join(f"{k}={v}" for k, v in SINGLE_THREAD_ENV.items())
        lines += [
            f"The same motor-drive timings in a child process with single-threaded BLAS "
            f"(`{env}`; measured after the table above, not interleaved with it, so the "
            "machine load may differ). Why: on a busy machine multi-threaded BLAS worker "
            "threads compete with the other load for the cores, which can slow the larger "
            "matrix-vector products and LAPACK calls (dense n >= 128, the banded solve, the "
            "setup); the *1-thread / default* column shows the effect in this run:", "",
            table(("n", "RTF default BLAS", "RTF 1-thread BLAS (median)", "best",
                   "1-thread / default", "step / f default", "step / f 1-thread", "spread",
                   "setup ms default", "setup ms 1-thread"), rows), ""]

    # dense vs banded
    if solvers:
        sb = {(r.n, r.solver): r for r in solvers}
        s1 = {(r.n, r.solver): r for r in single[1]} if single else {}
        rows = []
        for n in settings.solver_segments:
            d, b = sb[(n, "dense")], sb[(n, "banded")]
            faster = "dense" if d.step_seconds < b.step_seconds else "banded"
            auto = by.get(("motor", n))
            row = [n, f"{d.step_seconds * 1e6:.1f}", f"{b.step_seconds * 1e6:.1f}",
                   f"{b.step_seconds / d.step_seconds:.2f}", faster]
            if s1:
                d1, b1 = s1[(n, "dense")], s1[(n, "banded")]
                row += [f"{d1.step_seconds * 1e6:.1f}", f"{b1.step_seconds * 1e6:.1f}",
                        f"{b1.step_seconds / d1.step_seconds:.2f}",
                        "dense" if d1.step_seconds < b1.step_seconds else "banded"]
            row.append(auto.chosen if auto else "-")
            rows.append(row)
        head = ["n", "dense us / step", "banded us / step", "banded / dense", "faster"]
        if s1:
            head += ["dense, 1-thread BLAS", "banded, 1-thread BLAS", "banded / dense",
                     "faster"]
        head.append("auto picks")
        lines += [
            "Dense (tabulated map) vs banded evaluation of the midpoint step (`solver=` of "
            f"`ImplicitMidpoint`), motor drive, same input, "
            f"{sb[(settings.solver_segments[0], 'dense')].steps} steps, median of "
            f"{settings.solver_repeats} interleaved repeats; this is the choice behind "
            "`DENSE_SOLVER_MAX_SEGMENTS`:", "", table(head, rows), ""]

    # accuracy and cost
    ref = acc["reference"]
    th, om, tip2 = ref["at_pulse_end"]
    lines += [
        "### Accuracy vs cost: the Table 1 pulse case", "",
        f"Case: torque drive, eta = {CASE_VALUES['beam.viscosity']:g} Pa s, "
        f"n = {CASE_VALUES['beam.segments']}, hub torque {CASE_PULSE.amplitude:g} N m for "
        f"{CASE_PULSE.width:g} s, {CASE_DURATION:g} s in all, from rest.", "",
        f"Reference: `solve_ivp(method=\"{ref['method']}\", rtol={ref['rtol']:g}, "
        f"atol={ref['atol']:g})` on `system.f`, integrated piecewise over "
        f"[0, {CASE_PULSE.width:g}] and [{CASE_PULSE.width:g}, {CASE_DURATION:g}] s so the "
        f"pulse edge is exact, dense output on a {GRID_DT * 1e3:g} ms grid; it took "
        f"{ref['time']:.1f} s ({ref['calls']} f calls). At t = {CASE_PULSE.width:g} s it "
        f"gives theta = {th:.5f} rad, theta_dot = {om:.5f} rad/s, tip = {tip2:.4e} m "
        f"(reference numbers: {NOTES_AT_PULSE_END[0]}, {NOTES_AT_PULSE_END[1]}, "
        f"{NOTES_AT_PULSE_END[2]:g}); peak |tip| = {ref['tip_peak']:.4e} m."]
    chk = acc.get("cross_check")
    if chk:
        lines[-1] += (f" Cross-check: `{chk['method']}` rtol={chk['rtol']:g}, "
                      f"atol={chk['atol']:g} ({chk['time']:.1f} s) differs from the reference "
                      f"by at most {chk['diff_max']:.1e} m on the grid, far below every error "
                      "below.")
    checks = ", ".join(f"{name} to {d:.1e} m at dt = {dt:g} s"
                       for name, (dt, d) in acc["loop_vs_simulate"].items())
    lines += [
        "",
        "How measured: each fixed-step integrator (`ExponentialIntegrator`, the default "
        "at this n, and `ImplicitMidpoint`) as a bare `advance` loop with the "
        "input held per step (the pulse edge falls on a step for every dt; the loops "
        f"reproduce `simulate()`: {checks}), best of "
        f"{settings.midpoint_repeats}; `solve_ivp(method=\"Radau\")` with its default "
        "finite-difference Jacobian, piecewise as the reference, values requested with "
        f"`t_eval` on the grid, best of {settings.radau_repeats}. Garbage collector off. "
        "Errors are of the tip deflection against the reference on the "
        f"{GRID_DT * 1e3:g} ms grid (for dt coarser than the grid: at the midpoint's own "
        "steps, all of which lie on the grid): maximum absolute and RMS. *time / f* is the "
        "wall time in units of the baseline `system.f` call.", ""]
    peak = ref["tip_peak"]
    orders = _local_orders(acc["midpoint"])
    rows = []
    for name in FIXED_STEP:
        local = _local_orders(acc[name])
        for p in acc[name]:
            rows.append((p.label, fmt(p.time), f"{p.time / base['f']:.3g}", fmt(p.err_max),
                         _percent(p.err_max / peak), fmt(p.err_rms),
                         fmt(local.get(p.extra["dt"], float("nan")), 2),
                         f"{p.extra['iterations']:.2f}", "-"))
    for p in acc["radau"]:
        rows.append((p.label, fmt(p.time), f"{p.time / base['f']:.3g}", fmt(p.err_max),
                     _percent(p.err_max / peak), fmt(p.err_rms), "-", "-", p.extra["calls"]))
    lines += [table(("run", "wall s", "time / f", "max tip err (m)", "max err / peak",
                     "RMS tip err (m)", "local order", "iter", "f calls"), rows), ""]

    curve_max = _monotone_tail(acc["midpoint"], "err_max")
    curve_rms = _monotone_tail(acc["midpoint"], "err_rms")
    dropped = [p for p in acc["midpoint"] if p not in curve_max]
    finest = min(orders) if orders else None
    notes = ["*local order* = log(e / e_coarser) / log(dt / dt_coarser) against the next "
             "coarser dt."]
    if finest is not None:
        notes.append(f"Between the two finest steps the midpoint rule shows order "
                     f"**{orders[finest]:.2f}** (second order expected); at the coarse end "
                     "the error saturates near the size of the deflection itself (the "
                     f"first flexible mode, {acc['first_mode_hz']:.1f} Hz, gets only "
                     f"{1 / (acc['first_mode_hz'] * max(settings.midpoint_dts)):.1f} "
                     f"steps per period at dt = {max(settings.midpoint_dts):g} s and "
                     f"{1 / (acc['first_mode_hz'] * 1e-3):.1f} at 1 ms).")
    if dropped:
        notes.append("Not monotone at large dt: the max error stops falling with dt above "
                     f"dt = {max(p.extra['dt'] for p in curve_max):g} s (excluded from the "
                     "curve): " + ", ".join(f"dt = {p.extra['dt']:g} s -> {fmt(p.err_max)} m"
                                            for p in sorted(dropped,
                                                            key=lambda p: p.extra['dt']))
                     + ".")
    mid_1ms = [p for p in acc["midpoint"] if abs(p.extra["dt"] - 1e-3) < 1e-12]
    if mid_1ms:
        p = mid_1ms[0]
        notes.append(f"At the real-time step dt = 1 ms the midpoint tip error is "
                     f"{fmt(p.err_max)} m max = **{p.err_max / peak:.0%} of the peak tip "
                     f"deflection** (RMS {fmt(p.err_rms)} m).")
    warned = sum(p.extra["warnings"] for p in acc["radau"])
    if warned:
        notes.append(f"scipy's finite-difference Jacobian raised {warned} overflow "
                     "RuntimeWarnings in the Radau runs (its step-factor for the state "
                     "components f does not depend on, e.g. theta, grows without bound); "
                     "harmless, suppressed.")
    lines += [" ".join(notes), ""]

    exp_1ms = [p for p in acc["exponential"] if abs(p.extra["dt"] - 1e-3) < 1e-12]
    if exp_1ms:
        p = exp_1ms[0]
        lines += [f"The exponential integrator (the default at this n) integrates the "
                  f"flexible modes exactly: at dt = 1 ms its tip error is {fmt(p.err_max)} m "
                  f"max = **{_percent(p.err_max / peak)} of the peak**; what is left is the "
                  "second-order error of the weak rotational force.", ""]
    all_ratios = {}
    for name in FIXED_STEP:
        curve_max = _monotone_tail(acc[name], "err_max")
        curve_rms = _monotone_tail(acc[name], "err_rms")
        lines += [
            f"Speed-up at equal tip error, {name}: its wall time at each Radau run's error, "
            "by log-log linear interpolation of its time-vs-error curve (monotone part), or "
            "extrapolation along the end segment when the Radau error lies outside the "
            "measured range (flagged); the ratio is Radau time / fixed-step time (> 1: the "
            "fixed-step integrator is faster). *dt needed* is the interpolated step.", ""]
        rows, ratios = [], []
        for p in acc["radau"]:
            t_max, dt_max, how_max = time_at_error(curve_max, p.err_max, "err_max")
            t_rms, _, how_rms = time_at_error(curve_rms, p.err_rms, "err_rms")
            ratio = p.time / t_max
            ratios.append((p, ratio, how_max))
            rows.append((p.label, fmt(p.err_max), fmt(p.time), fmt(t_max), fmt(dt_max),
                         f"**{ratio:.2g}**" + (" (extrap.)" if how_max == "extrapolated"
                                               else ""),
                         f"{p.time / t_rms:.2g}" + (" (extrap.)" if how_rms == "extrapolated"
                                                    else "")))
        lines += [table(("Radau run", "its max err (m)", "Radau s", f"{name} s at that err",
                         "dt needed (s)", "speed-up (max err)", "speed-up (RMS err)"), rows),
                  ""]
        all_ratios[name] = ratios
    default_atol = [p for p in acc["radau"] if p.extra["atol"] == 1e-6]
    if len(default_atol) > 1:
        errs = ", ".join(f"{fmt(p.err_max)} m at rtol {p.extra['rtol']:g}"
                         for p in default_atol)
        lines += [f"With scipy's default atol = 1e-6 the tip error hardly follows rtol ({errs}"
                  "): the tip deflection is ~1e-4 m, so atol, not rtol, governs it; the "
                  "runs with atol scaled to the deflection show the tolerance working.", ""]
    lines += [f"Target: at equal tip-deflection error at least {SPEEDUP_TARGET:g}x faster "
              "than Radau (the issue's runs, rtol 1e-3 and 1e-6 at the default atol):", ""]
    for name, ratios in all_ratios.items():
        issue = [(p, r, h) for p, r, h in ratios
                 if (p.extra["rtol"], p.extra["atol"]) in RADAU_ISSUE_RUNS]
        for p, ratio, how in issue or ratios:
            lines.append(f"- {name} vs {p.label}: {ratio:.2g}x, "
                         f"{verdict(ratio, SPEEDUP_TARGET)}"
                         + (" (time extrapolated)" if how == "extrapolated" else ""))
    lines.append("")
    return "\n".join(lines)


def measure_timings(settings: Settings, drives=("motor", "torque")):
    """The real-time-factor table and the dense-vs-banded table."""
    rtf_configs = [(drive, n, "auto") for drive in drives for n in settings.rtf_segments]
    rtf = measure_rtf(rtf_configs, settings.rtf_seconds, settings.rtf_repeats,
                      "real-time factor")
    solver_configs = [("motor", n, solver) for n in settings.solver_segments
                      for solver in ("dense", "banded")]
    solvers = measure_rtf(solver_configs, settings.solver_seconds, settings.solver_repeats,
                          "dense vs banded")
    return rtf, solvers


def measure_single_thread(quick: bool):
    """:func:`measure_timings` (motor drive) in a child process with single-threaded BLAS
    (:data:`SINGLE_THREAD_ENV`; thread counts must be set before numpy loads); ``None`` if
    the child fails."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--timings-json"]
    if quick:
        cmd.append("--quick")
    env = dict(os.environ, **SINGLE_THREAD_ENV)
    try:
        proc = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, text=True, timeout=1800)
    except (OSError, subprocess.SubprocessError) as exc:
        _log(f"single-thread child failed: {exc}")
        return None
    if proc.returncode != 0:
        _log(f"single-thread child exited with status {proc.returncode}")
        return None
    data = json.loads(proc.stdout)
    return ([RtfResult(**d) for d in data["rtf"]], [RtfResult(**d) for d in data["solvers"]])


def run(quick: bool) -> str:
    """Run the core benchmark and return its Markdown section (the bench protocol)."""
    settings = Settings.make(quick)
    _log("baselines ...")
    base = measure_baselines()
    rtf, solvers = measure_timings(settings)
    _log("the same timings with single-threaded BLAS (child process) ...")
    single = measure_single_thread(quick)
    speeds = {drive: peak_hub_speed(drive, settings.rtf_seconds)
              for drive in ("motor", "torque")}
    _log("accuracy vs cost ...")
    acc = measure_accuracy(settings)
    return report(settings, base, rtf, solvers, single, speeds, acc, quick)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="fast smoke run (fewer sizes and runs; not representative)")
    parser.add_argument("--timings-json", action="store_true",
                        help="internal: only the motor-drive timings, as JSON on stdout")
    args = parser.parse_args(argv)
    if args.timings_json:
        rtf, solvers = measure_timings(Settings.make(args.quick), drives=("motor",))
        json.dump({"rtf": [dataclasses.asdict(r) for r in rtf],
                   "solvers": [dataclasses.asdict(r) for r in solvers]}, sys.stdout)
        return 0
    print(run(args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
