"""workcell.cell.clients.ControllerClient's side of command authority, without processes: the
session every command carries (learnt from CONTROLLER_STATUS, followed across a restart), the
optional HMAC (command_key: the byte rule and the key file's checks) and the refusal at the sender
of a command larger than the bus carries.

A fake controller on a memq:// bus answers each command the way rt_controller does (command_seq,
or rejected_seq with a reason for a wrong session), so what is asserted is what went on the bus.
"""
import hashlib
import hmac
import logging
import os

import lcm
import pytest

from workcell import bus as bus_module, lcmtypes
from workcell.cell import CellError, ControllerClient, controller_command
from workcell.cell import command_key
from workcell.node import Node

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t
URL = "udpm://239.255.76.67:7667?ttl=0"


class FakeController:
    """Answers CONTROLLER_COMMAND on a memq bus: takes a command of its session, refuses others."""

    def __init__(self, lc, session, prefix=""):
        self.lc, self.session, self.prefix = lc, session, prefix
        self.commands = []
        self.utime = 0
        lc.subscribe(prefix + "CONTROLLER_COMMAND", self._on_command)

    def status(self, command_seq=-1, rejected_seq=-1, rejection=""):
        s = STATUS()
        self.utime += 1000
        s.utime, s.session, s.command_seq = self.utime, self.session, command_seq
        s.rejected_seq, s.rejection = rejected_seq, rejection
        s.tcp_pose = lcmtypes.pose_t()
        s.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
        self.lc.publish(self.prefix + "CONTROLLER_STATUS", s.encode())

    def _on_command(self, channel, data):
        c = lcmtypes.decode(data, CMD)
        self.commands.append((c, data))
        if c.session == self.session:
            self.status(command_seq=c.seq)
        else:
            self.status(rejected_seq=c.seq, rejection=f"command for controller session {c.session}; this "
                                                      f"controller is session {self.session} (restarted?)")


@pytest.fixture
def cell():
    lc = lcm.LCM("memq://")
    node = Node("client_test", lcm_instance=lc, handle_signals=False, follow_sim_clock=False)
    yield node, FakeController(lc, session=0x5EED_0001)
    node.shutdown()


def test_commands_carry_the_session_of_the_controller_once_it_has_spoken(cell, monkeypatch):
    node, controller = cell
    client = ControllerClient(node)
    monkeypatch.setattr(client, "wait", lambda done, what, timeout=30.0: client.waiting.wait(done, what, 0.05))
    with pytest.raises(CellError, match="to learn the controller's session"):
        client.command(CMD.MODE_HOLD)            # no status yet: it waits, it does not send session 0
    assert controller.commands == []
    controller.status()
    ack = client.command(CMD.MODE_HOLD)
    assert ack.taken and client.session == controller.session
    assert [c.session for c, _ in controller.commands] == [controller.session]


def test_a_restarted_controller_gets_only_commands_issued_after_its_first_status(cell, caplog):
    node, controller = cell
    client = ControllerClient(node)
    controller.status()
    assert client.command(CMD.MODE_HOLD).taken
    old = controller.session
    controller.session = 0x5EED_0002          # a new run of rt_controller
    controller.status()
    with caplog.at_level(logging.WARNING, logger="workcell.cell"):
        node.spin_once(0.0)
    assert f"session changed from {old} to {controller.session}" in caplog.text
    new = controller.session
    with caplog.at_level(logging.WARNING, logger="workcell.cell"):
        for session in (old, new) * 5:     # two controllers on one bus: said once per session
            controller.session = session
            controller.status()
        node.spin_once(0.0)
    assert caplog.text.count("session changed") == 1
    assert client.command(CMD.MODE_HOLD).taken
    assert [c.session for c, _ in controller.commands] == [old, controller.session]
    # A test of the refusal names the session itself; the controller's reason comes back.
    ack = client.send(controller_command(CMD.MODE_HOLD), session=old)
    assert not ack.taken and f"session {old}" in ack.rejection


class RestartingController(FakeController):
    """Restarts (a new session) on a command instead of answering it."""

    def _on_command(self, channel, data):
        self.commands.append((lcmtypes.decode(data, CMD), data))
        self.session += 1
        self.status()


def test_a_restart_between_sending_and_the_answer_is_an_error_not_a_timeout():
    lc = lcm.LCM("memq://")
    node = Node("client_test", lcm_instance=lc, handle_signals=False, follow_sim_clock=False)
    controller = RestartingController(lc, session=11)
    client = ControllerClient(node)
    controller.status()
    with pytest.raises(CellError, match="restarted \\(session 11 -> 12\\) before answering"):
        client.command(CMD.MODE_HOLD)


def test_a_command_that_does_not_encode_is_a_cell_error_and_uses_no_seq(cell, tmp_path):
    node, controller = cell
    client = ControllerClient(node, key_file=key_file(tmp_path))
    controller.status()
    bad = controller_command(CMD.MODE_JOINT_TARGET, joint_target=["not a number"] * 6)
    with pytest.raises(CellError, match="controller command 1 cannot be encoded"):
        client.send(bad)
    assert client.command(CMD.MODE_HOLD).taken and controller.commands[0][0].seq == 1


