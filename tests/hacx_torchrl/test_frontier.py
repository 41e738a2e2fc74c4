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


def test_sight_stops_each_subgoal_at_the_last_route_cell_seen_straight_over_visited_cells():
    f = FrontierReturn(cell=1.0, lookahead=4.0, patience=100, sight=True)
    f.record(U, U)
    assert f.in_sight(0, 2) and f.in_sight(2, 4)  # up the left column; across the top
    assert not f.in_sight(0, 3)  # (0.5, 0.5) -> (1.5, 2.5) crosses (1, 1), never visited
    assert not f.in_sight(0, 6)  # straight across the U's unvisited middle
    f.plan(U[0], np.random.default_rng(0), target=6)
    assert f.subgoal(U[0], 0).tolist() == [0.5, 2.5]  # the U's corner, not 4 cells on at (2.5, 2.5)
    # from the corner (0, 2): (2, 2) is seen along the top; (2, 1) is not ((1.75, 1.875) lies in (1, 1))
    assert f.subgoal(U[2], 10).tolist() == [2.5, 2.5]
    assert f.ahead(U[4], 4.0).tolist() == [2.5, 0.5]  # down the right column: the target itself
    assert f.ahead(U[2], 4.0, sight=False).tolist() == [2.5, 0.5]  # sight is the caller's choice there
    blind = FrontierReturn(cell=1.0, lookahead=4.0, patience=100)
    blind.record(U, U)
    blind.plan(U[0], np.random.default_rng(0), target=6)
    assert blind.subgoal(U[0], 0).tolist() == [2.5, 2.5] and blind.subgoal(U[2], 10).tolist() == [2.5, 0.5]
    line = np.stack([np.arange(8) + 0.5, np.full(8, 0.5)], axis=1)  # a straight corridor: sight changes nothing
    straight = FrontierReturn(cell=1.0, lookahead=4.0, patience=100, sight=True)
    straight.record(line, line)
    straight.plan(line[0], np.random.default_rng(0), target=7, final=np.array([7.9, 0.1]))
    assert straight.subgoal(line[0], 0).tolist() == [4.5, 0.5]
    assert straight.subgoal(line[4], 10).tolist() == [7.9, 0.1] and straight.final_stretch  # the final, in sight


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


def test_ahead_reads_the_route_at_another_lookahead_without_moving_it_on():
    f = FrontierReturn(cell=1.0, lookahead=2.0, patience=100)
    f.record(U, U)
    assert f.ahead(U[0], 4.0) is None  # no route yet
    f.plan(U[0], np.random.default_rng(0), target=6, final=np.array([2.7, 0.2]))
    assert f.ahead(U[0], 4.0).tolist() == [2.5, 2.5] and f.ahead(U[0], 1.0).tolist() == [0.5, 1.5]
    assert f.ahead(U[3], 3.0).tolist() == [2.7, 0.2]  # the target 3 cells on: the final subgoal
    assert f.subgoal(U[0], 0).tolist() == [0.5, 2.5] and not f.final_stretch  # the return's own 2 m, unmoved
    assert f.remaining == 6.0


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
                      horizon=(40, 12), route_lookahead: float = 0.0, route_sight: bool = False,
                      goal_return_share: float = 1.0):
    """pi_g's scripted top level proposes the end goal itself (into the wall); the graph holds
    ``ROUND[:route_to]``; ``calls`` collects the states level 0's actor is called in."""
    env = GoalEnv(hacx_envs.make_task("point", WALLED, random=0, speed=0.2, max_actions=600))
    agent = Hierarchy(preset("hacx", levels=2, horizon=list(horizon), tau=0.0, explore_return=2.0, goal_return=goal_return,
                             noise=0.0, random_action_prob=random_action_prob, subgoal_test_prob=0.0,
                             route_lookahead=route_lookahead, route_sight=route_sight,
                             goal_return_share=goal_return_share),
                      env.hierarchy_spec)
    calls = [] if calls is None else calls

    def seek(obs, goal):
        calls.append(obs[:2].copy())
        return np.clip(goal[:2] - obs[:2] - 0.5 * obs[2:4], -1.0, 1.0)

    to_goal = lambda obs, goal: goal[:2].copy()  # noqa: E731
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=600)
    col.set_actors(([seek, to_goal], lambda obs, goal: obs[:2].copy()))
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


