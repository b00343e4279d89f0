"""The drive panel: the one place where a person in the browser moves the robot — the 6-DoF gizmo at
the TCP and the deadman that arms it, the joint jog sliders, and the buttons record waypoint,
replay program, stop and servo reset (thesis section 3.4, Fig. 3.15: the VR scene's controller,
here a mouse).

Nothing here is trusted more than any other client: targets go out on TELEOP_TARGET through
cell.stream.TargetStream (the controller's session, seq, the cell's MAC), commands through the
view's ControllerClient, and the controller checks both as it checks every device's (joint limits,
the workspace zones, reach, the collision filter). A refusal comes back in words — the Ack's
rejection, CONTROLLER_STATUS.stream_rejection, a CellError — and is shown in the panel.

Threads (workcell.view.live): viser calls the callbacks below on its own threads; they only store
what the operator asked for under `_lock`, or post an action to the bus thread. The bus thread
sends: `_tick`, a node timer at STREAM_HZ of the node's clock, streams the target while the
deadman is on and places the gizmo and the sliders at the arm while it is off; posted actions
enter the stream mode, replay a program, reset the servo. The stream is renewed on the node's
timer, not on the browser's events, so that a target goes out at a steady rate whether or not the
mouse moves — and when the view dies or stalls, the stream stops and the controller's stream
timeout (0.1 s) brings the arm to rest.

The joint sliders stream TARGET_JOINTS in the same MODE_STREAM, not MODE_JOINT_TARGET commands:
the stream keeps the deadman and the stale-stream stop for them too, switching between gizmo and
sliders needs no mode change, and the controller's jerk-limited generator takes each new slider
value from wherever the joints are; a MODE_JOINT_TARGET per slider step would be a command to wait
for at every step, and a rest-to-rest move that no deadman or timeout ends.

Stop is handled by the tick too, not by the action queue: a replay blocks that queue while it
runs, and the tick still fires inside the replay's waits (they spin the node).

Several arms (a view of LEFT_/RIGHT_ robots, workcell.view.live): the panel drives one robot at a
time, through that robot's ControllerClient and on its TELEOP_TARGET. A **Robot** menu appears at
the top of the folder once the view knows more than one robot (or the one it drives has a prefix);
the default is the single one, else the unprefixed one, else the first heard. The choice changes
only while the deadman is off and nothing replays. The gizmo is in the scene's root (the world of
a two-arm cell), so it is placed at base @ TCP and its pose is taken back into the robot's base
before it is streamed.
"""
from __future__ import annotations

import dataclasses
import datetime
import logging
import math
import threading
import time
from pathlib import Path

import numpy as np

from workcell import lcmtypes, paths
from workcell.cell.clients import CellError
from workcell.cell.stream import TargetStream
from workcell.geometry import matrix_quaternion, quaternion_matrix
from workcell.programming import program as P
from workcell.programming import run as R
from workcell.programming.teleop import WaypointRecorder, teleop_program

log = logging.getLogger("workcell.view.drive")

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t

# 50 Hz: five targets inside the controller's 0.1 s stream timeout, so one late tick on a busy
# host does not stop the arm; more would only load the bus.
STREAM_HZ = 50.0
# After the deadman is released: targets with deadman false this long (the controller brakes and
# holds on the first), then MODE_HOLD, so the controller rests in a plain hold instead of a
# stream gone stale.
RELEASE_SECONDS = 0.3
# The gizmo and the sliders follow the arm while the deadman is off; re-placed only when the arm
# moved this far (each placement is a websocket message to every browser).
FOLLOW_POSITION = 2e-4        # m
FOLLOW_ANGLE = 2e-3           # rad
FOLLOW_JOINT = math.radians(0.1)
# The panel's text at this fraction of the tick rate (a person reads a few times a second).
PANEL_EVERY = 5
GIZMO_NAME = "/drive/gizmo"
GIZMO_SCALE = 0.15            # m: the arrows' length, about the hand's size at the flange
JOG_STEP_DEG = 0.5            # the sliders' step (the arrow keys move by it)
SLIDER_GRACE_S = 0.5          # a slider the operator moved is not placed back at the arm this long
MAX_LISTED = 12               # waypoints listed by name in the panel (all are kept)

