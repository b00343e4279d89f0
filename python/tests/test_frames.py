"""Tests of workcell.frames: the FRAMES rules (the same as lcmtypes/include/workcell/frame_tree.hpp),
calibration files and their errors, and the calibration node on a private LCM URL."""
import random
import subprocess
import sys
import time

import lcm
import numpy as np
import pytest

import workcell
from workcell import frames, lcmtypes, scene
from workcell.config import ConfigError
from workcell.geometry import rpy_matrix


def pose(x, y, z, roll=0.0, pitch=0.0, yaw=0.0):
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(roll, pitch, yaw)
    T[:3, 3] = (x, y, z)
    return T


BASE = pose(0.1, -0.2, 0.05, yaw=0.3)
CAMERA = pose(0.75, 0.0, 1.0, 2.9, 0.2, -0.4)
TOOL = pose(0.1657, 0.0, 0.0, pitch=np.pi / 2)


def tree_of(transforms):
    return frames.FrameTree.from_message(lcmtypes.decode(frames.frame_list(transforms, "t").encode(),
                                                         workcell.frame_list_t))


def test_lookups_chain_through_the_common_root():
    tree = tree_of([("world", "base_link", BASE), ("world", "stereo_depth_optical", CAMERA),
                    ("flange", "tcp", TOOL)])
    assert np.allclose(tree.lookup("base_link", "stereo_depth_optical"), np.linalg.inv(BASE) @ CAMERA)
    assert np.allclose(tree.lookup("stereo_depth_optical", "base_link"), np.linalg.inv(CAMERA) @ BASE)
    assert np.allclose(tree.lookup("world", "world"), np.eye(4))
    with pytest.raises(frames.FrameError, match="does not connect 'base_link' .* and 'tcp'"):
        tree.lookup("base_link", "tcp")
    with pytest.raises(frames.FrameError, match="no frame 'kinect_depth_optical'"):
        tree.lookup("base_link", "kinect_depth_optical")


@pytest.mark.parametrize("break_it, reason", [
    (lambda m: setattr(m.frames[1].pose, "orientation", [1.01 * q for q in m.frames[1].pose.orientation]),
     r"entry 1 \(world -> cam\): a quaternion that is not unit \(\|q\| = 1.01\)"),
    (lambda m: setattr(m.frames[0].pose, "orientation", [float("nan"), 0.0, 0.0, 0.0]),
     "entry 0 .*: a quaternion that is not finite"),
    (lambda m: setattr(m.frames[0].pose, "position", [0.0, float("inf"), 0.0]),
     "a position that is not finite"),
    (lambda m: setattr(m.frames[1], "child", ""), "an empty frame name"),
    (lambda m: setattr(m.frames[1], "child", "base_link"), "a second parent for 'base_link'"),
    (lambda m: setattr(m.frames[0], "parent", "base_link"), "a frame placed in itself"),
    (lambda m: (setattr(m.frames[0], "parent", "cam"), setattr(m.frames[1], "parent", "base_link")),
     "form a loop"),
])
def test_a_malformed_list_is_refused_whole(break_it, reason):
    msg = frames.frame_list([("world", "base_link", BASE), ("world", "cam", CAMERA)], "t")
    break_it(msg)
    with pytest.raises(frames.FrameError, match=reason):
        frames.FrameTree.from_message(msg)


def test_pose_messages_round_trip_with_unit_quaternions():
    msg = frames.pose_message(CAMERA)
    assert abs(np.linalg.norm(msg.orientation) - 1.0) < 1e-12 and msg.orientation[0] >= 0
    assert np.allclose(frames.pose_matrix(msg), CAMERA, atol=1e-12)


