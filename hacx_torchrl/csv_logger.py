"""Wandb-free logging: one tidy CSV per run (a row per logged step), written with pandas."""

from __future__ import annotations

import json
import os
from typing import Any

import pandas as pd

__all__ = ["CSVLogger"]


class CSVLogger:
    """Appends rows to ``<run_dir>/log.csv``; saves the config as ``<run_dir>/config.json``.

    Rows may carry different columns (training rows, evaluation rows); the file's
    header is the union, rewritten when a new column appears. ``truncate(rows)``
    drops rows logged after a checkpoint (which records ``logger.rows``) so that a
    resumed run has no duplicates and no gap.

    Examples:
        >>> import tempfile
        >>> d = tempfile.mkdtemp()
        >>> log = CSVLogger(d, config={"method": "hacx"})
        >>> log.log({"episode": 0, "success": 0.0})
        >>> log.log({"episode": 1, "loss_value/level_0": 0.5})
        >>> list(log.read().columns)
        ['episode', 'success', 'loss_value/level_0']
    """

    def __init__(self, run_dir: str, config: dict[str, Any] | None = None) -> None:
        os.makedirs(run_dir, exist_ok=True)
        self.run_dir = run_dir
        self.path = os.path.join(run_dir, "log.csv")
        exists = os.path.exists(self.path)
        self._columns: list[str] = list(pd.read_csv(self.path, nrows=0).columns) if exists else []
        self.rows = len(self.read()) if exists else 0
        if config is not None:
            with open(os.path.join(run_dir, "config.json"), "w") as f:
                json.dump(config, f, indent=2, sort_keys=True, default=str)

    def log(self, row: dict[str, Any]) -> None:
        row = {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
        new = [k for k in row if k not in self._columns]
        if new:
            self._columns += new
            if os.path.exists(self.path):
                # widen the existing file once; rare (new metrics appear early in a run)
                self.read().reindex(columns=self._columns).to_csv(self.path, index=False)
        frame = pd.DataFrame([row]).reindex(columns=self._columns)
        write_header = not os.path.exists(self.path)
        frame.to_csv(self.path, mode="a", header=write_header, index=False)
        self.rows += 1

    def read(self) -> pd.DataFrame:
        return pd.read_csv(self.path) if os.path.exists(self.path) else pd.DataFrame(columns=self._columns)

    def truncate(self, rows: int) -> None:
        """Keep only the first ``rows`` rows (used when resuming from a checkpoint)."""
        if os.path.exists(self.path):
            self.read().iloc[:rows].to_csv(self.path, index=False)
            self.rows = min(self.rows, rows)
