"""The demo's scripted scenario: a node that drives the running cell and measures what it does.

`tools/workcell demo` starts it from launch/demo.yaml after sim_bridge and rt_controller, with
the logger recording everything. Run alone against any running cell (lockstep or real time):

    .venv/bin/python -m workcell.demo.scenario --results results.json [--lcm-url URL]

It commands the cell through workcell.cell's clients and waits on the controller's time (simulated
in lockstep), so in lockstep every figure is the same on every run. Each step is one row (step,
measured, goal, ok) in the JSON results file; the exit code is 0 only when every step met its goal.
With --linger S the cell is held S more seconds at the end, time to look at it in lcm-spy.
"""
import argparse
import math
import os
import subprocess
import sys

import numpy as np

from workcell import _core, lcmtypes, paths
from workcell.bus import default_url
from workcell.cell import CMD, STATUS, CellError, ControllerClient, GripperClient
from workcell.demo.cell import plan_straight_tool_path
from workcell.demo.part import write_rows
from workcell.node import Node, add_node_arguments

TOOL_MASS_KG = 0.57  # gripper, handle and fingers beyond the F/T sensor (model/lrmate200id7l.urdf)
GRAVITY = 9.81


class Scenario:
    """What the scenario sees of the cell: its node and the clients of the controller and the gripper."""

    def __init__(self, node):
        self.node = node
        self.controller = ControllerClient(node, keep_statuses=True)
        self.gripper = GripperClient(node, self.controller.waiting)

    def record_wrenches(self, seconds):
        """The F/T readings of the next `seconds` (subscribed only meanwhile: at 1 kHz, and several
        times faster in lockstep, decoding them all the time would starve the logger of CPU)."""
        wrenches = []
        sub = self.node.subscribe("FT_WRENCH", lcmtypes.wrench_t, wrenches.append)
        self.controller.wait_sim(seconds)
        self.node.unsubscribe(sub)
        return wrenches

    def q(self):
        return self.controller.joints()

    def tcp(self):
        return self.controller.tcp_position()


def _trajectory(robot, t, path, qd):
    traj = lcmtypes.joint_trajectory_t()
    traj.num_joints, traj.num_knots = robot.model.dof, len(path)
    traj.joint_names = robot.model.joint_names
    traj.time_from_start = list(t)
    traj.positions, traj.velocities = path.tolist(), qd.tolist()
    traj.accelerations = np.zeros_like(path).tolist()
    return traj


