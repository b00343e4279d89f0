"""workcell.programming.teleop without processes (test/test_teleop.py runs it in a cell): the
keyboard jog as a function of keys, the waypoint recorder against statuses a fake controller
publishes, the program the waypoints make (written, read back strictly, the same poses), the
scripted operator's timing, and the keyboard loop with typed keys on a memq:// bus (what it
sends, how it ends). The terminal's mode restored after the command ends is checked on a
pseudo-terminal."""
import os
import pty
import subprocess
import sys
import termios

import lcm
import numpy as np
import pytest

from workcell import lcmtypes, paths
from workcell.cell import CellError, ControllerClient
from workcell.cell.stream import TARGET, TargetStream
from workcell.node import Node
from workcell.programming import teleop
from workcell.programming.teleop import JogState, apply_key

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t


def start_pose():
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]    # tool pointing down
    T[:3, 3] = [0.45, 0.0, 0.35]
    return T


# ---- keys -> targets ----------------------------------------------------------------------------

def test_translation_keys_move_the_target_one_step_along_the_base_axes():
    s = JogState(start_pose(), step=0.01)
    for key, axis, sign in [("w", 0, 1), ("s", 0, -1), ("a", 1, 1), ("d", 1, -1), ("r", 2, 1), ("f", 2, -1)]:
        t, event = apply_key(s, key)
        assert event == "move"
        expected = s.target[:3, 3].copy()
        expected[axis] += sign * 0.01
        assert np.allclose(t.target[:3, 3], expected, atol=1e-15)
        assert np.array_equal(t.target[:3, :3], s.target[:3, :3])
    assert np.array_equal(s.target, start_pose())            # the state is not changed in place


def test_turn_keys_rotate_about_the_tools_own_axes_in_place():
    s = JogState(start_pose(), rot_step=np.radians(10))
    t, event = apply_key(s, "u")                             # + about the tool's z (pointing down)
    assert event == "turn" and np.array_equal(t.target[:3, 3], s.target[:3, 3])
    R = s.target[:3, :3].T @ t.target[:3, :3]                # the turn in the tool frame
    assert np.allclose(R, [[np.cos(0.1745329), -np.sin(0.1745329), 0],
                           [np.sin(0.1745329), np.cos(0.1745329), 0], [0, 0, 1]], atol=1e-6)
    assert np.allclose(t.target[:3, 2], s.target[:3, 2])     # the tool axis stays where it points
    back, _ = apply_key(t, "o")
    assert np.allclose(back.target, s.target, atol=1e-12)
    for key in "ikjl":
        t, event = apply_key(s, key)
        assert event == "turn" and not np.allclose(t.target[:3, :3], s.target[:3, :3])
    # 2000 turns stay a rotation (re-orthonormalised), not a drifting matrix.
    t = s
    for _ in range(1000):
        t, _ = apply_key(apply_key(t, "i")[0], "j")
    assert np.abs(t.target[:3, :3].T @ t.target[:3, :3] - np.eye(3)).max() < 1e-12


def test_deadman_toggles_waypoint_and_quit_say_so_and_unknown_keys_change_nothing():
    s = JogState(start_pose())
    assert not s.deadman                                     # off until the operator says
    on, event = apply_key(s, " ")
    assert on.deadman and event == "deadman"
    assert not apply_key(on, " ")[0].deadman
    assert apply_key(s, "p") == (s, "waypoint") and apply_key(s, "\r") == (s, "waypoint")
    for key in ("q", "\x03"):
        assert apply_key(s, key) == (s, "quit")
    for key in ("x", "Q", "\x1b", "7", "é"):
        assert apply_key(s, key) == (s, None)


def test_resync_puts_the_target_on_the_tcp_and_the_step_keys_stay_in_range():
    s = JogState(start_pose(), step=0.005, rot_step=0.04)
    tcp = start_pose()
    tcp[:3, 3] += [0.1, 0.2, 0.0]
    t, event = apply_key(s, "c", tcp)
    assert event == "resync" and np.array_equal(t.target, tcp)
    assert apply_key(s, "c") == (s, None)                    # no status yet: nothing to go back to
    finer, _ = apply_key(s, "-")
    assert finer.step == 0.0025 and finer.rot_step == pytest.approx(0.02)
    t = s
    for _ in range(20):
        t, _ = apply_key(t, "+")
    assert t.step == teleop.MAX_STEP
    for _ in range(40):
        t, _ = apply_key(t, "-")
    assert t.step == teleop.MIN_STEP


