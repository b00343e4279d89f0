"""CPD's fast mode (workcell.grasping.cpd, docs/grasping.md section 3) against the exact mode: the
EM loop in C++ (cpd_low_rank_em) step for step against the Python loop, the registration error
D(T(X), Y) of (6.18) within 1e-3 relative of the exact mode's on synthetic and on the grasping
code's object clouds, the downsampled path for large clouds against exact registration of the full
clouds, the farthest-point landmarks, and the errors for bad input. No timings (bench/bench_cpd.py)."""
import numpy as np
import pytest

from workcell import _kernels
from workcell.grasping import objects
from workcell.grasping.classify import dissimilarity, register_template
from workcell.grasping.cpd import (CpdError, EStep, NonRigidCpd, _FarthestPoints, _m_step, initial_sigma2,
                                   low_rank_kernel, normalization)
from workcell.grasping.templates import default_library

SETTINGS = dict(beta=2.0, lam=50.0, w=0.0, tolerance=1e-3, max_iterations=100, normalize=False)


def smooth_shape(rng, n, bend=0.0):
    """Points on a bent, bulging tube (bench_cpd's shapes)."""
    t, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-1, 1, n)
    r = 1 + 0.3 * z
    return np.c_[r * np.cos(t) + bend * z * z, r * np.sin(t), 2 * z]


def bench_clouds(n, seed=20240611):
    """bench_cpd.py's clouds: a tube and a bent, disturbed copy with 30 points more, unit RMS radius."""
    rng = np.random.default_rng([seed, n])
    source = smooth_shape(rng, n)
    target = 1.1 * smooth_shape(rng, n + 30, bend=0.4) + 0.05 * np.sin(smooth_shape(rng, n + 30))
    return normalization(source).apply(source), normalization(target).apply(target)


def relative_error_gap(fast, exact, target):
    d_exact = dissimilarity(exact.transformed_source, target)
    return abs(dissimilarity(fast.transformed_source, target) - d_exact) / d_exact


def test_low_rank_em_in_cpp_is_the_python_loop_step_for_step():
    source, target = bench_clouds(300)
    kernel = low_rank_kernel(source, 2.0)
    sigma2 = initial_sigma2(target, source)
    moved_c, W_c, history_c, iterations_c, converged, _ = _kernels.cpd_low_rank_em(
        target, source, kernel.vectors, kernel.values, 50.0, sigma2, 0.1, tolerance=1e-3)
    # The loop as NonRigidCpd wrote it in Python (E-step in double, the Woodbury M-step).
    moved, history, s2 = source, [sigma2], sigma2
    for _ in range(100):
        e = EStep.of(target, moved, s2, 0.1, None, 1)
        step = _m_step(None, kernel, e.p1, e.px - e.p1[:, None] * source, 50.0 * s2)
        moved = source + step.displacement
        previous = s2
        s2 = (e.x_pt1_x - 2 * np.sum(moved * e.px) + e.p1 @ np.sum(moved * moved, axis=1)) / (e.np * 3)
        history.append(s2)
        if abs(s2 - previous) <= 1e-3:
            break
    assert converged and iterations_c == len(history) - 1
    np.testing.assert_allclose(history_c, history, rtol=1e-9)
    assert np.abs(moved_c - moved).max() < 1e-9
    assert np.abs(W_c - step.W).max() < 1e-9 * max(1.0, np.abs(step.W).max())


def test_low_rank_em_starts_from_a_given_moved_set():
    source, target = bench_clouds(200)
    kernel = low_rank_kernel(source, 2.0)
    one = _kernels.cpd_low_rank_em(target, source, kernel.vectors, kernel.values, 50.0, 0.5, max_iterations=1)
    again = _kernels.cpd_low_rank_em(target, source, kernel.vectors, kernel.values, 50.0, 0.5, max_iterations=1,
                                     start=source)
    np.testing.assert_array_equal(one[0], again[0])
    moved = _kernels.cpd_low_rank_em(target, source, kernel.vectors, kernel.values, 50.0, 0.5, max_iterations=1,
                                     start=source + 0.2)[0]
    assert np.abs(moved - one[0]).max() > 1e-3  # the posteriors came from the shifted start


@pytest.mark.parametrize("n", [300, 1000])
def test_fast_mode_registers_the_bench_clouds_as_the_exact_mode(n):
    source, target = bench_clouds(n)
    exact = NonRigidCpd(**SETTINGS).fit(source, target)
    for threads in (1, 0):
        fast = NonRigidCpd(**SETTINGS, mode="fast", threads=threads).fit(source, target)
        assert not fast.sampled_ and fast.iterations == exact.iterations
        assert relative_error_gap(fast, exact, target) <= 1e-3
        assert np.abs(fast.transformed_source - exact.transformed_source).max() < 1e-4
        assert fast.pairs_evaluated < exact.pairs_evaluated  # the cutoff pruned


