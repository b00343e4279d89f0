"""workcell.scene: one place where Python tools read and write emulator scenes (docs/scenes.md).

`load(path)` reads a scene through sim_bridge's own loader (the binding workcell._scene), so a
tool sees exactly what the emulator would: the same checks, the same poses. `Variant(path)` edits
a copy of a scene (initial joints, objects, cameras, moved bodies) and `write(out)` checks the copy
with the same loader, instead of editing YAML text by hand.

Poses are 4x4 numpy arrays of a frame in the world; base_link is `scene.robot.base_pose` in it.
This module is for the tools that set up and judge trials; processes under test take what they
may know from the bus (FRAMES) and their own configuration, never from the emulator's scene.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Optional, Union

import numpy as np
import yaml

from workcell import config, paths
from workcell.pinhole import Intrinsics
from workcell.files import write_atomically

try:
    from workcell import _scene
except ImportError as _error:  # pragma: no cover - a build without the binding
    _scene = None
    _IMPORT_ERROR = _error

PathLike = Union[str, os.PathLike]


class SceneError(ValueError):
    """A scene file that cannot be read or a variant that cannot be made; names file and field."""


# ---- what a scene holds --------------------------------------------------------------------------

@dataclass(frozen=True)
class Shape:
    kind: str                   # box, sphere, cylinder, capsule, plane, mesh, hole
    half_extents: np.ndarray    # box (m)
    radius: float               # sphere, cylinder, capsule; hole: the bore's (m)
    half_length: float          # cylinder, capsule: along the shape's z (m)
    mesh_file: str              # mesh: the resolved OBJ path ("" otherwise)
    # hole: a block with a bore (the peg-hole task's), its frame at the entrance centre, z out of
    # the hole; the block fills outer_radius about z from -height to 0, less the bore of `radius`
    # from -depth up and a 45-degree chamfer round the entrance (sim_bridge's ShapeKind::kHole).
    # 0 for the other kinds.
    depth: float = 0.0          # hole: the bore's depth (m)
    outer_radius: float = 0.0   # hole: the block's radius (m)
    height: float = 0.0         # hole: the block's height (m)
    chamfer: float = 0.0        # hole: the entrance's chamfer (m; 0 a sharp edge)

    @property
    def diameter(self) -> float:
        """hole: the bore's diameter; sphere, cylinder, capsule: the shape's."""
        return 2.0 * self.radius


@dataclass(frozen=True)
class Body:
    name: str
    shape: Shape
    pose: np.ndarray            # body frame in the world
    movable: bool
    mass: float
    friction: float
    color: np.ndarray
    obstacle: bool              # published by sim_bridge on OBSTACLES as known geometry


@dataclass(frozen=True)
class Camera:
    name: str                   # channel prefix: NAME_RGB, NAME_DEPTH, NAME_POINTS
    kind: str                   # kinect or stereo
    pose: np.ndarray            # optical frame (x right, y down, z forward) in the world
    intrinsics: Intrinsics
    rate_hz: float


@dataclass(frozen=True)
class Robot:
    base_pose: np.ndarray       # base_link in the world
    initial_joints: np.ndarray  # rad
    tool_frame: str
    urdf: str
    drivetrain: str
    collision: str
    # "" for the robot of a single-robot scene; else its name in a cell of several (`robots:`),
    # whose upper case prefixes its channels and lower case its frames (workcell.channels).
    name: str = ""


@dataclass(frozen=True)
class PegHole:
    """The hole of a peg-hole task: `pose` has its origin at the entrance centre, z out of the hole."""
    pose: np.ndarray
    diameter: float
    depth: float

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def axis_xy(self) -> np.ndarray:
        return self.pose[:2, 3].copy()

    @property
    def entrance_z(self) -> float:
        return float(self.pose[2, 3])

    @property
    def bottom_z(self) -> float:
        """z of the bottom for an upright hole (the entrance minus the depth along the axis)."""
        return float((self.pose[:3, 3] - self.depth * self.pose[:3, 2])[2])


@dataclass(frozen=True)
class Peg:
    """The robot's payload when it is a cylinder (the peg), in the tool frame."""
    diameter: float
    length: float
    pose_in_tool: np.ndarray    # the cylinder's centre frame, its axis along z
    tip_in_tool: np.ndarray     # the end along the cylinder's +z

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter


