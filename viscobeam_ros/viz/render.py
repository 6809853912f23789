"""Drawing figures with matplotlib, headless: one PNG per figure, panels stacked top to bottom.

The only module of the package that imports matplotlib.  :func:`render` draws any
:class:`~viscobeam_ros.viz.spec.FigureData`, :func:`build_figure` any panels; figures are
built on :class:`matplotlib.figure.Figure` with the Agg canvas, never through ``pyplot`` (no
display, no global state).  Conventions (units on every axis, one colour per run, the
Okabe-Ito palette): docs/recording.md.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Sequence

import numpy as np
import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..io.files import atomic_output
from .spec import Curve, FigureData, HeatMap, Panel

#: Line colours by curve colour index (Okabe & Ito 2008), cycled beyond its length.
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000",
           "#F0E442")
#: Colour of vertical reference lines.
REFERENCE_COLOR = "0.45"
#: Colour map of heat maps (perceptually uniform, readable in grey).
HEATMAP_COLORMAP = "viridis"
#: Opacity of histogram bars (overlapping histograms stay visible).
HISTOGRAM_ALPHA = 0.75
#: Figure width, inches, and height of one panel, inches.
FIGURE_WIDTH = 10.0
PANEL_HEIGHT = 2.7
#: Resolution of the PNG files, dots per inch (1000 px wide).
DPI = 100
#: Font sizes, points.
FONT_SIZE = 10
LEGEND_FONT_SIZE = 8.5
#: Characters per caption line.
CAPTION_WIDTH = 130
#: Largest magnitude drawn, in the units of the axes: values beyond it are left out (the
#: axis range, its margins and ticks of larger values overflow float64 inside matplotlib).
MAX_DRAWN = 1e300
#: rc settings of every figure (matplotlib.rc_context).
RC = {"font.size": FONT_SIZE, "axes.titlesize": FONT_SIZE, "axes.labelsize": FONT_SIZE,
      "legend.fontsize": LEGEND_FONT_SIZE}


#: Axes coordinates and alignment of :attr:`Panel.text_loc` values.
_TEXT_PLACES = {"upper left": (0.01, 0.95, "left", "top"),
                "upper center": (0.5, 0.95, "center", "top"),
                "lower right": (0.99, 0.05, "right", "bottom")}


def color(index: int) -> str:
    """Colour of curve colour index ``index``."""
    return PALETTE[index % len(PALETTE)]


def _legend_key(panel: Panel) -> tuple[str, ...]:
    return tuple(c.label for c in panel.curves if c.label) + tuple(
        label for _, label in panel.vlines)


def drawable(values) -> np.ndarray:
    """``values`` as floats with what cannot be drawn (non-finite, beyond
    :data:`MAX_DRAWN`) replaced by ``nan``, i.e. a gap in the line."""
    values = np.asarray(values, dtype=float)
    return np.where(np.abs(values) <= MAX_DRAWN, values, np.nan)


def _draw_curve(ax, curve: Curve, log: bool) -> None:
    x = drawable(curve.x)
    y = drawable(curve.y)
    if log:  # log axes cannot show zeros or non-finite values: leave gaps
        y = np.where(np.isfinite(y) & (y > 0), y, np.nan)
    ax.plot(x, y, linestyle=curve.line or "none", marker=curve.marker or None,
            color=color(curve.color), linewidth=curve.width,
            markersize=5 if curve.marker else None, label=curve.label or None,
            markerfacecolor="none" if curve.marker in ("o", "s", "^") and curve.line
            else None)


def draw_panel(ax, panel: Panel, legend: bool = True) -> None:
    """Draw one :class:`~viscobeam_ros.viz.spec.Panel` on matplotlib axes ``ax``."""
    log = panel.yscale == "log"
    if panel.heatmap is not None:
        _draw_heatmap(ax, panel.heatmap)
    for histogram in panel.histograms:
        values = np.asarray(histogram.values, dtype=float)
        ax.hist(values[np.isfinite(values)], bins=histogram.bins, color=color(histogram.color),
                alpha=HISTOGRAM_ALPHA, label=histogram.label or None)
    for curve in panel.curves:
        _draw_curve(ax, curve, log)
    for x, label in panel.vlines:
        ax.axvline(x, color=REFERENCE_COLOR, linestyle="-.", linewidth=1.0, label=label)
    if log:
        ax.set_yscale("log")
    if panel.xscale == "log":
        ax.set_xscale("log")
    if panel.xlim is not None:
        ax.set_xlim(*panel.xlim)
        _autoscale_y(ax, panel, log)
    if panel.ylim is not None:
        ax.set_ylim(*panel.ylim)
    # every text is plain: a '$' in a file name or a title is not mathtext
    ax.set_xlabel(panel.xlabel, parse_math=False)
    ax.set_ylabel(panel.ylabel, parse_math=False)
    if panel.title:
        ax.set_title(panel.title, loc="left", fontsize=FONT_SIZE, parse_math=False)
    ax.grid(True, which="major", alpha=0.35)
    if panel.text:
        x, y, ha, va = _TEXT_PLACES.get(panel.text_loc, _TEXT_PLACES["upper left"])
        ax.text(x, y, panel.text, transform=ax.transAxes, va=va, ha=ha,
                fontsize=LEGEND_FONT_SIZE, parse_math=False,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.8"})
    if legend and _legend_key(panel):
        ax.legend(fontsize=LEGEND_FONT_SIZE, loc=panel.legend_loc, framealpha=0.85)


def _draw_heatmap(ax, heatmap: HeatMap) -> None:
    """Coloured cells centred on the grid points, and a colour bar."""
    z = np.ma.masked_invalid(np.asarray(heatmap.z, dtype=float))
    mesh = ax.pcolormesh(np.asarray(heatmap.x, float), np.asarray(heatmap.y, float), z,
                         shading="nearest", cmap=HEATMAP_COLORMAP)
    ax.figure.colorbar(mesh, ax=ax, label=heatmap.label)


def _autoscale_y(ax, panel: Panel, log: bool) -> None:
    """Fit the y range to the data inside the x limits (matplotlib does not)."""
    lo, hi = panel.xlim
    values = []
    for curve in panel.curves:
        x, y = drawable(curve.x), drawable(curve.y)
        inside = (x >= lo) & (x <= hi) & np.isfinite(y)
        if log:
            inside &= y > 0
        values.append(y[inside])
    values = np.concatenate(values) if values else np.array([])
    if values.size == 0:
        return
    bottom, top = float(values.min()), float(values.max())
    if log:
        ax.set_ylim(bottom / 1.5, top * 1.5)
    else:  # halves first: no overflow for values up to MAX_DRAWN
        pad = 0.16 * (top / 2 - bottom / 2) or 0.1 * abs(top) or 1.0
        ax.set_ylim(bottom - pad, top + pad)


def build_figure(panels: Sequence[Panel], title: str = "", caption: str = "",
                 legend_columns: int = 3) -> Figure:
    """A :class:`matplotlib.figure.Figure` with ``panels`` stacked vertically.

    Parameters
    ----------
    panels : sequence of Panel
        Panels, top to bottom.
    title : str
        Figure title.
    caption : str
        A sentence under the panels (wrapped).
    legend_columns : int
        Columns of the figure-wide legend, drawn above the panels when every panel shows
        the same curves (else each panel gets its own legend).

    Returns
    -------
    matplotlib.figure.Figure
        Attached to an Agg canvas (``figure.savefig`` works without a display).
    """
    n = len(panels)
    shared = n > 1 and all(_legend_key(p) == _legend_key(panels[0]) for p in panels)
    caption = textwrap.fill(caption, CAPTION_WIDTH) if caption else ""
    caption_lines = caption.count("\n") + 1 if caption else 0
    title_space = 0.32 if title else 0.1
    legend_space = 0.0
    if shared:
        rows = math.ceil(len(_legend_key(panels[0])) / legend_columns)
        legend_space = 0.2 * rows + 0.1
    top_space = title_space + legend_space
    bottom_space = 0.1 + 0.19 * caption_lines
    height = PANEL_HEIGHT * n + top_space + bottom_space
    fig = Figure(figsize=(FIGURE_WIDTH, height), dpi=DPI)
    FigureCanvasAgg(fig)
    with matplotlib.rc_context(RC):
        axes = fig.subplots(n, 1, squeeze=False)[:, 0]
        for ax, panel in zip(axes, panels):
            draw_panel(ax, panel, legend=not shared)
        if title:
            fig.suptitle(title, fontsize=FONT_SIZE + 2, y=1.0 - 0.08 / height, va="top",
                         parse_math=False)
        if shared:
            handles, labels = _shared_handles(panels[0])
            fig.legend(handles, labels, loc="upper center", ncol=legend_columns,
                       fontsize=LEGEND_FONT_SIZE + 0.5, frameon=False,
                       bbox_to_anchor=(0.5, 1.0 - title_space / height))
        if caption:
            fig.text(0.5, 0.06 / height, caption, ha="center", va="bottom",
                     fontsize=LEGEND_FONT_SIZE + 0.5, style="italic", parse_math=False)
        fig.tight_layout(rect=(0, bottom_space / height, 1, 1 - top_space / height),
                         h_pad=1.0)
    return fig


def _shared_handles(panel: Panel) -> tuple[list, list[str]]:
    handles, labels = [], []
    for c in panel.curves:
        if c.label:
            handles.append(Line2D([], [], color=color(c.color), linestyle=c.line or "none",
                                  marker=c.marker or None, linewidth=c.width,
                                  markerfacecolor="none" if c.marker and c.line else None))
            labels.append(c.label)
    for _, label in panel.vlines:
        handles.append(Line2D([], [], color=REFERENCE_COLOR, linestyle="-.", linewidth=1.0))
        labels.append(label)
    return handles, labels


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG to ``path`` (suffix ``.png`` added if missing).

    Written to a temporary name and renamed when complete
    (:func:`~viscobeam_ros.io.files.atomic_output`): a failure leaves no partial PNG.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        path = path.with_suffix(".png")
    with atomic_output(path, binary=True) as fh:
        fig.savefig(fh, dpi=DPI, format="png")
    return path


def render(figure: FigureData, path: str | Path) -> Path:
    """Draw a reproduced figure (:class:`~viscobeam_ros.viz.spec.FigureData`) to a PNG.

    Returns
    -------
    Path
        The file written.
    """
    return save(build_figure(figure.panels, figure.title, figure.caption,
                             figure.legend_columns), path)
