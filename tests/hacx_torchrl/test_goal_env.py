"""GoalEnv over hacx_envs, over another dm_control task, and over a Gym-like env."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from dm_control import suite
from torchrl.envs.utils import check_env_specs

import hacx_envs
from hacx_envs.goal_spec import GoalSpace, HierarchySpec
from hacx_torchrl import GoalEnv
from toy import LineEnv, line_spec


def test_hacx_envs_task_specs_and_rollout():
    env = GoalEnv(hacx_envs.load("point", "four_rooms", task_kwargs={"random": 0}))
    check_env_specs(env)
    td = env.rollout(5)
    assert td["observation"].dtype == torch.float32 and td["observation"].shape == (5, 4)
    assert td["desired_goal"].shape == (5, 2)
    assert (td["next", "reward"] == -1).all()


def test_success_terminates_with_reward_zero():
    env = GoalEnv(LineEnv(goal=1.0), spec=line_spec())
    td = env.step(env.reset().set("action", torch.tensor([1.0])))
    assert td["next", "reward"].item() == 0.0 and td["next", "terminated"].item() and td["next", "done"].item()


def test_truncation_at_max_actions_is_not_termination():
    env = GoalEnv(LineEnv(goal=9.0), spec=line_spec(max_actions=3))
    td = env.rollout(10, policy=lambda td: td.set("action", torch.tensor([0.0])))
    assert td.batch_size[0] == 3
    assert td["next", "truncated"][-1].item() and not td["next", "terminated"].any()


def _pm_state(raw):
    return np.concatenate([raw["position"], raw["velocity"]])


def _pm_xy(state):
    return np.asarray(state)[..., :2]


def test_other_dm_control_task_with_user_spec():
    base = suite.load("point_mass", "easy", task_kwargs={"random": 0})
    space = GoalSpace(low=[-0.3, -0.3], high=[0.3, 0.3], threshold=[0.02, 0.02])
    spec = HierarchySpec(
        state_dim=4, action_low=[-1, -1], action_high=[1, 1], end_goal=space, subgoal=space,
        project_end_goal=_pm_xy, project_subgoal=_pm_xy, max_actions=50,
    )
    env = GoalEnv(base, spec=spec, state_fn=_pm_state)
    env.set_seed(3)
    s, g = env.reset_numpy()
    assert s.shape == (4,) and g.shape == (2,) and (np.abs(g) <= 0.3).all()  # goal drawn from the spec
    check_env_specs(env)


def test_seeding_is_reproducible():
    def states(seed):
        env = GoalEnv(hacx_envs.load("point", "reacher"))
        env.set_seed(seed)
        s0, g0 = env.reset_numpy()
        return np.concatenate([s0, g0, env.step_numpy(np.array([0.5, -0.5]))])

    np.testing.assert_array_equal(states(5), states(5))
    assert not np.array_equal(states(5), states(6))


def test_bad_env_and_missing_spec():
    with pytest.raises(TypeError, match="dm_control"):
        GoalEnv(object())
    with pytest.raises(ValueError, match="spec"):
        GoalEnv(LineEnv())


def test_state_dict_restores_the_goal_and_start_draws():
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    env.set_seed(3)
    env.reset_numpy()
    saved = env.state_dict()
    after = [tuple(np.concatenate(env.reset_numpy())) for _ in range(3)]
    other = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 99}))
    other.load_state_dict(saved)
    assert [tuple(np.concatenate(other.reset_numpy())) for _ in range(3)] == after
    assert len(set(after)) == 3  # the draws differ from reset to reset: the state is what made them equal


def test_reset_with_a_chosen_goal_moves_the_task_goal():
    env = GoalEnv(hacx_envs.load("point", "four_rooms", task_kwargs={"random": 0}))
    state, goal = env.reset_numpy(goal=np.array([5.0, -5.0]))
    assert np.array_equal(goal, [5.0, -5.0]) and np.array_equal(env.goal, [5.0, -5.0])
    assert np.array_equal(env.base_env.task.goal, [5.0, -5.0])
    assert env.reset_numpy()[1].tolist() != [5.0, -5.0]  # the next plain reset draws again
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.reset_numpy(goal=np.zeros(3))
    with pytest.raises(ValueError, match="set_goal"):
        GoalEnv(LineEnv(goal=1.0), spec=line_spec()).reset_numpy(goal=np.zeros(1))
