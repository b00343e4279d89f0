"""Teleoperation (thesis section 3.4, Figs. 3.13-3.15): input devices that stream a target TCP
pose on TELEOP_TARGET (workcell.cell.stream.TargetStream), and the recorder that turns the
operator's trigger into waypoints of a program file.

- `apply_key(state, key)`: the keyboard jog as a pure function, key -> the next `JogState` (target
  pose, deadman, step) and what happened; `run_keyboard` is the loop around it (keys and the
  status line are passed in, so the terminal stays in cli/teleop.py and tests type keys).
- `WaypointRecorder`: listens on TELEOP_TARGET for the trigger (waypoint = true, from any device of
  the controller's session) and records where the arm settled — its joints and TCP from
  CONTROLLER_STATUS — so the program replays what the arm did, not what was asked of it (an
  unreachable target leaves the arm at the nearest reachable pose; that is the waypoint).
- `ScriptedPoseSource`: a list of (t, pose, deadman, waypoint) played on the controller's time,
  the stream renewed every period in between (the tests' and the bench's operator).
- `teleop_program(...)`: the recorded waypoints as a program: a joint move to the first, then the
  TCP on lines through the others with no blend, so `tools/workcell program run` passes every
  recorded pose exactly.

Deadman on a keyboard: a terminal reports key presses and their auto-repeat, never releases, so
hold-to-run cannot be told from the pause before auto-repeat starts (about 0.5 s) or from a slow
typist. The deadman is therefore a toggle (space), off at the start, off again on any exit of the
loop; the real guard is the controller's: it holds on deadman false and stops smoothly when the
stream goes stale (0.1 s without a target), so a frozen or killed jog stops the arm.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from workcell import lcmtypes
from workcell.cell.clients import pose_matrix
from workcell.cell import command_key
from workcell.cell.stream import CHANNEL, TARGET

STATUS = lcmtypes.controller_status_t

# Jog steps: the defaults, and the range +/- move them within (a step under 0.1 mm is below
# what the servo holds; one over 50 mm is a jump, not a jog).
DEFAULT_STEP = 0.005          # m per key press
DEFAULT_ROT_STEP = math.radians(2.0)   # rad per key press
MIN_STEP, MAX_STEP = 1e-4, 0.05
# A recorded waypoint is taken once the arm has settled at the trigger's target: every joint
# slower than this (the emulated servo holds below 1e-4 rad/s), or after SETTLE_TIMEOUT of the
# controller's time, where the arm then is (said in the waypoint: settled False).
SETTLED_SPEED = 0.01          # rad/s
SETTLE_TIMEOUT = 2.0          # s

# key -> (what, axis, sign). Translations along the base axes, rotations about the tool's own
# axes (turning the tool in place is what a jog of orientation means to the person holding it).
MOVE_KEYS = {
    "w": ("move", 0, +1), "s": ("move", 0, -1),
    "a": ("move", 1, +1), "d": ("move", 1, -1),
    "r": ("move", 2, +1), "f": ("move", 2, -1),
    "i": ("turn", 0, +1), "k": ("turn", 0, -1),
    "j": ("turn", 1, +1), "l": ("turn", 1, -1),
    "u": ("turn", 2, +1), "o": ("turn", 2, -1),
}
DEADMAN_KEYS = (" ",)
WAYPOINT_KEYS = ("p", "\r", "\n")
RESYNC_KEYS = ("c",)
FINER_KEYS, COARSER_KEYS = ("-",), ("+", "=")
QUIT_KEYS = ("q", "\x03", "\x04")       # q, Ctrl-C, Ctrl-D

KEY_HELP = ("w/s +x/-x  a/d +y/-y  r/f +z/-z (base)   i/k j/l u/o turn about tool x/y/z   "
            "space deadman on/off   p record waypoint   c target := TCP   +/- step   q quit")


@dataclasses.dataclass(frozen=True)
class JogState:
    """The keyboard's target: `target` 4x4 TCP pose in base_link, the deadman, the steps (m, rad)."""
    target: np.ndarray
    deadman: bool = False
    step: float = DEFAULT_STEP
    rot_step: float = DEFAULT_ROT_STEP


