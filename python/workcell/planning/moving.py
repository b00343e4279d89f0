"""Another arm as a moving obstacle: its collision capsules over time, in the planned arm's frame.

A two-arm cell plans one arm against the other one's trajectory (planning/dual.py). The other arm
is the same robot model standing at `base_pose` (its base_link in the planned arm's base_link) and
following a time-indexed joint trajectory: knots at `times`, the joint-space line between two knots
at constant speed (the planner's own model of a trajectory: the knots and the straight steps
between them, as the dense check samples them), held at its first knot before `times[0]` and at
its last after `times[-1]`. At a time t its capsules are obstacles of the core
(`_core.Obstacle.capsule`, the segment a-b of each capsule from forward kinematics, turned into the
planned arm's frame) and everything geometric (distances, gradients wrt the planned arm's q) is the
core's, as for a static obstacle: `PairSet` (problem.py) evaluates them through
`robot.pair_distances_at`.

Between two samples of a step the distance changes by at most the sum of how far the two arms
move (distance is 1-Lipschitz in each body's displacement): the planned arm's lever_arms . |dq|,
and the other arm's `speed_bound` times the duration. `sample_counts` spaces a step's samples by
that sum, which is how the moving pairs' step minima keep the dense check's certificate (the true
minimum at least the sampled one less resolution_m / 2).
"""
from __future__ import annotations

import numpy as np

from workcell import _core

CACHE_LIMIT = 20000      # cached sample times per arm (the knot times repeat on every iterate)


