"""The native vector environment of ``viscobeam/FlexibleArm-v0`` (docs/gym.md, "Vector
environment"): every sub-environment steps in one call of the batched kernel
(``kernels.run_batch``) and is measured in one call of the sensor stage.

Autoreset: Gymnasium 1.x's ``NEXT_STEP`` mode (its default): the step after an episode
ended resets that sub-environment and returns its first observation, reward 0 and neither
flag.  Sub-environment ``i`` of ``reset(seed=s)`` draws its episodes from ``s + i``, as the
single environment seeded ``s + i`` does (the same numbers, tested).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .core import DEFAULT_CONFIG, ArmBatch, Randomization, draw_episode, model_parameters
from .env import RENDER_FPS, RENDER_MODES, action_space, check_actions, task_of
from .frames import draw_arm

#: Most sub-environments of one vector environment.
MAX_ENVS = 1 << 16


class FlexibleArmVectorEnv(VectorEnv):
    """``num_envs`` independent arms of the task (see
    :class:`~viscobeam_ros.gym.env.FlexibleArmEnv` for the parameters), each with its own
    randomised parameters per episode."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, config_file: str | None = DEFAULT_CONFIG,
                 overrides: Sequence[str] | Mapping[str, Any] = (),
                 randomize: Mapping[str, str] | None = None,
                 render_mode: str | None = None, **settings: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or \
                not 1 <= num_envs <= MAX_ENVS:
            raise ValueError(f"num_envs must be an integer from 1 to {MAX_ENVS}, got "
                             f"{num_envs!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got "
                             f"{render_mode!r}")
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.task = task_of(settings)
        params = model_parameters(config_file, overrides)
        self.randomization = Randomization(randomize, params)
        self.batch = ArmBatch(params, self.task, self.randomization, self.num_envs)
        self.single_action_space = action_space()
        self.single_observation_space = spaces.Box(self.batch.low, self.batch.high,
                                                   dtype=np.float64)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs: list[np.random.Generator] = [np.random.default_rng()
                                                 for _ in range(self.num_envs)]
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._started = False

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-environment; ``seed``: an int (``s + i`` for sub-environment
        ``i``) or one seed per sub-environment; ``options`` as the single environment's
        (applied to all), plus ``"reset_mask"`` (reset only those)."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds: list = [int(seed) + i for i in range(self.num_envs)]
        elif seed is None:
            seeds = [None] * self.num_envs
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset needs one seed or {self.num_envs}, got {len(seeds)}")
        if seed is not None:
            self._np_random_seed = seeds[0]
        chosen = np.ones(self.num_envs, dtype=bool) if mask is None else \
            np.asarray(mask, dtype=bool)
        if chosen.shape != (self.num_envs,):
            raise ValueError(f"reset_mask must have shape ({self.num_envs},), got "
                             f"{chosen.shape}")
        for i in np.flatnonzero(chosen):
            if seeds[i] is not None or not self._started:
                self._rngs[i] = np.random.default_rng(seeds[i])
            self._start(i, options)
        self._autoreset[chosen] = False
        self._started = True
        return self.batch.obs.copy(), {}

    def _start(self, i: int, options: Mapping[str, Any] | None) -> None:
        episode = draw_episode(self._rngs[i], self.task, self.randomization, options)
        self.batch.start(i, episode)
        self._steps[i] = 0

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """One control period of every sub-environment (NEXT_STEP autoreset)."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        values = check_actions(actions, (self.num_envs, 1))
        b = self.batch
        b.act(values[:, 0] * self.task.voltage_limit)
        b.step_all()
        self._steps += 1
        reward, terminated = b.reward.copy(), b.terminated.copy()
        truncated = self._steps >= self.task.horizon
        if self._autoreset.any():
            again = np.flatnonzero(self._autoreset)
            for i in again:
                self._start(i, None)
            reward[again] = 0.0
            terminated[again] = False
            truncated[again] = False
        self._autoreset = terminated | truncated
        info = {"theta": b.x[:, b.where[0]].copy(), "tip_deflection": b.x[:, b.where[2]].copy(),
                "voltage": b.voltage.copy()}
        return b.obs.copy(), reward, terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """A frame of every sub-environment's link (``rgb_array``)."""
        if self.render_mode is None:
            return None
        b = self.batch
        return tuple(draw_arm(arm.system, b.x[i], float(b.reference[i]))
                     for i, arm in enumerate(b.arms))

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release."""
