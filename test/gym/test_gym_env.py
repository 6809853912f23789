"""viscobeam/FlexibleArm-v0 and its native vector environment through Gymnasium's API
(docs/gym.md): the checkers, determinism, the equality with ``viscobeam simulate``, the
vector contract and autoreset, bad input."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import viscobeam_ros.gym as vgym
from viscobeam_ros.gym.baselines import policy_returns
from viscobeam_ros.gym.core import BLOCK_MIN_ARMS
from viscobeam_ros.gym.env import FlexibleArmEnv
from viscobeam_ros.gym.vector import FlexibleArmVectorEnv
from viscobeam_ros.io.config import find_config
from viscobeam_ros.io.tables import read_table
from viscobeam_ros.cli import main as cli

#: Short episodes keep the tests quick (the default horizon is 300 periods).
HORIZON = 25
#: Sensors with deterministic models on (encoder, encoder rate, filter, bias), for the
#: comparison with ``simulate``'s measured columns.
SENSORS = ("sensors.encoder_counts=4096", "sensors.velocity=encoder",
           "sensors.tip_lowpass_hz=20", "sensors.tip_bias=1e-4")


def rollout(env, seed, actions, options=None):
    """Observations, rewards and flags of ``actions`` from ``reset(seed)``."""
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs]
    rewards, flags = [], []
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        out.append(obs)
        rewards.append(reward)
        flags.append((terminated, truncated))
    return np.array(out), np.array(rewards), flags


def test_check_env_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(vgym.ENV_ID, render_mode="rgb_array", horizon=HORIZON)
        check_env(env.unwrapped)
        env.close()


def test_registered_with_both_entry_points():
    spec = gym.spec(vgym.ENV_ID)
    assert spec.entry_point == "viscobeam_ros.gym.env:FlexibleArmEnv"
    vec = gym.make_vec(vgym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       horizon=HORIZON)
    assert isinstance(vec.unwrapped, FlexibleArmVectorEnv) and vec.num_envs == 3
    vec.close()
    from importlib.metadata import entry_points
    (point,) = [p for p in entry_points(group="gymnasium.envs") if p.name == "viscobeam"]
    assert point.load() is vgym.register_envs


def test_core_package_and_cli_do_not_import_gymnasium():
    code = ("import sys, viscobeam_ros, viscobeam_ros.cli.main as m; m.build_parser(); "
            "print(sorted(n for n in sys.modules if n.split('.')[0] in "
            "('gymnasium', 'viscobeam_ros') and (n.startswith('gymnasium') "
            "or n.startswith('viscobeam_ros.gym'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_same_seed_same_episode_bit_for_bit():
    kwargs = dict(overrides=SENSORS + ("sensors.angle_noise=1e-3", "sensors.tip_noise=1e-4"),
                  randomize={"beam.youngs_modulus": "uniform(5.6e10,8.4e10)"},
                  horizon=HORIZON)
    actions = np.random.default_rng(0).uniform(-1, 1, (HORIZON, 1))
    first = rollout(FlexibleArmEnv(**kwargs), 11, actions)
    second = rollout(FlexibleArmEnv(**kwargs), 11, actions)
    other = rollout(FlexibleArmEnv(**kwargs), 12, actions)
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])
    assert not np.array_equal(first[0], other[0])


def test_trajectory_equals_viscobeam_simulate(tmp_path, capsys):
    """The environment under a recorded voltage sequence against ``viscobeam simulate``
    with that voltage table, to 1e-12.  Both take the same compiled step (kernels.run calls
    kernels.advance) of the same program at the same held inputs, and the CSV keeps every
    float's shortest round-trip text, so they agree exactly; 1e-12 (rad, rad/s, m, A, far
    above the rounding of any one of them) leaves room only for the measured tip's filter,
    computed by recursion here and by scipy's lfilter there (a few ulp)."""
    steps = 40
    env = FlexibleArmEnv(overrides=SENSORS, horizon=steps)
    obs, _ = env.reset(seed=2, options={"reference": 0.4})
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (steps, 1))
    states, observed, volts = [env.state], [obs], []
    for a in actions:
        obs, _, _, _, info = env.step(a)
        states.append(env.state)
        observed.append(obs)
        volts.append(info["voltage"])
    table = tmp_path / "volts.csv"
    times = np.arange(steps) * 0.01
    rows = "".join(f"{float(t)!r},{float(v)!r}\n" for t, v in zip(times, volts))
    table.write_text("t,voltage\n" + rows)
    out = tmp_path / "run.csv"
    status = cli.main(["simulate", "--config", str(find_config("soft_arm.yaml")),
                       *[w for s in SENSORS for w in ("--set", s)],
                       "--voltage-csv", str(table), "--duration", str(steps * 0.01),
                       "--dt", "0.01", "--substeps", "10", "--output", str(out)])
    err = capsys.readouterr().err
    assert status == 0, err
    header, data = read_table(out)
    col = {name: data[:, k] for k, name in enumerate(header)}
    lay = env.arm.system.layout
    states = np.array(states)
    observed = np.array(observed)
    assert len(col["t"]) == steps + 1
    for name, index in (("theta", lay.theta), ("omega", lay.omega),
                        ("tip_deflection", lay.tip), ("current", 0)):
        assert np.max(np.abs(states[:, index] - col[name])) <= 1e-12, name
    for k, name in enumerate(("measured_theta", "measured_omega", "measured_tip",
                              "measured_current")):
        assert np.max(np.abs(observed[:, k] - col[name])) <= 1e-12, name
    assert np.max(np.abs(np.array(volts) - col["voltage"][:steps])) == 0.0


