"""``viscobeam frf RUN``: the frequency response of a recorded run from its voltage command,
with the coherence, the model's response (``--config``) and the modes from the peaks.

Estimator and modal fit: :mod:`viscobeam_ros.control.frf`; docs/identification.md,
"Excitation and frequency response".
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ..control.frf import (BAND_FLOOR, CHANNELS, BandError, DEFAULT_SEGMENTS, MODE_CHANNEL,
                           FrequencyResponse, FrfError, full_record_response, h1_estimate,
                           model_modes, model_response, modes_from_peaks)
from ..io.files import atomic_output
from ..io.tables import write_table
from ..model.parameters import ParameterError
from ..model.system import ArmSystem
from .base import CliError, Command, EXIT_OK
from .inputs import read_excitation_run
from .options import add_model_options, model_parameters, number, parse_number, positive_int
from .outputs import fmt, output_path, print_rows, write_error

#: Output table formats by suffix.
TABLE_SUFFIXES = (".csv", ".parquet")
#: Default number of modes reported.
DEFAULT_MODES = 2
#: Degrees per radian.
DEGREES = 180.0 / math.pi


def _frf_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", metavar="RUN", type=Path,
                        help="bag directory, .mcap file, or CSV of 'viscobeam simulate' "
                             "(its sensor columns measured_* when present)")
    add_model_options(parser)
    est = parser.add_argument_group("estimate")
    est.add_argument("--segment", metavar="SECONDS", type=number(0.0, 1e6, "s",
                                                                 low_open=True),
                     help=f"Welch segment length (default: the run / {DEFAULT_SEGMENTS}; "
                          f"50 %% overlap, Hann window)")
    est.add_argument("--band", metavar="F0,F1", type=band_type,
                     help="the excitation's band, Hz: the estimate is given there (default: "
                          "where the command's spectrum is above "
                          f"{100 * BAND_FLOOR:g} %% of its peak, which leaves out a sweep's "
                          "first and last seconds)")
    est.add_argument("--modes", metavar="K", type=positive_int, default=DEFAULT_MODES,
                     help="modes to report from the peaks of the tip deflection's response "
                          "(default %(default)s)")
    out = parser.add_argument_group("output")
    out.add_argument("--output", metavar="FILE", type=Path,
                     help="the response as a table: FILE.csv or FILE.parquet (frequency, "
                          "magnitude, phase, coherence per channel; the model's with "
                          "--config)")
    out.add_argument("--plot", metavar="FILE.png", type=Path,
                     help="Bode magnitude per channel (the model's dashed) and coherence")


def band_type(text: str) -> tuple[float, float]:
    """argparse type of ``--band``: ``F0,F1``, two frequencies (Hz), 0 < F0 < F1."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected F0,F1 (two frequencies in Hz), got {text!r}")
    low, high = (parse_number(part, "frequency", 0.0, 1e9, "Hz", low_open=True)
                 for part in parts)
    if low >= high:
        raise argparse.ArgumentTypeError(f"F0 must be below F1, got {text!r}")
    return low, high


def run_frf(args: argparse.Namespace) -> int:
    """``viscobeam frf``: estimate, print the modes, write the table and figure.

    Raises
    ------
    CliError
        For an unreadable run, one without a voltage command or measured channel, uneven
        samples, a bad segment, config or output path (status 2).
    """
    output = output_path(args.output, TABLE_SUFFIXES)
    plot = output_path(args.plot, (".png",), "--plot")
    system = None
    if args.config is not None or args.overrides:
        try:
            system = ArmSystem(model_parameters(args), "motor")
        except ParameterError as exc:
            raise CliError(str(exc)) from None
    voltage, channels, dt = read_excitation_run(args.run)
    try:
        estimate = h1_estimate(voltage, channels, dt, args.segment, args.band)
        fine = full_record_response(voltage, channels, dt, args.band)
        modes = (modes_from_peaks(estimate, fine, args.modes)
                 if MODE_CHANNEL in estimate.response else [])
    except BandError as exc:
        raise CliError(f"argument --band: {exc} for {args.run}") from None
    except FrfError as exc:
        raise CliError(f"argument RUN: {args.run}: {exc}") from None
    if not estimate.response:
        raise CliError(f"argument RUN: {args.run}: no measured channel without gaps (of "
                       f"{', '.join(CHANNELS)})")
    model = model_response(system, estimate.frequency) if system is not None else None
    reference = model_modes(system) if system is not None else []
    _print_summary(args, estimate, modes, reference, dt)
    if output is not None:
        _write(output, _table(estimate, model))
    if plot is not None:
        _plot(plot, estimate, model, args.run)
    return EXIT_OK


