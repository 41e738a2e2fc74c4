"""A run's checkpoint: the components' state_dicts, written atomically, verified on load, no pickle.

Layout of ``<run_dir>/checkpoint/`` (the previous one is kept as ``checkpoint.prev/``):

- ``state.pt``: every component's ``state_dict`` (the hierarchy, the learners'
  optimizers, the RND curriculum, CHAC's curiosity, the collector with its env's RNGs,
  the trainer's counters and maps) and the process-wide RNGs: tensors, numbers, strings,
  read back with ``torch.load(weights_only=True)``;
- ``buffer_<name>/<key>.npy``: each replay buffer's filled rows, one array per key, read
  back with ``numpy.load(allow_pickle=False)``;
- ``manifest.json``, written last: the format, each buffer's length and writer cursor, and
  every file's size and SHA-256, checked before anything is loaded; and what the checkpoint
  was made with (``settings``: the run's ``config.json``, each level's H, each buffer's capacity).

A checkpoint is written into ``checkpoint.tmp/`` (files and folder flushed to disk), then
renamed into place, so that a run killed at any instant leaves ``checkpoint/`` or
``checkpoint.prev/`` complete. A latest checkpoint that fails its manifest is skipped for
the previous one with a warning that names the file and the fault; when none verifies,
:class:`CheckpointError` says why in one line. Checkpoints of earlier versions (pickled
replay buffers) are refused, never unpickled.

A checkpoint that verifies is then checked against the run loading it, so that a damaged or
foreign one ends in one line instead of a traceback at the first buffer write or a MuJoCo
error, or a silent resume under other settings: its recorded settings must match the run's
(fields of :data:`RESUMABLE_FIELDS` may differ), every buffer array must have the keys, shapes
and dtypes this run's levels imply, finite floats, levels and transition types from their
sets and actions within the level's bounds, and the networks' weights must be finite. A
checkpoint written before ``settings`` were recorded skips only the settings comparison.

:func:`read_log` reads a run's ``log.csv`` for the tools that inspect a run, refusing a damaged
one in one line (:class:`LogError`).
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
from hacx_torchrl.transition import TransitionType

if TYPE_CHECKING:
    from hacx_torchrl.trainer import Trainer

__all__ = ["CheckpointError", "FORMAT", "LogError", "RESUMABLE_FIELDS", "intact", "latest_checkpoint",
           "load_checkpoint", "read_log", "save_checkpoint", "verify"]

FORMAT = 2  # 1: torchrl's dumps (pickled prefetch queue), no manifest
LATEST, PREVIOUS = "checkpoint", "checkpoint.prev"
_TMP, _TRASH, _OLD = "checkpoint.tmp", "checkpoint.trash", "checkpoint.old"
MANIFEST, STATE = "manifest.json", "state.pt"
_RESCANS = 5  # scans of a run folder whose checkpoints are renamed while read, before its faults count
#: the run-config fields a resumed run may change (a longer budget, other evaluations; layout is a
#: path, its grid is compared); every other field must be what the checkpoint was made with
RESUMABLE_FIELDS = ("episodes", "steps", "eval_every", "test_episodes", "checkpoint_every", "layout")
# how far outside its level's bounds a stored action may lie: float32 rounding of the bounds
# and of projected states (hindsight actions are reached states, not clipped proposals)
_ACTION_SLACK = 1e-3


class CheckpointError(RuntimeError):
    """A run folder's checkpoint cannot be used; the message is one line naming the file and the fault."""


class LogError(ValueError):
    """A run folder's ``log.csv`` cannot be read as a log; the message is one line naming the file and the fault."""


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
                "files": files, "settings": _settings(trainer)}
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
    for ext in trainer.extensions:
        out.update(ext.buffers())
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


def _settings(trainer: Trainer) -> dict:
    """What the checkpoint was made with, compared on load: the run's config (``None`` for a trainer made
    without one), and what its arrays' sizes depend on without showing it (H, the buffers' capacities)."""
    return {"run_config": _run_config(trainer.run_dir), "horizon": [lvl.horizon for lvl in trainer.agent.levels],
            "capacity": {name: rb.storage.max_size for name, rb in _buffers(trainer).items()}}


