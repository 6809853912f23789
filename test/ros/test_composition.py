"""The executables, the launch files and the demo's processes against what exists.

``launch`` and ``launch_ros`` are not on PyPI, so the launch files are executed here against a
minimal stand-in of the few names they use (``LaunchDescription``, ``DeclareLaunchArgument``,
``OpaqueFunction``, ``LaunchConfiguration``, ``launch_ros.actions.Node`` /
``LifecycleNode``), recording what they are given.  Everything they name is then checked
against the real thing: executables against ``setup.py``'s entry points and the installed
distribution, parameters by starting each node in-process (real rclpy, private context) with
exactly those parameters and asking it, recorder arguments against the recorder's own parser.
What ``ros2 launch`` itself does with the actions (process start, output) is not run here.
"""

from __future__ import annotations

import ast
import importlib.metadata
import os
import runpy
import subprocess
import sys
import types
from pathlib import Path

import pytest
from urdf_parser_py.urdf import URDF

from viscobeam_ros.io.config import params_file_values
from viscobeam_ros.ros import composition
from viscobeam_ros.ros.controller_nodes import ControllerNode
from viscobeam_ros.ros.launcher import demo_processes
from viscobeam_ros.ros.lifecycle_simulator import LifecycleSimulatorNode
from viscobeam_ros.ros.recorder_main import make_parser, parameter_overrides
from viscobeam_ros.ros.recorder_node import RecorderNode
from viscobeam_ros.ros.simulator_node import SimulatorNode

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "launch"
SOFT_ARM = ROOT / "config" / "soft_arm.yaml"


# -- setup.py and the installed distribution ----------------------------------------------
def setup_call() -> dict:
    """The literal ``NODES`` table and the ``setup(...)`` keywords of setup.py (AST)."""
    tree = ast.parse((ROOT / "setup.py").read_text(encoding="utf-8"))
    nodes = next(ast.literal_eval(stmt.value) for stmt in tree.body
                 if isinstance(stmt, ast.Assign) and stmt.targets[0].id == "NODES")
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, "id", "") == "setup")
    return {"NODES": nodes, **{kw.arg: kw.value for kw in call.keywords}}


def test_setup_lists_the_composition_executables():
    nodes = setup_call()["NODES"]
    assert nodes == {name: exe.entry_point for name, exe in composition.EXECUTABLES.items()}
    for name, exe in composition.EXECUTABLES.items():
        assert exe.script == "viscobeam-" + name.replace("_", "-")
        assert callable(exe.main())  # the entry point exists
        wrapper = ROOT / "scripts" / name  # installed into lib/viscobeam_ros (ros2 run)
        assert wrapper.is_symlink() and os.access(wrapper, os.X_OK), wrapper


def test_the_installed_distribution_puts_prefixed_scripts_on_the_path():
    scripts = {ep.name: ep.value for ep in importlib.metadata.distribution(
        composition.PACKAGE).entry_points if ep.group == "console_scripts"}
    expected = {exe.script: exe.entry_point for exe in composition.EXECUTABLES.values()}
    assert scripts == {**expected, composition.CLI[0]: composition.CLI[1]}
    assert not set(scripts) & set(composition.EXECUTABLES)  # no generic "simulator" on PATH
    for script in expected:
        path = Path(sys.executable).parent / script
        assert path.is_file() and os.access(path, os.X_OK), path


