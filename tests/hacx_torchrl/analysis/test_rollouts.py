"""The rollout probes (hacx_torchrl.analysis.rollouts) on a scripted collector and the point robot."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import hacx_envs
from analysis_toys import constant_actor
from hacx_envs import layouts
from hacx_torchrl import GoalEnv, HierarchicalCollector, Hierarchy, preset
from hacx_torchrl.analysis.mazes import ExperienceGraph
from hacx_torchrl.analysis.rollouts import (attempt_novelty, direction_reach, experience_reach, greedy_reach,
                                            heading_by_position, path_reach, walking_speed, waypoint_reach)
from test_collector import make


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
