"""HACLoss: no target networks, hand-computed TD(0) targets, clipping, no-bootstrap rows, gradients."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from hacx_torchrl import HACLoss, Level


def batch(n=6, od=3, gd=2, ad=2, reward=None, nb=None):
    return TensorDict(
        {
            "observation": torch.randn(n, od), "goal": torch.randn(n, gd), "action": torch.rand(n, ad) * 2 - 1,
            "next": {
                "observation": torch.randn(n, od), "goal": torch.randn(n, gd),
                "reward": -torch.ones(n, 1) if reward is None else reward,
                "no_bootstrap": torch.zeros(n, 1, dtype=torch.bool) if nb is None else nb,
            },
        },
        [n],
    )


def train_actor(lvl, critic, start, b, **kw):
    """The actor's output on ``b`` after 200 Adam steps (lr 1e-2) of ``HACLoss(**kw).loss_actor`` from ``start``."""
    lvl.actor.load_state_dict(start)
    loss = HACLoss(lvl.actor, critic, q_bound=5, **kw)
    opt = torch.optim.Adam(lvl.actor.parameters(), lr=1e-2)
    for _ in range(200):
        opt.zero_grad()
        loss.loss_actor(b)[0].backward()
        opt.step()
    return lvl.actor.module(b["observation"], b["goal"])


@pytest.fixture
def level():
    torch.manual_seed(0)
    return Level(0, obs_dim=3, goal_dim=2, action_low=[-1, -1], action_high=[1, 1], horizon=5)


def test_no_target_parameters(level):
    loss = HACLoss(level.actor, level.critic, q_bound=5)
    names = [n for n, _ in loss.named_parameters()] + [n for n, _ in loss.named_buffers()]
    assert not any("target" in n for n in names)
    # the "target" params the estimator uses are the live ones (same storage)
    live = {p.data_ptr() for p in level.critic.parameters()}
    target = list(loss.target_value_network_params.values(True, True))
    assert target and all(t.data_ptr() in live for t in target)


def test_target_matches_hand_computed_td0(level):
    torch.manual_seed(1)
    b = batch()
    loss = HACLoss(level.actor, level.critic, q_bound=5, gamma=0.98)
    with torch.no_grad():
        nxt = b["next"]
        a2 = level.actor.module(nxt["observation"], nxt["goal"])
        q2 = level.critic.module(nxt["observation"], nxt["goal"], a2)
    expected = (b["next", "reward"] + 0.98 * q2).clamp(-5, 0).squeeze(-1)
    torch.testing.assert_close(loss.target(b), expected)


def test_no_bootstrap_rows_target_equals_reward(level):
    nb = torch.tensor([[True], [False], [True], [False], [True], [True]])
    r = torch.tensor([[0.0], [-1.0], [-5.0], [-1.0], [0.0], [-5.0]])
    b = batch(reward=r, nb=nb)
    t = HACLoss(level.actor, level.critic, q_bound=5).target(b)
    assert t[nb.squeeze(-1)].tolist() == [0.0, -5.0, 0.0, -5.0]
    assert (t[~nb.squeeze(-1)] < -1.0).all()  # bootstrapped: -1 + 0.98 * Q(s', pi(s')) with Q < 0


def test_target_clipped_to_minus_H(level):
    b = batch(reward=torch.full((6, 1), -7.0))  # below -H on purpose
    loss = HACLoss(level.actor, level.critic, q_bound=5)
    t = loss.target(b)
    assert (t >= -5).all() and (t <= 0).all() and (t == -5).all()
    unclipped = HACLoss(level.actor, level.critic, q_bound=5, clip_target=False).target(b)
    assert (unclipped < -7).all()


def test_gradients_reach_actor_and_critic(level):
    loss = HACLoss(level.actor, level.critic, q_bound=5)
    out = loss(batch())
    (out["loss_actor"] + out["loss_value"]).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in level.actor.parameters())
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in level.critic.parameters())


def test_actor_loss_does_not_move_critic(level):
    loss = HACLoss(level.actor, level.critic, q_bound=5)
    loss_actor, _ = loss.loss_actor(batch())
    loss_actor.backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in level.critic.parameters())


