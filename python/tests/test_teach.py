"""workcell.programming.teach without a cell: the recorder on synthetic CONTROLLER_STATUS,
GRIPPER_STATUS and TELEOP_TARGET over a memq bus (one lcm.LCM shared by the node and the test),
the program it writes, and the operator script's strict reading."""
import math

import lcm
import numpy as np
import pytest

from workcell import _core, lcmtypes
from workcell.node import Node
from workcell.programming import program as P
from workcell.programming import teach

ROBOT = _core.Robot()
HOME = np.array([0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0])
CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t


class Bus:
    def __init__(self):
        self.lc = lcm.LCM("memq://")
        self.node = Node("teach_test", lcm_instance=self.lc, handle_signals=False, follow_sim_clock=False)
        self.utime = 0

    def publish(self, channel, msg):
        self.lc.publish(channel, msg.encode())
        while self.lc.handle_timeout(0) > 0:
            pass

    def status(self, q, mode=CMD.MODE_LEAD_THROUGH, state=STATUS.STATE_MOVING, dt=0.01, utime=None):
        self.utime = utime if utime is not None else self.utime + int(dt * 1e6)
        s = STATUS()
        s.utime, s.mode, s.state, s.num_joints = self.utime, mode, state, 6
        s.joint_position = [float(v) for v in q]
        s.joint_velocity = s.joint_reference = s.joint_torque = [0.0] * 6
        T = ROBOT.frame_pose(q)
        s.tcp_pose = lcmtypes.pose_t()
        s.tcp_pose.position = [float(v) for v in T[:3, 3]]
        from workcell.geometry import matrix_quaternion
        s.tcp_pose.orientation = [float(v) for v in matrix_quaternion(T[:3, :3])]
        s.safety_text = s.rejection = s.stream_rejection = ""
        self.publish("CONTROLLER_STATUS", s)
        return s

    def gripper(self, width, moving):
        g = lcmtypes.gripper_status_t()
        g.utime, g.width, g.moving, g.homed, g.alarm_text = self.utime, width, moving, True, ""
        self.publish("GRIPPER_STATUS", g)

    def trigger(self, on, seq):
        t = lcmtypes.teleop_target_t()
        t.utime, t.seq, t.waypoint, t.deadman = self.utime, seq, on, True
        t.pose = lcmtypes.pose_t()
        t.pose.orientation = [1.0, 0.0, 0.0, 0.0]
        self.publish("TELEOP_TARGET", t)


def lead_along(bus, start, delta, n, **kw):
    """n statuses on the straight joint line from start to start + delta (an arm led along)."""
    for s in np.linspace(0.0, 1.0, n):
        bus.status(start + s * np.asarray(delta), **kw)
    return start + np.asarray(delta)


def rest(bus, q, n):
    for _ in range(n):
        bus.status(q)


def test_records_only_in_lead_through_and_builds_the_program(tmp_path):
    bus = Bus()
    rec = teach.Recorder(bus.node)
    rest(bus, HOME, 0)
    for _ in range(20):
        bus.status(HOME, mode=CMD.MODE_HOLD)           # not leading: not recorded
    assert rec.samples == 0
    q = lead_along(bus, HOME, [0.3, 0, 0, 0, 0, 0], 150)     # J1 turns: the TCP on an arc
    rest(bus, q, 50)                                         # a pause of 0.5 s: a key point
    q = lead_along(bus, q, [0, 0.2, 0.1, 0, 0, 0], 150)
    bus.status(q, state=STATUS.STATE_STOPPED)                # a stopped controller: not recorded
    for _ in range(10):
        bus.status(q, mode=CMD.MODE_HOLD)
    assert rec.samples == 350
    prog, keys = rec.program("arc")
    assert keys[0] == 0 and keys[-1] == 349 and any(150 <= k < 200 for k in keys)
    # The arc of 0.3 rad at ~0.47 m radius needs several lines within 2 mm; still far fewer points.
    assert 4 <= len(keys) <= 20 and rec.samples / len(keys) >= 15
    assert isinstance(prog.steps[0], P.Move) and prog.steps[0].target == prog.waypoints[0].name
    assert [type(s) for s in prog.steps] == [P.Move, P.PathStep]
    assert prog.steps[1].points == prog.names()[1:]
    assert prog.steps[1].speed == teach.DEFAULT_SPEED and prog.steps[1].blend == teach.DEFAULT_BLEND
    # The waypoints are the recorded samples (joints and the TCP they give).
    P.check_against_robot(prog, ROBOT)
    summary = rec.save(tmp_path / "arc.yaml")
    again = P.load(tmp_path / "arc.yaml", robot=ROBOT)
    assert again.names() == prog.names() and summary["key_points"] == len(keys)
    t, p, qq, joints = teach.load_recording(summary["recording"])
    assert len(t) == 350 and np.allclose(joints[-1], q)


