"""``viscobeam view``: the arm live in a browser (the ROS graph), or a recording played back.

Serves the page of :mod:`viscobeam_ros.viz.page` on ``--host:--port``; without ``RUN`` it
draws a simulator on the ROS graph (:mod:`viscobeam_ros.ros.view_node`, imported only then),
with ``RUN`` a bag (:mod:`viscobeam_ros.viz.playback`).  Ctrl-C or SIGTERM ends it with
status 0.  Usage and controls: docs/view.md.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from ..errors import BagError, ConfigError
from ..io.config import load_config
from ..io.tables import RunLogError
from ..model.parameters import ArmParameters, ParameterError
from ..view.live import MEASURED_ALWAYS, MEASURED_SHARED
from .base import CliError, Command, EXIT_OK
from .options import integer, number

#: Default port of the page, and the highest port.
DEFAULT_PORT = 8080
MAX_PORT = 65535
#: Default address: this machine only.
DEFAULT_HOST = "127.0.0.1"
#: Largest deflection scale and plot window (s).
MAX_SCALE = 1000.0
MAX_WINDOW = 120.0
#: Range of the playback speed, times real time.
SPEED_RANGE = (0.05, 20.0)


def _view_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", metavar="RUN", type=Path, nargs="?",
                        help="a recording (bag directory or .mcap) to play back; without it "
                             "the live ROS graph")
    parser.add_argument("--namespace", metavar="NS", default="",
                        help="namespace of the simulator (default: the root namespace)")
    parser.add_argument("--port", metavar="P", type=integer(1, MAX_PORT), default=DEFAULT_PORT,
                        help="TCP port of the page (default %(default)d)")
    parser.add_argument("--host", metavar="ADDR", default=DEFAULT_HOST,
                        help="address to serve on (default %(default)s: this machine only)")
    parser.add_argument("--config", metavar="FILE", type=Path,
                        help="model config for the link's geometry until the simulator's "
                             "parameters answer (and for a recording); default the paper's "
                             "arm")
    parser.add_argument("--deflection-scale", metavar="S", type=number(1.0, MAX_SCALE),
                        default=1.0, help="drawn deflection over the true one (default 1)")
    parser.add_argument("--window", metavar="T", type=number(1.0, MAX_WINDOW, "s"),
                        default=10.0, help="seconds of the scrolling plots (default 10)")
    parser.add_argument("--speed", metavar="X", type=number(*SPEED_RANGE), default=1.0,
                        help="playback speed of RUN, times real time (default 1)")
    parser.add_argument("--measured", choices=(MEASURED_SHARED, MEASURED_ALWAYS),
                        default=MEASURED_SHARED,
                        help="read the per-tick sensor topics (joint_states, tip/position, "
                             "motor/current) only while another node subscribes to them, "
                             "so that the simulator publishes nothing for the view alone "
                             "(default), or always")


def _params(path: Path | None) -> ArmParameters:
    if path is None:
        return ArmParameters()
    try:
        return load_config(path, [])
    except (ParameterError, ConfigError) as exc:
        raise CliError(f"argument --config: {exc}") from None


def _namespace(text: str) -> str:
    ns = "/" + text.strip("/") if text.strip("/") else ""
    if any(not part or not (part[0].isalpha() or part[0] == "_") or
           not all(c.isalnum() or c == "_" for c in part) for part in ns.split("/")[1:]):
        raise CliError(f"argument --namespace: {text!r} is not a ROS namespace (names of "
                       f"letters, digits and _ separated by /, none starting with a digit)")
    return ns


def run_view(args: argparse.Namespace) -> int:
    """``viscobeam view``: serve the page until Ctrl-C or SIGTERM.

    Returns
    -------
    int
        ``EXIT_OK`` after Ctrl-C or SIGTERM.

    Raises
    ------
    CliError
        For a port in use, a bad option or a recording that cannot be read (status 2).
    """
    from ..view.live import History
    from ..viz.page import PortInUseError, ViewPage, check_port
    prog = args._parser.prog
    namespace = _namespace(args.namespace)
    params = _params(args.config)
    try:
        check_port(args.host, args.port)
    except PortInUseError as exc:
        raise CliError(f"port {args.port} on {args.host} is in use ({exc}); choose another "
                       f"with --port P (e.g. --port {args.port + 1})") from None
    except OSError as exc:
        raise CliError(f"argument --host: cannot serve on {args.host}: {exc}") from None
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    source, closer, page = None, None, None
    length = params.beam.hub_radius + params.beam.length
    try:
        if args.run is not None:
            from ..viz.playback import Playback, load_recording
            try:
                recording = load_recording(args.run)
            except (RunLogError, BagError) as exc:
                raise CliError(f"argument RUN: {exc}") from None
            source = Playback(recording, params.beam.hub_radius, params.beam.length,
                              args.window, args.speed)
            page = ViewPage(args.host, args.port, length, f"viscobeam view: {args.run.name}",
                            playback=source.actions(), deflection_scale=args.deflection_scale)
        else:
            from ..ros.view_node import ViewSpinner
            spinner = ViewSpinner(History(args.window), params, namespace,
                                  measured=args.measured)
            closer, source = spinner, spinner.node
            page = ViewPage(args.host, args.port, length,
                            f"viscobeam view: live, namespace {namespace or '/'}",
                            live=spinner.node.actions(),
                            deflection_scale=args.deflection_scale)
        print(f"{prog}: serving http://{args.host}:{page.port}/ (Ctrl-C to stop)",
              file=sys.stderr, flush=True)
        try:
            page.run(source, stop)
        except KeyboardInterrupt:
            pass
    except PortInUseError as exc:
        raise CliError(f"port {args.port} on {args.host} is in use ({exc}); choose another "
                       f"with --port P") from None
    finally:
        signal.signal(signal.SIGTERM, previous)
        if page is not None:
            page.close()
        if closer is not None:
            closer.close()
    return EXIT_OK


COMMAND = Command(
    "view",
    add_arguments=_view_arguments,
    description="Serve a web page (open it in any browser; nothing to install, no internet) "
                "that shows the arm live from the ROS graph: the link drawn from the true "
                "deflection profile turning with the hub angle, the measured tip beside the "
                "true one, scrolling plots and the simulator's status, with controls (pause, "
                "step, reset, the controller's reference, a manual voltage). With RUN, the "
                "same page plays a recording (play, pause, speed, time slider).",
    run=run_view)
