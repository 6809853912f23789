"""The open-loop inputs of ``viscobeam simulate`` and ``sweep``: a torque pulse, a voltage
square wave, a voltage table, a prescribed hub-angle profile, and the excitation signals
(chirp, PRBS, multisine on the voltage or the torque; docs/identification.md) (the options and
their parsing).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

import numpy as np

from ..io.tables import read_voltage_table
from ..model.limits import MAX_RATE, MAX_TORQUE, MAX_VOLTAGE
from ..sim.signals import (EXCITATIONS, InputError, SpinUpProfile, TorquePulse,
                           VoltageSquare)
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


#: Highest frequency an excitation option accepts, Hz (the step's Nyquist frequency bounds
#: it further).
MAX_FREQUENCY = 1e6
#: The excitation options: signal name -> (metavar after AMP, help).
EXCITATION_FORMS = {
    "chirp": ("F0,F1[,log]", "a swept sine of amplitude AMP from F0 to F1 (Hz) over "
                             "--duration, linear, or logarithmic with ',log'"),
    "prbs": ("BIT_PERIOD[,SEED]", "a PRBS of +/-AMP, one bit per BIT_PERIOD (s), from a "
                                  "maximal-length shift register seeded by SEED (default 0)"),
    "multisine": ("F0,F1[,SEED]", "a Schroeder-phased multisine of peak AMP with equal lines "
                                  "at the harmonics of 1/--duration within F0..F1 (Hz); SEED "
                                  "(default 0) shifts it in time"),
}
#: Drives an excitation option feeds: option prefix -> (drive, amplitude bound, unit).
EXCITATION_DRIVES = {"voltage": ("motor", MAX_VOLTAGE, "V"),
                     "torque": ("torque", MAX_TORQUE, "N m")}


def excitation_type(kind: str, bound: float, unit: str) -> Callable[[str], tuple]:
    """argparse type of ``--voltage-KIND`` / ``--torque-KIND``: the numbers after AMP.

    Returns a function giving ``(amplitude, f_start, f_end, log)`` (chirp),
    ``(amplitude, bit_period, seed)`` (prbs) or ``(amplitude, f_start, f_end, seed)``
    (multisine); :func:`input_signal` builds the signal with the run's duration.
    """
    form = f"AMP,{EXCITATION_FORMS[kind][0]}"

    def parse(text: str) -> tuple:
        parts = [part.strip() for part in text.split(",")]
        fixed = 2 if kind == "prbs" else 3
        if not fixed <= len(parts) <= fixed + 1 or not all(parts):
            raise argparse.ArgumentTypeError(f"expected {form}, got {text!r}")
        amplitude = parse_number(parts[0], "AMP", -bound, bound, unit)
        if kind == "prbs":
            period = parse_number(parts[1], "BIT_PERIOD", 0.0, MAX_DURATION, "s",
                                  low_open=True)
            return amplitude, period, _seed(parts[2:])
        band = tuple(parse_number(parts[i], name, 0.0, MAX_FREQUENCY, "Hz")
                     for i, name in ((1, "F0"), (2, "F1")))
        if kind == "chirp":
            if len(parts) == 4 and parts[3].lower() != "log":
                raise argparse.ArgumentTypeError(f"expected {form}: the fourth field can "
                                                 f"only be 'log', got {parts[3]!r}")
            return (amplitude, *band, len(parts) == 4)
        if band[0] > band[1]:
            raise argparse.ArgumentTypeError(f"F0 must be <= F1, got {text!r}")
        return (amplitude, *band, _seed(parts[3:]))
    parse.__name__ = form
    return parse


def _seed(parts: list[str]) -> int:
    """The optional SEED field: an integer >= 0 (default 0)."""
    if not parts:
        return 0
    try:
        seed = int(parts[0])
    except ValueError:
        raise argparse.ArgumentTypeError(f"SEED {parts[0]!r} is not an integer") from None
    if seed < 0:
        raise argparse.ArgumentTypeError(f"SEED must be an integer >= 0, got {parts[0]!r}")
    return seed


def excitation_options() -> list[tuple[str, str, str]]:
    """The excitation options: ``(option, signal name, drive prefix)`` for each."""
    return [(f"--{prefix}-{kind}", kind, prefix)
            for prefix in EXCITATION_DRIVES for kind in EXCITATION_FORMS]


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
    group.add_argument("--input-offset", metavar="VALUE", type=parse_offset, default=0.0,
                       help="constant added to a chirp, PRBS or multisine input (V on the "
                            "voltage, N m on the torque; default 0)")


def parse_offset(text: str) -> float:
    """argparse type of ``--input-offset``: a finite number (checked against the drive's
    bound with the amplitude by :func:`excitation_signal`)."""
    return parse_number(text, "VALUE", -MAX_TORQUE, MAX_TORQUE)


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
    for option, kind, prefix in excitation_options():
        drive, bound, unit = EXCITATION_DRIVES[prefix]
        metavar, text = EXCITATION_FORMS[kind]
        where = "armature voltage" if drive == "motor" else "hub torque (drive 'torque')"
        inputs.add_argument(option, metavar=f"AMP,{metavar}",
                            type=excitation_type(kind, bound, unit),
                            help=f"{where}: {text}; AMP in {unit}")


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
    for option, kind, prefix in excitation_options():
        values = getattr(args, option[2:].replace("-", "_"))
        if values is not None:
            return excitation_signal(args, option, kind, EXCITATION_DRIVES[prefix], values)
    if getattr(args, "input_offset", 0.0):
        raise CliError("argument --input-offset: applies only to a chirp, PRBS or multisine "
                       "input")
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


def excitation_signal(args: argparse.Namespace, option: str, kind: str,
                      drive: tuple[str, float, str], values: tuple):
    """The excitation of ``option`` over ``--duration``, checked against ``--dt``.

    Raises
    ------
    CliError
        If a frequency reaches the step's Nyquist frequency ``1 / (2 dt)``, a bit period is
        shorter than the step, AMP plus the offset exceeds the drive's bound, or the signal
        refuses its arguments.
    """
    name, bound, unit = drive
    offset = getattr(args, "input_offset", 0.0)
    nyquist = 0.5 / args.dt
    if abs(values[0]) + abs(offset) > bound:
        raise CliError(f"argument {option}: AMP + --input-offset = "
                       f"{fmt(abs(values[0]) + abs(offset))} {unit}; at most {fmt(bound)} "
                       f"{unit} in magnitude")
    if kind == "prbs" and values[1] < args.dt:
        raise CliError(f"argument {option}: BIT_PERIOD {fmt(values[1])} s is shorter than "
                       f"the step --dt {fmt(args.dt)} s")
    if kind != "prbs" and max(values[1], values[2]) >= nyquist:
        raise CliError(f"argument {option}: F1 {fmt(max(values[1], values[2]))} Hz reaches "
                       f"the Nyquist frequency 1/(2 dt) = {fmt(nyquist)} Hz of --dt "
                       f"{fmt(args.dt)} s")
    try:
        if kind == "chirp":
            return EXCITATIONS[kind](values[0], values[1], values[2], args.duration,
                                     log=values[3], offset=offset, drive=name)
        if kind == "prbs":
            return EXCITATIONS[kind](values[0], values[1], args.duration, seed=values[2],
                                     offset=offset, drive=name)
        return EXCITATIONS[kind](values[0], values[1], values[2], args.duration,
                                 seed=values[3], offset=offset, drive=name)
    except InputError as exc:
        raise CliError(f"argument {option}: {exc}") from None


#: Sensor columns of a ``viscobeam simulate`` CSV, used instead of the true ones when
#: present (what the rig's sensors give): channel -> column.
MEASURED = {"theta": "measured_theta", "omega": "measured_omega",
            "tip_deflection": "measured_tip", "current": "measured_current"}
#: Largest relative spread of the sample intervals of a run, and of its mean from the median.
STEP_TOLERANCE = 1e-6


def read_excitation_run(path: Path, argument: str = "RUN"
                        ) -> tuple[np.ndarray, dict[str, np.ndarray], float]:
    """The voltage command (V), the measured channels (:data:`~viscobeam_ros.control.frf.
    CHANNELS`, from the first command on; a simulate CSV's sensor columns where it has them)
    and the sample interval (s) of a recorded run: a bag, an .mcap or a CSV (``viscobeam
    frf``, ``viscobeam shaper --frf``).

    Raises
    ------
    CliError
        Naming ``argument``: for an unreadable run, too few or uneven samples, gaps, no
        command or no channel.
    """
    # (here, not at the top: every command imports this module, few read runs)
    from ..control.frf import CHANNELS
    from ..errors import BagError
    from ..io.runs import read_run
    from ..io.tables import RunLogError, read_table
    try:
        table = read_run(path)
    except (RunLogError, BagError) as exc:
        raise CliError(f"argument {argument}: {exc}") from None
    names = ("t", "voltage", *CHANNELS)
    columns = {name: np.asarray(table[name], dtype=float) for name in names}
    if table.kind == "csv":
        header, data = read_table(path)
        for channel, name in MEASURED.items():
            if name in header:
                columns[channel] = data[:, header.index(name)]
    t = columns["t"]
    if t.size < 3:
        raise CliError(f"argument {argument}: {path}: {t.size} samples; a response needs "
                       f"many")
    steps = np.diff(t)
    dt = float(np.median(steps))
    uneven = np.max(np.abs(steps - dt)) > max(STEP_TOLERANCE * dt, 1e-12)
    if not dt > 0 or (uneven and table.kind == "csv"):
        raise CliError(f"argument {argument}: {path}: the samples are not evenly spaced "
                       f"(steps {fmt(float(np.min(steps)))} to "
                       f"{fmt(float(np.max(steps)))} s)")
    if table.gaps:
        raise CliError(f"argument {argument}: {path}: {table.gaps} samples missing in the "
                       f"joint_states stamps; a response needs an unbroken record")
    voltage = columns["voltage"]
    if not np.any(np.isfinite(voltage)):
        raise CliError(f"argument {argument}: {path}: no voltage command recorded "
                       f"(motor/voltage)")
    # a bag's command is held from its first receipt: the rows before it carry none
    first = int(np.argmax(np.isfinite(voltage)))
    channels = {name: columns[name][first:] for name in CHANNELS
                if np.all(np.isfinite(columns[name][first:]))}
    if not channels:
        raise CliError(f"argument {argument}: {path}: no measured channel without gaps (of "
                       f"{', '.join(CHANNELS)})")
    return voltage[first:], channels, dt
