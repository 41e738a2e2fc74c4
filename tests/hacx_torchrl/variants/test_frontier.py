"""The return's route planner (FrontierReturn): the visited cells' graph, hand-derived."""

from __future__ import annotations

import numpy as np
import pytest

from hacx_torchrl.variants.frontier import FrontierReturn, shortest_paths, walk_ahead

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
