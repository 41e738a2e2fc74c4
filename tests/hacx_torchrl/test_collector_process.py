"""CollectorProcess: the same episodes as the collector itself, the learner's actors, errors, and the Trainer's lag."""

from __future__ import annotations

import pytest
import torch

import hacx_envs
from hacx_torchrl import GoalEnv, Hierarchy, HierarchicalCollector, Trainer, TrainerConfig, preset
from hacx_torchrl import trainer as trainer_module
from hacx_torchrl.collector_process import CollectorProcess


def _collector(seed=0, method="hac"):
    torch.manual_seed(seed)
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": seed}))
    agent = Hierarchy(preset(method, levels=2, horizon=5), env.hierarchy_spec)
    col = HierarchicalCollector(env, agent, frames_per_batch=1)
    col.set_seed(seed)
    return col, agent


def _assert_same(a, b):
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        torch.testing.assert_close(a.get(key), b.get(key), rtol=0, atol=0, msg=str(key))


def test_the_process_runs_the_collectors_own_episodes():
    col, agent = _collector()
    with CollectorProcess(col) as proc:  # a copy of the collector as it is now (env, RNGs)
        proc.request(agent)
        first = proc.result()
        proc.request(agent)
        second = proc.result()
    _assert_same(first, col.rollout())  # the collector itself, from the same state, draws the same episodes
    _assert_same(second, col.rollout())
    assert first["level_0"].numel() > 0 and first["episodes"].numel() == 1


def test_the_process_acts_with_the_actors_it_is_sent():
    col, agent = _collector()
    twin, _ = _collector()
    with CollectorProcess(col) as proc:
        with torch.no_grad():
            for p in agent.levels[0].actor.parameters():
                p.add_(0.5)  # the learner's update, after the process started
        proc.request(agent)
        batch = proc.result()
    original, _ = _collector()  # the actors the process was forked with
    twin.agent.load_state_dict(agent.state_dict())
    _assert_same(batch, twin.rollout())  # the updated actors ...
    assert not torch.equal(original.rollout()["level_0", "action"], batch["level_0", "action"])  # ... not those


def test_a_failure_in_the_process_is_raised_with_its_traceback():
    col, agent = _collector()

    def boom():
        raise ValueError("boom in the episode")

    col.rollout = boom  # the copy in the process inherits it
    proc = CollectorProcess(col)
    try:
        proc.request(agent)
        with pytest.raises(RuntimeError, match="boom in the episode"):
            proc.result()
        with pytest.raises(RuntimeError, match="no episode was requested"):
            proc.result()
    finally:
        proc.close()


def test_close_stops_the_process_also_mid_episode():
    col, agent = _collector()
    proc = CollectorProcess(col)
    proc.request(agent)
    with pytest.raises(RuntimeError, match="result\\(\\) was not read"):
        proc.request(agent)
    proc.close()  # the episode in flight is discarded
    assert not proc._proc.is_alive()


def _trainer(run_dir, collect, episodes=5, max_steps=None):
    torch.manual_seed(0)
    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0}))
    agent = Hierarchy(preset("hacx", levels=2, horizon=5), env.hierarchy_spec)
    cfg = TrainerConfig(episodes=episodes, pretrain_episodes=0, updates=2, batch_size=16, min_buffer=1, eval_every=2,
                        test_episodes=1, checkpoint_every=0, progress=False, seed=0, collect=collect,
                        max_steps=max_steps)
    return Trainer(env, agent, cfg, run_dir=str(run_dir))


