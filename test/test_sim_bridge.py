"""sim_bridge as a process on LCM, driven by a minimal master in lockstep: deterministic runs,
the amplifier's watchdog, bad and foreign packets, clean shutdown. Each test has its own LCM port,
so tests cannot hear each other."""
import os
import re
import signal
import subprocess
import time

import lcm
import pytest

from workcell.bus import private_url
from workcell import lcmtypes, paths

BINARY = str(paths.binary_path("sim_bridge"))
SCENES = os.path.join(os.path.dirname(__file__), "..", "sim_bridge", "scenes")


def url():
    return private_url()


def start(lcm_url, *args):
    return subprocess.Popen([BINARY, "--lcm-url", lcm_url, *args], stderr=subprocess.PIPE, text=True)


class Master:
    """Answers each DSA_STATUS with a command, as rt_controller will; records what it hears."""

    def __init__(self, lcm_url, torque=0.0, servo_on=True, session=0x5E5510A):
        self.bus = lcm.LCM(lcm_url)
        self.session = session  # the amplifier obeys the session it armed to, never 0
        self.torque, self.servo_on = torque, servo_on
        self.silent = False
        self.statuses, self.raw = [], []
        self.bus.subscribe("DSA_STATUS", self._on_status)

    def command(self, status_seq):
        c = lcmtypes.dsa_command_t()
        c.status_seq, c.seq, c.num_axes = status_seq, status_seq, 6
        c.session = self.session
        c.mode = lcmtypes.dsa_command_t.MODE_TORQUE
        c.motor_torque = [self.torque] * 6
        c.motor_current = [0.0] * 6
        c.servo_on = self.servo_on
        c.brake_release = [False] * 6
        # Where the encoders read: this master commands torques, not a motion to follow.
        c.motor_position_reference = list(self.statuses[-1].motor_position) if self.statuses else [0.0] * 6
        return c

    def _on_status(self, _, data):
        status = lcmtypes.decode(data, lcmtypes.dsa_status_t)
        self.statuses.append(status)
        self.raw.append(bytes(data))
        if not self.silent:
            self.bus.publish("DSA_COMMAND", self.command(status.seq).encode())

    def run_until(self, predicate, timeout=30.0):
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            self.bus.handle_timeout(50)
        return predicate()


def finish(proc):
    _, err = proc.communicate(timeout=30)
    return proc.returncode, err


@pytest.mark.skipif(not os.path.exists(BINARY), reason="sim_bridge not built")
def test_lockstep_runs_are_bit_identical():
    runs = []
    for _ in range(2):
        u = url()
        master = Master(u, torque=0.0)
        proc = start(u, "--scene", os.path.join(SCENES, "empty_cell.yaml"), "--mode", "lockstep",
                     "--duration", "0.5", "--seed", "3", "--lockstep-timeout-ms", "2000")
        master.run_until(lambda: proc.poll() is not None, timeout=60)
        rc, err = finish(proc)
        assert rc == 0, err
        assert "ticks without a command 0" in err, err
        runs.append([_without_boot_id(raw) for raw in master.raw])
    assert len(runs[0]) == 501 and runs[0] == runs[1]


def _without_boot_id(raw):
    """A DSA_STATUS with its boot_id zeroed: random at every power-up, by design not repeatable."""
    status = lcmtypes.decode(raw, lcmtypes.dsa_status_t)
    status.boot_id = 0
    return status.encode()


@pytest.mark.skipif(not os.path.exists(BINARY), reason="sim_bridge not built")
def test_watchdog_trips_when_the_master_stops_and_bad_packets_are_counted():
    u = url()
    master = Master(u)
    proc = start(u, "--scene", os.path.join(SCENES, "empty_cell.yaml"), "--mode", "lockstep",
                 "--lockstep-timeout-ms", "20")
    try:
        assert master.run_until(lambda: len(master.statuses) > 50)
        assert master.statuses[-1].servo_state == lcmtypes.dsa_status_t.SERVO_ON
        # Garbage and a foreign type on the command channel: dropped, counted, not fatal.
        master.bus.publish("DSA_COMMAND", b"\x01\x02\x03")
        master.bus.publish("DSA_COMMAND", lcmtypes.wrench_t().encode())
        # A command claiming 2^28 axes: lcm-gen's decoder overflowed the array's byte count on it
        # and read beyond the packet (SIGSEGV); refused before anything is sized from the count.
        hostile = bytearray(master.command(0).encode())
        num_axes_at = 8 + 4 * 8                   # fingerprint, utime, seq, status_seq, session
        hostile[num_axes_at:num_axes_at + 4] = (1 << 28).to_bytes(4, "big")
        master.bus.publish("DSA_COMMAND", bytes(hostile))
        master.silent = True
        alarm = lcmtypes.dsa_status_t.ALARM_WATCHDOG
        assert master.run_until(lambda: master.statuses[-1].alarm & alarm, timeout=20)
        tripped = master.statuses[-1]
        assert tripped.servo_state == lcmtypes.dsa_status_t.SERVO_ALARM
        assert not any(tripped.brake_released)
        assert tripped.refused_commands == 3  # the amplifier counts what the process could not decode
        assert proc.poll() is None  # still running
    finally:
        proc.send_signal(signal.SIGTERM)
        rc, err = finish(proc)
    assert rc == 0, err
    assert "rejected 3 packets on DSA_COMMAND" in err, err


