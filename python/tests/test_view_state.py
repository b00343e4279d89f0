"""workcell.view.state: CellState from messages — what each channel makes of a good message, that a
malformed one of each kind is refused with its reason and the previous state kept, the transforms
through FRAMES, the cloud's budget, the executed path's window and the collision filter's control
points at a configuration whose distances are worked out by hand."""
import math

import numpy as np
import pytest

import workcell.lcmtypes  # noqa: F401  (binds the message classes onto the package)
from workcell import (controller_status_t, depth_image_t, grasp_candidate_list_t,
                      grasp_candidate_t, gripper_status_t, node_status_t, object_cloud_list_t,
                      obstacle_list_t, obstacle_t, plan_result_t, point_cloud_t, segmented_object_t,
                      sim_truth_t, skeleton_t, truth_body_t, wrench_t)
from workcell.frames import frame_list, pose_message
from workcell.view.state import VIEW_CHANNELS, CellState, decimate

HOME = np.zeros(6)


@pytest.fixture
def state(robot):
    return CellState(robot, path_seconds=2.0, cloud_budget=1000)


def pose(xyz=(0, 0, 0), R=None):
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = xyz
    return T


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def status(robot, q=HOME, seq=1, filter_active=False):
    m = controller_status_t()
    m.seq, m.num_joints = seq, 6
    m.joint_position = list(map(float, q))
    m.joint_velocity = m.joint_reference = m.joint_torque = [0.0] * 6
    m.tcp_pose = pose_message(robot.frame_pose(np.asarray(q, dtype=float)))
    m.clearance, m.filter_active = math.inf, filter_active
    m.mode, m.state, m.rejection, m.safety_text, m.stream_rejection = 0, 0, "", "", ""
    return m


def obstacles(*items):
    m = obstacle_list_t()
    m.frame = "base_link"
    for id_, shape, T, radius, half_length, half_extents in items:
        o = obstacle_t()
        o.id, o.shape, o.pose = id_, shape, pose_message(T)
        o.radius, o.half_length, o.half_extents = radius, half_length, list(half_extents)
        m.obstacles.append(o)
    m.num_obstacles = len(m.obstacles)
    return m


def sphere(id_, xyz, r):
    return (id_, obstacle_t.SHAPE_SPHERE, pose(xyz), r, 0.0, (0.0, 0.0, 0.0))


def cloud(xyz, frame="base_link", rgb=None):
    m = point_cloud_t()
    m.frame, m.num_points, m.xyz = frame, len(xyz), [tuple(map(float, p)) for p in xyz]
    m.rgb = [bytes(c) for c in rgb] if rgb is not None else []
    m.num_colors = len(m.rgb)
    return m


CAMERA_IN_WORLD = pose((1.0, 0.5, 1.2), rot_z(0.5))
BASE_IN_WORLD = pose((0.2, 0.0, 0.0))


def frames():
    return frame_list([("world", "base_link", BASE_IN_WORLD),
                       ("world", "kinect_rgb_optical", CAMERA_IN_WORLD),
                       ("world", "kinect_depth_optical", CAMERA_IN_WORLD)], "test")


def camera_in_base():
    return np.linalg.inv(BASE_IN_WORLD) @ CAMERA_IN_WORLD


def test_view_channels_name_generated_types():
    for channel, type_name in VIEW_CHANNELS.items():
        assert hasattr(workcell, type_name), channel


# ---- good messages -------------------------------------------------------------------------------

def test_status_sets_joints_tcp_and_bumps_only_what_changed(state, robot):
    q = np.array([0.1, 0.2, -0.1, 0.3, 0.4, 0.5])
    state.apply("CONTROLLER_STATUS", status(robot, q), 1.0)
    np.testing.assert_allclose(state.joints, q)
    np.testing.assert_allclose(state.tcp, robot.frame_pose(q), atol=1e-9)
    robot_version = state.versions["robot"]
    state.apply("CONTROLLER_STATUS", status(robot, q, seq=2), 1.01)
    assert state.versions["robot"] == robot_version        # the same joints: nothing to redraw
    assert state.status.seq == 2                           # but the panel's status is the new one
    assert not state.refused


