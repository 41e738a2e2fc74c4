"""The diagnostics probes on hand-built rows, a scripted collector and the point robot."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import hacx_envs
from hacx_envs import layouts
from hacx_torchrl import GoalEnv, Hierarchy, HierarchyConfig, TransitionType, level_key, preset
from hacx_torchrl import HierarchicalCollector
from hacx_torchrl.curiosity import CuriosityReward
from hacx_torchrl.diagnostics import (actor_saturation, bootstrap_rows, candidate_search, attempt_novelty, critic_saturation, direction_reach, greedy_reach,
                                      corridor_subgoals, explore_rows, explore_subgoals, heading_by_position,
                                      hindsight_goal_stats, novelty_coverage,
                                      path_reach,
                                      q_action_spread, q_by_distance, curiosity_bonus, subgoal_distance, subgoal_walls, visited_frontier,
                                      walking_speed, waypoint_reach, ExperienceGraph, experience_reach)
from test_collector import make
from toy import line_spec

HA, HG = int(TransitionType.HINDSIGHT_ACTION), int(TransitionType.HINDSIGHT_GOAL)


def line_agent(levels=2, **kw):
    cfg = HierarchyConfig(levels=levels, horizon=3, noise=0.0, random_action_prob=0.0, **kw)
    return Hierarchy(cfg, line_spec())


def constant_actor(level, output_bias) -> None:
    """Zero the actor's last layer and set its bias: the same pre-tanh output for every input."""
    last = list(level.actor.module.net.modules())[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.as_tensor(output_bias, dtype=last.bias.dtype).expand_as(last.bias))


def rows(obs, goal, reward, ttype):
    n = len(obs)
    col = lambda v: torch.tensor(v, dtype=torch.float32).reshape(n, 1)  # noqa: E731
    return TensorDict({"observation": col(obs), "goal": col(goal), "action": torch.zeros(n, 1),
                       "transition_type": torch.tensor(ttype), "next": {"reward": col(reward)}}, [n])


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


def test_greedy_reach_on_the_point():
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hac", levels=2, horizon=10), env.hierarchy_spec)
    constant_actor(agent.levels[0], 0.0)  # zero force: the point stays where it starts
    still = greedy_reach(env, agent, [(3.0, 0.0)])[0]
    assert still["start_distance"] == pytest.approx(3.0)
    assert still["progress"] == pytest.approx(0.0, abs=1e-9) and still["reached"] == 0.0
    constant_actor(agent.levels[0], [20.0, 0.0])  # full force along +x
    east, west = greedy_reach(env, agent, [(3.0, 0.0), (-3.0, 0.0)], max_actions=2)
    assert east["progress"] > 1.0 and west["progress"] < -1.0  # ~1 m per action (docs/envs.md)
    assert greedy_reach(env, agent, [(1.0, 0.0)], trials=2)[0]["reached"] == 1.0
    with pytest.raises(ValueError, match="offset"):
        greedy_reach(env, agent, [(1.0, 0.0, 0.0)])


@pytest.mark.parametrize("speed", [1.0, 0.2])
def test_walking_speed_of_a_point_pushed_along_x(speed):
    env = GoalEnv(hacx_envs.load("point", "open_field", task_kwargs={"random": 0, "speed": speed}))
    agent = Hierarchy(preset("hac", levels=2, horizon=10), env.hierarchy_spec)
    constant_actor(agent.levels[0], [20.0, 0.0])  # full force along +x whatever the subgoal
    east, north, west, south = walking_speed(env, agent, 4, actions=12, warmup=4)
    assert [d["heading"] for d in (east, north, west, south)] == [0.0, 90.0, 180.0, 270.0]
    # at top speed the point covers `speed` m per action along x (docs/envs.md), none along y
    assert east["speed"] == pytest.approx(speed, rel=1e-3) and west["speed"] == pytest.approx(-speed, rel=1e-3)
    assert north["speed"] == pytest.approx(0.0, abs=1e-9) and north["lateral"] > 11 * speed
    with pytest.raises(ValueError, match="warmup"):
        walking_speed(env, agent, actions=5, warmup=5)
    with pytest.raises(ValueError, match="fewer than actions=5000"):
        walking_speed(env, agent, actions=5000)


