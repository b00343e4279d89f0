"""workcell.planning.node: the planner process (thesis chapter 7, the fast robot motion planner).

    python -m workcell.planning.node [--lcm-url URL] [--defaults SCENARIO.yaml] [--robots left,right]

Answers every PLAN_REQUEST on PLAN_RESULT (`request_seq` naming it) with a timed joint trajectory
planned against the latest OBSTACLES and the table top by planning.planner (CFS, the OMPL
fallback, temporal optimisation, the dense check), or an error result that says why there is
none; it never attaches a colliding trajectory and keeps serving after every error. The
transport-free part is `MotionPlanner.answer(request, obstacles, moving)`. Statuses, defaults and
the request's fields: docs/planning.md ("The planner process").

With `--robots left,right` it serves a cell of several arms (docs/planning.md, "Two arms"): a
request names its arm (`robot`), and is planned against the other arms too: each one's latest
trajectory this planner gave it (aligned by its start utime) while that still runs, else the arm
standing where its latest `<PREFIX>CONTROLLER_STATUS` says; the arms' bases come from FRAMES.
"""
import os

# One BLAS thread, as tools/workcell plan and the benchmark (the problems are small).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import functools  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import deque  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from workcell.cli import built_robot, positive_number  # noqa: E402
from workcell.node import Node, NodeError, add_node_arguments  # noqa: E402

REQUEST_CHANNEL = "PLAN_REQUEST"
RESULT_CHANNEL = "PLAN_RESULT"
OBSTACLES_CHANNEL = "OBSTACLES"
DEFAULTS_FILE = Path(__file__).resolve().parent / "scenarios" / "fig7_8.yaml"
MAX_QUEUED_REQUESTS = 32
FRAMES_CHANNEL = "FRAMES"
MOVING_START_RAD_S = 1e-3      # a start faster than this in any joint is not "at rest"
SAME_CONFIGURATION_RAD = 1e-9  # consecutive configurations closer than this are one
DT_MARGIN = 2.0                # fixed step: this many times the rest-to-rest time the limits need

log = logging.getLogger("workcell.planning.node")


class RequestError(Exception):
    """A request (or the obstacle list it would be planned against) that gets an error result."""

    def __init__(self, status, message):
        super().__init__(message)
        self.status, self.message = status, message


# ---------------------------------------------------------------------------------------------
# Obstacle lists
# ---------------------------------------------------------------------------------------------

def table_obstacle():
    """The cell's table top: the plane z = 0 of base_link (docs/scenes.md), not checked against
    the base turret standing on it."""
    from workcell import _core
    from workcell.planning.problem import NamedObstacle

    return NamedObstacle("table", "plane", _core.Obstacle.plane(np.eye(4)), ("turret",))


def _pose_matrix(pose, what):
    from workcell.planning.problem import quaternion_matrix

    position, q = np.array(pose.position, dtype=float), np.array(pose.orientation, dtype=float)
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(q))):
        raise ValueError(f"{what}: the pose has non-finite values")
    if np.linalg.norm(q) < 1e-6:
        raise ValueError(f"{what}: the pose's quaternion is zero")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quaternion_matrix(*q), position
    return T


@functools.lru_cache(maxsize=None)
def shape_names():
    """{obstacle_t.SHAPE_* value: its name in lower case}, from the generated type."""
    from workcell import obstacle_t

    return {getattr(obstacle_t, name): name[len("SHAPE_"):].lower()
            for name in dir(obstacle_t) if name.startswith("SHAPE_")}


