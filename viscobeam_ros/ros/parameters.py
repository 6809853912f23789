"""ROS parameters of the nodes, generated from the model core's specs.

The simulator's own parameters (:data:`NODE_SPECS`) and every model key of
:func:`~viscobeam_ros.model.parameters.parameter_specs` under its dotted name, each with a
run-time policy (:data:`LIVE`, :data:`REBUILD`, :data:`NEXT_RESET`, :data:`READ_ONLY`);
:func:`declare` declares and checks one parameter for any node.  ``config/params.yaml`` and
the tables of docs/simulator.md are generated here (``python -m viscobeam_ros.ros.parameters
[--markdown]``) and checked by the tests.
"""

from __future__ import annotations

import argparse
import inspect
import math
import sys
from dataclasses import dataclass
from typing import Any, Iterable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, \
    ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from ..errors import ConfigError
from ..io import urdf
from ..io.config import find_config, load_config, ros_params_file, yaml_scalar
from ..model.limits import MAX_ANGLE, MAX_SUBSTEPS, MAX_TORQUE, MAX_VOLTAGE, MIN_VOLTAGE_LIMIT
from ..model.parameters import ParameterError, ParameterSpec, parameter_specs
from ..sim.actuators import SUPPLY_VOLTAGE_LIMIT
from ..sim.integrators import INTEGRATORS
from ..sim.simulator import Simulator
from .composition import SIMULATOR_NODE, SIMULATOR_RATE_HZ

#: The core's default integrator (that of ``Simulator`` and ``simulate``), not restated here.
DEFAULT_INTEGRATOR = inspect.signature(Simulator).parameters["integrator"].default

#: Name of the node.
NODE_NAME = SIMULATOR_NODE
#: Key of the simulator's section in ``config/params.yaml``: the node of that name in any
#: namespace (``/**`` alone would also reach the controllers, whose ``rate_hz`` and
#: ``voltage_limit`` mean something else).
PARAMS_FILE_KEY = f"/**/{NODE_NAME}"
#: Name of the parameter naming a core YAML model config (simulator and LQG controller).
CONFIG_FILE = "config_file"
#: Its spec: the model keys default to the file's values, and override them.
CONFIG_SPEC = ParameterSpec(CONFIG_FILE, "", str, "",
                            "core YAML model config (e.g. soft_arm.yaml: a path, or a file "
                            "name in share/viscobeam_ros/config) giving the defaults of the "
                            "model keys; empty: the core defaults; the dotted model keys "
                            "override it")

#: Run-time policy: takes effect at the next tick.
LIVE = "live"
#: Run-time policy: the model and integrator are rebuilt around the current state
#: (armature current, hub angle and rate, deflections and their rates are all kept).
REBUILD = "rebuild"
#: Run-time policy: used at the next ``~/reset`` (and at start).
NEXT_RESET = "next reset"
#: Run-time policy: refused while running (``read_only`` descriptor); set it at start.
READ_ONLY = "read-only"

POLICY_TEXT = {
    LIVE: "applied at the next tick",
    REBUILD: "applied by rebuilding the model at the current state",
    NEXT_RESET: "used at the next ~/reset",
    READ_ONLY: "read-only (set at start)",
}

#: Why a read-only parameter cannot change at run time.
READ_ONLY_REASONS = {
    "rate_hz": "dt is the simulation time step and the stamp grid",
    "publish_clock": "it fixes the time origin of the stamps (0 with /clock, else start time)",
    "start_paused": "it only describes the start",
    "beam.segments": "it changes the size of the state vector",
    "joint.flexible": "it changes the size of the state vector",
    CONFIG_FILE: "it gives the model keys their values at start",
    "lockstep": "it fixes how the loop is driven",
    "lockstep_period": "it fixes the command grid",
}
#: Sections of the model keys that are read-only in the node, and why.
READ_ONLY_SECTIONS = {
    "sensors": "the sensor models start their noise stream, filter and delay line at start",
    "actuator": "the amplifier (and the command topic of its mode) is fixed at start",
}
#: Most ticks between two lock-step command instants.
MAX_LOCKSTEP_PERIOD = 100000

#: Slowest pacing accepted (a simulated second per 1000 wall seconds); 0 is "unpaced".
MIN_REAL_TIME_FACTOR = 1e-3
#: Shortest watchdog timeout, s (one tick at the highest rate is 1e-5 s); 0 disables it.
MIN_TIMEOUT = 1e-3
#: Slowest marker, Hz; 0 disables it.
MIN_MARKER_RATE_HZ = 0.01
#: Most ticks between two publications of an unpaced run (``publish_every``).
MAX_PUBLISH_EVERY = 100000

