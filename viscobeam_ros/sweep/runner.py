"""One task of a sweep: a batch of runs and their metrics (the core-facing side).

:func:`run_batch` is what a Dask task (or the in-process executor) calls: it builds each
point's model, runs it exactly as ``viscobeam simulate`` / ``viscobeam control`` would, and
returns one row per run.  A run's row is a pure function of its point and the
:class:`RunPlan` (no state is shared between runs), so the execution does not change the
numbers.  The metrics: docs/studies.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..control.closed_loop import ClosedLoopResult, closed_loop, manoeuvre_metrics
from ..control.controllers import make_controller
from ..io.tables import write_table
from ..model.parameters import ArmParameters
from ..model.system import ArmSystem
from ..sim.batch import simulate_batch
from ..sim.integrators import IntegrationError
from ..sim.simulator import SimulationResult

#: Metric columns of a row: name -> (unit, definition).  Order of the result file.
METRICS = {
    "peak_tip": ("m", "largest |tip deflection| over the run"),
    "tip_rms": ("m", "RMS tip deflection from --residual-from to the end"),
    "final_theta": ("rad", "hub angle at the end"),
    "theta_error": ("rad", "|final hub angle - target| (closed loop)"),
    "settling_time": ("s", "time from which |theta - target| stays within the band "
                           "(closed loop; nan: never settles)"),
    "overshoot": ("", "largest excursion beyond the target, fraction of the step "
                      "(closed loop)"),
    "peak_voltage": ("V", "largest |armature voltage| (motor drive)"),
    "peak_current": ("A", "largest |armature current| (motor drive)"),
    "dissipated_energy": ("J", "energy dissipated over the run (beam damping, armature "
                               "resistance), the integrator's energy ledger"),
}
#: Status columns of a row after the metrics.
DIVERGED, ERROR = "diverged", "error"
#: File name of a run's trace in ``--keep-traces DIR``.
TRACE_NAME = "run_{run:06d}.csv"


@dataclass(frozen=True)
class Point:
    """One run of a sweep: its index and one value per varied key (in the plan's key order)."""

    run: int
    values: tuple


@dataclass(frozen=True)
class RunPlan:
    """What every run of a sweep shares (sent once to each worker).

    Attributes
    ----------
    params : ArmParameters
        The base model; a point's model keys replace its values.
    keys : tuple of str
        The varied keys (model keys, or ``design.<name>``).
    duration, dt : float
        Simulated time and step, s.
    signal : input signal or None
        Open-loop input; ``None`` for a closed loop.
    controller : str or None
        ``"pd"`` or ``"lqg"`` for a closed loop towards ``target`` (rad).
    design : dict
        Base design values of the controller.
    design_on : {"nominal", "run"}
        Model the controller is designed on: the base model (a fixed controller on an
        uncertain plant) or each run's model.
    residual_from, band : float
        Residual window start (s) and settling band (fraction of the step).
    integrator : str
        Integrator of the open-loop runs.
    traces : str or None
        Directory to write each run's CSV to (``--keep-traces``).
    """

    params: ArmParameters
    keys: tuple[str, ...]
    duration: float
    dt: float
    signal: Any = None
    controller: str | None = None
    target: float | None = None
    design: dict = field(default_factory=dict)
    design_on: str = "nominal"
    residual_from: float = 0.0
    band: float = 0.02
    integrator: str = "auto"
    traces: str | None = None

    @property
    def steps(self) -> int:
        """Steps of ``dt`` in the run (``viscobeam simulate``'s rounding)."""
        return int(round(self.duration / self.dt))


def run_batch(points: Sequence[Point], plan: RunPlan) -> list[dict]:
    """Run a batch of points; one row (dict) per point, in the points' order.

    This is the one function a sweep task calls: the open-loop runs of a batch go through
    :func:`_simulate_all`, one batched compiled call.

    A failed run (bad parameter combination, failed design, divergence) gives a row with
    its ``error`` text and ``nan`` metrics; it never stops the batch.
    """
    rows: dict[int, dict] = {}
    ready = []
    for point in points:
        try:
            ready.append((point, *_build(point, plan)))
        except Exception as exc:  # noqa: BLE001 - any failure is that run's result
            rows[point.run] = _failed(point, plan, exc)
    if plan.controller is None:
        results = _simulate_all([system for _, system, _ in ready], plan)
    else:
        results = [_closed_loop(system, controller, plan) for _, system, controller in ready]
    for (point, system, _), result in zip(ready, results):
        if isinstance(result, Exception):
            rows[point.run] = _failed(point, plan, result)
            continue
        try:
            rows[point.run] = _row(point, plan, _metrics(result, system, plan))
            _keep_trace(point, plan, result)
        except Exception as exc:  # noqa: BLE001 - e.g. the trace cannot be written
            rows[point.run] = _failed(point, plan, exc)
    return [rows[point.run] for point in points]


def _build(point: Point, plan: RunPlan):
    """The point's system (and controller): the plan's model with the point's values."""
    model, design = {}, dict(plan.design)
    for key, value in zip(plan.keys, point.values):
        if key.startswith("design."):
            design[key[len("design."):]] = value
        else:
            model[key] = value
    params = plan.params.with_values(model)
    if plan.controller is None:
        return ArmSystem(params, plan.signal.drive), None
    system = ArmSystem(params, drive="motor")
    model = plan.params if plan.design_on == "nominal" else params
    return system, make_controller(plan.controller, model, design)


def _simulate_all(systems: Sequence[ArmSystem],
                  plan: RunPlan) -> list[SimulationResult | Exception]:
    """The open-loop runs of one batch, each result or the exception that ended it: one
    :func:`~viscobeam_ros.sim.batch.simulate_batch` call (it groups the arms by state
    layout, runs each group in one compiled call and gives every arm the result of its own
    :func:`~viscobeam_ros.sim.simulator.simulate`, bit for bit; a diverged arm is its
    :class:`IntegrationError`)."""
    # a diverging run overflows in the energy book-keeping a few steps before the
    # integrator raises IntegrationError (as in ``viscobeam simulate``)
    with np.errstate(over="ignore", invalid="ignore"):
        return simulate_batch(systems, plan.signal, plan.steps * plan.dt, plan.dt,
                              plan.integrator)


def _closed_loop(system: ArmSystem, controller, plan: RunPlan):
    try:
        return closed_loop(system, controller, plan.target, plan.duration, plan.dt,
                           track_energy=True)
    except Exception as exc:  # noqa: BLE001 - the run's result is its failure
        return exc


def _metrics(result, system: ArmSystem, plan: RunPlan) -> dict[str, float]:
    """The :data:`METRICS` of one finished run."""
    motor = system.layout.has_current
    if isinstance(result, ClosedLoopResult):
        m = manoeuvre_metrics(result.t, result.theta, result.tip_deflection, result.voltage,
                              plan.target, plan.residual_from, plan.band)
        return {"peak_tip": m.tip_peak, "tip_rms": m.residual_rms,
                "final_theta": m.final_theta,
                "theta_error": abs(m.final_theta - plan.target),
                "settling_time": m.settling_time, "overshoot": m.overshoot,
                "peak_voltage": m.voltage_peak,
                "peak_current": float(np.abs(result.current).max()),
                "dissipated_energy": float(result.dissipated_energy[-1])}
    t, tip = result.column("t"), result.column("tip_deflection")
    window = t >= plan.residual_from
    return {"peak_tip": float(np.abs(tip).max()),
            "tip_rms": float(np.sqrt(np.mean(tip[window] ** 2))),
            "final_theta": float(result.column("theta")[-1]),
            "theta_error": math.nan, "settling_time": math.nan, "overshoot": math.nan,
            "peak_voltage": float(np.abs(result.column("voltage")).max()) if motor
            else math.nan,
            "peak_current": float(np.abs(result.column("current")).max()) if motor
            else math.nan,
            "dissipated_energy": float(result.column("dissipated_energy")[-1])}


def _row(point: Point, plan: RunPlan, metrics: dict[str, float], diverged: bool = False,
         error: str = "") -> dict:
    row: dict[str, Any] = {"run": point.run}
    row.update(zip(plan.keys, point.values))
    row.update(metrics)
    row[DIVERGED] = diverged
    row[ERROR] = error
    return row


def _failed(point: Point, plan: RunPlan, exc: BaseException) -> dict:
    text = " ".join(str(exc).split()) or type(exc).__name__
    if not isinstance(exc, (ValueError, IntegrationError)):
        text = f"{type(exc).__name__}: {text}"
    return _row(point, plan, dict.fromkeys(METRICS, math.nan),
                diverged=isinstance(exc, IntegrationError), error=text)


def _keep_trace(point: Point, plan: RunPlan, result) -> None:
    if plan.traces is not None:
        write_table(Path(plan.traces) / TRACE_NAME.format(run=point.run), result.columns())