def obstacles_from_message(msg, BAD_REQUEST, frame_pose=None):
    """obstacle_list_t -> tuple of NamedObstacle; RequestError(BAD_REQUEST) naming the obstacle
    for an unknown shape, a bad size or pose, or a frame other than base_link. With `frame_pose`
    (4x4: the list's frame in the planned arm's base_link, a cell of several arms) the list may
    be in any frame and its poses are turned into the arm's base_link."""
    from workcell import _core
    from workcell.planning.problem import NamedObstacle

    where = f"OBSTACLES seq {msg.seq}"
    if frame_pose is None and msg.frame not in ("", "base_link"):
        raise RequestError(BAD_REQUEST, f"{where}: frame {msg.frame!r}: the planner needs obstacles in base_link")
    named = []
    for i, o in enumerate(msg.obstacles):
        what = f"{where}: obstacle {i} ({o.id!r})"
        shape = shape_names().get(o.shape)
        if shape is None:
            known = ", ".join(f"{v} {k}" for k, v in shape_names().items())
            raise RequestError(BAD_REQUEST, f"{what}: unknown shape {o.shape} (known: {known})")
        try:
            T = _pose_matrix(o.pose, what)
            if frame_pose is not None:
                T = frame_pose @ T
            if shape == "sphere":
                obstacle = _core.Obstacle.sphere(T[:3, 3], o.radius)
            elif shape in ("capsule", "cylinder"):          # a cylinder as its enclosing capsule
                obstacle = _core.Obstacle.capsule(T, o.half_length, o.radius)
            elif shape == "box":
                obstacle = _core.Obstacle.box(T, np.array(o.half_extents, dtype=float))
            else:
                obstacle = _core.Obstacle.plane(T)
        except ValueError as error:
            raise RequestError(BAD_REQUEST, f"{what} ({shape}): {error}") from None
        named.append(NamedObstacle(o.id or f"obstacle_{i}", shape, obstacle))
    return tuple(named)


# ---------------------------------------------------------------------------------------------
# Planning one request (transport-free)
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class PlannerDefaults:
    """What a request's zero fields mean: taken from a scenario file."""
    weights: object
    limits: object
    settings: object
    d_min: float
    steps_per_segment: int
    dt: float

    @classmethod
    def from_scenario(cls, scenario):
        return cls(scenario.weights, scenario.limits, scenario.settings, scenario.d_min,
                   max(2, round(sum(scenario.segment_steps) / len(scenario.segment_steps))), scenario.dt)


def split_steps(total, segments):
    """Equal steps per segment, the first segments taking the remainder."""
    base, extra = divmod(total, segments)
    return tuple(base + (1 if i < extra else 0) for i in range(segments))


