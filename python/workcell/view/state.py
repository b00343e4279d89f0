"""workcell.view.state: the one place where the browser view turns bus messages into what it draws —
`CellState`, what the view knows of the cell, built from messages alone and never from files a
process under test would not read (live: the bus; playback: a log; both call `apply`).

    state = CellState(_core.Robot())
    state.apply("CONTROLLER_STATUS", msg, t)     # t: the view's clock (wall live, log time played)
    state.joints, state.tcp, state.versions["robot"], state.refused, state.last_refusal

Every message is untrusted: sizes against counts, finite values, unit quaternions and known frames
are checked before any of it is used; a message that fails is counted in `refused[channel]`, its
reason kept in `last_refusal`, and the previous state stays as it was. `apply` never raises for
what a message holds. Everything is in base_link (the scene's root): items in another frame (a
camera cloud, the emulator's world) are placed through the FRAMES tree, and wait for it, unrefused,
until a FRAMES list has arrived.

Robots: every robot on the bus is a `RobotView` in `robots` (channel prefix -> RobotView), fed by
its CONTROLLER_STATUS, GRIPPER_STATUS and FT_WRENCH under its prefix (`LEFT_CONTROLLER_STATUS`,
workcell.channels.split_channel) and kept in its own base frame; `RobotView.base` places that
frame in the scene's root. A single-arm cell has the one robot "" and the root is its base_link,
as it always was (`state.joints`, `state.status`, ... are that robot's). With prefixed robots (seen
on the bus, or named: `CellState(robot, robots=["left", "right"])`) the root is `world`, each
robot at world -> <name>_base_link from FRAMES (identity while FRAMES does not place it). A
channel with a malformed prefix is no robot's and is ignored like any unknown channel.

`versions[item]` grows by one whenever what `item` shows changed (for a robot's items, in any
robot; `RobotView.versions` says which), so SceneView.draw re-sends only those. apply() and SceneView.draw() run on two threads and both hold `lock` (re-entrant: a
caller may hold it around them as well).
"""
from __future__ import annotations

import math
import itertools
import re
import struct
import threading
from collections import Counter, deque
from pathlib import Path
from typing import NamedTuple, Optional

import numpy as np

from workcell import config, paths
from workcell.channels import RobotChannels, prefix_of, robot_of, split_channel
from workcell.frames import FrameError, FrameTree, pose_matrix
from workcell.pinhole import FrameError as ImageError, Intrinsics

# The camera whose channels the view shows by default: every camera of a scene publishes
# <NAME>_POINTS, <NAME>_DEPTH, <NAME>_RGB and, tracking a body, <NAME>_SKELETON (docs/channels.md).
DEFAULT_CAMERA_NAME = "KINECT"


def view_channels(camera: str = DEFAULT_CAMERA_NAME) -> dict:
    """channel -> the lcm type the view takes from it, for the camera named `camera`. <NAME>_RGB is
    also accepted by apply() (the frustum's intrinsics) but not listed: the depth image gives the
    same frustum at a sixth of the bytes a subscriber has to reassemble (the images are registered)."""
    return {
        "CONTROLLER_STATUS": "controller_status_t",
        "GRIPPER_STATUS": "gripper_status_t",
        "OBSTACLES": "obstacle_list_t",
        "SIM_TRUTH": "sim_truth_t",
        f"{camera}_POINTS": "point_cloud_t",
        "OBJECT_CLOUDS": "object_cloud_list_t",
        "PLAN_RESULT": "plan_result_t",
        "FT_WRENCH": "wrench_t",
        "GRASP_CANDIDATES": "grasp_candidate_list_t",
        f"{camera}_SKELETON": "skeleton_t",
        f"{camera}_DEPTH": "depth_image_t",
        "FRAMES": "frame_list_t",
        "NODE_STATUS": "node_status_t",
    }


VIEW_CHANNELS: dict = view_channels()

# The channels of one robot the view takes, by their unprefixed names: a prefixed robot's are these
# with its prefix (view_channels lists the single-arm cell's, unprefixed).
ROBOT_VIEW_CHANNELS = ("CONTROLLER_STATUS", "GRIPPER_STATUS", "FT_WRENCH")


def robot_view_channels(prefix: str) -> dict:
    """channel -> lcm type of the robot with channel prefix `prefix` ("LEFT_CONTROLLER_STATUS", ...)."""
    plain = view_channels()
    return {prefix + name: plain[name] for name in ROBOT_VIEW_CHANNELS}


def robot_names(names) -> tuple:
    """The robots a view shows by name ("left", "right"; "" for a single-arm cell's unprefixed one),
    in the order given, each once; ValueError naming a malformed one."""
    out = []
    for name in names:
        prefix_of(name)                      # ValueError: "a robot's name is lower-case letters ..."
        if name not in out:
            out.append(name)
    if not out:
        raise ValueError("no robot named: give at least one (e.g. left,right)")
    return tuple(out)

# What a version is kept for: one entry per thing SceneView draws.
ITEMS = ("robot", "gripper", "status", "executed", "obstacles", "truth", "cloud", "object_clouds",
         "plan", "control_points", "wrench", "grasps", "skeleton", "frustum", "heartbeats", "frames",
         "robots")
# The items of one robot (RobotView.versions); "base" moves when FRAMES places it elsewhere.
ROBOT_ITEMS = ("robot", "gripper", "status", "executed", "control_points", "wrench", "base")

BASE_FRAME = "base_link"
WORLD_FRAME = "world"
# Robots on one bus the view keeps apart (names from the bus cannot grow the scene without bound).
MAX_ROBOTS = 8
# The executed path keeps a point when the TCP moved this far or this long passed since the last
# one: a robot at rest adds nothing, so the path (and what is sent to the browser) stays put.
PATH_STEP_M = 0.0005
PATH_STEP_S = 0.5
# A tracked body not heard for this long has left the view.
SKELETON_TIMEOUT_S = 1.0
# Names from the bus cannot grow the heartbeat table without bound.
MAX_NODES = 64
MAX_NAME_CHARS = 200
# Sanity bounds of the gripper (LEHF20K2 opens to 0.048 m) and of a camera image.
MAX_GRIPPER_WIDTH_M = 0.2
MAX_IMAGE_SIDE_PX = 20000