def axis_rotation(axis, angle) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def apply_key(state: JogState, key: str, tcp=None):
    """(next state, event) for one key. Events: "move", "turn", "deadman", "waypoint", "resync"
    (the target back to `tcp`, the arm's TCP now), "step", "quit", or None (a key of no meaning:
    state unchanged)."""
    if key in MOVE_KEYS:
        what, axis, sign = MOVE_KEYS[key]
        T = state.target.copy()
        if what == "move":
            T[axis, 3] += sign * state.step
        else:
            T[:3, :3] = T[:3, :3] @ axis_rotation(axis, sign * state.rot_step)
            # Hundreds of turns would let rounding shear the matrix; re-orthonormalise.
            u, _, vt = np.linalg.svd(T[:3, :3])
            T[:3, :3] = u @ vt
        return dataclasses.replace(state, target=T), what
    if key in DEADMAN_KEYS:
        return dataclasses.replace(state, deadman=not state.deadman), "deadman"
    if key in WAYPOINT_KEYS:
        return state, "waypoint"
    if key in RESYNC_KEYS:
        if tcp is None:
            return state, None
        return dataclasses.replace(state, target=np.array(tcp, dtype=float)), "resync"
    if key in FINER_KEYS or key in COARSER_KEYS:
        factor = 0.5 if key in FINER_KEYS else 2.0
        step = min(MAX_STEP, max(MIN_STEP, state.step * factor))
        return dataclasses.replace(state, step=step, rot_step=state.rot_step * step / state.step), "step"
    if key in QUIT_KEYS:
        return state, "quit"
    return state, None


# ---- recording the trigger ----------------------------------------------------------------------

@dataclasses.dataclass
class RecordedWaypoint:
    name: str
    joints: np.ndarray
    tcp: np.ndarray
    trigger_seq: int
    settled: bool           # False: the arm was still moving SETTLE_TIMEOUT after the trigger
    sim_time: float         # s, the controller's time when recorded


class WaypointRecorder:
    """The operator's trigger on TELEOP_TARGET, from any device, made into waypoints.

    A trigger counts when it is for the controller's current session, newer than the last one,
    and (with the cell's key) carries the right MAC — what the controller itself would take. It
    is recorded from the first CONTROLLER_STATUS that has taken it (stream_seq >= its seq) with
    the arm settled, or SETTLE_TIMEOUT later. `on_record(waypoint)` is called for each."""

    def __init__(self, node, controller, key=None, prefix="p", on_record=None):
        self.controller = controller
        self.key = controller.key if key is None else key
        self.prefix = prefix
        self.on_record = on_record
        self.waypoints: list[RecordedWaypoint] = []
        self.ignored = 0            # triggers not counted (another session, bad MAC, stale)
        self._last_seq = None
        self._pending = None        # (seq, controller utime at the trigger, session)
        # The robot's own channels (a prefixed arm's in a cell of several): its controller's.
        channels = controller.channels
        self._subs = [node.subscribe(channels.teleop_target, TARGET, self._on_target),
                      node.subscribe(channels.controller_status, STATUS, self._on_status)]
        self.node = node

    def close(self):
        for sub in self._subs:
            self.node.unsubscribe(sub)

    @property
    def pending(self) -> bool:
        return self._pending is not None

    def _on_target(self, m):
        if not m.waypoint:
            return
        session = self.controller.session
        if (session is None or m.session != session or (self._last_seq is not None and m.seq <= self._last_seq)
                or (self.key is not None and not command_key.verify(m, self.key))):
            self.ignored += 1
            return
        self._last_seq = m.seq
        # A trigger while one is pending replaces it: the operator pressed again before the arm
        # settled, and the later target is where it is going.
        self._pending = (m.seq, self.controller.utime, session)

    def _on_status(self, s):
        if self._pending is None:
            return
        seq, t0, session = self._pending
        if s.session != session:          # the controller restarted: that trigger is void
            self._pending = None
            return
        if s.stream_seq < seq:
            if s.utime - t0 <= SETTLE_TIMEOUT * 1e6:
                return
            settled = False                # never taken (refused, or the mode was left)
        else:
            settled = bool(np.all(np.abs(np.asarray(s.joint_velocity)) < SETTLED_SPEED))
            if not settled and s.utime - t0 <= SETTLE_TIMEOUT * 1e6:
                return
        self._pending = None
        w = RecordedWaypoint(self._next_name(), np.array(s.joint_position, float), pose_matrix(s.tcp_pose),
                             seq, settled, s.utime * 1e-6)
        self.waypoints.append(w)
        if self.on_record is not None:
            self.on_record(w)

    def _next_name(self):
        return f"{self.prefix}{len(self.waypoints) + 1}"


