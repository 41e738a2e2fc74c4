"""Run a grid of trials (tasks x methods x seeds) on Ray, locally or on a cluster; see docs/sweeps.md.

Each trial is one run of a recipe in its own process; every flag the sweep does not know goes to
every trial's recipe. Rerunning the same command skips finished trials and resumes the others.

Examples:
    python recipes/sweep.py --tasks point/reacher point/four_rooms --methods hacx hac --seeds 0 1 2 \\
        --out runs/sweep --episodes 150 --batch-size 256 --eval-every 25
    python recipes/sweep.py --spec recipes/sweeps/results.toml --out runs/results       # the paper's grid
    python recipes/sweep.py --spec recipes/sweeps/results.toml --grids point --out runs/results --address auto
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")  # headless, before mujoco is imported (the task list)
from hacx_torchrl.tools.sweep import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(recipes=os.path.dirname(os.path.abspath(__file__))))
