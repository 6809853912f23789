"""The studies behind the reproduced figures and the validation table.

What the issue asks to be asserted: the default integrator's Fig. 6 curve is bounded for
every eta; the explicit scheme diverges above its computed stability limit and not below it;
the rotating in-plane frequencies match the published values to the tolerance the
convergence table justifies; the spin-up tip stays bounded with stiffening and grows without
it.  Plus the independent references these rest on (closed forms, assumed modes) and the
documents generated from them.  Tolerances are explained next to each assertion; coarse
(:data:`~viscobeam_ros.paper.common.QUICK`) settings keep the file to a few seconds.
"""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from doc_tables import assert_fresh, fragment_present, numbers_close
from viscobeam_ros.io.config import load_config
from viscobeam_ros.io.tables import write_table
from viscobeam_ros.model.motor import DCMotor
from viscobeam_ros.model.parameters import ArmParameters, MotorParameters
from viscobeam_ros.paper.common import (CANTILEVER_ROOTS, FIG6_TIME, FULL, KANE_BEAM, MODELS,
                                        PULSE_AMPLITUDE, QUICK, ROTATING_GAMMAS,
                                        ROTATING_REFERENCE, ROTATING_REFERENCE_ROUNDING,
                                        SPINUP_PERIOD, StudySettings, arm)
from viscobeam_ros.paper.discrepancies import CHEAP_DISCREPANCIES, DISCREPANCIES, discrepancy_rows
from viscobeam_ros.paper.figures import (explicit_pulse_run, explicit_step_for_eta, figure_3,
                                         figure_4, figure_6, figure_coupled, motor_alone_response,
                                         motor_closed_form, paper_coupled_response,
                                         square_wave_switches)
from viscobeam_ros.paper.spinup import (_cantilever_modes, growth_rate, kane_config_yaml,
                                        kane_first_frequency, spinup_modal_reference,
                                        spinup_tip)
from viscobeam_ros.paper.validation import (VALIDATION_CASES, rotating_frequencies, unstable_root,
                                            validation_rows)

DOCS = Path(__file__).resolve().parents[2] / "docs"


# -- Fig. 6: the damping sweep -----------------------------------------------------------------
@pytest.fixture(scope="module")
def fig6():
    return figure_6(QUICK)


def test_fig6_default_integrator_is_bounded_for_every_eta(fig6):
    etas = fig6.columns["eta [Pa s]"]
    assert etas.max() > 35.0 * 2          # the sweep goes well past the paper's 35
    tip = fig6.columns["tip_2s_midpoint_dt0.001 [m]"]
    peak = fig6.columns["peak_tip_midpoint_dt0.001 [m]"]
    assert np.all(np.isfinite(tip)) and np.all(np.isfinite(peak))
    # quasi-static deflection under the pulse's 1.27 rad/s^2 is -8.9e-5 m
    # (docs/paper-notes.md, reference numbers); an undamped step response overshoots to twice
    # that: 2e-4 m bounds every eta
    assert np.all(peak < 2e-4)
    # damped cases sit at the quasi-static value at t = 2 s (notes: -8.9e-5 m at eta = 35)
    damped = etas >= 35.0
    np.testing.assert_allclose(tip[damped], -8.89e-5, rtol=0.01)
    # the summary's verdict says what the columns show (it is printed by reproduce)
    assert fig6.summary["midpoint bounded at every eta"] == str(bool(np.all(peak < 1e-2)))


def test_fig6_explicit_scheme_diverges_above_its_limit_only(fig6):
    limit = fig6.summary["explicit stability limit crossed at eta [Pa s]"]
    assert 35.0 < limit < 35.1            # the step was chosen so (docs/paper-notes.md, item 7)
    etas = fig6.columns["eta [Pa s]"]
    diverged_at = fig6.columns["explicit_diverged_at [s]"]
    below, above = etas < limit, etas > limit
    assert below.any() and above.any()
    assert np.all(np.isnan(diverged_at[below]))            # ran to t = 2 s
    assert np.all(diverged_at[above] < FIG6_TIME)         # diverged before it
    # where stable, it agrees with the midpoint rule once the vibration is damped (eta >=
    # 35: both at the quasi-static deflection; 0.2 % is the two schemes' O(dt) difference)
    tip_exp = fig6.columns["tip_2s_explicit [m]"]
    tip_mid = fig6.columns["tip_2s_midpoint_dt0.001 [m]"]
    k = int(np.flatnonzero(etas == 35.0)[0])
    assert tip_exp[k] == pytest.approx(tip_mid[k], rel=2e-3)


