"""``--help`` and bad flags answer without importing torch (issue 44: ``--help`` took ~13-16 s).

Each check runs in a fresh interpreter and looks at ``sys.modules`` afterwards, not at the clock:
torch, torchrl, tensordict and dm_control are what made ``--help`` slow (``python -X importtime``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HEAVY = ("torch", "torchrl", "tensordict", "dm_control", "mujoco")

# what runs a recipe as ``python recipes/<name>.py ARGS`` does, then names the heavy modules it imported
_RUN = """
import json, runpy, sys
sys.argv = [sys.argv[1], *sys.argv[2:]]
code = 0
try:
    runpy.run_path(sys.argv[0], run_name="__main__")
except SystemExit as e:
    code = e.code
print(json.dumps({"code": code, "heavy": sorted(m for m in sys.modules if m.split(".")[0] in %r)}))
""" % (HEAVY,)


def _python(code: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH")) if p)}
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)


def _recipe(name: str, *args: str) -> tuple[dict, str]:
    out = _python(_RUN, os.path.join("recipes", name), *args)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1]), out.stderr


@pytest.mark.parametrize("name", ["four_rooms.py", "open_field.py", "spiral_maze.py", "reacher.py", "maze.py",
                                  "plot.py", "diagnose.py", "video.py", "summarize_results.py", "sweep.py"])
def test_help_imports_no_torch(name):
    result, _ = _recipe(name, "--help")
    assert result == {"code": 0, "heavy": []}


@pytest.mark.parametrize("args, message", [
    (["--episodes", "-3"], "--episodes must be >= 0, got -3"),
    (["--method", "bogus"], "argument --method: invalid choice"),
    (["--learn-threads", "0"], "--learn-threads must be >= 1, got 0"),
])
def test_bad_flags_exit_2_in_one_line_without_torch(tmp_path, args, message):
    result, err = _recipe("spiral_maze.py", *args, "--out", str(tmp_path / "run"))
    assert result == {"code": 2, "heavy": []}
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("recipes/spiral_maze.py: error: ") and message in lines[0], err
    assert not (tmp_path / "run").exists()


def test_good_flags_are_checked_without_torch_on_cpu(tmp_path):
    # the device check imports torch only for a --device other than cpu
    code = f"""
import sys
from hacx_torchrl.cli import build_parser, configs_from_args
p = build_parser("reacher")
args = p.parse_args(["--walker", "point", "--method", "hacx", "--levels", "2", "--out", {str(tmp_path / "run")!r}])
(config,) = configs_from_args(p, args, "reacher")
import hacx_torchrl.run_config
from hacx_torchrl import PRESETS
assert config.method == "hacx" and "hacx" in PRESETS
print(sorted(m for m in sys.modules if m.split(".")[0] in {HEAVY!r}))
"""
    out = _python(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_package_resolves_its_names_on_first_use():
    import hacx_torchrl
    from hacx_torchrl import PRESETS, Trainer, TrainerConfig, cli, experiment, hierarchy, preset

    assert {name: getattr(hacx_torchrl, name) is not None for name in hacx_torchrl.__all__} == dict.fromkeys(
        hacx_torchrl.__all__, True)
    assert set(hacx_torchrl.__all__) <= set(dir(hacx_torchrl))
    assert PRESETS is hierarchy.PRESETS and preset("hac", levels=2).levels == 2
    assert Trainer.__module__ == "hacx_torchrl.trainer"
    with pytest.raises(AttributeError, match="no attribute 'Trainers'"):
        hacx_torchrl.Trainers  # noqa: B018
    # the command line's copy of a trainer default, and what experiment still offers its callers
    assert cli.LEARN_THREADS == TrainerConfig.learn_threads
    assert (experiment.main, experiment.build_parser, experiment.configs_from_args) == (
        cli.main, cli.build_parser, cli.configs_from_args)
