"""Grasp transfer (workcell.grasping, thesis chapter 6): CPD against pycpd, the E-step kernel, pose
transfer's SVD step, the isotropy index on analytic cases, classification of held-out objects,
the orientation search, the objects and template files, and bad input."""
import json
import math

import numpy as np
import pytest

from workcell import _kernels
from workcell.cli import grasp as grasp_command
from workcell.grasping import objects
from workcell.grasping.classify import REGISTRATION, classify, dissimilarity
from workcell.grasping.cpd import CpdError, NonRigidCpd, RigidCpd, low_rank_kernel, normalization
from workcell.grasping.objects import Grasp, frame
from workcell.grasping.orientation import (APPROACH_CLEARANCE, PENALTY, approach_opening, choose_grasp, clear_of_table,
                                           gripper_collides, lowest_pad_point, quaternion, quaternion_deviation,
                                           search_orientation)
from workcell.grasping.quality import BAD, QualityError, grasp_quality, isotropy_index
from workcell.grasping.templates import (GraspTemplate, TemplateError, TemplateLibrary, default_library,
                                         dump_library, parse_library, rpy_matrix, tcp_pose)
from workcell.grasping.transfer import TransferError, nearest_rotation, transfer_grasp, transfer_grasps


def smooth_shape(rng, n, bend=0.0):
    """Points on a closed, smooth surface (a bent, bulging tube), unit-ish size."""
    t, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-1, 1, n)
    r = 1 + 0.3 * z
    return np.c_[r * np.cos(t) + bend * z * z, r * np.sin(t), 2 * z]


@pytest.fixture(scope="module")
def clouds():
    rng = np.random.default_rng(3)
    source = smooth_shape(rng, 230)
    target = 1.1 * smooth_shape(rng, 250, bend=0.4) + 0.05 * np.sin(smooth_shape(rng, 250))
    return source, target


@pytest.fixture(scope="module")
def library():
    return default_library()


# --------------------------------------------------------------------------------------------
# The E-step kernel and CPD against pycpd


def test_e_step_kernel_matches_the_dense_posterior():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(120, 3)), rng.normal(size=(90, 3))
    sigma2, w = 0.3, 0.2
    d2 = ((x[None, :, :] - y[:, None, :]) ** 2).sum(axis=2)
    e = np.exp(-d2 / (2 * sigma2))
    c = (2 * np.pi * sigma2) ** 1.5 * w / (1 - w) * len(y) / len(x)
    P = e / (e.sum(axis=0) + c)
    p1, pt1, px, n_p, x_pt1_x, sum_log_den, pairs = _kernels.cpd_e_step(x, y, sigma2, w)
    np.testing.assert_allclose(p1, P.sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(pt1, P.sum(axis=0), rtol=1e-12)
    np.testing.assert_allclose(px, P @ x, rtol=1e-11, atol=1e-14)
    assert n_p == pytest.approx(P.sum(), rel=1e-12)
    assert x_pt1_x == pytest.approx(P.sum(axis=0) @ (x * x).sum(axis=1), rel=1e-12)
    assert sum_log_den == pytest.approx(np.log(e.sum(axis=0) + c).sum(), rel=1e-12)
    assert pairs == 120 * 90
    G = _kernels.gaussian_kernel(x, y, 2.0)
    np.testing.assert_allclose(G, np.exp(-d2.T / 8.0), rtol=1e-14)


def test_e_step_kernel_names_bad_arguments():
    x = np.zeros((4, 3))
    with pytest.raises(ValueError, match="sigma2"):
        _kernels.cpd_e_step(x, x, 0.0)
    with pytest.raises(ValueError, match="w:"):
        _kernels.cpd_e_step(x, x, 1.0, 1.0)
    with pytest.raises(ValueError, match="different dimensions"):
        _kernels.cpd_e_step(x, np.zeros((4, 2)), 1.0)
    bad = x.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="target: non-finite coordinate at point 2"):
        _kernels.cpd_e_step(bad, x, 1.0)
    with pytest.raises(ValueError, match="target: the point set is empty"):
        _kernels.cpd_e_step(np.zeros((0, 3)), x, 1.0)


@pytest.mark.parametrize("w", [0.0, 0.1])
def test_nonrigid_cpd_agrees_with_pycpd(clouds, w):
    import pycpd  # a pinned reference (requirements.lock): missing, it fails the run
    source, target = clouds
    reference = pycpd.DeformableRegistration(X=target, Y=source, alpha=50.0, beta=2.0, w=w, tolerance=1e-3,
                                             max_iterations=100)
    TY, _ = reference.register()
    ours = NonRigidCpd(beta=2.0, lam=50.0, w=w, tolerance=1e-3, max_iterations=100, normalize=False).fit(source, target)
    assert ours.iterations == reference.iteration
    assert ours.sigma2 == pytest.approx(reference.sigma2, rel=1e-9)
    assert np.abs(ours.transformed_source - TY).max() < 1e-6
    # T at the source points is the same map as T(X) = X + G W (6.13)
    assert np.abs(ours.transform(source) - ours.transformed_source).max() < 1e-12


