"""The live view: the one place where the browser view joins the bus — a workcell Node that feeds
every message the view draws into a CellState, a render thread that draws it into the viser
server at a steady wall-clock rate, and the action queue through which the browser's buttons act.

Three threads touch the view, each with one job:
- the bus thread (the caller of `run()`): the node's loop — subscriptions, timers (the drive
  panel's stream), heartbeats — and the actions posted to it, one at a time between spins. An
  action may block and spin the node itself (a program replay waits on the controller), and the
  messages it spins for still reach the state, so the scene goes on moving while it runs.
- the render thread: `scene.draw(state)` at `render_hz` of the wall clock, whatever the node's
  clock does (simulated time in lockstep can run faster or slower than the wall).
- viser's threads: the browser's callbacks. They only post actions or store what the operator
  asked for under a lock: nothing there waits on the bus.

`CellState.lock` is what the bus and render threads share; a draw never sees half an update.

Robots: the view subscribes the single-arm cell's plain channels as it always did, and every
prefixed robot's status (`LEFT_CONTROLLER_STATUS`, ...: one pattern); a robot heard there gets its
gripper and wrench channels and a ControllerClient of its own (`controllers[prefix]`, the drive
panel's choice) on the bus thread. With `robots=["left", "right"]` exactly those are subscribed.
"""
from __future__ import annotations

import functools
import logging
import queue
import threading
import time

from workcell import lcmtypes
from workcell.cell.clients import CellError, ControllerClient
from workcell.channels import split_channel
from workcell.node import Node

from .scene import SceneView
from .state import DEFAULT_CAMERA_NAME, CellState, decode_point_cloud, robot_view_channels

log = logging.getLogger("workcell.view")

# 30 Hz: the robot moves smoothly to the eye, and an 80k-point cloud at 5 Hz still leaves the
# server most of a core's headroom (bench/bench_view.py measures both).
RENDER_HZ = 30.0
# Clouds, images and object lists are large: the default socket buffer drops their fragments.
RECEIVE_BUFFER = 8 << 20
# Channels whose every message matters to the view (the executed path, events); the others are
# coalesced to their newest when several wait (a backlog of clouds helps no one). By their
# unprefixed names: a robot's LEFT_CONTROLLER_STATUS is one of them too.
EVERY_MESSAGE = {"CONTROLLER_STATUS", "NODE_STATUS", "PLAN_RESULT", "GRASP_CANDIDATES", "FRAMES"}
# Every prefixed robot's status, one LCM pattern (a whole-name match: the plain CONTROLLER_STATUS
# is not one, nor a name whose prefix breaks the rule of workcell.channels).
PREFIXED_STATUS = "[A-Z][A-Z0-9]*_CONTROLLER_STATUS"
# Types with a faster decoder than lcm-gen's: its lists of tuples cost 0.1 s for an 80k-point
# cloud, half a core at 5 Hz before the view has drawn a point.
DECODERS = {"point_cloud_t": decode_point_cloud}


