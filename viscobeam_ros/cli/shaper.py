"""``viscobeam shaper``: an input shaper's impulses, duration and insensitivity, and its
sensitivity curve, for the modes of a model (``--config``) or modes given by hand.

Formulas, sources and the controllers' use of them: docs/control.md, "Input shaping".
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..control.shaping import (DEFAULT_MODES, DEFAULT_TOLERANCE, SHAPER_TYPES,
                               ShaperMode, design, model_modes, parse_mode_numbers,
                               select_modes)
from ..model.parameters import ParameterError
from .base import CliError, Command, EXIT_OK
from .inputs import read_excitation_run
from .options import add_model_options, model_parameters, parse_number, tolerance_type
from .outputs import output_path, print_rows

#: Per cent per unit, for the printed tolerance and band widths.
PERCENT = 100.0


def mode_type(text: str) -> tuple[float, float]:
    """argparse type of ``--mode F_HZ,ZETA``: a frequency (Hz) and a damping ratio."""
    parts = text.split(",")
    if len(parts) != 2 or not all(p.strip() for p in parts):
        raise argparse.ArgumentTypeError(
            f"expected F_HZ,ZETA (a frequency in Hz and a damping ratio, e.g. 2.96,0.016), "
            f"got {text!r}")
    return parse_number(parts[0], "frequency"), parse_number(parts[1], "damping")


def _shaper_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--type", dest="kind", choices=SHAPER_TYPES[1:], required=True,
                        help="zv, zvd (Singer and Seering 1990), ei (extra-insensitive, "
                             "tolerance --tolerance) or ei2 (2-hump EI)")
    add_model_options(parser)
    modes = parser.add_argument_group("modes (from --config's model by default)")
    modes.add_argument("--modes", metavar="N[,N...]",
                       help=f"the model's flexible modes to cancel, 1-based (default "
                            f"{DEFAULT_MODES}: the first); one shaper per mode, convolved")
    modes.add_argument("--frf", metavar="RUN", type=Path,
                       help="the modes estimated from a recorded excitation run (a bag, an "
                            ".mcap or a simulate CSV), as viscobeam frf prints them; "
                            "--modes picks among them")
    modes.add_argument("--mode", metavar="F_HZ,ZETA", dest="hand_modes", action="append",
                       default=[], type=mode_type,
                       help="a mode given by hand: frequency (Hz) and damping ratio "
                            "(repeatable; instead of the model's)")
    parser.add_argument("--tolerance", metavar="V", type=tolerance_type,
                        default=DEFAULT_TOLERANCE,
                        help="vibration tolerance of EI and of the insensitivity band, "
                             "fraction of the unshaped vibration (default %(default)g)")
    parser.add_argument("--plot", metavar="FILE.png", type=Path,
                        help="draw the sensitivity curve (residual vibration against the "
                             "mode's frequency) to a PNG file")


def _modes(args: argparse.Namespace) -> list[ShaperMode]:
    """The design modes: ``--mode`` by hand, else ``--modes`` of the model."""
    if args.hand_modes:
        if args.modes is not None or args.config is not None or args.overrides or args.frf:
            raise CliError("argument --mode: modes given by hand take no --modes, --frf, "
                           "--config or --set")
        try:
            return [ShaperMode(f, z) for f, z in args.hand_modes]
        except ParameterError as exc:
            raise CliError(f"argument --mode: {exc}") from None
    try:
        numbers = parse_mode_numbers(DEFAULT_MODES if args.modes is None else args.modes)
    except ParameterError as exc:
        raise CliError(f"argument --modes: {exc}") from None
    if args.frf is not None:
        if args.config is not None or args.overrides:
            raise CliError("argument --frf: modes estimated from a run take no --config or "
                           "--set")
        available = _estimated_modes(args.frf, max(numbers))
    else:
        available = model_modes(model_parameters(args))
    try:
        return select_modes(available, numbers)
    except ParameterError as exc:
        raise CliError(f"argument --modes: {exc}".replace("the model has",
                       "the run shows" if args.frf is not None else "the model has")) from None


def _estimated_modes(run: Path, count: int) -> list[ShaperMode]:
    """The first ``count`` modes ``viscobeam frf`` estimates from ``run`` (fewer if the
    tip deflection's response shows fewer peaks)."""
    from ..control.frf import FrfError, estimated_modes
    voltage, channels, dt = read_excitation_run(run, "--frf")
    try:
        modes = estimated_modes(voltage, channels, dt, count)
        return [ShaperMode(m.frequency_hz, m.damping_ratio) for m in modes]
    except (FrfError, ParameterError) as exc:
        raise CliError(f"argument --frf: {run}: {exc}") from None


def run_shaper(args: argparse.Namespace) -> int:
    """``viscobeam shaper``: design, print, optionally plot.

    Raises
    ------
    CliError
        For a mode the model lacks, a non-positive frequency, a damping ratio outside
        [0, 1), a design outside a formula's range or a bad output path (status 2).
    """
    plot = output_path(args.plot, (".png",), "--plot")
    modes = _modes(args)
    try:
        shaper = design(args.kind, modes, args.tolerance)
    except ParameterError as exc:
        raise CliError(f"argument --type: {exc}") from None
    rows = [("shaper", f"{args.kind}, tolerance {PERCENT * shaper.tolerance:g} %"),
            ("modes", "; ".join(f"{m.frequency_hz:.6g} Hz, damping {m.damping:.4g}"
                                for m in modes)),
            ("impulses", f"{shaper.times.size} (time s: amplitude)"),
            *((f"  {k + 1}", f"{t:.6f}: {a:.6f}")
              for k, (t, a) in enumerate(zip(shaper.times, shaper.amplitudes))),
            ("duration", f"{shaper.duration:.6g} s ({shaper.duration * modes[0].frequency_hz:.3g}"
                         f" periods of the first mode)")]
    for k, mode in enumerate(modes, start=1):
        low, high = shaper.insensitivity(mode)
        rows.append((f"insensitivity {k}", _band_text(low, high, mode, shaper.tolerance)))
    if plot is not None:
        from ..viz.shaping import plot_sensitivity  # matplotlib: loaded only to draw
        try:
            plot_sensitivity(shaper, plot)
        except OSError as exc:
            raise CliError(f"argument --plot: cannot write {plot}: "
                           f"{exc.strerror or exc}") from None
        rows.append(("plot", str(plot)))
    print_rows(rows)
    return EXIT_OK


def _band_text(low: float, high: float, mode: ShaperMode, tolerance: float) -> str:
    """The band where the residual stays under ``tolerance``, in Hz and % of the mode."""
    under = f"residual <= {PERCENT * tolerance:g} %"
    if math.isnan(low) or math.isnan(high):  # no band, or an edge beyond the search
        return f"{under}: no closed band near {mode.frequency_hz:.4g} Hz"
    width = PERCENT * (high - low) / mode.frequency_hz
    return (f"{under} for {low:.5g} .. {high:.5g} Hz ({width:.4g} % of "
            f"{mode.frequency_hz:.4g} Hz)")


COMMAND = Command(
    "shaper",
    add_arguments=_shaper_arguments,
    description="Design an input shaper (ZV, ZVD, EI, 2-hump EI) for the flexible modes of "
                "the model (--config, --modes) or for modes given by hand (--mode): prints "
                "the impulses, the duration and the insensitivity (the band of mode "
                "frequencies where the residual vibration stays under --tolerance); "
                "optionally plots the sensitivity curve (--plot).",
    run=run_shaper)
