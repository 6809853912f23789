"""Batched runs of arms that share one step program: the state as a block, SIMD across arms.

Arms of the same parameters and step (a Monte Carlo study over the inputs) have the same
tabulated step map, so :func:`run_block` steps a tile of them together: the state is a
``(size, arms)`` block, each map evaluation ``Z = L z + H F`` and each dissipation form
``y^T W y`` a matrix-matrix product whose inner loop runs across the arms.  Every arm's
sums run in the order of the single-arm kernel (sim/kernels.py, which sums in index order
without fused multiply-adds), so every arm's numbers are those of its own run, bit for bit.
The tile's state, forces, energy flows and counters stay in blocks for the whole run; the
stored energy, the recorded row and the exponential flows are computed across the arms in
the single-arm kernel's order of operations (the prescribed drive's hub torque and the
midpoint flows call the single-arm code per arm).  Programs with set-valued friction or
the banded map take ``kernels.run_batch``.  Layout and measurements: docs/model.md,
"Compiled core".
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import kernels as k
from .kernel_algebra import _at, _inner
from .kernels import _midpoint_flows

#: Recorded rows (and inputs) staged per arm before they are copied to the arms' results
#: (from the arms' inputs), each arm's rows in one contiguous run: one row per arm and step
#: written straight into ``data`` (arms far apart in memory) missed the cache on every row
#: and cost more than the step; 64 rows of a 128-arm tile are 720 kB at n = 8.
STAGE_ROWS = 64
#: Arms stepped together: the tile's blocks (about 150 kB at n = 8) stay in the L2 cache,
#: and every loop over the arms is long enough that its setup is a small part of it
#: (measured at n = 8, 1,000 arms: 128 arms 9 % faster per step than 64, 32 slower).
ARM_TILE = 128


def block_eligible(flags: tuple) -> bool:
    """``True`` if a program of these ``kernels.program_flags`` runs in :func:`run_block`
    (the tabulated map without set-valued friction)."""
    friction, tabulated = flags[0], flags[1]
    return friction is None and tabulated is not None


@_inner
def _block_mat(fl, ao, rows, cols, src, so, out, oo, tile):
    """``out[oo + i, t] = sum_j a[i, j] src[so + j, t]`` (``a`` at ``fl[ao]``, C order), each
    sum in index order like ``kernels._mat_vec``.  Two rows and up to eight terms per pass
    over the tile, the terms added one after the other to the partial sums: a pass is a
    loop over the arms whose setup costs about as much as a few of its products, so the
    fewer passes the better.  A called function, not inlined like the smaller helpers: its
    four inlined copies (and two of :func:`_block_evaluate`) took the block's first compile
    from 8 to 17 s, and one call per product over a tile costs nothing measurable."""
    for i in range(0, rows - 1, 2):
        _block_rows(fl, ao + i * cols, cols, src, so, out, _at(oo + i), _at(oo + i + 1), tile)
    if rows % 2:
        _block_row(fl, ao + (rows - 1) * cols, cols, src, so, out, _at(oo + rows - 1), tile)


@njit(cache=True, inline="always")
def _eight(fl, r):
    """``fl[r:r + 8]`` as eight numbers (a pass's coefficients)."""
    return (fl[_at(r)], fl[_at(r + 1)], fl[_at(r + 2)], fl[_at(r + 3)], fl[_at(r + 4)],
            fl[_at(r + 5)], fl[_at(r + 6)], fl[_at(r + 7)])


@njit(cache=True, inline="always")
def _block_rows(fl, r0, cols, src, so, out, o0, o1, tile):
    """Rows ``o0`` and ``o1 = o0 + 1`` of :func:`_block_mat` (coefficients from
    ``fl[r0:]``)."""
    r1 = r0 + cols
    for t in range(tile):
        out[o0, t] = 0.0
        out[o1, t] = 0.0
    j = 0
    while j + 8 <= cols:
        a0, a1, a2, a3, a4, a5, a6, a7 = _eight(fl, r0 + j)
        b0, b1, b2, b3, b4, b5, b6, b7 = _eight(fl, r1 + j)
        c = so + j
        for t in range(tile):
            y0, y1, y2, y3 = src[_at(c), t], src[_at(c + 1), t], src[_at(c + 2), t], \
                src[_at(c + 3), t]
            y4, y5, y6, y7 = src[_at(c + 4), t], src[_at(c + 5), t], src[_at(c + 6), t], \
                src[_at(c + 7), t]
            out[o0, t] = out[o0, t] + a0 * y0 + a1 * y1 + a2 * y2 + a3 * y3 + a4 * y4 \
                + a5 * y5 + a6 * y6 + a7 * y7
            out[o1, t] = out[o1, t] + b0 * y0 + b1 * y1 + b2 * y2 + b3 * y3 + b4 * y4 \
                + b5 * y5 + b6 * y6 + b7 * y7
        j += 8
    while j < cols:
        a0, a1 = fl[_at(r0 + j)], fl[_at(r1 + j)]
        c = _at(so + j)
        for t in range(tile):
            y0 = src[c, t]
            out[o0, t] += a0 * y0
            out[o1, t] += a1 * y0
        j += 1


@njit(cache=True, inline="always")
def _block_row(fl, r0, cols, src, so, out, o0, tile):
    """Row ``o0`` of :func:`_block_mat` alone (coefficients from ``fl[r0:]``)."""
    for t in range(tile):
        out[o0, t] = 0.0
    j = 0
    while j + 8 <= cols:
        a0, a1, a2, a3, a4, a5, a6, a7 = _eight(fl, r0 + j)
        c = so + j
        for t in range(tile):
            out[o0, t] = out[o0, t] + a0 * src[_at(c), t] + a1 * src[_at(c + 1), t] \
                + a2 * src[_at(c + 2), t] + a3 * src[_at(c + 3), t] \
                + a4 * src[_at(c + 4), t] + a5 * src[_at(c + 5), t] \
                + a6 * src[_at(c + 6), t] + a7 * src[_at(c + 7), t]
        j += 8
    while j < cols:
        a0 = fl[_at(r0 + j)]
        c = _at(so + j)
        for t in range(tile):
            out[o0, t] += a0 * src[c, t]
        j += 1


@njit(cache=True, inline="always")
def _block_symv(fl, abo, bw, n, src, vo, dst, oo, tile):
    """``kernels._symv`` (banded ``A`` at ``fl[abo]``) on rows ``vo..`` of ``src`` into rows
    ``oo..`` of ``dst``, every arm's sums in its order."""
    diag = abo + bw * n
    for i in range(n):
        a = fl[_at(diag + i)]
        for t in range(tile):
            dst[_at(oo + i), t] = a * src[_at(vo + i), t]
    for d in range(1, bw + 1):
        row = abo + (bw - d) * n
        for j in range(d, n):
            a = fl[_at(row + j)]
            for t in range(tile):
                dst[_at(oo + j - d), t] += a * src[_at(vo + j), t]
                dst[_at(oo + j), t] += a * src[_at(vo + j - d), t]


@njit(cache=True, inline="always")
def _block_spin(ints, fl, big, vo, oo, tile):
    """``kernels._symv`` of the spin matrix on rows ``vo..`` of ``big`` into rows ``oo..``."""
    _block_symv(fl, ints[k.O_SPIN], ints[k.I_SPIN_BW], ints[k.I_N], big, vo, big, oo, tile)


@njit(cache=True, inline="always")
def _block_dot(fl, ao, src, so, n, out, tile):
    """``out[t] = sum_i fl[ao + i] src[so + i, t]`` in index order (``kernels._dot``)."""
    for t in range(tile):
        out[t] = 0.0
    for i in range(n):
        a = fl[_at(ao + i)]
        for t in range(tile):
            out[t] += a * src[_at(so + i), t]


@njit(cache=True, inline="always")
def _block_rows_dot(a, ao, b, bo, n, out, tile):
    """``out[t] = sum_i a[ao + i, t] b[bo + i, t]`` in index order (``kernels._dot``)."""
    for t in range(tile):
        out[t] = 0.0
    for i in range(n):
        for t in range(tile):
            out[t] += a[_at(ao + i), t] * b[_at(bo + i), t]


@_inner
def _block_energy(ints, fl, zb, stored, scratch, parts, tile):
    """``kernels.energy`` of every arm's state (rows ``0..nx`` of ``zb``) into ``stored[t]``,
    in its order of operations (``scratch``: an ``(n, tile)`` block, ``parts``: ``(3,
    tile)``)."""
    n = ints[k.I_N]
    w, wd, om = ints[k.I_W], ints[k.I_WDOT], ints[k.I_OMEGA]
    j, coupled, kin = parts[0], parts[1], parts[2]
    _block_symv(fl, ints[k.O_SPIN], ints[k.I_SPIN_BW], n, zb, w, scratch, 0, tile)
    _block_rows_dot(zb, w, scratch, 0, n, j, tile)
    tip = fl[k.F_TIP_J]
    mass, slope = ints[k.O_MASS], ints[k.O_SLOPE]
    if tip != 0.0:
        _block_dot(fl, slope, zb, wd, n, coupled, tile)
    for i in range(n):
        a = fl[_at(mass + i)]
        for t in range(tile):
            scratch[i, t] = a * zb[_at(wd + i), t]
        if tip != 0.0:
            b = fl[_at(slope + i)]
            for t in range(tile):
                scratch[i, t] += (tip * coupled[t]) * b
    _block_rows_dot(zb, wd, scratch, 0, n, kin, tile)
    _block_dot(fl, ints[k.O_COUPLING], zb, wd, n, coupled, tile)
    hub_j = fl[k.F_HUB_J]
    for t in range(tile):
        rate = zb[_at(om), t]
        inertia = hub_j + j[t]
        stored[t] = 0.5 * inertia * rate * rate + rate * coupled[t] + 0.5 * kin[t]
    _block_symv(fl, ints[k.O_STIFF], ints[k.I_STIFF_BW], n, zb, w, scratch, 0, tile)
    _block_rows_dot(zb, w, scratch, 0, n, j, tile)
    current, flexible = ints[k.I_CURRENT], ints[k.I_FLEXIBLE]
    inductance, motor_j, joint_k = fl[k.F_INDUCTANCE], fl[k.F_MOTOR_J], fl[k.F_JOINT_K]
    angle, rate, theta = ints[k.I_MOTOR_ANGLE], ints[k.I_MOTOR_RATE], ints[k.I_THETA]
    for t in range(tile):
        magnetic = 0.5 * inductance * zb[0, t] ** 2 if current else 0.0
        total = stored[t] + 0.5 * j[t] + magnetic
        if flexible:
            twist = zb[_at(angle), t] - zb[_at(theta), t]
            total += 0.5 * (motor_j * zb[_at(rate), t] ** 2 + joint_k * twist * twist)
        stored[t] = total


@_inner
def _block_evaluate(ints, fl, zb, z0, force, big, tile):
    """``Z`` of the tabulated map for every arm (``kernels._evaluate`` and ``_derive``)."""
    nx, nf, n = ints[k.I_NX], ints[k.I_NF], ints[k.I_N]
    start = tile * 0
    _block_mat(fl, ints[k.O_H], nx, nf, force, start, big, start, tile)
    for i in range(nx):
        for t in range(tile):
            big[i, t] = z0[i, t] + big[i, t]
    v0, w0, om = ints[k.I_OUT_RATE], ints[k.I_W], ints[k.I_OMEGA]
    for i in range(nf):
        for t in range(tile):
            big[_at(nx + i), t] = 0.5 * (zb[_at(v0 + i), t] + big[_at(v0 + i), t])
    w_m = nx + nf
    for i in range(n):
        for t in range(tile):
            big[_at(w_m + i), t] = 0.5 * (zb[_at(w0 + i), t] + big[_at(w0 + i), t])
    _block_spin(ints, fl, big, w_m, w_m + n, tile)
    h = fl[k.F_H]
    for t in range(tile):
        big[_at(w_m + 2 * n), t] = (big[_at(om), t] - zb[_at(om), t]) / h


@njit(cache=True, inline="always")
def _block_forces(ints, big, new, cor, inertia, tile):
    """The rotational forces at every arm's midpoint (``kernels.advance``)."""
    nx, nf, n, hub = ints[k.I_NX], ints[k.I_NF], ints[k.I_N], ints[k.I_HUB]
    sw0, w0, wd0 = nx + nf + n, nx + nf, nx + hub + 1
    for t in range(tile):
        cor[t] = 0.0
        inertia[t] = 0.0
    for i in range(n):
        for t in range(tile):
            cor[t] += big[_at(wd0 + i), t] * big[_at(sw0 + i), t]
    for i in range(n):
        for t in range(tile):
            inertia[t] += big[_at(w0 + i), t] * big[_at(sw0 + i), t]
    dd = nx + nf + 2 * n
    for t in range(tile):
        om_m = big[_at(nx + hub), t]
        om2 = om_m * om_m
        for i in range(n):
            new[_at(hub + 1 + i), t] = big[_at(sw0 + i), t] * om2
        new[_at(hub), t] = -2.0 * om_m * cor[t] - inertia[t] * big[_at(dd), t]
        if hub:
            new[0, t] = 0.0


@njit(cache=True, inline="always")
def _block_quadratic(fl, fo, m, y, out, wy, tile):
    """``out[t] = y[:, t] . (W y[:, t])`` (``kernels._quadratic`` per arm, in its order),
    ``W y`` by :func:`_block_mat` into ``wy`` (an ``(m, tile)`` block)."""
    zero = tile * 0
    _block_mat(fl, fo, m, m, y, zero, wy, zero, tile)
    _block_rows_dot(y, zero, wy, zero, m, out, tile)


@njit(cache=True, inline="always")
def _flush(stage, data, first, tile, rows, width, start, count):
    """Copy ``count`` staged rows of each arm of the tile (rows ``start..`` of the run) into
    its results (``data``, flat, arm after arm): one contiguous run per arm."""
    for t in range(tile):
        out = ((first + t) * rows + start) * width
        src = t * STAGE_ROWS * width
        for e in range(count * width):
            data[_at(out + e)] = stage[_at(src + e)]


@njit(cache=True, inline="always")
def _stage_inputs(inputs, staged, first, tile, rows, nu, start, count):
    """The inputs of rows ``start .. start + count - 1`` of each arm of the tile into
    ``staged[r * nu + i, t]`` (read from each arm's rows in one run)."""
    for t in range(tile):
        src = ((first + t) * rows + start) * nu
        for e in range(count * nu):
            staged[_at(e), t] = inputs[_at(src + e)]


@njit(cache=True, inline="always")
def _block_record(ints, fl, step, zb, flows, stored, stage, so, stride, tile, sb, wo, pr):
    """Every arm's recorded row of step ``step`` (``kernels._record``: the same columns, the
    hub torque by ``kernels.hub_torque``'s formulas) into ``stage[so + t * stride:]`` for
    arm ``t``; ``zb`` holds the state and the step's inputs, ``flows`` the energy flows,
    ``stored`` the stored energy."""
    nx, nz = ints[k.I_NX], ints[k.I_NX] + ints[k.I_NU]
    current, flexible, motor = ints[k.I_CURRENT], ints[k.I_FLEXIBLE], \
        ints[k.I_DRIVE] == k.MOTOR
    theta, om, tip = ints[k.I_THETA], ints[k.I_OMEGA], ints[k.I_TIP]
    angle, rate = ints[k.I_MOTOR_ANGLE], ints[k.I_MOTOR_RATE]
    joint_k, joint_c, gain = fl[k.F_JOINT_K], fl[k.F_JOINT_C], fl[k.F_TORQUE_GAIN]
    time = step * fl[k.F_DT]
    for t in range(tile):
        row = so + t * stride
        stage[_at(row)] = time
        stage[_at(row + 1)] = zb[_at(theta), t]
        stage[_at(row + 2)] = zb[_at(om), t]
        stage[_at(row + 3)] = zb[_at(tip), t]
        stage[_at(row + 4)] = zb[0, t] if current else 0.0
        stage[_at(row + 5)] = zb[_at(nx), t] if current else 0.0
        stage[_at(row + 6)] = zb[_at(nx + 1), t] if current else 0.0
        if pr is not None:               # the prescribed drive's inverse dynamics, per arm
            for i in range(nz):
                sb[i] = zb[i, t]
            torque = k.hub_torque(ints, fl, sb, 0, sb, nx, sb, wo, pr)
        elif flexible:
            twist = zb[_at(angle), t] - zb[_at(theta), t]
            slip = zb[_at(rate), t] - zb[_at(om), t]
            torque = joint_k * twist + joint_c * slip
        elif motor:
            torque = gain * zb[0, t]
        else:
            torque = zb[_at(nx), t]
        stage[_at(row + 7)] = torque
        stage[_at(row + 8)] = stored[t]
        stage[_at(row + 9)] = flows[k.FLOW_WORK, t]
        stage[_at(row + 10)] = flows[k.FLOW_DISSIPATED, t]
        if flexible:
            stage[_at(row + 11)] = zb[_at(angle), t]
            stage[_at(row + 12)] = zb[_at(rate), t]


@njit(cache=True, inline="always")
def _block_flows(ints, fl, zb, force, big, y, forms, charge, flows, s, tile):
    """The exponential flows of every arm's step (``kernels._exponential_flows`` without
    set-valued friction): the input work (``kernels._exponential_work``) and the
    dissipation forms in ``y = [x_k, u_k, F]``, booked into ``flows``."""
    nx, nz, nf = ints[k.I_NX], ints[k.I_NX] + ints[k.I_NU], ints[k.I_NF]
    m = nz + nf
    for i in range(nz):
        for t in range(tile):
            y[i, t] = zb[i, t]
    for i in range(nf):
        for t in range(tile):
            y[_at(nz + i), t] = force[i, t]
    if ints[k.I_CURRENT]:
        theta = ints[k.I_THETA]
        _block_dot(fl, ints[k.O_CHARGE], y, tile * 0, m, charge, tile)
        for t in range(tile):
            flows[k.FLOW_WORK, t] += zb[_at(nx), t] * charge[t] + zb[_at(nx + 1), t] * (
                big[_at(theta), t] - zb[_at(theta), t])
    else:
        out = ints[k.I_OUT_ANGLE]
        for t in range(tile):
            flows[k.FLOW_WORK, t] += zb[_at(nx), t] * (big[_at(out), t] - zb[_at(out), t])
    for q in range(ints[k.I_NFORMS]):
        _block_quadratic(fl, ints[k.O_FORMS] + q * m * m, m, y, forms[q], s, tile)
    if not ints[k.I_EXTENDED]:
        for t in range(tile):
            flows[k.FLOW_DISSIPATED, t] += forms[0, t]
        return
    # kernels._book with no Coulomb torque held over the step (its "+ 0.0" kept: the sign
    # of a zero)
    for t in range(tile):
        flows[k.FLOW_DISSIPATED, t] += forms[0, t] + 0.0
        flows[k.FLOW_JOINT, t] += forms[1, t]
        flows[k.FLOW_FRICTION, t] += forms[2, t] + 0.0


@njit(cache=True, inline="always")
def _copy_rows(src, dst, rows, tile):
    """``dst[:rows, :tile] = src[:rows, :tile]``."""
    for i in range(rows):
        for t in range(tile):
            dst[i, t] = src[i, t]


@njit(cache=True, inline="always")
def _restore(t, xs, zb, nx, saved, blocks):
    """Lane ``t`` of the state block and of every block of ``blocks`` from the copies made
    at the start of the step (``xs`` and ``saved``, in the same order)."""
    for i in range(nx):
        zb[i, t] = xs[i, t]
    for b in range(len(blocks)):
        for i in range(blocks[b].shape[0]):
            blocks[b][i, t] = saved[b][i, t]


@_inner
def _run_tile(ints, fl, mem, counts, x, inputs, steps, rows, data, states, status, taken, sb,
              first, tile, ex, mf, pr):
    """:func:`run_block` of the arms ``first .. first + tile - 1``, on the flat arrays of
    its arguments (offsets, no views: a view per arm and step costs more than its sums).
    The state, inputs, forces, energy flows and step counters of the tile live in blocks
    for the whole run; an arm whose step fails gets its blocks' lanes back as they were
    before that step and keeps them (its lanes go on being computed, unused).

    One function of some 160 lines, over the package's 100, on purpose: the tile's blocks
    are allocated here once per run and every stage of a step (predictor, iteration, map,
    flows, recording) works on them in place; split into kernels of their own, each would
    take the twenty-odd blocks as arguments (an ``inline="always"`` kernel is copied and
    typed again in numba's IR, the costlier part of a first compile; an ``_inner`` one is
    a call per arm and stage), the cost that one function avoids."""
    nx, nu, nf, size = ints[k.I_NX], ints[k.I_NU], ints[k.I_NF], ints[k.I_SIZE]
    nz, maxit, substeps = nx + nu, ints[k.I_MAXIT], ints[k.I_SUBSTEPS]
    m = nz + nf
    width = data.size // (x.size // nx * rows)
    keep = states.size > 0
    wo = ints[_at(k.I_SCRATCH + 8)]
    zero = tile * 0
    memory = mem.size // (x.size // nx)              # memory floats per arm
    zb, z0, big = np.empty((nz, tile)), np.empty((nx, tile)), np.empty((size, tile))
    force, force_old = np.empty((nf, tile)), np.empty((nf, tile))
    trial, new, y = np.empty((nf, tile)), np.empty((nf, tile)), np.empty((m, tile))
    flows, cnt = np.empty((k.N_FLOWS, tile)), np.empty((3, tile), dtype=np.int64)
    xs, tally = np.empty((nx, tile)), np.empty((3, tile), dtype=np.int64)
    saved = (np.empty((nf, tile)), np.empty((nf, tile)), np.empty((k.N_FLOWS, tile)))
    limit, cor, inertia, delta = np.empty(tile), np.empty(tile), np.empty(tile), \
        np.empty(tile)
    charge, z_sum, x_sum, s = np.empty(tile), np.empty(tile), np.empty(tile), \
        np.empty((m, tile))
    iters = np.zeros(tile, dtype=np.int64)
    live = np.ones(tile, dtype=np.int64)             # 0 once the arm's step failed
    active = np.zeros(tile, dtype=np.bool_)
    forms = np.zeros((3, tile))
    xn, fm = np.empty(nx), np.empty(k.N_FLOWS)
    stage, in_stage = np.empty(STAGE_ROWS * tile * width), np.empty((STAGE_ROWS * nu, tile))
    stored, scratch, parts = np.empty(tile), np.empty((ints[k.I_N], tile)), np.empty((3, tile))
    for t in range(tile):
        a = first + t
        for i in range(nx):
            zb[i, t] = x[_at(a * nx + i)]
        mo = a * memory
        for i in range(nf):
            force[i, t] = mem[_at(mo + i)]
            force_old[i, t] = mem[_at(mo + nf + i)]
        for i in range(k.N_FLOWS):
            flows[i, t] = mem[_at(mo + 2 * nf + i)]
        for i in range(3):
            cnt[i, t] = counts[a, i]
    tol, gain, om = fl[k.F_TOL], fl[k.F_GAIN], ints[k.I_OMEGA]
    for step in range(rows):
        staged = step % STAGE_ROWS
        if staged == 0:
            _stage_inputs(inputs, in_stage, first, tile, rows, nu, step,
                          min(STAGE_ROWS, rows - step))
        for i in range(nu):
            for t in range(tile):
                zb[_at(nx + i), t] = in_stage[_at(staged * nu + i), t]
        _block_energy(ints, fl, zb, stored, scratch, parts, tile)
        _block_record(ints, fl, step, zb, flows, stored, stage, staged * width,
                      STAGE_ROWS * width, tile, sb, wo, pr)
        if keep:
            for t in range(tile):
                so = ((first + t) * rows + step) * nx
                for i in range(nx):
                    states[_at(so + i)] = zb[i, t]
        if staged == STAGE_ROWS - 1 or step == rows - 1:
            _flush(stage, data, first, tile, rows, width, step - staged, staged + 1)
        if step >= steps:
            continue
        _copy_rows(zb, xs, nx, tile)
        _copy_rows(force, saved[0], nf, tile)
        _copy_rows(force_old, saved[1], nf, tile)
        _copy_rows(flows, saved[2], k.N_FLOWS, tile)
        _copy_rows(cnt, tally, 3, tile)
        for _ in range(substeps):
            _block_mat(fl, ints[k.O_L], nx, nz, zb, zero, z0, zero, tile)
            for t in range(tile):
                limit[t] = (tol * (1.0 + abs(zb[_at(om), t])) / gain) ** 2
                active[t] = live[t] != 0
                iters[t] = 0
            for i in range(nf):
                for t in range(tile):
                    trial[i, t] = 2.0 * force[i, t] - force_old[i, t]
            iteration = 0
            while iteration < maxit:
                iteration += 1
                _block_evaluate(ints, fl, zb, z0, trial, big, tile)
                _block_forces(ints, big, new, cor, inertia, tile)
                for t in range(tile):
                    delta[t] = 0.0
                for i in range(nf):
                    for t in range(tile):
                        d = new[i, t] - trial[i, t]
                        delta[t] += d * d
                        trial[i, t] = new[i, t] if active[t] else trial[i, t]
                any_active = False
                for t in range(tile):
                    if active[t]:
                        iters[t] += 1
                        if delta[t] <= limit[t]:
                            active[t] = False
                        else:
                            any_active = True
                if not any_active:
                    break
            _copy_rows(force, force_old, nf, tile)
            _copy_rows(trial, force, nf, tile)
            for t in range(tile):
                cnt[k.C_STEPS, t] += 1
                cnt[k.C_ITERATIONS, t] += iters[t]
                cnt[k.C_UNCONVERGED, t] += 1 if active[t] else 0
            _block_evaluate(ints, fl, zb, z0, force, big, tile)
            if ex is not None:
                _block_flows(ints, fl, zb, force, big, y, forms, charge, flows, s, tile)
            if mf is not None:
                for t in range(tile):
                    for i in range(nz):
                        sb[i] = zb[i, t]
                    for i in range(nx):
                        xn[i] = big[i, t]
                    for i in range(k.N_FLOWS):
                        fm[i] = flows[i, t]
                    _midpoint_flows(ints, fl, fm, zero, sb, zero, xn, 0.0, wo, pr)
                    for i in range(k.N_FLOWS):
                        flows[i, t] = fm[i]
            for t in range(tile):
                z_sum[t] = 0.0
            for i in range(nz):
                for t in range(tile):
                    z_sum[t] += zb[i, t] * zb[i, t]
            _copy_rows(big, zb, nx, tile)
        for t in range(tile):
            x_sum[t] = 0.0
        for i in range(nx):
            for t in range(tile):
                x_sum[t] += zb[i, t] * zb[i, t]
        for t in range(tile):
            if live[t] and math.isfinite(x_sum[t]):
                continue
            if live[t]:
                # a failed step never happened: the arm keeps its state, memory and counts
                diverged = cnt[k.C_UNCONVERGED, t] > tally[k.C_UNCONVERGED, t] and \
                    math.isfinite(z_sum[t])
                status[first + t] = k.DIVERGED if diverged else k.NON_FINITE
                taken[first + t] = step
                live[t] = 0
            _restore(t, xs, zb, nx, saved, (force, force_old, flows))
            for i in range(3):
                cnt[i, t] = tally[i, t]
    for t in range(tile):
        a = first + t
        for i in range(nx):
            x[_at(a * nx + i)] = zb[i, t]
        mo = a * memory
        for i in range(nf):
            mem[_at(mo + i)] = force[i, t]
            mem[_at(mo + nf + i)] = force_old[i, t]
        for i in range(k.N_FLOWS):
            mem[_at(mo + 2 * nf + i)] = flows[i, t]
        for i in range(3):
            counts[a, i] = cnt[i, t]
        if live[t]:
            status[a] = k.OK
            taken[a] = min(steps, rows)


@njit(cache=True)
def run_block(ints, fl, mem, counts, x, inputs, steps, data, states, status, taken, buf,
              ex, mf, pr):
    """``kernels.run_batch`` of arms that share the program ``(ints, fl)`` (of a tabulated
    map without set-valued friction: :func:`block_eligible`), a tile of
    :data:`ARM_TILE` arms at a time with the state as a block.

    Parameters
    ----------
    ints, fl : ndarray
        The shared step program.
    mem : ndarray, shape (arms, memory)
        Each arm's force, previous force and energy flows (updated).
    counts : ndarray of int64, shape (arms, 3)
        Each arm's step counters (updated).
    x : ndarray, shape (arms, state size)
        Start states; the states after the steps taken.
    inputs : ndarray, shape (arms, rows, inputs)
    steps : int
        Steps to take (the first ``steps`` rows each take one).
    data : ndarray, shape (arms, rows, width)
        The recorded rows (``kernels.run``).
    states : ndarray, shape (arms, rows or 0, state size)
    status, taken : ndarray of int64, shape (arms,)
        Per arm: the status of its last step and the steps taken (an arm that fails stops
        there, the others go on).
    buf : ndarray
        Scratch of ``kernels.scratch_size`` floats (one arm's).
    ex, mf, pr : int or None
        The program's switches (``kernels.program_flags``).
    """
    arms, rows = x.shape[0], inputs.shape[1]
    flat_x, flat_mem = x.reshape(-1), mem.reshape(-1)
    flat_inputs, flat_data, flat_states = inputs.reshape(-1), data.reshape(-1), \
        states.reshape(-1)
    for first in range(0, arms, ARM_TILE):
        _run_tile(ints, fl, flat_mem, counts, flat_x, flat_inputs, steps, rows, flat_data,
                  flat_states, status, taken, buf, first, min(ARM_TILE, arms - first), ex, mf,
                  pr)
