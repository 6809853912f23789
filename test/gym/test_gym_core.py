"""The task, randomisation and compiled sensor stage of viscobeam_ros.gym without
Gymnasium's API (docs/gym.md)."""

import numpy as np
import pytest

from viscobeam_ros.gym import core
from viscobeam_ros.gym.kernels import N_CHANNELS, N_MEMORY, sense
from viscobeam_ros.model.parameters import SensorParameters
from viscobeam_ros.sim.sensors import SensorModel

#: Ticks of the sensor comparison (long enough for the filter, encoder and delay to act).
TICKS = 200
#: A sensor configuration with every model on.
ALL_ON = dict(encoder_counts=4096, velocity="encoder", angle_noise=2e-4, velocity_noise=1e-2,
              tip_noise=1e-4, current_noise=1e-2, tip_bias=3e-4, tip_lowpass_hz=20.0,
              delay_ticks=3, seed=7)


@pytest.fixture(scope="module")
def params():
    return core.model_parameters()


def test_task_refuses_bad_settings_by_name():
    for name, value in (("control_period", 0.0), ("substeps", 0), ("horizon", 2.5),
                        ("voltage_limit", float("nan")), ("effort_weight", -1.0)):
        with pytest.raises(ValueError, match=name):
            core.Task(**{name: value})
    with pytest.raises(ValueError, match="reference_range"):
        core.Task(reference_range=3.0, angle_limit=2.0)
    with pytest.raises(ValueError, match="unknown environment setting.*'bogus'"):
        core.with_task(core.Task(), {"bogus": 1})


def test_reward_is_the_documented_weighted_cost():
    task = core.Task(tracking_weight=2.0, vibration_weight=3.0, effort_weight=5.0,
                     termination_penalty=7.0)
    # -(2 * 0.1^2 + 3 * 0.01^2 + 5 * 2^2) - 7: exact in binary to well below 1e-15
    assert task.reward(0.1, 0.01, 2.0, True) == pytest.approx(-(0.02 + 3e-4 + 20.0) - 7.0,
                                                              rel=1e-15)


def test_sense_kernel_reward_is_the_task_reward():
    """The compiled reward against ``Task.reward`` (the documented formula) on random
    states, references and voltages, some beyond the angle limit: the same operations, so
    equal to the last bit but for the order of the sum's three terms (rel 1e-15)."""
    task = core.Task(tracking_weight=1.5, vibration_weight=70.0, effort_weight=2e-3,
                     termination_penalty=9.0, angle_limit=1.0)
    rng = np.random.default_rng(8)
    count = 64
    x = rng.normal(size=(count, 4)) * [1.0, 1.0, 0.02, 1.0]
    reference, voltage = rng.uniform(-1, 1, count), rng.uniform(-24, 24, count)
    reward, ended = np.zeros(count), np.zeros(count, dtype=bool)
    sense(np.zeros((count, 9)), np.full((count, N_MEMORY), np.nan),
          np.zeros((count, 1, N_CHANNELS)), np.zeros(count, dtype=np.int64), x,
          np.arange(4, dtype=np.int64), np.zeros((count, 4)), np.full(5, -1e9),
          np.full(5, 1e9), reference, np.zeros((count, 4)), np.zeros((count, 5)), voltage,
          task.reward_settings(), reward, ended)
    expected_end = np.abs(x[:, 0]) > 1.0
    assert np.array_equal(ended, expected_end) and 0 < expected_end.sum() < count
    expected = task.reward(x[:, 0] - reference, x[:, 2], voltage, expected_end)
    assert np.allclose(reward, expected, rtol=1e-15, atol=0.0)


def test_model_parameters_name_the_bad_key():
    with pytest.raises(ValueError, match="beam.bogus"):
        core.model_parameters(overrides=["beam.bogus=1"])
    assert core.model_parameters(overrides={"beam.viscosity": 0.0}).beam.viscosity == 0.0


