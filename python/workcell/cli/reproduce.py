"""`tools/workcell reproduce`: the learned skill on the robot, in the emulator (thesis 5.4, Table 5.2,
Fig. 5.13).

    python -m workcell.cli.reproduce insertion --model MODEL [--trials 50] [--seed S] [--json]
        [--max-offset-mm 0.2] [--max-tilt-deg 0.05] [--push 5] [--time-limit 20] [--no-skill]
        [--out DIR] [--payload FILE] [--scene FILE] [--axis-tolerance-mm 0.1] [--max-penetration-mm 0.05]
    python -m workcell.cli.reproduce grinding --model MODEL [--trials 1] [--seed S] [--json] [--out DIR]

One place for the command line of the reproduction trials (workcell.trials.insertion and
.grinding run them): the payload identified once (or --payload), one line per trial, a summary
like Table 5.2, the plots in DIR and with --json one line of JSON. What a trial does and when it
succeeds: docs/learning.md, section 6. Exit codes: 0 done (whatever the success rate), 1 the cell
could not run (a missing build, a model the controller refuses), 2 bad arguments.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from workcell import paths
from workcell.learning.skill_model import SkillModel, SkillModelError
from workcell.trials import TrialError, grinding, insertion
from workcell.trials.payload import Payload, identify_payload
from workcell.files import save_figure


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


# ---- insertion --------------------------------------------------------------------------------------

def check_insertion_model(model: SkillModel):
    if (model.input_dim, model.output_dim) != (6, 6):
        raise SkillModelError(f"{model.name}: {model.input_dim} -> {model.output_dim}; the insertion takes a wrench -> "
                              "twist model (6 -> 6): learn one with tools/workcell learn insertion")


def run_insertion(args, model: SkillModel | None, payload: Payload, out: Path):
    rng = np.random.default_rng(args.seed)
    message = model.to_message() if model is not None else None
    results = []
    for k in range(args.trials):
        start = insertion.InsertionStart.draw(rng, args.max_offset_mm, args.max_tilt_deg)
        r = insertion.insertion_trial(k, message, start, payload, out, push_force=args.push,
                                      time_limit=args.time_limit, seed=args.seed + k, scene_name=args.scene,
                                      axis_tolerance=1e-3 * args.axis_tolerance_mm,
                                      max_penetration=1e-3 * args.max_penetration_mm,
                                      compliance=args.compliance)
        results.append(r)
        mark = "ok" if r.success else "FAILED"
        print(f"[{k + 1:3d}/{args.trials}] {start.describe()}: {mark}, {r.reason} "
              f"({r.time_s:.2f} s simulated, {r.wall_s:.1f} s)", file=sys.stderr, flush=True)
    return results


def insertion_summary(args, results, wall: float, model_path) -> dict:
    successes = sum(r.success for r in results)
    done = [r.time_s for r in results if r.success]
    task = insertion.peg_task(args.scene)
    # The clearance the emulator ran (SIM_TRUTH), else the scene's.
    seen = [r.clearance_mm for r in results if math.isfinite(r.clearance_mm)]
    clearance = seen[0] if seen else 1e3 * task.clearance
    return {
        "task": "insertion", "model": str(model_path) if model_path else None, "skill": model_path is not None,
        "scene": task.scene_file,
        "trials": len(results), "successes": successes, "failures_count": len(results) - successes,
        "success_rate": successes / len(results) if results else 0.0,
        "time_to_bottom_s": {"mean": float(np.mean(done)), "max": float(np.max(done))} if done else None,
        "start": {"max_offset_mm": args.max_offset_mm, "max_tilt_deg": args.max_tilt_deg, "height_mm": 2.0,
                  "push_force_n": args.push, "time_limit_s": args.time_limit, "seed": args.seed,
                  "compliance": args.compliance},
        "clearance_mm": round(clearance, 6),
        "depth_tolerance_mm": 1e3 * insertion.SUCCESS_DEPTH, "axis_tolerance_mm": args.axis_tolerance_mm,
        "penetration_limit_mm": args.max_penetration_mm, "settled_s": insertion.SETTLED_S,
        "max_wall_penetration_mm": round(max((r.penetration_mm for r in results), default=0.0), 6),
        "failures": [{"trial": r.index, "reason": r.reason, "start": r.start.describe(),
                      "penetration_mm": round(r.penetration_mm, 6)} for r in results if not r.success],
        "wall_time_s": round(wall, 1),
    }


def plot_insertion(results, path: Path, scene_name=insertion.SCENE):
    """Each trial's tip depth over time (green done, red failed), and the starts by offset and tilt."""
    plt = _pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for r in results:
        if r.trace is not None:
            a.plot(r.trace[:, 0], r.trace[:, 1], color="tab:green" if r.success else "tab:red", lw=0.8, alpha=0.7)
        b.plot(1e3 * r.start.offset, math.degrees(r.start.tilt), "o" if r.success else "x",
               color="tab:green" if r.success else "tab:red")
    a.axhline(0.0, color="k", lw=0.5)
    a.axhline(1e3 * insertion.peg_task(scene_name).depth, color="k", lw=0.5, ls="--")
    a.set_xlabel("time since the hybrid command (s)")
    a.set_ylabel("tip above the bottom (mm)")
    a.set_title("insertion trials (dashed: the entrance)")
    b.set_xlabel("start: tip offset from the axis (mm)")
    b.set_ylabel("start: tilt (deg)")
    b.set_title("starts: o success, x failure")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


