"""HAC's hierarchical episode loop as a TorchRL collector.

The loop mirrors the reference ``Layer.train`` recursion (see
``docs/algorithm.md``): per-step state lives in numpy arrays and frozen numpy
copies of the actors; TensorDicts are built once per batch.
"""

from __future__ import annotations

import math
from typing import Any, Iterator

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from hacx_torchrl.extensions import Extension
from hacx_torchrl.goal_env import GoalEnv
from hacx_torchrl.hierarchy import Hierarchy
from hacx_torchrl.level import action_box
from hacx_torchrl.transition import TransitionType

__all__ = ["HierarchicalCollector", "split_batch", "level_key"]

_HA, _HG, _ST = (int(t) for t in TransitionType)


def level_key(index: int) -> str:
    """Key of level ``index``'s transitions in a collected batch: ``"level_<index>"``."""
    return f"level_{index}"


def split_batch(batch: TensorDictBase) -> list[TensorDictBase]:
    """One TensorDict per worker: a single collector's batch, or a MultiSyncCollector stack."""
    return [batch] if batch.batch_dims == 0 else list(batch.unbind(0))


class _TransitionStore:
    """Growable preallocated arrays for one level's transitions of the current batch."""

    def __init__(self, obs_dim: int, goal_dim: int, action_dim: int, capacity: int = 1024) -> None:
        self.dims = (obs_dim, goal_dim, action_dim)
        self.n = 0
        self._alloc(capacity)

    def _alloc(self, capacity: int) -> None:
        o, g, a = self.dims
        old = getattr(self, "obs", None)
        new = dict(
            obs=np.empty((capacity, o)), goal=np.empty((capacity, g)), action=np.empty((capacity, a)),
            next_obs=np.empty((capacity, o)), achieved=np.empty((capacity, g)), reward=np.empty(capacity),
            no_bootstrap=np.empty(capacity, dtype=bool), ttype=np.empty(capacity, dtype=np.int64),
            episode=np.empty(capacity, dtype=np.int64),
        )
        if old is not None:
            for name, arr in new.items():
                arr[: self.n] = getattr(self, name)[: self.n]
        self.__dict__.update(new)
        self.capacity = capacity

    def add(self, obs, goal, action, next_obs, achieved, reward: float, no_bootstrap: bool, ttype: int, episode: int):
        n = self.n
        if n == self.capacity:
            self._alloc(2 * self.capacity)
        self.obs[n] = obs
        self.goal[n] = goal
        self.action[n] = action
        self.next_obs[n] = next_obs
        self.achieved[n] = achieved
        self.reward[n] = reward
        self.no_bootstrap[n] = no_bootstrap
        self.ttype[n] = ttype
        self.episode[n] = episode
        self.n = n + 1

    def add_block(self, obs, goal, action, next_obs, achieved, reward, no_bootstrap, ttype: int, episode: int):
        m = len(obs)
        while self.n + m > self.capacity:
            self._alloc(2 * self.capacity)
        s = slice(self.n, self.n + m)
        self.obs[s], self.goal[s], self.action[s] = obs, goal, action
        self.next_obs[s], self.achieved[s] = next_obs, achieved
        self.reward[s], self.no_bootstrap[s] = reward, no_bootstrap
        self.ttype[s], self.episode[s] = ttype, episode
        self.n += m

    def pop_tensordict(self, level: int) -> TensorDict:
        n = self.n
        f32 = lambda x: torch.from_numpy(np.ascontiguousarray(x[:n], dtype=np.float32))  # noqa: E731
        goal = f32(self.goal)
        td = TensorDict(
            {
                "observation": f32(self.obs),
                "goal": goal,
                "action": f32(self.action),
                "level": torch.full((n,), level, dtype=torch.int64),
                "transition_type": torch.from_numpy(self.ttype[:n].copy()),
                "episode": torch.from_numpy(self.episode[:n].copy()),
                "next": {
                    "observation": f32(self.next_obs),
                    "goal": goal.clone(),
                    "achieved_goal": f32(self.achieved),
                    "reward": f32(self.reward).unsqueeze(-1),
                    "no_bootstrap": torch.from_numpy(self.no_bootstrap[:n].copy()).unsqueeze(-1),
                },
            },
            batch_size=[n],
        )
        self.n = 0
        return td


