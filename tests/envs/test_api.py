"""Registry, specs, projections, reward, termination, episode length, determinism, markers."""

import dataclasses
import pickle
import re
import subprocess
import sys

import dm_env
import numpy as np
import pytest
from envs_helpers import USER_GRID, rollout_states

import hacx_envs
from hacx_envs import ant, arena, layouts, navigation, point

TASKS = ("four_rooms", "open_field", "spiral_maze", "reacher")


def test_registry_lists_every_task():
    assert set(hacx_envs.ALL_TASKS) == {(d, t) for d in ("ant", "point") for t in TASKS}
    assert hacx_envs.TASKS_BY_DOMAIN["ant"] == hacx_envs.TASKS_BY_DOMAIN["point"]
    assert hacx_envs.GoalSpace is hacx_envs.goal_spec.GoalSpace and "HierarchySpec" in hacx_envs.__all__


def test_bad_names_raise_value_error_listing_valid_names():
    with pytest.raises(ValueError, match=r"'nope'.*\['ant', 'point'\]"):
        hacx_envs.load("nope", "four_rooms")
    with pytest.raises(ValueError, match=r"'maze'.*four_rooms.*open_field.*reacher.*spiral_maze"):
        hacx_envs.load("ant", "maze")


@pytest.mark.parametrize("domain,task", hacx_envs.ALL_TASKS)
def test_specs_shapes_and_bounds(domain, task):
    env = hacx_envs.load(domain, task, task_kwargs={"random": 0})
    spec = env.task.hierarchy_spec
    ts = env.reset()
    state, goal = ts.observation["state"], ts.observation["goal"]
    n_act = 8 if domain == "ant" else 2
    assert state.shape == (spec.state_dim,) == ((29,) if domain == "ant" else (4,))
    assert state.dtype == np.float64 and goal.shape == (2,)
    assert env.observation_spec()["state"].shape == state.shape
    assert env.action_spec().shape == (n_act,) == (spec.action_dim,)
    assert np.all(env.action_spec().minimum == -1) and np.all(env.action_spec().maximum == 1)
    assert np.array_equal(goal, env.task.goal)
    layout = env.task.layout
    assert spec.end_goal.dim == 2
    assert np.allclose(spec.end_goal.low, -layout.half_size) and np.allclose(spec.end_goal.high, layout.half_size)
    assert np.all(goal >= spec.end_goal.low) and np.all(goal <= spec.end_goal.high)
    assert spec.subgoal.dim == (5 if domain == "ant" else 2)
    assert np.allclose(spec.subgoal.low[:2], -layout.half_size)
    p = spec.project_subgoal(state)
    assert np.all(p >= spec.subgoal.low) and np.all(p <= spec.subgoal.high)
    assert np.array_equal(spec.project_end_goal(state), state[:2])
    assert env.control_timestep() == pytest.approx(0.3)
    assert env.task.flips == 0


def test_hac_thresholds_and_bounds():
    rooms = hacx_envs.load("ant", "four_rooms").task.hierarchy_spec
    assert np.allclose(rooms.end_goal.threshold, 0.4) and rooms.max_actions == 700
    assert np.allclose(rooms.subgoal.threshold, [0.4, 0.4, 0.2, 0.8, 0.8])
    assert np.allclose(rooms.subgoal.low, [-8, -8, 0, -3, -3]) and np.allclose(rooms.subgoal.high, [8, 8, 1, 3, 3])
    cage = hacx_envs.load("ant", "reacher").task.hierarchy_spec
    assert np.allclose(cage.end_goal.threshold, 0.5) and cage.max_actions == 500
    assert np.allclose(cage.subgoal.threshold, [0.5, 0.5, 0.2, 0.5, 0.5])
    assert np.allclose(cage.subgoal.high, [11.75, 11.75, 1, 3, 3])


def test_ant_projections_on_batched_states():
    s = np.random.RandomState(0).uniform(-5, 5, size=(3, 4, 29))
    g = ant.project_end_goal(s)
    sg = ant.project_subgoal(s)
    assert g.shape == (3, 4, 2) and np.array_equal(g, s[..., :2])
    assert sg.shape == (3, 4, 5)
    assert np.array_equal(sg[..., :2], s[..., :2])
    assert np.array_equal(sg[..., 2], np.minimum(s[..., 2], 1.0))  # z only clipped above (HAC)
    assert np.array_equal(sg[..., 3:], np.clip(s[..., 15:17], -3, 3))
    assert sg[..., 2].min() < 0  # not clipped below
    assert ant.project_subgoal(s[0, 0]).shape == (5,)
    g[...] = 99.0  # projections return copies
    assert not np.any(s == 99.0)


