"""The sending side of the TELEOP_TARGET stream (teleop_target_t): `TargetStream`, what every input
device of the cell streams its targets through — the keyboard jog, the scripted pose source of
the tests, the imitation node, the browser's gizmo (thesis Figs. 3.3, 3.5, 3.14).

Authority as for controller commands (docs/safety.md): each target carries the controller's
session, learnt from CONTROLLER_STATUS by the ControllerClient the stream is built on (so a
target sent after a restart is for the new run), seq +1 per target sent, and with a key file an
HMAC-SHA256 by command_key's byte rule (the packet encoded with mac_length 0). The controller
refuses a target of another session, with a bad MAC or a seq not newer than its last, and says
why on CONTROLLER_STATUS (stream_refused, stream_rejection).

    stream = TargetStream(node, controller)
    stream.enter()                          # CONTROLLER_COMMAND MODE_STREAM, taken or CellError
    stream.send_pose(T)                     # 4x4 TCP pose in base_link, deadman held
    stream.send_joints(q, qd)               # a joint target (and its velocity)

In a cell of several arms the stream goes on the TELEOP_TARGET of the robot whose ControllerClient
it is built on (`LEFT_TELEOP_TARGET` for `ControllerClient(node, prefix="LEFT_")`), so a target is
never for another arm than the session it carries.

The controller holds when the deadman is released and stops smoothly when the stream goes stale
(no target for its stream_timeout, 0.1 s), so a device sends its current target at a steady rate
(tens of Hz or more) even when it does not change.
"""
from __future__ import annotations

import numpy as np

from workcell import lcmtypes
from . import command_key
from .clients import CMD, STATUS, Ack, CellError, ControllerClient, pose_msg

TARGET = lcmtypes.teleop_target_t
CHANNEL = "TELEOP_TARGET"      # a single-arm cell's; a prefixed robot's is its controller's channels.teleop_target
NUM_JOINTS = 6


def pose_target(T, deadman=True, waypoint=False) -> "lcmtypes.teleop_target_t":
    """An unsent TARGET_POSE message for the 4x4 pose `T` (seq, session, utime, MAC left to
    TargetStream.send). ValueError when `T` is not a finite 4x4 rigid transform."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"a TCP target is a 4x4 pose, not an array of shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError("a TCP target with a non-finite element")
    R = T[:3, :3]
    # 1e-6: what a pose composed of a few hundred jog steps keeps; a scaled or sheared matrix is
    # no pose, and the quaternion made of it would quietly be some other rotation.
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError("a TCP target whose rotation is not orthonormal (or is a reflection)")
    m = _empty(TARGET.TARGET_POSE, deadman, waypoint)
    m.pose = pose_msg(T)
    return m


def joint_target(q, qd=None, deadman=True, waypoint=False) -> "lcmtypes.teleop_target_t":
    """An unsent TARGET_JOINTS message: joints `q` (rad), velocities `qd` (rad/s, default 0).
    ValueError unless both are finite with NUM_JOINTS values."""
    q = np.asarray(q, dtype=float).ravel()
    qd = np.zeros_like(q) if qd is None else np.asarray(qd, dtype=float).ravel()
    if q.size != NUM_JOINTS or qd.size != NUM_JOINTS:
        raise ValueError(f"a joint target has {NUM_JOINTS} joints and velocities, not {q.size} and {qd.size}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
        raise ValueError("a joint target with a non-finite value")
    m = _empty(TARGET.TARGET_JOINTS, deadman, waypoint)
    m.num_joints, m.joints, m.joint_velocities = NUM_JOINTS, [float(x) for x in q], [float(x) for x in qd]
    return m


def _empty(kind, deadman, waypoint):
    m = TARGET()
    m.kind, m.deadman, m.waypoint = kind, bool(deadman), bool(waypoint)
    m.pose = lcmtypes.pose_t()
    m.pose.orientation = [1.0, 0.0, 0.0, 0.0]
    m.num_joints, m.joints, m.joint_velocities = 0, [], []
    m.mac_length, m.mac = 0, b""
    return m


class TargetStream:
    """Targets on TELEOP_TARGET for the controller `controller` (a ControllerClient) speaks for.

    `key_file`: the cell's command key; default the controller client's own (one cell, one key).
    `channel`: default the TELEOP_TARGET of the controller's robot (its prefix).
    `sent`: how many targets went out; `last`: the latest one (as sent)."""

    def __init__(self, node, controller: ControllerClient, key_file=None, channel=None):
        self.node = node
        self.controller = controller
        self.channel = channel if channel is not None else controller.channels.teleop_target
        if key_file is not None:
            try:
                self.key = command_key.read_key_file(key_file)
            except command_key.KeyFileError as error:
                raise CellError(str(error)) from None
        else:
            self.key = controller.key
        self.seq = 0
        self.sent = 0
        self.last = None

    # -- the mode --

    def enter(self, mode=CMD.MODE_STREAM) -> Ack:
        """Switch the controller to following the stream (MODE_STREAM, or MODE_LQ_TRACKING for
        joint targets); the Ack once taken, CellError with the controller's reason if refused."""
        self.controller.wait_session()
        s = self.controller.status
        if s.state == STATUS.STATE_STOPPED:
            # A stopped controller neither takes nor refuses the command: a wait would not end.
            raise CellError(f"rt_controller is stopped ({s.safety_text or 'no reason given'}): it takes the "
                            "stream mode after an alarm_reset (MODE_HOLD with alarm_reset)")
        ack = self.controller.command(mode)
        if not ack.taken:
            raise CellError(f"rt_controller refused the stream mode {mode}: {ack.rejection}")
        return ack

    # -- sending --

    def send_pose(self, T, deadman=True, waypoint=False) -> "lcmtypes.teleop_target_t":
        """Stream the TCP pose `T` (4x4, base_link); the message sent."""
        return self.send(pose_target(T, deadman, waypoint))

    def send_joints(self, q, qd=None, deadman=True, waypoint=False) -> "lcmtypes.teleop_target_t":
        """Stream the joint target `q` (rad) with its velocity `qd` (rad/s, default 0)."""
        return self.send(joint_target(q, qd, deadman, waypoint))

    def send(self, message, *, session=None, seq=None, sign=True) -> "lcmtypes.teleop_target_t":
        """Publish `message` as built (nothing in it is checked: a test of the controller's
        refusals sends what a device must not), after filling in utime (when 0, the node's clock),
        seq (the next of this stream), the session (default the controller's, waited for) and with
        the key the MAC. `seq` and `session` override those (a stale or foreign target: seq then
        does not advance); `sign=False` leaves the MAC as it is. CellError when it cannot be
        encoded."""
        before = self.seq
        if seq is None:
            self.seq += 1
            message.seq = self.seq
        else:
            message.seq = int(seq)
        message.session = self.controller.wait_session() if session is None else int(session)
        message.utime = message.utime or self.node.clock.utime()
        try:
            if sign and self.key is not None:
                command_key.sign(message, self.key)
            self.node.publish(self.channel, message)
        except Exception as error:  # lcm-gen raises struct.error, TypeError, ...; publish ValueError
            self.seq = before       # not sent: the next target takes its seq (no gap for the controller)
            raise CellError(f"teleop target {message.seq} cannot be sent: {error}") from None
        self.sent += 1
        self.last = message
        return message


__all__ = ["CHANNEL", "TARGET", "TargetStream", "joint_target", "pose_target"]
