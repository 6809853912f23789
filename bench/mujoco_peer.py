"""MuJoCo peer of the flexible arm: a virtual-link chain, as an optional benchmark baseline.

The arm is a viscoelastic (Kelvin--Voigt) Euler--Bernoulli link of length ``L`` clamped at
``x = r`` to a hub that rotates freely about the vertical ``z`` axis (Table 1 of the paper,
hub-torque drive of its Section 5).  Its MuJoCo peer is the classic *virtual-link chain*
(pseudo-rigid-body model):

* a ``hub`` body with a hinge joint about ``z`` and inertia ``I_H``, driven by a ``motor``
  actuator (gear 1) whose ``ctrl`` is the hub torque in N m;
* ``n`` rigid sub-links of length ``h = L / n``, each a uniform thin rod of mass ``rho h`` and
  rotational inertia ``rho h**3 / 12`` about its centre (so the chain's mass, first and second
  moments about the hub axis equal the beam's exactly);
* hinge joints about ``z`` at the segment boundaries ``x = r + i h``, ``i = 0 .. n-1`` (the first
  at the root), each with stiffness ``k = EI / h`` and damping ``c = (eta / E) k``;
* no gravity (horizontal plane), no contacts.

``layout="midpoint"`` builds a variant at the same cost (hinges at the segment midpoints: the
rigid-finite-element / Hencky chain), which is second-order accurate where the boundary chain
is first-order; see :func:`chain_pieces`.

Sensors give the hub angle and rate and the tip position in the hub frame, whose ``y`` is the
tip deflection (lateral offset of the chain's end from the line of the undeformed link).

If ``mujoco`` is not installed the module still imports; :data:`MUJOCO_AVAILABLE` is then
``False`` and every function that needs it raises :class:`ImportError` (a benchmark should
check the flag and skip).  Run ``python mujoco_peer.py [--quick]`` for the summary table.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, fields, replace
from functools import partial
from typing import Callable, Iterator, Optional, Sequence

import numpy as np

try:
    import mujoco
    from mujoco import rollout as mj_rollout
except ImportError:  # pragma: no cover - exercised only where mujoco is missing
    mujoco = None
    mj_rollout = None

#: Whether the ``mujoco`` package could be imported.
MUJOCO_AVAILABLE = mujoco is not None

# -- the case ------------------------------------------------------------------------------
#: Number of segments (sub-links) of the chain.
DEFAULT_SEGMENTS = 8
#: Hub torque during the pulse, N m.
PULSE_TORQUE = 0.55
#: Length of the torque pulse, s.
PULSE_DURATION = 2.0
#: Simulated time of a pulse run (stability check, accuracy), s.
PULSE_RUN = 5.0
#: Times closer than this are taken as equal when sampling the pulse, s.
TIME_EPS = 1.0e-9

# -- the model -----------------------------------------------------------------------------
#: Integrators of MuJoCo tried here, MJCF spelling (``Euler`` is MuJoCo's default).
INTEGRATORS = ("Euler", "implicitfast", "implicit", "RK4", "discrete")
#: Hinge layouts of :func:`chain_pieces` (``boundary`` is the peer; ``midpoint`` a variant).
LAYOUTS = ("boundary", "midpoint")
#: Timestep of :func:`build_model` when none is given, s.
DEFAULT_TIMESTEP = 1.0e-4
#: Mass of the hub body, kg.  The hub sits on its axis and only rotates, so this mass has no
#: effect; MuJoCo merely requires moving bodies to have one.
HUB_MASS = 1.0
#: Axial (``x``) inertia of a sub-link as a fraction of its bending inertia.  It never enters
#: the planar motion; it only has to be positive for MuJoCo's inertia checks.
AXIAL_INERTIA_FRACTION = 1.0e-3
#: Radius of the sub-links' capsules (visual only, no mass, no contact), m.
LINK_VISUAL_RADIUS = 0.01
#: Half-height of the hub's cylinder (visual only), m.
HUB_VISUAL_HALF_HEIGHT = 0.02

# -- the measurements ----------------------------------------------------------------------
#: Bracket of the stable-step bisection, s.
STEP_BRACKET = (1.0e-6, 1.0e-2)
#: Relative width at which the bisection stops (on the log scale: hi / lo <= 1 + tol).
STEP_REL_TOL = 0.01
#: A run is unbounded if the rate of any joint (hub or hinge) exceeds this multiple of the
#: rigid-body hub rate.
RATE_LIMIT_FACTOR = 10.0
#: A run is unbounded if ``|tip deflection|`` exceeds this, m.
TIP_LIMIT = 0.1
#: Steps per call of :func:`mujoco.rollout.rollout` (bounds the scratch memory).
ROLLOUT_CHUNK = 20_000
#: Simulated time of one real-time-factor run, s.
RTF_DURATION = 60.0
#: Timed repeats of a real-time-factor run (the best is kept).
RTF_REPEATS = 3
#: Fast runs are repeated beyond ``repeats`` until the timed wall time adds up to this, s.
MIN_TIMED_WALL = 1.0
#: ... but at most this many times.
MAX_REPEATS = 200
#: Substeps per Python call in the ``mj_step(m, d, nstep=k)`` variant of the RTF.
RTF_SUBSTEPS = 10
#: Safety factor on the stable step for the second RTF column.
SAFETY_FACTOR = 0.5
#: Real-time-factor variants of the table: label -> (fraction of the step, substeps, method
#: of :func:`real_time_factor`).
RTF_VARIANTS = {"RTF": (1.0, 1, "python"),
                f"RTF @{SAFETY_FACTOR:g}x": (SAFETY_FACTOR, 1, "python"),
                f"RTF nstep={RTF_SUBSTEPS}": (1.0, RTF_SUBSTEPS, "python"),
                "RTF rollout": (1.0, 1, "rollout")}
#: Further steps at which ``discrete`` (stable at any step here) is measured, s: the step of
#: our simulator's real-time benchmark.
DISCRETE_EXTRA_STEPS = (1.0e-3,)
#: Above this ``omega_1 dt`` a measured first frequency is not reported (the mode is
#: under-resolved, or damped out by ``discrete`` within a few steps).
MAX_OMEGA_DT = 1.0
#: Step for the "converged in time" chain response (removes integrator error), s.
FINE_STEP = 1.0e-5
#: Band searched for the first flexible frequency, rad/s.
FREQUENCY_BAND = (50.0, 2000.0)
#: Zero padding of the FFT used for the first flexible frequency.
FFT_PADDING = 8
#: Perturbation of :func:`mujoco.mjd_transitionFD` (rad, rad/s).
FD_EPS = 1.0e-6
#: Growth per step of the linearised map above which a step counts as linearly unstable.
SPECTRAL_TOL = 1.0e-7


@dataclass(frozen=True)
class ArmParams:
    """Physical parameters of the arm (SI units; defaults: the paper's Table 1).

    Parameters
    ----------
    length : float
        Link length ``L``, m.
    rho : float
        Mass per unit length, kg/m.
    youngs_modulus : float
        Young's modulus ``E``, Pa.
    area_moment : float
        Second moment of area ``I`` of the cross-section, m^4.
    eta : float
        Kelvin--Voigt viscosity, Pa s (damping operator ``(eta / E) K``).
    hub_radius : float
        Hub radius ``r``: the link root is clamped at ``x = r`` from the hub axis, m.
    hub_inertia : float
        Hub inertia ``I_H`` about its axis, kg m^2.
    """

    length: float = 1.0
    rho: float = 1.0
    youngs_modulus: float = 1.0e6
    area_moment: float = 1.48e-3
    eta: float = 35.0
    hub_radius: float = 0.075
    hub_inertia: float = 0.0174

    @property
    def flexural_rigidity(self) -> float:
        """``EI``, N m^2."""
        return self.youngs_modulus * self.area_moment

    @property
    def damping_time(self) -> float:
        """Kelvin--Voigt retardation time ``eta / E``, s."""
        return self.eta / self.youngs_modulus

    @property
    def beam_inertia(self) -> float:
        """Inertia of the undeformed link about the hub axis, ``rho((r+L)^3 - r^3)/3``, kg m^2."""
        r, tip = self.hub_radius, self.hub_radius + self.length
        return self.rho * (tip ** 3 - r ** 3) / 3.0

    @property
    def total_inertia(self) -> float:
        """Rigid-body inertia of hub and link about the hub axis, kg m^2."""
        return self.hub_inertia + self.beam_inertia

    def hinge_stiffness(self, n: int) -> float:
        """Stiffness ``k = EI / h`` of each bending hinge of an ``n``-link chain, N m/rad."""
        return self.flexural_rigidity * n / self.length

    def hinge_damping(self, n: int) -> float:
        """Viscous coefficient ``c = (eta / E) k`` of each bending hinge, N m s/rad."""
        return self.damping_time * self.hinge_stiffness(n)


@dataclass(frozen=True)
class TorquePulse:
    """Hub torque ``u(t)``: ``torque`` for ``0 <= t < duration``, then 0.

    Parameters
    ----------
    torque : float
        Torque during the pulse, N m.
    duration : float
        Length of the pulse, s.
    """

    torque: float = PULSE_TORQUE
    duration: float = PULSE_DURATION

    def __call__(self, t: float) -> float:
        """Torque at time ``t`` (s), N m."""
        return self.torque if t < self.duration - TIME_EPS else 0.0

    def sample(self, n_steps: int, dt: float) -> np.ndarray:
        """Torques at ``t_k = k dt``, ``k = 0 .. n_steps-1``, as an ``(n_steps, 1)`` array, N m."""
        t = np.arange(n_steps) * dt
        return np.where(t < self.duration - TIME_EPS, self.torque, 0.0)[:, None]

    def rigid_rate(self, params: ArmParams) -> float:
        """Hub rate after the pulse if the arm were rigid, rad/s."""
        return self.torque * self.duration / params.total_inertia


@dataclass(frozen=True)
class Reference:
    """Our simulator's numbers for the pulse case (Table 1, ``n = 8``; SI units)."""

    theta: float = 2.5501            # hub angle at t = 2 s, rad
    theta_dot: float = 2.5501        # hub rate at t = 2 s, rad/s
    tip: float = -8.9e-5             # tip deflection at t = 2 s, m
    omega_free: float = 431.3        # first flexible frequency, hub free, converged, rad/s
    omega_free_fd8: float = 434.6    # the same, n = 8 finite differences, rad/s
    omega_clamped: float = 135.26    # first frequency with the hub clamped, rad/s


#: The reference numbers.
REFERENCE = Reference()


@dataclass
class PulseResponse:
    """Sampled response to a torque pulse: arrays over ``t_k = k dt``, ``k = 0 .. N``.

    Attributes
    ----------
    dt : float
        Timestep, s.
    time, theta, theta_dot, tip : numpy.ndarray
        Time (s), hub angle (rad), hub rate (rad/s) and tip deflection in the hub frame (m).
    """

    dt: float
    time: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    tip: np.ndarray

    def index(self, t: float) -> int:
        """Index of the sample nearest to time ``t`` (s)."""
        return int(round(t / self.dt))


# -- model ---------------------------------------------------------------------------------
def _require_mujoco() -> None:
    if not MUJOCO_AVAILABLE:
        raise ImportError("mujoco is not installed: pip install mujoco")


def make_params(**params: float) -> ArmParams:
    """:class:`ArmParams` with the Table 1 defaults overridden by ``params`` (SI units).

    Raises
    ------
    TypeError
        If a key is not a field of :class:`ArmParams`.
    """
    known = {f.name for f in fields(ArmParams)}
    unknown = set(params) - known
    if unknown:
        raise TypeError(f"unknown arm parameters {sorted(unknown)}; known: {sorted(known)}")
    return replace(ArmParams(), **params)


def _num(x: float) -> str:
    """Shortest round-tripping text of a float for MJCF."""
    return repr(float(x))


def chain_pieces(n: int, layout: str = "boundary") -> list[tuple[float, float, bool]]:
    """Rigid pieces of the chain along the link, in units of ``h = L / n``.

    Parameters
    ----------
    n : int
        Number of segments.
    layout : {"boundary", "midpoint"}
        ``"boundary"``: ``n`` pieces ``[i, i+1]``, each with a hinge at its start (the first
        at the root).  ``"midpoint"`` (rigid finite elements, Hencky chain): hinges at the
        segment midpoints ``i + 1/2``; a half piece ``[0, 1/2]`` welded to the hub, ``n - 1``
        whole pieces and a half piece ``[n - 1/2, n]`` at the tip.

    Returns
    -------
    list of (float, float, bool)
        ``(start, length, hinged)`` of each piece from the root, in units of ``h``.
    """
    if layout == "boundary":
        return [(float(i), 1.0, True) for i in range(n)]
    if layout == "midpoint":
        inner = [(i + 0.5, 1.0, True) for i in range(n - 1)]
        return [(0.0, 0.5, False)] + inner + [(n - 0.5, 0.5, True)]
    raise ValueError(f"layout must be one of {LAYOUTS}")


def build_mjcf(n: int = DEFAULT_SEGMENTS, *, integrator: str = "Euler",
               timestep: float = DEFAULT_TIMESTEP, layout: str = "boundary",
               **params: float) -> str:
    """MJCF text of the ``n``-link chain (see the module docstring for the model).

    Parameters
    ----------
    n : int
        Number of segments, ``h = L / n``; the chain has ``n`` bending hinges.
    integrator : str
        MuJoCo integrator, one of :data:`INTEGRATORS`.
    timestep : float
        ``option/timestep``, s.
    layout : {"boundary", "midpoint"}
        Where the hinges sit (:func:`chain_pieces`); ``"boundary"`` is the peer.
    **params : float
        Overrides of :class:`ArmParams` fields (SI units).

    Returns
    -------
    str
        The MJCF document.
    """
    if n < 1:
        raise ValueError("n must be at least 1")
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}")
    p = make_params(**params)
    h = p.length / n
    joint = (f'<joint name="bend{{i}}" stiffness="{_num(p.hinge_stiffness(n))}" '
             f'damping="{_num(p.hinge_damping(n))}"/>')
    pieces = chain_pieces(n, layout)
    chain, previous = "", None
    for i, (_, length, hinged) in enumerate(pieces):
        size, mass = length * h, length * h * p.rho
        bend = mass * size * size / 12.0     # uniform thin rod about its centre
        pos = p.hub_radius if previous is None else previous
        chain += (f'<body name="link{i}" pos="{_num(pos)} 0 0">'
                  + (joint.format(i=i) if hinged else "")
                  + f'<inertial pos="{_num(size / 2)} 0 0" mass="{_num(mass)}" '
                  f'diaginertia="{_num(AXIAL_INERTIA_FRACTION * bend)} {_num(bend)} '
                  f'{_num(bend)}"/><geom fromto="0 0 0 {_num(size)} 0 0"/>')
        previous = size
    ih = p.hub_inertia
    return f"""<mujoco model="viscobeam_chain_n{n}">
  <compiler angle="radian"/>
  <option timestep="{_num(timestep)}" integrator="{integrator}" gravity="0 0 0">
    <flag contact="disable"/>
  </option>
  <default>
    <joint type="hinge" axis="0 0 1"/>
    <geom type="capsule" size="{_num(LINK_VISUAL_RADIUS)}" contype="0" conaffinity="0"
          mass="0"/>
  </default>
  <worldbody>
    <body name="hub">
      <joint name="hub"/>
      <inertial pos="0 0 0" mass="{_num(HUB_MASS)}"
                diaginertia="{_num(ih / 2)} {_num(ih / 2)} {_num(ih)}"/>
      <geom type="cylinder" size="{_num(p.hub_radius)} {_num(HUB_VISUAL_HALF_HEIGHT)}"/>
      {chain}<site name="tip" pos="{_num(previous)} 0 0"/>{"</body>" * len(pieces)}
    </body>
  </worldbody>
  <actuator>
    <motor name="hub_torque" joint="hub" gear="1"/>
  </actuator>
  <sensor>
    <jointpos name="theta" joint="hub"/>
    <jointvel name="theta_dot" joint="hub"/>
    <framepos name="tip_hub" objtype="site" objname="tip" reftype="body" refname="hub"/>
  </sensor>
</mujoco>
"""


