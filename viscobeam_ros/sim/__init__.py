"""Running the model: input signals, fixed-step integrators and the simulator.

Public API: :mod:`.signals` (``TorquePulse``, ``VoltageSquare``, ``VoltageTable``,
``SpinUpProfile``), :func:`.integrators.make_stepper`, :class:`.simulator.Simulator` and
:func:`.simulator.simulate` (``simulate_stream``, ``simulate_batch``); the compiled core is
:mod:`.kernels`.  Integrators: docs/model.md.
"""
