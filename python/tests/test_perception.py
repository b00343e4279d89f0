"""Tests of workcell.perception: the camera model, the obstacle detector on frames of the real
emulator (sim_bridge, kinect_obstacles scene) and on synthetic frames, refusal of unusable
frames, and the perception node end to end with sim_bridge in real time, on private LCM URLs."""
import math
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import lcm
import numpy as np
import pytest

import workcell
from workcell import frames, lcmtypes, paths, scene
from workcell.node import Node
from workcell.perception import camera as cam
from workcell.perception.node import PAIRING_DEPTH, FramePairer, ObstaclePipeline, PerceptionNode
from workcell.perception.obstacles import DetectorConfig, ObstacleDetector

ROOT = Path(workcell.__file__).resolve().parents[2]
SIM_BRIDGE = paths.binary_path("sim_bridge")
SCENE = ROOT / "sim_bridge" / "scenes" / "kinect_obstacles.yaml"
# The scene's obstacles (sim_bridge/scenes/kinect_obstacles.yaml): centre, size, shape.
TRUTH = {"pink": (np.array([0.50, 0.25, 0.15]), np.array([0.10, 0.10, 0.30]), "box"),
         "black": (np.array([0.50, -0.25, 0.15]), np.array([0.10, 0.10, 0.30]), "cylinder")}
TOLERANCE = 0.01  # m: the bar for the centre and the size (docs/perception.md)

needs_sim_bridge = pytest.mark.skipif(not SIM_BRIDGE.exists(), reason="sim_bridge is not built")


def private_url():
    return "udpm://239.255.76.67:%d?ttl=0" % random.randint(20000, 60000)


def capture(scene, tmp_path, duration="0.2", channels=("KINECT_RGB", "KINECT_DEPTH", "OBSTACLES")):
    """Raw packets per channel of sim_bridge free-running `scene` (paced at real time so the
    receive buffer never overflows), without a controller."""
    url = private_url()
    lc = lcm.LCM(url)
    packets = {ch: [] for ch in channels}
    for ch in channels:
        lc.subscribe(ch, lambda channel, data: packets[channel].append(data))
    with open(tmp_path / "sim_bridge.out", "w") as out:
        sim = subprocess.Popen([str(SIM_BRIDGE), "--scene", str(scene), "--mode", "freerun",
                                "--max-speed", "1", "--duration", duration, "--lcm-url", url],
                               stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 30
        while sim.poll() is None and time.monotonic() < deadline:
            lc.handle_timeout(20)
        if sim.poll() is None:
            sim.kill()
        end = time.monotonic() + 0.3   # what is still in the socket
        while time.monotonic() < end:
            lc.handle_timeout(20)
    assert sim.returncode == 0, (tmp_path / "sim_bridge.out").read_text()
    return packets


def decoded_pairs(packets):
    rgb = [lcmtypes.decode(p, workcell.image_t) for p in packets["KINECT_RGB"]]
    depth = {m.utime: m for m in (lcmtypes.decode(p, workcell.depth_image_t)
                                  for p in packets["KINECT_DEPTH"])}
    return [(m, depth[m.utime]) for m in rgb if m.utime in depth]


@pytest.fixture(scope="module")
def scene_frames(tmp_path_factory):
    if not SIM_BRIDGE.exists():
        pytest.skip("sim_bridge is not built")
    packets = capture(SCENE, tmp_path_factory.mktemp("scene"))
    pairs = decoded_pairs(packets)
    assert len(pairs) >= 3, "sim_bridge sent %d complete frames in 0.2 s" % len(pairs)
    return packets, pairs


@pytest.fixture(scope="module")
def camera_pose():
    """The Kinect's optical frame in base_link: the scene's truth (sim_bridge's FRAMES carry the
    same, test_frames_of_the_emulator_place_the_kinect)."""
    return scene.load(SCENE).camera_pose("KINECT")


def detector_for(msg, pose, **config):
    return ObstacleDetector(cam.CameraModel(cam.Intrinsics.from_message(msg), pose),
                            DetectorConfig(**config))


def assert_matches_scene(detections, tolerance=TOLERANCE):
    by_colour = {d.colour: d for d in detections}
    assert sorted(by_colour) == ["black", "pink"], [d.id for d in detections]
    for colour, (centre, size, shape) in TRUTH.items():
        d = by_colour[colour]
        assert d.shape == shape and not d.partial, colour
        error = d.centre - centre
        assert np.hypot(*error[:2]) <= tolerance, (colour, error)
        assert abs(error[2]) <= tolerance, (colour, error)
        assert np.all(np.abs(d.size - size) <= tolerance), (colour, d.size)


# ---- the camera model ----------------------------------------------------------------------------

def test_look_at_follows_the_scene_convention():
    pose = cam.look_at([1.9, -0.9, 1.1], [0.35, 0.0, 0.35])
    x, y, z = pose[:3, 0], pose[:3, 1], pose[:3, 2]
    forward = np.array([0.35 - 1.9, 0.9, 0.35 - 1.1])
    assert np.allclose(z, forward / np.linalg.norm(forward))
    assert abs(x[2]) < 1e-12 and y[2] < 0   # image right is horizontal, image down points down
    assert np.allclose(np.cross(x, y), z) and np.allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3))
    with pytest.raises(ValueError, match="parallel"):
        cam.look_at([0, 0, 1], [0, 0, 0])


