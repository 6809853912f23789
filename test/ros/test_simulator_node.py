"""In-process tests of the simulator node with real rclpy.

Each test gets a private ``rclpy.context.Context`` in the ``ros_domain`` fixture's domain and
its own executor, which spins both the simulator and a probe node (subscriptions to every
output, command publishers, service clients) from the test thread.  Deterministic timing
comes from ``start_paused`` + ``~/step`` or from ``real_time_factor`` 0; no wall-clock
threshold is asserted.
"""

import math
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rcl_interfaces.msg import ParameterType
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from viscobeam_ros.io.config import read_yaml_text
from viscobeam_ros.ros import parameters as rp
from viscobeam_ros.model.parameters import ArmParameters, ParameterError, parameter_specs
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import VoltageTable
from viscobeam_ros.sim.simulator import Simulator, simulate
from viscobeam_ros.rig.loop import LoopRunner
from viscobeam_ros.ros.sim_outputs import SimulatorOutputs
from viscobeam_ros.ros.simulator_node import NODE_NAME, SimulatorNode

ROOT = Path(__file__).resolve().parents[2]
PARAMS_FILE = ROOT / "config" / "params.yaml"
DOC_FILE = ROOT / "docs" / "simulator.md"
DT_NS = 1_000_000  # rate_hz 1000
#: Small, fast model for the tests.
SMALL = {"beam.segments": 4}
#: Every stamped output (topic -> type); tip and current are unstamped Float64.
STAMPED = {"joint_states": JointState, "beam/deflection": JointState,
           "beam/marker": Marker, "/clock": Clock, "tip/position": PointStamped}
UNSTAMPED = {"tip_deflection": Float64, "motor/current": Float64}
TIMEOUT = 10.0


def stamp_of(msg) -> int:
    stamp = msg.clock if isinstance(msg, Clock) else msg.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Probe:
    """Test-side node: records every output and calls the simulator's services."""

    def __init__(self, ctx, sim: SimulatorNode) -> None:
        self.sim = sim
        self.node = rclpy.create_node("probe", context=ctx)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(sim)
        self.msgs = {topic: [] for topic in {**STAMPED, **UNSTAMPED, "diagnostics": 0}}
        for topic, msg_type in {**STAMPED, **UNSTAMPED}.items():
            self.node.create_subscription(msg_type, topic, self.msgs[topic].append, 1000)
        self.node.create_subscription(DiagnosticArray, "diagnostics",
                                      self.msgs["diagnostics"].append, 10)
        self.voltage = self.node.create_publisher(Float64, "motor/voltage", 10)
        self.current_command = self.node.create_publisher(Float64, "motor/current_command", 10)
        self.disturbance = self.node.create_publisher(Float64, "hub/disturbance_torque", 10)
        self.clients = {name: self.node.create_client(srv, f"{NODE_NAME}/{name}")
                        for name, srv in (("reset", Trigger), ("pause", SetBool),
                                          ("step", Trigger))}

    def spin_until(self, predicate, timeout: float = TIMEOUT) -> bool:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, name: str, data: bool | None = None):
        client = self.clients[name]
        assert client.wait_for_service(timeout_sec=TIMEOUT)
        request = client.srv_type.Request()
        if data is not None:
            request.data = data
        future = client.call_async(request)
        assert self.spin_until(future.done), f"~/{name} did not answer"
        return future.result()

    def clear(self) -> None:
        for msgs in self.msgs.values():
            msgs.clear()

    def warm_up(self, topics) -> None:
        """Step (paused) or spin (running) until every topic in ``topics`` has delivered."""
        def ready():
            return all(self.msgs[t] for t in topics)
        end = time.monotonic() + TIMEOUT
        while not ready():
            missing = [t for t in topics if not self.msgs[t]]
            assert time.monotonic() < end, f"no messages on {missing}"
            if self.sim.paused:
                self.call("step")
            self.spin_for(0.02)
        self.clear()

    def send(self, publisher, value: float, check=None) -> None:
        """Publish ``value`` until ``check()`` holds (the best-effort subscription matched)."""
        end = time.monotonic() + TIMEOUT
        while True:
            publisher.publish(Float64(data=value))
            if self.spin_until(check, 0.2):
                return
            assert time.monotonic() < end, f"command {value} never arrived"

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def ctx(ros_context):
    return ros_context


@pytest.fixture
def make_sim(ctx):
    made = []

    def factory(**params):
        overrides = [Parameter(k, value=v) for k, v in {**SMALL, **params}.items()]
        node = SimulatorNode(context=ctx, parameter_overrides=overrides)
        probe = Probe(ctx, node)
        made.append((node, probe))
        return node, probe

    yield factory
    for node, probe in made:
        probe.close()
        node.destroy_node()


def offline_states(params: dict, signal, steps: int, x0=None) -> np.ndarray:
    """States at t_0..t_steps of the offline simulate() with the node's model."""
    model = ArmParameters().with_values({k: v for k, v in {**SMALL, **params}.items()
                                         if k in parameter_specs()})
    result = simulate(ArmSystem(model), signal, steps * 1e-3, 1e-3, x0=x0)
    return result.states


