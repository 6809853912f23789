"""The sensitivity curve of an input shaper (residual vibration against the mode's
frequency), as a figure for :mod:`viscobeam_ros.viz.render`.  docs/control.md, "Input
shaping".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..control.shaping import Shaper
from . import render
from .spec import Curve, Panel

#: Frequency axis of the curve: from 0 to this multiple of the highest design frequency,
#: with this many points.
SPAN = 2.0
POINTS = 2001
#: Per cent per unit (the residual is drawn in % of the unshaped vibration).
PERCENT = 100.0


def sensitivity_curves(shaper: Shaper, points: int = POINTS) -> dict[str, np.ndarray]:
    """The residual vibration on a frequency grid, at each design mode's damping.

    Returns
    -------
    dict
        ``frequency_hz`` (Hz) and ``residual_mode_<k>`` (fraction of the unshaped
        vibration) for each design mode ``k`` (1-based in the shaper's order).
    """
    top = SPAN * max(m.frequency_hz for m in shaper.modes)
    f = np.linspace(0.0, top, points)
    columns = {"frequency_hz": f}
    for k, mode in enumerate(shaper.modes, start=1):
        columns[f"residual_mode_{k}"] = shaper.residual(f, mode.damping)
    return columns


def plot_sensitivity(shaper: Shaper, path: str | Path, title: str = "") -> Path:
    """Draw :func:`sensitivity_curves` with the tolerance and the design frequencies to a
    PNG; returns the file written."""
    columns = sensitivity_curves(shaper)
    f = columns["frequency_hz"]
    curves = [Curve(f, PERCENT * columns[f"residual_mode_{k}"],
                    f"damping {mode.damping:.3g} (mode at {mode.frequency_hz:.4g} Hz)", k - 1)
              for k, mode in enumerate(shaper.modes, start=1)]
    curves.append(Curve(np.array([f[0], f[-1]]), np.full(2, PERCENT * shaper.tolerance),
                        f"tolerance {PERCENT * shaper.tolerance:g} %", len(curves), "--"))
    marks = tuple((m.frequency_hz, f"{m.frequency_hz:.4g} Hz") for m in shaper.modes)
    panel = Panel("residual vibration [% of unshaped]", tuple(curves),
                  xlabel="mode frequency f [Hz]", vlines=marks)
    caption = (f"{shaper.kind} shaper: {shaper.times.size} impulses over "
               f"{shaper.duration:.4g} s")
    return render.save(render.build_figure([panel], title or f"{shaper.kind} sensitivity",
                                           caption), path)