def _print_summary(args, estimate: FrequencyResponse, modes, reference, dt: float) -> None:
    f = estimate.frequency
    rows = [("run", f"{args.run}: {fmt(dt)} s samples"),
            ("estimate", f"H1 (Welch): {estimate.averages} segments of "
                         f"{fmt(estimate.segment)} s, {f.size} frequencies "
                         f"{fmt(float(f[0]))} to {fmt(float(f[-1]))} Hz"),
            ("coherence", ", ".join(f"{name} min {fmt(float(np.min(c)))} median "
                                    f"{fmt(float(np.median(c)))}"
                                    for name, c in estimate.coherence.items()))]
    for k, mode in enumerate(modes):
        text = (f"{fmt(mode.frequency_hz)} Hz, damping ratio {fmt(mode.damping_ratio)} "
                f"(peak {fmt(mode.peak_hz)} Hz, {mode.points} points)")
        if k < len(reference):
            ref = reference[k]
            text += (f"; model {fmt(ref.frequency_hz)} Hz "
                     f"({100 * (mode.frequency_hz / ref.frequency_hz - 1):+.2f} %), "
                     f"{fmt(ref.damping_ratio)} "
                     f"({100 * (mode.damping_ratio / ref.damping_ratio - 1):+.1f} %)")
        rows.append((f"mode {k + 1}", text))
    if not modes:
        rows.append(("modes", "no peak in the tip deflection's response"))
    print_rows(rows)


def _table(estimate: FrequencyResponse, model: FrequencyResponse | None) -> dict:
    columns = {"frequency": estimate.frequency}
    for prefix, response in (("", estimate), ("model_", model)):
        if response is None:
            continue
        for name, h in response.response.items():
            columns[f"{prefix}{name}_magnitude"] = np.abs(h)
            columns[f"{prefix}{name}_phase_deg"] = np.unwrap(np.angle(h)) * DEGREES
            if name in response.coherence:
                columns[f"{name}_coherence"] = response.coherence[name]
    return columns


def _write(path: Path, columns: dict) -> None:
    try:
        if path.suffix == ".csv":
            write_table(path, columns)
            return
        import pyarrow as pa
        import pyarrow.parquet as pq
        with atomic_output(path, binary=True) as fh:
            pq.write_table(pa.table({k: np.asarray(v) for k, v in columns.items()}), fh)
    except OSError as exc:
        raise write_error(path, exc) from None


def _plot(path: Path, estimate: FrequencyResponse, model: FrequencyResponse | None,
          run: Path) -> None:
    from ..viz.render import build_figure, save
    from ..viz.spec import Curve, Panel
    f = estimate.frequency
    panels = []
    for k, (name, h) in enumerate(estimate.response.items()):
        what, unit = CHANNELS[name]
        curves = [Curve(f, np.abs(h), "H1 estimate", color=k)]
        if model is not None and name in model.response:
            curves.append(Curve(f, np.abs(model.response[name]), "model", color=k,
                                line="--"))
        panels.append(Panel(f"|{what}| [{unit}]", tuple(curves), xlabel="frequency [Hz]",
                            yscale="log", xscale="log"))
    panels.append(Panel("coherence", tuple(
        Curve(f, c, CHANNELS[name][0], color=k) for k, (name, c)
        in enumerate(estimate.coherence.items())), xlabel="frequency [Hz]", xscale="log",
        ylim=(0.0, 1.05)))
    try:
        save(build_figure(panels, f"frequency response of {run.name}"), path)
    except OSError as exc:
        raise write_error(path, exc) from None


COMMAND = Command(
    "frf",
    description="Frequency response of a recorded run from its voltage command: the H1 "
                "estimate (Welch cross- and auto-spectra) to the hub angle, hub rate, tip "
                "deflection and current with the coherence, the modal frequencies and "
                "damping ratios from the peaks of the tip deflection's response (a one-mode "
                "rational fit per peak), and with --config the model's response and modes "
                "(docs/identification.md).",
    add_arguments=_frf_arguments, run=run_frf)