# ---- grinding ---------------------------------------------------------------------------------------

def check_grinding_model(model: SkillModel):
    if model.input_dim != 2 or model.output_dim != 1 or tuple(model.variable_names) != ("x", "y", "fz"):
        raise SkillModelError(f"{model.name}: the grinding takes a pose -> force model over (x, y) -> (fz): learn "
                              "one with tools/workcell learn grinding")


def run_grinding(args, model: SkillModel, payload: Payload, out: Path):
    runs, failures = [], []
    for k in range(args.trials):
        began = time.monotonic()
        try:
            run = grinding.grinding_run(model, payload, out / f"run-{k:03d}", seed=args.seed + k)
        except TrialError as e:
            failures.append({"trial": k, "reason": f"cell: {e}"})
            print(f"[{k + 1:3d}/{args.trials}] FAILED: {e}", file=sys.stderr, flush=True)
            continue
        if run.safety:
            failures.append({"trial": k, "reason": f"safety stop: {run.safety}"})
        lost = 1.0 - run.raw_samples / max(run.expected_samples, 1)
        print(f"[{k + 1:3d}/{args.trials}] RMS force error {run.rms_error:.2f} N over a peak of {run.peak:.1f} N: "
              f"{100 * run.rms_error_ratio:.1f} % on single readings ({100 * run.averaged_rms_error / run.peak:.1f} % "
              f"averaged over {grinding.FORCE_WINDOW_S} s; the largest reading {run.peak_sample:.1f} N; "
              f"{run.raw_samples} F/T readings, {100 * lost:.1f} % lost; {time.monotonic() - began:.1f} s)",
              file=sys.stderr, flush=True)
        runs.append(run)
    return runs, failures


def grinding_summary(args, runs, failures, wall: float, model_path) -> dict:
    ratios = [r.rms_error_ratio for r in runs]
    return {
        "task": "grinding", "model": str(model_path), "trials": args.trials, "completed": len(runs),
        "rms_force_error_ratio": float(np.mean(ratios)) if ratios else None,
        "rms_force_error_ratio_max": float(np.max(ratios)) if ratios else None,
        "rms_force_error_n": float(np.mean([r.rms_error for r in runs])) if runs else None,
        # the same on the force averaged over force_window_s (how runs were judged before)
        "averaged_rms_force_error_ratio": float(np.mean([r.averaged_rms_error / r.peak for r in runs])) if runs else None,
        "max_sample_force_n": float(np.max([r.peak_sample for r in runs])) if runs else None,
        "peak_force_n": float(np.mean([r.peak for r in runs])) if runs else None,
        "path": {"speed_m_s": grinding.GRINDING_SPEED, "force_window_s": grinding.FORCE_WINDOW_S,
                 "force_gain": grinding.GRINDING_FORCE_GAIN, "seed": args.seed},
        "failures": failures, "wall_time_s": round(wall, 1),
    }


