"""The main demo (`tools/workcell demo`): what the stack can do today, done for real.

What the demo does:

1. loads the FANUC LR Mate 200iD/7L model (URDF + drive train + collision capsules);
2. plans a straight-line tool move above a table by analytic IK (nearest branch at each sample),
   checks joint position and speed limits, the motor torques of eqs. (2.3)-(2.4) against the
   amplifier limits, and the clearance between the robot's capsules and obstacles;
3. launches the cell from launch/demo.yaml — lcm-logger, rt_controller, sim_bridge (lockstep) and
   the scripted scenario `workcell.demo_scenario` — which holds the arm, drives it to the path and
   along it as a timed joint trajectory, reads the F/T sensor, homes the gripper, sends a NaN
   command that must be refused, and identifies the tool's payload with ft_calibrate;
4. reads the log back (every DSA_STATUS tick present, in order) and plots joint positions and the
   F/T force into PNGs next to it;
5. closes the planning loop from launch/demo_planning.yaml — rt_controller, sim_bridge with the
   kinect_obstacles scene (lockstep), perception, the planner process and the executor
   (`workcell.planning.execute`): perception finds the pink box and the black cylinder in the
   Kinect's images, the planner plans the five segments of the Fig. 7.8 scenario around them,
   rt_controller executes each, and the executor measures the motion against the scene's true
   geometry.

It prints a summary table — what ran, the figures, where the log and plots are — and exits 0
only when every step met its figure. Learning in the emulator and grasping do not exist yet; the
demo says so.
"""
import argparse
import datetime
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

import workcell
from workcell import _core

DEFAULT_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
ROOT = Path(__file__).resolve().parents[2]
NOT_YET = "learning (RLTT) in the emulator (learn, reproduce, trials), grasping (CPD)"


def straight_line(start, goal, duration, rate):
    """Tool poses along a straight line with a quintic time scaling (zero end velocity/acceleration)."""
    t = np.arange(0.0, duration + 0.5 / rate, 1.0 / rate)
    s = t / duration
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    poses = []
    for si in s:
        T = start.copy()
        T[:3, 3] = (1 - si) * start[:3, 3] + si * goal[:3, 3]
        poses.append(T)
    return t, poses


def scene_obstacles():
    table = np.eye(4)
    table[2, 3] = 0.0  # the table top is the robot's mounting plane
    box = np.eye(4)
    box[:3, 3] = [0.45, -0.30, 0.10]
    return {
        "table": _core.Obstacle.plane(table),
        "box": _core.Obstacle.box(box, [0.08, 0.08, 0.10]),
        "post": _core.Obstacle.capsule(_translation([0.30, 0.35, 0.25]), 0.25, 0.03),
    }


def _translation(p):
    T = np.eye(4)
    T[:3, 3] = p
    return T


# A pick-and-place style move: tool pointing down, 0.5 m across the table at 0.30 m height, 2 s.
LINE_START, LINE_GOAL = [0.45, 0.25, 0.30], [0.45, -0.25, 0.30]
IK_SEED = [0.5, 0.3, -0.2, 0.0, -1.2, 0.0]


def plan_straight_tool_path(robot, rate=100.0):
    """The demo's path: times t, joint path (k x 6, IK nearest branch per sample) and velocities.

    Stops early (fewer samples than times) if a sample has no IK solution."""
    start, goal = _line_poses()
    t, poses = straight_line(start, goal, duration=2.0, rate=rate)
    seed, path = np.array(IK_SEED), []
    for T in poses:
        q = robot.ik_nearest(T, seed)
        if q is None:
            break
        path.append(q)
        seed = q
    path = np.array(path)
    qd = np.gradient(path, t[1] - t[0], axis=0) if len(path) > 1 else np.zeros_like(path)
    return t[: len(path)], path, qd