def key_file(tmp_path, data=None, mode=0o600):
    path = tmp_path / "cell.key"
    path.write_bytes(os.urandom(32) if data is None else data)
    path.chmod(mode)
    return path


def test_signed_commands_carry_hmac_sha256_of_the_packet_with_an_empty_mac(cell, tmp_path):
    node, controller = cell
    path = key_file(tmp_path, data=b"k" * 31 + b"\n")   # the file's bytes, newline and all
    client = ControllerClient(node, key_file=path)
    controller.status()
    assert client.command(CMD.MODE_JOINT_TARGET, joint_target=[0.1] * 6).taken
    sent, data = controller.commands[-1]
    assert sent.mac_length == 32 and len(sent.mac) == 32
    # The byte rule, restated independently of command_key: the packet as sent, re-encoded with
    # mac_length 0 and mac empty, under the key file's exact bytes.
    unsigned = lcmtypes.decode(data, CMD)
    unsigned.mac_length, unsigned.mac = 0, b""
    assert sent.mac == hmac.new(b"k" * 31 + b"\n", unsigned.encode(), hashlib.sha256).digest()
    # mac_length and mac are the packet's last fields, so the signed bytes are the packet without
    # its last 36 bytes and with a zero mac_length: a verifier need not re-encode.
    assert unsigned.encode() == data[:-36] + b"\x00\x00\x00\x00"
    assert command_key.verify(sent, path.read_bytes())
    sent.joint_target = (0.2,) + tuple(sent.joint_target[1:])   # any change breaks it
    assert not command_key.verify(sent, path.read_bytes())
    unsigned_client = ControllerClient(node)
    controller.status()
    assert unsigned_client.command(CMD.MODE_HOLD).taken
    assert controller.commands[-1][0].mac_length == 0


@pytest.mark.parametrize("data, mode, reason", [
    (b"x" * 31, 0o600, "31 bytes, fewer than 32"),
    (b"", 0o400, "0 bytes"),
    (b"x" * 32, 0o640, "mode 0640: group or others"),
    (b"x" * 32, 0o604, "mode 0604"),
    (b"x" * 5000, 0o600, "not a key"),
])
def test_a_key_file_is_refused_unless_private_and_long_enough(tmp_path, data, mode, reason):
    path = key_file(tmp_path, data, mode)
    with pytest.raises(command_key.KeyFileError, match=reason) as error:
        command_key.read_key_file(path)
    assert str(path) in str(error.value)
    assert command_key.read_key_file(key_file(tmp_path, b"y" * 32, 0o400)) == b"y" * 32


def test_a_key_file_that_is_missing_a_folder_or_a_link_is_refused(tmp_path):
    with pytest.raises(command_key.KeyFileError, match="No such file"):
        command_key.read_key_file(tmp_path / "absent.key")
    with pytest.raises(command_key.KeyFileError, match="not a regular file"):
        command_key.read_key_file(tmp_path)
    target = key_file(tmp_path)
    link = tmp_path / "link.key"
    link.symlink_to(target)
    with pytest.raises(command_key.KeyFileError, match=str(link)):
        command_key.read_key_file(link)
    with pytest.raises(CellError, match="fewer than 32"):
        ControllerClient(Node("k", lcm_instance=lcm.LCM("memq://"), handle_signals=False),
                         key_file=key_file(tmp_path, b"z"))


def trajectory_command(knots):
    c = controller_command(CMD.MODE_JOINT_TRAJECTORY)
    t = c.trajectory
    t.num_joints, t.num_knots = 6, knots
    t.joint_names = [f"joint_{i + 1}" for i in range(6)]
    t.time_from_start = [0.001 * k for k in range(knots)]
    t.positions = t.velocities = t.accelerations = [[0.0] * 6 for _ in range(knots)]
    return c


def sysctl(values):
    return lambda name: values[name]


def test_a_5000_knot_trajectory_is_refused_at_the_sender_naming_size_limit_and_fix(monkeypatch):
    monkeypatch.setattr(bus_module, "read_sysctl", sysctl({"net.core.rmem_default": 212992,
                                                           "net.core.rmem_max": 4194304}))
    lc = lcm.LCM("memq://")
    node = Node("big", URL, lcm_instance=lc, handle_signals=False, follow_sim_clock=False)
    controller = FakeController(lc, session=7)
    client = ControllerClient(node)
    controller.status()
    size = len(trajectory_command(5000).encode())
    with pytest.raises(CellError) as error:
        client.send(trajectory_command(5000))
    text = str(error.value)
    for part in (f"{size} bytes", "106496 bytes", "half of 212992 bytes", "net.core.rmem_default 212992",
                 "fewer trajectory knots",
                 "recv_buf_size"):
        assert part in text
    assert controller.commands == []            # nothing went on the bus
    assert client.send(trajectory_command(600)).taken    # 91 kB fits
    assert controller.commands[0][0].seq == 1   # the refused one used no seq: no gap for the controller
    # The node's own publish path refuses it too (any message, any sender of this node).
    with pytest.raises(bus_module.MessageTooLarge, match="half of 212992"):
        node.publish("CONTROLLER_COMMAND", trajectory_command(5000))
    assert len(controller.commands) == 1


