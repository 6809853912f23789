"""The compiled kernels' small dense and banded linear algebra (operands as array and
offset), their index type and the decorator of the kernels only other kernels call.

Used by sim/kernels.py and sim/block.py; docs/model.md, "Compiled core".
"""

from __future__ import annotations

from numba import njit, uintp

#: An array index cast to unsigned: numba checks every signed index for a negative (Python's
#: wraparound), and that check on each load and store kept LLVM from vectorising the loops;
#: an unsigned index skips it (numba PR #929).  Every index here is a sum of non-negative
#: offsets.  Measured: 1.7x per step at n = 8 (docs/benchmarks.md, "Speed of the compiled
#: core").
_at = uintp

#: The decorator of a kernel only other kernels call: no CPython and C wrappers (numba
#: lowers, optimises and emits them for every compiled function; only ``kernels.advance``,
#: ``kernels.run``, ``kernels.run_batch`` and ``block.run_block`` are called from Python).
#: Such a
#: kernel is compiled once and linked into its callers, where LLVM inlines it or not; an
#: ``inline="always"`` kernel is instead copied into every caller's numba IR and typed
#: again there, which is the costlier part of a first compile (docs/model.md, "Compiled
#: core").
_inner = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)


# -- small dense and banded linear algebra (operands as array and offset) -------------------
# Every sum runs in index order without fused multiply-adds (no fastmath licence): the
# batched run of sim/block.py sums each arm's products in the same order, SIMD across the
# arms, and so gives every arm's numbers bit for bit.


@_inner
def _dot(a, ao, b, bo, n):
    total = 0.0
    for i in range(n):
        total += a[_at(ao + i)] * b[_at(bo + i)]
    return total


@njit(cache=True, inline="always")
def _symv(fl, abo, bw, n, v, vo, out, oo):
    """``out = A v`` for a symmetric banded ``A`` in LAPACK upper storage, shape
    ``(bw + 1, n)`` at ``fl[abo]`` (``ab[bw - k, j] = A[j - k, j]``)."""
    diag = abo + bw * n
    for i in range(n):
        out[_at(oo + i)] = fl[_at(diag + i)] * v[_at(vo + i)]
    for k in range(1, bw + 1):
        row = abo + (bw - k) * n
        for j in range(k, n):
            a = fl[_at(row + j)]
            out[_at(oo + j - k)] += a * v[_at(vo + j)]
            out[_at(oo + j)] += a * v[_at(vo + j - k)]


@njit(cache=True, inline="always")
def _cholesky_solve(fl, abo, bw, n, r, ro, out, oo):
    """``out = P^-1 r`` with ``P = U^T U``, ``U`` in LAPACK upper band storage at
    ``fl[abo]``, shape ``(bw + 1, n)``, its diagonal row holding ``1 / U_ii`` (see
    ``sim/compiled.py: step_program``).  Both substitutions are chains through the rows:
    each row subtracts its farthest neighbour first and the nearest (the value just made)
    last, and multiplies by the reciprocal, so a row waits for one multiply-subtract-multiply
    of the previous one, not for a division (the solve is most of a banded step)."""
    diag = abo + bw * n
    for i in range(n):                     # U^T y = r
        s = r[_at(ro + i)]
        for k in range(min(bw, i), 0, -1):
            s -= fl[_at(abo + (bw - k) * n + i)] * out[_at(oo + i - k)]
        out[_at(oo + i)] = s * fl[_at(diag + i)]
    for i in range(n - 1, -1, -1):         # U x = y
        s = out[_at(oo + i)]
        for k in range(min(bw, n - 1 - i), 0, -1):
            s -= fl[_at(abo + (bw - k) * n + i + k)] * out[_at(oo + i + k)]
        out[_at(oo + i)] = s * fl[_at(diag + i)]


@_inner
def _mat_vec(fl, ao, rows, cols, v, vo, out, oo):
    """``out = a v`` for ``a`` (C order, shape ``(rows, cols)``) at ``fl[ao]``: each row's
    sum in the order of ``j``, four rows at a time (four independent chains of additions)."""
    i = 0
    while i + 4 <= rows:
        r0 = ao + i * cols
        r1, r2, r3 = r0 + cols, r0 + 2 * cols, r0 + 3 * cols
        s0 = s1 = s2 = s3 = 0.0
        for j in range(cols):
            vj = v[_at(vo + j)]
            s0 += fl[_at(r0 + j)] * vj
            s1 += fl[_at(r1 + j)] * vj
            s2 += fl[_at(r2 + j)] * vj
            s3 += fl[_at(r3 + j)] * vj
        out[_at(oo + i)], out[_at(oo + i + 1)] = s0, s1
        out[_at(oo + i + 2)], out[_at(oo + i + 3)] = s2, s3
        i += 4
    while i < rows:
        row = ao + i * cols
        total = 0.0
        for j in range(cols):
            total += fl[_at(row + j)] * v[_at(vo + j)]
        out[_at(oo + i)] = total
        i += 1


@_inner
def _quadratic(fl, fo, m, y, yo, so):
    """``y^T W y`` (``W``: ``m x m`` at ``fl[fo]``) as ``y . (W y)`` like the reference, ``W y``
    by :func:`_mat_vec` into ``y[so:so+m]`` (scratch).  (Not from one triangle of the
    symmetric ``W``: a held arm's forms cancel terms of its absolute angle, and the halved
    sum left 20 times the rounding in its energy balance.)"""
    _mat_vec(fl, fo, m, m, y, yo, y, so)
    return _dot(y, yo, y, so, m)
