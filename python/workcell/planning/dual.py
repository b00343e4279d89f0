"""Two arms sharing a workspace: a coupled plan by priorities (docs/planning.md, "Two arms").

Each arm is the same robot model on its own base (`ArmTask.base_pose`, world <- base_link), with
its start, goal and static obstacles in its own base_link. `plan_pair` plans them one after the
other (prioritised planning):

1. the first arm against its obstacles and the second arm standing at its start: the second arm
   stays there until it moves, and the first arm's plan must not count on it moving away. Its
   obstacles are static, so it is planned and timed as any segment (CFS, the OMPL fallback, the
   dense check, temporal optimisation (7.7)-(7.9));
2. the second arm against its obstacles and the first arm's timed trajectory, a moving obstacle
   (moving.MovingArm): (7.1d) at knot k meets the first arm's capsules at knot k's time, and CFS
   keeps d_min between the knots at the samples' times. This arm keeps its fixed step (retiming
   it would move its knots against the first arm's), and its horizon covers the first arm's
   motion, so that it never stands at its goal while the first arm still moves unchecked.

The arm-arm distance of the whole motion is then measured on a dense time grid (`arm_clearance`,
1 ms by default), independently of both plans' knots and samples.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .check import DEFAULT_RESOLUTION_M
from .moving import MovingArm, standing_obstacles
from .planner import Planner, plan_segment
from .problem import PairSet, Scenario, SolverSettings

LEFT_BASE = np.array([[1.0, 0, 0, 0.0], [0, 1.0, 0, 0.45], [0, 0, 1.0, 0.0], [0, 0, 0, 1.0]])
RIGHT_BASE = np.array([[1.0, 0, 0, 0.0], [0, 1.0, 0, -0.45], [0, 0, 1.0, 0.0], [0, 0, 0, 1.0]])
CHECK_STEP_S = 1e-3


class PairError(ValueError):
    """The two arms' tasks cannot be planned together (the text says which configurations meet)."""


@dataclass(frozen=True)
class ArmTask:
    """One arm's part of a coupled plan: joint start and goal, static obstacles in its base_link."""
    name: str
    base_pose: np.ndarray          # 4x4, world <- this arm's base_link
    start: np.ndarray
    goal: np.ndarray
    obstacles: tuple = ()          # NamedObstacle


@dataclass
class ArmPlan:
    """One arm's planned motion on the pair's clock: knots at times (s)."""
    task: ArmTask
    plan: object                   # planner.SegmentPlan (its check against what this arm was planned against)
    times: np.ndarray
    knots: np.ndarray
    computation_s: float


@dataclass
class ArmClearance:
    """The arm-arm distance of two timed motions on a dense time grid."""
    min_distance_m: float
    time_s: float                  # when it is smallest
    pair: str                      # "<arm>:<capsule>/<arm>:<capsule>"
    samples: int
    step_s: float
    certified_min_m: float         # a lower bound between the samples too (both arms' speed bounds)


@dataclass
class PairPlan:
    first: ArmPlan
    second: ArmPlan
    clearance: ArmClearance
    d_min: float
    computation_s: float           # both plans (the dense arm-arm check not counted)
    messages: list = field(default_factory=list)

    @property
    def converged(self):
        return self.first.plan.converged and self.second.plan.converged

    @property
    def collision_free(self):
        return all(p.plan.check.collision_free and p.plan.check.within_limits for p in (self.first, self.second)) \
            and self.clearance.certified_min_m > 0


def relative_pose(base_a, base_b):
    """Arm b's base_link in arm a's base_link, from both in the world."""
    return np.linalg.inv(np.asarray(base_a, dtype=float)) @ np.asarray(base_b, dtype=float)


def _require_clear(robot, mover, q, other, q_other, d_min, what):
    """PairError unless `mover` at q keeps d_min from `other` standing at q_other."""
    obstacles = standing_obstacles(robot, relative_pose(mover.base_pose, other.base_pose), q_other, other.name)
    pairs = PairSet(robot, obstacles)
    d = pairs.distances(q)
    k = int(np.argmin(d))
    if d[k] < d_min:
        raise PairError(f"{what}: {mover.name}'s capsule '{pairs.capsule_name(k)}' is {d[k]:.4f} m from "
                        f"'{pairs.obstacle_name(k)}' (d_min {d_min} m)")