# -- parameters, params file, docs --------------------------------------------------------
def test_every_parameter_declared_with_descriptor_from_the_specs(make_sim):
    node, _ = make_sim()
    for name, param in rp.ros_parameters().items():
        spec = param.spec
        assert node.has_parameter(name)
        value = node.get_parameter(name).value
        expected = SMALL.get(name, spec.default)
        assert value == expected and type(value) is spec.kind, name
        desc = node.describe_parameter(name)
        assert desc.read_only == (param.policy == rp.READ_ONLY), name
        assert spec.description in desc.description
        if spec.unit:
            assert f"({spec.unit})" in desc.description, name
        assert rp.allowed_text(spec) in desc.additional_constraints
        if spec.kind is float and spec.low is not None:
            # the descriptor's closed range also admits the value that switches a feature off
            rng = desc.floating_point_range[0]
            assert rng.from_value == (spec.low if spec.off is None else min(spec.low, spec.off))
            assert rng.to_value == (math.inf if spec.high is None else spec.high)
        if spec.kind is int:
            rng = desc.integer_range[0]
            low = spec.low if spec.off is None else min(spec.low, spec.off)
            assert (rng.from_value, rng.to_value) == (low, spec.high)
    assert node.describe_parameter("beam.segments").read_only
    assert node.describe_parameter("rate_hz").read_only
    assert not node.describe_parameter("beam.viscosity").read_only


def test_params_file_is_generated_and_matches_the_core_defaults():
    assert PARAMS_FILE.read_text(encoding="utf-8") == rp.render_params_yaml(), \
        "config/params.yaml drifted: python -m viscobeam_ros.ros.parameters > config/params.yaml"
    data = read_yaml_text(PARAMS_FILE.read_text(encoding="utf-8"), "test")
    flat = {}

    def walk(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}.")
            else:
                flat[prefix + k] = v
    walk(data[rp.PARAMS_FILE_KEY]["ros__parameters"])
    assert flat == rp.defaults()
    for key, spec in parameter_specs().items():
        assert flat[key] == spec.default and type(flat[key]) is spec.kind, key


def test_params_file_loads_through_rcl_with_the_right_types(ctx):
    node = SimulatorNode(context=ctx, cli_args=["--ros-args", "--params-file", str(PARAMS_FILE)])
    try:
        for name, default in rp.defaults().items():
            value = node.get_parameter(name).value
            assert value == default and type(value) is type(default), name
    finally:
        node.destroy_node()


def test_docs_parameter_table_is_generated():
    assert rp.markdown_table() in DOC_FILE.read_text(encoding="utf-8"), \
        "docs/simulator.md is stale: ./dev docs simulator-parameters"


#: Without the reflected rotor inertia a tiny hub makes the lumped mass matrix indefinite.
NO_ROTOR = {"motor.rotor_inertia": 0.0}


@pytest.mark.parametrize("name, value, words, extra", [
    ("beam.length", -1.0, "out of range", {}),        # refused by the descriptor range
    ("beam.length", 0.0, ">= 0.001", {}),              # physical bound of the core's spec
    ("beam.length", 2, "write 2.0", {}),               # integer for a double
    ("integrator", "rk4", "not allowed", {}),
    ("rate_hz", 0, "out of range", {}),
    ("hub.inertia", 1e-9, "too small", NO_ROTOR),      # consistency of the model
    # in range before, they killed the loop thread or the node: now below the physical bound
    ("real_time_factor", 1e-20, "0 (off) or >= 0.001", {}),
    ("real_time_factor", 5e-324, "0 (off) or >= 0.001", {}),
    ("marker_rate_hz", 5e-324, "0 (off) or >= 0.01", {}),
    ("beam.viscosity", 1e308, "<= 1e+16", {}),
])
def test_bad_parameter_at_start_raises_naming_it(ctx, name, value, words, extra):
    overrides = [Parameter(k, value=v) for k, v in {**extra, name: value}.items()]
    with pytest.raises(ParameterError) as info:
        SimulatorNode(context=ctx, parameter_overrides=overrides)
    text = str(info.value)
    assert name in text and words in text and "\n" not in text


def test_run_time_parameters_refused_with_reason_and_old_value_kept(make_sim):
    node, probe = make_sim(start_paused=True, **NO_ROTOR)
    cases = [("beam.length", -1.0), ("beam.length", 0.0), ("beam.length", "long"),
             ("integrator", "rk4"), ("beam.segments", 16), ("rate_hz", 500),
             ("hub.inertia", 1e-9), ("voltage_limit", 0.0), ("initial_angle", math.nan)]
    for name, value in cases:
        before = node.get_parameter(name).value
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, (name, value)
        assert result.reason, (name, value)
        assert node.get_parameter(name).value == before
    assert "hub.inertia" in node.set_parameters(
        [Parameter("hub.inertia", value=1e-9)])[0].reason
    # the same through the ROS parameter services
    client = AsyncParameterClient(probe.node, NODE_NAME)
    assert client.wait_for_services(timeout_sec=TIMEOUT)
    future = client.set_parameters([Parameter("motor.gear_ratio", value=-3.0)])
    assert probe.spin_until(future.done)
    assert not future.result().results[0].successful
    assert node.get_parameter("motor.gear_ratio").value == 12.0


