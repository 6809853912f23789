"""The contract ``ros2 run viscobeam_ros simulator`` relies on, without ``ros2``.

A copy of the package is built with ``colcon build`` in a temporary workspace (a plain
install, as a user's workspace would have; it takes a few seconds).  ``colcon list`` must see
it as ``ros.ament_python`` (otherwise ``install/setup.bash`` would not export
``AMENT_PREFIX_PATH``).  Then, with the environment ``install/setup.bash`` would set, the
prefix is found with ``ament_index_python``, every ``<prefix>/lib/viscobeam_ros/<name>`` (the
files ``ros2 run`` executes) is there beside its console script ``viscobeam-<name>``, the launch
files and the URDF are in ``share/``, and ``lib/viscobeam_ros/simulator`` is started: it
publishes ``joint_states`` and exits 0 on SIGINT.
"""

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from viscobeam_ros.ros.composition import EXECUTABLES, LAUNCH_FILES

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "viscobeam_ros"
#: Not part of the package sources (build products, environments, VCS).
IGNORE = shutil.ignore_patterns(".git", "build", "install", "log", ".venv", "venv",
                                "__pycache__", "*.egg-info", ".pytest_cache")
TIMEOUT = 120.0
#: Hang guard for the installed simulator's first joint_states: a fresh install compiles the
#: step kernel with a cold numba cache (16 s on an idle 2-core VM, 30 s and more while two
#: other processes keep both cores busy) before the first tick.
FIRST_MESSAGE_TIMEOUT = 300.0


def colcon() -> str:
    exe = Path(sys.executable).parent / "colcon"
    found = str(exe) if exe.is_file() else shutil.which("colcon")
    assert found, "colcon not found: pip install colcon-common-extensions (test extra)"
    return found


def run(args, cwd, env) -> str:
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=TIMEOUT)
    assert proc.returncode == 0, f"{' '.join(map(str, args))} failed:\n{proc.stdout}\n" \
                                 f"{proc.stderr}"
    return proc.stdout


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A colcon workspace with the package built into ``install/`` (built once)."""
    ws = tmp_path_factory.mktemp("colcon_ws")
    shutil.copytree(ROOT, ws / "src" / PACKAGE, ignore=IGNORE)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}"
                                f"{os.environ.get('PATH', '')}")
    listing = run([colcon(), "list"], ws, env)
    run([colcon(), "build", "--packages-select", PACKAGE], ws, env)
    return ws, listing


def test_colcon_sees_an_ament_python_package(workspace):
    _, listing = workspace
    assert re.search(rf"^{PACKAGE}\s+src/{PACKAGE}\s+\(ros\.ament_python\)$", listing, re.M), \
        listing


def test_built_simulator_runs_from_the_ament_prefix(workspace, monkeypatch, ros_domain,
                                                    tmp_path):
    ws, _ = workspace
    install = ws / "install" / PACKAGE
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(install))   # as install/setup.bash does
    prefix = Path(get_package_prefix(PACKAGE))
    assert prefix == install
    share = Path(get_package_share_directory(PACKAGE))
    assert (share / "package.xml").is_file()
    params = share / "config" / "params.yaml"
    assert params.is_file()
    for name in EXECUTABLES:  # what ros2 run runs, and the console script it starts
        for path in (prefix / "lib" / PACKAGE / name, prefix / "lib" / PACKAGE / (
                "viscobeam-" + name.replace("_", "-"))):
            assert path.is_file() and os.access(path, os.X_OK), f"{path} not installed"
    for launch_file in LAUNCH_FILES:
        assert (share / "launch" / launch_file).is_file()
    assert (share / "urdf" / "viscobeam_arm.urdf").is_file()
    exe = prefix / "lib" / PACKAGE / "simulator"
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(site), *filter(None, [os.environ.get("PYTHONPATH")])]))
    where = run([sys.executable, "-c", f"import {PACKAGE}; print({PACKAGE}.__file__)"],
                tmp_path, env).strip()
    assert Path(where).is_relative_to(site), f"imports {where}, not the installed copy"

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = rclpy.create_node("colcon_probe", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    received = []
    node.create_subscription(JointState, "joint_states", received.append, 10)
    err = (tmp_path / "simulator.err").open("w+")
    proc = subprocess.Popen([str(exe), "--ros-args", "--params-file", str(params)],
                            env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=err)
    try:
        end = time.monotonic() + FIRST_MESSAGE_TIMEOUT
        while not received and proc.poll() is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        err.seek(0)
        assert received, f"no joint_states from {exe}:\n{err.read()}"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        err.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
