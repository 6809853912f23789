"""State-space form: quasi-linear identity, analytic Jacobian, ZOH, modes, files.

Reference numbers are public results for the cantilever and the rotating cantilever
(docs/paper-notes.md, reference numbers); each tolerance is justified next to its assertion.
"""

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import eigh, expm

from viscobeam_ros.io.modelfiles import load, save
from viscobeam_ros.model.motor import DCMotor
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.statespace import (Mode, StateSpaceModel, discretize, equilibrium,
                                            linearize, modal_summary, output_matrices,
                                            quasi_linear, rigid_body_modes, second_order_matrices)
from viscobeam_ros.model.system import ArmSystem

EPS = np.finfo(float).eps
#: sqrt(EI / (rho L^4)) of Table 1 (EI = 1480 N m^2, rho = 1 kg/m, L = 1 m), rad/s.
TABLE1_FREQUENCY_SCALE = math.sqrt(1480.0)


def make(drive="motor", **values):
    return ArmSystem(ArmParameters().with_values(values), drive)


def random_state(system, rng):
    """A state with physically sized entries: i ~ 2 A, theta ~ 1 rad, w ~ 1 cm, theta' ~
    5 rad/s, w' ~ 0.5 m/s (large enough that every nonlinear term matters)."""
    lay = system.layout
    x = np.empty(lay.size)
    x[lay.theta] = rng.normal()
    x[lay.w] = 1e-2 * rng.normal(size=system.beam.n)
    x[lay.omega] = 5.0 * rng.normal()
    x[lay.wdot] = 0.5 * rng.normal(size=system.beam.n)
    if lay.has_current:
        x[0] = 2.0 * rng.normal()
    return x


def fd_jacobian(fun, x0, scale):
    """Central-difference Jacobian with step ``eps^(1/3) * scale_j`` per column."""
    h = EPS ** (1.0 / 3.0) * scale
    columns = []
    for j in range(x0.size):
        e = np.zeros(x0.size)
        e[j] = h[j]
        columns.append((fun(x0 + e) - fun(x0 - e)) / (2.0 * h[j]))
    return np.column_stack(columns)


# -- quasi-linear form ------------------------------------------------------------------------
@pytest.mark.parametrize("drive", ["motor", "torque"])
@pytest.mark.parametrize("stiffening", [True, False])
@pytest.mark.parametrize("stencil", ["central", "paper"])
def test_quasi_linear_reproduces_f(drive, stiffening, stencil):
    system = make(drive, **{"model.geometric_stiffening": stiffening, "model.stencil": stencil})
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = random_state(system, rng)
        u = rng.normal(size=system.n_inputs)
        a, b = quasi_linear(system, x)
        f = system.f(0.0, x, u)
        # Both sides sum the same terms in a different order (Schur complement on the hub
        # row in f, a Cholesky solve here), so they agree to ~eps cond(M) times the size of
        # the terms |A||X| + |B||U| (large bending forces cancel in the accelerations).
        # cond(M) is 30 (motor) and 264 (torque drive, no rotor inertia): eps cond(M) ~
        # 6e-14; measured worst 2.4e-13 over 20 states per case, median 5e-15.
        scale = np.abs(a) @ np.abs(x) + np.abs(b) @ np.abs(u)
        assert np.max(np.abs(f - (a @ x + b @ u)) / scale) < 1e-12


def test_second_order_form_is_the_papers_structure():
    system = make("torque")
    x = random_state(system, np.random.default_rng(3))
    mass, damping, stiffness = second_order_matrices(system, x)
    np.testing.assert_array_equal(mass, mass.T)
    assert np.all(np.linalg.eigvalsh(mass) > 0.0)
    np.testing.assert_array_equal(stiffness[0], 0.0)
    np.testing.assert_array_equal(stiffness[:, 0], 0.0)
    # hub row carries 2 theta' S w (times w'), beam column -theta' S w (times theta')
    lay = system.layout
    sw = system.beam.spin.matvec(x[lay.w])
    np.testing.assert_allclose(damping[0, 1:], 2.0 * x[lay.omega] * sw, rtol=1e-15)
    np.testing.assert_allclose(damping[1:, 0], -x[lay.omega] * sw, rtol=1e-15)


# -- equilibrium and analytic linearisation ----------------------------------------------------
@pytest.mark.parametrize("drive", ["motor", "torque"])
@pytest.mark.parametrize("omega", [0.0, 5.0, -3.0])
def test_equilibrium_is_stationary(drive, omega):
    system = make(drive)
    x_eq, u_eq = equilibrium(system, omega)
    dx = system.f(0.0, x_eq, u_eq)
    lay = system.layout
    assert dx[lay.theta] == omega
    # everything but theta is exactly stationary: the back-emf voltage cancels R i + N K_m
    # theta' with the same floating-point product, and w = w' = 0 zeroes every beam force
    np.testing.assert_array_equal(np.delete(dx, lay.theta), 0.0)
    if drive == "motor":
        assert u_eq[0] == pytest.approx(omega * system.params.motor.torque_gain)


