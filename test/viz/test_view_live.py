"""The numbers of ``viscobeam view`` (viscobeam_ros/view/live.py) against closed forms.

The first mode shape is checked against the clamped-free beam's boundary conditions (its
derivatives by central differences), the drawn link against a rotation by hand, the plots'
decimation and restart detection by counts and stamps.  docs/view.md, "Tests".
"""

import math

import numpy as np
import pytest

from viscobeam_ros.view.live import (FIRST_MODE_BETA, KEPT_PER_WINDOW, PLOT_POINTS, Channel,
                                     History, first_mode_shape, link_points, node_positions,
                                     sample_hold, segments_of)

#: Step of the central differences, dimensionless (xi), and their tolerance: the truncation
#: error of the third derivative is ~h^2 phi^(5) ~ 1e-6 * 12, rounding ~1e-16 / h^3 = 1e-7.
H = 1e-3
DERIVATIVE_TOLERANCE = 1e-3


def derivative(f, x: float, order: int) -> float:
    """Central-difference derivative of ``order`` 1-3 of ``f`` at ``x``."""
    if order == 1:
        return (f(x + H) - f(x - H)) / (2 * H)
    if order == 2:
        return (f(x + H) - 2 * f(x) + f(x - H)) / H ** 2
    return (f(x + 2 * H) - 2 * f(x + H) + 2 * f(x - H) - f(x - 2 * H)) / (2 * H ** 3)


def test_beta_solves_the_clamped_free_frequency_equation():
    # 1 + cos b cosh b = 0; its value is ~3e-16 * cosh b in double precision
    assert 1 + math.cos(FIRST_MODE_BETA) * math.cosh(FIRST_MODE_BETA) == pytest.approx(
        0.0, abs=1e-14)


def test_first_mode_shape_meets_the_boundary_conditions():
    phi = lambda x: float(first_mode_shape(np.array([x]))[0])  # noqa: E731
    assert phi(0.0) == pytest.approx(0.0, abs=1e-15)  # clamped root
    assert derivative(phi, 0.0, 1) == pytest.approx(0.0, abs=DERIVATIVE_TOLERANCE)
    assert phi(1.0) == pytest.approx(1.0, rel=1e-14)  # scaled to 1 at the tip
    # free end: no moment, no shear (evaluated just inside by one-sided offsets' symmetry:
    # the closed form extends smoothly past xi = 1)
    assert derivative(phi, 1.0, 2) == pytest.approx(0.0, abs=DERIVATIVE_TOLERANCE * 10)
    assert derivative(phi, 1.0, 3) == pytest.approx(0.0, abs=DERIVATIVE_TOLERANCE * 10)
    # the ODE of the mode: phi'''' = b^4 phi (at mid-span, by second differences twice)
    second = lambda x: derivative(phi, x, 2)  # noqa: E731
    assert derivative(second, 0.5, 2) == pytest.approx(FIRST_MODE_BETA ** 4 * phi(0.5),
                                                       rel=1e-3)


def test_link_points_rotate_the_bent_link_with_the_hub():
    xs = node_positions(0.05, 1.0, 4)
    assert xs == pytest.approx([0.05, 0.3, 0.55, 0.8, 1.05], abs=1e-15)
    ws = np.array([0.0, 0.001, 0.002, 0.003, 0.004])
    theta, scale = 0.7, 10.0
    points = link_points(xs, ws, theta, scale)
    c, s = math.cos(theta), math.sin(theta)
    for (px, py, pz), x, w in zip(points, xs, ws):
        assert (px, py, pz) == pytest.approx((c * x - s * scale * w, s * x + c * scale * w, 0),
                                             abs=1e-15)
    assert np.hypot(*points[-1, :2]) == pytest.approx(math.hypot(1.05, 0.04), rel=1e-14)
    assert segments_of(points).shape == (4, 2, 3)


def test_sample_hold_is_the_last_value_at_or_before():
    t = np.array([1.0, 2.0, 3.0])
    v = np.array([10.0, 20.0, 30.0])
    out = sample_hold(t, v, np.array([0.5, 1.0, 2.5, 3.0, 9.0]))
    assert np.isnan(out[0]) and list(out[1:]) == [10.0, 20.0, 30.0, 30.0]
    assert np.isnan(sample_hold(np.array([]), np.array([]), np.array([1.0]))).all()


def test_a_channel_keeps_one_sample_per_spacing_and_refuses_non_finite():
    channel = Channel(5, 0.0095)  # below 10 steps of 1 ms, whatever their rounding
    for k in range(100):  # 1 kHz for 0.1 s
        channel.append(k * 0.001, float(k))
    channel.append(0.2, math.nan)
    assert channel.received == 101 and channel.count == 10  # every 10th
    t, v = channel.ordered()
    assert list(v) == [50.0, 60.0, 70.0, 80.0, 90.0]  # the newest 5 (capacity), in order
    assert t == pytest.approx([0.05, 0.06, 0.07, 0.08, 0.09], abs=1e-12)


def test_history_plots_a_bounded_window_and_restarts_on_a_backward_stamp():
    history = History(window=10.0)
    for k in range(20_000):  # 20 s at 1 kHz
        history.append("theta", k * 0.001, k * 0.001)
    kept = history.channels["theta"].count
    assert kept <= 20.0 / (10.0 / KEPT_PER_WINDOW) + 1  # decimated at insertion
    plot = history.plot()
    assert plot.t.size == PLOT_POINTS and plot.t[-1] == pytest.approx(19.999)
    assert plot.t[0] == pytest.approx(9.999)
    # hub angle = t: sample-and-hold lags by at most the kept spacing plus one input step
    # (a sample 1 ms short of the spacing is dropped), 1e-9 for the rounding of the stamps
    spacing = 10.0 / KEPT_PER_WINDOW
    assert np.max(plot.t - plot.values["theta"]) <= spacing + 0.001 + 1e-9
    assert np.all(np.isnan(plot.values["voltage"]))  # never received
    history.append("theta", 0.0, 5.0)  # a restarted simulator's stamps
    assert history.restarts == 1 and history.channels["theta"].count == 1
