"""workcell.planning.execute: the closed loop's last link (thesis 7.4, Fig. 7.10).

    python -m workcell.planning.execute --scenario python/workcell/planning/scenarios/fig7_8.yaml [--json]

A client of the running cell (sim_bridge or the robot, rt_controller, perception, the planner
process). It waits for rt_controller (CONTROLLER_STATUS) and for perception's first obstacle list
(OBSTACLES), brings the robot to the scenario's start if it is not there (MODE_JOINT_TARGET, after
checking that the straight joint move is clear of the perceived obstacles), and then, segment by
segment: sends a PLAN_REQUEST from the controller's current reference to the segment's waypoint,
takes the PLAN_RESULT's timed trajectory to rt_controller (MODE_JOINT_TRAJECTORY), waits for
STATE_DONE and lets the arm settle. Only the waypoints of the scenario file are used: its
obstacles are not sent anywhere, the planner plans against what perception publishes.

One request per segment, although plan_request_t can carry every waypoint at once: a result has
one planning_time and one iteration count, and the report is per segment; each segment then also
starts exactly where the controller's reference is (rt_controller refuses a trajectory that starts
more than trajectory_start_tolerance, 0.01 rad, away from it) and is planned against the newest
obstacle list.

Per segment it reports: planned, or the planner's status and message; the planner's time and
iterations; the largest tracking error |q - q_ref| while executing; whether the waypoint was
reached (joints within --joint-tolerance and the TCP within --tcp-tolerance after settling); and
the smallest clearance of the executed motion, measured independently of the planner: the joint
positions of every CONTROLLER_STATUS against the TRUE geometry of the scene file (--scene, the
emulator's objects: the table, the pink box, the black cylinder, the floor), with the C++ core's
capsule distances. The core has no cylinder, so a cylinder counts as its enclosing capsule and its
enclosing box, and the larger of the two distances is taken: a lower bound of the true one.

An error result from the planner (or a trajectory the controller refuses) stops the run with a
message saying why; nothing of that result is executed. Exit code 0 when every segment was planned,
executed and reached without contact, 1 otherwise, 2 for a bad command line, scenario or scene.
`execute_scenario(node, ...)` is the same without the command line.
"""
import os

# One BLAS thread, as the planner (small problems).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from workcell.cli import nonnegative_number, positive_number  # noqa: E402
from workcell.node import Node, NodeError, add_node_arguments  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
DEFAULT_SCENE = ROOT / "sim_bridge" / "scenes" / "kinect_obstacles.yaml"
STATUS_NAMES = {0: "SUCCESS", 1: "NOT_CONVERGED", 2: "INFEASIBLE", 3: "IN_COLLISION", 4: "TIMED_OUT",
                5: "BAD_REQUEST"}
SHAPE_NAMES = {0: "sphere", 1: "capsule", 2: "cylinder", 3: "box", 4: "plane"}
START_TOLERANCE_RAD = 2e-3     # closer than this to the start: no move to it


class ExecutionError(Exception):
    """The run cannot go on (the cell is not there, a wait timed out); the message says why."""


class SceneError(ValueError):
    """The scene file cannot give the true geometry; the message names the file and field."""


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


def _number(value, where):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise SceneError(f"{where}: must be a number > 0, not {value!r}")
    return float(value)


def _numbers(value, where, count):
    if not isinstance(value, list) or len(value) != count:
        raise SceneError(f"{where}: must be a list of {count} numbers > 0, not {value!r}")
    return np.array([_number(v, where) for v in value])


