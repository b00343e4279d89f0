"""workcell.grasping.objects: procedural objects of the six categories of thesis Fig. 6.5.

One place for the objects grasp transfer is tried on: a source object and a test set per category
(cups, pliers, wrenches, cable adapters, toy manipulators, toy humanoids), each a union of convex
parts with its ground-truth grasps, in metres, resting on z = 0; the OBJ meshes sim_bridge loads
(`write_obj`) and the clouds a camera sees of them (`visible_cloud`). Details: docs/grasping.md,
section 1.

    python -m workcell.grasping.objects --out DIR [--seed 8] [--count 20]
"""
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial import ConvexHull, QhullError

from workcell.files import write_atomically

CATEGORIES = ("cup", "pliers", "wrench", "adapter", "manipulator", "humanoid")

GRIPPER_MAX_WIDTH = 0.048   # m, the LEHF20K2's stroke (docs/scenes.md, gripper.max_width)
PAD_HALF_LENGTH = 0.012     # m, half the finger pad's length along the approach (sim_bridge physics)
TABLE_CLEARANCE = 0.001     # m, fingertips above the table when the pad centre is at a grasp centre
LOW_GRASP_HEIGHT = PAD_HALF_LENGTH + TABLE_CLEARANCE  # grasp centres of flat objects, from above
STABILITY_MARGIN = 0.003    # m, a drawn object's centre of mass at least this far inside its support


class ObjectError(ValueError):
    """A part or an object that cannot be built (the text says which and why)."""


# --------------------------------------------------------------------------------------------
# Parts and objects


@dataclass
class Part:
    """One convex part: vertices (k, 3), outward triangles (t, 3) and its hull's half-spaces
    (a x + b <= 0 inside, the rows of scipy's ConvexHull.equations)."""
    vertices: np.ndarray
    triangles: np.ndarray
    equations: np.ndarray

    @staticmethod
    def hull(points, what="part"):
        points = np.asarray(points, dtype=float)
        try:
            hull = ConvexHull(points)
        except QhullError as e:
            raise ObjectError(f"{what}: its vertices span no volume ({str(e).splitlines()[0]})") from None
        used = np.unique(hull.simplices)
        index = -np.ones(len(points), dtype=int)
        index[used] = np.arange(len(used))
        vertices, triangles = points[used], index[hull.simplices]
        a, b, c = (vertices[triangles[:, i]] for i in range(3))
        outward = np.einsum("ij,ij->i", np.cross(b - a, c - a), a - vertices.mean(axis=0)) > 0
        triangles[~outward] = triangles[~outward][:, [0, 2, 1]]
        return Part(vertices, triangles, hull.equations)

    def contains(self, points, margin=1e-6):
        """Which points are strictly inside (by more than margin)."""
        return np.all(points @ self.equations[:, :3].T + self.equations[:, 3] < -margin, axis=1)

    def moved(self, offset):
        eq = self.equations.copy()
        eq[:, 3] -= eq[:, :3] @ offset
        return Part(self.vertices + offset, self.triangles, eq)


@dataclass
class Grasp:
    """A parallel-jaw grasp: centre t (the midpoint between the pads) and orientation R whose
    columns are the pad's width direction x, the grasp (closing) axis y and the approach z, the
    axes of the tool frame `tcp` (sim_bridge closes the fingers along its y)."""
    name: str
    position: np.ndarray
    rotation: np.ndarray


@dataclass
class ObjectModel:
    name: str
    category: str
    parameters: dict
    parts: list
    grasps: list = field(default_factory=list)

    def mesh(self):
        """All parts as one vertex array and one triangle array (0-based)."""
        vertices, triangles, offset = [], [], 0
        for p in self.parts:
            vertices.append(p.vertices)
            triangles.append(p.triangles + offset)
            offset += len(p.vertices)
        return np.concatenate(vertices), np.concatenate(triangles)

    def bounds(self):
        v = np.concatenate([p.vertices for p in self.parts])
        return v.min(axis=0), v.max(axis=0)

    def contains(self, points, margin=1e-6):
        inside = np.zeros(len(points), dtype=bool)
        for p in self.parts:
            inside |= p.contains(points, margin)
        return inside

    def volume(self):
        """m^3, overlaps counted twice (the parts as sim_bridge's mesh of them has them)."""
        return _volume_and_moment(self.parts)[0]

    def centre_of_mass(self):
        """The parts' volume centroid, overlaps counted twice: what sim_bridge takes for a mesh."""
        return centre_of_mass(self.parts)


def _volume_and_moment(parts):
    """Total volume and first moment of convex parts, from each triangle's signed tetrahedron to
    the origin (sim_bridge's mesh_centroid sums the same over the mesh's triangles)."""
    volume, moment = 0.0, np.zeros(3)
    for part in parts:
        a, b, c = (part.vertices[part.triangles[:, i]] for i in range(3))
        v = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
        volume += float(v.sum())
        moment += (v[:, None] * (a + b + c) / 4.0).sum(axis=0)
    return volume, moment


