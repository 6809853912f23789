"""``viscobeam demo``: the product at work on ROS: a hub manoeuvre recorded, plotted, measured.

Starts the recorder, the simulator and the LQG controller as processes on the local ROS
graph (:mod:`viscobeam_ros.ros.launcher`), commands a manoeuvre ``0 -> --target`` rad, then
reads the bag back and measures it.  Files and the sequence: docs/recording.md, "The demo".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import BagError, ConfigError
from ..control.closed_loop import manoeuvre_metrics
from ..io import topics
from ..io.rosbag2.recovery import recorded_losses
from ..io.config import find_config, load_config, model_params_yaml
from ..io.files import write_text_atomic
from ..io.runs import read_run
from ..io.tables import RunLogError, RunTable
from ..model.parameters import ArmParameters, ParameterError
from ..ros.domains import DomainReservation, NoFreeDomainError, reserve_domain
from ..viz.runs import MM_PER_M, plot_run
from .base import CliError, Command, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK
from .options import angle_type, integer, number
from .outputs import print_rows

#: Default manoeuvre: hub angle reference, rad, and seconds recorded after the step.
DEMO_TARGET = 1.0
DEMO_DURATION = 6.0
#: Default plant: the soft-arm preset (first flexible mode ~3 Hz, lightly damped).
DEMO_CONFIG = "soft_arm.yaml"
#: Seconds recorded at rest before the reference step.
DEMO_LEAD = 1.0
#: Fraction of the time after the step, at its end, where residual vibration is measured.
RESIDUAL_FRACTION = 0.5
#: Fewest samples after the reference step for a measurable manoeuvre.
MIN_SAMPLES = 10
#: Largest ROS domain id.
MAX_DOMAIN_ID = 232
#: Longest manoeuvre recorded (``--duration``), simulated s.
MAX_DEMO_DURATION = 3600.0
#: Range of ``--real-time-factor``: the simulator node's ``real_time_factor`` allows up to
#: 1000; below 0.01 a default demo would take more than ten minutes.
DEMO_RTF_RANGE = (0.01, 1000.0)
#: Longest wall-clock time of the processes' run ((lead + duration) / real-time factor), s.
MAX_DEMO_WALL = 3600.0
_NS = 1e9
#: Port of the page of ``--view``.
VIEW_PORT = 8080


def _demo_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", metavar="T",
                        type=number(0.0, MAX_DEMO_DURATION, "s", low_open=True),
                        default=DEMO_DURATION,
                        help="seconds recorded after the reference step (default "
                             "%(default)g)")
    parser.add_argument("--outdir", metavar="DIR", type=Path,
                        help="directory to create for the bag, plot, summary and logs (must "
                             "not exist; default viscobeam_demo_<date>-<time>)")
    parser.add_argument("--config", metavar="FILE", type=Path,
                        help=f"model config of simulator and controller (default "
                             f"config/{DEMO_CONFIG}, the soft arm)")
    parser.add_argument("--set", metavar="KEY=VALUE", dest="overrides", action="append",
                        default=[], help="override one model parameter (repeatable)")
    parser.add_argument("--target", metavar="ANGLE", type=angle_type, default=DEMO_TARGET,
                        help="hub-angle reference of the manoeuvre, rad (default %(default)g; "
                             "the arm starts at rest at 0)")
    parser.add_argument("--real-time-factor", metavar="RTF", type=number(*DEMO_RTF_RANGE),
                        default=1.0,
                        help="simulated seconds per wall-clock second of the simulator "
                             "(default %(default)g: real time; the controller follows its "
                             "/clock)")
    parser.add_argument("--domain-id", metavar="ID", type=integer(0, MAX_DOMAIN_ID),
                        help="ROS_DOMAIN_ID of the demo's processes (default: a free one)")
    parser.add_argument("--view", action="store_true",
                        help="also start the live view in the browser (viscobeam view) for "
                             "the demo's run, on --view-port (docs/view.md)")
    parser.add_argument("--view-port", metavar="P", type=integer(1, 65535),
                        default=VIEW_PORT, help="port of --view's page (default %(default)d)")


def demo_config_path(path: Path | None) -> Path:
    """The model config of the demo: ``path``, or the shipped ``soft_arm.yaml``."""
    if path is not None:
        return path
    found = find_config(DEMO_CONFIG)
    if not found.is_file():
        raise CliError(f"argument --config: cannot find the shipped {DEMO_CONFIG}; name a "
                       f"config file")
    return found


def _demo_outdir(path: Path | None) -> Path:
    path = path or Path(time.strftime("viscobeam_demo_%Y_%m_%d-%H_%M_%S"))
    if path.exists() or path.is_symlink():
        raise CliError(f"argument --outdir: {path} exists already; the demo never overwrites "
                       f"(choose another --outdir or remove it)")
    if not path.parent.is_dir():
        raise CliError(f"argument --outdir: directory {path.parent} does not exist")
    return path


def _checked_inputs(args: argparse.Namespace) -> tuple[Path, ArmParameters]:
    """The config file and its parameters, after checking every option."""
    config = demo_config_path(args.config)
    try:
        params = load_config(config, args.overrides)
    except (ParameterError, ConfigError) as exc:
        raise CliError(f"argument --config: {exc}") from None
    if args.target == 0.0:
        raise CliError("argument --target: must differ from the initial hub angle 0 rad")
    wall = (DEMO_LEAD + args.duration) / args.real_time_factor
    if wall > MAX_DEMO_WALL:
        raise CliError(f"argument --real-time-factor: {args.duration:g} s at "
                       f"{args.real_time_factor:g} times real time would run "
                       f"{wall:.3g} s of wall-clock time (at most {MAX_DEMO_WALL:g})")
    return config, params


def _domain(args: argparse.Namespace) -> DomainReservation:
    """``--domain-id``, or a reserved free domain other than this process's own."""
    if args.domain_id is not None:
        return DomainReservation(args.domain_id)
    own = os.environ.get("ROS_DOMAIN_ID", "")
    try:
        return reserve_domain(exclude=[int(own)] if own.isdigit() else [])
    except NoFreeDomainError as exc:
        raise CliError(f"{exc} (use --domain-id)") from None


