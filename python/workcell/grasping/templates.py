"""workcell.grasping.templates: grasp templates and the template library (thesis 6.3, Fig. 6.1b).

A grasp template is one source object's point cloud X plus the grasps g_i = (t_i, R_i)
demonstrated on it, in the same frame. The library holds one template per category; the grasps
of the shipped library are the source objects' own grasps of workcell.grasping.objects, written
by hand per family (rim pinches of a cup, across a pliers handle, across a wrench's handle and
heads, on the plugs and the middle of a cable, across the links of a toy arm, on the torso, head
and limbs of a toy figure), 3-5 per category, each a good grasp of that object: a pad-width
contact on both sides inside the 48 mm stroke, near the object's middle where it can be.

Grasp frames (objects.Grasp): columns x (pad width), y (the grasp axis, along which the fingers
close) and z (the approach), the axes of the tool frame `tcp`; the centre t is the midpoint of the
pads. `tcp_pose(grasp)` gives the tool pose that puts the pad centres there.

File format: YAML, one file per library, because the grasps are written and checked by people —
taught poses read back, edited, reviewed in a diff — like the scene files, and the same strict
reading (every field checked, errors as `file: templates[2].grasps[0].rpy_deg: ...`). The cloud
goes in the same file as rows of three numbers at 0.01 mm, far below the 5 mm voxel grid and the
camera's noise, so one self-describing text file holds a template; it loads in tens of
milliseconds with libyaml. (npz would store the cloud exactly and more compactly, but the poses
would then be unreadable without a tool, and a library is small: six clouds of a few hundred
points.)

    format: workcell-grasp-templates 1
    units: m
    templates:
      - category: cup
        description: ...
        grasps:
          - {name: rim_left, position: [x, y, z], rpy_deg: [roll, pitch, yaw]}
        cloud: [[x, y, z], ...]
        views:                       # optional: more clouds of the same object, same frame
          - [[x, y, z], ...]

Views: a camera sees one side of an object, and which side depends on the object's heading; a
template seen at one heading fits an object seen at another worse than its own kind would (a cable
adapter's seen side matched a wrench better). A template may therefore carry more clouds of the
same source object, seen at other headings and moved back into the template's frame, so the one
set of grasps serves them all; classification takes the view that fits best (workcell.grasping.
classify) and the transfer goes through that view's registration.

rpy_deg is the scene files' convention, R = Rz(yaw) Ry(pitch) Rx(roll) (docs/scenes.md);
`rotation: [[...], [...], [...]]` (a 3 x 3 rotation matrix) is accepted instead.

    python -m workcell.grasping.templates --out templates.yaml   # the default library
"""
import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from . import objects
from .objects import Grasp

FORMAT = "workcell-grasp-templates 1"
TOOL_OFFSET = objects.PAD_HALF_LENGTH  # the tcp (fingertips) lies this far beyond the pad centre
CLOUD_NOISE = objects.CLOUD_NOISE


class TemplateError(ValueError):
    """A template or a library file that cannot be used; the text names the file and field."""


def tcp_pose(grasp):
    """4x4 pose of the tool frame `tcp` for a grasp: its axes, origin TOOL_OFFSET along the approach
    beyond the centre (the pads then straddle the centre)."""
    T = np.eye(4)
    T[:3, :3] = grasp.rotation
    T[:3, 3] = grasp.position + TOOL_OFFSET * grasp.rotation[:, 2]
    return T


