"""Running the model: input signals, fixed-step integrators and the simulator.

Public API: :mod:`.signals` (``TorquePulse``, ``VoltageSquare``, ``VoltageTable``,
``SpinUpProfile``), :func:`.integrators.make_stepper` (a :class:`.stepper.Stepper`),
:class:`.simulator.Simulator`, :func:`.simulator.simulate` (``simulate_stream``) and
:func:`.batch.simulate_batch`; the compiled core is :mod:`.kernels` (arms that share a step
program: :mod:`.block`).  Integrators: docs/model.md.
"""