def centre_of_mass(parts):
    """Volume centroid of convex parts of uniform density, every part counted whole."""
    volume, moment = _volume_and_moment(parts)
    if not volume > 0:
        raise ObjectError(f"centre of mass: the parts' volume is {volume:g} m^3 (flat or inward-facing parts)")
    return moment / volume


def stability_margin(parts, contact_height=1e-4):
    """How far (m) the centre of mass lies inside the support polygon, the convex hull of the
    vertices within contact_height of the lowest: negative when the object would topple."""
    v = np.concatenate([p.vertices for p in parts])
    support = v[v[:, 2] <= v[:, 2].min() + contact_height][:, :2]
    com = centre_of_mass(parts)[:2]
    try:
        hull = ConvexHull(support)
    except QhullError:  # a line or a point of support: no area to balance on
        return -float(np.min(np.linalg.norm(support - com, axis=1)))
    return float(-np.max(hull.equations[:, :2] @ com + hull.equations[:, 2]))


def frame(closing, approach):
    """The grasp orientation with grasp axis y along `closing` and approach z along `approach`
    (made orthogonal to it); x = y x z."""
    y = np.asarray(closing, dtype=float)
    y = y / np.linalg.norm(y)
    z = np.asarray(approach, dtype=float)
    z = z - (z @ y) * y
    z = z / np.linalg.norm(z)
    return np.column_stack([np.cross(y, z), y, z])


DOWN = np.array([0.0, 0.0, -1.0])


def _rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _perpendiculars(axis):
    axis = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def circle(centre, axis, radius, segments):
    u, v = _perpendiculars(np.asarray(axis, dtype=float))
    a = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    return np.asarray(centre) + radius * (np.outer(np.cos(a), u) + np.outer(np.sin(a), v))


def box(centre, size, rotation=np.eye(3)):
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    return Part.hull(np.asarray(centre) + (corners * np.asarray(size) / 2) @ np.asarray(rotation).T, "box")


def cylinder(p0, p1, radius, segments=16):
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    axis = p1 - p0
    return Part.hull(np.vstack([circle(p0, axis, radius, segments), circle(p1, axis, radius, segments)]), "cylinder")


def sphere_points(centre, radius, rings=6, segments=12):
    pts = [np.asarray(centre) + [0, 0, radius], np.asarray(centre) - [0, 0, radius]]
    for i in range(1, rings):
        phi = math.pi * i / rings
        pts.extend(circle(np.asarray(centre) + [0, 0, radius * math.cos(phi)], [0, 0, 1], radius * math.sin(phi), segments))
    return np.array(pts)


def capsule(p0, p1, radius):
    return Part.hull(np.vstack([sphere_points(p0, radius), sphere_points(p1, radius)]), "capsule")


def sphere(centre, radius):
    return Part.hull(sphere_points(centre, radius, rings=8, segments=16), "sphere")


def sector(centre, r_in, r_out, a0, a1, z0, z1, r_out_top=None, r_in_top=None):
    """The part of an annulus between angles a0 and a1 (radians) and heights z0, z1; a taper by
    other radii at the top."""
    r_out_top = r_out if r_out_top is None else r_out_top
    r_in_top = r_in if r_in_top is None else r_in_top
    pts = []
    for a in (a0, a1):
        d = np.array([math.cos(a), math.sin(a), 0.0])
        for r, z in ((r_in, z0), (r_out, z0), (r_in_top, z1), (r_out_top, z1)):
            pts.append(np.asarray(centre) + r * d + [0, 0, z])
    return Part.hull(pts, "sector")


def flat_bar(p0, p1, w0, w1, z0, z1):
    """A bar in the table plane from p0 to p1 (x, y), width w0 at p0 tapering to w1, heights z0-z1."""
    p0, p1 = np.asarray(p0, dtype=float)[:2], np.asarray(p1, dtype=float)[:2]
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    n = np.array([-d[1], d[0]])
    pts = []
    for p, w in ((p0, w0), (p1, w1)):
        for s in (-1, 1):
            for z in (z0, z1):
                q = p + s * w / 2 * n
                pts.append([q[0], q[1], z])
    return Part.hull(pts, "bar")


# --------------------------------------------------------------------------------------------
# The six families. Each takes its parameters and returns (parts, grasps) in a frame with the
# table at z = 0; `build` then centres the footprint on the origin.


def _uniform(rng, low, high):
    return float(rng.uniform(low, high)) if rng is not None else 0.5 * (low + high)


