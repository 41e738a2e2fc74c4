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

from hacx_torchrl import defaults as D

__all__ = ["HACLoss"]


class _ClippedTD0Estimator(TD0Estimator):
    """TD(0) whose target ``r + gamma * (1 - no_bootstrap) * Q(s', pi(s'))`` is clipped."""

    def __init__(self, *, low: float, high: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.low, self.high = float(low), float(high)

    def value_estimate(self, tensordict, target_params=None, next_value=None, **kwargs):
        target = super().value_estimate(tensordict, target_params=target_params, next_value=next_value, **kwargs)
        return target.clamp(self.low, self.high)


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

    Args:
        actor_network: a level's actor (reads observation[, goal], writes ``"action"``).
        value_network: a level's critic (writes ``"state_action_value"``).

    Keyword Args:
        q_bound: the critic bound H; targets are clipped to ``[-q_bound, 0]``.
        gamma: discount (HAC: 0.98).
        clip_target: clip the TD target (HAC: True, CHAC: False).
        loss_function: ``"l2"`` (HAC: MSE), ``"l1"`` or ``"smooth_l1"``.
        preact_l2: weight of a penalty on the actor's tanh argument ``z``
            (``GoalActor.preactivation``), ``preact_l2 * mean(z ** 2)`` added to the actor's loss
            (HAC: 0, none). Its gradient ``2 z`` does not pass through the tanh's derivative, so
            it wins against any critic once the actor is deep enough in the tail (this project's;
            docs/algorithm.md).
        target_margin: a fraction ``m`` in ``[0, 1)``: clipped targets lie in
            ``[-(1 - m) * q_bound, 0]`` (HAC: 0). A sigmoid critic regressed to exactly
            ``-q_bound`` drives its logit without bound; with a margin it stops at
            ``ln((1 - m) / m)`` (4.6 for 0.01). Ignored with ``clip_target=False``.

    A variant's actor term is a subclass (a variant is its own loss class, as torchrl's
    ``TD3BCLoss`` beside ``TD3Loss``): it overrides :meth:`extra_actor_loss`, which the learner
    adds to the actor's loss on rows of their own (:attr:`extra_keys`), e.g.
    :class:`~hacx_torchrl.variants.route_imitation.RouteImitationLoss`.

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
        gamma: float = D.GAMMA,
        clip_target: bool = True,
        loss_function: str = "l2",
        preact_l2: float = D.PREACT_L2,
        target_margin: float = D.TARGET_MARGIN,
    ) -> None:
        if q_bound <= 0:
            raise ValueError(f"HACLoss: q_bound must be > 0, got {q_bound}")
        if not preact_l2 >= 0:
            raise ValueError(f"HACLoss: preact_l2 must be >= 0, got {preact_l2}")
        if not 0 <= target_margin < 1:
            raise ValueError(f"HACLoss: target_margin must be in [0, 1), got {target_margin}")
        if not 0 <= gamma <= 1:
            raise ValueError(f"HACLoss: gamma must be in [0, 1], got {gamma}")
        self.q_bound, self.clip_target = float(q_bound), bool(clip_target)
        self.target_margin = float(target_margin)
        super().__init__(
            actor_network,
            value_network,
            loss_function=loss_function,
            delay_actor=False,
            delay_value=False,
        )
        self.preact_l2 = float(preact_l2)
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)

    #: keys of the rows :meth:`extra_actor_loss` reads, in its arguments' order (none: HAC's)
    extra_keys: tuple[str, ...] = ()

    def extra_actor_loss(self, actor, *rows: torch.Tensor) -> torch.Tensor:
        """A variant's term added to the actor's loss, from ``actor`` (the actor's module) and the
        :attr:`extra_keys` tensors of rows of its own; HAC has none."""
        raise NotImplementedError(f"{type(self).__name__} has no extra actor term (extra_keys is empty)")

    @staticmethod
    def preact_penalty(z: torch.Tensor) -> torch.Tensor:
        """The tanh-argument penalty of a batch of pre-activations: ``mean(z ** 2)``."""
        return z.pow(2).mean()

    def with_preact_penalty(self, loss: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """An actor loss plus ``preact_l2 * preact_penalty(z)`` (``loss`` itself without the penalty)."""
        return loss + self.preact_l2 * self.preact_penalty(z) if self.preact_l2 else loss

    # The same rules on plain tensors, for the learner's fast path (hacx_torchrl.trainer._Learner):
    # the loss's own arithmetic, without the tensordict and functional-parameter round trips.
    def td_target(self, reward: torch.Tensor, no_bootstrap: torch.Tensor, next_value: torch.Tensor) -> torch.Tensor:
        """The clipped TD(0) target ``clamp(r + gamma * (1 - no_bootstrap) * Q(s', pi(s')), *target_bounds)``."""
        return (reward + self._gamma * (~no_bootstrap) * next_value).clamp(*self.target_bounds)

    def value_loss(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """The critic's loss: ``loss_function`` between its predictions and the (detached) targets, averaged."""
        return distance_loss(pred, target.expand_as(pred), loss_function=self.loss_function).mean()

    def loss_actor(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        loss, metadata = super().loss_actor(tensordict)
        if self.preact_l2:  # the actor's tanh argument, with gradients (DDPGLoss keeps none)
            td = tensordict.select(*self.actor_in_keys, strict=False).detach()
            with self.actor_network_params.to_module(self.actor_network):
                z = self.actor_network.module.preactivation(*(td.get(k) for k in self.actor_network.in_keys))
            loss = self.with_preact_penalty(loss, z)
        return loss, metadata

    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams) -> HACLoss:
        if value_type not in (None, ValueEstimators.TD0):
            raise ValueError(f"HACLoss: only ValueEstimators.TD0 is supported, got {value_type}")
        gamma = hyperparams.pop("gamma", 0.98)
        self._gamma = float(gamma)  # as given: the estimator keeps it as a float32 tensor
        low, high = self.target_bounds
        self._value_estimator = _ClippedTD0Estimator(
            low=low, high=high, gamma=gamma, value_network=self.actor_critic, **hyperparams
        )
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
        """The discount as given (the learner's fast path computes its targets with it)."""
        return self._gamma

    @torch.no_grad()
    def target(self, tensordict) -> torch.Tensor:
        """The (clipped) TD target the critic regresses to, for inspection and tests."""
        return self._value_estimator.value_estimate(tensordict.clone(False)).squeeze(-1)
