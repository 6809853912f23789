"""The profile study of docs/control.md, "Trajectories": a reference step against a
minimum-jerk move, for PD and LQG, and the table the document carries."""

from pathlib import Path

from doc_tables import assert_fresh
from viscobeam_ros.io.config import load_config
from viscobeam_ros.studies.profiles import (STUDY_CONFIG, STUDY_MOVE_TIME, profile_study,
                                            profile_table)

ROOT = Path(__file__).resolve().parents[2]


def test_profile_study_and_the_table_of_the_docs():
    """The minimum-jerk move cuts the PD's residual vibration (factor 3.1 measured) and its
    peak tip deflection (89.8 -> 30.1 mm); the table in docs/control.md is this study's
    (regression snapshot of the code's own numbers)."""
    runs = profile_study(load_config(ROOT / "config" / STUDY_CONFIG), STUDY_MOVE_TIME)
    m = {(r.controller, r.profile.split(":")[0]): r.metrics for r in runs}
    assert m["pd", "minimum-jerk"].residual_rms < m["pd", "step"].residual_rms / 2
    for kind in ("pd", "lqg"):
        assert m[kind, "minimum-jerk"].tip_peak < m[kind, "step"].tip_peak / 2
        assert m[kind, "minimum-jerk"].voltage_peak < m[kind, "step"].voltage_peak
        assert m[kind, "minimum-jerk"].final_error < 1e-3
    # closed-loop metrics printed to 3-4 digits: within 1e-3 relative plus the last printed
    # digit (their rounding between machines is ~1e-12 relative)
    assert_fresh(profile_table(runs), (ROOT / "docs" / "control.md").read_text(encoding="utf-8"),
                 "regenerate with: ./dev docs control-profiles", rtol=1e-3)
