"""The hardware-in-the-loop rig without ROS: the simulator core the nodes compose.

``core`` (:class:`~viscobeam_ros.rig.core.SimulatorCore`: plant, sensors, actuator, command
latch, tick, reset, pause, status numbers), ``loop`` (the paced loop thread that ticks it,
given a clock and a publish function), ``lockstep`` (the lock-step gate) and ``loop_stats``
(timing statistics).  Imports model and sim only, never rclpy; ``ros/`` translates between
ROS and this API.  docs/simulator.md, "How the loop is driven".
"""
