"""What the probes share: a level's goal space, its networks' inputs and greedy actions, point-mass states at rest.

Private to :mod:`hacx_torchrl.analysis`; the probe scripts under ``docs/results/probes`` import the helpers too.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from tensordict import TensorDictBase

from hacx_envs.goal_spec import GoalSpace
from hacx_torchrl.hierarchy import Hierarchy
from hacx_torchrl.level import action_box

__all__ = ["level_goal_space"]


def _check_index(agent: Hierarchy, index: int) -> None:
    if not 0 <= index < agent.num_levels:
        raise ValueError(f"analysis: level index must be in [0, {agent.num_levels - 1}], got {index}")


def level_goal_space(agent: Hierarchy, index: int) -> tuple[GoalSpace, Callable[[np.ndarray], np.ndarray]]:
    """The space level ``index``'s goals live in and the state projection onto it.

    The top level's goals are end goals, every other level's are subgoals.

    Examples:
        >>> import hacx_envs
        >>> from hacx_torchrl import Hierarchy, preset
        >>> agent = Hierarchy(preset("hac", levels=3), hacx_envs.load("ant", "four_rooms").task.hierarchy_spec)
        >>> [level_goal_space(agent, i)[0].names for i in range(3)]
        [('x', 'y', 'z', 'vx', 'vy'), ('x', 'y', 'z', 'vx', 'vy'), ('x', 'y')]
    """
    _check_index(agent, index)
    spec = agent.task_spec
    if index == agent.num_levels - 1:
        return spec.end_goal, spec.project_end_goal
    return spec.subgoal, spec.project_subgoal


def _inputs(batch: TensorDictBase, explore: bool) -> tuple[torch.Tensor, ...]:
    obs = batch.get("observation")
    return (obs,) if explore else (obs, batch.get("goal"))


def _policy(agent: Hierarchy, index: int):
    """Level ``index``'s greedy action as the collector takes it: ``fn(observation, goal)``, its actor."""
    return agent.levels[index].actor.module


def _greedy_subgoals(agent: Hierarchy, index: int, batch: TensorDictBase, caller: str) -> tuple[np.ndarray, ...]:
    """The batch's states projected onto the subgoal space and level ``index``'s greedy subgoals there."""
    _check_index(agent, index)
    if index == 0:
        raise ValueError(f"{caller}: level 0's actions are primitive actions, not subgoals; need a level >= 1")
    at = agent.task_spec.project_subgoal(batch.get("observation").numpy().astype(np.float64))
    with torch.no_grad():
        greedy = _policy(agent, index)(*_inputs(batch, False)).numpy().astype(np.float64)
    return at, greedy


def _pick(level, explore: bool, explore_name: str, name: str):
    if not explore:
        return getattr(level, name)
    module = getattr(level, explore_name)
    if module is None:
        raise ValueError(f"analysis: level {level.index} has no exploration head (explore=True)")
    return module


def _f32(x) -> torch.Tensor:
    return torch.as_tensor(x, dtype=torch.float32)


def _in_box(candidates: np.ndarray, state: np.ndarray, low: np.ndarray, high: np.ndarray, action_range) -> np.ndarray:
    """Which ``candidates`` (subgoals) lie inside a level's action box around ``state`` (a bool mask)."""
    lo, hi = action_box(state, low, high, action_range)
    return np.all((candidates >= lo - 1e-9) & (candidates <= hi + 1e-9), axis=1)


def _at_rest(xy: np.ndarray, state_dim: int) -> np.ndarray:
    """Point-mass states ``(x, y, 0, ...)`` at rest at the points ``xy`` (``[n, 2]``)."""
    state = np.zeros((len(xy), state_dim))
    state[:, :2] = xy
    return state


def _path_along(centres: np.ndarray, along: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Path distance (:func:`~hacx_envs.layouts.corridor_cells`) of each point's nearest corridor cell."""
    return np.concatenate([along[np.linalg.norm(centres[None] - part[:, None], axis=-1).argmin(1)]
                           for part in np.array_split(xy, max(1, len(xy) // 256))])  # <= ~256 x cells at once