def build_model(n: int = DEFAULT_SEGMENTS, *, integrator: str = "Euler",
                timestep: float = DEFAULT_TIMESTEP, layout: str = "boundary",
                **params: float) -> "mujoco.MjModel":
    """Compiled :class:`mujoco.MjModel` of the ``n``-link chain (arguments of :func:`build_mjcf`).

    Parameters
    ----------
    n : int
        Number of rigid sub-links.
    integrator : str
        MuJoCo integrator, one of :data:`INTEGRATORS`.
    timestep : float
        Timestep, s.
    layout : {"boundary", "midpoint"}
        Where the hinges sit (:func:`chain_pieces`).
    **params : float
        Overrides of :class:`ArmParams` fields (SI units).

    Returns
    -------
    mujoco.MjModel
    """
    _require_mujoco()
    return mujoco.MjModel.from_xml_string(
        build_mjcf(n, integrator=integrator, timestep=timestep, layout=layout, **params))


def with_timestep(model: "mujoco.MjModel", dt: float) -> "mujoco.MjModel":
    """Copy of ``model`` with timestep ``dt`` (s); ``model`` itself is left as it was."""
    out = copy.copy(model)
    out.opt.timestep = dt
    return out


@dataclass(frozen=True)
class _Sensors:
    """Indices into ``sensordata`` of the hub angle, hub rate and tip deflection."""

    theta: int
    theta_dot: int
    tip: int

    @classmethod
    def of(cls, model: "mujoco.MjModel") -> "_Sensors":
        return cls(theta=int(model.sensor("theta").adr[0]),
                   theta_dot=int(model.sensor("theta_dot").adr[0]),
                   tip=int(model.sensor("tip_hub").adr[0]) + 1)  # y of the tip in the hub frame