@pytest.mark.skipif(not os.path.exists(BINARY), reason="sim_bridge not built")
def test_foreign_session_stream_is_ignored_and_counted():
    """The issue's attack: while a master commands the amplifier, a second publisher streams 0.5 s
    of 1 N.m on motor 1 with the brakes released (one command per cycle, answering the current
    status, before or after the master's). None of it is applied; all of it is counted."""
    u = url()
    master = Master(u)
    stranger = lcm.LCM(u)
    sent = []

    def foreign(status_seq):
        c = master.command(status_seq)
        c.session = 0x0BAD
        c.motor_torque = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        c.brake_release = [True] * 6
        stranger.publish("DSA_COMMAND", c.encode())
        sent.append(status_seq)

    proc = start(u, "--scene", os.path.join(SCENES, "empty_cell.yaml"), "--mode", "lockstep",
                 "--lockstep-timeout-ms", "2000")
    try:
        assert master.run_until(lambda: len(master.statuses) > 50)
        armed = master.statuses[-1]
        assert armed.servo_state == lcmtypes.dsa_status_t.SERVO_ON and armed.armed_session == master.session
        start_at = len(master.statuses)
        while len(sent) < 500:
            seq = master.statuses[-1].seq
            if len(sent) % 2:
                foreign(seq)
            master.bus.publish("DSA_COMMAND", master.command(seq).encode())
            if len(sent) % 2 == 0:
                foreign(seq)
            master.silent = True  # this loop answers the statuses itself
            assert master.run_until(lambda: master.statuses[-1].seq > seq, timeout=5)
        assert master.run_until(lambda: master.statuses[-1].foreign_commands >= 500, timeout=5)
        during = master.statuses[start_at:]
        assert all(t == 0.0 for s in during for t in s.motor_torque_applied)
        assert not any(b for s in during for b in s.brake_released)
        assert all(s.servo_state == lcmtypes.dsa_status_t.SERVO_ON and s.alarm == 0 for s in during)
        last = master.statuses[-1]
        assert last.foreign_commands == 500 and last.armed_session == master.session
        assert last.missed_commands == 0 and last.refused_commands == 0
        assert abs(last.motor_position[0] - armed.motor_position[0]) < 1e-6
    finally:
        proc.send_signal(signal.SIGTERM)
        rc, err = finish(proc)
    assert rc == 0, err


@pytest.mark.skipif(not os.path.exists(BINARY), reason="sim_bridge not built")
def test_nan_command_raises_bad_command_alarm():
    u = url()
    master = Master(u)
    proc = start(u, "--scene", os.path.join(SCENES, "empty_cell.yaml"), "--mode", "lockstep", "--duration", "0.2")
    master.torque = float("nan")
    master.run_until(lambda: proc.poll() is not None, timeout=30)
    rc, err = finish(proc)
    assert rc == 0, err
    last = master.statuses[-1]
    assert last.alarm & lcmtypes.dsa_status_t.ALARM_BAD_COMMAND
    assert "axis 1" in last.alarm_text
    assert all(t == 0.0 for t in last.motor_torque_applied)


