"""The overrun comparison of bench/bench_view.py: the interval of two Poisson rates' ratio."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import bench_view  # noqa: E402

#: Monte Carlo draws of the coverage check, and the least coverage accepted: the
#: Clopper-Pearson interval is conservative (at least 95 %); 0.94 is two standard errors
#: (0.005 each at 2000 draws) below its level.
DRAWS = 2000
LEAST_COVERAGE = 0.94


def test_the_interval_is_symmetric_and_narrows_with_the_counts():
    low, high = bench_view.rate_ratio_interval(22, 17)
    back = bench_view.rate_ratio_interval(17, 22)
    assert back == pytest.approx((1 / high, 1 / low), rel=1e-12)
    assert low < 22 / 17 < high
    assert low < 1 < high  # 22 against 17 resolves nothing
    wide = bench_view.rate_ratio_interval(1000, 1000)
    narrow = bench_view.rate_ratio_interval(20000, 20000)
    assert 0.9 < wide[0] < 1 < wide[1] < 1.1
    assert wide[0] < narrow[0] < 1 < narrow[1] < wide[1]
    assert bench_view.rate_ratio_interval(0, 0) == (0.0, np.inf)
    assert bench_view.rate_ratio_interval(0, 5)[0] == 0.0


def test_the_interval_covers_the_true_ratio():
    rng = np.random.default_rng(25)
    ratio, baseline_rate = 1.5, 12.0
    events = rng.poisson(ratio * baseline_rate, DRAWS)
    baseline = rng.poisson(baseline_rate, DRAWS)
    covered = [lo <= ratio <= hi for lo, hi in
               (bench_view.rate_ratio_interval(int(a), int(b)) for a, b in zip(events, baseline))]
    assert np.mean(covered) >= LEAST_COVERAGE
