"""The recipes' runs: compose env, hierarchy, RND and trainer for one paper domain.

Each ``recipes/<domain>.py`` calls :func:`main` (:func:`hacx_torchrl.cli.main`) with its task
name: it parses and checks the flags without torch (:mod:`hacx_torchrl.cli`, generated from
:class:`~hacx_torchrl.run_config.RunConfig`; ``config.json`` is its serialisation), then
:func:`launch` trains. Nothing here is algorithm code, only composition and input checking.
Bad input exits with code 2 and one line naming the field, before anything is written.
"""

from __future__ import annotations

import argparse
import errno
import fcntl
import json
import logging
import os
import signal
import sys
import threading

import torch

from hacx_torchrl.checkpoint import RESUMABLE_FIELDS, CheckpointError, intact, latest_checkpoint, verify
# the parser and the bad-input checks (no torch there), here too for the callers of experiment.build_parser etc.
from hacx_torchrl.cli import OneLineParser, build_parser, check_output_file, configs_from_args, main, make_env, run_dirs
from hacx_torchrl.defaults import DOMAIN_DEFAULTS, MAP_RESOLUTION, PREACT_L2, TARGET_MARGIN, WALKER_DEFAULTS
from hacx_torchrl.goal_env import GoalEnv
from hacx_torchrl.hierarchy import PRESETS, Hierarchy, preset
from hacx_torchrl.rnd import RNDCurriculum
from hacx_torchrl.run_config import METHODS, ConfigError, RunConfig
from hacx_torchrl.trainer import Trainer, TrainerConfig
from hacx_torchrl.variants import CountNovelty, RandomExplore, Returns, RouteImitation

__all__ = ["DOMAIN_DEFAULTS", "OneLineParser", "WALKER_DEFAULTS", "build_parser", "build_run", "check_output_file", "configs_from_args",
           "launch", "main", "open_run", "rebuild_run"]

_RESUMABLE_FIELDS = RESUMABLE_FIELDS  # may change when a run is resumed; the checkpoint compares the others too
_LOCK = "run.lock"  # flock'ed by the run writing the folder, for its whole life (released when it dies)
_OWN_FILES = ("config.json.tmp", _LOCK)  # what a run killed before its config.json leaves
# the folders of a run (checked for links, as the run folder's own entries are)
_OWN_DIRS = ("checkpoint", "checkpoint.prev", "checkpoint.tmp", "checkpoint.trash", "checkpoint.old", "maps")
_held: list[int] = []  # this process's run-folder locks


def build_run(config: RunConfig, run_dir: str, *, progress: bool = True, device: str = "cpu",
              learn_threads: int = TrainerConfig.learn_threads,
              learn_processes: int = TrainerConfig.learn_processes) -> Trainer:
    """Compose the components of one run (one seed) from its resolved config; writes nothing."""
    env = GoalEnv(make_env(config))
    torch.manual_seed(config.seed)
    # A one-level agent's only level runs the whole episode: its H is the episode's action
    # limit (as in the flat baseline of the HAC code), not the per-level H of a hierarchy.
    horizon = config.horizon if config.levels > 1 else env.hierarchy_spec.max_actions
    if config.top_horizon is not None:
        horizon = [config.horizon] * (config.levels - 1) + [config.top_horizon]
    overrides = {"tau": config.tau, "explore_critic": config.explore_critic, "input_scale": config.input_scale,
                 "goal_input": config.goal_input, "subgoal_range": config.subgoal_range,
                 "penalty_goals": config.penalty_goals}
    if config.noise is not None:
        overrides["noise"] = config.noise[0] if len(config.noise) == 1 else list(config.noise)
    if config.random_action_prob is not None:
        overrides["random_action_prob"] = config.random_action_prob
    hierarchy = Hierarchy(preset(config.preset, levels=config.levels, horizon=horizon, **overrides), env.hierarchy_spec)
    rnd = None
    if hierarchy.config.explores:
        eg = env.hierarchy_spec.end_goal
        if config.novelty == "count":
            rnd = CountNovelty(input_low=eg.low, input_high=eg.high, cell=MAP_RESOLUTION,
                               phase_episodes=config.rnd_phase, seed=config.seed)
        else:
            rnd = RNDCurriculum(input_low=eg.low, input_high=eg.high, phase_episodes=config.rnd_phase,
                                update_steps=config.rnd_update_steps, epsilon=config.rnd_epsilon, seed=config.seed)
    cfg = TrainerConfig(
        episodes=config.episodes, max_steps=config.steps, pretrain_episodes=config.pretrain, updates=config.updates,
        batch_size=config.batch_size, eval_every=config.eval_every, test_episodes=config.test_episodes,
        checkpoint_every=config.checkpoint_every, seed=config.seed, progress=progress,
        device=device, learn_threads=learn_threads, learn_processes=learn_processes,
        explore_reward=config.explore_reward, collect=config.collect,
        preact_l2=PREACT_L2 if config.preact_l2 is None else config.preact_l2,
        target_margin=TARGET_MARGIN if config.target_margin is None else config.target_margin,
    )
    return Trainer(env, hierarchy, cfg, run_dir=run_dir, rnd=rnd, run_config=config.to_dict(),
                   extensions=variants(config, hierarchy))