class MotionPlanner:
    """plan_request_t + obstacles -> plan_result_t, with planner.Planner (CFS with the OMPL
    fallback, CFS temporal optimisation, the dense check). Keeps its solvers between
    requests with the same settings, so their QP set-up is reused."""

    def __init__(self, robot, defaults, resolution_m):
        # The planner is imported here, not at the first request (scipy takes a fifth of a second).
        from workcell import plan_request_t, plan_result_t
        from workcell.planning import planner  # noqa: F401

        self.robot, self.defaults, self.resolution_m = robot, defaults, resolution_m
        self.request_cls, self.result_cls = plan_request_t, plan_result_t
        self._planners = {}

    # -- the request ------------------------------------------------------------------------
    def _status(self, name):
        return getattr(self.result_cls, "STATUS_" + name)

    def _fail(self, status, message):
        raise RequestError(self._status(status), message)

    def _finite(self, values, what):
        a = np.array(values, dtype=float)
        if not np.all(np.isfinite(a)):
            self._fail("BAD_REQUEST", f"{what}: not finite ({a.ravel()[~np.isfinite(a.ravel())][0]})")
        return a

    def configurations(self, req):
        """The path to plan as configurations (start, waypoints..., goal), checked: sizes,
        finiteness, rest, goal type, limits; consecutive repeats merged."""
        dof = self.robot.model.dof
        if req.num_joints != dof:
            self._fail("BAD_REQUEST", f"num_joints {req.num_joints}: the robot has {dof} joints")
        start = self._finite(req.start_position, "start_position")
        velocity = self._finite(req.start_velocity, "start_velocity")
        if np.max(np.abs(velocity)) > MOVING_START_RAD_S:
            self._fail("BAD_REQUEST", f"start_velocity {np.round(velocity, 4).tolist()} rad/s: the planner plans "
                                      "from rest (every joint below %g rad/s)" % MOVING_START_RAD_S)
        path = [("start", start)]
        for i in range(req.num_waypoints):
            path.append((f"waypoints[{i}]", self._finite(req.waypoints[i], f"waypoints[{i}]")))
        R = self.request_cls
        if req.goal_type == R.GOAL_JOINT:
            path.append(("goal_position", self._finite(req.goal_position, "goal_position")))
        elif req.goal_type == R.GOAL_POSE:
            path.append(("goal_pose", self._goal_from_pose(req.goal_pose, path[-1][1])))
        else:
            self._fail("BAD_REQUEST", f"goal_type {req.goal_type}: expected GOAL_JOINT ({R.GOAL_JOINT}) "
                                      f"or GOAL_POSE ({R.GOAL_POSE})")
        limits = self.defaults.limits
        for what, q in path:
            outside = (q < limits.lower - 1e-9) | (q > limits.upper + 1e-9)
            if outside.any():
                j = int(np.argmax(outside))
                self._fail("INFEASIBLE", f"{what}: joint_{j + 1} = {q[j]:.4f} rad is outside its limits "
                                         f"[{limits.lower[j]:.4f}, {limits.upper[j]:.4f}]")
        merged = [path[0]]
        for what, q in path[1:]:
            if np.max(np.abs(q - merged[-1][1])) > SAME_CONFIGURATION_RAD:
                merged.append((what, q))
        if len(merged) < 2:
            self._fail("BAD_REQUEST", "empty path: no waypoint and a goal equal to the start, nothing to plan")
        return merged

    def _goal_from_pose(self, pose, seed):
        try:
            T = _pose_matrix(pose, "goal_pose")
        except ValueError as error:
            self._fail("BAD_REQUEST", str(error))
        q = self.robot.ik_nearest(T, seed)
        if q is None:
            self._fail("INFEASIBLE", f"goal_pose at {np.round(T[:3, 3], 4).tolist()} m is not reachable "
                                     "(no IK solution within the joint limits)")
        return np.asarray(q)

    def _check_clearance(self, path, obstacles, d_min, moving=()):
        """Every configuration of the path d_min from the obstacles; the start also from the
        moving arms where they are at the start (time 0); the rest meets them at times the plan
        gives, which its timed check judges."""
        from workcell.planning.problem import PairSet

        pairs = PairSet(self.robot, obstacles)
        for i, (what, q) in enumerate(path):
            if i == 0 and moving:
                moving_pairs = PairSet(self.robot, obstacles, moving)
                d = moving_pairs.distances(q, 0.0)
                if d.size and d.min() < d_min:
                    k = int(np.argmin(d))
                    self._fail("IN_COLLISION", f"{what}: capsule '{moving_pairs.capsule_name(k)}' is {d[k]:.4f} m "
                                               f"from '{moving_pairs.obstacle_name(k)}' at the start "
                                               f"(d_min {d_min} m)")
                continue
            d = pairs.distances(q)
            if d.size and d.min() < d_min:
                k = int(np.argmin(d))
                self._fail("IN_COLLISION", f"{what}: capsule '{pairs.capsule_name(k)}' is {d[k]:.4f} m from "
                                           f"obstacle '{pairs.obstacle_name(k)}' (d_min {d_min} m)")

    def _scenario(self, req, path, obstacles, moving=()):
        """The request as a Scenario (the problem objects of the offline planner). Against moving
        arms (their clock's 0 the trajectory's start) the fixed step is long enough for the whole
        trajectory to last while they move, unless `duration` fixes it: the arm then never waits
        at its goal for an arm still moving (the check judges such a hold)."""
        from workcell.planning.problem import Scenario

        D = self.defaults
        segments = len(path) - 1
        if req.horizon_steps < 0 or req.max_iterations < 0:
            self._fail("BAD_REQUEST", "horizon_steps and max_iterations must be >= 0 (0: the planner's default)")
        for name in ("d_min", "duration", "time_limit"):
            value = getattr(req, name)
            if not math.isfinite(value) or value < 0:
                self._fail("BAD_REQUEST", f"{name} {value}: expected a finite number >= 0 (0: the planner's default)")
        total = req.horizon_steps or D.steps_per_segment * segments
        if total < 2 * segments:
            self._fail("BAD_REQUEST", f"horizon_steps {total}: at least 2 per segment ({segments} segments)")
        steps = split_steps(total, segments)
        waypoints = np.array([q for _, q in path])
        needed = self._rest_to_rest_time(waypoints)        # per segment, s
        if req.duration > 0:
            dt = req.duration / total
            shortest = max(n * dt / t for n, t in zip(steps, needed) if t > 0)
            if shortest < 1.0:
                self._fail("INFEASIBLE", f"duration {req.duration} s is too short: the joint velocity and "
                                         f"acceleration limits need at least {req.duration / shortest:.3f} s")
        else:
            dt = max(D.dt, max(DT_MARGIN * t / n for n, t in zip(steps, needed)))
            if moving:
                dt = max(dt, max(arm.end_time for arm in moving) / total)
        settings = dataclasses.replace(D.settings, max_iterations=req.max_iterations or D.settings.max_iterations,
                                       time_limit_s=req.time_limit or D.settings.time_limit_s)
        return Scenario(name=f"request {req.seq}", source=f"PLAN_REQUEST seq {req.seq}", waypoints=waypoints,
                        segment_steps=steps, dt=dt, d_min=req.d_min or D.d_min, obstacles=tuple(obstacles),
                        weights=D.weights, limits=D.limits, settings=settings, moving=tuple(moving))

    def _rest_to_rest_time(self, waypoints):
        """Per segment, the shortest rest-to-rest time along the straight line: each joint needs
        max(|d| / v_max, 2 sqrt(|d| / a_max))."""
        limits = self.defaults.limits
        d = np.abs(np.diff(waypoints, axis=0))
        return np.max(np.maximum(d / limits.velocity, 2.0 * np.sqrt(d / limits.acceleration)), axis=1)

    # -- planning ---------------------------------------------------------------------------
    def _planner(self, settings):
        from workcell.planning.planner import Planner

        if settings not in self._planners:
            if len(self._planners) > 8:
                self._planners.clear()
            self._planners[settings] = Planner("cfs", settings, self.resolution_m)
        return self._planners[settings]

    def answer(self, req, obstacles, moving=()):
        """The plan_result_t for `req` planned against `obstacles` (NamedObstacle) and `moving`
        (moving.MovingArm: other arms' trajectories, time 0 this trajectory's start), utime and
        seq left for the sender. Never raises for a bad request: the result says what was wrong.
        Against moving arms the trajectory keeps its fixed step (retimed, its knots would move
        against theirs)."""
        started = time.perf_counter()
        result = self.result_cls()
        result.request_seq = req.seq
        result.robot = req.robot if isinstance(req.robot, str) else ""
        result.trajectory = self.empty_trajectory()
        try:
            if req.planner not in ("", "cfs"):
                self._fail("BAD_REQUEST", f"planner {req.planner!r}: unknown (known: cfs, or \"\" for the default)")
            path = self.configurations(req)
            scenario = self._scenario(req, path, obstacles, moving)
            self._check_clearance(path, scenario.obstacles, scenario.d_min, scenario.moving)
            plans = self._plan(scenario, temporal=req.duration == 0 and not moving)
            self._fill(result, plans, scenario, started)
        except RequestError as error:
            result.status, result.message = error.status, error.message
        result.planning_time = time.perf_counter() - started
        return result

    def _plan(self, scenario, temporal):
        from workcell.planning.planner import plan_segment

        planner = self._planner(scenario.settings)
        limit = scenario.settings.time_limit_s
        started = time.perf_counter()
        plans = []
        for index in range(scenario.num_segments):
            if limit and time.perf_counter() - started > limit:
                self._fail("TIMED_OUT", f"time limit {limit} s reached after {index} of {scenario.num_segments} "
                                        "segments")
            plans.append(plan_segment(planner, scenario, self.robot, index, temporal, self.resolution_m))
        return plans

    def _fill(self, result, plans, scenario, started):
        """Status, message and (when the whole path is collision-free) the trajectory. A solver
        that ran out of time or did not converge says so first; a converged path that the dense
        check finds in contact (after the OMPL fallback) is infeasible."""
        result.iterations = sum(p.trajectory.iterations for p in plans)
        result.min_distance = min(p.check.min_distance_m for p in plans)
        clear = all(p.check.collision_free and p.check.within_limits for p in plans)
        unconverged = [p for p in plans if not p.converged]
        limit = scenario.settings.time_limit_s
        notes = "".join(f"; segment {p.segment}: {p.trajectory.message or 'not converged'}"
                        + (f" (temporal: {p.timed.message})" if p.timed and p.timed.message else "")
                        for p in unconverged)
        if any("time limit" in p.trajectory.message for p in unconverged) or (
                limit and time.perf_counter() - started > limit):
            result.status, result.message = self._status("TIMED_OUT"), f"time limit {limit} s reached{notes}"
        elif unconverged:
            result.status, result.message = self._status("NOT_CONVERGED"), notes[2:]
        elif not clear:
            worst = min(plans, key=lambda p: p.check.certified_min_m)
            result.status = self._status("INFEASIBLE")
            result.message = (f"no collision-free trajectory: segment {worst.segment}: {worst.check.worst_pair} "
                              f"{worst.check.min_distance_m * 1e3:.1f} mm at step {worst.check.worst_step + 1}"
                              + (f" ({worst.trajectory.message})" if worst.trajectory.message else ""))
        else:
            result.status, result.message = self._status("SUCCESS"), ""
        if not clear and result.status != self._status("INFEASIBLE"):
            result.message += "; no trajectory attached: the last iterate is not collision-free"
        for p in plans:
            if p.trajectory.message:
                log.info("request %d segment %d: %s", result.request_seq, p.segment, p.trajectory.message)
        if clear:
            result.trajectory = self._trajectory(plans, scenario)

    def empty_trajectory(self):
        """The joint_trajectory_t of a result without a trajectory (num_knots 0)."""
        return self._trajectory([])

    def _trajectory(self, plans, scenario=None):
        """joint_trajectory_t through every segment; a waypoint's knot appears once (the segment
        that ends there)."""
        from workcell import joint_trajectory_t
        from workcell.planning.temporal import TemporalProblem, timed_trajectory

        msg = joint_trajectory_t()
        msg.utime = 0
        msg.num_joints = self.robot.model.dof
        msg.joint_names = list(self.robot.model.joint_names)
        times, positions, velocities, accelerations = [], [], [], []
        offset = 0.0
        for i, p in enumerate(plans):
            timed = p.timed
            if timed is None:               # equal steps of dt, velocities and accelerations as (7.7)
                problem = TemporalProblem(p.trajectory.knots, scenario.limits, scenario.weights)
                timed = timed_trajectory(problem, np.full(problem.steps, scenario.dt), "fixed", True, 0, 0.0)
            first = 0 if i == 0 else 1
            times.extend(offset + timed.times[first:])
            positions.extend(timed.knots[first:])
            velocities.extend(timed.velocities[first:])
            accelerations.extend(timed.accelerations[first:])
            offset += timed.times[-1]
        msg.num_knots = len(times)
        msg.time_from_start = [float(t) for t in times]
        msg.positions = [list(map(float, q)) for q in positions]
        msg.velocities = [list(map(float, v)) for v in velocities]
        msg.accelerations = [list(map(float, a)) for a in accelerations]
        return msg