def test_normalised_cpd_is_pycpd_on_the_normalised_clouds(clouds):
    import pycpd  # a pinned reference (requirements.lock): missing, it fails the run
    source, target = clouds
    ns, nt = normalization(source), normalization(target)
    reference = pycpd.DeformableRegistration(X=nt.apply(target), Y=ns.apply(source), alpha=50.0, beta=2.0,
                                             tolerance=1e-3, max_iterations=40)
    TY, _ = reference.register()
    ours = NonRigidCpd(tolerance=1e-3, max_iterations=40, normalize=True).fit(source, target)
    assert ours.iterations == reference.iteration
    assert np.abs(ours.transformed_source - nt.inverse().apply(TY)).max() < 1e-6


def test_jacobian_is_the_derivative_of_the_transform(clouds):
    source, target = clouds
    reg = NonRigidCpd(prealign="yaw", tolerance=1e-3).fit(source, target)
    z = source[:4] + 0.03
    J = reg.jacobian(z)
    h = 1e-6
    numeric = np.stack([(reg.transform(z + h * e) - reg.transform(z - h * e)) / (2 * h) for e in np.eye(3)], axis=2)
    np.testing.assert_allclose(J, numeric, atol=1e-6)


def test_low_rank_kernel_and_fast_mode_stay_close_to_exact():
    rng = np.random.default_rng(4)
    source = smooth_shape(rng, 600)
    target = smooth_shape(rng, 620, bend=0.3)
    points = normalization(source).apply(source)
    G = _kernels.gaussian_kernel(points, points, 2.0)
    k = low_rank_kernel(points, 2.0, rtol=1e-8)
    assert np.abs(G - k.vectors @ np.diag(k.values) @ k.vectors.T).max() < 1e-6 * G.max()
    exact = NonRigidCpd(tolerance=1e-3).fit(source, target)
    fast = NonRigidCpd(tolerance=1e-3, low_rank="auto", cutoff=30.0, threads=0).fit(source, target)
    error = lambda reg: dissimilarity(reg.transformed_source, target)
    assert abs(error(fast) - error(exact)) <= 0.05 * error(exact)
    assert fast.pairs_evaluated < exact.pairs_evaluated


def test_rigid_cpd_recovers_a_turned_scaled_copy():
    rng = np.random.default_rng(6)
    source = smooth_shape(rng, 300, bend=0.5)
    R = rpy_matrix(0.0, 0.0, 0.4)
    target = 1.3 * source @ R.T + [0.2, -0.1, 0.05]
    for rotation in ("any", "yaw"):
        reg = RigidCpd(rotation=rotation).fit(source, target)
        np.testing.assert_allclose(reg.transformation.matrix, 1.3 * R, atol=1e-5)
        np.testing.assert_allclose(reg.transformation.translation, [0.2, -0.1, 0.05], atol=1e-5)


@pytest.mark.parametrize("cloud, message", [
    (np.zeros((0, 3)), "0 point"),
    (np.zeros((1, 3)), "1 point"),
    ([[0, 0, 0], [1, 1, 1], [np.nan, 0, 0], [0, 1, 0]], "point 2 is not finite"),
    (np.zeros((5, 2)), "shape"),
    ([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]], "one line"),
    ("cloud", "not an array of numbers|shape"),
])
def test_unusable_clouds_are_clear_errors(clouds, cloud, message):
    source, _ = clouds
    with pytest.raises(CpdError, match=message):
        NonRigidCpd().fit(source, cloud)
    with pytest.raises(CpdError, match=message):
        NonRigidCpd().fit(cloud, source)


def test_bad_settings_and_unfitted_use_are_clear_errors():
    with pytest.raises(CpdError, match="beta"):
        NonRigidCpd(beta=0)
    with pytest.raises(CpdError, match="w:"):
        NonRigidCpd(w=1.0)
    with pytest.raises(CpdError, match="prealign"):
        NonRigidCpd(prealign="similarity")
    with pytest.raises(CpdError, match="low_rank"):
        NonRigidCpd(low_rank=0)
    with pytest.raises(CpdError, match="not been fitted"):
        NonRigidCpd().transform(np.zeros((1, 3)))


# --------------------------------------------------------------------------------------------
# Pose transfer (6.14)-(6.16)


