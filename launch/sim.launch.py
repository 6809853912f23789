"""ros2 launch viscobeam_ros sim.launch.py [namespace:=arm1] [config:=soft_arm.yaml] ...

The simulator (plain, or managed with managed:=true), optionally with robot_state_publisher.
The arguments and the nodes are described in viscobeam_ros/ros/composition.py, the one
definition viscobeam demo uses too; list them with `ros2 launch viscobeam_ros sim.launch.py
--show-args`.  docs/simulator.md, "Launch files".
"""

from viscobeam_ros.ros.composition import launch_description


def generate_launch_description():
    return launch_description("sim.launch.py")
