"""FlatAdam against torch.optim.Adam: one optimizer step, and one whole level update (CPU, 1 thread).

Issue 12's optimizer lever. For every head of a 4-level HACx agent on ant four_rooms (3x64
actor and critic, batch 1024, the batch of ``update_throughput.py``):

1. ``step``: CPU ms of one optimizer step on the critic's parameters (gradients set), torch's
   default for-loop Adam against :class:`hacx_torchrl.flat_adam.FlatAdam`;
2. ``update``: CPU ms of one ``_Learner.update_tensors`` (critic step, then actor step) with
   each optimizer, the two learners alternating update by update on the same networks, so
   that the machine's drift hits both alike.

Ratios flat / torch per round; min / median / max over the rounds. Also checks that both
optimizers leave bit-identical parameters after the same steps (the script fails otherwise).

    python benchmarks/flat_adam.py                       # ~2 min
    python benchmarks/flat_adam.py --smoke --results /tmp/r   # CI: does it run (numbers meaningless)
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import copy
import statistics
import time
from pathlib import Path

import torch

import hacx_envs
from hacx_torchrl import HACLoss, Hierarchy, preset
from hacx_torchrl.flat_adam import FlatAdam
from hacx_torchrl.trainer import _Learner
from update_throughput import hand_built_batch, write_csv

torch.set_num_threads(1)
RESULTS = Path(__file__).resolve().parent / "results"


def step_ms(net: torch.nn.Module, rounds: int, n: int) -> list[tuple[float, float]]:
    """Per round: (torch Adam, FlatAdam) CPU ms per step, on copies of ``net`` with the same gradients."""
    pair = [copy.deepcopy(net) for _ in range(2)]
    opts = [torch.optim.Adam(pair[0].parameters(), lr=1e-3), FlatAdam(pair[1].parameters(), lr=1e-3)]
    gen = torch.Generator().manual_seed(0)
    grads = [torch.randn(p.shape, generator=gen) for p in net.parameters()]
    for m in pair:
        for p, g in zip(m.parameters(), grads):
            p.grad = g.clone()
    out = []
    for r in range(rounds):
        times = []
        for opt in opts:
            t0 = time.thread_time()
            for _ in range(n):
                opt.step()
            times.append((time.thread_time() - t0) / n * 1e3)
        out.append(tuple(times))
    if not all(torch.equal(a, b) for a, b in zip(pair[0].parameters(), pair[1].parameters())):
        raise SystemExit("FlatAdam and torch.optim.Adam parameters differ after the same steps")
    return out


def update_ms(lvl, actor, critic, goal_dim: int, gamma: float, obs_dim: int, rounds: int, n: int):
    """Per round: (torch Adam, FlatAdam) CPU ms per ``update_tensors``, alternating update by update."""
    learners = []
    for cls in (torch.optim.Adam, FlatAdam):
        learner = _Learner(HACLoss(actor, critic, q_bound=lvl.q_bound, gamma=gamma, clip_target=True), lr=1e-3)
        learner.actor_opt, learner.critic_opt = cls(actor.parameters(), lr=1e-3), cls(critic.parameters(), lr=1e-3)
        learners.append(learner)
    batch = hand_built_batch(obs_dim, max(goal_dim, 1), lvl.action_dim)
    if goal_dim == 0:
        del batch["goal"], batch["next", "goal"]
    tensors = {k: batch.get(k) for k in learners[0].keys}
    for learner in learners:
        for _ in range(3):
            learner.update_tensors(tensors)
    out = []
    for r in range(rounds):
        total = [0.0, 0.0]
        for i in range(n):
            for j in ((0, 1) if i % 2 == 0 else (1, 0)):
                t0 = time.thread_time()
                learners[j].update_tensors(tensors)
                total[j] += time.thread_time() - t0
        out.append((total[0] / n * 1e3, total[1] / n * 1e3))
    return out


def _stats(prefix: str, pairs: list[tuple[float, float]]) -> dict:
    row = {}
    for key, values in ((f"{prefix}_torch_ms", [a for a, _ in pairs]), (f"{prefix}_flat_ms", [b for _, b in pairs]),
                        (f"{prefix}_ratio", [b / a for a, b in pairs])):
        row.update({f"{key}_min": round(min(values), 3), f"{key}_median": round(statistics.median(values), 3),
                    f"{key}_max": round(max(values), 3)})
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=6)
    p.add_argument("--steps", type=int, default=300, help="optimizer steps per round")
    p.add_argument("--updates", type=int, default=40, help="updates per learner per round")
    p.add_argument("--smoke", action="store_true", help="2 rounds of a few steps and updates")
    p.add_argument("--results", default=str(RESULTS), help=f"folder for flat_adam.csv (default: {RESULTS})")
    args = p.parse_args()
    if args.smoke:
        args.rounds, args.steps, args.updates = 2, 5, 2
    spec = hacx_envs.load("ant", "four_rooms").task.hierarchy_spec
    agent = Hierarchy(preset("hacx", levels=4), spec)
    top = agent.levels[-1]
    heads = [(f"level {lvl.index}", lvl, lvl.actor, lvl.critic, lvl.goal_dim) for lvl in agent.levels]
    heads.append(("pi_e (top)", top, top.explore_actor, top.explore_critic, 0))
    rows = []
    for name, lvl, actor, critic, goal_dim in heads:
        row = dict(head=name, batch=1024, rounds=args.rounds)
        row.update(_stats("step", step_ms(critic.module, args.rounds, args.steps)))
        row.update(_stats("update", update_ms(lvl, actor, critic, goal_dim, agent.config.gamma, spec.state_dim,
                                              args.rounds, args.updates)))
        rows.append(row)
        print(f"{name}: step {row['step_torch_ms_median']:.2f} -> {row['step_flat_ms_median']:.2f} ms, "
              f"update {row['update_torch_ms_median']:.2f} -> {row['update_flat_ms_median']:.2f} ms "
              f"(flat / torch per round {row['update_ratio_min']:.3f} / {row['update_ratio_median']:.3f} / "
              f"{row['update_ratio_max']:.3f})")
    write_csv(Path(args.results) / "flat_adam.csv", rows)


if __name__ == "__main__":
    main()
