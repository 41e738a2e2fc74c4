"""Compose a 3-level HACx on dm_control's own ``point_mass`` with your own goal projection.

Uses only the public API: a HierarchySpec describes the goal task, GoalEnv adapts the
dm_control env, a config describes the hierarchy, the Trainer runs HAC's schedule.

Example:
    python recipes/custom_point_mass.py --episodes 200 --out runs/custom_point_mass
"""

import argparse

import numpy as np
import torch

# hacx_envs first: on a headless machine it picks MuJoCo's EGL/OSMesa backend before dm_control loads
from hacx_envs import GoalSpace, HierarchySpec
from hacx_torchrl import GoalEnv, Hierarchy, HierarchyConfig, RNDCurriculum, Trainer, TrainerConfig
from hacx_torchrl.experiment import OneLineParser
from dm_control import suite  # noqa: E402


def state_of(observation) -> np.ndarray:
    """The state vector from point_mass's observation dict: (x, y, vx, vy)."""
    return np.concatenate([observation["position"], observation["velocity"]])


def position(state: np.ndarray) -> np.ndarray:
    """Our goal projection: the ball's (x, y). Module-level, so it pickles for worker processes."""
    return np.asarray(state)[..., :2]


def make_env(seed: int) -> GoalEnv:
    arena = GoalSpace(low=[-0.25, -0.25], high=[0.25, 0.25], threshold=[0.03, 0.03], names=("x", "y"))
    spec = HierarchySpec(
        state_dim=4, action_low=[-1, -1], action_high=[1, 1],
        end_goal=arena, subgoal=arena,  # subgoals live in the same (x, y) space
        project_end_goal=position, project_subgoal=position,
        max_actions=200,
    )
    # The suite's own target is ignored: GoalEnv draws an end goal from `spec.end_goal` at each reset.
    return GoalEnv(suite.load("point_mass", "easy", task_kwargs={"random": seed}), spec=spec, state_fn=state_of)


if __name__ == "__main__":
    p = OneLineParser(description="3-level HACx on dm_control point_mass")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/custom_point_mass")
    args = p.parse_args()
    if args.episodes < 0:
        p.error(f"--episodes must be >= 0, got {args.episodes}")
    torch.manual_seed(args.seed)
    env = make_env(args.seed)
    config = HierarchyConfig(
        levels=3, horizon=[6, 6, 6], noise=[0.1, 0.2, 0.3], exploration=["none", "none", "rnd"], tau=0.6
    )
    agent = Hierarchy(config, env.hierarchy_spec)
    rnd = RNDCurriculum(input_low=[-0.25, -0.25], input_high=[0.25, 0.25], phase_episodes=10, seed=args.seed)
    schedule = TrainerConfig(
        episodes=args.episodes, pretrain_episodes=10, batch_size=256, eval_every=50, test_episodes=20, seed=args.seed
    )
    log = Trainer(env, agent, schedule, run_dir=args.out, rnd=rnd, run_config=vars(args)).train()
    print(log[log["kind"] == "eval"][["episode", "success", "closest_distance"]].to_string(index=False))