#: The node's own parameters (the model keys follow from the core).
NODE_SPECS = (
    (ParameterSpec("rate_hz", SIMULATOR_RATE_HZ, int, "Hz",
                   "integration and publication rate; dt = 1 / rate_hz", low=1, high=100000),
     READ_ONLY),
    (ParameterSpec("substeps", 1, int, "", "integrator substeps per tick", low=1,
                   high=MAX_SUBSTEPS),
     REBUILD),
    (ParameterSpec("integrator", DEFAULT_INTEGRATOR, str, "",
                   "fixed-step integrator of the model core (default: the core's, as in "
                   "viscobeam simulate)", choices=INTEGRATORS),
     REBUILD),
    (ParameterSpec("real_time_factor", 1.0, float, "",
                   "simulated seconds per wall-clock second; 0 = as fast as possible",
                   low=MIN_REAL_TIME_FACTOR, high=1000.0, off=0.0),
     LIVE),
    (ParameterSpec("publish_every", 1, int, "",
                   "unpaced runs (real_time_factor 0) publish the sensors and /clock every "
                   "k-th tick, so an as-fast-as-possible run is not capped by the cost of "
                   "publishing; paced runs publish every tick", low=1,
                   high=MAX_PUBLISH_EVERY),
     LIVE),
    (ParameterSpec("publish_clock", False, bool, "",
                   "publish /clock with the simulation time (stamps then start at 0); "
                   "needed by use_sim_time nodes whenever real_time_factor != 1"),
     READ_ONLY),
    (CONFIG_SPEC, READ_ONLY),
    (ParameterSpec("start_paused", False, bool, "",
                   "start with integration paused (resume with ~/pause false or use ~/step)"),
     READ_ONLY),
    (ParameterSpec("command_timeout", 1.0, float, "s",
                   "watchdog: the voltage drops to 0 after this much simulation time without "
                   "a valid command; 0 disables it", low=MIN_TIMEOUT, high=3600.0, off=0.0),
     LIVE),
    (ParameterSpec("voltage_limit", SUPPLY_VOLTAGE_LIMIT, float, "V",
                   "the amplifier's supply: voltage commands are clipped to +-voltage_limit, "
                   "a current-mode drive saturates there", low=MIN_VOLTAGE_LIMIT,
                   high=MAX_VOLTAGE),
     LIVE),
    (ParameterSpec("lockstep", False, bool, "",
                   "lock-step: after publishing a measurement set stamped on the command grid "
                   "(every lockstep_period ticks) do not integrate further until a command "
                   "arrives; requires publish_clock"),
     READ_ONLY),
    (ParameterSpec("lockstep_period", 1, int, "",
                   "ticks between two lock-step command instants (the controller period / "
                   "dt: 10 for a 100 Hz controller at 1 kHz)", low=1, high=MAX_LOCKSTEP_PERIOD),
     READ_ONLY),
    (ParameterSpec("lockstep_timeout", 0.0, float, "s",
                   "wall-clock seconds a lock-step instant waits for its command before the "
                   "held command acts (counted as missed); 0 waits for ever",
                   low=MIN_TIMEOUT, high=3600.0, off=0.0),
     LIVE),
    (ParameterSpec("disturbance_limit", 20.0, float, "N m",
                   "hub disturbance torque commands are clipped to +-disturbance_limit",
                   low=0.0, high=MAX_TORQUE),
     LIVE),
    (ParameterSpec("joint_name", urdf.HUB_JOINT, str, "",
                   "name of the hub joint in joint_states and in the robot description"),
     LIVE),
    (ParameterSpec("motor_joint_name", urdf.MOTOR_JOINT, str, "",
                   "name of the motor-side joint (gearbox output) in joint_states, published "
                   "after the hub joint when joint.flexible is true"),
     LIVE),
    (ParameterSpec("frame_id", urdf.BASE_LINK, str, "",
                   "fixed frame at the hub axis: the beam marker's frame and the root link of "
                   "the robot description"),
     LIVE),
    (ParameterSpec("hub_frame_id", urdf.HUB_LINK, str, "",
                   "frame of tip/position: turns with the hub, x along the undeformed link "
                   "(the robot description's hub link)"),
     LIVE),
    (ParameterSpec("initial_angle", 0.0, float, "rad",
                   "hub angle of the rest state at start and after ~/reset", low=-MAX_ANGLE,
                   high=MAX_ANGLE),
     NEXT_RESET),
    (ParameterSpec("marker_rate_hz", 30.0, float, "Hz",
                   "rate of the visualisation outputs beam/marker and beam/joint_states in "
                   "simulation time (every round(rate_hz / marker_rate_hz) ticks); 0 "
                   "disables them", low=MIN_MARKER_RATE_HZ, high=1000.0, off=0.0),
     LIVE),
    (ParameterSpec("marker_deflection_scale", 1.0, float, "",
                   "exaggeration of the deflection drawn by the marker (marker only)",
                   low=0.0, high=1.0e6),
     LIVE),
)

