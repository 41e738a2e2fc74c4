"""The recipes' command line: everyday flags in --help, every other setting by --set or an experiment file."""

from __future__ import annotations

import dataclasses
import os
import re

import pytest

from hacx_torchrl.cli import EVERYDAY, build_parser, configs_from_args
from hacx_torchrl.run_config import RunConfig

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ABLATION = os.path.join(ROOT, "configs", "slow_spiral_ablation.toml")


def _config(task: str, argv: list[str], tmp_path) -> RunConfig:
    parser = build_parser(task)
    [config] = configs_from_args(parser, parser.parse_args([*argv, "--out", str(tmp_path / "run")]), task)
    return config


def _exit_line(task: str, argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as e:
        build_parser(task).parse_args(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err  # one line, no usage block
    return err


@pytest.mark.parametrize("task", ["spiral_maze", "four_rooms", "maze", "reacher", "open_field"])
def test_help_lists_at_most_25_options_and_help_settings_the_others(task, capsys):
    with pytest.raises(SystemExit):
        build_parser(task).parse_args(["--help"])
    options = re.findall(r"^  (-[-\w]+)", capsys.readouterr().out, flags=re.M)
    assert len(options) <= 25, options
    assert "--goal-input" not in options and "--set" in options and "--config" in options
    with pytest.raises(SystemExit) as e:
        build_parser(task).parse_args(["--help-settings"])
    assert e.value.code == 0
    listed = set(re.findall(r"^  (\w+) \(default", capsys.readouterr().out, flags=re.M))
    hidden = {f.name for f in dataclasses.fields(RunConfig)
              if f.metadata.get("cli") is not False and task in f.metadata.get("tasks", (task,))} - set(EVERYDAY)
    assert listed == hidden and "goal_input" in listed


def test_set_gives_what_the_flags_give(tmp_path):
    flags = _config("spiral_maze", ["--walker", "point", "--goal-input", "relative", "--subgoal-range", "4", "40",
                                    "450", "--top-horizon", "40"], tmp_path)
    sets = _config("spiral_maze", ["--walker", "point", "--set", "goal_input=relative", "--set",
                                   "subgoal_range=4,40,450", "--set=top-horizon=40"], tmp_path)
    assert sets == flags and sets.subgoal_range == (4.0, 40.0, 450.0) and sets.top_horizon == 40


def test_an_experiment_files_grid_is_one_run_and_flags_override_it(tmp_path):
    # the named grid as the sweep's command line makes it (the golden test checks that against the committed run)
    import tomllib

    with open(ABLATION, "rb") as f:
        grid = tomllib.load(f)["named"]
    swept = _config("spiral_maze", ["--walker", "point", "--method", "hacx-return", *grid["flags"]], tmp_path)
    from_file = _config("spiral_maze", ["--config", f"{ABLATION}:named"], tmp_path)
    assert from_file == swept and from_file.method == "hacx-return" and from_file.walker == "point"
    override = _config("spiral_maze", ["--config", f"{ABLATION}:named", "--episodes", "50", "--method", "hacx"],
                       tmp_path)
    assert override == dataclasses.replace(swept, episodes=50, method="hacx", explore_return=0.0, goal_return="off",
                                           return_shrink="off", return_patience=500, route_imitation=0.0,
                                           route_rows="all")


@pytest.mark.parametrize("argv, message", [
    (["--set", "nope=1"], "--set: 'nope=1' is not NAME=VALUE with NAME one of"),
    (["--set", "goal_input"], "--set: 'goal_input' is not NAME=VALUE"),
    (["--set", "method=hac"], "--set: 'method=hac' is not NAME=VALUE"),  # an everyday flag is given as such
    (["--set"], "--set: expected NAME=VALUE"),
    (["--set", "goal_input=sideways"], "--goal-input: invalid choice: 'sideways'"),
    (["--config", "/nonexistent.toml"], "--config: cannot read /nonexistent.toml"),
    (["--config", ABLATION], "--config " + ABLATION + ": name a grid as FILE:GRID, one of full,"),
    (["--config", ABLATION + ":nope"], ": name a grid as FILE:GRID"),
    (["--config", ABLATION + ":named"], "are not this recipe's (four_rooms)"),
])
def test_bad_settings_and_files_exit_2_in_one_line(argv, message, capsys, tmp_path):
    task = "four_rooms" if "named" in " ".join(argv) else "spiral_maze"
    assert message in _exit_line(task, argv, capsys)


def test_a_bad_experiment_file_exits_2_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[g\nflags = 1")
    assert "is not TOML" in _exit_line("spiral_maze", ["--config", str(bad)], capsys)
    two = tmp_path / "two.toml"
    two.write_text('[g]\ntasks = ["point/spiral_maze"]\nmethods = ["hac", "hacx"]\nflags = []\n')
    assert "choose --method among its methods ['hac', 'hacx']" in _exit_line("spiral_maze", ["--config", str(two)],
                                                                              capsys)
