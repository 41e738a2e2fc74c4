"""Point domain: a cheap twin of the ant tasks for fast experiments and tests.

A ball (radius 0.35 m, 1 kg) on two slide joints (x, y) driven by two force motors in
[-1, 1]. Joint damping gives a 0.1 s time constant and a top speed of ``speed`` m per
0.3 s action per axis at full force (task option ``speed``, default 1.0: 3.33 m/s);
actions last 0.3 s like the ant's (Euler, 0.05 s x 6 substeps). State = (x, y, vx, vy).
The ball never touches the floor (no floor contact to compute) and slides frictionlessly
along walls. It cannot flip. ``speed=ANT_SPEED`` (0.2) is the slow point: as far per
action as HAC's trained ant (``ant.METRES_PER_ACTION``; docs/envs.md, "Point speed").
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Optional

import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.utils import containers

from . import arena, layouts
from .goal_spec import GoalSpace, HierarchySpec
from .ant import METRES_PER_ACTION as ANT_SPEED
from .navigation import (CONTROL_TIMESTEP, NavigationTask, check_layout, path_max_actions, resolve_max_actions,
                         time_limit_seconds)

SUITE = containers.TaggedTasks()

N_SUB_STEPS = 6  # x timestep 0.05 = 0.3 s per action, as the ant
STATE_DIM = 4
RADIUS = 0.35
MASS = 1.0
DAMPING = 10.0  # N s/m: time constant MASS / DAMPING = 0.1 s
TOP_SPEED = 10.0 / 3.0  # m/s per axis at full force at speed 1.0: 1 m per 0.3 s action (gear())
SUBGOAL_V_MAX = 3.5  # velocity bounds of the optional (x, y, vx, vy) subgoal at speed 1.0
# Distance the ball's centre keeps from walls in a custom layout's start and goal regions.
CLEARANCE = RADIUS + 0.15


def check_speed(speed: float) -> float:
    """``speed`` as a float, or ValueError naming the allowed values."""
    try:
        value = float(speed)
    except (TypeError, ValueError):
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"point: speed (m per action at full force) must be a number > 0, got {speed!r}")
    return value


def gear(speed: float = 1.0) -> float:
    """Motor gear (N) for a top speed of ``speed`` m per action: damping x speed / 0.3 s (33.3 at 1.0)."""
    return DAMPING * speed / CONTROL_TIMESTEP


def scaled_max_actions(max_actions: int, speed: float) -> int:
    """A default episode length at speed 1.0, stretched to ``speed``: ceil(max_actions / speed)."""
    return int(np.ceil(max_actions / speed - 1e-9))


@dataclasses.dataclass(frozen=True)
class _Defaults:
    max_actions: int
    goal_threshold: float = 0.5
    subgoal_threshold: float = 0.5


# This project's choices: about 4-10x the actions a straight run at 1 m/action needs.
_DEFAULTS = {
    "four_rooms": _Defaults(200),  # ~20 m through two doorways
    "reacher": _Defaults(100),  # <= 27 m straight
    "open_field": _Defaults(800),  # >= 301 m diagonal (1.4 m/action diagonally)
    "spiral_maze": _Defaults(1000),  # 366 m of corridor
}

_OPTION = '<option timestep="0.05" integrator="Euler"/>'
_DEFAULT = f'      <joint damping="{DAMPING:g}" limited="false"/>'
_ROBOT = f"""    <body name="ball" pos="0 0 {RADIUS:g}" childclass="robot">
      <camera name="track" mode="trackcom" pos="0 -5 5" xyaxes="1 0 0 0 0.7071 0.7071"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <geom name="ball" type="sphere" size="{RADIUS:g}" mass="{MASS:g}" rgba="0.8 0.6 0.4 1"
            contype="1" conaffinity="1" condim="1" priority="1"/>
    </body>"""


def make_model(layout: layouts.Layout, goal_threshold: float = 0.5, subgoal_threshold: float = 0.5,
               speed: float = 1.0) -> str:
    """The point's MJCF in ``layout`` (``priority`` makes the ball's frictionless condim win)."""
    actuator = "\n".join(
        f'    <motor joint="{j}" ctrllimited="true" ctrlrange="-1 1" gear="{gear(speed):.6g}"/>' for j in ("x", "y")
    )
    return arena.model_xml(
        "point",
        layout,
        option=_OPTION,
        default=_DEFAULT,
        robot=_ROBOT,
        actuator=actuator,
        floor_collides=False,
        goal_size=(goal_threshold, goal_threshold, 0.2),
        subgoal_size=(subgoal_threshold, subgoal_threshold, 0.2),
    )


def project_end_goal(state: np.ndarray) -> np.ndarray:
    """(x, y) of states (..., 4)."""
    return np.array(np.asarray(state)[..., :2])


def project_subgoal_velocity(state: np.ndarray, v_max: float = SUBGOAL_V_MAX) -> np.ndarray:
    """(x, y, vx, vy) with the velocities clipped to the subgoal bounds +-``v_max``."""
    s = np.array(np.asarray(state)[..., :4])
    s[..., 2:] = np.clip(s[..., 2:], -v_max, v_max)
    return s


def hierarchy_spec(
    layout: layouts.Layout, max_actions: int, goal_threshold: float, subgoal_threshold: float,
    subgoal_velocity: bool = False, speed: float = 1.0,
) -> HierarchySpec:
    """End goal (x, y); subgoal (x, y), or (x, y, vx, vy) with ``subgoal_velocity``.

    The velocity bounds scale with ``speed`` (+-3.5 m/s at 1.0, 1.05x the top speed).
    """
    end_goal = GoalSpace(layout.low, layout.high, [goal_threshold] * 2, names=("x", "y"))
    if subgoal_velocity:
        v = np.full(2, SUBGOAL_V_MAX * speed)
        subgoal = GoalSpace(
            np.concatenate((layout.low, -v)), np.concatenate((layout.high, v)),
            [subgoal_threshold] * 4, names=("x", "y", "vx", "vy"),
        )
        # partial of a module-level function: the spec still pickles
        project = project_subgoal_velocity if speed == 1.0 else functools.partial(
            project_subgoal_velocity, v_max=SUBGOAL_V_MAX * speed)
    else:
        subgoal = GoalSpace(layout.low, layout.high, [subgoal_threshold] * 2, names=("x", "y"))
        project = project_end_goal
    return HierarchySpec(
        state_dim=STATE_DIM,
        action_low=-np.ones(2),
        action_high=np.ones(2),
        end_goal=end_goal,
        subgoal=subgoal,
        project_end_goal=project_end_goal,
        project_subgoal=project,
        max_actions=max_actions,
    )


class Physics(mujoco.Physics):
    """Physics for the point domain."""

    def set_pose(self, xy: np.ndarray) -> None:
        self.data.qpos[:] = xy
        self.data.qvel[:] = 0.0


class PointNavigation(NavigationTask):
    """Reach an (x, y) goal with the ball."""

    marker_height = RADIUS

    def place(self, physics: Physics, xy: np.ndarray) -> None:
        physics.set_pose(xy)


def _make(
    layout: layouts.Layout,
    defaults: _Defaults,
    time_limit: Optional[float],
    random,
    environment_kwargs: Optional[dict],
    max_actions: Optional[int],
    goal_threshold: Optional[float],
    subgoal_threshold: Optional[float],
    subgoal_velocity: bool,
    speed: float,
) -> control.Environment:
    """The environment of one task; ``defaults.max_actions`` is for speed 1.0 and is scaled to ``speed``."""
    speed = check_speed(speed)
    max_actions = resolve_max_actions(max_actions, time_limit, scaled_max_actions(defaults.max_actions, speed))
    goal_threshold = defaults.goal_threshold if goal_threshold is None else float(goal_threshold)
    subgoal_threshold = defaults.subgoal_threshold if subgoal_threshold is None else float(subgoal_threshold)
    spec = hierarchy_spec(layout, max_actions, goal_threshold, subgoal_threshold, subgoal_velocity, speed)
    physics = Physics.from_xml_string(make_model(layout, goal_threshold, subgoal_threshold, speed))
    task = PointNavigation(layout, spec, random=random)
    return control.Environment(
        physics,
        task,
        time_limit=time_limit_seconds(max_actions),
        n_sub_steps=N_SUB_STEPS,
        legacy_step=False,
        **(environment_kwargs or {}),
    )


# Every factory: ``speed`` is the metres per action at full force along one axis (1.0:
# today's point; ANT_SPEED: the ant's); a default ``max_actions`` is scaled by 1 / speed.
@SUITE.add()
def four_rooms(time_limit=None, random=None, environment_kwargs=None, *, max_actions=None,
               goal_threshold=None, subgoal_threshold=None, subgoal_velocity=False,
               rooms="diagonal", speed=1.0) -> control.Environment:
    """HAC's four rooms (200 actions at speed 1); ``rooms``: ``"diagonal"`` (the paper's task,
    bottom-left room to top-right room) or ``"random"`` (HAC's: random goal room, start in another)."""
    return _make(layouts.four_rooms(rooms), _DEFAULTS["four_rooms"], time_limit, random, environment_kwargs,
                 max_actions, goal_threshold, subgoal_threshold, subgoal_velocity, speed)


@SUITE.add()
def open_field(time_limit=None, random=None, environment_kwargs=None, *, max_actions=None,
               goal_threshold=None, subgoal_threshold=None, subgoal_velocity=False,
               speed=1.0) -> control.Environment:
    """A 450 m field; centre to near the top-right corner (800 actions at speed 1)."""
    return _make(layouts.open_field(), _DEFAULTS["open_field"], time_limit, random, environment_kwargs,
                 max_actions, goal_threshold, subgoal_threshold, subgoal_velocity, speed)


@SUITE.add()
def spiral_maze(time_limit=None, random=None, environment_kwargs=None, *, max_actions=None,
                goal_threshold=None, subgoal_threshold=None, subgoal_velocity=False,
                speed=1.0) -> control.Environment:
    """The 51 m spiral; centre to the outer end (1,000 actions at speed 1)."""
    return _make(layouts.spiral_maze(), _DEFAULTS["spiral_maze"], time_limit, random, environment_kwargs,
                 max_actions, goal_threshold, subgoal_threshold, subgoal_velocity, speed)


@SUITE.add()
def reacher(time_limit=None, random=None, environment_kwargs=None, *, max_actions=None,
            goal_threshold=None, subgoal_threshold=None, subgoal_velocity=False,
            half_width=11.75, sample_range=9.5, min_distance=8.0, speed=1.0) -> control.Environment:
    """HAC's reacher cage; start and goal anywhere in +-9.5, > 8 m apart (100 actions at speed 1)."""
    layout = layouts.reacher(half_width=half_width, sample_range=sample_range, min_distance=min_distance)
    return _make(layout, _DEFAULTS["reacher"], time_limit, random, environment_kwargs,
                 max_actions, goal_threshold, subgoal_threshold, subgoal_velocity, speed)


def make_task(layout: layouts.Layout, time_limit=None, random=None, environment_kwargs=None, *, max_actions=None,
              goal_threshold=None, subgoal_threshold=None, subgoal_velocity=False,
              speed=1.0) -> control.Environment:
    """A task in a custom ``layout`` (use ``hacx_envs.make_task`` for text grids).

    Thresholds as ``four_rooms``; ``max_actions`` by default ``navigation.PATH_BUDGET`` x the
    actions the layout's shortest path takes at ``speed``. Refuses (``ValueError``) start or
    goal regions within ``CLEARANCE`` of a wall and goals the ball cannot reach.
    """
    speed = check_speed(speed)
    length = check_layout(layout, CLEARANCE)
    if max_actions is None and time_limit is None:
        max_actions = path_max_actions(length, speed)
    return _make(layout, _DEFAULTS["four_rooms"], time_limit, random, environment_kwargs,
                 max_actions, goal_threshold, subgoal_threshold, subgoal_velocity, speed)
