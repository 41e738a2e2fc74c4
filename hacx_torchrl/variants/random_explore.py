"""Random exploration after the return: pi_e's part of an episode replaced by random subgoals.

Replaces, in pi_e's training episodes only, pi_e's top-level subgoals by HAC's random action at
the top level: a uniform draw in the top level's own box (the bounds, or ``subgoal_range``
around the state), subgoal-tested with HAC's probability. Beside
:class:`~hacx_torchrl.variants.returns.Returns` this is Go-Explore's "return, then explore" with
an explore step that learns nothing, issue 42's ablation row (f): does pi_e's RND-driven
policy add anything over random exploration from the rarely visited cell the return reached?
pi_e is still trained on its rows (the core's HACx), it only stops acting.
"""

from __future__ import annotations

from hacx_torchrl.extensions import Extension
from hacx_torchrl.level import action_box

__all__ = ["RandomExplore"]


class RandomExplore(Extension):
    """pi_e's top-level subgoals drawn uniformly at random (see the module docstring).

    Attach after :class:`~hacx_torchrl.variants.returns.Returns`: while a return routes, its
    subgoals come first; once it ended (or without one), these.
    """

    def setup(self, c) -> None:
        if not c.agent.config.explores:
            raise ValueError("RandomExplore: replaces pi_e's subgoals; this hierarchy has no pi_e")

    def act(self, c, i: int, state, goal):
        if i != c.k - 1 or not c.explore:
            return None
        low, high = action_box(state, c.low[i], c.high[i], c.box[i])
        return c.rng.uniform(low, high), bool(c.rng.random() < c.test_prob)
