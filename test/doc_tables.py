"""Freshness checks of generated documents that hold on any machine.

A generated table (docs/validation.md, docs/paper-notes.md, docs/control.md, ...) is computed
with floating point, whose last bits differ between CPUs, vector widths and BLAS kernels.  A
document is fresh when every line the generator writes now has a line in the document with the
same text between its numbers (the *skeleton*) and every number within a tolerance of the
number there; never when the digits are equal, which would compare digits written on another
machine.

A number's tolerance is ``atol + rtol * max(|a|, |b|)`` plus one unit of the last printed digit
of the coarser of the two (printing rounds, and ``%g`` drops trailing zeros, so ``2`` and
``1.99`` may be the same value printed to three digits).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Sequence

#: A printed number: optional sign, digits with an optional point, optional exponent.
NUMBER = re.compile(r"[+-]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?")


#: Relative slack on the bound itself: 2 - 1.99 is 0.01000000000000001 in binary.
EDGE = 1e-9


def split_numbers(line: str) -> tuple[str, list[str]]:
    """The skeleton of ``line`` (each number replaced by ``#``) and its numbers as printed."""
    return NUMBER.sub("#", line), NUMBER.findall(line)


def printed_unit(token: str) -> float:
    """One unit of the last digit ``token`` was printed with (0 for an integer)."""
    mantissa, _, exponent = token.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    if not decimals and not exponent:
        return 0.0
    return 10.0 ** (int(exponent or 0) - decimals)


def numbers_close(a: str, b: str, rtol: float, atol: float) -> bool:
    """Whether the printed numbers ``a`` and ``b`` agree within the module's tolerance."""
    x, y = float(a), float(b)
    if not (math.isfinite(x) and math.isfinite(y)):
        return a == b
    allowed = atol + rtol * max(abs(x), abs(y)) + max(printed_unit(a), printed_unit(b))
    return abs(x - y) <= allowed * (1.0 + EDGE)


def line_matches(expected: str, found: str, rtol: float, atol: float) -> bool:
    """Whether a document line ``found`` is ``expected`` up to the numbers' tolerance."""
    skeleton, numbers = split_numbers(expected)
    other_skeleton, others = split_numbers(found)
    return skeleton == other_skeleton and all(
        numbers_close(a, b, rtol, atol) for a, b in zip(numbers, others))


def stale_lines(expected: Iterable[str], text: str, rtol: float, atol: float = 0.0,
                close: Callable[[str, str], bool] | None = None) -> list[str]:
    """The lines of ``expected`` that ``text`` does not carry (empty: the document is fresh).

    Parameters
    ----------
    expected : iterable of str
        Lines as the generator writes them now.
    text : str
        The document.
    rtol, atol : float
        Relative and absolute tolerance of every number.
    close : callable, optional
        ``close(expected_line, document_line)`` replacing :func:`line_matches` (for tables
        whose columns have tolerances of their own).

    Returns
    -------
    list of str
        Each missing line, with the document's line of the same skeleton if there is one.
    """
    lines = text.splitlines()
    by_skeleton: dict[str, list[str]] = {}
    for line in lines:
        by_skeleton.setdefault(split_numbers(line)[0], []).append(line)
    match = close or (lambda e, f: line_matches(e, f, rtol, atol))
    missing = []
    for line in expected:
        if not line.strip():
            continue
        candidates = by_skeleton.get(split_numbers(line)[0], [])
        if not any(match(line, found) for found in candidates):
            nearest = f"\n   the document has: {candidates[0]}" if candidates else \
                "\n   the document has no line of this form"
            missing.append(f"{line}{nearest}")
    return missing


def fragment_present(fragment: str, text: str, rtol: float, atol: float = 0.0) -> bool:
    """Whether ``text`` contains ``fragment`` up to the numbers' tolerance (anywhere in it,
    not only as whole lines)."""
    skeleton, numbers = split_numbers(fragment)
    pattern = "".join(re.escape(part) if part != "#" else f"({NUMBER.pattern})"
                      for part in re.split("(#)", skeleton))
    return any(all(numbers_close(a, b, rtol, atol) for a, b in zip(numbers, match.groups()))
               for match in re.finditer(pattern, text))


def assert_fresh(expected: str | Sequence[str], text: str, hint: str, rtol: float,
                 atol: float = 0.0,
                 close: Callable[[str, str], bool] | None = None) -> None:
    """Assert that ``text`` carries every line of ``expected`` (see :func:`stale_lines`).

    ``hint`` says how to regenerate the document; it is part of the failure message.
    """
    lines = expected.splitlines() if isinstance(expected, str) else list(expected)
    missing = stale_lines(lines, text, rtol, atol, close)
    assert not missing, f"stale ({hint}); missing:\n" + "\n".join(missing)