def plot_grinding(model: SkillModel, run: grinding.GrindingRun, path: Path):
    """Fig. 5.13: (a) the model's force over the plate with the robot's path, (b) the reference and
    the measured force along the diagonal."""
    from workcell.learning.plots import force_map
    plt = _pyplot()
    lo, hi = grinding.plate().diagonal
    xs, ys, F = force_map(model, (lo[0], hi[0]), (lo[1], hi[1]))
    fig, (a, b) = plt.subplots(1, 2, figsize=(13, 4.8), gridspec_kw={"width_ratios": [1.1, 1.4]})
    image = a.pcolormesh(xs, ys, F, shading="auto", cmap="viridis")
    fig.colorbar(image, ax=a, label="force reference (N)")
    a.plot(run.xy[:, 0], run.xy[:, 1], "w", lw=1, label="the robot's path")
    a.set_aspect("equal")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.set_title("(a) force reference over the plate (GMR)")
    a.legend(loc="lower right", fontsize=8)
    b.plot(1e3 * run.along, run.reference, "--", color="tab:orange", label="reference (skill model)")
    b.plot(1e3 * run.along, run.measured, color="tab:blue", lw=0.5, label="robot (F/T, single readings)")
    b.plot(1e3 * run.along, run.averaged, color="tab:green", lw=1,
           label=f"robot (F/T, {1e3 * grinding.FORCE_WINDOW_S:.0f} ms mean)")
    b.set_xlabel("along the diagonal (mm)")
    b.set_ylabel("pressing force (N)")
    b.set_title(f"(b) along the diagonal: RMS error {run.rms_error:.2f} N = {100 * run.rms_error_ratio:.1f} % of the peak")
    b.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


# ---- command line -----------------------------------------------------------------------------------

def build_parser():
    parser = argparse.ArgumentParser(prog="tools/workcell reproduce", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="docs/learning.md has the method and the measured figures.")
    parser.add_argument("task", choices=("insertion", "grinding"))
    parser.add_argument("--model", type=Path, required=True, help="skill model file (tools/workcell learn)")
    parser.add_argument("--trials", type=int, default=None, help="insertion trials (default 50) or grinding runs (default 1)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the random starts and of the emulator (default 1)")
    parser.add_argument("--json", action="store_true", help="end with one line of JSON")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="plots, the payload file and failed trials' output (default MODEL's name + -reproduction)")
    parser.add_argument("--payload", type=Path, default=None, metavar="FILE",
                        help="a payload file of ft_calibrate for this scene's tool (default: identify it)")
    parser.add_argument("--max-offset-mm", type=float, default=0.2, help="insertion: largest tip offset (default 0.2)")
    parser.add_argument("--max-tilt-deg", type=float, default=0.05,
                        help="insertion: largest tilt (default 0.05, what the H7/h7 fit lets a peg lean at full depth)")
    parser.add_argument("--push", type=float, default=5.0, metavar="N", help="insertion: force along the peg (default 5)")
    parser.add_argument("--time-limit", type=float, default=20.0, metavar="S",
                        help="insertion: simulated seconds per trial (default 20: the 5 N push goes down the "
                             "35 mm at 5 mm/s, slower where the peg turns)")
    parser.add_argument("--no-skill", action="store_true", help="insertion: no model, the push alone (a baseline)")
    parser.add_argument("--compliance", choices=tuple(insertion.COMPLIANCE), default="full",
                        help="insertion: the tool axes force-controlled at zero besides the push: full (x, y "
                             "forces and moments; default), attitude (the moments), none (the protocol of the "
                             "0.5 mm hole)")
    parser.add_argument("--scene", default=None, metavar="FILE",
                        help="insertion: the peg-hole scene, a file or a shipped scene's name (default "
                             f"{paths.scene(insertion.SCENE).name}; peg_hole_loose for the 0.515 mm hole)")
    parser.add_argument("--axis-tolerance-mm", type=float, default=1e3 * insertion.AXIS_TOLERANCE,
                        help="insertion: success needs the tip this close to the hole's axis (default 0.1)")
    parser.add_argument("--max-penetration-mm", type=float, default=1e3 * insertion.MAX_PENETRATION,
                        help="insertion: a trial whose peg goes deeper into the hole block fails (default 0.05)")
    return parser