def cup_parameters(rng):
    r_bottom = _uniform(rng, 0.028, 0.036)
    return {
        "r_bottom": r_bottom,
        "r_top": r_bottom * _uniform(rng, 1.0, 1.25),
        "height": _uniform(rng, 0.065, 0.10),
        "wall": _uniform(rng, 0.0035, 0.005),
        "handle_reach": _uniform(rng, 0.022, 0.032),
        "handle_span": _uniform(rng, 0.45, 0.65),   # of the height
        "handle_radius": _uniform(rng, 0.0045, 0.006),
    }


def cup(p):
    segments, parts = 24, []
    h, wall = p["height"], p["wall"]
    for i in range(segments):
        a0, a1 = 2 * math.pi * i / segments, 2 * math.pi * (i + 1) / segments
        parts.append(sector([0, 0, 0], p["r_bottom"] - wall, p["r_bottom"], a0, a1, 0.0, h,
                            r_out_top=p["r_top"], r_in_top=p["r_top"] - wall))
    parts.append(cylinder([0, 0, 0], [0, 0, 0.006], p["r_bottom"] - wall / 2, segments=segments))
    # Handle on +x: a C of capsules from the wall out to the reach and back.
    z_lo, z_hi = h * (0.5 - p["handle_span"] / 2) + 0.01, h * (0.5 + p["handle_span"] / 2)
    wall_at = lambda z: p["r_bottom"] + (p["r_top"] - p["r_bottom"]) * z / h - p["handle_radius"]
    reach = p["r_top"] + p["handle_reach"]
    path = [(wall_at(z_hi), z_hi), (reach - 0.006, z_hi), (reach, z_hi - 0.008), (reach, z_lo + 0.008),
            (reach - 0.006, z_lo), (wall_at(z_lo), z_lo)]
    for (x0, z0), (x1, z1) in zip(path, path[1:]):
        parts.append(capsule([x0, 0, z0], [x1, 0, z1], p["handle_radius"]))
    rim_z = h - 0.010
    grasps = []
    for name, angle in (("rim_left", math.pi / 2), ("rim_back", math.pi), ("rim_right", -math.pi / 2)):
        radial = np.array([math.cos(angle), math.sin(angle), 0.0])
        r = p["r_top"] - wall / 2 - (p["r_top"] - p["r_bottom"]) * 0.010 / h
        grasps.append(Grasp(name, r * radial + [0, 0, rim_z], frame(radial, DOWN)))
    grasps.append(Grasp("handle", np.array([reach, 0.0, 0.5 * (z_lo + z_hi)]), frame([0, 1, 0], [-1, 0, 0])))
    return parts, grasps


def pliers_parameters(rng, is_open=None):
    # Pliers of a few sizes (within 12 %), open or closed (Fig. 6.6).
    if is_open is None:
        is_open = bool(rng.random() < 0.5) if rng is not None else False
    size = _uniform(rng, 0.88, 1.12)
    return {
        "open": is_open,
        "handle_length": 0.10 * size,
        "jaw_length": _uniform(rng, 0.038, 0.046) * size,
        "width": _uniform(rng, 0.012, 0.014) * size,
        "thickness": _uniform(rng, 0.0095, 0.0115),
        "pivot_radius": 0.009 * size,
        "handle_splay_deg": _uniform(rng, 5.0, 8.0),
        "jaw_open_deg": _uniform(rng, 14.0, 24.0) if is_open else _uniform(rng, 0.0, 1.0),
    }


def pliers(p):
    t, w = p["thickness"], p["width"]
    jaw_open, splay = math.radians(p["jaw_open_deg"]), math.radians(p["handle_splay_deg"])
    parts, grasps = [cylinder([0, 0, 0], [0, 0, t], p["pivot_radius"])], []
    handle_ends = {}
    for side in (1, -1):
        jaw_dir = np.array([math.cos(side * jaw_open / 2), math.sin(side * jaw_open / 2)])
        handle_angle = math.pi - side * (splay + jaw_open / 2)
        handle_dir = np.array([math.cos(handle_angle), math.sin(handle_angle)])
        parts.append(flat_bar([0, 0], p["jaw_length"] * jaw_dir, w, 0.4 * w, 0.0, t))
        end = p["handle_length"] * handle_dir
        parts.append(flat_bar([0, 0], end, w, 0.8 * w, 0.0, t))
        parts.append(cylinder([end[0], end[1], 0], [end[0], end[1], t], 0.4 * w))
        handle_ends[side] = (handle_dir, end)
    z = max(t / 2, LOW_GRASP_HEIGHT)
    for side, name in ((1, "handle_a"), (-1, "handle_b")):
        d, end = handle_ends[side]
        c = 0.6 * end
        grasps.append(Grasp(name, np.array([c[0], c[1], z]), frame([-d[1], d[0], 0.0], DOWN)))
    grasps.append(Grasp("pivot", np.array([0.0, 0.0, z]), frame([0, 1, 0], DOWN)))
    both = 0.5 * (0.35 * handle_ends[1][1] + 0.35 * handle_ends[-1][1])
    grasps.append(Grasp("both_handles", np.array([both[0], both[1], z]), frame([0, 1, 0], DOWN)))
    return parts, grasps