MODE_NAMES = {getattr(CMD, n): n[len("MODE_"):] for n in dir(CMD) if n.startswith("MODE_")}
STATE_NAMES = {getattr(STATUS, n): n[len("STATE_"):] for n in dir(STATUS) if n.startswith("STATE_")}


def gizmo_pose(wxyz, position) -> np.ndarray:
    """The 4x4 pose of the gizmo from what the browser reported (quaternion w, x, y, z; position
    m); ValueError for a non-finite value or a quaternion that is no rotation. The browser's
    float32 quaternion is normalised here, so the rotation is orthonormal to rounding."""
    q = np.asarray(wxyz, dtype=float).ravel()
    p = np.asarray(position, dtype=float).ravel()
    if q.size != 4 or p.size != 3:
        raise ValueError(f"the gizmo reported {q.size} quaternion and {p.size} position values, not 4 and 3")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p))):
        raise ValueError("the gizmo reported a non-finite pose")
    norm = float(np.linalg.norm(q))
    if not 0.5 < norm < 2.0:
        raise ValueError(f"the gizmo reported a quaternion of norm {norm:.3g}: no rotation")
    T = np.eye(4)
    T[:3, :3] = quaternion_matrix(*(q / norm))
    T[:3, 3] = p
    return T


def moved(A, B, position=FOLLOW_POSITION, angle=FOLLOW_ANGLE) -> bool:
    """Whether poses A and B (4x4) differ by more than `position` m or `angle` rad."""
    if np.linalg.norm(A[:3, 3] - B[:3, 3]) > position:
        return True
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c))) > angle


def status_text(s, *, engaged, replaying=False, channel="CONTROLLER_STATUS") -> str:
    """The panel's line on the controller: mode, state, the deadman, what limits it now."""
    if s is None:
        return f"**no {channel} yet** (is rt_controller running on this bus?)"
    mode = MODE_NAMES.get(s.mode, str(s.mode))
    state = STATE_NAMES.get(s.state, str(s.state))
    parts = [f"mode **{mode}**, {state.lower()}",
             "replaying" if replaying else ("**deadman ON: streaming**" if engaged else "deadman off")]
    if s.state == STATUS.STATE_STOPPED:
        parts.append("STOPPED: press Servo reset to go on")
    if s.safety_text:
        parts.append(s.safety_text)
    return " · ".join(parts)


def waypoint_text(waypoints, pending=False) -> str:
    """The panel's list of the recorded waypoints (the latest MAX_LISTED by name)."""
    if not waypoints and not pending:
        return "no waypoints recorded"
    lines = []
    for w in waypoints[-MAX_LISTED:]:
        x, y, z = w.tcp[:3, 3]
        lines.append(f"- {w.name}: ({x:.3f}, {y:.3f}, {z:.3f}) m" + ("" if w.settled else " (arm still moving)"))
    if len(waypoints) > MAX_LISTED:
        lines.insert(0, f"- ... {len(waypoints) - MAX_LISTED} earlier")
    if pending:
        lines.append("- recording ...")
    return f"{len(waypoints)} waypoint(s):\n" + "\n".join(lines)


def program_path(directory, now=None) -> Path:
    """A fresh file name for a replayed program in `directory`: teleop-YYYYmmdd-HHMMSS.yaml (UTC),
    -2, -3 ... when that second already has one."""
    now = now or datetime.datetime.now(datetime.timezone.utc)
    stem = "teleop-" + now.strftime("%Y%m%d-%H%M%S")
    path, k = Path(directory) / f"{stem}.yaml", 1
    while path.exists():
        k += 1
        path = Path(directory) / f"{stem}-{k}.yaml"
    return path