def test_the_limit_is_the_controllers_buffer_not_the_nodes(monkeypatch):
    """LockstepCell's node asks for 4 MB (clouds); rt_controller on the cell's URL has the default."""
    monkeypatch.setattr(bus_module, "read_sysctl", sysctl({"net.core.rmem_default": 212992,
                                                           "net.core.rmem_max": 4194304}))
    lc = lcm.LCM("memq://")
    node = Node("big", URL + "&recv_buf_size=4194304", lcm_instance=lc, handle_signals=False)
    assert node.message_limit.size == 4194304   # half of the kernel's doubled 4 MB
    controller = FakeController(lc, session=7)
    client = ControllerClient(node, controller_url=URL)
    roomy = ControllerClient(node, controller_url=URL + "&recv_buf_size=2000000")
    controller.status()
    with pytest.raises(CellError, match="half of 212992 bytes"):
        client.send(trajectory_command(5000))
    assert roomy.message_limit.size == 2000000
    assert roomy.send(trajectory_command(5000)).taken


# -- two arms on one bus: each client speaks on its robot's channels only -----------------------

def test_clients_of_two_prefixed_robots_keep_to_their_own_channels_and_sessions():
    from workcell.cell import GripperClient, OperatorClient
    from workcell.cell.clients import Waiting
    from workcell.cell.stream import TargetStream
    from workcell.channels import RobotChannels

    lc = lcm.LCM("memq://")
    node = Node("two_arms", lcm_instance=lc, handle_signals=False, follow_sim_clock=False)
    try:
        left, right = FakeController(lc, session=101, prefix="LEFT_"), FakeController(lc, session=202, prefix="RIGHT_")
        plain = []
        lc.subscribe("CONTROLLER_COMMAND", lambda channel, data: plain.append(data))
        left_client = ControllerClient(node, prefix="LEFT_")
        right_client = ControllerClient(node, prefix=RobotChannels("RIGHT_"))
        left.status()
        right.status()
        assert left_client.command(CMD.MODE_HOLD).taken
        assert right_client.command(CMD.MODE_HOLD).taken and right_client.command(CMD.MODE_HOLD).taken
        assert left_client.session == 101 and right_client.session == 202
        assert [c.session for c, _ in left.commands] == [101]
        assert [c.session for c, _ in right.commands] == [202, 202]
        assert plain == []                         # nothing on the single-arm cell's channel

        # the stream goes to the TELEOP_TARGET of its controller's robot
        targets = {}
        for channel in ("TELEOP_TARGET", "LEFT_TELEOP_TARGET", "RIGHT_TELEOP_TARGET"):
            lc.subscribe(channel, lambda channel, data: targets.setdefault(channel, []).append(data))
        TargetStream(node, right_client).send_joints([0.0] * 6)
        node.spin_once(0.0)
        assert list(targets) == ["RIGHT_TELEOP_TARGET"]
        assert lcmtypes.decode(targets["RIGHT_TELEOP_TARGET"][0], lcmtypes.teleop_target_t).session == 202

        # the gripper: commands out on its robot's channel, its status in from there only
        commands = {}
        for channel in ("GRIPPER_COMMAND", "LEFT_GRIPPER_COMMAND"):
            lc.subscribe(channel, lambda channel, data: commands.setdefault(channel, []).append(data))

        def answer(channel, data):
            status = lcmtypes.gripper_status_t()
            status.command_seq = lcmtypes.decode(data, lcmtypes.gripper_command_t).seq
            status.alarm_text = ""
            lc.publish("LEFT_GRIPPER_STATUS", status.encode())

        lc.subscribe("LEFT_GRIPPER_COMMAND", answer)
        gripper = GripperClient(node, Waiting(node), prefix="LEFT_")
        plain_gripper = GripperClient(node, Waiting(node))
        assert gripper.send(0.02, 15.0, 0.01) == 1
        assert list(commands) == ["LEFT_GRIPPER_COMMAND"] and plain_gripper.status is None
        assert OperatorClient(node, Waiting(node), prefix="LEFT_").channels.operator_wrench == "LEFT_OPERATOR_WRENCH"
    finally:
        node.shutdown()


@pytest.mark.parametrize("prefix", ["left", "LEFT", "left_", "LEFT__", "_", 7, None])
def test_a_malformed_prefix_is_a_cell_error_naming_the_rule(prefix):
    node = Node("bad_prefix", lcm_instance=lcm.LCM("memq://"), handle_signals=False, follow_sim_clock=False)
    try:
        with pytest.raises(CellError, match="upper-case letters and digits"):
            ControllerClient(node, prefix=prefix)
    finally:
        node.shutdown()
