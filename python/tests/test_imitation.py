"""Tests of workcell.programming.imitation (thesis section 3.2): the mappings (3.1)-(3.3) against
hand-computed cases, the low-pass, the delay compensation on a delayed noisy signal, held targets
on dropped joints, clipping, and the skeleton message checks. On arrays: no bus, no cell."""
import math

import numpy as np
import pytest

from workcell import lcmtypes
from workcell.programming import imitation as im

UPPER, FOREARM, WRIST = 0.29, 0.34, 0.25   # m: shoulder-elbow, elbow-hand, elbow-wrist


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


# A camera-like frame: the body frame seen from a sensor turned 0.7 rad and 2 m away, z not up.
SENSOR = rot_z(0.7) @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
SENSOR_ORIGIN = np.array([2.0, -0.5, 0.3])


def body_skeleton(q1, q2, t=0.0, yaw=0.0, confidence=1.0):
    """A skeleton whose left arm has the sagittal angles (q1, q2) in the body frame, reported in
    a sensor frame (so that nothing depends on the tracker's frame)."""
    R = rot_z(yaw)
    body = {
        im.HIP_CENTER: np.array([0.0, 0.0, 0.95]),
        im.SHOULDER_CENTER: np.array([0.0, 0.0, 1.45]),
        im.HIP_LEFT: np.array([0.0, 0.10, 0.90]),
        im.HIP_RIGHT: np.array([0.0, -0.10, 0.90]),
        im.SHOULDER_LEFT: np.array([0.0, 0.19, 1.42]),
    }
    s = body[im.SHOULDER_LEFT]
    e = s + UPPER * np.array([math.cos(q1), 0.0, math.sin(q1)])
    d = np.array([math.cos(q1 + q2), 0.0, math.sin(q1 + q2)])
    body[im.ELBOW_LEFT], body[im.WRIST_LEFT], body[im.HAND_LEFT] = e, e + WRIST * d, e + FOREARM * d
    positions = {k: SENSOR.T @ (R @ v - SENSOR_ORIGIN) for k, v in body.items()}
    conf = {k: (confidence if k == im.ELBOW_LEFT else 1.0) for k in positions}
    return im.Skeleton(t, positions, conf)


# ---- the body frame and the mappings ---------------------------------------------------------------

def test_body_axes_recover_the_persons_frame_in_any_sensor_frame():
    sk = body_skeleton(-1.0, 0.5, yaw=0.3)
    R = im.body_axes(sk.positions)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    # forward, left, up of a person turned 0.3 rad, seen in the sensor frame
    np.testing.assert_allclose(SENSOR @ R, rot_z(0.3), atol=1e-12)


def test_sagittal_angles_hand_computed():
    # (3.2)-(3.3): arm hanging straight down; upper arm forward, forearm up; a general case.
    for q1, q2 in ((-math.pi / 2, 0.0), (0.0, math.pi / 2), (-0.8, 0.95), (-1.2, 1.4)):
        sk = body_skeleton(q1, q2, yaw=-0.4)
        np.testing.assert_allclose(im.sagittal_angles(im.body_axes(sk.positions), sk.positions), [q1, q2], atol=1e-12)
    # The upper arm forward and horizontal, the forearm turned down past the upper arm's line:
    # q2 is negative, wrapped into (-pi, pi].
    sk = body_skeleton(0.0, -0.3)
    assert im.sagittal_angles(im.body_axes(sk.positions), sk.positions)[1] == pytest.approx(-0.3)


def test_sagittal_projection_ignores_the_sideways_component():
    # Abduction moves the elbow and the hand sideways (+y, left); the sagittal angles see the
    # projection on forward-up: elbow at (x, y, z) from the shoulder -> atan2(z, x).
    sk = body_skeleton(-1.0, 0.5)
    R = im.body_axes(sk.positions)
    shift = SENSOR.T @ np.array([0.0, 0.08, 0.0])
    for name in (im.ELBOW_LEFT, im.WRIST_LEFT, im.HAND_LEFT):
        sk.positions[name] = sk.positions[name] + shift
    np.testing.assert_allclose(im.sagittal_angles(R, sk.positions), [-1.0, 0.5], atol=1e-12)


def test_sagittal_mapping_onto_j2_j3():
    m = im.SagittalMapping(reference=(-0.8, 0.9), scale=(1.0, 0.5), sign=(1.0, -1.0))
    q = m.robot_joints([-0.5, 1.3])
    np.testing.assert_allclose(q, [0.0, 0.3, -0.2, 0.0, -math.pi / 2, 0.0], atol=1e-12)
    np.testing.assert_allclose(m.robot_velocities([1.0, 2.0]), [0, 1.0, -1.0, 0, 0, 0])
    np.testing.assert_allclose(m.robot_joints(np.array([[-0.8, 0.9]] * 3)), [im.HOME] * 3, atol=1e-12)
    with pytest.raises(ValueError):
        im.SagittalMapping(scale=(0.0, 1.0))


