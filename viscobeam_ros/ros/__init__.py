"""The ROS 2 layer, the only one importing rclpy: the simulator (plain and lifecycle),
controller and recorder nodes, the bag player, their parameter declarations, diagnostics, the
process lifecycle, and the composition the launch files and the demo's launcher share.

Interfaces: docs/simulator.md, docs/control.md, docs/recording.md.
"""
