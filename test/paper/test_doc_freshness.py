"""The freshness comparison of generated documents (test/doc_tables.py) can fail: a number
moved beyond its tolerance, a changed text or a missing line is reported; a number within the
rounding of another machine is not."""

import pytest

from doc_tables import assert_fresh, fragment_present, numbers_close, printed_unit, stale_lines


@pytest.mark.parametrize("token, unit", [("2", 0.0), ("1.99", 1e-2), ("+1.40e-03", 1e-5),
                                         ("-0.00", 1e-2), ("135.257", 1e-3), ("7E+2", 100.0)])
def test_printed_unit(token, unit):
    assert printed_unit(token) == pytest.approx(unit, rel=1e-12)


def test_numbers_close_allows_rounding_and_the_last_digit_only():
    # one unit of the coarser number's last digit: 2 (printed %.3g) and 1.99 can be equal
    assert numbers_close("2", "1.99", 0.0, 0.0)
    assert not numbers_close("2", "1.98", 0.0, 0.0)
    assert numbers_close("1.40e-03", "1.35e-03", 0.0, 1e-3)
    assert not numbers_close("1.40e-03", "1.35e-03", 1e-3, 0.0)
    assert numbers_close("135.257", "135.2572", 1e-6, 0.0)
    assert not numbers_close("nan", "1", 1.0, 1.0) and numbers_close("inf", "inf", 0.0, 0.0)


DOC = """# A table

| PD | step | 1.381 s | 0.00874 % | 89.8 mm |
| LQG | step | 1.277 s | 3.66 % | 61 mm |
"""


def test_a_fresh_table_passes_within_tolerance():
    assert not stale_lines(["| PD | step | 1.3812 s | 0.008741 % | 89.81 mm |"], DOC, 1e-3)


def test_stale_numbers_text_or_lines_are_reported():
    moved = stale_lines(["| PD | step | 1.395 s | 0.00874 % | 89.8 mm |"], DOC, 1e-3)
    assert len(moved) == 1 and "the document has: | PD | step | 1.381 s" in moved[0]
    renamed = stale_lines(["| PD | steps | 1.381 s | 0.00874 % | 89.8 mm |"], DOC, 1e-3)
    assert "no line of this form" in renamed[0]
    with pytest.raises(AssertionError, match="regenerate it"):
        assert_fresh("| MPC | step | 1 s | 0 % | 1 mm |", DOC, "regenerate it", rtol=1e-3)


def test_fragments_are_found_inside_lines():
    text = "the free-hub model has a real root s = +120.84 1/s with the printed K."
    assert fragment_present("a real root s = +120.845 1/s", text, rtol=1e-4)
    assert not fragment_present("a real root s = +121.84 1/s", text, rtol=1e-4)
    assert not fragment_present("an imaginary root s = +120.84 1/s", text, rtol=1e-4)
