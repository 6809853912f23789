"""Unit tests of the identification core (viscobeam_ros/identify/): recovery of known
parameters from synthetic runs of the lab arm, the covariance against closed forms, the
warnings, and the refusals of data and keys.  docs/identification.md.
"""

import math

import numpy as np
import pytest
from scipy import stats

from viscobeam_ros.identify import fit as fitmod
from viscobeam_ros.identify.data import DataError, FitData, fit_data
from viscobeam_ros.identify.fit import (CONFIDENCE, FitError, _statistics, identify,
                                        noise_levels)
from viscobeam_ros.identify.keys import FitKey
from viscobeam_ros.io.config import find_config, load_config
from viscobeam_ros.io.tables import RunTable
from viscobeam_ros.model.parameters import ParameterError
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import VoltageTable
from viscobeam_ros.sim.simulator import simulate

DT = 1e-3
#: Simulated seconds of the synthetic runs: above the lab arm's 1.69 s minimum (5 periods of
#: its 2.96 Hz first mode), short enough for a fit of five keys in a few seconds.
DURATION = 2.5
#: Bit period of the PRBS, s, and its amplitude, V.
BIT = 0.05
AMPLITUDE = 3.0
KEYS = ["beam.youngs_modulus", "beam.viscosity", "hub.inertia", "motor.torque_constant",
        "motor.resistance"]
#: The synthetic rig: each of KEYS changed 10-25 % from config/lab_arm.yaml.
RIG = {"beam.youngs_modulus": 8.4e10, "beam.viscosity": 3.2e7, "hub.inertia": 0.0200,
       "motor.torque_constant": 0.056, "motor.resistance": 1.05}
IDEAL_SENSORS = {"sensors.encoder_counts": 0, "sensors.velocity": "ideal",
                 "sensors.tip_noise": 0.0, "sensors.current_noise": 0.0,
                 "sensors.tip_lowpass_hz": 0.0}


def prbs(seed: int, duration: float = DURATION) -> VoltageTable:
    """A PRBS of AMPLITUDE V and BIT s from ``seed``."""
    bits = np.random.default_rng(seed).choice([-1.0, 1.0], size=int(duration / BIT) + 1)
    return VoltageTable(np.arange(bits.size) * BIT, AMPLITUDE * bits)


def synthetic(params, signal, duration: float = DURATION) -> FitData:
    """The sensors' samples of a run of ``params`` as a simulate CSV holds them."""
    result = simulate(ArmSystem(params), signal, duration, DT)
    names = ("theta", "omega", "tip", "current")
    channels = {c: result.measured[f"measured_{c}"] for c in names}
    return FitData(DT, result.column("voltage"), True, channels, "synthetic")


@pytest.fixture(scope="module")
def lab():
    return load_config(find_config("lab_arm.yaml"))


@pytest.fixture(scope="module")
def noiseless(lab):
    base = lab.with_values(IDEAL_SENSORS)
    return base, identify(base, synthetic(base.with_values(RIG), prbs(1)), KEYS)


@pytest.fixture(scope="module")
def noisy(lab):
    rig = lab.with_values(dict(RIG, **{"sensors.seed": 7}))
    return identify(lab, synthetic(rig, prbs(2)), KEYS, validation=synthetic(
        rig.with_values({"sensors.seed": 8}), prbs(3)))


def test_a_noiseless_run_gives_back_the_rig(noiseless):
    _, result = noiseless
    for estimate in result.estimates[:len(KEYS)]:
        # noiseless data: the minimum is the truth; least_squares stops at xtol 1e-10 in
        # log coordinates and the simulation rounds at 1e-13, so 1e-6 is far above both
        assert estimate.fitted == pytest.approx(RIG[estimate.name], rel=1e-6), estimate
    assert all(fit > 99.99 for fit in result.fit.values()), result.fit
    assert result.warnings == []