def test_kinematic_mapping_3_1_and_clipping():
    m = im.KinematicMapping(scale=0.5, offset=(0.1, 0.0, 0.2), box_min=(0.2, -0.3, 0.2), box_max=(0.6, 0.3, 0.6))
    # p_d = offset + scale (p_h - p_c): hand 0.4 m forward, 0.2 left, 0.3 up of the hip centre
    p, clipped = m.map([0.4, 0.2, 0.3])
    np.testing.assert_allclose(p, [0.3, 0.1, 0.35])
    assert not clipped.any()
    p, clipped = m.map([1.4, -1.0, 0.3])
    np.testing.assert_allclose(p, [0.6, -0.3, 0.35])
    assert clipped.tolist() == [True, True, False]
    # In a skeleton: (3.1) is taken in the body frame, whatever frame the sensor reports.
    sk = body_skeleton(0.0, 0.0, yaw=0.5)
    rel = im.hand_relative(im.body_axes(sk.positions), sk.positions)
    np.testing.assert_allclose(rel, [UPPER + FOREARM, 0.19, 0.47], atol=1e-12)
    # fit: the mean hand goes to the centre asked for
    m.fit([[0.3, 0.2, 0.3], [0.5, 0.2, 0.5]], centre=[0.45, 0.0, 0.4])
    np.testing.assert_allclose(m.unclipped([0.4, 0.2, 0.4]), [0.45, 0.0, 0.4])
    with pytest.raises(ValueError):
        im.KinematicMapping(box_min=(0, 0, 0), box_max=(1, -1, 1))


# ---- filters -------------------------------------------------------------------------------------

def test_lowpass_step_and_delay():
    f = im.LowPass(cutoff_hz=2.0)
    tau = 1 / (2 * math.pi * 2.0)
    f.update(0.0, [0.0])
    assert f.update(tau, [1.0])[0] == pytest.approx(1 - math.exp(-1))
    # on a ramp its output trails by tau (its delay), less the half sample its hold of the new
    # input over the interval gains
    t = np.arange(0, 3, 0.01)
    y = im.LowPass(2.0).filter(t, t[:, None])[:, 0]
    assert t[-1] - y[-1] == pytest.approx(tau - 0.005, rel=1e-2)
    with pytest.raises(ValueError):
        im.LowPass(0.0)


