"""Trainer: schedule bookkeeping, CSV rows, exact resume from a checkpoint."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest
import torch

import hacx_envs
from hacx_torchrl import GoalEnv, Hierarchy, Trainer, TrainerConfig, exploration_batch, preset, RNDCurriculum
from hacx_torchrl import TransitionType
from hacx_torchrl.variants import Returns


def make_trainer(run_dir, method="hacx", episodes=6, checkpoint_every=3, phase_episodes=2, explore_reward="current",
                 extensions=None, **preset_overrides):
    """``extensions``: a callable returning a fresh list of the trainer's extensions (a resume builds another)."""
    torch.manual_seed(0)
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    agent = Hierarchy(preset(method, levels=2, horizon=5, **preset_overrides), env.hierarchy_spec)
    cfg = TrainerConfig(
        episodes=episodes, pretrain_episodes=1, updates=2, batch_size=32, min_buffer=10, eval_every=3,
        test_episodes=2, checkpoint_every=checkpoint_every, max_buffer_size=5000, progress=False, seed=0,
        explore_reward=explore_reward,
    )
    rnd = None
    if agent.config.explores:
        spec = env.hierarchy_spec.end_goal
        rnd = RNDCurriculum(input_low=spec.low, input_high=spec.high, phase_episodes=phase_episodes, update_steps=5,
                            seed=0)
    return Trainer(env, agent, cfg, run_dir=str(run_dir), rnd=rnd, extensions=[] if extensions is None else extensions())


def _comparable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in df.columns if "time" in c]).reset_index(drop=True)


@pytest.mark.parametrize("method, kw", [("hacx", {}), ("chac", {}),
                                        ("hacx", {"tau": 1.0, "extensions": lambda: [Returns(lookahead=2.0)]}),
                                        ("hac", {"extensions": lambda: [Returns(lookahead=2.0, explore=False, goal=True)]})],
                         ids=["hacx", "chac", "hacx-explore-return", "hac-goal-return"])
def test_resume_continues_exactly(tmp_path, method, kw):
    straight = make_trainer(tmp_path / "a", method, **kw).train()

    t = make_trainer(tmp_path / "b", method, episodes=3, **kw)
    t.train()
    sizes = [len(rb) for rb in t.buffers]
    # a later crash: rows after the checkpoint must disappear on resume
    t.logger.log({"episode": 3, "kind": "train", "success": 99.0})
    resumed = make_trainer(tmp_path / "b", method, **kw)
    assert resumed.load_checkpoint()
    assert [len(rb) for rb in resumed.buffers] == sizes and resumed.episode == 3
    log = resumed.train()
    pd.testing.assert_frame_equal(_comparable(log), _comparable(straight), check_dtype=False)
    assert os.path.exists(tmp_path / "b" / "checkpoint" / "state.pt")


@pytest.mark.parametrize("method", ["hacx", "chac"])
def test_learn_processes_train_and_resume_like_one_process(tmp_path, method, monkeypatch):
    # The levels' updates shared with a second process: the same run, bit for bit (CSV rows,
    # parameters, optimizer state), also across a checkpoint's resume, which replaces the
    # shared optimizer state (the process is restarted). CHAC's curious levels stay here.
    from hacx_torchrl.learner_process import LearnerProcess

    ran_there = []
    finish = LearnerProcess.finish
    monkeypatch.setattr(LearnerProcess, "finish", lambda self: ran_there.append(len(r := finish(self))) or r)
    straight = make_trainer(tmp_path / "a", method)
    log_a = straight.train()
    t = make_trainer(tmp_path / "b", method, episodes=3)
    t.config.learn_processes = 2
    t.train()
    resumed = make_trainer(tmp_path / "b", method)
    resumed.config.learn_processes = 2
    assert resumed.load_checkpoint()
    log_b = resumed.train()
    pd.testing.assert_frame_equal(_comparable(log_b), _comparable(log_a), check_dtype=False)
    for (name, p), q in zip(resumed.agent.named_parameters(), straight.agent.parameters()):
        assert torch.equal(p, q), name
    for la, lb in zip(straight.learners, resumed.learners):
        for opt in ("actor_opt", "critic_opt"):
            sa, sb = la.state_dict()[opt]["state"], lb.state_dict()[opt]["state"]
            assert sa.keys() == sb.keys() and all(torch.equal(sa[i][k], sb[i][k]) for i in sa for k in sa[i])
    assert resumed._proc is None  # train() closed it
    assert sum(ran_there) > 0 if method == "hacx" else sum(ran_there) == 0  # CHAC: every level is curious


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


