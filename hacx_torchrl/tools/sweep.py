"""Seed sweeps on Ray: a grid of tasks x methods x seeds, each trial one recipe run in its own process.

A trial is the command line a researcher would type,
``python recipes/<task>.py --walker W --method M --seed N --out OUT/<group>/<method>/seed_<n>
[--resume] --no-progress FLAGS`` (``<group>`` is ``<walker>_<task>`` unless a grid names
it), run as a subprocess of a Ray task that holds one CPU. Nothing here knows the
algorithm: the trial's flags go to the recipe unchanged and the recipe checks them.

A trial's state is read from its run folder: a ``DONE`` marker (written by the sweep
after the recipe exited 0; it records the flags the trial finished with) means finished,
and the trial is skipped when the flags are the same; a ``config.json`` without it means
started, and the trial runs again with ``--resume`` (from its last checkpoint); otherwise
it is new. A trial's output goes to ``OUT/<group>/<method>/seed_<n>.log``. A trial that
fails is reported at the end and does not stop the others; Ctrl-C stops the recipes
(SIGINT, then SIGKILL after a grace period) and leaves every trial resumable.

``ray`` is imported only to run trials (the optional dependency ``hacx_torchrl[sweep]``).
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import dataclasses
import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from typing import Callable, Iterable, Sequence

__all__ = ["DONE", "Trial", "Board", "build_parser", "parse", "plan", "state", "latest", "run_trial", "start_ray", "run",
           "write_summary", "main"]

DONE = "DONE"
#: Flags each trial gets from the sweep; a grid's or the command line's flags may not set them.
SWEEP_FLAGS = ("--walker", "--method", "--seed", "--out", "--resume")
_GRID_KEYS = {"tasks", "methods", "seeds", "flags", "group"}
_STOP_GRACE = 10.0  # seconds a recipe gets after SIGINT to exit before SIGKILL
_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository: hacx_torchrl/tools/..


@dataclasses.dataclass(frozen=True)
class Trial:
    """One recipe run of a sweep: ``group/method/seed_<n>`` under the sweep's folder."""

    walker: str
    task: str
    method: str
    seed: int
    group: str
    run_dir: str
    flags: tuple[str, ...] = ()
    # how the trial runs, not what it learns (not compared with a finished trial's DONE): e.g.
    # the learner processes that fit its CPUs
    launch: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return f"{self.group}/{self.method}/seed_{self.seed}"

    @property
    def log_path(self) -> str:
        return self.run_dir + ".log"

    def command(self, recipes: str, *, resume: bool, python: str | None = None) -> list[str]:
        """The recipe's command line.

        Examples:
            >>> t = Trial("point", "reacher", "hac", 1, "point_reacher", "/r/point_reacher/hac/seed_1", ("--episodes", "5"))
            >>> " ".join(t.command("recipes", resume=True, python="python"))
            'python recipes/reacher.py --walker point --method hac --seed 1 --out /r/point_reacher/hac/seed_1 --resume --no-progress --episodes 5'
        """
        return [python or sys.executable, os.path.join(recipes, f"{self.task}.py"), "--walker", self.walker,
                "--method", self.method, "--seed", str(self.seed), "--out", self.run_dir,
                *(["--resume"] if resume else []), "--no-progress", *self.flags, *self.launch]


def launch_flags(flags: Sequence[str], cpus_per_trial: float) -> tuple[str, ...]:
    """``--learn-processes`` for a trial holding ``cpus_per_trial`` CPUs, unless its flags give it.

    The same updates bit for bit either way; a second learner process pays only on a second
    core of the trial's own (docs/benchmarks.md, "The levels' updates in a second process").

    Examples:
        >>> launch_flags(["--episodes", "5"], 1.0), launch_flags([], 2.0), launch_flags(["--learn-processes", "1"], 2)
        (('--learn-processes', '1'), ('--learn-processes', '2'), ())
    """
    if any(f == "--learn-processes" or f.startswith("--learn-processes=") for f in flags):
        return ()
    return ("--learn-processes", "2" if cpus_per_trial >= 2 else "1")


