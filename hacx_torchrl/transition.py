"""The three kinds of transitions HAC writes (paper, "Hierarchical Actor-Critic")."""

from __future__ import annotations

import enum

__all__ = ["TransitionType"]


class TransitionType(enum.IntEnum):
    """Tag stored in ``"transition_type"`` of every collected transition.

    - ``HINDSIGHT_ACTION``: the action replaced by the subgoal reached in hindsight
      (level 0: the executed action), with the original goal.
    - ``HINDSIGHT_GOAL``: a hindsight-action transition relabelled with a goal
      achieved later in the same sequence of at most H attempts; with
      ``HierarchyConfig(penalty_goals="also-subgoal")`` also a subgoal-test penalty
      relabelled with the missed subgoal as the goal.
    - ``SUBGOAL_TEST``: the penalty ``-H`` (no bootstrap) for a tested subgoal the
      level below missed after all its H attempts.
    """

    HINDSIGHT_ACTION = 0
    HINDSIGHT_GOAL = 1
    SUBGOAL_TEST = 2
