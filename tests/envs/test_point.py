"""The point: dynamics, walls that stop it, and every layout solvable along a BFS path."""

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
