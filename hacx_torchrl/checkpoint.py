"""A run's checkpoint: the components' state_dicts, written atomically, verified on load, no pickle.

Layout of ``<run_dir>/checkpoint/`` (the previous one is kept as ``checkpoint.prev/``):

- ``state.pt``: every component's ``state_dict`` (the hierarchy, the learners'
  optimizers, the RND curriculum, CHAC's curiosity, the collector with its env's RNGs,
  the trainer's counters and maps) and the process-wide RNGs: tensors, numbers, strings,
  read back with ``torch.load(weights_only=True)``;
- ``buffer_<name>/<key>.npy``: each replay buffer's filled rows, one array per key, read
  back with ``numpy.load(allow_pickle=False)``;
- ``manifest.json``, written last: the format, each buffer's length and writer cursor, and
  every file's size and SHA-256, checked before anything is loaded.

A checkpoint is written into ``checkpoint.tmp/`` (files and folder flushed to disk), then
renamed into place, so that a run killed at any instant leaves ``checkpoint/`` or
``checkpoint.prev/`` complete. A latest checkpoint that fails its manifest is skipped for
the previous one with a warning that names the file and the fault; when none verifies,
:class:`CheckpointError` says why in one line. Checkpoints of earlier versions (pickled
replay buffers) are refused, never unpickled.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import warnings
from typing import TYPE_CHECKING

import numpy as np
import torch
from tensordict import TensorDict

from hacx_torchrl.goal_env import legacy_rng_state, plain_legacy_rng_state
from hacx_torchrl.replay import buffer_state_dict, load_buffer_state_dict

if TYPE_CHECKING:
    from hacx_torchrl.trainer import Trainer

__all__ = ["CheckpointError", "FORMAT", "intact", "latest_checkpoint", "load_checkpoint", "save_checkpoint", "verify"]

FORMAT = 2  # 1: torchrl's dumps (pickled prefetch queue), no manifest
LATEST, PREVIOUS = "checkpoint", "checkpoint.prev"
_TMP, _TRASH, _OLD = "checkpoint.tmp", "checkpoint.trash", "checkpoint.old"
MANIFEST, STATE = "manifest.json", "state.pt"
_RESCANS = 5  # scans of a run folder whose checkpoints are renamed while read, before its faults count


class CheckpointError(RuntimeError):
    """A run folder's checkpoint cannot be used; the message is one line naming the file and the fault."""


# ----- writing -----
def save_checkpoint(trainer: Trainer) -> str:
    """Write ``<run_dir>/checkpoint`` for ``trainer``; the one it replaces becomes ``checkpoint.prev``."""
    run_dir = trainer.run_dir
    tmp = os.path.join(run_dir, _TMP)
    _remove(tmp)  # left by a run killed while writing (or a link: removed, never written through)
    os.makedirs(tmp)
    try:
        return _write(trainer, tmp)
    except BaseException:  # a full disk, Ctrl-C: the partial copy goes, the complete checkpoints stay
        _remove(tmp)
        raise


