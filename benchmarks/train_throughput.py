"""Training episodes per hour through the Trainer's real path: this code against commit 40fdd22.

Each worker is its own process, importing the package from one code tree (``--baseline``:
a git worktree of 40fdd22; the new one: this checkout), and composing its run exactly as
the recipe does (``experiment.build_run`` on ant four_rooms). It fills its replay buffers
past the batch size (two collected episodes stored again and again), trains two more
episodes untimed (warm-up), then waits for commands: ``run N`` trains N more episodes
through ``Trainer.train`` (collection, storing, learning, the CSV row; evaluation and
checkpoints are switched off) and reports the wall time.

Per method (3-level HAC, 4-level HACx), rounds alternate the versions' order; in each round:

- ``one run``: one worker alone on the machine (both cores available to it);
- ``two runs``: two workers of the same version (seeds 0 and 1) side by side, started
  together; the per-run rate is the mean of the two workers' rates.

``(learn_threads=2)`` rows repeat the one-run case with the new code's levels' updates in
two threads; ``(collect ahead)`` rows run the new code with ``--collect ahead`` (the next
episode collected in a second process while this one's updates run: a one-episode policy
lag, so its episodes differ from the others'); ``(collect ahead, learn_threads=2)`` rows both
(one run only: the collector process and the two learn threads share the machine's two
cores). ``(learn_processes=2)`` rows give the levels' updates a second process
(``--learn-processes 2``), alone and with ``--collect ahead``. Each ``run N`` is one ``Trainer.train`` call, whose first episode cannot overlap with
anything: ahead's rate is measured with that cost.
The other workers of the same seed train identically (the new update path gives the old
one's parameters), so they do the same work; the script checks it by comparing the
episodes' logged ``closest_distance``.

    python benchmarks/train_throughput.py --baseline /root/wt/baseline_40fdd22
    python benchmarks/train_throughput.py --baseline DIR --rounds 1 --episodes 2   # smoke run

``--pause PID_FILE...`` stops those processes (SIGSTOP) during the timed rounds only and
resumes them (SIGCONT) after each method's rounds and at exit. Writes
``benchmarks/results/train_throughput.csv`` (``case, round, baseline_eph, new_eph, speedup``)
and ``train_throughput_profile.csv`` (per version: median collect / learn seconds per episode).
"""

from __future__ import annotations

import argparse
import atexit
import dataclasses
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve()
ROOT = HERE.parent.parent
RESULTS = HERE.parent / "results"
METHODS = {"hac3": ["--method", "hac", "--levels", "3"], "hacx4": ["--method", "hacx", "--levels", "4"]}
# Explicit settings, so that both code versions run the same task whatever their defaults.
COMMON = ["--noise", "0.1", "--random-action-prob", "0.2", "--pretrain", "0", "--eval-every", "1000000",
          "--checkpoint-every", "0", "--no-progress"]
BATCH = 1024
# version: (the new code's recipe options, the label of its rows); "baseline" runs 40fdd22 without options
VERSIONS = {
    "baseline": ([], ""),
    "new": (["--learn-processes", "1"], " (learn_threads=1)"),  # explicit: the recipes' default follows the CPUs
    "new2": (["--learn-threads", "2"], " (learn_threads=2)"),
    "ahead": (["--collect", "ahead", "--learn-processes", "1"], " (collect ahead)"),
    "ahead2": (["--collect", "ahead", "--learn-threads", "2"], " (collect ahead, learn_threads=2)"),
    "proc": (["--learn-processes", "2"], " (learn_processes=2)"),
    "ahead_proc": (["--collect", "ahead", "--learn-processes", "2"], " (collect ahead, learn_processes=2)"),
}


# ----- worker (runs inside one code tree) -----
def fill_buffers(trainer, rows: int) -> list:
    """Store collected episodes (at least two, and one of pi_e's), then repeat the stored rows
    until every buffer holds ``rows`` (a 4-level top level gets ~2 per episode); the buffers."""
    buffers = list(trainer.buffers) + ([trainer.explore_buffer] if trainer.explorer is not None else [])
    while trainer.episode < 2 or min(len(rb) for rb in buffers) == 0:  # pi_e's buffer needs an explore episode
        trainer.store(trainer.collector.rollout())
        trainer.episode += 1
        if hasattr(trainer, "_end_rnd_episodes"):  # the new code counts RND episodes in learn()
            trainer._end_rnd_episodes()
    for rb in buffers:
        stored = rb.storage[: len(rb)].clone()
        while len(rb) < rows:
            rb.extend(stored)
    return buffers