def test_a_noisy_run_is_covered_by_its_intervals(noisy):
    result = noisy
    for estimate in result.estimates[:len(KEYS)]:
        truth = RIG[estimate.name]
        assert estimate.low <= truth <= estimate.high, estimate
        assert estimate.fitted != truth          # the noise moved it: the check has teeth
        assert estimate.low < estimate.fitted < estimate.high
    # the noise levels are the sensors' (a count / sqrt(12), 0.02 mm, 10 mA): the reduced
    # chi-square is near 1 (0.7..1.5: the encoder's rounding is not white)
    assert 0.7 < result.scale < 1.5, result.scale
    assert result.validation["theta"] > 95.0 and result.validation["tip"] > 85.0
    assert set(result.validation) == set(result.fit)


def test_the_start_angle_and_the_biases_are_estimated(lab):
    rig = lab.with_values(dict(IDEAL_SENSORS, **RIG))
    data = synthetic(rig, prbs(1))
    shifted = {"theta": 0.3, "tip": 1e-3, "current": -0.05}
    moved = FitData(data.dt, data.command, True,
                    {c: v + shifted.get(c, 0.0) for c, v in data.channels.items()}, "moved")
    start = rig.with_values({"hub.inertia": 0.0174})
    result = identify(start, moved, ["hub.inertia"], estimate_bias=True)
    offsets = {e.name: e.fitted for e in result.estimates if e.name.startswith("offset.")}
    assert set(offsets) == {"offset.theta", "offset.tip", "offset.current"}
    for channel, value in shifted.items():
        # noiseless and the model exact at the minimum: the offsets are linear and come
        # out to the fit's tolerance (xtol 1e-10); 1e-8 of the shift is far above it
        assert offsets[f"offset.{channel}"] == pytest.approx(value, rel=1e-8)
    assert result.estimates[0].fitted == pytest.approx(RIG["hub.inertia"], rel=1e-6)
    # the fitted config carries the strain-gauge zero
    assert result.params.sensors.tip_bias == pytest.approx(1e-3, rel=1e-8)


class LinearToy:
    """``y = a + b t`` with white noise of std ``sigma``: the problem interface of
    :func:`_statistics`, whose covariance has the closed form ``s^2 (X^T W X)^-1``."""

    def __init__(self, n=200, sigma=0.1, seed=0):
        self.t = np.linspace(0.0, 1.0, n)
        self.x = np.column_stack([np.ones(n), self.t])
        self.sigma = sigma
        self.y = 1.0 + 2.0 * self.t + sigma * np.random.default_rng(seed).standard_normal(n)
        self.keys = [FitKey("a", 0.0, False, 1.0, -10.0, 10.0),
                     FitKey("b", 0.0, False, 1.0, -10.0, 10.0)]
        self.offsets = []

    def residuals(self, z):
        return (self.x @ z - self.y) / self.sigma

    def jacobian(self, z):
        return self.x / self.sigma

    def initial_offsets(self, x):
        return np.zeros(0)


def test_the_covariance_of_a_linear_toy_is_the_closed_form(monkeypatch):
    toy = LinearToy()
    monkeypatch.setattr(fitmod, "parameter_specs",
                        lambda: {"a": type("S", (), {"unit": ""}),
                                 "b": type("S", (), {"unit": ""})})
    z, *_ = np.linalg.lstsq(toy.x, toy.y, rcond=None)
    estimates, correlation, scale, notes = _statistics(toy, z)
    dof = toy.y.size - 2
    s2 = float(np.sum((toy.x @ z - toy.y) ** 2)) / dof
    covariance = s2 * np.linalg.inv(toy.x.T @ toy.x)
    se = np.sqrt(np.diag(covariance))
    q = stats.t.ppf(0.5 + CONFIDENCE / 2, dof)
    for k, estimate in enumerate(estimates):
        # the same numbers by an SVD instead of an inverse: agreement to 1e-10 relative
        # (the condition number of X is ~4, float64 rounds at 1e-16)
        assert estimate.stderr == pytest.approx(se[k], rel=1e-10)
        assert estimate.low == pytest.approx(z[k] - q * se[k], rel=1e-10)
        assert estimate.high == pytest.approx(z[k] + q * se[k], rel=1e-10)
    assert correlation[0, 1] == pytest.approx(covariance[0, 1] / (se[0] * se[1]), rel=1e-10)
    assert scale == pytest.approx(s2 / toy.sigma ** 2, rel=1e-12)
    assert notes == []


