"""State-space form of the arm: the paper's quasi-linear ``A(X), B(X)``, the Jacobian
linearisation, zero-order-hold discretisation and the modal summary.

:func:`quasi_linear` is Eq. 40-44 corrected (docs/paper-notes.md, item 8); :func:`linearize`
gives the Jacobian about rest or a steady spin (:func:`equilibrium`) as a
:class:`StateSpaceModel` in deviation variables; :func:`discretize` and
:func:`modal_summary` follow.  Definitions: docs/model.md, "State space"; files:
:mod:`viscobeam_ros.io.modelfiles`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from .arrays import ComplexArray, FloatArray
from .motor import zoh_discretise
from .system import ArmSystem

__all__ = ["OUTPUTS", "StateSpaceModel", "Mode", "second_order_matrices",
           "quasi_linear", "output_matrices", "equilibrium", "linearize", "discretize",
           "modal_summary", "rigid_body_modes", "modal_analysis"]

#: Output names accepted by :func:`output_matrices` ("current" only for the motor drive).
OUTPUTS = ("theta", "tip_deflection", "omega", "current")
#: Default outputs: hub angle and tip deflection (Eq. 45).
DEFAULT_OUTPUTS = ("theta", "tip_deflection")
#: A column of ``A - s I`` (``s = 0`` continuous, ``s = 1`` discrete) whose entries are all
#: below this multiple of ``eps * max|A - s I|`` is zero to working precision: it carries an
#: exact eigenvalue ``s`` (a rigid-body mode), see :func:`rigid_body_modes`.
RIGID_COLUMN_TOLERANCE = 16.0


# -- the model container -------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class StateSpaceModel:
    """Linear time-invariant model ``x' = A x + B u``, ``y = C x + D u`` (or its ZOH form).

    ``x``, ``u`` are deviations from the operating point ``x_eq``, ``u_eq``; the outputs are
    ``y = C x + D u`` in the same deviation sense (``y_eq = C x_eq + D u_eq``).

    Attributes
    ----------
    A : ndarray, shape (n, n)
        State matrix, 1/s (continuous) or dimensionless (discrete).
    B : ndarray, shape (n, m)
        Input matrix.
    C : ndarray, shape (p, n)
        Output matrix.
    D : ndarray, shape (p, m)
        Feedthrough matrix.
    state_names, input_names, output_names : tuple of str
        Names of the ``n`` states, ``m`` inputs and ``p`` outputs (they fix ``n, m, p``).
    x_eq : ndarray, shape (n,)
        State of the operating point (SI units of each state).
    u_eq : ndarray, shape (m,)
        Input of the operating point (V and N m, or N m).
    dt : float or None
        ``None`` for a continuous model, else the zero-order-hold sample time in s.

    Raises
    ------
    ValueError
        If a shape does not match the name counts, e.g.
        ``"B: expected (19, 2) but found (19, 3)"``, or ``dt`` is not ``None`` or positive.

    Notes
    -----
    The arrays are copied and made read-only, so a model cannot change after it is built.
    Models compare by identity (``eq=False``); compare the arrays to compare contents.
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    x_eq: FloatArray
    u_eq: FloatArray
    dt: float | None = None

    def __post_init__(self) -> None:
        for name in ("state_names", "input_names", "output_names"):
            value = getattr(self, name)
            if isinstance(value, str):
                raise ValueError(f"{name}: expected a sequence of names, got the string "
                                 f"{value!r}")
            object.__setattr__(self, name, tuple(str(v) for v in value))
        n, m, p = len(self.state_names), len(self.input_names), len(self.output_names)
        expected = {"A": (n, n), "B": (n, m), "C": (p, n), "D": (p, m),
                    "x_eq": (n,), "u_eq": (m,)}
        for name, shape in expected.items():
            array = np.array(getattr(self, name), dtype=float)
            if array.shape != shape:
                raise ValueError(f"{name}: expected {shape} but found {array.shape}")
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        if self.dt is not None:
            dt = self.dt
            if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) \
                    or not math.isfinite(dt) or dt <= 0.0:
                raise ValueError(f"dt: expected None (continuous) or a positive finite "
                                 f"sample time in s, got {dt!r}")
            object.__setattr__(self, "dt", float(dt))

    @property
    def n_states(self) -> int:
        """Number of states ``n``."""
        return len(self.state_names)

    @property
    def n_inputs(self) -> int:
        """Number of inputs ``m``."""
        return len(self.input_names)

    @property
    def n_outputs(self) -> int:
        """Number of outputs ``p``."""
        return len(self.output_names)

    @property
    def is_discrete(self) -> bool:
        """``True`` for a zero-order-hold discrete model (``dt`` set)."""
        return self.dt is not None


