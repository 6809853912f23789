"""``viscobeam shaper`` and ``viscobeam control --shaper`` (in-process): the printed
impulses, duration and insensitivity, the plot, the shaped column, and bad input (one line,
exit 2).  The shaper formulas themselves: test/control/test_shaping.py.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_usage_error, read_columns, run

from viscobeam_ros.control.shaping import ShaperMode, design, shaper_for_model
from viscobeam_ros.io.config import load_config

SOFT_ARM = Path(__file__).resolve().parents[2] / "config" / "soft_arm.yaml"
#: The printout's 6 decimals of s and of amplitudes: half a unit of the last digit.
PRINTED = 5e-7


def _impulses(out: str) -> np.ndarray:
    return np.array([[float(t), float(a)] for t, a in
                     re.findall(r"^\s+\d+:\s+([\d.]+): ([\d.]+)$", out, flags=re.M)])


def test_shaper_prints_the_models_impulses_duration_and_band(capsys, tmp_path):
    plot = tmp_path / "zvd.png"
    status, out, err = run(capsys, "shaper", "--config", SOFT_ARM, "--type", "zvd",
                           "--modes", "1,2", "--plot", plot)
    assert status == 0, err
    expected = shaper_for_model(load_config(SOFT_ARM), "zvd", "1,2")
    np.testing.assert_allclose(_impulses(out), np.column_stack([expected.times,
                                                                expected.amplitudes]),
                               rtol=0, atol=PRINTED)
    assert f"duration:         {expected.duration:.6g} s" in out
    for k, mode in enumerate(expected.modes, start=1):
        low, high = expected.insensitivity(mode)
        line = re.search(rf"insensitivity {k}:\s+residual <= 5 % for (\S+) \.\. (\S+) Hz", out)
        assert line, out
        assert float(line.group(1)) == pytest.approx(low, rel=1e-4)   # 5 significant digits
        assert float(line.group(2)) == pytest.approx(high, rel=1e-4)
    assert plot.stat().st_size > 10_000 and plot.read_bytes()[:4] == b"\x89PNG"


def test_shaper_of_a_mode_given_by_hand(capsys):
    status, out, err = run(capsys, "shaper", "--type", "ei", "--mode", "2.0,0.0",
                           "--tolerance", "0.05")
    assert status == 0, err
    expected = design("ei", [ShaperMode(2.0, 0.0)], 0.05)
    np.testing.assert_allclose(_impulses(out)[:, 1], [0.2625, 0.475, 0.2625], atol=PRINTED)
    np.testing.assert_allclose(_impulses(out)[:, 0], expected.times, atol=PRINTED)
    # the undamped EI band is 0.8003 .. 1.1997 f (closed form): 39.95 % of 2 Hz
    assert "for 1.6005 .. 2.3995 Hz (39.95 % of 2 Hz)" in out


@pytest.mark.parametrize("argv, needles", [
    (("--type", "zvd", "--config", SOFT_ARM, "--modes", "9"), ("--modes", "8 oscillating",
                                                               "no mode 9")),
    (("--type", "zvd", "--modes", "0"), ("--modes", "'0'")),
    (("--type", "zv", "--mode", "0,0.01"), ("--mode", "frequency 0.0 Hz", "> 0 Hz")),
    (("--type", "zv", "--mode", "-3,0.01"), ("--mode", "frequency -3.0 Hz")),
    (("--type", "zv", "--mode", "3,1.0"), ("--mode", "damping 1.0", "[0, 1)")),
    (("--type", "zv", "--mode", "3,1.5"), ("--mode", "damping 1.5")),
    (("--type", "zv", "--mode", "3"), ("--mode", "F_HZ,ZETA")),
    (("--type", "ei", "--mode", "3,0.5"), ("--type", "damping <= 0.3")),
    (("--type", "zv", "--mode", "3,0.1", "--modes", "1"), ("--mode", "--modes")),
    (("--type", "zv", "--mode", "3,0.1", "--tolerance", "0"), ("--tolerance",)),
    (("--type", "none", "--mode", "3,0.1"), ("--type", "invalid choice")),
    (("--type", "zv", "--mode", "3,0.1", "--plot", "x.txt"), ("--plot", ".png")),
])
def test_shaper_bad_input_is_one_line(capsys, argv, needles):
    status, out, err = run(capsys, "shaper", *argv)
    assert_usage_error(status, out, err, *needles)


def test_control_with_a_shaper_writes_the_shaped_reference(capsys, tmp_path):
    csv = tmp_path / "run.csv"
    status, out, err = run(capsys, "control", "--controller", "pd", "--config", SOFT_ARM,
                           "--target", "1", "--duration", "0.5", "--shaper", "zvd",
                           "--output", csv)
    assert status == 0, err
    assert re.search(r"shaper:\s+zvd on 1 mode\(s\) \(2\.959 Hz\), 3 impulses over 0\.338 s",
                     out), out
    columns = read_columns(csv)
    shaper = shaper_for_model(load_config(SOFT_ARM), "zvd")
    levels = np.cumsum(shaper.amplitudes)
    # a staircase of the three impulses (sampled at 100 Hz): exactly their partial sums
    assert set(np.round(columns["shaped_reference"], 12)) == set(np.round(levels, 12))
    assert np.all(columns["reference"] == 1.0)


@pytest.mark.parametrize("argv, needles", [
    (("--shaper-modes", "12"), ("--shaper-modes", "no mode 12")),
    (("--shaper-modes", "a"), ("--shaper-modes", "e.g. 1 or 1,2")),
    (("--shaper", "zvx"), ("--shaper", "invalid choice")),
    (("--shaper-tolerance", "-1"), ("--shaper-tolerance",)),
])
def test_control_shaper_bad_input_is_one_line(capsys, argv, needles):
    status, out, err = run(capsys, "control", "--controller", "pd", "--config", SOFT_ARM,
                           "--target", "1", "--duration", "0.1", "--shaper", "zvd", *argv)
    assert_usage_error(status, out, err, *needles)
