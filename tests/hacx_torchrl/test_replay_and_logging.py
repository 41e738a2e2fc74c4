"""Replay sizes as HAC's formula; the CSV logger's tidy file."""

from __future__ import annotations

import json
import os

import pytest

import hacx_envs
from hacx_torchrl import CSVLogger, Hierarchy, hac_buffer_size, make_replay_buffers, preset


def test_hac_buffer_sizes():
    assert [hac_buffer_size(i, [10, 10, 10]) for i in range(3)] == [1_500_000, 165_000, 16_500]
    assert [hac_buffer_size(i, [23, 23]) for i in range(2)] == [793_500, 38_000]
    assert [hac_buffer_size(i, [27, 27]) for i in range(2)] == [1_093_500, 45_000]


def test_make_replay_buffers_caps_and_errors():
    spec = hacx_envs.load("point", "reacher").task.hierarchy_spec
    agent = Hierarchy(preset("hac", levels=3), spec)
    assert [rb.storage.max_size for rb in make_replay_buffers(agent, max_size=100_000)] == [100_000, 100_000, 16_500]
    with pytest.raises(ValueError, match="sizes"):
        make_replay_buffers(agent, sizes=[1, 2])


def test_csv_logger_union_of_columns_and_truncate(tmp_path):
    log = CSVLogger(str(tmp_path), config={"method": "hacx", "levels": 4})
    log.log({"episode": 0, "kind": "train", "success": 0.0})
    log.log({"episode": 0, "kind": "eval", "closest_distance": 3.5})
    log.log({"episode": 1, "kind": "train", "success": 1.0})
    df = log.read()
    assert list(df.columns) == ["episode", "kind", "success", "closest_distance"]
    assert df["closest_distance"].isna().tolist() == [True, False, True]
    assert log.rows == 3
    log.truncate(2)
    assert log.read()["episode"].tolist() == [0, 0] and log.rows == 2
    with open(os.path.join(tmp_path, "config.json")) as f:
        assert json.load(f) == {"levels": 4, "method": "hacx"}
    # a new logger on the same folder appends to the same columns
    CSVLogger(str(tmp_path)).log({"episode": 1, "success": 0.5})
    assert CSVLogger(str(tmp_path)).read()["episode"].tolist() == [0, 0, 1]