def test_model_change_is_applied_at_the_current_state(make_sim):
    node, probe = make_sim(start_paused=True)
    probe.warm_up(["joint_states"])
    probe.send(probe.voltage, 6.0, lambda: node.latched_input[0] == 6.0)
    for _ in range(20):
        assert probe.call("step").success
    x_before, ticks = node.state, node.ticks
    result = node.set_parameters([Parameter("beam.viscosity", value=0.0),
                                  Parameter("motor.resistance", value=2.0)])
    assert all(r.successful for r in result)
    assert node.ticks == ticks and np.array_equal(node.state, x_before)
    assert probe.call("step").success
    model = ArmParameters().with_values({**SMALL, "beam.viscosity": 0.0,
                                         "motor.resistance": 2.0})
    expected = Simulator(ArmSystem(model), 1e-3, x0=x_before).step([6.0, 0.0])
    np.testing.assert_allclose(node.state, expected, rtol=1e-12, atol=1e-15)
    assert node.set_parameters([Parameter("substeps", value=4)])[0].successful
    assert node.set_parameters([Parameter("real_time_factor", value=0.0)])[0].successful


# -- outputs and stamps ---------------------------------------------------------------------
def test_outputs_of_one_tick_share_one_stamp_and_advance_by_dt(make_sim):
    node, probe = make_sim(start_paused=True, publish_clock=True, marker_rate_hz=1000.0,
                           joint_name="hub", frame_id="world")
    probe.warm_up(list(STAMPED) + list(UNSTAMPED))
    probe.send(probe.voltage, 5.0, lambda: node.latched_input[0] == 5.0)
    probe.clear()
    k0 = node.ticks
    n_steps = 5
    for _ in range(n_steps):
        assert probe.call("step").success
    assert probe.spin_until(lambda: all(len(probe.msgs[t]) >= n_steps
                                        for t in {**STAMPED, **UNSTAMPED}))
    expected = [(k0 + j) * DT_NS for j in range(1, n_steps + 1)]  # origin 0 with /clock
    for topic in STAMPED:
        assert [stamp_of(m) for m in probe.msgs[topic]] == expected, topic
    for topic in UNSTAMPED:
        assert len(probe.msgs[topic]) == n_steps, topic
    x = node.state
    lay = node.layout
    js = probe.msgs["joint_states"][-1]
    assert list(js.name) == ["hub"]
    assert js.position[0] == x[lay.theta] and js.velocity[0] == x[lay.omega]
    gain = ArmParameters().motor.torque_gain
    assert js.effort[0] == pytest.approx(gain * x[0], rel=1e-15) and js.effort[0] != 0.0
    assert probe.msgs["tip_deflection"][-1].data == x[lay.tip]
    assert probe.msgs["motor/current"][-1].data == x[0]
    tip = probe.msgs["tip/position"][-1]
    assert tip.header.frame_id == "hub_link" and tip.point.y == x[lay.tip]
    params = ArmParameters()
    assert tip.point.x == params.beam.hub_radius + params.beam.length and tip.point.z == 0.0
    profile = probe.msgs["beam/deflection"][-1]
    n = SMALL["beam.segments"]
    assert list(profile.name) == [f"w_{i}" for i in range(n + 1)]
    assert list(profile.position) == [0.0, *x[lay.w]]
    assert list(profile.velocity) == [0.0, *x[lay.wdot]]
    marker = probe.msgs["beam/marker"][-1]
    assert marker.header.frame_id == "world" and marker.type == Marker.LINE_STRIP
    assert len(marker.points) == n + 1
    r, theta = ArmParameters().beam.hub_radius, x[lay.theta]
    assert marker.points[0].x == pytest.approx(r * math.cos(theta))
    assert marker.points[0].y == pytest.approx(r * math.sin(theta))
    # paused: nothing more is published but the next ~/step (each publisher delivers in
    # order: once its message is in, nothing between can still come)
    probe.clear()
    assert probe.call("step").success
    assert probe.spin_until(lambda: all(probe.msgs[t] for t in STAMPED))
    for topic in STAMPED:
        assert [stamp_of(m) for m in probe.msgs[topic]] == [(k0 + n_steps + 1) * DT_NS], topic


def test_unpaced_sim_time_is_ticks_times_dt(make_sim):
    node, probe = make_sim(real_time_factor=0.0, publish_clock=True)
    assert probe.spin_until(lambda: len(probe.msgs["joint_states"]) > 200)
    assert probe.call("pause", True).success        # no tick in flight after the answer
    ticks = node.ticks
    topics = ("joint_states", "/clock", "beam/deflection")
    # The newest samples are delivered reliably, possibly after a repair round of the
    # protocol (the reader dropped some of the flood).
    assert probe.spin_until(lambda: all(
        probe.msgs[t] and stamp_of(probe.msgs[t][-1]) == ticks * DT_NS for t in topics))
    for topic in topics:
        stamps = np.array([stamp_of(m) for m in probe.msgs[topic]])
        assert np.all(stamps % DT_NS == 0), topic   # origin 0 with /clock: ticks * dt
        assert np.all(np.diff(stamps) > 0), topic
        assert stamps[-1] == ticks * DT_NS, topic   # the last tick's stamp
    assert ticks > 200


