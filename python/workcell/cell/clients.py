"""One client per process a program commands: rt_controller (`ControllerClient`), the gripper
(`GripperClient`) and the planner (`PlannerClient`), each on a workcell.node.Node.

Every wait is on an event of the bus — a command's seq coming back as taken or refused, a state,
simulated time reaching a value — never on a sleep; in lockstep the emulator runs many times
faster than the wall clock, so "wait a while" after publishing says nothing. A wait fails with a
CellError naming what did not come, after `timeout` wall seconds in which simulated time did not
advance (a loaded host slows a lockstep run down, it does not fail it). docs/python_nodes.md.

Command authority (docs/safety.md): every controller command carries the controller's session,
learnt from CONTROLLER_STATUS (the controller refuses a command for another session), and with a
key file an HMAC (command_key); a command larger than the bus reliably carries is refused here,
before it is sent, since the bus would lose it without a word.

Robots: in a cell of several arms every channel of one robot's devices and controller carries its
prefix (`LEFT_CONTROLLER_STATUS`; workcell.channels). Each robot client takes `prefix` ("" for a
single-arm cell's plain names, "LEFT_", or a RobotChannels) and speaks on that robot's channels only;
the planner's channels are the cell's and take none.
"""
from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from workcell import lcmtypes
from workcell.channels import RobotChannels
from workcell.bus import MessageTooLarge, check_message_size, message_size_limit
from workcell.geometry import matrix_quaternion, quaternion_matrix

from . import command_key

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t
GRIPPER = lcmtypes.gripper_command_t
COMMAND_CHANNEL = "CONTROLLER_COMMAND"    # a single-arm cell's; a prefixed robot's is channels.controller_command

log = logging.getLogger("workcell.cell")


def robot_channels(prefix) -> RobotChannels:
    """`prefix` as a RobotChannels: a RobotChannels as it is, else a channel prefix ("", "LEFT_");
    CellError naming the rule for anything else (a robot's name is not a prefix: "left" -> "LEFT_")."""
    if isinstance(prefix, RobotChannels):
        return prefix
    try:
        return RobotChannels(prefix)
    except ValueError as error:
        raise CellError(f"robot channels: {error}") from None


class CellError(RuntimeError):
    """The cell did not answer as it must (no status, a wait timed out, a process died, a command
    refused where that is an error); the message says what and why."""


class MotionError(CellError):
    """A motion command did not finish: the controller stopped, it was replaced, or time ran out.
    `status` is the controller's last status."""

    def __init__(self, message, status):
        super().__init__(message)
        self.status = status


@dataclasses.dataclass(frozen=True)
class Ack:
    """The controller's answer to one command: its seq, and "" when taken or why it was refused."""
    seq: int
    rejection: str = ""

    @property
    def taken(self) -> bool:
        return not self.rejection


def pose_msg(T) -> "lcmtypes.pose_t":
    """A 4x4 pose as pose_t (position, quaternion w, x, y, z)."""
    T = np.asarray(T, dtype=float)
    p = lcmtypes.pose_t()
    p.position = [float(x) for x in T[:3, 3]]
    p.orientation = [float(x) for x in matrix_quaternion(T[:3, :3])]
    return p


def pose_matrix(pose) -> np.ndarray:
    """A pose_t as a 4x4 matrix."""
    T = np.eye(4)
    T[:3, :3] = quaternion_matrix(*pose.orientation)
    T[:3, 3] = pose.position
    return T


def controller_command(mode, **fields) -> "lcmtypes.controller_command_t":
    """A controller command with `fields` set; speed_scale 1 and the counts (num_joints,
    num_path_points) from the arrays given unless set."""
    c = CMD()
    c.mode, c.speed_scale = mode, 1.0
    for key, value in fields.items():
        setattr(c, key, value)
    if "num_joints" not in fields:
        c.num_joints = len(c.joint_target)
    if "num_path_points" not in fields:
        c.num_path_points = len(c.path)
    return c


class Waiting:
    """The wait every client shares: spin the node until done(); CellError when time stops."""

    def __init__(self, node, alive=None, progress=None):
        self.node = node
        self.alive = alive or (lambda: None)      # raises CellError when a process of the cell died
        self.progress = progress or (lambda: 0)   # a number that grows while the cell runs

    def wait(self, done, what, timeout=30.0):
        """Spin until done(); CellError naming `what` after `timeout` wall seconds without progress."""
        deadline, last = time.monotonic() + timeout, self.progress()
        checked = time.monotonic()

        def finished():
            nonlocal deadline, last, checked
            if done():
                return True
            now = time.monotonic()
            if self.progress() != last:
                last, deadline = self.progress(), now + timeout
            if now - checked > 0.5:  # a dead process ends the wait at once, not at the deadline
                checked = now
                self.alive()
            return now > deadline

        self.node.spin(until=finished)
        if done():
            return
        self.alive()
        if self.node.stop_requested:
            raise CellError(f"{what}: stopped by a signal")
        raise CellError(f"{what}: not within {timeout:g} s")


