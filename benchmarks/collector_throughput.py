"""Collector throughput on HAC's ant, from bare MuJoCo up to the 4-level HACx collector.

The unit everywhere is a *primitive action*: one 8-D motor command held for 15 RK4
substeps of 0.02 s (0.3 s simulated). Every case runs ``hacx_envs.load("ant", task)``:

  (a) ``a1, a2``  bare ``mujoco.mj_step(m, d, nstep=15)`` on the task's own model and data,
                  uniform random actions, a fresh episode (``env.reset()``) every
                  ``max_actions``: the limit. 1 and 2 processes.
      ``a1-hacx, a2-hacx``  the same loop replaying the primitive actions of a HACx training
                  episode (recorded once at start-up): the physics' cost depends on the
                  actions, and the untrained agent's (mostly near 0) are cheaper than uniform
                  random ones, so this is the limit for exactly the workload of (d) and (e).
  (b) ``b1, b2``  dm_control's ``control.Environment.step`` on the same task (task hooks,
                  flip recovery, observation dict), random actions, its own auto-reset.
  (c) ``c1, c2``  torchrl's ``Collector`` over ``DMControlWrapper(env)`` + ``DoubleToFloat``
                  + ``CatTensors(["observation", "goal"])``, with a flat 3x64 MLP + ``TanhModule``
                  + ``AdditiveGaussianModule`` (std 0.1) policy, 1000 frames per batch: the
                  peer. ``c2``: ``MultiSyncCollector`` with 2 workers (1000 frames per batch
                  in all).
  (d) ``d1``      ``HierarchicalCollector`` with a 4-level HACx agent (``preset("hacx")``) in
                  training mode: Gaussian noise, random actions, subgoal testing, pi_e with
                  probability tau, every transition built and returned as TensorDicts. One
                  whole episode per batch, as the Trainer collects. 1 process.
  (e) ``e-ms``    the same with 2 workers: ``MultiSyncCollector(collector_class=
                  HierarchicalCollector)``, one episode per worker per batch, the batches
                  sent to the main process;
      ``e-own``   two independent processes, each running its own ``HierarchicalCollector``
                  (no IPC, no waiting: the upper bound of a 2-process design).

Protocol. Two groups of spawned processes, started once, hold every case's runner: a "solo"
process for the 1-process cases and the MultiSync drivers (whose workers are their own
processes), a "pair" of processes for the 2-process cases. torch, OpenMP, MKL and OpenBLAS
are pinned to 1 thread per process. Per task, every case is built, warmed up, then runs
``--repeats`` rounds; a round runs the cases one after the other, forward then backward on
alternate rounds, with each case next to the ones it is compared with, so that drifts in
machine load hit them alike. A timed run does at least ``--frames`` primitive actions in all
(collectors stop at a batch boundary and episodes are never cut: the actual count is used).
A 2-process case splits the actions between its processes, starts them together (a
barrier) and reports the sum of their rates; a MultiSync case reports the frames its driver
received / the driver's wall time. Ratios (d/a, e/a, e/c) are taken between cases of the
same round, and the median over rounds is shown. Other programs on a shared machine slow
some rounds: read min / median / max.

The profile (``--profile-tasks``, four_rooms by default) then runs d1, e-own and e-ms again with CPU timers (``time.thread_time``) around the collector's parts: env
step, physics, actor, noise, goal checks, transition writes, hindsight relabelling, the
TensorDicts built at batch end, and for MultiSync the driver's CPU and the workers' idle
time (IPC, waiting for the slower worker). It prints microseconds per primitive action.

Finally ``update_throughput.py`` measures gradient updates/s per level and the collect /
learn split of HAC training episodes (skip with ``--no-updates``).

    python benchmarks/collector_throughput.py                    # everything, ~7-8 min on 2 cores
    python benchmarks/collector_throughput.py --quick            # a short run, ~1.5 min
    python benchmarks/collector_throughput.py --smoke --out /tmp/c.csv  # CI: does it run (numbers meaningless)
    python benchmarks/collector_throughput.py --tasks four_rooms --repeats 5 --frames 3000 --no-updates
"""

from __future__ import annotations

import os

