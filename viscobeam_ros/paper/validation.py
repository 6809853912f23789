"""The validation table: the consistent model against published and closed-form values.

:func:`validation_rows` gives each case's reference, source, computed value, error and
tolerance; :func:`validation_markdown` renders docs/validation.md (tolerances explained there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np
from scipy.linalg import eigh

from ..model.motor import DCMotor
from ..model.parameters import ArmParameters, MotorParameters
from ..model.statespace import linearize, modal_summary
from ..sim.signals import TorquePulse, VoltageSquare
from ..sim.simulator import simulate
from .common import (CANTILEVER_ROOTS, FREE_HUB_ROOT, FULL, HEAVY_HUB, INTEGRATOR,
                     ORDER_RESOLUTION, PRODUCT_DT, PULSE_AMPLITUDE, PULSE_WIDTH,
                     REFERENCE_ROUNDING, ROTATING_GAMMAS,
                     ROTATING_REFERENCE, SPINUP_PERIOD, SPINUP_RATES, VOLTAGE_AMPLITUDE,
                     VOLTAGE_HALF_PERIOD, StudySettings, ValidationRow, arm, frequency_scale,
                     make_row)
from .figures import square_wave_switches, motor_alone_response, motor_closed_form
from .spinup import growth_rate, kane_first_frequency, spinup_modal_reference, spinup_tip
from .validation_extensions import (case_extended_energy, case_friction, case_joint,
                                    case_payload)


def clamped_frequency(segments: int, stencil: str) -> float:
    """First clamped (hub held) frequency of the Table 1 beam, rad/s."""
    system = arm("torque", segments=segments, model__stencil=stencil)
    return float(system.beam.natural_frequencies_clamped()[0])


def free_hub_frequency(segments: int, stencil: str) -> float:
    """First flexible frequency of the Table 1 arm with the hub free, rad/s."""
    beam = arm("torque", segments=segments, model__stencil=stencil).beam
    size = segments + 1
    stiffness = np.zeros((size, size))
    stiffness[1:, 1:] = beam.stiffness.dense()
    lam = eigh(stiffness, beam.mass_matrix(np.zeros(segments)), eigvals_only=True)
    return float(math.sqrt(lam[1]))        # lam[0] = 0: the rigid rotation


#: Exact values of the frequency convergence tables, rad/s.
def exact_frequency(kind: str) -> float:
    scale = frequency_scale(ArmParameters())
    root = CANTILEVER_ROOTS[0] if kind == "clamped" else FREE_HUB_ROOT
    return root ** 2 * scale


@dataclass(frozen=True)
class ConvergenceRow:
    """One ``n`` of a frequency convergence table.

    Attributes
    ----------
    segments : int
        ``n``.
    frequency : float
        First frequency, rad/s.
    error : float
        Relative error against the exact value.
    order : float or None
        ``log2(e_{n/2} / e_n)`` against the exact value (``None`` for the first row).
    self_order : float or None
        ``log2(|f_{n/2} - f_{n/4}| / |f_n - f_{n/2}|)``: the order without the reference,
        immune to its rounding (``None`` for the first two rows).
    """

    segments: int
    frequency: float
    error: float
    order: float | None
    self_order: float | None


def convergence_table(kind: str, stencil: str,
                      segments: Sequence[int] = FULL.convergence_segments
                      ) -> list[ConvergenceRow]:
    """Convergence of the first frequency in ``n``.

    Parameters
    ----------
    kind : {"clamped", "free-hub"}
        Hub held fixed (reference beta_1 L = 1.875104) or free (lambda = 3.3484).
    stencil : {"central", "paper"}
        Root difference.
    segments : sequence of int
        ``n`` values, each twice the previous.

    Returns
    -------
    list of ConvergenceRow
    """
    fn = clamped_frequency if kind == "clamped" else free_hub_frequency
    exact = exact_frequency(kind)
    rows: list[ConvergenceRow] = []
    values: list[float] = []
    for n in segments:
        value = fn(n, stencil)
        error = (value - exact) / exact
        order = None if not rows else math.log(abs(rows[-1].error) / abs(error), 2.0)
        self_order = None
        if len(values) >= 2:
            self_order = math.log(abs(values[-1] - values[-2]) / abs(value - values[-1]),
                                  2.0)
        rows.append(ConvergenceRow(n, value, error, order, self_order))
        values.append(value)
    return rows


def _case_frequencies(kind: str, settings: StudySettings) -> list[ValidationRow]:
    rows = []
    exact = exact_frequency(kind)
    source = ("β₁L = 1.875104 (Blevins)" if kind == "clamped"
              else "λ = 3.3484, I_H/I_b = 0.042 (docs/paper-notes.md, reference numbers)")
    # tolerance of the finest row: the measured FD error plus margin; the reference digits
    # limit the free-hub case to 3e-5
    for stencil, order, tol in (("central", 2.0, 3e-4 if kind == "clamped" else 2e-4),
                                ("paper", 1.0, 2e-2)):
        table = convergence_table(kind, stencil, settings.convergence_segments)
        last = table[-1]
        rows.append(make_row(kind, f"first frequency [rad/s], {stencil} root, n = "
                             f"{last.segments}", exact, source, last.frequency, tol,
                             settings=f"n = {last.segments}"))
        # the order against the exact value, unless the reference's rounding d could move
        # it by more than 0.05 (d / e / ln 2 per term, i.e. |e| < 30 d: free hub, central
        # root); then from successive differences, which need no reference
        if abs(last.error) > 30.0 * REFERENCE_ROUNDING[kind]:
            observed, how = last.order, f"n = {table[-2].segments} → {last.segments}"
        else:
            observed = last.self_order
            how = (f"n = {table[-3].segments}, {table[-2].segments}, {last.segments}, "
                   f"from differences")
        rows.append(make_row(kind, f"observed order in n, {stencil} root ({how})", order,
                             f"{'second' if order == 2 else 'first'}-order stencil",
                             observed, 0.1, relative=False, digits=3,
                             error_resolution=ORDER_RESOLUTION))
    return rows


def rotating_frequencies(gamma: float, segments: int, stiffening: bool = True) -> list[float]:
    """In-plane frequencies / sqrt(EI / (rho L^4)) of the rotating cantilever at ``gamma``.

    Table 1 beam, ``r = 0``, ``eta = 0``, hub inertia :data:`HEAVY_HUB`, linearised about the
    steady spin (``viscobeam statespace --drive torque --omega ...``).  Oscillatory modes
    first (ascending), then real ones (an unstable real root shows up as a frequency).
    """
    system = arm("torque", 0.0, segments=segments, hub__inertia=HEAVY_HUB,
                 beam__hub_radius=0.0, model__geometric_stiffening=stiffening)
    scale = frequency_scale(system.params)
    model = linearize(system, gamma * scale)
    return [m.frequency / scale for m in modal_summary(model)]


def unstable_root(gamma: float, segments: int) -> float:
    """Growth rate / sqrt(EI / (rho L^4)) of the unstiffened rotating cantilever (r = 0)
    at spin ``gamma`` (``nan`` if it is stable)."""
    system = arm("torque", 0.0, segments=segments, hub__inertia=HEAVY_HUB,
                 beam__hub_radius=0.0, model__geometric_stiffening=False)
    scale = frequency_scale(system.params)
    modes = modal_summary(linearize(system, gamma * scale))
    growing = [m.eigenvalue.real for m in modes if not m.oscillatory and m.eigenvalue.real > 0]
    return max(growing) / scale if growing else math.nan


def rotating_command(gamma: float, segments: int = 64) -> str:
    """The ``viscobeam statespace`` command that prints the modes of one rotating case."""
    omega = gamma * frequency_scale(ArmParameters())
    return (f"viscobeam statespace --drive torque --omega {omega:.6g} --set "
            f"beam.segments={segments} --set hub.inertia={HEAVY_HUB:g} --set "
            f"beam.hub_radius=0 --set beam.viscosity=0 --output rot.json")


def _case_rotating(settings: StudySettings) -> list[ValidationRow]:
    rows = []
    for gamma in ROTATING_GAMMAS:
        f32 = rotating_frequencies(gamma, 32)
        f64 = rotating_frequencies(gamma, 64)
        for k, name in enumerate(("first", "second")):
            richardson = (4.0 * f64[k] - f32[k]) / 3.0
            rows.append(make_row("rotating", f"{name} in-plane frequency / √(EI/ρL⁴), "
                                 f"γ = {gamma:g}", ROTATING_REFERENCE[gamma][k],
                                 "Wright et al. 1982 (in-plane: ω² − γ²)", richardson, 3e-5,
                                 settings="Richardson n = 32, 64", digits=6))
    # without stiffening, gamma = 5 > 3.516: a real unstable root sqrt(gamma^2 - 3.516^2)
    gamma = 5.0
    value = (4.0 * unstable_root(gamma, 64) - unstable_root(gamma, 32)) / 3.0
    exact = math.sqrt(gamma ** 2 - (CANTILEVER_ROOTS[0] ** 2) ** 2)
    rows.append(make_row("rotating", "unstable root / √(EI/ρL⁴) without stiffening, γ = 5",
                         exact, "√(γ² − (β₁L)⁴): softening only", value, 3e-5,
                         settings="Richardson n = 32, 64"))
    return rows


def _case_spinup(settings: StudySettings) -> list[ValidationRow]:
    rows = []
    omega1 = kane_first_frequency()
    n = settings.spinup_segments
    label = f"n = {n}, dt = {settings.spinup_dt:g} s"
    fine = replace(settings, spinup_segments=2 * n)
    for om in SPINUP_RATES:
        _, tip = spinup_tip(om, settings, True)
        _, tip2 = spinup_tip(om, fine, True)
        _, ref = spinup_modal_reference(om, settings.spinup_duration, settings.spinup_modes,
                                        True)
        coarse, finer = float(np.abs(tip).max()), float(np.abs(tip2).max())
        reference = float(np.abs(ref).max())
        quantity = f"max |tip| with stiffening [m], Ω_s = {om:g} rad/s"
        # the FD peak converges as h^2 (measured +0.70 %, +0.79 %, +0.98 % at n = 16,
        # a quarter of that at n = 32): 1.2 % at n = 16, scaled by (16 / n)^2
        rows.append(make_row("spinup", quantity, reference,
                             f"assumed modes ({settings.spinup_modes}), DOP853", coarse,
                             0.012 * (16.0 / n) ** 2, settings=label, digits=5))
        rows.append(make_row("spinup", quantity + ", Richardson", reference,
                             f"assumed modes ({settings.spinup_modes}), DOP853",
                             (4.0 * finer - coarse) / 3.0, 3e-3 if settings.quick else 5e-4,
                             settings=f"Richardson n = {n}, {2 * n}", digits=5))
    for om in SPINUP_RATES:
        t0, tip0 = spinup_tip(om, settings, False)
        rate = growth_rate(t0, tip0, SPINUP_PERIOD + 1.0, settings.spinup_duration)
        exact = math.sqrt(om * om - omega1 * omega1)
        # the rate sqrt(Omega^2 - omega_1^2) amplifies the FD error of omega_1 by
        # omega_1^2 / (Omega^2 - omega_1^2): 9x at Omega = 4, 0.7x at 6, 0.17x at 10
        tol = 0.05 if om < 5 else 0.01
        rows.append(make_row("spinup", f"growth rate of |tip| without stiffening after T "
                             f"[1/s], Ω_s = {om:g}", exact, "√(Ω_s² − ω₁²), ω₁ = 3.798 rad/s",
                             rate, 3 * tol if settings.quick else tol, settings=label,
                             digits=4))
    return rows


def _case_energy(settings: StudySettings) -> list[ValidationRow]:
    system = arm("torque", 0.0, segments=settings.segments)
    run = simulate(system, TorquePulse(PULSE_AMPLITUDE, PULSE_WIDTH), 5.0, PRODUCT_DT,
                   INTEGRATOR)
    e = run.column("energy")
    after = run.column("t") >= PULSE_WIDTH
    variation = float(np.ptp(e[after]) / e[after][0])
    rigid = (PULSE_AMPLITUDE * PULSE_WIDTH) ** 2 / (2.0 * system.hub_inertia)
    return [
        make_row("energy", "energy variation after the pulse, η = 0 (max − min) / E",
                 0.0, "exact invariant (η = 0, no input)", variation, 1e-6, relative=False,
                 settings="n = 8, dt = 1 ms, t = 2-5 s", digits=3),
        make_row("energy", "energy after the pulse, η = 0 [J]", 1.40259408,
                 "independent implementation (docs/paper-notes.md, item 6)",
                 float(e[after][0]), 2e-5,
                 settings="n = 8, dt = 1 ms", digits=9),
        make_row("energy", "energy after the pulse vs rigid arm (T·t)²/(2J) [J]", rigid,
                 "rigid rotation, J = I_H + I_b", float(e[after][0]), 1e-4,
                 settings="n = 8, dt = 1 ms", digits=7),
    ]


def _case_power(settings: StudySettings) -> list[ValidationRow]:
    rows = []
    for dt in (PRODUCT_DT, 10 * PRODUCT_DT):
        run = simulate(arm("torque", 35.0, segments=settings.segments),
                       TorquePulse(PULSE_AMPLITUDE, PULSE_WIDTH), 5.0, dt, INTEGRATOR)
        residual = abs(run.summary()["energy_residual"]) / run.column("input_work")[-1]
        rows.append(make_row("power", "power balance residual |E − E₀ − W_in + D| / W_in, "
                             f"η = 35, dt = {dt:g} s", 0.0, "exact identity dE/dt = P_in − D",
                             residual, 1e-6, relative=False,
                             settings=f"n = {settings.segments}, 5 s", digits=3))
    return rows


def _case_motor(settings: StudySettings) -> list[ValidationRow]:
    params = MotorParameters()
    r = motor_alone_response(5.0, 1e-3)
    rows = []
    for name, unit in (("theta", "rad"), ("omega", "rad/s"), ("current", "A")):
        err = float(np.max(np.abs(r[name] - r[f"closed_{name}"])))
        rows.append(make_row("motor", f"max |ZOH − closed form| of {name} over 0-5 s [{unit}]",
                             0.0, "closed-form step superposition", err,
                             1e-9 * float(np.max(np.abs(r[name]))), relative=False,
                             settings="dt = 1 ms", digits=3))
    k = int(round(VOLTAGE_HALF_PERIOD / 1e-3))
    rows.append(make_row("motor", "ω at 2.5 s [rad/s]", float(r["closed_omega"][k]),
                         "closed form", float(r["omega"][k]), 1e-9, digits=9))
    rows.append(make_row("motor", "steady speed V/(N K_m) [rad/s]", VOLTAGE_AMPLITUDE /
                         params.torque_gain, "Section 6", DCMotor(params).steady_speed(
                             VOLTAGE_AMPLITUDE), 1e-12, digits=6))
    # coupled arm (flexible beam, eta = 35) against the closed form of a rigid arm
    system = arm("motor", segments=settings.segments)
    run = simulate(system, VoltageSquare(VOLTAGE_AMPLITUDE, VOLTAGE_HALF_PERIOD), 5.0,
                   PRODUCT_DT, INTEGRATOR)
    rigid = motor_closed_form(params, run.column("t"), *square_wave_switches(5.0),
                              load_inertia=system.beam.rigid_inertia)
    rows.append(make_row("motor", "coupled arm: hub rate at 2.5 s [rad/s]",
                         float(rigid["omega"][k]), "closed form, rigid arm (J = I_H + I_b)",
                         float(run.column("omega")[k]), 1e-3,
                         settings="n = 8, dt = 1 ms", digits=6))
    return rows


#: Validation case groups (``viscobeam validate --case``), in table order.
VALIDATION_CASES: dict[str, Callable[[StudySettings], list[ValidationRow]]] = {
    "clamped": lambda s: _case_frequencies("clamped", s),
    "free-hub": lambda s: _case_frequencies("free-hub", s),
    "rotating": _case_rotating,
    "spinup": _case_spinup,
    "energy": _case_energy,
    "power": _case_power,
    "motor": _case_motor,
    "payload": case_payload,
    "joint": case_joint,
    "friction": case_friction,
    "extended-energy": case_extended_energy,
}


def validation_rows(settings: StudySettings = FULL,
                    cases: Sequence[str] | None = None) -> list[ValidationRow]:
    """Rows of the validation table for ``cases`` (default: all of
    :data:`VALIDATION_CASES`).

    Raises
    ------
    KeyError
        For an unknown case name.
    """
    names = list(VALIDATION_CASES) if not cases else list(cases)
    for name in names:
        if name not in VALIDATION_CASES:
            raise KeyError(name)
    return [row for name in names for row in VALIDATION_CASES[name](settings)]


VALIDATION_HEADER = ("case", "quantity", "reference", "source", "computed", "error",
                     "tolerance", "status", "settings")


def validation_markdown(rows: Sequence[ValidationRow], settings: StudySettings = FULL,
                        convergence: bool = True) -> str:
    """The validation document: the table, the convergence tables and the commands."""
    lines = ["# Validation", "",
             "Generated by `viscobeam validate --markdown docs/validation.md`"
             + (" --quick" if settings.quick else "") + " from "
             "`viscobeam_ros/paper/validation.py`; do not edit by hand.  Every row is "
             "reproduced by "
             "the command `viscobeam validate --case <case>` (first column).  Errors are "
             "relative (rel) or absolute; each tolerance is justified under the table.  "
             "Values at the level of rounding (the rows whose reference is an exact "
             "identity, 0) differ in their digits from machine to machine; the tolerance is "
             "what holds everywhere.  Observed orders are printed to 0.01, the digits that are "
             "stable across CPUs and BLAS kernels.", "",
             "| " + " | ".join(VALIDATION_HEADER) + " |",
             "|" + "---|" * len(VALIDATION_HEADER)]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row.cells()) + " |"
              for row in rows]
    if convergence:
        for kind in ("clamped", "free-hub"):
            lines += ["", f"## Convergence in n: first {kind} frequency (Table 1 beam, "
                      f"exact {exact_frequency(kind):.2f} rad/s)", "",
                      "| n | central root [rad/s] | error | order | order (differences) | "
                      "paper root [rad/s] | error | order | order (differences) |",
                      "|---|---|---|---|---|---|---|---|---|"]
            tables = [convergence_table(kind, s, settings.convergence_segments)
                      for s in ("central", "paper")]
            for a, b in zip(*tables):
                cells = [str(a.segments)]
                for r in (a, b):
                    cells += [f"{r.frequency:.4f}", f"{100 * r.error:+.4f} %",
                              "" if r.order is None else f"{r.order:.3f}",
                              "" if r.self_order is None else f"{r.self_order:.3f}"]
                lines.append("| " + " | ".join(cells) + " |")
            lines += ["", "order = log₂(e_{n/2}/e_n) against the exact value; order "
                      "(differences) = log₂(|f_{n/2} − f_{n/4}| / |f_n − f_{n/2}|), free of "
                      f"the reference's rounding ({REFERENCE_ROUNDING[kind]:.0e} relative)."]
    lines += ["", "## Rotating cases with `viscobeam statespace`", "",
              "Each rotating row is the Richardson extrapolation (4 f₆₄ − f₃₂)/3 of the modes "
              "printed by, for n = 64 (and the same with n = 32):", ""]
    lines += [f"- γ = {g:g}: `{rotating_command(g)}`" for g in ROTATING_GAMMAS]
    lines += ["", "(add `--set model.geometric_stiffening=false` for the unstiffened row).",
              "", TOLERANCE_NOTES]
    return "\n".join(lines) + "\n"


TOLERANCE_NOTES = """## Why these tolerances