def test_unpaced_runs_publish_every_kth_tick(make_sim):
    node, probe = make_sim(real_time_factor=0.0, publish_clock=True, publish_every=7)
    assert probe.spin_until(lambda: len(probe.msgs["joint_states"]) > 30)
    assert probe.call("pause", True).success
    ticks = node.ticks
    topics = ("joint_states", "/clock", "beam/deflection")
    due = ticks - ticks % 7                          # the last tick that published
    assert probe.spin_until(lambda: all(
        probe.msgs[t] and stamp_of(probe.msgs[t][-1]) == due * DT_NS for t in topics))
    for topic in topics:
        stamps = np.array([stamp_of(m) for m in probe.msgs[topic]])
        assert np.all(stamps % (7 * DT_NS) == 0), topic
    # paced again, every tick publishes whatever publish_every says
    node.set_parameters([Parameter("real_time_factor", value=1.0)])
    probe.clear()
    assert probe.call("pause", False).success
    assert probe.spin_until(lambda: len(probe.msgs["joint_states"]) > 20)
    stamps = np.array([stamp_of(m) for m in probe.msgs["joint_states"]])
    assert np.any(stamps % (7 * DT_NS) != 0)
    assert set(np.diff(stamps)) == {DT_NS}


def test_voltage_commands_follow_the_offline_model(make_sim):
    node, probe = make_sim(start_paused=True)
    probe.warm_up(["joint_states", "beam/deflection"])
    probe.send(probe.voltage, 3.0, lambda: node.latched_input[0] == 3.0)
    probe.clear()
    k0 = node.ticks
    steps = 40
    for _ in range(steps):
        assert probe.call("step").success
    assert probe.spin_until(lambda: len(probe.msgs["beam/deflection"]) >= steps)
    ref = offline_states({}, VoltageTable(np.array([0.0]), np.array([3.0])), steps)
    lay = node.layout
    by_stamp = {stamp_of(m): m for m in probe.msgs["joint_states"]}
    tips = {stamp_of(m): m.position[-1] for m in probe.msgs["beam/deflection"]}
    assert len(by_stamp) == steps
    for stamp, msg in by_stamp.items():
        k = (stamp - node.stamp_ns(0)) // DT_NS - k0
        assert msg.position[0] == pytest.approx(ref[k, lay.theta], rel=1e-12, abs=1e-15)
        assert msg.velocity[0] == pytest.approx(ref[k, lay.omega], rel=1e-12, abs=1e-15)
        assert tips[stamp] == pytest.approx(ref[k, lay.tip], rel=1e-12, abs=1e-18)
    assert ref[-1, lay.omega] > 0


# -- commands: watchdog, non-finite and huge values -----------------------------------------
def test_watchdog_drops_the_voltage_after_the_timeout(make_sim):
    node, probe = make_sim(start_paused=True, command_timeout=0.01)
    probe.warm_up(["joint_states"])
    probe.send(probe.voltage, 5.0, lambda: node.latched_input[0] == 5.0)
    x0 = node.state
    assert not np.any(x0)
    for _ in range(30):
        assert probe.call("step").success
    ref = offline_states({}, VoltageTable(np.array([0.0, 0.01]), np.array([5.0, 0.0])), 30)
    np.testing.assert_allclose(node.state, ref[-1], rtol=1e-12, atol=1e-15)
    assert node.latched_input[0] == 0.0


def test_non_finite_commands_are_rejected_and_huge_ones_clipped(make_sim, capfd):
    node, probe = make_sim(start_paused=True, voltage_limit=4.0, disturbance_limit=0.5)
    probe.warm_up(["joint_states"])
    for _ in range(int(TIMEOUT / 0.2)):  # until both best-effort subscriptions matched
        for bad in (math.nan, math.inf, -math.inf):
            probe.voltage.publish(Float64(data=bad))
            probe.disturbance.publish(Float64(data=bad))
        if probe.spin_until(lambda: node.core.stats.rejected >= 6, 0.2):
            break
    else:
        raise AssertionError("the non-finite commands never arrived")
    assert node.latched_input == (0.0, 0.0)
    for _ in range(5):
        assert probe.call("step").success
    assert not np.any(node.state)
    probe.send(probe.voltage, 1e300, lambda: node.latched_input[0] == 4.0)
    probe.send(probe.disturbance, -1e300, lambda: node.latched_input[1] == -0.5)
    steps = 20
    for _ in range(steps):
        assert probe.call("step").success
    ref = offline_states({}, lambda t: np.array([4.0, -0.5]), steps)
    np.testing.assert_allclose(node.state, ref[-1], rtol=1e-12, atol=1e-15)
    assert np.all(np.isfinite(node.state))
    err = capfd.readouterr().err
    assert "rejected non-finite voltage command" in err
    assert "clipped to 4 V" in err


# -- services, non-finite state -------------------------------------------------------------
def test_pause_step_and_reset_services(make_sim):
    node, probe = make_sim()
    assert probe.spin_until(lambda: len(probe.msgs["joint_states"]) > 5)
    response = probe.call("step")
    assert not response.success and "not paused" in response.message
    assert probe.call("pause", True).success and node.paused
    probe.spin_for(0.05)
    probe.clear()
    ticks = node.ticks
    probe.spin_for(0.1)
    # paused: no tick after the pause (a message of an earlier tick may still be in flight)
    assert node.ticks == ticks
    assert all(stamp_of(m) <= node.stamp_ns(ticks) for m in probe.msgs["joint_states"])
    for j in range(3):
        response = probe.call("step")
        assert response.success and f"{(ticks + j + 1) * 1e-3:.6f}" in response.message
    assert node.ticks == ticks + 3
    probe.send(probe.voltage, 2.0, lambda: node.latched_input[0] == 2.0)
    for _ in range(10):
        probe.call("step")
    assert node.state[node.layout.omega] != 0.0
    assert node.set_parameters([Parameter("initial_angle", value=0.5)])[0].successful
    response = probe.call("reset")
    assert response.success
    x = node.state
    assert x[node.layout.theta] == 0.5 and np.count_nonzero(x) == 1
    assert node.latched_input == (0.0, 0.0)
    assert node.ticks == ticks + 13           # simulation time never jumps back
    assert probe.call("pause", False).success and not node.paused
    assert probe.spin_until(lambda: node.ticks > ticks + 20)


