"""Tests of :mod:`viscobeam_ros.io.float_text`, the compiled CSV number formatter.

Two independent references: Python's ``repr`` (David Gay's correctly rounded shortest
decimal, a different algorithm from Ryu's), laid out by :func:`reference_cell`; and Arrow's
CSV writer (Google's double-conversion), byte for byte, for whole tables -- it wrote the
run tables before, so their layout is unchanged.  Every cell must also read back as the
same float64.
"""

import io
import math
import struct
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
import pytest
from hypothesis import given, settings, strategies as st

from viscobeam_ros.io import float_text, tables

#: Random bit patterns per run: every exponent is hit ~100 times, and 0.7 % of values take
#: Ryu's rare general path, ~1,400 of them.
RANDOM_VALUES = 200_000


def reference_cell(value: float) -> str:
    """The cell of a finite ``value`` from ``repr``'s digits (module docstring's layout)."""
    if value == 0:
        return "-0" if math.copysign(1.0, value) < 0 else "0"
    shortest = repr(abs(value))
    # the digits and the decimal exponent of the shortest decimal, from repr's text
    if "e" in shortest:
        significand, power = shortest.split("e")
        point_exponent, digits = int(power), significand.replace(".", "")
    else:
        whole, _, fraction = shortest.partition(".")
        if whole != "0":
            point_exponent, digits = len(whole) - 1, whole + fraction
        else:
            stripped = fraction.lstrip("0")
            point_exponent, digits = -(len(fraction) - len(stripped)) - 1, stripped
    digits = digits.rstrip("0")
    sign = "-" if value < 0 else ""
    if float_text.POSITIONAL_LOW <= point_exponent <= float_text.POSITIONAL_HIGH:
        point = point_exponent + 1
        if point <= 0:
            return f"{sign}0.{'0' * -point}{digits}"
        if point < len(digits):
            return f"{sign}{digits[:point]}.{digits[point:]}"
        return f"{sign}{digits}{'0' * (point - len(digits))}"
    tail = f".{digits[1:]}" if len(digits) > 1 else ""
    return f"{sign}{digits[0]}{tail}e{'+' if point_exponent >= 0 else '-'}{abs(point_exponent)}"


def cells(values) -> list[str]:
    """The compiled formatter's cells of a float column."""
    column = np.ascontiguousarray(np.asarray(values, dtype=float).reshape(-1, 1))
    out = np.empty(column.shape[0] * float_text.CELL_BYTES, dtype=np.uint8)
    size = float_text.format_rows(column.view(np.uint64), np.empty((0, 0), dtype=np.int64),
                                  np.array([float_text.FLOAT_COLUMN]), np.array([0]), out)
    return out[:size].tobytes().decode().split("\n")[:-1]


def arrow_text(columns: list[np.ndarray]) -> bytes:
    """Arrow's CSV rows of ``columns`` (non-finite floats as nulls, booleans as 0/1)."""
    fields = {}
    for k, a in enumerate(columns):
        if a.dtype.kind == "f":
            fields[str(k)] = pa.array(a, mask=~np.isfinite(a))
        else:
            fields[str(k)] = pa.array(a.astype(np.int64))
    sink = io.BytesIO()
    pa_csv.write_csv(pa.table(fields), sink,
                     pa_csv.WriteOptions(include_header=False, quoting_style="none"))
    return sink.getvalue()


EDGES = [0.0, -0.0, 1.0, -1.0, 0.1, 0.2, 0.3, 0.30000000000000004, 1 / 3, 2 / 3, math.pi,
         1e-6, 9.99999e-7, 1e-7, 1.5e-7, 0.00001, 999999999.0, 1e9, 9999999999.0, 1e10,
         1234567890.0, 12345678901.0, 2.0 ** 53, 2.0 ** 53 + 2, 2.0 ** 63, 1e15, 1e16, 1e22, 1e23,
         5e-324, -5e-324, 1e-323, 2.2250738585072009e-308, 2.2250738585072014e-308,
         1.7976931348623157e308, -1.7976931348623157e308, 9007199254740993.0,
         0.001, 0.009000000000000001, 123.456, -2.5, 60.0, 59.999000000000002]


