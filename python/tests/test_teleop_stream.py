"""workcell.cell.stream.TargetStream without processes: what goes on TELEOP_TARGET (session learnt
from CONTROLLER_STATUS and followed across a restart, seq +1 per target, the device's time, the
HMAC by command_key's rule), the stream mode entered through CONTROLLER_COMMAND, and the local
checks of send_pose/send_joints against the raw send() a refusal test uses.

A fake controller on a memq:// bus answers commands as rt_controller does and keeps every target."""
import hashlib
import hmac
import os

import lcm
import numpy as np
import pytest

from workcell import lcmtypes
from workcell.cell import CellError, ControllerClient
from workcell.cell.stream import TARGET, TargetStream, joint_target, pose_target
from workcell.geometry import quaternion_matrix
from workcell.node import Node

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t


class FakeController:
    """Takes commands of its session (refuses the stream mode when `refuse_stream`), keeps targets."""

    def __init__(self, lc, session):
        self.lc, self.session = lc, session
        self.commands, self.targets = [], []
        self.utime = 0
        self.refuse_stream = ""
        lc.subscribe("CONTROLLER_COMMAND", self._on_command)
        lc.subscribe("TELEOP_TARGET", lambda ch, data: self.targets.append((lcmtypes.decode(data, TARGET), data)))

    def status(self, command_seq=-1, rejected_seq=-1, rejection="", state=STATUS.STATE_IDLE, text=""):
        s = STATUS()
        s.state, s.safety_text = state, text
        self.utime += 1000
        s.utime, s.session, s.command_seq = self.utime, self.session, command_seq
        s.rejected_seq, s.rejection = rejected_seq, rejection
        s.tcp_pose = lcmtypes.pose_t()
        s.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
        self.lc.publish("CONTROLLER_STATUS", s.encode())

    def _on_command(self, channel, data):
        c = lcmtypes.decode(data, CMD)
        self.commands.append(c)
        if c.mode == CMD.MODE_STREAM and self.refuse_stream:
            self.status(rejected_seq=c.seq, rejection=self.refuse_stream)
        else:
            self.status(command_seq=c.seq)


@pytest.fixture
def bus():
    lc = lcm.LCM("memq://")
    node = Node("stream_test", lcm_instance=lc, handle_signals=False, follow_sim_clock=False)
    controller = FakeController(lc, session=0x7E1E_0001)
    client = ControllerClient(node)
    yield node, controller, client
    node.shutdown()


def received(node, controller, n):
    node.spin(until=lambda: len(controller.targets) >= n, timeout=1.0)
    return [m for m, _ in controller.targets]


def pose(position, angle_z=0.0):
    T = np.eye(4)
    c, s = np.cos(angle_z), np.sin(angle_z)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = position
    return T


