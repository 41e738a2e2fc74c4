"""A k-level hierarchy built from a config: HAC, HACx, flat RND and CHAC are presets."""

from __future__ import annotations

import dataclasses
import math
from typing import Literal, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from hacx_envs.goal_spec import HierarchySpec
from hacx_torchrl import defaults as D
from hacx_torchrl.level import Level
from hacx_torchrl.presets import PRESETS  # plain dicts, importable without torch

__all__ = ["HierarchyConfig", "Hierarchy", "PRESETS", "preset"]

ExplorationKind = Literal["none", "rnd", "curiosity"]
_KINDS = ("none", "rnd", "curiosity")


@dataclasses.dataclass(kw_only=True)
class HierarchyConfig:
    """Everything that shapes a hierarchy; the presets below are instances.

    Attributes:
        levels: number of levels k (>= 1).
        horizon: H per level (an int for all levels, or one per level, bottom first). A
            one-level agent's level runs the whole episode in training only up to H actions:
            give it ``horizon=spec.max_actions`` (the recipes do).
        noise: Gaussian action noise std as a fraction of each level's half-range,
            per level or one for all. HAC: 0.2 everywhere. HACx only says "higher
            variance at higher levels": its preset's growth is this project's choice.
        random_action_prob: probability of a uniform random action in training (HAC: 0.3).
        subgoal_test_prob: probability a proposed subgoal is tested (HAC: 0.3).
        num_replay_goals: hindsight goals per sequence (HAC ant code: 2).
        exploration: per level, ``"none"``, ``"rnd"`` (HACx: an exploration head pi_e on
            that level, trained on the RND reward; only the top level may carry it) or
            ``"curiosity"`` (CHAC: a forward model whose error is an intrinsic reward).
        tau: probability that an episode's top level acts with pi_e (HACx: 0.6).
        explore_critic: pi_e's critic output, ``"sigmoid"`` (HAC's, the default) or
            ``"linear"`` (:class:`~hacx_torchrl.level.BoundedCritic`; this project's option).
        input_scale: the networks' inputs, ``"raw"`` (HAC's), ``"bounds"`` (coordinates
            divided by their goal space's ``scale``: ``HierarchySpec.state_scale``,
            ``GoalSpace.scale``), ``"state"`` (only the state's; goals and actions as they
            are, for ``goal_input="relative"``), ``"upper"`` (``"bounds"`` except level 0's
            goal, which stays in metres) or ``"levels"`` (the state as ``"bounds"``; level i's
            goal and subgoal action divided by ``min(scale, H**i)``, i.e. in units of about
            its own reach): this project's options.
        goal_input: ``"absolute"`` (HAC's) or ``"relative"``: every goal, and above level 0
            every subgoal action a critic reads, enters as an offset from the state's
            projection into its space (``HierarchySpec.linear_projection``; this project's
            option).
        subgoal_range: where each level above 0 proposes subgoals: ``None`` (HAC's: anywhere
            in the subgoal space) or ``k - 1`` values, levels 1 to k-1 bottom first, each a
            half-width (goal-space units, e.g. metres) of the box around the state's projection
            in which that level's actors propose (``None`` in the list: that level proposes
            anywhere). Noise and random subgoals are then drawn in the box. This project's option.
        penalty_goals: ``"goal"`` (HAC's: a subgoal-test penalty row carries the level's goal) or
            ``"also-subgoal"``: also one with the missed subgoal as the goal (a hindsight-goal
            row, reward -H, no bootstrap: proposing the goal itself from there is not reached
            either); skipped where the attempt passed within the goal threshold of it. On the
            top level the subgoal's end-goal coordinates are used. This project's option.
        hidden: hidden layer sizes of every actor and critic (HAC: 3x64).
        gamma: discount (HAC: 0.98).
        q_bound: critic bound per level; ``None`` means H (HAC). A one-level agent
            defaults to ``1 / (1 - gamma)``: HAC's ``-H`` bound makes no sense when the
            single level runs the whole episode (see the reference notes, section F).
        eta: CHAC's mixing weight of the extrinsic reward (0.5).
    """

    levels: int = D.HAC_LEVELS
    horizon: int | Sequence[int] = D.HORIZON
    noise: float | Sequence[float] = D.NOISE
    random_action_prob: float = D.RANDOM_ACTION_PROB
    subgoal_test_prob: float = D.SUBGOAL_TEST_PROB
    num_replay_goals: int = D.NUM_REPLAY_GOALS
    exploration: ExplorationKind | Sequence[ExplorationKind] = "none"
    tau: float = D.TAU
    explore_critic: str = D.EXPLORE_CRITIC
    input_scale: str = D.INPUT_SCALE
    goal_input: str = D.GOAL_INPUT
    subgoal_range: Sequence[float | None] | None = None
    penalty_goals: str = D.PENALTY_GOAL
    hidden: Sequence[int] = D.HIDDEN
    gamma: float = D.GAMMA
    q_bound: float | Sequence[float] | None = None
    eta: float = D.CHAC_ETA

    def __post_init__(self) -> None:
        self.validate()

    def per_level(self, name: str) -> list:
        value = getattr(self, name)
        if isinstance(value, (str, int, float)) or value is None:
            return [value] * self.levels
        value = list(value)
        if len(value) != self.levels:
            raise ValueError(f"HierarchyConfig.{name}: expected one value or {self.levels} (one per level), got {value}")
        return value

    def validate(self) -> HierarchyConfig:
        """Check every field (done on construction; call again after changing one)."""
        if not _is_int(self.levels) or self.levels < 1:
            raise ValueError(f"HierarchyConfig.levels must be an int >= 1, got {self.levels!r}")
        for h in self.per_level("horizon"):
            if not _is_int(h) or h < 1:
                raise ValueError(f"HierarchyConfig.horizon: H must be an int >= 1 per level, got {self.horizon!r}")
        for kind in self.per_level("exploration"):
            if kind not in _KINDS:
                raise ValueError(f"HierarchyConfig.exploration: allowed values are {_KINDS}, got {kind!r}")
        kinds = self.per_level("exploration")
        if "rnd" in kinds[:-1]:
            raise ValueError("HierarchyConfig.exploration: 'rnd' (pi_e) is supported on the top level only")
        if self.explore_critic not in D.EXPLORE_CRITICS:
            raise ValueError(f"HierarchyConfig.explore_critic: allowed values are {D.EXPLORE_CRITICS}, "
                             f"got {self.explore_critic!r}")
        if self.input_scale not in D.INPUT_SCALES:
            raise ValueError(f"HierarchyConfig.input_scale: allowed values are {D.INPUT_SCALES}, "
                             f"got {self.input_scale!r}")
        if self.goal_input not in D.GOAL_INPUTS:
            raise ValueError(f"HierarchyConfig.goal_input: allowed values are {D.GOAL_INPUTS}, "
                             f"got {self.goal_input!r}")
        if self.penalty_goals not in D.PENALTY_GOALS:
            raise ValueError(f"HierarchyConfig.penalty_goals: allowed values are {D.PENALTY_GOALS}, "
                             f"got {self.penalty_goals!r}")
        if self.subgoal_range is not None:
            sr = self.subgoal_range
            if isinstance(sr, (str, int, float)) or len(list(sr)) != self.levels - 1 or not all(
                    r is None or (_is_real(r) and math.isfinite(r) and r > 0) for r in sr):
                raise ValueError(f"HierarchyConfig.subgoal_range: None or {self.levels - 1} values (levels 1 to "
                                 f"{self.levels - 1}), each a number > 0 or None, got {sr!r}")
        for name in ("random_action_prob", "subgoal_test_prob", "tau", "eta"):
            v = getattr(self, name)
            if not _is_real(v) or not 0.0 <= v <= 1.0:
                raise ValueError(f"HierarchyConfig.{name} must be in [0, 1], got {v!r}")
        if not all(_is_real(n) and math.isfinite(n) and n >= 0 for n in self.per_level("noise")):
            raise ValueError(f"HierarchyConfig.noise must be finite and >= 0, got {self.noise!r}")
        if not _is_int(self.num_replay_goals) or self.num_replay_goals < 0:
            raise ValueError(f"HierarchyConfig.num_replay_goals must be an int >= 0, got {self.num_replay_goals!r}")
        if not _is_real(self.gamma) or not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"HierarchyConfig.gamma must be in [0, 1), got {self.gamma!r}")
        if not all(_is_int(h) and h >= 1 for h in self.hidden):
            raise ValueError(f"HierarchyConfig.hidden must be ints >= 1, got {self.hidden!r}")
        if not all(q is None or (_is_real(q) and math.isfinite(q) and q > 0) for q in self.per_level("q_bound")):
            raise ValueError(f"HierarchyConfig.q_bound must be None or finite numbers > 0, got {self.q_bound!r}")
        return self

    @property
    def explores(self) -> bool:
        return self.per_level("exploration")[-1] == "rnd"

    @property
    def curious(self) -> list[bool]:
        return [k == "curiosity" for k in self.per_level("exploration")]


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def preset(name: str, levels: int | None = None, **overrides) -> HierarchyConfig:
    """The paper's methods as configs: ``hacx``, ``hac``, ``rnd`` (flat), ``chac``.

    ``levels`` defaults to the paper's 4 (1 for flat ``rnd``). Other fields can be
    overridden by keyword.
    """
    if name not in PRESETS:
        raise ValueError(f"preset: unknown method {name!r}; allowed values are {sorted(PRESETS)}")
    base = dict(PRESETS[name])
    n = levels if levels is not None else base.pop("levels")
    base.pop("levels", None)
    if name == "rnd" and n != 1:
        raise ValueError(f"preset('rnd') is the flat (1-level) baseline; levels must be 1, got {n}")
    if base.get("exploration") == "top":
        base["exploration"] = ["none"] * (n - 1) + ["rnd"]
    if base.get("noise") == "growing":
        # HACx: more noise higher up. 0.1 at the bottom, +0.1 per level (project's choice).
        base["noise"] = [round(D.HACX_NOISE_BOTTOM + D.HACX_NOISE_STEP * i, 3) for i in range(n)]
    base.update(overrides)
    return HierarchyConfig(levels=n, **base).validate()


