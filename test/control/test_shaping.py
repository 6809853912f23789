"""Input shapers (:mod:`viscobeam_ros.control.shaping`): the closed forms, the insensitivity
against an independent simulation, the shaped reference and bad input.

The residual vibration of :meth:`Shaper.residual` is Singer and Seering's vector sum; the
independent check simulates the damped oscillator ``x'' + 2 zeta w x' + w^2 x = 0`` kicked by
the impulses (exact state transition, scipy's ``expm``) and measures the amplitude left after
the last one.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from viscobeam_ros.control import shaping
from viscobeam_ros.control.shaping import ShapedReference, ShaperMode
from viscobeam_ros.control.trajectory import MinimumJerk
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model import statespace
from viscobeam_ros.model.parameters import ParameterError
from viscobeam_ros.model.system import ArmSystem

SOFT_ARM = Path(__file__).resolve().parents[2] / "config" / "soft_arm.yaml"

KINDS = ("zv", "zvd", "ei", "ei2")
#: Damping ratios of the checks: undamped (where every formula is exact), the soft arm's
#: first mode (1.6 %) and a well-damped mode inside the EI fits' range.
DAMPINGS = (0.0, 0.016, 0.1)
#: Sums of 2-16 terms of order 1: float rounding is ~1e-16 each, so 1e-12 is far above it.
EXACT = 1e-12
#: Singhose's EI and 2-hump EI curve fits hit V at the design frequency (EI) and at the humps
#: within ~1.2 % of V (measured over zeta <= 0.2, V = 5 %): 3 % of V passes the fit, and
#: fails a formula with a wrong coefficient (those move V by tens of %).
FIT_ACCURACY = 0.03
#: The issue's target: the measured insensitivity band within 1 % of the closed form.
BAND_AGREEMENT = 0.01


def _simulated_residual(shaper, frequency_hz: float, damping: float) -> float:
    """Residual amplitude after the impulses, over a unit impulse's: by simulation."""
    w = 2 * math.pi * frequency_hz
    a = np.array([[0.0, 1.0], [-w * w, -2 * damping * w]])
    x = np.zeros(2)
    last = 0.0
    for t, amp in zip(shaper.times, shaper.amplitudes):
        x = expm(a * (t - last)) @ x + np.array([0.0, amp])   # a velocity kick of amp
        last = t
    # the free oscillation's amplitude: x = C e^{-zeta w t} sin(w_d t + phi)
    wd = w * math.sqrt(1 - damping ** 2)
    amplitude = math.hypot(x[0], (x[1] + damping * w * x[0]) / wd)
    return amplitude / (1.0 / wd)  # a unit kick at the last impulse time: 1 / w_d


def _edge(function, inside: float, outside: float, tolerance: float) -> float:
    for _ in range(50):
        middle = 0.5 * (inside + outside)
        if function(middle) > tolerance:
            outside = middle
        else:
            inside = middle
    return 0.5 * (inside + outside)


@pytest.mark.parametrize("damping", DAMPINGS)
@pytest.mark.parametrize("kind", KINDS)
def test_amplitudes_sum_to_one_and_start_at_zero(kind, damping):
    shaper = shaping.design(kind, [ShaperMode(2.0, damping)])
    assert abs(shaper.amplitudes.sum() - 1.0) < EXACT
    assert shaper.times[0] == 0.0 and np.all(np.diff(shaper.times) > 0.0)
    assert np.all(shaper.amplitudes > 0.0)


@pytest.mark.parametrize("damping", DAMPINGS)
def test_zv_and_zvd_leave_no_vibration_at_the_design_mode(damping):
    mode = ShaperMode(3.0, damping)
    for kind in ("zv", "zvd"):
        shaper = shaping.design(kind, [mode])
        assert shaper.residual(3.0, damping) < EXACT
        # the independent simulation agrees (expm is accurate to ~1e-14 relative here)
        assert _simulated_residual(shaper, 3.0, damping) < 1e-10
    # ZV's half damped period: the closed form
    zv = shaping.design("zv", [mode])
    assert zv.duration == pytest.approx(0.5 / (3.0 * math.sqrt(1 - damping ** 2)), rel=EXACT)


