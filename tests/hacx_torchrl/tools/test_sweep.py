"""Sweeps on a local Ray with 2 CPUs: a grid of tiny point runs, a failing trial, a rerun, Ctrl-C."""

from __future__ import annotations

import glob
import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from hacx_torchrl.tools.sweep import DONE, Trial, latest, main, parse, start_ray, state

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
# a few episodes of a 2-level point reacher: seconds per trial
TINY = ["--levels", "2", "--horizon", "5", "--eval-every", "2", "--test-episodes", "1", "--batch-size", "32",
        "--updates", "2"]


def grid(out, *methods, seeds=("0",), episodes=2, extra=()):
    return ["--tasks", "point/reacher", "--methods", *methods, "--seeds", *seeds, "--out", str(out), "--no-progress",
            "--episodes", str(episodes), *TINY, *extra]


def train_episodes(run_dir) -> list[int]:
    df = pd.read_csv(os.path.join(run_dir, "log.csv"))
    return df[df["kind"] == "train"]["episode"].tolist()


def snapshot(root) -> dict:
    """Every file of the trials (run folders and logs) with its modification time and bytes."""
    files = [p for p in glob.glob(f"{root}/*/*/**", recursive=True) if os.path.isfile(p) and "/figures/" not in p]
    return {p: (os.stat(p).st_mtime_ns, open(p, "rb").read()) for p in files}


@pytest.fixture(scope="module")
def ray_session():
    """One local Ray for the module (its start takes seconds); the sweep uses it and leaves it running."""
    import ray

    start_ray(num_cpus=2)
    yield
    ray.shutdown()


