"""What a figure shows, without drawing it: panels of curves, their data and headline numbers.

Built by the paper studies (:mod:`viscobeam_ros.paper`) and the run plots, drawn by
:mod:`viscobeam_ros.viz.render` (the only module that imports matplotlib).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Millimetres per metre (tip deflections are drawn and reported in mm).
MM_PER_M = 1e3


@dataclass(frozen=True)
class Curve:
    """One line (or set of markers) of a panel.

    Attributes
    ----------
    x, y : ndarray
        Abscissa and ordinate, in the units of the panel's labels.
    label : str
        Legend entry (``""``: none).
    color : int
        Index into the figure palette (same index, same colour across panels).
    line : str
        Line style: ``"-"``, ``"--"``, ``":"``, ``"-."`` or ``""`` (markers only).
    marker : str
        Marker (``""``: none), e.g. ``"o"``, ``"x"``, ``"^"``.
    width : float
        Line width, points.
    """

    x: np.ndarray
    y: np.ndarray
    label: str = ""
    color: int = 0
    line: str = "-"
    marker: str = ""
    width: float = 1.4


@dataclass(frozen=True)
class HeatMap:
    """Values on a grid, drawn as coloured cells with a colour bar.

    Attributes
    ----------
    x : ndarray, shape (nx,)
        Cell centres along the abscissa (increasing).
    y : ndarray, shape (ny,)
        Cell centres along the ordinate (increasing).
    z : ndarray, shape (ny, nx)
        Cell values (``nan``: blank cell).
    label : str
        Quantity and unit of ``z`` (the colour bar's label).
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    label: str


@dataclass(frozen=True)
class Histogram:
    """The distribution of sampled values, as bars.

    Attributes
    ----------
    values : ndarray
        The samples (non-finite ones are left out).
    label : str
        Legend entry.
    color : int
        Palette index.
    bins : int
        Number of bars.
    """

    values: np.ndarray
    label: str = ""
    color: int = 0
    bins: int = 30


@dataclass(frozen=True)
class Panel:
    """One set of axes.

    Attributes
    ----------
    ylabel : str
        Quantity and unit, e.g. ``"hub angle θ [rad]"``.
    curves : tuple of Curve
        What to draw.
    xlabel : str
        Quantity and unit of the abscissa.
    yscale : str
        ``"linear"`` or ``"log"``.
    xscale : str
        ``"linear"`` or ``"log"`` (abscissa).
    vlines : tuple of (float, str)
        Vertical reference lines and their legend labels.
    title : str
        Short panel title (``"(a) ..."``).
    xlim, ylim : tuple of float, optional
        Axis ranges (``None``: fit the data; either end of ``ylim`` may be ``None``).
    text : str
        A short note drawn in a box.
    text_loc : {"upper left", "upper center", "lower right"}
        Where the note goes.
    legend_loc : str
        Where the panel's own legend goes (matplotlib ``loc``), if it has one.
    heatmap : HeatMap, optional
        A heat map drawn under the curves.
    histograms : tuple of Histogram
        Histograms drawn under the curves.
    """

    ylabel: str
    curves: tuple[Curve, ...]
    xlabel: str = "time t [s]"
    yscale: str = "linear"
    vlines: tuple[tuple[float, str], ...] = ()
    title: str = ""
    xlim: tuple[float, float] | None = None
    ylim: tuple[float | None, float | None] | None = None
    text: str = ""
    text_loc: str = "upper left"
    legend_loc: str = "best"
    heatmap: HeatMap | None = None
    histograms: tuple[Histogram, ...] = ()
    xscale: str = "linear"


@dataclass
class FigureData:
    """Everything one reproduced figure consists of.

    Attributes
    ----------
    key : str
        ``--figure`` value (``"3"``, ..., ``"coupled"``, ``"spinup"``).
    name : str
        File stem of the PNG and CSV.
    title : str
        Figure title.
    panels : tuple of Panel
        Panels, drawn top to bottom.
    columns : dict of str to ndarray
        CSV columns (equal lengths), header ``"<name> [<unit>]"``.
    summary : dict of str to float or str
        Headline numbers printed by ``viscobeam reproduce`` and quoted in the docs.
    caption : str
        One sentence on what the figure shows.
    legend_columns : int
        Columns of the figure-wide legend (drawn when all panels show the same curves).
    """

    key: str
    name: str
    title: str
    panels: tuple[Panel, ...]
    columns: dict[str, np.ndarray]
    summary: dict[str, float | str] = field(default_factory=dict)
    caption: str = ""
    legend_columns: int = 3
