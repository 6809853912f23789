"""The controllers on ideal sensors and on a lab rig's: what the Kalman filter buys.

:func:`sensor_study` runs the 1 rad manoeuvre of docs/control.md with PD and LQG around the
soft arm twice, on ideal sensors and on the sensors and amplifier of a hardware profile
(``config/lab_arm.yaml``), plus the LQG designed for that profile (its hub rate not trusted:
``use_hub_rate = false``, the filter estimates it from the encoder angle);
:func:`sensor_table` renders the table of docs/control.md, "On real sensors: the lab arm"
(``./dev docs control-lab-arm``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..model.parameters import ArmParameters
from ..model.system import ArmSystem
from ..control.closed_loop import ClosedLoopResult, ManoeuvreMetrics, measured_manoeuvre
from ..control.controllers import make_controller

#: Manoeuvre: hub-angle step (rad), duration (s), start of the residual window (s), step (s).
STUDY_TARGET, STUDY_DURATION, STUDY_RESIDUAL_FROM, STUDY_DT = 1.0, 4.0, 2.0, 1e-3
#: The LQG design for the lab rig's sensors: the encoder's rate (a count per tick is 1.5
#: rad/s) is left out of the measurement, the filter estimates the rate from the angle.
LAB_LQG_DESIGN = {"use_hub_rate": False}


@dataclass(frozen=True)
class SensorRun:
    """One manoeuvre of the study.

    Attributes
    ----------
    controller : str
        ``"pd"`` or ``"lqg"``.
    sensors : str
        ``"ideal"`` or the profile's name.
    design : dict
        Design values changed from the defaults.
    result : ClosedLoopResult
    metrics : ManoeuvreMetrics
    voltage_rms : float
        RMS of the voltage acting over the whole run, V.
    """

    controller: str
    sensors: str
    design: Mapping[str, Any]
    result: ClosedLoopResult
    metrics: ManoeuvreMetrics
    voltage_rms: float

    @property
    def label(self) -> str:
        design = ", ".join(f"{k} = {str(v).lower()}" for k, v in self.design.items())
        return f"{self.controller.upper()}{f' ({design})' if design else ''}"


def sensor_study(ideal: ArmParameters, profile: ArmParameters,
                 profile_name: str = "lab_arm") -> list[SensorRun]:
    """PD and LQG (default designs) on ``ideal`` and on ``profile`` (the same arm with its
    ``sensors.*`` and ``actuator.*``), and the LQG of :data:`LAB_LQG_DESIGN` on
    ``profile``."""
    cases = [("pd", "ideal", ideal, {}), ("lqg", "ideal", ideal, {}),
             ("pd", profile_name, profile, {}), ("lqg", profile_name, profile, {}),
             ("lqg", profile_name, profile, LAB_LQG_DESIGN)]
    runs = []
    for kind, sensors, params, design in cases:
        result, metrics = measured_manoeuvre(
            ArmSystem(params, drive="motor"), make_controller(kind, params, design),
            STUDY_TARGET, STUDY_TARGET, STUDY_DURATION, STUDY_RESIDUAL_FROM, STUDY_DT)
        runs.append(SensorRun(kind, sensors, dict(design), result, metrics,
                              float(np.sqrt(np.mean(result.voltage ** 2)))))
    return runs


def sensor_table(runs: Sequence[SensorRun]) -> str:
    """Markdown table of a :func:`sensor_study`."""
    frm = runs[0].metrics.residual_from
    rows = ["| controller | sensors | settling (2 %) | overshoot | final error | residual tip "
            f"RMS (t ≥ {frm:g} s) | residual tip peak | voltage RMS |", "|" + "---|" * 8]
    for run in runs:
        m = run.metrics
        settling = "not settled" if math.isnan(m.settling_time) else f"{m.settling_time:.3f} s"
        rows.append(f"| {run.label} | {run.sensors} | {settling} | {100 * m.overshoot:.3g} % | "
                    f"{100 * m.final_error:.3g} % | {1e3 * m.residual_rms:.3g} mm | "
                    f"{1e3 * m.residual_peak:.3g} mm | {run.voltage_rms:.3g} V |")
    return "\n".join(rows) + "\n"
