"""Shared pieces of the paper studies: reference numbers, resolution settings, the Table 1 arm.

Sources of the reference numbers: their comments and docs/validation.md; the model variants
(consistent, the paper's as printed): docs/paper-notes.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.parameters import ArmParameters
from ..model.system import ArmSystem
from ..sim.signals import TorquePulse
from ..sim.simulator import SimulationResult, simulate

# -- reference numbers (public results; sources in the docstrings of the cases) -------------
#: Cantilever roots beta_k L of cos(bL) cosh(bL) = -1 (Blevins, Formulas for natural
#: frequency and mode shape, Table 8-1).
CANTILEVER_ROOTS = (1.875104, 4.694091, 7.854757, 10.995541, 14.137168, 17.278760)
#: First flexible root lambda of the free-hub (hub inertia ratio I_H / I_b = 0.042) beam of
#: Table 1, omega = lambda^2 sqrt(EI / (rho L^4)) (docs/paper-notes.md, reference numbers).
FREE_HUB_ROOT = 3.3484
#: Relative rounding of the exact first frequencies: beta_1 L to 7 digits, lambda to 5.
REFERENCE_ROUNDING = {"clamped": 5e-7, "free-hub": 3e-5}
#: Nondimensional spin gamma = Omega sqrt(rho L^4 / EI) of the rotating-cantilever cases.
ROTATING_GAMMAS = (0.0, 1.0, 5.0, 10.0)
#: In-plane frequencies / sqrt(EI / (rho L^4)) of the rotating cantilever (r = 0): first and
#: second mode at each gamma of :data:`ROTATING_GAMMAS`.  Flapwise values of Wright, Smith,
#: Thresher & Wang (1982, J. Appl. Mech. 49:197) converted by omega_in^2 = omega_flap^2 -
#: gamma^2 (docs/paper-notes.md, reference numbers).
ROTATING_REFERENCE = {0.0: (3.5160, 22.0345), 1.0: (3.5432, 22.1585),
                      5.0: (4.0739, 24.9500), 10.0: (5.0490, 32.1197)}
#: Relative rounding of the 4-decimal references (half a unit in the last place on 3.5).
ROTATING_REFERENCE_ROUNDING = 1.4e-5
#: Pulse of Section 5 / Fig. 3: amplitude N m, width s.
PULSE_AMPLITUDE, PULSE_WIDTH = 0.55, 2.0
#: Time of the tip deflection plotted against eta in Fig. 6, s.
FIG6_TIME = 2.0
#: Voltage square wave of Section 6 / Fig. 7: +-5 V, switching at 2.5 s.
VOLTAGE_AMPLITUDE, VOLTAGE_HALF_PERIOD = 5.0, 2.5
#: Spin-up of Kane, Ryan & Banerjee (1987): period T (s) and final rates Omega_s (rad/s).
SPINUP_PERIOD = 15.0
SPINUP_RATES = (4.0, 6.0, 10.0)
#: The beam of Kane et al. (1987): L = 10 m, rho = 1.2 kg/m, EI = 7e10 * 2e-7 = 14000 N m^2,
#: clamped on the axis (r = 0), undamped.  The hub inertia plays no role with a prescribed
#: hub motion; it only has to make the mass matrix definite (lumped masses overestimate
#: int rho x^2 dx by O(h), so 3.1 kg m^2 is needed at n = 8).
KANE_BEAM = {"beam.length": 10.0, "beam.mass_per_length": 1.2,
             "beam.youngs_modulus": 7.0e10, "beam.second_moment": 2.0e-7,
             "beam.hub_radius": 0.0, "beam.viscosity": 0.0, "hub.inertia": 100.0}
#: A hub this heavy (kg m^2) makes the hub rate effectively prescribed in the rotating-
#: cantilever eigenproblem (frequency shift ~ I_b / I_H ~ 3e-7).
HEAVY_HUB = 1.0e6
#: An explicit run has diverged once |tip| exceeds this multiple of the midpoint run's peak.
DIVERGENCE_FACTOR = 10.0

#: The consistent default model (central root difference, geometric stiffening).
CONSISTENT_MODEL: dict = {}
#: The paper's model as printed where it is runnable: backward root difference (Eq. 18),
#: no axial-force stiffening (Eq. 15).
PAPER_MODEL = {"model.stencil": "paper", "model.geometric_stiffening": False}
#: Labels of the two model variants in the figures.
MODEL_LABELS = {"consistent": "consistent model (default)",
                "paper": "paper's model (stencil paper, no stiffening)"}
MODELS = {"consistent": CONSISTENT_MODEL, "paper": PAPER_MODEL}


# -- settings ------------------------------------------------------------------------------
@dataclass(frozen=True)
class StudySettings:
    """Resolution of every study.

    Attributes
    ----------
    segments : int
        ``n`` of the Table 1 arm in the figures (the paper's ``n = 8``).
    dt : float
        Step of the pulse, damping and coupled runs with the default integrator, s.
    duration : float
        Length of the pulse and voltage runs (Fig. 4, 5, 7, coupled), s.
    fig5_etas : tuple of float
        Viscosities overlaid in Fig. 5, Pa s.
    sweep_etas : tuple of float
        Viscosities of the Fig. 6 sweep, Pa s.
    csv_interval : float
        Row interval of the time-history CSV files, s (a multiple of ``dt``).
    spinup_segments, spinup_dt, spinup_duration : int, float, float
        Spin-up runs: ``n``, step (s) and length (s).
    spinup_modes : int
        Cantilever modes of the assumed-modes reference of the spin-up.
    convergence_segments : tuple of int
        ``n`` of the frequency convergence tables.
    quick : bool
        ``True`` for the coarse test settings (:data:`QUICK`).
    """

    segments: int = 8
    dt: float = 1e-4
    duration: float = 5.0
    fig5_etas: tuple[float, ...] = (5.0, 35.0, 100.0)
    sweep_etas: tuple[float, ...] = (0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 33.0, 34.0,
                                     35.0, 35.5, 36.0, 37.0, 40.0, 45.0, 50.0, 60.0, 80.0,
                                     100.0, 150.0, 200.0)
    csv_interval: float = 2e-3
    spinup_segments: int = 16
    spinup_dt: float = 1e-3
    spinup_duration: float = 20.0
    spinup_modes: int = 6
    convergence_segments: tuple[int, ...] = (8, 16, 32, 64, 128)
    quick: bool = False


#: Settings of the published figures and tables (``docs/figures``, ``docs/validation.md``).
FULL = StudySettings()
#: Coarse settings for tests and ``--quick``: the same studies in a few seconds.
QUICK = StudySettings(dt=1e-3, duration=3.0, sweep_etas=(0.0, 10.0, 35.0, 40.0, 100.0),
                      csv_interval=5e-3, spinup_segments=8, spinup_dt=5e-3, spinup_modes=4,
                      convergence_segments=(8, 16, 32, 64), quick=True)

#: File stem (PNG and CSV) of each figure by ``--figure`` key.
FIGURE_FILES = {"3": "fig3_pulse", "4": "fig4_elastic", "5": "fig5_viscoelastic",
                "6": "fig6_damping", "7": "fig7_motor", "coupled": "coupled_motor_beam",
                "spinup": "spinup_kane", "extensions": "extensions_frequencies"}

#: Default step of the product (the CLI and the ROS node), s.
PRODUCT_DT = 1e-3
#: Integrator of every run that is not the paper's explicit scheme: the A-stable,
#: energy-consistent implicit midpoint rule (named, not left to ``simulate``'s default, so
#: that the published numbers do not move when the default does).
INTEGRATOR = "midpoint"


def settings_for(quick: bool) -> StudySettings:
    """:data:`QUICK` if ``quick`` else :data:`FULL`."""
    return QUICK if quick else FULL


# -- model construction --------------------------------------------------------------------
def arm(drive: str = "torque", eta: float | None = None, model: str = "consistent",
        segments: int = 8, **values) -> ArmSystem:
    """The Table 1 arm (defaults) with a model variant and overrides.

    Parameters
    ----------
    drive : {"torque", "motor", "prescribed"}
        Actuator.
    eta : float, optional
        Kelvin-Voigt viscosity, Pa s (default: Table 1's 35).
    model : {"consistent", "paper"}
        :data:`CONSISTENT_MODEL` or :data:`PAPER_MODEL`.
    segments : int
        ``n``.
    **values
        Further dotted parameter overrides, with ``__`` for ``.`` (``beam__length=2``).
    """
    overrides = {**MODELS[model], "beam.segments": segments}
    if eta is not None:
        overrides["beam.viscosity"] = eta
    overrides.update({k.replace("__", "."): v for k, v in values.items()})
    return ArmSystem(ArmParameters().with_values(overrides), drive)


def frequency_scale(params: ArmParameters) -> float:
    """sqrt(EI / (rho L^4)), rad/s."""
    beam = params.beam
    return math.sqrt(beam.flexural_rigidity / (beam.mass_per_length * beam.length ** 4))


def csv_rows(result: SimulationResult, interval: float) -> slice:
    every = max(1, int(round(interval / result.dt)))
    return slice(None, None, every)


def pulse_run(system: ArmSystem, settings: StudySettings,
              duration: float | None = None) -> SimulationResult:
    return simulate(system, TorquePulse(PULSE_AMPLITUDE, PULSE_WIDTH),
                    duration or settings.duration, settings.dt, INTEGRATOR)


def oscillation_amplitude(t: np.ndarray, y: np.ndarray, start: float, stop: float) -> float:
    """Half the peak-to-peak of ``y`` on ``[start, stop]``."""
    window = (t >= start) & (t <= stop)
    return 0.5 * float(np.ptp(y[window])) if np.any(window) else math.nan


# -- a validation row -----------------------------------------------------------------------
#: Absolute resolution of an observed order of convergence, printed to it.  The order is log2
#: of a ratio of finite-difference errors of 1e-5..1e-3 relative, so the eigenvalues' rounding
#: (up to ~1e-7 relative at n = 128: condition ~n^4, non-symmetric for the free hub's state
#: space) moves it between CPUs and BLAS kernels: seen 1.40e-3 against 1.35e-3 (clamped) and
#: 2.01 against 2.00 (free hub with payload).  Its acceptance band is 0.1.
ORDER_RESOLUTION = 1e-2


@dataclass(frozen=True)
class ValidationRow:
    """One row of the validation table.

    Attributes
    ----------
    case : str
        Case group (``viscobeam validate --case <case>``).
    quantity : str
        What is compared, with its unit.
    reference : float
        Reference value.
    source : str
        Where the reference comes from.
    computed : float
        This package's value.
    error : float
        ``computed - reference`` (absolute if ``relative`` is False, else relative).
    tolerance : float
        Largest acceptable ``|error|`` (justified in ``docs/validation.md``).
    relative : bool
        Whether ``error`` and ``tolerance`` are relative.
    settings : str
        Resolution of the computation (``n``, ``dt``, ...).
    digits : int
        Significant digits when printing the values.
    error_resolution : float or None
        For an ill-conditioned quantity (an observed order from nearly equal errors), the
        absolute resolution its rounding allows; the value and the error are printed in
        fixed point to it (``None``: ``digits`` and three significant digits).
    """

    case: str
    quantity: str
    reference: float
    source: str
    computed: float
    error: float
    tolerance: float
    relative: bool = True
    settings: str = ""
    digits: int = 6
    error_resolution: float | None = None

    @property
    def passed(self) -> bool:
        return bool(abs(self.error) <= self.tolerance)

    @property
    def command(self) -> str:
        return f"viscobeam validate --case {self.case}"

    def cells(self) -> tuple[str, ...]:
        """Formatted cells: case, quantity, reference, source, computed, error, tolerance,
        status, settings."""
        kind = " rel" if self.relative else ""
        if self.error_resolution is None:
            computed, error = f"{self.computed:.{self.digits}g}", f"{self.error:+.2e}"
        else:
            decimals = max(0, -math.floor(math.log10(self.error_resolution)))
            computed, error = f"{self.computed:.{decimals}f}", f"{self.error:+.{decimals}f}"
        return (self.case, self.quantity, f"{self.reference:.{self.digits}g}", self.source,
                computed, f"{error}{kind}",
                f"{self.tolerance:.1e}{kind}", "ok" if self.passed else "FAIL",
                self.settings)


def make_row(case: str, quantity: str, reference: float, source: str, computed: float,
             tolerance: float, relative: bool = True, **kw) -> ValidationRow:
    if relative:
        error = (computed - reference) / abs(reference) if reference else computed
    else:
        error = computed - reference
    return ValidationRow(case, quantity, float(reference), source, float(computed),
                         float(error), tolerance, relative, **kw)
