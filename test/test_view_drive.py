"""The browser's drive panel end to end: a headless Chromium (workcell.view.browser) on the live
view (workcell.view.live) of a lockstep cell, paced at real time (max_speed 1) so the view's 50 Hz
stream is the controller's. The gizmo is dragged with Playwright's mouse at the screen position of
its arrow (projected through the camera the browser reports), the deadman and the buttons are
clicked, a slider is moved with the keyboard, as a person would (workcell.view.operator, the
scripted operator the demo uses too; the robot is not drawn: operator.NoScene).

The test thread drives the browser; the bus thread is the view's own loop (LiveView.run), as in
`tools/workcell view`. Waits poll what the bus thread saw, bounded in the controller's time."""
import os
import socket
import threading
import time

import numpy as np
import pytest

from workcell import lcmtypes, paths

SIM = str(paths.binary_path("sim_bridge"))
CONTROLLER = str(paths.binary_path("rt_controller"))
pytestmark = pytest.mark.skipif(not (os.path.exists(SIM) and os.path.exists(CONTROLLER)
                                     and os.path.exists("/usr/bin/chromium")), reason="not built, or no chromium")

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t
TARGET = lcmtypes.teleop_target_t
# The camera, from the TCP: in front of the arm (+x), a little to its right and above, so the
# tool's y (base y) and z (base -z) arrows are seen nearly side-on.
CAMERA_OFFSET = np.array([0.45, -0.2, 0.25])
VIEWPORT = (1000, 700)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Drive:
    """The cell, the view, its panel, a page on it and the scripted operator at that page
    (workcell.view.operator: the mouse and the clicks); what was heard on TELEOP_TARGET and
    CONTROLLER_STATUS (appended by the bus thread)."""

    def __init__(self, cell, live, panel, page, targets, statuses):
        from workcell.view.operator import Operator
        self.cell, self.live, self.panel, self.page = cell, live, panel, page
        self.targets, self.statuses = targets, statuses
        self.c = live.controller
        self.operator = Operator(page, live.server, panel, wait=self.until)

    def until(self, done, what, sim_seconds=10.0, wall_seconds=90.0):
        """Poll done() (the bus thread's results) until true; fail after `sim_seconds` of the
        controller's time (or `wall_seconds` of the wall's, should the cell stall)."""
        end = self.c.utime + int(sim_seconds * 1e6)
        deadline = time.monotonic() + wall_seconds
        while not done():
            self.cell.check_alive()
            assert self.c.utime <= end and time.monotonic() < deadline, \
                f"{what}: not within {sim_seconds:g} s of the controller's time; the panel says: {self.panel.message!r}"
            time.sleep(0.01)

    def sim_wait(self, seconds):
        end = self.c.utime + int(seconds * 1e6)
        self.until(lambda: self.c.utime >= end, f"{seconds:g} s of the controller's time", seconds + 5.0)

    def tcp(self):
        return self.c.tcp_position()

    # -- the page, through the operator --

    def click_deadman(self):
        self.operator.click_checkbox("Deadman")

    def click(self, label):
        self.operator.click_button(label)

    def deadman_on(self):
        self.click_deadman()
        self.until(lambda: self.panel.engaged and self.c.status.mode == CMD.MODE_STREAM, "the stream mode entered")

    def drag_gizmo(self, axis, distance):
        return self.operator.drag_gizmo(axis, distance)

    def gizmo_position(self):
        return self.operator.gizmo_position()


@pytest.fixture(scope="module")
def chromium():
    """One browser for the module's pages (starting Chromium costs seconds on a loaded host)."""
    from workcell.view import browser
    with browser.launch() as b:
        yield b


