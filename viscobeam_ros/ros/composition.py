"""The product's executables and node compositions, described once (no rclpy at import).

:data:`EXECUTABLES` names every node executable three ways: the ``ros2 run`` name in
``lib/viscobeam_ros/``, the console script a pip install puts on ``PATH`` and the entry point;
``setup.py`` lists the same (a test compares them).  :func:`simulation` and
:func:`control_system` describe what ``launch/sim.launch.py``, ``launch/control.launch.py`` and
``viscobeam demo`` start, as :class:`NodeSpec` values: :func:`launch_description` turns them
into ``launch_ros`` actions, :meth:`NodeSpec.command` into the demo's command lines.  The
arguments of both launch files are :data:`SIM_ARGUMENTS` and :data:`CONTROL_ARGUMENTS`.
Guide: docs/simulator.md, "Launch files".
"""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

from ..io import topics
from ..io.config import yaml_scalar

PACKAGE = "viscobeam_ros"

#: Node names (also the keys of their params-file sections).
SIMULATOR_NODE = "viscobeam_simulator"
RECORDER_NODE = "recorder"
CONTROLLERS = ("pd", "lqg")
#: The simulator's default tick rate, Hz (its ``rate_hz``; declared from here).
SIMULATOR_RATE_HZ = 1000
#: The recorded topics of the simulator (per tick) and of a controller (per sample): reliable
#: keep-last publishers, default depths 100 and 10.
SIMULATOR_STREAMS = (topics.JOINT_STATES, topics.TIP, topics.CURRENT)
CONTROLLER_STREAMS = (topics.VOLTAGE,)
#: Their history depth in a composition that records: 5 s at 1 kHz, longer than Fast DDS's
#: 3 s heartbeat period, so that a sample the recorder's loaded transport dropped is
#: repaired before the writer overwrites it (docs/recording.md, "Lost messages and lossless
#: recording").
LOSSLESS_DEPTH = 5000


@dataclass(frozen=True)
class Executable:
    """One node executable of the package.

    Attributes
    ----------
    name : str
        ``ros2 run viscobeam_ros <name>`` (the file in ``lib/viscobeam_ros/``).
    script : str
        Console script of a pip install (on ``PATH``), package-prefixed.
    entry_point : str
        ``module:function`` run by both.
    """

    name: str
    script: str
    entry_point: str

    def main(self):
        """The entry-point function (imports its module, hence rclpy)."""
        module, _, function = self.entry_point.partition(":")
        return getattr(importlib.import_module(module), function)


#: Every node executable, by ``ros2 run`` name.
EXECUTABLES = {exe.name: exe for exe in (
    Executable("simulator", "viscobeam-simulator", "viscobeam_ros.ros.simulator_node:main"),
    Executable("lifecycle_simulator", "viscobeam-lifecycle-simulator",
               "viscobeam_ros.ros.lifecycle_simulator:main"),
    Executable("pd_controller", "viscobeam-pd-controller",
               "viscobeam_ros.ros.controller_nodes:main_pd"),
    Executable("lqg_controller", "viscobeam-lqg-controller",
               "viscobeam_ros.ros.controller_nodes:main_lqg"),
    Executable("recorder", "viscobeam-recorder", "viscobeam_ros.ros.recorder_main:main"),
    Executable("exciter", "viscobeam-exciter", "viscobeam_ros.ros.exciter_node:main"),
)}
#: The offline command line (console script, entry point).
CLI = ("viscobeam", "viscobeam_ros.cli.main:main")


def controller_node(kind: str) -> str:
    """Node (and executable) name of controller ``kind``: ``pd_controller``, ``lqg_controller``."""
    return f"{kind}_controller"


def qualified(namespace: str, name: str) -> str:
    """``name`` (a node or a relative topic) in ``namespace``: ``/<namespace>/<name>``."""
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