def test_project_and_back_project_round_trip(camera_pose):
    k = cam.Intrinsics(320, 240, 294.68, 294.68, 159.5, 119.5)
    model = cam.CameraModel(k, camera_pose)
    rng = np.random.default_rng(7)
    points = rng.uniform([0.0, -0.6, 0.0], [0.9, 0.6, 0.6], size=(200, 3))
    u, v, z = model.project(points)
    assert np.all(z > 0)
    assert np.allclose(model.back_project(u, v, z), points, atol=1e-12)
    # The optical axis goes through the principal point.
    u0, v0, _ = model.project(camera_pose[:3, 3] + 2.0 * camera_pose[:3, 2])
    assert np.allclose([u0, v0], [k.cx, k.cy])


def test_camera_model_agrees_with_the_emulator(scene_frames, camera_pose):
    """The pink box's top centre lands on a pink pixel whose depth reading is the point's z in
    the optical frame: sim_bridge's look_at, pixel centres and depth convention, reproduced."""
    _, pairs = scene_frames
    rgb_msg, depth_msg = pairs[-1]
    model = cam.CameraModel(cam.Intrinsics.from_message(depth_msg), camera_pose)
    rgb, depth = cam.decode_rgb(rgb_msg), cam.decode_depth(depth_msg)
    readings = []
    for point in ([0.50, 0.25, 0.299], [0.53, 0.22, 0.15], [0.47, 0.23, 0.299]):
        u, v, z = model.project(np.array(point))
        col, row = int(round(float(u))), int(round(float(v)))
        r, g, b = rgb[row, col].astype(int)
        assert r > g + 40 and b > g, (point, rgb[row, col])     # pink
        readings.append(depth[row, col] * 1e-3 - float(z))
    assert np.median(np.abs(readings)) < 0.02, readings        # noise ~8 mm at 2 m


def test_frames_of_the_emulator_place_the_kinect(tmp_path, camera_pose):
    """The camera pose perception uses comes from sim_bridge's FRAMES: the same pose the scene
    renders from (both optical frames: the images are registered)."""
    if not SIM_BRIDGE.exists():
        pytest.skip("sim_bridge is not built")
    packets = capture(SCENE, tmp_path, duration="0.05", channels=("FRAMES",))
    assert packets["FRAMES"], "no FRAMES in 50 ms"
    tree = frames.FrameTree.from_message(lcmtypes.decode(packets["FRAMES"][0], workcell.frame_list_t))
    for frame in frames.optical_frames("KINECT"):
        assert np.allclose(tree.lookup("base_link", frame), camera_pose, atol=1e-9)


# ---- the detector on the emulator's frames -------------------------------------------------------