def test_exploration_batch_stored_uses_the_rows_own_reward():
    from tensordict import TensorDict

    rnd = RNDCurriculum(input_low=[-10, -10], input_high=[10, 10], seed=0)  # phase 0: every point new
    types = torch.tensor([0, 2, 0, 0])
    stored = torch.tensor([[-1.0], [0.0], [0.0], [-1.0]])  # what the rows' phases said, not what rnd says now
    b = TensorDict(
        {"transition_type": types, "next": {"achieved_goal": torch.zeros(4, 2), "reward": torch.full((4, 1), -5.0),
                                            "no_bootstrap": torch.zeros(4, 1, dtype=torch.bool),
                                            "exploration_reward": stored}},
        [4],
    )
    exploration_batch(b, rnd, stored=True)
    assert b["next", "reward"].squeeze(-1).tolist() == [-1.0, -5.0, 0.0, -1.0]  # the penalty row keeps -H
    assert b["next", "no_bootstrap"].squeeze(-1).tolist() == [False, True, True, False]
    exploration_batch(b, rnd)  # recomputed: phase 0 calls every state new
    assert b["next", "reward"].squeeze(-1).tolist() == [0.0, -5.0, 0.0, 0.0]


def test_stored_explore_reward_is_judged_when_stored(tmp_path):
    # Episodes 0-1 are stored while every state is new (phase 0); then nothing is new
    # (epsilon = inf). "stored" rows keep the verdict they were stored under; "current" re-judges.
    t = make_trainer(tmp_path, "hacx", episodes=2, phase_episodes=100, explore_reward="stored")
    t.train()
    n_early = len(t.explore_buffer)
    t.rnd.epsilon = float("inf")
    t.config.episodes = 4
    t.train()
    rows = t.explore_buffer.storage[: len(t.explore_buffer)]  # in insertion order (far below capacity)
    early = torch.arange(len(rows)) < n_early
    assert early.any() and (~early).any()
    r = rows["next", "exploration_reward"].squeeze(-1)
    assert r[early].eq(0).all() and r[~early].eq(-1).all()
    sampled = exploration_batch(rows.clone(), t.rnd, stored=True)
    ha = rows["transition_type"] == int(TransitionType.HINDSIGHT_ACTION)
    assert sampled["next", "reward"].squeeze(-1)[ha & early].eq(0).all()
    assert exploration_batch(rows.clone(), t.rnd)["next", "reward"].squeeze(-1)[ha].eq(-1).all()


def test_bad_config():
    with pytest.raises(ValueError, match="episodes"):
        TrainerConfig(episodes=-1).validate()
    with pytest.raises(ValueError, match="batch_size"):
        TrainerConfig(batch_size=0).validate()
    with pytest.raises(ValueError, match="explore_reward must be 'current' or 'stored'"):
        TrainerConfig(explore_reward="later")
    for name, value in (("preact_l2", -1.0), ("preact_l2", float("nan")), ("target_margin", 0.6)):
        with pytest.raises(ValueError, match=name):
            TrainerConfig(**{name: value})
    with pytest.raises(ValueError, match="learn_processes must be 1 or 2"):
        TrainerConfig(learn_processes=3)
    for kw in ({"learn_threads": 2}, {"device": "cuda"}):
        with pytest.raises(ValueError, match="learn_processes must be 1 unless device is 'cpu' and learn_threads is 1"):
            TrainerConfig(learn_processes=2, **kw)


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


# ----- the learning step's fast path (issue 12): same algorithm as HACLoss + rb.sample -----
def _level_batch(n, obs_dim, goal_dim, action_dim, seed=0):
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(seed)
    td = {"observation": torch.randn(n, obs_dim, generator=g), "action": torch.rand(n, action_dim, generator=g) * 2 - 1,
          "next": {"observation": torch.randn(n, obs_dim, generator=g),
                   "reward": -(torch.rand(n, 1, generator=g) < 0.7).float() * 3,  # -3: some targets clip at -H
                   "no_bootstrap": torch.rand(n, 1, generator=g) < 0.3}}
    if goal_dim:
        td["goal"] = torch.randn(n, goal_dim, generator=g)
        td["next"]["goal"] = td["goal"].clone()
    return TensorDict(td, [n])