def test_point_projections_and_velocity_subgoals():
    s = np.random.RandomState(1).uniform(-9, 9, size=(5, 4))
    assert np.array_equal(point.project_end_goal(s), s[:, :2])
    env = hacx_envs.load("point", "four_rooms", task_kwargs={"subgoal_velocity": True})
    spec = env.task.hierarchy_spec
    assert spec.subgoal.dim == 4 and spec.subgoal.names == ("x", "y", "vx", "vy")
    p = spec.project_subgoal(s)
    assert p.shape == (5, 4) and np.array_equal(p[:, 2:], np.clip(s[:, 2:], -3.5, 3.5))
    assert hacx_envs.load("point", "four_rooms").task.hierarchy_spec.subgoal.dim == 2


def test_state_scale_is_the_subgoal_bound_of_each_copied_dimension_and_1_elsewhere():
    from hacx_envs.goal_spec import GoalSpace

    assert GoalSpace([-0.5, 0.0, -225.0], [0.5, 30.0, 225.0], [1.0] * 3).scale.tolist() == [1.0, 30.0, 225.0]
    field = hacx_envs.load("point", "open_field").task.hierarchy_spec
    assert field.state_scale().tolist() == [225.0, 225.0, 1.0, 1.0]  # (x, y) copied into the subgoal; (vx, vy) not
    spiral = hacx_envs.load("point", "spiral_maze", task_kwargs={"subgoal_velocity": True}).task.hierarchy_spec
    assert spiral.state_scale().tolist() == [22.5, 22.5, 3.5, 3.5]
    ant = hacx_envs.load("ant", "four_rooms").task.hierarchy_spec.state_scale()
    expected = np.ones(29)
    expected[[0, 1]] = 8.0  # torso (x, y): the rooms' +-8 m
    expected[[15, 16]] = 3.0  # torso (vx, vy): the subgoal's velocity bound; z stays 1 (bound 1)
    assert ant.tolist() == expected.tolist()


def test_linear_projection_of_the_task_specs():
    ant = hacx_envs.load("ant", "four_rooms").task.hierarchy_spec
    mat, off = ant.linear_projection("subgoal")  # (x, y, z, vx, vy) = qpos[0:3], qvel[0:2] (qvel starts at 15)
    assert mat.shape == (29, 5) and off.tolist() == [0.0] * 5
    assert [int(np.flatnonzero(mat[:, d])[0]) for d in range(5)] == [0, 1, 2, 15, 16] and mat.sum() == 5
    field = hacx_envs.load("point", "open_field").task.hierarchy_spec
    squared = type(field)(**{**field.__dict__, "project_subgoal": lambda s: s[..., :2] ** 2})
    with pytest.raises(ValueError, match="subgoal projection is not affine"):
        squared.linear_projection("subgoal")
    assert field.linear_projection("end_goal")[0].tolist() == [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]]


def test_ant_subgoals_without_velocity():
    s = np.random.RandomState(2).uniform(-2, 2, size=(6, 29))
    s[0, 2] = 1.7  # z above the subgoal bound: clipped to 1, as HAC's projection
    full = hacx_envs.load("ant", "four_rooms").task.hierarchy_spec
    assert full.subgoal.names == ("x", "y", "z", "vx", "vy")
    spec = hacx_envs.load("ant", "four_rooms", task_kwargs={"subgoal_velocity": False}).task.hierarchy_spec
    assert spec.subgoal.names == ("x", "y", "z") and spec.subgoal.threshold.tolist() == [0.4, 0.4, 0.2]
    assert spec.subgoal.low[2] == 0.0 and spec.subgoal.high[2] == 1.0
    assert np.array_equal(spec.project_subgoal(s), full.project_subgoal(s)[:, :3])
    assert spec.project_subgoal(s)[0, 2] == 1.0
    with pytest.raises(ValueError, match="subgoal_threshold needs 3 values"):
        hacx_envs.load("ant", "four_rooms", task_kwargs={"subgoal_velocity": False, "subgoal_threshold": (0.4,) * 5})


