"""The replay probes (hacx_torchrl.analysis.replay) on hand-built rows and a scripted collector."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from analysis_toys import HA, HG, constant_actor, line_agent, rows
from hacx_envs import layouts
from hacx_torchrl import TransitionType, level_key
from hacx_torchrl.analysis.replay import (actor_saturation, bootstrap_rows, candidate_search, critic_saturation,
                                          curiosity_bonus, explore_rows, hindsight_goal_stats, q_action_spread,
                                          q_by_distance, subgoal_distance)
from hacx_torchrl.curiosity import CuriosityReward
from test_collector import make


def test_hindsight_goal_stats_hand_counted():
    # threshold 0.5: goal 0.3 is met at start 0 (row 1), goal 1.0 is not (row 2), row 0 is not HG
    batch = rows(obs=[0, 0, 0, 1], goal=[3, 0.3, 1.0, 5], reward=[-1, 0, 0, -1], ttype=[HA, HG, HG, HG])
    for index in (0, 1):  # subgoal and end-goal spaces coincide on the line
        out = hindsight_goal_stats(line_agent(), index, batch)
        assert out == pytest.approx({"hindsight_goal_share": 3 / 4, "reached_share": 2 / 3, "met_at_start_share": 1 / 3})
    none = hindsight_goal_stats(line_agent(), 0, rows([0], [1], [-1], [HA]))
    assert none["hindsight_goal_share"] == 0 and np.isnan(none["met_at_start_share"])


def test_a_bottom_level_that_never_moves_has_every_hindsight_goal_met_at_start():
    col = make(bottom=lambda s, g: 0.0)  # level 0 stands still: its hindsight goals are its start
    batch = col.rollout()[level_key(0)]
    out = hindsight_goal_stats(col.agent, 0, batch)
    assert out["reached_share"] == 1.0 and out["met_at_start_share"] == 1.0
    moving = hindsight_goal_stats(make().agent, 0, make().rollout()[level_key(0)])  # 0.6 per step, threshold 0.5
    assert moving["met_at_start_share"] == 0.0


def test_actor_saturation_at_the_bounds_and_in_the_middle():
    agent = line_agent()
    batch = rows(obs=np.linspace(-2, 2, 8), goal=[1.0] * 8, reward=[-1] * 8, ttype=[HA] * 8)
    constant_actor(agent.levels[0], 20.0)  # tanh(20) = 1: at the upper bound everywhere
    assert actor_saturation(agent, 0, batch) == 1.0
    constant_actor(agent.levels[0], 0.0)  # tanh(0) = 0: the middle of [-1, 1]
    assert actor_saturation(agent, 0, batch) == 0.0
    with pytest.raises(ValueError, match="tol"):
        actor_saturation(agent, 0, batch, tol=0)
    with pytest.raises(ValueError, match="level index"):
        actor_saturation(agent, 2, batch)


def test_critic_saturation_reads_the_pre_sigmoid_output():
    agent = line_agent()
    batch = rows(obs=np.linspace(-2, 2, 8), goal=[1.0] * 8, reward=[-1] * 8, ttype=[HA] * 8)
    critic = agent.levels[0].critic.module
    last = list(critic.net.modules())[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(0.0)  # z = q_offset: a fresh critic's -0.067, on the sigmoid's slope
    out = critic_saturation(agent, 0, batch)
    assert out["saturated"] == 0.0 and out["z_median"] == pytest.approx(critic.q_offset, abs=1e-5)
    with torch.no_grad():
        last.bias.fill_(-30.0 - critic.q_offset)  # z = -30: Q = -H * sigmoid(-30) ~ 0, no gradient
    assert critic_saturation(agent, 0, batch) == {"saturated": 1.0, "z_median": pytest.approx(-30.0, abs=1e-4)}
    with torch.no_grad():
        last.weight[0, 0] = 1.0  # z now also depends on the first hidden unit: check against the forward pass
    q = critic(batch.get("observation"), batch.get("goal"), batch.get("action")).squeeze(-1)
    z = torch.logit(-q / critic.q_bound, eps=None)
    assert critic_saturation(agent, 0, batch)["saturated"] == pytest.approx(float((z.abs() > 8).float().mean()))
    linear = line_agent(levels=2, exploration=["none", "rnd"], explore_critic="linear")
    assert np.isnan(critic_saturation(linear, 1, batch.exclude("goal"), explore=True)["saturated"])


def test_q_action_spread_is_zero_for_an_action_blind_critic():
    agent = line_agent()
    batch = rows(obs=np.linspace(-2, 2, 16), goal=[1.0] * 16, reward=[-1] * 16, ttype=[HA] * 16)
    linears = [m for m in agent.levels[0].critic.module.net.modules() if isinstance(m, torch.nn.Linear)]
    first = linears[0]
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    with torch.no_grad():
        first.weight.normal_()  # make Q depend on its inputs strongly enough to see
        linears[-1].weight.normal_()  # (HAC's output layer starts at U(+-3e-3))
    assert q_action_spread(agent, 0, batch, generator=g)["q_action_std"] > 1e-3
    with torch.no_grad():
        first.weight[:, 2] = 0.0  # inputs (s, g, a): cut the action column
    out = q_action_spread(agent, 0, batch, generator=g)
    assert out["q_action_std"] == pytest.approx(0.0, abs=1e-6)
    assert out["q_greedy"] == pytest.approx(out["q_mean"], abs=1e-5)  # the action does not matter
    with pytest.raises(ValueError, match="exploration head"):
        q_action_spread(agent, 1, batch, explore=True)


class DistanceCritic(torch.nn.Module):
    """Q = -|subgoal - state| on the line: a critic that prefers subgoals in reach."""

    def forward(self, obs, goal, action):
        return -(action - obs).abs()


def test_q_by_distance_bins_the_critic_over_subgoals_around_the_state():
    agent = line_agent()
    agent.levels[1].critic.module = DistanceCritic()
    constant_actor(agent.levels[1], 20.0)  # the actor's own subgoal at the upper bound, 10
    batch = rows(obs=[0.0, 9.5], goal=[3.0] * 2, reward=[-1] * 2, ttype=[HA] * 2)
    out = q_by_distance(agent, 1, batch, radius=2.0, edges=[0, 0.5, 1.5, 2.5], points=5)  # offsets -2, -1, 0, 1, 2
    # state 0: Q -2, -1, 0, -1, -2; state 9.5: 11.5 and 10.5 are clipped to the bound 10 (Q -0.5)
    assert out["q_median"] == pytest.approx([0.0, -1.0, -2.0])
    assert out["q_mean"] == pytest.approx([0.0, (-1 - 1 - 1 - 0.5) / 4, (-2 - 2 - 2 - 0.5) / 4])
    assert out["best_distance"] == 0.0
    assert out["actor_distance"] == pytest.approx(np.median([10.0, 0.5]), abs=1e-4)
    assert math.isnan(q_by_distance(agent, 1, batch, radius=2.0, edges=[0, 0.5, 0.7], points=5)["q_median"][1])  # no grid point there
    for bad in ([1.0], [0.0, 2.0, 1.0], [-1.0, 1.0]):
        with pytest.raises(ValueError, match="edges"):
            q_by_distance(agent, 1, batch, radius=2.0, edges=bad)
    with pytest.raises(ValueError, match="radius"):
        q_by_distance(agent, 1, batch, radius=0.0, edges=[0, 1])
    with pytest.raises(ValueError, match="primitive actions"):
        q_by_distance(agent, 0, batch, radius=2.0, edges=[0, 1])


def test_curiosity_bonus_reads_the_bonus_without_moving_its_min_and_max():
    cur = CuriosityReward(obs_dim=2, action_dim=1, err_list_size=100)
    with pytest.raises(ValueError, match="no spread"):
        curiosity_bonus(cur, TensorDict({}, [0]))
    last = [m for m in cur.model.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()  # f(a, s) = 0: each row's error is mean(s'^2)
        cur.err_min.fill_(0.0)
        cur.err_max.fill_(4.0)
    nxt = torch.arange(5.0).unsqueeze(-1).repeat(1, 2)  # errors 0, 1, 4, 9, 16
    batch = TensorDict({"observation": torch.zeros(5, 2), "action": torch.zeros(5, 1), "next": {"observation": nxt}}, [5])
    out = curiosity_bonus(cur, batch)  # bonus (err - 0) / 4 - 1: -1, -0.75, 0, 1.25, 3
    assert out["bonus_mean"] == pytest.approx(0.5)
    assert out["at_floor"] == pytest.approx(0.2) and out["above_zero"] == pytest.approx(0.4)
    assert out["err_median"] == pytest.approx(4.0) and (out["err_min"], out["err_max"]) == (0.0, 4.0)
    assert (float(cur.err_max), int(cur.err_count)) == (4.0, 0)  # read only, though not frozen yet
    cur.bonus(batch)  # the training path still tracks them
    assert (float(cur.err_max), int(cur.err_count)) == (16.0, 5)


def test_subgoal_distance_of_hindsight_subgoals_and_of_the_actors_own():
    agent = line_agent()
    # states 0, 1, 2, 4 with stored subgoals 1.5, 0, 5, 4: hindsight-action rows 0 and 2 give 1.5 and 3
    batch = rows(obs=[0, 1, 2, 4], goal=[3.0] * 4, reward=[-1] * 4, ttype=[HA, HG, HA, HG])
    batch.set("action", torch.tensor([[1.5], [0.0], [5.0], [4.0]]))
    constant_actor(agent.levels[1], 20.0)  # tanh(20) = 1: every subgoal at the upper bound, 10
    out = subgoal_distance(agent, 1, batch)
    assert out["achieved"] == pytest.approx(2.25)  # median of 1.5 and 3
    assert out["greedy"] == pytest.approx(np.median([10, 9, 8, 6]), abs=1e-4)
    assert out["greedy_p90"] == pytest.approx(np.quantile([10, 9, 8, 6], 0.9), abs=1e-4)
    with pytest.raises(ValueError, match="primitive actions"):
        subgoal_distance(agent, 0, batch)


def test_explore_rows_bins_pi_es_rows_by_corridor_distance_and_both_reward_rules():
    from tensordict import TensorDict

    layout = layouts.spiral_maze()
    centres, along = layouts.corridor_cells(layout)
    # five hindsight-action rows ending at corridor cells 5, 5, 25, 45 and 45 m along, one penalty row
    picks = [int(np.abs(along - d).argmin()) for d in (5.0, 5.0, 25.0, 45.0, 45.0, 25.0)]
    nxt = torch.zeros(6, 4)
    nxt[:, :2] = torch.as_tensor(centres[picks], dtype=torch.float32)
    pen = int(TransitionType.SUBGOAL_TEST)
    rows = TensorDict({"transition_type": torch.tensor([HA, HA, HA, HA, HA, pen]),
                       "next": {"observation": nxt,
                                "exploration_reward": torch.tensor([[0.0], [-1.0], [-1.0], [0.0], [0.0], [0.0]])}}, [6])
    out = explore_rows(rows, lambda x: (x == nxt[3, :2]).all(-1), layout, bin=20.0)  # now: only the 45 m cell is new
    assert [r["start"] for r in out] == [0.0, 20.0, 40.0]
    assert [r["rows"] for r in out] == [2, 1, 2]  # the penalty row does not count
    assert [r["current_new"] for r in out] == [0.0, 0.0, 1.0]
    assert [r["stored_new"] for r in out] == [0.5, 0.0, 1.0]
    plain = rows.exclude(("next", "exploration_reward"))
    assert all(np.isnan(r["stored_new"]) for r in explore_rows(plain, lambda x: x[:, 0] > 1e9, layout))
    with pytest.raises(ValueError, match="bin"):
        explore_rows(rows, lambda x: x[:, 0] > 0, layout, bin=0.0)


def test_bootstrap_rows_reads_q_at_the_stored_the_greedy_and_the_next_greedy_action():
    # Level 1 on the line, H = 3: Q = -3 * sigmoid(2 a + q_offset) (action-only critic), and a
    # constant actor a = tanh(1) (bounds [-10, 10] on the line: a = 10 tanh(1)).
    agent = line_agent()
    level = agent.levels[1]
    constant_actor(level, 1.0)
    critic = level.critic.module
    critic.net = torch.nn.Linear(3, 1)  # inputs (s, g, a)
    with torch.no_grad():
        critic.net.weight.copy_(torch.tensor([[0.0, 0.0, 2.0]]))
        critic.net.bias.zero_()
    q = lambda a: -3.0 * torch.sigmoid(torch.tensor(2.0 * a + critic.q_offset)).item()  # noqa: E731
    greedy = 10.0 * math.tanh(1.0)
    col = lambda v: torch.tensor(v, dtype=torch.float32).reshape(-1, 1)  # noqa: E731
    batch = TensorDict({
        "observation": col([0, 1, 2]), "goal": col([5, 5, 1]), "action": col([-1.0, 0.5, 2.0]),
        "transition_type": torch.tensor([HA, HA, int(TransitionType.SUBGOAL_TEST)]),
        "next": {"observation": col([1, 2, 3]), "goal": col([5, 5, 1]), "reward": col([-1, -1, -3]),
                 "no_bootstrap": torch.tensor([[False], [False], [True]])}}, [3])
    out = {r["type"]: r for r in bootstrap_rows(agent, 1, batch)}
    assert set(out) == {"hindsight_action", "subgoal_test"}
    ha, st = out["hindsight_action"], out["subgoal_test"]
    assert ha["rows"] == 2 and st["rows"] == 1 and ha["no_bootstrap"] == 0 and st["no_bootstrap"] == 1
    assert ha["q_data"] == pytest.approx((q(-1.0) + q(0.5)) / 2, abs=1e-6)
    assert ha["q_greedy"] == pytest.approx(q(greedy), abs=1e-6) == st["q_greedy"]
    assert ha["q_next"] == pytest.approx(q(greedy), abs=1e-6) and np.isnan(st["q_next"])
    assert ha["target"] == pytest.approx(max(-1 + 0.98 * q(greedy), -3.0), abs=1e-6)
    assert st["target"] == -3.0 and st["reward"] == -3.0


def test_candidate_search_against_a_critic_rising_with_the_action():
    # Level 1 on the line: actions in [-10, 10], Q rising with a, a constant actor at
    # a = 10 tanh(1) = 7.62. One uniform candidate beats it with probability (10 - 7.62) / 20
    # = 0.119; the best of 512 does on every row, lies near 10 (|a - best| ~ 2.38) and is rated
    # Q(10). Q(10) - Q(7.62) < 1 here, so no row is beaten by more than 1.
    agent = line_agent()
    level = agent.levels[1]
    constant_actor(level, 1.0)
    critic = level.critic.module
    critic.net = torch.nn.Linear(3, 1)
    with torch.no_grad():
        critic.net.weight.copy_(torch.tensor([[0.0, 0.0, -0.2]]))  # -3 sigmoid(.): Q rises with a
        critic.net.bias.zero_()
    q = lambda a: -3.0 * torch.sigmoid(torch.tensor(-0.2 * a + critic.q_offset)).item()  # noqa: E731
    n = 4000
    batch = TensorDict({"observation": torch.zeros(n, 1), "goal": torch.zeros(n, 1)}, [n])
    g = torch.Generator().manual_seed(0)
    one = candidate_search(agent, 1, batch, candidates=1, generator=g)
    assert one["beaten"] == pytest.approx((10 - 10 * math.tanh(1.0)) / 20, abs=0.02)
    assert one["q_actor"] == pytest.approx(q(10 * math.tanh(1.0)), abs=1e-5)
    many = candidate_search(agent, 1, batch[:200], candidates=512, generator=g)
    assert many["beaten"] == 1.0 and many["beaten_by_1"] == 0.0
    assert many["distance"] == pytest.approx(10 - 10 * math.tanh(1.0), abs=0.1)
    assert many["q_best"] == pytest.approx(q(10.0), abs=1e-2)
    with pytest.raises(ValueError, match="candidates"):
        candidate_search(agent, 1, batch, candidates=0)