@pytest.fixture(scope="module")
def library():
    return default_library()


@pytest.mark.parametrize("category", ["cup", "wrench", "humanoid"])
def test_fast_mode_registers_object_clouds_as_the_exact_mode(library, category):
    """The classification's registration (normalised, yaw pre-alignment from 8 headings) of a
    template onto a held-out object."""
    placed = [p for p in objects.placed_test_set(count=20, seed=8, indices=(3,)) if p.category == category][0]
    template = library[category]
    exact, d_exact, _ = register_template(template, placed.cloud, mode="exact")
    fast, d_fast, _ = register_template(template, placed.cloud, mode="fast")
    assert abs(d_fast - d_exact) <= 1e-3 * d_exact
    probe = placed.cloud[::40]
    assert np.abs(fast.transform(probe) - exact.transform(probe)).max() < 1e-4  # metres


def test_downsampled_fast_mode_is_close_to_exact_registration_of_the_full_clouds():
    """The BCPD++-style path (samples, their field at every point, the EM finished on the full
    clouds) on 1600 points sampled to 400, against the exact mode on all 1600."""
    source, target = bench_clouds(1600)
    exact = NonRigidCpd(**SETTINGS).fit(source, target)
    fast = NonRigidCpd(**SETTINGS, mode="fast", downsample=400, downsample_above=1000).fit(source, target)
    assert fast.sampled_ and fast.transformed_source.shape == source.shape
    assert len(fast.centres_) == len(source)  # the refinement's kernel is on every source point
    assert relative_error_gap(fast, exact, target) <= 0.01
    # Without the refinement (exact EM on the samples, no low rank) the error is larger.
    sampled_only = NonRigidCpd(**SETTINGS, downsample=400, downsample_above=1000).fit(source, target)
    assert len(sampled_only.centres_) == 400
    assert relative_error_gap(sampled_only, exact, target) > relative_error_gap(fast, exact, target)


def test_fast_mode_samples_only_large_clouds():
    source, target = bench_clouds(300)
    assert not NonRigidCpd(**SETTINGS, mode="fast").fit(source, target).sampled_
    reg = NonRigidCpd(**SETTINGS, mode="fast", downsample=100, downsample_above=200).fit(source, target)
    assert reg.sampled_


def test_farthest_points_in_cpp_choose_as_the_python_reference():
    rng = np.random.default_rng(5)
    points = smooth_shape(rng, 500, bend=0.3)
    np.testing.assert_array_equal(_kernels.farthest_points(points, 60), _FarthestPoints(points).first(60))
    assert len(_kernels.farthest_points(points, 900)) == 500


def test_low_rank_kernel_with_64_landmarks_reproduces_g():
    for n in (600, 1000):
        source, _ = bench_clouds(n)
        G = _kernels.gaussian_kernel(source, source, 2.0)
        k = low_rank_kernel(source, 2.0)
        assert np.abs(G - (k.vectors * k.values) @ k.vectors.T).max() < 1e-6 * G.max()


def test_bad_input_is_named():
    source, target = bench_clouds(50)
    kernel = low_rank_kernel(source, 2.0)
    Q, v = kernel.vectors, kernel.values
    with pytest.raises(CpdError, match="downsample"):
        NonRigidCpd(downsample=2)
    with pytest.raises(CpdError, match="downsample_above"):
        NonRigidCpd(downsample=10, downsample_above=1.5)
    with pytest.raises(CpdError, match="source"):
        NonRigidCpd(mode="fast").fit(np.zeros((5, 3)), target)
    with pytest.raises(ValueError, match="values"):
        _kernels.cpd_low_rank_em(target, source, Q, -v, 50.0, 1.0)
    with pytest.raises(ValueError, match="vectors"):
        _kernels.cpd_low_rank_em(target, source, Q[:-1], v, 50.0, 1.0)
    with pytest.raises(ValueError, match="lam"):
        _kernels.cpd_low_rank_em(target, source, Q, v, 0.0, 1.0)
    with pytest.raises(ValueError, match="sigma2"):
        _kernels.cpd_low_rank_em(target, source, Q, v, 50.0, np.nan)
    with pytest.raises(ValueError, match="start"):
        _kernels.cpd_low_rank_em(target, source, Q, v, 50.0, 1.0, start=source[:-1])
    bad = Q.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="vectors"):
        _kernels.cpd_low_rank_em(target, source, bad, v, 50.0, 1.0)
    with pytest.raises(ValueError, match="target"):
        _kernels.cpd_low_rank_em(np.zeros((0, 3)), source, Q, v, 50.0, 1.0)
    with pytest.raises(ValueError, match="count"):
        _kernels.farthest_points(source, -1)