def plan(grids: Iterable[dict], out: str, cpus_per_trial: float = 1.0) -> list[Trial]:
    """The trials of grids (``tasks`` as (walker, task) pairs, ``methods``, ``seeds``, ``flags``, ``group``)."""
    trials = []
    for g in grids:
        for walker, task in g["tasks"]:
            group = g.get("group") or f"{walker}_{task}"
            for method in g["methods"]:
                for seed in g["seeds"]:
                    run_dir = os.path.join(out, group, method, f"seed_{seed}")
                    flags = tuple(g.get("flags", ()))
                    trials.append(Trial(walker, task, method, seed, group, run_dir, flags,
                                        launch_flags(flags, cpus_per_trial)))
    return trials


def state(trial: Trial) -> str:
    """``"done"`` (finished with these flags: skip), ``"resume"`` (a run is there) or ``"new"``."""
    try:
        with open(os.path.join(trial.run_dir, DONE)) as f:
            if tuple(json.load(f)["flags"]) == trial.flags:
                return "done"
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return "resume" if os.path.exists(os.path.join(trial.run_dir, "config.json")) else "new"


def latest(run_dir: str) -> dict:
    """A run's progress from its folder: training episodes done, budget, latest evaluation.

    Reads only the CSV's header and tail (the log grows by a row per episode).
    """
    info: dict = {"episodes": 0, "budget": None, "eval": None}
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            info["budget"] = json.load(f).get("episodes")
    except (OSError, ValueError):
        pass
    try:
        with open(os.path.join(run_dir, "log.csv"), "rb") as f:
            header = f.readline().decode()
            size = f.seek(0, os.SEEK_END)
            start = max(len(header), size - (1 << 16))
            f.seek(start)
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return info
    if start > len(header):
        lines = lines[1:]  # cut mid-line
    cols = next(csv.reader([header]), [])
    for row in csv.reader(lines):
        if len(row) != len(cols):
            continue  # a row being written, or the header being widened
        r = dict(zip(cols, row))
        try:
            if r.get("kind") == "train":
                info["episodes"] = int(float(r["episode"])) + 1
            elif r.get("kind") == "eval":
                info["eval"] = {k: float(r[k]) for k in ("episode", "success", "closest_distance")}
        except (KeyError, ValueError):
            continue
    return info


def _child_setup() -> None:  # runs in the recipe's process before exec
    # Ray's workers block SIGINT and SIGTERM; the recipe must see them (SIGINT: a clean KeyboardInterrupt).
    signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT, signal.SIGTERM])
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:  # Linux: the recipe dies with the worker that started it (a killed sweep leaves no orphan)
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _last_line(path: str, offset: int) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(offset)
            text = f.read().decode(errors="replace")
    except OSError:
        return ""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def failure(rc: int, trial: Trial, offset: int = 0) -> str:
    """Why a trial failed, in one line: its exit code and its output's last line, or the signal that killed it
    and how far its log got (a killed process's last output line is whatever it printed before, often a
    warning, not the cause).
    """
    if rc > 0:
        return f"exit code {rc}: {_last_line(trial.log_path, offset)}"
    progress = latest(trial.run_dir)
    budget = "" if progress["budget"] is None else f" of {progress['budget']}"
    last = progress["eval"]
    test = "" if not last else f", last evaluation at episode {int(last['episode'])}"
    return f"killed by {signal.Signals(-rc).name} after {progress['episodes']} training episodes{budget}{test}"