def _write(trainer: Trainer, tmp: str) -> str:
    run_dir = trainer.run_dir
    trainer.logger.flush()  # the rows the checkpoint counts are on disk before it exists
    torch.save(_state(trainer), os.path.join(tmp, STATE))
    buffers = {}
    for name, rb in _buffers(trainer).items():
        buffers[name] = _save_buffer(rb, os.path.join(tmp, f"buffer_{name}"))
    files = {}
    for root, _, names in os.walk(tmp):
        for n in sorted(names):
            path = os.path.join(root, n)
            _fsync(path)
            files[os.path.relpath(path, tmp)] = {"bytes": os.path.getsize(path), "sha256": _sha256(path)}
    manifest = {"format": FORMAT, "episode": trainer.episode, "log_rows": trainer.logger.rows, "buffers": buffers,
                "files": files}
    with open(os.path.join(tmp, MANIFEST), "w") as f:
        json.dump(manifest, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    _fsync_dir(tmp)
    # Renames only: at every instant `checkpoint` or `checkpoint.prev` is complete.
    latest, previous, trash = (os.path.join(run_dir, n) for n in (LATEST, PREVIOUS, _TRASH))
    _remove(trash)
    if os.path.lexists(previous):
        os.replace(previous, trash)
    if os.path.lexists(latest):
        os.replace(latest, previous)
    os.replace(tmp, latest)
    _fsync_dir(run_dir)
    _remove(trash)
    return latest


def _state(trainer: Trainer) -> dict:
    return {
        "format": FORMAT,
        **trainer.state_dict(),
        "agent": trainer.agent.state_dict(),
        "learners": [lr.state_dict() for lr in trainer.learners],
        "explorer": trainer.explorer.state_dict() if trainer.explorer is not None else None,
        "rnd": trainer.rnd.state_dict() if trainer.rnd is not None else None,
        "curiosity": [None if c is None else c.state_dict() for c in trainer.curiosity],
        "collector": trainer.collector.state_dict(),
        "rng": _global_rng_state(),
    }


def _buffers(trainer: Trainer) -> dict:
    out = {str(i): rb for i, rb in enumerate(trainer.buffers)}
    if trainer.explorer is not None:
        out["explore"] = trainer.explore_buffer
    if trainer.route_buffer is not None:
        out["route"] = trainer.route_buffer
    return out


def _save_buffer(rb, folder: str) -> dict:
    os.makedirs(folder)
    state = buffer_state_dict(rb)
    keys = {}
    if state["data"] is not None:
        for key, value in state["data"].flatten_keys(".").items():
            arr = value.numpy()
            np.save(os.path.join(folder, f"{key}.npy"), arr, allow_pickle=False)
            keys[key] = {"dtype": str(arr.dtype), "shape": list(arr.shape)}
    return {"len": state["len"], "writer": state["writer"], "keys": keys}


def _global_rng_state() -> dict:
    return {
        "torch": torch.get_rng_state(),
        "numpy": plain_legacy_rng_state(np.random.get_state()),
        "python": random.getstate(),
    }


# ----- reading -----
def verify(path: str) -> dict:
    """The manifest of checkpoint folder ``path`` once every file matches it; :class:`CheckpointError` otherwise."""
    mpath = os.path.join(path, MANIFEST)
    if not os.path.exists(mpath):
        if os.path.exists(os.path.join(path, STATE)):
            raise CheckpointError(
                f"{path} was written by an earlier hacx_torchrl (pickled replay buffers, no manifest) and is "
                "not loaded, for safety; start the run again in a new folder")
        raise CheckpointError(f"{mpath} is missing (an interrupted checkpoint write?)")
    try:
        with open(mpath) as f:
            manifest = json.load(f)
        files = manifest["files"]
        if manifest.get("format") != FORMAT:
            raise CheckpointError(f"{mpath}: format {manifest.get('format')!r}, this version reads {FORMAT}")
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"{mpath} is unreadable ({type(e).__name__}: {e})") from None
    for rel, want in files.items():
        file = os.path.join(path, rel)
        try:
            size = os.path.getsize(file)
            if size != want["bytes"]:
                raise CheckpointError(f"{file} has {size} bytes, the manifest says {want['bytes']} (truncated?)")
            digest = _sha256(file)
        except OSError:  # also a file that vanished while read
            raise CheckpointError(f"{file} is missing") from None
        if digest != want["sha256"]:
            raise CheckpointError(f"{file} does not match its SHA-256 in the manifest (corrupted)")
    if STATE not in files:
        raise CheckpointError(f"{mpath} lists no {STATE}")
    return manifest


def latest_checkpoint(run_dir: str) -> str | None:
    """The newest checkpoint folder of ``run_dir`` that verifies, warning about any it skips; ``None`` if none exists.

    Raises :class:`CheckpointError` when checkpoints exist but none verifies, or one is of an earlier version.
    """
    found = _find(run_dir)
    return None if found is None else found[0]


def _find(run_dir: str) -> tuple[str, dict] | None:
    # A writer in another process may rename the folders while they are read (a run being
    # watched): a scan during which any folder was replaced is done again, so that its faults
    # are never reported for a checkpoint that was only moving.
    for _ in range(_RESCANS):
        before = _stamp(run_dir)
        found, faults, error = _scan(run_dir)
        if _stamp(run_dir) == before:
            break
    if error is not None:
        raise error
    if found is None:
        if faults:
            raise CheckpointError(f"no usable checkpoint in {run_dir}: {'; '.join(faults)}")
        return None
    if faults:
        warnings.warn(f"checkpoint: {'; '.join(faults)}; resuming from {found[0]} instead", stacklevel=3)
    return found