@dataclasses.dataclass
class _Asked:
    """What the operator asked for, written by viser's threads, read by the bus thread (under the
    panel's lock)."""
    deadman: bool = False
    pose: np.ndarray | None = None      # the gizmo's pose (deadman on, the latest drag)
    joints: np.ndarray | None = None    # the sliders' joints (rad), when they were moved last
    source: str = "pose"                # which of the two is the target: "pose" or "joints"
    robot: str | None = None            # the channel prefix of the robot picked in the menu
    dragging: bool = False
    holder: int | None = None           # the viser client that turned the deadman on
    waypoint: bool = False
    stop: bool = False


class DrivePanel:
    """The drive controls of the live view `live` (workcell.view.live.LiveView: `.node`,
    `.controller`, `.server`, `.post`); see the module docstring.

    `key_file`: the cell's command key for the targets (default: the view's controller's key).
    `program_dir`: where replayed programs are written (default logs/programs of the checkout).
    Readable on the bus thread: `engaged` (streaming), `stream` (TargetStream), `recorder`
    (WaypointRecorder), `message` (the latest thing said to the operator), `last_program` (the
    path of the latest program written), `last_report` (its RunReport)."""

    def __init__(self, live, *, key_file=None, program_dir=None, stream_hz=STREAM_HZ, gizmo_scale=GIZMO_SCALE):
        self.live = live
        self.node = live.node
        self.controller = live.controller
        self.server = live.server
        self._key_file = key_file
        # A LiveView of several robots has these; a view of one robot (and the tests' stand-in) not.
        self._controller_for = getattr(live, "controller_for", None)
        self._state = getattr(live, "state", None)
        self.prefix = self.controller.channels.prefix     # the robot driven
        self._base = np.eye(4)         # its base frame in the scene's root (the gizmo's frame)
        self.robot_menu = None         # the Robot menu, once there is a choice
        self._menu = {}                # its labels -> channel prefixes
        self.robot = getattr(live, "robot", None)
        if self.robot is None:
            from workcell import _core
            self.robot = _core.Robot()
        self.program_dir = Path(program_dir) if program_dir is not None else paths.ROOT / "logs" / "programs"
        self.stream = TargetStream(self.node, self.controller, key_file=key_file)
        self.recorder = WaypointRecorder(self.node, self.controller, key=self.stream.key, on_record=self._on_record)
        self._lock = threading.Lock()
        self._asked = _Asked()
        # The bus thread's own state.
        self.engaged = False
        self.replaying = False
        self.message = ""
        self.last_program = None
        self.last_report = None
        self._target = None            # the last target sent while engaged (4x4 or joints)
        self._release_left = 0         # ticks of deadman-false targets still to send
        self._refused_seen = None
        self._stop_during_replay = False
        self._stream_command = None    # the seq of the MODE_STREAM command the stream runs under
        self._in_tick = False
        self._say_later = ""           # a word from viser's threads, said by the next tick
        self._action_error_seen = ""
        self._tick_error = ""
        self._ticks = 0
        self._shown = {}
        self._build_gui(gizmo_scale)
        self.timer = self.node.every(1.0 / float(stream_hz), self._tick)

    # -- the controls -------------------------------------------------------------------------

    def _build_gui(self, scale):
        gui = self.server.gui
        model = self.robot.model
        self.gizmo = self.server.scene.add_transform_controls(
            GIZMO_NAME, scale=scale, depth_test=False, disable_sliders=True)
        self.gizmo.on_update(self._on_gizmo)
        self.server.on_client_disconnect(self._on_disconnect)
        self._folder = gui.add_folder("Drive")
        with self._folder:
            self.deadman = gui.add_checkbox(
                "Deadman", False,
                hint="On: the gizmo and the sliders move the robot (the target is streamed 50 times a second); "
                     "off: the robot holds and the gizmo returns to the TCP")
            self.deadman.on_update(self._on_deadman)
            self.status_md = gui.add_markdown("")
            self.message_md = gui.add_markdown("")
            self.record_button = gui.add_button("Record waypoint", hint="store where the arm is (after it settles)")
            self.record_button.on_click(self._on_record_click)
            self.replay_button = gui.add_button(
                "Replay program", hint="write the waypoints as a program file and run it (the deadman is released)")
            self.replay_button.on_click(lambda event: self.live.post(self._replay))
            self.clear_button = gui.add_button("Clear waypoints")
            self.clear_button.on_click(lambda event: self.live.post(self._clear))
            self.stop_button = gui.add_button("Stop", color="red", hint="release the deadman and hold (MODE_HOLD)")
            self.stop_button.on_click(self._on_stop_click)
            self.reset_button = gui.add_button(
                "Servo reset", hint="after a stop (an alarm): clear it and servo on again (MODE_HOLD with alarm_reset)")
            self.reset_button.on_click(lambda event: self.live.post(self._reset))
            self.waypoints_md = gui.add_markdown(waypoint_text([]))
        with gui.add_folder("Joint jog"):
            self.sliders = []
            # Per slider: the value this side last put there, and since when (monotonic s) the
            # slider has shown another (the operator's hand, its callback not yet run).
            self._placed, self._touched_since = {}, {}
            for i, name in enumerate(model.joint_names):
                # Inside the URDF limits to the slider's 0.1 degree (the controller refuses a joint
                # target beyond them).
                lo = math.ceil(math.degrees(model.lower_limits[i]) * 10.0) / 10.0
                hi = math.floor(math.degrees(model.upper_limits[i]) * 10.0) / 10.0
                slider = gui.add_slider(f"{name} °", min=lo, max=hi, step=JOG_STEP_DEG,
                                        initial_value=0.0, hint="with the deadman on: stream this joint target")
                slider.on_update(self._on_slider)
                self.sliders.append(slider)

    # viser's threads: store what was asked, or post; nothing here sends or waits.

    def _on_deadman(self, event):
        if event.client is None:      # our own placement of the value (the bus thread)
            return
        on = bool(self.deadman.value)
        with self._lock:
            self._asked.deadman = on
            self._asked.holder = event.client_id if on else None
        if on:
            self.live.post(self._engage)

    def _on_disconnect(self, client):
        # A closed tab or a lost connection cannot hold the deadman: the view would go on
        # streaming the last gizmo pose for nobody.
        with self._lock:
            if self._asked.deadman and client.client_id == self._asked.holder:
                self._asked.deadman = False
                self._say_later = "the browser holding the deadman disconnected: released, the robot holds"

    def _on_gizmo(self, event):
        if event.client is None:
            return
        with self._lock:
            if event.phase == "start":
                self._asked.dragging = True
            elif event.phase == "end":
                self._asked.dragging = False
            if not self._asked.deadman:
                return
            try:
                self._asked.pose = self._in_robot_base(gizmo_pose(event.target.wxyz, event.target.position))
                self._asked.source = "pose"
            except ValueError as error:
                self._say_later = f"gizmo ignored: {error}"

    def _on_slider(self, event):
        if event.client is None:
            return
        with self._lock:
            if not self._asked.deadman:
                return                 # the tick puts the slider back at the arm
            self._asked.joints = np.radians([s.value for s in self.sliders])
            self._asked.source = "joints"

    def _on_record_click(self, event):
        with self._lock:
            self._asked.waypoint = True

    def _on_robot_menu(self, event):
        if event.client is None:      # our own placement of the value (the bus thread)
            return
        with self._lock:
            self._asked.robot = self._menu.get(self.robot_menu.value)

    def _on_stop_click(self, event):
        with self._lock:
            self._asked.stop = True
            self._asked.deadman = False

    # -- the bus thread: the tick -----------------------------------------------------------

    def _tick(self):
        if self._in_tick:              # a wait inside the tick (Stop's) spins the node: no nesting
            return
        self._in_tick = True
        try:
            self._step()
        except Exception as error:     # a bug: said in one line (the log has the traceback), the tick goes on
            text = f"the drive panel failed: {type(error).__name__}: {error}"
            if text != self._tick_error:    # once per kind, not 50 times a second
                self._tick_error = text
                log.exception("the drive panel's tick failed")
                self.say(text)
        finally:
            self._in_tick = False

    def _step(self):
        self._choose_robot()
        with self._lock:
            asked = dataclasses.replace(self._asked)
            self._asked.waypoint = False
            self._asked.stop = False
            said, self._say_later = self._say_later, ""
        s = self.controller.status
        if asked.stop:
            self._stop()
        elif self.engaged and not asked.deadman:
            self._release(said or "deadman released: the robot holds")
            said = ""
        elif self.engaged and s is not None and (s.state == STATUS.STATE_STOPPED or s.command_seq != self._stream_command):
            # The stream has no taker any more: stopped (an alarm), another client's command, a
            # restarted controller. Streaming on would move the arm the moment someone re-enters.
            self._release(f"the controller stopped ({s.safety_text or 'no reason given'}): deadman released; "
                          "press Servo reset to go on" if s.state == STATUS.STATE_STOPPED else
                          f"the controller left the stream mode (now command {s.command_seq}, "
                          f"mode {MODE_NAMES.get(s.mode, s.mode)}: another client?): deadman released")
        if said:
            self.say(said)
        if self.engaged and s is not None:
            self._send_target(asked)
        elif s is not None and self._release_left > 0:
            # Released: the last target with the deadman off (the controller brakes and holds).
            self._send_released(asked.waypoint)
            self._release_left -= 1
            if self._release_left == 0 and not self.replaying:
                self.live.post(self._hold_after_release)
        elif s is not None and asked.waypoint:
            # The deadman off: the trigger alone, at the arm's TCP (the controller takes a target
            # in any mode; with the deadman off it moves nothing), so the arm's pose is recorded.
            self._send(lambda: self.stream.send_pose(self.controller.tcp(), deadman=False, waypoint=True))
        if s is not None:
            self._follow(asked)
            self._watch_refusals(s)
        self._ticks += 1
        if self._ticks % PANEL_EVERY == 0:
            self._show_status(s)

    def _send_target(self, asked):
        if asked.source == "joints" and asked.joints is not None:
            self._target = np.array(asked.joints)
            self._send(lambda: self.stream.send_joints(self._target, deadman=True, waypoint=asked.waypoint))
        else:
            if asked.pose is not None:
                self._target = asked.pose
            self._send(lambda: self.stream.send_pose(self._target, deadman=True, waypoint=asked.waypoint))

    def _send_released(self, waypoint=False):
        """The last target again with the deadman off (a joint target as joints, else the pose;
        the TCP when none was sent)."""
        T = self._target
        if T is not None and np.shape(T) == (len(self.sliders),):
            self._send(lambda: self.stream.send_joints(T, deadman=False, waypoint=waypoint))
        else:
            T = T if T is not None else self.controller.tcp()
            self._send(lambda: self.stream.send_pose(T, deadman=False, waypoint=waypoint))

    def _send(self, fn):
        try:
            fn()
        except (CellError, ValueError) as error:
            self.say(f"target not sent: {error}")

    def _follow(self, asked):
        """The gizmo at the TCP unless it is the target (deadman on, the gizmo last moved) or in
        the operator's hand; the sliders at the joints unless they are the target."""
        tcp = self.controller.tcp()
        gizmo_is_target = self.engaged and asked.source == "pose"
        if not gizmo_is_target and not asked.dragging and moved(self._gizmo_pose(), tcp):
            self._place_gizmo(tcp)
        if not (self.engaged and asked.source == "joints"):
            q = np.degrees(self.controller.joints())
            now = time.monotonic()
            for i, (slider, value) in enumerate(zip(self.sliders, q)):
                # A slider the operator has just moved is left alone for a moment: viser sets its
                # value before it calls the callback that makes the sliders the target, and a
                # placement in between would throw the operator's step away.
                if i in self._placed and slider.value != self._placed[i]:
                    since = self._touched_since.setdefault(i, now)
                    if now - since < SLIDER_GRACE_S:
                        continue
                self._touched_since.pop(i, None)
                if abs(slider.value - value) > math.degrees(FOLLOW_JOINT):
                    slider.value = float(value)
                self._placed[i] = slider.value

    def _gizmo_pose(self):
        try:
            return self._in_robot_base(gizmo_pose(self.gizmo.wxyz, self.gizmo.position))
        except ValueError:
            return np.full((4, 4), np.inf)

    def _in_robot_base(self, T):
        """A pose of the scene's root (the gizmo's) in the driven robot's base frame."""
        base = self._base
        return T if np.array_equal(base, np.eye(4)) else np.linalg.inv(base) @ T

    def _place_gizmo(self, T):
        """The gizmo at the driven robot's pose T (its base frame), drawn in the scene's root."""
        if not np.array_equal(self._base, np.eye(4)):
            T = self._base @ T
        self.gizmo.position = tuple(float(x) for x in T[:3, 3])
        self.gizmo.wxyz = tuple(float(x) for x in matrix_quaternion(T[:3, :3]))

    # -- which robot is driven (the bus thread) -----------------------------------------------

    def _choose_robot(self):
        """The Robot menu kept to the robots the view shows, the driven robot's base kept to the
        state's, and the operator's choice taken when the deadman is off and nothing replays."""
        state = self._state
        if state is None or self._controller_for is None:
            return
        if self.prefix == "" and state.robot_names is None and len(state.robots) == 1 and "" in state.robots:
            return       # a single arm (the common case, 50 times a second): nothing to choose or place
        with state.lock:
            robots = [(r.label, r.prefix) for r in state.shown_robots()]
            here = state.robot_view(self.prefix)
            base = here.base.copy() if here is not None else np.eye(4)
        if len(robots) > 1 or any(prefix for _, prefix in robots):
            self._update_menu(robots)
        with self._lock:
            chosen = self._asked.robot
        prefixes = [prefix for _, prefix in robots]
        if chosen is None and self.prefix not in prefixes and prefixes:
            # the default: the single robot, else the unprefixed one, else the first heard
            chosen = "" if "" in prefixes else prefixes[0]
        if chosen is not None and chosen != self.prefix and chosen in prefixes:
            if self.engaged or self.replaying or self._release_left > 0:
                with self._lock:
                    self._asked.robot = None
                self._show_choice()
                self.say("release the deadman (and stop a replay) before driving another robot")
            else:
                self._drive(chosen)
                return
        if not np.array_equal(base, self._base):
            with self._lock:
                self._base = base
            if not self.engaged and self.controller.status is not None:
                self._place_gizmo(self.controller.tcp())

    def _drive(self, prefix):
        """Drive the robot of `prefix` from now on: its controller, a stream on its TELEOP_TARGET."""
        self.recorder.close()
        self.controller = self._controller_for(prefix)
        self.prefix = prefix
        self.stream = TargetStream(self.node, self.controller, key_file=self._key_file)
        self.recorder = WaypointRecorder(self.node, self.controller, key=self.stream.key, on_record=self._on_record)
        self._refused_seen, self._target, self._stream_command = None, None, None
        with self._state.lock:
            here = self._state.robot_view(prefix)
            base = here.base.copy() if here is not None else np.eye(4)
        with self._lock:
            self._asked.robot = None
            self._base = base
        self._show_choice()
        if self.controller.status is not None:
            self._place_gizmo(self.controller.tcp())
        self.say(f"driving {self.controller.channels.robot or 'the robot'} "
                 f"({self.controller.channels.controller_command})")

    def _update_menu(self, robots):
        labels = dict(robots)
        if labels == self._menu:
            return
        self._menu = labels
        options = list(labels)
        current = self._label() if self._label() in labels else options[0]
        if self.robot_menu is None:
            with self._folder:
                self.robot_menu = self.server.gui.add_dropdown(
                    "Robot", options, initial_value=current, order=self.deadman.order - 1.0,
                    hint="the robot the gizmo, the sliders and the buttons drive (the deadman off to change)")
            self.robot_menu.on_update(self._on_robot_menu)
        else:
            self.robot_menu.options = options
            self._show_choice()

    def _label(self):
        return self.controller.channels.robot or "robot"

    def _show_choice(self):
        if self.robot_menu is not None and self.robot_menu.value != self._label():
            if self._label() in self.robot_menu.options:
                self.robot_menu.value = self._label()

    def _watch_refusals(self, s):
        if self._refused_seen is None:
            self._refused_seen = s.stream_refused
        elif s.stream_refused != self._refused_seen:
            self._refused_seen = s.stream_refused
            self.say(f"the controller refused a target: {s.stream_rejection}")

    # -- the bus thread: actions --------------------------------------------------------------

    def _engage(self):
        """Deadman on (posted): the arm's TCP as the first target, then MODE_STREAM."""
        with self._lock:
            if not self._asked.deadman or self.engaged:
                return
        s = self.controller.status
        why = None
        if s is None:
            why = f"no {self.controller.channels.controller_status} yet: is rt_controller running on this bus?"
        elif self.replaying:
            why = "a program is replaying: press Stop first"
        if why is None:
            T0 = self.controller.tcp()
            try:
                self.stream.send_pose(T0)
                self._stream_command = self.stream.enter().seq
            except CellError as error:
                why = str(error)
        if why is not None:
            with self._lock:
                self._asked.deadman = False
            self.deadman.value = False
            self.say(f"deadman refused: {why}")
            return
        with self._lock:
            still = self._asked.deadman
            self._asked.pose, self._asked.source, self._asked.joints = T0, "pose", None
        self._target = T0
        self._place_gizmo(T0)
        self.engaged = True
        self._release_left = 0
        self.say("deadman on: drag the gizmo or move a joint slider")
        if not still:                  # released while the mode was being entered
            self._release("deadman released: the robot holds")

    def _release(self, why):
        """Stop streaming the target: deadman-false targets for RELEASE_SECONDS, then MODE_HOLD."""
        self.engaged = False
        self._release_left = max(1, int(round(RELEASE_SECONDS * self.timer_rate)))
        with self._lock:
            self._asked.deadman = False
            self._asked.joints = None
        if self.deadman.value:
            self.deadman.value = False
        tcp = self.controller.tcp()
        self._place_gizmo(tcp)         # the gizmo snaps back to the arm
        self.say(why)

    @property
    def timer_rate(self) -> float:
        return 1.0 / self.timer.period_s

    def _hold_after_release(self):
        s = self.controller.status
        if self.engaged or s is None or s.mode != CMD.MODE_STREAM or s.state == STATUS.STATE_STOPPED:
            return
        self._command(CMD.MODE_HOLD, "hold")

    def _stop(self):
        """Stop (from the tick): the deadman off, and MODE_HOLD now (it replaces a replay's motion)."""
        if self.engaged:
            self._release("stopped: the robot holds")
            self._send_released()
        self._release_left = 0         # the hold command follows at once
        if self.deadman.value:
            self.deadman.value = False
        if self.replaying:
            self._stop_during_replay = True
        if self._command(CMD.MODE_HOLD, "stop"):
            self.say("stopped: the robot holds (MODE_HOLD)")

    def _reset(self):
        """Servo reset (posted): the deadman off, MODE_HOLD with alarm_reset."""
        if self.engaged:
            self._release("servo reset: the deadman released")
            self._send_released()
            self._release_left = 0
        if self._command(CMD.MODE_HOLD, "servo reset", alarm_reset=True):
            self.say("servo reset: the controller took the alarm reset and holds")

    def _command(self, mode, what, **fields) -> bool:
        s = self.controller.status
        if s is None:
            self.say(f"{what}: no {self.controller.channels.controller_status} yet (is rt_controller running?)")
            return False
        if s.state == STATUS.STATE_STOPPED and not fields.get("alarm_reset"):
            # A stopped controller refuses every command but an alarm reset; it holds already.
            self.say(f"{what}: the controller is stopped ({s.safety_text or 'no reason given'}): "
                     "it holds already; press Servo reset to go on")
            return False
        try:
            ack = self.controller.command(mode, **fields)
        except CellError as error:
            self.say(f"{what} not taken: {error}")
            return False
        if not ack.taken:
            self.say(f"the controller refused the {what}: {ack.rejection}")
            return False
        return True

    def _clear(self):
        if self.recorder.pending:
            self.say("a waypoint is being recorded: clear after it")
            return
        self.recorder.waypoints.clear()
        self._show_waypoints()
        self.say("waypoints cleared")

    def _replay(self):
        """Replay (posted): the waypoints as a program file, written whole, then run."""
        if self.replaying:
            return
        if self.recorder.pending:
            self.say("replay: a waypoint is still being recorded (the arm settles first): press again")
            return
        if not self.recorder.waypoints:
            self.say("replay: no waypoints recorded (press Record waypoint first)")
            return
        if self.engaged:
            self._release("replay: the deadman released")
            self._send_released()
        self._release_left = 0         # the program's first command replaces the stream mode
        try:
            prog = teleop_program(list(self.recorder.waypoints))
            self.program_dir.mkdir(parents=True, exist_ok=True)
            path = P.save(prog, program_path(self.program_dir))
        except (ValueError, OSError, P.ProgramError) as error:
            self.say(f"replay: the program could not be written: {error}")
            return
        self.last_program = path
        self.say(f"replaying {path.name} ({len(prog.waypoints)} waypoints)")
        self.replaying, self._stop_during_replay = True, False
        try:
            report = R.run_program(prog, self.controller, robot=self.robot, log=self._progress)
        except (CellError, R.RunError, P.ProgramError, ValueError) as error:
            report = R.RunReport([], error=str(error))
        finally:
            self.replaying = False
        self.last_report = report
        if report.ok:
            self.say(f"replayed {path.name}: {len(report.steps)} steps done")
        elif self._stop_during_replay:
            # The run's own error names the hold as "another process's" command: it was ours.
            where = f" in step {len(report.steps)} ({report.steps[-1].text})" if report.steps else ""
            self.say(f"replay of {path.name} stopped by Stop{where}: the robot holds")
        else:
            self.say(f"replay of {path.name} failed: {report.error}")

    def _progress(self, line):
        self.say(f"replay: {line}")

    # -- what the panel shows ----------------------------------------------------------------

    def _on_record(self, waypoint):
        # Called in a CONTROLLER_STATUS handler (the recorder's): no waiting here.
        self._show_waypoints()
        self.say(f"{waypoint.name} recorded" + ("" if waypoint.settled else " (the arm was still moving)"))

    def say(self, text):
        """Tell the operator `text` (one line, the latest wins); also logged."""
        self.message = text
        log.info("%s", text)
        self._set_markdown(self.message_md, text)

    def _show_status(self, s):
        self._set_markdown(self.status_md, status_text(s, engaged=self.engaged, replaying=self.replaying,
                                                       channel=self.controller.channels.controller_status))
        # An action that failed in the view's queue (LiveView keeps its error): said here too.
        error = getattr(self.live, "last_action_error", "")
        if error and error != self._action_error_seen:
            self._action_error_seen = error
            self.say(f"an action failed: {error}")
        self._show_waypoints()

    def _show_waypoints(self):
        self._set_markdown(self.waypoints_md, waypoint_text(self.recorder.waypoints, self.recorder.pending))

    def _set_markdown(self, handle, text):
        if self._shown.get(id(handle)) != text:    # one websocket message per change, not per tick
            self._shown[id(handle)] = text
            handle.content = text

    def close(self):
        """Stop the tick and the recorder; the stream ends with it (the controller's timeout)."""
        self.timer.cancel()
        self.recorder.close()


__all__ = ["DrivePanel", "gizmo_pose", "moved", "program_path", "status_text", "waypoint_text"]