def run_demo(args: argparse.Namespace) -> int:
    """``viscobeam demo``: launch, manoeuvre, record, stop, plot, summarise.

    The model config is written as one ROS params file for the simulator and the controller
    (one plant for both); :func:`~viscobeam_ros.ros.launcher.run_manoeuvre` runs the
    processes; the bag is read back, measured (:func:`demo_metrics`), plotted and summarised
    on stdout and in ``summary.json``.

    Returns
    -------
    int
        ``EXIT_OK``; ``EXIT_FAILURE`` if a process failed or the bag holds no usable run;
        ``EXIT_INTERRUPTED`` after Ctrl-C (the processes are stopped all the same).

    Raises
    ------
    CliError
        For a bad option, config or output directory (status 2).
    """
    config, params = _checked_inputs(args)
    if args.view:
        from ..viz.page import PortInUseError, check_port
        try:
            check_port("127.0.0.1", args.view_port)
        except PortInUseError as exc:
            raise CliError(f"argument --view-port: port {args.view_port} is in use ({exc}); "
                           f"choose another with --view-port P") from None
    outdir = _demo_outdir(args.outdir)
    with _domain(args) as reservation:
        return _run(args, config, params, outdir, reservation.domain)


def _run(args, config: Path, params: ArmParameters, outdir: Path, domain: int) -> int:
    """Write the params file, run the processes in ``domain``, report."""
    # rclpy is imported only when the demo runs, not by every viscobeam command
    from ..ros.launcher import Child, demo_processes, run_manoeuvre
    prog = args._parser.prog
    logs = outdir / "logs"
    params_file = outdir / "params.yaml"
    try:
        outdir.mkdir()
        logs.mkdir()
        write_text_atomic(params_file, model_params_yaml(params))
    except OSError as exc:
        raise CliError(f"argument --outdir: cannot create {outdir}: "
                       f"{exc.strerror or exc}") from None
    bag = outdir / "bag"
    children = demo_processes(params_file, bag, logs, args.real_time_factor)
    if args.view:  # started last, stopped last: it shows the whole run
        children.append(Child("view", [sys.executable, "-m", "viscobeam_ros.cli.main", "view",
                                       "--port", str(args.view_port), "--config",
                                       str(config)], logs / "view.log"))
        print(f"{prog}: live view at http://127.0.0.1:{args.view_port}/ (log "
              f"{logs / 'view.log'})", file=sys.stderr)
    print(f"{prog}: ROS domain {domain} (localhost only); starting recorder, simulator and "
          f"LQG controller ({config.name}); files in {outdir}", file=sys.stderr)
    try:
        failure = run_manoeuvre(children, domain, DEMO_LEAD / args.real_time_factor,
                                args.duration / args.real_time_factor, args.target,
                                say=lambda text: print(f"{prog}: {text}", file=sys.stderr))
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; processes stopped, files in {outdir}", file=sys.stderr)
        return EXIT_INTERRUPTED
    bad = [c for c in children if c.status != 0 or c.escalated]
    if failure or bad:
        details = failure or "; ".join(
            f"{c.name} exited with status {c.status}"
            + (f" after {c.escalated}" if c.escalated else "") for c in bad)
        culprit = next((c for c in children if c.name in details), children[0])
        raise CliError(f"demo failed: {details}; see {culprit.log}:\n{culprit.tail()}",
                       status=EXIT_FAILURE)
    return _report(args, outdir, bag, config, domain)


