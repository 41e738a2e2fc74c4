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
import sys
import tomllib
from typing import Sequence

from hacx_torchrl.run_config import ConfigError, RunConfig

__all__ = ["LEARN_THREADS", "OneLineParser", "build_parser", "check_output_file", "configs_from_args", "main",
           "make_env", "run_dirs"]

LEARN_THREADS = 1  # TrainerConfig.learn_threads' default (hacx_torchrl.trainer imports torch; a test compares them)
_EXPLORATION_FIELDS = ("noise", "random_action_prob", "pretrain", "preact_l2", "target_margin")
# The settings --help lists (the task's own among them: --rooms, --layout); every other RunConfig field is
# set by --set NAME=VALUE or an experiment file (--config), and listed by --help-settings. Their --flag
# forms stay accepted, so the committed commands and the sweep grids' flags run as they did.
EVERYDAY = ("method", "walker", "levels", "episodes", "steps", "point_speed", "rooms", "layout", "collect")


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, without the usage block (``--help`` has it)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


class RecipeParser(OneLineParser):
    """A recipe's parser: ``--config FILE[:GRID]`` and ``--set NAME=VALUE`` become the flags they stand for.

    ``--config``: a grid of an experiment file (``configs/*.toml``, the sweep's format): its ``flags``
    come first, so flags given on the command line override them; its task must be this recipe's,
    and its walker and (single) method apply unless ``--walker`` / ``--method`` are given.
    ``--set name=value``: one :class:`RunConfig` field (several values comma-separated), as its
    ``--name value`` flag would set it; a later one wins, as for flags.
    """

    def __init__(self, *args, settings: dict[str, dataclasses.Field], task: str, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.settings, self.task = settings, task

    def parse_known_args(self, args=None, namespace=None):
        args = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(self._expand(args), namespace)

    def _expand(self, args: list[str]) -> list[str]:
        out, front = [], []
        it = iter(args)
        for a in it:
            name, eq, value = a.partition("=")
            if name in ("--set", "--config"):
                value = value if eq else next(it, None)
                if value is None:
                    self.error(f"{name}: expected {'NAME=VALUE' if name == '--set' else 'FILE[:GRID]'}")
                if name == "--set":
                    out += self._setting(value)
                else:
                    front += self._grid(value, given={t.partition("=")[0] for t in args})
            else:
                out.append(a)
        return front + out

    def _setting(self, item: str) -> list[str]:
        name, eq, value = item.partition("=")
        f = self.settings.get(name.strip().replace("-", "_"))
        if not eq or f is None:
            self.error(f"--set: {item!r} is not NAME=VALUE with NAME one of {', '.join(sorted(self.settings))}")
        flag = "--" + f.name.replace("_", "-")
        return [flag, *value.split(",")] if f.metadata.get("nargs") else [flag, value]

    def _grid(self, spec: str, given: set[str]) -> list[str]:
        path, _, name = spec.partition(":")
        try:
            with open(path, "rb") as fh:
                grids = tomllib.load(fh)
        except OSError as e:
            self.error(f"--config: cannot read {path}: {e.strerror}")
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            self.error(f"--config: {path} is not TOML ({e})")
        names = [k for k, v in grids.items() if isinstance(v, dict)]
        if not name and len(names) == 1:
            name = names[0]
        grid = grids.get(name)
        if not isinstance(grid, dict):
            self.error(f"--config {path}: name a grid as FILE:GRID, one of {', '.join(names) or '(none)'}")
        tasks, methods, flags = grid.get("tasks", []), grid.get("methods", []), grid.get("flags", [])
        if not all(isinstance(v, str) for v in [*tasks, *methods, *flags]):
            self.error(f"--config {path}:{name}: tasks, methods and flags are lists of strings")
        mine = [t for t in tasks if t.partition("/")[2] == self.task]
        if not mine:
            self.error(f"--config {path}:{name}: its tasks {tasks} are not this recipe's ({self.task})")
        front = list(flags)
        if "--walker" not in given and len(mine) == 1:
            front += ["--walker", mine[0].partition("/")[0]]
        if "--method" not in given:
            if len(methods) != 1:
                self.error(f"--config {path}:{name}: choose --method among its methods {methods}")
            front += ["--method", methods[0]]
        return front


def build_parser(task: str) -> argparse.ArgumentParser:
    """The recipe's flags: one per :class:`RunConfig` field (help and defaults from it), then the launch options."""
    fields = [f for f in dataclasses.fields(RunConfig)
              if f.metadata.get("cli") is not False and task in f.metadata.get("tasks", (task,))]
    others = {f.name: f for f in fields if f.name not in EVERYDAY}
    p = RecipeParser(
        prog=f"recipes/{task}.py",
        description=f"Train HACx or a baseline on the {task} domain (the paper's defaults, HAC's where it is silent).",
        epilog="Every other setting: --set NAME=VALUE (repeatable) or an experiment file's grid (--config); "
               "--help-settings lists them with their defaults.",
        settings=others, task=task,
    )
    for f in fields:
        meta = f.metadata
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
        if f.name in others:
            kw["help"] = argparse.SUPPRESS  # set through --set / --config; the flag still works
        p.add_argument("--" + f.name.replace("_", "-"), **kw)
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=None,
                   help="any other setting (several values comma-separated, e.g. subgoal_range=4,40,450)")
    p.add_argument("--config", metavar="FILE[:GRID]", default=None,
                   help="the settings of an experiment file's grid (configs/*.toml); flags given here override them")
    p.add_argument("--help-settings", action=_SettingsHelp, settings=others,
                   help="list every other setting with its default, and exit")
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


class _SettingsHelp(argparse.Action):
    def __init__(self, option_strings, dest, settings, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)
        self.settings = settings

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        lines = []
        for name, f in self.settings.items():
            default = f.metadata.get("task_default", f.default)
            lines.append(f"  {name} (default: {default}): {f.metadata['help']}")
        print("settings for --set NAME=VALUE (or --name VALUE):\n" + "\n".join(lines))
        parser.exit(0)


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
