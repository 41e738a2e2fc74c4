"""Issue 15 probe (session 18): offline updates of a run's top critic on its own buffer.

--p: share of rows relabelled with the achieved goal of a random buffer row (HER's "random" strategy);
--search n: the TD target is the critic's best of the actor and n Halton points; --filter q: only
candidates the level below rates > q. Prints, from corridor states, where the top critic's best
candidate goes along the corridor (goal 60 m along, and the end goal). Reads the run, writes nothing.
Usage: .venv/bin/python docs/results/probes/relabel_probe.py RUN_DIR --p 0.5 --updates 3000 [--search 32 --filter -8]
--search needs hacx_torchrl.policy_search, removed in issue 41: `git checkout deviations-2026-12`.
"""
import argparse, copy
import numpy as np, torch
from hacx_envs import layouts
from hacx_torchrl.experiment import open_run
from hacx_torchrl.analysis._common import level_goal_space, _policy, _at_rest, _f32, _in_box, _path_along

p = argparse.ArgumentParser()
p.add_argument("run"); p.add_argument("--p", type=float, default=0.5); p.add_argument("--updates", type=int, default=4000)
p.add_argument("--search", type=int, default=0); p.add_argument("--filter", type=float, default=None); p.add_argument("--step", type=float, default=30.0); p.add_argument("--seed", type=int, default=0)
args = p.parse_args()
torch.set_num_threads(1); torch.manual_seed(args.seed)
tr = open_run(p, args.run); agent = tr.agent
layout = tr.env.base_env.task.layout
k = agent.num_levels - 1; top = agent.levels[k]; low2 = agent.levels[k - 1]; L = tr.learners[k]; rb = tr.buffers[k]
H = float(tr.collector.horizon[k]); thr = torch.as_tensor(tr.collector.threshold[k], dtype=torch.float32)
rows = rb.storage[:len(rb)]
n = len(rows)
ach = rows.get(("next", "achieved_goal"))

def batch(bs):
    i = torch.randint(0, n, (bs,))
    b = {key: rows.get(key)[i].clone() for key in L.keys}
    m = torch.rand(bs) < args.p
    if m.any():
        g = ach[torch.randint(0, n, (int(m.sum()),))]
        b["goal"][m] = g; b["next", "goal"][m] = g
        pen = b["next", "reward"][m, 0] <= -H + 1e-6
        hit = (ach[i][m] - g).abs().le(thr).all(-1)
        r = torch.where(pen, b["next", "reward"][m, 0], torch.where(hit, 0.0, -1.0))
        nb = torch.where(pen, torch.ones_like(hit), hit)
        b["next", "reward"][m] = r[:, None]; b["next", "no_bootstrap"][m] = nb[:, None]
    return b

_, proj_top = level_goal_space(agent, k); _, proj2 = level_goal_space(agent, k - 1)
proj_sub = agent.task_spec.project_subgoal
centres, along = layouts.corridor_cells(layout, cell=0.5)
lo_xy, hi_xy = centres.min(0) - 3, centres.max(0) + 3
gx, gy = np.meshgrid(np.arange(lo_xy[0], hi_xy[0], 1.0), np.arange(lo_xy[1], hi_xy[1], 1.0))
grid = np.stack([gx.ravel(), gy.ravel()], 1); free = layout.is_free(grid); g_along = _path_along(centres, along, grid)
cand = proj_sub(_at_rest(grid, top.obs_dim))
lowb, highb = top.action_low.numpy().astype(np.float64), top.action_high.numpy().astype(np.float64)
pi2 = _policy(agent, k - 1)