def test_executed_path_keeps_the_last_path_seconds(state, robot):
    for i in range(50):                                    # 0.1 s apart over 4.9 s, moving
        q = np.array([0.02 * i, 0, 0, 0, 0, 0])
        state.apply("CONTROLLER_STATUS", status(robot, q, seq=i), 0.1 * i)
    path = state.executed_tcp
    # path_seconds 2: the points of t in [2.9, 4.9]
    assert len(path) == 21
    np.testing.assert_allclose(path[-1], robot.frame_pose(np.array([0.98, 0, 0, 0, 0, 0]))[:3, 3])
    np.testing.assert_allclose(path[0], robot.frame_pose(np.array([0.58, 0, 0, 0, 0, 0]))[:3, 3])


def test_executed_path_at_rest_adds_nothing_and_restarts_when_the_clock_goes_back(state, robot):
    for i in range(10):
        state.apply("CONTROLLER_STATUS", status(robot, seq=i), 0.01 * i)
    assert len(state.executed_tcp) == 1
    version = state.versions["executed"]
    state.apply("CONTROLLER_STATUS", status(robot, seq=11), 0.2)
    assert state.versions["executed"] == version
    state.apply("CONTROLLER_STATUS", status(robot, [0.5, 0, 0, 0, 0, 0], seq=12), 0.05)
    assert len(state.executed_tcp) == 1                     # a seek back: only the new point


def test_plan_tcp_is_forward_kinematics_of_the_knots(state, robot):
    m = plan_result_t()
    t = m.trajectory
    Q = np.array([[0, 0, 0, 0, 0, 0], [0.3, 0.1, 0, 0, 0, 0], [0.6, 0.2, 0.1, 0, 0, 0]], dtype=float)
    t.num_joints, t.num_knots = 6, 3
    t.joint_names = [f"joint_{i + 1}" for i in range(6)]
    t.time_from_start = [0.0, 0.5, 1.0]
    t.positions = Q.tolist()
    t.velocities = t.accelerations = np.zeros((3, 6)).tolist()
    state.apply("PLAN_RESULT", m, 0.0)
    assert state.plan_tcp.shape == (3, 3)
    for q, p in zip(Q, state.plan_tcp):
        np.testing.assert_allclose(p, robot.frame_pose(q)[:3, 3])


def test_cloud_in_a_camera_frame_waits_for_frames_then_is_in_base_link(state):
    xyz = np.array([[0.0, 0.0, 1.0], [0.1, -0.2, 2.0]])
    state.apply("KINECT_POINTS", cloud(xyz, "kinect_depth_optical", rgb=[(255, 0, 0), (0, 0, 255)]), 0.0)
    assert state.camera_cloud is None and not state.refused   # no FRAMES yet: waiting, not refused
    state.apply("FRAMES", frames(), 0.1)
    T = camera_in_base()
    expected = xyz @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(state.camera_cloud.xyz, expected, atol=1e-6)
    assert state.camera_cloud.xyz.dtype == np.float32
    np.testing.assert_array_equal(state.camera_cloud.colors, [[255, 0, 0], [0, 0, 255]])
    version = state.versions["cloud"]
    state.apply("FRAMES", frames(), 1.1)                    # the 1 Hz repeat moves nothing
    assert state.versions["cloud"] == version


def test_cloud_is_decimated_to_the_budget_the_same_way_every_time(state):
    xyz = np.random.default_rng(1).uniform(-1, 1, (5000, 3))
    state.apply("KINECT_POINTS", cloud(xyz), 0.0)
    first = state.camera_cloud.xyz.copy()
    assert len(first) == 1000 and state.camera_cloud.received == 5000
    state.apply("KINECT_POINTS", cloud(xyz), 0.1)
    np.testing.assert_array_equal(state.camera_cloud.xyz, first)
    assert decimate(10, 20) is None
    idx = decimate(10_001, 100)
    assert len(idx) == 100 and idx[-1] < 10_001 and np.all(np.diff(idx) > 0)


