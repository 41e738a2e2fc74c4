"""RouteImitation: pi_g's top actor also imitates the subgoals its own goal returns proposed."""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest
import torch
from tensordict import TensorDict

import hacx_envs
from hacx_torchrl import GoalEnv, HACLoss, Hierarchy, Level, Trainer, TrainerConfig, preset
from hacx_torchrl.trainer import _Learner
from hacx_torchrl.variants import Returns, RouteImitation, RouteImitationLoss
from test_trainer import _comparable
from variants_toys import ROUND, WALLED, returns_of, route_imitation_of


def _walled_trainer(run_dir, route_imitation, route_rows="all", horizon=(40, 12)):
    """A 2-level HACx on the walled grid (variants_toys) whose graph already holds the way round the wall
    to the goal: pi_g's training episodes (tau = 0) are goal returns from the first one on.
    ``route_imitation``: RouteImitation's weight (0: none)."""
    torch.manual_seed(0)
    env = GoalEnv(hacx_envs.make_task("point", WALLED, random=0, speed=0.2, max_actions=300))
    agent = Hierarchy(preset("hacx", levels=2, horizon=list(horizon), tau=0.0, subgoal_test_prob=0.0),
                      env.hierarchy_spec)
    cfg = TrainerConfig(episodes=3, pretrain_episodes=0, updates=40, batch_size=32, min_buffer=10, eval_every=3,
                        test_episodes=1, max_buffer_size=5000, progress=False, seed=0)
    extensions = [Returns(lookahead=2.0, goal=True)]
    if route_imitation:
        extensions.append(RouteImitation(weight=route_imitation, rows=route_rows))
    t = Trainer(env, agent, cfg, run_dir=str(run_dir), extensions=extensions)
    returns_of(t).frontier.record(ROUND, ROUND)
    return t


def _route_error(t, rb=None) -> float:
    """The top actor's mean squared distance to the route rows' subgoals (``rb``: the trainer's own by default)."""
    rb = route_imitation_of(t).buffer if rb is None else rb
    rows = rb.storage.get(torch.arange(len(rb)))
    with torch.no_grad():
        out = t.agent.levels[-1].actor.module(rows["observation"], rows["goal"])
    return float((out - rows["action"]).pow(2).sum(-1).mean())


def test_route_imitation_pulls_pi_gs_top_actor_to_the_goal_returns_subgoals(tmp_path):
    t = _walled_trainer(tmp_path / "a", route_imitation=1.0)
    buffer = route_imitation_of(t).buffer
    before = _route_error(t) if len(buffer) else None
    assert before is None  # nothing stored before the first episode
    t.train()
    top, low = t.learners[-1].loss, t.learners[0].loss
    assert len(buffer) > 0 and isinstance(top, RouteImitationLoss) and top.imitation == 1.0
    assert type(low) is HACLoss and not hasattr(low, "imitation")  # only the top level imitates
    assert type(t.explorer.loss) is HACLoss  # ... and only pi_g
    plain = _walled_trainer(tmp_path / "b", route_imitation=0.0)
    assert not any(isinstance(e, RouteImitation) for e in plain.extensions)
    assert all(type(lr.loss) is HACLoss for lr in plain.learners)
    plain.train()
    # 120 updates: the taught actor's squared distance to the routes' subgoals falls well below the untaught one's
    # (measured on the same rows)
    assert _route_error(t) < 0.25 * _route_error(plain, buffer)
    # the route rows are part of the checkpoint
    again = _walled_trainer(tmp_path / "a", route_imitation=1.0)
    assert again.load_checkpoint() and len(route_imitation_of(again).buffer) == len(buffer)
    assert _route_error(again) == pytest.approx(_route_error(t))


def test_learn_processes_stage_the_route_imitation_rows(tmp_path):
    # the top level's route rows travel to the learner process beside its batch: the same run
    straight = _walled_trainer(tmp_path / "a", route_imitation=1.0)
    log_a = straight.train()
    t = _walled_trainer(tmp_path / "b", route_imitation=1.0)
    t.config.learn_processes = 2
    log_b = t.train()
    pd.testing.assert_frame_equal(_comparable(log_b), _comparable(log_a), check_dtype=False)
    for (name, p), q in zip(t.agent.named_parameters(), straight.agent.parameters()):
        assert torch.equal(p, q), name
    assert _route_error(t) == _route_error(straight)


