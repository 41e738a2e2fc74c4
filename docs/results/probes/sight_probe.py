"""Issue 15 probe (session 25): what the top actor does when it imitates route subgoals kept in sight.

Relabels a route-imitation run's route rows with a fresh route from each row's state to its goal's
cell (the run's own graph of visited cells), the subgoal LOOK m of route ahead, kept in straight sight
over visited cells (--sight on) or not (--sight off: the rows' own rule); trains pi_g's top actor
STEPS updates on W * BC(relabelled rows) - Q (critic fixed, batch 256); then NEVAL greedy test
episodes. Reads the run, writes nothing.
Usage: .venv/bin/python docs/results/probes/sight_probe.py RUN_DIR --sight on [--look 10 --w 100 --steps 3000 --neval 8]
Sight (FrontierReturn's sight=, ahead) was removed in issue 41: run it from `git checkout deviations-2026-12`.
"""
import argparse

import numpy as np
import torch

from hacx_torchrl.experiment import rebuild_run
from hacx_torchrl.level import action_box

p = argparse.ArgumentParser()
p.add_argument("run")
p.add_argument("--sight", choices=("on", "off"), required=True)
p.add_argument("--look", type=float, default=10.0)
p.add_argument("--w", type=float, default=100.0)
p.add_argument("--steps", type=int, default=3000)
p.add_argument("--neval", type=int, default=8)
args = p.parse_args()
torch.set_num_threads(1)
torch.manual_seed(0)
t = rebuild_run(args.run)
assert t.load_checkpoint(), f"{args.run}: no checkpoint"
L, rb, routes = t.learners[-1], t.buffers[-1], t.route_buffer
col, rng = t.collector, np.random.default_rng(0)
fr, k = col.frontier, col.k
r = routes.storage.get(torch.arange(len(routes)))
S, G, Y0 = r["observation"].numpy(), r["goal"].numpy(), r["action"].numpy()
Y, keep = Y0.copy(), np.zeros(len(S), bool)
for j in range(len(S)):
    gcell, xy = fr.visited_cell(G[j][:2]), col.proj_end(S[j])
    if gcell is None or fr.plan(xy, rng, target=gcell, final=G[j].copy()) <= 0:
        continue
    lo, hi = action_box(S[j], col.low[k - 1], col.high[k - 1], col.box[k - 1])
    Y[j], keep[j] = np.clip(fr.ahead(xy, args.look, sight=args.sight == "on"), lo, hi), True
hop = np.linalg.norm(Y[keep, :2] - S[keep, :2], axis=1)
print(f"sight {args.sight}, look {args.look:g} m: relabelled {keep.sum()} of {len(S)} rows; hop median "
      f"{np.median(hop):.1f} m, p10 {np.percentile(hop, 10):.1f} m", flush=True)
St, Gt, Yt = (torch.tensor(x[keep], dtype=torch.float32) for x in (S, G, Y))
A, C = L._actor, L._critic
for _ in range(args.steps):
    j = torch.randint(0, len(St), (256,))
    bc = ((A(St[j], Gt[j]) - Yt[j]) ** 2).sum(-1).mean()
    b = rb.storage.get(torch.randint(0, len(rb), (256,)))
    q = -C(b["observation"], b["goal"], A(b["observation"], b["goal"])).mean()
    L._step(L.actor_opt, L._actor_params, args.w * bc + q)
res = [col.evaluate(1) for _ in range(args.neval)]
ok = [bool(e["success"][0]) for e in res]
print(f"sight {args.sight}: greedy success {np.mean(ok):.2f} ({sum(ok)} of {len(ok)}); closest m / actions: "
      + ", ".join(f"{float(e['closest_distance'][0]):.1f}/{int(e['steps'][0])}" for e in res))
