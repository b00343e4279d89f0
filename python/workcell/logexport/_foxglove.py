"""workcell.logexport._foxglove: the cell's messages as Foxglove's well-known schemas — what the
3D panel of Foxglove/Lichtblick draws without a plugin.

    point_cloud(data, stamp)           point_cloud_t bytes -> foxglove.PointCloud (read with numpy)
    object_clouds(msg, stamp)          object_cloud_list_t -> one PointCloud, a colour per object
    obstacles(msg, stamp)              obstacle_list_t -> SceneUpdate (spheres, capsules, ...)
    plan_path(msg, robot, stamp)       plan_result_t -> SceneUpdate: the TCP's path (forward kinematics)
    wrench_arrows(msg, stamp)          wrench_t -> SceneUpdate: force and torque arrows at its frame
    robot_frames(q, robot, stamp)      joints -> FrameTransforms: every frame of the robot in base_link
    frame_list(msg, stamp)             frame_list_t -> FrameTransforms (the camera's calibration)
    capsules(robot, stamp)             the robot model's collision capsules, locked to their links
    raw_image(msg, stamp)              image_t / depth_image_t -> RawImage (jpeg, png: CompressedImage),
                                       or None for an encoding Foxglove does not read

`stamp` is a foxglove Timestamp. The colours and scales are the browser view's (docs/view.md), so
both pictures read alike. Every function takes untrusted messages: a count that disagrees with its
array, or a non-finite pose, raises ValueError naming the field.
"""
from __future__ import annotations

import math
import struct
import zlib

import numpy as np
from foxglove.messages import (ArrowPrimitive, Color, CompressedImage, CubePrimitive, CylinderPrimitive, FrameTransform,
                               FrameTransforms, LinePrimitive, LinePrimitiveLineType, PackedElementField,
                               PackedElementFieldNumericType, Point3, PointCloud, Pose, Quaternion, RawImage,
                               SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3)

BASE_FRAME = "base_link"
OBSTACLE_RGBA = (235 / 255, 90 / 255, 40 / 255, 0.5)
PLANE_RGBA = (235 / 255, 90 / 255, 40 / 255, 0.25)
CAPSULE_RGBA = (80 / 255, 160 / 255, 1.0, 0.35)
PLAN_RGBA = (40 / 255, 110 / 255, 1.0, 1.0)
FORCE_RGBA = (220 / 255, 30 / 255, 30 / 255, 1.0)
TORQUE_RGBA = (150 / 255, 40 / 255, 200 / 255, 1.0)
CLOUD_LOW, CLOUD_HIGH = np.array([40, 90, 200]), np.array([230, 230, 240])   # by height, no colours
PALETTE = np.array([(228, 26, 28), (55, 126, 184), (77, 175, 74), (152, 78, 163), (255, 127, 0),
                    (166, 86, 40), (247, 129, 191), (0, 160, 160)], dtype=np.uint8)
FORCE_SCALE = 0.01     # m per N: 10 N is a 0.1 m arrow
TORQUE_SCALE = 0.2     # m per N m
PLANE_SIDE = 1.6       # m: a plane obstacle is drawn as a square this wide
PATH_THICKNESS = 0.004
MAX_ITEMS = 256        # obstacles or objects drawn (lists are untrusted)
# Image encodings Foxglove's RawImage reads, by the names image_t/depth_image_t use.
IMAGE_ENCODINGS = {"rgb8": "rgb8", "rgba8": "rgba8", "bgr8": "bgr8", "bgra8": "bgra8", "mono8": "mono8",
                   "mono16": "mono16", "16UC1": "16UC1", "32FC1": "32FC1", "uint16": "16UC1",
                   "depth16": "16UC1", "z16": "16UC1"}

_CLOUD_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
                         ("blue", "u1"), ("alpha", "u1")])
_CLOUD_FIELDS = None
_I32 = struct.Struct(">i")


