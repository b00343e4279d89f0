"""workcell.grasping.plots: the chapter's figures as PNG files (matplotlib, no display needed).

    confusion_figure(confusion, categories, path)        # Fig. 6.7: rows true, columns predicted
    transfer_figure(template, registration, moved, cloud, path, title)   # Fig. 6.1: source with its
        grasps, the template warped onto the target, the target with the transferred grasps

Grasps are drawn as the pads' closing segment (along the grasp axis, 48 mm) and a short approach
arrow, seen from above (x, y of base_link), the way the stereo camera looks at the table.
"""
import numpy as np

from workcell.files import save_figure

from .objects import GRIPPER_MAX_WIDTH


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def confusion_figure(confusion, categories, path, title="Classification (rows: true, columns: predicted)"):
    """A confusion matrix with counts and row percentages, like Fig. 6.7."""
    plt = _pyplot()
    confusion = np.asarray(confusion)
    if confusion.shape != (len(categories), len(categories)):
        raise ValueError(f"confusion: shape {confusion.shape} for {len(categories)} categories")
    rows = np.maximum(confusion.sum(axis=1, keepdims=True), 1)
    share = confusion / rows
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0)
    for i in range(len(categories)):
        for j in range(len(categories)):
            if confusion[i, j]:
                ax.text(j, i, f"{confusion[i, j]}\n{share[i, j] * 100:.0f} %", ha="center", va="center",
                        color="white" if share[i, j] > 0.5 else "black", fontsize=8)
    ax.set_xticks(range(len(categories)), categories, rotation=30, ha="right")
    ax.set_yticks(range(len(categories)), categories)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    total = int(confusion.sum())
    ax.set_title(f"{title}\naccuracy {np.trace(confusion)}/{total} = {np.trace(confusion) / max(total, 1) * 100:.1f} %",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def _draw_grasps(ax, grasps, colour):
    for g in grasps:
        t, R = np.asarray(g.position), np.asarray(g.rotation)
        a = t - R[:, 1] * GRIPPER_MAX_WIDTH / 2
        b = t + R[:, 1] * GRIPPER_MAX_WIDTH / 2
        ax.plot([a[0], b[0]], [a[1], b[1]], "-", color=colour, lw=2)
        ax.plot(t[0], t[1], "o", color=colour, ms=4)
        ax.annotate(g.name, (t[0], t[1]), fontsize=6, color=colour, xytext=(3, 3), textcoords="offset points")


def transfer_figure(template, registration, moved, cloud, path, title=""):
    """Fig. 6.1's panels: the source cloud with its demonstrated grasps, the warped template over
    the target, the target with the transferred grasps (moved: objects.Grasp list)."""
    plt = _pyplot()
    warped = registration.transformed_source
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2))
    panels = [("source and its grasps", registration.source_, None, template.grasps),  # the view registered
              ("template warped onto the target (CPD)", cloud, warped, []),
              ("target and the transferred grasps", cloud, None, moved)]
    for ax, (name, points, overlay, grasps) in zip(axes, panels):
        ax.scatter(points[:, 0], points[:, 1], s=2, c="0.55")
        if overlay is not None:
            ax.scatter(overlay[:, 0], overlay[:, 1], s=2, c="tab:red")
        _draw_grasps(ax, grasps, "tab:blue")
        ax.set_title(name, fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
