"""The LQG payload-robustness table of docs/control.md, measured (not a timing benchmark).

Designs the LQG on the soft arm (``config/soft_arm.yaml``) with the study's payload and
flexible joint (:data:`viscobeam_ros.control.robustness.STUDY_EXTENSIONS`), runs the 1 rad
manoeuvre on plants with other payloads and prints the Markdown table; ``--write`` replaces
the table between the ``lqg-robustness`` markers of docs/control.md.  Usage::

    python bench/robustness_table.py [--write]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import common

from viscobeam_ros.control.robustness import (STUDY_EXTENSIONS, payload_robustness,
                                              robustness_markdown)
from viscobeam_ros.io.config import find_config, load_config

#: The document and the markers around the generated table.
DOC = Path(__file__).resolve().parents[1] / "docs" / "control.md"
BEGIN, END = "<!-- lqg-robustness -->\n", "<!-- /lqg-robustness -->"


def table() -> str:
    """Measure and render the table (about 12 closed-loop runs of 6 s)."""
    params = load_config(find_config("soft_arm.yaml")).with_values(STUDY_EXTENSIONS)
    return robustness_markdown(payload_robustness(params))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true",
                        help="replace the table in docs/control.md instead of printing it")
    args = parser.parse_args(argv)
    text = table()
    if not args.write:
        sys.stdout.write(text)
        return 0
    if not common.write_between_markers(DOC, BEGIN, END, text):
        return 2
    print(f"wrote the table to {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
