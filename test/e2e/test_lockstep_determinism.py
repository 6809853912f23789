"""Lock-step determinism end to end: simulator + ``lqg_controller`` as separate processes
reproduce ``viscobeam control --controller lqg --config config/soft_arm.yaml --target 1``
sample for sample over 3 s while two CPU-burning processes keep both cores busy; and again
with the lab arm's sensors and amplifier and a noise seed on both sides; and the
``mpc_controller`` on the lab arm over 1.5 s (its OSQP solves on a fixed iteration budget, no time
limit in lock-step: the same commands however loaded the cores are).

The ROS run (:func:`lockstep_runs.lockstep_run`) is recorded by stamp; the offline run is the
CLI as a process, read from its CSV (``repr`` floats: exact).  docs/simulator.md, "Lock-step".
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import reserved_domain
from lockstep_runs import REPO, SOFT_ARM, lockstep_run, offline_run

from viscobeam_ros.io.config import load_config

LAB_ARM = REPO / "config" / "lab_arm.yaml"
#: The manoeuvre: 1 rad reference from t = 0, 3 s.
TARGET, DURATION = 1.0, 3.0
#: The MPC's run, s.
MPC_DURATION = 1.5
#: The issue's bound, rad (and m for the tip): both sides run the same float operations on
#: the same samples and commands, so anything but a timing fault gives exactly 0.
AGREEMENT = 1e-9
#: A seed of the lab-arm run (not the default 0, so that the seed is seen to be passed).
SEED = 1234
#: Processes that keep the cores busy during the runs (the machine has two).
BURNERS = 2


@pytest.fixture(scope="module")
def burners():
    """Two ``while True: pass`` processes for the module's runs; killed afterwards."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
             for _ in range(BURNERS)]
    try:
        yield procs
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("kind, profile, duration", [
    ("lqg", "ideal", DURATION), ("lqg", "lab_arm", DURATION),
    # the MPC's run through its saturated transient and the settling (0.9 s), kept short:
    # the suite's time budget
    ("mpc", "lab_arm", MPC_DURATION)])
def test_lockstep_reproduces_the_offline_run_under_load(burners, tmp_path, kind, profile,
                                                        duration):
    delay = 0
    if profile == "ideal":
        ros_model = ["-p", f"config_file:={SOFT_ARM}"]
        cli_model = ["--config", str(SOFT_ARM)]
    else:
        delay = load_config(LAB_ARM).sensors.delay_ticks
        ros_model = ["-p", f"config_file:={LAB_ARM}", "-p", f"sensors.seed:={SEED}"]
        cli_model = ["--config", str(LAB_ARM), "--set", f"sensors.seed={SEED}"]
    with reserved_domain() as domain:
        ros = lockstep_run(kind, domain, tmp_path, duration, ros_model, TARGET,
                           sensor_delay=delay)
    assert all(proc.poll() is None for proc in burners), "the CPU burners stopped"
    offline = offline_run(kind, tmp_path, duration, cli_model, TARGET)
    assert offline["t"].size == ros["t"].size
    # joint_states carries the measured hub angle (stamped when taken), beam/deflection the
    # true deflection: compare each with its offline column
    d_theta = np.max(np.abs(ros["theta"] - offline["measured_theta"]))
    # (the true profile of the first `delay` ticks, before the first command instant, may
    # have gone out before the recorder was matched: the arm is at rest then)
    d_tip = np.max(np.abs(ros["tip"][delay:] - offline["tip_deflection"][delay:]))
    assert np.all(offline["tip_deflection"][:delay] == 0.0)
    print(f"{kind} {profile}: max |theta_ros - theta_offline| = {d_theta:.3g} rad, max |tip| "
          f"difference {d_tip:.3g} m, wall {ros['wall']:.1f} s under {BURNERS} burners")
    assert d_theta <= AGREEMENT and d_tip <= AGREEMENT
    np.testing.assert_allclose(ros["theta_dot"], offline["measured_omega"], rtol=0,
                               atol=AGREEMENT)
    if profile == "ideal":
        np.testing.assert_array_equal(offline["measured_theta"], offline["theta"])
    else:  # the sensors were on: the measured angle is the encoder's, not the true one
        assert np.max(np.abs(offline["measured_theta"] - offline["theta"])) > 1e-4
    assert ros["exit"] == {kind: 0, "simulator": 0}
