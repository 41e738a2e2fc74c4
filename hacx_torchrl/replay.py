"""One replay buffer per level, sized as in HAC's reference code."""

from __future__ import annotations

import math

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import RandomSampler

from hacx_torchrl import defaults as D
from hacx_torchrl.hierarchy import Hierarchy

__all__ = ["buffer_state_dict", "hac_buffer_size", "load_buffer_state_dict", "make_replay_buffer", "make_replay_buffers"]


def hac_buffer_size(
    level: int,
    horizons: list[int],
    *,
    num_replay_goals: int = D.NUM_REPLAY_GOALS,
    episodes_to_store: int = D.EPISODES_TO_STORE,
    ceiling: int = D.HAC_BUFFER_CEILING,
) -> int:
    """HAC's buffer capacity for ``level``.

    ``(1 + num_replay_goals) * H_i`` transitions per attempt (``+ H_i // 3``
    subgoal-test penalties above level 0), times the attempts one top-level goal
    can cause at this level (product of the horizons above), times
    ``episodes_to_store``, capped at ``ceiling``. 3 levels, H = 10:
    1,500,000 / 165,000 / 16,500.
    """
    h = horizons[level]
    per_attempt = (1 + num_replay_goals) * h + (h // 3 if level > 0 else 0)
    above = math.prod(horizons[level + 1 :])
    return int(min(per_attempt * above * episodes_to_store, ceiling))


def make_replay_buffers(
    hierarchy: Hierarchy,
    *,
    sizes: list[int] | None = None,
    episodes_to_store: int = D.EPISODES_TO_STORE,
    max_size: int = D.MAX_BUFFER_SIZE,
    batch_size: int | None = None,
    device: torch.device | str = "cpu",
) -> list[TensorDictReplayBuffer]:
    """A :class:`~torchrl.data.TensorDictReplayBuffer` with :class:`~torchrl.data.LazyTensorStorage` per level.

    Sampling is uniform with replacement (HAC). ``max_size`` caps every level
    (the lazy storage allocates its whole capacity at the first write). Leave
    ``batch_size`` unset to pass HAC's ``min(len(buffer), 1024)`` to ``sample``. ``device``:
    where the storage lives and samples are drawn (the learner's device).

    Examples:
        >>> import hacx_envs
        >>> from hacx_torchrl import Hierarchy, preset
        >>> from hacx_torchrl.replay import make_replay_buffers
        >>> spec = hacx_envs.load("point", "reacher").task.hierarchy_spec
        >>> rbs = make_replay_buffers(Hierarchy(preset("hac", levels=3), spec))
        >>> [rb.storage.max_size for rb in rbs]
        [1500000, 165000, 16500]
    """
    horizons = [lvl.horizon for lvl in hierarchy.levels]
    if sizes is None:
        ng = hierarchy.config.num_replay_goals
        sizes = [
            min(hac_buffer_size(i, horizons, num_replay_goals=ng, episodes_to_store=episodes_to_store), max_size)
            for i in range(len(horizons))
        ]
    if len(sizes) != len(horizons) or any(s < 1 for s in sizes):
        raise ValueError(f"make_replay_buffers: sizes must be {len(horizons)} positive ints, got {sizes}")
    return [make_replay_buffer(s, batch_size=batch_size, device=device) for s in sizes]


def make_replay_buffer(
    size: int, *, batch_size: int | None = None, device: torch.device | str = "cpu"
) -> TensorDictReplayBuffer:
    """One level's buffer: lazy storage of ``size`` rows on ``device``, uniform sampling with replacement."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(int(size), device=torch.device(device)),
        sampler=RandomSampler(),
        batch_size=batch_size,
    )


def buffer_state_dict(rb: TensorDictReplayBuffer) -> dict:
    """The buffer's own state: its filled rows (a TensorDict, not the whole lazy capacity) and its writer.

    Unlike torchrl's ``dumps`` (which pickles the prefetch queue) this holds only
    tensors and ints, so it can be stored as plain arrays and read back without
    unpickling. The sampler (uniform, with replacement) has no state of its own: it
    draws from torch's global RNG.
    """
    n = len(rb)
    data = rb.storage[:n] if n else None
    return {"data": data, "len": n, "writer": dict(rb._writer.state_dict())}


def load_buffer_state_dict(rb: TensorDictReplayBuffer, state: dict) -> None:
    """Restore what :func:`buffer_state_dict` returned (rows, length, writer cursor)."""
    n, data = int(state["len"]), state["data"]
    if n > rb.storage.max_size:
        raise ValueError(f"load_buffer_state_dict: {n} saved rows exceed the buffer's capacity {rb.storage.max_size}")
    if n:
        if data is None or data.batch_size[0] != n:
            raise ValueError(f"load_buffer_state_dict: expected {n} saved rows, got {None if data is None else data.batch_size}")
        rb.storage.set(torch.arange(n), data)
    rb._writer.load_state_dict(state["writer"])  # torchrl exposes the writer only as ``_writer``
