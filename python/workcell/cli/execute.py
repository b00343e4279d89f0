"""The planning loop's executor as a process (thesis 7.4, Fig. 7.10; workcell.trials.planning):

    python -m workcell.cli.execute --scenario python/workcell/planning/scenarios/fig7_8.yaml [--json]

Run beside a cell with perception and the planner (launch/planning.yaml, launch/demo_planning.yaml).
Exit code 0 when every segment was planned, executed and reached without contact, 1 otherwise,
2 for a bad command line, scenario or scene. docs/planning.md.
"""
import os

# One BLAS thread, as the planner (small problems).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from workcell import paths  # noqa: E402
from workcell.cli import built_robot, nonnegative_number, positive_number, segment_list  # noqa: E402
from workcell.node import Node, NodeError, add_node_arguments  # noqa: E402
from workcell.trials import TrialError  # noqa: E402
from workcell.trials.planning import (Clearance, Options, execute_scenario, load_true_geometry,  # noqa: E402
                                      report_total, result_rows)
from workcell.files import write_atomically

DEFAULT_SCENE = paths.scene("kinect_obstacles")


def _consecutive_segments(text):
    values = segment_list(text)
    if values != list(range(values[0], values[-1] + 1)):
        raise argparse.ArgumentTypeError(f"expected consecutive segments like 3,4 (each starts where the previous "
                                         f"one ended), not {text!r}")
    return tuple(values)


def _increasing_segments(text):
    values = segment_list(text)
    if values != sorted(set(values)):
        raise argparse.ArgumentTypeError(f"expected increasing segment numbers from 1, like 3,4, not {text!r}")
    return tuple(values)


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m workcell.cli.execute",
        description="Plan a scenario's path with the planner process against perception's obstacles and execute "
                    "it with rt_controller, segment by segment; report planning, tracking, waypoints and the "
                    "clearance to the scene's true geometry (docs/planning.md).")
    add_node_arguments(parser, default_name="executor")
    parser.add_argument("--scenario", required=True, type=Path, metavar="FILE",
                        help="scenario file: start, waypoints, steps per segment, d_min (its obstacles are not used)")
    parser.add_argument("--scene", type=Path, default=DEFAULT_SCENE, metavar="FILE",
                        help="sim_bridge scene with the true geometry for the clearance "
                             "(default sim_bridge/scenes/kinect_obstacles.yaml)")
    parser.add_argument("--segments", type=_consecutive_segments, default=(), metavar="LIST",
                        help="only these consecutive segments, e.g. 3,4 (the robot first moves to the start of "
                             "the first)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per segment, then {\"total\": ...}")
    parser.add_argument("--report", type=Path, metavar="FILE", help="write the whole report as JSON to FILE")
    parser.add_argument("--results", type=Path, metavar="FILE",
                        help="write the demo's result rows [step, measured, goal, ok] as JSON to FILE")
    parser.add_argument("--expect-obstacles", default="", metavar="NAMES",
                        help="scene objects perception should find (comma-separated), for the results' row")
    parser.add_argument("--blocked", type=_increasing_segments, default=(), metavar="LIST",
                        help="segments whose planner time and iterations get a results row (e.g. 3,4)")
    parser.add_argument("--inflation", type=nonnegative_number, default=0.02, metavar="M",
                        help="perception's inflation, removed when comparing sizes with the scene (default 0.02)")
    parser.add_argument("--joint-tolerance", type=positive_number, default=2e-3, metavar="RAD",
                        help="a waypoint is reached when every joint is this close (default 0.002 rad) ...")
    parser.add_argument("--tcp-tolerance", type=positive_number, default=2e-3, metavar="M",
                        help="... and the TCP this close (default 0.002 m), after settling")
    parser.add_argument("--settle", type=positive_number, default=0.3, metavar="S",
                        help="controller time after STATE_DONE before measuring (default 0.3 s)")
    parser.add_argument("--plan-timeout", type=positive_number, default=30.0, metavar="S",
                        help="wall time to wait for each PLAN_RESULT (default 30 s)")
    parser.add_argument("--cell-timeout", type=positive_number, default=30.0, metavar="S",
                        help="wall time to wait for CONTROLLER_STATUS, for obstacles and for the planner "
                             "(default 30 s)")
    parser.add_argument("--planner-name", default="planner", metavar="NAME",
                        help="the planner node's name on NODE_STATUS, waited for before the first request "
                             "(default planner)")
    parser.add_argument("--min-obstacles", type=int, default=1, metavar="N",
                        help="wait for an obstacle list with at least N obstacles (default 1; 0: any list)")
    return parser


def _write_json(path, data):
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, json.dumps(data, indent=1, default=_json_value))


def _json_value(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    raise TypeError(type(value).__name__)


def _clean(value):
    """inf -> None, so the JSON stays standard."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def main(argv=None):
    args = build_parser().parse_args(argv)
    robot = built_robot("the executor")
    if robot is None:
        return 2
    from workcell.planning.problem import ScenarioError, load_scenario
    try:
        scenario = load_scenario(args.scenario, robot)
        truth = Clearance(robot, load_true_geometry(args.scene))
    except (ScenarioError, TrialError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.segments and max(args.segments) > scenario.num_segments:
        print(f"error: --segments {max(args.segments)}: {args.scenario} has {scenario.num_segments} segments",
              file=sys.stderr)
        return 2
    options = Options(joint_tolerance_rad=args.joint_tolerance, tcp_tolerance_m=args.tcp_tolerance,
                      settle_s=args.settle, plan_timeout_s=args.plan_timeout, cell_timeout_s=args.cell_timeout,
                      min_obstacles=max(0, args.min_obstacles), inflation_m=args.inflation, segments=args.segments,
                      planner_name=args.planner_name)
    log = (lambda text: print(f"executor: {text}", file=sys.stderr, flush=True)) if args.json else \
        (lambda text: print(f"executor: {text}", flush=True))
    try:
        node = Node(args.name, args.lcm_url)
    except NodeError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    report = {"scenario": scenario.name, "segments": [], "error": None}
    with node:
        try:
            report = execute_scenario(node, robot, scenario, truth, options, log)
        except TrialError as error:
            report["error"] = str(error)
            log(f"error: {error}")
    report.setdefault("total", report_total(report, len(args.segments or range(scenario.num_segments))))
    report = _clean(report)
    if args.json:
        for segment in report["segments"]:
            print(json.dumps(segment), flush=True)
        print(json.dumps({"total": report["total"], "error": report.get("error")}), flush=True)
    if args.report:
        _write_json(args.report, report)
    if args.results:
        expected = tuple(n for n in args.expect_obstacles.split(",") if n)
        solid = [o.name for o in truth.objects if o.kind != "plane"]
        rows = result_rows(report, expected, args.blocked, solid)
        if report.get("error"):
            rows.append(("executor: ran to the end", report["error"][:40], "no error", False))
        _write_json(args.results, [list(r[:3]) + [bool(r[3])] for r in rows])
    ok = report["total"]["success"] and not report.get("error")
    log("every segment planned, executed and reached without contact" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