# Pin every math library to one thread, here and (through the environment) in every child.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import csv
import dataclasses
import functools
import multiprocessing as mp
import platform
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np
import torch
import torchrl
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import Composite
from torchrl.envs import CatTensors, Compose, DMControlWrapper, DoubleToFloat, TransformedEnv
from torchrl.modules import MLP, AdditiveGaussianModule, TanhModule

import hacx_envs
from hacx_torchrl import GoalEnv, HierarchicalCollector, Hierarchy, TransitionType, preset, split_batch

torch.set_num_threads(1)

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
TASKS = ("spiral_maze", "four_rooms")
FLAT_FRAMES_PER_BATCH = 1000


# ----------------------------------------------------------------------------------------
# Environment and policy factories (module level: spawned workers unpickle them by name)
# ----------------------------------------------------------------------------------------
def make_dm_env(task: str, seed: int):
    """The dm_control ``control.Environment`` of the ant task."""
    return hacx_envs.load("ant", task, task_kwargs={"random": seed})


def make_torchrl_env(task: str, seed: int):
    """Case (c)'s env: ``DMControlWrapper`` + float32 + one ``"observation_goal"`` vector."""
    torch.set_num_threads(1)
    base = DMControlWrapper(make_dm_env(task, seed))
    # torchrl 0.14.1's GymLikeEnv.read_obs renames a dm_control observation "state" to
    # "observation", but DMControlWrapper's spec keeps "state" (KeyError at reset): rename it.
    spec = base.observation_spec
    base.observation_spec = Composite(observation=spec["state"].clone(), goal=spec["goal"].clone(), shape=spec.shape)
    return TransformedEnv(base, Compose(DoubleToFloat(), CatTensors(["observation", "goal"], "observation_goal")))


def make_goal_env(task: str, seed: int) -> GoalEnv:
    """Cases (d), (e): the project's ``GoalEnv`` (numpy fast path) over the same env."""
    torch.set_num_threads(1)
    return GoalEnv(make_dm_env(task, seed))


def make_flat_policy(action_spec, obs_dim: int) -> TensorDictSequential:
    """A flat 3x64 MLP, tanh-squashed to the action bounds, plus Gaussian noise (std 0.1)."""
    mlp = MLP(in_features=obs_dim, out_features=action_spec.shape[-1], num_cells=[64, 64, 64],
              activation_class=nn.ReLU)
    return TensorDictSequential(
        TensorDictModule(mlp, in_keys=["observation_goal"], out_keys=["param"]),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=action_spec),
        AdditiveGaussianModule(spec=action_spec, sigma_init=0.1, sigma_end=0.1, annealing_num_steps=1),
    )


def make_hacx_agent(spec) -> Hierarchy:
    return Hierarchy(preset("hacx", levels=4), spec)


# ----------------------------------------------------------------------------------------
# Runners, one per case: ``run(n)`` does at least n primitive actions and returns how many.
# ----------------------------------------------------------------------------------------
class BareMujoco:
    """(a) ``mj_step(m, d, nstep=15)`` with uniform random actions; a reset every max_actions."""

    def __init__(self, task: str, seed: int) -> None:
        self.env = make_dm_env(task, seed)
        self.env.reset()
        physics = self.env.physics
        self.m, self.d = physics.model.ptr, physics.data.ptr
        self.n_sub = round(self.env.control_timestep() / physics.timestep())
        self.max_actions = self.env.task.hierarchy_spec.max_actions
        self.rng = np.random.default_rng(seed)
        self.t = 0

    def actions(self, n: int) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=(n, self.m.nu))

    def run(self, n: int) -> int:
        m, d, n_sub, step = self.m, self.d, self.n_sub, mujoco.mj_step
        for a in self.actions(n):
            if self.t == self.max_actions:
                self.env.reset()
                self.t = 0
            d.ctrl[:] = a
            step(m, d, nstep=n_sub)
            self.t += 1
        return n