def test_truth_in_world_lands_in_base_link_with_the_obstacle_shape_of_its_id(state):
    state.apply("OBSTACLES", obstacles(("box", obstacle_t.SHAPE_BOX, pose((0.5, 0, 0.1)), 0, 0,
                                        (0.05, 0.04, 0.1))), 0.0)
    m = sim_truth_t()
    m.scene, m.frame = "no_such_scene", "world"
    b = truth_body_t()
    b.name, b.movable, b.pose = "box", True, pose_message(pose((0.7, 0.0, 0.1)))
    m.bodies, m.num_bodies = [b], 1
    state.apply("SIM_TRUTH", m, 0.0)
    assert state.truth is None                              # world -> base_link unknown yet
    state.apply("FRAMES", frames(), 0.0)
    (body,) = state.truth
    np.testing.assert_allclose(body.pose[:3, 3], [0.5, 0.0, 0.1])
    assert body.shape.shape == "box" and body.shape.half_extents == (0.05, 0.04, 0.1)


def test_truth_of_a_shipped_scene_draws_its_hole_block(state):
    # peg_hole's hole block (Ø66 mm, 40 mm high, its frame at the entrance on top) as a cylinder
    # under its frame, and the task's hole as a cylinder of its bore.
    m = sim_truth_t()
    m.scene, m.frame = "peg_hole", "world"
    b = truth_body_t()
    b.name, b.movable, b.pose = "hole_block", False, pose_message(pose((0.45, 0.0, 0.04)))
    m.bodies, m.num_bodies = [b], 1
    m.has_peg_hole, m.hole_pose, m.hole_diameter, m.hole_depth = True, pose_message(pose((0.45, 0.0, 0.04))), 0.0254, 0.035
    state.apply("FRAMES", frames(), 0.0)
    state.apply("SIM_TRUTH", m, 0.0)
    block, hole = state.truth
    assert block.name == "hole_block" and block.shape.shape == "cylinder"
    assert (block.shape.radius, block.shape.half_length) == pytest.approx((0.033, 0.020))
    np.testing.assert_allclose(block.shape.pose[:3, 3], block.pose[:3, 3] - [0.0, 0.0, 0.02], atol=1e-12)
    assert hole.name == "peg_hole" and hole.shape.radius == pytest.approx(0.0127)


def test_wrench_is_turned_into_base_link_at_the_sensor(state, robot):
    q = np.array([0.4, 0.3, -0.2, 0.5, -0.6, 0.7])
    state.apply("CONTROLLER_STATUS", status(robot, q), 0.0)
    m = wrench_t()
    m.frame, m.force, m.torque, m.saturated = "ft_sensor", [0.0, 0.0, 5.0], [0.1, 0.0, 0.0], [False] * 6
    state.apply("FT_WRENCH", m, 0.0)
    T = robot.frame_pose(q, "ft_sensor")
    np.testing.assert_allclose(state.wrench.force, 5.0 * T[:3, 2])     # along the sensor's z
    np.testing.assert_allclose(state.wrench.torque, 0.1 * T[:3, 0])
    np.testing.assert_allclose(state.wrench.origin, T[:3, 3])