def delayed_noisy(delay=0.1, noise=0.002, rate=30.0, seconds=20.0, seed=0):
    """A person-like joint angle (two sines, incommensurate periods, peak ~1.2 rad/s), sampled at
    `rate`, reported `delay` s late with noise: (times, reported, truth at the times)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds, 1 / rate)
    f = lambda x: 0.4 * np.sin(2 * np.pi * x / 4.0) + 0.2 * np.sin(2 * np.pi * x / (4.0 * 0.618) + 1.0)
    return t, f(t - delay) + noise * rng.standard_normal(t.size), f(t)


def test_prediction_compensates_the_delay_five_times_better():
    t, seen, truth = delayed_noisy()
    kf = im.KalmanPredictor(1, measurement_std=0.005, noise_psd=5.0)
    predicted = []
    for ti, z in zip(t, seen):
        kf.update(ti, [z])
        predicted.append(kf.predict(0.1)[0][0])
    late = t > 2.0
    uncompensated = im.rms(seen[late] - truth[late])
    compensated = im.rms(np.array(predicted)[late] - truth[late])
    print(f"delay 0.1 s, noise 2 mm-like: RMS {uncompensated:.4f} rad uncompensated, {compensated:.4f} predicted")
    assert compensated * 5 <= uncompensated


def test_predictor_orders_against_their_own_models():
    """The process noise and transition of each order: a noise-free polynomial of the order's
    degree is predicted 0.1 s ahead almost exactly by its own order, not by the order below
    (constant jerk on a cubic, constant acceleration on a parabola)."""
    t = np.arange(0, 2, 1 / 30)
    for order, signal in ((3, lambda x: 0.3 * x ** 3), (2, lambda x: 0.5 * x ** 2)):
        errors = []
        for k in (order - 1, order):
            kf = im.KalmanPredictor(1, measurement_std=1e-4, noise_psd=1.0, order=k)
            for ti in t:
                kf.update(ti, [signal(ti)])
            errors.append(abs(kf.predict(0.1)[0][0] - signal(t[-1] + 0.1)))
        assert errors[1] < 1e-5 < errors[0], (order, errors)
    kf = im.KalmanPredictor(1, 0.01, 1.0, order=3)
    kf.update(0.0, [1.0])
    kf.update(0.1, [1.0])                         # the process noise is symmetric positive definite
    assert np.all(np.linalg.eigvalsh(kf._process(0.05)[0]) > 0) and np.allclose(kf._process(0.05)[0], kf._process(0.05)[0].T)
    with pytest.raises(ValueError):
        im.KalmanPredictor(1, 0.01, 1.0, order=4)


def test_predictor_velocity_and_reset_after_a_gap():
    kf = im.KalmanPredictor(2, measurement_std=1e-4, noise_psd=1.0, reset_after=0.5)
    for k in range(60):
        kf.update(k / 30, [0.5 * k / 30, -1.0])
    q, qd = kf.predict(0.1)
    np.testing.assert_allclose(qd, [0.5, 0.0], atol=1e-3)
    np.testing.assert_allclose(q, [0.5 * (59 / 30 + 0.1), -1.0], atol=1e-3)
    kf.update(59 / 30 + 1.0, [7.0, 7.0])   # after a second without a frame: what it knew is no guide
    q, qd = kf.predict(0.1)
    np.testing.assert_allclose(q, [7.0, 7.0])
    np.testing.assert_allclose(qd, [0.0, 0.0])


# ---- the imitator --------------------------------------------------------------------------------

def test_dynamic_imitator_holds_the_last_good_target_on_a_dropped_joint():
    imitator = im.Imitator("dynamic", settings=im.PredictorSettings(latency=0.1))
    for k in range(30):
        target = imitator.update(body_skeleton(-0.8 + 0.3 * k / 30, 0.95, t=k / 30))
    assert target is not None and not target.held
    good = target
    held = imitator.update(body_skeleton(-0.2, 1.5, t=1.0, confidence=0.0))   # the elbow not tracked
    assert held.held and imitator.held == 1
    np.testing.assert_array_equal(held.joints, good.joints)
    np.testing.assert_array_equal(held.velocities, np.zeros(6))
    # the robot's J2 follows the person's q1 (scale 1, reference -0.8): moving at 0.3 rad/s
    assert good.joints[1] == pytest.approx(0.3 * 29 / 30 + 0.3 * 0.1, abs=0.02)
    assert good.velocities[1] == pytest.approx(0.3, abs=0.05)
    np.testing.assert_allclose(good.joints[[0, 3, 4, 5]], im.HOME[[0, 3, 4, 5]])
    # the Kinect's "inferred" (0.5) is used by default, a stricter threshold holds it
    assert not imitator.update(body_skeleton(-0.2, 1.5, t=1.1, confidence=0.5)).held
    strict = im.Imitator("dynamic", min_confidence=0.9)
    assert strict.update(body_skeleton(-0.8, 0.9, confidence=0.5)) is None   # nothing good yet: no target


def test_dynamic_imitator_filters_the_upper_arm_and_the_forearms_absolute_angle():
    """The channels are q1d and q1d + q2d (independent noises): a forearm held level while the
    upper arm swings is a still channel, and J3 = q2d moves against J2 exactly."""
    imitator = im.Imitator("dynamic", settings=im.PredictorSettings(latency=0.1))
    for k in range(45):
        q1 = -0.8 + 0.3 * k / 30
        target = imitator.update(body_skeleton(q1, 0.4 - q1, t=k / 30))   # forearm at 0.4 rad absolute
    np.testing.assert_allclose(imitator.predictor.x[:, 0], [q1, 0.4], atol=2e-3)
    np.testing.assert_allclose(imitator.predictor.x[:, 1], [0.3, 0.0], atol=0.02)
    assert target.velocities[2] == pytest.approx(-target.velocities[1], abs=1e-9)
    assert target.joints[1] + target.joints[2] == pytest.approx(0.4 + 0.8 - 0.95, abs=2e-3)


def test_uncompensated_imitator_reports_the_late_value():
    imitator = im.Imitator("dynamic", compensate=False)
    for k in range(30):
        target = imitator.update(body_skeleton(-0.8 + 0.3 * k / 30, 0.95, t=k / 30))
    assert target.joints[1] == pytest.approx(0.3 * 29 / 30, abs=0.01)


def test_target_between_frames_is_the_prediction_for_that_time():
    """target_at(t): the last frame's estimate predicted to t (latency + the time since the frame),
    not the frame's target held; none before a first frame or once the frames stopped."""
    imitator = im.Imitator("dynamic", settings=im.PredictorSettings(latency=0.1))
    late = im.Imitator("dynamic", compensate=False)
    assert imitator.target_at(0.0) is None
    for k in range(30):
        frame = body_skeleton(-0.8 + 0.3 * k / 30, 0.95, t=k / 30)
        at_frame = imitator.update(frame)
        late.update(frame)
    t = 29 / 30 + 0.02
    between = imitator.target_at(t)
    assert between.t == t and not between.held
    # 0.3 rad/s: 0.12 s ahead of the frame's person, 6 mrad beyond the frame's own target
    assert between.joints[1] == pytest.approx(0.3 * (29 / 30 + 0.12), abs=0.005)
    assert between.joints[1] - at_frame.joints[1] == pytest.approx(0.3 * 0.02, abs=1e-3)
    # without compensation: the frame's estimate, wherever the tick falls
    np.testing.assert_allclose(late.target_at(t).joints, late.last.joints)
    assert late.target_at(t).joints[1] == pytest.approx(0.3 * 29 / 30, abs=0.01)
    assert imitator.target_at(29 / 30 + imitator.max_age + 0.01) is None    # the skeletons stopped
    imitator.update(body_skeleton(-0.2, 1.5, t=1.0, confidence=0.0))      # held ...
    held = imitator.target_at(1.02)                                         # ... between frames too
    assert held.held and np.all(held.velocities == 0)


