"""workcell.view.drive without processes or a browser: the gizmo's pose as the browser reports it,
the panel's texts, the program file names, and the panel's answers to a controller that refuses —
a deadman with no controller, a stopped controller, the stream mode refused, a target refused, a
bad gizmo pose — each said in words, the deadman back off, nothing sent that the controller would
have to refuse. A fake controller on a memq:// bus answers commands as rt_controller does; the
viser callbacks are called as viser would, with an event from a client."""
import datetime
import math
import socket
import types

import lcm
import numpy as np
import pytest

from workcell import lcmtypes
from workcell.cell import ControllerClient
from workcell.geometry import matrix_quaternion
from workcell.node import Node
from workcell.view import drive as D

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t
TARGET = lcmtypes.teleop_target_t

_core = pytest.importorskip("workcell._core")


class FakeController:
    """Answers each command of its session (the stream mode refused with `refuse_stream`), keeps
    commands and targets; `status()` publishes a status with the arm at `q`/`tcp`."""

    def __init__(self, lc, session=0x5E55):
        self.lc, self.session = lc, session
        self.commands, self.targets = [], []
        self.utime, self.state, self.text, self.mode = 0, STATUS.STATE_IDLE, "", CMD.MODE_HOLD
        self.refuse_stream = ""
        self.taken = -1
        self.stream_refused, self.stream_rejection = 0, ""
        self.tcp = np.eye(4)
        self.tcp[:3, 3] = [0.47, 0.0, 0.56]
        lc.subscribe("CONTROLLER_COMMAND", self._on_command)
        lc.subscribe("TELEOP_TARGET", lambda ch, data: self.targets.append(lcmtypes.decode(data, TARGET)))

    def status(self, command_seq=None, rejected_seq=-1, rejection=""):
        """`command_seq`: default the latest command taken (as rt_controller reports it)."""
        s = STATUS()
        command_seq = self.taken if command_seq is None else command_seq
        self.utime += 10_000
        s.utime, s.session, s.state, s.mode, s.safety_text = self.utime, self.session, self.state, self.mode, self.text
        s.command_seq, s.rejected_seq, s.rejection = command_seq, rejected_seq, rejection
        s.stream_refused, s.stream_rejection = self.stream_refused, self.stream_rejection
        s.num_joints = 6
        s.joint_position, s.joint_velocity, s.joint_reference, s.joint_torque = ([0.0] * 6 for _ in range(4))
        s.tcp_pose = lcmtypes.pose_t()
        s.tcp_pose.position = [float(x) for x in self.tcp[:3, 3]]
        s.tcp_pose.orientation = [float(x) for x in matrix_quaternion(self.tcp[:3, :3])]
        self.lc.publish("CONTROLLER_STATUS", s.encode())

    def _on_command(self, channel, data):
        c = lcmtypes.decode(data, CMD)
        self.commands.append(c)
        if self.state == STATUS.STATE_STOPPED and not c.alarm_reset:
            self.status(rejected_seq=c.seq, rejection="the controller is stopped: only a command with alarm_reset is taken")
        elif c.mode == CMD.MODE_STREAM and self.refuse_stream:
            self.status(rejected_seq=c.seq, rejection=self.refuse_stream)
        else:
            if c.alarm_reset:
                self.state, self.text = STATUS.STATE_IDLE, ""
            self.mode, self.taken = c.mode, c.seq
            self.status()


class FakeLive:
    """What DrivePanel takes of a LiveView: node, controller, server, robot, post (kept, run by
    run_posted as the bus thread would)."""

    def __init__(self, node, server):
        self.node, self.server = node, server
        self.controller = ControllerClient(node)
        self.robot = _core.Robot()
        self.posted = []

    def post(self, fn):
        self.posted.append(fn)

    def run_posted(self):
        while self.posted:
            self.posted.pop(0)()


def client_event(target, **fields):
    return types.SimpleNamespace(client=object(), client_id=1, target=target, **fields)


@pytest.fixture
def cell(tmp_path):
    import viser
    lc = lcm.LCM("memq://")
    node = Node("drive_panel_test", lcm_instance=lc, handle_signals=False, follow_sim_clock=False)
    fake = FakeController(lc)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    live = FakeLive(node, server)
    panel = D.DrivePanel(live, program_dir=tmp_path / "programs")
    yield types.SimpleNamespace(node=node, fake=fake, live=live, panel=panel)
    panel.close()
    server.stop()
    node.shutdown()


def heard(cell):
    """The fake's status handled, and whatever the fake answered."""
    for _ in range(3):
        cell.node.spin_once(0.0)