# ---------------------------------------------------------------------------------------------
# The process
# ---------------------------------------------------------------------------------------------

class PlannerNode:
    """The LCM side: requests are queued by the handler and planned in the loop (a plan takes
    milliseconds to seconds; the handler must return at once), one result per request.

    With `robots` (names, a cell of several arms) it also keeps, per arm, the latest
    CONTROLLER_STATUS on its prefixed channel and the latest trajectory it planned for it (with
    the utime of its knot 0), and the latest FRAMES; `serve_pending` turns them into the other
    arms' obstacles of each request (`arm_context`). Without `robots` it serves one arm as
    before: a request must not name one."""

    def __init__(self, node, planner, with_table=True, max_obstacle_age_s=1.0, allow_no_obstacles=False,
                 robots=(), max_status_age_s=1.0, max_frames_age_s=3.0, start_lead_s=0.5):
        from workcell import controller_status_t, frame_list_t, obstacle_list_t, plan_request_t, plan_result_t
        from workcell.channels import RobotChannels, prefix_of

        self.node, self.planner = node, planner
        self.with_table, self.max_obstacle_age_s = with_table, max_obstacle_age_s
        self.allow_no_obstacles = allow_no_obstacles
        self.BAD_REQUEST = plan_result_t.STATUS_BAD_REQUEST
        self.INFEASIBLE = plan_result_t.STATUS_INFEASIBLE
        self.IN_COLLISION = plan_result_t.STATUS_IN_COLLISION
        self.queue = deque()
        self.obstacles = None          # (received node time s, seq, NamedObstacles or None, error or None)
        self.result_seq = 0
        self.answered = 0
        self.robots = tuple(robots)
        self.channels = {name: RobotChannels(prefix_of(name)) for name in self.robots}
        self.max_status_age_s, self.max_frames_age_s = max_status_age_s, max_frames_age_s
        self.start_lead_s = start_lead_s
        self.statuses = {}             # robot -> (received node time s, controller_status_t)
        self.plans = {}                # robot -> (utime of knot 0, times s, knots, clock epoch) of its latest trajectory
        self.frames = None             # (received node time s, seq, FrameTree or None, error text or None)
        self._obstacle_msg = None      # a cell of several arms: the list as received (turned per arm)
        node.subscribe(REQUEST_CHANNEL, plan_request_t, self._on_request)
        node.subscribe(OBSTACLES_CHANNEL, obstacle_list_t, self._on_obstacles, keep_latest=True)
        if self.robots:
            node.subscribe(FRAMES_CHANNEL, frame_list_t, self._on_frames, keep_latest=True)
            for name, channels in self.channels.items():
                node.subscribe(channels.controller_status, controller_status_t,
                               functools.partial(self._on_status, name), keep_latest=True)

    def _on_request(self, msg):
        if len(self.queue) >= MAX_QUEUED_REQUESTS:
            self._publish(self._error(msg, self.BAD_REQUEST, f"planner busy: {MAX_QUEUED_REQUESTS} requests queued"))
            return
        self.queue.append(msg)

    def _on_obstacles(self, msg):
        if self.robots:                # turned into each arm's base_link at planning time
            self._obstacle_msg = msg
            self.obstacles = (self.node.clock.now(), msg.seq, (), None)
            return
        try:
            self.obstacles = (self.node.clock.now(), msg.seq, obstacles_from_message(msg, self.BAD_REQUEST), None)
        except RequestError as error:
            self.obstacles = (self.node.clock.now(), msg.seq, None, error)

    def _on_status(self, robot, msg):
        self.statuses[robot] = (self.node.clock.now(), msg)

    def _on_frames(self, msg):
        from workcell.frames import FrameError, FrameTree

        try:
            self.frames = (self.node.clock.now(), msg.seq, FrameTree.from_message(msg), None)
        except FrameError as error:
            self.frames = (self.node.clock.now(), msg.seq, None, str(error))

    def _error(self, req, status, message):
        result = self.planner.result_cls()
        result.request_seq, result.status, result.message = req.seq, status, message
        result.robot = req.robot if isinstance(req.robot, str) else ""
        result.trajectory = self.planner.empty_trajectory()
        return result

    def current_obstacles(self, robot=""):
        """The obstacles to plan against now (for arm `robot` in a cell of several, in its
        base_link), or RequestError saying why there are none."""
        fixed = (table_obstacle(),) if self.with_table else ()
        if self.obstacles is None:
            if self.allow_no_obstacles:
                return fixed
            raise RequestError(self.INFEASIBLE, f"no obstacle list: nothing heard on {OBSTACLES_CHANNEL} yet "
                                                "(start perception, or --allow-no-obstacles for a cell without any)")
        received, seq, named, error = self.obstacles
        if error is not None:
            raise error
        age = self.node.clock.now() - received
        if age > self.max_obstacle_age_s:
            raise RequestError(self.INFEASIBLE, f"the latest obstacle list (seq {seq}) is {age:.2f} s old "
                                                f"(--max-obstacle-age {self.max_obstacle_age_s} s)")
        if self.robots:
            msg = self._obstacle_msg
            if msg.frame in ("", "base_link"):
                raise RequestError(self.BAD_REQUEST, f"OBSTACLES seq {seq}: frame {msg.frame!r} names no arm's "
                                                     "base in a cell of several arms (give world or "
                                                     "<robot>_base_link)")
            named = obstacles_from_message(msg, self.BAD_REQUEST, self._lookup(robot, msg.frame, "OBSTACLES"))
        return fixed + named

    # -- a cell of several arms ------------------------------------------------------------
    def _frame_tree(self):
        if self.frames is None:
            raise RequestError(self.INFEASIBLE, f"no frames: nothing heard on {FRAMES_CHANNEL} yet (the arms' "
                                                "bases in the world are needed to plan one against another)")
        received, seq, tree, error = self.frames
        if error is not None:
            raise RequestError(self.INFEASIBLE, f"the latest {FRAMES_CHANNEL} list (seq {seq}) is unusable: {error}")
        age = self.node.clock.now() - received
        if age > self.max_frames_age_s:
            raise RequestError(self.INFEASIBLE, f"the latest {FRAMES_CHANNEL} list (seq {seq}) is {age:.2f} s old "
                                                f"(--max-frames-age {self.max_frames_age_s} s)")
        return tree

    def _lookup(self, robot, frame, what):
        """`frame` in arm `robot`'s base_link, from FRAMES (4x4)."""
        from workcell.frames import FrameError

        try:
            return self._frame_tree().lookup(self.channels[robot].base_frame, frame)
        except FrameError as error:
            raise RequestError(self.INFEASIBLE, f"{what}: {error}") from None

    def _standing_position(self, robot):
        """Where arm `robot` stands by its latest status; RequestError naming the channel when
        there is none, it is old, or it is malformed."""
        channel = self.channels[robot].controller_status
        if robot not in self.statuses:
            raise RequestError(self.INFEASIBLE, f"{robot} has no plan running and no position: nothing heard on "
                                                f"{channel} yet")
        received, msg = self.statuses[robot]
        age = self.node.clock.now() - received
        if age > self.max_status_age_s:
            raise RequestError(self.INFEASIBLE, f"{robot} has no plan running and its latest status on {channel} "
                                                f"(seq {msg.seq}) is {age:.2f} s old (--max-status-age "
                                                f"{self.max_status_age_s} s)")
        dof = self.planner.robot.model.dof
        q = np.array(msg.joint_position, dtype=float)
        if msg.num_joints != dof or q.shape != (dof,):
            raise RequestError(self.INFEASIBLE, f"{channel} seq {msg.seq}: {msg.num_joints} joints, the arm has {dof}")
        if not np.all(np.isfinite(q)):
            raise RequestError(self.INFEASIBLE, f"{channel} seq {msg.seq}: joint_position is not finite")
        return q

    def arm_context(self, req, start_utime):
        """(static obstacles, moving arms) of the other arms for a request for arm req.robot whose
        trajectory starts at start_utime: each other arm moving along its latest trajectory when
        that still runs then (its times shifted onto the new trajectory's clock), else standing at
        its status's position; RequestError naming what is missing."""
        from workcell.planning.moving import MovingArm, standing_obstacles

        robot = req.robot
        if not isinstance(robot, str) or robot not in self.robots:
            known = ", ".join(self.robots)
            raise RequestError(self.BAD_REQUEST, f"robot {robot!r}: unknown (this planner serves {known}; "
                                                 "name the arm to plan for)")
        static, moving = [], []
        for other in self.robots:
            if other == robot:
                continue
            base = self._lookup(robot, self.channels[other].base_frame, f"{other}'s base")
            plan = self.plans.get(other)
            if plan is not None and plan[3] == self.node.clock.epoch:     # a new clock (emulator) voids it
                utime, times, knots, _ = plan
                shift = (start_utime - utime) * 1e-6
                if times[-1] - shift > 0:           # it still moves when this trajectory starts
                    moving.append(MovingArm(self.planner.robot, base, times - shift, knots, other))
                    continue
            static.extend(standing_obstacles(self.planner.robot, base, self._standing_position(other), other))
        return tuple(static), tuple(moving)

    def serve_pending(self):
        """Answer every queued request, oldest first."""
        while self.queue and not self.node.stop_requested:
            req = self.queue.popleft()
            start_utime = 0
            try:
                if not self.robots:
                    if req.robot != "":
                        raise RequestError(self.BAD_REQUEST, f"robot {req.robot!r}: this planner serves one arm "
                                                             "(started without --robots): leave robot empty")
                    result = self.planner.answer(req, self.current_obstacles())
                else:
                    start_utime = self.node.clock.utime() + int(round(self.start_lead_s * 1e6))
                    static, moving = self.arm_context(req, start_utime)
                    result = self.planner.answer(req, self.current_obstacles(req.robot) + static, moving)
                    result.trajectory.utime = start_utime if result.trajectory.num_knots else 0
            except RequestError as error:
                result = self._error(req, error.status, error.message)
            except Exception as error:      # a bug must not stop the service: answer, log, go on
                log.exception("request %d: the planner failed", req.seq)
                result = self._error(req, self.INFEASIBLE, f"planner failed: {type(error).__name__}: {error}")
            if self.robots and result.trajectory.num_knots:
                traj = result.trajectory
                self.plans[req.robot] = (start_utime, np.array(traj.time_from_start, dtype=float),
                                         np.array(traj.positions, dtype=float), self.node.clock.epoch)
            self._publish(result)

    def _publish(self, result):
        result.utime = self.node.clock.utime()
        result.seq = self.result_seq
        self.result_seq += 1
        self.answered += 1
        self.node.publish(RESULT_CHANNEL, result)
        log.info("request %d%s: status %d, %d knots, %.1f ms%s", result.request_seq,
                 f" ({result.robot})" if result.robot else "", result.status,
                 result.trajectory.num_knots, result.planning_time * 1e3,
                 f": {result.message}" if result.message else "")

    def run(self, duration_s=None):
        """Serve until a stop (SIGINT/SIGTERM) or `duration_s` seconds of node clock."""
        started = self.node.clock.now()
        while not self.node.stop_requested:
            if duration_s is not None and self.node.clock.now() - started >= duration_s:
                break
            self.node.spin_once(0.05)
            self.serve_pending()