def test_the_offsets_alone_have_the_standard_error_of_a_mean(lab):
    """Only the offsets (a linear problem): each is a weighted mean of its channel's
    residual, so its standard error is ``sqrt(s2) sigma / sqrt(N)``."""
    rig = lab.with_values(dict(RIG, **{"sensors.seed": 4}))
    data = synthetic(rig, prbs(5))
    result = identify(rig, data, [], estimate_bias=True)
    n = data.samples
    for estimate in result.estimates:
        channel = estimate.name.split(".")[1]
        expected = math.sqrt(result.scale) * result.sigma[channel] / math.sqrt(n)
        # closed form of the mean; 1e-9 relative: the same sums in another order
        assert estimate.stderr == pytest.approx(expected, rel=1e-9), estimate
        # the biases are zero on this rig: within 4 standard errors (p = 6e-5 each)
        if channel != "theta":
            assert abs(estimate.fitted) < 4 * estimate.stderr


def test_keys_the_data_cannot_separate_are_warned_about(lab):
    """Without a rotor inertia, ``K_m`` and ``N`` act only as their product ``N K_m``
    (torque, back-emf): two keys for one combination."""
    base = lab.with_values(dict(IDEAL_SENSORS, **{"motor.rotor_inertia": 0.0}))
    data = synthetic(base.with_values(RIG), prbs(1))
    result = identify(base, data, ["motor.torque_constant", "motor.gear_ratio"])
    text = " ".join(result.warnings)
    assert "motor.torque_constant and motor.gear_ratio are correlated" in text or \
        "singular" in text, result.warnings
    assert "excitation that would help" in text and "armature current" in text


def test_a_key_without_effect_reaches_its_bound(lab):
    """A viscous friction of 1e-9 N m s/rad against the lab arm's noise: unseen."""
    base = lab.with_values({"friction.viscous": 1e-9})
    data = synthetic(lab.with_values({"sensors.seed": 9}), prbs(1))
    result = identify(base, data, ["friction.viscous"])
    assert any("friction.viscous" in w and "reaches a bound" in w and "reversals" in w
               for w in result.warnings), result.warnings


def test_a_fit_that_does_not_converge_is_a_fit_error(lab):
    base = lab.with_values(IDEAL_SENSORS)
    with pytest.raises(FitError, match="did not converge in 2 evaluations"):
        identify(base, synthetic(base.with_values(RIG), prbs(1)), KEYS, max_evaluations=2)


@pytest.mark.parametrize("key, message", [
    ("beam.youngs_modulu", "did you mean beam.youngs_modulus"),
    ("model.stencil", "not a real-valued key"),
    ("beam.segments", "not a real-valued key"),
    ("actuator.delay_ticks", "--estimate-delay"),
    ("sensors.tip_noise", "noise level"),
    ("friction.viscous", "positive start"),
])
def test_keys_that_cannot_be_fitted_are_refused(lab, key, message):
    data = FitData(DT, np.zeros(3000), True, {"theta": np.zeros(3000)}, "run")
    with pytest.raises(ParameterError, match=message):
        identify(lab, data, [key])


def test_a_run_too_short_for_the_slowest_dynamics_is_refused(lab):
    data = synthetic(lab, prbs(1), 1.0)
    with pytest.raises(DataError, match=r"too short .* first flexible mode at 2.96 Hz"):
        identify(lab, data, ["hub.inertia"])


def table(**columns):
    n = len(columns["t"])
    names = ("theta", "omega", "tip_deflection", "voltage", "current")
    full = {name: np.full(n, np.nan) for name in names}
    full.update({k: np.asarray(v, dtype=float) for k, v in columns.items()})
    return RunTable(full, "run.mcap", "mcap")


T = np.arange(100) * DT