@pytest.mark.parametrize("drive", ["motor", "torque"])
@pytest.mark.parametrize("omega", [0.0, 5.0])
@pytest.mark.parametrize("stiffening", [True, False])
def test_linearize_matches_finite_differences(drive, omega, stiffening):
    system = make(drive, **{"model.geometric_stiffening": stiffening})
    model = linearize(system, omega)
    x_eq, u_eq = model.x_eq, model.u_eq
    np.testing.assert_array_equal(x_eq, equilibrium(system, omega)[0])
    lay = system.layout
    # FD step per state: eps^(1/3) times a typical size (A, rad, 1 mm, rad/s, 1 cm/s)
    scale = np.empty(lay.size)
    scale[lay.theta] = 1.0
    scale[lay.w] = 1e-3
    scale[lay.omega] = max(1.0, abs(omega))
    scale[lay.wdot] = 1e-2
    if lay.has_current:
        scale[0] = 1.0
    jac_x = fd_jacobian(lambda x: system.f(0.0, x, u_eq), x_eq, scale)
    jac_u = fd_jacobian(lambda u: system.f(0.0, x_eq, u), u_eq, np.ones(u_eq.size))
    # Central differences: truncation h^2 f'''/6 plus rounding eps |f| / h, at most of order
    # eps^(2/3) ~ 4e-11 of a column's size; measured worst 1.3e-11 over the eight cases.
    # The tolerance 1e-9 of each column's largest entry (margin ~75)
    # must still resolve the smallest physical term, Omega^2 S ~ 25 1/s^2 against bending
    # entries ~4e7 1/s^2 in the same w columns (6e-7 of the column): checked below.
    rtol = 1e-9
    for analytic, numeric in ((model.A, jac_x), (model.B, jac_u)):
        column = np.max(np.abs(numeric), axis=0, keepdims=True)
        assert np.all(np.abs(analytic - numeric) <= rtol * column)
    if omega:
        spin_term = np.abs(model.A - linearize(system).A)[:, lay.w]
        assert np.max(spin_term / np.max(np.abs(jac_x[:, lay.w]), axis=0)) > 100 * rtol


def test_linearize_at_rest_equals_quasi_linear_at_rest():
    # at rest the paper's A(X) is the Jacobian; spinning it is not (centrifugal term in C)
    for drive in ("motor", "torque"):
        system = make(drive)
        model = linearize(system)
        a, b = quasi_linear(system, model.x_eq)
        np.testing.assert_allclose(model.A, a, rtol=0, atol=1e-15 * np.max(np.abs(a)))
        np.testing.assert_allclose(model.B, b, rtol=0, atol=1e-15 * np.max(np.abs(b)))
    spinning = linearize(make("torque"), 5.0)
    a, _ = quasi_linear(make("torque"), spinning.x_eq)
    assert not np.allclose(spinning.A, a)


def test_model_names_and_outputs():
    system = make("motor")
    model = linearize(system, outputs=("theta", "tip_deflection", "omega", "current"))
    n = system.beam.n
    assert model.A.shape == (2 * n + 3, 2 * n + 3) and model.B.shape == (2 * n + 3, 2)
    assert model.state_names[:2] == ("current", "theta")
    assert model.input_names == ("voltage", "disturbance_torque")
    assert model.output_names == ("theta", "tip_deflection", "omega", "current")
    assert model.dt is None and not model.is_discrete
    x = random_state(system, np.random.default_rng(1))
    lay = system.layout
    np.testing.assert_array_equal(model.C @ x, [x[lay.theta], x[lay.tip], x[lay.omega], x[0]])
    np.testing.assert_array_equal(model.D, 0.0)
    # Eq. 45 default: theta and the tip deflection
    c, d = output_matrices(make("torque"))
    assert c.shape == (2, 2 * n + 2) and d.shape == (2, 1)
    assert c[0, 0] == 1.0 and c[1, n] == 1.0 and c.sum() == 2.0
    with pytest.raises(ValueError, match="current"):
        output_matrices(make("torque"), ("theta", "current"))
    with pytest.raises(ValueError, match="'speed'.*allowed: theta, tip_deflection"):
        output_matrices(system, ("speed",))
    with pytest.raises(ValueError, match="repeated"):
        output_matrices(system, ("theta", "theta"))


