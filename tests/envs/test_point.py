"""The point: dynamics, walls that stop it, and every layout solvable along a BFS path."""

import pickle

import numpy as np
import pytest

import hacx_envs
from hacx_envs import layouts, point


def _env(task, **kwargs):
    env = hacx_envs.load("point", task, task_kwargs={"random": 0, **kwargs})
    env.reset()
    return env


def _place(env, xy):
    env.physics.data.qpos[:] = xy
    env.physics.data.qvel[:] = 0.0
    env.physics.forward()


def test_about_one_metre_per_action_at_full_force():
    env = _env("open_field")
    x = [env.physics.data.qpos[0]]
    for _ in range(6):
        x.append(env.step(np.array([1.0, 0.0])).observation["state"][0])
    steps = np.diff(x)
    assert 0.5 < steps[0] < 1.0  # accelerating (time constant 0.1 s)
    assert np.allclose(steps[2:], 1.0, atol=0.01)
    assert env.task.flips == 0


@pytest.mark.parametrize(
    "task,start,push,face",
    [
        ("four_rooms", (-3.0, -2.0), (1.0, 0.0), -0.5),  # into the centre cross
        ("four_rooms", (-5.0, 5.0), (0.0, 1.0), 8.0),  # into the outer wall
        ("reacher", (0.0, 0.0), (-1.0, 0.0), -11.75),  # into the cage wall
        ("spiral_maze", (0.0, 0.0), (0.0, -1.0), -1.5),  # from the centre cell into the wall below
    ],
)
def test_point_pushed_into_a_wall_does_not_pass(task, start, push, face):
    env = _env(task, max_actions=1000)
    _place(env, start)
    push = np.array(push)
    axis = int(np.argmax(np.abs(push)))
    sign = np.sign(push[axis])
    for _ in range(40):
        state = env.step(push).observation["state"]
    # Pressed at full force, the ball's centre rests about a radius before the wall face
    # (soft contact penetrates a little) and it has not moved sideways.
    gap = sign * (face - state[axis])
    assert point.RADIUS - 0.1 <= gap <= point.RADIUS + 0.01, (task, state)
    assert np.isclose(state[1 - axis], start[1 - axis])


# Grid cell (m) per layout for the planner: fine enough for 3 m doorways and corridors.
_CELL = {"four_rooms": 0.25, "reacher": 0.5, "spiral_maze": 0.5, "open_field": 2.0}


def _follow(env, path, lookahead):
    """Pure pursuit along ``path`` until the episode ends; returns the last TimeStep."""
    i = 0
    while True:
        pos = env.physics.data.qpos[:2]
        # Advance along the path while its points are within the look-ahead distance.
        while i < len(path) - 1 and np.linalg.norm(path[i] - pos) < lookahead:
            i += 1
        target = path[i] if i < len(path) - 1 else env.task.goal
        ts = env.step(np.clip(target - pos, -1.0, 1.0))  # ~1 m per action at full force
        if ts.last():
            return ts


@pytest.mark.parametrize("task", sorted(_CELL))
def test_scripted_bfs_controller_reaches_the_goal(task):
    """Doorways and corridors are passable, within the default episode length."""
    env = hacx_envs.load("point", task, task_kwargs={"random": 1})
    ts = env.reset()
    layout = env.task.layout
    grid = layouts.occupancy_grid(layout, cell=_CELL[task], margin=point.RADIUS + 0.15)
    path = layouts.shortest_path(grid, ts.observation["state"][:2], env.task.goal, diagonal=True)
    ts = _follow(env, path, lookahead=max(1.0, _CELL[task]))
    assert env.task.reached and ts.reward == 0.0 and ts.discount == 0.0, ts.observation
    assert np.all(layout.is_free(ts.observation["state"][:2]))


def _full_force_steps(env, n=6):
    x = [env.physics.data.qpos[0]]
    for _ in range(n):
        x.append(env.step(np.array([1.0, 0.0])).observation["state"][0])
    return np.diff(x)