def test_edge_values_match_repr_and_read_back():
    got = cells(EDGES)
    assert got == [reference_cell(v) for v in EDGES]
    assert [float(c) for c in got] == EDGES
    assert [math.copysign(1, float(c)) for c in got] == [math.copysign(1, v) for v in EDGES]


def test_every_power_of_ten_and_of_two():
    values = [float(f"1e{k}") for k in range(-323, 309)] + [2.0 ** k for k in range(-1074, 1024)]
    values += [float(np.nextafter(v, math.inf)) for v in values] + [
        float(np.nextafter(v, 0)) for v in values]
    assert cells(values) == [reference_cell(v) for v in values]


def test_random_bit_patterns_match_repr():
    bits = np.random.default_rng(20261215).integers(0, 2 ** 64, RANDOM_VALUES, dtype=np.uint64)
    values = bits.view(np.float64)
    values = values[np.isfinite(values)]
    assert cells(values) == [reference_cell(v) for v in values.tolist()]


@settings(max_examples=2000, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_any_finite_float_reads_back_exactly_as_repr_says(value):
    (cell,) = cells([value])
    assert cell == reference_cell(value)
    assert struct.pack("<d", float(cell)) == struct.pack("<d", value)


def test_the_longest_cells_fit_their_bound():
    longest = [-1.2345678901234567e-300, -0.0000012345678901234567, -1234567890.1234567,
               np.iinfo(np.int64).min]
    for value in longest[:3]:
        assert len(cells([value])[0]) < float_text.CELL_BYTES
    ints = np.array([[np.iinfo(np.int64).min], [np.iinfo(np.int64).max], [0], [-7]])
    out = np.empty(ints.shape[0] * float_text.CELL_BYTES, dtype=np.uint8)
    size = float_text.format_rows(np.empty((0, 0), dtype=np.uint64), ints,
                                  np.array([float_text.INT_COLUMN]), np.array([0]), out)
    assert out[:size].tobytes().decode().split() == [str(v) for v in ints[:, 0]]


def test_tables_are_byte_for_byte_arrows():
    rng = np.random.default_rng(7)
    rows = 5000
    floats = rng.standard_normal(rows) * 10.0 ** rng.integers(-12, 14, rows)
    floats[::97] = np.nan
    floats[::389] = np.inf
    floats[5::389] = -np.inf
    columns = [np.arange(rows) * 1e-3, floats, rng.integers(-10 ** 12, 10 ** 12, rows),
               rng.standard_normal(rows) > 0, np.cumsum(rng.standard_normal(rows)) * 1e-4,
               rng.integers(0, 255, rows).astype(np.uint8), floats.astype(np.float32)]
    expected = arrow_text([c.astype(np.float64) if c.dtype == np.float32 else c
                           for c in columns])
    assert b"".join(tables._NumericRows().text(columns)) == expected
    with ThreadPoolExecutor(max_workers=1) as helper:      # two halves at once
        assert b"".join(tables._NumericRows(helper).text(columns)) == expected


def test_a_chunked_table_is_the_table_written_whole(tmp_path):
    t = np.arange(20_001) * 1e-3
    columns = {"t": t, "x": np.sin(t) * 1e-5, "n": np.arange(t.size), "ok": t > 3}
    whole, chunked = tmp_path / "whole.csv", tmp_path / "chunked.csv"
    tables.write_table(whole, columns)
    edges = [0, 1, 4096, 4097, 15_000, t.size]
    tables.write_table(chunked, ({k: v[a:b] for k, v in columns.items()}
                                 for a, b in zip(edges, edges[1:])))
    assert whole.read_bytes() == chunked.read_bytes()
    header, back = tables.read_table(whole)
    assert header == list(columns)
    np.testing.assert_array_equal(back[:, 1], columns["x"])     # exactly: shortest round trip


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_values_are_empty_cells(value):
    assert cells([1.0, value, 2.0]) == ["1", "", "2"]
