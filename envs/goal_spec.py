"""What a goal-conditioned hierarchy needs to know about a task (numpy only, no torch).

Every ``hacx_envs`` task exposes ``task.hierarchy_spec``, a :class:`HierarchySpec`.
Users who bring their own dm_control or Gym goal task build one by hand and hand it
to ``hacx_torchrl.GoalEnv``.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

__all__ = ["GoalSpace", "HierarchySpec"]


@dataclasses.dataclass(frozen=True)
class GoalSpace:
    """A box of goals with a per-dimension success threshold.

    A goal ``g`` counts as achieved by a projected state ``p`` iff
    ``|g[j] - p[j]| <= threshold[j]`` for every dimension ``j`` (HAC's rule, ``<=``).
    """

    low: np.ndarray
    high: np.ndarray
    threshold: np.ndarray
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for field in ("low", "high", "threshold"):
            object.__setattr__(self, field, np.asarray(getattr(self, field), dtype=np.float64).reshape(-1))
        if not (self.low.shape == self.high.shape == self.threshold.shape):
            raise ValueError(
                f"GoalSpace: low, high and threshold must have one shape, got "
                f"{self.low.shape}, {self.high.shape}, {self.threshold.shape}"
            )
        if np.any(self.low > self.high):
            raise ValueError(f"GoalSpace: low must be <= high, got low={self.low}, high={self.high}")
        if np.any(self.threshold <= 0):
            raise ValueError(f"GoalSpace: threshold must be > 0, got {self.threshold}")

    @property
    def dim(self) -> int:
        return int(self.low.shape[0])

    def achieved(self, goal: np.ndarray, projected: np.ndarray) -> np.ndarray:
        """Boolean array (broadcast over leading dims): is ``goal`` reached by ``projected``?"""
        return np.all(np.abs(np.asarray(goal) - np.asarray(projected)) <= self.threshold, axis=-1)

    @property
    def scale(self) -> np.ndarray:
        """Per dimension ``max(|low|, |high|, 1)``: what divides a goal to bring it into [-1, 1].

        Never below 1, so that scaling only shrinks large coordinates (a 450 m field's
        +-225 m) and leaves small ones (velocities, heights) as they are.
        """
        return np.maximum(np.maximum(np.abs(self.low), np.abs(self.high)), 1.0)


@dataclasses.dataclass(frozen=True)
class HierarchySpec:
    """Spaces and projections of a goal task, as HAC needs them.

    Attributes:
        state_dim: length of the state vector (ant: qpos + qvel = 29).
        action_low, action_high: primitive action bounds.
        end_goal: the task goal space (the paper's: torso (x, y)).
        subgoal: the space lower levels receive goals in (ant: (x, y, z, vx, vy)).
        project_end_goal: state (..., state_dim) -> end goal (..., end_goal.dim).
        project_subgoal: state (..., state_dim) -> subgoal (..., subgoal.dim).
        max_actions: the episode's time limit in primitive actions.
    """

    state_dim: int
    action_low: np.ndarray
    action_high: np.ndarray
    end_goal: GoalSpace
    subgoal: GoalSpace
    project_end_goal: Callable[[np.ndarray], np.ndarray]
    project_subgoal: Callable[[np.ndarray], np.ndarray]
    max_actions: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "action_low", np.asarray(self.action_low, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "action_high", np.asarray(self.action_high, dtype=np.float64).reshape(-1))
        if self.state_dim < 1:
            raise ValueError(f"HierarchySpec: state_dim must be >= 1, got {self.state_dim}")
        if self.max_actions < 1:
            raise ValueError(f"HierarchySpec: max_actions must be >= 1, got {self.max_actions}")

    @property
    def action_dim(self) -> int:
        return int(self.action_low.shape[0])

    def linear_projection(self, space: str) -> tuple[np.ndarray, np.ndarray]:
        """``(P, c)`` with ``project(s) = s @ P + c`` near the zero state, for ``space``
        ``"end_goal"`` or ``"subgoal"``: the affine part of the projection.

        HAC's projections copy state coordinates and clip some of them to the goal space's
        bounds (the ant's z, subgoal velocities); ``(P, c)`` is the unclipped copy. Found by
        projecting the zero state and small steps along each state dimension, then checked
        on random small states; a projection that is not affine there raises ``ValueError``.
        """
        if space not in ("end_goal", "subgoal"):
            raise ValueError(f"linear_projection: space must be 'end_goal' or 'subgoal', got {space!r}")
        project = self.project_end_goal if space == "end_goal" else self.project_subgoal
        step = 1e-3  # inside every clipping bound
        c = np.asarray(project(np.zeros((1, self.state_dim))), dtype=np.float64)[0]
        mat = np.round((np.asarray(project(step * np.eye(self.state_dim)), dtype=np.float64) - c) / step, 9)
        states = np.random.default_rng(0).uniform(-step, step, (16, self.state_dim))
        if not np.allclose(project(states), states @ mat + c, rtol=1e-6, atol=1e-9):
            raise ValueError(f"linear_projection: the {space} projection is not affine in the state")
        return mat, c

    def state_scale(self) -> np.ndarray:
        """Per state dimension: the subgoal space's ``scale`` where the subgoal copies that
        dimension (a position, a velocity), else 1.

        Found by projecting unit states: a state dimension ``j`` is copied into subgoal
        dimension ``d`` when ``project_subgoal`` maps the unit vector ``e_j`` to ``e_d``.
        """
        eye = np.eye(self.state_dim)
        moved = self.project_subgoal(eye) - self.project_subgoal(np.zeros((1, self.state_dim)))
        scale = np.ones(self.state_dim)
        for d in range(self.subgoal.dim):
            copies = np.flatnonzero(np.isclose(moved[:, d], 1.0) & np.isclose(np.abs(moved).sum(1), 1.0))
            if copies.size == 1 and np.isclose(np.abs(moved[:, d]).sum(), 1.0):
                scale[copies[0]] = self.subgoal.scale[d]
        return scale
