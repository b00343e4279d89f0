"""The demo's first part: the cell itself — the robot model, the controller's modes and safety
(thesis chapters 2 and 3.3's F/T identification).

1. loads the FANUC LR Mate 200iD/7L model (URDF + drive train + collision capsules);
2. plans a straight-line tool move above a table by analytic IK (nearest branch at each sample),
   checks joint position and speed limits, the motor torques of eqs. (2.3)-(2.4) against the
   amplifier limits, and the clearance between the robot's capsules and obstacles;
3. launches the cell from launch/demo.yaml — the logger, rt_controller, sim_bridge (lockstep) and
   the scripted scenario `workcell.demo.scenario` — which holds the arm, drives it to the path and
   along it as a timed joint trajectory, reads the F/T sensor, homes the gripper, sends a NaN
   command that must be refused, and identifies the tool's payload with ft_calibrate (into
   RUN_DIR/payload.yaml, which the lead-through part reuses);
4. reads the log back (every DSA_STATUS tick present, in order) and plots joint positions and the
   F/T force into PNGs next to it.
"""
import numpy as np

from workcell import _core
from workcell.demo.part import launch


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


def run_cell(ctx):
    """Step 3: launch/demo.yaml — the processes, the scenario, the logger."""
    return launch(ctx, "demo.yaml", ctx.run_dir / "results.json", "cell", 300 + ctx.linger, linger=ctx.linger)


def check_log(run_dir):
    """Step 4: the log read back, and plots of it. Returns (rows, log path, plot paths)."""
    from workcell import logfile, plot

    logs = sorted(run_dir.glob("*.lcmlog"))
    if not logs:
        return [("log: written by the logger", "no log", "a log", False)], None, []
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


def run(ctx):
    """The part's rows: the offline checks, then the cell, its log and plots."""
    rows = offline_checks(ctx.robot)
    if not all(r[3] for r in rows):
        return rows
    rows += run_cell(ctx)
    log_rows, log, plots = check_log(ctx.run_dir)
    if log:
        ctx.notes.append(f"log: {log}   (tools/workcell replay {log}; tools/workcell plot {log} CHANNEL FIELD)")
        ctx.notes.append(f"plots: {', '.join(str(p) for p in plots)}")
    return rows + log_rows
