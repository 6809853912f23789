"""The compiled stepping core: the exponential and midpoint steps and the recorded loop.

numba (``@njit(cache=True)``) compiles the same step as the numpy reference of
:mod:`~viscobeam_ros.sim.integrators` -- the linear step map iterated on the rotational
force, the friction modes, the energy flows -- from a *step program*: an integer array of
sizes, flags and offsets and a float array of scalars and matrices, built once per stepper
(``sim/compiled.py: step_program``).  :func:`advance` is one step (the node's tick),
:func:`run` a recorded run of many, :func:`run_batch` many independent arms.  Layout and
measurements: docs/model.md, "Compiled core", and docs/benchmarks.md.  Their small dense
and banded linear algebra: sim/kernel_algebra.py.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernel_algebra import _at, _cholesky_solve, _dot, _inner, _mat_vec, _quadratic, _symv

from .program import (C_ITERATIONS, C_STEPS, C_UNCONVERGED, DIVERGED, FLOW_DISSIPATED,
                      FLOW_FRICTION, FLOW_JOINT, FLOW_WORK, F_BETA, F_BREAKAWAY, F_COULOMB, F_DET,
                      F_DT, F_ETA, F_GAIN, F_GI, F_GV, F_H, F_HUB_J, F_INDUCTANCE, F_JOINT_C,
                      F_JOINT_K, F_KAPPA, F_MOBILITY, F_MOTOR_J, F_RESISTANCE, F_SCHUR, F_SM_DEN,
                      F_S_HUB, F_S_MOTOR, F_TIP_J, F_TOL, F_TORQUE_GAIN, F_VISCOUS, I_CHOL_BW,
                      I_CURRENT, I_DRIVE, I_EXTENDED, I_FLEXIBLE, I_HUB, I_MAXIT, I_MOTOR_ANGLE,
                      I_MOTOR_RATE, I_N, I_NF, I_NU, I_NX, I_OMEGA, I_OUT_ANGLE, I_OUT_RATE,
                      I_SCRATCH, I_SIZE, I_SPIN_BW, I_STIFF_BW, I_SUBSTEPS, I_THETA, I_TIP, I_W,
                      I_WDOT, MOTOR, NON_FINITE, OK, O_CHARGE, O_CHARGE_HELD, O_CHOL, O_COUPLING,
                      O_DINVC, O_FORMS, O_FORMS_HELD, O_FRICTION, O_H, O_HH, O_L, O_LH, O_MASS,
                      O_NODES, O_RF, O_RZ, O_SLOPE, O_SPIN, O_STIFF, O_ZB, PRESCRIBED, STICK, STOP,
                      UNDECIDED)
# The rest of the layout, for the kernels' callers (sim/compiled.py, sim/block.py, tests).
from .program import (  # noqa: F401
    BANDED, I_FLOWS, I_FRICTION, I_KIND, I_NFORMS, I_SET_VALUED, N_FLOWS, N_INTS,
    N_RESULT_COLUMNS, N_SCALARS, TABULATED, TORQUE, program_flags, scratch_layout,
    scratch_size)


@njit(cache=True, inline="always")
def _scratch(ints):
    """:func:`scratch_layout` as stored in the program."""
    s = I_SCRATCH
    return (ints[s], ints[s + 1], ints[s + 2], ints[s + 3], ints[s + 4], ints[s + 5],
            ints[s + 6], ints[s + 7], ints[s + 8])


# -- the model's quantities (the same formulas as model/system.py) -------------------------
@_inner
def _mass_matvec(ints, fl, v, vo, out, oo):
    n, mass = ints[I_N], ints[O_MASS]
    tip = fl[F_TIP_J]
    if tip == 0.0:
        for i in range(n):
            out[_at(oo + i)] = fl[_at(mass + i)] * v[_at(vo + i)]
        return
    slope = ints[O_SLOPE]
    c = tip * _dot(fl, slope, v, vo, n)
    for i in range(n):
        out[_at(oo + i)] = fl[_at(mass + i)] * v[_at(vo + i)] + c * fl[_at(slope + i)]


@_inner
def _mass_solve(ints, fl, r, ro, out, oo):
    n, mass = ints[I_N], ints[O_MASS]
    for i in range(n):
        out[_at(oo + i)] = r[_at(ro + i)] / fl[_at(mass + i)]
    tip = fl[F_TIP_J]
    if tip != 0.0:
        c = tip * _dot(fl, ints[O_SLOPE], out, oo, n) / fl[F_SM_DEN]
        d_inv_c = ints[O_DINVC]
        for i in range(n):
            out[_at(oo + i)] = out[_at(oo + i)] - c * fl[_at(d_inv_c + i)]


@njit(cache=True, inline="always")
def _spin(ints, fl, v, vo, out, oo):
    _symv(fl, ints[O_SPIN], ints[I_SPIN_BW], ints[I_N], v, vo, out, oo)


@njit(cache=True, inline="always")
def _stiff(ints, fl, v, vo, out, oo):
    _symv(fl, ints[O_STIFF], ints[I_STIFF_BW], ints[I_N], v, vo, out, oo)


@_inner
def energy(ints, fl, x, xo, buf, wo):
    """Stored energy of the state at ``x[xo:]`` (``ArmSystem.energy``), J; ``buf[wo:]``:
    n floats of scratch."""
    n = ints[I_N]
    w, wd = xo + ints[I_W], xo + ints[I_WDOT]
    om = x[_at(xo + ints[I_OMEGA])]
    _spin(ints, fl, x, w, buf, wo)
    j = fl[F_HUB_J] + _dot(x, w, buf, wo, n)
    _mass_matvec(ints, fl, x, wd, buf, wo)
    kinetic = 0.5 * j * om * om + om * _dot(fl, ints[O_COUPLING], x, wd, n) \
        + 0.5 * _dot(x, wd, buf, wo, n)
    _stiff(ints, fl, x, w, buf, wo)
    bending = 0.5 * _dot(x, w, buf, wo, n)
    magnetic = 0.5 * fl[F_INDUCTANCE] * x[_at(xo)] ** 2 if ints[I_CURRENT] else 0.0
    total = kinetic + bending + magnetic
    if ints[I_FLEXIBLE]:
        twist = x[_at(xo + ints[I_MOTOR_ANGLE])] - x[_at(xo + ints[I_THETA])]
        total += 0.5 * (fl[F_MOTOR_J] * x[_at(xo + ints[I_MOTOR_RATE])] ** 2
                        + fl[F_JOINT_K] * twist * twist)
    return total


@_inner
def _sliding_friction(fl, rate):
    if rate == 0.0:
        return 0.0
    return -math.copysign(fl[F_COULOMB], rate) - fl[F_VISCOUS] * rate


@_inner
def hub_torque(ints, fl, x, xo, u, uo, buf, wo, pr):
    """Torque the drive applies to the hub (``ArmSystem.hub_torque``), N m, at the state
    ``x[xo:]`` and input ``u[uo:]``; ``buf[wo:]``: 3n floats of scratch; ``pr``: the
    prescribed-drive switch of :func:`program_flags`."""
    if pr is None:
        if ints[I_FLEXIBLE]:
            twist = x[_at(xo + ints[I_MOTOR_ANGLE])] - x[_at(xo + ints[I_THETA])]
            slip = x[_at(xo + ints[I_MOTOR_RATE])] - x[_at(xo + ints[I_OMEGA])]
            return fl[F_JOINT_K] * twist + fl[F_JOINT_C] * slip
        if ints[I_DRIVE] == MOTOR:
            return fl[F_TORQUE_GAIN] * x[_at(xo)]
        return u[_at(uo)]
    n = ints[I_N]
    w, wd = xo + ints[I_W], xo + ints[I_WDOT]
    om = x[_at(xo + ints[I_OMEGA])]
    sw, tau, acc = wo, wo + n, wo + 2 * n
    _spin(ints, fl, x, w, buf, sw)
    eta = fl[F_ETA]
    for i in range(n):
        buf[_at(acc + i)] = x[_at(w + i)] + eta * x[_at(wd + i)]
    _stiff(ints, fl, buf, acc, buf, tau)
    for i in range(n):
        buf[_at(tau + i)] = om * om * buf[_at(sw + i)] - buf[_at(tau + i)]
    _mass_solve(ints, fl, buf, tau, buf, acc)
    theta_dd = u[_at(uo)]
    nodes = ints[O_NODES]
    for i in range(n):
        buf[_at(acc + i)] = buf[_at(acc + i)] - fl[_at(nodes + i)] * theta_dd
    torque = ((fl[F_HUB_J] + _dot(x, w, buf, sw, n)) * theta_dd
              + _dot(fl, ints[O_COUPLING], buf, acc, n) + 2.0 * om * _dot(x, wd, buf, sw, n))
    return torque - _sliding_friction(fl, om)


@_inner
def _viscoelastic(ints, fl, x, xo, buf, wo):
    n = ints[I_N]
    wd = xo + ints[I_WDOT]
    _stiff(ints, fl, x, wd, buf, wo)
    return fl[F_ETA] * _dot(x, wd, buf, wo, n)


@_inner
def _book(ints, mem, fo, dissipated, joint, friction, coulomb_torque, x, xo, x_new):
    """``_book_extended``: the Coulomb torque held over the step works on the output."""
    out = ints[I_OUT_ANGLE]
    coulomb = 0.0
    if coulomb_torque != 0.0:
        coulomb = -coulomb_torque * (x_new[_at(out)] - x[_at(xo + out)])
    mem[_at(fo + FLOW_DISSIPATED)] += dissipated + coulomb
    mem[_at(fo + FLOW_JOINT)] += joint
    mem[_at(fo + FLOW_FRICTION)] += friction + coulomb


@_inner
def _midpoint_flows(ints, fl, mem, fo, buf, zo, x_new, friction, wo, pr):
    """``_midpoint_flows``: power and dissipation at the average state, times ``h``."""
    h = fl[F_H]
    nx = ints[I_NX]
    mid, rest = wo, wo + nx
    for i in range(nx):
        buf[_at(mid + i)] = 0.5 * (buf[_at(zo + i)] + x_new[i])
    drive = ints[I_DRIVE]
    om = buf[_at(mid + ints[I_OMEGA])]
    u = zo + nx
    if pr is not None:
        power = hub_torque(ints, fl, buf, mid, buf, u, buf, rest, pr) * om
    elif drive == MOTOR:
        power = buf[u] * buf[_at(mid)] + buf[_at(u + 1)] * om
    else:
        power = buf[u] * buf[_at(mid + ints[I_OUT_RATE])]
    mem[_at(fo + FLOW_WORK)] += h * power
    resistive = fl[F_RESISTANCE] * buf[_at(mid)] ** 2 if ints[I_CURRENT] else 0.0
    if not ints[I_EXTENDED]:
        mem[_at(fo + FLOW_DISSIPATED)] += h * (_viscoelastic(ints, fl, buf, mid, buf, rest)
                                               + resistive)
        return
    joint = 0.0
    if ints[I_FLEXIBLE]:
        joint = fl[F_JOINT_C] * (buf[_at(mid + ints[I_MOTOR_RATE])] - om) ** 2
    rate = buf[_at(mid + ints[I_OUT_RATE])]
    part = fl[F_VISCOUS] * rate * rate
    part = part + (fl[F_COULOMB] * abs(rate) if drive == PRESCRIBED else 0.0)
    total = _viscoelastic(ints, fl, buf, mid, buf, rest) + resistive + joint + part
    _book(ints, mem, fo, h * total, h * joint, h * part, friction, buf, zo, x_new)


@njit(cache=True, inline="always")
def _flow_vector(ints, buf, zo, mem, fi, friction, locked, y):
    """``y = [x_k, u_k, F]`` into ``buf[y:]``, ``F`` with the sliding friction torque."""
    nz = ints[I_NX] + ints[I_NU]
    for i in range(nz):
        buf[_at(y + i)] = buf[_at(zo + i)]
    for i in range(ints[I_NF]):
        buf[_at(y + nz + i)] = mem[_at(fi + i)]
    if not locked and friction != 0.0:
        buf[_at(y + nz)] += friction


@njit(cache=True, inline="always")
def _exponential_work(ints, fl, buf, zo, y, x_new, locked):
    """The inputs' work over the step (``_ExponentialMap.input_work``): ``T (q0_{k+1} -
    q0_k)``, or ``V (c . y) + T_dist (theta_{k+1} - theta_k)`` with the step's charge
    ``c . y = int i ds`` (exact: ``q0' = v0``, ``theta' = omega``)."""
    u = zo + ints[I_NX]
    if ints[I_CURRENT]:
        m = ints[I_NX] + ints[I_NU] + ints[I_NF]
        charge = _dot(fl, ints[O_CHARGE_HELD] if locked else ints[O_CHARGE], buf, y, m)
        theta = ints[I_THETA]
        return buf[u] * charge + buf[_at(u + 1)] * (x_new[_at(theta)] - buf[_at(zo + theta)])
    out = ints[I_OUT_ANGLE]
    return buf[u] * (x_new[_at(out)] - buf[_at(zo + out)])


@njit(cache=True, inline="always")
def _book_forms(ints, mem, fo, dissipated, joint, part, friction, z, zo, x_new):
    """Book the values of the dissipation forms (joint and friction parts only read on an
    extended model)."""
    if not ints[I_EXTENDED]:
        mem[_at(fo + FLOW_DISSIPATED)] += dissipated
        return
    _book(ints, mem, fo, dissipated, joint, part, friction, z, zo, x_new)


@njit(cache=True, inline="always")
def _exponential_flows(ints, fl, mem, fo, buf, zo, fi, x_new, friction, locked, wo):
    """Exact flows along the linear flow with ``y = [x_k, u_k, F]`` held: the input work
    (:func:`_exponential_work`) and the dissipation as quadratic forms in ``y``
    (``_ExponentialMap.add_flows``)."""
    m = ints[I_NX] + ints[I_NU] + ints[I_NF]
    y = wo
    _flow_vector(ints, buf, zo, mem, fi, friction, locked, y)
    mem[_at(fo + FLOW_WORK)] += _exponential_work(ints, fl, buf, zo, y, x_new, locked)
    forms = ints[O_FORMS_HELD] if locked else ints[O_FORMS]
    dissipated = _quadratic(fl, forms, m, buf, y, y + m)
    joint = part = 0.0
    if ints[I_EXTENDED]:
        joint = _quadratic(fl, forms + m * m, m, buf, y, y + m)
        part = _quadratic(fl, forms + 2 * m * m, m, buf, y, y + m)
    _book_forms(ints, mem, fo, dissipated, joint, part, friction, buf, zo, x_new)


# -- the step map --------------------------------------------------------------------------
@_inner
def _banded_map(ints, fl, buf, zo, f, fo, oo, wo, pr):
    """``_MidpointMap.__call__``: ``Z`` (at ``buf[oo:]``) of the midpoint step from
    ``z = buf[zo:]`` with the force ``f[fo:]``, in O(n); ``buf[wo:]``: 3n floats."""
    nx, nf, n, hub = ints[I_NX], ints[I_NF], ints[I_N], ints[I_HUB]
    h = fl[F_H]
    c = 2.0 / h
    u = zo + nx
    w, wd = zo + ints[I_W], zo + ints[I_WDOT]
    v0 = ints[I_OUT_RATE]
    om = buf[_at(zo + v0 + hub)]
    vm = oo + nx
    r, t, kw = wo, wo + n, wo + 2 * n
    coupling = ints[O_COUPLING]
    chol, cbw = ints[O_CHOL], ints[I_CHOL_BW]
    _stiff(ints, fl, buf, w, buf, kw)
    current = ints[I_CURRENT]
    gain = fl[F_TORQUE_GAIN] if current else 0.0
    if pr is not None:
        vm0 = om + 0.5 * h * buf[u]
        buf[_at(vm)] = vm0
        _mass_matvec(ints, fl, buf, wd, buf, r)
        for i in range(n):
            buf[_at(r + i)] = c * buf[_at(r + i)] - buf[_at(kw + i)] \
                - fl[_at(coupling + i)] * buf[u] + f[_at(fo + 1 + i)]
        _cholesky_solve(fl, chol, cbw, n, buf, r, buf, vm + 1)
        rate0 = vm0
    else:
        r_theta = c * (fl[F_HUB_J] * om + _dot(fl, coupling, buf, wd, n)) + f[_at(fo + hub)]
        drive = 0.0
        if current:
            drive = gain * (fl[F_GV] * buf[u] + fl[F_GI] * buf[_at(zo)])
        elif not ints[I_FLEXIBLE]:
            r_theta += buf[u]
        _mass_matvec(ints, fl, buf, wd, buf, r)
        for i in range(n):
            buf[_at(r + i)] = c * (fl[_at(coupling + i)] * om + buf[_at(r + i)]) \
                - buf[_at(kw + i)] + f[_at(fo + hub + 1 + i)]
        _cholesky_solve(fl, chol, cbw, n, buf, r, buf, t)
        bt = _dot(fl, coupling, buf, t, n)
        if not ints[I_FLEXIBLE]:
            if current:
                r_theta += drive + buf[_at(u + 1)]
            vm0 = (r_theta - c * bt) / fl[F_SCHUR]
            rate0 = vm0
        else:
            twist = fl[F_JOINT_K] * (buf[_at(zo + ints[I_MOTOR_ANGLE])]
                                     - buf[_at(zo + ints[I_THETA])])
            r_motor = c * fl[F_MOTOR_J] * buf[_at(zo + v0)] + f[_at(fo)] - twist \
                + (drive if current else buf[u])
            r_hub = r_theta + twist - c * bt
            if current:
                r_hub += buf[_at(u + 1)]
            det = fl[F_DET]
            rate0 = (fl[F_S_HUB] * r_motor + fl[F_BETA] * r_hub) / det
            vm0 = (fl[F_BETA] * r_motor + fl[F_S_MOTOR] * r_hub) / det
            buf[_at(vm)] = rate0
        buf[_at(vm + hub)] = vm0
        zb = ints[O_ZB]
        for i in range(n):
            buf[_at(vm + hub + 1 + i)] = buf[_at(t + i)] - (c * vm0) * fl[_at(zb + i)]
    q0 = ints[I_OUT_ANGLE]
    for i in range(nf):
        buf[_at(oo + q0 + i)] = buf[_at(zo + q0 + i)] + h * buf[_at(vm + i)]
        buf[_at(oo + v0 + i)] = 2.0 * buf[_at(vm + i)] - buf[_at(zo + v0 + i)]
    if current:
        i_m = fl[F_GV] * buf[u] + fl[F_GI] * buf[_at(zo)] - fl[F_KAPPA] * rate0
        buf[_at(oo)] = 2.0 * i_m - buf[_at(zo)]
    w_m = oo + nx + nf
    for i in range(n):
        buf[_at(w_m + i)] = buf[_at(w + i)] + 0.5 * h * buf[_at(vm + hub + 1 + i)]
    _spin(ints, fl, buf, w_m, buf, w_m + n)
    buf[_at(oo + nx + nf + 2 * n)] = c * (vm0 - om)


@njit(cache=True, inline="always")
def _derive(ints, fl, buf, zo, oo):
    """The rest of ``Z`` from its new state ``buf[oo:oo+nx]`` and ``z``: every step map has
    ``v_m = (v_k + v_{k+1}) / 2``, ``w_m = (w_k + w_{k+1}) / 2``, ``S w_m`` and
    ``theta''_m = (theta'_{k+1} - theta'_k) / h``, so a tabulated map keeps only the rows of
    the new state (``L_x``, ``H_x``) and the rest costs O(n)."""
    nx, nf, n = ints[I_NX], ints[I_NF], ints[I_N]
    v0, w0 = ints[I_OUT_RATE], ints[I_W]
    for i in range(nf):
        buf[_at(oo + nx + i)] = 0.5 * (buf[_at(zo + v0 + i)] + buf[_at(oo + v0 + i)])
    w_m = oo + nx + nf
    for i in range(n):
        buf[_at(w_m + i)] = 0.5 * (buf[_at(zo + w0 + i)] + buf[_at(oo + w0 + i)])
    _spin(ints, fl, buf, w_m, buf, w_m + n)
    om = ints[I_OMEGA]
    buf[_at(oo + nx + nf + 2 * n)] = (buf[_at(oo + om)] - buf[_at(zo + om)]) / fl[F_H]


@njit(cache=True, inline="always")
def _evaluate_tabulated(ints, fl, buf, lay, f, fo):
    """``Z`` (into the scratch's ``Z``) of the tabulated map with the force ``f[fo:]``."""
    zo, z0, big = lay[0], lay[3], lay[4]
    nx = ints[I_NX]
    _mat_vec(fl, ints[O_H], nx, ints[I_NF], f, fo, buf, big)
    for i in range(nx):
        buf[_at(big + i)] = buf[_at(z0 + i)] + buf[_at(big + i)]
    _derive(ints, fl, buf, zo, big)


@_inner
def _evaluate(ints, fl, buf, lay, f, fo, tb, bd, pr):
    """``Z`` (into the scratch's ``Z``) of the free map with the force ``f[fo:]``
    (``tb``, ``bd``, ``pr``: switches of :func:`program_flags`)."""
    if tb is not None:
        _evaluate_tabulated(ints, fl, buf, lay, f, fo)
    if bd is not None:
        _banded_map(ints, fl, buf, lay[0], f, fo, lay[4], lay[8], pr)


@_inner
def _evaluate_locked(ints, fl, buf, lay, f, fo, tb, bd, pr):
    """The held-output map into ``Z``; returns the mean reaction torque.  The tabulated
    ``[L_held z, r_z . z]`` of a step is made on first use."""
    zo, big, held, wo = lay[0], lay[4], lay[5], lay[8]
    size, nx, nf = ints[I_SIZE], ints[I_NX], ints[I_NF]
    if tb is not None:
        nz = nx + ints[I_NU]
        if math.isnan(buf[_at(held + size + 1)]):
            _mat_vec(fl, ints[O_LH], nx, nz, buf, zo, buf, held)
            buf[_at(held + size)] = _dot(fl, ints[O_RZ], buf, zo, nz)
            buf[_at(held + size + 1)] = 0.0
        _mat_vec(fl, ints[O_HH], nx, nf, f, fo, buf, big)
        for i in range(nx):
            buf[_at(big + i)] = buf[_at(held + i)] + buf[_at(big + i)]
        _derive(ints, fl, buf, zo, big)
        return buf[_at(held + size)] + _dot(fl, ints[O_RF], f, fo, nf)
    if bd is None:
        return 0.0                              # (no other map)
    _banded_map(ints, fl, buf, zo, f, fo, big, wo, pr)
    column = ints[O_FRICTION]
    rate = ints[I_OUT_RATE]
    reaction = -buf[_at(big + rate)] / fl[_at(column + rate)]
    for i in range(size):
        buf[_at(big + i)] = buf[_at(big + i)] + reaction * fl[_at(column + i)]
    return reaction


@njit(cache=True, inline="always")
def _hold(ints, buf, lay):
    zo, big = lay[0], lay[4]
    buf[_at(big + ints[I_OUT_RATE])] = 0.0
    buf[_at(big + ints[I_OUT_ANGLE])] = buf[_at(zo + ints[I_OUT_ANGLE])]
    buf[_at(big + ints[I_NX])] = 0.0


@njit(cache=True, inline="always")
def _apply(ints, fl, buf, lay, mode):
    """Add the friction torque of a stopping or sliding step to the free ``Z``."""
    zo, big = lay[0], lay[4]
    size, rate = ints[I_SIZE], ints[I_OUT_RATE]
    column = ints[O_FRICTION]
    if mode == STOP:
        torque = -buf[_at(big + rate)] / fl[F_MOBILITY]
        for i in range(size):
            buf[_at(big + i)] = buf[_at(big + i)] + torque * fl[_at(column + i)]
        buf[_at(big + rate)] = 0.0
        buf[_at(big + ints[I_NX])] = 0.5 * buf[_at(zo + rate)]
        return torque
    torque = -fl[F_COULOMB] * mode
    if torque != 0.0:
        for i in range(size):
            buf[_at(big + i)] = buf[_at(big + i)] + torque * fl[_at(column + i)]
    return torque


@_inner
def _friction_step(ints, fl, buf, lay, f, fo, mode, tb, bd, pr):
    """``_friction_step``: ``Z`` into the scratch; returns ``(T_f, mode)``."""
    rate = buf[_at(lay[0] + ints[I_OUT_RATE])]
    if mode == UNDECIDED:
        if rate == 0.0:
            reaction = _evaluate_locked(ints, fl, buf, lay, f, fo, tb, bd, pr)
            if abs(reaction) <= fl[F_BREAKAWAY]:
                _hold(ints, buf, lay)
                return reaction, STICK
            mode = -1 if reaction > 0.0 else 1
        else:
            _evaluate(ints, fl, buf, lay, f, fo, tb, bd, pr)
            end = buf[_at(lay[4] + ints[I_OUT_RATE])]
            if abs(-end / fl[F_MOBILITY]) <= fl[F_COULOMB]:
                mode = STOP
            else:
                mode = 1 if end > 0.0 else -1
            return _apply(ints, fl, buf, lay, mode), mode
    if mode == STICK:
        reaction = _evaluate_locked(ints, fl, buf, lay, f, fo, tb, bd, pr)
        _hold(ints, buf, lay)
        return reaction, STICK
    _evaluate(ints, fl, buf, lay, f, fo, tb, bd, pr)
    return _apply(ints, fl, buf, lay, mode), mode


@njit(cache=True)
def advance(ints, fl, mem, counts, x, u, uo, out, buf, fr, tb, bd, ex, mf, pr):
    """One step of ``dt`` from ``x`` with ``u[uo:]`` held, into ``out``: every substep ``h``
    (``_IteratedStepper.advance`` and ``_substep``); a failed step restores ``mem`` and
    ``counts``.

    The substep is written out here, not called: this function is the node's kernel and
    the recorded run's step (:func:`run` calls it), and a substep compiled on its own would
    be optimised and emitted twice, in its own machine code and again linked into this
    one's; inlined in numba's IR it would be copied and typed again (first compile:
    docs/model.md, "Compiled core").  Hence one function of some 110 lines, over the
    package's 100.

    Parameters
    ----------
    ints, fl : ndarray
        The step program (integer and float parts).
    mem : ndarray
        The stepper's force, previous force and energy flows (updated).
    counts : ndarray of int64, shape (3,)
        Steps, iterations, unconverged steps (updated).
    x, u, out : ndarray
        State, inputs (the held input at ``u[uo:]``), new state.
    uo : int
        Offset of the held input in ``u``.
    buf : ndarray
        Scratch of :func:`scratch_size` floats.
    fr, tb, bd, ex, mf, pr : int or None
        The program's :func:`program_flags`.

    Returns
    -------
    int
        :data:`OK`, :data:`NON_FINITE` or :data:`DIVERGED` (state and memory unchanged).
    """
    lay = _scratch(ints)
    nx, nu, nf, n, hub, size = ints[I_NX], ints[I_NU], ints[I_NF], ints[I_N], ints[I_HUB], \
        ints[I_SIZE]
    zo, saved, z0, big, held, trial, new, wo = lay[0], lay[1], lay[3], lay[4], lay[5], \
        lay[6], lay[7], lay[8]
    force, force_old, flows = lay[0] * 0, nf, 2 * nf      # (a run-time 0: see I_SCRATCH)
    for i in range(mem.size):
        buf[_at(saved + i)] = mem[i]
    s0, s1, s2 = counts[0], counts[1], counts[2]
    for i in range(nu):
        buf[_at(zo + nx + i)] = u[_at(uo + i)]
    for i in range(nx):
        out[i] = x[i]
    sw0, w0, wd0 = big + nx + nf + n, big + nx + nf, big + nx + hub + 1
    for _ in range(ints[I_SUBSTEPS]):
        # one step h from z = (out, u) into out (_IteratedStepper._substep)
        for i in range(nx):
            buf[_at(zo + i)] = out[i]
        omega = abs(out[_at(ints[I_OMEGA])])
        if tb is not None:
            _mat_vec(fl, ints[O_L], nx, nx + nu, buf, zo, buf, z0)
        buf[_at(held + size + 1)] = np.nan
        for i in range(nf):
            buf[_at(trial + i)] = 2.0 * mem[_at(force + i)] - mem[_at(force_old + i)]
        limit = (fl[F_TOL] * (1.0 + omega) / fl[F_GAIN]) ** 2
        mode = force + UNDECIDED
        iterations = 0
        converged = False
        while iterations < ints[I_MAXIT]:
            iterations += 1
            if fr is not None:
                mode = _friction_step(ints, fl, buf, lay, buf, trial, mode, tb, bd, pr)[1]
            else:
                _evaluate(ints, fl, buf, lay, buf, trial, tb, bd, pr)
            om_m = buf[_at(big + nx + hub)]
            coriolis = _dot(buf, wd0, buf, sw0, n)
            inertia = _dot(buf, w0, buf, sw0, n)
            om2 = om_m * om_m
            for i in range(n):
                buf[_at(new + hub + 1 + i)] = buf[_at(sw0 + i)] * om2
            buf[_at(new + hub)] = -2.0 * om_m * coriolis \
                - inertia * buf[_at(big + nx + nf + 2 * n)]
            if hub:
                buf[_at(new)] = 0.0
            delta = 0.0
            for i in range(nf):
                d = buf[_at(new + i)] - buf[_at(trial + i)]
                delta += d * d
                buf[_at(trial + i)] = buf[_at(new + i)]
            if delta <= limit:
                converged = True
                break
        for i in range(nf):
            mem[_at(force_old + i)] = mem[_at(force + i)]
            mem[_at(force + i)] = buf[_at(trial + i)]
        counts[C_STEPS] += 1
        counts[C_ITERATIONS] += iterations
        if not converged:
            counts[C_UNCONVERGED] += 1
        torque = 0.0
        if fr is not None:
            torque, mode = _friction_step(ints, fl, buf, lay, mem, force, mode, tb, bd, pr)
        else:
            _evaluate(ints, fl, buf, lay, mem, force, tb, bd, pr)
        for i in range(nx):
            out[i] = buf[_at(big + i)]
        booked = torque if mode != STICK else 0.0
        if ex is not None:
            _exponential_flows(ints, fl, mem, flows, buf, zo, force, out, booked,
                               mode == STICK, wo)
        if mf is not None:
            _midpoint_flows(ints, fl, mem, flows, buf, zo, out, booked, wo, pr)
    if math.isfinite(_dot(out, zo, out, zo, nx)):
        return OK
    diverged = counts[C_UNCONVERGED] > s2 and math.isfinite(_dot(buf, zo, buf, zo, nx + nu))
    for i in range(mem.size):
        mem[i] = buf[_at(saved + i)]
    counts[0], counts[1], counts[2] = s0, s1, s2
    return DIVERGED if diverged else NON_FINITE


@_inner
def _record(ints, fl, step, x, xo, inputs, u, mem, fo, out, row, buf, wo, pr, stored):
    """The recorded row of step ``step`` into ``out[row:]`` (sim/simulator.py
    RESULT_COLUMNS, motor side last) from the state ``x[xo:]``, the input ``inputs[u:]``
    and the energy flows ``mem[fo:]``, with the stored energy ``stored`` (J, :func:`energy`
    of the state); ``buf[wo:]``: 3n floats of scratch."""
    current = ints[I_CURRENT]
    out[_at(row)] = step * fl[F_DT]
    out[_at(row + 1)] = x[_at(xo + ints[I_THETA])]
    out[_at(row + 2)] = x[_at(xo + ints[I_OMEGA])]
    out[_at(row + 3)] = x[_at(xo + ints[I_TIP])]
    out[_at(row + 4)] = x[_at(xo)] if current else 0.0
    out[_at(row + 5)] = inputs[u] if current else 0.0
    out[_at(row + 6)] = inputs[_at(u + 1)] if current else 0.0
    out[_at(row + 7)] = hub_torque(ints, fl, x, xo, inputs, u, buf, wo, pr)
    out[_at(row + 8)] = stored
    out[_at(row + 9)] = mem[_at(fo + FLOW_WORK)]
    out[_at(row + 10)] = mem[_at(fo + FLOW_DISSIPATED)]
    if ints[I_FLEXIBLE]:
        out[_at(row + 11)] = x[_at(xo + ints[I_MOTOR_ANGLE])]
        out[_at(row + 12)] = x[_at(xo + ints[I_MOTOR_RATE])]


@njit(cache=True, nogil=True)
def run(ints, fl, mem, counts, x, inputs, steps, first, data, states, buf, fr, tb, bd, ex,
        mf, pr):
    """A recorded run: row ``k`` of ``data`` (and of ``states`` if it has rows) is the state
    at step ``first + k`` with ``inputs[k]`` held, then the first ``steps`` rows each take a
    step (a run's last row only records).  (:func:`run_batch` calls it per arm: one
    function, so its machine code is made once, not again in a caller.)

    Returns
    -------
    (int, int)
        The status of the last step and the number of steps taken; ``x`` is the state
        after them.
    """
    inputs, data, states = inputs.reshape(-1), data.reshape(-1), states.reshape(-1)
    lay = _scratch(ints)
    nx, nu = ints[I_NX], ints[I_NU]
    rows = inputs.size // nu
    width = data.size // rows
    keep = states.size > 0
    x_new = np.empty(nx)
    for k in range(rows):
        _record(ints, fl, first + k, x, lay[0], inputs, k * nu, mem, 2 * ints[I_NF], data,
                k * width, buf, lay[8], pr, energy(ints, fl, x, lay[0], buf, lay[8]))
        if keep:
            for i in range(nx):
                states[_at(k * nx + i)] = x[i]
        if k >= steps:
            continue
        status = advance(ints, fl, mem, counts, x, inputs, k * nu, x_new, buf, fr, tb, bd, ex,
                         mf, pr)
        if status != OK:
            return status, k
        for i in range(nx):
            x[i] = x_new[i]
    return OK, min(steps, rows)


@njit(cache=True)
def run_batch(ints, fl, mem, counts, x, inputs, steps, data, states, buf, status, taken,
              fr, tb, bd, ex, mf, pr):
    """:func:`run` of independent arms (axis 0 of every array; programs of the same
    :func:`program_flags`), from step 0; ``status`` and ``taken`` per arm (an arm that fails
    stops there, the others go on)."""
    for b in range(ints.shape[0]):
        status[b], taken[b] = run(ints[b], fl[b], mem[b], counts[b], x[b], inputs[b], steps,
                                  steps * 0, data[b], states[b], buf[b], fr, tb, bd, ex, mf,
                                  pr)