def run_trial(trial: Trial, recipes: str, report: Callable[[dict], None] | None = None, poll: float = 2.0) -> dict:
    """Run one trial to its end (blocking); returns its result (``status``: done, failed or interrupted).

    ``report`` gets the trial's progress (:func:`latest`, plus ``status`` and ``host``) every
    ``poll`` seconds and once at the end. An exception in the caller (Ray's cancel raises
    KeyboardInterrupt here) stops the recipe with SIGINT, then SIGKILL, and is re-raised.
    """
    report = report or (lambda info: None)
    host = socket.gethostname()
    resume = state(trial) == "resume"
    cmd = trial.command(recipes, resume=resume)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    env.setdefault("MUJOCO_GL", "egl")
    root = os.path.dirname(os.path.abspath(recipes))
    if os.path.isdir(os.path.join(root, "hacx_torchrl")):  # a source checkout: its package, not another install
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    os.makedirs(os.path.dirname(trial.log_path), exist_ok=True)
    try:
        os.remove(os.path.join(trial.run_dir, DONE))  # its flags changed: not finished until this attempt is
    except FileNotFoundError:
        pass
    with open(trial.log_path, "ab") as log:
        log.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} on {host}: {' '.join(cmd)}\n".encode())
        log.flush()
        offset = log.tell()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True, preexec_fn=_child_setup)
    result = {"name": trial.name, "host": host, "resumed": resume, "log": trial.log_path}
    try:
        report({**latest(trial.run_dir), "status": "running", "host": host})
        while True:
            try:
                rc = proc.wait(timeout=poll)
                break
            except subprocess.TimeoutExpired:
                report({**latest(trial.run_dir), "status": "running", "host": host})
    except BaseException:
        _stop(proc)
        report({**latest(trial.run_dir), "status": "interrupted", "host": host})
        raise
    result["returncode"] = rc
    if rc == 0:
        with open(os.path.join(trial.run_dir, DONE), "w") as f:
            json.dump({"flags": list(trial.flags), "command": cmd, "finished": time.strftime("%Y-%m-%d %H:%M:%S")}, f)
        result.update(status="done", error="")
    else:
        result.update(status="failed", error=failure(rc, trial, offset))
    result["progress"] = latest(trial.run_dir)  # read where the trial ran: the driver may not see its folder
    report({**result["progress"], "status": result["status"], "host": host, "error": result["error"]})
    return result


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=_STOP_GRACE)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class Board:
    """Each trial's latest progress, written by the trials and read by the driver (a Ray actor)."""

    def __init__(self) -> None:
        self.info: dict[str, dict] = {}

    def update(self, name: str, info: dict) -> None:
        self.info[name] = info

    def snapshot(self) -> dict[str, dict]:
        return self.info


def _trial_task(trial: Trial, recipes: str, board) -> dict:  # the body of the Ray task
    return run_trial(trial, recipes, report=lambda info: board.update.remote(trial.name, info))


def _describe(info: dict) -> str:
    ep = f"ep {info.get('episodes', 0)}" + (f"/{info['budget']}" if info.get("budget") is not None else "")
    ev = info.get("eval")
    ev = f"eval@{int(ev['episode'])}: success {ev['success']:.2f}, dist {ev['closest_distance']:.2f}" if ev else "no eval yet"
    return f"{ep}  {ev}"


class _Display:
    """Counts (a tqdm bar) and one line per running trial, refreshed in place; plain lines off a terminal."""

    def __init__(self, total: int, skipped: int, live: bool) -> None:
        from tqdm.auto import tqdm

        self._tqdm, self.live, self.skipped = tqdm, live, skipped
        self.bar = tqdm(total=total, desc="trials", unit="trial", disable=not live, dynamic_ncols=True)
        self.lines: list = []
        self.seen: dict[str, float | None] = {}  # each running trial's latest evaluation episode

    def event(self, msg: str) -> None:
        if self.live:
            self._tqdm.write(msg, file=sys.stderr)
        else:
            print(msg, file=sys.stderr, flush=True)

    def update(self, board: dict[str, dict], results: dict[str, dict]) -> None:
        # a trial's last report may arrive after its result: the result wins
        running = {k: v for k, v in sorted(board.items()) if v.get("status") == "running" and k not in results}
        failed = sum(r["status"] == "failed" for r in results.values())
        for name, info in running.items():  # off a terminal: a line per new evaluation
            key = (info.get("eval") or {}).get("episode")
            if name not in self.seen:
                self.event(f"started {name} on {info.get('host')}")
            elif not self.live and key is not None and self.seen[name] != key:
                self.event(f"{name}: {_describe(info)}")
            self.seen[name] = key
        if not self.live:
            return
        self.bar.n = len(results) - self.skipped
        self.bar.set_postfix_str(f"running {len(running)}, failed {failed}, skipped {self.skipped}", refresh=False)
        self.bar.refresh()
        while len(self.lines) < len(running):
            self.lines.append(self._tqdm(total=0, bar_format="{desc}", position=len(self.lines) + 1, leave=False))
        texts = [f"  {name}  {_describe(info)}  [{info.get('host')}]" for name, info in running.items()]
        for bar, text in zip(self.lines, texts + [""] * (len(self.lines) - len(texts))):
            bar.set_description_str(text)

    def close(self) -> None:
        for bar in self.lines:
            bar.close()
        self.bar.close()


