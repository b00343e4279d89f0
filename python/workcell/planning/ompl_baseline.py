"""The OMPL baseline of the chapter-7 planner, and OMPL as the fallback reference of CFS.

`ompl_trajectory(problem)` plans a TrajectoryProblem's segment with RRTConnect in joint space
(`workcell._ompl`, the binding of the C++ library planning_ompl/) and turns the collision-free path
into the problem's N + 1 knots (`path_to_knots`: every vertex a knot, the steps shared by length).
`CfsWithFallback` is CFS from the straight reference first and, only when that fails, CFS again
with OMPL's path as the reference x^r of (7.1a); its cost is still J with the straight reference.
See docs/planning.md ("Baseline and fallback: OMPL").
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .cfs import CfsTrajectoryPlanner, TrajectoryResult
from .check import DEFAULT_RESOLUTION_M, lever_arms
from .problem import SolverSettings


class OmplError(RuntimeError):
    """OMPL cannot plan this query (the module is missing, or the path does not fit the horizon)."""


def ompl_module():
    try:
        from workcell import _ompl
    except ImportError as error:
        raise OmplError(f"the OMPL baseline needs workcell._ompl, which is not built ({error}); "
                        "build it with tools/workcell build (needs libompl-dev)") from None
    return _ompl


def invalid_state_error():
    """The exception class `workcell._ompl` raises for a start or goal in collision (a ValueError)."""
    return ompl_module().InvalidStateError


@dataclass
class OmplPath:
    """An RRTConnect query's answer: the (simplified) path's vertices and what it cost."""
    status: str                   # solved, timeout (no path within the time limit), failed
    vertices: np.ndarray          # k x dof (rad); empty unless solved
    planning_s: float             # RRTConnect
    simplify_s: float             # PathSimplifier
    tree_states: int
    validity_checks: int
    message: str = ""

    @property
    def solved(self):
        return self.status == "solved"


_ARMS = {}


def _lever_arms(robot):
    key = id(robot)
    if key not in _ARMS:
        _ARMS[key] = (robot, lever_arms(robot))
    return _ARMS[key][1]


def plan_path(problem, settings: SolverSettings | None = None, time_limit_s=None,
              resolution_m=DEFAULT_RESOLUTION_M, simplify=True) -> OmplPath:
    """RRTConnect from the problem's start to its goal over its obstacles and checked pairs, with
    the settings' seed, range and time limit (or `time_limit_s`). Raises
    workcell._ompl.InvalidStateError (a ValueError) when the start or the goal is outside the joint
    limits or closer than d_min to an obstacle."""
    ompl = ompl_module()
    settings = settings or SolverSettings()
    pairs, limits = problem.pairs, problem.limits
    result = ompl.plan(problem.robot.model, pairs.obstacles, [o.name for o in pairs.named], pairs.pairs,
                       problem.x_start, problem.x_goal, limits.lower, limits.upper, problem.d_min,
                       _lever_arms(problem.robot), resolution_m, time_limit_s or settings.ompl_time_limit_s,
                       settings.ompl_seed, simplify, settings.ompl_range_rad)
    return OmplPath(result.status, np.array(result.path), result.planning_s, result.simplify_s,
                    result.tree_states, result.validity_checks, result.message)


def path_to_knots(vertices, steps, arms):
    """(steps + 1) knots on the piecewise-linear path through `vertices`, every vertex a knot:
    each piece gets at least one step and the rest are shared by the piece's length in robot
    travel (sum_j arms_j |dq_j|, as the motion check measures it), largest remainder first."""
    vertices = np.asarray(vertices, dtype=float)
    lengths = np.abs(np.diff(vertices, axis=0)) @ np.asarray(arms)
    keep = np.r_[True, lengths > 1e-12]                  # drop repeated vertices
    vertices, lengths = vertices[keep], lengths[lengths > 1e-12]
    pieces = len(lengths)
    if pieces == 0:
        return np.repeat(vertices[:1], steps + 1, axis=0)
    if pieces > steps:
        raise OmplError(f"the OMPL path has {pieces} pieces, more than the {steps} steps of the horizon")
    ideal = steps * lengths / lengths.sum()
    counts = np.maximum(1, np.floor(ideal)).astype(int)
    while counts.sum() < steps:
        counts[int(np.argmax(ideal - counts))] += 1
    while counts.sum() > steps:
        surplus = np.where(counts > 1, counts - ideal, -math.inf)
        counts[int(np.argmax(surplus))] -= 1
    knots = [vertices[0]]
    for a, b, n in zip(vertices[:-1], vertices[1:], counts):
        knots.extend(a + (b - a) * (i / n) for i in range(1, n + 1))
    return np.array(knots)


def ompl_trajectory(problem, settings: SolverSettings | None = None,
                    resolution_m=DEFAULT_RESOLUTION_M) -> TrajectoryResult:
    """The OMPL baseline on a TrajectoryProblem, as a TrajectoryResult on the problem's knots.
    `iterations` holds RRTConnect's tree states (it has no iterations); `converged` means a path
    was found. Raises InvalidStateError for a start or goal in collision."""
    settings = settings or SolverSettings()
    started = time.perf_counter()
    path = plan_path(problem, settings, resolution_m=resolution_m)
    if not path.solved:
        knots = problem.reference
        message = f"OMPL: {path.message}"
        converged = False
    else:
        try:
            knots = path_to_knots(path.vertices, problem.steps, _lever_arms(problem.robot))
            converged, message = True, ""
        except OmplError as error:
            knots, converged, message = problem.reference, False, str(error)
    z = knots[1:-1].ravel()
    return TrajectoryResult(solver="ompl", knots=knots, converged=converged, iterations=path.tree_states,
                            cost=problem.cost(z), min_distance_m=problem.min_distance(z),
                            computation_s=time.perf_counter() - started, message=message,
                            evaluations=path.validity_checks, reference="ompl")


class CfsWithFallback:
    """CFS (Algorithm 2) from the straight reference; on failure, CFS again with an OMPL path as
    the reference (see the module docstring). Keeps its CFS planner between segments, as
    CfsTrajectoryPlanner does.

    `solve` falls back when CFS does not converge (or its QP is infeasible). Contact between the
    knots is for the caller's dense check to find (planner.plan_segment runs it on every result):
    it then calls `fallback` with the reason, so that no path is checked twice."""

    def __init__(self, settings: SolverSettings | None = None, resolution_m=DEFAULT_RESOLUTION_M):
        self.settings = settings or SolverSettings()
        self.resolution_m = resolution_m
        self.cfs = CfsTrajectoryPlanner(self.settings, resolution_m)

    def solve(self, problem) -> TrajectoryResult:
        started = time.perf_counter()
        first = self.cfs.solve(problem)
        if first.converged:
            return first
        return self.fallback(problem, first, first.message or "not converged", started)

    def fallback(self, problem, first, why, started=None) -> TrajectoryResult:
        """Plan `problem` again with an OMPL path as x^r after CFS's result `first` failed for the
        reason `why`; returns `first` (with the reason) when OMPL cannot help."""
        s = self.settings
        started = time.perf_counter() - first.computation_s if started is None else started
        remaining = s.time_limit_s - (time.perf_counter() - started) if s.time_limit_s else math.inf
        if remaining <= 0:
            return first
        try:
            path = plan_path(problem, s, min(s.ompl_time_limit_s, remaining), self.resolution_m)
            if not path.solved:
                raise OmplError(path.message)
            reference = path_to_knots(path.vertices, problem.steps, _lever_arms(problem.robot))
        except (OmplError, ValueError) as error:       # ValueError: the start or goal in collision
            first.message = f"{why}; OMPL fallback: {error}"
            first.computation_s = time.perf_counter() - started
            return first
        second = self.cfs.solve(problem.with_reference(reference))
        second.reference = "ompl"
        second.cost = problem.cost(second.knots[1:-1].ravel())      # J of (7.1a) with the straight x^r
        second.iterations += first.iterations
        second.computation_s = time.perf_counter() - started
        second.message = (f"CFS from the straight reference failed ({why}); planned again with an OMPL path "
                          f"({len(path.vertices)} vertices, {path.planning_s * 1e3:.1f} ms) as the reference"
                          + (f"; {second.message}" if second.message else ""))
        return second
