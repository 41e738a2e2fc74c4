"""The maze probes (hacx_torchrl.analysis.mazes) on the spiral and four-rooms layouts and hand-built transitions."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import hacx_envs
from analysis_toys import HA, constant_actor
from hacx_envs import layouts
from hacx_torchrl import GoalEnv, Hierarchy, preset
from hacx_torchrl.analysis.mazes import (ExperienceGraph, corridor_subgoals, explore_subgoals, novelty_coverage,
                                         subgoal_walls, visited_frontier)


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