def _parse_error(argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        parse(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


BASE = ["--tasks", "point/reacher", "--methods", "hac", "--seeds", "0"]


@pytest.mark.parametrize("argv, message", [
    (["--tasks", "point/nope", "--methods", "hac", "--seeds", "0"], "--tasks: unknown task 'point/nope'; allowed: ant/"),
    (["--tasks", "point/reacher", "--methods", "hac", "bogus", "--seeds", "0"],
     "--methods: unknown method 'bogus'; allowed: chac, hac, hacx, rnd"),
    (["--tasks", "point/reacher", "--methods", "hac", "--seeds", "0", "-1"], "--seeds: seeds are integers >= 0, got -1"),
    (["--tasks", "point/reacher", "--methods", "hac", "--seeds", "x"], "argument --seeds: invalid int value: 'x'"),
    (["--tasks", "point/reacher", "--methods", "hac"], "--seeds: required (or --spec)"),
    ([*BASE, "--num-cpus", "0"], "--num-cpus: >= 1"),
    ([*BASE, "--num-cpus", "2", "--address", "auto"], "--num-cpus: >= 1 and only without --address"),
    ([*BASE, "--cpus-per-trial", "0"], "--cpus-per-trial: > 0"),
    ([*BASE, "--tasks", "point/reacher", "point/four_rooms", "--group", "g"], "--group: a folder name, for one task only"),
    ([*BASE, "--grids", "a"], "--grids: only with --spec"),
    ([*BASE, "--episodes", "5", "--seed", "3"], "--seed: set per trial by the sweep"),
    ([*BASE, "--resume"], "--resume: set per trial by the sweep"),
    ([*BASE, "--no-progress", "stray", "--episodes", "5"], "recipe flags: unexpected argument 'stray'"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, argv, message):
    err = _parse_error([*argv, "--out", str(tmp_path / "sweep")], capsys)
    assert message in err, err
    assert not (tmp_path / "sweep").exists()


def test_unwritable_out_and_bad_spec_exit_2(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    base = BASE
    assert "--out: " in _parse_error([*base, "--out", str(tmp_path / "file" / "sweep")], capsys)
    assert "--out: " in _parse_error([*base, "--out", str(tmp_path / "file")], capsys)
    spec = tmp_path / "spec.toml"
    spec.write_text('[a]\ntasks = ["point/reacher"]\nmethods = ["hac"]\nseeds = [0]\nbudget = 3\n')
    assert "a.budget: unknown key" in _parse_error(["--spec", str(spec), "--out", str(tmp_path / "o")], capsys)
    assert "--grids: no grid 'b'" in _parse_error(["--spec", str(spec), "--grids", "b", "--out", str(tmp_path / "o")], capsys)
    assert "--spec: cannot read" in _parse_error(["--spec", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")],
                                                 capsys)
    spec.write_text('[a]\ntasks = ["point/reacher"]\nmethods = ["hac"]\nseeds = [-2]\n')
    assert "a.seeds: seeds are integers >= 0, got -2" in _parse_error(["--spec", str(spec), "--out", str(tmp_path / "o")],
                                                                      capsys)
    assert not (tmp_path / "o").exists()
    # the script itself: exit code 2, one line, before Ray or any folder
    out = subprocess.run([sys.executable, os.path.join(ROOT, "recipes", "sweep.py"), *base[:-1], "-3", "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 2 and out.stderr.strip() == "recipes/sweep.py: error: --seeds: seeds are integers >= 0, got -3"
    assert not (tmp_path / "o").exists()


def test_spec_grids_cli_overrides_and_flags(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text(
        '[point]\ntasks = ["point/reacher", "point/four_rooms"]\nmethods = ["hac", "rnd"]\nseeds = [0, 1]\n'
        'flags = ["--episodes", "5"]\n'
        '[ant3]\ngroup = "ant_3_levels"\ntasks = ["ant/four_rooms"]\nmethods = ["hac"]\nseeds = [0]\n'
        'flags = ["--levels", "3"]\n'
    )
    out = str(tmp_path / "o")
    _, trials = parse(["--spec", str(spec), "--out", out, "--plot"])
    assert [t.name for t in trials] == [
        f"point_{task}/{m}/seed_{s}" for task in ("reacher", "four_rooms") for m in ("hac", "rnd") for s in (0, 1)
    ] + ["ant_3_levels/hac/seed_0"]
    assert trials[-1].flags == ("--levels", "3", "--plot") and trials[0].flags == ("--episodes", "5", "--plot")
    assert trials[-1].run_dir == os.path.join(out, "ant_3_levels", "hac", "seed_0") and trials[-1].walker == "ant"
    _, trials = parse(["--spec", str(spec), "--grids", "ant3", "--seeds", "4", "5", "--out", out])
    assert [t.name for t in trials] == ["ant_3_levels/hac/seed_4", "ant_3_levels/hac/seed_5"]
    spec.write_text(spec.read_text() + '[ant3b]\ngroup = "ant_3_levels"\ntasks = ["ant/four_rooms"]\nmethods = ["hac"]\n'
                                       'seeds = [0]\nflags = ["--levels", "2"]\n')
    assert "two grids write ant_3_levels/hac/seed_0" in _parse_error(["--spec", str(spec), "--out", out], capsys)


def test_state_reads_the_run_folder(tmp_path):
    t = Trial("point", "reacher", "hac", 0, "point_reacher", str(tmp_path / "run"), ("--episodes", "5"))
    assert state(t) == "new"
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text("{}")
    assert state(t) == "resume"
    (tmp_path / "run" / DONE).write_text(json.dumps({"flags": ["--episodes", "5"]}))
    assert state(t) == "done"
    (tmp_path / "run" / DONE).write_text(json.dumps({"flags": ["--episodes", "3"]}))  # a larger budget: continue
    assert state(t) == "resume"


def test_a_trial_gets_the_learner_processes_of_its_cpus_and_done_does_not_compare_them(tmp_path):
    # Ray does not pin a trial to its CPUs: a 1-CPU trial must say 1, or the recipe would see the
    # machine's CPUs and start a second learner process on a core another trial holds
    argv = [*BASE, "--out", str(tmp_path / "o"), "--episodes", "5"]
    for cpus, count in ((None, "1"), ("1", "1"), ("1.5", "1"), ("2", "2")):
        _, (t,) = parse([*argv, *(["--cpus-per-trial", cpus] if cpus else [])])
        cmd = t.command("recipes", resume=False)
        assert cmd[-2:] == ["--learn-processes", count] and cmd.count("--learn-processes") == 1, (cpus, cmd)
        assert t.flags == ("--episodes", "5")  # the trial's identity, compared with DONE
    _, (given,) = parse([*argv, "--learn-processes", "2"])  # a grid's own choice is kept, once
    assert given.command("recipes", resume=False).count("--learn-processes") == 1 and given.launch == ()
    _, (one,) = parse([*argv, "--cpus-per-trial", "1"])
    os.makedirs(one.run_dir)
    with open(os.path.join(one.run_dir, "config.json"), "w") as f:
        f.write("{}")
    with open(os.path.join(one.run_dir, DONE), "w") as f:  # finished with 2 CPUs (t), as run_trial records it
        json.dump({"flags": list(t.flags), "command": t.command("recipes", resume=False)}, f)
    assert state(one) == "done"  # swept again with 1 CPU per trial: finished, not trained again


def test_latest_reads_the_tail_of_a_growing_log(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"episodes": 10}))
    (tmp_path / "log.csv").write_text(
        "episode,kind,success,closest_distance\n0,eval,0.0,5.0\n0,train,0.0,6.0\n1,train,0.0,4.0\n"
        "2,eval,0.5,2.25\n2,train,1.0,0.5\n3,tra"  # the last row is still being written
    )
    assert latest(str(tmp_path)) == {"episodes": 3, "budget": 10,
                                     "eval": {"episode": 2.0, "success": 0.5, "closest_distance": 2.25}}
    assert latest(str(tmp_path / "none")) == {"episodes": 0, "budget": None, "eval": None}


def _our_processes(path: str) -> list[int]:
    pids = []
    for f in glob.glob("/proc/[0-9]*/cmdline"):
        try:
            with open(f, "rb") as fh:
                if path.encode() in fh.read():
                    pids.append(int(f.split("/")[2]))
        except OSError:
            pass
    return pids


def _popen_with_ctrl_c(argv, **kw) -> subprocess.Popen:
    """Start ``argv`` as a terminal's foreground job: SIGINT at its default (a KeyboardInterrupt in Python).

    A process started in the background of a non-interactive shell (as CI may start the suite) has SIGINT
    ignored, and an ignored signal stays ignored across fork and exec: the sweep would never see Ctrl-C.
    A handled signal is reset to its default at exec, so handling it here for the fork is enough.
    """
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(argv, **kw)
    finally:
        signal.signal(signal.SIGINT, previous)


def test_ctrl_c_stops_every_trial_and_a_rerun_resumes_them(tmp_path, ray_session, capsys):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")])}

    def started(run) -> bool:
        try:
            return (run / "checkpoint" / "state.pt").exists() and len(train_episodes(run)) >= 4
        except Exception:  # the log is being written
            return False

    episodes = 30
    out = tmp_path / "sweep"
    argv = grid(out, "hac", "hacx", episodes=episodes, extra=["--checkpoint-every", "2"])
    proc = _popen_with_ctrl_c([sys.executable, os.path.join(ROOT, "recipes", "sweep.py"), *argv, "--num-cpus", "2"],
                              cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    runs = [out / "point_reacher" / m / "seed_0" for m in ("hac", "hacx")]
    # once seen started, a run stays started: one poll can catch a log mid-write or a checkpoint mid-rename
    seen, deadline = set(), time.monotonic() + 240
    while time.monotonic() < deadline and len(seen) < len(runs) and proc.poll() is None:
        seen.update(str(run) for run in runs if str(run) not in seen and started(run))
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    log, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, log
    assert "interrupted: stopping" in log and "interrupted" in log.splitlines()[-1], log
    assert _our_processes(str(out)) == [], "a recipe outlived the sweep"
    summary = pd.read_csv(out / "summary.csv")
    status = summary[summary["row"] == "trial"].set_index("method")["status"]
    assert set(status) <= {"interrupted", "done"} and "interrupted" in set(status), status
    for run in runs:  # DONE: the recipe exited 0 (a trial stopped in its final evaluation is not done)
        assert (run / DONE).exists() == (status[run.parent.name] == "done")
    # the same command again (here on the module's Ray) resumes each from its checkpoint: no gap, no duplicate
    assert main(argv) == 0, capsys.readouterr().err
    for run in runs:
        assert train_episodes(run) == list(range(episodes))
        evals = pd.read_csv(run / "log.csv").query("kind == 'eval'")["episode"].tolist()
        assert evals == list(range(0, episodes + 1, 2))
        attempts = [ln for ln in open(f"{run}.log") if ln.startswith("=== ")]
        assert len(attempts) in (1, 2) and ("--resume" in attempts[-1]) == (len(attempts) == 2)


def test_grid_makes_four_runs_and_the_summary_and_a_rerun_skips_them(tmp_path, ray_session, capsys):
    out = tmp_path / "sweep"
    argv = grid(out, "hac", "hacx", seeds=("0", "1"))
    assert main(argv) == 0, capsys.readouterr().err
    runs = {(m, s): out / "point_reacher" / m / f"seed_{s}" for m in ("hac", "hacx") for s in (0, 1)}
    for (m, s), run in runs.items():
        assert train_episodes(run) == [0, 1]
        assert json.loads((run / "config.json").read_text())["method"] == m
        assert json.loads((run / DONE).read_text())["flags"] == argv[argv.index("--episodes"):]
    summary = pd.read_csv(out / "summary.csv")
    trials = summary[summary["row"] == "trial"].set_index(["method", "seed"])
    assert sorted(trials.index) == sorted(runs) and set(trials["status"]) == {"done"}
    for (m, s), run in runs.items():  # the last evaluation of each log
        last = pd.read_csv(run / "log.csv").query("kind == 'eval'").iloc[-1]
        assert trials.loc[(m, s), "success"] == last["success"]
        assert trials.loc[(m, s), "closest_distance"] == pytest.approx(last["closest_distance"])
    for m in ("hac", "hacx"):  # mean and population std over the two seeds
        d = trials.loc[m, "closest_distance"].to_numpy()
        mean = summary.query(f"row == 'mean' and method == '{m}'").iloc[0]
        std = summary.query(f"row == 'std' and method == '{m}'").iloc[0]
        assert mean["seeds"] == 2 and mean["closest_distance"] == pytest.approx((d[0] + d[1]) / 2)
        assert std["closest_distance"] == pytest.approx(abs(d[0] - d[1]) / 2)
    assert (out / "figures" / "point_reacher.png").stat().st_size > 1000
    # the same command again: every trial skipped, its folder and log untouched
    before = snapshot(out)
    assert len(before) > 8
    assert main(argv) == 0
    assert snapshot(out) == before
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary.query("row == 'trial'")["status"]) == {"skipped"}
    assert "4 trials: 4 skipped" in capsys.readouterr().err
    # a larger budget is not the finished command: those trials resume
    _, trials = parse(grid(out, "hac", "hacx", seeds=("0", "1"), episodes=4))
    assert {state(t) for t in trials} == {"resume"}


def test_a_failing_trial_is_reported_and_the_others_finish(tmp_path, ray_session, capsys):
    out = tmp_path / "sweep"
    # --levels 2 is a bad flag for the flat baseline only
    assert main(grid(out, "rnd", "hac")) == 1
    err = capsys.readouterr().err
    assert ("FAILED point_reacher/rnd/seed_0: exit code 2: recipes/reacher.py: error: --levels must be 1 for --method "
            "rnd") in err, err
    assert "2 trials: 1 done, 1 failed" in err
    assert train_episodes(out / "point_reacher" / "hac" / "seed_0") == [0, 1]
    assert not (out / "point_reacher" / "rnd" / "seed_0").exists()  # the recipe wrote nothing; its output is in the log
    assert "--levels must be 1" in (out / "point_reacher" / "rnd" / "seed_0.log").read_text()
    summary = pd.read_csv(out / "summary.csv").query("row == 'trial'").set_index("method")
    assert summary.loc["rnd", "status"] == "failed" and "--levels must be 1" in summary.loc["rnd", "error"]
    assert summary.loc["hac", "status"] == "done" and pd.isna(summary.loc["hac", "error"])


def test_ray_leaves_torchrl_import_warning_free():
    # ray's bundled libraries must not break torchrl's import (its C++ extension check warns with a UserWarning)
    code = "import ray, torchrl, hacx_torchrl.tools.sweep; print(ray.__version__)"
    out = subprocess.run([sys.executable, "-W", "error::UserWarning", "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.returncode == 0 and out.stderr == "", out.stderr[-2000:]


def test_a_killed_trial_is_reported_by_its_signal_and_how_far_its_log_got(tmp_path):
    from hacx_torchrl.tools.sweep import Trial, failure

    run_dir = tmp_path / "g" / "hac" / "seed_0"
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps({"episodes": 10}))
    (run_dir / "log.csv").write_text("episode,kind,success,closest_distance\n0,eval,0.0,5.0\n0,train,0.0,4.0\n"
                                     "1,train,0.0,3.0\n2,train,0.0,2.0\n3,eval,0.5,1.0\n")
    trial = Trial("point", "reacher", "hac", 0, "g", str(run_dir))
    with open(trial.log_path, "w") as f:  # what a killed recipe's output may end with: not the cause
        f.write("=== header\nwarnings.warn('resource_tracker: There appear to be 1 leaked semaphore objects')\n")
    assert failure(-9, trial) == "killed by SIGKILL after 3 training episodes of 10, last evaluation at episode 3"
    assert failure(2, trial) == "exit code 2: warnings.warn('resource_tracker: There appear to be 1 leaked semaphore objects')"
