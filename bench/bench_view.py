"""bench_view: the browser view's figures of issue 19 (bench/README.md, "Browser view"), measured
in this run. One function per row; `--only ROW,...` picks rows:

  open      playback of a 10-minute log: a synthetic lcm-logger file of the cell written into a
            temporary folder (the channel mix and sizes of a real run: DSA_STATUS, DSA_COMMAND,
            SIM_CLOCK and FT_WRENCH at 1 kHz, CONTROLLER_STATUS and GRIPPER_STATUS at 100 Hz,
            KINECT_POINTS at 30 Hz with 20,000 points, OBSTACLES and SIM_TRUTH at 10 Hz, FRAMES and
            NODE_STATUS at 1 Hz, and the events: PLAN_RESULT, GRASP_CANDIDATES, DEMO_PHASE,
            TELEOP_TARGET waypoints, mode changes and safety limits), then the time from nothing
            to a Playback ready to seek (the log index, the event list, the first seek and draw).
            Goal: <= 3 s.
  seek      seek(T) on the same log at 20 random times (seeded): median and p95. Goal: <= 200 ms.
  reference lcm.EventLog (LCM's C reader) over the same log, in the same run: a pass that reads
            every event, beside the index that reads the headers only.

  latency   live: `tools/workcell view --no-drive` in its own process on a private bus, a headless
            chromium on its page, and the issue's load published for --live-seconds (default 20):
            CONTROLLER_STATUS at 30 Hz (the robot moving) and an 80,000-point KINECT_POINTS cloud
            at 5 Hz, after 5 s of warm-up. Two latencies of each status, from its publish (one
            clock, one machine): to the first websocket message of the view carrying its "cycle N"
            line (a raw second client: what every browser receives), and to the first time that
            line shows in the page's DOM (a MutationObserver in the page; headless chromium with
            software WebGL draws a few frames a second here, and shows one status per frame).
            Median and p95. Goal: p50 <= 50 ms.
  cpu       the same run: the view process's user + system CPU time over the window, as a share of
            one core. Goal: <= 25 %.

Nothing is asserted; a row that could not be measured says why.

    tools/workcell bench view [--only latency,cpu,open,seek,reference] [--seconds S] [--cloud-points N]
                              [--seeks N] [--live-seconds S] [--seed N] [--keep LOG] [--cold]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import statistics
import struct
import sys
import tempfile
import time
from pathlib import Path

import lcm
import numpy as np

from tables import print_table

from workcell import _core, lcmtypes

OPEN_GOAL_S = 3.0
SEEK_GOAL_S = 0.200
HOME = np.array([0.0, 0.0, 0.0, 0.0, -1.5708, 0.0])


# ---- the synthetic 10-minute log ----------------------------------------------------------------

def _template(msg):
    """An encoded message whose utime and seq (the 16 bytes after the fingerprint, in every type
    the cell logs at a fixed rate) are patched per event: encoding 2.4 million messages one by
    one would take minutes, and the index never looks inside them."""
    return bytearray(msg.encode())


def _stamp(template, utime, seq):
    struct.pack_into(">qq", template, 8, utime, seq)
    return bytes(template)


def _cloud(points, rng):
    msg = lcmtypes.point_cloud_t()
    msg.frame = "kinect_rgb_optical"
    xyz = rng.uniform([-0.6, -0.4, 0.8], [0.6, 0.4, 1.6], (points, 3)).astype(np.float32)
    msg.num_points, msg.xyz = points, xyz.tolist()
    msg.num_colors, msg.rgb = points, [bytes(c) for c in rng.integers(0, 255, (points, 3), np.uint8)]
    return msg


def _status(robot, t, seq, mode, state, limits, text):
    msg = lcmtypes.controller_status_t()
    msg.utime, msg.seq, msg.mode, msg.state = int(t * 1e6), seq, mode, state
    q = HOME + 0.4 * np.sin(2 * math.pi * t / 20.0 + np.arange(6))
    msg.num_joints = 6
    msg.joint_position = q.tolist()
    msg.joint_velocity = (0.4 * 2 * math.pi / 20.0 * np.cos(2 * math.pi * t / 20.0 + np.arange(6))).tolist()
    msg.joint_reference = q.tolist()
    msg.joint_torque = [0.0] * 6
    pose = robot.frame_pose(q, "tcp")
    msg.tcp_pose.position = pose[:3, 3].tolist()
    msg.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
    msg.clearance, msg.safety_limits, msg.safety_text = 0.2, limits, text
    msg.cycle_time_mean_us, msg.cycle_time_p99_us = 12.0, 30.0
    return msg


def write_cell_log(path, seconds=600.0, cloud_points=20_000, seed=1, event_period_s=30.0):
    """A synthetic lcm-logger file of the cell, `seconds` long; returns the number of events.

    Every `event_period_s` a controller mode change and a move (state MOVING, DONE after two
    thirds of the period), then a plan result, grasp candidates, a demonstration phase and a
    recorded waypoint 0.1 s later; a TCP speed limit for 0.2 s every 1.5 periods; in the last
    second the planner node stops. The joints move on sines (0.4 rad, 20 s period)."""
    rng = np.random.default_rng(seed)
    robot = _core.Robot()
    t0 = 1_800_000_000_000_000
    dsa = _template(lcmtypes.dsa_status_t())
    dsa_cmd = _template(lcmtypes.dsa_command_t())
    clock = _template(lcmtypes.sim_clock_t())
    wrench = lcmtypes.wrench_t()
    wrench.frame, wrench.force = "ft_sensor", [0.1, -0.2, -5.6]
    wrench = _template(wrench)
    gripper = lcmtypes.gripper_status_t()
    gripper.width, gripper.homed = 0.04, True
    gripper = _template(gripper)
    cloud = _template(_cloud(cloud_points, rng))
    obstacles = lcmtypes.obstacle_list_t()
    obstacles.frame = "base_link"
    for k in range(3):
        o = lcmtypes.obstacle_t()
        o.id, o.shape, o.radius, o.half_length = "obstacle_%d" % k, o.SHAPE_CYLINDER, 0.035, 0.3
        o.pose.position, o.pose.orientation = [0.45, -0.2 + 0.2 * k, 0.3], [1.0, 0.0, 0.0, 0.0]
        obstacles.obstacles.append(o)
    obstacles.num_obstacles = 3
    obstacles = _template(obstacles)
    truth = lcmtypes.sim_truth_t()
    truth.scene, truth.frame = "cylinders_scenario_1", "base_link"
    truth.hole_pose.orientation = [1.0, 0.0, 0.0, 0.0]
    truth = _template(truth)
    frames = lcmtypes.frame_list_t()
    frames.source = "sim_bridge"
    camera = lcmtypes.frame_transform_t()
    camera.parent, camera.child = "base_link", "kinect_rgb_optical"
    camera.pose.position, camera.pose.orientation = [0.5, 0.0, 1.5], [0.0, 1.0, 0.0, 0.0]
    frames.frames, frames.num_frames = [camera], 1
    frames = _template(frames)
    nodes = []
    for name in ("planner", "perception", "grasping", "learner"):
        node = lcmtypes.node_status_t()
        node.name, node.state = name, node.STATE_RUNNING
        nodes.append(_template(node))
    node.name, node.state = "planner", node.STATE_STOPPING
    planner_stopping = _template(node)

    log = lcm.EventLog(os.fspath(path), "w", overwrite=True)
    write = log.write_event
    mode, state, limits, text = lcmtypes.controller_command_t.MODE_HOLD, 0, 0, ""
    modes = [lcmtypes.controller_command_t.MODE_JOINT_TRAJECTORY, lcmtypes.controller_command_t.MODE_HOLD,
             lcmtypes.controller_command_t.MODE_STREAM]
    events, period = 0, int(round(event_period_s * 1000))
    last_second = int(seconds * 1000) - 1000
    for ms in range(int(seconds * 1000)):
        t = ms / 1000.0
        utime = t0 + ms * 1000
        write(utime, "DSA_STATUS", _stamp(dsa, utime, ms))
        write(utime + 60, "DSA_COMMAND", _stamp(dsa_cmd, utime, ms))
        write(utime + 80, "SIM_CLOCK", _stamp(clock, utime, ms))
        write(utime + 100, "FT_WRENCH", _stamp(wrench, utime, ms))
        events += 4
        if ms % 10 == 0:
            if ms % period == 0:                       # a mode change every period, a move in it
                mode = modes[(ms // period) % len(modes)]
                state = 1
            elif ms % period == (2 * period // 3) // 10 * 10:
                state = 2
            limits, text = ((lcmtypes.controller_status_t.LIMIT_TCP_SPEED, "tcp speed limited")
                            if ms % (3 * period // 2) < 200 else (0, ""))
            write(utime + 150, "CONTROLLER_STATUS", _status(robot, t, ms, mode, state, limits, text).encode())
            write(utime + 170, "GRIPPER_STATUS", _stamp(gripper, utime, ms // 10))
            events += 2
        if ms % 33 == 0:
            write(utime + 400, "KINECT_POINTS", _stamp(cloud, utime, ms // 33))
            events += 1
        if ms % 100 == 0:
            write(utime + 200, "OBSTACLES", _stamp(obstacles, utime, ms // 100))
            write(utime + 210, "SIM_TRUTH", _stamp(truth, utime, ms // 100))
            events += 2
        if ms % 1000 == 0:
            write(utime + 300, "FRAMES", _stamp(frames, utime, ms // 1000))
            for k, node in enumerate(nodes):
                if k == 0 and ms >= last_second:      # the planner stops
                    node = planner_stopping
                write(utime + 310 + k, "NODE_STATUS", _stamp(node, utime, ms // 1000))
            events += 1 + len(nodes)
        if ms % period == 100:                          # the planner answers each mode change
            result = lcmtypes.plan_result_t()
            result.utime, result.seq, result.request_seq, result.status = utime, ms // period, ms // period, 0
            traj = result.trajectory
            traj.num_joints, traj.num_knots = 6, 20
            traj.joint_names = ["joint_%d" % (j + 1) for j in range(6)]
            traj.time_from_start = [0.1 * k for k in range(20)]
            traj.positions = [(HOME + 0.02 * k).tolist() for k in range(20)]
            traj.velocities = traj.accelerations = [[0.0] * 6 for _ in range(20)]
            write(utime + 500, "PLAN_RESULT", result.encode())
            grasps = lcmtypes.grasp_candidate_list_t()
            grasps.utime, grasps.seq, grasps.frame = utime, ms // period, "base_link"
            for k in range(5):
                g = lcmtypes.grasp_candidate_t()
                g.pose.position, g.pose.orientation = [0.5, 0.05 * k, 0.1], [0.0, 1.0, 0.0, 0.0]
                g.width, g.score, g.category = 0.03, 1.0 - 0.1 * k, "cylinder"
                grasps.candidates.append(g)
            grasps.num_candidates = 5
            write(utime + 520, "GRASP_CANDIDATES", grasps.encode())
            phase = lcmtypes.phase_label_t()
            phase.utime, phase.seq, phase.phase, phase.phase_name = utime, ms // period, ms // period % 4, "approach"
            write(utime + 540, "DEMO_PHASE", phase.encode())
            target = lcmtypes.teleop_target_t()
            target.utime, target.seq, target.deadman, target.waypoint = utime, ms // period, True, True
            target.pose.orientation = [1.0, 0.0, 0.0, 0.0]
            write(utime + 560, "TELEOP_TARGET", target.encode())
            events += 4
    log.close()
    return events


# ---- rows -----------------------------------------------------------------------------------------

class _Context:
    """What the rows share: the synthetic log (written once) and a Playback on it."""

    def __init__(self, args, workdir):
        self.args, self.workdir = args, workdir
        self._log = Path(args.keep) if args.keep else None
        self.playback = None
        self.live = None
        self.open_seconds = None

    def log(self):
        if self._log is None or not self._log.exists():
            self._log = self._log or self.workdir / "cell-10min.lcm"
            print("writing a %g s synthetic log (%d-point clouds) into %s ..."
                  % (self.args.seconds, self.args.cloud_points, self._log.parent), file=sys.stderr, flush=True)
            started = time.perf_counter()
            events = write_cell_log(self._log, self.args.seconds, self.args.cloud_points, self.args.seed)
            print("  %d events, %.2f GB, written in %.0f s" % (events, self._log.stat().st_size / 1e9,
                                                              time.perf_counter() - started), file=sys.stderr)
        return self._log

    def opened(self):
        """A Playback on the log with a SceneView into a viser server on a free 127.0.0.1 port
        (the seek row's figures include the draw, with no browser connected). The open figure
        is Playback's construction: the log index, the jump-to events, the first seek and draw;
        the server and the scene (the URDF) before it are timed apart."""
        if self.playback is None:
            import viser
            from workcell.view.playback import Playback, free_port
            from workcell.view.scene import SceneView
            log = self.log()
            started = time.perf_counter()
            robot = _core.Robot()
            with contextlib.redirect_stdout(io.StringIO()):   # viser's address box: nobody connects
                self.server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
            scene = SceneView(self.server, robot)
            self.setup_seconds = time.perf_counter() - started
            if self.args.cold:
                _drop_cached(log)
            started = time.perf_counter()
            self.playback = Playback(self.server, scene, log, robot)
            self.open_seconds = time.perf_counter() - started
        return self.playback

    def close(self):
        if self.playback is not None:
            self.playback.close()
            with contextlib.redirect_stdout(io.StringIO()):
                self.server.stop()


def _drop_cached(path):
    """Ask the kernel to forget the log's pages, so that open reads it as a fresh log would be
    read (advisory: a file another process holds stays cached)."""
    with contextlib.suppress(OSError, AttributeError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)


def row_open(context):
    playback = context.opened()
    index = playback.index
    size = os.path.getsize(index.path)
    detail = "%d events on %d channels, %.1f GB, %.0f s of log; %d jump-to events; server + SceneView before it %.2f s" % (
        len(index), len(index.channels), size / 1e9, index.duration_s, len(playback.events), context.setup_seconds)
    return ("playback: open a %.0f-minute log (index, events, first seek)" % (index.duration_s / 60),
            "%.2f s" % context.open_seconds, "<= %g s" % OPEN_GOAL_S,
            "yes" if context.open_seconds <= OPEN_GOAL_S else "NO", detail)


def row_seek(context):
    playback = context.opened()
    rng = np.random.default_rng(context.args.seed)
    times = rng.uniform(0.0, playback.duration, context.args.seeks)
    spent = []
    for t in times:
        started = time.perf_counter()
        playback.seek(float(t))
        spent.append(time.perf_counter() - started)
    median, p95 = statistics.median(spent), float(np.percentile(spent, 95))
    return ("playback: seek(T) to %d random T (state + draw)" % len(times),
            "p50 %.0f ms, p95 %.0f ms" % (median * 1e3, p95 * 1e3), "<= %.0f ms" % (SEEK_GOAL_S * 1e3),
            "yes" if p95 <= SEEK_GOAL_S else ("p50 only" if median <= SEEK_GOAL_S else "NO"),
            "max %.0f ms" % (max(spent) * 1e3))


def row_reference(context):
    """LCM's own reader (C, lcm.EventLog) over the same log: what a pass that reads every event
    costs on this machine now, beside the index, which reads the headers only."""
    log = context.log()
    started = time.perf_counter()
    events = sum(1 for _ in lcm.EventLog(os.fspath(log), "r"))
    spent = time.perf_counter() - started
    return ("reference: lcm.EventLog reads the same log (every event's data)", "%.2f s" % spent, "", "",
            "%d events" % events)


# ---- the live rows: the view on a bus under the load ------------------------------------

# The load of the live rows: the robot at 30 Hz and an 80,000-point Kinect cloud at 5 Hz.
LIVE_STATUS_HZ = 30.0
LIVE_CLOUD_HZ = 5.0
LIVE_CLOUD_POINTS = 80_000
LIVE_VIEWPORT = (1280, 800)
LIVE_WARMUP_S = 5.0
LATENCY_GOAL_S = 0.050
CPU_GOAL = 0.25
# Runs in the page: the wall time (ms) at which each "cycle N" of the side panel first shows.
CYCLE_OBSERVER = r"""
() => {
  window.__cycles = {};
  const note = (text, now) => {
    const re = /cycle (\d+)/g;
    let m;
    while ((m = re.exec(text || "")) !== null) {
      if (!(m[1] in window.__cycles)) window.__cycles[m[1]] = now;
    }
  };
  // Only the nodes that changed are read: document.body.innerText would lay the page out on
  // every mutation and slow the page it measures.
  new MutationObserver(records => {
    const now = Date.now();
    for (const r of records) {
      if (r.type === "characterData") note(r.target.textContent, now);
      for (const n of r.addedNodes) note(n.textContent, now);
    }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
  note(document.body.textContent, Date.now());
}
"""


def _live_cloud(points, rng, seq):
    msg = lcmtypes.point_cloud_t()
    msg.utime, msg.seq, msg.frame = int(time.time() * 1e6), seq, "base_link"
    xyz = rng.uniform([0.2, -0.6, 0.0], [1.0, 0.6, 0.6], (points, 3)).astype(np.float32)
    msg.num_points, msg.xyz = points, xyz.tolist()
    msg.num_colors, msg.rgb = points, [bytes(c) for c in rng.integers(0, 255, (points, 3), np.uint8)]
    return msg.encode()


def _cpu_seconds(pid):
    """User + system CPU time of a process so far, s (/proc/PID/stat fields 14 and 15)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wait_for_line(process, needle, timeout_s):
    """The first line of `process`'s output containing `needle`; RuntimeError with what it said."""
    import selectors
    selector = selectors.DefaultSelector()
    selector.register(process.stdout, selectors.EVENT_READ)
    said, end = [], time.monotonic() + timeout_s
    while time.monotonic() < end:
        if process.poll() is not None:
            break
        if selector.select(timeout=0.2):
            line = process.stdout.readline()
            said.append(line.strip())
            if needle in line:
                return line
    raise RuntimeError("the view did not start: " + " / ".join(said[-5:]))


class _WireClient:
    """A second client of the view's websocket, in a thread of the bench: the time each "cycle N"
    first arrives on the wire, before any browser has parsed or drawn it. viser 1.1.1 frames each
    websocket message as two little-endian u64 (the payload's size, then its msgpack part's) and
    the zstd-compressed payload, whose panel texts are plain strings."""

    def __init__(self, port):
        import threading
        self.port, self.seen, self.error = port, {}, None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        import re

        import viser
        import websockets.sync.client
        import zstandard
        pattern = re.compile(rb"cycle (\d+)")
        try:
            with websockets.sync.client.connect("ws://127.0.0.1:%d" % self.port, max_size=None,
                                                subprotocols=["viser-v%s" % viser.__version__]) as socket:
                inflate = zstandard.ZstdDecompressor()
                while not self._stop.is_set():
                    try:
                        data = socket.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    now = time.time()
                    if isinstance(data, str):
                        data = data.encode()
                    payload = inflate.decompress(data[16:], max_output_size=int.from_bytes(data[:8], "little"))
                    for match in pattern.finditer(payload):
                        self.seen.setdefault(int(match.group(1)), now)
        except Exception as error:   # the row says it
            self.error = "%s: %s" % (type(error).__name__, error)

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5)


def _live_run(context):
    """One run of `tools/workcell view` (its own process, as a user starts it) on a private bus,
    a headless chromium on its page, and the load published for `--live-seconds`: the publish
    time of each status, the time its cycle first showed in the page, the view's CPU time."""
    if getattr(context, "live", None) is not None:
        return context.live
    import subprocess

    from workcell.bus import private_url
    from workcell.view import browser
    from workcell.view.playback import free_port

    seconds = context.args.live_seconds
    robot = _core.Robot()
    url, port = private_url(), free_port()
    rng = np.random.default_rng(context.args.seed)
    clouds = [_live_cloud(LIVE_CLOUD_POINTS, rng, i) for i in range(4)]
    view = subprocess.Popen([sys.executable, "-m", "workcell.cli.view", "--lcm-url", url, "--port", str(port),
                             "--no-drive"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        _wait_for_line(view, "open http://", 60.0)
        bus = lcm.LCM(url)
        published = {}
        wire = _WireClient(port)
        with browser.open_page(f"http://127.0.0.1:{port}", viewport=LIVE_VIEWPORT) as page:
            browser.wait_for_scene(page)
            page.evaluate(CYCLE_OBSERVER)
            # The load runs LIVE_WARMUP_S before the window: a software-WebGL page spends its first
            # seconds compiling shaders and building the robot's geometry, which a running view
            # has long done.
            begin = time.monotonic()
            wall_start = begin + LIVE_WARMUP_S
            cpu_start = None
            next_status = next_cloud = begin
            seq = 0
            while time.monotonic() - wall_start < seconds:
                now = time.monotonic()
                if cpu_start is None and now >= wall_start:
                    cpu_start, wall_start = _cpu_seconds(view.pid), now
                if now >= next_status:
                    seq += 1
                    t = now - begin
                    msg = _status(robot, t, seq, 0, 0, 0, "")
                    if cpu_start is not None:
                        published[seq] = time.time()
                    bus.publish("CONTROLLER_STATUS", msg.encode())
                    next_status += 1.0 / LIVE_STATUS_HZ
                if now >= next_cloud:
                    bus.publish("KINECT_POINTS", clouds[int(now * LIVE_CLOUD_HZ) % len(clouds)])
                    next_cloud += 1.0 / LIVE_CLOUD_HZ
                time.sleep(max(0.0, min(next_status, next_cloud) - time.monotonic()))
            cpu = (_cpu_seconds(view.pid) - cpu_start) / (time.monotonic() - wall_start)
            page.wait_for_timeout(500)   # the last statuses' draws
            shown = page.evaluate("() => window.__cycles")
        wire.close()
    finally:
        view.terminate()
        try:
            view.wait(timeout=10)
        except subprocess.TimeoutExpired:
            view.kill()
    latencies = np.array([shown[str(s)] * 1e-3 - t for s, t in published.items() if str(s) in shown])
    on_wire = np.array([wire.seen[s] - t for s, t in published.items() if s in wire.seen])
    context.live = {"latencies": latencies, "wire": on_wire, "wire_error": wire.error, "published": len(published),
                    "cpu": cpu, "seconds": seconds}
    return context.live


def _latency_row(figure, lat, run, what):
    if not len(lat):
        raise RuntimeError("no status of %d %s" % (run["published"], what))
    p50, p95 = float(np.median(lat)), float(np.percentile(lat, 95))
    return (figure, "p50 %.0f ms, p95 %.0f ms" % (p50 * 1e3, p95 * 1e3), "p50 <= %.0f ms" % (LATENCY_GOAL_S * 1e3),
            "yes" if p50 <= LATENCY_GOAL_S else "NO",
            "%d of %d statuses %s, %.0f s" % (len(lat), run["published"], what, run["seconds"]))


def row_latency(context):
    """Two figures of one run: what the view sends (on the wire, every browser's input) and what a
    headless chromium shows with software WebGL (its frame rate caps how many statuses it shows)."""
    run = _live_run(context)
    if run["wire_error"]:
        raise RuntimeError("the wire client: %s" % run["wire_error"])
    return [_latency_row("live: CONTROLLER_STATUS -> the view's update on the websocket (30 Hz robot, 80k cloud 5 Hz)",
                         run["wire"], run, "sent (the 30 Hz render sends the newest)"),
            _latency_row("live: CONTROLLER_STATUS -> shown in headless chromium (software WebGL, %dx%d)" % LIVE_VIEWPORT,
                         run["latencies"], run, "shown (one per frame the page draws)")]


def row_cpu(context):
    run = _live_run(context)
    return ("live: the view's CPU under that load (server and bus, one process)",
            "%.0f %% of one core" % (100 * run["cpu"]), "<= %.0f %%" % (100 * CPU_GOAL),
            "yes" if run["cpu"] <= CPU_GOAL else "NO", "user + system time over %.0f s, browser connected" % run["seconds"])


ROWS = {"latency": row_latency, "cpu": row_cpu, "open": row_open, "seek": row_seek, "reference": row_reference}




def main(argv=None):
    parser = argparse.ArgumentParser(prog="tools/workcell bench view", description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default=",".join(ROWS), help="rows, comma-separated (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=600.0, help="the synthetic log's length (default 600)")
    parser.add_argument("--cloud-points", type=int, default=20_000, help="points per KINECT_POINTS (default 20000)")
    parser.add_argument("--seeks", type=int, default=20, help="random seeks (default 20)")
    parser.add_argument("--live-seconds", type=float, default=20.0,
                        help="latency, cpu: seconds of load on the live view (default 20)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--cold", action="store_true", help="open: ask the kernel to drop the log's cached pages "
                                                            "first (default: as a log just recorded is, cached)")
    parser.add_argument("--keep", metavar="LOG", help="write the synthetic log here (or reuse it if it exists) "
                                                      "instead of a temporary folder")
    args = parser.parse_args(argv)
    only = [name.strip() for name in args.only.split(",") if name.strip()]
    unknown = [name for name in only if name not in ROWS]
    if unknown:
        parser.error("unknown row(s) %s; rows: %s" % (", ".join(unknown), ", ".join(ROWS)))
    lines = [("figure", "measured", "goal", "met?", "detail")]
    with tempfile.TemporaryDirectory() as workdir:
        context = _Context(args, Path(workdir))
        try:
            for name in only:
                print("%s ..." % name, file=sys.stderr, flush=True)
                try:
                    row = ROWS[name](context)
                    lines.extend(row if isinstance(row, list) else [row])
                except Exception as error:   # the table says what broke
                    lines.append((name, "could not be measured", "", "", "%s: %s" % (type(error).__name__, str(error)[:200])))
        finally:
            context.close()
    print_table(lines)
    print("\nload average at the end (1, 5, 15 min): %.1f %.1f %.1f on %d cores" % (os.getloadavg() + (os.cpu_count(),)))
    print("\ncommand: tools/workcell bench view --only %s --seconds %g --cloud-points %d --seeks %d --live-seconds %g "
          "--seed %d%s" % (",".join(only), args.seconds, args.cloud_points, args.seeks, args.live_seconds, args.seed,
                           " --cold" if args.cold else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
