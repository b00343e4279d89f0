"""Program files: the one YAML format for what a person taught the cell (kinesthetic teaching,
teleoperation, or a text editor), read strictly and written atomically.

    format: workcell-program/1
    name: taught_path
    waypoints:                       # in order of teaching; names unique
      - name: p1
        joints: [q1, q2, q3, q4, q5, q6]                         # rad
        tcp: {position: [x, y, z], orientation: [w, x, y, z]}   # base_link, m
    steps:                           # executed in order
      - move: p1                     # joint move to a waypoint (MODE_JOINT_TARGET)
        speed: 0.5                   # (0, 1] fraction of the joint speed limits (optional)
      - path: [p2, p3, p4]           # TCP through the waypoints on lines with blends
        speed: 0.1                   # m/s TCP (optional)
        blend: 0.01                  # m corner blend (optional, 0 = stop at each point)
      - gripper: open                # open | close | {width: 0.04, force: 20, speed: 0.02}
      - wait: 0.5                    # s

    prog = program.load(path)        # ProgramError "FILE:LINE: what" for anything wrong
    prog.add_waypoint("p9", joints, T)
    prog.steps.append(program.Move("p9"))
    program.save(prog, path)         # whole or not at all; a stable, readable layout

A file is untrusted: every fault — not UTF-8, malformed or truncated YAML, a repeated or unknown
key, a missing field, a wrong type or size, a non-finite number, a quaternion that is not of unit
length, a duplicate or unknown waypoint name, a speed or blend out of range — is one ProgramError
naming the file and line. With a robot model, `load` also checks that each waypoint's joints lie
within the joint limits and that its tcp is where its joints put the TCP (a hand edit of one and
not the other would otherwise move the arm somewhere nobody taught).

Which part of a waypoint a step uses: `move` goes to its joints; `path` moves the TCP through its
tcp poses (the joints seed the inverse kinematics, so the arm keeps the taught configuration).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import yaml

from workcell import config
from workcell.files import write_atomically
from workcell.geometry import matrix_quaternion, quaternion_matrix

FORMAT = "workcell-program/1"
NUM_JOINTS = 6

# What a step may ask for. The path speed is the TCP's along the lines; the controller's own
# Cartesian limits still apply on top (rt_controller clamps the TCP speed).
MAX_PATH_SPEED = 1.0          # m/s
MAX_BLEND = 0.2               # m: a corner blend longer than this is no corner any more
MAX_WAIT = 3600.0             # s
# The gripper (sim_bridge's LEHF20K2 spec, docs/scenes.md `gripper`): stroke, pushing force range
# (0 = a positioning move, no pushing), finger speed.
GRIPPER_MAX_WIDTH = 0.048     # m
GRIPPER_FORCE_RANGE = (11.0, 28.0)  # N
GRIPPER_MAX_SPEED = 0.1       # m/s
GRIPPER_DEFAULT_SPEED = 0.02  # m/s
GRIPPER_CLOSE_FORCE = 20.0    # N: `close` pushes the fingers shut with this force
# A quaternion typed by hand to four decimals is within 1e-3 of unit length; one further off is
# not a rotation somebody meant.
QUATERNION_TOLERANCE = 1e-3
# `load(robot=...)`: a waypoint's tcp against the forward kinematics of its joints.
FK_POSITION_TOLERANCE = 1e-3   # m
FK_ANGLE_TOLERANCE = 0.01      # rad

NAME_CHARACTERS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


class ProgramError(config.ConfigError):
    """A program that cannot be used; the message is `FILE:LINE: what` (or `what` for one built
    in memory)."""


@dataclasses.dataclass(eq=False)
class Waypoint:
    """A taught pose: the joints (rad) and the TCP pose (4x4, base_link) they give."""
    name: str
    joints: np.ndarray
    tcp: np.ndarray
    line: int = dataclasses.field(default=0, compare=False)

    @property
    def position(self) -> np.ndarray:
        return self.tcp[:3, 3].copy()

    @property
    def quaternion(self) -> np.ndarray:
        """w, x, y, z; w >= 0 (the same rotation as -q, written one way)."""
        q = np.asarray(matrix_quaternion(self.tcp[:3, :3]), float)
        return -q if q[0] < 0 else q

    def __eq__(self, other):
        return (isinstance(other, Waypoint) and self.name == other.name
                and np.array_equal(self.joints, other.joints) and np.array_equal(self.tcp, other.tcp))


@dataclasses.dataclass
class Move:
    """Joint move to a waypoint's joints (MODE_JOINT_TARGET); speed: fraction of the joint speed
    limits, None = the executor's default."""
    target: str
    speed: float | None = None
    line: int = dataclasses.field(default=0, compare=False)