# -- second-order and quasi-linear forms ---------------------------------------------------
def _split_state(system: ArmSystem, x: FloatArray) -> tuple[FloatArray, float, FloatArray]:
    x = np.asarray(x, dtype=float)
    size = system.layout.size
    if x.shape != (size,):
        raise ValueError(f"x: expected ({size},) but found {x.shape}")
    lay = system.layout
    return x[lay.w], float(x[lay.omega]), x[lay.wdot]


def second_order_matrices(system: ArmSystem,
                          x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Matrices ``M(q)``, ``C(q, q')``, ``K`` of Eq. 39 at state ``x``.

    ``M q'' + C q' + K q = e_0 T_act + e_theta T_dist`` holds exactly for the equations of
    :class:`~viscobeam_ros.model.system.ArmSystem` without Coulomb friction (``e_0``: the
    gearbox output, ``q[0]``; see the module docstring).  The viscous friction is in ``C``;
    the Coulomb friction and stiction are not linear and are left out.

    Parameters
    ----------
    system : ArmSystem
        The arm (either drive).
    x : ndarray, shape (system.layout.size,)
        State (SI units).

    Returns
    -------
    M : ndarray, shape (c, c)
        Mass matrix, SPD (kg m^2 on the hub row, kg m coupling, kg on the beam; the motor
        side ``N^2 J_m`` first with a flexible joint), ``c = layout.coordinates``.
    C : ndarray, shape (c, c)
        Coriolis/centrifugal terms ``[[0, 2 theta' (S w)^T], [-theta' S w, 0]]`` plus the
        Kelvin-Voigt damping ``(eta/E) K_b`` on the beam block, the viscous friction ``c_v``
        on ``q[0]`` and the joint damper ``c_j`` between ``phi`` and ``theta``.
    K : ndarray, shape (c, c)
        Bending stiffness ``K_b`` (N/m) bordered by a zero hub row and column, plus the
        joint spring ``k_j`` between ``phi`` and ``theta``.
    """
    w, omega, _ = _split_state(system, x)
    beam = system.beam
    hub = system.layout.hub
    size = system.layout.coordinates
    mass = system.mass_matrix(w)
    kb = beam.stiffness.dense()
    sw = beam.spin.matvec(w)
    damping = np.zeros((size, size))
    damping[hub, hub + 1:] = 2.0 * omega * sw
    damping[hub + 1:, hub] = -omega * sw
    damping[hub + 1:, hub + 1:] = beam.damping_factor * kb
    stiffness = np.zeros((size, size))
    stiffness[hub + 1:, hub + 1:] = kb
    _add_joint_and_friction(system, damping, stiffness)
    return mass, damping, stiffness


def _add_joint_and_friction(system: ArmSystem, damping: FloatArray,
                            stiffness: FloatArray) -> None:
    """Add the joint spring and damper (between ``q[0] = phi`` and ``q[1] = theta``) and the
    viscous friction on ``q[0]`` to the second-order matrices, in place."""
    if system.flexible:
        coupling = np.array([[1.0, -1.0], [-1.0, 1.0]])
        stiffness[:2, :2] += system.joint_stiffness * coupling
        damping[:2, :2] += system.joint_damping * coupling
    damping[0, 0] += system.viscous_friction


def _assemble(system: ArmSystem, mass: FloatArray, damping: FloatArray,
              stiffness: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``A, B`` of ``q' = v``, ``M v' = e_0 T_act + e_theta T_dist - C v - K q`` plus the
    armature (its back-emf from the gearbox-output rate ``v[0]``)."""
    lay = system.layout
    size = mass.shape[0]
    # the actuator acts on q[0] (the hub if the joint is rigid), the disturbance on the hub
    forcing = np.zeros((size, 2 if system.flexible else 1))
    forcing[0, 0] = 1.0
    forcing[lay.hub, -1] = 1.0
    width = forcing.shape[1]
    factor = cho_factor(mass)
    solved = cho_solve(factor, np.hstack([forcing, damping, stiffness]))
    minv_act, minv_hub = solved[:, 0], solved[:, width - 1]
    minv_c, minv_k = solved[:, width:width + size], solved[:, width + size:]
    a = np.zeros((lay.size, lay.size))
    b = np.zeros((lay.size, system.n_inputs))
    a[lay.q, lay.v] = np.eye(size)
    a[lay.v, lay.q] = -minv_k
    a[lay.v, lay.v] = -minv_c
    if lay.has_current:
        motor = system.params.motor
        gain = motor.torque_gain
        a[0, 0] = -motor.resistance / motor.inductance
        a[0, lay.output_rate] = -gain / motor.inductance
        a[lay.v, 0] = gain * minv_act
        b[0, 0] = 1.0 / motor.inductance
        b[lay.v, 1] = minv_hub
    else:
        b[lay.v, 0] = minv_act
    return a, b


def quasi_linear(system: ArmSystem, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The paper's quasi-linear form ``A(X), B(X)`` (Eq. 40-44, corrected as in
    docs/paper-notes.md, item 8).

    ``system.f(t, X, U) == A(X) @ X + B(X) @ U`` for every state ``X`` and input ``U``, up to
    rounding.  The rows are::

        i'  = (V - R i - N K_m v_0) / L'                       (motor drive only)
        q'  = v
        v'  = M(q)^-1 (e_0 N K_m i + e_theta T_dist - C(q, v) v - K q)

    (``e_0 T`` for the torque drive; ``v_0`` the gearbox-output rate, ``theta'`` with a
    rigid joint), with ``M, C, K`` of :func:`second_order_matrices`.  The centrifugal force is
    carried by ``C`` as in the paper, so ``A(X)`` is not the Jacobian of ``f`` at a spinning
    state (use :func:`linearize`); at rest it is.  Coulomb friction and stiction are not in
    this form (with them ``f`` is not ``A(X) X + B(X) U``).

    Parameters
    ----------
    system : ArmSystem
        The arm (either drive).
    x : ndarray, shape (2n+3,) or (2n+2,)
        State ``X`` (SI units) at which ``A`` and ``B`` are evaluated.

    Returns
    -------
    A : ndarray, shape (2n+3, 2n+3) or (2n+2, 2n+2)
        State matrix, 1/s and mixed units.
    B : ndarray, shape (2n+3, 2) or (2n+2, 1)
        Input matrix for ``U = [V, T_dist]`` (motor) or ``U = [T]`` (torque).
    """
    return _assemble(system, *second_order_matrices(system, x))


# -- outputs, operating point, linearisation ------------------------------------------------
def output_matrices(system: ArmSystem,
                    outputs: Iterable[str] = DEFAULT_OUTPUTS) -> tuple[FloatArray, FloatArray]:
    """Output matrices ``C, D`` of Eq. 45 for the named outputs.

    Parameters
    ----------
    system : ArmSystem
        The arm.
    outputs : sequence of str
        Names from :data:`OUTPUTS`: ``"theta"`` (hub angle, rad), ``"tip_deflection"``
        (``w_n``, m), ``"omega"`` (hub rate, rad/s), ``"current"`` (armature current, A,
        motor drive only).  A single string is one output.

    Returns
    -------
    C : ndarray, shape (p, size)
        One unit row per output.
    D : ndarray, shape (p, m)
        Zero (no feedthrough).

    Raises
    ------
    ValueError
        For an unknown, unavailable or repeated name, or no outputs at all.
    """
    outputs = _check_outputs(system, outputs)
    lay = system.layout
    index = {"theta": lay.theta, "tip_deflection": lay.tip, "omega": lay.omega,
             "current": lay.current}
    c = np.zeros((len(outputs), lay.size))
    for row, name in enumerate(outputs):
        c[row, index[name]] = 1.0
    return c, np.zeros((len(outputs), system.n_inputs))


def _check_outputs(system: ArmSystem, outputs: Iterable[str]) -> tuple[str, ...]:
    outputs = (outputs,) if isinstance(outputs, str) else tuple(outputs)
    allowed = OUTPUTS if system.layout.has_current else OUTPUTS[:-1]
    if not outputs:
        raise ValueError(f"outputs: name at least one of {', '.join(allowed)}")
    for name in outputs:
        if name not in allowed:
            why = (" (the torque drive has no armature current)"
                   if name == "current" else "")
            raise ValueError(f"outputs: unknown output {name!r}{why}; allowed: "
                             f"{', '.join(allowed)}")
    if len(set(outputs)) != len(outputs):
        raise ValueError(f"outputs: repeated names in {outputs}")
    return outputs


def equilibrium(system: ArmSystem, omega: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """Operating point: rest (``omega = 0``) or steady spin ``theta' = omega`` with ``w = 0``.

    An undeformed beam spinning at constant rate is an exact equilibrium of the deflection
    (``f`` is zero except ``theta' = omega``, and ``phi' = omega`` with an untwisted flexible
    joint).  Without friction the motor drive needs the back-emf voltage ``V = N K_m omega``
    and no current (``i = 0``, no torque) and the torque drive no torque; friction at the
    gearbox output needs the torque ``T_f = c_v omega + T_c sign(omega)`` (0 at rest), i.e.
    the current ``T_f / (N K_m)`` and ``V = N K_m omega + R T_f / (N K_m)``.

    Parameters
    ----------
    system : ArmSystem
        The arm.
    omega : float
        Hub rate, rad/s.

    Returns
    -------
    x_eq : ndarray, shape (size,)
        State with ``theta = 0`` (the dynamics do not depend on ``theta``) and
        ``theta_dot = omega``.
    u_eq : ndarray, shape (m,)
        ``[N K_m omega, 0]`` (V, N m) for the motor drive, ``[0]`` (N m) for the torque drive
        (plus what overcomes the friction).
    """
    omega = float(omega)
    if not math.isfinite(omega):
        raise ValueError(f"omega must be a finite hub rate in rad/s, got {omega!r}")
    lay = system.layout
    x_eq = system.rest_state()
    x_eq[lay.omega] = omega
    x_eq[lay.output_rate] = omega
    u_eq = np.zeros(system.n_inputs)
    friction = -system.sliding_friction(omega)
    if lay.has_current:
        motor = system.params.motor
        current = friction / motor.torque_gain
        if current:
            x_eq[0] = current
        u_eq[0] = motor.torque_gain * omega + motor.resistance * current
    elif system.drive == "torque":
        u_eq[0] = friction
    return x_eq, u_eq


def linearize(system: ArmSystem, omega: float = 0.0,
              outputs: Iterable[str] = DEFAULT_OUTPUTS) -> StateSpaceModel:
    """Continuous linear model about :func:`equilibrium` ``(system, omega)``, analytically.

    At ``w = 0, w' = 0, theta' = Omega`` the quadratic terms ``w^T S w`` (in ``M``) and
    ``2 theta' w^T S w'`` (hub row) have zero derivative, the centrifugal force
    ``theta'^2 S w`` linearises to ``Omega^2 S w`` (its ``theta'`` derivative ``2 Omega S w``
    vanishes), and the residual ``e_theta T_ext - C v - K q`` is zero so the derivative of
    ``M(q)^-1`` does not contribute.  Hence::

        M_0 [theta''; w''] = [T_ext; (Omega^2 S - K_b) w - (eta/E) K_b w']

    with ``M_0 = M(0)``, plus the (linear) armature equation for the motor drive, and the
    motor side, joint spring and damper of a flexible joint.  Friction: its viscous part
    ``c_v`` is linear and kept; the Coulomb torque is constant while sliding (zero
    derivative) and set-valued at rest, and is left out (docs/model.md, "Friction").

    Parameters
    ----------
    system : ArmSystem
        The arm.
    omega : float
        Hub rate of the operating point, rad/s.
    outputs : sequence of str
        Output names, see :func:`output_matrices`.

    Returns
    -------
    StateSpaceModel
        ``A = df/dx``, ``B = df/du`` at ``(x_eq, u_eq)``, continuous (``dt = None``); states,
        inputs and outputs are deviations from the operating point.

    Raises
    ------
    ValueError
        If ``omega`` is not finite, or the model about it is not finite in float64 (e.g.
        ``omega^2`` overflows): never a model with ``inf`` or ``nan`` entries.
    """
    x_eq, u_eq = equilibrium(system, omega)
    beam = system.beam
    size = system.layout.coordinates
    hub = system.layout.hub
    with np.errstate(all="ignore"):  # an overflow is reported below, as one error
        mass = system.mass_matrix(np.zeros(beam.n))
        kb = beam.stiffness.dense()
        stiffness = np.zeros((size, size))
        stiffness[hub + 1:, hub + 1:] = kb - x_eq[system.layout.omega] ** 2 * beam.spin.dense()
        damping = np.zeros((size, size))
        damping[hub + 1:, hub + 1:] = beam.damping_factor * kb
        _add_joint_and_friction(system, damping, stiffness)
        finite = all(np.all(np.isfinite(m)) for m in (mass, stiffness, damping, u_eq))
        if finite:
            a, b = _assemble(system, mass, damping, stiffness)
            finite = bool(np.all(np.isfinite(a)) and np.all(np.isfinite(b)))
    if not finite:
        raise ValueError(f"the linear model about theta_dot = {float(omega):g} rad/s is not "
                         f"finite in float64 (omega^2 or the parameters overflow); choose a "
                         f"smaller |omega|")
    c, d = output_matrices(system, outputs)
    return StateSpaceModel(A=a, B=b, C=c, D=d, state_names=tuple(system.layout.names()),
                           input_names=system.input_names,
                           output_names=_check_outputs(system, outputs),
                           x_eq=x_eq, u_eq=u_eq)


def discretize(model: StateSpaceModel, dt: float) -> StateSpaceModel:
    """Zero-order-hold discretisation ``x[k+1] = A_d x[k] + B_d u[k]``.

    Exact for inputs held constant over each sample (one matrix exponential,
    :func:`viscobeam_ros.model.motor.zoh_discretise`).  ``C``, ``D``, the names and the operating
    point are unchanged.

    Parameters
    ----------
    model : StateSpaceModel
        Continuous model (``dt is None``).
    dt : float
        Sample time, s.

    Returns
    -------
    StateSpaceModel
        Discrete model with ``dt`` set.

    Raises
    ------
    ValueError
        If ``model`` is already discrete, ``dt`` is not a positive finite number, or the
        matrices over ``dt`` are not finite in float64 (``exp(A dt)`` or the held input's
        integral overflows): never a model with ``inf`` or ``nan`` entries.
    """
    if model.is_discrete:
        raise ValueError(f"model is already discrete (dt = {model.dt:g} s)")
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) \
            or not math.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be a positive finite sample time in s, got {dt!r}")
    with np.errstate(all="ignore"):  # an overflow is reported below, as one error
        ad, bd = zoh_discretise(np.asarray(model.A), np.asarray(model.B), float(dt))
    if not (np.all(np.isfinite(ad)) and np.all(np.isfinite(bd))):
        raise ValueError(f"the zero-order hold over dt = {float(dt):g} s is not finite in "
                         f"float64 (exp(A dt) or the held input's integral overflows); "
                         f"choose a shorter sample time")
    return dataclasses.replace(model, A=ad, B=bd, dt=float(dt))


# -- modes ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Mode:
    """One mode (eigenvalue) of a linear model.

    Attributes
    ----------
    eigenvalue : complex
        Continuous-time eigenvalue ``lambda``, 1/s (for a discrete model
        ``log(z) / dt``, valid below the Nyquist frequency ``pi / dt``).
    frequency : float
        Undamped natural frequency ``|lambda|``, rad/s.
    frequency_hz : float
        ``|lambda| / (2 pi)``, Hz.
    damping_ratio : float
        ``-Re(lambda) / |lambda|``: in (0, 1) for a damped oscillation, 0 undamped, 1 for a
        decaying real mode, negative for an unstable one.
    """

    eigenvalue: complex
    frequency: float
    frequency_hz: float
    damping_ratio: float

    @property
    def oscillatory(self) -> bool:
        """``True`` for a complex (oscillating) mode, ``False`` for a real one."""
        return self.eigenvalue.imag != 0.0


def _deflate(model: StateSpaceModel) -> tuple[int, ComplexArray]:
    """Split off the exact rigid-body eigenvalues; return their count and the rest (1/s).

    A state whose column of ``A - s I`` is zero (``s = 0`` continuous, ``s = 1`` discrete)
    carries the eigenvalue ``s`` exactly: permuted first, the matrix is block triangular
    ``[[s, r^T], [0, A']]``, so ``eig(A) = {s} U eig(A')``.  Repeated until no column is
    zero this removes the defective double zero of a free hub (``theta``, ``theta'``)
    without the ``sqrt(eps)`` splitting an eigenvalue solver would give it.
    """
    shift = 1.0 if model.is_discrete else 0.0
    shifted = _twist_coordinates(model) - shift * np.eye(model.n_states)
    tol = RIGID_COLUMN_TOLERANCE * np.finfo(float).eps * max(1.0, float(np.max(
        np.abs(shifted), initial=0.0)))
    keep = list(range(model.n_states))
    removed = True
    while removed and keep:
        removed = False
        sub = shifted[np.ix_(keep, keep)]
        for position, column in enumerate(sub.T):
            if np.all(np.abs(column) <= tol):
                del keep[position]
                removed = True
                break
    rigid = model.n_states - len(keep)
    eig: ComplexArray = np.linalg.eigvals(shifted[np.ix_(keep, keep)]).astype(complex) if keep \
        else np.zeros(0, dtype=complex)
    if model.dt is not None:  # discrete
        # lambda = log(z) / dt with z = 1 + eig, accurate for z near 1 (slow modes);
        # z = 0 (impossible for a ZOH model) would be an infinitely fast decay
        with np.errstate(divide="ignore"):
            log_z: ComplexArray = np.log1p(eig)
            eig = log_z / model.dt
    exact_zero = eig == 0.0
    return rigid + int(np.count_nonzero(exact_zero)), eig[~exact_zero]


def _twist_coordinates(model: StateSpaceModel) -> FloatArray:
    """``A`` with a flexible joint's motor-side angle and rate replaced by the twist
    ``phi - theta`` and its rate (a similarity transform with entries 0 and +-1).

    A free arm turns as a whole with ``phi = theta``: in the twist coordinates that rigid
    rotation is the ``theta`` column alone, which :func:`_deflate` then splits off exactly
    (the spring's ``+-k`` entries cancel to zero); in ``[phi, theta]`` no column is zero.
    """
    a = np.array(model.A, dtype=float)
    names = model.state_names
    pairs = [(names.index(motor), names.index(hub))
             for motor, hub in (("motor_angle", "theta"), ("motor_angle_dot", "theta_dot"))
             if motor in names and hub in names]
    for motor, hub in pairs:
        # x' = T x with T = I - e_motor e_hub^T: A' = T A T^-1, T^-1 = I + e_motor e_hub^T
        a[:, hub] += a[:, motor]
        a[motor, :] -= a[hub, :]
    return a


def modal_analysis(model: StateSpaceModel) -> tuple[int, list[Mode]]:
    """:func:`rigid_body_modes` and :func:`modal_summary` of ``model`` from one eigenvalue
    computation (the cost of each alone: ``O(n^3)``, minutes for thousands of states).

    Parameters
    ----------
    model : StateSpaceModel
        Continuous or discrete model.

    Returns
    -------
    rigid : int
        Number of rigid-body (zero) eigenvalues, see :func:`rigid_body_modes`.
    modes : list of Mode
        The other modes, see :func:`modal_summary`.
    """
    rigid, eig = _deflate(model)
    return rigid, _modes(eig)


def rigid_body_modes(model: StateSpaceModel) -> int:
    """Number of zero eigenvalues (``z = 1`` for a discrete model) skipped by
    :func:`modal_summary`: rigid-body modes such as a free hub angle.

    Parameters
    ----------
    model : StateSpaceModel
        Continuous or discrete model.

    Returns
    -------
    int
        For :func:`linearize` models: 2 for the torque drive (hub angle and rate, at rest
        or spinning), 1 for the motor drive (the back-emf damps the hub rate).
    """
    return _deflate(model)[0]


def modal_summary(model: StateSpaceModel) -> list[Mode]:
    """Modes of ``model``: oscillatory ones by frequency, then real ones by ``|lambda|``.

    Each complex-conjugate pair is reported once (``Im lambda > 0``).  Rigid-body (zero)
    eigenvalues are skipped; :func:`rigid_body_modes` counts them.  A discrete model's
    eigenvalues ``z`` are mapped to ``lambda = log(z) / dt``.

    Parameters
    ----------
    model : StateSpaceModel
        Continuous or discrete model.

    Returns
    -------
    list of Mode
        ``frequency`` ``|lambda|`` in rad/s, ``damping_ratio`` ``-Re(lambda) / |lambda|``.
    """
    return _modes(_deflate(model)[1])


def _modes(eig: np.ndarray) -> list[Mode]:
    """The :class:`Mode` list of :func:`modal_summary` from the eigenvalues (1/s) left after
    the rigid-body ones."""
    oscillatory = sorted((lam for lam in eig if lam.imag > 0.0), key=abs)
    real = sorted((lam for lam in eig if lam.imag == 0.0), key=abs)
    modes = []
    for lam in oscillatory + real:
        lam = complex(lam)
        magnitude = abs(lam)
        modes.append(Mode(eigenvalue=lam, frequency=magnitude,
                          frequency_hz=magnitude / (2.0 * math.pi),
                          damping_ratio=-lam.real / magnitude if math.isfinite(magnitude)
                          else 1.0))
    return modes
