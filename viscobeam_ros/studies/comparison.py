"""Vibration suppression side by side: PD, PD + ZV / ZVD / EI, LQG, LQG + ZVD and MPC on
the soft arm and the lab arm, and their robustness to an unknown payload.

:func:`comparison_study` runs every method on both arms for a 1 rad step and a minimum-jerk
move; :func:`comparison_table` renders the table of docs/control.md, "Side by side";
:func:`robustness_study` runs the step on plants whose first flexible mode is up to 30 %
off the design's (a payload the design did not know), :func:`robustness_table` its
table.  ``./dev docs control-comparison``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from ..control.closed_loop import ClosedLoopResult, ManoeuvreMetrics, measured_manoeuvre
from ..control.controllers import make_controller
from ..control.shaping import model_modes, shaper_for_model
from ..control.trajectory import MinimumJerk
from ..model.parameters import ArmParameters
from ..model.system import ArmSystem
from .sensors import LAB_LQG_DESIGN

#: The methods compared: (label, controller, shaper).
METHODS = (("PD", "pd", "none"), ("PD + ZV", "pd", "zv"), ("PD + ZVD", "pd", "zvd"),
           ("PD + EI", "pd", "ei"), ("LQG", "lqg", "none"), ("LQG + ZVD", "lqg", "zvd"),
           ("MPC", "mpc", "none"))
#: Manoeuvre: hub-angle target (rad), run length and residual window start (s), simulator
#: step (s), duration of the minimum-jerk move (s).
TARGET, DURATION, RESIDUAL_FROM, DT, MOVE_TIME = 1.0, 4.0, 2.0, 1e-3, 1.0
#: Errors of the plant's first-mode frequency against the design's (fraction).
FREQUENCY_ERRORS = (-0.3, -0.15, 0.0, 0.15, 0.3)
#: Bisection of the payload mass for a frequency ratio: bracket (kg) and iterations (the
#: bracket over 2^40: far below a microgram).
PAYLOAD_BRACKET = (0.0, 5.0)
BISECTION_STEPS = 40


@dataclass(frozen=True)
class MethodRun:
    """One manoeuvre of one method.

    Attributes
    ----------
    method, arm, profile : str
        Method label (:data:`METHODS`), arm (``soft_arm`` / ``lab_arm``), reference.
    result : ClosedLoopResult
    metrics : ManoeuvreMetrics
    energy : float
        Electrical energy drawn from the amplifier, ``int max(V i, 0) dt``, J
        (regeneration not credited).
    extra : dict
        Plant notes (the robustness study: the frequency error).
    """

    method: str
    arm: str
    profile: str
    result: ClosedLoopResult
    metrics: ManoeuvreMetrics
    energy: float
    extra: Mapping[str, Any] = field(default_factory=dict)


def _energy(result: ClosedLoopResult, dt: float) -> float:
    """``sum max(V i, 0) dt`` over the run, J (the voltage held over each step)."""
    return float(np.sum(np.maximum(result.voltage[:-1] * result.current[:-1], 0.0)) * dt)


def _controller(method: tuple[str, str, str], design_params: ArmParameters,
                lab: bool):
    """The method's controller designed on ``design_params`` (the lab arm's LQG/MPC design
    without the encoder's rate, as in docs/control.md, "On real sensors")."""
    _, kind, shaper = method
    values = LAB_LQG_DESIGN if lab and kind != "pd" else {}
    controller = make_controller(kind, design_params, values)
    controller.set_shaper(shaper_for_model(design_params, shaper))
    return controller


def method_run(label: str, plant: ArmParameters, design: ArmParameters, arm: str,
               profile: str, lab: bool, extra: Mapping[str, Any] | None = None) -> MethodRun:
    """The manoeuvre ``profile`` (``"step"`` or ``"minimum-jerk:T"``) of method ``label``
    (of :data:`METHODS`) designed on ``design``, around ``plant``."""
    method = next(m for m in METHODS if m[0] == label)
    reference = TARGET if profile == "step" else MinimumJerk(0.0, TARGET, MOVE_TIME)
    result, metrics = measured_manoeuvre(ArmSystem(plant, drive="motor"),
                                         _controller(method, design, lab), reference, TARGET,
                                         DURATION, RESIDUAL_FROM, DT)
    return MethodRun(method[0], arm, profile, result, metrics, _energy(result, DT),
                     dict(extra or {}))