def _assert_proper_rotation(R):
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def test_svd_projection_returns_proper_rotations_for_reflected_and_degenerate_gradients():
    rng = np.random.default_rng(2)
    R = rpy_matrix(0.3, -0.2, 1.1)
    cases = [np.diag([-1.0, 1.0, 1.0]) @ R,           # a reflection
             -np.eye(3),                              # a point reflection
             np.outer([1.0, 2.0, 0.5], [0.3, -1.0, 2.0]),  # rank 1
             np.diag([2.0, 1.0, 0.0]) @ R,            # rank 2
             np.zeros((3, 3)),                        # nothing left
             1e-300 * R, 3.0 * R]
    cases += [rng.normal(size=(3, 3)) for _ in range(50)]
    for M in cases:
        Q = nearest_rotation(M)
        _assert_proper_rotation(Q)
        # the nearest: no random rotation is closer to M
        for _ in range(20):
            other = nearest_rotation(rng.normal(size=(3, 3)))
            assert np.linalg.norm(M - Q) <= np.linalg.norm(M - other) + 1e-9
    np.testing.assert_allclose(nearest_rotation(3.0 * R), R, atol=1e-12)
    with pytest.raises(TransferError, match="not finite"):
        nearest_rotation(np.full((3, 3), np.nan))


class _Mirror:
    """A registration that mirrors x and doubles y: a reflected gradient everywhere."""
    J = np.diag([-1.0, 2.0, 1.0])

    def transform(self, points):
        return points @ self.J.T

    def jacobian(self, points):
        return np.repeat(self.J[None], len(points), axis=0)


def test_transfer_of_a_grasp_through_a_mirrored_warp_is_a_proper_rotation():
    g = Grasp("g", np.array([0.1, 0.2, 0.3]), rpy_matrix(0.2, 0.4, -0.7))
    out = transfer_grasp(_Mirror(), g)
    _assert_proper_rotation(out.grasp.rotation)
    assert out.reflected
    np.testing.assert_allclose(out.grasp.position, [-0.1, 0.4, 0.3])
    with pytest.raises(TransferError, match="no grasps"):
        transfer_grasps(_Mirror(), [])
    with pytest.raises(TransferError, match="position"):
        transfer_grasp(_Mirror(), Grasp("bad", np.array([np.nan, 0, 0]), np.eye(3)))


def test_transfer_through_cpd_maps_grasps_onto_the_target(library):
    # The cup template onto a test cup: transferred rim grasps land on the target's rim.
    cup = objects.test_objects("cup", 3)[1]
    target = objects.visible_cloud(cup, objects.table_pose(0.7, [0.5, 0.0, 0.0]))
    reg = NonRigidCpd(**REGISTRATION).fit(library["cup"].cloud, target)
    moved = transfer_grasps(reg, library["cup"].grasps)
    assert [m.grasp.name for m in moved] == [g.name for g in library["cup"].grasps]
    for m in moved:
        _assert_proper_rotation(m.grasp.rotation)
        assert grasp_quality(m.grasp, target).good, m.grasp.name


# --------------------------------------------------------------------------------------------
# Isotropy index (6.20)


def test_isotropy_index_of_opposed_contacts_is_their_half_distance():
    for a in (0.005, 0.01, 0.02):
        contacts = np.array([[0, a, 0], [0, -a, 0]])
        normals = np.array([[0, -1.0, 0], [0, 1.0, 0]])
        assert isotropy_index(contacts, normals, [0, 0, 0]) == pytest.approx(a, rel=1e-12)
        # point contacts cannot resist a turn about the grasp axis: rank 5
        assert isotropy_index(contacts, normals, [0, 0, 0], soft_finger=False) == pytest.approx(0.0, abs=1e-12)
        # a rigid motion of the whole grasp changes nothing
        R, p = rpy_matrix(0.4, 1.0, -2.0), np.array([0.3, -0.2, 0.1])
        moved = isotropy_index(contacts @ R.T + p, normals @ R.T, p)
        assert moved == pytest.approx(a, rel=1e-9)
    # off-centre contacts (the object's centre away from the grasp) are worse
    contacts = np.array([[0, 0.01, 0], [0, -0.01, 0]])
    normals = np.array([[0, -1.0, 0], [0, 1.0, 0]])
    assert isotropy_index(contacts, normals, [0.05, 0, 0]) < isotropy_index(contacts, normals, [0, 0, 0])


def box_cloud(size, spacing=0.002):
    """Surface points of a box centred at the origin."""
    axes = [np.arange(-s / 2, s / 2 + 1e-9, spacing) for s in size]
    pts = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        u, v = np.meshgrid(axes[i], axes[j], indexing="ij")
        for side in (-size[k] / 2, size[k] / 2):
            p = np.zeros((u.size, 3))
            p[:, i], p[:, j], p[:, k] = u.ravel(), v.ravel(), side
            pts.append(p)
    return np.unique(np.round(np.concatenate(pts), 9), axis=0)


