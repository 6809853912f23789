"""The environments' compiled sensor stage: the ``sensors.*`` models of sim/sensors.py for
many arms per call, with the observation's range and the delay line (docs/gym.md).

:func:`sense` does per arm, per control tick, what
:meth:`~viscobeam_ros.sim.sensors.SensorModel.take` and ``measure`` do, in the same order
of operations (tested against them), so that the environments' step is two compiled calls:
the arm's step (sim/kernels.py) and this.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Columns of the per-arm sensor constants :func:`sense` reads.
C_ANGLE_NOISE, C_RATE_NOISE, C_TIP_NOISE, C_CURRENT_NOISE = 0, 1, 2, 3
C_QUANTUM, C_ENCODER_RATE, C_TICK, C_POLE, C_BIAS = 4, 5, 6, 7, 8
N_CONSTANTS = 9
#: Columns of the per-arm sensor memory: the previous quantised angle and the filtered
#: tip deflection (``nan``: none yet, the first tick of an episode).
M_ANGLE, M_TIP = 0, 1
N_MEMORY = 2
#: Measured channels (angle, rate, tip, current), the first columns of an observation.
N_CHANNELS = 4
#: Entries of the reward's settings :func:`sense` reads (``Task.reward_settings``): the
#: weights of the tracking error (1/rad^2), tip deflection (1/m^2) and voltage (1/V^2), the
#: termination penalty and the angle limit (rad).
W_TRACKING, W_VIBRATION, W_EFFORT, W_PENALTY, W_LIMIT = 0, 1, 2, 3, 4


@njit(cache=True)
def sense(consts, memory, ring, ticks, x, where, noise, low, high, reference, raw, obs,
          voltage, settings, reward, terminated):
    """One tick of every arm's sensors, and its reward (``Task.reward``).

    Parameters
    ----------
    consts : ndarray, shape (B, N_CONSTANTS)
        Noise standard deviations (rad, rad/s, m, A), encoder quantum (rad, 0: ideal),
        encoder rate (1) or ideal rate (0), tick (s), tip filter pole, tip bias (m).
    memory : ndarray, shape (B, N_MEMORY)
        Sensor memory (updated).
    ring : ndarray, shape (B, D + 1, N_CHANNELS)
        Samples taken (the delay line of ``D`` ticks, updated).
    ticks : ndarray of int64, shape (B,)
        Ticks measured in the episode so far (updated).
    x : ndarray, shape (B, nx)
        The arms' true states.
    where : ndarray of int64, shape (N_CHANNELS,)
        Positions of the hub angle, hub rate, tip deflection and current in a state.
    noise : ndarray, shape (B, N_CHANNELS)
        Standard normal draws of this tick (zeros without noise).
    low, high : ndarray, shape (N_CHANNELS + 1,)
        The observation's range (the measured channels saturate there).
    reference : ndarray, shape (B,)
        Hub-angle references, rad (the observation's last column).
    raw : ndarray, shape (B, N_CHANNELS)
        Out: the published samples before saturation.
    obs : ndarray, shape (B, N_CHANNELS + 1)
        Out: the observations.
    voltage : ndarray, shape (B,)
        The voltage that acted over the period, V.
    settings : ndarray, shape (5,)
        The reward's weights, penalty and the angle limit (``W_*``).
    reward : ndarray, shape (B,)
        Out: the rewards.
    terminated : ndarray of bool, shape (B,)
        Out: whether the true hub angle is beyond the angle limit.
    """
    depth = ring.shape[1]
    for b in range(x.shape[0]):
        c = consts[b]
        angle = x[b, where[0]] + c[C_ANGLE_NOISE] * noise[b, 0]
        q = c[C_QUANTUM]
        if q != 0.0:
            angle = np.rint(angle / q) * q
        if c[C_ENCODER_RATE] != 0.0:
            previous = memory[b, M_ANGLE]
            rate = 0.0 if np.isnan(previous) else (angle - previous) / c[C_TICK]
            memory[b, M_ANGLE] = angle
        else:
            rate = x[b, where[1]]
        rate = rate + c[C_RATE_NOISE] * noise[b, 1]
        tip = x[b, where[2]]
        pole = c[C_POLE]
        filtered = memory[b, M_TIP]
        if pole != 0.0 and not np.isnan(filtered):
            filtered = (1.0 - pole) * tip + pole * filtered
        else:
            filtered = tip
        memory[b, M_TIP] = filtered
        strain = filtered + c[C_BIAS] + c[C_TIP_NOISE] * noise[b, 2]
        amps = (x[b, where[3]] if where[3] >= 0 else 0.0) + c[C_CURRENT_NOISE] * noise[b, 3]
        tick = ticks[b]
        slot = tick % depth
        ring[b, slot, 0], ring[b, slot, 1] = angle, rate
        ring[b, slot, 2], ring[b, slot, 3] = strain, amps
        # the sample taken depth - 1 ticks ago; before that, the episode's first one
        published = (tick - depth + 1) % depth if tick >= depth - 1 else 0
        ticks[b] = tick + 1
        for k in range(N_CHANNELS):
            value = ring[b, published, k]
            raw[b, k] = value
            obs[b, k] = min(max(value, low[k]), high[k])
        obs[b, N_CHANNELS] = reference[b]
        theta = x[b, where[0]]
        error, v = theta - reference[b], voltage[b]
        ended = abs(theta) > settings[W_LIMIT]
        terminated[b] = ended
        reward[b] = -(settings[W_TRACKING] * error * error
                      + settings[W_VIBRATION] * tip * tip
                      + settings[W_EFFORT] * v * v) - (settings[W_PENALTY] if ended else 0.0)