def wrench_parameters(rng):
    return {
        "handle_length": _uniform(rng, 0.10, 0.15),
        "width": _uniform(rng, 0.013, 0.018),
        "thickness": _uniform(rng, 0.005, 0.008),
        "open_inner": _uniform(rng, 0.005, 0.008),
        "open_outer": _uniform(rng, 0.013, 0.018),
        "ring_inner": _uniform(rng, 0.005, 0.007),
        "ring_outer": _uniform(rng, 0.011, 0.015),
        "jaw_tilt_deg": _uniform(rng, 10.0, 20.0),
    }


def wrench(p):
    t, L = p["thickness"], p["handle_length"]
    parts = [flat_bar([-L / 2, 0], [L / 2, 0], p["width"], p["width"], 0.0, t)]
    # Open end at +x: sectors around the head centre, leaving the jaw gap open along the tilt.
    head = np.array([L / 2 + 0.6 * p["open_outer"], 0.0, 0.0])
    tilt = math.radians(p["jaw_tilt_deg"])
    gap = math.asin(min(0.95, p["open_inner"] / p["open_outer"])) + 0.15
    arc = np.linspace(tilt + gap, tilt + 2 * math.pi - gap, 13)
    for a0, a1 in zip(arc, arc[1:]):
        parts.append(sector(head, p["open_inner"], p["open_outer"], a0, a1, 0.0, t))
    # Ring end at -x: a closed annulus.
    ring = np.array([-L / 2 - 0.6 * p["ring_outer"], 0.0, 0.0])
    arc = np.linspace(0.0, 2 * math.pi, 17)
    for a0, a1 in zip(arc, arc[1:]):
        parts.append(sector(ring, p["ring_inner"], p["ring_outer"], a0, a1, 0.0, t))
    z = max(t / 2, LOW_GRASP_HEIGHT)
    across = frame([0, 1, 0], DOWN)
    grasps = [
        Grasp("handle_near_open_end", np.array([0.2 * L, 0.0, z]), across),
        Grasp("handle_middle", np.array([0.0, 0.0, z]), across),
        Grasp("handle_near_ring", np.array([-0.25 * L, 0.0, z]), across),
        Grasp("ring_end", ring + [0, 0, z], across),
        Grasp("open_end", head + [0, 0, z], across),
    ]
    return parts, grasps


def adapter_parameters(rng):
    # One adapter, its cable twisted into other shapes (Fig. 6.6): the sizes vary by what a
    # measurement would (2 %), the curvature freely.
    size = _uniform(rng, 0.98, 1.02)
    return {
        "cable_length": 0.14 * size,
        "cable_radius": 0.003 * size,
        # Curvature of the cable, 1/m: a constant bend plus a wave (the "twist").
        "bend": _uniform(rng, -8.0, 8.0),
        "wave": _uniform(rng, -18.0, 18.0) if rng is not None else 8.0,
        "wave_phase": _uniform(rng, 0.0, 2 * math.pi) if rng is not None else 0.0,
        "plug_length": 0.034 * size,
        "plug_width": 0.024 * size,
        "plug_height": 0.014 * size,
        "barrel_radius": 0.0085 * size,
        "barrel_length": 0.026 * size,
    }


def adapter(p):
    r, L = p["cable_radius"], p["cable_length"]
    # The cable's centre line in the table plane by integrating its curvature.
    n = 18
    s = np.linspace(0.0, L, n + 1)
    kappa = p["bend"] + p["wave"] * np.sin(2 * math.pi * s / L + p["wave_phase"])
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * np.diff(s))])
    xy = np.zeros((n + 1, 2))
    xy[1:] = np.cumsum(np.column_stack([np.cos(heading[:-1]), np.sin(heading[:-1])]) * np.diff(s)[:, None], axis=0)
    line = np.column_stack([xy, np.full(n + 1, r)])
    parts = [capsule(a, b, r) for a, b in zip(line, line[1:])]
    # Plug (a box) before the start, along the start heading; barrel (a cylinder) after the end.
    d0 = np.array([math.cos(heading[0]), math.sin(heading[0]), 0.0])
    d1 = np.array([math.cos(heading[-1]), math.sin(heading[-1]), 0.0])
    plug_c = line[0] - d0 * (p["plug_length"] / 2 - 0.002)
    plug_c[2] = p["plug_height"] / 2
    parts.append(box(plug_c, [p["plug_length"], p["plug_width"], p["plug_height"]], _rot_z(heading[0])))
    tip = plug_c - d0 * p["plug_length"] / 2
    parts.append(box(tip - d0 * 0.005, [0.010, 0.6 * p["plug_width"], 0.45 * p["plug_height"]], _rot_z(heading[0])))
    rb = p["barrel_radius"]
    b0 = np.array([line[-1][0], line[-1][1], rb]) - d1 * 0.002
    parts.append(cylinder(b0, b0 + d1 * p["barrel_length"], rb))
    z = LOW_GRASP_HEIGHT
    mid = n // 2
    d_mid = np.array([math.cos(heading[mid]), math.sin(heading[mid]), 0.0])
    grasps = [
        Grasp("plug", np.array([plug_c[0], plug_c[1], max(p["plug_height"] / 2, z)]),
              frame(np.cross([0, 0, 1], d0), DOWN)),
        Grasp("barrel", np.array([*(b0 + d1 * p["barrel_length"] / 2)[:2], max(rb, z)]), frame(np.cross([0, 0, 1], d1), DOWN)),
        Grasp("cable_middle", np.array([line[mid][0], line[mid][1], z]), frame(np.cross([0, 0, 1], d_mid), DOWN)),
    ]
    return parts, grasps


