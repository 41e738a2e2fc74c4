"""Route imitation: pi_g's top actor also imitates the subgoals its own goal returns proposed.

Replaces the top level's DDPG actor loss (the paper's) by that loss plus a behaviour-cloning
term over the goal returns' proposals (:class:`~hacx_torchrl.variants.returns.Returns`'
``"route"`` rows): ``w * mean(|pi_g(s, g) - a|^2)``, squared distance in the subgoal space's
units. Why: under the task's fixed goal the top critic rates untried subgoals far above the
route's, so DDPG's actor never follows the routes its own training episodes take; measured on
the slow-point spiral, without it no seed reaches the goal (docs/results.md, "The return
method's ablation", row d).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from hacx_torchrl import defaults as D
from hacx_torchrl.extensions import Extension
from hacx_torchrl.loss import HACLoss
from hacx_torchrl.replay import make_replay_buffer

__all__ = ["RouteImitation", "RouteImitationLoss"]


class RouteImitationLoss(HACLoss):
    """:class:`~hacx_torchrl.HACLoss` plus ``imitation * mean(|actor(s, g) - a|^2)`` over demonstration rows.

    Keyword Args:
        imitation: the weight ``w`` (> 0); every other argument as :class:`~hacx_torchrl.HACLoss`.

    The demonstration rows are a batch of their own (observation, goal, action), not part of
    the loss's tensordict: :meth:`loss_imitation` takes them as a TensorDict (the reference
    path), :meth:`extra_actor_loss` as tensors (the learner's fast path), with gradients into
    the actor only.
    """

    extra_keys = ("observation", "goal", "action")

    def __init__(self, actor_network, value_network, *, imitation: float, **kwargs) -> None:
        if not imitation > 0:
            raise ValueError(f"RouteImitationLoss: imitation must be > 0, got {imitation}")
        super().__init__(actor_network, value_network, **kwargs)
        self.imitation = float(imitation)

    @staticmethod
    def imitation_penalty(action: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """The behaviour-cloning penalty of a batch: ``mean(|action - target|^2)`` (summed over dimensions)."""
        return (action - target).pow(2).sum(-1).mean()

    def extra_actor_loss(self, actor, observation: torch.Tensor, goal: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.imitation * self.imitation_penalty(actor(observation, goal), action)

    def loss_imitation(self, rows: TensorDictBase) -> torch.Tensor:
        """The same term for demonstration rows keyed like the loss's batch (the actor's ``in_keys``,
        its ``out_keys[0]`` the demonstrated action)."""
        key = self.actor_network.out_keys[0]
        td = rows.select(*self.actor_in_keys, key, strict=False).detach()
        target = td.get(key)
        with self.actor_network_params.to_module(self.actor_network):
            action = self.actor_network(td.exclude(key)).get(key)
        return self.imitation * self.imitation_penalty(action, target)


class RouteImitation(Extension):
    """Keeps the goal returns' proposals and gives them to the top level's updates (see the module docstring).

    Args:
        weight: the term's weight ``w`` (> 0).
        rows: ``"all"`` the proposals, or ``"reached"``: only those whose attempt the levels
            below reached (``("route", "reached")``).

    Needs a :class:`~hacx_torchrl.variants.returns.Returns` with ``goal=True`` beside it (the
    rows it imitates). Its buffer (:attr:`buffer`, the top level's capacity) is checkpointed
    as ``"route"``.
    """

    def __init__(self, *, weight: float, rows: str = D.ROUTE_ROWS) -> None:
        if not (isinstance(weight, (int, float)) and weight > 0 and weight < float("inf")):
            raise ValueError(f"RouteImitation: weight must be a finite number > 0, got {weight!r}")
        if rows not in D.ROUTE_ROWS_CHOICES:
            raise ValueError(f"RouteImitation: rows must be {' or '.join(map(repr, D.ROUTE_ROWS_CHOICES))}, got {rows!r}")
        self.weight, self.rows = float(weight), rows
        self.buffer = None  # made with the trainer's losses: the top level's capacity and device

    def make_loss(self, trainer, level: int, loss: HACLoss) -> HACLoss:
        if level != trainer.agent.num_levels - 1:
            return loss
        if not any(getattr(e, "goal", False) for e in trainer.extensions):
            raise ValueError("RouteImitation: needs the goal return's route rows (Returns(goal=True)) among the "
                             "trainer's extensions")
        self.buffer = make_replay_buffer(trainer.buffers[-1].storage.max_size, device=trainer.device)
        top = trainer.agent.levels[level]
        return RouteImitationLoss(top.actor, top.critic, imitation=self.weight, q_bound=loss.q_bound,
                                  gamma=loss.gamma, clip_target=loss.clip_target, loss_function=loss.loss_function,
                                  preact_l2=loss.preact_l2, target_margin=loss.target_margin)

    def on_store(self, trainer, part) -> None:
        route = part["route"]
        if self.rows == "reached":
            route = route[route["reached"]]
        if route.shape[0]:
            self.buffer.extend(route.select("observation", "goal", "action", "episode").to(trainer.device))

    def actor_draws(self, trainer, level: int) -> list:
        if level != trainer.agent.num_levels - 1 or not len(self.buffer):
            return []
        return [trainer.draw(self.buffer)]

    def buffers(self) -> dict:
        return {"route": self.buffer}