def test_detector_finds_both_obstacles_within_a_centimetre(scene_frames, camera_pose):
    packets, pairs = scene_frames
    assert packets["OBSTACLES"] == []   # the scene hands no geometry over: perception must find it
    detector = detector_for(pairs[0][1], camera_pose)
    for rgb_msg, depth_msg in pairs:
        result = detector.detect(cam.decode_rgb(rgb_msg), cam.decode_depth(depth_msg))
        assert result.rejected == []
        assert_matches_scene(result.detections)


def arm_pose_frame(tmp_path, joints):
    path = scene.Variant(SCENE).set_initial_joints(joints).write(tmp_path / "arm.yaml")
    pairs = decoded_pairs(capture(path, tmp_path, duration="0.1"))
    assert pairs
    rgb_msg, depth_msg = pairs[-1]
    rgb = cam.decode_rgb(rgb_msg)
    yellow = (rgb[..., 0] > 150) & (rgb[..., 1] > 120) & (rgb[..., 2] < 80)
    assert yellow.sum() > 1000   # the arm is in view
    return depth_msg, rgb, cam.decode_depth(depth_msg)


@needs_sim_bridge
def test_the_arm_near_the_obstacles_is_not_an_obstacle(tmp_path, camera_pose):
    """The yellow arm reaching down next to the pink box: still exactly the two obstacles."""
    msg, rgb, depth = arm_pose_frame(tmp_path, [0.5, 0.5, -0.3, 0.0, -1.2, 0.0])
    result = detector_for(msg, camera_pose, max_per_class=3).detect(rgb, depth)
    assert_matches_scene(result.detections)


@needs_sim_bridge
def test_the_arm_in_front_of_the_cylinder_makes_it_partial(tmp_path, camera_pose):
    """The arm and its grey tool between the Kinect and the black cylinder hide its upper half:
    the cylinder is found where it is, marked partial (its height is only what is seen), and the
    dark tool does not become a third obstacle."""
    msg, rgb, depth = arm_pose_frame(tmp_path, [-0.452, 0.811, 0.32, 0.0, -1.079, 0.452])
    result = detector_for(msg, camera_pose, max_per_class=3).detect(rgb, depth)
    by_id = {d.id: d for d in result.detections}
    assert sorted(by_id) == ["black", "pink"], list(by_id)
    assert not by_id["pink"].partial
    black = by_id["black"]
    assert black.partial and black.shape == "cylinder"
    assert np.hypot(*(black.centre[:2] - TRUTH["black"][0][:2])) <= TOLERANCE
    assert black.height < 0.25


# ---- the detector on synthetic frames ------------------------------------------------------------

