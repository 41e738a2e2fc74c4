"""Results of run folders: one trial's final numbers, their mean +- std per method, and the results tables.

The numbers behind ``recipes/summarize_results.py``'s table and a sweep's ``summary.csv``:
the last evaluation's success rate and average closest distance (the paper's metric),
the best evaluation's success rate, the distinct 1 m cells visited in training (the
exploration measure), steps and wall time.

The results tables of README.md and docs/results.md are generated from the committed run folders
by a spec file (``docs/results/tables.toml``, see :func:`render_table`)::

    python -m hacx_torchrl.results --tables docs/results/tables.toml --write   # or --check
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import sys
import tomllib
from typing import Sequence

import pandas as pd

__all__ = ["METRICS", "deviations", "find_runs", "markdown", "mean_std", "render_all", "run_summary", "seed_record",
           "summary_table", "sync"]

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


# ----- results tables generated from committed run folders (issue 44) -----
#
# A spec file (docs/results/tables.toml) names groups of run folders and the tables built from them;
# ``python -m hacx_torchrl.results --tables SPEC --write`` rewrites the text between
# ``<!-- table:NAME -->`` and ``<!-- /table:NAME -->`` in the spec's files, ``--check`` exits 1 where
# a committed table differs from what the logs give. Every number is pandas over log.csv and
# config.json, so the tables cannot drift from the runs behind them.


#: The config keys that name a run's domain or bookkeeping, never listed as a deviation.
NOT_SETTINGS = frozenset({"seed", "method", "walker", "task", "point_speed", "layout", "layout_grid", "episodes",
                          "steps", "checkpoint_every"})
_MARKER = re.compile(r"(<!-- table:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /table:(?P=name) -->)", re.S)
_FIELD = re.compile(r"\{(?P<group>\w+)\.(?P<metric>[\w@]+)\}")


def _num(x: float, digits: int) -> str:
    """``x`` with thousands separators, ``digits`` decimals."""
    return f"{x:,.{digits}f}"


def _pm(values: pd.Series, digits: int) -> str:
    """``mean ± std`` with the population std (ddof=0), as :func:`mean_std`."""
    return f"{_num(values.mean(), digits)} ± {_num(values.std(ddof=0), digits)}"


NEAR_M = 1.0  # "reached the goal's neighbourhood in training": closest distance within 1 m (issue 42's table)


def seed_record(run_dir: str, budget: int | None = None) -> dict:
    """One run folder's numbers for a results table.

    ``rows``: its training rows (episodes reached); ``final``: its last evaluation (episode,
    success, closest distance); ``best``: its best evaluation's success; ``cells``: visited
    cells at its last training row; ``first50``: the first evaluation with >= 50 % greedy
    success (``None``: none); ``evals``: success and closest distance by evaluation episode;
    ``truncated``: fewer training rows than ``budget``; ``first_near``: the first training episode
    that came within :data:`NEAR_M` of the goal; ``eval_mean``: the mean greedy success over the
    evaluations after episode 0.
    """
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    cols = {"episode", "kind", "success", "closest_distance", "visited_cells"}
    log = pd.read_csv(os.path.join(run_dir, "log.csv"), usecols=lambda c: c in cols)
    evals = log[log["kind"] == "eval"].sort_values("episode", kind="stable")
    train = log[log["kind"] == "train"]
    if evals.empty or train.empty:
        raise ValueError(f"{run_dir}: no evaluation or no training row in log.csv")
    last = evals.iloc[-1]
    reached = evals[evals["success"] >= 0.5]
    cells = train["visited_cells"].iloc[-1] if "visited_cells" in train else float("nan")
    near = train[train["closest_distance"] <= NEAR_M]
    later = evals[evals["episode"] > 0]  # the evaluation at 0 is the untrained hierarchy's
    return {
        "dir": run_dir, "config": cfg, "seed": cfg.get("seed"), "rows": len(train),
        "truncated": budget is not None and len(train) < budget,
        "final_episode": int(last["episode"]), "success": float(last["success"]),
        "closest": float(last["closest_distance"]), "best": float(evals["success"].max()),
        "cells": float(cells), "first50": None if reached.empty else int(reached["episode"].iloc[0]),
        "first_near": None if near.empty else int(near["episode"].iloc[0]),
        "eval_mean": float(later["success"].mean()) if len(later) else float("nan"),
        "evals": {int(e): (float(s), float(c)) for e, s, c in
                  zip(evals["episode"], evals["success"], evals["closest_distance"])},
    }


def _flag(key: str, value) -> str:
    """A setting as the recipes' flag: ``--subgoal-range 4 40 450``."""
    if isinstance(value, list):
        value = " ".join(_fmt_value(v) for v in value)
    return f"--{key.replace('_', '-')} {_fmt_value(value)}".strip()


