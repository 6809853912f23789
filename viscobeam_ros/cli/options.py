"""What the ``viscobeam`` subcommands share for their options: the bounds of every number, the
argparse types that check them, the model (``--config``, ``--set``), design, target and
residual-window options.  The physical bounds are the ROS parameters' too (model/limits.py).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Callable

from ..errors import ConfigError
from ..control.closed_loop import DEFAULT_SETTLING_BAND
from ..control.shaping import MAX_TOLERANCE, shaper_for_model
from ..io.config import load_config, parse_overrides
from ..model.limits import MAX_ANGLE, MAX_RATE, MAX_SUBSTEPS
from ..model.parameters import ArmParameters, ParameterError
from .base import CliError
from .outputs import fmt, warn


#: Default step of ``simulate`` and of nothing else, s.
DEFAULT_DT = 1e-3

# -- bounds of the options: every subcommand takes its limits from here -------------------
#: Shortest step or sample time (``--dt``), s: 1 ns, the resolution of ROS time stamps.
MIN_STEP = 1e-9
#: Longest step or sample time, s: a step of 1 s already passes over every flexible mode of
#: an arm of the model's scale (the default arm's first mode: 0.2 s period).
MAX_STEP = 1.0
#: Longest simulated time of one run (``--duration``, profile times), s (11.6 days); the
#: memory of the recorded run (:data:`MAX_RESULT_BYTES`) usually bounds it first.
MAX_DURATION = 1e6
#: Largest memory a recorded run may need (states + CSV columns, float64), bytes.
MAX_RESULT_BYTES = 2 * 1024 ** 3


def add_model_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--config FILE`` and repeatable ``--set KEY=VALUE`` (see :func:`model_parameters`).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        A subcommand's parser.
    """
    group = parser.add_argument_group("model parameters")
    group.add_argument("--config", metavar="FILE", type=Path,
                       help="YAML parameter file (default: built-in defaults, the paper's "
                            "Table 1; template: config/default.yaml)")
    group.add_argument("--set", metavar="KEY=VALUE", dest="overrides", action="append",
                       default=[], type=override_item,
                       help="override one parameter after --config, e.g. "
                            "beam.viscosity=0 or beam.segments=16 (repeatable)")


def model_parameters(args: argparse.Namespace) -> ArmParameters:
    """Parameters from ``args.config`` and ``args.overrides`` (later ``--set`` wins).

    Raises
    ------
    CliError
        For a missing or unreadable config file, bad YAML, an unknown key or a bad value;
        the message names the file or the ``--set`` item.
    """
    try:
        params = load_config(args.config)
    except (ParameterError, ConfigError) as exc:
        message = str(exc)
        if str(args.config) not in message:
            message = f"config file {args.config}: {message}"
        raise CliError(message) from None
    for item in args.overrides:  # one at a time, so the message names the bad item
        try:
            params = params.with_values(parse_overrides([item]))
        except ParameterError as exc:
            raise CliError(f"argument --set {item}: {exc}") from None
    return params


def override_item(text: str) -> str:
    """argparse type of ``--set``: ``KEY=VALUE`` with a non-empty key."""
    key, sep, _ = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. beam.viscosity=0), "
                                         f"got {text!r}")
    return text


def range_text(low: float, high: float, unit: str = "", low_open: bool = False,
               high_open: bool = False) -> str:
    """The allowed range in words, e.g. ``> 0 and <= 1e+06 s`` (infinite ends left out)."""
    parts = []
    if math.isfinite(low):
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if math.isfinite(high):
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    text = " and ".join(parts) or "finite"
    return f"{text} {unit}" if unit else text


def parse_number(text: str, what: str = "value", low: float = -math.inf,
                 high: float = math.inf, unit: str = "", low_open: bool = False,
                 high_open: bool = False) -> float:
    """A finite float within ``[low, high]`` (ends open as flagged).

    Raises
    ------
    argparse.ArgumentTypeError
        One line naming ``what``, the text and the allowed range.
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{what} must be a finite number, got {text!r}")
    if (value < low or value > high or (low_open and value == low)
            or (high_open and value == high)):
        raise argparse.ArgumentTypeError(
            f"{what} must be {range_text(low, high, unit, low_open, high_open)}, got {text!r}")
    return value


def number(low: float, high: float, unit: str = "", low_open: bool = False,
           high_open: bool = False) -> Callable[[str], float]:
    """argparse type: a finite float within the range (see :func:`parse_number`)."""
    def parse(text: str) -> float:
        return parse_number(text, "value", low, high, unit, low_open, high_open)
    parse.__name__ = "number"
    return parse


def integer(low: int, high: int) -> Callable[[str], int]:
    """argparse type: an integer within ``[low, high]``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low} and <= {high}, "
                                             f"got {text!r}")
        return value
    parse.__name__ = "integer"
    return parse


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _int_at_least(text, 0)


