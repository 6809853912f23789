"""CSV text of numeric tables, compiled: the shortest decimal that reads back as the same
float64 (Ryu), laid out as the run tables' cells (docs/recording.md, "CSV files").

:func:`format_rows` writes whole rows into a byte buffer in one compiled call, with no
Python object per cell (and without the GIL, for callers that format in threads).  The
digits are Ryu's (Ulf Adams, "Ryu: fast float-to-string conversion", PLDI 2018): the
shortest decimal in the float's rounding interval, the nearest to it when several are as
short.  The 128-bit products it needs are composed of 32-bit halves (numba has no 128-bit
integer).
"""

from __future__ import annotations

import numpy as np
from numba import njit, uintp

#: Longest cell: a sign, 17 digits, the point and the exponent ``e-308``; or, positional,
#: ``-0.00000`` and 17 digits; an int64 is at most 20 characters.  Plus the separator.
CELL_BYTES = 27
#: Kinds of :func:`format_rows`'s columns.
FLOAT_COLUMN, INT_COLUMN = 0, 1
#: Decimal exponents written positionally (``0.000001``, ``123456789``); the others in
#: scientific form (``1e-7``, ``1.5e+10``) -- the layout of Arrow's CSV writer, which the
#: tables used before (tested against it).
POSITIONAL_LOW, POSITIONAL_HIGH = -6, 9

_MANTISSA_BITS = 52
_EXPONENT_MASK = 0x7FF
_BIAS = 1023
_POW5_INV_BITCOUNT = 125
_POW5_BITCOUNT = 125
_INV_TABLE_SIZE = 342
_TABLE_SIZE = 326
_MASK64 = (1 << 64) - 1

_U0, _U1, _U2, _U4, _U5 = (np.uint64(v) for v in (0, 1, 2, 4, 5))
_U10, _U32, _U100 = np.uint64(10), np.uint64(32), np.uint64(100)
_LOW32 = np.uint64(0xFFFFFFFF)
_HIDDEN_BIT = np.uint64(1 << _MANTISSA_BITS)
_MANTISSA_MASK = np.uint64((1 << _MANTISSA_BITS) - 1)
_SIGN_BIT = np.uint64(1 << 63)
_EXPONENT_BITS = np.uint64(_EXPONENT_MASK << _MANTISSA_BITS)
_ASCII_ZERO, _COMMA, _NEWLINE = ord("0"), ord(","), ord("\n")
_MINUS, _PLUS, _POINT, _E = ord("-"), ord("+"), ord("."), ord("e")


def _split(value: int) -> tuple[int, int]:
    return value & _MASK64, value >> 64


