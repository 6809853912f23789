"""Figures of runs: a recorded run (bag, MCAP or CSV) and an offline closed-loop manoeuvre.

Both are panels of :mod:`viscobeam_ros.viz.spec` drawn by :mod:`viscobeam_ros.viz.render`;
what ``viscobeam plot``, ``viscobeam control --plot`` and the demo show: docs/recording.md and
docs/control.md.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from . import render
from .spec import MM_PER_M, Curve, Panel

#: Panels of a run plot: (column, axis label, scale to the unit of the label).
RUN_QUANTITIES = (("theta", "hub angle θ [rad]", 1.0),
                  ("omega", "hub rate θ̇ [rad/s]", 1.0),
                  ("tip_deflection", "tip deflection [mm]", 1e3),
                  ("voltage", "motor voltage [V]", 1.0),
                  ("current", "motor current [A]", 1.0))
#: Palette index of the reference and limit lines (black).
REFERENCE_COLOR_INDEX = 6
#: Width of thin reference lines, points.
THIN = 1.0


def default_plot_path(path: Path) -> Path:
    """``run.csv`` -> ``run.png``; bag directory ``run/`` -> ``run.png`` beside it."""
    path = Path(path)
    if path.is_dir():
        return path.parent / f"{path.resolve().name}.png"
    return path.with_suffix(".png")


def run_caption(run) -> str:
    """One line on where the samples of ``run`` (a :class:`~viscobeam_ros.io.tables.
    RunTable`) come from."""
    kind = {"bag": "bag", "mcap": "MCAP file", "db3": "sqlite3 file", "csv": "CSV"}[run.kind]
    span = float(run.t[-1]) - float(run.t[0])  # Python floats: no overflow warning
    text = f"{kind} {run.source}: {len(run)} samples over {span:.3g} s"
    if run.kind != "csv":
        text += " (time axis: joint_states stamps)"
    return text


def plot_run(run, path: Path, title: str = "", caption: str = "",
             marks: Sequence[tuple[float, str]] = (), xlabel: str = "time t [s]") -> Path:
    """Draw the five time histories of ``run`` (a :class:`~viscobeam_ros.io.tables.RunTable`).

    Parameters
    ----------
    run : viscobeam_ros.io.tables.RunTable
        The run; a column that is all ``nan`` is drawn as an empty panel saying so.
    path : Path
        PNG file to write.
    title, caption : str
        Figure title and the line under the panels.
    marks : sequence of (float, str)
        Vertical lines (time, label) drawn on every panel.
    xlabel : str
        Label of the time axes.

    Returns
    -------
    Path
        The file written.
    """
    t = run.t
    shown = render.drawable(t)
    shown = shown[np.isfinite(shown)]
    xlim = (float(shown.min()), float(shown.max())) if shown.size > 1 else None
    if xlim is not None and not xlim[1] > xlim[0]:
        xlim = None
    panels = []
    for column, label, scale in RUN_QUANTITIES:
        curves = []
        if column == "theta" and run.has("reference"):
            curves.append(Curve(t, run["reference"], "reference", color=REFERENCE_COLOR_INDEX,
                                line="--", width=THIN))
        with np.errstate(over="ignore", invalid="ignore"):  # beyond MAX_DRAWN: not drawn
            values = scale * run[column]
        curves.append(Curve(t, values, "hub angle" if curves else "", color=0, width=1.2))
        text = "" if run.has(column) else f"no {column.replace('_', ' ')} in this log"
        panels.append(Panel(label, tuple(curves), xlabel=xlabel, vlines=tuple(marks),
                            xlim=xlim, text=text))
    return render.save(render.build_figure(panels, title, caption), path)


def undrawn_notes(run) -> list[str]:
    """What :func:`plot_run` cannot draw of ``run``: finite values beyond the drawable
    range (:data:`~viscobeam_ros.viz.render.MAX_DRAWN` in the panel's unit), one line per
    column, e.g. ``"2 values of theta beyond +-1e+300 rad not drawn"``."""
    notes = []
    for column, label, scale in (("t", "s", 1.0),) + tuple(
            (c, lab[lab.rindex("[") + 1:-1], sc) for c, lab, sc in RUN_QUANTITIES):
        raw = np.asarray(run[column], dtype=float)
        with np.errstate(over="ignore", invalid="ignore"):
            beyond = int(np.sum(np.isfinite(raw) & ~(np.abs(scale * raw) <= render.MAX_DRAWN)))
        if beyond:
            notes.append(f"{beyond} values of {column} beyond +-{render.MAX_DRAWN:g} {label} "
                         f"not drawn")
    return notes


def plot_manoeuvre(result, metrics, title: str, voltage_limit: float, path: Path) -> Path:
    """Hub angle and reference, tip deflection and voltage of a closed-loop run.

    Parameters
    ----------
    result : viscobeam_ros.control.closed_loop.ClosedLoopResult
        The run.
    metrics : viscobeam_ros.control.closed_loop.ManoeuvreMetrics
        Its metrics (settling time and the residual window are marked).
    title : str
        Figure title.
    voltage_limit : float
        Saturation, drawn as dashed lines, V.
    path : Path
        PNG file to write.

    Returns
    -------
    Path
        The file written.
    """
    m = metrics
    t = result.t
    marks = [(m.residual_from, "residual window from")]
    if not math.isnan(m.settling_time):
        marks.insert(0, (m.settling_time, f"settled ({100 * m.band:g} % band)"))
    limit = np.full(t.size, voltage_limit)
    panels = (
        Panel("hub angle θ [rad]",
              (Curve(t, result.reference, "reference", color=REFERENCE_COLOR_INDEX, line="--",
                     width=THIN),
               Curve(t, result.theta, "hub angle", color=0)), vlines=tuple(marks)),
        Panel("tip deflection [mm]",
              (Curve(t, MM_PER_M * result.tip_deflection, "tip deflection", color=1,
                     width=THIN),), vlines=tuple(marks)),
        Panel("voltage [V]",
              (Curve(t, result.voltage, "voltage", color=2, width=THIN),
               Curve(t, limit, f"limit ±{voltage_limit:g} V", color=REFERENCE_COLOR_INDEX,
                     line="--", width=THIN),
               Curve(t, -limit, "", color=REFERENCE_COLOR_INDEX, line="--", width=THIN)),
              vlines=tuple(marks)),
    )
    caption = (f"settling {m.settling_time:.2f} s ({100 * m.band:g} %), overshoot "
               f"{100 * m.overshoot:.2g} %, peak tip {MM_PER_M * m.tip_peak:.3g} mm, residual "
               f"RMS {MM_PER_M * m.residual_rms:.3g} mm (t ≥ {m.residual_from:g} s), peak "
               f"{m.voltage_peak:.3g} V")
    return render.save(render.build_figure(panels, title, caption), path)


#: Line style of the step runs and of the profile runs in :func:`plot_profile_study`.
STUDY_LINES = {"step": "--", "profile": "-"}


def plot_profile_study(runs, path: Path, title: str = "") -> Path:
    """Hub angle, tip deflection and voltage of a
    :func:`~viscobeam_ros.studies.profiles.profile_study`: every run in one panel each.

    Returns
    -------
    Path
        The file written.
    """
    return _plot_study(runs, path, title,
                       lambda r: f"{r.controller.upper()}, {r.profile}",
                       lambda r: 0 if r.controller == "pd" else 1,
                       lambda r: r.profile == "step")


def plot_sensor_study(runs, path: Path, title: str = "") -> Path:
    """Hub angle, tip deflection and voltage of a
    :func:`~viscobeam_ros.studies.sensors.sensor_study`: ideal sensors dashed, the
    profile's solid, one colour per controller design.

    Returns
    -------
    Path
        The file written.
    """
    colors: dict[str, int] = {}
    return _plot_study(runs, path, title, lambda r: f"{r.label}, {r.sensors}",
                       lambda r: colors.setdefault(r.label, len(colors)),
                       lambda r: r.sensors == "ideal")


def _plot_study(runs, path: Path, title: str, label_of, color_of, dashed) -> Path:
    """Three panels (hub angle, tip, voltage) of study ``runs`` (each with ``result`` and
    ``metrics``), the residual window marked; ``dashed(run)`` draws a baseline run dashed."""
    panels = []
    for label, column, scale in (("hub angle θ [rad]", "theta", 1.0),
                                 ("tip deflection [mm]", "tip_deflection", MM_PER_M),
                                 ("voltage [V]", "voltage", 1.0)):
        curves = tuple(
            Curve(run.result.t, scale * getattr(run.result, column), label_of(run),
                  color=color_of(run), line=STUDY_LINES["step" if dashed(run) else "profile"],
                  width=THIN)
            for run in runs)
        window = (runs[0].metrics.residual_from, "residual window from")
        panels.append(Panel(label, curves, vlines=(window,)))
    caption = "; ".join(f"{label_of(r)}: residual RMS "
                        f"{MM_PER_M * r.metrics.residual_rms:.3g} mm" for r in runs)
    return render.save(render.build_figure(panels, title, caption), path)