def test_goal_return_share_routes_that_share_of_pi_gs_episodes_and_one_draws_nothing():
    def routed(share, n=12):
        col = _walled_collector(goal_return=True, goal_return_share=share)
        col.set_seed(3)
        eps = [col.rollout()["episodes"] for _ in range(n)]
        return [not np.isnan(float(e["return_distance"][0])) for e in eps], [float(e["closest_distance"][0]) for e in eps]

    every, closest = routed(1.0)
    assert all(every)
    half, _ = routed(0.5)
    assert 2 <= sum(half) <= 10, half  # 12 draws at 0.5: outside [2, 10] with probability 0.6 %
    assert closest == routed(1.0)[1]  # the same seed, the same episodes

    # share 1 draws no random number (the committed runs reproduce); any share < 1 draws one per pi_g
    # episode. The scripted episode acts the same whatever the draws (no noise), so only the count differs.
    def draws(share):
        col = _walled_collector(goal_return=True, goal_return_share=share)
        col.set_seed(3)
        rng, n = col._rng, [0]

        class Counting:  # forwards to the collector's generator, counting random() calls
            def random(self, *a, **k):
                n[0] += 1
                return rng.random(*a, **k)

            def __getattr__(self, name):
                return getattr(rng, name)

        col._rng = Counting()
        ep = col.rollout()["episodes"]
        assert not np.isnan(float(ep["return_distance"][0]))  # routed either way
        return n[0]

    assert draws(1 - 1e-12) == draws(1.0) + 1
    with pytest.raises(ValueError, match="goal_return_share must be a number in \\(0, 1\\], < 1 only with goal_return"):
        preset("hacx", levels=2, explore_return=2.0, goal_return_share=0.5)
    with pytest.raises(ValueError, match="goal_return_share must be a number in"):
        preset("hacx", levels=2, explore_return=2.0, goal_return=True, goal_return_share=0.0)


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
    for name in ("return_shrink", "return_sight"):
        with pytest.raises(ValueError, match=f"{name} must be a bool, True only with explore_return > 0"):
            preset("hacx", levels=2, **{name: True})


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


def test_route_rows_hold_the_routes_subgoal_route_lookahead_m_ahead():
    col = _walled_collector(goal_return=True, route_lookahead=4.0)  # the return itself proposes 2 m ahead
    proposed = []
    orig = col._act

    def act(i, state, goal, test):
        action, tested = orig(i, state, goal, test)
        if i == 1 and col._returning:
            proposed.append(action.copy())
        return action, tested

    col._act = act
    route = col.rollout()["route"]
    end = col._end_goal[:2]
    goal_index = int(np.argmin(np.linalg.norm(ROUND - (np.floor(end) + 0.5), axis=1)))
    assert np.allclose(ROUND[goal_index], np.floor(end) + 0.5)  # the goal's cell is on the route
    for obs, label, own in zip(route["observation"].numpy(), route["action"].numpy(), proposed):
        j = int(np.argmin(np.linalg.norm(ROUND - obs[:2], axis=1)))  # the row's cell (or the nearest visited one)
        want = end if j + 4 >= goal_index else ROUND[j + 4]  # 4 cells of route on, or the end goal itself
        np.testing.assert_allclose(label[:2], want, atol=1e-5)
    assert len(proposed) == route.shape[0] > 3
    assert any(not np.allclose(a, b) for a, b in zip(route["action"].numpy(), proposed))  # not the proposals
    with pytest.raises(ValueError, match="route_lookahead must be a finite number >= 0, > 0 only with goal_return"):
        preset("hacx", levels=2, explore_return=2.0, route_lookahead=4.0)


def test_route_sight_keeps_the_route_rows_subgoals_in_straight_sight_and_the_proposals_as_they_were():
    rows = {}
    for sight in (False, True):
        col = _walled_collector(goal_return=True, route_lookahead=4.0, route_sight=sight)
        route = col.rollout()["route"]
        rows[sight] = (np.floor(route["observation"].numpy()[:, :2]), route["action"].numpy()[:, :2])
    cells, blind = rows[False]
    assert np.array_equal(cells, rows[True][0])  # the same episode: only the labels differ
    assert cells[[0, 1, 4]].tolist() == [[-5, 2], [-4, 0], [1, -1]]  # (-5, 2): off ROUND, nearest (-4, 2)
    # 4 cells of ROUND on from (-4, 2), (-4, 0) and (1, -1) lie at (-2.5, -0.5), (-0.5, -0.5) and (3.5, 1.5);
    # in sight: (-3.5, 2.5) -> (-2.5, -0.5) crosses (-3, 1), (-3.5, 0.5) -> (-2.5, -0.5) crosses (-3, 0) and
    # (1.5, -0.5) -> (3.5, 0.5) crosses (2, 0), none of them on ROUND: each stops a cell or more earlier
    np.testing.assert_allclose(blind[[0, 1, 4]], [[-2.5, -0.5], [-0.5, -0.5], [3.5, 1.5]], atol=1e-5)
    np.testing.assert_allclose(rows[True][1][[0, 1, 4]], [[-3.5, -0.5], [-3.5, -0.5], [3.5, -0.5]], atol=1e-5)
    np.testing.assert_allclose(rows[True][1][[2, 3, 5, 6]], blind[[2, 3, 5, 6]], atol=1e-5)  # straight runs, the goal
    with pytest.raises(ValueError, match="route_sight must be a bool, True only with goal_return"):
        preset("hacx", levels=2, explore_return=2.0, route_sight=True)


def test_pi_es_returns_are_not_route_rows():
    col = _walled_collector(goal_return=True)
    col.tau = 1.0  # every training episode is pi_e's: its return (to a drawn cell) is not a goal return
    batch = col.rollout()
    assert bool(batch["episodes", "explore"][0]) and float(batch["episodes", "return_distance"][0]) > 0
    assert batch["route"].shape[0] == 0
