"""Tests of :mod:`viscobeam_ros.control.frf` against closed forms: a two-mode system of known
frequencies and damping ratios (discretised exactly, ZOH) driven by the chirp of
:mod:`viscobeam_ros.sim.signals`; the model's response against its eigen-decomposition."""

import numpy as np
import pytest
import scipy.signal

from viscobeam_ros.control import frf
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model import statespace
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import Chirp

DT = 1e-3
#: (frequency Hz, damping ratio, residue) of the two modes.
MODES = ((4.0, 0.02, 1.0), (12.0, 0.03, -0.5))


@pytest.fixture(scope="module")
def chirp_run():
    """40 s of a linear 0.5-20 Hz chirp through the two-mode system (exact ZOH)."""
    n = 2 * len(MODES)
    a, b, c = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
    for i, (f, zeta, residue) in enumerate(MODES):
        w = 2 * np.pi * f
        a[2 * i, 2 * i + 1] = 1.0
        a[2 * i + 1, 2 * i], a[2 * i + 1, 2 * i + 1] = -w * w, -2 * zeta * w
        b[2 * i + 1, 0], c[0, 2 * i] = w * w * residue, 1.0
    ad, bd, cd, dd, _ = scipy.signal.cont2discrete((a, b, c, np.zeros((1, 1))), DT, "zoh")
    duration = 40.0
    t = np.arange(int(round(duration / DT))) * DT
    u = Chirp(1.0, 0.5, 20.0, duration).samples(t, DT)[:, 0]
    _, y, _ = scipy.signal.dlsim((ad, bd, cd, dd, DT), u)
    return u, y[:, 0], (ad, bd, cd)


def test_modes_from_the_peaks_are_the_systems(chirp_run):
    u, y, _ = chirp_run
    est = frf.h1_estimate(u, {"tip_deflection": y}, DT)
    fine = frf.full_record_response(u, {"tip_deflection": y}, DT)
    modes = frf.modes_from_peaks(est, fine, 2)
    assert len(modes) == 2
    for mode, (f, zeta, _) in zip(modes, MODES):
        # noise-free: the one-mode rational fit of the full record recovers them to
        # 3e-6 (f) and 2e-3 (zeta) here; 5e-4 and 2 % leave room for the neighbour's share
        assert mode.frequency_hz == pytest.approx(f, rel=5e-4)
        assert mode.damping_ratio == pytest.approx(zeta, rel=0.02)


def test_h1_estimate_and_coherence_of_a_noise_free_system(chirp_run):
    u, y, (ad, bd, cd) = chirp_run
    est = frf.h1_estimate(u, {"tip_deflection": y}, DT)
    assert est.segment == pytest.approx(40.0 / frf.DEFAULT_SEGMENTS, abs=DT)
    # 13333-sample segments, stepping by 6667: four fit in the 40000 samples
    assert est.averages == 4
    # the exact response of the discrete system at the estimate's frequencies
    z = np.exp(2j * np.pi * est.frequency * DT)
    exact = np.array([(cd @ np.linalg.solve(zk * np.eye(ad.shape[0]) - ad, bd))[0, 0]
                      for zk in z])
    error = np.abs(est.response["tip_deflection"] - exact) / np.abs(exact)
    # a swept input averaged over Hann-windowed segments: regression snapshot 1.4 % median
    # error; 3 % bounds it (the closed form, not the code's output, is the reference)
    assert np.median(error) < 0.03
    # no noise: coherent wherever the response is not at a sharp peak of the ringing
    assert np.median(est.coherence["tip_deflection"]) > 0.99
    # noise on the output lowers the coherence where the response is small
    noisy = y + np.random.default_rng(0).normal(0.0, 0.3 * np.std(y), y.size)
    est_noisy = frf.h1_estimate(u, {"tip_deflection": noisy}, DT)
    assert np.median(est_noisy.coherence["tip_deflection"]) < np.median(
        est.coherence["tip_deflection"])


