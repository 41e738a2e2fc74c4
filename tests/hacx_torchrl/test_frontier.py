"""pi_e's return step (FrontierReturn): the visited cells' graph, hand-derived, and the collector's use of it."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch

import hacx_envs
from hacx_envs import layouts
from hacx_torchrl import GoalEnv, HierarchicalCollector, Hierarchy, preset
from hacx_torchrl.frontier import FrontierReturn, shortest_paths, walk_ahead

# A U of 1 m cells: up the left column, across the top, down the right one. (0, 0) and (2, 0) are
# 2 m apart in straight line and 6 cells apart along what was visited.
U = np.array([[0, 0], [0, 1], [0, 2], [1, 2], [2, 2], [2, 1], [2, 0]]) + 0.5


def test_shortest_paths_prefer_the_shorter_detour_and_count_its_edges():
    # 3 -> 0 directly is 5 m; 3 -> 2 -> 1 -> 0 is 1 + 1 + 1 = 3 m; node 4 has no way to 0.
    edges = [{1: 1.0, 3: 5.0}, {2: 1.0}, {3: 1.0}, {}, {}]  # reversed: edges[b][a] = length of a -> b
    dist, nxt, hops = shortest_paths(edges, 0)
    assert dist.tolist() == [0.0, 1.0, 2.0, 3.0, np.inf] and hops.tolist() == [0, 1, 2, 3, np.inf]
    assert nxt.tolist() == [-1, 0, 1, 2, -1]
    assert walk_ahead(dist, nxt, 3, 0, 1.5) == 1  # 2 m closer: the first node >= 1.5 m ahead
    assert walk_ahead(dist, nxt, 3, 0, 9.0) == 0  # past the target: the target


def test_routes_follow_the_visited_cells_not_the_straight_line():
    f = FrontierReturn(cell=1.0, lookahead=2.0, patience=100)
    f.record(U, U)
    assert len(f) == 7
    assert f.plan(U[0], np.random.default_rng(0), target=6) == 6.0
    assert f.subgoal(U[0], 0).tolist() == [0.5, 2.5]  # two cells along the U, not towards (2, 0)
    assert f.subgoal(U[2], 10).tolist() == [2.5, 2.5]
    assert f.subgoal(U[4], 20).tolist() == [2.5, 0.5]  # the target is within the lookahead: itself
    assert f.subgoal(U[6], 30) is None and f.remaining == 0.0  # arrived


def test_the_return_gives_up_after_patience_actions_without_a_cell_gained():
    f = FrontierReturn(cell=1.0, lookahead=2.0, patience=100)
    f.record(U, U)
    f.plan(U[0], np.random.default_rng(0), target=6)
    assert f.subgoal(U[0], 0) is not None
    assert f.subgoal(U[0] + 0.3, 100) is not None  # still in the start's cell, but within patience
    assert f.subgoal(U[1], 150) is not None  # a cell gained at 150: patience counts from here
    assert f.subgoal(U[1] + 0.3, 250) is not None
    assert f.subgoal(U[0], 251) is None and f.remaining == 6.0  # back at the start, 101 actions on
    assert f.subgoal(U[3], 260) is None  # over until the next plan()
    with pytest.raises(ValueError, match="patience"):
        FrontierReturn(cell=1.0, lookahead=1.0, patience=0)


def test_shrink_halves_the_lookahead_after_an_attempt_without_a_cell_gained():
    f = FrontierReturn(cell=1.0, lookahead=4.0, patience=100, shrink=True)
    f.record(U, U)
    f.plan(U[0], np.random.default_rng(0), target=6)
    assert f.subgoal(U[0], 0).tolist() == [2.5, 2.5]  # 4 cells along the U
    assert f.subgoal(U[0] + 0.2, 10).tolist() == [0.5, 2.5]  # nothing gained: 2 cells
    assert f.subgoal(U[0] + 0.3, 20).tolist() == [0.5, 1.5]  # 1 cell
    assert f.subgoal(U[0] + 0.1, 30).tolist() == [0.5, 1.5]  # never below one cell
    assert f.subgoal(U[1], 40).tolist() == [2.5, 1.5]  # a cell gained: 4 cells again
    fixed = FrontierReturn(cell=1.0, lookahead=4.0, patience=100)
    fixed.record(U, U)
    fixed.plan(U[0], np.random.default_rng(0), target=6)
    assert [fixed.subgoal(U[0], t).tolist() for t in (0, 10)] == [[2.5, 2.5]] * 2


def test_a_final_subgoal_replaces_the_targets_own_and_the_return_goes_on_there():
    f = FrontierReturn(cell=1.0, lookahead=2.0, patience=100)
    f.record(U, U)
    f.plan(U[0], np.random.default_rng(0), target=6, final=np.array([2.7, 0.2]))
    assert f.subgoal(U[0], 0).tolist() == [0.5, 2.5] and not f.final_stretch
    assert f.subgoal(U[4], 10).tolist() == [2.7, 0.2] and f.final_stretch  # the target within 2 m: the final
    assert f.subgoal(U[6], 20).tolist() == [2.7, 0.2]  # in the target's cell: still the final, not over
    assert f.subgoal(U[6], 121) is None  # until patience
    f.plan(U[0], np.random.default_rng(0), target=6)
    assert not f.final_stretch and f.subgoal(U[6], 0) is None  # without a final: over in the target's cell


def test_targets_are_drawn_by_count_weight_among_the_cells_reachable_from_the_start():
    f = FrontierReturn(cell=1.0, lookahead=2.0, patience=100)
    # cell (0, 0) visited 3 times, (1, 0) once, (2, 0) twice, then an episode elsewhere: (5, 5)-(6, 5)
    f.record(np.array([[0.5, 0.5], [0.2, 0.2], [0.7, 0.7], [1.5, 0.5], [2.5, 0.5], [2.6, 0.4]]), np.zeros((6, 2)))
    f.record(np.array([[5.5, 5.5], [6.5, 5.5]]), np.zeros((2, 2)))
    np.testing.assert_allclose(f.weights(), [1 / 2, 1 / np.sqrt(2), 1 / np.sqrt(3), 1 / np.sqrt(2), 1 / np.sqrt(2)])
    rng = np.random.default_rng(1)
    draws = [f.plan(np.array([0.5, 0.5]), rng) for _ in range(3000)]
    # never the start's own cell nor the unreachable episode; (1, 0) : (2, 0) as sqrt(3) : sqrt(2)
    assert set(draws) == {1.0, 2.0}
    share = draws.count(1.0) / len(draws)
    assert abs(share - np.sqrt(3) / (np.sqrt(3) + np.sqrt(2))) < 0.03


def test_proposed_subgoals_are_at_rest_and_the_graph_survives_its_state_dict():
    f = FrontierReturn(cell=1.0, lookahead=1.0, patience=100, rest_dims=[2, 3])
    sub = np.hstack([U, np.ones((7, 2))])  # (x, y, vx, vy): moving when recorded
    f.record(U, sub)
    g = FrontierReturn(cell=1.0, lookahead=1.0, patience=100, rest_dims=[2, 3])
    g.load_state_dict(f.state_dict())
    for h in (f, g):
        h.plan(U[0], np.random.default_rng(0), target=6)
        assert h.subgoal(U[0], 0).tolist() == [0.5, 1.5, 0.0, 0.0]
    np.testing.assert_array_equal(g.weights(), f.weights())
    bad = f.state_dict()
    bad["edges"][0, 0] = 99
    with pytest.raises(ValueError, match="edges within"):
        g.load_state_dict(bad)
    with pytest.raises(ValueError, match="cell and lookahead"):
        FrontierReturn(cell=0.0, lookahead=1.0, patience=100)


def test_empty_graph_or_a_lone_cell_plans_no_return():
    f = FrontierReturn(cell=1.0, lookahead=1.0, patience=100)
    assert f.plan(np.zeros(2), np.random.default_rng(0)) == 0.0 and f.subgoal(np.zeros(2), 0) is None
    f.record(np.array([[0.5, 0.5]]), np.zeros((1, 2)))
    assert f.plan(np.array([0.5, 0.5]), np.random.default_rng(0)) == 0.0


def _spiral_collector(tau: float, explore_return: float = 4.0, random_action_prob: float = 0.0):
    env = GoalEnv(hacx_envs.load("point", "spiral_maze", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hacx", levels=2, horizon=[20, 12], tau=tau, explore_return=explore_return,
                             noise=0.0, random_action_prob=random_action_prob, subgoal_test_prob=0.0),
                      env.hierarchy_spec)
    seek = lambda obs, goal: np.clip(goal[:2] - obs[:2] - 0.5 * obs[2:4], -1.0, 1.0)  # noqa: E731
    explored = []
    stay = lambda obs, goal: (explored.append(obs[:2].copy()), obs[:2].copy())[1]  # noqa: E731
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=400)
    col.set_actors(([seek, stay], stay))
    return env.base_env.task.layout, col, explored


@pytest.mark.parametrize("random_action_prob", [0.0, 1.0])
def test_pi_es_episode_returns_over_the_recorded_corridor_then_pi_e_acts(random_action_prob):
    # 1.0: every training action random, except the return's (the top's route, the levels below greedy)
    layout, col, explored = _spiral_collector(tau=1.0, random_action_prob=random_action_prob)
    # a recorded episode: the corridor middle's shortest path (>= 1 m from the walls) from the start to 30 m along
    grid = layouts.occupancy_grid(layout, cell=0.5, margin=1.0)
    dist = layouts.path_distances(grid, (layout.start.low + layout.start.high) / 2)
    cell = np.unravel_index(np.where(np.isfinite(dist) & (dist <= 30.0), dist, -1).argmax(), dist.shape)
    path = [cell]
    while dist[cell] > 0:  # downhill to the start, one 4-neighbour at a time
        cell = min(((cell[0] + a, cell[1] + b) for a, b in ((1, 0), (-1, 0), (0, 1), (0, -1))
                    if 0 <= cell[0] + a < dist.shape[0] and 0 <= cell[1] + b < dist.shape[1]), key=lambda c: dist[c])
        path.append(cell)
    xy = np.array([grid.center(*c) for c in path[::-1]])
    col.frontier.record(xy, xy)
    target = col.frontier._cell_of(xy[-1])
    col.frontier.plan = functools.partial(col.frontier.plan, target=target)
    batch = col.rollout()
    ep = batch["episodes"]
    assert bool(ep["explore"][0]) and 25.0 <= float(ep["return_distance"][0]) <= 40.0
    assert float(ep["return_gap"][0]) == 0.0  # arrived
    steps = int(ep["return_steps"][0])
    assert 0 < steps < int(ep["steps"][0])
    if random_action_prob == 0.0:  # pi_e took over where the return ended: its first call stands by the target
        assert explored and np.linalg.norm(explored[0] - col.frontier._rest[target]) < 1.0
    # the top level's rows of the return are stored like any attempt's
    assert batch["level_1"].numel() > 0
    # the episode was recorded: the graph grew from where pi_e stood
    assert len(col.frontier) >= 1


def test_no_return_in_pi_gs_episodes_and_in_test_episodes():
    _, col, explored = _spiral_collector(tau=0.0)
    col.frontier.record(np.array([[0.5, 0.5], [1.5, 0.5]]), np.zeros((2, 2)))
    ep = col.rollout()["episodes"]
    assert not bool(ep["explore"][0]) and np.isnan(float(ep["return_distance"][0])) and int(ep["return_steps"][0]) == 0
    n = len(col.frontier)
    col.evaluate(1)
    assert len(col.frontier) == n  # test episodes are not recorded
    sd = col.state_dict()
    _, other, _ = _spiral_collector(tau=0.0)
    other.load_state_dict(sd)
    assert len(other.frontier) == n
    _, plain, _ = _spiral_collector(tau=0.0, explore_return=0.0)
    with pytest.raises(ValueError, match="explore_return's graph is there"):
        plain.load_state_dict(sd)


def test_explore_return_is_refused_without_pi_e():
    with pytest.raises(ValueError, match="explore_return applies"):
        preset("hac", levels=2, explore_return=5.0)
    with pytest.raises(ValueError, match="explore_return must be"):
        preset("hacx", levels=2, explore_return=-1.0)


# Start and goal on one row with a wall between them: the straight line is blocked, the way round is
# down two rows, across and up (about 13 m). ROUND: that way over 1 m cell centres, ending in every
# cell the goal may be drawn in ([3.5, 4.5] x [1.5, 2.5]).
WALLED = "cell: 2\n#######\n#S.#.G#\n#.....#\n#######"
ROUND = np.array([[-3.5, y] for y in (2.5, 1.5, 0.5)] + [[x, -0.5] for x in np.arange(-3.5, 4.0)]
                 + [[3.5, y] for y in (0.5, 1.5, 2.5)] + [[4.5, 2.5], [4.5, 1.5]])


def _walled_collector(goal_return: bool, route_to: int = len(ROUND), random_action_prob: float = 0.0, calls=None,
                      horizon=(40, 12), method="hacx"):
    """pi_g's scripted top level proposes the end goal itself (into the wall); the graph holds
    ``ROUND[:route_to]``; ``calls`` collects the states level 0's actor is called in."""
    env = GoalEnv(hacx_envs.make_task("point", WALLED, random=0, speed=0.2, max_actions=600))
    agent = Hierarchy(preset(method, levels=2, horizon=list(horizon), tau=0.0, explore_return=2.0, goal_return=goal_return,
                             noise=0.0, random_action_prob=random_action_prob, subgoal_test_prob=0.0),
                      env.hierarchy_spec)
    calls = [] if calls is None else calls

    def seek(obs, goal):
        calls.append(obs[:2].copy())
        return np.clip(goal[:2] - obs[:2] - 0.5 * obs[2:4], -1.0, 1.0)

    to_goal = lambda obs, goal: goal[:2].copy()  # noqa: E731
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=600)
    col.set_actors(([seek, to_goal], lambda obs, goal: obs[:2].copy() if method == "hacx" else None))
    col.frontier.record(ROUND[:route_to], ROUND[:route_to])
    return col


