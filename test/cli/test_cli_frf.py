"""Tests of ``viscobeam frf`` (:mod:`viscobeam_ros.cli.frf`): a chirp run of ``viscobeam
simulate`` through the lab arm's sensors gives the model's first mode; the table (CSV,
Parquet) and figure; bad input is one line, exit 2."""

import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from cli_helpers import assert_usage_error, read_columns, run
from viscobeam_ros.control.frf import model_modes
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model.system import ArmSystem

LAB_ARM = Path(__file__).resolve().parents[2] / "config" / "lab_arm.yaml"


@pytest.fixture(scope="module")
def chirp_csv(tmp_path_factory):
    """12 s of a 1-8 Hz chirp through the lab arm's sensors (a CSV of simulate)."""
    from viscobeam_ros.cli import main as cli  # capsys is per test: main directly
    path = tmp_path_factory.mktemp("frf") / "chirp.csv"
    status = cli.main(["simulate", "--config", str(LAB_ARM), "--voltage-chirp", "2,1,8",
                       "--duration", "12", "--output", str(path)])
    assert status == 0
    return path


def test_frf_of_a_chirp_gives_the_models_first_mode(capsys, chirp_csv, tmp_path):
    table, figure = tmp_path / "frf.csv", tmp_path / "frf.png"
    status, out, err = run(capsys, "frf", chirp_csv, "--config", LAB_ARM, "--modes", "1",
                           "--output", table, "--plot", figure)
    assert status == 0, err
    assert "mode 1:" in out and "model" in out
    reference = model_modes(ArmSystem(load_config(LAB_ARM), "motor"))[0]
    measured = float(out.split("mode 1:")[1].split("Hz")[0])
    # 12 s only (the test's budget): 0.2 % of the model's frequency; the bench's 60 s chirp
    # gives 0.02 % (docs/benchmarks.md)
    assert measured == pytest.approx(reference.frequency_hz, rel=2e-3)
    col = read_columns(table)
    for name in ("frequency", "tip_deflection_magnitude", "tip_deflection_coherence",
                 "omega_phase_deg", "model_tip_deflection_magnitude", "current_coherence"):
        assert name in col, name
    assert np.all(np.diff(col["frequency"]) > 0)
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    parquet = tmp_path / "frf.parquet"
    assert run(capsys, "frf", chirp_csv, "--output", parquet)[0] == 0
    assert pq.read_table(parquet).column_names == [
        name for name in col if not name.startswith("model_")]


def test_frf_in_the_band_given(capsys, chirp_csv):
    """``--band 1,8`` (the chirp's): the estimate's frequencies run from 1 to 8 Hz (4 s
    segments: 0.25 Hz apart, so both ends are frequencies of it)."""
    status, out, err = run(capsys, "frf", chirp_csv, "--band", "1,8", "--modes", "1")
    assert status == 0, err
    assert re.search(r"frequencies 1 to 8 Hz", out), out
    status, out, err = run(capsys, "frf", chirp_csv, "--modes", "1")
    assert status == 0 and not re.search(r"frequencies 1 to 8 Hz", out), out


def test_bad_frf_input_is_one_line_exit_2(capsys, chirp_csv, tmp_path):
    cases = [
        ([tmp_path / "missing.csv"], "does not exist"),
        ([chirp_csv, "--output", tmp_path / "x.txt"], "--output"),
        ([chirp_csv, "--segment", "100"], "segment"),
        ([chirp_csv, "--segment", "-1"], "--segment"),
        ([chirp_csv, "--config", tmp_path / "none.yaml"], "none.yaml"),
        ([chirp_csv, "--band", "8,1"], "--band"),
        ([chirp_csv, "--band", "1"], "--band"),
        ([chirp_csv, "--band", "1,x"], "--band"),
        ([chirp_csv, "--band", "1,600"], "Nyquist"),
    ]
    pulse = tmp_path / "pulse.csv"
    assert run(capsys, "simulate", "--torque-pulse", "0.5,0.1", "--duration", "0.5",
               "--output", pulse)[0] == 0
    cases.append(([pulse], "constant"))
    for args, needle in cases:
        assert_usage_error(*run(capsys, "frf", *args), needle)


def test_shaper_from_a_recorded_run_designs_on_the_estimated_mode(capsys, chirp_csv):
    """``viscobeam shaper --frf RUN``: the shaper of the mode ``frf`` estimates from the
    run, which is the model's within the estimate's accuracy."""
    from viscobeam_ros.control.shaping import ShaperMode, design
    status, out, err = run(capsys, "shaper", "--frf", chirp_csv, "--type", "zv")
    assert status == 0, err
    reference = model_modes(ArmSystem(load_config(LAB_ARM), "motor"))[0]
    times = [float(t) for t in re.findall(r"^\s+\d+:\s+([\d.]+): ", out, flags=re.M)]
    expected = design("zv", [ShaperMode(reference.frequency_hz, reference.damping_ratio)])
    # ZV's second impulse at half the damped period: as close to the model's as the
    # estimated frequency (0.2 % for this 12 s chirp, the test above), plus the printout's
    # half unit of 1e-6 s
    assert times[1] == pytest.approx(expected.times[1], rel=2e-3, abs=5e-7)
    assert "frf" not in err


@pytest.mark.parametrize("argv, named", [
    (["--modes", "3"], "argument --modes"),           # the 12 s chirp shows one mode
    (["--config", str(LAB_ARM)], "argument --frf"),  # modes from a run or from a model
])
def test_shaper_from_a_run_bad_input_is_one_line(capsys, chirp_csv, argv, named):
    assert_usage_error(*run(capsys, "shaper", "--frf", chirp_csv, "--type", "zv", *argv),
                       named)