@pytest.mark.parametrize("columns, message", [
    (dict(t=T, theta=np.zeros(100)), "no voltage command"),
    (dict(t=T, voltage=np.ones(100)), "no measured channel"),
    (dict(t=T[[0, 2, 1] + list(range(3, 100))], voltage=np.ones(100), theta=np.zeros(100)),
     "stamps out of order at sample 2"),
    (dict(t=np.r_[T[:50], T[50:] + 0.01], voltage=np.ones(100), theta=np.zeros(100)),
     "10 samples missing"),
    (dict(t=T, voltage=np.r_[np.ones(50), np.nan, np.ones(49)], theta=np.zeros(100)),
     "voltage command is missing at t = 0.05 s"),
    (dict(t=T, voltage=np.ones(100), theta=np.r_[np.zeros(99), np.nan]),
     "measured theta is missing"),
    (dict(t=T[:5], voltage=np.ones(5), theta=np.zeros(5)), "at least 10"),
])
def test_runs_that_cannot_be_fitted_are_refused_by_name(columns, message):
    with pytest.raises(DataError, match=message):
        fit_data(table(**columns))


def test_a_bag_before_its_first_command_is_at_zero_volts():
    data = fit_data(table(t=T, voltage=np.r_[np.nan, np.nan, np.ones(98)],
                          theta=np.zeros(100)))
    assert data.command[:2].tolist() == [0.0, 0.0] and data.command[2] == 1.0
    assert not data.applied and data.dt == pytest.approx(DT, rel=1e-12)


def test_noise_levels_are_the_sensors(lab):
    data = FitData(DT, np.zeros(10), True, {c: np.arange(10.0) for c in
                                            ("theta", "omega", "tip", "current")}, "run")
    sigma = noise_levels(lab, data)
    count = 2 * math.pi / 4096
    # the uniform rounding error of a count: q / sqrt(12); the rate is the difference of
    # two such angles over one tick; the strain gauge and the current sensor as configured
    assert sigma["theta"] == pytest.approx(count / math.sqrt(12), rel=1e-12)
    assert sigma["omega"] == pytest.approx(count / math.sqrt(6) / DT, rel=1e-12)
    assert sigma["tip"] == 2e-5 and sigma["current"] == 0.01


def test_a_set_the_simulator_re_sent_is_dropped_and_a_changed_one_is_refused():
    theta = np.arange(100) * 1e-3
    t = np.r_[T[:5], T[4], T[5:]][:100]
    again = np.r_[theta[:5], theta[4], theta[5:]][:100]
    data = fit_data(table(t=t, voltage=np.ones(100), theta=again))
    assert data.samples == 99 and np.array_equal(data.channels["theta"], theta[:99])
    # the copies' current, placed by receive time, may differ (the first copy may hold the
    # previous tick's): still the same set, dropped, the first copy kept
    current = np.r_[theta[:5], theta[5], theta[5:]][:100]
    data = fit_data(table(t=t, voltage=np.ones(100), theta=again, current=current))
    assert data.samples == 99
    assert np.array_equal(data.channels["current"], np.delete(current, 5))
    changed = again.copy()
    changed[5] += 1e-3
    with pytest.raises(DataError, match="stamps out of order at sample 5"):
        fit_data(table(t=t, voltage=np.ones(100), theta=changed))


#: Ticks between the bursts in which the recorder of lockstep_bag takes its unstamped topics.
BURST = 40


def lockstep_bag(path, n: int, lag, lost: int = 0) -> None:
    """A lock-step bag of ``n`` ticks: per tick ``joint_states``, ``motor/current`` (value
    k) and the command answering it (k mod 7), the unstamped topics received ``lag(k)``
    ticks after their set (a recorder that takes them late, in bursts); the first ``lost``
    commands not recorded (-1: the first answered twice)."""
    from recordings import float_cdr, joint_cdr
    from viscobeam_ros.io.rosbag2.writer import BagWriter, qos
    from viscobeam_ros.io.topics import RECORDED_TYPES
    tick = 1_000_000
    with BagWriter(path) as bag:
        ids = {name: bag.add_topic(f"/{name}", RECORDED_TYPES[name], [qos()])
               for name in ("joint_states", "motor/current", "motor/voltage")}
        for k in range(n):
            recv = 5 * 10 ** 9 + k * tick
            bag.write(ids["joint_states"], recv, joint_cdr(k, k * tick))
            late = recv + lag(k) * tick + 1000 * (k % BURST)  # a burst, in order
            bag.write(ids["motor/current"], late, float_cdr(float(k)))
            for _ in range(2 if k == 0 and lost < 0 else 1):
                if lost <= k < n - 1:  # the last set is not answered yet
                    bag.write(ids["motor/voltage"], late + 1000, float_cdr(float(k % 7)))


