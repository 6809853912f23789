"""Every document of the repository that is generated from a computation, and the command
that regenerates them: ``./dev docs [NAME ...]`` (``python -m viscobeam_ros.studies``).

A :class:`Document` names its file, the markers around its generated part (or none: the
whole file is generated) and the function that renders it; the tests check each against its
generator (test/doc_tables.py, with tolerances: docs/testing.md, "Generated documents").
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from ..errors import DocumentError as DocumentError  # noqa: F401 - re-exported

#: The source checkout this package runs from (an editable install), whose files are written.
SOURCE_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Document:
    """One generated document (or generated part of one).

    Attributes
    ----------
    name : str
        What ``./dev docs NAME`` calls it.
    path : str
        File, relative to the repository's root.
    render : callable
        ``render(root) -> str``: the generated text; it may draw figures under ``root``.
    markers : tuple of str or None
        The lines around the generated part (each with its newline), or ``None`` when the
        whole file is generated.
    summary : str
        One line for ``--list``.
    slow : bool
        Takes minutes (left out unless named or ``--all``).
    """

    name: str
    path: str
    render: Callable[[Path], str]
    markers: tuple[str, str] | None = None
    summary: str = ""
    slow: bool = False

    def write(self, root: Path, text: str) -> None:
        """Put ``text`` into the document under ``root`` (between its markers)."""
        target = root / self.path
        if self.markers is None:
            target.write_text(text, encoding="utf-8")
            return
        begin, end = self.markers
        content = target.read_text(encoding="utf-8")
        if begin not in content or end not in content:
            raise DocumentError(f"{self.path}: no {begin.strip()} ... {end.strip()} markers")
        head, rest = content.split(begin, 1)
        target.write_text(head + begin + text + end + rest.split(end, 1)[1], encoding="utf-8")


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- {name} -->\n", f"<!-- /{name} -->\n"


# -- the generators (imported where used: each pulls in its own layer) ------------------------
def _validation(root: Path) -> str:
    from ..paper.common import FULL
    from ..paper.validation import validation_markdown, validation_rows
    return validation_markdown(validation_rows(FULL), FULL)


def _default_config(root: Path) -> str:
    from ..io.config import render_config_yaml
    return render_config_yaml()


def _kane_config(root: Path) -> str:
    from ..paper.spinup import kane_config_yaml
    return kane_config_yaml()


def _params_file(root: Path) -> str:
    from ..ros.parameters import render_params_yaml
    return render_params_yaml()


def _urdf(root: Path) -> str:
    from ..io.urdf import robot_description
    return robot_description()


def _simulator_parameters(root: Path) -> str:
    from ..ros.parameters import markdown_table
    return markdown_table()


def _controller_parameters(kind: str) -> Callable[[Path], str]:
    def render(root: Path) -> str:
        from ..ros.controller_nodes import markdown_table
        return markdown_table(kind)
    return render


def _robustness(root: Path) -> str:
    from ..io.config import find_config, load_config
    from .robustness import STUDY_EXTENSIONS, payload_robustness, robustness_markdown
    params = load_config(find_config("soft_arm.yaml")).with_values(STUDY_EXTENSIONS)
    return robustness_markdown(payload_robustness(params))


def _lab_arm(root: Path) -> str:
    from ..io.config import find_config, load_config
    from ..viz.runs import plot_sensor_study
    from .sensors import sensor_study, sensor_table
    runs = sensor_study(load_config(find_config("soft_arm.yaml")),
                        load_config(find_config("lab_arm.yaml")))
    plot_sensor_study(runs, root / "docs" / "figures" / "control_lab_arm.png",
                      "1 rad on the soft arm: ideal sensors (dashed) and the lab arm's (solid)")
    return sensor_table(runs)


def _profiles(root: Path) -> str:
    from ..io.config import find_config, load_config
    from ..viz.runs import plot_profile_study
    from .profiles import STUDY_CONFIG, STUDY_MOVE_TIME, profile_study, profile_table
    runs = profile_study(load_config(find_config(STUDY_CONFIG)), STUDY_MOVE_TIME)
    plot_profile_study(runs, root / "docs" / "figures" / "control_profiles.png",
                       f"Step vs minimum-jerk move ({STUDY_MOVE_TIME:g} s), 1 rad on the soft "
                       f"arm")
    return profile_table(runs)


def _comparison(root: Path) -> str:
    from ..io.config import find_config, load_config
    from ..viz.comparison import plot_comparison, plot_robustness
    from .comparison import (METHODS, comparison_study, comparison_table, robustness_study,
                             robustness_table)
    soft = load_config(find_config("soft_arm.yaml"))
    methods = [m[0] for m in METHODS]
    runs = comparison_study(soft, load_config(find_config("lab_arm.yaml")))
    plot_comparison(runs, methods, root / "docs" / "figures" / "control_comparison.png",
                    "1 rad: step and minimum-jerk move, soft arm and lab arm")
    robust = robustness_study(soft)
    plot_robustness(robust, methods, root / "docs" / "figures" / "control_robustness.png",
                    "Residual vibration of the 1 rad step against a payload the design did "
                    "not know")
    return (comparison_table(runs) + "\n![side by side](figures/control_comparison.png)\n\n"
            + robustness_table(robust)
            + "\n![robustness](figures/control_robustness.png)\n")


def _monte_carlo(root: Path) -> str:
    from .monte_carlo import measure
    section = measure(root / "docs" / "figures" / "mc_lqg.png", _revision(root))
    return f"\n{section}\n"


def _identification(root: Path) -> str:
    from ..io.config import find_config, load_config
    from .identification import example_markdown, plot_example, worked_example
    example = worked_example(load_config(find_config("lab_arm.yaml")))
    plot_example(example, root / "docs" / "figures" / "identification_example.png")
    return example_markdown(example, "figures/identification_example.png")


def _revision(root: Path) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "?"
    return out.stdout.strip() if out.returncode == 0 else "?"


#: Every generated document, in the order ``./dev docs`` writes them.
DOCUMENTS: tuple[Document, ...] = (
    Document("validation", "docs/validation.md", _validation,
             summary="validation cases against published results (viscobeam validate)"),
    Document("default-config", "config/default.yaml", _default_config,
             summary="every model parameter with its default, unit and range"),
    Document("kane-config", "config/kane.yaml", _kane_config,
             summary="the beam of Kane, Ryan & Banerjee (1987) for the spin-up"),
    Document("params-file", "config/params.yaml", _params_file,
             summary="the simulator's ROS params file with every default"),
    Document("urdf", "urdf/viscobeam_arm.urdf", _urdf, summary="the URDF of the defaults"),
    Document("simulator-parameters", "docs/simulator.md", _simulator_parameters,
             _markers("simulator-parameters"), "the simulator's parameter table"),
    Document("pd-parameters", "docs/control.md", _controller_parameters("pd"),
             _markers("pd-parameters"), "the PD controller's parameter table"),
    Document("lqg-parameters", "docs/control.md", _controller_parameters("lqg"),
             _markers("lqg-parameters"), "the LQG controller's parameter table"),
    Document("control-robustness", "docs/control.md", _robustness,
             _markers("lqg-robustness"), "the LQG's robustness to the payload (12 runs)"),
    Document("control-lab-arm", "docs/control.md", _lab_arm, _markers("lab-arm"),
             "PD and LQG on ideal sensors and the lab arm's, table and figure"),
    Document("control-profiles", "docs/control.md", _profiles, _markers("profile-study"),
             "step against minimum-jerk move, table and figure"),
    Document("mpc-parameters", "docs/control.md", _controller_parameters("mpc"),
             _markers("mpc-parameters"), "the MPC controller's parameter table"),
    Document("control-comparison", "docs/control.md", _comparison,
             _markers("control-comparison"),
             "PD, shapers, LQG and MPC side by side, and their robustness (63 runs)"),
    Document("mc-study", "docs/studies.md", _monte_carlo,
             ("<!-- mc-study:begin -->", "<!-- mc-study:end -->"),
             "the Monte Carlo example (1,000 sweep runs, minutes)", slow=True),
    Document("identification-example", "docs/identification.md", _identification,
             _markers("identification-example"),
             "the worked example: identify a hidden rig, LQG on the fitted and nominal twins"),
)


def find(name: str) -> Document:
    """The document called ``name``; ``KeyError`` naming the known ones."""
    for doc in DOCUMENTS:
        if doc.name == name:
            return doc
    raise KeyError(f"unknown document {name!r}; known: "
                   f"{', '.join(d.name for d in DOCUMENTS)}")


def main(argv: Sequence[str] | None = None) -> int:
    """``./dev docs [NAME ...] [--all] [--list]``: regenerate the generated documents."""
    parser = argparse.ArgumentParser(prog="./dev docs", description=main.__doc__)
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help="documents to regenerate (default: every one not slow)")
    parser.add_argument("--all", action="store_true", help="the slow ones too")
    parser.add_argument("--list", action="store_true", help="list the documents and exit")
    args = parser.parse_args(argv)
    if args.list:
        for doc in DOCUMENTS:
            print(f"{doc.name:22} {doc.path:26} {doc.summary}{' (slow)' if doc.slow else ''}")
        return 0
    try:
        chosen = [find(n) for n in args.names] if args.names else \
            [d for d in DOCUMENTS if args.all or not d.slow]
    except KeyError as exc:
        parser.error(exc.args[0])
    root = SOURCE_ROOT
    if not (root / "docs").is_dir():
        print(f"./dev docs: error: {root} is not a source checkout (no docs/): the generated "
              f"documents live in the repository", file=sys.stderr)
        return 2
    for doc in chosen:
        try:
            doc.write(root, doc.render(root))
        except DocumentError as exc:
            print(f"./dev docs: error: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {doc.path} ({doc.name})")
    return 0
