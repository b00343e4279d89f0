"""Key points of a recorded TCP path (thesis section 3.3, Fig. 3.11): the few poses between which
straight lines reproduce what the operator guided, to within a tolerance.

Recording the whole guided path is not data-efficient, and the operator's hand adds motion nobody
meant; so the path is reduced to key points and the Cartesian trajectory generator interpolates
between them. Two rules choose them:

- dwell: where the operator paused (the arm at rest for `dwell_time` s) is a point they meant;
  it is always kept, as are the first and last sample and any index given as explicit (a marker
  key, a gripper toggle, the teleop trigger);
- Douglas-Peucker between those, in position AND orientation: a span is split at its worst sample
  until every sample lies within `position_tolerance` (m) of the line between its span's ends and
  within `angle_tolerance` (rad) of the slerp between their orientations, at the same fraction
  of the segment — the pose the reproduction (lines, orientation by slerp with the same time
  scaling as the position, rt_controller/src/cartesian_path.hpp) puts there.

    keys = key_points(positions, quaternions, times)        # sorted sample indices
    print(len(positions) / len(keys))                        # the reduction

Also the measure of the reproduction: `distance_to_polyline` (each point's distance to a
polyline) and `path_deviation` (the larger of the two one-sided distances between two paths).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True)
class Tolerances:
    position: float = 0.002                 # m: a sample within this of the reproduced line
    angle: float = math.radians(1.0)        # rad: and within this of its orientation
    dwell_speed: float = 0.002              # m/s: slower than this is at rest ...
    dwell_angular_speed: float = math.radians(0.5)   # rad/s: ... turning slower than this too
    dwell_time: float = 0.3                 # s: at rest this long is a pause the operator meant

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"key-point tolerance {f.name} must be a positive number, got {v!r}")


def continuous_quaternions(quaternions) -> np.ndarray:
    """Unit quaternions (w, x, y, z rows) with signs flipped so that neighbours are on the same
    hemisphere (q and -q are one rotation; the slerp between them must take the short way)."""
    q = np.array(quaternions, dtype=float).reshape(-1, 4)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for k in range(1, len(q)):
        if q[k] @ q[k - 1] < 0:
            q[k] = -q[k]
    return q


def quaternion_angle(a, b) -> np.ndarray:
    """The rotation angle (rad) between unit quaternions a and b (rows, broadcast)."""
    d = np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def slerp(q0, q1, u) -> np.ndarray:
    """Quaternions at fractions u (array) of the short arc from q0 to q1."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    if q0 @ q1 < 0:
        q1 = -q1
    u = np.asarray(u, float)[..., None]
    dot = min(1.0, float(q0 @ q1))
    theta = math.acos(dot)
    if theta < 1e-9:
        out = q0 + u * (q1 - q0)
    else:
        s = math.sin(theta)
        out = (np.sin((1.0 - u) * theta) / s) * q0 + (np.sin(u * theta) / s) * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def span_errors(p, q, i, j, tol: Tolerances) -> np.ndarray:
    """For samples i+1 .. j-1: the larger of position error / tolerance and angle error /
    tolerance against the line (and slerp) from sample i to sample j."""
    pk, qk = p[i + 1:j], q[i + 1:j]
    d = p[j] - p[i]
    length2 = float(d @ d)
    if length2 >= tol.position ** 2:
        u = np.clip((pk - p[i]) @ d / length2, 0.0, 1.0)
    else:  # a turn on the spot: the fraction from the orientation's progress
        total = float(quaternion_angle(q[i], q[j]))
        u = (np.clip(quaternion_angle(q[i], qk) / total, 0.0, 1.0) if total > 1e-12 else np.zeros(len(pk)))
    dp = np.linalg.norm(pk - (p[i] + u[:, None] * d), axis=1)
    da = quaternion_angle(qk, slerp(q[i], q[j], u))
    return np.maximum(dp / tol.position, da / tol.angle)