def teleop_program(waypoints, name="teleop", speed=None):
    """The program of the recorded waypoints: `move` to the first (its joints: the arm takes the
    taught configuration), then `path` through the rest with blend 0, so the TCP rests on every
    recorded pose. ValueError for no waypoints."""
    from workcell.programming import program
    if not waypoints:
        raise ValueError("no waypoints were recorded: nothing to write")
    prog = program.Program(name)
    for w in waypoints:
        prog.add_waypoint(w.name, w.joints, w.tcp)
    prog.steps.append(program.Move(waypoints[0].name))
    if len(waypoints) > 1:
        prog.steps.append(program.Path_([w.name for w in waypoints[1:]], speed=speed, blend=0.0))
    prog.check()
    return prog


# ---- the scripted operator ----------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ScriptEntry:
    t: float                     # s from the start of play()
    pose: object                 # 4x4 TCP pose, or None: send nothing from t on (a stale gap)
    deadman: bool = True
    waypoint: bool = False


class ScriptedPoseSource:
    """A scripted operator: entries (t, pose, deadman, waypoint) in time order. From each entry's
    t its pose is sent every `period` s (the stream renewed) with its deadman; its waypoint flag on
    the first message only (one press of the trigger). A pose None sends nothing (the stream goes
    stale). The script ends at the last entry's t."""

    def __init__(self, entries, period=0.01):
        self.entries = [e if isinstance(e, ScriptEntry) else ScriptEntry(*e) for e in entries]
        if not self.entries:
            raise ValueError("a script needs at least one entry")
        times = [e.t for e in self.entries]
        if any(b < a for a, b in zip(times, times[1:])) or times[0] < 0:
            raise ValueError("script entries must be in time order from t >= 0")
        if not period > 0:
            raise ValueError("the period must be > 0")
        self.period = float(period)
        self._index = -1

    @property
    def duration(self) -> float:
        return self.entries[-1].t

    def due(self, t):
        """What to send at `t` s (called with growing t): (pose, deadman, waypoint) or None."""
        fresh = False
        while self._index + 1 < len(self.entries) and self.entries[self._index + 1].t <= t:
            self._index += 1
            fresh = True
        if self._index < 0:
            return None
        e = self.entries[self._index]
        if e.pose is None:
            return None
        return e.pose, e.deadman, e.waypoint and fresh

    def play(self, stream, controller, on_tick=None):
        """Send the script on the controller's time (simulated in lockstep: pace the cell at real
        time, or the emulator outruns the period); returns [(t, message)] of what was sent.
        `on_tick(t)` after each period (a test's observer)."""
        self._index = -1
        sent = []
        t0 = controller.utime
        k = 0
        while True:
            t = k * self.period
            if t > self.duration + 1e-9:
                break
            due_us = t0 + int(round(t * 1e6))
            controller.wait(lambda: controller.utime >= due_us, f"the controller's time at {t:.3f} s of the script")
            what = self.due(t)
            if what is not None:
                pose, deadman, waypoint = what
                sent.append((t, stream.send_pose(pose, deadman=deadman, waypoint=waypoint)))
            if on_tick is not None:
                on_tick(t)
            k += 1
        return sent


