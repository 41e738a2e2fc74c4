"""Ant domain: HAC's ant (RK4, 0.02 s x 15 substeps = 0.3 s per action) in the layouts.

Tasks: ``four_rooms``, ``open_field``, ``spiral_maze``, ``reacher``. The robot is HAC's
ant (gym's ant with density 5 and motor gear 15, as in HAC's four rooms; HAC's reacher
used gear 16: pass ``gear=16``). State = qpos (15) + qvel (14) = 29-D; 8 motors in [-1, 1]
in the order hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3.

``subgoal_velocity=False`` drops HAC's velocity targets from the subgoal space: subgoal =
(x, y, z) instead of (x, y, z, vx, vy) (this project's option; docs/results.md shows that
random velocity targets keep level 0 from learning to walk).

If the torso turns upside down, it is set upright in place after the step (paper: "if
the ant flips on its back, we automatically flip the ant back on its feet in place").
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import mujoco as mj
import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.utils import containers

from . import arena, layouts
from .goal_spec import GoalSpace, HierarchySpec
from .navigation import NavigationTask, check_layout, path_max_actions, resolve_max_actions, time_limit_seconds

SUITE = containers.TaggedTasks()

N_SUB_STEPS = 15  # x timestep 0.02 = 0.3 s per action (HAC)
STATE_DIM = 29
INIT_HEIGHT = 0.55
# HAC's initial pose: torso at INIT_HEIGHT, upright, then the 8 joint angles (rad).
INIT_JOINTS = np.array([0.0, 1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0])
SUBGOAL_Z_MAX = 1.0
SUBGOAL_V_MAX = 3.0
# m per action of HAC's released ant policies in this env: level 0 walking straight 0.18
# (four-rooms policy), their greedy episodes' paths 0.20-0.21; docs/envs.md "Point speed".
METRES_PER_ACTION = 0.2
# Distance the torso's centre keeps from walls in a custom layout: the legs reach 0.95 m in
# HAC's initial pose.
CLEARANCE = 1.0


@dataclasses.dataclass(frozen=True)
class _Defaults:
    max_actions: int
    goal_threshold: float
    subgoal_threshold: tuple[float, float, float, float, float]


# HAC's numbers for four_rooms and reacher; this project's choices for the long tasks.
_DEFAULTS = {
    "four_rooms": _Defaults(700, 0.4, (0.4, 0.4, 0.2, 0.8, 0.8)),
    "reacher": _Defaults(500, 0.5, (0.5, 0.5, 0.2, 0.5, 0.5)),
    "open_field": _Defaults(2500, 1.0, (0.5, 0.5, 0.2, 0.8, 0.8)),
    "spiral_maze": _Defaults(3000, 0.75, (0.5, 0.5, 0.2, 0.8, 0.8)),
}

_OPTION = '<option timestep="0.02" integrator="RK4"/>'
_DEFAULT = """      <joint armature="1" damping="1" limited="true"/>
      <geom conaffinity="0" condim="3" density="5.0" friction="1 0.5 0.5" margin="0.01" rgba="0.8 0.6 0.4 1"/>"""
# HAC's floor and walls share the ant's geom defaults; contacts add margins and take the max friction.
_SURFACE = 'friction="1 0.5 0.5" margin="0.01"'


def _leg(i: int, dx: float, dy: float, ankle_axis: str, ankle_range: str) -> str:
    """One leg: a fixed hip segment, a hip joint (yaw), an ankle joint and the lower leg."""
    return f"""      <body name="leg{i}" pos="0 0 0">
        <geom name="aux{i}_geom" type="capsule" size="0.08" fromto="0 0 0 {0.2 * dx:g} {0.2 * dy:g} 0"/>
        <body name="aux{i}" pos="{0.2 * dx:g} {0.2 * dy:g} 0">
          <joint name="hip_{i}" type="hinge" axis="0 0 1" range="-30 30"/>
          <geom name="leg{i}_geom" type="capsule" size="0.08" fromto="0 0 0 {0.2 * dx:g} {0.2 * dy:g} 0"/>
          <body name="foot{i}" pos="{0.2 * dx:g} {0.2 * dy:g} 0">
            <joint name="ankle_{i}" type="hinge" axis="{ankle_axis}" range="{ankle_range}"/>
            <geom name="ankle{i}_geom" type="capsule" size="0.08" fromto="0 0 0 {0.4 * dx:g} {0.4 * dy:g} 0"/>
          </body>
        </body>
      </body>"""


def _robot() -> str:
    legs = "\n".join(
        (
            _leg(1, 1, 1, "-1 1 0", "30 70"),  # front left
            _leg(2, -1, 1, "1 1 0", "-70 -30"),  # front right
            _leg(3, -1, -1, "-1 1 0", "-70 -30"),  # back left
            _leg(4, 1, -1, "1 1 0", "30 70"),  # back right
        )
    )
    return f"""    <body name="torso" pos="0 0 {INIT_HEIGHT}" childclass="robot">
      <camera name="track" mode="trackcom" pos="0 -5 5" xyaxes="1 0 0 0 0.7071 0.7071"/>
      <joint name="root" type="free" armature="0" damping="0" limited="false" margin="0.01"/>
      <geom name="torso_geom" type="sphere" size="0.25"/>
{legs}
    </body>"""


def make_model(layout: layouts.Layout, gear: float = 15.0, goal_threshold: float = 0.4,
               subgoal_threshold: Sequence[float] = (0.4, 0.4, 0.2)) -> str:
    """The ant's MJCF in ``layout``; markers are boxes the size of the success regions."""
    motors = "\n".join(
        f'    <motor joint="{j}" ctrllimited="true" ctrlrange="-1 1" gear="{gear:g}"/>'
        for j in ("hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3")
    )
    return arena.model_xml(
        "ant",
        layout,
        option=_OPTION,
        default=_DEFAULT,
        robot=_robot(),
        actuator=motors,
        floor_collides=True,
        surface=_SURFACE,
        goal_size=(goal_threshold, goal_threshold, 0.2),
        subgoal_size=tuple(subgoal_threshold[:3]),
    )