def manipulator_parameters(rng):
    # Two toy arms, the second 85 % of the first (the thesis had two models), joints at random
    # angles (Fig. 6.6).
    size = (1.0 if rng.random() < 0.5 else 0.85) * _uniform(rng, 0.98, 1.02) if rng is not None else 1.0
    for _ in range(200):  # a configuration that keeps the arm above the table
        p = {
            "model_scale": size,
            "base_radius": 0.02 * size,
            "base_height": 0.017 * size,
            "link1_length": 0.075 * size,
            "link1_width": 0.018 * size,
            "link2_length": 0.065 * size,
            "link2_width": 0.0145 * size,
            "shoulder_deg": _uniform(rng, -25.0, 25.0),
            "elbow_deg": _uniform(rng, 55.0, 105.0),
            "wrist_deg": _uniform(rng, -30.0, 30.0),
        }
        # ... and stands: a toy arm leaning beyond its base topples in the emulator and is then
        # another object than the one drawn (seen lying, its upright template no longer fits).
        if _manipulator_joints(p)[-1][2] > 0.03 and stability_margin(manipulator(p)[0]) >= STABILITY_MARGIN:
            return p
        if rng is None:
            raise ObjectError("manipulator: the nominal configuration is below the table or does not stand")
    raise ObjectError("manipulator: no configuration above the table and standing on its base in 200 draws")


def _manipulator_joints(p):
    """Shoulder, elbow, wrist and tool points in the arm's plane (x-z), from the base's centre."""
    shoulder = np.array([0.0, 0.0, p["base_height"] + 0.022])
    a1 = math.radians(p["shoulder_deg"])
    d1 = np.array([math.sin(a1), 0.0, math.cos(a1)])
    elbow = shoulder + p["link1_length"] * d1
    a2 = a1 + math.radians(p["elbow_deg"])
    d2 = np.array([math.sin(a2), 0.0, math.cos(a2)])
    wrist = elbow + p["link2_length"] * d2
    a3 = a2 + math.radians(p["wrist_deg"])
    tool = wrist + 0.022 * np.array([math.sin(a3), 0.0, math.cos(a3)])
    return shoulder, elbow, wrist, tool


def _bar_between(p0, p1, width, depth):
    """A box from p0 to p1 (its length), `width` across in y and `depth` in the x-z plane."""
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    across = np.array([0.0, 1.0, 0.0])
    R = np.column_stack([d, across, np.cross(d, across)])
    return box(0.5 * (p0 + p1), [np.linalg.norm(p1 - p0), width, depth], R)


def manipulator(p):
    shoulder, elbow, wrist, tool = _manipulator_joints(p)
    hb = p["base_height"]
    parts = [
        cylinder([0, 0, 0], [0, 0, hb], p["base_radius"], segments=20),
        cylinder([0, 0, hb], [0, 0, hb + 0.018], 0.7 * p["base_radius"]),
        cylinder(shoulder - [0, 0.013, 0], shoulder + [0, 0.013, 0], 0.011),
        _bar_between(shoulder, elbow, p["link1_width"], p["link1_width"]),
        cylinder(elbow - [0, 0.012, 0], elbow + [0, 0.012, 0], 0.009),
        _bar_between(elbow, wrist, p["link2_width"], p["link2_width"]),
        _bar_between(wrist, tool, 0.024, 0.010),
    ]
    d = (tool - wrist) / np.linalg.norm(tool - wrist)
    side = np.cross([0.0, 1.0, 0.0], d)
    for s in (-1, 1):
        f0 = tool + s * 0.007 * np.array([0, 1, 0])
        parts.append(_bar_between(f0, f0 + 0.014 * d, 0.004, 0.008))
    # Grasps across each link (closing along the joint axes, y), approaching it from its upper side.
    grasps = []
    for name, a, b in (("link1", shoulder, elbow), ("link2", elbow, wrist)):
        axis = (b - a) / np.linalg.norm(b - a)
        normal = np.cross(axis, [0.0, 1.0, 0.0])
        approach = -normal if normal[2] > 0 else normal
        grasps.append(Grasp(name, 0.5 * (a + b), frame([0, 1, 0], approach)))
    grasps.append(Grasp("elbow", elbow, frame([0, 1, 0], grasps[0].rotation[:, 2] + grasps[1].rotation[:, 2])))
    grasps.append(Grasp("wrist", wrist + 0.3 * (tool - wrist), frame([0, 1, 0], side if side[2] < 0 else -side)))
    return parts, grasps


