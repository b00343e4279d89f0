"""The browser view with two arms on one bus (LEFT_/RIGHT_ channels, workcell.channels): CellState
keeps the robots apart, each in its own base frame placed at world -> <name>_base_link from
FRAMES; SceneView draws a URDF robot per prefix at that pose with its own panel block; LiveView
subscribes the robots it hears on a memq:// bus. The single-arm names stay as they were
(test_view_state.py, test_view_scene.py)."""
import math

import lcm
import numpy as np
import pytest

from test_view_state import obstacles, pose, rot_z, sphere, status
from workcell import frame_list_t, gripper_status_t, wrench_t
from workcell.frames import frame_list
from workcell.view.state import CellState

Q_LEFT = np.array([0.3, 0.4, -0.3, 0.2, -0.9, 0.4])
Q_RIGHT = np.array([-0.5, 0.1, 0.2, -0.4, 0.6, -0.2])
LEFT_BASE = pose((0.0, 0.6, 0.0), rot_z(-0.3))
RIGHT_BASE = pose((0.0, -0.6, 0.0), rot_z(0.4))


def two_arm_frames():
    return frame_list([("world", "left_base_link", LEFT_BASE), ("world", "right_base_link", RIGHT_BASE)], "test")


def gripper(width):
    g = gripper_status_t()
    g.width, g.alarm_text = width, ""
    return g


def two_arms(robot, **options):
    s = CellState(robot, **options)
    s.apply("LEFT_CONTROLLER_STATUS", status(robot, Q_LEFT, seq=11), 0.0)
    s.apply("RIGHT_CONTROLLER_STATUS", status(robot, Q_RIGHT, seq=22), 0.0)
    s.apply("LEFT_GRIPPER_STATUS", gripper(0.01), 0.0)
    s.apply("RIGHT_GRIPPER_STATUS", gripper(0.04), 0.0)
    return s


# ---- the state -----------------------------------------------------------------------------------

def test_two_prefixed_robots_are_kept_apart_with_their_own_joints_gripper_and_path(robot):
    s = two_arms(robot)
    assert not s.refused, s.last_refusal
    left, right = s.robot_view("LEFT_"), s.robot_view("RIGHT_")
    np.testing.assert_allclose(left.joints, Q_LEFT)
    np.testing.assert_allclose(right.joints, Q_RIGHT)
    assert (left.status.seq, right.status.seq) == (11, 22)
    assert (left.gripper_width, right.gripper_width) == (0.01, 0.04)
    assert (left.name, right.name) == ("left", "right")
    np.testing.assert_allclose(right.executed_tcp[-1], robot.frame_pose(Q_RIGHT)[:3, 3], atol=1e-9)
    # a cell of two arms is drawn in the world; the plain robot was never heard and is not shown
    assert s.root == "world"
    assert [r.prefix for r in s.shown_robots()] == ["LEFT_", "RIGHT_"]
    assert s.joints is None and s.status is None
    # one robot's new status moves only that robot
    before = dict(left.versions)
    s.apply("RIGHT_CONTROLLER_STATUS", status(robot, Q_RIGHT + 0.1, seq=23), 0.1)
    assert left.versions == before and right.versions["robot"] > 0


def test_each_robot_is_placed_at_its_base_from_frames_identity_until_then(robot):
    s = two_arms(robot)
    np.testing.assert_array_equal(s.robot_view("LEFT_").base, np.eye(4))
    s.apply("FRAMES", two_arm_frames(), 0.5)
    assert not s.refused, s.last_refusal
    np.testing.assert_allclose(s.robot_view("LEFT_").base, LEFT_BASE, atol=1e-12)
    np.testing.assert_allclose(s.robot_view("RIGHT_").base, RIGHT_BASE, atol=1e-12)
    # a robot FRAMES does not name stays at the root, as a single arm without FRAMES does
    s.apply("ARM3_CONTROLLER_STATUS", status(robot, seq=1), 0.6)
    np.testing.assert_array_equal(s.robot_view("ARM3_").base, np.eye(4))


