"""Lever prototype (issue 12): collect the next episode in a thread while ``learn()`` runs.

Not a feature: it measures whether the overlap would pay. The overlapped loop collects
episode n + 1 with the actors as they were before episode n's updates (a one-episode
policy lag). Rounds alternate the serial Trainer loop (rollout, store, learn) and the
overlapped one on the same run, N episodes each (env N, default 4), and print seconds per
episode and the ratio. Needs quiet cores (pause trainings with SIGSTOP).

    OMP_NUM_THREADS=1 python benchmarks/overlap_threads.py four_rooms hac 3          # ant
    OMP_NUM_THREADS=1 N=3 python benchmarks/overlap_threads.py spiral_maze hacx 4 point
"""
import logging
import os
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor

import torch

torch.set_num_threads(1)
logging.getLogger("torchrl").setLevel(logging.WARNING)
from hacx_torchrl import experiment
from train_throughput import fill_buffers  # this folder is sys.path[0] when run as a script

task, method, levels = sys.argv[1], sys.argv[2], sys.argv[3]
walker = sys.argv[4] if len(sys.argv) > 4 else "ant"
run_dir = tempfile.mkdtemp(prefix="ovl_")
argv = ["--method", method, "--levels", levels, "--walker", walker, "--noise", "0.1", "--random-action-prob", "0.2", "--pretrain", "0",
        "--eval-every", "1000000", "--checkpoint-every", "0", "--no-progress", "--seed", "0", "--out", run_dir]
if walker == "point":
    argv += ["--point-speed", "0.2", "--batch-size", "256"]
parser = experiment.build_parser(task)
args = parser.parse_args(argv)
(config,) = experiment.configs_from_args(parser, args, task)
tr = experiment.build_run(config, os.path.join(run_dir, "run"), progress=False)
fill_buffers(tr, 1024)
tr.episode = 100
agent = tr.agent
orig = agent.numpy_actors
pool = ThreadPoolExecutor(1)
def serial(n):
    t = time.perf_counter(); c = l = 0
    for _ in range(n):
        t0 = time.perf_counter(); b = tr.collector.rollout(); tr.store(b); t1 = time.perf_counter(); tr.learn(); t2 = time.perf_counter()
        c += t1 - t0; l += t2 - t1
    return time.perf_counter() - t, c / n, l / n
def overlap(n):
    t = time.perf_counter()
    snap = orig(); agent.numpy_actors = lambda: snap
    fut = pool.submit(tr.collector.rollout)
    for k in range(n):
        b = fut.result(); tr.store(b)
        snap = orig(); agent.numpy_actors = lambda s=snap: s
        if k < n - 1:
            fut = pool.submit(tr.collector.rollout)
        tr.learn()
    agent.numpy_actors = orig
    return time.perf_counter() - t
serial(1); overlap(1)
n = int(os.environ.get("N", 4))
for r in range(3):
    s, c, l = serial(n); o = overlap(n)
    print(f"round {r}: serial {s/n:.3f} s/ep (collect {c:.3f}, learn {l:.3f})  overlap {o/n:.3f} s/ep  speedup {s/o:.2f}", flush=True)