- **clamped / free-hub, central root**: the second-order finite-difference error at the finest
  n (measured −0.021 % at n = 64 and −0.0052 % at n = 128 for the clamped beam, +0.015 % and
  +0.0056 % for the free hub) plus margin; the free-hub reference λ = 3.3484 has 5 digits
  (3e-5 relative in ω).  The observed order must be within 0.1 of the stencil's order; it is
  taken against the exact value unless the reference's rounding could move it by more than
  0.05 (free hub, central root), then from successive differences, which need no reference.
- **paper root**: first order, −1.5 % at n = 64 and −0.78 % at n = 128: 2 % is the error
  that the convergence table shows, not an accuracy claim.
- **rotating**: raw FD frequencies converge from below as h² (−0.02 … −0.13 % at n = 64);
  the Richardson extrapolation removes the h² term and lands within 1.2e-5 of references
  rounded to 1.4e-5 relative: 3e-5.  The unstiffened root √(γ² − (β₁L)⁴) is exact for
  softening proportional to the mass matrix.
- **spinup, stiffened peaks**: compared with an independent assumed-modes solution of the same
  continuum equations (6 cantilever modes; 4 modes move the peak by 1.5e-4).  The FD peak
  converges as h²: +0.70 … +0.98 % at n = 16 (tolerance 1.2 %, scaled by (16/n)² for other
  n), a quarter of that at n = 32; Richardson of n and 2n leaves 1e-5 (tolerance 5e-4; 3e-3
  with the quick settings' 4 modes and 5 ms step).
- **spinup, growth rates**: √(Ω_s² − ω₁²) amplifies the FD error of ω₁ by ω₁²/(Ω_s² − ω₁²):
  9× at Ω_s = 4 (5 %), below 1× at 6 and 10 (1 %); the fit also sees the decaying transient.
- **energy / power**: the midpoint rule conserves the quadratic energy exactly and its energy
  ledger balances exactly for the linear part; what is left is the iteration tolerance on the
  rotational forces and rounding: 1e-6.  The energy after the pulse depends on the phase of
  the undamped vibration when the pulse ends (1 ms, 0.5 ms and 0.1 ms steps give −9.0e-6,
  −1.4e-5 and +6.4e-6 relative to the notes' 1.40259408 J): 2e-5.
- **motor**: the ZOH matrix exponential is exact for a piecewise-constant voltage switching on
  the grid; 1e-9 of the peak is rounding.  The coupled arm differs from the rigid-arm closed
  form only by the flexible modes (431 rad/s against a 1.8 s mechanical time constant): 1e-3.
- **payload, joint (continuum rows)**: the reference is the exact frequency equation of the
  continuous arm (`viscobeam_ros/paper/continuum.py`: a 4 × 4 or 5 × 5 determinant in βL,
  roots to 1e-14; it reproduces β₁L = 1.875104, λ = 3.3484 and the tabulated tip-mass roots),
  independent of the finite differences.  These converge at second order from n = 16 on
  (measured orders 1.99–2.01); the largest error of modes 1–3 at n = 128 is 5.2e-5: 1e-4 at
  n = 128, scaled by (128/n)².  β₁L carries half the relative error of ω; against the
  4-decimal tables their rounding (4e-5) is added.
- **joint, rigid limit**: a joint mode ω_j = √(k (1/J_m + 1/J_h)) shifts a link mode ω by
  about (ω/ω_j)² (the tolerance of each row); measured 2e-6 – 5e-6.
- **joint, two-inertia**: the link (E = 1e9 Pa, first mode 1.2e4 rad/s) is compliant by
  (ω/ω_link)² = 4e-6 relative to a rigid one: 1e-5.
- **friction, held**: stiction holds exactly (the held step sets the output's rate and angle,
  docs/model.md, "Friction"): tolerance 0.  **Breakaway**: the ramp rises 1e-4 N m per step,
  so the first sliding step is within one increment above T_s.  **Coasting**: the angular
  momentum falls at exactly T_c (rounding: 1e-9); the hub rate carries the link's vibration,
  excited by the friction torque (0.045 rad/s peak to peak), which biases its least-squares
  slope by less than 1e-4 (5e-4); the stop is found at the end of its step (dt / t*).
- **extended-energy**: with η = 0, no joint damper, no friction and no input both
  integrators conserve the energy of the extended arm like the base model's (measured 2e-12,
  2e-11; the base model's bound 1e-6).  With everything on, the ledger books the input work,
  the Kelvin–Voigt, armature, joint-damper and viscous-friction dissipation exactly for the
  linear part and the Coulomb work of each step exactly (T_f Δφ): measured 1e-13 – 1.4e-10
  (the exponential integrator's e^{hA} carries ε‖hA‖₁ = 5e-11 per step): 1e-8.
"""