def _rate(received: tuple[int, int, int] | None) -> float | None:
    """Messages per wall-clock second of a topic from ``(count, first, last)`` (ns)."""
    if received is None or received[0] < 2 or received[2] <= received[1]:
        return None
    return (received[0] - 1) / ((received[2] - received[1]) / _NS)


def demo_metrics(run: RunTable, target: float,
                 residual_fraction: float = RESIDUAL_FRACTION) -> dict:
    """Manoeuvre figures of a demo recording ``run``.

    The manoeuvre starts at the first recorded reference (column ``reference``); the residual
    window is the last ``residual_fraction`` of the time recorded after it.

    Returns
    -------
    dict
        ``step_time`` (s on the run's axis), the fields of
        :class:`~viscobeam_ros.control.closed_loop.ManoeuvreMetrics` (times relative to the
        step), ``initial_theta``, ``samples``, ``simulator_rate_hz``, ``real_time_factor``,
        ``controller_rate_hz``, ``gaps``.

    Raises
    ------
    ValueError
        If the run has no reference step or too few samples after it.
    """
    if not run.has("reference"):
        raise ValueError("the bag holds no reference message: no manoeuvre to measure")
    k0 = int(np.argmax(np.isfinite(run["reference"])))
    t = run.t[k0:] - run.t[k0]
    if t.size < MIN_SAMPLES:
        raise ValueError(f"only {t.size} samples after the reference step")
    volts = np.nan_to_num(run["voltage"][k0:], nan=0.0)  # no command yet: the arm gets 0 V
    metrics = manoeuvre_metrics(t, run["theta"][k0:], run["tip_deflection"][k0:], volts,
                                target, (1 - residual_fraction) * t[-1])
    out = {"step_time": float(run.t[k0]), "initial_theta": float(run["theta"][k0]),
           "samples": len(run), **metrics.as_dict()}
    joint = run.received.get(topics.JOINT_STATES)
    simulator_rate = _rate(joint)
    if simulator_rate is not None:
        out["simulator_rate_hz"] = simulator_rate
        out["real_time_factor"] = float(run.t[-1] - run.t[0]) / ((joint[2] - joint[1]) / _NS)
    controller_rate = _rate(run.received.get(topics.VOLTAGE))
    if controller_rate is not None:
        out["controller_rate_hz"] = controller_rate
    out["gaps"] = run.gaps
    return out


def _report(args, outdir: Path, bag: Path, config: Path, domain: int) -> int:
    """Read the bag, measure, plot, print the summary and write ``summary.json``."""
    try:
        run = read_run(bag)
        m = demo_metrics(run, args.target) | {"lost": recorded_losses(bag)}
    except (RunLogError, BagError, ValueError) as exc:
        raise CliError(f"demo failed: {exc} (bag {bag}, logs in {outdir / 'logs'})",
                       status=EXIT_FAILURE) from None
    step = m["step_time"]
    view = run.window(step - min(DEMO_LEAD, step), origin=step)
    try:
        return _write_report(args, outdir, bag, config, domain, run, m, view)
    except OSError as exc:
        raise CliError(f"demo failed: cannot write to {outdir}: {exc.strerror or exc}",
                       status=EXIT_FAILURE) from None