@dataclasses.dataclass
class Path_:
    """The TCP through the waypoints' poses on straight lines (orientation by slerp), from where
    the arm is; speed m/s (None = default); blend m (None = default; 0 = rest at every point)."""
    points: list
    speed: float | None = None
    blend: float | None = None
    line: int = dataclasses.field(default=0, compare=False)


@dataclasses.dataclass
class Gripper:
    """`open` (full stroke), `close` (push shut with GRIPPER_CLOSE_FORCE) or a width and force
    (0 = a positioning move)."""
    action: str | None = None     # "open", "close", or None for width/force
    width: float | None = None
    force: float | None = None
    speed: float | None = None
    line: int = dataclasses.field(default=0, compare=False)

    def command(self) -> tuple:
        """(width m, force N, speed m/s) of the GRIPPER_COMMAND."""
        speed = self.speed if self.speed is not None else GRIPPER_DEFAULT_SPEED
        if self.action == "open":
            return GRIPPER_MAX_WIDTH, 0.0, speed
        if self.action == "close":
            return 0.0, GRIPPER_CLOSE_FORCE, speed
        return self.width, self.force or 0.0, speed


@dataclasses.dataclass
class Wait:
    seconds: float
    line: int = dataclasses.field(default=0, compare=False)


# The name the format uses for the path step (the class is Path_ so as not to shadow pathlib).
PathStep = Path_
STEP_KINDS = ("move", "path", "gripper", "wait")


