"""The core's extension points: what a variant (``hacx_torchrl.variants``) may change, and where.

HAC and the paper's HACx are the core (collector, trainer, loss). A deviation from the paper
attaches through these hooks instead of adding branches to the core, like Stable-Baselines3's
callbacks: subclass :class:`Extension`, override what the variant needs, and pass instances
as ``Trainer(..., extensions=[...])`` (the trainer hands them to its collector). Every hook's
default does nothing, so the core runs exactly as without the extension.

The hooks, in the order an episode meets them:

Collector (:class:`~hacx_torchrl.collector.HierarchicalCollector`, numpy, per episode):
  - :meth:`setup` once the collector knows its levels and spec;
  - :meth:`on_episode_start` after the reset and pi_e's draw (``collector.explore``);
  - :meth:`act` before a level's own action rule: return ``(action, subgoal_test)`` to
    replace it (e.g. how the top level's subgoal is chosen during a return), ``None`` to
    let the rule act;
  - :meth:`on_attempt_end` after the levels below ran for a level's subgoal;
  - :meth:`on_action` after every primitive action (hierarchies of >= 2 levels);
  - :meth:`on_episode_end` with the episode's stats row (add columns to it);
  - :meth:`on_batch` with the batch's entries before it becomes a TensorDict (add rows).

Trainer (:class:`~hacx_torchrl.trainer.Trainer`, per training episode):
  - :meth:`make_loss` when a level's loss is built (return another, e.g. a subclass with
    an extra actor term);
  - :meth:`on_store` with each stored batch;
  - :meth:`actor_draws` when a level's updates draw their batches: extra rows for its
    loss's :meth:`~hacx_torchrl.HACLoss.extra_actor_loss`;
  - :meth:`on_log` with each training row of the CSV log.

State: :meth:`state_dict` / :meth:`load_state_dict` (saved with the collector's state under
:attr:`state_key`) and :meth:`buffers` (replay buffers saved with the trainer's).
"""

from __future__ import annotations

from typing import Any

__all__ = ["Extension"]


class Extension:
    """A variant's hooks into the core; every default does nothing (see the module docstring)."""

    #: the key of :meth:`state_dict` in the collector's state (``None``: no state)
    state_key: str | None = None
    #: the extension's state lives in this process's collector: refuse ``collect="ahead"``
    needs_serial_collection: bool = False

    # ----- collector -----
    def setup(self, collector) -> None:
        pass

    def on_episode_start(self, collector, state) -> None:
        pass

    def act(self, collector, level: int, state, goal) -> tuple[Any, bool] | None:
        return None

    def on_attempt_end(self, collector, level: int) -> None:
        pass

    def on_action(self, collector, subgoal_state) -> None:
        pass

    def on_episode_end(self, collector, stats: dict) -> None:
        pass

    def on_batch(self, collector, out: dict, test: bool) -> None:
        pass

    # ----- trainer -----
    def make_loss(self, trainer, level: int, loss):
        return loss

    def on_store(self, trainer, part) -> None:
        pass

    def actor_draws(self, trainer, level: int) -> list:
        return []

    def on_log(self, trainer, row: dict, episodes) -> None:
        pass

    def buffers(self) -> dict:
        return {}

    # ----- state -----
    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        pass

    @classmethod
    def overrides(cls, instance: Extension, hook: str) -> bool:
        """Does ``instance`` replace ``hook``'s no-op (so the core calls it at all)?"""
        return getattr(type(instance), hook) is not getattr(cls, hook)