def test_kinematic_imitator_clips_and_solves_the_ik():
    _core = pytest.importorskip("workcell._core")
    robot = _core.Robot()
    imitator = im.Imitator("kinematic", robot=robot)
    # The arm straight forward and up: the mapped hand is far above the box -> clipped in z.
    for k in range(10):
        target = imitator.update(body_skeleton(0.9, 0.0, t=k / 30))
    assert imitator.clipped == 10
    assert target.clipped.tolist() == [False, False, True]
    assert target.tcp[2] == pytest.approx(imitator.kinematic.box_max[2])
    T = robot.frame_pose(target.joints)
    np.testing.assert_allclose(T[:3, 3], target.tcp, atol=1e-6)
    np.testing.assert_allclose(T[:3, :3], imitator.tool, atol=1e-6)   # the fixed tool orientation
    with pytest.raises(ValueError):
        im.Imitator("kinematic")          # no robot for the IK
    with pytest.raises(ValueError):
        im.Imitator("scara")


# ---- the message -----------------------------------------------------------------------------------

def message(names=None, nan=False):
    names = names or ["hip_center", "spine", "shoulder_center", "head", "shoulder_left", "elbow_left", "wrist_left",
                      "hand_left", "shoulder_right", "elbow_right", "wrist_right", "hand_right", "hip_left",
                      "knee_left", "ankle_left", "foot_left", "hip_right", "knee_right", "ankle_right", "foot_right"]
    m = lcmtypes.skeleton_t()
    m.utime, m.seq, m.frame, m.body_id = 2_000_000, 7, "kinect_depth_optical", 1
    m.num_joints = len(names)
    m.joint_names = list(names)
    m.positions = [[0.1 * i, 0.0, 2.0] for i in range(len(names))]
    m.confidence = [1.0] * len(names)
    if nan:
        m.positions[5][1] = float("nan")
    return m


def test_skeleton_message_read_and_refused():
    sk = im.skeleton_from_message(message())
    assert sk.t == 2.0
    np.testing.assert_allclose(sk.positions["hand_left"], [0.7, 0.0, 2.0])
    with pytest.raises(im.SkeletonError, match="no joint .*hand_left"):
        im.skeleton_from_message(message(names=["hip_center", "shoulder_center"]))
    with pytest.raises(im.SkeletonError, match="elbow_left is not a finite"):
        im.skeleton_from_message(message(nan=True))
    m = message()
    m.num_joints = 21
    with pytest.raises(im.SkeletonError, match="num_joints 21"):
        im.skeleton_from_message(m)


def test_predictor_settings_follow_the_noise():
    s = im.PredictorSettings.for_noise(0.001, latency=0.2)
    assert (s.latency, s.position_std) == (0.2, pytest.approx(0.001))
    np.testing.assert_allclose(s.angle_std, 0.5 * np.asarray(im.PredictorSettings().angle_std))
    np.testing.assert_allclose(im.PredictorSettings.for_noise(0.002).angle_std, im.PredictorSettings().angle_std)
    assert min(im.PredictorSettings.for_noise(0.0).angle_std) > 0   # floored: a noise-free skeleton still needs a filter