def rpy_matrix(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll), the URDF and scene-file convention."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_rpy(R):
    """The (roll, pitch, yaw) of rpy_matrix; at pitch = +-90 degrees roll takes the whole turn."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-9:
        return math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def check_rotation(R, where):
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise TemplateError(f"{where}: expected a finite 3 x 3 rotation")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise TemplateError(f"{where}: not a rotation (orthonormal with determinant +1)")
    return R


@dataclass
class GraspTemplate:
    """A source object's cloud and the grasps demonstrated on it, in one frame."""
    category: str
    cloud: np.ndarray
    grasps: list
    description: str = ""
    views: list = field(default_factory=list)  # more clouds of the object, in the cloud's frame

    def __post_init__(self):
        where = f"template '{self.category}'"
        self.cloud = self._checked_cloud(self.cloud, f"{where}: the cloud")
        self.views = [self._checked_cloud(v, f"{where}: view {i}") for i, v in enumerate(self.views or [])]
        if len(self.grasps) == 0:
            raise TemplateError(f"{where}: no grasps; a template needs at least one demonstrated grasp")
        for i, g in enumerate(self.grasps):
            if np.shape(g.position) != (3,) or not np.isfinite(g.position).all():
                raise TemplateError(f"{where}: grasp {i} ({g.name}): the position must be 3 finite numbers")
            check_rotation(g.rotation, f"{where}: grasp {i} ({g.name})")

    @staticmethod
    def _checked_cloud(points, what):
        cloud = np.asarray(points, dtype=float)
        if cloud.ndim != 2 or cloud.shape[1] != 3 or len(cloud) < 3:
            raise TemplateError(f"{what} must be at least 3 points of shape (n, 3), got {cloud.shape}")
        if not np.isfinite(cloud).all():
            raise TemplateError(f"{what} has non-finite points")
        return cloud

    @property
    def clouds(self):
        """The template's cloud and then its views."""
        return [self.cloud] + self.views


@dataclass
class TemplateLibrary:
    templates: dict = field(default_factory=dict)  # category -> GraspTemplate

    @property
    def categories(self):
        return list(self.templates)

    def __getitem__(self, category):
        try:
            return self.templates[category]
        except KeyError:
            raise TemplateError(f"no template for category '{category}' (the library has: "
                                f"{', '.join(self.templates) or 'none'})") from None

    def __len__(self):
        return len(self.templates)

    def save(self, path):
        Path(path).write_text(dump_library(self))

    @staticmethod
    def load(path):
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as e:
            raise TemplateError(f"{path}: cannot read the template library ({e.strerror})") from None
        return parse_library(text, str(path))


def default_library(noise=CLOUD_NOISE, seed=0):
    """The library of the six source objects of workcell.grasping.objects: each seen as by the
    scene's stereo camera (5 mm voxels), with the object's own grasps."""
    rng = np.random.default_rng(seed)
    library = TemplateLibrary()
    for category in objects.CATEGORIES:
        model = objects.source_object(category)
        cloud = objects.visible_cloud(model, noise=noise, rng=rng)
        library.templates[category] = GraspTemplate(
            category, cloud, list(model.grasps),
            f"procedural source object {model.name}, seen from the stereo camera's position, 5 mm voxels")
    return library


# --------------------------------------------------------------------------------------------
# YAML


def _grasp_entry(g):
    roll, pitch, yaw = matrix_rpy(g.rotation)
    return {"name": g.name, "position": [round(float(x), 6) for x in g.position],
            "rpy_deg": [round(math.degrees(a), 6) for a in (roll, pitch, yaw)]}


def dump_library(library):
    class Flow(list):
        pass

    class Dumper(yaml.SafeDumper):
        pass

    Dumper.add_representer(Flow, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))
    entries = []
    def rows(cloud):
        return [Flow([round(float(x), 5) for x in p]) for p in cloud]

    for t in library.templates.values():
        entry = {
            "category": t.category,
            "description": t.description,
            "grasps": [{k: Flow(v) if isinstance(v, list) else v for k, v in _grasp_entry(g).items()} for g in t.grasps],
            "cloud": rows(t.cloud),
        }
        if t.views:
            entry["views"] = [rows(v) for v in t.views]
        entries.append(entry)
    header = ("# Grasp template library (workcell.grasping.templates): per category a source cloud and the\n"
              "# grasps demonstrated on it. Metres; rpy_deg as in the scene files, R = Rz(yaw) Ry(pitch) Rx(roll).\n")
    return header + yaml.dump({"format": FORMAT, "units": "m", "templates": entries}, Dumper=Dumper,
                              sort_keys=False, width=120)


