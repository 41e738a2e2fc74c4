"""Hand-derived HAC transitions on a scripted 1-D episode, and collector plumbing."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from hacx_envs.goal_spec import GoalSpace
from hacx_torchrl import GoalEnv, HierarchicalCollector, Hierarchy, HierarchyConfig, TransitionType, level_key
from toy import LineEnv, line_spec, scripted

HA, HG, ST = TransitionType.HINDSIGHT_ACTION, TransitionType.HINDSIGHT_GOAL, TransitionType.SUBGOAL_TEST


def make(goal=3.0, top=lambda s, g: s + 1.0, bottom=lambda s, g: 0.6, *, H=(2, 2), test_prob=0.0, goals=1, max_actions=10, explore=False, tau=1.0,
         penalty_goals="goal"):
    spec = line_spec(max_actions=max_actions)
    cfg = HierarchyConfig(
        levels=2, horizon=list(H), noise=0.0, random_action_prob=0.0, subgoal_test_prob=test_prob,
        num_replay_goals=goals, exploration=["none", "rnd"] if explore else "none", tau=tau, penalty_goals=penalty_goals,
    )
    agent = Hierarchy(cfg, spec)
    env = GoalEnv(LineEnv(goal=goal), spec=spec)
    col = HierarchicalCollector(env, agent, frames_per_batch=1, total_frames=-1)
    actors = [scripted(bottom), scripted(top)]
    agent.numpy_actors = lambda: (actors, scripted(top) if explore else None)
    return col


def rows(td):
    """(obs, goal, action, next_obs, reward, no_bootstrap, type) per row, rounded."""
    r = lambda t: [round(float(v), 6) for v in t.reshape(-1)]  # noqa: E731
    return [
        (r(td["observation"][j])[0], r(td["goal"][j])[0], r(td["action"][j])[0], r(td["next", "observation"][j])[0],
         float(td["next", "reward"][j]), bool(td["next", "no_bootstrap"][j]), int(td["transition_type"][j]))
        for j in range(td.batch_size[0])
    ]


def test_reachable_subgoals_exact_transitions():
    col = make()
    b = col.rollout()
    assert rows(b[level_key(0)]) == [
        (0.0, 1.0, 0.6, 0.6, 0.0, True, HA),  # subgoal 1.0 reached at 0.6 (|0.4| <= 0.5)
        (0.0, 0.6, 0.6, 0.6, 0.0, True, HG),  # hindsight goal = last achieved state
        (0.6, 1.6, 0.6, 1.2, 0.0, True, HA),
        (0.6, 1.2, 0.6, 1.2, 0.0, True, HG),
    ]
    assert rows(b[level_key(1)]) == [
        (0.0, 3.0, 1.0, 0.6, -1.0, False, HA),  # lower level reached it: keep the proposed subgoal
        (0.6, 3.0, 1.6, 1.2, -1.0, False, HA),
        (0.0, 1.2, 1.0, 0.6, -1.0, False, HG),  # |0.6 - 1.2| > 0.5: relabelled but missed
        (0.6, 1.2, 1.6, 1.2, 0.0, True, HG),
    ]
    ep = b["episodes"]
    assert ep["steps"].tolist() == [2] and ep["success"].tolist() == [False]
    assert ep["closest_distance"].item() == pytest.approx(1.8)
    assert b["collector", "traj_ids"].tolist() == [0, 0]  # one id per primitive action
    assert b["visited", "achieved_goal"].reshape(-1).tolist() == pytest.approx([0.0, 0.6, 1.2])


def test_missed_tested_subgoal_gets_penalty_and_hindsight_action():
    # Top proposes x + 3; the bottom moves 0.6 per step and misses after H0 = 2 attempts.
    col = make(top=lambda s, g: s + 3.0, H=(2, 1), test_prob=1.0)
    b = col.rollout()
    lvl1 = rows(b[level_key(1)])
    assert lvl1 == [
        (0.0, 3.0, 1.2, 1.2, -1.0, False, HA),  # hindsight action = the state reached, 1.2
        (0.0, 3.0, 3.0, 1.2, -1.0, True, ST),  # original subgoal, penalty -H1 = -1, no bootstrap
        (0.0, 1.2, 1.2, 1.2, 0.0, True, HG),
    ]
    lvl0 = rows(b[level_key(0)])
    assert [r[-1] for r in lvl0] == [HA, HA, HG, HG]
    assert lvl0[0] == (0.0, 3.0, 0.6, 0.6, -1.0, False, HA)
    assert lvl0[2] == (0.0, 1.2, 0.6, 0.6, -1.0, False, HG)  # |0.6 - 1.2| > 0.5
    assert lvl0[3] == (0.6, 1.2, 0.6, 1.2, 0.0, True, HG)


def _boxed(noise: float, random_prob: float, subgoal_range):
    # The top level (r = 0.25 around the state, or anywhere) proposes its own state plus noise, or a
    # uniform subgoal; every subgoal is tested, so each missed one's ST row keeps it.
    cfg = HierarchyConfig(levels=2, horizon=[1, 20], noise=noise, random_action_prob=random_prob,
                          subgoal_test_prob=1.0, num_replay_goals=0, subgoal_range=subgoal_range)
    spec = line_spec(max_actions=20, threshold=0.01)
    agent = Hierarchy(cfg, spec)
    col = HierarchicalCollector(GoalEnv(LineEnv(goal=9.0), spec=spec), agent, frames_per_batch=1, total_frames=-1)
    actors = [scripted(lambda s, g: 0.3), scripted(lambda s, g: s)]  # level 0 moves on: the box moves with it
    agent.numpy_actors = lambda: (actors, None)
    col.set_seed(0)
    st = [r for _ in range(10) for r in rows(col.rollout()[level_key(1)]) if r[-1] == ST]
    assert len({r[0] for r in st}) > 10  # proposed from many states
    return np.array([r[2] - r[0] for r in st])  # subgoal - state


def test_subgoal_range_draws_noise_and_random_subgoals_in_the_box_around_the_state():
    offsets = _boxed(noise=0.4, random_prob=0.0, subgoal_range=[0.25])  # std 0.4 * 0.25 = 0.1, clipped at 0.25
    assert len(offsets) > 100 and np.abs(offsets).max() <= 0.25 + 1e-9
    assert 0.07 < offsets.std() < 0.12
    uniform = _boxed(noise=0.0, random_prob=1.0, subgoal_range=[0.25])
    assert np.abs(uniform).max() <= 0.25 + 1e-9 and uniform.std() == pytest.approx(0.25 / math.sqrt(3), rel=0.25)
    anywhere = _boxed(noise=0.0, random_prob=1.0, subgoal_range=None)  # HAC's: uniform in [-10, 10]
    assert np.abs(anywhere).max() > 5.0


def test_no_penalty_without_subgoal_test():
    col = make(top=lambda s, g: s + 3.0, H=(2, 1), test_prob=0.0)
    assert ST not in b_types(col.rollout()[level_key(1)])


def b_types(td):
    return td["transition_type"].tolist()


def test_higher_goal_reached_returns_early_without_penalty():
    # End goal 1.0 is reached at x = 0.6 while level 0 chases subgoal 5.0.
    col = make(goal=1.0, top=lambda s, g: s + 5.0, H=(3, 3), test_prob=1.0)
    b = col.rollout()
    assert b["episodes", "success"].tolist() == [True] and b["episodes", "steps"].tolist() == [1]
    assert rows(b[level_key(1)]) == [
        (0.0, 1.0, 0.6, 0.6, 0.0, True, HA),  # missed subgoal -> hindsight 0.6; end goal reached -> r=0
        (0.0, 0.6, 0.6, 0.6, 0.0, True, HG),
    ]
    assert rows(b[level_key(0)])[0] == (0.0, 5.0, 0.6, 0.6, -1.0, False, HA)


def test_time_limit_is_never_terminal_and_gives_no_penalty():
    col = make(top=lambda s, g: s + 3.0, H=(5, 5), test_prob=1.0, max_actions=3)
    b = col.rollout()
    assert b["episodes", "steps"].tolist() == [3]
    lvl1 = b[level_key(1)]
    assert ST not in b_types(lvl1)  # level 0 stopped by the time limit, not maxed out
    ha = lvl1[lvl1["transition_type"] == HA]
    assert not ha["next", "no_bootstrap"].any()


def test_two_replay_goals_relabel_every_transition():
    torch.manual_seed(0)
    col = make(bottom=lambda s, g: 0.2, top=lambda s, g: s + 10.0, H=(4, 1), goals=2)
    col.set_seed(3)
    lvl0 = col.rollout()[level_key(0)]
    hg = lvl0[lvl0["transition_type"] == HG]
    assert hg.batch_size[0] == 2 * 4  # 2 goals x all 4 transitions of the sequence
    achieved = lvl0[lvl0["transition_type"] == HA]["next", "achieved_goal"].reshape(-1)
    goals = hg["goal"].reshape(2, 4)
    assert goals[1].tolist() == pytest.approx([achieved[-1].item()] * 4)  # the last index, always
    assert any(goals[0, 0].item() == pytest.approx(a.item()) for a in achieved)  # a random index
    # reward 0 exactly where the next state is within threshold of the new goal
    d = (hg["next", "achieved_goal"] - hg["goal"]).abs().reshape(-1)
    assert torch.equal(hg["next", "reward"].reshape(-1) == 0, d <= 0.5)


def test_test_mode_is_greedy_and_top_level_unlimited():
    col = make(top=lambda s, g: s + 0.5, bottom=lambda s, g: 0.5, H=(1, 1), max_actions=20)
    ep = col.evaluate(2)
    # top has H=1 but is unlimited in test mode: it keeps proposing until the goal 3.0
    assert ep["success"].tolist() == [True, True]
    assert ep["steps"].tolist() == [5, 5]  # 0.5 per step; |3 - 2.5| <= 0.5 after 5 steps


def test_training_top_level_limited_to_H():
    col = make(top=lambda s, g: s + 0.5, bottom=lambda s, g: 0.5, H=(1, 1), max_actions=20)
    ep = col.rollout()["episodes"]
    assert ep["steps"].tolist() == [1]


def test_tau_selects_exploration_policy():
    col = make(explore=True, tau=1.0)
    assert col.rollout()["episodes", "explore"].all()
    col = make(explore=True, tau=0.0)
    assert not col.rollout()["episodes", "explore"].any()


def test_tags_and_dtypes():
    b = make().rollout()
    for i in range(2):
        td = b[level_key(i)]
        assert td["level"].dtype == torch.int64 and (td["level"] == i).all()
        assert td["transition_type"].dtype == torch.int64
        assert td["next", "no_bootstrap"].dtype == torch.bool
        assert td["observation"].dtype == torch.float32
        assert td["next", "reward"].shape == (td.batch_size[0], 1)


def test_batch_holds_whole_episodes_up_to_frames_per_batch():
    col = make()
    col.frames_per_batch = 5
    b = col.rollout()
    assert b["episodes"].batch_size[0] == 3  # 2 steps each: 3 episodes >= 5 frames
    assert b["episodes", "episode"].tolist() == [0, 1, 2]


def test_policy_must_be_hierarchy():
    spec = line_spec()
    with pytest.raises(TypeError, match="Hierarchy"):
        HierarchicalCollector(GoalEnv(LineEnv(), spec=spec), torch.nn.Linear(1, 1), frames_per_batch=1)


def _line_env():
    return GoalEnv(LineEnv(goal=3.0), spec=line_spec(max_actions=20))


def test_runs_under_multisync_collector_with_two_workers_and_syncs_weights():
    from torchrl.collectors import MultiSyncCollector

    from hacx_torchrl import split_batch

    cfg = HierarchyConfig(levels=2, horizon=3, noise=0.0, random_action_prob=0.0, subgoal_test_prob=0.0)
    agent = Hierarchy(cfg, line_spec(max_actions=20))
    col = MultiSyncCollector(
        [_line_env, _line_env], agent, collector_class=HierarchicalCollector, frames_per_batch=40, total_frames=-1
    )
    try:
        it = iter(col)
        parts = split_batch(next(it))
        assert len(parts) == 2
        for p in parts:
            assert p["collector", "traj_ids"].numel() >= 20  # 40 frames split over 2 workers, whole episodes
            assert (p[level_key(0)]["level"] == 0).all() and (p[level_key(1)]["level"] == 1).all()
            assert not (p[level_key(0)]["action"] == 1.0).all()
        # saturate level 0's actor at +1: after the weight update every primitive action is 1.0
        with torch.no_grad():
            out = agent.levels[0].actor.module.net[-1]
            out.weight.zero_()
            out.bias.fill_(50.0)
        col.update_policy_weights_()
        parts = split_batch(next(it))
        for p in parts:
            lvl0 = p[level_key(0)]
            ha = lvl0[lvl0["transition_type"] == HA]
            assert (ha["action"] == 1.0).all()
    finally:
        col.shutdown()


def test_tau_holds_over_many_episodes():
    col = make(explore=True, tau=0.6, goal=0.5)  # episodes end after one step: cheap
    col.set_seed(0)
    col.frames_per_batch = 2000
    ep = col.rollout()["episodes"]
    assert ep.batch_size[0] >= 2000
    assert abs(ep["explore"].float().mean().item() - 0.6) < 0.04  # ~3.5 sigma at n = 2000


def test_exploration_policy_drives_top_level_and_ignores_goal():
    # pi_e proposes x + 1 whatever the goal; pi_g would propose x - 1
    col = make(explore=True, tau=1.0, top=lambda s, g: s - 1.0)
    col.agent.numpy_actors = lambda: (
        [scripted(lambda s, g: 0.6), scripted(lambda s, g: s - 1.0)],
        scripted(lambda s, g: (s + 1.0) if g is None else np.nan),
    )
    lvl1 = col.rollout()[level_key(1)]
    ha = lvl1[lvl1["transition_type"] == HA]
    assert ha["action"].reshape(-1).tolist() == pytest.approx([1.0, 1.6])


def test_test_mode_uses_goal_policy_even_with_explorer():
    col = make(explore=True, tau=1.0)
    assert not col.evaluate(3)["explore"].any()


def test_penalty_is_minus_H_of_the_testing_level():
    # H1 = 2, so the penalty (-2) differs from the ordinary -1; both attempts miss and are penalised.
    col = make(top=lambda s, g: s + 3.0, H=(2, 2), test_prob=1.0)
    assert rows(col.rollout()[level_key(1)]) == [
        (0.0, 3.0, 1.2, 1.2, -1.0, False, HA),
        (0.0, 3.0, 3.0, 1.2, -2.0, True, ST),
        (1.2, 3.0, 2.4, 2.4, -1.0, False, HA),
        (1.2, 3.0, 4.2, 2.4, -2.0, True, ST),
        (0.0, 2.4, 1.2, 1.2, -1.0, False, HG),
        (1.2, 2.4, 2.4, 2.4, 0.0, True, HG),
    ]


def test_state_dict_resumes_the_same_episodes_and_leaves_the_policy_to_its_owner():
    import hacx_envs
    from hacx_torchrl import preset

    def build(seed):
        env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": seed}))
        torch.manual_seed(0)
        agent = Hierarchy(preset("hac", levels=2, horizon=5), env.hierarchy_spec)
        col = HierarchicalCollector(env, agent, frames_per_batch=1, total_frames=-1)
        col.set_seed(seed)
        return col

    col = build(0)
    col.rollout()
    sd = col.state_dict()
    assert "policy_state_dict" not in sd and sd["episode"] == 1
    want = col.rollout()
    other = build(7)  # other seeds everywhere: only the loaded state can make it agree
    other.load_state_dict(sd)
    got = other.rollout()
    assert torch.equal(got["level_0", "action"], want["level_0", "action"])
    assert got["episodes", "episode"].tolist() == [1]


def test_penalty_goals_also_subgoal_adds_the_penalty_with_the_missed_subgoal_as_goal():
    # test_penalty_is_minus_H_of_the_testing_level with the end goal at 5: both tested subgoals
    # (3.0 from 0, 4.2 from 1.2) are missed; each penalty row comes again with the subgoal as
    # its goal, tagged as a relabelled (hindsight-goal) row, so pi_e's buffer does not get it twice
    col = make(goal=5.0, top=lambda s, g: s + 3.0, H=(2, 2), test_prob=1.0, penalty_goals="also-subgoal")
    assert rows(col.rollout()[level_key(1)]) == [
        (0.0, 5.0, 1.2, 1.2, -1.0, False, HA),
        (0.0, 5.0, 3.0, 1.2, -2.0, True, ST),
        (0.0, 3.0, 3.0, 1.2, -2.0, True, HG),
        (1.2, 5.0, 2.4, 2.4, -1.0, False, HA),
        (1.2, 5.0, 4.2, 2.4, -2.0, True, ST),
        (1.2, 4.2, 4.2, 2.4, -2.0, True, HG),
        (0.0, 2.4, 1.2, 1.2, -1.0, False, HG),
        (1.2, 2.4, 2.4, 2.4, 0.0, True, HG),
    ]
    plain = make(goal=5.0, top=lambda s, g: s + 3.0, H=(2, 2), test_prob=1.0)
    assert [r for r in rows(plain.rollout()[level_key(1)]) if r[-1] != HG] == [  # HAC's rows are the same
        (0.0, 5.0, 1.2, 1.2, -1.0, False, HA), (0.0, 5.0, 3.0, 1.2, -2.0, True, ST),
        (1.2, 5.0, 2.4, 2.4, -1.0, False, HA), (1.2, 5.0, 4.2, 2.4, -2.0, True, ST)]


def test_penalty_as_goal_is_skipped_where_the_attempt_passed_within_the_end_goal_threshold():
    # end-goal threshold 2.0 (subgoal 0.5): attempt 1 ends at 1.2, 1.8 from its subgoal 3.0, so
    # "the goal 3.0" was reached and no -H row is written for it; attempt 2 ends at 1.8, 2.4 from 4.2
    spec = line_spec(max_actions=10)
    spec = dataclasses.replace(spec, end_goal=GoalSpace(low=[-10.0], high=[10.0], threshold=[2.0]))
    cfg = HierarchyConfig(levels=2, horizon=[2, 2], noise=0.0, random_action_prob=0.0, subgoal_test_prob=1.0,
                          num_replay_goals=0, penalty_goals="also-subgoal")
    agent = Hierarchy(cfg, spec)
    col = HierarchicalCollector(GoalEnv(LineEnv(goal=9.0), spec=spec), agent, frames_per_batch=1, total_frames=-1)
    actors = [scripted(lambda s, g: 0.6 if s[0] < 1 else 0.3), scripted(lambda s, g: s + 3.0)]
    agent.numpy_actors = lambda: (actors, None)
    assert rows(col.rollout()[level_key(1)]) == [
        (0.0, 9.0, 1.2, 1.2, -1.0, False, HA),
        (0.0, 9.0, 3.0, 1.2, -2.0, True, ST),
        (1.2, 9.0, 1.8, 1.8, -1.0, False, HA),
        (1.2, 9.0, 4.2, 1.8, -2.0, True, ST),
        (1.2, 4.2, 4.2, 1.8, -2.0, True, HG),
    ]
    with pytest.raises(ValueError, match="penalty_goals"):
        HierarchyConfig(levels=2, penalty_goals="bogus")
