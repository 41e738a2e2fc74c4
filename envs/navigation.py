"""The goal-reaching task both domains share: sparse reward, terminal at the goal, markers."""

from __future__ import annotations

import collections
from typing import Optional, Sequence

import numpy as np
from dm_control import mujoco
from dm_control.suite import base
from dm_env import specs

from . import arena, layouts
from .goal_spec import HierarchySpec
from .layouts import Layout

# Every task reads its physics every control step of 0.3 s (HAC's 15 x 0.02 s for the ant).
CONTROL_TIMESTEP = 0.3


def time_limit_seconds(max_actions: int, control_timestep: float = CONTROL_TIMESTEP) -> float:
    """The ``control.Environment`` time limit that ends an episode after exactly ``max_actions``.

    The environment ends the episode once ``step_count >= time_limit / control_timestep``;
    half a step below ``max_actions`` makes that exact despite float rounding.
    """
    return (max_actions - 0.5) * control_timestep


def resolve_max_actions(max_actions: Optional[int], time_limit: Optional[float], default: int) -> int:
    """A factory's episode length from ``max_actions`` or ``time_limit`` (seconds), not both."""
    if max_actions is not None and time_limit is not None:
        raise ValueError("give either max_actions or time_limit (seconds), not both")
    if time_limit is not None:
        return max(1, int(np.ceil(time_limit / CONTROL_TIMESTEP - 1e-9)))
    return int(default if max_actions is None else max_actions)


# A custom layout's default episode length: this many times the actions its shortest path takes.
PATH_BUDGET = 5
_MAX_BFS_CELLS = 1000  # per side: the reachability check stays well under a second


def _region_wall_distance(region: layouts.Region, layout: Layout) -> float:
    """Smallest distance from a point of ``region`` to a wall box or the interior's edge."""
    edge = float(np.min(np.concatenate((region.low + layout.half_size, layout.half_size - region.high))))
    for cx, cy, hx, hy in layout.walls:
        wall = layouts.Region([cx - hx, cy - hy], [cx + hx, cy + hy])
        edge = min(edge, region.distance_to(wall))
    return edge


def check_layout(layout: Layout, clearance: float) -> float:
    """Check a custom layout for a robot that keeps ``clearance`` m from walls; returns a path length.

    Refuses (``ValueError``, one line) a start, goal or room region closer than
    ``clearance`` to a wall, or a goal the robot cannot reach: an 8-connected BFS on a
    grid of ``clearance / 4`` cells (coarser on layouts over 1,000 cells wide) whose
    walls are inflated by ``clearance`` minus a cell. Returns that path's length from the
    start region's centre to the goal region's centre plus both regions' half-diagonals
    (an upper bound of the straight distance within them; the first room to the farthest
    other room for room layouts), in metres.
    """
    named = [(f"room {i}", r) for i, r in enumerate(layout.rooms)] or [("start", layout.start), ("goal", layout.goal)]
    for what, region in named:
        d = _region_wall_distance(region, layout)
        if d < clearance - 1e-9:
            raise ValueError(f"layout {layout.name!r}: the {what} region comes within {d:.2f} m of a wall; "
                             f"the robot needs {clearance:g} m")
    cell = max(clearance / 4, 2 * layout.half_size / _MAX_BFS_CELLS)
    grid = layouts.occupancy_grid(layout, cell=cell, margin=max(0.0, clearance - cell))
    regions = [r for _, r in named]
    longest = 0.0
    for other in regions[1:]:
        a, b = regions[0], other
        try:
            path = layouts.shortest_path(grid, (a.low + a.high) / 2, (b.low + b.high) / 2, diagonal=True)
        except ValueError:
            raise ValueError(f"layout {layout.name!r}: the goal is unreachable from the start for a robot that "
                             f"keeps {clearance:g} m from walls") from None
        reach = layouts.path_length(path) + sum(float(np.linalg.norm(r.high - r.low)) / 2 for r in (a, b))
        longest = max(longest, reach)
    return longest


def path_max_actions(length: float, metres_per_action: float) -> int:
    """A custom layout's default episode length: ``PATH_BUDGET`` x the actions ``length`` takes."""
    return max(1, int(np.ceil(PATH_BUDGET * length / metres_per_action - 1e-9)))