def test_initial_q_and_bounds(level):
    b = batch(n=64)
    q = level.critic(level.actor(b.clone()))["state_action_value"]
    assert torch.allclose(q, torch.full_like(q, -0.067), atol=5e-3)
    big = level.critic.module(torch.randn(64, 3) * 100, torch.randn(64, 2) * 100, torch.randn(64, 2) * 100)
    assert (big <= 0).all() and (big >= -5).all()


def test_action_l2_adds_hers_penalty_on_the_normalised_action():
    # Bounds [-1, 3] x [0, 4]: centre (1, 2), half range (2, 2). The penalty is
    # action_l2 * mean over rows and dimensions of ((a - centre) / half_range) ** 2.
    torch.manual_seed(0)
    lvl = Level(0, obs_dim=3, goal_dim=2, action_low=[-1, 0], action_high=[3, 4], horizon=5)
    b = batch()
    with torch.no_grad():
        a = lvl.actor.module(b["observation"], b["goal"])
    expected = 0.5 * (((a - torch.tensor([1.0, 2.0])) / 2.0) ** 2).mean()
    plain, _ = HACLoss(lvl.actor, lvl.critic, q_bound=5).loss_actor(b)
    loss = HACLoss(lvl.actor, lvl.critic, q_bound=5, action_l2=0.5, action_bounds=(lvl.action_low, lvl.action_high))
    penalised, _ = loss.loss_actor(b)
    torch.testing.assert_close(penalised - plain, expected)


def test_action_l2_pulls_a_saturated_actor_back_where_the_critic_is_flat():
    # A critic with no action gradient (zeroed last layer: Q = const) gives the actor
    # nothing to follow; the penalty alone moves its actions towards the bounds' centre.
    torch.manual_seed(0)
    lvl = Level(0, obs_dim=3, goal_dim=2, action_low=[-1, -1], action_high=[1, 1], horizon=5)
    with torch.no_grad():
        lvl.actor.module.net[-1].bias.fill_(3.0)  # tanh(3) = 0.995: at the bound
        lvl.critic.module.net[-1].weight.zero_()
    b = batch(n=32)
    loss = HACLoss(lvl.actor, lvl.critic, q_bound=5, action_l2=1.0)
    opt = torch.optim.Adam(lvl.actor.parameters(), lr=1e-2)
    before = lvl.actor.module(b["observation"], b["goal"]).abs().mean()
    for _ in range(100):
        opt.zero_grad()
        loss.loss_actor(b)[0].backward()
        opt.step()
    after = lvl.actor.module(b["observation"], b["goal"]).abs().mean()
    assert before > 0.99 and after < 0.5
    opt.zero_grad()
    HACLoss(lvl.actor, lvl.critic, q_bound=5).loss_actor(b)[0].backward()  # without it: no gradient at all
    assert all(p.grad is None or p.grad.abs().max() == 0 for p in lvl.actor.parameters())


def test_preact_l2_adds_the_penalty_on_the_tanh_argument():
    # The penalty is preact_l2 * mean over rows and dimensions of z ** 2, z = MLP(s, g), the
    # tanh's argument, whatever the bounds.
    torch.manual_seed(0)
    lvl = Level(0, obs_dim=3, goal_dim=2, action_low=[-1, 0], action_high=[3, 4], horizon=5)
    b = batch()
    with torch.no_grad():
        z = lvl.actor.module.net(torch.cat([b["observation"], b["goal"]], -1))
        assert torch.allclose(torch.tanh(z) * 2 + torch.tensor([1.0, 2.0]), lvl.actor.module(b["observation"], b["goal"]))
    plain, _ = HACLoss(lvl.actor, lvl.critic, q_bound=5).loss_actor(b)
    penalised, _ = HACLoss(lvl.actor, lvl.critic, q_bound=5, preact_l2=0.3).loss_actor(b)
    torch.testing.assert_close(penalised - plain, 0.3 * (z ** 2).mean())