def test_non_finite_state_stops_integration_and_reset_recovers(make_sim, capfd):
    node, probe = make_sim(real_time_factor=0.0)
    assert probe.spin_until(lambda: node.ticks > 10)
    # the explicit scheme at dt = 1 ms is far above its stability limit: it overflows
    assert node.set_parameters([Parameter("integrator", value="central-difference")])[0] \
        .successful
    probe.send(probe.voltage, 10.0, lambda: node.latched_input[0] == 10.0)
    assert probe.spin_until(lambda: node.failure is not None)
    assert np.all(np.isfinite(node.state))        # the last finite state is kept
    ticks = node.ticks
    probe.spin_for(0.1)
    assert node.ticks == ticks                    # stopped, node still up
    assert probe.spin_until(lambda: any(
        m.status[0].level == DiagnosticStatus.ERROR for m in probe.msgs["diagnostics"]))
    assert probe.call("pause", True).success
    response = probe.call("step")
    assert not response.success and "~/reset" in response.message
    assert "integration stopped" in capfd.readouterr().err
    response = probe.call("reset")
    assert response.success and "resumed" in response.message
    assert node.failure is None
    assert probe.call("step").success and np.all(np.isfinite(node.state))
    assert node.ticks == ticks + 1


def _diagnostics(probe, predicate):
    """The first ``/diagnostics`` status (with its key/values) satisfying ``predicate``."""
    found = []

    def match():
        for msg in probe.msgs["diagnostics"]:
            status = msg.status[0]
            values = {kv.key: kv.value for kv in status.values}
            if predicate(status, values):
                found.append((status, values))
                return True
        return False
    assert probe.spin_until(match), [m.status[0].message for m in probe.msgs["diagnostics"]]
    return found[0]


def test_diagnostics_report_the_ticks_state_and_commands(make_sim):
    node, probe = make_sim(start_paused=True)
    probe.warm_up(["joint_states"])
    probe.send(probe.voltage, 3.0, lambda: node.latched_input[0] == 3.0)
    probe.voltage.publish(Float64(data=math.nan))
    assert probe.spin_until(lambda: node.core.stats.rejected == 1)
    for _ in range(7):
        assert probe.call("step").success
    ticks, x = node.ticks, node.state
    status, values = _diagnostics(probe, lambda s, v: v["ticks"] == str(ticks))
    assert status.level == DiagnosticStatus.OK and status.message == "paused"
    assert values["sim_time_s"] == f"{ticks * 1e-3:.6f}"
    assert float(values["theta_rad"]) == pytest.approx(x[node.layout.theta], rel=1e-8)
    assert values["voltage_applied_v"] == "3" and values["commands_rejected"] == "1"
    # ~/step ticks are not paced: no lateness, no overrun, whatever the machine's load
    assert values["overruns_total"] == "0" and values["slips_total"] == "0"
    assert values["paused"] == "true" and values["integration_ok"] == "true"
    assert ParameterType.PARAMETER_DOUBLE == node.describe_parameter("beam.length").type


def test_a_late_tick_is_an_overrun_and_diagnostics_warn(make_sim):
    """A tick that takes 5 periods (injected) makes the next one start >= 1 period after
    its release: at least that overrun is counted (load may add more), and the window
    holding it is WARN."""
    node, probe = make_sim()
    assert probe.spin_until(lambda: node.ticks > 20)
    sim = node.core.simulator
    step, slow = sim.step, []

    def late_step(u):
        if not slow:
            slow.append(node.ticks)
            time.sleep(5 * node.dt)
        return step(u)
    with node.core.exclusive():
        sim.step = late_step
    assert probe.spin_until(lambda: slow and node.ticks > slow[0] + 2)
    status, values = _diagnostics(probe, lambda s, v: int(v["overruns_total"]) >= 1)
    assert int(values["overruns_in_window"]) >= 1
    assert status.level == DiagnosticStatus.WARN and "overruns" in status.message
    assert float(values["max_lateness_ms"]) >= 1.0


# -- model extensions: flexible joint, payload, friction (docs/simulator.md) ----------------
#: A flexible joint and a payload on the small model.
EXTENDED = {"joint.flexible": True, "joint.stiffness": 200.0, "payload.mass": 0.3,
            "payload.inertia": 0.01}


