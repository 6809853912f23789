# Parameters of the viscobeam_ros simulator node (ROS 2 params-file format, SI units).
# Generated from viscobeam_ros/ros/parameters.py and the model core
# (viscobeam_ros/model/parameters.py), the one source of truth for defaults and ranges:
#   python -m viscobeam_ros.ros.parameters > config/params.yaml
# Use: ros2 run viscobeam_ros simulator --ros-args --params-file <this file>
# The section /**/viscobeam_simulator reaches the simulator in any namespace (__ns:=/arm1)
# and no other node (the controllers' rate_hz and voltage_limit mean something else).
# Floating-point parameters must be written with a '.', e.g. 2.0 (ROS types are strict).
/**/viscobeam_simulator:
  ros__parameters:
    # integration and publication rate; dt = 1 / rate_hz
    #   allowed: an integer >= 1 and <= 100000 (Hz); read-only (set at start): dt is the simulation time step and the stamp grid
    rate_hz: 1000
    # integrator substeps per tick
    #   allowed: an integer >= 1 and <= 1000; applied by rebuilding the model at the current state
    substeps: 1
    # fixed-step integrator of the model core (default: the core's, as in viscobeam simulate)
    #   allowed: one of auto, exponential, midpoint, central-difference; applied by rebuilding the model at the current state
    integrator: "auto"
    # simulated seconds per wall-clock second; 0 = as fast as possible
    #   allowed: 0 (off) or >= 0.001 and <= 1000; applied at the next tick
    real_time_factor: 1.0
    # unpaced runs (real_time_factor 0) publish the sensors and /clock every k-th tick, so an as-fast-as-possible run is not capped by the cost of publishing; paced runs publish every tick
    #   allowed: an integer >= 1 and <= 100000; applied at the next tick
    publish_every: 1
    # publish /clock with the simulation time (stamps then start at 0); needed by use_sim_time nodes whenever real_time_factor != 1
    #   allowed: true or false; read-only (set at start): it fixes the time origin of the stamps (0 with /clock, else start time)
    publish_clock: false
    # core YAML model config (e.g. soft_arm.yaml: a path, or a file name in share/viscobeam_ros/config) giving the defaults of the model keys; empty: the core defaults; the dotted model keys override it
    #   allowed: any string; read-only (set at start): it gives the model keys their values at start
    config_file: ""
    # start with integration paused (resume with ~/pause false or use ~/step)
    #   allowed: true or false; read-only (set at start): it only describes the start
    start_paused: false
    # watchdog: the voltage drops to 0 after this much simulation time without a valid command; 0 disables it
    #   allowed: 0 (off) or >= 0.001 and <= 3600 (s); applied at the next tick
    command_timeout: 1.0
    # the amplifier's supply: voltage commands are clipped to +-voltage_limit, a current-mode drive saturates there
    #   allowed: >= 0.001 and <= 10000 (V); applied at the next tick
    voltage_limit: 24.0
    # lock-step: after publishing a measurement set stamped on the command grid (every lockstep_period ticks) do not integrate further until a command arrives; requires publish_clock
    #   allowed: true or false; read-only (set at start): it fixes how the loop is driven
    lockstep: false
    # ticks between two lock-step command instants (the controller period / dt: 10 for a 100 Hz controller at 1 kHz)
    #   allowed: an integer >= 1 and <= 100000; read-only (set at start): it fixes the command grid
    lockstep_period: 1
    # wall-clock seconds a lock-step instant waits for its command before the held command acts (counted as missed); 0 waits for ever
    #   allowed: 0 (off) or >= 0.001 and <= 3600 (s); applied at the next tick
    lockstep_timeout: 0.0
    # hub disturbance torque commands are clipped to +-disturbance_limit
    #   allowed: >= 0 and <= 1e+06 (N m); applied at the next tick
    disturbance_limit: 20.0
    # name of the hub joint in joint_states and in the robot description
    #   allowed: any string; applied at the next tick
    joint_name: "hub_joint"
    # name of the motor-side joint (gearbox output) in joint_states, published after the hub joint when joint.flexible is true
    #   allowed: any string; applied at the next tick
    motor_joint_name: "motor_joint"
    # fixed frame at the hub axis: the beam marker's frame and the root link of the robot description
    #   allowed: any string; applied at the next tick
    frame_id: "base_link"
    # frame of tip/position: turns with the hub, x along the undeformed link (the robot description's hub link)
    #   allowed: any string; applied at the next tick
    hub_frame_id: "hub_link"
    # hub angle of the rest state at start and after ~/reset
    #   allowed: >= -10000 and <= 10000 (rad); used at the next ~/reset
    initial_angle: 0.0
    # rate of the visualisation outputs beam/marker and beam/joint_states in simulation time (every round(rate_hz / marker_rate_hz) ticks); 0 disables them
    #   allowed: 0 (off) or >= 0.01 and <= 1000 (Hz); applied at the next tick
    marker_rate_hz: 30.0
    # exaggeration of the deflection drawn by the marker (marker only)
    #   allowed: >= 0 and <= 1e+06; applied at the next tick
    marker_deflection_scale: 1.0
    beam:
      # link length L
      #   allowed: >= 0.001 and <= 1000 (m); applied by rebuilding the model at the current state
      length: 1.0
      # mass per unit length rho
      #   allowed: >= 1e-06 and <= 100000 (kg/m); applied by rebuilding the model at the current state
      mass_per_length: 1.0
      # Young's modulus E
      #   allowed: >= 1000 and <= 1e+13 (Pa); applied by rebuilding the model at the current state
      youngs_modulus: 1000000.0
      # area moment of the cross-section I (EI = E*I)
      #   allowed: >= 1e-24 and <= 10 (m^4); applied by rebuilding the model at the current state
      second_moment: 0.00148
      # Kelvin-Voigt viscosity eta (damping C = eta/E * K)
      #   allowed: >= 0 and <= 1e+16 (Pa s); applied by rebuilding the model at the current state
      viscosity: 35.0
      # hub radius r (the beam root is at x = r)
      #   allowed: >= 0 and <= 100 (m); applied by rebuilding the model at the current state
      hub_radius: 0.075
      # finite-difference segments n (nodes 0..n, node 0 clamped)
      #   allowed: an integer >= 4 and <= 4096; read-only (set at start): it changes the size of the state vector
      segments: 8
    hub:
      # hub moment of inertia I_H
      #   allowed: >= 1e-09 and <= 1e+09 (kg m^2); applied by rebuilding the model at the current state
      inertia: 0.0174
    motor:
      # torque and back-emf constant K_m
      #   allowed: >= 1e-06 and <= 1000 (N m/A); applied by rebuilding the model at the current state
      torque_constant: 0.05
      # armature resistance R
      #   allowed: >= 1e-06 and <= 1e+06 (ohm); applied by rebuilding the model at the current state
      resistance: 1.2
      # armature inductance L'
      #   allowed: >= 1e-09 and <= 1000 (H); applied by rebuilding the model at the current state
      inductance: 0.05
      # rotor inertia J_m
      #   allowed: >= 0 and <= 1000 (kg m^2); applied by rebuilding the model at the current state
      rotor_inertia: 0.0008
      # gear ratio N (motor speed / hub speed)
      #   allowed: >= 0.001 and <= 100000; applied by rebuilding the model at the current state
      gear_ratio: 12.0
      # rigid load J of the motor-alone model (Fig. 7) only
      #   allowed: >= 1e-09 and <= 1e+09 (kg m^2); applied by rebuilding the model at the current state
      load_inertia: 0.02
    model:
      # root condition: central (w_-1 = w_1, 2nd order) or paper (backward difference of Eq. 18, 1st order)
      #   allowed: one of central, paper; applied by rebuilding the model at the current state
      stencil: "central"
      # include the centrifugal axial-force (foreshortening) stiffening of docs/paper-notes.md, item 9
      #   allowed: true or false; applied by rebuilding the model at the current state
      geometric_stiffening: true
    payload:
      # point mass at the tip x = r + L
      #   allowed: 0 (off) or >= 1e-06 and <= 1e+06 (kg); applied by rebuilding the model at the current state
      mass: 0.0
      # payload moment of inertia about the vertical axis through the tip; it turns with the tip slope
      #   allowed: 0 (off) or >= 1e-12 and <= 1e+09 (kg m^2); applied by rebuilding the model at the current state
      inertia: 0.0
    joint:
      # torsional spring and damper between the gearbox output (motor side, inertia N^2 J_m) and the hub; false: rigid joint
      #   allowed: true or false; read-only (set at start): it changes the size of the state vector
      flexible: false
      # torsional stiffness k_j of the flexible joint
      #   allowed: >= 1e-06 and <= 1e+12 (N m/rad); applied by rebuilding the model at the current state
      stiffness: 500.0
      # torsional damping c_j of the flexible joint
      #   allowed: 0 (off) or >= 1e-12 and <= 1e+09 (N m s/rad); applied by rebuilding the model at the current state
      damping: 0.0
    friction:
      # Coulomb (sliding) friction torque T_c at the gearbox output
      #   allowed: 0 (off) or >= 1e-09 and <= 1e+06 (N m); applied by rebuilding the model at the current state
      coulomb: 0.0
      # viscous friction coefficient c_v at the gearbox output
      #   allowed: 0 (off) or >= 1e-12 and <= 1e+06 (N m s/rad); applied by rebuilding the model at the current state
      viscous: 0.0
      # breakaway (static friction) torque T_s, at least friction.coulomb (0: equal to friction.coulomb)
      #   allowed: 0 (off) or >= 1e-09 and <= 1e+06 (N m); applied by rebuilding the model at the current state
      stiction: 0.0
    sensors:
      # encoder counts per hub revolution (the published angle is a whole number of counts); 0: ideal angle
      #   allowed: 0 (off) or an integer >= 4 and <= 1.07374e+09; read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      encoder_counts: 0
      # hub rate sensor: ideal, or encoder (backward difference of the quantised angle over one tick)
      #   allowed: one of ideal, encoder; read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      velocity: "ideal"
      # std of white Gaussian noise on the hub angle (added before the encoder quantisation)
      #   allowed: 0 (off) or >= 1e-12 and <= 1 (rad); read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      angle_noise: 0.0
      # std of white Gaussian noise on the hub rate
      #   allowed: 0 (off) or >= 1e-12 and <= 100 (rad/s); read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      velocity_noise: 0.0
      # std of white Gaussian noise on the tip deflection (after the anti-alias filter, as the ADC adds it)
      #   allowed: 0 (off) or >= 1e-12 and <= 1 (m); read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      tip_noise: 0.0
      # std of white Gaussian noise on the armature current
      #   allowed: 0 (off) or >= 1e-12 and <= 1000 (A); read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      current_noise: 0.0
      # constant offset of the tip deflection (strain-gauge zero error)
      #   allowed: >= -1 and <= 1 (m); read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      tip_bias: 0.0
      # cut-off of the first-order anti-alias filter of the tip channel; 0: none
      #   allowed: 0 (off) or >= 0.001 and <= 1e+06 (Hz); read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      tip_lowpass_hz: 0.0
      # a sample is published this many ticks after it was taken (stamped with the time it was taken)
      #   allowed: an integer >= 0 and <= 1000; read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      delay_ticks: 0
      # seed of the noise (PCG64): the same seed and commands give the same samples
      #   allowed: an integer >= 0 and <= 4.29497e+09; read-only (set at start): the sensor models start their noise stream, filter and delay line at start
      seed: 0
    actuator:
      # voltage: the command is the armature voltage; current: a current-mode drive tracks a current command
      #   allowed: one of voltage, current; read-only (set at start): the amplifier (and the command topic of its mode) is fixed at start
      mode: "voltage"
      # bandwidth of the current-mode drive's inner loop (first-order response); at most half the tick rate
      #   allowed: >= 0.1 and <= 50000 (Hz); read-only (set at start): the amplifier (and the command topic of its mode) is fixed at start
      current_bandwidth_hz: 250.0
      # current-mode drive: the current command is clipped to +-current_limit
      #   allowed: >= 1e-06 and <= 10000 (A); read-only (set at start): the amplifier (and the command topic of its mode) is fixed at start
      current_limit: 5.0
      # voltage-mode DAC step (the applied voltage is a whole number of steps); 0: ideal
      #   allowed: 0 (off) or >= 1e-09 and <= 100 (V); read-only (set at start): the amplifier (and the command topic of its mode) is fixed at start
      voltage_resolution: 0.0
      # the command acts this many ticks after it was latched
      #   allowed: an integer >= 0 and <= 1000; read-only (set at start): the amplifier (and the command topic of its mode) is fixed at start
      delay_ticks: 0
