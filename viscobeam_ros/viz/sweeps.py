"""Figures of a parameter sweep (``viscobeam sweep --plot``): what each draws, docs/studies.md.

One varied key: a sensitivity curve per metric (metric against the value); two: a heat map
per metric; a Monte Carlo study: a histogram per metric with its spec lines and pass rates.
Input is plain columns (the result table), so this module does not depend on the sweep
engine.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from . import render
from .spec import Curve, HeatMap, Histogram, Panel

#: Palette index of spec lines (black).
SPEC_COLOR = 6
#: Bars of a Monte Carlo histogram (at most; fewer for few runs).
HISTOGRAM_BINS = 30


def _finite(values: np.ndarray) -> bool:
    return bool(np.any(np.isfinite(values)))


def sweep_panels(columns: Mapping[str, np.ndarray], varied: Sequence[tuple[str, str]],
                 metrics: Sequence[tuple[str, str, float]], monte_carlo: bool,
                 specs: Sequence[tuple[str, str, float, np.ndarray]] = ()
                 ) -> tuple[Panel, ...]:
    """The panels of a sweep figure.

    Parameters
    ----------
    columns : mapping of str to ndarray, each shape (runs,)
        The result table (numbers; failed runs ``nan``).
    varied : sequence of (str, str)
        Varied column and its axis label, in ``--vary`` order (one or two for a grid).
    metrics : sequence of (str, str, float)
        Metric column, axis label, scale from the column's unit to the label's; metrics
        without a finite value are left out.
    monte_carlo : bool
        Histograms instead of curves / heat maps.
    specs : sequence of (str, str, float, ndarray)
        Spec lines drawn on the histograms: metric, text (``settling_time<=2``), limit in
        the metric's unit, and which runs meet it (bool, shape (runs,)).

    Raises
    ------
    ValueError
        For a grid of more than two varied keys, or nothing to draw.
    """
    shown = [(name, label, scale) for name, label, scale in metrics
             if _finite(np.asarray(columns[name], dtype=float))]
    if not shown:
        raise ValueError("no metric has a finite value: nothing to plot")
    if monte_carlo:
        return tuple(_histogram(columns, name, label, scale, specs)
                     for name, label, scale in shown)
    if len(varied) == 1:
        key, xlabel = varied[0]
        x = np.asarray(columns[key], dtype=float)
        order = np.argsort(x, kind="stable")
        return tuple(Panel(label, (Curve(x[order], scale * np.asarray(columns[name],
                                                                      float)[order],
                                         color=k, marker="o"),),
                           xlabel=xlabel, title=f"({chr(97 + k)}) {label.split(' [')[0]}")
                     for k, (name, label, scale) in enumerate(shown))
    if len(varied) == 2:
        return tuple(_heatmap(columns, varied, name, label, scale, k)
                     for k, (name, label, scale) in enumerate(shown))
    raise ValueError(f"a plot shows one or two varied keys (a curve or a heat map), this "
                     f"grid has {len(varied)}")


def _heatmap(columns, varied, name: str, label: str, scale: float, k: int) -> Panel:
    (xkey, xlabel), (ykey, ylabel) = varied
    x = np.asarray(columns[xkey], dtype=float)
    y = np.asarray(columns[ykey], dtype=float)
    xs, ys = np.unique(x), np.unique(y)
    z = np.full((ys.size, xs.size), np.nan)
    z[np.searchsorted(ys, y), np.searchsorted(xs, x)] = scale * np.asarray(columns[name],
                                                                           dtype=float)
    return Panel(ylabel, (), xlabel=xlabel, heatmap=HeatMap(xs, ys, z, label),
                 title=f"({chr(97 + k)}) {label.split(' [')[0]}")


def _histogram(columns, name: str, label: str, scale: float, specs) -> Panel:
    values = scale * np.asarray(columns[name], dtype=float)
    finite = values[np.isfinite(values)]
    lines = [(text, limit, meets) for metric, text, limit, meets in specs if metric == name]
    vlines = tuple((scale * limit, f"spec {text}") for text, limit, _ in lines)
    note = f"{finite.size} of {values.size} runs finite"
    for text, _, meets in lines:
        ok = np.asarray(meets, dtype=bool)
        note += f"; {int(ok.sum())} ({100 * ok.mean():.1f} %) meet {text}"
    bins = max(1, min(HISTOGRAM_BINS, finite.size // 3 or 1))
    return Panel("runs", (), xlabel=label, vlines=vlines, text=note,
                 histograms=(Histogram(values, color=0, bins=bins),),
                 title=label.split(" [")[0])


def plot_sweep(path: Path, columns: Mapping[str, np.ndarray],
               varied: Sequence[tuple[str, str]], metrics: Sequence[tuple[str, str, float]],
               monte_carlo: bool, specs: Sequence[tuple[str, str, float, np.ndarray]] = (),
               title: str = "", caption: str = "") -> Path:
    """Draw :func:`sweep_panels` to a PNG file; returns the file written."""
    panels = sweep_panels(columns, varied, metrics, monte_carlo, specs)
    return render.save(render.build_figure(panels, title, caption), path)