def _true_object(entry, where, base_inverse):
    """One `objects` entry of a scene file (docs/scenes.md) -> TrueObject."""
    from workcell import _core
    from workcell.perception.camera import CameraError, parse_pose

    if not isinstance(entry, dict) or "name" not in entry or "shape" not in entry:
        raise SceneError(f"{where}: an object needs 'name' and 'shape'")
    name = str(entry["name"])
    if entry.get("movable"):
        raise SceneError(f"{where} ({name!r}): a movable object; its pose during the run is not known here")
    try:
        pose = base_inverse @ parse_pose(entry.get("pose", {}), _Where(where + ".pose"), allow_look_at=False)
    except CameraError as error:
        raise SceneError(str(error)) from None
    shape = entry["shape"]
    if not isinstance(shape, dict) or len(shape) != 1:
        raise SceneError(f"{where}.shape: must be a mapping with one kind (box, sphere, cylinder, capsule, plane)")
    (kind, spec), = shape.items()
    spec = {} if spec is None else spec
    at = f"{where}.shape.{kind}"
    if not isinstance(spec, dict):
        raise SceneError(f"{at}: must be a mapping of the shape's sizes")
    if kind == "box":
        half = (_numbers(spec["half_extents"], at + ".half_extents", 3) if "half_extents" in spec
                else 0.5 * _numbers(spec.get("size"), at + ".size", 3))
        return TrueObject(name, kind, pose, tuple(2 * half), (_core.Obstacle.box(pose, half),))
    if kind == "sphere":
        r = _number(spec.get("radius"), at + ".radius")
        return TrueObject(name, kind, pose, (2 * r,) * 3, (_core.Obstacle.sphere(pose[:3, 3], r),))
    if kind in ("cylinder", "capsule"):
        r = _number(spec.get("radius"), at + ".radius")
        if "half_length" not in spec and "length" not in spec:
            raise SceneError(f"{at}: needs half_length or length")
        half = _number(spec["half_length"], at + ".half_length") if "half_length" in spec \
            else 0.5 * _number(spec["length"], at + ".length")
        capsule = _core.Obstacle.capsule(pose, half, r)
        if kind == "capsule":
            return TrueObject(name, kind, pose, (2 * r, 2 * r, 2 * half), (capsule,))
        box = _core.Obstacle.box(pose, np.array([r, r, half]))
        return TrueObject(name, kind, pose, (2 * r, 2 * r, 2 * half), (capsule, box))
    if kind == "plane":
        return TrueObject(name, kind, pose, (0.0, 0.0, 0.0), (_core.Obstacle.plane(pose),))
    raise SceneError(f"{at}: shape {kind!r} is not measured (known: box, sphere, cylinder, capsule, plane)")


class _Where:
    """The error texts of perception.camera.parse_pose: 'file: field 'a.b': problem'."""

    def __init__(self, field):
        self.field = field

    def at(self, key):
        return _Where(f"{self.field}.{key}")

    def error(self, problem):
        from workcell.perception.camera import CameraError
        return CameraError(f"{self.field}: {problem}")