_ROS_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
              float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_TYPE_NAMES = {bool: "bool", int: "integer", float: "double", str: "string"}
#: Bounds of an integer range where the spec leaves one open (int64 limits).
_INT64 = (-2 ** 63, 2 ** 63 - 1)


@dataclass(frozen=True)
class RosParameter:
    """One ROS parameter of the node.

    Attributes
    ----------
    spec : ParameterSpec
        Name (``spec.key``), default, kind, unit, description and range.
    policy : str
        :data:`LIVE`, :data:`REBUILD`, :data:`NEXT_RESET` or :data:`READ_ONLY`.
    model : bool
        ``True`` for a key of the model core (``beam.*``, ``hub.*``, ``motor.*``,
        ``model.*``).
    """

    spec: ParameterSpec
    policy: str
    model: bool = False

    @property
    def name(self) -> str:
        return self.spec.key

    @property
    def type_name(self) -> str:
        """ROS parameter type name: ``double``, ``integer``, ``bool`` or ``string``."""
        return _TYPE_NAMES[self.spec.kind]

    @property
    def read_only(self) -> bool:
        return self.policy == READ_ONLY

    def runtime_text(self) -> str:
        """What a change at run time does, in words."""
        text = POLICY_TEXT[self.policy]
        reason = READ_ONLY_REASONS.get(self.name,
                                       READ_ONLY_SECTIONS.get(self.name.split(".")[0]))
        if reason is not None and self.read_only:
            text += ": " + reason
        return text

    def descriptor(self) -> ParameterDescriptor:
        """The ``ParameterDescriptor`` declared for this parameter."""
        spec = self.spec
        unit = f" ({spec.unit})" if spec.unit else ""
        desc = ParameterDescriptor(
            name=spec.key, type=_ROS_TYPES[spec.kind],
            description=f"{spec.description}{unit}",
            additional_constraints=f"allowed: {allowed_text(spec)}; at run time: "
                                   f"{self.runtime_text()}",
            read_only=self.read_only)
        low = spec.low if spec.off is None or spec.low is None else min(spec.low, spec.off)
        if spec.kind is float and (low is not None or spec.high is not None):
            desc.floating_point_range = [FloatingPointRange(
                from_value=-math.inf if low is None else float(low),
                to_value=math.inf if spec.high is None else float(spec.high), step=0.0)]
        elif spec.kind is int:
            desc.integer_range = [IntegerRange(
                from_value=_INT64[0] if low is None else int(low),
                to_value=_INT64[1] if spec.high is None else int(spec.high), step=1)]
        return desc


def declare(node, param: RosParameter, default: Any = None,
            descriptor: ParameterDescriptor | None = None) -> Any:
    """Declare ``param`` on ``node`` and return its value, checked by the core's spec.

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its ``_parameter_overrides`` name what was given at start).
    param : RosParameter
        What to declare.
    default : optional
        Value used without an override (default ``param.spec.default``).
    descriptor : ParameterDescriptor, optional
        Replaces ``param.descriptor()``.

    Raises
    ------
    ParameterError
        For a value of the wrong ROS type or out of range; one line naming the parameter.
    """
    spec = param.spec
    overrides = getattr(node, "_parameter_overrides", {})
    given = overrides[spec.key].value if spec.key in overrides else None
    try:
        value = node.declare_parameter(spec.key, spec.default if default is None else default,
                                       descriptor or param.descriptor()).value
    except InvalidParameterTypeException:
        hint = (f" (write {given}.0)" if isinstance(given, int) and not isinstance(given, bool)
                and spec.kind is float else "")
        raise ParameterError(f"parameter {spec.key} = {given!r} has type "
                             f"{ros_type_name(given)}, expected {param.type_name}{hint}; "
                             f"allowed: {allowed_text(spec)}") from None
    except InvalidParameterValueException as exc:
        spec.check(given)  # raises the core's message naming the parameter
        raise ParameterError(f"parameter {spec.key}: {exc}") from None
    return spec.check(value)  # open bounds, choices, finiteness


