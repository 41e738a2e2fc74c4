"""Run HAC's released, trained ant policies in hacx_envs' ant, through our Hierarchy and collector.

LEVY's HAC repository ships trained TF checkpoints (``ant_environments/*/models/``) whose
networks have our levels' shapes (3 x 64 ReLU, tanh actor, sigmoid critic on [-H, 0]).
This copies their weights into a :class:`~hacx_torchrl.Hierarchy` and measures, with our
collector's greedy test mode and ``hacx_torchrl.analysis``, what a level that HAC's own
code trained does in our env: a check of the env (physics, state layout, projections,
thresholds) and of the test protocol that does not depend on our training.

Convert a checkpoint to ``.npz`` once with ``recipes/hac_checkpoint_to_npz.py`` (no tensorflow), or
with tensorflow (not a dependency of this project):

    python -c "import sys, numpy as np, tensorflow as tf; r = tf.train.load_checkpoint(sys.argv[1]); \\
      np.savez(sys.argv[2], **{k.replace('/', '.'): r.get_tensor(k) for k in r.get_variable_to_shape_map() \\
      if 'target' not in k})" ant_reacher_3_levels/models/HAC.ckpt-99 hac_reacher_3.npz

Example:
    python recipes/hac_reference_policy.py hac_reacher_3.npz --task reacher --levels 3 --horizon 10

Besides success, it prints the ant's distance per action (docs/envs.md "Point speed"): the
torso's path over the successful test episodes, and level 0 walking straight in the open
field (``analysis.walking_speed``).

HAC's end goal is (x, y, z); ours is (x, y). The z input of HAC's top level is folded into
its first-layer bias at ``--goal-z`` (HAC's test goals: z ~ U[0.45, 0.55]), exact for that z.
"""

import argparse
import logging

import numpy as np
import torch

import hacx_envs
from hacx_torchrl import GoalEnv, HierarchicalCollector, Hierarchy, HierarchyConfig, level_key
from hacx_torchrl.experiment import OneLineParser
from hacx_torchrl.analysis import actor_saturation, greedy_reach, q_action_spread, walking_speed


def _linears(module: torch.nn.Module) -> list[torch.nn.Linear]:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


@torch.no_grad()
def load_hac_weights(agent: Hierarchy, weights: dict, goal_z: float) -> None:
    """Copy LEVY's ``{actor,critic}_<level>_fc_<1..4>.{weights,biases}`` into the agent's levels."""
    top = agent.num_levels - 1
    for i, level in enumerate(agent.levels):
        for kind, net in (("actor", level.actor.module.net), ("critic", level.critic.module.net)):
            layers = _linears(net)
            for j, lin in enumerate(layers, start=1):
                w = np.asarray(weights[f"{kind}_{i}_fc_{j}.weights"], dtype=np.float64)  # [in, out]
                b = np.asarray(weights[f"{kind}_{i}_fc_{j}.biases"], dtype=np.float64)
                if j == 1 and i == top and w.shape[0] == lin.in_features + 1:
                    # HAC's top level reads the goal (x, y, z) at rows state_dim .. state_dim + 2
                    z_row = agent.task_spec.state_dim + 2
                    b = b + goal_z * w[z_row]
                    w = np.delete(w, z_row, axis=0)
                if w.shape != (lin.in_features, lin.out_features):
                    raise ValueError(f"{kind}_{i}_fc_{j}: HAC's weights are {w.shape}, level {i} needs "
                                     f"{(lin.in_features, lin.out_features)}: check --levels and --task")
                lin.weight.copy_(torch.from_numpy(w.T))
                lin.bias.copy_(torch.from_numpy(b))


if __name__ == "__main__":
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("weights", help=".npz of a HAC checkpoint (see the module docstring)")
    p.add_argument("--task", default="reacher", choices=["reacher", "four_rooms"])
    p.add_argument("--rooms", default="diagonal", choices=list(hacx_envs.layouts.FOUR_ROOMS_TASKS),
                   help="four rooms: the paper's diagonal task or HAC's random rooms (what HAC's policy was trained on)")
    p.add_argument("--levels", type=int, default=3)
    p.add_argument("--horizon", type=int, default=10, help="HAC's time_scale (reacher: 10 for 3 levels, 23 for 2; "
                                                            "four rooms: 10 for 3, 27 for 2)")
    p.add_argument("--gear", type=float, default=None, help="motor gear (default: 16 for reacher, 15 for four rooms, HAC's)")
    p.add_argument("--episodes", type=int, default=50, help="greedy test episodes (default: 50)")
    p.add_argument("--goal-z", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    if args.levels < 1 or args.horizon < 1 or args.episodes < 1:
        p.error("--levels, --horizon and --episodes must be >= 1")
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    gear = args.gear if args.gear is not None else (16.0 if args.task == "reacher" else 15.0)
    task_kwargs = {"random": args.seed, "gear": gear, **({"rooms": args.rooms} if args.task == "four_rooms" else {})}
    env = GoalEnv(hacx_envs.load("ant", args.task, task_kwargs=task_kwargs))
    agent = Hierarchy(HierarchyConfig(levels=args.levels, horizon=args.horizon), env.hierarchy_spec)
    with np.load(args.weights) as npz:
        load_hac_weights(agent, dict(npz), args.goal_z)
    collector = HierarchicalCollector(env, agent, frames_per_batch=1)
    collector.set_seed(args.seed)
    paths = []  # torso path length and actions of each test episode (docs/envs.md "Point speed")

    def on_step(c):
        if c._steps == 1:
            paths.append([0.0, 0])
        paths[-1][0] += float(np.linalg.norm(c._trace[c._steps] - c._trace[c._steps - 1]))
        paths[-1][1] += 1

    collector.on_step = on_step
    ev = collector.evaluate(args.episodes)
    collector.on_step = None
    won = ev["success"].numpy().astype(bool)
    print(f"HAC's policy in hacx_envs ant {args.task} (gear {gear:g}): greedy success "
          f"{ev['success'].float().mean():.2f}, closest distance {ev['closest_distance'].mean():.2f} m "
          f"over {args.episodes} episodes")
    if won.any():
        length, steps = np.array(paths)[won].sum(axis=0)
        print(f"successful episodes: torso path {length / steps:.3f} m per action")
    field = GoalEnv(hacx_envs.load("ant", "open_field", task_kwargs={"random": args.seed, "gear": gear}))
    walk = walking_speed(field, agent, 8)  # in the open field: no wall stops the walk
    print(f"level 0 walking straight in the open field (subgoal 1.5 m ahead, 8 headings, actions 50-150): median "
          f"{np.median([w['speed'] for w in walk]):.3f} m per action, range "
          f"{min(w['speed'] for w in walk):.3f}-{max(w['speed'] for w in walk):.3f}")
    reach = greedy_reach(env, agent, [(1.5, 0), (-1.5, 0), (0, 1.5), (0, -1.5)], trials=5)
    print(f"level 0 towards a subgoal 1.5 m away in {args.horizon} actions: progress "
          f"{np.mean([r['progress'] for r in reach]):.2f} m, reached {np.mean([r['reached'] for r in reach]):.2f}")
    batch = collector.rollout()  # one training-mode episode: states and goals as the levels see them
    for i in range(args.levels):
        rows = batch[level_key(i)]
        q = q_action_spread(agent, i, rows)
        print(f"level {i}: actor at bound {actor_saturation(agent, i, rows):.2f}, Q mean {q['q_mean']:.2f}, "
              f"Q std over random actions {q['q_action_std']:.3f}")