def render(model, boxes=(), cylinders=(), noise=0.0, seed=0):
    """A registered RGB + depth (mm) frame of a table (z = 0) with upright boxes
    (centre_xy, yaw, (sx, sy, h), rgb) and cylinders (centre_xy, r, h, rgb), flat-shaded."""
    k = model.k
    v, u = np.mgrid[0:k.height, 0:k.width].astype(float)
    d = model.ray_directions(u, v)
    o = model.origin
    light = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    best = np.full(u.shape, np.inf)
    colour = np.zeros(u.shape + (3,))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[2] / d[..., 2]
    hit = t > 0
    best[hit] = t[hit]
    colour[hit] = [0.55, 0.50, 0.45]
    normal = np.zeros(u.shape + (3,))
    normal[hit] = [0, 0, 1]
    for centre, yaw, (sx, sy, h), rgb in boxes:
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        lo_ = np.array([-sx / 2, -sy / 2, 0.0])
        hi_ = np.array([sx / 2, sy / 2, h])
        ol = R.T @ (o - np.array([centre[0], centre[1], 0.0]))
        dl = d @ R
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo_ - ol) / dl, (hi_ - ol) / dl
        near = np.minimum(t1, t2)
        t_in = near.max(axis=-1)
        t_out = np.maximum(t1, t2).min(axis=-1)
        face = near.argmax(axis=-1)
        hit = (t_in <= t_out) & (t_in > 0) & (t_in < best)
        best[hit] = t_in[hit]
        colour[hit] = rgb
        local = np.zeros(u.shape + (3,))
        np.put_along_axis(local, face[..., None], -np.sign(np.take_along_axis(dl, face[..., None], -1)), -1)
        normal[hit] = (local @ R.T)[hit]
    for centre, r, h, rgb in cylinders:
        ox, oy = o[0] - centre[0], o[1] - centre[1]
        a = d[..., 0] ** 2 + d[..., 1] ** 2
        b = 2 * (ox * d[..., 0] + oy * d[..., 1])
        disc = b * b - 4 * a * (ox * ox + oy * oy - r * r)
        with np.errstate(invalid="ignore"):
            t_side = (-b - np.sqrt(disc)) / (2 * a)
        z_side = o[2] + t_side * d[..., 2]
        side = (disc > 0) & (z_side >= 0) & (z_side <= h) & (t_side > 0)
        t_top = (h - o[2]) / d[..., 2]
        p_top = o + t_top[..., None] * d
        top = ((p_top[..., 0] - centre[0]) ** 2 + (p_top[..., 1] - centre[1]) ** 2 <= r * r) & (t_top > 0)
        t_cyl = np.where(side, t_side, np.inf)
        t_cyl = np.where(top & (t_top < t_cyl), t_top, t_cyl)
        hit = np.isfinite(t_cyl) & (t_cyl < best)
        best[hit] = t_cyl[hit]
        colour[hit] = rgb
        p = o + t_cyl[..., None] * d
        n_side = np.dstack([p[..., 0] - centre[0], p[..., 1] - centre[1], np.zeros(u.shape)]) / r
        normal[hit] = np.where((top & (t_top <= t_cyl))[..., None], [0, 0, 1], n_side)[hit]
    shade = 0.3 + 0.7 * np.clip(normal @ light, 0, 1)
    image = np.clip(colour * shade[..., None] * 255 + 0.5, 0, 255).astype(np.uint8)
    rng = np.random.default_rng(seed)
    depth = best + rng.normal(size=best.shape) * noise * best ** 2
    depth_mm = np.where(np.isfinite(best) & (best < 4.0), np.round(depth * 1000), 0).astype(np.uint16)
    image[~np.isfinite(best)] = [24, 24, 28]
    return image, depth_mm


@pytest.fixture(scope="module")
def synthetic_model(camera_pose):
    return cam.CameraModel(cam.Intrinsics(320, 240, 294.68, 294.68, 159.5, 119.5), camera_pose)


def test_no_obstacles_in_an_empty_frame(synthetic_model):
    rgb, depth = render(synthetic_model, noise=0.002)
    rgb[100:140, 100:140] = [240, 200, 25]   # a yellow patch (the arm's colour) on the table
    result = ObstacleDetector(synthetic_model).detect(rgb, depth)
    assert result.detections == [] and result.rejected == []


def test_a_small_or_depthless_blob_is_rejected_with_a_reason(synthetic_model):
    rgb, depth = render(synthetic_model, noise=0.002)
    rgb[60:75, 200:215] = [255, 105, 180]     # pink, 225 pixels ...
    depth[60:75, 200:215] = 0                 # ... without a single depth reading
    rgb[20:24, 20:24] = [10, 10, 10]          # a black speck below min_pixels
    result = ObstacleDetector(synthetic_model).detect(rgb, depth)
    assert result.detections == []
    assert len(result.rejected) == 1 and result.rejected[0].startswith("pink: only 0 of 225 pixels")


def test_turned_box_and_cylinder_elsewhere(synthetic_model):
    """Not just the shipped poses: a box turned by 30 degrees and a thinner cylinder, with the
    Kinect's depth noise; the box's yaw comes back modulo 90 degrees."""
    boxes = [((0.45, 0.10), math.radians(30), (0.16, 0.08, 0.22), (1.0, 0.41, 0.71))]
    cylinders = [((0.60, -0.20), 0.04, 0.25, (0.05, 0.05, 0.05))]
    rgb, depth = render(synthetic_model, boxes, cylinders, noise=0.0019, seed=3)
    result = ObstacleDetector(synthetic_model).detect(rgb, depth)
    by_colour = {d.colour: d for d in result.detections}
    box, cylinder = by_colour["pink"], by_colour["black"]
    assert box.shape == "box" and cylinder.shape == "cylinder"
    assert np.hypot(*(box.centre[:2] - [0.45, 0.10])) < TOLERANCE
    assert abs(math.degrees(box.yaw) - 30) < 2.0
    assert np.allclose(box.size, [0.16, 0.08, 0.22], atol=TOLERANCE)
    assert np.hypot(*(cylinder.centre[:2] - [0.60, -0.20])) < TOLERANCE
    assert abs(cylinder.radius - 0.04) < 0.005 and abs(cylinder.height - 0.25) < TOLERANCE