def _first_action_from_rest(speed):
    """MuJoCo's Euler with implicit joint damping: v' = (v + dt F / m) / (1 + dt c / m), x' = x + dt v'."""
    dt, c, f = 0.05, point.DAMPING, point.DAMPING * speed / 0.3
    v = x = 0.0
    for _ in range(6):
        v = (v + dt * f / point.MASS) / (1 + dt * c / point.MASS)
        x += dt * v
    return x


@pytest.mark.parametrize("speed", [None, 0.2, 0.5])
def test_distance_per_full_force_action_is_the_speed(speed):
    kwargs = {} if speed is None else {"speed": speed}
    steps = _full_force_steps(_env("open_field", **kwargs))
    s = 1.0 if speed is None else speed
    # 0.696 s: the time constant stays (rel 1e-5: the XML writes the gear with 6 digits)
    assert steps[0] == pytest.approx(_first_action_from_rest(s), rel=1e-5)
    assert np.allclose(steps[3:], s, rtol=1e-3)  # at top speed: s per 0.3 s action


def test_default_speed_is_todays_point():
    """speed=1.0 (the default) builds the point every earlier result used: same XML, limits, spec."""
    layout = layouts.four_rooms()
    xml = point.make_model(layout)
    assert xml == point.make_model(layout, speed=1.0) and 'gear="33.3333"' in xml
    for task, n in (("four_rooms", 200), ("reacher", 100), ("open_field", 800), ("spiral_maze", 1000)):
        assert hacx_envs.load("point", task).task.hierarchy_spec.max_actions == n
    spec = hacx_envs.load("point", "four_rooms", task_kwargs={"subgoal_velocity": True}).task.hierarchy_spec
    assert spec.project_subgoal is point.project_subgoal_velocity and np.allclose(spec.subgoal.high[2:], 3.5)


def test_slow_point_stretches_default_action_limits_and_velocity_bounds():
    for task, n in (("four_rooms", 1000), ("reacher", 500), ("open_field", 4000), ("spiral_maze", 5000)):
        spec = hacx_envs.load("point", task, task_kwargs={"speed": point.ANT_SPEED}).task.hierarchy_spec
        assert spec.max_actions == n  # ceil(default / 0.2)
    given = hacx_envs.load("point", "spiral_maze", task_kwargs={"speed": 0.2, "max_actions": 1500})
    assert given.task.hierarchy_spec.max_actions == 1500  # an explicit limit is not scaled
    spec = hacx_envs.load("point", "reacher", task_kwargs={"speed": 0.2, "subgoal_velocity": True}).task.hierarchy_spec
    assert np.allclose(spec.subgoal.high[2:], 0.7) and np.allclose(spec.subgoal.low[2:], -0.7)
    assert np.allclose(spec.project_subgoal(np.array([0.0, 1.0, 2.0, -0.5])), [0.0, 1.0, 0.7, -0.5])
    assert np.allclose(pickle.loads(pickle.dumps(spec)).project_subgoal(np.array([0, 0, -3.0, 0])), [0, 0, -0.7, 0])


@pytest.mark.parametrize("speed", [0, -0.2, float("nan"), float("inf"), "fast"])
def test_bad_speed_is_refused(speed):
    with pytest.raises(ValueError, match="speed"):
        hacx_envs.load("point", "four_rooms", task_kwargs={"speed": speed})


def test_speed_is_a_point_option_only():
    with pytest.raises(TypeError, match="speed"):
        hacx_envs.load("ant", "four_rooms", task_kwargs={"speed": 0.2})


def test_slow_point_solves_the_spiral_along_a_bfs_path_within_its_limit():
    env = hacx_envs.load("point", "spiral_maze", task_kwargs={"random": 1, "speed": point.ANT_SPEED})
    ts = env.reset()
    grid = layouts.occupancy_grid(env.task.layout, cell=0.5, margin=point.RADIUS + 0.15)
    path = layouts.shortest_path(grid, ts.observation["state"][:2], env.task.goal, diagonal=True)
    ts = _follow(env, path, lookahead=1.0)
    assert env.task.reached and ts.discount == 0.0
    steps = env._step_count  # noqa: SLF001 - the actions the scripted controller needed
    assert 366 / point.ANT_SPEED * 0.9 < steps < env.task.hierarchy_spec.max_actions
