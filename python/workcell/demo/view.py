"""The demo's view part (thesis section 3.4, Fig. 3.15): the cell seen and driven in a browser, and
the drive played back from its log — the browser view (docs/view.md) measured end to end.

1. Live drive. A lockstep cell (empty_cell, paced at real time) with its whole traffic recorded
   (LockstepCell's record_dir), the live view and its drive panel on a free 127.0.0.1 port, and
   headless Chromium (workcell.view.browser) on the page. The scripted operator
   (workcell.view.operator) ticks the deadman and drags the gizmo's arrow 5 cm with the mouse;
   the rows: how close the arm came to the gizmo's target, how many targets went out on
   TELEOP_TARGET with the deadman held, and, the deadman unticked, that a second drag moves
   nothing. The robot is not drawn in this page (operator.NoScene, the browser test's choice):
   software WebGL renders it at seconds a frame on a 2-core host, and every mouse action waits
   for frames; the gizmo and the panel are what the operator uses, and step 3 draws the robot.
2. Playback of the log just recorded (workcell.view.playback): the time to open it, and at three
   times the joints the scene shows against the logged CONTROLLER_STATUS joints, read
   independently of the playback's index (logfile.read_channel).
3. One frame of that log rendered headless at the end of the drag (render_log_frame, the robot
   drawn) into RUN_DIR/view_drive.png, with no request off 127.0.0.1.
"""
from __future__ import annotations

import contextlib
import io
import threading
import time
from pathlib import Path

import numpy as np

from workcell.demo.part import Row

DRAG_M = 0.05                  # the gizmo drag, along the tool's y (base +y at the start pose)
DRAG_AXIS = 1
REACH_GOAL_M = 2e-3            # the arm at the gizmo's target (the browser test's bound)
HOLD_GOAL_M = 1e-3             # the arm's motion on a drag with the deadman released
MIN_STREAMED = 10              # targets with the deadman held (50 Hz: 0.2 s of streaming)
OPEN_GOAL_S = 3.0              # docs/view.md's figure for a 10-minute log; this one is shorter
JOINTS_GOAL_RAD = 1e-9
# The page's camera, from the TCP (as test/test_view_drive.py): in front of the arm, a little to
# its right and above, so the tool's y and z arrows are seen nearly side-on.
CAMERA_OFFSET = np.array([0.45, -0.2, 0.25])
VIEWPORT = (1000, 700)
# The rendered frame's camera, from the dragged target: far enough back to show the arm's upper
# half with the tool, looking a little below the TCP.
FRAME_CAMERA_OFFSET = np.array([0.75, -0.65, 0.35])
FRAME_LOOK_OFFSET = np.array([-0.2, 0.0, -0.15])
FRAME_SIZE = (1280, 800)
PNG_NAME = "view_drive.png"
CELL_OVERRIDES = {"max_speed": 1, "lockstep_timeout_ms": 200}


def first_time_at(times, positions, point, tolerance):
    """The first of `times` whose row of `positions` (N, 3) is within `tolerance` of `point`, or
    None when none is."""
    positions = np.asarray(positions, float).reshape(-1, 3)
    if not len(positions):
        return None
    near = np.flatnonzero(np.linalg.norm(positions - np.asarray(point, float), axis=1) <= tolerance)
    return float(np.asarray(times)[near[0]]) if near.size else None


def joints_at(times, joints, t):
    """The joints of the last sample at or before `t` (what a view shows at t: the newest status);
    ValueError before the first sample."""
    i = int(np.searchsorted(np.asarray(times, float), t, side="right")) - 1
    if i < 0:
        raise ValueError("no sample at or before %g s" % t)
    return np.asarray(joints[i], float)


def check_times(duration, moment=None):
    """Three times to check a playback at: a quarter in, `moment` (the drag; else the middle),
    and near the end — before, during and after the motion."""
    middle = duration / 2.0 if moment is None else min(max(moment, 0.0), duration)
    return [0.25 * duration, middle, 0.95 * duration]


class _Bus:
    """The view's bus thread (LiveView.run) for the length of a with-block."""

    def __init__(self, live):
        self.stop = threading.Event()
        self.thread = threading.Thread(target=live.run, kwargs={"until": self.stop.is_set}, name="view-bus")

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(timeout=30)


