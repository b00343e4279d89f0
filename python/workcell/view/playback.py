"""workcell.view.playback: the one place a log is played in the browser view — `Playback`, the time
slider, play/pause, speed and the jump-to-event list over an lcm-logger file, and
`render_log_frame`, one frame of a log rendered headless into a PNG.

    playback = Playback(server, scene, "logs/run.lcm", robot)   # adds its GUI to the server
    state = playback.seek(12.5)          # the cell as the log knew it 12.5 s after its start
    render_log_frame("logs/run.lcm", "frame.png", at=12.5)

The log is opened through workcell.logfile.LogIndex (times and byte offsets only), so a
10-minute log of the whole cell opens in a few seconds and nothing is copied but what a seek
decodes. `seek(T)` builds a fresh CellState from the log alone: the latest message of each view
channel at or before T, plus the windows that state keeps a history of (CONTROLLER_STATUS over
the executed path's seconds, NODE_STATUS for every node's heartbeat, KINECT_SKELETON for every
tracked body), and draws it. Playing steps forward by applying what came since the last frame.
No bus: a log played here never reaches LCM. A damaged log (cut short, bytes that are no event)
plays up to the damage, and the panel says at which byte and what was wrong; an event whose
bytes do not decode is counted and named in the panel too. Messages decode by the types the log
carries (LogIndex.decoder), so an old log plays after a type changed; the panel shows the decoder's
notes (a log without types, decoded with this build's). A log of several arms plays every robot
whose channels it holds (`LEFT_CONTROLLER_STATUS`, ...), and its events name the robot.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import socket
import threading
import time
from collections import Counter
from typing import Optional

import numpy as np

from workcell.channels import robot_of, split_channel
from workcell.logfile import LogError, LogIndex
from workcell.view.state import DEFAULT_CAMERA_NAME, ROBOT_VIEW_CHANNELS, CellState, view_channels

SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
# Playing redraws at this rate of the wall clock (a seek-sized step costs far less than its period).
PLAY_HZ = 20.0
# Windows before T whose every message a state needs: one heartbeat per node (1 Hz each, so a
# stopped node's last word is within a few seconds) and each tracked body (state.py forgets a
# body not heard for 1 s).
WINDOWS_S = {"NODE_STATUS": 3.0, "_SKELETON": 1.0}   # a suffix: every camera's skeleton
# The executed path from at most this many statuses (every k-th of the window, and the last):
# the path keeps a point per 0.5 mm anyway, and 100 Hz over 10 s would be 1000 decodes a seek.
PATH_STATUSES = 250
# The jump-to list: a channel's event opens a new entry after this quiet gap (a 10 Hz stream of
# grasp candidates is one entry per burst), safety limits at most once per limit and second,
# and the list holds at most MAX_EVENTS (the first ones; the list says so).
BURST_GAP_S = 2.0
LIMIT_REPEAT_S = 1.0
MAX_EVENTS = 500
DEFAULT_CAMERA = ((1.7, -1.5, 1.25), (0.35, 0.0, 0.4))   # base_link: front right, above the table


@dataclasses.dataclass(frozen=True)
class LogMoment:
    """An entry of the jump-to list: when (s since the log's start), which channel, what."""
    t: float
    channel: str
    text: str

    def label(self):
        return "%9.3f s  %s" % (self.t, self.text)


def _names(cls, prefix):
    return {getattr(cls, n): n[len(prefix):] for n in dir(cls) if n.startswith(prefix)}


def log_moments(index: LogIndex):
    """The moments worth jumping to in a log (LogMoments in time order) and a list of notes on
    what could not be read for it: controller mode and state changes and safety limits coming
    on (CONTROLLER_STATUS), plan results, grasp candidates, demonstration phases, recorded
    teleoperation waypoints and nodes stopping or failing."""
    from workcell import lcmtypes
    status_t, command_t, node_t = lcmtypes.controller_status_t, lcmtypes.controller_command_t, lcmtypes.node_status_t
    moments, notes = [], []

    def columns(channel, fields):
        if channel not in index.channels:
            return None
        try:
            return index.columns(channel, fields)
        except LogError as error:
            notes.append("no jump-to events from %s: %s" % (channel, error))
            return None

    for channel in _robot_channels(index.channels, "CONTROLLER_STATUS"):
        cols = columns(channel, ["mode", "state", "safety_limits"])
        if cols is None:
            continue
        who = _robot_words(channel)
        times = index.channel(channel).times
        modes, states, limits = cols["mode"], cols["state"], cols["safety_limits"].astype(np.int64)
        mode_names, state_names = _names(command_t, "MODE_"), _names(status_t, "STATE_")
        limit_names = {v: k for k, v in _names(status_t, "LIMIT_").items() if v}
        changed = np.flatnonzero(np.r_[True, (modes[1:] != modes[:-1]) | (states[1:] != states[:-1])])
        for i in changed:
            moments.append(LogMoment(float(times[i]), channel, "%scontroller %s, %s" % (
                who, mode_names.get(int(modes[i]), modes[i]), state_names.get(int(states[i]), states[i]))))
        rising = limits & ~np.r_[0, limits[:-1]]
        last_said = {}
        for i in np.flatnonzero(rising):
            for name, bit in limit_names.items():
                if rising[i] & bit and times[i] - last_said.get(bit, -math.inf) >= LIMIT_REPEAT_S:
                    last_said[bit] = times[i]
                    moments.append(LogMoment(float(times[i]), channel, "%ssafety limit %s" % (who, name)))

    def bursts(channel):
        found = index.channels.get(channel)
        if found is None:
            return []
        return np.flatnonzero(np.r_[True, np.diff(found.times) >= BURST_GAP_S]).tolist()

    def decoded(channel, i):
        try:
            return index.message(channel, i)
        except LogError as error:
            notes.append(str(error))
            return None

    plan_status = _names(lcmtypes.plan_result_t, "STATUS_")
    if "PLAN_RESULT" in index.channels:
        for i in range(len(index.channel("PLAN_RESULT"))):   # one per request: each is a moment
            msg = decoded("PLAN_RESULT", i)
            if msg is not None:
                arm = getattr(msg, "robot", "")          # the arm it is for; older logs have none
                moments.append(LogMoment(float(index.channel("PLAN_RESULT").times[i]), "PLAN_RESULT",
                                         "%splan %s (request %d)" % (
                                             "%s: " % _escape_name(arm) if arm else "",
                                             plan_status.get(msg.status, msg.status), msg.request_seq)))
    for i in bursts("GRASP_CANDIDATES"):
        msg = decoded("GRASP_CANDIDATES", i)
        if msg is not None:
            moments.append(LogMoment(float(index.channel("GRASP_CANDIDATES").times[i]), "GRASP_CANDIDATES",
                                     "%d grasp candidates" % msg.num_candidates))
    cols = columns("DEMO_PHASE", ["demonstration", "phase", "phase_name"])
    if cols is not None:
        times = index.channel("DEMO_PHASE").times
        key = list(zip(cols["demonstration"].tolist(), cols["phase"].tolist()))
        for i in range(len(key)):
            if i == 0 or key[i] != key[i - 1]:
                moments.append(LogMoment(float(times[i]), "DEMO_PHASE", "demonstration %d, phase %d %s" % (
                    key[i][0], key[i][1], cols["phase_name"][i])))
    for channel in _robot_channels(index.channels, "TELEOP_TARGET"):
        cols = columns(channel, ["waypoint"])
        if cols is None:
            continue
        times = index.channel(channel).times
        for n, i in enumerate(np.flatnonzero(cols["waypoint"])):
            moments.append(LogMoment(float(times[i]), channel, "%swaypoint %d recorded" % (_robot_words(channel), n + 1)))
    cols = columns("NODE_STATUS", ["name", "state"])
    if cols is not None:
        times = index.channel("NODE_STATUS").times
        node_states, last = _names(node_t, "STATE_"), {}
        for i, (name, state) in enumerate(zip(cols["name"].tolist(), cols["state"].tolist())):
            if state in (node_t.STATE_STOPPING, node_t.STATE_FAILED) and last.get(name) != state:
                moments.append(LogMoment(float(times[i]), "NODE_STATUS", "node %s %s" % (
                    name, node_states.get(state, state).lower())))
            last[name] = state
    moments.sort(key=lambda m: m.t)
    if len(moments) > MAX_EVENTS:
        notes.append("the jump-to list shows the first %d of %d events" % (MAX_EVENTS, len(moments)))
        moments = moments[:MAX_EVENTS]
    return moments, notes


def _robot_channels(channels, name):
    """The channels of a log that are `name` of some robot: the plain one first, then the prefixed
    ones by name (LEFT_CONTROLLER_STATUS, RIGHT_CONTROLLER_STATUS)."""
    found = [c for c in channels if split_channel(c)[1] == name]
    return sorted(found, key=lambda c: (c != name, c))


def _escape_name(text) -> str:
    """A name from the log as one short plain word of the events list (it is untrusted)."""
    return "".join(c if c.isalnum() or c in "_-" else "?" for c in str(text)[:40])


def _robot_words(channel) -> str:
    """"left: " for a channel of the robot left, "" for a single arm's plain one."""
    prefix = split_channel(channel)[0]
    return "%s: " % robot_of(prefix) if prefix else ""


def log_camera(channels) -> str:
    """The camera whose channels a log's playback shows: the Kinect when it was logged, else the
    first (by name) whose <NAME>_POINTS is in the log (the grasping scenes' STEREO)."""
    if f"{DEFAULT_CAMERA_NAME}_POINTS" in channels:
        return DEFAULT_CAMERA_NAME
    named = sorted(c[:-len("_POINTS")] for c in channels if c.endswith("_POINTS") and len(c) > len("_POINTS"))
    return named[0] if named else DEFAULT_CAMERA_NAME


class Playback:
    """A log behind the view's time slider; see the module docstring.

    `server` (viser), `scene` (a SceneView, or anything with draw(state)), `log_path`, `robot`
    (workcell._core.Robot). `state_options` go to CellState. The GUI goes into a "Playback"
    folder of the server. Attributes: `index` (the LogIndex), `duration` (s), `time` (the last
    seek's T), `state` (the CellState drawn), `events` (LogMoments), `damage` (None or
    (byte offset, what)), `undecodable` (channel -> events whose bytes did not decode)."""

    def __init__(self, server, scene, log_path, robot, *, state_options=None, gui=True):
        self.server, self.scene, self.robot = server, scene, robot
        self.state_options = dict(state_options or {})
        self.index = LogIndex(log_path)
        self.duration = self.index.duration_s
        self.damage = self.index.damage
        self.events, self.notes = log_moments(self.index)
        self.state_options.setdefault("camera", log_camera(self.index.channels))
        # a robot's channels under its prefix too: CellState keeps apart the robots it is given
        robot_channels = [c for c in self.index.channels
                          if split_channel(c)[0] and split_channel(c)[1] in ROBOT_VIEW_CHANNELS]
        self.channels = [c for c in view_channels(self.state_options["camera"]) if c in self.index.channels]
        self.channels += sorted(robot_channels)
        self.path_seconds = float(self.state_options.get("path_seconds", 10.0))
        self.undecodable: Counter = Counter()
        self.last_undecodable: Optional[str] = None
        self.state: Optional[CellState] = None
        self.time = 0.0
        self._version_base = 0
        self._lock = threading.RLock()
        self._speed = 1.0
        self._playing = threading.Event()
        self._closed = threading.Event()
        self._setting = False      # the GUI's own updates must not seek again
        self._gui = None
        if gui:
            self._add_gui()
        self.seek(0.0)
        self._thread = threading.Thread(target=self._play_loop, name="playback", daemon=True)
        self._thread.start()

    # -- the GUI -------------------------------------------------------------------------------------
    def _add_gui(self):
        gui = self.server.gui
        with gui.add_folder("Playback"):
            self._slider = gui.add_slider("time [s]", min=0.0, max=max(math.ceil(self.duration * 1000) / 1000, 0.001),
                                          step=0.001, initial_value=0.0)
            self._play_button = gui.add_button("play")
            self._speed_menu = gui.add_dropdown("speed", SPEEDS, initial_value="1x")
            options = ["jump to an event (%d)" % len(self.events)] + [m.label() for m in self.events]
            self._jump_menu = gui.add_dropdown("events", options, initial_value=options[0])
            self._info = gui.add_markdown(self.time_text(0.0))
        self._gui = True
        self._slider.on_update(lambda _: None if self._setting else self.seek(self._slider.value))
        self._play_button.on_click(lambda _: self.pause() if self.playing else self.play())
        self._speed_menu.on_update(lambda _: self.set_speed(float(self._speed_menu.value.rstrip("x"))))
        self._jump_menu.on_update(lambda _: None if self._setting else self._jump(self._jump_menu.value))

    def _jump(self, label):
        for moment in self.events:
            if moment.label() == label:
                self.seek(moment.t)
                return

    def time_text(self, t):
        """The panel's line for time t: also what a browser waits for after a seek (browser.py)."""
        return "t = %.3f s of %.3f s" % (t, self.duration)

    def info_text(self, t):
        lines = [self.time_text(t)]
        if self.damage is not None:
            offset, what = self.damage
            lines.append("**the log is damaged at byte %d** of %d: %s; it plays up to %.3f s"
                         % (offset, self.index.size, what, self.duration))
        if self.undecodable:
            lines.append("%d event(s) did not decode: %s" % (sum(self.undecodable.values()), self.last_undecodable))
        lines.extend(self.notes)
        lines.extend(self.index.decoder.notes)   # how the log's types were used, when not plainly
        return "\n\n".join(lines)

    def _show(self, t):
        if not self._gui:
            return
        self._setting = True
        try:
            self._slider.value = round(float(t), 3)
            self._info.content = self.info_text(t)
            if self._jump_menu.value != self._jump_menu.options[0]:
                self._jump_menu.value = self._jump_menu.options[0]
        finally:
            self._setting = False

    # -- seeking -------------------------------------------------------------------------------------
    def _rows(self, channel, t0, t1):
        """The events of `channel` a state at t1 needs, given one already built at t0 (None: a
        fresh state): the latest in (t0, t1], or all of a window channel's."""
        if split_channel(channel)[1] == "CONTROLLER_STATUS":     # any robot's: its executed path
            start = t1 - self.path_seconds if t0 is None else max(t0, t1 - self.path_seconds)
            rows = self.index.between(channel, start, t1)
            if t0 is None and rows.stop - rows.start > PATH_STATUSES:
                step = math.ceil((rows.stop - rows.start) / PATH_STATUSES)
                return list(range(rows.stop - 1, rows.start - 1, -step))[::-1]
            return list(rows)
        window = WINDOWS_S.get(channel) or next((w for key, w in WINDOWS_S.items()
                                                 if key.startswith("_") and channel.endswith(key)), None)
        if window is not None:
            start = t1 - window if t0 is None else max(t0, t1 - window)
            return list(self.index.between(channel, start, t1))
        i = self.index.latest(channel, t1)
        if i is None or (t0 is not None and self.index.channel(channel).times[i] <= t0):
            return []
        return [i]

    def _apply(self, state, t0, t1):
        todo = []
        for channel in self.channels:
            times = self.index.channel(channel).times
            for i in self._rows(channel, t0, t1):
                # FRAMES first on a fresh state: the tree places the camera's items
                todo.append((0 if (t0 is None and channel == "FRAMES") else 1, float(times[i]), channel, i))
        todo.sort()
        for _, t, channel, i in todo:
            try:
                msg = self.index.message(channel, i)
            except LogError as error:
                self.undecodable[channel] += 1
                self.last_undecodable = str(error)
                continue
            state.apply(channel, msg, t)

    def seek(self, t) -> CellState:
        """Show the cell as the log knew it at `t` (s since the log's start, clamped to the log):
        a fresh CellState from the log, drawn. Returns that state."""
        with self._lock:
            if self._closed.is_set():   # a GUI callback after close: the log is closed
                return self.state
            t = min(max(float(t), 0.0), self.duration)
            state = CellState(self.robot, **self.state_options)
            # SceneView redraws an item when its version differs from the one it drew: a fresh
            # state's versions start above every version drawn before, so all of it is redrawn.
            for item in state.versions:
                state.versions[item] += self._version_base
            self._apply(state, None, t)
            self._draw(state, t)
            return state

    def _step(self, t):
        """Play forward to `t`: what came since the last frame applied to the state shown."""
        with self._lock:
            if self._closed.is_set():
                return self.state
            t = min(max(float(t), 0.0), self.duration)
            if self.state is None or not self.time < t <= self.time + self.path_seconds:
                return self.seek(t)
            self._apply(self.state, self.time, t)
            self._draw(self.state, t)
            return self.state

    def _draw(self, state, t):
        self.state, self.time = state, t
        self._version_base = max(self._version_base, max(state.versions.values()) + 1)
        self.scene.draw(state)
        self._show(t)

    # -- playing -------------------------------------------------------------------------------------
    @property
    def playing(self):
        return self._playing.is_set()

    def play(self):
        if self.time >= self.duration:
            self.seek(0.0)
        self._playing.set()
        if self._gui:
            self._play_button.label = "pause"

    def pause(self):
        self._playing.clear()
        if self._gui:
            self._play_button.label = "play"

    def set_speed(self, speed):
        if not 0 < speed <= 100:
            raise ValueError("speed must be a positive factor, not %r" % (speed,))
        self._speed = float(speed)

    def _play_loop(self):
        last = time.monotonic()
        while not self._closed.wait(1.0 / PLAY_HZ):
            now = time.monotonic()
            if self._playing.is_set():
                target = self.time + (now - last) * self._speed
                try:
                    self._step(target)
                except Exception as error:   # a draw that failed must not end the thread silently
                    self.notes.append("playing stopped: %s: %s" % (type(error).__name__, error))
                    self.pause()
                if self.time >= self.duration:
                    self.pause()
            last = now

    def close(self):
        self._closed.set()
        self._playing.clear()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        with self._lock:
            self.index.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---- serving and rendering a log ------------------------------------------------------------------

def free_port(host="127.0.0.1"):
    """A TCP port free on `host` now (bound and released: another process may take it first)."""
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


def open_playback(log_path, *, host="127.0.0.1", port=None, robot=None, state_options=None):
    """A viser server on host:port (default a free 127.0.0.1 port) with a SceneView and a
    Playback of `log_path` in it; returns (playback, server). The caller closes both
    (playback.close(), server.stop())."""
    import viser
    from workcell import _core
    from workcell.view.scene import SceneView
    robot = robot or _core.Robot()
    server = viser.ViserServer(host=host, port=port or free_port(host), verbose=False)
    try:
        scene = SceneView(server, robot)
        playback = Playback(server, scene, log_path, robot, state_options=state_options)
    except BaseException:
        server.stop()
        raise
    return playback, server


def render_log_frame(log, png, at, *, camera=None, size=(1280, 800), robot=None, timeout_s=None, browser=None,
                     robots=None):
    """Render the view of `log` at `at` s into `png` (written atomically) in headless Chromium
    and stop; returns the PNG's path. `camera`: (position, look_at) in base_link (default: front
    right of the robot, above the table). `browser`: a launched one to reuse (browser.launch()),
    else one is started for the frame. Raises LogError for a log that cannot be read,
    browser.BrowserError when the browser cannot show it, RuntimeError when the page fetched
    anything from off this host. `robots`: the robots shown by name (CellState; default every one
    the log holds)."""
    from workcell.view import browser as browsers
    # viser prints its address box and "Server stopped" even when not verbose: a one-frame
    # render serves nobody, so that is not said on the command line
    with contextlib.redirect_stdout(io.StringIO()):
        playback, server = open_playback(log, robot=robot, state_options={"robots": robots} if robots else None)
    try:
        playback.seek(at)
        url = "http://127.0.0.1:%d/" % server.get_port()
        options = {} if timeout_s is None else {"timeout_s": timeout_s}
        path, off_host = browsers.screenshot(url, png, text=playback.time_text(playback.time),
                                             camera=camera or DEFAULT_CAMERA, viewport=size, browser=browser,
                                             **options)
        if off_host:
            raise RuntimeError("the page requested %d URL(s) off 127.0.0.1: %s" % (len(off_host), ", ".join(off_host[:3])))
        return path
    finally:
        playback.close()
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