def comparison_study(soft: ArmParameters, lab: ArmParameters) -> list[MethodRun]:
    """Every method of :data:`METHODS` on ``soft`` (ideal sensors) and ``lab`` (the same arm
    with a rig's sensors and amplifier), a 1 rad step and a minimum-jerk move of
    :data:`MOVE_TIME` s; each designed on the arm it drives."""
    runs = []
    for arm, params, is_lab in (("soft_arm", soft, False), ("lab_arm", lab, True)):
        for profile in ("step", f"minimum-jerk:{MOVE_TIME:g}"):
            runs += [method_run(m[0], params, params, arm, profile, is_lab)
                     for m in METHODS]
    return runs


def _cell(value: float, scale: float, digits: str, unit: str) -> str:
    return "not settled" if math.isnan(value) else f"{scale * value:{digits}} {unit}"


def comparison_table(runs: Sequence[MethodRun]) -> str:
    """Markdown table of a :func:`comparison_study`."""
    frm = runs[0].metrics.residual_from
    rows = ["| arm | reference | method | settling (2 %) | overshoot | residual tip RMS "
            f"(t ≥ {frm:g} s) | peak tip | peak voltage | energy drawn |", "|" + "---|" * 9]
    for run in runs:
        m = run.metrics
        rows.append(f"| {run.arm} | {run.profile} | {run.method} | "
                    f"{_cell(m.settling_time, 1.0, '.3f', 's')} | {100 * m.overshoot:.3g} % | "
                    f"{1e3 * m.residual_rms:.3g} mm | {1e3 * m.tip_peak:.3g} mm | "
                    f"{m.voltage_peak:.3g} V | {run.energy:.3g} J |")
    return "\n".join(rows) + "\n"


# -- robustness to the first mode's frequency --------------------------------------------------
def first_mode_hz(params: ArmParameters) -> float:
    """Frequency of the lowest oscillating flexible mode of the arm, Hz."""
    return model_modes(params)[0].frequency_hz


def with_payload_for(params: ArmParameters, ratio: float) -> ArmParameters:
    """``params`` with the tip payload mass (kg, a point mass) that puts the first mode at
    ``ratio`` (<= 1) times its frequency without one, by bisection."""
    if ratio >= 1.0:
        return params
    target = ratio * first_mode_hz(params)
    low, high = PAYLOAD_BRACKET
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (low + high)
        if first_mode_hz(params.with_values({"payload.mass": mid})) > target:
            low = mid
        else:
            high = mid
    return params.with_values({"payload.mass": 0.5 * (low + high)})


def robustness_study(soft: ArmParameters, errors: Sequence[float] = FREQUENCY_ERRORS,
                     methods: Sequence[str] = tuple(m[0] for m in METHODS)
                     ) -> list[MethodRun]:
    """The step of every method on plants whose first mode is ``(1 + e)`` times the
    design's, for each ``e`` of ``errors``: a payload the design did not know (``e < 0``:
    the plant carries it) or one it assumed but the plant lacks (``e > 0``: the design
    model carries the payload that lowers its mode to ``1 / (1 + e)`` of the bare arm's).
    ``methods``: labels of :data:`METHODS` (default all)."""
    runs = []
    for e in errors:
        if e <= 0.0:
            plant, design = with_payload_for(soft, 1.0 + e), soft
        else:
            plant, design = soft, with_payload_for(soft, 1.0 / (1.0 + e))
        measured = first_mode_hz(plant) / first_mode_hz(design) - 1.0
        extra = {"error": e, "measured_error": measured,
                 "payload_kg": (plant if e <= 0 else design).payload.mass}
        runs += [method_run(m, plant, design, "soft_arm", "step", False, extra)
                 for m in methods]
    return runs


def robustness_table(runs: Sequence[MethodRun]) -> str:
    """Markdown table: residual tip RMS (mm) of each method at each frequency error."""
    errors = sorted({r.extra["error"] for r in runs})
    by = {(r.method, r.extra["error"]): r for r in runs}
    payload = {e: next(r.extra for r in runs if r.extra["error"] == e) for e in errors}
    head = " | ".join(f"{100 * e:+.0f} % ({payload[e]['payload_kg']:.3g} kg "
                      f"{'on the plant' if e < 0 else 'in the design' if e > 0 else 'none'})"
                      for e in errors)
    frm = runs[0].metrics.residual_from
    rows = [f"| method (residual tip RMS, t ≥ {frm:g} s) | {head} |",
            "|" + "---|" * (len(errors) + 1)]
    for method in dict.fromkeys(r.method for r in runs):
        cells = " | ".join(f"{1e3 * by[method, e].metrics.residual_rms:.3g} mm"
                           for e in errors)
        rows.append(f"| {method} | {cells} |")
    return "\n".join(rows) + "\n"