def test_quality_line_search_on_boxes():
    down = frame([0, 1, 0], [0, 0, -1])
    narrow = box_cloud([0.06, 0.02, 0.02])
    q = grasp_quality(Grasp("middle", np.zeros(3), down), narrow)
    assert q.good and q.width == pytest.approx(0.02, abs=1e-9)
    # contacts +-10 mm around the centroid; the contact points lie within the pad, a little off the axis
    assert q.index == pytest.approx(0.01, rel=1e-3)
    wide = box_cloud([0.06, 0.06, 0.02])
    q = grasp_quality(Grasp("across", np.zeros(3), down), wide)
    assert q.index == BAD and "wider than the gripper" in q.reason
    q = grasp_quality(Grasp("beside", np.array([0.0, 0.035, 0.0]), down), narrow)  # 25 mm off along the axis
    assert q.index == BAD and "from the object" in q.reason
    q = grasp_quality(Grasp("nowhere", np.array([1.0, 0.0, 0.0]), down), narrow)
    assert q.index == BAD and "no object points" in q.reason
    # one point is still a cloud: a zero-width contact, not a crash
    assert grasp_quality(Grasp("one", np.zeros(3), down), np.zeros((1, 3))).index >= 0.0
    with pytest.raises(QualityError, match="no points"):
        grasp_quality(Grasp("g", np.zeros(3), down), np.zeros((0, 3)))
    with pytest.raises(QualityError, match="not finite"):
        grasp_quality(Grasp("g", np.zeros(3), down), np.array([[0, 0, np.nan]]))
    assert grasp_quality(Grasp("nan", np.array([np.nan, 0, 0]), down), narrow).index == BAD


def test_every_source_grasp_is_a_good_grasp(library):
    for category, template in library.templates.items():
        for g in template.grasps:
            q = grasp_quality(g, template.cloud)
            assert q.good, f"{category}/{g.name}: {q.reason}"
            assert q.width <= objects.GRIPPER_MAX_WIDTH


# --------------------------------------------------------------------------------------------
# Classification (6.17)-(6.19)


def test_dissimilarity_is_symmetric_and_zero_on_itself():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(70, 3)) + 0.3
    assert dissimilarity(a, b) == pytest.approx(dissimilarity(b, a))
    assert dissimilarity(a, a) == 0.0


def test_a_template_classifies_by_its_best_fitting_view(library):
    # A wrench template whose own cloud is a cup's, with the wrench's cloud as a view: the view
    # wins, and the registration kept is the view's (the one the grasps are transferred through).
    wrench = library["wrench"]
    target = objects.placed_test_set(count=20, seed=8, indices=(3,))[2]
    assert target.category == "wrench"
    viewed = TemplateLibrary({"wrench": GraspTemplate("wrench", library["cup"].cloud, wrench.grasps,
                                                      views=[wrench.cloud]),
                              "pliers": library["pliers"]})
    result = classify(target.cloud, viewed)
    assert result.category == "wrench"
    assert np.array_equal(result.registrations["wrench"].source_, wrench.cloud)
    alone = TemplateLibrary({"wrench": GraspTemplate("wrench", library["cup"].cloud, wrench.grasps),
                             "pliers": library["pliers"]})
    assert classify(target.cloud, alone).dissimilarities["wrench"] > result.dissimilarities["wrench"]


def test_classification_of_held_out_configurations(library):
    # Two configurations per category the templates were not made from, at random headings.
    placed = objects.placed_test_set(count=20, seed=8, indices=(3, 14))
    assert len(placed) == 12
    results = [(p.category, classify(p.cloud, library).category) for p in placed]
    correct = sum(a == b for a, b in results)
    assert correct >= 11, results


# --------------------------------------------------------------------------------------------
# Orientation search (6.21)


def test_quaternion_deviation():
    R = rpy_matrix(0.3, 0.2, -1.0)
    assert quaternion_deviation(R, R) == pytest.approx(0.0, abs=1e-12)
    half = R @ rpy_matrix(math.pi, 0, 0)
    assert quaternion_deviation(R, half) == pytest.approx(1.0, abs=1e-12)
    small = R @ rpy_matrix(0.0, 0.1, 0.0)
    assert quaternion_deviation(R, small) == pytest.approx(1 - math.cos(0.05), rel=1e-9)
    q = quaternion(R)
    assert abs(np.linalg.norm(q) - 1) < 1e-12 and q[0] >= 0