def test_a_given_band_keeps_the_sweeps_ends(chirp_run):
    """By default the band is where the Welch input spectrum is above BAND_FLOOR of its
    peak, which leaves out a sweep's first and last seconds (under the tapered ends of the
    first and last segments); the excitation's band given keeps all of it, in both
    estimates, and the response there is still the system's."""
    u, y, (ad, bd, cd) = chirp_run
    outputs = {"tip_deflection": y}
    default = frf.h1_estimate(u, outputs, DT)
    est = frf.h1_estimate(u, outputs, DT, band=(0.5, 20.0))
    fine = frf.full_record_response(u, outputs, DT, band=(0.5, 20.0))
    step = 1.0 / est.segment
    assert default.frequency[0] > 1.0 and default.frequency[-1] < 19.5
    for response in (est, fine):
        f = response.frequency
        assert f[0] >= 0.5 and f[0] < 0.5 + 1.0 / response.segment
        assert f[-1] <= 20.0 and f[-1] > 20.0 - 1.0 / response.segment
    assert est.frequency.size == pytest.approx(19.5 / step, abs=1)
    # at the ends the input is weak in the Welch estimate but the ratio is still the exact
    # response: within 10 % over 0.5-1 Hz (the median error over the band is 1.4 %)
    z = np.exp(2j * np.pi * est.frequency * DT)
    exact = np.array([(cd @ np.linalg.solve(zk * np.eye(ad.shape[0]) - ad, bd))[0, 0]
                      for zk in z])
    low = est.frequency <= 1.0
    error = np.abs(est.response["tip_deflection"] - exact) / np.abs(exact)
    assert np.max(error[low]) < 0.1


@pytest.mark.parametrize("band, needle", [((0.5, 600.0), "Nyquist"),
                                          ((1.0, 1.001), "no frequency")])
def test_a_band_that_does_not_fit_the_run_is_refused(chirp_run, band, needle):
    u, y, _ = chirp_run
    with pytest.raises(frf.BandError, match=needle):
        frf.h1_estimate(u, {"tip_deflection": y}, DT, band=band)


def test_model_response_is_the_eigen_decomposition():
    system = ArmSystem(load_config("config/lab_arm.yaml"), "motor")
    freq = np.array([0.5, 2.9, 7.0, 15.0, 40.0])
    response = frf.model_response(system, freq)
    model = statespace.linearize(system, outputs=tuple(frf.CHANNELS))
    lam, vec = np.linalg.eig(model.A)
    modal_b = np.linalg.solve(vec, model.B[:, 0])
    for k, f in enumerate(freq):
        expected = model.C @ vec @ (modal_b / (2j * np.pi * f - lam))
        for i, name in enumerate(frf.CHANNELS):
            # two factorisations of a 19-state system: agree to ~1e-10 relative
            assert response.response[name][k] == pytest.approx(expected[i], rel=1e-7)
    modes = frf.model_modes(system)
    assert modes[0].frequency_hz == pytest.approx(2.9587, rel=1e-4)  # regression snapshot


def test_modal_fit_of_the_models_exact_response_is_its_eigenvalues():
    """The fit of :func:`frf.modes_from_peaks` on the lab arm's exact linear response (its
    state space, 70 s resolution, no noise) against the eigenvalues of the same state space
    (:func:`frf.model_modes`, another method).  The second mode sits on the slope of an
    antiresonance: a fit whose background is a line read its damping 8.4 % high; with the
    cubic background 0.08 % (frequency 0.03 %).  Bounds 0.1 % and 1 % leave room for the
    peak's grid position."""
    system = ArmSystem(load_config("config/lab_arm.yaml"), "motor")
    freq = np.arange(1, 1401) / 70.0  # 1 / 70 Hz to 20 Hz
    exact = frf.model_response(system, freq)
    estimate = frf.FrequencyResponse(exact.frequency, exact.response, {}, 70.0, 1)
    reference = frf.model_modes(system)[:2]
    modes = frf.modes_from_peaks(estimate, estimate, 2)
    assert len(modes) == 2
    for mode, ref in zip(modes, reference):
        assert mode.frequency_hz == pytest.approx(ref.frequency_hz, rel=1e-3)
        assert mode.damping_ratio == pytest.approx(ref.damping_ratio, rel=0.01)


@pytest.mark.parametrize("u, segment, needle", [
    (np.ones(1000), None, "constant"),
    (np.arange(10.0), None, "at least"),
    (np.r_[np.arange(999.0), np.nan], None, "gaps"),
    (np.arange(1000.0), 5.0, "segment"),
])
def test_unusable_commands_are_refused_with_a_reason(u, segment, needle):
    with pytest.raises(frf.FrfError, match=needle):
        frf.h1_estimate(u, {"theta": np.zeros(u.size)}, DT, segment)
