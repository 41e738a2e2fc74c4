"""Actions per second of ``hacx_envs`` ``env.step`` vs a bare ``mujoco.mj_step`` loop.

For every task, each process builds its own environment, and per repeat runs the same
random actions twice from the same state: once through ``env.step`` (dm_control
``control.Environment``: task hooks, flip check, observation) and once as a bare
``mj_step(m, d, nstep=n_sub_steps)`` loop on the very same model and data (alternating
which goes first). Each loop starts in lockstep across processes (a barrier); the rate of
a loop is the sum of the processes' rates. The ratio is the median over repeats of the
env / bare rate of the same repeat, all measured in the same run.

    python benchmarks/env_step.py                      # ant, all tasks, 1 and 2 processes
    python benchmarks/env_step.py --domain point --actions 3000
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing as mp
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

TASKS = ("four_rooms", "open_field", "spiral_maze", "reacher")
RESULTS = Path(__file__).resolve().parent / "results"


def _worker(domain, task, n_actions, repeats, warmup, seed, barrier, queue) -> None:
    import mujoco

    import hacx_envs

    # A huge episode so no reset falls inside a timed loop (resets are not steps).
    env = hacx_envs.load(domain, task, task_kwargs={"random": seed, "max_actions": 10**9})
    env.reset()
    n_sub = round(env.control_timestep() / env.physics.timestep())
    m, d = env.physics.model.ptr, env.physics.data.ptr
    actions = np.random.RandomState(seed).uniform(-1, 1, size=(n_actions, m.nu))
    for a in actions[:warmup]:
        env.step(a)

    def snapshot():
        return d.qpos.copy(), d.qvel.copy(), d.qacc_warmstart.copy()

    def restore(s):
        d.qpos[:], d.qvel[:], d.qacc_warmstart[:] = s

    # Every loop starts from the same state, so both methods simulate the same motion.
    start = snapshot()
    times = {"env": [], "bare": []}
    def run_env():
        for a in actions:
            env.step(a)

    def run_bare():
        for a in actions:
            d.ctrl[:] = a
            mujoco.mj_step(m, d, nstep=n_sub)

    for i in range(repeats):
        # Alternate which method goes first, so drifts in machine speed hit both alike.
        order = (("env", run_env), ("bare", run_bare))
        for method, run in order if i % 2 == 0 else order[::-1]:
            restore(start)
            barrier.wait()
            t0 = time.perf_counter()
            run()
            times[method].append(time.perf_counter() - t0)
    queue.put(times)


def measure(domain: str, task: str, processes: int, n_actions: int, repeats: int, warmup: int) -> dict:
    """Aggregate actions/s per repeat for both methods, over ``processes`` processes."""
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(processes), ctx.Queue()
    procs = [
        ctx.Process(target=_worker, args=(domain, task, n_actions, repeats, warmup, seed, barrier, queue))
        for seed in range(processes)
    ]
    for p in procs:
        p.start()
    results = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    rates = {
        method: [sum(n_actions / r[method][i] for r in results) for i in range(repeats)]
        for method in ("env", "bare")
    }
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default="ant", choices=("ant", "point"))
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--processes", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--actions", type=int, default=200, help="actions per timed loop")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--out", type=Path, default=None,
                        help="CSV path (default results/env_step.csv, or env_step_point.csv for the point)")
    args = parser.parse_args()

    rows = []
    print(f"# {args.domain}: {args.actions} actions x {args.repeats} repeats; "
          f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d')}")
    print("| task | procs | env.step actions/s min / median / max | bare mj_step min / median / max | ratio |")
    print("|---|---|---|---|---|")
    for task in args.tasks:
        for procs in args.processes:
            rates = measure(args.domain, task, procs, args.actions, args.repeats, args.warmup)
            med = {k: statistics.median(v) for k, v in rates.items()}
            ratio = statistics.median(e / b for e, b in zip(rates["env"], rates["bare"]))
            cells = {k: f"{min(v):,.0f} / {med[k]:,.0f} / {max(v):,.0f}" for k, v in rates.items()}
            print(f"| {task} | {procs} | {cells['env']} | {cells['bare']} | {ratio:.3f} |", flush=True)
            for method, v in rates.items():
                rows.append(dict(domain=args.domain, task=task, processes=procs, method=method,
                                 actions=args.actions, repeats=args.repeats, min=round(min(v), 1),
                                 median=round(med[method], 1), max=round(max(v), 1),
                                 ratio_env_over_bare=round(ratio, 4)))
    if args.out is None:
        args.out = RESULTS / ("env_step.csv" if args.domain == "ant" else f"env_step_{args.domain}.csv")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