# ---- the node, without a bus -------------------------------------------------------------------------

class FakeNode:
    def __init__(self):
        self.handlers = {}

    def subscribe(self, channel, msg_cls, handler):
        self.handlers[channel] = handler
        return channel

    def unsubscribe(self, sub):
        self.handlers.pop(sub)


class FakeStream:
    def __init__(self):
        self.sent = []

    def send(self, message):
        self.sent.append(message)
        return message


def arm_message(q1, q2, utime, seq, confidence=1.0):
    """A skeleton_t of body_skeleton(q1, q2) with every used joint (others absent: not needed)."""
    sk = body_skeleton(q1, q2, confidence=confidence)
    m = message(names=list(sk.positions))
    m.utime, m.seq = utime, seq
    m.positions = [[float(x) for x in sk.positions[n]] for n in m.joint_names]
    m.confidence = [sk.confidence[n] for n in m.joint_names]
    return m


def test_node_streams_the_prediction_on_each_tick_between_frames():
    from workcell.programming.imitation_node import ImitationNode
    node, stream = FakeNode(), FakeStream()
    imitation = ImitationNode(node, stream, im.Imitator("dynamic"), tick_channel="CONTROLLER_STATUS")
    frame, tick = node.handlers["KINECT_SKELETON"], node.handlers["CONTROLLER_STATUS"]
    tick(lcmtypes.controller_status_t())              # before a first frame (and utime 0): nothing
    for k in range(30):
        frame(arm_message(-0.8 + 0.3 * k / 30, 0.95, utime=1_000_000 + 33_333 * k, seq=k))
    assert len(stream.sent) == 30
    status = lcmtypes.controller_status_t()
    status.utime = 1_000_000 + 33_333 * 29 + 20_000
    tick(status)
    assert len(stream.sent) == 31 and stream.sent[-1].utime == status.utime   # stamped with the tick
    assert stream.sent[-1].joints[1] - stream.sent[-2].joints[1] == pytest.approx(0.3 * 0.02, abs=1e-3)
    status.utime += 200_000                         # 0.2 s without a frame: the skeletons stopped
    tick(status)
    assert len(stream.sent) == 31
    imitation.close()
    assert not node.handlers


def test_imitation_controller_config_is_the_shipped_one_with_the_stream_profile(tmp_path):
    import yaml
    from workcell import paths
    from workcell.programming import imitation_node
    shipped = yaml.safe_load(paths.CONTROLLER_CONFIG.read_text())
    written = yaml.safe_load(imitation_node.imitation_controller_config(tmp_path).read_text())
    for key, value in imitation_node.STREAM_PROFILE.items():
        assert written["stream"][key] == value != shipped["stream"][key]
    written["stream"] = {k: v for k, v in written["stream"].items() if k not in imitation_node.STREAM_PROFILE}
    shipped["stream"] = {k: v for k, v in shipped["stream"].items() if k not in imitation_node.STREAM_PROFILE}
    assert written == shipped
    assert 0 < written["stream"].get("jerk_time", 0.05) and imitation_node.STREAM_PROFILE["speed_fraction"] <= 1


def test_node_streams_one_joint_target_per_frame_and_skips_unreadable_ones():
    from workcell.programming.imitation_node import ImitationNode
    node, stream = FakeNode(), FakeStream()
    imitation = ImitationNode(node, stream, im.Imitator("dynamic"))
    handler = node.handlers["KINECT_SKELETON"]
    for k in range(5):
        handler(arm_message(-0.8 + 0.01 * k, 0.95, utime=1_000_000 + 33_333 * k, seq=k))
    bad = message(nan=True)
    handler(bad)                                     # a NaN joint: counted, nothing sent
    handler(arm_message(-0.7, 0.95, utime=1_200_000, seq=6, confidence=0.0))   # held
    assert imitation.unreadable == 1 and "not a finite" in imitation.last_error
    assert len(stream.sent) == 6
    last = stream.sent[-1]
    assert last.kind == lcmtypes.teleop_target_t.TARGET_JOINTS and last.deadman
    assert last.utime == 1_200_000                   # the frame's time: the prediction is for it
    assert last.num_joints == 6 and list(last.joint_velocities) == [0.0] * 6   # held: at rest
    assert list(last.joints) == list(stream.sent[-2].joints)
    imitation.sending = False                        # the trial's end: frames no longer sent
    handler(arm_message(-0.6, 0.95, utime=1_233_333, seq=7))
    assert len(stream.sent) == 6
    imitation.close()
    assert not node.handlers
