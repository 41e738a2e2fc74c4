"""HAC's per-level objective: DDPG without target networks, TD(0), clipped targets."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import DDPGLoss, ValueEstimators
from torchrl.objectives.utils import distance_loss
from torchrl.objectives.value import TD0Estimator

from hacx_torchrl.policy_search import best_of, search_action, search_points

__all__ = ["HACLoss"]


class _ClippedTD0Estimator(TD0Estimator):
    """TD(0) whose target ``r + gamma * (1 - no_bootstrap) * Q(s', pi(s'))`` is clipped."""

    def __init__(self, *, low: float, high: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.low, self.high = float(low), float(high)
        self.next_value_fn = None  # optional fn(tensordict) -> Q(s', a') [B, 1] in place of the actor's a'

    def value_estimate(self, tensordict, target_params=None, next_value=None, **kwargs):
        if next_value is None and self.next_value_fn is not None:
            next_value = self.next_value_fn(tensordict)
        target = super().value_estimate(tensordict, target_params=target_params, next_value=next_value, **kwargs)
        return target.clamp(self.low, self.high)


@torch.no_grad()
def best_candidate(actor, critic, inputs: list[torch.Tensor], n: int, *,
                   generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """``(Q, action)`` of ``critic``'s best of ``n`` actions drawn uniformly in ``actor``'s box
    (``GoalActor.box``) per row of ``inputs`` (the actor's input tensors): ``[rows]``, ``[rows, dim]``.
    One ``torch.rand`` call (``generator``, or torch's global one)."""
    low, high = actor.box(inputs[0])
    u = torch.rand((n, *low.shape), generator=generator, device=low.device)
    return best_of(critic, inputs, low + u * (high - low))


class HACLoss(DDPGLoss):
    """The loss of one HAC level: torchrl's :class:`~torchrl.objectives.DDPGLoss` as HAC uses it.

    - no target networks (``delay_actor=False, delay_value=False``): the TD target
      uses the current, detached critic and actor (HAC's reference code);
    - TD(0) with ``gamma`` (HAC: 0.98);
    - the target is clipped to ``[-q_bound, 0]`` (HAC; pass ``clip_target=False`` for CHAC,
      whose code does not clip);
    - bootstrapping is cut by a dedicated ``("next", "no_bootstrap")`` flag set on
      goal-reached and subgoal-test-penalty transitions. It is kept apart from the
      episode's ``done``/``terminated`` flags: running out of time is never terminal.
    - a critic with several heads (:class:`~hacx_torchrl.level.BoundedCritic` ``heads=``, valued
      by their minimum) has each head regressed on that minimum's target, the heads' losses
      summed (TD3's clipped double-Q, without its target networks).

    Args:
        actor_network: a level's actor (reads observation[, goal], writes ``"action"``).
        value_network: a level's critic (writes ``"state_action_value"``).

    Keyword Args:
        q_bound: the critic bound H; targets are clipped to ``[-q_bound, 0]``.
        gamma: discount (HAC: 0.98).
        clip_target: clip the TD target (HAC: True, CHAC: False).
        loss_function: ``"l2"`` (HAC: MSE), ``"l1"`` or ``"smooth_l1"``.
        action_l2: weight of HER's action penalty added to the actor's loss,
            ``action_l2 * mean(((a - centre) / half_range) ** 2)`` over the batch and the action's
            dimensions (HAC: 0, none; HER's code: 1.0). It pulls a tanh actor towards the centre
            where the critic's action gradient is weaker than the penalty's; both pass through the
            tanh's derivative, so a critic that pushes harder keeps the actor saturated
            (docs/results.md, "Why the ant stalls").
        action_bounds: ``(low, high)`` of the action, for the centre and half range of the
            penalty (default: centre 0, half range 1).
        preact_l2: weight of a penalty on the actor's tanh argument ``z``
            (``GoalActor.preactivation``), ``preact_l2 * mean(z ** 2)`` added to the actor's loss
            (HAC: 0, none). Its gradient ``2 z`` does not pass through the tanh's derivative, so
            it wins against any critic once the actor is deep enough in the tail (this project's;
            docs/algorithm.md).
        target_margin: a fraction ``m`` in ``[0, 1)``: clipped targets lie in
            ``[-(1 - m) * q_bound, 0]`` (HAC: 0). A sigmoid critic regressed to exactly
            ``-q_bound`` drives its logit without bound; with a margin it stops at
            ``ln((1 - m) / m)`` (4.6 for 0.01). Ignored with ``clip_target=False``.
        actor_search: a number ``n`` of candidate actions (HAC: 0, none). Per row, ``n`` actions
            drawn uniformly in the actor's box are rated by the critic; where the best of them
            beats the actor's own action, that row's actor loss is
            ``search_weight * |(a - a_best) / half_range| ** 2`` (summed over dimensions) in place
            of DDPG's ``-Q``. DDPG's gradient climbs the critic from where the actor is and stays
            on a local maximum; this moves the actor to the critic's best region when that lies
            elsewhere (:meth:`search_objective`; this project's, docs/algorithm.md).
        search_weight: the weight of that pull (default 1.0).
        policy_search: a number ``n`` of fixed candidates (HAC: 0, none): the TD target bootstraps
            from the critic's best of the actor's action and ``n`` points in its box at the next
            state (:func:`~hacx_torchrl.policy_search.search_action`), the action of a level that
            acts by that search (``HierarchyConfig.policy_search``; this project's).
        imitation: weight ``w`` of a behaviour-cloning term (HAC: 0, none): :meth:`loss_imitation`
            of demonstration rows (observation, goal, action; their own batch, so not part of the
            loss's tensordict) is ``w * mean(|actor(s, g) - a|^2)``, added to the actor's loss by
            the learner (``TrainerConfig.route_imitation``: the goal returns' subgoals).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from hacx_torchrl import Level, HACLoss
        >>> lvl = Level(0, obs_dim=3, goal_dim=2, action_low=[-1], action_high=[1], horizon=5)
        >>> loss = HACLoss(lvl.actor, lvl.critic, q_bound=5)
        >>> n = 4
        >>> batch = TensorDict({
        ...     "observation": torch.randn(n, 3), "goal": torch.randn(n, 2), "action": torch.rand(n, 1),
        ...     "next": {"observation": torch.randn(n, 3), "goal": torch.randn(n, 2),
        ...              "reward": -torch.ones(n, 1), "no_bootstrap": torch.zeros(n, 1, dtype=torch.bool)},
        ... }, [n])
        >>> out = loss(batch)
        >>> sorted(k for k in out.keys() if k.startswith("loss"))
        ['loss_actor', 'loss_value']
    """

    @dataclass
    class _AcceptedKeys(DDPGLoss._AcceptedKeys):
        """Keys read by the loss; by default ``done`` and ``terminated`` both point at ``"no_bootstrap"``.

        Attributes:
            done (NestedKey): the flag that cuts bootstrapping. Defaults to ``"no_bootstrap"``.
            terminated (NestedKey): same as ``done``. Defaults to ``"no_bootstrap"``.
        """

        done: NestedKey = "no_bootstrap"
        terminated: NestedKey = "no_bootstrap"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        actor_network: TensorDictModule,
        value_network: TensorDictModule,
        *,
        q_bound: float,
        gamma: float = 0.98,
        clip_target: bool = True,
        loss_function: str = "l2",
        action_l2: float = 0.0,
        action_bounds: tuple | None = None,
        preact_l2: float = 0.0,
        target_margin: float = 0.0,
        actor_search: int = 0,
        search_weight: float = 1.0,
        policy_search: int = 0,
        imitation: float = 0.0,
    ) -> None:
        if q_bound <= 0:
            raise ValueError(f"HACLoss: q_bound must be > 0, got {q_bound}")
        if not action_l2 >= 0:
            raise ValueError(f"HACLoss: action_l2 must be >= 0, got {action_l2}")
        if not preact_l2 >= 0:
            raise ValueError(f"HACLoss: preact_l2 must be >= 0, got {preact_l2}")
        if not 0 <= target_margin < 1:
            raise ValueError(f"HACLoss: target_margin must be in [0, 1), got {target_margin}")
        if isinstance(actor_search, bool) or not isinstance(actor_search, int) or actor_search < 0:
            raise ValueError(f"HACLoss: actor_search must be an int >= 0, got {actor_search!r}")
        if isinstance(policy_search, bool) or not isinstance(policy_search, int) or policy_search < 0:
            raise ValueError(f"HACLoss: policy_search must be an int >= 0, got {policy_search!r}")
        if not imitation >= 0:
            raise ValueError(f"HACLoss: imitation must be >= 0, got {imitation}")
        if not search_weight >= 0:
            raise ValueError(f"HACLoss: search_weight must be >= 0, got {search_weight}")
        if not 0 <= gamma <= 1:
            raise ValueError(f"HACLoss: gamma must be in [0, 1], got {gamma}")
        self.q_bound, self.clip_target = float(q_bound), bool(clip_target)
        self.target_margin = float(target_margin)
        self.heads = int(getattr(value_network.module, "heads", 1))
        super().__init__(
            actor_network,
            value_network,
            loss_function=loss_function,
            delay_actor=False,
            delay_value=False,
        )
        self.action_l2, self.preact_l2 = float(action_l2), float(preact_l2)
        self.actor_search, self.search_weight = actor_search, float(search_weight)
        self.imitation = float(imitation)
        low, high = (-1.0, 1.0) if action_bounds is None else action_bounds
        low, high = torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)
        self.register_buffer("action_centre", (high + low) / 2)
        self.register_buffer("action_half_range", (high - low) / 2)
        self.policy_search = policy_search
        points = search_points(policy_search, actor_network.module.action_dim) if policy_search else None
        self.register_buffer("search_points", None if points is None else torch.as_tensor(points, dtype=torch.float32))
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)

    def action_penalty(self, action: torch.Tensor) -> torch.Tensor:
        """HER's action penalty of a batch of actions: ``mean(((a - centre) / half_range) ** 2)``."""
        return ((action - self.action_centre) / self.action_half_range).pow(2).mean()

    def loss_value(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """DDPG's critic loss; a critic with several heads (``BoundedCritic(heads=)``) regresses each
        head on the same target (their minimum's target) and sums the heads' losses (TD3's)."""
        if self.heads == 1:
            return super().loss_value(tensordict)
        weights = self._maybe_get_priority_weight(tensordict)
        td = tensordict.select(*self.value_network.in_keys, strict=False).detach()
        with self.value_network_params.to_module(self.value_network, preserve_module_state=False):
            heads = self.value_network.module.head_values(*(td.get(k) for k in self.value_network.in_keys))
        target = self.value_estimator.value_estimate(tensordict, target_params=self._cached_target_params).squeeze(-1)
        loss = distance_loss(heads, target.unsqueeze(-1).expand_as(heads), loss_function=self.loss_function).sum(-1)
        pred, target = heads.detach().amin(-1), target.detach()
        td_error = (pred - target).pow(2)
        tensordict.set(self.tensor_keys.priority, td_error, inplace=True)
        loss = self._reduce_loss(loss, tensordict=tensordict, weights=weights)
        return loss, {"pred_value": pred, "target_value": target, "td_error": td_error}

    @staticmethod
    def imitation_penalty(action: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """The behaviour-cloning penalty of a batch: ``mean(|action - target|^2)`` (summed over dimensions)."""
        return (action - target).pow(2).sum(-1).mean()

    def loss_imitation(self, rows: TensorDictBase) -> torch.Tensor:
        """``imitation * imitation_penalty(actor(rows), rows[action])`` for demonstration rows keyed
        like the loss's batch (the actor's ``in_keys``, its ``out_keys[0]`` the demonstrated
        action), with gradients into the actor only."""
        key = self.actor_network.out_keys[0]
        td = rows.select(*self.actor_in_keys, key, strict=False).detach()
        target = td.get(key)
        with self.actor_network_params.to_module(self.actor_network):
            action = self.actor_network(td.exclude(key)).get(key)
        return self.imitation * self.imitation_penalty(action, target)

    @staticmethod
    def preact_penalty(z: torch.Tensor) -> torch.Tensor:
        """The tanh-argument penalty of a batch of pre-activations: ``mean(z ** 2)``."""
        return z.pow(2).mean()

    def search_objective(self, actor, critic, inputs: list[torch.Tensor], action: torch.Tensor) -> torch.Tensor:
        """The actor's loss with ``actor_search`` candidates, ``action`` being ``actor``'s own
        (with gradients) at ``inputs`` (its input tensors): per row, DDPG's ``-Q(s, g, a)``,
        or, where the critic's best of ``actor_search`` uniform candidates in the actor's box
        beats ``a``, ``search_weight * |(a - a_best) / half_range| ** 2``; averaged over rows.
        ``actor`` and ``critic`` are the plain modules (``GoalActor``, ``BoundedCritic``); only
        ``action`` carries gradients into it. Draws the candidates with one ``torch.rand``.
        """
        q_best, best = best_candidate(actor, critic, inputs, self.actor_search)
        q = critic(*inputs, action).squeeze(-1)
        pull = self.search_weight * ((action - best) / actor.half_range).pow(2).sum(-1)
        return torch.where(q_best > q.detach(), pull, -q).mean()

    def loss_actor(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        td = tensordict.select(*self.actor_in_keys, strict=False).detach()
        inputs = [td.get(k) for k in self.actor_network.in_keys]
        if self.actor_search:
            with self.actor_network_params.to_module(self.actor_network), \
                    self._cached_detached_value_params.to_module(self.value_network):
                actor = self.actor_network.module
                loss, metadata = self.search_objective(actor, self.value_network.module, inputs, actor(*inputs)), {}
        else:
            loss, metadata = super().loss_actor(tensordict)
        if self.action_l2 or self.preact_l2:  # the actor's output again, with gradients (DDPGLoss keeps neither)
            with self.actor_network_params.to_module(self.actor_network):
                if self.action_l2:
                    action = self.actor_network(td).get(self.actor_network.out_keys[0])
                    loss = loss + self.action_l2 * self.action_penalty(action)
                if self.preact_l2:
                    z = self.actor_network.module.preactivation(*inputs)
                    loss = loss + self.preact_l2 * self.preact_penalty(z)
        return loss, metadata

    @torch.no_grad()
    def _search_next_value(self, tensordict: TensorDictBase) -> torch.Tensor:
        nxt = tensordict.get("next")
        inputs = [nxt.get(k) for k in self.actor_network.in_keys]
        with self.actor_network_params.to_module(self.actor_network), \
                self._cached_detached_value_params.to_module(self.value_network):
            q, _ = search_action(self.actor_network.module, self.value_network.module, inputs, self.search_points)
        return q.unsqueeze(-1)

    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams) -> HACLoss:
        if value_type not in (None, ValueEstimators.TD0):
            raise ValueError(f"HACLoss: only ValueEstimators.TD0 is supported, got {value_type}")
        gamma = hyperparams.pop("gamma", 0.98)
        low, high = self.target_bounds
        self._value_estimator = _ClippedTD0Estimator(
            low=low, high=high, gamma=gamma, value_network=self.actor_critic, **hyperparams
        )
        if self.policy_search:  # the next action is the search's, not the actor's
            self._value_estimator.next_value_fn = self._search_next_value
        self._value_estimator.set_keys(
            value=self.tensor_keys.state_action_value,
            reward=self.tensor_keys.reward,
            done=self.tensor_keys.done,
            terminated=self.tensor_keys.terminated,
        )
        return self

    @property
    def target_bounds(self) -> tuple[float, float]:
        """``(low, high)`` of the TD target: ``(-(1 - target_margin) * q_bound, 0)``, or unbounded without clipping."""
        if not self.clip_target:
            return -float("inf"), float("inf")
        return -(1.0 - self.target_margin) * self.q_bound, 0.0

    @property
    def gamma(self) -> float:
        return float(self._value_estimator.gamma)

    @torch.no_grad()
    def target(self, tensordict) -> torch.Tensor:
        """The (clipped) TD target the critic regresses to, for inspection and tests."""
        return self._value_estimator.value_estimate(tensordict.clone(False)).squeeze(-1)
