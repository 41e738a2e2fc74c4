"""HAC's training schedule as a plain loop over the components (read it top to bottom)."""

from __future__ import annotations

import dataclasses
import glob
import math
import os
import random
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from tqdm.auto import tqdm

from hacx_torchrl import defaults as D
from hacx_torchrl.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from hacx_torchrl.collector import HierarchicalCollector, level_key, split_batch
from hacx_torchrl.collector_process import CollectorProcess
from hacx_torchrl.csv_logger import CSVLogger
from hacx_torchrl.curiosity import CuriosityReward
from hacx_torchrl.extensions import Extension
from hacx_torchrl.flat_adam import FlatAdam
from hacx_torchrl.goal_env import GoalEnv
from hacx_torchrl.hierarchy import Hierarchy, _is_int, _is_real
from hacx_torchrl.learner_process import LearnerProcess
from hacx_torchrl.loss import HACLoss
from hacx_torchrl.replay import make_replay_buffer, make_replay_buffers
from hacx_torchrl.rnd import RNDCurriculum
from hacx_torchrl.transition import TransitionType

__all__ = ["TrainerConfig", "Trainer", "exploration_batch"]


@dataclasses.dataclass(kw_only=True)
class TrainerConfig:
    """HAC's schedule (ant code defaults) and this project's run settings.

    Attributes:
        episodes: training-episode budget.
        max_steps: optional primitive-action budget; training stops at whichever comes first.
        pretrain_episodes: episodes collected before learning starts (HAC four rooms: 30).
        updates: gradient updates per level after each training episode (HAC: 40).
        batch_size: transitions per update, ``min(buffer size, batch_size)`` (HAC: 1024).
        lr: Adam learning rate of actors and critics (HAC: 1e-3).
        preact_l2: weight of the tanh-argument penalty ``mean(z ** 2)`` on every level's actor
            (:class:`~hacx_torchrl.HACLoss`'s ``preact_l2``; not pi_e's); HAC: 0 (none).
        target_margin: every level's clipped TD targets lie in ``[-(1 - m) H, 0]``
            (:class:`~hacx_torchrl.HACLoss`'s ``target_margin``; not pi_e's); HAC: 0.
        min_buffer: a level learns only once its buffer holds more than this (HAC: 250).
        eval_every: training episodes between evaluations (HAC: 100).
        test_episodes: greedy test episodes per evaluation (the paper: 50; HAC: 100).
        checkpoint_every: training episodes between checkpoints (0: only at the end).
        episodes_to_store, max_buffer_size: replay sizes (HAC's formula, capped).
        seed: seeds torch, numpy, the env and the collector.
        device: where the learning step runs: the networks, their optimizers, the replay
            storage and its sampling (``"cpu"``, ``"cuda"``, ``"cuda:1"``...). The collector
            acts with numpy copies of the actors, taken again after every episode's updates;
            the RND curriculum stays on the CPU.
        learn_threads: threads for the learning step's independent parts (each level's updates;
            the RND update then pi_e's); the result does not depend on it (1: all in order).
        learn_processes: processes for the levels' updates (CPU only; 1: this one). With 2, a
            :class:`~hacx_torchrl.learner_process.LearnerProcess` takes levels' updates from the
            top down while this process runs the RND and pi_e's then the levels from the bottom
            up, on networks and optimizer state in shared memory: the same updates on the same
            batches, without threads' GIL. Levels whose update draws random numbers (CHAC's
            curiosity) stay here. Not with ``learn_threads > 1``.
        explore_reward: when pi_e's RND reward is judged (``D.EXPLORE_REWARDS``): ``"current"``
            recomputes it at every sample with the current predictor; ``"stored"`` judges each
            row once when it is stored, with its phase's predictor, and keeps it (HAC's code
            stores rewards with the transition).
        collect: how training episodes are collected (``D.COLLECTS``): ``"serial"`` (HAC's:
            collect, then learn) or ``"ahead"``: the next episode runs in a
            :class:`~hacx_torchrl.collector_process.CollectorProcess` while this one's updates
            run, acting with the actors from before them (a one-episode policy lag; a second
            core's throughput). Evaluations use this process's collector and current actors.
            A resumed ``"ahead"`` run does not replay its uninterrupted twin exactly (the episode
            in flight at the checkpoint is collected again, with the checkpoint's actors).
        map_resolution: cell size (goal-space units, metres for (x, y)) of the visitation
            map: the CSV's ``visited_cells`` counts the distinct cells reached so far, and
            with an RND curriculum ``maps/phase_<k>.npz`` keeps each phase's RND goal map
            (where states count as "new" when the phase starts) and the states visited
            during the phase (the paper's Fig. 4).
        progress: show a tqdm bar.
    """

    episodes: int = D.EPISODES
    max_steps: int | None = None
    pretrain_episodes: int = D.PRETRAIN_EPISODES
    updates: int = D.UPDATES
    batch_size: int = D.BATCH_SIZE
    lr: float = D.LR
    preact_l2: float = D.PREACT_L2
    target_margin: float = D.TARGET_MARGIN
    min_buffer: int = D.MIN_BUFFER
    eval_every: int = D.EVAL_EVERY
    test_episodes: int = D.TEST_EPISODES
    checkpoint_every: int = D.CHECKPOINT_EVERY
    episodes_to_store: int = D.EPISODES_TO_STORE
    max_buffer_size: int = D.MAX_BUFFER_SIZE
    seed: int = 0
    device: str = "cpu"
    learn_threads: int = 1  # 2 threads measured slower on 2 quiet cores (docs/benchmarks.md)
    learn_processes: int = 1  # off by default: a second process pays only on a free core (docs/benchmarks.md)
    explore_reward: str = D.EXPLORE_REWARD
    collect: str = D.COLLECT
    map_resolution: float = D.MAP_RESOLUTION
    progress: bool = True

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> TrainerConfig:
        """Check every field (done on construction; call again after changing one)."""
        def bad(name, allowed):
            raise ValueError(f"TrainerConfig.{name} must be {allowed}, got {getattr(self, name)!r}")

        for name in ("episodes", "pretrain_episodes", "updates", "min_buffer", "checkpoint_every", "seed"):
            if not _is_int(getattr(self, name)) or getattr(self, name) < 0:
                bad(name, "an int >= 0")
        for name in ("batch_size", "eval_every", "test_episodes", "episodes_to_store", "max_buffer_size", "learn_threads",
                     "learn_processes"):
            if not _is_int(getattr(self, name)) or getattr(self, name) < 1:
                bad(name, "an int >= 1")
        if self.max_steps is not None and (not _is_int(self.max_steps) or self.max_steps < 0):
            bad("max_steps", "an int >= 0 or None")
        for name in ("lr", "map_resolution"):
            v = getattr(self, name)
            if not _is_real(v) or not math.isfinite(v) or v <= 0:
                bad(name, "a finite number > 0")
        if not _is_real(self.preact_l2) or not math.isfinite(self.preact_l2) or self.preact_l2 < 0:
            bad("preact_l2", "a finite number >= 0")
        if not _is_real(self.target_margin) or not 0 <= self.target_margin <= 0.5:
            bad("target_margin", "a number in [0, 0.5]")
        if self.explore_reward not in D.EXPLORE_REWARDS:
            bad("explore_reward", " or ".join(map(repr, D.EXPLORE_REWARDS)))
        if self.collect not in D.COLLECTS:
            bad("collect", " or ".join(map(repr, D.COLLECTS)))
        try:
            device = torch.device(self.device)
        except (RuntimeError, TypeError):
            bad("device", "a torch device such as 'cpu' or 'cuda'")
        if self.learn_processes > 2:
            bad("learn_processes", "1 or 2")
        if self.learn_processes > 1 and (device.type != "cpu" or self.learn_threads > 1):
            bad("learn_processes", "1 unless device is 'cpu' and learn_threads is 1 (shared memory is CPU memory; "
                                   "threads or a process, not both)")
        return self


