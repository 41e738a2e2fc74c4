"""config.json files from before an option's removal: the same run loads, any other is refused in one line."""

from __future__ import annotations

import glob
import json
import os

import pytest

from hacx_torchrl.run_config import REMOVED, REMOVED_TAG, ConfigError, RunConfig

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
COMMITTED = sorted(glob.glob(os.path.join(ROOT, "docs", "results", "runs", "*", "*", "seed_*", "config.json")))


def test_every_committed_config_loads_or_is_refused_naming_the_removed_setting_and_its_tag():
    assert len(COMMITTED) > 100  # the record is there
    refused = []
    for path in COMMITTED:
        try:
            RunConfig.load(path)
        except ConfigError as e:
            msg = str(e)
            assert "\n" not in msg and msg.startswith(f"{path}: --") and e.field in REMOVED, msg
            assert msg.endswith(f"git checkout {REMOVED[e.field][1]} runs it"), msg
            refused.append(e.field)
    assert {"critic_heads", "action_l2", "route_sight"} <= set(refused)  # the removed options' own runs
    with open(next(p for p in COMMITTED if '"test_shrink"' in open(p).read())) as f:
        assert json.load(f)["test_shrink"] == "off"  # dropped: its runs load (above)


def test_a_removed_option_at_its_neutral_value_is_dropped_and_at_another_refused():
    new = RunConfig(task="spiral_maze", walker="point", method="hacx").to_dict()
    assert not set(REMOVED) & set(new)  # a new config.json never holds them
    neutral = {**new, "action_l2": None, "critic_heads": 1, "actor_search": 0, "policy_search": 0,
               "search_target": "actor", "explore_new_share": 0.0, "route_lookahead": 0.0, "route_sight": "off",
               "return_sight": "off", "goal_return_share": 1.0, "test_shrink": "off"}
    assert RunConfig.from_dict(neutral).to_dict() == new  # the same run
    with pytest.raises(ConfigError) as e:
        RunConfig.from_dict({**new, "critic_heads": 2})
    assert str(e.value) == ('--critic-heads 2 was removed (measured not to help, docs/algorithm.md "Removed options"); '
                            f"git checkout {REMOVED_TAG} runs it")
    for name, value, shown in (("route_sight", "on", "on"), ("action_l2", 0.1, "0.1"), ("actor_search", True, "true"),
                               ("test_shrink", "on", "on")):
        with pytest.raises(ConfigError, match=f"^--{name.replace('_', '-')} {shown} was removed .*; git checkout "
                                              f"{REMOVED[name][1]} runs it$"):
            RunConfig.from_dict({**new, name: value})
    assert REMOVED["test_shrink"][1] == "test-shrink-2026-12"


def test_load_names_the_file_of_a_refused_config(tmp_path):
    path = tmp_path / "config.json"
    path.write_text(json.dumps({**RunConfig(task="reacher").to_dict(), "policy_search": 256}))
    with pytest.raises(ConfigError, match=f"^{path}: --policy-search 256 was removed"):
        RunConfig.load(str(path))
