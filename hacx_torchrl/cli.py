"""The recipes' command line without torch: the parser, the checks of bad input, :func:`main`.

The flags are generated from :class:`~hacx_torchrl.run_config.RunConfig` (one per seed;
``config.json`` is its serialisation). Nothing here imports torch, torchrl or the
environments at module level, so ``--help`` and bad input (exit 2, one line naming the
field, before anything is written) answer at once; :func:`main` imports
:mod:`hacx_torchrl.experiment` (the components of a run) only once the arguments are good.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from typing import Sequence

from hacx_torchrl.run_config import ConfigError, RunConfig

__all__ = ["LEARN_THREADS", "OneLineParser", "build_parser", "check_output_file", "configs_from_args", "main",
           "make_env", "run_dirs"]

LEARN_THREADS = 1  # TrainerConfig.learn_threads' default (hacx_torchrl.trainer imports torch; a test compares them)
_EXPLORATION_FIELDS = ("noise", "random_action_prob", "pretrain", "preact_l2", "target_margin")


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, without the usage block (``--help`` has it)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(task: str) -> argparse.ArgumentParser:
    """The recipe's flags: one per :class:`RunConfig` field (help and defaults from it), then the launch options."""
    p = OneLineParser(
        prog=f"recipes/{task}.py",
        description=f"Train HACx or a baseline on the {task} domain (the paper's defaults, HAC's where it is silent).",
    )
    for f in dataclasses.fields(RunConfig):
        meta = f.metadata
        if meta.get("cli") is False or task not in meta.get("tasks", (task,)):
            continue
        default = meta.get("task_default", f.default)
        kw = {"default": default, "help": meta["help"] + ("" if default is None else f" (default: {default})")}
        if meta.get("required"):
            kw.update(required=True, metavar=meta.get("metavar"))
        if "choices" in meta:
            kw["choices"] = list(meta["choices"])
        elif meta.get("kind") != "path":
            kw["type"] = int if f.type.startswith("int") else float
        if meta.get("nargs"):
            kw["nargs"] = meta["nargs"]
        p.add_argument("--" + f.name.replace("_", "-"), **kw)
    p.add_argument("--seed", type=int, nargs="+", default=[0], help="one or several seeds, each >= 0 (default: 0)")
    p.add_argument("--out", default=None, help="output folder (default: runs/<task>/<walker>_<method>; several seeds: "
                                              "<out>/seed_<n>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--plot", action="store_true", help="write learning-curve and RND-map plots at the end")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar (the end-of-run summary line stays)")
    # how the learning step runs, not what it learns: not part of the run's config.json
    p.add_argument("--device", default="cpu",
                   help="device of the learning step: networks, optimizers, replay sampling (default: cpu)")
    p.add_argument("--learn-threads", type=int, default=LEARN_THREADS,
                   help=f"threads for the levels' updates (default: {LEARN_THREADS})")
    p.add_argument("--learn-processes", type=int, default=None,
                   help="1 or 2: a second process for the levels' updates, the same updates bit for bit, without "
                        "the GIL (default: 2 when this process may use at least 2 CPUs (its CPU affinity), --device "
                        "is cpu and --learn-threads is 1, else 1; a sweep trial gets 2 only with --cpus-per-trial 2)")
    return p


def run_dirs(args: argparse.Namespace) -> list[str]:
    """One folder per seed: ``--out`` itself for one seed, ``--out/seed_<n>`` for several."""
    return [args.out if len(args.seed) == 1 else os.path.join(args.out, f"seed_{s}") for s in args.seed]


