"""End-to-end test of the installed ``viscobeam-exciter`` console script as a process, with
the simulator as another (lock-step, unpaced): it exits 0 at the end of its duration, and a
second exciter on the same simulator exits 1, with one line saying why, past its angle limit
(docs/identification.md).  Bad parameters: test/ros/test_exciter_node.py (in-process)."""

import os
import subprocess
import sys
from pathlib import Path

from lockstep_runs import START_TIMEOUT, env, start, stop

#: Wall-time guard of a run, s (a failure, not a measurement).
RUN_GUARD = 120.0
SIM_ARGS = ["viscobeam_ros.ros.simulator_node", "--ros-args", "-p", "beam.segments:=4",
            "-p", "lockstep:=true", "-p", "lockstep_period:=1", "-p", "publish_clock:=true",
            "-p", "real_time_factor:=0.0", "-p", "command_timeout:=0.0",
            "-p", "marker_rate_hz:=0.0"]


def exciter_command() -> list[str]:
    """The installed exciter (the environment's console script, else its module)."""
    exe = Path(sys.executable).parent / "viscobeam-exciter"
    if exe.is_file() and os.access(exe, os.X_OK):
        return [str(exe)]
    return [sys.executable, "-m", "viscobeam_ros.ros.exciter_node"]


def _excite(environment: dict, err_path: Path, *params: str) -> tuple[int, str]:
    """One exciter process; its exit status and stderr."""
    with err_path.open("w") as err:
        exciter = subprocess.Popen(
            [*exciter_command(), "--ros-args", "-p", "lockstep:=true",
             "-p", "use_sim_time:=true", *[a for p in params for a in ("-p", p)]],
            env=environment, stdout=subprocess.DEVNULL, stderr=err)
        try:
            status = exciter.wait(timeout=START_TIMEOUT + RUN_GUARD)
        except subprocess.TimeoutExpired:
            stop(exciter)
            raise AssertionError("the exciter did not exit") from None
    return status, err_path.read_text()


def test_exciter_exits_0_at_its_end_and_1_past_its_angle_limit(ros_domain, tmp_path):
    environment = env(ros_domain)
    sim = start(SIM_ARGS, environment, tmp_path / "simulator.log")
    try:
        status, err = _excite(environment, tmp_path / "prbs.err", "signal:=prbs",
                              "amplitude:=2.0", "bit_period:=0.005", "duration:=0.3",
                              "rest:=0.1")
        assert status == 0, err
        # one sample per tick over the duration and the rest, then 0 V
        assert "0.3 s of excitation and 0.1 s of rest done after 400 samples: 0 V" in err
        assert "Traceback" not in err
        # the simulator waits (lock-step) at the next tick: a second exciter starts there
        status, err = _excite(environment, tmp_path / "square.err", "signal:=square",
                              "amplitude:=8.0", "voltage_limit:=8.0", "f_start:=0.5",
                              "duration:=30.0", "angle_limit:=0.02")
        assert status == 1, err
        lines = [line for line in err.splitlines() if line.startswith("exciter: error:")]
        assert len(lines) == 1 and "angle_limit 0.02 rad" in lines[0], err
        assert "0 V" in lines[0]
        assert "Traceback" not in err
    finally:
        assert stop(sim) is not None, "the simulator did not stop"
