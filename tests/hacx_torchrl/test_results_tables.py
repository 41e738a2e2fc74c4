"""The results tables of README.md and docs/results.md are what the committed logs give (issue 44).

``python -m hacx_torchrl.results --tables docs/results/tables.toml --write`` regenerates them; this
test fails when a committed table differs from the logs. Pure pandas over CSVs: seconds.
"""

import json
import os
import textwrap

import pandas as pd
import pytest

from hacx_torchrl import results

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SPEC = os.path.join(ROOT, "docs", "results", "tables.toml")


def test_committed_tables_match_the_logs():
    changed = results.sync(SPEC, write=False)
    assert not changed, (f"results tables in {changed} differ from docs/results/runs: run "
                         f"`python -m hacx_torchrl.results --tables docs/results/tables.toml --write`")


def _run(folder, seed, evals, cells, train_rows, **cfg):
    """A run folder: ``evals`` as (episode, success, closest), ``train_rows`` training rows."""
    os.makedirs(folder)
    with open(os.path.join(folder, "config.json"), "w") as f:
        json.dump({"method": "hac", "walker": "point", "task": "four_rooms", "seed": seed, "levels": 4,
                   "batch_size": 1024, **cfg}, f)
    rows = [{"episode": e, "kind": "eval", "success": s, "closest_distance": c} for e, s, c in evals]
    rows += [{"episode": e, "kind": "train", "success": 0.0, "closest_distance": 9.0, "visited_cells": cells - train_rows + e + 1}
             for e in range(train_rows)]
    pd.DataFrame(rows).sort_values(["episode", "kind"]).to_csv(os.path.join(folder, "log.csv"), index=False)


@pytest.fixture
def tiny(tmp_path):
    """Two seeds with a 4-episode budget; seed 1 stopped after 3 training rows."""
    runs = tmp_path / "runs" / "exp" / "hac"
    _run(str(runs / "seed_0"), 0, [(0, 0.0, 5.0), (2, 0.6, 1.0), (4, 0.4, 2.0)], cells=10, train_rows=4, batch_size=256)
    _run(str(runs / "seed_1"), 1, [(0, 0.0, 5.0), (2, 0.2, 3.0)], cells=20, train_rows=3, batch_size=256)
    (tmp_path / "tables.toml").write_text(textwrap.dedent("""
        root = "runs"
        files = ["doc.md"]
        [reference]
        levels = 4
        batch_size = 1024
        [groups.g]
        runs = "exp/hac"
        seeds = [0, 1]
        budget = 4
        [tables.main]
        caption = "Tiny."
        [[tables.main.rows]]
        label = "HAC"
        group = "g"
        [tables.claim]
        kind = "text"
        columns = ["claim", "result"]
        rows = [{claim = "it learns", result = "{g.success@2} at 2, {g.reach50_count} seeds, {g.nonzero}"}]
        """))
    (tmp_path / "doc.md").write_text("# doc\n<!-- table:main -->\nold\n<!-- /table:main -->\ntext\n"
                                     "<!-- table:claim -->\n<!-- /table:claim -->\n")
    return tmp_path


def test_hand_derived_numbers_of_a_tiny_run_folder(tiny):
    spec, base = results.load_spec(str(tiny / "tables.toml"))
    tables = results.render_all(spec, base)
    row = tables["main"].splitlines()[-1].split(" | ")
    # final success 0.4 and 0.2: mean 0.30, population std 0.10 (the sample std would be 0.14);
    # closest 2.0 and 3.0; best 0.6 and 0.2; cells at the last training row 10 and 20.
    assert row == ["| HAC", "2", "4; truncated: seed 1: 3/4 (last evaluation 2)", "0.30 ± 0.10", "2.50 ± 0.50",
                   "0.40 ± 0.20", "15 ± 5", "1 of 2 (seed 0 at 2)", "none |"]
    assert "population std, ddof = 0" in tables["main"]
    assert "Settings every row has and the paper does not: `--batch-size 256`." in tables["main"]
    assert tables["claim"].splitlines()[-1] == "| it learns | 0.40 at 2, 1 of 2 seeds, seed 0: 0.60 at 2, 0.40 at 4; seed 1: 0.20 at 2 |"


def test_write_then_check(tiny):
    spec = str(tiny / "tables.toml")
    assert results.main(["--tables", spec, "--check"]) == 1
    assert results.main(["--tables", spec, "--write"]) == 0
    text = (tiny / "doc.md").read_text()
    assert "old" not in text and text.endswith("text\n<!-- table:claim -->\n| claim | result |\n|---|---|\n"
                                               "| it learns | 0.40 at 2, 1 of 2 seeds, seed 0: 0.60 at 2, 0.40 at 4; "
                                               "seed 1: 0.20 at 2 |\n<!-- /table:claim -->\n")
    assert results.main(["--tables", spec, "--check"]) == 0
    (tiny / "doc.md").write_text(text.replace("0.30 ± 0.10", "0.30 ± 0.14"))
    assert results.main(["--tables", spec, "--check"]) == 1


def test_a_marker_without_a_table_is_an_error(tiny, capsys):
    (tiny / "doc.md").write_text((tiny / "doc.md").read_text() + "<!-- table:nope -->\n<!-- /table:nope -->\n")
    assert results.main(["--tables", str(tiny / "tables.toml"), "--check"]) == 2
    assert "nope" in capsys.readouterr().err


def test_first_training_episode_near_the_goal_and_mean_success_over_evaluations(tmp_path):
    folder = str(tmp_path / "seed_0")
    _run(folder, 0, [(0, 0.0, 5.0), (2, 0.6, 1.0), (4, 0.3, 2.0)], cells=10, train_rows=4)
    log = pd.read_csv(os.path.join(folder, "log.csv"))
    log.loc[(log["kind"] == "train") & (log["episode"] == 2), "closest_distance"] = 1.0  # within 1 m: counts
    log.loc[(log["kind"] == "train") & (log["episode"] == 1), "closest_distance"] = 1.01
    log.to_csv(os.path.join(folder, "log.csv"), index=False)
    rec = results.seed_record(folder, budget=4)
    assert rec["first_near"] == 2
    assert rec["eval_mean"] == pytest.approx(0.45)  # (0.6 + 0.3) / 2: the evaluation at 0 is left out
    _run(str(tmp_path / "seed_1"), 1, [(0, 0.0, 5.0)], cells=3, train_rows=2)
    assert results.seed_record(str(tmp_path / "seed_1"))["first_near"] is None