def test_model_from_the_motor_alone_matrices():
    # Eq. 37-38 typed in directly: one rigid-body mode (theta), two real poles, and the ZOH
    # response equals DCMotor.simulate (the same exponential: agreement to rounding)
    motor = DCMotor(ArmParameters().motor)
    a, b, c, d = motor.matrices
    model = StateSpaceModel(a, b, c, d, ("theta", "omega", "current"),
                            ("voltage", "load_torque"), ("theta", "omega"),
                            x_eq=np.zeros(3), u_eq=np.zeros(2))
    assert rigid_body_modes(model) == 1
    assert [m.oscillatory for m in modal_summary(model)] == [False, False]
    disc = discretize(model, 0.01)
    inputs = np.tile([5.0, 0.0], (50, 1))
    x = np.zeros(3)
    for u in inputs:
        x = disc.A @ x + disc.B @ u
    np.testing.assert_allclose(x, motor.simulate(np.zeros(3), inputs, 0.01)[-1], rtol=1e-14)


def test_model_validates_shapes_and_is_read_only():
    model = linearize(make("motor"))
    n = model.n_states
    with pytest.raises(ValueError, match=rf"B: expected \({n}, 2\) but found \({n}, 3\)"):
        dataclasses.replace(model, B=np.zeros((n, 3)))
    with pytest.raises(ValueError, match=r"x_eq: expected"):
        dataclasses.replace(model, x_eq=np.zeros(n + 1))
    with pytest.raises(ValueError, match="dt"):
        dataclasses.replace(model, dt=-1e-3)
    with pytest.raises(ValueError):
        model.A[0, 0] = 1.0


# -- discretisation ----------------------------------------------------------------------------
def test_discretize_is_the_matrix_exponential():
    model = linearize(make("motor"), 2.0)
    dt = 1e-3
    disc = discretize(model, dt)
    assert disc.dt == dt and disc.is_discrete
    # Van Loan block exponential vs. the plain one: the same Pade / scaling-and-squaring
    # algorithm, measured agreement 9e-16 of max|A_d| (~1.2e3) at n = 8; 1e-13 allows for
    # a different number of squarings (the block matrix has a larger norm).
    np.testing.assert_allclose(disc.A, expm(model.A * dt), rtol=0,
                               atol=1e-13 * np.max(np.abs(disc.A)))
    np.testing.assert_array_equal(disc.C, model.C)
    np.testing.assert_array_equal(disc.x_eq, model.x_eq)
    with pytest.raises(ValueError, match="already discrete"):
        discretize(disc, dt)
    with pytest.raises(ValueError, match="dt"):
        discretize(model, 0.0)


def test_discrete_step_matches_nonlinear_simulation():
    """A small voltage step: the ZOH model against solve_ivp on the nonlinear system.f."""
    system = make("motor")
    disc = discretize(linearize(system), 1e-3)
    volts, steps = 0.05, 60
    u = np.array([volts, 0.0])
    x = np.zeros(disc.n_states)
    discrete = [x]
    for _ in range(steps):
        x = disc.A @ x + disc.B @ u
        discrete.append(x)
    discrete = np.array(discrete)
    t = 1e-3 * np.arange(steps + 1)
    ref = solve_ivp(lambda t_, x_: system.f(t_, x_, u), (0.0, t[-1]), np.zeros(disc.n_states),
                    method="DOP853", t_eval=t, rtol=1e-11, atol=1e-16)
    assert ref.success
    ref = ref.y.T
    # theta' reaches 1.3e-3 rad/s and the tip 2.4e-6 m: the nonlinear terms (theta'^2 S w,
    # w^T S w) are ~(theta' / omega_1)^2 ~ 1e-11 of the linear ones, so the difference is
    # the integrator's (rtol 1e-11, ~2800 evaluations): measured 5.9e-10 of each state's
    # range; 1e-8 leaves a margin of ~17.
    span = np.max(np.abs(ref), axis=0)
    assert np.all(span > 0.0)
    assert np.all(np.abs(discrete - ref) <= 1e-8 * span)


def test_motor_drive_steady_speed_is_the_motor_alone_value():
    # steady hub rate V / (N K_m) (Section 6) whatever the beam: slowest pole ~0.56 rad/s,
    # so 40 samples of 1 s leave e^-22 ~ 3e-10 of the transient
    system = make("motor")
    disc = discretize(linearize(system), 1.0)
    volts = 5.0
    x = np.zeros(disc.n_states)
    for _ in range(40):
        x = disc.A @ x + disc.B @ np.array([volts, 0.0])
    expected = volts / system.params.motor.torque_gain
    assert x[system.layout.omega] == pytest.approx(expected, rel=1e-8)
    assert x[0] == pytest.approx(0.0, abs=1e-8)