class ControllerClient:
    """rt_controller as a program sees it: the latest CONTROLLER_STATUS (its time is the cell's:
    simulated in the emulator), commands that come back as an Ack, motions run to their end.

    `session` is the controller's, from its latest status (None before the first); every command
    sent carries it, and with `key_file` an HMAC under the key in that file (command_key).
    `controller_url`: the URL rt_controller listens on, when it is not the node's (a node that
    asks for a larger receive buffer, for clouds): a command must fit the controller's buffer.
    `prefix`: the robot whose controller this is ("" alone in the cell, "LEFT_", or a RobotChannels);
    `channels` its channel names."""

    def __init__(self, node, keep_statuses=False, alive=None, key_file=None, controller_url=None, prefix=""):
        self.node = node
        self.channels = robot_channels(prefix)
        try:
            self.message_limit = (message_size_limit(controller_url) if controller_url is not None
                                  else node.message_limit)
        except ValueError as error:
            raise CellError(f"the controller's LCM URL {controller_url!r}: {error}") from None
        self.status = None
        self.statuses = []                 # every status while recording (or always: keep_statuses)
        self.recording = keep_statuses
        self.session = None
        self._sessions_seen = set()
        self._seq = 0
        try:
            self.key = command_key.read_key_file(key_file) if key_file is not None else None
        except command_key.KeyFileError as error:
            raise CellError(str(error)) from None
        self.waiting = Waiting(node, alive, lambda: self.utime)
        node.subscribe(self.channels.controller_status, STATUS, self._on_status)

    def _on_status(self, msg):
        if self.session is not None and msg.session != self.session and msg.session not in self._sessions_seen:
            # A new run of the controller: commands from now on are for it; one already sent
            # for the old session is refused by it (or was lost with the old run). Said once per
            # session: two controllers on one bus would otherwise log at their status rate.
            log.warning("%s: rt_controller's session changed from %d to %d (the controller restarted?): "
                        "commands from now on are for session %d", self.channels.controller_status,
                        self.session, msg.session, msg.session)
        if len(self._sessions_seen) < 64:
            self._sessions_seen.add(msg.session)
        self.session = msg.session
        self.status = msg
        if self.recording:
            self.statuses.append(msg)

    # -- time and waiting --

    @property
    def utime(self) -> int:
        """The controller's time (µs) of its latest status; 0 before the first."""
        return self.status.utime if self.status is not None else 0

    @property
    def sim_time(self) -> float:
        return self.utime * 1e-6

    def wait(self, done, what, timeout=30.0):
        self.waiting.wait(done, what, timeout)

    def wait_sim(self, seconds):
        """Until `seconds` more of the controller's time have passed (lockstep: simulated time)."""
        end = self.utime + int(round(seconds * 1e6))
        self.wait(lambda: self.utime >= end,
                  f"{seconds:g} s more of {self.channels.controller_status} (is rt_controller running?)")

    def wait_ready(self, settle=0.3):
        """Until the controller reports on a servoed arm: its first statuses, `settle` s in."""
        self.wait(lambda: self.status is not None and self.sim_time >= settle,
                  f"no {self.channels.controller_status} (is rt_controller running, and the emulator or robot?)",
                  60.0)

    # -- commands --

    def next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def wait_session(self):
        """The controller's session; waits for its first status if none came yet (a command with
        no session would be refused)."""
        if self.session is None:
            self.wait(lambda: self.session is not None,
                      f"no {self.channels.controller_status} to learn the controller's session from "
                      "(is rt_controller running?)")
        return self.session

    def prepare(self, command, session=None):
        """Fill in what send() puts in a command: seq (0: the next of this client), utime, the
        session (default: the controller's, waited for) and with a key the MAC; CellError when it
        is larger than the bus carries. Returns the encoded packet."""
        session = self.wait_session() if session is None else int(session)
        before, assigned = self._seq, not command.seq
        if assigned:
            command.seq = self.next_seq()
        else:
            self._seq = max(self._seq, command.seq)
        command.utime = command.utime or self.node.clock.utime()
        command.session = session
        try:
            if self.key is not None:
                command_key.sign(command, self.key)
            data = command.encode()
            check_message_size(self.channels.controller_command, len(data), self.message_limit,
                               fewer="fewer trajectory knots or path points")
        except Exception as error:  # lcm-gen raises struct.error, TypeError, ... on bad fields
            seq = command.seq
            self._seq = before      # not sent: the next command takes its seq (no gap for the controller)
            if assigned:
                command.seq = 0
            if isinstance(error, MessageTooLarge):
                raise CellError(f"controller command {seq} refused before sending: {error}") from None
            raise CellError(f"controller command {seq} cannot be encoded: {error}") from None
        return data

    def send(self, command, session=None) -> Ack:
        """Publish a command (prepare(): seq, time, session, MAC) and wait until the controller
        has taken or refused it: its seq comes back as command_seq or rejected_seq. CellError when
        it is too large for the bus, or the controller restarted (a new session) before answering.
        `session` overrides the controller's (a test of the refusal)."""
        self.prepare(command, session)
        self.node.publish(self.channels.controller_command, command)
        seq, sent_for = command.seq, self.session
        self.wait(lambda: self.status is not None and (seq in (self.status.command_seq, self.status.rejected_seq)
                                                       or self.session != sent_for),
                  f"controller command {seq}: neither taken nor refused")
        if seq not in (self.status.command_seq, self.status.rejected_seq):
            raise CellError(f"controller command {seq}: the controller restarted (session {sent_for} -> "
                            f"{self.session}) before answering it")
        if self.status.command_seq == seq:
            return Ack(seq)
        return Ack(seq, self.status.rejection or "rejected")

    def command(self, mode, **fields) -> Ack:
        """send(controller_command(mode, **fields))."""
        return self.send(controller_command(mode, **fields))

    def run_to_done(self, ack, sim_timeout=None) -> list:
        """Until the command of `ack` (or a seq) is done; the statuses meanwhile when recording.
        MotionError when the controller stopped, another command replaced it, or `sim_timeout` s
        of the controller's time passed first."""
        seq = ack.seq if isinstance(ack, Ack) else int(ack)
        first, t0, session = len(self.statuses), self.utime, self.session
        limit = None if sim_timeout is None else int(round(sim_timeout * 1e6))
        self.wait(lambda: (self.status.command_seq != seq or self.session != session
                           or self.status.state in (STATUS.STATE_DONE, STATUS.STATE_STOPPED)
                           or (limit is not None and self.utime - t0 > limit)),
                  f"command {seq} did not finish")
        s = self.status
        if self.session != session:
            raise MotionError(f"the controller restarted during command {seq} (session {session} -> "
                              f"{self.session})", s)
        if s.state == STATUS.STATE_STOPPED:
            raise MotionError(f"the controller stopped during command {seq}: {s.safety_text or 'no reason given'}", s)
        if s.command_seq != seq:
            raise MotionError(f"command {seq} was replaced by command {s.command_seq} from another process "
                              "(only one process should command the controller)", s)
        if s.state != STATUS.STATE_DONE:
            raise MotionError(f"command {seq}: not done after {sim_timeout:g} s of the controller's time", s)
        return self.statuses[first:]

    def publish_skill_model(self, message, settle=0.05):
        """The skill model on SKILL_MODEL; CellError when the controller refuses it (its seq comes
        back as rejected_seq) within `settle` s of its time. An accepted model has no answer."""
        self.node.publish("SKILL_MODEL", message)
        end = self.utime + int(round(settle * 1e6))
        self.wait(lambda: self.status is not None and (self.status.rejected_seq == message.seq or self.utime >= end),
                  f"{self.channels.controller_status} after the skill model")
        if self.status.rejected_seq == message.seq and "skill model" in self.status.rejection:
            raise CellError(f"rt_controller refused the skill model: {self.status.rejection}")

    # -- where the arm is --

    def joints(self) -> np.ndarray:
        return np.array(self.status.joint_position)

    def joint_reference(self) -> np.ndarray:
        return np.array(self.status.joint_reference)

    def tcp(self) -> np.ndarray:
        """The TCP pose (4x4, base_link) of the latest status."""
        return pose_matrix(self.status.tcp_pose)

    def tcp_position(self) -> np.ndarray:
        return np.array(self.status.tcp_pose.position)


