"""The physics: parameters, beam and hub matrices, motor, the coupled ``f(t, x, u)``, state space.

Imports nothing of the package above it, nor ROS or matplotlib.  Equations: docs/model.md.
Public API: :class:`~.parameters.ArmParameters`, :func:`~.parameters.parameter_specs`,
:class:`~.system.ArmSystem`, :class:`~.motor.DCMotor`, :mod:`.statespace`
(``linearize``, ``discretize``, ``modal_summary``).
"""