@dataclass(frozen=True)
class Scene:
    file: str
    name: str
    description: str
    has_robot: bool
    robot: Robot                # the first (or only) robot
    bodies: tuple
    cameras: tuple
    peg_hole: Optional[PegHole]
    peg: Optional[Peg]
    payload_mass: float
    ft_sensor_frame: str
    raw: dict                   # everything the binding returned (hdd, payload, gripper, ...)
    robots: tuple = ()          # every robot of the cell, in the file's order (one for a single-robot scene)

    def robot_named(self, name: str) -> Robot:
        """The robot called `name` ("" in a single-robot scene); SceneError naming the others."""
        for r in self.robots:
            if r.name == name:
                return r
        raise SceneError(f"{self.file}: no robot named {name!r} (the scene has "
                         f"{', '.join(repr(r.name) for r in self.robots) or 'none'})")

    def body(self, name: str) -> Body:
        return self._named(self.bodies, name, "object")

    def camera(self, name: str) -> Camera:
        return self._named(self.cameras, name, "camera")

    def hole_block(self) -> Body:
        """The object whose shape is a hole (the peg-hole task's block); SceneError when the scene
        has none or more than one."""
        blocks = [b for b in self.bodies if b.shape.kind == "hole"]
        if not blocks:
            raise SceneError(f"{self.file}: no object with a hole shape (a peg-hole task has one hole block)")
        if len(blocks) > 1:
            raise SceneError(f"{self.file}: {len(blocks)} objects with a hole shape ({', '.join(b.name for b in blocks)}); "
                             "a peg-hole task has one hole block")
        return blocks[0]

    def _named(self, items, name, what):
        for item in items:
            if item.name == name:
                return item
        raise SceneError(f"{self.file}: no {what} named {name!r} (the scene has "
                         f"{', '.join(i.name for i in items) or 'none'})")

    def in_base(self, pose_in_world) -> np.ndarray:
        """A world pose in base_link."""
        return np.linalg.inv(self.robot.base_pose) @ np.asarray(pose_in_world, dtype=float)

    def camera_pose(self, name: str, frame: str = "base_link") -> np.ndarray:
        """The optical frame of camera `name` in base_link (or the world with frame="world")."""
        pose = self.camera(name).pose
        if frame == "world":
            return pose.copy()
        if frame != "base_link":
            raise ValueError(f"frame must be base_link or world, not {frame!r}")
        return self.in_base(pose)


def _shape(d) -> Shape:
    return Shape(d["kind"], np.asarray(d["half_extents"], dtype=float), float(d["radius"]),
                 float(d["half_length"]), d["mesh_file"], float(d.get("depth", 0.0)),
                 float(d.get("outer_radius", 0.0)), float(d.get("height", 0.0)), float(d.get("chamfer", 0.0)))


def load(path: PathLike) -> Scene:
    """The scene file at `path` (or a shipped scene's name) as sim_bridge reads it; SceneError."""
    if _scene is None:
        raise paths.NotBuiltError(f"workcell._scene is not built ({_IMPORT_ERROR}): "
                                  "run tools/workcell build")
    file = paths.scene(str(path))
    if file.is_dir():  # the C++ reader's stream fails on a folder with a message naming no file
        raise SceneError(f"{file}: cannot read the scene file: Is a directory")
    try:
        d = _scene.load(str(file))
    except _scene.SceneError as error:
        raise SceneError(str(error)) from None
    except UnicodeDecodeError:
        # yaml-cpp takes any bytes, but its strings reach Python as str: a file that is not UTF-8
        # text is refused naming the byte (read_text raises), not as an error of some field.
        config.read_text(file, SceneError)
        raise SceneError(f"{file}: a text field is not UTF-8") from None
    robot = d["robot"]

    def robot_of(r, name=""):
        return Robot(np.asarray(r["base_pose"], dtype=float), np.asarray(r["initial_joints"], dtype=float),
                     r["tool_frame"], r["urdf"], r["drivetrain"], r["collision"], name)

    payload = d["payload"]
    peg = None
    if payload["shape"] is not None and payload["shape"]["kind"] == "cylinder":
        s = payload["shape"]
        pose = np.asarray(payload["shape_pose"], dtype=float)
        tip = pose[:3, 3] + s["half_length"] * pose[:3, 2]
        peg = Peg(2.0 * s["radius"], 2.0 * s["half_length"], pose, tip)
    hole = d["peg_hole"]
    return Scene(
        file=d["file"], name=d["name"], description=d["description"], has_robot=d["has_robot"],
        robot=robot_of(robot, d["robots"][0]["name"] if d["robots"] else ""),
        robots=tuple(robot_of(r, r["name"]) for r in d["robots"]),
        bodies=tuple(Body(o["name"], _shape(o["shape"]), np.asarray(o["pose"], dtype=float),
                          o["movable"], o["mass"], o["friction"], np.asarray(o["color"]),
                          o["obstacle"]) for o in d["objects"]),
        cameras=tuple(Camera(c["name"], c["kind"], np.asarray(c["pose"], dtype=float),
                             Intrinsics(c["width"], c["height"], c["fx"], c["fy"], c["cx"], c["cy"]),
                             c["rate_hz"]) for c in d["cameras"]),
        peg_hole=None if hole is None else PegHole(np.asarray(hole["pose"], dtype=float),
                                                   hole["diameter"], hole["depth"]),
        peg=peg if d["has_robot"] else None,
        payload_mass=payload["mass"], ft_sensor_frame=d["ft_sensor"]["frame"], raw=d)