class GripperClient:
    """The gripper: GRIPPER_COMMAND out, GRIPPER_STATUS in (with `prefix`, that robot's: see
    ControllerClient); `waiting` from the controller's client (its time) when there is one."""

    def __init__(self, node, waiting=None, prefix=""):
        self.node = node
        self.channels = robot_channels(prefix)
        self.status = None
        self._seq = 0
        self.waiting = waiting or Waiting(node, progress=lambda: self.status.utime if self.status else 0)
        node.subscribe(self.channels.gripper_status, lcmtypes.gripper_status_t, self._on_status)

    def _on_status(self, msg):
        self.status = msg

    def send(self, width, force, speed, action=GRIPPER.ACTION_EXECUTE):
        """One gripper command; returns once the gripper has taken it (its command_seq)."""
        c = GRIPPER()
        self._seq += 1
        c.utime, c.seq, c.mode, c.action = self.node.clock.utime(), self._seq, 0, action
        c.width, c.speed, c.force = float(width), float(speed), float(force)
        self.node.publish(self.channels.gripper_command, c)
        self.waiting.wait(lambda: self.status is not None and self.status.command_seq >= c.seq,
                          f"gripper command {c.seq} on {self.channels.gripper_command}: not taken "
                          "(is the gripper there?)")
        return c.seq

    def home(self):
        """Home the fingers and wait until they stand still, open."""
        self.send(0.0, 0.0, 0.0, GRIPPER.ACTION_HOME)
        self.waiting.wait(lambda: self.status.homed and not self.status.moving, "gripper homing")
        return self.status

    def wait_still(self, clock, limit_s):
        """Until the fingers stop moving or `limit_s` s of `clock()` (seconds) pass; the status."""
        t0 = clock()
        self.waiting.wait(lambda: not self.status.moving or clock() - t0 > limit_s, "gripper motion")
        return self.status


