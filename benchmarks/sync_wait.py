"""How much of a sync collector's worker time is waiting for the slower worker's episode.

``MultiSyncCollector(collector_class=HierarchicalCollector)`` (case ``e-ms`` of
``collector_throughput.py``) returns a batch when *every* worker has finished its episodes:
a worker that is done first waits. This script measures the episodes' costs and computes
that wait, without any IPC or second process:

  1. One process builds the 4-level HACx ``HierarchicalCollector`` on the ant task exactly
     as ``collector_throughput.py`` does (training mode, one whole episode per batch, the
     task's default episode length: spiral_maze 3000 actions, four_rooms 700), runs
     ``--warmup`` untimed episodes, then ``--episodes`` episodes one after another,
     recording each one's primitive actions and CPU time (``time.process_time()`` deltas:
     robust to other programs taking the core, unlike wall time).
  2. For a sync collector with W = 2 workers and k episodes per worker per batch
     (k = 1, 2, 4; only full batches), the episodes are dealt out in order (batch b, worker
     w gets the next k episodes) and, separately, in 200 random permutations (the mean is
     reported). With t(b, w) a worker's time in batch b:

         wait = 1 - sum_{b,w} t(b, w) / (W * sum_b max_w t(b, w))

     the share of worker time spent idle; e-ms / e-own is at best 1 - wait.

    python benchmarks/sync_wait.py                 # both tasks, 16 episodes each (several minutes)
    python benchmarks/sync_wait.py --quick         # smoke run: spiral_maze, 4 episodes
    python benchmarks/sync_wait.py --tasks four_rooms --episodes 32
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from collector_throughput import TASKS, _load, make_goal_env, make_hacx_agent, write_csv  # pins threads to 1
from hacx_torchrl import HierarchicalCollector, split_batch

RESULTS = Path(__file__).resolve().parent / "results"
WORKERS = 2
KS = (1, 2, 4)
PERMUTATIONS = 200


def episode_costs(task: str, episodes: int, warmup: int, seed: int) -> list[tuple[int, float]]:
    """(primitive actions, CPU seconds) of each of ``episodes`` consecutive training episodes."""
    env = make_goal_env(task, seed)
    collector = HierarchicalCollector(env, make_hacx_agent(env.hierarchy_spec), frames_per_batch=1, total_frames=-1)
    collector.set_seed(seed)
    batches = iter(collector)
    for _ in range(warmup):
        next(batches)
    costs = []
    for i in range(episodes):
        t0 = time.process_time()
        batch = next(batches)  # one whole episode, its TensorDicts built
        cpu = time.process_time() - t0
        actions = sum(p["collector", "traj_ids"].numel() for p in split_batch(batch))
        costs.append((actions, cpu))
        print(f"  {task} episode {i}: {actions} actions, {cpu:.2f} s CPU, {1e6 * cpu / actions:.0f} us/action",
              flush=True)
    collector.shutdown()
    return costs


def wait_share(times: np.ndarray, k: int, workers: int = WORKERS) -> float:
    """Idle share of worker time when batch b gives worker w the next k episodes, in order."""
    n_batches = len(times) // (workers * k)
    per_worker = times[: n_batches * workers * k].reshape(n_batches, workers, k).sum(axis=2)
    return 1.0 - per_worker.sum() / (workers * per_worker.max(axis=1).sum())


def cv(xs) -> float:
    return statistics.stdev(xs) / statistics.mean(xs)


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def main() -> None:
    parser = OneLineParser(description=__doc__.splitlines()[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--episodes", type=int, default=16, help="timed episodes per task")
    parser.add_argument("--warmup", type=int, default=1, help="untimed episodes first")
    parser.add_argument("--quick", action="store_true", help="smoke run: spiral_maze, 4 episodes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS / "sync_wait.csv")
    args = parser.parse_args()
    if args.quick:
        args.tasks, args.episodes = ["spiral_maze"], 4
    if args.episodes < WORKERS:
        parser.error(f"--episodes must be at least {WORKERS} (one per worker), got {args.episodes}")
    if args.warmup < 0:
        parser.error(f"--warmup must be >= 0, got {args.warmup}")

    t_start = time.perf_counter()
    print(f"# {time.strftime('%Y-%m-%d %H:%M')}  {' '.join(sys.argv)}; load average before {_load()}", flush=True)
    rng = np.random.default_rng(args.seed)
    rows, summaries = [], []
    for task in args.tasks:
        costs = episode_costs(task, args.episodes, args.warmup, args.seed)
        actions = [a for a, _ in costs]
        times = np.array([t for _, t in costs])
        us = [1e6 * t / a for a, t in costs]
        summaries.append(f"| {task} | {len(costs)} | {statistics.mean(actions):,.0f} ({min(actions)}-{max(actions)}) "
                         f"| {cv(actions):.3f} | {times.mean():.2f} | {cv(times):.3f} | {statistics.mean(us):,.0f} "
                         f"| {cv(us):.3f} |")
        for k in KS:
            if len(times) < WORKERS * k:
                continue  # not one full batch
            shuffled = statistics.mean(wait_share(rng.permutation(times), k) for _ in range(PERMUTATIONS))
            for order, w in (("in_order", wait_share(times, k)), ("shuffled_mean", shuffled)):
                rows.append(dict(task=task, k=k, order=order, wait_share=round(w, 4), episodes=len(costs),
                                 mean_actions=round(statistics.mean(actions), 1),
                                 cv_episode_time=round(cv(times), 4)))

    print("\n| task | episodes | actions mean (min-max) | cv actions | CPU s/episode | cv CPU s | us/action | cv us/action |")
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(summaries))
    print(f"\nwait share of worker time, W = {WORKERS} workers, k episodes per worker per batch")
    print("| task | k | batches | in order | shuffled (mean of 200) |\n|---|---|---|---|---|")
    for r_in, r_sh in zip(rows[::2], rows[1::2]):
        batches = r_in["episodes"] // (WORKERS * r_in["k"])
        print(f"| {r_in['task']} | {r_in['k']} | {batches} | {r_in['wait_share']:.3f} | {r_sh['wait_share']:.3f} |")
    write_csv(args.out, rows)
    print(f"# done in {time.perf_counter() - t_start:.0f} s; load average after {_load()}")


if __name__ == "__main__":
    main()
