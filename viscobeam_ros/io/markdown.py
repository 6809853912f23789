"""Markdown tables and compact numbers for the generated documents and the benchmarks."""

from __future__ import annotations

import math
from typing import Iterable, Sequence


def table(header: Sequence[str], rows: Iterable[Sequence[object]],
          align: str | None = None) -> str:
    """A GitHub Markdown table; ``align`` is one character per column, ``l`` or ``r``
    (default: the first column left, the others right)."""
    header = [str(h) for h in header]
    align = align or "l" + "r" * (len(header) - 1)
    rule = ["---:" if a == "r" else ":---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(rule) + " |"]
    for row in rows:
        lines.append("| " + " | ".join(str(c) for c in row) + " |")
    return "\n".join(lines)


#: Magnitudes printed in positional notation by :func:`fmt`; outside, with an exponent.
POSITIONAL = (1e-3, 1e5)


def fmt(value: float | None, digits: int = 3) -> str:
    """Compact number: ``1.23e-05``, ``0.0123``, ``123``; ``-`` for None or NaN."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if value == 0:
        return "0"
    if POSITIONAL[0] <= abs(value) < POSITIONAL[1]:
        return f"{value:.{digits}g}"
    return f"{value:.{max(digits - 1, 0)}e}"