class Hierarchy(TensorDictModuleBase):
    """The levels of a HAC/HACx agent, built from a :class:`HierarchyConfig` and a task spec.

    Level 0 outputs primitive actions; level i > 0 outputs subgoals in
    ``spec.subgoal`` and receives subgoals from level i + 1; the top level receives
    the end goal. With ``exploration="rnd"`` on the top level it also carries pi_e.

    As a TensorDict module, ``forward`` composes the greedy policies top-down in one
    step (``"observation"``, ``"desired_goal"`` -> ``"action"``): a stateless view
    that TorchRL utilities can call. Hierarchical execution (subgoals held for up to
    H steps, subgoal testing, hindsight transitions) is the job of
    :class:`~hacx_torchrl.HierarchicalCollector`.

    Examples:
        >>> import hacx_envs
        >>> from hacx_torchrl import Hierarchy, preset
        >>> spec = hacx_envs.load("point", "four_rooms").task.hierarchy_spec
        >>> agent = Hierarchy(preset("hacx", levels=3), spec)
        >>> [lvl.goal_dim for lvl in agent.levels], agent.levels[-1].has_explorer
        ([2, 2, 2], True)
    """

    in_keys = ["observation", "desired_goal"]
    out_keys = ["action"]

    def __init__(self, config: HierarchyConfig, spec: HierarchySpec) -> None:
        super().__init__()
        self.config = config.validate()
        self.task_spec = spec
        k = config.levels
        horizons, noises = config.per_level("horizon"), config.per_level("noise")
        qb = config.per_level("q_bound")
        kinds = config.per_level("exploration")
        levels = []
        state_scale = spec.state_scale() if config.input_scale != "raw" else None
        relative = config.goal_input == "relative"
        proj = {name: spec.linear_projection(name) for name in ("end_goal", "subgoal")} if relative else {}
        ranges = [None, *config.subgoal_range] if config.subgoal_range is not None else [None] * k
        box_proj = spec.linear_projection("subgoal") if any(r is not None for r in ranges) else None
        for i in range(k):
            goal_space = spec.end_goal if i == k - 1 else spec.subgoal
            low, high = (spec.action_low, spec.action_high) if i == 0 else (spec.subgoal.low, spec.subgoal.high)
            q_bound = qb[i] if qb[i] is not None else (1.0 / (1.0 - config.gamma) if k == 1 else horizons[i])
            scale = None
            if state_scale is not None:
                scale = (state_scale, goal_space.scale, np.ones(len(low)) if i == 0 else spec.subgoal.scale)
                if config.input_scale == "state" or (config.input_scale == "upper" and i == 0):
                    scale = (state_scale, np.ones(goal_space.dim), np.ones(len(low)))  # goal, action in metres
                elif config.input_scale == "levels":  # level i's offsets in units of H_0 * ... * H_{i-1} (1 at level 0)
                    reach = float(np.prod(horizons[:i]))
                    scale = (state_scale, np.minimum(goal_space.scale, reach),
                             np.ones(len(low)) if i == 0 else np.minimum(spec.subgoal.scale, reach))
            levels.append(
                Level(
                    i,
                    obs_dim=spec.state_dim,
                    goal_dim=goal_space.dim,
                    action_low=low,
                    action_high=high,
                    horizon=horizons[i],
                    hidden=config.hidden,
                    noise=noises[i],
                    random_action_prob=config.random_action_prob,
                    q_bound=q_bound,
                    explore=kinds[i] == "rnd",
                    explore_critic=config.explore_critic,
                    input_scale=scale,
                    goal_projection=proj.get("end_goal" if i == k - 1 else "subgoal"),
                    action_projection=proj.get("subgoal") if i > 0 else None,
                    action_range=None if ranges[i] is None else
                    (*box_proj, np.full(spec.subgoal.dim, float(ranges[i]))),
                )
            )
        self.levels = nn.ModuleList(levels)

    @property
    def num_levels(self) -> int:
        return len(self.levels)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get("observation")
        goal = tensordict.get("desired_goal")
        for level in reversed(self.levels):
            goal = level.actor.module(obs, goal)
        tensordict.set("action", goal)
        return tensordict

    def numpy_actors(self) -> tuple[list, object | None]:
        """Frozen numpy copies of every level's actor (and of pi_e) for the collector."""
        with torch.no_grad():
            actors = [lvl.actor.module.numpy_snapshot() for lvl in self.levels]
            top = self.levels[-1]
            explorer = top.explore_actor.module.numpy_snapshot() if top.has_explorer else None
        return actors, explorer