def load_true_geometry(path):
    """The static objects of a sim_bridge scene file as TrueObjects in base_link."""
    from workcell.perception.camera import CameraError, parse_pose

    try:
        scene = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as error:
        raise SceneError(f"{path}: cannot read the scene ({error})") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise SceneError(f"{path}{line}: malformed YAML: {getattr(error, 'problem', None) or error}") from None
    if not isinstance(scene, dict) or not isinstance(scene.get("objects"), list):
        raise SceneError(f"{path}: not a scene file: no list 'objects' (docs/scenes.md)")
    base = np.eye(4)
    robot = scene.get("robot")
    if isinstance(robot, dict) and "base_pose" in robot:
        try:
            base = parse_pose(robot["base_pose"], _Where(f"{path}: robot.base_pose"), allow_look_at=False)
        except CameraError as error:
            raise SceneError(str(error)) from None
    inverse = np.linalg.inv(base)
    return tuple(_true_object(entry, f"{path}: objects[{i}]", inverse) for i, entry in enumerate(scene["objects"]))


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
    """The cell as the executor sees it: the latest status and obstacles, the commands it sends,
    the plan requests and their results."""

    def __init__(self, node, robot, options):
        from workcell import controller_command_t, controller_status_t, node_status_t, obstacle_list_t, plan_result_t

        self.node, self.robot, self.options = node, robot, options
        self.CMD, self.STATUS = controller_command_t, controller_status_t
        self.status, self.statuses, self.recording = None, [], False
        self.obstacles, self.obstacle_lists, self.results, self.nodes = None, 0, {}, {}
        self.seq = (os.getpid() % 100000) * 1000     # commands and requests of this run are told apart
        node.subscribe("CONTROLLER_STATUS", controller_status_t, self._on_status)
        node.subscribe("OBSTACLES", obstacle_list_t, self._on_obstacles, keep_latest=True)
        node.subscribe("PLAN_RESULT", plan_result_t, self._on_result)
        node.subscribe("NODE_STATUS", node_status_t, self._on_heartbeat)
        self.RUNNING = node_status_t.STATE_RUNNING

    def _on_status(self, msg):
        self.status = msg
        if self.recording:
            self.statuses.append(msg)

    def _on_obstacles(self, msg):
        self.obstacles = msg
        self.obstacle_lists += 1

    def _on_result(self, msg):
        self.results[msg.request_seq] = msg

    def _on_heartbeat(self, msg):
        self.nodes[msg.name] = msg.state

    # -- waiting --------------------------------------------------------------------------------
    def wait(self, done, wall_timeout_s, what):
        """Spin until done(); ExecutionError naming `what` after wall_timeout_s."""
        deadline = time.monotonic() + wall_timeout_s
        self.node.spin(until=lambda: done() or time.monotonic() > deadline)
        if self.node.stop_requested:
            raise ExecutionError("stopped (signal)")
        if not done():
            raise ExecutionError(f"{what}: not within {wall_timeout_s:g} s")

    def sim_now(self):
        return self.status.utime * 1e-6 if self.status else 0.0

    def wait_sim(self, seconds):
        """Wait `seconds` of the controller's (simulated or real) time."""
        end = self.sim_now() + seconds
        self.wait(lambda: self.sim_now() >= end, 10.0 + 20.0 * seconds,
                  "CONTROLLER_STATUS stopped coming (is rt_controller running?)")

    def wait_for_cell(self):
        self.wait(lambda: self.status is not None, self.options.cell_timeout_s,
                  "no CONTROLLER_STATUS (is rt_controller running, and the emulator or robot?)")
        if self.status.state == self.STATUS.STATE_STOPPED:
            raise ExecutionError(f"the controller is stopped: {self.status.safety_text or 'no reason given'}")
        self.wait_sim(1.0)                          # servo on, brakes released, settled

    def wait_for_planner(self):
        """Until the planner's heartbeat says it runs (it has subscribed PLAN_REQUEST and OBSTACLES
        by then), and one more obstacle list has come: the planner has heard that one too, before
        any request sent after it. A request sent earlier would be lost, or refused for want of
        obstacles."""
        name = self.options.planner_name
        self.wait(lambda: self.nodes.get(name) == self.RUNNING, self.options.cell_timeout_s,
                  f"no heartbeat of a running node '{name}' on NODE_STATUS (is the planner running? --planner-name)")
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
    def _next_seq(self):
        self.seq += 1
        return self.seq

    def command(self, mode, **fields):
        """Send a controller command; (seq, "" when taken, else the controller's rejection)."""
        c = self.CMD()
        c.utime, c.seq, c.mode, c.speed_scale = self.node.clock.utime(), self._next_seq(), mode, 1.0
        c.num_joints = len(fields.get("joint_target", []))
        for key, value in fields.items():
            setattr(c, key, value)
        self.node.publish("CONTROLLER_COMMAND", c)
        self.wait(lambda: c.seq in (self.status.command_seq, self.status.rejected_seq), 10.0,
                  f"controller command {c.seq}: neither taken nor refused")
        return c.seq, ("" if self.status.command_seq == c.seq else self.status.rejection or "rejected")

    def run_to_done(self, seq, duration_s):
        """Wait until command `seq` is done, then settle; the statuses meanwhile."""
        first = len(self.statuses)
        self.wait(lambda: self.status.command_seq != seq or self.status.state in
                  (self.STATUS.STATE_DONE, self.STATUS.STATE_STOPPED),
                  20.0 + 10.0 * duration_s, f"command {seq} did not finish")
        if self.status.state == self.STATUS.STATE_STOPPED:
            raise ExecutionError(f"the controller stopped during command {seq}: {self.status.safety_text}")
        if self.status.command_seq != seq:
            raise ExecutionError(f"command {seq} was replaced by command {self.status.command_seq} from "
                                 "another process (only one process should command the controller)")
        self.wait_sim(self.options.settle_s)
        return self.statuses[first:]

    def request_plan(self, start, goal, steps, d_min):
        """One PLAN_REQUEST (rest to rest, GOAL_JOINT); (result, wall round trip s)."""
        from workcell import plan_request_t, pose_t

        r = plan_request_t()
        r.utime, r.seq = self.node.clock.utime(), self._next_seq()
        r.num_joints = len(start)
        r.start_position, r.start_velocity = [float(x) for x in start], [0.0] * len(start)
        r.goal_type, r.goal_position = plan_request_t.GOAL_JOINT, [float(x) for x in goal]
        r.goal_pose = pose_t()
        r.goal_pose.orientation = [1.0, 0.0, 0.0, 0.0]
        r.num_waypoints, r.waypoints, r.planner = 0, [], "cfs"
        r.horizon_steps, r.duration, r.d_min, r.time_limit, r.max_iterations = int(steps), 0.0, float(d_min), 0.0, 0
        sent = time.monotonic()
        self.node.publish("PLAN_REQUEST", r)
        self.wait(lambda: r.seq in self.results, self.options.plan_timeout_s,
                  f"no PLAN_RESULT for request {r.seq} (is the planner running?)")
        return self.results.pop(r.seq), time.monotonic() - sent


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
    seq, rejection = cell.command(cell.CMD.MODE_JOINT_TRAJECTORY, trajectory=trajectory)
    if rejection:
        cell.recording = False
        report.update(status="rejected", message=f"rt_controller refused the trajectory: {rejection}")
        log(f"segment {index + 1}: {report['message']} - the run stops")
        return report
    statuses = cell.run_to_done(seq, duration)
    cell.recording = False
    report.update(_measure(robot, truth, statuses, seq, goal, cell.STATUS, options))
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
    (one dict each) and 'total'. Raises ExecutionError when the cell does not answer."""
    cell = Executor(node, robot, options)
    segments = [s - 1 for s in options.segments] or list(range(scenario.num_segments))
    if max(segments) >= scenario.num_segments or segments != list(range(segments[0], segments[-1] + 1)):
        raise ExecutionError(f"segments {[s + 1 for s in segments]}: expected consecutive segments of "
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
    report["total"] = _total(report, len(segments))
    return report


def _move_to_start(cell, truth, start, log):
    """MODE_JOINT_TARGET to the start when the robot is elsewhere, after checking the straight
    joint move against the perceived obstacles; None when it is already there."""
    here = np.array(cell.status.joint_reference)
    if np.max(np.abs(here - start)) <= START_TOLERANCE_RAD:
        return None
    clear, closest = _move_clear(cell.robot, here, start, cell.obstacles)
    if not clear:
        raise ExecutionError(f"the straight joint move to the start is not clear of the perceived obstacles "
                             f"({closest}); bring the robot to the start first")
    cell.recording = True
    seq, rejection = cell.command(cell.CMD.MODE_JOINT_TARGET, joint_target=[float(x) for x in start])
    if rejection:
        raise ExecutionError(f"rt_controller refused the move to the start: {rejection}")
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


def _total(report, wanted):
    """Counts over the segments; the clearance over every executed motion, the move to the start
    included. Success: every segment executed and its waypoint reached, and no contact."""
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
    """(step, measured, goal, ok) rows as demo_scenario writes them; the clearance row names the
    objects `solid_names` (all when empty), its ok is the bound over every object."""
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


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------

def _segment_list(text):
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected segment numbers like 3,4, not {text!r}") from None
    if not values or min(values) < 1 or values != sorted(set(values)):
        raise argparse.ArgumentTypeError(f"expected increasing segment numbers from 1, like 3,4, not {text!r}")
    return tuple(values)


def _consecutive_segments(text):
    values = _segment_list(text)
    if list(values) != list(range(values[0], values[-1] + 1)):
        raise argparse.ArgumentTypeError(f"expected consecutive segments like 3,4 (each starts where the previous "
                                         f"one ended), not {text!r}")
    return values


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m workcell.planning.execute",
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
    parser.add_argument("--blocked", type=_segment_list, default=(), metavar="LIST",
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
    path.write_text(json.dumps(data, indent=1, default=_json_value))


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
    try:
        from workcell import _core
        from workcell.planning.problem import ScenarioError, load_scenario
    except ImportError as error:
        print(f"error: the executor needs the build ({error}); run tools/workcell build", file=sys.stderr)
        return 2
    robot = _core.Robot()
    try:
        scenario = load_scenario(args.scenario, robot)
        truth = Clearance(robot, load_true_geometry(args.scene))
    except (ScenarioError, SceneError) as error:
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
        except ExecutionError as error:
            report["error"] = str(error)
            log(f"error: {error}")
    report.setdefault("total", _total(report, len(args.segments or range(scenario.num_segments))))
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
