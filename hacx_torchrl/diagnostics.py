"""Probes of a training hierarchy: why a level does (not) learn.

Each probe reads a sample of a level's replay buffer (or drives the env with a greedy
level) and returns plain numbers; ``recipes/diagnose.py`` prints them for a saved run.
They measure the failure modes documented in ``docs/results.md`` ("Why the ant runs
fail"): hindsight goals that are already met where the transition starts (they reward
every action), a critic that barely depends on the action, an actor pinned at its
bounds, and a bottom level that does not move towards its subgoals.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase

from hacx_envs import layouts
from hacx_envs.goal_spec import GoalSpace
from hacx_torchrl.collector import level_key
from hacx_torchrl.frontier import shortest_paths, walk_ahead
from hacx_torchrl.goal_env import GoalEnv
from hacx_torchrl.hierarchy import Hierarchy
from hacx_torchrl.level import action_box
from hacx_torchrl.transition import TransitionType

__all__ = ["level_goal_space", "hindsight_goal_stats", "actor_saturation", "q_action_spread", "greedy_reach",
           "walking_speed", "path_reach", "q_by_distance", "curiosity_bonus", "visited_frontier", "subgoal_distance",
           "subgoal_walls", "critic_saturation", "novelty_coverage", "heading_by_position", "direction_reach",
           "attempt_novelty", "corridor_subgoals", "waypoint_reach", "explore_rows",
           "explore_subgoals", "bootstrap_rows", "candidate_search", "ExperienceGraph", "experience_reach"]


def _check_index(agent: Hierarchy, index: int) -> None:
    if not 0 <= index < agent.num_levels:
        raise ValueError(f"diagnostics: level index must be in [0, {agent.num_levels - 1}], got {index}")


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


def hindsight_goal_stats(agent: Hierarchy, index: int, batch: TensorDictBase) -> dict[str, float]:
    """How informative level ``index``'s hindsight-goal rows are.

    Args:
        agent: the hierarchy the rows were collected for.
        index: the level.
        batch: the level's transitions (e.g. a replay-buffer sample).

    Returns:
        ``hindsight_goal_share``: share of the rows that are hindsight-goal rows;
        ``reached_share``: of those, the share with reward 0 (goal reached at the
        next state); ``met_at_start_share``: of those, the share whose goal was
        already met by the transition's *start* state, which reward any action
        (on the ant's bottom level: 83-89 % after hundreds of episodes). NaN where
        there are no hindsight-goal rows.
    """
    space, project = level_goal_space(agent, index)
    hg = (batch.get("transition_type") == int(TransitionType.HINDSIGHT_GOAL)).numpy()
    n = int(hg.sum())
    out = {"hindsight_goal_share": n / max(len(hg), 1), "reached_share": float("nan"), "met_at_start_share": float("nan")}
    if n:
        goal = batch.get("goal").numpy()[hg]
        start = project(batch.get("observation").numpy()[hg].astype(np.float64))
        out["reached_share"] = float((batch.get(("next", "reward")).numpy()[hg, 0] == 0).mean())
        out["met_at_start_share"] = float(space.achieved(goal, start).mean())
    return out


def _inputs(batch: TensorDictBase, explore: bool) -> tuple[torch.Tensor, ...]:
    obs = batch.get("observation")
    return (obs,) if explore else (obs, batch.get("goal"))


@torch.no_grad()
def actor_saturation(agent: Hierarchy, index: int, batch: TensorDictBase, *, tol: float = 0.01,
                     explore: bool = False) -> float:
    """Share of level ``index``'s greedy action components within ``tol`` of a bound.

    ``tol`` is a fraction of each dimension's half-range. A tanh actor near 1.0 here
    has stopped learning (its gradient vanishes). ``explore=True`` probes pi_e.
    """
    _check_index(agent, index)
    if not 0 < tol < 1:
        raise ValueError(f"actor_saturation: tol must be in (0, 1), got {tol}")
    level = agent.levels[index]
    actor = _pick(level, explore, "explore_actor", "actor").module
    action = actor(*_inputs(batch, explore))
    half = (level.action_high - level.action_low) / 2
    edge = torch.minimum(action - level.action_low, level.action_high - action)
    return float((edge <= tol * half).float().mean())


@torch.no_grad()
def critic_saturation(agent: Hierarchy, index: int, batch: TensorDictBase, *, bound: float = 8.0,
                      explore: bool = False) -> dict[str, float]:
    """Where level ``index``'s sigmoid critic ``-H * sigmoid(z)`` sits, at the batch's stored actions.

    ``z`` is :meth:`BoundedCritic.logits <hacx_torchrl.level.BoundedCritic.logits>`.
    ``saturated``: share of rows with ``|z| > bound`` (8: the sigmoid's slope is below
    3.4e-4 there, so neither the critic nor the actor gets a gradient); ``z_median``: the
    median of ``z``. A linear critic (``output="linear"``) has no sigmoid: both are NaN.
    """
    _check_index(agent, index)
    critic = _pick(agent.levels[index], explore, "explore_critic", "critic").module
    if critic.output != "sigmoid":
        return {"saturated": float("nan"), "z_median": float("nan")}
    z = critic.logits(*_inputs(batch, explore), batch.get("action")).squeeze(-1)
    return {"saturated": float((z.abs() > bound).float().mean()), "z_median": float(z.median())}


@torch.no_grad()
def bootstrap_rows(agent: Hierarchy, index: int, batch: TensorDictBase) -> list[dict]:
    """Level ``index``'s critic on its replay rows, per transition type: does it climb above its data?

    Per type present in ``batch`` (a level's rows): ``rows``; the mean ``reward`` and
    ``no_bootstrap`` share; the critic's mean Q at the stored action (``q_data``) and at the
    actor's greedy action from the same state and goal (``q_greedy``); over the rows that
    bootstrap, the mean of ``Q(s', g', pi(s', g'))`` (``q_next``, NaN if none); and the mean TD
    target ``clip(r + gamma (1 - no_bootstrap) Q(s', g', pi(s', g')), -H, 0)`` (HAC's clip).
    ``q_greedy`` far above ``q_data`` on rows whose targets the critic fits is an actor on an
    optimistic bump of its critic; when ``q_next`` sits there too, the target inherits it.
    """
    _check_index(agent, index)
    level = agent.levels[index]
    actor, critic = level.actor.module, level.critic.module
    obs, goal, action = batch.get("observation"), batch.get("goal"), batch.get("action")
    nobs, ngoal = batch.get(("next", "observation")), batch.get(("next", "goal"))
    reward = batch.get(("next", "reward")).reshape(-1)
    cut = batch.get(("next", "no_bootstrap")).reshape(-1)
    q_data = critic(obs, goal, action).reshape(-1)
    q_greedy = critic(obs, goal, actor(obs, goal)).reshape(-1)
    q_next = critic(nobs, ngoal, actor(nobs, ngoal)).reshape(-1)
    target = (reward + agent.config.gamma * (~cut) * q_next).clamp(-level.q_bound, 0.0)
    kinds = batch.get("transition_type").reshape(-1)
    out = []
    for kind in TransitionType:
        m = kinds == int(kind)
        if not bool(m.any()):
            continue
        boot = m & ~cut
        out.append({"type": kind.name.lower(), "rows": int(m.sum()), "reward": float(reward[m].mean()),
                    "no_bootstrap": float(cut[m].float().mean()), "q_data": float(q_data[m].mean()),
                    "q_greedy": float(q_greedy[m].mean()),
                    "q_next": float(q_next[boot].mean()) if bool(boot.any()) else float("nan"),
                    "target": float(target[m].mean())})
    return out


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


def subgoal_distance(agent: Hierarchy, index: int, batch: TensorDictBase) -> dict[str, float]:
    """How far level ``index``'s subgoals lie from where they are set (``index`` >= 1).

    Distance in the subgoal space's position coordinates (``x``, ``y`` where it names them,
    else all). ``achieved``: median over the hindsight-action rows, whose action is the state
    the level below actually reached in its attempt, i.e. how far one attempt of the level
    below gets; ``greedy``: median of the level's actor's own subgoals on the batch's states
    and goals, and ``greedy_p90`` their 90th percentile. A level whose attempts could cover
    H times its lower level's but whose subgoals do not grow with it spends its horizon
    without covering distance.
    """
    space = agent.task_spec.subgoal
    dims = [i for i, n in enumerate(space.names) if n in ("x", "y")] or list(range(space.dim))
    at, greedy = (x[:, dims] for x in _greedy_subgoals(agent, index, batch, "subgoal_distance"))
    d_greedy = np.linalg.norm(greedy - at, axis=-1)
    ha = (batch.get("transition_type") == int(TransitionType.HINDSIGHT_ACTION)).numpy().reshape(-1)
    d_achieved = np.linalg.norm(batch.get("action").numpy()[:, dims] - at, axis=-1)[ha]
    return {"achieved": float(np.median(d_achieved)) if ha.any() else float("nan"),
            "greedy": float(np.median(d_greedy)), "greedy_p90": float(np.quantile(d_greedy, 0.9))}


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


@torch.no_grad()
def candidate_search(agent: Hierarchy, index: int, batch: TensorDictBase, *, candidates: int = 32,
                     generator: torch.Generator | None = None) -> dict[str, float]:
    """Does level ``index``'s actor find its critic's best? Against ``candidates`` uniform actions per row.

    Per row of ``batch`` (a level's rows) the candidates are drawn uniformly in the actor's box
    at the row's state (``GoalActor.box``) and rated by the critic. Returns ``beaten``: the share of rows where the best candidate is rated above the
    actor's own action; ``beaten_by_1``: where it is rated more than 1 (one action's reward)
    above; ``q_actor`` / ``q_best``: their mean Q; ``distance``: the median distance between the
    actor's action and the best candidate over the beaten rows (NaN if none).
    A best candidate far away and beating the actor on most rows is a critic whose maximum the
    actor does not find (docs/results.md, "The top actor trained towards its critic's best").
    """
    _check_index(agent, index)
    if candidates < 1:
        raise ValueError(f"candidate_search: candidates must be >= 1, got {candidates}")
    level = agent.levels[index]
    actor, critic = level.actor.module, level.critic.module
    inputs = list(_inputs(batch, False))
    action = actor(*inputs)
    q = critic(*inputs, action).reshape(-1)
    low, high = actor.box(inputs[0])
    cand = low + torch.rand((candidates, *low.shape), generator=generator, device=low.device) * (high - low)
    rows = cand.shape[1]  # candidate-major: row i of candidate j at j * rows + i
    q_best, j = critic(*[x.repeat(candidates, 1) for x in inputs], cand.reshape(candidates * rows, -1)).reshape(
        candidates, rows).max(0)
    best = cand[j, torch.arange(rows, device=cand.device)]
    beaten = q_best > q
    far = (action - best).norm(dim=-1)[beaten]
    return {"beaten": float(beaten.float().mean()), "beaten_by_1": float((q_best > q + 1.0).float().mean()),
            "q_actor": float(q.mean()), "q_best": float(q_best.mean()),
            "distance": float(far.median()) if far.numel() else float("nan")}


@torch.no_grad()
def q_action_spread(agent: Hierarchy, index: int, batch: TensorDictBase, *, num_actions: int = 16,
                    explore: bool = False, generator: torch.Generator | None = None) -> dict[str, float]:
    """How much level ``index``'s critic depends on the action.

    For every state of ``batch``, Q is evaluated at ``num_actions`` uniform random
    actions within the level's bounds.

    Returns:
        ``q_mean``: mean Q over states and actions; ``q_action_std``: the std of Q over
        the actions, averaged over states (close to 0: the critic gives the actor no
        direction); ``q_greedy``: mean Q of the actor's own actions.
    """
    _check_index(agent, index)
    if num_actions < 2:
        raise ValueError(f"q_action_spread: num_actions must be >= 2, got {num_actions}")
    level = agent.levels[index]
    actor = _pick(level, explore, "explore_actor", "actor").module
    critic = _pick(level, explore, "explore_critic", "critic").module
    inputs = _inputs(batch, explore)
    n = inputs[0].shape[0]
    low, high = level.action_low, level.action_high
    u = torch.rand(num_actions, n, low.numel(), generator=generator)
    actions = low + u * (high - low)
    rep = [x.expand(num_actions, *x.shape) for x in inputs]
    q = critic(*rep, actions).squeeze(-1)  # [num_actions, n]
    return {
        "q_mean": float(q.mean()),
        "q_action_std": float(q.std(0).mean()),
        "q_greedy": float(critic(*inputs, actor(*inputs)).mean()),
    }


@torch.no_grad()
def q_by_distance(agent: Hierarchy, index: int, batch: TensorDictBase, *, radius: float,
                  edges: Sequence[float] | None = None, points: int = 17) -> dict:
    """Does level ``index``'s critic (``index`` >= 1) tell near subgoals from far ones?

    Per row of ``batch`` (a level's rows), Q at subgoals on a grid of ``points`` per position
    coordinate (``x``, ``y`` where the subgoal space names them, else all), offsets in
    ``[-radius, radius]`` from the row's state (e.g. the level's ``--subgoal-range`` box), the
    other coordinates those of the actor's own subgoal, clipped to the level's bounds. Returns
    ``edges`` (default: 1 m bins out to the grid's farthest point); ``q_median`` / ``q_mean``: per
    bin ``[edges[j], edges[j+1])`` of the offset's length, Q over rows and grid points (NaN for an
    empty bin);
    ``best_distance``: the median offset length of each row's best grid point; ``actor_distance``:
    the median distance of the actor's own subgoal from the state. A critic whose unreachable
    subgoals rate like its reachable ones gives the actor no reason to stay in reach
    (docs/results.md, CHAC's level 1 at its box's corner).
    """
    if points < 2 or not 0 < radius < float("inf"):
        raise ValueError(f"q_by_distance: need points >= 2 and a finite radius > 0, got {points} and {radius}")
    space = agent.task_spec.subgoal
    dims = [i for i, n in enumerate(space.names) if n in ("x", "y")] or list(range(space.dim))
    edges = [float(e) for e in (range(int(np.floor(radius * len(dims) ** 0.5)) + 2) if edges is None else edges)]
    if len(edges) < 2 or edges[0] < 0 or any(b <= a for a, b in zip(edges, edges[1:])):
        raise ValueError(f"q_by_distance: edges must be >= 2 increasing numbers >= 0, got {edges}")
    at, greedy = _greedy_subgoals(agent, index, batch, "q_by_distance")
    level = agent.levels[index]
    axis = torch.linspace(-radius, radius, points, dtype=torch.float64)
    offsets = torch.cartesian_prod(*[axis] * len(dims)).reshape(-1, len(dims))  # [m, dims]
    n, m = at.shape[0], offsets.shape[0]
    cand = torch.as_tensor(greedy).unsqueeze(1).repeat(1, m, 1)  # [n, m, subgoal dim]
    cand[..., dims] = torch.as_tensor(at[:, dims]).unsqueeze(1) + offsets
    cand = torch.minimum(torch.maximum(cand.float(), level.action_low), level.action_high)
    inputs = [x.unsqueeze(1).expand(n, m, *x.shape[1:]) for x in _inputs(batch, False)]
    q = level.critic.module(*inputs, cand).reshape(n, m)
    length = offsets.norm(dim=-1).float()
    q_median, q_mean = [], []
    for lo, hi in zip(edges, edges[1:]):
        sel = q[:, (length >= lo) & (length < hi)]
        q_median.append(float(sel.median()) if sel.numel() else float("nan"))
        q_mean.append(float(sel.mean()) if sel.numel() else float("nan"))
    actor = np.linalg.norm(greedy[:, dims] - at[:, dims], axis=-1)
    return {"edges": edges, "q_median": q_median, "q_mean": q_mean, "best_distance": float(length[q.argmax(1)].median()),
            "actor_distance": float(np.median(actor))}


@torch.no_grad()
def curiosity_bonus(curiosity, batch: TensorDictBase, *, floor_tol: float = 0.01) -> dict[str, float]:
    """CHAC's curiosity bonus on a level's rows, without touching its running min / max.

    ``curiosity`` is a :class:`~hacx_torchrl.curiosity.CuriosityReward`. Returns ``bonus_mean``;
    ``at_floor``: share of rows within ``floor_tol`` of -1 (a bonus that is -1 on every row is a
    constant, and ``eta * r + (1 - eta) * bonus`` then only rescales and shifts the level's
    rewards: its subgoal-test penalty ``-H`` becomes ``-eta H - (1 - eta)``); ``above_zero``: share
    above 0 (possible once the min / max are frozen); ``err_median`` and the ``err_min`` /
    ``err_max`` the bonus is normalised by.
    """
    lo, hi = float(curiosity.err_min), float(curiosity.err_max)
    if not lo < hi:
        raise ValueError(f"curiosity_bonus: the reward has seen no spread of errors yet (min {lo}, max {hi})")
    err = curiosity._error(batch)
    bonus = curiosity.normalise(err, track=False)
    return {"bonus_mean": float(bonus.mean()), "at_floor": float((bonus <= -1.0 + floor_tol).float().mean()),
            "above_zero": float((bonus > 0).float().mean()), "err_median": float(err.median()),
            "err_min": lo, "err_max": hi}


def _pick(level, explore: bool, explore_name: str, name: str):
    if not explore:
        return getattr(level, name)
    module = getattr(level, explore_name)
    if module is None:
        raise ValueError(f"diagnostics: level {level.index} has no exploration head (explore=True)")
    return module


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


def explore_rows(rows: TensorDictBase, is_new: Callable[[torch.Tensor], torch.Tensor], layout: layouts.Layout, *,
                 stored_key=("next", "exploration_reward"), bin: float = 20.0, cell: float = 0.5,
                 ) -> list[dict[str, float]]:
    """Where pi_e's rows end along a maze's corridor, and how many of them pay pi_e's reward.

    ``rows``: pi_e's replay rows (``Trainer.explore_buffer``'s storage; a point-mass state
    ``(x, y, ...)``). Each row's next state is placed at the path distance of its nearest
    corridor cell (:func:`~hacx_envs.layouts.corridor_cells`) and binned every ``bin`` m.
    Returns one dict per non-empty bin: ``start`` (m), ``rows``, ``current_new`` (share whose
    next state ``is_new`` judges new now: the reward of ``explore_reward="current"``) and
    ``stored_new`` (share whose ``stored_key`` reward is 0: ``"stored"``'s, judged when the row
    was stored; NaN without the key). Hindsight-action rows only (a penalty row's reward is -H
    under either rule).
    """
    if not bin > 0:
        raise ValueError(f"explore_rows: bin must be > 0, got {bin}")
    rows = rows[rows.get("transition_type") == int(TransitionType.HINDSIGHT_ACTION)]
    nxt = rows.get(("next", "observation"))[:, :2]
    cur = is_new(nxt).reshape(-1).cpu().numpy().astype(bool)
    stored = (rows.get(stored_key).reshape(-1).cpu().numpy() == 0) if stored_key in rows.keys(True, True) else None
    centres, along = layouts.corridor_cells(layout, cell=cell)
    d = _path_along(centres, along, nxt.cpu().numpy().astype(np.float64))
    bins, out = np.floor(d / bin).astype(int), []
    for k in np.unique(bins):
        m = bins == k
        out.append({"start": float(k * bin), "rows": int(m.sum()), "current_new": float(cur[m].mean()),
                    "stored_new": float("nan") if stored is None else float(stored[m].mean())})
    return out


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
