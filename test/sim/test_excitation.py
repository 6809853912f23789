"""Tests of the excitation signals (:mod:`viscobeam_ros.sim.signals`: chirp, PRBS, multisine)
against closed forms: the chirp's instantaneous frequency, the PRBS's period and two-valued
autocorrelation, the Schroeder multisine's crest factor and its lines (docs/identification.md).
"""

import math

import numpy as np
import pytest

from viscobeam_ros.sim.signals import (Chirp, InputError, Multisine, Prbs, sample_inputs)

DT = 1e-3


def _zero_crossings(times, values):
    """Times where ``values`` changes sign, linearly interpolated (s)."""
    k = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]
    return times[k] - values[k] * (times[k + 1] - times[k]) / (values[k + 1] - values[k])


@pytest.mark.parametrize("log", [False, True])
def test_chirp_zero_crossings_follow_the_closed_form_phase(log):
    # sin(phi(t)) is zero where phi(t) = k pi, phi(t) = 2 pi int_0^t f(s) ds with
    # f(t) = f0 + (f1 - f0) t / T (linear) or f0 (f1/f0)^(t/T) (logarithmic)
    f0, f1, T = 0.5, 20.0, 4.0
    chirp = Chirp(1.5, f0, f1, T, log=log)
    dt = 1e-4
    times = np.arange(0.0, T, dt)
    values = chirp.samples(times, dt)[:, 0]
    crossings = _zero_crossings(times, values)
    if log:
        rate = math.log(f1 / f0) / T
        cycles = f0 * (np.exp(rate * crossings) - 1) / rate
    else:
        cycles = f0 * crossings + (f1 - f0) * crossings ** 2 / (2 * T)
    half_cycles = 2 * cycles
    # each crossing is an integer number of half cycles; linear interpolation of a sine at
    # 20 Hz sampled at 0.1 ms errs by at most (2 pi f dt)^2 / 8 of a radian ~ 2e-5 half
    # cycles; 1e-3 leaves room for scipy's phase arithmetic
    np.testing.assert_allclose(half_cycles, np.round(half_cycles), atol=1e-3)
    assert np.array_equal(np.round(half_cycles), np.arange(1, crossings.size + 1))
    assert np.max(np.abs(values)) == pytest.approx(1.5, rel=1e-4)  # peak: sampled sine
    # the closed-form frequency at the end is F1
    assert chirp.frequency(T) == pytest.approx(f1, rel=1e-12)


def test_excitation_is_zero_outside_its_duration_and_carries_its_offset():
    chirp = Chirp(2.0, 1.0, 5.0, 1.0, offset=0.25)
    u = chirp.samples(np.array([-0.5, 0.0, 0.999, 1.0, 3.0]), DT)
    assert u.shape == (5, 2)
    np.testing.assert_array_equal(u[:, 1], 0.0)  # the load torque input stays zero
    assert u[0, 0] == 0.0 and u[3, 0] == 0.0 and u[4, 0] == 0.0
    # sin(0) on the offset: cos(-pi/2) in floating point is 6e-17, times the amplitude 2
    assert u[1, 0] == pytest.approx(0.25, abs=1e-15)
    torque = Prbs(0.1, 0.01, 1.0, drive="torque")
    assert torque.samples(np.array([0.0]), DT).shape == (1, 1)


@pytest.mark.parametrize("signal", [
    Chirp(3.0, 0.2, 40.0, 2.0, log=True, offset=-0.5),
    Prbs(1.0, 0.004, 2.0, seed=7, offset=0.1),
    Multisine(2.0, 1.0, 60.0, 2.0, seed=3, offset=0.3),
])
def test_scalar_and_vectorised_evaluation_agree_exactly(signal):
    # the exciter node evaluates one time per message, the offline run a vector: the same
    # numbers, bit for bit (the signal on the graph is the offline signal)
    times = np.arange(2200) * DT
    vector = sample_inputs(signal, times, DT)
    scalar = np.array([signal(t) for t in times])
    np.testing.assert_array_equal(vector, scalar)


def test_prbs_is_a_maximal_length_sequence():
    order, bit = 7, 0.01
    period = 2 ** order - 1
    prbs = Prbs(2.0, bit, 3 * period * bit, seed=5, order=order)
    # one sample in the middle of each bit
    centres = (np.arange(3 * period) + 0.5) * bit
    x = prbs.samples(centres, DT)[:, 0]
    assert set(np.unique(x)) == {-2.0, 2.0}
    one = x[:period] / 2.0
    # periodic with 2^n - 1 bits
    np.testing.assert_array_equal(x[period:2 * period], x[:period])
    np.testing.assert_array_equal(x[2 * period:], x[:period])
    # balance: 2^(n-1) ones and 2^(n-1) - 1 zeros per period
    assert np.sum(one > 0) == 2 ** (order - 1)
    # circular autocorrelation of the +/-1 sequence: N at lag 0, -1 at every other lag
    # (the defining property of an m-sequence; integers, so exact)
    corr = np.array([np.dot(one, np.roll(one, lag)) for lag in range(period)])
    assert corr[0] == period
    np.testing.assert_array_equal(corr[1:], -1.0)


