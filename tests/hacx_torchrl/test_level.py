"""Levels and hierarchies: shapes, bounds, the numpy fast path, presets and config errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import hacx_envs
from hacx_torchrl import BoundedCritic, GoalActor, Hierarchy, HierarchyConfig, preset
from toy import line_spec


def test_actor_respects_bounds_and_offset():
    torch.manual_seed(0)
    actor = GoalActor(obs_dim=3, goal_dim=2, action_low=[0.0, -4.0], action_high=[1.0, 2.0])
    with torch.no_grad():
        for p in actor.net.parameters():
            p.mul_(1000)
    a = actor(torch.randn(256, 3) * 10, torch.randn(256, 2) * 10)
    assert (a[:, 0] >= 0).all() and (a[:, 0] <= 1).all() and (a[:, 1] >= -4).all() and (a[:, 1] <= 2).all()
    assert a[:, 1].min() < -3.9 and a[:, 1].max() > 1.9  # saturates at both ends: tanh * half + offset


def test_numpy_snapshot_matches_torch():
    torch.manual_seed(0)
    actor = GoalActor(obs_dim=5, goal_dim=3, action_low=[-2] * 4, action_high=[1] * 4)
    with torch.no_grad():
        for p in actor.net.parameters():
            p.normal_()
    s, g = np.random.randn(5), np.random.randn(3)
    fast = actor.numpy_snapshot()(s, g)
    ref = actor(torch.tensor(s, dtype=torch.float32), torch.tensor(g, dtype=torch.float32)).detach().numpy()
    np.testing.assert_allclose(fast, ref, rtol=1e-4, atol=1e-5)


def test_input_scale_divides_the_input_in_torch_and_in_the_numpy_snapshot():
    from hacx_torchrl.level import BoundedCritic

    torch.manual_seed(0)
    scale = np.array([200.0, 50.0, 1.0, 4.0, 2.0])
    scaled = GoalActor(obs_dim=3, goal_dim=2, action_low=[-1] * 2, action_high=[1] * 2, input_scale=scale)
    raw = GoalActor(obs_dim=3, goal_dim=2, action_low=[-1] * 2, action_high=[1] * 2)
    raw.load_state_dict(scaled.state_dict())  # the divisor is not a saved weight: old checkpoints still load
    with torch.no_grad():
        first = next(m for m in raw.net.modules() if isinstance(m, torch.nn.Linear))
        first.weight.div_(torch.as_tensor(scale, dtype=torch.float32))  # W (x / c) == (W / c) x
    s, g = np.array([150.0, -30.0, 0.5]), np.array([8.0, -3.0])
    ts, tg = torch.tensor(s, dtype=torch.float32), torch.tensor(g, dtype=torch.float32)
    ref = raw(ts, tg).detach().numpy()
    np.testing.assert_allclose(scaled(ts, tg).detach().numpy(), ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(scaled.numpy_snapshot()(s, g), ref, rtol=1e-4, atol=1e-5)
    assert not np.allclose(GoalActor(3, 2, [-1] * 2, [1] * 2).numpy_snapshot()(s, g), ref)  # raw input differs
    critic = BoundedCritic(3, 2, 2, q_bound=10, input_scale=np.r_[scale, 1.0, 1.0])
    assert torch.equal(critic.in_scale, torch.tensor([200.0, 50.0, 1.0, 4.0, 2.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="input_scale needs 5 values > 0"):
        GoalActor(3, 2, [-1] * 2, [1] * 2, input_scale=[1.0] * 4)


def test_hierarchy_input_scale_bounds_scales_every_network_by_the_task_bounds():
    spec = hacx_envs.load("point", "open_field").task.hierarchy_spec  # a 450 m field: +-225 m
    agent = Hierarchy(preset("hacx", levels=2, input_scale="bounds"), spec)
    low, top = agent.levels
    pos = [225.0, 225.0, 1.0, 1.0]
    assert low.actor.module.in_scale.tolist() == pos + [225.0, 225.0]  # state, subgoal
    assert low.critic.module.in_scale.tolist() == pos + [225.0, 225.0, 1.0, 1.0]  # + primitive action
    assert top.critic.module.in_scale.tolist() == pos + [225.0, 225.0, 225.0, 225.0]  # + subgoal action
    assert top.explore_actor.module.in_scale.tolist() == pos  # pi_e: state only
    assert top.explore_critic.module.in_scale.tolist() == pos + [225.0, 225.0]
    assert Hierarchy(preset("hacx", levels=2), spec).levels[0].actor.module.in_scale is None  # default: HAC's raw
    low, top = Hierarchy(preset("hacx", levels=2, input_scale="state"), spec).levels  # the state only
    assert low.critic.module.in_scale.tolist() == pos + [1.0, 1.0, 1.0, 1.0]
    assert top.critic.module.in_scale.tolist() == pos + [1.0] * 4 and top.explore_critic.module.in_scale.tolist() == pos + [1.0] * 2
    low, top = Hierarchy(preset("hacx", levels=2, input_scale="upper"), spec).levels  # bounds but level 0's goal
    assert low.actor.module.in_scale.tolist() == pos + [1.0, 1.0] and low.critic.module.in_scale.tolist() == pos + [1.0] * 4
    assert top.critic.module.in_scale.tolist() == pos + [225.0] * 4
    # levels: level i's goal and subgoal action in units of H_0 * ... * H_{i-1}, capped by the bounds
    levels = Hierarchy(preset("hacx", levels=4, horizon=10, input_scale="levels"), spec).levels
    assert levels[0].critic.module.in_scale.tolist() == pos + [1.0] * 4
    assert levels[1].critic.module.in_scale.tolist() == pos + [10.0] * 4
    assert levels[2].actor.module.in_scale.tolist() == pos + [100.0] * 2
    assert levels[3].critic.module.in_scale.tolist() == pos + [225.0] * 4
    assert levels[3].explore_critic.module.in_scale.tolist() == pos + [225.0] * 2
    mixed = Hierarchy(preset("hac", levels=3, horizon=[4, 5, 6], input_scale="levels"), spec).levels
    assert mixed[2].critic.module.in_scale.tolist() == pos + [20.0] * 4  # 4 * 5: the actions below level 2


def test_goal_projection_feeds_the_goal_as_an_offset_in_torch_and_in_the_numpy_snapshot():
    from hacx_torchrl.level import BoundedCritic

    torch.manual_seed(0)
    mat = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 2.0]])  # goal space = (s0, 2 s2 + 1)
    off = np.array([0.0, 1.0])
    rel = GoalActor(3, 2, [-1] * 2, [1] * 2, goal_projection=(mat, off))
    ab = GoalActor(3, 2, [-1] * 2, [1] * 2)
    ab.load_state_dict(rel.state_dict())  # the projection is not a saved weight
    s, g = np.array([150.0, -30.0, 0.5]), np.array([152.0, 4.0])
    offset = np.array([152.0 - 150.0, 4.0 - (2 * 0.5 + 1)])  # g - (s P + c), by hand
    ts = torch.tensor(s, dtype=torch.float32)
    ref = ab(ts, torch.tensor(offset, dtype=torch.float32)).detach().numpy()
    np.testing.assert_allclose(rel(ts, torch.tensor(g, dtype=torch.float32)).detach().numpy(), ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(rel.numpy_snapshot()(s, g), ref, rtol=1e-4, atol=1e-5)
    critic = BoundedCritic(3, 2, 2, q_bound=10, goal_projection=(mat, off), action_projection=(mat, off))
    plain = BoundedCritic(3, 2, 2, q_bound=10)
    plain.load_state_dict(critic.state_dict())
    a = np.array([149.0, 5.0])
    q = critic(ts, torch.tensor(g, dtype=torch.float32), torch.tensor(a, dtype=torch.float32))
    q_ref = plain(ts, torch.tensor(offset, dtype=torch.float32), torch.tensor(a - [150.0, 2.0], dtype=torch.float32))
    assert torch.allclose(q, q_ref)
    with pytest.raises(ValueError, match=r"goal_proj needs a \[3, 2\] matrix"):
        GoalActor(3, 2, [-1] * 2, [1] * 2, goal_projection=(mat.T, off))


def test_hierarchy_goal_input_relative_projects_every_goal_and_subgoal_action():
    spec = hacx_envs.load("point", "open_field").task.hierarchy_spec  # state (x, y, vx, vy), goals (x, y)
    agent = Hierarchy(preset("hacx", levels=2, goal_input="relative"), spec)
    low, top = agent.levels
    xy = [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]]
    for net in (low.actor, low.critic, top.actor, top.critic):
        assert net.module.goal_proj.tolist() == xy and net.module.goal_proj_offset.tolist() == [0.0, 0.0]
    assert low.critic.module.action_proj is None  # primitive actions stay as they are
    assert top.critic.module.action_proj.tolist() == xy and top.explore_critic.module.action_proj.tolist() == xy
    assert top.explore_actor.module.goal_proj is None  # pi_e reads no goal
    assert Hierarchy(preset("hacx", levels=2), spec).levels[0].actor.module.goal_proj is None  # default: HAC's


def test_action_range_proposes_around_the_state_in_torch_and_in_the_numpy_snapshot():
    # P takes (x, y) of a 3-d state, r = (1, 2); the output layer gives tanh = 0.5, so
    # a = clamp((x, y) + (0.5, 1.0), -10, 10): at (9.8, -9.5) that is (10, -8.5).
    proj = (np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), np.zeros(2), np.array([1.0, 2.0]))
    actor = GoalActor(obs_dim=3, goal_dim=2, action_low=[-10, -10], action_high=[10, 10], action_range=proj)
    last = [m for m in actor.net.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(math.atanh(0.5))
    s = np.array([[9.8, -9.5, 3.0], [0.0, 1.0, -7.0]])
    want = np.array([[10.0, -8.5], [0.5, 2.0]])
    got = actor(torch.tensor(s, dtype=torch.float32), torch.zeros(2, 2)).detach().numpy()
    np.testing.assert_allclose(got, want, atol=1e-5)
    np.testing.assert_allclose(actor.numpy_snapshot()(s, np.zeros((2, 2))), want, atol=1e-6)
    assert actor.action_range[2].tolist() == [1.0, 2.0]
    # its box: (x, y) +- (1, 2), clipped to [-10, 10]
    low, high = actor.box(torch.tensor(s, dtype=torch.float32))
    np.testing.assert_allclose(low.numpy(), [[8.8, -10.0], [-1.0, -1.0]], atol=1e-5)
    np.testing.assert_allclose(high.numpy(), [[10.0, -7.5], [1.0, 3.0]], atol=1e-5)
    anywhere = GoalActor(obs_dim=3, goal_dim=2, action_low=[-1, 0], action_high=[1, 4])
    assert [b.tolist() for b in anywhere.box(torch.zeros(2, 3))] == [[[-1, 0]] * 2, [[1, 4]] * 2]  # HAC's: the bounds
    with pytest.raises(ValueError, match="half-widths > 0"):
        GoalActor(obs_dim=3, goal_dim=2, action_low=[-10, -10], action_high=[10, 10], action_range=(*proj[:2], [1.0, 0.0]))


def test_hierarchy_subgoal_range_boxes_the_levels_above_0():
    spec = line_spec()
    agent = Hierarchy(HierarchyConfig(levels=3, subgoal_range=[0.5, None], exploration=["none", "none", "rnd"]), spec)
    assert agent.levels[0].action_range is None and agent.levels[2].action_range is None  # None: anywhere
    P, c, r = agent.levels[1].action_range
    assert (P.tolist(), c.tolist(), r.tolist()) == ([[1.0]], [0.0], [0.5])
    s = torch.tensor([[4.0], [-9.9]])
    a = agent.levels[1].actor(TensorDict({"observation": s, "goal": torch.zeros(2, 1)}, [2]))["action"]
    assert ((a - s).abs() <= 0.5 + 1e-6).all() and (a >= -10).all()


def test_goal_free_actor_ignores_goal():
    actor = GoalActor(obs_dim=4, goal_dim=0, action_low=[-1, -1], action_high=[1, 1])
    s = torch.randn(2, 4)
    torch.testing.assert_close(actor(s, torch.randn(2, 7)), actor(s, None))
    snap = actor.numpy_snapshot()
    np.testing.assert_allclose(snap(s[0].numpy().astype(float), np.ones(3)), snap(s[0].numpy().astype(float), None))


def test_hierarchy_dims_from_spec():
    spec = hacx_envs.load("ant", "four_rooms").task.hierarchy_spec
    agent = Hierarchy(preset("hacx"), spec)
    assert agent.num_levels == 4
    assert [lvl.goal_dim for lvl in agent.levels] == [5, 5, 5, 2]
    assert [lvl.action_dim for lvl in agent.levels] == [8, 5, 5, 5]
    assert [lvl.has_explorer for lvl in agent.levels] == [False, False, False, True]
    assert [lvl.noise for lvl in agent.levels] == [0.1, 0.2, 0.3, 0.4]  # grows with the level


def test_presets():
    assert preset("hac").levels == 4 and not preset("hac").explores
    assert preset("rnd").levels == 1 and preset("rnd").explores
    assert preset("chac").curious == [True] * 4 and preset("chac").eta == 0.5
    assert preset("hacx").tau == 0.6
    spec = hacx_envs.load("point", "reacher").task.hierarchy_spec
    flat = Hierarchy(preset("rnd"), spec)
    assert flat.levels[0].q_bound == pytest.approx(50.0)  # 1 / (1 - 0.98) for a flat agent


def test_hierarchy_forward_is_greedy_top_down():
    spec = hacx_envs.load("point", "reacher").task.hierarchy_spec
    agent = Hierarchy(preset("hac", levels=3), spec)
    from tensordict import TensorDict

    td = TensorDict({"observation": torch.zeros(4, 4), "desired_goal": torch.ones(4, 2)}, [4])
    a = agent(td)["action"]
    assert a.shape == (4, 2) and (a.abs() <= 1).all()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(levels=0), "levels"),
        (dict(horizon=0), "horizon"),
        (dict(horizon=[5, 5]), "horizon"),
        (dict(exploration="bogus"), "exploration"),
        (dict(exploration=["rnd", "none", "none"]), "exploration"),
        (dict(tau=1.5), "tau"),
        (dict(noise=-0.1), "noise"),
        (dict(explore_critic="tanh"), "explore_critic"),
        (dict(input_scale="minmax"), "input_scale"),
        (dict(goal_input="egocentric"), "goal_input"),
        (dict(subgoal_range=[1.0]), "subgoal_range"),  # 3 levels: 2 values (levels 1 and 2)
        (dict(subgoal_range=[1.0, 0.0]), "subgoal_range"),
        (dict(subgoal_range=4.0), "subgoal_range"),
    ],
)
def test_config_errors_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        HierarchyConfig(**{"levels": 3, **kwargs}).validate()


def test_unknown_preset():
    with pytest.raises(ValueError, match="allowed values"):
        preset("bogus")


def test_a_sigmoid_critic_at_its_floor_passes_no_gradient_and_a_linear_one_does():
    # pi_e's critic once every target is -H: the sigmoid output is pinned at the floor, so
    # neither the actor (dQ/da) nor the critic's own weights can learn from a rare new state.
    from hacx_torchrl.level import BoundedCritic

    torch.manual_seed(0)
    sig = BoundedCritic(obs_dim=4, goal_dim=0, action_dim=2, q_bound=10)
    lin = BoundedCritic(obs_dim=4, goal_dim=0, action_dim=2, q_bound=10, output="linear")
    lin.net.load_state_dict(sig.net.state_dict())
    with torch.no_grad():
        list(sig.net.modules())[-1].bias.add_(20.0)  # sigmoid(x + 20 + offset) ~ 1: Q ~ -10
        list(lin.net.modules())[-1].bias.add_(-10.0 + 0.067)  # the same -10 without the sigmoid
    obs, act = torch.randn(16, 4), torch.randn(16, 2, requires_grad=True)
    q_sig, q_lin = sig(obs, act), lin(obs, act)
    assert torch.allclose(q_sig, torch.full_like(q_sig, -10.0), atol=1e-3) and (q_lin - q_sig).abs().max() < 1.0
    (g_sig,) = torch.autograd.grad(q_sig.sum(), act)
    (g_lin,) = torch.autograd.grad(q_lin.sum(), act)
    assert g_sig.norm() < 1e-4 * g_lin.norm() and g_lin.norm() > 0
    with pytest.raises(ValueError, match="output"):
        BoundedCritic(obs_dim=4, goal_dim=0, action_dim=2, q_bound=10, output="tanh")
