"""Returns: training episodes first route back over the visited cells (the collector's and trainer's use of the graph)."""

from __future__ import annotations

import functools

import numpy as np
import pandas as pd
import pytest
import torch

import hacx_envs
from hacx_envs import layouts
from hacx_torchrl import GoalEnv, HierarchicalCollector, Hierarchy, Trainer, TrainerConfig, preset
from hacx_torchrl.variants import Returns
from test_trainer import make_trainer
from variants_toys import ROUND, WALLED, returns_of


def _spiral_collector(tau: float, explore_return: float = 4.0, random_action_prob: float = 0.0):
    """``explore_return``: the lookahead of pi_e's return (0: no Returns extension)."""
    env = GoalEnv(hacx_envs.load("point", "spiral_maze", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hacx", levels=2, horizon=[20, 12], tau=tau,
                             noise=0.0, random_action_prob=random_action_prob, subgoal_test_prob=0.0),
                      env.hierarchy_spec)
    seek = lambda obs, goal: np.clip(goal[:2] - obs[:2] - 0.5 * obs[2:4], -1.0, 1.0)  # noqa: E731
    explored = []
    stay = lambda obs, goal: (explored.append(obs[:2].copy()), obs[:2].copy())[1]  # noqa: E731
    extensions = [Returns(lookahead=explore_return)] if explore_return else []
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=400, extensions=extensions)
    col.set_actors(([seek, stay], stay))
    return env.base_env.task.layout, col, explored


@pytest.mark.parametrize("random_action_prob", [0.0, 1.0])
def test_pi_es_episode_returns_over_the_recorded_corridor_then_pi_e_acts(random_action_prob):
    # 1.0: every training action random, except the return's (the top's route, the levels below greedy)
    layout, col, explored = _spiral_collector(tau=1.0, random_action_prob=random_action_prob)
    frontier = returns_of(col).frontier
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
    frontier.record(xy, xy)
    target = frontier._cell_of(xy[-1])
    frontier.plan = functools.partial(frontier.plan, target=target)
    batch = col.rollout()
    ep = batch["episodes"]
    assert bool(ep["explore"][0]) and 25.0 <= float(ep["return_distance"][0]) <= 40.0
    assert float(ep["return_gap"][0]) == 0.0  # arrived
    steps = int(ep["return_steps"][0])
    assert 0 < steps < int(ep["steps"][0])
    if random_action_prob == 0.0:  # pi_e took over where the return ended: its first call stands by the target
        assert explored and np.linalg.norm(explored[0] - frontier._rest[target]) < 1.0
    # the top level's rows of the return are stored like any attempt's
    assert batch["level_1"].numel() > 0
    # the episode was recorded: the graph grew from where pi_e stood
    assert len(frontier) >= 1


def test_no_return_in_pi_gs_episodes_and_in_test_episodes():
    _, col, explored = _spiral_collector(tau=0.0)
    frontier = returns_of(col).frontier
    frontier.record(np.array([[0.5, 0.5], [1.5, 0.5]]), np.zeros((2, 2)))
    ep = col.rollout()["episodes"]
    assert not bool(ep["explore"][0]) and np.isnan(float(ep["return_distance"][0])) and int(ep["return_steps"][0]) == 0
    n = len(frontier)
    col.evaluate(1)
    assert len(frontier) == n  # test episodes are not recorded
    sd = col.state_dict()
    _, other, _ = _spiral_collector(tau=0.0)
    other.load_state_dict(sd)
    assert len(returns_of(other).frontier) == n
    _, plain, _ = _spiral_collector(tau=0.0, explore_return=0.0)
    assert "frontier" in sd and "frontier" not in plain.state_dict()
    with pytest.raises(ValueError, match="belongs to an extension"):
        plain.load_state_dict(sd)
    with pytest.raises(ValueError, match="no 'frontier' state"):
        other.load_state_dict(plain.state_dict())


def _collector(method: str, levels: int = 2, extensions=()):
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    agent = Hierarchy(preset(method, levels=levels, horizon=5), env.hierarchy_spec)
    return HierarchicalCollector(env, agent, frames_per_batch=1, extensions=list(extensions))


def test_explore_return_is_refused_without_pi_e():
    with pytest.raises(ValueError, match="explore=True returns pi_e's episodes; this hierarchy has no pi_e"):
        _collector("hac", extensions=[Returns(lookahead=5.0)])
    for bad in (-1.0, 0.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="lookahead must be a finite number > 0"):
            Returns(lookahead=bad)


def test_returns_refuse_settings_that_make_no_return():
    with pytest.raises(ValueError, match="explore and goal are both off"):
        Returns(lookahead=2.0, explore=False, goal=False)
    with pytest.raises(TypeError, match="lookahead"):  # the goal return routes over the graph: its lookahead
        Returns(goal=True)
    with pytest.raises(ValueError, match="a return routes a top level over levels below it; this hierarchy has 1"):
        _collector("hac", levels=1, extensions=[Returns(lookahead=2.0, explore=False, goal=True)])


