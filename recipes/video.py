"""Render a greedy episode of a trained run as a GIF, each level's subgoal drawn as a marker (Fig. 2).

Example:
    MUJOCO_GL=egl python recipes/video.py runs/spiral_maze/point_hacx --out spiral.gif
"""

import argparse

from hacx_torchrl.experiment import rebuild_run
from hacx_torchrl.figures import render_episode

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a run folder with config.json and checkpoint/")
    p.add_argument("--out", required=True, help="GIF path")
    p.add_argument("--size", type=int, default=240, help="frame size in pixels")
    p.add_argument("--camera", default="top", choices=["top", "track"])
    p.add_argument("--stride", type=int, default=1, help="render every n-th primitive action")
    args = p.parse_args()
    trainer = rebuild_run(args.run)
    if not trainer.load_checkpoint():
        p.error(f"run: {args.run} has no checkpoint")
    print(render_episode(trainer.collector, args.out, size=args.size, camera=args.camera, stride=args.stride))
