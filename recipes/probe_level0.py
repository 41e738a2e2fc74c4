"""Can level 0 learn to walk on its own? A scripted level 1 proposes nearby subgoals.

A 2-level agent (HAC's rules and hyperparameters, H = 10) on the ant reacher arena,
whose top level is replaced by a script: each subgoal lies ``--near`` metres away in a
random direction, at z = 0.5, with velocity targets N(0, ``--velocity-std``^2) per axis
(0: at rest). As in HAC, 30 % of level 1's training actions are still uniform random
subgoals over the whole subgoal space (random velocities included). No subgoal testing. Every 50 episodes it prints the greedy level 0's
progress towards subgoals 1.5 m away (4 directions x 3 resets) and its replay statistics.
docs/results.md ("Why the ant runs fail", point 5) reports what it measured.

Example:
    python recipes/probe_level0.py --seed 0 --episodes 300 --velocity-std 0.85
"""

import argparse
import logging
import time

import numpy as np
import torch

import hacx_envs
from hacx_torchrl import GoalEnv, Hierarchy, HierarchyConfig, Trainer, TrainerConfig
from hacx_torchrl.experiment import OneLineParser
from hacx_torchrl.analysis import actor_saturation, greedy_reach, hindsight_goal_stats, q_action_spread

if __name__ == "__main__":
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=300, help="training episodes of <= 100 actions (default: 300)")
    p.add_argument("--near", type=float, nargs=2, default=[1.0, 2.0], help="subgoal distance range in m (default: 1 2)")
    p.add_argument("--velocity-std", type=float, default=0.0, help="std of the subgoals' velocity targets (m/s)")
    p.add_argument("--out", default=None, help="run folder (default: runs/probe_level0/seed_<seed>_v<std>)")
    args = p.parse_args()
    if args.episodes < 1 or not 0 < args.near[0] <= args.near[1] or args.velocity_std < 0:
        p.error("--episodes must be >= 1, --near 0 < low <= high, --velocity-std >= 0")
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    env = GoalEnv(hacx_envs.load("ant", "reacher", task_kwargs={"random": args.seed}))
    spec = env.hierarchy_spec
    agent = Hierarchy(HierarchyConfig(levels=2, horizon=10, noise=[0.2, 0.0], subgoal_test_prob=0.0), spec)
    rng = np.random.default_rng(args.seed)
    vmax = spec.subgoal.high[3:]

    def scripted_top(state, goal):
        sub = spec.project_subgoal(state).astype(np.float64)
        r, angle = rng.uniform(*args.near), rng.uniform(0.0, 2.0 * np.pi)
        sub[:2] += r * np.cos(angle), r * np.sin(angle)
        sub[2] = 0.5
        sub[3:] = np.clip(args.velocity_std * rng.normal(size=2), -vmax, vmax)
        return sub

    learned = agent.numpy_actors
    agent.numpy_actors = lambda: ([learned()[0][0], scripted_top], None)  # level 0 learned, level 1 scripted
    out = args.out or f"runs/probe_level0/seed_{args.seed}_v{args.velocity_std:g}"
    trainer = Trainer(env, agent, TrainerConfig(episodes=args.episodes, pretrain_episodes=0, checkpoint_every=0,
                                                progress=False, seed=args.seed), run_dir=out)
    start = time.time()
    for episode in range(1, args.episodes + 1):
        trainer.store(trainer.collector.rollout())
        trainer.learn()
        if episode % 50 == 0 or episode == args.episodes:
            batch = trainer.buffers[0].sample(2048)
            hg = hindsight_goal_stats(agent, 0, batch)
            q = q_action_spread(agent, 0, batch)
            reach = greedy_reach(env, agent, [(1.5, 0), (-1.5, 0), (0, 1.5), (0, -1.5)], trials=3)
            print(f"episode {episode}: greedy progress {np.mean([r['progress'] for r in reach]):.2f} m, "
                  f"reached {np.mean([r['reached'] for r in reach]):.2f} | HG met at start {hg['met_at_start_share']:.2f}, "
                  f"actor at bound {actor_saturation(agent, 0, batch):.2f}, Q std over actions {q['q_action_std']:.3f} "
                  f"| {time.time() - start:.0f} s", flush=True)
