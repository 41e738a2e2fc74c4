"""Go-Explore's return step for pi_e: first go back to a rarely visited place, then explore.

On the slow-point spiral pi_e's rows almost never reach an RND-"new" state: the frontier lies
200+ m of corridor from the start and a top-level attempt covers ~20 m, so pi_e would have to
chain ten attempts that all pay -1 before one pays (docs/results.md, "A top level that plans
over the run's own replay"). The same measurement showed the trained lower levels follow
routes over the run's own experience to the end of what was visited. :class:`FrontierReturn`
gives pi_e's episodes that route (Ecoffet et al. 2019, "return, then explore"): the
collector's top level proposes its subgoals until it arrives (or stops gaining ground), and
pi_e acts from there. A deviation from the paper: the planner of
:class:`~hacx_torchrl.variants.returns.Returns`.

Its graph is built from the training episodes themselves: nodes are the ``cell`` m cells of
the visited end-goal positions, an edge joins the cells of two consecutive states (no map, no
critic). The return's target is a visited cell drawn with Go-Explore's count weight
``1 / sqrt(1 + visits)``.
"""

from __future__ import annotations

import heapq
from typing import Mapping, Sequence

import numpy as np
import torch

__all__ = ["FrontierReturn", "shortest_paths", "walk_ahead"]


