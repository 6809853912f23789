"""Validation of the model extensions: tip payload, flexible joint and friction.

Each case checks the finite differences against an independent reference (standard tables,
the exact continuum frequency equation of :mod:`~viscobeam_ros.paper.continuum`, closed forms
of the two-inertia joint and of Coulomb friction) and the power balance with everything on;
the rows join :func:`viscobeam_ros.paper.validation.validation_rows`.  docs/validation.md.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..model.parameters import ArmParameters
from ..model.statespace import linearize, modal_summary
from ..sim.signals import TorquePulse, VoltageSquare
from ..model.system import ArmSystem
from ..sim.simulator import Simulator, simulate
from . import extensions as ext
from .common import (ORDER_RESOLUTION, PRODUCT_DT, PULSE_AMPLITUDE, PULSE_WIDTH,
                     VOLTAGE_AMPLITUDE,
                     VOLTAGE_HALF_PERIOD, StudySettings, ValidationRow, arm, frequency_scale,
                     make_row)
from .continuum import two_inertia_frequency


def clamped_frequency(segments: int, stencil: str) -> float:
    """First clamped (hub held) frequency of the Table 1 beam, rad/s."""
    system = arm("torque", segments=segments, model__stencil=stencil)
    return float(system.beam.natural_frequencies_clamped()[0])


#: Tip-mass ratios M / (rho L) of the clamped-beam rows and beta_1 L of the standard tables
#: (Blevins, Formulas for natural frequency and mode shape, cantilever with a tip mass).
TIP_MASS_TABLE = {0.5: 1.4200, 1.0: 1.2479}
#: Rounding of the 4-decimal table values, relative (half a unit in the last place on 1.25).
TIP_MASS_TABLE_ROUNDING = 4e-5
#: Payload of the rotary-inertia and free-hub rows (Table 1 link: rho L = 1 kg, rho L^3 =
#: 1 kg m^2): M / (rho L) and J / (rho L^3).
ROTARY_PAYLOAD = {"payload.mass": 1.0, "payload.inertia": 0.1}
FREE_HUB_PAYLOAD = {"payload.mass": 0.5, "payload.inertia": 0.02}
#: The soft joint of the joint rows, N m/rad, with its payload.
SOFT_JOINT = {"joint.flexible": True, "joint.stiffness": 500.0, "payload.mass": 0.5,
              "payload.inertia": 0.01}
#: A joint this stiff (N m/rad) is rigid for the Table 1 arm: its mode is near 1e5 rad/s.
STIFF_JOINT = 1e9
#: Two-inertia row: a link 1000 times stiffer than Table 1's (first mode 1.2e4 rad/s) on a
#: 50 N m/rad joint with a 0.2 kg payload.
TWO_INERTIA = {"joint.flexible": True, "joint.stiffness": 50.0, "beam.youngs_modulus": 1e9,
               "payload.mass": 0.2}
#: Finest-n error bound of the continuum rows, relative, at n = 128 (measured <= 5.2e-5 for
#: modes 1-3 of every case; second order: scaled by (128 / n)^2 for other n).
CONTINUUM_TOLERANCE_128 = 1e-4
#: Friction rows: Coulomb and breakaway torque (N m), the held torque below breakaway (N m),
#: the breakaway ramp (N m per 1 ms step) and the coasting rate (rad/s).
FRICTION = {"friction.coulomb": 0.4, "friction.stiction": 0.6}
HELD_TORQUE = 0.55
BREAKAWAY_RAMP = 1e-4
COAST_RATE = 2.0
#: Everything at once, damped (power balance rows).
ALL_EXTENSIONS = {**SOFT_JOINT, "joint.damping": 0.5, "friction.coulomb": 0.05,
                  "friction.viscous": 0.01, "friction.stiction": 0.08}


def _kw(values: dict) -> dict:
    """Dotted keys as the keyword arguments of :func:`~.common.arm` (``payload__mass``)."""
    return {key.replace(".", "__"): value for key, value in values.items()}


def _continuum_tolerance(segments: int) -> float:
    return CONTINUUM_TOLERANCE_128 * (128.0 / segments) ** 2


def _fd_rows(case: str, what: str, params: ArmParameters, settings: StudySettings,
             clamped: bool, modes: Sequence[int] = (0, 1)) -> list[ValidationRow]:
    """Finite-difference frequencies at the finest ``n`` against the continuum, and the
    observed order of the first listed mode."""
    exact = ext.continuum(params, clamped)
    sizes = settings.convergence_segments[-2:]
    fd = {n: (ext.clamped_frequencies(params, n) if clamped
              else ext.state_space_frequencies(params, n)) for n in sizes}
    fine = sizes[-1]
    rows = [make_row(case, f"{what}: mode {k + 1} [rad/s]", exact[k],
                     "exact frequency equation (paper/continuum.py)", fd[fine][k],
                     _continuum_tolerance(fine), settings=f"n = {fine}", digits=7)
            for k in modes]
    order = ext.observed_order(fd, exact)[modes[0]]
    rows.append(make_row(case, f"{what}: observed order, mode {modes[0] + 1} "
                         f"(n = {sizes[0]} → {fine})", 2.0, "second-order stencil", order, 0.1,
                         relative=False, digits=3, error_resolution=ORDER_RESOLUTION))
    return rows


def case_payload(settings: StudySettings) -> list[ValidationRow]:
    rows = []
    sizes = settings.convergence_segments[-2:]
    fine = sizes[-1]
    for ratio, table in TIP_MASS_TABLE.items():
        params = ext.model(payload__mass=ratio)      # rho L = 1 kg: the mass is the ratio
        scale = frequency_scale(params)
        beta = {n: math.sqrt(ext.clamped_frequencies(params, n, 1)[0] / scale) for n in sizes}
        exact = math.sqrt(ext.continuum(params, True, 1)[0] / scale)
        label = f"clamped, tip mass m/(ρL) = {ratio:g}: β₁L"
        # table: 4 decimals (rounding 4e-5) plus the FD error of beta (half that of omega:
        # 1.4e-5 at n = 128, 5.5e-5 at n = 64)
        rows.append(make_row("payload", label, table, "standard tables (Blevins, tip mass)",
                             beta[fine],
                             TIP_MASS_TABLE_ROUNDING + 0.5 * _continuum_tolerance(fine),
                             settings=f"n = {fine}", digits=6))
        rows.append(make_row("payload", label, exact, "exact frequency equation "
                             "(paper/continuum.py)", beta[fine], 0.5 * _continuum_tolerance(fine),
                             settings=f"n = {fine}", digits=7))
        order = math.log2(abs(beta[sizes[0]] - exact) / abs(beta[fine] - exact))
        rows.append(make_row("payload", f"{label}: observed order (n = {sizes[0]} → {fine})", 2.0,
                             "second-order stencil", order, 0.1, relative=False, digits=3,
                             error_resolution=ORDER_RESOLUTION))
    rows += _fd_rows("payload", "clamped, tip mass 1 kg + rotary inertia 0.1 kg m²",
                     ext.model(**_kw(ROTARY_PAYLOAD)),
                     settings, clamped=True)
    rows += _fd_rows("payload", "free hub (Table 1), payload 0.5 kg + 0.02 kg m²",
                     ext.model(**_kw(FREE_HUB_PAYLOAD)),
                     settings, clamped=False)
    return rows


def case_joint(settings: StudySettings) -> list[ValidationRow]:
    rows = []
    # rigid limit: the motor drive (the product) with a stiff joint against today's model;
    # a joint mode omega_j shifts a mode omega by about (omega / omega_j)^2
    rigid_system = arm("motor")
    flexible = arm("motor", joint__flexible=True, joint__stiffness=STIFF_JOINT)
    rigid, stiff = ([m.frequency for m in modal_summary(linearize(system)) if m.oscillatory]
                    for system in (rigid_system, flexible))
    omega_joint = two_inertia_frequency(STIFF_JOINT, flexible.motor_inertia,
                                        flexible.hub_inertia)
    for k in range(ext.MODES):
        rows.append(make_row("joint", f"rigid limit k_j = {STIFF_JOINT:g} N m/rad: mode {k + 1} "
                             "[rad/s]", rigid[k], "rigid joint (today's model, motor drive)",
                             stiff[k], (rigid[k] / omega_joint) ** 2, settings="n = 8", digits=8))
    # two-inertia closed form with a stiff link: the link's compliance shifts it by about
    # (omega / omega_link)^2 = 4e-6
    params = ext.model(**_kw(TWO_INERTIA))
    system = ArmSystem(params, "torque")
    joint_mode = ext.state_space_frequencies(params, 8, count=1)[0]
    closed = two_inertia_frequency(params.joint.stiffness, system.motor_inertia,
                                   system.hub_inertia)
    rows.append(make_row("joint", "joint mode, stiff link (E = 1e9 Pa), k_j = 50 N m/rad [rad/s]",
                         closed, "two-inertia closed form √(k (1/J_m + 1/J_h))", joint_mode, 1e-5,
                         settings="n = 8", digits=7))
    rows += _fd_rows("joint", "soft joint 500 N m/rad, payload 0.5 kg + 0.01 kg m²",
                     ext.model(**_kw(SOFT_JOINT)),
                     settings, clamped=False, modes=(1, 0, 2))
    return rows


def _held_run(drive: str, integrator: str, steps: int) -> tuple[float, float]:
    """Largest |output rate| and |output angle change| of an arm held by stiction."""
    system = arm(drive, **_kw(FRICTION))
    lay = system.layout
    sim = Simulator(system, PRODUCT_DT, integrator)
    held = [HELD_TORQUE] if drive == "torque" else [HELD_VOLTAGE, 0.0]
    start = sim.x[lay.output_angle]
    rate = angle = 0.0
    for _ in range(steps):
        x = sim.step(held)
        rate, angle = max(rate, abs(x[lay.output_rate])), max(angle, abs(x[lay.output_angle]
                                                                         - start))
    return rate, angle


#: Voltage of the held motor-drive row, V: the stalled motor's torque N K_m V / R = 0.5 N m.
HELD_VOLTAGE = 1.0


def case_friction(settings: StudySettings) -> list[ValidationRow]:
    rows = []
    steps = int(round(10.0 / PRODUCT_DT))
    for integrator in ("midpoint", "exponential"):
        for drive in ("torque", "motor"):
            rate, angle = _held_run(drive, integrator, steps)
            load = (f"{HELD_TORQUE:g} N m" if drive == "torque"
                    else f"{HELD_VOLTAGE:g} V (0.5 N m)")
            rows.append(make_row("friction", f"held below breakaway (T_s = 0.6 N m, {load}): "
                                 f"max |θ̇| + |Δθ| over 10 s [rad/s, rad]", 0.0,
                                 "stick: no creep (exact)", rate + angle, 0.0, relative=False,
                                 settings=f"{integrator}, {drive} drive, dt = 1 ms", digits=3))
        system = arm("torque", **_kw(FRICTION))
        lay = system.layout
        sim = Simulator(system, PRODUCT_DT, integrator)
        torque = 0.0
        for k in range(steps):
            torque = HELD_TORQUE - 0.1 + BREAKAWAY_RAMP * k
            if sim.step([torque])[lay.output_rate] != 0.0:
                break
        rows.append(make_row("friction", "breakaway torque of a slow ramp [N m]",
                             FRICTION["friction.stiction"], "friction.stiction (T_s)", torque,
                             BREAKAWAY_RAMP, relative=False,
                             settings=f"{integrator}, ramp 0.1 N m/s, dt = 1 ms", digits=6))
        rows += _coasting_rows(integrator)
    return rows


def _coasting_rows(integrator: str) -> list[ValidationRow]:
    """A hub coasting at 2 rad/s against Coulomb friction: deceleration and stop time."""
    system = arm("torque", friction__coulomb=FRICTION["friction.coulomb"])
    lay, beam = system.layout, system.beam
    x0 = system.rest_state()
    x0[lay.omega] = COAST_RATE
    sim = Simulator(system, PRODUCT_DT, integrator, x0=x0)
    coulomb = FRICTION["friction.coulomb"]
    stop_exact = system.hub_inertia * COAST_RATE / coulomb
    t, rate, momentum = [], [], []
    while sim.x[lay.omega] != 0.0 and sim.time < 2.0 * stop_exact:
        x = sim.x
        w = x[lay.w]
        t.append(sim.time)
        rate.append(x[lay.omega])
        momentum.append((system.hub_inertia + w @ beam.spin.matvec(w)) * x[lay.omega]
                        + beam.coupling @ x[lay.wdot])
        sim.step([0.0])
    t, rate, momentum = np.array(t), np.array(rate), np.array(momentum)
    label = f"{integrator}, T_c = {coulomb:g} N m, θ̇₀ = {COAST_RATE:g} rad/s, dt = 1 ms"
    return [
        # the friction step excites the link (0.045 rad/s peak to peak on the hub rate):
        # its least-squares slope over the slide is biased by <= 1e-4 (measured 7.5e-5)
        make_row("friction", "coasting hub: θ̈ (least-squares slope of θ̇) [rad/s²]",
                 -coulomb / system.hub_inertia, "−T_c / J, J = I_H + I_b",
                 np.polyfit(t, rate, 1)[0],
                 5e-4, settings=label, digits=6),
        # the angular momentum falls at exactly T_c (no other torque): rounding only
        make_row("friction", "coasting hub: dH/dt of the angular momentum [N m]", -coulomb,
                 "−T_c (only friction acts)", np.polyfit(t, momentum, 1)[0], 1e-9, settings=label,
                 digits=10),
        make_row("friction", "coasting hub: stop time [s]", stop_exact, "J θ̇₀ / T_c",
                 sim.time, PRODUCT_DT / stop_exact, settings=label, digits=6),
    ]


def case_extended_energy(settings: StudySettings) -> list[ValidationRow]:
    rows = []
    undamped = {**SOFT_JOINT, "beam.viscosity": 0.0}
    for integrator in ("midpoint", "exponential"):
        system = arm("torque", **_kw(undamped))
        run = simulate(system, TorquePulse(PULSE_AMPLITUDE, PULSE_WIDTH), 5.0, PRODUCT_DT,
                       integrator)
        e = run.column("energy")
        after = run.column("t") >= PULSE_WIDTH
        rows.append(make_row("extended-energy", "energy variation after the pulse, η = 0, payload "
                             "+ soft joint, (max − min) / E", 0.0,
                             "exact invariant (no damping, no friction, no input)",
                             float(np.ptp(e[after]) / e[after][0]), 1e-6, relative=False,
                             settings=f"{integrator}, n = 8, dt = 1 ms", digits=3))
    signals = {"torque": TorquePulse(PULSE_AMPLITUDE, PULSE_WIDTH),
               "motor": VoltageSquare(VOLTAGE_AMPLITUDE, VOLTAGE_HALF_PERIOD)}
    damped = _kw(ALL_EXTENSIONS)
    for drive, signal in signals.items():
        for integrator in ("midpoint", "exponential"):
            run = simulate(arm(drive, **damped), signal, 5.0, PRODUCT_DT, integrator)
            residual = abs(run.summary()["energy_residual"]) / run.column("input_work")[-1]
            rows.append(make_row("extended-energy",
                                 "power balance |E − E₀ − W_in + D_η + D_joint + "
                                 f"D_friction| / W_in, {drive} drive", 0.0,
                                 "exact identity dE/dt = P_in − D", residual, 1e-8,
                                 relative=False, settings=f"{integrator}, everything on, 5 s",
                                 digits=3))
    return rows
