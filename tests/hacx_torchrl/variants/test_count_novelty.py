"""CountNovelty: pi_e's "new" from visit counts frozen per phase (issue 42's ablation row e)."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest
import torch
from tensordict import TensorDict

import hacx_envs
from hacx_torchrl import GoalEnv, Hierarchy, Trainer, TrainerConfig, exploration_batch, preset, TransitionType
from hacx_torchrl.variants import CountNovelty

BOUNDS = {"input_low": [0.0, 0.0], "input_high": [4.0, 3.0]}  # a 4 x 3 grid of 1 m cells


def pts(*xy) -> torch.Tensor:
    return torch.tensor(xy, dtype=torch.float32).reshape(-1, 2)


def test_cells_are_new_until_a_phase_ends_after_their_visits():
    nov = CountNovelty(**BOUNDS, phase_episodes=2)
    assert nov.counts.shape == (4, 3)
    nov.record(pts((0.5, 0.5), (0.9, 0.1), (3.5, 2.5)))  # cells (0, 0) twice, (3, 2) once
    assert nov.is_new(pts((0.5, 0.5), (3.5, 2.5))).tolist() == [True, True]  # frozen within the phase
    assert nov.end_episode() is False
    assert nov.end_episode() is True and nov.phase == 1
    assert nov.is_new(pts((0.2, 0.7), (3.9, 2.9), (1.5, 0.5))).tolist() == [False, False, True]
    assert nov.last_metrics["frac_new_before"] == 1.0 and nov.last_metrics["frac_new_after"] == 0.0
    assert nov.last_metrics["num_visited"] == 2.0
    # out of bounds: clipped into the edge cells, as the trainer's visitation map does
    assert nov.is_new(pts((-3.0, -3.0), (9.0, 9.0))).tolist() == [False, False]


def test_threshold_counts_visits_and_novelty_is_their_inverse():
    nov = CountNovelty(**BOUNDS, phase_episodes=1, threshold=3)
    nov.record(pts((0.5, 0.5), (0.5, 0.6), (1.5, 0.5), (1.5, 0.5), (1.5, 0.5)))
    nov.end_episode()
    assert nov.is_new(pts((0.5, 0.5), (1.5, 0.5), (2.5, 0.5))).tolist() == [True, False, True]
    assert torch.allclose(nov.novelty(pts((0.5, 0.5), (1.5, 0.5), (2.5, 0.5))), torch.tensor([1 / 3, 1 / 4, 1.0]))
    assert nov.last_metrics["frac_new_after"] == 0.5  # of the 2 visited cells, (0, 0) has 2 < 3 visits


def test_replay_path_writes_the_sparse_reward_and_exploration_batch_uses_it():
    nov = CountNovelty(**BOUNDS, phase_episodes=1)
    nov.record(pts((0.5, 0.5)))
    nov.end_episode()
    batch = TensorDict({
        ("next", "achieved_goal"): pts((0.5, 0.5), (2.5, 2.5), (2.5, 2.5)),
        ("next", "reward"): torch.full((3, 1), -1.0),
        "transition_type": torch.tensor([int(TransitionType.HINDSIGHT_ACTION)] * 2 + [int(TransitionType.SUBGOAL_TEST)]),
    }, [3])
    out = exploration_batch(batch.clone(), nov)
    assert out["next", "exploration_reward"].flatten().tolist() == [-1.0, 0.0, 0.0]
    assert out["next", "reward"].flatten().tolist() == [-1.0, 0.0, -1.0]  # a penalty row keeps its reward
    assert out["next", "no_bootstrap"].flatten().tolist() == [False, True, True]


def test_state_dict_round_trip_and_bad_values():
    a = CountNovelty(**BOUNDS, phase_episodes=1)
    a.record(pts((0.5, 0.5), (3.5, 0.5)))
    a.end_episode()
    a.record(pts((1.5, 1.5)))
    b = CountNovelty(**BOUNDS, phase_episodes=1)
    b.load_state_dict(a.state_dict())
    assert (b.counts == a.counts).all() and (b.frozen == a.frozen).all() and b.phase == a.phase == 1
    assert b.is_new(pts((1.5, 1.5), (0.5, 0.5))).tolist() == [True, False]
    with pytest.raises(ValueError, match="cell must be"):
        CountNovelty(**BOUNDS, cell=0.0)
    with pytest.raises(ValueError, match="threshold must be"):
        CountNovelty(**BOUNDS, threshold=0)
    with pytest.raises(ValueError, match="non-finite"):
        a.record(pts((float("nan"), 0.0)))
    with pytest.raises(ValueError, match="saved counts"):
        CountNovelty(input_low=[0.0, 0.0], input_high=[2.0, 2.0]).load_state_dict(a.state_dict())


@pytest.mark.learning
def test_hacx_trains_with_count_novelty_in_place_of_rnd_and_resumes_exactly(tmp_path):
    def make(run_dir, episodes):
        torch.manual_seed(0)
        env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
        agent = Hierarchy(preset("hacx", levels=2, horizon=5), env.hierarchy_spec)
        cfg = TrainerConfig(episodes=episodes, pretrain_episodes=1, updates=2, batch_size=32, min_buffer=10,
                            eval_every=3, test_episodes=2, checkpoint_every=3, max_buffer_size=5000,
                            progress=False, seed=0)
        spec = env.hierarchy_spec.end_goal
        nov = CountNovelty(input_low=spec.low, input_high=spec.high, phase_episodes=2, seed=0)
        return Trainer(env, agent, cfg, run_dir=str(run_dir), rnd=nov)

    full = make(tmp_path / "full", 6)
    log = full.train()
    assert full.rnd.phase == 3 and (full.rnd.counts > 0).sum() == log["visited_cells"].dropna().iloc[-1]
    assert log["rnd_phase"].dropna().max() == 3
    half = make(tmp_path / "half", 3)
    half.train()
    resumed = make(tmp_path / "half", 6)
    assert resumed.load_checkpoint()
    resumed.train()
    cmp = lambda df: df.drop(columns=[c for c in df.columns if "time" in c]).reset_index(drop=True)  # noqa: E731
    pd.testing.assert_frame_equal(cmp(resumed.logger.read()), cmp(log))
    assert (resumed.rnd.counts == full.rnd.counts).all()


def test_a_run_config_with_novelty_count_composes_count_novelty(tmp_path):
    from hacx_torchrl.experiment import build_run
    from hacx_torchrl.rnd import RNDCurriculum
    from hacx_torchrl.run_config import RunConfig

    cfg = RunConfig(task="reacher", walker="point", method="hacx", levels=2, novelty="count").resolved()
    trainer = build_run(cfg, str(tmp_path / "run"), progress=False)
    assert isinstance(trainer.rnd, CountNovelty) and trainer.rnd.phase_episodes == cfg.rnd_phase
    assert RunConfig.from_dict(cfg.to_dict()).novelty == "count"
    old = {k: v for k, v in cfg.to_dict().items() if k != "novelty"}  # a config.json from before the field
    plain = build_run(RunConfig.from_dict(old), str(tmp_path / "old"), progress=False)
    assert type(plain.rnd) is RNDCurriculum
