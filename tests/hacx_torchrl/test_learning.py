"""Learning: a 2-level HAC solves a small point reacher on a fixed seed set (CI-sized)."""

from __future__ import annotations

import pytest
import torch

import hacx_envs
from hacx_torchrl import GoalEnv, Hierarchy, Trainer, TrainerConfig, preset

SEEDS = (0, 1, 2)


@pytest.mark.learning
@pytest.mark.parametrize("seed", SEEDS)
def test_two_level_hac_solves_small_point_reacher(tmp_path, seed):
    torch.set_num_threads(1)
    # 12 x 12 m cage, start and goal in +-4 m at least 3.6 m apart; H = 6, 144 actions max.
    task = {"random": seed, "half_width": 6.0, "sample_range": 4.0, "min_distance": 3.6, "max_actions": 144}
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs=task))
    agent = Hierarchy(preset("hac", levels=2, horizon=6), env.hierarchy_spec)
    cfg = TrainerConfig(
        episodes=60, pretrain_episodes=10, batch_size=256, updates=40, eval_every=30, test_episodes=20,
        checkpoint_every=0, progress=False, seed=seed,
    )
    log = Trainer(env, agent, cfg, run_dir=str(tmp_path)).train()
    evals = log[log["kind"] == "eval"]
    assert evals["success"].iloc[0] < 0.5  # untrained: the task is not trivial
    assert evals["success"].iloc[-1] >= 0.8, evals[["episode", "success", "closest_distance"]].to_string()