def _walled_collector(goal_return: bool, route_to: int = len(ROUND), random_action_prob: float = 0.0, calls=None,
                      horizon=(40, 12), method="hacx"):
    """pi_g's scripted top level proposes the end goal itself (into the wall); the graph holds
    ``ROUND[:route_to]``; ``calls`` collects the states level 0's actor is called in. HACx's
    Returns return pi_e's episodes too, HAC's / CHAC's (no pi_e) only pi_g's (``goal_return``)."""
    env = GoalEnv(hacx_envs.make_task("point", WALLED, random=0, speed=0.2, max_actions=600))
    agent = Hierarchy(preset(method, levels=2, horizon=list(horizon), tau=0.0,
                             noise=0.0, random_action_prob=random_action_prob, subgoal_test_prob=0.0),
                      env.hierarchy_spec)
    calls = [] if calls is None else calls

    def seek(obs, goal):
        calls.append(obs[:2].copy())
        return np.clip(goal[:2] - obs[:2] - 0.5 * obs[2:4], -1.0, 1.0)

    to_goal = lambda obs, goal: goal[:2].copy()  # noqa: E731
    returns = Returns(lookahead=2.0, explore=method == "hacx", goal=goal_return)
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=600, extensions=[returns])
    col.set_actors(([seek, to_goal], lambda obs, goal: obs[:2].copy() if method == "hacx" else None))
    returns.frontier.record(ROUND[:route_to], ROUND[:route_to])
    return col


def test_goal_return_routes_pi_gs_training_episodes_round_the_wall_to_the_visited_goal():
    col = _walled_collector(goal_return=True)
    assert returns_of(col).goal and returns_of(col).explore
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
    # issue 42's ablation row (g): HAC with the goal return, no pi_e (Returns(explore=False): the graph and lookahead)
    ref = _walled_collector(goal_return=True).rollout()["episodes"]
    col = _walled_collector(goal_return=True, method=method)
    assert not col.agent.config.explores  # no pi_e
    assert returns_of(col).goal and not returns_of(col).explore
    ep = col.rollout()["episodes"]
    assert float(ep["return_distance"][0]) == float(ref["return_distance"][0]) == 13.0
    assert bool(ep["success"][0]) and int(ep["steps"][0]) == int(ref["steps"][0])
    with pytest.raises(ValueError, match="explore and goal are both off"):
        Returns(lookahead=2.0, explore=False)  # without the goal return it would do nothing
    with pytest.raises(ValueError, match="this hierarchy has no pi_e"):
        _collector(method, extensions=[Returns(lookahead=2.0, goal=True)])  # explore=True: pi_e's returns too


def test_the_levels_below_follow_a_goal_return_greedily_then_explore_on_its_last_stretch():
    calls = []
    col = _walled_collector(goal_return=True, random_action_prob=1.0, calls=calls)
    ep = col.rollout()["episodes"]
    assert returns_of(col).frontier.final_stretch  # the end goal became the subgoal ...
    # ... and from there level 0 acted at random (its actor no longer called), before that greedily
    assert 0 < len(calls) < int(ep["steps"][0])
    goal_lo = col.goal_env.base_env.task.layout.goal.low
    assert np.linalg.norm(calls[-1] - goal_lo) < 4.0  # the greedy route got to the last stretch


def test_a_goal_returns_proposals_are_the_batchs_route_rows():
    proposals = []
    col = _walled_collector(goal_return=True)
    returns = returns_of(col)
    orig = col._act

    def act(i, state, goal, test):
        action, tested = orig(i, state, goal, test)
        if i == 1 and returns._returning:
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
    returns = returns_of(col)
    ends = []
    orig = col._run_level

    def run_level(i, state, subgoal_test):
        end = orig(i, state, subgoal_test)
        if i == 0 and returns._returning:  # the state level 0 stopped in against the route's subgoal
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


# ----- the trainer's side: the CSV's return columns, and the collection it needs -----
def test_explore_return_rows_say_where_each_return_went(tmp_path):
    t = make_trainer(tmp_path, "hacx", episodes=4, tau=1.0, extensions=lambda: [Returns(lookahead=2.0)])
    assert returns_of(t.collector) is returns_of(t)  # the trainer hands its extensions to its collector
    train = t.train().query("kind == 'train'")
    first, later = train.iloc[0], train.iloc[1:]
    assert first["return_steps"] == 0 and pd.isna(first["return_distance"])  # nothing recorded yet
    # the reacher's starts are random: a start with no recorded cell connected to it plans no return (0 m)
    went = later[later["return_distance"] > 0]
    assert len(went) >= 2 and (went["return_steps"] >= 1).all() and (later["return_distance"] >= 0).all()
    assert ((went["return_gap"] >= 0) & (went["return_gap"] <= went["return_distance"])).all()
    assert (later[later["return_distance"] == 0]["return_steps"] == 0).all()
    assert len(returns_of(t).frontier) > 1
    assert "return_steps" not in make_trainer(tmp_path / "plain", "hacx", episodes=1).train().columns  # no Returns


def test_explore_return_refuses_collecting_ahead(tmp_path):
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hacx", levels=2, horizon=5), env.hierarchy_spec)
    with pytest.raises(ValueError, match="collect: 'ahead'"):
        Trainer(env, agent, TrainerConfig(episodes=1, collect="ahead", progress=False), run_dir=str(tmp_path),
                extensions=[Returns(lookahead=2.0)])
