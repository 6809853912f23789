"""Fast checks of the MuJoCo peer of bench/ (skipped without mujoco: ``pip install
'.[bench]'``)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import mujoco_peer as mp  # noqa: E402

pytestmark = pytest.mark.skipif(not mp.MUJOCO_AVAILABLE, reason="mujoco not installed")

#: Relative tolerance of the comparisons with closed forms.
REL = 1e-9


@pytest.mark.parametrize("layout", mp.LAYOUTS)
def test_rigid_inertia_is_exact(layout):
    import mujoco
    model = mp.build_model(layout=layout)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mass = np.empty((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    assert mass[0, 0] == pytest.approx(mp.ArmParams().total_inertia, rel=REL)
    assert model.nv == mp.DEFAULT_SEGMENTS + 1


def test_tip_sensor_is_lateral_offset_in_hub_frame():
    import mujoco
    model = mp.build_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    data.qpos[:] = np.r_[0.7, rng.normal(0.0, 0.05, mp.DEFAULT_SEGMENTS)]
    mujoco.mj_forward(model, data)
    h = mp.ArmParams().length / mp.DEFAULT_SEGMENTS
    expected = h * np.sin(np.cumsum(data.qpos[1:])).sum()
    assert data.sensordata[mp._Sensors.of(model).tip] == pytest.approx(expected, rel=REL)


def test_hinge_coefficients():
    model = mp.build_model()
    p = mp.ArmParams()
    k = p.flexural_rigidity * mp.DEFAULT_SEGMENTS / p.length
    assert np.allclose(model.jnt_stiffness[1:], k)
    assert np.allclose(model.dof_damping[1:], p.eta / p.youngs_modulus * k)
    assert model.jnt_stiffness[0] == 0.0 and model.dof_damping[0] == 0.0


def test_euler_limit_is_the_highest_mode():
    model = mp.build_model()
    omega_max = mp.chain_frequencies(model)[-1]
    predicted = mp.explicit_step_limit(omega_max, mp.ArmParams().damping_time)
    assert mp.is_bounded(model, 0.98 * predicted)
    assert not mp.is_bounded(model, 1.02 * predicted)
    assert mp.linear_growth(model, 0.98 * predicted) <= 1.0 + mp.SPECTRAL_TOL
    assert mp.linear_growth(model, 1.02 * predicted) > 1.0 + mp.SPECTRAL_TOL


def test_pulse_momentum():
    pulse = mp.TorquePulse()
    model = mp.build_model()
    resp = mp.pulse_response(model, mp.aligned_step(1.0e-4), 2.5, pulse)
    # angular momentum (I_H + I_b) theta_dot is shared with the link; after the pulse
    # the hub rate oscillates about the rigid rate by much less than a part in 1e3
    after = resp.theta_dot[resp.index(pulse.duration):]
    assert after.mean() == pytest.approx(pulse.rigid_rate(mp.ArmParams()), rel=1e-4)
    assert resp.tip[resp.index(pulse.duration)] < 0.0          # the link lags the hub


def test_aligned_step_divides_the_pulse():
    for dt in (1.0e-4, 1.6253e-4, 3.0e-3):
        step = mp.aligned_step(dt)
        assert step <= dt
        assert math.isclose(mp.PULSE_DURATION / step, round(mp.PULSE_DURATION / step))


def test_unknown_parameter_is_rejected():
    with pytest.raises(TypeError):
        mp.build_mjcf(youngs=1.0)
