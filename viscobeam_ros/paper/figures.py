"""The paper's figures 3-7, the coupled motor + beam response and the extensions, as data.

Each ``figure_*`` returns a :class:`~viscobeam_ros.viz.spec.FigureData` (what to draw, the CSV
columns, headline numbers); :data:`FIGURES` lists them by ``--figure`` key.  What each figure
shows and how it compares with the paper: docs/paper-notes.md and docs/validation.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import brentq

from ..model.motor import DCMotor
from ..model.parameters import MotorParameters
from ..model.system import ArmSystem
from ..sim.integrators import IntegrationError, explicit_stability_limit
from ..sim.signals import TorquePulse, VoltageSquare
from ..sim.simulator import Simulator, simulate
from ..sweep.engine import run_points
from ..sweep.runner import Point
from ..viz.spec import Curve, FigureData, Panel
from .common import (DIVERGENCE_FACTOR, FIG6_TIME, FIGURE_FILES, FULL, INTEGRATOR, MODEL_LABELS,
                     MODELS, PRODUCT_DT, PULSE_AMPLITUDE, PULSE_WIDTH, VOLTAGE_AMPLITUDE,
                     VOLTAGE_HALF_PERIOD, StudySettings, arm, csv_rows, oscillation_amplitude,
                     pulse_run)
from .extensions import figure_extensions
from .spinup import figure_spinup

# -- Fig. 3: the pulse ---------------------------------------------------------------------


def figure_3(settings: StudySettings = FULL) -> FigureData:
    """Fig. 3: the 0.55 N m, 2 s hub torque pulse, as the integrator holds it."""
    dt = settings.dt
    t = np.arange(int(round(settings.duration / dt)) + 1) * dt
    pulse = TorquePulse(PULSE_AMPLITUDE, PULSE_WIDTH)
    torque = np.array([pulse(tk)[0] for tk in t])
    panel = Panel("hub torque T [N m]",
                  (Curve(t, torque, "T(t) = 0.55 N m for 0 ≤ t < 2 s, then 0 (held over "
                         "each step)", width=2.0),),
                  title="(a) input torque", ylim=(-0.05, 0.65))
    sl = slice(None, None, max(1, int(round(settings.csv_interval / dt))))
    return FigureData("3", FIGURE_FILES["3"], "Fig. 3: excitation pulse (Section 5)", (panel,),
                      {"t [s]": t[sl], "hub_torque [N m]": torque[sl]},
                      {"amplitude [N m]": PULSE_AMPLITUDE, "width [s]": PULSE_WIDTH,
                       "impulse [N m s]": PULSE_AMPLITUDE * PULSE_WIDTH},
                      "Hub torque pulse of Section 5; every Fig. 4-6 run is driven by it.")


# -- Fig. 4 and 5: pulse responses ---------------------------------------------------------
_MODEL_LINES = {"consistent": "-", "paper": "--"}


def figure_4(settings: StudySettings = FULL) -> FigureData:
    """Fig. 4: pure elastic arm (eta = 0), both models: angle, rate, tip, energy.

    The energy panel tests the paper's "the centrifugal force behaves as a virtual damper":
    with eta = 0 the energy after the pulse is constant and so is the tip oscillation.
    """
    runs = {m: pulse_run(arm("torque", 0.0, m, settings.segments), settings) for m in MODELS}
    t = runs["consistent"].column("t")
    sl = csv_rows(runs["consistent"], settings.csv_interval)
    quantities = (("theta", "hub angle θ [rad]", 1.0, "rad"),
                  ("omega", "hub rate dθ/dt [rad/s]", 1.0, "rad/s"),
                  ("tip_deflection", "tip deflection w(L) [mm]", 1e3, "mm"),
                  ("energy", "total energy E [J]", 1.0, "J"))
    panels, columns = [], {"t [s]": t[sl]}
    for k, (col, ylabel, scale, unit) in enumerate(quantities):
        curves = tuple(Curve(t, scale * runs[m].column(col), MODEL_LABELS[m], color=i,
                             line=_MODEL_LINES[m], width=1.0 if col == "tip_deflection"
                             else 1.6)
                       for i, m in enumerate(MODELS))
        panels.append(Panel(ylabel, curves, title=f"({'abcd'[k]}) {ylabel.split(' [')[0]}",
                            vlines=((PULSE_WIDTH, "end of pulse"),)))
        for m in MODELS:
            columns[f"{col}_{m} [{unit}]"] = scale * runs[m].column(col)[sl]
    # zoom on the tip around the end of the pulse: the waveform, not a band
    zoom = (PULSE_WIDTH - 0.1, PULSE_WIDTH + 0.15)
    panels.append(Panel("tip deflection w(L) [mm]",
                        tuple(Curve(t, 1e3 * runs[m].column("tip_deflection"),
                                    MODEL_LABELS[m], color=i, line=_MODEL_LINES[m])
                              for i, m in enumerate(MODELS)),
                        title="(e) tip deflection, zoom on the end of the pulse",
                        xlim=zoom, vlines=((PULSE_WIDTH, "end of pulse"),)))
    summary: dict[str, float | str] = {}
    for m, run in runs.items():
        e = run.column("energy")
        after = run.column("t") >= PULSE_WIDTH
        summary[f"{m}: energy after the pulse [J]"] = float(e[after][0])
        summary[f"{m}: energy variation after the pulse (relative)"] = float(
            np.ptp(e[after]) / e[after][0])
        tip = run.column("tip_deflection")
        early = oscillation_amplitude(t, tip, PULSE_WIDTH + 0.05, PULSE_WIDTH + 1.0)
        late = oscillation_amplitude(t, tip, settings.duration - 1.0, settings.duration)
        summary[f"{m}: tip amplitude, last s / first s after the pulse"] = late / early
        summary[f"{m}: tip amplitude first s after the pulse [m]"] = early
    return FigureData("4", FIGURE_FILES["4"], "Fig. 4: pure elastic arm, η = 0 "
                      f"(torque pulse, n = {settings.segments}, midpoint dt = "
                      f"{settings.dt:g} s)", tuple(panels), columns, summary,
                      "With η = 0 the energy is constant after the pulse and the tip keeps "
                      "oscillating: nothing acts as a 'virtual damper'.")


def figure_5(settings: StudySettings = FULL) -> FigureData:
    """Fig. 5: the pulse response for several eta (both models on one set of axes)."""
    runs = {(eta, m): pulse_run(arm("torque", eta, m, settings.segments), settings)
            for eta in settings.fig5_etas for m in MODELS}
    first = next(iter(runs.values()))
    t = first.column("t")
    sl = csv_rows(first, settings.csv_interval)
    quantities = (("theta", "hub angle θ [rad]", 1.0, "rad"),
                  ("omega", "hub rate dθ/dt [rad/s]", 1.0, "rad/s"),
                  ("tip_deflection", "tip deflection w(L) [mm]", 1e3, "mm"))
    panels, columns = [], {"t [s]": t[sl]}
    for k, (col, ylabel, scale, unit) in enumerate(quantities):
        curves = []
        for (eta, m), run in runs.items():
            color = settings.fig5_etas.index(eta)
            curves.append(Curve(t, scale * run.column(col), f"η = {eta:g} Pa s, "
                                f"{'consistent' if m == 'consistent' else 'paper'}",
                                color=color, line=_MODEL_LINES[m],
                                width=1.0 if col == "tip_deflection" else 1.5))
            columns[f"{col}_eta{eta:g}_{m} [{unit}]"] = scale * run.column(col)[sl]
        panels.append(Panel(ylabel, tuple(curves),
                            title=f"({'abc'[k]}) {ylabel.split(' [')[0]}",
                            vlines=((PULSE_WIDTH, "end of pulse"),)))
    panels.append(Panel("tip deflection w(L) [mm]",
                        tuple(Curve(t, 1e3 * run.column("tip_deflection"),
                                    f"η = {eta:g} Pa s, {m}",
                                    color=settings.fig5_etas.index(eta),
                                    line=_MODEL_LINES[m])
                              for (eta, m), run in runs.items()),
                        title="(d) tip deflection, zoom on the end of the pulse",
                        xlim=(PULSE_WIDTH - 0.1, PULSE_WIDTH + 0.4),
                        vlines=((PULSE_WIDTH, "end of pulse"),)))
    summary: dict[str, float | str] = {}
    for (eta, m), run in runs.items():
        tip = run.column("tip_deflection")
        summary[f"eta {eta:g}, {m}: tip amplitude 0.1-0.6 s after the pulse [m]"] = \
            oscillation_amplitude(t, tip, PULSE_WIDTH + 0.1, PULSE_WIDTH + 0.6)
        summary[f"eta {eta:g}, {m}: theta at {settings.duration:g} s [rad]"] = \
            float(run.column("theta")[-1])
    return FigureData("5", FIGURE_FILES["5"], "Fig. 5: viscoelastic arm, several η "
                      f"(solid: consistent, dashed: paper's model; n = {settings.segments})",
                      tuple(panels), columns, summary,
                      "The hub motion hardly depends on η; the tip oscillation after the "
                      "pulse decays faster with larger η (modal damping ζ_k = η ω_k / 2E).",
                      legend_columns=4)


# -- Fig. 6: the damping sweep and the explicit scheme -------------------------------------
@dataclass(frozen=True)
class ExplicitRun:
    """Outcome of one explicit central-difference run of the Fig. 6 sweep.

    Attributes
    ----------
    tip : float
        Tip deflection at the evaluation time, m (``nan`` if diverged before it).
    peak : float
        Largest ``|tip|`` reached, m (``inf`` if the state overflowed).
    diverged_at : float or None
        Time at which ``|tip|`` first exceeded the divergence bound, s.
    """

    tip: float
    peak: float
    diverged_at: float | None

    @property
    def diverged(self) -> bool:
        return self.diverged_at is not None


def explicit_pulse_run(system: ArmSystem, dt: float, t_end: float,
                       bound: float) -> ExplicitRun:
    """Run the paper's explicit scheme on the pulse until ``t_end`` or divergence.

    Parameters
    ----------
    system : ArmSystem
        Torque-driven arm.
    dt : float
        Explicit step, s.
    t_end : float
        Evaluation time, s (rounded to a whole number of steps).
    bound : float
        ``|tip|`` (m) beyond which the run counts as diverged (growth criterion); a
        non-finite state (:class:`IntegrationError`) counts as well.
    """
    sim = Simulator(system, dt, "central-difference")
    pulse = TorquePulse(PULSE_AMPLITUDE, PULSE_WIDTH)
    steps = int(round(t_end / dt))
    tip_index = system.layout.tip
    peak = 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            for _ in range(steps):
                tip = abs(sim.step(pulse(sim.time))[tip_index])
                if not tip <= bound:
                    return ExplicitRun(math.nan, max(peak, tip), sim.time)
                peak = max(peak, tip)
        except IntegrationError:
            return ExplicitRun(math.nan, math.inf, sim.time)
    return ExplicitRun(float(sim.x[tip_index]), peak, None)


def explicit_step_for_eta(eta: float = 35.0, segments: int = 8,
                          t_end: float = FIG6_TIME) -> tuple[float, float]:
    """The explicit step whose stability limit falls at ``eta`` (docs/paper-notes.md, item 7).

    The limit :func:`~viscobeam_ros.sim.integrators.explicit_stability_limit` at ``eta`` is
    shortened to the next step that divides ``t_end`` (so the evaluation time is a step
    point); the viscosity at which that step is exactly the limit is then found by root
    finding.

    Returns
    -------
    dt : float
        Explicit step, s.
    eta_limit : float
        Viscosity above which ``dt`` exceeds the stability limit, Pa s (just above ``eta``).
    """
    def limit(value: float) -> float:
        return explicit_stability_limit(arm("torque", value, segments=segments))

    dt = t_end / math.ceil(t_end / limit(eta))
    eta_limit = brentq(lambda value: limit(value) - dt, 0.0, 10.0 * eta + 100.0, xtol=1e-6)
    return dt, float(eta_limit)


@dataclass(frozen=True)
class Fig6Sweep:
    """The runs of Fig. 6: tip at t = 2 s against eta, midpoint and explicit integrators.

    Attributes
    ----------
    etas : ndarray, shape (k,)
        Viscosities, Pa s.
    dt_explicit, eta_limit : float
        The explicit step (s) and the viscosity (Pa s) at which it is the stability limit.
    tip_mid, peak_mid : dict of float to ndarray
        Per midpoint step (s): tip deflection at t = 2 s and peak ``|tip|`` (m) at each eta.
    explicit : tuple of ExplicitRun
        The explicit run at each eta.
    """

    etas: np.ndarray
    dt_explicit: float
    eta_limit: float
    tip_mid: dict
    peak_mid: dict
    explicit: tuple


@dataclass(frozen=True)
class Fig6Plan:
    """What every run of the Fig. 6 sweep shares (the plan of :func:`fig6_runs`).

    Attributes
    ----------
    segments : int
        ``n`` of the Table 1 arm.
    midpoint_dts : tuple of float
        Steps of the midpoint runs, s (the product step first).
    dt_explicit : float
        Step of the explicit run, s.
    """

    segments: int
    midpoint_dts: tuple[float, ...]
    dt_explicit: float


def fig6_runs(points: Sequence[Point], plan: Fig6Plan) -> list[dict]:
    """The Fig. 6 runs at each point's viscosity: the midpoint pulse runs (tip at t = 2 s and
    peak per step) and the explicit run, whose divergence bound is
    :data:`DIVERGENCE_FACTOR` times the product-step midpoint peak (a sweep task of
    :func:`viscobeam_ros.sweep.engine.run_points`)."""
    rows = []
    for point in points:
        (eta,) = point.values
        system = arm("torque", float(eta), segments=plan.segments)
        midpoint = {}
        for dt in plan.midpoint_dts:
            run = simulate(system, TorquePulse(PULSE_AMPLITUDE, PULSE_WIDTH), FIG6_TIME, dt,
                           INTEGRATOR)
            tip = run.column("tip_deflection")
            midpoint[dt] = (tip[-1], np.abs(tip).max())
        bound = DIVERGENCE_FACTOR * midpoint[PRODUCT_DT][1]
        rows.append({"run": point.run, "beam.viscosity": eta, "midpoint": midpoint,
                     "explicit": explicit_pulse_run(system, plan.dt_explicit, FIG6_TIME,
                                                    bound)})
    return rows


def fig6_sweep(settings: StudySettings = FULL) -> Fig6Sweep:
    """Run the Fig. 6 sweep: midpoint at the product step (and ``settings.dt``), explicit at
    the step whose stability limit falls at eta = 35; through the sweep engine, in this
    process."""
    dt_explicit, eta_limit = explicit_step_for_eta(35.0, settings.segments)
    etas = np.array(settings.sweep_etas, dtype=float)
    midpoint_dts = (PRODUCT_DT,) + ((settings.dt,) if settings.dt != PRODUCT_DT else ())
    points = [Point(k, (float(eta),)) for k, eta in enumerate(etas)]
    rows = run_points(points, fig6_runs, Fig6Plan(settings.segments, midpoint_dts,
                                                  dt_explicit))
    tip_mid = {dt: np.array([row["midpoint"][dt][0] for row in rows]) for dt in midpoint_dts}
    peak_mid = {dt: np.array([row["midpoint"][dt][1] for row in rows]) for dt in midpoint_dts}
    return Fig6Sweep(etas, dt_explicit, eta_limit, tip_mid, peak_mid,
                     tuple(row["explicit"] for row in rows))


def figure_6(settings: StudySettings = FULL) -> FigureData:
    """Fig. 6: tip deflection at t = 2 s against eta, default and explicit integrators.

    The midpoint rule (A-stable) is bounded at every eta.  The paper's explicit central
    difference at the step whose stability limit falls at eta ~ 35 agrees with it below the
    limit and diverges above it: the paper's "beyond eta = 35 the tip deflection cannot be
    stable" is the integrator's limit, not the arm's.
    """
    sweep = fig6_sweep(settings)
    return FigureData("6", FIGURE_FILES["6"], "Fig. 6: tip deflection at t = 2 s against η "
                      f"(n = {settings.segments})", _fig6_panels(sweep),
                      _fig6_columns(sweep), _fig6_summary(sweep, settings),
                      "The arm is stable at every η; only the explicit scheme at a fixed step "
                      "diverges once η passes the value where that step is its stability "
                      "limit.")


def _fig6_explicit(sweep: Fig6Sweep) -> tuple[np.ndarray, ...]:
    """Explicit runs as arrays: tip at 2 s, peak, divergence time (nan), stable mask."""
    runs = sweep.explicit
    return (np.array([r.tip for r in runs]), np.array([r.peak for r in runs]),
            np.array([r.diverged_at if r.diverged else math.nan for r in runs]),
            ~np.array([r.diverged for r in runs]))


def _fig6_panels(sweep: Fig6Sweep) -> tuple[Panel, ...]:
    etas = sweep.etas
    tip_exp, _, diverged_at, stable = _fig6_explicit(sweep)
    curves_a = [Curve(etas, 1e6 * sweep.tip_mid[dt],
                      f"implicit midpoint (A-stable), dt = {dt:g} s", color=i, marker="o",
                      width=1.6) for i, dt in enumerate(sweep.tip_mid)]
    explicit_label = f"explicit central difference (paper), dt = {sweep.dt_explicit:.4g} s"
    curves_a.append(Curve(etas[stable], 1e6 * tip_exp[stable], explicit_label, color=3,
                          line="--", marker="s"))
    curves_b = [Curve(etas[stable], np.full(int(stable.sum()), FIG6_TIME),
                      "explicit: no divergence up to t = 2 s", color=3, line="",
                      marker="s"),
                Curve(etas[~stable], diverged_at[~stable],
                      f"explicit: time at which |tip| > {DIVERGENCE_FACTOR:g} × midpoint "
                      "peak (or overflow)", color=3, line="--", marker="x", width=1.6)]
    limit_line = ((sweep.eta_limit,
                   f"explicit stability limit at this dt: η = {sweep.eta_limit:.3f}"),)
    return (Panel("tip deflection at t = 2 s [µm]", tuple(curves_a),
                  xlabel="Kelvin-Voigt viscosity η [Pa s]", vlines=limit_line,
                  title="(a) tip deflection at t = 2 s (explicit points only where stable)",
                  legend_loc="lower right"),
            Panel("explicit run: divergence time [s]", tuple(curves_b),
                  xlabel="Kelvin-Voigt viscosity η [Pa s]", yscale="log",
                  vlines=limit_line, ylim=(1e-3, 5.0), legend_loc="upper right",
                  title="(b) when the explicit run diverges (the midpoint rule never does)"))


def _fig6_columns(sweep: Fig6Sweep) -> dict[str, np.ndarray]:
    tip_exp, peak_exp, diverged_at, _ = _fig6_explicit(sweep)
    columns = {"eta [Pa s]": sweep.etas}
    for dt in sweep.tip_mid:
        columns[f"tip_2s_midpoint_dt{dt:g} [m]"] = sweep.tip_mid[dt]
        columns[f"peak_tip_midpoint_dt{dt:g} [m]"] = sweep.peak_mid[dt]
    columns["tip_2s_explicit [m]"] = tip_exp
    columns["peak_tip_explicit [m]"] = peak_exp
    columns["explicit_diverged_at [s]"] = diverged_at
    return columns


def _fig6_summary(sweep: Fig6Sweep, settings: StudySettings) -> dict[str, float | str]:
    etas, runs = sweep.etas, sweep.explicit
    first_div = next((float(e) for e, r in zip(etas, runs) if r.diverged), math.nan)
    last_stable = max((float(e) for e, r in zip(etas, runs) if not r.diverged),
                      default=math.nan)
    # "bounded": finite and below 1 cm (50x the largest physical peak, 0.2 mm)
    bounded = all(bool(np.all(np.isfinite(v)) and np.all(v < 1e-2))
                  for v in sweep.peak_mid.values())
    summary: dict[str, float | str] = {
        "explicit step [s]": sweep.dt_explicit,
        "explicit stability limit crossed at eta [Pa s]": sweep.eta_limit,
        "largest stable eta of the sweep (explicit) [Pa s]": last_stable,
        "smallest diverging eta of the sweep (explicit) [Pa s]": first_div,
        "midpoint bounded at every eta": str(bounded),
        "midpoint peak |tip| over the sweep, max [m]": float(
            max(v.max() for v in sweep.peak_mid.values())),
    }
    for k, eta in enumerate(etas):
        text = f"{sweep.tip_mid[PRODUCT_DT][k]:.4e}"
        if settings.dt != PRODUCT_DT:
            text += f" (dt {settings.dt:g}: {sweep.tip_mid[settings.dt][k]:.4e})"
        r = runs[k]
        text += (f"; explicit diverged at t = {r.diverged_at:.3g} s" if r.diverged
                 else f"; explicit {r.tip:.4e}")
        summary[f"eta {eta:g}: tip(2 s) midpoint [m]"] = text
    return summary


# -- Fig. 7: the motor alone, and its closed form -------------------------------------------
def motor_closed_form(params: MotorParameters, t: np.ndarray, switches: Sequence[float],
                      voltages: Sequence[float],
                      load_inertia: float | None = None) -> dict[str, np.ndarray]:
    """Exact response of the motor of Eq. 37 to a piecewise-constant voltage, from rest.

    Superposition of step responses ``Delta V_k g(t - t_k)`` with the two roots
    ``s_1,2`` of ``L' J_e s^2 + R J_e s + (N K_m)^2 = 0`` (no load torque)::

        omega_step(t) = (1/g) [1 + (s2 e^{s1 t} - s1 e^{s2 t}) / (s1 - s2)]
        i_step(t)     = (1/L') (e^{s1 t} - e^{s2 t}) / (s1 - s2)
        theta_step(t) = (1/g) [t + (s2 (e^{s1 t} - 1)/s1 - s1 (e^{s2 t} - 1)/s2)/(s1 - s2)]

    with ``g = N K_m``.  Complex roots work the same way (the result is real).

    Parameters
    ----------
    params : MotorParameters
        Motor constants.
    t : ndarray
        Times, s.
    switches : sequence of float
        Times at which the voltage takes the next value (the first is usually 0), s.
    voltages : sequence of float
        Voltage from each switch on, V.
    load_inertia : float, optional
        Inertia at the load shaft replacing ``J`` (e.g. a rigid arm), kg m^2.

    Returns
    -------
    dict
        ``theta`` (rad), ``omega`` (rad/s), ``current`` (A), each shaped like ``t``.
    """
    je = (params.effective_inertia if load_inertia is None
          else load_inertia + params.gear_ratio ** 2 * params.rotor_inertia)
    g, lq, res = params.torque_gain, params.inductance, params.resistance
    disc = np.sqrt(complex((res * je) ** 2 - 4.0 * lq * je * g * g))
    s1, s2 = (-res * je + disc) / (2 * lq * je), (-res * je - disc) / (2 * lq * je)
    out = {name: np.zeros(t.shape) for name in ("theta", "omega", "current")}
    previous = 0.0
    for start, volts in zip(switches, voltages):
        dv, previous = volts - previous, volts
        tau = np.clip(t - start, 0.0, None)
        on = t >= start
        e1, e2 = np.exp(s1 * tau), np.exp(s2 * tau)
        omega = (1 + (s2 * e1 - s1 * e2) / (s1 - s2)) / g
        current = (e1 - e2) / (s1 - s2) / lq
        theta = (tau + (s2 * (e1 - 1) / s1 - s1 * (e2 - 1) / s2) / (s1 - s2)) / g
        out["omega"] += np.where(on, dv * omega.real, 0.0)
        out["current"] += np.where(on, dv * current.real, 0.0)
        out["theta"] += np.where(on, dv * theta.real, 0.0)
    return out


def square_wave_switches(duration: float) -> tuple[list[float], list[float]]:
    switches, voltages, k = [], [], 0
    while k * VOLTAGE_HALF_PERIOD < duration:
        switches.append(k * VOLTAGE_HALF_PERIOD)
        voltages.append(VOLTAGE_AMPLITUDE if k % 2 == 0 else -VOLTAGE_AMPLITUDE)
        k += 1
    return switches, voltages


def motor_alone_response(duration: float, dt: float,
                         params: MotorParameters | None = None) -> dict[str, np.ndarray]:
    """Section 6 motor alone, +-5 V: exact ZOH (matrix exponential) and closed form.

    Returns
    -------
    dict
        ``t`` (s), ``theta``, ``omega``, ``current`` (ZOH) and the same names with a
        ``closed_`` prefix (closed form).
    """
    params = params or MotorParameters()
    steps = int(round(duration / dt))
    t = np.arange(steps + 1) * dt
    signal = VoltageSquare(VOLTAGE_AMPLITUDE, VOLTAGE_HALF_PERIOD)
    inputs = np.array([signal(tk) for tk in t[:-1]])
    states = DCMotor(params).simulate(np.zeros(3), inputs, dt)
    closed = motor_closed_form(params, t, *square_wave_switches(duration))
    out = {"t": t, "theta": states[:, 0], "omega": states[:, 1], "current": states[:, 2]}
    out.update({f"closed_{k}": v for k, v in closed.items()})
    return out


def figure_7(settings: StudySettings = FULL) -> FigureData:
    """Fig. 7: the DC motor alone (Section 6, load J = 0.02 kg m^2), +-5 V."""
    dt = 1e-3
    r = motor_alone_response(5.0, dt)
    t = r["t"]
    marks = slice(None, None, 100)
    panels = []
    quantities = (("theta", "load angle θ [rad]", "rad"), ("omega", "load rate ω [rad/s]",
                                                           "rad/s"),
                  ("current", "armature current i [A]", "A"))
    columns = {"t [s]": t[::10]}
    motor = DCMotor(MotorParameters())
    for k, (name, ylabel, unit) in enumerate(quantities):
        panels.append(Panel(ylabel, (
            Curve(t, r[name], "Eq. 37, exact zero-order hold (matrix exponential)",
                  width=2.0),
            Curve(t[marks], r[f"closed_{name}"][marks], "closed form (step superposition)",
                  color=1, line="", marker="o")),
            title=f"({'abc'[k]}) {ylabel.split(' [')[0]}",
            vlines=((VOLTAGE_HALF_PERIOD, "voltage reversal"),)))
        columns[f"{name} [{unit}]"] = r[name][::10]
        columns[f"{name}_closed_form [{unit}]"] = r[f"closed_{name}"][::10]
    error = max(float(np.max(np.abs(r[n] - r[f"closed_{n}"])) / np.max(np.abs(r[n])))
                for n, _, _ in quantities)
    k25 = int(round(VOLTAGE_HALF_PERIOD / dt))
    summary = {"steady speed V/(N K_m) [rad/s]": motor.steady_speed(VOLTAGE_AMPLITUDE),
               "omega at 2.5 s [rad/s]": float(r["omega"][k25]),
               "theta at 5 s [rad]": float(r["theta"][-1]),
               "peak current [A]": float(np.max(np.abs(r["current"]))),
               "J_e [kg m^2]": MotorParameters().effective_inertia,
               "electrical time constant L'/R [s]": motor.electrical_time_constant,
               "ZOH vs closed form, max error (relative to peak)": error}
    return FigureData("7", FIGURE_FILES["7"], "Fig. 7: DC motor alone, ±5 V (Section 6, "
                      "J = 0.02 kg m², T_L = 0)", tuple(panels), columns, summary,
                      "The motor-alone model of Eq. 37 is linear: simulation and closed "
                      "form coincide.")


# -- the coupled motor + beam (Section 7) ---------------------------------------------------
def paper_eq44_matrices(segments: int = 8, eta: float | None = None,
                        params: MotorParameters | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """``A, B`` of the paper's Eq. 44 as printed, at rest, state ``[i, Z1, Z2]``.

    Rows ``i`` and ``Z1`` are the motor's Eq. 40-41 (``L' i' = V - R i - N K_m theta'``,
    ``Z1' = Z2``); the ``Z2`` rows are Eq. 43, the *average* of the motor's rate equation
    and the beam's Eq. 42::

        Z2' = 1/2 [ e_theta (N K_m / J_e) i - M^-1 K Z1 - M^-1 C Z2
                    + (M^-1 q - e_theta / J_e) T_L ]

    with ``M, C, K`` of the paper's runnable model (:data:`PAPER_MODEL`, lumped masses;
    the printed ``M`` is indefinite, see :func:`printed_mass`) at rest and
    ``J_e = J + N^2 J_m`` of the motor alone.  Input ``U = [V, T_L]``.

    Returns
    -------
    A : ndarray, shape (2n+3, 2n+3)
    B : ndarray, shape (2n+3, 2)
    """
    from ..model.statespace import second_order_matrices
    motor = params or MotorParameters()
    system = arm("torque", eta, "paper", segments)
    mass, damping, stiffness = second_order_matrices(system, system.rest_state())
    size = segments + 1
    je, g = motor.effective_inertia, motor.torque_gain
    a = np.zeros((2 * size + 1, 2 * size + 1))
    b = np.zeros((2 * size + 1, 2))
    a[0, 0] = -motor.resistance / motor.inductance
    a[0, 1 + size] = -g / motor.inductance
    b[0, 0] = 1.0 / motor.inductance
    a[1:1 + size, 1 + size:] = np.eye(size)
    minv = np.linalg.inv(mass)
    rows = slice(1 + size, 1 + 2 * size)
    a[rows, 1:1 + size] = -0.5 * minv @ stiffness
    a[rows, 1 + size:] = -0.5 * minv @ damping
    a[1 + size, 0] += 0.5 * g / je
    b[rows, 1] = 0.5 * minv[:, 0]
    b[1 + size, 1] -= 0.5 / je
    return a, b


def paper_coupled_response(duration: float, dt: float, segments: int = 8
                           ) -> dict[str, np.ndarray]:
    """Response of the paper's Eq. 44 as printed (:func:`paper_eq44_matrices`) to +-5 V
    with ``T_L = 0``, exact for the held input (matrix exponential).

    With ``T_L = 0`` the beam rows are forced by nothing (the motor torque enters the hub
    rate row only and every beam term is proportional to ``w``), so the tip stays at zero
    for ever, and the hub row reads ``theta'' = N K_m i / (2 J_e)``: the motor alone with
    twice its effective inertia (load inertia ``J + J_e``), whatever ``M`` is used.

    Returns
    -------
    dict
        ``t`` (s), ``theta`` (rad), ``omega`` (rad/s), ``current`` (A),
        ``tip_deflection`` (m).
    """
    from ..model.motor import zoh_discretise
    a, b = paper_eq44_matrices(segments)
    ad, bd = zoh_discretise(a, b, dt)
    steps = int(round(duration / dt))
    t = np.arange(steps + 1) * dt
    signal = VoltageSquare(VOLTAGE_AMPLITUDE, VOLTAGE_HALF_PERIOD)
    x = np.zeros((steps + 1, a.shape[0]))
    for k in range(steps):
        x[k + 1] = ad @ x[k] + bd @ signal(t[k])
    size = segments + 1
    return {"t": t, "current": x[:, 0], "theta": x[:, 1], "omega": x[:, 1 + size],
            "tip_deflection": x[:, size]}


def figure_coupled(settings: StudySettings = FULL) -> FigureData:
    """The coupled motor + beam response to +-5 V (Section 7), which the paper never shows.

    Overlaid: the consistent coupled model (motor torque on the hub, reflected rotor
    inertia, docs/paper-notes.md, item 8), the paper's model (stencil, no stiffening) coupled
    the same way,
    and the paper's Eq. 44 as printed (averaged equations): a rigid motor with doubled
    inertia and a beam that never deflects.
    """
    signal = VoltageSquare(VOLTAGE_AMPLITUDE, VOLTAGE_HALF_PERIOD)
    runs = {m: simulate(arm("motor", None, m, settings.segments), signal, settings.duration,
                        settings.dt, INTEGRATOR) for m in MODELS}
    printed = paper_coupled_response(settings.duration, settings.dt)
    t = runs["consistent"].column("t")
    sl = csv_rows(runs["consistent"], settings.csv_interval)
    quantities = (("theta", "hub angle θ [rad]", 1.0, "rad"),
                  ("omega", "hub rate dθ/dt [rad/s]", 1.0, "rad/s"),
                  ("current", "armature current i [A]", 1.0, "A"),
                  ("tip_deflection", "tip deflection w(L) [mm]", 1e3, "mm"))
    panels, columns = [], {"t [s]": t[sl]}
    for k, (col, ylabel, scale, unit) in enumerate(quantities):
        curves = [Curve(t, scale * runs[m].column(col), MODEL_LABELS[m], color=i,
                        line=_MODEL_LINES[m]) for i, m in enumerate(MODELS)]
        curves.append(Curve(printed["t"], scale * printed[col],
                            "paper's Eq. 43-44 as printed (averaged, T_L = 0)", color=2,
                            line=":", width=2.0))
        panels.append(Panel(ylabel, tuple(curves),
                            title=f"({'abcd'[k]}) {ylabel.split(' [')[0]}",
                            vlines=((VOLTAGE_HALF_PERIOD, "voltage reversal"),)))
        for m in MODELS:
            columns[f"{col}_{m} [{unit}]"] = scale * runs[m].column(col)[sl]
        columns[f"{col}_paper_eq44 [{unit}]"] = scale * printed[col][sl]
    k25 = int(round(VOLTAGE_HALF_PERIOD / settings.dt))
    rigid = motor_closed_form(MotorParameters(), t, *square_wave_switches(settings.duration),
                              load_inertia=arm("motor").beam.rigid_inertia)
    summary: dict[str, float | str] = {}
    for m, run in runs.items():
        tip = run.column("tip_deflection")
        summary[f"{m}: omega at 2.5 s [rad/s]"] = float(run.column("omega")[k25])
        summary[f"{m}: peak |tip| [m]"] = float(np.abs(tip).max())
        summary[f"{m}: theta at {settings.duration:g} s [rad]"] = float(
            run.column("theta")[-1])
    summary["rigid arm closed form: omega at 2.5 s [rad/s]"] = float(rigid["omega"][k25])
    summary["paper Eq. 44: omega at 2.5 s [rad/s]"] = float(printed["omega"][k25])
    summary["paper Eq. 44: peak |tip| [m]"] = 0.0
    summary["hub-axis inertia, consistent coupling [kg m^2]"] = arm("motor").hub_inertia
    summary["effective inertia, paper Eq. 44 (2 J_e) [kg m^2]"] = \
        2.0 * MotorParameters().effective_inertia
    return FigureData("coupled", FIGURE_FILES["coupled"],
                      "Section 7: DC motor + viscoelastic arm, ±5 V (η = 35 Pa s, "
                      f"n = {settings.segments})", tuple(panels), columns, summary,
                      "Coupled consistently, the motor drives the full hub inertia and the "
                      "beam deflects with the current; the printed Eq. 44 never deflects it.")


#: Figure builders by ``--figure`` key, in ``all`` order.
FIGURES: dict[str, Callable[[StudySettings], FigureData]] = {
    "3": figure_3, "4": figure_4, "5": figure_5, "6": figure_6, "7": figure_7,
    "coupled": figure_coupled, "spinup": figure_spinup, "extensions": figure_extensions}
