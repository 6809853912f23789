"""Running the model: input signals, fixed-step integrators and the simulator.

Public API: :mod:`.signals` (``TorquePulse``, ``VoltageSquare``, ``VoltageTable``,
``SpinUpProfile``), :func:`.integrators.make_stepper`, :class:`.simulator.Simulator` and
:func:`.simulator.simulate`.  Integrators: docs/model.md.
"""
