"""The printed model and each discrepancy of the paper, measured (``viscobeam discrepancies``).

Items and their discussion: docs/paper-notes.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.linalg import eig, eigh
from scipy.optimize import brentq

from ..model.parameters import ArmParameters, MotorParameters
from ..model.statespace import linearize, modal_summary
from ..sim.integrators import explicit_stability_limit
from ..sim.signals import TorquePulse, VoltageSquare
from ..sim.simulator import simulate
from .common import (DIVERGENCE_FACTOR, FIG6_TIME, FULL, INTEGRATOR, PRODUCT_DT, PULSE_AMPLITUDE,
                     PULSE_WIDTH, VOLTAGE_AMPLITUDE, VOLTAGE_HALF_PERIOD, StudySettings, arm)
from .figures import (explicit_pulse_run, explicit_step_for_eta, figure_4, motor_alone_response,
                      paper_coupled_response)
from .spinup import spinup_tip
from .validation import (clamped_frequency, convergence_table, exact_frequency, free_hub_frequency,
                         unstable_root)

# -- the printed model and the paper's discrepancies ----------------------------------------


def printed_stiffness(segments: int = 8, free_end: str = "printed",
                      root: str = "paper") -> np.ndarray:
    """Beam block of the printed ``K`` of Eq. 29 per unit length (N/m^2), shape (n, n).

    Parameters
    ----------
    free_end : {"printed", "consistent"}
        Rows ``n-1, n``: ``[1 -4 5 -6], [1 -2 5]`` as printed, or the ghost-node elimination
        ``[1 -4 5 -2], [1 -2 1]`` (docs/paper-notes.md, item 4).
    root : {"paper", "central"}
        Row 1: ``[6 -4 1]`` (Eq. 24) or ``[7 -4 1]``.
    """
    n = segments
    p = ArmParameters()
    k = np.zeros((n, n))
    for i in range(n):
        for j, c in zip(range(i - 2, i + 3), (1.0, -4.0, 6.0, -4.0, 1.0)):
            if 0 <= j < n:
                k[i, j] = c
    k[0, :3] = (6.0 if root == "paper" else 7.0, -4.0, 1.0)
    if free_end == "printed":
        k[n - 2, n - 4:] = (1.0, -4.0, 5.0, -6.0)
        k[n - 1, n - 3:] = (1.0, -2.0, 5.0)
    else:
        k[n - 2, n - 4:] = (1.0, -4.0, 5.0, -2.0)
        k[n - 1, n - 3:] = (1.0, -2.0, 1.0)
    return p.beam.flexural_rigidity / p.beam.step ** 4 * k


def printed_mass(segments: int = 8, weighted: bool = False) -> np.ndarray:
    """``M`` of Eq. 28 at ``w = 0`` (hub row kg m^2), shape (n+1, n+1).

    ``weighted=False`` is the matrix as printed (``rho x_i`` and ``rho`` without the segment
    length ``h``); ``weighted=True`` multiplies the beam rows by ``h`` (lumped masses
    ``rho h``, half at the tip), as the consistent model does.
    """
    p = ArmParameters()
    n, h, r, rho = segments, p.beam.step, p.beam.hub_radius, p.beam.mass_per_length
    x = r + h * np.arange(1, n + 1)
    mass = np.full(n, rho * h if weighted else rho)
    if weighted:
        mass[-1] *= 0.5
    m = np.zeros((n + 1, n + 1))
    m[0, 0] = p.hub.inertia + rho * ((r + p.beam.length) ** 3 - r ** 3) / 3.0
    m[0, 1:] = m[1:, 0] = mass * x
    m[1:, 1:] = np.diag(mass)
    return m


def printed_model_roots(mass: np.ndarray, beam_stiffness: np.ndarray) -> np.ndarray:
    """Roots ``s`` of ``det(s^2 M + K) = 0`` with ``K`` bordered by the free hub row, 1/s."""
    n = beam_stiffness.shape[0]
    k = np.zeros((n + 1, n + 1))
    k[1:, 1:] = beam_stiffness
    lam = eig(-k, mass, right=False)
    lam = lam[np.isfinite(lam)]
    s = np.sqrt(lam.astype(complex))
    return np.concatenate([s, -s])


@dataclass(frozen=True)
class Discrepancy:
    """One measured discrepancy between the paper and the consistent model.

    Attributes
    ----------
    item : str
        Identifier used in ``docs/paper-notes.md``.
    paper : str
        What the paper prints or claims.
    measured : str
        What this package measures (numbers formatted as quoted in the docs).
    source : str
        Command or figure that shows it.
    """

    item: str
    paper: str
    measured: str
    source: str


def _d_table1_step(settings: StudySettings) -> Discrepancy:
    p = ArmParameters()
    n50 = int(round(p.beam.length / 0.02))
    return Discrepancy(
        "table1-step", "h = 0.02 m with L = 1 m, n = 8 ('n − 1 elements')",
        f"h = L/n = {p.beam.step:g} m; h = 0.02 m would mean n = {n50}: free-hub ω₁ "
        f"{free_hub_frequency(8, 'central'):.2f} rad/s (n = 8) vs "
        f"{free_hub_frequency(n50, 'central'):.2f} rad/s (n = {n50}); explicit limit at "
        f"η = 35: {explicit_stability_limit(arm('torque', 35.0, segments=8)):.4g} s vs "
        f"{explicit_stability_limit(arm('torque', 35.0, segments=n50)):.3g} s",
        "viscobeam discrepancies")


def _d_table1_inertia(settings: StudySettings) -> Discrepancy:
    p = ArmParameters()
    wb = 0.01 * 0.02 ** 3 / 12.0
    noodle = modal_summary(linearize(arm("torque", segments=8, beam__second_moment=wb)))
    return Discrepancy(
        "table1-inertia", "I = 0.148e-2 kg m² (with W = 0.01 m, B = 0.02 m)",
        f"EI = {p.beam.flexural_rigidity:g} N m² gives free-hub ω₁ = "
        f"{free_hub_frequency(8, 'central'):.1f} rad/s at n = 8 "
        f"({exact_frequency('free-hub'):.1f} exact); I = W B³/12 = {wb:.3g} m⁴ would give "
        f"{noodle[0].frequency:.3g} rad/s ({noodle[0].frequency_hz:.3g} Hz)",
        "viscobeam discrepancies")


def _d_quadrature_weight(settings: StudySettings) -> Discrepancy:
    mp = printed_mass(8, weighted=False)
    mc = printed_mass(8, weighted=True)
    schur = mp[0, 0] - mp[0, 1:] @ np.linalg.solve(mp[1:, 1:], mp[1:, 0])
    with_printed_k = printed_model_roots(mp, printed_stiffness(8, "printed"))
    with_consistent_k = printed_model_roots(mp, printed_stiffness(8, "consistent"))
    return Discrepancy(
        "quadrature-weight", "M of Eq. 28 (and Eq. 22) without the segment length h",
        f"printed M (n = 8) is indefinite: smallest eigenvalue "
        f"{np.linalg.eigvalsh(mp).min():.4f}, hub Schur complement {schur:.3f} kg m² (a "
        f"positive torque accelerates the hub backwards); the free-hub model has a real "
        f"root s = +{with_printed_k.real.max():.2f} 1/s with the printed K, "
        f"+{with_consistent_k.real.max():.2f} 1/s with the consistent K.  With the weight "
        f"h: smallest eigenvalue {np.linalg.eigvalsh(mc).min():.4g} (positive definite)",
        "viscobeam discrepancies")


def _d_free_end_rows(settings: StudySettings) -> Discrepancy:
    p = ArmParameters()
    kp = printed_stiffness(8, "printed")
    clamped = np.sort(np.sqrt(eig(kp, right=False).real / p.beam.mass_per_length))
    roots = printed_model_roots(printed_mass(8, weighted=True), kp * p.beam.step)
    asym = np.linalg.norm(kp - kp.T) / np.linalg.norm(kp)
    growing = roots[roots.real > 1e-6 * np.abs(roots).max()]
    exact = exact_frequency("clamped")
    return Discrepancy(
        "free-end-rows", "rows n−1, n of K (Eq. 26-27, 29): [1 −4 5 −6], [1 −2 5]",
        f"non-symmetric (‖K − Kᵀ‖/‖K‖ = {asym:.3f}); hub clamped, its first frequency is "
        f"{clamped[0]:.1f} rad/s against the exact {exact:.2f} "
        f"(+{100 * (clamped[0] / exact - 1):.0f} %); hub free (weighted M) it has "
        f"{growing.size} growing roots s = {growing[0].real:.2f} ± "
        f"{abs(growing[0].imag):.1f}j 1/s (e-folding {1e3 / growing[0].real:.1f} ms)",
        "viscobeam discrepancies")


def _d_root_stencil(settings: StudySettings) -> Discrepancy:
    exact = exact_frequency("clamped")
    err_c = clamped_frequency(8, "central") / exact - 1
    err_p = clamped_frequency(8, "paper") / exact - 1
    tc = convergence_table("clamped", "central", (32, 64))
    tp = convergence_table("clamped", "paper", (32, 64))
    return Discrepancy(
        "root-stencil", "backward difference w'(r) ≈ (w₀ − w₋₁)/h (Eq. 18): row 1 [6 −4 1]",
        f"clamped ω₁ error at n = 8: {100 * err_c:+.2f} % (central) vs {100 * err_p:+.1f} % "
        f"(paper); observed order {tc[-1].order:.2f} vs {tp[-1].order:.2f} (n = 32 → 64)",
        "viscobeam validate --case clamped")


def _d_virtual_damper(settings: StudySettings) -> Discrepancy:
    f4 = figure_4(settings).summary
    return Discrepancy(
        "virtual-damper", "η = 0: 'the centrifugal force behaves as a virtual damper'",
        f"energy after the pulse {f4['consistent: energy after the pulse [J]']:.8f} J, "
        f"relative variation "
        f"{f4['consistent: energy variation after the pulse (relative)']:.1e} over "
        f"{PULSE_WIDTH:g}-{settings.duration:g} s; tip amplitude in the last second / first "
        f"second after the pulse: "
        f"{f4['consistent: tip amplitude, last s / first s after the pulse']:.3f} "
        f"(paper's model: "
        f"{f4['paper: tip amplitude, last s / first s after the pulse']:.3f})",
        "viscobeam reproduce --figure 4")


def _d_eta_35(settings: StudySettings) -> Discrepancy:
    p = ArmParameters()
    dt_e, eta_lim = explicit_step_for_eta(35.0, 8)
    runs = {}
    for eta in (35.0, 35.05, 36.0, 40.0):
        system = arm("torque", eta)
        mid = simulate(system, TorquePulse(PULSE_AMPLITUDE, PULSE_WIDTH), FIG6_TIME,
                       PRODUCT_DT, INTEGRATOR).column("tip_deflection")
        runs[eta] = (mid, explicit_pulse_run(system, dt_e, FIG6_TIME,
                                             DIVERGENCE_FACTOR * np.abs(mid).max()))
    mid35, exp35 = runs[35.0]
    omega_max = _max_frequency(8)
    zeta_max = 0.5 * 35.0 / p.beam.youngs_modulus * omega_max
    return Discrepancy(
        "eta-35", "'if the damping is higher than 35, the tip deflection cannot be stable'",
        f"C_η = (η/E) K is dissipative; at n = 8 ω_max = {omega_max:.4g} rad/s, "
        f"ζ_max(35) = {zeta_max:.3f}; explicit step {dt_e:.5g} s is the stability limit at "
        f"η = {eta_lim:.3f} (paper's model: {_paper_model_crossing(dt_e):.3f}); tip(2 s) at "
        f"η = 35: explicit {exp35.tip:.4e} m, midpoint {mid35[-1]:.4e} m; explicit diverges "
        f"at η = 35.05 (t = {runs[35.05][1].diverged_at:.3g} s), 36 "
        f"(t = {runs[36.0][1].diverged_at:.3g} s), 40 "
        f"(t = {runs[40.0][1].diverged_at:.3g} s); midpoint bounded for every η",
        "viscobeam reproduce --figure 6")


def _d_coupling(settings: StudySettings) -> Discrepancy:
    signal = VoltageSquare(VOLTAGE_AMPLITUDE, VOLTAGE_HALF_PERIOD)
    coupled = simulate(arm("motor"), signal, 5.0, PRODUCT_DT, INTEGRATOR)
    printed = paper_coupled_response(5.0, PRODUCT_DT)
    alone = motor_alone_response(5.0, PRODUCT_DT)
    k25 = int(round(VOLTAGE_HALF_PERIOD / PRODUCT_DT))
    return Discrepancy(
        "coupling-average", "Eq. 43-44: ½ (motor rate equation + beam hub row)",
        f"with T_L = 0 the printed Eq. 44 never deflects the beam (max |tip| = "
        f"{np.abs(printed['tip_deflection']).max():g} against "
        f"{1e3 * np.abs(coupled.column('tip_deflection')).max():.3f} mm coupled "
        f"consistently) and turns the hub as if its inertia were 2 J_e = "
        f"{2 * MotorParameters().effective_inertia:.4f} kg m² instead of "
        f"{arm('motor').hub_inertia:.4f}: ω(2.5 s) = {printed['omega'][k25]:.3f} rad/s "
        f"against {coupled.column('omega')[k25]:.3f} (motor alone "
        f"{alone['omega'][k25]:.3f})", "viscobeam reproduce --figure coupled")


def _d_stiffening(settings: StudySettings) -> Discrepancy:
    soft = unstable_root(5.0, 64)
    t0, tip0 = spinup_tip(10.0, settings, False)
    _, tip1 = spinup_tip(10.0, settings, True)
    return Discrepancy(
        "stiffening", "abstract: 'beam stiffening'; Eq. 15 has only −ρ w θ̇²",
        f"without the axial-force term the rotating cantilever at γ = 5 has an unstable "
        f"real root (rate {soft:.3f} √(EI/ρL⁴) at n = 64) and the Kane spin-up to 10 rad/s "
        f"reaches |tip| = {np.nanmax(np.abs(tip0)):.2g} m at {t0[-1]:g} s; with it, "
        f"max |tip| = {np.abs(tip1).max():.3f} m",
        "viscobeam validate --case rotating; viscobeam reproduce --figure spinup")


#: Measurements of ``docs/paper-notes.md`` by item, in the order of the notes.
DISCREPANCIES: dict[str, Callable[[StudySettings], Discrepancy]] = {
    "table1-step": _d_table1_step, "table1-inertia": _d_table1_inertia,
    "quadrature-weight": _d_quadrature_weight, "free-end-rows": _d_free_end_rows,
    "root-stencil": _d_root_stencil, "virtual-damper": _d_virtual_damper,
    "eta-35": _d_eta_35, "coupling-average": _d_coupling, "stiffening": _d_stiffening}
#: Items computed in well under a second from eigenproblems alone (no simulation).
CHEAP_DISCREPANCIES = ("table1-step", "table1-inertia", "quadrature-weight",
                       "free-end-rows", "root-stencil")


def discrepancy_rows(settings: StudySettings = FULL,
                     items: Sequence[str] | None = None) -> list[Discrepancy]:
    """Measure the discrepancies ``items`` (default: all of :data:`DISCREPANCIES`).

    Raises
    ------
    KeyError
        For an unknown item.
    """
    return [DISCREPANCIES[item](settings) for item in (items or DISCREPANCIES)]


def _max_frequency(segments: int) -> float:
    """Highest frequency of the torque-driven Table 1 arm, rad/s."""
    beam = arm("torque", segments=segments).beam
    size = segments + 1
    stiffness = np.zeros((size, size))
    stiffness[1:, 1:] = beam.stiffness.dense()
    lam = eigh(stiffness, beam.mass_matrix(np.zeros(segments)), eigvals_only=True)
    return float(math.sqrt(lam[-1]))


def _paper_model_crossing(dt: float) -> float:
    """Viscosity at which ``dt`` is the explicit limit of the paper's model, Pa s."""
    def limit(value: float) -> float:
        return explicit_stability_limit(arm("torque", value, "paper"))
    return float(brentq(lambda v: limit(v) - dt, 0.0, 500.0, xtol=1e-6))