def test_a_wrench_and_control_points_are_each_robots_own(robot):
    s = two_arms(robot)
    s.apply("FRAMES", two_arm_frames(), 0.0)
    w = wrench_t()
    w.frame, w.force, w.torque, w.saturated = "left_ft_sensor", [0, 0, 8.0], [0, 0, 0], [False] * 6
    s.apply("LEFT_FT_WRENCH", w, 0.1)
    assert not s.refused, s.last_refusal
    assert s.robot_view("LEFT_").wrench is not None and s.robot_view("RIGHT_").wrench is None
    T = robot.frame_pose(Q_LEFT, "ft_sensor")
    np.testing.assert_allclose(s.robot_view("LEFT_").wrench.force, T[:3, :3] @ [0, 0, 8.0], atol=1e-9)
    # an obstacle in the world next to the right arm's TCP: a control point of the right arm only
    tcp_world = RIGHT_BASE @ robot.frame_pose(Q_RIGHT)
    ball = obstacles(sphere("ball", tcp_world[:3, 3] + [0.0, 0.0, 0.12], 0.03))
    s.apply("OBSTACLES", ball, 0.2)           # base_link: no frame of a two-arm cell, said so
    assert s.refused["OBSTACLES"] == 1 and "no frame 'base_link'" in s.last_refusal and s.obstacles is None
    ball.frame = "world"
    s.apply("OBSTACLES", ball, 0.3)
    assert s.refused["OBSTACLES"] == 1, s.last_refusal
    right, left = s.robot_view("RIGHT_"), s.robot_view("LEFT_")
    assert right.control_points and not left.control_points
    nearest = min(right.control_points, key=lambda p: p.distance)
    ball_in_right = np.linalg.inv(RIGHT_BASE) @ np.r_[tcp_world[:3, 3] + [0, 0, 0.12], 1.0]
    assert np.linalg.norm(nearest.obstacle_point - ball_in_right[:3]) == pytest.approx(0.03, abs=1e-6)


@pytest.mark.parametrize("channel", ["left_CONTROLLER_STATUS", "LEFT__CONTROLLER_STATUS", "_CONTROLLER_STATUS",
                                     "LEFT-CONTROLLER_STATUS", "CONTROLLER_STATUS_LEFT"])
def test_a_malformed_prefix_is_no_robot_and_is_ignored(robot, channel):
    s = CellState(robot)
    s.apply(channel, status(robot), 0.0)
    assert s.ignored[channel] == 1 and list(s.robots) == [""] and s.root == "base_link"
    assert not s.refused


def test_named_robots_are_shown_from_the_start_and_others_ignored(robot):
    s = CellState(robot, robots=["left", "right"])
    assert s.root == "world" and [r.name for r in s.shown_robots()] == ["left", "right"]
    s.apply("CONTROLLER_STATUS", status(robot), 0.0)
    s.apply("ARM3_CONTROLLER_STATUS", status(robot), 0.0)
    assert s.ignored["CONTROLLER_STATUS"] == 1 and s.ignored["ARM3_CONTROLLER_STATUS"] == 1
    assert set(s.channels) >= {"LEFT_CONTROLLER_STATUS", "RIGHT_GRIPPER_STATUS", "LEFT_FT_WRENCH"}
    assert "CONTROLLER_STATUS" not in s.channels
    with pytest.raises(ValueError, match="lower-case letters and digits"):
        CellState(robot, robots=["Left"])


def test_robots_seen_on_the_bus_are_bounded(robot):
    from workcell.view.state import MAX_ROBOTS
    s = CellState(robot)
    for i in range(MAX_ROBOTS + 3):
        s.apply(f"ARM{i}_CONTROLLER_STATUS", status(robot), 0.0)
    assert len(s.robots) == MAX_ROBOTS
    assert s.refused["ARM9_CONTROLLER_STATUS"] == 1 and "robots known already" in s.last_refusal


def test_a_single_arm_keeps_its_base_link_root_and_plain_names(robot):
    s = CellState(robot)
    s.apply("CONTROLLER_STATUS", status(robot, Q_LEFT), 0.0)
    s.apply("FRAMES", frame_list([("world", "base_link", pose((0.2, 0, 0)))], "test"), 0.0)
    assert s.root == "base_link" and list(s.robots) == [""]
    np.testing.assert_array_equal(s.robot_view("").base, np.eye(4))
    np.testing.assert_allclose(s.joints, Q_LEFT)