def cylinder_hole_contacts(radius: float, half_length: float, pose_in_block, hole: Shape,
                           reach: float = 0.0) -> list:
    """The emulator's own exact contacts (sim_bridge/src/cylinder_contact.hpp) of a cylinder of
    `radius` and `half_length` about its frame's z, placed at `pose_in_block` (4x4, in the hole
    block's frame), with the hole block `hole` (a Shape of kind "hole"): a list of dicts of
    distance (m, negative = overlap), point (on the cylinder), normal (pushing the cylinder),
    feature (0, 1 the cylinder's +z and -z rims; 2 the bore's entrance edge; 3 the chamfer's top
    edge; 4 the block's outer top edge), for every contact nearer than `reach` (m)."""
    if _scene is None:
        raise paths.NotBuiltError(f"workcell._scene is not built ({_IMPORT_ERROR}): run tools/workcell build")
    if hole.kind != "hole":
        raise ValueError(f"the shape is a {hole.kind}, not a hole")
    return _scene.cylinder_hole_contacts(float(radius), float(half_length), np.asarray(pose_in_block, dtype=float),
                                         hole.radius, hole.depth, hole.outer_radius, hole.height, float(reach),
                                         hole.chamfer)


# ---- writing variants ----------------------------------------------------------------------------

def matrix_rpy(R) -> list:
    """URDF roll, pitch, yaw (rad) of a rotation, R = Rz(yaw) Ry(pitch) Rx(roll), as scenes take."""
    R = np.asarray(R, dtype=float)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:   # gimbal lock: put it all in yaw
        return [0.0, pitch, math.atan2(-R[0, 1], R[1, 1])]
    return [math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])]


def pose_entry(pose) -> dict:
    """A scene file's pose entry {position, rpy} for a 4x4 pose."""
    pose = np.asarray(pose, dtype=float)
    return {"position": [float(x) for x in pose[:3, 3]],
            "rpy": [float(a) for a in matrix_rpy(pose[:3, :3])]}


# Fields of a scene that hold file paths, relative to the scene file's folder (docs/scenes.md).
_ROBOT_FILES = ("urdf", "drivetrain", "collision")


