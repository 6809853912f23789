"""The text of an identification: the table of estimates, the correlation matrix, the fit
per channel and the warnings, as Markdown (``--report``) and plain lines (the terminal);
the fitted config's YAML.  Columns and their meaning: docs/identification.md, "Output".
"""

from __future__ import annotations

import math
from typing import Sequence

from ..io.config import render_config_yaml
from ..io.markdown import fmt, table
from .data import CHANNELS
from .fit import CONFIDENCE, FitResult

#: Columns of the table of estimates.
ESTIMATE_HEADER = ("quantity", "unit", "initial", "fitted", "std. error",
                   f"{CONFIDENCE:.0%} interval", "change")
#: Significant digits of the estimates in the tables.
DIGITS = 6


def _change(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value * 100:+.2f} %"


def estimate_rows(result: FitResult) -> list[tuple[str, ...]]:
    """One row per estimate (:data:`ESTIMATE_HEADER`)."""
    return [(e.name, e.unit or "-", fmt(e.initial, DIGITS), fmt(e.fitted, DIGITS),
             fmt(e.stderr, 3), f"[{fmt(e.low, DIGITS)}, {fmt(e.high, DIGITS)}]",
             _change(e.change)) for e in result.estimates]


def fit_rows(result: FitResult) -> list[tuple[str, str, str, str]]:
    """Per channel: name, noise level, fit on the estimation and the validation run (%)."""
    rows = []
    for channel in CHANNELS:
        if channel not in result.fit:
            continue
        validation = (result.validation or {}).get(channel, math.nan)
        rows.append((channel, fmt(result.sigma[channel]), f"{result.fit[channel]:.2f}",
                     "-" if not math.isfinite(validation) else f"{validation:.2f}"))
    return rows


def correlation_rows(result: FitResult) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the correlation matrix."""
    names = [e.name for e in result.estimates]
    rows = [[name] + [f"{result.correlation[i, j]:+.3f}" for j in range(len(names))]
            for i, name in enumerate(names)]
    return [""] + names, rows


def markdown_report(result: FitResult, run: str, config: str, keys: Sequence[str],
                    validation: str | None, figure: str | None) -> str:
    """The ``--report`` document."""
    header, rows = correlation_rows(result)
    lines = [f"# Identification of {run}", "",
             f"Base config `{config}`; fitted keys: {', '.join(f'`{k}`' for k in keys)}; "
             f"{result.evaluations} simulations and {result.jacobians} batched Jacobians; "
             f"reduced chi-square {result.scale:.4g} (the covariance is scaled by it); "
             f"`actuator.delay_ticks` {result.delay_ticks}; stopped: {result.message}", "",
             "## Estimates", "", table(ESTIMATE_HEADER, estimate_rows(result), "llrrrrr"), "",
             "## Correlation", "", table(header, rows), "",
             "## Fit per channel, (1 - NRMSE) x 100", "",
             table(("channel", "noise level (SI)", "estimation %",
                    f"validation % ({validation})" if validation else "validation %"),
                   fit_rows(result)), ""]
    lines += ["## Warnings", ""] + ([f"- {w}" for w in result.warnings] or ["None."]) + [""]
    if result.notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in result.notes] + [""]
    if figure:
        lines += ["## Measured against fitted", "", f"![measured against fitted]({figure})",
                  ""]
    return "\n".join(lines)


def terminal_lines(result: FitResult) -> list[str]:
    """The table, the fit per channel and the warnings as plain lines."""
    rows = [ESTIMATE_HEADER] + [tuple(r) for r in estimate_rows(result)]
    widths = [max(len(r[k]) for r in rows) for k in range(len(ESTIMATE_HEADER))]
    lines = ["  ".join(c.ljust(w) if k < 2 else c.rjust(w)
                       for k, (c, w) in enumerate(zip(r, widths))) for r in rows]
    names = [e.name for e in result.estimates]
    lines.append("correlation:")
    for i, name in enumerate(names):
        values = " ".join(f"{result.correlation[i, j]:+.3f}" for j in range(len(names)))
        lines.append(f"  {name:<24} {values}")
    for channel, sigma, fit, validation in fit_rows(result):
        lines.append(f"fit {channel}: {fit} % (validation {validation} %), noise level "
                     f"{sigma}")
    return lines


def fitted_yaml(result: FitResult, run: str, config: str) -> str:
    """The fitted config: every key of the base config, the fitted ones replaced."""
    changed = ", ".join(e.name for e in result.estimates if not e.name.startswith("offset."))
    return render_config_yaml(result.params, header=(
        f"viscobeam_ros model parameters (SI units) identified from {run}",
        f"by 'viscobeam identify' from the base config {config}: fitted {changed}",
        "(the estimates and their intervals: the --report of that run).",
        "Loads with --config and as the simulator's config_file."))
