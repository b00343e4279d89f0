"""Figures of the skill learning process (thesis Figs. 5.10-5.13a), drawn from a learning result
(workcell.learning.pipeline): `tools/workcell learn` writes them next to the model. docs/learning.md.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from workcell.files import save_figure

from . import pipeline
from .skill_model import SkillModel


def figure_path(model_file: Path, suffix: str) -> Path:
    """Where a figure of the model goes: beside it, `<model name>-<suffix>.png`."""
    stem = model_file.name.split(".")[0]
    return model_file.with_name(f"{stem}-{suffix}.png")


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_synchronisation(result, path: Path, count: int = 5):
    """Fig. 5.10: five demonstrations before (a) and after (b) synchronisation."""
    plt = _pyplot()
    shown = list(range(min(count, len(result.demonstrations))))
    channels = [(2, "TCP z (m)", 1.0), (5, "tool axis angle to z (deg)", 180 / np.pi), (8, "contact force z (N)", 1.0)]
    fig, axes = plt.subplots(len(channels), 2, figsize=(11, 7.5), sharex="col")
    for k in shown:
        demo = result.demonstrations[k]
        raw, aligned = demo.sync_channels(), result.sync.aligned[k]
        for row, (c, label, scale) in enumerate(channels):
            axes[row, 0].plot(demo.times, scale * raw[:, c], lw=1, label=demo.name)
            axes[row, 1].plot(result.demonstrations[result.sync.reference].times, scale * aligned[:, c], lw=1)
            axes[row, 0].set_ylabel(label)
    axes[0, 0].set_title("(a) demonstrations")
    axes[0, 1].set_title(f"(b) synchronised onto {result.demonstrations[result.sync.reference].name} (DTW)")
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("reference time (s)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_decomposition(result, path: Path):
    """Fig. 5.11: a demonstration the SVM decomposed, its actions shaded, the ground truth dashed."""
    plt = _pyplot()
    k = result.predicted[0] if result.predicted else 0
    demo = result.demonstrations[k]
    x = demo.sync_channels()
    bounds = np.concatenate([[0], result.splits[k], [len(demo) - 1]])
    colours = ["#dde8f5", "#f8e3c8", "#dcefd9", "#eeeeee"]
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for ax, (c, label, scale) in zip(axes, [(2, "TCP z (m)", 1.0), (5, "tool axis angle to z (deg)", 180 / np.pi),
                                            (8, "contact force z (N)", 1.0)]):
        for i, name in enumerate(pipeline.INSERTION_ACTIONS):
            ax.axvspan(demo.times[bounds[i]], demo.times[bounds[i + 1]], color=colours[i], label=name)
        ax.plot(demo.times, scale * x[:, c], "k", lw=1)
        if demo.phase_starts is not None:
            for t in demo.phase_starts[1:]:
                ax.axvline(t, color="r", ls="--", lw=1)
        ax.set_ylabel(label)
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[0].set_title(f"{demo.name}: actions found by the SVM and Algorithm 1 (shaded); ground truth dashed")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_regression(result, path: Path):
    """Fig. 5.12: an insert segment as query: the demonstrated corrective velocity (red dashed)
    and the skill model's (blue)."""
    plt = _pyplot()
    k = result.predicted[0] if result.predicted else 0
    X, Y = pipeline.skill_samples(result.demonstrations[k], result.splits[k])
    Yhat = result.skill.predict(X)
    t = np.arange(len(X)) / result.demonstrations[k].rate
    fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    for i, name in enumerate(pipeline.TWIST_NAMES):
        ax = axes[i % 3, i // 3]
        ax.plot(t, Y[:, i], "r--", lw=1, label="demonstration")
        ax.plot(t, Yhat[:, i], "b", lw=1.2, label="skill model (GMR)")
        ax.set_ylabel(f"{name} ({'m/s' if i < 3 else 'rad/s'})")
    axes[0, 0].legend(fontsize=8)
    axes[0, 0].set_title(f"{result.demonstrations[k].name}, insert segment as query")
    for ax in axes[-1]:
        ax.set_xlabel("time in the segment (s)")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def force_map(model: SkillModel, x_range, y_range, step: float = 0.002):
    xs = np.arange(x_range[0], x_range[1] + 1e-9, step)
    ys = np.arange(y_range[0], y_range[1] + 1e-9, step)
    X, Y = np.meshgrid(xs, ys)
    F = model.predict(np.column_stack([X.ravel(), Y.ravel()]))[:, 0].reshape(X.shape)
    return xs, ys, F


def plot_force_map(result, path: Path):
    """Fig. 5.13a: the pressing force the grinding model gives over the plate."""
    plt = _pyplot()
    lo, hi = result.inputs.min(axis=0), result.inputs.max(axis=0)
    xs, ys, F = force_map(result.model, (lo[0], hi[0]), (lo[1], hi[1]))
    fig, ax = plt.subplots(figsize=(8, 5.5))
    image = ax.pcolormesh(xs, ys, F, shading="auto", cmap="viridis")
    fig.colorbar(image, ax=ax, label="pressing force reference (N)")
    ax.plot([lo[0], hi[0]], [lo[1], hi[1]], "w--", lw=1, label="diagonal (Fig. 5.13b)")
    ax.set_xlabel("x (m, base_link)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.set_title(f"grinding skill: force over the plate ({result.model.num_components} components)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