def test_marks_gripper_toggles_and_the_teleop_trigger_are_explicit_waypoints(tmp_path):
    bus = Bus()
    rec = teach.Recorder(bus.node)
    bus.gripper(0.048, False)                    # open, at rest: the reference width
    q = lead_along(bus, HOME, [0.2, 0, 0, 0, 0, 0], 100)
    assert rec.mark("here") == "here"            # the Enter key, named
    with pytest.raises(P.ProgramError, match="taken"):
        rec.mark("here")
    q = lead_along(bus, q, [0.2, 0, 0, 0, 0, 0], 100)
    bus.gripper(0.048, True)                     # the fingers start closing ...
    marked_close = rec.samples - 1
    rest(bus, q, 5)
    bus.gripper(0.01, False)                     # ... and stop: a close
    q = lead_along(bus, q, [0.2, 0, 0, 0, 0, 0], 100)
    bus.trigger(True, 1)
    bus.trigger(True, 2)                         # held: one waypoint, on the rising edge
    bus.trigger(False, 3)
    trigger_at = rec.samples - 1
    q = lead_along(bus, q, [0.1, 0, 0, 0, 0, 0], 50)
    bus.gripper(0.01, True)
    rest(bus, q, 3)
    bus.gripper(0.0105, False)                   # a 0.5 mm settle is no toggle
    kinds = [(e.kind, e.index) for e in rec.events]
    assert kinds == [("mark", 99), ("gripper", marked_close), ("trigger", trigger_at)]
    prog, keys = rec.program("marked")
    # J1 turning is one arc; without the explicit points Douglas-Peucker would choose others.
    assert {99, marked_close, trigger_at} <= set(keys)
    assert "here" in prog.names()
    kinds = [type(s).__name__ for s in prog.steps]
    assert kinds == ["Move", "Path_", "Gripper", "Path_"]
    assert prog.steps[2].action == "close"
    # The path before the gripper step ends at the waypoint where the fingers started to move.
    close_name = prog.names()[keys.index(marked_close)]
    assert prog.steps[1].points[-1] == close_name


def test_no_mark_before_anything_is_recorded_and_nothing_recorded_is_no_program(tmp_path):
    bus = Bus()
    said = []
    rec = teach.Recorder(bus.node, log=said.append)
    assert rec.mark() is None and "nothing recorded yet" in said[-1]
    with pytest.raises(teach.TeachError, match="0 samples"):
        rec.program()
    with pytest.raises(P.ProgramError, match="plain word"):
        rec.mark("two words")


def test_statuses_that_are_no_pose_are_refused_not_recorded():
    bus = Bus()
    rec = teach.Recorder(bus.node)
    lead_along(bus, HOME, [0.1, 0, 0, 0, 0, 0], 10)
    s = STATUS()
    s.utime, s.mode, s.state, s.num_joints = bus.utime + 10000, CMD.MODE_LEAD_THROUGH, STATUS.STATE_MOVING, 6
    s.joint_position = [math.nan] * 6
    s.joint_velocity = s.joint_reference = s.joint_torque = [0.0] * 6
    s.tcp_pose = lcmtypes.pose_t()
    s.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
    s.safety_text = s.rejection = s.stream_rejection = ""
    bus.publish("CONTROLLER_STATUS", s)
    bus.status(HOME, utime=bus.utime - 5000)   # older than the last sample: a replay
    assert rec.samples == 10 and rec.refused == 1


GOOD_SCRIPT = """name: demo
scene: empty_cell
script:
  - {rest: 0.5}
  - {force: [0, 5, 0], duration: 0.6}
  - {mark: corner}
  - {torque: [0, 0, 1], duration: 1}
  - {gripper: close}
"""


