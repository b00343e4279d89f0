"""`tools/workcell program`: taught programs (workcell.programming.program; docs/programming.md).

    tools/workcell program show FILE [--png OUT]
    tools/workcell program run FILE [--planner] [--lcm-url URL] [--key-file FILE] [--json]
    tools/workcell program run FILE --cell [--scene NAME] [--planner] [--workdir DIR] [--json]

`show` prints the waypoints and the steps and plots the TCP path the steps take (PNG; default
FILE with .png for .yaml). `run` executes the steps through rt_controller (and the gripper) of a
running cell, or, with --cell, of a lockstep cell it starts itself (launch/cell_lockstep.yaml on
--scene, default empty_cell; with --planner launch/planning.yaml in lockstep, whose planner moves
around the obstacles perception sees). With --planner the joint moves go through the CFS planner
(PLAN_REQUEST); the taught paths are executed as taught. Each step prints its time and, for a
path, its largest deviation from the programmed lines.

Exit codes: 0 done, 1 the cell failed or a step failed, 2 a program file that cannot be used or a
usage error.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

WHO = "tools/workcell program"


def build_parser():
    parser = argparse.ArgumentParser(prog=WHO, description="Show or run a taught program file.")
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("show", help="print the waypoints and steps, plot the path to a PNG")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--png", metavar="OUT", help="the plot (default: FILE with .png)")
    r = sub.add_parser("run", help="execute the program through the controller")
    r.add_argument("file", metavar="FILE")
    r.add_argument("--planner", action="store_true", help="joint moves through the CFS planner (PLAN_REQUEST)")
    r.add_argument("--cell", action="store_true", help="start a lockstep cell for the run")
    r.add_argument("--scene", default="empty_cell", help="with --cell: the sim_bridge scene (default empty_cell)")
    r.add_argument("--workdir", metavar="DIR", help="with --cell: the cell's output files (default: a temporary folder)")
    r.add_argument("--lcm-url", metavar="URL", help="the cell's LCM URL (default $LCM_DEFAULT_URL)")
    r.add_argument("--key-file", metavar="FILE", help="the cell's command key (rt_controller --command-key)")
    r.add_argument("--json", action="store_true", help="the last line is one JSON object with the report")
    return parser


def load(path, robot):
    from workcell.programming import program
    try:
        return program.load(path, robot=robot)
    except program.ProgramError as error:
        print(f"{WHO}: {error}", file=sys.stderr)
        return None


def main(argv=None):
    args = build_parser().parse_args(argv)
    from workcell.cli import built_robot
    robot = built_robot(WHO)
    if robot is None:
        return 1
    prog = load(args.file, robot)
    if prog is None:
        return 2
    if args.command == "show":
        return show(prog, args, robot)
    return run(prog, args, robot)


# ---- show ----------------------------------------------------------------------------------------

def table(prog) -> str:
    from workcell.programming import program as P
    from workcell.programming.run import describe
    lines = [f"program {prog.name}: {len(prog.waypoints)} waypoints, {len(prog.steps)} steps", "",
             f"{'waypoint':<14} {'x mm':>8} {'y mm':>8} {'z mm':>8}   {'joints (deg)':<48}"]
    for w in prog.waypoints:
        x, y, z = w.position * 1e3
        lines.append(f"{w.name:<14} {x:8.1f} {y:8.1f} {z:8.1f}   " + " ".join(f"{math.degrees(q):7.1f}" for q in w.joints))
    lines += ["", f"{'step':>4} {'line':>5}  what"]
    for i, s in enumerate(prog.steps, start=1):
        detail = ""
        if isinstance(s, P.PathStep):
            detail = f": {', '.join(s.points)}" + (f"; {s.speed:g} m/s" if s.speed is not None else "") + \
                     (f"; blend {s.blend * 1e3:g} mm" if s.blend is not None else "")
        elif isinstance(s, P.Move) and s.speed is not None:
            detail = f" at {s.speed:g} of the joint speed limits"
        lines.append(f"{i:>4} {s.line:>5}  {describe(s)}{detail}")
    return "\n".join(lines)


def planned_path(prog, robot):
    """The TCP positions the steps visit, in order: [(kind, (n, 3) positions)] from the first
    waypoint reached (a move's line is its joints' straight line, drawn through FK)."""
    from workcell.programming import program as P
    parts, here = [], None
    for s in prog.steps:
        if isinstance(s, P.Move):
            goal = prog.waypoint(s.target).joints
            if here is not None:
                qs = np.linspace(here, goal, 30)
                parts.append(("move", np.array([robot.frame_pose(q)[:3, 3] for q in qs])))
            else:
                parts.append(("move", np.array([robot.frame_pose(goal)[:3, 3]])))
            here = goal
        elif isinstance(s, P.PathStep):
            start = [robot.frame_pose(here)[:3, 3]] if here is not None else []
            parts.append(("path", np.array(start + [prog.waypoint(n).position for n in s.points])))
            here = prog.waypoint(s.points[-1]).joints
    return parts


def show(prog, args, robot):
    print(table(prog))
    png = Path(args.png) if args.png else Path(args.file).with_suffix(".png")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from workcell.files import save_figure
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
        for kind, pts in planned_path(prog, robot):
            style = dict(color="tab:blue", lw=1.5) if kind == "path" else dict(color="tab:gray", lw=1, ls="--")
            ax.plot(*pts.T, **style)
        for w in prog.waypoints:
            ax.scatter(*w.position, color="black", s=10)
            ax.text(*w.position, f" {w.name}", fontsize=7)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        span = np.ptp(np.array([w.position for w in prog.waypoints]), axis=0)
        ax.set_box_aspect(np.maximum(span, 0.1 * span.max() + 1e-3))  # metres alike on every axis
        ax.set_title(f"{prog.name}: paths (solid), joint moves (dashed)")
        save_figure(fig, png, dpi=110)
        plt.close(fig)
    except OSError as error:
        print(f"{WHO}: cannot write the plot {png}: {error.strerror or error}", file=sys.stderr)
        return 1
    print(f"\nplot: {png}")
    return 0


# ---- run -----------------------------------------------------------------------------------------

def run(prog, args, robot):
    from workcell.cell import CellError
    from workcell.programming import program as P

    uses_gripper = any(isinstance(s, P.Gripper) for s in prog.steps)
    try:
        if args.cell:
            report = run_in_cell(prog, args, robot, uses_gripper)
        else:
            report = run_live(prog, args, robot, uses_gripper)
    except CellError as error:
        print(f"{WHO}: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{WHO}: interrupted; the controller finishes or holds its last command", file=sys.stderr)
        return 1
    paths = [s for s in report.steps if s.kind == "path" and math.isfinite(s.deviation_m)]
    if paths:
        print(f"paths: max deviation from the programmed lines {max(s.deviation_m for s in paths) * 1e3:.2f} mm")
    if args.json:
        print(json.dumps({"ok": report.ok, "error": report.error,
                          "steps": [{"step": s.index + 1, "kind": s.kind, "line": s.line, "mode": s.mode,
                                     "duration_s": s.duration_s,
                                     "deviation_m": s.deviation_m if math.isfinite(s.deviation_m) else None,
                                     "error": s.error} for s in report.steps]}))
    if not report.ok:
        print(f"{WHO}: {report.error}", file=sys.stderr)
        return 1
    return 0


def _run(prog, controller, gripper, planner, robot, uses_gripper):
    from workcell.programming.run import run_program
    controller.wait_ready(settle=0.0)
    if uses_gripper and gripper is not None and (gripper.status is None or not gripper.status.homed):
        gripper.waiting.wait(lambda: gripper.status is not None, "no GRIPPER_STATUS (is the gripper there?)")
        if not gripper.status.homed:
            gripper.home()
    return run_program(prog, controller, gripper, planner, robot=robot)


def run_live(prog, args, robot, uses_gripper):
    from workcell.cell import CellError, ControllerClient, GripperClient, PlannerClient
    from workcell.node import Node, NodeError
    try:
        node = Node("program", args.lcm_url, follow_sim_clock=False)
    except NodeError as error:
        raise CellError(str(error)) from None
    with node:
        controller = ControllerClient(node, key_file=args.key_file)
        gripper = GripperClient(node, controller.waiting)
        planner = None
        if args.planner:
            planner = PlannerClient(node, controller.waiting)
            planner.wait_running(30.0)
        return _run(prog, controller, gripper, planner, robot, uses_gripper)


def run_in_cell(prog, args, robot, uses_gripper):
    import tempfile
    from workcell import paths
    from workcell.cell import CellError, LockstepCell, PlannerClient
    from workcell.trials import cell_overrides

    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="workcell-program-"))
    if args.planner:
        launch, overrides = "planning", {"mode": "lockstep", "max_speed": "1"}
        if args.scene != "empty_cell":
            overrides["scene"] = args.scene
    else:
        try:
            scene_file = paths.scene(args.scene)
        except Exception as error:
            raise CellError(f"--scene {args.scene}: {error}") from None
        launch, overrides = "cell_lockstep", cell_overrides(scene_file)
    print(f"starting a lockstep cell ({launch}; output in {workdir}) ...", flush=True)
    with LockstepCell(launch, overrides=overrides, workdir=workdir) as cell:
        planner = None
        if args.planner:
            planner = PlannerClient(cell.node, cell.controller.waiting)
            planner.wait_running(60.0)
        cell.controller.wait_ready()
        return _run(prog, cell.controller, cell.gripper, planner, robot, uses_gripper)


if __name__ == "__main__":
    sys.exit(main())