def robot_names(text):
    """--robots: comma-separated arm names ("left,right"), each a valid name, none twice."""
    from workcell.channels import prefix_of

    names = [n.strip() for n in text.split(",") if n.strip()]
    for name in names:
        try:
            prefix_of(name)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None
    if len(names) < 2 or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"expected two or more different arm names, like left,right; got {text!r}")
    return names


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m workcell.planning.node",
        description="The planner process: answers PLAN_REQUEST on PLAN_RESULT with a CFS-planned, temporally "
                    "optimised, collision-checked joint trajectory against the latest OBSTACLES (docs/planning.md).")
    add_node_arguments(parser, default_name="planner")
    parser.add_argument("--defaults", type=Path, default=DEFAULTS_FILE, metavar="SCENARIO",
                        help="scenario file whose weights, limits, solver settings, d_min and steps per segment are "
                             "the defaults of every request (default: the shipped fig7_8.yaml)")
    parser.add_argument("--max-obstacle-age", type=positive_number, default=1.0, metavar="S",
                        help="refuse to plan against an obstacle list received longer ago than S s (default 1)")
    parser.add_argument("--allow-no-obstacles", action="store_true",
                        help="plan against the table alone while nothing has been heard on OBSTACLES")
    parser.add_argument("--no-table", action="store_true", help="leave out the table top (the plane z = 0)")
    parser.add_argument("--resolution", type=positive_number, default=None, metavar="M",
                        help="dense collision check: largest robot motion between samples (default 0.005 m)")
    parser.add_argument("--duration", type=positive_number, default=None, metavar="S",
                        help="stop after S s of node clock (default: run until SIGINT/SIGTERM)")
    cell = parser.add_argument_group("a cell of several arms")
    cell.add_argument("--robots", type=robot_names, default=(), metavar="NAMES",
                      help="serve these arms (comma-separated, e.g. left,right): a request names its arm and is "
                           "planned against the others' latest trajectories or positions (<PREFIX>CONTROLLER_STATUS) "
                           "with the bases from FRAMES")
    cell.add_argument("--max-status-age", type=positive_number, default=1.0, metavar="S",
                      help="an arm's status older than S s is no position to plan against (default 1)")
    cell.add_argument("--max-frames-age", type=positive_number, default=3.0, metavar="S",
                      help="refuse to plan against a FRAMES list received longer ago than S s (default 3)")
    cell.add_argument("--start-lead", type=positive_number, default=0.5, metavar="S",
                      help="a trajectory starts S s after its request is taken up (its utime; default 0.5)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    robot = built_robot("the planner")
    if robot is None:
        return 2
    from workcell.planning.check import DEFAULT_RESOLUTION_M
    from workcell.planning.problem import ScenarioError, load_scenario
    try:
        defaults = PlannerDefaults.from_scenario(load_scenario(args.defaults, robot))
    except ScenarioError as error:
        print(f"error: --defaults: {error}", file=sys.stderr)
        return 2
    try:
        node = Node(args.name, args.lcm_url)
    except NodeError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    with node:
        planner = MotionPlanner(robot, defaults, args.resolution or DEFAULT_RESOLUTION_M)
        server = PlannerNode(node, planner, not args.no_table, args.max_obstacle_age, args.allow_no_obstacles,
                             args.robots, args.max_status_age, args.max_frames_age, args.start_lead)
        arms = f", arms {', '.join(args.robots)}" if args.robots else ""
        print(f"planner: listening on {REQUEST_CHANNEL} and {OBSTACLES_CHANNEL}, answering on {RESULT_CHANNEL} "
              f"(defaults from {args.defaults.name}{arms}, pid {os.getpid()})", flush=True)
        server.run(args.duration)
        print(f"planner: answered {server.answered} requests", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