@torch.no_grad()
def probe(tag):
    out = []
    for goal_ahead in (60.0, None):
        res = []
        for d in np.arange(0.0, along.max() - 1, args.step):
            i0 = int(np.abs(along - d).argmin()); s = _at_rest(centres[i0][None], top.obs_dim)[0]
            gxy = centres[along.argmax()] if goal_ahead is None else centres[int(np.abs(along - min(d + goal_ahead, along.max())).argmin())]
            g = proj_top(_at_rest(gxy[None], top.obs_dim))[0]
            ok = _in_box(cand, s, lowb, highb, top.action_range); c = cand[ok]; m = len(c)
            S = _f32(s).expand(m, -1)
            qt = top.critic.module(S, _f32(g).expand(m, -1), _f32(c)).numpy()[:, 0]
            g2 = _f32(proj2(_at_rest(grid[ok], low2.obs_dim))); q2 = low2.critic.module(S, g2, pi2(S, g2)).numpy()[:, 0]
            prog = g_along[ok] - along[i0]; fr = free[ok]
            bt = qt.argmax(); f = q2 > -8.0; j = np.flatnonzero(f)[qt[f].argmax()]
            a = top.actor.module(_f32(s)[None], _f32(g)[None]).numpy()[0]
            ap = _path_along(centres, along, a[None, :2])[0] - along[i0]
            # Spearman-ish: corr of qt with path progress over free reachable (|prog|<=25) cells
            near = fr & (np.abs(prog) <= 25)
            cor = float(np.corrcoef(qt[near], prog[near])[0, 1]) if near.sum() > 3 and qt[near].std() > 0 else float("nan")
            res.append((float(prog[bt]), bool(fr[bt]), float(prog[j]), bool(fr[j]), float(ap), bool(layout.is_free(a[None, :2])[0]), float(qt.max()), float(np.median(qt)), cor))
        r = np.array(res, dtype=float)
        print(f"{tag} goal={'end' if goal_ahead is None else '+60m'}: argmax prog med {np.median(r[:,0]):.1f} fwd {np.mean(r[:,0]>0):.2f} free {r[:,1].mean():.2f} | "
              f"filtered prog med {np.median(r[:,2]):.1f} fwd {np.mean(r[:,2]>0):.2f} free {r[:,3].mean():.2f} | actor prog med {np.median(r[:,4]):.1f} fwd {np.mean(r[:,4]>0):.2f} free {r[:,5].mean():.2f} "
              f"| Q max {np.median(r[:,6]):.2f} med {np.median(r[:,7]):.2f} corr(Q,progress) {np.nanmedian(r[:,8]):.2f}", flush=True)

if args.search:
    from hacx_torchrl.policy_search import search_points
    L.loss.policy_search = args.search; L.loss.search_points = torch.as_tensor(search_points(args.search, 2), dtype=torch.float32)
if args.filter is not None:
    import hacx_torchrl.trainer as T
    from hacx_torchrl.policy_search import best_of
    a2net, c2net = low2.actor.module, low2.critic.module
    @torch.no_grad()
    def filtered_search(actor, critic, inputs, points):
        lo, hi = actor.box(inputs[0])
        grid = lo + points.to(lo).unsqueeze(1) * (hi - lo)
        cands = torch.cat([actor(*inputs).unsqueeze(0), grid], 0)  # [k, rows, 2]
        kk, rows = cands.shape[:2]
        obs = inputs[0].repeat(kk, 1); g2 = cands.reshape(kk * rows, -1)  # level 2's goal = the top's subgoal (2-d x, y here)
        q2 = c2net(obs, g2, a2net(obs, g2)).reshape(kk, rows)
        q = critic(*[x.repeat(kk, 1) for x in inputs], g2).reshape(kk, rows)
        q = torch.where(q2 > args.filter, q, q - 1e3)  # unreachable: ranked last
        qb, j = q.max(0)
        return torch.where(qb < -500, qb + 1e3, qb), cands[j, torch.arange(rows)]
    T.search_action = filtered_search
probe("before")
for u in range(1, args.updates + 1):
    L.update_tensors(batch(tr.config.batch_size))
    if u % 1000 == 0:
        probe(f"p={args.p} u={u}")
