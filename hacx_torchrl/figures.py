"""The paper's figures from run folders: learning curves (Fig. 3), RND maps (Fig. 4), a video (Fig. 2)."""

from __future__ import annotations

import glob
import json
import os
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

__all__ = ["load_runs", "plot_learning_curves", "plot_rnd_maps", "render_episode"]


def load_runs(run_dirs: Sequence[str]) -> pd.DataFrame:
    """Evaluation rows of every run, with its ``method``, ``task``, ``walker``, ``seed`` and ``label``.

    ``label`` is the curve a run belongs to: its method, or ``"<method> (<experiment>)"``
    where the same method comes from several experiments (run folders laid out as
    ``<experiment>/<method>/seed_<n>``), e.g. HACx with and without an option.
    """
    frames = []
    for d in run_dirs:
        with open(os.path.join(d, "config.json")) as f:
            cfg = json.load(f)
        df = pd.read_csv(os.path.join(d, "log.csv"))
        df = df[df["kind"] == "eval"].copy()
        for key in ("method", "task", "walker", "seed"):
            df[key] = cfg.get(key)
        df["run"] = d
        df["experiment"] = os.path.basename(os.path.dirname(os.path.dirname(os.path.abspath(d))))
        frames.append(df)
    df = pd.concat(frames, ignore_index=True)
    several = df.groupby("method")["experiment"].transform("nunique") > 1
    df["label"] = df["method"].where(~several, df["method"] + " (" + df["experiment"] + ")")
    return df


def plot_learning_curves(run_dirs: Sequence[str], path: str, x: str = "episode",
                         reference: dict[str, tuple[Sequence[float], Sequence[float]]] | None = None) -> str:
    """Mean +- 1 std over seeds per curve (``load_runs``' label) of the average closest distance and the success rate.

    ``reference``: label -> (episodes, success rates) of published curves (e.g. HAC's own
    log), drawn as dashed lines with markers on the success panel.
    """
    df = load_runs(run_dirs)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for label, g in df.groupby("label"):
        stats = g.groupby(x)[["closest_distance", "success"]].agg(["mean", "std"]).fillna(0.0)
        for ax, col in zip(axes, ("closest_distance", "success")):
            m, s = stats[(col, "mean")], stats[(col, "std")]
            ax.plot(stats.index, m, label=f"{label} (n={g['seed'].nunique()})")
            ax.fill_between(stats.index, m - s, m + s, alpha=0.25)
    for label, (episodes, success) in (reference or {}).items():
        axes[1].plot(episodes, success, "k--o", ms=4, lw=1, label=label)
    task = ", ".join(sorted({f"{w} {t}" for w, t in zip(df["walker"], df["task"])}))
    axes[0].set(xlabel=x, ylabel="avg closest distance to goal", title=task)
    axes[1].set(xlabel=x, ylabel="test success rate", ylim=(-0.02, 1.02))
    # the curves' legend below both panels, where long labels ("method (experiment)") hide no curve
    handles, labels = axes[0].get_legend_handles_labels()
    rows = (len(labels) + 1) // 2
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize="small", frameon=False)
    if reference:
        axes[1].legend()
    fig.tight_layout(rect=(0, 0.06 * rows, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_rnd_maps(run_dir: str, path: str, phases: int | Sequence[int] = 4) -> str | None:
    """Per curriculum phase: the RND goal map at its start and the states visited during it.

    ``phases``: the first ``phases`` phases (the paper's Fig. 4 shows four), or the phase
    indices to draw; indices the run has no map for are skipped.
    """
    files = sorted(glob.glob(os.path.join(run_dir, "maps", "phase_*.npz")), key=lambda p: int(p.split("_")[-1][:-4]))
    if isinstance(phases, int):
        files = files[:phases]
    else:
        files = [f for f in files if int(f.split("_")[-1][:-4]) in set(phases)]
    if not files:
        return None
    fig, axes = plt.subplots(len(files), 2, figsize=(6, 3 * len(files)), squeeze=False)
    for row, f in zip(axes, files):
        z = np.load(f)
        res, low = float(z["resolution"]), z["low"]
        n = z["goal_map"].shape
        extent = (low[0], low[0] + res * n[0], low[1], low[1] + res * n[1])
        k = int(f.split("_")[-1][:-4])
        at = f" (ep. {int(z['episode'])})" if "episode" in z else ""
        row[0].imshow(z["goal_map"].T, origin="lower", extent=extent, cmap="Blues", vmin=0, vmax=1)
        row[0].set_title(f"phase {k}{at}: RND goals (new)", fontsize=9)
        row[1].imshow((z["visits"] > 0).T, origin="lower", extent=extent, cmap="Blues", vmin=0, vmax=1)
        row[1].set_title(f"phase {k}: states visited", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def render_episode(collector, path: str, *, size: int = 240, camera: str = "top", fps: int = 20, stride: int = 1) -> str:
    """A greedy test episode as a GIF, each level's current subgoal drawn as a marker.

    ``collector`` is a :class:`~hacx_torchrl.HierarchicalCollector` over a ``hacx_envs``
    task (markers: ``task.set_markers``).
    """
    from PIL import Image

    env = collector.goal_env.base_env
    frames = []

    def on_step(col) -> None:
        if col._steps % stride:
            return
        # row i of _subgoals is level i's current goal; markers go top level first
        env.task.set_markers(env.physics, goal=col._end_goal, subgoals=list(col._subgoals[::-1]))
        frames.append(Image.fromarray(env.physics.render(size, size, camera_id=camera)))

    collector.on_step = on_step
    try:
        collector.evaluate(1)
    finally:
        collector.on_step = None
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return path
