"""Run folders: killed at any point and resumed, the log is an uninterrupted run's; inspecting a run writes nothing."""

from __future__ import annotations

import glob
import os
import random
import runpy
import signal
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# a tiny HACx point run: RND phases (maps), pi_e's buffer, a checkpoint every 2 episodes
ARGS = ["--walker", "point", "--method", "hacx", "--levels", "2", "--horizon", "5", "--eval-every", "3",
        "--test-episodes", "1", "--batch-size", "32", "--updates", "2", "--rnd-phase", "2", "--episodes", "10",
        "--checkpoint-every", "2", "--no-progress"]

# Runs the reacher recipe; KILL_AT=<call>:<n> SIGKILLs the process at the n-th call of os.replace
# (the log's and config's atomic rewrites, the checkpoint's renames) or numpy.save (the
# checkpoint's buffer files): kill points inside a checkpoint write, at exact places.
_RUNNER = r"""
import os, signal, sys
import numpy
call, n = os.environ.get("KILL_AT", "none:0").split(":")
if call != "none":
    owner = {"replace": os, "save": numpy}[call]
    original, count = getattr(owner, call), [0]
    def hooked(*args, **kwargs):
        count[0] += 1
        if count[0] == int(n):
            os.kill(os.getpid(), signal.SIGKILL)
        return original(*args, **kwargs)
    setattr(owner, call, hooked)
from hacx_torchrl.experiment import main
main("reacher", sys.argv[1:])
"""


def _start(out, kill_at="none:0"):
    resume = ["--resume"] if os.path.exists(os.path.join(out, "config.json")) else []
    env = {**os.environ, "OMP_NUM_THREADS": "1", "KILL_AT": kill_at}
    return subprocess.Popen([sys.executable, "-c", _RUNNER, *ARGS, "--out", str(out), *resume], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _comparable(path) -> pd.DataFrame:
    df = pd.read_csv(path)
    return df.drop(columns=[c for c in df.columns if "time" in c])


@pytest.mark.learning
def test_killed_at_random_points_and_resumed_the_log_is_an_uninterrupted_runs(tmp_path):
    ref = tmp_path / "ref"
    p = _start(ref)
    assert p.wait(timeout=300) == 0, p.stderr.read()[-2000:]
    rng = random.Random(14)
    kills = [
        "replace:1",  # the config.json write: before anything else
        f"save:{rng.randint(1, 11)}",  # inside the first checkpoint write (a log, no checkpoint yet)
        f"replace:{rng.randint(2, 6)}",  # a rename between checkpoints or inside one
        f"save:{rng.randint(12, 60)}",  # a later checkpoint's buffer files
        f"time:{rng.uniform(4.0, 8.0):.2f}",  # whatever the process is doing then
        f"time:{rng.uniform(4.0, 8.0):.2f}",
    ]
    out = tmp_path / "run"
    killed = 0
    for kill in [*kills, None]:
        if kill is not None and kill.startswith("time:"):
            p = _start(out)
            try:
                p.wait(timeout=float(kill[5:]))
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGKILL)
        else:
            p = _start(out, kill or "none:0")
        rc = p.wait(timeout=300)
        killed += rc == -signal.SIGKILL
        if kill is None or rc == 0:
            assert rc == 0, p.stderr.read()[-2000:]
            if kill is None:
                break
    assert killed >= 4, "the kills did not interrupt the run"
    pd.testing.assert_frame_equal(_comparable(out / "log.csv"), _comparable(ref / "log.csv"), check_exact=True)
    maps = sorted(os.path.basename(f) for f in glob.glob(str(out / "maps" / "*.npz")))
    assert maps == sorted(os.path.basename(f) for f in glob.glob(str(ref / "maps" / "*.npz"))) and maps
    for name in maps:
        with np.load(out / "maps" / name) as a, np.load(ref / "maps" / name) as b:
            for key in a.files:
                np.testing.assert_array_equal(a[key], b[key])
    assert sorted(os.listdir(out)) == sorted(os.listdir(ref))  # no temporary folders left


def _gl_works() -> bool:
    try:
        from dm_control import mujoco

        mujoco.Physics.from_xml_string("<mujoco/>").render(8, 8)
        return True
    except Exception:  # noqa: BLE001 - any GL failure means: cannot render here
        return False


def _recipe(monkeypatch, capsys, *argv):
    """Run a recipe script in this process (as ``python recipes/<argv[0]> ...``); its stdout."""
    monkeypatch.setattr(sys, "argv", [argv[0], *argv[1:]])
    runpy.run_path(os.path.join(ROOT, "recipes", argv[0]), run_name="__main__")
    return capsys.readouterr().out


def test_inspecting_a_run_writes_nothing_into_it(folder_digest, tmp_path, monkeypatch, capsys):
    from hacx_torchrl.experiment import main, rebuild_run

    run = tmp_path / "run"
    main("reacher", [*ARGS, "--episodes", "4", "--out", str(run)])
    with open(run / "log.csv", "a") as f:  # a row logged after the last checkpoint, as in a run still training
        f.write("4,train,123\n")
    before = folder_digest(run)
    diag = _recipe(monkeypatch, capsys, "diagnose.py", str(run), "--samples", "64", "--trials", "1", "--distances", "1")
    assert "episode 4" in diag
    _recipe(monkeypatch, capsys, "plot.py", str(run), "--out", str(tmp_path / "fig.png"))
    assert (tmp_path / "fig.png").exists() and (tmp_path / "fig_rnd_0.png").exists()
    if _gl_works():
        _recipe(monkeypatch, capsys, "video.py", str(run), "--out", str(tmp_path / "ep.gif"), "--size", "32")
        assert (tmp_path / "ep.gif").stat().st_size > 0
    trainer = rebuild_run(str(run))
    assert trainer.load_checkpoint() and trainer.episode == 4
    assert folder_digest(run) == before
