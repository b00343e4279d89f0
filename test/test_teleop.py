"""Teleoperation end to end: the TELEOP_TARGET stream (workcell.cell.stream, the scripted operator of
workcell.programming.teleop) into rt_controller's MODE_STREAM against sim_bridge in lockstep,
paced at real time (--max-speed 1) so the operator's period is the controller's. Deadman hold,
stale stop, an unreachable target held at the nearest reachable pose and said, bad targets
refused with their reasons, waypoints recorded by the trigger and replayed through the program
executor, and the random stream of bench/bench_teleop.py at 300 targets."""
import math
import os
import sys

import numpy as np
import pytest

from workcell import lcmtypes, paths
from workcell.cell import LockstepCell
from workcell.cell.stream import TargetStream, pose_target
from workcell.programming import teleop

SIM = str(paths.binary_path("sim_bridge"))
CONTROLLER = str(paths.binary_path("rt_controller"))
pytestmark = pytest.mark.skipif(not (os.path.exists(SIM) and os.path.exists(CONTROLLER)), reason="not built")

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t

sys.path.insert(0, str(paths.ROOT / "bench"))
import bench_teleop  # noqa: E402


@pytest.fixture
def cell(tmp_path):
    overrides = {"scene_file": paths.scene("empty_cell"), "max_speed": 1, "lockstep_timeout_ms": 200}
    with LockstepCell(overrides=overrides, workdir=tmp_path, keep_statuses=True, name="teleop_test") as c:
        c.controller.wait_ready(settle=0.5)
        c.stream = TargetStream(c.node, c.controller)
        yield c


def offset(T, dx=0.0, dy=0.0, dz=0.0):
    T = T.copy()
    T[:3, 3] += [dx, dy, dz]
    return T


def play(cell, entries, period=0.01):
    """The script from now; the statuses it spanned."""
    first = len(cell.controller.statuses)
    teleop.ScriptedPoseSource(entries, period).play(cell.stream, cell.controller)
    return cell.controller.statuses[first:]


def enter(cell):
    T0 = cell.controller.tcp()
    cell.stream.send_pose(T0)
    cell.stream.enter()
    return T0


def tcp(s):
    return np.array(s.tcp_pose.position)


def within(cell, done, what, sim_seconds=5.0):
    """Wait for done(), bounded in the controller's time too: in a running cell that time goes on
    whether or not what is awaited comes, so a wait on progress alone would never end."""
    c = cell.controller
    end = c.utime + int(sim_seconds * 1e6)
    c.wait(lambda: done() or c.utime > end, what)
    assert done(), f"{what}: not within {sim_seconds:g} s of the controller's time"


def test_the_arm_follows_the_pose_while_the_deadman_is_held_and_holds_when_released(cell):
    T0 = enter(cell)
    A, B = offset(T0, dx=0.05), offset(T0, dx=0.05, dz=0.05)
    statuses = play(cell, [(0.0, A), (1.5, B, False), (2.5, B, False)])
    held = [s for s in statuses if s.utime * 1e-6 < statuses[0].utime * 1e-6 + 1.45]
    assert np.linalg.norm(tcp(held[-1]) - A[:3, 3]) < 1e-3, "the TCP did not reach the held target"
    released = [s for s in statuses if s.utime * 1e-6 > statuses[0].utime * 1e-6 + 1.55]
    moved = max(np.linalg.norm(tcp(s) - A[:3, 3]) for s in released)
    assert moved < 1e-3, f"the arm moved {moved * 1e3:.1f} mm towards a target with the deadman released"
    assert all(s.safety_limits & STATUS.LIMIT_DEADMAN for s in released[2:])
    assert all(s.state != STATUS.STATE_STOPPED for s in statuses)


