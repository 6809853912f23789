# viscobeam_ros model parameters (SI units): the "lab arm" hardware profile.
#
# The soft arm (config/soft_arm.yaml: same link, hub, DC motor and 12:1 gearbox) with the
# sensors and amplifier of a typical lab rotary flexible-link rig (docs/control.md, "On real
# sensors: the lab arm", gives the reasons):
#   hub encoder      4096 counts per revolution (1024 lines in quadrature): a count is
#                    1.53 mrad; the drive's rate is the backward difference of the counts
#                    over one 1 ms tick (a resolution of 1.53 rad/s)
#   strain gauge     tip noise 0.02 mm RMS at the ADC (a few hundredths of a millimetre
#                    over a +-10 cm range: a 16-bit ADC and a bridge amplifier), behind a
#                    first-order 50 Hz anti-alias filter
#   current sensor   10 mA RMS noise (a Hall sensor on the amplifier)
#   data path        every sample reaches the controller one 1 ms tick after it was taken
#   amplifier        a voltage amplifier fed by a 12-bit DAC over +-10 V: steps of
#                    20 V / 4096 = 4.8828125 mV (the +-10 V supply is the simulator's
#                    voltage_limit: run it with voltage_limit:=10.0; the controllers
#                    already limit their output to 10 V)
# Noise is drawn from sensors.seed (PCG64): the same seed and commands give the same samples.
# The lines below are generated from viscobeam_ros/model/parameters.py (the one source of
# truth of keys, units and ranges), as for config/soft_arm.yaml:
#   python -c 'from viscobeam_ros.io.config import load_config, render_config_yaml;
#              print(render_config_yaml(load_config("config/lab_arm.yaml"), header=()),
#                    end="")'
# and test/control/test_lab_arm.py checks that they still are.
beam:
  # link length L; allowed: >= 0.001 and <= 1000 (m)
  length: 0.8
  # mass per unit length rho; allowed: >= 1e-06 and <= 100000 (kg/m)
  mass_per_length: 0.216
  # Young's modulus E; allowed: >= 1000 and <= 1e+13 (Pa)
  youngs_modulus: 70000000000.0
  # area moment of the cross-section I (EI = E*I); allowed: >= 1e-24 and <= 10 (m^4)
  second_moment: 2.6667e-11
  # Kelvin-Voigt viscosity eta (damping C = eta/E * K); allowed: >= 0 and <= 1e+16 (Pa s)
  viscosity: 40000000.0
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
  encoder_counts: 4096
  # hub rate sensor: ideal, or encoder (backward difference of the quantised angle over one tick); allowed: one of ideal, encoder
  velocity: "encoder"
  # std of white Gaussian noise on the hub angle (added before the encoder quantisation); allowed: 0 (off) or >= 1e-12 and <= 1 (rad)
  angle_noise: 0.0
  # std of white Gaussian noise on the hub rate; allowed: 0 (off) or >= 1e-12 and <= 100 (rad/s)
  velocity_noise: 0.0
  # std of white Gaussian noise on the tip deflection (after the anti-alias filter, as the ADC adds it); allowed: 0 (off) or >= 1e-12 and <= 1 (m)
  tip_noise: 2.0e-05
  # std of white Gaussian noise on the armature current; allowed: 0 (off) or >= 1e-12 and <= 1000 (A)
  current_noise: 0.01
  # constant offset of the tip deflection (strain-gauge zero error); allowed: >= -1 and <= 1 (m)
  tip_bias: 0.0
  # cut-off of the first-order anti-alias filter of the tip channel; 0: none; allowed: 0 (off) or >= 0.001 and <= 1e+06 (Hz)
  tip_lowpass_hz: 50.0
  # a sample is published this many ticks after it was taken (stamped with the time it was taken); allowed: an integer >= 0 and <= 1000
  delay_ticks: 1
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
  voltage_resolution: 0.0048828125
  # the command acts this many ticks after it was latched; allowed: an integer >= 0 and <= 1000
  delay_ticks: 0