@pytest.mark.parametrize("damping", DAMPINGS)
def test_zvd_residual_has_zero_slope_at_the_design_mode(damping):
    """ZVD: V(f) ~ c (f - f0)^2 (value and derivative zero); ZV: V ~ c |f - f0| (slope not
    zero).  Halving the offset h divides V by 4 (ZVD) or 2 (ZV), to O(h) = 1e-3."""
    for kind, ratio in (("zvd", 4.0), ("zv", 2.0)):
        shaper = shaping.design(kind, [ShaperMode(3.0, damping)])
        h = 1e-3
        for side in (-1.0, 1.0):
            far, near = (shaper.residual(3.0 * (1 + side * x), damping) for x in (h, h / 2))
            assert far / near == pytest.approx(ratio, rel=1e-2)


@pytest.mark.parametrize("damping", DAMPINGS)
def test_ei_residual_is_the_tolerance_at_a_hump_on_the_design_mode(damping):
    v = shaping.DEFAULT_TOLERANCE
    shaper = shaping.design("ei", [ShaperMode(3.0, damping)], v)
    at = float(shaper.residual(3.0, damping))
    if damping == 0.0:
        assert abs(at - v) < EXACT  # the exact undamped closed form
    else:
        assert at == pytest.approx(v, rel=FIT_ACCURACY)
    assert _simulated_residual(shaper, 3.0, damping) == pytest.approx(at, rel=1e-9)
    f = np.linspace(2.4, 3.6, 1201)
    curve = shaper.residual(f, damping)
    # the hump: a local maximum near the design frequency (the fit's within 1 % of f),
    # zeros on either side
    peak = f[np.argmax(np.where(np.abs(f - 3.0) < 0.2, curve, 0.0))]
    assert abs(peak - 3.0) < 0.03
    # zeros either side: on this 1 mHz grid |V| near a zero is at most ~3e-4 (slope ~0.6 /
    # Hz times half a step); a damped fit's zeros are ~1e-4 deep: 3 % of V covers both
    below, above = curve[f < 3.0], curve[f > 3.0]
    assert below.min() < FIT_ACCURACY * v and above.min() < FIT_ACCURACY * v


@pytest.mark.parametrize("damping", DAMPINGS)
def test_two_hump_ei_has_a_zero_at_the_mode_and_two_humps_of_the_tolerance(damping):
    v = shaping.DEFAULT_TOLERANCE
    shaper = shaping.design("ei2", [ShaperMode(3.0, damping)], v)
    at = float(shaper.residual(3.0, damping))
    assert at < (EXACT if damping == 0.0 else FIT_ACCURACY * v)
    f = np.linspace(2.0, 4.0, 4001)
    curve = shaper.residual(f, damping)
    maxima = [k for k in range(1, f.size - 1) if curve[k - 1] < curve[k] > curve[k + 1]
              and 2.2 < f[k] < 3.8]
    assert len(maxima) == 2 and f[maxima[0]] < 3.0 < f[maxima[1]]
    for k in maxima:  # grid step 5e-4 Hz: the sampled peak is within ~1e-6 of V
        assert curve[k] == pytest.approx(v, rel=1e-5 if damping == 0.0 else FIT_ACCURACY)


@pytest.mark.parametrize("kind", KINDS)
def test_measured_insensitivity_band_matches_the_closed_form(kind):
    """The band where V <= 5 % (undamped): the library's numeric band to float precision, and
    the band measured on the simulated oscillator within the issue's 1 %."""
    v = shaping.DEFAULT_TOLERANCE
    shaper = shaping.design(kind, [ShaperMode(1.0, 0.0)], v)
    low, high = shaping.closed_form_insensitivity(kind, v)
    numeric = shaper.insensitivity()
    assert numeric == pytest.approx((low, high), abs=1e-9)  # bisection to ~1e-16

    def simulated(f):
        return _simulated_residual(shaper, f, 0.0)

    measured = (_edge(simulated, (low + 1.0) / 2 if kind != "ei" else 0.9, 0.5 * low, v),
                _edge(simulated, (high + 1.0) / 2 if kind != "ei" else 1.1, 1.5 * high, v))
    width, measured_width = high - low, measured[1] - measured[0]
    assert abs(measured_width - width) <= BAND_AGREEMENT * width
    # the widths Singhose tabulates for V = 5 %: ZV 0.06, ZVD 0.29, EI 0.40, 2-hump EI 0.72
    expected = {"zv": 0.064, "zvd": 0.287, "ei": 0.399, "ei2": 0.725}[kind]
    assert width == pytest.approx(expected, abs=1e-3)


