"""tools/workcell grasp: grasp transfer over the shipped test set (thesis chapter 6).

    tools/workcell grasp classify [--count 20] [--mode fast|exact] [--json]   # Fig. 6.7, offline
    tools/workcell grasp transfer [--count 20] [--robot] [--json]             # (6.14)-(6.21), offline
    tools/workcell grasp run [--count 20] [--categories cup,wrench] [--out DIR] [--json]
    tools/workcell grasp objects --out DIR [--seed 8] [--count 20]           # the meshes sim_bridge loads
    tools/workcell grasp templates --out FILE | --check FILE                 # the template library

`classify` and `transfer` run the library on the procedural test clouds (workcell.grasping.
classify, .transfer): the confusion matrix, accuracy and CPD times (with --json one last JSON line
of `accuracy`, `confusion`, `cpd_ms_mean`, `points_mean`), or the transfer's per-category table.
`run` executes grasps in the emulator (workcell.trials.grasping): the empty workspace's
background snapshot, the templates taught in the emulator (or --templates),
then per test object sim_bridge + rt_controller + perception_pcl, classification, transfer,
quality, orientation search, approach, close, lift 10 cm; it prints a table like Table 6.2 and,
with --json, ends with one JSON line: `trials`, `success_rate`, `per_category`, `cpd_ms_mean`,
`classification_accuracy`, `failures` (object and reason). Each trial's scene, mesh and process
output stay in DIR/<object>/; the figures go to DIR/confusion.png (Fig. 6.7, on the perceived
clouds) and DIR/transfer-<category>.png (Fig. 6.1, the first object of each category).
`classify --plots DIR` writes the offline confusion matrix. `objects` writes the procedural
objects (Fig. 6.5/6.6) as OBJ meshes and their manifest; `templates` writes the default library or
lists a library file's templates.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from workcell.cli import built_robot


def progress_printer(total):
    """A progress bar on stderr: call it with (name, what) after each of `total` items."""
    done = [0]

    def show(name, what):
        done[0] += 1
        bar = "#" * (30 * done[0] // total)
        print(f"\r[{bar:<30}] {done[0]}/{total} {name} -> {what}    ", end="", file=sys.stderr, flush=True)
        if done[0] == total:
            print(file=sys.stderr)
    return show


def test_set_parser(prog, description, templates_default):
    """The options the three subcommands share: the test set (--count, --seed), the template
    library, the CPD mode and --json; `templates_default` says what is used without --templates."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--count", type=int, default=20, help="test objects per category (default 20)")
    parser.add_argument("--seed", type=int, default=8, help="seed of the test set (default 8)")
    parser.add_argument("--templates", help=f"a template library file (default: {templates_default})")
    parser.add_argument("--mode", choices=("exact", "fast"), default="fast",
                        help="CPD mode: fast (low-rank kernel, pruned single-precision E-step; the default) or exact")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    return parser


def parse_test_set_args(parser, argv):
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error(f"--count: {args.count}, must be >= 1")
    return args


def classify_main(argv):
    from workcell.grasping import objects
    from workcell.grasping.classify import evaluate
    from workcell.grasping.cpd import CpdError
    from workcell.grasping.templates import TemplateLibrary, default_library

    parser = test_set_parser(
        "tools/workcell grasp classify",
        "Classify the procedural test objects by the dissimilarity of the warped templates "
        "(thesis (6.17)-(6.19)); prints the confusion matrix and the accuracy.", "the procedural source objects")
    parser.add_argument("--plots", metavar="DIR", help="write the confusion matrix (Fig. 6.7) to DIR/confusion.png")
    args = parse_test_set_args(parser, argv)
    try:
        library = TemplateLibrary.load(args.templates) if args.templates else default_library()
    except ValueError as e:
        print(f"classify: {e}", file=sys.stderr)
        return 1
    placed = [p for p in objects.placed_test_set(args.count, args.seed) if p.category in library.templates]
    if not placed:
        print("classify: the library has none of the test set's categories", file=sys.stderr)
        return 1
    try:
        confusion, wrong, times, points = evaluate(library, placed, progress_printer(len(placed)), mode=args.mode)
    except CpdError as e:
        print(f"classify: {e}", file=sys.stderr)
        return 1
    accuracy = np.trace(confusion) / confusion.sum()
    categories = library.categories
    width = max(len(c) for c in categories)
    print(f"{'':{width}}  " + " ".join(f"{c[:6]:>6}" for c in categories) + "   (rows: true, columns: predicted)")
    for c, row in zip(categories, confusion):
        print(f"{c:{width}}  " + " ".join(f"{v:6d}" for v in row))
    print(f"accuracy {accuracy * 100:.2f} % ({np.trace(confusion)}/{confusion.sum()}); CPD {times.mean():.1f} ms "
          f"on average per template at {points.mean():.0f} points per object")
    if wrong:
        print("misclassified: " + ", ".join(f"{n} as {c}" for n, c in wrong))
    if args.plots:
        from workcell.grasping.plots import confusion_figure
        Path(args.plots).mkdir(parents=True, exist_ok=True)
        confusion_figure(confusion, categories, Path(args.plots) / "confusion.png")
        print(f"confusion matrix: {Path(args.plots) / 'confusion.png'}")
    if args.json:
        print(json.dumps({"accuracy": accuracy, "mode": args.mode, "correct": int(np.trace(confusion)), "total": int(confusion.sum()),
                          "categories": categories, "confusion": confusion.tolist(),
                          "misclassified": [{"object": n, "predicted": c} for n, c in wrong],
                          "cpd_ms_mean": float(times.mean()), "points_mean": float(points.mean())}))
    return 0



