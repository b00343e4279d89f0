"""The main demo (`tools/workcell demo`): what the stack can do today, done for real.

The stack has its robot model core, its LCM message types, the emulator of the cell's hardware
(sim_bridge) and the 1 kHz controller (rt_controller). What the demo does:

1. loads the FANUC LR Mate 200iD/7L model (URDF + drive train + collision capsules);
2. plans a straight-line tool move above a table by analytic IK (nearest branch at each sample),
   checks joint position and speed limits, the motor torques of eqs. (2.3)-(2.4) against the
   amplifier limits, and the clearance between the robot's capsules and the obstacles;
3. publishes the obstacles and the joint path on the live LCM bus and decodes what comes back;
4. starts sim_bridge (lockstep) and rt_controller on their own LCM port, drives the emulated arm
   to the path's start and along the path as a timed joint trajectory, reads the F/T sensor (the
   tool's weight), homes the gripper, then kills the controller and watches the amplifier's
   watchdog trip.

It prints a summary table and exits 0 only when every step met its figure. The planner, learner
and grasping processes do not exist yet; the demo says so.
"""
import argparse
import sys
import time

import numpy as np

import workcell
from workcell import _core, lcmtypes

DEFAULT_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"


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


def to_obstacle_message(name, o):
    msg = lcmtypes.obstacle_t()
    msg.id = name
    msg.shape = {
        _core.ShapeType.SPHERE: lcmtypes.obstacle_t.SHAPE_SPHERE,
        _core.ShapeType.CAPSULE: lcmtypes.obstacle_t.SHAPE_CAPSULE,
        _core.ShapeType.BOX: lcmtypes.obstacle_t.SHAPE_BOX,
        _core.ShapeType.PLANE: lcmtypes.obstacle_t.SHAPE_PLANE,
    }[o.type]
    msg.pose.position = list(o.pose[:3, 3])
    w, x, y, z = _quaternion(o.pose[:3, :3])
    msg.pose.orientation = [w, x, y, z]
    msg.radius, msg.half_length, msg.half_extents = o.radius, o.half_length, list(o.half_extents)
    return msg


def _quaternion(R):
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
    return w, x, y, z