def exploration_batch(batch: TensorDictBase, rnd: RNDCurriculum, *, stored: bool = False,
                      new: torch.Tensor | None = None) -> TensorDictBase:
    """HACx's Future/Present Exploration MDP rewards for pi_e, by default recomputed with the current RND phase.

    Hindsight-action rows get 0 if the state reached is "new", else -1, and stop
    bootstrapping where new (reaching a new region ends the exploration task, like a
    goal: this project's choice, the paper's UMDP convention); subgoal-test rows keep
    their penalty -H. With ``stored=True`` the rows' own ``rnd.out_keys[0]`` (written by
    ``rnd`` when they were stored, ``TrainerConfig.explore_reward="stored"``) is used instead;
    with ``new`` (bool, one per row) that judgement is given and ``rnd`` is not called.
    """
    penalty = (batch.get("transition_type") == int(TransitionType.SUBGOAL_TEST)).unsqueeze(-1)
    reward = batch.get(("next", "reward"))
    if new is not None:  # judged already (the Trainer's per-phase cache)
        r_new = new.to(reward.device).float().sub(1.0).reshape(reward.shape)
    else:
        if not stored:
            batch = rnd(batch)  # the curriculum's replay path
        r_new = batch.get(rnd.out_keys[0]).to(reward.device)  # the RND may sit on another device
    batch.set(("next", "reward"), torch.where(penalty, reward, r_new))
    batch.set(("next", "no_bootstrap"), penalty | (r_new == 0))
    return batch