def start_ray(address: str | None = None, num_cpus: int | None = None, tries: int = 3) -> None:
    """``ray.init``: a new local Ray with ``num_cpus`` and no dashboard, or join the cluster at ``address``.

    Ray gives its raylet a fixed 30 s to register; on a loaded machine it may take longer,
    so a local start that timed out is tried again.
    """
    import ray

    kwargs = dict(address=address) if address else dict(address="local", num_cpus=num_cpus, include_dashboard=False)
    for attempt in range(tries):
        try:
            ray.init(**kwargs, log_to_driver=False, logging_level=logging.WARNING)
            return
        except Exception as e:  # Ray raises a bare Exception for this
            if address or "timed out during startup" not in str(e) or attempt == tries - 1:
                raise
            ray.shutdown()


def run(trials: Sequence[Trial], recipes: str, *, address: str | None = None, num_cpus: int | None = None,
        cpus_per_trial: float = 1.0, live: bool | None = None, poll: float = 1.0) -> tuple[dict[str, dict], bool]:
    """Run the unfinished trials on Ray; returns each trial's result by name and whether Ctrl-C stopped it.

    Finished trials are skipped without starting Ray. Ray is started locally with
    ``num_cpus`` (``address`` joins a cluster instead) unless it already is (then it is
    used and left running).
    """
    results = {t.name: {"name": t.name, "status": "skipped", "error": ""} for t in trials if state(t) == "done"}
    todo = [t for t in trials if t.name not in results]
    if not todo:
        return results, False
    import ray

    started = not ray.is_initialized()
    if started:
        start_ray(address=address, num_cpus=num_cpus)
    live = sys.stderr.isatty() if live is None else live
    display = _Display(len(todo), len(results), live)
    interrupted = False
    # this module's functions go to the workers by value: a worker only starts the recipe and
    # need not import hacx_torchrl (and with it torch: half a GB per worker)
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        board = ray.remote(num_cpus=0)(Board).remote()
        task = ray.remote(num_cpus=cpus_per_trial, max_retries=0)(_trial_task)
        refs = {task.remote(t, recipes, board): t for t in todo}
        pending = list(refs)
        snapshot: dict[str, dict] = {}
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=len(pending), timeout=poll)
                for ref in ready:
                    t = refs[ref]
                    try:
                        results[t.name] = ray.get(ref)
                    except ray.exceptions.RayError as e:  # the worker or its node died
                        lines = str(e).strip().splitlines()
                        results[t.name] = {"name": t.name, "status": "failed", "error": f"{type(e).__name__}: {lines[-1] if lines else ''}"}
                    r = results[t.name]
                    display.event(f"{r['status']} {t.name}" + (f": {r['error']}" if r["error"] else
                                                               f"  {_describe(r.get('progress', {}))}"))
                snapshot = ray.get(board.snapshot.remote())
                display.update(snapshot, results)
        except KeyboardInterrupt:
            interrupted = True
            display.event(f"interrupted: stopping {len(pending)} unfinished trials (a rerun resumes them)")
            for ref in pending:
                ray.cancel(ref)
            deadline = time.monotonic() + _STOP_GRACE + 5
            try:  # wait until every started trial has stopped its recipe
                while time.monotonic() < deadline:
                    snapshot = ray.get(board.snapshot.remote())
                    if not any(v.get("status") == "running" for v in snapshot.values()):
                        break
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass  # a second Ctrl-C: shut down now; the recipes die with their workers
            for ref in pending:
                t = refs[ref]
                info = snapshot.get(t.name, {})
                status = info.get("status", "not started")
                results[t.name] = {"name": t.name, "status": "interrupted" if status == "running" else status,
                                   "error": info.get("error", "")}
    finally:
        display.close()
        if started:
            ray.shutdown()
    return results, interrupted