def test_path_reach_tests_goals_along_the_path_and_evaluate_cycles_them():
    env = GoalEnv(hacx_envs.load("point", "four_rooms", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
    for lvl in agent.levels:
        constant_actor(lvl, 0.0)  # level 0: zero force, the point stays in the start region
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=20)
    seen = []
    col.on_step = lambda c: seen.append(tuple(c.goal_env.base_env.task.goal)) if c._steps == 1 else None
    goals = np.array([[-5.0, 0.0], [0.0, -5.0]])
    ep = col.evaluate(3, goals=goals)
    assert seen == [(-5.0, 0.0), (0.0, -5.0), (-5.0, 0.0)]  # episode j on goals[j % n]
    # the start region is [-5.5, -4.5]^2: the closest distance to (-5, 0) is 4.5 to 5.5 m
    assert 4.5 <= float(ep["closest_distance"][0]) <= 5.5 and not ep["success"].any()
    layout = env.base_env.task.layout
    col.evaluate(1)  # without goals=: the task draws its goal again
    assert len(seen) == 4 and (layout.goal.low <= seen[-1]).all() and (np.array(seen[-1]) <= layout.goal.high).all()
    near, far = path_reach(col, layout, [3.0, 1000.0], goals=2, tolerance=0.25,
                                 allowed=lambda p: p[:, 0] < 100)
    assert near["goals"] == 2 and near["success"] == 0.0
    # 3 m of 4-connected path from the start's centre: 2.3-3.3 m in a straight line, the start within 0.71 m
    assert 1.5 <= near["closest_distance"] <= 4.0
    assert far["goals"] == 0 and np.isnan(far["success"])
    assert path_reach(col, layout, [3.0], allowed=lambda p: p[:, 0] > 100)[0]["goals"] == 0
    with pytest.raises(ValueError, match="goals must be"):
        col.evaluate(1, goals=np.zeros(2))


def test_visited_frontier_is_the_path_distance_of_the_farthest_visited_cells():
    layout = layouts.spiral_maze()
    grid = layouts.occupancy_grid(layout, cell=0.5)
    dist = layouts.path_distances(grid, (layout.start.low + layout.start.high) / 2)

    def within(m):  # visits every cell up to m metres of path from the start
        return lambda p: np.array([dist[grid.index(x)] <= m for x in p])

    f = visited_frontier(layout, within(20.0))
    assert f["max"] == 20.0 and 15.0 < f["quantile"] < 20.0  # the corridor widens nowhere near the start
    assert f["cells"] == int((dist <= 20.0).sum())
    assert visited_frontier(layout, within(40.0))["max"] == 40.0
    none = visited_frontier(layout, lambda p: np.zeros(len(p), bool))
    assert none["cells"] == 0 and np.isnan(none["max"])
    with pytest.raises(ValueError, match="quantile"):
        visited_frontier(layout, within(1.0), quantile=2.0)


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


def test_subgoal_walls_counts_subgoals_inside_and_behind_a_wall():
    from types import SimpleNamespace

    env = GoalEnv(hacx_envs.load("point", "four_rooms", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
    constant_actor(agent.levels[1], 0.0)  # every subgoal at the centre of level 1's bounds, whatever the state
    n, dim = 4, env.hierarchy_spec.state_dim
    obs = torch.zeros(n, dim)
    obs[:, 0] = torch.tensor([-6.0, -4.0, 4.0, 6.0])  # x of the point's state; y = 0
    batch = TensorDict({"observation": obs, "goal": torch.zeros(n, env.hierarchy_spec.end_goal.dim),
                        "transition_type": torch.full((n,), HA)}, [n])
    with torch.no_grad():
        gx = float(agent.levels[1].actor.module(obs, batch["goal"])[0, 0])
    # a wall from gx - 3 to gx - 2 (any y) blocks the way from the two states left of it
    behind = SimpleNamespace(is_free=lambda xy: ~((xy[..., 0] > gx - 3) & (xy[..., 0] < gx - 2)))
    expect = float(np.mean(obs[:, 0].numpy() < gx - 3))
    assert 0 < expect < 1
    assert subgoal_walls(agent, 1, batch, behind) == pytest.approx({"inside": 0.0, "blocked": expect})
    on_it = SimpleNamespace(is_free=lambda xy: np.abs(xy[..., 0] - gx) > 0.1)
    assert subgoal_walls(agent, 1, batch, on_it) == pytest.approx({"inside": 1.0, "blocked": 1.0})
    with pytest.raises(ValueError, match="level >= 1"):
        subgoal_walls(agent, 0, batch, behind)


def test_novelty_coverage_measures_known_cells_against_the_visits():
    visited = np.zeros((10, 10), bool)
    visited[2, 2] = True
    goal_map = np.ones((10, 10), bool)
    goal_map[2, 2] = goal_map[2, 3] = goal_map[2, 5] = goal_map[9, 9] = False  # known at 0 (visited), 1, 3, 7 cells
    c = novelty_coverage(goal_map, visited, 1.0, far=5.0)
    assert c["new_share"] == pytest.approx(0.96)
    assert c["known_unvisited"] == 3
    assert (c["known_dist_median"], c["known_dist_max"]) == (3.0, 5.0)  # 7 capped at far
    assert c["known_dist_p90"] == pytest.approx(4.6)
    # beyond 5 m (Chebyshev) of (2, 2): rows or columns 8-9, 36 cells, one of them known
    assert c["new_share_far"] == pytest.approx(35 / 36)
    half = novelty_coverage(goal_map, visited, 0.5, far=5.0)  # same cells at 0.5 m: distances halve
    assert (half["known_dist_median"], half["known_dist_max"]) == (1.5, 3.5)
    assert np.isnan(novelty_coverage(goal_map, np.ones((10, 10), bool), 1.0)["new_share_far"])
    with pytest.raises(ValueError, match="one shape"):
        novelty_coverage(goal_map, visited[:5], 1.0)


def test_heading_by_position_scores_the_greedy_force_against_the_subgoal_direction(monkeypatch):
    env = GoalEnv(hacx_envs.load("point", "open_field"))
    agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
    actor = agent.levels[0].actor.module
    seen = []

    def straight_at_it(state, goal):  # a perfect level 0, recording where it was asked
        seen.append(np.abs(state[:, :2]).max(1))
        return 10.0 * (goal[:, :2] - state[:, :2])

    monkeypatch.setattr(actor, "numpy_snapshot", lambda: straight_at_it)
    perfect = heading_by_position(agent, [0.0, 100.0], samples=256)
    assert [h["radius"] for h in perfect] == [0.0, 100.0]
    assert all(h["cos_median"] == pytest.approx(1.0) and h["aligned"] == 1.0 for h in perfect)
    assert np.allclose(seen[0], 0.0) and np.allclose(seen[1], 100.0)  # on the square max(|x|, |y|) = R
    monkeypatch.setattr(actor, "numpy_snapshot", lambda: lambda s, g: np.tile([1.0, 0.0], (len(s), 1)))
    [blind] = heading_by_position(agent, [50.0], samples=4096)  # always +x: cos of a uniform angle
    assert abs(blind["cos_median"]) < 0.05 and blind["aligned"] == pytest.approx(np.arccos(0.7) / np.pi, abs=0.02)
    with pytest.raises(ValueError, match="2-d force"):
        ant = GoalEnv(hacx_envs.load("ant", "four_rooms"))
        heading_by_position(Hierarchy(preset("hac", levels=2), ant.hierarchy_spec), [0.0])


def test_direction_reach_tests_the_hierarchy_on_goals_around_the_start(monkeypatch):
    env = GoalEnv(hacx_envs.load("point", "open_field"))
    col = HierarchicalCollector(env, Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec), frames_per_batch=1)
    asked = []

    def evaluate(n, goals):  # succeeds only towards +y, as a hierarchy that learned one direction
        asked.append((n, goals.copy()))
        hit = goals[0, 1] > 11.0
        return TensorDict({"success": torch.tensor([hit] * n), "closest_distance": torch.tensor([0.1 if hit else 7.0] * n)}, [n])

    monkeypatch.setattr(col, "evaluate", evaluate)
    rows = direction_reach(col, 10.0, directions=4, trials=3, start=(1.0, 2.0))
    assert [r["angle"] for r in rows] == [0.0, 90.0, 180.0, 270.0]
    np.testing.assert_allclose(np.concatenate([g for _, g in asked]), [[11, 2], [1, 12], [-9, 2], [1, -8]], atol=1e-9)
    assert {n for n, _ in asked} == {3}
    assert [r["success"] for r in rows] == [0.0, 1.0, 0.0, 0.0] and rows[1]["closest_distance"] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="radius > 0"):
        direction_reach(col, 0.0)


def test_attempt_novelty_cuts_the_trace_at_each_top_level_attempt():
    # Scripted (test_collector.make): the top level proposes x + 1, level 0 steps 0.3, H = 2 per
    # level, pi_e drives (tau = 1). Attempt 1: 0 -> 0.3 -> 0.6 (subgoal 1 reached within 0.5);
    # attempt 2: 0.6 -> 0.9 -> 1.2. "New" only in (0.8, 1.0): attempt 2 passes through a new
    # state (0.9) but ends in a known one (1.2), so pi_e's reward would be -1 for both.
    col = make(goal=100.0, bottom=lambda s, g: 0.3, explore=True)
    out = attempt_novelty(col, lambda x: (x[..., 0] > 0.8) & (x[..., 0] < 1.0), episodes=2)
    assert set(out) == {"pi_e"}
    e = out["pi_e"]
    assert (e["attempts"], e["end_new"], e["through_new"], e["new_steps"]) == (4, 0.0, 0.5, 0.25)
    assert e["displacement"] == pytest.approx(0.6) and e["actions"] == 2
    out = attempt_novelty(col, lambda x: x[..., 0] > 1.0, episodes=1)  # the second attempt's end
    assert out["pi_e"]["end_new"] == 0.5 and out["pi_e"]["through_new"] == 0.5
    with pytest.raises(ValueError, match="episodes"):
        attempt_novelty(col, lambda x: x[..., 0] > 0, episodes=0)


def test_corridor_subgoals_measures_progress_along_the_spiral(monkeypatch):
    env = GoalEnv(hacx_envs.load("point", "spiral_maze", task_kwargs={"random": 0}))
    layout = layouts.spiral_maze()
    agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
    top = agent.levels[1]
    # the goal itself (its corridor point D m further on): progress D, never in a wall
    monkeypatch.setattr(top.actor.module, "forward", lambda s, g: g.clone())
    # Q = -|a - g|: the best candidate is the goal's own cell, Q 0
    monkeypatch.setattr(top.critic.module, "forward", lambda s, g, a: -(a - g).norm(dim=-1, keepdim=True))
    rows = corridor_subgoals(agent, 1, layout, [3.0, 30.0], step=15.0)
    _, along = layouts.corridor_cells(layout)
    for row, D in zip(rows, (3.0, 30.0)):
        assert row["states"] == len(np.arange(0.0, along.max() - D + 1e-9, 15.0))
        assert (row["progress"], row["forward"], row["inside"]) == (D, 1.0, 0.0)
        assert row["best_progress"] == D and row["q_best"] == pytest.approx(0.0, abs=1e-6)
        assert row["q_greedy"] == pytest.approx(0.0, abs=1e-6)
    # the state itself: no headway; a point inside the outer wall (y = 24: the top row of cells is wall)
    monkeypatch.setattr(top.actor.module, "forward", lambda s, g: s[:, :2].clone())
    assert corridor_subgoals(agent, 1, layout, [9.0])[0]["forward"] == 0.0
    monkeypatch.setattr(top.actor.module, "forward", lambda s, g: torch.tensor([[0.0, 24.0]]).expand(len(s), 2))
    assert corridor_subgoals(agent, 1, layout, [9.0])[0]["inside"] == 1.0
    # a 1 m box around the state: the critic's best cell lies within 1 m per coordinate, so it
    # gains at most 2 m of path (an L-shaped move), whatever D
    boxed = Hierarchy(preset("hac", levels=2, horizon=5, subgoal_range=(1.0,)), env.hierarchy_spec)
    monkeypatch.setattr(boxed.levels[1].critic.module, "forward", lambda s, g, a: -(a - g).norm(dim=-1, keepdim=True))
    [row] = corridor_subgoals(boxed, 1, layout, [30.0], step=15.0)
    assert 0.0 < row["best_progress"] <= 2.0 and row["q_best"] < -20.0
    with pytest.raises(ValueError, match="level >= 1"):
        corridor_subgoals(agent, 0, layout, [3.0])
    assert np.isnan(corridor_subgoals(agent, 1, layout, [1e4])[0]["progress"])  # no state that far from the end


def test_waypoint_reach_separates_the_top_levels_subgoals_from_the_levels_below(monkeypatch):
    env = GoalEnv(hacx_envs.load("point", "spiral_maze", task_kwargs={"random": 0}))  # 1 m per action at full force
    layout = env.base_env.task.layout
    agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
    own = lambda obs, goal: obs[:2].copy()  # noqa: E731  the top level's own actor: the state itself, met at once
    still = lambda obs, goal: np.zeros(2)  # noqa: E731  level 0 never pushes
    # level 0 pushes towards its subgoal and brakes (state (x, y, vx, vy)): it follows the corridor if its subgoals do
    seek = lambda obs, goal: np.clip(goal[:2] - obs[:2] - 0.5 * obs[2:4], -1.0, 1.0)  # noqa: E731
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=50)
    monkeypatch.setattr(agent, "numpy_actors", lambda: ([still, own], None))
    hook = col.on_step = lambda c: None
    own_row, oracle_row = waypoint_reach(col, layout, [0.0, 6.0], episodes=1)
    # hand-counted, 50 actions: S = 0 runs the own top level, whose subgoal (the state) level 0 meets
    # in one action; the oracle's, 6 m away, takes level 0's whole H = 5 actions, going nowhere
    assert (own_row["attempts"], own_row["actions"], own_row["progress"]) == (50.0, 1.0, 0.0)
    assert (oracle_row["attempts"], oracle_row["actions"], oracle_row["progress"]) == (10.0, 5.0, 0.0)
    for row in (own_row, oracle_row):
        assert row["success"] == 0.0 and row["furthest"] <= 0.5  # the start cell
    assert col._pinned is None and col.on_step is hook  # the collector is left as it was
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=1500)
    monkeypatch.setattr(agent, "numpy_actors", lambda: ([seek, own], None))
    [row] = waypoint_reach(col, layout, [6.0], episodes=1)
    _, along = layouts.corridor_cells(layout)
    goal_along = along[np.linalg.norm(layouts.corridor_cells(layout)[0] - layout.goal.low - 0.5, axis=1).argmin()]
    assert row["success"] == 1.0 and row["furthest"] >= goal_along - 1.0  # waypoints 6 m apart: through the spiral
    assert 2.0 <= row["progress"] <= 6.5 and row["attempts"] >= goal_along / 6.5
    with pytest.raises(ValueError, match="spacings >= 0"):
        waypoint_reach(col, layout, [-1.0])
    with pytest.raises(ValueError, match="level must be in"):
        waypoint_reach(col, layout, [1.0], level=0)
    # a 3-level agent with the oracle at level 1: the top level's own subgoal (the state) is met at
    # once and its attempts end; level 1's waypoints still take the point through the spiral
    three = Hierarchy(preset("hac", levels=3, horizon=5), env.hierarchy_spec)
    monkeypatch.setattr(three, "numpy_actors", lambda: ([seek, own, own], None))
    col3 = HierarchicalCollector(env, three, frames_per_batch=1, max_frames_per_traj=1500)
    [row] = waypoint_reach(col3, layout, [6.0], episodes=1, level=1)
    assert row["success"] == 1.0 and row["furthest"] >= goal_along - 1.0