class _Learner:
    """Losses and optimizers of one actor/critic pair.

    Two ways through the same update (HAC's DDPG step: the critic on the clipped TD(0)
    target, then the actor against the updated critic, Adam on each):

    - :meth:`update` takes a sampled TensorDict through :class:`HACLoss`, the public TorchRL
      loss (the reference);
    - :meth:`update_tensors` runs the same arithmetic on plain tensors (``HACLoss.td_target``,
      ``value_loss``, ``with_preact_penalty``, ``extra_actor_loss``: the loss's own terms), reading
      the same keys through the modules' ``in_keys``. ``HACLoss`` re-selects, detaches and swaps
      functional parameters into the modules on every call (2-4 ms of a ~9 ms update on a
      3x64 net at batch 1024); the Trainer's learning step uses this path. Gradients are
      taken only where each step needs them (the actor step does not compute the critic's
      weight gradients, which the reference path detaches anyway).
    """

    def __init__(self, loss: HACLoss, *, lr: float) -> None:
        self.loss = loss
        actor, critic = loss.actor_network, loss.value_network
        self.actor_opt = FlatAdam(actor.parameters(), lr=lr)
        self.critic_opt = FlatAdam(critic.parameters(), lr=lr)
        self._actor, self._critic = actor.module, critic.module
        self._actor_params, self._critic_params = list(actor.parameters()), list(critic.parameters())
        self.actor_keys, self.critic_keys = list(actor.in_keys), list(critic.in_keys)  # critic: [..., "action"]
        self.keys = list(dict.fromkeys([*self.critic_keys, *(("next", k) for k in self.actor_keys),
                                        ("next", "reward"), ("next", "no_bootstrap")]))
        self.extra_keys = list(loss.extra_keys)  # the rows of the loss's extra actor term (a variant's)

    def update(self, batch: TensorDictBase, extra: TensorDictBase | None = None) -> dict[str, float]:
        """One update through :class:`HACLoss`; ``extra``: rows for its extra actor term (a variant's)."""
        # HAC: the critic first, then the actor against the updated critic.
        loss_value, meta = self.loss.loss_value(batch)
        self.critic_opt.zero_grad()
        loss_value.backward()
        self.critic_opt.step()
        loss_actor, _ = self.loss.loss_actor(batch)
        if extra is not None:
            loss_actor = loss_actor + self.loss.extra_actor_loss(
                self._actor, *(extra.get(k).detach() for k in self.extra_keys))
        self.actor_opt.zero_grad()
        loss_actor.backward()
        self.actor_opt.step()
        return {
            "loss_value": float(loss_value.detach()),
            "loss_actor": float(loss_actor.detach()),
            "q": float(meta["pred_value"].detach().mean()),
        }

    METRICS = ("loss_value", "loss_actor", "q")

    def update_tensors(self, b: dict, extra: tuple | None = None) -> torch.Tensor:
        """The update of :meth:`update` from a dict of tensors keyed like :attr:`keys`.

        ``extra``: the :attr:`extra_keys` tensors of the rows of the loss's extra actor term
        (:meth:`HACLoss.extra_actor_loss`, a variant's), added to the actor's loss.
        Returns ``[loss_value, loss_actor, q]`` as one detached tensor (no device sync).
        """
        inputs = [b[k] for k in self.actor_keys]
        with torch.no_grad():
            nxt = [b["next", k] for k in self.actor_keys]
            next_q = self._critic(*nxt, self._actor(*nxt))
            target = self.loss.td_target(b["next", "reward"], b["next", "no_bootstrap"], next_q)
        pred = self._critic(*[b[k] for k in self.critic_keys])
        loss_value = self.loss.value_loss(pred, target)
        self._step(self.critic_opt, self._critic_params, loss_value)
        z = self._actor.preactivation(*inputs)
        action = self._actor.squash(z, inputs[0])
        loss_actor = self.loss.with_preact_penalty(-self._critic(*inputs, action).mean(), z)
        if extra is not None:
            loss_actor = loss_actor + self.loss.extra_actor_loss(self._actor, *extra)
        self._step(self.actor_opt, self._actor_params, loss_actor)
        return torch.stack([loss_value.detach(), loss_actor.detach(), pred.detach().mean()])

    @staticmethod
    def _step(opt: torch.optim.Optimizer, params: list, loss: torch.Tensor) -> None:
        for p, g in zip(params, torch.autograd.grad(loss, params)):
            p.grad = g
        opt.step()

    def state_dict(self) -> dict:
        return {"actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict()}

    def load_state_dict(self, sd: dict) -> None:
        self.actor_opt.load_state_dict(sd["actor_opt"])
        self.critic_opt.load_state_dict(sd["critic_opt"])


class Trainer:
    """Trains a :class:`Hierarchy` with HAC's schedule; HACx and CHAC add their exploration parts.

    Each training episode is collected whole by a :class:`HierarchicalCollector`; its
    transitions go to one replay buffer per level (plus, with an exploration head,
    the top level's hindsight-action and penalty rows to pi_e's buffer); the RND
    curriculum records the visited states and advances every N episodes; then, past
    the pre-training episodes, each level makes ``updates`` DDPG updates. Every
    ``eval_every`` episodes, ``test_episodes`` greedy episodes measure the success rate
    and the average closest distance to the goal (the paper's metric). One CSV row per
    training episode and per evaluation, checkpoints with everything needed to resume.

    Per-level columns: ``loss_value/<level>``, ``loss_actor/<level>`` and ``q/<level>``
    (means over the episode's updates; a ``loss_actor`` pinned at ``H`` means the actor
    sits where its critic says every subgoal fails). With RND: ``rnd_phase`` and
    ``new_frac/explore``, the share of pi_e's sampled rows that reached a "new" state
    under the current phase, pi_e's only positive signal (near 0: pi_e learns nothing
    but avoiding subgoal-test penalties).

    Examples:
        >>> import tempfile, hacx_envs
        >>> from hacx_torchrl import GoalEnv, Hierarchy, preset
        >>> from hacx_torchrl.trainer import Trainer, TrainerConfig
        >>> env = GoalEnv(hacx_envs.load("point", "reacher"))
        >>> agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
        >>> cfg = TrainerConfig(episodes=3, pretrain_episodes=1, updates=2, batch_size=32,
        ...                     eval_every=3, test_episodes=1, progress=False)
        >>> log = Trainer(env, agent, cfg, run_dir=tempfile.mkdtemp()).train()
        >>> log[log["kind"] == "train"]["episode"].tolist()
        [0, 1, 2]
    """

    def __init__(
        self,
        env: GoalEnv,
        hierarchy: Hierarchy,
        config: TrainerConfig,
        *,
        run_dir: str,
        rnd: RNDCurriculum | None = None,
        run_config: dict[str, Any] | None = None,
        extensions: Sequence[Extension] = (),
    ) -> None:
        self.config = config.validate()
        self.env, self.agent, self.run_dir = env, hierarchy, run_dir
        self.extensions = list(extensions)
        hc = hierarchy.config
        if hc.explores and rnd is None:
            spec = env.hierarchy_spec.end_goal
            rnd = RNDCurriculum(input_low=spec.low, input_high=spec.high, seed=config.seed)
        self.rnd = rnd if hc.explores else None
        self._seed_everything(config.seed)
        serial = [type(e).__name__ for e in self.extensions if e.needs_serial_collection]
        if config.collect == "ahead" and serial:
            raise ValueError(f"TrainerConfig.collect: 'ahead' collects in a copy of the collector, whose state the "
                             f"extensions {serial} keep in this one; use 'serial'")
        self.collector = HierarchicalCollector(env, hierarchy, frames_per_batch=1, extensions=self.extensions)
        self.collector.set_seed(config.seed)
        self.device = torch.device(config.device)
        hierarchy.to(self.device)  # after the collector: it keeps numpy copies of what it needs
        self.buffers = make_replay_buffers(
            hierarchy, episodes_to_store=config.episodes_to_store, max_size=config.max_buffer_size, device=self.device
        )
        clip = not any(hc.curious)  # CHAC's code does not clip the target
        self.learners = []
        for i, lvl in enumerate(hierarchy.levels):
            loss = HACLoss(lvl.actor, lvl.critic, q_bound=lvl.q_bound, gamma=hc.gamma, clip_target=clip,
                           preact_l2=config.preact_l2, target_margin=config.target_margin)
            for ext in self.extensions:
                loss = ext.make_loss(self, i, loss)
            self.learners.append(_Learner(loss, lr=config.lr))
        top = hierarchy.levels[-1]
        self.explorer = None
        if self.rnd is not None:
            self.explorer = _Learner(HACLoss(top.explore_actor, top.explore_critic, q_bound=top.q_bound, gamma=hc.gamma,
                                             clip_target=True), lr=config.lr)
            # pi_e's rows are a subset of the top level's: the same capacity
            self.explore_buffer = make_replay_buffer(self.buffers[-1].storage.max_size, device=self.device)
        self.curiosity = [
            CuriosityReward(hierarchy.task_spec.state_dim, lvl.action_dim, eta=hc.eta, lr=config.lr,
                            err_list_size=rb.storage.max_size).to(self.device) if curious else None
            for lvl, rb, curious in zip(hierarchy.levels, self.buffers, hc.curious)
        ]
        self.logger = CSVLogger(run_dir, config=run_config)
        self.logger.keep(0)  # a fresh run: a stale log (no checkpoint) is replaced at the first row
        eg = env.hierarchy_spec.end_goal
        self._map_low = eg.low[:2]
        shape = tuple(np.maximum(1, np.ceil((eg.high[:2] - eg.low[:2]) / config.map_resolution)).astype(int))
        self.visits = np.zeros(shape, dtype=np.int64)  # all training episodes
        self.phase_visits = np.zeros(shape, dtype=np.int64)  # the current RND phase
        if self.rnd is not None:
            self._goal_map = self.rnd_goal_map()
        self._rnd_pending = 0  # stored episodes not yet counted by the RND curriculum
        self._new: tuple[int, torch.Tensor] | None = None  # (RND phase, which of pi_e's slots reach "new" then)
        self._unjudged: list[torch.Tensor] = []  # pi_e's slots written since they were last judged
        self._pool: ThreadPoolExecutor | None = None  # learn()'s threads, made at first use
        self._proc: LearnerProcess | None = None  # learn()'s second process (learn_processes=2), made at first use
        # the levels it may take: those whose update draws from torch's RNG stay here, in order (the same stream)
        self._movable = {f"level_{i}": learner for i, (learner, cur) in enumerate(zip(self.learners, self.curiosity))
                         if cur is None}
        self.episode = 0  # training episodes done
        self.total_steps = 0
        self.wall_time = 0.0

    @staticmethod
    def _seed_everything(seed: int) -> None:
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

    # ----- the loop -----
    def train(self, until: int | None = None):
        """Train to the budget; ``until`` stops after that many training episodes instead, as a pause does.

        Stopping short of the budget skips the budget's final evaluation and checkpoint, so a
        run's first ``until`` episodes log exactly what the full run logged for them (the
        golden-log tests). Serial collection only: an episode collected ahead would be lost.
        """
        cfg = self.config
        if until is not None and cfg.collect == "ahead":
            raise ValueError("Trainer.train: until needs collect='serial' (an episode collected ahead would be lost)")
        self._drop_stale_maps()
        bar = tqdm(total=cfg.episodes, initial=self.episode, disable=not cfg.progress, desc="train")
        if self.episode == 0:
            self.evaluate()
        ahead = CollectorProcess(self.collector) if cfg.collect == "ahead" and not self._done() else None
        try:
            if ahead is not None:
                ahead.request(self.agent)
            while not self._done() and (until is None or self.episode < until):
                self._train_episode(ahead, bar)
        finally:
            if ahead is not None:
                ahead.close()
            self.close()
        bar.close()
        return self.logger.read()

    def _done(self, episodes: int = 0, steps: int = 0) -> bool:
        """Is the budget spent (after ``episodes`` more training episodes of ``steps`` actions in all)?"""
        cfg = self.config
        return self.episode + episodes >= cfg.episodes or (
            cfg.max_steps is not None and self.total_steps + steps >= cfg.max_steps)

    def _train_episode(self, ahead: CollectorProcess | None, bar: tqdm) -> None:
        """One training episode: collect (or take the one collected ahead), store, learn, log."""
        cfg = self.config
        t0 = time.perf_counter()
        if ahead is None:
            batch = self.collector.rollout()  # one whole training episode
        else:
            batch = ahead.result()
            if not self._done(1, int(batch["episodes", "steps"].sum())):  # the next one, with the actors before
                ahead.request(self.agent)  # this one's updates
        self.store(batch)
        t1 = time.perf_counter()
        metrics = self.learn()
        t2 = time.perf_counter()
        ep = batch["episodes"]
        self.total_steps += int(ep["steps"].sum())
        self.wall_time += t2 - t0
        row = {
            "episode": self.episode, "kind": "train", "total_steps": self.total_steps,
            "success": float(ep["success"].float().mean()),
            "closest_distance": float(ep["closest_distance"].mean()), "steps": int(ep["steps"].sum()),
            "flips": int(ep["flips"].sum()), "explore": bool(ep["explore"].any()),
            "collect_time": t1 - t0, "learn_time": t2 - t1, "wall_time": self.wall_time, **metrics,
        }
        row["visited_cells"] = int((self.visits > 0).sum())
        for ext in self.extensions:
            ext.on_log(self, row, ep)
        if self.rnd is not None:
            row["rnd_phase"] = self.rnd.phase
        self.logger.log(row)
        self.episode += 1
        bar.update(1)
        last = self._done()
        if self.episode % cfg.eval_every == 0 or last:
            ev = self.evaluate()
            bar.set_postfix(success=f"{ev['success']:.2f}", dist=f"{ev['closest_distance']:.2f}")
        if (cfg.checkpoint_every and self.episode % cfg.checkpoint_every == 0) or last:
            self.save_checkpoint()

    def store(self, batch: TensorDictBase) -> None:
        """Extend the per-level buffers; feed the RND curriculum the visited states (its update is in :meth:`learn`)."""
        top = self.agent.num_levels - 1
        for part in split_batch(batch):
            for i, rb in enumerate(self.buffers):
                td = part[level_key(i)]
                if td.numel():
                    rb.extend(td.to(self.device))
            for ext in self.extensions:
                ext.on_store(self, part)
            visited = part["visited", "achieved_goal"]
            cells = self.map_cells(visited.numpy())
            np.add.at(self.visits, cells, 1)
            np.add.at(self.phase_visits, cells, 1)
            if self.rnd is not None:
                td = part[level_key(top)]
                keep = td["transition_type"] != int(TransitionType.HINDSIGHT_GOAL)
                if keep.any():
                    rows = td[keep]
                    if self.config.explore_reward == "stored":
                        rows = self.rnd(rows)  # judged now, by this phase's predictor (updated in learn())
                    slots = self.explore_buffer.extend(rows.to(self.device))
                    if self._new is not None:  # until the first judgement every row is judged anyway
                        self._unjudged.append(slots)
                self.rnd.record(visited)
                self._rnd_pending += part["episodes"].numel()  # counted (and a phase ended) in learn()

    def _drop_stale_maps(self) -> None:
        # phase maps a killed run wrote after its checkpoint (or a stale run's): rewritten as the phases end
        done = self.rnd.phase if self.rnd is not None else 0
        for path in glob.glob(os.path.join(self.run_dir, "maps", "phase_*.npz")):
            if int(os.path.basename(path)[len("phase_"):-len(".npz")]) >= done:
                os.remove(path)

    def map_cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the visitation-map cells of goal-space points (x, y)."""
        idx = np.floor((points[:, :2] - self._map_low) / self.config.map_resolution).astype(int)
        idx = np.clip(idx, 0, np.array(self.visits.shape) - 1)
        return idx[:, 0], idx[:, 1]

    def rnd_goal_map(self) -> np.ndarray:
        """Boolean map: which cell centres the RND curriculum counts as "new" now."""
        res, (nx, ny) = self.config.map_resolution, self.visits.shape
        xs = self._map_low[0] + res * (np.arange(nx) + 0.5)
        ys = self._map_low[1] + res * (np.arange(ny) + 0.5)
        grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
        full = np.zeros((grid.shape[0], self.env.hierarchy_spec.end_goal.dim))
        full[:, :2] = grid  # other goal dimensions (if any) at 0
        return self.rnd.is_new(torch.as_tensor(full, dtype=torch.float32)).reshape(nx, ny).numpy()

    def _save_phase_maps(self, phase: int) -> None:
        os.makedirs(os.path.join(self.run_dir, "maps"), exist_ok=True)
        np.savez_compressed(
            os.path.join(self.run_dir, "maps", f"phase_{phase}.npz"),
            goal_map=self._goal_map, visits=self.phase_visits, low=self._map_low,
            resolution=self.config.map_resolution, episode=self.episode,
        )
        self._goal_map = self.rnd_goal_map()
        self.phase_visits[:] = 0

    def learn(self) -> dict[str, float]:
        """The learning step after an episode (call it once per :meth:`store`).

        1. The RND curriculum counts the stored episodes; when a phase ends, its predictor
           update runs here (logged as ``rnd_*``, its cost as ``rnd_update_time``).
        2. Past the pre-training episodes, each level whose buffer holds more than
           ``min_buffer`` rows makes ``updates`` DDPG updates, and so does pi_e, with its
           rewards recomputed under the RND phase that step 1 left.

        All batches' indices are drawn first, in level order, from torch's global RNG: the
        very indices ``updates`` calls of ``rb.sample(batch_size)`` per level would draw,
        then gathered in one storage read per buffer. The levels' updates are independent
        of each other (own networks, optimizers and batches), so with ``learn_threads > 1``
        they run side by side in threads (torch releases the GIL inside its kernels); the
        result does not depend on the thread count.
        """
        cfg, metrics = self.config, {}
        learning = self.episode >= cfg.pretrain_episodes
        jobs = []
        if learning:
            for i, (rb, learner, cur) in enumerate(zip(self.buffers, self.learners, self.curiosity)):
                if len(rb) > cfg.min_buffer:
                    jobs.append((i, learner, cur, self.draw(rb)))
        explore = learning and self.explorer is not None and len(self.explore_buffer) > cfg.min_buffer
        idx_e = self.draw(self.explore_buffer) if explore else None
        # the extensions' rows for a level's extra actor term, drawn after the levels' (a fixed order)
        jobs = [(f"level_{i}", learner, cur, draw, *(d for ext in self.extensions for d in ext.actor_draws(self, i)))
                for i, learner, cur, draw in jobs]

        def curriculum_then_explorer() -> dict[str, float]:
            out = self._end_rnd_episodes()
            if explore:
                rb, idx = idx_e
                judged = self._judge(rb)  # after the RND update: which rows reach "new" now
                rows = exploration_batch(_gather(rb, idx), self.rnd, new=judged[idx.reshape(-1)])
                # share of sampled rows that reached a "new" state: pi_e's only positive signal
                new = float((rows.get(("next", "reward")) == 0).float().mean())
                out.update({**self._run_updates("explore", self.explorer, None, rows), "new_frac/explore": new})
            return out

        tasks = [curriculum_then_explorer] if self.rnd is not None else []
        tasks += [lambda job=job: self._run_updates(*job[:3], *(_gather(*draw) for draw in job[3:])) for job in jobs]
        if cfg.learn_processes > 1 and any(job[0] in self._movable for job in jobs):
            results = self._learn_in_processes(tasks, jobs)
        elif cfg.learn_threads > 1 and len(tasks) > 1:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(cfg.learn_threads, thread_name_prefix="learn")
            results = [f.result() for f in [self._pool.submit(t) for t in tasks]]
        else:
            results = [t() for t in tasks]
        for r in results:
            metrics.update(r)
        return metrics

    def _learn_in_processes(self, tasks: list, jobs: list) -> list[dict[str, float]]:
        """``tasks``' results, the levels' ``jobs`` (the last tasks) shared with the :class:`LearnerProcess`."""
        proc = self._learner_process()
        first = len(tasks) - len(jobs)
        moved = {first + j for j, job in enumerate(jobs) if job[0] in self._movable}
        proc.begin(len(tasks))
        for t in sorted(moved, reverse=True):  # the process takes them from the top down ...
            name, learner, _, *draws = jobs[t - first]
            rows = [_gather(*draw) for draw in draws]  # only the keys the updates read are staged
            proc.submit(t, name, rows[0].select(*learner.keys),
                        *(r.select(*learner.extra_keys) for r in rows[1:]))
        results = {}
        for t, task in enumerate(tasks):  # ... and this process in order, from the bottom up
            if t not in moved:
                results[t] = task()
            elif proc.claim(t):
                name, learner, cur, *_ = jobs[t - first]
                results[t] = self._run_updates(name, learner, cur, *proc.staged(t))
        results.update(proc.finish())
        return [results[t] for t in range(len(tasks))]

    def _learner_process(self) -> LearnerProcess:
        """The :class:`LearnerProcess`, (re)started when its shared state was replaced (a checkpoint's load)."""
        if self._proc is not None and not self._proc.valid():
            self.close()
        if self._proc is None:
            movable = self._movable
            share = [x for lr in movable.values() for x in (lr._actor, lr._critic, lr.actor_opt, lr.critic_opt)]
            self._proc = LearnerProcess(lambda name, rows, extra: self._run_updates(
                name, movable[name], None, rows, extra), share=share)
        return self._proc

    def close(self) -> None:
        """Stop the learning step's helpers (threads, the learner process); the next :meth:`learn` restarts them."""
        if self._proc is not None:
            self._proc.close()
            self._proc = None
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def draw(self, rb) -> tuple:
        """``(buffer, indices [updates, batch])``: what ``updates`` calls of ``rb.sample`` would draw."""
        n = min(len(rb), self.config.batch_size)
        return rb, torch.randint(0, len(rb), (self.config.updates, n), device=rb.storage.device)

    def _judge(self, rb) -> torch.Tensor:
        """Per slot of pi_e's buffer ``rb``: does the row's state reached count as new (its reward 0)
        under ``explore_reward``'s rule? A bool tensor ``[max_size]``, valid up to ``len(rb)``.

        A row's judgement changes only when the RND phase does (the predictor is frozen within a
        phase; a stored reward never changes): every row is judged once per phase, and then only
        the rows written since. The same values as judging each sampled batch (``exploration_batch``
        without ``new``), at ~1/40 of the RND forward passes of a learning step's 40 batches.
        """
        n, stored, device = len(rb), self.config.explore_reward == "stored", rb.storage.device
        if self._new is None or self._new[0] != self.rnd.phase:
            self._new = (self.rnd.phase, torch.zeros(rb.storage.max_size, dtype=torch.bool, device=device))
            slots = torch.arange(n, device=device)
        else:
            slots = torch.cat(self._unjudged) if self._unjudged else torch.zeros(0, dtype=torch.long, device=device)
        self._unjudged = []
        if len(slots):
            keys = ["transition_type", ("next", "reward"), *(self.rnd.out_keys if stored else self.rnd.in_keys)]
            rows = exploration_batch(rb.storage.get(slots).select(*keys), self.rnd, stored=stored)
            ha = rows.get("transition_type") == int(TransitionType.HINDSIGHT_ACTION)
            self._new[1][slots] = (ha & (rows.get(("next", "reward")).reshape(-1) == 0)).to(self._new[1].device)
        return self._new[1]

    def _run_updates(self, name: str, learner: _Learner, cur: CuriosityReward | None, rows,
                     extra=None) -> dict[str, float]:
        """``updates`` updates of one learner on its gathered rows (``[updates * batch]``); ``extra``:
        rows for its loss's extra actor term (a variant's), split the same way."""
        acc, n = [], self.config.updates
        parts = [None] * n if extra is None else [
            tuple(p.get(k) for k in learner.extra_keys) for p in extra.split(extra.shape[0] // n)]
        for part, im in zip(rows.split(rows.shape[0] // n), parts):
            if cur is not None:
                cur.mix(part)  # the bonus uses the forward model before its update (CHAC)
            acc.append(learner.update_tensors({k: part.get(k) for k in learner.keys}, im))
            if cur is not None:
                cur.update(part)
        means = torch.stack(acc).mean(0).tolist()  # one device sync per level and episode
        return {f"{key}/{name}": v for key, v in zip(_Learner.METRICS, means)}

    def _end_rnd_episodes(self) -> dict[str, float]:
        """Count the stored episodes in the RND curriculum; its predictor update when a phase ends."""
        if self.rnd is None or not self._rnd_pending:
            return {}
        phase = self.rnd.phase
        self.rnd.end_episode(self._rnd_pending)
        self._rnd_pending = 0
        if self.rnd.phase == phase:
            return {}
        self._save_phase_maps(phase)
        m = self.rnd.last_metrics
        return {"rnd_update_time": m["time_s"], **{f"rnd_{k}": m[k] for k in
                ("loss_before", "loss_after", "frac_new_before", "frac_new_after", "num_visited")}}

    def evaluate(self) -> dict[str, float]:
        ep = self.collector.evaluate(self.config.test_episodes)
        row = {
            "episode": self.episode, "kind": "eval", "total_steps": self.total_steps,
            "success": float(ep["success"].float().mean()), "closest_distance": float(ep["closest_distance"].mean()),
            "steps": int(ep["steps"].sum()), "flips": int(ep["flips"].sum()), "wall_time": self.wall_time,
        }
        self.logger.log(row)
        return row

    # ----- state and checkpoints -----
    def state_dict(self) -> dict:
        """The trainer's own state: its counters and visitation maps (the components save theirs)."""
        return {
            "counters": {
                "episode": self.episode, "total_steps": self.total_steps, "wall_time": self.wall_time,
                "log_rows": self.logger.rows, "buffer_sizes": [len(rb) for rb in self.buffers],
            },
            "maps": {"visits": torch.from_numpy(self.visits.copy()), "phase_visits": torch.from_numpy(self.phase_visits.copy()),
                     "goal_map": torch.from_numpy(self._goal_map.copy()) if self.rnd is not None else None},
        }

    def load_state_dict(self, state: dict) -> None:
        maps, counters = state["maps"], state["counters"]
        for name in ("visits", "phase_visits"):
            if tuple(maps[name].shape) != getattr(self, name).shape:
                raise ValueError(f"Trainer.load_state_dict: {name} map {tuple(maps[name].shape)}, expected {self.visits.shape}")
            getattr(self, name)[:] = maps[name].numpy()
        if self.rnd is not None:
            self._goal_map = maps["goal_map"].numpy().copy()
        self.episode, self.total_steps, self.wall_time = counters["episode"], counters["total_steps"], counters["wall_time"]
        self.logger.keep(counters["log_rows"])

    def save_checkpoint(self) -> str:
        """Write ``<run_dir>/checkpoint`` (see :mod:`hacx_torchrl.checkpoint`)."""
        return save_checkpoint(self)

    @staticmethod
    def latest_checkpoint(run_dir: str) -> str | None:
        """The folder of the newest complete checkpoint in ``run_dir``, if any."""
        return latest_checkpoint(run_dir)

    def load_checkpoint(self) -> bool:
        """Restore from the run folder's newest valid checkpoint if any (reads only; see :mod:`hacx_torchrl.checkpoint`)."""
        return load_checkpoint(self)


def _gather(rb, idx: torch.Tensor) -> TensorDictBase:
    # one storage read for all of an episode's batches of a buffer: [updates * batch] rows
    return rb.storage.get(idx.reshape(-1))