def _scan(run_dir: str) -> tuple[tuple[str, dict] | None, list[str], CheckpointError | None]:
    faults = []
    for name in (LATEST, PREVIOUS, _OLD):
        path = os.path.join(run_dir, name)
        if not os.path.isdir(path):
            continue
        try:
            return (path, verify(path)), faults, None
        except CheckpointError as e:
            if name == _OLD or "earlier hacx_torchrl" in str(e):
                return None, faults, e
            faults.append(str(e))
    return None, faults, None


def _stamp(run_dir: str) -> tuple:
    """Which folder each checkpoint name points to now (a rename changes it)."""
    out = []
    for name in (LATEST, PREVIOUS, _OLD):
        try:
            st = os.stat(os.path.join(run_dir, name))
            out.append((st.st_dev, st.st_ino))
        except OSError:
            out.append(None)
    return tuple(out)


def load_checkpoint(trainer: Trainer) -> bool:
    """Restore ``trainer`` from its run folder's newest valid checkpoint; ``False`` if it has none.

    Reads only: the log's later rows are dropped when the trainer next writes.
    """
    found = _find(trainer.run_dir)
    if found is None:
        return False
    path, manifest = found
    try:
        state = torch.load(os.path.join(path, STATE), weights_only=True)
    except Exception as e:  # weights_only refuses anything but tensors and plain values
        raise CheckpointError(f"{path}/{STATE} is not a plain state file ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''})") from None
    buffers = _buffers(trainer)
    if set(manifest["buffers"]) != set(buffers):
        raise CheckpointError(f"{path}: buffers {sorted(manifest['buffers'])}, this run has {sorted(buffers)}")
    try:
        trainer.agent.load_state_dict(state["agent"])
        for lr, sd in zip(trainer.learners, state["learners"], strict=True):
            lr.load_state_dict(sd)
        if trainer.explorer is not None:
            trainer.explorer.load_state_dict(state["explorer"])
            trainer.rnd.load_state_dict(state["rnd"])
        for c, sd in zip(trainer.curiosity, state["curiosity"], strict=True):
            if c is not None:
                c.load_state_dict(sd)
        trainer.collector.load_state_dict(state["collector"])
        for name, rb in buffers.items():
            load_buffer_state_dict(rb, _load_buffer(os.path.join(path, f"buffer_{name}"), manifest["buffers"][name]))
        trainer.load_state_dict(state)
    except (KeyError, ValueError, RuntimeError) as e:
        raise CheckpointError(f"{path} does not fit this run ({type(e).__name__}: {str(e).splitlines()[0]})") from None
    _set_global_rng_state(state["rng"])
    return True


def _load_buffer(folder: str, meta: dict) -> dict:
    n, leaves = int(meta["len"]), {}
    for key, spec in meta["keys"].items():
        arr = np.load(os.path.join(folder, f"{key}.npy"), allow_pickle=False)
        if str(arr.dtype) != spec["dtype"] or list(arr.shape) != spec["shape"] or arr.shape[0] != n:
            raise CheckpointError(f"{folder}/{key}.npy: {arr.dtype} {list(arr.shape)}, the manifest says "
                                  f"{spec['dtype']} {spec['shape']} with {n} rows")
        leaves[key] = torch.from_numpy(arr)
    data = TensorDict(leaves, batch_size=[n]).unflatten_keys(".") if n else None
    return {"data": data, "len": n, "writer": meta["writer"]}


def _set_global_rng_state(rng: dict) -> None:
    torch.set_rng_state(rng["torch"])
    np.random.set_state(legacy_rng_state(rng["numpy"]))
    random.setstate(rng["python"])


def intact(run_dir: str) -> str:
    """Which checkpoint a resume of ``run_dir`` starts from, in words (for a one-line report of a stopped run)."""
    try:
        found = _find(run_dir)
    except CheckpointError as e:
        return str(e)
    if found is None:
        return "no checkpoint yet: --resume starts it again from the start"
    return f"{found[0]} (episode {found[1]['episode']}) is intact: --resume continues from it"


# ----- files -----
def _remove(path: str) -> None:
    """Remove a file, a link (not its target) or a folder; nothing if it is absent."""
    if os.path.islink(path) or os.path.isfile(path):
        os.unlink(path)
    elif os.path.isdir(path):
        shutil.rmtree(path)


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 22), b""):
            h.update(chunk)
    return h.hexdigest()


def _fsync(path: str) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _fsync_dir(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
