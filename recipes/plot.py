"""Plot learning curves (mean +- 1 std over seeds per method) and RND maps of finished runs.

The run folders are only read: every figure goes next to ``--out`` (RND maps as
``<out>_rnd_<k>.png``, one per run that has maps, k in the order printed).

Examples:
    python recipes/plot.py runs/spiral_maze/point_hacx runs/spiral_maze/point_hac --out docs/figures/spiral.png
    python recipes/plot.py runs/four_rooms/*/seed_* --out fig.png --x total_steps
    python recipes/plot.py runs/spiral_maze/point_hacx --out spiral.png --rnd-phases 0 1 2 3 10 40
"""

import argparse
import glob
import json
import os

from hacx_torchrl.cli import OneLineParser, check_output_file

if __name__ == "__main__":
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="run folders (each with log.csv and config.json), or parents of seed_* folders")
    p.add_argument("--out", required=True, help="PNG path of the learning curves")
    p.add_argument("--x", default="episode", choices=["episode", "total_steps"], help="x axis")
    p.add_argument("--rnd-phases", type=int, nargs="+", default=[4], metavar="K",
                   help="RND maps: one number = the first K phases (default 4, as the paper's Fig. 4); several = those phase indices")
    args = p.parse_args()
    from hacx_torchrl.checkpoint import LogError, read_log  # torch, matplotlib: not for --help
    from hacx_torchrl.figures import plot_learning_curves, plot_rnd_maps

    dirs = []
    for r in args.runs:
        dirs += [r] if os.path.exists(os.path.join(r, "log.csv")) else sorted(glob.glob(os.path.join(r, "seed_*")))
    if not dirs:
        p.error("runs: no run folder (with log.csv) found")
    missing = [d for d in dirs if not os.path.isfile(os.path.join(d, "config.json"))]
    if missing:
        p.error(f"runs: {missing[0]} has log.csv but no config.json")
    for d in dirs:
        try:
            read_log(os.path.join(d, "log.csv"))  # the curves' columns (and --x's) are in every log
        except LogError as e:
            p.error(f"runs: {e}")
        # the curves read only these fields: an old run (even of a removed option) still plots
        path = os.path.join(d, "config.json")
        try:
            with open(path, "rb") as f:
                cfg = json.loads(f.read().decode("utf-8"))
        except (OSError, ValueError) as e:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
            p.error(f"runs: {path} is not valid JSON ({type(e).__name__}: {e})")
        if not isinstance(cfg, dict) or not all(isinstance(cfg.get(k), str) for k in ("method", "task", "walker")):
            p.error(f"runs: {path} is not a run's config (a JSON object with method, task and walker)")
    if min(args.rnd_phases) < 0 or (len(args.rnd_phases) == 1 and args.rnd_phases[0] < 1):
        p.error("--rnd-phases: a count >= 1, or phase indices >= 0")
    check_output_file(p, args.out)
    phases = args.rnd_phases[0] if len(args.rnd_phases) == 1 else args.rnd_phases
    print(plot_learning_curves(dirs, args.out, x=args.x))
    stem = os.path.splitext(args.out)[0]
    for k, d in enumerate(dirs):
        maps = plot_rnd_maps(d, f"{stem}_rnd_{k}.png", phases=phases)
        if maps:
            print(f"{maps} ({d})")