def plan_for(robot_name, q0, seq):
    from workcell import plan_result_t
    p = plan_result_t()
    p.request_seq, p.robot, p.message = seq, robot_name, ""
    t = p.trajectory
    t.num_joints, t.num_knots = 6, 3
    t.joint_names = [f"joint_{i + 1}" for i in range(6)]
    t.time_from_start = [0.0, 0.5, 1.0]
    t.positions = np.linspace(q0, q0 + 0.2, 3).tolist()
    t.velocities = t.accelerations = np.zeros((3, 6)).tolist()
    return p


def test_each_arms_latest_plan_is_kept_and_a_malformed_arm_name_refused(robot):
    s = two_arms(robot)
    s.apply("PLAN_RESULT", plan_for("left", Q_LEFT, 1), 0.1)
    s.apply("PLAN_RESULT", plan_for("right", Q_RIGHT, 2), 0.2)
    assert set(s.plans) == {"LEFT_", "RIGHT_"} and s.plan.robot == "RIGHT_"
    np.testing.assert_allclose(s.plans["LEFT_"].tcp[0], robot.frame_pose(Q_LEFT)[:3, 3], atol=1e-9)
    s.apply("PLAN_RESULT", plan_for("Left Arm", Q_LEFT, 3), 0.3)
    assert s.refused["PLAN_RESULT"] == 1 and "lower-case letters" in s.last_refusal
    assert s.plan.request_seq == 2


# ---- the scene -----------------------------------------------------------------------------------

viser = pytest.importorskip("viser")
pytest.importorskip("yourdfpy")


@pytest.fixture
def server():
    from workcell.view.playback import free_port
    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield srv
    srv.stop()


def test_the_scene_draws_a_robot_per_prefix_at_its_base_with_its_own_panel_block(server, robot):
    from workcell.geometry import quaternion_matrix
    from workcell.view.scene import LAYERS, SceneView
    s = two_arms(robot)
    s.apply("FRAMES", two_arm_frames(), 0.0)
    view = SceneView(server, robot)
    for label in LAYERS:
        view.set_layer(label, True)
    view.draw(s)
    for prefix, q, base in (("LEFT_", Q_LEFT, LEFT_BASE), ("RIGHT_", Q_RIGHT, RIGHT_BASE)):
        nodes = view.robot_nodes(prefix)
        np.testing.assert_allclose(view.robot_joints_shown(prefix), q)
        np.testing.assert_allclose(view.robot_base_shown(prefix), base, atol=1e-12)
        np.testing.assert_allclose(nodes.frame.position, base[:3, 3], atol=1e-6)
        np.testing.assert_allclose(quaternion_matrix(*nodes.frame.wxyz), base[:3, :3], atol=1e-6)
        assert nodes.frame.visible
        # the fingers at the TCP in the world: the base times the status's TCP
        tcp_world = base @ robot.frame_pose(q)
        np.testing.assert_allclose(nodes.fingers_frame.position, tcp_world[:3, 3], atol=1e-6)
        executed = view.handle(nodes.executed)
        assert executed is None or np.allclose(executed.points[-1, 1], tcp_world[:3, 3], atol=1e-5)
    # the plain robot of a single-arm view is not drawn in a two-arm cell
    assert not view.robot_nodes("").frame.visible
    text = view.panel_text()
    assert "**left**" in text and "**right**" in text and "cycle 11" in text and "cycle 22" in text
    assert text.index("cycle 11") < text.index("**right**") < text.index("cycle 22")
    assert "gripper 10.0 mm" in text and "gripper 40.0 mm" in text
    # a plan of the right arm, drawn at its base in the world; the panel names its arm
    s.apply("PLAN_RESULT", plan_for("right", Q_RIGHT, 7), 0.5)
    s.apply("LEFT_CONTROLLER_STATUS", status(robot, Q_LEFT, seq=12), 0.5)   # the panel follows the statuses
    view.draw(s)
    line = view.handle("/paths/plan_right")
    np.testing.assert_allclose(line.points[0, 0], (RIGHT_BASE @ robot.frame_pose(Q_RIGHT))[:3, 3], atol=1e-5)
    assert view.handle("/paths/plan") is None and "plan 7 (right): status 0" in view.panel_text()
    # a still cell sends nothing more
    draws = dict(view.draws)
    view.draw(s)
    assert dict(view.draws) == draws
    # FRAMES moving one robot redraws that robot where it now is
    moved = pose((0.1, -0.7, 0.0), rot_z(0.1))
    s.apply("FRAMES", frame_list([("world", "left_base_link", LEFT_BASE), ("world", "right_base_link", moved)],
                                 "test"), 1.0)
    view.draw(s)
    np.testing.assert_allclose(view.robot_base_shown("RIGHT_"), moved, atol=1e-12)
    np.testing.assert_allclose(view.robot_nodes("RIGHT_").fingers_frame.position,
                               (moved @ robot.frame_pose(Q_RIGHT))[:3, 3], atol=1e-6)
    # the robots hidden (what the browser tests compare against), also one that joins afterwards
    view.show_robot(False)
    s.apply("ARM3_CONTROLLER_STATUS", status(robot, seq=1), 1.1)
    view.draw(s)
    assert not any(view.robot_nodes(p).frame.visible for p in ("", "LEFT_", "RIGHT_", "ARM3_"))
    view.show_robot(True)
    assert all(view.robot_nodes(p).frame.visible for p in ("LEFT_", "RIGHT_", "ARM3_"))
    assert not view.robot_nodes("").frame.visible


