"""One run's whole configuration: the recipes' command line is generated from it, ``config.json`` is it.

CleanRL's single ``Args`` dataclass is the model: each field is typed, has its default (from
:mod:`hacx_torchrl.defaults`) and a one-line help, and every check of a value happens here,
on construction, with a message that names the field and the allowed values.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

from hacx_torchrl import defaults as D
from hacx_torchrl.presets import PRESETS  # not hierarchy: that imports torch, the command line must not

__all__ = ["METHODS", "REMOVED", "ConfigError", "RunConfig"]

_SEED_MAX = 2**32 - 1  # numpy's legacy RandomState (dm_control's task.random) takes seeds below 2**32
FOUR_ROOMS_TASKS = ("diagonal", "random")  # hacx_envs.layouts.FOUR_ROOMS_TASKS (no env import here)


class ConfigError(ValueError):
    """A field's value is not allowed; ``str()`` is one line naming the flag and the allowed values."""

    def __init__(self, field: str, message: str, *, label: str | None = None) -> None:
        self.field, self.message = field, message
        super().__init__(f"{label or '--' + field.replace('_', '-')} {message}")


# Options removed because the project's own measurements showed no lasting benefit (docs/algorithm.md,
# "Removed options"; the findings stay in docs/results.md): per field of an old config.json, the values
# that leave the run unchanged (dropped on load) and the git tag whose code still runs the others.
REMOVED_TAG = "deviations-2026-12"
REMOVED: dict[str, tuple[tuple, str]] = {
    "test_shrink": (("off",), "test-shrink-2026-12"),
    "action_l2": ((None, 0.0), REMOVED_TAG),
    "critic_heads": ((1,), REMOVED_TAG),
    "actor_search": ((0,), REMOVED_TAG),
    "policy_search": ((0,), REMOVED_TAG),
    "search_target": (("actor",), REMOVED_TAG),
    "explore_new_share": ((0.0,), REMOVED_TAG),
    "route_lookahead": ((0.0,), REMOVED_TAG),
    "route_sight": (("off",), REMOVED_TAG),
    "return_sight": (("off",), REMOVED_TAG),
    "goal_return_share": ((1.0,), REMOVED_TAG),
}


# Named methods: a preset (hacx_torchrl.hierarchy.PRESETS), the settings of the variants it carries and
# options of those variants that have no setting of their own (docs/algorithm.md, "Variants").
# "hacx-return" is the return method that reached the slow-point spiral's goal on 5 of 5 seeds
# (docs/results.md, "The return method's ablation"); the other two are rows of that ablation: (b) pi_e's
# episodes do not return (the goal returns and their imitation stay), (f) after its return pi_e's
# subgoals are random (Go-Explore's explore step).
_RETURN_METHOD = {"explore_return": 10.0, "goal_return": "on", "return_shrink": "on", "return_patience": 2500,
                  "route_imitation": 100.0, "route_rows": "reached"}
METHODS: dict[str, tuple[str, dict[str, Any], dict[str, dict]]] = {
    "hacx-return": ("hacx", _RETURN_METHOD, {}),
    "hacx-return-no-explore-return": ("hacx", _RETURN_METHOD, {"returns": {"explore": False}}),
    "hacx-return-random-explore": ("hacx", _RETURN_METHOD, {"random_explore": {}}),
}


def _field(default: Any, help: str, **meta) -> Any:
    return dataclasses.field(default=default, metadata={"help": help, **meta})


