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


def test_preact_l2_pulls_back_a_saturated_actor_against_the_critic():
    # A critic that rises with the action (Q = sum(a) - 5: slope 1 per component) pushes a tanh
    # actor to its upper bound, the critic's pull scaling with tanh'(z); the tanh-argument
    # penalty's gradient 2 z does not shrink, and wins once z is large.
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

    assert train() > 0.999  # DDPG alone: outwards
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


def test_bad_input():
    lvl = Level(0, obs_dim=1, goal_dim=1, action_low=[-1], action_high=[1], horizon=2)
    with pytest.raises(ValueError, match="q_bound"):
        HACLoss(lvl.actor, lvl.critic, q_bound=0)
    with pytest.raises(ValueError, match="gamma"):
        HACLoss(lvl.actor, lvl.critic, q_bound=2, gamma=1.5)
    with pytest.raises(ValueError, match="preact_l2"):
        HACLoss(lvl.actor, lvl.critic, q_bound=2, preact_l2=-1.0)
    for m in (-0.1, 1.0):
        with pytest.raises(ValueError, match="target_margin"):
            HACLoss(lvl.actor, lvl.critic, q_bound=2, target_margin=m)
    with pytest.raises(ValueError, match="horizon"):
        Level(0, obs_dim=1, goal_dim=1, action_low=[-1], action_high=[1], horizon=0)