@dataclasses.dataclass
class Program:
    name: str
    waypoints: list = dataclasses.field(default_factory=list)
    steps: list = dataclasses.field(default_factory=list)
    file: str = dataclasses.field(default="", compare=False)

    def waypoint(self, name: str) -> Waypoint:
        for w in self.waypoints:
            if w.name == name:
                return w
        raise ProgramError(f"{self.file + ': ' if self.file else ''}no waypoint named {name!r}")

    def names(self) -> list:
        return [w.name for w in self.waypoints]

    def add_waypoint(self, name, joints, tcp) -> Waypoint:
        """Append a waypoint (joints rad, tcp a 4x4 base_link pose); ProgramError for a name
        already taken or not a plain word, or values of the wrong size or not finite."""
        check_name(name)
        if name in self.names():
            raise ProgramError(f"waypoint name {name!r} is taken already (names are unique)")
        q = np.array(joints, dtype=float).reshape(-1)
        T = np.array(tcp, dtype=float)
        if q.shape != (NUM_JOINTS,) or not np.all(np.isfinite(q)):
            raise ProgramError(f"waypoint {name!r}: joints must be {NUM_JOINTS} finite numbers, got {joints!r}")
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ProgramError(f"waypoint {name!r}: tcp must be a finite 4x4 pose")
        R = T[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise ProgramError(f"waypoint {name!r}: tcp's rotation is not a rotation matrix")
        w = Waypoint(name, q, _rigid(T))
        self.waypoints.append(w)
        return w

    def next_name(self, prefix="p") -> str:
        """The first of prefix1, prefix2, ... not taken."""
        taken, i = set(self.names()), 1
        while f"{prefix}{i}" in taken:
            i += 1
        return f"{prefix}{i}"

    def check(self):
        """ProgramError when a step names a waypoint that does not exist (after edits in memory)."""
        names = set(self.names())
        for step in self.steps:
            for name in step_targets(step):
                if name not in names:
                    raise ProgramError(_at(self.file, step.line, f"step names waypoint {name!r}, which is not "
                                                                   f"among the waypoints ({', '.join(sorted(names)) or 'none'})"))


def step_targets(step) -> list:
    if isinstance(step, Move):
        return [step.target]
    if isinstance(step, Path_):
        return list(step.points)
    return []


def check_name(name):
    if not isinstance(name, str) or not name or not set(name) <= NAME_CHARACTERS:
        raise ProgramError(f"waypoint name {name!r}: must be a plain word (letters, digits, _ - .)")


def _rigid(T) -> np.ndarray:
    """The pose with its rotation made exactly orthonormal (through the quaternion), so that a
    saved and re-read waypoint is the same pose."""
    out = np.eye(4)
    out[:3, :3] = quaternion_matrix(*_unit(matrix_quaternion(np.asarray(T)[:3, :3])))
    out[:3, 3] = np.asarray(T)[:3, 3]
    return out


def _unit(q) -> np.ndarray:
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def _at(file, line, what) -> str:
    place = f"{file}:{line}" if file and line else file
    return f"{place}: {what}" if place else what


# ---- reading ---------------------------------------------------------------------------------------

def load(path, robot=None) -> Program:
    """The program in file `path`; ProgramError `FILE:LINE: what` for anything wrong. With
    `robot` (workcell._core.Robot) also the joint limits and the joints/tcp agreement."""
    text = config.read_text(path, error=ProgramError)
    return loads(text, str(path), robot)


def loads(text: str, name: str = "<program>", robot=None) -> Program:
    """The program in YAML `text`; `name` stands for the file in messages."""
    try:
        root = config.from_text(text, name)
        prog = _read(root, name)
        root.finish()
    except ProgramError:
        raise
    except config.ConfigError as e:
        raise ProgramError(str(e)) from None
    if robot is not None:
        check_against_robot(prog, robot)
    return prog


def _read(root: config.Section, name: str) -> Program:
    fmt = root.text("format")
    if fmt != FORMAT:
        root.fail("format", f"must be {FORMAT!r} (a workcell program file), got {fmt!r}")
    prog = Program(root.text("name"), file=name)
    seen = {}
    for w in root.sections("waypoints"):
        wname = w.text("name")
        try:
            check_name(wname)
        except ProgramError as e:
            w.fail("name", str(e).split(": ", 1)[1])
        if wname in seen:
            w.fail("name", f"waypoint {wname!r} is named twice (first at line {seen[wname]}); names are unique")
        seen[wname] = w.line_of("name")
        joints = w.numbers("joints", NUM_JOINTS)
        tcp = w.section("tcp")
        position = tcp.numbers("position", 3)
        q = np.array(tcp.numbers("orientation", 4))
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            tcp.fail("orientation", f"must be a unit quaternion [w, x, y, z], got length {norm:.6g}")
        T = np.eye(4)
        T[:3, :3] = quaternion_matrix(*_unit(q))
        T[:3, 3] = position
        prog.waypoints.append(Waypoint(wname, np.array(joints), T, line=w.line))
    names = set(seen)
    listed = ", ".join(seen) or "none"

    def known(section, key, value, line=None):
        if not isinstance(value, str) or not value:
            section.fail(key, f"must be a waypoint name, got {value!r}", line)
        if value not in names:
            section.fail(key, f"names waypoint {value!r}, which is not among the waypoints ({listed})", line)
        return value

    for s in root.sections("steps"):
        kinds = [k for k in STEP_KINDS if k in s.data]
        if len(kinds) != 1:
            got = " and ".join(kinds) if kinds else "none of them (keys: " + ", ".join(map(str, s.keys())) + ")"
            s.fail(None, f"a step is one of {', '.join(STEP_KINDS)}; got {got}")
        kind = kinds[0]
        line = s.line_of(kind)
        if kind == "move":
            prog.steps.append(Move(known(s, "move", s.raw("move")), s.number("speed", None, low=0.0, high=1.0), line))
            if prog.steps[-1].speed == 0.0:
                s.fail("speed", "must lie in (0, 1] (a fraction of the joint speed limits), got 0")
        elif kind == "path":
            points = s.raw("path")
            if isinstance(points, str):
                points = [points]
            if not isinstance(points, list) or not points:
                s.fail("path", f"must be a list of waypoint names, got {points!r}")
            for i, p in enumerate(points):
                known(s, f"path[{i}]", p, line)
            speed = s.number("speed", None, low=0.0, high=MAX_PATH_SPEED)
            if speed == 0.0:
                s.fail("speed", f"must lie in (0, {MAX_PATH_SPEED:g}] m/s, got 0")
            blend = s.number("blend", None, low=0.0, high=MAX_BLEND)
            prog.steps.append(Path_(list(points), speed, blend, line))
        elif kind == "gripper":
            value = s.raw("gripper")
            if isinstance(value, str):
                if value not in ("open", "close"):
                    s.fail("gripper", f"must be open, close or {{width: m, force: N}}, got {value!r}")
                prog.steps.append(Gripper(value, speed=_gripper_speed(s), line=line))
            elif isinstance(value, dict):
                g = s.section("gripper")
                width = g.number("width", low=0.0, high=GRIPPER_MAX_WIDTH)
                force = g.number("force", 0.0, low=0.0, high=GRIPPER_FORCE_RANGE[1])
                if 0.0 < force < GRIPPER_FORCE_RANGE[0]:
                    g.fail("force", f"must be 0 (positioning) or in [{GRIPPER_FORCE_RANGE[0]:g}, "
                                    f"{GRIPPER_FORCE_RANGE[1]:g}] N, got {force:g}")
                speed = g.number("speed", None, low=0.0, high=GRIPPER_MAX_SPEED)
                if speed == 0.0:
                    g.fail("speed", f"must lie in (0, {GRIPPER_MAX_SPEED:g}] m/s, got 0")
                prog.steps.append(Gripper(None, width, force if g.data.get("force") is not None else None, speed, line))
            else:
                s.fail("gripper", f"must be open, close or {{width: m, force: N}}, got {value!r}")
        else:
            prog.steps.append(Wait(s.number("wait", low=0.0, high=MAX_WAIT), line))
    return prog


def _gripper_speed(s):
    speed = s.number("speed", None, low=0.0, high=GRIPPER_MAX_SPEED)
    if speed == 0.0:
        s.fail("speed", f"must lie in (0, {GRIPPER_MAX_SPEED:g}] m/s, got 0")
    return speed


def check_against_robot(prog: Program, robot):
    """ProgramError at the waypoint's line when its joints are outside the robot's limits or its
    tcp is not where the joints put the TCP."""
    model = robot.model
    lower, upper = np.asarray(model.lower_limits), np.asarray(model.upper_limits)
    for w in prog.waypoints:
        for i, q in enumerate(w.joints):
            if not lower[i] <= q <= upper[i]:
                raise ProgramError(_at(prog.file, w.line, f"waypoint {w.name!r}: joint_{i + 1} = {q:.4f} rad is "
                                                           f"outside its limits [{lower[i]:.4f}, {upper[i]:.4f}]"))
        T = np.asarray(robot.frame_pose(w.joints))
        dp = float(np.linalg.norm(T[:3, 3] - w.tcp[:3, 3]))
        da = rotation_angle(T[:3, :3].T @ w.tcp[:3, :3])
        if dp > FK_POSITION_TOLERANCE or da > FK_ANGLE_TOLERANCE:
            raise ProgramError(_at(prog.file, w.line,
                                   f"waypoint {w.name!r}: its tcp is {dp * 1e3:.1f} mm and {math.degrees(da):.2f} deg "
                                   "from where its joints put the TCP (edit both, or delete one and re-teach)"))


def rotation_angle(R) -> float:
    """The angle (rad) of rotation matrix R."""
    return float(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))))


