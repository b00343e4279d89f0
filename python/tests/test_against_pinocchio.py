"""The core agrees with Pinocchio loading the same URDF (FK, Jacobians, M, RNEA) to 1e-9."""
import os

import numpy as np
import pinocchio as pin  # a pinned reference (requirements.lock): missing, it fails the run
import pytest

import workcell
from conftest import random_configuration

URDF = os.path.join(workcell.MODEL_DIR, "lrmate200id7l.urdf")


@pytest.fixture(scope="module")
def reference():
    model = pin.buildModelFromUrdf(URDF)
    model.gravity.linear = np.array([0.0, 0.0, -9.81])
    return model, model.createData()


def configurations(robot, n=200, seed=5):
    rng = np.random.default_rng(seed)
    return [random_configuration(robot.model, rng) for _ in range(n)]


def test_forward_kinematics_of_every_frame(robot, reference):
    model, data = reference
    for q in configurations(robot):
        pin.framesForwardKinematics(model, data, q)
        for name in robot.model.frame_names:
            expected = data.oMf[model.getFrameId(name)].homogeneous
            assert np.abs(robot.frame_pose(q, name) - expected).max() < 1e-9, name


def test_frame_jacobians(robot, reference):
    model, data = reference
    for q in configurations(robot):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        for name in ("tcp", "link_4", "ft_sensor"):
            expected = pin.getFrameJacobian(model, data, model.getFrameId(name), pin.LOCAL_WORLD_ALIGNED)
            assert np.abs(robot.frame_jacobian(q, name) - expected).max() < 1e-9, name


def test_mass_matrix(robot, reference):
    model, data = reference
    for q in configurations(robot):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert np.abs(robot.mass_matrix(q) - M).max() < 1e-9


def test_rnea_and_gravity(robot, reference):
    model, data = reference
    rng = np.random.default_rng(9)
    for q in configurations(robot):
        qd, qdd = rng.normal(size=6) * 2, rng.normal(size=6) * 5
        assert np.abs(robot.rnea(q, qd, qdd) - pin.rnea(model, data, q, qd, qdd)).max() < 1e-9
        assert np.abs(robot.gravity_torque(q) - pin.computeGeneralizedGravity(model, data, q)).max() < 1e-9
        expected_c = pin.rnea(model, data, q, qd, np.zeros(6)) - pin.computeGeneralizedGravity(model, data, q)
        assert np.abs(robot.coriolis_torque(q, qd) - expected_c).max() < 1e-9