def _write_report(args, outdir: Path, bag: Path, config: Path, domain: int, run: RunTable,
                  m: dict, view: RunTable) -> int:
    """Plot, print the summary, write ``summary.json`` (atomically)."""
    plot = plot_run(view, outdir / "demo.png",
                    f"viscobeam demo: LQG hub manoeuvre 0 → {args.target:g} rad on "
                    f"{config.stem} (ROS: simulator, controller, recorder)",
                    f"bag {bag} (time axis: joint_states stamps); residual vibration "
                    f"measured from t = {m['residual_from']:.3g} s to the end",
                    marks=((0.0, "reference step"),),
                    xlabel="time after the reference step t [s]")
    rows = _summary_rows(args, m, run, bag, config, domain) + [
        ("plot", str(plot)), ("logs", str(outdir / "logs"))]
    print_rows(rows)
    record = {"domain_id": domain, "config": str(config), "target": args.target,
              "duration": args.duration, "bag": str(bag), "plot": str(plot),
              "topics": {name: {"type": ty, "messages": n}
                         for name, (ty, n) in run.topics.items()},
              **{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                 for k, v in m.items()}}
    write_text_atomic(outdir / "summary.json", json.dumps(record, indent=1) + "\n")
    return EXIT_OK


def _summary_rows(args, m: dict, run: RunTable, bag: Path, config: Path,
                  domain: int) -> list[tuple[str, str]]:
    """The printed summary: (label, text) per line."""
    settling = ("not settled" if math.isnan(m["settling_time"])
                else f"{m['settling_time']:.3f} s after the step")
    files = len(list(bag.glob("*.mcap")))
    rates = []
    if "simulator_rate_hz" in m:
        rates.append(f"simulator {m['simulator_rate_hz']:.1f} Hz (real-time factor "
                     f"{m['real_time_factor']:.4f})")
    if "controller_rate_hz" in m:
        rates.append(f"controller {m['controller_rate_hz']:.1f} Hz")
    return [
        ("processes", f"simulator, lqg_controller, recorder on ROS domain {domain} "
                      f"(localhost); plant {config}"),
        ("manoeuvre", f"hub 0 -> {args.target:g} rad, reference at t = {m['step_time']:.3f} s, "
                      f"{args.duration:g} s recorded after it"),
        ("final angle", f"{m['final_theta']:.5f} rad (error {100 * m['final_error']:.3g} % of "
                        f"the step)"),
        ("settling time", f"{settling} ({100 * m['band']:g} % band), overshoot "
                          f"{100 * m['overshoot']:.3g} %"),
        ("tip vibration", f"peak {MM_PER_M * m['tip_peak']:.4g} mm during the manoeuvre"),
        ("residual vibration", f"RMS {MM_PER_M * m['residual_rms']:.4g} mm, peak "
                               f"{MM_PER_M * m['residual_peak']:.4g} mm for t >= "
                               f"{m['residual_from']:.3g} s after the step"),
        ("peak voltage", f"{m['voltage_peak']:.4g} V"),
        ("achieved rate", ", ".join(rates) + f"; {m['gaps']} gaps in the joint_states stamps"),
        ("lost", f"{m['lost'] or 'none'} (messages the recorder counted lost before the "
                 f"bag)"),
        ("bag", f"{bag} ({sum(n for _, n in run.topics.values())} messages in {files} "
                f"file{'s' if files != 1 else ''}: "
                + ", ".join(f"{name} {n}" for name, (_, n) in run.topics.items()) + ")"),
    ]


COMMAND = Command(
    "demo",
    add_arguments=_demo_arguments,
    description="Start the simulator, the LQG controller and the recorder as separate "
                "processes on the local ROS graph (localhost discovery, a ROS domain of "
                "their own), command a hub manoeuvre from 0 to --target rad, record it "
                "for --duration s, stop the processes, then plot the bag and print the "
                "final angle, settling time, peak and residual tip vibration and the "
                "rates achieved.  Everything goes into --outdir.",
    run=run_demo)
