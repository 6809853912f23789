"""The spin-up manoeuvre of Kane, Ryan & Banerjee (1987): runs, an independent reference, figure.

:func:`spinup_modal_reference` is an assumed-modes solution (a different method from the
finite differences) the runs are checked against; results: docs/validation.md.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ..io.config import render_config_yaml
from ..model.parameters import ArmParameters
from ..model.system import ArmSystem
from ..sim.integrators import IntegrationError
from ..sim.signals import SpinUpProfile
from ..sim.simulator import SimulationResult, Simulator, simulate
from ..viz.spec import Curve, FigureData, Panel
from .common import (CANTILEVER_ROOTS, FIGURE_FILES, FULL, INTEGRATOR, KANE_BEAM, SPINUP_PERIOD,
                     SPINUP_RATES, StudySettings, frequency_scale)

# -- the Kane-Ryan-Banerjee spin-up ---------------------------------------------------------


def kane_system(segments: int, stiffening: bool = True) -> ArmSystem:
    """The Kane et al. (1987) beam with prescribed hub motion (:data:`KANE_BEAM`)."""
    return ArmSystem(ArmParameters().with_values(
        {**KANE_BEAM, "beam.segments": segments, "model.geometric_stiffening": stiffening}),
        "prescribed")


def kane_config_yaml() -> str:
    """``config/kane.yaml``: the beam of :data:`KANE_BEAM` as a model config file, so that
    ``viscobeam simulate --hub-angle-profile spinup:6,15 --config config/kane.yaml`` runs the
    spin-up of Kane, Ryan & Banerjee (1987) (test/paper checks the shipped file)."""
    header = ("viscobeam_ros model parameters (SI units): the beam of Kane, Ryan & Banerjee "
              "(1987),",
              "J. Guidance 10(2):139-151 -- L = 10 m, rho = 1.2 kg/m, EI = 7e10 * 2e-7 = 14000 "
              "N m^2,",
              "clamped on the hub axis (r = 0), undamped; for the prescribed spin-up:",
              "  viscobeam simulate --hub-angle-profile spinup:6,15 --duration 20 "
              "--config config/kane.yaml",
              "Generated from viscobeam_ros/paper/common.py (KANE_BEAM):",
              "  python -c 'from viscobeam_ros.paper.spinup import kane_config_yaml; "
              "print(kane_config_yaml(), end=\"\")' > config/kane.yaml")
    return render_config_yaml(ArmParameters().with_values(KANE_BEAM), header)


def spinup_run(omega: float, settings: StudySettings = FULL, stiffening: bool = True,
               duration: float | None = None) -> SimulationResult:
    """Finite-difference spin-up run (midpoint rule); a divergent run is cut where the
    state stops being finite (the result then ends there)."""
    system = kane_system(settings.spinup_segments, stiffening)
    duration = duration or settings.spinup_duration
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            return simulate(system, SpinUpProfile(omega, SPINUP_PERIOD), duration,
                            settings.spinup_dt, INTEGRATOR)
        except IntegrationError:
            pass
    # overflowed: rerun step by step and keep what is finite
    sim = Simulator(system, settings.spinup_dt, INTEGRATOR)
    profile = SpinUpProfile(omega, SPINUP_PERIOD)
    t, tips = [0.0], [0.0]
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            while sim.time < duration - 0.5 * sim.dt:
                x = sim.step(profile.held_value(sim.time, sim.dt))
                t.append(sim.time)
                tips.append(x[system.layout.tip])
        except IntegrationError:
            pass
    raise _Truncated(np.array(t), np.array(tips))


class _Truncated(Exception):
    """A spin-up run that overflowed; carries the finite part (times, tip)."""

    def __init__(self, t: np.ndarray, tip: np.ndarray) -> None:
        super().__init__("run overflowed")
        self.t, self.tip = t, tip


def spinup_tip(omega: float, settings: StudySettings = FULL,
               stiffening: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and tip deflection (m) of a finite-difference spin-up run."""
    try:
        run = spinup_run(omega, settings, stiffening)
    except _Truncated as cut:
        return cut.t, cut.tip
    return run.column("t"), run.column("tip_deflection")


