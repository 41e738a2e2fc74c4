"""Gradient updates/s per level, and where one HAC training episode's wall time goes (CPU, 1 thread).

1. Updates/s: for every level of a 4-level HACx agent on ant four_rooms (level 0: obs 29,
   goal 5, action 8; levels 1-2: goal 5, action 5; top: goal 2, action 5; plus the top's
   exploration head pi_e, no goal), ``hacx_torchrl.trainer._Learner.update`` (HAC's DDPG
   update: critic step, then actor step against the updated critic, via ``HACLoss``) on a
   hand-built batch of 1024, 3x64 networks. Also ``rb.sample(1024)`` from the kind of
   replay buffer the Trainer uses, since each update in training is sample + update, and
   level 0's update written in plain torch, as a reference for torchrl's share. The
   Trainer's path since issue 12 is measured next to it: ``_Learner.update_tensors`` (the
   same update on plain tensors) and one storage read for all 40 batches of an episode
   (``sample_40``, per batch), plus the plain-torch update under ``torch.compile``
   (``--compile``; a lever measured, not used by the Trainer).
2. Episode split: a 3-level HAC agent (H = 10) trained by the project's ``Trainer`` on ant
   four_rooms, 40 updates per level at batch 1024 after every episode. The buffers are
   filled first: a few collected episodes, stored repeatedly until every level holds at
   least 1024 transitions (duplicates do not change the cost of an update). The Trainer
   logs ``collect_time`` and ``learn_time`` per episode; the medians are reported.

    python benchmarks/update_throughput.py            # ~1 min
    python benchmarks/update_throughput.py --quick
    python benchmarks/update_throughput.py --smoke --results /tmp/r   # CI: does it run (numbers meaningless)
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import csv
import logging
import statistics
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import RandomSampler

import hacx_envs
from hacx_torchrl import GoalEnv, HACLoss, Hierarchy, preset
from hacx_torchrl.trainer import Trainer, TrainerConfig, _Learner

torch.set_num_threads(1)
logging.getLogger("torchrl").setLevel(logging.WARNING)  # no "Initialized LazyTensorStorage" lines
RESULTS = Path(__file__).resolve().parent / "results"
BATCH = 1024


def hand_built_batch(obs_dim: int, goal_dim: int, action_dim: int, n: int = BATCH) -> TensorDict:
    """A batch shaped like a level's transitions (random values; the cost does not depend on them)."""
    g = torch.Generator().manual_seed(0)
    goal = torch.randn(n, goal_dim, generator=g)
    return TensorDict(
        {
            "observation": torch.randn(n, obs_dim, generator=g),
            "goal": goal,
            "action": torch.rand(n, action_dim, generator=g) * 2 - 1,
            "next": {
                "observation": torch.randn(n, obs_dim, generator=g),
                "goal": goal.clone(),
                "reward": -(torch.rand(n, 1, generator=g) < 0.8).float(),
                "no_bootstrap": torch.rand(n, 1, generator=g) < 0.2,
            },
        },
        batch_size=[n],
    )


def _rate(fn, n: int, repeats: int) -> list[float]:
    for _ in range(3):  # warm-up
        fn()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        rates.append(n / (time.perf_counter() - t0))
    return rates


