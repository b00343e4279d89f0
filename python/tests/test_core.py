"""workcell._core from Python: the same model as C++, numpy in and out, clear errors."""
import math
import os

import numpy as np
import pytest

import workcell
from workcell import _core
from conftest import random_configuration


def test_import_and_model_facts(robot):
    m = robot.model
    assert m.dof == 6
    assert m.joint_names == [f"joint_{i}" for i in range(1, 7)]
    assert m.tool_frame == "tcp"
    assert np.allclose(np.degrees(m.upper_limits), [170, 145, 213, 190, 125, 360], atol=1e-4)
    assert np.allclose(np.degrees(m.velocity_limits), [370, 310, 410, 550, 545, 1000], atol=1e-4)
    assert len(m.capsules) == 6
    assert m.encoder_counts_per_rev == [1048576] * 6


def test_zero_pose_flange(robot):
    T = robot.frame_pose(np.zeros(6), "flange")
    assert np.allclose(T[:3, 3], [0.55, 0.0, 0.805], atol=1e-12)
    assert np.allclose(T[:3, :3], np.eye(3), atol=1e-12)


def test_ik_round_trip(robot, rng):
    for _ in range(200):
        q = random_configuration(robot.model, rng)
        T = robot.frame_pose(q)
        solutions = robot.ik_all(T)
        assert solutions.shape[1:] == (6,) and len(solutions) > 0, q
        for s in solutions:  # one solution per row
            assert np.linalg.norm(robot.frame_pose(s)[:3, 3] - T[:3, 3]) < 1e-9
        assert np.linalg.norm(robot.ik_nearest(T, q) - q) < 1e-9


def test_unreachable_pose_gives_none(robot):
    T = np.eye(4)
    T[0, 3] = 3.0
    assert len(robot.ik_all(T)) == 0
    assert robot.ik_nearest(T, np.zeros(6)) is None


def test_ik_all_rows_and_workspace_reuse(robot, rng):
    # One (k x 6) float64 array per call, a solution per row; consecutive calls (which reuse the
    # robot's IK buffers) do not alias or disturb each other's results.
    q1, q2 = random_configuration(robot.model, rng), random_configuration(robot.model, rng)
    T1, T2 = robot.frame_pose(q1), robot.frame_pose(q2)
    a = robot.ik_all(T1)
    a_copy = a.copy()
    b = robot.ik_all(T2)
    assert a.dtype == np.float64 and a.ndim == 2 and a.shape[1] == 6
    assert np.array_equal(a, a_copy)
    assert np.min(np.linalg.norm(a - q1, axis=1)) < 1e-9
    assert np.min(np.linalg.norm(b - q2, axis=1)) < 1e-9


def test_argument_forms(robot, rng):
    # Frames by name or index (Python or numpy integer) agree; other types and bad indices raise.
    q = random_configuration(robot.model, rng)
    i = robot.model.frame_id("flange")
    T = robot.frame_pose(q, "flange")
    assert np.array_equal(robot.frame_pose(q, i), T)
    assert np.array_equal(robot.frame_pose(q, np.int64(i)), T)
    assert np.array_equal(robot.frame_jacobian(q, i), robot.frame_jacobian(q, "flange"))
    assert np.array_equal(robot.frame_pose(q), robot.frame_pose(q, "tcp"))
    with pytest.raises(ValueError, match="frame index 99 out of range"):
        robot.frame_pose(q, 99)
    with pytest.raises(TypeError):
        robot.frame_pose(q, 1.5)
    # Vectors that are not contiguous float64 arrays are converted (a copy), with the same result.
    strided = np.zeros(12)
    strided[::2] = q
    for form in (list(q), tuple(q), strided[::2]):
        assert np.array_equal(robot.frame_pose(form, "flange"), T)
    q32 = q.astype(np.float32)
    assert np.array_equal(robot.frame_pose(q32, "flange"), robot.frame_pose(q32.astype(np.float64), "flange"))
    assert np.array_equal(robot.gravity_torque(np.zeros(6, dtype=int)), robot.gravity_torque(np.zeros(6)))
    # Poses in either memory layout give the same IK.
    Tt = robot.frame_pose(q)
    assert np.array_equal(robot.ik_all(np.ascontiguousarray(Tt)), robot.ik_all(np.asfortranarray(Tt)))
    assert np.array_equal(robot.ik_nearest(np.ascontiguousarray(Tt), q), robot.ik_nearest(np.asfortranarray(Tt), q))
    assert np.array_equal(robot.ik_all(Tt.tolist()), robot.ik_all(Tt))