def test_skeleton_bones_and_grasps_in_a_camera_frame(state):
    state.apply("FRAMES", frames(), 0.0)
    s = skeleton_t()
    s.frame, s.body_id = "kinect_depth_optical", 1
    s.joint_names = ["shoulder_left", "elbow_left", "hand_left"]
    s.positions = [[0, 0, 2.0], [0.3, 0, 2.0], [0.5, 0, 2.0]]
    s.confidence = [1.0, 1.0, 0.0]                           # the hand not seen
    s.num_joints = 3
    state.apply("KINECT_SKELETON", s, 0.0)
    T = camera_in_base()
    sk = state.skeleton
    assert sk.bones == (("shoulder_left", "elbow_left"),)
    np.testing.assert_allclose(sk.joints["elbow_left"], T[:3, :3] @ [0.3, 0, 2.0] + T[:3, 3])

    g = grasp_candidate_list_t()
    g.frame = "base_link"
    c = grasp_candidate_t()
    c.pose, c.score, c.width, c.category, c.quality = pose_message(pose((0.5, 0, 0.2))), 0.8, 0.03, "mug", 0.9
    g.candidates, g.num_candidates = [c], 1
    state.apply("GRASP_CANDIDATES", g, 0.0)
    (grasp,) = state.grasps
    assert grasp.score == 0.8
    np.testing.assert_allclose(grasp.pose[:3, 3], [0.5, 0, 0.2])


def test_frustum_from_the_optical_frame_and_the_depth_header(state):
    m = depth_image_t()
    m.frame, m.width, m.height, m.row_stride = "kinect_depth_optical", 640, 480, 1280
    m.fx = m.fy = 525.0
    m.cx, m.cy, m.encoding, m.size, m.data = 320.0, 240.0, "mono16", 0, b""
    state.apply("KINECT_DEPTH", m, 0.0)
    assert state.frustum is None                            # no FRAMES yet
    state.apply("FRAMES", frames(), 0.0)
    f = state.frustum
    assert f.camera == "kinect" and f.intrinsics.width == 640
    np.testing.assert_allclose(f.pose, camera_in_base(), atol=1e-9)


def test_object_clouds_gripper_and_heartbeats(state):
    o = segmented_object_t()
    o.id, o.centroid, o.extent = "object_1", [0.5, 0, 0.05], [0.1, 0.1, 0.1]
    o.xyz = [[0.5, 0, 0.05], [0.51, 0, 0.05]]
    o.normals = [[0, 0, 1], [0, 0, 1]]
    o.num_points = 2
    m = object_cloud_list_t()
    m.frame, m.objects, m.num_objects = "base_link", [o], 1
    state.apply("OBJECT_CLOUDS", m, 0.0)
    assert state.object_clouds[0].id == "object_1" and len(state.object_clouds[0].xyz) == 2

    g = gripper_status_t()
    g.width, g.alarm_text = 0.03, ""
    state.apply("GRIPPER_STATUS", g, 0.0)
    assert state.gripper_width == 0.03

    h = node_status_t()
    h.name, h.state, h.message = "planner", node_status_t.STATE_RUNNING, ""
    state.apply("NODE_STATUS", h, 3.0)
    assert state.heartbeats["planner"][0] == 3.0


# ---- the collision filter's control points -------------------------------------------------------

def test_control_points_of_a_known_configuration_and_obstacle(state, robot):
    """At the home configuration the wrist's sphere (r 0.06) sits at (0.47, 0, 0.805) and the tool
    capsule (r 0.045) runs along x from 0.57 to 0.70 at z 0.805; a sphere of r 0.05 at
    (0.60, 0, 0.80) is 0.1301 - 0.11 = 0.0201 m from the wrist and 0.005 - 0.095 = -0.090 m
    (inside) from the tool. d0 is 0.15 (controller.yaml)."""
    assert state.d0 == pytest.approx(0.15)
    state.apply("CONTROLLER_STATUS", status(robot, HOME, filter_active=False), 0.0)
    state.apply("OBSTACLES", obstacles(sphere("ball", (0.60, 0.0, 0.80), 0.05)), 0.0)
    by_capsule = {p.capsule: p for p in state.control_points}
    assert set(by_capsule) == {"forearm", "wrist", "tool"}  # upper arm, elbow, turret beyond d0
    assert by_capsule["wrist"].distance == pytest.approx(math.hypot(0.13, 0.005) - 0.11, abs=1e-6)
    assert by_capsule["tool"].distance == pytest.approx(-0.09, abs=1e-6)
    wrist_point = by_capsule["wrist"].point                   # on the wrist sphere, towards the ball
    direction = np.array([0.13, 0.0, -0.005]) / math.hypot(0.13, 0.005)
    np.testing.assert_allclose(wrist_point, np.array([0.47, 0, 0.805]) + 0.06 * direction, atol=1e-6)
    assert not any(p.active for p in state.control_points)
    state.apply("CONTROLLER_STATUS", status(robot, HOME, seq=2, filter_active=True), 0.01)
    assert all(p.active for p in state.control_points)       # within d0 and the filter acting
    state.apply("OBSTACLES", obstacles(sphere("ball", (0.60, 0.0, 1.50), 0.05)), 0.02)
    assert state.control_points == []                         # moved away: no pair within d0


