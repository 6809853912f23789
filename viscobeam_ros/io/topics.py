"""Names and message types of the topics of the ROS interface, in one place.

ROS-free, so the nodes (:mod:`viscobeam_ros.ros`), the recorder's defaults and the bag reader
(:mod:`viscobeam_ros.io.runs`) share them.  Relative names (the node's namespace applies);
the interface itself: docs/simulator.md and docs/recording.md.
"""

#: Motor voltage command, ``std_msgs/msg/Float64``, V.
VOLTAGE = "motor/voltage"
#: External hub disturbance torque command, ``std_msgs/msg/Float64``, N m.
DISTURBANCE = "hub/disturbance_torque"
#: Hub joint state (angle, rate, torque), ``sensor_msgs/msg/JointState``.
JOINT_STATES = "joint_states"
#: Current command of a current-mode drive, ``std_msgs/msg/Float64``, A.
CURRENT_COMMAND = "motor/current_command"
#: Tip deflection, ``std_msgs/msg/Float64``, m (unstamped: a convenience for plotting tools).
TIP = "tip_deflection"
#: Tip position in the hub frame, ``geometry_msgs/msg/PointStamped``, m (y: the deflection).
TIP_POSITION = "tip/position"
#: Armature current, ``std_msgs/msg/Float64``, A (unstamped: a convenience for plotting
#: tools; the stamped value is the ``joint_states`` effort ``N K_m i``).
CURRENT = "motor/current"
#: Deflection profile along the link, ``sensor_msgs/msg/JointState``.
PROFILE = "beam/deflection"
#: RViz marker of the bent link, ``visualization_msgs/msg/Marker``.
MARKER = "beam/marker"
#: Node status, ``diagnostic_msgs/msg/DiagnosticArray`` (absolute, as diagnostic_updater
#: publishes it; the status names carry the node's fully qualified name).
DIAGNOSTICS = "/diagnostics"
#: The URDF of the arm, ``std_msgs/msg/String``, transient local (as robot_state_publisher).
ROBOT_DESCRIPTION = "robot_description"
#: Hub joint and the virtual joints of the bent link (for robot_state_publisher),
#: ``sensor_msgs/msg/JointState``.
ROBOT_JOINT_STATES = "beam/joint_states"
#: Simulation time, ``rosgraph_msgs/msg/Clock`` (absolute name).
CLOCK = "/clock"
#: A controller's hub-angle reference, ``std_msgs/msg/Float64``, rad (private name).
REFERENCE = "~/reference"
#: A controller's hub trajectory, ``trajectory_msgs/msg/JointTrajectory`` (private name).
TRAJECTORY = "~/trajectory"
#: Last name component of a controller's reference topic in a bag.
REFERENCE_NAME = "reference"

#: ``std_msgs/msg/Float64``.
FLOAT64 = "std_msgs/msg/Float64"
#: ``sensor_msgs/msg/JointState``.
JOINT_STATE = "sensor_msgs/msg/JointState"

#: ``geometry_msgs/msg/PointStamped``.
POINT_STAMPED = "geometry_msgs/msg/PointStamped"

#: The topics the recorder records by default: the stamped measurements (``joint_states``
#: and ``tip/position``, which identification pairs by stamp), the command and the current.
RECORDED = (JOINT_STATES, TIP, VOLTAGE, CURRENT, TIP_POSITION)
#: Message type of each recorded topic.
RECORDED_TYPES = {JOINT_STATES: JOINT_STATE, TIP: FLOAT64, VOLTAGE: FLOAT64, CURRENT: FLOAT64,
                  TIP_POSITION: POINT_STAMPED}