def variants(config: RunConfig, hierarchy: Hierarchy) -> list:
    """The extensions a run's settings attach to the core (``hacx_torchrl.variants``)."""
    options = METHODS[config.method][2] if config.method in METHODS else {}  # a named method's own
    out = []
    if config.explore_return:  # pi_e's returns where there is pi_e; without it, the goal return's graph only
        out.append(Returns(**{"lookahead": config.explore_return, "patience": config.return_patience,
                              "shrink": config.return_shrink == "on", "explore": hierarchy.config.explores,
                              "goal": config.goal_return == "on", **options.get("returns", {})}))
    if "random_explore" in options:  # after the returns: their subgoals come first
        out.append(RandomExplore())
    if config.route_imitation:
        out.append(RouteImitation(weight=config.route_imitation, rows=config.route_rows))
    return out


def rebuild_run(run_dir: str) -> Trainer:
    """The trainer of a saved run folder, composed from its ``config.json`` (call ``load_checkpoint`` next).

    Reads only. Fields a folder's ``config.json`` predates take the values they had then;
    a missing or corrupt ``config.json`` raises :class:`~hacx_torchrl.run_config.ConfigError`.
    """
    config = RunConfig.load(os.path.join(run_dir, "config.json")).resolved(walker_defaults=False)
    return build_run(config, run_dir, progress=False)


def open_run(parser: argparse.ArgumentParser, run_dir: str) -> Trainer:
    """A saved run with its checkpoint loaded, for inspection (diagnose, video); reads only, exits 2 on a bad folder."""
    if not os.path.isdir(run_dir):
        parser.error(f"run: {run_dir} is not a folder")
    try:
        trainer = rebuild_run(run_dir)
        if not trainer.load_checkpoint():
            parser.error(f"run: {run_dir} has no checkpoint yet")
    except (ConfigError, CheckpointError) as e:
        parser.error(f"run: {e}")
    return trainer


def _claim(parser: argparse.ArgumentParser, run_dir: str, config: RunConfig, resume: bool,
           checkpoint: bool = True) -> None:
    """Refuse a folder that holds another run, or a bad ``--out``; nothing is written before this check.

    ``checkpoint``: also check the checkpoint against the log (done under the folder's lock).
    """
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        parser.error(f"--out: {run_dir} is a file, not a folder")
    parent = run_dir
    while not os.path.exists(parent):
        parent = os.path.dirname(os.path.abspath(parent))
    if not os.path.isdir(parent) or not os.access(parent, os.W_OK | os.X_OK):
        parser.error(f"--out: {run_dir} cannot be created or written ({parent} is not a writable folder)")
    _refuse_links(parser, run_dir)
    path = os.path.join(run_dir, "config.json")
    if not os.path.exists(path):
        if resume and not os.path.isdir(run_dir):
            parser.error(f"--resume: {run_dir} holds no run to resume")
        if os.path.isdir(run_dir) and set(os.listdir(run_dir)) - set(_OWN_FILES):
            parser.error(f"--out: {run_dir} is not empty and holds no run of this project; pick another folder")
        return  # a new run, or one killed before its config.json (--resume starts it again)
    try:
        with open(path) as f:
            old = json.load(f)
        RunConfig.load(path)
    except (ValueError, OSError) as e:
        parser.error(f"--out: {e}")
    if not resume:
        parser.error(f"--out: {run_dir} already holds a run ({old.get('method')}, seed {old.get('seed')}); "
                     "pass --resume to continue it or choose another folder")
    new = config.to_dict()
    # fields added after a run was made (absent from its config.json) are not compared
    changed = {k: (old[k], new[k]) for k in new if k not in _RESUMABLE_FIELDS and k in old and old[k] != new[k]}
    if changed:
        parser.error(f"--resume: {run_dir} holds another run; differing fields (old, new): {changed}")
    if not checkpoint:
        return
    try:
        ckpt = latest_checkpoint(run_dir)
        if ckpt is not None:
            rows = verify(ckpt).get("log_rows", 0)
            log = os.path.join(run_dir, "log.csv")
            have = _csv_rows(log)
            if have < rows:
                raise CheckpointError(f"{log} has {have} rows, its checkpoint {ckpt} counts {rows}")
    except CheckpointError as e:
        parser.error(f"--resume: {e}")


