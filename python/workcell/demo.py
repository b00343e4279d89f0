"""The main demo (`tools/workcell demo`): what the stack can do today, done for real.

The stack has its robot model core, its LCM message types and the emulator of the cell's
hardware (sim_bridge). The 1 kHz controller (rt_controller) is not built yet: where the demo needs
a master for the servo amplifier it uses a small hold loop of its own, and says so. What it does:

1. loads the FANUC LR Mate 200iD/7L model (URDF + drive train + collision capsules);
2. plans a straight-line tool move above a table by analytic IK (nearest branch at each sample),
   checks joint position and speed limits, the motor torques of eqs. (2.3)-(2.4) against the
   amplifier limits, and the clearance between the robot's capsules and the obstacles;
3. publishes the obstacles and the joint path on the live LCM bus and decodes what comes back;
4. starts sim_bridge in lockstep on its own LCM port, holds the emulated arm with a PD loop on the
   motor encoders plus gravity feedforward from the model, reads the F/T sensor (the tool's
   weight), homes the gripper, then goes quiet and watches the amplifier's watchdog trip.

It prints a summary table and exits 0 only when every step met its figure.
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
    print("  not built yet: rt_controller (1 kHz servo): the path below is planned and checked against")
    print("  the model, not executed; the emulator is driven by the demo's own hold loop.\n")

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
    rows.extend(_emulator(robot))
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


class _HoldMaster:
    """Answers each DSA_STATUS like a minimal controller: PD on the motor encoders towards the
    configuration of the first status, plus the model's gravity torque through the gears."""

    def __init__(self, bus, robot):
        self.bus, self.robot = bus, robot
        self.n = robot.model.dof
        self.N = robot.model.gear_ratio
        self.target = None
        self.quiet = False
        self.last = None
        self.worst_error = 0.0
        self.count = 0

    def on_status(self, _, data):
        s = lcmtypes.decode(data, lcmtypes.dsa_status_t)
        self.last, self.count = s, self.count + 1
        q_m = np.array(s.motor_position)
        if self.target is None:
            self.target = q_m.copy()
        if s.servo_state == lcmtypes.dsa_status_t.SERVO_ON and self.count > 200:
            self.worst_error = max(self.worst_error, float(np.max(np.abs(q_m - self.target) / self.N)))
        if self.quiet:
            return
        g = self.robot.gravity_torque(q_m / self.N)
        c = lcmtypes.dsa_command_t()
        c.status_seq, c.seq, c.num_axes = s.seq, s.seq, self.n
        c.mode = lcmtypes.dsa_command_t.MODE_TORQUE
        c.motor_torque = list(0.3 * (self.target - q_m) - 0.002 * np.array(s.motor_velocity) + g / self.N)
        c.motor_current = [0.0] * self.n
        c.servo_on = True
        c.brake_release = [s.servo_state == lcmtypes.dsa_status_t.SERVO_ON] * self.n
        c.alarm_reset = False
        self.bus.publish("DSA_COMMAND", c.encode())


def _emulator(robot):
    """Step 4: the emulated cell in lockstep with the demo's hold loop."""
    import os
    import random
    import subprocess

    import lcm

    binary = os.path.join(workcell.BUILD_DIR, "sim_bridge", "sim_bridge")
    scene = os.path.join(workcell.MODEL_DIR, "..", "sim_bridge", "scenes", "empty_cell.yaml")
    url = f"udpm://239.255.76.67:{random.randint(20000, 60000)}?ttl=0"
    bus = lcm.LCM(url)
    master = _HoldMaster(bus, robot)
    wrenches, grippers = [], []
    bus.subscribe("DSA_STATUS", master.on_status)
    bus.subscribe("FT_WRENCH", lambda _, d: wrenches.append(lcmtypes.decode(d, lcmtypes.wrench_t)))
    bus.subscribe("GRIPPER_STATUS", lambda _, d: grippers.append(lcmtypes.decode(d, lcmtypes.gripper_status_t)))
    proc = subprocess.Popen([binary, "--scene", scene, "--mode", "lockstep", "--lcm-url", url,
                             "--lockstep-timeout-ms", "20"], stderr=subprocess.PIPE, text=True)
    rows = []
    try:
        def run_until(predicate, timeout):
            deadline = time.monotonic() + timeout
            while not predicate() and time.monotonic() < deadline and proc.poll() is None:
                bus.handle_timeout(20)
            return predicate()

        run_until(lambda: master.count >= 1500, 60)  # 1.5 s of simulated time under the hold
        home = lcmtypes.gripper_command_t()
        home.seq, home.action = 1, lcmtypes.gripper_command_t.ACTION_HOME
        bus.publish("GRIPPER_COMMAND", home.encode())
        run_until(lambda: master.count >= 2000, 60)
        held = master.last is not None and master.last.servo_state == lcmtypes.dsa_status_t.SERVO_ON
        rows.append(("emulator: arm held in lockstep (max joint error, rad)", f"{master.worst_error:.1e}",
                     "< 1e-2", held and master.worst_error < 1e-2))
        weight = 9.81 * 0.57  # gripper and handle beyond the sensor (model/lrmate200id7l.urdf)
        force = np.mean([np.linalg.norm(w.force) for w in wrenches[-200:]]) if wrenches else 0.0
        rows.append(("emulator: F/T reads the tool's weight (N)", f"{force:.2f}", f"{weight:.2f} +- 0.3",
                     abs(force - weight) < 0.3))
        homed = bool(grippers) and bool(grippers[-1].homed)
        rows.append(("emulator: gripper homed (width, mm)", f"{1000 * grippers[-1].width:.1f}" if grippers else "-",
                     "48.0", homed and abs(grippers[-1].width - 0.048) < 1e-3))
        master.quiet = True
        tripped = run_until(lambda: master.last.alarm & lcmtypes.dsa_status_t.ALARM_WATCHDOG, 30)
        rows.append(("emulator: watchdog trips when the master goes quiet", "tripped" if tripped else "no",
                     "tripped", bool(tripped)))
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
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