def drive_rows(ctx, workdir: Path, chromium):
    """Step 1; returns (rows, the log's path or None, the dragged target position or None)."""
    import viser

    from workcell import lcmtypes, paths
    from workcell.cell import LockstepCell
    from workcell.view import browser
    from workcell.view.drive import DrivePanel
    from workcell.view.live import LiveView
    from workcell.view.operator import NoScene, Operator
    from workcell.view.playback import free_port

    CMD, TARGET = lcmtypes.controller_command_t, lcmtypes.teleop_target_t
    rows: list[Row] = []
    overrides = dict(CELL_OVERRIDES, scene_file=paths.scene("empty_cell"))
    target = None
    with LockstepCell(overrides=overrides, workdir=workdir, name="view_demo", record_dir=workdir / "log") as cell:
        log_path = cell.log_path
        with contextlib.redirect_stdout(io.StringIO()):   # viser's address box: the row says the port
            server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
        live = LiveView(cell.node, server, ctx.robot, controller_url=cell.url, scene=NoScene())
        try:
            panel = DrivePanel(live, program_dir=workdir / "programs")
            targets = []
            cell.node.subscribe("TELEOP_TARGET", TARGET, targets.append)
            c = live.controller
            c.wait_ready(settle=0.5)
            T0 = c.tcp()

            def until(done, what, sim_seconds=10.0, wall_seconds=90.0):
                end = c.utime + int(sim_seconds * 1e6)
                deadline = time.monotonic() + wall_seconds
                while not done():
                    cell.check_alive()
                    if c.utime > end or time.monotonic() > deadline:
                        raise TimeoutError(f"{what}: not within {sim_seconds:g} s of the controller's time; "
                                           f"the panel says {panel.message!r}")
                    time.sleep(0.01)

            def sim_wait(seconds):
                end = c.utime + int(seconds * 1e6)
                until(lambda: c.utime >= end, f"{seconds:g} s of the controller's time", seconds + 5.0)

            url = browser.camera_url(f"http://127.0.0.1:{server.get_port()}", (T0[:3, 3] + CAMERA_OFFSET, T0[:3, 3]))
            with _Bus(live), browser.open_page(url, VIEWPORT, browser=chromium, timeout_s=60) as page:
                browser.wait_for_scene(page, text="deadman off")
                op = Operator(page, server, panel, wait=until)
                op.wait_for_camera()
                op.click_checkbox("Deadman")
                until(lambda: panel.engaged and c.status.mode == CMD.MODE_STREAM, "the stream mode entered")
                goal = op.drag_gizmo(axis=DRAG_AXIS, distance=DRAG_M)
                until(lambda: np.linalg.norm(op.gizmo_position() - goal[:3, 3]) < 0.01, "the gizmo at the dragged pose")
                target = op.gizmo_position()
                dragged = np.linalg.norm(target - T0[:3, 3])
                with contextlib.suppress(TimeoutError):     # the row says how far it stayed
                    until(lambda: np.linalg.norm(c.tcp_position() - target) < REACH_GOAL_M, "the TCP at the gizmo")
                sim_wait(0.3)
                gap = np.linalg.norm(c.tcp_position() - target)
                rows.append((f"drive: mouse drag {DRAG_M * 1e2:.0f} cm (robot not drawn), TCP to gizmo",
                             f"{gap * 1e3:.2f} mm (gizmo {dragged * 1e2:.1f} cm)",
                             f"<= {REACH_GOAL_M * 1e3:.0f} mm", gap <= REACH_GOAL_M and dragged > 0.8 * DRAG_M))
                streamed = [m for m in list(targets) if m.kind == TARGET.TARGET_POSE and m.deadman]
                poses = len({tuple(np.round(m.pose.position, 4)) for m in streamed})
                rows.append(("drive: TELEOP_TARGET streamed, deadman held", f"{len(streamed)} ({poses} poses)",
                             f">= {MIN_STREAMED}, > 2 poses", len(streamed) >= MIN_STREAMED and poses > 2))

                op.click_checkbox("Deadman")
                until(lambda: not panel.engaged and c.status.mode == CMD.MODE_HOLD, "MODE_HOLD after the release")
                held = c.tcp_position()
                sent = len(targets)
                op.drag_gizmo(axis=2, distance=DRAG_M)
                sim_wait(0.5)
                moved = np.linalg.norm(c.tcp_position() - held)
                armed = sum(1 for m in list(targets)[sent:] if m.deadman)
                rows.append(("drive: deadman off, second drag: arm moved", f"{moved * 1e3:.3f} mm ({armed} armed)",
                             f"< {HOLD_GOAL_M * 1e3:.0f} mm, 0 armed", moved < HOLD_GOAL_M and armed == 0))
        finally:
            live.close()
            with contextlib.redirect_stdout(io.StringIO()):
                server.stop()
    return rows, log_path, target