class Variant:
    """A copy of a scene file's content to edit and write (docs/scenes.md, "Variants").

        v = Variant("peg_hole")
        v.set_initial_joints(q)
        v.keep_objects(["table"])            # or a predicate on the object's entry
        v.move_objects(lambda o: o["name"].startswith("hole_"), T, peg_hole=True)
        v.write(trial_dir / "scene.yaml")   # checked by the loader; relative paths still resolve

    The entries are the file's own YAML data (dicts and lists; anchors expanded), in `data`.
    """

    def __init__(self, path: PathLike):
        self.source = paths.scene(str(path))
        try:
            text = Path(self.source).read_text(encoding="utf-8")
            data = yaml.safe_load(text)
        except OSError as error:
            raise SceneError(f"{self.source}: cannot read the scene ({error.strerror})") from None
        except yaml.YAMLError as error:
            raise SceneError(f"{self.source}: malformed YAML ({error})") from None
        if not isinstance(data, dict):
            raise SceneError(f"{self.source}: the top level must be a mapping")
        # A plain tree: anchors and aliases of the file become independent copies, so editing one
        # object's entry never changes another that shared it.
        self.data = json.loads(json.dumps(data))
        self._added = []   # entries of add_object: their paths are relative to the written file

    @property
    def name(self) -> str:
        return self.data.get("name", Path(self.source).stem)

    @name.setter
    def name(self, value: str):
        self.data["name"] = str(value)

    def set_initial_joints(self, joints) -> "Variant":
        robot = self.data.get("robot")
        if not isinstance(robot, dict):
            raise SceneError(f"{self.source}: the scene has no robot to set joints of")
        q = [float(x) for x in joints]
        if len(q) != 6 or not all(math.isfinite(x) for x in q):
            raise SceneError(f"initial joints must be 6 finite numbers, got {joints!r}")
        robot["initial_joints"] = q
        return self

    def objects(self) -> list:
        return self.data.setdefault("objects", [])

    def keep_objects(self, keep: Union[Iterable[str], Callable[[dict], bool]]) -> "Variant":
        """Only the objects named in `keep` (or for whose entry keep(entry) is true)."""
        test = keep if callable(keep) else (lambda o, names=set(keep): o.get("name") in names)
        self.data["objects"] = [o for o in self.objects() if test(o)]
        return self

    def add_object(self, name: str, shape: dict, pose=None, **fields) -> "Variant":
        """An object entry: `shape` as in a scene file ({"box": {"size": [...]}}, {"mesh": "x.obj"}),
        `pose` 4x4 in the world (or an entry dict), other fields (movable, mass, color, ...) as given.
        A mesh path relative to the written file's folder, or absolute."""
        entry = {"name": name, "shape": shape}
        if pose is not None:
            entry["pose"] = pose if isinstance(pose, dict) else pose_entry(pose)
        entry.update(fields)
        entry = json.loads(json.dumps(entry))
        self.objects().append(entry)
        self._added.append(entry)
        return self

    def move_objects(self, which: Union[Iterable[str], Callable[[dict], bool]], transform,
                     peg_hole: bool = False) -> "Variant":
        """Applies the world transform `transform` (4x4) to the chosen objects' poses (and to the
        peg_hole entry with peg_hole=True): the way to move a hole block and its task frame."""
        test = which if callable(which) else (lambda o, names=set(which): o.get("name") in names)
        T = np.asarray(transform, dtype=float)
        for o in self.objects():
            if test(o):
                o["pose"] = pose_entry(T @ _entry_pose(o.get("pose"), self.source))
        if peg_hole:
            hole = self.data.get("peg_hole")
            if not isinstance(hole, dict):
                raise SceneError(f"{self.source}: the scene has no peg_hole entry to move")
            hole["pose"] = pose_entry(T @ _entry_pose(hole.get("pose"), self.source))
        return self

    def keep_cameras(self, names: Iterable[str], rate_hz: Optional[float] = None) -> "Variant":
        """Only the cameras named; with rate_hz, each of them at that frame rate."""
        names = set(names)
        cameras = [c for c in self.data.get("cameras", []) if c.get("name") in names]
        missing = names - {c.get("name") for c in cameras}
        if missing:
            raise SceneError(f"{self.source}: no camera named {', '.join(sorted(missing))}")
        for c in cameras:
            if rate_hz is not None:
                c["rate_hz"] = float(rate_hz)
        self.data["cameras"] = cameras
        return self

    def write(self, out: PathLike) -> Path:
        """Writes the variant to `out` and reads it back through the loader (SceneError if the
        edit made it invalid). Relative paths of the source are rewritten to resolve from `out`."""
        out = Path(out)
        data = json.loads(json.dumps(self.data))
        source_dir = Path(self.source).resolve().parent
        target_dir = out.resolve().parent
        added = {i for i, o in enumerate(self.objects()) if any(o is a for a in self._added)}

        def moved(p):
            if not isinstance(p, str) or os.path.isabs(p):
                return p
            return os.path.relpath(source_dir / p, target_dir)

        robot = data.get("robot")
        if isinstance(robot, dict):
            for key in _ROBOT_FILES:
                if key in robot:
                    robot[key] = moved(robot[key])
        for i, o in enumerate(data.get("objects", [])):
            if i not in added:
                _move_mesh(o.get("shape"), moved)
        for block, key in (("payload", "shape"), ("hdd", "tool_shape")):
            if isinstance(data.get(block), dict):
                _move_mesh(data[block].get(key), moved)
        write_atomically(out, f"# A variant of {Path(self.source).name} (workcell.scene.Variant).\n"
                         + yaml.safe_dump(data, sort_keys=False))
        load(out)
        return out


def _entry_pose(entry, source) -> np.ndarray:
    """4x4 of a non-camera pose entry {position, rpy | rpy_deg} of a scene file."""
    from workcell.geometry import rpy_matrix
    pose = np.eye(4)
    if entry is None:
        return pose
    if not isinstance(entry, dict) or set(entry) - {"position", "rpy", "rpy_deg"}:
        raise SceneError(f"{source}: a pose to move must be {{position, rpy | rpy_deg}}, got {entry!r}")
    pose[:3, 3] = entry.get("position", [0.0, 0.0, 0.0])
    if "rpy" in entry:
        pose[:3, :3] = rpy_matrix(*entry["rpy"])
    elif "rpy_deg" in entry:
        pose[:3, :3] = rpy_matrix(*np.radians(entry["rpy_deg"]))
    return pose


def _move_mesh(shape, moved):
    if not isinstance(shape, dict) or "mesh" not in shape:
        return
    mesh = shape["mesh"]
    if isinstance(mesh, str):
        shape["mesh"] = moved(mesh)
    elif isinstance(mesh, dict) and "file" in mesh:
        mesh["file"] = moved(mesh["file"])