def check_arguments(args):
    if args.trials is None:
        args.trials = 50 if args.task == "insertion" else 1
    problems = []
    if not 1 <= args.trials <= 1000:
        problems.append(f"--trials {args.trials}: give 1-1000")
    if not 0 <= args.seed < 2 ** 31:
        problems.append(f"--seed {args.seed}: give 0-{2 ** 31 - 1}")
    for name, value, low, high in (("--max-offset-mm", args.max_offset_mm, 0.0, 10.0),
                                   ("--max-tilt-deg", args.max_tilt_deg, 0.0, 30.0),
                                   ("--push", args.push, 0.1, 50.0), ("--time-limit", args.time_limit, 0.5, 120.0),
                                   ("--axis-tolerance-mm", args.axis_tolerance_mm, 0.001, 10.0),
                                   ("--max-penetration-mm", args.max_penetration_mm, 0.0, 10.0)):
        if not (math.isfinite(value) and low <= value <= high):
            problems.append(f"{name} {value:g}: give {low:g}-{high:g}")
    if args.payload is not None and not args.payload.is_file():
        problems.append(f"--payload {args.payload}: no such file")
    if args.task == "insertion":
        if args.scene is None:
            args.scene = insertion.SCENE
        try:
            insertion.peg_task(args.scene)
        except TrialError as e:
            problems.append(f"--scene {args.scene}: {e}")
    elif args.scene is not None:
        problems.append("--scene is for the insertion (the grinding runs on grinding_plate.yaml)")
    return problems


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        problems = check_arguments(args)
    except paths.NotBuiltError as e:
        print(f"reproduce: error: {e}", file=sys.stderr)
        return 1
    if problems:
        for p in problems:
            print(f"reproduce: error: {p}", file=sys.stderr)
        return 2
    try:
        model = SkillModel.load(args.model)
        (check_insertion_model if args.task == "insertion" else check_grinding_model)(model)
    except SkillModelError as e:
        print(f"reproduce: error: {e}", file=sys.stderr)
        return 2
    out = args.out or args.model.with_name(args.model.name.split(".")[0] + "-reproduction")
    began = time.monotonic()
    try:
        out.mkdir(parents=True, exist_ok=True)
        scene = args.scene if args.task == "insertion" else grinding.SCENE
        payload = Payload.load(args.payload or identify_payload(scene, out / "payload"))
        if args.task == "insertion":
            used = None if args.no_skill else model
            results = run_insertion(args, used, payload, out)
            summary = insertion_summary(args, results, time.monotonic() - began, None if args.no_skill else args.model)
            plot_insertion(results, out / "insertion-trials.png", args.scene)
            print(f"insertion: {summary['successes']} of {summary['trials']} trials at the bottom, success rate "
                  f"{100 * summary['success_rate']:.1f} % ({'with the skill model' if used else 'the push alone, no skill model'}); "
                  f"{summary['failures_count']} failed; clearance {summary['clearance_mm']:.3f} mm, the deepest "
                  f"into the block {summary['max_wall_penetration_mm']:.4f} mm; {summary['wall_time_s']:.0f} s; "
                  f"plots in {out}")
        else:
            runs, failures = run_grinding(args, model, payload, out)
            summary = grinding_summary(args, runs, failures, time.monotonic() - began, args.model)
            if runs:
                plot_grinding(model, runs[0], out / "grinding-force.png")
                print(f"grinding: RMS force error {summary['rms_force_error_n']:.2f} N over a peak of "
                      f"{summary['peak_force_n']:.1f} N: {100 * summary['rms_force_error_ratio']:.1f} % "
                      f"({len(runs)} run(s)); {summary['wall_time_s']:.0f} s; plot {out / 'grinding-force.png'}")
    except (TrialError, OSError, paths.NotBuiltError) as e:
        print(f"reproduce: error: {e}", file=sys.stderr)
        return 1
    for f in summary["failures"]:
        print(f"  failed trial {f['trial']}: {f['reason']}")
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