def test_a_hidden_end_gives_a_partial_box(synthetic_model):
    """A grey post in front of the box hides one end of it: still a box (not a cylinder), marked
    partial, whose footprint is the part that is seen: inside the true one, the other side whole."""
    boxes = [((0.50, 0.25), 0.0, (0.10, 0.10, 0.30), (1.0, 0.41, 0.71)),
             ((0.75, 0.12), 0.0, (0.03, 0.03, 0.5), (0.6, 0.6, 0.6))]
    rgb, depth = render(synthetic_model, boxes, noise=0.0019, seed=4)
    [box] = ObstacleDetector(synthetic_model).detect(rgb, depth).detections
    assert box.colour == "pink" and box.shape == "box" and box.partial
    assert abs(box.yaw) < math.radians(2)
    lo, hi = box.centre[:2] - box.size[:2] / 2, box.centre[:2] + box.size[:2] / 2
    assert np.all(lo >= [0.45 - TOLERANCE, 0.20 - TOLERANCE]) and np.all(hi <= [0.55 + TOLERANCE, 0.30 + TOLERANCE])
    assert abs(box.size[0] - 0.10) < TOLERANCE and 0.03 < box.size[1] < 0.09


# ---- refusing frames -----------------------------------------------------------------------------

def image_message(rgb, encoding="rgb8", k=(294.68, 294.68, 159.5, 119.5), utime=1000):
    msg = workcell.image_t()
    msg.utime, msg.seq, msg.frame = utime, 0, "kinect_rgb_optical"
    msg.height, msg.width = rgb.shape[:2]
    msg.encoding = encoding
    msg.row_stride = 3 * msg.width
    msg.fx, msg.fy, msg.cx, msg.cy = k
    msg.data = rgb.tobytes()
    msg.size = len(msg.data)
    return msg


def depth_message(depth, encoding="mono16", k=(294.68, 294.68, 159.5, 119.5), utime=1000):
    msg = workcell.depth_image_t()
    msg.utime, msg.seq, msg.frame = utime, 0, "kinect_depth_optical"
    msg.height, msg.width = depth.shape
    msg.row_stride = 2 * msg.width
    msg.fx, msg.fy, msg.cx, msg.cy = k
    msg.encoding = encoding
    msg.data = depth.astype("<u2").tobytes()
    msg.size = len(msg.data)
    return msg


def test_decoding_matches_the_emulators_encodings(scene_frames):
    _, pairs = scene_frames
    rgb_msg, depth_msg = pairs[0]
    assert (rgb_msg.encoding, depth_msg.encoding) == ("jpeg", "png")   # compress: true
    rgb, depth = cam.decode_rgb(rgb_msg), cam.decode_depth(depth_msg)
    assert rgb.shape == (240, 320, 3) and depth.dtype == np.uint16
    # The raw encodings carry the same pixels.
    assert np.array_equal(cam.decode_depth(depth_message(depth)), depth)
    assert np.array_equal(cam.decode_rgb(image_message(rgb)), rgb)
    bgr = image_message(np.ascontiguousarray(rgb[..., ::-1]), "bgr8")
    assert np.array_equal(cam.decode_rgb(bgr), rgb)