def configs_from_args(parser: argparse.ArgumentParser, args: argparse.Namespace, task: str) -> list[RunConfig]:
    """One resolved :class:`RunConfig` per seed; exits 2 (one line) on a bad value.

    Unset exploration flags come from the saved run on ``--resume`` (a run keeps the settings
    it was made with, also one made before the walker defaults existed: its ``None`` still
    means the preset's values), else from the walker's defaults. Imports torch only to check
    a ``--device`` other than ``cpu``, after every other check.
    """
    if len(set(args.seed)) != len(args.seed):
        parser.error(f"--seed: duplicate seeds in {args.seed}; give each seed once")
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(RunConfig) if hasattr(args, f.name)}
    given.pop("seed", None)
    for name in ("noise", "subgoal_range"):
        if given.get(name) is not None:
            given[name] = tuple(given[name])
    if task == "maze":
        try:
            with open(args.layout) as f:
                given["layout_grid"] = f.read()
        except OSError as e:
            parser.error(f"--layout: cannot read {args.layout}: {e.strerror}")
        except UnicodeDecodeError:
            parser.error(f"--layout: {args.layout} is not a text file (UTF-8): a maze is a text grid, docs/envs.md")
    try:
        first = RunConfig(task=task, seed=args.seed[0], **given)
        if args.out is None:
            args.out = os.path.join("runs", task, f"{first.walker}_{first.method}")
        configs = []
        for seed, run_dir in zip(args.seed, run_dirs(args)):
            cfg = dataclasses.replace(first, seed=seed)
            saved = _saved_config(run_dir) if args.resume else None
            if saved is not None:
                cfg = dataclasses.replace(cfg, **{n: getattr(saved, n) for n in _EXPLORATION_FIELDS
                                                  if getattr(cfg, n) is None})
            configs.append(cfg.resolved(walker_defaults=saved is None))
    except ConfigError as e:
        parser.error(str(e))
    if task == "maze":
        try:
            make_env(configs[0])  # refuses a bad grid before anything is written
        except ValueError as e:
            parser.error(f"--layout {args.layout}: {e}")
    if args.learn_threads < 1:
        parser.error(f"--learn-threads must be >= 1, got {args.learn_threads}")
    if args.learn_processes not in (None, 1, 2) or (args.learn_processes == 2 and args.learn_threads > 1):
        parser.error(f"--learn-processes must be 1 or 2 (2 only with --learn-threads 1), got {args.learn_processes}")
    if args.device == "cpu":  # the default, known without torch
        device_type = "cpu"
    else:
        import torch

        try:
            device_type = torch.device(args.device).type
        except (RuntimeError, TypeError):
            parser.error(f"--device must be a torch device such as cpu, cuda or cuda:0, got {args.device!r}")
        if device_type == "cuda" and not torch.cuda.is_available():
            parser.error(f"--device {args.device}: no CUDA device is available here; use --device cpu")
    if args.learn_processes == 2 and device_type != "cpu":
        parser.error(f"--learn-processes 2 needs --device cpu (shared memory is CPU memory), got {args.device!r}")
    if args.learn_processes is None:  # bit-identical either way, so not in config.json: a resume may differ
        args.learn_processes = 2 if device_type == "cpu" and args.learn_threads == 1 and _usable_cpus() >= 2 else 1
    return configs


def _usable_cpus() -> int:
    # the CPUs this process may run on (taskset, cgroup cpusets), not the machine's; Ray does not
    # pin a trial, so the sweep passes --learn-processes itself (tools.sweep.launch_flags)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _saved_config(run_dir: str) -> RunConfig | None:
    path = os.path.join(run_dir, "config.json")
    return RunConfig.load(path) if os.path.exists(path) else None


def make_env(config: RunConfig):
    """The dm_control environment of a run: a built-in task, or ``maze``'s grid (``config.layout_grid``)."""
    import hacx_envs  # dm_control and MuJoCo: not for --help

    task_kwargs = {"random": config.seed}
    if config.subgoal_velocity is not None:
        task_kwargs["subgoal_velocity"] = config.subgoal_velocity == "on"
    if config.rooms is not None:
        task_kwargs["rooms"] = config.rooms
    if config.point_speed is not None:
        task_kwargs["speed"] = config.point_speed
    if config.task == "maze":
        return hacx_envs.make_task(config.walker, config.layout_grid, **task_kwargs)
    return hacx_envs.load(config.walker, config.task, task_kwargs=task_kwargs)


def check_output_file(parser: argparse.ArgumentParser, path: str, flag: str = "--out") -> None:
    """Exit 2 unless ``path`` can be written as a file: its folder exists and is writable, it is not a folder."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        parser.error(f"{flag}: {path} is a folder; give a file path")
    if not os.path.isdir(folder) or not os.access(folder, os.W_OK | os.X_OK):
        parser.error(f"{flag}: the folder of {path} does not exist or is not writable")


def main(task: str, argv: Sequence[str] | None = None) -> list[str]:
    """Parse the command line, train every seed, optionally plot; returns the run folders.

    What a recipe runs (``recipes/<domain>.py``, also as ``hacx_torchrl.experiment.main``): the
    arguments are parsed and checked first, then :func:`hacx_torchrl.experiment.launch` trains.
    """
    parser = build_parser(task)
    args = parser.parse_args(argv)
    configs = configs_from_args(parser, args, task)
    from hacx_torchrl.experiment import launch  # torch, torchrl and the environments: from here on

    return launch(parser, args, configs)