class BareReplay(BareMujoco):
    """(a-hacx) the same bare loop, replaying the primitive actions of a HACx training episode.

    The physics' cost depends on the actions (contacts): the untrained HACx agent's actions
    (mostly near 0: subgoal testing makes ~2/3 of them greedy) are cheaper to simulate than
    uniform random ones. This is the limit for exactly the workload of (d) and (e).
    """

    def __init__(self, task: str, seed: int) -> None:
        super().__init__(task, seed)
        env = make_goal_env(task, seed)
        collector = HierarchicalCollector(env, make_hacx_agent(env.hierarchy_spec), frames_per_batch=1, total_frames=-1)
        collector.set_seed(seed)
        lvl0 = collector.rollout()["level_0"]  # one episode, recorded once, untimed
        ha = lvl0[lvl0["transition_type"] == int(TransitionType.HINDSIGHT_ACTION)]
        self.recorded = ha["action"].double().numpy()  # level 0's actions, in the order they were taken
        collector.shutdown()

    def actions(self, n: int) -> np.ndarray:
        idx = (self.t + np.arange(n)) % len(self.recorded)
        return self.recorded[idx]


class DmEnvStep:
    """(b) ``control.Environment.step`` with uniform random actions (its own auto-reset)."""

    def __init__(self, task: str, seed: int) -> None:
        self.env = make_dm_env(task, seed)
        self.env.reset()
        self.rng = np.random.default_rng(seed)

    def run(self, n: int) -> int:
        done = 0
        while done < n:
            for a in self.rng.uniform(-1.0, 1.0, size=(n - done, 8)):
                # after a LAST step, step() resets and ignores the action: not an action
                done += not self.env.step(a).first()
        return done


class FlatCollector:
    """(c) torchrl's ``Collector`` (or ``MultiSyncCollector``) with the flat noisy MLP."""

    def __init__(self, task: str, seed: int, workers: int | None = None) -> None:
        probe = make_torchrl_env(task, seed)
        policy = make_flat_policy(probe.action_spec, probe.observation_spec["observation_goal"].shape[-1])
        probe.close()
        if workers is None:
            self.collector = Collector(functools.partial(make_torchrl_env, task, seed), policy,
                                       frames_per_batch=FLAT_FRAMES_PER_BATCH, total_frames=-1)
        else:
            self.collector = MultiSyncCollector(
                [functools.partial(make_torchrl_env, task, seed + i) for i in range(workers)], policy,
                frames_per_batch=FLAT_FRAMES_PER_BATCH, total_frames=-1, num_threads=1, num_sub_threads=1,
            )
        self.collector.set_seed(seed)
        self.batches = iter(self.collector)

    def run(self, n: int) -> int:
        done = 0
        while done < n:
            done += next(self.batches).numel()
        return done

    def close(self) -> None:
        self.collector.shutdown()


class HacxCollector:
    """(d) / (e): a ``HierarchicalCollector`` (sub)class, 4-level HACx, 1 episode per worker per batch."""

    def __init__(self, task: str, seed: int, workers: int | None = None,
                 collector_class: type = HierarchicalCollector) -> None:
        env = make_goal_env(task, seed)
        agent = make_hacx_agent(env.hierarchy_spec)
        if workers is None:
            # frames_per_batch=1: each batch is one whole episode (the Trainer's protocol)
            self.collector = collector_class(env, agent, frames_per_batch=1, total_frames=-1)
        else:
            del env  # only needed for the spec
            # a batch = one whole episode from each worker
            self.collector = MultiSyncCollector(
                [functools.partial(make_goal_env, task, seed + i) for i in range(workers)], agent,
                collector_class=collector_class, frames_per_batch=workers, total_frames=-1,
                num_threads=1, num_sub_threads=1,
            )
        self.collector.set_seed(seed)
        self.batches = iter(self.collector)
        self.last_batches: list = []  # (driver's wall seconds, per-worker batches), for the profile

    def run(self, n: int) -> int:
        done, self.last_batches = 0, []
        while done < n:
            t0 = time.perf_counter()
            batch = next(self.batches)
            wall = time.perf_counter() - t0
            parts = split_batch(batch)
            done += sum(p["collector", "traj_ids"].numel() for p in parts)
            self.last_batches.append((wall, parts))
        return done

    def close(self) -> None:
        self.collector.shutdown()


# ----------------------------------------------------------------------------------------
# The cases
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    letter: str  # the case letter
    what: str
    processes: int  # processes that simulate (workers)
    pool: int  # 1: runs in the solo process (a MultiSync driver starts its own workers), 2: in the pair
    make: Callable  # (task, seed) -> runner


