"""Probes of a level's stored rows: a sample of its replay buffer, and its actor and critic evaluated on it.

Each takes a batch of a level's transitions (e.g. ``Trainer.replay[i].sample(n)``, or pi_e's rows) and
returns plain numbers: how many hindsight goals were already met where their transition starts, where
the critic sits on its sigmoid and what it bootstraps from, whether the actor is pinned at its bounds or
misses its critic's best, how far the subgoals lie, CHAC's curiosity bonus, and where pi_e's rows end.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase

from hacx_envs import layouts
from hacx_torchrl.analysis._common import _check_index, _greedy_subgoals, _inputs, _path_along, _pick, level_goal_space
from hacx_torchrl.hierarchy import Hierarchy
from hacx_torchrl.transition import TransitionType

__all__ = ["hindsight_goal_stats", "actor_saturation", "critic_saturation", "bootstrap_rows", "subgoal_distance",
           "candidate_search", "q_action_spread", "q_by_distance", "curiosity_bonus", "explore_rows"]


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