@pytest.fixture
def drive(tmp_path, chromium):
    import viser

    from workcell import _core
    from workcell.cell import LockstepCell
    from workcell.view import browser
    from workcell.view.drive import DrivePanel
    from workcell.view.live import LiveView
    from workcell.view.operator import NoScene

    overrides = {"scene_file": paths.scene("empty_cell"), "max_speed": 1, "lockstep_timeout_ms": 200}
    with LockstepCell(overrides=overrides, workdir=tmp_path, name="view_drive_test") as cell:
        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
        live = LiveView(cell.node, server, _core.Robot(), controller_url=cell.url, scene=NoScene())
        stop = threading.Event()
        bus = None
        try:
            panel = DrivePanel(live, program_dir=tmp_path / "programs")
            targets, statuses = [], []
            cell.node.subscribe("TELEOP_TARGET", TARGET, targets.append)
            cell.node.subscribe("CONTROLLER_STATUS", STATUS, statuses.append)
            live.controller.wait_ready(settle=0.5)
            T0 = live.controller.tcp()
            bus = threading.Thread(target=live.run, kwargs={"until": stop.is_set}, name="view-bus")
            bus.start()
            url = browser.camera_url(f"http://127.0.0.1:{server.get_port()}",
                                     (T0[:3, 3] + CAMERA_OFFSET, T0[:3, 3]))
            with browser.open_page(url, VIEWPORT, browser=chromium, timeout_s=60) as page:
                browser.wait_for_scene(page, text="deadman off")
                d = Drive(cell, live, panel, page, targets, statuses)
                d.operator.wait_for_camera()
                yield d
        finally:
            stop.set()
            if bus is not None:
                bus.join(timeout=30)
            live.close()
            server.stop()


def test_a_gizmo_drag_streams_the_pose_the_arm_follows_and_the_released_deadman_holds(drive):
    d = drive
    T0 = d.c.tcp()
    d.deadman_on()
    goal = d.drag_gizmo(axis=1, distance=0.05)        # the tool's y: base +y at the start pose
    # The browser's gizmo went where the mouse took it (the projection and the drag are right) ...
    d.until(lambda: np.linalg.norm(d.gizmo_position() - goal[:3, 3]) < 0.01, "the gizmo at the dragged pose")
    target = d.gizmo_position()
    assert np.linalg.norm(target - T0[:3, 3]) > 0.04
    # ... its pose went out on TELEOP_TARGET with the deadman held ...
    d.until(lambda: any(np.linalg.norm(np.array(m.pose.position) - target) < 1e-4 for m in list(d.targets)),
            "the gizmo's pose on TELEOP_TARGET")
    streamed = [m for m in list(d.targets) if m.kind == TARGET.TARGET_POSE and m.deadman]
    assert len(streamed) > 10
    assert len({tuple(np.round(m.pose.position, 4)) for m in streamed}) > 2, "no intermediate poses of the drag"
    # ... and the arm followed it there.
    d.until(lambda: np.linalg.norm(d.tcp() - target) < 2e-3, "the TCP at the gizmo")
    d.sim_wait(0.3)
    assert np.linalg.norm(d.tcp() - target) < 2e-3
    assert d.c.status.state != STATUS.STATE_STOPPED

    # Releasing the deadman holds the arm where it is; a drag now moves nothing, and the gizmo
    # goes back to the TCP.
    d.click_deadman()
    d.until(lambda: not d.panel.engaged, "the deadman released")
    d.until(lambda: d.c.status.mode == CMD.MODE_HOLD, "MODE_HOLD after the release")
    held = d.tcp()
    sent = len(d.targets)
    d.drag_gizmo(axis=2, distance=0.05)
    d.sim_wait(0.5)
    assert np.linalg.norm(d.tcp() - held) < 1e-3, "the arm moved with the deadman released"
    assert not any(m.deadman for m in list(d.targets)[sent:]), "a target with the deadman held after the release"
    d.until(lambda: np.linalg.norm(d.gizmo_position() - d.tcp()) < 1e-3, "the gizmo back at the TCP")
    assert "deadman off" in d.page.inner_text("body")


