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
# Runs in this process or os.fork'ed copies of it keep one learner process: os.fork skips
# multiprocessing's after-fork hooks, so a copy's learner would ask the pytest process's torch
# resource sharer (left by an earlier run) for its tensors (KeyError). Exec'ed runs take the default.
IN_PROCESS = ["--learn-processes", "1"]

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
    main("reacher", [*ARGS, *IN_PROCESS, "--episodes", "4", "--out", str(run)])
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


# ----- faults a user can cause (docs/run_folders.md): each ends in the exact log, or one line and exit != 0 -----
# A run without a checkpoint until its end, three levels: level 1's loss columns appear at its 4th training row.
SHORT = [*ARGS, *IN_PROCESS, "--episodes", "6"]  # checkpoints at episodes 2, 4, 6
NO_CKPT = ["--walker", "point", "--method", "hac", "--levels", "3", "--horizon", "5", "--pretrain", "0",
           "--test-episodes", "1", "--batch-size", "16", "--updates", "2", "--episodes", "6", "--eval-every", "2",
           "--checkpoint-every", "50", "--no-progress", *IN_PROCESS]


def _forked(argv, err, kill=None, hook=None, wait=True) -> int:
    """``main("reacher", argv)`` in a forked copy of this process (nothing to import again); its exit status.

    ``kill=(owner, name, n)``: the copy SIGKILLs itself at the n-th call of ``owner.name`` (as KILL_AT does);
    ``hook(n)`` instead runs at each call. The copy's stderr goes to the file ``err``. ``wait=False``: its pid.
    """
    pid = os.fork()
    if pid:
        return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) if wait else pid
    code = 1
    try:  # the copy: never returns into pytest
        sys.stderr = open(err, "w", buffering=1)
        os.dup2(sys.stderr.fileno(), 2)
        if kill is not None:
            owner, name, n = kill
            original, count = getattr(owner, name), [0]

            def hooked(*args, **kwargs):
                count[0] += 1
                if hook is not None:
                    hook(count[0])
                elif count[0] == n:
                    os.kill(os.getpid(), signal.SIGKILL)
                return original(*args, **kwargs)

            setattr(owner, name, hooked)
        from hacx_torchrl.experiment import main

        main("reacher", argv)
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    except BaseException:  # noqa: BLE001 - reported in err, as a traceback
        import traceback

        traceback.print_exc()
    finally:
        sys.stderr.flush()
        os._exit(code)


def _last_line(err) -> str:
    text = open(err).read()
    assert "Traceback" not in text, text
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else ""


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """Uninterrupted runs of SHORT and of NO_CKPT, by name."""
    from hacx_torchrl.experiment import main

    root = tmp_path_factory.mktemp("refs")
    main("reacher", [*SHORT, "--out", str(root / "args")])
    main("reacher", [*NO_CKPT, "--out", str(root / "no_ckpt")])
    return {"args": root / "args", "no_ckpt": root / "no_ckpt"}


def _same_run(out, ref):
    pd.testing.assert_frame_equal(_comparable(out / "log.csv"), _comparable(ref / "log.csv"), check_exact=True)
    assert sorted(os.listdir(out)) == sorted(os.listdir(ref))  # no temporary file or folder left


