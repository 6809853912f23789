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
from .common import (EXIT_OK, CliError, Command, add_model_options, fmt, model_parameters,
                     output_path, rate_type, step_type, write_error)

#: Most modes printed; the file always holds the full model.
MAX_MODE_ROWS = 30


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
        model = statespace.linearize(system, omega=args.omega)
        discrete = statespace.discretize(model, args.dt) if args.dt is not None else None
    except (ParameterError, ValueError) as exc:
        raise CliError(str(exc)) from None
    try:
        modelfiles.save_models(model, discrete, output)
    except OSError as exc:
        raise write_error(output, exc) from None
    except ValueError as exc:  # unknown suffix (checked above, kept for safety)
        raise CliError(f"argument --output: {exc}") from None
    _print_modes(args, model, discrete, output, system)
    return EXIT_OK


def _print_modes(args: argparse.Namespace, model, discrete, output: Path,
                 system: ArmSystem) -> None:
    modes = statespace.modal_summary(model)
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
    rigid = statespace.rigid_body_modes(model)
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