# ---- writing ---------------------------------------------------------------------------------------

def _flow_list(values, digits):
    return [round(float(v), digits) for v in values]


class _Dumper(yaml.SafeDumper):
    pass


class _Flow(list):
    """A list written on one line: [a, b, c]."""


class _FlowMap(dict):
    """A mapping written on one line: {position: [...], orientation: [...]}."""


_Dumper.add_representer(_Flow, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))
_Dumper.add_representer(_FlowMap, lambda d, v: d.represent_mapping("tag:yaml.org,2002:map", v.items(), flow_style=True))


def to_document(prog: Program) -> dict:
    """The program as the plain mapping save() writes (key order fixed)."""
    waypoints = []
    for w in prog.waypoints:
        waypoints.append({
            "name": w.name,
            "joints": _Flow(_flow_list(w.joints, 9)),
            "tcp": _FlowMap(position=_Flow(_flow_list(w.position, 9)), orientation=_Flow(_flow_list(w.quaternion, 9))),
        })
    steps = []
    for s in prog.steps:
        if isinstance(s, Move):
            d = {"move": s.target}
            if s.speed is not None:
                d["speed"] = float(s.speed)
        elif isinstance(s, Path_):
            d = {"path": _Flow(s.points)}
            if s.speed is not None:
                d["speed"] = float(s.speed)
            if s.blend is not None:
                d["blend"] = float(s.blend)
        elif isinstance(s, Gripper):
            if s.action is not None:
                d = {"gripper": s.action}
                if s.speed is not None:
                    d["speed"] = float(s.speed)
            else:
                g = _FlowMap(width=float(s.width))
                if s.force is not None:
                    g["force"] = float(s.force)
                if s.speed is not None:
                    g["speed"] = float(s.speed)
                d = {"gripper": g}
        elif isinstance(s, Wait):
            d = {"wait": float(s.seconds)}
        else:
            raise ProgramError(f"step {s!r}: not a program step")
        steps.append(d)
    return {"format": FORMAT, "name": prog.name, "waypoints": waypoints, "steps": steps}


def dumps(prog: Program) -> str:
    """The YAML text of a program: stable key order, one waypoint's values per line. Positions
    and joints to 1e-9 (a nanometre, a nanoradian): far below anything the arm does, and a
    saved program reads back as the same program."""
    prog.check()
    return yaml.dump(to_document(prog), Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=120)


def save(prog: Program, path) -> Path:
    """Write the program to `path` whole or not at all (workcell.files.write_atomically)."""
    return write_atomically(path, dumps(prog))
