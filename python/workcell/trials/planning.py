"""The planning loop's last link (thesis 7.4, Fig. 7.10): the executor.

One place for running a scenario through the live cell: a client of the running cell (the
emulator or the robot, rt_controller, perception, the planner process) that has the planner plan
the path segment by segment against what perception publishes, has rt_controller execute each,
and measures the motion (tracking, waypoints, clearance) against the scene's true geometry. A
planner error or a refused trajectory stops the run. The steps and the report: docs/planning.md,
"The closed loop: the executor"; the command line is workcell.cli.execute.

    report = execute_scenario(node, robot, scenario, Clearance(robot, load_true_geometry(scene)), options)
"""
import dataclasses
import math
import os
import time

import numpy as np

from workcell import lcmtypes, scene
from workcell.cell import CMD, STATUS, CellError, ControllerClient, MotionError, PlannerClient
from workcell.cell.clients import Waiting

from . import TrialError

STATUS_NAMES = {getattr(lcmtypes.plan_result_t, n): n[len("STATUS_"):]
                for n in dir(lcmtypes.plan_result_t) if n.startswith("STATUS_")}
SHAPE_NAMES = {getattr(lcmtypes.obstacle_t, n): n[len("SHAPE_"):].lower()
               for n in dir(lcmtypes.obstacle_t) if n.startswith("SHAPE_")}
START_TOLERANCE_RAD = 2e-3     # closer than this to the start: no move to it


# ---------------------------------------------------------------------------------------------
# The true geometry (the scene file) and the clearance of executed motion
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class TrueObject:
    """A scene object as core primitives. The object's distance is the LARGEST of its primitives'
    distances: each primitive contains the object (a cylinder: its enclosing capsule and box)."""
    name: str
    kind: str                    # box, sphere, capsule, cylinder, plane
    pose: np.ndarray             # 4x4 in base_link
    size: tuple                  # box: full size (x, y, z); cylinder/capsule: (2r, 2r, length); sphere: (2r,) * 3
    primitives: tuple


def _true_object(body, base_inverse, where):
    """One scene body (workcell.scene.Body) -> TrueObject in base_link."""
    from workcell import _core

    if body.movable:
        raise TrialError(f"{where} ({body.name!r}): a movable object; its pose during the run is not known here")
    pose, shape = base_inverse @ body.pose, body.shape
    r, half = shape.radius, shape.half_length
    if shape.kind == "box":
        return TrueObject(body.name, "box", pose, tuple(2 * shape.half_extents),
                          (_core.Obstacle.box(pose, shape.half_extents),))
    if shape.kind == "sphere":
        return TrueObject(body.name, "sphere", pose, (2 * r,) * 3, (_core.Obstacle.sphere(pose[:3, 3], r),))
    if shape.kind in ("cylinder", "capsule"):
        capsule = _core.Obstacle.capsule(pose, half, r)
        if shape.kind == "capsule":
            return TrueObject(body.name, "capsule", pose, (2 * r, 2 * r, 2 * half), (capsule,))
        box = _core.Obstacle.box(pose, np.array([r, r, half]))
        return TrueObject(body.name, "cylinder", pose, (2 * r, 2 * r, 2 * half), (capsule, box))
    if shape.kind == "plane":
        return TrueObject(body.name, "plane", pose, (0.0, 0.0, 0.0), (_core.Obstacle.plane(pose),))
    raise TrialError(f"{where} ({body.name!r}): shape {shape.kind!r} is not measured "
                     "(known: box, sphere, cylinder, capsule, plane)")


def load_true_geometry(path):
    """The static objects of a sim_bridge scene file as TrueObjects in base_link (TrialError)."""
    try:
        s = scene.load(path)
    except scene.SceneError as error:
        raise TrialError(str(error)) from None
    inverse = np.linalg.inv(s.robot.base_pose)
    return tuple(_true_object(body, inverse, f"{s.file}: objects[{i}]") for i, body in enumerate(s.bodies))


