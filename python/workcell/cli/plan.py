"""`tools/workcell plan`: plan a scenario offline with CFS or a baseline (workcell.planning.planner).

    python -m workcell.cli.plan --scenario python/workcell/planning/scenarios/fig7_8.yaml --solver cfs --json

Plans every path segment of the scenario (docs/planning.md) with the chosen solver — `cfs` (the
fast robot motion planner of thesis chapter 7: CFS trajectory planning, with OMPL as the fallback
reference when CFS fails, then CFS temporal optimisation), `sqp` (scipy's SLSQP for both layers),
`sqp-nlopt` (NLopt's LD_SLSQP) or `ompl` (RRTConnect + path simplification, timed by the CFS
temporal layer) — and checks each result with the independent dense collision check. `--no-temporal` keeps the fixed
time step. With `--json` it prints one JSON object per segment and a last object {"total": ...};
otherwise a table. No LCM is involved.

Exit codes: 0 every segment planned, converged and collision-free; 1 some segment was not (its
result says why; a colliding trajectory is never a success); 2 bad command line or scenario, or a
solver that is not available (workcell._ompl not built).
"""
from __future__ import annotations

import os

# The problems are small (about a hundred variables): a multi-threaded BLAS only makes SLSQP's
# timings vary tenfold on a loaded machine. One thread, as CFS uses, unless the caller chose;
# effective only when numpy is first imported here (python -m workcell.cli.plan).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402

from workcell.cli import built_robot, positive_number, scenario_or_none, segment_list  # noqa: E402
from workcell.planning.check import DEFAULT_RESOLUTION_M  # noqa: E402
from workcell.planning.ompl_baseline import OmplError  # noqa: E402
from workcell.planning.planner import SOLVERS, iter_plans  # noqa: E402

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


# ---------------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------------

def _finite(x):
    return None if x is None or not math.isfinite(x) else x


def segment_record(plan, with_knots=False):
    """The JSON object of one segment."""
    t, c, timed = plan.trajectory, plan.check, plan.timed
    record = {
        "segment": plan.segment,
        "solver": plan.solver,
        "status": plan.status,
        "steps": len(t.knots) - 1,
        "computation_s": plan.computation_s,
        "iterations": t.iterations,
        "converged": plan.converged,
        "collision_free": c.collision_free,
        "min_distance_m": _finite(c.min_distance_m),
        "certified_min_distance_m": _finite(c.certified_min_m),
        "knot_min_distance_m": _finite(t.min_distance_m),
        "closest_pair": c.worst_pair,
        "cost": t.cost,
        "reference": t.reference,
        "operational_time_s": plan.operational_time_s,
        "fixed_step_time_s": plan.fixed_step_time_s,
        "temporal": None if timed is None else {
            "computation_s": timed.computation_s,
            "iterations": timed.iterations,
            "converged": timed.converged,
            "cost": timed.cost,
            "time_scale": timed.time_scale,
            "message": timed.message,
        },
        "message": t.message,
    }
    if plan.solver == "sqp-nlopt":
        record["iterations_are"] = "objective evaluations (NLopt reports no iteration count)"
    if plan.solver == "ompl":
        record["iterations_are"] = "RRTConnect tree states (OMPL has no iterations)"
    if with_knots:
        record["knots_rad"] = np.round(t.knots, 6).tolist()
        if timed is not None:
            record["times_s"] = np.round(timed.times, 6).tolist()
            record["velocities_rad_s"] = np.round(timed.velocities, 6).tolist()
    return record


def total_record(plans):
    """The {"total": ...} object over all planned segments."""
    distances = [p.check.min_distance_m for p in plans]
    return {"total": {
        "solver": plans[0].solver if plans else None,
        "segments": len(plans),
        "computation_s": sum(p.computation_s for p in plans),
        "temporal_computation_s": sum(p.temporal_computation_s for p in plans),
        "iterations": sum(p.trajectory.iterations for p in plans),
        "converged": all(p.converged for p in plans),
        "collision_free": all(p.check.collision_free for p in plans),
        "success": all(p.status == "success" for p in plans),
        "min_distance_m": _finite(min(distances)) if distances else None,
        "cost": sum(p.trajectory.cost for p in plans),
        "operational_time_s": sum(p.operational_time_s for p in plans),
        "fixed_step_time_s": sum(p.fixed_step_time_s for p in plans),
    }}