def test_orientation_search_keeps_a_feasible_grasp_and_turns_away_from_collisions():
    rod = box_cloud([0.12, 0.02, 0.02])  # along x, 20 mm across
    down = Grasp("g", np.array([0.0, 0.0, 0.0]), frame([0, 1, 0], [0, 0, -1]))
    choice = search_orientation(down, rod)
    assert choice.feasible and choice.deviation == pytest.approx(0.0, abs=1e-12)
    # A post behind the pad on the +x side: the unturned gripper hits it, a turned one does not.
    post = box_cloud([0.01, 0.01, 0.06], spacing=0.002) + [0.0, 0.035, 0.05]
    cloud = np.vstack([rod, post])
    assert gripper_collides(down.position, down.rotation, cloud)
    choice = search_orientation(down, cloud)
    assert choice.collision_free and choice.deviation > 0
    assert not gripper_collides(choice.grasp.position, choice.grasp.rotation, cloud)
    # the grasp axis stays (nearly) the same: tilts are at most 20 degrees
    assert abs(choice.grasp.rotation[:, 1] @ down.rotation[:, 1]) >= math.cos(math.radians(20)) - 1e-9


def test_grasp_centres_move_back_until_the_pads_clear_the_table():
    down = frame([0, 1, 0], [0, 0, -1])
    low = clear_of_table(np.array([0.5, 0.0, 0.005]), down, table_height=0.0)
    assert lowest_pad_point(low, down) == pytest.approx(0.001, abs=1e-12)
    np.testing.assert_allclose(low[:2], [0.5, 0.0])
    high = np.array([0.5, 0.0, 0.05])
    np.testing.assert_array_equal(clear_of_table(high, down, table_height=0.0), high)
    assert clear_of_table(np.array([0.5, 0.0, -0.02]), down, table_height=0.0) is None  # more than 12 mm
    sideways = frame([0, 1, 0], [1, 0, 0])
    assert clear_of_table(np.array([0.5, 0.0, 0.0]), sideways, table_height=0.0) is None
    rod = box_cloud([0.12, 0.02, 0.01]) + [0.5, 0.0, 0.005]  # a flat bar, 10 mm thick
    choice = search_orientation(Grasp("flat", np.array([0.5, 0.0, 0.005]), down), rod, table_height=0.0)
    assert choice.feasible and choice.grasp.position[2] == pytest.approx(0.013, abs=1e-9)


def test_approach_opening_is_the_extent_between_the_pads_plus_clearance():
    down = frame([0, 1, 0], [0, 0, -1])  # grasp axis y, approach down
    bar = box_cloud([0.10, 0.020, 0.02]) + [0.5, 0.0, 0.01]
    centred = Grasp("c", np.array([0.5, 0.0, 0.01]), down)
    assert approach_opening(centred, grasp_quality(centred, bar)) == pytest.approx(0.020 + 2 * APPROACH_CLEARANCE)
    off = Grasp("o", np.array([0.5, 0.005, 0.01]), down)  # 5 mm off: the far side sets it
    assert approach_opening(off, grasp_quality(off, bar)) == pytest.approx(2 * (0.015 + APPROACH_CLEARANCE))
    wide = box_cloud([0.10, 0.040, 0.02]) + [0.5, 0.0, 0.01]
    assert approach_opening(centred, grasp_quality(centred, wide)) == pytest.approx(objects.GRIPPER_MAX_WIDTH)
    far = bar + [0.0, 0.0, 1.0]  # nothing between the pads: no contacts, the full stroke
    assert approach_opening(centred, grasp_quality(centred, far)) == pytest.approx(objects.GRIPPER_MAX_WIDTH)
    # A post 8.5 mm beside the bar (a gap wider than the 8 mm the quality's line search jumps) is not
    # part of what is grasped: it sits between the wide-open pads, under a pad at the approach
    # opening: checked at that opening, the grasp there gives way to one along the bar.
    post = box_cloud([0.004, 0.004, 0.016]) + [0.5, 0.0205, 0.01]
    scene = np.vstack([bar, post])
    narrow = approach_opening(centred, grasp_quality(centred, scene))
    assert narrow == pytest.approx(0.020 + 2 * APPROACH_CLEARANCE)
    assert not gripper_collides(centred.position, down, scene)
    assert gripper_collides(centred.position, down, scene, opening=narrow)
    beside = Grasp("b", np.array([0.46, 0.0, 0.01]), down)  # 40 mm along the bar, away from the post
    grasps, qualities = [centred, beside], [0.02, 0.01]
    assert choose_grasp(grasps, qualities, scene, turns=1, tilts_deg=())[1] == 0
    openings = [approach_opening(g, grasp_quality(g, scene)) for g in grasps]
    assert choose_grasp(grasps, qualities, scene, turns=1, tilts_deg=(), openings=openings)[1] == 1


