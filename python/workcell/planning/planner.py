"""workcell.planning.planner: one place that plans a scenario's segments with a chosen solver and
checks each result (the offline command `tools/workcell plan`, the planner process and the
benchmark all plan through it). docs/planning.md describes the solvers.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import sqp
from .check import DEFAULT_RESOLUTION_M, check_path
from .ompl_baseline import CfsWithFallback, ompl_trajectory
from .temporal import CfsTemporalOptimizer, TemporalProblem

SOLVERS = ("cfs", "sqp", "sqp-nlopt", "ompl")


@dataclass
class SegmentPlan:
    """One planned segment: the trajectory layer's result, the check, the timed trajectory."""
    segment: int                  # 1-based, as the thesis numbers its paths
    solver: str
    trajectory: object            # cfs.TrajectoryResult
    check: object                 # check.CheckResult
    timed: object                 # temporal.TimedTrajectory, or None without temporal optimisation
    computation_s: float          # trajectory layer, problem set-up included
    fixed_step_time_s: float      # N * dt

    @property
    def temporal_computation_s(self):
        return self.timed.computation_s if self.timed else 0.0

    @property
    def operational_time_s(self):
        return self.timed.operational_time_s if self.timed else self.fixed_step_time_s

    @property
    def converged(self):
        return self.trajectory.converged and (self.timed is None or self.timed.converged)

    @property
    def status(self):
        """success, in_collision or not_converged (the plan_result_t statuses)."""
        if not (self.check.collision_free and self.check.within_limits):
            return "in_collision"
        return "success" if self.converged else "not_converged"


class Planner:
    """One solver's two layers, kept between segments (CFS reuses its QP set-up). The OMPL
    baseline's path is timed by the CFS temporal layer; both CFS layers use the settings' QP
    solver (qp_solver: "banded", or "osqp" the reference)."""

    def __init__(self, solver, settings, resolution_m=DEFAULT_RESOLUTION_M):
        if solver not in SOLVERS:
            raise ValueError(f"solver {solver!r}: unknown (known: {', '.join(SOLVERS)})")
        self.solver, self.settings = solver, settings
        self._cfs = CfsWithFallback(settings, resolution_m)
        self._temporal = CfsTemporalOptimizer(settings, qp_solver=settings.qp_solver)
        self.resolution_m = resolution_m

    def trajectory(self, problem):
        if self.solver == "cfs":
            return self._cfs.solve(problem)
        if self.solver == "ompl":
            return ompl_trajectory(problem, self.settings, self.resolution_m)
        if self.solver == "sqp":
            return sqp.scipy_trajectory(problem, self.settings)
        return sqp.nlopt_trajectory(problem, self.settings)

    def fallback(self, problem, result, why):
        """CFS only: plan again with OMPL's path as the reference (ompl_baseline.CfsWithFallback)."""
        return self._cfs.fallback(problem, result, why)

    def temporal(self, problem, tau0):
        if self.solver in ("cfs", "ompl"):
            return self._temporal.solve(problem, tau0)
        if self.solver == "sqp":
            return sqp.scipy_temporal(problem, tau0, self.settings)
        return sqp.nlopt_temporal(problem, tau0, self.settings)


def plan_segment(planner, scenario, robot, index, temporal=True, resolution_m=DEFAULT_RESOLUTION_M):
    """Plan segment `index` (0-based) of the scenario and check it. Against moving arms
    (scenario.moving) the segment keeps its fixed step: retiming it (the temporal layer) would
    move its knots in time against the other arm's, so `temporal` must be False then; the check
    is timed, and the last segment's hold at the goal is checked while an arm still moves."""
    if temporal and scenario.moving:
        raise ValueError("plan_segment: a segment planned against moving arms keeps its fixed step (temporal=False)")
    started = time.perf_counter()
    problem = scenario.segment(robot, index)
    result = planner.trajectory(problem)
    computation = time.perf_counter() - started

    def check_of(knots):
        if not scenario.moving:
            return check_path(robot, scenario.obstacles, knots, scenario.limits, resolution_m)
        # Only the last segment holds its goal for good; an earlier one's end is the next one's start.
        last = index == scenario.num_segments - 1
        arms = scenario.moving if last else tuple(_until(arm, problem.knot_times[-1]) for arm in scenario.moving)
        return check_path(robot, scenario.obstacles, knots, scenario.limits, resolution_m, arms, problem.knot_times)

    check = check_of(result.knots)
    if planner.solver == "cfs" and result.converged and not check.collision_free:
        # CFS keeps d_min on the dense check's samples (between_knots), so this is rare: with
        # between_knots off (the thesis's knots-only problem), or a check finer than CFS's.
        why = (f"the dense check finds contact between knots ({check.worst_pair}, "
               f"{check.min_distance_m * 1e3:.1f} mm at step {check.worst_step + 1})")
        fallback_started = time.perf_counter()
        result = planner.fallback(problem, result, why)
        computation += time.perf_counter() - fallback_started
        check = check_of(result.knots)
    timed = None
    if temporal:
        temporal_problem = TemporalProblem(result.knots, scenario.limits, scenario.weights, scenario.settings.min_step_s)
        timed = planner.temporal(temporal_problem, np.full(problem.steps, scenario.dt))
    return SegmentPlan(index + 1, planner.solver, result, check, timed, computation, problem.steps * scenario.dt)


def _until(arm, end):
    """The moving arm `arm` cut at time `end` (its knots after it dropped, its position at `end`
    the last): the check of a segment that is not the last one does not hold its end knot."""
    from .moving import MovingArm

    if arm.end_time <= end:
        return arm
    keep = arm.times < end
    times = np.r_[arm.times[keep], end]
    knots = np.vstack([arm.knots[keep], arm.configurations([end])])
    return MovingArm(arm.robot, arm.base, times, knots, arm.name)


def iter_plans(scenario, robot, solver="cfs", temporal=True, segments=None, resolution_m=DEFAULT_RESOLUTION_M):
    """Plan the scenario's segments (all, or the 0-based `segments`) one after another, yielding
    each SegmentPlan as it is done."""
    planner = Planner(solver, scenario.settings, resolution_m)
    for index in range(scenario.num_segments) if segments is None else segments:
        yield plan_segment(planner, scenario, robot, index, temporal, resolution_m)


def plan_scenario(scenario, robot, solver="cfs", temporal=True, segments=None, resolution_m=DEFAULT_RESOLUTION_M):
    """Every SegmentPlan of the scenario, as a list."""
    return list(iter_plans(scenario, robot, solver, temporal, segments, resolution_m))