def run(lcm_url):
    rows = []  # (step, figure, goal, ok)
    robot = _core.Robot()
    m = robot.model
    print(f"workcell demo: robot '{m.name}', {m.dof} joints, tool frame '{m.tool_frame}'")
    print("  not built yet: the launch/log tools, planning (CFS), learning (RLTT), grasping (CPD); the")
    print("  path below comes from IK, not from the planner, and runs on the emulator through rt_controller.\n")

    flange = robot.frame_pose(np.zeros(m.dof), "flange")[:3, 3]
    rows.append(("zero-pose flange (m)", f"({flange[0]:.3f}, {flange[1]:.3f}, {flange[2]:.3f})",
                 "(0.550, 0.000, 0.805)", np.allclose(flange, [0.55, 0.0, 0.805], atol=1e-12)))

    # A pick-and-place style move: tool pointing down, 0.5 m across the table at 0.30 m height.
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    start, goal = np.eye(4), np.eye(4)
    start[:3, :3] = goal[:3, :3] = down
    start[:3, 3] = [0.45, 0.25, 0.30]
    goal[:3, 3] = [0.45, -0.25, 0.30]
    n_solutions = len(robot.ik_all(start))
    rows.append(("IK solutions at the start pose", str(n_solutions), ">= 1", n_solutions >= 1))

    t, poses = straight_line(start, goal, duration=2.0, rate=100.0)
    seed = np.array([0.5, 0.3, -0.2, 0.0, -1.2, 0.0])
    path = []
    for T in poses:
        q = robot.ik_nearest(T, seed)
        if q is None:
            break
        path.append(q)
        seed = q
    path = np.array(path)
    reached = len(path) == len(poses)
    rows.append(("path samples solved by IK", f"{len(path)}/{len(poses)}", "all", reached))
    if not reached:
        return _report(rows)

    tool_error = max(np.linalg.norm(robot.frame_pose(q)[:3, 3] - T[:3, 3]) for q, T in zip(path, poses))
    rows.append(("max tool position error (m)", f"{tool_error:.1e}", "< 1e-9", tool_error < 1e-9))

    dt = t[1] - t[0]
    qd = np.gradient(path, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    in_limits = np.all((path >= m.lower_limits) & (path <= m.upper_limits))
    rows.append(("joint positions within limits", "yes" if in_limits else "no", "yes", bool(in_limits)))
    speed_ratio = np.max(np.abs(qd) / m.velocity_limits)
    rows.append(("peak joint speed / limit", f"{speed_ratio:.2f}", "< 1", speed_ratio < 1.0))

    tau_m = np.array([robot.motor_torque(q, v, a) for q, v, a in zip(path, qd, qdd)])
    torque_ratio = np.max(np.abs(tau_m) / m.motor_torque_limit)
    worst_axis = int(np.argmax(np.max(np.abs(tau_m), axis=0) / m.motor_torque_limit)) + 1
    rows.append((f"peak motor torque / limit (J{worst_axis})", f"{torque_ratio:.2f}", "< 1", torque_ratio < 1.0))

    obstacles = scene_obstacles()
    # The base turret capsule stands on the table by construction; measure the moving links only.
    moving = [c for c, cap in enumerate(m.capsules) if cap.link >= 2]
    n_obs = len(obstacles)
    clearance = min(robot.distances(q, list(obstacles.values()))[c * n_obs + o].distance
                    for q in path for c in moving for o in range(n_obs))
    rows.append(("min clearance links 2-6 to obstacles (m)", f"{clearance:.3f}", "> 0.03", clearance > 0.03))

    rows.append(_lcm_round_trip(lcm_url, robot, t, path, qd, qdd, obstacles))
    rows.extend(_emulator(robot, t, path, qd))
    return _report(rows)


def _lcm_round_trip(lcm_url, robot, t, path, qd, qdd, obstacles):
    import lcm

    bus = lcm.LCM(lcm_url)
    now = int(time.time() * 1e6)
    obs = lcmtypes.obstacle_list_t()
    obs.utime, obs.seq, obs.frame = now, 0, "base_link"
    obs.obstacles = [to_obstacle_message(name, o) for name, o in obstacles.items()]
    obs.num_obstacles = len(obs.obstacles)
    traj = lcmtypes.joint_trajectory_t()
    traj.utime = now
    traj.num_joints, traj.num_knots = robot.model.dof, len(path)
    traj.joint_names = robot.model.joint_names
    traj.time_from_start = list(t[: len(path)])
    traj.positions, traj.velocities, traj.accelerations = path.tolist(), qd.tolist(), qdd.tolist()

    received = {}
    expected = {"OBSTACLES": lcmtypes.obstacle_list_t, "DEMO_JOINT_PATH": lcmtypes.joint_trajectory_t}
    for channel, cls in expected.items():
        bus.subscribe(channel, lambda ch, data, cls=cls: received.__setitem__(ch, lcmtypes.decode(data, cls)))
    bus.publish("OBSTACLES", obs.encode())
    bus.publish("DEMO_JOINT_PATH", traj.encode())
    deadline = time.monotonic() + 2.0
    while len(received) < len(expected) and time.monotonic() < deadline:
        bus.handle_timeout(100)
    ok = (len(received) == 2 and received["OBSTACLES"].encode() == obs.encode()
          and received["DEMO_JOINT_PATH"].encode() == traj.encode())
    size = len(obs.encode()) + len(traj.encode())
    return (f"LCM round trip on {lcm_url.split('?')[0]}", f"{len(received)}/2 messages, {size} B",
            "2/2 identical", ok)


def _emulator(robot, t, path, qd):
    """Step 4: the emulated cell (sim_bridge) and the controller (rt_controller) in lockstep: the
    planned path executed on the emulated arm, the F/T sensor, the gripper, and the watchdog when
    the controller stops."""
    import os
    import random
    import signal
    import subprocess

    import lcm

    build = workcell.BUILD_DIR
    scene = os.path.join(workcell.MODEL_DIR, "..", "sim_bridge", "scenes", "empty_cell.yaml")
    url = f"udpm://239.255.76.67:{random.randint(20000, 60000)}?ttl=0"
    bus = lcm.LCM(url)
    got = {"status": [], "dsa": [], "ft": [], "gripper": []}
    bus.subscribe("CONTROLLER_STATUS", lambda _, d: got["status"].append(lcmtypes.decode(d, lcmtypes.controller_status_t)))
    bus.subscribe("DSA_STATUS", lambda _, d: got["dsa"].append(lcmtypes.decode(d, lcmtypes.dsa_status_t)))
    bus.subscribe("FT_WRENCH", lambda _, d: got["ft"].append(lcmtypes.decode(d, lcmtypes.wrench_t)))
    bus.subscribe("GRIPPER_STATUS", lambda _, d: got["gripper"].append(lcmtypes.decode(d, lcmtypes.gripper_status_t)))
    controller = subprocess.Popen([os.path.join(build, "rt_controller", "rt_controller"), "--lcm-url", url],
                                  stderr=subprocess.PIPE, text=True)
    time.sleep(0.3)
    sim = subprocess.Popen([os.path.join(build, "sim_bridge", "sim_bridge"), "--scene", scene, "--mode", "lockstep",
                            "--lcm-url", url, "--lockstep-timeout-ms", "50"], stderr=subprocess.PIPE, text=True)
    rows = []
    C = lcmtypes.controller_command_t

    def now():
        return got["dsa"][-1].utime * 1e-6 if got["dsa"] else 0.0

    def run_for(seconds, until=None):
        end, deadline = now() + seconds, time.monotonic() + 60
        while now() < end and time.monotonic() < deadline and not (until and until()):
            bus.handle_timeout(20)

    def command(seq, mode, **fields):
        c = C()
        c.seq, c.mode, c.speed_scale = seq, mode, 1.0
        for k, v in fields.items():
            setattr(c, k, v)
        c.num_joints = len(c.joint_target)
        bus.publish("CONTROLLER_COMMAND", c.encode())

    try:
        run_for(1.0)
        held = bool(got["status"]) and got["status"][-1].state != lcmtypes.controller_status_t.STATE_STOPPED
        # Go to the start of the planned path, then run the path as a timed joint trajectory.
        command(1, C.MODE_JOINT_TARGET, joint_target=list(path[0]))
        run_for(6.0, until=lambda: got["status"] and got["status"][-1].command_seq == 1
                and got["status"][-1].state == lcmtypes.controller_status_t.STATE_DONE)
        traj = lcmtypes.joint_trajectory_t()
        traj.num_joints, traj.num_knots = robot.model.dof, len(path)
        traj.joint_names = robot.model.joint_names
        traj.time_from_start = list(t[: len(path)])
        traj.positions, traj.velocities = path.tolist(), qd.tolist()
        traj.accelerations = np.zeros_like(path).tolist()
        first = len(got["status"])
        command(2, C.MODE_JOINT_TRAJECTORY, trajectory=traj)
        run_for(t[-1] + 0.5)
        moving = [s for s in got["status"][first:] if s.command_seq == 2]
        error = max((np.max(np.abs(np.array(s.joint_position) - np.array(s.joint_reference))) for s in moving), default=1.0)
        tcp_end = np.array(got["status"][-1].tcp_pose.position)
        goal = robot.frame_pose(path[-1])[:3, 3]
        rows.append(("emulator + rt_controller: path tracking error (rad)", f"{error:.1e}", "< 5e-3",
                     held and error < 5e-3))
        rows.append(("emulator + rt_controller: TCP at the path's end (mm off)", f"{1000 * np.linalg.norm(tcp_end - goal):.2f}",
                     "< 2", np.linalg.norm(tcp_end - goal) < 2e-3))
        weight = 9.81 * 0.57  # gripper and handle beyond the sensor (model/lrmate200id7l.urdf)
        force = np.mean([np.linalg.norm(w.force) for w in got["ft"][-200:]]) if got["ft"] else 0.0
        rows.append(("emulator: F/T reads the tool's weight (N)", f"{force:.2f}", f"{weight:.2f} +- 0.3",
                     abs(force - weight) < 0.3))
        home = lcmtypes.gripper_command_t()
        home.seq, home.action = 1, lcmtypes.gripper_command_t.ACTION_HOME
        bus.publish("GRIPPER_COMMAND", home.encode())
        run_for(0.5)
        g = got["gripper"][-1] if got["gripper"] else None
        rows.append(("emulator: gripper homed (width, mm)", f"{1000 * g.width:.1f}" if g else "-", "48.0",
                     bool(g and g.homed and abs(g.width - 0.048) < 1e-3)))
        controller.send_signal(signal.SIGKILL)  # the controller dies: the amplifier must trip
        deadline = time.monotonic() + 20
        while not (got["dsa"][-1].alarm & lcmtypes.dsa_status_t.ALARM_WATCHDOG) and time.monotonic() < deadline:
            bus.handle_timeout(20)
        tripped = bool(got["dsa"][-1].alarm & lcmtypes.dsa_status_t.ALARM_WATCHDOG)
        rows.append(("emulator: watchdog trips when the controller dies", "tripped" if tripped else "no", "tripped", tripped))
    finally:
        for p in (sim, controller):
            if p.poll() is None:
                p.terminate()
            p.communicate(timeout=30)
    return rows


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
    parser.add_argument("--lcm-url", default=DEFAULT_LCM_URL, help="LCM URL (default: %(default)s)")
    args = parser.parse_args(argv)
    return run(args.lcm_url)


if __name__ == "__main__":
    sys.exit(main())