def project_end_goal(state: np.ndarray) -> np.ndarray:
    """Torso (x, y) of states (..., 29)."""
    return np.array(np.asarray(state)[..., :2])


_SUBGOAL_INDEX = np.array([0, 1, 2, 15, 16])  # x, y, z, vx, vy (qvel starts at 15)
_SUBGOAL_LOW = np.array([-np.inf, -np.inf, -np.inf, -SUBGOAL_V_MAX, -SUBGOAL_V_MAX])
_SUBGOAL_HIGH = np.array([np.inf, np.inf, SUBGOAL_Z_MAX, SUBGOAL_V_MAX, SUBGOAL_V_MAX])


def project_subgoal(state: np.ndarray) -> np.ndarray:
    """HAC's subgoal projection: (x, y, min(z, 1), clip(vx, +-3), clip(vy, +-3)) of states (..., 29).

    z is only clipped above (HAC). One gather and one clip: this runs after every
    primitive action in the collector.
    """
    return np.clip(np.asarray(state)[..., _SUBGOAL_INDEX], _SUBGOAL_LOW, _SUBGOAL_HIGH)


def project_subgoal_position(state: np.ndarray) -> np.ndarray:
    """(x, y, min(z, 1)) of states (..., 29): HAC's subgoal without the velocities."""
    return np.minimum(np.asarray(state)[..., :3], _SUBGOAL_HIGH[:3])