@pytest.mark.parametrize("domain", ["ant", "point"])
def test_reward_and_termination_at_the_goal(domain):
    env = hacx_envs.load(domain, "four_rooms", task_kwargs={"random": 0})
    ts = env.reset()
    assert ts.first()
    zero = np.zeros(env.action_spec().shape)
    ts = env.step(zero)
    assert ts.reward == -1.0 and ts.discount == 1.0 and ts.mid() and not env.task.reached
    # Put the robot on the goal: the next step is the last, with reward 0 and discount 0.
    env.physics.data.qpos[:2] = env.task.goal
    env.physics.forward()
    ts = env.step(zero)
    assert env.task.reached and ts.reward == 0.0 and ts.discount == 0.0 and ts.last()


def test_goal_test_is_hacs_less_or_equal():
    env = hacx_envs.load("point", "reacher", task_kwargs={"random": 0})  # threshold 0.5
    env.reset()
    env.physics.data.qpos[:2] = (1.5, -0.5)
    env.task.set_goal(env.physics, [1.0, 0.0])
    assert env.task.reached
    assert env.task.hierarchy_spec.end_goal.achieved([1.0, 0.0], [1.5, -0.5])
    env.physics.data.qpos[:2] = (1.5 + 1e-9, -0.5)
    env.task.set_goal(env.physics, [1.0, 0.0])
    assert not env.task.reached


def test_set_goal_moves_goal_and_marker():
    env = hacx_envs.load("point", "reacher", task_kwargs={"random": 0})
    env.reset()
    env.task.set_goal(env.physics, [1.0, -2.0])
    assert np.array_equal(env.task.goal, [1.0, -2.0])
    assert np.allclose(env.physics.data.mocap_pos[0, :2], [1.0, -2.0])
    assert np.array_equal(env.step(np.zeros(2)).observation["goal"], [1.0, -2.0])


@pytest.mark.parametrize("max_actions", [1, 7, 200])
def test_episode_has_exactly_max_actions_steps(max_actions):
    env = hacx_envs.load("point", "four_rooms", task_kwargs={"random": 0, "max_actions": max_actions})
    assert env.task.hierarchy_spec.max_actions == max_actions
    env.reset()
    n = 0
    while True:
        ts = env.step(np.zeros(2))
        n += 1
        if ts.last():
            break
    assert n == max_actions and ts.discount == 1.0  # a time-out is not terminal
    assert env.step(np.zeros(2)).step_type == dm_env.StepType.FIRST


def test_default_point_episode_and_time_limit_arithmetic():
    env = hacx_envs.load("point", "four_rooms", task_kwargs={"random": 0})
    assert env.task.hierarchy_spec.max_actions == 200
    # control.Environment ends at step_count >= time_limit / (timestep * n_sub_steps).
    for module in (ant, point):
        dt = 0.02 if module is ant else 0.05
        for n in (1, 2, 3, 499, 500, 700, 2500, 3000, 12345):
            limit = navigation.time_limit_seconds(n) / (dt * module.N_SUB_STEPS)
            assert n - 1 < limit <= n


def test_max_actions_or_time_limit():
    env = hacx_envs.load("ant", "reacher", task_kwargs={"time_limit": 3.0})
    assert env.task.hierarchy_spec.max_actions == 10
    with pytest.raises(ValueError, match="not both"):
        hacx_envs.load("ant", "reacher", task_kwargs={"time_limit": 3.0, "max_actions": 10})


def test_ant_episode_length_and_defaults():
    env = hacx_envs.load("ant", "spiral_maze", task_kwargs={"random": 0, "max_actions": 3})
    states = rollout_states(env, np.zeros((10, 8)))
    assert len(states) == 1 + 3
    defaults = {t: hacx_envs.load("ant", t).task.hierarchy_spec.max_actions for t in TASKS}
    assert defaults == {"four_rooms": 700, "open_field": 2500, "spiral_maze": 3000, "reacher": 500}


@pytest.mark.parametrize("domain", ["ant", "point"])
def test_same_seed_same_actions_same_trajectory(domain):
    n_act = 8 if domain == "ant" else 2
    actions = np.random.RandomState(0).uniform(-1, 1, size=(40, n_act))
    runs = []
    for _ in range(2):
        env = hacx_envs.load(domain, "four_rooms", task_kwargs={"random": 3})
        runs.append((rollout_states(env, actions), env.task.goal))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    other = hacx_envs.load(domain, "four_rooms", task_kwargs={"random": 4})
    assert not np.array_equal(rollout_states(other, actions)[0], runs[0][0][0])


