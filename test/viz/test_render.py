"""The figure layer: what a panel describes is what the PNG shows (pixels, not only a file),
and values that cannot be drawn become gaps, never an error."""

import matplotlib.image
import numpy as np
import pytest

from viscobeam_ros.viz import render
from viscobeam_ros.viz.spec import Curve, Panel

#: A channel of a drawn pixel may differ from the palette colour by antialiasing.
COLOUR_TOLERANCE = 0.08


def _pixels_of(image: np.ndarray, hex_colour: str) -> np.ndarray:
    rgb = np.array([int(hex_colour[i:i + 2], 16) / 255 for i in (1, 3, 5)])
    return np.all(np.abs(image[..., :3] - rgb) < COLOUR_TOLERANCE, axis=-1)


@pytest.fixture
def figure_of(tmp_path):
    def draw(*curves, name="figure.png"):
        return matplotlib.image.imread(render.save(
            render.build_figure([Panel("y [m]", curves)], "title"), tmp_path / name))
    return draw


def test_a_curve_is_drawn_in_its_palette_colour_where_its_data_lie(figure_of):
    t = np.linspace(0.0, 1.0, 200)
    image = figure_of(Curve(t, t, "rising", color=1))
    drawn = _pixels_of(image, render.color(1))
    rows, cols = np.nonzero(drawn)
    assert rows.size > 100
    # a rising line: its right end is higher in the picture (smaller row) than its left end
    left, right = cols < np.percentile(cols, 10), cols > np.percentile(cols, 90)
    assert rows[right].mean() < rows[left].mean()
    # another palette colour is absent
    assert not _pixels_of(image, render.color(3)).any()


def test_non_finite_and_huge_values_are_gaps(figure_of):
    y = np.array([0.0, 1.0, np.nan, np.inf, 10 * render.MAX_DRAWN, 2.0])
    assert np.array_equal(np.isnan(render.drawable(y)),
                          [False, False, True, True, True, False])
    image = figure_of(Curve(np.arange(6.0), y, "gappy", color=2))
    assert _pixels_of(image, render.color(2)).any()


def test_palette_indices_wrap_around():
    assert render.color(0) == render.color(len(render.PALETTE))