class NavigationTask(base.Task):
    """Move the robot's (x, y) into a goal region of a :class:`Layout`.

    Observation: ``state`` (the domain's state vector) and ``goal`` (the end goal (x, y)).
    Reward 0 when the end goal is achieved (``|goal - xy| <= threshold``), else -1; the
    episode then ends with discount 0. Subclasses set ``physics`` state in
    :meth:`place` and may add work in :meth:`after_step` (the ant's flip recovery).
    """

    #: Where markers sit when a vector has no height (2-D goals).
    marker_height: float = 0.5
    #: Index of the height in a subgoal vector, or None (the point's subgoals are planar).
    subgoal_z_index: Optional[int] = None

    def __init__(self, layout: Layout, hierarchy_spec: HierarchySpec, random=None) -> None:
        super().__init__(random=random)
        self._layout = layout
        self._spec = hierarchy_spec
        self._threshold = hierarchy_spec.end_goal.threshold
        self._goal = np.zeros(2)
        self._reached = False
        self._flips = 0

    # -- attributes the hierarchy code reads -------------------------------------------
    @property
    def layout(self) -> Layout:
        return self._layout

    @property
    def hierarchy_spec(self) -> HierarchySpec:
        return self._spec

    @property
    def goal(self) -> np.ndarray:
        """The current end goal (x, y) (a copy)."""
        return self._goal.copy()

    @property
    def flips(self) -> int:
        """How often the robot was set upright this episode (always 0 for the point)."""
        return self._flips

    @property
    def reached(self) -> bool:
        """Whether the end goal is achieved in the current state."""
        return self._reached

    # -- episode -----------------------------------------------------------------------
    def place(self, physics: mujoco.Physics, xy: np.ndarray) -> None:
        """Put the robot at rest at ``xy`` in its initial pose."""
        raise NotImplementedError

    def initialize_episode(self, physics: mujoco.Physics) -> None:
        # The goal is drawn first: the reacher resamples the start until it is far enough.
        goal = self._layout.sample_goal(self.random)
        start = self._layout.sample_start(self.random, goal)
        self._flips = 0
        self.place(physics, start)
        self._place_markers(physics, None, ())
        self._set_goal(physics, goal)
        # base.Task.initialize_episode only recolours for visualize_reward, unused here.

    def set_goal(self, physics: mujoco.Physics, goal: np.ndarray) -> None:
        """Replace the end goal (e.g. for evaluation on chosen goals); moves the goal marker."""
        self._set_goal(physics, goal)
        physics.forward()

    def _set_goal(self, physics: mujoco.Physics, goal: np.ndarray) -> None:
        self._goal = np.array(goal, dtype=np.float64).reshape(2)
        self._place_markers(physics, self._goal, None)
        self._reached = self._at_goal(physics)

    def after_step(self, physics: mujoco.Physics) -> None:
        self._reached = self._at_goal(physics)

    def _at_goal(self, physics: mujoco.Physics) -> bool:
        xy = physics.data.qpos[:2]
        g, t = self._goal, self._threshold
        return bool(abs(g[0] - xy[0]) <= t[0] and abs(g[1] - xy[1]) <= t[1])

    # -- dm_control Task API -------------------------------------------------------------
    def get_observation(self, physics: mujoco.Physics) -> collections.OrderedDict:
        data = physics.data
        obs = collections.OrderedDict()
        obs["state"] = np.concatenate((data.qpos, data.qvel))
        obs["goal"] = self._goal.copy()
        return obs

    def observation_spec(self, physics: mujoco.Physics) -> collections.OrderedDict:
        obs = collections.OrderedDict()
        obs["state"] = specs.Array((self._spec.state_dim,), np.float64, name="state")
        obs["goal"] = specs.Array((2,), np.float64, name="goal")
        return obs

    def get_reward(self, physics: mujoco.Physics) -> float:
        return 0.0 if self._reached else -1.0

    def get_termination(self, physics: mujoco.Physics) -> Optional[float]:
        return 0.0 if self._reached else None

    # -- rendering -----------------------------------------------------------------------
    def set_markers(
        self,
        physics: mujoco.Physics,
        goal: Optional[np.ndarray] = None,
        subgoals: Optional[Sequence[np.ndarray]] = None,
    ) -> None:
        """Move the render-only markers (they never collide and do not affect physics).

        ``goal``: an end goal (x, y) for the yellow marker; None leaves it. ``subgoals``:
        up to ``arena.N_SUBGOAL_MARKERS`` subgoal vectors (top level first: red, green,
        purple, blue); markers beyond the ones given are hidden; None leaves them.
        Only (x, y) and, for the ant, z (index ``subgoal_z_index``) are shown. Calls
        ``physics.forward()`` so the next render shows them (no effect on the dynamics).
        """
        self._place_markers(physics, goal, subgoals)
        physics.forward()

    def _place_markers(self, physics, goal, subgoals) -> None:
        mocap = physics.data.mocap_pos
        if goal is not None:
            mocap[0] = self._marker_xyz(goal, None)
        if subgoals is not None:
            if len(subgoals) > arena.N_SUBGOAL_MARKERS:
                raise ValueError(f"at most {arena.N_SUBGOAL_MARKERS} subgoal markers, got {len(subgoals)}")
            for i in range(arena.N_SUBGOAL_MARKERS):
                if i < len(subgoals):
                    mocap[1 + i] = self._marker_xyz(subgoals[i], self.subgoal_z_index)
                else:
                    mocap[1 + i] = (0.0, 0.0, arena.HIDDEN_Z)

    def _marker_xyz(self, vector: np.ndarray, z_index: Optional[int]) -> np.ndarray:
        v = np.asarray(vector, dtype=np.float64).reshape(-1)
        z = v[z_index] if z_index is not None and v.shape[0] > z_index else self.marker_height
        return np.array([v[0], v[1], z])
