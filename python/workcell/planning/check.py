"""Independent collision check of a planned path against the exact geometry.

The planner only sees its knots and linearised distances; this check samples the joint-space
straight lines between the knots densely and evaluates the exact signed distances of the robot's
capsules to the obstacles at every sample. Its sampling density is its own: between two samples no
point of the robot moves more than `resolution_m`, bounded by the lever arms of the joints
(`robot.lever_arms()`), so the true minimum along the path is at least the sampled minimum minus
resolution_m / 2 (distance is 1-Lipschitz in the robot's displacement).

The sampling and the per-step minima are the core's `robot.step_minima` (the batch collision
kernel, core/include/workcell/core/batch_collision.hpp), the same samples and minima CFS's
between-knot rows use: one definition of "the path's sampled clearance" for both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .problem import PairSet

DEFAULT_RESOLUTION_M = 0.005


@dataclass
class CheckResult:
    min_distance_m: float        # smallest sampled distance (m)
    certified_min_m: float       # a lower bound of the true minimum along the whole path
    collision_free: bool         # certified_min_m > 0: no contact anywhere on the path
    within_limits: bool          # every knot within the joint limits (the lines between follow)
    samples: int
    worst_step: int              # step (0-based, knot k -> k+1) of the sampled minimum
    worst_pair: str              # "capsule/obstacle" of the sampled minimum
    resolution_m: float


def lever_arms(robot):
    """Per joint j, a bound on the distance from joint j's axis to any point of the robot's
    capsules beyond it, whatever the configuration (the core's `robot.lever_arms()`; kept here for
    the callers that import it from the check)."""
    return robot.lever_arms()


def check_path(robot, obstacles, knots, limits=None, resolution_m=DEFAULT_RESOLUTION_M, moving=(), times=None):
    """Check the piecewise-linear joint path through `knots` ((K+1) x dof) against `obstacles`
    (NamedObstacle, their ignore_capsules respected); `limits` (Limits) adds the joint limits.

    With `moving` (moving.MovingArm) the path is timed, knot k at times[k], and the other arms'
    capsules are checked at each sample's time, the samples spaced by both arms' travel
    (PairSet.step_minima); the robot then holds its last knot while any of them still moves, and
    that hold is checked as one more step (knots[-1] -> knots[-1] until the last arm's end)."""
    knots = np.ascontiguousarray(knots, dtype=float)
    pairs = PairSet(robot, obstacles, moving)
    within = True
    if limits is not None:
        within = bool(np.all(knots >= limits.lower - 1e-9) and np.all(knots <= limits.upper + 1e-9))
    if not len(pairs):
        return CheckResult(math.inf, math.inf, True, within, 0, 0, "", resolution_m)
    if moving:
        if times is None or len(times) != len(knots):
            raise ValueError("check_path: a path checked against moving arms needs one time per knot")
        times = np.asarray(times, dtype=float)
        end = max(arm.end_time for arm in moving)
        if len(knots) == 1 or end > times[-1]:          # the hold at the end, while an arm still moves
            knots = np.vstack([knots, knots[-1:]])
            times = np.r_[times, max(end, times[-1] + 1e-6)]
    if len(knots) < 2:
        name = f"{pairs.capsule_name(0)}/{pairs.obstacle_name(0)}"
        return CheckResult(math.inf, math.inf, True, within, 0, 0, name, resolution_m)
    # Per step and pair the smallest sampled distance and its s (samples s = i / c_k, both ends).
    # Against moving arms (sampled in Python-built batches, far more samples) a (step, pair) whose
    # lower bound exceeds the smallest knot distance cannot hold the minimum and is left out: the
    # minimum, its step and pair stay exactly those of the full scan.
    above = float(pairs.distances_many(knots, times).min()) if moving else None
    D, S, _ = pairs.step_minima(knots, resolution_m, above=above, times=times)
    K = len(D)
    counts = np.maximum(1, np.ceil(np.abs(np.diff(knots, axis=0)) @ robot.lever_arms() / resolution_m))
    if moving:
        from .moving import sample_counts
        own = np.abs(np.diff(knots, axis=0)) @ robot.lever_arms()
        counts = np.maximum(counts, sample_counts(own, pairs.moving_sweeps(knots, times).max(axis=1), resolution_m))
    samples = int(counts.sum()) + 1      # the steps share their end knots
    # A step's end knot is the next step's start: report a minimum there for the later step (its s = 0
    # sample is the knot itself), as a scan of the samples in path order finds it first there.
    D = np.where((S == 1.0) & (np.arange(K) < K - 1)[:, None], math.inf, D)
    row_min = D.min(axis=1)
    best_step = int(np.argmin(row_min))                  # the first step attaining the minimum
    best = float(row_min[best_step])
    tied = np.flatnonzero(D[best_step] == best)
    best_pair = int(tied[np.argmin(S[best_step, tied])])  # its earliest sample, then the first pair
    name = f"{pairs.capsule_name(best_pair)}/{pairs.obstacle_name(best_pair)}"
    certified = best - resolution_m / 2
    return CheckResult(best, certified, certified > 0, within, samples, best_step, name, resolution_m)