# ---- the keyboard loop --------------------------------------------------------------------------

def status_line(state: JogState, status, recorder=None, note="") -> str:
    """One line for the operator: deadman, target, how far the arm's TCP is from it, waypoints,
    and what the controller said (its limits' text, the latest refused target's reason)."""
    p = state.target[:3, 3]
    parts = [("DEADMAN ON " if state.deadman else "deadman off"),
             f"target {p[0]:+.3f} {p[1]:+.3f} {p[2]:+.3f} m", f"step {state.step * 1e3:g} mm"]
    if status is not None:
        gap = np.linalg.norm(np.asarray(status.tcp_pose.position) - p)
        parts.append(f"TCP {gap * 1e3:.1f} mm off")
        if status.safety_limits & STATUS.LIMIT_UNREACHABLE:
            parts.append("UNREACHABLE")
        if status.safety_text:
            parts.append(status.safety_text)
    if recorder is not None:
        parts.append(f"waypoints {len(recorder.waypoints)}" + (" (recording...)" if recorder.pending else ""))
    if note:
        parts.append(note)
    return " | ".join(parts)


def run_keyboard(node, controller, stream, recorder, read_keys, show, state=None, rate=50.0,
                 clock=time.monotonic, enter=True):
    """The jog: enter the stream mode, then until a quit key (or the node is stopped) read keys
    (`read_keys(timeout)` -> str of the keys typed, waiting at most timeout s), apply them, send
    the target every 1/rate s (wall clock: the person's time) and `show(line)` the status line.
    However it ends, the deadman is released in a last target and the controller is told to hold.
    Returns the final JogState."""
    controller.wait_ready(settle=0.0)
    if state is None:
        state = JogState(controller.tcp())
    if enter:
        stream.enter()
    period = 1.0 / rate
    next_send = clock()
    refused_seen = controller.status.stream_refused if controller.status is not None else 0
    note, shown = "", None
    try:
        while not node.stop_requested:
            node.spin_once(0.0)
            quit_ = False
            for key in read_keys(max(0.0, min(period, next_send - clock()))):
                tcp = controller.tcp() if controller.status is not None else None
                state, event = apply_key(state, key, tcp)
                if event == "quit":
                    quit_ = True
                    break
                if event == "waypoint":
                    stream.send_pose(state.target, deadman=state.deadman, waypoint=True)
                    next_send = clock() + period
                    note = "waypoint asked"
            if quit_:
                break
            if clock() >= next_send:
                stream.send_pose(state.target, deadman=state.deadman)
                next_send += period
                if next_send < clock():    # a stall: skip ahead, do not burst
                    next_send = clock() + period
            s = controller.status
            if s is not None and s.stream_refused != refused_seen:
                refused_seen = s.stream_refused
                note = f"target refused: {s.stream_rejection}"
            if recorder is not None and recorder.waypoints and note == "waypoint asked" and not recorder.pending:
                w = recorder.waypoints[-1]
                note = f"{w.name} recorded" + ("" if w.settled else " (the arm was still moving)")
            line = status_line(state, s, recorder, note)
            if line != shown:              # a terminal redrawn only when something changed
                show(line)
                shown = line
    finally:
        state = dataclasses.replace(state, deadman=False)
        try:
            stream.send_pose(state.target, deadman=False)
            # A controller the amplifier stopped neither takes nor refuses a command (a wait on
            # one would not end): it holds already, braked, until an alarm_reset.
            if controller.status is None or controller.status.state != STATUS.STATE_STOPPED:
                controller.command(lcmtypes.controller_command_t.MODE_HOLD)
            else:
                show(f"the controller is stopped ({controller.status.safety_text}): reset it to move again")
        except Exception as error:    # the controller gone: the stale stream stops the arm anyway
            show(f"could not release the stream cleanly ({error}); the controller stops a stale stream")
    return state