def test_the_operator_script_reads_strictly(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(GOOD_SCRIPT)
    s = teach.load_script(path)
    assert [type(e).__name__ for e in s.entries] == ["Rest", "Push", "Mark", "Push", "Toggle"]
    assert s.entries[1].force == (0.0, 5.0, 0.0) and s.entries[1].torque == (0.0, 0.0, 0.0)
    assert s.entries[3].torque == (0.0, 0.0, 1.0) and s.duration == pytest.approx(2.1)
    assert s.uses_gripper
    bad = {
        "  - {force: [0, 5, 0], duration: 0.6}": [
            ("  - {force: [0, 5], duration: 0.6}", ":5: ", "3 numbers"),
            ("  - {force: [0, 5, 0]}", ":5: ", "duration': missing"),
            ("  - {force: [0, 50, 0], duration: 1}", ":5: ", "more than an operator's push"),
            ("  - {force: [0, .nan, 0], duration: 1}", ":5: ", "finite"),
            ("  - {force: [0, 5, 0], duration: -1}", ":5: ", "must lie in"),
            ("  - {force: [0, 5, 0], rest: 1}", ":5: ", "an entry is one of"),
            ("  - {force: [0, 5, 0], duration: 1, speed: 2}", ":5: ", "unknown field"),
        ],
        "  - {mark: corner}": [("  - {mark: rest}\n  - {mark: rest}", ":7: ", "marked twice"),
                               ("  - {mark: a b}", ":6: ", "plain word")],
        "  - {gripper: close}": [("  - {gripper: shut}", ":8: ", "must be one of open, close")],
        "scene: empty_cell": [("scene: empty_cell\nspeed: 3", ":3: ", "unknown field")],
    }
    for old, cases in bad.items():
        for new, line, words in cases:
            path.write_text(GOOD_SCRIPT.replace(old, new))
            with pytest.raises(teach.TeachError) as info:
                teach.load_script(path)
            assert str(info.value).startswith(f"{path}{line}") and words in str(info.value), (new, str(info.value))
    path.write_text("script:\n  - {rest: 1}\n")
    with pytest.raises(teach.TeachError, match="never pushes"):
        teach.load_script(path)
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(teach.TeachError, match="not UTF-8"):
        teach.load_script(path)


def test_the_shipped_script_reads():
    s = teach.load_script(teach.SCRIPTS / "teach_square.yaml")
    assert s.scene == "empty_cell" and s.uses_gripper and 5.0 < s.duration < 15.0


def test_a_recording_file_that_is_not_one_is_refused(tmp_path):
    path = tmp_path / "r.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(teach.TeachError, match=":1: not a recording"):
        teach.load_recording(path)
    path.write_text(",".join(teach.RECORDING_COLUMNS) + "\n" + ",".join(["1"] * 13) + "\n")
    with pytest.raises(teach.TeachError, match=":2: needs 14"):
        teach.load_recording(path)


def test_a_cell_that_fails_during_the_script_still_leaves_what_was_recorded(tmp_path, monkeypatch):
    from workcell.cell import CellError
    bus = Bus()

    class Controller:
        def wait_ready(self):
            lead_along(bus, HOME, [0.2, 0.1, 0, 0, 0, 0], 200)   # the arm led, then ...

        def wait_sim(self, seconds):
            raise CellError("process 'rt_controller' exited with code -9")   # ... the controller dies

    class Cell:
        node, controller, gripper = bus.node, Controller(), None

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(teach, "teaching_cell", lambda scene, workdir: Cell())
    script = tmp_path / "s.yaml"
    script.write_text("script:\n  - {force: [0, 5, 0], duration: 1}\n")
    out = tmp_path / "taught.yaml"
    with pytest.raises(teach.TeachError, match="exited with code -9"):
        teach.record_script(script, out, tmp_path / "work", log=lambda text: None)
    prog = P.load(out, robot=ROBOT)
    assert len(prog.waypoints) >= 2
    t, _, _, joints = teach.load_recording(teach.recording_path(out))
    assert len(t) == 200 and np.allclose(joints[-1], HOME + [0.2, 0.1, 0, 0, 0, 0])