def test_dynamics_identity(robot, rng):
    q = random_configuration(robot.model, rng)
    qd, qdd = rng.normal(size=6), rng.normal(size=6)
    M = robot.mass_matrix(q)
    tau = robot.rnea(q, qd, qdd)
    assert np.allclose(tau, M @ qdd + robot.coriolis_torque(q, qd) + robot.gravity_torque(q), atol=1e-10)
    tau_m = robot.motor_torque(q, np.zeros(6), np.zeros(6))
    assert np.allclose(tau_m, robot.gravity_torque(q) / robot.model.gear_ratio, atol=1e-12)


@pytest.mark.parametrize("bad, fragment", [
    (np.zeros(5), "expected 6 joint values, got 5"),
    (np.array([0, 0, np.nan, 0, 0, 0.0]), "joint_3"),
    (np.array([0, 0, 0, np.inf, 0, 0.0]), "joint_4"),
])
def test_bad_joint_vectors_raise_value_error(robot, bad, fragment):
    for call in (lambda: robot.frame_pose(bad), lambda: robot.rnea(bad, np.zeros(6), np.zeros(6)),
                 lambda: robot.mass_matrix(bad), lambda: robot.frame_jacobian(bad),
                 lambda: robot.ik_nearest(np.eye(4), bad)):
        with pytest.raises(ValueError, match=fragment.replace("(", r"\(")):
            call()


def test_bad_pose_and_frame(robot):
    with pytest.raises(ValueError, match="rigid transform"):
        robot.ik_all(np.ones((4, 4)))
    with pytest.raises(ValueError, match="'wrist_cam'"):
        robot.frame_pose(np.zeros(6), "wrist_cam")


def test_malformed_model_files_name_file_and_field(tmp_path):
    d = workcell.MODEL_DIR
    urdf = os.path.join(d, "lrmate200id7l.urdf")
    drive = os.path.join(d, "lrmate200id7l_drivetrain.yaml")
    coll = os.path.join(d, "lrmate200id7l_collision.yaml")
    bad = tmp_path / "drive.yaml"
    bad.write_text(open(drive).read().replace("gear_ratio:             [120.0, 120.0, 100.0, 80.0, 80.0, 50.0]",
                                              "gear_ratio: [120.0, 120.0]"))
    with pytest.raises(ValueError, match=r"drive\.yaml:\d+: field 'gear_ratio': must be a list of 6 numbers, got 2"):
        _core.RobotModel.load(urdf, str(bad), coll)
    trunc = tmp_path / "robot.urdf"
    trunc.write_text(open(urdf).read()[:3000])
    with pytest.raises(ValueError, match=r"robot\.urdf:\d+: malformed XML"):
        _core.RobotModel.load(str(trunc), drive, coll)


def test_obstacle_distance_and_gradient(robot, rng):
    q = np.array([0.0, 0.2, 0.1, 0.0, -0.5, 0.0])
    tcp = robot.frame_pose(q)[:3, 3]
    sphere = _core.Obstacle.sphere(tcp + np.array([0.0, 0.0, -0.25]), 0.05)
    results = robot.distances(q, [sphere])
    assert len(results) == robot.model.dof
    nearest = min(results, key=lambda r: r.distance)
    assert 0.0 < nearest.distance < 0.25
    with pytest.raises(ValueError, match="radius"):
        _core.Obstacle.sphere([0, 0, 0], -1.0)
    # Gradient against central differences.
    capsule = int(np.argmin([r.distance for r in results]))
    _, grad = robot.distance_gradient(q, capsule, sphere)
    h = 1e-6
    fd = np.zeros(6)
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        fd[j] = (robot.distances(q + e, [sphere])[capsule].distance -
                 robot.distances(q - e, [sphere])[capsule].distance) / (2 * h)
    assert np.allclose(grad, fd, atol=1e-6)