# The tracker's bones by its joint names (sim_bridge/src/human.cpp; a Kinect v1 skeleton).
BONES = (("hip_center", "spine"), ("spine", "shoulder_center"), ("shoulder_center", "head"),
         ("shoulder_center", "shoulder_left"), ("shoulder_left", "elbow_left"),
         ("elbow_left", "wrist_left"), ("wrist_left", "hand_left"),
         ("shoulder_center", "shoulder_right"), ("shoulder_right", "elbow_right"),
         ("elbow_right", "wrist_right"), ("wrist_right", "hand_right"),
         ("hip_center", "hip_left"), ("hip_left", "knee_left"), ("knee_left", "ankle_left"),
         ("ankle_left", "foot_left"), ("hip_center", "hip_right"), ("hip_right", "knee_right"),
         ("knee_right", "ankle_right"), ("ankle_right", "foot_right"))

_SCENE_NAME = re.compile(r"^[A-Za-z0-9_\-]{1,100}$")
_STATE_IDS = itertools.count(1)


class Refused(ValueError):
    """What is wrong with one message; apply() counts it and keeps the previous state."""


# ---- what is drawn -------------------------------------------------------------------------------

class ViewObstacle(NamedTuple):
    """An obstacle as drawn: obstacle_t's shape conventions, pose in base_link."""
    id: str
    shape: str                  # sphere, capsule, cylinder, box, plane
    pose: np.ndarray            # 4x4
    radius: float
    half_length: float
    half_extents: tuple


class TruthBody(NamedTuple):
    """A body of SIM_TRUTH in base_link; `shape` a ViewObstacle of its geometry (id = name) when the
    scene file or an obstacle of the same id gives one, else None (drawn as a marker)."""
    name: str
    pose: np.ndarray
    movable: bool
    shape: Optional[ViewObstacle]


class CloudPoints(NamedTuple):
    xyz: np.ndarray             # (N, 3) float32, base_link
    colors: Optional[np.ndarray]  # (N, 3) uint8, or None when the message had none
    seq: int
    received: int               # points in the message before decimation


class ObjectCloud(NamedTuple):
    id: str
    xyz: np.ndarray             # (N, 3) float32, base_link
    centroid: np.ndarray        # (3,)


class ControlPoint(NamedTuple):
    """One robot capsule x obstacle pair within the collision filter's d0: the first three fields
    are the contract's (point on the robot's surface closest to the obstacle, the distance, whether
    the filter acts on it); the rest say which pair it is and where the obstacle is nearest."""
    point: np.ndarray
    distance: float
    active: bool
    obstacle_point: np.ndarray
    capsule: str
    obstacle: str


class Wrench(NamedTuple):
    force: np.ndarray           # N, base_link axes
    torque: np.ndarray          # N m, base_link axes, about the sensor's origin
    origin: np.ndarray          # the sensor frame's origin in base_link
    saturated: tuple


class Grasp(NamedTuple):
    pose: np.ndarray            # TCP at the grasp, base_link
    score: float
    width: float
    category: str


class Skeleton(NamedTuple):
    joints: dict                # joint name -> (3,) base_link (tracked joints only)
    bones: tuple                # (name, name) pairs with both ends tracked


class Frustum(NamedTuple):
    camera: str
    pose: np.ndarray            # the optical frame (x right, y down, z forward) in base_link
    intrinsics: Intrinsics


class PlanPath(NamedTuple):
    tcp: np.ndarray             # (K, 3), in the base frame of its robot
    status: int
    message: str
    request_seq: int
    robot: str = ""             # the channel prefix of the arm it is for ("" for a single arm)


# ---- checks --------------------------------------------------------------------------------------

def _pose(pose, what) -> np.ndarray:
    try:
        return pose_matrix(pose)
    except FrameError as error:
        raise Refused(f"{what}: {error}") from None


def _count(msg, count_field, array_field, what=None):
    n, items = getattr(msg, count_field), getattr(msg, array_field)
    if n < 0 or n != len(items):
        raise Refused(f"{what + ': ' if what else ''}{count_field} {n} but {len(items)} "
                      f"{array_field}")
    return n


def _finite(value, what) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise Refused(f"{what} is not finite ({value})")
    return value


def _vector(values, size, what) -> np.ndarray:
    # plain floats first: these are short (3, 6) and checked at up to 1 kHz (FT_WRENCH)
    v = [float(x) for x in values]
    if len(v) != size:
        raise Refused(f"{what}: {len(v)} values, not {size}")
    if not all(math.isfinite(x) for x in v):
        raise Refused(f"{what} is not finite")
    return np.array(v)


def _points(values, n, what, dtype=np.float32) -> np.ndarray:
    """(n, 3) of a list of triples (lcm-gen) or an array; Refused for a short row or a NaN."""
    if n == 0:
        return np.zeros((0, 3), dtype=dtype)
    try:
        xyz = np.asarray(values, dtype=dtype)
    except (TypeError, ValueError):
        raise Refused(f"{what}: rows that are not 3 numbers") from None
    if xyz.shape != (n, 3):
        raise Refused(f"{what}: shape {xyz.shape}, not ({n}, 3)")
    bad = ~np.all(np.isfinite(xyz), axis=1)
    if bad.any():
        raise Refused(f"{what}: point {int(np.argmax(bad))} is not finite "
                      f"({int(bad.sum())} of {n})")
    return xyz


def _name(text, what) -> str:
    if not isinstance(text, str) or not text:
        raise Refused(f"{what}: an empty name")
    if len(text) > MAX_NAME_CHARS:
        raise Refused(f"{what}: a name of {len(text)} characters (at most {MAX_NAME_CHARS})")
    return text


