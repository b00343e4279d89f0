"""`tools/workcell learn`: the skill model from a demonstration set (thesis 5.3, Fig. 5.2).

    python -m workcell.cli.learn insertion|grinding --demos DIR --out MODEL [--reference K]
        [--max-components N] [--publish] [--lcm-url URL] [--skip-bad] [--no-plots] [--no-progress]

Reads DIR/index.yaml and the logs it lists (tools/workcell demonstrate), runs the stages of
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

from workcell.learning import pipeline, plots
from workcell.learning.pipeline import LearnError
from workcell.learning.skill_model import CHANNEL, SkillModel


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
    """The task's demonstrations of the set, with the progress bar; (demonstrations, reasons of those left out)."""
    skipped = []
    demos = pipeline.read_demonstration_set(folder, task, skip_bad=skip_bad, stage=stages.stage,
                                            on_file=stages.file_done, on_skip=skipped.append)
    return demos, skipped


# ---- the two tasks ---------------------------------------------------------------------------------

def learn_insertion(args, stages: Stages, out: Path):
    demos, skipped = read_set("insertion", args.demos, stages, args.skip_bad)
    result = pipeline.learn_insertion(demos, reference=args.reference, max_components=args.max_components,
                                      seq=pipeline.next_seq(out, "peg_in_hole"), stage=stages.stage)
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
    figures = [] if args.no_plots else [(plots.plot_synchronisation, "synchronised"),
                                        (plots.plot_decomposition, "decomposition"),
                                        (plots.plot_regression, "regression")]
    return result, lines, skipped, figures


def learn_grinding(args, stages: Stages, out: Path):
    demos, skipped = read_set("grinding", args.demos, stages, args.skip_bad)
    result = pipeline.learn_grinding(demos, max_components=args.max_components, seq=pipeline.next_seq(out, "grinding"),
                                     stage=stages.stage)
    peak = float(result.model.predict(result.inputs).max())
    lines = [f"learn grinding: {len(demos)} demonstrations from {args.demos}",
             f"  skill: {result.model.num_components} components (BIC over 1-{max(result.skill.bic_)}) from "
             f"{result.training_samples} samples in contact; pose (x, y) -> pressing force fz; largest reference "
             f"{peak:.1f} N"]
    figures = [] if args.no_plots else [(plots.plot_force_map, "force-map")]
    return result, lines, skipped, figures


def publish(model: SkillModel, url: str | None):
    import lcm
    from workcell.bus import default_url
    bus = lcm.LCM(url or default_url())
    bus.publish(CHANNEL, model.encode())


def build_parser():
    parser = argparse.ArgumentParser(prog="tools/workcell learn", description=__doc__.split("\n\n")[0],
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
    stages = Stages(total=0, enabled=not args.no_progress and sys.stderr.isatty())  # a bar is for a terminal
    try:
        _, entries = pipeline.read_index(args.demos)
        count = sum(e.task == args.task for e in entries)
        stages.bar.total = count + (8 if args.task == "insertion" else 4)
        run = learn_insertion if args.task == "insertion" else learn_grinding
        result, lines, skipped, figures = run(args, stages, out)
        stages.stage("saving the model")
        result.model.save(out)
        written = []
        for figure, suffix in figures:
            stages.stage(f"plotting ({suffix})")
            target = plots.figure_path(out, suffix)
            figure(result, target)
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
