"""Checkpoints: no pickle, a manifest checked on load, the previous checkpoint as a fallback, reads only."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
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


# ----- a checkpoint that verifies but does not fit the run (issue 44 faults 4 and 5) -----
def _file_entry(path) -> dict:
    data = path.read_bytes()
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _edit_manifest(ckpt, edit) -> None:
    manifest = json.loads((ckpt / MANIFEST).read_text())
    edit(manifest)
    (ckpt / MANIFEST).write_text(json.dumps(manifest))


def test_the_manifest_records_what_the_checkpoint_was_made_with(saved_run):
    settings = verify(str(saved_run / "checkpoint"))["settings"]
    # make_trainer passes no run config (no config.json): H and the capacities still say what it was made with
    assert settings == {"run_config": None, "horizon": [5, 5], "capacity": {"0": 5000, "1": 5000, "explore": 5000}}


def test_a_checkpoint_made_with_another_horizon_is_refused_naming_both(saved_run, tmp_path):
    run = _copy(saved_run, tmp_path / "run")
    for name in ("checkpoint", "checkpoint.prev"):  # the manifest is not among its own checksummed files
        _edit_manifest(run / name, lambda m: m["settings"].update(horizon=[10, 10]))
    with pytest.raises(CheckpointError, match=r"H per level \[10, 10\] \(checkpoint\) against \[5, 5\]") as err:
        make_trainer(run, "hacx").load_checkpoint()
    assert "\n" not in str(err.value)


def test_a_checkpoint_without_recorded_settings_still_loads(saved_run, tmp_path):
    run = _copy(saved_run, tmp_path / "run")
    _edit_manifest(run / "checkpoint", lambda m: m.pop("settings"))  # as written before settings were recorded
    trainer = make_trainer(run, "hacx")
    assert trainer.load_checkpoint() and trainer.episode == 6


def _damage(ckpt, name, key, change) -> None:
    """Rewrite ``buffer_<name>/<key>.npy`` as ``change(array)`` (``None``: delete it), its manifest to match."""
    path, rel = ckpt / f"buffer_{name}" / f"{key}.npy", f"buffer_{name}/{key}.npy"
    keys = json.loads((ckpt / MANIFEST).read_text())["buffers"][name]["keys"]
    if change is None:
        path.unlink()
        del keys[key]
    else:
        arr = change(np.load(path).copy())
        np.save(path, arr, allow_pickle=False)
        keys[key] = {"dtype": str(arr.dtype), "shape": list(arr.shape)}

    def edit(m):
        m["buffers"][name]["keys"] = keys
        m["files"].pop(rel) if change is None else m["files"].update({rel: _file_entry(path)})

    _edit_manifest(ckpt, edit)


def _set(index, value):
    def change(a):
        a[index] = value
        return a

    return change


DAMAGE = {  # (buffer, key, change, a regex for what the one line must say)
    "wrong shape": ("0", "observation", lambda a: np.concatenate([a, a[:, :1]], axis=1),
                    r"observation.npy: float32 \[\d+, 5\]; this run's level 0's rows hold float32 \[rows, 4\]"),
    "wrong dtype": ("1", "action", lambda a: a.astype(np.float64),
                    r"action.npy: float64 \[\d+, 2\]; this run's level 1's rows hold float32 \[rows, 2\]"),
    "NaN observation": ("0", "observation", _set((3, 1), np.nan), r"observation.npy: 1 values are NaN or inf "
                        r"\(the first in row 3\); this run's level 0's rows hold finite numbers"),
    "inf next observation": ("explore", "next.observation", _set((0, 0), np.inf), r"NaN or inf \(the first in row 0\)"),
    "actions x 1e30": ("1", "action", lambda a: a * 1e30,
                       r"action.npy: row \d+, .*e\+30.*, lies outside the action bounds of level 1's rows, \[-11.75"),
    "transition type 99": ("0", "transition_type", _set(5, 99),
                           r"transition type 99 in row 5; the types are 0 \(HINDSIGHT_ACTION\), 1 .*, 2 \(SUBGOAL_TEST\)"),
    "level 7": ("1", "level", _set(slice(None), 7), r"level 7 in row 0; this buffer holds level 1's rows, tagged 1"),
    "missing key": ("0", "goal", None, r"buffer_0: keys .*; this run's level 0's rows have .* \(missing \['goal'\], "
                    r"unexpected \[\]\)"),
}


@pytest.mark.parametrize("fault", list(DAMAGE))
def test_damaged_buffer_arrays_with_a_matching_manifest_are_refused_in_one_line(saved_run, tmp_path, fault):
    """Each used to load: a RuntimeError at the first buffer write, MuJoCo's PhysicsError, or nothing at all."""
    name, key, change, message = DAMAGE[fault]
    run = _copy(saved_run, tmp_path / "run")
    _damage(run / "checkpoint", name, key, change)
    with pytest.raises(CheckpointError) as err:
        make_trainer(run, "hacx").load_checkpoint()
    line = str(err.value)
    assert "\n" not in line and f"checkpoint/buffer_{name}" in line and re.search(message, line), line


def test_non_finite_network_weights_are_refused_in_one_line(saved_run, tmp_path):
    run = _copy(saved_run, tmp_path / "run")
    path = run / "checkpoint" / "state.pt"
    state = torch.load(path, weights_only=True)
    key = next(k for k, v in state["agent"].items() if v.is_floating_point())
    state["agent"][key][0] = float("nan")
    torch.save(state, path)
    _edit_manifest(run / "checkpoint", lambda m: m["files"].update({"state.pt": _file_entry(path)}))
    with pytest.raises(CheckpointError, match=f"state.pt: the network weights {key} are not finite") as err:
        make_trainer(run, "hacx").load_checkpoint()
    assert "\n" not in str(err.value)