def write_summary(out: str, trials: Sequence[Trial], results: dict[str, dict]) -> str:
    """``<out>/summary.csv``: a row per run folder under ``out`` (this sweep's and earlier ones), then
    the mean and the std over seeds per group and method; ``<out>/figures/<group>.png`` learning curves.
    """
    import pandas as pd

    from hacx_torchrl.figures import plot_learning_curves
    from hacx_torchrl.results import METRICS, find_runs, run_summary

    groups = find_runs(out)
    ours = {t.run_dir: t for t in trials}
    dirs = sorted(set(ours) | {d for ds in groups.values() for d in ds})
    rows = []
    for d in dirs:
        group, method, seed = os.path.relpath(d, out).split(os.sep)
        t = ours.get(d)
        if t is not None:
            res = results.get(t.name, {"status": "not started", "error": ""})
            status, error = res["status"], res.get("error", "")
        else:
            status, error = ("done" if os.path.exists(os.path.join(d, DONE)) else "partial"), ""
        s = run_summary(d) if os.path.exists(os.path.join(d, "log.csv")) else None
        rows.append({"row": "trial", "group": group, "method": method, "seed": int(seed[len("seed_"):]), "status": status,
                     **(s or {}), "error": error, "run_dir": d})
    table = pd.DataFrame(rows)
    stats = []
    if "success" in table:
        for (group, method), g in table.dropna(subset=["success"]).groupby(["group", "method"], sort=True):
            for name, fn in (("mean", lambda c: c.mean()), ("std", lambda c: c.std(ddof=0))):
                stats.append({"row": name, "group": group, "method": method, "seeds": len(g),
                              **{m: fn(g[m].astype(float)) for m in METRICS}})
    table = pd.concat([table, pd.DataFrame(stats)], ignore_index=True)
    for col in ("seed", "seeds", "train_episodes"):  # counts stay integers next to the empty cells of other rows
        if col in table:
            table[col] = table[col].astype("Int64")
    first = ["row", "group", "method", "seed", "seeds", "status"]
    table = table[[c for c in first if c in table] + [c for c in table if c not in first]]
    path = os.path.join(out, "summary.csv")
    table.to_csv(path, index=False)
    figures = os.path.join(out, "figures")
    for name, ds in groups.items():
        with_evals = [d for d in ds if run_summary(d) is not None]
        if with_evals:
            os.makedirs(figures, exist_ok=True)
            plot_learning_curves(with_evals, os.path.join(figures, f"{name}.png"))
    return path


# ----- the command line -----
class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit code 2 (no usage block)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="recipes/sweep.py", allow_abbrev=False,
        description="Run a grid of recipe trials (tasks x methods x seeds) on Ray; every other flag goes to each "
                    "trial's recipe. Rerunning the same command skips finished trials and resumes the others.",
    )
    p.add_argument("--tasks", nargs="+", default=None, metavar="WALKER/TASK", help="e.g. point/four_rooms ant/reacher")
    p.add_argument("--methods", nargs="+", default=None, metavar="METHOD", help="algorithm presets, e.g. hacx hac")
    p.add_argument("--seeds", nargs="+", type=int, default=None, metavar="N", help="seeds, e.g. 0 1 2")
    p.add_argument("--spec", default=None, help="a TOML file of named grids (tables with tasks, methods, seeds, flags, "
                                                "group); --tasks/--methods/--seeds replace the grids' own")
    p.add_argument("--grids", nargs="+", default=None, metavar="NAME", help="the --spec grids to run (default: all)")
    p.add_argument("--group", default=None, help="folder name for the runs of one task (default: <walker>_<task>)")
    p.add_argument("--out", required=True, help="sweep folder: <out>/<group>/<method>/seed_<n>, summary.csv, figures/")
    p.add_argument("--address", default=None, help="join this Ray cluster (e.g. auto or HOST:6379) instead of "
                                                   "starting a local one")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: this machine's cores)")
    p.add_argument("--cpus-per-trial", type=float, default=1.0, help="CPUs Ray reserves per trial (default: 1)")
    p.add_argument("--dry-run", action="store_true", help="print each trial's state and command; run nothing")
    p.add_argument("--no-progress", action="store_true", help="plain lines instead of live bars")
    return p


