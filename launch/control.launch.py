"""ros2 launch viscobeam_ros control.launch.py [controller:=pd|lqg] [record:=true] ...

The simulator, a controller (same plant, on the simulator's /clock by default) and, with
record:=true, the recorder.  The arguments and the nodes are described in
viscobeam_ros/ros/composition.py, the one definition viscobeam demo uses too; list them with
`ros2 launch viscobeam_ros control.launch.py --show-args`.  docs/simulator.md, "Launch files".
"""

from viscobeam_ros.ros.composition import launch_description


def generate_launch_description():
    return launch_description("control.launch.py")