def playback_rows(log_path, target):
    """Step 2; returns (rows, the log time of the end of the drag or None)."""
    from workcell import logfile
    from workcell.view.playback import open_playback

    start = time.monotonic()
    with contextlib.redirect_stdout(io.StringIO()):
        pb, server = open_playback(log_path)
    opened = time.monotonic() - start
    try:
        rows = [(f"playback: open the drive's log ({pb.duration:.0f} s)", f"{opened:.2f} s",
                 f"<= {OPEN_GOAL_S:.0f} s", opened <= OPEN_GOAL_S)]
        statuses = logfile.read_channel(log_path, "CONTROLLER_STATUS")
        joints = [m.joint_position for m in statuses.messages]
        moment = None
        if target is not None:
            sent = logfile.read_channel(log_path, "TELEOP_TARGET")
            moment = first_time_at(sent.times, [m.pose.position for m in sent.messages], target, 1e-4)
        worst, checked = 0.0, []
        for t in check_times(pb.duration, moment):
            pb.seek(t)
            shown = pb.scene.robot_joints_shown()
            if shown is None:
                worst = float("inf")
                break
            worst = max(worst, float(np.max(np.abs(shown - joints_at(statuses.times, joints, pb.time)))))
            checked.append(pb.time)
        rows.append((f"playback: joints shown vs logged at {', '.join('%.1f' % t for t in checked)} s",
                     f"max {worst:.1e} rad",
                     f"< {JOINTS_GOAL_RAD:.0e} rad", worst < JOINTS_GOAL_RAD and len(checked) == 3))
        return rows, moment
    finally:
        pb.close()
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


def frame_rows(ctx, log_path, moment, target, chromium):
    """Step 3."""
    from workcell.view.playback import render_log_frame

    png = Path(ctx.run_dir) / PNG_NAME
    at = moment if moment is not None else 0.0
    camera = None
    if target is not None:
        camera = (np.asarray(target) + FRAME_CAMERA_OFFSET, np.asarray(target) + FRAME_LOOK_OFFSET)
    start = time.monotonic()
    try:
        render_log_frame(log_path, png, at, camera=camera, size=FRAME_SIZE, robot=ctx.robot, browser=chromium)
        off_host, ok = "0", png.exists()
    except RuntimeError as error:        # render_log_frame's "the page requested N URL(s) off 127.0.0.1"
        off_host, ok = str(error)[:26], False
    seconds = time.monotonic() - start
    ctx.notes.append(f"view: the frame at the drag ({at:.2f} s of the log, {seconds:.0f} s to render): {png}")
    return [(f"frame at {at:.1f} s -> {PNG_NAME}, requests off host", off_host, "0", ok)]


def run(ctx) -> list[Row]:
    from workcell.view import browser

    workdir = Path(ctx.run_dir) / "view"
    workdir.mkdir(parents=True, exist_ok=True)
    rows: list[Row] = []
    with browser.launch() as chromium:     # one Chromium for the page and the frame
        log_path, target = None, None
        try:
            got, log_path, target = drive_rows(ctx, workdir, chromium)
            rows += got
        except Exception as e:  # the log may still hold the drive: play back what there is
            rows.append(("drive: ran to the end", f"{type(e).__name__}: {e}"[:26], "no error", False))
        if log_path is None or not Path(log_path).exists():
            return rows + [("playback: the drive's log", "not recorded", "recorded", False)]
        ctx.notes.append(f"view: the drive's log: {log_path}   (tools/workcell view {log_path})")
        moment = None
        try:
            got, moment = playback_rows(log_path, target)
            rows += got
        except Exception as e:
            rows.append(("playback: ran to the end", f"{type(e).__name__}: {e}"[:26], "no error", False))
        try:
            rows += frame_rows(ctx, log_path, moment, target, chromium)
        except Exception as e:
            rows.append(("frame: rendered", f"{type(e).__name__}: {e}"[:26], "no error", False))
    return rows
