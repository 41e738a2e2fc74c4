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


def _pi_e_mean_x(known_side: float, tmp_path, seed: int = 0) -> float:
    """Train a 2-level HACx on the point reacher with one half of the cage already "known" to RND."""
    torch.manual_seed(seed)
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": seed}))
    agent = Hierarchy(preset("hacx", levels=2, horizon=10), env.hierarchy_spec)
    eg = env.hierarchy_spec.end_goal
    rnd = RNDCurriculum(input_low=eg.low, input_high=eg.high, phase_episodes=10**6, seed=seed)  # one phase
    g = torch.Generator().manual_seed(seed)
    pts = torch.rand(20000, 2, generator=g) * torch.tensor(eg.high - eg.low).float() + torch.tensor(eg.low).float()
    pts[:, 0] = pts[:, 0].abs() * known_side
    rnd.record(pts)
    rnd.update()
    assert bool(rnd.is_new(torch.tensor([[-5.0 * known_side, 0.0]]))) and not bool(rnd.is_new(torch.tensor([[5.0 * known_side, 0.0]])))
    cfg = TrainerConfig(episodes=40, pretrain_episodes=5, batch_size=256, eval_every=10**6, test_episodes=1,
                        checkpoint_every=0, progress=False, seed=seed)
    trainer = Trainer(env, agent, cfg, run_dir=str(tmp_path / f"known_{known_side:+.0f}"), rnd=rnd)
    trainer.train()
    obs = trainer.buffers[-1].sample(2048)["observation"]
    with torch.no_grad():
        return float(agent.levels[-1].explore_actor.module(obs)[:, 0].mean())


@pytest.mark.learning
def test_pi_e_proposes_subgoals_on_the_rnd_new_side(tmp_path):
    """HACx's exploration mechanism: pi_e learns to send the hierarchy where RND says "new".

    The same seed twice, once with the left half of the cage known to RND and once with the
    right half: pi_e's mean proposed x must follow the new half (measured: +5.1 vs -1.5 m).

    The effect itself (HACx's visited area beats HAC's) is not tested here: it does not hold
    at a CI-sized budget. Measured on the small slow-point maze (``recipes/maze.py --layout
    recipes/mazes/small_maze.txt --walker point --point-speed 0.2 --levels 3 --episodes 50``,
    30 pre-training episodes, 794 actions per episode, ~1 minute per run unloaded), visited
    1 m cells after 50 episodes, HAC / HACx: seed 0 53 / 18, seed 1 26 / 37; with pi_e's return
    (``--explore-return 3``, batch 256) seed 0 48 / 30. On the slow-point spiral, where the
    return makes HACx cover the maze, HACx+return leads HAC at 200 episodes on 3 of 3 seeds
    (1,023 / 1,148 / 1,118 against 506 / 899 / 909 cells) but not at 100 (519 / 851 / 474
    against 423 / 628 / 604): ~8 minutes per run. It needs a benchmark-sized run (several seeds,
    hundreds of episodes; issue 15 item 2).
    """
    torch.set_num_threads(1)
    left_known, right_known = _pi_e_mean_x(-1.0, tmp_path), _pi_e_mean_x(+1.0, tmp_path)
    assert left_known > 0 > right_known and left_known - right_known > 3.0, (left_known, right_known)
