"""workcell.grasping.templates: grasp templates and the template library (thesis 6.3, Fig. 6.1b).

A grasp template is one source object's point cloud plus the grasps demonstrated on it, in the same
frame, optionally with more views of the same object turned into that frame; the library holds one
per category and is a YAML file read strictly through workcell.config. The grasps, the file format
and why views exist: docs/grasping.md, section 2.

    python -m workcell.grasping.templates --out templates.yaml   # the default library
"""
import math
from dataclasses import dataclass, field

import numpy as np
import yaml

from workcell import config
from workcell.files import write_atomically

from . import objects
from .objects import Grasp

FORMAT = "workcell-grasp-templates 1"
TOOL_OFFSET = objects.PAD_HALF_LENGTH  # the tcp (fingertips) lies this far beyond the pad centre
CLOUD_NOISE = objects.CLOUD_NOISE


class TemplateError(config.ConfigError):
    """A template or a library file that cannot be used; the text names the file, line and field."""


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
        write_atomically(path, dump_library(self))

    @staticmethod
    def load(path):
        return parse_library(config.read_text(path, TemplateError), str(path))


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


def parse_library(text, source="<string>"):
    """The library in a YAML text (`source` names it in errors), read strictly: every error is
    `file:line: field 'templates[2].grasps[0].rpy_deg': what`, and an unknown field is refused."""
    try:
        return _read_library(config.from_text(text, source))
    except config.ConfigError as e:
        raise TemplateError(str(e)) from None


def _read_library(root):
    if root.text("format") != FORMAT:
        root.fail("format", f"expected '{FORMAT}', got '{root.text('format')}'")
    root.choice("units", ("m",), "m")
    entries = root.sections("templates")
    if not entries:
        root.fail("templates", "expected a non-empty list of templates")
    library = TemplateLibrary()
    for entry in entries:
        category = entry.text("category")
        if category in library.templates:
            entry.fail("category", f"'{category}' appears twice")
        grasps = entry.sections("grasps")
        if not grasps:
            entry.fail("grasps", "no grasps; a template needs at least one demonstrated grasp")
        parsed = [_read_grasp(g) for g in grasps]
        points = _read_cloud(entry, "cloud", entry.raw("cloud"), entry.line_of("cloud"))
        views = entry.raw("views", [])
        if not isinstance(views, list):
            entry.fail("views", "expected a list of clouds")
        views = [_read_cloud(entry, f"views[{i}]", v, getattr(v, "line", 0) or entry.line_of("views"))
                 for i, v in enumerate(views)]
        description = entry.raw("description", "")
        if not isinstance(description, str):
            entry.fail("description", f"must be text, got {description!r}")
        library.templates[category] = GraspTemplate(category, points, parsed, description, views)
    root.finish()
    return library


def _read_cloud(section, field, cloud, line):
    """A cloud: a list of at least 3 rows [x, y, z] of finite numbers; errors name `field` of
    `section` at `line`, and the point's own line."""
    def fail(what):
        section.fail(field, what, line=line)

    if not isinstance(cloud, list) or len(cloud) < 3:
        fail("expected a list of at least 3 points [x, y, z]")
    for i, p in enumerate(cloud):
        if not isinstance(p, list) or len(p) != 3 or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in p):
            fail(f"point {i} (line {getattr(p, 'line', '?')}) must be 3 finite numbers [x, y, z], got {p!r}")
    return np.array(cloud, dtype=float)


def _read_grasp(g):
    name = g.text("name")
    position = np.array(g.numbers("position", 3))
    if g.has("rpy_deg") == g.has("rotation"):
        g.fail(None, "give the orientation as one of 'rpy_deg' or 'rotation'")
    if g.has("rpy_deg"):
        return Grasp(name, position, rpy_matrix(*np.radians(g.numbers("rpy_deg", 3))))
    rows = g.raw("rotation")
    if not isinstance(rows, list) or len(rows) != 3 or not all(
            isinstance(row, list) and len(row) == 3 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in row)
            for row in rows):
        g.fail("rotation", f"expected 3 rows of 3 finite numbers, got {rows!r}")
    try:
        R = check_rotation(np.array(rows, dtype=float), "rotation")
    except TemplateError as e:
        g.fail("rotation", str(e).removeprefix("rotation: "))
    return Grasp(name, position, R)
