"""The recipes' command line: compose env, hierarchy, RND and trainer for one paper domain.

Each ``recipes/<domain>.py`` calls :func:`main` with its task name; nothing here is
algorithm code, only composition and input checking (bad input: exit code 2 with a
message naming the field).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import sys
import types
from typing import Sequence

import torch

import hacx_envs
from hacx_torchrl.goal_env import GoalEnv
from hacx_torchrl.hierarchy import PRESETS, Hierarchy, preset
from hacx_torchrl.rnd import RNDCurriculum
from hacx_torchrl.trainer import Trainer, TrainerConfig

__all__ = ["DOMAIN_DEFAULTS", "WALKER_DEFAULTS", "build_parser", "main", "build_run", "rebuild_run"]

# Per domain: training episodes (budget), HAC pre-training episodes, and RND phase length.
# HAC's four rooms ran 1,000+ episodes with 30 pre-training episodes; the long domains'
# budgets are this project's choice, sized to the 2-core machine.
DOMAIN_DEFAULTS: dict[str, dict] = {
    "four_rooms": dict(episodes=1000, pretrain=30, rnd_phase=20),
    "open_field": dict(episodes=1000, pretrain=30, rnd_phase=20),
    "spiral_maze": dict(episodes=1000, pretrain=30, rnd_phase=20),
    "reacher": dict(episodes=1000, pretrain=25, rnd_phase=20),
    "maze": dict(episodes=1000, pretrain=30, rnd_phase=20),  # recipes/maze.py: a --layout FILE of your own
}

# Per walker: the exploration settings that learned on it here. The ant uses HAC's 2019
# settings (noise 0.1 on every level and for every method, random actions 0.2, no
# pre-training): with them the 3-level ant reacher learns (HAC 46 %, HACx 58 % at 500
# episodes), with HAC's final ones (noise 0.2, random 0.3, pre-training 25/30) it did not
# (2 % at 400); HACx's growing noise would give level 1's subgoals the velocity noise that
# keeps level 0 from walking (docs/algorithm.md "Exploration settings"). The point keeps the
# presets' and HAC's final settings, which learned on it. Explicit flags override these.
WALKER_DEFAULTS: dict[str, dict] = {
    "ant": dict(noise=[0.1], random_action_prob=0.2, pretrain=0),
    "point": dict(),
}
_EXPLORATION_FIELDS = ("noise", "random_action_prob", "pretrain")


def build_parser(task: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=f"recipes/{task}.py",
        description=f"Train HACx or a baseline on the {task} domain (the paper's defaults, HAC's where it is silent).",
    )
    p.add_argument("--method", default="hacx", choices=sorted(PRESETS), help="algorithm preset (default: hacx)")
    p.add_argument("--walker", default="ant", choices=["ant", "point"], help="robot (default: ant)")
    p.add_argument("--seed", type=int, nargs="+", default=[0], help="one or several seeds (default: 0)")
    p.add_argument("--levels", type=int, default=None, help="number of levels (default: 4; rnd: 1)")
    p.add_argument("--horizon", type=int, default=10,
                   help="H, attempts per level (default: 10, HAC's; a 1-level agent uses the episode's action limit)")
    p.add_argument("--episodes", type=int, default=None, help="training-episode budget")
    p.add_argument("--steps", type=int, default=None, help="primitive-action budget (stops at whichever comes first)")
    p.add_argument("--eval-every", type=int, default=100, help="training episodes between evaluations (HAC: 100)")
    p.add_argument("--test-episodes", type=int, default=50, help="greedy episodes per evaluation (paper: 50)")
    p.add_argument("--batch-size", type=int, default=1024, help="update batch size (HAC: 1024)")
    p.add_argument("--updates", type=int, default=40, help="updates per level per episode (HAC: 40)")
    p.add_argument("--tau", type=float, default=0.6, help="HACx: probability of pi_e per episode (paper: 0.6)")
    p.add_argument("--noise", type=float, nargs="+", default=None,
                   help="Gaussian noise std as a fraction of the half-range: one value or one per level, bottom "
                        "first (default: ant 0.1 on every level, HAC 2019; point: the preset's, HAC final 0.2, "
                        "hacx 0.1 + 0.1 per level)")
    p.add_argument("--random-action-prob", type=float, default=None,
                   help="probability of a uniform random action in training (default: ant 0.2, HAC 2019; "
                        "point 0.3, HAC final)")
    p.add_argument("--pretrain", type=int, default=None,
                   help="episodes collected before learning starts (default: ant 0, HAC 2019; point HAC's 30, "
                        "reacher 25). HAC's final ant settings: --noise 0.2 --random-action-prob 0.3 --pretrain 30")
    p.add_argument("--subgoal-velocity", default=None, choices=["on", "off"],
                   help="velocity targets in the subgoals (default: the walker's: ant on, HAC's (x, y, z, vx, vy); "
                        "point off); ant off = (x, y, z)")
    p.add_argument("--point-speed", type=float, default=None,
                   help="point only: metres per action at full force (default 1.0; 0.2 moves as far per action "
                        "as HAC's trained ant; unset episode lengths scale by 1 / speed)")
    if task == "maze":
        p.add_argument("--layout", required=True, metavar="FILE",
                       help="a text grid: '#' wall, '.' free, 'S' start cells, 'G' goal cells, after a "
                            "'cell: <metres>' line (docs/envs.md 'Your own maze')")
    if task == "four_rooms":
        p.add_argument("--rooms", default="diagonal", choices=list(hacx_envs.layouts.FOUR_ROOMS_TASKS),
                       help="diagonal: the paper's bottom-left to top-right task (default); random: HAC's task, "
                            "a random goal room and a start in another room")
    p.add_argument("--rnd-phase", type=int, default=None, help="HACx/rnd: episodes per RND curriculum phase")
    p.add_argument("--checkpoint-every", type=int, default=50, help="training episodes between checkpoints")
    p.add_argument("--out", default=None, help="output folder (default: runs/<task>/<walker>_<method>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--plot", action="store_true", help="write learning-curve and RND-map plots at the end")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    p.add_argument("--device", default="cpu",
                   help="device of the learning step: networks, optimizers, replay sampling (default: cpu)")
    p.add_argument("--learn-threads", type=int, default=TrainerConfig.learn_threads,
                   help=f"threads for the levels' updates (default: {TrainerConfig.learn_threads})")
    return p


def run_dirs(args: argparse.Namespace) -> list[str]:
    """One folder per seed: ``--out`` itself for one seed, ``--out/seed_<n>`` for several."""
    return [args.out if len(args.seed) == 1 else os.path.join(args.out, f"seed_{s}") for s in args.seed]


def _exploration_defaults(args: argparse.Namespace) -> None:
    """Fill unset exploration flags: from the saved run on --resume, else the walker's defaults.

    A resumed run keeps the settings it was made with, also a run made before the walker
    defaults existed (its ``None`` still means the preset's values).
    """
    saved = None
    if args.resume:
        path = os.path.join(run_dirs(args)[0], "config.json")
        if os.path.exists(path):
            with open(path) as f:
                saved = json.load(f)
    for name in _EXPLORATION_FIELDS:
        if getattr(args, name) is not None:
            continue
        if saved is not None:
            setattr(args, name, saved.get(name))
        elif name in WALKER_DEFAULTS[args.walker]:
            setattr(args, name, WALKER_DEFAULTS[args.walker][name])


def _check(parser: argparse.ArgumentParser, args: argparse.Namespace, task: str) -> None:
    d = DOMAIN_DEFAULTS[task]
    if args.levels is None:
        args.levels = 1 if args.method == "rnd" else 4
    if args.episodes is None:
        args.episodes = d["episodes"]
    if args.rnd_phase is None:
        args.rnd_phase = d["rnd_phase"]
    if args.out is None:
        args.out = os.path.join("runs", task, f"{args.walker}_{args.method}")
    _exploration_defaults(args)
    if args.pretrain is None:
        args.pretrain = d["pretrain"]
    if args.levels < 1:
        parser.error(f"--levels must be >= 1, got {args.levels}")
    if args.method == "rnd" and args.levels != 1:
        parser.error(f"--levels must be 1 for --method rnd (the flat baseline), got {args.levels}")
    if args.horizon < 1:
        parser.error(f"--horizon (H) must be >= 1, got {args.horizon}")
    if args.noise is not None and (len(args.noise) not in (1, args.levels) or min(args.noise) < 0):
        parser.error(f"--noise needs 1 or {args.levels} (one per level) values >= 0, got {args.noise}")
    if args.random_action_prob is not None and not 0.0 <= args.random_action_prob <= 1.0:
        parser.error(f"--random-action-prob must be in [0, 1], got {args.random_action_prob}")
    for name in ("episodes", "steps", "pretrain", "eval_every", "test_episodes", "batch_size", "updates", "rnd_phase"):
        v, low = getattr(args, name), 0 if name in ("episodes", "steps", "pretrain") else 1
        if v is not None and v < low:
            parser.error(f"--{name.replace('_', '-')} must be >= {low}, got {v}")
    if args.checkpoint_every < 0:
        parser.error(f"--checkpoint-every must be >= 0, got {args.checkpoint_every}")
    if not 0.0 <= args.tau <= 1.0:
        parser.error(f"--tau must be in [0, 1], got {args.tau}")
    if args.point_speed is not None and args.walker != "point":
        parser.error(f"--point-speed is for --walker point only, got --walker {args.walker}")
    if args.point_speed is not None and not (math.isfinite(args.point_speed) and args.point_speed > 0):
        parser.error(f"--point-speed must be a number of metres > 0, got {args.point_speed}")
    if task == "maze":
        try:
            with open(args.layout) as f:
                args.layout_grid = f.read()
            _make_env(task, args, seed=0)  # refuses a bad grid before anything is written
        except OSError as e:
            parser.error(f"--layout: cannot read {args.layout}: {e.strerror}")
        except ValueError as e:
            parser.error(f"--layout {args.layout}: {e}")
    if args.learn_threads < 1:
        parser.error(f"--learn-threads must be >= 1, got {args.learn_threads}")
    try:
        device = torch.device(args.device)
    except (RuntimeError, TypeError):
        parser.error(f"--device must be a torch device such as cpu, cuda or cuda:0, got {args.device!r}")
    if device.type == "cuda" and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: no CUDA device is available here; use --device cpu")


def run_config(task: str, args: argparse.Namespace, seed: int) -> dict:
    keys = ("method", "walker", "levels", "horizon", "episodes", "steps", "eval_every", "test_episodes",
            "batch_size", "updates", "tau", "rnd_phase", "noise", "random_action_prob", "pretrain", "subgoal_velocity", "rooms", "point_speed",
            "layout", "layout_grid")
    # getattr with a default: a run folder's config.json from before a field existed rebuilds as well
    return {"task": task, "seed": seed, **{k: getattr(args, k, None) for k in keys}}


def _make_env(task: str, args: argparse.Namespace, seed: int):
    """The dm_control environment of a run: a built-in task, or ``maze``'s grid (``args.layout_grid``)."""
    task_kwargs = {"random": seed}
    if getattr(args, "subgoal_velocity", None) is not None:
        task_kwargs["subgoal_velocity"] = args.subgoal_velocity == "on"
    if getattr(args, "rooms", None) is not None:
        task_kwargs["rooms"] = args.rooms
    if getattr(args, "point_speed", None) is not None:
        task_kwargs["speed"] = args.point_speed
    if task == "maze":
        return hacx_envs.make_task(args.walker, args.layout_grid, **task_kwargs)
    return hacx_envs.load(args.walker, task, task_kwargs=task_kwargs)


def build_run(task: str, args: argparse.Namespace, seed: int, run_dir: str) -> Trainer:
    """Compose the components of one run (one seed)."""
    env = GoalEnv(_make_env(task, args, seed))
    torch.manual_seed(seed)
    # A one-level agent's only level runs the whole episode: its H is the episode's action
    # limit (as in the flat baseline of the HAC code), not the per-level H of a hierarchy.
    horizon = args.horizon if args.levels > 1 else env.hierarchy_spec.max_actions
    overrides = {"tau": args.tau}
    # getattr: a namespace rebuilt from an older config.json may lack these fields
    noise, random_prob = getattr(args, "noise", None), getattr(args, "random_action_prob", None)
    pretrain = getattr(args, "pretrain", None)
    if noise is not None:
        overrides["noise"] = noise[0] if len(noise) == 1 else list(noise)
    if random_prob is not None:
        overrides["random_action_prob"] = random_prob
    hierarchy = Hierarchy(preset(args.method, levels=args.levels, horizon=horizon, **overrides), env.hierarchy_spec)
    rnd = None
    if hierarchy.config.explores:
        eg = env.hierarchy_spec.end_goal
        rnd = RNDCurriculum(input_low=eg.low, input_high=eg.high, phase_episodes=args.rnd_phase, seed=seed)
    cfg = TrainerConfig(
        episodes=args.episodes, max_steps=args.steps, pretrain_episodes=DOMAIN_DEFAULTS[task]["pretrain"] if pretrain is None else pretrain,
        updates=args.updates, batch_size=args.batch_size, eval_every=args.eval_every,
        test_episodes=args.test_episodes, checkpoint_every=args.checkpoint_every, seed=seed,
        progress=not args.no_progress, device=getattr(args, "device", "cpu"),
        learn_threads=getattr(args, "learn_threads", TrainerConfig.learn_threads),
    )
    return Trainer(env, hierarchy, cfg, run_dir=run_dir, rnd=rnd, run_config=run_config(task, args, seed))


def rebuild_run(run_dir: str) -> Trainer:
    """The trainer of a saved run folder, composed from its ``config.json`` (call ``load_checkpoint`` next).

    Fields a folder's ``config.json`` predates take their defaults.
    """
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    args = types.SimpleNamespace(**cfg, checkpoint_every=0, no_progress=True)
    return build_run(cfg["task"], args, cfg["seed"], run_dir)


def _claim(parser: argparse.ArgumentParser, run_dir: str, config: dict, resume: bool) -> None:
    """Refuse a folder that holds another run; nothing is written before this check."""
    path = os.path.join(run_dir, "config.json")
    if not os.path.exists(path):
        if resume:
            parser.error(f"--resume: {run_dir} holds no run to resume")
        if os.path.isdir(run_dir) and os.listdir(run_dir):
            parser.error(f"--out: {run_dir} is not empty and holds no run of this project; pick another folder")
        return
    with open(path) as f:
        old = json.load(f)
    if not resume:
        parser.error(f"--out: {run_dir} already holds a run ({old.get('method')}, seed {old.get('seed')}); "
                     "pass --resume to continue it or choose another folder")
    fixed = ("task", "method", "walker", "levels", "horizon", "seed", "tau", "rnd_phase", "batch_size", "updates",
             "noise", "random_action_prob", "pretrain", "subgoal_velocity", "rooms", "point_speed", "layout_grid")
    # fields added after a run was made (absent from its config.json) are not compared
    changed = {k: (old.get(k), config[k]) for k in fixed if k in old and old[k] != config[k]}
    if changed:
        parser.error(f"--resume: {run_dir} holds another run; differing fields (old, new): {changed}")


def main(task: str, argv: Sequence[str] | None = None) -> list[str]:
    """Parse the command line, train every seed, optionally plot; returns the run folders."""
    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # no INFO line per replay storage
    parser = build_parser(task)
    args = parser.parse_args(argv)
    _check(parser, args, task)
    dirs = run_dirs(args)
    for seed, run_dir in zip(args.seed, dirs):
        _claim(parser, run_dir, run_config(task, args, seed), args.resume)
    for seed, run_dir in zip(args.seed, dirs):
        trainer = build_run(task, args, seed, run_dir)
        if args.resume and trainer.load_checkpoint():
            print(f"resumed {run_dir} at episode {trainer.episode}", file=sys.stderr)
        trainer.train()
    if args.plot:
        from hacx_torchrl.figures import plot_learning_curves, plot_rnd_maps

        plot_learning_curves(dirs, os.path.join(args.out, "learning_curves.png"))
        for run_dir in dirs:
            plot_rnd_maps(run_dir, os.path.join(run_dir, "rnd_maps.png"))
    return dirs
