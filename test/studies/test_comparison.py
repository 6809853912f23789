"""The side-by-side study of docs/control.md, "Side by side": rows of its table and of the
robustness table recomputed (a subset: the whole study is 63 runs, ~40 s) and checked
against the document, with the issue's targets on them."""

from pathlib import Path

import pytest
from doc_tables import assert_fresh

from viscobeam_ros.io.config import load_config
from viscobeam_ros.studies.comparison import (comparison_table, first_mode_hz, method_run,
                                              robustness_study, robustness_table,
                                              with_payload_for)

ROOT = Path(__file__).resolve().parents[2]
HINT = "regenerate with: ./dev docs control-comparison"
#: Closed-loop metrics printed to 3-4 digits: within 1e-3 relative plus the last printed
#: digit (their rounding between machines is ~1e-12 relative).
RTOL = 1e-3


@pytest.fixture(scope="module")
def arms():
    return (load_config(ROOT / "config" / "soft_arm.yaml"),
            load_config(ROOT / "config" / "lab_arm.yaml"))


@pytest.fixture(scope="module")
def doc():
    return (ROOT / "docs" / "control.md").read_text(encoding="utf-8")


def test_step_rows_of_the_table_and_the_targets(arms, doc):
    soft, lab = arms
    runs = {m: method_run(m, soft, soft, "soft_arm", "step", False)
            for m in ("PD", "PD + ZVD", "LQG", "MPC")}
    runs["lab MPC"] = method_run("MPC", lab, lab, "lab_arm", "step", True)
    table = comparison_table(list(runs.values()))
    assert_fresh(table.splitlines()[2:], doc, HINT, rtol=RTOL)
    m = {k: r.metrics for k, r in runs.items()}
    # the targets: ZVD leaves >= 10x less residual vibration than PD (measured 12.6x)
    # for at most one period of the first mode more settling (0.18 s of 0.34 s measured)
    period = 1.0 / first_mode_hz(soft)
    assert m["PD + ZVD"].residual_rms * 10 <= m["PD"].residual_rms
    assert m["PD + ZVD"].settling_time - m["PD"].settling_time <= period
    # the MPC's (bench/bench_mpc.py has them all): overshoot, settling, residual
    assert m["MPC"].overshoot <= 0.005
    assert m["MPC"].settling_time <= m["LQG"].settling_time
    assert m["MPC"].residual_rms <= m["LQG"].residual_rms
    assert max(m[k].voltage_peak for k in m) <= 10.0
    assert all(r.energy > 0 for r in runs.values())


def test_payload_bisection_hits_the_frequency_error(arms):
    soft, _ = arms
    for ratio in (0.7, 0.85):
        f = first_mode_hz(with_payload_for(soft, ratio)) / first_mode_hz(soft)
        # 1e-6: 40 halvings of a 5 kg bracket (5e-12 kg) shift the mode far less
        assert f == pytest.approx(ratio, abs=1e-6)


def test_a_robustness_row_is_the_documents(arms, doc):
    """The PD + ZV row (five cheap runs): its residual grows as the plant's mode rises above
    the design's (a heavier plant vibrates less under PD at all: not a notch here)."""
    soft, _ = arms
    runs = robustness_study(soft, methods=("PD + ZV",))
    row = robustness_table(runs).splitlines()[2]
    assert_fresh([row], doc, HINT, rtol=RTOL)
    rms = [r.metrics.residual_rms for r in runs]  # errors -30 % .. +30 %
    assert rms[2] < rms[3] < rms[4]
    assert all(abs(r.extra["measured_error"] - r.extra["error"]) < 1e-6 for r in runs)
