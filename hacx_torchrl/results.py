"""Results of run folders: one trial's final numbers, and their mean +- std per method.

The numbers behind ``recipes/summarize_results.py``'s table and a sweep's ``summary.csv``:
the last evaluation's success rate and average closest distance (the paper's metric),
the best evaluation's success rate, the distinct 1 m cells visited in training (the
exploration measure), steps and wall time.
"""

from __future__ import annotations

import glob
import json
import os
from typing import Sequence

import pandas as pd

__all__ = ["METRICS", "find_runs", "markdown", "mean_std", "run_summary", "summary_table"]

#: The per-run numbers that are averaged over seeds.
METRICS = ("eval_episode", "total_steps", "success", "closest_distance", "best_success", "visited_cells", "wall_time")


def find_runs(root: str) -> dict[str, list[str]]:
    """``<root>/<group>/<method>/seed_<k>`` folders holding a ``log.csv``, by group name."""
    groups = {}
    for group in sorted(glob.glob(os.path.join(root, "*"))):
        dirs = sorted(d for d in glob.glob(os.path.join(group, "*", "seed_*")) if os.path.exists(os.path.join(d, "log.csv")))
        if dirs:
            groups[os.path.basename(group)] = dirs
    return groups


def run_summary(run_dir: str) -> dict | None:
    """One run's final numbers (``None`` without an evaluation yet).

    Examples:
        >>> import tempfile
        >>> d = tempfile.mkdtemp()
        >>> _ = open(os.path.join(d, "config.json"), "w").write('{"method": "hac", "seed": 3}')
        >>> pd.DataFrame([
        ...     {"episode": 0, "kind": "eval", "total_steps": 0, "success": 0.0, "closest_distance": 5.0, "wall_time": 0.0},
        ...     {"episode": 0, "kind": "train", "total_steps": 9, "visited_cells": 4, "wall_time": 2.0},
        ...     {"episode": 1, "kind": "eval", "total_steps": 9, "success": 0.5, "closest_distance": 1.5, "wall_time": 2.0},
        ... ]).to_csv(os.path.join(d, "log.csv"), index=False)
        >>> s = run_summary(d)
        >>> s["method"], s["seed"], s["eval_episode"], s["success"], s["best_success"], s["visited_cells"]
        ('hac', 3, 1, 0.5, 0.5, 4)
    """
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    log = pd.read_csv(os.path.join(run_dir, "log.csv"))
    evals = log[log["kind"] == "eval"].sort_values("episode", kind="stable")
    if evals.empty:
        return None
    last = evals.iloc[-1]
    train = log[log["kind"] == "train"]
    cells = train["visited_cells"].max() if "visited_cells" in train and len(train) else float("nan")
    return {
        **{k: cfg.get(k) for k in ("walker", "task", "method", "seed")},
        "train_episodes": len(train),
        "eval_episode": int(last["episode"]),
        "total_steps": int(last["total_steps"]),
        "success": float(last["success"]),
        "closest_distance": float(last["closest_distance"]),
        "best_success": float(evals["success"].max()),
        "visited_cells": cells if pd.isna(cells) else int(cells),
        "wall_time": float(log["wall_time"].max()),
    }


def mean_std(values: pd.Series, digits: int) -> str:
    """``mean ± std`` over seeds (population std: a seed set, not a sample)."""
    return f"{values.mean():.{digits}f} ± {values.std(ddof=0):.{digits}f}"


def summary_table(groups: dict[str, Sequence[str]]) -> list[dict]:
    """One row per group and method: the seeds' final numbers as ``mean ± std`` strings."""
    rows = []
    for name, dirs in groups.items():
        runs = pd.DataFrame([s for s in map(run_summary, dirs) if s is not None])
        if runs.empty:
            continue
        for method, g in runs.groupby("method"):
            rows.append({
                "domain": name, "method": method, "seeds": len(g),
                "episodes": "/".join(str(e) for e in g["eval_episode"]),
                "steps (k)": round(g["total_steps"].mean() / 1e3, 1),
                "success": mean_std(g["success"], 2),
                "closest distance (m)": mean_std(g["closest_distance"], 2),
                "best success": f"{g['best_success'].mean():.2f}",
                "visited cells": mean_std(g["visited_cells"], 0),
                "wall time / run (min)": round(g["wall_time"].mean() / 60, 1),
            })
    return rows


def markdown(rows: Sequence[dict]) -> str:
    """Rows of :func:`summary_table` as a markdown table."""
    cols = list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    return "\n".join(lines + ["| " + " | ".join(str(r[c]) for c in cols) + " |" for r in rows])
