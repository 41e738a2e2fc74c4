"""Issue 15 probe (session 26): the greedy top level's missed attempts in a run's test episodes.
Per greedy test episode of RUN's checkpoint: its top attempts, and for each missed one: start xy, proposed
subgoal xy, end xy, how far the state moved and in how many actions. Reads the run, writes nothing.
Usage: .venv/bin/python docs/results/probes/attempts_probe.py RUN [--neval N]"""
import argparse, numpy as np, torch
from hacx_torchrl.experiment import rebuild_run
p = argparse.ArgumentParser(); p.add_argument("run"); p.add_argument("--neval", type=int, default=10)
a = p.parse_args()
torch.set_num_threads(1)
t = rebuild_run(a.run); assert t.load_checkpoint()
col = t.collector; k = col.k
orig = col._run_level
rec = []
def run_level(i, state, st=None, subgoal_test=None):
    st = subgoal_test if st is None else st
    if i == k - 2 and col._test:
        s0, n0 = col.proj_end(state).copy(), col._steps
        sg = col._subgoals[i][:2].copy()
        out = orig(i, state, st)
        rec.append((s0, sg, col.proj_end(out).copy(), bool(col._status[i]), col._steps - n0))
        return out
    return orig(i, state, st)
col._run_level = run_level
for j in range(a.neval):
    rec.clear(); e = col.evaluate(1)
    moved = [float(np.linalg.norm(r[2] - r[0])) for r in rec]
    miss = [not r[3] for r in rec]
    stuck = sum(1 for m, d in zip(miss, moved) if m and d < 1.0)
    print(f"ep {j}: {'OK' if bool(e['success'][0]) else 'no'} closest {float(e['closest_distance'][0]):.1f} attempts {len(rec)} "
          f"missed {sum(miss)} missed-and-moved<1m {stuck}")
    for r, d in zip(rec, moved):
        if not r[3]:
            print(f"    miss: from {r[0].round(1).tolist()} to sub {r[1].round(1).tolist()} ended {r[2].round(1).tolist()} moved {d:.1f} in {r[4]}")