def aligned_step(dt: float, period: float = PULSE_DURATION) -> float:
    """Largest step ``<= dt`` that divides ``period`` (s) into whole steps, s."""
    return period / math.ceil(period / dt * (1.0 - TIME_EPS))


# -- simulation ----------------------------------------------------------------------------
@contextmanager
def _quiet_warnings() -> Iterator[None]:
    """Silence MuJoCo's divergence warnings (runs meant to find the unstable steps)."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _initial_state(model: "mujoco.MjModel", data: "mujoco.MjData") -> np.ndarray:
    """Full physics state of the chain at rest, straight, at t = 0."""
    mujoco.mj_resetData(model, data)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    return state


def _rollout_chunks(model: "mujoco.MjModel", controls: np.ndarray,
                    sensordata: np.ndarray) -> Iterator[tuple[slice, np.ndarray]]:
    """Roll the chain out from rest under ``controls``, chunk by chunk, in C.

    ``controls[k]`` (N m) is applied on step ``k``; ``sensordata[k]`` receives the sensors of
    that step, i.e. of the state at ``t_k = k dt`` (MuJoCo evaluates sensors before it
    integrates).  Yields the slice of steps just done and the full physics states after
    them (``mjSTATE_FULLPHYSICS`` rows, valid until the next chunk), so that the caller may
    inspect them and stop early.
    """
    data = mujoco.MjData(model)
    state = _initial_state(model, data)
    n_steps = len(controls)
    scratch = np.empty((1, min(ROLLOUT_CHUNK, n_steps), state.size))
    with mj_rollout.Rollout(nthread=0) as runner:  # runs in this thread, on ``data``
        for start in range(0, n_steps, ROLLOUT_CHUNK):
            stop = min(start + ROLLOUT_CHUNK, n_steps)
            out = scratch[:, :stop - start]
            runner.rollout([model], [data], state[None], controls[None, start:stop],
                           nstep=stop - start, state=out,
                           sensordata=sensordata[None, start:stop], skip_checks=True)
            state = out[0, -1].copy()
            yield slice(start, stop), out[0]


def pulse_response(model: "mujoco.MjModel", dt: Optional[float] = None,
                   duration: float = PULSE_RUN,
                   pulse: TorquePulse = TorquePulse()) -> PulseResponse:
    """Response of the chain, from rest, to a hub-torque pulse.

    Parameters
    ----------
    model : mujoco.MjModel
        Model from :func:`build_model` (not modified).
    dt : float, optional
        Timestep, s; default the model's.  Use :func:`aligned_step` so that the pulse ends on
        a step.
    duration : float
        Simulated time, s.
    pulse : TorquePulse
        The hub torque.

    Returns
    -------
    PulseResponse
        Samples at ``t_k = k dt``, ``k = 0 .. round(duration / dt)``.
    """
    _require_mujoco()
    if dt is not None:
        model = with_timestep(model, dt)
    dt = model.opt.timestep
    n_samples = int(round(duration / dt)) + 1
    sens = np.empty((n_samples, model.nsensordata))
    for _ in _rollout_chunks(model, pulse.sample(n_samples, dt), sens):
        pass
    idx = _Sensors.of(model)
    return PulseResponse(dt=dt, time=np.arange(n_samples) * dt, theta=sens[:, idx.theta],
                         theta_dot=sens[:, idx.theta_dot], tip=sens[:, idx.tip])


def is_bounded(model: "mujoco.MjModel", dt: float, duration: float = PULSE_RUN,
               pulse: TorquePulse = TorquePulse(), params: Optional[ArmParams] = None) -> bool:
    """Whether a pulse run at step ``dt`` stays bounded.

    Bounded: every step finite, the rate of every joint (hub and bending hinges) below
    ``RATE_LIMIT_FACTOR`` times the rigid-body rate, and ``|tip| < TIP_LIMIT``.  MuJoCo's
    automatic reset on divergence is disabled, so a divergence cannot hide behind a reset.
    The hinge rates matter: beyond the linear limit ``implicit`` and ``RK4`` settle into a
    bounded zig-zag limit cycle of the highest chain mode (hinge rates of hundreds of rad/s)
    whose tip deflection and hub rate stay small.

    Parameters
    ----------
    model : mujoco.MjModel
        Model from :func:`build_model` (not modified).
    dt : float
        Timestep, s.
    duration : float
        Simulated time, s.
    pulse : TorquePulse
        The hub torque.
    params : ArmParams, optional
        Parameters the model was built with, for the rigid-body rate; default Table 1.

    Returns
    -------
    bool
    """
    _require_mujoco()
    model = with_timestep(model, dt)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    rate_limit = RATE_LIMIT_FACTOR * abs(pulse.rigid_rate(params or ArmParams()))
    n_steps = int(round(duration / dt))
    sens = np.empty((n_steps, model.nsensordata))
    tip = _Sensors.of(model).tip
    qvel = slice(1 + model.nq, 1 + model.nq + model.nv)  # FULLPHYSICS: time, qpos, qvel, ...
    with _quiet_warnings():
        for chunk, states in _rollout_chunks(model, pulse.sample(n_steps, dt), sens):
            ok = (np.isfinite(sens[chunk]).all() and np.isfinite(states).all()
                  and np.abs(states[:, qvel]).max() < rate_limit
                  and np.abs(sens[chunk, tip]).max() < TIP_LIMIT)
            if not ok:
                return False
    return True


def stable_step(n: int = DEFAULT_SEGMENTS, integrator: str = "Euler", *,
                bracket: Sequence[float] = STEP_BRACKET, rel_tol: float = STEP_REL_TOL,
                duration: float = PULSE_RUN, pulse: TorquePulse = TorquePulse(),
                layout: str = "boundary", **params: float) -> float:
    """Largest timestep for which a pulse run stays bounded (:func:`is_bounded`).

    Bisection on a log scale inside ``bracket``, assuming that stability is monotone in the
    step.  The lower end is taken as stable without a run (a run at 1e-6 s is slow); if the
    upper end is already stable it is returned as is: check ``result == bracket[1]``.

    Parameters
    ----------
    n : int
        Number of rigid sub-links.
    integrator : str
        MuJoCo integrator, one of :data:`INTEGRATORS`.
    bracket : (float, float)
        Smallest and largest step searched, s.
    rel_tol : float
        Stop when ``hi / lo <= 1 + rel_tol``.
    duration : float
        Simulated time of each run, s.
    pulse : TorquePulse
        The hub torque.
    layout : {"boundary", "midpoint"}
        Where the hinges sit (:func:`chain_pieces`).
    **params : float
        Overrides of :class:`ArmParams` fields (SI units).

    Returns
    -------
    float
        The largest step found bounded, s (within ``rel_tol`` of the limit, below it).
    """
    model = build_model(n, integrator=integrator, layout=layout, **params)
    arm = make_params(**params)
    lo, hi = bracket
    if is_bounded(model, hi, duration, pulse, arm):
        return hi
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        if is_bounded(model, mid, duration, pulse, arm):
            lo = mid
        else:
            hi = mid
    return lo


# -- linear analysis -----------------------------------------------------------------------
def _rest_matrices(model: "mujoco.MjModel") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass (kg m^2), stiffness (N m/rad) and damping (N m s/rad) matrices at rest."""
    _require_mujoco()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mass = np.empty((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    return mass, np.diag(model.jnt_stiffness[model.dof_jntid]), np.diag(model.dof_damping)


def chain_frequencies(model: "mujoco.MjModel", clamp_hub: bool = False) -> np.ndarray:
    """Undamped natural frequencies of the chain linearised about the straight rest pose.

    Solves ``K v = omega^2 M v`` with ``M`` from :func:`mujoco.mj_fullM` and ``K`` the diagonal
    of hinge stiffnesses; the rigid hub mode (``omega = 0``) is left out.

    Parameters
    ----------
    model : mujoco.MjModel
        Model from :func:`build_model`.
    clamp_hub : bool
        Drop the hub degree of freedom (hub held fixed).

    Returns
    -------
    numpy.ndarray
        Flexible natural frequencies, ascending, rad/s.
    """
    mass, stiff, _ = _rest_matrices(model)
    keep = slice(1, None) if clamp_hub else slice(None)
    mass, stiff = mass[keep, keep], stiff[keep, keep]
    # symmetric form: L^-1 K L^-T with M = L L^T
    chol = np.linalg.cholesky(mass)
    inv = np.linalg.inv(chol)
    omega2 = np.linalg.eigvalsh(inv @ stiff @ inv.T)      # ascending
    flexible = omega2 if clamp_hub else omega2[1:]          # drop the rigid hub mode
    return np.sqrt(np.clip(flexible, 0.0, None))


def explicit_step_limit(omega_max: float, damping_time: float) -> float:
    """Linear stability limit of MuJoCo's ``Euler`` (semi-implicit, implicit joint damping).

    For a mode ``q'' + beta omega^2 q' + omega^2 q = 0`` (Kelvin--Voigt damping, ``beta = eta /
    E``) the update ``v+ = (v - h omega^2 q) / (1 + h beta omega^2)``, ``q+ = q + h v+`` is
    stable for ``h < beta + sqrt(4 / omega^2 + beta^2)``, which decreases with ``omega``: the
    highest mode limits the step.  The same holds for ``implicitfast``/``implicit`` here, whose
    extra implicit terms (none, and the small Coriolis terms) do not touch the stiffness.

    Parameters
    ----------
    omega_max : float
        Highest natural frequency, rad/s.
    damping_time : float
        ``eta / E``, s.

    Returns
    -------
    float
        The limiting step, s.
    """
    return damping_time + math.sqrt(4.0 / omega_max ** 2 + damping_time ** 2)


def linear_growth(model: "mujoco.MjModel", dt: float) -> float:
    """Spectral radius of MuJoCo's one-step map, linearised about rest, at step ``dt`` (s).

    Uses :func:`mujoco.mjd_transitionFD` (centred), so it covers MuJoCo's own integrators; for
    ``RK4``, which that function does not support, the RK4 stability polynomial of the
    continuous-time linearisation ``[[0, I], [-M^-1 K, -M^-1 D]]``.  Above ``1 + SPECTRAL_TOL``
    the step is linearly unstable.  (The rigid hub mode contributes a double eigenvalue 1.)
    """
    _require_mujoco()
    if model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        mass, stiff, damp = _rest_matrices(model)
        minv = np.linalg.inv(mass)
        zero, eye = np.zeros_like(mass), np.eye(model.nv)
        z = dt * np.linalg.eigvals(np.block([[zero, eye], [-minv @ stiff, -minv @ damp]]))
        return float(np.abs(1.0 + z * (1.0 + z / 2.0 * (1.0 + z / 3.0 * (1.0 + z / 4.0)))).max())
    model = with_timestep(model, dt)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    size = 2 * model.nv + model.na
    jac = np.zeros((size, size))
    mujoco.mjd_transitionFD(model, data, FD_EPS, True, jac, None, None, None)
    return float(np.abs(np.linalg.eigvals(jac)).max())


def linear_step_limit(model: "mujoco.MjModel", bracket: Sequence[float] = STEP_BRACKET,
                      rel_tol: float = STEP_REL_TOL) -> float:
    """Largest step whose linearised one-step map does not grow (:func:`linear_growth`), s.

    Same bisection as :func:`stable_step`; returns ``bracket[1]`` if that is linearly stable.
    """
    lo, hi = bracket
    if linear_growth(model, hi) <= 1.0 + SPECTRAL_TOL:
        return hi
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        if linear_growth(model, mid) <= 1.0 + SPECTRAL_TOL:
            lo = mid
        else:
            hi = mid
    return lo


def dominant_frequency(signal: np.ndarray, dt: float,
                       band: Sequence[float] = FREQUENCY_BAND) -> float:
    """Frequency of the largest spectral peak of ``signal`` inside ``band``, rad/s.

    Hann window, ``FFT_PADDING``-fold zero padding and a parabola through the log magnitudes of
    the peak bin and its neighbours.

    Parameters
    ----------
    signal : numpy.ndarray
        Uniformly sampled signal.
    dt : float
        Sample spacing, s.
    band : (float, float)
        Frequencies searched, rad/s.
    """
    x = (signal - signal.mean()) * np.hanning(signal.size)
    n_fft = FFT_PADDING * signal.size
    mag = np.abs(np.fft.rfft(x, n_fft))
    omega = 2.0 * math.pi * np.fft.rfftfreq(n_fft, dt)
    inside = np.flatnonzero((omega >= band[0]) & (omega <= band[1]))
    peak = int(inside[np.argmax(mag[inside])])
    left, centre, right = np.log(mag[peak - 1:peak + 2] + np.finfo(float).tiny)
    shift = 0.5 * (left - right) / (left - 2.0 * centre + right)
    return float(omega[peak] + shift * (omega[1] - omega[0]))


def first_frequency(n: int = DEFAULT_SEGMENTS, integrator: str = "Euler",
                    dt: float = DEFAULT_TIMESTEP, pulse: TorquePulse = TorquePulse(),
                    duration: float = PULSE_RUN, layout: str = "boundary",
                    **params: float) -> float:
    """First flexible frequency, hub free, measured from a simulated undamped pulse response.

    The chain is built with ``eta = 0``; the tip deflection after the pulse (free vibration,
    the hub coasting) goes through :func:`dominant_frequency`.

    Parameters
    ----------
    n : int
        Number of rigid sub-links.
    integrator : str
        MuJoCo integrator.
    dt : float
        Timestep, s (made to divide the pulse, :func:`aligned_step`).
    pulse : TorquePulse
        The hub torque.
    duration : float
        Simulated time, s; the window is ``(pulse.duration, duration]``.
    layout : {"boundary", "midpoint"}
        Where the hinges sit (:func:`chain_pieces`).
    **params : float
        Overrides of :class:`ArmParams` fields other than ``eta``.

    Returns
    -------
    float
        rad/s.
    """
    model = build_model(n, integrator=integrator, layout=layout, **{**params, "eta": 0.0})
    resp = pulse_response(model, aligned_step(dt, pulse.duration), duration, pulse)
    after = resp.index(pulse.duration) + 1
    return dominant_frequency(resp.tip[after:], resp.dt)


# -- speed ---------------------------------------------------------------------------------
def _python_loop(model: "mujoco.MjModel", data: "mujoco.MjData", u: Callable[[float], float],
                 substeps: int, theta: np.ndarray, tip: np.ndarray) -> None:
    """The benchmark loop: per Python call set the torque, step, record angle and tip."""
    ctrl, sens = data.ctrl, data.sensordata
    idx = _Sensors.of(model)
    i_theta, i_tip = idx.theta, idx.tip
    # the plain call per step; with substeps, mj_step(m, d, nstep=substeps) per call
    step = mujoco.mj_step if substeps == 1 else partial(mujoco.mj_step, nstep=substeps)
    for k in range(theta.size):
        ctrl[0] = u(data.time)
        step(model, data)
        theta[k] = sens[i_theta]
        tip[k] = sens[i_tip]


def real_time_factor(model: "mujoco.MjModel", dt: float, duration: float = RTF_DURATION,
                     repeats: int = RTF_REPEATS, *, substeps: int = 1, method: str = "python",
                     pulse: TorquePulse = TorquePulse()) -> float:
    """Simulated seconds per wall second of a pulse run at step ``dt``, best of ``repeats``.

    Parameters
    ----------
    model : mujoco.MjModel
        Model from :func:`build_model` (not modified).
    dt : float
        Timestep, s.
    duration : float
        Simulated time per run, s.
    repeats : int
        Timed runs; the fastest is kept.  Runs whose timed wall time adds up to less than
        :data:`MIN_TIMED_WALL` are repeated further (up to :data:`MAX_REPEATS` runs), so that
        a very fast run does not hang on one preemption.
    substeps : int
        ``method="python"`` only: MuJoCo steps per Python call (``mj_step(m, d, nstep)``); the
        torque is set and the angle and tip recorded once per call.
    method : {"python", "rollout"}
        ``"python"``: the loop ``ctrl[0] = u(t); mj_step(m, d); theta[k] = ...; tip[k] = ...``
        with preallocated arrays.  ``"rollout"``: :func:`mujoco.rollout.rollout` from a
        precomputed torque sequence, recording all sensors of every step in C (the upper
        bound without per-step Python).
    pulse : TorquePulse
        The hub torque.

    Returns
    -------
    float
        Real-time factor (dimensionless).
    """
    _require_mujoco()
    if method not in ("python", "rollout"):
        raise ValueError("method must be 'python' or 'rollout'")
    model = with_timestep(model, dt)
    n_steps = int(round(duration / dt))
    best, total, runs = math.inf, 0.0, 0
    while runs < repeats or (total < MIN_TIMED_WALL and runs < MAX_REPEATS):
        if method == "python":
            data = mujoco.MjData(model)
            n_calls = n_steps // substeps
            theta, tip = np.empty(n_calls), np.empty(n_calls)
            start = time.perf_counter()
            _python_loop(model, data, pulse, substeps, theta, tip)
            wall = time.perf_counter() - start
            simulated = n_calls * substeps * dt
        else:
            controls = pulse.sample(n_steps, dt)
            sens = np.empty((n_steps, model.nsensordata))
            start = time.perf_counter()
            for _ in _rollout_chunks(model, controls, sens):
                pass
            wall = time.perf_counter() - start
            simulated = n_steps * dt
        best, total, runs = min(best, wall), total + wall, runs + 1
    return simulated / best


# -- the table -----------------------------------------------------------------------------
@dataclass
class PeerRow:
    """Measurements of one integrator and layout (SI units; RTFs dimensionless)."""

    integrator: str
    layout: str
    stable: float            # largest step bounded over a 5 s pulse run, eta as given, s
    stable_undamped: float   # the same with eta = 0, s
    linear: float            # linear-stability limit (linear_step_limit), s
    dt: float                # step of the measurements below (aligned to the pulse), s
    bounded_long: bool       # whether a RTF_DURATION pulse run at dt stays bounded
    theta: float             # theta(2 s), rad
    theta_dot: float         # theta_dot(2 s), rad/s
    tip: float               # tip deflection at 2 s, m
    omega: float             # first flexible frequency, eta = 0, rad/s
    note: str = ""           # where dt comes from, if not from this integrator's stable step
    #: real-time factors: RTF_VARIANTS label -> one value per timing round
    rtf: dict[str, list[float]] = field(default_factory=dict)


def measure(integrator: str, n: int = DEFAULT_SEGMENTS, *, layout: str = "boundary",
            dt: Optional[float] = None, duration: float = RTF_DURATION,
            repeats: int = RTF_REPEATS, pulse: TorquePulse = TorquePulse(), timed: bool = True,
            **params: float) -> PeerRow:
    """All measurements of one integrator (see :class:`PeerRow` and :func:`main`).

    Parameters
    ----------
    integrator : str
        MuJoCo integrator, one of :data:`INTEGRATORS`.
    n : int
        Number of segments.
    layout : {"boundary", "midpoint"}
        Where the hinges sit (:func:`chain_pieces`).
    dt : float, optional
        Step of the speed and accuracy measurements, s; default the stable step.  Either is
        reduced to the nearest step that divides the pulse (:func:`aligned_step`).  The
        frequency run (``eta = 0``) uses the smaller of this and the undamped stable step.
    duration : float
        Simulated time of each real-time-factor run, s.
    repeats : int
        Timed repeats per real-time factor (best kept).
    pulse : TorquePulse
        The hub torque.
    timed : bool
        Also measure the real-time factors (one round of :func:`time_row`).
    **params : float
        Overrides of :class:`ArmParams` fields (SI units).

    Returns
    -------
    PeerRow
    """
    arm = make_params(**params)
    stable = stable_step(n, integrator, pulse=pulse, layout=layout, **params)
    undamped = stable_step(n, integrator, pulse=pulse, layout=layout, **{**params, "eta": 0.0})
    model = build_model(n, integrator=integrator, layout=layout, **params)
    step = aligned_step(stable if dt is None else dt, pulse.duration)
    resp = pulse_response(model, step, pulse.duration, pulse)
    row = PeerRow(integrator=integrator, layout=layout, stable=stable,
                  stable_undamped=undamped, linear=linear_step_limit(model), dt=step,
                  bounded_long=is_bounded(model, step, duration, pulse, arm),
                  theta=float(resp.theta[-1]), theta_dot=float(resp.theta_dot[-1]),
                  tip=float(resp.tip[-1]),
                  omega=first_frequency(n, integrator, min(undamped, step), pulse,
                                        layout=layout, **params))
    if timed:
        time_row(row, n, duration, repeats, pulse, **params)
    return row


def time_row(row: PeerRow, n: int = DEFAULT_SEGMENTS, duration: float = RTF_DURATION,
             repeats: int = RTF_REPEATS, pulse: TorquePulse = TorquePulse(),
             **params: float) -> None:
    """One timing round: append each :data:`RTF_VARIANTS` real-time factor to ``row.rtf``.

    Parameters
    ----------
    row : PeerRow
        Row from :func:`measure`; its integrator, layout and ``dt`` are timed.
    n : int
        Number of segments.
    duration : float
        Simulated time of each run, s.
    repeats : int
        Timed repeats per real-time factor (best kept).
    pulse : TorquePulse
        The hub torque.
    **params : float
        Overrides of :class:`ArmParams` fields (SI units).
    """
    model = build_model(n, integrator=row.integrator, layout=row.layout, **params)
    for label, (fraction, substeps, method) in RTF_VARIANTS.items():
        step = aligned_step(fraction * row.dt, pulse.duration)
        row.rtf.setdefault(label, []).append(
            real_time_factor(model, step, duration, repeats, substeps=substeps,
                             method=method, pulse=pulse))


def _print_table(rows: Sequence[PeerRow], header: Sequence[str],
                 cells: Callable[[PeerRow], Sequence[str]]) -> None:
    """Print ``rows`` as a Markdown table."""
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(cells(row)) + " |")


def _label(row: PeerRow) -> str:
    """Integrator name, with the origin of the step if it is not its own stable step."""
    return f"{row.integrator} @ {row.note}" if row.note else row.integrator


def _rtf_cell(values: Sequence[float]) -> str:
    """Best real-time factor, and the lowest round's if there were several."""
    best = f"{max(values):.1f}"
    return best if len(values) == 1 else f"{best} (low {min(values):.0f})"


def report_layout(layout: str, integrators: Sequence[str], n: int, duration: float,
                  repeats: int, rounds: int = 1,
                  pulse: TorquePulse = TorquePulse()) -> list[PeerRow]:
    """Measure ``integrators`` for one layout and print the Markdown section; returns the rows.

    The real-time factors are timed in ``rounds`` round-robin passes over all rows (each a
    best of ``repeats``); the table shows the best pass, and the lowest if ``rounds > 1``
    (the spread shows how much other load on the machine disturbed the timing).

    ``discrete`` is also measured at the Euler stable step (if Euler is measured) and at
    :data:`DISCRETE_EXTRA_STEPS`: its own stable step is the bracket's top, far from accurate.
    """
    arm, ref = ArmParams(), REFERENCE
    model = build_model(n, layout=layout)
    free, clamped = chain_frequencies(model), chain_frequencies(model, clamp_hub=True)
    fine = pulse_response(model, FINE_STEP, pulse.duration, pulse)
    print(f"\n### Layout `{layout}`, n = {n}\n")
    print(f"Chain modes (linearised): hub free {free[0]:.2f} rad/s (highest {free[-1]:.0f}), "
          f"hub clamped {clamped[0]:.2f} rad/s.  Euler limit predicted "
          f"{explicit_step_limit(free[-1], arm.damping_time):.4g} s "
          f"(eta = 0: {explicit_step_limit(free[-1], 0.0):.4g} s).  Chain at dt = "
          f"{FINE_STEP:g} s: theta(2) = {fine.theta[-1]:.5f} rad, theta_dot(2) = "
          f"{fine.theta_dot[-1]:.5f} rad/s, tip(2) = {fine.tip[-1]:.4e} m.\n")
    rows = []
    for name in integrators:
        rows.append(measure(name, n, layout=layout, duration=duration, pulse=pulse,
                            timed=False))
    if "discrete" in integrators:
        extra = [(f"{h:g} s", h) for h in DISCRETE_EXTRA_STEPS]
        extra += [("Euler's dt", row.dt) for row in rows if row.integrator == "Euler"]
        for note, h in extra:
            rows.append(replace(measure("discrete", n, layout=layout, dt=h, duration=duration,
                                        pulse=pulse, timed=False), note=note))
    for i in range(rounds):
        for row in rows:
            time_row(row, n, duration, repeats, pulse)
        print(f"  timed {layout}, round {i + 1} of {rounds}", file=sys.stderr)
    _print_table(rows, ("integrator", "stable dt [s]", "eta=0 [s]", "linear [s]",
                        "dt used [s]", f"{duration:g} s ok", *RTF_VARIANTS),
                 lambda r: (_label(r), f"{r.stable:.4g}", f"{r.stable_undamped:.4g}",
                            f"{r.linear:.4g}", f"{r.dt:.5g}", "yes" if r.bounded_long else "NO",
                            *(_rtf_cell(r.rtf[label]) for label in RTF_VARIANTS)))
    print()
    _print_table(rows, ("integrator", "theta(2) [rad]", "theta_dot(2) [rad/s]", "tip(2) [m]",
                        "omega1 eta=0 [rad/s]"),
                 lambda r: (_label(r), f"{r.theta:.5f}", f"{r.theta_dot:.5f}",
                            f"{r.tip:.4e}", f"{r.omega:.2f}" if free[0] * r.dt <= MAX_OMEGA_DT
                            else f"n/a (omega1 dt = {free[0] * r.dt:.2g})"))
    print(f"| chain, dt = {FINE_STEP:g} s | {fine.theta[-1]:.5f} | {fine.theta_dot[-1]:.5f} | "
          f"{fine.tip[-1]:.4e} | {free[0]:.2f} (linearised) |")
    print(f"| reference | {ref.theta:.4f} | {ref.theta_dot:.4f} | {ref.tip:.2g} | "
          f"{ref.omega_free_fd8} (n=8 FD), {ref.omega_free} (converged) |")
    return rows


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Measure the integrators and layouts and print Markdown tables; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"{PULSE_RUN:g} s RTF runs, one repeat (development)")
    parser.add_argument("--integrators", nargs="+", default=list(INTEGRATORS),
                        choices=INTEGRATORS)
    parser.add_argument("--layouts", nargs="+", default=list(LAYOUTS), choices=LAYOUTS)
    parser.add_argument("-n", type=int, default=DEFAULT_SEGMENTS, help="segments")
    parser.add_argument("--rounds", type=int, default=1,
                        help="round-robin timing passes (best shown; for a loaded machine)")
    args = parser.parse_args(argv)
    if not MUJOCO_AVAILABLE:
        print("mujoco is not installed; skipping the MuJoCo peer")
        return 0
    duration, repeats = (PULSE_RUN, 1) if args.quick else (RTF_DURATION, RTF_REPEATS)
    print(f"MuJoCo {mujoco.__version__}; RTF = simulated s per wall s of a {duration:g} s pulse "
          f"run, best of {repeats} (x {args.rounds} rounds)")
    for layout in args.layouts:
        report_layout(layout, args.integrators, args.n, duration, repeats, args.rounds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
