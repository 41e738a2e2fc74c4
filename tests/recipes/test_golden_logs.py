"""Golden logs: committed runs rerun from their config.json log their first episodes exactly as committed.

What was measured stays measured (issue 41 item 6): a restructuring of the core must leave
these rows bit for bit. Each case reruns a committed run's evaluation at episode 0, its
pre-training and the first learning episodes, and compares every logged column except the
times with ``docs/results/runs/<experiment>/<method>/seed_<n>/log.csv``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tomllib

import numpy as np
import pandas as pd
import pytest

from hacx_torchrl.experiment import build_parser, configs_from_args, rebuild_run
from hacx_torchrl.run_config import RunConfig

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
RUNS = os.path.join(ROOT, "docs", "results", "runs")
SPIRAL = "slow_point_spiral_maze_relative_levels_scale_subgoal_range_penalty_subgoal_h40_current"
RETURN = "slow_point_spiral_maze_h40_current_explore_return_10_goal_return_imitation_reached_w100"

# (run folder, training episodes): the slow-point runs pre-train 30 episodes, the ant run none.
# The ant four-rooms logs (sessions 13-22) are not here: the current code reproduces their
# evaluation at 0 but not their first training episode (visited cells and level 1's losses
# differ; docs/results.md, "Reproducibility"); the ant spiral's (session 30) it does.
GOLDEN = [
    (f"{SPIRAL}/hac/seed_0", 35),
    (f"{SPIRAL}/hacx/seed_0", 35),
    (f"{SPIRAL}/chac/seed_0", 35),
    (f"{SPIRAL}/rnd/seed_0", 35),
    (f"{RETURN}/hacx/seed_0", 35),  # the return method: pi_e's returns from its first episodes
    ("ant_spiral_maze/hac/seed_0", 5),  # the ant, 4 levels, the ant's defaults
]


def rerun_prefix(run: str, episodes: int, out) -> pd.DataFrame:
    """The log of ``run``'s first ``episodes`` training episodes, rerun in ``out`` from its config.json."""
    shutil.copy(os.path.join(run, "config.json"), out)
    trainer = rebuild_run(str(out))
    trainer.train(until=episodes)
    return trainer.logger.read()


def differing_columns(committed: pd.DataFrame, got: pd.DataFrame) -> list[str]:
    """Columns (all but times) whose values differ; a column only one side has counts when it has a value."""
    out = []
    for c in sorted(set(committed.columns) | set(got.columns)):
        if "time" in c:
            continue
        if c not in got or c not in committed:
            side = committed if c in committed else got
            if side[c].notna().any():
                out.append(c)
            continue
        a, b = committed[c], got[c]
        if pd.api.types.is_numeric_dtype(a) and pd.api.types.is_numeric_dtype(b):
            same = np.array_equal(a.to_numpy(float), b.to_numpy(float), equal_nan=True)
        else:  # text, or a column that is empty on one side and read as another dtype
            same = a.astype(str).tolist() == b.astype(str).tolist()
        if not same:
            out.append(c)
    return out


def test_differing_columns_sees_one_changed_value():
    df = pd.DataFrame({"episode": [0, 1], "kind": ["eval", "train"], "q": [np.nan, -1.5], "wall_time": [0.0, 1.0]})
    changed = df.copy()
    changed.loc[1, "q"] = -1.5000001
    changed.loc[1, "wall_time"] = 9.0
    assert differing_columns(df, df.assign(wall_time=[5.0, 6.0])) == []
    assert differing_columns(df, changed) == ["q"]
    assert differing_columns(df, changed.assign(kind=["eval", "eval"])) == ["kind", "q"]
    assert differing_columns(df, df.assign(extra=[np.nan, 2.0])) == ["extra"]


@pytest.mark.learning
@pytest.mark.parametrize("run,episodes", GOLDEN, ids=[r.split("/", 1)[0][:24] + "/" + r.split("/", 1)[1] for r, _ in GOLDEN])
def test_committed_run_reruns_its_first_episodes_exactly(run, episodes, tmp_path):
    run = os.path.join(RUNS, run)
    got = rerun_prefix(run, episodes, tmp_path)
    committed = pd.read_csv(os.path.join(run, "log.csv")).iloc[: len(got)].reset_index(drop=True)
    assert len(got) == episodes + 1  # the evaluation at 0 and the training rows (no other evaluation yet)
    assert got["episode"].tolist() == committed["episode"].tolist()
    assert differing_columns(committed, got) == []


def named_method_config(out) -> RunConfig:
    """Seed 0 of ``configs/slow_spiral_ablation.toml``'s ``named`` grid, as the sweep's command line makes it."""
    with open(os.path.join(ROOT, "configs", "slow_spiral_ablation.toml"), "rb") as f:
        grid = tomllib.load(f)["named"]
    [task] = grid["tasks"]
    walker, task = task.split("/")
    parser = build_parser(task)
    args = parser.parse_args(["--walker", walker, "--method", grid["methods"][0], "--seed", "0", "--out", str(out),
                              *grid["flags"]])
    [config] = configs_from_args(parser, args, task)
    return config


def test_the_named_return_method_is_the_committed_return_runs_settings(tmp_path):
    config = named_method_config(tmp_path / "run")
    committed = RunConfig.load(os.path.join(RUNS, RETURN, "hacx", "seed_0", "config.json"))
    assert config.method == "hacx-return" and config.preset == "hacx"
    assert dataclasses.replace(config, method="hacx") == committed


@pytest.mark.learning
def test_the_named_return_method_reruns_the_committed_return_runs_first_episodes(tmp_path):
    with open(tmp_path / "config.json", "w") as f:
        json.dump(named_method_config(tmp_path).to_dict(), f)
    trainer = rebuild_run(str(tmp_path))
    trainer.train(until=35)
    got = trainer.logger.read()
    committed = pd.read_csv(os.path.join(RUNS, RETURN, "hacx", "seed_0", "log.csv")).iloc[: len(got)]
    assert len(got) == 36 and differing_columns(committed.reset_index(drop=True), got) == []
