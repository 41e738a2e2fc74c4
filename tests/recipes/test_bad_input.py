"""Every bad input exits 2 with one line naming the field and the allowed values, before anything is written."""

from __future__ import annotations

import json
import os
import runpy
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TINY = ["--walker", "point", "--levels", "2", "--horizon", "5", "--eval-every", "2", "--test-episodes", "1",
        "--batch-size", "32", "--updates", "2", "--no-progress"]


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and ": error: " in lines[0], err  # one line, no usage block
    return lines[0]


def _exits_2(fn, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        fn()
    assert exc.value.code == 2
    return _error_line(capsys)


# (argv, a substring of the error line): every numeric flag with NaN / inf / out-of-range values
TRAINING_CASES = [
    *[([flag, "nan"], f"argument {flag}: invalid int value") for flag in (
        "--levels", "--horizon", "--episodes", "--steps", "--eval-every", "--test-episodes", "--batch-size",
        "--updates", "--pretrain", "--rnd-phase", "--rnd-update-steps", "--checkpoint-every", "--seed")],
    *[([f"--rnd-epsilon={v}"], "--rnd-epsilon must be a number > 0 (finite)") for v in ("nan", "inf", "-inf", "0", "-1")],
    (["--explore-critic", "tanh"], "argument --explore-critic: invalid choice: 'tanh' (choose from 'sigmoid', 'linear')"),
    (["--explore-reward", "later"], "argument --explore-reward: invalid choice: 'later' (choose from 'current', 'stored')"),
    (["--penalty-goals", "any"], "argument --penalty-goals: invalid choice: 'any' (choose from 'goal', 'also-subgoal')"),
    (["--collect", "parallel"], "argument --collect: invalid choice: 'parallel' (choose from 'serial', 'ahead')"),
    # "--flag=-inf": argparse reads a separate "-inf" as an option
    *[([f"--tau={v}"], "--tau must be in [0, 1] (a finite number)") for v in ("nan", "inf", "-inf", "1.5")],
    *[([f"--random-action-prob={v}"], "--random-action-prob must be in [0, 1]") for v in ("nan", "inf", "-0.1")],
    *[([f"--noise={v}"], "--noise needs 1 or 2 (one per level) values >= 0") for v in ("nan", "inf", "-inf", "-0.1")],
    (["--noise", "0.1", "nan"], "--noise needs 1 or 2"),
    (["--noise", "0.1", "0.1", "0.1"], "--noise needs 1 or 2"),
    *[(["--levels", "3", "--subgoal-range", "1", v], "--subgoal-range needs 2 values (levels 1 to 2) > 0 (finite)")
      for v in ("nan", "inf", "0", "-1")],
    (["--levels", "3", "--subgoal-range", "1"], "--subgoal-range needs 2 values (levels 1 to 2)"),
    (["--method", "rnd", "--levels", "1", "--subgoal-range", "1"], "--subgoal-range applies to hierarchies only"),
    (["--method", "rnd", "--levels", "1", "--top-horizon", "5"], "--top-horizon applies to hierarchies only"),
    (["--top-horizon", "0"], "--top-horizon must be >= 1"),
    *[([f"--explore-return={v}"], "--explore-return must be >= 0 (a finite number)") for v in ("nan", "inf", "-1")],
    (["--method", "hac", "--explore-return", "20"], "--explore-return applies to --method hacx"),
    (["--method", "hac", "--novelty", "count"], "--novelty applies to methods with pi_e (hacx, rnd)"),
    (["--novelty", "counts"], "--novelty: invalid choice"),
    (["--explore-return", "20", "--collect", "ahead"], "--explore-return needs --collect serial"),
    (["--goal-return", "on"], "--goal-return on needs --explore-return > 0"),
    (["--return-shrink", "on"], "--return-shrink applies with --explore-return > 0 only"),
    (["--return-patience", "900"], "--return-patience applies with --explore-return > 0 only"),
    (["--explore-return", "10", "--return-patience", "0"], "--return-patience must be >= 1"),
    (["--goal-return", "yes"], "--goal-return: invalid choice: 'yes' (choose from 'off', 'on')"),
    (["--explore-return", "10", "--route-imitation", "1"], "--route-imitation > 0 needs --goal-return on"),
    *[([f"--route-imitation={v}"], "--route-imitation must be >= 0 (a finite number)") for v in ("nan", "inf", "-1")],
    (["--explore-return", "10", "--goal-return", "on", "--route-rows", "reached"],
     "--route-rows reached needs --route-imitation > 0"),
    (["--route-rows", "some"], "--route-rows: invalid choice: 'some' (choose from 'all', 'reached')"),
    *[([f"--preact-l2={v}"], "--preact-l2 must be >= 0 (a finite number)") for v in ("nan", "inf", "-0.1")],
    *[([f"--target-margin={v}"], "--target-margin must be in [0, 0.5] (a finite number)") for v in ("nan", "-0.1", "0.6")],
    (["--levels", "0"], "--levels must be >= 1, got 0"),
    (["--horizon", "0"], "--horizon (H) must be >= 1"),
    (["--episodes", "-1"], "--episodes must be >= 0"),
    (["--steps", "-1"], "--steps must be >= 0"),
    (["--eval-every", "0"], "--eval-every must be >= 1"),
    (["--test-episodes", "0"], "--test-episodes must be >= 1"),
    (["--batch-size", "0"], "--batch-size must be >= 1"),
    (["--updates", "0"], "--updates must be >= 1"),
    (["--pretrain", "-1"], "--pretrain must be >= 0"),
    (["--rnd-phase", "0"], "--rnd-phase must be >= 1"),
    (["--rnd-update-steps", "0"], "--rnd-update-steps must be >= 1"),
    (["--checkpoint-every", "-1"], "--checkpoint-every must be >= 0"),
    (["--seed", "-1"], "--seed must be in [0, 4294967295], got -1"),
    (["--seed", str(2**32)], "--seed must be in [0, 4294967295]"),
    (["--seed", "0", "0"], "--seed: duplicate seeds"),
    (["--method", "rnd"], "--levels must be 1 for --method rnd"),
    (["--method", "bogus"], "argument --method: invalid choice"),
    (["--subgoal-velocity", "maybe"], "argument --subgoal-velocity: invalid choice"),
    (["--rooms", "random"], "unrecognized arguments: --rooms"),  # four_rooms only
]


@pytest.mark.parametrize("argv, message", TRAINING_CASES, ids=[" ".join(a) for a, _ in TRAINING_CASES])
def test_bad_flags(tmp_path, capsys, argv, message):
    from hacx_torchrl.experiment import main

    line = _exits_2(lambda: main("reacher", [*TINY, *argv, "--out", str(tmp_path / "run")]), capsys)
    assert message in line, line
    assert not (tmp_path / "run").exists()


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    from hacx_torchrl.experiment import main

    run = tmp_path_factory.mktemp("bad") / "run"
    # one learner process: in-process runs leave no second process behind for a test that forks after this one
    main("reacher", [*TINY, "--method", "hac", "--episodes", "2", "--checkpoint-every", "1", "--learn-processes", "1",
                     "--out", str(run)])
    return run


def _corrupt(run, what):
    if what == "config_json":
        (run / "config.json").write_text("{ not json")
    elif what == "config_field":
        cfg = json.loads((run / "config.json").read_text())
        (run / "config.json").write_text(json.dumps({**cfg, "tau": float("nan")}))
    elif what == "config_unknown":
        cfg = json.loads((run / "config.json").read_text())
        (run / "config.json").write_text(json.dumps({**cfg, "warp_drive": 1}))
    elif what == "checkpoints":
        for name in ("checkpoint", "checkpoint.prev"):
            f = run / name / "state.pt"
            f.write_bytes(f.read_bytes()[:-10])
    elif what == "old_checkpoint":
        import shutil

        shutil.rmtree(run / "checkpoint.prev")
        (run / "checkpoint" / "manifest.json").unlink()
    elif what == "short_log":
        (run / "log.csv").write_text("\n".join((run / "log.csv").read_text().splitlines()[:2]) + "\n")


RESUME_CASES = [
    ("config_json", "config.json: is not valid JSON"),
    ("config_field", "--tau must be in [0, 1] (a finite number), got nan"),
    ("config_unknown", "has fields this version does not know: ['warp_drive']"),
    ("checkpoints", "no usable checkpoint"),
    ("old_checkpoint", "earlier hacx_torchrl"),
    ("short_log", "log.csv has 1 rows"),
]


@pytest.mark.parametrize("what, message", RESUME_CASES, ids=[c for c, _ in RESUME_CASES])
def test_corrupt_run_folders_on_resume(folder_digest, finished_run, tmp_path, capsys, what, message):
    import shutil

    from hacx_torchrl.experiment import main

    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    _corrupt(run, what)
    before = folder_digest(run)
    argv = [*TINY, "--method", "hac", "--episodes", "4", "--checkpoint-every", "1", "--out", str(run), "--resume"]
    line = _exits_2(lambda: main("reacher", argv), capsys)
    assert message in line, line
    assert folder_digest(run) == before


def test_wrong_kind_of_out(tmp_path, capsys):
    from hacx_torchrl.experiment import main

    (tmp_path / "afile").write_text("x")
    line = _exits_2(lambda: main("reacher", [*TINY, "--out", str(tmp_path / "afile")]), capsys)
    assert "--out: " in line and "is a file, not a folder" in line
    line = _exits_2(lambda: main("reacher", [*TINY, "--out", str(tmp_path / "afile" / "run")]), capsys)
    assert "--out: " in line and "is not a writable folder" in line
    assert (tmp_path / "afile").read_text() == "x"


def _script(monkeypatch, *argv):
    monkeypatch.setattr(sys, "argv", list(argv))
    runpy.run_path(os.path.join(ROOT, "recipes", argv[0]), run_name="__main__")


INSPECT_CASES = [
    (["diagnose.py", "{empty}"], "config.json: is missing: not a run folder"),
    (["diagnose.py", "{tmp}/nowhere"], "is not a folder"),
    (["diagnose.py", "{run}", "--samples", "0"], "--samples, --trials and --goals must be >= 1"),
    (["diagnose.py", "{run}", "--goals", "0"], "--samples, --trials and --goals must be >= 1"),
    (["diagnose.py", "{run}", "--path-distances", "nan"], "--path-distances must be finite numbers >= 0"),
    (["diagnose.py", "{run}", "--distances", "nan"], "--distances must be finite numbers > 0"),
    (["diagnose.py", "{run}", "--far", "inf"], "--far must be a finite number > 0"),
    (["diagnose.py", "{run}", "--subgoal-q", "0"], "--subgoal-q must be finite numbers > 0"),
    (["diagnose.py", "{run}", "--subgoal-q", "1", "2"], "--subgoal-q: one R, or one per level above 0 (1), got 2"),
    (["diagnose.py", "{run}", "--corridor-distances", "0"], "--corridor-distances must be finite numbers > 0"),
    (["diagnose.py", "{run}", "--waypoints", "-1"], "--waypoints must be finite numbers >= 0"),
    (["diagnose.py", "{run}", "--waypoints", "1", "--waypoint-level", "0"], "--waypoint-level must be in [1, 1]"),
    (["diagnose.py", "{run}", "--experience", "-1"], "--experience must be finite numbers >= 0"),
    (["diagnose.py", "{run}", "--experience", "1", "--graph-cell", "0"], "--graph-cell must be a finite number > 0"),
    (["diagnose.py", "{run}", "--experience", "1", "--graph-buffer", "5"], "--graph-buffer in [0, 1]"),
    (["diagnose.py", "{run}", "--heading-radii", "-1"], "--heading-radii must be finite numbers >= 0"),
    (["diagnose.py", "{run}", "--direction-radii", "0"], "--direction-radii must be finite numbers > 0"),
    (["diagnose.py", "{run}", "--rnd-maps"], "has no maps/phase_<k>.npz (not an RND run"),
    (["diagnose.py", "{run}", "--attempts", "-1"], "--attempts must be >= 0"),
    (["diagnose.py", "{run}", "--attempts", "1"], "--attempts: the run has no RND curriculum"),
    (["diagnose.py", "{run}", "--explore"], "--explore: needs a HACx point-walker hierarchy"),
    (["video.py", "{run}", "--out", "{tmp}/x.gif", "--size", "-5"], "--size must be in [16, 4096]"),
    (["video.py", "{run}", "--out", "{tmp}/x.gif", "--stride", "0"], "--stride must be >= 1"),
    (["video.py", "{run}", "--out", "/missing/dir/x.gif"], "--out: the folder of /missing/dir/x.gif does not exist"),
    (["video.py", "{empty}", "--out", "{tmp}/x.gif"], "config.json: is missing"),
    (["plot.py", "{run}", "--out", "/missing/dir/x.png"], "--out: the folder of /missing/dir/x.png does not exist"),
    (["plot.py", "{tmp}/nowhere", "--out", "{tmp}/x.png"], "runs: no run folder"),
    (["plot.py", "{run}", "--out", "{tmp}/x.png", "--rnd-phases", "0"], "--rnd-phases: a count >= 1, or phase indices >= 0"),
    (["plot.py", "{run}", "--out", "{tmp}/x.png", "--rnd-phases", "1", "-2"], "--rnd-phases: a count >= 1"),
]


@pytest.mark.parametrize("argv, message", INSPECT_CASES, ids=[" ".join(a[:1] + a[2:]) for a, _ in INSPECT_CASES])
def test_bad_inspection_input(folder_digest, finished_run, tmp_path, monkeypatch, capsys, argv, message):
    (tmp_path / "empty").mkdir()
    names = {"run": str(finished_run), "tmp": str(tmp_path), "empty": str(tmp_path / "empty")}
    before = folder_digest(finished_run)
    line = _exits_2(lambda: _script(monkeypatch, *[a.format(**names) for a in argv]), capsys)
    assert message in line, line
    assert folder_digest(finished_run) == before and not list(tmp_path.glob("x.*"))


def test_component_configs_validate_on_construction():
    from hacx_torchrl import HierarchyConfig, TrainerConfig

    for kwargs, field in [({"levels": 0}, "levels"), ({"noise": float("nan")}, "noise"), ({"noise": [0.1, float("inf"), 0.1]}, "noise"),
                          ({"tau": float("nan")}, "tau"), ({"gamma": 1.0}, "gamma"), ({"levels": True}, "levels"),
                          ({"q_bound": float("nan")}, "q_bound")]:
        with pytest.raises(ValueError, match=field):
            HierarchyConfig(**kwargs)
    for kwargs, field in [({"episodes": -1}, "episodes"), ({"lr": float("nan")}, "lr"), ({"lr": float("inf")}, "lr"),
                          ({"batch_size": 0}, "batch_size"), ({"seed": -1}, "seed"), ({"max_steps": 1.5}, "max_steps")]:
        with pytest.raises(ValueError, match=field):
            TrainerConfig(**kwargs)