# ---- a fake controller on memq ------------------------------------------------------------------

class FakeController:
    """Publishes CONTROLLER_STATUS on demand with the joints and TCP given, takes every command,
    takes every target (stream_seq) unless told to refuse; keeps what came."""

    def __init__(self, lc, session=0x7E1E):
        self.lc, self.session = lc, session
        self.commands, self.targets = [], []
        self.utime = 0
        self.q = np.array([0.0, 0.3, -0.2, 0.0, -1.2, 0.0])
        self.qd = np.zeros(6)
        self.tcp = start_pose()
        self.stream_seq, self.stream_refused, self.stream_rejection = -1, 0, ""
        self.command_seq = -1
        self.state, self.safety_text = STATUS.STATE_IDLE, ""
        self.refuse = None                          # a reason: refuse targets
        lc.subscribe("CONTROLLER_COMMAND", self._on_command)
        lc.subscribe("TELEOP_TARGET", self._on_target)

    def status(self, dt_us=10_000):
        s = STATUS()
        self.utime += dt_us
        s.utime, s.session, s.command_seq, s.rejected_seq = self.utime, self.session, self.command_seq, -1
        s.num_joints, s.joint_position, s.joint_velocity = 6, list(self.q), list(self.qd)
        s.joint_reference, s.joint_torque = list(self.q), [0.0] * 6
        s.tcp_pose = lcmtypes.pose_t()
        from workcell.cell import pose_msg
        s.tcp_pose = pose_msg(self.tcp)
        s.stream_seq, s.stream_refused, s.stream_rejection = self.stream_seq, self.stream_refused, self.stream_rejection
        s.state, s.safety_text = self.state, self.safety_text
        self.lc.publish("CONTROLLER_STATUS", s.encode())

    def _on_command(self, channel, data):
        c = lcmtypes.decode(data, CMD)
        self.commands.append(c)
        self.command_seq = c.seq
        self.status()

    def _on_target(self, channel, data):
        m = lcmtypes.decode(data, TARGET)
        self.targets.append(m)
        if self.refuse:
            self.stream_refused += 1
            self.stream_rejection = self.refuse
        elif m.session == self.session and m.seq > self.stream_seq:
            self.stream_seq = m.seq


@pytest.fixture
def bus():
    lc = lcm.LCM("memq://")
    node = Node("teleop_test", lcm_instance=lc, handle_signals=False, follow_sim_clock=False)
    controller = FakeController(lc)
    client = ControllerClient(node)
    controller.status()
    node.spin_once(0.0)
    yield node, controller, client
    node.shutdown()


def spin(node):
    for _ in range(5):
        node.spin_once(0.0)