def test_experience_graph_routes_over_stored_transitions_not_the_straight_line():
    # a U of 1 m cells, (0,0) -> (1,0) -> (2,0) -> (2,1) -> (2,2) -> (1,2) -> (0,2): the goal's cell (0,2) is
    # 2 m from the start in straight line (no transition there: a wall), 6 stored attempts along the U
    route = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2], [0, 2]]) + 0.5
    start, end = route[:-1], route[1:]
    longer = (np.array([[0.1, 0.5]]), np.array([[1.9, 0.5]]))  # the same edge (0,0) -> (1,0) again, 1.8 m
    g = ExperienceGraph(np.vstack([start, longer[0]]), np.vstack([end, longer[1]]), goal_xy=np.array([0.5, 2.5]))
    at = lambda xy: g.cell_of(np.array(xy))  # noqa: E731
    assert g.goal_visited and g.distance[at([0.5, 0.5])] == 6.0  # a duplicate edge is the same edge
    assert g.attempts_to_target[at([0.5, 0.5])] == 6 and g.attempts_to_target[at([2.5, 1.5])] == 3
    # 2.5 m ahead of the start: the first cell >= 2.5 m along the U, (2,1) after 3 m; its stored state
    assert g.subgoal(np.array([0.4, 0.6]), lookahead=2.5).tolist() == [2.5, 1.5]
    assert g.subgoal(np.array([0.4, 0.6]), lookahead=100.0).tolist() == [0.5, 2.5]  # the goal itself
    assert at([9.0, 9.0]) == at([2.5, 2.5])  # off the graph: the nearest cell with a path
    # a goal no transition reached: the target is the visited cell nearest to it; from there, the goal itself
    far = ExperienceGraph(start, end, goal_xy=np.array([0.5, 3.7]))
    assert not far.goal_visited and far.cells[far.target].tolist() == [0, 2]
    assert far.subgoal(np.array([0.5, 0.5]), lookahead=4.5).tolist() == [1.5, 2.5]  # 5 m along, short of the target
    assert far.subgoal(np.array([0.5, 0.5]), lookahead=100.0).tolist() == [0.5, 3.7]
    # 0.1 m steps along a line: the border crossings are 0.1 m long, the route 4 cells of 1 m
    xs = np.arange(0.05, 4.6, 0.1)
    line = ExperienceGraph(np.c_[xs[:-1], xs[:-1] * 0 + 0.5], np.c_[xs[1:], xs[1:] * 0 + 0.5], goal_xy=np.array([4.5, 0.5]))
    assert line.distance[line.cell_of(np.array([0.5, 0.5]))] == pytest.approx(4.0)
    with pytest.raises(ValueError, match="one shape"):
        ExperienceGraph(start, end[:-1], goal_xy=np.zeros(2))
    with pytest.raises(ValueError, match="cell must be > 0"):
        ExperienceGraph(start, end, goal_xy=np.zeros(2), cell=0.0)