def test_a_lockstep_bag_is_placed_by_order_whatever_its_receive_times(tmp_path):
    """The unstamped current and the commands taken late, in bursts every 40 ticks (in
    order within a topic, as a DDS reader delivers them): by receive time most rows would
    hold another tick's; by order, every one is its own.
    With two commands lost at the start, order alone does not say where they belong, and
    receive times that agree this little place nothing."""
    from viscobeam_ros.io.runs import read_run
    n = 300
    lag = lambda k: BURST - k % BURST  # noqa: E731 - taken at the next multiple of BURST
    lockstep_bag(tmp_path / "bag", n, lag)
    data = fit_data(read_run(tmp_path / "bag"))
    assert data.period == 1
    assert np.array_equal(data.channels["current"], np.arange(float(n)))
    assert np.array_equal(data.command[:-1], np.arange(n - 1) % 7.0)
    assert data.command[-1] == data.command[-2]  # not answered yet: held
    by_receive_time = read_run(tmp_path / "bag")["current"]
    assert np.mean(by_receive_time != np.arange(n)) > 0.5
    lockstep_bag(tmp_path / "short", n, lag, lost=2)
    assert fit_data(read_run(tmp_path / "short")).period is None


def test_a_first_set_answered_twice_is_placed_once(tmp_path):
    """The simulator re-sent its first set and the exciter answered both copies: one
    command more than the sets.  Receive times that agree place them (the repeat left
    out), rather than failing."""
    from viscobeam_ros.io.runs import read_run
    n = 300
    lockstep_bag(tmp_path / "bag", n, lambda k: 0, lost=-1)
    data = fit_data(read_run(tmp_path / "bag"))
    assert data.period == 1
    assert np.array_equal(data.command[:-1], np.arange(n - 1) % 7.0)


@pytest.mark.parametrize("period, applied, shift", [(1, False, 2), (None, False, 1),
                                                    (None, True, 0)])
def test_commands_act_when_the_simulator_latched_them(lab, period, applied, shift):
    """Sensor delay d = 2: a lock-step command (by order) answers the set stamped t_j and
    acts from tick j + d; one placed by receive time is the answer to the set published a
    tick earlier, from j + d - 1; a simulate CSV's voltage is the acting one."""
    params = lab.with_values({"sensors.delay_ticks": 2})
    command = np.arange(1.0, 11.0)
    data = FitData(DT, command, applied, {"theta": np.zeros(10)}, "run", period)
    acting = fitmod.acting_commands(params, data)
    assert acting.tolist() == [0.0] * shift + command[:10 - shift].tolist()


def test_a_run_is_fitted_in_doubling_prefixes_ending_with_the_whole():
    assert fitmod.stages(20001, 2501) == [2501, 5002, 10004, 20001]
    assert fitmod.stages(2000, 2501) == [2000]
    assert fitmod.stages(5002, 2501) == [2501, 5002]


@pytest.mark.parametrize("lost", [0, 1, 2])
def test_commands_the_recorder_missed_at_the_start_are_found(lost):
    """The row after each set holds (mostly: here 1 row in 7 disturbed) the answer to that
    set; the recorded commands lack the first ``lost``."""
    from viscobeam_ros.identify.data import _commands_lost
    answers = np.repeat(np.random.default_rng(0).choice([-3.0, 3.0], 40), 25)
    placed = np.r_[np.nan, answers[:-1]]
    placed[::7] = 0.0
    assert _commands_lost(answers[lost:], placed, 1) == lost