def test_calibration_file_from_a_scene_gives_the_scene_cameras(tmp_path):
    out = tmp_path / "cell.yaml"
    done = subprocess.run([sys.executable, "-m", "workcell.frames", "--from-scene", "kinect_obstacles",
                           "-o", str(out)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    tree = tree_of(frames.load_calibration(out))
    expected = scene.load("kinect_obstacles").camera_pose("KINECT")
    for frame in frames.optical_frames("KINECT"):
        assert np.allclose(tree.lookup("base_link", frame), expected, atol=1e-9)


def test_a_camera_entry_gives_both_optical_frames_and_look_at_follows_the_scenes(tmp_path):
    path = tmp_path / "cell.yaml"
    path.write_text("frames:\n"
                    "  - {parent: world, child: base_link, pose: {position: [0, 0, 0], rpy_deg: [0, 0, 90]}}\n"
                    "  - camera: KINECT\n    parent: world\n"
                    "    pose: {position: [1.9, -0.9, 1.1], look_at: [0.35, 0.0, 0.35]}\n")
    transforms = frames.load_calibration(path)
    assert [(p, c) for p, c, _ in transforms] == [("world", "base_link"), ("world", "kinect_rgb_optical"),
                                                  ("world", "kinect_depth_optical")]
    assert np.allclose(transforms[2][2], scene.load("kinect_obstacles").camera("KINECT").pose)
    # base_link turned by +90 deg about z: the camera at world (1.9, -0.9) is at (-0.9, -1.9) in it.
    assert np.allclose(tree_of(transforms).lookup("base_link", "kinect_depth_optical")[:3, 3], [-0.9, -1.9, 1.1])


@pytest.mark.parametrize("text, problem", [
    ("frames:\n  - {parent: world, child: a, pose: {position: [1, 2], rpy: [0, 0, 0]}}\n", "frames[0].pose.position"),
    ("frames:\n  - {parent: world, child: a, pose: {position: [1, 2, 3]}}\n", "give one orientation"),
    ("frames:\n  - {parent: world, child: a, pose: {position: [1, 2, 3], quaternion: [0, 0, 0, 0]}}\n",
     "field 'frames[0].pose.quaternion': is zero"),
    ("frames:\n  - {parent: world, child: a, pose: {position: [1, 2, 3], rpy: [0, 0, 0], look_at: [0, 0, 0]}}\n",
     "one orientation"),
    ("frames:\n  - {parent: world, child: a, pose: {positon: [1, 2, 3], rpy: [0, 0, 0]}}\n",
     "field 'frames[0].pose.position': missing"),
    ("frames:\n  - {parent: world, child: a, pose: {position: [1, 2, 3], look_at: [0, 0, 0], upp: [0, 1, 0]}}\n",
     "field 'frames[0].pose.upp': unknown field"),
    ("frames:\n  - {parent: world, child: a, colour: red, pose: {position: [1, 2, 3], rpy: [0, 0, 0]}}\n",
     "field 'frames[0].colour': unknown field"),
    ("frames:\n  - {parent: world, child: a, camera: KINECT, pose: {position: [1, 2, 3], rpy: [0, 0, 0]}}\n",
     "camera or child"),
    ("frames:\n  - {parent: world, child: a, pose: {position: [1, 2, 3], rpy: [0, 0, 0]}}\n"
     "  - {parent: base_link, child: a, pose: {position: [1, 2, 3], rpy: [0, 0, 0]}}\n", "second parent for 'a'"),
    ("frames:\n  - {parent: world, child: a, pose: {position: [0, 0, 1], look_at: [0, 0, 0]}}\n", "parallel"),
    ("frames: [\n", "cell.yaml"),
])
def test_bad_calibration_files_name_the_problem(tmp_path, text, problem):
    path = tmp_path / "cell.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=problem.replace("[", r"\[").replace("]", r"\]")):
        frames.load_calibration(path)


def test_the_calibration_node_publishes_at_start_and_every_second(tmp_path):
    path = tmp_path / "cell.yaml"
    path.write_text(frames.calibration_text([("world", "base_link", BASE),
                                             ("world", "stereo_depth_optical", CAMERA)]))
    url = "udpm://239.255.76.67:%d?ttl=0" % random.randint(20000, 60000)
    bus = lcm.LCM(url)
    got = []
    bus.subscribe("FRAMES", lambda ch, data: got.append(lcmtypes.decode(data, workcell.frame_list_t)))
    node = subprocess.Popen([sys.executable, "-m", "workcell.frames", "--calibration", str(path),
                             "--lcm-url", url, "--duration", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while len(got) < 2 and time.monotonic() < deadline and node.poll() is None:
            bus.handle_timeout(100)
    finally:
        node.terminate()
        output = node.communicate(timeout=20)[0]
    assert len(got) >= 2, output
    assert [m.seq for m in got[:2]] == [0, 1] and got[0].source == "calibration:%s" % path
    assert np.allclose(frames.FrameTree.from_message(got[1]).lookup("base_link", "stereo_depth_optical"),
                       np.linalg.inv(BASE) @ CAMERA, atol=1e-9)


def test_the_calibration_node_refuses_a_bad_file(tmp_path):
    path = tmp_path / "cell.yaml"
    path.write_text("frames:\n  - {parent: world, child: a, pose: {position: [0, 0, 0], rpy: [0, 0, 0]}, up: 1}\n")
    done = subprocess.run([sys.executable, "-m", "workcell.frames", "--calibration", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "cell.yaml:2: field 'frames[0].up'" in done.stderr
    assert "Traceback" not in done.stderr