def _hacx(workers=None, cls=HierarchicalCollector):
    return functools.partial(HacxCollector, workers=workers, collector_class=cls)


CASES: dict[str, Case] = {
    c.name: c
    for c in (  # the order of a round: each case next to the ones it is compared with
        Case("a1", "a", "bare mj_step(nstep=15), uniform random actions", 1, 1, BareMujoco),
        Case("a1-hacx", "a", "bare mj_step(nstep=15), HACx episode's actions", 1, 1, BareReplay),
        Case("b1", "b", "dm_control env.step", 1, 1, DmEnvStep),
        Case("d1", "d", "HierarchicalCollector, HACx 4 levels", 1, 1, _hacx()),
        Case("c1", "c", "torchrl Collector, flat MLP + noise", 1, 1, FlatCollector),
        Case("c2", "c", "torchrl MultiSyncCollector x2, flat MLP + noise", 2, 1,
             functools.partial(FlatCollector, workers=2)),
        Case("e-ms", "e", "MultiSyncCollector(HierarchicalCollector) x2", 2, 1, _hacx(2)),
        Case("e-own", "e", "2 processes x HierarchicalCollector", 2, 2, _hacx()),
        Case("a2", "a", "bare mj_step(nstep=15), uniform random actions", 2, 2, BareMujoco),
        Case("a2-hacx", "a", "bare mj_step(nstep=15), HACx episode's actions", 2, 2, BareReplay),
        Case("b2", "b", "dm_control env.step", 2, 2, DmEnvStep),
    )
}

RATIOS = (  # label, numerator, denominator, target; ratios of the same round
    ("e-own / a2 (2 processes)", "e-own", "a2", 0.9),
    ("e-ms / a2 (2 processes)", "e-ms", "a2", 0.9),
    ("e-own / c2 (2 workers)", "e-own", "c2", 2.0),
    ("e-ms / c2 (2 workers)", "e-ms", "c2", 2.0),
    ("d1 / a1 (1 process)", "d1", "a1", None),
    ("d1 / a1-hacx (same actions)", "d1", "a1-hacx", None),
    ("e-own / a2-hacx (same actions)", "e-own", "a2-hacx", 0.9),
    ("e-ms / a2-hacx (same actions)", "e-ms", "a2-hacx", 0.9),
    ("b1 / a1", "b1", "a1", None),
    ("c1 / a1", "c1", "a1", None),
    ("c2 / a2", "c2", "a2", None),
    ("a2 / a1 (2-process scaling of the limit)", "a2", "a1", None),
    ("a1-hacx / a1 (physics cost of the actions)", "a1-hacx", "a1", None),
)


# ----------------------------------------------------------------------------------------
# Processes: a "solo" process holds every 1-process runner (and the MultiSync drivers, whose
# workers are their own processes), a "pair" of processes holds every 2-process runner.
# All runners of a task are alive at once, so the cases can be interleaved finely.
# ----------------------------------------------------------------------------------------
def _group_worker(rank: int, conn, barrier) -> None:
    torch.set_num_threads(1)
    runners: dict = {}
    try:
        while True:
            cmd, args = conn.recv()
            if cmd == "build":
                name, task, seed = args
                runners[name] = ALL_CASES[name].make(task, seed + 100 * rank)
                conn.send("ok")
            elif cmd == "run":
                name, n = args
                barrier.wait()  # the pair's two processes start together
                t0 = time.perf_counter()
                done = runners[name].run(n)
                conn.send((done, t0, time.perf_counter()))
            elif cmd == "profile":
                name, n = args
                conn.send(profile_runner(runners[name], n))
            elif cmd == "drop":
                for runner in runners.values():
                    if hasattr(runner, "close"):
                        runner.close()
                runners.clear()
                conn.send("ok")
            elif cmd == "exit":
                conn.send("ok")
                return
    except BaseException:
        import traceback

        barrier.abort()  # release a sibling waiting on the barrier
        conn.send(("error", traceback.format_exc()))