def test_orientation_search_uses_the_robots_inverse_kinematics():
    core = pytest.importorskip("workcell._core")
    robot = core.Robot()
    rod = box_cloud([0.12, 0.02, 0.02]) + [0.5, 0.0, 0.03]
    reachable = Grasp("front", np.array([0.5, 0.0, 0.03]), frame([0, 1, 0], [0, 0, -1]))
    choice = search_orientation(reachable, rod, robot=robot, table_height=0.0)
    assert choice.feasible and choice.joints is not None
    np.testing.assert_allclose(robot.frame_pose(choice.joints, "tcp"), tcp_pose(choice.grasp), atol=1e-6)
    far = Grasp("far", np.array([3.0, 0.0, 0.03]), frame([0, 1, 0], [0, 0, -1]))
    choice = search_orientation(far, rod + [2.5, 0, 0], robot=robot, turns=8, tilts_deg=())
    assert not choice.ik_feasible and choice.score >= PENALTY
    # The best grasp is out of reach and the second is bad: the third is chosen.
    grasps = [far, Grasp("bad", reachable.position, reachable.rotation), reachable]
    choice, index = choose_grasp(grasps, [0.02, -1.0, 0.01], rod, robot=robot, turns=8, tilts_deg=())
    assert index == 2 and choice.feasible
    assert choose_grasp([far], [0.02], rod, robot=robot, turns=8, tilts_deg=()) == (None, None)
    # Approached away from the robot (along +x), the wrist cannot come nearer the base than a limit:
    # a grasp just beyond it has joints, the approach's start 8 cm nearer the base has none, so the
    # grasp is not feasible when the approach is asked for too.
    away = frame([0, 1, 0], [1, 0, 0])
    near = next(x for x in np.arange(0.3, 1.0, 0.002)
                if robot.ik_nearest(tcp_pose(Grasp("e", np.array([x, 0.0, 0.3]), away)), np.zeros(6)) is not None)
    edge = Grasp("edge", np.array([near + 0.01, 0.0, 0.3]), away)
    bar = box_cloud([0.02, 0.02, 0.02]) + edge.position
    assert search_orientation(edge, bar, robot=robot, turns=1, tilts_deg=()).ik_feasible
    assert not search_orientation(edge, bar, robot=robot, turns=1, tilts_deg=(), approach_from=0.08).ik_feasible


def test_orientation_search_keeps_the_arm_out_of_the_table():
    core = pytest.importorskip("workcell._core")
    from workcell.grasping.orientation import arm_clear_of_table
    robot = core.Robot()
    # A cup's handle 45 mm above the table, approached level: the wrist's capsule (60 mm radius,
    # round the TCP's height then) reaches into the table, as it stalled two handle grasps.
    handle = Grasp("handle", np.array([0.5, 0.0, 0.045]), frame([0, 1, 0], [-1, 0, 0]))
    post = box_cloud([0.01, 0.01, 0.03]) + [0.5, 0.0, 0.045]
    level = search_orientation(handle, post, robot=robot, table_height=0.0, turns=1, tilts_deg=())
    assert level.ik_feasible and not level.collision_free
    assert not arm_clear_of_table(robot, level.joints, 0.0)
    assert arm_clear_of_table(robot, level.joints, -0.1)  # a table 10 cm lower is clear
    # Turned about the grasp axis, the approach comes down onto the handle and the wrist stays up.
    turned = search_orientation(handle, post, robot=robot, table_height=0.0)
    assert turned.feasible and arm_clear_of_table(robot, turned.joints, 0.0)
    assert turned.grasp.rotation[2, 2] < -0.2  # the approach tilted down (15 degrees here)


# --------------------------------------------------------------------------------------------
# Objects and templates


def _closed_and_outward(part):
    edges = {}
    for a, b, c in part.triangles:
        for e in ((a, b), (b, c), (c, a)):
            edges[e] = edges.get(e, 0) + 1
    closed = all(n == 1 and edges.get((b, a)) == 1 for (a, b), n in edges.items())
    v, t = part.vertices, part.triangles
    volume = np.einsum("ij,ij->i", v[t[:, 0]], np.cross(v[t[:, 1]], v[t[:, 2]])).sum() / 6
    return closed, volume > 0


def test_objects_are_closed_outward_meshes_on_the_table():
    for category in objects.CATEGORIES:
        for model in [objects.source_object(category)] + objects.test_objects(category, 2):
            lo, hi = model.bounds()
            assert lo[2] == pytest.approx(0.0, abs=1e-12)
            for part in model.parts:
                closed, outward = _closed_and_outward(part)
                assert closed and outward, model.name
            assert 3 <= len(model.grasps) <= 5


def test_the_training_clouds_are_seen_from_the_scenes_stereo_camera():
    # The training clouds model the camera, so the offset stays a constant of the library (the
    # same clouds bit for bit); it must stay what grasping_table.yaml's STEREO camera is: its eye
    # relative to the point on the table its optical axis aims at.
    from workcell import scene
    eye = scene.load("grasping_table").camera_pose("STEREO", frame="world")
    aim = eye[:3, 3] - eye[2, 3] / eye[2, 2] * eye[:3, 2]
    np.testing.assert_allclose(objects.STEREO_EYE_OFFSET, eye[:3, 3] - aim, atol=1e-9)