def plan_pair(robot, first, second, steps, dt, d_min, weights, limits, settings=None, solver="cfs",
              temporal=True, resolution_m=DEFAULT_RESOLUTION_M, check_step_s=CHECK_STEP_S, planner=None):
    """The coupled plan of two ArmTasks (module docstring): `first` planned against the second
    standing at its start, then `second` against the first's trajectory. `steps` and `dt` are the
    first arm's horizon; the second's has at least as many steps of dt, more when the first arm's
    (timed) motion lasts longer. `solver` is any of planner.SOLVERS on both ("cfs", or "sqp" for
    scipy's SLSQP on the same coupled problem, the benchmark's reference); `temporal` times the
    first arm by the temporal layer. Raises PairError when the ends cannot be kept d_min apart:
    the first arm's start or goal against the second's start, or the two goals."""
    settings = settings or SolverSettings()
    planner = planner or Planner(solver, settings, resolution_m)
    _require_clear(robot, first, first.start, second, second.start, d_min, "the starts")
    _require_clear(robot, first, first.goal, second, second.start, d_min,
                   f"{first.name}'s goal against {second.name}'s start")
    _require_clear(robot, first, first.goal, second, second.goal, d_min, "the goals")
    started = time.perf_counter()
    standing = standing_obstacles(robot, relative_pose(first.base_pose, second.base_pose), second.start, second.name)
    one = Scenario(name=f"{first.name} (first)", source="plan_pair", waypoints=np.array([first.start, first.goal]),
                   segment_steps=(int(steps),), dt=float(dt), d_min=float(d_min),
                   obstacles=tuple(first.obstacles) + standing, weights=weights, limits=limits, settings=settings)
    plan1 = plan_segment(planner, one, robot, 0, temporal, resolution_m)
    if plan1.timed is not None:
        times1, knots1 = plan1.timed.times, plan1.timed.knots
    else:
        times1, knots1 = dt * np.arange(steps + 1), plan1.trajectory.knots
    first_done = time.perf_counter()
    moving = MovingArm(robot, relative_pose(second.base_pose, first.base_pose), times1, knots1, first.name)
    steps2 = max(int(steps), int(math.ceil(times1[-1] / dt - 1e-9)))
    two = Scenario(name=f"{second.name} (second)", source="plan_pair",
                   waypoints=np.array([second.start, second.goal]), segment_steps=(steps2,), dt=float(dt),
                   d_min=float(d_min), obstacles=tuple(second.obstacles), weights=weights, limits=limits,
                   settings=settings, moving=(moving,))
    plan2 = plan_segment(planner, two, robot, 0, False, resolution_m)
    done = time.perf_counter()
    times2 = dt * np.arange(steps2 + 1)
    arm1 = ArmPlan(first, plan1, times1, knots1, first_done - started)
    arm2 = ArmPlan(second, plan2, times2, plan2.trajectory.knots, done - first_done)
    clearance = arm_clearance(robot, first, times1, knots1, second, times2, arm2.knots, check_step_s)
    messages = [f"{a.task.name}: {a.plan.trajectory.message}" for a in (arm1, arm2) if a.plan.trajectory.message]
    return PairPlan(arm1, arm2, clearance, float(d_min), done - started, messages)


def arm_clearance(robot, a, times_a, knots_a, b, times_b, knots_b, step_s=CHECK_STEP_S):
    """The smallest distance between the capsules of arm a (ArmTask a, knots at times_a) and arm b
    over the whole motion, both held before their start and after their end, on a time grid of
    step_s (both ends included): the core's distances at every sample. The certified bound takes
    off (v_a + v_b) step_s / 2, v the arms' speed bounds (lever arms times joint speed)."""
    arm_a = MovingArm(robot, np.eye(4), times_a, knots_a, a.name)
    arm_b = MovingArm(robot, relative_pose(a.base_pose, b.base_pose), times_b, knots_b, b.name)
    t0, t1 = min(arm_a.start_time, arm_b.start_time), max(arm_a.end_time, arm_b.end_time)
    count = max(1, int(math.ceil((t1 - t0) / step_s - 1e-9)))
    grid = t0 + (t1 - t0) * np.arange(count + 1) / count
    pairs = PairSet(robot, (), (arm_b,))
    best, at, pair = math.inf, t0, 0
    for lo in range(0, len(grid), 500):           # chunks: the moving obstacles of 500 times per core call
        t = grid[lo:lo + 500]
        D = pairs.distances_many(arm_a.configurations(t), t)
        i, k = np.unravel_index(int(np.argmin(D)), D.shape)
        if D[i, k] < best:
            best, at, pair = float(D[i, k]), float(t[i]), int(k)
    arm_b._cache.clear()
    speed = arm_a.speed_bound(np.array([t0]), np.array([t1]))[0] + arm_b.speed_bound(np.array([t0]), np.array([t1]))[0]
    spacing = (t1 - t0) / count
    return ArmClearance(best, at, f"{a.name}:{pairs.capsule_name(pair)}/{pairs.obstacle_name(pair)}", count + 1,
                        spacing, best - speed * spacing / 2)


