"""workcell.programming.program: the program file format — every kind of bad input is one
ProgramError naming file and line; what save() writes reads back as the same program."""
import math

import numpy as np
import pytest

from workcell import _core
from workcell.programming import program as P

ROBOT = _core.Robot()
HOME = [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]


def tcp_text(q):
    T = np.asarray(ROBOT.frame_pose(q))
    prog = P.Program("x")
    w = prog.add_waypoint("w", q, T)
    return (f"{{position: [{', '.join(repr(float(v)) for v in w.position)}], "
            f"orientation: [{', '.join(repr(float(v)) for v in w.quaternion)}]}}")


Q2 = [0.2, 0.1, -0.1, 0.0, -1.4, 0.3]
GOOD = f"""format: workcell-program/1
name: taught_path
waypoints:
  - name: p1
    joints: {HOME}
    tcp: {tcp_text(HOME)}
  - name: p2
    joints: {Q2}
    tcp: {tcp_text(Q2)}
steps:
  - move: p1
    speed: 0.5
  - path: [p2, p1]
    speed: 0.1
    blend: 0.01
  - gripper: open
  - gripper: close
    speed: 0.05
  - gripper: {{width: 0.04, force: 20}}
  - wait: 0.5
"""


def write(tmp_path, text, name="prog.yaml"):
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return path