@dataclass(frozen=True)
class NodeSpec:
    """One node of a composition: what a launch file's ``Node`` action says.

    Attributes
    ----------
    executable : str
        Key of :data:`EXECUTABLES` (an executable of ``package``).
    name : str
        Node name.
    namespace : str
        Namespace (``""``: the root, or the namespace of an enclosing launch group).
    parameters : tuple
        Params-file paths (str) and ``{name: value}`` dicts, applied in order.
    arguments : tuple of str
        Plain command-line arguments before ``--ros-args`` (the recorder's options).
    remappings : tuple of (str, str)
        Topic remappings ``(from, to)``.
    managed : bool
        A lifecycle node (``launch_ros.actions.LifecycleNode``).
    package : str
        The ROS package of the executable (``viscobeam_ros``; ``robot_state_publisher``).
    """

    executable: str
    name: str
    namespace: str = ""
    parameters: tuple = ()
    arguments: tuple[str, ...] = ()
    remappings: tuple[tuple[str, str], ...] = ()
    managed: bool = False
    package: str = PACKAGE

    @property
    def fully_qualified_name(self) -> str:
        """``/<namespace>/<name>``."""
        return qualified(self.namespace, self.name)

    def ros_arguments(self) -> list[str]:
        """The ``--ros-args`` part of the node's command line (name, namespace, parameters)."""
        args = ["--ros-args", "-r", f"__node:={self.name}"]
        if self.namespace.strip("/"):
            args += ["-r", f"__ns:=/{self.namespace.strip('/')}"]
        for source, target in self.remappings:
            args += ["-r", f"{source}:={target}"]
        for item in self.parameters:
            if isinstance(item, Mapping):
                for key, value in item.items():
                    args += ["-p", f"{key}:={yaml_scalar(value)}"]
            else:
                args += ["--params-file", str(item)]
        return args

    def command(self, python: str = sys.executable) -> list[str]:
        """The process command line of the node (run through this module, see ``__main__``)."""
        return [python, "-m", __name__, self.executable, *self.arguments,
                *self.ros_arguments()]


@dataclass(frozen=True)
class LaunchArgument:
    """One launch argument (``DeclareLaunchArgument``)."""

    name: str
    default: str
    description: str
    choices: tuple[str, ...] | None = None


_BOOL = ("true", "false")
#: Arguments of ``sim.launch.py`` (and, but for ``publish_clock``, of ``control.launch.py``).
SIM_ARGUMENTS = (
    LaunchArgument("namespace", "", "namespace of the nodes (e.g. arm1); empty: the root"),
    LaunchArgument("config", "", "model config (core YAML: a path, or a file name in "
                   "share/viscobeam_ros/config such as soft_arm.yaml); empty: the defaults"),
    LaunchArgument("params_file", "", "ROS params file applied after config (its keys "
                   "override it); empty: none"),
    LaunchArgument("real_time_factor", "1.0", "simulated seconds per wall-clock second; 0: as "
                   "fast as possible"),
    LaunchArgument("publish_clock", "false", "the simulator publishes /clock (stamps from 0)",
                   _BOOL),
    LaunchArgument("managed", "false", "start the lifecycle simulator (unconfigured; a "
                   "lifecycle manager configures and activates it)", _BOOL),
    LaunchArgument("robot_state_publisher", "false", "also start robot_state_publisher on "
                   "beam/joint_states with the simulator's URDF (TF of the bent link)", _BOOL),
)
#: Arguments of ``control.launch.py``.
CONTROL_ARGUMENTS = tuple(a for a in SIM_ARGUMENTS if a.name != "publish_clock") + (
    LaunchArgument("controller", "lqg", "pd or lqg", CONTROLLERS),
    LaunchArgument("use_sim_time", "true", "the simulator publishes /clock and the controller "
                   "follows it (false: both on the system clock)", _BOOL),
    LaunchArgument("lockstep", "false", "lock-step: the simulator waits for the controller's "
                   "command of every sample, the controller answers every sample (a "
                   "deterministic run; needs use_sim_time)", _BOOL),
    LaunchArgument("record", "false", "also record a bag (recorder)", _BOOL),
    LaunchArgument("bag", "", "bag directory of the recorder (must not exist); empty: "
                   "viscobeam_<date>-<time>"),
)


def _flag(value: Any, name: str) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text not in _BOOL:
        raise ValueError(f"launch argument {name}: {value!r} is not true or false")
    return text == "true"


def _number(value: Any, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"launch argument {name}: {value!r} is not a number") from None
    if not number >= 0.0:
        raise ValueError(f"launch argument {name}: {value!r} must be >= 0")
    return number


def _plant(config: str, params_file: str) -> tuple:
    """Parameter sources giving a node the plant: ``config_file``, then the params file."""
    out: list = [{"config_file": config}] if config else []
    if params_file:
        out.append(params_file)
    return tuple(out)


