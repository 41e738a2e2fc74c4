"""A resume checks the checkpoint against the run (issue 44 faults 4 and 5): each fault ends in one line and
exit 2, with nothing written."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest

from test_bad_input import _exits_2

TINY = ["--walker", "point", "--method", "hac", "--levels", "2", "--eval-every", "2", "--test-episodes", "1",
        "--batch-size", "32", "--updates", "2", "--checkpoint-every", "1", "--no-progress"]


@pytest.fixture(scope="module")
def h10_run(tmp_path_factory):
    """A finished 2-episode run made with H = 10 (checkpoints at episodes 1 and 2)."""
    from hacx_torchrl.experiment import main

    run = tmp_path_factory.mktemp("resume") / "run"
    main("reacher", [*TINY, "--horizon", "10", "--episodes", "2", "--out", str(run)])
    return run


def _resume(run, *flags):
    from hacx_torchrl.experiment import main

    return lambda: main("reacher", [*TINY, "--episodes", "4", "--out", str(run), "--resume", *flags])


def _set_horizon(run, h):
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "horizon": h}))


def test_a_resume_under_an_edited_horizon_is_refused_naming_both_values(folder_digest, h10_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(h10_run, run)
    _set_horizon(run, 7)  # config.json and the flags agree, the checkpoint does not: it resumed silently
    before = folder_digest(run)
    line = _exits_2(_resume(run, "--horizon", "7"), capsys)
    assert "--resume: " in line and "checkpoint was made with other settings than this run's: horizon 10 " \
        "(checkpoint) against 7 (this run)" in line, line
    assert folder_digest(run) == before


@pytest.mark.parametrize("arrays", ["intact", "NaN observation"])
def test_a_checkpoint_without_recorded_settings_resumes_with_its_arrays_checked(h10_run, tmp_path, capsys, arrays):
    run = tmp_path / "run"
    shutil.copytree(h10_run, run)
    for name in ("checkpoint", "checkpoint.prev"):  # as written before settings were recorded
        _edit_manifest(run / name, lambda m: m.pop("settings"))
    if arrays == "intact":
        _resume(run, "--horizon", "10")()
        assert f"resumed {run} at episode 2" in capsys.readouterr().err
        return
    obs = run / "checkpoint" / "buffer_0" / "observation.npy"
    arr = np.load(obs)
    arr[0, 0] = np.nan
    np.save(obs, arr)
    _edit_manifest(run / "checkpoint", lambda m: m["files"].update({"buffer_0/observation.npy": {
        "bytes": obs.stat().st_size, "sha256": hashlib.sha256(obs.read_bytes()).hexdigest()}}))
    line = _exits_2(_resume(run, "--horizon", "10"), capsys)
    assert "buffer_0/observation.npy: 1 values are NaN or inf" in line, line


def _edit_manifest(ckpt, edit) -> None:
    manifest = json.loads((ckpt / "manifest.json").read_text())
    edit(manifest)
    (ckpt / "manifest.json").write_text(json.dumps(manifest))