def _tasks(values: Sequence[str], recipes: str, field: str) -> list[tuple[str, str]]:
    import hacx_envs

    allowed = [f"{w}/{t}" for w, t in hacx_envs.ALL_TASKS if os.path.exists(os.path.join(recipes, f"{t}.py"))]
    if os.path.exists(os.path.join(recipes, "maze.py")):  # a layout file of your own: flags give --layout
        allowed += [f"{w}/maze" for w in dict.fromkeys(w for w, _ in hacx_envs.ALL_TASKS)]
    for v in values:
        if v not in allowed:
            raise ValueError(f"{field}: unknown task {v!r}; allowed: {', '.join(allowed)}")
    return [tuple(v.split("/")) for v in dict.fromkeys(values)]


def _grid(raw: dict, name: str, recipes: str) -> dict:
    from hacx_torchrl.hierarchy import PRESETS
    from hacx_torchrl.run_config import METHODS

    methods = sorted(PRESETS) + sorted(METHODS)
    field = lambda key: f"{name}.{key}" if name else "recipe flags" if key == "flags" else f"--{key}"  # noqa: E731
    for key in ("tasks", "methods", "seeds"):
        if not raw.get(key):
            raise ValueError(f"{field(key)}: required" + ("" if name else " (or --spec)"))
    if not all(isinstance(v, str) for v in raw["tasks"] + raw["methods"] + raw.get("flags", [])):
        raise ValueError(f"{field('tasks')}/methods/flags: lists of strings")
    for m in raw["methods"]:
        if m not in methods:
            raise ValueError(f"{field('methods')}: unknown method {m!r}; allowed: {', '.join(methods)}")
    for s in raw["seeds"]:
        if not isinstance(s, int) or isinstance(s, bool) or s < 0:
            raise ValueError(f"{field('seeds')}: seeds are integers >= 0, got {s!r}")
    flags = list(raw.get("flags", []))
    if flags and not flags[0].startswith("-"):
        raise ValueError(f"{field('flags')}: unexpected argument {flags[0]!r} (recipe flags start with --)")
    for f in flags:
        if f.split("=")[0] in SWEEP_FLAGS:
            flag = f.split("=")[0]
            raise ValueError(f"{flag}: set per trial by the sweep (use --tasks/--methods/--seeds and --out)")
    tasks = _tasks(raw["tasks"], recipes, field("tasks"))
    group = raw.get("group")
    if group is not None and (len(tasks) != 1 or not group or os.sep in group or group.startswith(".")):
        raise ValueError(f"{field('group')}: a folder name, for one task only, got {group!r} with {len(tasks)} tasks")
    return {"tasks": tasks, "methods": list(dict.fromkeys(raw["methods"])), "seeds": list(dict.fromkeys(raw["seeds"])),
            "flags": flags, "group": group}


def _writable(out: str) -> None:
    path = os.path.abspath(out)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"--out: {out} is not a folder")
    parent = path
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise ValueError(f"--out: {out} cannot be made ({parent} is not a folder)")
    if not os.access(parent, os.W_OK | os.X_OK) or os.statvfs(parent).f_flag & os.ST_RDONLY:
        raise ValueError(f"--out: {out} is not writable ({parent})")


