"""workcell.view.scene: SceneView on a real viser server (a free port on 127.0.0.1, no browser) —
a state with every item is drawn into handles that exist and hold what the state says, layers hide
and catch up when shown, and a draw with nothing changed sends nothing."""

import numpy as np
import pytest

viser = pytest.importorskip("viser")
pytest.importorskip("yourdfpy")

from test_view_state import (camera_in_base, cloud, frames, obstacles, pose, sphere,  # noqa: E402
                             status)
from workcell import (depth_image_t, grasp_candidate_list_t, grasp_candidate_t,  # noqa: E402
                      gripper_status_t, node_status_t, obstacle_t, plan_result_t, sim_truth_t,
                      skeleton_t, truth_body_t, wrench_t)
from workcell.frames import pose_message  # noqa: E402
from workcell.view.scene import LAYERS, SceneView  # noqa: E402
from workcell.view.playback import free_port  # noqa: E402
from workcell.view.state import CellState  # noqa: E402

Q = np.array([0.3, 0.4, -0.3, 0.2, -0.9, 0.4])



@pytest.fixture
def server():
    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield srv
    srv.stop()


@pytest.fixture
def sent(server):
    """Counts the messages the server queues for its browsers."""
    iface = server._websock_server
    original = iface.queue_message
    count = {"n": 0}

    def counting(message):
        count["n"] += 1
        return original(message)

    iface.queue_message = counting
    return count


def full_state(robot, q=Q):
    s = CellState(robot)
    s.apply("FRAMES", frames(), 0.0)
    for i in range(10):
        s.apply("CONTROLLER_STATUS", status(robot, q * i / 9, seq=100 + i, filter_active=True), 0.1 * i)
    g = gripper_status_t()
    g.width, g.alarm_text = 0.03, ""
    s.apply("GRIPPER_STATUS", g, 1.0)
    tcp = robot.frame_pose(q)[:3, 3]
    s.apply("OBSTACLES", obstacles(sphere("ball", tcp + [0.05, 0.08, 0.0], 0.04),
                                   ("box", obstacle_t.SHAPE_BOX, pose((0.5, -0.35, 0.1)), 0, 0, (0.06, 0.05, 0.1)),
                                   ("post", obstacle_t.SHAPE_CYLINDER, pose((0.3, 0.45, 0.2)), 0.04, 0.2, (0, 0, 0)),
                                   ("table", obstacle_t.SHAPE_PLANE, pose(), 0, 0, (0, 0, 0))), 1.0)
    tr = sim_truth_t()
    tr.scene, tr.frame = "not_a_scene", "world"
    for name, xyz in (("box", (0.72, -0.35, 0.1)), ("thing", (0.9, 0, 0.05))):
        b = truth_body_t()
        b.name, b.movable, b.pose = name, True, pose_message(pose(xyz))
        tr.bodies.append(b)
    tr.num_bodies = 2
    s.apply("SIM_TRUTH", tr, 1.0)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(0.2, 0.9, 5000), rng.uniform(-0.5, 0.5, 5000), np.zeros(5000)])
    T = np.linalg.inv(camera_in_base())
    s.apply("KINECT_POINTS", cloud(pts @ T[:3, :3].T + T[:3, 3], "kinect_depth_optical"), 1.0)
    p = plan_result_t()
    t = p.trajectory
    t.num_joints, t.num_knots = 6, 5
    t.joint_names = [f"joint_{i + 1}" for i in range(6)]
    t.time_from_start = [0.0, 0.5, 1.0, 1.5, 2.0]
    t.positions = np.linspace(q, q + 0.3, 5).tolist()
    t.velocities = t.accelerations = np.zeros((5, 6)).tolist()
    s.apply("PLAN_RESULT", p, 1.0)
    w = wrench_t()
    w.frame, w.force, w.torque, w.saturated = "ft_sensor", [0, 0, 8.0], [0.1, 0, 0], [False] * 6
    s.apply("FT_WRENCH", w, 1.0)
    gl = grasp_candidate_list_t()
    gl.frame = "base_link"
    for k in range(3):
        c = grasp_candidate_t()
        c.pose = pose_message(pose((0.5, -0.35 + 0.03 * k, 0.22), np.diag([1.0, -1.0, -1.0])))
        c.score, c.width, c.category = 0.9 - 0.3 * k, 0.04, "box"
        gl.candidates.append(c)
    gl.num_candidates = 3
    s.apply("GRASP_CANDIDATES", gl, 1.0)
    sk = skeleton_t()
    sk.frame, sk.body_id, sk.num_joints = "base_link", 1, 3
    sk.joint_names = ["shoulder_left", "elbow_left", "wrist_left"]
    sk.positions, sk.confidence = [[1.2, 0.4, 1.3], [1.05, 0.4, 1.15], [0.95, 0.38, 1.05]], [1.0] * 3
    s.apply("KINECT_SKELETON", sk, 1.0)
    d = depth_image_t()
    d.frame, d.width, d.height, d.row_stride = "kinect_depth_optical", 640, 480, 1280
    d.fx = d.fy = 525.0
    d.cx, d.cy, d.encoding, d.size, d.data = 320.0, 240.0, "mono16", 0, b""
    s.apply("KINECT_DEPTH", d, 1.0)
    h = node_status_t()
    h.name, h.state, h.message = "planner", node_status_t.STATE_RUNNING, ""
    s.apply("NODE_STATUS", h, 0.5)
    assert not s.refused, s.last_refusal
    return s