class _Reader:
    """Strict field access with `file: a.b[2].c: problem` messages."""

    def __init__(self, source):
        self.source = source

    def fail(self, where, problem):
        raise TemplateError(f"{self.source}: {where}: {problem}" if where else f"{self.source}: {problem}")

    def mapping(self, value, where, required, optional=()):
        if not isinstance(value, dict):
            self.fail(where, f"expected a mapping, got {type(value).__name__}")
        for key in value:
            if key not in required and key not in optional:
                self.fail(f"{where}.{key}" if where else key, "unknown field")
        for key in required:
            if key not in value:
                self.fail(where, f"missing field '{key}'")
        return value

    def numbers(self, value, where, count):
        if not isinstance(value, list) or len(value) != count or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            self.fail(where, f"expected a list of {count} numbers")
        out = np.array(value, dtype=float)
        if not np.isfinite(out).all():
            self.fail(where, "not finite")
        return out


def parse_library(text, source="<string>"):
    r = _Reader(source)
    try:
        data = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as e:
        raise TemplateError(f"{source}: malformed YAML: {str(e).splitlines()[0]}") from None
    r.mapping(data, "", ("format", "templates"), ("units",))
    if data["format"] != FORMAT:
        r.fail("format", f"'{data['format']}', expected '{FORMAT}'")
    if data.get("units", "m") != "m":
        r.fail("units", f"'{data['units']}', expected 'm'")
    if not isinstance(data["templates"], list) or not data["templates"]:
        r.fail("templates", "expected a non-empty list of templates")
    library = TemplateLibrary()
    for k, entry in enumerate(data["templates"]):
        where = f"templates[{k}]"
        r.mapping(entry, where, ("category", "grasps", "cloud"), ("description", "views"))
        category = entry["category"]
        if not isinstance(category, str) or not category:
            r.fail(f"{where}.category", "expected a non-empty name")
        if category in library.templates:
            r.fail(f"{where}.category", f"'{category}' appears twice")
        grasps = entry["grasps"]
        if not isinstance(grasps, list) or not grasps:
            r.fail(f"{where}.grasps", "no grasps; a template needs at least one demonstrated grasp")
        parsed = [_parse_grasp(r, g, f"{where}.grasps[{i}]") for i, g in enumerate(grasps)]
        points = _parse_cloud(r, entry["cloud"], f"{where}.cloud")
        views = entry.get("views", [])
        if not isinstance(views, list):
            r.fail(f"{where}.views", "expected a list of clouds")
        views = [_parse_cloud(r, v, f"{where}.views[{i}]") for i, v in enumerate(views)]
        library.templates[category] = GraspTemplate(category, points, parsed, str(entry.get("description", "")), views)
    return library


def _parse_cloud(r, cloud, where):
    if not isinstance(cloud, list) or len(cloud) < 3:
        r.fail(where, "expected a list of at least 3 points [x, y, z]")
    return np.array([r.numbers(p, f"{where}[{i}]", 3) for i, p in enumerate(cloud)])


def _parse_grasp(r, g, where):
    r.mapping(g, where, ("name", "position"), ("rpy_deg", "rotation"))
    if ("rpy_deg" in g) == ("rotation" in g):
        r.fail(where, "give the orientation as one of 'rpy_deg' or 'rotation'")
    position = r.numbers(g["position"], f"{where}.position", 3)
    if "rpy_deg" in g:
        R = rpy_matrix(*np.radians(r.numbers(g["rpy_deg"], f"{where}.rpy_deg", 3)))
    else:
        rows = g["rotation"]
        if not isinstance(rows, list) or len(rows) != 3:
            r.fail(f"{where}.rotation", "expected 3 rows of 3 numbers")
        R = np.array([r.numbers(row, f"{where}.rotation[{i}]", 3) for i, row in enumerate(rows)])
        try:
            R = check_rotation(R, f"{r.source}: {where}.rotation")
        except TemplateError as e:
            raise TemplateError(str(e)) from None
    return Grasp(str(g["name"]), position, R)


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m workcell.grasping.templates",
        description="Write the default grasp template library (the six procedural source objects with their "
                    "grasps), or check a library file.")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--out", help="write the default library to this YAML file")
    group.add_argument("--check", help="read a library file and list its templates")
    args = parser.parse_args(argv)
    try:
        if args.out:
            default_library().save(args.out)
            print(f"wrote {args.out}")
        else:
            library = TemplateLibrary.load(args.check)
            for t in library.templates.values():
                print(f"{t.category}: {len(t.cloud)} points, grasps {', '.join(g.name for g in t.grasps)}")
    except (TemplateError, OSError) as e:
        print(f"templates: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