# ---------------------------------------------------------------------------------------------
# Crossing scenarios: seeded two-arm tasks whose independent plans collide
# ---------------------------------------------------------------------------------------------

def _tool_down(position):
    """A TCP pose with the tool pointing down and turned towards `position` (base frame)."""
    from workcell.geometry import rpy_matrix

    T = np.eye(4)
    T[:3, :3] = rpy_matrix(0.0, math.pi, math.atan2(position[1], position[0]))
    T[:3, 3] = position
    return T


HOME = np.array([0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0])
# World boxes (x, y, z ranges, m) of the crossing's TCPs: the left arm reaches low across the
# middle into the right half, the right arm high into the left half, so that their straight
# joint-space motions meet in the middle.
CROSSING_BOXES = {
    "left_start": ((0.35, 0.55), (0.25, 0.45), (0.12, 0.30)),
    "left_goal": ((0.35, 0.55), (-0.20, -0.02), (0.12, 0.30)),
    "right_start": ((0.35, 0.55), (-0.45, -0.25), (0.35, 0.50)),
    "right_goal": ((0.35, 0.55), (0.02, 0.20), (0.35, 0.50)),
}


def crossing_tasks(robot, seed, d_min=0.03, steps=19, dt=0.158, margin=0.03, depth=0.02, tries=1000):
    """(left, right) ArmTasks of crossing scenario `seed` (its own numpy Generator): TCP poses drawn
    from CROSSING_BOXES (tool down, IK nearest home), kept when the starts, the goals and the first
    arm's goal against the second's start are d_min + margin apart, and when the two straight
    joint-space motions over steps x dt, each planned as if the other arm were not there, bring
    the arms `depth` into each other (the coupled plan has something to do, also when the first
    arm's timing changes). RuntimeError after `tries` draws."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    times = dt * np.arange(steps + 1)
    s = np.linspace(0.0, 1.0, steps + 1)[:, None]
    for _ in range(tries):
        q = {}
        for key, box in CROSSING_BOXES.items():
            world = np.array([rng.uniform(*r) for r in box])
            base = LEFT_BASE if key.startswith("left") else RIGHT_BASE
            local = (np.linalg.inv(base) @ np.r_[world, 1.0])[:3]
            q[key] = robot.ik_nearest(_tool_down(local), HOME)
            if q[key] is None:
                break
        if any(v is None for v in q.values()):
            continue
        a = ArmTask("left", LEFT_BASE, np.asarray(q["left_start"]), np.asarray(q["left_goal"]))
        b = ArmTask("right", RIGHT_BASE, np.asarray(q["right_start"]), np.asarray(q["right_goal"]))
        try:
            _require_clear(robot, a, a.start, b, b.start, d_min + margin, "starts")
            _require_clear(robot, a, a.goal, b, b.start, d_min + margin, "goal/start")
            _require_clear(robot, a, a.goal, b, b.goal, d_min + margin, "goals")
            _require_clear(robot, a, a.start, b, b.goal, d_min + margin, "start/goal")
        except PairError:
            continue
        straight_a = (1 - s) * a.start + s * a.goal
        straight_b = (1 - s) * b.start + s * b.goal
        if arm_clearance(robot, a, times, straight_a, b, times, straight_b, 0.01).min_distance_m < -depth:
            return a, b
    raise RuntimeError(f"crossing_tasks: no crossing scenario in {tries} draws of seed {seed}")


__all__ = ["ArmTask", "ArmPlan", "ArmClearance", "PairPlan", "PairError", "plan_pair", "arm_clearance",
           "relative_pose", "crossing_tasks", "LEFT_BASE", "RIGHT_BASE"]