# -- modes -------------------------------------------------------------------------------------
def test_first_flexible_frequency_of_the_torque_drive():
    # Hub free, Table 1: 434.6 rad/s at n = 8 (docs/paper-notes.md, reference numbers),
    # converging to the continuum
    # value lambda_1^2 sqrt(EI / (rho L^4)) with lambda_1 = 3.3484, i.e. 431.3 rad/s.
    model = linearize(make("torque"))
    modes = modal_summary(model)
    assert rigid_body_modes(model) == 2
    assert len(modes) == model.n_states // 2 - 1
    assert all(isinstance(m, Mode) and m.oscillatory for m in modes)
    assert modes[0].frequency == pytest.approx(434.6, abs=0.05)  # notes give 4 digits
    assert modes[0].frequency_hz == pytest.approx(434.6 / (2 * math.pi), abs=0.01)
    # second-order convergence: n = 128 (measured 431.350) is within 0.05 % of 431.326
    fine = modal_summary(linearize(make("torque", **{"beam.segments": 128})))
    assert fine[0].frequency == pytest.approx(3.3484 ** 2 * TABLE1_FREQUENCY_SCALE, rel=5e-4)


def test_kelvin_voigt_damping_ratios_are_proportional():
    # C = (eta/E) K: each mode obeys q'' + (eta/E) w^2 q' + w^2 q = 0, so |lambda| is the
    # undamped frequency and zeta = eta w / (2E) exactly; the symmetric (eigh) and general
    # (eig of A) solvers agree to 1e-13 (frequencies) and 2e-13 (damping ratios) measured
    system = make("torque")
    beam = system.beam
    model = linearize(system)
    mass, _, stiffness = second_order_matrices(system, model.x_eq)
    undamped = np.sqrt(eigh(stiffness, mass, eigvals_only=True)[1:])
    modes = modal_summary(model)
    freqs = np.array([m.frequency for m in modes])
    zetas = np.array([m.damping_ratio for m in modes])
    np.testing.assert_allclose(freqs, undamped, rtol=1e-11)
    np.testing.assert_allclose(zetas, beam.damping_factor * freqs / 2.0, rtol=1e-11)
    eta, e = system.params.beam.viscosity, system.params.beam.youngs_modulus
    assert zetas[0] == pytest.approx(eta * 434.63 / (2 * e), rel=1e-4)


def test_motor_drive_modes_contain_the_motor_alone_poles():
    # the motor drive has one rigid-body mode (theta); theta' is damped by the back-emf.
    # Its two real poles are those of Eq. 37 with the rigid arm as the load (J = I_H + I_b);
    # the flexible beam shifts them slightly (measured: slow mechanical pole -0.56206 by
    # 1.3e-5, electrical pole -23.43 by 5.5e-4 relative).
    system = make("motor")
    model = linearize(system)
    assert rigid_body_modes(model) == 1
    modes = modal_summary(model)
    real = sorted(m.eigenvalue.real for m in modes if not m.oscillatory)
    motor = dataclasses.replace(system.params.motor, load_inertia=system.beam.rigid_inertia)
    rigid = np.sort(np.linalg.eigvals(DCMotor(motor).matrices[0]).real)[:2]
    assert real[0] == pytest.approx(rigid[0], rel=2e-3)
    assert real[1] == pytest.approx(rigid[1], rel=1e-4)
    assert all(m.damping_ratio > 0 for m in modes)
    # the discrete model has the same modes (log(z) / dt below Nyquist) and rigid count;
    # measured agreement 1.8e-12 relative (eigenvalues of expm vs. of A)
    disc = discretize(model, 1e-4)  # pi / dt = 3.1e4 rad/s > max frequency 9.5e3
    assert rigid_body_modes(disc) == 1
    np.testing.assert_allclose([m.eigenvalue for m in modal_summary(disc)],
                               [m.eigenvalue for m in modes], rtol=1e-10)


def _rotating(n, stiffening):
    params = {"beam.segments": n, "hub.inertia": 1e6, "beam.hub_radius": 0.0,
              "beam.viscosity": 0.0, "model.geometric_stiffening": stiffening}
    return make("torque", **params)


def _inplane(n, gamma, stiffening):
    """First two in-plane frequencies / sqrt(EI / (rho L^4)) at spin gamma."""
    system = _rotating(n, stiffening)
    model = linearize(system, gamma * TABLE1_FREQUENCY_SCALE)
    return model, [m.frequency / TABLE1_FREQUENCY_SCALE for m in modal_summary(model)]