def test_experience_reach_follows_the_replay_through_the_spiral(monkeypatch):
    env = GoalEnv(hacx_envs.load("point", "spiral_maze", task_kwargs={"random": 0}))
    layout = env.base_env.task.layout
    agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
    own = lambda obs, goal: obs[:2].copy()  # noqa: E731  met at once, as in the waypoint test
    seek = lambda obs, goal: np.clip(goal[:2] - obs[:2] - 0.5 * obs[2:4], -1.0, 1.0)  # noqa: E731
    monkeypatch.setattr(agent, "numpy_actors", lambda: ([seek, own], None))
    # "experience": a transition between every two 4-adjacent 0.5 m cells of the corridor's middle (>= 1 m
    # from the walls, as the waypoint oracle's: a straight push to a subgoal around a corner then misses the wall)
    cells, along = layouts.corridor_cells(layout, cell=0.5)
    grid = layouts.occupancy_grid(layout, cell=0.5, margin=1.0)
    centres = np.array([grid.center(iy, ix) for iy, ix in zip(*np.nonzero(grid.free))])
    index = {tuple(np.floor(c * 2).astype(int)): i for i, c in enumerate(centres)}
    path_of = dict(zip(map(tuple, np.floor(cells * 2).astype(int).tolist()), along))
    pairs = [(i, index[(k[0] + dx, k[1] + dy)]) for k, i in index.items()
             for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)) if (k[0] + dx, k[1] + dy) in index]
    a, b = (centres[[p[j] for p in pairs]] for j in (0, 1))
    goal = (layout.goal.low + layout.goal.high) / 2
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=1500)
    own_row, plan_row = experience_reach(col, layout, ExperienceGraph(a, b, goal, cell=0.5), [0.0, 4.0],
                                          episodes=1)
    assert own_row["success"] == 0.0 and own_row["furthest"] <= 0.5 and own_row["actions"] == 1.0
    assert plan_row["success"] == 1.0 and plan_row["closest"] <= 1.0 and plan_row["furthest"] >= along.max() - 10
    assert 2.0 <= plan_row["progress"] <= 5.5  # about the lookahead per attempt
    # the first half of the corridor only: the point goes to where the replay ends nearest the goal, no further
    half = np.array([path_of[tuple(np.floor(c * 2).astype(int).tolist())] for c in a]) < along.max() / 2
    partial = ExperienceGraph(a[half], b[half], goal, cell=0.5)
    [row] = experience_reach(col, layout, partial, [4.0], episodes=1)
    assert not partial.goal_visited and row["success"] == 0.0 and row["furthest"] <= along.max() / 2 + 2
    with pytest.raises(ValueError, match="lookaheads >= 0"):
        experience_reach(col, layout, partial, [-1.0])
    with pytest.raises(ValueError, match="level must be in"):
        experience_reach(col, layout, partial, [1.0], level=0)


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


