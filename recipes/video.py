"""Render a greedy episode of a trained run as a GIF, each level's subgoal drawn as a marker (Fig. 2).

Example:
    python recipes/video.py runs/spiral_maze/point_hacx --out spiral.gif
"""

import argparse

from hacx_torchrl.cli import OneLineParser, check_output_file

if __name__ == "__main__":
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a run folder with config.json and checkpoint/ (read, never written)")
    p.add_argument("--out", required=True, help="GIF path")
    p.add_argument("--size", type=int, default=240, help="frame size in pixels (default: 240)")
    p.add_argument("--camera", default="top", choices=["top", "track"], help="(default: top)")
    p.add_argument("--stride", type=int, default=1, help="render every n-th primitive action (default: 1)")
    args = p.parse_args()
    if not 16 <= args.size <= 4096:
        p.error(f"--size must be in [16, 4096] pixels, got {args.size}")
    if args.stride < 1:
        p.error(f"--stride must be >= 1, got {args.stride}")
    check_output_file(p, args.out)
    from hacx_torchrl.experiment import open_run  # torch, the environments, matplotlib: not for --help
    from hacx_torchrl.figures import render_episode

    trainer = open_run(p, args.run)
    print(render_episode(trainer.collector, args.out, size=args.size, camera=args.camera, stride=args.stride))
