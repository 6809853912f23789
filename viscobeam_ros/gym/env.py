"""``viscobeam/FlexibleArm-v0``: the flexible arm as a Gymnasium environment (docs/gym.md).

The action (a normalised voltage) is held one control period, stepped by one call of the
compiled step (``kernels.advance``: all its substeps) and measured by one call of the
compiled sensor stage (gym/kernels.py).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import gymnasium
import numpy as np
from gymnasium import spaces

from ..sim import kernels
from .core import (DEFAULT_CONFIG, ArmBatch, Randomization, Task, draw_episode,
                   model_parameters, with_task)
from .frames import FRAME_SIZE, draw_arm

#: Modes of :meth:`FlexibleArmEnv.render`.
RENDER_MODES = ("rgb_array",)
#: Frames per second of a video of the default 10 ms period.
RENDER_FPS = 100


def task_of(settings: Mapping[str, Any]) -> Task:
    """The :class:`Task` of the environments' keyword settings (unknown names refused)."""
    return with_task(Task(), settings)


def action_space() -> spaces.Box:
    """The action: the voltage as a fraction of ``voltage_limit``, in [-1, 1]."""
    return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float64)


def check_actions(actions: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``actions`` as float64 of ``shape``, every entry finite and within [-1, 1].

    Raises
    ------
    ValueError
        Naming the first bad entry (NaN, out of the space) or the shape.
    """
    try:
        values = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be numbers (the voltage as a fraction of "
                         f"voltage_limit), got {actions!r}") from None
    if values.shape != shape:
        raise ValueError(f"action must have shape {shape} (the voltage as a fraction of "
                         f"voltage_limit), got shape {values.shape}")
    if values.size and np.abs(values).max() <= 1.0:       # (NaN fails the comparison)
        return values
    bad = ~((values >= -1.0) & (values <= 1.0))
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"action{list(index)} = {values[index]!r} is outside the action "
                         f"space [-1, 1] (the voltage as a fraction of voltage_limit)")
    return values


class FlexibleArmEnv(gymnasium.Env):
    """Hub-angle tracking on the viscoelastic flexible arm, see docs/gym.md.

    Parameters
    ----------
    config_file : str or None, optional
        Model config (path or shipped name; default the soft arm; ``None``: the package
        defaults).
    overrides : sequence of str or mapping, optional
        ``--set``-style ``KEY=VALUE`` overrides.
    randomize : mapping of str to str, optional
        Parameter key -> SPEC (sweep grammar), drawn per episode.
    render_mode : {"rgb_array", None}, optional
    **settings
        :class:`~viscobeam_ros.gym.core.Task` settings (``control_period``, ``substeps``,
        ``voltage_limit``, ``angle_limit``, ``horizon``, ``reference_range``, the reward's
        weights and ``termination_penalty``).

    Raises
    ------
    ValueError
        Naming the unknown key, bad value, bad SPEC or unknown setting.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(self, config_file: str | None = DEFAULT_CONFIG,
                 overrides: Sequence[str] | Mapping[str, Any] = (),
                 randomize: Mapping[str, str] | None = None,
                 render_mode: str | None = None, **settings: Any) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got "
                             f"{render_mode!r}")
        self.task = task_of(settings)
        self.render_mode = render_mode
        params = model_parameters(config_file, overrides)
        self.randomization = Randomization(randomize, params)
        self.batch = ArmBatch(params, self.task, self.randomization, 1)
        self.action_space = action_space()
        low, high = self.batch.low, self.batch.high
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        b = self.batch
        # row views of the batch's arrays (they stay valid: start() writes in place)
        self._views = (b.ints[0], b.floats[0], b.mem[0], b.counts[0], b.u[0, 0], b.buf[0])
        self._x, self._out = b.x[0], np.empty(b.nx)
        self._theta, self._tip = int(b.where[0]), int(b.where[2])
        self._steps = 0
        self._started = False
        #: Whether the actuator changes the command (a DAC or a delay; the supply clip is
        #: the action space's bound).
        self._actuated = bool(b.pending.shape[1] or params.actuator.voltage_resolution)

    @property
    def state(self) -> np.ndarray:
        """The arm's true state (a copy; layout: docs/gym.md)."""
        return self._x.copy()

    @property
    def arm(self):
        """The episode's :class:`~viscobeam_ros.gym.core.Arm` (model, simulator, sensors)."""
        return self.batch.arms[0]

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: ``seed`` seeds the randomisation, reference and sensor noise;
        ``options``: ``reference``, ``initial_theta``, ``initial_state`` (docs/gym.md)."""
        super().reset(seed=seed)
        episode = draw_episode(self.np_random, self.task, self.randomization, options)
        self.batch.start(0, episode)
        self._steps = 0
        self._started = True
        return self.batch.obs[0].copy(), self._info(0.0)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``action * voltage_limit`` volts for one control period."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = action[0] if isinstance(action, np.ndarray) and action.shape == (1,) else None
        if a is None or not -1.0 <= a <= 1.0:
            a = check_actions(action, (1,))[0]
        b, task = self.batch, self.task
        command = float(a) * task.voltage_limit
        if self._actuated:
            b.act(np.array([command]))
            voltage = float(b.voltage[0])
        else:
            voltage = command
            b.u[0, 0, 0] = voltage
            b.voltage[0] = voltage
        ints, floats, mem, counts, u, buf = self._views
        out = self._out
        status = kernels.advance(ints, floats, mem, counts, self._x, u, 0, out, buf, *b.flags)
        if status != kernels.OK:
            raise FloatingPointError("the arm's state became non-finite (the step is refused; "
                                     "call reset())")
        self._x[:] = out
        if b.rngs[0] is not None:
            b._draw_noise(0)
        b.sense()
        self._steps += 1
        terminated = bool(b.terminated[0])
        reward = float(b.reward[0])
        truncated = self._steps >= task.horizon
        return b.obs[0].copy(), reward, terminated, truncated, self._info(voltage)

    def _info(self, voltage: float) -> dict[str, Any]:
        x = self._x
        return {"theta": float(x[self._theta]), "tip_deflection": float(x[self._tip]),
                "voltage": voltage, "time": self._steps * self.task.control_period}

    def render(self) -> np.ndarray | None:
        """A frame of the bent link (``rgb_array``: uint8, FRAME_SIZE x FRAME_SIZE x 3)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode (make it with "
                                  "render_mode='rgb_array')")
            return None
        arm = self.arm
        return draw_arm(arm.system, self._x, float(self.batch.reference[0]))

    def close(self) -> None:
        """Nothing to release (no window, no process)."""


__all__ = ["FlexibleArmEnv", "FRAME_SIZE"]
