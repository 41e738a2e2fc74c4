"""The recipes' --learn-processes default: a second learner process where this process may use a second CPU."""

from __future__ import annotations

import os

import pytest
import torch

from hacx_torchrl import experiment

TINY = ["--walker", "point", "--method", "hac", "--levels", "2", "--horizon", "5", "--eval-every", "2",
        "--test-episodes", "1", "--batch-size", "16", "--updates", "2", "--no-progress"]


class _Built(Exception):
    """Raised by the stand-in build_run: the run's trainer options are known, nothing trains."""


def _learn_processes(monkeypatch, argv) -> int:
    """The learn_processes ``main`` gives the run's trainer for ``argv``."""
    seen = {}

    def build_run(config, run_dir, **kw):
        seen.update(kw)
        raise _Built

    monkeypatch.setattr(experiment, "build_run", build_run)
    with pytest.raises(_Built):
        experiment.main("reacher", argv)
    return seen["learn_processes"]


@pytest.mark.parametrize("cpus, argv, count", [
    ({0}, [], 1),  # one CPU (a pinned sweep trial, taskset -c 0): a second process would only share it
    ({0, 1}, [], 2),
    ({0, 1, 2, 3}, [], 2),
    ({0, 1}, ["--learn-threads", "2"], 1),  # threads and a second process do not combine
    ({0, 1}, ["--device", "cuda"], 1),  # the second process works on CPU shared memory
    ({0, 1}, ["--learn-processes", "1"], 1),  # given: kept (a sweep trial of 1 CPU)
    ({0}, ["--learn-processes", "2"], 2),
])
def test_the_default_follows_the_cpus_this_process_may_use(monkeypatch, tmp_path, cpus, argv, count):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(cpus))
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)  # only configs_from_args asks; nothing runs
    assert _learn_processes(monkeypatch, [*TINY, *argv, "--out", str(tmp_path / "run")]) == count


def test_a_run_made_with_one_learner_process_resumes_with_the_default(monkeypatch, tmp_path):
    # bit-identical either way (tests/hacx_torchrl/test_trainer.py), so not in config.json and not refused
    run = str(tmp_path / "run")
    experiment.main("reacher", [*TINY, "--episodes", "2", "--checkpoint-every", "1", "--learn-processes", "1",
                                "--out", run])
    assert "learn_processes" not in open(os.path.join(run, "config.json")).read()
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    assert _learn_processes(monkeypatch, [*TINY, "--episodes", "4", "--out", run, "--resume"]) == 2
