"""`tools/workcell demonstrate`: generate the RLTT demonstration set (workcell.demonstration.generate;
docs/demonstration.md), and export a set as a LeRobot dataset (workcell.logexport.lerobot).

    python -m workcell.cli.demonstrate --out DIR [--insertion 60] [--grinding 20]
        [--seed S] [--jobs 1] [--labelled 20] [--max-speed 1] [--attempts 3] [--overwrite]
        [--export-lerobot DATASET]
    python -m workcell.cli.demonstrate --export-lerobot DATASET SET_OR_LOG [SET_OR_LOG ...]

With --out the set is generated (and then, with --export-lerobot, exported); with SET_OR_LOGs
(set folders with index.yaml, demonstration logs) nothing is generated, they are exported.

Exit codes: 0 every demonstration recorded and checked (and exported); 1 some demonstration has
no usable recording after its attempts (DIR/index.yaml lists them), or a log could not be exported
(the summary names it; the dataset holds the others) or nothing could be; 2 a bad argument or
output folder; 130 interrupted (the index lists what was made).
"""
import argparse
import math
import signal
import sys
import time
from pathlib import Path

from workcell import paths
from workcell.demonstration import scripts
from workcell.demonstration.generate import MAX_COUNT, GenerateError, clear_previous, generate


def count_argument(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 0 <= value <= MAX_COUNT:
        raise argparse.ArgumentTypeError(f"{value}: give 0-{MAX_COUNT}")
    return value


def build_parser():
    parser = argparse.ArgumentParser(
        prog="tools/workcell demonstrate",
        description="Generate the RLTT demonstration set: per demonstration, the logger, the "
                    "scripted demonstrator and sim_bridge (launch/demonstration.yaml) on a private "
                    "LCM URL; each log is checked and listed in DIR/index.yaml. A failed "
                    "demonstration is retried with another seed and reported.")
    parser.add_argument("sources", nargs="*", metavar="SET_OR_LOG",
                        help="with --export-lerobot and no --out: demonstration set folders (index.yaml) "
                             "or logs to export, nothing generated")
    parser.add_argument("--out", metavar="DIR", help="folder for the logs and index.yaml")
    parser.add_argument("--export-lerobot", metavar="DATASET",
                        help="write the set (the one generated into --out, or SET_OR_LOGs) as a LeRobot "
                             "v3.0 dataset into this new folder (docs/tools.md)")
    parser.add_argument("--insertion", type=count_argument, default=60, metavar="N",
                        help="peg-hole insertion demonstrations (default 60)")
    parser.add_argument("--grinding", type=count_argument, default=20, metavar="N",
                        help="grinding demonstrations (default 20)")
    parser.add_argument("--seed", type=int, default=1, metavar="S",
                        help="seed of the first demonstration of each task (default 1)")
    parser.add_argument("--jobs", type=int, default=1, metavar="J",
                        help="demonstrations recorded at the same time (default 1)")
    parser.add_argument("--labelled", type=count_argument, default=20, metavar="N",
                        help="the first N insertion demonstrations are the labelled training set (default 20)")
    parser.add_argument("--max-speed", type=float, default=1.0, metavar="X",
                        help="sim_bridge runs at most X times real time (default 1: the hand reacts "
                             "at a person's pace, and the logger keeps up)")
    parser.add_argument("--attempts", type=int, default=3, metavar="A",
                        help="tries per demonstration, each with a new seed (default 3)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace a demonstration set already in DIR")
    return parser


def check_arguments(args):
    if args.insertion + args.grinding == 0:
        raise GenerateError("--insertion 0 --grinding 0: nothing to generate")
    if not 1 <= args.jobs <= 16:
        raise GenerateError(f"--jobs {args.jobs}: give 1-16")
    if not 1 <= args.attempts <= 20:
        raise GenerateError(f"--attempts {args.attempts}: give 1-20")
    if not (math.isfinite(args.max_speed) and 0.1 <= args.max_speed <= 50):
        raise GenerateError(f"--max-speed {args.max_speed:g}: give 0.1-50")
    last = args.seed + args.attempts * max(args.insertion, args.grinding)
    if args.seed < 0 or last > scripts.MAX_SEED:
        raise GenerateError(f"--seed {args.seed}: the seeds used run from it to {last}, which must "
                            f"lie within 0-{scripts.MAX_SEED}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise GenerateError(f"--out {out}: exists and is not a folder")
    if (out / "index.yaml").exists() and not args.overwrite:
        raise GenerateError(f"--out {out} already holds a demonstration set (index.yaml); choose "
                            "another folder or pass --overwrite")
    try:
        paths.binary("sim_bridge")
    except paths.NotBuiltError as e:
        raise GenerateError(str(e)) from None
    return out


def _interrupt(signum, _frame):
    raise KeyboardInterrupt


def export_lerobot(sources, dataset):
    """Export `sources` as a LeRobot dataset; the exit code (0, or 1 with the reason printed)."""
    from workcell.lcm_tools import ToolError
    from workcell.logexport.lerobot import export_lerobot as export
    try:
        summary = export(sources, dataset)
    except ToolError as error:
        print(f"demonstrate: error: {error}", file=sys.stderr)
        return 1
    print(summary)
    return 1 if "\n  left out: " in summary else 0


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.sources:
        if args.out or not args.export_lerobot:
            parser.error("SET_OR_LOGs are exported: give --export-lerobot DATASET, and no --out")
        return export_lerobot(args.sources, args.export_lerobot)
    if not args.out:
        parser.error("give --out DIR (to generate a set) or --export-lerobot DATASET SET_OR_LOG ...")
    try:
        out = check_arguments(args)
        out.mkdir(parents=True, exist_ok=True)
    except GenerateError as error:
        print(f"generate: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"generate: error: cannot create {args.out}: {error.strerror}", file=sys.stderr)
        return 2
    if args.overwrite:
        clear_previous(out)
    counts = {task: n for task, n in (("insertion", args.insertion), ("grinding", args.grinding)) if n}
    signal.signal(signal.SIGTERM, _interrupt)
    began = time.monotonic()
    print(f"generate: {sum(counts.values())} demonstrations into {out} "
          f"({', '.join(f'{n} {t}' for t, n in counts.items())}), {args.jobs} at a time, "
          f"sim_bridge at most {args.max_speed:g}x real time", file=sys.stderr, flush=True)
    try:
        index, lost = generate(out, counts, args.seed, args.jobs, args.labelled, args.max_speed,
                               args.attempts)
    except KeyboardInterrupt:
        print(f"generate: interrupted; {out / 'index.yaml'} lists what was made", file=sys.stderr)
        return 130
    wall = time.monotonic() - began
    simulated = sum(e["duration"] for e in index.entries.values())
    print(f"generate: {len(index.entries)} demonstrations ({simulated:.0f} s simulated) in {wall:.0f} s; "
          f"{len(index.failures)} failed attempt(s) retried; index: {index.path}", file=sys.stderr)
    if lost:
        print("generate: error: no usable recording for " + ", ".join(
            f"{job.task} {job.number}" for job in lost) + f" after {args.attempts} attempts "
            f"(see failed_attempts in {index.path})", file=sys.stderr)
        if args.export_lerobot:
            export_lerobot([out], args.export_lerobot)
        return 1
    return export_lerobot([out], args.export_lerobot) if args.export_lerobot else 0



if __name__ == "__main__":
    sys.exit(main())