def timestamp(ns):
    """A foxglove Timestamp of `ns` nanoseconds."""
    return Timestamp(int(ns // 1_000_000_000), int(ns % 1_000_000_000))


def _color(rgba):
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _pose(position=(0.0, 0.0, 0.0), wxyz=(1.0, 0.0, 0.0, 0.0)):
    return Pose(position=Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
                orientation=Quaternion(w=float(wxyz[0]), x=float(wxyz[1]), y=float(wxyz[2]), z=float(wxyz[3])))


def _matrix_wxyz(R):
    """The unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = (0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s)
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = ((R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s)
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s)
    return q


def _x_to(direction):
    """(w, x, y, z) turning +x onto the unit vector `direction` (an arrow points along its +x):
    the half-way quaternion (1 + x.d, x cross d), normalised; plain floats (numpy's cross costs
    more than the rest of an arrow)."""
    dx, dy, dz = (float(v) for v in direction)
    if dx < -1.0 + 1e-9:
        return (0.0, 0.0, 0.0, 1.0)        # half a turn about z
    w, y, z = 1.0 + dx, -dz, dy
    norm = math.sqrt(w * w + y * y + z * z)
    return (w / norm, 0.0, y / norm, z / norm)


def _finite(values, what):
    values = [float(v) for v in values]
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{what} is not finite: {values}")
    return values


def _checked_pose(pose, what):
    position = _finite(pose.position, f"{what}.position")
    q = _finite(pose.orientation, f"{what}.orientation")
    if len(position) != 3 or len(q) != 4:
        raise ValueError(f"{what}: {len(position)} position and {len(q)} orientation values (3 and 4)")
    norm = math.sqrt(sum(v * v for v in q))
    if not norm > 1e-9:
        raise ValueError(f"{what}.orientation is not a rotation: {q}")
    return position, tuple(v / norm for v in q)


def _cloud_fields():
    global _CLOUD_FIELDS
    if _CLOUD_FIELDS is None:
        f32, u8 = PackedElementFieldNumericType.Float32, PackedElementFieldNumericType.Uint8
        _CLOUD_FIELDS = [PackedElementField(name=name, offset=_CLOUD_DTYPE.fields[name][1],
                                            type=f32 if name in "xyz" else u8) for name in _CLOUD_DTYPE.names]
    return _CLOUD_FIELDS


def _packed_cloud(xyz, rgb, frame, stamp):
    # one row of 16 bytes per point: x y z little-endian float32, then red green blue alpha
    points = np.empty((len(xyz), _CLOUD_DTYPE.itemsize), np.uint8)
    points[:, :12] = np.ascontiguousarray(xyz, dtype="<f4").view(np.uint8).reshape(-1, 12)
    points[:, 12:15] = _height_colors(xyz) if rgb is None else rgb
    points[:, 15] = 255
    return PointCloud(timestamp=stamp, frame_id=frame or BASE_FRAME, pose=_pose(), point_stride=_CLOUD_DTYPE.itemsize,
                      fields=_cloud_fields(), data=points.tobytes())


def _height_colors(xyz):
    """Blue low, white high over the cloud's own z range (the view's colours for a cloud without any)."""
    if not len(xyz):
        return np.zeros((0, 3), np.uint8)
    z = xyz[:, 2].astype(float)
    lo, hi = float(np.nanmin(z)), float(np.nanmax(z))
    s = ((z - lo) / (hi - lo) if hi > lo else np.zeros_like(z))[:, None]
    return (CLOUD_LOW + np.nan_to_num(s) * (CLOUD_HIGH - CLOUD_LOW)).astype(np.uint8)


def read_point_cloud(data):
    """(frame, xyz (N, 3) float32, rgb (N, 3) uint8 or None) of point_cloud_t bytes, read with
    numpy (lcm-gen's decoder builds a Python list per point: 50x slower on a Kinect cloud).
    ValueError naming the field where the bytes and the counts disagree."""
    size, pos = len(data), 24                     # fingerprint, utime, seq
    if size < pos + 4:
        raise ValueError(f"point_cloud_t of {size} bytes ends before its frame")
    (n,) = _I32.unpack_from(data, pos)
    if not 1 <= n <= size - pos - 4:
        raise ValueError(f"point_cloud_t: frame length {n} at byte {pos} ({size} bytes in all)")
    frame = bytes(data[pos + 4:pos + 3 + n]).decode("utf-8", "replace")
    pos += 4 + n
    counts = []
    for what, width in (("num_points", 12), ("num_colors", 3)):
        if size < pos + 4:
            raise ValueError(f"point_cloud_t ends before {what} (byte {pos})")
        (count,) = _I32.unpack_from(data, pos)
        if count < 0 or pos + 4 + count * width > size:
            raise ValueError(f"point_cloud_t: {what} {count} at byte {pos} needs {count * width} bytes, "
                             f"{size - pos - 4} left")
        counts.append((pos + 4, count))
        pos += 4 + count * width
    if pos != size:
        raise ValueError(f"point_cloud_t: {size - pos} bytes after its end")
    (xyz_at, points), (rgb_at, colors) = counts
    xyz = np.frombuffer(data, ">f4", points * 3, xyz_at).reshape(points, 3)
    rgb = np.frombuffer(data, np.uint8, colors * 3, rgb_at).reshape(colors, 3) if colors == points and colors else None
    return frame, xyz, rgb


def point_cloud(data, stamp):
    """foxglove.PointCloud of point_cloud_t bytes (x, y, z float32; red, green, blue, alpha uint8);
    a cloud without colours is coloured by height."""
    frame, xyz, rgb = read_point_cloud(data)
    return _packed_cloud(xyz, rgb, frame, stamp)


def object_clouds(msg, stamp):
    """One foxglove.PointCloud of every object of an object_cloud_list_t, a palette colour per
    object id (the view's)."""
    xyz, rgb = [], []
    for i, o in enumerate(msg.objects[:MAX_ITEMS]):
        points = np.asarray(o.xyz, dtype=np.float32).reshape(-1, 3)
        if len(points) != o.num_points:
            raise ValueError(f"objects[{i}] ({o.id}): num_points {o.num_points}, {len(points)} points")
        xyz.append(points)
        color = PALETTE[zlib.crc32(o.id.encode()) % len(PALETTE)]
        rgb.append(np.broadcast_to(color, (len(points), 3)))
    xyz = np.concatenate(xyz) if xyz else np.zeros((0, 3), np.float32)
    rgb = np.concatenate(rgb) if rgb else np.zeros((0, 3), np.uint8)
    return _packed_cloud(xyz, rgb, msg.frame, stamp)


def _shape_primitives(o, what, rgba):
    """The primitives of one obstacle_t: {"spheres": [...], "cylinders": [...], "cubes": [...]}."""
    position, q = _checked_pose(o.pose, f"{what}.pose")
    r, h = float(o.radius), float(o.half_length)
    color = _color(rgba)
    out = {"spheres": [], "cylinders": [], "cubes": []}
    if o.shape == o.SHAPE_SPHERE:
        out["spheres"].append(SpherePrimitive(pose=_pose(position, q), size=Vector3(x=2 * r, y=2 * r, z=2 * r),
                                              color=color))
    elif o.shape in (o.SHAPE_CAPSULE, o.SHAPE_CYLINDER):
        out["cylinders"].append(CylinderPrimitive(pose=_pose(position, q), size=Vector3(x=2 * r, y=2 * r, z=2 * h),
                                                  bottom_scale=1.0, top_scale=1.0, color=color))
        if o.shape == o.SHAPE_CAPSULE:          # the caps: spheres at the segment's ends (along z)
            R = _rotation(q)
            for sign in (-1.0, 1.0):
                end = np.asarray(position) + sign * h * R[:, 2]
                out["spheres"].append(SpherePrimitive(pose=_pose(end, q), size=Vector3(x=2 * r, y=2 * r, z=2 * r),
                                                      color=color))
    elif o.shape == o.SHAPE_BOX:
        e = _finite(o.half_extents, f"{what}.half_extents")
        out["cubes"].append(CubePrimitive(pose=_pose(position, q), size=Vector3(x=2 * e[0], y=2 * e[1], z=2 * e[2]),
                                          color=color))
    elif o.shape == o.SHAPE_PLANE:              # the free side is +z: the square's top face at z = 0
        R = _rotation(q)
        centre = np.asarray(position) - 0.001 * R[:, 2]
        out["cubes"].append(CubePrimitive(pose=_pose(centre, q), size=Vector3(x=PLANE_SIDE, y=PLANE_SIDE, z=0.002),
                                          color=_color(PLANE_RGBA)))
    else:
        raise ValueError(f"{what}: unknown shape {o.shape}")
    return out


def _rotation(wxyz):
    w, x, y, z = wxyz
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def obstacles(msg, stamp, entity_id="obstacles"):
    """SceneUpdate of an obstacle_list_t: one entity (replaced by the next message) holding every
    obstacle, in the message's frame."""
    if msg.num_obstacles != len(msg.obstacles):
        raise ValueError(f"num_obstacles {msg.num_obstacles}, {len(msg.obstacles)} obstacles")
    parts = {"spheres": [], "cylinders": [], "cubes": []}
    for i, o in enumerate(msg.obstacles[:MAX_ITEMS]):
        for key, items in _shape_primitives(o, f"obstacles[{i}] ({o.id})", OBSTACLE_RGBA).items():
            parts[key] += items
    entity = SceneEntity(timestamp=stamp, frame_id=msg.frame or BASE_FRAME, id=entity_id, **parts)
    return SceneUpdate(entities=[entity])


def tcp_path(positions, num_joints, robot):
    """(K, 3) TCP positions of a row-major flat list of K configurations of `num_joints` joints."""
    q = np.asarray(positions, dtype=float)
    dof = robot.model.dof
    if num_joints != dof or q.size % dof:
        raise ValueError(f"a trajectory of {num_joints} joints and {q.size} values; the robot has {dof} joints")
    q = q.reshape(-1, dof)
    if not np.all(np.isfinite(q)):
        raise ValueError("a trajectory with non-finite joint values")
    return np.array([robot.frame_pose(row, "tcp")[:3, 3] for row in q])


def plan_path(msg, robot, stamp, entity_id="plan"):
    """SceneUpdate of a plan_result_t: the TCP's path through its trajectory's knots (the core's
    forward kinematics), a line strip in base_link — of the arm the plan names (`robot`, a field
    logs of older types lack: left_base_link for "left"); ValueError for a malformed name."""
    from workcell.channels import prefix_of
    name = getattr(msg, "robot", "")
    prefix_of(name)                      # ValueError for a name that is no robot's
    frame = robot_frame(name + "_" if name else "", BASE_FRAME)
    traj = msg.trajectory
    if len(traj.positions) != traj.num_knots:
        raise ValueError(f"trajectory: num_knots {traj.num_knots}, {len(traj.positions)} rows of positions")
    flat = [v for row in traj.positions for v in row]
    points = tcp_path(flat, traj.num_joints, robot) if traj.num_knots else np.zeros((0, 3))
    line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(), thickness=PATH_THICKNESS,
                         scale_invariant=False, points=[Point3(x=p[0], y=p[1], z=p[2]) for p in points],
                         color=_color(PLAN_RGBA))
    entity = SceneEntity(timestamp=stamp, frame_id=frame, id=entity_id, lines=[line] if len(points) > 1 else [])
    return SceneUpdate(entities=[entity])


def _arrow(vector, scale, rgba):
    v = _finite(vector, "vector")
    norm = math.sqrt(sum(x * x for x in v))
    length = scale * norm
    if length < 1e-6:
        return None
    head = min(0.02, 0.5 * length)
    return ArrowPrimitive(pose=_pose((0.0, 0.0, 0.0), _x_to([x / norm for x in v])), shaft_length=length - head,
                          shaft_diameter=0.008, head_length=head, head_diameter=0.02, color=_color(rgba))


def robot_frame(frame_prefix, name):
    """The name of a robot's frame in the export: `name` itself for a single arm (frame_prefix ""),
    "left_ft_sensor" for frame_prefix "left_" (workcell.channels: a prefixed robot's frames carry its
    name; a name that already does is kept)."""
    if not frame_prefix or name.startswith(frame_prefix):
        return name
    return frame_prefix + name


def wrench_arrows(msg, stamp, entity_id="wrench", frame_prefix=""):
    """SceneUpdate of a wrench_t: the force (red, 1 cm per N) and torque (purple, 20 cm per N m)
    as arrows in the sensor's frame (locked to it, so they ride with the robot's frames; with
    `frame_prefix`, that robot's sensor frame)."""
    if len(msg.force) != 3 or len(msg.torque) != 3:
        raise ValueError(f"{len(msg.force)} force and {len(msg.torque)} torque values (3 each)")
    arrows = [a for a in (_arrow(msg.force, FORCE_SCALE, FORCE_RGBA), _arrow(msg.torque, TORQUE_SCALE, TORQUE_RGBA))
              if a is not None]
    entity = SceneEntity(timestamp=stamp, frame_id=robot_frame(frame_prefix, msg.frame or BASE_FRAME), id=entity_id,
                         frame_locked=True, arrows=arrows)
    return SceneUpdate(entities=[entity])


def _transform(parent, child, T, stamp):
    q = _matrix_wxyz(T[:3, :3])
    return FrameTransform(timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
                          translation=Vector3(x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                          rotation=Quaternion(w=q[0], x=q[1], y=q[2], z=q[3]))


def robot_frames(q, robot, stamp, frames=None, frame_prefix=""):
    """FrameTransforms of the robot at joints `q`: each of its frames (links, flange, tcp,
    ft_sensor, ...) in base_link, from the core's forward kinematics; with `frame_prefix` ("left_")
    the robot's own names (left_tcp in left_base_link)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (robot.model.dof,) or not np.all(np.isfinite(q)):
        raise ValueError(f"joint_position {q.tolist()} ({robot.model.dof} finite values expected)")
    names = frames if frames is not None else [n for n in robot.model.frame_names if n != BASE_FRAME]
    base = robot_frame(frame_prefix, BASE_FRAME)
    return FrameTransforms(transforms=[_transform(base, robot_frame(frame_prefix, n), robot.frame_pose(q, n), stamp)
                                       for n in names])


def frame_list(msg, stamp):
    """FrameTransforms of a frame_list_t (the cell's fixed frames: the camera's calibration)."""
    out = []
    for i, f in enumerate(msg.frames[:MAX_ITEMS]):
        position, q = _checked_pose(f.pose, f"frames[{i}] ({f.child}).pose")
        out.append(FrameTransform(timestamp=stamp, parent_frame_id=f.parent or BASE_FRAME, child_frame_id=f.child,
                                  translation=Vector3(x=position[0], y=position[1], z=position[2]),
                                  rotation=Quaternion(w=q[0], x=q[1], y=q[2], z=q[3])))
    return FrameTransforms(transforms=out)


def capsules(robot, stamp, frame_prefix=""):
    """SceneUpdate of the robot model's collision capsules (the ones the controller's collision
    filter uses): one entity per capsule in its link's frame (that robot's with `frame_prefix`),
    frame-locked, so one message at the start follows the robot for the whole log."""
    entities = []
    color = _color(CAPSULE_RGBA)
    names = robot.model.link_names
    for c in robot.model.capsules:
        a, b = np.asarray(c.a, dtype=float), np.asarray(c.b, dtype=float)
        r = float(c.radius)
        size = Vector3(x=2 * r, y=2 * r, z=2 * r)
        spheres = [SpherePrimitive(pose=_pose(p), size=size, color=color) for p in (a, b)]
        cylinders = []
        length = float(np.linalg.norm(b - a))
        if length > 1e-9:
            z = (b - a) / length
            w = np.cross([0.0, 0.0, 1.0], z)
            q = np.array([1.0 + z[2], *w]) if z[2] > -1 + 1e-9 else np.array([0.0, 1.0, 0.0, 0.0])
            cylinders.append(CylinderPrimitive(pose=_pose(0.5 * (a + b), q / np.linalg.norm(q)),
                                               size=Vector3(x=2 * r, y=2 * r, z=length), bottom_scale=1.0,
                                               top_scale=1.0, color=color))
        entities.append(SceneEntity(timestamp=stamp, frame_id=robot_frame(frame_prefix, names[c.link]),
                                    id=f"capsule/{c.name}",
                                    frame_locked=True, spheres=spheres, cylinders=cylinders))
    return SceneUpdate(entities=entities)


def raw_image(msg, stamp):
    """foxglove.RawImage of an image_t or depth_image_t (CompressedImage for jpeg and png), or
    None when its encoding is not one
    Foxglove reads (IMAGE_ENCODINGS) or its sizes disagree with its bytes."""
    if msg.encoding in ("jpeg", "png"):
        return CompressedImage(timestamp=stamp, frame_id=msg.frame, data=bytes(msg.data), format=msg.encoding)
    encoding = IMAGE_ENCODINGS.get(msg.encoding)
    if encoding is None or msg.width <= 0 or msg.height <= 0:
        return None
    step = msg.row_stride or msg.width * {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1,
                                          "32FC1": 4}.get(encoding, 2)
    if step * msg.height > len(msg.data):
        return None
    return RawImage(timestamp=stamp, frame_id=msg.frame, width=msg.width, height=msg.height, encoding=encoding,
                    step=step, data=bytes(msg.data))