def decimate(n: int, budget: int) -> Optional[np.ndarray]:
    """Indices of at most `budget` of n points, evenly spread and the same for the same n (a fixed
    stride, no random choice: a still scene keeps the same points); None when all fit."""
    if n <= budget:
        return None
    return (np.arange(budget, dtype=np.int64) * n) // budget


def transform_points(T, xyz) -> np.ndarray:
    """float32 (N, 3) of points moved by the 4x4 T."""
    T = np.asarray(T, dtype=np.float64)
    return (xyz.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def decode_point_cloud(data) -> "point_cloud_t":
    """A point_cloud_t packet decoded with numpy: `xyz` an (N, 3) float32 array and `rgb` an (N, 3)
    uint8 array instead of lcm-gen's lists of tuples and bytes (which take ~0.1 s for 80k points, a
    core's half at 5 Hz). The same refusals as workcell.lcmtypes.decode: ValueError for another
    type, a count the packet cannot hold, a cut packet or bytes after its end. apply() takes both."""
    from workcell import point_cloud_t
    data = memoryview(bytes(data))
    if bytes(data[:8]) != point_cloud_t._get_packed_fingerprint():
        raise ValueError("not a point_cloud_t packet")
    end = len(data)

    def take(offset, size, what):
        if size < 0 or offset + size > end:
            raise ValueError("truncated point_cloud_t packet of %d bytes (in %s)" % (end, what))
        return offset + size

    msg = point_cloud_t()
    at = take(8, 20, "the header")
    msg.utime, msg.seq, frame_len = struct.unpack_from(">qqI", data, 8)
    start, at = at, take(at, frame_len, "frame")
    if frame_len < 1 or data[at - 1] != 0:
        raise ValueError("point_cloud_t frame is not a terminated string")
    msg.frame = bytes(data[start:at - 1]).decode("utf-8", "replace")
    start, at = at, take(at, 4, "num_points")
    (msg.num_points,) = struct.unpack_from(">i", data, start)
    start, at = at, take(at, 12 * msg.num_points if msg.num_points >= 0 else -1, "xyz")
    msg.xyz = np.frombuffer(data, dtype=">f4", count=3 * msg.num_points, offset=start).reshape(-1, 3).astype(np.float32)
    start, at = at, take(at, 4, "num_colors")
    (msg.num_colors,) = struct.unpack_from(">i", data, start)
    start, at = at, take(at, 3 * msg.num_colors if msg.num_colors >= 0 else -1, "rgb")
    msg.rgb = np.frombuffer(data, dtype=np.uint8, count=3 * msg.num_colors, offset=start).reshape(-1, 3)
    if at != end:
        raise ValueError("%d bytes after the end of a point_cloud_t packet" % (end - at))
    return msg


def read_d0(controller_config=None) -> float:
    """The collision filter's margin d0 from the controller's configuration (collision_filter.d0)."""
    path = Path(controller_config) if controller_config is not None else paths.CONTROLLER_CONFIG
    return config.load(path).section("collision_filter").positive("d0")


# ---- the state -----------------------------------------------------------------------------------

class RobotView:
    """One robot of the view: what its CONTROLLER_STATUS, GRIPPER_STATUS and FT_WRENCH (under its
    prefix) said, in its own base frame, and `base`, that frame in the scene's root (identity
    until FRAMES places it). Attributes are None until heard; `versions[item]` as CellState's."""

    def __init__(self, prefix: str):
        self.channels = RobotChannels(prefix)
        self.prefix = prefix
        self.name = self.channels.robot           # "" for a single-arm cell's robot
        self.versions = {item: 0 for item in ROBOT_ITEMS}
        self.base = np.eye(4)
        self.heard = False                        # any message of its channels taken
        self.status = None
        self.joints = None
        self.tcp = None                           # 4x4 in its base frame
        self.gripper = None
        self.gripper_width = None
        self.wrench = None                        # Wrench in its base frame
        self.control_points = None                # list of ControlPoint, in its base frame
        self._path = deque()                      # (t, xyz) of the executed TCP, base frame
        self._path_t = None
        self._path_cache = (-1, np.zeros((0, 3)))
        self._wrench_raw = None
        self._sensor_pose = None                  # ((robot version, frame), 4x4) of the wrench's frame
        self._obstacles = None                    # (obstacles version, base version, [_core.Obstacle]) in its base

    @property
    def label(self) -> str:
        """How the panel and the drive selector name it: its name, "robot" for the unprefixed one."""
        return self.name or "robot"

    @property
    def executed_tcp(self) -> Optional[np.ndarray]:
        """(M, 3): the TCP over the view's path_seconds of its status (None before one), base frame."""
        if not self._path:
            return None
        version, cached = self._path_cache
        if version != self.versions["executed"]:
            cached = np.array([xyz for _, xyz in self._path])
            self._path_cache = (self.versions["executed"], cached)
        return cached


def _robot_property(name, doc):
    return property(lambda self: getattr(self.robots[""], name) if "" in self.robots else None, doc=doc)


class CellState:
    """What the view knows of the cell; see the module docstring. Attributes are None until heard.

    `robots`: None (default) shows every robot heard on the bus, the unprefixed one from the start
    as ever; a list of names ("left", "right", "" for the unprefixed one) shows those and ignores
    every other robot's channels. ValueError for a malformed name."""

    def __init__(self, robot, *, path_seconds=10.0, cloud_budget=80_000, controller_config=None,
                 camera=DEFAULT_CAMERA_NAME, robots=None):
        self.robot = robot
        self.camera = str(camera)
        self.robot_names = None if robots is None else robot_names(robots)
        named = self.robot_names if self.robot_names is not None else ("",)
        self.channels = {channel: t for channel, t in view_channels(self.camera).items()
                         if channel not in ROBOT_VIEW_CHANNELS}
        for name in named:
            self.channels.update(robot_view_channels(prefix_of(name)))
        self._accepted = dict(view_channels(self.camera), **{f"{self.camera}_RGB": "image_t"})
        self.dof = robot.model.dof
        self.frame_names = set(robot.model.frame_names)
        self.capsule_names = [c.name for c in robot.model.capsules]
        self.path_seconds = float(path_seconds)
        self.cloud_budget = int(cloud_budget)
        self.d0 = read_d0(controller_config)
        # Re-entrant: apply() and SceneView.draw() take it themselves, and a caller may hold it
        # around them too (LiveView does, to read the state between two of its own steps).
        self.lock = threading.RLock()
        self.versions = {item: 0 for item in ITEMS}
        # versions count from 0 in every state: a view drawing several (playback builds one per
        # seek) tells them apart by this
        self.uid = next(_STATE_IDS)
        self.refused: Counter = Counter()
        self.last_refusal: Optional[str] = None
        self.ignored: Counter = Counter()     # channels the view does not know
        self.now: Optional[float] = None      # the latest t given to apply()

        # The scene's root: a single arm's base_link, or the world of a cell of several arms.
        self.root = WORLD_FRAME if any(named) else BASE_FRAME
        self.robots = {}                      # channel prefix -> RobotView, in the order heard (named: given)
        for name in named:
            self.robots[prefix_of(name)] = RobotView(prefix_of(name))
        self.obstacles = None                 # tuple of ViewObstacle, in the root
        self.truth = None                     # tuple of TruthBody
        self.camera_cloud = None              # CloudPoints
        self.object_clouds = None             # tuple of ObjectCloud
        self.plan = None                      # PlanPath, the latest
        self.plans = {}                       # channel prefix of its arm -> its latest PlanPath
        self.grasps = None                    # tuple of Grasp, best first
        self.skeletons = {}                   # body id -> Skeleton
        self.frustums = {}                    # camera name -> Frustum
        self.heartbeats = {}                  # node name -> (t, node_status_t)
        self.frames = None                    # FrameTree

        self._core_obstacles = []             # _core.Obstacle of self.obstacles, same order, in their frame
        self._obstacles_placed = True         # self.obstacles at identity in the root (their frame is it)
        self._skeleton_seen = {}              # body id -> t
        self._framed = {}                     # item -> (frame, place(T)) waiting or re-placed on FRAMES
        self._scenes = {}                     # scene name -> {body name: ViewObstacle}
        self._intrinsics = {}                 # camera -> (image frame, Intrinsics)
        self._frames_key = None
        camera = self.camera
        self._handlers = {
            "OBSTACLES": self._on_obstacles, "SIM_TRUTH": self._on_truth,
            f"{camera}_POINTS": self._on_cloud, "OBJECT_CLOUDS": self._on_object_clouds,
            "PLAN_RESULT": self._on_plan,
            "GRASP_CANDIDATES": self._on_grasps, f"{camera}_SKELETON": self._on_skeleton,
            f"{camera}_DEPTH": self._on_image, f"{camera}_RGB": self._on_image,
            "FRAMES": self._on_frames, "NODE_STATUS": self._on_heartbeat,
        }
        self._robot_handlers = {"CONTROLLER_STATUS": self._on_status, "GRIPPER_STATUS": self._on_gripper,
                                "FT_WRENCH": self._on_wrench}

    # The single-arm cell's robot (prefix ""), as the view always had it; None without one.
    status = _robot_property("status", "the unprefixed robot's latest CONTROLLER_STATUS")
    joints = _robot_property("joints", "its joints (rad)")
    tcp = _robot_property("tcp", "its TCP (4x4, base_link)")
    gripper = _robot_property("gripper", "its latest GRIPPER_STATUS")
    gripper_width = _robot_property("gripper_width", "its gripper's opening (m)")
    wrench = _robot_property("wrench", "its wrist wrench in base_link")
    control_points = _robot_property("control_points", "its collision filter's control points")
    executed_tcp = _robot_property("executed_tcp", "(M, 3): its TCP over the last path_seconds")

    def robot_view(self, prefix: str = "") -> Optional[RobotView]:
        """The RobotView of the robot with channel prefix `prefix`, None when the view has none."""
        return self.robots.get(prefix)

    def shown_robots(self) -> list:
        """The robots the scene shows: every one, but the unprefixed robot of a view discovering
        robots only while it is the only one or has been heard (a two-arm cell has no plain
        CONTROLLER_STATUS, and an arm at zero joints in the middle would be no arm of the cell)."""
        others = any(prefix for prefix in self.robots)
        return [r for r in self.robots.values()
                if r.prefix or self.robot_names is not None or r.heard or not others]

    # -- the one entry point ---------------------------------------------------------------------
    def apply(self, channel: str, msg, t: float) -> None:
        with self.lock:
            handler, robot = self._handlers.get(channel), None
            name = channel
            if handler is None:
                prefix, name = split_channel(channel)
                handler = self._robot_handlers.get(name)
                if handler is not None:
                    try:
                        robot = self._robot_for(prefix)
                    except Refused as error:
                        self._refuse(channel, str(error))
                        return
                    if robot is None:
                        handler = None
            if handler is None:
                self.ignored[channel] += 1
                return
            expected = self._accepted[name]
            try:
                if type(msg).__name__ != expected:
                    raise Refused(f"a {type(msg).__name__}, not a {expected}")
                t = float(t)
                if not math.isfinite(t):
                    raise Refused(f"the view's time {t} is not finite")
                if robot is None:
                    handler(channel, msg, t)
                else:
                    handler(robot, msg, t)
                    if not robot.heard:
                        robot.heard = True
                        self._bump("robots")
            except Refused as error:
                self._refuse(channel, str(error))
            except Exception as error:  # a field of the wrong type or shape: still the message's fault
                self._refuse(channel, f"unreadable ({type(error).__name__}: {error})")
            else:
                self.now = t if self.now is None else max(self.now, t)

    def _refuse(self, channel, text):
        self.refused[channel] += 1
        self.last_refusal = f"{channel}: {text}"

    def _bump(self, item, robot=None):
        # a robot's base is no item of the cell's: it counts as a change of the robots
        self.versions[item if item in self.versions else "robots"] += 1
        if robot is not None:
            robot.versions[item] += 1

    def _robot_for(self, prefix) -> Optional[RobotView]:
        """The robot of `prefix`, made when first heard (robots discovered), None when the view
        shows named robots and this is none of them; Refused beyond MAX_ROBOTS."""
        found = self.robots.get(prefix)
        if found is not None or self.robot_names is not None:
            return found
        if len(self.robots) >= MAX_ROBOTS:
            raise Refused(f"robot {robot_of(prefix)!r}: {MAX_ROBOTS} robots known already")
        found = self.robots[prefix] = RobotView(prefix)
        self._bump("robots")
        if prefix and self.root != WORLD_FRAME:
            self._set_root(WORLD_FRAME)
        else:
            self._place_robot(found)
        return found

    # -- frames ----------------------------------------------------------------------------------
    def _in_base(self, frame) -> Optional[np.ndarray]:
        """frame in the scene's root (base_link of a single arm): identity for the root (or ""),
        None while no FRAMES has arrived; Refused when FRAMES does not place it."""
        if frame in ("", self.root):
            return np.eye(4)
        if self.frames is None:
            return None
        try:
            return self.frames.lookup(self.root, frame)
        except FrameError as error:
            raise Refused(str(error)) from None

    def _place(self, item, frame, place):
        """Calls place(T) with `frame` in the root now, or once FRAMES can say where it is; the
        latest message of an item replaces one still waiting. Kept for re-placing on a new tree."""
        T = self._in_base(frame)
        self._framed[item] = (frame, place)
        if T is not None:
            place(T)

    def _replace_all(self, channel):
        for item, (frame, place) in list(self._framed.items()):
            try:
                T = self._in_base(frame)
            except Refused as error:
                self._refuse(channel, f"{item} stays where it was: {error}")
                continue
            if T is not None:
                place(T)

    def _set_root(self, root):
        """A robot with a prefix joined: the scene's root becomes the world; what is placed is
        placed again (items in frame "" stay at the root)."""
        self.root = root
        self._bump("frames")
        self._replace_all("FRAMES")
        for r in self.robots.values():
            self._place_robot(r)
        self._update_frustums_from_frames()

    def _place_robot(self, r):
        """`r.base`: its base frame in the root from FRAMES; identity while FRAMES does not have it
        (a cell without FRAMES shows its robot at the root, as a single arm always was)."""
        frame = r.channels.base_frame
        T = np.eye(4)
        if frame != self.root and self.frames is not None and self.frames.has(frame) and self.frames.has(self.root):
            try:
                T = self.frames.lookup(self.root, frame)
            except FrameError as error:
                self._refuse("FRAMES", f"robot {r.label} stays where it was: {error}")
                return
        if not np.array_equal(T, r.base):
            r.base = T
            self._bump("base", r)
            r._obstacles = None
            self._update_control_points(r)

    def _on_frames(self, channel, msg, t):
        key = (msg.num_frames, tuple((f.parent, f.child, tuple(f.pose.position), tuple(f.pose.orientation))
                                     for f in msg.frames))
        if key == self._frames_key:
            return                              # the 1 Hz repeat of the list taken: nothing moves
        try:
            tree = FrameTree.from_message(msg)
        except FrameError as error:
            raise Refused(str(error)) from None
        self.frames, self._frames_key = tree, key
        self._bump("frames")
        self._replace_all(channel)
        for r in self.robots.values():
            self._place_robot(r)
        self._update_frustums_from_frames()

    # -- the controller --------------------------------------------------------------------------
    def _on_status(self, r, msg, t):
        n = msg.num_joints
        if n != self.dof:
            raise Refused(f"num_joints {n}, the robot has {self.dof}")
        for field in ("joint_position", "joint_velocity", "joint_reference", "joint_torque"):
            if len(getattr(msg, field)) != n:
                raise Refused(f"{field} has {len(getattr(msg, field))} values for num_joints {n}")
        q = _vector(msg.joint_position, n, "joint_position")
        tcp = _pose(msg.tcp_pose, "tcp_pose")
        if math.isnan(float(msg.clearance)):
            raise Refused("clearance is NaN")
        for field in ("cycle_time_mean_us", "cycle_time_max_us", "cycle_time_p50_us",
                      "cycle_time_p99_us", "latency_p50_us", "latency_p99_us", "latency_max_us"):
            if math.isnan(float(getattr(msg, field))):
                raise Refused(f"{field} is NaN")

        moved = r.joints is None or not np.array_equal(q, r.joints)
        filter_changed = r.status is None or bool(msg.filter_active) != bool(r.status.filter_active)
        r.status, r.joints, r.tcp = msg, q, tcp
        self._bump("status", r)
        if moved:
            self._bump("robot", r)
        self._extend_path(r, t, tcp[:3, 3])
        if moved or filter_changed:
            self._update_control_points(r)
        if moved and r._wrench_raw is not None:
            self._update_wrench(r)

    def _extend_path(self, r, t, xyz):
        path, changed = r._path, False
        if r._path_t is not None and t < r._path_t:
            path.clear()                        # the clock went back (a new run, a seek): start over
            changed = True
        r._path_t = t
        if not path or t - path[-1][0] >= PATH_STEP_S or np.linalg.norm(xyz - path[-1][1]) >= PATH_STEP_M:
            path.append((t, xyz.copy()))
            changed = True
        while len(path) > 1 and path[0][0] < t - self.path_seconds:
            path.popleft()
            changed = True
        if changed:
            self._bump("executed", r)

    def _on_gripper(self, r, msg, t):
        width = _finite(msg.width, "width")
        if not 0.0 <= width <= MAX_GRIPPER_WIDTH_M:
            raise Refused(f"width {width} m outside 0..{MAX_GRIPPER_WIDTH_M} m")
        r.gripper = msg
        if width != r.gripper_width:
            r.gripper_width = width
            self._bump("gripper", r)

    # -- obstacles and the collision filter's control points --------------------------------------
    def _on_obstacles(self, channel, msg, t):
        from workcell.planning.node import RequestError, obstacles_from_message
        n = _count(msg, "num_obstacles", "obstacles")
        drawn = []
        for i, o in enumerate(msg.obstacles):
            what = f"obstacle {i} ({o.id!r})"
            pose = _pose(o.pose, what)          # unit quaternion: the planner only normalises
            drawn.append(ViewObstacle(o.id or f"obstacle_{i}", _shape_names().get(o.shape, "?"), pose,
                                      float(o.radius), float(o.half_length),
                                      tuple(float(x) for x in o.half_extents)))
        # A single arm's obstacles are in its base_link, as the planner reads them (its refusal of
        # another frame included). With several arms they are in the world, or in a frame FRAMES
        # places there: the planner's checks of the shapes, on the list as if in the root.
        frame = msg.frame
        elsewhere = self.root == WORLD_FRAME and frame not in ("", self.root)
        checked = msg if self.root != WORLD_FRAME or frame in ("", BASE_FRAME) else _AsIfInRoot(msg)
        try:
            named = obstacles_from_message(checked, None)   # the planner's own reading, same refusals
        except RequestError as error:
            raise Refused(error.message) from None
        assert len(named) == n
        core = [o.obstacle for o in named]

        def place(T):
            self.obstacles = tuple(o._replace(pose=T @ o.pose) for o in drawn)
            self._core_obstacles = core
            self._obstacles_placed = bool(np.array_equal(T, np.eye(4)))
            self._bump("obstacles")
            for r in self.robots.values():
                r._obstacles = None
                self._update_control_points(r)

        if elsewhere:
            self._place("obstacles", frame, place)
        else:
            self._framed.pop("obstacles", None)
            place(np.eye(4))

    def _robot_obstacles(self, r):
        """The obstacles as _core.Obstacles in `r`'s base frame: the planner's own where that is
        their frame (a single arm), else made from the drawn ones moved into it."""
        if self._obstacles_placed and np.array_equal(r.base, np.eye(4)):
            return self._core_obstacles
        key = (self.versions["obstacles"], r.versions["base"])
        if r._obstacles is None or r._obstacles[:2] != key:
            inverse = np.linalg.inv(r.base)
            r._obstacles = key + ([_core_obstacle(o, inverse @ o.pose) for o in self.obstacles],)
        return r._obstacles[2]

    def _update_control_points(self, r):
        if r.joints is None or self.obstacles is None:
            return
        active = bool(r.status is not None and r.status.filter_active)
        points = []
        core = self._robot_obstacles(r)
        if core:
            results = self.robot.distances(r.joints, core)
            n_obstacles = len(core)
            for k, result in enumerate(results):
                if result.distance < self.d0:
                    c, o = divmod(k, n_obstacles)
                    points.append(ControlPoint(np.array(result.point_on_robot), float(result.distance), active,
                                               np.array(result.point_on_obstacle), self.capsule_names[c],
                                               self.obstacles[o].id))
        if r.control_points is None or not _same_points(points, r.control_points):
            r.control_points = points
            self._bump("control_points", r)

    # -- ground truth ----------------------------------------------------------------------------
    def _on_truth(self, channel, msg, t):
        _count(msg, "num_bodies", "bodies")
        bodies = []
        for i, b in enumerate(msg.bodies):
            name = _name(b.name, f"body {i}")
            bodies.append((name, _pose(b.pose, f"body {i} ({name})"), bool(b.movable)))
        hole = None
        if msg.has_peg_hole:
            diameter = _finite(msg.hole_diameter, "hole_diameter")
            depth = _finite(msg.hole_depth, "hole_depth")
            if diameter <= 0 or depth <= 0:
                raise Refused(f"a hole of diameter {diameter} m and depth {depth} m")
            hole = (_pose(msg.hole_pose, "hole_pose"), diameter, depth)
        shapes = self._scene_shapes(msg.scene)

        def place(T):
            out = []
            for name, pose, movable in bodies:
                in_base = T @ pose
                shape = shapes.get(name) or self._obstacle_shape(name)
                out.append(TruthBody(name, in_base, movable,
                                     shape._replace(pose=in_base @ shape.pose) if shape else None))
            if hole is not None:
                pose, diameter, depth = hole
                # the hole as a cylinder of its bore, from the entrance down to the bottom
                centre = np.eye(4)
                centre[2, 3] = -0.5 * depth
                in_base = T @ pose
                out.append(TruthBody("peg_hole", in_base, False,
                                     ViewObstacle("peg_hole", "cylinder", in_base @ centre,
                                                  0.5 * diameter, 0.5 * depth, (0.0, 0.0, 0.0))))
            self.truth = tuple(out)
            self._bump("truth")

        self._place("truth", msg.frame or WORLD_FRAME, place)

    def _obstacle_shape(self, name):
        """The geometry of the planner's obstacle of the same id, in its own frame."""
        for o in self.obstacles or ():
            if o.id == name:
                return o._replace(pose=np.eye(4))
        return None

    def _scene_shapes(self, scene_name):
        """{body name: its shape (pose = the shape in the body frame, identity)} of a shipped scene,
        {} for a name that is not one. Only the scenes folder is read: the name is from the bus."""
        if scene_name in self._scenes:
            return self._scenes[scene_name]
        shapes = {}
        if len(self._scenes) < 16 and isinstance(scene_name, str) and _SCENE_NAME.match(scene_name):
            file = paths.SCENES / f"{scene_name}.yaml"
            if file.is_file():
                try:
                    from workcell import scene as scenes
                    for body in scenes.load(file).bodies:
                        s = body.shape
                        if s.kind in ("box", "sphere", "cylinder", "capsule", "plane"):
                            shapes[body.name] = ViewObstacle(
                                body.name, s.kind, np.eye(4), float(s.radius), float(s.half_length),
                                tuple(float(x) for x in s.half_extents))
                        elif s.kind == "hole":
                            # the hole block as its outer cylinder, from z = -height up to the
                            # entrance (its frame); the bore is the peg_hole entry's cylinder
                            centre = np.eye(4)
                            centre[2, 3] = -0.5 * float(s.height)
                            shapes[body.name] = ViewObstacle(body.name, "cylinder", centre, float(s.outer_radius),
                                                             0.5 * float(s.height), (0.0, 0.0, 0.0))
                except Exception:   # an unreadable scene file: the bodies are drawn as markers
                    shapes = {}
        self._scenes[scene_name] = shapes
        return shapes

    # -- clouds ----------------------------------------------------------------------------------
    def _on_cloud(self, channel, msg, t):
        n = _count(msg, "num_points", "xyz")
        if msg.num_colors not in (0, n) or msg.num_colors != len(msg.rgb):
            raise Refused(f"num_colors {msg.num_colors} with {len(msg.rgb)} colours for {n} points")
        keep = decimate(n, self.cloud_budget)
        xyz = np.asarray(msg.xyz, dtype=np.float32) if n else np.zeros((0, 3), np.float32)
        if xyz.shape != (n, 3):
            raise Refused(f"xyz of shape {xyz.shape}, not ({n}, 3)")
        if keep is not None:
            xyz = xyz[keep]
        bad = ~np.all(np.isfinite(xyz), axis=1)
        if bad.any():
            raise Refused(f"{int(bad.sum())} points are not finite")
        colors = None
        if msg.num_colors:
            rgb = msg.rgb
            raw = rgb if isinstance(rgb, (bytes, bytearray, np.ndarray)) else b"".join(rgb)
            colors = np.frombuffer(raw, dtype=np.uint8) if not isinstance(raw, np.ndarray) else raw.astype(np.uint8)
            if colors.size != 3 * n:
                raise Refused(f"{colors.size} colour bytes for {n} points")
            colors = colors.reshape(n, 3)
            if keep is not None:
                colors = colors[keep]
        seq = int(msg.seq)

        def place(T):
            moved = xyz if np.array_equal(T, np.eye(4)) else transform_points(T, xyz)
            self.camera_cloud = CloudPoints(moved, colors, seq, n)
            self._bump("cloud")

        self._place("cloud", msg.frame, place)

    def _on_object_clouds(self, channel, msg, t):
        _count(msg, "num_objects", "objects")
        total = sum(max(0, o.num_points) for o in msg.objects)
        objects = []
        for i, o in enumerate(msg.objects):
            what = f"object {i} ({o.id!r})"
            n = _count(o, "num_points", "xyz", what)
            if len(o.normals) != n:
                raise Refused(f"{what}: {len(o.normals)} normals for {n} points")
            xyz = _points(o.xyz, n, what)
            centroid = _vector(o.centroid, 3, f"{what}: centroid")
            share = decimate(n, max(1, (self.cloud_budget * n) // max(total, 1)))
            objects.append((o.id or f"object_{i}", xyz if share is None else xyz[share], centroid))

        def place(T):
            self.object_clouds = tuple(
                ObjectCloud(name, transform_points(T, xyz), T[:3, :3] @ c + T[:3, 3])
                for name, xyz, c in objects)
            self._bump("object_clouds")

        self._place("object_clouds", msg.frame, place)

    # -- the plan --------------------------------------------------------------------------------
    def _on_plan(self, channel, msg, t):
        traj = msg.trajectory
        k = traj.num_knots
        if k < 0:
            raise Refused(f"num_knots {k}")
        if k and traj.num_joints != self.dof:
            raise Refused(f"trajectory num_joints {traj.num_joints}, the robot has {self.dof}")
        if len(traj.time_from_start) != k or len(traj.positions) != k:
            raise Refused(f"num_knots {k} with {len(traj.time_from_start)} times and "
                          f"{len(traj.positions)} positions")
        times = np.asarray(traj.time_from_start, dtype=float)
        if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
            raise Refused("time_from_start is not finite and strictly increasing")
        Q = np.zeros((k, self.dof))
        for i, row in enumerate(traj.positions):
            Q[i] = _vector(row, self.dof, f"positions[{i}]")
        # the arm the plan is for (plan_result_t.robot; a log of older types has no such field)
        name = getattr(msg, "robot", "")
        try:
            prefix = prefix_of(name)
        except ValueError as error:
            raise Refused(f"robot: {error}") from None
        if prefix not in self.plans and len(self.plans) >= MAX_ROBOTS:
            raise Refused(f"robot {name!r}: plans of {MAX_ROBOTS} robots known already")
        tcp = np.array([self.robot.frame_pose(q)[:3, 3] for q in Q]).reshape(k, 3)
        self.plan = PlanPath(tcp, int(msg.status), str(msg.message), int(msg.request_seq), prefix)
        self.plans[prefix] = self.plan
        self._bump("plan")

    @property
    def plan_tcp(self) -> Optional[np.ndarray]:
        """(K, 3): the TCP along the latest PLAN_RESULT's trajectory (K = 0 without one), in its
        arm's base frame (base_link of a single arm)."""
        return None if self.plan is None else self.plan.tcp

    # -- the wrist's wrench ----------------------------------------------------------------------
    def _on_wrench(self, r, msg, t):
        frame = msg.frame
        # a prefixed robot's sensor frame may carry its name (left_ft_sensor): the model's frame
        if r.prefix and isinstance(frame, str) and frame.startswith(r.name + "_"):
            frame = frame[len(r.name) + 1:]
        if frame not in self.frame_names:
            raise Refused(f"frame {msg.frame!r} is no frame of the robot ({', '.join(sorted(self.frame_names))})")
        force = _vector(msg.force, 3, "force")
        torque = _vector(msg.torque, 3, "torque")
        if len(msg.saturated) != 6:
            raise Refused(f"{len(msg.saturated)} saturation flags, not 6")
        r._wrench_raw = (frame, force, torque, tuple(bool(s) for s in msg.saturated))
        if r.joints is not None:
            self._update_wrench(r)

    def _update_wrench(self, r):
        frame, force, torque, saturated = r._wrench_raw
        # the sensor's pose changes with the joints (100 Hz), not with each wrench (1 kHz)
        key = (r.versions["robot"], frame)
        if r._sensor_pose is None or r._sensor_pose[0] != key:
            r._sensor_pose = (key, self.robot.frame_pose(r.joints, frame))
        T = r._sensor_pose[1]
        R = T[:3, :3]
        r.wrench = Wrench(R @ force, R @ torque, T[:3, 3].copy(), saturated)
        self._bump("wrench", r)
    # -- grasps and the skeleton ---------------------------------------------------------------
    def _on_grasps(self, channel, msg, t):
        _count(msg, "num_candidates", "candidates")
        grasps = []
        for i, c in enumerate(msg.candidates):
            what = f"candidate {i}"
            grasps.append((_pose(c.pose, what), _finite(c.score, f"{what}: score"),
                           _finite(c.width, f"{what}: width"), str(c.category)))

        def place(T):
            self.grasps = tuple(Grasp(T @ pose, score, width, category)
                                for pose, score, width, category in grasps)
            self._bump("grasps")

        self._place("grasps", msg.frame, place)

    def _on_skeleton(self, channel, msg, t):
        n = msg.num_joints
        if n < 0 or not (len(msg.joint_names) == len(msg.positions) == len(msg.confidence) == n):
            raise Refused(f"num_joints {n} with {len(msg.joint_names)} names, "
                          f"{len(msg.positions)} positions, {len(msg.confidence)} confidences")
        names = [_name(name, f"joint {i}") for i, name in enumerate(msg.joint_names)]
        xyz = _points(msg.positions, n, "positions", dtype=float)
        confidence = np.asarray(msg.confidence, dtype=float)
        if not np.all(np.isfinite(confidence)):
            raise Refused("a confidence is not finite")
        body = int(msg.body_id)
        if body not in self.skeletons and len(self.skeletons) >= 16:
            raise Refused(f"body {body}: 16 bodies tracked already")
        self._skeleton_seen[body] = t
        for other, seen in list(self._skeleton_seen.items()):
            if t - seen > SKELETON_TIMEOUT_S or seen > t:
                self._skeleton_seen.pop(other)
                self.skeletons.pop(other, None)
                self._framed.pop(("skeleton", other), None)
                self._bump("skeleton")
        tracked = {name: xyz[i] for i, name in enumerate(names) if confidence[i] > 0}

        def place(T):
            joints = {name: T[:3, :3] @ p + T[:3, 3] for name, p in tracked.items()}
            bones = tuple((a, b) for a, b in BONES if a in joints and b in joints)
            self.skeletons[body] = Skeleton(joints, bones)
            self._bump("skeleton")

        self._place(("skeleton", body), msg.frame, place)

    @property
    def skeleton(self) -> Optional[Skeleton]:
        """The most recently heard body's skeleton."""
        if not self._skeleton_seen:
            return None
        body = max(self._skeleton_seen, key=self._skeleton_seen.get)
        return self.skeletons.get(body)

    # -- the camera --------------------------------------------------------------------------
    def _on_image(self, channel, msg, t):
        """Only the header: the frustum needs the intrinsics, never the pixels."""
        camera = channel.rsplit("_", 1)[0].lower()
        if float(msg.fx) == 0.0 and float(msg.fy) == 0.0:
            return                              # 0 = unknown (image_t): no frustum from this image
        try:
            k = Intrinsics.from_message(msg)
        except ImageError as error:
            raise Refused(str(error)) from None
        if max(k.width, k.height) > MAX_IMAGE_SIDE_PX:
            raise Refused(f"an image of {k.width}x{k.height} pixels")
        previous = self._intrinsics.get(camera)
        if previous is not None and previous[1].matches(k) and previous[0] == msg.frame:
            return
        self._intrinsics[camera] = (msg.frame, k)
        self._update_frustums_from_frames()

    def _update_frustums_from_frames(self):
        for camera, (image_frame, k) in self._intrinsics.items():
            frame = f"{camera}_rgb_optical"
            if self.frames is None:
                continue
            if not self.frames.has(frame):
                frame = image_frame
            try:
                pose = self._in_base(frame)
            except Refused as error:
                self._refuse(f"{camera.upper()} frustum", str(error))
                continue
            if pose is None:
                continue
            old = self.frustums.get(camera)
            if old is None or not np.allclose(old.pose, pose) or not old.intrinsics.matches(k):
                self.frustums[camera] = Frustum(camera, pose, k)
                self._bump("frustum")

    @property
    def frustum(self) -> Optional[Frustum]:
        """The Kinect's frustum (or the first camera's), None until FRAMES and an image were heard."""
        return self.frustums.get(self.camera.lower()) or next(iter(self.frustums.values()), None)

    # -- heartbeats ------------------------------------------------------------------------------
    def _on_heartbeat(self, channel, msg, t):
        name = _name(msg.name, "name")
        if name not in self.heartbeats and len(self.heartbeats) >= MAX_NODES:
            raise Refused(f"node {name!r}: {MAX_NODES} nodes known already")
        self.heartbeats[name] = (t, msg)
        self._bump("heartbeats")


class _AsIfInRoot:
    """An obstacle list read as if in the planner's frame: what obstacles_from_message checks of
    it (shapes, sizes, poses) without its refusal of the list's frame, which the view places."""

    def __init__(self, msg):
        self.seq, self.obstacles, self.frame = msg.seq, msg.obstacles, ""


def _core_obstacle(o, T):
    """The _core.Obstacle of the drawn obstacle `o` at the pose T: the planner's reading of each
    shape (a cylinder as its enclosing capsule)."""
    from workcell import _core
    if o.shape == "sphere":
        return _core.Obstacle.sphere(T[:3, 3], o.radius)
    if o.shape in ("capsule", "cylinder"):
        return _core.Obstacle.capsule(T, o.half_length, o.radius)
    if o.shape == "box":
        return _core.Obstacle.box(T, np.array(o.half_extents, dtype=float))
    return _core.Obstacle.plane(T)


def _shape_names():
    from workcell.planning.node import shape_names
    return shape_names()


def _same_points(a, b) -> bool:
    if len(a) != len(b):
        return False
    return all(x.capsule == y.capsule and x.obstacle == y.obstacle and x.active == y.active
               and x.distance == y.distance for x, y in zip(a, b))