def _rigid(T, what):
    T = np.array(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{what}: expected a finite 4x4 pose")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ValueError(f"{what}: not a rigid transform")
    return T


def capsule_poses(p, q):
    """The core's capsule poses (segment along z, centred) and half lengths of the segments p-q
    (p, q: (..., 3) end points): (..., 4, 4) and (...). A zero-length segment (a sphere) keeps
    the identity rotation."""
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    axis = q - p
    length = np.linalg.norm(axis, axis=-1)
    z = np.where(length[..., None] > 1e-12, axis / np.maximum(length, 1e-300)[..., None], [0.0, 0.0, 1.0])
    # x: a unit vector normal to z (helper x = e_x, or e_y where z is near e_x), y = z cross x.
    near_x = np.abs(z[..., 0]) >= 0.9
    x = np.where(near_x[..., None], np.stack([z[..., 2], np.zeros_like(length), -z[..., 0]], axis=-1),
                 np.stack([np.zeros_like(length), -z[..., 2], z[..., 1]], axis=-1))
    x /= np.linalg.norm(x, axis=-1)[..., None]
    y = np.stack([z[..., 1] * x[..., 2] - z[..., 2] * x[..., 1], z[..., 2] * x[..., 0] - z[..., 0] * x[..., 2],
                  z[..., 0] * x[..., 1] - z[..., 1] * x[..., 0]], axis=-1)
    T = np.zeros(p.shape[:-1] + (4, 4))
    T[..., :3, 0], T[..., :3, 1], T[..., :3, 2], T[..., :3, 3] = x, y, z, 0.5 * (p + q)
    T[..., 3, 3] = 1.0
    return T, 0.5 * length


class MovingArm:
    """The other arm: `robot` (a core Robot of its model; not shared with a caller that uses it at
    the same time), `base_pose` (4x4, its base_link in the planned arm's base_link), knots
    ((T, dof) rad) at strictly increasing `times` (s, on the planned trajectory's clock; one knot:
    an arm standing still). ValueError for a non-finite, mis-sized or unordered input."""

    def __init__(self, robot, base_pose, times, knots, name="other"):
        self.robot, self.name = robot, str(name)
        self.base = _rigid(base_pose, f"{name}: base_pose")
        dof = robot.model.dof
        self.times = np.array(times, dtype=float).reshape(-1)
        self.knots = np.array(knots, dtype=float).reshape(len(self.times), -1) if len(self.times) else np.zeros((0, dof))
        if len(self.times) < 1 or self.knots.shape[1] != dof:
            raise ValueError(f"{name}: expected at least one knot of {dof} joints at as many times, got "
                             f"{len(self.times)} times and knots of shape {np.shape(knots)}")
        if not (np.all(np.isfinite(self.times)) and np.all(np.isfinite(self.knots))):
            raise ValueError(f"{name}: the trajectory has non-finite times or positions")
        if np.any(np.diff(self.times) <= 0):
            raise ValueError(f"{name}: the knot times must increase strictly")
        model = robot.model
        self.capsule_names = [c.name for c in model.capsules]
        self._links = np.array([c.link for c in model.capsules])
        self._a = np.array([c.a for c in model.capsules], dtype=float)
        self._b = np.array([c.b for c in model.capsules], dtype=float)
        self._radius = np.array([c.radius for c in model.capsules], dtype=float)
        arms = robot.lever_arms()
        # Per piece (knot i -> i+1) how fast any point of the arm moves at most (m/s).
        self._piece_speed = (np.abs(np.diff(self.knots, axis=0)) @ arms) / np.diff(self.times) \
            if len(self.times) > 1 else np.zeros(0)
        self._cache = {}

    def __len__(self):
        return len(self.capsule_names)

    @property
    def start_time(self):
        return float(self.times[0])

    @property
    def end_time(self):
        return float(self.times[-1])

    def configurations(self, t):
        """Joint positions at the times `t` ((M,) -> (M, dof)): linear between knots, held outside."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if len(self.times) == 1:
            return np.repeat(self.knots, len(t), axis=0)
        return np.column_stack([np.interp(t, self.times, self.knots[:, j]) for j in range(self.knots.shape[1])])

    def segments(self, t):
        """The capsules' end points at the times `t` in the planned arm's frame: (M, capsules, 2, 3),
        and the radii (capsules,). One forward kinematics per time (the core's link poses), the
        rest for all times at once."""
        poses = np.array([self.robot.link_poses(q) for q in self.configurations(t)])[:, self._links]  # M x C x 4 x 4
        world = self.base @ poses
        R, p = world[..., :3, :3], world[..., :3, 3]
        ends = np.stack([np.einsum("mcij,cj->mci", R, self._a), np.einsum("mcij,cj->mci", R, self._b)], axis=2)
        return ends + p[:, :, None, :], self._radius

    def obstacles_at(self, t):
        """The arm's capsules at time t (float) as core obstacles, capsule order; cached per time."""
        return self.obstacles_many([t])[0]

    def obstacles_many(self, times):
        """obstacles_at of each of `times`: the times not cached yet in one pass (their forward
        kinematics, then the capsule poses of all at once)."""
        keys = [float(t) for t in times]
        missing = sorted({k for k in keys if k not in self._cache})
        if missing:
            if len(self._cache) + len(missing) > CACHE_LIMIT:
                self._cache.clear()
            ends, radius = self.segments(missing)
            poses, halves = capsule_poses(ends[:, :, 0], ends[:, :, 1])
            capsule = _core.Obstacle.capsule
            for key, T, half in zip(missing, poses, halves):
                self._cache[key] = [capsule(T[c], float(half[c]), float(radius[c])) for c in range(len(radius))]
        return [self._cache[k] for k in keys]

    def speed_bound(self, t0, t1):
        """How fast (m/s) any point of the arm may move during [t0, t1] (arrays of equal shape):
        the fastest piece of its trajectory overlapping the interval, 0 where it is held."""
        t0, t1 = np.asarray(t0, dtype=float), np.asarray(t1, dtype=float)
        if not len(self._piece_speed):
            return np.zeros(np.broadcast(t0, t1).shape)
        lo, hi = self.times[:-1], self.times[1:]
        overlap = (lo[None, :] < np.reshape(t1, (-1, 1))) & (hi[None, :] > np.reshape(t0, (-1, 1)))
        return np.max(np.where(overlap, self._piece_speed[None, :], 0.0), axis=1).reshape(np.shape(t0))


def sample_counts(self_sweep, other_sweep, resolution_m):
    """Samples per step against a moving arm: c = max(1, ceil((self_sweep + other_sweep) /
    resolution_m)) rounded up to a power of two, so that consecutive samples s = i / c move the two
    arms together by at most resolution_m; the power of two makes the sample times of one
    iterate's steps those of the next one's (the arm's capsules at a time are cached), whatever
    the step's own count."""
    need = np.maximum(1.0, np.ceil((np.asarray(self_sweep) + np.asarray(other_sweep)) / resolution_m))
    if np.any(need > 1e7):
        raise ValueError("a step needs more than 10^7 samples at this resolution")
    return np.power(2, np.ceil(np.log2(need))).astype(np.int64)


def standing_obstacles(robot, base_pose, q, name="other"):
    """An arm standing at configuration q (its base at base_pose in the planned arm's frame) as
    static obstacles, NamedObstacle capsules named "<name>:<capsule>": the first arm of a
    prioritised plan avoids the second at its start, and the planner process an arm without a
    plan at the position its status gives."""
    from .problem import NamedObstacle

    still = MovingArm(robot, base_pose, [0.0], [q], name)
    return tuple(NamedObstacle(f"{name}:{capsule}", "capsule", o)
                 for capsule, o in zip(still.capsule_names, still.obstacles_at(0.0)))