@pytest.mark.skipif(not os.path.exists(BINARY), reason="sim_bridge not built")
def test_bad_scene_and_arguments_are_reported(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nrobot:\n  initial_joints: [0, 0, 0]\n")
    out = subprocess.run([BINARY, "--scene", str(bad)], capture_output=True, text=True, timeout=30)
    assert out.returncode == 1
    assert "bad.yaml:" in out.stderr and "initial_joints" in out.stderr
    out = subprocess.run([BINARY, "--scene", str(bad), "--mode", "fast"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 2 and "--mode" in out.stderr


def test_max_speed_paces_free_running_time_and_is_checked():
    # A bound, not a timing: 0.5 simulated seconds at no more than 1x real time take >= 0.5 s.
    scene = os.path.join(SCENES, "empty_cell.yaml")
    start_time = time.monotonic()
    out = subprocess.run([BINARY, "--scene", scene, "--mode", "freerun", "--max-speed", "1", "--duration", "0.5",
                          "--lcm-url", url()], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert time.monotonic() - start_time >= 0.5
    assert "stopped after 500 ticks" in out.stderr
    out = subprocess.run([BINARY, "--scene", scene, "--max-speed", "-1"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 2 and "--max-speed" in out.stderr


@pytest.mark.skipif(not os.path.exists(BINARY), reason="sim_bridge not built")
def test_kinect_frames_arrive_decodable_and_in_sequence():
    import cv2
    import numpy as np

    from workcell.bus import with_receive_buffer
    from workcell.doctor import RECOMMENDED_RMEM

    u = url()
    # A receiver of images asks for a buffer that holds a whole frame set, as the doctor advises:
    # a 1.15 MB point cloud does not fit the default 212 kB, and a loaded host then loses them all.
    bus = lcm.LCM(with_receive_buffer(u, RECOMMENDED_RMEM // 2))
    got = {"KINECT_RGB": [], "KINECT_DEPTH": [], "KINECT_POINTS": []}
    types = {"KINECT_RGB": lcmtypes.image_t, "KINECT_DEPTH": lcmtypes.depth_image_t, "KINECT_POINTS": lcmtypes.point_cloud_t}
    for channel in got:
        bus.subscribe(channel, lambda ch, data: got[ch].append(lcmtypes.decode(data, types[ch])))
    # Free-running at no more than real time: the receiver keeps up, and how many frames there are is
    # fixed by simulated time (at t = 0, then 30 Hz for 1 s), whatever the host's load.
    proc = start(u, "--scene", os.path.join(SCENES, "kinect_obstacles.yaml"), "--mode", "freerun",
                 "--max-speed", "1", "--duration", "1.0")
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        bus.handle_timeout(20)
    while bus.handle_timeout(100):
        pass
    rc, err = finish(proc)
    assert rc == 0, err
    rgb, depth, points = got["KINECT_RGB"], got["KINECT_DEPTH"], got["KINECT_POINTS"]
    sent = int(re.search(r"camera KINECT: (\d+) frames", err).group(1))
    assert sent == 31, err
    assert [m.seq for m in rgb] == list(range(sent)), err   # every frame, in order: none lost
    assert [m.utime for m in depth] == [m.utime for m in rgb]
    image = cv2.imdecode(np.frombuffer(bytes(rgb[-1].data), np.uint8), cv2.IMREAD_COLOR)
    assert rgb[-1].encoding == "jpeg" and image.shape == (rgb[-1].height, rgb[-1].width, 3)
    d = depth[-1]
    assert d.encoding == "png"
    mm = cv2.imdecode(np.frombuffer(bytes(d.data), np.uint8), cv2.IMREAD_UNCHANGED)
    assert mm.dtype == np.uint16 and mm.shape == (d.height, d.width)
    valid = mm[mm > 0]
    assert valid.size > 0.3 * mm.size and 500 < np.median(valid) < 4000  # table and objects; beyond it, no reading
    assert points, f"no point cloud arrived of {len(rgb)} frames"
    cloud = np.array(points[-1].xyz)
    assert points[-1].frame == "base_link" and cloud.shape[1] == 3
    assert np.percentile(cloud[:, 2], 50) < 0.5  # mostly the table top and what stands on it


def collect(lcm_url, channels, proc, timeout=60):
    """Decoded messages of `channels` until the process ends."""
    bus = lcm.LCM(lcm_url)
    got = {ch: [] for ch in channels}
    for ch in channels:
        bus.subscribe(ch, lambda channel, data: got[channel].append(lcmtypes.decode(data)))
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        bus.handle_timeout(20)
    while bus.handle_timeout(100):
        pass
    return got


@pytest.mark.skipif(not os.path.exists(BINARY), reason="sim_bridge not built")
def test_frames_place_the_base_cameras_and_tool(tmp_path):
    """FRAMES from the scene (here with the robot's base turned), complete in every list, at start
    and then every second of simulated time: what perception needs, from the bus."""
    import numpy as np

    from workcell import frames, scene

    variant = scene.Variant(os.path.join(SCENES, "kinect_obstacles.yaml"))
    variant.data["robot"]["base_pose"] = {"position": [0.0, 0.0, 0.0], "rpy_deg": [0, 0, 90]}
    path = variant.write(tmp_path / "turned.yaml")
    truth = scene.load(path)
    u = url()
    proc = start(u, "--scene", str(path), "--mode", "freerun", "--duration", "2.5")
    got = collect(u, ["FRAMES"], proc)
    rc, err = finish(proc)
    assert rc == 0, err
    lists = got["FRAMES"]
    assert len(lists) >= 3 and [m.seq for m in lists] == list(range(len(lists)))
    assert lists[0].utime == 0 and lists[0].source == "sim_bridge:" + truth.name
    for msg in lists:
        tree = frames.FrameTree.from_message(msg)
        assert np.allclose(tree.lookup("world", "base_link"), truth.robot.base_pose, atol=1e-12)
        for frame in frames.optical_frames("KINECT"):
            assert np.allclose(tree.lookup("base_link", frame), truth.camera_pose("KINECT"), atol=1e-12)
        # The tool's frames on the flange, from the URDF: the sensor 15.7 mm out, the TCP 165.7 mm.
        assert np.allclose(tree.lookup("flange", "ft_sensor")[:3, 3], [0.0157, 0, 0], atol=1e-12)
        assert np.allclose(tree.lookup("flange", "tcp")[:3, 3], [0.1657, 0, 0], atol=1e-12)
        assert np.allclose(tree.lookup("ft_sensor", "tcp")[:3, 3], [0, 0, 0.15], atol=1e-12)


@pytest.mark.skipif(not os.path.exists(BINARY), reason="sim_bridge not built")
def test_sim_truth_carries_the_bodies_and_the_peg_hole():
    import numpy as np

    from workcell import frames, scene

    path = os.path.join(SCENES, "peg_hole.yaml")
    truth = scene.load(path)
    u = url()
    proc = start(u, "--scene", path, "--mode", "freerun", "--duration", "0.35")
    got = collect(u, ["SIM_TRUTH"], proc)
    rc, err = finish(proc)
    assert rc == 0, err
    msgs = got["SIM_TRUTH"]
    # Every 10 ms of simulated time (100 Hz), from the first tick.
    assert len(msgs) >= 30 and [m.utime for m in msgs] == [10000 * k for k in range(len(msgs))]
    assert [m.seq for m in msgs] == list(range(len(msgs)))
    last = msgs[-1]
    assert last.scene == "peg_hole" and last.frame == "world"
    assert [b.name for b in last.bodies] == [b.name for b in truth.bodies]
    for body, expected in zip(last.bodies, truth.bodies):
        assert not body.movable and np.allclose(frames.pose_matrix(body.pose), expected.pose, atol=1e-9)
    assert last.has_peg_hole
    assert np.allclose(frames.pose_matrix(last.hole_pose), truth.peg_hole.pose)
    assert (last.hole_diameter, last.hole_depth) == (truth.peg_hole.diameter, truth.peg_hole.depth)
    assert last.peg_diameter == truth.peg.diameter and last.peg_length == truth.peg.length
    assert np.allclose(last.peg_tip_in_tool, [0.0, 0.0, 0.065])
    # The peg fits: the thesis's H7/h7 fit, 0.030 mm of diametral play (0.015 mm a side).
    assert abs((last.hole_diameter - last.peg_diameter) - 0.000030) < 1e-12
    # The robot's true tool pose: the scene's start, the tcp pointing down at (0.45, 0, 0.135), as
    # far as the arm sagged on its gears meanwhile (under a millimetre); the peg touches nothing.
    T = frames.pose_matrix(last.tool_pose)
    assert last.has_robot and np.linalg.norm(T[:3, 3] - [0.45, 0.0, 0.135]) < 1e-3, T[:3, 3]
    assert T[2, 2] < -0.999
    assert last.deepest_tool_penetration == 0.0


@pytest.mark.skipif(not os.path.exists(BINARY), reason="sim_bridge not built")
def test_arguments_are_checked_and_named():
    scene = os.path.join(SCENES, "empty_cell.yaml")
    for args, text in [(["--scene", scene, "--seed", "abc"], "--seed 'abc': must be an integer"),
                       (["--scene", scene, "--duration", "-1"], "--duration '-1': must lie in"),
                       (["--scene", scene, "--lockstep-timeout-ms"], "--lockstep-timeout-ms needs a value"),
                       (["--scene", scene, "--start-utime", "1.5"], "whole number of microseconds"),
                       (["--mode", "freerun"], "--scene FILE is required"),
                       (["--scene", scene, "--bogus"], "unknown argument '--bogus'")]:
        out = subprocess.run([BINARY, *args], capture_output=True, text=True, timeout=30)
        assert out.returncode == 2 and text in out.stderr, (args, out.stderr)
