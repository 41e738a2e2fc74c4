"""Issue 15 probe (session 26): test_shrink on a run's checkpoint. Usage: .venv/bin/python docs/results/probes/test_shrink_probe.py RUN [--neval N].
Greedy test episodes of RUN's checkpoint with test_shrink off and on,
the same env RNG state for both; per episode: success, closest, actions, top attempts, misses."""
import argparse, numpy as np, torch
from hacx_torchrl.experiment import rebuild_run
p = argparse.ArgumentParser(); p.add_argument("run"); p.add_argument("--neval", type=int, default=10)
p.add_argument("--modes", nargs="+", default=["off", "on"]); a = p.parse_args()
torch.set_num_threads(1)
t = rebuild_run(a.run); assert t.load_checkpoint()
col = t.collector; k = col.k
env_state = col.goal_env.state_dict()
orig_act = col._act
stats = {}
def act(i, state, goal, st):
    out = orig_act(i, state, goal, st)
    if i == k - 1 and col._test:
        stats["attempts"] += 1; stats["misses_max"] = max(stats["misses_max"], col._misses)
    return out
col._act = act
for mode in a.modes:
    col.test_shrink = mode == "on"; col.goal_env.load_state_dict(env_state)
    res = []
    for _ in range(a.neval):
        stats.update(attempts=0, misses_max=0)
        e = col.evaluate(1)
        res.append((bool(e["success"][0]), float(e["closest_distance"][0]), int(e["steps"][0]), stats["attempts"], stats["misses_max"],
                    col._trace[col._steps].round(1).tolist()))
    ok = [r[0] for r in res]
    print(f"test_shrink {mode}: success {np.mean(ok):.2f} ({sum(ok)}/{len(ok)})", flush=True)
    for r in res:
        print(f"   {'OK ' if r[0] else 'no '} closest {r[1]:5.1f} actions {r[2]:5d} top attempts {r[3]:4d} max misses {r[4]:3d} end {r[5]}")