def press_deadman(cell, on=True):
    cell.panel.deadman.value = on           # what the browser's click sets ...
    cell.panel._on_deadman(client_event(cell.panel.deadman))   # ... and the callback viser calls
    cell.live.run_posted()


# ---- the pure parts ------------------------------------------------------------------------------

def test_the_gizmo_pose_is_normalised_and_a_bad_one_refused():
    q = np.array([0.5, 0.5, 0.5, 0.5], dtype=np.float32) * np.float32(1.0001)   # a browser's float32
    T = D.gizmo_pose(q, [0.1, 0.2, 0.3])
    R = T[:3, :3]
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12 and np.linalg.det(R) > 0
    assert np.allclose(T[:3, 3], [0.1, 0.2, 0.3])
    for wxyz, p, what in (([1, 0, 0, math.nan], [0, 0, 0], "non-finite"), ([1, 0, 0, 0], [0, math.inf, 0], "non-finite"),
                          ([0, 0, 0, 0], [0, 0, 0], "norm"), ([1, 0, 0], [0, 0, 0], "3 quaternion")):
        with pytest.raises(ValueError, match=what):
            D.gizmo_pose(wxyz, p)


def test_moved_sees_a_shift_or_a_turn_beyond_the_thresholds():
    A = np.eye(4)
    B = A.copy()
    B[0, 3] = D.FOLLOW_POSITION * 0.5
    assert not D.moved(A, B)
    B[0, 3] = D.FOLLOW_POSITION * 2
    assert D.moved(A, B)
    C = np.eye(4)
    a = D.FOLLOW_ANGLE * 2
    C[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    assert D.moved(A, C)


def test_program_paths_are_fresh_within_one_second(tmp_path):
    now = datetime.datetime(2026, 12, 24, 8, 0, 5, tzinfo=datetime.timezone.utc)
    first = D.program_path(tmp_path, now)
    assert first.name == "teleop-20261224-080005.yaml"
    first.write_text("x")
    second = D.program_path(tmp_path, now)
    assert second.name == "teleop-20261224-080005-2.yaml"


def test_the_texts_say_mode_state_deadman_and_a_stop():
    s = STATUS()
    s.mode, s.state, s.safety_text = CMD.MODE_STREAM, STATUS.STATE_MOVING, "target out of reach by 12 mm"
    text = D.status_text(s, engaged=True)
    assert "STREAM" in text and "moving" in text and "deadman ON" in text and "out of reach" in text
    s.state = STATUS.STATE_STOPPED
    assert "Servo reset" in D.status_text(s, engaged=False)
    assert "no CONTROLLER_STATUS" in D.status_text(None, engaged=False)
    assert D.waypoint_text([]) == "no waypoints recorded"


# ---- the panel against a controller that refuses ----------------------------------------------------

def test_the_deadman_without_a_controller_is_refused_in_words(cell):
    press_deadman(cell)
    assert "deadman refused" in cell.panel.message and "no CONTROLLER_STATUS" in cell.panel.message
    assert cell.panel.deadman.value is False and not cell.panel.engaged
    assert cell.fake.commands == [] and cell.fake.targets == []


def test_a_stopped_controller_refuses_the_deadman_and_stop_and_takes_the_servo_reset(cell):
    cell.fake.state, cell.fake.text = STATUS.STATE_STOPPED, "DSA alarm: watchdog"
    cell.fake.status()
    heard(cell)
    press_deadman(cell)
    assert "deadman refused" in cell.panel.message and "DSA alarm: watchdog" in cell.panel.message
    assert "alarm_reset" in cell.panel.message and cell.panel.deadman.value is False
    assert cell.fake.commands == []                       # nothing a stopped controller must refuse
    cell.panel._on_stop_click(client_event(cell.panel.stop_button))
    cell.panel._tick()
    assert "Servo reset" in cell.panel.message and cell.fake.commands == []
    cell.panel.reset_button.value = True                  # a click: the button's callback posts the reset
    cell.live.run_posted()
    assert [(c.mode, c.alarm_reset) for c in cell.fake.commands] == [(CMD.MODE_HOLD, True)]
    assert "servo reset" in cell.panel.message and "took" in cell.panel.message


def test_a_refused_stream_mode_is_said_and_the_deadman_goes_off(cell):
    cell.fake.refuse_stream = "another session armed the amplifier"
    cell.fake.status()
    heard(cell)
    press_deadman(cell)
    assert "deadman refused" in cell.panel.message and "another session armed" in cell.panel.message
    assert cell.panel.deadman.value is False and not cell.panel.engaged
    cell.panel._tick()
    assert not any(t.deadman for t in cell.fake.targets[1:])   # only the first (at the TCP) went out


def test_engaged_the_tick_streams_the_gizmo_says_refusals_and_the_release_holds(cell):
    fake, panel = cell.fake, cell.panel
    fake.status()
    heard(cell)
    press_deadman(cell)
    assert panel.engaged and fake.commands[-1].mode == CMD.MODE_STREAM
    assert np.allclose(fake.targets[0].pose.position, fake.tcp[:3, 3])     # the first target: the arm
    # A drag: the tick streams the gizmo's pose with the deadman held.
    goal = fake.tcp.copy()
    goal[1, 3] += 0.05
    gizmo = types.SimpleNamespace(wxyz=matrix_quaternion(goal[:3, :3]), position=goal[:3, 3])
    panel._on_gizmo(client_event(gizmo, phase="update"))
    panel._tick()
    heard(cell)
    last = fake.targets[-1]
    assert last.deadman and np.allclose(last.pose.position, goal[:3, 3])
    # A pose the browser should never send is not streamed; the last good target goes on.
    panel._on_gizmo(client_event(types.SimpleNamespace(wxyz=[1, 0, 0, 0], position=[math.nan, 0, 0]), phase="update"))
    panel._tick()
    heard(cell)
    assert "gizmo ignored" in panel.message and np.allclose(fake.targets[-1].pose.position, goal[:3, 3])
    # The controller refuses a target: said with its reason.
    fake.stream_refused, fake.stream_rejection = 1, "teleop target seq 9: its TCP (1.2, 0, 0.3) m outside keep-in box"
    fake.status()
    heard(cell)
    panel._tick()
    assert "refused a target" in panel.message and "keep-in box" in panel.message
    # The deadman released: deadman-false targets, then MODE_HOLD.
    heard(cell)
    n = len(fake.targets)
    press_deadman(cell, on=False)
    for _ in range(int(D.RELEASE_SECONDS * D.STREAM_HZ) + 1):
        panel._tick()
    heard(cell)
    released = fake.targets[n:]
    assert released and not any(t.deadman for t in released)
    cell.live.run_posted()
    assert fake.commands[-1].mode == CMD.MODE_HOLD and not panel.engaged
    assert "deadman released" in panel.message or "hold" in panel.message


def test_the_browser_holding_the_deadman_leaving_releases_it(cell):
    cell.fake.status()
    heard(cell)
    press_deadman(cell)
    assert cell.panel.engaged
    cell.panel._on_disconnect(types.SimpleNamespace(client_id=2))     # another browser: nothing
    cell.panel._tick()
    assert cell.panel.engaged
    cell.panel._on_disconnect(types.SimpleNamespace(client_id=1))     # the one that pressed it
    cell.panel._tick()
    heard(cell)
    assert not cell.panel.engaged and cell.panel.deadman.value is False
    assert "disconnected" in cell.panel.message and not cell.fake.targets[-1].deadman


def test_the_controller_leaving_the_stream_mode_or_stopping_releases_the_deadman(cell):
    fake, panel = cell.fake, cell.panel
    fake.status()
    heard(cell)
    press_deadman(cell)
    seq = fake.commands[-1].seq
    fake.status()
    heard(cell)
    panel._tick()
    assert panel.engaged                                  # still under its own stream command
    fake.mode = CMD.MODE_JOINT_TARGET
    fake.taken = seq + 40                                  # another client's command
    fake.status()
    heard(cell)
    panel._tick()
    assert not panel.engaged and "left the stream mode" in panel.message and "JOINT_TARGET" in panel.message
    for _ in range(int(D.RELEASE_SECONDS * D.STREAM_HZ) + 1):
        panel._tick()
    heard(cell)
    cell.live.run_posted()
    assert fake.commands[-1].seq == seq                   # no hold sent over the other client's motion
    fake.mode = CMD.MODE_HOLD
    fake.status()
    heard(cell)
    press_deadman(cell)
    assert panel.engaged
    fake.state, fake.text = STATUS.STATE_STOPPED, "DSA alarm: following error"
    fake.status()
    heard(cell)
    panel._tick()
    assert not panel.engaged and "following error" in panel.message and "Servo reset" in panel.message


def test_replay_without_waypoints_is_refused_in_words(cell):
    cell.fake.status()
    heard(cell)
    cell.live.post(cell.panel._replay)
    cell.live.run_posted()
    assert "no waypoints recorded" in cell.panel.message and cell.fake.commands == []
    assert not (cell.panel.program_dir.exists() and any(cell.panel.program_dir.iterdir()))