# ---- malformed messages: refused with their reason, the previous state kept ------------------------

def _bad_status(robot):
    short = status(robot)
    short.joint_position = [0.0] * 5
    nan = status(robot)
    nan.joint_position = [0.0, float("nan"), 0, 0, 0, 0]
    quat = status(robot)
    quat.tcp_pose.orientation = [1.0, 0.1, 0.0, 0.0]
    count = status(robot)
    count.num_joints = 7
    return [(short, "joint_position has 5"), (nan, "joint_position is not finite"),
            (quat, "not unit"), (count, "num_joints 7")]


def _bad_messages(robot):
    yield "CONTROLLER_STATUS", _bad_status(robot)
    miscounted = obstacles(sphere("a", (1, 0, 0), 0.1))
    miscounted.num_obstacles = 2
    negative = obstacles(sphere("a", (1, 0, 0), -0.1))
    unknown = obstacles(("a", 9, pose(), 0.1, 0, (0, 0, 0)))
    yield "OBSTACLES", [(miscounted, "num_obstacles 2 but 1"), (negative, "radius"),
                        (unknown, "unknown shape 9")]
    nan_cloud = cloud(np.array([[0, 0, 1.0], [np.nan, 0, 1.0]]))
    miscount = cloud(np.zeros((3, 3)))
    miscount.num_points = 4
    colours = cloud(np.zeros((3, 3)), rgb=[(1, 2, 3)] * 3)
    colours.num_colors, colours.rgb = 2, colours.rgb[:2]
    yield "KINECT_POINTS", [(nan_cloud, "not finite"), (miscount, "num_points 4 but 3"),
                            (colours, "num_colors 2")]
    f = frames()
    f.frames[1].pose.orientation = [0.5, 0.5, 0.5, 0.6]
    twice = frames()
    twice.frames.append(twice.frames[0])
    twice.num_frames += 1
    yield "FRAMES", [(f, "not unit"), (twice, "a second parent")]
    w = wrench_t()
    w.frame, w.force, w.torque, w.saturated = "ft_sensor", [0, float("inf"), 0], [0, 0, 0], [False] * 6
    w2 = wrench_t()
    w2.frame, w2.force, w2.torque, w2.saturated = "moon", [0, 0, 0], [0, 0, 0], [False] * 6
    yield "FT_WRENCH", [(w, "force is not finite"), (w2, "'moon' is no frame of the robot")]
    p = plan_result_t()
    p.trajectory.num_joints, p.trajectory.num_knots = 6, 2
    p.trajectory.time_from_start = [0.0, 1.0]
    p.trajectory.positions = [[0.0] * 6]
    p2 = plan_result_t()
    p2.trajectory.num_joints, p2.trajectory.num_knots = 6, 2
    p2.trajectory.time_from_start = [0.0, 0.0]
    p2.trajectory.positions = [[0.0] * 6, [0.0] * 6]
    yield "PLAN_RESULT", [(p, "num_knots 2 with 2 times and 1 positions"), (p2, "strictly increasing")]
    g = gripper_status_t()
    g.width = -0.01
    g2 = gripper_status_t()
    g2.width = float("nan")
    yield "GRIPPER_STATUS", [(g, "width -0.01"), (g2, "width is not finite")]
    gl = grasp_candidate_list_t()
    gl.frame = "base_link"
    c = grasp_candidate_t()
    c.pose, c.score, c.width = pose_message(pose()), float("nan"), 0.03
    gl.candidates, gl.num_candidates = [c], 1
    yield "GRASP_CANDIDATES", [(gl, "score is not finite")]
    s = skeleton_t()
    s.frame, s.num_joints, s.joint_names, s.positions, s.confidence = "base_link", 2, ["head"], [[0, 0, 0]], [1.0]
    yield "KINECT_SKELETON", [(s, "num_joints 2 with 1 names")]
    tr = sim_truth_t()
    tr.frame, tr.num_bodies = "base_link", 1
    b = truth_body_t()
    b.name, b.pose = "", pose_message(pose())
    tr.bodies = [b]
    yield "SIM_TRUTH", [(tr, "an empty name")]
    oc = object_cloud_list_t()
    oc.frame, oc.num_objects = "base_link", 1
    o = segmented_object_t()
    o.id, o.num_points, o.xyz, o.normals, o.centroid = "x", 1, [[0, 0, 0]], [], [0, 0, 0]
    oc.objects = [o]
    yield "OBJECT_CLOUDS", [(oc, "0 normals for 1 points")]
    d = depth_image_t()
    d.frame, d.width, d.height, d.fx, d.fy, d.cx, d.cy = "kinect_depth_optical", 0, 480, 500.0, 500.0, 1.0, 1.0
    yield "KINECT_DEPTH", [(d, "image size 0x480")]
    h = node_status_t()
    h.name = ""
    yield "NODE_STATUS", [(h, "an empty name")]


