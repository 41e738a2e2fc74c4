"""Critic search (HierarchyConfig.policy_search): candidates, the argmax, its TD target, where it acts."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import hacx_envs
from hacx_torchrl import BoundedCritic, GoalActor, HACLoss, Hierarchy, Level, preset
from hacx_torchrl.goal_env import GoalEnv
from hacx_torchrl.policy_search import SearchPolicy, search_action, search_points


def test_search_points_are_halton_points_in_the_unit_box():
    p = search_points(8, 3)
    # base 2: 1/2, 1/4, 3/4, 1/8, 5/8, 3/8, 7/8, 1/16; base 5: k / 5 for k < 5, then 1/25 + k'/5
    np.testing.assert_allclose(p[:, 0], [0.5, 0.25, 0.75, 0.125, 0.625, 0.375, 0.875, 0.0625])
    np.testing.assert_allclose(p[:, 2], [0.2, 0.4, 0.6, 0.8, 0.04, 0.24, 0.44, 0.64])
    assert len({tuple(r) for r in search_points(256, 2)}) == 256 and ((p >= 0) & (p < 1)).all()
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="n must be an int >= 1"):
            search_points(bad, 2)
    with pytest.raises(ValueError, match="dim must be in"):
        search_points(4, 0)


def _centred_actor(centre):
    # an actor whose tanh argument is 0 everywhere: it proposes the middle of its bounds
    actor = GoalActor(obs_dim=2, goal_dim=2, action_low=[-4.0, -4.0], action_high=[4.0, 4.0])
    with torch.no_grad():
        for p in actor.net.parameters():
            p.zero_()
    assert actor(torch.zeros(1, 2), torch.zeros(1, 2)).tolist() == [centre]
    return actor


def test_search_action_picks_the_critics_best_candidate_or_the_actors_own():
    actor = _centred_actor([0.0, 0.0])
    target = torch.tensor([[3.0, -1.0], [0.1, 0.0]])  # row 1: the actor's own (0, 0) is nearest

    def critic(obs, goal, action):  # Q = -|a - target(row)|^2, target read from the goal input
        return -(action - goal).pow(2).sum(-1, keepdim=True)

    points = torch.as_tensor(search_points(64, 2), dtype=torch.float32)
    q, a = search_action(actor, critic, [torch.zeros(2, 2), target], points)
    cand = -4.0 + 8.0 * points.numpy()  # the points in the actor's box [-4, 4]^2
    best = cand[np.argmin(((cand - target[0].numpy()) ** 2).sum(-1))]
    np.testing.assert_allclose(a[0].numpy(), best, atol=1e-6)
    assert q[0].item() == pytest.approx(-((best - target[0].numpy()) ** 2).sum(), abs=1e-5)
    assert np.sqrt(((best - target[0].numpy()) ** 2).sum()) < 1.0  # 64 points: one within 1 m
    assert a[1].tolist() == [0.0, 0.0] and q[1].item() == pytest.approx(-0.01)  # the actor beats every point


def test_numpy_search_policy_matches_search_action_and_keeps_to_the_box():
    torch.manual_seed(0)
    proj = (np.eye(2), np.zeros(2))
    actor = GoalActor(obs_dim=2, goal_dim=2, action_low=[-10, -10], action_high=[10, 10],
                      action_range=(*proj, [2.0, 2.0]))
    critic = BoundedCritic(obs_dim=2, goal_dim=2, action_dim=2, q_bound=10, heads=2, goal_projection=proj,
                           action_projection=proj)
    with torch.no_grad():  # weights large enough that the candidates differ, small enough that no two tie
        for p in [*actor.parameters(), *critic.parameters()]:
            p.normal_(0, 0.3)
    points = search_points(32, 2)
    policy = SearchPolicy(actor.numpy_snapshot(), critic.numpy_snapshot(), points)
    rng = np.random.default_rng(0)
    for s, g in zip(rng.normal(0, 5, (6, 2)), rng.normal(0, 5, (6, 2))):
        _, want = search_action(actor, critic, [torch.tensor(s[None], dtype=torch.float32),
                                                torch.tensor(g[None], dtype=torch.float32)],
                                torch.as_tensor(points, dtype=torch.float32))
        got = policy(s, g)
        np.testing.assert_allclose(got, want[0].numpy(), atol=1e-4)
        assert (np.abs(got - np.clip(s, -10, 10)) <= 2.0 + 1e-9).all()  # within the box around the state


def _batch(n, seed):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        "observation": torch.randn(n, 2, generator=g), "goal": torch.randn(n, 2, generator=g),
        "action": torch.rand(n, 2, generator=g) * 8 - 4,
        "next": {"observation": torch.randn(n, 2, generator=g), "goal": torch.randn(n, 2, generator=g),
                 "reward": -torch.ones(n, 1), "no_bootstrap": torch.rand(n, 1, generator=g) < 0.25},
    }, [n])


def test_td_target_bootstraps_from_the_search_not_the_actor():
    torch.manual_seed(1)
    lvl = Level(1, obs_dim=2, goal_dim=2, action_low=[-4, -4], action_high=[4, 4], horizon=10)
    with torch.no_grad():  # a critic that is not flat, so the candidates differ
        for p in lvl.critic.parameters():
            p.normal_(0, 0.5)
    batch = _batch(16, 0)
    plain = HACLoss(lvl.actor, lvl.critic, q_bound=10).target(batch)
    searched = HACLoss(lvl.actor, lvl.critic, q_bound=10, policy_search=16).target(batch)
    # by hand: r + gamma * (1 - no_bootstrap) * max over the actor's action and the 16 points in [-4, 4]^2
    nxt = batch["next"]
    cand = [lvl.actor.module(nxt["observation"], nxt["goal"])] + [
        (-4 + 8 * torch.as_tensor(p, dtype=torch.float32)).expand(16, 2) for p in search_points(16, 2)]
    with torch.no_grad():
        q = torch.stack([lvl.critic.module(nxt["observation"], nxt["goal"], c)[:, 0] for c in cand], 0).amax(0)
    want = (-1 + 0.98 * (~nxt["no_bootstrap"][:, 0]) * q).clamp(-10, 0)
    torch.testing.assert_close(searched, want, rtol=1e-5, atol=1e-5)
    boot = ~nxt["no_bootstrap"][:, 0]
    assert (searched[boot] >= plain[boot] - 1e-6).all() and (searched[boot] > plain[boot] + 1e-3).any()
    torch.testing.assert_close(searched[~boot], plain[~boot])  # no bootstrap: -1 either way
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="policy_search must be an int >= 0"):
            HACLoss(lvl.actor, lvl.critic, q_bound=10, policy_search=bad)


def test_the_top_level_acts_by_the_search_in_the_collector_and_in_forward():
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hacx", levels=3, horizon=3, policy_search=24), env.hierarchy_spec)
    torch.manual_seed(2)
    with torch.no_grad():  # not flat, not saturated (ties would make the argmax ambiguous)
        for p in agent.levels[-1].critic.parameters():
            p.normal_(0, 0.1)
    actors, explorer = agent.numpy_actors()
    assert isinstance(actors[-1], SearchPolicy) and not isinstance(actors[1], SearchPolicy)
    assert not isinstance(explorer, SearchPolicy)  # pi_e keeps its actor
    assert agent.search_points.shape == (24, env.hierarchy_spec.subgoal.dim)
    spec = env.hierarchy_spec
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, spec.state_dim)
    g = rng.uniform(spec.end_goal.low, spec.end_goal.high)
    top = agent.levels[-1]
    own = top.actor.module(torch.tensor(s[None], dtype=torch.float32), torch.tensor(g[None], dtype=torch.float32))
    a = actors[-1](s, g)
    assert not np.allclose(a, own[0].detach().numpy(), atol=1e-3)  # this critic prefers another candidate
    td = TensorDict({"observation": torch.tensor(s[None], dtype=torch.float32),
                     "desired_goal": torch.tensor(g[None], dtype=torch.float32)}, [1])
    with torch.no_grad():  # forward's top level searches too (then the levels below act on its subgoal)
        sub = search_action(top.actor.module, top.critic.module, [td["observation"], td["desired_goal"]],
                            agent.search_points)[1]
        want = agent.levels[0].actor.module(td["observation"], agent.levels[1].actor.module(td["observation"], sub))
        np.testing.assert_allclose(agent(td)["action"].numpy(), want.numpy(), atol=1e-6)
    np.testing.assert_allclose(a, sub[0].numpy(), atol=1e-4)
    assert Hierarchy(preset("hac", levels=2), spec).search_points.numel() == 0  # HAC's: no search
    with pytest.raises(ValueError, match="policy_search must be an int >= 0"):
        preset("hac", levels=2, policy_search=-1)


@pytest.mark.parametrize("target, searched", [("actor", [0, 0, 0]), ("search", [0, 0, 8])])
def test_search_target_reaches_the_top_levels_pi_g_learner_only(tmp_path, target, searched):
    from hacx_torchrl.rnd import RNDCurriculum
    from hacx_torchrl.trainer import Trainer, TrainerConfig

    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hacx", levels=3, horizon=3, policy_search=8, search_target=target), env.hierarchy_spec)
    spec = env.hierarchy_spec.end_goal
    rnd = RNDCurriculum(input_low=spec.low, input_high=spec.high, seed=0)
    t = Trainer(env, agent, TrainerConfig(progress=False), run_dir=str(tmp_path), rnd=rnd)
    assert [lr.loss.policy_search for lr in t.learners] == searched and t.explorer.loss.policy_search == 0
    if target == "search":  # the learner's candidates are the collector's
        assert math.isclose(float(t.learners[-1].loss.search_points.sum()), float(agent.search_points.sum()))
    with pytest.raises(ValueError, match="search_target: allowed values are"):
        preset("hac", levels=2, search_target="critic")