def test_convolved_shaper_cancels_each_mode():
    modes = [ShaperMode(3.0, 0.016), ShaperMode(15.0, 0.027)]
    shaper = shaping.design("zv", modes)
    assert shaper.times.size == 4 and abs(shaper.amplitudes.sum() - 1.0) < EXACT
    for mode in modes:
        assert shaper.residual(mode.frequency_hz, mode.damping) < EXACT
    # the duration adds: half a damped period of each
    assert shaper.duration == pytest.approx(sum(m.damped_period / 2 for m in modes), rel=EXACT)


def test_shaped_step_is_the_staircase_of_the_impulses():
    shaper = shaping.design("zvd", [ShaperMode(3.0, 0.016)])
    ref = ShapedReference(shaper, 0.25)
    ref.switch(0.5, 1.0)
    for t in np.linspace(0.0, 1.5, 301):
        expected = 0.25 + 0.75 * shaper.amplitudes[0.5 + shaper.times <= t].sum()
        assert ref.sample(t).theta == pytest.approx(expected, abs=EXACT)


def test_shaped_trajectory_sums_shifted_copies_and_superposes_a_new_step():
    shaper = shaping.design("zv", [ShaperMode(2.0, 0.0)])
    move = MinimumJerk(0.0, 1.0, 1.0)
    ref = ShapedReference(shaper, 0.0)
    ref.switch(0.0, move)
    (a1, a2), (_, t2) = shaper.amplitudes, shaper.times
    for t in np.linspace(0.0, 1.0, 51):
        got, first, second = ref.sample(t), move.sample(t), move.sample(t - t2)
        assert got.theta == pytest.approx(a1 * first.theta + a2 * second.theta, abs=EXACT)
        assert got.theta_dot == pytest.approx(a1 * first.theta_dot + a2 * second.theta_dot,
                                              abs=EXACT)
    ref.switch(2.0, -1.0)  # a step mid-way: each impulse carries it on its own
    assert ref.sample(2.0).theta == pytest.approx(1.0 - 2.0 * a1, abs=EXACT)
    assert ref.sample(2.0 + t2).theta == pytest.approx(-1.0, abs=EXACT)


def test_model_modes_are_the_state_space_modes():
    params = load_config(SOFT_ARM)
    modes = shaping.model_modes(params)
    summary = [m for m in statespace.modal_summary(statespace.linearize(ArmSystem(params)))
               if m.oscillatory]
    assert [m.frequency_hz for m in modes] == [m.frequency_hz for m in summary]
    # the first mode lies above the clamped cantilever's 2.57 Hz (closed form 1.875^2
    # sqrt(EI / rho L^4) / 2 pi): the hub's finite inertia lets the root turn
    beam = params.beam
    clamped = 1.875 ** 2 * math.sqrt(beam.youngs_modulus * beam.second_moment
                                     / (beam.mass_per_length * beam.length ** 4)) / (2 * math.pi)
    assert clamped < modes[0].frequency_hz < 1.5 * clamped
    shaper = shaping.shaper_for_model(params, "zvd", "1")
    assert shaper.modes == (modes[0],)
    assert shaping.shaper_for_model(params, "none") is None


@pytest.mark.parametrize("call, needles", [
    (lambda: ShaperMode(0.0, 0.01), ("frequency", "> 0 Hz")),
    (lambda: ShaperMode(-2.0, 0.01), ("frequency", "> 0 Hz")),
    (lambda: ShaperMode(2.0, 1.0), ("damping", "[0, 1)")),
    (lambda: ShaperMode(2.0, math.nan), ("damping",)),
    (lambda: shaping.design("zvd", []), ("no mode",)),
    (lambda: shaping.design("xyz", [ShaperMode(2.0)]), ("xyz", "zvd")),
    (lambda: shaping.design("ei", [ShaperMode(2.0, 0.5)]), ("0.3", "zv or zvd")),
    (lambda: shaping.design("ei2", [ShaperMode(2.0, 0.05)], 0.1), ("tolerance 0.05",)),
    (lambda: shaping.design("ei", [ShaperMode(2.0)], 0.5), ("tolerance", "0.15")),
    (lambda: shaping.parse_mode_numbers("1,x"), ("1,x", "e.g. 1 or 1,2")),
    (lambda: shaping.parse_mode_numbers("0"), ("'0'",)),
    (lambda: shaping.parse_mode_numbers("1,1"), ("twice",)),
    (lambda: shaping.select_modes([ShaperMode(2.0)], [1, 3]), ("1 oscillating", "no mode 3")),
])
def test_bad_input_is_one_line_naming_it(call, needles):
    with pytest.raises(ParameterError) as info:
        call()
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message
