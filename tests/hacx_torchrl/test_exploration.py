"""HACx end to end on the point spiral maze: the RND curriculum advances as the agent explores."""

from __future__ import annotations

import glob

import numpy as np
import pytest
import torch

import hacx_envs
from hacx_torchrl import GoalEnv, Hierarchy, RNDCurriculum, Trainer, TrainerConfig, preset


@pytest.mark.learning
def test_rnd_curriculum_advances_on_point_spiral_maze(tmp_path):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    env = GoalEnv(hacx_envs.load("point", "spiral_maze", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hacx", levels=3, horizon=10), env.hierarchy_spec)
    eg = env.hierarchy_spec.end_goal
    rnd = RNDCurriculum(input_low=eg.low, input_high=eg.high, phase_episodes=5, seed=0)
    cfg = TrainerConfig(episodes=30, pretrain_episodes=10, batch_size=256, eval_every=30, test_episodes=2,
                        checkpoint_every=0, progress=False, seed=0)
    trainer = Trainer(env, agent, cfg, run_dir=str(tmp_path), rnd=rnd)
    log = trainer.train()
    maps = sorted(glob.glob(str(tmp_path / "maps" / "phase_*.npz")), key=lambda p: int(p.split("_")[-1][:-4]))
    assert len(maps) == 6 and rnd.phase == 6
    new = [float(np.load(m)["goal_map"].mean()) for m in maps] + [float(trainer.rnd_goal_map().mean())]
    assert new[0] == 1.0  # before any update everything is new
    assert all(b <= a + 0.01 for a, b in zip(new, new[1:])), new  # the "new" region shrinks phase after phase
    assert new[-1] < 0.95, new
    # what was visited is no longer new: the curriculum pushes outwards
    visited = trainer.visits > 0
    assert trainer.rnd_goal_map()[visited].mean() < 0.2
    train = log[log["kind"] == "train"]
    assert train["explore"].mean() == pytest.approx(0.6, abs=0.25)  # tau = 0.6 over 30 episodes