@pytest.mark.parametrize("explore_head, clip, preact_l2, margin, imitation", [
    (False, True, 0.0, 0.0, 0.0), (False, False, 0.0, 0.0, 0.0), (True, True, 0.0, 0.0, 0.0), (False, True, 0.3, 0.0, 0.0),
    (False, True, 0.3, 0.2, 0.0), (True, True, 0.3, 0.2, 0.0), (False, False, 0.3, 0.2, 0.0),
    (False, True, 0.0, 0.0, 0.7), (False, False, 0.3, 0.2, 1.5)])  # the last two: + route imitation
def test_one_fast_update_gives_the_hacloss_update(explore_head, clip, preact_l2, margin, imitation):
    # Same weights, batch and (non-trivial) Adam state: one update through each path.
    import copy

    from hacx_torchrl import HACLoss, Level
    from hacx_torchrl.trainer import _Learner
    from hacx_torchrl.variants import RouteImitationLoss

    torch.manual_seed(0)
    lvl = Level(1, obs_dim=6, goal_dim=3, action_low=[-1, -2], action_high=[1, 2], horizon=3, explore=True)
    actor, critic = (lvl.explore_actor, lvl.explore_critic) if explore_head else (lvl.actor, lvl.critic)
    kw = dict(q_bound=3.0, gamma=0.98, clip_target=clip, preact_l2=preact_l2, target_margin=margin)

    def learner(a, c):  # the route imitation's loss where it imitates, else HAC's
        loss = RouteImitationLoss(a, c, imitation=imitation, **kw) if imitation else HACLoss(a, c, **kw)
        return _Learner(loss, lr=1e-2)

    ref = learner(actor, critic)
    for s in range(3):  # some Adam state first, through the reference path
        ref.update(_level_batch(64, 6, 0 if explore_head else 3, 2, seed=10 + s))
    a2, c2 = copy.deepcopy(actor), copy.deepcopy(critic)
    fast = learner(a2, c2)
    fast.load_state_dict(copy.deepcopy(ref.state_dict()))
    batch = _level_batch(64, 6, 0 if explore_head else 3, 2, seed=1)
    before = [p.detach().clone() for p in a2.parameters()]
    torch.manual_seed(7)  # the same RNG state on both paths
    demo = _level_batch(16, 6, 3, 2, seed=2).select("observation", "goal", "action") if imitation else None
    m_ref = ref.update(batch.clone(), demo)  # the demonstration rows as a TensorDict: the loss's extra rows
    torch.manual_seed(7)
    m_fast = fast.update_tensors({k: batch.get(k) for k in fast.keys},
                                 None if demo is None else (demo["observation"], demo["goal"], demo["action"])).tolist()
    for p, q in zip([*actor.parameters(), *critic.parameters()], [*a2.parameters(), *c2.parameters()]):
        torch.testing.assert_close(q, p, rtol=1e-6, atol=1e-7)
    assert m_fast == pytest.approx([m_ref["loss_value"], m_ref["loss_actor"], m_ref["q"]], rel=1e-6)
    assert any((p - b).abs().max() > 1e-4 for p, b in zip(a2.parameters(), before))  # the update did move


@pytest.mark.parametrize("learn_threads", [1, 2])
def test_learn_gives_the_reference_loop_of_rb_sample_and_hacloss(tmp_path, learn_threads):
    # A whole learning step (every level, pi_e) against the pre-issue-12 loop: rb.sample per
    # update, HACLoss, exploration_batch per batch; the same global RNG state before each.
    from hacx_torchrl.trainer import exploration_batch

    def trainer(name):
        t = make_trainer(tmp_path / name, "hacx", phase_episodes=100)
        t.config.learn_threads, t.config.updates, t.config.pretrain_episodes = learn_threads, 3, 0
        return t

    new, ref = trainer("new"), trainer("ref")
    batches = [new.collector.rollout() for _ in range(2)]
    for t in (new, ref):
        for b in batches * 3:
            t.store(b)
    assert all(len(rb) > new.config.min_buffer for rb in [*new.buffers, new.explore_buffer])
    ref.agent.load_state_dict(new.agent.state_dict())
    torch.manual_seed(7)
    metrics = new.learn()
    torch.manual_seed(7)
    for rb, learner in zip(ref.buffers, ref.learners):
        for _ in range(3):
            learner.update(rb.sample(min(len(rb), 32)))
    for _ in range(3):
        ref.explorer.update(exploration_batch(ref.explore_buffer.sample(32), ref.rnd))
    for (name, p), q in zip(new.agent.named_parameters(), ref.agent.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6, msg=name)
    assert {"loss_value/level_0", "q/level_1", "loss_actor/explore", "new_frac/explore"} <= set(metrics)