def serve(trainer, out) -> None:
    """A worker's protocol over a composed run: fill its buffers, warm up, then time ``run N`` commands.

    Evaluation and checkpoints are switched off; each ``run N`` trains N episodes through
    ``Trainer.train`` and writes one JSON line (seconds, per-episode collect / learn times,
    closest distances, RND update times) to ``out``.
    """
    trainer.evaluate = lambda: {"success": 0.0, "closest_distance": 0.0}  # evaluation excluded
    trainer.save_checkpoint = lambda: None
    buffers = fill_buffers(trainer, BATCH)
    warm = 2
    trainer.config.episodes = trainer.episode + warm
    trainer.train()
    out.write(json.dumps({"ready": [len(rb) for rb in buffers]}) + "\n")
    for line in sys.stdin:
        cmd = line.split()
        if cmd[0] == "quit":
            break
        n = int(cmd[1])
        first = trainer.episode
        trainer.config.episodes = first + n
        t0 = time.perf_counter()
        log = trainer.train()
        dt = time.perf_counter() - t0
        rows = log[(log["kind"] == "train") & (log["episode"] >= first)]
        res = {"seconds": dt, "episodes": n, "steps": int(rows["steps"].sum()),
               "collect": rows["collect_time"].tolist(), "learn": rows["learn_time"].tolist(),
               "closest": rows["closest_distance"].round(6).tolist()}
        if "rnd_update_time" in rows:
            res["rnd_update"] = rows["rnd_update_time"].dropna().tolist()
        out.write(json.dumps(res) + "\n")


def worker(method: str, seed: int, flags: list[str]) -> None:
    out = os.fdopen(os.dup(1), "w", buffering=1)  # protocol lines only; everything else to stderr
    os.dup2(2, 1)
    import logging

    import torch

    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    from hacx_torchrl import experiment

    run_dir = tempfile.mkdtemp(prefix="train_tp_")
    argv = [*METHODS[method], *COMMON, "--seed", str(seed), "--out", run_dir]
    argv += flags  # the new code's options (the baseline runs with none)
    parser = experiment.build_parser("four_rooms")
    args = parser.parse_args(argv)
    if hasattr(experiment, "configs_from_args"):  # this code: a resolved RunConfig per seed
        (config,) = experiment.configs_from_args(parser, args, "four_rooms")
        # HAC's update, as 40fdd22 runs it (its parser has no flags for the ant's saturation options)
        config = dataclasses.replace(config, preact_l2=0.0, target_margin=0.0)
        trainer = experiment.build_run(config, os.path.join(run_dir, "run"), progress=False,
                                       learn_threads=args.learn_threads, learn_processes=args.learn_processes)
    else:  # 40fdd22: the namespace itself
        experiment._check(parser, args, "four_rooms")
        trainer = experiment.build_run("four_rooms", args, seed, os.path.join(run_dir, "run"))
    serve(trainer, out)


# ----- driver -----
class Worker:
    def __init__(self, code: str, method: str, seed: int, flags: tuple[str, ...] = ()) -> None:
        env = {**os.environ, "PYTHONPATH": code, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
               "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        cmd = [sys.executable, str(HERE), "--worker", method, "--seed", str(seed), *(["--"] + list(flags) if flags else [])]
        self.log = tempfile.NamedTemporaryFile("w", prefix=f"train_tp_{method}_{seed}_", suffix=".log", delete=False)
        self.proc = subprocess.Popen(cmd, cwd=code, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self.log, text=True, bufsize=1)

    def send(self, n: int) -> None:
        self.proc.stdin.write(f"run {n}\n")

    def read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"worker {self.proc.args} died (exit {self.proc.wait()}); see {self.log.name}")
        return json.loads(line)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
            self.proc.wait(timeout=60)


def _signal(pids: list[int], sig: int) -> None:
    for pid in pids:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


def run_together(workers: list[Worker], n: int) -> list[dict]:
    for w in workers:
        w.send(n)
    return [w.read() for w in workers]


