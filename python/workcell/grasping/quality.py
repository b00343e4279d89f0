"""workcell.grasping.quality: the grasp isotropy index of a parallel-jaw grasp, thesis (6.20).

One place for rating a grasp on a cloud: Q = sigma_min(G) / sigma_max(G) of the grasp map of two
soft-finger contacts about the cloud's centroid, the contacts found by the line search along the
grasp axis; Q = -1 (Table 6.1) for a grasp with no contact, a centre in a region without points or
contacts wider than the 48 mm stroke. The grasp map, the units (Q = a / 1 m for contacts a apart)
and the search's limits: docs/grasping.md, section 6.
"""
from dataclasses import dataclass

import numpy as np

from .objects import GRIPPER_MAX_WIDTH, PAD_HALF_LENGTH

PAD_HALF_WIDTH = 0.004   # m, half the pad's extent across the grasp axis and the approach (8 mm)
BAD = -1.0               # the quality of a bad grasp (Table 6.1)


class QualityError(ValueError):
    """An object cloud that cannot be searched (the text says what is wrong)."""


def _checked_cloud(cloud):
    try:
        a = np.asarray(cloud, dtype=float)
    except (TypeError, ValueError) as e:
        raise QualityError(f"cloud: not an array of numbers ({e})") from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise QualityError(f"cloud: expected points of shape (n, 3), got shape {a.shape}")
    if len(a) == 0:
        raise QualityError("cloud: no points")
    if not np.isfinite(a).all():
        raise QualityError(f"cloud: {int((~np.isfinite(a).all(axis=1)).sum())} point(s) not finite")
    return a


@dataclass
class GraspQuality:
    index: float                    # Q of (6.20), or BAD
    reason: str = ""                # why the grasp is bad ("" for a good one)
    contacts: np.ndarray = None     # (2, 3): the contact on the +y side, then on the -y side
    width: float = float("nan")     # m, between the contacts along the grasp axis

    @property
    def good(self):
        return self.index >= 0.0


def _skew(p):
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def contact_frame(normal):
    """A contact frame [t1, t2, n] with n the given (inward) unit normal."""
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1)
    return np.column_stack([t1, np.cross(n, t1), n])


def grasp_map(contacts, normals, centre, soft_finger=True):
    """The 6 x 4k (soft finger) or 6 x 3k (point contact with friction) grasp map of k contacts."""
    blocks = []
    for c, n in zip(np.asarray(contacts, dtype=float), np.asarray(normals, dtype=float)):
        R = contact_frame(n)
        p = c - np.asarray(centre, dtype=float)
        block = np.vstack([R, _skew(p) @ R])
        if soft_finger:
            block = np.hstack([block, np.concatenate([np.zeros(3), R[:, 2]])[:, None]])
        blocks.append(block)
    return np.hstack(blocks)


def isotropy_index(contacts, normals, centre, soft_finger=True):
    """sigma_min / sigma_max of the grasp map (6.20)."""
    s = np.linalg.svd(grasp_map(contacts, normals, centre, soft_finger), compute_uv=False)
    return float(s[-1] / s[0]) if s[0] > 0 else 0.0


def grasp_quality(grasp, cloud, centre=None, max_width=GRIPPER_MAX_WIDTH, max_gap=0.008, max_offset=None):
    """The isotropy index of a grasp (objects.Grasp, columns x, grasp axis y, approach z) on an
    object cloud, or BAD with the reason. centre: the object's centre o (default: the cloud's
    centroid). max_offset: how far the nearest swept point may lie from the grasp centre (default:
    the pad's half length plus max_gap)."""
    cloud = _checked_cloud(cloud)
    t = np.asarray(grasp.position, dtype=float)
    R = np.asarray(grasp.rotation, dtype=float)
    if t.shape != (3,) or R.shape != (3, 3) or not (np.isfinite(t).all() and np.isfinite(R).all()):
        return GraspQuality(BAD, "the grasp pose is not finite")
    o = cloud.mean(axis=0) if centre is None else np.asarray(centre, dtype=float)
    max_offset = PAD_HALF_LENGTH + max_gap if max_offset is None else max_offset
    local = (cloud - t) @ R          # coordinates in the grasp frame: x across, y along the axis, z approach
    swept = (np.abs(local[:, 0]) <= PAD_HALF_WIDTH) & (np.abs(local[:, 2]) <= PAD_HALF_LENGTH) & \
            (np.abs(local[:, 1]) <= max_width)
    if not swept.any():
        return GraspQuality(BAD, "no object points between the pads")
    u = local[swept, 1]
    points = cloud[swept]
    nearest = int(np.argmin(np.linalg.norm(points - t, axis=1)))
    if np.linalg.norm(points[nearest] - t) > max_offset:
        return GraspQuality(BAD, f"the grasp centre is {np.linalg.norm(points[nearest] - t) * 1e3:.1f} mm from the "
                                 f"object (more than {max_offset * 1e3:.1f} mm)")
    order = np.argsort(u)
    u_sorted = u[order]
    start = int(np.flatnonzero(order == nearest)[0])
    hi = start
    while hi + 1 < len(u_sorted) and u_sorted[hi + 1] - u_sorted[hi] <= max_gap:
        hi += 1
    lo = start
    while lo > 0 and u_sorted[lo] - u_sorted[lo - 1] <= max_gap:
        lo -= 1
    width = float(u_sorted[hi] - u_sorted[lo])
    contacts = np.array([points[order[hi]], points[order[lo]]])
    if width > max_width:
        return GraspQuality(BAD, f"the contacts are {width * 1e3:.1f} mm apart, wider than the gripper "
                                 f"({max_width * 1e3:.0f} mm)", contacts, width)
    axis = R[:, 1]
    q = isotropy_index(contacts, np.array([-axis, axis]), o)
    return GraspQuality(q, "", contacts, width)