class PlannerClient:
    """The planner process: PLAN_REQUEST out, PLAN_RESULT in (by request seq), its heartbeat."""

    def __init__(self, node, waiting=None, name="planner"):
        self.node = node
        self.name = name
        self.results = {}
        self.states = {}
        self._seq = 0
        self.waiting = waiting or Waiting(node)
        node.subscribe("PLAN_RESULT", lcmtypes.plan_result_t, lambda m: self.results.__setitem__(m.request_seq, m))
        node.subscribe("NODE_STATUS", lcmtypes.node_status_t, lambda m: self.states.__setitem__(m.name, m.state))

    def wait_running(self, timeout):
        """Until the planner's heartbeat says it runs (it has subscribed its inputs by then)."""
        self.waiting.wait(lambda: self.states.get(self.name) == lcmtypes.node_status_t.STATE_RUNNING,
                          f"no heartbeat of a running node '{self.name}' on NODE_STATUS (is the planner running?)",
                          timeout)

    def plan_joints(self, start, goal, steps, d_min, seq, timeout):
        """One PLAN_REQUEST, rest to rest to a joint goal (GOAL_JOINT, CFS); (result, wall round trip s)."""
        r = lcmtypes.plan_request_t()
        r.utime, r.seq = self.node.clock.utime(), int(seq)
        r.num_joints = len(start)
        r.start_position, r.start_velocity = [float(x) for x in start], [0.0] * len(start)
        r.goal_type, r.goal_position = lcmtypes.plan_request_t.GOAL_JOINT, [float(x) for x in goal]
        r.goal_pose = lcmtypes.pose_t()
        r.goal_pose.orientation = [1.0, 0.0, 0.0, 0.0]
        r.num_waypoints, r.waypoints, r.planner = 0, [], "cfs"
        r.horizon_steps, r.duration, r.d_min, r.time_limit, r.max_iterations = int(steps), 0.0, float(d_min), 0.0, 0
        sent = time.monotonic()
        self.node.publish("PLAN_REQUEST", r)
        self.waiting.wait(lambda: r.seq in self.results,
                          f"no PLAN_RESULT for request {r.seq} (is the planner running?)", timeout)
        return self.results.pop(r.seq), time.monotonic() - sent


class OperatorClient:
    """The emulated operator at the lead-through handle: OPERATOR_WRENCH out, the F/T sensor (which
    the handle hangs from) in, to see when a push has taken effect; with `prefix`, that robot's
    (see ControllerClient)."""

    def __init__(self, node, waiting, prefix=""):
        self.node = node
        self.channels = robot_channels(prefix)
        self.waiting = waiting
        self.applied = np.zeros(3)   # the force in effect now (N, handle frame)

    def push(self, force):
        """Apply `force` (N) at the handle and wait until the emulator applies it (the F/T reading
        moves by half the change), so that what follows is timed on simulated time from the tick the
        push began, whatever the packet's wall-clock delay."""
        readings = []
        sub = self.node.subscribe(self.channels.ft_wrench, lcmtypes.wrench_t,
                                  lambda w: readings.append(np.array(w.force)))
        try:
            self.waiting.wait(lambda: bool(readings), f"{self.channels.ft_wrench} (is the emulator running?)")
            before = readings[-1]
            w = lcmtypes.external_wrench_t()
            w.utime = self.node.clock.utime()
            w.frame, w.force, w.torque = "handle", [float(f) for f in force], [0.0, 0.0, 0.0]
            self.node.publish(self.channels.operator_wrench, w)
            step = 0.5 * np.linalg.norm(np.asarray(force, float) - self.applied)
            self.waiting.wait(lambda: np.linalg.norm(readings[-1] - before) >= step,
                              "the emulator did not apply the operator wrench")
        finally:
            self.node.unsubscribe(sub)
        self.applied = np.asarray(force, float)
