"""Each benchmark script runs at a tiny size and writes its CSVs (a smoke test: no timing is checked)."""

from __future__ import annotations

import os
import subprocess
import sys

import pandas as pd
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _run(script, *args):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", script), *args], capture_output=True,
                         text=True, timeout=900, env=env, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def _rows(path) -> int:
    assert path.exists(), f"{path} was not written"
    return len(pd.read_csv(path))


def test_env_step(tmp_path):
    _run("env_step.py", "--domain", "point", "--tasks", "reacher", "--processes", "1", "--actions", "20",
         "--repeats", "1", "--warmup", "1", "--out", str(tmp_path / "env_step.csv"))
    assert _rows(tmp_path / "env_step.csv") == 2  # env.step and bare mj_step


@pytest.mark.learning  # an ant training episode and 4 levels of updates: minutes on a loaded 2-core machine
def test_update_throughput(tmp_path):
    _run("update_throughput.py", "--smoke", "--results", str(tmp_path))
    assert _rows(tmp_path / "update_throughput.csv") >= 5  # 4 levels + pi_e (+ the plain-torch reference)
    assert _rows(tmp_path / "episode_split.csv") == 1


@pytest.mark.learning  # spawns its measuring processes: about a minute on 2 cores
def test_collector_throughput(tmp_path):
    out = tmp_path / "collector_throughput.csv"
    _run("collector_throughput.py", "--smoke", "--cases", "a1", "d1", "e-own", "--no-updates", "--out", str(out))
    assert _rows(out) >= 3
    assert _rows(tmp_path / "collector_throughput_profile.csv") == 2  # d1 and e-own profiled


@pytest.mark.learning  # ten worker processes, each an ant four-rooms run filled past the batch size: ~2-3 min
def test_train_throughput_workers_run_both_code_trees(tmp_path):
    # this checkout as its own "baseline": the workers' protocol and the CSVs, not a speed
    out = _run("train_throughput.py", "--baseline", ROOT, "--methods", "hac3", "--rounds", "1", "--episodes", "1",
               "--results", str(tmp_path))
    assert ("{'new': True, 'new2': True, 'proc': True, 'ahead_proc': True}" in out.stdout)  # the same training
    df = pd.read_csv(tmp_path / "train_throughput.csv")
    assert list(df.columns) == ["case", "round", "baseline_eph", "new_eph", "speedup"] and len(df) == 9
    for label, n in (("(collect ahead)", 2), ("(learn_processes=2)", 2),  # one run and two runs
                     ("(collect ahead, learn_threads=2)", 1), ("(collect ahead, learn_processes=2)", 1)):  # one run
        assert df["case"].str.endswith(label).sum() == n, label
    assert _rows(tmp_path / "train_throughput_profile.csv") == 7  # baseline and six new versions


def test_sync_wait_share_is_the_idle_share_of_worker_time():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    try:
        from sync_wait import wait_share
    finally:
        sys.path.pop(0)
    import numpy as np

    # k = 1: batches (1, 3) and (2, 2): busy 8 of 2 x (3 + 2) = 10 worker-seconds
    assert wait_share(np.array([1.0, 3.0, 2.0, 2.0]), k=1) == pytest.approx(0.2)
    # k = 2: one batch, each worker 4 s: no wait; a fifth episode is not a full batch and is dropped
    assert wait_share(np.array([1.0, 3.0, 2.0, 2.0, 9.0]), k=2) == pytest.approx(0.0)


def test_sync_wait_bad_episodes_exit_2_with_one_line():
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "sync_wait.py"), "--episodes", "1"],
                         capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and "--episodes" in out.stderr, out.stderr


@pytest.mark.learning  # 4-level HACx networks, 5 heads x 2 optimizers: ~20-40 s
def test_flat_adam(tmp_path):
    # fails on its own if FlatAdam's parameters leave torch.optim.Adam's after the same steps
    _run("flat_adam.py", "--smoke", "--results", str(tmp_path))
    df = pd.read_csv(tmp_path / "flat_adam.csv")
    assert len(df) == 5 and {"step_ratio_median", "update_ratio_median"} <= set(df.columns)  # 4 levels + pi_e