def humanoid_parameters(rng):
    # One toy figure with its joints at random angles (Fig. 6.6); sizes within 2 %.
    size = _uniform(rng, 0.98, 1.02)
    return {
        "torso_width": 0.037 * size,
        "torso_length": 0.054 * size,
        "thickness": 0.022 * size,
        "head_radius": 0.0135 * size,
        "arm_radius": 0.006 * size,
        "upper_arm": 0.037 * size,
        "forearm": 0.032 * size,
        "leg_radius": 0.00825 * size,
        "thigh": 0.047 * size,
        "shin": 0.043 * size,
        # Joint angles in the table plane (lying on its back): abduction and bend, degrees.
        "shoulder_left_deg": _uniform(rng, 25.0, 80.0) if rng is not None else 40.0,
        "shoulder_right_deg": _uniform(rng, 25.0, 80.0) if rng is not None else 40.0,
        "elbow_left_deg": _uniform(rng, -40.0, 40.0) if rng is not None else 0.0,
        "elbow_right_deg": _uniform(rng, -40.0, 40.0) if rng is not None else 0.0,
        "hip_left_deg": _uniform(rng, 2.0, 30.0) if rng is not None else 10.0,
        "hip_right_deg": _uniform(rng, 2.0, 30.0) if rng is not None else 10.0,
        "knee_left_deg": _uniform(rng, -25.0, 25.0) if rng is not None else 0.0,
        "knee_right_deg": _uniform(rng, -25.0, 25.0) if rng is not None else 0.0,
    }


def humanoid(p):
    t = p["thickness"]
    zc = t / 2
    W, H = p["torso_width"], p["torso_length"]  # head along +y
    parts = [box([0, 0, zc], [W, H, t]),
             cylinder([0, H / 2 - 0.002, zc], [0, H / 2 + 0.008, zc], 0.006),
             sphere([0, H / 2 + 0.006 + p["head_radius"], p["head_radius"]], p["head_radius"])]
    limbs = {}

    def limb(root, down_angle, bend, first, second, radius):
        d1 = np.array([math.sin(down_angle), -math.cos(down_angle), 0.0])
        joint = root + first * d1
        a2 = down_angle + bend
        end = joint + second * np.array([math.sin(a2), -math.cos(a2), 0.0])
        parts.append(capsule(root, joint, radius))
        parts.append(capsule(joint, end, radius))
        return root, joint, end

    for side, name in ((1, "left"), (-1, "right")):  # left = +x
        ra, rl = p["arm_radius"], p["leg_radius"]
        shoulder = np.array([side * (W / 2 + ra * 0.5), H / 2 - ra - 0.002, zc])
        limbs["arm_" + name] = limb(shoulder, side * math.radians(p[f"shoulder_{name}_deg"]),
                                    side * math.radians(p[f"elbow_{name}_deg"]), p["upper_arm"], p["forearm"], ra)
        hip = np.array([side * (W / 2 - rl), -H / 2 + 0.004, zc])
        limbs["leg_" + name] = limb(hip, side * math.radians(p[f"hip_{name}_deg"]),
                                    side * math.radians(p[f"knee_{name}_deg"]), p["thigh"], p["shin"], rl)
    z = max(zc, LOW_GRASP_HEIGHT)
    grasps = [Grasp("torso", np.array([0.0, -H / 4, z]), frame([1, 0, 0], DOWN)),
              Grasp("head", np.array([0.0, H / 2 + 0.006 + p["head_radius"], z]), frame([1, 0, 0], DOWN))]
    # Across the middle of a thigh (root to knee) and of a forearm (elbow to hand).
    for name, limb_name, a, b in (("thigh_left", "leg_left", 0, 1), ("forearm_right", "arm_right", 1, 2)):
        ends = limbs[limb_name]  # root, joint, end
        d = (ends[b] - ends[a]) / np.linalg.norm(ends[b] - ends[a])
        c = ends[a] + 0.5 * (ends[b] - ends[a])
        grasps.append(Grasp(name, np.array([c[0], c[1], z]), frame([-d[1], d[0], 0.0], DOWN)))
    return parts, grasps


FAMILIES = {
    "cup": (cup_parameters, cup),
    "pliers": (pliers_parameters, pliers),
    "wrench": (wrench_parameters, wrench),
    "adapter": (adapter_parameters, adapter),
    "manipulator": (manipulator_parameters, manipulator),
    "humanoid": (humanoid_parameters, humanoid),
}