def _int_at_least(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
    return value


#: argparse type of a run's ``--duration``, s.
duration_type = number(0.0, MAX_DURATION, "s", low_open=True)
#: argparse type of a step or sample time ``--dt``, s.
step_type = number(MIN_STEP, MAX_STEP, "s")
#: argparse type of a hub-angle reference, rad.
angle_type = number(-MAX_ANGLE, MAX_ANGLE, "rad")
#: argparse type of a hub rate, rad/s.
rate_type = number(-MAX_RATE, MAX_RATE, "rad/s")
#: argparse type of ``--substeps``.
substeps_type = integer(1, MAX_SUBSTEPS)


def run_steps(args: argparse.Namespace, row_bytes: int) -> int:
    """Steps of ``args.duration`` at ``args.dt``, checked against the memory of the run.

    Parameters
    ----------
    args : argparse.Namespace
        With ``duration`` and ``dt`` (s).
    row_bytes : int
        Bytes the recorded run keeps per step.

    Raises
    ------
    CliError
        If the run would need more than :data:`MAX_RESULT_BYTES`, or is shorter than one
        step.  A duration that is not a multiple of the step is a warning.
    """
    duration, dt = args.duration, args.dt
    steps = duration / dt
    if not (steps + 1) * row_bytes <= MAX_RESULT_BYTES:
        raise CliError(f"argument --duration: {steps:.3g} steps of {fmt(dt)} s would need "
                       f"{(steps + 1) * row_bytes / 1e9:.3g} GB for the recorded run "
                       f"(limit {MAX_RESULT_BYTES / 1e9:.1f} GB); shorten --duration or "
                       f"increase --dt")
    n_steps = int(round(steps))
    if n_steps < 1:
        raise CliError(f"argument --duration: {fmt(duration)} s is shorter than one step "
                       f"(--dt {fmt(dt)} s)")
    if abs(n_steps * dt - duration) > 1e-9 * max(duration, dt):
        warn(args, f"duration {fmt(duration)} s is not a multiple of dt = {fmt(dt)} s; "
                   f"running {n_steps} steps to t = {fmt(n_steps * dt)} s")
    return n_steps


def add_design_option(group) -> None:
    """Add repeatable ``--design NAME=VALUE`` (see :func:`design_values`)."""
    group.add_argument("--design", metavar="NAME=VALUE", dest="design", action="append",
                       default=[],
                       help="design parameter of the controller, e.g. kp=5 or "
                            "tip_weight=1e5 or rate_hz=200 (repeatable; names and defaults: "
                            "viscobeam_ros.control.design.PDDesign / LQGDesign, docs/control.md)")


def design_values(args: argparse.Namespace) -> dict:
    """``{name: value}`` of the ``--design`` items (names are checked by the design).

    Raises
    ------
    CliError
        For an item that is not ``NAME=VALUE``.
    """
    values = {}
    for item in args.design:
        try:
            values.update(parse_overrides([item]))
        except ParameterError as exc:
            raise CliError(f"argument --design: {exc}") from None
    return values


def add_target_option(group, required: bool) -> None:
    """Add ``--target ANGLE``, the hub-angle reference of a closed-loop manoeuvre."""
    group.add_argument("--target", metavar="ANGLE", type=angle_type, required=required,
                       help="hub-angle reference from t = 0, rad (the arm starts at rest at 0)")


def add_window_options(group) -> None:
    """Add ``--residual-from T0`` and ``--band FRACTION`` (see :func:`residual_window`)."""
    group.add_argument("--residual-from", metavar="T0", type=number(0.0, MAX_DURATION, "s"),
                       help="start of the residual-vibration window, s (default: half the "
                            "duration)")
    group.add_argument("--band", metavar="FRACTION",
                       type=number(0.0, 1.0, low_open=True, high_open=True),
                       default=DEFAULT_SETTLING_BAND,
                       help="settling band, fraction of the step, in (0, 1) (default "
                            "%(default)g)")


def residual_window(args: argparse.Namespace) -> float:
    """Start of the residual-vibration window (s), ``--residual-from`` or half of
    ``--duration``, checked to lie within the run; a ``--target`` of 0 rad is refused.

    Raises
    ------
    CliError
        For a window outside ``[0, duration)`` or a zero step.
    """
    if getattr(args, "target", None) == 0.0:
        raise CliError("argument --target: must differ from the initial hub angle 0 rad")
    residual_from = args.duration / 2 if args.residual_from is None else args.residual_from
    if not 0.0 <= residual_from < args.duration:
        raise CliError(f"argument --residual-from: {residual_from:g} s is not within the run "
                       f"[0, {args.duration:g}) s")
    return residual_from


def tolerance_type(text: str) -> float:
    """argparse type of ``--tolerance``/``--shaper-tolerance``: a vibration tolerance."""
    return parse_number(text, "tolerance", 0.0, MAX_TOLERANCE, low_open=True)


def model_shaper(params: ArmParameters, kind: str, modes: str, tolerance: float,
                 option: str):
    """The input shaper ``kind`` on the model's modes ``modes`` (``"1,2"``), or ``None``.

    Raises
    ------
    CliError
        For a mode the model lacks or a design outside a formula's range (one line naming
        ``option``).
    """
    try:
        return shaper_for_model(params, kind, modes, tolerance)
    except ParameterError as exc:
        raise CliError(f"argument {option}: {exc}") from None
