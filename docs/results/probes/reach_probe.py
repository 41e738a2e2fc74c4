"""Issue 15 probe (session 18): does the level below the top know which top-level subgoals it reaches?

From corridor states every --step m of a slow-point spiral run, every 1 m point of the top level's box:
AUC of the level below's critic Q(s, pi(s, c), c) for "free and <= --reach m of path" against the rest,
and the top critic's best candidate for the end goal.
Usage: .venv/bin/python docs/results/probes/reach_probe.py RUN_DIR
"""
import sys, argparse
import numpy as np, torch
from hacx_envs import layouts
from hacx_torchrl.experiment import open_run
from hacx_torchrl.analysis._common import level_goal_space, _policy, _at_rest, _f32, _in_box, _path_along

p = argparse.ArgumentParser()
p.add_argument("run"); p.add_argument("--step", type=float, default=20.0); p.add_argument("--reach", type=float, default=20.0)
args = p.parse_args()
torch.set_num_threads(1)
tr = open_run(p, args.run); agent = tr.agent
layout = tr.env.base_env.task.layout
top_i = agent.num_levels - 1; top = agent.levels[top_i]; low2 = agent.levels[top_i - 1]
_, proj_top = level_goal_space(agent, top_i); _, proj2 = level_goal_space(agent, top_i - 1)
proj_sub = agent.task_spec.project_subgoal
centres, along = layouts.corridor_cells(layout, cell=0.5)
# candidate grid: every 1 m point in the maze's bounding box (free or wall)
lo_xy, hi_xy = centres.min(0) - 3, centres.max(0) + 3
gx, gy = np.meshgrid(np.arange(lo_xy[0], hi_xy[0], 1.0), np.arange(lo_xy[1], hi_xy[1], 1.0))
grid = np.stack([gx.ravel(), gy.ravel()], 1)
free = layout.is_free(grid)
g_along = _path_along(centres, along, grid)
cand = proj_sub(_at_rest(grid, top.obs_dim))
goal_xy = centres[along.argmax()][None]
g_top = proj_top(_at_rest(goal_xy, top.obs_dim))[0]
lowb, highb = top.action_low.numpy().astype(np.float64), top.action_high.numpy().astype(np.float64)
pi2 = _policy(agent, top_i - 1)
aucs, rows = [], []
with torch.no_grad():
    for d in np.arange(0.0, along.max() - 1, args.step):
        k = int(np.abs(along - d).argmin()); s = _at_rest(centres[k][None], top.obs_dim)[0]
        ok = _in_box(cand, s, lowb, highb, top.action_range)
        c = cand[ok]; n = len(c)
        S = _f32(s).expand(n, -1)
        qt = top.critic.module(S, _f32(g_top).expand(n, -1), _f32(c)).numpy()[:, 0]
        g2 = _f32(proj2(_at_rest(grid[ok], low2.obs_dim)))
        a2 = pi2(S, g2)
        q2 = low2.critic.module(S, g2, a2).numpy()[:, 0]
        reach = free[ok] & (np.abs(g_along[ok] - along[k]) <= args.reach)
        prog = g_along[ok] - along[k]
        # AUC of q2 for reachable vs not
        pos, neg = q2[reach], q2[~reach]
        auc = float((pos[:, None] > neg[None]).mean() + 0.5 * (pos[:, None] == neg[None]).mean()) if len(pos) and len(neg) else float("nan")
        aucs.append(auc)
        bt = qt.argmax()
        res = {"along": round(float(along[k]), 1), "n": n, "reach": int(reach.sum()), "auc_q2": round(auc, 3),
               "q2_reach_med": round(float(np.median(pos)), 2) if len(pos) else None,
               "q2_wall_med": round(float(np.median(q2[~free[ok]])), 2), "q2_far_free_med": round(float(np.median(q2[free[ok] & ~reach])), 2) if (free[ok] & ~reach).any() else None,
               "top_best": (round(float(prog[bt]), 1), bool(free[ok][bt]), round(float(qt[bt]), 2))}
        for thr in (-5.0, -8.0, -9.0):
            m = q2 > thr
            if m.any():
                j = np.flatnonzero(m)[qt[m].argmax()]
                res[f"filt{thr:g}"] = (round(float(prog[j]), 1), bool(free[ok][j]), int(m.sum()))
        rows.append(res); print(res, flush=True)
print("median AUC", np.nanmedian(aucs))