def test_three_recorded_waypoints_replay_as_a_program_through_all_three(drive):
    from workcell import _core
    from workcell.programming import program
    d = drive
    d.deadman_on()
    recorded = d.panel.recorder.waypoints

    def record(n):
        d.click("Record waypoint")
        d.until(lambda: len(recorded) == n and not d.panel.recorder.pending, f"waypoint {n} recorded")
        d.page.get_by_text(f"p{n}: (").wait_for()           # listed in the panel

    record(1)
    d.drag_gizmo(axis=2, distance=0.06)                   # the tool's z: down
    target = d.gizmo_position()
    d.until(lambda: np.linalg.norm(d.tcp() - target) < 2e-3, "the TCP at the gizmo")
    record(2)
    # Joint 1 by 8 degrees with the keyboard on its slider: a joint target (TARGET_JOINTS).
    q1 = d.c.joints()[0]
    thumb = d.page.get_by_role("slider").first
    thumb.focus()
    for _ in range(16):
        thumb.press("ArrowRight")
    d.until(lambda: any(m.kind == TARGET.TARGET_JOINTS and m.deadman for m in list(d.targets)), "a joint target")
    d.until(lambda: abs(d.c.joints()[0] - (q1 + np.radians(8.0))) < 0.01, "joint 1 jogged 8 degrees")
    record(3)
    assert all(w.settled for w in recorded)
    p = [w.tcp[:3, 3] for w in recorded]
    assert min(np.linalg.norm(p[0] - p[1]), np.linalg.norm(p[1] - p[2]), np.linalg.norm(p[0] - p[2])) > 0.03

    first = len(d.statuses)
    d.click("Replay program")
    d.until(lambda: d.panel.last_report is not None, "the replay's end", sim_seconds=40.0)
    assert d.panel.last_report.ok, d.panel.last_report.error
    assert not d.panel.engaged and d.panel.deadman.value is False, "the deadman stayed on through the replay"
    d.page.get_by_text("replayed teleop-").wait_for()
    # The program file: written whole, the three waypoints as recorded.
    files = sorted((d.panel.program_dir).glob("teleop-*.yaml"))
    assert files == [d.panel.last_program]
    prog = program.load(files[0], robot=_core.Robot())
    assert prog.names() == ["p1", "p2", "p3"]
    for w, r in zip(prog.waypoints, recorded):
        assert np.linalg.norm(w.position - r.tcp[:3, 3]) < 1e-6
    # The arm passed them, in order.
    executed = np.array([s.tcp_pose.position for s in d.statuses[first:]])
    k = 0
    for w in prog.waypoints:
        gaps = np.linalg.norm(executed[k:] - w.position, axis=1)
        assert gaps.size and gaps.min() < 2e-3, f"{w.name} not passed: {gaps.min() * 1e3:.1f} mm at the closest"
        k += int(np.argmin(gaps))


def test_stop_during_a_replay_holds_the_arm_short_of_the_goal_and_says_so(tmp_path):
    """No browser: the Stop button's callback called as viser would, from a timer while the
    replay runs (the replay blocks the action queue; Stop acts through the panel's tick)."""
    import types

    import viser

    from workcell import _core
    from workcell.cell import LockstepCell
    from workcell.programming.teleop import RecordedWaypoint
    from workcell.view.drive import DrivePanel
    from workcell.view.live import LiveView
    from workcell.view.operator import NoScene

    overrides = {"scene_file": paths.scene("empty_cell"), "max_speed": 1, "lockstep_timeout_ms": 200}
    with LockstepCell(overrides=overrides, workdir=tmp_path, name="view_drive_stop_test") as cell:
        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
        robot = _core.Robot()
        live = LiveView(cell.node, server, robot, controller_url=cell.url, scene=NoScene())
        try:
            panel = DrivePanel(live, program_dir=tmp_path / "programs")
            c = live.controller
            c.wait_ready(settle=0.5)
            T0, q0 = c.tcp(), c.joints()
            T1 = T0.copy()
            T1[1, 3] += 0.2
            q1 = np.asarray(robot.ik_nearest(T1, q0), float)
            panel.recorder.waypoints.extend([RecordedWaypoint("p1", q0, T0, 1, True, c.sim_time),
                                             RecordedWaypoint("p2", q1, T1, 2, True, c.sim_time)])

            def press_stop_on_the_way():
                if np.linalg.norm(c.tcp_position() - T0[:3, 3]) > 0.05:
                    timer.cancel()
                    panel._on_stop_click(types.SimpleNamespace(client=object(), target=panel.stop_button))
            timer = cell.node.every(0.02, press_stop_on_the_way)
            panel.replay_button.value = True       # a click: the button's callback posts the replay
            live.run(until=lambda: panel.last_report is not None)
            report = panel.last_report
            assert not report.ok and "stopped by Stop" in panel.message, panel.message
            assert c.status.mode == CMD.MODE_HOLD and c.status.state != STATUS.STATE_STOPPED
            c.wait_sim(0.3)
            rest = c.tcp_position()
            c.wait_sim(0.5)
            assert np.linalg.norm(c.tcp_position() - rest) < 1e-3, "the arm did not hold after Stop"
            assert np.linalg.norm(rest - T1[:3, 3]) > 0.05, "the replay went on to its goal"
            assert panel.last_program.exists()
        finally:
            live.close()
            server.stop()
