"""Checkpoints: no pickle, a manifest checked on load, the previous checkpoint as a fallback, reads only."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import warnings

import numpy as np
import pytest
import torch

from hacx_torchrl.checkpoint import MANIFEST, CheckpointError, latest_checkpoint, verify
from test_trainer import make_trainer


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    """A finished 6-episode HACx run with checkpoints at 3 (checkpoint.prev) and 6 (checkpoint)."""
    run = tmp_path_factory.mktemp("ckpt") / "run"
    make_trainer(run, "hacx").train()
    return run


def test_layout_has_no_pickle_and_a_complete_manifest(saved_run):
    latest, prev = saved_run / "checkpoint", saved_run / "checkpoint.prev"
    assert latest_checkpoint(str(saved_run)) == str(latest)
    files = {os.path.relpath(os.path.join(d, f), latest) for d, _, fs in os.walk(latest) for f in fs}
    assert not [f for f in files if f.endswith((".pkl", ".pickle"))]
    manifest = verify(str(latest))
    assert set(manifest["files"]) == files - {MANIFEST}
    assert manifest["episode"] == 6 and verify(str(prev))["episode"] == 3
    # the buffers keep their filled rows only: level 0's observations, rows x state dim
    trainer = make_trainer(saved_run, "hacx")
    assert trainer.load_checkpoint()
    obs = np.load(latest / "buffer_0" / "observation.npy", allow_pickle=False)
    assert obs.shape == (len(trainer.buffers[0]), trainer.env.hierarchy_spec.state_dim)
    np.testing.assert_array_equal(obs, trainer.buffers[0].storage[: len(trainer.buffers[0])]["observation"].numpy())


def test_loading_writes_nothing(folder_digest, saved_run):
    (saved_run / "log.csv").write_text((saved_run / "log.csv").read_text() + "3,train,,,,,,,,,,\n")  # a stale row
    before = folder_digest(saved_run)
    trainer = make_trainer(saved_run, "hacx")
    assert trainer.load_checkpoint() and trainer.episode == 6
    trainer.buffers[0].sample(8)
    assert trainer.logger.read()["kind"].tolist()[-1] == "eval"  # the stale row is not part of the log ...
    assert folder_digest(saved_run) == before  # ... and nothing was written


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize("fault", ["truncate", "flip", "delete", "manifest"])
def test_corrupt_latest_falls_back_to_the_previous_with_a_warning(saved_run, tmp_path, fault):
    run = _copy(saved_run, tmp_path / "run")
    target = run / "checkpoint" / "buffer_0" / "observation.npy"
    if fault == "truncate":  # the case: a truncated memmap resumed as zeros
        target.write_bytes(target.read_bytes()[:-100])
    elif fault == "flip":
        data = bytearray(target.read_bytes())
        data[-5] ^= 0xFF
        target.write_bytes(bytes(data))
    elif fault == "delete":
        target.unlink()
    else:
        (run / "checkpoint" / MANIFEST).write_text("{not json")
    trainer = make_trainer(run, "hacx")
    with pytest.warns(UserWarning, match="observation.npy|manifest.json") as rec:
        assert trainer.load_checkpoint()
    assert "checkpoint.prev" in str(rec[0].message)
    assert trainer.episode == 3 and trainer.logger.rows == 5  # eval 0, train 0-2, eval 3
    # the previous one corrupt too: one line, no fallback to zeros
    prev = run / "checkpoint.prev" / "state.pt"
    prev.write_bytes(prev.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="no usable checkpoint") as err:
        make_trainer(run, "hacx").load_checkpoint()
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("window", ["moved", "replaced"])
def test_a_reader_during_another_process_checkpoint_write_sees_a_complete_one(saved_run, tmp_path, monkeypatch,
                                                                              window):
    """A watcher's latest_checkpoint while the run renames its folders: no traceback, no false warning.

    The writer's renames happen between the reader's first file checks: ``moved`` stops after
    checkpoint -> checkpoint.prev (only .prev is complete), ``replaced`` after the new one is in place
    (the reader holds the old manifest, the folder holds the new files).
    """
    from hacx_torchrl import checkpoint as ck

    run = _copy(saved_run, tmp_path / "run")
    latest, prev, trash = run / "checkpoint", run / "checkpoint.prev", run / "checkpoint.trash"
    fresh = _copy(latest, run / "fresh")  # the writer's next checkpoint, one changed byte in the state file
    manifest = json.loads((fresh / MANIFEST).read_text())
    data = bytearray((fresh / "state.pt").read_bytes())
    data[-1] ^= 0xFF
    (fresh / "state.pt").write_bytes(bytes(data))
    manifest["files"]["state.pt"]["sha256"] = hashlib.sha256(bytes(data)).hexdigest()
    (fresh / MANIFEST).write_text(json.dumps(manifest))
    real, calls = ck._sha256, []

    def racing_sha256(path):
        if not calls:  # the writer runs once, right after the reader's first size check
            os.replace(prev, trash)
            os.replace(latest, prev)
            if window == "replaced":
                os.replace(fresh, latest)
        calls.append(path)
        return real(path)

    monkeypatch.setattr(ck, "_sha256", racing_sha256)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a fallback warning here would be false
        found = latest_checkpoint(str(run))
    assert found == str(prev if window == "moved" else latest)
    assert verify(found)["episode"] == 6


def test_a_checkpoint_of_an_earlier_version_is_refused_in_one_line(tmp_path):
    ck = tmp_path / "run" / "checkpoint"
    (ck / "buffer_0").mkdir(parents=True)
    torch.save({"counters": {}}, ck / "state.pt")
    (ck / "buffer_0" / "prefetch.pkl").write_bytes(pickle.dumps(None))
    with pytest.raises(CheckpointError, match="earlier hacx_torchrl") as err:
        make_trainer(tmp_path / "run", "hacx").load_checkpoint()
    assert "\n" not in str(err.value)


class _Payload:
    def __reduce__(self):
        return (os.system, ("touch PWNED",))


def test_a_crafted_state_file_with_a_valid_manifest_does_not_run_code(saved_run, tmp_path, monkeypatch):
    run = _copy(saved_run, tmp_path / "run")
    monkeypatch.chdir(tmp_path)
    state = run / "checkpoint" / "state.pt"
    torch.save({"agent": _Payload()}, state)  # torch.save pickles it; weights_only loading must refuse
    manifest = json.loads((run / "checkpoint" / MANIFEST).read_text())
    manifest["files"]["state.pt"] = {"bytes": state.stat().st_size, "sha256": hashlib.sha256(state.read_bytes()).hexdigest()}
    (run / "checkpoint" / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="not a plain state file"):
        make_trainer(run, "hacx").load_checkpoint()
    assert not (tmp_path / "PWNED").exists()