def update_rates(n: int, repeats: int, compile_: bool = False) -> list[dict]:
    spec = hacx_envs.load("ant", "four_rooms").task.hierarchy_spec
    agent = Hierarchy(preset("hacx", levels=4), spec)
    cfg = agent.config
    heads = [(f"level {lvl.index}", lvl.actor, lvl.critic, lvl.goal_dim, lvl) for lvl in agent.levels]
    top = agent.levels[-1]
    heads.append(("pi_e (top)", top.explore_actor, top.explore_critic, 0, top))
    rows = []
    for name, actor, critic, goal_dim, lvl in heads:
        learner = _Learner(HACLoss(actor, critic, q_bound=lvl.q_bound, gamma=cfg.gamma, clip_target=True), lr=1e-3)
        batch = hand_built_batch(spec.state_dim, max(goal_dim, 1), lvl.action_dim)
        if goal_dim == 0:
            del batch["goal"], batch["next", "goal"]
        rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000), sampler=RandomSampler())
        for _ in range(100_000 // BATCH):
            rb.extend(batch)
        tensors = {k: batch.get(k) for k in learner.keys}
        up = _rate(lambda: learner.update(batch), n, repeats)
        fast = _rate(lambda: learner.update_tensors(tensors), n, repeats)
        sample = _rate(lambda: rb.sample(BATCH), n, repeats)
        # the Trainer's sampling: the indices of 40 batches drawn at once, one storage read
        sample40 = [40 * r for r in _rate(lambda: rb.storage.get(torch.randint(0, len(rb), (40 * BATCH,))),
                                          max(1, n // 10), repeats)]
        both = _rate(lambda: learner.update(rb.sample(BATCH)), n, repeats)
        row = dict(head=name, obs=spec.state_dim, goal=goal_dim, action=lvl.action_dim, batch=BATCH)
        for key, v in (("update", up), ("update_tensors", fast), ("sample", sample), ("sample_40", sample40),
                       ("sample_update", both)):
            row.update({f"{key}_min": round(min(v), 1), f"{key}_median": round(statistics.median(v), 1),
                        f"{key}_max": round(max(v), 1)})
        rows.append(row)
    rows.append(plain_torch_reference(agent.levels[0], cfg.gamma, n, repeats))
    if compile_:
        rows.append(plain_torch_reference(agent.levels[0], cfg.gamma, n, repeats, compile_=True))
    return rows


def plain_torch_reference(lvl, gamma: float, n: int, repeats: int, compile_: bool = False) -> dict:
    """Level 0's update written in plain torch (same nets, Adam, clipped TD(0)): torchrl's share.

    With ``compile_``, the two losses' forward and backward go through ``torch.compile``
    (inductor, CPU); the optimizer steps stay eager. Compilation happens in the warm-up.
    """
    actor, critic = lvl.actor.module, lvl.critic.module
    actor_opt, critic_opt = torch.optim.Adam(actor.parameters(), 1e-3), torch.optim.Adam(critic.parameters(), 1e-3)
    b = hand_built_batch(lvl.obs_dim, lvl.goal_dim, lvl.action_dim)
    obs, goal, action = b["observation"], b["goal"], b["action"]
    next_obs, reward, stop = b["next", "observation"], b["next", "reward"], b["next", "no_bootstrap"]

    def critic_loss():
        with torch.no_grad():
            target = (reward + gamma * (~stop) * critic(next_obs, goal, actor(next_obs, goal))).clamp(-lvl.q_bound, 0)
        return torch.nn.functional.mse_loss(critic(obs, goal, action), target)

    def actor_loss():
        return -critic(obs, goal, actor(obs, goal)).mean()

    if compile_:
        critic_loss, actor_loss = torch.compile(critic_loss), torch.compile(actor_loss)

    def update():
        loss = critic_loss()
        critic_opt.zero_grad()
        loss.backward()
        critic_opt.step()
        loss = actor_loss()
        actor_opt.zero_grad()
        loss.backward()
        actor_opt.step()

    if compile_:
        t0 = time.perf_counter()
        update()
        print(f"torch.compile: first update (compilation) {time.perf_counter() - t0:.1f} s")
    v = _rate(update, n, repeats)
    name = "level 0, plain torch + torch.compile" if compile_ else "level 0, plain torch (reference)"
    return dict(head=name, obs=lvl.obs_dim, goal=lvl.goal_dim, action=lvl.action_dim,
                batch=BATCH, update_min=round(min(v), 1), update_median=round(statistics.median(v), 1),
                update_max=round(max(v), 1))


def episode_split(episodes: int, updates: int, seed: int = 0) -> list[dict]:
    env = GoalEnv(hacx_envs.load("ant", "four_rooms", task_kwargs={"random": seed}))
    agent = Hierarchy(preset("hac", levels=3, horizon=10), env.hierarchy_spec)
    cfg = TrainerConfig(episodes=episodes, pretrain_episodes=0, updates=updates, batch_size=BATCH,
                        eval_every=10**6, test_episodes=1, checkpoint_every=0, max_buffer_size=300_000,
                        seed=seed, progress=False)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(env, agent, cfg, run_dir=run_dir)
        trainer.save_checkpoint = lambda: None  # not part of an episode; skip writing the buffers
        filled = [trainer.collector.rollout() for _ in range(3)]
        while min(len(rb) for rb in trainer.buffers) < BATCH:
            for batch in filled:
                trainer.store(batch)
        sizes = [len(rb) for rb in trainer.buffers]
        log = trainer.train()
    train = log[log["kind"] == "train"]
    rows = []
    for _, r in train.iterrows():
        total = r["collect_time"] + r["learn_time"]
        rows.append(dict(episode=int(r["episode"]), steps=int(r["steps"]), collect_s=round(r["collect_time"], 3),
                         learn_s=round(r["learn_time"], 3), learn_share=round(r["learn_time"] / total, 3),
                         updates_per_level=updates, levels=3, buffer_sizes_at_start="/".join(map(str, sizes))))
    return rows


def write_csv(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")


def run(quick: bool = False, n: int = 50, repeats: int = 3, episodes: int = 4, compile_: bool = False,
        split: bool = True, *, smoke: bool = False, results: Path = RESULTS, updates: int = 40) -> None:
    if quick:
        n, repeats, episodes = 10, 2, 2
    if smoke:
        n, repeats, episodes, updates = 2, 1, 1, 2
    rows = update_rates(n, repeats, compile_)
    print(f"\n### gradient updates/s per level: batch {BATCH}, 3x64, CPU 1 thread, min / median / max of {repeats}"
          f" x {n} updates (HACx 4 levels, ant four_rooms dims)")
    print("| head | obs / goal / action | update/s (HACLoss) | update_tensors/s | rb.sample(1024)/s |"
          " batches/s, 40 in one read | sample + update/s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        cells = [f"{r[f'{k}_min']:,.0f} / {r[f'{k}_median']:,.0f} / {r[f'{k}_max']:,.0f}" if f"{k}_min" in r else "-"
                 for k in ("update", "update_tensors", "sample", "sample_40", "sample_update")]
        print(f"| {r['head']} | {r['obs']} / {r['goal']} / {r['action']} | " + " | ".join(cells) + " |")
    ref = next(r for r in rows if r["head"] == "level 0, plain torch (reference)")
    print(f"level 0: ms per update, update_tensors / plain-torch reference (medians): "
          f"{ref['update_median'] / rows[0]['update_tensors_median']:.2f} (target <= 1.1)")
    write_csv(results / "update_throughput.csv", rows)
    if not split:
        return

    split = episode_split(episodes, updates)
    print(f"\n### one HAC training episode (3 levels, H = 10, ant four_rooms, {updates} updates per level at batch {BATCH})")
    print("| episode | actions | collect s | learn s | learn share |")
    print("|---|---|---|---|---|")
    for r in split:
        print(f"| {r['episode']} | {r['steps']} | {r['collect_s']:.2f} | {r['learn_s']:.2f} | {r['learn_share']:.2f} |")
    c = statistics.median(r["collect_s"] for r in split)
    lt = statistics.median(r["learn_s"] for r in split)
    print(f"| median | | {c:.2f} | {lt:.2f} | {lt / (c + lt):.2f} |")
    write_csv(results / "episode_split.csv", split)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=50, help="updates per timed repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=4, help="timed HAC training episodes")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--compile", action="store_true", help="also time the plain-torch update under torch.compile")
    parser.add_argument("--no-split", action="store_true", help="skip the episode split")
    parser.add_argument("--smoke", action="store_true", help="CI smoke run: tiny sizes, numbers meaningless")
    parser.add_argument("--results", type=Path, default=RESULTS, help="folder of the CSVs (default: benchmarks/results)")
    args = parser.parse_args()
    run(args.quick, args.updates, args.repeats, args.episodes, args.compile, not args.no_split, smoke=args.smoke,
        results=args.results)


if __name__ == "__main__":
    main()