def test_flexible_joint_publishes_hub_then_motor_side_joint(make_sim):
    node, probe = make_sim(start_paused=True, marker_rate_hz=1000.0, joint_name="hub",
                           motor_joint_name="gearbox", **EXTENDED)
    probe.warm_up(["joint_states", "beam/marker"])
    probe.send(probe.voltage, 5.0, lambda: node.latched_input[0] == 5.0)
    probe.clear()
    for _ in range(30):
        assert probe.call("step").success
    assert probe.spin_until(lambda: len(probe.msgs["joint_states"]) >= 30)
    by_stamp = {stamp_of(m): m for m in probe.msgs["joint_states"]}
    js = by_stamp[max(by_stamp)]
    x, lay = node.state, node.layout
    assert list(js.name) == ["hub", "gearbox"]
    assert list(js.position) == [x[lay.theta], x[lay.motor_angle]]
    assert list(js.velocity) == [x[lay.omega], x[lay.motor_rate]]
    twist = x[lay.motor_angle] - x[lay.theta]
    assert js.effort[0] == pytest.approx(200.0 * twist, rel=1e-12) and js.effort[0] != 0.0
    assert js.effort[1] == pytest.approx(ArmParameters().motor.torque_gain * x[0], rel=1e-15)
    # the same trajectory as the offline model with the same options
    states = offline_states(EXTENDED, VoltageTable(np.array([0.0]), np.array([5.0])), 30)
    np.testing.assert_allclose(x, states[-1], rtol=1e-12, atol=1e-15)
    # the payload is drawn as a sphere at the tip of the beam's line strip
    assert probe.spin_until(lambda: any(m.id == 1 for m in probe.msgs["beam/marker"]))
    sphere = [m for m in probe.msgs["beam/marker"] if m.id == 1][-1]
    strip = [m for m in probe.msgs["beam/marker"] if m.id == 0 and
             stamp_of(m) == stamp_of(sphere)][0]
    assert sphere.type == Marker.SPHERE and sphere.ns == strip.ns
    assert (sphere.pose.position.x, sphere.pose.position.y) == (strip.points[-1].x,
                                                                strip.points[-1].y)
    # a 0.3 kg steel ball is 4.2 cm across
    assert sphere.scale.x == pytest.approx((6 * 0.3 / (math.pi * 7850)) ** (1 / 3))


def test_joint_flexibility_is_read_only_and_friction_needs_an_implicit_step(make_sim):
    node, probe = make_sim(start_paused=True)
    assert node.describe_parameter("joint.flexible").read_only
    assert list(node.layout.names()) == ArmSystem(
        ArmParameters().with_values(SMALL)).layout.names()
    assert node.set_parameters([Parameter("integrator", value="central-difference")])[0] \
        .successful
    result = node.set_parameters([Parameter("friction.coulomb", value=0.2)])[0]
    assert not result.successful and "central-difference" in result.reason
    assert node.get_parameter("friction.coulomb").value == 0.0
    result = node.set_parameters([Parameter("friction.stiction", value=0.1),
                                  Parameter("friction.coulomb", value=0.2)])
    assert not any(r.successful for r in result)
    assert node.set_parameters([Parameter("integrator", value="midpoint")])[0].successful
    assert node.set_parameters([Parameter("friction.coulomb", value=0.2)])[0].successful
    assert node.set_parameters([Parameter("payload.mass", value=0.5)])[0].successful
    assert probe.call("step").success


# -- sensors, amplifier, lock-step ---------------------------------------------------------
SENSORS = {"sensors.encoder_counts": 4096, "sensors.tip_noise": 1e-4,
           "sensors.angle_noise": 1e-3, "sensors.delay_ticks": 2, "sensors.seed": 5}