def test_a_trigger_is_recorded_where_the_arm_settled_with_its_joints_and_tcp(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    recorder = teleop.WaypointRecorder(node, client)
    stream.send_pose(start_pose(), waypoint=True)
    spin(node)
    assert recorder.pending and not recorder.waypoints
    controller.qd[:] = 0.3                         # still moving towards the target
    controller.status()
    spin(node)
    assert recorder.pending
    controller.qd[:] = 0.0
    controller.q[0], controller.tcp[:3, 3] = 0.25, [0.4, 0.1, 0.3]
    controller.status()
    spin(node)
    assert not recorder.pending and len(recorder.waypoints) == 1
    w = recorder.waypoints[0]
    assert w.name == "p1" and w.settled and w.trigger_seq == 1
    assert np.allclose(w.joints, controller.q) and np.allclose(w.tcp[:3, 3], [0.4, 0.1, 0.3])
    assert np.allclose(w.tcp[:3, :3], controller.tcp[:3, :3])
    stream.send_pose(start_pose())                 # no trigger: nothing recorded
    controller.status()
    spin(node)
    assert len(recorder.waypoints) == 1


def test_a_trigger_still_moving_after_the_settle_time_is_recorded_and_said(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    recorder = teleop.WaypointRecorder(node, client)
    stream.send_pose(start_pose(), waypoint=True)
    spin(node)
    controller.qd[:] = 0.3
    for _ in range(int(teleop.SETTLE_TIMEOUT / 0.01)):
        controller.status()
    spin(node)
    assert recorder.pending                       # not before SETTLE_TIMEOUT
    controller.status()
    spin(node)
    assert [w.settled for w in recorder.waypoints] == [False]


def test_triggers_of_another_session_stale_or_unsigned_are_not_recorded(bus, tmp_path):
    node, controller, client = bus
    stream = TargetStream(node, client)
    recorder = teleop.WaypointRecorder(node, client)
    stream.send(teleop_target(waypoint=True), session=999)
    stream.send_pose(start_pose(), waypoint=True)              # seq 1
    spin(node)
    controller.status()
    spin(node)
    stream.send(teleop_target(waypoint=True), seq=1)           # a replay of it
    spin(node)
    assert len(recorder.waypoints) == 1 and recorder.ignored == 2
    key = tmp_path / "k"
    key.write_bytes(os.urandom(32))
    key.chmod(0o600)
    keyed = teleop.WaypointRecorder(node, ControllerClient(node, key_file=key))
    controller.status()
    spin(node)
    stream.send_pose(start_pose(), waypoint=True)              # unsigned
    TargetStream(node, client, key_file=key).send(teleop_target(waypoint=True), seq=50)
    spin(node)
    controller.status()
    spin(node)
    assert keyed.ignored == 1 and len(keyed.waypoints) == 1 and keyed.waypoints[0].trigger_seq == 50


def teleop_target(waypoint=False):
    from workcell.cell.stream import pose_target
    return pose_target(start_pose(), waypoint=waypoint)


def recorded(n):
    out = []
    for i in range(n):
        T = start_pose()
        T[:3, 3] += [0.02 * i, -0.01 * i, 0.005 * i]
        q = np.array([0.1 * i, 0.3, -0.2, 0.0, -1.2, 0.05 * i])
        out.append(teleop.RecordedWaypoint(f"p{i + 1}", q, T, i + 1, True, float(i)))
    return out


def test_the_program_moves_to_the_first_waypoint_then_rests_on_each_of_the_others(tmp_path):
    from workcell.programming import program
    ws = recorded(4)
    prog = teleop.teleop_program(ws, name="jogged")
    path = tmp_path / "jogged.yaml"
    program.save(prog, path)
    back = program.load(path)
    assert back.name == "jogged" and back.names() == ["p1", "p2", "p3", "p4"]
    assert [type(s).__name__ for s in back.steps] == ["Move", "Path_"]
    assert back.steps[0].target == "p1" and back.steps[1].points == ["p2", "p3", "p4"]
    assert back.steps[1].blend == 0.0                         # rest on every recorded pose
    for w, b in zip(ws, back.waypoints):
        assert np.allclose(b.joints, w.joints, atol=1e-9) and np.allclose(b.tcp, w.tcp, atol=1e-9)
    one = teleop.teleop_program(recorded(1))
    assert [type(s).__name__ for s in one.steps] == ["Move"]
    with pytest.raises(ValueError, match="no waypoints"):
        teleop.teleop_program([])


# ---- the scripted operator ----------------------------------------------------------------------

def test_the_script_renews_each_pose_until_the_next_and_goes_silent_on_none():
    A, B = start_pose(), start_pose() + np.diag([0, 0, 0, 0])
    B[0, 3] += 0.05
    src = teleop.ScriptedPoseSource([(0.0, A), (0.03, B, True, True), (0.05, None), (0.08, A, False)], period=0.01)
    got = [src.due(k * 0.01) for k in range(10)]
    assert [g is None for g in got] == [False, False, False, False, False, True, True, True, False, False]
    assert [g[2] for g in got if g] == [False, False, False, True, False, False, False]   # the trigger once
    assert got[3][0] is B and got[8][1] is False and src.duration == 0.08
    with pytest.raises(ValueError, match="time order"):
        teleop.ScriptedPoseSource([(1.0, A), (0.5, A)])
    with pytest.raises(ValueError, match="at least one"):
        teleop.ScriptedPoseSource([])


def test_the_script_plays_on_the_controllers_time(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    A = start_pose()
    src = teleop.ScriptedPoseSource([(0.0, A), (0.02, None), (0.04, A, True, True)], period=0.01)
    ticks = []

    def tick(t):
        ticks.append((t, client.utime))
        controller.status()                      # the controller's clock: 10 ms per status

    controller.status()
    spin(node)
    sent = src.play(stream, client, on_tick=tick)
    assert [t for t, _ in sent] == [0.0, 0.01, 0.04]
    assert [m.waypoint for _, m in sent] == [False, False, True]
    t0 = ticks[0][1]
    assert all(u - t0 >= round(t * 1e6) for t, u in ticks)


# ---- the keyboard loop --------------------------------------------------------------------------

class Keys:
    """Typed keys: one string per read, then "q"; a fake monotonic clock that each read advances,
    and the fake controller's status published on each (its 100 Hz while the operator types)."""

    def __init__(self, batches, controller):
        self.batches = list(batches)
        self.controller = controller
        self.now = 0.0

    def read(self, timeout):
        self.now += max(timeout, 0.001)
        self.controller.status()
        return self.batches.pop(0) if self.batches else "q"

    def clock(self):
        return self.now


def test_the_keyboard_loop_streams_the_jogged_target_records_and_releases_on_quit(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    lines = []

    recorder = teleop.WaypointRecorder(node, client)
    keys = Keys(["", " ", "ww", "", "p", "", "", "", "", "", "xr", "", "q"], controller)
    final = teleop.run_keyboard(node, client, stream, recorder, keys.read, lines.append,
                                state=JogState(start_pose(), step=0.01), rate=100.0, clock=keys.clock)
    spin(node)
    assert controller.commands[0].mode == CMD.MODE_STREAM and controller.commands[-1].mode == CMD.MODE_HOLD
    targets = controller.targets
    assert [m.seq for m in targets] == list(range(1, len(targets) + 1))
    assert not targets[0].deadman and targets[-2].deadman and not targets[-1].deadman   # released at the end
    moved = [m for m in targets if m.deadman]
    assert np.allclose(moved[-1].pose.position, start_pose()[:3, 3] + [0.02, 0, 0.01])
    assert sum(m.waypoint for m in targets) == 1
    assert len(recorder.waypoints) == 1 and "p1 recorded" in " ".join(lines)
    assert "DEADMAN ON" in lines[-1] and not final.deadman
    assert all(a != b for a, b in zip(lines, lines[1:]))        # redrawn only on a change


def test_the_keyboard_loop_shows_a_refused_target_and_releases_when_the_cell_fails(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    lines = []
    controller.refuse = "teleop target 3: pose orientation is not a unit quaternion"

    keys = Keys(["", "", ""] + ["boom"], controller)
    calls = {"n": 0}

    def read(timeout):
        calls["n"] += 1
        if calls["n"] == 5:
            raise CellError("rt_controller ended")
        return keys.read(timeout)

    with pytest.raises(CellError, match="ended"):
        teleop.run_keyboard(node, client, stream, None, read, lines.append, state=JogState(start_pose()),
                            rate=100.0, clock=keys.clock)
    spin(node)
    assert any("target refused: teleop target 3: pose orientation" in line for line in lines)
    assert not controller.targets[-1].deadman and controller.commands[-1].mode == CMD.MODE_HOLD


def test_the_command_needs_a_terminal_and_restores_it(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(paths.ROOT / "python"))
    r = subprocess.run([sys.executable, "-m", "workcell.cli.teleop", "--keys"], stdin=subprocess.DEVNULL,
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 2 and "not a terminal" in r.stderr
    r = subprocess.run([sys.executable, "-m", "workcell.cli.teleop"], capture_output=True, text=True, env=env,
                       timeout=60)
    assert r.returncode == 2 and "--keys" in r.stderr
    # cbreak on a pseudo-terminal, left by an exception: the settings are back as they were.
    from workcell.cli.teleop import cbreak
    master, slave = pty.openpty()
    try:
        with os.fdopen(os.dup(slave), "r") as f:
            before = termios.tcgetattr(f.fileno())
            with pytest.raises(RuntimeError):
                with cbreak(f):
                    assert not termios.tcgetattr(f.fileno())[3] & termios.ICANON
                    raise RuntimeError("a failure inside the jog")
            assert termios.tcgetattr(f.fileno()) == before
    finally:
        os.close(master)
        os.close(slave)


def test_quitting_with_the_controller_stopped_releases_the_deadman_without_a_command_it_would_ignore(bus):
    node, controller, client = bus
    stream = TargetStream(node, client)
    lines = []
    keys = Keys(["", " ", "w", ""], controller)

    def read(timeout):
        if len(keys.batches) == 1:              # the amplifier trips while the operator jogs
            controller.state, controller.safety_text = STATUS.STATE_STOPPED, "DSA alarm: watchdog"
        return keys.read(timeout)

    teleop.run_keyboard(node, client, stream, None, read, lines.append, state=JogState(start_pose()),
                        rate=100.0, clock=keys.clock)
    spin(node)
    assert [c.mode for c in controller.commands] == [CMD.MODE_STREAM]     # no MODE_HOLD sent
    assert not controller.targets[-1].deadman
    assert "the controller is stopped (DSA alarm: watchdog)" in lines[-1]
