"""Trainer: schedule bookkeeping, CSV rows, exact resume from a checkpoint."""

from __future__ import annotations

import os

import pandas as pd
import pytest
import torch

import hacx_envs
from hacx_torchrl import GoalEnv, Hierarchy, Trainer, TrainerConfig, exploration_batch, preset, RNDCurriculum
from hacx_torchrl import TransitionType


def make_trainer(run_dir, method="hacx", episodes=6, checkpoint_every=3, phase_episodes=2, **preset_overrides):
    torch.manual_seed(0)
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    agent = Hierarchy(preset(method, levels=2, horizon=5, **preset_overrides), env.hierarchy_spec)
    cfg = TrainerConfig(
        episodes=episodes, pretrain_episodes=1, updates=2, batch_size=32, min_buffer=10, eval_every=3,
        test_episodes=2, checkpoint_every=checkpoint_every, max_buffer_size=5000, progress=False, seed=0,
    )
    rnd = None
    if agent.config.explores:
        spec = env.hierarchy_spec.end_goal
        rnd = RNDCurriculum(input_low=spec.low, input_high=spec.high, phase_episodes=phase_episodes, update_steps=5,
                            seed=0)
    return Trainer(env, agent, cfg, run_dir=str(run_dir), rnd=rnd)


def _comparable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in df.columns if "time" in c]).reset_index(drop=True)


@pytest.mark.parametrize("method", ["hacx", "chac"])
def test_resume_continues_exactly(tmp_path, method):
    straight = make_trainer(tmp_path / "a", method).train()

    t = make_trainer(tmp_path / "b", method, episodes=3)
    t.train()
    sizes = [len(rb) for rb in t.buffers]
    # a later crash: rows after the checkpoint must disappear on resume
    t.logger.log({"episode": 3, "kind": "train", "success": 99.0})
    resumed = make_trainer(tmp_path / "b", method)
    assert resumed.load_checkpoint()
    assert [len(rb) for rb in resumed.buffers] == sizes and resumed.episode == 3
    log = resumed.train()
    pd.testing.assert_frame_equal(_comparable(log), _comparable(straight), check_dtype=False)
    assert os.path.exists(tmp_path / "b" / "checkpoint" / "state.pt")


def test_rows_and_learning_metrics(tmp_path):
    log = make_trainer(tmp_path, "hac").train()
    train = log[log["kind"] == "train"]
    assert train["episode"].tolist() == list(range(6))
    assert {"loss_value/level_0", "loss_actor/level_1", "q/level_0"} <= set(log.columns)
    assert train["loss_value/level_0"].iloc[0] != train["loss_value/level_0"].iloc[0]  # NaN: pre-training
    assert log[log["kind"] == "eval"]["episode"].tolist() == [0, 3, 6]


def test_exploration_batch_uses_current_rnd_and_keeps_penalties():
    from tensordict import TensorDict

    rnd = RNDCurriculum(input_low=[-10, -10], input_high=[10, 10], seed=0)
    near, far = torch.zeros(4, 2), torch.full((4, 2), 9.0)
    rnd.record(near + 0.1 * torch.randn(500, 2).clamp(-3, 3)[:4])
    rnd.record(torch.randn(2000, 2) * 0.3)
    rnd.update()
    ach = torch.cat([near, far])
    types = torch.tensor([0, 0, 2, 0, 0, 0, 2, 0])
    b = TensorDict(
        {"transition_type": types, "next": {"achieved_goal": ach, "reward": torch.full((8, 1), -5.0),
                                            "no_bootstrap": torch.zeros(8, 1, dtype=torch.bool)}},
        [8],
    )
    exploration_batch(b, rnd)
    r = b["next", "reward"].squeeze(-1)
    pen = types == int(TransitionType.SUBGOAL_TEST)
    assert (r[pen] == -5).all()
    assert (r[:4][~pen[:4]] == -1).all() and (r[4:][~pen[4:]] == 0).all()  # visited: -1, new: 0
    assert b["next", "no_bootstrap"].squeeze(-1).tolist() == [False, False, True, False, True, True, True, True]


def test_bad_config():
    with pytest.raises(ValueError, match="episodes"):
        TrainerConfig(episodes=-1).validate()
    with pytest.raises(ValueError, match="batch_size"):
        TrainerConfig(batch_size=0).validate()


def test_exploration_metrics_logged(tmp_path):
    log = make_trainer(tmp_path, "hacx").train()
    new = log.loc[log["kind"] == "train", "new_frac/explore"].dropna()
    assert len(new) > 0 and ((new >= 0) & (new <= 1)).all()
    assert {"loss_value/explore", "q/explore", "rnd_phase"} <= set(log.columns)


def test_new_frac_is_one_before_the_first_rnd_update(tmp_path):
    # Phase 0 (no RND update yet): every state is new, and without subgoal testing there
    # are no penalty rows, so every sampled pi_e row has reward 0.
    trainer = make_trainer(tmp_path, "hacx", phase_episodes=100, subgoal_test_prob=0.0)
    log = trainer.train()
    new = log.loc[log["kind"] == "train", "new_frac/explore"].dropna()
    assert len(new) > 0 and (new == 1.0).all() and trainer.rnd.phase == 0