def shortest_paths(edges: Sequence[Mapping[int, float]], source: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dijkstra from ``source`` over ``edges[a] = {b: length}``: each node's distance to ``source``,
    its next hop on the way there (``-1``: none) and the number of edges on that way (inf: no way).
    Pass the reversed edges of a directed graph to get the ways *to* ``source``."""
    n = len(edges)
    dist, nxt, hops = np.full(n, np.inf), np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
    dist[source] = hops[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, a = heapq.heappop(heap)
        if d > dist[a]:
            continue
        for b, w in edges[a].items():
            if d + w < dist[b]:
                dist[b], nxt[b], hops[b] = d + w, a, hops[a] + 1  # from b, the way goes through a
                heapq.heappush(heap, (d + w, b))
    return dist, nxt, hops


def walk_ahead(distance: np.ndarray, next_hop: np.ndarray, cell: int, target: int, lookahead: float) -> int:
    """The first node on ``cell``'s shortest way to ``target`` at least ``lookahead`` closer to it
    (or ``target``), with ``distance`` / ``next_hop`` from :func:`shortest_paths` from ``target``."""
    start = distance[cell]
    while cell != target and start - distance[cell] < lookahead:
        cell = int(next_hop[cell])
    return cell


class FrontierReturn:
    """The visited cells' graph, and routes over it to a rarely visited cell.

    Args:
        cell: cell size (m) of the graph's nodes.
        lookahead: each proposed subgoal lies about this many m of planned path ahead.
        patience: actions without a cell gained after which the return gives up.
        rest_dims: subgoal coordinates set to 0 in the proposed subgoals (velocities: arrive at rest).
        shrink: after an attempt that gained less than a cell, the next subgoal lies half as far
            ahead (down to one cell), and ``lookahead`` again after one that gained: the levels
            below head straight for their subgoal, and the state ``lookahead`` m of path ahead may
            lie behind a wall (``False``: always ``lookahead``).

    :meth:`record` adds one episode's states: their end-goal positions ``[n, 2]`` (consecutive,
    so that the cells they cross are joined) and their subgoal projections ``[n, d]`` (a cell
    proposes the first one recorded in it, at rest). :meth:`plan` draws a target and returns
    the planned distance to it; :meth:`subgoal` then gives the next subgoal, or ``None`` once
    the return is over: the target's cell reached, or ``patience`` actions since the planned
    distance last shrank by a cell (attempts of the levels below often gain nothing, then a lot).
    ``plan(..., final=g)`` makes ``g`` the last subgoal (e.g. the end goal, in subgoal space): it
    is proposed from where the target lies within the lookahead (``final_stretch`` turns True),
    and the return does not end in the target's cell (only by patience, or with the episode).

    >>> f = FrontierReturn(cell=1.0, lookahead=2.0, patience=100)
    >>> xy = np.array([[0.5, 0.5], [1.5, 0.5], [2.5, 0.5], [3.5, 0.5]])
    >>> f.record(xy, xy)
    >>> f.weights().round(3).tolist()  # every cell visited once
    [0.707, 0.707, 0.707, 0.707]
    >>> f.plan(np.array([0.5, 0.5]), np.random.default_rng(0), target=3)
    3.0
    >>> f.subgoal(np.array([0.5, 0.5]), 0).tolist(), f.subgoal(np.array([2.5, 0.5]), 10).tolist()
    ([2.5, 0.5], [3.5, 0.5])
    >>> f.subgoal(np.array([3.5, 0.5]), 20) is None  # arrived
    True
    """

    def __init__(self, *, cell: float, lookahead: float, patience: int, rest_dims: Sequence[int] = (),
                 shrink: bool = False) -> None:
        if not (np.isfinite(cell) and cell > 0) or not (np.isfinite(lookahead) and lookahead > 0):
            raise ValueError(f"FrontierReturn: cell and lookahead must be finite numbers > 0, got {cell}, {lookahead}")
        if not (isinstance(patience, (int, np.integer)) and patience >= 1):
            raise ValueError(f"FrontierReturn: patience must be an int >= 1 (actions), got {patience!r}")
        self.cell, self.lookahead, self.patience = float(cell), float(lookahead), int(patience)
        self.rest_dims, self.shrink = list(rest_dims), bool(shrink)
        self._index: dict[tuple[int, int], int] = {}
        self._keys: list[tuple[int, int]] = []
        self._neighbours: list[dict[int, float]] = []  # neighbour -> centre distance (m)
        self._centres = np.zeros((0, 2))
        self._counts = np.zeros(0, dtype=np.int64)
        self._rest: np.ndarray | None = None  # [n_cells, d]: the subgoal each cell proposes
        self._distance = self._next = None  # the current route: distance to the target, next hop
        self._target, self._remaining, self._best, self._best_step = -1, np.inf, np.inf, 0
        self._final: np.ndarray | None = None
        self.final_stretch = False  # the last subgoal was ``final``
        self._look, self._last = self.lookahead, np.inf  # shrink: this attempt's lookahead, the last remaining

    def __len__(self) -> int:
        return len(self._keys)

    # ----- the graph -----
    def record(self, xy: np.ndarray, subgoals: np.ndarray) -> None:
        """Add one episode's consecutive states: positions ``[n, 2]``, subgoal projections ``[n, d]``."""
        keys = np.floor(np.asarray(xy, dtype=np.float64)[:, :2] / self.cell).astype(np.int64)
        uniq, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        ids = np.empty(len(uniq), dtype=np.int64)
        new = []
        keys_list = uniq.tolist()
        for j in np.argsort(first).tolist():  # new cells numbered in the order they were first visited
            key = tuple(keys_list[j])
            c = self._index.get(key)
            if c is None:
                c = self._index[key] = len(self._keys)
                self._keys.append(key)
                self._neighbours.append({})
                new.append(j)
            ids[j] = c
        cells = ids[inverse.reshape(-1)]
        self._counts = np.concatenate([self._counts, np.zeros(len(new), dtype=np.int64)])
        np.add.at(self._counts, cells, 1)
        if new:
            self._centres = np.vstack([self._centres, (uniq[new] + 0.5) * self.cell])  # in the order of their ids
            rest = np.array(subgoals, dtype=np.float64)[first[new]]  # in the order of their ids
            rest[:, self.rest_dims] = 0.0
            self._rest = rest if self._rest is None else np.vstack([self._rest, rest])
        step = cells[:-1] != cells[1:]
        self._join(zip(cells[:-1][step].tolist(), cells[1:][step].tolist()))

    def _join(self, pairs) -> None:
        for a, b in pairs:
            if b not in self._neighbours[a]:
                self._neighbours[a][b] = self._neighbours[b][a] = float(np.linalg.norm(self._centres[a] - self._centres[b]))

    def weights(self) -> np.ndarray:
        """Each cell's weight as a return target: Go-Explore's ``1 / sqrt(1 + visits)``."""
        return 1.0 / np.sqrt(1.0 + self._counts)

    def rest(self, c: int) -> np.ndarray:
        """The subgoal cell ``c`` proposes: its first recorded state, at rest (a copy)."""
        return self._rest[c].copy()

    def visited_cell(self, xy: np.ndarray) -> int | None:
        """The id of ``xy``'s cell, or ``None`` where no recorded state lay in it."""
        return self._index.get(tuple(np.floor(np.asarray(xy[:2], dtype=np.float64) / self.cell).astype(np.int64).tolist()))

    def _cell_of(self, xy: np.ndarray) -> int:
        """The cell of ``xy``, or the nearest recorded one (a state recorded nowhere yet)."""
        c = self.visited_cell(xy)
        if c is not None:
            return c
        return int(np.linalg.norm(self._centres - np.asarray(xy[:2]), axis=1).argmin())

    # ----- one return -----
    def plan(self, xy: np.ndarray, rng: np.random.Generator, *, target: int | None = None,
             final: np.ndarray | None = None) -> float:
        """Draw a target (or take cell ``target``) reachable from ``xy``'s cell; return the planned
        distance to it (m; ``0.0``: nothing to return to, or no recorded way to ``target``)."""
        self._distance, self._target = None, -1
        if not len(self):
            return 0.0
        start = self._cell_of(xy)
        if target is None:  # the graph is undirected: reachable from the start = reaching it
            reach = shortest_paths(self._neighbours, start)[0]
            w = np.where(np.isfinite(reach), self.weights(), 0.0)
            w[start] = 0.0
            if w.sum() <= 0:
                return 0.0
            target = int(rng.choice(len(w), p=w / w.sum()))
        self._target = int(target)
        self._distance, self._next, _ = shortest_paths(self._neighbours, self._target)
        self._remaining = self._best = float(self._distance[start])
        self._best_step, self._look, self._last = 0, self.lookahead, np.inf
        self._final = None if final is None else np.array(final, dtype=np.float64)
        self.final_stretch = False
        if not np.isfinite(self._remaining):
            self._distance, self._target = None, -1
            return 0.0
        return self._remaining

    def subgoal(self, xy: np.ndarray, steps: int) -> np.ndarray | None:
        """The next subgoal of the return from ``xy`` after ``steps`` actions of the episode, or
        ``None``: the return is over (see the class)."""
        if self._distance is None:
            return None
        c = self._cell_of(xy)
        self._remaining = remaining = float(self._distance[c])
        if remaining <= self._best - self.cell + 1e-9:  # a new best by at least a cell
            self._best, self._best_step = remaining, steps
        if self.shrink:  # the last attempt gained a cell: full lookahead; else half the last one
            gained = remaining <= self._last - self.cell + 1e-9
            self._look = self.lookahead if gained else max(self.cell, self._look / 2)
            self._last = remaining
        arrived = c == self._target and self._final is None
        if arrived or not np.isfinite(remaining) or steps - self._best_step > self.patience:
            self._distance = None  # arrived, cut off, or no cell gained in `patience` actions
            return None
        subgoal, final = self._walk(c, self._look)
        self.final_stretch |= final
        return subgoal

    def _walk(self, c: int, lookahead: float) -> tuple[np.ndarray, bool]:
        """The route's subgoal ``lookahead`` m ahead of cell ``c``, and whether it is the ``final`` one."""
        ahead = walk_ahead(self._distance, self._next, c, self._target, lookahead)
        if ahead == self._target and self._final is not None:
            return self._final.copy(), True
        return self.rest(ahead), False

    @property
    def remaining(self) -> float:
        """Planned distance (m) from where the last subgoal was asked to the target."""
        return self._remaining

    # ----- state -----
    def state_dict(self) -> dict:
        """The graph as tensors (a checkpoint's part; the current route is an episode's and not saved)."""
        edges = sorted((a, b) for a, nb in enumerate(self._neighbours) for b in nb if a < b)
        d = 0 if self._rest is None else self._rest.shape[1]
        return {"cells": torch.tensor(self._keys, dtype=torch.int64).reshape(-1, 2),
                "counts": torch.from_numpy(self._counts.copy()),
                "rest": torch.from_numpy(self._rest.copy()) if self._rest is not None else torch.zeros(0, d),
                "edges": torch.tensor(edges, dtype=torch.int64).reshape(-1, 2)}

    def load_state_dict(self, state: dict) -> None:
        cells, counts, rest, edges = (state[k].numpy() for k in ("cells", "counts", "rest", "edges"))
        n = len(cells)
        if counts.shape != (n,) or len(rest) != n or (len(edges) and not (0 <= edges.min() and edges.max() < n)):
            raise ValueError(f"FrontierReturn.load_state_dict: {n} cells with {counts.shape} counts, {len(rest)} "
                             f"subgoals and edges within [{edges.min() if len(edges) else 0}, "
                             f"{edges.max() if len(edges) else 0}]")
        self._keys = [tuple(k) for k in cells.tolist()]
        self._index = {k: i for i, k in enumerate(self._keys)}
        self._counts = counts.astype(np.int64).copy()
        self._rest = rest.astype(np.float64).copy() if n else None
        self._centres = (cells.reshape(-1, 2).astype(np.float64) + 0.5) * self.cell
        self._neighbours = [{} for _ in range(n)]
        self._join(edges.tolist())
        self._distance = None
