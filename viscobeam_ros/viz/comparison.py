"""Figures of the side-by-side comparison of docs/control.md, "Side by side"
(:mod:`viscobeam_ros.studies.comparison`): the tip deflection of every method, and the
residual vibration against the error in the first mode's frequency.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from . import render
from .spec import MM_PER_M, Curve, Panel

#: Line width of the many overlaid runs, points.
THIN = 1.0
#: Per cent per unit (the frequency error axis).
PERCENT = 100.0


def plot_comparison(runs: Sequence, methods: Sequence[str], path: Path,
                    title: str = "") -> Path:
    """Tip deflection of every method (one colour each), one panel per arm and reference.

    Parameters
    ----------
    runs : sequence of MethodRun
        A :func:`~viscobeam_ros.studies.comparison.comparison_study`.
    methods : sequence of str
        The method labels in colour order.
    path : Path
        PNG to write.
    title : str, optional
        Figure title.

    Returns
    -------
    Path
        The file written.
    """
    panels = []
    for arm, profile in dict.fromkeys((r.arm, r.profile) for r in runs):
        curves = tuple(Curve(r.result.t, MM_PER_M * r.result.tip_deflection, r.method,
                             color=list(methods).index(r.method), width=THIN)
                       for r in runs if (r.arm, r.profile) == (arm, profile))
        window = (runs[0].metrics.residual_from, "residual window from")
        panels.append(Panel("tip deflection [mm]", curves, vlines=(window,),
                            title=f"{arm}, {profile}"))
    return render.save(render.build_figure(panels, title), path)


def plot_robustness(runs: Sequence, methods: Sequence[str], path: Path,
                    title: str = "") -> Path:
    """Residual tip RMS (mm, log scale) against the first mode's frequency error (%), one
    curve per method, of a :func:`~viscobeam_ros.studies.comparison.robustness_study`.

    Returns
    -------
    Path
        The file written.
    """
    curves = []
    for k, method in enumerate(methods):
        mine = sorted((r for r in runs if r.method == method),
                      key=lambda r: r.extra["error"])
        curves.append(Curve(np.array([PERCENT * r.extra["error"] for r in mine]),
                            np.array([MM_PER_M * r.metrics.residual_rms for r in mine]),
                            method, color=k, marker="o"))
    panel = Panel("residual tip RMS [mm]", tuple(curves), yscale="log",
                  xlabel="first-mode frequency error of the design [%] (plant / design - 1)")
    return render.save(render.build_figure([panel], title), path)