def config_values(path: str) -> dict[str, Any]:
    """The model keys of config file ``path`` (``""``: the core defaults), flat.

    Raises
    ------
    ParameterError
        If the file cannot be found or read or is not a valid config; the message names
        :data:`CONFIG_FILE`.
    """
    try:
        params = load_config(find_config(path)) if path else load_config()
    except (ParameterError, ConfigError) as exc:
        raise ParameterError(f"parameter {CONFIG_FILE}: {exc}") from None
    return params.to_flat()


def ros_type_name(value: Any) -> str:
    """The ROS parameter type name of a Python value (``double``, ``integer``, ...)."""
    for kind, name in ((bool, "bool"), (int, "integer"), (float, "double"), (str, "string")):
        if isinstance(value, kind):
            return name
    return type(value).__name__


def usage_text(name: str, summary: str, params: Iterable[RosParameter]) -> str:
    """``--help`` text of a node executable: usage line, summary, one line per parameter."""
    lines = [f"usage: {name} [--ros-args --params-file FILE | -p NAME:=VALUE ...]", "",
             summary, "Parameters (ROS type, default, allowed values):"]
    for param in params:
        spec = param.spec
        unit = f" {spec.unit}" if spec.unit else ""
        lines.append(f"  {spec.key} ({param.type_name}, default {yaml_scalar(spec.default)}"
                     f"{unit}): {allowed_text(spec)}")
    return "\n".join(lines)


def markdown_table(params: Iterable[RosParameter] | None = None,
                   runtime: bool = True) -> str:
    """Markdown table of parameters (default: the simulator's): name, type, default, unit,
    allowed values, (what a change at run time does,) description."""
    params = list(ros_parameters().values() if params is None else params)
    head = ["parameter", "type", "default", "unit", "allowed"] + (
        ["at run time"] if runtime else []) + ["description"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for param in params:
        spec = param.spec
        default = yaml_scalar(spec.default)
        if spec.kind is str and spec.default:
            default = default.strip('"')
        allowed = allowed_text(spec)
        if spec.unit and allowed.endswith(f" ({spec.unit})"):
            allowed = allowed[:-len(spec.unit) - 3]
        cells = [f"`{spec.key}`", param.type_name, f"`{default}`", spec.unit or "-",
                 allowed] + ([param.runtime_text()] if runtime else []) + [spec.description]
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(rows) + "\n"


def allowed_text(spec: ParameterSpec) -> str:
    """The allowed values of ``spec`` in words (the core's text; strings: any string)."""
    if spec.kind is str and spec.choices is None:
        return "any string"
    return spec.range_text()


def ros_parameters() -> dict[str, RosParameter]:
    """Every parameter the node declares, by name: node parameters, then the model keys."""
    params = {spec.key: RosParameter(spec, policy) for spec, policy in NODE_SPECS}
    for key, spec in parameter_specs().items():
        read_only = key in READ_ONLY_REASONS or key.split(".")[0] in READ_ONLY_SECTIONS
        params[key] = RosParameter(spec, READ_ONLY if read_only else REBUILD, model=True)
    return params


def defaults() -> dict[str, object]:
    """Default value of every parameter, by name."""
    return {name: p.spec.default for name, p in ros_parameters().items()}


# -- generated files ------------------------------------------------------------------------
def render_params_yaml() -> str:
    """The documented params file ``config/params.yaml`` (every parameter at its default)."""
    header = (
        "Parameters of the viscobeam_ros simulator node (ROS 2 params-file format, SI units).",
        "Generated from viscobeam_ros/ros/parameters.py and the model core",
        "(viscobeam_ros/model/parameters.py), the one source of truth for defaults and ranges:",
        "  python -m viscobeam_ros.ros.parameters > config/params.yaml",
        "Use: ros2 run viscobeam_ros simulator --ros-args --params-file <this file>",
        f"The section {PARAMS_FILE_KEY} reaches the simulator in any namespace (__ns:=/arm1)",
        "and no other node (the controllers' rate_hz and voltage_limit mean something else).",
        "Floating-point parameters must be written with a '.', e.g. 2.0 (ROS types are strict).")
    params = ros_parameters()
    comments = {name: (p.spec.description,
                       f"  allowed: {allowed_text(p.spec)}; {p.runtime_text()}")
                for name, p in params.items()}
    return ros_params_file(PARAMS_FILE_KEY, {name: p.spec.default for name, p in params.items()},
                           comments, header)


def main(argv: list[str] | None = None) -> int:
    """Print the params file (default) or the Markdown parameter table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--markdown", action="store_true",
                        help="print the Markdown parameter table instead of the YAML")
    args = parser.parse_args(argv)
    sys.stdout.write(markdown_table() if args.markdown else render_params_yaml())
    return 0


if __name__ == "__main__":
    sys.exit(main())
