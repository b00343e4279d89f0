"""workcell.programming.keypoints: dwell and Douglas-Peucker in position and orientation on
synthetic recorded paths (100 Hz, as CONTROLLER_STATUS)."""
import math

import numpy as np
import pytest

from workcell.programming import keypoints as K

DOWN = [0.0, 1.0, 0.0, 0.0]  # tool pointing down


def line(a, b, n):
    return np.linspace(a, b, n)


def fixed(n, q=DOWN):
    return np.tile(q, (n, 1))


def about_z(angles):
    """Tool-down orientations turned by `angles` about the base z axis (w, x, y, z)."""
    return np.array([[0.0, math.cos(a / 2), math.sin(a / 2), 0.0] for a in angles])


def test_a_straight_line_is_two_points_whatever_its_speed_profile():
    s = 0.5 - 0.5 * np.cos(np.linspace(0, math.pi, 500))  # starts and stops smoothly
    p = np.array([0.4, -0.1, 0.3]) + s[:, None] * np.array([0.0, 0.3, 0.05])
    assert K.key_points(p, fixed(500)) == [0, 499]


def test_an_l_is_three_points_the_corner_among_them():
    p = np.vstack([line([0.4, 0, 0.3], [0.6, 0, 0.3], 300), line([0.6, 0, 0.3], [0.6, 0.2, 0.3], 301)[1:]])
    keys = K.key_points(p, fixed(len(p)))
    assert keys == [0, 299, len(p) - 1]


def test_a_noisy_circle_is_within_the_tolerance_and_reduced():
    rng = np.random.default_rng(3)
    n = 2000
    a = np.linspace(0, 2 * math.pi, n)
    p = np.c_[0.5 + 0.1 * np.cos(a), 0.1 * np.sin(a), np.full(n, 0.3)] + rng.normal(0, 2e-4, (n, 3))
    tol = K.Tolerances(position=0.002)
    keys = K.key_points(p, fixed(n), tolerances=tol)
    # Every sample within the tolerance of the polyline through the key points ...
    assert K.distance_to_polyline(p, p[keys]).max() <= tol.position + 1e-12
    # ... with about as many points as a 2 mm chord error needs on a 0.1 m circle: sagitta
    # r (1 - cos(pi / k)) <= 2 mm gives k >= 16 chords; noise adds a few.
    assert 16 <= len(keys) <= 40, len(keys)
    assert n / len(keys) >= 50


def test_a_tighter_tolerance_keeps_more_points():
    n = 1000
    a = np.linspace(0, math.pi, n)
    p = np.c_[0.1 * np.cos(a), 0.1 * np.sin(a), np.zeros(n)]
    loose = K.key_points(p, fixed(n), tolerances=K.Tolerances(position=0.005))
    tight = K.key_points(p, fixed(n), tolerances=K.Tolerances(position=0.0005))
    assert len(tight) >= 1.5 * len(loose)
    assert K.distance_to_polyline(p, p[tight]).max() <= 0.0005 < K.distance_to_polyline(p, p[loose]).max()


def test_an_orientation_only_change_is_kept():
    # The TCP stands still and turns 90 deg about z, then back: position alone would give 2 points.
    n = 600
    angles = np.r_[np.linspace(0, math.pi / 2, n // 2), np.linspace(math.pi / 2, 0, n // 2)]
    p = np.tile([0.5, 0.0, 0.3], (n, 1))
    keys = K.key_points(p, about_z(angles))
    assert len(keys) == 3 and abs(keys[1] - (n // 2 - 1)) <= 1


def test_orientation_along_a_line_is_checked_at_the_same_fraction():
    # The TCP moves on a line and turns 30 deg, but all of the turn in the first tenth: the slerp
    # over the whole line would be 27 deg off at that tenth, so the turn's end is a key point.
    n = 1000
    p = line([0.4, 0, 0.3], [0.7, 0, 0.3], n)
    angles = np.minimum(np.linspace(0, 10, n), 1.0) * math.radians(30)
    keys = K.key_points(p, about_z(angles))
    assert len(keys) >= 3
    assert any(abs(k - 100) <= 5 for k in keys), keys
    # Turning uniformly along the line instead: the slerp is exact, two points.
    uniform = about_z(np.linspace(0, math.radians(30), n))
    assert K.key_points(p, uniform) == [0, n - 1]


def test_a_pause_on_a_straight_line_is_a_key_point():
    go = line([0.4, 0, 0.3], [0.5, 0, 0.3], 200)
    rest = np.tile(go[-1], (60, 1))            # 0.6 s at rest
    on = line([0.5, 0, 0.3], [0.6, 0, 0.3], 200)
    p = np.vstack([go, rest, on])
    assert K.key_points(p, fixed(len(p))) [1:-1] == [200 + 29]
    # A pause shorter than dwell_time is no key point.
    p = np.vstack([go, rest[:10], on])
    assert K.key_points(p, fixed(len(p))) == [0, len(p) - 1]


def test_pauses_at_the_ends_merge_with_the_first_and_last_sample():
    start = np.tile([0.4, 0, 0.3], (100, 1))
    p = np.vstack([start, line([0.4, 0, 0.3], [0.6, 0, 0.3], 200), np.tile([0.6, 0, 0.3], (100, 1))])
    assert K.key_points(p, fixed(len(p))) == [0, len(p) - 1]


def test_explicit_points_are_kept():
    p = line([0.4, 0, 0.3], [0.6, 0, 0.3], 300)
    assert K.key_points(p, fixed(300), explicit=[100, 250]) == [0, 100, 250, 299]
    with pytest.raises(ValueError, match="not a sample index"):
        K.key_points(p, fixed(300), explicit=[300])


def test_signs_of_the_quaternions_do_not_matter():
    n = 400
    q = about_z(np.linspace(0, math.radians(20), n))
    q[::2] *= -1  # the same rotations, written with alternating signs
    p = line([0.4, 0, 0.3], [0.6, 0, 0.3], n)
    assert K.key_points(p, q) == [0, n - 1]


def test_bad_arrays_are_refused():
    p = line([0, 0, 0], [1, 0, 0], 10)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        K.key_points(p[:, :2], fixed(10))
    with pytest.raises(ValueError, match="quaternions"):
        K.key_points(p, fixed(9))
    bad = p.copy()
    bad[3, 0] = math.nan
    with pytest.raises(ValueError, match="non-finite"):
        K.key_points(bad, fixed(10))
    with pytest.raises(ValueError, match="tolerance position"):
        K.Tolerances(position=0.0)
    assert K.key_points(p[:1], fixed(1)) == [0]


def test_path_deviation_is_the_larger_one_sided_distance():
    ref = np.array([[0, 0, 0], [1, 0, 0.0]])
    on = line([0, 0, 0], [1, 0, 0], 11)
    assert K.path_deviation(on, ref) == pytest.approx(0.0, abs=1e-12)
    off = on + [0, 0.003, 0]
    assert K.path_deviation(off, ref) == pytest.approx(0.003)
    # Lying on the reference but covering only half of it: half a metre short.
    assert K.path_deviation(on[:6], ref) == pytest.approx(0.5)
