"""Property-based tests (hypothesis) of the simulator node's command and parameter callbacks.

Two nodes (voltage mode and current mode, ``beam.segments`` 4, the implicit midpoint rule,
paused so that only the test ticks) live for the module; each example calls in-process,
through the node's public API, the core's command latch (what the command subscriptions
call) with any float (NaN, ±inf, huge, subnormal, signed zeros included), or
``set_parameters`` with a random value of a random declared parameter (in range, out of
range, non-finite, of the wrong type), then one step (what ``~/step`` calls). The property,
for every example: a clear refusal naming the input (a rejected command is counted and its
value latched nowhere; a refused parameter's reason names it, or is rclpy's own type or
read-only refusal), or a finite, energy-consistent result (the tick succeeds, every latched
and applied input is within its limit, the new state is finite and an energy-tracking
simulator started from the node's state with the node's applied input reaches the same state
with its energy balance ``E - E_0 - W_in + D`` within the package's bound); never an
exception escaping or a hang (every call runs under a watchdog). A model that is valid but
which the integrator cannot step (non-finite state) must stop integration with a reason,
which is the refusal of that tick. Examples are CI-sized (:data:`PROPERTY`).
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
import rclpy
from conftest import reserved_domain
from hypothesis import HealthCheck, given, settings, strategies as st
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from viscobeam_ros.ros import parameters as rp
from viscobeam_ros.ros.simulator_node import SimulatorNode
from viscobeam_ros.sim.simulator import ENERGY_RESIDUAL_BOUND, Simulator

#: CI-sized, reproducible from the printed example, no example database.
PROPERTY = settings(max_examples=150, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])
#: Watchdog of one callback call, s (a rebuild at n = 4 takes milliseconds once compiled).
CALL_TIMEOUT = 120.0
#: The nodes' model: small and stepped with the energy-conserving implicit midpoint rule,
#: whose discrete energy balance holds to its iteration tolerance (the CLI's property tests
#: use the same bound, test/cli/test_properties.py).
BASE = {"beam.segments": 4, "integrator": "midpoint", "start_paused": True}
#: Floats of every kind the middleware can deliver.
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True) | \
    st.sampled_from([math.nan, math.inf, -math.inf, 5e-324, -5e-324, 1e308, -1e308, 0.0,
                     -0.0, 1e-20])


def watched(func, *args):
    """``func(*args)`` in a thread with a watchdog; its result (its exception re-raised)."""
    outcome = {}

    def target():
        try:
            outcome["value"] = func(*args)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the test thread
            outcome["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(CALL_TIMEOUT)
    assert not thread.is_alive(), f"{getattr(func, '__name__', func)}{args} hung"
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]


@pytest.fixture(scope="module")
def nodes():
    with reserved_domain() as domain:
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=domain)
        made = {mode: SimulatorNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in {**BASE, "actuator.mode": mode}.items()])
            for mode in ("voltage", "current")}
        yield made
        for node in made.values():
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def reset(node) -> None:
    answer = watched(node.core.reset)
    assert answer.success, answer.message


def step_and_check(node) -> None:
    """One ~/step; the property of a result: finite and energy-consistent, or a tick refused
    with a reason (integration stopped) that ~/reset recovers from."""
    core = node.core
    system = core.simulator.system
    x0 = core.state
    tracker = Simulator(system, node.dt, node.get_parameter("integrator").value,
                        node.get_parameter("substeps").value, x0, track_energy=True)
    response = watched(node.loop.step)
    if not response.success:
        assert "integration stopped" in response.message and node.failure, response.message
        assert np.all(np.isfinite(node.state))  # the last finite state is kept
        reset(node)
        return
    x1 = node.state
    assert np.all(np.isfinite(x1)), x1
    voltage, disturbance = core.applied
    assert math.isfinite(voltage) and math.isfinite(disturbance)
    assert abs(disturbance) <= node.get_parameter("disturbance_limit").value
    np.testing.assert_array_equal(tracker.step(np.array([voltage, disturbance])), x1)
    ledger = tracker.ledger
    energy = system.energy(x1)
    scale = max(abs(ledger.initial), abs(energy), abs(ledger.input_work),
                abs(ledger.dissipated), 1e-12)
    assert abs(ledger.residual(energy)) <= ENERGY_RESIDUAL_BOUND * scale, ledger


# -- commands ---------------------------------------------------------------------------------
@PROPERTY
@given(channel=st.sampled_from(["voltage", "current", "disturbance/voltage",
                                "disturbance/current"]),
       value=ANY_FLOAT)
def test_any_command_is_refused_or_latched_clipped_and_stepped(nodes, channel, value):
    mode = channel.split("/")[-1]
    node = nodes[mode]
    reset(node)
    disturbance = channel.startswith("disturbance")
    core = node.core
    latch = core.disturbance if disturbance else core.command
    limit = node.get_parameter("disturbance_limit").value if disturbance else (
        core.model.actuator.current_limit if mode == "current"
        else node.get_parameter("voltage_limit").value)
    before = node.latched_input
    rejected, clipped = core.stats.rejected, core.stats.clipped
    watched(latch, Float64(data=value).data)  # the value as the middleware delivers it
    latched = node.latched_input[1 if disturbance else 0]
    if not math.isfinite(value):  # refused: counted, nothing latched
        assert core.stats.rejected == rejected + 1
        assert node.latched_input == before
    else:
        expected = math.copysign(limit, value) if abs(value) > limit else value
        assert latched == expected
        assert core.stats.clipped == clipped + (abs(value) > limit)
    step_and_check(node)


# -- parameters -------------------------------------------------------------------------------
SPECS = {name: param.spec for name, param in rp.ros_parameters().items()}
#: Parameters not drawn: the config file (a path, read-only: its own tests).
SKIPPED = {rp.CONFIG_FILE}


def values_of(spec):
    """Values for ``spec``: in range, at and beyond the bounds, non-finite, wrong types."""
    if spec.kind is bool:
        return st.booleans() | st.sampled_from(["true", 1, 0.0])
    if spec.kind is str:
        return (st.sampled_from(spec.choices) if spec.choices else st.text(max_size=12)) \
            | st.text(max_size=12) | st.sampled_from([1.0, 2])
    low = -1e300 if spec.low is None else spec.low
    high = 1e300 if spec.high is None else spec.high
    if spec.kind is int:
        inside = st.integers(int(max(low, -2 ** 40)), int(min(high, 2 ** 40)))
        return inside | st.integers(-2 ** 62, 2 ** 62) | st.sampled_from([1.5, "x"])
    inside = st.floats(low, high, allow_nan=False, allow_infinity=False)
    near = st.sampled_from([low, high, math.nextafter(low, -math.inf),
                            math.nextafter(high, math.inf), 0.0, 5e-324, -5e-324])
    specials = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308])
    wrong = st.sampled_from(["text", True, 3, [1.0]])  # 3 for a double: rclpy refuses
    choices = [inside, inside, near, specials, wrong]
    if spec.off is not None:
        choices.append(st.just(float(spec.off)))
    return st.one_of(*choices)


@PROPERTY
@given(data=st.data(), mode=st.sampled_from(["voltage", "current"]))
def test_any_parameter_value_is_refused_with_a_reason_or_applied_and_stepped(nodes, data,
                                                                             mode):
    node = nodes[mode]
    name = data.draw(st.sampled_from(sorted(set(SPECS) - SKIPPED)), label="parameter")
    value = data.draw(values_of(SPECS[name]), label="value")
    old = node.get_parameter(name).value
    reset(node)
    result = watched(node.set_parameters, [Parameter(name, value=value)])[0]
    if not result.successful:
        reason = result.reason
        assert reason, name
        rclpy_refusal = reason.startswith(("Wrong parameter type", "Trying to set a "
                                                                   "read-only parameter"))
        assert rclpy_refusal or name in reason, reason
        assert "\n" not in reason, reason
        assert node.get_parameter(name).value == old  # the old value is kept
    else:
        assert node.get_parameter(name).value == value
        assert node.failure is None, node.failure
    step_and_check(node)
    if result.successful and old != value:  # back, so that examples stay independent
        restored = watched(node.set_parameters, [Parameter(name, value=old)])[0]
        assert restored.successful, restored.reason