def _refuse_links(parser: argparse.ArgumentParser, run_dir: str) -> None:
    """Exit 2 if the run folder's own files or folders are links: its writes must not land outside it."""
    if not os.path.isdir(run_dir):
        return
    for name in sorted(os.listdir(run_dir)):
        path = os.path.join(run_dir, name)
        if os.path.islink(path):
            parser.error(f"--out: {path} is a symbolic link; a run folder holds only its own files (remove the link)")
        if name in _OWN_DIRS and os.path.isdir(path):
            for root, dirs, files in os.walk(path):
                for n in sorted(dirs + files):
                    if os.path.islink(os.path.join(root, n)):
                        parser.error(f"--out: {os.path.join(root, n)} is a symbolic link; a run folder holds "
                                     "only its own files (remove the link)")


def _lock(parser: argparse.ArgumentParser, run_dir: str) -> None:
    """Hold ``run_dir``'s lock until :func:`main` returns; exit 2 naming the holder if another process has it.

    An OS lock (flock): the kernel releases it when its holder dies, so a killed run's folder is
    never locked out; processes forked by the run drop their copy (:func:`_forget_locks`).
    """
    os.makedirs(run_dir, exist_ok=True)
    fd = os.open(os.path.join(run_dir, _LOCK), os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _lock_holder(fd)
        os.close(fd)
        parser.error(f"--out: {run_dir} is in use by another run ({holder}); wait for it to end, or stop it first")
    _held.append(fd)


def _lock_holder(fd: int) -> str:
    ino = os.fstat(fd).st_ino
    try:  # Linux: "1: FLOCK  ADVISORY  WRITE <pid> <major>:<minor>:<inode> 0 EOF"
        with open("/proc/locks") as f:
            for line in f:
                parts = line.split()
                if "FLOCK" in parts and len(parts) >= 4 and parts[-3].endswith(f":{ino}"):
                    return f"pid {parts[-4]}"
    except OSError:
        pass
    return "another process"


def _release_locks() -> None:
    while _held:
        os.close(_held.pop())


def _forget_locks() -> None:
    # In a process forked by the run (collector, learner): its copies of the lock would keep the
    # folder locked after the run died; closing them releases nothing while the run lives.
    while _held:
        os.close(_held.pop())
    if signal.getsignal(signal.SIGTERM) is _terminated:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


os.register_at_fork(after_in_child=_forget_locks)


class _Stopped(KeyboardInterrupt):
    """SIGTERM, raised where the run is (as Ctrl-C raises KeyboardInterrupt): the run stops as Ctrl-C stops it."""


def _terminated(signum, frame):
    raise _Stopped(signum)


def _csv_rows(path: str) -> int:
    import pandas as pd

    try:
        return len(pd.read_csv(path))
    except (FileNotFoundError, pd.errors.EmptyDataError):
        return 0
    except (pd.errors.ParserError, UnicodeDecodeError) as e:  # the logger would read it as holding no rows
        kind = "not UTF-8 text" if isinstance(e, UnicodeDecodeError) else "a line of more fields than its header"
        raise CheckpointError(f"{path} is damaged ({kind}): its rows are the run's record, so its checkpoint is not "
                              "resumed without them; restore log.csv, or start a new run") from None


def summary(trainer: Trainer) -> str:
    """One line at the end of a run: where it stopped, its last test, where its files are."""
    log = trainer.logger.read()
    ev = log[log["kind"] == "eval"]
    last = ev.iloc[-1] if len(ev) else None
    test = "no test yet" if last is None else (
        f"test success {last['success']:.2f}, closest distance {last['closest_distance']:.2f}")
    files = sorted(f + ("/" if os.path.isdir(os.path.join(trainer.run_dir, f)) else "")
                   for f in os.listdir(trainer.run_dir) if f != _LOCK and not f.endswith(".tmp"))
    return f"{trainer.run_dir}: {trainer.episode} episodes, {trainer.total_steps} steps, {test}; files: {', '.join(files)}"


def budget_warnings(config: RunConfig, explores: bool) -> list[str]:
    """What a new user would not notice: a budget in which nothing is learned, or no RND phase ends.

    Examples:
        >>> cfg = RunConfig(task="reacher", walker="point", episodes=12).resolved()
        >>> for line in budget_warnings(cfg, explores=True):
        ...     print(line)
        warning: --episodes 12 <= --pretrain 25: every episode is pre-training, nothing is learned
        warning: --episodes 12 < --rnd-phase 20: no RND phase ends, so pi_e's reward never changes and no RND maps are written
        >>> budget_warnings(RunConfig(task="reacher", walker="point", episodes=100).resolved(), explores=True)
        []
    """
    out = []
    if config.episodes is not None and config.episodes <= config.pretrain:
        out.append(f"warning: --episodes {config.episodes} <= --pretrain {config.pretrain}: every episode is "
                   "pre-training, nothing is learned")
    if explores and config.episodes is not None and config.episodes < config.rnd_phase:
        out.append(f"warning: --episodes {config.episodes} < --rnd-phase {config.rnd_phase}: no RND phase ends, "
                   "so pi_e's reward never changes and no RND maps are written")
    return out


def launch(parser: argparse.ArgumentParser, args: argparse.Namespace, configs: list[RunConfig]) -> list[str]:
    """Train every seed of checked arguments (:func:`main` parses them), optionally plot; returns the run folders."""
    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # no INFO line per replay storage
    dirs = run_dirs(args)
    on_main_thread = threading.current_thread() is threading.main_thread()  # signal handlers: the main thread's
    previous = signal.signal(signal.SIGTERM, _terminated) if on_main_thread else None
    # Ctrl-C is a KeyboardInterrupt whatever the embedding process made of SIGINT (Ray's driver, for one,
    # replaces the handler; a process forked from it inherits that): a run stops the same way everywhere
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler) if on_main_thread else None
    try:
        for config, run_dir in zip(configs, dirs):
            # reads only: a folder refused for what it is gets no lock file
            _claim(parser, run_dir, config, args.resume, checkpoint=False)
            _lock(parser, run_dir)
            _claim(parser, run_dir, config, args.resume)  # again, now that no other run can change it
        for config, run_dir in zip(configs, dirs):
            _train(parser, args, config, run_dir)
    finally:
        _release_locks()
        if on_main_thread:
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGINT, previous_int)
    if args.plot:
        from hacx_torchrl.figures import plot_learning_curves, plot_rnd_maps

        written = [os.path.join(args.out, "learning_curves.png")]
        plot_learning_curves(dirs, written[0])
        for run_dir in dirs:
            if plot_rnd_maps(run_dir, os.path.join(run_dir, "rnd_maps.png")) is not None:  # None: no phase ended
                written.append(os.path.join(run_dir, "rnd_maps.png"))
        print(f"plots: {', '.join(written)}", flush=True)
    return dirs