def test_randomization_draws_in_the_spec_grammar(params):
    spec = {"beam.youngs_modulus": "uniform(5.6e10,8.4e10)", "beam.viscosity": "1e7,4e7"}
    rand = core.Randomization(spec, params)
    rng = np.random.default_rng(3)
    draws = [rand.draw(rng) for _ in range(400)]
    e = np.array([d["beam.youngs_modulus"] for d in draws])
    assert e.min() >= 5.6e10 and e.max() <= 8.4e10
    # the mean of 400 uniform draws: within 4 standard errors (1.4e10 / sqrt(12 * 400))
    assert abs(e.mean() - 7.0e10) < 4 * 2.8e10 / np.sqrt(12 * 400)
    assert {d["beam.viscosity"] for d in draws} == {1e7, 4e7}
    again = core.Randomization(spec, params).draw(np.random.default_rng(3))
    assert again == draws[0]


@pytest.mark.parametrize("spec, needle", [
    ({"beam.bogus": "1,2"}, "beam.bogus"),
    ({"beam.youngs_modulus": "uniform(2,1)"}, "uniform"),
    ({"beam.youngs_modulus": "-1,2"}, "beam.youngs_modulus"),
    ({"actuator.delay_ticks": "0,1"}, "actuator"),
])
def test_randomization_refuses_bad_specs_by_name(params, spec, needle):
    with pytest.raises(ValueError, match=needle):
        core.Randomization(spec, params)


def test_episode_options_are_checked(params):
    rng = np.random.default_rng(0)
    task, rand = core.Task(), core.Randomization(None, params)
    episode = core.draw_episode(rng, task, rand, {"reference": 0.3, "initial_theta": -0.2})
    assert (episode.reference, episode.theta0) == (0.3, -0.2)
    for options, needle in (({"reference": 5.0}, "reference"),
                            ({"reference": float("nan")}, "reference"),
                            ({"initial_state": [np.nan]}, "initial_state"),
                            ({"speed": 1}, "speed")):
        with pytest.raises(ValueError, match=needle):
            core.draw_episode(rng, task, rand, options)


def test_sense_kernel_equals_the_sensor_model():
    """The compiled sensor stage against sim/sensors.py's per-tick reference (measure),
    every model on: the same operations in the same order, so equal to 1e-15 of each
    channel's scale (rounding of the filter's two products)."""
    sensors = SensorModel(SensorParameters(**ALL_ON), 0.01)
    rng = np.random.default_rng(5)
    truth = np.cumsum(rng.normal(size=(TICKS, 4)) * [0.01, 0.1, 1e-3, 0.05], axis=0)
    state = sensors.new_state()
    published = [sensors.measure(state, *row) for row in truth]
    consts = np.array([[2e-4, 1e-2, 1e-4, 1e-2, sensors.quantum, 1.0, 0.01,
                        sensors.filter_pole, 3e-4]])
    memory = np.full((1, N_MEMORY), np.nan)
    ring = np.zeros((1, ALL_ON["delay_ticks"] + 1, N_CHANNELS))
    ticks = np.zeros(1, dtype=np.int64)
    noise_rng = np.random.Generator(np.random.PCG64(ALL_ON["seed"]))
    noise = noise_rng.standard_normal((TICKS, 4))
    where = np.array([0, 1, 2, 3], dtype=np.int64)
    low, high = np.full(5, -1e9), np.full(5, 1e9)
    raw, obs = np.zeros((1, 4)), np.zeros((1, 5))
    reward, ended = np.zeros(1), np.zeros(1, dtype=bool)
    settings = core.Task().reward_settings()
    for k, row in enumerate(truth):
        sense(consts, memory, ring, ticks, row[None, :], where, noise[k:k + 1], low, high,
              np.zeros(1), raw, obs, np.zeros(1), settings, reward, ended)
        sample = published[k]
        if sample is None:       # before the delay line fills: the first sample is held
            sample = published[ALL_ON["delay_ticks"]]
        expected = [sample.theta, sample.omega, sample.tip, sample.current]
        assert np.allclose(raw[0], expected, rtol=1e-15, atol=1e-15), k
