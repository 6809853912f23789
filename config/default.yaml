# viscobeam_ros model parameters (SI units).
# Generated from viscobeam_ros/model/parameters.py, the one source of truth:
#   python -c 'from viscobeam_ros.io.config import render_config_yaml; print(render_config_yaml(), end="")'
# Any key may be overridden on the command line: --set beam.viscosity=0
beam:
  # link length L; allowed: >= 0.001 and <= 1000 (m)
  length: 1.0
  # mass per unit length rho; allowed: >= 1e-06 and <= 100000 (kg/m)
  mass_per_length: 1.0
  # Young's modulus E; allowed: >= 1000 and <= 1e+13 (Pa)
  youngs_modulus: 1000000.0
  # area moment of the cross-section I (EI = E*I); allowed: >= 1e-24 and <= 10 (m^4)
  second_moment: 0.00148
  # Kelvin-Voigt viscosity eta (damping C = eta/E * K); allowed: >= 0 and <= 1e+16 (Pa s)
  viscosity: 35.0
  # hub radius r (the beam root is at x = r); allowed: >= 0 and <= 100 (m)
  hub_radius: 0.075
  # finite-difference segments n (nodes 0..n, node 0 clamped); allowed: an integer >= 4 and <= 4096
  segments: 8
hub:
  # hub moment of inertia I_H; allowed: >= 1e-09 and <= 1e+09 (kg m^2)
  inertia: 0.0174
motor:
  # torque and back-emf constant K_m; allowed: >= 1e-06 and <= 1000 (N m/A)
  torque_constant: 0.05
  # armature resistance R; allowed: >= 1e-06 and <= 1e+06 (ohm)
  resistance: 1.2
  # armature inductance L'; allowed: >= 1e-09 and <= 1000 (H)
  inductance: 0.05
  # rotor inertia J_m; allowed: >= 0 and <= 1000 (kg m^2)
  rotor_inertia: 0.0008
  # gear ratio N (motor speed / hub speed); allowed: >= 0.001 and <= 100000
  gear_ratio: 12.0
  # rigid load J of the motor-alone model (Fig. 7) only; allowed: >= 1e-09 and <= 1e+09 (kg m^2)
  load_inertia: 0.02
model:
  # root condition: central (w_-1 = w_1, 2nd order) or paper (backward difference of Eq. 18, 1st order); allowed: one of central, paper
  stencil: "central"
  # include the centrifugal axial-force (foreshortening) stiffening of docs/paper-notes.md, item 9; allowed: true or false
  geometric_stiffening: true
payload:
  # point mass at the tip x = r + L; allowed: 0 (off) or >= 1e-06 and <= 1e+06 (kg)
  mass: 0.0
  # payload moment of inertia about the vertical axis through the tip; it turns with the tip slope; allowed: 0 (off) or >= 1e-12 and <= 1e+09 (kg m^2)
  inertia: 0.0
joint:
  # torsional spring and damper between the gearbox output (motor side, inertia N^2 J_m) and the hub; false: rigid joint; allowed: true or false
  flexible: false
  # torsional stiffness k_j of the flexible joint; allowed: >= 1e-06 and <= 1e+12 (N m/rad)
  stiffness: 500.0
  # torsional damping c_j of the flexible joint; allowed: 0 (off) or >= 1e-12 and <= 1e+09 (N m s/rad)
  damping: 0.0
friction:
  # Coulomb (sliding) friction torque T_c at the gearbox output; allowed: 0 (off) or >= 1e-09 and <= 1e+06 (N m)
  coulomb: 0.0
  # viscous friction coefficient c_v at the gearbox output; allowed: 0 (off) or >= 1e-12 and <= 1e+06 (N m s/rad)
  viscous: 0.0
  # breakaway (static friction) torque T_s, at least friction.coulomb (0: equal to friction.coulomb); allowed: 0 (off) or >= 1e-09 and <= 1e+06 (N m)
  stiction: 0.0
sensors:
  # encoder counts per hub revolution (the published angle is a whole number of counts); 0: ideal angle; allowed: 0 (off) or an integer >= 4 and <= 1.07374e+09
  encoder_counts: 0
  # hub rate sensor: ideal, or encoder (backward difference of the quantised angle over one tick); allowed: one of ideal, encoder
  velocity: "ideal"
  # std of white Gaussian noise on the hub angle (added before the encoder quantisation); allowed: 0 (off) or >= 1e-12 and <= 1 (rad)
  angle_noise: 0.0
  # std of white Gaussian noise on the hub rate; allowed: 0 (off) or >= 1e-12 and <= 100 (rad/s)
  velocity_noise: 0.0
  # std of white Gaussian noise on the tip deflection (after the anti-alias filter, as the ADC adds it); allowed: 0 (off) or >= 1e-12 and <= 1 (m)
  tip_noise: 0.0
  # std of white Gaussian noise on the armature current; allowed: 0 (off) or >= 1e-12 and <= 1000 (A)
  current_noise: 0.0
  # constant offset of the tip deflection (strain-gauge zero error); allowed: >= -1 and <= 1 (m)
  tip_bias: 0.0
  # cut-off of the first-order anti-alias filter of the tip channel; 0: none; allowed: 0 (off) or >= 0.001 and <= 1e+06 (Hz)
  tip_lowpass_hz: 0.0
  # a sample is published this many ticks after it was taken (stamped with the time it was taken); allowed: an integer >= 0 and <= 1000
  delay_ticks: 0
  # seed of the noise (PCG64): the same seed and commands give the same samples; allowed: an integer >= 0 and <= 4.29497e+09
  seed: 0
actuator:
  # voltage: the command is the armature voltage; current: a current-mode drive tracks a current command; allowed: one of voltage, current
  mode: "voltage"
  # bandwidth of the current-mode drive's inner loop (first-order response); at most half the tick rate; allowed: >= 0.1 and <= 50000 (Hz)
  current_bandwidth_hz: 250.0
  # current-mode drive: the current command is clipped to +-current_limit; allowed: >= 1e-06 and <= 10000 (A)
  current_limit: 5.0
  # voltage-mode DAC step (the applied voltage is a whole number of steps); 0: ideal; allowed: 0 (off) or >= 1e-09 and <= 100 (V)
  voltage_resolution: 0.0
  # the command acts this many ticks after it was latched; allowed: an integer >= 0 and <= 1000
  delay_ticks: 0
