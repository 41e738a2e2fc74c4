"""Probes of a training hierarchy: why a level does (not) learn.

Each probe reads a sample of a level's replay buffer, drives the env with a greedy level, or
reads a maze's layout against a run's visits, and returns plain numbers; ``recipes/diagnose.py``
prints them for a saved run. They measure the failure modes documented in ``docs/results.md``
("Why the ant runs fail"): hindsight goals that are already met where the transition starts
(they reward every action), a critic that barely depends on the action, an actor pinned at its
bounds, and a bottom level that does not move towards its subgoals.

Split by what they probe:

- :mod:`~hacx_torchrl.analysis.replay`: a level's stored rows, and its networks on them;
- :mod:`~hacx_torchrl.analysis.rollouts`: greedy episodes of a level or the hierarchy;
- :mod:`~hacx_torchrl.analysis.mazes`: a maze layout and the visits or subgoals over it.
"""

from hacx_torchrl.analysis._common import level_goal_space
from hacx_torchrl.analysis.mazes import (ExperienceGraph, corridor_subgoals, explore_subgoals, novelty_coverage,
                                         subgoal_walls, visited_frontier)
from hacx_torchrl.analysis.replay import (actor_saturation, bootstrap_rows, candidate_search, critic_saturation,
                                          curiosity_bonus, explore_rows, hindsight_goal_stats, q_action_spread,
                                          q_by_distance, subgoal_distance)
from hacx_torchrl.analysis.rollouts import (attempt_novelty, direction_reach, experience_reach, greedy_reach,
                                            heading_by_position, path_reach, walking_speed, waypoint_reach)

__all__ = ["level_goal_space", "hindsight_goal_stats", "actor_saturation", "q_action_spread", "greedy_reach",
           "walking_speed", "path_reach", "q_by_distance", "curiosity_bonus", "visited_frontier", "subgoal_distance",
           "subgoal_walls", "critic_saturation", "novelty_coverage", "heading_by_position", "direction_reach",
           "attempt_novelty", "corridor_subgoals", "waypoint_reach", "explore_rows",
           "explore_subgoals", "bootstrap_rows", "candidate_search", "ExperienceGraph", "experience_reach"]