def offline_checks(robot):
    """Steps 1-2: the model, and the path's IK, limits, motor torques and clearance."""
    rows = []  # (step, figure, goal, ok)
    m = robot.model
    flange = robot.frame_pose(np.zeros(m.dof), "flange")[:3, 3]
    rows.append(("model: zero-pose flange (m)", f"({flange[0]:.3f}, {flange[1]:.3f}, {flange[2]:.3f})",
                 "(0.550, 0.000, 0.805)", np.allclose(flange, [0.55, 0.0, 0.805], atol=1e-12)))
    t, path, qd = plan_straight_tool_path(robot)
    n_samples = int(round(2.0 * 100)) + 1
    rows.append(("IK: path samples solved", f"{len(path)}/{n_samples}", "all", len(path) == n_samples))
    if len(path) < n_samples:
        return rows
    _, poses = straight_line(*_line_poses(), duration=2.0, rate=100.0)
    tool_error = max(np.linalg.norm(robot.frame_pose(q)[:3, 3] - T[:3, 3]) for q, T in zip(path, poses))
    rows.append(("IK: max tool position error (m)", f"{tool_error:.1e}", "< 1e-9", tool_error < 1e-9))
    qdd = np.gradient(qd, t[1] - t[0], axis=0)
    in_limits = np.all((path >= m.lower_limits) & (path <= m.upper_limits))
    rows.append(("path: joint positions within limits", "yes" if in_limits else "no", "yes", bool(in_limits)))
    speed_ratio = np.max(np.abs(qd) / m.velocity_limits)
    rows.append(("path: peak joint speed / limit", f"{speed_ratio:.2f}", "< 1", speed_ratio < 1.0))
    tau_m = np.array([robot.motor_torque(q, v, a) for q, v, a in zip(path, qd, qdd)])
    torque_ratio = np.max(np.abs(tau_m) / m.motor_torque_limit)
    worst_axis = int(np.argmax(np.max(np.abs(tau_m), axis=0) / m.motor_torque_limit)) + 1
    rows.append((f"path: peak motor torque / limit (J{worst_axis})", f"{torque_ratio:.2f}", "< 1", torque_ratio < 1.0))
    obstacles = list(scene_obstacles().values())
    # The base turret capsule stands on the table by construction; measure the moving links only.
    moving = [c for c, cap in enumerate(m.capsules) if cap.link >= 2]
    clearance = min(robot.distances(q, obstacles)[c * len(obstacles) + o].distance
                    for q in path for c in moving for o in range(len(obstacles)))
    rows.append(("path: min clearance links 2-6 to obstacles (m)", f"{clearance:.3f}", "> 0.03", clearance > 0.03))
    return rows


def _line_poses():
    """The line's start and goal tool poses: tool z pointing down."""
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    start, goal = np.eye(4), np.eye(4)
    start[:3, :3] = goal[:3, :3] = down
    start[:3, 3], goal[:3, 3] = LINE_START, LINE_GOAL
    return start, goal


def run_cell(lcm_url, run_dir, linger):
    """Step 3: launch/demo.yaml — the processes, the scenario, the logger. Returns (rows, exit code)."""
    results = run_dir / "results.json"
    command = [sys.executable, "-m", "workcell.launch", str(ROOT / "launch" / "demo.yaml"), "--lcm-url", lcm_url,
               "--set", f"run_dir={run_dir}", "--set", f"linger={linger}", "--timeout", str(300 + linger)]
    print(f"\n$ {' '.join(command[1:])}", flush=True)
    code = subprocess.call(command, env=dict(os.environ, WORKCELL_BUILD_DIR=workcell.BUILD_DIR))
    rows = []
    if results.exists():
        rows = [tuple(r) for r in json.loads(results.read_text())]
    rows.append(("launch: every process ended cleanly", f"exit {code}", "exit 0", code == 0))
    return rows


def run_planning_cell(lcm_url, run_dir):
    """Step 5: launch/demo_planning.yaml, the closed loop Kinect -> perception -> planner ->
    rt_controller -> emulator. Returns the executor's rows and the launch's."""
    results = run_dir / "planning_results.json"
    command = [sys.executable, "-m", "workcell.launch", str(ROOT / "launch" / "demo_planning.yaml"),
               "--lcm-url", lcm_url, "--set", f"run_dir={run_dir}", "--timeout", "120"]
    print(f"\n$ {' '.join(command[1:])}", flush=True)
    code = subprocess.call(command, env=dict(os.environ, WORKCELL_BUILD_DIR=workcell.BUILD_DIR))
    rows = [tuple(r) for r in json.loads(results.read_text())] if results.exists() else []
    rows.append(("launch (planning): every process ended cleanly", f"exit {code}", "exit 0", code == 0))
    return rows


