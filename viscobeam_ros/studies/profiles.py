"""A reference step against a minimum-jerk move, for PD and LQG: the study of docs/control.md,
"Trajectories" (``./dev docs control-profiles``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from ..control.closed_loop import ClosedLoopResult, ManoeuvreMetrics, measured_manoeuvre
from ..control.controllers import make_controller
from ..control.trajectory import MINIMUM_JERK, MinimumJerk
from ..model.parameters import ArmParameters
from ..model.system import ArmSystem

#: The study of docs/control.md: plant (a config of ``config/``) and duration of the
#: minimum-jerk move, s.
STUDY_CONFIG = "soft_arm.yaml"
STUDY_MOVE_TIME = 1.0


@dataclass(frozen=True)
class ProfileRun:
    """One run of :func:`profile_study`: controller, profile, the run and its metrics."""

    controller: str
    profile: str
    result: ClosedLoopResult
    metrics: ManoeuvreMetrics


def profile_study(params: ArmParameters, move_time: float, target: float = 1.0,
                  duration: float = 4.0, residual_from: float = 2.0,
                  dt: float = 1e-3) -> list[ProfileRun]:
    """A reference step against a minimum-jerk move of ``move_time`` s, for PD and LQG.

    Each controller (default design) closes the loop around the arm with ``params`` for
    ``duration`` s, once stepping the reference to ``target`` at ``t = 0`` and once tracking
    :class:`~viscobeam_ros.control.trajectory.MinimumJerk` ``(0, target, move_time)``.  The
    residual window starts at ``residual_from`` (it should be after the move).  The table of
    docs/control.md, "Trajectories", is :func:`profile_table` of this study.
    """
    system = ArmSystem(params, drive="motor")
    runs = []
    for kind in ("pd", "lqg"):
        for profile, reference in (("step", target),
                                   (f"{MINIMUM_JERK}:{move_time:g}",
                                    MinimumJerk(0.0, target, move_time))):
            result, metrics = measured_manoeuvre(system, make_controller(kind, params),
                                                 reference, target, duration, residual_from,
                                                 dt)
            runs.append(ProfileRun(kind, profile, result, metrics))
    return runs


def profile_table(runs: Sequence[ProfileRun]) -> str:
    """Markdown table of a :func:`profile_study`: settling, overshoot, tip and voltage."""
    frm = runs[0].metrics.residual_from
    rows = ["| controller | reference | settling (2 %) | overshoot | peak tip | residual RMS "
            f"(t ≥ {frm:g} s) | residual peak | peak voltage |", "|" + "---|" * 8]
    for run in runs:
        m = run.metrics
        rows.append(f"| {run.controller.upper()} | {run.profile} | {m.settling_time:.3f} s | "
                    f"{100 * m.overshoot:.3g} % | {1e3 * m.tip_peak:.3g} mm | "
                    f"{1e3 * m.residual_rms:.3g} mm | {1e3 * m.residual_peak:.3g} mm | "
                    f"{m.voltage_peak:.3g} V |")
    return "\n".join(rows) + "\n"