def _cantilever_modes(length: float, rho: float, count: int, x: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass-normalised clamped-free modes: beta (1/m), phi(x) and phi'(x), shape (k, x).

    The roots of ``cos(bL) cosh(bL) = -1`` are refined to machine precision from
    :data:`CANTILEVER_ROOTS` (7 digits would leave the modes 1e-7 from orthonormal).
    """
    roots = [brentq(lambda z: math.cos(z) + 1.0 / math.cosh(z), r - 1e-3, r + 1e-3,
                    xtol=1e-15) for r in CANTILEVER_ROOTS[:count]]
    beta = np.array(roots) / length
    phis, slopes = [], []
    for b in beta:
        bl = b * length
        # phi = cosh - cos - sigma (sinh - sin), sigma = (cosh + cos)/(sinh + sin), written
        # with 1 - sigma computed without cancellation (cosh bL ~ 1e7 for the 6th mode)
        one_minus = ((-math.exp(-bl) + math.sin(bl) - math.cos(bl))
                     / (math.sinh(bl) + math.sin(bl)))
        sigma = 1.0 - one_minus
        bx = b * x
        # cosh - sigma sinh = e^{-bx} (1 + sigma)/2 + e^{bx} (1 - sigma)/2
        hyper = 0.5 * (1 + sigma) * np.exp(-bx) + 0.5 * one_minus * np.exp(bx)
        dhyper = b * (-0.5 * (1 + sigma) * np.exp(-bx) + 0.5 * one_minus * np.exp(bx))
        phi = hyper - np.cos(bx) + sigma * np.sin(bx)
        dphi = dhyper + b * np.sin(bx) + sigma * b * np.cos(bx)
        norm = math.sqrt(rho * length)      # int phi^2 dx = L for this normalisation
        phis.append(phi / norm)
        slopes.append(dphi / norm)
    return beta, np.array(phis), np.array(slopes)


def spinup_modal_reference(omega: float, duration: float = 20.0, modes: int = 6,
                           stiffening: bool = True, times: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Independent reference for the spin-up: assumed modes of the continuum equations.

    The beam equation of the consistent model (docs/paper-notes.md, item 9, ``r = 0``)::

        rho w'' + EI w'''' + rho x theta'' = theta'^2 [rho w + (N(x) w')'],
        N(x) = rho (L^2 - x^2) / 2

    projected on ``modes`` mass-normalised cantilever modes (the formulation of Kane, Ryan &
    Banerjee 1987, their "ruthlessly linearised" model plus the stiffening term) gives
    ``q'' + Omega_k^2 q + b theta'' = theta'^2 (I - G) q`` with ``b_k = int rho x phi_k``
    and ``G_jk = int N phi_j' phi_k'`` (Gauss-Legendre, 96 points), integrated with DOP853
    at ``rtol = 1e-10``.  Shares no code with the finite-difference model.

    Returns
    -------
    t : ndarray
        Times, s.
    tip : ndarray
        Tip deflection, m.
    """
    beam = {k.split(".")[1]: v for k, v in KANE_BEAM.items() if k.startswith("beam.")}
    length, rho = beam["length"], beam["mass_per_length"]
    ei = beam["youngs_modulus"] * beam["second_moment"]
    nodes, weights = np.polynomial.legendre.leggauss(96)
    x = 0.5 * length * (nodes + 1.0)
    w = 0.5 * length * weights
    beta, phi, dphi = _cantilever_modes(length, rho, modes, x)
    freq2 = beta ** 4 * ei / rho
    b = (phi * (rho * x * w)).sum(axis=1)
    axial = rho * (length ** 2 - x ** 2) / 2.0
    g = (dphi * (axial * w)) @ dphi.T if stiffening else np.zeros((modes, modes))
    spin = np.eye(modes) - g
    profile = SpinUpProfile(omega, SPINUP_PERIOD)
    tip_shape = _cantilever_modes(length, rho, modes, np.array([length]))[1][:, 0]

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        q, v = y[:modes], y[modes:]
        rate = profile.rate(t)
        acc = profile(t)[0]
        return np.concatenate([v, -freq2 * q - b * acc + rate * rate * (spin @ q)])

    if times is None:
        times = np.linspace(0.0, duration, int(round(duration / 0.01)) + 1)
    y0 = np.zeros(2 * modes)
    pieces = []
    for start, stop in ((0.0, min(SPINUP_PERIOD, duration)), (SPINUP_PERIOD, duration)):
        if stop <= start:
            continue
        sel = (times >= start) & (times <= stop) if start == 0.0 else \
            (times > start) & (times <= stop)
        sol = solve_ivp(rhs, (start, stop), y0, method="DOP853", rtol=1e-10, atol=1e-12,
                        dense_output=True)
        if not sol.success:  # pragma: no cover - the linear ODE is smooth
            raise RuntimeError(f"modal reference failed: {sol.message}")
        pieces.append(sol.sol(times[sel]))
        y0 = sol.y[:, -1]
    states = np.concatenate(pieces, axis=1)
    return times, tip_shape @ states[:modes]


def growth_rate(t: np.ndarray, tip: np.ndarray, start: float, stop: float) -> float:
    """Least-squares slope of ``ln |tip|`` on ``[start, stop]``, 1/s."""
    window = (t >= start) & (t <= stop) & np.isfinite(tip) & (tip != 0)
    return float(np.polyfit(t[window], np.log(np.abs(tip[window])), 1)[0])


def kane_first_frequency() -> float:
    """First clamped frequency of the Kane beam, rad/s (3.79)."""
    p = ArmParameters().with_values(KANE_BEAM)
    return CANTILEVER_ROOTS[0] ** 2 * frequency_scale(p)


def figure_spinup(settings: StudySettings = FULL) -> FigureData:
    """Spin-up of Kane et al. (1987): tip deflection with and without stiffening."""
    interval = 0.02
    panels_b, panels_c, columns, summary = [], [], {}, {}
    t_ref = np.arange(int(round(settings.spinup_duration / interval)) + 1) * interval
    columns["t [s]"] = t_ref
    rates = [Curve(t_ref, np.array([SpinUpProfile(om, SPINUP_PERIOD).rate(tk)
                                    for tk in t_ref]), f"Ω_s = {om:g} rad/s", color=i)
             for i, om in enumerate(SPINUP_RATES)]
    omega1 = kane_first_frequency()
    for i, om in enumerate(SPINUP_RATES):
        t, tip = spinup_tip(om, settings, True)
        t0, tip0 = spinup_tip(om, settings, False)
        tr, ref = spinup_modal_reference(om, settings.spinup_duration, settings.spinup_modes,
                                         True, t_ref)
        panels_b.append(Curve(t, tip, f"Ω_s = {om:g} rad/s, finite differences", color=i))
        panels_b.append(Curve(tr[::25], ref[::25], f"Ω_s = {om:g}: assumed-modes reference",
                              color=i, line="", marker="o"))
        panels_c.append(Curve(t, np.abs(tip), f"Ω_s = {om:g}, with stiffening", color=i))
        panels_c.append(Curve(t0, np.abs(tip0), f"Ω_s = {om:g}, without stiffening",
                              color=i, line="--"))
        every = max(1, int(round(interval / settings.spinup_dt)))
        columns[f"tip_stiffened_Omega{om:g} [m]"] = _pad(tip[::every], t_ref.size)
        columns[f"tip_unstiffened_Omega{om:g} [m]"] = _pad(tip0[::every], t_ref.size)
        columns[f"tip_modal_reference_Omega{om:g} [m]"] = ref
        summary[f"Omega_s {om:g}: max |tip| with stiffening [m]"] = float(np.abs(tip).max())
        summary[f"Omega_s {om:g}: max |tip| modal reference [m]"] = float(np.abs(ref).max())
        summary[f"Omega_s {om:g}: max |tip| without stiffening [m]"] = float(
            np.nanmax(np.abs(tip0)))
        summary[f"Omega_s {om:g}: growth rate without stiffening after T [1/s]"] = \
            growth_rate(t0, tip0, SPINUP_PERIOD + 1.0, settings.spinup_duration)
    summary["first clamped frequency [rad/s]"] = omega1
    panels = (Panel("hub rate dθ/dt [rad/s]", tuple(rates),
                    vlines=((SPINUP_PERIOD, "end of spin-up T"),),
                    title="(a) prescribed hub rate", text=f"first clamped frequency "
                    f"{omega1:.2f} rad/s"),
              Panel("tip deflection w(L) [m]", tuple(panels_b),
                    vlines=((SPINUP_PERIOD, "end of spin-up T"),),
                    title="(b) tip deflection with geometric stiffening"),
              Panel("|tip deflection| [m]", tuple(panels_c), yscale="log",
                    vlines=((SPINUP_PERIOD, "end of spin-up T"),), ylim=(1e-3, None),
                    legend_loc="upper left", text="with stiffening max |tip| = " + ", ".join(
                        f"{summary[f'Omega_s {om:g}: max |tip| with stiffening [m]']:.2f}"
                        for om in SPINUP_RATES) + " m", text_loc="upper center",
                    title="(c) with (solid) and without (dashed) stiffening"))
    return FigureData("spinup", FIGURE_FILES["spinup"], "Spin-up of Kane, Ryan & Banerjee (1987): "
                      f"L = 10 m, EI = 14000 N m², T = 15 s (n = {settings.spinup_segments}, "
                      f"dt = {settings.spinup_dt:g} s)", panels, columns, summary,
                      "With the axial-force stiffening the tip stays bounded; without it "
                      "the deflection grows exponentially once the hub rate exceeds the "
                      "first clamped frequency.")


def _pad(values: np.ndarray, size: int) -> np.ndarray:
    out = np.full(size, math.nan)
    out[:min(size, values.size)] = values[:size]
    return out