def replace_line(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


def test_a_good_file_reads_as_what_it_says(tmp_path):
    prog = P.load(write(tmp_path, GOOD), robot=ROBOT)
    assert prog.name == "taught_path" and prog.names() == ["p1", "p2"]
    np.testing.assert_allclose(prog.waypoint("p2").joints, Q2)
    np.testing.assert_allclose(prog.waypoint("p2").tcp, ROBOT.frame_pose(Q2), atol=1e-9)
    assert [type(s) for s in prog.steps] == [P.Move, P.PathStep, P.Gripper, P.Gripper, P.Gripper, P.Wait]
    move, path, opened, closed, width, wait = prog.steps
    assert (move.target, move.speed, move.line) == ("p1", 0.5, 11)
    assert (path.points, path.speed, path.blend) == (["p2", "p1"], 0.1, 0.01)
    assert opened.command() == (P.GRIPPER_MAX_WIDTH, 0.0, P.GRIPPER_DEFAULT_SPEED)
    assert closed.command() == (0.0, P.GRIPPER_CLOSE_FORCE, 0.05)
    assert width.command() == (0.04, 20.0, P.GRIPPER_DEFAULT_SPEED)
    assert wait.seconds == 0.5


def test_save_then_load_is_the_same_program_and_the_same_text(tmp_path):
    prog = P.load(write(tmp_path, GOOD))
    out = P.save(prog, tmp_path / "again.yaml")
    again = P.load(out)
    assert again.steps == prog.steps and again.names() == prog.names()
    for a, b in zip(again.waypoints, prog.waypoints):
        np.testing.assert_allclose(a.tcp, b.tcp, atol=1e-9)
    # From then on exact: the saved values are what is read, and what is written again.
    assert P.dumps(again) == out.read_text()
    assert P.load(P.save(again, tmp_path / "again.yaml")) == again
    # No temporary file is left beside it.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again.yaml", "prog.yaml"]


def test_a_program_built_in_memory_round_trips(tmp_path):
    prog = P.Program("built")
    for i, q in enumerate([HOME, Q2]):
        prog.add_waypoint(prog.next_name(), q, ROBOT.frame_pose(q))
    prog.steps += [P.Move("p1"), P.PathStep(["p2"], blend=0.0), P.Wait(1.0), P.Gripper(width=0.01)]
    again = P.load(P.save(prog, tmp_path / "built.yaml"), robot=ROBOT)
    assert again.names() == ["p1", "p2"] and again.steps == prog.steps
    for a, b in zip(again.waypoints, prog.waypoints):
        np.testing.assert_allclose(a.tcp, b.tcp, atol=1e-8)
        np.testing.assert_allclose(a.joints, b.joints, atol=1e-9)


def test_the_saved_layout_is_readable_and_stable(tmp_path):
    text = P.dumps(P.load(write(tmp_path, GOOD)))
    lines = text.splitlines()
    assert lines[:3] == ["format: workcell-program/1", "name: taught_path", "waypoints:"]
    assert "- name: p1" in lines and "- path: [p2, p1]" in lines and "- gripper: {width: 0.04, force: 20.0}" in lines
    assert any(l.strip().startswith("joints: [") for l in lines)  # one waypoint's joints on one line


def test_add_waypoint_refuses_what_the_file_would_refuse():
    prog = P.Program("x")
    prog.add_waypoint("a", HOME, ROBOT.frame_pose(HOME))
    with pytest.raises(P.ProgramError, match="taken already"):
        prog.add_waypoint("a", HOME, ROBOT.frame_pose(HOME))
    with pytest.raises(P.ProgramError, match="plain word"):
        prog.add_waypoint("a b", HOME, ROBOT.frame_pose(HOME))
    with pytest.raises(P.ProgramError, match="6 finite numbers"):
        prog.add_waypoint("b", HOME[:5], ROBOT.frame_pose(HOME))
    with pytest.raises(P.ProgramError, match="6 finite numbers"):
        prog.add_waypoint("b", [math.nan] + HOME[1:], ROBOT.frame_pose(HOME))
    with pytest.raises(P.ProgramError, match="not a rotation"):
        prog.add_waypoint("b", HOME, np.diag([2.0, 1.0, 1.0, 1.0]))
    prog.steps.append(P.Move("nowhere"))
    with pytest.raises(P.ProgramError, match="'nowhere'"):
        P.dumps(prog)


# (what to change in GOOD, the line the error must name, words of the message)
Q1_TCP = tcp_text(HOME)
BAD = [
    ("unknown top-level key", ("name: taught_path", "name: taught_path\nauthor: me"), 3, "unknown field"),
    ("unknown waypoint key", ("  - name: p2\n", "  - name: p2\n    colour: red\n"), 8, "unknown field"),
    ("unknown step key", ("    blend: 0.01", "    blend: 0.01\n    blnd: 0.02"), 16, "unknown field"),
    ("repeated key", ("    speed: 0.5", "    speed: 0.5\n    speed: 0.6"), 13, "repeated key"),
    ("missing name", ("name: taught_path\n", ""), 1, "'name': missing"),
    ("missing joints", (f"    joints: {HOME}\n", ""), 4, "joints': missing"),
    ("missing orientation", (Q1_TCP, Q1_TCP.split(", orientation")[0] + "}"), 6, "orientation': missing"),
    ("wrong format", ("workcell-program/1", "workcell-program/2"), 1, "workcell-program/1"),
    ("joints wrong size", (f"joints: {HOME}", "joints: [0, 0, 0]"), 5, "6 numbers, got 3 entries"),
    ("joints wrong type", (f"joints: {HOME}", "joints: home"), 5, "6 numbers"),
    ("joint is text", (f"joints: {HOME}", "joints: [0, 0, a, 0, 0, 0]"), 5, "entry 2 must be a finite number"),
    ("NaN joint", (f"joints: {HOME}", "joints: [0, 0, .nan, 0, 0, 0]"), 5, "finite"),
    ("inf position", (Q1_TCP, Q1_TCP.replace("position: [", "position: [.inf, ", 1).replace(", 0.0", "", 1)), 6, "finite"),
    ("non-unit quaternion", (Q1_TCP, Q1_TCP.split("orientation")[0] + "orientation: [1, 1, 0, 0]}"), 6, "unit quaternion"),
    ("zero quaternion", (Q1_TCP, Q1_TCP.split("orientation")[0] + "orientation: [0, 0, 0, 0]}"), 6, "unit quaternion"),
    ("duplicate name", ("  - name: p2", "  - name: p1"), 7, "named twice (first at line 4)"),
    ("name not a word", ("  - name: p2", "  - name: p 2"), 7, "plain word"),
    ("unknown move target", ("  - move: p1", "  - move: p7"), 11, "'p7', which is not among the waypoints (p1, p2)"),
    ("unknown path point", ("path: [p2, p1]", "path: [p2, p9]"), 13, "'p9'"),
    ("empty path", ("path: [p2, p1]", "path: []"), 13, "list of waypoint names"),
    ("path point a number", ("path: [p2, p1]", "path: [p2, 3]"), 13, "must be a waypoint name"),
    ("move speed 0", ("    speed: 0.5", "    speed: 0"), 12, "(0, 1]"),
    ("move speed above 1", ("    speed: 0.5", "    speed: 1.5"), 12, "[0, 1]"),
    ("move speed text", ("    speed: 0.5", "    speed: fast"), 12, "must be a number"),
    ("path speed negative", ("    speed: 0.1", "    speed: -0.1"), 14, "must lie in"),
    ("blend negative", ("    blend: 0.01", "    blend: -0.01"), 15, "must lie in"),
    ("blend too long", ("    blend: 0.01", "    blend: 5"), 15, "must lie in"),
    ("blend on a move", ("    speed: 0.5", "    speed: 0.5\n    blend: 0.01"), 13, "unknown field"),
    ("two kinds in a step", ("  - wait: 0.5", "  - wait: 0.5\n    move: p1"), 20, "got move and wait"),
    ("no kind in a step", ("  - wait: 0.5", "  - pause: 0.5"), 20, "a step is one of"),
    ("bad gripper word", ("  - gripper: open", "  - gripper: ajar"), 16, "open, close"),
    ("gripper too wide", ("width: 0.04", "width: 0.5"), 19, "must lie in"),
    ("gripper force too weak", ("force: 20", "force: 5"), 19, "0 (positioning)"),
    ("gripper missing width", ("{width: 0.04, force: 20}", "{force: 20}"), 19, "width': missing"),
    ("negative wait", ("wait: 0.5", "wait: -1"), 20, "must lie in"),
    ("a step not a mapping", ("  - wait: 0.5", "  - 0.5"), 11, "must be a mapping"),
    ("a waypoint not a mapping", ("  - name: p2\n", "  - p2\n  - name: p3\n"), 4, "must be a mapping"),
    ("waypoints not a list", ("waypoints:\n", "waypoints: 3\nwp:\n"), 3, "must be a list"),
    ("truncated YAML", None, 7, "malformed YAML"),
]


@pytest.mark.parametrize("what, change, line, words", BAD, ids=[b[0] for b in BAD])
def test_every_kind_of_bad_file_is_one_error_naming_file_and_line(tmp_path, what, change, line, words):
    if change is None:  # cut in the middle of a flow mapping: what a killed editor leaves
        text = GOOD[:GOOD.index(Q1_TCP) + 20]
    else:
        text = replace_line(GOOD, *change)
    path = write(tmp_path, text)
    with pytest.raises(P.ProgramError) as info:
        P.load(path)
    message = str(info.value)
    assert message.startswith(f"{path}:{line}: "), message
    assert words in message, message
    assert "\n" not in message


def test_files_that_are_no_program_at_all(tmp_path):
    cases = {
        "not_utf8.yaml": (b"format: \xff\xfe\n", "not UTF-8"),
        "empty.yaml": (b"", "top level must be a mapping"),
        "list.yaml": (b"- 1\n- 2\n", "top level must be a mapping"),
        "scalar.yaml": (b"hello\n", "top level must be a mapping"),
    }
    for name, (data, words) in cases.items():
        path = write(tmp_path, data, name)
        with pytest.raises(P.ProgramError, match=words) as info:
            P.load(path)
        assert str(info.value).startswith(str(path)), info.value
    with pytest.raises(P.ProgramError, match="cannot read the file"):
        P.load(tmp_path / "missing.yaml")
    with pytest.raises(P.ProgramError, match="cannot read the file"):
        P.load(tmp_path)


def test_with_the_robot_joints_and_tcp_must_agree_and_lie_in_the_limits(tmp_path):
    moved = replace_line(GOOD, f"joints: {Q2}", f"joints: {[0.3] + Q2[1:]}")
    path = write(tmp_path, moved)
    P.load(path)  # without the robot: not checked
    with pytest.raises(P.ProgramError, match=r":7: waypoint 'p2': its tcp is .* mm"):
        P.load(path, robot=ROBOT)
    beyond = [float(ROBOT.model.upper_limits[0]) + 0.1] + HOME[1:]
    path = write(tmp_path, replace_line(GOOD, f"joints: {HOME}", f"joints: {beyond}"), "limits.yaml")
    with pytest.raises(P.ProgramError, match=r":4: waypoint 'p1': joint_1 = .* outside its limits"):
        P.load(path, robot=ROBOT)


def test_a_single_name_for_path_is_a_path_of_one_point(tmp_path):
    prog = P.load(write(tmp_path, replace_line(GOOD, "path: [p2, p1]", "path: p2")))
    assert prog.steps[1].points == ["p2"]