def run_steps(cell, lcm_url):
    """The scenario; yields (step, measured, goal, ok) rows as it goes."""
    controller = cell.controller
    try:
        controller.wait(lambda: controller.status is not None and controller.status.state != STATUS.STATE_STOPPED,
                        "CONTROLLER_STATUS with the servo on", 30.0)
        up = True
    except CellError:
        up = False
    yield ("cell up: controller status, servo on", "yes" if up else "no", "yes", up)
    if not up:
        return

    controller.wait_sim(1.0)  # brakes released, settled
    p0 = cell.tcp()
    controller.wait_sim(2.0)
    drift = np.linalg.norm(cell.tcp() - p0)
    yield ("hold: TCP drift over 2 s (mm)", f"{drift * 1e3:.3f}", "< 0.1", drift < 1e-4)

    robot = _core.Robot()
    t, path, qd = plan_straight_tool_path(robot)
    ack = controller.command(CMD.MODE_JOINT_TARGET, joint_target=list(path[0]))
    controller.run_to_done(ack, 10.0)
    start_error = float(np.max(np.abs(cell.q() - path[0])))
    yield ("joint target: at the path's start (mrad)", f"{start_error * 1e3:.2f}", "< 2", start_error < 2e-3)

    first = len(controller.statuses)
    ack = controller.command(CMD.MODE_JOINT_TRAJECTORY, trajectory=_trajectory(robot, t, path, qd))
    controller.wait_sim(t[-1] + 0.5)
    moving = [s for s in controller.statuses[first:] if s.command_seq == ack.seq]
    tracking = max((float(np.max(np.abs(np.array(s.joint_position) - np.array(s.joint_reference)))) for s in moving),
                   default=math.inf)
    yield ("trajectory: tracking error, 0.5 m tool line (mrad)", f"{tracking * 1e3:.2f}", "< 5", tracking < 5e-3)
    end = np.linalg.norm(cell.tcp() - robot.frame_pose(path[-1])[:3, 3])
    yield ("trajectory: TCP at the line's end (mm)", f"{end * 1e3:.2f}", "< 2", end < 2e-3)

    weight = TOOL_MASS_KG * GRAVITY
    wrenches = cell.record_wrenches(0.2)
    force = float(np.mean([np.linalg.norm(w.force) for w in wrenches])) if wrenches else 0.0
    yield ("F/T sensor: the tool's weight (N)", f"{force:.2f}", f"{weight:.2f} +- 0.3", abs(force - weight) < 0.3)

    try:
        width = cell.gripper.home().width
    except CellError:
        width = cell.gripper.status.width if cell.gripper.status else 0.0
    yield ("gripper: homed, fully open (mm)", f"{width * 1e3:.1f}", "48.0", abs(width - 0.048) < 1e-3)

    q = cell.q()
    ack = controller.command(CMD.MODE_JOINT_TARGET, joint_target=[0.0, math.nan, 0.0, 0.0, 0.0, 0.0])
    controller.wait_sim(0.5)
    refused = not ack.taken and "non-finite" in ack.rejection
    still = float(np.max(np.abs(cell.q() - q)))
    yield ("safety: NaN command refused, robot holds", f"'{ack.rejection[:28]}'", "refused, < 1 mrad",
           refused and still < 1e-3)

    yield _identify_payload(cell, lcm_url)


def _identify_payload(cell, lcm_url):
    """F/T identification (3.15)-(3.20) through the running controller: ft_calibrate moves the wrist."""
    out_file = os.path.join(os.environ.get("WORKCELL_DEMO_DIR", "."), "payload.yaml")
    # The calibration sends its own commands; the node stays out of the way but keeps its clock.
    proc = subprocess.Popen([paths.binary("rt_controller", "ft_calibrate"), "--output", out_file, "--lcm-url", lcm_url, "--settle", "0.5",
                             "--average", "0.3"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    while proc.poll() is None and not cell.node.stop_requested:
        cell.node.spin_once(0.05)
    if proc.poll() is None:
        proc.terminate()
    report = proc.communicate(timeout=30)[0]
    mass = None
    if proc.returncode == 0 and "mass " in report:
        mass = float(report.split("mass ")[1].split(" kg")[0])
    ok = mass is not None and abs(mass - TOOL_MASS_KG) < 0.02 * TOOL_MASS_KG
    return ("F/T identification: payload mass (kg)", f"{mass:.3f}" if mass is not None else report.strip()[-40:],
            f"{TOOL_MASS_KG} +- 2 %", ok)


def main(argv=None):
    parser = argparse.ArgumentParser(description="The demo's scripted scenario (see the module docstring).")
    add_node_arguments(parser, default_name="demo_scenario")
    parser.add_argument("--results", required=True, help="JSON file for the result rows")
    parser.add_argument("--linger", type=float, default=0.0, metavar="S",
                        help="hold the cell S more seconds at the end (to watch it in lcm-spy)")
    args = parser.parse_args(argv)
    lcm_url = args.lcm_url or default_url()
    rows = []
    with Node(args.name, lcm_url) as node:
        cell = Scenario(node)
        for row in run_steps(cell, lcm_url):
            rows.append(row)
            print(f"{row[0]}: {row[1]} (goal {row[2]}) {'ok' if row[3] else 'NOT MET'}", flush=True)
            write_rows(args.results, rows)  # after every step: nothing measured is lost
            if node.stop_requested:
                break
        if args.linger > 0 and not node.stop_requested:
            print(f"holding the cell {args.linger:.0f} s: tools/workcell spy --lcm-url '{lcm_url}'", flush=True)
            cell.controller.wait_sim(args.linger)
    return 0 if rows and all(r[3] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