def simulation(namespace: str = "", config: str = "", params_file: str = "",
               real_time_factor: Any = 1.0, publish_clock: Any = False, managed: Any = False,
               robot_state_publisher: Any = False,
               lockstep_period: int | None = None) -> list[NodeSpec]:
    """The simulator (plain or managed), optionally with ``robot_state_publisher``.

    Values may be launch-argument strings (``"true"``, ``"0.5"``); see :data:`SIM_ARGUMENTS`.
    ``lockstep_period`` (ticks per command, from :func:`control_system`) puts the simulator
    in lock-step.

    Raises
    ------
    ValueError
        For a value that is not a boolean or a number >= 0 where one is expected.
    """
    managed = _flag(managed, "managed")
    own = {"real_time_factor": _number(real_time_factor, "real_time_factor"),
           "publish_clock": _flag(publish_clock, "publish_clock")}
    if lockstep_period is not None:
        own.update(lockstep=True, lockstep_period=lockstep_period)
    nodes = [NodeSpec("lifecycle_simulator" if managed else "simulator", SIMULATOR_NODE,
                      namespace, _plant(config, params_file) + (own,), managed=managed)]
    if _flag(robot_state_publisher, "robot_state_publisher"):
        nodes.append(robot_state_publisher_node(namespace, config, params_file))
    return nodes


def robot_state_publisher_node(namespace: str, config: str, params_file: str) -> NodeSpec:
    """``robot_state_publisher`` with the URDF of the plant, fed by ``beam/joint_states``.

    The URDF is that of the simulator's plant at start (``config``, then the model keys the
    params file gives the simulator).  Its own ``robot_description`` publication is
    remapped under its node name: the simulator's is the one (and stays current when the
    link is changed at run time).
    """
    from ..io.config import find_config, load_config, params_file_values
    from ..io.urdf import BASE_LINK, HUB_JOINT, robot_description
    from ..model.parameters import parameter_specs
    params = load_config(find_config(config) if config else None)
    given = {}
    if params_file:
        simulator = NodeSpec("simulator", SIMULATOR_NODE, namespace).fully_qualified_name
        given = params_file_values(params_file, simulator)
        params = params.with_values({k: v for k, v in given.items() if k in parameter_specs()})
    urdf = robot_description(params, str(given.get("frame_id", BASE_LINK)),
                             str(given.get("joint_name", HUB_JOINT)))
    return NodeSpec("robot_state_publisher", "robot_state_publisher", namespace,
                    ({"robot_description": urdf},),
                    remappings=((topics.JOINT_STATES, topics.ROBOT_JOINT_STATES),
                                (topics.ROBOT_DESCRIPTION,
                                 f"robot_state_publisher/{topics.ROBOT_DESCRIPTION}")),
                    package="robot_state_publisher")


def lossless_publishers(streams: Sequence[str] = SIMULATOR_STREAMS, namespace: str = "",
                        depth: int = LOSSLESS_DEPTH) -> dict[str, int]:
    """The ``qos_overrides`` parameters giving a node's publishers of ``streams`` (relative
    topic names, in ``namespace``) history ``depth``, for a lossless recording."""
    return {f"qos_overrides.{qualified(namespace, topic)}.publisher.depth": depth
            for topic in streams}