def hierarchy_spec(
    layout: layouts.Layout, max_actions: int, goal_threshold: float, subgoal_threshold: Sequence[float],
    subgoal_velocity: bool = True,
) -> HierarchySpec:
    """End goal = torso (x, y) in the arena; subgoal = (x, y, z, vx, vy) as in HAC, or (x, y, z)."""
    dims = 5 if subgoal_velocity else 3
    if len(subgoal_threshold) != dims:
        raise ValueError(
            f"ant: subgoal_threshold needs {dims} values {('x', 'y', 'z', 'vx', 'vy')[:dims]} with "
            f"subgoal_velocity={subgoal_velocity}, got {tuple(subgoal_threshold)}"
        )
    end_goal = GoalSpace(layout.low, layout.high, [goal_threshold] * 2, names=("x", "y"))
    subgoal = GoalSpace(
        np.concatenate((layout.low, [0.0, -SUBGOAL_V_MAX, -SUBGOAL_V_MAX][: dims - 2])),
        np.concatenate((layout.high, [SUBGOAL_Z_MAX, SUBGOAL_V_MAX, SUBGOAL_V_MAX][: dims - 2])),
        subgoal_threshold,
        names=("x", "y", "z", "vx", "vy")[:dims],
    )
    return HierarchySpec(
        state_dim=STATE_DIM,
        action_low=-np.ones(8),
        action_high=np.ones(8),
        end_goal=end_goal,
        subgoal=subgoal,
        project_end_goal=project_end_goal,
        project_subgoal=project_subgoal if subgoal_velocity else project_subgoal_position,
        max_actions=max_actions,
    )


class Physics(mujoco.Physics):
    """Physics for the ant domain."""

    def torso_upright(self) -> float:
        """World z component of the torso's z axis (1 upright, -1 on its back), from qpos."""
        _, x, y, _ = self.data.qpos[3:7]
        return float(1.0 - 2.0 * (x * x + y * y))

    def set_pose(self, xy: np.ndarray, yaw: float = 0.0) -> None:
        """HAC's initial pose at ``xy`` facing ``yaw``, at rest (no mj_forward)."""
        qpos = self.data.qpos
        qpos[0:2] = xy
        qpos[2] = INIT_HEIGHT
        qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        qpos[7:15] = INIT_JOINTS
        self.data.qvel[:] = 0.0

    def set_upright(self) -> None:
        """Back on its feet in place: same (x, y) and heading, initial pose, at rest."""
        w, x, y, z = self.data.qpos[3:7]
        # Heading of the torso's x axis projected on the floor (well defined when upside down).
        yaw = float(np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z)))
        self.set_pose(self.data.qpos[:2].copy(), yaw)
        mj.mj_forward(self.model.ptr, self.data.ptr)


class AntNavigation(NavigationTask):
    """Reach an (x, y) goal with the ant; upside-down ants are set upright in place.

    ``flip_threshold``: the torso counts as flipped when the world z component of its
    z axis is below it (0.0: tilted more than 90 degrees).
    """

    marker_height = 0.5
    subgoal_z_index = 2

    def __init__(self, layout: layouts.Layout, spec: HierarchySpec, flip_threshold: float = 0.0, random=None):
        super().__init__(layout, spec, random=random)
        self._flip_threshold = float(flip_threshold)

    def place(self, physics: Physics, xy: np.ndarray) -> None:
        physics.set_pose(xy)

    def after_step(self, physics: Physics) -> None:
        if physics.torso_upright() < self._flip_threshold:
            physics.set_upright()
            self._flips += 1
        super().after_step(physics)


def _make(
    layout: layouts.Layout,
    defaults: _Defaults,
    time_limit: Optional[float],
    random,
    environment_kwargs: Optional[dict],
    max_actions: Optional[int],
    gear: float,
    goal_threshold: Optional[float],
    subgoal_threshold: Optional[Sequence[float]],
    flip_threshold: float,
    subgoal_velocity: bool,
) -> control.Environment:
    max_actions = resolve_max_actions(max_actions, time_limit, defaults.max_actions)
    goal_threshold = defaults.goal_threshold if goal_threshold is None else float(goal_threshold)
    if subgoal_threshold is None:
        subgoal_threshold = defaults.subgoal_threshold[: 5 if subgoal_velocity else 3]
    subgoal_threshold = tuple(subgoal_threshold)
    spec = hierarchy_spec(layout, max_actions, goal_threshold, subgoal_threshold, subgoal_velocity)
    physics = Physics.from_xml_string(make_model(layout, gear, goal_threshold, subgoal_threshold))
    task = AntNavigation(layout, spec, flip_threshold=flip_threshold, random=random)
    return control.Environment(
        physics,
        task,
        time_limit=time_limit_seconds(max_actions),
        n_sub_steps=N_SUB_STEPS,
        legacy_step=False,
        **(environment_kwargs or {}),
    )


