"""Issue 15 probe (session 19): are the lower levels' critics a distance to plan with (search on the replay buffer)?

SoRB (Eysenbach et al. 2019) with a level's critic as the edge model: nodes are the top level's
replay states (one per --cell m cell), plus the goal; u -> v is an edge where the two lie within
--radius m and level --edge-level's -Q(u, pi(u, v), v) (its actions to reach v) is below --edge-cost.
Printed per --edge-cost: edges, edges between cells far apart along the corridor (across a wall),
how far along the corridor the start's component goes; then --trials greedy test episodes with the
top level proposing the furthest node of the shortest path that level 2 rates below --reach-cost.
Usage: .venv/bin/python docs/results/probes/graph_probe.py RUN_DIR [--trials 1] [--edge-cost 3 6]
"""
import argparse

import numpy as np
import torch
from scipy.sparse.csgraph import shortest_path

from hacx_envs import layouts
from hacx_torchrl.analysis._common import _at_rest, _f32, _path_along, _policy, level_goal_space
from hacx_torchrl.experiment import open_run

p = argparse.ArgumentParser()
p.add_argument("run")
p.add_argument("--trials", type=int, default=2)
p.add_argument("--cell", type=float, default=2.0)
p.add_argument("--radius", type=float, default=4.0, help="edges only between nodes this close (m)")
p.add_argument("--edge-level", type=int, default=1, help="the level whose critic rates the edges")
p.add_argument("--edge-cost", type=float, nargs="+", default=[3.0], help="an edge where that level's -Q is below this")
p.add_argument("--reach-cost", type=float, default=5.0, help="propose the furthest path node the level below the top rates below this")
args = p.parse_args()
torch.set_num_threads(1)
tr = open_run(p, args.run)
agent, collector = tr.agent, tr.collector
layout = tr.env.base_env.task.layout
top_i = agent.num_levels - 1
proj_sub, state_dim = agent.task_spec.project_subgoal, agent.task_spec.state_dim

# nodes: one replay state per cell of the visited region, and the goal last
rb = tr.buffers[top_i]
xy = rb.storage[: len(rb)]["next", "observation"][:, :2].numpy().astype(np.float64)
keys = np.floor(xy / args.cell).astype(np.int64)
_, first = np.unique(keys, axis=0, return_index=True)
goal_xy = (layout.goal.low + layout.goal.high) / 2  # the task's fixed end goal (the spiral's is one point)
nodes = np.vstack([xy[np.sort(first)], goal_xy[None]])
K = len(nodes)
centres, along = layouts.corridor_cells(layout, cell=0.5)
node_along = _path_along(centres, along, nodes)
print(f"{K - 1} nodes from {len(rb)} top-level rows; furthest node {node_along[:-1].max():.1f} m of path", flush=True)


def cost(index: int, states: np.ndarray, targets_xy: np.ndarray) -> np.ndarray:
    """-Q of level ``index`` from each state (full observation) to each target at rest, states x targets."""
    lvl, pi = agent.levels[index], _policy(agent, index)
    _, proj = level_goal_space(agent, index)
    g = _f32(proj(_at_rest(targets_xy, lvl.obs_dim)))
    out = np.empty((len(states), len(targets_xy)))
    with torch.no_grad():
        for i in range(len(states)):
            s = _f32(states[i]).expand(len(targets_xy), -1)
            out[i] = -lvl.critic.module(s, g, pi(s, g)).numpy()[:, 0]
    return out


node_states = _at_rest(nodes, state_dim)
euclid = np.linalg.norm(nodes[:, None] - nodes[None], axis=2)
edge_c = cost(args.edge_level, node_states, nodes)
wrong = np.abs(node_along[:, None] - node_along[None]) > 2 * euclid + 6  # across a wall (for the report only)

for edge_cost in args.edge_cost:
    ok = (euclid <= args.radius) & (edge_c < edge_cost) & ~np.eye(K, dtype=bool)
    w = np.where(ok, np.maximum(euclid, 1e-3), 0.0)
    dist, pred = shortest_path(w, directed=True, return_predecessors=True)
    calls = []

    def planner(observation, goal):
        here = observation[:2].astype(np.float64)
        d = np.linalg.norm(nodes - here, axis=1)
        c0 = cost(args.edge_level, observation[None].astype(np.float64), nodes)[0]
        starts = np.flatnonzero((d <= args.radius) & (c0 < edge_cost))
        if not len(starts):
            starts = np.array([int(d.argmin())])
        reach = np.isfinite(dist[starts]).any(axis=0)
        target = K - 1 if reach[K - 1] else int(np.flatnonzero(reach)[np.linalg.norm(nodes[reach] - goal_xy, axis=1).argmin()])
        start = starts[(d[starts] + dist[starts, target]).argmin()]
        path = [target]
        while path[-1] != start and path[-1] >= 0:
            path.append(int(pred[start, path[-1]]))
        path = path[::-1]  # start ... target
        c2 = cost(top_i - 1, observation[None].astype(np.float64), nodes[path])[0]
        ok2 = np.flatnonzero(c2 < args.reach_cost)
        pick = path[ok2[-1]] if len(ok2) else path[min(1, len(path) - 1)]
        calls.append(pick)
        return proj_sub(_at_rest(nodes[pick][None], state_dim))[0]

    actors, explorer = agent.numpy_actors()
    collector.set_actors((actors[:top_i] + [planner] + actors[top_i + 1:], explorer))
    positions, hook = [], collector.on_step
    collector.on_step = lambda c: positions.append(c._trace[c._steps, :2].copy())
    connected = np.isfinite(dist[:, K - 1]).sum()
    home = int(np.linalg.norm(nodes[:-1], axis=1).argmin())
    comp = np.isfinite(dist[home, :-1])
    print(f"edge cost < {edge_cost:g}: {int(ok.sum())} edges, {int((ok & wrong).sum())} across a wall; "
          f"{connected} of {K - 1} nodes connect to the goal; from the start {int(comp.sum())} nodes, the furthest "
          f"{node_along[:-1][comp].max():.0f} m along", flush=True)
    for t in range(args.trials):
        calls.clear()
        positions.clear()
        ep = collector.evaluate(1)
        reached = _path_along(centres, along, np.asarray(positions)) if positions else np.zeros(1)
        print(f"  trial {t}: success {float(ep['success'][0]):.0f}, furthest {reached.max():.1f} m, "
              f"closest {float(ep['closest_distance'][0]):.1f} m, {len(calls)} top attempts, "
              f"{int(ep['steps'][0])} actions", flush=True)
    collector.set_actors(None)
    collector.on_step = hook
