"""The two-arm handover in the emulator (thesis section 2.2's cell): the left arm picks the baton
it sees, meets the right arm at a planned pose, the right gripper closes, the left opens, and the
right arm sets the baton down on its side of the table.

One place for the handover: the cell is launch/dual_handover.yaml (two rt_controllers, sim_bridge
with the dual_arm scene, the planner serving both arms), and every step goes over the bus:

1. **See**: one Kinect RGB-D pair through the project's detector (workcell.perception, the pink
   class) gives the baton's upright box in the world; the grasp is across its narrow side, from
   above, 20 mm below its top.
2. **Pick** (left): a planned move (PLAN_REQUEST robot=left, CFS against the right arm standing)
   to 100 mm above the grasp, the fingers opened, a Cartesian line down, closed, a line up.
3. **Meet**: the left arm's planned move to the meeting pose over the table's middle, then the
   right arm's, planned against the left's trajectory (the planner keeps each arm's latest plan),
   once the left's has run, to a pose 80 mm short of its grasp; a Cartesian line in.
4. **Exchange**: the right gripper closes 60 mm above the baton's foot, the left opens and backs
   off upwards; the baton must not drop (SIM_TRUTH).
5. **Place** (right): planned to above the place, a line down until the foot is 5 mm over the
   table, open, back off; both arms planned home.

What it measures (`HandoverResult`): success and the baton's final place error, the arm-arm
minimum distance over the whole run and over the planned motions (from SIM_TRUTH's true joint
angles, the core's capsules), whether the arms' bodies touched (SIM_TRUTH), each planned move's
planning time and the coupled plan's, both controllers' compute and status-to-command latency
percentiles. `tools/workcell handover` (workcell.cli.handover) runs it; the demo's `dual` part too.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workcell import lcmtypes
from workcell.cell import CMD, GRIPPER, CellError, LockstepCell, MotionError, controller_command, pose_matrix, pose_msg
from workcell.channels import RobotChannels
from workcell.files import write_atomically

from . import TrialError

HOME = np.array([0.0, 0.0, 0.0, 0.0, -math.pi / 2, 0.0])
LEFT, RIGHT = RobotChannels("LEFT_"), RobotChannels("RIGHT_")
D_MIN = 0.03                 # m, between the arms in every planned motion
PLAN_STEPS = 30              # CFS knots per move (the planner times them)
PLAN_ITERATIONS = 100        # CFS iterations per move: a plan against the other arm's motion needs more than 30
GRASP_BELOW_TOP = 0.02       # m: the left fingers' centre below the baton's top
RIGHT_ABOVE_FOOT = 0.06      # m: the right fingers' centre above the baton's foot
PRE_GRASP = 0.10             # m above the left grasp
PRE_MEET = 0.08              # m the right gripper stops short of its grasp, along its approach
LIFT = 0.20                  # m the left arm lifts the baton before it meets
MEET = np.array([0.42, 0.0, 0.0])      # world: the baton's axis at the meeting (z from the baton)
MEET_FOOT_Z = 0.22           # m: the baton's foot over the table at the meeting
PLACE = np.array([0.45, -0.50])        # world xy where the right arm sets the baton down
PLACE_CLEARANCE = 0.005      # m: the foot over the table when the right gripper opens
GRIP_FORCE = 20.0            # N (LEHF20K2: 11-28 N)
OPEN_WIDTH = 0.048           # m, the full stroke
FINGER_SPEED = 0.03          # m/s
DROP_LIMIT = 0.02            # m the baton may sink in a gripper during the exchange
PLACE_TOLERANCE = 0.03       # m, the baton's final place against PLACE
PINK = "pink"


class HandoverFailure(Exception):
    """The handover ran but a named step failed."""


@dataclass
class HandoverResult:
    success: bool = False
    reason: str = ""
    steps: list = field(default_factory=list)        # (step, sim seconds at its end)
    perceived: dict = field(default_factory=dict)    # the baton as the Kinect detector saw it
    plans: list = field(default_factory=list)        # per planned move: arm, planning ms, knots, min distance
    coupled_plan_ms: float = math.nan                # the meeting: both arms' plans, the second against the first
    arm_min_distance_m: float = math.inf             # over the whole run, every capsule pair
    arm_min_distance_planned_m: float = math.inf     # over the planned motions only
    arms_touched_mm: float = 0.0                     # deepest the arms' bodies overlapped (SIM_TRUTH)
    place_error_m: float = math.nan
    timing: dict = field(default_factory=dict)       # per arm: the controller's compute and latency percentiles
    wall_s: float = math.nan
    sim_s: float = math.nan

    def record(self):
        return {k: v for k, v in self.__dict__.items()}


def tool_down(position, yaw=0.0):
    """A TCP pose pointing down (tool z = -z), its fingers closing along the world's y turned by yaw."""
    c, s = math.cos(yaw), math.sin(yaw)
    y = np.array([-s, c, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = position
    return T


def tool_towards_plus_y(position):
    """A TCP pose pointing along the world's +y (the right arm reaching to the left), its fingers
    closing along the world's x."""
    y, z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = position
    return T


def cartesian_line(T, speed_scale=0.2):
    return controller_command(CMD.MODE_CARTESIAN_PATH, speed_scale=speed_scale, path=[pose_msg(T)], path_time=[0.0])


def wait_for(controller, done, what, sim_s=20.0):
    """Until done(); HandoverFailure naming `what` after `sim_s` of the cell's time (on the wall
    clock the cell's time always advances, so the clients' no-progress timeout never comes)."""
    deadline = controller.utime + int(sim_s * 1e6)
    controller.wait(lambda: done() or controller.utime > deadline, what)
    if not done():
        raise HandoverFailure(f"{what}: not within {sim_s:.0f} s")


class HandoverCell:
    """launch/dual_handover.yaml on a private bus: both arms' clients, the planner, SIM_TRUTH,
    FRAMES and the Kinect's images."""

    def __init__(self, workdir, robot, overrides=None):
        self.robot = robot
        self.cell = LockstepCell("dual_handover", overrides=overrides, workdir=workdir, prefix=LEFT.prefix)
        self.left, self.right = self.cell.robot(LEFT.prefix), self.cell.robot(RIGHT.prefix)
        node = self.cell.node
        self.truth, self.frames, self.images = [], None, {}
        self.results = {}
        self.planner_states = {}
        node.subscribe("SIM_TRUTH", lcmtypes.sim_truth_t, self.truth.append)
        node.subscribe("FRAMES", lcmtypes.frame_list_t, lambda m: setattr(self, "frames", m))
        # The images only while the baton is looked for (stop_looking): decoding 10 Hz of them is
        # work this process does not need to do for the rest of the run.
        self._image_subs = [
            node.subscribe("KINECT_RGB", lcmtypes.image_t, lambda m: self.images.__setitem__("rgb", m), keep_latest=True),
            node.subscribe("KINECT_DEPTH", lcmtypes.depth_image_t, lambda m: self.images.__setitem__("depth", m),
                           keep_latest=True)]
        node.subscribe("PLAN_RESULT", lcmtypes.plan_result_t, lambda m: self.results.__setitem__(m.request_seq, m))
        node.subscribe("NODE_STATUS", lcmtypes.node_status_t, lambda m: self.planner_states.__setitem__(m.name, m.state))
        self._seq = 0
        self.planned_windows = []   # (utime from, utime to) of the planned motions

    def close(self):
        self.cell.close()

    def stop_looking(self):
        for sub in self._image_subs:
            self.cell.node.unsubscribe(sub)
        self._image_subs = []
        self.images.clear()

    @property
    def utime(self):
        return self.left.controller.utime

    def base(self, channels):
        """The robot's base_link in the world, from FRAMES."""
        for f in self.frames.frames:
            if f.parent == "world" and f.child == channels.base_frame:
                return pose_matrix(f.pose)
        raise HandoverFailure(f"FRAMES has no world -> {channels.base_frame}")

    def wait_ready(self):
        self.left.controller.wait_ready()
        self.right.controller.wait_ready()
        wait_for(self.left.controller, lambda: self.frames is not None, "FRAMES from sim_bridge")
        wait_for(self.left.controller, lambda: self.planner_states.get("planner") == lcmtypes.node_status_t.STATE_RUNNING,
                 "the planner's heartbeat (is workcell.planning.node running?)", 60.0)
        for channels in (LEFT, RIGHT):
            # On the wall clock a host's stall at start can trip an amplifier's watchdog before the
            # first commands flow: the operator's reset re-arms it, as on the real cell.
            controller = self.clients(channels).controller
            if controller.status.state == lcmtypes.controller_status_t.STATE_STOPPED:
                why = controller.status.safety_text
                ack = controller.command(CMD.MODE_HOLD, alarm_reset=True)
                if not ack.taken:
                    raise HandoverFailure(f"{channels.robot}: stopped ({why}) and the reset was refused ({ack.rejection})")
                wait_for(controller, lambda: controller.status.state != lcmtypes.controller_status_t.STATE_STOPPED,
                         f"{channels.robot}: the reset of a stopped controller ({why})", 5.0)
                controller.wait_sim(0.2)
            # The LECP6 executes no step before its origin return.
            self.grip(channels, OPEN_WIDTH, 0.0, GRIPPER.ACTION_HOME)

    # ---- the arms' moves -----------------------------------------------------------------------

    def clients(self, channels):
        return self.left if channels is LEFT else self.right

    def ik(self, channels, T_world, seed):
        T = np.linalg.inv(self.base(channels)) @ T_world
        q = self.robot.ik_nearest(T, np.asarray(seed, dtype=float))
        if q is None:
            raise HandoverFailure(f"{channels.robot}: no IK solution for the TCP at {np.round(T_world[:3, 3], 3).tolist()} (world)")
        return np.asarray(q, dtype=float)

    def plan(self, channels, goal, what):
        """A PLAN_REQUEST for this arm to joint goal `goal` from its reference; the PLAN_RESULT."""
        controller = self.clients(channels).controller
        start = np.array(controller.status.joint_reference)
        r = lcmtypes.plan_request_t()
        self._seq += 1
        r.utime, r.seq, r.robot = int(controller.utime), self._seq, channels.robot
        r.num_joints = 6
        r.start_position, r.start_velocity = [float(x) for x in start], [0.0] * 6
        r.goal_type, r.goal_position = lcmtypes.plan_request_t.GOAL_JOINT, [float(x) for x in goal]
        r.goal_pose = lcmtypes.pose_t()
        r.goal_pose.orientation = [1.0, 0.0, 0.0, 0.0]
        r.num_waypoints, r.waypoints, r.planner = 0, [], "cfs"
        r.horizon_steps, r.duration, r.d_min, r.time_limit, r.max_iterations = PLAN_STEPS, 0.0, D_MIN, 0.0, PLAN_ITERATIONS
        self.cell.node.publish("PLAN_REQUEST", r)
        wait_for(controller, lambda: r.seq in self.results, f"{what}: no PLAN_RESULT for request {r.seq}", 60.0)
        result = self.results.pop(r.seq)
        if result.status != result.STATUS_SUCCESS or result.trajectory.num_knots == 0:
            raise HandoverFailure(f"{what}: the planner answered status {result.status}: {result.message}")
        return result

    def execute(self, channels, result, what):
        """Start the planned trajectory at the time the planner planned it for (its utime: the
        other arm's plans are aligned by it) and return the ack; finish() waits for its end."""
        controller = self.clients(channels).controller
        start = int(result.trajectory.utime)
        if start > controller.utime:
            wait_for(controller, lambda: controller.utime >= start - 1000, f"{what}: the planned start time", 5.0)
        ack = controller.command(CMD.MODE_JOINT_TRAJECTORY, trajectory=result.trajectory)
        if not ack.taken:
            raise HandoverFailure(f"{what}: rt_controller refused the trajectory ({ack.rejection}; "
                                  f"{controller.status.safety_text})")
        return ack

    def finish(self, channels, ack, what, sim_timeout=30.0):
        try:
            self.clients(channels).controller.run_to_done(ack, sim_timeout)
        except MotionError as e:
            raise HandoverFailure(f"{what}: {e} ({e.status.safety_text})") from None

    def move_line(self, channels, T_world, what, speed=0.2):
        T = np.linalg.inv(self.base(channels)) @ T_world
        controller = self.clients(channels).controller
        ack = controller.send(cartesian_line(T, speed))
        if not ack.taken:
            raise HandoverFailure(f"{what}: rt_controller refused the line ({ack.rejection}; {controller.status.safety_text})")
        self.finish(channels, ack, what)

    def grip(self, channels, width, force, action=GRIPPER.ACTION_EXECUTE):
        gripper = self.clients(channels).gripper
        controller = self.clients(channels).controller
        gripper.send(width, force, FINGER_SPEED, action)
        if gripper.status.alarm:
            raise HandoverFailure(f"the {channels.robot} gripper's alarm {gripper.status.alarm}: {gripper.status.alarm_text}")
        controller.wait_sim(0.05)
        status = gripper.wait_still(lambda: controller.sim_time, OPEN_WIDTH / FINGER_SPEED + 2.0)
        controller.wait_sim(0.2)
        return status

    def baton(self):
        """The baton's true pose (4x4, world) from the latest SIM_TRUTH."""
        for body in self.truth[-1].bodies:
            if body.name == "baton":
                return pose_matrix(body.pose)
        raise HandoverFailure("SIM_TRUTH has no body 'baton' (the dual_arm scene has it)")


def perceive_baton(cell: HandoverCell):
    """The baton from one Kinect RGB-D pair through the detector (an upright box in the world):
    (centre, size, yaw)."""
    from workcell.perception.camera import FrameError
    from workcell.perception.node import ObstaclePipeline
    from workcell.perception.obstacles import DetectorConfig, PINK
    camera = None
    for f in cell.frames.frames:
        if f.parent == "world" and f.child == "kinect_depth_optical":
            camera = pose_matrix(f.pose)
    if camera is None:
        raise HandoverFailure("FRAMES has no world -> kinect_depth_optical")
    pipeline = ObstaclePipeline(camera, DetectorConfig(classes=(PINK,), inflation=0.0), frame="world", hold_s=0.0)
    controller = cell.left.controller
    for _ in range(10):
        cell.images.clear()
        wait_for(controller, lambda: "rgb" in cell.images and "depth" in cell.images
                 and cell.images["rgb"].utime == cell.images["depth"].utime, "a Kinect RGB-D pair", 5.0)
        try:
            _, result, _ = pipeline.process(cell.images["rgb"], cell.images["depth"])
        except FrameError as error:
            raise HandoverFailure(f"the Kinect pair could not be used: {error}") from None
        boxes = [d for d in result.detections if d.shape == "box"]
        if boxes:
            d = max(boxes, key=lambda d: d.size[2])
            return np.asarray(d.centre, dtype=float), np.asarray(d.size, dtype=float), float(d.yaw)
        controller.wait_sim(0.1)
    raise HandoverFailure(f"the Kinect detector saw no pink box in 10 frames ({'; '.join(result.rejected) or 'nothing'})")


def arm_distance(robot, base_left, q_left, base_right, q_right):
    """The smallest distance between the two arms' capsules (the core's geometry), m."""
    from workcell.planning.dual import relative_pose
    from workcell.planning.moving import standing_obstacles
    from workcell.planning.problem import PairSet
    pairs = PairSet(robot, standing_obstacles(robot, relative_pose(base_left, base_right), q_right, "right"))
    return float(np.min(pairs.distances(np.asarray(q_left, dtype=float))))


def run_handover(workdir: Path, robot=None, overrides=None) -> HandoverResult:
    """The handover of the module docstring; result.json in `workdir`. TrialError when a process
    of the cell failed (not the handover)."""
    from workcell import _core
    robot = robot or _core.Robot()
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    out = HandoverResult()
    started = time.monotonic()
    overrides = dict(overrides or {})
    if overrides.get("mode") == "realtime" and "scene_file" not in overrides:
        # This VM has no real-time kernel: a host stall of tens of milliseconds would trip the
        # 4-cycle watchdog (docs/safety.md). The copy gives each amplifier 100 cycles, as the
        # controller's own real-time test does, so that a stall holds the last command.
        from workcell.scene import Variant
        variant = Variant("dual_arm")
        variant.data["watchdog_cycles"] = 100
        overrides["scene_file"] = str(variant.write(workdir / "dual_arm_realtime.yaml"))
    try:
        cell = HandoverCell(workdir, robot, overrides)
    except Exception as error:  # noqa: BLE001 - a cell that cannot start is the trial's error
        raise TrialError(f"the handover cell did not start: {error}") from None
    try:
        _run(cell, robot, out)
        out.success, out.reason = True, "handed over and placed"
    except HandoverFailure as failure:
        out.reason = str(failure)
    except MotionError as error:
        out.reason = f"a motion did not finish: {error}"
    except CellError as error:     # a process died or stopped answering: the trial could not run
        out.reason = f"the cell failed: {error}"
        raise TrialError(out.reason) from None
    finally:
        _measure(cell, robot, out)
        out.wall_s = time.monotonic() - started
        cell.close()
        write_atomically(workdir / "result.json", json.dumps(out.record(), indent=1, default=float) + "\n")
    return out


def _step(cell, out, name):
    out.steps.append((name, round(cell.left.controller.sim_time, 3)))
    print(f"handover: {name} (t = {cell.left.controller.sim_time:.2f} s)", flush=True)


def _planned(cell, out, channels, goal, what):
    t0 = time.perf_counter()
    result = cell.plan(channels, goal, what)
    ms = (time.perf_counter() - t0) * 1e3
    out.plans.append({"move": what, "arm": channels.robot, "round_trip_ms": ms, "planning_ms": result.planning_time * 1e3,
                      "knots": result.trajectory.num_knots, "min_distance_m": result.min_distance,
                      "duration_s": result.trajectory.time_from_start[-1]})
    return result, ms


def _run(cell: HandoverCell, robot, out: HandoverResult):
    cell.wait_ready()
    _step(cell, out, "both arms ready, the planner running")
    centre, size, yaw = perceive_baton(cell)
    cell.stop_looking()
    out.perceived = {"centre": centre.tolist(), "size": size.tolist(), "yaw_deg": math.degrees(yaw)}
    top = centre[2] + 0.5 * size[2]
    _step(cell, out, f"baton seen at {np.round(centre, 3).tolist()} (size {np.round(size * 1e3, 0).tolist()} mm)")

    # Pick (left).
    T_grasp = tool_down([centre[0], centre[1], top - GRASP_BELOW_TOP], yaw)
    T_pre = T_grasp.copy()
    T_pre[2, 3] += PRE_GRASP
    q_pre = cell.ik(LEFT, T_pre, HOME)
    result, _ = _planned(cell, out, LEFT, q_pre, "left to above the baton")
    window = [cell.utime]
    cell.finish(LEFT, cell.execute(LEFT, result, "left to above the baton"), "left to above the baton")
    cell.planned_windows.append((window[0], cell.utime))
    _step(cell, out, "left above the baton")
    cell.grip(LEFT, OPEN_WIDTH, 0.0)
    cell.move_line(LEFT, T_grasp, "left down to the grasp", 0.5)
    _step(cell, out, "left at the grasp")
    status = cell.grip(LEFT, 0.0, GRIP_FORCE)
    _step(cell, out, "left gripper closed")
    if status.width < 0.005:
        raise HandoverFailure("the left gripper closed on nothing")
    foot_before = cell.baton()[2, 3] - 0.5 * size[2]
    T_up = T_grasp.copy()
    T_up[2, 3] += LIFT
    cell.move_line(LEFT, T_up, "left lifts the baton", 0.5)
    risen = cell.baton()[2, 3] - 0.5 * size[2] - foot_before
    if risen < 0.5 * LIFT:
        raise HandoverFailure(f"the baton rose {risen * 1e3:.0f} mm of the left gripper's {LIFT * 1e3:.0f} mm lift (fingers "
                              f"closed at {status.width * 1e3:.1f} mm, the baton's foot {foot_before * 1e3:.0f} mm over the "
                              f"table before, TCP {np.round(cell.left.controller.tcp_position() * 1e3, 0).tolist()} mm in the left base)")
    _step(cell, out, "left picked the baton")

    # Meet: the left arm first, then the right planned against the left's trajectory.
    # How far the left TCP stands above the baton's foot as it hangs in the fingers (true poses).
    tcp_world = cell.base(LEFT) @ cell.left.controller.tcp()
    grasp_depth = tcp_world[2, 3] - (cell.baton()[2, 3] - 0.5 * size[2])
    T_meet_left = tool_down([MEET[0], MEET[1], MEET_FOOT_Z + grasp_depth], 0.0)
    q_meet_left = cell.ik(LEFT, T_meet_left, np.array(cell.left.controller.status.joint_position))
    T_meet_right = tool_towards_plus_y([MEET[0], MEET[1], MEET_FOOT_Z + RIGHT_ABOVE_FOOT])
    T_pre_right = T_meet_right.copy()
    T_pre_right[:3, 3] -= PRE_MEET * T_meet_right[:3, 2]
    q_pre_right = cell.ik(RIGHT, T_pre_right, HOME)
    # The left arm first, then the right against the left's plan: the two would cross over the
    # table's middle at the same time, so the right is planned once the left's plan has run (the
    # planner then keeps the right off the left standing at its plan's end).
    first, _ = _planned(cell, out, LEFT, q_meet_left, "left to the meeting")
    window = [cell.utime]
    cell.finish(LEFT, cell.execute(LEFT, first, "left to the meeting"), "left to the meeting")
    second, ms = _planned(cell, out, RIGHT, q_pre_right, "right to the meeting, against the left's plan")
    out.coupled_plan_ms = ms
    cell.finish(RIGHT, cell.execute(RIGHT, second, "right to the meeting"), "right to the meeting")
    cell.planned_windows.append((window[0], cell.utime))
    _step(cell, out, "both arms at the meeting")

    # Exchange.
    cell.grip(RIGHT, OPEN_WIDTH, 0.0)
    cell.move_line(RIGHT, T_meet_right, "right in to the baton", 0.5)
    held_z = cell.baton()[2, 3]
    status = cell.grip(RIGHT, 0.0, GRIP_FORCE)
    if status.width < 0.005:
        raise HandoverFailure("the right gripper closed on nothing")
    cell.grip(LEFT, OPEN_WIDTH, 0.0)
    T_off = T_meet_left.copy()
    T_off[2, 3] += 0.08
    cell.move_line(LEFT, T_off, "left backs off", 0.5)
    cell.right.controller.wait_sim(0.5)
    if held_z - cell.baton()[2, 3] > DROP_LIMIT:
        raise HandoverFailure(f"the baton sank {(held_z - cell.baton()[2, 3]) * 1e3:.0f} mm in the exchange")
    _step(cell, out, "the right gripper holds the baton, the left let go")

    # Place (right), the left going home meanwhile.
    T_place = tool_towards_plus_y([PLACE[0], PLACE[1], PLACE_CLEARANCE + RIGHT_ABOVE_FOOT])
    T_above = T_place.copy()
    T_above[2, 3] += 0.10
    q_above = cell.ik(RIGHT, T_above, np.array(cell.right.controller.status.joint_position))
    home_left, _ = _planned(cell, out, LEFT, HOME, "left home")
    ack_left = cell.execute(LEFT, home_left, "left home")
    window = [cell.utime]
    to_place, _ = _planned(cell, out, RIGHT, q_above, "right to above the place")
    ack_right = cell.execute(RIGHT, to_place, "right to above the place")
    cell.finish(LEFT, ack_left, "left home")
    cell.finish(RIGHT, ack_right, "right to above the place")
    cell.planned_windows.append((window[0], cell.utime))
    cell.move_line(RIGHT, T_place, "right sets the baton down", 0.5)
    cell.grip(RIGHT, OPEN_WIDTH, 0.0)
    T_back = T_place.copy()
    T_back[:3, 3] -= PRE_MEET * T_place[:3, 2]
    cell.move_line(RIGHT, T_back, "right backs off", 0.5)
    T_clear = T_back.copy()
    T_clear[2, 3] += 0.10   # the wrist clear of the table before the planned move home
    cell.move_line(RIGHT, T_clear, "right rises", 0.5)
    home_right, _ = _planned(cell, out, RIGHT, HOME, "right home")
    window = [cell.utime]
    cell.finish(RIGHT, cell.execute(RIGHT, home_right, "right home"), "right home")
    cell.planned_windows.append((window[0], cell.utime))
    cell.right.controller.wait_sim(0.5)
    baton = cell.baton()
    out.place_error_m = float(np.linalg.norm(baton[:2, 3] - PLACE))
    upright = baton[2, 2] > math.cos(math.radians(10))
    if not upright or abs(baton[2, 3] - 0.5 * size[2]) > 0.01:
        raise HandoverFailure(f"the baton fell over at the place (its axis {math.degrees(math.acos(min(1, baton[2, 2]))):.0f} deg "
                              f"from upright)")
    if out.place_error_m > PLACE_TOLERANCE:
        raise HandoverFailure(f"the baton stands {out.place_error_m * 1e3:.0f} mm from its place")
    _step(cell, out, "the baton placed, both arms home")


def _measure(cell: HandoverCell, robot, out: HandoverResult):
    """The figures of the run from what the cell recorded (also after a failure)."""
    if cell.frames is not None and cell.truth:
        try:
            base_left, base_right = cell.base(LEFT), cell.base(RIGHT)
        except HandoverFailure:
            base_left = base_right = None
        if base_left is not None:
            overall, planned = math.inf, math.inf
            for t in cell.truth[::2]:   # 50 Hz of the 100 Hz truth
                if t.num_robots < 2:
                    continue
                d = arm_distance(robot, base_left, t.robot_joint_positions[0], base_right, t.robot_joint_positions[1])
                overall = min(overall, d)
                if any(a <= t.utime <= b for a, b in cell.planned_windows):
                    planned = min(planned, d)
            out.arm_min_distance_m, out.arm_min_distance_planned_m = overall, planned
        out.arms_touched_mm = 1e3 * max(t.deepest_arm_contact for t in cell.truth)
        out.sim_s = cell.truth[-1].utime * 1e-6
    for name, clients in (("left", cell.left), ("right", cell.right)):
        s = clients.controller.status
        if s is not None:
            out.timing[name] = {"compute_p50_us": s.cycle_time_p50_us, "compute_p99_us": s.cycle_time_p99_us,
                                "latency_p50_us": s.latency_p50_us, "latency_p99_us": s.latency_p99_us,
                                "overruns": s.overruns, "cycles": s.cycles}