def bench_method(method: str, baseline: str, rounds: int, episodes: int, pause: list[int]) -> tuple[list, dict]:
    versions = {v: (baseline if v == "baseline" else str(ROOT), flags) for v, (flags, _) in VERSIONS.items()}
    one_only = ("new2", "ahead2", "ahead_proc")  # one-run case only: the second core is free for their extra work
    workers = {(v, s): Worker(code, method, s, flags) for v, (code, flags) in versions.items() for s in (0, 1)
               if s == 0 or v not in one_only}
    try:
        for w in workers.values():
            w.read()  # ready
        _signal(pause, signal.SIGSTOP)
        rows, episodes_seen, profile = [], {v: [] for v in versions}, {v: {"collect": [], "learn": [], "rnd": []}
                                                                      for v in versions}
        for r in range(rounds):
            order = list(versions) if r % 2 == 0 else list(reversed(versions))
            one = {v: run_together([workers[v, 0]], episodes)[0] for v in order}
            two = {v: run_together([workers[v, 0], workers[v, 1]], episodes) for v in order if v not in one_only}
            for v in versions:
                # new2 skips the two-run case: its history matches the others' only up to round 0's one run
                if v != "new2" or r == 0:
                    episodes_seen[v] += one[v]["closest"] + (two[v][0]["closest"] if v in two else [])
                profile[v]["collect"] += one[v]["collect"]
                profile[v]["learn"] += one[v]["learn"]
                profile[v]["rnd"] += one[v].get("rnd_update", [])
            eph = {v: 3600 * episodes / one[v]["seconds"] for v in versions}
            eph2 = {v: statistics.mean(3600 * episodes / x["seconds"] for x in two[v]) for v in two}
            for case, rate in (("one run", eph), ("two runs, per run", eph2)):
                for v, (_, label) in VERSIONS.items():
                    if v in rate and v != "baseline":
                        rows.append({"case": f"{method}, {case}{label}", "round": r,
                                     "baseline_eph": round(rate["baseline"]), "new_eph": round(rate[v]),
                                     "speedup": round(rate[v] / rate["baseline"], 3)})
            print(f"{method} round {r}: " + ", ".join(f"{x['case']}: {x['speedup']:.2f}x" for x in rows if x["round"] == r),
                  flush=True)
        _signal(pause, signal.SIGCONT)
        base = episodes_seen["baseline"]
        same = {v: episodes_seen[v] == base[: len(episodes_seen[v])] for v in ("new", "new2", "proc")}
        # the lagged runs: collecting ahead with a second learner process learns like collecting ahead alone
        same["ahead_proc"] = episodes_seen["ahead_proc"] == episodes_seen["ahead"][: len(episodes_seen["ahead_proc"])]
        print(f"{method}: episodes identical to the baseline's (closest_distance per episode; ahead_proc: to "
              f"ahead's): {same}")
        summary = {}
        for v, p in profile.items():
            summary[v] = {"collect_s": statistics.median(p["collect"]), "learn_s": statistics.median(p["learn"]),
                          "rnd_updates": len(p["rnd"]), "rnd_update_s": statistics.mean(p["rnd"]) if p["rnd"] else None,
                          "identical_episodes": same.get(v, v == "baseline")}  # ahead: lagged by design
        return rows, summary
    finally:
        _signal(pause, signal.SIGCONT)
        for w in workers.values():
            try:
                w.close()
            except Exception:
                w.proc.kill()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", help="code tree of commit 40fdd22 (a git worktree with its hacx_envs link)")
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--episodes", type=int, default=8, help="timed training episodes per worker per case and round")
    p.add_argument("--pause", nargs="*", default=[], help="pid files of processes to SIGSTOP while timing")
    p.add_argument("--results", default=str(RESULTS), help=f"folder for the CSVs (default: {RESULTS})")
    p.add_argument("--worker", choices=list(METHODS), help=argparse.SUPPRESS)
    p.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("flags", nargs="*", help=argparse.SUPPRESS)  # a worker's options for the recipe (after --)
    args = p.parse_args()
    if args.worker:
        worker(args.worker, args.seed, args.flags)
        return
    from update_throughput import write_csv  # this folder's CSV writer (the driver only)

    if not args.baseline or not os.path.isdir(os.path.join(args.baseline, "hacx_torchrl")):
        p.error(f"--baseline must be a code tree holding hacx_torchrl/, got {args.baseline!r}")
    pause = [int(Path(f).read_text().split()[0]) for f in args.pause]
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    atexit.register(_signal, pause, signal.SIGCONT)
    t0 = time.time()
    rows, profile = [], {}
    for method in args.methods:
        r, s = bench_method(method, args.baseline, args.rounds, args.episodes, pause)
        rows += r
        profile[method] = s
        write_csv(results / "train_throughput.csv", rows)  # after each method: a killed run keeps its results
    print(f"\n### training episodes per hour, min / median / max over {args.rounds} rounds of {args.episodes} episodes")
    print("| case | baseline 40fdd22 eph | new eph | speedup (same round) |")
    print("|---|---|---|---|")
    for case in dict.fromkeys(r["case"] for r in rows):
        sel = [r for r in rows if r["case"] == case]
        cells = [f"{min(x):,.{d}f} / {statistics.median(x):,.{d}f} / {max(x):,.{d}f}"
                 for x, d in (([r["baseline_eph"] for r in sel], 0), ([r["new_eph"] for r in sel], 0),
                              ([r["speedup"] for r in sel], 2))]
        print(f"| {case} | " + " | ".join(cells) + " |")
    prof_rows = [{"method": m, "version": v, **{k: (round(x, 3) if isinstance(x, float) else x) for k, x in s.items()}}
                 for m, d in profile.items() for v, s in d.items()]
    print("\n### one run: median seconds per episode")
    for r in prof_rows:
        print(r)
    write_csv(results / "train_throughput.csv", rows)
    write_csv(results / "train_throughput_profile.csv", prof_rows)
    print(f"wall time {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
