"""The Gymnasium environment's throughput (issue 27): ``viscobeam/FlexibleArm-v0`` against
Gymnasium's ``Pendulum-v1``, and its native vector environment against ``SyncVectorEnv``.

All in this process, interleaved, best of the repeats, as steps per CPU second of this
process (``time.process_time``: the machine is shared, and its load -- other engineers'
test runs -- changes wall-clock rates several-fold within minutes, while the stepping is
single-threaded, so its CPU time is its own cost); wall-clock rates beside.  Compare the
ratios, measured in the same run:

* *single env*: ``env.step`` of ``gym.make``'s environment (with Gymnasium's default
  wrappers, as for Pendulum-v1) at the default 10 ms period / 10 substeps, pre-drawn
  random actions, ``reset`` at episode ends; target >= 20,000 steps/s;
* *vector env*: environment steps per second of the native vector environment
  (``vectorization_mode="vector_entry_point"``) and of ``SyncVectorEnv`` over the single
  environment (``vectorization_mode="sync"``), 1 to 1,024 environments; target: native
  >= 10x sync at 64.

Docs: docs/benchmarks.md, docs/gym.md.
"""

from __future__ import annotations

import os
import time

import gymnasium as gym
import numpy as np

import common
import viscobeam_ros.gym as vgym

#: Targets of the issue.
SINGLE_TARGET = 20_000.0
VECTOR_RATIO_TARGET = 10.0
TARGET_ENVS = 64
#: Environment steps per timed repeat (full, quick) and repeats.
SINGLE_STEPS = (20_000, 2_000)
VECTOR_ENV_STEPS = (65_536, 4_096)
REPEATS = (3, 1)
#: Sub-environment counts of the curve (full, quick); SyncVectorEnv only up to SYNC_MAX.
COUNTS = ((1, 4, 16, 64, 256, 1024), (1, 64))
SYNC_MAX = (256, 64)


def _rates(steps: int, run) -> tuple[float, float]:
    """``(steps per CPU second, steps per wall second)`` of ``run()``."""
    cpu, wall = time.process_time(), time.perf_counter()
    run()
    return steps / (time.process_time() - cpu), steps / (time.perf_counter() - wall)


def _single_rate(env: gym.Env, steps: int, seed: int) -> tuple[float, float]:
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps,) + env.action_space.shape)
    actions = actions.astype(env.action_space.dtype)
    env.reset(seed=seed)
    step, reset = env.step, env.reset

    def loop() -> None:
        for a in actions:
            _, _, terminated, truncated, _ = step(a)
            if terminated or truncated:
                reset()
    return _rates(steps, loop)


def _vector_rate(env, env_steps: int, seed: int) -> tuple[float, float]:
    calls = max(4, env_steps // env.num_envs)
    actions = np.random.default_rng(seed).uniform(-1, 1, (calls, env.num_envs, 1))
    env.reset(seed=seed)
    env.step(actions[0])          # first call: any compile or allocation outside the timing

    def loop() -> None:
        for a in actions:
            env.step(a)
    return _rates(calls * env.num_envs, loop)


def _best(measure, repeats: int) -> tuple[float, float]:
    """The best CPU rate and the best wall rate of ``repeats`` calls of ``measure``."""
    results = [measure() for _ in range(repeats)]
    return max(r[0] for r in results), max(r[1] for r in results)


def run(quick: bool) -> str:
    """The Markdown section."""
    q = 1 if quick else 0
    repeats = REPEATS[q]
    load = os.getloadavg()
    pendulum = gym.make("Pendulum-v1")
    arm = gym.make(vgym.ENV_ID)
    single: dict[str, list[tuple[float, float]]] = {"Pendulum-v1": [], vgym.ENV_ID: [],
                                                    f"{vgym.ENV_ID} (unwrapped)": []}
    for k in range(repeats):
        single["Pendulum-v1"].append(_single_rate(pendulum, SINGLE_STEPS[q], k))
        single[vgym.ENV_ID].append(_single_rate(arm, SINGLE_STEPS[q], k))
        single[f"{vgym.ENV_ID} (unwrapped)"].append(_single_rate(arm.unwrapped,
                                                                 SINGLE_STEPS[q], k))
    rates = {name: max(v[0] for v in values) for name, values in single.items()}
    walls = {name: max(v[1] for v in values) for name, values in single.items()}
    curve = []
    for count in COUNTS[q]:
        native = gym.make_vec(vgym.ENV_ID, num_envs=count,
                              vectorization_mode="vector_entry_point")
        sync = gym.make_vec(vgym.ENV_ID, num_envs=count, vectorization_mode="sync") \
            if count <= SYNC_MAX[q] else None
        n = _best(lambda: _vector_rate(native, VECTOR_ENV_STEPS[q], 0), repeats)
        s = _best(lambda: _vector_rate(sync, VECTOR_ENV_STEPS[q], 0), repeats) \
            if sync is not None else (float("nan"), float("nan"))
        curve.append((count, n, s))
        native.close()
        if sync is not None:
            sync.close()
    at_target = next((n[0] / s[0] for c, n, s in curve if c == TARGET_ENVS), float("nan"))
    arm_rate = rates[vgym.ENV_ID]
    lines = [
        "## Gymnasium environment (issue 27)", "",
        "`viscobeam/FlexibleArm-v0` at its default 10 ms control period with 10 substeps of "
        "1 ms (the soft arm, n = 8, motor drive: 19 states), random actions, `reset` at "
        "episode ends; Gymnasium's `Pendulum-v1` measured in the same run as the reference "
        f"point; best of {repeats} interleaved repeats of {SINGLE_STEPS[q]} steps; load "
        f"average at the start {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1/5/15 min) "
        "on the 2 cores.", "",
        common.table(("environment", "steps per CPU s", "vs Pendulum-v1", "steps per wall s"),
                     [(name, f"{rate:,.0f}", f"{rate / rates['Pendulum-v1']:.2f}x",
                       f"{walls[name]:,.0f}") for name, rate in rates.items()]), "",
        f"Single environment (through `gym.make`): {arm_rate:,.0f} steps per CPU s, target >= "
        f"{SINGLE_TARGET:,.0f}: {common.verdict(arm_rate, SINGLE_TARGET)}.", "",
        f"Vector environments, environment steps per CPU s (wall in brackets; about "
        f"{VECTOR_ENV_STEPS[q]} per repeat; native: one compiled call a step for all "
        "sub-environments -- `kernels.run_batch` below 8, `block.run_block` from 8 on; sync: "
        "Gymnasium's `SyncVectorEnv` over the single environment):", "",
        common.table(("envs", "native", "SyncVectorEnv", "ratio"),
                     [(c, f"{n[0]:,.0f} ({n[1]:,.0f})",
                       "n/a" if np.isnan(s[0]) else f"{s[0]:,.0f} ({s[1]:,.0f})",
                       "n/a" if np.isnan(s[0]) else f"{n[0] / s[0]:.1f}x")
                      for c, n, s in curve]), "",
        f"At {TARGET_ENVS} environments: {at_target:.1f}x SyncVectorEnv, target >= "
        f"{VECTOR_RATIO_TARGET:g}x: {common.verdict(at_target, VECTOR_RATIO_TARGET)}.",
    ]
    return "\n".join(lines)
