"""The ROS 2 layer, the only one importing rclpy: the simulator, controller and recorder
nodes, their parameter declarations, the process lifecycle and the demo's launcher.

Interfaces: docs/simulator.md, docs/control.md, docs/recording.md.
"""