@pytest.mark.parametrize("break_it, reason", [
    (lambda r, d: setattr(r, "encoding", "yuv422"), "colour encoding 'yuv422'"),
    (lambda r, d: setattr(d, "encoding", "32FC1"), "depth encoding '32FC1'"),
    (lambda r, d: (setattr(d, "data", d.data[:1000]), setattr(d, "size", 1000)), "cannot hold 320x240"),
    (lambda r, d: setattr(r, "size", r.size + 1), "does not match"),
    (lambda r, d: setattr(r, "fx", 0.0), "colour image: the focal lengths"),
    (lambda r, d: (setattr(d, "width", 160), setattr(d, "row_stride", 320)), "differ in size"),
    (lambda r, d: setattr(d, "cx", 150.0), "intrinsics differ"),
    (lambda r, d: (setattr(r, "encoding", "jpeg"), setattr(r, "data", b"\xff\xd8junk"),
                   setattr(r, "size", 6)), "jpeg data does not decode"),
])
def test_unusable_frames_are_refused_with_a_reason(camera_pose, synthetic_model, break_it, reason):
    rgb, depth = render(synthetic_model)
    rgb_msg, depth_msg = image_message(rgb), depth_message(depth)
    break_it(rgb_msg, depth_msg)
    with pytest.raises(cam.FrameError, match=reason):
        ObstaclePipeline(camera_pose).process(rgb_msg, depth_msg)


def test_frame_pairer_pairs_by_exposure_and_keeps_the_newest():
    pairer = FramePairer()
    m = lambda utime: type("M", (), {"utime": utime})()   # noqa: E731
    pairer.add("rgb", m(1), 0.0)
    assert pairer.pop_newest() is None
    for utime in (2, 3):
        pairer.add("rgb", m(utime), 0.0)
        pairer.add("depth", m(utime), float(utime))
    pairer.add("depth", m(1), 1.0)   # late
    rgb, depth, arrival = pairer.pop_newest()
    assert (rgb.utime, depth.utime, arrival) == (3, 3, 3.0)
    assert pairer.superseded == 2 and pairer.pop_newest() is None


def test_node_skips_a_bad_frame_and_goes_on(camera_pose, synthetic_model):
    """Over memq: a truncated packet is refused by the node base, a frame of a wrong encoding
    is skipped with its reason, the next good frame is published."""
    bus = lcm.LCM("memq://")
    received = []
    bus.subscribe("OBSTACLES", lambda ch, data: received.append(lcmtypes.decode(data, workcell.obstacle_list_t)))
    node = Node("perception_test", lcm_instance=bus, handle_signals=False)
    perception = PerceptionNode(node, ObstaclePipeline(camera_pose))
    boxes = [((0.50, 0.25), 0.0, (0.10, 0.10, 0.30), (1.0, 0.41, 0.71))]
    rgb, depth = render(synthetic_model, boxes, noise=0.0019)
    bad = image_message(rgb, utime=1000)
    bad.encoding = "yuv422"
    bus.publish("KINECT_RGB", bad.encode())
    bus.publish("KINECT_DEPTH", depth_message(depth, utime=1000).encode())
    bus.publish("KINECT_DEPTH", depth_message(depth, utime=2000).encode()[:50])   # truncated
    node.spin_once(0.0)
    assert perception.process_pending() is False
    bus.publish("KINECT_RGB", image_message(rgb, utime=3000).encode())
    bus.publish("KINECT_DEPTH", depth_message(depth, utime=3000).encode())
    node.spin_once(0.0)
    assert perception.process_pending() is True
    node.spin_once(0.0)
    assert node.packets_refused == 1
    assert list(perception.skipped) == ["colour encoding 'yuv422' is not one of rgb8, bgr8, rgba8, mono8, jpeg"]
    assert [(m.utime, m.seq, m.frame, m.num_obstacles) for m in received] == [(3000, 0, "base_link", 1)]
    obstacle = received[0].obstacles[0]
    assert obstacle.id == "pink" and obstacle.shape == workcell.obstacle_t.SHAPE_BOX
    assert np.allclose(obstacle.half_extents, [0.07, 0.07, 0.17], atol=TOLERANCE)   # + 0.02 inflation
    node.shutdown()