@pytest.fixture
def drawn(server, robot):
    state = full_state(robot)
    view = SceneView(server, robot)
    for label in LAYERS:                    # every layer shown, so every item is drawn
        view.set_layer(label, True)
    view.draw(state)
    return state, view


def test_every_item_is_drawn_into_a_handle_holding_the_state(drawn):
    state, view = drawn
    np.testing.assert_allclose(view.robot_joints_shown(), Q)
    cloud_handle = view.handle("/clouds/camera")
    assert cloud_handle.points.dtype == np.float32 and cloud_handle.points.shape == (5000, 3)
    np.testing.assert_allclose(cloud_handle.points, state.camera_cloud.xyz)
    plan = view.handle("/paths/plan")
    assert plan.points.shape == (4, 2, 3)
    np.testing.assert_allclose(plan.points[-1, 1], state.plan_tcp[-1], atol=1e-6)
    executed = view.handle("/paths/executed")
    np.testing.assert_allclose(executed.points[-1, 1], state.tcp[:3, 3], atol=1e-6)
    points = view.handle("/control_points/points")
    assert len(points.batched_positions) == len(state.control_points) > 0
    arrows = view.handle("/wrench/arrows")
    np.testing.assert_allclose(arrows.points[0, 0], state.wrench.origin, atol=1e-6)
    np.testing.assert_allclose(arrows.points[0, 1] - arrows.points[0, 0], 0.01 * state.wrench.force, atol=1e-6)
    assert len(view.handle("/grasps/axes").batched_positions) == 3
    assert view.handle("/skeleton/bones").points.shape == (2, 2, 3)
    assert set(view._obstacle_nodes["/obstacles"]) == {"ball", "box", "post", "table"}
    assert set(view._obstacle_nodes["/truth"]) == {"box", "thing"}
    assert set(view._frustums) == {"kinect"}
    fingers = [h.position for h in view._fingers]
    assert abs(fingers[0][1] - fingers[1][1]) == pytest.approx(0.03 + 0.008)   # width + a finger
    text = view.panel_text()
    assert "cycle 109" in text and "HOLD" in text and "planner" in text and "running" in text


def test_the_robot_frames_are_those_of_the_urdf_at_the_joints(drawn):
    """The draw turns only the actuated joints' frames: they must equal what yourdfpy places at Q."""
    import yourdfpy
    import workcell
    from workcell.geometry import quaternion_matrix
    from workcell.view.scene import URDF_FILE
    _, view = drawn
    urdf = yourdfpy.URDF.load(str(workcell.MODEL_DIR) + "/" + URDF_FILE, build_scene_graph=True,
                              load_meshes=True)
    urdf.update_cfg(Q)
    frames = view._urdf._joint_frames
    for joint, frame in zip(urdf.joint_map.values(), frames):
        T = urdf.get_transform(joint.child, joint.parent)
        Rf = quaternion_matrix(*frame.wxyz)
        np.testing.assert_allclose(Rf, T[:3, :3], atol=1e-6, err_msg=joint.name)
        np.testing.assert_allclose(frame.position, T[:3, 3], atol=1e-6, err_msg=joint.name)


def test_a_second_draw_with_nothing_changed_sends_nothing(drawn, sent):
    state, view = drawn
    draws = dict(view.draws)
    view.draw(state)
    assert sent["n"] == 0 and dict(view.draws) == draws