def _fmt_value(v) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return "" if v is None else str(v)


def _same(a, b) -> bool:
    if isinstance(a, list) and len(a) == 1 and not isinstance(b, list):
        a = a[0]
    if isinstance(b, list) and len(b) == 1 and not isinstance(a, list):
        b = b[0]
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return float(a) == float(b)
    return a == b


def deviations(cfg: dict, reference: dict) -> dict:
    """The settings of ``cfg`` that differ from the paper's, as ``{key: value}``.

    ``reference`` is the spec's ``[reference]`` table: the paper's settings (HAC's code where the
    paper is silent), with ``[reference.method.<m>]`` (a method's own), ``[reference.null.<walker>]`` and
    ``[reference.ignore]`` (per method, the keys it does not use, e.g. pi_e's for HAC) tables. A key
    missing from ``cfg`` (an option newer than the run) counts as the reference's; a ``null`` value
    (the walker's recipe default) as ``reference.null.<walker>.<key>`` where given, else the reference.

    Examples:
        >>> ref = {"levels": 4, "batch_size": 1024, "noise": None, "method": {"rnd": {"levels": 1}},
        ...        "null": {"ant": {"preact_l2": 0.001}}, "preact_l2": 0}
        >>> deviations({"walker": "point", "method": "rnd", "levels": 1, "batch_size": 256, "noise": None}, ref)
        {'batch_size': 256}
        >>> deviations({"walker": "ant", "method": "hac", "levels": 3, "preact_l2": None}, ref)
        {'levels': 3, 'preact_l2': 0.001}
    """
    ref = {k: v for k, v in reference.items() if k not in ("method", "null", "ignore")}
    ref.update(reference.get("method", {}).get(cfg.get("method"), {}))
    ignore = set(reference.get("ignore", {}).get(cfg.get("method"), ()))
    nulls = reference.get("null", {}).get(cfg.get("walker"), {})
    out = {}
    for key, want in ref.items():
        if key in NOT_SETTINGS or key in ignore or key not in cfg:
            continue
        have = cfg[key]
        if have is None:
            if key not in nulls:
                continue
            have = nulls[key]
        if not _same(have, want):
            out[key] = have
    return out


