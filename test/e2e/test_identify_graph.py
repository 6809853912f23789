"""End-to-end: an excitation run of a hidden "rig" recorded on the ROS graph, identified
from its bag with ``viscobeam identify`` from config/lab_arm.yaml, and the fitted config
loaded by the simulator node as its ``config_file``.

The simulator (lock-step, the rig's config), the recorder and the exciter (a PRBS) run as
processes (test/excitation_runs.py).
The checks are on the identified values against the rig's, which the fit never sees, and on
the parameters the simulator node declares from the fitted file.  docs/identification.md.
"""

import rclpy
import pytest
from rclpy.parameter import Parameter

from cli_helpers import run
from excitation_runs import record_excitation, signal_parameters
from viscobeam_ros.io.config import find_config, load_config, render_config_yaml
from viscobeam_ros.ros.simulator_node import SimulatorNode

LAB = find_config("lab_arm.yaml")
#: The hidden rig: the five keys of the issue's target changed 12-20 % from the lab arm.
RIG = {"beam.youngs_modulus": 8.4e10, "beam.viscosity": 3.2e7, "hub.inertia": 0.020,
       "motor.torque_constant": 0.056, "motor.resistance": 1.05, "sensors.seed": 11}
#: Simulated seconds: above the lab arm's 1.69 s minimum (5 periods of its first mode).
DURATION = 1.8
#: The issue's tolerances: 2 % on these keys, 20 % on the viscosity.
TOLERANCE = {"beam.youngs_modulus": 0.02, "hub.inertia": 0.02,
             "motor.torque_constant": 0.02, "motor.resistance": 0.02,
             "beam.viscosity": 0.20}


def test_a_graph_recording_identifies_the_rig(tmp_path, ros_domain, capsys):
    rig = tmp_path / "rig.yaml"
    rig.write_text(render_config_yaml(load_config(LAB).with_values(RIG)))
    bag = tmp_path / "bag"
    signal = signal_parameters("prbs", amplitude=3.0, bit_period=0.05, seed=1)
    out = record_excitation(ros_domain, tmp_path, rig, signal, DURATION, bag)
    assert out["exit"] == {"exciter": 0, "simulator": 0, "recorder": 0}
    fitted = tmp_path / "fitted.yaml"
    status, stdout, err = run(capsys, "identify", bag, "--config", LAB, "--fit",
                              ",".join(TOLERANCE), "--output", fitted)
    assert status == 0, err
    values = load_config(fitted).to_flat()
    for key, tolerance in TOLERANCE.items():
        assert values[key] == pytest.approx(RIG[key], rel=tolerance), (key, stdout)
    # the fitted file is a simulator config: the node declares its values
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        node = SimulatorNode(context=context, parameter_overrides=[
            Parameter("config_file", value=str(fitted))])
        for key in TOLERANCE:
            assert node.get_parameter(key).value == values[key]
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
