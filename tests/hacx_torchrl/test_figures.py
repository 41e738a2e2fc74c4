"""Figures: RND phase maps from a run folder, and a GIF with subgoal markers."""

from __future__ import annotations

import os

import numpy as np
import pytest

import hacx_envs
from hacx_torchrl import GoalEnv, HierarchicalCollector, Hierarchy, preset
from hacx_torchrl.figures import plot_rnd_maps, render_episode


def test_plot_rnd_maps(tmp_path):
    (tmp_path / "maps").mkdir()
    for k in range(3):
        np.savez(tmp_path / "maps" / f"phase_{k}.npz", goal_map=np.eye(8, dtype=bool), visits=np.ones((8, 8)),
                 low=np.array([-4.0, -4.0]), resolution=1.0, episode=k)
    out = plot_rnd_maps(str(tmp_path), str(tmp_path / "maps.png"))
    assert out and os.path.getsize(out) > 1000
    assert plot_rnd_maps(str(tmp_path / "none"), str(tmp_path / "x.png")) is None
    assert plot_rnd_maps(str(tmp_path), str(tmp_path / "some.png"), phases=[0, 2, 7])  # 7: no map, skipped
    assert plot_rnd_maps(str(tmp_path), str(tmp_path / "y.png"), phases=[5, 6]) is None


def test_plot_rnd_maps_draws_the_phases_asked_for(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    (tmp_path / "maps").mkdir()
    for k in (0, 1, 2, 10):
        np.savez(tmp_path / "maps" / f"phase_{k}.npz", goal_map=np.eye(4, dtype=bool), visits=np.ones((4, 4)),
                 low=np.array([0.0, 0.0]), resolution=1.0, episode=20 * k)
    titles = []
    monkeypatch.setattr(plt.Figure, "savefig", lambda fig, *a, **k: titles.extend(ax.get_title() for ax in fig.axes))
    plot_rnd_maps(str(tmp_path), str(tmp_path / "a.png"), phases=2)
    assert titles[::2] == ["phase 0 (ep. 0): RND goals (new)", "phase 1 (ep. 20): RND goals (new)"]
    titles.clear()
    plot_rnd_maps(str(tmp_path), str(tmp_path / "b.png"), phases=[10, 2])
    assert titles[::2] == ["phase 2 (ep. 40): RND goals (new)", "phase 10 (ep. 200): RND goals (new)"]  # numeric order


def test_render_episode_gif_shows_markers(tmp_path):
    if os.environ.get("MUJOCO_GL") not in ("egl", "osmesa"):
        pytest.skip("headless rendering needs MUJOCO_GL=egl or osmesa (set by the Makefile)")
    from PIL import Image

    env = GoalEnv(hacx_envs.load("point", "reacher", task_kwargs={"random": 0, "max_actions": 12}))
    col = HierarchicalCollector(env, Hierarchy(preset("hac", levels=3, horizon=2), env.hierarchy_spec), frames_per_batch=1)
    path = render_episode(col, str(tmp_path / "ep.gif"), size=64, stride=3)
    gif = Image.open(path)
    assert gif.n_frames == 4  # 12 actions, every 3rd
    assert np.asarray(gif.convert("RGB")).std() > 1  # not blank
    assert col.on_step is None


def test_plot_learning_curves_overlays_a_published_curve(tmp_path):
    import json

    import pandas as pd

    from hacx_torchrl.figures import plot_learning_curves

    dirs = []
    for seed in (0, 1):
        d = tmp_path / f"seed_{seed}"
        d.mkdir()
        (d / "config.json").write_text(json.dumps({"method": "hac", "task": "four_rooms", "walker": "ant", "seed": seed}))
        pd.DataFrame({"episode": [0, 100, 100], "kind": ["eval", "train", "eval"], "success": [0.0, 0.0, 0.2 + seed / 10],
                      "closest_distance": [9.0, 8.0, 5.0]}).to_csv(d / "log.csv", index=False)
        dirs.append(str(d))
    plain = plot_learning_curves(dirs, str(tmp_path / "plain.png"))
    ref = plot_learning_curves(dirs, str(tmp_path / "ref.png"), reference={"HAC's log": ([0, 100], [0.0, 0.5])})
    assert os.path.getsize(plain) > 1000 and open(plain, "rb").read() != open(ref, "rb").read()


def test_load_runs_labels_a_method_by_experiment_only_where_it_comes_from_several(tmp_path):
    import json

    import pandas as pd

    from hacx_torchrl.figures import load_runs

    def run(experiment, method, seed):
        d = tmp_path / experiment / method / f"seed_{seed}"
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"method": method, "task": "spiral_maze", "walker": "point", "seed": seed}))
        pd.DataFrame({"episode": [0], "kind": ["eval"], "success": [0.0], "closest_distance": [9.0]}).to_csv(d / "log.csv")
        return str(d)

    dirs = [run("spiral", "hac", 0), run("spiral", "hacx", 0), run("spiral_linear", "hacx", 0), run("spiral_linear", "hacx", 1)]
    labels = load_runs(dirs).groupby("run")["label"].first()
    assert [labels[d] for d in dirs] == ["hac", "hacx (spiral)", "hacx (spiral_linear)", "hacx (spiral_linear)"]
    assert set(load_runs(dirs[:2])["label"]) == {"hac", "hacx"}  # one experiment per method: plain method names