def test_a_single_arm_scene_is_drawn_under_its_plain_names(server, robot):
    from workcell.view.scene import SceneView
    s = CellState(robot)
    s.apply("CONTROLLER_STATUS", status(robot, Q_LEFT, seq=5), 0.0)
    view = SceneView(server, robot)
    view.draw(s)
    assert view.robot_nodes("").frame.name == "/robot" and view.robot_nodes("LEFT_") is None
    assert view.robot_nodes("").frame.visible
    assert "**" not in view.panel_text().split("\n\n")[0] and view.panel_text().startswith("cycle 5")


# ---- live, on a memq bus -------------------------------------------------------------------------

def test_the_live_view_shows_the_robots_it_hears_on_the_bus(server, robot, tmp_path):
    from workcell.node import Node
    from workcell.view.live import LiveView
    lc = lcm.LCM("memq://")
    node = Node("view_test", lcm_instance=lc, handle_signals=False, follow_sim_clock=False)
    live = LiveView(node, server, robot, render_hz=1000.0)
    try:
        lc.publish("LEFT_CONTROLLER_STATUS", status(robot, Q_LEFT, seq=31).encode())
        lc.publish("RIGHT_CONTROLLER_STATUS", status(robot, Q_RIGHT, seq=32).encode())
        lc.publish("FRAMES", two_arm_frames().encode())
        for _ in range(5):                   # the robots' own channels are subscribed once heard
            live.spin_once(0.0)
        lc.publish("RIGHT_GRIPPER_STATUS", gripper(0.02).encode())
        lc.publish("LEFT_CONTROLLER_STATUS", status(robot, Q_LEFT + 0.05, seq=33).encode())
        for _ in range(5):
            live.spin_once(0.0)
        with live.state.lock:
            left, right = live.state.robot_view("LEFT_"), live.state.robot_view("RIGHT_")
            assert left is not None and right is not None, live.state.ignored
            assert left.status.seq == 33 and right.status.seq == 32
            assert right.gripper_width == 0.02 and left.gripper_width is None
            np.testing.assert_allclose(right.base, RIGHT_BASE, atol=1e-12)
        live.draw_now()
        np.testing.assert_allclose(live.scene.robot_joints_shown("LEFT_"), Q_LEFT + 0.05)
        np.testing.assert_allclose(live.scene.robot_base_shown("RIGHT_"), RIGHT_BASE, atol=1e-12)
        assert "**left**" in live.scene.panel_text() and "**right**" in live.scene.panel_text()
        assert set(live.controllers) >= {"LEFT_", "RIGHT_"}
        # the drive panel of a view that heard no plain robot drives the first robot heard
        from workcell.view.drive import DrivePanel
        panel = DrivePanel(live, program_dir=tmp_path)
        try:
            panel._tick()
            assert panel.prefix == "LEFT_" and panel.controller is live.controllers["LEFT_"]
            assert list(panel.robot_menu.options) == ["left", "right"] and panel.robot_menu.value == "left"
            assert panel.stream.channel == "LEFT_TELEOP_TARGET"
        finally:
            panel.close()
        # a malformed prefix on the bus is no robot
        lc.publish("left_CONTROLLER_STATUS", status(robot).encode())
        live.spin_once(0.0)
        assert set(live.state.robots) == {"", "LEFT_", "RIGHT_"}
    finally:
        live.close()
        node.shutdown()


