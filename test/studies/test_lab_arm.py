"""The lab-arm hardware profile (``config/lab_arm.yaml``) and the study of docs/control.md,
"On real sensors: the lab arm"; the offline loop with sensors and amplifier.  No ROS."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from doc_tables import assert_fresh
from viscobeam_ros.cli import main as cli
from viscobeam_ros.control.closed_loop import closed_loop
from viscobeam_ros.control.controllers import make_controller
from viscobeam_ros.studies.sensors import sensor_study, sensor_table
from viscobeam_ros.io.config import load_config, render_config_yaml
from viscobeam_ros.model.system import ArmSystem

ROOT = Path(__file__).resolve().parents[2]
SOFT_ARM = ROOT / "config" / "soft_arm.yaml"
LAB_ARM = ROOT / "config" / "lab_arm.yaml"


def test_lab_arm_is_the_soft_arm_with_sensors_and_amplifier_and_is_generated():
    lab, soft = load_config(LAB_ARM), load_config(SOFT_ARM)
    differ = {k for k, v in lab.to_flat().items() if soft.to_flat()[k] != v}
    assert differ and all(k.startswith(("sensors.", "actuator.")) for k in differ), differ
    assert lab.sensors.encoder_counts == 4096 and lab.sensors.delay_ticks == 1
    assert lab.sensors.tip_lowpass_hz == 50.0 and 1e-5 <= lab.sensors.tip_noise <= 5e-5
    assert lab.actuator.voltage_resolution == 20.0 / 4096  # 12 bits over +-10 V
    header, _, body = LAB_ARM.read_text().partition("\nbeam:\n")
    assert all(line.startswith("#") for line in header.splitlines())
    assert "beam:\n" + body == render_config_yaml(lab, header=())


@pytest.fixture(scope="module")
def study():
    return sensor_study(load_config(SOFT_ARM), load_config(LAB_ARM))


def test_the_docs_table_is_the_study_s(study):
    # metrics of seeded closed loops printed to 3-4 digits: within 1e-3 relative plus the last
    # printed digit (their rounding between machines is ~1e-12; a quantised encoder count
    # flipped by it would move a metric by far less than 1e-3 of its value)
    assert_fresh(sensor_table(study), (ROOT / "docs" / "control.md").read_text(encoding="utf-8"),
                 "regenerate with: ./dev docs control-lab-arm", rtol=1e-3)


def test_what_the_kalman_filter_buys_on_the_lab_arm(study):
    runs = {(r.label, r.sensors): r for r in study}
    ideal_pd, lab_pd = runs["PD", "ideal"].metrics, runs["PD", "lab_arm"].metrics
    lab_lqg = runs["LQG (use_hub_rate = false)", "lab_arm"].metrics
    # the encoder's rate (1.5 rad/s per count and tick) through kd makes PD ring more
    assert lab_pd.residual_rms > 3 * ideal_pd.residual_rms
    # the LQG that estimates the rate from the angle keeps its ideal-sensor behaviour
    assert lab_lqg.residual_rms < 0.1 * lab_pd.residual_rms
    assert lab_lqg.final_error < 0.01 and not math.isnan(lab_lqg.settling_time)
    # the applied voltage is a whole number of DAC steps
    q = 20.0 / 4096
    steps = runs["PD", "lab_arm"].result.voltage / q
    np.testing.assert_allclose(steps, np.rint(steps), rtol=0, atol=1e-9)


def test_offline_loop_sees_delayed_samples_at_their_stamps():
    """With a delay of d ticks the controller is called at t_j (the stamp) for the sample
    taken at t_j, once it is published at t_{j + d}; its voltage acts from t_{j + d}."""
    params = load_config(SOFT_ARM).with_values({"sensors.delay_ticks": 3})
    controller = make_controller("pd", params)
    calls = []
    update = controller.update

    def recording(t, measurement):
        calls.append((t, measurement.theta))
        return update(t, measurement)
    controller.update = recording
    result = closed_loop(ArmSystem(params), controller, 1.0, 0.1)
    assert [round(t * 1e3) for t, _ in calls] == list(range(0, 91, 10))
    # the voltage acts 3 ticks after each sample instant
    changes = np.nonzero(np.diff(result.voltage))[0] + 1
    assert set(changes) <= {k + 3 for k in range(0, 100, 10)}
    assert result.voltage[:3].tolist() == [0.0, 0.0, 0.0] and result.voltage[3] > 0.0


def test_cli_control_refuses_current_mode(capsys):
    status = cli.main(["control", "--controller", "pd", "--target", "1", "--duration", "1",
                       "--set", "actuator.mode=current"])
    _, err = capsys.readouterr()
    assert status == 2 and "actuator.mode = current" in err and len(err.splitlines()) == 1