def test_every_kind_of_malformed_message_is_refused_with_its_reason(robot):
    seen = set()
    for channel, cases in _bad_messages(robot):
        seen.add(channel)
        for msg, reason in cases:
            state = CellState(robot)
            before = dict(state.versions)
            state.apply(channel, msg, 0.0)
            assert state.refused[channel] == 1, (channel, reason)
            assert state.last_refusal.startswith(channel + ": ")
            assert reason in state.last_refusal, (channel, state.last_refusal)
            assert state.versions == before, (channel, reason)
    assert seen == set(VIEW_CHANNELS)


def test_a_refused_message_keeps_the_previous_state(state, robot):
    q = np.array([0.1, 0.2, 0.3, 0.0, 0.1, 0.0])
    state.apply("CONTROLLER_STATUS", status(robot, q), 0.0)
    state.apply("OBSTACLES", obstacles(sphere("a", (0.6, 0, 0.8), 0.05)), 0.0)
    points = list(state.control_points)
    for msg, _ in _bad_status(robot):
        state.apply("CONTROLLER_STATUS", msg, 0.1)
    bad = obstacles(sphere("a", (1, 0, 0), 0.1), sphere("b", (1, 0, 0), float("nan")))
    state.apply("OBSTACLES", bad, 0.1)
    np.testing.assert_allclose(state.joints, q)
    assert [o.id for o in state.obstacles] == ["a"] and state.control_points == points
    assert state.refused["CONTROLLER_STATUS"] == 4 and state.refused["OBSTACLES"] == 1


def test_a_message_of_another_type_or_an_unknown_channel(state):
    state.apply("CONTROLLER_STATUS", wrench_t(), 0.0)
    assert "a wrench_t, not a controller_status_t" in state.last_refusal
    state.apply("SOMETHING_ELSE", wrench_t(), 0.0)
    assert state.ignored["SOMETHING_ELSE"] == 1 and state.refused["SOMETHING_ELSE"] == 0