def test_memory_keeps_what_was_seen_whole_through_an_occlusion(camera_pose, synthetic_model):
    """Frame 1 sees the box whole; in frame 2 a grey post in front hides one end; frame 3 shows
    nothing pink at all. The lists of frames 2 and 3 still carry the whole box, until the hold
    runs out; with --hold 0 each list is what its frame shows."""
    box = ((0.50, 0.25), 0.0, (0.10, 0.10, 0.30), (1.0, 0.41, 0.71))
    post = ((0.75, 0.12), 0.0, (0.03, 0.03, 0.5), (0.6, 0.6, 0.6))
    frames = [render(synthetic_model, [box], noise=0.0019, seed=5),
              render(synthetic_model, [box, post], noise=0.0019, seed=6),
              render(synthetic_model, [], noise=0.0019, seed=7)]
    times = [1_000_000, 1_033_000, 2_900_000, 3_100_000]   # the last: 2.07 s after the box was seen

    def run(hold_s):
        pipeline = ObstaclePipeline(camera_pose, hold_s=hold_s)
        lists = []
        for utime, (rgb, depth) in zip(times, frames + [frames[2]]):
            msg, _, published = pipeline.process(image_message(rgb, utime=utime),
                                                 depth_message(depth, utime=utime))
            lists.append((msg, [held for _, held in published]))
        return lists

    held = run(2.0)
    whole = held[0][0].obstacles[0]
    assert [len(m.obstacles) for m, _ in held] == [1, 1, 1, 0]
    assert [flags for _, flags in held[:3]] == [[False], [True], [True]]
    for msg, _ in held[1:3]:
        assert list(msg.obstacles[0].half_extents) == list(whole.half_extents)
    raw = run(0.0)
    assert [len(m.obstacles) for m, _ in raw] == [1, 1, 0, 0]
    assert raw[1][0].obstacles[0].half_extents[1] < whole.half_extents[1] - 0.01   # the seen part


# ---- the process ---------------------------------------------------------------------------------

def run_python(args, **kwargs):
    return subprocess.run([sys.executable, "-m", "workcell.perception.node", *args],
                          capture_output=True, text=True, timeout=60, **kwargs)


def test_node_answers_help_and_names_bad_arguments(tmp_path):
    assert run_python(["--help"]).returncode == 0
    negative = run_python(["--inflation", "-1"])
    assert negative.returncode == 2 and "must be a number >= 0" in negative.stderr
    # No scene and no calibration file: the pose comes from FRAMES only.
    for option in ("--scene", "--calibration"):
        old = run_python([option, str(SCENE)])
        assert old.returncode == 2 and "unrecognized arguments: %s" % option in old.stderr
        assert "Traceback" not in old.stderr


