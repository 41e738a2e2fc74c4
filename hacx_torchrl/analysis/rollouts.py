"""Probes that drive a greedy level or hierarchy: episodes in the env, or the bottom level's actions over the map.

The bottom level alone (:func:`greedy_reach`, :func:`walking_speed`, :func:`heading_by_position`) or
the whole hierarchy in greedy test episodes of a collector (:func:`path_reach`, :func:`direction_reach`),
in training episodes (:func:`attempt_novelty`), or with one level's actor replaced by a waypoint oracle
over the maze (:func:`waypoint_reach`) or over the run's own replay (:func:`experience_reach`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch

from hacx_envs import layouts
from hacx_torchrl.analysis._common import _at_rest, _path_along, level_goal_space
from hacx_torchrl.analysis.mazes import ExperienceGraph
from hacx_torchrl.collector import level_key
from hacx_torchrl.goal_env import GoalEnv
from hacx_torchrl.hierarchy import Hierarchy
from hacx_torchrl.transition import TransitionType

__all__ = ["greedy_reach", "heading_by_position", "walking_speed", "path_reach", "direction_reach", "attempt_novelty",
           "waypoint_reach", "experience_reach"]


def greedy_reach(env: GoalEnv, agent: Hierarchy, offsets: Sequence[Sequence[float]], *, trials: int = 1,
                 max_actions: int | None = None) -> list[dict[str, float]]:
    """Drive the greedy bottom level towards subgoals placed at ``offsets`` from the start.

    After each reset the subgoal is the start state's projection onto level 0's goal
    space with its first ``len(offset)`` coordinates (the position) shifted by the
    offset; the other coordinates (ant: height and velocities) stay the start's.
    Level 0 then acts greedily for at most ``max_actions`` actions (default: its H).

    Returns:
        one dict per offset, averaged over ``trials`` resets: ``start_distance`` and
        ``final_distance`` (position part, metres), ``progress`` (their difference:
        how far the level got towards the subgoal) and ``reached`` (share of trials in
        which the subgoal was achieved).
    """
    if trials < 1:
        raise ValueError(f"greedy_reach: trials must be >= 1, got {trials}")
    space, project = level_goal_space(agent, 0)
    actor = agent.levels[0].actor.module.numpy_snapshot()
    steps = agent.levels[0].horizon if max_actions is None else int(max_actions)
    if steps < 1:
        raise ValueError(f"greedy_reach: max_actions must be >= 1, got {max_actions}")
    results = []
    for offset in offsets:
        offset = np.asarray(offset, dtype=np.float64).reshape(-1)
        if not 1 <= offset.size <= space.dim:
            raise ValueError(f"greedy_reach: an offset needs 1 to {space.dim} coordinates, got {offset.tolist()}")
        m = offset.size
        acc = np.zeros(4)
        for _ in range(trials):
            state, _ = env.reset_numpy()
            goal = project(state).astype(np.float64)
            goal[:m] += offset
            start = float(np.linalg.norm(goal[:m] - project(state)[:m]))
            reached = False
            for _ in range(steps):
                state = env.step_numpy(actor(state, goal))
                if space.achieved(goal, project(state)):
                    reached = True
                    break
            final = float(np.linalg.norm(goal[:m] - project(state)[:m]))
            acc += (start, final, start - final, reached)
        acc /= trials
        results.append(dict(zip(("start_distance", "final_distance", "progress", "reached"), acc.tolist())))
    return results


def heading_by_position(agent: Hierarchy, radii: Sequence[float], *, distance: float = 1.5, samples: int = 512,
                        seed: int = 0) -> list[dict[str, float]]:
    """Does greedy level 0 head for its subgoal everywhere on the map, or only where it learned?

    For a point-mass hierarchy (state ``(x, y, ...)``, primitive action = a force in
    ``(x, y)``): ``samples`` states at rest on the square ``max(|x|, |y|) = r`` around the
    origin, each with a subgoal ``distance`` m away in a random direction (its other
    coordinates the state's projection). Returns per radius the median cosine between the
    greedy action and the subgoal's direction (``cos_median``; 1: straight at it) and the
    share of states where it exceeds 0.7 (``aligned``).
    """
    if samples < 1 or not distance > 0:
        raise ValueError(f"heading_by_position: samples must be >= 1 and distance > 0, got {samples} and {distance}")
    level = agent.levels[0]
    if level.action_dim != 2:
        raise ValueError(f"heading_by_position: needs a point's 2-d force as level 0's action, got {level.action_dim} dims")
    _, project = level_goal_space(agent, 0)
    actor = level.actor.module.numpy_snapshot()
    rng = np.random.default_rng(seed)
    out = []
    for r in radii:
        p = rng.uniform(-1.0, 1.0, (samples, 2))
        side = rng.integers(0, 2, samples)  # put one coordinate on the square's edge
        p[np.arange(samples), side] = np.sign(p[np.arange(samples), side]) * 1.0
        state = np.zeros((samples, level.obs_dim))
        state[:, :2] = float(r) * p
        angle = rng.uniform(0.0, 2 * np.pi, samples)
        d = distance * np.stack([np.cos(angle), np.sin(angle)], 1)
        goal = project(state).astype(np.float64)
        goal[:, :2] += d
        a = actor(state, goal)[:, :2]
        cos = (a * d).sum(1) / (np.linalg.norm(a, axis=1) * distance + 1e-12)
        out.append({"radius": float(r), "cos_median": float(np.median(cos)), "aligned": float(np.mean(cos > 0.7))})
    return out


def walking_speed(env: GoalEnv, agent: Hierarchy, directions: int = 8, *, actions: int = 150, warmup: int = 50,
                  lead: float = 1.5) -> list[dict[str, float]]:
    """How far the greedy bottom level walks per action in a straight line (the robot's cruising speed).

    For each of ``directions`` headings (evenly spaced from +x), after a reset level 0's
    subgoal is kept ``lead`` m ahead of the robot's progress along the heading (its other
    coordinates, e.g. the ant's height and velocities, stay the start state's, as in
    :func:`greedy_reach`) for ``actions`` actions. The speed is the progress along the heading
    from action ``warmup`` to the end, per action, so the start from rest does not count.
    Walls stop a walk: use an open arena (e.g. the ``open_field`` task; the agent may be
    built for another task of the same walker) whose episodes last ``actions`` or more.

    Returns:
        one dict per heading: ``heading`` (degrees), ``speed`` (m per action) and
        ``lateral`` (final distance off the line, m).
    """
    if directions < 1 or not 0 <= warmup < actions:
        raise ValueError(f"walking_speed: need directions >= 1 and 0 <= warmup < actions, got {directions}, "
                         f"{warmup}, {actions}")
    if env.hierarchy_spec.max_actions < actions:
        raise ValueError(f"walking_speed: the env's episodes last {env.hierarchy_spec.max_actions} actions, "
                         f"fewer than actions={actions}")
    space, project = level_goal_space(agent, 0)
    actor = agent.levels[0].actor.module.numpy_snapshot()
    results = []
    for angle in np.linspace(0.0, 2 * np.pi, directions, endpoint=False):
        heading = np.array([np.cos(angle), np.sin(angle)])
        state, _ = env.reset_numpy()
        goal = project(state).astype(np.float64)
        origin = goal[:2].copy()
        along = np.empty(actions + 1)
        along[0] = 0.0
        for t in range(actions):
            goal[:2] = origin + (along[t] + lead) * heading
            state = env.step_numpy(actor(state, goal))
            along[t + 1] = (project(state)[:2] - origin) @ heading
        off = project(state)[:2] - origin - along[-1] * heading
        results.append(dict(heading=float(np.degrees(angle)), speed=float((along[-1] - along[warmup]) / (actions - warmup)),
                            lateral=float(np.linalg.norm(off))))
    return results


def path_reach(collector, layout: layouts.Layout, distances: Sequence[float], *, goals: int = 3,
               tolerance: float = 1.0, allowed: Callable[[np.ndarray], np.ndarray] | None = None,
               cell: float = 0.5, seed: int = 0) -> list[dict[str, float]]:
    """How far along a maze the greedy goal-conditioned hierarchy gets: one test episode per end goal.

    For each distance ``d`` (metres of shortest free path from the start region's centre,
    i.e. along the corridor, not the straight line), up to ``goals`` free cell centres whose
    path distance is within ``tolerance`` of ``d`` are drawn (``allowed(points) -> bool``
    keeps only some, e.g. the cells a run visited), and a greedy test episode of
    ``collector`` (a :class:`~hacx_torchrl.HierarchicalCollector` whose env is the layout's
    task) runs towards each as its end goal.

    Returns:
        one dict per distance: ``distance``, ``goals`` (how many were drawn; 0 if no cell
        qualifies), ``success`` (share of episodes reaching their goal) and
        ``closest_distance`` (mean of the episodes' closest straight-line distance, m).
    """
    if goals < 1 or not tolerance > 0:
        raise ValueError(f"path_reach: need goals >= 1 and tolerance > 0, got {goals} and {tolerance}")
    centres, along = layouts.corridor_cells(layout, cell=cell)
    ok = np.ones(len(along), bool) if allowed is None else np.asarray(allowed(centres), bool)
    rng = np.random.default_rng(seed)
    results = []
    for d in distances:
        cand = np.nonzero(ok & (np.abs(along - d) <= tolerance))[0]
        row = {"distance": float(d), "goals": 0, "success": float("nan"), "closest_distance": float("nan")}
        if len(cand):
            pick = centres[rng.choice(cand, min(goals, len(cand)), replace=False)]
            ep = collector.evaluate(len(pick), goals=pick)
            row.update(goals=len(pick), success=float(ep["success"].float().mean()),
                       closest_distance=float(ep["closest_distance"].mean()))
        results.append(row)
    return results


def direction_reach(collector, radius: float, *, directions: int = 8, trials: int = 2,
                    start: Sequence[float] = (0.0, 0.0)) -> list[dict[str, float]]:
    """Does the greedy goal-conditioned hierarchy reach goals in every direction, or only where it has been?

    End goals ``radius`` m from ``start`` (the task's start region's centre; (x, y)) at
    ``directions`` evenly spaced angles (0 = +x, counter-clockwise); ``trials`` greedy test
    episodes of ``collector`` towards each. Returns per direction ``angle`` (degrees),
    ``success`` and ``closest_distance`` (mean over the trials, m).
    """
    if directions < 1 or trials < 1 or not radius > 0:
        raise ValueError(f"direction_reach: need directions >= 1, trials >= 1 and radius > 0, "
                         f"got {directions}, {trials} and {radius}")
    out = []
    for k in range(directions):
        angle = 2 * np.pi * k / directions
        goal = np.asarray(start, dtype=np.float64) + radius * np.array([np.cos(angle), np.sin(angle)])
        ep = collector.evaluate(trials, goals=goal[None])
        out.append({"angle": float(np.degrees(angle)), "success": float(ep["success"].float().mean()),
                    "closest_distance": float(ep["closest_distance"].mean())})
    return out


def attempt_novelty(collector, is_new: Callable[[torch.Tensor], torch.Tensor], *, episodes: int = 10,
                    ) -> dict[str, dict[str, float]]:
    """Do the top level's attempts in training episodes end in, or pass through, "new" states?

    Runs ``episodes`` training episodes of ``collector`` (exploration noise on, nothing learned;
    it consumes the collector's episode count and random stream) and cuts each episode's
    primitive trace at the end of each top-level attempt (its hindsight-action row's
    ``("next", "achieved_goal")``). ``is_new(points) -> bool tensor`` judges the end-goal
    projections, e.g. ``RNDCurriculum.is_new``. Returns per driver of the top level
    (``"pi_e"``, ``"pi_g"``; only those that drove): ``attempts``, ``end_new`` (share of
    attempts whose last state is new: pi_e's reward), ``through_new`` (share with any new
    state on the way), ``new_steps`` (share of their states that are new),
    ``displacement`` (median straight-line distance from the attempt's first to last state)
    and ``actions`` (median primitive actions per attempt).
    """
    if episodes < 1:
        raise ValueError(f"attempt_novelty: episodes must be >= 1, got {episodes}")
    rows: dict[str, list[tuple[float, ...]]] = {"pi_e": [], "pi_g": []}
    for _ in range(episodes):
        batch = collector.rollout()
        trace = batch["visited", "achieved_goal"]
        new = is_new(trace).reshape(-1).bool()
        top = batch[level_key(collector.agent.num_levels - 1)]
        ends = top["next", "achieved_goal"][top["transition_type"] == int(TransitionType.HINDSIGHT_ACTION)]
        driver = "pi_e" if bool(batch["episodes", "explore"][0]) else "pi_g"
        start = 0
        for end_goal in ends:  # attempts in order; each ends at the first matching state after the last end
            match = (trace[start + 1:] == end_goal).all(-1).nonzero()
            if not len(match):  # both come from one float64 state cast to float32; a collector that breaks that lands here
                raise RuntimeError("attempt_novelty: an attempt's end state is not in the episode's trace "
                                   "(the collector's top-level rows and its visited trace disagree)")
            end = start + 1 + int(match[0])
            seg = new[start + 1:end + 1]
            rows[driver].append((float(new[end]), float(seg.any()), float(seg.float().mean()),
                                 float(torch.linalg.vector_norm(trace[end] - trace[start])), float(end - start)))
            start = end
    out = {}
    for driver, r in rows.items():
        if r:
            a = np.asarray(r)
            out[driver] = {"attempts": len(a), "end_new": float(a[:, 0].mean()), "through_new": float(a[:, 1].mean()),
                           "new_steps": float(a[:, 2].mean()), "displacement": float(np.median(a[:, 3])),
                           "actions": float(np.median(a[:, 4]))}
    return out


def waypoint_reach(collector, layout: layouts.Layout, spacings: Sequence[float], *, episodes: int = 2,
                   level: int | None = None, cell: float = 0.5, margin: float = 1.0) -> list[dict[str, float]]:
    """Can the levels below ``level`` (default: the top) follow a maze's corridor when their goals are reachable?

    Greedy test episodes of ``collector`` (a point-mass hierarchy, state ``(x, y, ...)``) on
    the task's own goal, in which level ``level``'s actor (>= 1) is replaced by a waypoint
    oracle: at each of its attempts it proposes, at rest, the cell centre ``S`` m further
    along the shortest path from the state to the goal over the cells at least ``margin`` m
    from every wall (4-connected, descending the goal's path-distance field: the corridor's
    middle, not its inner corners; the goal itself once it is nearer), whatever goal the
    levels above give it. ``S = 0`` keeps the level's own actor, measured the same way. If
    the levels below reach far with the oracle and not with ``S = 0``, the level's choice of
    subgoals is what fails.

    Returns per spacing ``S``: ``episodes``, ``success`` (share), ``furthest`` (median over the
    episodes of the farthest path distance from the start region's centre reached, m),
    ``attempts`` (mean attempts of ``level`` per episode), ``progress`` (median path distance
    gained per attempt, m), ``actions`` (median primitive actions per attempt) and ``closest``
    (median test closest distance to the goal, m).
    """
    agent = collector.agent
    level = _replaced_level(agent, level, episodes, spacings, "waypoint_reach", "spacings")
    centres, along = layouts.corridor_cells(layout, cell=cell)
    grid = layouts.occupancy_grid(layout, cell=cell, margin=margin)
    inner = np.array([grid.center(iy, ix) for iy, ix in zip(*np.nonzero(grid.free))]).reshape(-1, 2)
    project_sub, state_dim = agent.task_spec.project_subgoal, agent.task_spec.state_dim
    to_goal: dict[tuple, np.ndarray] = {}  # the goal's path-distance field, per goal cell

    def path(xy: np.ndarray) -> np.ndarray:
        return _path_along(centres, along, xy)

    def waypoint(xy: np.ndarray, goal_xy: np.ndarray, spacing: float) -> np.ndarray:
        key = grid.index(goal_xy)
        if key not in to_goal:
            to_goal[key] = layouts.path_distances(grid, goal_xy)
        dist = to_goal[key]
        ny, nx = dist.shape
        here = grid.index(xy)
        if not np.isfinite(dist[here]):  # within the margin of a wall: from the nearest cell outside it
            here = grid.index(inner[np.linalg.norm(inner - xy, axis=1).argmin()])
        start = dist[here]
        while start - dist[here] < spacing and dist[here] > 0:
            iy, ix = here
            here = min(((iy + dy, ix + dx) for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1))
                        if 0 <= iy + dy < ny and 0 <= ix + dx < nx), key=lambda c: dist[c])
        return goal_xy if dist[here] == 0 else grid.center(*here)

    def at_rest(xy: np.ndarray) -> np.ndarray:
        return project_sub(_at_rest(xy[None], state_dim))[0]

    def policy(spacing: float, own: Callable) -> Callable:
        if spacing == 0:
            return own
        return lambda observation, goal: at_rest(waypoint(observation[:2], collector._end_goal[:2], spacing))

    out = []
    for spacing in spacings:
        row = _replaced_level_episodes(collector, level, lambda own, s=spacing: policy(s, own), path, episodes)
        out.append({"spacing": float(spacing), **row})
    return out


def _replaced_level(agent: Hierarchy, level: int | None, episodes: int, values: Sequence[float], caller: str,
                    what: str) -> int:
    """The checked level (default: the top) whose actor a probe replaces, after checking its episodes and values."""
    if episodes < 1 or any(not (0 <= s < float("inf")) for s in values):
        raise ValueError(f"{caller}: need episodes >= 1 and finite {what} >= 0, got {episodes} and {list(values)}")
    level = agent.num_levels - 1 if level is None else level
    if not 1 <= level < agent.num_levels:
        raise ValueError(f"{caller}: level must be in [1, {agent.num_levels - 1}] (a subgoal level), got {level}")
    return level


def _replaced_level_episodes(collector, level: int, make: Callable[[Callable], Callable],
                             path: Callable[[np.ndarray], np.ndarray], episodes: int) -> dict[str, float]:
    """Greedy test episodes with level ``level``'s actor replaced by ``make(own_actor)``; the collector is
    restored after. ``path`` maps positions ``[n, 2]`` to path distances. See :func:`waypoint_reach` for the keys."""
    agent, hook = collector.agent, collector.on_step
    calls, positions, summary = [], [], []
    actors, explorer = agent.numpy_actors()
    policy = make(actors[level])

    def replaced(observation, goal):
        calls.append((collector._steps, float(path(observation[None, :2])[0])))
        return policy(observation, goal)

    try:
        collector.set_actors((actors[:level] + [replaced] + actors[level + 1:], explorer))
        collector.on_step = lambda c: positions.append(c._trace[c._steps, :2].copy())
        for _ in range(episodes):
            calls.clear()
            positions.clear()
            ep = collector.evaluate(1)
            steps = int(ep["steps"][0])
            reached = path(np.asarray(positions)) if positions else np.zeros(1)
            marks = calls + [(steps, float(reached[-1]))]
            per = [(b[1] - a[1], b[0] - a[0]) for a, b in zip(marks[:-1], marks[1:])]
            summary.append((float(ep["success"][0]), float(reached.max()), len(calls), per,
                            float(ep["closest_distance"][0])))
    finally:
        collector.set_actors(None)
        collector.on_step = hook
    per = [p for s in summary for p in s[3]]
    return {"episodes": episodes, "success": float(np.mean([s[0] for s in summary])),
            "furthest": float(np.median([s[1] for s in summary])),
            "closest": float(np.median([s[4] for s in summary])),
            "attempts": float(np.mean([s[2] for s in summary])),
            "progress": float(np.median([p[0] for p in per])) if per else float("nan"),
            "actions": float(np.median([p[1] for p in per])) if per else float("nan")}


def experience_reach(collector, layout: layouts.Layout, graph: ExperienceGraph, lookaheads: Sequence[float], *,
                     episodes: int = 2, level: int | None = None) -> list[dict[str, float]]:
    """Greedy test episodes on the task's goal with level ``level``'s actor (default: the top)
    replaced by :class:`ExperienceGraph` planning: at each attempt it proposes, at rest, the state the
    replay reached ``lookahead`` m of planned path ahead (``0``: the level's own actor). The
    waypoint oracle of :func:`waypoint_reach` with the run's own experience in place of the maze's
    map: what a top level that routes over what was visited would reach. Same keys as
    :func:`waypoint_reach`, ``lookahead`` in place of ``spacing``, and ``closest`` (median test
    closest distance, m)."""
    agent = collector.agent
    level = _replaced_level(agent, level, episodes, lookaheads, "experience_reach", "lookaheads")
    centres, along = layouts.corridor_cells(layout, cell=0.5)
    project_sub, state_dim = agent.task_spec.project_subgoal, agent.task_spec.state_dim

    def path(xy: np.ndarray) -> np.ndarray:
        return _path_along(centres, along, xy)

    def policy(lookahead: float, own: Callable) -> Callable:
        if lookahead == 0:
            return own
        return lambda observation, goal: project_sub(_at_rest(graph.subgoal(observation, lookahead)[None], state_dim))[0]

    return [{"lookahead": float(s), **_replaced_level_episodes(collector, level, lambda own, s=s: policy(s, own),
                                                               path, episodes)} for s in lookaheads]
