"""A TorchRL env over any goal task: ``hacx_envs`` tasks, other dm_control tasks, Gym-like envs."""

from __future__ import annotations

import types
from typing import Any, Callable

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from hacx_envs.goal_spec import HierarchySpec


def plain_legacy_rng_state(state: tuple) -> list:
    """numpy's legacy ``RandomState`` state with its key array as a tensor: loadable with ``weights_only=True``."""
    name, keys, pos, has_gauss, cached = state
    return [name, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)]


def legacy_rng_state(plain: list) -> tuple:
    """The ``RandomState.set_state`` tuple of what :func:`plain_legacy_rng_state` returned."""
    name, keys, pos, has_gauss, cached = plain
    return (name, keys.numpy().astype(np.uint32), pos, has_gauss, cached)

__all__ = ["GoalEnv"]


class GoalEnv(EnvBase):
    """TorchRL environment for a goal-conditioned task, with a numpy fast path for HAC.

    Wraps a ``dm_control.rl.control.Environment`` (e.g. from ``hacx_envs.load``) or a
    Gym-like env (``reset() -> (obs, info)``, ``step(a) -> (obs, r, term, trunc, info)``).
    The goal task is defined by a :class:`hacx_envs.HierarchySpec`: an episode succeeds
    when ``spec.end_goal.achieved(goal, spec.project_end_goal(state))``; reward is 0 then
    (and the episode terminates), -1 otherwise; it is truncated after ``spec.max_actions``.

    For ``hacx_envs`` tasks the spec, the state and the goal are read from the task.
    For any other task pass ``spec`` and, where the defaults don't fit, ``state_fn``
    (default: ``obs["state"]``, ``obs["observation"]``, or all observation arrays
    concatenated) and ``goal_fn`` (default: ``obs["goal"]``/``obs["desired_goal"]``,
    ``env.task.goal``, or a goal drawn uniformly from ``spec.end_goal`` at each reset).

    The hierarchical collector bypasses TensorDicts per step through
    :meth:`reset_numpy` and :meth:`step_numpy`; ``reset``/``step``/``rollout`` give
    the ordinary TorchRL interface (float32 ``"observation"``, ``"desired_goal"``,
    ``"achieved_goal"``).

    Args:
        env: the wrapped environment, or a callable that builds it.

    Keyword Args:
        spec: the task's :class:`HierarchySpec` (default: ``env.task.hierarchy_spec``).
        state_fn: ``(raw_observation) -> state`` (float64 vector).
        goal_fn: ``(raw_env) -> end goal`` called after each reset.
        device: torch device of the TensorDict interface.

    Examples:
        >>> import hacx_envs
        >>> from hacx_torchrl import GoalEnv
        >>> env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
        >>> td = env.rollout(3)
        >>> td["next", "reward"].shape
        torch.Size([3, 1])
    """

    def __init__(
        self,
        env: Any,
        *,
        spec: HierarchySpec | None = None,
        state_fn: Callable[[Any], np.ndarray] | None = None,
        goal_fn: Callable[[Any], np.ndarray] | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        if callable(env) and not hasattr(env, "step"):
            env = env()
        self.base_env = env
        self._is_dm = hasattr(env, "physics") and hasattr(env, "action_spec")
        if not self._is_dm and not hasattr(env, "action_space"):
            raise TypeError(
                f"GoalEnv: env must be a dm_control control.Environment or a Gym-like env, got {type(env).__name__}"
            )
        task = getattr(env, "task", None)
        spec = spec if spec is not None else getattr(task, "hierarchy_spec", None)
        if spec is None:
            raise ValueError("GoalEnv: spec is required for a task without `task.hierarchy_spec`")
        self.hierarchy_spec: HierarchySpec = spec
        self._state_fn = state_fn or _default_state
        self._goal_fn = goal_fn
        self._rng = np.random.default_rng()
        self._gym_seed: int | None = None
        # Per-step state in a plain object: attribute writes on an nn.Module (EnvBase) cost ~10 us.
        self._now = types.SimpleNamespace(state=np.zeros(spec.state_dim), goal=np.zeros(spec.end_goal.dim), steps=0)
        self._make_specs()

    # ----- numpy fast path (used by HierarchicalCollector) -----
    def reset_numpy(self, goal: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Reset; return ``(state, end_goal)`` as float64 arrays.

        ``goal`` replaces the drawn end goal (evaluation on chosen goals); it needs a
        dm_control task with ``set_goal(physics, goal)`` (every ``hacx_envs`` navigation task).
        """
        if goal is not None:
            set_goal = getattr(getattr(self.base_env, "task", None), "set_goal", None)
            if not self._is_dm or set_goal is None:
                raise ValueError("GoalEnv.reset_numpy: goal= needs a dm_control task with set_goal(physics, goal)")
            goal = np.asarray(goal, dtype=np.float64)
            if goal.shape != (self.hierarchy_spec.end_goal.dim,):
                raise ValueError(f"GoalEnv.reset_numpy: goal must have shape ({self.hierarchy_spec.end_goal.dim},), "
                                 f"got {goal.shape}")
        if self._is_dm:
            raw = self.base_env.reset().observation
            if goal is not None:
                set_goal(self.base_env.physics, goal)
                raw = {**raw, "goal": goal.copy()}
        else:
            kw = {} if self._gym_seed is None else {"seed": self._gym_seed}
            self._gym_seed = None
            raw, _ = self.base_env.reset(**kw)
        now = self._now
        now.state = np.asarray(self._state_fn(raw), dtype=np.float64)
        now.goal = np.asarray(self._read_goal(raw), dtype=np.float64)
        now.steps = 0
        return now.state, now.goal

    def step_numpy(self, action: np.ndarray) -> np.ndarray:
        """Apply one primitive action; return the next state (float64)."""
        if self._is_dm:
            raw = self.base_env.step(action).observation
        else:
            raw = self.base_env.step(action)[0]
        now = self._now
        now.state = np.asarray(self._state_fn(raw), dtype=np.float64)
        now.steps += 1
        return now.state

    @property
    def goal(self) -> np.ndarray:
        return self._now.goal

    @property
    def flips(self) -> int:
        """Times the walker was set upright this episode (0 where the task has no flips)."""
        return int(getattr(getattr(self.base_env, "task", None), "flips", 0))

    def _read_goal(self, raw: Any) -> np.ndarray:
        if self._goal_fn is not None:
            return self._goal_fn(self.base_env)
        if isinstance(raw, dict):
            for key in ("goal", "desired_goal"):
                if key in raw:
                    return raw[key]
        task_goal = getattr(getattr(self.base_env, "task", None), "goal", None)
        if task_goal is not None:
            return task_goal
        eg = self.hierarchy_spec.end_goal
        return self._rng.uniform(eg.low, eg.high)

    # ----- TorchRL interface -----
    def _make_specs(self) -> None:
        spec = self.hierarchy_spec
        g = spec.end_goal.dim
        self.observation_spec = Composite(
            observation=Unbounded((spec.state_dim,), dtype=torch.float32, device=self.device),
            desired_goal=Unbounded((g,), dtype=torch.float32, device=self.device),
            achieved_goal=Unbounded((g,), dtype=torch.float32, device=self.device),
            shape=(),
        )
        self.action_spec = Bounded(
            low=torch.as_tensor(spec.action_low, dtype=torch.float32),
            high=torch.as_tensor(spec.action_high, dtype=torch.float32),
            shape=(spec.action_dim,),
            dtype=torch.float32,
            device=self.device,
        )
        self.reward_spec = Unbounded((1,), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, (1,), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, (1,), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, (1,), dtype=torch.bool, device=self.device),
            shape=(),
        )

    def _obs_td(self) -> dict[str, torch.Tensor]:
        now = self._now
        achieved = self.hierarchy_spec.project_end_goal(now.state)
        f32 = torch.float32
        return {
            "observation": torch.as_tensor(now.state, dtype=f32, device=self.device),
            "desired_goal": torch.as_tensor(now.goal, dtype=f32, device=self.device),
            "achieved_goal": torch.as_tensor(achieved, dtype=f32, device=self.device),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self.reset_numpy()
        false = torch.zeros(1, dtype=torch.bool, device=self.device)
        return TensorDict(
            {**self._obs_td(), "done": false, "terminated": false.clone(), "truncated": false.clone()},
            batch_size=(),
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.step_numpy(tensordict.get("action").detach().cpu().numpy().astype(np.float64))
        spec, now = self.hierarchy_spec, self._now
        success = bool(spec.end_goal.achieved(now.goal, spec.project_end_goal(now.state)))
        truncated = (not success) and now.steps >= spec.max_actions
        b = lambda x: torch.tensor([x], dtype=torch.bool, device=self.device)  # noqa: E731
        return TensorDict(
            {
                **self._obs_td(),
                "reward": torch.tensor([0.0 if success else -1.0], device=self.device),
                "done": b(success or truncated),
                "terminated": b(success),
                "truncated": b(truncated),
            },
            batch_size=(),
            device=self.device,
        )

    # ----- state: the RNGs that draw goals and initial states -----
    def get_extra_state(self) -> dict:
        """This env's RNG state for ``state_dict()``: its own goal RNG and the dm_control task's ``random``.

        Episodes are collected whole, so the physics itself needs no saving: the next
        reset draws from these RNGs.
        """
        state = {"goal_rng": self._rng.bit_generator.state, "gym_seed": self._gym_seed, "task_random": None}
        task_random = getattr(getattr(self.base_env, "task", None), "random", None)
        if task_random is not None:
            state["task_random"] = plain_legacy_rng_state(task_random.get_state())
        return state

    def set_extra_state(self, state: dict) -> None:
        self._rng.bit_generator.state = state["goal_rng"]
        self._gym_seed = state["gym_seed"]
        task_random = getattr(getattr(self.base_env, "task", None), "random", None)
        if (state["task_random"] is None) != (task_random is None):
            raise ValueError("GoalEnv.load_state_dict: the saved state and this env disagree on having a task RNG")
        if task_random is not None:
            task_random.set_state(legacy_rng_state(state["task_random"]))

    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)
        if self._is_dm:
            # dm_control tasks draw initial states and goals from task.random.
            self.base_env.task.random.seed(None if seed is None else seed % 2**32)
        else:
            self._gym_seed = seed


def _default_state(raw: Any) -> np.ndarray:
    if isinstance(raw, dict):
        for key in ("state", "observation"):
            if key in raw:
                return raw[key]
        return np.concatenate([np.asarray(v, dtype=np.float64).reshape(-1) for v in raw.values()])
    return np.asarray(raw, dtype=np.float64).reshape(-1)
