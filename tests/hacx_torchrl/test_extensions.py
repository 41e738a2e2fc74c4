"""The core's extension points: hook order, a user's own variant, and a core without deviation branches."""

from __future__ import annotations

import ast
import collections
import os

import numpy as np
import pandas as pd
import pytest
import torch

import hacx_envs
import hacx_torchrl
from hacx_torchrl import GoalEnv, Hierarchy, HierarchicalCollector, Trainer, TrainerConfig, preset
from hacx_torchrl.extensions import Extension

PACKAGE = os.path.dirname(hacx_torchrl.__file__)
# The core: HAC and the paper's HACx (and CHAC / flat RND), read top to bottom.
CORE = ["collector", "trainer", "loss", "level", "hierarchy", "rnd", "replay", "goal_env", "transition", "curiosity",
        "learner_process", "collector_process", "checkpoint", "csv_logger", "flat_adam", "extensions"]
# Deviations that are variants now (hacx_torchrl/variants/): the core never names them.
VARIANT_NAMES = ["explore_return", "return_patience", "return_shrink", "return_cell", "goal_return", "route_imitation",
                 "route_rows", "route_buffer", "route", "frontier", "count_novelty", "countnovelty", "imitation", "imitate"]
# Settings still in the core, each with its reason (docs/algorithm.md, "The core's settings"): conditionals on
# them may not grow. The first four wait for an input-encoding and an extra-rows extension point.
CORE_SETTINGS = {
    ("hierarchy", "input_scale"): 7, ("level", "input_scale"): 2, ("hierarchy", "goal_input"): 1,
    ("hierarchy", "subgoal_range"): 2, ("hierarchy", "penalty_goals"): 1, ("collector", "penalty_goals"): 1,
    ("collector", "penalty_subgoal"): 2,
    ("hierarchy", "explore_critic"): 1, ("trainer", "explore_reward"): 2,
    ("checkpoint", "explore_reward"): 1,  # the stored-reward column a checkpoint's pi_e buffer must hold
    ("loss", "preact_l2"): 3, ("trainer", "preact_l2"): 4, ("loss", "target_margin"): 1, ("trainer", "target_margin"): 3,
}


def _tree(module: str) -> ast.Module:
    with open(os.path.join(PACKAGE, f"{module}.py")) as f:
        return ast.parse(f.read())


