"""workcell.frames: the cell's static frames on FRAMES — the rules a receiver follows, and the
small node that publishes them on hardware from a calibration file.

One place for reading a `frame_list_t`: checked whole before any of it is used, by the same rules
as the C++ receivers (`lcmtypes/include/workcell/frame_tree.hpp`). The message: docs/channels.md,
FRAMES; the calibration file (read through workcell.config): docs/perception.md.

    tree = FrameTree.from_message(msg)                 # FrameError names the offending entry
    pose = tree.lookup("base_link", "kinect_depth_optical")   # 4x4: the frame in the reference

    python -m workcell.frames --calibration cell_frames.yaml          # publish at start and 1 Hz
    python -m workcell.frames --from-scene kinect_obstacles -o cell_frames.yaml   # a file from a scene
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from workcell import config
from workcell.geometry import matrix_quaternion, quaternion_matrix, rpy_matrix
from workcell.files import write_atomically

FRAMES_CHANNEL = "FRAMES"
PUBLISH_PERIOD_S = 1.0
UNIT_QUATERNION_TOLERANCE = 1e-6


class FrameError(ValueError):
    """A FRAMES list, a lookup or a calibration file that cannot be used; the text says why."""


def optical_frames(camera: str):
    """The optical frames of a camera, as sim_bridge and a driver name them (colour, depth)."""
    return camera.lower() + "_rgb_optical", camera.lower() + "_depth_optical"


def depth_optical_frame(camera: str) -> str:
    return optical_frames(camera)[1]


# ---- poses on the bus ----------------------------------------------------------------------------

def pose_matrix(pose) -> np.ndarray:
    """4x4 of a pose_t; FrameError for a non-finite value or a quaternion that is not unit."""
    p = np.asarray(pose.position, dtype=float)
    q = np.asarray(pose.orientation, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise FrameError("a position that is not finite")
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise FrameError("a quaternion that is not finite")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > UNIT_QUATERNION_TOLERANCE:
        raise FrameError("a quaternion that is not unit (|q| = %.9g)" % norm)
    T = np.eye(4)
    T[:3, :3] = quaternion_matrix(*(q / norm))
    T[:3, 3] = p
    return T


def pose_message(T, utime=0):
    """A pose_t of a 4x4 pose (w >= 0)."""
    from workcell import pose_t
    T = np.asarray(T, dtype=float)
    q = np.asarray(matrix_quaternion(T[:3, :3]), dtype=float)
    q /= np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    msg = pose_t()
    msg.utime = int(utime)
    msg.position = [float(x) for x in T[:3, 3]]
    msg.orientation = [float(x) for x in q]
    return msg


def frame_list(transforms, source, utime=0, seq=0):
    """A frame_list_t of [(parent, child, 4x4)]."""
    from workcell import frame_list_t, frame_transform_t
    msg = frame_list_t()
    msg.utime, msg.seq, msg.source = int(utime), int(seq), str(source)
    for parent, child, T in transforms:
        f = frame_transform_t()
        f.utime, f.parent, f.child, f.pose = 0, parent, child, pose_message(T)
        msg.frames.append(f)
    msg.num_frames = len(msg.frames)
    return msg


class FrameTree:
    """The frames of one checked FRAMES list; `lookup(reference, frame)` chains its edges."""

    def __init__(self, edges):
        self._parent = dict(edges)   # child -> (parent, child in parent)

    @classmethod
    def from_message(cls, msg) -> "FrameTree":
        if msg.num_frames != len(msg.frames):
            raise FrameError("FRAMES: num_frames does not match the entries")
        edges = {}
        for i, f in enumerate(msg.frames):
            where = "FRAMES entry %d (%s -> %s)" % (i, f.parent, f.child)
            if not f.parent or not f.child:
                raise FrameError("%s: an empty frame name" % where)
            if f.parent == f.child:
                raise FrameError("%s: a frame placed in itself" % where)
            if f.child in edges:
                raise FrameError("%s: a second parent for '%s'" % (where, f.child))
            try:
                edges[f.child] = (f.parent, pose_matrix(f.pose))
            except FrameError as error:
                raise FrameError("%s: %s" % (where, error)) from None
        tree = cls(edges)
        for child in edges:
            tree._to_root(child)   # raises for a loop
        return tree

    def frames(self) -> set:
        return set(self._parent) | {parent for parent, _ in self._parent.values()}

    def has(self, frame: str) -> bool:
        return frame in self.frames()

    def _to_root(self, frame):
        pose, root = np.eye(4), frame
        for _ in range(len(self._parent) + 1):
            if root not in self._parent:
                return root, pose
            parent, child_in_parent = self._parent[root]
            pose, root = child_in_parent @ pose, parent
        raise FrameError("FRAMES: the frames around '%s' form a loop" % frame)

    def lookup(self, reference: str, frame: str) -> np.ndarray:
        """`frame` in `reference` (4x4); FrameError when either is unknown or not connected."""
        for name in (reference, frame):
            if not self.has(name):
                raise FrameError("FRAMES has no frame '%s' (it has %s)"
                                 % (name, ", ".join(sorted(self.frames()))))
        root_a, a = self._to_root(reference)
        root_b, b = self._to_root(frame)
        if root_a != root_b:
            raise FrameError("FRAMES does not connect '%s' (under '%s') and '%s' (under '%s')"
                             % (reference, root_a, frame, root_b))
        return np.linalg.inv(a) @ b


def wait_for_frame(node, reference, frame, timeout_s=None, say=print):
    """Spins `node` until a FRAMES list places `frame` in `reference`; the 4x4 pose.

    Says that it waits, and each reason a list is refused once (the wait goes on: the next list
    comes a second later). Returns None when the node is stopped or `timeout_s` (wall) passes.
    """
    from workcell import frame_list_t
    found, refused = [], set()

    def on_frames(msg):
        if found:
            return
        try:
            found.append(FrameTree.from_message(msg).lookup(reference, frame))
        except FrameError as error:
            if str(error) not in refused:
                refused.add(str(error))
                say("FRAMES from '%s' refused: %s; still waiting" % (msg.source, error))

    sub = node.subscribe(FRAMES_CHANNEL, frame_list_t, on_frames)
    say("waiting for FRAMES (%s in %s)" % (frame, reference))   # subscribed: a launcher may go on
    try:
        node.spin(until=lambda: bool(found), timeout=timeout_s)
    finally:
        node.unsubscribe(sub)
    return found[0] if found else None


# ---- calibration files ---------------------------------------------------------------------------

def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """The optical frame at `eye` looking at `target`, as scenes define it (docs/scenes.md):
    z towards the target, x = z x up normalised (image right), y = z x x (image down)."""
    eye, target, up = (np.asarray(a, dtype=float) for a in (eye, target, up))
    forward = target - eye
    if np.linalg.norm(forward) < 1e-9:
        raise ValueError("look_at must differ from the position")
    z = forward / np.linalg.norm(forward)
    right = np.cross(z, up)
    if np.linalg.norm(right) < 1e-6 * max(1.0, np.linalg.norm(up)):
        raise ValueError("the view direction is parallel to the up vector")
    x = right / np.linalg.norm(right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, np.cross(z, x), z, eye
    return pose


def read_pose(section) -> np.ndarray:
    """4x4 of a pose section {position, quaternion | rpy | rpy_deg | look_at [+ up]}."""
    pose = np.eye(4)
    pose[:3, 3] = section.numbers("position", 3)
    forms = [k for k in ("quaternion", "rpy", "rpy_deg", "look_at") if section.has(k)]
    if len(forms) != 1:
        section.fail(None, "give one orientation: quaternion, rpy, rpy_deg or look_at"
                     + ("" if forms else " (none given)"))
    if section.has("up") and forms[0] != "look_at":
        section.fail("up", "is only meaningful with look_at")
    if forms[0] == "quaternion":
        q = np.array(section.numbers("quaternion", 4))
        if np.linalg.norm(q) < 1e-9:
            section.fail("quaternion", "is zero")
        pose[:3, :3] = quaternion_matrix(*(q / np.linalg.norm(q)))
    elif forms[0] in ("rpy", "rpy_deg"):
        angles = np.array(section.numbers(forms[0], 3))
        pose[:3, :3] = rpy_matrix(*(np.radians(angles) if forms[0] == "rpy_deg" else angles))
    else:
        up = section.numbers("up", 3) if section.has("up") else (0.0, 0.0, 1.0)
        try:
            pose = look_at(pose[:3, 3], section.numbers("look_at", 3), up)
        except ValueError as error:
            section.fail("look_at", str(error))
    return pose


def load_calibration(path):
    """[(parent, child, 4x4)] of a calibration file (format in this module's docstring)."""
    root = config.load(path)
    out = []
    for entry in root.sections("frames"):
        parent = entry.text("parent")
        pose = read_pose(entry.section("pose"))
        if entry.has("camera"):
            if entry.has("child"):
                entry.fail("child", "give camera or child, not both")
            children = optical_frames(entry.text("camera"))
        else:
            children = (entry.text("child"),)
        for child in children:
            out.append((parent, child, pose))
    root.finish()
    try:   # the file must make a list every receiver accepts
        FrameTree.from_message(frame_list(out, str(path)))
    except FrameError as error:
        raise config.ConfigError("%s: %s" % (path, error)) from None
    return out


def calibration_text(transforms, comment=""):
    """A calibration file for [(parent, child, 4x4)], as load_calibration reads it."""
    lines = ["# The cell's static frames (python -m workcell.frames --calibration FILE)."]
    if comment:
        lines.append("# " + comment)
    lines.append("frames:")
    for parent, child, T in transforms:
        q = pose_message(T).orientation
        lines.append("  - parent: %s\n    child: %s\n    pose: {position: [%.9g, %.9g, %.9g], "
                     "quaternion: [%.12g, %.12g, %.12g, %.12g]}" % (parent, child, *T[:3, 3], *q))
    return "\n".join(lines) + "\n"


def frames_of_scene(path):
    """The frames sim_bridge publishes for a scene (world -> base_link, world -> cameras), for
    writing a calibration file that stands in for the emulator's FRAMES."""
    from workcell import scene
    s = scene.load(path)
    out = [("world", "base_link", s.robot.base_pose)]
    for c in s.cameras:
        out += [("world", name, c.pose) for name in optical_frames(c.name)]
    return out


# ---- the node ------------------------------------------------------------------------------------

def main(argv=None):
    from workcell.node import Node, NodeError, add_node_arguments
    parser = argparse.ArgumentParser(
        prog="python -m workcell.frames",
        description="Publish the cell's static frames on FRAMES from a calibration file (at start "
                    "and every second), or write a calibration file from a scene (docs/channels.md).")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--calibration", metavar="FILE", help="the calibration file to publish")
    source.add_argument("--from-scene", metavar="SCENE",
                        help="write the frames sim_bridge publishes for SCENE as a calibration file")
    parser.add_argument("--output", "-o", metavar="FILE", help="with --from-scene: write here, not stdout")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: at SIGINT/SIGTERM)")
    add_node_arguments(parser, default_name="frames")
    args = parser.parse_args(argv)
    if args.from_scene:
        from workcell.scene import SceneError
        try:
            text = calibration_text(frames_of_scene(args.from_scene), "from scene " + args.from_scene)
        except SceneError as error:
            print("error: %s" % error, file=sys.stderr)
            return 1
        if not args.output:
            sys.stdout.write(text)
            return 0
        try:
            write_atomically(args.output, text)
        except OSError as error:
            print("error: %s: %s" % (args.output, error.strerror), file=sys.stderr)
            return 1
        print("wrote %s" % args.output)
        return 0
    try:
        transforms = load_calibration(args.calibration)
    except config.ConfigError as error:
        print("error: %s" % error, file=sys.stderr)
        return 2
    try:
        node = Node(args.name, args.lcm_url)
    except NodeError as error:
        print("error: %s" % error, file=sys.stderr)
        return 2
    seq = [0]

    def publish():
        node.publish(FRAMES_CHANNEL, frame_list(transforms, "calibration:" + args.calibration,
                                                node.clock.utime(), seq[0]))
        seq[0] += 1

    with node:
        publish()
        node.every(PUBLISH_PERIOD_S, publish)
        print("frames: %d frames of %s on %s every %g s" % (len(transforms), args.calibration,
                                                           FRAMES_CHANNEL, PUBLISH_PERIOD_S), flush=True)
        node.spin(timeout=args.duration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
