"""PD and LQG on ideal sensors and on the lab arm's (docs/control.md), measured.

Runs :func:`viscobeam_ros.control.sensor_study.sensor_study` on ``config/soft_arm.yaml``
(ideal sensors) and ``config/lab_arm.yaml`` (its sensors and amplifier), prints the Markdown
table; ``--write`` replaces the table between the ``lab-arm`` markers of docs/control.md
and draws ``docs/figures/control_lab_arm.png``.  Not a timing benchmark.  Usage::

    python bench/lab_arm_study.py [--write]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import common

from viscobeam_ros.control.sensor_study import sensor_study, sensor_table
from viscobeam_ros.io.config import find_config, load_config
from viscobeam_ros.viz.runs import plot_sensor_study

ROOT = Path(__file__).resolve().parents[1]
#: The document, the markers around the generated table, and the figure.
DOC = ROOT / "docs" / "control.md"
FIGURE = ROOT / "docs" / "figures" / "control_lab_arm.png"
BEGIN, END = "<!-- lab-arm -->\n", "<!-- /lab-arm -->"


def study():
    """The five manoeuvres (about 5 closed-loop runs of 4 s)."""
    return sensor_study(load_config(find_config("soft_arm.yaml")),
                        load_config(find_config("lab_arm.yaml")))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true",
                        help="replace the table in docs/control.md and draw the figure")
    args = parser.parse_args(argv)
    runs = study()
    text = sensor_table(runs)
    if not args.write:
        sys.stdout.write(text)
        return 0
    if not common.write_between_markers(DOC, BEGIN, END, text):
        return 2
    plot_sensor_study(runs, FIGURE, "1 rad on the soft arm: ideal sensors (dashed) and the "
                                    "lab arm's (solid)")
    print(f"wrote the table to {DOC} and the figure to {FIGURE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