def douglas_peucker(p, q, first: int, last: int, tol: Tolerances) -> list:
    """The indices in [first, last] (both kept) that Douglas-Peucker keeps, sorted."""
    keep = {first, last}
    stack = [(first, last)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        e = span_errors(p, q, i, j, tol)
        k = int(np.argmax(e))
        if e[k] > 1.0:
            m = i + 1 + k
            keep.add(m)
            stack += [(i, m), (m, j)]
    return sorted(keep)


def dwell_indices(p, q, t, tol: Tolerances) -> list:
    """One index per pause: the middle sample of each run of samples at rest (linear and angular
    speed below the dwell speeds) lasting at least dwell_time s."""
    n = len(p)
    if n < 3:
        return []
    dt = np.diff(t)
    dt = np.where(dt > 0, dt, np.inf)  # a repeated time stamp is no speed
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    w = quaternion_angle(q[1:], q[:-1]) / dt
    still = (v < tol.dwell_speed) & (w < tol.dwell_angular_speed)   # interval k: samples k, k+1
    out, k = [], 0
    while k < len(still):
        if not still[k]:
            k += 1
            continue
        start = k
        while k < len(still) and still[k]:
            k += 1
        # samples start .. k are at rest
        if t[k] - t[start] >= tol.dwell_time:
            out.append((start + k) // 2)
    return out


def key_points(positions, quaternions, times=None, tolerances: Tolerances | None = None, explicit=()) -> list:
    """The key points of a recorded path (module docstring): sorted sample indices, the first and
    last always among them. positions (n, 3) m, quaternions (n, 4) w, x, y, z, times (n,) s
    (default: 100 Hz), explicit: indices that must be kept. ValueError for arrays of the wrong
    shape or not finite."""
    tol = tolerances or Tolerances()
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"positions must be an (n, 3) array with n > 0, got shape {p.shape}")
    q = np.asarray(quaternions, dtype=float)
    if q.shape != (len(p), 4):
        raise ValueError(f"quaternions must be ({len(p)}, 4), got {q.shape}")
    t = np.arange(len(p)) * 0.01 if times is None else np.asarray(times, dtype=float)
    if t.shape != (len(p),):
        raise ValueError(f"times must be ({len(p)},), got {t.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
        raise ValueError("the recorded path has non-finite values")
    if np.any(np.linalg.norm(q, axis=1) < 0.5):
        raise ValueError("the recorded path has orientations that are no unit quaternions")
    q = continuous_quaternions(q)
    n = len(p)
    if n == 1:
        return [0]
    for e in explicit:
        if not 0 <= int(e) < n:
            raise ValueError(f"explicit key point {e} is not a sample index (0 .. {n - 1})")
    anchors = sorted({0, n - 1, *map(int, explicit), *dwell_indices(p, q, t, tol)})
    # A pause at the very start or end is the same pose as the first or last sample: one point.
    # Explicit points are the operator's and stay even when they coincide with a neighbour.
    pinned = {0, n - 1, *map(int, explicit)}
    merged = [anchors[0]]
    for a in anchors[1:]:
        same = (np.linalg.norm(p[a] - p[merged[-1]]) < tol.position
                and quaternion_angle(q[a], q[merged[-1]]) < tol.angle)
        if same and a not in pinned:
            continue
        if same and merged[-1] not in pinned:
            merged[-1] = a
            continue
        merged.append(a)
    if merged[-1] != n - 1:
        merged.append(n - 1)
    keys = set()
    for i, j in zip(merged[:-1], merged[1:]):
        keys.update(douglas_peucker(p, q, i, j, tol))
    return sorted(keys)


def distance_to_polyline(points, vertices) -> np.ndarray:
    """Each point's distance (m) to the polyline through `vertices` (one vertex: to that point)."""
    P = np.asarray(points, float).reshape(-1, 3)
    V = np.asarray(vertices, float).reshape(-1, 3)
    if len(V) == 1:
        return np.linalg.norm(P - V[0], axis=1)
    a, d = V[:-1], np.diff(V, axis=0)
    length2 = np.maximum(np.sum(d * d, axis=1), 1e-18)
    out = np.full(len(P), np.inf)
    for start in range(0, len(P), 512):  # in chunks: points x segments stays small
        chunk = P[start:start + 512]
        u = np.clip(np.einsum("psk,sk->ps", chunk[:, None, :] - a[None], d) / length2, 0.0, 1.0)
        nearest = a[None] + u[..., None] * d[None]
        out[start:start + 512] = np.min(np.linalg.norm(chunk[:, None, :] - nearest, axis=2), axis=1)
    return out


def path_deviation(path, reference) -> float:
    """The larger of: the farthest point of `path` from the polyline `reference`, and the farthest
    point of `reference` from `path` (a reproduction must lie on the recorded path and cover it)."""
    return float(max(distance_to_polyline(path, reference).max(), distance_to_polyline(reference, path).max()))
