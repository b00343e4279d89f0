"""Two arms sharing a workspace (workcell.planning.moving, workcell.planning.dual): the other arm's
capsules over time against a brute-force evaluation of the geometry, the time-aware constraint
and between-knot rows of the trajectory problem, and a crossing where the second arm planned
without the first would collide while the coupled plan keeps d_min on a 1 ms check."""
import math

import numpy as np
import pytest

from workcell import _core
from workcell.planning import dual
from workcell.planning.cfs import CfsTrajectoryPlanner
from workcell.planning.check import DEFAULT_RESOLUTION_M, check_path
from workcell.planning.moving import MovingArm, capsule_poses, standing_obstacles
from workcell.planning.node import table_obstacle
from workcell.planning.problem import PairSet, TrajectoryProblem, load_scenario
from pathlib import Path

import workcell

SCENARIO = Path(workcell.__file__).resolve().parent / "planning" / "scenarios" / "fig7_8.yaml"
OTHER_BASE = dual.relative_pose(dual.LEFT_BASE, dual.RIGHT_BASE)    # right's base in left's: (0, -0.9, 0)


@pytest.fixture(scope="module")
def scenario(robot):
    return load_scenario(SCENARIO, robot)


# ---- a brute-force reference: capsules from link poses, distances from points on the segments ----

def capsule_ends(robot, base, q):
    """(capsules, 2, 3) end points and radii of the robot at q with its base at `base`, by the
    link poses and the model's capsule definitions (no core distance code)."""
    poses = robot.link_poses(q)
    ends, radii = [], []
    for c in robot.model.capsules:
        T = base @ poses[c.link]
        ends.append([T[:3, :3] @ c.a + T[:3, 3], T[:3, :3] @ c.b + T[:3, 3]])
        radii.append(c.radius)
    return np.array(ends), np.array(radii)


def brute_distance(p0, p1, q0, q1, r1, r2, n=400):
    """Segment-segment distance less the radii, by n points on each segment (error < length / n)."""
    s = np.linspace(0, 1, n)[:, None]
    a, b = p0 + s * (p1 - p0), q0 + s * (q1 - q0)
    return float(np.sqrt(np.min(np.sum((a[:, None] - b[None]) ** 2, axis=2)))) - r1 - r2


def brute_pairs(robot, q, other_q):
    mine, r_mine = capsule_ends(robot, np.eye(4), q)
    theirs, r_theirs = capsule_ends(robot, OTHER_BASE, other_q)
    return np.array([brute_distance(*mine[c], *theirs[j], r_mine[c], r_theirs[j])
                     for c in range(len(mine)) for j in range(len(theirs))])


def reaching_arm(robot, rng, knots=5):
    """The right arm reaching towards the left one's side over 2 s, at random knot times."""
    times = np.sort(rng.uniform(0.0, 2.0, knots))
    times[0], times[-1] = 0.0, 2.0
    q = np.zeros((knots, 6))
    q[:, 0] = np.linspace(-0.2, 1.0, knots) + rng.normal(0, 0.05, knots)
    q[:, 1] = rng.uniform(0.0, 0.6, knots)
    q[:, 2] = rng.uniform(-0.3, 0.2, knots)
    q[:, 4] = -1.57 + rng.uniform(-0.3, 0.3, knots)
    return MovingArm(robot, OTHER_BASE, times, q, "right")


