"""Count-based novelty for pi_e: the RND curriculum's "new" replaced by visit counts over the same cells.

The ablation of issue 42 (row e) asks whether the paper's RND curriculum matters, or whether
any novelty over the visited cells does as well. :class:`CountNovelty` keeps everything of
:class:`~hacx_torchrl.rnd.RNDCurriculum` that the trainer uses (keys, phases of
``phase_episodes`` episodes, the replay path, checkpoints) and replaces its judgement: a
point is new iff its cell (``cell`` m, the visitation map's) had fewer than ``threshold``
recorded visits when the current phase began. With the default ``threshold=1`` "new" is
"never visited before this phase", what RND's end-of-phase update approximates (its
``frac_new_after`` of the visited store is ~0 in the committed spiral runs).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch

from hacx_torchrl import defaults as D
from hacx_torchrl.rnd import RNDCurriculum

__all__ = ["CountNovelty"]


class CountNovelty(RNDCurriculum):
    """pi_e's sparse "new state" reward from visit counts, frozen per phase like the RND curriculum.

    Keyword Args:
        input_low, input_high (sequence of float): goal-space bounds; only the first two
            coordinates (x, y) are counted, on a grid of ``cell`` m anchored at ``input_low``
            (points outside are clipped into the edge cells).
        cell (float): cell size in goal-space units. Default: ``1.0`` (the visited-cells metric's).
        threshold (int): a cell is new while it had fewer visits than this at the phase's
            start. Default: ``1``.
        phase_episodes (int): episodes per phase. Default: ``defaults.RND_PHASE`` (20; the trainer passes the run's).
        in_keys, out_keys, seed: as :class:`~hacx_torchrl.rnd.RNDCurriculum`'s.

    Examples:
        >>> import torch
        >>> nov = CountNovelty(input_low=[0.0, 0.0], input_high=[10.0, 10.0], phase_episodes=1)
        >>> near, far = torch.tensor([[0.5, 0.5]]), torch.tensor([[8.5, 8.5]])
        >>> nov.record(near.repeat(3, 1))
        >>> nov.is_new(near), nov.end_episode(), nov.is_new(near), nov.is_new(far)
        (tensor([True]), True, tensor([False]), tensor([True]))
    """

    def __init__(self, *, input_low: Sequence[float], input_high: Sequence[float], cell: float = 1.0,
                 threshold: int = 1, phase_episodes: int = D.RND_PHASE, in_keys=None, out_keys=None,
                 seed: int | None = None) -> None:
        if not (isinstance(cell, (int, float)) and np.isfinite(cell) and cell > 0):
            raise ValueError(f"CountNovelty: cell must be a finite number > 0, got {cell!r}")
        if isinstance(threshold, bool) or not isinstance(threshold, int) or threshold < 1:
            raise ValueError(f"CountNovelty: threshold must be an int >= 1, got {threshold!r}")
        # the parent's networks are built but never used: one small MLP pair, for its keys and phases
        super().__init__(input_low=input_low, input_high=input_high, phase_episodes=phase_episodes,
                         in_keys=in_keys, out_keys=out_keys, seed=seed, code_dim=1, hidden=(1,),
                         fourier_features=1, visited_capacity=1)
        self.cell, self.threshold = float(cell), threshold
        span = (self.input_high - self.input_low)[:2].numpy()
        shape = tuple(int(n) for n in np.maximum(np.ceil(span / self.cell), 1))
        self.counts = np.zeros(shape, dtype=np.int64)  # every visit recorded
        self.frozen = np.zeros(shape, dtype=np.int64)  # the counts when this phase began

    def _cells(self, x: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        idx = np.floor((x[..., :2].cpu().numpy() - self.input_low[:2].numpy()) / self.cell).astype(np.int64)
        idx = np.clip(idx, 0, np.array(self.counts.shape) - 1)
        return idx[..., 0], idx[..., 1]

    @torch.no_grad()
    def novelty(self, x: torch.Tensor) -> torch.Tensor:
        """``1 / (1 + visits)`` of each point's cell at the phase's start, shape ``x.shape[:-1]``."""
        x = self._check_points(x)
        return torch.from_numpy(1.0 / (1.0 + self.frozen[self._cells(x)])).float()

    def is_new(self, x: torch.Tensor) -> torch.Tensor:
        x = self._check_points(x)
        return torch.from_numpy(self.frozen[self._cells(x)] < self.threshold)

    @torch.no_grad()
    def record(self, x: torch.Tensor) -> None:
        """Counts visited goal-space points in their cells (the judgement waits for the phase's end)."""
        x = self._check_points(x).reshape(-1, self.input_dim)
        if not torch.isfinite(x).all():
            raise ValueError("CountNovelty: record() got non-finite goal-space points")
        np.add.at(self.counts, self._cells(x), 1)
        self.num_seen += x.shape[0]
        self.num_visited = int((self.counts > 0).sum())  # cells: the parent's "store is empty" check

    def update(self) -> dict[str, float]:
        """Freezes the counts for the next phase (what RND's large predictor update does)."""
        if self.num_visited == 0:
            raise RuntimeError("CountNovelty.update: nothing was recorded; call record() first")
        visited = self.counts > 0
        new_before = float((self.frozen[visited] < self.threshold).mean())
        self.frozen = self.counts.copy()
        self.phase += 1
        self.last_metrics = {
            "loss_before": float("nan"), "loss_after": float("nan"), "frac_new_before": new_before,
            "frac_new_after": float((self.frozen[visited] < self.threshold).mean()),
            "num_visited": float(self.num_visited), "phase": float(self.phase), "time_s": 0.0,
        }
        return dict(self.last_metrics)

    def get_extra_state(self) -> dict[str, Any]:
        return {"counts": torch.from_numpy(self.counts.copy()), "frozen": torch.from_numpy(self.frozen.copy()),
                "num_seen": self.num_seen, "episodes": self.episodes, "phase": self.phase}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        counts, frozen = (np.asarray(state[k], dtype=np.int64) for k in ("counts", "frozen"))
        if counts.shape != self.counts.shape or frozen.shape != self.counts.shape:
            raise ValueError(f"CountNovelty: saved counts have shape {counts.shape}, expected {self.counts.shape}")
        self.counts, self.frozen = counts.copy(), frozen.copy()
        self.num_visited = int((self.counts > 0).sum())
        self.num_seen, self.episodes, self.phase = (int(state[k]) for k in ("num_seen", "episodes", "phase"))

    def __repr__(self) -> str:
        return (f"{self.__class__.__name__}(cell={self.cell}, threshold={self.threshold}, phase={self.phase}, "
                f"episodes={self.episodes}, cells_visited={self.num_visited})")