def test_rnd_update_runs_in_the_learning_step_and_is_logged(tmp_path):
    t = make_trainer(tmp_path / "a", "hacx", phase_episodes=2)
    batch = t.collector.rollout()
    t.store(batch)
    t.store(batch)
    assert t.rnd.phase == 0 and t.rnd.episodes == 0  # store() only records the visited states
    metrics = t.learn()
    assert t.rnd.phase == 1 and t.rnd.episodes == 2
    assert metrics["rnd_update_time"] > 0 and metrics["rnd_num_visited"] == t.rnd.num_visited
    assert metrics["rnd_loss_after"] == t.rnd.last_metrics["loss_after"]
    assert os.path.exists(tmp_path / "a" / "maps" / "phase_0.npz")

    log = make_trainer(tmp_path / "b", "hacx", phase_episodes=2).train()
    train = log[log["kind"] == "train"].reset_index(drop=True)
    updated = train["rnd_update_time"].notna()
    assert train.index[updated].tolist() == [1, 3, 5]  # every second episode, pre-training included
    assert train["rnd_phase"].tolist() == [0, 1, 1, 2, 2, 3]


def test_device_option_puts_the_learning_step_there_and_the_collector_resyncs(tmp_path):
    # No GPU here: "cpu" runs the same code path a "cuda" device takes.
    t = make_trainer(tmp_path, "hacx")
    t.config.device = "cpu"
    assert all(p.device.type == "cpu" for p in t.agent.parameters())
    t.store(t.collector.rollout())
    t.store(t.collector.rollout())
    assert {rb.storage.device.type for rb in [*t.buffers, t.explore_buffer]} == {"cpu"}
    t.learn()
    t.collector.rollout()  # the collector's numpy actors are taken from the updated networks
    w = t.agent.levels[0].actor.module.net[0].weight.detach().double().numpy().T
    assert (t.collector._actors[0].layers[0][0] == w).all()
    with pytest.raises(ValueError, match="device"):
        TrainerConfig(device="bogus").validate()


@pytest.mark.parametrize("explore_reward", ["current", "stored"])
def test_rows_judged_incrementally_match_a_full_judgement(tmp_path, monkeypatch, explore_reward):
    # The cache (Trainer._judge) judges each of pi_e's rows once per RND phase; after new rows
    # and after a phase end it must say what judging every row afresh says, and learn() must
    # give pi_e's batches the rewards that exploration_batch computes from the RND itself.
    from hacx_torchrl.trainer import _gather

    t = make_trainer(tmp_path, "hacx", phase_episodes=2, explore_reward=explore_reward)
    t.config.updates, t.config.batch_size, t.config.pretrain_episodes, t.config.min_buffer = 2, 16, 0, 1
    rb = t.explore_buffer
    threshold = {"x": 0.0}  # a row is new where its next state's x is above the threshold
    monkeypatch.setattr(t.rnd, "_apply_transform", lambda x: (x[..., 0] > threshold["x"]).float().sub(1).unsqueeze(-1))
    seen = []
    run_updates = t._run_updates
    monkeypatch.setattr(t, "_run_updates", lambda name, *a: seen.append((name, a[-1].clone())) or run_updates(name, *a))

    def fresh():
        saved, t._new, t._unjudged = t._new, None, []
        t._judge(rb)
        out, t._new = t._new[1][:len(rb)].clone(), saved
        return out

    paid = 0
    for step in range(4):
        t.store(t.collector.rollout())
        if step == 2:  # a phase ends and the predictor changes: every row is judged again
            threshold["x"] = 1.0
            t.rnd.end_episode(2)
        pending = list(t._unjudged)
        seen.clear()
        t.learn()
        assert pending or step == 0
        torch.testing.assert_close(t._new[1][:len(rb)], fresh())
        [rows] = [r for name, r in seen if name == "explore"]
        ref = exploration_batch(_gather(rb, rows.get("index")), t.rnd, stored=explore_reward == "stored")
        assert torch.equal(rows.get(("next", "reward")), ref.get(("next", "reward")))
        assert torch.equal(rows.get(("next", "no_bootstrap")), ref.get(("next", "no_bootstrap")))
        paid += int((rows.get(("next", "reward")) == 0).sum())
    assert paid > 0  # the batches held rows that pay pi_e: the comparison is not of all -1
    assert t._new[0] == t.rnd.phase and 0 < int(t._new[1].sum()) < len(rb)