def _spectral_radius(omega, zeta, h):
    """Largest |eigenvalue| of one lagged-damping central-difference step of the mode
    q'' + 2 zeta omega q' + omega^2 q = 0: v+ = v + h (-omega^2 q - 2 zeta omega v),
    q+ = q + h v+ (the scheme of the paper, written out for one mode)."""
    step_v = np.array([[1.0, 0.0], [-h * omega ** 2, 1.0 - 2.0 * h * zeta * omega]])
    step_q = np.array([[1.0, h], [0.0, 1.0]])
    return float(np.abs(np.linalg.eigvals(step_q @ step_v)).max())


def test_explicit_step_is_the_limit_at_eta_35():
    dt, eta_limit = explicit_step_for_eta(35.0)
    assert FIG6_TIME / dt == pytest.approx(round(FIG6_TIME / dt), abs=1e-9)
    assert dt == pytest.approx(1.8e-4, rel=0.02)             # notes 7: dt ~ 1.8e-4 s
    # Independently of the closed-form limit the code uses: the amplification matrix of the
    # stiffest mode (its frequency from the undamped eigenproblem; zeta = eta omega / 2E)
    # has spectral radius 1 at this step at eta_limit, below 1 just below, above 1 just above.
    beam = arm("torque", eta_limit).beam
    size = beam.n + 1
    stiff = np.zeros((size, size))
    stiff[1:, 1:] = beam.stiffness.dense()
    mass = beam.mass_matrix(np.zeros(beam.n))
    omega = float(np.sqrt(np.max(np.linalg.eigvals(np.linalg.solve(mass, stiff)).real)))
    youngs = arm("torque").params.beam.youngs_modulus
    for eta, stable in ((eta_limit * (1 - 1e-3), True), (eta_limit * (1 + 1e-3), False)):
        rho = _spectral_radius(omega, 0.5 * eta / youngs * omega, dt)
        assert (rho <= 1.0 + 1e-12) is stable, (eta, rho)


def test_explicit_run_near_the_limit():
    # half a Pa s on either side of the computed limit: stable through 2 s below, diverged
    # within 2 s above (growth ~ 1.05 per step at +1 Pa s, docs/paper-notes.md, item 7)
    dt, eta_limit = explicit_step_for_eta(35.0)
    for eta, diverges in ((eta_limit - 0.5, False), (eta_limit + 0.5, True)):
        run = explicit_pulse_run(arm("torque", eta), dt, FIG6_TIME, bound=2e-3)
        assert run.diverged is diverges, eta
        if not diverges:
            assert abs(run.tip) < 1e-3 and run.peak < 2e-4


# -- rotating cantilever -----------------------------------------------------------------------
@pytest.mark.parametrize("gamma", ROTATING_GAMMAS)
def test_rotating_frequencies_match_published_values(gamma):
    f32 = rotating_frequencies(gamma, 32)
    f64 = rotating_frequencies(gamma, 64)
    for k in (0, 1):
        reference = ROTATING_REFERENCE[gamma][k]
        # raw FD converges from below as h^2: within 0.2 % at n = 64 (measured 0.02-0.13 %)
        assert f64[k] < reference * (1 + ROTATING_REFERENCE_ROUNDING) < f64[k] * 1.002
        # Richardson removes h^2: measured within 1.2e-5 of 4-decimal references (rounding
        # 1.4e-5 relative); the convergence table justifies 3e-5
        assert (4 * f64[k] - f32[k]) / 3 == pytest.approx(reference, rel=3e-5)


def test_unstiffened_rotating_cantilever_has_an_unstable_root():
    # softening only: omega^2 = omega_0^2 - gamma^2 per clamped mode, so gamma = 5 > 3.516
    # gives a real root sqrt(25 - 3.516^2) = 3.555; the FD omega_0 is 0.021 % low at n = 64,
    # which moves the root up by (omega_0 / root)^2 x 0.021 % = 2.0e-4
    assert unstable_root(5.0, 64) == pytest.approx(
        math.sqrt(25.0 - CANTILEVER_ROOTS[0] ** 4), rel=4e-4)
    assert math.isnan(unstable_root(1.0, 32))


# -- spin-up -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def spinup_runs():
    return {(om, stiff): spinup_tip(om, QUICK, stiff)
            for om in (4.0, 10.0) for stiff in (True, False)}