# ---- the drive panel: one chosen robot ---------------------------------------------------------

def test_the_drive_panel_drives_the_chosen_robot_on_its_channels_at_its_base(server, robot, tmp_path):
    import types
    from test_view_drive_panel import client_event
    from workcell.frames import pose_message
    from workcell import lcmtypes
    from workcell.cell import ControllerClient
    from workcell.geometry import quaternion_matrix
    from workcell.node import Node
    from workcell.view import drive as D

    STATUS = lcmtypes.controller_status_t

    class PrefixedFake:
        """Answers its robot's commands as rt_controller does (taken, for its session) and keeps its
        targets; `status()` publishes its robot's status with the arm at `tcp`."""

        def __init__(self, lc, prefix, session):
            self.lc, self.prefix, self.session = lc, prefix, session
            self.commands, self.targets, self.taken, self.utime, self.mode = [], [], -1, 0, 0
            self.tcp = pose((0.45, 0.05, 0.5), rot_z(0.2))
            lc.subscribe(prefix + "CONTROLLER_COMMAND", self._on_command)
            lc.subscribe(prefix + "TELEOP_TARGET",
                         lambda channel, data: self.targets.append(lcmtypes.decode(data, lcmtypes.teleop_target_t)))

        def status(self):
            m = status(robot, seq=self.utime // 10_000)
            self.utime += 10_000
            m.utime, m.session, m.command_seq, m.rejected_seq, m.mode = self.utime, self.session, self.taken, -1, self.mode
            m.state, m.stream_refused = STATUS.STATE_IDLE, 0
            m.tcp_pose = pose_message(self.tcp)
            self.lc.publish(self.prefix + "CONTROLLER_STATUS", m.encode())

        def _on_command(self, channel, data):
            c = lcmtypes.decode(data, lcmtypes.controller_command_t)
            self.commands.append(c)
            self.taken, self.mode = c.seq, c.mode
            self.status()

    lc = lcm.LCM("memq://")
    node = Node("drive_two_arms", lcm_instance=lc, handle_signals=False, follow_sim_clock=False)
    left, right = PrefixedFake(lc, "LEFT_", 0x1E), PrefixedFake(lc, "RIGHT_", 0x21)
    plain = []
    lc.subscribe("TELEOP_TARGET", lambda channel, data: plain.append(data))
    state = CellState(robot, robots=["left", "right"])
    state.apply("FRAMES", two_arm_frames(), 0.0)
    controllers = {"LEFT_": ControllerClient(node, prefix="LEFT_"), "RIGHT_": ControllerClient(node, prefix="RIGHT_")}
    posted = []
    live = types.SimpleNamespace(node=node, server=server, robot=robot, state=state, controller=controllers["LEFT_"],
                                 controller_for=controllers.__getitem__, post=posted.append)
    panel = D.DrivePanel(live, program_dir=tmp_path)

    def spin():
        for _ in range(3):
            node.spin_once(0.0)
        while posted:
            posted.pop(0)()

    try:
        left.status()
        right.status()
        spin()
        panel._tick()
        assert panel.robot_menu is not None and list(panel.robot_menu.options) == ["left", "right"]
        assert panel.robot_menu.value == "left" and panel.prefix == "LEFT_"
        # the operator picks the right arm: its controller, its stream, the gizmo at its TCP in the world
        panel.robot_menu.value = "right"
        panel._on_robot_menu(client_event(panel.robot_menu))
        panel._tick()
        assert panel.prefix == "RIGHT_" and panel.stream.channel == "RIGHT_TELEOP_TARGET"
        T = (RIGHT_BASE @ right.tcp)
        np.testing.assert_allclose(panel.gizmo.position, T[:3, 3], atol=1e-6)
        np.testing.assert_allclose(quaternion_matrix(*panel.gizmo.wxyz), T[:3, :3], atol=1e-6)
        # the deadman: MODE_STREAM on the right arm's controller, targets in its own base frame
        panel.deadman.value = True
        panel._on_deadman(client_event(panel.deadman))
        spin()
        assert panel.engaged, panel.message
        assert [c.mode for c in right.commands] == [lcmtypes.controller_command_t.MODE_STREAM] and not left.commands
        right.status()
        spin()
        panel._tick()
        spin()
        assert right.targets and not left.targets and not plain
        np.testing.assert_allclose(right.targets[-1].pose.position, right.tcp[:3, 3], atol=1e-6)
        # engaged, another robot is not taken
        panel.robot_menu.value = "left"
        panel._on_robot_menu(client_event(panel.robot_menu))
        panel._tick()
        assert panel.prefix == "RIGHT_" and panel.robot_menu.value == "right"
        assert "release the deadman" in panel.message
    finally:
        panel.close()
        node.shutdown()


# ---- playback of a two-arm log -------------------------------------------------------------------

def write_two_arm_log(path, robot):
    """1 s of two arms: FRAMES once, each robot's status at 100 Hz (the right arm turning its first
    joint), the left arm going to MODE_STREAM at 0.5 s and a waypoint on RIGHT_TELEOP_TARGET."""
    from workcell import lcmtypes
    log = lcm.EventLog(str(path), "w", overwrite=True)
    t0 = 1_700_000_000_000_000
    log.write_event(t0, "FRAMES", two_arm_frames().encode())
    for k in range(100):
        t = t0 + 10_000 * (k + 1)
        left = status(robot, Q_LEFT, seq=k)
        left.mode = lcmtypes.controller_command_t.MODE_STREAM if k >= 50 else 0
        log.write_event(t, "LEFT_CONTROLLER_STATUS", left.encode())
        log.write_event(t + 1, "RIGHT_CONTROLLER_STATUS", status(robot, Q_RIGHT + [0.005 * k, 0, 0, 0, 0, 0], seq=k).encode())
    target = lcmtypes.teleop_target_t()
    target.waypoint, target.mac = True, b""
    target.pose = lcmtypes.pose_t()
    target.pose.orientation = [1.0, 0.0, 0.0, 0.0]
    log.write_event(t0 + 700_000, "RIGHT_TELEOP_TARGET", target.encode())
    log.write_event(t0 + 800_000, "PLAN_RESULT", plan_for("left", Q_LEFT, 4).encode())
    log.close()


@pytest.mark.filterwarnings("ignore:.*the log carries no types")
def test_a_two_arm_log_plays_both_robots_at_their_bases_with_events_naming_them(tmp_path, robot):
    from workcell.view.playback import Playback

    class Drawn:
        def draw(self, state):
            self.state = state

    path = tmp_path / "two_arms.lcmlog"
    write_two_arm_log(path, robot)
    with Playback(None, Drawn(), path, robot, gui=False) as playback:
        state = playback.seek(0.6)
        assert not state.refused, state.last_refusal
        left, right = state.robot_view("LEFT_"), state.robot_view("RIGHT_")
        np.testing.assert_allclose(left.joints, Q_LEFT)
        # the statuses at or before 0.6 s after the log's start: the left one of k = 59 at 0.6 s,
        # the right one 1 µs after each left one, so k = 58
        assert (left.status.seq, right.status.seq) == (59, 58)
        np.testing.assert_allclose(right.joints[0], Q_RIGHT[0] + 0.005 * 58)
        np.testing.assert_allclose(right.base, RIGHT_BASE, atol=1e-12)
        assert len(right.executed_tcp) > 1                 # its own path over the window
        labels = [m.text for m in playback.events]
        assert "left: controller STREAM, IDLE" in labels and "right: waypoint 1 recorded" in labels
        assert "left: plan SUCCESS (request 4)" in labels
        assert any(m.channel == "LEFT_CONTROLLER_STATUS" for m in playback.events)