def test_ros2_run_wrapper_starts_the_console_script_beside_it(tmp_path):
    """The lib/viscobeam_ros/<name> file of a colcon install: it execs viscobeam-<name>."""
    lib = tmp_path / "lib" / "viscobeam_ros"
    lib.mkdir(parents=True)
    wrapper = lib / "pd_controller"
    wrapper.write_bytes((ROOT / "scripts" / "ros2_run_wrapper").read_bytes())
    wrapper.chmod(0o755)
    fake = lib / "viscobeam-pd-controller"
    fake.write_text('#!/bin/sh\necho "ran $0 with $*"\n')
    fake.chmod(0o755)
    out = subprocess.run([str(wrapper), "--ros-args", "-p", "kp:=2.0"], capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 0 and out.stdout.strip() == \
        f"ran {fake} with --ros-args -p kp:=2.0"
    fake.unlink()
    missing = subprocess.run([str(wrapper)], capture_output=True, text=True, timeout=30)
    assert missing.returncode == 127 and "viscobeam-pd-controller" in missing.stderr


def test_running_an_executable_by_name():
    out = subprocess.run([sys.executable, "-m", "viscobeam_ros.ros.composition",
                          "pd_controller", "--help"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and "kp (double" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "viscobeam_ros.ros.composition", "nope"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "usage" in bad.stderr


# -- the launch files, run against a stand-in of the launch API ----------------------------
class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context.launch_configurations[self.name]


class _ParameterValue:
    def __init__(self, value, value_type=None):
        assert value_type is str  # what launch_ros needs to keep a string a string
        self.value = value


def plain(value):
    """A parameter value as the node receives it (a ParameterValue's value)."""
    return value.value if isinstance(value, _ParameterValue) else value


@pytest.fixture
def launch_api(monkeypatch):
    """``launch`` and ``launch_ros`` modules that record their arguments."""
    made = {}
    for name, attrs in {
            "launch": {"LaunchDescription": type("LaunchDescription", (_Recorded,), {})},
            "launch.actions": {n: type(n, (_Recorded,), {})
                               for n in ("DeclareLaunchArgument", "OpaqueFunction")},
            "launch.substitutions": {"LaunchConfiguration": _LaunchConfiguration},
            "launch_ros": {},
            "launch_ros.actions": {n: type(n, (_Recorded,), {})
                                   for n in ("Node", "LifecycleNode")},
            "launch_ros.parameter_descriptions": {"ParameterValue": _ParameterValue}}.items():
        module = types.ModuleType(name)
        for key, value in attrs.items():
            setattr(module, key, value)
        made[name] = module
        monkeypatch.setitem(sys.modules, name, module)
    return made


def launch(path: Path, **arguments) -> tuple[dict, list]:
    """Run launch file ``path`` with ``arguments``: (declared arguments, node actions)."""
    description = runpy.run_path(str(path))["generate_launch_description"]()
    entities = description.args[0]
    declared = {e.args[0]: e.kwargs for e in entities if type(e).__name__ ==
                "DeclareLaunchArgument"}
    opaque = [e for e in entities if type(e).__name__ == "OpaqueFunction"]
    assert len(opaque) == 1
    values = {name: kw["default_value"] for name, kw in declared.items()}
    unknown = set(arguments) - set(values)
    assert not unknown, f"{path.name} declares no argument {unknown}"
    values.update({k: str(v) for k, v in arguments.items()})
    context = types.SimpleNamespace(launch_configurations=values)
    return declared, opaque[0].kwargs["function"](context)


@pytest.fixture
def ctx(ros_context):
    return ros_context


def ros_args(action) -> list[str]:
    """``--ros-args`` of a Node action's parameters (what launch_ros hands the process)."""
    args = ["--ros-args"]
    for item in action.kwargs["parameters"]:
        if isinstance(item, dict):
            for key, value in item.items():
                args += ["-p", f"{key}:={composition.yaml_scalar(plain(value))}"]
        else:
            args += ["--params-file", str(item)]
    return args


def build(action, ctx):
    """The node of a launch action, started in-process with exactly its parameters (a
    recorder writes its bag into the working directory)."""
    kw = action.kwargs
    common = dict(context=ctx, namespace=kw["namespace"], cli_args=ros_args(action))
    exe = kw["executable"]
    if exe == "simulator":
        return SimulatorNode(kw["name"], **common)
    if exe == "lifecycle_simulator":
        return LifecycleSimulatorNode(kw["name"], **common)
    if exe.endswith("_controller"):
        return ControllerNode(exe.split("_")[0], kw["name"], **common)
    assert exe == "recorder"
    options = make_parser().parse_args(kw["arguments"])  # the recorder's own option parser
    return RecorderNode(kw["name"], parameter_overrides=parameter_overrides(options), **common)


def declared_names(node) -> set[str]:
    return {name for name in node._parameters}


CASES = [
    ("sim.launch.py", {}),
    ("sim.launch.py", {"namespace": "arm1", "config": "soft_arm.yaml",
                       "real_time_factor": 0.5, "publish_clock": "true"}),
    ("sim.launch.py", {"managed": "true"}),
    ("control.launch.py", {}),
    ("control.launch.py", {"controller": "pd", "record": "true", "namespace": "arm2",
                           "use_sim_time": "false"}),
    ("control.launch.py", {"controller": "lqg", "config": str(SOFT_ARM), "record": "true",
                           "bag": "run1"}),
]


@pytest.mark.parametrize("launch_file, arguments", CASES)
def test_launch_files_name_only_what_exists(launch_api, ctx, tmp_path, monkeypatch, capfd,
                                            launch_file, arguments):
    monkeypatch.chdir(tmp_path)  # the recorder's bag
    declared, actions = launch(LAUNCH / launch_file, **arguments)
    spec_args = composition.LAUNCH_FILES[launch_file][0]
    assert set(declared) == {a.name for a in spec_args}
    for arg in spec_args:
        assert declared[arg.name]["default_value"] == arg.default
        assert declared[arg.name].get("choices") == (list(arg.choices) if arg.choices
                                                     else None)
    assert actions
    for action in actions:
        kw = action.kwargs
        assert kw["package"] == composition.PACKAGE
        assert kw["executable"] in setup_call()["NODES"]  # an entry point of setup.py
        assert (type(action).__name__ == "LifecycleNode") == (kw["executable"] ==
                                                              "lifecycle_simulator")
        node = build(action, ctx)
        try:
            assert node.get_fully_qualified_name() == composition.NodeSpec(
                kw["executable"], kw["name"], kw["namespace"]).fully_qualified_name
            names = declared_names(node)
            for item in kw["parameters"]:
                given = {k: plain(v) for k, v in item.items()} if isinstance(item, dict) \
                    else params_file_values(item, node.get_fully_qualified_name())
                assert set(given) <= names | {"use_sim_time"}, (kw["executable"], given)
                for key, value in given.items():
                    assert node.get_parameter(key).value == value, key
        finally:
            node.destroy_node()
    assert "ignoring unknown parameter" not in capfd.readouterr().err


def test_control_launch_records_the_controllers_reference(launch_api):
    _, actions = launch(LAUNCH / "control.launch.py", controller="pd", record="true",
                        namespace="arm1")
    recorder = next(a for a in actions if a.kwargs["executable"] == "recorder")
    assert "/arm1/pd_controller/reference=std_msgs/msg/Float64" in recorder.kwargs["arguments"]
    sim = next(a for a in actions if a.kwargs["executable"] == "simulator")
    ctl = next(a for a in actions if a.kwargs["executable"] == "pd_controller")
    assert {"publish_clock": True}.items() <= sim.kwargs["parameters"][-1].items()
    assert ctl.kwargs["parameters"][-1] == {"use_sim_time": True}
    # lossless recording: the recorded publishers (namespaced) keep 5 s of 1 kHz ticks
    assert sim.kwargs["parameters"][0] == {
        f"qos_overrides./arm1/{topic}.publisher.depth": composition.LOSSLESS_DEPTH
        for topic in ("joint_states", "tip_deflection", "motor/current")}
    assert ctl.kwargs["parameters"][0] == {
        "qos_overrides./arm1/motor/voltage.publisher.depth": composition.LOSSLESS_DEPTH}
    _, unrecorded = launch(LAUNCH / "control.launch.py", controller="pd", namespace="arm1")
    assert not any(key.startswith("qos_overrides") for action in unrecorded
                   for item in action.kwargs["parameters"] if isinstance(item, dict)
                   for key in item)


def test_robot_state_publisher_gets_the_simulators_urdf(launch_api, tmp_path):
    params = tmp_path / "arm.yaml"
    params.write_text("/**/viscobeam_simulator:\n  ros__parameters:\n    beam:\n"
                      "      length: 0.6\n      segments: 5\n", encoding="utf-8")
    _, actions = launch(LAUNCH / "sim.launch.py", robot_state_publisher="true",
                        config="soft_arm.yaml", params_file=str(params))
    rsp = next(a for a in actions if a.kwargs["executable"] == "robot_state_publisher")
    assert rsp.kwargs["package"] == "robot_state_publisher"
    remaps = dict(rsp.kwargs["remappings"])
    assert remaps["joint_states"] == "beam/joint_states"
    assert remaps["robot_description"] != "robot_description"  # the simulator's is the one
    robot = URDF.from_xml_string(plain(rsp.kwargs["parameters"][0]["robot_description"]))
    virtual = [j for j in robot.joints if j.name.startswith("beam_joint_")]
    assert len(virtual) == 5  # beam.segments of the params file
    assert virtual[1].origin.xyz[0] == pytest.approx(0.6 / 5)  # beam.length of the file


def test_bad_launch_arguments_are_named(launch_api):
    with pytest.raises(ValueError, match="controller"):
        launch(LAUNCH / "control.launch.py", controller="pid")
    with pytest.raises(ValueError, match="record"):
        launch(LAUNCH / "control.launch.py", record="yes")
    with pytest.raises(ValueError, match="real_time_factor"):
        launch(LAUNCH / "sim.launch.py", real_time_factor="fast")


# -- the demo's processes are the composition's -------------------------------------------
def test_demo_starts_the_control_launch_composition(tmp_path):
    children = demo_processes(tmp_path / "params.yaml", tmp_path / "bag", tmp_path, 0.5)
    specs = composition.control_system("lqg", params_file=str(tmp_path / "params.yaml"),
                                       real_time_factor=0.5, use_sim_time=True, record=True,
                                       bag=str(tmp_path / "bag"))
    assert [c.argv for c in children] == [s.command(sys.executable) for s in specs]
    assert [c.name for c in children] == ["recorder", "simulator", "lqg_controller"]
    sim = specs[1]
    depth = [a for topic in ("joint_states", "tip_deflection", "motor/current")
             for a in ("-p", f"qos_overrides./{topic}.publisher.depth:=5000")]
    assert sim.command()[3:] == ["simulator", "--ros-args", "-r", "__node:=viscobeam_simulator",
                                 *depth, "--params-file", str(tmp_path / "params.yaml"),
                                 "-p", "real_time_factor:=0.5", "-p", "publish_clock:=true"]


def test_params_file_sections_match_as_rcl_matches_them(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    a: 1\n"
                    "/**/viscobeam_simulator:\n  ros__parameters:\n    b: {c: 2.0}\n"
                    "arm1:\n  viscobeam_simulator:\n    ros__parameters:\n      d: x\n"
                    "/*/lqg_controller:\n  ros__parameters:\n    e: 3\n", encoding="utf-8")
    assert params_file_values(path, "/viscobeam_simulator") == {"a": 1, "b.c": 2.0}
    assert params_file_values(path, "/arm1/viscobeam_simulator") == {"a": 1, "b.c": 2.0,
                                                                     "d": "x"}
    assert params_file_values(path, "/arm1/lqg_controller") == {"a": 1, "e": 3}
    assert params_file_values(path, "/lqg_controller") == {"a": 1}


def test_control_launch_lockstep_puts_both_nodes_in_lock_step():
    from viscobeam_ros.ros.composition import control_system
    nodes = control_system("lqg", lockstep="true", real_time_factor="0.0")
    sim, ctl = nodes[0], nodes[-1]
    own = {k: v for p in sim.parameters if isinstance(p, dict) for k, v in p.items()}
    assert own["lockstep"] is True and own["lockstep_period"] == 10 and own["publish_clock"]
    ctl_own = {k: v for p in ctl.parameters if isinstance(p, dict) for k, v in p.items()}
    assert ctl_own == {"use_sim_time": True, "lockstep": True}
    assert "-p" in sim.ros_arguments() and "lockstep:=true" in sim.ros_arguments()
    plain = control_system("pd")
    assert not any("lockstep" in p for p in plain[0].parameters if isinstance(p, dict))
    with pytest.raises(ValueError, match="lockstep: true needs use_sim_time"):
        control_system("pd", lockstep=True, use_sim_time=False)


def test_die_with_parent_falls_back_loudly(tmp_path, monkeypatch, capsys):
    """No prctl: one warning, children start without it.  A failing prctl in the child:
    one line in the child's log, and the child still runs its program."""
    import ctypes
    import os

    from viscobeam_ros.ros import launcher

    def no_libc(*args, **kwargs):
        raise OSError("libc not found")
    monkeypatch.setattr(launcher, "_prctl_state", {})
    monkeypatch.setattr(ctypes, "CDLL", no_libc)
    assert launcher._preexec() is None and launcher._preexec() is None
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "prctl unavailable" in err[0] and "libc not found" in err[0]

    monkeypatch.setattr(launcher, "_prctl_state", {"prctl": lambda option, sig: -1})
    child = launcher.Child("probe", [sys.executable, "-c", "print('ran')"],
                           tmp_path / "child.log")
    child.start(dict(os.environ), tmp_path)
    assert child.process.wait(timeout=60) == 0
    log = child.log.read_text()
    assert log.count("prctl(PR_SET_PDEATHSIG) failed") == 1 and "ran" in log, log