@SUITE.add()
def four_rooms(time_limit=None, random=None, environment_kwargs=None, *, max_actions=None, gear=15.0,
               goal_threshold=None, subgoal_threshold=None, flip_threshold=0.0,
               subgoal_velocity=True, rooms="diagonal") -> control.Environment:
    """HAC's four rooms (700 actions); ``rooms``: ``"diagonal"`` (the paper's task, bottom-left
    room to top-right room) or ``"random"`` (HAC's: random goal room, start in another)."""
    return _make(layouts.four_rooms(rooms), _DEFAULTS["four_rooms"], time_limit, random, environment_kwargs,
                 max_actions, gear, goal_threshold, subgoal_threshold, flip_threshold, subgoal_velocity)


@SUITE.add()
def open_field(time_limit=None, random=None, environment_kwargs=None, *, max_actions=None, gear=15.0,
               goal_threshold=None, subgoal_threshold=None, flip_threshold=0.0,
               subgoal_velocity=True) -> control.Environment:
    """A 450 m field; centre to near the top-right corner, >= 301 m (2,500 actions)."""
    return _make(layouts.open_field(), _DEFAULTS["open_field"], time_limit, random, environment_kwargs,
                 max_actions, gear, goal_threshold, subgoal_threshold, flip_threshold, subgoal_velocity)


@SUITE.add()
def spiral_maze(time_limit=None, random=None, environment_kwargs=None, *, max_actions=None, gear=15.0,
                goal_threshold=None, subgoal_threshold=None, flip_threshold=0.0,
                subgoal_velocity=True) -> control.Environment:
    """The 51 m spiral; centre to the outer end, 366 m of corridor (3,000 actions)."""
    return _make(layouts.spiral_maze(), _DEFAULTS["spiral_maze"], time_limit, random, environment_kwargs,
                 max_actions, gear, goal_threshold, subgoal_threshold, flip_threshold, subgoal_velocity)


@SUITE.add()
def reacher(time_limit=None, random=None, environment_kwargs=None, *, max_actions=None, gear=15.0,
            goal_threshold=None, subgoal_threshold=None, flip_threshold=0.0, subgoal_velocity=True,
            half_width=11.75, sample_range=9.5, min_distance=8.0) -> control.Environment:
    """HAC's ant reacher cage; start and goal anywhere in +-9.5, > 8 m apart (500 actions)."""
    layout = layouts.reacher(half_width=half_width, sample_range=sample_range, min_distance=min_distance)
    return _make(layout, _DEFAULTS["reacher"], time_limit, random, environment_kwargs,
                 max_actions, gear, goal_threshold, subgoal_threshold, flip_threshold, subgoal_velocity)


def make_task(layout: layouts.Layout, time_limit=None, random=None, environment_kwargs=None, *, max_actions=None,
              gear=15.0, goal_threshold=None, subgoal_threshold=None, flip_threshold=0.0,
              subgoal_velocity=True) -> control.Environment:
    """A task in a custom ``layout`` (use ``hacx_envs.make_task`` for text grids).

    Thresholds as ``four_rooms`` (HAC's); ``max_actions`` by default ``navigation.PATH_BUDGET``
    x the actions the layout's shortest path takes at ``METRES_PER_ACTION``. Refuses
    (``ValueError``) start or goal regions within ``CLEARANCE`` of a wall and goals the ant
    cannot reach.
    """
    length = check_layout(layout, CLEARANCE)
    if max_actions is None and time_limit is None:
        max_actions = path_max_actions(length, METRES_PER_ACTION)
    return _make(layout, _DEFAULTS["four_rooms"], time_limit, random, environment_kwargs,
                 max_actions, gear, goal_threshold, subgoal_threshold, flip_threshold, subgoal_velocity)
