"""The sensor models (:mod:`viscobeam_ros.sim.sensors`): quantisation, noise statistics, seeds,
delay, filter, encoder rate, and the per-tick and vectorised entry points agreeing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from viscobeam_ros.model.parameters import ArmParameters, ParameterError, SensorParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.sensors import MEASURED_COLUMNS, SensorModel
from viscobeam_ros.sim.signals import VoltageSquare
from viscobeam_ros.sim.simulator import simulate

DT = 1e-3
#: Samples of the noise statistics (the issue's 20,000).
NOISE_SAMPLES = 20_000
#: Everything on at once (the lab-arm kind of values, larger noise to see it).
PROFILE = dict(encoder_counts=4096, velocity="encoder", angle_noise=1e-4, velocity_noise=0.02,
               tip_noise=3e-5, current_noise=0.01, tip_bias=1e-4, tip_lowpass_hz=50.0,
               delay_ticks=3, seed=7)


def _model(**values) -> SensorModel:
    return SensorModel(SensorParameters(**values), DT)


def _truth(n: int = 400) -> dict[str, np.ndarray]:
    """A smooth, non-trivial true run (a chirp-like motion)."""
    t = np.arange(n) * DT
    return {"theta": 0.8 * np.sin(3.0 * t) + 0.1 * t, "omega": 2.4 * np.cos(3.0 * t) + 0.1,
            "tip": 0.01 * np.sin(40.0 * t) * np.exp(-t), "current": 1.5 * np.cos(7.0 * t)}


def _per_tick(model: SensorModel, truth: dict) -> list:
    state = model.new_state()
    out = []
    for k in range(truth["theta"].size):
        values = (truth[c][k] for c in ("theta", "omega", "tip", "current"))
        sample = model.measure(state, *values)
        if sample is not None:
            out.append(sample)
    return out


def test_models_off_are_the_true_values():
    model = _model()
    assert model.ideal and model.delay == 0
    truth = _truth()
    measured = model.measure_run(truth["theta"], truth["omega"], truth["tip"], truth["current"])
    for name, column in zip(MEASURED_COLUMNS, ("theta", "omega", "tip", "current")):
        np.testing.assert_array_equal(measured[name], truth[column])


def test_per_tick_and_vectorised_give_the_same_numbers():
    model = _model(**PROFILE)
    truth = _truth()
    run = model.measure_run(truth["theta"], truth["omega"], truth["tip"], truth["current"])
    samples = _per_tick(model, truth)
    assert len(samples) == truth["theta"].size - PROFILE["delay_ticks"]
    ticks = np.array([s.tick for s in samples])
    for name, k in zip(MEASURED_COLUMNS, range(1, 5)):
        # bit for bit: the same float operations in the same order
        np.testing.assert_array_equal(np.array([s[k] for s in samples]), run[name][ticks])


def test_every_published_angle_is_a_whole_number_of_counts():
    counts = 4096
    model = _model(encoder_counts=counts, angle_noise=1e-3, seed=3)
    truth = _truth(2000)
    angles = np.array([s.theta for s in _per_tick(model, truth)])
    n = angles / (2 * math.pi / counts)
    # whole counts, up to the rounding of count * (2 pi / counts) (a few ulp of n)
    np.testing.assert_allclose(n, np.rint(n), rtol=0, atol=1e-9)
    assert np.max(np.abs(angles - truth["theta"])) < math.pi / counts + 6e-3  # q/2 + 6 sigma


@pytest.mark.parametrize("channel, key, unit_value", [
    ("theta", "angle_noise", 2e-3), ("omega", "velocity_noise", 0.05),
    ("tip", "tip_noise", 3e-5), ("current", "current_noise", 0.02)])
def test_noise_statistics(channel, key, unit_value):
    model = _model(**{key: unit_value}, seed=11)
    zeros = np.zeros(NOISE_SAMPLES)
    truth = {c: zeros for c in ("theta", "omega", "tip", "current")}
    run = model.measure_run(truth["theta"], truth["omega"], truth["tip"], truth["current"])
    errors = run[MEASURED_COLUMNS[("theta", "omega", "tip", "current").index(channel)]]
    std = errors.std(ddof=1)
    assert abs(std / unit_value - 1.0) < 0.05, std
    assert abs(errors.mean()) < 3.0 * unit_value / math.sqrt(NOISE_SAMPLES), errors.mean()
    # the other channels stay exact: each noise only where it is set
    for other in MEASURED_COLUMNS:
        if other != MEASURED_COLUMNS[("theta", "omega", "tip", "current").index(channel)]:
            assert np.all(run[other] == 0.0)


def test_same_seed_same_samples_other_seed_not():
    truth = _truth()
    args = (truth["theta"], truth["omega"], truth["tip"], truth["current"])
    a = _model(**PROFILE).measure_run(*args)
    b = _model(**PROFILE).measure_run(*args)
    c = _model(**{**PROFILE, "seed": 8}).measure_run(*args)
    for name in MEASURED_COLUMNS:
        np.testing.assert_array_equal(a[name], b[name])
        assert not np.array_equal(a[name], c[name])
    # per tick too, from two fresh states
    assert _per_tick(_model(**PROFILE), truth) == _per_tick(_model(**PROFILE), truth)


@pytest.mark.parametrize("delay", [0, 1, 5])
def test_a_delay_of_k_ticks_is_exactly_k(delay):
    model = _model(delay_ticks=delay)
    state = model.new_state()
    published = []
    for k in range(20):
        sample = model.measure(state, float(k), 0.0, 0.0, 0.0)
        published.append(sample)
    assert published[:delay] == [None] * delay
    for k in range(delay, 20):
        # published at tick k: the sample taken at k - delay, stamped so
        assert published[k].tick == k - delay and published[k].theta == float(k - delay)


def test_tip_filter_step_response_is_the_first_order_closed_form():
    f = 50.0
    model = _model(tip_lowpass_hz=f, tip_bias=2e-4)
    n = 60
    step = np.ones(n)
    step[0] = 0.0
    run = model.measure_run(np.zeros(n), np.zeros(n), step, np.zeros(n))
    t = np.arange(n - 1) * DT
    # a held unit step through 1 / (1 + s / (2 pi f)), sampled: 1 - exp(-2 pi f t)
    expected = 1.0 - np.exp(-2.0 * math.pi * f * (t + DT))
    np.testing.assert_allclose(run["measured_tip"][1:] - 2e-4, expected, rtol=0, atol=1e-14)
    assert run["measured_tip"][0] == 2e-4


def test_encoder_rate_is_the_backward_difference_of_the_quantised_angle():
    counts = 2000
    model = _model(encoder_counts=counts, velocity="encoder")
    truth = _truth()
    run = model.measure_run(truth["theta"], truth["omega"], truth["tip"], truth["current"])
    angle = run["measured_theta"]
    np.testing.assert_array_equal(run["measured_omega"][1:], np.diff(angle) / DT)
    assert run["measured_omega"][0] == 0.0
    # a rate resolution of one count per tick
    q = 2 * math.pi / counts
    np.testing.assert_allclose(run["measured_omega"] * DT / q,
                               np.rint(run["measured_omega"] * DT / q), atol=1e-6)


def test_simulate_adds_the_measured_columns():
    params = ArmParameters().with_values({f"sensors.{k}": v for k, v in PROFILE.items()})
    system = ArmSystem(params, drive="motor")
    result = simulate(system, VoltageSquare(5.0, 0.05), 0.2, DT)
    columns = result.columns()
    model = SensorModel(params.sensors, DT)
    expected = model.measure_run(columns["theta"], columns["omega"], columns["tip_deflection"],
                                 columns["current"])
    for name in MEASURED_COLUMNS:
        np.testing.assert_array_equal(columns[name], expected[name])
    # the model's own columns are untouched by the sensors
    ideal = simulate(ArmSystem(ArmParameters(), drive="motor"), VoltageSquare(5.0, 0.05), 0.2,
                     DT)
    np.testing.assert_array_equal(result.data, ideal.data)


@pytest.mark.parametrize("key, value, needle", [
    ("sensors.encoder_counts", 2, "sensors.encoder_counts"),
    ("sensors.velocity", "tacho", "one of ideal, encoder"),
    ("sensors.tip_noise", -1e-3, "sensors.tip_noise"),
    ("sensors.delay_ticks", 5000, "<= 1000"),
    ("sensors.seed", -1, "sensors.seed"),
])
def test_bad_sensor_values_are_refused_naming_the_key(key, value, needle):
    with pytest.raises(ParameterError, match=needle):
        ArmParameters().with_values({key: value})