def test_collect_ahead_acts_with_the_actors_from_before_the_last_episodes_updates(tmp_path, monkeypatch):
    """Episode n + 1 is collected with the actors that episode n - 1's updates left (serial: episode n's)."""
    events = []

    def fingerprint(agent):
        return round(float(sum(p.detach().double().sum() for lvl in agent.levels for p in lvl.actor.parameters())), 9)

    class Recording:  # the real CollectorProcess's protocol, run in this process
        def __init__(self, collector):
            self.collector, self.pending = collector, None

        def request(self, agent):
            events.append(("request", fingerprint(agent)))
            self.pending = agent.numpy_actors()

        def result(self):
            self.collector.set_actors(self.pending)
            try:
                return self.collector.rollout()
            finally:
                self.collector.set_actors(None)

        def close(self):
            events.append(("close", None))

    monkeypatch.setattr(trainer_module, "CollectorProcess", Recording)
    t = _trainer(tmp_path / "rec", "ahead")
    learn = t.learn

    def recording_learn():
        out = learn()
        events.append(("learned", fingerprint(t.agent)))
        return out

    t.learn = recording_learn
    t.train()
    requests = [f for kind, f in events if kind == "request"]
    learned = [f for kind, f in events if kind == "learned"]
    assert len(requests) == 5 and len(learned) == 5 and events[-1] == ("close", None)
    assert len(set(learned)) == 5  # every episode's updates changed the actors
    # episode 0 and 1 act with the initial actors, episode n + 1 with those after episode n - 1's updates
    assert requests[1] == requests[0] and requests[2:] == learned[:3]
    kinds = [kind for kind, _ in events]
    assert kinds.index("request", 1) < kinds.index("learned")  # episode 1 was requested before episode 0's updates
    # a step budget that ends the run after episode 1: no episode is requested beyond it
    events.clear()
    steps = t.logger.read().query("kind == 'train'")["steps"].tolist()
    short = _trainer(tmp_path / "steps", "ahead", episodes=100, max_steps=steps[0] + 1)
    short.train()
    assert [kind for kind, _ in events].count("request") == 2 and short.episode == 2


def test_collect_ahead_trains_through_the_process(tmp_path):
    log = _trainer(tmp_path / "ahead", "ahead").train()
    train = log[log["kind"] == "train"]
    assert train["episode"].tolist() == list(range(5)) and (train["steps"] > 0).all()
    assert (log["kind"] == "eval").sum() == 4  # episodes 0, 2, 4 and the last
    assert train["loss_value/level_0"].notna().all()
    serial = _trainer(tmp_path / "serial", "serial").train()
    # the first two episodes act with the same (initial) actors in both modes: the same episodes
    s, a = serial[serial["kind"] == "train"], train
    assert s["closest_distance"].iloc[:1].tolist() == a["closest_distance"].iloc[:1].tolist()


def test_bad_collect_value():
    with pytest.raises(ValueError, match="TrainerConfig.collect must be 'serial' or 'ahead'"):
        TrainerConfig(collect="parallel")


def test_the_process_exits_when_its_learner_is_killed(tmp_path):
    # A learner killed by a signal (SIGKILL: no close(), no daemon clean-up) must not leave its
    # collector process behind, waiting for a request that never comes.
    import os
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "learner.py"
    script.write_text(
        "import sys, time, torch, hacx_envs\n"
        "from hacx_torchrl import GoalEnv, Hierarchy, HierarchicalCollector, preset\n"
        "from hacx_torchrl.collector_process import CollectorProcess\n"
        "env = GoalEnv(hacx_envs.load('point', 'reacher', task_kwargs={'random': 0}))\n"
        "agent = Hierarchy(preset('hac', levels=2, horizon=5), env.hierarchy_spec)\n"
        "proc = CollectorProcess(HierarchicalCollector(env, agent, frames_per_batch=1))\n"
        "print(proc._proc.pid, flush=True)\n"
        "time.sleep(600)\n"
    )
    learner = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                               env={**os.environ, "OMP_NUM_THREADS": "1"})
    child = int(learner.stdout.readline())

    def alive(pid):  # a zombie has exited: only its parent has not reaped it yet
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] != "Z"
        except FileNotFoundError:
            return False

    assert alive(child)
    learner.send_signal(signal.SIGKILL)
    learner.wait()
    deadline = time.monotonic() + 30
    while alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    if alive(child):
        os.kill(child, signal.SIGKILL)
        pytest.fail("the collector process outlived its killed learner")