def test_published_measurements_are_the_sensor_model_s_delayed_and_stamped_when_taken(
        make_sim):
    node, probe = make_sim(start_paused=True, publish_clock=True, **SENSORS)
    probe.warm_up(["joint_states", "tip/position", "beam/deflection"])
    probe.send(probe.voltage, 6.0, lambda: node.latched_input[0] == 6.0)
    k0 = node.ticks
    states = {}
    for _ in range(30):
        assert probe.call("step").success
        states[node.ticks] = node.state
    assert probe.spin_until(lambda: len(probe.msgs["tip/position"]) >= 30
                            and len(probe.msgs["beam/deflection"]) >= 30)
    joint = {stamp_of(m): m for m in probe.msgs["joint_states"]}
    tips = {stamp_of(m): m for m in probe.msgs["tip/position"]}
    deflection = {stamp_of(m) // DT_NS: m for m in probe.msgs["beam/deflection"]}
    # published at ticks k0+1..k0+30: the samples taken 2 ticks earlier, stamped so
    assert sorted(joint) == [(k0 + j - 2) * DT_NS for j in range(1, 31)]
    assert sorted(deflection) == list(range(k0 + 1, k0 + 31))  # the true profile: no delay
    # the model's numbers: tick k's normals are row k of PCG64(seed) (4 per tick, from tick
    # 0, the node's first publication), applied to the true values of tick k
    normals = np.random.Generator(np.random.PCG64(5)).standard_normal((k0 + 40, 4))
    lay = node.layout
    q = 2 * math.pi / 4096
    checked = 0
    for stamp, msg in joint.items():
        k = stamp // DT_NS
        if k not in states:
            continue
        expected = np.rint((states[k][lay.theta] + 1e-3 * normals[k, 0]) / q) * q
        assert msg.position[0] == expected
        assert tips[stamp].point.y == states[k][lay.tip] + 1e-4 * normals[k, 2]
        checked += 1
    assert checked == 28
    assert node.get_parameter("sensors.seed").value == 5
    assert node.describe_parameter("sensors.seed").read_only


def test_current_mode_takes_the_current_command_and_watches_it(make_sim):
    node, probe = make_sim(start_paused=True, **{"actuator.mode": "current",
                                                 "actuator.current_limit": 2.0,
                                                 "command_timeout": 0.01})
    probe.warm_up(["joint_states"])
    probe.send(probe.current_command, 5.0, lambda: node.latched_input[0] == 2.0)  # clipped
    for _ in range(5):
        assert probe.call("step").success
    assert node.state[0] > 0.1  # the drive pushes the current towards 2 A
    assert probe.spin_until(lambda: probe.msgs["joint_states"])
    for _ in range(20):  # 10 ms without a current command: the watchdog sets 0 A
        probe.call("step")
    assert node.latched_input[0] == 0.0


def test_lockstep_without_publish_clock_is_refused(ctx):
    with pytest.raises(ParameterError, match="lockstep = true requires publish_clock"):
        SimulatorNode(context=ctx, parameter_overrides=[Parameter("lockstep", value=True)])


def test_lockstep_waits_for_each_command_and_counts_missed_ones(make_sim):
    node, probe = make_sim(publish_clock=True, lockstep=True, lockstep_period=5,
                           real_time_factor=0.0)
    # tick 0 is a command instant: nothing is integrated until a command arrives
    assert probe.spin_until(lambda: len(probe.msgs["joint_states"]) >= 1)
    assert node.ticks == 0
    # a reader that joins while the simulator waits gets the awaited set: re-sent for it
    late = []
    probe.node.create_subscription(JointState, "joint_states", late.append, 10)
    assert probe.spin_until(lambda: late)
    assert node.ticks == 0
    assert all(stamp_of(m) == 0 for m in probe.msgs["joint_states"] + late)
    for j in range(1, 4):
        probe.voltage.publish(Float64(data=1.0))
        # one command: exactly one period of ticks, then the next instant waits
        assert probe.spin_until(lambda: node.ticks == 5 * j)
    assert node.set_parameters([Parameter("lockstep_timeout", value=0.05)])[0].successful
    assert probe.spin_until(lambda: node.ticks >= 30)  # timed out: the held command acts
    diag = {}
    assert probe.spin_until(lambda: any(
        kv.key == "lockstep_missed_commands" and int(kv.value) > 0
        for m in probe.msgs["diagnostics"] for st in m.status for kv in st.values))
    for m in probe.msgs["diagnostics"]:
        for st in m.status:
            diag.update({kv.key: kv.value for kv in st.values})
    assert int(diag["lockstep_resent"]) >= 1 and int(diag["lockstep_waits"]) >= 3


def test_a_lockstep_stall_is_said_in_a_warning_and_the_diagnostics(make_sim, capfd):
    """Issue 22.10: lock-step with lockstep_timeout 0 and no controller answering keeps
    waiting, and says so: a WARN line and a WARN diagnostics status naming the instant and
    what it waits for; once a command arrives the next instant is waited for (told by ticks
    and by the instant named, not by time)."""
    node, probe = make_sim(publish_clock=True, lockstep=True, lockstep_period=5,
                           lockstep_timeout=0.0, real_time_factor=0.0)
    wanted = ("lock-step: waiting", "at the command instant t = {t} s (tick {k}) for a "
              "command on /motor/voltage from a controller running with lockstep:=true",
              "waiting for ever (lockstep_timeout 0)")

    def stalled_status(k):
        return [st for m in probe.msgs["diagnostics"] for st in m.status
                if st.level == DiagnosticStatus.WARN
                and all(w.format(t=f"{k * 1e-3:.6f}", k=k) in st.message for w in wanted)]

    err = []

    def warned():  # the loop thread logs it, the diagnostics timer says it: either first
        err.append(capfd.readouterr().err)
        return [line for line in "".join(err).splitlines()
                if line.startswith("[WARN]") and "lock-step: waiting" in line]

    assert probe.spin_until(lambda: stalled_status(0) and warned())
    assert node.ticks == 0
    warns = warned()
    assert all(w.format(t="0.000000", k=0) in warns[0] for w in wanted), warns
    assert "publisher(s) of it matched" in warns[0]
    probe.voltage.publish(Float64(data=1.0))
    assert probe.spin_until(lambda: node.ticks == 5)
    assert probe.spin_until(lambda: stalled_status(5))
    assert node.ticks == 5


# -- failures of the loop thread, rebuilds, shutdown (docs/simulator.md, "Failures") --------
def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("[ERROR]")]


def test_an_exception_in_a_tick_stops_integration_loudly_and_reset_recovers(make_sim, capfd,
                                                                            monkeypatch):
    node, probe = make_sim(real_time_factor=0.0)
    assert probe.spin_until(lambda: node.ticks > 10)
    capfd.readouterr()
    publish, injected = SimulatorOutputs.publish, []

    def broken(self, *args):
        if not injected:
            injected.append(node.ticks)
            raise RuntimeError("injected publication fault")
        return publish(self, *args)
    monkeypatch.setattr(SimulatorOutputs, "publish", broken)
    assert probe.spin_until(lambda: node.failure is not None)
    assert "RuntimeError: injected publication fault" in node.failure
    ticks = node.ticks
    status, values = _diagnostics(probe, lambda s, v: s.level == DiagnosticStatus.ERROR)
    assert "injected publication fault" in status.message
    assert values["integration_ok"] == "false" and node.loop.alive
    assert node.ticks == ticks  # stopped where it failed, node up
    errors = _error_lines(capfd.readouterr().err)
    assert len(errors) == 1 and "tick failed" in errors[0] and "~/reset" in errors[0], errors
    response = probe.call("reset")
    assert response.success and "resumed" in response.message and node.failure is None
    assert probe.spin_until(lambda: node.ticks > ticks + 10)
    assert np.all(np.isfinite(node.state)) and node.fatal_error is None


