"""``viscobeam statespace``: linearise the model, write A, B, C, D (and Ad, Bd), print the modes.

Definitions and file formats: docs/model.md, section "State space".
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..io import modelfiles
from ..model import statespace
from ..model.parameters import ParameterError
from ..model.system import DRIVES, ArmSystem
from .base import CliError, Command, EXIT_OK
from .options import add_model_options, model_parameters, rate_type, step_type
from .outputs import fmt, output_path, write_error

#: Most modes printed; the file always holds the full model.
MAX_MODE_ROWS = 30
#: Models of at least this many states report each stage on stderr as it starts: the
#: linearisation, the zero-order hold and the eigenvalues each take O(n^3) time (at 4,099
#: states 1.6 s, 18 s and 57 s on the 2-core development machine, 2026-12-25; at 1,027
#: states each about a second).
PROGRESS_STATES = 1000


def _statespace_arguments(parser: argparse.ArgumentParser) -> None:
    add_model_options(parser)
    group = parser.add_argument_group("linearisation")
    group.add_argument("--drive", choices=DRIVES, default=DRIVES[0],
                       help="motor: state [i, theta, w, theta_dot, w_dot] (2n+3), input "
                            "[V, T_dist]; torque: state without i (2n+2), input [T] "
                            "(default %(default)s)")
    group.add_argument("--omega", metavar="OMEGA", type=rate_type, default=0.0,
                       help="hub rate of the steady spin to linearise about, rad/s "
                            "(default 0: at rest)")
    group.add_argument("--dt", metavar="DT", type=step_type,
                       help="also write the zero-order-hold discretisation Ad, Bd for "
                            "this sample time, s")
    group.add_argument("--output", metavar="FILE", type=Path, required=True,
                       help="matrices and names; format by suffix: "
                            + ", ".join(modelfiles.SUFFIXES))


def run_statespace(args: argparse.Namespace) -> int:
    """``viscobeam statespace``: linearise, optionally discretise, save, print the modes.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of :func:`_statespace_arguments`.

    Returns
    -------
    int
        :data:`EXIT_OK`.

    Raises
    ------
    CliError
        For bad parameters or output path (status 2).
    """
    params = model_parameters(args)
    output = output_path(args.output, modelfiles.SUFFIXES)
    try:
        system = ArmSystem(params, args.drive)
    except (ParameterError, ValueError) as exc:
        raise CliError(str(exc)) from None
    size, inputs = system.layout.size, system.n_inputs
    stage = _Stages(args._parser.prog, size >= PROGRESS_STATES, [
        f"linearising the {size}-state model",
        f"the zero-order hold: the exponential of a {size + inputs} x {size + inputs} "
        f"matrix" if args.dt is not None else None,
        f"writing {output}",
        f"the modes: the eigenvalues of a {size} x {size} matrix"])
    try:
        with stage:
            model = statespace.linearize(system, omega=args.omega)
        with stage:
            discrete = statespace.discretize(model, args.dt) if args.dt is not None else None
    except (ParameterError, ValueError) as exc:
        raise CliError(str(exc)) from None
    try:
        with stage:
            modelfiles.save_models(model, discrete, output)
    except OSError as exc:
        raise write_error(output, exc) from None
    except ValueError as exc:  # unknown suffix (checked above, kept for safety)
        raise CliError(f"argument --output: {exc}") from None
    with stage:
        rigid, modes = statespace.modal_analysis(model)
    stage.finish()
    _print_modes(args, model, discrete, output, system, rigid, modes)
    return EXIT_OK


class _Stages:
    """``with stage: ...`` around each stage of the command, in order; for a large model
    each announces itself on stderr as it starts (``[2/4] the zero-order hold: ...``, with
    the time the one before took) and :meth:`finish` gives the last one's time.

    Parameters
    ----------
    prog : str
        Command name in front of each line.
    enabled : bool
        Print the lines (a model of :data:`PROGRESS_STATES` or more).
    texts : list of str or None
        What each stage does; ``None`` for a stage that is skipped (prints nothing).
    """

    def __init__(self, prog: str, enabled: bool, texts: list[str | None]) -> None:
        import sys
        import time
        self.prog, self.enabled, self.texts = prog, enabled, texts
        self.shown = [text for text in texts if text is not None]
        self.index, self.started = 0, 0.0
        self.last: tuple[str, float] | None = None  # the stage before: number, time (s)
        self._clock, self._stream = time.perf_counter, sys.stderr

    def __enter__(self) -> None:
        text = self.texts[self.index]
        if text is not None:
            self._line(f"{self._number(text)} {text} ...")
        self.started = self._clock()

    def _number(self, text: str) -> str:
        return f"[{self.shown.index(text) + 1}/{len(self.shown)}]"

    def __exit__(self, *exc) -> None:
        text = self.texts[self.index]
        if text is not None:
            self.last = (self._number(text), self._clock() - self.started)
        self.index += 1

    def finish(self) -> None:
        """Say how long the last stage took."""
        self._line("done")

    def _line(self, text: str) -> None:
        if self.enabled:
            took = "" if self.last is None else f" ({self.last[0]} took {self.last[1]:.3g} s)"
            print(f"{self.prog}: {text}{took}", file=self._stream, flush=True)


def _print_modes(args: argparse.Namespace, model, discrete, output: Path,
                 system: ArmSystem, rigid: int, modes: list) -> None:
    print(f"linearised about theta_dot = {fmt(args.omega)} rad/s, drive {args.drive}: "
          f"{model.n_states} states, {model.n_inputs} inputs "
          f"({', '.join(model.input_names)}), {model.n_outputs} outputs "
          f"({', '.join(model.output_names)})")
    friction = system.params.friction
    if friction.set_valued:
        print(f"friction: the viscous part (c_v = {fmt(friction.viscous)} N m s/rad) is "
              f"linearised; the Coulomb torque ({fmt(friction.coulomb)} N m, breakaway "
              f"{fmt(friction.breakaway)} N m) is set-valued at rest and constant while "
              f"sliding, so it is not in A, B")
    if rigid:
        print(f"{rigid} rigid-body (zero) eigenvalue{'s' if rigid > 1 else ''} not listed")
    print(f"{'mode':>4}  {'eigenvalue [1/s]':>26}  {'freq [rad/s]':>12}  {'freq [Hz]':>10}  "
          f"{'damping':>9}")
    for k, mode in enumerate(modes[:MAX_MODE_ROWS], start=1):
        ev = complex(mode.eigenvalue)
        print(f"{k:>4}  {ev.real:>12.5g} {ev.imag:+12.5g}j  {mode.frequency:>12.5g}  "
              f"{mode.frequency_hz:>10.5g}  {mode.damping_ratio:>9.4g}")
    if len(modes) > MAX_MODE_ROWS:
        print(f"      ... {len(modes) - MAX_MODE_ROWS} more modes (all in the model file)")
    written = "A, B, C, D" + (f", Ad, Bd (sample time {fmt(discrete.dt)} s)"
                              if discrete is not None else "")
    print(f"wrote {written} to {output}")


COMMAND = Command(
    "statespace",
    add_arguments=_statespace_arguments,
    description="Linearise the arm about rest (or a steady spin --omega), write the "
                "state-space matrices A, B, C, D (deviations from the operating point "
                "x_eq, u_eq) with their state, input and output names, and print the "
                "modes (frequency and damping ratio).  With --dt the zero-order-hold "
                "matrices Ad, Bd and their sample_time are added to the same file.",
    run=run_statespace)
