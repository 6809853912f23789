"""Tests of the ROS-free simulator core and its loop runner (``viscobeam_ros/rig/``).

No rclpy, no ROS context: the core is driven through its public API (commands, reset,
pause, step, settings) and :class:`LoopRunner` is given a publish function that records.
Ticks are compared with the offline ``simulate`` (the same kernels), and the loop thread is
judged by counts and sequences only, never by wall-clock times.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.rig.core import INACTIVE_TEXT, RigSettings, SimulatorCore, check_model
from viscobeam_ros.rig.loop import LoopRunner
from viscobeam_ros.sim.signals import VoltageTable
from viscobeam_ros.sim.simulator import simulate

#: The model of these tests: small, so that a tick is cheap.
SEGMENTS = 4
#: The defaults of the node's parameters (docs/simulator.md), paused and at rest.
DEFAULTS = dict(rate_hz=1000, integrator="auto", substeps=1, initial_angle=0.0,
                start_paused=True, real_time_factor=1.0, command_timeout=1.0,
                voltage_limit=24.0, disturbance_limit=20.0, publish_every=1, lockstep=False,
                lockstep_period=1, lockstep_timeout=0.0)
#: The offline simulate() steps with the same compiled kernel as the core; the states agree
#: to rounding (1e-12 relative, 1e-15 absolute: states are O(1e-3..1), float64).
RTOL, ATOL = 1e-12, 1e-15
#: Wall-clock bound of a wait for the loop thread, s (a watchdog, not a measurement).
TIMEOUT = 30.0


class Recorder:
    """Events of the core and the loop, recorded as ``(name, args)``."""

    def __init__(self) -> None:
        self.seen: list[tuple[str, tuple]] = []

    def __getattr__(self, name: str):
        return lambda *args: self.seen.append((name, args))

    def names(self) -> list[str]:
        return [name for name, _ in self.seen]


def model() -> ArmParameters:
    return ArmParameters().with_values({"beam.segments": SEGMENTS})


def make_core(events=None, **settings) -> SimulatorCore:
    return SimulatorCore(model(), RigSettings(**{**DEFAULTS, **settings}),
                         events if events is not None else Recorder())


def make_runner(core: SimulatorCore, publish=None, events=None) -> tuple[LoopRunner, list]:
    sent: list = []
    runner = LoopRunner(core, publish or sent.append, lambda: (1, 1),
                        events if events is not None else Recorder())
    return runner, sent


def until(predicate) -> bool:
    """Poll ``predicate`` until it holds (``False`` after :data:`TIMEOUT`)."""
    end = time.monotonic() + TIMEOUT
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.001)
    return False


def offline(signal, steps: int) -> np.ndarray:
    return simulate(ArmSystem(model()), signal, steps * 1e-3, 1e-3).states


def test_steps_are_the_offline_simulation_and_each_is_published_in_order():
    core = make_core()
    runner, sent = make_runner(core)
    core.command(2.0)
    core.disturbance(-0.1)
    steps = 25
    for _ in range(steps):
        assert runner.step().success
    ref = offline(lambda t: np.array([2.0, -0.1]), steps)
    np.testing.assert_allclose(core.state, ref[-1], rtol=RTOL, atol=ATOL)
    assert [p.tick for p in sent] == list(range(1, steps + 1))
    assert core.ticks == steps and core.applied == (2.0, -0.1)
    np.testing.assert_array_equal(sent[-1].x, core.state)


def test_commands_non_finite_refused_huge_clipped_counted():
    events = Recorder()
    core = make_core(events, voltage_limit=4.0, disturbance_limit=0.5)
    for bad in (math.nan, math.inf, -math.inf):
        core.command(bad)
        core.disturbance(bad)
    assert core.latched_input == (0.0, 0.0) and core.stats.rejected == 6
    core.command(1e300)
    core.disturbance(-1e300)
    assert core.latched_input == (4.0, -0.5) and core.stats.clipped == 2
    assert events.names().count("command_rejected") == 6
    assert ("command_clipped", ("voltage", 1e300, 4.0, "V", 1)) in events.seen


def test_current_mode_clips_to_the_current_limit():
    core = SimulatorCore(model().with_values({"actuator.mode": "current"}),
                         RigSettings(**DEFAULTS), Recorder())
    limit = core.model.actuator.current_limit
    core.command(10 * limit)
    assert core.latched_input[0] == limit


def test_the_watchdog_drops_the_command_after_the_timeout_and_says_when_it_resumes():
    events = Recorder()
    core = make_core(events, command_timeout=0.01)
    runner, _ = make_runner(core)
    core.command(5.0)
    for _ in range(30):
        assert runner.step().success
    ref = offline(VoltageTable(np.array([0.0, 0.01]), np.array([5.0, 0.0])), 30)
    np.testing.assert_allclose(core.state, ref[-1], rtol=RTOL, atol=ATOL)
    assert core.latched_input[0] == 0.0
    assert events.names().count("watchdog_tripped") == 1
    core.command(1.0)
    assert events.names()[-1] == "commands_resumed"


def test_step_pause_and_resume_refusals_name_the_reason():
    core = make_core(start_paused=False)
    runner, sent = make_runner(core)
    answer = runner.step()
    assert not answer.success and "not paused" in answer.message
    assert core.pause(True).success and runner.step().success
    core.set_active(False)
    assert runner.step() == (False, INACTIVE_TEXT)
    assert core.pause(False) == (False, INACTIVE_TEXT) and core.paused
    core.set_active(True)
    assert core.pause(False).message == "running at t = 0.001000 s"
    assert len(sent) == 1


def test_a_failed_tick_stops_integration_and_reset_recovers():
    events = Recorder()
    core = make_core()
    broken = []

    def publish(publication):
        if not broken:
            broken.append(publication.tick)
            raise RuntimeError("injected publication fault")

    runner, _ = make_runner(core, publish, events)
    assert not runner.step().success
    assert core.failure.startswith("tick failed at t = 0.001000 s: RuntimeError")
    assert events.names() == ["tick_failed"]
    answer = runner.step()
    assert not answer.success and "call ~/reset" in answer.message
    reset = core.reset()
    assert reset.success and reset.message.endswith("(integration resumed)")
    assert core.failure is None and runner.step().success and core.ticks == 2


def test_a_non_finite_state_stops_integration_and_reset_recovers():
    events = Recorder()
    core = make_core(events, integrator="midpoint")
    runner, _ = make_runner(core)
    assert runner.step().success
    core.simulator.x[0] = math.nan  # the next step cannot produce a finite state
    assert not runner.step().success and core.ticks == 1
    assert events.names() == ["building", "integration_stopped"]
    assert "t = 0.001000 s" in core.failure
    answer = runner.step()
    assert not answer.success and "call ~/reset" in answer.message
    assert core.reset().success and np.all(np.isfinite(core.state))
    assert runner.step().success and core.ticks == 2


def test_the_loop_ticks_in_sequence_and_stops():
    core = make_core(start_paused=False, real_time_factor=0.0)
    runner, sent = make_runner(core)
    runner.start()
    try:
        assert until(lambda: core.ticks > 200)
    finally:
        runner.stop()
    assert not runner.alive
    ticks = [p.tick for p in list(sent)]
    assert ticks == list(range(1, len(ticks) + 1)) and core.ticks == ticks[-1]
    assert core.stats.snapshot().overruns == 0  # unpaced: no deadline to miss


def test_a_failure_of_the_loop_itself_is_fatal_and_refuses_reset():
    events = Recorder()
    core = make_core(start_paused=False, real_time_factor=0.0)
    runner, _ = make_runner(core, events=events)

    def broken(start, busy):
        raise ValueError("injected bookkeeping fault")

    core.stats.record = broken
    runner.start()
    assert runner.join(TIMEOUT)
    assert core.fatal_error == "loop thread failed: ValueError: injected bookkeeping fault"
    assert events.names() == ["loop_failed"]
    answer = core.reset()
    assert not answer.success and "restart the node" in answer.message
    runner.stop()


def test_lockstep_waits_at_every_command_instant_for_its_command():
    """Every 10th tick is a command instant; the publish function answers each with a
    command at once (a controller in the loop): the gate counts one wait per instant and
    no miss."""
    core = make_core(start_paused=False, real_time_factor=0.0, lockstep=True,
                     lockstep_period=10)
    instants = []

    def publish(publication):
        sample = publication.sample
        if sample is not None and sample.tick % 10 == 0:
            instants.append(sample.tick)
            core.command(0.5)

    runner, _ = make_runner(core, publish)
    runner.send(core.publication(core.simulator.x, np.zeros(2), 0))  # tick 0: an instant
    runner.start()
    try:
        assert until(lambda: core.ticks >= 100)
    finally:
        runner.stop()
    status = core.status(time.monotonic_ns())
    assert instants[:11] == list(range(0, 110, 10))
    assert status.lockstep.missed == 0 and status.lockstep.waits >= 10
    assert status.applied[0] == 0.5 and core.stall() is None


def test_prepare_and_swap_rebuild_the_model_at_the_current_state():
    core = make_core()
    runner, _ = make_runner(core)
    core.command(3.0)
    for _ in range(10):
        runner.step()
    x, old = core.state, core.simulator
    changed = core.model.with_values({"beam.viscosity": 2.0e7})
    settings = RigSettings(**{**DEFAULTS, "voltage_limit": 2.0})
    prepared = core.prepare(changed, settings, model_changed=True, rebuild=True)
    assert prepared.simulator is not None and prepared.actuator is not None
    also = []
    core.swap(prepared, lambda: also.append(core.state_lock.locked()))
    assert core.simulator is not old and also == [True]
    np.testing.assert_array_equal(core.state, x)
    assert core.simulator.system.params.beam.viscosity == 2.0e7
    core.command(3.0)
    assert core.latched_input[0] == 2.0  # the new limit


def test_check_model_refuses_what_the_core_cannot_build():
    settings = RigSettings(**{**DEFAULTS, "integrator": "leapfrog"})
    check_model(model(), settings, rebuild=False)  # the step is only made for a rebuild
    with pytest.raises(ValueError, match="integrator must be one of"):
        check_model(model(), settings, rebuild=True)
    with pytest.raises(ValueError, match="beam.segments"):
        check_model(ArmParameters().with_values({"beam.segments": 0}), settings, False)


def test_the_status_numbers_are_read_in_one_go():
    core = make_core()
    runner, _ = make_runner(core)
    core.command(math.nan)
    core.command(1.5)
    for _ in range(7):
        runner.step()
    status = core.status(time.monotonic_ns())
    assert status.ticks == 7 and status.paused and status.failure is None
    assert status.applied == (1.5, 0.0) and status.counters.rejected == 1
    assert status.theta == core.state[core.layout.theta] and status.lockstep is None


def test_lockstep_counts_a_missed_command_and_the_held_one_acts():
    """No answer at the command instants: each wait ends at ``lockstep_timeout`` as a miss
    (reported), and the loop goes on with the held command."""
    events = Recorder()
    core = make_core(start_paused=False, real_time_factor=0.0, lockstep=True,
                     lockstep_period=10, lockstep_timeout=0.01)
    core.command(0.25)
    runner, _ = make_runner(core, events=events)
    runner.start()
    try:
        assert until(lambda: core.ticks >= 25)
    finally:
        runner.stop()
    status = core.status(time.monotonic_ns())
    assert status.lockstep.missed >= 2 and status.applied[0] == 0.25
    assert ("lockstep_missed", (0.01, 1)) in events.seen