class Group:
    """``size`` processes that build and run runners on command."""

    def __init__(self, size: int) -> None:
        ctx = mp.get_context("spawn")
        self.size, self.barrier = size, ctx.Barrier(size)
        self.conns, self.procs = [], []
        for rank in range(size):
            parent, child = ctx.Pipe()
            # non-daemonic: a MultiSync driver must be able to start its own workers
            p = ctx.Process(target=_group_worker, args=(rank, child, self.barrier))
            p.start()
            self.conns.append(parent)
            self.procs.append(p)

    def ask(self, cmd: str, args=None) -> list:
        for c in self.conns:
            c.send((cmd, args))
        out = [c.recv() for c in self.conns]
        for o in out:
            if isinstance(o, tuple) and o[0] == "error":
                self.terminate()
                raise RuntimeError(f"a benchmark process failed on {cmd} {args}:\n{o[1]}")
        return out

    def run(self, name: str, n: int) -> float:
        """Actions/s of >= n actions in all: the sum of the processes' rates."""
        return sum(done / (t1 - t0) for done, t0, t1 in self.ask("run", (name, -(-n // self.size))))

    def terminate(self) -> None:
        for p in self.procs:
            if p.is_alive():
                p.terminate()


def start_groups() -> dict[int, Group]:
    return {1: Group(1), 2: Group(2)}


def stop_groups(groups: dict[int, Group]) -> None:
    for g in groups.values():
        try:
            g.ask("exit")
        finally:
            g.terminate()


def _round_order(names: list[str], r: int) -> list[str]:
    # forward, then backward: neighbours stay neighbours, positions balance out
    return list(names) if r % 2 == 0 else list(reversed(names))


def measure_task(groups: dict[int, Group], task: str, names: list[str], frames: int, repeats: int,
                 warmup: int, seed: int) -> dict[str, list[float]]:
    """Rates (actions/s) per case and round; all cases of a task are measured in the same rounds."""
    t0 = time.perf_counter()
    for name in names:
        groups[CASES[name].pool].ask("build", (name, task, seed))
    print(f"# {task}: {len(names)} cases built in {time.perf_counter() - t0:.0f} s", flush=True)
    for name in names:
        groups[CASES[name].pool].run(name, warmup)
    rates = defaultdict(list)
    for r in range(repeats):
        for name in _round_order(names, r):
            rates[name].append(groups[CASES[name].pool].run(name, frames))
        print(f"#   round {r + 1}/{repeats}: " + ", ".join(f"{k} {rates[k][-1]:,.0f}" for k in names), flush=True)
    for g in groups.values():
        g.ask("drop")
    return {name: rates[name] for name in names}


# ----------------------------------------------------------------------------------------
# Profile: where a primitive action's time goes inside HierarchicalCollector
# ----------------------------------------------------------------------------------------
CPU_PARTS = (
    ("physics", "mj_step x15 (dm_control Physics.step)"),
    ("env_other", "rest of GoalEnv.step_numpy: dm_control's Environment.step, task hooks, flip check, obs dict"),
    ("actor", "numpy actor forward passes (every level's calls)"),
    ("noise", "rest of _act: rng draws, Gaussian noise, clipping, subgoal-test draws"),
    ("goal_checks", "rest of _step: goal projections, per-level threshold checks, distance, trace"),
    ("writes", "per-attempt transition writes: _TransitionStore.add + _Sequence.add"),
    ("hindsight", "hindsight-goal relabelling at the end of each sequence (_hindsight_goals)"),
    ("loop", "rest of the episode: the _run_level recursion, python bookkeeping"),
    ("reset", "env reset at episode start (GoalEnv.reset_numpy)"),
    ("snapshot", "numpy snapshots of the actors at batch start (Hierarchy.numpy_actors)"),
    ("tensordicts", "TensorDicts built at batch end (rest of _collect: pop_tensordict, episode stats)"),
    ("driver", "MultiSync only: the main process's CPU (receive, unpickle, stack the batches)"),
)
IDLE_PARTS = (
    ("idle_ipc", "MultiSync only: core-time the workers idle between the end of their rollout and the"
                 " batch's arrival in the main process (pickle, send, unpickle, stack), x workers"),
    ("idle_sync", "MultiSync only: core-time the faster worker idles until the slower one's episode ends"),
)
PARTS = CPU_PARTS + IDLE_PARTS
_BENCH_KEYS = ("physics", "step_numpy", "reset", "_act", "_step", "_hindsight_goals", "_run_episode",
               "_collect", "writes", "snapshot", "actor", "rollout_wall", "rollout_cpu")


def _timed(fn, acc: dict, key: str):
    """``fn`` with its thread CPU time added to ``acc[key]`` (CPU time: robust to other programs' load)."""
    clock = time.thread_time

    def wrapper(*args, **kwargs):
        t0 = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[key] += clock() - t0

    return wrapper


class _Profiled:
    """Mixin: CPU timers on a ``HierarchicalCollector``'s parts; each batch carries its timings.

    The timers wrap bound methods on the instance (no package code is changed). Each costs
    about 0.7 us per call (two ``thread_time`` calls), charged to the enclosing part; a few
    calls per action. Exclusive times come from inclusive ones in :func:`_parts_per_batch`
    (e.g. ``noise = _act - actor``). The timings travel in the batch as one tensor, ``"bench"``.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._acc = acc = defaultdict(float)
        genv = self.goal_env
        physics = genv.base_env.physics
        physics.step = _timed(physics.step, acc, "physics")
        genv.step_numpy = _timed(genv.step_numpy, acc, "step_numpy")
        genv.reset_numpy = _timed(genv.reset_numpy, acc, "reset")
        for name in ("_act", "_step", "_hindsight_goals", "_run_episode", "_collect"):
            setattr(self, name, _timed(getattr(self, name), acc, name))
        for store, seq in zip(self._stores, self._seqs):
            store.add = _timed(store.add, acc, "writes")
            seq.add = _timed(seq.add, acc, "writes")
        snapshot = self.agent.numpy_actors

        def timed_snapshot():
            t0 = time.thread_time()
            actors, explorer = snapshot()
            acc["snapshot"] += time.thread_time() - t0
            wrap = lambda a: None if a is None else _timed(a, acc, "actor")  # noqa: E731
            return [wrap(a) for a in actors], wrap(explorer)

        self.agent.numpy_actors = timed_snapshot

    def rollout(self):
        self._t0 = (time.perf_counter(), time.thread_time())
        batch = super().rollout()
        if "bench" not in batch.keys():
            self._before_consolidate(batch)
        return batch

    def _before_consolidate(self, batch) -> None:
        wall0, cpu0 = self._t0
        acc = dict(self._acc, rollout_wall=time.perf_counter() - wall0, rollout_cpu=time.thread_time() - cpu0)
        self._acc.clear()
        # batches from worker processes arrive consolidated, hence locked
        batch.unlock_().set("bench", torch.tensor([acc.get(k, 0.0) for k in _BENCH_KEYS], dtype=torch.float64))


class ProfiledHierarchicalCollector(_Profiled, HierarchicalCollector):
    pass


PROFILE_CASES = {
    "d1": _hacx(None, ProfiledHierarchicalCollector),
    "e-own": _hacx(None, ProfiledHierarchicalCollector),
    "e-ms": _hacx(2, ProfiledHierarchicalCollector),
}
# every case a pool worker may be asked to build
ALL_CASES = {**CASES, **{f"profile-{k}": dataclasses.replace(CASES[k], name=f"profile-{k}", make=make)
                         for k, make in PROFILE_CASES.items()}}


def _parts_per_batch(bench: torch.Tensor) -> dict:
    """Exclusive CPU seconds per part from the inclusive timers of one worker's batch."""
    acc = dict(zip(_BENCH_KEYS, bench.tolist()))
    episodes = acc["_run_episode"]
    out = {
        "physics": acc["physics"],
        "env_other": acc["step_numpy"] - acc["physics"],
        "actor": acc["actor"],
        "noise": acc["_act"] - acc["actor"],
        "goal_checks": acc["_step"] - acc["step_numpy"],
        "writes": acc["writes"],
        "hindsight": acc["_hindsight_goals"],
        "reset": acc["reset"],
        "snapshot": acc["snapshot"],
        "tensordicts": acc["_collect"] - episodes - acc["snapshot"],
    }
    out["loop"] = episodes - sum(out[k] for k in ("physics", "env_other", "actor", "noise", "goal_checks",
                                                  "writes", "hindsight", "reset"))
    return out


def profile_runner(runner: HacxCollector, n: int) -> dict:
    """Run >= n actions with a profiled collector; seconds per part, actions and wall time."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    actions = runner.run(n)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    totals = defaultdict(float)
    for batch_wall, parts in runner.last_batches:
        for p in parts:
            for k, v in _parts_per_batch(p["bench"]).items():
                totals[k] += v
        if len(parts) > 1:  # MultiSync: the driver waits for the slowest worker, then gathers
            rollouts = [float(p["bench"][_BENCH_KEYS.index("rollout_wall")]) for p in parts]
            totals["idle_ipc"] += (batch_wall - max(rollouts)) * len(parts)
            totals["idle_sync"] += sum(max(rollouts) - r for r in rollouts)
            totals["driver"] = cpu  # this process only drives the workers
    return {"actions": actions, "wall": wall, "parts": dict(totals)}


def profile_task(groups: dict[int, Group], task: str, names: list[str], frames: int, rounds: int,
                 seed: int) -> list[dict]:
    """Profiled runs of the named cases, interleaved over ``rounds`` rounds like the timed ones."""
    for name in names:
        group = groups[CASES[name].pool]
        group.ask("build", (f"profile-{name}", task, seed))
        group.ask("profile", (f"profile-{name}", min(frames, 500)))  # warm-up
    results = defaultdict(list)
    for r in range(rounds):
        for name in _round_order(names, r):
            group = groups[CASES[name].pool]
            results[name] += group.ask("profile", (f"profile-{name}", -(-frames // group.size)))
    for g in groups.values():
        g.ask("drop")
    rows = []
    for name in names:
        actions = sum(r["actions"] for r in results[name])
        parts = defaultdict(float)
        for r in results[name]:
            for k, v in r["parts"].items():
                parts[k] += v
        us = {k: 1e6 * parts.get(k, 0.0) / actions for k, _ in PARTS}
        cpu = sum(us[k] for k, _ in CPU_PARTS)
        beyond = sum(us.values()) - us["physics"]
        rows.append(dict(task=task, case=name, actions=actions,
                         rate=round(actions / sum(r["wall"] for r in results[name]) * CASES[name].pool, 1),
                         cpu_us_per_action=round(cpu, 1), beyond_physics_us_per_action=round(beyond, 1),
                         physics_share=round(us["physics"] / (us["physics"] + beyond), 4),
                         **{k: round(v, 2) for k, v in us.items()}))
        print(f"#   profiled {task} {name}: {cpu:.0f} us CPU per action, {beyond:.0f} beyond physics", flush=True)
    return rows


# ----------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------
def fmt_rates(v: list[float]) -> str:
    return f"{min(v):,.0f} / {statistics.median(v):,.0f} / {max(v):,.0f}"


def report(task: str, rates: dict, frames: int, repeats: int) -> tuple[list[dict], list[dict]]:
    rows, ratio_rows = [], []
    print(f"\n### ant {task}: primitive actions/s, min / median / max over {repeats} rounds (>= {frames} actions each)")
    print("| case | what | processes | actions/s |")
    print("|---|---|---|---|")
    for name, v in rates.items():
        c = CASES[name]
        print(f"| {name} | {c.what} | {c.processes} | {fmt_rates(v)} |")
        rows.append(dict(task=task, case=name, letter=c.letter, what=c.what, processes=c.processes,
                         frames=frames, repeats=repeats, min=round(min(v), 1),
                         median=round(statistics.median(v), 1), max=round(max(v), 1)))
    print("\n| ratio (same round) | min / median / max over rounds | target |")
    print("|---|---|---|")
    for label, num, den, target in RATIOS:
        if num not in rates or den not in rates:
            continue
        r = [x / y for x, y in zip(rates[num], rates[den])]
        med = statistics.median(r)
        verdict = "" if target is None else (f">= {target}: " + ("met" if med >= target else "**missed**"))
        print(f"| {label} | {min(r):.2f} / {med:.2f} / {max(r):.2f} | {verdict} |")
        ratio_rows.append(dict(task=task, case="ratio", what=label, min=round(min(r), 3), median=round(med, 3),
                               max=round(max(r), 3), target=target if target is not None else ""))
    return rows, ratio_rows


def print_profile(rows: list[dict]) -> None:
    cases = [f"{r['task']} {r['case']}" for r in rows]
    print("\n### where a primitive action's time goes: microseconds per action (CPU time of every worker,"
          " summed over workers; then the workers' idle core-time)")
    print("| part | " + " | ".join(cases) + " | what |")
    print("|---|" + "---|" * len(cases) + "---|")
    for key, what in PARTS:
        print(f"| {key} | " + " | ".join(f"{r[key]:.1f}" for r in rows) + f" | {what} |")
    for key, label, what in (
        ("cpu_us_per_action", "**CPU total**", ""),
        ("beyond_physics_us_per_action", "**all but physics**", "CPU + idle time per action beyond mj_step"),
        ("physics_share", "physics share", "physics / (physics + all but physics): the ceiling of x / a"),
        ("rate", "actions/s while profiled", "(noisy; the table above is the measurement)"),
    ):
        fmt = "{:.3f}" if key == "physics_share" else "{:,.0f}"
        print(f"| {label} | " + " | ".join(fmt.format(r[key]) for r in rows) + f" | {what} |")


def write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")


def _load() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(hacx_envs.TASKS_BY_DOMAIN["ant"]))
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--repeats", type=int, default=5, help="timed rounds per task")
    parser.add_argument("--frames", type=int, default=1000, help="primitive actions per timed run (at least)")
    parser.add_argument("--warmup", type=int, default=200, help="actions of warm-up per case (at least)")
    parser.add_argument("--profile-tasks", nargs="*", default=["four_rooms"],
                        help="tasks to profile d/e on (none: no profile)")
    parser.add_argument("--profile-frames", type=int, default=1400, help="actions per profiled run")
    parser.add_argument("--profile-rounds", type=int, default=2, help="interleaved profiled runs per case")
    parser.add_argument("--no-updates", action="store_true", help="skip update_throughput.py")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: four_rooms, 2 rounds of 700 actions, short profile and updates")
    parser.add_argument("--smoke", action="store_true",
                        help="CI smoke run: does it run and write its CSVs (tiny sizes, numbers meaningless)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS / "collector_throughput.csv")
    args = parser.parse_args()
    if args.quick:
        args.tasks, args.repeats, args.frames, args.warmup = ["four_rooms"], 2, 700, 100
        args.profile_frames, args.profile_rounds = 700, 1
    if args.smoke:
        args.tasks, args.repeats, args.frames, args.warmup = ["four_rooms"], 1, 20, 1
        args.profile_frames, args.profile_rounds = 20, 1
    args.cases = [c for c in CASES if c in args.cases]

    t_start = time.perf_counter()
    print(f"# {time.strftime('%Y-%m-%d %H:%M')}  {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), "
          f"python {platform.python_version()}, torch {torch.__version__}, torchrl {torchrl.__version__}, "
          f"mujoco {mujoco.__version__}; load average before {_load()}")
    print(f"# {' '.join(sys.argv)}", flush=True)
    rows, ratio_rows, profile_rows = [], [], []
    groups = start_groups()
    try:
        for task in args.tasks:
            rates = measure_task(groups, task, args.cases, args.frames, args.repeats, args.warmup, args.seed)
            r, rr = report(task, rates, args.frames, args.repeats)
            rows += r
            ratio_rows += rr
        write_csv(args.out, rows + ratio_rows)
        for task in args.profile_tasks:
            names = [n for n in PROFILE_CASES if n in args.cases]  # profile only the cases measured
            profile_rows += profile_task(groups, task, names, args.profile_frames, args.profile_rounds, args.seed)
    finally:
        stop_groups(groups)
    if profile_rows:
        print_profile(profile_rows)
        write_csv(args.out.with_name(args.out.stem + "_profile.csv"), profile_rows)
    print(f"# collectors done in {time.perf_counter() - t_start:.0f} s; load average {_load()}", flush=True)
    if not args.no_updates:
        sys.path.insert(0, str(HERE))
        import update_throughput

        update_throughput.run(quick=args.quick, smoke=args.smoke, results=args.out.parent)
    print(f"# done in {time.perf_counter() - t_start:.0f} s; load average after {_load()}")


if __name__ == "__main__":
    main()