def test_prbs_register_covers_the_duration_and_seed_shifts_it():
    prbs = Prbs(1.0, 0.01, 10.0)
    assert prbs.register_order == 10  # 1000 bits need 2^10 - 1 = 1023
    assert 2 ** prbs.register_order - 1 >= 1000 > 2 ** (prbs.register_order - 1) - 1
    other = Prbs(1.0, 0.01, 10.0, seed=1)
    a, b = prbs.bits.astype(int), other.bits.astype(int)
    assert not np.array_equal(a, b)
    # another initial state of the same register: a cyclic shift of the same sequence
    assert any(np.array_equal(np.roll(a, s), b) for s in range(a.size))


def test_schroeder_multisine_lines_and_crest_factor():
    f0, f1, T = 1.0, 50.0, 2.0
    ms = Multisine(3.0, f0, f1, T, seed=11)
    n = 4000  # one period, an integer number of samples: the DFT holds the lines exactly
    x = ms.samples(np.arange(n) * (T / n), T / n)[:, 0]
    spectrum = np.abs(np.fft.rfft(x)) * 2 / n
    freqs = np.fft.rfftfreq(n, T / n)
    band = (freqs >= f0) & (freqs <= f1)
    np.testing.assert_allclose(freqs[band], ms.frequencies, rtol=1e-12)
    # equal lines of amplitude line_amplitude within the band, nothing outside; 1e-9 of the
    # line is far above the rounding of 99 summed cosines (~1e-14)
    np.testing.assert_allclose(spectrum[band], ms.line_amplitude, rtol=1e-9)
    assert np.max(spectrum[~band]) < 1e-9 * ms.line_amplitude
    # the peak is the amplitude: at most 1 - cos(pi/64) = 0.12 % above the grid peak
    fine = ms.samples(np.linspace(0, T, 200_001), 1e-5)[:, 0]
    assert 3.0 <= np.max(np.abs(fine)) <= 3.0 * 1.0013
    # Schroeder phases: crest factor (peak / rms) near 1.7 for a flat band starting at the
    # fundamental (Schroeder 1970), far below a random-phase multisine's ~3
    flat = Multisine(1.0, 0.5, 50.0, T)  # harmonics 1..100 of 1/2 s
    y = flat.samples(np.arange(20_000) * (T / 20_000), T / 20_000)[:, 0]
    crest = np.max(np.abs(y)) / np.sqrt(np.mean(y ** 2))
    assert 1.6 < crest < 1.75
    rng = np.random.default_rng(0)
    t = np.arange(20_000) * (T / 20_000)
    random_phase = np.sum(np.cos(2 * np.pi * np.outer(t, flat.frequencies)
                                 + rng.uniform(0, 2 * np.pi, flat.frequencies.size)), axis=1)
    assert np.max(np.abs(random_phase)) / np.sqrt(np.mean(random_phase ** 2)) > 2.2


def test_multisine_seed_is_a_time_shift_and_long_runs_repeat_periods():
    a = Multisine(1.0, 1.0, 20.0, 2.0, seed=1)
    b = Multisine(1.0, 1.0, 20.0, 2.0, seed=2)
    n = 2000
    xa = a.samples(np.arange(n) * 1e-3, 1e-3)[:, 0]
    xb = b.samples(np.arange(n) * 1e-3, 1e-3)[:, 0]
    assert not np.allclose(xa, xb)
    # same lines (a time shift changes only the phases; the peak scaling, found on a grid,
    # differs by the grid's 0.12 %): spectra per unit line amplitude agree to rounding
    np.testing.assert_allclose(np.abs(np.fft.rfft(xa)) / a.line_amplitude,
                               np.abs(np.fft.rfft(xb)) / b.line_amplitude,
                               rtol=1e-9, atol=1e-9 * n)
    long = Multisine(1.0, 1.0, 50.0, 200.0)  # 9801 lines of 1/200 s: more than the cap
    assert long.harmonics.size <= 2000
    assert 200.0 / long.period == round(200.0 / long.period)  # whole periods in the run


@pytest.mark.parametrize("make, needle", [
    (lambda: Chirp(1.0, 0.0, 10.0, 1.0, log=True), "> 0 Hz"),
    (lambda: Chirp(1.0, 1.0, float("nan"), 1.0), "frequency"),
    (lambda: Chirp(1.0, 1.0, 2.0, 0.0), "duration"),
    (lambda: Prbs(1.0, 0.0, 1.0), "bit period"),
    (lambda: Prbs(1.0, 1e-9, 1e3), "register"),
    (lambda: Prbs(1.0, 0.1, 1.0, order=99), "order"),
    (lambda: Multisine(1.0, 5.0, 1.0, 1.0), "band"),
    (lambda: Multisine(1.0, 0.1, 0.2, 1.0), "no harmonic"),
    (lambda: Multisine(1.0, 1.0, 2.0, 1.0, drive="prescribed"), "drive"),
])
def test_bad_excitation_arguments_are_refused_with_a_reason(make, needle):
    with pytest.raises(InputError, match=needle):
        make()
