"""The open-loop inputs of ``viscobeam simulate`` and ``sweep``: a torque pulse, a voltage
square wave, a voltage table, a prescribed hub-angle profile (the options and their parsing).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

import numpy as np

from ..io.tables import read_voltage_table
from ..model.limits import MAX_RATE, MAX_TORQUE, MAX_VOLTAGE
from ..sim.signals import InputError, SpinUpProfile, TorquePulse, VoltageSquare
from .base import CliError
from .options import MAX_DURATION, parse_number
from .outputs import fmt


def number_pair(first: str, second: str, example: str, bound: float,
                unit: str = "") -> Callable[[str], tuple[float, float]]:
    """argparse type for ``FIRST,SECOND``: a number within ``[-bound, bound] unit`` and a
    time within ``(0, MAX_DURATION]`` s.

    Parameters
    ----------
    first, second : str
        Names of the two numbers for messages (``"AMP"``, ``"WIDTH"``).
    example : str
        A valid value shown when the form is wrong.
    bound : float
        Largest magnitude of the first number.
    unit : str
        Unit of the first number.
    """
    def parse(text: str) -> tuple[float, float]:
        parts = text.split(",")
        if len(parts) != 2 or not all(p.strip() for p in parts):
            raise argparse.ArgumentTypeError(
                f"expected {first},{second} (two numbers separated by a comma, e.g. "
                f"{example}), got {text!r}")
        return (parse_number(parts[0], first, -bound, bound, unit),
                parse_number(parts[1], second, 0.0, MAX_DURATION, "s", low_open=True))
    parse.__name__ = f"{first},{second}"
    return parse


#: Prescribed hub-motion profiles of ``--hub-angle-profile NAME:ARGS``.
HUB_PROFILES = ("spinup",)


def add_input_options(parser: argparse.ArgumentParser) -> None:
    """Add the open-loop inputs, exactly one required: ``--torque-pulse``,
    ``--voltage-square``, ``--voltage-csv``, ``--hub-angle-profile`` (see
    :func:`input_signal`)."""
    group = parser.add_argument_group(
        "input (exactly one)",
        "A torque pulse drives the beam and hub alone (drive 'torque', paper Section 5); a "
        "voltage drives the coupled DC-motor model (drive 'motor'); a hub-angle profile "
        "prescribes the hub motion (drive 'prescribed').  Inputs are sampled at the start "
        "of each step and held over it (a profile as its mean acceleration over the step, "
        "so the hub rate is exact at every step).")
    inputs = group.add_mutually_exclusive_group(required=True)
    add_open_loop_inputs(inputs)


def add_open_loop_inputs(inputs) -> None:
    """Add the four open-loop input options to a (mutually exclusive) group."""
    inputs.add_argument("--torque-pulse", metavar="AMP,WIDTH",
                        type=number_pair("AMP", "WIDTH", "0.55,2", MAX_TORQUE, "N m"),
                        help="hub torque AMP (N m) for 0 <= t < WIDTH (s), then zero")
    inputs.add_argument("--voltage-square", metavar="AMP,HALF_PERIOD",
                        type=number_pair("AMP", "HALF_PERIOD", "6,0.5", MAX_VOLTAGE,
                                         "V"),
                        help="armature voltage +AMP (V) for HALF_PERIOD (s), then -AMP, "
                             "repeating")
    inputs.add_argument("--voltage-csv", metavar="FILE", type=Path,
                        help="piecewise-constant voltage from a CSV with header columns "
                             "t (s) and voltage (V)")
    inputs.add_argument("--hub-angle-profile", metavar="spinup:OMEGA,T", type=hub_profile,
                        help="prescribe the hub motion instead (drive 'prescribed'; the "
                             "hub_torque column is the torque it needs): spinup:OMEGA,T is "
                             "the spin-up of Kane, Ryan & Banerjee (1987), theta(t) = "
                             "(OMEGA/T)[t^2/2 + (T/2pi)^2 (cos(2pi t/T) - 1)] for t <= T, "
                             "then OMEGA (t - T/2): rate OMEGA (rad/s) reached smoothly in "
                             "T (s), e.g. spinup:6,15")


def hub_profile(text: str) -> SpinUpProfile:
    """argparse type for ``--hub-angle-profile``: ``spinup:OMEGA,T``.

    ``OMEGA`` is the final hub rate (rad/s, at most :data:`MAX_RATE` in magnitude, negative
    turns the other way) and ``T`` the spin-up time (s, > 0, at most :data:`MAX_DURATION`).

    Raises
    ------
    argparse.ArgumentTypeError
        For an unknown profile name or a malformed or out-of-range value.
    """
    name, sep, rest = text.partition(":")
    name = name.strip().lower()
    if not sep or name not in HUB_PROFILES:
        known = ", ".join(f"{p}:OMEGA,T" for p in HUB_PROFILES)
        raise argparse.ArgumentTypeError(f"expected a profile of the form {known} (e.g. "
                                         f"spinup:6,15), got {text!r}")
    parts = rest.split(",")
    if len(parts) != 2 or not all(part.strip() for part in parts):
        raise argparse.ArgumentTypeError(f"expected spinup:OMEGA,T (two numbers separated "
                                         f"by a comma, e.g. spinup:6,15), got {text!r}")
    return SpinUpProfile(parse_number(parts[0], "OMEGA", -MAX_RATE, MAX_RATE, "rad/s"),
                         parse_number(parts[1], "T", 0.0, MAX_DURATION, "s", low_open=True))


def input_signal(args: argparse.Namespace):
    """The open-loop input selected by :func:`add_input_options` (drive: ``signal.drive``);
    ``None`` if none was given.

    Raises
    ------
    CliError
        If the ``--voltage-csv`` file cannot be read or is not a voltage table, or its
        voltages or times are beyond :data:`MAX_VOLTAGE` / :data:`MAX_DURATION`.
    """
    if args.hub_angle_profile is not None:
        return args.hub_angle_profile
    if args.torque_pulse is not None:
        return TorquePulse(*args.torque_pulse)
    if args.voltage_square is not None:
        return VoltageSquare(*args.voltage_square)
    if args.voltage_csv is None:
        return None
    try:
        table = read_voltage_table(args.voltage_csv)
    except InputError as exc:
        message = str(exc)
        if str(args.voltage_csv) not in message:
            message = f"voltage file {args.voltage_csv}: {message}"
        raise CliError(f"argument --voltage-csv: {message}") from None
    worst = float(np.max(np.abs(table.voltage)))
    if worst > MAX_VOLTAGE:
        raise CliError(f"argument --voltage-csv: voltage file {args.voltage_csv}: a voltage of "
                       f"{fmt(worst)} V; at most {fmt(MAX_VOLTAGE)} V in magnitude")
    if table.times[0] < -MAX_DURATION or table.times[-1] > MAX_DURATION:
        raise CliError(f"argument --voltage-csv: voltage file {args.voltage_csv}: times must "
                       f"be within [-{MAX_DURATION:g}, {MAX_DURATION:g}] s")
    return table
