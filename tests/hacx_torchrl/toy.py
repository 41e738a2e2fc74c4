"""A 1-D line task (Gym-like, no physics) and scripted actors for hand-derived HAC tests."""

from __future__ import annotations

import numpy as np

from hacx_envs.goal_spec import GoalSpace, HierarchySpec


class LineEnv:
    """x' = x + a, a in [-1, 1]; state (x,); the end goal is set by the test."""

    def __init__(self, start: float = 0.0, goal: float = 3.0) -> None:
        self.start, self.goal = start, goal
        self.action_space = object()  # marks the Gym-like path
        self.x = start

    def reset(self, seed=None):
        self.x = self.start
        return {"observation": np.array([self.x]), "desired_goal": np.array([self.goal])}, {}

    def step(self, action):
        self.x = float(self.x + np.clip(np.asarray(action).reshape(-1)[0], -1, 1))
        obs = {"observation": np.array([self.x]), "desired_goal": np.array([self.goal])}
        return obs, -1.0, False, False, {}


def first_coordinate(state: np.ndarray) -> np.ndarray:
    return np.asarray(state)[..., :1]


def line_spec(max_actions: int = 10, threshold: float = 0.5) -> HierarchySpec:
    space = GoalSpace(low=[-10.0], high=[10.0], threshold=[threshold])
    return HierarchySpec(
        state_dim=1,
        action_low=[-1.0],
        action_high=[1.0],
        end_goal=space,
        subgoal=space,
        project_end_goal=first_coordinate,
        project_subgoal=first_coordinate,
        max_actions=max_actions,
    )


def scripted(fn):
    """Wrap ``fn(state, goal) -> action`` like a numpy actor snapshot."""

    def actor(state, goal):
        return np.asarray(fn(state, goal), dtype=np.float64).reshape(-1)

    return actor
