"""Running a program (workcell.programming.program) through the controller, and the Cartesian
reproduction of a taught path (thesis section 3.3, Figs. 3.11-3.12).

    report = run_program(prog, cell.controller, cell.gripper)
    for step in report.steps: print(step.kind, step.deviation_m)

Each step, in order:
- `move`: MODE_JOINT_TARGET to the waypoint's joints at `speed` (rt_controller's rest-to-rest
  cubic within the joint speed limits). With a `planner` (PlannerClient), a CFS plan around the
  obstacles the planner knows, executed as MODE_JOINT_TRAJECTORY instead.
- `path` with blend 0: MODE_CARTESIAN_PATH through the waypoints' TCP poses: lines, orientation
  by slerp, a quintic time scaling per segment, so the arm comes to rest at every key point
  (rt_controller/src/cartesian_path.hpp). The segment times are set here from `speed` (the
  quintic's peak 1.875 L / h is the speed asked for), not from the controller's defaults.
- `path` with blend > 0: the same lines with each corner replaced by a quadratic Bezier that
  leaves and rejoins the lines `blend` m from the corner (at most half of either line), traversed
  at the constant `speed` with smooth (raised-cosine) speed-up and slow-down at the ends only;
  sampled, solved by the analytic IK nearest the previous sample (the taught configuration is
  kept), and sent as one MODE_JOINT_TRAJECTORY whose knots carry the joint velocities — the joint
  velocity reference of Fig. 3.12, without the stops. A corner cut this way lies at most
  blend * sin(turn / 2) / 2 from the corner: 3.5 mm for 1 cm at a right angle. Why not a blended
  mode in the controller: the IK and the trajectory are outside the 1 kHz loop here, checked
  against the joint speed limits (slowed down to stay within them) before anything moves, and the
  controller's trajectory mode already validates and tracks such a trajectory. A path longer than
  one trajectory carries (600 knots, at most 25 ms apart: about 12 s) is run as several, each
  ending at rest on a key point.
- `gripper`: a GRIPPER_COMMAND, then until the fingers stop.
- `wait`: that many seconds of the controller's time.

The report has per step the executed TCP path (from CONTROLLER_STATUS) and, for a path, its
largest deviation from the programmed polyline (start, key points). A step that fails ends the
run: the report says which and why (`report.error`), the arm holds where the controller left it.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from workcell import lcmtypes
from workcell.geometry import matrix_quaternion, quaternion_matrix

from . import keypoints as K
from . import program as P

DEFAULT_MOVE_SPEED = 0.5        # fraction of the joint speed limits
DEFAULT_PATH_SPEED = 0.1        # m/s
DEFAULT_BLEND = 0.0             # m
ANGULAR_SPEED = 0.5             # rad/s: the TCP's turn rate at most (with the linear speed)
ACCELERATION = 0.5              # m/s^2: the speed-up at the ends of a blended path (peak pi/2 of it)
JOINT_SPEED_FRACTION = 0.5      # of the URDF limits, as rt_controller's joint_speed_fraction
SAMPLE_DT = 0.01                # s between the blended path's knots (more when it is long) ...
MAX_KNOTS = 600                 # ... so that one trajectory fits the bus (~150 bytes a knot, 106 KB) ...
MAX_SAMPLE_DT = 0.025           # ... but never coarser: a 4 mm blend at 0.1 m/s (80 ms) keeps 3 knots
MAX_KNOT_STEP = 0.15            # rad: a larger joint step between knots is an IK branch change
SAME_POSE = (1e-5, 1e-4)        # m, rad: a key point this close to the one before is the same
PLANNER_STEPS = 30              # CFS horizon for a move
PLANNER_D_MIN = 0.02            # m: the clearance the planner keeps
PLANNER_TIMEOUT = 60.0          # s wall


class RunError(RuntimeError):
    """A step could not be prepared or executed; the message says which and why."""


# ---- the blended Cartesian path ---------------------------------------------------------------

def _poses_to_arrays(poses):
    p = np.array([np.asarray(T)[:3, 3] for T in poses], float)
    q = K.continuous_quaternions([matrix_quaternion(np.asarray(T)[:3, :3]) for T in poses])
    return p, q


def distinct(p, q):
    """Indices of the vertices that differ from the one before (SAME_POSE), the first kept."""
    keep = [0]
    for k in range(1, len(p)):
        if (np.linalg.norm(p[k] - p[keep[-1]]) > SAME_POSE[0]
                or K.quaternion_angle(q[k], q[keep[-1]]) > SAME_POSE[1]):
            keep.append(k)
    return keep


def blended_geometry(p, q, blend, resolution=5e-4):
    """The blended path (module docstring) through vertices p (n, 3), q (n, 4) as dense samples
    (positions, quaternions) about `resolution` m (or 0.2 deg) apart."""
    n = len(p)
    seg = np.diff(p, axis=0)
    L = np.linalg.norm(seg, axis=1)
    u = np.divide(seg, L[:, None], out=np.zeros_like(seg), where=L[:, None] > 1e-9)
    d = np.zeros(n)  # blend distance at each inner corner
    for k in range(1, n - 1):
        if L[k - 1] > 1e-9 and L[k] > 1e-9:
            d[k] = min(blend, 0.5 * L[k - 1], 0.5 * L[k])

    def seg_pose(k, s):
        """On segment k at distance s from its start: position, and the slerp at the same fraction."""
        f = np.clip(s / L[k], 0.0, 1.0) if L[k] > 1e-9 else s
        return p[k] + np.outer(np.atleast_1d(f), seg[k]), K.slerp(q[k], q[k + 1], np.atleast_1d(f))

    def count(length, angle):
        return max(2, int(math.ceil(max(length / resolution, angle / math.radians(0.2)))) + 1)

    ps, qs = [p[:1]], [q[:1]]
    for k in range(n - 1):
        a, b = d[k], L[k] - d[k + 1]
        angle = float(K.quaternion_angle(q[k], q[k + 1]))
        if L[k] > 1e-9:
            s = np.linspace(a, b, count(b - a, angle))[1:]
        else:  # a turn on the spot: the fraction runs 0 .. 1
            s = np.linspace(0.0, 1.0, count(0.0, angle))[1:]
        pp, qq = seg_pose(k, s)
        ps.append(pp)
        qs.append(qq)
        if k + 1 < n - 1 and d[k + 1] > 0:  # the corner at vertex k+1
            c, dd = p[k + 1], d[k + 1]
            E, X = c - dd * u[k], c + dd * u[k + 1]
            _, qE = seg_pose(k, L[k] - dd)
            _, qX = seg_pose(k + 1, dd)
            m = count(2 * dd, float(K.quaternion_angle(qE[0], qX[0])))
            t = np.linspace(0.0, 1.0, m)[1:]
            bez = (np.outer((1 - t) ** 2, E) + np.outer(2 * t * (1 - t), c) + np.outer(t ** 2, X))
            ps.append(bez)
            qs.append(K.slerp(qE[0], qX[0], t))
    return np.vstack(ps), K.continuous_quaternions(np.vstack(qs))


def time_profile(p, q, speed, angular_speed=ANGULAR_SPEED, acceleration=ACCELERATION):
    """Times (s) of dense path samples: each step at `speed` or slower so that the turn stays
    within `angular_speed`; a raised-cosine speed-up and slow-down at the ends (its peak
    acceleration pi/2 speed/ramp within `acceleration`)."""
    dp = np.linalg.norm(np.diff(p, axis=0), axis=1)
    da = K.quaternion_angle(q[1:], q[:-1])
    tau = np.r_[0.0, np.cumsum(np.maximum(dp / speed, da / angular_speed))]  # at full rate
    total = tau[-1]
    if total <= 0:
        return tau
    ramp = min(max(0.1, math.pi / 2 * speed / acceleration), total)
    # tau(t): the rate dtau/dt rises as (1 - cos(pi t / ramp)) / 2, holds 1, falls symmetrically;
    # the whole takes total + ramp. Inverted numerically on a fine grid of t.
    T = total + ramp
    t = np.linspace(0.0, T, max(2000, int(T / 1e-3)))
    up = t / 2 - ramp / (2 * math.pi) * np.sin(math.pi * t / ramp)
    tau_t = np.where(t < ramp, up, ramp / 2 + (t - ramp))
    down_t = T - t
    down = total - (down_t / 2 - ramp / (2 * math.pi) * np.sin(math.pi * down_t / ramp))
    tau_t = np.where(t > T - ramp, down, tau_t)
    tau_t = np.maximum.accumulate(tau_t)
    return np.interp(tau, tau_t, t)


def sample_path(p, q, times, dt):
    """Poses (4x4) at times 0, dt, ..., end along dense samples (p, q, times)."""
    end = float(times[-1])
    count = max(2, int(math.ceil(end / dt)) + 1)
    ts = np.linspace(0.0, end, count)
    idx = np.clip(np.searchsorted(times, ts, side="right") - 1, 0, len(times) - 2)
    span = np.maximum(times[idx + 1] - times[idx], 1e-12)
    f = np.clip((ts - times[idx]) / span, 0.0, 1.0)
    pos = p[idx] + f[:, None] * (p[idx + 1] - p[idx])
    quat = q[idx] + f[:, None] * (q[idx + 1] - q[idx])  # neighbours 0.2 deg apart: nlerp is slerp
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    poses = np.repeat(np.eye(4)[None], count, axis=0)
    for k in range(count):
        poses[k, :3, :3] = quaternion_matrix(*quat[k])
    poses[:, :3, 3] = pos
    return ts, poses


@dataclasses.dataclass
class JointPath:
    """A joint trajectory: times (s), positions, velocities, accelerations (knots x joints)."""
    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tcp: np.ndarray       # the TCP positions of the knots (m)
    slowed: float = 1.0   # how much slower than asked, to keep within the joint speed limits

    def message(self, joint_names):
        from workcell import lcmtypes
        t = lcmtypes.joint_trajectory_t()
        t.num_joints, t.num_knots = self.q.shape[1], len(self.time)
        t.joint_names = list(joint_names)
        t.time_from_start = [float(x) for x in self.time]
        t.positions = self.q.tolist()
        t.velocities = self.qd.tolist()
        t.accelerations = self.qdd.tolist()
        return t


def blended_joint_path(robot, q_start, poses, speed, blend, *, angular_speed=ANGULAR_SPEED,
                       acceleration=ACCELERATION, joint_speed_fraction=JOINT_SPEED_FRACTION) -> JointPath:
    """The blended path from the TCP of q_start through `poses` (4x4) as a joint trajectory:
    knot 0 is q_start, each next one the IK nearest the one before. RunError for a pose out of
    reach or a branch change (a singularity on the path)."""
    q_start = np.asarray(q_start, float)
    start = np.asarray(robot.frame_pose(q_start))
    p, q = _poses_to_arrays([start] + [np.asarray(T) for T in poses])
    keep = distinct(p, q)
    p, q = p[keep], q[keep]
    if len(p) == 1:
        z = np.zeros((2, len(q_start)))
        return JointPath(np.array([0.0, 0.05]), np.array([q_start, q_start]), z, z.copy(), np.array([p[0], p[0]]))
    dense_p, dense_q = blended_geometry(p, q, blend)
    times = time_profile(dense_p, dense_q, speed, angular_speed, acceleration)
    dt = max(SAMPLE_DT, times[-1] / (MAX_KNOTS - 1))
    ts, targets = sample_path(dense_p, dense_q, times, dt)
    qs = np.empty((len(ts), len(q_start)))
    qs[0] = q_start
    for k in range(1, len(ts)):
        sol = robot.ik_nearest(targets[k], qs[k - 1])
        if sol is None:
            x, y, z = targets[k][:3, 3]
            raise RunError(f"the path's pose at t = {ts[k]:.2f} s, TCP ({x:.3f}, {y:.3f}, {z:.3f}) m, is out of reach")
        sol = np.asarray(sol, float)
        step = float(np.max(np.abs(sol - qs[k - 1])))
        if step > MAX_KNOT_STEP:
            x, y, z = targets[k][:3, 3]
            raise RunError(f"the path passes a singularity near TCP ({x:.3f}, {y:.3f}, {z:.3f}) m at t = {ts[k]:.2f} s: "
                           f"the joints would jump {step:.2f} rad between knots")
        qs[k] = sol
    qd = np.gradient(qs, ts, axis=0)
    qd[0] = qd[-1] = 0.0
    limit = joint_speed_fraction * np.asarray(robot.model.velocity_limits, float)
    slowed = max(1.0, float(np.max(np.abs(qd) / limit)))
    ts = ts * slowed
    qd = qd / slowed
    qdd = np.gradient(qd, ts, axis=0)
    qdd[0] = qdd[-1] = 0.0
    return JointPath(ts, qs, qd, qdd, targets[:, :3, 3].copy(), slowed)


def chunks(start, poses, speed, longest=MAX_KNOTS * MAX_SAMPLE_DT * 0.8):
    """The path's poses in parts that each take at most about `longest` s at `speed` (so that a
    part's trajectory keeps MAX_SAMPLE_DT between knots within MAX_KNOTS); a long taught path then
    rests at the few key points where one part ends and the next begins."""
    parts, part, here, t = [], [], np.asarray(start), 0.0
    for T in poses:
        T = np.asarray(T)
        h = max(float(np.linalg.norm(T[:3, 3] - here[:3, 3])) / speed,
                P.rotation_angle(here[:3, :3].T @ T[:3, :3]) / ANGULAR_SPEED)
        if part and t + h > longest:
            parts.append(part)
            part, t = [], 0.0
        part.append(T)
        t += h
        here = T
    if part:
        parts.append(part)
    return parts


def segment_times(poses, speed, angular_speed=ANGULAR_SPEED, min_time=0.05):
    """MODE_CARTESIAN_PATH's path_time for key poses whose first is the current TCP: each segment
    as long as its quintic's peak (1.875 L / h, cartesian_path.hpp) needs to stay within `speed`
    and `angular_speed`. Returns the times of poses[1:] (the controller's time 0 is poses[0])."""
    out, t = [], 0.0
    for a, b in zip(poses[:-1], poses[1:]):
        L = float(np.linalg.norm(np.asarray(b)[:3, 3] - np.asarray(a)[:3, 3]))
        angle = P.rotation_angle(np.asarray(a)[:3, :3].T @ np.asarray(b)[:3, :3])
        t += max(min_time, 1.875 * max(L / speed, angle / angular_speed))
        out.append(t)
    return out


# ---- the report --------------------------------------------------------------------------------

@dataclasses.dataclass
class StepReport:
    index: int
    kind: str
    line: int
    text: str                             # what the step did, for a person
    mode: str = ""                        # the controller mode used
    time: np.ndarray = None               # s, the controller's, of each status of the step
    tcp: np.ndarray = None                # executed TCP positions (m)
    joints: np.ndarray = None
    joint_velocity: np.ndarray = None
    programmed: np.ndarray = None         # the polyline asked for (m): start, key points
    deviation_m: float = math.nan         # executed vs programmed polyline (path steps)
    duration_s: float = 0.0
    slowed: float = 1.0
    error: str = ""


@dataclasses.dataclass
class RunReport:
    steps: list
    error: str = ""

    @property
    def ok(self) -> bool:
        return not self.error

    def executed_tcp(self, kinds=("path",)) -> np.ndarray:
        """The executed TCP positions of the steps of `kinds`, in order."""
        parts = [s.tcp for s in self.steps if s.kind in kinds and s.tcp is not None and len(s.tcp)]
        return np.vstack(parts) if parts else np.zeros((0, 3))


def describe(step) -> str:
    if isinstance(step, P.Move):
        return f"move to {step.target}"
    if isinstance(step, P.PathStep):
        return f"path through {len(step.points)} points"
    if isinstance(step, P.Gripper):
        return f"gripper {step.action or f'width {step.width:g} m'}"
    return f"wait {step.seconds:g} s"


def kind_of(step) -> str:
    return {P.Move: "move", P.PathStep: "path", P.Gripper: "gripper", P.Wait: "wait"}[type(step)]


# ---- running -----------------------------------------------------------------------------------

def run_program(prog, controller, gripper=None, planner=None, *, robot=None, log=print) -> RunReport:
    """Execute `prog` step by step (module docstring) through `controller` (ControllerClient),
    `gripper` (GripperClient, needed by gripper steps) and `planner` (PlannerClient, optional).
    Returns the RunReport; the first step that fails ends the run (report.error)."""
    from workcell import _core
    from workcell.cell import CellError

    robot = robot or _core.Robot()
    prog.check()
    P.check_against_robot(prog, robot)
    controller.wait_ready()
    report = RunReport([])
    for index, step in enumerate(prog.steps):
        r = StepReport(index, kind_of(step), step.line, describe(step))
        report.steps.append(r)
        kept, was = controller.statuses, controller.recording
        controller.statuses, controller.recording = [], True
        t0 = controller.sim_time
        try:
            _run_step(step, prog, controller, gripper, planner, robot, r)
        except (CellError, RunError, P.ProgramError) as e:
            r.error = str(e)
        finally:
            statuses = controller.statuses
            controller.statuses, controller.recording = kept, was
        r.duration_s = controller.sim_time - t0
        if statuses:
            r.time = np.array([s.utime for s in statuses]) * 1e-6
            r.tcp = np.array([s.tcp_pose.position for s in statuses])
            r.joints = np.array([s.joint_position for s in statuses])
            r.joint_velocity = np.array([s.joint_velocity for s in statuses])
        if r.programmed is not None and r.tcp is not None and not r.error:
            r.deviation_m = K.path_deviation(r.tcp, r.programmed)
        if log:
            extra = f", deviation {r.deviation_m * 1e3:.2f} mm" if math.isfinite(r.deviation_m) else ""
            log(f"step {index + 1} (line {step.line}): {r.text} [{r.mode}] {r.duration_s:.2f} s{extra}"
                + (f" - FAILED: {r.error}" if r.error else ""))
        if r.error:
            report.error = f"step {index + 1} ({r.text}, line {step.line}): {r.error}"
            break
    return report


def _run_step(step, prog, controller, gripper, planner, robot, r: StepReport):
    from workcell.cell import CMD, CellError

    def send(mode, what, **fields):
        ack = controller.command(mode, **fields)
        if not ack.taken:
            raise RunError(f"rt_controller refused the {what}: {ack.rejection}")
        return ack

    if isinstance(step, P.Move):
        goal = prog.waypoint(step.target).joints
        speed = step.speed if step.speed is not None else DEFAULT_MOVE_SPEED
        if planner is not None:
            r.mode = "JOINT_TRAJECTORY (CFS)"
            start = np.array(controller.status.joint_reference)
            plan, _ = planner.plan_joints(start, goal, PLANNER_STEPS, PLANNER_D_MIN, controller.next_seq(), PLANNER_TIMEOUT)
            if plan.status != plan.STATUS_SUCCESS or plan.trajectory.num_knots == 0:
                raise RunError(f"the planner found no way to {step.target}: {plan.message or plan.status}")
            ack = send(CMD.MODE_JOINT_TRAJECTORY, "planned trajectory", trajectory=plan.trajectory)
            controller.run_to_done(ack, sim_timeout=plan.trajectory.time_from_start[-1] + 5.0)
        else:
            r.mode = "JOINT_TARGET"
            ack = send(CMD.MODE_JOINT_TARGET, "joint move", joint_target=[float(x) for x in goal], speed_scale=float(speed))
            controller.run_to_done(ack, sim_timeout=120.0)
    elif isinstance(step, P.PathStep):
        speed = step.speed if step.speed is not None else DEFAULT_PATH_SPEED
        blend = step.blend if step.blend is not None else DEFAULT_BLEND
        poses = [prog.waypoint(n).tcp for n in step.points]
        if blend > 0:
            r.mode = "JOINT_TRAJECTORY (blended Cartesian path)"
            q_ref = np.array(controller.status.joint_reference)
            r.programmed = np.vstack([robot.frame_pose(q_ref)[:3, 3]] + [T[:3, 3] for T in poses])
            for part in chunks(robot.frame_pose(q_ref), poses, speed):
                # Each part from where the one before ended (its last knot, at rest there).
                q_ref = np.array(controller.status.joint_reference)
                path = blended_joint_path(robot, q_ref, part, speed, blend)
                r.slowed = max(r.slowed, path.slowed)
                ack = send(CMD.MODE_JOINT_TRAJECTORY, "blended path",
                           trajectory=path.message(_joint_names(robot)))
                controller.run_to_done(ack, sim_timeout=float(path.time[-1]) + 5.0)
        else:
            r.mode = "CARTESIAN_PATH"
            from workcell.cell import pose_msg
            start = controller.tcp()
            times = segment_times([start] + poses, speed)
            r.programmed = np.vstack([start[:3, 3]] + [T[:3, 3] for T in poses])
            ack = send(CMD.MODE_CARTESIAN_PATH, "Cartesian path", path=[pose_msg(T) for T in poses],
                       path_time=[float(t) for t in times])
            controller.run_to_done(ack, sim_timeout=times[-1] + 5.0)
    elif isinstance(step, P.Gripper):
        r.mode = "GRIPPER_COMMAND"
        if gripper is None:
            raise RunError("a gripper step, but no gripper to command")
        from workcell.cell import GRIPPER
        ALARM = lcmtypes.gripper_status_t
        if gripper.status is not None and gripper.status.alarm:
            # Latched from before (a close on nothing): cleared, so that this step's alarm is its own.
            gripper.send(0.0, 0.0, 0.0, GRIPPER.ACTION_RESET_ALARM)
        width, force, speed = step.command()
        gripper.send(width, force, speed)
        controller.wait_sim(0.05)
        status = gripper.wait_still(lambda: controller.sim_time, P.GRIPPER_MAX_WIDTH / speed + 2.0)
        if status.alarm & ~ALARM.ALARM_NO_OBJECT:
            raise RunError(f"the gripper's alarm: {status.alarm_text or status.alarm}")
        if status.alarm & ALARM.ALARM_NO_OBJECT:
            r.text += " (closed on nothing)"
    elif isinstance(step, P.Wait):
        r.mode = "wait"
        controller.wait_sim(step.seconds)
    else:
        raise CellError(f"not a program step: {step!r}")


def _joint_names(robot):
    return list(robot.model.joint_names)
