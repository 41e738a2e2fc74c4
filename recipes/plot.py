"""Plot learning curves (mean +- 1 std over seeds per method) and RND maps of finished runs.

Examples:
    python recipes/plot.py runs/spiral_maze/point_hacx runs/spiral_maze/point_hac --out docs/figures/spiral.png
    python recipes/plot.py runs/four_rooms/*/seed_* --out fig.png --x total_steps
"""

import argparse
import glob
import os

from hacx_torchrl.figures import plot_learning_curves, plot_rnd_maps

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="run folders (each with log.csv and config.json), or parents of seed_* folders")
    p.add_argument("--out", required=True, help="PNG path of the learning curves")
    p.add_argument("--x", default="episode", choices=["episode", "total_steps"], help="x axis")
    args = p.parse_args()
    dirs = []
    for r in args.runs:
        dirs += [r] if os.path.exists(os.path.join(r, "log.csv")) else sorted(glob.glob(os.path.join(r, "seed_*")))
    if not dirs:
        p.error("runs: no run folder (with log.csv) found")
    print(plot_learning_curves(dirs, args.out, x=args.x))
    for d in dirs:
        maps = plot_rnd_maps(d, os.path.join(d, "rnd_maps.png"))
        if maps:
            print(maps)