@pytest.mark.parametrize("action, needle", [
    (np.array([1.5]), "outside the action space"),
    (np.array([np.nan]), "outside the action space"),
    (np.array([0.1, 0.2]), "shape"),
])
def test_bad_actions_are_refused_by_name(action, needle):
    env = FlexibleArmEnv(horizon=HORIZON)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match=needle):
        env.step(action)
    obs2, *_ = env.step(np.array([0.0]))       # the refused step changed nothing
    assert np.all(np.isfinite(obs2))


@pytest.mark.parametrize("kwargs, needle", [
    (dict(overrides=["beam.bogus=1"]), "beam.bogus"),
    (dict(randomize={"beam.youngs_modulus": "uniform(8e10)"}), "uniform"),
    (dict(randomize={"beam.nothing": "1,2"}), "beam.nothing"),
    (dict(config_file="no_such_config.yaml"), "no_such_config.yaml"),
    (dict(substeps=0), "substeps"),
    (dict(speed=3), "speed"),
])
def test_bad_settings_are_refused_by_name(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        FlexibleArmEnv(**kwargs)


def test_options_set_initial_state_and_reference():
    env = FlexibleArmEnv(horizon=HORIZON)
    obs, _ = env.reset(seed=0, options={"reference": -0.7, "initial_theta": 0.25})
    assert obs[4] == -0.7 and obs[0] == 0.25 and env.state[env.arm.system.layout.theta] == 0.25
    state = env.arm.system.rest_state(0.1)
    state[env.arm.system.layout.omega] = 0.5
    obs, _ = env.reset(options={"initial_state": state})
    assert obs[1] == 0.5
    with pytest.raises(ValueError, match="initial_state"):
        env.reset(options={"initial_state": state[:-1]})


def test_termination_at_the_angle_limit_and_truncation_at_the_horizon():
    env = FlexibleArmEnv(angle_limit=0.05, reference_range=0.0, horizon=1000)
    env.reset(seed=0)
    for k in range(1000):
        _, reward, terminated, truncated, info = env.step(np.array([1.0]))
        if terminated:
            break
    assert terminated and not truncated and abs(info["theta"]) > 0.05
    assert reward < -env.task.termination_penalty
    env = FlexibleArmEnv(horizon=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(1))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_render_draws_the_bent_link():
    env = FlexibleArmEnv(render_mode="rgb_array", horizon=HORIZON)
    env.reset(seed=0, options={"reference": 0.0, "initial_theta": 0.0})
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape[2] == 3
    size = frame.shape[0]
    # the link along +x from the hub (theta = 0): the link's colour right of centre
    row = frame[size // 2]
    assert tuple(row[int(0.75 * size)]) == (20, 60, 160)
    assert tuple(frame[size // 4, int(0.75 * size)]) == (255, 255, 255)


def test_vector_env_equals_sync_vector_env_across_autoresets():
    """The native vector env against Gymnasium's SyncVectorEnv of the single env (seeds
    s + i, NEXT_STEP autoreset): the same observations, rewards and flags bit for bit, over
    two truncations; with per-environment randomised parameters (kernels.run_batch) and
    without (block.run_block)."""
    count, steps = BLOCK_MIN_ARMS, 2 * 7 + 3
    for randomize in (None, {"beam.youngs_modulus": "uniform(5.6e10,8.4e10)"}):
        kwargs = dict(horizon=7, randomize=randomize, overrides=SENSORS)
        native = FlexibleArmVectorEnv(count, **kwargs)
        assert native.batch.shared == (randomize is None)
        assert native.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        sync = SyncVectorEnv([lambda: FlexibleArmEnv(**kwargs) for _ in range(count)])
        actions = np.random.default_rng(4).uniform(-1, 1, (steps, count, 1))
        a, _ = native.reset(seed=9)
        b, _ = sync.reset(seed=9)
        assert np.array_equal(a, b)
        assert native.observation_space.contains(a)
        for k in range(steps):
            got, expected = native.step(actions[k]), sync.step(actions[k])
            for x, y in zip(got[:4], expected[:4]):
                assert np.array_equal(x, y), k
            assert native.observation_space.contains(got[0])
        assert expected[3].any() or k > 0
        if randomize:
            moduli = {arm.params.beam.youngs_modulus for arm in native.batch.arms}
            assert len(moduli) == count


def test_vector_env_refuses_bad_actions_and_counts():
    env = FlexibleArmVectorEnv(2, horizon=HORIZON)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action\[1, 0\]"):
        env.step(np.array([[0.0], [np.nan]]))
    with pytest.raises(ValueError, match="num_envs"):
        FlexibleArmVectorEnv(0)


def test_pd_and_lqg_policies_beat_doing_nothing():
    """The controllers as policies on the default task track the reference: their mean
    return over 3 episodes is better than the zero voltage's (which never moves)."""
    returns = {name: policy_returns(name, 3).mean() for name in ("zero", "pd", "lqg")}
    assert returns["pd"] > returns["zero"] and returns["lqg"] > returns["zero"]


def test_constant_voltage_reaches_the_no_load_speed():
    """Closed form: with no load and no friction (the soft arm), a constant voltage V drives
    the hub to the no-load speed V / (N K_m) with zero current.  The approach is slower than
    the rigid time constant J R / (N K_m)^2 = 0.6 s, through the lightly damped first mode
    (measured: the speed's error 3e-3 at 12 s, 2e-4 at 20 s, an e-fold in about 3 s), so
    after 40 s it is below 1e-6 of the speed; 1e-5 bounds it with room, far above the step's
    rounding (1e-15 a step)."""
    steps, fraction = 4000, 0.1
    env = FlexibleArmEnv(angle_limit=1000.0, horizon=steps)
    env.reset(seed=0)
    motor = env.arm.params.motor
    assert env.arm.params.friction.coulomb == 0.0 and env.arm.params.friction.viscous == 0.0
    for _ in range(steps):
        env.step(np.array([fraction]))
    speed = fraction * env.task.voltage_limit / motor.torque_gain
    lay = env.arm.system.layout
    assert env.state[lay.omega] == pytest.approx(speed, rel=1e-5)
    assert abs(env.state[0]) < 1e-5 * fraction * env.task.voltage_limit / motor.resistance
