"""The managed simulator (:mod:`viscobeam_ros.ros.lifecycle_simulator`) driven through its
lifecycle services, as a lifecycle manager drives it (real rclpy, private context)."""

from __future__ import annotations

import subprocess
import sys

import pytest
import rclpy
from conftest import spin_until
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from viscobeam_ros.ros.lifecycle_simulator import LifecycleSimulatorNode

TIMEOUT = 20.0


@pytest.fixture
def managed(ros_context):
    ctx = ros_context
    made = []

    def factory(**params):
        sim = LifecycleSimulatorNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in {"beam.segments": 4, **params}.items()])
        probe = rclpy.create_node("manager", context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(sim)
        executor.add_node(probe)
        made.append((sim, probe, executor))
        return sim, Manager(probe, executor)

    yield factory
    for sim, probe, executor in made:
        executor.shutdown()
        probe.destroy_node()
        sim.destroy_node()


class Manager:
    """The test's lifecycle manager: calls the node's lifecycle and simulator services."""

    def __init__(self, node, executor) -> None:
        self.node, self.executor = node, executor
        self.joint_states = []
        node.create_subscription(JointState, "joint_states", self.joint_states.append, 100)
        self.descriptions = []
        node.create_subscription(String, "robot_description", self.descriptions.append,
                                 QoSProfile(depth=1,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def spin_until(self, predicate, timeout=TIMEOUT) -> bool:
        return spin_until(self.executor, predicate, timeout)

    def call(self, srv_type, name, **fields):
        client = self.node.create_client(srv_type, f"viscobeam_simulator/{name}")
        assert client.wait_for_service(timeout_sec=TIMEOUT), name
        future = client.call_async(srv_type.Request(**fields))
        assert self.spin_until(future.done), f"{name} did not answer"
        self.node.destroy_client(client)
        return future.result()

    def transition(self, transition_id: int) -> bool:
        return self.call(ChangeState, "change_state",
                         transition=Transition(id=transition_id)).success

    def state(self) -> int:
        return self.call(GetState, "get_state").current_state.id


def test_configure_activate_deactivate_cleanup(managed):
    sim, manager = managed()
    assert manager.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert not sim.built and not sim.count_publishers("joint_states")
    assert manager.transition(Transition.TRANSITION_CONFIGURE)
    assert manager.state() == State.PRIMARY_STATE_INACTIVE
    # configured: the model exists, the robot description is out, the loop does not tick
    assert sim.built and manager.spin_until(lambda: manager.descriptions)
    assert "<robot" in manager.descriptions[-1].data
    ticks = sim.ticks
    assert not manager.call(SetBool, "pause", data=False).success  # no resuming while inactive
    assert not manager.call(Trigger, "step").success
    assert manager.transition(Transition.TRANSITION_ACTIVATE)
    assert manager.state() == State.PRIMARY_STATE_ACTIVE
    assert manager.spin_until(lambda: len(manager.joint_states) >= 20)
    assert manager.transition(Transition.TRANSITION_DEACTIVATE)
    paused_at = sim.ticks
    assert paused_at > ticks
    received = len(manager.joint_states)
    manager.spin_until(lambda: False, 0.3)  # let anything in flight arrive
    assert sim.ticks == paused_at  # no tick while inactive
    stamps = [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
              for m in manager.joint_states]
    assert max(stamps) <= sim.stamp_ns(paused_at) and len(manager.joint_states) >= received
    # active again: simulation time goes on from where it stopped
    assert manager.transition(Transition.TRANSITION_ACTIVATE)
    assert manager.spin_until(lambda: sim.ticks > paused_at + 10)
    assert manager.transition(Transition.TRANSITION_DEACTIVATE)
    assert manager.transition(Transition.TRANSITION_CLEANUP)
    assert manager.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert not sim.built
    assert manager.spin_until(lambda: not sim.count_publishers("joint_states")
                              and not sim.count_subscribers("motor/voltage"))
    # and up again from the start
    assert manager.transition(Transition.TRANSITION_CONFIGURE)
    assert sim.ticks == 0


def test_configure_fails_for_an_inconsistent_model_and_can_be_retried(managed, capfd):
    # each value is valid on its own; together the hub is too light for the link
    sim, manager = managed(**{"motor.rotor_inertia": 0.0, "hub.inertia": 1e-9})
    assert not manager.transition(Transition.TRANSITION_CONFIGURE)
    assert manager.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert "configure failed" in capfd.readouterr().err
    sim.set_parameters([Parameter("hub.inertia", value=0.0174)])
    assert manager.transition(Transition.TRANSITION_CONFIGURE)
    assert manager.state() == State.PRIMARY_STATE_INACTIVE


def test_lifecycle_executable_help_and_bad_parameter():
    cmd = [sys.executable, "-m", "viscobeam_ros.ros.lifecycle_simulator"]
    out = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "lifecycle_simulator" in out.stdout
    bad = subprocess.run([*cmd, "--ros-args", "-p", "beam.length:=-1.0"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "beam.length" in bad.stderr