@pytest.mark.parametrize("gamma, first, second", [(1.0, 3.5432, 22.1585),
                                                  (5.0, 4.0739, 24.9500),
                                                  (10.0, 5.0490, 32.1197)])
def test_rotating_cantilever_stiffens(gamma, first, second):
    # Hub inertia 1e6 kg m^2 clamps the root (frequency shift ~ I_b / I_H ~ 3e-7), r = 0,
    # eta = 0.  The FD frequencies converge from below as h^2 (docs/paper-notes.md, item 5:
    # -0.083 % at
    # n = 32, -0.021 % at n = 64 for gamma = 0), and more slowly with spin (measured at
    # n = 64: -0.021 %, -0.051 %, -0.127 % for the first mode at gamma = 1, 5, 10, -0.10 %
    # for the second).  Richardson extrapolation (4 f_64 - f_32) / 3 removes the h^2 term:
    # measured within 1.2e-5 relative of the references, which are themselves rounded to
    # 1.4e-5 relative (4 decimals on 3.5); the h^4 remainder, estimated from the
    # (64, 128) extrapolation, is below 1e-5.  So 3e-5 relative is a tight test.
    model32, f32 = _inplane(32, gamma, True)
    model64, f64 = _inplane(64, gamma, True)
    assert rigid_body_modes(model64) == 2
    for k, reference in ((0, first), (1, second)):
        assert f64[k] < reference < f64[k] * 1.002  # converging from below, within 0.2 %
        assert (4.0 * f64[k] - f32[k]) / 3.0 == pytest.approx(reference, rel=3e-5)
    # undamped and gyroscopically decoupled: purely imaginary eigenvalues
    assert all(abs(m.damping_ratio) < 1e-9 for m in modal_summary(model64)[:5])


def test_rotating_cantilever_without_stiffening_softens():
    # Without the axial force only -theta'^2 M_w w remains: omega^2 = omega_0^2 - Omega^2
    # per clamped mode (exact for M_w-proportional softening, up to the 3e-7 hub coupling),
    # below the non-rotating 3.5160, and divergence once Omega > omega_1 (docs/paper-notes.md,
    # item 9).
    _, rest = _inplane(32, 0.0, False)
    _, soft = _inplane(32, 1.0, False)
    _, stiff = _inplane(32, 1.0, True)
    assert soft[0] < rest[0] < stiff[0]
    assert soft[0] == pytest.approx(math.sqrt(rest[0] ** 2 - 1.0), rel=1e-6)
    assert rest[0] == pytest.approx(3.5160, rel=1e-3)  # n = 32: -0.083 % (notes 5)
    model, _ = _inplane(32, 5.0, False)  # gamma = 5 > 3.516: a real unstable root
    # eta = 0: the stable modes have Re(lambda) ~ eps |lambda| of either sign
    unstable = [m for m in modal_summary(model) if m.damping_ratio < -1e-9]
    assert len(unstable) == 1 and not unstable[0].oscillatory
    assert unstable[0].damping_ratio == pytest.approx(-1.0)


# -- files -------------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".npz", ".mat", ".json"])
@pytest.mark.parametrize("discrete", [False, True])
def test_save_load_round_trip(tmp_path, suffix, discrete):
    model = linearize(make("motor"), 1.5, outputs=("theta", "tip_deflection", "current"))
    if discrete:
        model = discretize(model, 2e-3)
    path = tmp_path / f"arm{suffix}"
    save(model, path)
    back = load(path)
    for name in ("A", "B", "C", "D", "x_eq", "u_eq"):
        # binary formats store the doubles, JSON writes repr(float): all bit-exact
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
        assert getattr(back, name).shape == getattr(model, name).shape
    assert back.state_names == model.state_names
    assert back.input_names == model.input_names
    assert back.output_names == model.output_names
    assert back.dt == model.dt
    if suffix == ".json":
        data = json.loads(path.read_text())
        assert data["dt"] == (2e-3 if discrete else None)


def test_bad_suffix_is_rejected(tmp_path):
    model = linearize(make("torque"))
    with pytest.raises(ValueError, match=r"'\.txt'.*allowed: \.npz, \.mat, \.json"):
        save(model, tmp_path / "arm.txt")
    with pytest.raises(ValueError, match=r"'\.csv'"):
        load(tmp_path / "arm.csv")
    assert not (tmp_path / "arm.txt").exists()


def test_load_rejects_foreign_json(tmp_path):
    path = tmp_path / "other.json"
    path.write_text('{"A": [[0]]}')
    with pytest.raises(ValueError, match="format"):
        load(path)
