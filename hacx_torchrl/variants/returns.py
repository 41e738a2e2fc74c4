"""Returns: a training episode's top level first routes back over the visited cells, then acts.

Replaces, in training episodes only, the top level's subgoals at an episode's start:

- the explore return (Go-Explore's "return, then explore"): pi_e's episodes first go back to a
  visited cell drawn with Go-Explore's count weight, and pi_e acts from where that return ends;
- the goal return: pi_g's episodes first route to the end goal's cell once a training episode
  visited it, the end goal itself the last subgoal.

The route is planned over the run's own experience (:class:`~hacx_torchrl.variants.frontier.FrontierReturn`,
no map, no critic); the top level proposes the route's subgoals untested and without noise,
the levels below follow them greedily (a goal return's last stretch explores as in training).
A goal return's proposals are the batch's ``"route"`` rows (:class:`~hacx_torchrl.variants.route_imitation.RouteImitation`
imitates them). Measured on the slow-point spiral (docs/results.md, "The return method's
ablation"): without the goal return, or without its imitation, no seed reaches the goal.
"""

from __future__ import annotations

import numpy as np
from tensordict import TensorDict

from hacx_torchrl import defaults as D
from hacx_torchrl.extensions import Extension
from hacx_torchrl.level import action_box
from hacx_torchrl.transition import TransitionType
from hacx_torchrl.variants.frontier import FrontierReturn

__all__ = ["Returns"]

_HA = int(TransitionType.HINDSIGHT_ACTION)
_STATS = ("return_distance", "return_gap", "return_steps")


class Returns(Extension):
    """The explore and goal returns of training episodes (see the module docstring).

    Args:
        lookahead: ``L`` m of planned path between the route's consecutive subgoals (> 0).
        cell: the visited cells' size (m) of the route's graph.
        patience: actions without a cell of planned path gained after which a return gives up.
        shrink: after an attempt that gained less than a cell the next subgoal lies half as far
            ahead (down to ``cell``), ``lookahead`` m again after one that gained.
        explore: pi_e's episodes return (the explore return; needs pi_e on the top level).
        goal: pi_g's episodes route to the end goal's visited cell (the goal return).

    Columns: every episode's ``return_distance`` (m of planned path to the target; NaN without a
    return), ``return_gap`` (m of it left when the return ended: 0 arrived) and ``return_steps``
    (its actions), the CSV's train rows their means over the batch.
    """

    state_key = "frontier"
    needs_serial_collection = True  # the graph grows in this process's collector

    def __init__(self, *, lookahead: float, cell: float = D.RETURN_CELL, patience: int = D.RETURN_PATIENCE,
                 shrink: bool = D.RETURN_SHRINK, explore: bool = True, goal: bool = D.GOAL_RETURN) -> None:
        if not (isinstance(lookahead, (int, float)) and np.isfinite(lookahead) and lookahead > 0):
            raise ValueError(f"Returns: lookahead must be a finite number > 0 (m), got {lookahead!r}")
        if not (explore or goal):
            raise ValueError("Returns: explore and goal are both off: there is no return to make")
        self.lookahead, self.cell, self.patience, self.shrink = float(lookahead), cell, patience, bool(shrink)
        self.explore, self.goal = bool(explore), bool(goal)
        self.frontier: FrontierReturn | None = None  # made in setup(): the subgoal space's names

    # ----- collector -----
    def setup(self, c) -> None:
        if c.k < 2:
            raise ValueError(f"Returns: a return routes a top level over levels below it; this hierarchy has {c.k}")
        if self.explore and not c.agent.config.explores:
            raise ValueError("Returns: explore=True returns pi_e's episodes; this hierarchy has no pi_e "
                             "(use explore=False, goal=True for the goal return alone)")
        spec = c.goal_env.hierarchy_spec
        names = spec.subgoal.names or ()
        self.frontier = FrontierReturn(cell=self.cell, lookahead=self.lookahead, patience=self.patience,
                                       rest_dims=[j for j, n in enumerate(names) if n.startswith("v")],
                                       shrink=self.shrink)
        self._sub_trace = np.empty((c.max_actions + 1, spec.subgoal.dim))
        self._routes = c.new_store(c.k - 1, capacity=64) if self.goal else None
        self._returning = self._route_open = False

    def on_episode_start(self, c, state) -> None:
        frontier = self.frontier
        self._returning = self._route_open = False
        self._sub_trace[0] = c.proj_sub(state)
        self._return = [np.nan, np.nan, 0]  # return_distance, return_gap, return_steps
        xy = c.trace[0]
        if c.explore:
            if self.explore and len(frontier):  # (never in test episodes: c.explore is False there)
                self._return[0] = frontier.plan(xy, c.rng)
        elif self.goal and not c.test and (goal := frontier.visited_cell(c.end_goal)) is not None:
            final = None  # to the goal's cell, the end goal itself the last subgoal
            if c.end_in_sub is not None:
                final = frontier.rest(goal)
                final[c.end_in_sub] = c.end_goal
            self._return[0] = frontier.plan(xy, c.rng, target=goal, final=final)
        self._returning = self._return[0] > 0

    def act(self, c, i: int, state, goal):
        if not self._returning:
            return None
        if i == c.k - 1:
            subgoal = self.frontier.subgoal(c.trace[c.steps], c.steps)
            if subgoal is not None:  # on the way: the route's subgoal, untested, no noise
                subgoal = np.clip(subgoal, *action_box(state, c.low[i], c.high[i], c.box[i]))
                if not c.explore:  # a goal return's proposal ("reached" is known after the attempt)
                    self._routes.add(state, goal, subgoal, state, goal, 0.0, False, _HA, c.episode)
                    self._route_open = True
                return subgoal, False
            self._end_return(c)
            return None
        if not self.frontier.final_stretch:
            # the levels below follow the return greedily: its exploration is pi_e's, after; on a goal
            # return's last stretch they explore as in training (greedy, level 0 can stall at the goal)
            return c.actors[i](state, goal), False
        return None

    def on_attempt_end(self, c, i: int) -> None:
        if self._route_open and i == c.k - 1:  # did the levels below reach the route's subgoal?
            self._routes.no_bootstrap[self._routes.n - 1] = c.status[i - 1]
            self._route_open = False

    def on_action(self, c, subgoal_state) -> None:
        if not c.test:
            self._sub_trace[c.steps] = subgoal_state

    def on_episode_end(self, c, stats: dict) -> None:
        if self._returning:  # the episode ended on the way
            self._end_return(c)
        stats.update(zip(_STATS, self._return))
        if not c.test:
            n = c.steps + 1
            self.frontier.record(c.trace[:n], self._sub_trace[:n])

    def _end_return(self, c) -> None:
        self._returning = False
        self._return[1:] = [self.frontier.remaining, c.steps]

    def on_batch(self, c, out: dict, test: bool) -> None:
        if not test and self._routes is not None:
            route = self._routes.pop_tensordict(c.k - 1)
            route["reached"] = route["next", "no_bootstrap"].squeeze(-1)  # its column: set after each attempt
            out["route"] = route.select("observation", "goal", "action", "episode", "reached")

    # ----- trainer -----
    def on_log(self, trainer, row: dict, episodes: TensorDict) -> None:
        row.update({k: float(episodes[k].float().nanmean()) for k in _STATS})

    # ----- state -----
    def state_dict(self) -> dict:
        return self.frontier.state_dict()

    def load_state_dict(self, state_dict: dict) -> None:
        self.frontier.load_state_dict(state_dict)