class Group:
    """The seeds of one experiment and method, read once: ``runs`` folder, ``seeds``, ``budget``."""

    def __init__(self, name: str, root: str, spec: dict, reference: dict):
        self.name, self.spec = name, spec
        self.budget = int(spec["budget"])
        folder = os.path.join(root, spec["runs"])
        self.records = [seed_record(os.path.join(folder, f"seed_{s}"), self.budget) for s in spec["seeds"]]
        self.frame = pd.DataFrame([{k: r[k] for k in ("seed", "success", "closest", "best", "cells", "eval_mean")}
                                   for r in self.records])
        devs = [deviations(r["config"], reference) for r in self.records]
        keys = sorted(set().union(*devs))
        self.deviations = {k: devs[0].get(k) for k in keys if all(k in d and _same(d[k], devs[0][k]) for d in devs)}
        self.varying = [k for k in keys if k not in self.deviations]

    # -- the metrics a table or a claim's text may name (``{group.metric}``) --
    def metric(self, name: str) -> str:
        f = self.frame
        if "@" in name:  # success@500 / closest@500: mean over seeds at one evaluation
            what, episode = name.split("@")
            values = [r["evals"][int(episode)][0 if what == "success" else 1] for r in self.records]
            return _num(sum(values) / len(values), 2)
        simple = {
            "n": lambda: str(len(self.records)),
            "seeds": lambda: ", ".join(str(r["seed"]) for r in self.records),
            "episodes": self.episodes,
            "budget": lambda: _num(self.budget, 0),
            "success": lambda: _pm(f["success"], 2), "success_mean": lambda: _num(f["success"].mean(), 2),
            "closest": lambda: _pm(f["closest"], 2), "closest_mean": lambda: _num(f["closest"].mean(), 2),
            "best": lambda: _pm(f["best"], 2), "best_mean": lambda: _num(f["best"].mean(), 2),
            "cells": lambda: _pm(f["cells"], 0), "cells_mean": lambda: _num(f["cells"].mean(), 0),
            "reach50": self.reach50, "reach50_count": lambda: f"{self.n50} of {len(self.records)}",
            "first50": lambda: " / ".join("never" if r["first50"] is None else _num(r["first50"], 0)
                                          for r in self.records),
            "first_near": lambda: " / ".join("never" if r["first_near"] is None else _num(r["first_near"], 0)
                                             for r in self.records),
            "eval_mean": lambda: _pm(f["eval_mean"].dropna(), 2) if f["eval_mean"].notna().any() else "-",
            "finals": lambda: " / ".join(f"{r['success']:.2f}" for r in self.records),
            "differs": self.differs,
            "nonzero": self.nonzero,
            "truncated": lambda: ", ".join(f"seed {r['seed']}: {_num(r['rows'], 0)}/{_num(self.budget, 0)}"
                                           for r in self.records if r["truncated"]) or "none",
        }
        if name not in simple:
            raise KeyError(f"{self.name}: unknown metric {name!r} (known: {', '.join(simple)}, success@E, closest@E)")
        return simple[name]()

    @property
    def n50(self) -> int:
        return sum(r["first50"] is not None for r in self.records)

    def episodes(self) -> str:
        """``1,000`` when every seed reached the budget, else each truncated seed's rows against it."""
        short = [r for r in self.records if r["truncated"]]
        text = _num(self.budget, 0)
        if short:
            text += "; truncated: " + ", ".join(
                f"seed {r['seed']}: {_num(r['rows'], 0)}/{_num(self.budget, 0)} (last evaluation {_num(r['final_episode'], 0)})"
                for r in short)
        return text

    def nonzero(self) -> str:
        """Every evaluation with a greedy success above 0: ``seed 1: 0.02 at 800, 0.02 at 900``."""
        parts = []
        for r in self.records:
            hits = [f"{sc:.2f} at {_num(e, 0)}" for e, (sc, _) in sorted(r["evals"].items()) if sc > 0]
            if hits:
                parts.append(f"seed {r['seed']}: " + ", ".join(hits))
        return "; ".join(parts) if parts else "none"

    def reach50(self) -> str:
        hit = [r for r in self.records if r["first50"] is not None]
        text = f"{len(hit)} of {len(self.records)}"
        if hit:
            text += " (" + ", ".join(f"seed {r['seed']} at {_num(r['first50'], 0)}" for r in hit) + ")"
        return text

    def differs(self, shared: dict | None = None) -> str:
        own = {k: v for k, v in self.deviations.items() if not (shared and k in shared)}
        parts = [f"`{_flag(k, v)}`" for k, v in own.items()]
        parts += [f"`--{k.replace('_', '-')}` varies by seed" for k in self.varying]
        return ", ".join(parts) if parts else "none"


#: The columns of a results table: header, metric.
TABLE_COLUMNS = (("seeds (n)", "n"), ("episodes", "episodes"), ("final success", "success"),
                 ("final closest (m)", "closest"), ("best success", "best"), ("cells", "cells"),
                 ("seeds >= 50 %", "reach50"))
STD_NOTE = "mean ± std over seeds (population std, ddof = 0)"