def start_node(url, out_path, *args):
    """The perception process on `url`, once it waits for FRAMES (subscribed)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    node = subprocess.Popen([sys.executable, "-m", "workcell.perception.node", "--lcm-url", url, *args],
                            stdout=open(out_path, "w"), stderr=subprocess.STDOUT, env=env)
    deadline = time.monotonic() + 30
    while "waiting for FRAMES" not in out_path.read_text():
        assert node.poll() is None and time.monotonic() < deadline, out_path.read_text()
        time.sleep(0.05)
    return node


def wait_for_text(path, text, process, timeout=30):
    deadline = time.monotonic() + timeout
    while text not in path.read_text():
        assert process.poll() is None and time.monotonic() < deadline, path.read_text()
        time.sleep(0.05)


def test_node_refuses_a_malformed_frames_list_and_takes_a_good_one(tmp_path, camera_pose):
    """A FRAMES list with a quaternion that is not unit, then one with a NaN, are refused whole
    (each said once, the node still waiting); then a good list places the camera, and the node
    says where."""
    url = private_url()
    bus = lcm.LCM(url)
    out = tmp_path / "node.out"
    node = start_node(url, out)
    try:
        good = [("world", "base_link", np.eye(4)), ("world", "kinect_depth_optical", camera_pose)]
        scaled = frames.frame_list(good, "test")
        scaled.frames[1].pose.orientation = [1.01 * q for q in scaled.frames[1].pose.orientation]
        nan = frames.frame_list(good, "test")
        nan.frames[0].pose.position = [0.0, float("nan"), 0.0]
        for msg in (scaled, scaled, nan):
            bus.publish("FRAMES", msg.encode())
        wait_for_text(out, "a position that is not finite", node)
        assert "listening" not in out.read_text()
        bus.publish("FRAMES", frames.frame_list(good, "test").encode())
        wait_for_text(out, "listening", node)
        node.send_signal(signal.SIGINT)
        assert node.wait(20) == 0
    finally:
        if node.poll() is None:
            node.kill()
    text = out.read_text()
    assert text.count("not unit (|q| = 1.01") == 1, text    # said once, however often it comes
    assert "FRAMES entry 1 (world -> kinect_depth_optical)" in text
    assert "camera KINECT at (%.3f, %.3f, %.3f) in base_link from FRAMES" % tuple(camera_pose[:3, 3]) in text


@needs_sim_bridge
def test_end_to_end_with_sim_bridge_in_real_time(tmp_path):
    """sim_bridge (realtime) + the perception process: every camera frame gives an obstacle
    list with both obstacles within a centimetre; SIGINT prints the latency."""
    url = private_url()
    lc = lcm.LCM(url)
    lists, depth_utimes = [], []
    lc.subscribe("OBSTACLES", lambda ch, data: lists.append(lcmtypes.decode(data, workcell.obstacle_list_t)))
    lc.subscribe("KINECT_DEPTH", lambda ch, data: depth_utimes.append(
        lcmtypes.decode(data, workcell.depth_image_t).utime))
    with open(tmp_path / "sim.out", "w") as sim_out:
        node = start_node(url, tmp_path / "node.out")
        try:
            deadline = time.monotonic() + 30
            sim = subprocess.Popen([str(SIM_BRIDGE), "--scene", str(SCENE), "--mode", "realtime",
                                    "--duration", "3", "--lcm-url", url], stdout=sim_out,
                                   stderr=subprocess.STDOUT)
            while sim.poll() is None and time.monotonic() < deadline + 30:
                lc.handle_timeout(20)
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                lc.handle_timeout(20)
            node.send_signal(signal.SIGINT)
            assert node.wait(20) == 0
        finally:
            if node.poll() is None:
                node.kill()
    output = (tmp_path / "node.out").read_text()
    assert sim.returncode == 0
    assert "latency image -> obstacles p50" in output and "p99" in output, output
    assert "from FRAMES" in output, output
    # A list per processed frame, stamped with its frame's utime, in sequence. How many frames the
    # node keeps up with depends on the host; that none goes unaccounted does not: each frame it
    # received was published, superseded by a newer pair, left without a partner, or is among the
    # few still pending when it stopped.
    assert len(lists) >= 3 and len(depth_utimes) >= 60
    assert set(m.utime for m in lists) <= set(depth_utimes)
    published, superseded, unpaired = (int(x) for x in re.search(
        r"(\d+) obstacle lists published .*?; (\d+) frame pairs superseded, (\d+) frames without",
        output).groups())
    assert published == len(lists), output
    assert published + superseded + unpaired >= len(depth_utimes) - 2 * PAIRING_DEPTH, output
    assert [m.seq for m in lists] == list(range(lists[0].seq, lists[0].seq + len(lists)))
    grow = DetectorConfig().inflation
    for msg in lists:
        assert msg.frame == "base_link" and msg.num_obstacles == 2
        by_id = {o.id: o for o in msg.obstacles}
        box, cylinder = by_id["pink"], by_id["black"]
        assert box.shape == workcell.obstacle_t.SHAPE_BOX
        assert cylinder.shape == workcell.obstacle_t.SHAPE_CYLINDER
        for o, colour in ((box, "pink"), (cylinder, "black")):
            centre, size, _ = TRUTH[colour]
            assert np.linalg.norm(np.array(o.pose.position) - centre) <= TOLERANCE
        assert np.allclose(2 * (np.array(box.half_extents) - grow), TRUTH["pink"][1], atol=TOLERANCE)
        assert abs(cylinder.radius - grow - 0.05) <= TOLERANCE / 2
        assert abs(2 * (cylinder.half_length - grow) - 0.30) <= TOLERANCE
