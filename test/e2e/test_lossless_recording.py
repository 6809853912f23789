"""End-to-end: the recording of the demo's composition loses nothing through a stalled recorder.

The processes ``viscobeam demo`` starts (:func:`~viscobeam_ros.ros.launcher.demo_processes`:
recorder, simulator, LQG controller; the composition of ``control.launch.py record:=true``)
run in the ``ros_domain`` fixture's domain.  Once the recorder writes every topic, the test
stops it with SIGSTOP for :data:`STALL` s, the way a loaded machine starves a process: the
simulator publishes on, the recorder's transport drops what does not fit, and only a
publisher history longer than the stall plus Fast DDS's 3 s heartbeat period lets the
reliable protocol repair it (docs/recording.md, "Lost messages and lossless recording").
Measured with the simulator's default depth of 100 instead: a 0.5 s stall lost 245
``joint_states``, a 2 s one 1912; with the composition's 5000, none.

The checks are by stamp and count: every ``joint_states`` stamp of the bag's span is there,
the recorder counted nothing lost, and the bag's receive times show the stall (so the test
cannot pass because the stall missed the recording).
"""

import signal
import time

import numpy as np
from rosbags.highlevel import AnyReader

from viscobeam_ros.io.rosbag2.recovery import recorded_losses
from viscobeam_ros.io.config import load_config, model_params_yaml
from viscobeam_ros.io.runs import read_run
from viscobeam_ros.ros.composition import LOSSLESS_DEPTH, SIMULATOR_RATE_HZ
from viscobeam_ros.ros.launcher import GraphWatcher, demo_processes, launch_environment

#: How long the recorder is stopped, s: 1000 ticks of each recorded topic at real time, ten
#: times the default publisher depth, and (with the 3 s heartbeat) within LOSSLESS_DEPTH.
STALL = 1.0
#: Ticks recorded after the stall before the processes stop: more than the publishers'
#: history, so whatever of the stall could still be repaired has been.
AFTER = LOSSLESS_DEPTH + 1000
#: Longest wait for the graph, then for the recorder's count, in rounds of 0.1 s of spinning.
ROUNDS = 1200
NS = 1_000_000_000


def _spin_until(watcher: GraphWatcher, children, done) -> None:
    for _ in range(ROUNDS):
        assert all(c.alive() for c in children), [c.tail() for c in children]
        if done():
            return
        watcher.spin(0.1)
    raise AssertionError(f"not reached in {ROUNDS} rounds: {watcher.missing()}, "
                         f"recorded {watcher.recorded}")


def test_a_stalled_recorder_loses_nothing_of_the_simulator(tmp_path, ros_domain):
    params = tmp_path / "params.yaml"
    params.write_text(model_params_yaml(load_config(None)), encoding="utf-8")
    bag = tmp_path / "bag"
    children = demo_processes(params, bag, tmp_path, 1.0)
    recorder = next(c for c in children if c.name == "recorder")
    watcher = None
    try:
        for child in children:
            child.start(launch_environment(ros_domain), tmp_path)
        watcher = GraphWatcher(ros_domain)
        _spin_until(watcher, children, lambda: not watcher.missing())
        recorder.process.send_signal(signal.SIGSTOP)
        try:
            time.sleep(STALL)  # the simulator publishes on, unrecorded
        finally:
            recorder.process.send_signal(signal.SIGCONT)
        before = watcher.recorded.get("/joint_states", 0)
        _spin_until(watcher, children,
                    lambda: watcher.recorded.get("/joint_states", 0) > before + AFTER)
    finally:
        for child in children:
            child.stop()
        if watcher is not None:
            watcher.close()
    assert [c.status for c in children] == [0, 0, 0], [c.tail() for c in children]

    run = read_run(bag)
    assert recorded_losses(bag) == ""
    assert run.gaps == 0, run.notes
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/joint_states"]
        rows = [(t, reader.deserialize(raw, c.msgtype).header.stamp)
                for c, t, raw in reader.messages(connections=conns)]
    received = np.array([t for t, _ in rows], dtype=np.int64)
    stamps = np.array([s.sec * NS + s.nanosec for _, s in rows], dtype=np.int64)
    tick = NS // SIMULATOR_RATE_HZ
    assert np.all(np.diff(np.sort(stamps)) == tick)  # every tick of the span, once
    assert stamps.size > AFTER
    # the stall is in the recording: a gap in the receive times of about STALL seconds.
    # SIGSTOP and SIGCONT reach the recorder asynchronously to its receive stamps, so the gap
    # can be shorter than the test's sleep (999.46 ms against 1 s seen in CI): 90 % of it
    assert np.diff(received).max() >= 0.9 * STALL * NS