def test_spinup_stays_bounded_with_stiffening(spinup_runs):
    for om in (4.0, 10.0):
        t, tip = spinup_runs[(om, True)]
        assert t[-1] == pytest.approx(QUICK.spinup_duration)
        # peaks 0.41 and 0.89 m at n = 8 (0.40 and 0.86 m converged) on a 10 m beam
        assert 0.3 < np.abs(tip).max() < 1.0
        # after the spin-up the beam oscillates about the undeformed steady spin: small
        assert np.abs(tip[t > SPINUP_PERIOD + 1]).max() < 0.05


def test_spinup_grows_without_stiffening(spinup_runs):
    omega1 = kane_first_frequency()
    assert omega1 == pytest.approx(3.79, abs=0.01)
    for om in (4.0, 10.0):
        t, tip = spinup_runs[(om, False)]
        _, stiff = spinup_runs[(om, True)]
        assert np.nanmax(np.abs(tip)) > 100 * np.abs(stiff).max()
        # exponential growth at sqrt(Omega^2 - omega_1^2) once the spin-up is over; at n = 8
        # the FD omega_1 is 1.3 % low, which the rate amplifies 9x at Omega = 4 (measured
        # +11 %) and 0.2x at 10 (+0.2 %)
        rate = growth_rate(t, tip, SPINUP_PERIOD + 1, QUICK.spinup_duration)
        expected = math.sqrt(om * om - omega1 * omega1)
        assert rate == pytest.approx(expected, rel=0.15 if om < 5 else 0.01)


def test_spinup_modal_reference_is_converged_and_matches_fd():
    t, ref4 = spinup_modal_reference(10.0, 10.0, modes=4)
    _, ref6 = spinup_modal_reference(10.0, 10.0, modes=6, times=t)
    # the tip peak moves by 1.5e-4 relative from 4 to 6 modes
    assert np.abs(ref6).max() == pytest.approx(np.abs(ref4).max(), rel=5e-4)
    settings = QUICK
    _, fd8 = spinup_tip(10.0, settings, True)
    _, fd16 = spinup_tip(10.0, StudySettings(spinup_segments=16, spinup_dt=5e-3), True)
    richardson = (4 * np.abs(fd16).max() - np.abs(fd8).max()) / 3
    # the FD peak is O(h^2): Richardson of n = 8, 16 lands within 1.1e-4 of the modes
    assert richardson == pytest.approx(np.abs(ref6).max(), rel=1e-3)


def test_cantilever_modes_are_mass_orthonormal():
    nodes, weights = np.polynomial.legendre.leggauss(96)
    length, rho = 10.0, 1.2
    x, w = 0.5 * length * (nodes + 1), 0.5 * length * weights
    _, phi, _ = _cantilever_modes(length, rho, 6, x)
    gram = (phi * (rho * w)) @ phi.T
    np.testing.assert_allclose(gram, np.eye(6), atol=1e-9)


# -- motor and coupling ------------------------------------------------------------------------
def test_motor_closed_form_matches_the_matrix_exponential():
    r = motor_alone_response(5.0, 1e-3)
    for name in ("theta", "omega", "current"):
        np.testing.assert_allclose(r[name], r[f"closed_{name}"], rtol=0,
                                   atol=1e-9 * np.abs(r[name]).max())
    # the speed approaches V / (N K_m) with the slow root: 2.5 s is 6 time constants
    steady = DCMotor(MotorParameters()).steady_speed(5.0)
    assert r["omega"][2500] == pytest.approx(steady, rel=5e-3)


def test_printed_coupling_never_deflects_the_beam():
    printed = paper_coupled_response(5.0, 1e-3)
    assert np.all(printed["tip_deflection"] == 0.0)
    # the hub row is the motor alone with twice its effective inertia (load J + J_e)
    motor = MotorParameters()
    closed = motor_closed_form(motor, printed["t"], *square_wave_switches(5.0),
                               load_inertia=motor.load_inertia + motor.effective_inertia)
    np.testing.assert_allclose(printed["omega"], closed["omega"], atol=1e-9)


def test_coupled_figure_and_rigid_closed_form():
    fig = figure_coupled(QUICK)
    consistent = fig.summary["consistent: omega at 2.5 s [rad/s]"]
    rigid = fig.summary["rigid arm closed form: omega at 2.5 s [rad/s]"]
    # flexible modes (431 rad/s) hardly change a 1.8 s mechanical response: 1e-3
    assert consistent == pytest.approx(rigid, rel=1e-3)
    assert fig.summary["paper Eq. 44: omega at 2.5 s [rad/s]"] > 1.2 * consistent
    assert 1e-4 < fig.summary["consistent: peak |tip| [m]"] < 1e-3


