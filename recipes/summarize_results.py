"""Summarise finished (or partial) runs under a folder: a markdown table and learning-curve plots.

Example:
    python recipes/summarize_results.py runs/results --figures docs/results
"""

import argparse
import os

from hacx_torchrl.cli import OneLineParser

# HAC's logged test success (reference notes, section F), drawn on the groups that repeat its
# configuration: entry k is the success after k x 100 training episodes unless listed.
HAC_LOGS = {
    "ant_four_rooms_random_3_levels": ("HAC's log (3 levels, 2019 settings)", ([500, 1000], [0.47, 0.75])),
    "ant_reacher_3_levels_hac2019": ("HAC's log (3 levels, 2019 settings)",
                                     ([0, 100, 200, 300, 400, 500, 600, 700, 800], [0, .02, .04, .08, .47, .59, .77, .79, .89])),
}

if __name__ == "__main__":
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("root", help="folder of <group>/<method>/seed_<k> run folders")
    p.add_argument("--figures", required=True, help="folder for one PNG per group")
    args = p.parse_args()
    from hacx_torchrl.figures import plot_learning_curves  # pandas, matplotlib: not for --help
    from hacx_torchrl.results import find_runs, markdown, summary_table

    groups = find_runs(args.root)
    rows = summary_table(groups)
    if not rows:
        p.error(f"root: no run folders under {args.root}")
    os.makedirs(args.figures, exist_ok=True)
    for name, dirs in groups.items():
        ref = dict([HAC_LOGS[name]]) if name in HAC_LOGS else None
        plot_learning_curves(dirs, os.path.join(args.figures, f"{name}.png"), reference=ref)
    print(markdown(rows))
