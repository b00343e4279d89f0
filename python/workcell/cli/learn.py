"""`tools/workcell learn`: the skill model from a demonstration set (thesis 5.3, Fig. 5.2).

    python -m workcell.learn insertion|grinding --demos DIR --out MODEL [--reference K]
        [--max-components N] [--publish] [--lcm-url URL] [--skip-bad] [--no-plots] [--no-progress]

Reads DIR/index.yaml and the logs it lists (workcell.demonstration.generate), runs the stages of
workcell.learning.pipeline with a progress bar — insertion: reading, DTW synchronisation onto
demonstration K, the SVM decomposition trained on the labelled demonstrations and applied to the
others (their split points scored against the ground truth), GMM/GMR with BIC on the insert
segments; grinding: reading, GMM/GMR of pressing force over the pad's place on the plate — and
writes MODEL (a skill model file, docs/learning.md) and, next to it, the plots of Figs. 5.10-5.13a.
With --publish the model also goes out on SKILL_MODEL. It prints a summary with the time per stage.

Bad input (a missing, empty, truncated or foreign log, demonstrations of different devices, a
regression that cannot be fitted) stops it with an error naming the file, exit code 1; MODEL is
only written when the model is complete, so a model learned before stays as it was. With
--skip-bad a demonstration that cannot be read is left out (and named) instead.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from workcell.learning import pipeline
from workcell.learning.pipeline import LearnError
from workcell.learning.skill_model import CHANNEL, SkillModel, SkillModelError


class Stages:
    """The progress bar over the stages, and the time each took."""

    def __init__(self, total: int, enabled: bool):
        from tqdm import tqdm
        self.bar = tqdm(total=total, desc="learn", unit="step", disable=not enabled, file=sys.stderr,
                        bar_format="{desc:<40} {bar} {n_fmt}/{total_fmt} [{elapsed}]")
        self.times: dict[str, float] = {}
        self._current, self._since = None, time.monotonic()

    def stage(self, name: str):
        self._close_current()
        self._current, self._since = name, time.monotonic()
        self.bar.set_description_str(name)
        self.bar.update(1)

    def file_done(self):
        self.bar.update(1)

    def _close_current(self):
        if self._current is not None:
            self.times[self._current] = self.times.get(self._current, 0.0) + time.monotonic() - self._since

    def close(self):
        self._close_current()
        self._current = None
        self.bar.close()


def read_set(task: str, folder: Path, stages: Stages, skip_bad: bool):
    """The task's demonstrations of the set, read (DEMO_PHASE only for the labelled ones)."""
    header, entries = pipeline.read_index(folder)
    entries = [e for e in entries if e.task == task]
    if not entries:
        raise LearnError(f"{folder / 'index.yaml'} lists no {task} demonstrations")
    device = pipeline.device_from_scene(pipeline.scene_of(header, task, folder / "index.yaml"))
    demos, skipped = [], []
    stages.stage(f"reading {len(entries)} demonstrations")
    for entry in entries:
        try:
            demos.append(pipeline.read_demonstration(entry, device))
        except LearnError as e:
            if not skip_bad:
                raise
            skipped.append(str(e))
        stages.file_done()
    if not demos:
        raise LearnError(f"no {task} demonstration in {folder} could be read")
    return demos, skipped


def next_seq(out: Path, name: str) -> int:
    """The version of the new model: one more than the model it replaces, if that is the same skill."""
    try:
        old = SkillModel.load(out)
    except SkillModelError:
        return 0
    return old.seq + 1 if old.name == name else 0


def plot_prefix(out: Path) -> Path:
    return out.with_name(out.name.split(".")[0])


# ---- plots ---------------------------------------------------------------------------------------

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
    fig.savefig(path, dpi=110)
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
    fig.savefig(path, dpi=110)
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
    fig.savefig(path, dpi=110)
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
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---- the two tasks ---------------------------------------------------------------------------------

def learn_insertion(args, stages: Stages, out: Path):
    demos, skipped = read_set("insertion", args.demos, stages, args.skip_bad)
    result = pipeline.learn_insertion(demos, reference=args.reference, max_components=args.max_components,
                                      seq=next_seq(out, "peg_in_hole"), stage=stages.stage)
    lines = [f"learn insertion: {len(demos)} demonstrations ({sum(d.labelled for d in demos)} labelled) from "
             f"{args.demos}, synchronised onto {demos[args.reference].name}"]
    if result.score is not None:
        sc = result.score
        per = ", ".join(f"{a}|{b} {e:.1f}" for a, b, e in zip(pipeline.INSERTION_ACTIONS, pipeline.INSERTION_ACTIONS[1:],
                                                              sc.per_split()))
        lines.append(f"  split points of the {len(result.predicted)} decomposed demonstrations vs their ground truth: "
                     f"mean {sc.mean_samples:.1f} samples ({sc.mean_s:.3f} s), max {sc.max_samples:.0f} samples "
                     f"({sc.max_s:.2f} s) at {demos[0].rate:.0f} Hz; mean per split: {per}")
    lines.append(f"  skill: {result.model.num_components} components (BIC over 1-{max(result.skill.bic_)}) from "
                 f"{result.training_samples} samples of the '{'+'.join(pipeline.SKILL_ACTIONS)}' segments; "
                 f"wrench -> corrective twist, tool frame, 6 -> 6")
    lines.append("  R^2 of the model's twist on those samples: " +  # the correction rt_controller applies
                 ", ".join(f"{n} {r:.2f}" for n, r in zip(pipeline.TWIST_NAMES, result.r2)) +
                 " (0: the twist does not depend on the wrench)")
    plots = [] if args.no_plots else [
        (plot_synchronisation, "synchronised"), (plot_decomposition, "decomposition"), (plot_regression, "regression")]
    return result, lines, skipped, plots