def test_preact_l2_pulls_back_a_saturated_actor_against_the_critic_where_action_l2_cannot():
    # A critic that rises with the action (Q = sum(a) - 5: slope 1 per component) pushes a tanh
    # actor to its upper bound. Through the tanh both the critic's pull and HER's penalty scale
    # with tanh'(z), so a penalty weaker than the critic's slope never wins, at any saturation;
    # the tanh-argument penalty's gradient 2 z does not shrink, and wins once z is large.
    from tensordict.nn import TensorDictModule

    class Rising(torch.nn.Module):
        def forward(self, observation, goal, action):
            return action.sum(-1, keepdim=True) - 5.0

    torch.manual_seed(0)
    lvl = Level(0, obs_dim=3, goal_dim=2, action_low=[-1, -1], action_high=[1, 1], horizon=5)
    critic = TensorDictModule(Rising(), ["observation", "goal", "action"], ["state_action_value"])
    with torch.no_grad():
        lvl.actor.module.net[-1].bias.fill_(8.0)  # tanh'(8) = 4.5e-7: deep in the tail
    start = {k: v.clone() for k, v in lvl.actor.state_dict().items()}
    b = batch(n=32)

    def train(**kw):
        return train_actor(lvl, critic, start, b, **kw).mean().item()

    assert train(action_l2=0.5) > 0.999  # per component: -1 + 0.5 a < 0, outwards
    assert train(preact_l2=0.3) < 0.9  # balance where sech(z) ** 2 = 0.3 z: z about 1.1


def test_target_margin_keeps_clipped_targets_off_minus_H(level):
    b = batch(reward=torch.full((6, 1), -7.0))  # below -H on purpose: every target at the floor
    loss = HACLoss(level.actor, level.critic, q_bound=5, target_margin=0.1)
    assert loss.target_bounds == (-4.5, 0.0)
    assert (loss.target(b) == -4.5).all()  # -(1 - 0.1) * 5
    b0 = batch(reward=torch.zeros(6, 1), nb=torch.ones(6, 1, dtype=torch.bool))
    assert (loss.target(b0) == 0).all()  # the top of the range is unchanged
    no_clip = HACLoss(level.actor, level.critic, q_bound=5, clip_target=False, target_margin=0.1)
    assert no_clip.target_bounds == (-float("inf"), float("inf")) and (no_clip.target(b) < -7).all()


def test_two_heads_regress_each_on_the_target_of_their_minimum():
    # Target r + gamma * min(Q1, Q2)(s', pi(s')); the loss is the sum over heads of each
    # head's MSE to that target, so both heads learn (TD3's clipped double-Q).
    torch.manual_seed(0)
    lvl = Level(1, obs_dim=3, goal_dim=2, action_low=[-1, -1], action_high=[1, 1], horizon=5, critic_heads=2)
    critic = lvl.critic.module
    b = batch(n=8)
    with torch.no_grad():
        a_next = lvl.actor.module(b["next", "observation"], b["next", "goal"])
        q_next = critic.head_values(b["next", "observation"], b["next", "goal"], a_next).amin(-1)
        target = (-1 + 0.98 * q_next).clamp(-5, 0)
        heads = critic.head_values(b["observation"], b["goal"], b["action"])
    loss = HACLoss(lvl.actor, lvl.critic, q_bound=5)
    torch.testing.assert_close(loss.target(b), target)
    value, meta = loss.loss_value(b)
    torch.testing.assert_close(value, ((heads - target[:, None]) ** 2).mean(0).sum())
    torch.testing.assert_close(meta["pred_value"], heads.amin(-1))
    value.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in critic.parameters())  # every head