def test_centre_of_mass_and_stability_margin_of_boxes():
    base = objects.box([0, 0, 0.005], [0.04, 0.02, 0.01])  # 40 x 20 mm footprint
    assert objects.centre_of_mass([base]) == pytest.approx([0, 0, 0.005], abs=1e-12)
    assert objects.stability_margin([base]) == pytest.approx(0.01)  # to the nearer long edge
    # A post of the same volume standing on the base's end at x = 0.015: the centre of mass moves
    # to x = 0.0075 (12.5 mm inside the +x edge, still 10 mm inside the long ones)...
    post = objects.box([0.015, 0, 0.03], [0.01, 0.02, 0.04])
    assert objects.centre_of_mass([base, post])[0] == pytest.approx(0.0075)
    assert objects.stability_margin([base, post]) == pytest.approx(0.01)
    # ... and an arm reaching 100 mm beyond the edge tips the whole over it.
    arm = objects.box([0.07, 0, 0.035], [0.1, 0.01, 0.01])
    assert objects.stability_margin([base, post, arm]) < 0
    with pytest.raises(objects.ObjectError, match="volume"):  # a part turned inside out
        objects.centre_of_mass([objects.Part(base.vertices, base.triangles[:, ::-1], base.equations)])


def test_every_test_object_stands_where_it_is_put():
    # The emulator drops each object on the table: one whose centre of mass lies outside its
    # support topples and is seen as another shape than the one drawn (toy arms did).
    for category in objects.CATEGORIES:
        for model in [objects.source_object(category)] + objects.test_objects(category):
            assert objects.stability_margin(model.parts) >= objects.STABILITY_MARGIN, model.name


def test_object_files_follow_the_obj_subset_and_are_deterministic(tmp_path):
    from workcell.cli import grasp
    assert grasp.main(["objects", "--out", str(tmp_path / "a"), "--count", "2", "--seed", "3"]) == 0
    assert grasp.main(["objects", "--out", str(tmp_path / "b"), "--count", "2", "--seed", "3"]) == 0
    files = sorted((tmp_path / "a").rglob("*.obj"))
    assert len(files) == 6 + 12
    for f in files:
        assert f.read_bytes() == (tmp_path / "b" / f.relative_to(tmp_path / "a")).read_bytes()
        vertices = 0
        for line in f.read_text().splitlines():
            kind = line.split()[0] if line.strip() else "#"
            assert kind in ("#", "v", "f", "o"), line
            if kind == "v":
                assert len(line.split()) == 4
                vertices += 1
            if kind == "f":
                idx = [int(i) for i in line.split()[1:]]
                assert len(idx) == 3 and len(set(idx)) == 3 and all(1 <= i <= vertices for i in idx)
    manifest = (tmp_path / "a" / "objects.yaml").read_text()
    assert "pliers_01" in manifest and "grasps" in manifest


def test_template_library_round_trip_and_strict_reading(tmp_path, library):
    path = tmp_path / "templates.yaml"
    library.save(path)
    loaded = TemplateLibrary.load(path)
    assert loaded.categories == library.categories
    for c in library.categories:
        np.testing.assert_allclose(loaded[c].cloud, library[c].cloud, atol=6e-6)
        for a, b in zip(loaded[c].grasps, library[c].grasps):
            np.testing.assert_allclose(a.position, b.position, atol=1e-6)
            np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-6)
    minimal = ("format: workcell-grasp-templates 1\ntemplates:\n"
               "  - category: box\n    grasps: []\n    cloud: [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\n")
    with pytest.raises(TemplateError, match=r"^lib.yaml:4: field 'templates\[0\].grasps': no grasps"):
        parse_library(minimal, "lib.yaml")
    bad_angle = minimal.replace("grasps: []", "grasps: [{name: g, position: [0, 0, 0], rpy_deg: [0, .nan, 0]}]")
    with pytest.raises(TemplateError, match=r"lib.yaml:4: field 'templates\[0\].grasps\[0\].rpy_deg': entry 1 must be "
                                            r"a finite number"):
        parse_library(bad_angle, "lib.yaml")
    with pytest.raises(TemplateError, match="no grasps"):
        GraspTemplate("empty", np.zeros((3, 3)) + np.eye(3), [])
    good = minimal.replace("grasps: []", "grasps: [{name: g, position: [0, 0, 0], rpy_deg: [0, 0, 0]}]")
    with_views = parse_library(good + "    views: [[[0, 0, 1], [1, 0, 1], [0, 1, 1]]]\n", "lib.yaml")
    assert len(with_views["box"].clouds) == 2 and with_views["box"].views[0][:, 2].tolist() == [1, 1, 1]
    assert "views:" in dump_library(with_views) and parse_library(dump_library(with_views))["box"].views
    with pytest.raises(TemplateError, match=r"lib.yaml:6: field 'templates\[0\].views\[0\]': expected a list of at "
                                            r"least 3 points"):
        parse_library(good + "    views: [[[0, 0, 1]]]\n", "lib.yaml")
    with pytest.raises(TemplateError, match=r"lib.yaml:5: field 'templates\[0\].cloud': point 2 \(line 5\) must be "
                                            r"3 finite numbers"):
        parse_library(good.replace("[0, 1, 0]]", "[0, 1]]"), "lib.yaml")
    assert GraspTemplate("box", np.eye(3), with_views["box"].grasps, views=None).views == []
    with pytest.raises(TemplateError, match="view 0 has non-finite points"):
        GraspTemplate("box", np.eye(3), with_views["box"].grasps, views=[np.full((3, 3), np.nan)])
    with pytest.raises(TemplateError, match="cannot read"):
        TemplateLibrary.load(tmp_path / "missing.yaml")
    with pytest.raises(TemplateError, match="no template for category 'spoon'"):
        library["spoon"]


