"""RandomExplore (issue 42 row f): after the return, pi_e's subgoals are uniform draws in the top level's box."""

from __future__ import annotations

import tempfile

import numpy as np
import pytest

import hacx_envs
from hacx_torchrl import GoalEnv, HierarchicalCollector, Hierarchy, preset
from hacx_torchrl.experiment import build_run
from hacx_torchrl.run_config import RunConfig
from hacx_torchrl.variants import RandomExplore, Returns, RouteImitation
from variants_toys import ROUND, WALLED


def _collector(extensions, tau=1.0, method="hacx"):
    """A 2-level hierarchy on the walled grid; pi_e's and pi_g's top actors counted, the graph holding ROUND."""
    env = GoalEnv(hacx_envs.make_task("point", WALLED, random=0, speed=0.2, max_actions=400))
    agent = Hierarchy(preset(method, levels=2, horizon=[40, 6], tau=tau, noise=0.0, random_action_prob=0.0,
                             subgoal_test_prob=0.0), env.hierarchy_spec)
    calls = {"pi_e": 0, "pi_g": 0}

    def count(name, out):
        def actor(obs, goal):
            calls[name] += 1
            return out(obs, goal)
        return actor

    seek = lambda obs, goal: np.clip(goal[:2] - obs[:2] - 0.5 * obs[2:4], -1.0, 1.0)  # noqa: E731
    col = HierarchicalCollector(env, agent, frames_per_batch=1, max_frames_per_traj=400, extensions=extensions)
    col.set_actors(([seek, count("pi_g", lambda obs, goal: goal[:2].copy())],
                    count("pi_e", lambda obs, goal: obs[:2].copy()) if method == "hacx" else None))
    col.set_seed(0)
    for e in extensions:
        if isinstance(e, Returns):
            e.frontier.record(ROUND, ROUND)
    return col, calls


def test_pi_e_acts_after_the_return_without_it_and_never_with_it():
    col, calls = _collector([Returns(lookahead=2.0)])
    col.rollout()
    assert calls["pi_e"] > 0  # the paper's pi_e takes over where the return ended
    col, calls = _collector([Returns(lookahead=2.0), RandomExplore()])
    batch = col.rollout()
    assert calls["pi_e"] == 0 and bool(batch["episodes", "explore"].all())
    # the top level kept proposing (the return's subgoals, then random ones): more than the return's own attempts
    assert batch["level_1"].shape[0] > 0


def test_random_subgoals_lie_in_the_top_levels_box_and_are_tested_at_hacs_rate():
    col, _ = _collector([RandomExplore()])  # no return: every pi_e subgoal is random
    low, high = col.low[1], col.high[1]
    col._explore, col._test = True, False  # as inside one of pi_e's training episodes
    subgoals, tests = zip(*(col._act(1, np.zeros(4), np.zeros(2), False) for _ in range(2000)))
    subgoals = np.array(subgoals)
    assert (subgoals >= low).all() and (subgoals <= high).all()
    # uniform: each coordinate's mean in the middle of its bounds, its spread (high - low) / sqrt(12)
    np.testing.assert_allclose(subgoals.mean(0), (low + high) / 2, atol=0.05 * (high - low).max())
    np.testing.assert_allclose(subgoals.std(0), (high - low) / np.sqrt(12), rtol=0.1)
    assert np.mean(tests) == pytest.approx(col.test_prob, abs=0.05)


def test_pi_gs_and_test_episodes_keep_their_rules():
    col, calls = _collector([RandomExplore()], tau=0.0)  # pi_g's training episodes only
    col.rollout()
    assert calls["pi_g"] > 0 and calls["pi_e"] == 0
    col, calls = _collector([RandomExplore()], tau=1.0)
    col.evaluate(1)
    assert calls["pi_g"] > 0  # greedy pi_g, as always in test episodes


def test_random_explore_needs_pi_e():
    with pytest.raises(ValueError, match="RandomExplore: replaces pi_e's subgoals; this hierarchy has no pi_e"):
        _collector([RandomExplore()], method="hac")


@pytest.mark.parametrize("method, kinds, explore", [
    ("hacx-return", [Returns, RouteImitation], True),
    ("hacx-return-no-explore-return", [Returns, RouteImitation], False),  # issue 42 row (b)
    ("hacx-return-random-explore", [Returns, RandomExplore, RouteImitation], True),  # row (f)
])
def test_the_named_ablation_methods_compose_their_variants(method, kinds, explore):
    config = RunConfig(task="spiral_maze", walker="point", method=method, point_speed=0.2).resolved()
    assert (config.explore_return, config.goal_return, config.route_imitation) == (10.0, "on", 100.0)
    trainer = build_run(config, tempfile.mkdtemp(), progress=False)
    assert [type(e) for e in trainer.extensions] == kinds
    assert trainer.extensions[0].explore is explore and trainer.extensions[0].goal
