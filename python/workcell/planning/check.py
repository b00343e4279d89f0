"""Independent collision check of a planned path against the exact geometry.

The planner only sees its knots and linearised distances; this check samples the joint-space
straight lines between the knots densely and evaluates the exact signed distances of the robot's
capsules to the obstacles (the core's `robot.distances`) at every sample. Its sampling density is
its own: between two samples no point of the robot moves more than `resolution_m`, bounded by the
lever arms of the joints (`lever_arms`), so the true minimum along the path is at least the
sampled minimum minus resolution_m / 2 (distance is 1-Lipschitz in the robot's displacement).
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
    capsules beyond it, whatever the configuration: the chain of link-origin distances (fixed in a
    serial chain) plus the capsule's farthest end and radius."""
    model = robot.model
    origins = [T[:3, 3] for T in robot.link_poses(np.zeros(model.dof))]  # origin of link i, i = 0..dof
    links = [float(np.linalg.norm(origins[i + 1] - origins[i])) for i in range(model.dof)]
    arms = np.zeros(model.dof)
    for j in range(1, model.dof + 1):          # joint j moves link j and everything after it
        for capsule in model.capsules:
            if capsule.link < j:
                continue
            chain = sum(links[j:capsule.link])
            extent = max(np.linalg.norm(capsule.a), np.linalg.norm(capsule.b)) + capsule.radius
            arms[j - 1] = max(arms[j - 1], chain + extent)
    return arms


def check_path(robot, obstacles, knots, limits=None, resolution_m=DEFAULT_RESOLUTION_M):
    """Check the piecewise-linear joint path through `knots` ((K+1) x dof) against `obstacles`
    (NamedObstacle, their ignore_capsules respected); `limits` (Limits) adds the joint limits."""
    knots = np.asarray(knots, dtype=float)
    pairs = PairSet(robot, obstacles)
    arms = lever_arms(robot)
    within = True
    if limits is not None:
        within = bool(np.all(knots >= limits.lower - 1e-9) and np.all(knots <= limits.upper + 1e-9))
    if not len(pairs):
        return CheckResult(math.inf, math.inf, True, within, 0, 0, "", resolution_m)
    best, best_step, best_pair, samples = math.inf, 0, 0, 0
    for k in range(len(knots) - 1):
        a, b = knots[k], knots[k + 1]
        sweep = float(arms @ np.abs(b - a))      # bound on any point's travel over this step
        count = max(1, math.ceil(sweep / resolution_m))
        # Samples at s = 0 .. 1 (the end knot is the next step's start; the last step includes it),
        # all of one step in one core call.
        last = count + 1 if k == len(knots) - 2 else count
        D = pairs.distances_many(a + np.outer(np.arange(last) / count, b - a))
        samples += last
        i, j = np.unravel_index(int(np.argmin(D)), D.shape)
        if D[i, j] < best:
            best, best_step, best_pair = float(D[i, j]), k, int(j)
    name = f"{pairs.capsule_name(best_pair)}/{pairs.obstacle_name(best_pair)}"
    certified = best - resolution_m / 2
    return CheckResult(best, certified, certified > 0, within, samples, best_step, name, resolution_m)