def transfer_main(argv):
    from workcell.grasping import objects
    from workcell.grasping.cpd import CpdError
    from workcell.grasping.templates import TemplateError, TemplateLibrary, default_library
    from workcell.grasping.transfer import TransferError, evaluate_object, summarise

    parser = test_set_parser(
        "tools/workcell grasp transfer",
        "Transfer the template grasps onto the procedural test objects (thesis (6.14)-(6.16)) and "
        "compare them with the objects' own grasps; per-category table, optional JSON.", "the procedural source objects")
    parser.add_argument("--robot", action="store_true",
                        help="also run the orientation search (6.21) with the robot's IK on the best grasp")
    args = parse_test_set_args(parser, argv)
    robot = built_robot("transfer --robot") if args.robot else None
    if args.robot and robot is None:
        return 1
    try:
        library = TemplateLibrary.load(args.templates) if args.templates else default_library()
        placed = [p for p in objects.placed_test_set(args.count, args.seed) if p.category in library.templates]
        progress = progress_printer(len(placed))
        results = []
        for p in placed:
            results.append(evaluate_object(p, library[p.category], robot, mode=args.mode))
            best = results[-1]["best"]
            progress(p.name, best["name"] if best else "no good grasp")
    except (TemplateError, CpdError, TransferError) as e:
        print(f"transfer: {e}", file=sys.stderr)
        return 1
    table = summarise(results)
    print("| category | objects | centre error median / p90 mm | axis error deg | approach error deg | "
          "grasps Q >= 0 | best within 5 mm | no good grasp | feasible (6.21) | CPD ms | points |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for category, t in table.items():
        feasible = "-" if t["feasible"] is None else f"{t['feasible']}/{t['objects']}"
        print(f"| {category} | {t['objects']} | {t['position_error_mm_median']:.1f} / {t['position_error_mm_p90']:.1f} | "
              f"{t['axis_error_deg_median']:.1f} | {t['approach_error_deg_median']:.1f} | {t['good_fraction'] * 100:.0f} % | "
              f"{t['best_within_5mm']}/{t['objects']} | {t['without_good_grasp']} | {feasible} | "
              f"{t['cpd_ms_mean']:.1f} | {t['points_mean']:.0f} |")
    if args.json:
        print(json.dumps({"mode": args.mode, "per_category": table,
                          "cpd_ms_mean": float(np.mean([r["cpd_ms"] for r in results]))}))
    return 0



def run_main(argv):
    from workcell.grasping import objects
    from workcell.grasping.templates import TemplateError, TemplateLibrary

    parser = test_set_parser("tools/workcell grasp run",
                             "Execute transferred grasps on the test objects in the emulator (thesis 6.5, Table 6.2).",
                             "taught in the emulator first")
    parser.add_argument("--categories", default=",".join(objects.CATEGORIES),
                        help="comma-separated categories (default: all six)")
    parser.add_argument("--out", default="grasp-run", help="folder for the trials' files (default grasp-run/)")
    args = parse_test_set_args(parser, argv)
    categories = [c.strip() for c in args.categories.split(",") if c.strip()]
    unknown = [c for c in categories if c not in objects.CATEGORIES]
    if unknown or not categories:
        parser.error(f"--categories: unknown {', '.join(unknown) or '(none given)'}; "
                     f"known: {', '.join(objects.CATEGORIES)}")

    from workcell.trials import TrialError
    from workcell.trials import grasping as execute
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
            except TrialError as e:  # a process failed, not the grasp: once more, fresh processes
                print(f"grasp run: {e}; running {p.name} again", file=sys.stderr)
                r = trial()
            results.append(r)
            progress(p.name, "lifted" if r.success else "failed")
    except (TrialError, TemplateError) as e:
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


def objects_main(argv):
    from workcell.grasping import objects
    parser = argparse.ArgumentParser(
        prog="tools/workcell grasp objects",
        description="Write the procedural grasping objects (thesis Fig. 6.5/6.6): one source object and a test "
                    "set per category, as OBJ meshes sim_bridge loads, and the manifest objects.yaml.")
    parser.add_argument("--out", required=True, help="output folder (created)")
    parser.add_argument("--seed", type=int, default=8, help="seed of the test set (default 8)")
    parser.add_argument("--count", type=int, default=20, help="test configurations per category (default 20)")
    args = parser.parse_args(argv)
    if args.count < 0:
        parser.error(f"--count: {args.count}, must be >= 0")
    try:
        manifest = objects.write_set(args.out, args.count, args.seed)
    except OSError as e:
        print(f"grasp objects: cannot write to {args.out}: {e}", file=sys.stderr)
        return 1
    print(f"wrote {len(manifest['source'])} source objects and {len(manifest['test'])} test objects to {args.out}")
    return 0


def templates_main(argv):
    from workcell.grasping.templates import TemplateError, TemplateLibrary, default_library
    parser = argparse.ArgumentParser(
        prog="tools/workcell grasp templates",
        description="Write the default grasp template library (the six procedural source objects with their "
                    "grasps), or check a library file.")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--out", help="write the default library to this YAML file")
    group.add_argument("--check", help="read a library file and list its templates")
    args = parser.parse_args(argv)
    try:
        if args.out:
            default_library().save(args.out)
            print(f"wrote {args.out}")
        else:
            for t in TemplateLibrary.load(args.check).templates.values():
                print(f"{t.category}: {len(t.cloud)} points, grasps {', '.join(g.name for g in t.grasps)}")
    except (TemplateError, OSError) as e:
        print(f"grasp templates: {e}", file=sys.stderr)
        return 1
    return 0


COMMANDS = {"run": run_main, "classify": classify_main, "transfer": transfer_main, "objects": objects_main,
            "templates": templates_main}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command in COMMANDS:
        return COMMANDS[command](rest)
    print(f"grasp: unknown command '{command}' ({', '.join(COMMANDS)})", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