@dataclasses.dataclass(kw_only=True, frozen=True)
class RunConfig:
    """One training run (one seed) of a recipe: what ``config.json`` holds.

    ``None`` in ``levels``, ``episodes``, ``pretrain`` and ``rnd_phase`` means the method's
    or the domain's default, and in ``noise``, ``random_action_prob`` and ``subgoal_velocity``
    the preset's or the walker's; :meth:`resolved` fills them (the walker defaults only for
    a new run: a saved ``None`` keeps meaning the preset's).

    Examples:
        >>> from hacx_torchrl.run_config import ConfigError, RunConfig
        >>> cfg = RunConfig(task="reacher", walker="point").resolved()
        >>> cfg.levels, cfg.episodes, cfg.pretrain
        (4, 1000, 25)
        >>> try:
        ...     RunConfig(task="reacher", tau=float("nan"))
        ... except ConfigError as e:
        ...     print(e)
        --tau must be in [0, 1] (a finite number), got nan
    """

    task: str = _field(None, "domain", choices=tuple(D.DOMAIN_DEFAULTS), cli=False)
    method: str = _field("hacx", "algorithm: a preset, or a named method (a preset with its variants' settings: "
                         + "; ".join(f"{m} = {p} + " + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in kw.items())
                                     + "".join(f" + {name}{opts or ''}" for name, opts in more.items())
                                     for m, (p, kw, more) in METHODS.items()) + ")",
                         choices=(*sorted(PRESETS), *sorted(METHODS)))
    walker: str = _field("ant", "robot", choices=("ant", "point"))
    seed: int = _field(0, "seed of torch, numpy, the env and the collector", low=0, high=_SEED_MAX, cli=False)
    levels: int | None = _field(None, f"number of levels (default: {D.PAPER_LEVELS}, the paper's; rnd: 1)", low=1)
    horizon: int = _field(D.HORIZON, "H, attempts per level (HAC's; a 1-level agent uses the episode's action limit)",
                          low=1, label="--horizon (H)")
    top_horizon: int | None = _field(None, "H of the top level only: its attempts per training episode and its "
                                           "critic's bound -H (default: --horizon)", low=1)
    episodes: int | None = _field(None, "training-episode budget (default: the domain's, "
                                        f"{D.EPISODES} for every domain)", low=0)
    steps: int | None = _field(None, "primitive-action budget, stops at whichever comes first (default: none)", low=0)
    eval_every: int = _field(D.EVAL_EVERY, "training episodes between evaluations (HAC's)", low=1)
    test_episodes: int = _field(D.TEST_EPISODES, "greedy episodes per evaluation (the paper's)", low=1)
    batch_size: int = _field(D.BATCH_SIZE, "update batch size (HAC's)", low=1)
    updates: int = _field(D.UPDATES, "updates per level per episode (HAC's)", low=1)
    tau: float = _field(D.TAU, "HACx: probability of pi_e per episode (the paper's)", low=0.0, high=1.0)
    noise: tuple[float, ...] | None = _field(
        None, "Gaussian noise std as a fraction of the half-range: one value or one per level, bottom first "
              f"(default: ant {D.WALKER_DEFAULTS['ant']['noise'][0]} on every level, HAC 2019; point: the preset's, "
              f"HAC final {D.NOISE}, hacx {D.HACX_NOISE_BOTTOM} + {D.HACX_NOISE_STEP} per level)", nargs="+")
    random_action_prob: float | None = _field(
        None, f"probability of a uniform random action in training (default: ant "
              f"{D.WALKER_DEFAULTS['ant']['random_action_prob']}, HAC 2019; point {D.RANDOM_ACTION_PROB}, HAC final)",
        low=0.0, high=1.0)
    pretrain: int | None = _field(
        None, f"episodes collected before learning starts (default: ant {D.WALKER_DEFAULTS['ant']['pretrain']}, "
              f"HAC 2019; point HAC's {D.PRETRAIN_EPISODES}, reacher {D.DOMAIN_DEFAULTS['reacher']['pretrain']}). "
              "HAC's final ant settings: --noise 0.2 --random-action-prob 0.3 --pretrain 30", low=0)
    preact_l2: float | None = _field(
        None, f"weight of a penalty on every level's actor tanh argument z, mean(z ** 2) in its loss (default: "
              f"ant {D.ANT_PREACT_L2}; point {D.PREACT_L2}, HAC's: none; its gradient grows as the tanh saturates)",
        low=0.0)
    target_margin: float | None = _field(
        None, f"every level's clipped TD targets lie in [-(1 - m) H, 0] (default: ant {D.ANT_TARGET_MARGIN}; point "
              f"{D.TARGET_MARGIN}, HAC's; a margin keeps the sigmoid critics' logits finite where every target is -H)",
        low=0.0, high=0.5)
    subgoal_velocity: str | None = _field(
        None, "velocity targets in the subgoals (default: the walker's: ant on, HAC's (x, y, z, vx, vy); point off); "
              "ant off = (x, y, z)", choices=("on", "off"))
    rooms: str | None = _field(
        None, "diagonal: the paper's bottom-left to top-right task; random: HAC's task, a random goal room "
              "and a start in another room", choices=FOUR_ROOMS_TASKS, tasks=("four_rooms",), task_default="diagonal")
    point_speed: float | None = _field(
        None, "point only: metres per action at full force (default 1.0; 0.2 moves as far per action as HAC's "
              "trained ant; unset episode lengths scale by 1 / speed)")
    layout: str | None = _field(
        None, "a text grid: '#' wall, '.' free, 'S' start cells, 'G' goal cells, after a 'cell: <metres>' line "
              "(docs/envs.md 'Your own maze')", tasks=("maze",), required=True, metavar="FILE", kind="path")
    layout_grid: str | None = _field(None, "the grid text read from --layout (what the run uses)", cli=False,
                                     kind="text")
    rnd_phase: int | None = _field(None, f"HACx/rnd: episodes per RND curriculum phase (default: the domain's, "
                                         f"{D.RND_PHASE} for every domain)", low=1)
    rnd_update_steps: int = _field(D.RND_UPDATE_STEPS, "HACx/rnd: Adam steps of the RND predictor's end-of-phase "
                                   "update (fewer leave rarely visited states new)", low=1)
    rnd_epsilon: float = _field(D.RND_EPSILON, "HACx/rnd: novelty threshold (units of the target codes' spread)")
    novelty: str = _field(D.NOVELTY, "HACx/rnd: what makes a state new for pi_e: rnd (the paper's RND curriculum) or "
                          "count (a 1 m cell with no visit before this phase; same phases)", choices=D.NOVELTIES)
    explore_critic: str = _field(D.EXPLORE_CRITIC, "HACx/rnd: pi_e's critic output: sigmoid (HAC's bounded critic; "
                                 "it saturates at -H when no row reaches a new state) or linear (targets still "
                                 "clipped to [-H, 0])", choices=D.EXPLORE_CRITICS)
    explore_reward: str = _field(D.EXPLORE_REWARD, "HACx/rnd: when pi_e's RND reward is judged: current (at "
                                 "every sample, by the current predictor) or stored (once, when the row is stored, "
                                 "by its phase's predictor; HAC's code stores rewards)", choices=D.EXPLORE_REWARDS)
    input_scale: str = _field(D.INPUT_SCALE, "the networks' inputs: raw (HAC's) or bounds (positions and other "
                              "bounded coordinates divided by max(|low|, |high|, 1) of their goal space; measured on "
                              "the 450 m open field: the top level's critic stays off its floor, level 0's saturates "
                              "sooner), state (only the state's coordinates so divided; for --goal-input "
                              "relative), upper (bounds except level 0's goal, in metres) or levels (the state by the bounds, "
                              "level i's goal and subgoal action by min(bound, H^i))", choices=D.INPUT_SCALES)
    goal_input: str = _field(D.GOAL_INPUT, "how goals (and subgoal actions in the critics) enter the networks: "
                             "absolute (HAC's) or relative (offsets from the state's projection into the goal's "
                             "space)", choices=D.GOAL_INPUTS)
    subgoal_range: tuple[float, ...] | None = _field(
        None, "half-width (goal-space units, metres) of the box around the state in which each level above 0 "
              "proposes subgoals (noise and random subgoals too): one value per level 1 to k-1, bottom first "
              "(default: anywhere in the subgoal space, HAC's)", nargs="+")
    penalty_goals: str = _field(D.PENALTY_GOAL, "the goals of a subgoal-test penalty row: goal (HAC's: the level's "
                                "goal) or also-subgoal (also a row whose goal is the missed subgoal itself)",
                                choices=D.PENALTY_GOALS)
    explore_return: float = _field(D.EXPLORE_RETURN, "HACx: pi_e's episodes first return to a visited cell drawn "
                                   "with Go-Explore's weight 1/sqrt(1 + visits), the top level's subgoals this many m "
                                   "of path ahead over the visited cells' graph; pi_e acts from where the return ends "
                                   "(0: off, the paper's; without pi_e, with --goal-return on: only the graph and the "
                                   "goal returns' lookahead)", low=0.0)
    return_patience: int = _field(D.RETURN_PATIENCE, "with --explore-return, actions without a cell of planned path "
                                  "gained after which a return gives up", low=1)
    return_shrink: str = _field("on" if D.RETURN_SHRINK else "off", "with --explore-return, halve the return's "
                                "lookahead after an attempt that gains no cell (down to one cell; off: always the "
                                "full lookahead)", choices=("off", "on"))
    goal_return: str = _field("on" if D.GOAL_RETURN else "off", "with --explore-return, pi_g's training episodes "
                              "first route the same way to the end goal's cell once one was visited (off: the "
                              "paper's pi_g)", choices=("off", "on"))
    route_imitation: float = _field(D.ROUTE_IMITATION, "with --goal-return on, the weight of pi_g's top actor "
                                    "imitating the goal returns' subgoals (squared distance in m, added to its DDPG "
                                    "loss; 0: off, the paper's actor)", low=0.0)
    route_rows: str = _field(D.ROUTE_ROWS, "with --route-imitation, the proposals it imitates: all, or only those "
                             "whose attempt reached its subgoal (reached)", choices=D.ROUTE_ROWS_CHOICES)
    collect: str = _field(D.COLLECT, "serial (HAC's: collect an episode, then learn from it) or ahead (the next "
                          "episode is collected in a second process while this one's updates run, with the actors "
                          "from before them: a one-episode policy lag, for a second core)", choices=D.COLLECTS)
    checkpoint_every: int = _field(D.CHECKPOINT_EVERY, "training episodes between checkpoints (0: only at the end)",
                                   low=0)

    def __post_init__(self) -> None:
        if self.task is None:
            raise ConfigError("task", f"is required, one of {', '.join(D.DOMAIN_DEFAULTS)}")
        for f in dataclasses.fields(self):
            self._check_field(f, getattr(self, f.name))
        if self.point_speed is not None and self.walker != "point":
            raise ConfigError("point_speed", f"is for --walker point only, got --walker {self.walker}")
        if self.point_speed is not None and not (math.isfinite(self.point_speed) and self.point_speed > 0):
            raise ConfigError("point_speed", f"must be a number of metres > 0, got {self.point_speed}")
        if not (math.isfinite(self.rnd_epsilon) and self.rnd_epsilon > 0):
            raise ConfigError("rnd_epsilon", f"must be a number > 0 (finite), got {self.rnd_epsilon}")
        if (self.layout_grid is None) != (self.task != "maze"):
            raise ConfigError("layout", f"a grid is needed for the maze task and only there (task {self.task})")
        if self.rooms is not None and self.task != "four_rooms":
            raise ConfigError("rooms", f"applies to four_rooms only, got {self.rooms!r} for {self.task}")
        if self.method in METHODS:  # its settings, or their defaults (resolved() fills those in)
            defaults = {f.name: f.default for f in dataclasses.fields(self)}
            for name, value in METHODS[self.method][1].items():
                if getattr(self, name) not in (value, defaults[name]):
                    raise ConfigError(name, f"is {value} in --method {self.method}, got {getattr(self, name)} (vary it "
                                            f"with --method {self.preset} and the method's other settings)")
        if self.preset == "rnd" and self.levels is not None and self.levels != 1:
            raise ConfigError("levels", f"must be 1 for --method rnd (the flat baseline), got {self.levels}")
        levels = self.levels if self.levels is not None else (1 if self.preset == "rnd" else D.PAPER_LEVELS)
        if self.noise is not None and (
            len(self.noise) not in (1, levels) or not all(math.isfinite(x) and x >= 0 for x in self.noise)
        ):
            raise ConfigError("noise", f"needs 1 or {levels} (one per level) values >= 0 (finite), got {list(self.noise)}")
        for name in ("top_horizon", "subgoal_range"):
            if getattr(self, name) is not None and levels == 1:
                raise ConfigError(name, "applies to hierarchies only (levels > 1), got 1 level")
        if self.subgoal_range is not None and (
            len(self.subgoal_range) != levels - 1 or not all(math.isfinite(x) and x > 0 for x in self.subgoal_range)
        ):
            raise ConfigError("subgoal_range", f"needs {levels - 1} values (levels 1 to {levels - 1}) > 0 (finite), "
                                               f"got {list(self.subgoal_range)}")
        if self.explore_return and (levels == 1 or (PRESETS[self.preset].get("exploration") != "top"
                                                     and self.goal_return != "on")):
            raise ConfigError("explore_return", f"applies to --method hacx (pi_e above other levels) or, with "
                                                f"--goal-return on, to any hierarchy; got --method {self.method} "
                                                f"with {levels} level(s)")
        if not self.explore_return and self.method not in METHODS:
            defaults = {f.name: f.default for f in dataclasses.fields(self)}
            for name in ("return_patience", "return_shrink"):
                if getattr(self, name) != defaults[name]:
                    raise ConfigError(name, "applies with --explore-return > 0 only")
        if self.novelty != D.NOVELTY and PRESETS[self.preset].get("exploration") != "top":
            raise ConfigError("novelty", f"applies to methods with pi_e (hacx, rnd), got --method {self.method}")
        if (self.explore_return or self.method in METHODS) and self.collect != "serial":
            raise ConfigError("explore_return" if self.explore_return else "method",
                              f"needs --collect serial (the graph of visited cells lives in the collector), got "
                              f"--collect {self.collect}")
        if self.method in METHODS:
            return  # the settings' own pairings below hold once resolved() filled the method's in
        if self.goal_return == "on" and not self.explore_return:
            raise ConfigError("goal_return", "on needs --explore-return > 0 (the graph of visited cells it routes over)")
        if self.route_imitation and self.goal_return != "on":
            raise ConfigError("route_imitation", "> 0 needs --goal-return on (the routes it imitates)")
        if self.route_rows != D.ROUTE_ROWS and not self.route_imitation:
            raise ConfigError("route_rows", f"{self.route_rows} needs --route-imitation > 0")

    @property
    def preset(self) -> str:
        """The :data:`~hacx_torchrl.hierarchy.PRESETS` entry of :attr:`method` (a named method's own preset)."""
        return METHODS[self.method][0] if self.method in METHODS else self.method

    @staticmethod
    def _check_field(f: dataclasses.Field, v: Any) -> None:
        meta, name = f.metadata, f.name
        if v is None:
            if f.default is None:
                return
            raise ConfigError(name, "is required")
        if meta.get("kind") in ("path", "text"):
            if not isinstance(v, str):
                raise ConfigError(name, f"must be a string, got {v!r}")
            return
        if "choices" in meta:
            if v not in meta["choices"]:
                raise ConfigError(name, f"must be one of {', '.join(map(str, meta['choices']))}, got {v!r}")
            return
        values = v if meta.get("nargs") else (v,)
        if meta.get("nargs") and (not isinstance(v, tuple) or not v):
            raise ConfigError(name, f"needs one or more values, got {v!r}")
        kind = int if f.type.startswith("int") else float
        low, high = meta.get("low"), meta.get("high")
        for x in values:
            if isinstance(x, bool) or not isinstance(x, (int, float) if kind is float else int):
                raise ConfigError(name, f"must be {'an int' if kind is int else 'a number'}, got {x!r}")
        if low is None and high is None:
            return  # checked with the other fields (noise: per level; point_speed, rnd_epsilon: > 0)
        if any(not math.isfinite(x) or (low is not None and x < low) or (high is not None and x > high) for x in values):
            got = list(v) if meta.get("nargs") else v
            bounds = f">= {_fmt(low)}" if high is None else f"in [{_fmt(low)}, {_fmt(high)}]"
            what = " (a finite number)" if kind is float else ""
            raise ConfigError(name, f"must be {bounds}{what}, got {got}", label=meta.get("label"))

    # ----- defaults -----
    def resolved(self, *, walker_defaults: bool = True) -> RunConfig:
        """The same run with every ``None`` that stands for a default filled in.

        ``walker_defaults``: apply :data:`~hacx_torchrl.defaults.WALKER_DEFAULTS` to unset
        exploration fields (a new run); ``False`` keeps them ``None``, the preset's values
        (a saved run, also one made before the walker defaults existed).
        """
        d = D.DOMAIN_DEFAULTS[self.task]
        out = {}
        if self.method in METHODS:
            out.update(METHODS[self.method][1])
        if self.levels is None:
            out["levels"] = 1 if self.preset == "rnd" else D.PAPER_LEVELS
        if self.episodes is None:
            out["episodes"] = d["episodes"]
        if self.rnd_phase is None:
            out["rnd_phase"] = d["rnd_phase"]
        if self.rooms is None and self.task == "four_rooms":
            out["rooms"] = "diagonal"
        if walker_defaults:
            for name, value in D.WALKER_DEFAULTS[self.walker].items():
                if getattr(self, name) is None:
                    out[name] = tuple(value) if isinstance(value, list) else value
        pretrain = out.get("pretrain", self.pretrain)
        if pretrain is None:
            out["pretrain"] = d["pretrain"]
        return dataclasses.replace(self, **out)

    # ----- config.json -----
    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict) -> RunConfig:
        """A config read from ``config.json``; fields an older file lacks take the values they had then.

        Those are ``None`` (the preset's or the domain's default) for the exploration flags,
        ``subgoal_velocity`` and ``rooms`` (four_rooms was the paper's diagonal task),
        ``"current"`` for ``explore_reward`` (the only rule before the field), and the field's
        default otherwise. A removed option (:data:`REMOVED`) at a value that leaves the run
        unchanged is dropped; at any other value the file is refused in one line naming the git
        tag that still runs it. Unknown fields (a newer version's) are refused.
        """
        if not isinstance(data, dict):
            raise ConfigError("config", f"must be a JSON object, got {type(data).__name__}", label="config")
        data = {k: v for k, v in data.items() if not _removed_at_neutral(k, v)}
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError("config", f"has fields this version does not know: {unknown}", label="config")
        data.setdefault("explore_reward", "current")  # whatever the default becomes
        for name in ("noise", "subgoal_range"):
            if isinstance(data.get(name), list):
                data[name] = tuple(data[name])
        return cls(**data)

    @classmethod
    def load(cls, path: str) -> RunConfig:
        """Read a ``config.json``; a missing, unreadable or invalid file raises :class:`ConfigError` (one line)."""
        try:
            with open(path) as f:
                data = json.load(f)
        except FileNotFoundError:
            raise ConfigError("config", "is missing: not a run folder of this project", label=f"{path}:") from None
        except (OSError, ValueError) as e:
            raise ConfigError("config", f"is not valid JSON ({type(e).__name__}: {e})", label=f"{path}:") from None
        try:
            return cls.from_dict(data)
        except ConfigError as e:
            raise ConfigError(e.field, f"{e}", label=f"{path}:") from None
        except TypeError as e:
            raise ConfigError("config", f"is not a run config ({e})", label=f"{path}:") from None


def _removed_at_neutral(name: str, value: Any) -> bool:
    """Whether ``name`` is a removed option at a neutral value (False: not a removed option); else raise."""
    if name not in REMOVED:
        return False
    neutral, tag = REMOVED[name]
    if isinstance(value, bool) or value not in neutral:
        raise ConfigError(name, f"{value if isinstance(value, str) else json.dumps(value)} was removed (measured not to "
                                f"help, docs/algorithm.md \"Removed options\"); git checkout {tag} runs it")
    return True


def _fmt(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)
