"""The training example of docs/gym.md: PPO (stable-baselines3, the optional extra
``train``) on the default task, its learning curve and its returns beside the baselines'.

``python -m viscobeam_ros.gym.train --write docs/gym.md`` trains, evaluates on the seeds of
the baseline table (gym/baselines.py), draws docs/figures/gym_learning_curve.png and
replaces the document's ``training`` block.  Minutes on 2 cores; never run by the tests.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ..io.markdown import fmt, table
from ..viz.render import render
from ..viz.spec import Curve, FigureData, Panel
from .baselines import EPISODES, baseline_table, episode_return, replace_block
from .env import FlexibleArmEnv

#: Environment steps of the example's training.
TIMESTEPS = 200_000
#: Parallel environments of the rollouts (SB3's DummyVecEnv).
TRAIN_ENVS = 8
#: Steps between two points of the learning curve.
EVAL_EVERY = 20_000
#: Episodes of one point of the curve (seeds from EVAL_SEED on, never the table's seeds).
EVAL_EPISODES = 5
EVAL_SEED = 10_000
#: Seed of the training run.
TRAIN_SEED = 1
#: Where the learning curve is drawn.
FIGURE = Path("docs/figures/gym_learning_curve.png")


def _deterministic(model):
    def policy(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float64).reshape(1)
    return policy


def train(timesteps: int = TIMESTEPS) -> dict:
    """Train PPO; returns the curve (steps, mean evaluation return), the wall time (s)
    and the trained policy's returns on the baseline table's seeds."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)     # the rollouts and updates of small MLPs: one thread
    curve: list[tuple[int, float]] = []
    evaluator = FlexibleArmEnv()

    def evaluate(model) -> float:
        policy = _deterministic(model)
        return float(np.mean([episode_return(evaluator, policy, EVAL_SEED + k)
                              for k in range(EVAL_EPISODES)]))

    class Curve_(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % EVAL_EVERY < TRAIN_ENVS:
                curve.append((self.num_timesteps, evaluate(self.model)))
            return True

    envs = make_vec_env(FlexibleArmEnv, n_envs=TRAIN_ENVS, seed=TRAIN_SEED)
    model = PPO("MlpPolicy", envs, n_steps=1024, batch_size=256, gamma=0.99,
                seed=TRAIN_SEED, verbose=0, device="cpu")
    curve.append((0, evaluate(model)))
    begin = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=Curve_())
    wall = time.perf_counter() - begin
    curve.append((model.num_timesteps, evaluate(model)))
    final = np.array([episode_return(evaluator, _deterministic(model), k)
                      for k in range(EPISODES)])
    return {"curve": curve, "wall": wall, "returns": final, "timesteps": model.num_timesteps}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m viscobeam_ros.gym.train [--timesteps N] [--write DOC]``."""
    parser = argparse.ArgumentParser(prog="python -m viscobeam_ros.gym.train",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=TIMESTEPS)
    parser.add_argument("--write", type=Path, help="replace the 'training' block of DOC")
    args = parser.parse_args(argv)
    result = train(args.timesteps)
    _, means = baseline_table()
    steps = np.array([s for s, _ in result["curve"]], dtype=float)
    values = np.array([v for _, v in result["curve"]])
    curves = [Curve(steps, values, "PPO (deterministic policy)", 0, marker="o")]
    for k, name in enumerate(("pd", "lqg"), 1):
        curves.append(Curve(steps[[0, -1]], np.full(2, means[name]), f"{name.upper()} baseline",
                            k, line="--"))
    figure = FigureData("gym", FIGURE.stem, "PPO on viscobeam/FlexibleArm-v0",
                        (Panel("mean return", tuple(curves), xlabel="environment steps"),),
                        {"steps": steps, "return": values},
                        caption=f"evaluation on {EVAL_EPISODES} episodes (seeds "
                                f"{EVAL_SEED}-{EVAL_SEED + EVAL_EPISODES - 1}) every "
                                f"{EVAL_EVERY} steps")
    path = args.write.parent / "figures" / FIGURE.name if args.write else FIGURE
    render(figure, path)
    returns = result["returns"]
    rows = [("PPO", fmt(returns.mean(), 4), fmt(returns.std(ddof=1), 3))]
    body = (f"PPO (stable-baselines3 defaults but `n_steps=1024`, `batch_size=256`), "
            f"{result['timesteps']} environment steps on {TRAIN_ENVS} environments, "
            f"seed {TRAIN_SEED}: {result['wall']:.0f} s of training (plus the curve's "
            f"evaluations) on this 2-core machine.  Mean return of the deterministic policy "
            f"on the baseline table's {EPISODES} seeds, beside the baselines' "
            f"(PD {fmt(means['pd'], 4)}, LQG {fmt(means['lqg'], 4)}):\n\n"
            + table(("policy", "mean return", "std"), rows)
            + f"\n\n![learning curve](figures/{FIGURE.name})\n\n"
            + table(("steps", "evaluation return"),
                    [(int(s), fmt(v, 4)) for s, v in result["curve"]]))
    if args.write is not None:
        replace_block(args.write, "training", body)
    else:
        sys.stdout.write(body + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