def render_table(table: dict, groups: dict[str, Group]) -> str:
    """One table of the spec as markdown: a caption line, then the rows.

    ``kind = "runs"`` (the default): one row per group, :data:`TABLE_COLUMNS`, the settings every row
    shares against the paper's in the caption and each row's own in a column. ``kind = "text"``:
    the spec's own ``columns`` and cells, ``{group.metric}`` fields filled from the runs.
    """
    def fill(text: str) -> str:
        return _FIELD.sub(lambda m: groups[m["group"]].metric(m["metric"]), text)

    if table.get("kind", "runs") == "text":
        cols = table["columns"]
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(fill(row[c]).replace("|", "\\|") for c in cols) + " |" for row in table["rows"]]
        caption = fill(table.get("caption", ""))
        return (caption + "\n\n" if caption else "") + "\n".join(lines)
    rows = [(row, groups[row["group"]]) for row in table["rows"]]
    first = rows[0][1].deviations
    shared = {k: v for k, v in first.items() if all(k in g.deviations and _same(g.deviations[k], v) for _, g in rows)}
    head = ["row"] + [h for h, _ in TABLE_COLUMNS] + ["differs from the paper (besides the caption's)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row, g in rows:
        cells = [fill(row.get("label", g.name))] + [g.metric(m) for _, m in TABLE_COLUMNS] + [g.differs(shared)]
        lines.append("| " + " | ".join(cells) + " |")
    common = ", ".join(f"`{_flag(k, v)}`" for k, v in shared.items()) or "none"
    caption = fill(table.get("caption", "")).strip()
    caption = (caption + " " if caption else "") + (
        f"Final: each run's last evaluation; best: its best; cells: distinct 1 m cells visited in training; "
        f"{STD_NOTE}. Settings every row has and the paper does not: {common}.")
    return caption + "\n\n" + "\n".join(lines)


def load_spec(path: str) -> tuple[dict, str]:
    """The spec file and the folder its paths are relative to (its ``base``, relative to itself)."""
    with open(path, "rb") as f:
        spec = tomllib.load(f)
    return spec, os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(path)), spec.get("base", ".")))


def render_all(spec: dict, base: str) -> dict[str, str]:
    """Every table of the spec, by name."""
    root = os.path.join(base, spec.get("root", "docs/results/runs"))
    groups = {name: Group(name, root, g, spec.get("reference", {})) for name, g in spec["groups"].items()}
    return {name: render_table(t, groups) for name, t in spec["tables"].items()}


def update_text(text: str, tables: dict[str, str], where: str = "") -> tuple[str, list[str]]:
    """``text`` with every marked table replaced; the names it holds."""
    names = []

    def sub(m):
        if m["name"] not in tables:
            raise KeyError(f"{where}: marker names table {m['name']!r}, which the spec does not define")
        names.append(m["name"])
        return m.group(1) + tables[m["name"]] + "\n" + m.group(4)

    return _MARKER.sub(sub, text), names


def sync(spec_path: str, write: bool) -> list[str]:
    """Regenerate the spec's tables in its files; the files whose text differed (written if ``write``)."""
    spec, base = load_spec(spec_path)
    tables = render_all(spec, base)
    changed, used = [], set()
    for rel in spec["files"]:
        path = os.path.join(base, rel)
        with open(path, encoding="utf-8") as f:
            old = f.read()
        new, names = update_text(old, tables, rel)
        used.update(names)
        if new != old:
            changed.append(rel)
            if write:
                with open(path, "w", encoding="utf-8") as f:
                    f.write(new)
    unused = sorted(set(tables) - used)
    if unused:
        raise KeyError(f"tables without a marker in {', '.join(spec['files'])}: {', '.join(unused)}")
    return changed


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hacx_torchrl.results",
                                description="Regenerate the results tables of README.md and docs/results.md from the run folders.")
    p.add_argument("--tables", default="docs/results/tables.toml", help="the spec file (default: %(default)s)")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="rewrite the text between the table markers")
    mode.add_argument("--check", action="store_true", help="exit 1 if any committed table differs from the logs")
    args = p.parse_args(argv)
    try:
        changed = sync(args.tables, write=args.write)
    except (OSError, KeyError, ValueError, tomllib.TOMLDecodeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.check and changed:
        print(f"tables differ from the logs in: {', '.join(changed)} "
              f"(python -m hacx_torchrl.results --tables {args.tables} --write)", file=sys.stderr)
        return 1
    print(("rewrote " if changed else "up to date: ") + (", ".join(changed) if changed else "every table"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
