"""A resume checks the checkpoint against the run (issue 44 faults 4 and 5), and the inspection tools refuse a
damaged log.csv: each fault ends in one line and exit 2, with nothing written."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest

from test_bad_input import _exits_2, _script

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


# ----- a damaged log.csv, read by plot.py and diagnose.py -----
LOG_FAULTS = {  # how the log is damaged, what the one line says
    "truncated last line": (lambda t: t[:-30], "its last line is cut short (no line end)"),
    "binary garbage": (b"PK\x03\x04\x14\x00\x08\x08\xff\xfe\x00garbage", "is not a text file (no UTF-8 at byte 8)"),
    "NUL bytes": (b"episode,kind\n\x00\x00\x00\n", "holds NUL bytes: a binary file"),
    "missing columns": (lambda t: "\n".join(ln.split(",", 1)[0] for ln in t.splitlines()) + "\n",
                        "no column kind, total_steps, success, closest_distance (its header: episode)"),
    "empty file": (b"", "is empty (no header, no rows)"),
    "a row of more fields than the header": (lambda t: t + "9,train" + ",1" * 20 + "\n", "has 22 fields, its header 12"),
    "not a number": (lambda t: t.replace("\n0,eval,0,", "\n0,eval,zero,", 1), "column total_steps holds 'zero' in line 2"),
    "unknown kind": (lambda t: t.replace("\n0,eval,", "\n0,test,", 1), "line 2 has kind 'test', not train or eval"),
}


@pytest.mark.parametrize("tool", ["plot.py", "diagnose.py"])
@pytest.mark.parametrize("fault", list(LOG_FAULTS))
def test_a_damaged_log_is_refused_in_one_line_by_the_inspection_tools(folder_digest, h10_run, tmp_path, monkeypatch,
                                                                       capsys, tool, fault):
    """Each used to end in a pandas or Unicode traceback, or to draw or diagnose from NaN rows."""
    damage, message = LOG_FAULTS[fault]
    run = tmp_path / "run"
    shutil.copytree(h10_run, run)
    log = run / "log.csv"
    if isinstance(damage, bytes):
        log.write_bytes(damage)
    else:
        log.write_text(damage(log.read_text()))
    before = folder_digest(run)
    argv = [str(run), "--out", str(tmp_path / "x.png")] if tool == "plot.py" else [str(run), "--samples", "16"]
    line = _exits_2(lambda: _script(monkeypatch, tool, *argv), capsys)
    assert f"{run}/log.csv" in line and message in line, line
    assert folder_digest(run) == before and not list(tmp_path.glob("x*.png"))


@pytest.mark.parametrize("damage, message", [
    (b"{ not json", "is not valid JSON (JSONDecodeError"),
    (b"\xff\xfe\x00binary", "is not valid JSON (UnicodeDecodeError"),
    (b"[1, 2]", "is not a run's config"),
    (b'{"method": "hac"}', "is not a run's config"),
])
def test_a_damaged_config_is_refused_in_one_line_by_plot(folder_digest, h10_run, tmp_path, monkeypatch, capsys,
                                                        damage, message):
    """Each used to end in a JSONDecodeError / UnicodeDecodeError / TypeError traceback from figures.load_runs."""
    run = tmp_path / "run"
    shutil.copytree(h10_run, run)
    (run / "config.json").write_bytes(damage)
    before = folder_digest(run)
    line = _exits_2(lambda: _script(monkeypatch, "plot.py", str(run), "--out", str(tmp_path / "x.png")), capsys)
    assert f"{run}/config.json" in line and message in line, line
    assert folder_digest(run) == before and not list(tmp_path.glob("x*.png"))


@pytest.mark.parametrize("damage, message", [
    (lambda text: text.encode() + b"\xff\xfe garbage\n", "is damaged (not UTF-8 text)"),
    (lambda text: (text + "1,train,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23,24,25,26,27,28,29,30,"
                   "31,32,33,34,35,36,37,38,39,40\n").encode(), "is damaged (a line of more fields than its header)"),
])
def test_a_resume_with_a_damaged_log_is_refused_in_one_line(folder_digest, h10_run, tmp_path, capsys, damage, message):
    """Each used to end in a UnicodeDecodeError or pandas ParserError traceback from experiment._csv_rows."""
    run = tmp_path / "run"
    shutil.copytree(h10_run, run)
    log = run / "log.csv"
    log.write_bytes(damage(log.read_text()))
    before = folder_digest(run)
    line = _exits_2(_resume(run, "--horizon", "10"), capsys)
    assert f"--resume: {run}/log.csv {message}" in line, line
    assert folder_digest(run) == before


def test_a_resume_after_a_cut_last_line_drops_it_and_continues(h10_run, tmp_path):
    # a run killed while appending leaves a cut last line after the checkpoint's rows: the resume keeps the rows
    # the checkpoint counts and goes on
    from hacx_torchrl.experiment import main

    run = tmp_path / "run"
    shutil.copytree(h10_run, run)
    log = run / "log.csv"
    import pandas as pd

    before = pd.read_csv(log)
    log.write_text(log.read_text() + "2,train,99")
    main("reacher", [*TINY, "--episodes", "3", "--out", str(run), "--resume", "--horizon", "10"])
    after = pd.read_csv(log)
    assert log.read_text().endswith("\n") and not (after["total_steps"] == 99).any()
    pd.testing.assert_frame_equal(after.iloc[: len(before)][before.columns], before, check_dtype=False)
    assert after["episode"].tolist()[len(before):] == [2, 3]  # the third training episode, then the final test