def _run_config(run_dir: str) -> dict | None:
    # config.json is written before the first row, so before any checkpoint, by the run that holds the folder;
    # none (a trainer made without a run config) or an unreadable one: not compared, never a failed checkpoint
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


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

    Reads only: the log's later rows are dropped when the trainer next writes. A checkpoint that
    does not fit the run (see the module's docstring) raises :class:`CheckpointError`; the trainer
    may then be partly restored, so build a new one.
    """
    found = _find(trainer.run_dir)
    if found is None:
        return False
    path, manifest = found
    _check_settings(path, manifest, trainer)
    try:
        state = torch.load(os.path.join(path, STATE), weights_only=True)
    except Exception as e:  # weights_only refuses anything but tensors and plain values
        raise CheckpointError(f"{path}/{STATE} is not a plain state file ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''})") from None
    _check_weights(path, state)
    buffers = _buffers(trainer)
    if set(manifest["buffers"]) != set(buffers):
        raise CheckpointError(f"{path}: buffers {sorted(manifest['buffers'])}, this run has {sorted(buffers)}")
    specs = _buffer_specs(trainer)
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
            folder = os.path.join(path, f"buffer_{name}")
            load_buffer_state_dict(rb, _load_buffer(folder, manifest["buffers"][name], specs[name]))
        trainer.load_state_dict(state)
    except CheckpointError:
        raise  # already one line naming the file
    except (KeyError, ValueError, RuntimeError) as e:
        raise CheckpointError(f"{path} does not fit this run ({type(e).__name__}: {str(e).splitlines()[0]})") from None
    _set_global_rng_state(state["rng"])
    return True


def _check_settings(path: str, manifest: dict, trainer: Trainer) -> None:
    """Refuse a checkpoint made with other settings than the run's (a config.json edited to match the flags)."""
    saved = manifest.get("settings")
    if saved is None:  # written before settings were recorded: only its arrays can be checked
        return
    now = _settings(trainer)
    old, new = saved.get("run_config"), now["run_config"]
    # fields one side predates are not compared (as the recipes compare config.json with the flags)
    diffs = [f"{k} {old[k]!r} (checkpoint) against {new[k]!r} (this run)" for k in sorted(new or ())
             if old and k in old and k not in RESUMABLE_FIELDS and old[k] != new[k]]
    if not diffs:  # what the run config implies, also for a trainer made without one
        diffs = [f"{what} {saved[key]} (checkpoint) against {now[key]} (this run)"
                 for key, what in (("horizon", "H per level"), ("capacity", "buffer capacities"))
                 if key in saved and saved[key] != now[key]]
    if diffs:
        raise CheckpointError(f"{path} was made with other settings than this run's: {'; '.join(diffs)}; "
                              "resume it with the settings it was made with, or start a new run")


def _check_weights(path: str, state: dict) -> None:
    # non-finite weights act NaN, which MuJoCo stops on many steps later
    for key, value in state["agent"].items():
        if torch.is_tensor(value) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise CheckpointError(f"{path}/{STATE}: the network weights {key} are not finite (NaN or inf)")


_F32, _I64 = "float32", "int64"
_TYPES = sorted(int(t) for t in TransitionType)
assert _TYPES == list(range(len(_TYPES)))  # _check_array tests them as a range


def _buffer_specs(trainer: Trainer) -> dict[str, dict]:
    """Per buffer, what its arrays must be: ``keys``, ``(trailing shape, dtype)`` per key (``None``: any
    keys, finite values), the level its rows are tagged with, its action bounds, and what it holds, in words.

    The keys are what the collector stores per level (``_Store.pop_tensordict``) and pi_e's judged
    reward (``explore_reward="stored"``), plus torchrl's ``index``; a variant's buffer
    (``Extension.buffers``) is checked for finite values only.
    """
    levels, top = trainer.agent.levels, len(trainer.agent.levels) - 1

    def rows(i: int, what: str) -> dict:
        lvl = levels[i]
        s, g, a = (lvl.obs_dim,), (lvl.goal_dim,), (lvl.action_dim,)
        keys = {"observation": (s, _F32), "goal": (g, _F32), "action": (a, _F32), "episode": ((), _I64),
                "index": ((), _I64), "level": ((), _I64), "transition_type": ((), _I64),
                "next.observation": (s, _F32), "next.goal": (g, _F32), "next.achieved_goal": (g, _F32),
                "next.reward": ((1,), _F32), "next.no_bootstrap": ((1,), "bool")}
        return {"keys": keys, "level": i, "low": lvl.action_low.cpu().numpy(),
                "high": lvl.action_high.cpu().numpy(), "what": what}

    specs = {}
    for name in _buffers(trainer):
        if name.isdigit():
            specs[name] = rows(int(name), f"level {name}'s rows")
        elif name == "explore":
            specs[name] = rows(top, f"pi_e's rows (level {top})")
            if trainer.config.explore_reward == "stored":  # judged as stored (Trainer.store)
                out = trainer.rnd.out_keys[0]
                specs[name]["keys"][".".join(out) if isinstance(out, tuple) else out] = ((1,), _F32)
        else:
            specs[name] = {"keys": None, "what": f"the {name} buffer's rows"}
    return specs


def _load_buffer(folder: str, meta: dict, spec: dict) -> dict:
    n, leaves = int(meta["len"]), {}
    if n and spec["keys"] is not None and set(meta["keys"]) != set(spec["keys"]):
        missing, extra = sorted(set(spec["keys"]) - set(meta["keys"])), sorted(set(meta["keys"]) - set(spec["keys"]))
        raise CheckpointError(f"{folder}: keys {sorted(meta['keys'])}; this run's {spec['what']} have "
                              f"{sorted(spec['keys'])} (missing {missing}, unexpected {extra})")
    for key, want in meta["keys"].items():
        file = os.path.join(folder, f"{key}.npy")
        arr = np.load(file, allow_pickle=False)
        if str(arr.dtype) != want["dtype"] or list(arr.shape) != want["shape"] or arr.shape[0] != n:
            raise CheckpointError(f"{file}: {arr.dtype} {list(arr.shape)}, the manifest says "
                                  f"{want['dtype']} {want['shape']} with {n} rows")
        _check_array(file, arr, key, spec)
        leaves[key] = torch.from_numpy(arr)
    data = TensorDict(leaves, batch_size=[n]).unflatten_keys(".") if n else None
    return {"data": data, "len": n, "writer": meta["writer"]}


def _check_array(file: str, arr: np.ndarray, key: str, spec: dict) -> None:
    """Refuse an array this run cannot use, in one line naming it and what was expected.

    Cheap: the array's min and max (NaN and inf show in them), one comparison per value for
    actions; the row at fault is sought only once there is one.
    """
    tail, dtype = spec["keys"][key] if spec["keys"] is not None else (arr.shape[1:], str(arr.dtype))
    if str(arr.dtype) != dtype or arr.shape[1:] != tail:
        shape = ", ".join(["rows", *map(str, tail)])
        raise CheckpointError(f"{file}: {arr.dtype} {list(arr.shape)}; this run's {spec['what']} hold {dtype} [{shape}]")
    if not len(arr):
        return
    # min and max over all columns: NaN and inf show in them (per column is ~30x slower on a (rows, 2) array)
    if arr.dtype.kind == "f" and not (np.isfinite(arr.min()) and np.isfinite(arr.max())):
        bad = ~np.isfinite(arr)
        raise CheckpointError(f"{file}: {int(bad.sum())} values are NaN or inf (the first in row "
                              f"{_first_row(bad)}); this run's {spec['what']} hold finite numbers")
    if key == "level" and spec.get("level") is not None and not arr.min() == arr.max() == spec["level"]:
        bad = arr != spec["level"]
        raise CheckpointError(f"{file}: level {int(arr[bad][0])} in row {_first_row(bad)}; this buffer holds "
                              f"{spec['what']}, tagged {spec['level']}")
    if key == "transition_type" and (arr.min() < _TYPES[0] or arr.max() > _TYPES[-1]):  # the types: 0..n-1
        bad = (arr < _TYPES[0]) | (arr > _TYPES[-1])
        raise CheckpointError(f"{file}: transition type {int(arr[bad][0])} in row {_first_row(bad)}; the types "
                              f"are {', '.join(f'{int(t)} ({t.name})' for t in TransitionType)}")
    if key == "action" and "low" in spec:
        low, high = spec["low"], spec["high"]
        slack = _ACTION_SLACK * (high - low)
        bad = (arr < low - slack) | (arr > high + slack)
        if bad.any():
            row = _first_row(bad)
            raise CheckpointError(f"{file}: row {row}, {arr[row].tolist()}, lies outside the action bounds of "
                                  f"{spec['what']}, {low.tolist()} to {high.tolist()}")


def _first_row(bad: np.ndarray) -> int:
    return int(np.argmax(bad.reshape(len(bad), -1).any(axis=1)))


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


# ----- the log, as the inspection tools read it -----
LOG_COLUMNS = ("episode", "kind", "total_steps", "success", "closest_distance")  # in every log, from its first row


def read_log(path: str, columns: tuple[str, ...] = LOG_COLUMNS):
    """``log.csv`` at ``path`` as a DataFrame once it is a whole log with ``columns``; :class:`LogError` otherwise.

    pandas alone would read a cut last line as a row of NaN, and raise a ParserError or a
    UnicodeDecodeError on a damaged file; here the file must be text ending with a line end (the
    logger writes whole lines), no line may have more fields than the header, ``kind`` must be
    ``train`` or ``eval`` and the other ``columns`` numbers.
    """
    import csv
    import io

    import pandas as pd

    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise LogError(f"{path} is missing") from None
    except OSError as e:
        raise LogError(f"{path} cannot be read ({e.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise LogError(f"{path} is not a text file (no UTF-8 at byte {e.start}): not a log this project wrote") from None
    if "\x00" in text:  # valid UTF-8, and csv reads it, but no log holds one
        raise LogError(f"{path} holds NUL bytes: a binary file, not a log this project wrote")
    if not text.strip():
        raise LogError(f"{path} is empty (no header, no rows)")
    if not text.endswith("\n"):
        raise LogError(f"{path}: its last line is cut short (no line end): a truncated file, or one being "
                       "written as it was read (then try again)")
    try:
        lines = list(csv.reader(io.StringIO(text)))
    except csv.Error as e:
        raise LogError(f"{path} is not a CSV text file ({e})") from None
    header = lines[0]
    for n, fields in enumerate(lines[1:], start=2):
        # fewer fields read as empty ones, as the logger writes a row's absent columns; more have no column
        if len(fields) > len(header):
            raise LogError(f"{path}: line {n} has {len(fields)} fields, its header {len(header)} (a damaged file)")
    missing = [c for c in columns if c not in header]
    if missing:
        raise LogError(f"{path}: no column {', '.join(missing)} (its header: {', '.join(header)})")
    df = pd.read_csv(io.StringIO(text))
    if "kind" in columns and not df["kind"].isin(["train", "eval"]).all():
        n = int(np.argmax(~df["kind"].isin(["train", "eval"]).to_numpy()))
        raise LogError(f"{path}: line {n + 2} has kind {df['kind'].iloc[n]!r}, not train or eval")
    for c in columns:
        if c == "kind":
            continue
        bad = (pd.to_numeric(df[c], errors="coerce").isna() & df[c].notna()).to_numpy()  # empty fields are NaN
        if bad.any():
            n = int(np.argmax(bad))
            raise LogError(f"{path}: column {c} holds {df[c].iloc[n]!r} in line {n + 2}, not a number")
    return df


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