def test_killed_before_its_first_checkpoint_it_resumes_from_the_start(references, tmp_path):
    out, err = tmp_path / "run", tmp_path / "err"
    kills = [(os, "replace", n) for n in range(1, 6)]  # config.json, then the log's header as its columns widen
    kills += [(pd.DataFrame, "to_csv", n) for n in (2, 4, 7, 11)]  # before a row is written or rewritten
    kills += [(np, "save", n) for n in (1, 3)]  # inside the (first and only) checkpoint, at the end
    for i, kill in enumerate(kills):
        resume = ["--resume"] if i else []  # what a user types after a kill
        assert _forked([*NO_CKPT, "--out", str(out), *resume], err, kill) == -signal.SIGKILL, open(err).read()
        if i == 0:  # killed as its config.json was written: a fresh start takes the folder as its own
            assert sorted(os.listdir(out)) == ["config.json.tmp", "run.lock"]
            assert _forked([*NO_CKPT, "--out", str(out)], err, (os, "replace", 1)) == -signal.SIGKILL
        if i == 3:  # a log, no checkpoint: a fresh start is refused, in one line that says to pass --resume
            assert _forked([*NO_CKPT, "--out", str(out)], err) == 2
            assert "pass --resume" in _last_line(err)
    assert _forked([*NO_CKPT, "--out", str(out), "--resume"], err) == 0, open(err).read()
    assert "from the start (no checkpoint yet)" in open(err).read()
    _same_run(out, references["no_ckpt"])