def test_capsule_poses_put_the_segment_on_z():
    rng = np.random.default_rng(3)
    p, q = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    q[0] = p[0] + [1e-3, 0, 0]                 # along x: the other helper axis
    q[1] = p[1]                                # a sphere
    T, half = capsule_poses(p, q)
    for i in range(50):
        R = T[i, :3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(T[i, :3, 3] - half[i] * R[:, 2], p[i], atol=1e-12)
        np.testing.assert_allclose(T[i, :3, 3] + half[i] * R[:, 2], q[i], atol=1e-12)


def test_a_moving_arm_is_linear_between_knots_and_held_outside(robot):
    arm = MovingArm(robot, OTHER_BASE, [1.0, 2.0, 4.0], [np.zeros(6), np.full(6, 0.2), np.full(6, -0.2)])
    np.testing.assert_allclose(arm.configurations([0.0, 1.0, 1.5, 3.0, 9.0]),
                               [np.zeros(6), np.zeros(6), np.full(6, 0.1), np.zeros(6), np.full(6, -0.2)])
    # The speed bound: the fastest piece overlapping the interval, nothing where it is held.
    arms = robot.lever_arms()
    assert arm.speed_bound(np.array([0.0]), np.array([0.9]))[0] == 0.0
    assert arm.speed_bound(np.array([1.5]), np.array([1.6]))[0] == pytest.approx(0.2 * arms.sum())
    assert arm.speed_bound(np.array([1.5]), np.array([3.0]))[0] == pytest.approx(0.2 * arms.sum())
    assert arm.speed_bound(np.array([2.5]), np.array([3.0]))[0] == pytest.approx(0.2 * arms.sum())
    for bad in ([[0.0, 0.0], np.zeros((2, 6))], [[0.0, 1.0], np.zeros((2, 5))], [[0.0, math.nan], np.zeros((2, 6))]):
        with pytest.raises(ValueError):
            MovingArm(robot, OTHER_BASE, *bad)


def test_moving_capsule_distances_match_a_brute_force_evaluation(robot):
    rng = np.random.default_rng(11)
    arm = reaching_arm(robot, rng)
    pairs = PairSet(robot, (table_obstacle(),), (arm,))
    assert len(pairs) == pairs.num_static + 36
    Q = np.column_stack([rng.uniform(-1.2, 0.2, 12), rng.uniform(0, 0.6, 12), rng.uniform(-0.3, 0.2, 12),
                         np.zeros(12), rng.uniform(-1.9, -1.2, 12), np.zeros(12)])
    times = rng.uniform(-0.5, 2.5, 12)            # before the start and after the end too (held)
    D, G = pairs.gradients_many(Q, times)
    np.testing.assert_allclose(pairs.distances_many(Q, times), D)
    for i in range(len(Q)):
        reference = brute_pairs(robot, Q[i], arm.configurations([times[i]])[0])
        np.testing.assert_allclose(D[i, pairs.num_static:], reference, atol=2e-3)
        # The static pair is the core's as without moving arms.
        np.testing.assert_allclose(D[i, :pairs.num_static], PairSet(robot, (table_obstacle(),)).distances(Q[i]))
    # The gradient is wrt the planned arm's q only (the other arm's motion is given): finite differences.
    i, h = 3, 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        fd = (pairs.distances_many(Q[i:i + 1] + dq, times[i:i + 1]) - pairs.distances_many(Q[i:i + 1] - dq, times[i:i + 1]))[0] / (2 * h)
        np.testing.assert_allclose(G[i, :, j], fd, atol=1e-5)
    with pytest.raises(ValueError, match="time"):
        pairs.distances_many(Q)


def test_moving_step_minima_bracket_the_true_minimum(robot):
    """On each step the sampled minimum is a distance the path attains (>= the true minimum) and
    the true minimum is at least it less resolution / 2, the true one here by 200 samples per step."""
    rng = np.random.default_rng(5)
    arm = reaching_arm(robot, rng)
    pairs = PairSet(robot, (), (arm,))
    knots = np.column_stack([np.linspace(0.4, -1.0, 9), np.linspace(0.1, 0.5, 9), np.full(9, -0.1), np.zeros(9),
                             np.full(9, -1.5), np.zeros(9)])
    times = np.linspace(0.0, 2.0, 9)
    resolution = 0.01
    D, S, G = pairs.step_minima(knots, resolution, times=times)
    assert D.shape == (8, 36) and np.all((S >= 0) & (S <= 1))
    for k in range(8):
        s = np.linspace(0, 1, 201)
        Q = (1 - s)[:, None] * knots[k] + s[:, None] * knots[k + 1]
        fine = pairs.distances_many(Q, times[k] + s * (times[k + 1] - times[k])).min(axis=0)
        assert np.all(D[k] >= fine - 1e-9 - resolution / 2)
        assert np.all(fine >= D[k] - resolution / 2 - 1e-9)
        # D is attained at its s, and G is the gradient there (distances_at: the same point).
        d_at, g_at = pairs.distances_at(knots, np.full(36, k), S[k], np.arange(36), times)
        np.testing.assert_allclose(d_at, D[k], atol=1e-12)
        np.testing.assert_allclose(g_at, G[k], atol=1e-12)
    # `above` leaves out far (step, pair)s with a lower bound above it and keeps the rest exact.
    Da, Sa, _ = pairs.step_minima(knots, resolution, above=0.3, times=times)
    kept = Sa >= 0
    np.testing.assert_allclose(Da[kept], D[kept])
    assert np.all(Da[~kept] > 0.3) and np.all(D[~kept] >= Da[~kept] - 1e-12)
    # A mask leaves steps out.
    Dm, Sm, _ = pairs.step_minima(knots, resolution, steps=np.arange(8) % 2 == 0, times=times)
    assert np.all(np.isinf(Dm[1::2])) and np.all(Sm[1::2] == -1)
    np.testing.assert_allclose(Dm[::2], D[::2])


def test_the_problem_meets_the_other_arm_at_each_knots_time(robot, scenario):
    rng = np.random.default_rng(2)
    arm = reaching_arm(robot, rng)
    start, goal = np.array([0.3, 0.2, -0.1, 0, -1.5, 0]), np.array([-0.9, 0.4, -0.1, 0, -1.5, 0])
    problem = TrajectoryProblem(robot, start, goal, 10, 0.2, (table_obstacle(),), scenario.weights, scenario.limits,
                                0.03, moving=(arm,), start_time=0.3)
    np.testing.assert_allclose(problem.knot_times, 0.3 + 0.2 * np.arange(11))
    z = problem.initial_guess()
    D = problem.distances(z)
    for t in range(problem.num_knots):
        q = problem.knots(z)[t + 1]
        still = standing_obstacles(robot, OTHER_BASE, arm.configurations([problem.knot_times[t + 1]])[0], "right")
        np.testing.assert_allclose(D[t, problem.pairs.num_static:], PairSet(robot, still).distances(q), atol=1e-12)
    # with_reference keeps the moving arm and the clock.
    again = problem.with_reference(problem.reference)
    np.testing.assert_allclose(again.distances(z), D)


@pytest.fixture(scope="module")
def crossing(robot, scenario):
    left, right = dual.crossing_tasks(robot, 2)
    table = (table_obstacle(),)
    left = dual.ArmTask(left.name, left.base_pose, left.start, left.goal, table)
    right = dual.ArmTask(right.name, right.base_pose, right.start, right.goal, table)
    plan = dual.plan_pair(robot, left, right, 19, scenario.dt, scenario.d_min, scenario.weights, scenario.limits,
                          scenario.settings, temporal=False)
    return left, right, plan


def test_the_second_arm_planned_without_the_first_would_collide(robot, scenario, crossing):
    left, right, plan = crossing
    # The right arm planned alone (its table only), on the coupled plan's horizon and clock.
    steps = len(plan.second.times) - 1
    alone = CfsTrajectoryPlanner(scenario.settings).solve(
        TrajectoryProblem(robot, right.start, right.goal, steps, scenario.dt, right.obstacles, scenario.weights,
                          scenario.limits, scenario.d_min))
    assert alone.converged
    meeting = dual.arm_clearance(robot, left, plan.first.times, plan.first.knots, right, plan.second.times,
                                 alone.knots)
    assert meeting.min_distance_m < 0, meeting        # contact


def test_the_coupled_plan_keeps_d_min_everywhere(robot, scenario, crossing):
    left, right, plan = crossing
    d_min = scenario.d_min
    assert plan.converged and plan.collision_free, plan.messages
    # The dense arm-arm check at 1 ms over the whole motion (both arms, held at their ends).
    assert plan.clearance.step_s <= 1e-3 + 1e-12
    assert plan.clearance.min_distance_m >= d_min - 1e-3, plan.clearance
    # It is the 1 ms minimum: recomputed here on its own grid.
    t = np.arange(0.0, max(plan.first.times[-1], plan.second.times[-1]) + 1e-9, 1e-3)
    a = MovingArm(robot, np.eye(4), plan.first.times, plan.first.knots)
    b = MovingArm(robot, OTHER_BASE, plan.second.times, plan.second.knots)
    D = PairSet(robot, (), (b,)).distances_many(a.configurations(t), t)
    assert D.min() == pytest.approx(plan.clearance.min_distance_m, abs=1e-4)
    assert D.min() >= d_min - 1e-3
    # The second arm's horizon covers the first arm's motion; both reach their goals.
    assert plan.second.times[-1] >= plan.first.times[-1] - 1e-9
    np.testing.assert_allclose(plan.first.knots[-1], left.goal, atol=1e-9)
    np.testing.assert_allclose(plan.second.knots[-1], right.goal, atol=1e-9)
    # The first arm keeps d_min to the second standing at its start for its whole motion.
    still = standing_obstacles(robot, OTHER_BASE, right.start, "right")
    assert check_path(robot, still, plan.first.knots, resolution_m=DEFAULT_RESOLUTION_M).min_distance_m >= d_min - 1e-3


def test_cfs_against_a_moving_arm_keeps_d_min_between_the_knots(robot, scenario, crossing):
    """The second arm's CFS problem alone: its result passes the timed dense check, and without the
    between-knot rows the knots alone need not (the knots-only problem is planned too)."""
    left, right, plan = crossing
    mover = MovingArm(robot, dual.relative_pose(right.base_pose, left.base_pose), plan.first.times,
                      plan.first.knots, "left")
    steps = len(plan.second.times) - 1
    problem = TrajectoryProblem(robot, right.start, right.goal, steps, scenario.dt, right.obstacles, scenario.weights,
                                scenario.limits, scenario.d_min, moving=(mover,))
    result = CfsTrajectoryPlanner(scenario.settings).solve(problem)
    assert result.converged, result.message
    check = check_path(robot, right.obstacles, result.knots, scenario.limits, DEFAULT_RESOLUTION_M, (mover,),
                       problem.knot_times)
    assert check.min_distance_m >= scenario.d_min - scenario.settings.violation_tolerance
    assert np.min(problem.distances(result.knots[1:-1].ravel())) >= scenario.d_min - 1e-3


def test_plan_pair_refuses_ends_that_meet(robot, scenario, crossing):
    left, right, _ = crossing
    # The right arm's goal: its TCP where the left arm's goal puts the left TCP.
    reach = robot.ik_nearest(_tcp_at(robot, dual.RIGHT_BASE, dual.LEFT_BASE, left.goal), right.start)
    assert reach is not None
    with pytest.raises(dual.PairError, match="goals"):
        dual.plan_pair(robot, left, dual.ArmTask("right", right.base_pose, right.start, reach), 19, scenario.dt,
                       scenario.d_min, scenario.weights, scenario.limits, scenario.settings)
    # The right arm starting where the left one is to end: the first arm could not reach its goal.
    with pytest.raises(dual.PairError, match="left's goal against right's start.*right:"):
        dual.plan_pair(robot, left, dual.ArmTask("right", right.base_pose, reach, right.goal), 19, scenario.dt,
                       scenario.d_min, scenario.weights, scenario.limits, scenario.settings)


def _tcp_at(robot, base_self, base_other, q_other):
    """The other arm's TCP pose at q_other, in this arm's base frame."""
    return dual.relative_pose(base_self, base_other) @ robot.frame_pose(q_other)


def test_a_retimed_first_arm_is_what_the_second_plans_against(robot, scenario, crossing):
    """With the temporal layer on the first arm (its obstacles are static), the second arm plans
    against the retimed trajectory and covers it; the pair keeps d_min on the 1 ms grid."""
    left, right, _ = crossing
    plan = dual.plan_pair(robot, left, right, 19, scenario.dt, scenario.d_min, scenario.weights, scenario.limits,
                          scenario.settings, temporal=True)
    assert plan.first.plan.timed is not None and np.ptp(np.diff(plan.first.times)) > 1e-6
    np.testing.assert_allclose(plan.first.times, plan.first.plan.timed.times)
    assert plan.second.plan.timed is None
    assert plan.converged and plan.collision_free, plan.messages
    assert plan.clearance.min_distance_m >= scenario.d_min - 1e-3