def test_a_stream_that_goes_stale_stops_smoothly_and_says_so(cell):
    T0 = enter(cell)
    # A line at 0.1 m/s for 1 s, then silence.
    entries = [(k * 0.01, offset(T0, dy=0.001 * k)) for k in range(100)] + [(1.0, None), (1.6, None)]
    statuses = play(cell, entries)
    v = [np.linalg.norm(s.joint_velocity) for s in statuses]
    t = np.array([s.utime for s in statuses]) * 1e-6
    t -= t[0]
    assert max(v[:100]) > 0.05                                  # it moved ...
    assert max(v[-20:]) < 1e-3                                  # ... and stopped,
    after = [s for s, ts in zip(statuses, t) if ts > 1.0 + bench_teleop.STREAM_TIMEOUT + 0.02]
    assert after and all(s.safety_limits & STATUS.LIMIT_COMMAND_TIMEOUT for s in after)
    # smoothly: the TCP's speed falls within the Cartesian deceleration a stop may use
    speed = np.linalg.norm(np.diff([tcp(s) for s in statuses], axis=0), axis=1) / np.diff(t)
    assert np.max(np.abs(np.diff(speed)) / np.diff(t)[1:]) < 5.0
    assert all(s.state != STATUS.STATE_STOPPED for s in statuses)


def test_an_unreachable_target_is_held_at_the_nearest_reachable_pose_and_said(cell):
    T0 = enter(cell)
    far = T0.copy()
    far[:3, 3] = [0.95, 0.0, 1.3]       # inside the keep-in box, 1.3 m from the shoulder: out of reach
    statuses = play(cell, [(0.0, far), (3.0, far)])
    late = statuses[-50:]                                                    # the last 0.5 s
    assert all(s.safety_limits & STATUS.LIMIT_UNREACHABLE for s in late)
    assert all("out of reach" in s.safety_text for s in late), late[-1].safety_text
    drift = max(np.linalg.norm(tcp(s) - tcp(late[-1])) for s in late)
    assert drift < 1e-3, f"not holding: the TCP moved {drift * 1e3:.1f} mm in the last 0.5 s"
    gain = np.linalg.norm(T0[:3, 3] - far[:3, 3]) - np.linalg.norm(tcp(late[-1]) - far[:3, 3])
    assert gain > 0.1, f"it went only {gain * 1e3:.0f} mm towards the target"
    assert all(s.state != STATUS.STATE_STOPPED for s in statuses)
    # Back in reach: it follows again and the flag goes.
    back = play(cell, [(0.0, T0), (1.5, T0)])
    assert not back[-1].safety_limits & STATUS.LIMIT_UNREACHABLE
    assert np.linalg.norm(tcp(back[-1]) - T0[:3, 3]) < 1e-3


def test_a_nan_target_and_one_of_another_session_are_refused_with_their_reasons(cell):
    T0 = enter(cell)
    c = cell.controller
    refused0 = c.status.stream_refused
    nan = pose_target(T0)
    nan.pose.position = [math.nan, 0.0, 0.3]
    cell.stream.send(nan)
    within(cell, lambda: c.status.stream_refused == refused0 + 1, "the NaN target refused")
    assert "non-finite" in c.status.stream_rejection and f"seq {nan.seq}" in c.status.stream_rejection
    cell.stream.send(pose_target(offset(T0, dz=0.05)), session=c.session + 1)
    within(cell, lambda: c.status.stream_refused == refused0 + 2, "the foreign target refused")
    assert "session" in c.status.stream_rejection
    statuses = play(cell, [(0.0, T0), (0.5, T0)])     # neither moved the arm
    assert max(np.linalg.norm(tcp(s) - T0[:3, 3]) for s in statuses) < 1e-3
    assert c.status.stream_refused == refused0 + 2