def test_a_frame_frames_does_not_know_is_refused(state):
    state.apply("FRAMES", frames(), 0.0)
    state.apply("KINECT_POINTS", cloud(np.zeros((2, 3)), "stereo_depth_optical"), 0.0)
    assert "FRAMES has no frame 'stereo_depth_optical'" in state.last_refusal
    assert state.camera_cloud is None


def test_the_heartbeat_table_is_bounded(state):
    for i in range(70):
        h = node_status_t()
        h.name, h.message = f"node_{i}", ""
        state.apply("NODE_STATUS", h, 0.0)
    assert len(state.heartbeats) == 64 and state.refused["NODE_STATUS"] == 6


# ---- the numpy decoder of point clouds ---------------------------------------------------------

def test_decode_point_cloud_matches_the_generated_decoder_and_refuses_what_it_refuses():
    import struct

    from workcell import lcmtypes
    from workcell.view.state import decode_point_cloud
    xyz = np.random.default_rng(2).uniform(-1, 1, (50, 3))
    msg = cloud(xyz, "kinect_depth_optical", rgb=[(i, 2 * i, 255 - i) for i in range(50)])
    msg.utime, msg.seq = 123, 7
    data = msg.encode()
    fast, slow = decode_point_cloud(data), lcmtypes.decode(data)
    assert (fast.utime, fast.seq, fast.frame, fast.num_points, fast.num_colors) == \
        (slow.utime, slow.seq, slow.frame, slow.num_points, slow.num_colors)
    np.testing.assert_array_equal(fast.xyz, np.asarray(slow.xyz, dtype=np.float32))
    np.testing.assert_array_equal(fast.rgb.ravel(), np.frombuffer(b"".join(slow.rgb), np.uint8))
    count_at = 8 + 16 + 4 + len("kinect_depth_optical") + 1
    hostile = data[:count_at] + struct.pack(">i", 1 << 28) + data[count_at + 4:]
    for bad, reason in ((data[:-1], "truncated"), (data + b"\0", "1 bytes after the end"),
                        (hostile, "truncated"), (obstacle_list_t().encode(), "not a point_cloud_t")):
        with pytest.raises(ValueError, match=reason):
            decode_point_cloud(bad)


def test_a_numpy_decoded_cloud_is_applied_like_a_generated_one(state):
    from workcell.view.state import decode_point_cloud
    xyz = np.random.default_rng(3).uniform(-1, 1, (20, 3))
    msg = cloud(xyz, rgb=[(1, 2, 3)] * 20)
    state.apply("KINECT_POINTS", decode_point_cloud(msg.encode()), 0.0)
    fast = state.camera_cloud
    state.apply("KINECT_POINTS", msg, 0.1)
    np.testing.assert_array_equal(fast.xyz, state.camera_cloud.xyz)
    np.testing.assert_array_equal(fast.colors, state.camera_cloud.colors)


def test_the_camera_shown_is_a_setting_and_a_log_names_its_own(robot):
    from workcell.view.playback import log_camera
    from workcell.view.state import view_channels
    state = CellState(robot, camera="STEREO")
    assert "STEREO_POINTS" in state.channels and "KINECT_POINTS" not in state.channels
    assert view_channels("STEREO")["STEREO_DEPTH"] == "depth_image_t"
    state.apply("KINECT_POINTS", cloud([(0.5, 0.0, 0.1)]), 0.0)
    assert state.camera_cloud is None and state.ignored["KINECT_POINTS"] == 1
    state.apply("STEREO_POINTS", cloud([(0.5, 0.0, 0.1), (0.6, 0.0, 0.1)]), 0.0)
    assert len(state.camera_cloud.xyz) == 2
    assert log_camera({"KINECT_POINTS", "STEREO_POINTS"}) == "KINECT"
    assert log_camera({"STEREO_POINTS", "CONTROLLER_STATUS"}) == "STEREO"
    assert log_camera({"CONTROLLER_STATUS", "_POINTS"}) == "KINECT"