def test_explore_subgoals_reads_pi_es_subgoals_and_critic_along_the_corridor(monkeypatch):
    env = GoalEnv(hacx_envs.load("point", "spiral_maze", task_kwargs={"random": 0}))
    layout = env.base_env.task.layout
    centres, along = layouts.corridor_cells(layout)
    agent = Hierarchy(preset("hacx", levels=2, horizon=5), env.hierarchy_spec)
    top = agent.levels[1]
    target = torch.as_tensor(centres[int(np.abs(along - 60.0).argmin())], dtype=torch.float32)
    # pi_e proposes the corridor cell 60 m along from everywhere; its critic: -|a - that cell|
    monkeypatch.setattr(top.explore_actor.module, "forward", lambda s: target.expand(len(s), 2).clone())
    monkeypatch.setattr(top.explore_critic.module, "forward", lambda s, a: -(a[:, :2] - target).norm(dim=-1, keepdim=True))
    rows = explore_subgoals(agent, layout, step=30.0)
    assert [r["along"] for r in rows] == pytest.approx(list(along[[int(np.abs(along - d).argmin())
                                                                   for d in np.arange(0.0, along.max() + 1e-9, 30.0)]]))
    for r in rows:
        assert r["progress"] == pytest.approx(60.0 - r["along"], abs=0.5) and r["inside"] == 0.0
        assert r["q_greedy"] == pytest.approx(0.0, abs=1e-6) and r["q_best"] == pytest.approx(0.0, abs=1e-6)
        assert r["best_progress"] == pytest.approx(r["progress"], abs=0.5) and r["q_median"] < -1.0
    hac = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
    with pytest.raises(ValueError, match="no exploration head"):
        explore_subgoals(hac, layout)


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
