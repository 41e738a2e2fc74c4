"""Ant spiral maze, aggregate training episodes per hour on this machine's cores, per parallel mode.

Issue 43 item 4: which way of using two cores trains the ant spiral fastest. Every worker is
its own process composing the run as the recipe does (4-level HACx, the ant's defaults, the
ant_spiral_maze grid's settings; evaluation and checkpoints switched off), fills its replay
buffers past the batch size, trains two episodes untimed, then times ``--episodes`` more:

- ``two runs, serial``: seeds 0 and 1 side by side, one process each (what a sweep with
  ``--cpus-per-trial 1`` runs); the aggregate rate is the sum of the two;
- ``one run, learn_processes=2``: the levels' updates in a second process (bit-identical);
- ``one run, learn_processes=2, collect ahead``: and the next episode collected meanwhile
  (a one-episode policy lag: not bit-identical, so never a default);
- ``one run, serial``: the reference.

Rounds alternate the modes' order. ``--pause PID...`` SIGSTOPs those processes (training
runs) while timing and SIGCONTs them after. Writes ``benchmarks/results/ant_spiral_modes.csv``
(mode, round, aggregate episodes per hour, median collect and learn seconds per episode).

    python benchmarks/ant_spiral_modes.py --rounds 2 --episodes 6 --pause $(pgrep -f recipes/spiral_maze.py)
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve()
sys.path.insert(0, str(HERE.parent))
from train_throughput import Worker, _signal, run_together, serve  # noqa: E402

RESULTS = HERE.parent / "results"
# mode: (workers' seeds, recipe options)
MODES = {
    "two runs, serial": ((0, 1), {"learn_processes": 1}),
    "one run, learn_processes=2": ((0,), {"learn_processes": 2}),
    "one run, learn_processes=2, collect ahead": ((0,), {"learn_processes": 2, "collect": "ahead"}),
    "one run, serial": ((0,), {"learn_processes": 1}),
}


def worker(seed: int, options: dict) -> None:
    out = os.fdopen(os.dup(1), "w", buffering=1)  # protocol lines only; everything else to stderr
    os.dup2(2, 1)
    import logging

    import torch

    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    from hacx_torchrl.experiment import build_run
    from hacx_torchrl.run_config import RunConfig

    config = RunConfig(task="spiral_maze", walker="ant", method="hacx", levels=4, horizon=10, seed=seed,
                       eval_every=10**6, checkpoint_every=0, collect=options.get("collect", "serial")).resolved()
    trainer = build_run(config, os.path.join(tempfile.mkdtemp(prefix="ant_modes_"), "run"), progress=False,
                        learn_processes=options["learn_processes"])
    serve(trainer, out)  # train_throughput's protocol: the same timing, the same JSON lines


class ModeWorker(Worker):
    """train_throughput's worker protocol, on this script's ant-spiral worker."""

    def __init__(self, code: str, seed: int, options: dict) -> None:
        import subprocess

        env = {**os.environ, "PYTHONPATH": code, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
               "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        cmd = [sys.executable, str(HERE), "--worker", json.dumps(options), "--seed", str(seed)]
        self.log = tempfile.NamedTemporaryFile("w", prefix=f"ant_modes_{seed}_", suffix=".log", delete=False)
        self.proc = subprocess.Popen(cmd, cwd=code, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self.log, text=True, bufsize=1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--episodes", type=int, default=6, help="timed episodes per worker per mode and round")
    p.add_argument("--code", default=str(HERE.parent.parent), help="code tree to import (default: this checkout)")
    p.add_argument("--pause", nargs="*", type=int, default=[], help="pids to SIGSTOP while timing")
    p.add_argument("--out", default=str(RESULTS / "ant_spiral_modes.csv"))
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        worker(args.seed, json.loads(args.worker))
        return
    from update_throughput import write_csv

    workers = {(m, s): ModeWorker(args.code, s, opts) for m, (seeds, opts) in MODES.items() for s in seeds}
    rows, closest = [], {m: [] for m in MODES}
    try:
        for w in workers.values():
            w.read()  # ready (built and warmed up while the paused runs still share the cores)
        _signal(args.pause, signal.SIGSTOP)
        for r in range(args.rounds):
            for mode in (list(MODES) if r % 2 == 0 else list(reversed(MODES))):
                res = run_together([workers[mode, s] for s in MODES[mode][0]], args.episodes)
                closest[mode] += res[0]["closest"]
                rows.append({"mode": mode, "round": r,
                             "episodes_per_hour": round(sum(3600 * args.episodes / x["seconds"] for x in res)),
                             "collect_s": round(statistics.median(c for x in res for c in x["collect"]), 3),
                             "learn_s": round(statistics.median(c for x in res for c in x["learn"]), 3)})
                print(json.dumps(rows[-1]), flush=True)
    finally:
        _signal(args.pause, signal.SIGCONT)
        for w in workers.values():
            try:
                w.close()
            except Exception:
                w.proc.kill()
    ref = closest["one run, serial"]
    for mode in ("two runs, serial", "one run, learn_processes=2"):
        print(f"{mode}: seed 0's episodes identical to one serial run's: {closest[mode] == ref}")
    write_csv(Path(args.out), rows)


if __name__ == "__main__":
    main()
