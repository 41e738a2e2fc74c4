"""Wandb-free logging: one tidy CSV per run (a row per logged step), written with pandas."""

from __future__ import annotations

import json
import os
from typing import Any

import pandas as pd

__all__ = ["CSVLogger", "atomic_write"]


def atomic_write(path: str, write, mode: str = "w") -> None:
    """Write ``path`` through ``write(file)`` into a temporary file, flushed, then renamed over it.

    A reader (or a run killed mid-write) sees the old file or the new one, never half of one.
    The temporary file is made new: a stale one (a killed write's, or a link planted there) is
    removed first, and the open neither follows a link nor reuses a file that appeared since.
    """
    tmp = f"{path}.tmp"
    try:
        os.unlink(tmp)  # unlink removes a link itself, never its target
    except FileNotFoundError:
        pass
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    with open(fd, mode) as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class CSVLogger:
    """Appends rows to ``<run_dir>/log.csv``; saves the config as ``<run_dir>/config.json``.

    Rows may carry different columns (training rows, evaluation rows); the file's
    header is the union, rewritten when a new column appears. Nothing is written
    before the first :meth:`log` (opening a finished run to read it leaves it as it
    is); the config is written with the first row. ``keep(rows)`` declares that only
    the first ``rows`` rows are valid (a checkpoint records ``logger.rows``): later
    rows are ignored by :meth:`read` and dropped at the next write, so a resumed run
    has no duplicates and no gap; :meth:`truncate` drops them now. Rewrites of the
    file are atomic.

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
        self.run_dir = run_dir
        self.path = os.path.join(run_dir, "log.csv")
        self._config = config
        old = self._read_file()
        self._file_columns: list[str] = list(old.columns)
        self._columns = list(self._file_columns)
        self._file_rows = len(old)
        self.rows = self._file_rows

    def keep(self, rows: int) -> None:
        """Treat only the first ``rows`` rows as the log (nothing is written now)."""
        if rows > self._file_rows:
            raise ValueError(f"CSVLogger.keep: {self.path} has {self._file_rows} rows, fewer than {rows}")
        self.rows = rows
        self._columns = list(self._file_columns) if rows else []

    def log(self, row: dict[str, Any]) -> None:
        row = {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
        self.write_config()
        new = [k for k in row if k not in self._columns]
        if new:
            self._columns += new
        if new or self._file_rows != self.rows:
            # widen the header (rare: new metrics appear early in a run) or drop stale rows
            self._rewrite(self.read().reindex(columns=self._columns))
        frame = pd.DataFrame([row]).reindex(columns=self._columns)
        write_header = not os.path.exists(self.path)
        # O_NOFOLLOW: a log.csv that is a link is not written through
        with open(os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644),
                  "a") as f:
            frame.to_csv(f, header=write_header, index=False)
        self.rows += 1
        self._file_rows = self.rows
        self._file_columns = list(self._columns)

    def write_config(self) -> None:
        """Write ``config.json`` now if it is not written yet (a run writes it first: its folder is then recognisable)."""
        os.makedirs(self.run_dir, exist_ok=True)
        if self._config is not None:
            atomic_write(os.path.join(self.run_dir, "config.json"),
                         lambda f: json.dump(self._config, f, indent=2, sort_keys=True, default=str))
            self._config = None

    def read(self) -> pd.DataFrame:
        if self.rows == 0:
            return pd.DataFrame(columns=self._columns)
        return self._read_file().iloc[: self.rows]

    def _read_file(self) -> pd.DataFrame:
        try:
            return pd.read_csv(self.path)
        except (FileNotFoundError, pd.errors.EmptyDataError):  # none yet, or killed as it was created
            return pd.DataFrame()
        except (pd.errors.ParserError, UnicodeDecodeError):
            # not a log this logger wrote: no valid rows (a run without a checkpoint replaces it; a resume
            # from a checkpoint is refused, its log holding fewer rows than the checkpoint counts)
            return pd.DataFrame()

    def truncate(self, rows: int) -> None:
        """Keep only the first ``rows`` rows, on disk now (used when resuming from a checkpoint)."""
        self.keep(min(rows, self._file_rows))
        if os.path.exists(self.path) and self._file_rows != self.rows:
            self._rewrite(self.read().reindex(columns=self._columns))

    def flush(self) -> None:
        """Force the file to disk (before a checkpoint records ``rows``)."""
        if os.path.exists(self.path):
            with open(self.path, "rb+") as f:
                os.fsync(f.fileno())

    def _rewrite(self, frame: pd.DataFrame) -> None:
        self._file_columns = list(frame.columns)
        if frame.empty and not self._columns:
            if os.path.exists(self.path):
                os.remove(self.path)
        else:
            atomic_write(self.path, lambda f: frame.to_csv(f, index=False))
        self._file_rows = self.rows
