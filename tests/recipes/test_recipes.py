"""Recipe CLIs: a tiny run of each, bad input (exit code 2, nothing written), resume after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time

import pandas as pd
import pytest
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TINY = ["--walker", "point", "--levels", "2", "--horizon", "5", "--eval-every", "2", "--test-episodes", "1",
        "--batch-size", "32", "--updates", "2", "--no-progress"]


def run(script, *args, timeout=240):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, os.path.join(ROOT, "recipes", script), *args], capture_output=True,
                          text=True, timeout=timeout, env=env, cwd=ROOT)


@pytest.mark.parametrize("task", ["four_rooms", "open_field", "spiral_maze", "reacher"])
def test_each_recipe_runs_a_tiny_budget(tmp_path, task):
    method = {"four_rooms": "hac", "open_field": "hacx", "spiral_maze": "chac", "reacher": "rnd"}[task]
    args = [*TINY, "--method", method, "--episodes", "2", "--out", str(tmp_path / "run")]
    if method == "hacx":  # two RND phases of one episode: maps/phase_0 and phase_1
        args += ["--rnd-phase", "1"]
    if method == "rnd":
        args[args.index("--levels") + 1] = "1"
    out = run(f"{task}.py", *args, "--plot")
    assert out.returncode == 0, out.stderr[-2000:]
    df = pd.read_csv(tmp_path / "run" / "log.csv")
    assert df[df["kind"] == "train"]["episode"].tolist() == [0, 1]
    assert (tmp_path / "run" / "learning_curves.png").stat().st_size > 1000
    with open(tmp_path / "run" / "config.json") as f:
        assert json.load(f)["method"] == method
    if method == "rnd":  # the flat agent's single level runs the whole episode, not H = 5 actions
        steps = df[df["kind"] == "train"]["steps"]
        assert (steps > 5).all(), steps.tolist()
    if method == "hacx":  # phase 1's RND map against the states visited in phase 0
        maps = run("diagnose.py", str(tmp_path / "run"), "--rnd-maps", "--far", "5")
        assert maps.returncode == 0, maps.stderr[-2000:]
        lines = maps.stdout.splitlines()
        assert "new share beyond 5 m" in lines[1] and len(lines) == 3 and lines[2].split()[:2] == ["1", "1"], maps.stdout
        assert 0 < float(lines[2].split()[3]) <= 1  # new share
        att = run("diagnose.py", str(tmp_path / "run"), "--attempts", "1")
        assert att.returncode == 0, att.stderr[-2000:]
        assert "attempts; end new" in att.stdout.splitlines()[-1], att.stdout
    if method == "chac":  # its critic over subgoals around the state, and its curiosity on its rows
        sq = run("diagnose.py", str(tmp_path / "run"), "--subgoal-q", "2", "--samples", "64")
        assert sq.returncode == 0, sq.stderr[-2000:]
        lines = sq.stdout.splitlines()
        assert lines[2].startswith("level 1, R = 2 m: [0, 1) ") and lines[2].count("[") == 3, sq.stdout  # corner 2.83 m
        assert [ln.split()[:3] for ln in lines[3:]] == [["level", str(i), "curiosity:"] for i in (0, 1)], sq.stdout
    if method == "hac":  # the diagnostics of the saved run: one row per level, then the greedy reach
        diag = run("diagnose.py", str(tmp_path / "run"), "--samples", "64", "--trials", "1", "--distances", "1",
                   "--path-distances", "0", "1000", "--goals", "1")
        assert diag.returncode == 0, diag.stderr[-2000:]
        lines = diag.stdout.splitlines()
        assert lines[1].startswith("visited frontier: ") and "visited 0.5 m cells" in lines[1], diag.stdout
        assert [ln.split()[0] for ln in lines[3:5]] == ["0", "1"] and "d = 1 m: progress" in lines[-4], diag.stdout
        # the start's own cell was visited; nothing 1,000 m along the path exists
        assert lines[-2].startswith("  d = 0 m: success") and lines[-1] == "  d = 1000 m: no visited goal there"
        only = run("diagnose.py", str(tmp_path / "run"), "--frontier-only")
        assert only.returncode == 0 and only.stdout.splitlines()[1:] == [lines[1]], only.stdout
        corr = run("diagnose.py", str(tmp_path / "run"), "--corridor-distances", "3")
        assert corr.returncode == 0, corr.stderr[-2000:]
        rows = corr.stdout.splitlines()[2:]  # run line, header, then one row per level above 0
        assert [r.split()[:2] for r in rows] == [[str(i), "3"] for i in range(1, len(rows) + 1)] and rows, corr.stdout
        wp = run("diagnose.py", str(tmp_path / "run"), "--waypoints", "0", "2", "--trials", "1")
        assert wp.returncode == 0, wp.stderr[-2000:]
        rows = wp.stdout.splitlines()[3:]  # run line, two header lines, then one row per S
        assert [r.split()[0] for r in rows] == ["0", "2"] and 0 <= float(rows[1].split()[1]) <= 1, wp.stdout
        boot = run("diagnose.py", str(tmp_path / "run"), "--bootstrap", "--samples", "64")
        assert boot.returncode == 0, boot.stderr[-2000:]
        rows = [r.split() for r in boot.stdout.splitlines()[3:]]  # run line, two header lines, then level x type
        assert {r[0] for r in rows} == {"0", "1"} and ["0", "hindsight_action"] in [r[:2] for r in rows], boot.stdout
        assert all(-5.0 <= float(r[-1]) <= 0.0 for r in rows)  # targets clipped to [-H, 0] (H = 5 in TINY)
        search = run("diagnose.py", str(tmp_path / "run"), "--search", "4", "16", "--samples", "64")
        assert search.returncode == 0, search.stderr[-2000:]
        rows = [r.split() for r in search.stdout.splitlines()[3:]]  # run line, two header lines, level x N
        assert [r[:2] for r in rows] == [["1", "4"], ["1", "16"]] and all(0 <= float(r[2]) <= 1 for r in rows), search.stdout
        bad = run("diagnose.py", str(tmp_path / "run"), "--path-distances", "-1")
        assert bad.returncode == 2 and "--path-distances must be finite numbers >= 0" in bad.stderr


def test_diagnose_explore_reads_pi_e_along_the_spiral(tmp_path):
    out = run("spiral_maze.py", *TINY, "--method", "hacx", "--episodes", "2", "--rnd-phase", "1",
              "--explore-reward", "stored", "--out", str(tmp_path / "run"))
    assert out.returncode == 0, out.stderr[-2000:]
    ex = run("diagnose.py", str(tmp_path / "run"), "--explore")
    assert ex.returncode == 0, ex.stderr[-2000:]
    lines = ex.stdout.splitlines()
    split = next(i for i, ln in enumerate(lines) if ln.startswith("pi_e from states"))
    rows, states = lines[3:split], lines[split + 2:]
    assert rows and all(0 <= float(r.split()[2]) <= 1 and 0 <= float(r.split()[3]) <= 1 for r in rows), ex.stdout
    assert [float(s.split()[0]) for s in states][:3] == pytest.approx([0.0, 10.0, 20.0], abs=0.5), ex.stdout
    assert all(-5.0 <= float(s.split()[3]) <= 0.0 for s in states), ex.stdout  # Q in [-H, 0], H = 5
    again = run("diagnose.py", str(tmp_path / "run"), "--explore")  # reads only: the same output again
    assert again.stdout == ex.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--method", "bogus"], "--method: invalid choice"),
        (["--walker", "spider"], "--walker: invalid choice"),
        (["--levels", "0"], "--levels must be >= 1"),
        (["--horizon", "0"], "--horizon (H) must be >= 1"),
        (["--episodes", "-5"], "--episodes must be >= 0"),
        (["--steps", "-1"], "--steps must be >= 0"),
        (["--method", "rnd", "--levels", "3"], "--levels must be 1 for --method rnd"),
        (["--levels", "3", "--noise", "0.1", "0.2"], "--noise needs 1 or 3 (one per level) values >= 0"),
        (["--noise", "-0.1"], "--noise needs 1 or 4"),
        (["--random-action-prob", "1.5"], "--random-action-prob must be in [0, 1]"),
        (["--pretrain", "-1"], "--pretrain must be >= 0"),
        (["--device", "bogus"], "--device must be a torch device"),
        (["--learn-threads", "0"], "--learn-threads must be >= 1"),
        (["--learn-processes", "3"], "--learn-processes must be 1 or 2"),
        (["--learn-processes", "2", "--learn-threads", "2"], "--learn-processes must be 1 or 2 (2 only with"),
    ],
)
def test_bad_input_exit_code_2_and_nothing_written(tmp_path, args, message):
    out = run("reacher.py", *args, "--out", str(tmp_path / "run"))
    assert out.returncode == 2 and message in out.stderr
    assert not (tmp_path / "run").exists()


def test_noise_random_and_pretrain_flags_reach_the_run(tmp_path):
    from hacx_torchrl.experiment import _claim, build_parser, build_run, configs_from_args, rebuild_run

    parser = build_parser("reacher")
    argv = ["--walker", "point", "--levels", "2", "--noise", "0.1", "0.3", "--random-action-prob", "0.2", "--pretrain", "0",
            "--subgoal-velocity", "on", "--rnd-update-steps", "50", "--rnd-epsilon", "0.3", "--explore-critic", "linear",
            "--input-scale", "bounds", "--goal-input", "relative", "--explore-reward", "stored", "--subgoal-range", "0.5",
            "--penalty-goals", "also-subgoal", "--horizon", "4", "--top-horizon", "7", "--collect", "ahead",
            "--preact-l2", "0.001", "--target-margin", "0.01"]
    [config] = configs_from_args(parser, parser.parse_args(argv), "reacher")
    trainer = build_run(config, str(tmp_path / "run"))
    assert (trainer.rnd.update_steps, trainer.rnd.epsilon) == (50, 0.3)
    assert trainer.config.explore_reward == "stored"
    top = trainer.agent.levels[-1]
    assert top.explore_critic.module.output == "linear" and top.critic.module.output == "sigmoid"  # pi_e's only
    assert top.critic.module.in_scale is not None and trainer.agent.levels[0].actor.module.in_scale is not None
    assert top.critic.module.action_proj is not None and trainer.agent.levels[0].actor.module.goal_proj is not None
    assert [lvl.noise for lvl in trainer.agent.levels] == [0.1, 0.3]
    assert [lvl.horizon for lvl in trainer.agent.levels] == [4, 7] and top.q_bound == 7.0  # -H of the top level
    assert trainer.collector.horizon == [4, 7] and trainer.agent.config.penalty_goals == "also-subgoal"
    assert trainer.config.collect == "ahead"
    assert [lr.loss.preact_l2 for lr in trainer.learners] == [0.001, 0.001] and trainer.explorer.loss.preact_l2 == 0
    assert [lr.loss.target_bounds for lr in trainer.learners] == [(-0.99 * 4, 0.0), (-0.99 * 7, 0.0)]
    assert trainer.explorer.loss.target_bounds == (-7.0, 0.0)  # pi_e keeps HAC's clip
    assert trainer.agent.levels[0].action_range is None and top.action_range[2].tolist() == [0.5] * 4
    assert top.explore_actor.module.action_range[2].tolist() == [0.5] * 4  # pi_e proposes in the same box
    assert [lvl.random_action_prob for lvl in trainer.agent.levels] == [0.2, 0.2]
    assert trainer.config.pretrain_episodes == 0
    assert trainer.env.hierarchy_spec.subgoal.names == ("x", "y", "vx", "vy")
    assert not (tmp_path / "run").exists()  # composing a run writes nothing
    [defaults] = configs_from_args(parser, parser.parse_args(["--walker", "point"]), "reacher")
    assert defaults.pretrain == 25  # HAC's reacher
    from hacx_torchrl import defaults as D
    from hacx_torchrl.rnd import RNDCurriculum

    rnd = build_run(defaults, str(tmp_path / "default")).rnd  # one source: the flags' defaults are the class's
    assert (rnd.update_steps, rnd.epsilon) == (D.RND_UPDATE_STEPS, D.RND_EPSILON)
    assert build_run(defaults, str(tmp_path / "default")).agent.levels[-1].explore_critic.module.output == "sigmoid"
    assert build_run(defaults, str(tmp_path / "default")).config.explore_reward == D.EXPLORE_REWARD == "current"
    assert build_run(defaults, str(tmp_path / "default")).agent.levels[0].critic.module.in_scale is None  # HAC's raw
    assert build_run(defaults, str(tmp_path / "default")).agent.levels[0].actor.module.goal_proj is None  # absolute
    assert build_run(defaults, str(tmp_path / "default")).agent.levels[-1].action_range is None  # anywhere (HAC)
    assert build_run(defaults, str(tmp_path / "default")).agent.config.penalty_goals == "goal"  # HAC's
    assert build_run(defaults, str(tmp_path / "default")).config.collect == D.COLLECT == "serial"  # HAC's loop
    from hacx_torchrl.variants import Returns, RouteImitation, RouteImitationLoss

    def only(t, kind):  # the one extension of that kind the run attached
        [ext] = [e for e in t.extensions if isinstance(e, kind)]
        return ext

    plain = build_run(defaults, str(tmp_path / "default"))
    assert plain.extensions == [] and plain.collector.extensions == []  # the paper's pi_e: no return
    [ret] = configs_from_args(parser, parser.parse_args(["--walker", "point", "--explore-return", "10"]), "reacher")
    t = build_run(ret, str(tmp_path / "return"))
    returns = only(t, Returns)
    assert t.collector.extensions == t.extensions and only(t.collector, Returns) is returns
    frontier = returns.frontier
    assert (frontier.lookahead, frontier.cell, frontier.patience) == (10.0, D.RETURN_CELL, D.RETURN_PATIENCE)
    assert frontier.rest_dims == []  # the point's default subgoal: (x, y)
    assert returns.explore and not returns.goal  # pi_e's returns; the paper's pi_g, by default
    assert not frontier.shrink  # the committed return runs' rule
    [goal] = configs_from_args(parser, parser.parse_args(["--walker", "point", "--explore-return", "10", "--goal-return",
                                                          "on", "--return-shrink", "on", "--return-patience", "2500"]),
                               "reacher")
    t = build_run(goal, str(tmp_path / "goal"))
    returns = only(t, Returns)
    assert returns.goal and returns.frontier.shrink and returns.frontier.patience == 2500
    assert not any(isinstance(e, RouteImitation) for e in t.extensions)  # the paper's DDPG actor, by default
    assert not any(isinstance(lr.loss, RouteImitationLoss) for lr in t.learners)
    [imitate] = configs_from_args(parser, parser.parse_args(["--walker", "point", "--explore-return", "10", "--goal-return",
                                                             "on", "--route-imitation", "0.5"]), "reacher")
    t = build_run(imitate, str(tmp_path / "imitate"))
    assert [isinstance(lr.loss, RouteImitationLoss) for lr in t.learners] == [False] * (len(t.learners) - 1) + [True]
    assert t.learners[-1].loss.imitation == 0.5 and not isinstance(t.explorer.loss, RouteImitationLoss)
    assert only(t, RouteImitation).buffer is not None and only(t, Returns).goal and D.ROUTE_IMITATION == 0.0
    assert only(t, RouteImitation).rows == D.ROUTE_ROWS == "all"
    [reached] = configs_from_args(parser, parser.parse_args(["--walker", "point", "--explore-return", "10", "--goal-return",
                                                             "on", "--route-imitation", "0.5", "--route-rows", "reached"]),
                                  "reacher")
    assert only(build_run(reached, str(tmp_path / "reached")), RouteImitation).rows == "reached"
    assert build_run(defaults, str(tmp_path / "default")).learners[1].loss.preact_l2 == D.PREACT_L2 == 0.0  # HAC's
    assert build_run(defaults, str(tmp_path / "default")).learners[1].loss.target_margin == D.TARGET_MARGIN == 0.0
    assert {lvl.horizon for lvl in build_run(defaults, str(tmp_path / "default")).agent.levels} == {D.HORIZON}
    assert (RNDCurriculum(input_low=[0.0], input_high=[1.0]).update_steps, defaults.rnd_epsilon) == (500, 0.5)
    # a run made before these flags existed (no such fields in its config.json) still resumes
    old = {k: v for k, v in defaults.to_dict().items()
           if k not in ("noise", "random_action_prob", "pretrain", "subgoal_velocity", "checkpoint_every",
                         "rnd_update_steps", "rnd_epsilon", "explore_critic", "input_scale", "goal_input",
                         "explore_reward", "subgoal_range", "penalty_goals", "top_horizon", "collect",
                         "preact_l2", "target_margin")}
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "config.json").write_text(json.dumps(old))
    _claim(parser, str(tmp_path / "old"), defaults, resume=True)  # no SystemExit
    rebuilt = rebuild_run(str(tmp_path / "old"))  # what video.py and diagnose.py do with a saved run
    assert rebuilt.config.pretrain_episodes == 25 and rebuilt.env.hierarchy_spec.subgoal.dim == 2
    assert rebuilt.agent.levels[-1].explore_critic.module.output == "sigmoid"  # the old runs' critic
    assert rebuilt.config.explore_reward == "current"  # and their reward, recomputed at every sample
    assert rebuilt.agent.levels[-1].action_range is None  # and subgoals anywhere (HAC's)
    assert rebuilt.agent.config.penalty_goals == "goal" and rebuilt.agent.levels[-1].horizon == defaults.horizon
    assert rebuilt.config.collect == "serial"
    assert rebuilt.config.preact_l2 == 0.0 and rebuilt.learners[0].loss.target_bounds[0] == -defaults.horizon


def test_out_folder_holding_another_run_is_refused(tmp_path):
    first = run("reacher.py", *TINY, "--episodes", "1", "--out", str(tmp_path / "run"))
    assert first.returncode == 0, first.stderr[-2000:]
    before = (tmp_path / "run" / "log.csv").read_bytes()
    again = run("reacher.py", *TINY, "--episodes", "1", "--method", "hac", "--out", str(tmp_path / "run"))
    assert again.returncode == 2 and "already holds a run" in again.stderr
    other = run("reacher.py", *TINY, "--episodes", "1", "--method", "hac", "--out", str(tmp_path / "run"), "--resume")
    assert other.returncode == 2 and "differing fields" in other.stderr
    assert (tmp_path / "run" / "log.csv").read_bytes() == before
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("mine")
    junk = run("reacher.py", *TINY, "--out", str(tmp_path / "junk"))
    assert junk.returncode == 2 and "not empty" in junk.stderr


@pytest.mark.parametrize("collect", ["serial", "ahead"])
def test_resume_after_sigkill(tmp_path, collect):
    out = tmp_path / "run"
    args = [*TINY, "--method", "hacx", "--episodes", "40", "--checkpoint-every", "3", "--out", str(out),
            "--collect", collect]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, os.path.join(ROOT, "recipes", "reacher.py"), *args], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    from hacx_torchrl import Trainer

    deadline = time.time() + 180
    while time.time() < deadline and not (Trainer.latest_checkpoint(str(out)) and _train_rows(out) >= 8):
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    ckpt = Trainer.latest_checkpoint(str(out))
    assert ckpt is not None, "no checkpoint before the kill"
    saved = torch.load(os.path.join(ckpt, "state.pt"), weights_only=True)["counters"]
    assert 0 < saved["episode"] < 40

    from hacx_torchrl.experiment import build_parser, build_run, configs_from_args

    parser = build_parser("reacher")
    [config] = configs_from_args(parser, parser.parse_args(args), "reacher")
    trainer = build_run(config, str(out))
    assert trainer.load_checkpoint()
    assert [len(rb) for rb in trainer.buffers] == saved["buffer_sizes"]
    assert trainer.episode == saved["episode"] and trainer.logger.rows == saved["log_rows"]

    resumed = run("reacher.py", *args, "--resume")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    df = pd.read_csv(out / "log.csv")
    assert df[df["kind"] == "train"]["episode"].tolist() == list(range(40))  # no gap, no duplicate
    assert df[df["kind"] == "eval"]["episode"].tolist() == list(range(0, 41, 2))


def _train_rows(out) -> int:
    try:
        return int((pd.read_csv(out / "log.csv")["kind"] == "train").sum())
    except Exception:
        return 0


def test_custom_point_mass_composition_example(tmp_path):
    out = run("custom_point_mass.py", "--episodes", "2", "--out", str(tmp_path / "pm"))
    assert out.returncode == 0, out.stderr[-2000:]
    df = pd.read_csv(tmp_path / "pm" / "log.csv")
    assert df[df["kind"] == "train"]["episode"].tolist() == [0, 1]
    assert "rnd_phase" in df.columns  # the user's top level carries pi_e and the RND curriculum


def test_summarize_results_table(tmp_path):
    # two seeds of one method, hand-written logs: the table row is their mean +- std
    for seed, (succ, dist, cells) in enumerate([(0.5, 2.0, 10), (1.0, 4.0, 30)]):
        d = tmp_path / "root" / "point_reacher" / "hac" / f"seed_{seed}"
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"method": "hac", "task": "reacher", "walker": "point", "seed": seed}))
        pd.DataFrame([
            {"episode": 0, "kind": "eval", "total_steps": 0, "success": 0.0, "closest_distance": 9.0, "wall_time": 0.0},
            {"episode": 0, "kind": "train", "total_steps": 100, "success": 0.0, "closest_distance": 9.0,
             "wall_time": 60.0, "visited_cells": cells - 5},
            {"episode": 1, "kind": "train", "total_steps": 200, "success": 0.0, "closest_distance": 9.0,
             "wall_time": 120.0, "visited_cells": cells},
            {"episode": 2, "kind": "eval", "total_steps": 200, "success": succ, "closest_distance": dist,
             "wall_time": 120.0},
        ]).to_csv(d / "log.csv", index=False)
    out = subprocess.run([sys.executable, os.path.join(ROOT, "recipes", "summarize_results.py"), str(tmp_path / "root"),
                          "--figures", str(tmp_path / "fig")], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    row = [line for line in out.stdout.splitlines() if line.startswith("| point_reacher")]
    assert row == ["| point_reacher | hac | 2 | 2/2 | 0.2 | 0.75 ± 0.25 | 3.00 ± 1.00 | 0.75 | 20 ± 10 | 2.0 |"], out.stdout
    assert (tmp_path / "fig" / "point_reacher.png").stat().st_size > 1000


def test_probe_level0_runs_and_rejects_bad_input(tmp_path):
    out = run("probe_level0.py", "--episodes", "2", "--velocity-std", "0.5", "--out", str(tmp_path / "probe"))
    assert out.returncode == 0, out.stderr[-2000:]
    assert "episode 2: greedy progress" in out.stdout and "HG met at start" in out.stdout
    bad = run("probe_level0.py", "--velocity-std", "-1", "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2 and "--velocity-std >= 0" in bad.stderr


def test_rnd_frontier_measures_core_and_fringe_and_rejects_bad_input():
    out = run("rnd_frontier.py", "--phases", "1", "--points", "4000", "--update-steps", "300", "2", "--every", "1")
    assert out.returncode == 0, out.stderr[-2000:]
    rows = [line.split() for line in out.stdout.splitlines()[1:]]
    fitted, untouched = ({"steps": int(r[0]), "core": float(r[4]), "fringe": float(r[5])} for r in rows)
    assert fitted["steps"] == 300 and fitted["core"] < 0.1  # a full update makes the well-visited core known
    assert untouched["core"] == untouched["fringe"] == 1.0  # 2 Adam steps leave everything new, as at init
    bad = run("rnd_frontier.py", "--epsilon", "0")
    assert bad.returncode == 2 and "--epsilon" in bad.stderr.splitlines()[-1]


def test_hac_reference_policy_loads_levys_layout_and_folds_the_goal_z(tmp_path):
    """Random weights in LEVY's checkpoint naming: our actor must compute HAC's forward pass."""
    import importlib.util

    import numpy as np

    import hacx_envs
    from hacx_torchrl import Hierarchy, HierarchyConfig

    spec_ = importlib.util.spec_from_file_location("hac_ref", os.path.join(ROOT, "recipes", "hac_reference_policy.py"))
    mod = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(mod)
    spec = hacx_envs.load("ant", "reacher").task.hierarchy_spec
    agent = Hierarchy(HierarchyConfig(levels=2, horizon=23), spec)
    rng = np.random.default_rng(0)
    dims = {("actor", 0): (29 + 5, 8), ("actor", 1): (29 + 3, 5), ("critic", 0): (29 + 5 + 8, 1), ("critic", 1): (29 + 3 + 5, 1)}
    weights = {}
    for (kind, i), (n_in, n_out) in dims.items():
        for j, (a, b) in enumerate([(n_in, 64), (64, 64), (64, 64), (64, n_out)], start=1):
            weights[f"{kind}_{i}_fc_{j}.weights"] = rng.normal(0, 0.3, (a, b))
            weights[f"{kind}_{i}_fc_{j}.biases"] = rng.normal(0, 0.1, b)
    mod.load_hac_weights(agent, weights, goal_z=0.5)

    def hac_forward(kind, i, x):  # HAC's nets: relu(x W + b) x 3, then x W + b
        for j in range(1, 4):
            x = np.maximum(x @ weights[f"{kind}_{i}_fc_{j}.weights"] + weights[f"{kind}_{i}_fc_{j}.biases"], 0)
        return x @ weights[f"{kind}_{i}_fc_4.weights"] + weights[f"{kind}_{i}_fc_4.biases"]

    s, g, a = rng.normal(size=(4, 29)), rng.normal(size=(4, 2)), rng.uniform(-1, 1, size=(4, 5))
    half, off = (spec.subgoal.high - spec.subgoal.low) / 2, (spec.subgoal.high + spec.subgoal.low) / 2
    want = np.tanh(hac_forward("actor", 1, np.concatenate([s, g, np.full((4, 1), 0.5)], 1))) * half + off
    got = agent.levels[1].actor.module(torch.tensor(s, dtype=torch.float32), torch.tensor(g, dtype=torch.float32))
    assert np.allclose(got.detach().numpy(), want, atol=1e-4)
    z = hac_forward("critic", 1, np.concatenate([s, g, np.full((4, 1), 0.5), a], 1))
    want_q = -23 / (1 + np.exp(-(z + -np.log(23 / 0.067 - 1))))
    got_q = agent.levels[1].critic.module(*(torch.tensor(x, dtype=torch.float32) for x in (s, g, a)))
    assert np.allclose(got_q.detach().numpy(), want_q, atol=1e-3)
    bad = dict(weights, **{"actor_0_fc_1.weights": rng.normal(size=(30, 64))})
    with pytest.raises(ValueError, match="actor_0_fc_1"):
        mod.load_hac_weights(agent, bad, goal_z=0.5)


@pytest.mark.parametrize("method", ["hacx", "hac", "chac", "rnd"])
def test_ant_defaults_are_the_settings_that_learned_and_point_keeps_the_presets(tmp_path, method):
    from hacx_torchrl.experiment import build_parser, build_run, configs_from_args
    from hacx_torchrl.hierarchy import preset

    parser = build_parser("four_rooms")

    def resolve(argv):
        return configs_from_args(parser, parser.parse_args(argv), "four_rooms")[0]

    ant = resolve(["--walker", "ant", "--method", method, "--levels", "1" if method == "rnd" else "3"])
    assert (ant.noise, ant.random_action_prob, ant.pretrain) == ((0.1,), 0.2, 0)  # HAC's 2019 settings
    assert (ant.preact_l2, ant.target_margin) == (0.001, 0.01)  # the saturation options (session 18)
    trainer = build_run(ant, str(tmp_path / "ant"))
    assert all(lvl.noise == 0.1 and lvl.random_action_prob == 0.2 for lvl in trainer.agent.levels)
    assert trainer.config.pretrain_episodes == 0
    assert all(lr.loss.preact_l2 == 0.001 and lr.loss.target_margin == 0.01 for lr in trainer.learners)
    point = resolve(["--walker", "point", "--method", method, "--levels", "1" if method == "rnd" else "3"])
    assert (point.noise, point.random_action_prob, point.pretrain) == (None, None, 30)
    assert (point.preact_l2, point.target_margin) == (None, None)
    expected = preset(method, levels=1 if method == "rnd" else 3)
    trainer = build_run(point, str(tmp_path / "point"))
    assert [lvl.noise for lvl in trainer.agent.levels] == expected.per_level("noise")
    assert all(lr.loss.preact_l2 == 0 and lr.loss.target_margin == 0 for lr in trainer.learners)  # HAC's
    # HAC's final settings stay reachable by flags
    final = resolve(["--walker", "ant", "--noise", "0.2", "--random-action-prob", "0.3", "--pretrain", "30"])
    assert (final.noise, final.random_action_prob, final.pretrain) == ((0.2,), 0.3, 30)
    off = resolve(["--walker", "ant", "--preact-l2", "0", "--target-margin", "0"])  # HAC's update, by flags
    assert (off.preact_l2, off.target_margin, off.noise) == (0.0, 0.0, (0.1,))


def test_resume_keeps_the_saved_exploration_settings(tmp_path):
    from hacx_torchrl.experiment import build_parser, configs_from_args

    parser = build_parser("four_rooms")
    (tmp_path / "old").mkdir()  # an ant run made before the walker defaults: None = the preset's
    saved = {"task": "four_rooms", "method": "hacx", "walker": "ant", "seed": 0, "levels": 4, "horizon": 10,
             "episodes": 1000, "steps": None, "eval_every": 100, "test_episodes": 50, "batch_size": 1024, "updates": 40,
             "tau": 0.6, "rnd_phase": 20, "noise": None, "random_action_prob": None, "pretrain": 30,
             "subgoal_velocity": None}
    (tmp_path / "old" / "config.json").write_text(json.dumps(saved))
    args = parser.parse_args(["--walker", "ant", "--out", str(tmp_path / "old"), "--resume"])
    [config] = configs_from_args(parser, args, "four_rooms")
    assert (config.noise, config.random_action_prob, config.pretrain) == (None, None, 30)
    assert (config.preact_l2, config.target_margin) == (None, None)  # not the ant's new defaults: HAC's 0, 0
    assert config.rooms == "diagonal"  # four rooms before --rooms existed: the paper's task


def test_maze_recipe_trains_in_a_layout_file_and_records_it(tmp_path):
    out = run("maze.py", *TINY, "--layout", "recipes/mazes/small_maze.txt", "--point-speed", "0.2", "--episodes", "1",
              "--out", str(tmp_path / "run"))
    assert out.returncode == 0, out.stderr[-2000:]
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    with open(os.path.join(ROOT, "recipes", "mazes", "small_maze.txt")) as f:
        assert config["task"] == "maze" and config["point_speed"] == 0.2 and config["layout_grid"] == f.read()
    from hacx_torchrl.experiment import rebuild_run

    env = rebuild_run(str(tmp_path / "run")).env  # the grid text travels in config.json, not the file's path
    assert env.base_env.task.layout.name == "small_maze" and env.hierarchy_spec.max_actions == 794
    # --resume with another speed or another grid is another run
    faster = run("maze.py", *TINY, "--layout", "recipes/mazes/small_maze.txt", "--point-speed", "0.5", "--episodes", "1",
                 "--out", str(tmp_path / "run"), "--resume")
    assert faster.returncode == 2 and "point_speed" in faster.stderr
    other = tmp_path / "other.txt"
    other.write_text("cell: 2\n#####\n#S.G#\n#####\n")
    moved = run("maze.py", *TINY, "--layout", str(other), "--point-speed", "0.2", "--out", str(tmp_path / "run"), "--resume")
    assert moved.returncode == 2 and "layout_grid" in moved.stderr


def test_point_speed_reaches_the_env_and_the_config(tmp_path):
    from hacx_torchrl.experiment import build_parser, build_run, configs_from_args

    parser = build_parser("spiral_maze")
    args = parser.parse_args(["--walker", "point", "--point-speed", "0.2", "--levels", "2"])
    [config] = configs_from_args(parser, args, "spiral_maze")
    trainer = build_run(config, str(tmp_path / "run"))
    assert trainer.env.hierarchy_spec.max_actions == 5000  # 1,000 / 0.2
    assert config.to_dict()["point_speed"] == 0.2


@pytest.mark.parametrize(
    "script, args, message",
    [
        ("reacher.py", ["--walker", "ant", "--point-speed", "0.2"], "--point-speed is for --walker point only"),
        ("reacher.py", ["--walker", "point", "--point-speed", "0"], "--point-speed must be a number of metres > 0"),
        ("maze.py", ["--walker", "point"], "the following arguments are required: --layout"),
        ("maze.py", ["--walker", "point", "--layout", "no_such_file.txt"], "--layout: cannot read no_such_file.txt"),
        ("maze.py", ["--walker", "point", "--layout", "BAD"], "no start; mark its cells with 'S'"),
        ("maze.py", ["--walker", "point", "--layout", "BINARY"], "is not a text file (UTF-8)"),
        ("maze.py", ["--walker", "point", "--layout", "HUGE"], "the maze spans 3e+09 m; at most 4000 m"),
        ("maze.py", ["--walker", "ant", "--layout", "recipes/mazes/small_maze.txt"], "narrower than twice"),
    ],
)
def test_speed_and_layout_bad_input_exit_code_2_and_nothing_written(tmp_path, script, args, message):
    bad = tmp_path / "bad.txt"
    bad.write_text("cell: 1\n#####\n#..G#\n#####\n")
    (tmp_path / "binary.txt").write_bytes(bytes(range(128, 256)))
    (tmp_path / "huge.txt").write_text("cell: 1e9\n###\n#S#\n#G#\n")
    files = {"BAD": bad, "BINARY": tmp_path / "binary.txt", "HUGE": tmp_path / "huge.txt"}
    args = [str(files[a]) if a in files else a for a in args]
    out = run(script, *args, "--out", str(tmp_path / "run"))
    assert out.returncode == 2 and message in out.stderr and len(out.stderr.strip().splitlines()[-1]) > 0
    assert not (tmp_path / "run").exists()


def _varint(n):
    out = b""
    while True:
        out += bytes([(n & 0x7F) | (0x80 if n > 0x7F else 0)])
        n >>= 7
        if not n:
            return out


def _table_block(entries):
    """A LevelDB block: each entry (shared prefix length, own key length, value length, key, value), one restart."""
    body = b"".join(_varint(0) + _varint(len(k)) + _varint(len(v)) + k + v for k, v in entries)
    return body + struct.pack("<I", 0) + struct.pack("<I", 1)


def test_hac_checkpoint_reader_on_a_hand_built_tensor_bundle(tmp_path):
    """A two-tensor bundle written by hand in TF's layout (LevelDB index + raw data) reads back exactly."""
    import importlib.util

    import numpy as np

    spec_ = importlib.util.spec_from_file_location("ckpt", os.path.join(ROOT, "recipes", "hac_checkpoint_to_npz.py"))
    mod = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(mod)
    w = np.arange(6, dtype="<f4").reshape(2, 3) / 7
    b = np.array([1.5, -2.0], dtype="<f4")
    data = w.tobytes() + b.tobytes() + np.int64(99).tobytes()

    def entry(dtype, shape, offset, size):  # BundleEntryProto: dtype 1, shape 2 (dim 2 {size 1}), offset 4, size 5
        dims = b"".join(b"\x12" + _varint(len(d)) + d for d in (b"\x08" + _varint(n) for n in shape))
        return b"\x08" + _varint(dtype) + b"\x12" + _varint(len(dims)) + dims + b"\x20" + _varint(offset) + b"\x28" + _varint(size)

    entries = [(b"", b"\x08\x01"), (b"actor_0_fc_1/biases", entry(1, [2], 24, 8)),
               (b"actor_0_fc_1/weights", entry(1, [2, 3], 0, 24)), (b"global_step", entry(9, [], 32, 8))]
    blocks = _table_block(entries) + b"\x00\x00\x00\x00\x00"  # block, then compression type 0 and a CRC
    data_size = len(blocks) - 5
    meta_offset, meta = len(blocks), _table_block([])
    blocks += meta + b"\x00" * 5
    index_offset, index = len(blocks), _table_block([(b"global_step", _varint(0) + _varint(data_size))])
    blocks += index + b"\x00" * 5
    handles = _varint(meta_offset) + _varint(len(meta)) + _varint(index_offset) + _varint(len(index))
    footer = handles + b"\x00" * (40 - len(handles)) + bytes.fromhex("57fb808b247547db")
    (tmp_path / "m.index").write_bytes(blocks + footer)
    (tmp_path / "m.data-00000-of-00001").write_bytes(data)
    tensors = mod.read_checkpoint(str(tmp_path / "m"))
    assert sorted(tensors) == ["actor_0_fc_1/biases", "actor_0_fc_1/weights"]  # the int64 step is skipped
    assert np.array_equal(tensors["actor_0_fc_1/weights"], w) and np.array_equal(tensors["actor_0_fc_1/biases"], b)
    (tmp_path / "bad.index").write_bytes(b"\x00" * 48)
    (tmp_path / "bad.data-00000-of-00001").write_bytes(b"")
    with pytest.raises(ValueError, match="not a LevelDB table"):
        mod.read_checkpoint(str(tmp_path / "bad"))


def test_a_budget_that_learns_nothing_is_warned_and_the_summary_names_every_file(tmp_path, capsys):
    from hacx_torchrl import experiment

    out = tmp_path / "run"
    experiment.main("reacher", ["--walker", "point", "--method", "hacx", "--levels", "2", "--horizon", "3",
                                "--episodes", "2", "--pretrain", "2", "--test-episodes", "1", "--eval-every", "5",
                                "--no-progress", "--learn-processes", "1", "--out", str(out), "--plot"])
    captured = capsys.readouterr()
    assert "warning: --episodes 2 <= --pretrain 2: every episode is pre-training, nothing is learned" in captured.err
    assert "warning: --episodes 2 < --rnd-phase 20: no RND phase ends" in captured.err
    summary, plots = captured.out.strip().splitlines()[-2:]
    for name in ("checkpoint/", "config.json", "log.csv"):
        assert name in summary and os.path.exists(out / name.rstrip("/")), summary
    assert "run.lock" not in summary
    assert plots == f"plots: {out / 'learning_curves.png'}" and os.path.exists(out / "learning_curves.png")  # no maps
