"""Issue 15 probe (session 26): noise for the levels below after a stuck top attempt, on a run's checkpoint.
Usage: .venv/bin/python docs/results/probes/stuck_probe.py RUN [--neval N]. Reads the run, writes nothing.
Greedy test episodes as logged (off), and with the levels below acting with their
training noise for one top attempt after a top attempt that missed and moved < 1 m (on); the same env RNG state."""
import argparse, numpy as np, torch
from hacx_torchrl.experiment import rebuild_run
p = argparse.ArgumentParser(); p.add_argument("run"); p.add_argument("--neval", type=int, default=20)
a = p.parse_args(); torch.set_num_threads(1)
t = rebuild_run(a.run); assert t.load_checkpoint()
col = t.collector; k = col.k; env_state = col.goal_env.state_dict(); col._rng = np.random.default_rng(0)
orig_act, orig_run = col._act, col._run_level
st = {"on": False, "stuck": False}
def act(i, state, goal, sub):
    if st["on"] and st["stuck"] and i < k - 1 and col._test:
        col._test = False
        try:
            return orig_act(i, state, goal, False)[0], False
        finally:
            col._test = True
    return orig_act(i, state, goal, sub)
def run_level(i, state, subgoal_test):
    if i == k - 2 and col._test:
        s0 = col.proj_end(state).copy(); out = orig_run(i, state, subgoal_test)
        st["stuck"] = (not col._status[i]) and float(np.linalg.norm(col.proj_end(out) - s0)) < 1.0
        return out
    return orig_run(i, state, subgoal_test)
col._act, col._run_level = act, run_level
for mode in ("off", "on"):
    st["on"] = mode == "on"; col.goal_env.load_state_dict(env_state)
    res = []
    for _ in range(a.neval):
        st["stuck"] = False; e = col.evaluate(1)
        res.append((bool(e["success"][0]), float(e["closest_distance"][0]), int(e["steps"][0])))
    ok = [r[0] for r in res]
    print(f"stuck-noise {mode}: success {np.mean(ok):.2f} ({sum(ok)}/{len(ok)}); closest mean {np.mean([r[1] for r in res]):.1f} m; "
          f"actions median {np.median([r[2] for r in res]):.0f}", flush=True)
