"""The worked example of docs/identification.md: calibrate the twin to a hidden "rig", then
design on it.

:func:`worked_example` drives the rig (the lab arm with E, eta, I_H, K_m and R changed,
:data:`RIG`: in no config file) through its sensors with a PRBS, identifies the five keys
from config/lab_arm.yaml (:func:`~viscobeam_ros.identify.fit.identify`), validates on a
chirp with other noise, and runs the 1 rad manoeuvre of docs/control.md on the rig with an
LQG designed on the nominal twin, on the fitted twin and on the rig itself.
:func:`example_markdown` renders its tables and :func:`plot_example` its figure
(``./dev docs identification-example``).  The runs are offline: a lock-step graph
recording gives the same samples (test/e2e/test_lockstep_determinism.py), and the graph
itself is measured in bench/bench_identify.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..control.closed_loop import ClosedLoopResult, ManoeuvreMetrics, measured_manoeuvre
from ..control.controllers import make_controller
from ..control.frf import full_record_response, h1_estimate, model_modes, modes_from_peaks
from ..identify.data import CHANNELS, FitData
from ..identify.fit import FitResult, identify
from ..identify.report import estimate_rows, fit_rows
from ..io.markdown import fmt, table
from ..model.parameters import ArmParameters
from ..model.system import ArmSystem
from ..sim.signals import Chirp, InputSignal, Prbs
from ..sim.simulator import simulate
from .sensors import LAB_LQG_DESIGN, STUDY_DT, STUDY_RESIDUAL_FROM, STUDY_TARGET

#: The hidden rig: changes of +20, -20, +15, +12 and -12.5 % from config/lab_arm.yaml.
RIG = {"beam.youngs_modulus": 8.4e10, "beam.viscosity": 3.2e7, "hub.inertia": 0.020,
       "motor.torque_constant": 0.056, "motor.resistance": 1.05}
#: Noise seeds of the estimation and the validation runs.
ESTIMATION_SEED, VALIDATION_SEED = 11, 12
#: Estimation: a PRBS of 3 V with 50 ms bits; validation: a chirp of 2 V, 0.5 to 20 Hz.
PRBS_AMPLITUDE, PRBS_BIT, ESTIMATION_DURATION = 3.0, 0.05, 10.0
CHIRP_AMPLITUDE, CHIRP_START, CHIRP_END, VALIDATION_DURATION = 2.0, 0.5, 20.0, 5.0
#: The frequency response: a chirp of 3 V, 0.5 to 30 Hz (the second mode, 15-17 Hz, well
#: inside the band), 20 s, its noise seed; two modes.
FRF_AMPLITUDE, FRF_END, FRF_DURATION, FRF_SEED, FRF_MODES = 3.0, 30.0, 20.0, 13, 2
#: Duration of the manoeuvre, s (docs/control.md's 1 rad step, 4 s: the residual window
#: from 2 s).
MANOEUVRE_DURATION = 4.0


def rig(base: ArmParameters, seed: int = ESTIMATION_SEED) -> ArmParameters:
    """The rig: ``base`` (the lab arm) with :data:`RIG` and the noise seed ``seed``."""
    return base.with_values(dict(RIG, **{"sensors.seed": seed}))


def recorded(params: ArmParameters, signal: InputSignal, duration: float,
             source: str) -> FitData:
    """A run of ``params`` as its sensors report it (what a recording of it holds)."""
    result = simulate(ArmSystem(params), signal, duration, STUDY_DT)
    channels = {c: result.measured[f"measured_{c}"] for c in CHANNELS}
    return FitData(STUDY_DT, result.column("voltage"), True, channels, source)


@dataclass(frozen=True)
class Manoeuvre:
    """The 1 rad manoeuvre on the rig with an LQG designed on ``twin``."""

    twin: str
    result: ClosedLoopResult
    metrics: ManoeuvreMetrics


@dataclass(frozen=True)
class WorkedExample:
    """What :func:`worked_example` found: the fit and the three manoeuvres."""

    fit: FitResult
    nominal: ArmParameters
    manoeuvres: tuple[Manoeuvre, ...]
    #: Modes (Hz, damping ratio) of the rig's chirp recording, of the nominal twin and of
    #: the fitted one.
    modes: dict[str, list[tuple[float, float]]]


def worked_example(nominal: ArmParameters) -> WorkedExample:
    """Identify the rig from ``nominal`` (config/lab_arm.yaml), then the LQG manoeuvres."""
    estimation = recorded(rig(nominal), Prbs(PRBS_AMPLITUDE, PRBS_BIT, ESTIMATION_DURATION,
                                             seed=1), ESTIMATION_DURATION, "PRBS run")
    validation = recorded(rig(nominal, VALIDATION_SEED),
                          Chirp(CHIRP_AMPLITUDE, CHIRP_START, CHIRP_END,
                                VALIDATION_DURATION), VALIDATION_DURATION, "chirp run")
    fit = identify(nominal, estimation, tuple(RIG), validation)
    sweep = recorded(rig(nominal, FRF_SEED), Chirp(FRF_AMPLITUDE, CHIRP_START, FRF_END,
                                                   FRF_DURATION), FRF_DURATION, "chirp")
    outputs = {"theta": sweep.channels["theta"], "tip_deflection": sweep.channels["tip"],
               "current": sweep.channels["current"]}
    found = modes_from_peaks(h1_estimate(sweep.command, outputs, sweep.dt),
                             full_record_response(sweep.command, outputs, sweep.dt), FRF_MODES)
    modes = {"rig recording (frf)": [(m.frequency_hz, m.damping_ratio) for m in found]}
    for twin, params in (("nominal twin", nominal), ("fitted twin", fit.params)):
        modes[twin] = [(m.frequency_hz, m.damping_ratio)
                       for m in model_modes(ArmSystem(params))[:FRF_MODES]]
    plant = ArmSystem(rig(nominal), drive="motor")
    manoeuvres = []
    for twin, params in (("nominal", nominal), ("fitted", fit.params), ("rig", rig(nominal))):
        controller = make_controller("lqg", params, LAB_LQG_DESIGN)
        result, metrics = measured_manoeuvre(plant, controller, STUDY_TARGET, STUDY_TARGET,
                                             MANOEUVRE_DURATION, STUDY_RESIDUAL_FROM,
                                             STUDY_DT)
        manoeuvres.append(Manoeuvre(twin, result, metrics))
    return WorkedExample(fit, nominal, tuple(manoeuvres), modes)


def example_markdown(example: WorkedExample, figure: str) -> str:
    """The generated part of docs/identification.md, "Worked example"."""
    fit = example.fit
    truth = {k: v for k, v in RIG.items()}
    estimates = [row + ((fmt(truth[row[0]], 6),
                         f"{(fit.params.to_flat()[row[0]] / truth[row[0]] - 1) * 100:+.3f} %")
                        if row[0] in truth else ("-", "-"))
                 for row in estimate_rows(fit)]
    header = ("quantity", "unit", "lab_arm.yaml", "fitted", "std. error", "95 % interval",
              "change", "rig (hidden)", "error")
    fits = table(("channel", "noise level (SI)", "PRBS fit %", "chirp (held-out) fit %"),
                 fit_rows(fit))
    rows = []
    for m in example.manoeuvres:
        x = m.metrics
        settling = "not settled" if math.isnan(x.settling_time) else f"{x.settling_time:.3f} s"
        rows.append((f"LQG on the {m.twin} twin", settling, f"{100 * x.overshoot:.3g} %",
                     f"{1e3 * x.residual_rms:.3g} mm", f"{1e3 * x.residual_peak:.3g} mm"))
    lqg = table(("design", "settling (2 %)", "overshoot",
                 f"residual tip RMS (t >= {STUDY_RESIDUAL_FROM:g} s)", "residual tip peak"),
                rows)
    warnings = "".join(f"- {w}\n" for w in fit.warnings) or "None.\n"
    mode_rows = [(source,) + tuple(f"{f:.4g} Hz, {z:.4g}" for f, z in values)
                 + ("-",) * (FRF_MODES - len(values)) for source, values in example.modes.items()]
    frf = table(("", *(f"mode {k + 1}: frequency, damping ratio" for k in range(FRF_MODES))),
                mode_rows)
    return (f"\nFirst `viscobeam frf` of a {FRF_DURATION:g} s chirp ({FRF_AMPLITUDE:g} V, "
            f"{CHIRP_START:g} to {FRF_END:g} Hz) of the rig: its modes against the nominal "
            f"twin's say the twin is off (and, after the fit, the fitted twin's):\n\n{frf}\n\n"
            f"Identified from a {ESTIMATION_DURATION:g} s PRBS ({PRBS_AMPLITUDE:g} V, "
            f"{PRBS_BIT * 1e3:g} ms bits) of the rig through the lab arm's sensors; "
            f"{fit.evaluations} simulations and {fit.jacobians} batched Jacobians; reduced "
            f"chi-square {fit.scale:.3g}:\n\n"
            f"{table(header, estimates, 'llrrrrrrr')}\n\n"
            f"Fit per channel, (1 - NRMSE) x 100, on the estimation run and on a "
            f"{VALIDATION_DURATION:g} s chirp ({CHIRP_AMPLITUDE:g} V, {CHIRP_START:g} to "
            f"{CHIRP_END:g} Hz) with other noise, which the fit never saw:\n\n{fits}\n\n"
            f"Warnings of the fit:\n\n{warnings}\n"
            f"The {STUDY_TARGET:g} rad manoeuvre of docs/control.md on the rig (its sensors "
            f"and amplifier), with the LQG of the lab arm (`use_hub_rate = false`) designed "
            f"on each twin:\n\n{lqg}\n\n![residual vibration on the rig]({figure})\n\n")


def plot_example(example: WorkedExample, path: Path) -> Path:
    """The figure: held-out hub angle and tip (measured, fitted twin), and the tip on the
    rig under the LQG of each twin."""
    from ..viz.render import render
    from ..viz.spec import Curve, FigureData, Panel
    fit = example.fit
    t = np.arange(fit.validation_measured["theta"].size) * fit.dt
    panels = [Panel(label, (Curve(t, fit.validation_measured[c], "rig (measured)", 0),
                            Curve(t, fit.validation_prediction[c], "fitted twin", 1, "--")),
                    title=f"held-out chirp: {c}, fit {fit.validation[c]:.2f} %")
              for c, label in (("theta", "hub angle [rad]"), ("tip", "tip deflection [m]"))]
    curves = tuple(Curve(m.result.t, m.result.tip_deflection * 1e3,
                         f"LQG on the {m.twin} twin", k, "-" if k < 2 else ":")
                   for k, m in enumerate(example.manoeuvres))
    panels.append(Panel("tip deflection [mm]", curves, title="1 rad on the rig",
                        vlines=((STUDY_RESIDUAL_FROM, "residual window"),)))
    late = [m.result.t >= STUDY_RESIDUAL_FROM for m in example.manoeuvres]
    panels.append(Panel("tip deflection [mm]", tuple(
        Curve(m.result.t[k], m.result.tip_deflection[k] * 1e3, c.label, c.color, c.line)
        for m, k, c in zip(example.manoeuvres, late, curves)),
        title=f"residual vibration on the rig (t >= {STUDY_RESIDUAL_FROM:g} s)"))
    columns = {"t_validation": t}
    for m in example.manoeuvres:
        columns[f"tip_{m.twin}"] = m.result.tip_deflection
    size = max(v.size for v in columns.values())
    columns = {k: np.pad(np.asarray(v, dtype=float), (0, size - v.size),
                         constant_values=np.nan) for k, v in columns.items()}
    return render(FigureData("identification", path.stem, "Calibrating the twin to the rig",
                             tuple(panels), columns), path)