def _conditions(tree: ast.AST):
    """Every expression the module branches on: if / elif / while / ternary / assert tests, comprehension
    filters and the operands of ``and`` / ``or``."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.If, ast.IfExp, ast.While, ast.Assert)):
            yield node.test
        elif isinstance(node, ast.comprehension):
            yield from node.ifs
        elif isinstance(node, ast.BoolOp):
            yield from node.values


def _identifiers(expr: ast.AST) -> set[str]:
    out = set()
    for n in ast.walk(expr):
        if isinstance(n, ast.Name):
            out.add(n.id)
        elif isinstance(n, ast.Attribute):
            out.add(n.attr)
        elif isinstance(n, ast.keyword) and n.arg:
            out.add(n.arg)
        elif isinstance(n, ast.arg):
            out.add(n.arg)
        elif isinstance(n, ast.Constant) and isinstance(n.value, str) and n.value.isidentifier():
            out.add(n.value)
        elif isinstance(n, ast.alias):
            out.add(n.name)
    return out


def test_the_core_never_names_a_variants_setting_nor_imports_the_variants():
    found = []
    for module in CORE:
        tree = _tree(module)
        body = [n for n in tree.body if not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))]
        for name in sorted(_identifiers(ast.Module(body=body, type_ignores=[]))):  # code, not the module's docstring
            if any(v in name.lower() for v in VARIANT_NAMES) or name.startswith("hacx_torchrl.variants"):
                found.append(f"{module}.py: {name}")
    assert not found, "a deviation's name in the core (make it a variant, docs/algorithm.md):\n" + "\n".join(found)


def test_the_cores_conditionals_on_its_own_settings_do_not_grow():
    counts = collections.Counter()
    for module in CORE:
        seen = set()
        for cond in _conditions(_tree(module)):
            if id(cond) in seen:
                continue
            seen.add(id(cond))
            for name in _identifiers(cond):
                for setting in {s for _, s in CORE_SETTINGS}:
                    if setting in name:
                        counts[module, setting] += 1
    grown = {k: v for k, v in counts.items() if v > CORE_SETTINGS.get(k, 0)}
    assert not grown, f"new branches on a setting (make it a variant instead): {grown}"
    shrunk = {k: (counts.get(k, 0), v) for k, v in CORE_SETTINGS.items() if counts.get(k, 0) < v}
    assert not shrunk, f"fewer branches than recorded (lower CORE_SETTINGS to match): {shrunk}"


def test_the_conditional_walk_sees_a_planted_branch():
    # the walk above must find what it looks for: a branch on a variant's setting in every form it checks
    code = ("def f(cfg, rows):\n    if cfg.explore_return:\n        pass\n    x = 1 if cfg.goal_return else 0\n"
            "    ys = [r for r in rows if r.route_rows]\n    return cfg.a and cfg.return_shrink\n")
    names = set().union(*(_identifiers(c) for c in _conditions(ast.parse(code))))
    assert {"explore_return", "goal_return", "route_rows", "return_shrink"} <= names


# ----- a user's own variant, attached without touching the core -----
class GoalFirst(Extension):
    """A toy variant: every training episode's first top-level subgoal is the end goal itself (clipped into the
    top level's bounds), and each episode's row says so; a count of such episodes is its state."""

    state_key = "goal_first"

    def __init__(self):
        self.episodes = 0
        self.first = None

    def on_episode_start(self, c, state):
        self.first = not c.test

    def act(self, c, level, state, goal):
        if level == c.k - 1 and self.first:
            self.first = False
            return np.clip(c.end_goal, c.low[level], c.high[level]), False
        return None

    def on_episode_end(self, c, stats):
        self.episodes += not c.test
        stats["goal_first"] = float(not c.test)

    def on_log(self, trainer, row, episodes):
        row["goal_first"] = float(episodes["goal_first"].mean())

    def state_dict(self):
        return {"episodes": self.episodes}

    def load_state_dict(self, state_dict):
        self.episodes = state_dict["episodes"]


def _env():
    return GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))


def _trainer(run_dir, extensions, episodes=4):
    torch.manual_seed(0)
    env = _env()
    agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
    cfg = TrainerConfig(episodes=episodes, pretrain_episodes=1, updates=2, batch_size=32, min_buffer=10, eval_every=2,
                        test_episodes=1, checkpoint_every=2, max_buffer_size=5000, progress=False, seed=0)
    return Trainer(env, agent, cfg, run_dir=str(run_dir), extensions=extensions)


def test_a_users_variant_replaces_the_top_levels_first_subgoal_and_logs_its_column(tmp_path):
    t = _trainer(tmp_path / "a", [GoalFirst()])
    batch = t.collector.rollout()
    top = batch["level_1"]
    first = top[top["transition_type"] == 0][0]  # the first hindsight-action row of the top level
    reached = bool(first["next", "no_bootstrap"])  # if level 0 reached it, the row keeps the proposed subgoal
    end_goal = t.collector.end_goal
    if reached:
        assert torch.allclose(first["action"], torch.as_tensor(end_goal, dtype=torch.float32))
    assert batch["episodes", "goal_first"].tolist() == [1.0]
    assert t.collector.evaluate(1)["goal_first"].tolist() == [0.0]  # test episodes: the rule as it is
    log = _trainer(tmp_path / "b", [GoalFirst()]).train()
    assert (log.query("kind == 'train'")["goal_first"] == 1.0).all()


def test_a_variants_state_travels_with_the_collectors_and_a_missing_one_is_refused(tmp_path):
    t = _trainer(tmp_path, [GoalFirst()])
    t.collector.rollout()
    state = t.collector.state_dict()
    assert state["goal_first"] == {"episodes": 1}
    other = HierarchicalCollector(t.env, t.agent, frames_per_batch=1, extensions=[GoalFirst()])
    other.load_state_dict(state)
    assert other.extensions[0].episodes == 1
    with pytest.raises(ValueError, match="belongs to an extension"):
        HierarchicalCollector(t.env, t.agent, frames_per_batch=1).load_state_dict(state)
    with pytest.raises(ValueError, match="no 'goal_first' state"):
        other.load_state_dict({k: v for k, v in state.items() if k != "goal_first"})


def test_a_do_nothing_extension_changes_nothing(tmp_path):
    plain = _trainer(tmp_path / "a", []).train()
    noop = _trainer(tmp_path / "b", [Extension()]).train()
    drop = lambda df: df.drop(columns=[c for c in df.columns if "time" in c])  # noqa: E731
    pd.testing.assert_frame_equal(drop(noop), drop(plain))


class Recorder(Extension):
    def __init__(self):
        self.calls = []

    def setup(self, c):
        self.calls.append("setup")

    def on_episode_start(self, c, state):
        self.calls.append("start")

    def act(self, c, level, state, goal):
        self.calls.append(f"act{level}")

    def on_attempt_end(self, c, level):
        self.calls.append(f"attempt{level}")

    def on_action(self, c, subgoal_state):
        self.calls.append("action")

    def on_episode_end(self, c, stats):
        self.calls.append("end")

    def on_batch(self, c, out, test):
        self.calls.append("batch")


def test_hooks_come_in_the_episodes_order():
    env = _env()
    agent = Hierarchy(preset("hac", levels=2, horizon=3, subgoal_test_prob=0.0), env.hierarchy_spec)
    rec = Recorder()
    c = HierarchicalCollector(env, agent, frames_per_batch=1, extensions=[rec])
    c.set_seed(0)
    c.rollout()
    calls = rec.calls
    assert calls[:4] == ["setup", "start", "act1", "act0"] and calls[-2:] == ["end", "batch"]
    steps = calls.count("action")
    assert steps == c.steps and calls.count("act0") == steps  # one level-0 action per primitive action
    # each top-level attempt: act1, then level 0's actions (act0, action)*, then attempt1
    body = calls[2:-2]
    attempts = " ".join(body).split("attempt1")
    assert attempts[-1] == "" and all(a.strip().startswith("act1 act0 action") for a in attempts[:-1])
    assert len(attempts) - 1 == calls.count("act1") <= 3  # at most H = 3 attempts