# -- energy ------------------------------------------------------------------------------------
def test_fig4_energy_is_conserved_and_nothing_damps():
    fig = figure_4(QUICK)
    for model in MODELS:
        # midpoint rule: exact for the quadratic energy up to the 1e-8 iteration tolerance
        assert fig.summary[f"{model}: energy variation after the pulse (relative)"] < 1e-8
        # "virtual damper": the tip amplitude does not decay (ratio 1.000, 1.004 measured)
        ratio = fig.summary[f"{model}: tip amplitude, last s / first s after the pulse"]
        assert ratio == pytest.approx(1.0, abs=0.05)


# -- validation table and the documents --------------------------------------------------------
#: Cases whose numbers come from eigenproblems only: reproducible to every printed digit.
EXACT_CASES = ("clamped", "free-hub", "rotating")


def test_cheap_validation_rows_pass():
    rows = validation_rows(QUICK, EXACT_CASES + ("energy", "power", "motor"))
    failed = [row.cells() for row in rows if not row.passed]
    assert not failed


@pytest.mark.slow
def test_validation_doc_lists_every_case_and_is_up_to_date():
    text = (DOCS / "validation.md").read_text(encoding="utf-8")
    for case in VALIDATION_CASES:
        assert f"| {case} |" in text, case
        assert f"viscobeam validate --case {case}" in text or "--case <case>" in text
    assert "| FAIL |" not in text
    # regenerate the rows computed from eigenproblems: the doc must carry each, its text
    # verbatim and its computed value and error within 1 % of the row's own tolerance (the
    # rounding of these eigenvalues moves them by < 1e-4 of it between machines) plus the
    # printing's last digit
    rows = {markdown_line(row): row for row in validation_rows(FULL, EXACT_CASES)}
    assert_fresh(list(rows), text, "run viscobeam validate --markdown docs/validation.md",
                 rtol=0.0, close=lambda line, found: row_matches(rows[line], found))


#: Share of a row's tolerance by which a regenerated value may differ from the doc's.
FRESHNESS_SHARE = 0.01


def markdown_line(row):
    return "| " + " | ".join(c.replace("|", "\\|") for c in row.cells()) + " |"


def row_matches(row, found):
    """Whether the doc's line ``found`` is ``row``: every text cell equal, the computed value
    and the error within :data:`FRESHNESS_SHARE` of the row's tolerance."""
    cells = [c.strip() for c in re.split(r"(?<!\\)\|", found)[1:-1]]
    expected = [c.replace("|", "\\|") for c in row.cells()]
    if len(cells) != len(expected):
        return False
    computed, error = 4, 5
    slack = FRESHNESS_SHARE * row.tolerance
    scale = abs(row.reference) if row.relative and row.reference else 1.0
    texts = [i for i in range(len(cells)) if i not in (computed, error)]
    return (all(cells[i] == expected[i] for i in texts)
            and cells[error].endswith(" rel") == row.relative
            and numbers_close(cells[computed], expected[computed], 0.0, slack * scale)
            and numbers_close(cells[error].removesuffix(" rel"),
                              expected[error].removesuffix(" rel"), 0.0, slack))


def test_paper_notes_cover_every_discrepancy():
    text = (DOCS / "paper-notes.md").read_text(encoding="utf-8")
    for item in DISCREPANCIES:
        assert f"`{item}`" in text, item
    # the eigenproblem items are quoted, their text verbatim and their numbers within 1e-4
    # (eigenvalues of n = 8 matrices: rounding below 1e-10 relative) plus the printing's last
    # digit, so they cannot drift
    for row in discrepancy_rows(FULL, CHEAP_DISCREPANCIES):
        assert fragment_present(row.measured, text, rtol=1e-4), \
            f"docs/paper-notes.md is stale for {row.item}: {row.measured}"


def test_figure_data_is_consistent():
    fig = figure_3(QUICK)
    assert fig.columns["hub_torque [N m]"].max() == PULSE_AMPLITUDE
    lengths = {len(v) for v in fig.columns.values()}
    assert len(lengths) == 1
    with pytest.raises(ValueError, match="differ in length"):
        write_table("unused.csv", {"a": np.zeros(2), "b": np.zeros(3)})
    assert re.fullmatch(r"fig\d_\w+", fig.name)


def test_shipped_kane_config_is_generated_from_the_kane_beam():
    # README's spin-up example runs on config/kane.yaml; one source of truth: KANE_BEAM
    shipped = Path(__file__).resolve().parents[2] / "config" / "kane.yaml"
    assert shipped.read_text(encoding="utf-8") == kane_config_yaml(), \
        "config/kane.yaml is stale: regenerate it with ./dev docs kane-config"
    assert load_config(shipped) == ArmParameters().with_values(KANE_BEAM)