def test_goal_return_routes_pi_gs_training_episodes_round_the_wall_to_the_visited_goal():
    col = _walled_collector(goal_return=True)
    ep = col.rollout()["episodes"]
    assert not bool(ep["explore"][0])  # pi_g's episode
    assert float(ep["return_distance"][0]) == 13.0  # 13 cells round the wall
    assert bool(ep["success"][0]) and float(ep["return_gap"][0]) <= 1.0  # the goal reached within a cell of the end
    assert not bool(col.evaluate(1)["success"][0])  # test episodes never route: into the wall
    plain = _walled_collector(goal_return=False).rollout()["episodes"]
    assert np.isnan(float(plain["return_distance"][0])) and not bool(plain["success"][0])
    # no return before a training episode has visited the goal's cell
    half = _walled_collector(goal_return=True, route_to=10).rollout()["episodes"]
    assert np.isnan(float(half["return_distance"][0])) and not bool(half["success"][0])


@pytest.mark.parametrize("method", ["hac", "chac"])
def test_a_hierarchy_without_pi_e_routes_its_training_episodes_to_the_visited_goal_the_same_way(method):
    # issue 42's ablation row (g): HAC with the goal return, no pi_e (explore_return: the graph and lookahead)
    ref = _walled_collector(goal_return=True).rollout()["episodes"]
    col = _walled_collector(goal_return=True, method=method)
    assert not col.agent.config.explores  # no pi_e
    ep = col.rollout()["episodes"]
    assert float(ep["return_distance"][0]) == float(ref["return_distance"][0]) == 13.0
    assert bool(ep["success"][0]) and int(ep["steps"][0]) == int(ref["steps"][0])
    with pytest.raises(ValueError, match="explore_return applies"):
        preset(method, levels=2, explore_return=2.0)  # without goal_return it would do nothing