def parse(argv: Sequence[str] | None = None, recipes: str | None = None) -> tuple[argparse.Namespace, list[Trial]]:
    """Parse and check the command line (bad input: exit code 2, one line, nothing written); plan the trials."""
    recipes = recipes or os.path.join(_ROOT, "recipes")
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if "--" in argv:  # everything after -- goes to the recipes
        cut = argv.index("--")
        args, extra = parser.parse_known_args(argv[:cut])
        extra += argv[cut + 1:]
    else:
        args, extra = parser.parse_known_args(argv)
    try:
        if args.num_cpus is not None and (args.num_cpus < 1 or args.address):
            raise ValueError(f"--num-cpus: >= 1 and only without --address (a cluster has its own), got {args.num_cpus}")
        if not (args.cpus_per_trial > 0 and math.isfinite(args.cpus_per_trial)):
            raise ValueError(f"--cpus-per-trial: > 0, got {args.cpus_per_trial}")
        cli = {"tasks": args.tasks, "methods": args.methods, "seeds": args.seeds}
        cli = {k: v for k, v in cli.items() if v is not None}
        if args.spec is None:
            if args.grids:
                raise ValueError("--grids: only with --spec")
            raws = {"": {**cli, "flags": extra, **({"group": args.group} if args.group else {})}}
        else:
            try:
                with open(args.spec, "rb") as f:
                    spec = tomllib.load(f)
            except (OSError, tomllib.TOMLDecodeError) as e:
                raise ValueError(f"--spec: cannot read {args.spec}: {e}") from None
            names = args.grids or list(spec)
            for n in names:
                if n not in spec or not isinstance(spec[n], dict):
                    raise ValueError(f"--grids: no grid {n!r} in {args.spec}; grids: {', '.join(spec)}")
                unknown = set(spec[n]) - _GRID_KEYS
                if unknown:
                    raise ValueError(f"{n}.{sorted(unknown)[0]}: unknown key in {args.spec}; keys: {', '.join(sorted(_GRID_KEYS))}")
            raws = {n: {**spec[n], **cli, "flags": list(spec[n].get("flags", [])) + extra,
                        **({"group": args.group} if args.group else {})} for n in names}
        grids = [_grid(raw, name, recipes) for name, raw in raws.items()]
        _writable(args.out)
    except ValueError as e:
        parser.error(str(e))
    trials = plan(grids, os.path.abspath(args.out), args.cpus_per_trial)
    seen: dict[str, Trial] = {}
    for t in trials:
        if t.name in seen and seen[t.name] != t:
            parser.error(f"--grids: two grids write {t.name} with different flags")
        seen[t.name] = t
    return args, list(seen.values())


def main(argv: Sequence[str] | None = None, recipes: str | None = None) -> int:
    """The sweep's command line; returns the exit code (0: every trial finished, 1: some failed, 130: Ctrl-C)."""
    recipes = recipes or os.path.join(_ROOT, "recipes")
    args, trials = parse(argv, recipes)
    if args.dry_run:
        for t in trials:
            st = state(t)
            print(f"{st:7s} {t.name}  {' '.join(t.command(recipes, resume=st == 'resume'))}")
        return 0
    # a scheduler's SIGTERM stops the sweep as Ctrl-C does (trials stay resumable)
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        results, interrupted = run(trials, recipes, address=args.address, num_cpus=args.num_cpus or os.cpu_count(),
                                   cpus_per_trial=args.cpus_per_trial, live=False if args.no_progress else None)
    except KeyboardInterrupt:  # before the trials were submitted
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    os.makedirs(args.out, exist_ok=True)
    path = write_summary(os.path.abspath(args.out), trials, results)
    from hacx_torchrl.results import find_runs, markdown, summary_table

    rows = summary_table(find_runs(os.path.abspath(args.out)))
    if rows:
        print(markdown(rows))
    counts = {s: sum(r["status"] == s for r in results.values()) for s in ("done", "skipped", "failed", "interrupted",
                                                                             "not started")}
    print(f"{len(trials)} trials: " + ", ".join(f"{n} {s}" for s, n in counts.items() if n) + f"; {path}", file=sys.stderr)
    for r in results.values():
        if r["status"] == "failed":
            print(f"FAILED {r['name']}: {r['error']} (log: {r.get('log', '-')})", file=sys.stderr)
    return 130 if interrupted else 1 if counts["failed"] else 0