def build(category, parameters, name=None):
    """The object of a category with the given parameters, resting on z = 0, footprint centred."""
    if category not in FAMILIES:
        raise ObjectError(f"category '{category}': expected one of {', '.join(CATEGORIES)}")
    parts, grasps = FAMILIES[category][1](parameters)
    v = np.concatenate([p.vertices for p in parts])
    offset = np.array([-(v[:, 0].min() + v[:, 0].max()) / 2, -(v[:, 1].min() + v[:, 1].max()) / 2, -v[:, 2].min()])
    parts = [p.moved(offset) for p in parts]
    grasps = [Grasp(g.name, g.position + offset, g.rotation) for g in grasps]
    return ObjectModel(name or category, category, dict(parameters), parts, grasps)


def source_object(category):
    """The category's source object: its family's nominal parameters (the closed pliers)."""
    if category not in FAMILIES:
        raise ObjectError(f"category '{category}': expected one of {', '.join(CATEGORIES)}")
    return build(category, FAMILIES[category][0](None), name=f"{category}_source")


def test_objects(category, count=20, seed=8):
    """`count` configurations of a category, deterministic per seed; the pliers alternate open
    and closed."""
    if category not in FAMILIES:
        raise ObjectError(f"category '{category}': expected one of {', '.join(CATEGORIES)}")
    rng = np.random.default_rng([seed, CATEGORIES.index(category)])
    make = FAMILIES[category][0]
    out = []
    for k in range(count):
        p = make(rng, is_open=(k % 2 == 1)) if category == "pliers" else make(rng)
        out.append(build(category, p, name=f"{category}_{k:02d}"))
    return out


# --------------------------------------------------------------------------------------------
# Surface samples and what a camera sees


def surface_samples(model, spacing=0.001, rng=None):
    """Points on the surface of the union of the parts, about `spacing` apart (area-weighted
    random samples of every triangle, those inside another part dropped)."""
    rng = np.random.default_rng(0) if rng is None else rng
    kept = []
    for i, part in enumerate(model.parts):
        v, t = part.vertices, part.triangles
        a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        count = rng.poisson(area / spacing ** 2)
        tri = np.repeat(np.arange(len(t)), count)
        r1, r2 = rng.random(len(tri)), rng.random(len(tri))
        flip = r1 + r2 > 1
        r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
        pts = a[tri] + r1[:, None] * (b[tri] - a[tri]) + r2[:, None] * (c[tri] - a[tri])
        outside = np.ones(len(pts), dtype=bool)
        for j, other in enumerate(model.parts):
            if j != i:
                outside &= ~other.contains(pts, margin=1e-5)
        kept.append(pts[outside])
    return np.concatenate(kept)


def table_pose(yaw=0.0, position=(0.0, 0.0, 0.0)):
    """The 4x4 pose of an object lying on the table: turned by `yaw` about z, at `position`."""
    T = np.eye(4)
    T[:3, :3] = _rot_z(yaw)
    T[:3, 3] = position
    return T


def transform_points(T, points):
    return points @ T[:3, :3].T + T[:3, 3]


def visible_points(points, eye, pixel_angle=0.0012, depth_tolerance=0.0015):
    """The points a pinhole camera at `eye` sees: a z-buffer over its viewing directions (pixels of
    `pixel_angle` rad), keeping points within depth_tolerance of the nearest in their pixel."""
    rays = points - np.asarray(eye, dtype=float)
    depth = np.linalg.norm(rays, axis=1)
    centre = rays.mean(axis=0)
    forward = centre / np.linalg.norm(centre)
    right, down = _perpendiculars(forward)
    along = rays @ forward
    u = np.floor((rays @ right) / along / pixel_angle).astype(np.int64)
    v = np.floor((rays @ down) / along / pixel_angle).astype(np.int64)
    key = (u - u.min()) * (v.max() - v.min() + 1) + (v - v.min())
    nearest = np.full(key.max() + 1, np.inf)
    np.minimum.at(nearest, key, depth)
    return points[depth <= nearest[key] + depth_tolerance]


def voxel_grid(points, voxel=0.005):
    """The centroid of the points in each voxel (PCL's VoxelGrid), in the order of the voxels."""
    cells = np.floor(points / voxel).astype(np.int64)
    _, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), points)
    return sums / counts[:, None]


# The stereo camera of sim_bridge/scenes/grasping_table.yaml relative to the point on the table it
# aims at, (0.52, 0, 0). A constant of the camera model, not read from the scene: the training
# clouds stay the same bit for bit (test_grasping checks it against the scene).
STEREO_EYE_OFFSET = np.array([0.23, 0.0, 1.0])
CLOUD_NOISE = 0.0003  # m, the stereo camera's noise at 1 m (grasping_table.yaml: 0.2 mm + 0.4 mm/m^2 z^2)


