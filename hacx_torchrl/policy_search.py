"""Critic search: a level that acts by its critic's best candidate action (this project's option).

HAC's levels act with their DDPG actor. With ``HierarchyConfig.policy_search = n`` the top
level's pi_g acts instead by the best, under its critic, of its actor's own action and ``n``
fixed candidates spread over the actor's box (QT-Opt's argmax policy, Kalashnikov et al. 2018,
with a fixed low-discrepancy set in place of CEM), and its TD target bootstraps from the same
choice at the next state (``HACLoss(policy_search=n)``). The actor is still trained by DDPG and
remains one of the candidates, so the search can only pick what the critic rates at least as
high. Why: on the slow-point spiral the top actor proposes subgoals its critic rates -4 to -5
where the critic's best candidate is rated -2 to -3, and training the actor towards that best
(``actor_search``) did not close the gap (docs/results.md, "The top actor trained towards its
critic's best candidate").

The candidates are the first ``n`` points of the Halton sequence in ``[0, 1)^dim``, mapped into
the box at each state: deterministic (no RNG to checkpoint), the same in the collector (numpy)
and in the learner (torch), and evenly spread (a 45 m box with ``n = 256`` has one candidate per
~2.8 m square).
"""

from __future__ import annotations

import numpy as np
import torch

from hacx_torchrl.level import action_box

__all__ = ["search_points", "best_of", "search_action", "SearchPolicy"]

_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53)


def search_points(n: int, dim: int) -> np.ndarray:
    """The first ``n`` points (from index 1) of the Halton sequence in ``[0, 1)^dim``, ``[n, dim]`` float64.

    Examples:
        >>> search_points(4, 2).tolist()
        [[0.5, 0.3333333333333333], [0.25, 0.6666666666666666], [0.75, 0.1111111111111111], [0.125, 0.4444444444444444]]
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"search_points: n must be an int >= 1, got {n!r}")
    if not 1 <= dim <= len(_PRIMES):
        raise ValueError(f"search_points: dim must be in [1, {len(_PRIMES)}], got {dim!r}")
    out = np.zeros((n, dim))
    for d, base in enumerate(_PRIMES[:dim]):
        for i in range(n):
            k, f = i + 1, 1.0
            while k:
                f /= base
                out[i, d] += f * (k % base)
                k //= base
    return out


@torch.no_grad()
def best_of(critic, inputs: list[torch.Tensor], candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(Q, action)`` ``[rows]``, ``[rows, dim]``: per row of ``inputs`` (the actor's input tensors),
    ``critic``'s best of ``candidates`` (``[k, rows, dim]``); ties go to the first."""
    k, rows = candidates.shape[:2]
    flat = [x.repeat(k, 1) for x in inputs]  # candidate-major: row i of candidate j at j * rows + i
    q_best, j = critic(*flat, candidates.reshape(k * rows, -1)).reshape(k, rows).max(0)
    return q_best, candidates[j, torch.arange(rows, device=candidates.device)]


@torch.no_grad()
def search_action(actor, critic, inputs: list[torch.Tensor], points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(Q, action)`` ``[rows]``, ``[rows, dim]``: per row of ``inputs`` (the actor's input tensors),
    ``critic``'s best of ``actor``'s own action and ``points`` (``[n, dim]`` in ``[0, 1)``) mapped
    into ``actor``'s box (``GoalActor.box``). Ties go to the actor's action."""
    low, high = actor.box(inputs[0])
    grid = low + points.to(low).unsqueeze(1) * (high - low)  # [n, rows, dim]
    return best_of(critic, inputs, torch.cat([actor(*inputs).unsqueeze(0), grid], 0))  # the actor's own first


class SearchPolicy:
    """The collector's numpy policy of a searching level: ``(state, goal) -> action`` as
    :func:`search_action`, from numpy snapshots of the actor and the critic
    (``GoalActor.numpy_snapshot``, ``BoundedCritic.numpy_snapshot``).

    Examples:
        >>> import numpy as np
        >>> from hacx_torchrl.level import GoalActor, BoundedCritic
        >>> actor = GoalActor(obs_dim=2, goal_dim=2, action_low=[-1, -1], action_high=[1, 1])
        >>> critic = BoundedCritic(obs_dim=2, goal_dim=2, action_dim=2, q_bound=10)
        >>> policy = SearchPolicy(actor.numpy_snapshot(), critic.numpy_snapshot(), search_points(16, 2))
        >>> a = policy(np.zeros(2), np.ones(2))
        >>> a.shape, bool((np.abs(a) <= 1).all())
        ((2,), True)
    """

    def __init__(self, actor, critic, points: np.ndarray) -> None:
        self.actor, self.critic, self.points = actor, critic, np.asarray(points, dtype=np.float64)

    def __call__(self, state: np.ndarray, goal: np.ndarray | None) -> np.ndarray:
        own = self.actor(state, goal)
        low, high = action_box(state, self.actor.low, self.actor.high, self.actor.action_range)
        candidates = np.concatenate([own[None], low + self.points * (high - low)], 0)
        rows = len(candidates)
        inputs = [np.broadcast_to(state, (rows, state.shape[-1]))]
        if goal is not None:
            inputs.append(np.broadcast_to(goal, (rows, goal.shape[-1])))
        return candidates[int(np.argmax(self.critic(*inputs, candidates)))]
