"""Structural matrices: stencils, definiteness, frequencies against closed-form results."""

import numpy as np
import pytest
from scipy.linalg import eigh

from viscobeam_ros.model.beam import BeamHubModel
from viscobeam_ros.model.parameters import ArmParameters

#: Cantilever roots beta_1 L and the free-hub root lambda_1 (docs/paper-notes.md, reference
#: numbers).
BETA_1 = 1.875104
LAMBDA_FREE_HUB = 3.3484
EI, RHO, L = 1480.0, 1.0, 1.0
OMEGA_SCALE = np.sqrt(EI / (RHO * L ** 4))


def model(**values):
    return BeamHubModel.from_parameters(ArmParameters().with_values(values))


@pytest.mark.parametrize("stencil,row1", [("central", [7, -4, 1]), ("paper", [6, -4, 1])])
def test_stiffness_rows(stencil, row1):
    m = model(**{"model.stencil": stencil})
    k = m.stiffness.dense() * m.h ** 3 / EI
    assert np.allclose(k[0, :3], row1)
    assert np.allclose(k[3, 1:6], [1, -4, 6, -4, 1])
    assert np.allclose(k[-2, -4:], [1, -4, 5, -2])                # notes 4, row n-1
    assert np.allclose(k[-1, -3:], [1, -2, 1])                    # row n, half tip mass


@pytest.mark.parametrize("stencil", ["central", "paper"])
@pytest.mark.parametrize("n", [4, 8, 33])
def test_k_and_damping_symmetric_psd(stencil, n):
    m = model(**{"model.stencil": stencil, "beam.segments": n})
    k = m.stiffness.dense()
    c = m.damping_factor * k
    for a in (k, c, m.geometric.dense()):
        assert np.allclose(a, a.T, rtol=0, atol=1e-12 * abs(a).max())
        assert np.linalg.eigvalsh(a).min() >= -1e-10 * np.linalg.eigvalsh(a).max()
    assert m.damping_factor == pytest.approx(35.0 / 1e6)


def test_banded_matvec_equals_dense():
    m = model(**{"beam.segments": 13})
    v = np.random.default_rng(0).normal(size=13)
    for a in (m.stiffness, m.geometric, m.spin):
        assert np.allclose(a.matvec(v), a.dense() @ v, rtol=1e-13, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("stiffening", [False, True])
def test_mass_matrix_spd_for_random_states(stiffening):
    rng = np.random.default_rng(1)
    for n in (4, 8, 64, 256):
        m = model(**{"beam.segments": n, "model.geometric_stiffening": stiffening})
        s = m.x - m.x[0] + m.h
        for _ in range(20):
            if stiffening:
                # the foreshortening term is a small-slope model: smooth random shapes with
                # |w'| <= 0.1 (tip deflection up to ~10 % of L)
                coeffs = rng.uniform(-1, 1, size=4) * 0.05
                w = sum(c * (s / L) ** (k + 2) for k, c in enumerate(coeffs))
            else:
                w = rng.normal(scale=0.2, size=n)           # any state at all
            mm = m.mass_matrix(w)
            assert np.allclose(mm, mm.T)
            assert np.linalg.eigvalsh(mm).min() > 0
            np.linalg.cholesky(mm)


def clamped_error(n, stencil):
    m = model(**{"beam.segments": n, "model.stencil": stencil})
    exact = BETA_1 ** 2 * OMEGA_SCALE
    return (m.natural_frequencies_clamped()[0] - exact) / exact


def test_clamped_frequency_matches_notes_table():
    assert clamped_error(8, "central") == pytest.approx(-0.0130, abs=5e-5)
    assert clamped_error(8, "paper") == pytest.approx(-0.116, abs=5e-4)
    assert clamped_error(64, "central") == pytest.approx(-0.00021, abs=5e-6)


@pytest.mark.parametrize("stencil,order", [("central", 2.0), ("paper", 1.0)])
def test_clamped_frequency_convergence_order(stencil, order):
    ns = np.array([16, 32, 64, 128])
    errors = np.array([abs(clamped_error(n, stencil)) for n in ns])
    slopes = -np.diff(np.log(errors)) / np.diff(np.log(ns))
    # observed order between successive refinements; the paper's root is O(h) with an O(h^2)
    # correction still visible at n = 16, hence the tolerance
    assert slopes == pytest.approx(np.full(3, order), abs=0.1)


def free_hub_frequency(n):
    m = model(**{"beam.segments": n})
    k = np.zeros((n + 1, n + 1))
    k[1:, 1:] = m.stiffness.dense()
    lam = eigh(k, m.mass_matrix(np.zeros(n)), eigvals_only=True)
    return np.sqrt(lam[1])                 # lam[0] = 0 is the rigid-body rotation


def test_free_hub_frequency_converges_to_table_1_value():
    exact = LAMBDA_FREE_HUB ** 2 * OMEGA_SCALE                 # 431.3 rad/s (68.7 Hz)
    assert free_hub_frequency(8) == pytest.approx(434.6, abs=0.1)  # notes: measured 434.6
    errors = [abs(free_hub_frequency(n) - exact) / exact for n in (16, 32, 64, 128)]
    assert errors[-1] < 2e-4                 # lambda is given to 5 digits: 3e-5 relative
    assert np.all(np.diff(errors) < 0)


def test_geometric_stiffness_quadrature():
    # w = a (x - r) has slope a everywhere: w^T K_G w = a^2 int N(x) dx exactly
    m = model(**{"beam.segments": 10})
    r, a = 0.075, 0.01
    w = a * (m.x - r)
    integral = RHO / 2 * ((r + L) ** 2 * L - ((r + L) ** 3 - r ** 3) / 3)
    assert w @ m.geometric.matvec(w) == pytest.approx(a * a * integral, rel=1e-12)