def _train(parser: argparse.ArgumentParser, args: argparse.Namespace, config: RunConfig, run_dir: str) -> None:
    """Train one seed; a signal or a full disk ends it in one line, leaving a folder that resumes."""
    trainer = None
    try:
        trainer = build_run(config, run_dir, progress=not args.no_progress, device=args.device,
                            learn_threads=args.learn_threads, learn_processes=args.learn_processes)
        if args.resume:
            try:
                resumed = trainer.load_checkpoint()
            except CheckpointError as e:
                parser.error(f"--resume: {e}")
            where = f"at episode {trainer.episode}" if resumed else "from the start (no checkpoint yet)"
            print(f"resumed {run_dir} {where}", file=sys.stderr)
        trainer.logger.write_config()  # first: a folder with anything in it is recognisably a run's
        for line in budget_warnings(config, PRESETS[config.preset]["exploration"] == "top"):
            print(line, file=sys.stderr)  # after every check: bad input stays one line
        trainer.train()
    except KeyboardInterrupt as e:
        signum = e.args[0] if isinstance(e, _Stopped) else signal.SIGINT
        at = "" if trainer is None else f" at episode {trainer.episode}"
        print(f"{run_dir}: interrupted by {signal.Signals(signum).name}{at}; {intact(run_dir)}", file=sys.stderr)
        sys.exit(128 + signum)
    except OSError as e:
        if e.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        at = "" if trainer is None else f" at episode {trainer.episode}"
        print(f"{run_dir}: {os.strerror(e.errno)}{at}; {intact(run_dir)} once there is space", file=sys.stderr)
        sys.exit(1)
    print(summary(trainer), flush=True)