def test_route_rows_reached_keeps_only_the_proposals_the_levels_below_reached(tmp_path):
    for rows in ("all", "reached"):
        t = _walled_trainer(tmp_path / rows, route_imitation=1.0, route_rows=rows, horizon=(8, 40))
        assert route_imitation_of(t).rows == rows
        seek = lambda obs, goal: np.clip(goal[:2] - obs[:2] - 0.5 * obs[2:4], -1.0, 1.0)  # noqa: E731
        t.collector.set_actors(([seek, lambda obs, goal: goal[:2].copy()], lambda obs, goal: obs[:2].copy()))
        batch = t.collector.rollout()  # scripted level 0, 8 actions of 0.2 m: some of the route's hops fall short
        t.store(batch)
        route = batch["route"]
        kept = route if rows == "all" else route[route["reached"]]
        assert 0 < kept.shape[0] and (rows == "all" or kept.shape[0] < route.shape[0])  # "reached" drops some
        rb = route_imitation_of(t).buffer
        stored = rb.storage.get(torch.arange(len(rb)))
        assert torch.equal(stored["action"], kept["action"]) and torch.equal(stored["observation"], kept["observation"])
    for bad in ("some", "none", None):
        with pytest.raises(ValueError, match="RouteImitation: rows must be 'all' or 'reached'"):
            RouteImitation(weight=1.0, rows=bad)


def test_route_imitation_adds_its_hand_derived_term_to_the_actors_loss():
    torch.manual_seed(0)
    lvl = Level(1, obs_dim=3, goal_dim=2, action_low=[-2, -2], action_high=[2, 2], horizon=5)
    b = {"observation": torch.randn(4, 3), "goal": torch.randn(4, 2), "action": torch.rand(4, 2),
         ("next", "observation"): torch.randn(4, 3), ("next", "goal"): torch.randn(4, 2),
         ("next", "reward"): -torch.ones(4, 1), ("next", "no_bootstrap"): torch.zeros(4, 1, dtype=torch.bool)}
    obs, goal, target = torch.randn(3, 3), torch.randn(3, 2), torch.tensor([[1.0, 0.0], [0.0, -1.0], [0.5, 0.5]])
    kw = dict(q_bound=5, gamma=0.98, clip_target=True)
    losses = []
    for w in (0.0, 2.5):  # 0: HAC's loss, no extra term; 2.5: the route imitation's
        level = copy.deepcopy(lvl)
        loss = RouteImitationLoss(level.actor, level.critic, imitation=w, **kw) if w else HACLoss(level.actor,
                                                                                                  level.critic, **kw)
        learner = _Learner(loss, lr=1e-3)
        assert learner.extra_keys == (["observation", "goal", "action"] if w else [])
        with torch.no_grad():
            out = level.actor.module(obs, goal)  # before the update: the actor step reads it so
        if w:  # the term itself, both ways: tensors (the fast path's) and a TensorDict of rows (the reference's)
            expected = 2.5 * float(((out - target) ** 2).sum(-1).mean())  # w * mean over rows of the squared distance
            rows = TensorDict({"observation": obs, "goal": goal, "action": target}, [3])
            with torch.no_grad():
                terms = [float(loss.extra_actor_loss(level.actor.module, obs, goal, target)), float(loss.loss_imitation(rows))]
            assert terms == pytest.approx([expected, expected], rel=1e-6)
        losses.append(float(learner.update_tensors(b, (obs, goal, target) if w else None)[1]))
    assert losses[1] - losses[0] == pytest.approx(expected, rel=1e-5)
    with pytest.raises(ValueError, match="RouteImitationLoss: imitation must be > 0"):
        RouteImitationLoss(lvl.actor, lvl.critic, imitation=0.0, **kw)


def test_route_imitation_needs_goal_returns(tmp_path):
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hacx", levels=2, horizon=5), env.hierarchy_spec)
    for extensions in ([Returns(lookahead=2.0), RouteImitation(weight=1.0)], [RouteImitation(weight=1.0)]):
        with pytest.raises(ValueError, match="RouteImitation: needs the goal return's route rows"):
            Trainer(env, agent, TrainerConfig(progress=False), run_dir=str(tmp_path), extensions=extensions)
    for value in (-1.0, 0.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="RouteImitation: weight must be a finite number > 0"):
            RouteImitation(weight=value)
