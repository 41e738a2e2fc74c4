"""Summarise finished (or partial) runs under a folder: a markdown table and learning-curve plots.

Example:
    python recipes/summarize_results.py runs/results --figures docs/results
"""

import argparse
import glob
import os

import pandas as pd

from hacx_torchrl.figures import load_runs, plot_learning_curves


# HAC's logged test success (reference notes, section F), drawn on the groups that repeat its
# configuration: entry k is the success after k x 100 training episodes unless listed.
HAC_LOGS = {
    "ant_four_rooms_random_3_levels": ("HAC's log (3 levels, 2019 settings)", ([500, 1000], [0.47, 0.75])),
    "ant_reacher_3_levels_hac2019": ("HAC's log (3 levels, 2019 settings)",
                                     ([0, 100, 200, 300, 400, 500, 600, 700, 800], [0, .02, .04, .08, .47, .59, .77, .79, .89])),
}


def mean_std(values: pd.Series, digits: int) -> str:
    """``mean ± std`` over seeds (population std: a seed set, not a sample)."""
    return f"{values.mean():.{digits}f} ± {values.std(ddof=0):.{digits}f}"


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", help="folder of <group>/<method>/seed_<k> run folders")
    p.add_argument("--figures", required=True, help="folder for one PNG per group")
    args = p.parse_args()
    os.makedirs(args.figures, exist_ok=True)
    rows = []
    for group in sorted(glob.glob(os.path.join(args.root, "*"))):
        dirs = sorted(d for d in glob.glob(os.path.join(group, "*", "seed_*")) if os.path.exists(os.path.join(d, "log.csv")))
        if not dirs:
            continue
        name = os.path.basename(group)
        ref = dict([HAC_LOGS[name]]) if name in HAC_LOGS else None
        plot_learning_curves(dirs, os.path.join(args.figures, f"{name}.png"), reference=ref)
        evals = load_runs(dirs)
        for method, g in evals.groupby("method"):
            last = g.sort_values("episode").groupby("run").tail(1)
            logs = {d: pd.read_csv(os.path.join(d, "log.csv")) for d in last["run"]}
            wall = [df["wall_time"].max() for df in logs.values()]
            # distinct 1 m cells visited in all training episodes so far (the exploration measure)
            cells = [df.loc[df["kind"] == "train", "visited_cells"].max() for df in logs.values()]
            rows.append({
                "domain": name, "method": method, "seeds": len(last),
                "episodes": "/".join(str(int(e)) for e in last["episode"]),
                "steps (k)": round(last["total_steps"].mean() / 1e3, 1),
                "success": mean_std(last["success"], 2),
                "closest distance (m)": mean_std(last["closest_distance"], 2),
                "best success": f"{g.groupby('run')['success'].max().mean():.2f}",
                "visited cells": mean_std(pd.Series(cells), 0),
                "wall time / run (min)": round(sum(wall) / len(wall) / 60, 1),
            })
    if not rows:
        p.error(f"root: no run folders under {args.root}")
    cols = list(rows[0])
    print("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(str(r[c]) for c in cols) + " |")