def test_seeded_episodes_differ_and_reacher_start_is_far_from_goal():
    env = hacx_envs.load("point", "reacher", task_kwargs={"random": 0})
    seen = set()
    for _ in range(20):
        ts = env.reset()
        xy = ts.observation["state"][:2]
        assert np.linalg.norm(xy - env.task.goal) > 8.0
        seen.add(tuple(np.round(env.task.goal, 6)))
    assert len(seen) == 20


def test_markers_move_and_hide():
    env = hacx_envs.load("ant", "four_rooms", task_kwargs={"random": 0})
    env.reset()
    mocap = env.physics.data.mocap_pos
    assert np.allclose(mocap[0, :2], env.task.goal)
    assert np.all(mocap[1:, 2] == arena.HIDDEN_Z)  # subgoal markers start hidden
    env.task.set_markers(env.physics, subgoals=[[1, 2, 0.6, 0, 0], [3, 4, 0.5, 0, 0]])
    assert np.allclose(mocap[1], [1, 2, 0.6]) and np.allclose(mocap[2], [3, 4, 0.5])
    assert np.all(mocap[3:, 2] == arena.HIDDEN_Z)
    assert np.allclose(env.physics.named.data.site_xpos["subgoal_marker0"], [1, 2, 0.6])
    env.task.set_markers(env.physics, goal=[-1, -1], subgoals=[])
    assert np.allclose(mocap[0], [-1, -1, 0.5]) and np.all(mocap[1:, 2] == arena.HIDDEN_Z)
    with pytest.raises(ValueError):
        env.task.set_markers(env.physics, subgoals=[[0, 0]] * (arena.N_SUBGOAL_MARKERS + 1))
    # Markers are sites: they never collide.
    assert env.physics.model.nsite == 1 + arena.N_SUBGOAL_MARKERS


@pytest.mark.parametrize("domain", ["ant", "point"])
def test_hierarchy_spec_pickles_for_worker_processes(domain):
    spec = hacx_envs.load(domain, "spiral_maze").task.hierarchy_spec
    copy = pickle.loads(pickle.dumps(spec))
    s = np.ones((2, spec.state_dim))
    assert np.array_equal(copy.project_subgoal(s), spec.project_subgoal(s))
    assert copy.max_actions == spec.max_actions


def test_cameras_top_first_then_track():
    # torchrl's DMControlWrapper renders camera_id=0 by default: the top-down view.
    for domain in ("ant", "point"):
        m = hacx_envs.load(domain, "four_rooms").physics.model
        assert [m.camera(i).name for i in range(m.ncam)] == ["top", "track"]


def test_importing_hacx_envs_does_not_import_torch():
    code = "import sys, hacx_envs; hacx_envs.load('point', 'reacher'); assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("domain", ["ant", "point"])
def test_random_rooms_task_starts_and_ends_in_different_rooms(domain):
    env = hacx_envs.load(domain, "four_rooms", task_kwargs={"random": 0, "rooms": "random"})
    layout = env.task.layout
    pairs = set()
    for _ in range(30):
        ts = env.reset()
        start, goal = ts.observation["state"][:2], ts.observation["goal"]
        pairs.add((layout.room_of(goal), layout.room_of(start)))
    assert all(g != s and g >= 0 and s >= 0 for g, s in pairs) and len(pairs) >= 6
    with pytest.raises(ValueError, match="rooms must be one of"):
        hacx_envs.load(domain, "four_rooms", task_kwargs={"rooms": "nope"})


# -- make_task: your own maze -----------------------------------------------------------------


def _spec_fields(spec):
    spaces = [(s.low.tolist(), s.high.tolist(), s.threshold.tolist(), s.names) for s in (spec.end_goal, spec.subgoal)]
    return (spec.state_dim, spec.action_low.tolist(), spec.action_high.tolist(), spaces,
            spec.project_end_goal, spec.project_subgoal)


@pytest.mark.parametrize("walker", ["ant", "point"])
@pytest.mark.parametrize("rooms", ["diagonal", "random"])
def test_make_task_derives_the_hierarchy_spec_as_the_built_in_tasks(walker, rooms):
    built_in = hacx_envs.load(walker, "four_rooms", task_kwargs={"rooms": rooms}).task.hierarchy_spec
    custom = hacx_envs.make_task(walker, layouts.four_rooms(rooms), max_actions=123).task.hierarchy_spec
    assert _spec_fields(custom) == _spec_fields(built_in) and custom.max_actions == 123