class Clearance:
    """Signed distances of the robot's capsules to TrueObjects, many configurations per core call."""

    def __init__(self, robot, objects):
        from workcell.planning.check import lever_arms

        self.robot, self.objects = robot, tuple(objects)
        self.capsules = [c.name for c in robot.model.capsules]
        self.primitives, owner = [], []
        for k, obj in enumerate(self.objects):
            self.primitives.extend(obj.primitives)
            owner.extend([k] * len(obj.primitives))
        self.owner = np.array(owner)
        self.pairs = np.array([(c, p) for c in range(len(self.capsules)) for p in range(len(self.primitives))],
                              dtype=np.int32).reshape(-1, 2)
        self.arms = lever_arms(robot)

    def per_pair(self, Q):
        """m x capsules x objects: each object's distance as the largest over its primitives."""
        Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=float)
        D = self.robot.pair_distances(Q, self.primitives, self.pairs).reshape(len(Q), len(self.capsules), -1)
        out = np.full((len(Q), len(self.capsules), len(self.objects)), -np.inf)
        for p, k in enumerate(self.owner):
            out[:, :, k] = np.maximum(out[:, :, k], D[:, :, p])
        return out

    def measure(self, Q):
        """The clearance of the motion through the joint positions Q (m x dof), per object and
        overall: {"min_m": sampled minimum, "bound_m": a lower bound between the samples too,
        "closest": "capsule/object", "by_object": {name: {"min_m", "bound_m", "capsule"}}}.
        Between two samples no point of the robot moves farther than sum_j lever_arm_j |dq_j|,
        and distance is 1-Lipschitz in that motion, so the bound holds between them."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        if not len(Q) or not self.objects:
            return {"min_m": math.inf, "bound_m": math.inf, "closest": "", "by_object": {}}
        per = self.per_pair(Q)                                        # m x capsules x objects
        sweep = np.abs(np.diff(Q, axis=0)) @ self.arms                # m - 1
        by_object = {}
        for k, obj in enumerate(self.objects):
            closest = per[:, :, k].min(axis=1)                        # per sample
            bound = float(closest.min())
            if len(Q) > 1:
                bound = min(bound, float(np.min(np.minimum(closest[:-1], closest[1:]) - sweep / 2)))
            t, c = np.unravel_index(int(np.argmin(per[:, :, k])), per.shape[:2])
            by_object[obj.name] = {"min_m": float(closest.min()), "bound_m": bound, "capsule": self.capsules[c]}
        name = min(by_object, key=lambda n: by_object[n]["min_m"])
        return {"min_m": by_object[name]["min_m"], "bound_m": min(o["bound_m"] for o in by_object.values()),
                "closest": f"{by_object[name]['capsule']}/{name}", "by_object": by_object}


# ---------------------------------------------------------------------------------------------
# Perceived obstacles against the scene
# ---------------------------------------------------------------------------------------------

def perceived_obstacles(msg):
    """obstacle_list_t -> list of dicts (id, shape, position, yaw, size: full extents without any
    inflation removed), for the report."""
    from workcell.planning.problem import quaternion_matrix

    out = []
    for o in msg.obstacles:
        R = quaternion_matrix(*o.pose.orientation)
        shape = SHAPE_NAMES.get(o.shape, str(o.shape))
        if shape == "box":
            size = [2 * h for h in o.half_extents]
        elif shape in ("cylinder", "capsule"):
            size = [2 * o.radius, 2 * o.radius, 2 * o.half_length]
        else:
            size = [2 * o.radius] * 3
        out.append({"id": o.id, "shape": shape, "position": [float(x) for x in o.pose.position],
                    "yaw_deg": math.degrees(math.atan2(R[1, 0], R[0, 0])), "size": [float(s) for s in size]})
    return out


def compare_with_scene(perceived, objects, inflation):
    """Each perceived obstacle matched to the nearest scene object by centre: the centre error and
    the size error (perceived size minus 2 x inflation against the true size; horizontal extents
    compared sorted, so a box's yaw of 90 degrees does not count)."""
    solid = [o for o in objects if o.kind != "plane"]
    matches = []
    for p in perceived:
        if not solid:
            break
        centre = np.array(p["position"])
        obj = min(solid, key=lambda o: np.linalg.norm(o.pose[:3, 3] - centre))
        size = np.array(p["size"]) - 2 * inflation
        true = np.array(obj.size)
        size_error = np.abs(np.r_[np.sort(size[:2]) - np.sort(true[:2]), size[2] - true[2]])
        matches.append({"id": p["id"], "object": obj.name, "shape": p["shape"], "true_shape": obj.kind,
                        "centre_error_m": float(np.linalg.norm(obj.pose[:3, 3] - centre)),
                        "size_error_m": float(size_error.max())})
    return matches


# ---------------------------------------------------------------------------------------------
# The executor
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass
class Options:
    joint_tolerance_rad: float = 2e-3   # a waypoint is reached when every joint is this close ...
    tcp_tolerance_m: float = 2e-3       # ... and the TCP this close, after settling
    settle_s: float = 0.3               # simulated s after STATE_DONE before measuring
    plan_timeout_s: float = 30.0        # wall s to wait for a PLAN_RESULT
    cell_timeout_s: float = 30.0        # wall s to wait for the controller and for obstacles
    min_obstacles: int = 1              # wait for an obstacle list with at least this many
    inflation_m: float = 0.02           # perception's inflation, removed when comparing sizes
    segments: tuple = ()                # 1-based; empty: all
    planner_name: str = "planner"       # the planner node's name on NODE_STATUS


class Executor:
    """The cell as the executor sees it: the controller and the planner through their clients
    (workcell.cell), the latest obstacle list, the statuses of the motions it measures."""

    def __init__(self, node, robot, options):
        self.node, self.robot, self.options = node, robot, options
        self.controller = ControllerClient(node)
        self.planner = PlannerClient(node, Waiting(node), options.planner_name)
        self.obstacles, self.obstacle_lists = None, 0
        # Commands and requests of this run told apart from another executor's.
        self.seq = (os.getpid() % 100000) * 1000
        self.controller._seq = self.seq
        node.subscribe("OBSTACLES", lcmtypes.obstacle_list_t, self._on_obstacles, keep_latest=True)

    def _on_obstacles(self, msg):
        self.obstacles = msg
        self.obstacle_lists += 1

    @property
    def status(self):
        return self.controller.status

    @property
    def statuses(self):
        return self.controller.statuses

    @property
    def recording(self):
        return self.controller.recording

    @recording.setter
    def recording(self, on):
        self.controller.recording = on

    # -- waiting --------------------------------------------------------------------------------
    def wait(self, done, timeout_s, what):
        """Wait until done(); TrialError naming `what` after timeout_s wall seconds."""
        try:
            Waiting(self.node).wait(done, what, timeout_s)
        except CellError as error:
            raise TrialError(str(error)) from None

    def sim_now(self):
        return self.controller.sim_time

    def wait_sim(self, seconds):
        """Wait `seconds` of the controller's (simulated or real) time."""
        try:
            self.controller.wait_sim(seconds)
        except CellError as error:
            raise TrialError(str(error)) from None

    def wait_for_cell(self):
        self.wait(lambda: self.status is not None, self.options.cell_timeout_s,
                  "no CONTROLLER_STATUS (is rt_controller running, and the emulator or robot?)")
        if self.status.state == STATUS.STATE_STOPPED:
            raise TrialError(f"the controller is stopped: {self.status.safety_text or 'no reason given'}")
        self.wait_sim(1.0)                          # servo on, brakes released, settled

    def wait_for_planner(self):
        """Until the planner's heartbeat says it runs (it has subscribed PLAN_REQUEST and OBSTACLES
        by then), and one more obstacle list has come: the planner has heard that one too, before
        any request sent after it. A request sent earlier would be lost, or refused for want of
        obstacles."""
        try:
            self.planner.wait_running(self.options.cell_timeout_s)
        except CellError as error:
            raise TrialError(f"{error} (--planner-name)") from None
        seen = self.obstacle_lists
        self.wait(lambda: self.obstacle_lists > seen, self.options.cell_timeout_s,
                  "OBSTACLES stopped coming (is perception running?)")

    def wait_for_obstacles(self):
        n = self.options.min_obstacles
        self.wait(lambda: self.obstacles is not None and self.obstacles.num_obstacles >= n,
                  self.options.cell_timeout_s,
                  f"no obstacle list with at least {n} obstacles on OBSTACLES (is perception running?)")
        return self.obstacles

    # -- commands -------------------------------------------------------------------------------
    def command(self, mode, **fields):
        """Send a controller command; (seq, "" when taken, else the controller's rejection)."""
        try:
            ack = self.controller.command(mode, **fields)
        except CellError as error:
            raise TrialError(str(error)) from None
        return ack.seq, ack.rejection

    def run_to_done(self, seq, duration_s):
        """Wait until command `seq` is done, then settle; the statuses meanwhile."""
        first = len(self.statuses)
        try:
            self.controller.run_to_done(seq)
        except (MotionError, CellError) as error:
            raise TrialError(str(error)) from None
        self.wait_sim(self.options.settle_s)
        return self.statuses[first:]

    def request_plan(self, start, goal, steps, d_min):
        """One PLAN_REQUEST (rest to rest, GOAL_JOINT); (result, wall round trip s)."""
        self.seq = max(self.seq, self.controller._seq) + 1
        try:
            return self.planner.plan_joints(start, goal, steps, d_min, self.seq, self.options.plan_timeout_s)
        except CellError as error:
            raise TrialError(str(error)) from None


def _move_clear(robot, q_from, q_to, obstacle_msg):
    """(clear, text): the straight joint move against the perceived obstacles and the table."""
    from workcell import plan_result_t
    from workcell.planning.check import check_path
    from workcell.planning.node import RequestError, obstacles_from_message, table_obstacle

    try:
        obstacles = (table_obstacle(),) + obstacles_from_message(obstacle_msg, plan_result_t.STATUS_BAD_REQUEST)
    except RequestError as error:
        return False, error.message
    check = check_path(robot, obstacles, np.array([q_from, q_to]))
    return check.collision_free, f"{check.worst_pair} {check.certified_min_m * 1e3:.1f} mm"


def _knot_clearance(robot, knots, obstacle_msg):
    """Smallest distance of the trajectory's knots to the perceived obstacles + the table, as the
    planner saw them (its constraint (7.1d) holds there)."""
    from workcell import plan_result_t
    from workcell.planning.node import obstacles_from_message, table_obstacle
    from workcell.planning.problem import PairSet

    obstacles = (table_obstacle(),) + obstacles_from_message(obstacle_msg, plan_result_t.STATUS_BAD_REQUEST)
    return float(PairSet(robot, obstacles).distances_many(knots).min())


def _segment_report(index, plan, round_trip, obstacle_msg):
    return {"segment": index + 1, "status": "planner error",
            "planner_status": STATUS_NAMES.get(plan.status, str(plan.status)),
            "message": plan.message, "planning_time_s": plan.planning_time, "round_trip_s": round_trip,
            "iterations": plan.iterations, "planner_min_distance_m": plan.min_distance,
            "knots": plan.trajectory.num_knots, "obstacles_seq": obstacle_msg.seq}


def _execute_segment(cell, truth, scenario, index, log):
    """Plan segment `index` (0-based) from the controller's reference and execute it."""
    robot, options = cell.robot, cell.options
    goal = scenario.waypoints[index + 1]
    start = np.array(cell.status.joint_reference)
    obstacle_msg = cell.obstacles
    plan, round_trip = cell.request_plan(start, goal, scenario.segment_steps[index], scenario.d_min)
    report = _segment_report(index, plan, round_trip, obstacle_msg)
    report["obstacles"] = perceived_obstacles(obstacle_msg)
    if plan.status != plan.STATUS_SUCCESS or plan.trajectory.num_knots == 0:
        log(f"segment {index + 1}: the planner answered {report['planner_status']}: {plan.message or 'no trajectory'}"
            " - nothing executed, the run stops")
        return report
    trajectory = plan.trajectory
    knots = np.array(trajectory.positions)
    report["knot_clearance_perceived_m"] = _knot_clearance(robot, knots, obstacle_msg)
    report["trajectory"] = {"time_from_start": list(trajectory.time_from_start), "positions": knots.tolist()}
    duration = trajectory.time_from_start[-1]
    report["duration_s"] = duration
    cell.recording = True
    seq, rejection = cell.command(CMD.MODE_JOINT_TRAJECTORY, trajectory=trajectory)
    if rejection:
        cell.recording = False
        report.update(status="rejected", message=f"rt_controller refused the trajectory: {rejection}")
        log(f"segment {index + 1}: {report['message']} - the run stops")
        return report
    statuses = cell.run_to_done(seq, duration)
    cell.recording = False
    report.update(_measure(robot, truth, statuses, seq, goal, STATUS, options))
    report["status"] = "executed"
    return report


def _measure(robot, truth, statuses, seq, goal, STATUS, options):
    """Tracking, the waypoint, the clearance of the executed motion against the true geometry."""
    moving = [s for s in statuses if s.command_seq == seq and s.state == STATUS.STATE_MOVING]
    tracking = max((float(np.max(np.abs(np.subtract(s.joint_position, s.joint_reference)))) for s in moving),
                   default=0.0)
    final = statuses[-1]
    q = np.array(final.joint_position)
    joint_error = float(np.max(np.abs(q - goal)))
    tcp_error = float(np.linalg.norm(np.array(final.tcp_pose.position) - robot.frame_pose(goal)[:3, 3]))
    clearance = truth.measure(np.array([s.joint_position for s in statuses]))
    return {"tracking_error_rad": tracking, "joint_error_rad": joint_error, "tcp_error_m": tcp_error,
            "reached": joint_error <= options.joint_tolerance_rad and tcp_error <= options.tcp_tolerance_m,
            "min_clearance_m": clearance["min_m"], "certified_clearance_m": clearance["bound_m"],
            "closest": clearance["closest"], "clearance_by_object": clearance["by_object"],
            "statuses": len(statuses)}


def execute_scenario(node, robot, scenario, truth, options=Options(), log=print):
    """The closed loop on the running cell: a dict with 'perception', 'move_to_start', 'segments'
    (one dict each) and 'total'. Raises TrialError when the cell does not answer."""
    cell = Executor(node, robot, options)
    segments = [s - 1 for s in options.segments] or list(range(scenario.num_segments))
    if max(segments) >= scenario.num_segments or segments != list(range(segments[0], segments[-1] + 1)):
        raise TrialError(f"segments {[s + 1 for s in segments]}: expected consecutive segments of "
                             f"1..{scenario.num_segments} (each starts where the previous one ended)")
    report = {"scenario": scenario.name, "error": None, "segments": [], "move_to_start": None}
    cell.wait_for_cell()
    obstacle_msg = cell.wait_for_obstacles()
    cell.wait_for_planner()
    found = perceived_obstacles(obstacle_msg)
    report["perception"] = {"obstacles_seq": obstacle_msg.seq, "obstacles": found,
                            "matches": compare_with_scene(found, truth.objects, options.inflation_m)}
    log(f"perception: {len(found)} obstacles: " + ", ".join(
        f"{o['id']} {o['shape']} at ({', '.join(f'{x:.3f}' for x in o['position'])})" for o in found))
    report["move_to_start"] = _move_to_start(cell, truth, scenario.waypoints[segments[0]], log)
    for index in segments:
        segment = _execute_segment(cell, truth, scenario, index, log)
        report["segments"].append(segment)
        log(_segment_line(segment, [o.name for o in truth.objects if o.kind == "plane"]))
        if segment["status"] != "executed":
            break
    lists = [found] + [s["obstacles"] for s in report["segments"]]
    report["perception"]["all_lists"] = {
        "lists": len(lists), "obstacles": [len(o) for o in lists],
        "centre_error_max_m": max((m["centre_error_m"] for o in lists for m in compare_with_scene(
            o, truth.objects, options.inflation_m)), default=math.inf),
        "size_error_max_m": max((m["size_error_m"] for o in lists for m in compare_with_scene(
            o, truth.objects, options.inflation_m)), default=math.inf)}
    report["total"] = report_total(report, len(segments))
    return report


def _move_to_start(cell, truth, start, log):
    """MODE_JOINT_TARGET to the start when the robot is elsewhere, after checking the straight
    joint move against the perceived obstacles; None when it is already there."""
    here = np.array(cell.status.joint_reference)
    if np.max(np.abs(here - start)) <= START_TOLERANCE_RAD:
        return None
    clear, closest = _move_clear(cell.robot, here, start, cell.obstacles)
    if not clear:
        raise TrialError(f"the straight joint move to the start is not clear of the perceived obstacles "
                             f"({closest}); bring the robot to the start first")
    cell.recording = True
    seq, rejection = cell.command(CMD.MODE_JOINT_TARGET, joint_target=[float(x) for x in start])
    if rejection:
        raise TrialError(f"rt_controller refused the move to the start: {rejection}")
    first = len(cell.statuses)
    cell.run_to_done(seq, 10.0)

    def off_start():
        return float(np.max(np.abs(np.array(cell.status.joint_position) - start)))

    # A joint-target move is fast: let the arm settle onto the start (at most 2 s more).
    end = cell.sim_now() + 2.0
    cell.wait(lambda: off_start() <= cell.options.joint_tolerance_rad or cell.sim_now() >= end, 60.0,
              "CONTROLLER_STATUS stopped coming (is rt_controller running?)")
    cell.recording = False
    clearance = truth.measure(np.array([s.joint_position for s in cell.statuses[first:]]))
    log(f"moved to the start: joint error {off_start() * 1e3:.2f} mrad, min clearance "
        f"{clearance['min_m'] * 1e3:.1f} mm ({clearance['closest']}); checked before against the perceived "
        f"obstacles: {closest}")
    return {"joint_error_rad": off_start(), "checked": closest, "min_clearance_m": clearance["min_m"],
            "certified_clearance_m": clearance["bound_m"], "closest": clearance["closest"]}


def _segment_line(s, planes=()):
    """One line on a segment; the clearance to the objects other than `planes` (the floor)."""
    if s["status"] != "executed":
        return f"segment {s['segment']}: {s['status']}: {s['planner_status']} {s['message']}"
    return (f"segment {s['segment']}: planned in {s['planning_time_s'] * 1e3:.1f} ms ({s['iterations']} it, "
            f"{s['knots']} knots, {s['duration_s']:.2f} s), tracking {s['tracking_error_rad'] * 1e3:.2f} mrad, "
            f"waypoint {'reached' if s['reached'] else 'NOT reached'} (joints {s['joint_error_rad'] * 1e3:.2f} mrad, "
            f"TCP {s['tcp_error_m'] * 1e3:.2f} mm), min clearance " + ", ".join(
                f"{c['min_m'] * 1e3:.1f} mm to {name}" for name, c in s["clearance_by_object"].items()
                if name not in planes))


def report_total(report, wanted):
    """A report's "total" of `wanted` segments (also for a run an error cut short): counts over the
    segments; the clearance over every executed motion, the move to the start included. Success:
    every segment executed and its waypoint reached, and no contact."""
    done = [s for s in report["segments"] if s["status"] == "executed"]
    moves = done + ([report["move_to_start"]] if report.get("move_to_start") else [])
    clearance = min((s["min_clearance_m"] for s in moves), default=math.inf)
    certified = min((s["certified_clearance_m"] for s in moves), default=math.inf)
    total = {"segments": wanted, "planned": sum(s["planner_status"] == "SUCCESS" for s in report["segments"]),
             "executed": len(done), "reached": sum(bool(s["reached"]) for s in done),
             "min_clearance_m": clearance, "certified_clearance_m": certified,
             "max_tracking_error_rad": max((s["tracking_error_rad"] for s in done), default=0.0)}
    by_object = {}
    for segment in done:
        for name, c in segment["clearance_by_object"].items():
            best = by_object.setdefault(name, {"min_m": math.inf, "bound_m": math.inf})
            best["min_m"], best["bound_m"] = min(best["min_m"], c["min_m"]), min(best["bound_m"], c["bound_m"])
    total["clearance_by_object"] = by_object
    total["success"] = (total["executed"] == wanted and total["reached"] == wanted and certified > 0)
    return total


# ---------------------------------------------------------------------------------------------
# Rows for the demo's table
# ---------------------------------------------------------------------------------------------

def result_rows(report, expected=(), blocked=(), solid_names=()):
    """(step, measured, goal, ok) rows for the demo's table (read by workcell.demo.part); the
    clearance row names the objects `solid_names` (all when empty), its ok is the bound over every
    object."""
    rows = []
    matches = report.get("perception", {}).get("matches", [])
    if expected:
        found = sorted({m["object"] for m in matches if m["centre_error_m"] < 0.05})
        rows.append(("perception: obstacles found", f"{len(matches)}: {', '.join(found)}",
                     f"{len(expected)}: {', '.join(sorted(expected))}",
                     len(matches) == len(expected) and found == sorted(expected)))
    every = report.get("perception", {}).get("all_lists")
    if every:
        centre, size = every["centre_error_max_m"], every["size_error_max_m"]
        rows.append((f"perception: centre / size error, {every['lists']} lists (mm)",
                     f"{centre * 1e3:.1f} / {size * 1e3:.1f}", "< 10 / < 10", centre < 0.01 and size < 0.01))
    segments = report.get("segments", [])
    total = report.get("total", {})
    for s in segments:
        if s["segment"] in blocked:
            rows.append((f"planning: path {s['segment']} (blocked), planner time / iterations",
                         f"{s['planning_time_s'] * 1e3:.1f} ms / {s['iterations']} it", "SUCCESS",
                         s["planner_status"] == "SUCCESS"))
    wanted = total.get("segments", 0)
    rows.append(("planning: segments planned from the perceived obstacles", f"{total.get('planned', 0)}/{wanted}",
                 "all", wanted > 0 and total.get("planned") == wanted))
    rows.append(("execution: waypoints reached (2 mm, 2 mrad)", f"{total.get('reached', 0)}/{wanted}", "all",
                 wanted > 0 and total.get("reached") == wanted))
    done = [s for s in segments if s["status"] == "executed"]
    if done:
        tracking = total["max_tracking_error_rad"]
        rows.append(("execution: tracking error (mrad)", f"{tracking * 1e3:.2f}", "< 5", tracking < 5e-3))
        by_object = total["clearance_by_object"]
        solid = {n: c for n, c in by_object.items() if n in solid_names} or by_object
        rows.append((f"execution: min clearance to {' / '.join(solid)} (mm)",
                     " / ".join(f"{c['min_m'] * 1e3:.1f}" for c in solid.values()), "> 0",
                     total["certified_clearance_m"] > 0))
    return rows