def test_targets_carry_the_controllers_session_seq_one_up_and_the_pose(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    controller.status()
    node.spin_once(0.0)
    T = pose([0.4, 0.1, 0.3], 0.5)
    stream.send_pose(T)
    stream.send_pose(T, deadman=False)
    stream.send_pose(T, waypoint=True)
    got = received(node, controller, 3)
    assert [m.seq for m in got] == [1, 2, 3]
    assert {m.session for m in got} == {controller.session}
    assert [m.deadman for m in got] == [True, False, True] and [m.waypoint for m in got] == [False, False, True]
    m = got[0]
    assert m.kind == TARGET.TARGET_POSE and m.num_joints == 0 and m.mac_length == 0
    assert np.allclose(m.pose.position, [0.4, 0.1, 0.3])
    assert np.allclose(quaternion_matrix(*m.pose.orientation), T[:3, :3])
    assert all(m.utime > 0 for m in got) and got[0].utime <= got[2].utime   # the node's clock


def test_a_restarted_controller_gets_targets_of_its_new_session(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    controller.status()
    node.spin_once(0.0)
    stream.send_joints([0.1] * 6)
    controller.session += 1
    controller.status()
    node.spin_once(0.0)
    stream.send_joints([0.2] * 6, qd=[0.5] * 6)
    got = received(node, controller, 2)
    assert [m.session for m in got] == [controller.session - 1, controller.session]
    assert got[1].kind == TARGET.TARGET_JOINTS and got[1].num_joints == 6
    assert got[1].joints == pytest.approx([0.2] * 6) and got[1].joint_velocities == pytest.approx([0.5] * 6)
    assert got[0].joint_velocities == pytest.approx([0.0] * 6)


def test_no_target_before_the_controller_has_spoken(bus, monkeypatch):
    node, controller, client = bus
    monkeypatch.setattr(client, "wait", lambda done, what, timeout=30.0: client.waiting.wait(done, what, 0.05))
    stream = TargetStream(node, client)
    with pytest.raises(CellError, match="learn the controller's session"):
        stream.send_pose(pose([0.4, 0, 0.3]))
    assert controller.targets == []


def test_entering_the_stream_mode_is_a_controller_command_and_a_refusal_says_why(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    controller.status()
    ack = stream.enter()
    assert ack.taken and controller.commands[-1].mode == CMD.MODE_STREAM
    assert controller.commands[-1].session == controller.session
    controller.refuse_stream = "mode 7 is not built into this controller"
    with pytest.raises(CellError, match="refused the stream mode 7: mode 7 is not built"):
        stream.enter()
    assert stream.enter(CMD.MODE_LQ_TRACKING).taken
    # Stopped by the amplifier, the controller would neither take nor refuse it: said at once.
    controller.status(state=STATUS.STATE_STOPPED, text="DSA alarm: watchdog")
    node.spin_once(0.0)
    sent = len(controller.commands)
    with pytest.raises(CellError, match=r"stopped \(DSA alarm: watchdog\).*alarm_reset"):
        stream.enter()
    assert len(controller.commands) == sent


def key_file(tmp_path, data):
    path = tmp_path / "cell.key"
    path.write_bytes(data)
    path.chmod(0o600)
    return path


def test_with_the_cells_key_each_target_carries_hmac_sha256_of_itself_with_an_empty_mac(bus, tmp_path):
    node, controller, _ = bus
    key = os.urandom(32)
    client = ControllerClient(node, key_file=key_file(tmp_path, key))
    controller.status()
    node.spin_once(0.0)
    stream = TargetStream(node, client)          # the controller client's key by default
    stream.send_pose(pose([0.3, 0.0, 0.5]))
    received(node, controller, 1)
    m, data = controller.targets[0]
    assert m.mac_length == 32
    unsigned = lcmtypes.decode(data, TARGET)
    unsigned.mac_length, unsigned.mac = 0, b""
    assert m.mac == hmac.new(key, unsigned.encode(), hashlib.sha256).digest()
    # An explicit key file wins over the client's; sign=False sends the MAC as given (unsigned).
    other = os.urandom(32)
    (tmp_path / "k2").mkdir()
    TargetStream(node, client, key_file=key_file(tmp_path / "k2", other)).send_pose(pose([0.3, 0, 0.5]))
    stream.send(pose_target(pose([0.3, 0, 0.5])), sign=False)
    got = received(node, controller, 3)
    unsigned = lcmtypes.decode(controller.targets[1][1], TARGET)
    unsigned.mac_length, unsigned.mac = 0, b""
    assert got[1].mac == hmac.new(other, unsigned.encode(), hashlib.sha256).digest()
    assert got[2].mac_length == 0
    with pytest.raises(CellError, match="fewer than 32"):
        TargetStream(node, client, key_file=key_file(tmp_path, b"short"))


def test_a_stale_or_foreign_target_on_purpose_does_not_use_up_the_streams_seq(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    controller.status()
    node.spin_once(0.0)
    stream.send_pose(pose([0.4, 0, 0.3]))
    stream.send(pose_target(pose([0.4, 0, 0.3])), seq=1)            # a replay: stale
    stream.send(pose_target(pose([0.4, 0, 0.3])), session=12345)    # another session's
    stream.send_pose(pose([0.4, 0, 0.3]))
    got = received(node, controller, 4)
    assert [(m.seq, m.session == controller.session) for m in got] == [(1, True), (1, True), (2, False), (3, True)]


@pytest.mark.parametrize("build, args, reason", [
    (pose_target, (np.eye(3),), "4x4 pose"),
    (pose_target, (np.full((4, 4), np.nan),), "non-finite"),
    (pose_target, (np.diag([2.0, 1, 1, 1]),), "not orthonormal"),
    (pose_target, (np.diag([-1.0, 1, 1, 1]),), "reflection"),
    (joint_target, ([0.0] * 5,), "6 joints"),
    (joint_target, ([0.0] * 6, [0.0] * 7), "not 6 and 7"),
    (joint_target, ([0.0] * 5 + [np.inf],), "non-finite"),
])
def test_send_pose_and_send_joints_refuse_what_is_no_target_before_sending(bus, build, args, reason):
    node, controller, client = bus
    controller.status()
    stream = TargetStream(node, client)
    with pytest.raises(ValueError, match=reason):
        build(*args)
    with pytest.raises(ValueError, match=reason):
        (stream.send_pose if build is pose_target else stream.send_joints)(*args)
    assert stream.seq == 0 and stream.sent == 0


def test_a_target_that_does_not_encode_is_a_cell_error_and_uses_no_seq(bus):
    node, controller, client = bus
    controller.status()
    stream = TargetStream(node, client)
    bad = joint_target([0.0] * 6)
    bad.joints = ["not a number"] * 6
    with pytest.raises(CellError, match="teleop target 1 cannot be sent"):
        stream.send(bad)
    stream.send_joints([0.0] * 6)
    assert [m.seq for m in received(node, controller, 1)] == [1]
    # A raw message that encodes goes out as built: the wrong size is the controller's to refuse.
    raw = joint_target([0.0] * 6)
    raw.num_joints, raw.joints, raw.joint_velocities = 5, [0.0] * 5, [0.0] * 5
    stream.send(raw)
    assert received(node, controller, 2)[1].num_joints == 5