def test_waypoints_recorded_by_the_trigger_replay_through_the_program(cell, tmp_path):
    from workcell.programming import program, run
    T0 = enter(cell)
    recorder = teleop.WaypointRecorder(cell.node, cell.controller)
    A, B, C = offset(T0, dx=0.05), offset(T0, dx=0.05, dy=0.06), offset(T0, dy=0.06, dz=-0.04)
    play(cell, [(0.0, A), (1.0, A, True, True), (1.3, B), (2.3, B, True, True), (2.6, C), (3.6, C, True, True),
                (4.2, C)])
    within(cell, lambda: not recorder.pending, "the last waypoint recorded")
    assert [w.name for w in recorder.waypoints] == ["p1", "p2", "p3"] and all(w.settled for w in recorder.waypoints)
    for w, T in zip(recorder.waypoints, (A, B, C)):
        assert np.linalg.norm(w.tcp[:3, 3] - T[:3, 3]) < 1e-3
    path = tmp_path / "teleop.yaml"
    program.save(teleop.teleop_program(recorder.waypoints, "teleop"), path)
    prog = program.load(path)
    # Replay from elsewhere: the arm first back to where it started.
    play(cell, [(0.0, T0), (1.0, T0)])
    cell.controller.command(CMD.MODE_HOLD)
    report = run.run_program(prog, cell.controller, log=None)
    assert report.ok, report.error
    reached = np.array([tcp(s) for s in cell.controller.statuses[-400:]])
    for w in prog.waypoints:
        assert np.min(np.linalg.norm(reached - w.position, axis=1)) < 2e-3, f"{w.name} not passed"
    assert np.linalg.norm(cell.controller.tcp_position() - C[:3, 3]) < 1e-3


def test_a_random_stream_of_300_targets_has_no_violation_no_contact_and_says_every_refusal(tmp_path):
    # Episodes six times as often as in the bench, so 300 targets hold one of each kind (seed 3).
    r = bench_teleop.random_stream(tmp_path, 300, seed=3, episodes=6.0)
    text = f"{r}"
    assert r.targets == 300 and sum(r.bad_sent.values()) > 5, text
    assert all(total > 0 for _, total in r.episodes.values()), r.episodes
    assert r.stops == 0, r.first_stop
    assert r.violations == 0, text
    assert r.contacts == 0, text
    assert r.refused_delta == sum(r.bad_sent.values()), text
    assert all(said for said, _ in r.reasons_said().values()), r.reasons
    assert all(s == t for s, t in r.episodes.values()), r.episodes


def test_the_keyboard_command_in_a_terminal_jogs_records_and_writes_the_program(cell, tmp_path):
    import pty
    import select
    import subprocess
    from workcell.programming import program
    out = tmp_path / "jogged.yaml"
    T0 = cell.controller.tcp()
    master, slave = pty.openpty()
    env = dict(os.environ, PYTHONPATH=str(paths.ROOT / "python"))
    proc = subprocess.Popen([sys.executable, "-m", "workcell.cli.teleop", "--keys", "--out", str(out), "--step", "10",
                             "--lcm-url", cell.url], stdin=slave, stdout=slave, stderr=slave, env=env)
    os.close(slave)
    text = []

    def drain():
        while select.select([master], [], [], 0)[0]:
            try:
                text.append(os.read(master, 4096).decode(errors="replace"))
            except OSError:        # the child closed the terminal
                break
        return "".join(text)

    c = cell.controller

    def until(done, what, sim_seconds=10.0):
        """A wait bounded in the controller's time too (the cell's clock runs on regardless)."""
        end = c.utime + int(sim_seconds * 1e6)
        c.wait(lambda: done() or c.utime > end or proc.poll() is not None, what)
        assert done(), f"{what}: not within {sim_seconds:g} s of the controller's time; the jog said: {drain()[-1500:]!r}"

    try:
        until(lambda: "space deadman" in drain(), "the jog's key help")
        os.write(master, b" wwww")                     # deadman on, 4 x 10 mm along +x
        until(lambda: (drain(), c.tcp_position()[0] > T0[0, 3] + 0.0395)[1], "the arm jogged 40 mm")
        os.write(master, b"p")
        until(lambda: "p1: joints" in drain(), "the waypoint recorded")
        os.write(master, b"q")
        until(lambda: (drain(), proc.poll() is not None)[1], "the jog's end")
        drain()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        os.close(master)
    output = "".join(text)
    assert proc.returncode == 0, output[-2000:]
    assert "1 waypoints written to" in output, output[-2000:]
    prog = program.load(out)
    assert prog.names() == ["p1"] and [type(s).__name__ for s in prog.steps] == ["Move"]
    assert np.linalg.norm(prog.waypoints[0].position - (T0[:3, 3] + [0.04, 0, 0])) < 1e-3
    # The jog ended with the deadman released and the controller told to hold.
    c.wait_sim(0.1)
    assert c.status.mode == CMD.MODE_HOLD