def test_a_dead_loop_thread_is_reported_and_fatal(make_sim, capfd):
    """An exception outside a tick (here: in the loop's own bookkeeping) ends the thread:
    diagnostics ERROR, one error line, ``fatal_error`` set (main() exits with status 1,
    test_process.py), ~/reset refused."""
    node, probe = make_sim(real_time_factor=0.0)
    assert probe.spin_until(lambda: node.ticks > 10)
    capfd.readouterr()

    def broken(start, busy):
        raise ValueError("injected bookkeeping fault")
    node.core.stats.record = broken
    assert probe.spin_until(lambda: node.fatal_error is not None)
    assert node.loop.join(TIMEOUT)
    assert "loop thread failed: ValueError: injected bookkeeping fault" in node.fatal_error
    status, _ = _diagnostics(probe, lambda s, v: s.level == DiagnosticStatus.ERROR)
    assert "loop thread failed" in status.message
    errors = _error_lines(capfd.readouterr().err)
    assert len(errors) == 1 and "status 1" in errors[0], errors
    response = probe.call("reset")
    assert not response.success and "restart the node" in response.message


def test_a_rebuild_is_built_outside_the_state_lock_and_swapped_between_ticks(
        make_sim, monkeypatch):
    node, probe = make_sim(real_time_factor=0.0)
    assert probe.spin_until(lambda: node.ticks > 10)
    warm_up, during = Simulator.warm_up, []

    def slow_warm_up(self):  # the loop must tick on while the new model builds
        start = node.ticks
        end = time.monotonic() + TIMEOUT
        while node.ticks < start + 20 and time.monotonic() < end:
            time.sleep(0.001)
        during.append(node.ticks - start)
        return warm_up(self)
    monkeypatch.setattr(Simulator, "warm_up", slow_warm_up)
    old = node.core.simulator
    assert node.set_parameters([Parameter("beam.viscosity", value=2.0e7)])[0].successful
    assert during and during[0] >= 20, during
    sim = node.core.simulator
    assert sim is not old and sim.system.params.beam.viscosity == 2.0e7
    before = node.ticks
    assert probe.spin_until(lambda: node.ticks > before + 10)
    assert np.all(np.isfinite(node.state))


def test_the_post_set_callback_never_raises(make_sim, capfd):
    """If swapping in an accepted value failed (injected: it cannot in normal operation),
    set_parameters still returns and the failure is reported like a failed tick."""
    node, probe = make_sim(real_time_factor=0.0)
    assert probe.spin_until(lambda: node.ticks > 10)
    capfd.readouterr()

    def broken(prepared, also=None):
        raise RuntimeError("injected swap fault")
    node.core.swap = broken
    result = node.set_parameters([Parameter("command_timeout", value=0.5)])[0]
    assert result.successful
    assert node.failure is not None and "injected swap fault" in node.failure
    errors = _error_lines(capfd.readouterr().err)
    assert len(errors) == 1 and "command_timeout" in errors[0], errors


def test_destroy_under_load_joins_the_loop_before_the_interface_goes(make_sim, capfd):
    """Unpaced, every output subscribed, commands arriving, a rebuild just done: destroy_node
    stops and joins the loop thread before it destroys a single publisher."""
    node, probe = make_sim(real_time_factor=0.0, marker_rate_hz=1000.0)
    assert probe.spin_until(lambda: node.ticks > 50)
    assert node.set_parameters([Parameter("integrator", value="midpoint")])[0].successful
    for k in range(50):
        probe.voltage.publish(Float64(data=0.1 * k))
        probe.disturbance.publish(Float64(data=0.01))
        probe.executor.spin_once(timeout_sec=0.001)
    loop = node.loop
    seen = []
    for name in ("destroy_publisher", "destroy_subscription", "destroy_service",
                 "destroy_timer"):
        original = getattr(node, name)

        def spy(handle, _original=original):
            seen.append(loop.alive)
            return _original(handle)
        setattr(node, name, spy)
    ticks = node.ticks
    assert ticks > 50 and loop.alive
    node.destroy_node()
    assert seen and not any(seen) and not loop.alive
    err = capfd.readouterr().err
    assert not _error_lines(err) and "Traceback" not in err, err


def test_a_signal_at_the_end_of_the_build_leaves_no_error(ctx, monkeypatch):
    """SIGINT (KeyboardInterrupt from run_node's handler) after the loop runner exists but
    before its thread started: the interrupt propagates as such (main() exits 0), nothing
    else is raised while cleaning up."""
    def interrupted(self):
        raise KeyboardInterrupt
    monkeypatch.setattr(LoopRunner, "start", interrupted)
    with pytest.raises(KeyboardInterrupt):
        SimulatorNode(context=ctx, parameter_overrides=[Parameter("beam.segments", value=4)])
