"""viscobeam_ros: a ROS 2 hardware-in-the-loop simulator of a viscoelastic flexible arm.

The layers, lowest first (a module imports only from layers below its own): ``model``
(parameters, matrices, ``f(t, x, u)``, state space), ``sim`` (signals, integrators,
simulator), ``control`` (PD, LQG, closed loop), ``io`` (YAML, CSV, bags, model files),
``rig`` (the simulator core without ROS, which the nodes compose), ``viz`` (figures),
``paper`` (the paper's figures and checks), ``cli`` (``viscobeam``); ``ros`` (the nodes, the
only layer importing rclpy) and ``sweep`` (parameter studies on Dask) sit beside ``viz``.
Guide: README.md and docs/.

The names a Python user needs are importable from here (loaded on first use)::

    from viscobeam_ros import ArmSystem, load_config, simulate, TorquePulse
"""

from __future__ import annotations

from importlib import import_module

#: Public name -> module that defines it.
_EXPORTS = {
    "ArmParameters": "model.parameters", "ParameterError": "model.parameters",
    "parameter_specs": "model.parameters",
    "ArmSystem": "model.system",
    "linearize": "model.statespace", "discretize": "model.statespace",
    "modal_summary": "model.statespace",
    "TorquePulse": "sim.signals", "VoltageSquare": "sim.signals", "VoltageTable": "sim.signals",
    "SpinUpProfile": "sim.signals",
    "Simulator": "sim.simulator", "simulate": "sim.simulator",
    "make_controller": "control.controllers", "closed_loop": "control.closed_loop",
    "manoeuvre_metrics": "control.closed_loop",
    "load_config": "io.config", "read_run": "io.runs", "write_table": "io.tables",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    """Import a public name from its module on first use (keeps ``import`` cheap: the
    executables hold their stop signals only once this package is imported)."""
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version
        try:
            value = version(__name__)
        except PackageNotFoundError:  # a source tree that was never installed
            value = "0+unknown"
        globals()[name] = value
        return value
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