def test_actor_search_replaces_ddpg_by_the_pull_to_the_best_candidate_where_one_beats_the_actor():
    # Box [0, 4] (half range 2). Row 0 (observation 0): Q = -(a - 1.5) ** 2, acting at 0.2;
    # nearly every candidate beats it, and with 4,000 the best lies within ~2e-3 of 1.5: its
    # loss is the pull 0.5 * ((0.2 - 1.5) / 2) ** 2 = 0.21125, gradient 0.5 * 2 * (0.2 - 1.5) / 4
    # = -0.325. Row 1 (observation 1): Q = a, acting at the bound 4, which no candidate beats:
    # DDPG's -Q = -4, gradient -1. Mean over the 2 rows.
    from hacx_torchrl.level import GoalActor

    class Critic(torch.nn.Module):
        def forward(self, observation, goal, action):
            return torch.where(observation > 0, action, -(action - 1.5).pow(2))

    torch.manual_seed(0)
    actor = GoalActor(obs_dim=1, goal_dim=1, action_low=[0.0], action_high=[4.0])
    lvl = Level(1, obs_dim=1, goal_dim=1, action_low=[0.0], action_high=[4.0], horizon=5)
    loss = HACLoss(lvl.actor, lvl.critic, q_bound=5, actor_search=4000, search_weight=0.5)
    action = torch.tensor([[0.2], [4.0]], requires_grad=True)
    objective = loss.search_objective(actor, Critic(), [torch.tensor([[0.0], [1.0]]), torch.zeros(2, 1)], action)
    assert objective.item() == pytest.approx((0.21125 - 4.0) / 2, abs=2e-3)
    (grad,) = torch.autograd.grad(objective, action)
    assert grad[0, 0].item() == pytest.approx(-0.325 / 2, abs=2e-3) and grad[1, 0].item() == pytest.approx(-0.5)


def test_actor_search_moves_the_actor_off_a_local_maximum_that_ddpg_stays_on():
    # A critic with a small bump at a = -0.5 and a higher one at 0.6 (box [-1, 1]); the actor
    # starts on the small one. DDPG's gradient is ~0 there and keeps it; 32 candidates per row
    # find the higher bump and pull the actor over, where the critic's gradient takes it up.
    from tensordict.nn import TensorDictModule

    class TwoBumps(torch.nn.Module):
        def forward(self, observation, goal, action):
            return -5 + 2 * torch.exp(-((action + 0.5) / 0.2) ** 2) + 4 * torch.exp(-((action - 0.6) / 0.2) ** 2)

    torch.manual_seed(0)
    lvl = Level(1, obs_dim=3, goal_dim=2, action_low=[-1.0], action_high=[1.0], horizon=5)
    critic = TensorDictModule(TwoBumps(), ["observation", "goal", "action"], ["state_action_value"])
    with torch.no_grad():
        lvl.actor.module.net[-1].weight.zero_()
        lvl.actor.module.net[-1].bias.fill_(float(torch.atanh(torch.tensor(-0.5))))  # every row at -0.5
    start = {k: v.clone() for k, v in lvl.actor.state_dict().items()}
    b = batch(n=32, ad=1)

    def train(**kw):
        return train_actor(lvl, critic, start, b, **kw)

    assert (train() - -0.5).abs().max() < 0.05  # DDPG alone stays on the small bump
    assert (train(actor_search=32) - 0.6).abs().max() < 0.05  # the search finds the higher one


def test_bad_input():
    lvl = Level(0, obs_dim=1, goal_dim=1, action_low=[-1], action_high=[1], horizon=2)
    with pytest.raises(ValueError, match="q_bound"):
        HACLoss(lvl.actor, lvl.critic, q_bound=0)
    with pytest.raises(ValueError, match="gamma"):
        HACLoss(lvl.actor, lvl.critic, q_bound=2, gamma=1.5)
    with pytest.raises(ValueError, match="action_l2"):
        HACLoss(lvl.actor, lvl.critic, q_bound=2, action_l2=-1.0)
    with pytest.raises(ValueError, match="preact_l2"):
        HACLoss(lvl.actor, lvl.critic, q_bound=2, preact_l2=-1.0)
    for n in (-1, 1.5, True):
        with pytest.raises(ValueError, match="actor_search"):
            HACLoss(lvl.actor, lvl.critic, q_bound=2, actor_search=n)
    with pytest.raises(ValueError, match="search_weight"):
        HACLoss(lvl.actor, lvl.critic, q_bound=2, search_weight=float("nan"))
    for m in (-0.1, 1.0):
        with pytest.raises(ValueError, match="target_margin"):
            HACLoss(lvl.actor, lvl.critic, q_bound=2, target_margin=m)
    with pytest.raises(ValueError, match="horizon"):
        Level(0, obs_dim=1, goal_dim=1, action_low=[-1], action_high=[1], horizon=0)
