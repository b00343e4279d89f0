"""workcell.programming.run without a cell: the blended Cartesian path and its joint trajectory,
the Cartesian path's segment times."""
import math

import numpy as np
import pytest

from workcell import _core
from workcell.programming import keypoints as K
from workcell.programming import run as R

ROBOT = _core.Robot()
HOME = np.array([0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0])
T0 = ROBOT.frame_pose(HOME)


def at(dx, dy, dz, turn_z=0.0):
    T = T0.copy()
    c, s = math.cos(turn_z), math.sin(turn_z)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T[:3, :3]
    T[:3, 3] += [dx, dy, dz]
    return T


SQUARE = [at(0.1, 0, 0), at(0.1, 0.1, 0), at(0, 0.1, 0), at(0, 0, 0)]


def tcp_of(path):
    return np.array([ROBOT.frame_pose(q)[:3, 3] for q in path.q])


def test_the_blended_path_starts_at_the_joints_given_and_ends_at_the_last_pose():
    path = R.blended_joint_path(ROBOT, HOME, SQUARE, 0.1, 0.01)
    np.testing.assert_array_equal(path.q[0], HOME)
    np.testing.assert_allclose(ROBOT.frame_pose(path.q[-1]), SQUARE[-1], atol=1e-6)
    assert np.all(path.qd[0] == 0) and np.all(path.qd[-1] == 0)
    assert path.time[0] == 0 and np.all(np.diff(path.time) > 0)
    assert len(path.time) <= R.MAX_KNOTS


def test_corners_are_cut_by_at_most_the_blend_bound_and_lines_are_followed():
    poly = np.vstack([T0[:3, 3]] + [T[:3, 3] for T in SQUARE])
    for blend in (0.005, 0.02):
        path = R.blended_joint_path(ROBOT, HOME, SQUARE, 0.1, blend)
        off = K.distance_to_polyline(tcp_of(path), poly)
        bound = blend * math.sin(math.pi / 4) / 2  # a right-angle corner: d sin(90 / 2) / 2
        assert off.max() <= bound + 2e-4, (blend, off.max(), bound)
        assert off.max() >= 0.5 * bound      # the corner really is cut (a blend, not a stop)
    # blend 0 on this path: the lines exactly.
    sharp = R.blended_joint_path(ROBOT, HOME, SQUARE, 0.1, 1e-9)
    assert K.distance_to_polyline(tcp_of(sharp), poly).max() < 2e-4


def test_the_blended_path_runs_at_the_speed_asked_between_its_ends():
    path = R.blended_joint_path(ROBOT, HOME, SQUARE, 0.1, 0.01)
    p = tcp_of(path)
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(path.time)
    assert v.max() == pytest.approx(0.1, rel=0.03)
    middle = v[len(v) // 4: 3 * len(v) // 4]
    assert middle.min() > 0.09  # no stop at the corners
    # The time: the length at 0.1 m/s and the raised-cosine ramps (each costs half its time).
    length = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
    assert length < 0.4   # the blends are shorter than the corners
    ramp = math.pi / 2 * 0.1 / R.ACCELERATION
    assert path.time[-1] == pytest.approx(length / 0.1 + ramp, abs=0.03)


def test_a_fast_path_is_slowed_to_the_joint_speed_limits():
    path = R.blended_joint_path(ROBOT, HOME, SQUARE, 1.0, 0.01)
    limit = R.JOINT_SPEED_FRACTION * np.asarray(ROBOT.model.velocity_limits)
    assert path.slowed >= 1.0
    assert np.all(np.abs(path.qd) <= limit * 1.0001)


def test_a_turn_on_the_spot_is_a_path_too():
    path = R.blended_joint_path(ROBOT, HOME, [at(0, 0, 0, math.radians(20))], 0.1, 0.01)
    assert np.linalg.norm(tcp_of(path) - T0[:3, 3], axis=1).max() < 2e-4
    turned = math.radians(20) / R.ANGULAR_SPEED
    assert path.time[-1] >= turned
    assert abs(path.q[-1][5] - path.q[0][5]) == pytest.approx(math.radians(20), abs=1e-3)


def test_a_pose_out_of_reach_is_refused_before_anything_moves():
    with pytest.raises(R.RunError, match="out of reach"):
        R.blended_joint_path(ROBOT, HOME, [at(2.0, 0, 0)], 0.1, 0.0)


def test_segment_times_keep_the_quintic_peak_within_the_speed():
    poses = [T0, at(0.1, 0, 0), at(0.1, 0.05, 0), at(0.1, 0.05, 0, math.radians(30))]
    times = R.segment_times(poses, 0.1)
    h = np.diff([0.0] + times)
    assert h[0] == pytest.approx(1.875 * 0.1 / 0.1)
    assert h[1] == pytest.approx(1.875 * 0.05 / 0.1)
    assert h[2] == pytest.approx(1.875 * math.radians(30) / R.ANGULAR_SPEED)


def test_a_long_path_is_run_in_parts_that_fit_one_trajectory():
    zigzag = [at(0.1 * (k % 2), 0.01 * k, 0) for k in range(1, 40)]   # ~4 m at 0.1 m/s: 40 s
    parts = R.chunks(T0, zigzag, 0.1)
    assert len(parts) >= 4 and sum(len(p) for p in parts) == len(zigzag)
    assert all(a is b for a, b in zip([T for p in parts for T in p], zigzag))  # in order, none lost
    start = HOME
    for part in parts:
        path = R.blended_joint_path(ROBOT, start, part, 0.1, 0.004)
        assert len(path.time) <= R.MAX_KNOTS and np.diff(path.time).max() <= R.MAX_SAMPLE_DT + 1e-9
        start = path.q[-1]
    # A short path is one part.
    assert len(R.chunks(T0, SQUARE, 0.1)) == 1
