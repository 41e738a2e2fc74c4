"""Helpers for the hacx_envs tests (a unique module name: tests/ has several conftest.py)."""

import numpy as np


def rollout_states(env, actions: np.ndarray) -> np.ndarray:
    """States after reset and after each action (stops early at LAST)."""
    ts = env.reset()
    states = [ts.observation["state"]]
    for a in actions:
        ts = env.step(a)
        states.append(ts.observation["state"])
        if ts.last():
            break
    return np.array(states)


# A user's maze: 2 m cells, a wall with a gap between the start room (left) and the goal (right).
USER_GRID = """cell: 2
name: user_maze
#########
#SS.#...#
#SS.#.GG#
#...#.GG#
#.......#
#########
"""