def visible_cloud(model, pose=None, eye=None, voxel=0.005, noise=0.0, rng=None, spacing=0.001):
    """The object's cloud as a camera sees it: placed by `pose` (4x4, default identity), seen
    from `eye` (default: like the scene's stereo camera, 1 m above and 0.23 m in front), down-sampled
    by a voxel grid and disturbed by Gaussian noise of standard deviation `noise` (m)."""
    rng = np.random.default_rng(0) if rng is None else rng
    pose = np.eye(4) if pose is None else np.asarray(pose, dtype=float)
    pts = transform_points(pose, surface_samples(model, spacing, rng))
    eye = pose[:3, 3] + STEREO_EYE_OFFSET if eye is None else np.asarray(eye, dtype=float)
    seen = visible_points(pts, eye)
    cloud = voxel_grid(seen, voxel) if voxel else seen
    if noise:
        cloud = cloud + rng.normal(0.0, noise, cloud.shape)
    return cloud


@dataclass
class PlacedObject:
    """An object on the table: its model, its pose (4x4, the object frame in base_link) and the
    cloud the camera sees of it (base_link)."""
    model: ObjectModel
    pose: np.ndarray
    cloud: np.ndarray

    @property
    def category(self):
        return self.model.category

    @property
    def name(self):
        return self.model.name

    def grasps(self):
        """The object's own grasps in base_link."""
        R, p = self.pose[:3, :3], self.pose[:3, 3]
        return [Grasp(g.name, R @ g.position + p, R @ g.rotation) for g in self.model.grasps]


def placed_test_set(count=20, seed=8, indices=None, noise=CLOUD_NOISE):
    """The test set on the table: each object at a random heading and place in front of the robot
    (x 0.45-0.6 m, y +-0.1 m), seen from the stereo camera's position. Each object's placement and
    noise have their own seed, so `indices` (which of the `count` per category) picks the same
    objects, placed the same, as the whole set holds."""
    out = []
    for c, category in enumerate(CATEGORIES):
        for k, model in enumerate(test_objects(category, count, seed)):
            if indices is not None and k not in indices:
                continue
            rng = np.random.default_rng([seed, c, k, 1])
            pose = table_pose(rng.uniform(0, 2 * np.pi), [rng.uniform(0.45, 0.6), rng.uniform(-0.1, 0.1), 0.0])
            out.append(PlacedObject(model, pose, visible_cloud(model, pose, noise=noise, rng=rng)))
    return out


# --------------------------------------------------------------------------------------------
# Files


def write_obj(model, path):
    """The model as a Wavefront OBJ in the subset sim_bridge reads (module docstring)."""
    path = Path(path)
    lines = [f"# {path.name}: {model.category} '{model.name}', generated by workcell.grasping.objects.",
             "# Metres, z up, resting on z = 0. One closed convex part per 'o' group, faces counter-clockwise",
             "# seen from outside; the object is the union of its parts."]
    offset = 1
    for k, part in enumerate(model.parts):
        lines.append(f"o part{k}")
        lines.extend(f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in part.vertices)
        lines.extend(f"f {a + offset} {b + offset} {c + offset}" for a, b, c in part.triangles)
        offset += len(part.vertices)
    write_atomically(path, "\n".join(lines) + "\n")


def grasp_record(g):
    return {"name": g.name, "position": [round(float(x), 6) for x in g.position],
            "rotation": [[round(float(x), 9) for x in row] for row in g.rotation]}


def object_record(model, file):
    lo, hi = model.bounds()
    params = {k: (round(v, 6) if isinstance(v, float) else v) for k, v in model.parameters.items()}
    return {"name": model.name, "category": model.category, "file": file, "parameters": params,
            "size": [round(float(x), 4) for x in hi - lo], "grasps": [grasp_record(g) for g in model.grasps]}


def write_set(out_dir, count=20, seed=8):
    """The source objects and the test set as OBJ files plus the manifest objects.yaml."""
    out = Path(out_dir)
    (out / "source").mkdir(parents=True, exist_ok=True)
    (out / "test").mkdir(parents=True, exist_ok=True)
    manifest = {"seed": seed, "count_per_category": count, "units": "m", "source": [], "test": []}
    for category in CATEGORIES:
        model = source_object(category)
        write_obj(model, out / "source" / f"{category}.obj")
        manifest["source"].append(object_record(model, f"source/{category}.obj"))
        for model in test_objects(category, count, seed):
            write_obj(model, out / "test" / f"{model.name}.obj")
            manifest["test"].append(object_record(model, f"test/{model.name}.obj"))
    write_atomically(out / "objects.yaml",
        "# Procedural objects of the six categories of thesis Fig. 6.5 (workcell.grasping.objects).\n"
        + yaml.safe_dump(manifest, sort_keys=False, default_flow_style=None, width=120))
    return manifest
