"""Robustness of the LQG design to the payload: one design, plants with other payloads.

:func:`payload_robustness` designs :class:`~viscobeam_ros.control.controllers.LQGController`
on a plant model with a given payload (and flexible joint), closes it offline around plants
carrying other payloads, and measures each manoeuvre; beside it the LQG redesigned for the
true payload shows what the mismatch costs.  :func:`robustness_markdown` renders the table of
docs/control.md (``./dev docs control-robustness``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..model.parameters import ArmParameters
from ..model.system import ArmSystem
from ..control.closed_loop import ManoeuvreMetrics, closed_loop, manoeuvre_metrics
from ..control.controllers import LQGController
from ..control.design import LQGDesign

#: Model extensions of the study, on top of the soft arm: a 0.1 kg tip payload (the strip
#: itself is 0.17 kg) and a 20 N m/rad flexible joint (joint mode 6.1 Hz, first mode 1.7 Hz).
STUDY_EXTENSIONS = {"payload.mass": 0.1, "joint.flexible": True, "joint.stiffness": 20.0}
#: Payloads of the plants the design is tried on, kg.
STUDY_PAYLOADS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3)
#: Manoeuvre: hub-angle step (rad), duration (s), start of the residual window (s), step (s).
STUDY_TARGET, STUDY_DURATION, STUDY_RESIDUAL_FROM, STUDY_DT = 1.0, 6.0, 4.0, 1e-3


@dataclass(frozen=True)
class RobustnessRow:
    """One plant payload: the fixed design's manoeuvre and the redesigned one's.

    Attributes
    ----------
    payload : float
        Payload of the plant, kg.
    design_payload : float
        Payload the fixed design assumed, kg.
    fixed, matched : ManoeuvreMetrics
        The manoeuvre with the fixed design and with the LQG designed for this payload.
    stable : bool
        Whether the fixed design's loop around the linearised plant is stable (every
        closed-loop eigenvalue of plant, estimator and gain inside the unit circle).
    """

    payload: float
    design_payload: float
    fixed: ManoeuvreMetrics
    matched: ManoeuvreMetrics
    stable: bool


def loop_matrix(controller: LQGController, plant: LQGController) -> np.ndarray:
    """The discrete loop of ``controller``'s fixed gains around the linear model of
    ``plant`` (another :class:`LQGController`, used for its discrete model), state
    ``[x, x_prior]``: the plant with the observer-based controller
    ``x_post = x_prior + L (C x - C_c x_prior)``, ``V = -K x_post``,
    ``x_prior+ = A_c x_post + B_c V``.  Shape (n + m, n + m)."""
    a, bv, c = (np.asarray(plant.model.A), np.asarray(plant.model.B)[:, 0],
                np.asarray(plant.model.C))
    ac, bc, cc = (np.asarray(controller.model.A), np.asarray(controller.model.B)[:, 0],
                  np.asarray(controller.model.C))
    gain, obs = controller.gain, controller.estimator_gain
    n, m = a.shape[0], ac.shape[0]
    post_x, post_e = obs @ c, np.eye(m) - obs @ cc
    closed = np.zeros((n + m, n + m))
    closed[:n, :n] = a - np.outer(bv, gain @ post_x)
    closed[:n, n:] = -np.outer(bv, gain @ post_e)
    closed[n:, :n] = (ac - np.outer(bc, gain)) @ post_x
    closed[n:, n:] = (ac - np.outer(bc, gain)) @ post_e
    return closed


def loop_is_stable(controller: LQGController, plant: LQGController) -> bool:
    """Whether every eigenvalue of :func:`loop_matrix` lies inside the unit circle."""
    return bool(np.max(np.abs(np.linalg.eigvals(loop_matrix(controller, plant)))) < 1.0)


def _manoeuvre(plant: ArmParameters, controller: LQGController) -> ManoeuvreMetrics:
    result = closed_loop(ArmSystem(plant, "motor"), controller, STUDY_TARGET, STUDY_DURATION,
                         STUDY_DT)
    return manoeuvre_metrics(result.t, result.theta, result.tip_deflection, result.voltage,
                             STUDY_TARGET, STUDY_RESIDUAL_FROM)


def payload_robustness(params: ArmParameters, payloads: Sequence[float] = STUDY_PAYLOADS,
                       design: LQGDesign | None = None) -> list[RobustnessRow]:
    """The LQG designed on ``params`` (its ``payload.mass`` is the design payload) around
    plants that differ from it only in ``payload.mass``.

    Parameters
    ----------
    params : ArmParameters
        Design plant (e.g. the soft arm with :data:`STUDY_EXTENSIONS`).
    payloads : sequence of float
        Plant payloads, kg.
    design : LQGDesign, optional
        Weights and noise levels (default: :class:`LQGDesign` defaults).

    Returns
    -------
    list of RobustnessRow
    """
    design = design or LQGDesign()
    fixed = LQGController(params, design)
    rows = []
    for mass in payloads:
        plant = params.with_values({"payload.mass": float(mass)})
        matched = LQGController(plant, design)
        rows.append(RobustnessRow(float(mass), params.payload.mass, _manoeuvre(plant, fixed),
                                  _manoeuvre(plant, matched), loop_is_stable(fixed, matched)))
    return rows


def _seconds(value: float) -> str:
    return "not settled" if math.isnan(value) else f"{value:.2f} s"


def robustness_markdown(rows: Sequence[RobustnessRow]) -> str:
    """The Markdown table of :func:`payload_robustness` (docs/control.md)."""
    head = ("plant payload", "settling (2 %)", "overshoot", "final error", "peak tip",
            "residual tip RMS", "residual tip peak", "linear loop",
            "redesigned: settling", "redesigned: residual RMS")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        f, m = row.fixed, row.matched
        mark = " (design)" if row.payload == row.design_payload else ""
        lines.append("| " + " | ".join((
            f"{row.payload:g} kg{mark}", _seconds(f.settling_time), f"{100 * f.overshoot:.1f} %",
            f"{100 * f.final_error:.2g} %", f"{1e3 * f.tip_peak:.1f} mm",
            f"{1e3 * f.residual_rms:.3g} mm", f"{1e3 * f.residual_peak:.3g} mm",
            "stable" if row.stable else "unstable", _seconds(m.settling_time),
            f"{1e3 * m.residual_rms:.3g} mm")) + " |")
    return "\n".join(lines) + "\n"
