"""tools/workcell grasp: grasp transfer over the shipped test set (thesis chapter 6).

    tools/workcell grasp classify [--count 20] [--mode fast|exact] [--json]   # Fig. 6.7, offline
    tools/workcell grasp transfer [--count 20] [--robot] [--json]             # (6.14)-(6.21), offline
    tools/workcell grasp run [--count 20] [--categories cup,wrench] [--out DIR] [--json]

`classify` and `transfer` run the library on the procedural test clouds (workcell.grasping.
classify, .transfer). `run` executes grasps in the emulator (workcell.grasping.execute): the
empty workspace's background snapshot, the templates taught in the emulator (or --templates),
then per test object sim_bridge + rt_controller + perception_pcl, classification, transfer,
quality, orientation search, approach, close, lift 10 cm; it prints a table like Table 6.2 and,
with --json, ends with one JSON line: `trials`, `success_rate`, `per_category`, `cpd_ms_mean`,
`classification_accuracy`, `failures` (object and reason). Each trial's scene, mesh and process
output stay in DIR/<object>/; the figures go to DIR/confusion.png (Fig. 6.7, on the perceived
clouds) and DIR/transfer-<category>.png (Fig. 6.1, the first object of each category).
`classify --plots DIR` writes the offline confusion matrix.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def run_main(argv):
    from workcell.grasping import objects
    from workcell.grasping.classify import progress_printer
    from workcell.grasping.templates import TemplateError, TemplateLibrary

    parser = argparse.ArgumentParser(prog="tools/workcell grasp run",
                                     description="Execute transferred grasps on the test objects in the emulator "
                                                 "(thesis 6.5, Table 6.2).")
    parser.add_argument("--count", type=int, default=20, help="test objects per category (default 20)")
    parser.add_argument("--seed", type=int, default=8, help="seed of the test set (default 8)")
    parser.add_argument("--categories", default=",".join(objects.CATEGORIES),
                        help="comma-separated categories (default: all six)")
    parser.add_argument("--templates", help="a template library file (default: taught in the emulator first)")
    parser.add_argument("--mode", choices=("exact", "fast"), default="fast", help="CPD mode (default fast)")
    parser.add_argument("--out", default="grasp-run", help="folder for the trials' files (default grasp-run/)")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error(f"--count: {args.count}, must be >= 1")
    categories = [c.strip() for c in args.categories.split(",") if c.strip()]
    unknown = [c for c in categories if c not in objects.CATEGORIES]
    if unknown or not categories:
        parser.error(f"--categories: unknown {', '.join(unknown) or '(none given)'}; "
                     f"known: {', '.join(objects.CATEGORIES)}")

    from workcell.grasping import execute
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    try:
        print("taking the empty workspace's background snapshot ...", file=sys.stderr)
        background = execute.take_background(out)
        if args.templates:
            library = TemplateLibrary.load(args.templates)
        else:
            print("teaching the templates in the emulator ...", file=sys.stderr)
            library = execute.teach_templates(background, out)
            library.save(out / "templates.yaml")
        placed = [p for p in objects.placed_test_set(args.count, args.seed) if p.category in categories]
        progress = progress_printer(len(placed))
        results, drawn = [], set()
        for p in placed:
            # Fig. 6.1 for the first object of each category.
            figure = None if p.category in drawn else out / f"transfer-{p.category}.png"
            drawn.add(p.category)
            trial = lambda: execute.grasp_trial(p, library, background, out / p.name, mode=args.mode, figure=figure)
            try:
                r = trial()
            except execute.GraspRunError as e:  # a process failed, not the grasp: once more, fresh processes
                print(f"grasp run: {e}; running {p.name} again", file=sys.stderr)
                r = trial()
            results.append(r)
            progress(p.name, "lifted" if r.success else "failed")
    except (execute.GraspRunError, TemplateError) as e:
        print(f"grasp run: {e}", file=sys.stderr)
        return 1

    from workcell.grasping.plots import confusion_figure
    known = library.categories
    confusion = np.zeros((len(known), len(known)), dtype=int)
    for r in results:
        if r.predicted in known and r.category in known:
            confusion[known.index(r.category), known.index(r.predicted)] += 1
    confusion_figure(confusion, known, out / "confusion.png", "Perceived clouds in the emulator")
    table = per_category(results)
    print(f"figures: {out / 'confusion.png'} (Fig. 6.7), {out}/transfer-<category>.png (Fig. 6.1)")
    print("| category | success | classified | CPD ms (mean per template) | points |")
    print("|---|---:|---:|---:|---:|")
    for c, t in table.items():
        print(f"| {c} | {t['success']}/{t['trials']} | {t['classified']}/{t['trials']} | {t['cpd_ms_mean']:.1f} | "
              f"{t['points_mean']:.0f} |")
    success = sum(r.success for r in results)
    print(f"success {success}/{len(results)}; wall {time.monotonic() - started:.0f} s")
    failures = [{"object": r.name, "reason": r.reason} for r in results if not r.success]
    for f in failures:
        print(f"  {f['object']}: {f['reason']}")
    if args.json:
        cpd = [r.cpd_ms for r in results if np.isfinite(r.cpd_ms)]
        print(json.dumps({"trials": len(results), "success_rate": success / len(results), "per_category": table,
                          "cpd_ms_mean": float(np.mean(cpd)) if cpd else None,
                          "classification_accuracy": sum(r.predicted == r.category for r in results) / len(results),
                          "failures": failures, "results": [r.record() for r in results],
                          "wall_s": time.monotonic() - started}))
    return 0


def per_category(results):
    """Table 6.2's columns per category: successes, right classifications, CPD time, points."""
    table = {}
    for category in dict.fromkeys(r.category for r in results):
        mine = [r for r in results if r.category == category]
        cpd = [r.cpd_ms for r in mine if np.isfinite(r.cpd_ms)]
        table[category] = {"trials": len(mine), "success": sum(r.success for r in mine),
                           "classified": sum(r.predicted == category for r in mine),
                           "cpd_ms_mean": float(np.mean(cpd)) if cpd else float("nan"),
                           "points_mean": float(np.mean([r.points for r in mine]))}
    return table


COMMANDS = {"classify": "workcell.grasping.classify", "transfer": "workcell.grasping.transfer"}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command == "run":
        return run_main(rest)
    if command in COMMANDS:
        import importlib
        return importlib.import_module(COMMANDS[command]).main(rest)
    print(f"grasp: unknown command '{command}' (classify, transfer or run)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
