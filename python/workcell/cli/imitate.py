"""`tools/workcell imitate`: the robot imitates the person the Kinect sees (thesis section 3.2),
in the emulator, and the figures against the person's true motion (Fig. 3.8).

    tools/workcell imitate [--scheme kinematic|dynamic] [--no-compensation] [--duration S]
                           [--skeleton-noise M] [--seed N] [--plots DIR] [--workdir DIR] [--json]

Starts launch/imitation.yaml in lockstep (rt_controller, sim_bridge's imitation scene) once with
the 0.1 s delay compensation and once without (fresh cells, the same seed: the same person and
noise), streams the chosen scheme (kinematic: MODE_STREAM, dynamic: MODE_LQ_TRACKING) and prints
a table like Fig. 3.8: the per-joint RMS against the true, undelayed mapped motion
(KINECT_SKELETON_TRUTH) with and without compensation, peak torques and velocities, and for the
kinematic scheme the TCP error against the mapped hand; the safety limits seen. --no-compensation
runs only the uncompensated cell. Plots like Fig. 3.8a/b go to --plots (default: the workdir).
With --json the last line is one object: `scheme`, `delay_s`, `rms_rad` (per joint, compensated;
null without that run), `rms_uncompensated_rad`, `samples`, and the rest of the figures.
Exit codes: 0 the runs completed (the figures say how well), 1 a cell failed, 2 a usage error.
docs/programming.md.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

from workcell.cli import nonnegative_number, positive_number

GOAL_RMS = {"J2": 0.0103, "J3": 0.0305}   # rad, the thesis's compensated figures
GOAL_RATIO = 5.0


def build_parser():
    p = argparse.ArgumentParser(prog="tools/workcell imitate",
                                description="Robot imitation from the Kinect skeleton (thesis 3.2), both with and "
                                            "without the delay compensation, measured against the true motion.")
    p.add_argument("--scheme", choices=("kinematic", "dynamic"), default="dynamic",
                   help="kinematic (Fig. 3.3: (3.1), IK, MODE_STREAM) or dynamic (Fig. 3.5: (3.2)-(3.3), "
                        "MODE_LQ_TRACKING); default dynamic")
    p.add_argument("--no-compensation", action="store_true", help="run only the uncompensated cell")
    p.add_argument("--duration", type=positive_number, default=20.0, metavar="S",
                   help="simulated seconds per run (default 20; the first 2 s are the move onto the person)")
    p.add_argument("--latency", type=nonnegative_number, default=0.1, metavar="S",
                   help="the delay the compensation predicts away (default 0.1 s, as the thesis measured)")
    p.add_argument("--skeleton-noise", type=nonnegative_number, default=None, metavar="M",
                   help="the skeleton's noise per joint and axis, m (default the scene's, 0.002)")
    p.add_argument("--seed", type=int, default=1, help="the emulator's noise seed (default 1)")
    p.add_argument("--workdir", metavar="DIR", help="the cells' output (default a temporary folder)")
    p.add_argument("--plots", metavar="DIR", help="write the figures here (default the workdir)")
    p.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    return p


def fmt(values, digits=4):
    return "  ".join(f"{v:>8.{digits}f}" for v in values)


def print_table(scheme, runs, latency, noise, out=sys.stdout):
    from workcell.programming.imitation_node import JOINT_NAMES
    joints = [1, 2] if scheme == "dynamic" else [0, 1, 2]
    names = [JOINT_NAMES[j] for j in joints]
    first = next(iter(runs.values()))
    print(f"imitation, {scheme} scheme: skeleton {latency:g} s late, noise {noise}; "
          f"{first.get('samples', 0)} controller statuses after the first 2 s", file=out)
    print(f"  {'':34s}" + "  ".join(f"{n:>8s}" for n in names), file=out)
    for name, r in runs.items():
        if r.get("error") and not r.get("samples"):
            print(f"  {name}: the cell failed: {r['error']}", file=out)
            continue
        sel = lambda key: [r[key][j] for j in joints]
        print(f"  {'RMS ' + name + ' (rad)':34s}{fmt(sel('rms_rad'))}", file=out)
        print(f"  {'  peak torque (N m)':34s}{fmt(sel('peak_torque_nm'), 1)}", file=out)
        print(f"  {'  peak velocity (rad/s)':34s}{fmt(sel('peak_velocity_rad_s'), 2)}", file=out)
        print(f"  {'  peak acceleration (rad/s^2)':34s}{fmt(sel('peak_acceleration_rad_s2'), 1)}", file=out)
        if "target_rms_rad" in r:
            print(f"  {'  of which the targets (rad)':34s}{fmt(sel('target_rms_rad'))}", file=out)
        if "target_tcp_error_p50_m" in r:
            print(f"  {'  targets vs mapped hand (mm)':34s}p50 {1e3 * r['target_tcp_error_p50_m']:.1f}, "
                  f"p99 {1e3 * r['target_tcp_error_p99_m']:.1f}", file=out)
        if "tcp_error_p50_m" in r:
            print(f"  {'  TCP error vs mapped hand (mm)':34s}p50 {1e3 * r['tcp_error_p50_m']:.1f}, "
                  f"p99 {1e3 * r['tcp_error_p99_m']:.1f}", file=out)
        print(f"  {'  limit violations':34s}{', '.join(r['violations']) or 'none'}"
              f" (all limits seen: {', '.join(r['limits']) or 'none'}; {r['stale_statuses']} statuses stale)"
              f"{'; STOPPED' if r['stopped'] else ''}", file=out)
        print(f"  {'  targets':34s}held {r['held']}, clipped {r['clipped']}, "
              f"unreachable {r['unreachable']}, refused {r['stream_refused']} of {r['targets']} targets", file=out)
    c, u = runs.get("compensated"), runs.get("uncompensated")
    if c and u and c.get("samples") and u.get("samples"):
        ratio = [u["rms_rad"][j] / c["rms_rad"][j] if c["rms_rad"][j] > 0 else math.inf for j in joints]
        print(f"  {'uncompensated / compensated':34s}{fmt(ratio, 1)}", file=out)
        if scheme == "dynamic":
            print(f"  goal (issue 18): compensated <= {GOAL_RMS['J2']} / {GOAL_RMS['J3']} rad and >= {GOAL_RATIO:g}x "
                  f"lower than uncompensated (the thesis: 0.1531 / 0.1846 rad uncompensated)", file=out)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        from workcell.programming import imitation_node
    except ImportError as error:
        print(f"error: imitate needs the build ({error}); run tools/workcell build", file=sys.stderr)
        return 1
    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="workcell_imitate_"))
    runs = imitation_node.run_both(args.scheme, args.duration, workdir, uncompensated_only=args.no_compensation,
                                   skeleton_noise=args.skeleton_noise, seed=args.seed, latency=args.latency)
    noise = f"{args.skeleton_noise * 1e3:g} mm" if args.skeleton_noise is not None else "the scene's (2 mm)"
    print_table(args.scheme, runs, args.latency, noise)
    files = imitation_node.plot_runs(runs, args.scheme, Path(args.plots) if args.plots else workdir)
    for f in files:
        print(f"figure: {f}")
    failed = [r["error"] for r in runs.values() if r.get("error")]
    if args.json:
        c, u = runs.get("compensated"), runs.get("uncompensated")
        strip = lambda r: {k: v for k, v in r.items() if k != "series"} if r else None
        print(json.dumps({
            "scheme": args.scheme, "delay_s": args.latency,
            "rms_rad": c["rms_rad"] if c and c.get("samples") else None,
            "rms_uncompensated_rad": u["rms_rad"] if u and u.get("samples") else None,
            "samples": (c or u).get("samples", 0),
            "compensated": strip(c), "uncompensated": strip(u),
        }))
    if failed:
        print(f"error: {failed[0]}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