def learn_grinding(args, stages: Stages, out: Path):
    demos, skipped = read_set("grinding", args.demos, stages, args.skip_bad)
    result = pipeline.learn_grinding(demos, max_components=args.max_components, seq=next_seq(out, "grinding"),
                                     stage=stages.stage)
    peak = float(result.model.predict(result.inputs).max())
    lines = [f"learn grinding: {len(demos)} demonstrations from {args.demos}",
             f"  skill: {result.model.num_components} components (BIC over 1-{max(result.skill.bic_)}) from "
             f"{result.training_samples} samples in contact; pose (x, y) -> pressing force fz; largest reference "
             f"{peak:.1f} N"]
    plots = [] if args.no_plots else [(plot_force_map, "force-map")]
    return result, lines, skipped, plots


def publish(model: SkillModel, url: str | None):
    import lcm
    from workcell.bus import default_url
    bus = lcm.LCM(url or default_url())
    bus.publish(CHANNEL, model.encode())


def build_parser():
    parser = argparse.ArgumentParser(prog="python -m workcell.learn", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="docs/learning.md describes the stages and the figures.")
    parser.add_argument("task", choices=pipeline.TASKS)
    parser.add_argument("--demos", type=Path, required=True, metavar="DIR", help="demonstration set (index.yaml)")
    parser.add_argument("--out", type=Path, required=True, metavar="MODEL", help="the skill model file to write")
    parser.add_argument("--reference", type=int, default=0, metavar="K",
                        help="insertion: the demonstration (its number among the task's) to synchronise onto (default 0)")
    parser.add_argument("--max-components", type=int, default=None, metavar="N",
                        help="BIC chooses among 1..N Gaussians (default 10 insertion, 12 grinding; at most 16)")
    parser.add_argument("--publish", action="store_true", help="also publish the model on SKILL_MODEL")
    parser.add_argument("--lcm-url", default=None, help="LCM URL for --publish (default $LCM_DEFAULT_URL or LCM's)")
    parser.add_argument("--skip-bad", action="store_true", help="leave out demonstrations that cannot be read")
    parser.add_argument("--no-plots", action="store_true", help="do not write the PNG plots")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.max_components is None:
        args.max_components = 10 if args.task == "insertion" else 12
    if not 1 <= args.max_components <= 16:
        print(f"learn: error: --max-components {args.max_components}: give 1-16 (rt_controller's limit)", file=sys.stderr)
        return 2
    out = args.out
    if out.is_dir() or not out.parent.is_dir():
        print(f"learn: error: --out {out}: not a file in an existing folder", file=sys.stderr)
        return 2
    began, cpu = time.monotonic(), time.process_time()
    stages = Stages(total=0, enabled=not args.no_progress)
    try:
        _, entries = pipeline.read_index(args.demos)
        count = sum(e.task == args.task for e in entries)
        stages.bar.total = count + (8 if args.task == "insertion" else 4)
        run = learn_insertion if args.task == "insertion" else learn_grinding
        result, lines, skipped, plots = run(args, stages, out)
        stages.stage("saving the model")
        result.model.save(out)
        written = []
        for plot, suffix in plots:
            stages.stage(f"plotting ({suffix})")
            target = plot_prefix(out).with_name(f"{plot_prefix(out).name}-{suffix}.png")
            plot(result, target)
            written.append(target)
        if args.publish:
            stages.stage("publishing on SKILL_MODEL")
            publish(result.model, args.lcm_url)
    except LearnError as e:
        stages.close()
        print(f"learn: error: {e}", file=sys.stderr)
        if out.exists():
            print(f"learn: {out} was left as it was", file=sys.stderr)
        return 1
    stages.close()
    for reason in skipped:
        print(f"learn: left out: {reason}", file=sys.stderr)
    lines.append(f"  model: {out} (seq {result.model.seq}){', published on ' + CHANNEL if args.publish else ''}")
    if written:
        lines.append("  plots: " + ", ".join(str(p) for p in written))
    times = ", ".join(f"{name} {t:.2f} s" for name, t in stages.times.items())
    lines.append(f"  time per stage: {times}; total {time.monotonic() - began:.1f} s "
                 f"(CPU {time.process_time() - cpu:.1f} s)")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