def test_a_run_folder_has_one_writer_at_a_time(references, tmp_path):
    import fcntl

    from hacx_torchrl.experiment import rebuild_run

    out, err = tmp_path / "run", tmp_path / "err"
    ready_r, ready_w = os.pipe()
    go_r, go_w = os.pipe()

    def pause(n):  # the 8th row (after the checkpoint at episode 4): tell the test, wait for it
        if n == 8:
            os.write(ready_w, b"x")
            os.read(go_r, 1)

    from hacx_torchrl.csv_logger import CSVLogger

    pid = _forked([*SHORT, "--out", str(out)], err, (CSVLogger, "log", 0), pause, wait=False)
    try:
        os.read(ready_r, 1)  # the run is training, and holds the folder
        assert _forked([*SHORT, "--out", str(out), "--resume"], tmp_path / "err2") == 2  # a second writer
        line = _last_line(tmp_path / "err2")
        assert f"--out: {out} is in use by another run (pid {pid})" in line, line
        assert _forked([*SHORT, "--out", str(out)], tmp_path / "err2") == 2  # a second fresh start
        assert "pass --resume" in _last_line(tmp_path / "err2")
        trainer = rebuild_run(str(out))  # inspecting needs no lock
        assert trainer.load_checkpoint() and trainer.episode == 4
    except BaseException:
        os.kill(pid, signal.SIGKILL)  # or the paused run waits forever
        os.waitpid(pid, 0)
        raise
    os.write(go_w, b"x")
    assert os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 0, open(err).read()
    _same_run(out, references["args"])
    # a lock left by a dead process is free: flock is released when its holder dies
    fd = os.open(out / "run.lock", os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    os.close(fd)


def test_a_lock_is_not_held_by_the_processes_a_run_forks(tmp_path):
    import argparse
    import fcntl

    from hacx_torchrl import experiment

    experiment._lock(argparse.ArgumentParser(), str(tmp_path))
    r, w = os.pipe()
    up_r, up_w = os.pipe()
    child = os.fork()  # as the collector or learner process is: alive after the run died, until it notices
    if child == 0:
        os.write(up_w, b"x")
        os.read(r, 1)
        os._exit(0)
    os.read(up_r, 1)  # the child runs
    experiment._release_locks()  # the run is gone
    fd = os.open(tmp_path / "run.lock", os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free at once
    finally:
        os.close(fd)
        os.write(w, b"x")
        os.waitpid(child, 0)


@pytest.mark.parametrize("name", ["log.csv.tmp", "config.json.tmp", "checkpoint", "checkpoint.tmp",
                                  "maps/phase_9.npz", "checkpoint/buffer_0/action.npy"])
def test_a_link_in_a_run_folder_is_refused_and_nothing_is_written_through(references, folder_digest, tmp_path, name):
    import shutil

    run, outside = tmp_path / "run", tmp_path / "outside"
    shutil.copytree(references["args"], run)
    outside.mkdir()
    (outside / "keep").write_text("keep")
    link = run / name
    if link.exists():
        shutil.rmtree(link) if link.is_dir() else link.unlink()
    link.symlink_to(outside if name in ("checkpoint", "checkpoint.tmp") else outside / "keep")
    before, outside_before = folder_digest(run), folder_digest(outside)
    assert _forked([*SHORT, "--episodes", "12", "--out", str(run), "--resume"], tmp_path / "err") == 2
    line = _last_line(tmp_path / "err")
    assert f"--out: {link} is a symbolic link" in line, line
    assert folder_digest(run) == before and folder_digest(outside) == outside_before


def test_writes_replace_a_planted_link_and_never_follow_it(references, tmp_path):
    import shutil

    from hacx_torchrl.csv_logger import atomic_write
    from hacx_torchrl.experiment import rebuild_run

    target = tmp_path / "target"
    target.write_text("keep")
    (tmp_path / "f.tmp").symlink_to(target)  # a link that appeared after the run's start was checked
    atomic_write(str(tmp_path / "f"), lambda f: f.write("new"))
    assert target.read_text() == "keep" and (tmp_path / "f").read_text() == "new" and not (tmp_path / "f").is_symlink()
    run = tmp_path / "run"
    shutil.copytree(references["args"], run)
    (tmp_path / "outside").mkdir()
    (run / "checkpoint.tmp").symlink_to(tmp_path / "outside")
    trainer = rebuild_run(str(run))
    assert trainer.load_checkpoint()
    trainer.save_checkpoint()
    assert os.listdir(tmp_path / "outside") == [] and not (run / "checkpoint.tmp").exists()
    assert trainer.load_checkpoint()


def test_a_full_disk_ends_in_one_line_naming_the_intact_checkpoint_and_the_run_resumes(references, tmp_path):
    import errno

    out, err = tmp_path / "run", tmp_path / "err"

    def full(n):  # the second checkpoint (episode 4): no buffer file fits (its state.pt did)
        if (out / "checkpoint").exists():
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    assert _forked([*SHORT, "--out", str(out)], err, (np, "save", 0), full) == 1
    line = _last_line(err)
    assert line == (f"{out}: No space left on device at episode 4; {out}/checkpoint (episode 2) is intact: "
                    "--resume continues from it once there is space"), line
    assert not (out / "checkpoint.tmp").exists()  # the partial copy is gone (it held the space)
    (out / "checkpoint.tmp").mkdir()  # stale temporaries, as a kill leaves them, are cleared before a write
    (out / "checkpoint.tmp" / "state.pt").write_bytes(b"partial")
    (out / "log.csv.tmp").write_text("partial")
    assert _forked([*SHORT, "--out", str(out), "--resume"], err) == 0, open(err).read()
    _same_run(out, references["args"])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_inside_a_checkpoint_ends_in_one_line_and_the_run_resumes(references, tmp_path, sig):
    out, err = tmp_path / "run", tmp_path / "err"

    after = []

    def interrupt(n):  # inside the second checkpoint (episode 4), at its third buffer file
        after.append((out / "checkpoint").exists())
        if sum(after) == 3:
            os.kill(os.getpid(), sig)

    assert _forked([*SHORT, "--out", str(out)], err, (np, "save", 0), interrupt) == 128 + sig
    line = _last_line(err)
    assert line.startswith(f"{out}: interrupted by {signal.Signals(sig).name} at episode 4; "
                           f"{out}/checkpoint (episode 2) is intact: --resume continues from it"), line
    assert _forked([*SHORT, "--out", str(out), "--resume"], err) == 0, open(err).read()
    _same_run(out, references["args"])


def test_a_sigint_stops_a_run_whose_host_process_swallows_sigint(references, tmp_path):
    # A host that replaced SIGINT's handler (Ray's driver does; pytest after the sweep's tests did) passed it on
    # to the forked run, which then ignored Ctrl-C and finished (exit 0): the run installs Python's own handler.
    previous = signal.signal(signal.SIGINT, lambda *a: None)
    try:
        test_a_signal_inside_a_checkpoint_ends_in_one_line_and_the_run_resumes(references, tmp_path, signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert signal.getsignal(signal.SIGINT) is previous