class LiveView:
    """The view on the bus `node`, drawing into the viser `server`.

    `camera`: the camera whose cloud, skeleton and frustum are shown (its channels' prefix).
    `robots`: the robots shown by name (None: every robot heard; CellState).
    `.node`, `.server`, `.state` (CellState), `.scene` (SceneView), `.controller`
    (ControllerClient of the unprefixed robot, or of the first named: the drive panel's commands go
    through it, signed with `key_file`'s key), `.controllers` (channel prefix -> ControllerClient).
    `post(fn)` runs fn on the bus thread; `run()` is the bus thread's loop until the node stops;
    `close()` ends the render thread. A context manager."""

    def __init__(self, node: Node, server, robot, *, key_file=None, render_hz=RENDER_HZ,
                 controller_url=None, scene=None, state=None, camera=DEFAULT_CAMERA_NAME, robots=None):
        self.node = node
        self.server = server
        self.robot = robot
        self.state = state if state is not None else CellState(robot, camera=camera, robots=robots)
        self.scene = scene if scene is not None else SceneView(server, robot)
        self._key_file, self._controller_url = key_file, controller_url
        self.controllers = {}
        for prefix in self.state.robots:
            self.controller_for(prefix)
        self.controller = next(iter(self.controllers.values()))
        self.render_period = 1.0 / float(render_hz)
        self.draws = 0
        self.draw_errors = 0
        self.action_errors = 0
        self.last_action_error = ""
        self._actions = queue.Queue()
        self._stop = threading.Event()
        self._subscribe(self.state.channels)
        if self.state.robot_names is None:
            node.subscribe(PREFIXED_STATUS, lcmtypes.controller_status_t, self._on_robot_status, pass_channel=True)
        self._render_thread = threading.Thread(target=self._render_loop, name="view-render", daemon=True)
        self._render_thread.start()

    def _subscribe(self, channels):
        for channel, type_name in channels.items():
            self.node.subscribe(channel, getattr(lcmtypes, type_name), functools.partial(self._on_message, channel),
                                keep_latest=split_channel(channel)[1] not in EVERY_MESSAGE,
                                decoder=DECODERS.get(type_name))

    def controller_for(self, prefix) -> ControllerClient:
        """The ControllerClient of the robot of channel prefix `prefix` (made once, on the bus thread)."""
        found = self.controllers.get(prefix)
        if found is None:
            found = self.controllers[prefix] = ControllerClient(
                self.node, key_file=self._key_file, controller_url=self._controller_url, prefix=prefix)
        return found

    # -- the bus thread --

    def _on_message(self, channel, msg):
        with self.state.lock:
            self.state.apply(channel, msg, time.time())

    def _on_robot_status(self, channel, msg):
        with self.state.lock:
            self.state.apply(channel, msg, time.time())
            prefix = split_channel(channel)[0]
            new = prefix in self.state.robots and prefix not in self.controllers
        if new:
            # the state took it as a robot's: its other channels and its controller, once; posted,
            # since a subscription is not made from inside a handler of the same loop (None marks
            # the robot as being added; controller_for makes its client)
            self.controllers[prefix] = None
            self.post(lambda: self._add_robot(prefix))

    def _add_robot(self, prefix):
        channels = {c: t for c, t in robot_view_channels(prefix).items() if not c.endswith("CONTROLLER_STATUS")}
        self._subscribe(channels)
        self.controller_for(prefix)

    def post(self, fn):
        """Run `fn()` on the bus thread, after the current spin (safe from any thread). A CellError
        it raises is logged and kept in `last_action_error` (the panel shows it); the view goes on."""
        self._actions.put(fn)

    def run_pending(self):
        """The posted actions, in order (on the bus thread)."""
        while True:
            try:
                fn = self._actions.get_nowait()
            except queue.Empty:
                return
            try:
                fn()
            except CellError as error:
                self.action_errors += 1
                self.last_action_error = str(error)
                log.warning("%s", error)
            except Exception as error:  # a bug in one action must not end the view
                self.action_errors += 1
                self.last_action_error = f"{type(error).__name__}: {error}"
                log.exception("a view action failed")

    def spin_once(self, timeout_s=0.02):
        self.run_pending()
        self.node.spin_once(timeout_s)

    def run(self, until=None):
        """The bus thread's loop: until the node is asked to stop (SIGINT, SIGTERM) or `until()`."""
        while not self.node.stop_requested and not (until and until()):
            self.spin_once()

    # -- the render thread --

    def draw_now(self):
        """One draw of the current state (the render thread's step; tests call it directly)."""
        with self.state.lock:
            self.scene.draw(self.state)
        self.draws += 1

    def _render_loop(self):
        next_due = time.monotonic()
        while not self._stop.is_set():
            try:
                self.draw_now()
            except Exception:  # a drawing bug is logged once per kind, the view keeps serving
                self.draw_errors += 1
                if self.draw_errors == 1 or self.draw_errors % 1000 == 0:
                    log.exception("drawing the scene failed (%d times)", self.draw_errors)
            next_due += self.render_period
            delay = next_due - time.monotonic()
            if delay < 0:   # a draw that took longer than a period: skip, do not catch up
                next_due, delay = time.monotonic(), 0.0
            self._stop.wait(delay)

    def close(self):
        self._stop.set()
        if self._render_thread.is_alive() and self._render_thread is not threading.current_thread():
            self._render_thread.join(timeout=2.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