def print_table(plans, out=None):
    out = out or sys.stdout
    header = (f"{'seg':>3}  {'solver':<9} {'compute ms':>10} {'iter':>5} {'status':<13} {'min dist mm':>11} "
              f"{'cost':>10} {'temporal ms':>11} {'time s':>13}")
    print(header, file=out)
    for p in plans:
        timed = f"{p.fixed_step_time_s:.2f} -> {p.operational_time_s:.2f}" if p.timed else f"{p.fixed_step_time_s:.2f}"
        print(f"{p.segment:>3}  {p.solver:<9} {p.computation_s * 1e3:>10.1f} {p.trajectory.iterations:>5} "
              f"{p.status:<13} {p.check.min_distance_m * 1e3:>11.1f} {p.trajectory.cost:>10.5f} "
              f"{p.temporal_computation_s * 1e3:>11.1f} {timed:>13}", file=out)
        for message in (p.trajectory.message, p.timed.message if p.timed else ""):
            if message:
                print(f"     {message}", file=out)
    t = total_record(plans)["total"]
    print(f"total: computation {t['computation_s'] * 1e3:.1f} ms + temporal {t['temporal_computation_s'] * 1e3:.1f} ms, "
          f"{t['iterations']} iterations, operational time {t['fixed_step_time_s']:.2f} s -> "
          f"{t['operational_time_s']:.2f} s, {'all segments planned' if t['success'] else 'NOT all segments planned'}",
          file=out)


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------

def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog="tools/workcell plan",
        description="Plan a scenario offline (no LCM) with the CFS planner of thesis chapter 7 or an SQP "
                    "baseline; print one result per path segment and a total.")
    parser.add_argument("--scenario", required=True, metavar="FILE", help="scenario YAML (docs/planning.md)")
    parser.add_argument("--solver", choices=SOLVERS, default="cfs",
                        help="cfs (default; OMPL as the fallback reference), sqp (scipy SLSQP), sqp-nlopt "
                             "(NLopt LD_SLSQP), ompl (RRTConnect + path simplification)")
    parser.add_argument("--no-temporal", action="store_true", help="skip temporal optimisation (keep the time step dt)")
    parser.add_argument("--json", action="store_true", help="one JSON object per segment, then {\"total\": ...}")
    parser.add_argument("--segments", type=segment_list, metavar="LIST", help="only these segments, e.g. 3,4")
    parser.add_argument("--time-limit", type=positive_number, metavar="S",
                        help="stop a segment's trajectory planning after S seconds (reported as not converged)")
    parser.add_argument("--resolution", type=positive_number, default=DEFAULT_RESOLUTION_M, metavar="M",
                        help=f"collision check: largest robot motion between samples (default {DEFAULT_RESOLUTION_M} m)")
    parser.add_argument("--knots", action="store_true", help="with --json: include the knots (and times, velocities)")
    return parser.parse_args(argv)


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    robot = built_robot("plan")
    if robot is None:
        return EXIT_USAGE
    scenario = scenario_or_none(args.scenario, robot, "plan")
    if scenario is None:
        return EXIT_USAGE
    segments = None
    if args.segments:
        bad = [s for s in args.segments if s > scenario.num_segments]
        if bad:
            print(f"plan: --segments: the scenario has {scenario.num_segments} segments, no segment {bad[0]}",
                  file=sys.stderr)
            return EXIT_USAGE
        segments = [s - 1 for s in args.segments]
    if args.time_limit:
        scenario = replace(scenario, settings=replace(scenario.settings, time_limit_s=args.time_limit))
    plans = []
    try:
        for plan in iter_plans(scenario, robot, args.solver, not args.no_temporal, segments, args.resolution):
            plans.append(plan)
            if args.json:
                print(json.dumps(segment_record(plan, args.knots)), flush=True)
    except OmplError as error:          # workcell._ompl not built
        print(f"plan: --solver {args.solver}: {error}", file=sys.stderr)
        return EXIT_USAGE
    if args.json:
        print(json.dumps(total_record(plans)), flush=True)
    else:
        print_table(plans)
    return EXIT_OK if all(p.status == "success" for p in plans) else EXIT_FAILED


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:              # the reader stopped early (| head): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(EXIT_FAILED)