def test_a_new_status_resends_the_robot_and_panel_not_the_cloud(drawn, sent, robot):
    state, view = drawn
    draws = dict(view.draws)
    q = Q + 0.05
    state.apply("CONTROLLER_STATUS", status(robot, q, seq=500, filter_active=True), 1.05)
    view.draw(state)
    np.testing.assert_allclose(view.robot_joints_shown(), q)
    assert "cycle 500" in view.panel_text()
    assert view.draws["robot"] == draws["robot"] + 1 and view.draws["status"] == draws["status"] + 1
    assert view.draws["cloud"] == draws["cloud"] and view.draws["grasps"] == draws["grasps"]
    assert sent["n"] > 0


def test_a_hidden_layer_is_not_drawn_and_catches_up_when_shown(drawn, sent):
    state, view = drawn
    view.set_layer("clouds", False)
    assert not view.layer_visible("clouds") and view._toggles["clouds"].value is False
    assert not view._groups["clouds"].visible
    state.apply("KINECT_POINTS", cloud(np.array([[0.1, 0.2, 0.3], [0.2, 0.2, 0.3]])), 2.0)
    before = view.draws["cloud"]
    view.draw(state)
    assert view.draws["cloud"] == before
    view.set_layer("clouds", True)
    view.draw(state)
    assert view.draws["cloud"] == before + 1
    assert view.handle("/clouds/camera").points.shape == (2, 3)


def test_every_layer_has_a_toggle_that_hides_its_group(drawn):
    from viser._gui_handles import GuiEvent
    _, view = drawn
    for label, (node, _) in LAYERS.items():
        box = view._toggles[label]
        box.value = False                           # what a click in the browser sets ...
        for callback in box._impl.update_cb:        # ... and the callbacks viser then runs
            callback(GuiEvent(None, None, box))
        assert not view._groups[label].visible and view._groups[label].name == node


def test_an_obstacle_that_moved_keeps_its_handle_a_new_shape_replaces_it(drawn, robot):
    state, view = drawn
    handles = {k: v[1] for k, v in view._obstacle_nodes["/obstacles"].items()}
    state.apply("OBSTACLES", obstacles(sphere("ball", (0.9, 0.0, 0.5), 0.04),
                                       sphere("box", (0.5, -0.35, 0.1), 0.05)), 3.0)
    view.draw(state)
    nodes = view._obstacle_nodes["/obstacles"]
    assert set(nodes) == {"ball", "box"}
    assert nodes["ball"][1] is handles["ball"]
    np.testing.assert_allclose(nodes["ball"][1].position, [0.9, 0.0, 0.5])
    assert nodes["box"][1] is not handles["box"]


def test_bus_text_in_the_panel_is_escaped(drawn, robot):
    state, view = drawn
    m = status(robot, Q, seq=600)
    m.rejection, m.rejected_seq = "**bold** <script>", 7
    state.apply("CONTROLLER_STATUS", m, 4.0)
    view.draw(state)
    assert r"\*\*bold\*\* \<script\>" in view.panel_text()


def test_a_fresh_state_is_drawn_whole_and_clears_what_it_does_not_have(drawn, robot):
    """Playback draws a new CellState per seek: its versions start again from 0, and what it has
    not heard (yet) must not stay on screen from the previous one."""
    _, view = drawn
    fresh = CellState(robot)
    q = Q - 0.2
    fresh.apply("CONTROLLER_STATUS", status(robot, q, seq=42), 0.0)
    view.draw(fresh)
    np.testing.assert_allclose(view.robot_joints_shown(), q)
    assert "cycle 42" in view.panel_text() and "no heartbeats yet" in view.panel_text()
    assert not view._obstacle_nodes["/obstacles"] and not view._obstacle_nodes["/truth"]
    assert not view.handle("/clouds/camera").visible and not view.handle("/paths/plan").visible
    assert not view.handle("/wrench/arrows").visible and not view._frustums
    assert not view._fingers_frame.visible


def test_control_point_colours_run_from_red_at_contact_to_green_at_d0():
    from workcell.view.scene import distance_color
    np.testing.assert_array_equal(distance_color(-0.01, 0.15), [255, 0, 0])     # inside: red
    np.testing.assert_array_equal(distance_color(0.075, 0.15)[:2], [255, 200])  # d0 / 2: yellow
    np.testing.assert_array_equal(distance_color(0.15, 0.15), [0, 200, 0])      # at d0: green