def _pow5_tables() -> tuple[np.ndarray, np.ndarray]:
    """Ryu's tables, exactly, from Python's integers: ``5^-q`` and ``5^i`` scaled to 125
    bits, as (low, high) 64-bit words, shapes (342, 2) and (326, 2)."""
    inverse = np.empty((_INV_TABLE_SIZE, 2), np.uint64)
    for q in range(_INV_TABLE_SIZE):
        power = 5 ** q
        inverse[q] = _split((1 << (power.bit_length() - 1 + _POW5_INV_BITCOUNT)) // power + 1)
    direct = np.empty((_TABLE_SIZE, 2), np.uint64)
    for i in range(_TABLE_SIZE):
        power = 5 ** i
        shift = power.bit_length() - _POW5_BITCOUNT
        direct[i] = _split(power >> shift if shift >= 0 else power << -shift)
    return inverse, direct


_POW5_INV_SPLIT, _POW5_SPLIT = _pow5_tables()
_POW10 = np.array([10 ** k for k in range(20)], dtype=np.uint64)
_DIGIT_PAIRS = np.frombuffer("".join(f"{k:02d}" for k in range(100)).encode(), np.uint8)

#: The helpers' decorator.  Not numba's ``inline="always"``: inlining every helper saves 6 ns
#: of the ~45 ns a cell takes but makes the first compilation 9 s instead of 2.6 s.
_helper = njit(cache=True, nogil=True)
#: Array indices as unsigned integers: numba then skips its negative-index wraparound
#: check on every load and store (as in sim/kernels.py).
_at = uintp


@_helper
def _umul128(a, b):
    """``a * b`` as (low, high) 64-bit words."""
    a_lo, a_hi = a & _LOW32, a >> _U32
    b_lo, b_hi = b & _LOW32, b >> _U32
    b00, b01 = a_lo * b_lo, a_lo * b_hi
    b10, b11 = a_hi * b_lo, a_hi * b_hi
    mid1 = b10 + (b00 >> _U32)
    mid2 = b01 + (mid1 & _LOW32)
    high = b11 + (mid1 >> _U32) + (mid2 >> _U32)
    low = (mid2 << _U32) | (b00 & _LOW32)
    return low, high


@_helper
def _shift_right(low, high, dist):
    """The 128-bit ``(high, low) >> dist`` for ``0 < dist < 64``, truncated to 64 bits."""
    return (high << (np.uint64(64) - dist)) | (low >> dist)


@_helper
def _mul_shift_all(m2, table, row, j, mm_shift):
    """Ryu's ``mulShiftAll64``: ``(4 m2 + 2, 4 m2, 4 m2 - 1 - mm_shift) * table[row] >> j``
    as (vp, vr, vm), from two 64 x 64-bit products (``2 m2`` times the 125-bit entry as a
    192-bit (hi, mid, lo) sum, then the neighbours by adding or subtracting the entry)."""
    m = m2 << _U1
    mul_lo, mul_hi = table[_at(row), 0], table[_at(row), 1]
    lo, carry = _umul128(m, mul_lo)
    low1, hi = _umul128(m, mul_hi)
    mid = carry + low1
    hi += _U1 if mid < carry else _U0
    dist = np.uint64(j - 64 - 1)
    lo2 = lo + mul_lo
    mid2 = mid + mul_hi + (_U1 if lo2 < lo else _U0)
    hi2 = hi + (_U1 if mid2 < mid else _U0)
    vp = _shift_right(mid2, hi2, dist)
    if mm_shift == _U1:
        lo3 = lo - mul_lo
        mid3 = mid - mul_hi - (_U1 if lo3 > lo else _U0)
        hi3 = hi - (_U1 if mid3 > mid else _U0)
        vm = _shift_right(mid3, hi3, dist)
    else:
        lo3 = lo + lo
        mid3 = mid + mid + (_U1 if lo3 < lo else _U0)
        hi3 = hi + hi + (_U1 if mid3 < mid else _U0)
        lo4 = lo3 - mul_lo
        mid4 = mid3 - mul_hi - (_U1 if lo4 > lo3 else _U0)
        hi4 = hi3 - (_U1 if mid4 > mid3 else _U0)
        vm = _shift_right(mid4, hi4, dist + _U1)
    return vp, _shift_right(mid, hi, dist), vm


@_helper
def _pow5_factor(value):
    """How many times 5 divides the uint64 ``value`` > 0."""
    count = 0
    while value % _U5 == _U0:
        value //= _U5
        count += 1
    return count


@_helper
def _pow5_bits(e):
    """Bits of ``5**e`` (``ceil(log2(5**e))``, 1 for ``e = 0``), for ``0 <= e <= 3528``."""
    return ((e * 1217359) >> 19) + 1


@_helper
def _shortest(bits):
    """Ryu's shortest decimal of a positive finite float64's ``bits``: ``(digits, e10)``
    with value = digits * 10**e10, ``digits`` without trailing zeros."""
    mantissa = bits & _MANTISSA_MASK
    biased = np.int64((bits >> np.uint64(_MANTISSA_BITS)) & np.uint64(_EXPONENT_MASK))
    if biased == 0:
        e2 = 1 - _BIAS - _MANTISSA_BITS - 2
        m2 = mantissa
    else:
        e2 = biased - _BIAS - _MANTISSA_BITS - 2
        m2 = _HIDDEN_BIT | mantissa
    accept_bounds = (m2 & _U1) == _U0
    mv = _U4 * m2
    mm_shift = _U1 if (mantissa != _U0 or biased <= 1) else _U0
    vm_trailing_zeros = False
    vr_trailing_zeros = False
    if e2 >= 0:
        q = ((e2 * 78913) >> 18) - (1 if e2 > 3 else 0)
        e10 = q
        k = _POW5_INV_BITCOUNT + _pow5_bits(q) - 1
        i = -e2 + q + k
        vp, vr, vm = _mul_shift_all(m2, _POW5_INV_SPLIT, q, i, mm_shift)
        if q <= 21:
            if mv % _U5 == _U0:
                vr_trailing_zeros = _pow5_factor(mv) >= q
            elif accept_bounds:
                vm_trailing_zeros = _pow5_factor(mv - _U1 - mm_shift) >= q
            elif _pow5_factor(mv + _U2) >= q:
                vp -= _U1
    else:
        q = ((-e2 * 732923) >> 20) - (1 if -e2 > 1 else 0)
        e10 = q + e2
        i = -e2 - q
        k = _pow5_bits(i) - _POW5_BITCOUNT
        j = q - k
        vp, vr, vm = _mul_shift_all(m2, _POW5_SPLIT, i, j, mm_shift)
        if q <= 1:
            vr_trailing_zeros = True
            if accept_bounds:
                vm_trailing_zeros = mm_shift == _U1
            else:
                vp -= _U1
        elif q < 63:
            vr_trailing_zeros = (mv & ((_U1 << np.uint64(q)) - _U1)) == _U0
    removed = 0
    last_removed = _U0
    if vm_trailing_zeros or vr_trailing_zeros:
        while vp // _U10 > vm // _U10:
            vm_trailing_zeros = vm_trailing_zeros and vm % _U10 == _U0
            vr_trailing_zeros = vr_trailing_zeros and last_removed == _U0
            last_removed = vr % _U10
            vr, vp, vm = vr // _U10, vp // _U10, vm // _U10
            removed += 1
        if vm_trailing_zeros:
            while vm % _U10 == _U0:
                vr_trailing_zeros = vr_trailing_zeros and last_removed == _U0
                last_removed = vr % _U10
                vr, vp, vm = vr // _U10, vp // _U10, vm // _U10
                removed += 1
        if vr_trailing_zeros and last_removed == _U5 and vr % _U2 == _U0:
            last_removed = _U4                # round half to even
        up = (vr == vm and (not accept_bounds or not vm_trailing_zeros)) or last_removed >= _U5
    else:
        up = False
        if vp // _U100 > vm // _U100:
            up = vr % _U100 >= np.uint64(50)
            vr, vp, vm = vr // _U100, vp // _U100, vm // _U100
            removed += 2
        while vp // _U10 > vm // _U10:
            up = vr % _U10 >= _U5
            vr, vp, vm = vr // _U10, vp // _U10, vm // _U10
            removed += 1
        up = up or vr == vm
    digits = vr + (_U1 if up else _U0)
    e10 += removed
    while digits % _U10 == _U0:
        digits //= _U10
        e10 += 1
    return digits, e10


@_helper
def _digit_count(value):
    """Decimal digits of a uint64 ``value`` (1..20; 0 has one)."""
    if value < _POW10[8]:
        if value < _POW10[4]:
            return 1 + (value >= _POW10[1]) + (value >= _POW10[2]) + (value >= _POW10[3])
        return 5 + (value >= _POW10[5]) + (value >= _POW10[6]) + (value >= _POW10[7])
    if value < _POW10[16]:
        if value < _POW10[12]:
            return 9 + (value >= _POW10[9]) + (value >= _POW10[10]) + (value >= _POW10[11])
        return 13 + (value >= _POW10[13]) + (value >= _POW10[14]) + (value >= _POW10[15])
    return 17 + (value >= _POW10[17]) + (value >= _POW10[18]) + (value >= _POW10[19])


@_helper
def _emit(out, end, value):
    """Write the low digits of ``value`` (< 10**8) two at a time so that they end at
    ``out[end - 1]``, stopping before ``value`` is used up; returns where they begin."""
    while value >= 100:
        pair = 2 * (value % 100)
        value //= 100
        end -= 2
        out[_at(end)] = _DIGIT_PAIRS[_at(pair)]
        out[_at(end + 1)] = _DIGIT_PAIRS[_at(pair + 1)]
    if value >= 10:
        end -= 2
        out[_at(end)] = _DIGIT_PAIRS[_at(2 * value)]
        out[_at(end + 1)] = _DIGIT_PAIRS[_at(2 * value + 1)]
    else:
        end -= 1
        out[_at(end)] = _ASCII_ZERO + value
    return end


@_helper
def _put_digits(out, pos, digits, count, point):
    """Write the ``count`` decimal digits of ``digits`` from ``out[pos]``, with a point
    after the first ``point`` of them if ``0 < point < count``; returns the end."""
    inside = 0 < point < count
    start = pos + 1 if inside else pos
    end = start + count
    at = end
    for _ in range((count - 1) // 8):           # eight digits at a time, zeros included
        low = np.uint32(digits % _POW10[8])
        digits //= _POW10[8]
        for _ in range(4):
            pair = 2 * (low % 100)
            low //= 100
            at -= 2
            out[_at(at)] = _DIGIT_PAIRS[_at(pair)]
            out[_at(at + 1)] = _DIGIT_PAIRS[_at(pair + 1)]
    _emit(out, at, np.uint32(digits))
    if inside:
        for k in range(point):
            out[_at(pos + k)] = out[_at(pos + k + 1)]
        out[_at(pos + point)] = _POINT
    return end


@_helper
def _put_zeros(out, pos, count):
    for k in range(count):
        out[_at(pos + k)] = _ASCII_ZERO
    return pos + count


@_helper
def _write_float(bits, out, pos):
    """Write the cell text of the finite float64 whose bits are ``bits`` (uint64) from
    ``out[pos]`` (module docstring); returns the end position."""
    if bits & _SIGN_BIT:
        out[_at(pos)] = _MINUS
        pos += 1
    magnitude_bits = bits & ~_SIGN_BIT
    if magnitude_bits == _U0:
        out[_at(pos)] = _ASCII_ZERO
        return pos + 1
    digits, e10 = _shortest(magnitude_bits)
    count = _digit_count(digits)
    exponent = e10 + count - 1
    if POSITIONAL_LOW <= exponent <= POSITIONAL_HIGH:
        point = exponent + 1
        if point <= 0:
            out[_at(pos)] = _ASCII_ZERO
            out[_at(pos + 1)] = _POINT
            pos = _put_zeros(out, pos + 2, -point)
            return _put_digits(out, pos, digits, count, 0)
        if point < count:
            return _put_digits(out, pos, digits, count, point)
        pos = _put_digits(out, pos, digits, count, 0)
        return _put_zeros(out, pos, point - count)
    pos = _put_digits(out, pos, digits, count, 1)
    out[_at(pos)] = _E
    out[_at(pos + 1)] = _PLUS if exponent >= 0 else _MINUS
    power = np.uint64(abs(exponent))
    width = 1 if power < _U10 else (2 if power < _U100 else 3)
    return _put_digits(out, pos + 2, power, width, 0)


@_helper
def _write_int(value, out, pos):
    """Write an int64 as decimal text from ``out[pos]``; returns the end position."""
    if value < 0:
        out[_at(pos)] = _MINUS
        pos += 1
        magnitude = np.uint64(-(value + 1)) + _U1     # also for the smallest int64
    else:
        magnitude = np.uint64(value)
    return _put_digits(out, pos, magnitude, _digit_count(magnitude), 0)


@njit(cache=True, nogil=True)
def format_rows(floats, ints, kinds, index, out):
    """CSV rows of a numeric table into ``out``; returns the number of bytes written.

    Parameters
    ----------
    floats : ndarray, shape (rows, float columns), uint64
        The float columns' float64 values as bits (``values.view(np.uint64)``); a
        non-finite value is an empty cell.
    ints : ndarray, shape (rows, integer columns), int64
        The integer columns.
    kinds, index : ndarray, shape (columns,), int64
        Column ``c`` is ``floats[:, index[c]]`` if ``kinds[c]`` is :data:`FLOAT_COLUMN`,
        else ``ints[:, index[c]]``.
    out : ndarray, shape (>= rows * columns * CELL_BYTES,), uint8
        Filled with the rows, each ending in a line feed.
    """
    rows = max(floats.shape[0], ints.shape[0])
    pos = 0
    for r in range(rows):
        for c in range(kinds.shape[0]):
            if c:
                out[_at(pos)] = _COMMA
                pos += 1
            if kinds[_at(c)] == FLOAT_COLUMN:
                bits = floats[_at(r), _at(index[_at(c)])]
                if bits & _EXPONENT_BITS != _EXPONENT_BITS:
                    pos = _write_float(bits, out, pos)
            else:
                pos = _write_int(ints[_at(r), _at(index[_at(c)])], out, pos)
        out[_at(pos)] = _NEWLINE
        pos += 1
    return pos