def control_system(controller: str = "lqg", namespace: str = "", config: str = "",
                   params_file: str = "", real_time_factor: Any = 1.0,
                   use_sim_time: Any = True, record: Any = False, bag: str = "",
                   managed: Any = False, robot_state_publisher: Any = False,
                   recorder_topics: Sequence[str] = (), lockstep: Any = False) -> list[NodeSpec]:
    """Recorder (with ``record``), simulator and controller, in start order.

    The simulator and the controller get the same plant (``config``, ``params_file``); with
    ``use_sim_time`` the simulator publishes ``/clock`` and the controller follows it; with
    ``lockstep`` both run in lock-step (the simulator's ``lockstep_period`` is its default
    rate over the controllers' default rate: 10).  The recorder records
    :data:`~viscobeam_ros.io.topics.RECORDED` and the controller's reference, each
    subscribed at once with its type, plus ``recorder_topics``; with it, the recorded
    publishers of simulator and controller keep :data:`LOSSLESS_DEPTH` samples
    (:func:`lossless_publishers`, before the plant's sources: a params file's
    ``qos_overrides`` still win).

    Raises
    ------
    ValueError
        For an unknown controller or a bad boolean or number (see :func:`simulation`).
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"launch argument controller: {controller!r} is not one of "
                         f"{', '.join(CONTROLLERS)}")
    sim_time = _flag(use_sim_time, "use_sim_time")
    locked = _flag(lockstep, "lockstep")
    if locked and not sim_time:
        raise ValueError("launch argument lockstep: true needs use_sim_time:=true (a "
                         "lock-step run is on the simulator's /clock)")
    record = _flag(record, "record")
    nodes = simulation(namespace, config, params_file, real_time_factor, sim_time, managed,
                       robot_state_publisher, lockstep_ticks() if locked else None)
    name = controller_node(controller)
    ctl = NodeSpec(name, name, namespace,
                   _plant(config, params_file) + ({"use_sim_time": sim_time}
                                                  | ({"lockstep": True} if locked else {}),))
    nodes.append(ctl)
    if record:
        for k, streams in ((0, SIMULATOR_STREAMS), (-1, CONTROLLER_STREAMS)):
            nodes[k] = replace(nodes[k], parameters=(lossless_publishers(streams, namespace),)
                               + nodes[k].parameters)
        nodes.insert(0, recorder_node(namespace, bag, ctl, recorder_topics))
    return nodes


def lockstep_ticks() -> int:
    """Simulator ticks per controller sample at the defaults (1000 Hz / 100 Hz = 10)."""
    from ..control.design import DEFAULT_RATE_HZ
    return round(SIMULATOR_RATE_HZ / DEFAULT_RATE_HZ)


def recorder_node(namespace: str, bag: str, controller: NodeSpec,
                  extra_topics: Sequence[str] = ()) -> NodeSpec:
    """The recorder of a controlled run: the measured topics, the command, the reference."""
    recorded = {**topics.RECORDED_TYPES,
                f"{controller.fully_qualified_name}/{topics.REFERENCE_NAME}": topics.FLOAT64}
    arguments = ["-o", bag] if bag else []
    for topic, msgtype in recorded.items():
        arguments += ["--type", f"{topic}={msgtype}"]
    return NodeSpec("recorder", RECORDER_NODE, namespace,
                    arguments=tuple(arguments) + tuple(extra_topics))


# -- launch files -------------------------------------------------------------------------
#: Launch file -> (its arguments, the function describing its nodes).
LAUNCH_FILES = {
    "sim.launch.py": (SIM_ARGUMENTS, simulation),
    "control.launch.py": (CONTROL_ARGUMENTS, control_system),
}


def launch_description(launch_file: str):
    """The ``LaunchDescription`` of ``launch_file`` (imports ``launch`` and ``launch_ros``).

    The arguments are declared with their defaults; an ``OpaqueFunction`` resolves them at
    launch time and turns the nodes of the composition into ``launch_ros`` actions.
    """
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration

    arguments, describe = LAUNCH_FILES[launch_file]

    def nodes(context, *args, **kwargs):
        values = {a.name: LaunchConfiguration(a.name).perform(context) for a in arguments}
        return [launch_action(spec) for spec in describe(**values)]

    declared = [DeclareLaunchArgument(a.name, default_value=a.default,
                                      description=a.description,
                                      **({"choices": list(a.choices)} if a.choices else {}))
                for a in arguments]
    return LaunchDescription([*declared, OpaqueFunction(function=nodes)])


def launch_action(spec: NodeSpec):
    """A ``launch_ros.actions.Node`` (``LifecycleNode`` if managed) for ``spec``."""
    from launch_ros.actions import LifecycleNode, Node
    from launch_ros.parameter_descriptions import ParameterValue

    def value(v):
        # launch_ros reads a plain string value as YAML (a URDF, a path "true"): keep it text
        return ParameterValue(v, value_type=str) if isinstance(v, str) else v
    kind = LifecycleNode if spec.managed else Node
    return kind(package=spec.package, executable=spec.executable, name=spec.name,
                namespace=spec.namespace, output="screen",
                parameters=[{k: value(v) for k, v in p.items()} if isinstance(p, Mapping)
                            else p for p in spec.parameters],
                arguments=list(spec.arguments), remappings=list(spec.remappings))


# -- running an executable by name (the demo's processes) ---------------------------------
def run_executable(argv: Sequence[str]) -> int:
    """``python -m viscobeam_ros.ros.composition EXECUTABLE [ARGS...]``: run its entry point.

    ``argv[0]`` is the executable's ``ros2 run`` name; the entry point gets ``argv`` as its
    command line (program name first).  Returns its exit status (2 for an unknown name).
    """
    if not argv or argv[0] not in EXECUTABLES:
        print(f"usage: python -m {__name__} {{{','.join(EXECUTABLES)}}} [ARGS...]",
              file=sys.stderr)
        return 2
    return EXECUTABLES[argv[0]].main()(list(argv))


if __name__ == "__main__":
    sys.exit(run_executable(sys.argv[1:]))