class _Sequence:
    """Scratch for one level's current sequence of <= H attempts (for hindsight goals)."""

    def __init__(self, obs_dim: int, goal_dim: int, action_dim: int, capacity: int) -> None:
        self.obs = np.empty((capacity, obs_dim))
        self.action = np.empty((capacity, action_dim))
        self.next_obs = np.empty((capacity, obs_dim))
        self.achieved = np.empty((capacity, goal_dim))
        self.n = 0

    def add(self, obs, action, next_obs, achieved) -> None:
        n = self.n
        self.obs[n], self.action[n], self.next_obs[n], self.achieved[n] = obs, action, next_obs, achieved
        self.n = n + 1


class HierarchicalCollector(Collector):
    """Runs whole hierarchical (HAC/HACx) episodes and yields tagged transitions per batch.

    A subclass of torchrl's :class:`~torchrl.collectors.Collector` with the same
    constructor, so ``MultiSyncCollector(collector_class=HierarchicalCollector, ...)``
    and ``RayCollector(collector_class=...)`` run it. ``policy`` is a
    :class:`~hacx_torchrl.Hierarchy`; the env is a :class:`~hacx_torchrl.GoalEnv`
    (or a callable returning one).

    Rules (HAC's reference code; ``docs/algorithm.md``): each level gets at most H
    attempts per goal and returns when its own or a higher goal is reached, the
    episode's action limit is hit, or H attempts are spent; hindsight-action
    transitions after every attempt; ``num_replay_goals`` hindsight goals per
    sequence (one random index plus the last) relabelling every transition of the
    sequence; subgoal testing with probability ``subgoal_test_prob``, a tested level
    testing all the way down, and the penalty ``-H`` (no bootstrap) only when the
    level below used all H attempts without reaching the subgoal; uniform random
    actions with probability ``random_action_prob``, otherwise Gaussian noise.
    HACx: with probability ``tau`` an episode's top level acts with pi_e.
    ``extensions``: :class:`~hacx_torchrl.extensions.Extension` s whose collector hooks this
    loop calls (the variants', e.g. :class:`~hacx_torchrl.variants.returns.Returns`); the
    attributes they read during an episode are the properties below the state methods.

    Test mode (``exploration_type=ExplorationType.DETERMINISTIC``, or
    :meth:`evaluate`): greedy everywhere, no transitions, the top level unlimited in
    attempts up to the action limit.

    A batch holds whole episodes, at least ``frames_per_batch`` primitive actions in
    all (episodes are never cut). It is a TensorDict with ``batch_size=[]``:

    - ``"level_<i>"``: level i's transitions, batch ``[N_i]``: ``"observation"``,
      ``"goal"``, ``"action"``, ``"level"``, ``"transition_type"``
      (:class:`~hacx_torchrl.TransitionType`), ``"episode"`` and ``"next"``:
      ``"observation"``, ``"goal"``, ``"achieved_goal"`` (the next state projected
      to level i's goal space), ``"reward"``, ``"no_bootstrap"``;
    - ``"episodes"``: one row per episode: ``"success"``, ``"closest_distance"``,
      ``"steps"``, ``"flips"``, ``"explore"`` (pi_e drove the top level), ``"episode"``, and
      the columns extensions add (float32 where they are floats);
    - ``"visited"``: one row per state of each episode, the initial one included:
      ``"achieved_goal"`` (end-goal projection) and ``"episode"``;
    - whatever entries extensions add (e.g. ``Returns``' ``"route"`` rows);
    - ``("collector", "traj_ids")``: the episode id of every primitive action, so
      torchrl's frame counts (``total_frames``) are primitive actions.

    Under ``MultiSyncCollector`` batches are stacked per worker (sizes differ): use
    :func:`split_batch`.

    Examples:
        >>> import hacx_envs
        >>> from hacx_torchrl import GoalEnv, Hierarchy, HierarchicalCollector, preset
        >>> env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
        >>> agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
        >>> collector = HierarchicalCollector(env, agent, frames_per_batch=50, total_frames=100)
        >>> batch = next(iter(collector))
        >>> sorted(batch["level_0"].keys())[:3]
        ['action', 'episode', 'goal']
        >>> collector.shutdown()
    """

    def __init__(self, create_env_fn: Any, policy: Hierarchy | None = None, *, frames_per_batch: int,
                 extensions: list[Extension] = (), **kwargs) -> None:
        if policy is not None and not isinstance(policy, Hierarchy):
            raise TypeError(f"HierarchicalCollector: policy must be a hacx_torchrl.Hierarchy, got {type(policy).__name__}")
        kwargs.setdefault("trust_policy", True)
        kwargs.setdefault("auto_register_policy_transforms", False)
        kwargs["use_buffers"] = False  # batch sizes vary: workers send fresh tensordicts
        kwargs.pop("return_same_td", None)
        super().__init__(create_env_fn, policy, frames_per_batch=frames_per_batch, **kwargs)
        agent = self.policy
        if not isinstance(agent, Hierarchy):
            raise TypeError(f"HierarchicalCollector: policy must be a hacx_torchrl.Hierarchy, got {type(agent).__name__}")
        env = self.env
        while not isinstance(env, GoalEnv) and hasattr(env, "base_env"):
            env = env.base_env
        if not isinstance(env, GoalEnv):
            raise TypeError(f"HierarchicalCollector: the env must be a hacx_torchrl.GoalEnv, got {type(self.env).__name__}")
        self.agent, self.goal_env = agent, env
        self._rng = np.random.default_rng()
        self._episode = 0
        self._eval_goals, self._eval_count = None, 0  # evaluate(goals=): the chosen end goals, in turn
        self._pinned = None  # set_actors(): numpy actors to use instead of the policy's
        #: optional ``fn(collector)`` called after every primitive action (rendering, debugging)
        self.on_step = None
        self._setup_levels()
        self.extensions = list(extensions)
        for ext in self.extensions:
            ext.setup(self)
        hooks = lambda name: [getattr(e, name) for e in self.extensions if Extension.overrides(e, name)]  # noqa: E731
        self._on_start, self._act_hooks, self._on_attempt = hooks("on_episode_start"), hooks("act"), hooks("on_attempt_end")
        self._on_action, self._on_end, self._on_batch = hooks("on_action"), hooks("on_episode_end"), hooks("on_batch")

    # ----- configuration, precomputed once -----
    def _setup_levels(self) -> None:
        spec, cfg, levels = self.goal_env.hierarchy_spec, self.agent.config, self.agent.levels
        self.k = k = len(levels)
        mf = self.max_frames_per_traj
        self.max_actions = int(mf) if mf is not None and 0 < mf < float("inf") else spec.max_actions
        self.horizon = [lvl.horizon for lvl in levels]
        self.low = [lvl.action_low.cpu().double().numpy() for lvl in levels]
        self.high = [lvl.action_high.cpu().double().numpy() for lvl in levels]
        self.box = [lvl.action_range for lvl in levels]  # None: the whole bounds; else (P, c, r) around the state
        self.noise_std = [lvl.noise * ((h - lo) / 2 if b is None else b[2])
                          for lvl, lo, h, b in zip(levels, self.low, self.high, self.box)]
        self.random_prob = [lvl.random_action_prob for lvl in levels]
        self.threshold = [spec.end_goal.threshold if i == k - 1 else spec.subgoal.threshold for i in range(k)]
        self.test_prob, self.tau, self.num_goals = cfg.subgoal_test_prob, cfg.tau, cfg.num_replay_goals
        self.proj_end, self.proj_sub = spec.project_end_goal, spec.project_subgoal
        # penalty_goals="also-subgoal": where a missed subgoal sits in level i's goal space (all of
        # it below the top; the end goal's coordinates of it on the top level)
        self.penalty_subgoal = cfg.penalty_goals == "also-subgoal" and k > 1
        sub, end = spec.subgoal, spec.end_goal
        if end.names and set(end.names) <= set(sub.names):
            self._end_in_sub = np.array([sub.names.index(n) for n in end.names])
        elif not end.names and not sub.names and end.dim == sub.dim:
            self._end_in_sub = slice(None)  # unnamed spaces: the same coordinates
        else:
            self._end_in_sub = None
        if self.penalty_subgoal:
            if self._end_in_sub is None:
                raise ValueError(f"HierarchicalCollector: penalty_goals='also-subgoal' needs the end goal's coordinates "
                                 f"{end.names or end.dim} among the subgoal's {sub.names or sub.dim}")
            self._goal_of_subgoal = [slice(None)] * (k - 1) + [self._end_in_sub]
        obs_dim = spec.state_dim
        self._stores = [_TransitionStore(obs_dim, lvl.goal_dim, lvl.action_dim) for lvl in levels]
        self._seqs = [_Sequence(obs_dim, lvl.goal_dim, lvl.action_dim, lvl.horizon) for lvl in levels]

    def new_store(self, level: int, capacity: int = 1024) -> _TransitionStore:
        """Growable arrays of level ``level``'s transition rows (``pop_tensordict`` makes a batch entry of them)."""
        lvl = self.agent.levels[level]
        return _TransitionStore(self.goal_env.hierarchy_spec.state_dim, lvl.goal_dim, lvl.action_dim, capacity)

    @property
    def test_mode(self) -> bool:
        return self.exploration_type in (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN)

    # ----- TorchRL collector API -----
    def iterator(self) -> Iterator[TensorDictBase]:
        while self._frames < self.total_frames:
            self._iter += 1
            batch = self.rollout()
            self._frames += batch["collector", "traj_ids"].numel()
            if self.post_collect_hook is not None:
                self.post_collect_hook(batch)
            yield batch

    def rollout(self) -> TensorDictBase:
        """Run whole episodes until at least ``frames_per_batch`` primitive actions."""
        return self._collect(self.frames_per_batch, test=self.test_mode)

    def evaluate(self, num_episodes: int, *, goals: np.ndarray | None = None) -> TensorDictBase:
        """Run ``num_episodes`` greedy test episodes; return their ``"episodes"`` stats.

        ``goals`` (``[n, end_goal_dim]``): end goals to test instead of the task's draws,
        episode ``j`` on ``goals[j % n]`` (e.g. how far along a maze the goal-conditioned
        hierarchy can go; the environment must support ``GoalEnv.reset_numpy(goal=)``).
        """
        if num_episodes < 1:
            raise ValueError(f"evaluate: num_episodes must be >= 1, got {num_episodes}")
        if goals is not None:
            goals = np.asarray(goals, dtype=np.float64)
            if goals.ndim != 2 or not len(goals):
                raise ValueError(f"evaluate: goals must be a non-empty [n, goal_dim] array, got shape {goals.shape}")
        self._eval_goals, self._eval_count = goals, 0
        try:
            return self._collect(0, test=True, num_episodes=num_episodes)["episodes"]
        finally:
            self._eval_goals = None

    def set_actors(self, actors: tuple[list, object | None] | None) -> None:
        """Act with these numpy actors (:meth:`Hierarchy.numpy_actors`'s output) from now on.

        By default every batch snapshots the policy's actors when it starts; a collector that
        does not own the learner's networks (e.g. in another process,
        :class:`~hacx_torchrl.collector_process.CollectorProcess`) is sent them instead.
        ``None``: back to snapshotting the policy.
        """
        self._pinned = actors

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        out = super().set_seed(seed, static_seed=static_seed)
        self._rng = np.random.default_rng(seed)
        return out

    def state_dict(self) -> dict:
        """The collector's own state: frame counters, its RNG, its episode id and its env's RNGs.

        The policy's weights are the :class:`~hacx_torchrl.Hierarchy`'s own state (saved by
        its owner), so unlike torchrl's default they are not repeated here.
        """
        sd = super().state_dict()
        sd.pop("policy_state_dict", None)
        sd["rng_state"] = self._rng.bit_generator.state
        sd["episode"] = self._episode
        sd["goal_env"] = self.goal_env.state_dict()
        for ext in self.extensions:
            if ext.state_key is not None:
                sd[ext.state_key] = ext.state_dict()
        return sd

    def load_state_dict(self, state_dict: dict, **kwargs) -> None:
        state_dict = dict(state_dict)
        rng_state = state_dict.pop("rng_state", None)
        goal_env = state_dict.pop("goal_env", None)
        for ext in self.extensions:
            if ext.state_key is not None:
                if ext.state_key not in state_dict:
                    raise ValueError(f"HierarchicalCollector.load_state_dict: no {ext.state_key!r} state for the "
                                     f"extension {type(ext).__name__}")
                ext.load_state_dict(state_dict.pop(ext.state_key))
        own = {*super().state_dict(), "policy_state_dict", "episode"}  # torchrl's keys and ours
        extra = [k for k in state_dict if k not in own]
        if extra:
            raise ValueError(f"HierarchicalCollector.load_state_dict: state {extra} belongs to an extension this "
                             f"collector does not have")
        self._episode = int(state_dict.pop("episode", self._episode))
        if "policy_state_dict" not in state_dict:
            kwargs["strict"] = False  # our own state_dict leaves the policy to its owner
        super().load_state_dict(state_dict, **kwargs)
        if rng_state is not None:
            self._rng.bit_generator.state = rng_state
        if goal_env is not None:
            self.goal_env.load_state_dict(goal_env)

    # ----- what extensions read during an episode (read-only views of the loop's state) -----
    @property
    def episode(self) -> int:
        """The current episode's id."""
        return self._episode

    @property
    def test(self) -> bool:
        """Is the current episode a greedy test episode?"""
        return self._test

    @property
    def explore(self) -> bool:
        """Does pi_e drive the current episode's top level (HACx; never in test episodes)?"""
        return self._explore

    @property
    def steps(self) -> int:
        """Primitive actions taken so far in the current episode."""
        return self._steps

    @property
    def trace(self) -> np.ndarray:
        """End-goal projections of the episode's states so far (``[:steps + 1]`` are valid)."""
        return self._trace

    @property
    def end_goal(self) -> np.ndarray:
        return self._end_goal

    @property
    def end_in_sub(self) -> np.ndarray | slice | None:
        """Where the end goal's coordinates sit in the subgoal space (``None``: they do not)."""
        return self._end_in_sub

    @property
    def status(self) -> list[bool]:
        """Per level: is its current goal reached by the last state?"""
        return self._status

    @property
    def actors(self) -> list:
        """The levels' numpy actors of the current batch (pi_g's, bottom first)."""
        return self._actors

    @property
    def rng(self) -> np.random.Generator:
        """The collector's own generator (its draws are part of a run's reproducible stream)."""
        return self._rng

    # ----- the episode loop -----
    def _collect(self, frames: int, test: bool, num_episodes: int | None = None) -> TensorDict:
        self._actors, self._explorer = self._pinned if self._pinned is not None else self.agent.numpy_actors()
        episodes, visited, steps = [], [], 0
        while (num_episodes is None and (steps < frames or not episodes)) or (
            num_episodes is not None and len(episodes) < num_episodes
        ):
            stats, trace = self._run_episode(test)
            episodes.append(stats)
            visited.append(trace)
            steps += stats["steps"]
        visited_goals = np.concatenate([v[0] for v in visited])
        visited_ep = torch.from_numpy(np.concatenate([v[1] for v in visited]))
        # one id per primitive action, so that torchrl's frame counts are actions
        traj = torch.cat([torch.full((e["steps"],), e["episode"], dtype=torch.int64) for e in episodes])
        out = {
            "episodes": TensorDict(  # floats as float32, others (bool, int) as they are
                {k: torch.tensor(v, dtype=torch.float32 if isinstance(v[0], float) else None)
                 for k, v in ((k, [e[k] for e in episodes]) for k in episodes[0])},
                batch_size=[len(episodes)],
            ),
            "visited": TensorDict(
                {"achieved_goal": torch.from_numpy(visited_goals.astype(np.float32)), "episode": visited_ep},
                batch_size=[len(visited_ep)],
            ),
            "collector": TensorDict({"traj_ids": traj.clone()}, batch_size=[]),
        }
        if not test:
            for i, store in enumerate(self._stores):
                out[level_key(i)] = store.pop_tensordict(i)
        for hook in self._on_batch:
            hook(self, out, test)
        out = TensorDict(out, batch_size=[])
        if self.worker_idx is not None:
            # In a worker process: one storage instead of ~50 tensors, each of which would
            # otherwise cross the process boundary with its own file-descriptor handshake.
            out = out.consolidate()
        return out

    def _run_episode(self, test: bool) -> tuple[dict, tuple[np.ndarray, np.ndarray]]:
        k = self.k
        goals = self._eval_goals if test else None
        state, end_goal = self.goal_env.reset_numpy(None if goals is None else goals[self._eval_count % len(goals)])
        self._eval_count += goals is not None
        self._end_goal = np.asarray(end_goal, dtype=np.float64)  # the top level's goal
        self._subgoals = np.full((k - 1, self.agent.task_spec.subgoal.dim), np.inf)  # levels < top: row i is level i's
        self._status = [False] * k
        self._max_level = -1
        self._maxed = [False] * k
        self._steps = 0
        self._success = False
        self._test = test
        self._explore = (not test) and self._explorer is not None and self._rng.random() < self.tau
        self._trace = np.empty((self.max_actions + 1, self._end_goal.shape[0]))
        self._trace[0] = self.proj_end(state)
        self._closest = float(np.linalg.norm(self._trace[0] - self._end_goal))
        for hook in self._on_start:
            hook(self, state)
        self._run_level(k - 1, state, subgoal_test=False)
        n = self._steps + 1
        stats = dict(
            success=self._success,
            closest_distance=self._closest,
            steps=self._steps,
            flips=self.goal_env.flips,
            explore=self._explore,
            episode=self._episode,
        )
        for hook in self._on_end:
            hook(self, stats)
        trace = (self._trace[:n].copy(), np.full(n, self._episode, dtype=np.int64))
        self._episode += 1
        return stats, trace

    def _act(self, i: int, state: np.ndarray, goal: np.ndarray, subgoal_test: bool) -> tuple[np.ndarray, bool]:
        for hook in self._act_hooks:  # an extension's action replaces the rule below
            out = hook(self, i, state, goal)
            if out is not None:
                return out
        if self._explore and i == self.k - 1:
            actor, goal = self._explorer, None  # pi_e(s): no goal input
        else:
            actor = self._actors[i]
        if self._test or subgoal_test:
            return actor(state, goal), subgoal_test
        rng = self._rng
        low, high = action_box(state, self.low[i], self.high[i], self.box[i])
        if rng.random() < self.random_prob[i]:
            action = rng.uniform(low, high)
        else:
            action = actor(state, goal) + rng.normal(0.0, self.noise_std[i])
            action = np.clip(action, low, high)
        return action, bool(rng.random() < self.test_prob)

    def _step(self, action: np.ndarray) -> np.ndarray:
        state = self.goal_env.step_numpy(action)
        self._steps += 1
        k, status = self.k, self._status
        pe = self.proj_end(state)
        self._trace[self._steps] = pe
        diff = pe - self._end_goal
        d = math.sqrt(float(diff @ diff))
        if d < self._closest:
            self._closest = d
        top_ok = bool((np.abs(diff) <= self.threshold[k - 1]).all())
        self._max_level = k - 1 if top_ok else -1
        status[k - 1] = top_ok
        if k > 1:
            # all lower levels' goals live in the subgoal space: one vectorised test
            ps = self.proj_sub(state)
            for hook in self._on_action:
                hook(self, ps)
            ok = (np.abs(self._subgoals - ps) <= self.threshold[0]).all(axis=1).tolist()
            status[: k - 1] = ok
            if not top_ok and True in ok:
                self._max_level = k - 2 - ok[::-1].index(True)
            self._proj = [ps] * (k - 1) + [pe]
        else:
            self._proj = [pe]
        if top_ok:
            self._success = True
        if self.on_step is not None:
            self.on_step(self)
        return state

    def _run_level(self, i: int, state: np.ndarray, subgoal_test: bool) -> np.ndarray:
        k, top, test = self.k, i == self.k - 1, self._test
        self._maxed[i] = False
        goal = self._end_goal if top else self._subgoals[i]  # constant while this level runs
        seq = self._seqs[i]
        seq.n = 0
        store = self._stores[i]
        H = self.horizon[i]
        attempts = 0
        while True:
            action, next_test = self._act(i, state, goal, subgoal_test)
            if i > 0:
                self._subgoals[i - 1] = action
                start = self._steps
                next_state = self._run_level(i - 1, state, next_test)
                for hook in self._on_attempt:
                    hook(self, i)
            else:
                next_state = self._step(action)
            attempts += 1
            if not test:
                reached = self._status[i]
                if i == 0 or self._status[i - 1]:
                    hindsight = action
                else:
                    hindsight = self._proj[i - 1]  # the subgoal reached in hindsight
                achieved = self._proj[i]
                store.add(state, goal, hindsight, next_state, achieved, 0.0 if reached else -1.0, reached, _HA, self._episode)
                if seq.n < seq.obs.shape[0]:
                    seq.add(state, hindsight, next_state, achieved)
                if i > 0 and next_test and self._maxed[i - 1]:
                    store.add(state, goal, action, next_state, achieved, -float(H), True, _ST, self._episode)
                    if self.penalty_subgoal:
                        self._penalty_as_goal(i, state, action, next_state, achieved, start)
            state = next_state
            out_of_attempts = attempts >= H and not (test and top)
            if self._max_level >= i or self._steps >= self.max_actions or out_of_attempts:
                if attempts >= H and not self._status[i]:
                    self._maxed[i] = True
                break
        if not test:
            self._hindsight_goals(i)
        return state

    def _penalty_as_goal(self, i: int, state, action, next_state, achieved, start: int) -> None:
        """The penalty row again, with the missed subgoal as level i's goal (penalty_goals="also-subgoal")."""
        goal = action[self._goal_of_subgoal[i]]
        if i == self.k - 1:  # the end goal's threshold is not the subgoal's: did the attempt pass within it?
            if (np.abs(self._trace[start : self._steps + 1] - goal) <= self.threshold[i]).all(-1).any():
                return
        # below the top, level i - 1 ran for this very subgoal with the same threshold and missed it
        self._stores[i].add(state, goal, action, next_state, achieved, -float(self.horizon[i]), True, _HG,
                            self._episode)

    def _hindsight_goals(self, i: int) -> None:
        seq, n = self._seqs[i], self._seqs[i].n
        ng = min(self.num_goals, n)
        if ng == 0:
            return
        idx = np.sort(np.append(self._rng.integers(n, size=ng - 1), n - 1))
        achieved = seq.achieved[:n]
        for g in idx:
            new_goal = achieved[g]
            hit = (np.abs(achieved - new_goal) <= self.threshold[i]).all(-1)
            self._stores[i].add_block(
                seq.obs[:n], new_goal, seq.action[:n], seq.next_obs[:n], achieved,
                np.where(hit, 0.0, -1.0), hit, _HG, self._episode,
            )
