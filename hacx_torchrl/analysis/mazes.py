"""Probes of a maze layout and of what a run visited or proposes over it.

How far along the corridor the visits go (:func:`visited_frontier`), how RND's "new" region sits
against them (:func:`novelty_coverage`), whether a level's greedy subgoals lie in or behind walls
(:func:`subgoal_walls`), how a level and pi_e route their subgoals along the corridor
(:func:`corridor_subgoals`, :func:`explore_subgoals`), and shortest routes over the stored
transitions with no map (:class:`ExperienceGraph`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase

from hacx_envs import layouts
from hacx_torchrl.analysis._common import (_at_rest, _check_index, _f32, _greedy_subgoals, _in_box, _path_along, _policy,
                                           level_goal_space)
from hacx_torchrl.variants.frontier import shortest_paths, walk_ahead
from hacx_torchrl.hierarchy import Hierarchy

__all__ = ["visited_frontier", "novelty_coverage", "subgoal_walls", "corridor_subgoals", "explore_subgoals",
           "ExperienceGraph"]


def subgoal_walls(agent: Hierarchy, index: int, batch: TensorDictBase, layout: layouts.Layout, *,
                  points: int = 41) -> dict[str, float]:
    """How often level ``index``'s greedy subgoals (``index`` >= 1) are out of a straight reach.

    ``inside``: share of subgoals (x, y) inside a wall of ``layout`` (no attempt can end
    there); ``blocked``: share whose straight segment from the state crosses a wall (checked
    at ``points`` evenly spaced points), the ones a level below that heads straight for its
    subgoal cannot reach.
    """
    if points < 2:
        raise ValueError(f"subgoal_walls: need points >= 2, got {points}")
    at, goal = (x[:, :2] for x in _greedy_subgoals(agent, index, batch, "subgoal_walls"))
    t = np.linspace(0.0, 1.0, points)[None, :, None]
    free = layout.is_free(at[:, None, :] + t * (goal - at)[:, None, :])  # [rows, points]
    return {"inside": float((~free[:, -1]).mean()), "blocked": float((~free.all(axis=1)).mean())}


def visited_frontier(layout: layouts.Layout, visited: Callable[[np.ndarray], np.ndarray], *, cell: float = 0.5,
                     quantile: float = 0.95) -> dict[str, float]:
    """How far along a maze a run's visits go: path distances (m, along the corridor from the
    start region's centre) of the free cells whose centre ``visited(points) -> bool`` accepts.

    Returns ``max`` and ``quantile`` (the ``quantile``-th share) of those distances and how many
    cells were visited (``cells``); NaNs and 0 if none was.
    """
    if not 0 <= quantile <= 1:
        raise ValueError(f"visited_frontier: quantile must be in [0, 1], got {quantile}")
    centres, along = layouts.corridor_cells(layout, cell=cell)
    d = along[np.asarray(visited(centres), bool)]
    if not len(d):
        return {"max": float("nan"), "quantile": float("nan"), "cells": 0}
    return {"max": float(d.max()), "quantile": float(np.quantile(d, quantile)), "cells": int(len(d))}


def novelty_coverage(goal_map: np.ndarray, visited: np.ndarray, resolution: float, *, far: float = 10.0) -> dict[str, float]:
    """How RND's "new" region (``goal_map``, True = new) sits against the visited cells (``visited``,
    the same grid, ``resolution`` m per cell): is "not new" confined to where the run has been?

    Distances are Chebyshev distances to the nearest visited cell, in metres. Returns the share of
    cells that are new (``new_share``), how many cells are "not new" without a visit
    (``known_unvisited``) and their distance's median / 90th percentile / max (capped at ``far``),
    and the share of new cells among those farther than ``far`` from every visit (``new_share_far``,
    NaN if no cell is that far): RND generalising past its data shows as known cells far from
    the visits, a frontier that is simply visited as ``new_share`` going to 0 with
    ``new_share_far`` staying ~1.
    """
    goal_map, visited = np.asarray(goal_map, bool), np.asarray(visited, bool)
    if goal_map.shape != visited.shape or goal_map.ndim != 2:
        raise ValueError(f"novelty_coverage: goal_map and visited must be 2-d of one shape, got {goal_map.shape} and {visited.shape}")
    steps = int(np.ceil(far / resolution))
    dist = np.full(goal_map.shape, np.inf)  # cell steps to the nearest visit, inf beyond `steps`
    reach = visited.copy()
    dist[reach] = 0
    for k in range(1, steps + 1):  # 3x3 dilation: one more Chebyshev step per pass
        grown = reach.copy()
        grown[1:] |= reach[:-1]
        grown[:-1] |= reach[1:]
        grown[:, 1:] |= grown[:, :-1].copy()
        grown[:, :-1] |= grown[:, 1:].copy()
        dist[grown & ~reach] = k
        reach = grown
    dist *= resolution
    known = ~goal_map & ~visited
    d = np.minimum(dist[known], far)
    beyond = dist > far
    pct = (lambda q: float(np.quantile(d, q))) if len(d) else (lambda q: float("nan"))
    return {"new_share": float(goal_map.mean()), "known_unvisited": int(known.sum()),
            "known_dist_median": pct(0.5), "known_dist_p90": pct(0.9), "known_dist_max": pct(1.0),
            "new_share_far": float(goal_map[beyond].mean()) if beyond.any() else float("nan")}


@torch.no_grad()
def corridor_subgoals(agent: Hierarchy, index: int, layout: layouts.Layout, distances: Sequence[float], *,
                      step: float = 10.0, cell: float = 0.5) -> list[dict[str, float]]:
    """Does level ``index`` (>= 1) route its subgoals along a maze's corridor, and does its critic?

    For a point-mass hierarchy (state ``(x, y, ...)``): states at rest on the corridor every
    ``step`` m of path from the start region's centre (:func:`~hacx_envs.layouts.corridor_cells`),
    each with a goal ``D`` m further along the corridor (in the level's goal space: the rest
    state there, projected). A subgoal's *progress* is the path distance of the free cell nearest
    to its (x, y) minus the state's: ``D`` means straight at the goal's corridor point, 0 or less
    no headway (a subgoal behind a wall counts with the corridor cell nearest to it).

    Returns per distance ``D``: ``states`` (how many), ``progress`` (median over the states of the
    greedy subgoal's progress), ``forward`` (share with progress > 0), ``inside`` (share of
    greedy subgoals inside a wall), ``best_progress`` (median progress of the critic's best
    subgoal among the corridor cells inside the level's action box), ``q_best`` and ``q_greedy``
    (mean Q of those and of the greedy subgoals). A critic whose best subgoal is the goal itself
    at every ``D``, with ``q_best`` near 0, rates any distance one attempt of the level below.
    """
    _check_index(agent, index)
    if index == 0:
        raise ValueError("corridor_subgoals: level 0's actions are primitive actions, not subgoals; need a level >= 1")
    if not step > 0:
        raise ValueError(f"corridor_subgoals: step must be > 0, got {step}")
    level = agent.levels[index]
    _, project_goal = level_goal_space(agent, index)
    project_sub = agent.task_spec.project_subgoal
    centres, along = layouts.corridor_cells(layout, cell=cell)

    def rest(xy: np.ndarray) -> np.ndarray:
        return _at_rest(xy, level.obs_dim)

    def progress(xy: np.ndarray, from_along: np.ndarray) -> np.ndarray:
        return _path_along(centres, along, xy) - from_along

    candidates = project_sub(rest(centres))  # every corridor cell as a subgoal, at rest
    low, high = level.action_low.numpy().astype(np.float64), level.action_high.numpy().astype(np.float64)
    critic, f32 = level.critic.module, _f32
    out = []
    for D in distances:
        at = [int(np.abs(along - d).argmin()) for d in np.arange(0.0, along.max() - D + 1e-9, step)]
        to = [int(np.abs(along - (along[k] + D)).argmin()) for k in at]
        row = {"distance": float(D), "states": len(at)}
        if not at:
            out.append(row | dict.fromkeys(("progress", "forward", "inside", "best_progress", "q_best", "q_greedy"),
                                           float("nan")))
            continue
        state, s_along = rest(centres[at]), along[at]
        goal = project_goal(rest(centres[to]))
        greedy = _policy(agent, index)(f32(state), f32(goal)).numpy().astype(np.float64)
        q_greedy = critic(f32(state), f32(goal), f32(greedy)).numpy()[:, 0]
        best, q_best = [], []
        for s, g in zip(state, goal):
            ok = _in_box(candidates, s, low, high, level.action_range)
            n = int(ok.sum())
            q = critic(f32(s).expand(n, -1), f32(g).expand(n, -1), f32(candidates[ok])).numpy()[:, 0]
            best.append(centres[ok][q.argmax()])
            q_best.append(q.max())
        p_greedy = progress(greedy[:, :2], s_along)
        row.update(progress=float(np.median(p_greedy)), forward=float(np.mean(p_greedy > 0)),
                   inside=float(np.mean(~layout.is_free(greedy[:, :2]))),
                   best_progress=float(np.median(progress(np.array(best), s_along))),
                   q_best=float(np.mean(q_best)), q_greedy=float(q_greedy.mean()))
        out.append(row)
    return out


@torch.no_grad()
def explore_subgoals(agent: Hierarchy, layout: layouts.Layout, *, step: float = 10.0, cell: float = 0.5,
                     ) -> list[dict[str, float]]:
    """pi_e's subgoals and its critic along a maze's corridor (HACx; a point-mass hierarchy).

    From states at rest on the corridor every ``step`` m of path from the start region's
    centre: ``along`` (m), ``progress`` of pi_e's greedy subgoal (path distance of its nearest
    corridor cell minus the state's, m), ``inside`` (1.0 if that subgoal is inside a wall),
    ``q_greedy`` (pi_e's critic there), and among the corridor cells inside the top level's
    action box: ``best_progress`` and ``q_best`` (the critic's best cell) and ``q_median``. pi_e's
    critic counts top-level attempts to a "new" state (0: the next one; -H: none within H),
    so ``q_best`` near 0 from states 100+ m of corridor short of the new region is optimism.
    """
    top = agent.levels[-1]
    if not top.has_explorer:
        raise ValueError("explore_subgoals: the top level has no exploration head pi_e (methods hacx and rnd)")
    if not step > 0:
        raise ValueError(f"explore_subgoals: step must be > 0, got {step}")
    centres, along = layouts.corridor_cells(layout, cell=cell)
    at = [int(np.abs(along - d).argmin()) for d in np.arange(0.0, along.max() + 1e-9, step)]
    state = _at_rest(centres[at], top.obs_dim)
    candidates = agent.task_spec.project_subgoal(_at_rest(centres, top.obs_dim))
    low, high = top.action_low.numpy().astype(np.float64), top.action_high.numpy().astype(np.float64)
    actor, critic, f32 = top.explore_actor.module, top.explore_critic.module, _f32
    greedy = actor(f32(state)).numpy().astype(np.float64)
    q_greedy = critic(f32(state), f32(greedy)).numpy()[:, 0]
    progress = _path_along(centres, along, greedy[:, :2]) - along[at]
    inside = ~layout.is_free(greedy[:, :2])
    out = []
    for k, (i, s) in enumerate(zip(at, state)):
        ok = np.flatnonzero(_in_box(candidates, s, low, high, top.action_range))
        q = critic(f32(s).expand(len(ok), -1), f32(candidates[ok])).numpy()[:, 0]
        out.append({"along": float(along[i]), "progress": float(progress[k]), "inside": float(inside[k]),
                    "q_greedy": float(q_greedy[k]), "best_progress": float(along[ok[q.argmax()]] - along[i]),
                    "q_best": float(q.max()), "q_median": float(np.median(q))})
    return out


class ExperienceGraph:
    """Shortest paths to a goal over the transitions a replay buffer holds: no critic, no maze map.

    Nodes are the ``cell`` m cells that the transitions ``start_xy -> end_xy`` (``[n, 2]`` each)
    start or end in; an edge ``c -> c'`` is a stored transition between them, as long as the distance
    between the two cells' centres. The target is the goal's cell if a transition ended there
    (``goal_visited``), else the visited cell nearest the goal in straight line (a guess, which in a
    maze may lie behind a wall). ``distance[c]`` (m) and ``attempts_to_target[c]`` (stored
    transitions) measure the shortest path from cell ``c`` to the target (inf: none).

    >>> g = ExperienceGraph(np.array([[0.5, 0.5], [1.5, 0.5]]), np.array([[1.5, 0.5], [1.5, 1.5]]),
    ...                     goal_xy=np.array([1.5, 1.5]))
    >>> g.goal_visited, g.subgoal(np.array([0.4, 0.6]), lookahead=0.5).tolist()
    (True, [1.5, 0.5])
    """

    def __init__(self, start_xy: np.ndarray, end_xy: np.ndarray, goal_xy: np.ndarray, *, cell: float = 1.0):
        start_xy, end_xy = np.asarray(start_xy, np.float64), np.asarray(end_xy, np.float64)
        if start_xy.ndim != 2 or start_xy.shape != end_xy.shape or start_xy.shape[1] != 2 or not len(start_xy):
            raise ValueError(f"ExperienceGraph: need start_xy and end_xy of one shape [n >= 1, 2], got "
                             f"{start_xy.shape} and {end_xy.shape}")
        if not cell > 0:
            raise ValueError(f"ExperienceGraph: cell must be > 0, got {cell}")
        self.cell, self.goal_xy = float(cell), np.asarray(goal_xy, np.float64)[:2]
        keys = np.floor(np.vstack([start_xy, end_xy]) / cell).astype(np.int64)
        self.cells, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        n = len(start_xy)
        src, dst = inverse[:n], inverse[n:]
        centres = (self.cells + 0.5) * cell
        # an edge's length is its cells' centre distance: a transition's own length would make a
        # 0.2 m step across a cell border count a few cm, and a route of such steps ~10x too short
        length = np.linalg.norm(centres[dst] - centres[src], axis=1)
        self.reached = {int(c): end_xy[i] for i, c in reversed(list(enumerate(dst)))}  # the first stored state per cell
        into: dict[int, dict[int, float]] = {}  # reversed edges: into[c'][c] = length of c -> c'
        for a, b, d in zip(src.tolist(), dst.tolist(), length.tolist()):
            if a != b:
                into.setdefault(b, {})[a] = d
        hit = np.flatnonzero((self.cells == np.floor(self.goal_xy / cell)).all(axis=1))
        self.goal_visited = bool(len(hit)) and int(hit[0]) in self.reached
        ends = np.array(sorted(self.reached))  # the cells a transition ended in
        self.target = int(hit[0]) if self.goal_visited else int(ends[np.linalg.norm(centres[ends] - self.goal_xy,
                                                                                   axis=1).argmin()])
        # shortest ways to the target: Dijkstra from it over the reversed edges
        edges = [into.get(b, {}) for b in range(len(self.cells))]
        self.distance, self.next_hop, self.attempts_to_target = shortest_paths(edges, self.target)
        self._centres, self._index = centres, {tuple(c): i for i, c in enumerate(self.cells.tolist())}

    def cell_of(self, xy: np.ndarray) -> int:
        """The cell of ``xy`` if it leads to the target, else the nearest cell that does."""
        c = self._index.get(tuple(np.floor(np.asarray(xy[:2]) / self.cell).astype(np.int64).tolist()))
        if c is not None and np.isfinite(self.distance[c]):
            return c
        ok = np.flatnonzero(np.isfinite(self.distance))
        return int(ok[np.linalg.norm(self._centres[ok] - np.asarray(xy[:2]), axis=1).argmin()])

    def subgoal(self, xy: np.ndarray, lookahead: float) -> np.ndarray:
        """A state the replay reached about ``lookahead`` m of planned path ahead of ``xy``; the goal
        itself once that is the target (reached or not: the level below then tries the last stretch)."""
        c = walk_ahead(self.distance, self.next_hop, self.cell_of(xy), self.target, lookahead)
        if c == self.target:  # the last stop: the goal itself, from where the replay came closest to it
            return self.goal_xy.copy()
        return self.reached.get(c, self._centres[c]).copy()