def check_log(run_dir):
    """Step 4: the log read back, and plots of it. Returns (rows, log path, plot paths)."""
    from workcell import logfile, plot

    logs = sorted(run_dir.glob("*.lcmlog"))
    if not logs:
        return [("log: written by lcm-logger", "no log", "a log", False)], None, []
    log = logs[-1]
    summary = logfile.summarize(log)
    counts = {name: c.count for name, c in summary.channels.items()}
    ticks = logfile.read_channel(log, "DSA_STATUS").field("seq") if counts.get("DSA_STATUS") else np.array([0])
    published = int(ticks[-1] - ticks[0] + 1)  # sim_bridge numbers its ticks without gaps
    share = len(ticks) / published
    rows = [("log: channels recorded", f"{len(counts)} channels, {sum(counts.values())} msgs", ">= 6 channels",
             len(counts) >= 6),
            # UDP: a logger that loses the CPU for a while loses packets; say how many.
            # 99 %, not 100: on a loaded 2-core VM the logger loses the core for long enough that
            # its socket overflows now and then (measured 99.5-100 %); the row says how many.
            ("log: DSA_STATUS ticks recorded", f"{len(ticks)}/{published} ({100 * share:.2f} %)", ">= 99 %",
             share >= 0.99)]
    plots = []
    for channel, fields, name in (("CONTROLLER_STATUS", ["joint_position", "joint_reference"], "joints"),
                                  ("FT_WRENCH", ["force", "torque"], "ft")):
        if counts.get(channel):
            out = run_dir / f"{name}.png"
            plot.plot_channel(logfile.read_channel(log, channel), fields, out, title=f"demo: {channel}")
            plots.append(out)
    rows.append(("plots: written from the log", f"{len(plots)} PNG", "2 PNG", len(plots) == 2))
    return rows, log, plots


def run(lcm_url, linger=0.0, logs_dir=None):
    robot = _core.Robot()
    m = robot.model
    print(f"workcell demo: robot '{m.name}', {m.dof} joints, tool frame '{m.tool_frame}'")
    print(f"  not built yet: {NOT_YET}; the first path below comes from IK, the planning step's from the planner.")
    rows = offline_checks(robot)
    log, plots = None, []
    if all(r[3] for r in rows):
        run_dir = Path(logs_dir or ROOT / "logs") / f"demo-{datetime.datetime.now():%Y%m%d-%H%M%S}"
        run_dir.mkdir(parents=True, exist_ok=True)
        rows += run_cell(lcm_url, run_dir, linger)
        log_rows, log, plots = check_log(run_dir)
        rows += log_rows
        rows += run_planning_cell(lcm_url, run_dir)
    print("\nran: lcm-logger, rt_controller, sim_bridge (lockstep), demo_scenario, ft_calibrate; then rt_controller, "
          "sim_bridge (kinect_obstacles, lockstep), perception, planner, executor")
    print(f"not there yet: {NOT_YET}")
    if log:
        print(f"log: {log}   (tools/workcell replay {log}; tools/workcell plot {log} CHANNEL FIELD)")
        print(f"plots: {', '.join(str(p) for p in plots)}")
    return _report(rows)


def _report(rows):
    width = max(len(r[0]) for r in rows)
    print(f"{'step'.ljust(width)}  {'measured':>26}  {'goal':>22}  ok")
    for step, figure, goal, ok in rows:
        print(f"{step.ljust(width)}  {figure:>26}  {goal:>22}  {'yes' if ok else 'NO'}")
    failed = [r[0] for r in rows if not r[3]]
    print("\nall steps met their figures" if not failed else f"\nFAILED: {', '.join(failed)}")
    return 0 if not failed else 1


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--lcm-url", default=os.environ.get("LCM_DEFAULT_URL") or DEFAULT_LCM_URL,
                        help="LCM URL (default: $LCM_DEFAULT_URL, else %(default)s)")
    parser.add_argument("--linger", type=float, default=0.0, metavar="S",
                        help="keep the cell running S more seconds at the end, to watch it in lcm-spy")
    parser.add_argument("--logs", metavar="DIR", help="folder for the run's log and plots (default: logs/)")
    args = parser.parse_args(argv)
    return run(args.lcm_url, args.linger, args.logs)


if __name__ == "__main__":
    sys.exit(main())