def test_the_levels_below_follow_a_goal_return_greedily_then_explore_on_its_last_stretch():
    calls = []
    col = _walled_collector(goal_return=True, random_action_prob=1.0, calls=calls)
    ep = col.rollout()["episodes"]
    assert col.frontier.final_stretch  # the end goal became the subgoal ...
    # ... and from there level 0 acted at random (its actor no longer called), before that greedily
    assert 0 < len(calls) < int(ep["steps"][0])
    goal_lo = col.goal_env.base_env.task.layout.goal.low
    assert np.linalg.norm(calls[-1] - goal_lo) < 4.0  # the greedy route got to the last stretch


def test_goal_return_needs_the_explore_returns_graph():
    with pytest.raises(ValueError, match="goal_return must be a bool, True only with explore_return > 0"):
        preset("hacx", levels=2, goal_return=True)
    with pytest.raises(ValueError, match="return_shrink must be a bool, True only with explore_return > 0"):
        preset("hacx", levels=2, return_shrink=True)


def test_a_goal_returns_proposals_are_the_batchs_route_rows():
    proposals = []
    col = _walled_collector(goal_return=True)
    orig = col._act

    def act(i, state, goal, test):
        action, tested = orig(i, state, goal, test)
        if i == 1 and col._returning:
            proposals.append((state.copy(), goal.copy(), action.copy()))
        return action, tested

    col._act = act
    batch = col.rollout()
    route = batch["route"]
    assert route.shape[0] == len(proposals) > 0  # one row per routed top-level subgoal
    for key, j in (("observation", 0), ("goal", 1), ("action", 2)):
        np.testing.assert_allclose(route[key].numpy(), np.array([p[j] for p in proposals]), atol=1e-5)
    end = col._end_goal
    np.testing.assert_allclose(route["goal"].numpy(), np.tile(end, (len(proposals), 1)), atol=1e-5)  # the end goal
    # the subgoals: cells of the route round the wall, then the end goal itself
    on_route = [min(np.linalg.norm(ROUND - a[:2], axis=1)) < 1e-5 or np.allclose(a[:2], end[:2]) for a in
                route["action"].numpy()]
    assert all(on_route) and np.allclose(route["action"][-1].numpy()[:2], end[:2], atol=1e-5)
    assert "route" not in _walled_collector(goal_return=False).rollout().keys()
    assert "route" not in col.evaluate(1).keys()  # (an evaluation returns episode stats only)


def test_a_route_rows_reached_says_whether_the_levels_below_reached_its_subgoal():
    col = _walled_collector(goal_return=True, horizon=(8, 40))  # 8 actions of 0.2 m: some of the hops fall short
    ends = []
    orig = col._run_level

    def run_level(i, state, subgoal_test):
        end = orig(i, state, subgoal_test)
        if i == 0 and col._returning:  # the state level 0 stopped in against the route's subgoal
            ends.append(bool((np.abs(col.proj_sub(end) - col._subgoals[0]) <= col.threshold[0]).all()))
        return end

    col._run_level = run_level
    route = col.rollout()["route"]
    assert route["reached"].dtype == torch.bool and route["reached"].tolist() == ends
    assert True in ends and False in ends  # both kinds occur
    assert all(_walled_collector(goal_return=True).rollout()["route"]["reached"].tolist())  # 40 actions: every hop


def test_pi_es_returns_are_not_route_rows():
    col = _walled_collector(goal_return=True)
    col.tau = 1.0  # every training episode is pi_e's: its return (to a drawn cell) is not a goal return
    batch = col.rollout()
    assert bool(batch["episodes", "explore"][0]) and float(batch["episodes", "return_distance"][0]) > 0
    assert batch["route"].shape[0] == 0