MINIMAL_LIBRARY = ("format: workcell-grasp-templates 1\nunits: m\ntemplates:\n"
                   "  - category: box\n    description: a box\n"
                   "    grasps:\n      - {name: g, position: [0, 0, 0], rpy_deg: [0, 0, 0]}\n"
                   "    cloud: [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\n")


@pytest.mark.parametrize("right,wrong,line,field", [
    ("units:", "unit:", 2, "unit"),
    ("description:", "desciption:", 5, "templates[0].desciption"),
    ("rpy_deg:", "rpy_degs:", 7, "templates[0].grasps[0].rpy_degs"),
    ("    cloud:", "    views: []\n    clouds: [[0, 0, 0]]\n    cloud:", 9, "templates[0].clouds"),
])
def test_template_library_refuses_a_misspelt_field(right, wrong, line, field):
    assert parse_library(MINIMAL_LIBRARY, "lib.yaml")["box"].description == "a box"
    text = MINIMAL_LIBRARY.replace(right, wrong, 1)
    if field.endswith("rpy_degs"):  # the orientation is then missing too; say the unknown field first
        text = text.replace("rpy_degs: [0, 0, 0]}", "rpy_degs: [0, 0, 0], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}")
    with pytest.raises(TemplateError) as error:
        parse_library(text, "lib.yaml")
    assert str(error.value) == f"lib.yaml:{line}: field '{field}': unknown field (misspelt?)"


def test_tcp_pose_puts_the_pads_around_the_grasp_centre():
    g = Grasp("g", np.array([0.5, 0.0, 0.02]), frame([0, 1, 0], [0, 0, -1]))
    T = tcp_pose(g)
    np.testing.assert_allclose(T[:3, 3], [0.5, 0.0, 0.02 - objects.PAD_HALF_LENGTH])


def test_transfer_command_prints_json(capsys):
    assert grasp_command.main(["transfer", "--count", "1", "--json"]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(last["per_category"]) == set(objects.CATEGORIES) and last["cpd_ms_mean"] > 0
    # One object per category of the seeded test set: every transferred grasp had a positive isotropy
    # index, centres within 4.6 mm (median), grasp axes within 8.6 degrees; the floors leave margin.
    for category, row in last["per_category"].items():
        assert row["objects"] == 1 and row["without_good_grasp"] == 0, category
        assert row["good_fraction"] >= 0.75, (category, row)
        assert row["position_error_mm_median"] < 8.0 and row["axis_error_deg_median"] < 15.0, (category, row)
        assert row["approach_error_deg_median"] < 8.0, (category, row)


def test_classify_command_prints_json(capsys):
    assert grasp_command.main(["classify", "--count", "1", "--json"]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(last) >= {"accuracy", "confusion", "cpd_ms_mean", "points_mean"} and last["total"] == 6


def test_the_grasp_command_writes_the_objects_and_the_template_library(tmp_path, capsys):
    from workcell.cli import grasp
    assert grasp.main(["objects", "--out", str(tmp_path / "objects"), "--count", "1", "--seed", "3"]) == 0
    assert (tmp_path / "objects" / "objects.yaml").exists() and list((tmp_path / "objects").rglob("*.obj"))
    library = tmp_path / "templates.yaml"
    assert grasp.main(["templates", "--out", str(library)]) == 0
    capsys.readouterr()
    assert grasp.main(["templates", "--check", str(library)]) == 0
    assert "cup:" in capsys.readouterr().out
    library.write_text(library.read_text().replace("templates:", "templatez:", 1))
    assert grasp.main(["templates", "--check", str(library)]) == 1
    assert "field 'templates': missing" in capsys.readouterr().err