@pytest.mark.parametrize("walker", ["ant", "point"])
def test_user_grid_loads_and_its_start_and_goal_regions_are_honoured(walker):
    env = hacx_envs.make_task(walker, USER_GRID, random=0)
    layout = env.task.layout
    clearance = (ant if walker == "ant" else point).CLEARANCE
    assert layout.name == "user_maze" and layout.half_size == 7.0
    # the S and G rectangles ([-7, -3] x [1, 5] and [3, 7] x [-1, 3]) shrunk by the clearance
    c = clearance
    assert np.allclose(layout.start.low, [-7 + c, 1 + c]) and np.allclose(layout.goal.high, [7 - c, 3 - c])
    for _ in range(20):
        ts = env.reset()
        xy = ts.observation["state"][:2]
        assert layout.start.contains(xy) and layout.goal.contains(ts.observation["goal"])
        assert layout.is_free(xy, margin=clearance - 1e-9)


@pytest.mark.parametrize("speed", [1.0, 0.2])
def test_user_grid_walls_block_the_point(speed):
    env = hacx_envs.make_task("point", USER_GRID, random=0, speed=speed, max_actions=500)
    env.reset()
    env.physics.data.qpos[:] = (-3.0, 2.0)  # left of the wall column x in [-1, 1], y in [-1, 5]
    env.physics.data.qvel[:] = 0.0
    for _ in range(40):  # >= 8 m of push at the slow speed
        state = env.step(np.array([1.0, 0.0])).observation["state"]
    assert point.RADIUS - 0.1 <= -1.0 - state[0] <= point.RADIUS + 0.01 and np.isclose(state[1], 2.0)


def test_default_max_actions_is_five_times_the_shortest_path():
    corridor = "cell: 2\n#########\n#S.....G#\n#########"
    # Point (clearance 0.5): S and G are 1 m squares centred at x = -6 and 6; the BFS cells
    # (0.125 m, origin -7) of those centres lie at -5.9375 and 6.0625, so the path is 12 m,
    # plus both half-diagonals: L = 12 + sqrt(2) = 13.414 m; 5 L / speed actions, rounded up.
    assert hacx_envs.make_task("point", corridor).task.hierarchy_spec.max_actions == 68
    assert hacx_envs.make_task("point", corridor, speed=0.2).task.hierarchy_spec.max_actions == 336
    # Ant (clearance 1): S and G shrink to the points -6 and 6; BFS cells of 0.25 m: 12 m at 0.2 m per action.
    assert ant.METRES_PER_ACTION == 0.2
    assert hacx_envs.make_task("ant", corridor).task.hierarchy_spec.max_actions == 300
    assert hacx_envs.make_task("point", corridor, max_actions=7).task.hierarchy_spec.max_actions == 7


def test_bad_custom_tasks_are_refused_with_one_line():
    # A 1.2 m corridor: the ball passes, the ant (1 m clearance, 1.5 m corridors) does not.
    narrow = "cell: 1.2\n##########\n#SS####GG#\n#SS....GG#\n##########"
    assert hacx_envs.make_task("point", narrow).task.layout.name == "grid"
    cases = [
        (("ant", narrow), {}, "unreachable from the start for a robot that keeps 1 m"),
        (("point", "cell: 1\n#####\n#S#G#\n#####"), {}, "unreachable"),
        (("point", "cell: 1\n#####\n#..G#\n#####"), {}, "no start"),
        (("robot", USER_GRID), {}, "Walker 'robot' does not exist"),
        (("point", layouts.four_rooms()), {"cell": 2.0}, "cell is for text grids"),
    ]
    # 0.3 m left of the centre cross (x >= -0.5)
    touching = dataclasses.replace(layouts.four_rooms(), start=layouts.Region([-1.0, -3.0], [-0.8, -2.0]))
    cases.append((("point", touching), {}, "start region comes within 0.30 m of a wall; the robot needs 0.5 m"))
    for args, kwargs, message in cases:
        with pytest.raises(ValueError, match=re.escape(message)) as info:
            hacx_envs.make_task(*args, **kwargs)
        assert "\n" not in str(info.value)