def reference_rigid_fit(source, target, yaw, scale, tolerance, w=0.0, max_iterations=100):
    """RigidCpd.fit's EM loop as it was written in Python before it moved into C++ (the paper's
    Fig. 2; R about z in closed form for yaw)."""
    from workcell.grasping.cpd import negative_log_likelihood, rotation_about_z
    y0, moved = source, source
    sigma2 = initial_sigma2(target, moved)
    R, s, t = np.eye(3), 1.0, np.zeros(3)
    change, previous, iterations = np.inf, np.inf, 0
    while iterations < max_iterations and change > tolerance:
        e = EStep.of(target, moved, sigma2, w, None, 1)
        mu_x, mu_y = e.px.sum(axis=0) / e.np, e.p1 @ y0 / e.np
        y_hat = y0 - mu_y
        A = e.px.T @ y_hat - np.outer(mu_x, e.p1 @ y_hat)
        if yaw:
            R = rotation_about_z(np.arctan2(A[1, 0] - A[0, 1], A[0, 0] + A[1, 1]))
        else:
            U, _, Vt = np.linalg.svd(A)
            C = np.ones(3)
            C[-1] = np.sign(np.linalg.det(U @ Vt)) or 1.0
            R = (U * C) @ Vt
        y_py = e.p1 @ np.sum(y_hat * y_hat, axis=1)
        trace_ar = np.trace(A.T @ R)
        s = trace_ar / y_py if scale else 1.0
        t = mu_x - s * R @ mu_y
        moved = s * y0 @ R.T + t
        sigma2 = max((e.x_pt1_x - e.np * mu_x @ mu_x - 2 * s * trace_ar + s * s * y_py) / (e.np * 3), 1e-12)
        objective = negative_log_likelihood(e, sigma2, len(target))
        change = abs(objective - previous) / max(abs(objective), 1.0)
        previous, iterations = objective, iterations + 1
    final = negative_log_likelihood(EStep.of(target, moved, sigma2, w, None, 1), sigma2, len(target))
    return s * R, t, moved, sigma2, final, iterations


@pytest.mark.parametrize("yaw, scale, w", [(True, True, 0.0), (False, True, 0.1), (False, False, 0.0)])
def test_rigid_em_in_cpp_is_the_python_loop_step_for_step(yaw, scale, w):
    from workcell.grasping.cpd import RigidCpd, rotation_about_z
    rng = np.random.default_rng(11)
    source = smooth_shape(rng, 250, bend=0.4)
    target = 1.2 * source[rng.permutation(250)[:230]] @ rotation_about_z(0.5).T + [0.2, -0.1, 0.3]
    target = target + 0.01 * rng.standard_normal(target.shape)
    sR, t, moved, sigma2, objective, iterations = reference_rigid_fit(source, target, yaw, scale, 1e-5, w)
    reg = RigidCpd(w=w, tolerance=1e-5, scale=scale, rotation="yaw" if yaw else "any").fit(source, target)
    assert reg.iterations == iterations
    np.testing.assert_allclose(reg.transformation.matrix, sR, atol=1e-9)
    np.testing.assert_allclose(reg.transformation.translation, t, atol=1e-9)
    assert np.abs(reg.transformed_source - moved).max() < 1e-9
    assert reg.sigma2 == pytest.approx(sigma2, rel=1e-8) and reg.objective == pytest.approx(objective, rel=1e-10)


def test_rigid_em_errors_are_named():
    source, target = bench_clouds(40)
    with pytest.raises(ValueError, match="3-D"):
        _kernels.cpd_rigid_em(target[:, :2], source[:, :2], 1.0)
    with pytest.raises(ValueError, match="sigma2"):
        _kernels.cpd_rigid_em(target, source, -1.0)
    with pytest.raises(ValueError, match="max_iterations"):
        _kernels.cpd_rigid_em(target, source, 1.0, max_iterations=-2)


def test_coarse_phase_is_an_option_that_keeps_the_registration():
    """coarse (off in the fast mode): the first iterations on clusters of the target, then every
    point; D within 1e-3 of the exact mode's with fewer pairs; a share outside (0, 0.5] is refused."""
    source, target = bench_clouds(1000)
    exact = NonRigidCpd(**SETTINGS).fit(source, target)
    fast = NonRigidCpd(**SETTINGS, mode="fast").fit(source, target)
    coarse = NonRigidCpd(**SETTINGS, mode="fast", coarse=0.25).fit(source, target)
    assert relative_error_gap(coarse, exact, target) <= 1e-3
    assert coarse.pairs_evaluated < 0.95 * fast.pairs_evaluated
    assert NonRigidCpd(mode="fast", coarse=0).coarse is None
    for bad in (0.7, -0.1, "x"):
        with pytest.raises(CpdError, match="coarse"):
            NonRigidCpd(mode="fast", coarse=bad)
