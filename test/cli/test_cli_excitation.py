"""Tests of the excitation options of ``viscobeam simulate`` (``--voltage-chirp``,
``--voltage-prbs``, ``--voltage-multisine``, the ``--torque-*`` equivalents, ``--input-offset``):
the CSV's input column is the signal of :mod:`viscobeam_ros.sim.signals`, bad values are one
line and exit 2."""

import numpy as np
import pytest

from cli_helpers import assert_usage_error, read_columns, run
from viscobeam_ros.sim.signals import Chirp, Multisine, Prbs

DURATION = 0.2
RUN = ["--duration", str(DURATION)]


@pytest.mark.parametrize("option, value, signal, column", [
    ("--voltage-chirp", "4,1,60,log", Chirp(4.0, 1.0, 60.0, DURATION, log=True, offset=0.5),
     "voltage"),
    ("--voltage-prbs", "3,0.004,9", Prbs(3.0, 0.004, DURATION, seed=9, offset=0.5), "voltage"),
    ("--voltage-multisine", "2,5,100,4",
     Multisine(2.0, 5.0, 100.0, DURATION, seed=4, offset=0.5), "voltage"),
    ("--torque-chirp", "0.1,2,50", Chirp(0.1, 2.0, 50.0, DURATION, offset=0.5,
                                         drive="torque"), "hub_torque"),
])
def test_excitation_option_drives_the_run_with_the_signal(capsys, tmp_path, option, value,
                                                          signal, column):
    out_csv = tmp_path / "run.csv"
    status, out, err = run(capsys, "simulate", option, value, "--input-offset", "0.5", *RUN,
                           "--output", out_csv)
    assert status == 0, err
    col = read_columns(out_csv)
    steps = col["t"][:-1]  # the last row's input is held over no step
    expected = signal.samples(steps, 1e-3)[:, 0]
    # the CSV's numbers are printed with 17 significant digits (round-trip exact)
    np.testing.assert_array_equal(col[column][:-1], expected)
    assert f"drive {signal.drive}" in out


def test_torque_prbs_and_multisine_use_the_torque_drive(capsys):
    for option in ("--torque-prbs", "--torque-multisine"):
        value = "0.05,0.01" if option.endswith("prbs") else "0.05,5,50"
        status, out, err = run(capsys, "simulate", option, value, *RUN)
        assert status == 0, err
        assert "drive torque" in out


@pytest.mark.parametrize("args, needles", [
    (["--voltage-chirp", "5,1"], ["--voltage-chirp", "AMP,F0,F1[,log]"]),
    (["--voltage-chirp", "5,1,4,lin"], ["--voltage-chirp", "'log'"]),
    (["--voltage-chirp", "5,1,600"], ["--voltage-chirp", "Nyquist"]),
    (["--voltage-chirp", "5,0,10,log"], ["--voltage-chirp", "> 0 Hz"]),
    (["--voltage-chirp", "1e9,1,10"], ["--voltage-chirp", "AMP"]),
    (["--voltage-prbs", "3,0.0001"], ["--voltage-prbs", "shorter than the step"]),
    (["--voltage-prbs", "3,0.01,x"], ["--voltage-prbs", "SEED"]),
    (["--voltage-prbs", "3,nan"], ["--voltage-prbs", "BIT_PERIOD"]),
    (["--voltage-multisine", "2,40,1"], ["--voltage-multisine", "F0 must be <= F1"]),
    (["--voltage-multisine", "2,0.1,0.2"], ["--voltage-multisine", "no harmonic"]),
    (["--torque-multisine", "2,1,10,-3"], ["--torque-multisine", "SEED"]),
    (["--voltage-square", "5,1", "--input-offset", "1"], ["--input-offset", "only"]),
    (["--voltage-chirp", "9999,1,10", "--input-offset", "9"], ["--voltage-chirp", "offset"]),
    (["--voltage-chirp", "1,1,10", "--voltage-prbs", "1,0.01"], ["not allowed"]),
])
def test_bad_excitation_values_are_one_line_exit_2(capsys, args, needles):
    assert_usage_error(*run(capsys, "simulate", *args, *RUN), *needles)
