"""workcell.learning and workcell._kernels: DTW against an exhaustive search and dtaidistance,
synchronisation, decomposition with planted split points, GMR against closed forms, BIC, the skill
model's file and message, and bad input."""
import math
import re

import numpy as np
import pytest

from workcell import _kernels, lcmtypes
from workcell.learning import (ActionDecomposer, GmrSkill, SkillModel, SkillModelError, labels_from_splits,
                               split_points, synchronise)

# ---------------------------------------------------------------- DTW (5.1)-(5.6)


def local_cost(a, b, squared):
    s = 0.0
    for x, y in zip(a, b):
        s += (x - y) * (x - y)
    return s if squared else math.sqrt(s)


def brute_force_dtw(a, b, window=None, squared=False):
    """The smallest cost over every admissible warping path, each summed from its start."""
    n, m = len(a), len(b)
    best = math.inf

    def walk(i, j, total):
        nonlocal best
        if window is not None and abs(i - j) > window:
            return
        total += local_cost(a[i], b[j], squared)
        if (i, j) == (n - 1, m - 1):
            best = min(best, total)
            return
        if i + 1 < n and j + 1 < m:
            walk(i + 1, j + 1, total)
        if i + 1 < n:
            walk(i + 1, j, total)
        if j + 1 < m:
            walk(i, j + 1, total)

    walk(0, 0, 0.0)
    return best


def check_admissible(path, n, m, window):
    assert tuple(path[0]) == (0, 0) and tuple(path[-1]) == (n - 1, m - 1)        # (5.2), (5.3)
    steps = np.diff(path, axis=0)
    assert np.all(steps >= 0) and np.all(steps <= 1) and np.all(steps.sum(axis=1) > 0)  # (5.4), (5.5)
    if window is not None:
        assert np.all(np.abs(path[:, 0] - path[:, 1]) <= window)                    # (5.6)


def test_dtw_equals_exhaustive_search_exactly(rng):
    compared = 0
    for trial in range(60):
        n, m, d = 1 + trial % 5, 1 + (trial // 5) % 5, 1 + trial % 3
        a, b = rng.normal(size=(n, d)), rng.normal(size=(m, d))
        if trial % 2:
            a, b = np.round(a * 2), np.round(b * 2)  # integer data: many tied paths
        for squared in (False, True):
            cost_name = "squared_euclidean" if squared else "euclidean"
            for window in (None, 0, 1, 2, 4):
                if window is not None and window < abs(n - m):
                    continue
                expected = brute_force_dtw(a.tolist(), b.tolist(), window, squared)
                cost, path = _kernels.dtw(a, b, window=window, local_cost=cost_name)
                assert cost == expected
                assert _kernels.dtw_cost(a, b, window=window, local_cost=cost_name) == expected
                check_admissible(path, n, m, window)
                along = 0.0
                for i, j in path:
                    along += local_cost(a[i], b[j], squared)
                assert along == expected
                compared += 1
    assert compared > 300


def test_dtw_of_one_dimensional_series_and_a_time_warp():
    a = np.sin(np.linspace(0, 3, 50))
    b = np.repeat(a, 2)  # every sample twice: a perfect warp at zero cost
    cost, path = _kernels.dtw(a, b)
    assert cost == 0.0
    assert np.array_equal(a[path[:, 0]], b[path[:, 1]])
    assert _kernels.dtw(a, b[::-1])[0] > 1.0


def test_dtw_agrees_with_dtaidistance(rng):
    # a pinned reference (requirements.lock): missing, it fails the run
    from dtaidistance import dtw, dtw_ndim
    a, b = np.cumsum(rng.normal(size=300)), np.cumsum(rng.normal(size=260))
    # Thesis cost (5.1): dtaidistance's inner_dist="euclidean" sums |a_i - b_j| (no square root).
    assert _kernels.dtw_cost(a, b) == pytest.approx(dtw.distance_fast(a, b, inner_dist="euclidean"), rel=1e-12)
    # Its default: sqrt of the summed squared differences. Its window w allows |i - j| < w for series of
    # one length, r = w - 1 (for different lengths it widens the band by the difference; (5.6) does not).
    a = a[:260]
    for r in (None, 40, 100):
        ours = _kernels.dtw_cost(a, b, window=r, local_cost="squared_euclidean")
        theirs = dtw.distance_fast(a, b, window=None if r is None else r + 1)
        assert math.sqrt(ours) == pytest.approx(theirs, rel=1e-12), r
    A, B = rng.normal(size=(200, 12)), rng.normal(size=(180, 12))
    assert _kernels.dtw_cost(A[:180], B, window=30) == pytest.approx(
        dtw_ndim.distance_fast(A[:180], B, window=31, inner_dist="euclidean"), rel=1e-12)
    assert math.sqrt(_kernels.dtw_cost(A, B, local_cost="squared_euclidean")) == pytest.approx(
        dtw_ndim.distance_fast(A, B), rel=1e-12)
    # The warping path too (its default local cost, squared; no ties in continuous random walks).
    cost, path = _kernels.dtw(a, b, local_cost="squared_euclidean")
    assert np.array_equal(path, np.array(dtw.warping_path(a, b)))
    assert math.sqrt(cost) == pytest.approx(dtw.distance(a, b), rel=1e-12)


@pytest.mark.parametrize("call, message", [
    (lambda: _kernels.dtw(np.zeros((5, 2)), np.zeros((5, 3))), "different dimensions (2 and 3)"),
    (lambda: _kernels.dtw([1.0, np.nan, 2.0], [1.0, 2.0]), "a: non-finite value at sample 1"),
    (lambda: _kernels.dtw_cost([1.0, 2.0], [[1.0, np.inf]]), "b: non-finite value at sample 0, dimension 1"),
    (lambda: _kernels.dtw(np.zeros((2, 2, 2)), np.zeros(3)), "a: expected a series of shape (n,) or (n, d)"),
    (lambda: _kernels.dtw(np.zeros(0), np.zeros(3)), "a: the series is empty"),
    (lambda: _kernels.dtw(np.zeros(4), np.zeros(4), window=-1), "window: r = -1, must be >= 0"),
    (lambda: _kernels.dtw(np.zeros(10), np.zeros(4), window=2), "narrower than the length difference |n - m| = 6"),
    (lambda: _kernels.dtw(np.zeros(4), np.zeros(4), local_cost="manhattan"), "local_cost: 'manhattan'"),
])
def test_dtw_bad_input_names_the_argument(call, message):
    with pytest.raises(ValueError) as e:
        call()
    assert message in str(e.value)


def test_dtw_refuses_what_is_not_numbers():
    with pytest.raises(TypeError, match="a: expected an array of numbers"):
        _kernels.dtw(["x", "y"], [1.0, 2.0])


# ---------------------------------------------------------------- synchronisation


def warped_demonstration(reference_fn, length, rng, bend):
    """reference_fn sampled on a monotone, non-linear clock: the same motion at another pace."""
    u = np.linspace(0.0, 1.0, length)
    clock = u + bend * np.sin(np.pi * u)  # 0 -> 1, monotone for |bend| < 1/pi
    return reference_fn(clock) + rng.normal(scale=1e-3, size=(length, 2)) * [0.01, 10.0]


def motion_and_force(t):
    # A position in metres (centimetre scale) and a force in newtons: units 1000 x apart.
    return np.column_stack([0.02 * np.sin(2 * np.pi * t), 15.0 * np.exp(-((t - 0.6) / 0.1) ** 2)])


def test_synchronise_recovers_planted_time_warps(rng):
    demos = [motion_and_force(np.linspace(0, 1, 200))]
    demos += [warped_demonstration(motion_and_force, n, rng, bend) for n, bend in
              [(170, 0.25), (240, -0.2), (210, 0.3), (190, -0.1)]]
    sync = synchronise(demos, reference=0, window=60)
    assert sync.stacked().shape == (5, 200, 2)
    assert sync.costs[0] == 0.0 and np.array_equal(sync.aligned[0], demos[0])
    reference = demos[0]
    for k in range(1, 5):
        raw = np.interp(np.linspace(0, 1, 200), np.linspace(0, 1, len(demos[k])), demos[k][:, 1])
        # The force peak lands where the reference has it; a plain linear stretch misses it.
        assert np.abs(sync.aligned[k][:, 1] - reference[:, 1]).max() < 0.15 * 15.0
        assert np.abs(raw - reference[:, 1]).max() > 0.3 * 15.0
        assert np.abs(sync.aligned[k][:, 0] - reference[:, 0]).max() < 0.1 * 0.02


def test_synchronise_bad_input_names_the_demonstration(rng):
    good = rng.normal(size=(50, 3))
    with pytest.raises(ValueError, match="demonstration 1 has 2 channels, demonstration 0 has 3"):
        synchronise([good, rng.normal(size=(50, 2))])
    bad = good.copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match="demonstration 1: non-finite value at sample 7, channel 2"):
        synchronise([good, bad])
    with pytest.raises(ValueError, match="narrower than the length difference between demonstration 1"):
        synchronise([good, rng.normal(size=(80, 3))], window=10)
    with pytest.raises(ValueError, match="reference: 5 is not the index"):
        synchronise([good, good], reference=5)
    with pytest.raises(ValueError, match="scale: expected"):
        synchronise([good, good], scale=[1.0, -1.0, 1.0])


# ---------------------------------------------------------------- decomposition (Algorithm 1)


def planted_demonstration(rng):
    """Approach, rotate, insert, complete with random durations: (n, 3) z, tilt, force; splits."""
    durations = rng.integers([40, 25, 30, 20], [70, 45, 50, 40])
    z, tilt, force = [], [], []
    t = [np.linspace(0, 1, d, endpoint=False) for d in durations]
    z += [0.10 - 0.05 * t[0], 0.05 + 0.01 * t[1], 0.06 - 0.04 * t[2], np.full(durations[3], 0.02)]
    tilt += [np.full(durations[0], 0.3), 0.3 * (1 - t[1]), np.zeros(durations[2]), np.zeros(durations[3])]
    force += [np.zeros(durations[0]), np.full(durations[1], 2.0), 5.0 + 2.0 * np.sin(40 * t[2]), np.full(durations[3], 8.0)]
    x = np.column_stack([np.concatenate(z), np.concatenate(tilt), np.concatenate(force)])
    x += rng.normal(size=x.shape) * [0.001, 0.01, 0.3]
    return x, np.cumsum(durations)[:-1]


def test_decomposition_recovers_planted_split_points(rng):
    demos = [planted_demonstration(rng) for _ in range(20)]
    decomposer = ActionDecomposer(["approach", "rotate", "insert", "complete"], window=15, feature_points=5)
    decomposer.fit([x for x, _ in demos[:10]], [labels_from_splits(len(x), s) for x, s in demos[:10]])
    errors = []
    for x, planted in demos[10:]:
        found = decomposer.predict(x)
        assert found.shape == (3,) and np.all(np.diff(found) > 0)
        errors.append(np.abs(found - planted))
        segments = decomposer.decompose(x)
        assert len(segments) == 4 and sum(len(s) for s in segments) == len(x)
    errors = np.array(errors)
    assert errors.mean() <= 1.0, errors
    assert errors.max() <= 3, errors


def test_split_search_is_robust_to_stray_windows():
    scores = np.zeros((3, 30))
    scores[0, :10] = scores[1, 10:20] = scores[2, 20:] = 1
    scores[:, 4] = [0, 0, 1]      # one window misread as the last action
    scores[:, 14:16] = 0          # two windows read as none: the split goes to the centre of the tie
    scores[0, 12] = 1
    scores[1, 12] = 0
    assert split_points(scores).tolist() == [10, 20]
    scores[2, 20:22] = 0          # neither action at the second transition: centre of the tie
    assert split_points(scores).tolist() == [10, 21]


def test_decomposition_bad_input(rng):
    x, splits = planted_demonstration(rng)
    decomposer = ActionDecomposer(["a", "b", "c", "d"])
    with pytest.raises(ValueError, match="not trained"):
        decomposer.predict(x)
    with pytest.raises(ValueError, match="never show action"):
        decomposer.fit([x], [np.minimum(labels_from_splits(len(x), splits), 2)])
    decomposer.fit([x], [labels_from_splits(len(x), splits)])
    with pytest.raises(ValueError, match="has 2 channels, the training demonstrations had 3"):
        decomposer.predict(x[:, :2])
    with pytest.raises(ValueError, match="labels 0: expected one action index per sample"):
        decomposer.fit([x], [np.zeros(3, dtype=int)])
    with pytest.raises(ValueError, match="not increasing"):
        labels_from_splits(10, [5, 3])


# ---------------------------------------------------------------- GMR (5.14)-(5.17)


def random_spd(rng, n):
    a = rng.normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


def conditional_mean(mu, S, dx, x):
    return mu[dx:] + S[dx:, :dx] @ np.linalg.solve(S[:dx, :dx], x - mu[:dx])


def test_gmr_reproduces_a_linear_gaussian_conditional_exactly(rng):
    mu, S = rng.normal(size=5), random_spd(rng, 5)
    skill = GmrSkill.from_mixture([1.0], [mu], [S], input_dim=3)
    X = rng.normal(size=(100, 3)) * 3
    expected = np.array([conditional_mean(mu, S, 3, x) for x in X])
    np.testing.assert_allclose(skill.predict(X), expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(skill.predict(X[0]), expected[0], rtol=0, atol=1e-9)


def test_gmr_near_one_of_two_distant_components_is_that_component(rng):
    mu0, mu1 = np.zeros(4), np.full(4, 100.0)
    S0, S1 = random_spd(rng, 4), random_spd(rng, 4)
    skill = GmrSkill.from_mixture([0.3, 0.7], [mu0, mu1], [S0, S1], input_dim=2)
    for mu, S in ((mu0, S0), (mu1, S1)):
        x = mu[:2] + rng.normal(size=2)
        np.testing.assert_allclose(skill.predict(x), conditional_mean(mu, S, 2, x), rtol=0, atol=1e-9)
    h = skill.responsibilities(np.array([[50.0, 50.0], [0.0, 0.0]]))
    np.testing.assert_allclose(h.sum(axis=1), 1.0)


def test_gmr_support_is_the_demonstrated_region_not_the_per_axis_box(rng):
    """mahalanobis: the smallest distance to a component (the explicit inverse's); support: 1
    within the 99.73 % ellipsoid (rt_controller's radius, 4.4791 for a wrench), the Gaussian's
    decay beyond. Two correlated inputs: a query inside +-3 sigma on each axis but across the
    correlation is far from the data, and the controller must not act on GMR's answer there."""
    mus = [rng.normal(size=8), rng.normal(size=8) + 5.0]
    covs = [random_spd(rng, 8), random_spd(rng, 8)]
    skill = GmrSkill.from_mixture([0.4, 0.6], mus, covs, input_dim=6)
    assert skill.support_radius() == pytest.approx(4.4791, abs=1e-4)   # the C++ table's value
    X = rng.normal(size=(50, 6)) * 4
    expected = np.min([np.sqrt(np.einsum("ni,ij,nj->n", X - m[:6], np.linalg.inv(S[:6, :6]), X - m[:6]))
                       for m, S in zip(mus, covs)], axis=0)
    np.testing.assert_allclose(skill.mahalanobis(X), expected, rtol=1e-9)
    r = skill.support_radius()
    np.testing.assert_allclose(skill.support(X), np.where(expected <= r, 1.0, np.exp(-0.5 * (expected ** 2 - r * r))),
                               rtol=1e-9, atol=1e-300)
    assert skill.support(mus[1][:6]) == 1.0
    S = np.array([[1.0, 0.995, 0.0], [0.995, 1.0, 0.0], [0.0, 0.0, 1.0]])
    pair = GmrSkill.from_mixture([1.0], [np.zeros(3)], [S], input_dim=2)
    assert pair.support([1.5, 1.5]) == 1.0
    assert pair.mahalanobis([1.5, -1.5]) == pytest.approx(30.0)
    assert pair.support([1.5, -1.5]) < 1e-100


def test_gmr_correction_is_what_the_controller_applies(rng):
    """correction: the policy at the query clamped into the per-axis +-3 sigma box, weighed by the
    support at the query itself (rt_controller's wrench -> twist path); inside both it is predict."""
    mus = [np.array([0.0, 0.0, 1.0]), np.array([2.0, 1.0, -1.0])]
    covs = [np.diag([0.25, 1.0, 0.5]), np.diag([1.0, 0.04, 0.5])]
    skill = GmrSkill.from_mixture([0.5, 0.5], mus, covs, input_dim=2)
    low, high = skill.input_box()
    np.testing.assert_allclose(low, [-1.5, -3.0])     # min(mu - 3 sigma): 0 - 3 * 0.5, 0 - 3 * 1
    np.testing.assert_allclose(high, [5.0, 3.0])      # max(mu + 3 sigma): 2 + 3 * 1, 0 + 3 * 1
    inside = np.array([[0.1, 0.2], [1.9, 1.0]])
    np.testing.assert_allclose(skill.correction(inside), skill.predict(inside), rtol=1e-12)
    far = np.array([4.9, -2.9])  # in the box on each axis, but many sigma from both components
    assert skill.support(far) < 1e-6
    assert np.abs(skill.correction(far)).max() < 1e-6 * np.abs(skill.predict(far)).max() + 1e-12
    outside = np.array([40.0, 0.0])  # beyond the box: the answer at the clamped query, fully faded
    assert np.abs(skill.correction(outside)).max() < 1e-300
    assert skill.correction(rng.normal(size=(7, 2))).shape == (7, 1)


def test_gmr_fit_learns_a_linear_policy(rng):
    A, b = rng.normal(size=(2, 3)), rng.normal(size=2)
    X = rng.normal(size=(3000, 3))
    Y = X @ A.T + b + rng.normal(scale=0.05, size=(3000, 2))
    skill = GmrSkill(n_components=1).fit(X, Y)
    Xq = rng.normal(size=(200, 3))
    np.testing.assert_allclose(skill.predict(Xq), Xq @ A.T + b, atol=0.03)


def test_explained_variance_tells_a_reaction_from_tremor(rng):
    """The learner's R^2 per output (pipeline.explained_variance): an output that follows the input
    (a hand that gives way to the force) is explained in proportion to its signal, one that does
    not (tremor) not at all."""
    from workcell.learning.pipeline import explained_variance
    X = rng.normal(size=(4000, 2))
    follows = 2.0 * X[:, 0] + rng.normal(scale=1.0, size=4000)     # signal variance 4, noise 1
    tremor = rng.normal(size=4000)
    Y = np.column_stack([follows, tremor])
    r2 = explained_variance(GmrSkill(n_components=1).fit(X, Y), X, Y)
    assert r2[0] == pytest.approx(0.8, abs=0.03)
    assert abs(r2[1]) < 0.01


def test_bic_picks_the_planted_number_of_components(rng):
    centres = np.array([[0.0, 0.0, 0.0], [6.0, 0.0, 3.0], [0.0, 6.0, -3.0]])
    Z = np.concatenate([c + rng.normal(scale=0.5, size=(300, 3)) for c in centres])
    skill = GmrSkill(n_components="bic", max_components=6).fit(Z[:, :2], Z[:, 2])
    assert len(skill.weights_) == 3, skill.bic_
    assert sorted(skill.bic_) == [1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose(skill.predict([[6.0, 0.0], [0.0, 6.0]]).ravel(), [3.0, -3.0], atol=0.2)


def test_gmr_degenerate_data_give_clear_errors(rng):
    X, Y = rng.normal(size=(100, 3)), rng.normal(size=(100, 2))
    constant = X.copy()
    constant[:, 1] = 4.0
    with pytest.raises(ValueError, match="input variable 1 is the same .* in every sample"):
        GmrSkill(2).fit(constant, Y)
    with pytest.raises(ValueError, match="X has 100 rows and Y 99"):
        GmrSkill(2).fit(X, Y[:99])
    with pytest.raises(ValueError, match="Y: non-finite value at row 3"):
        GmrSkill(2).fit(X, np.where(np.arange(100)[:, None] == 3, np.nan, Y))
    with pytest.raises(ValueError, match="5 samples cannot fit 8"):
        GmrSkill(8).fit(X[:5], Y[:5])
    dependent = np.column_stack([X, X[:, 0] * 2.0])  # an exactly dependent input: regularised, still a model
    assert np.all(np.isfinite(GmrSkill(2).fit(dependent, Y).predict(dependent[:5])))
    skill = GmrSkill(2).fit(X, Y)
    with pytest.raises(ValueError, match="x: expected 3 variables per row, got 2"):
        skill.predict(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="not fitted"):
        GmrSkill(2).predict(np.zeros(3))


def test_singular_covariance_gives_a_clear_error(rng):
    singular = np.ones((4, 4))
    with pytest.raises(ValueError, match="component 1: covariance is not positive definite"):
        GmrSkill.from_mixture([0.5, 0.5], np.zeros((2, 4)), [np.eye(4), singular], input_dim=2)
    nearly = np.eye(4)
    nearly[1, 1] = 1e-16
    with pytest.raises(ValueError, match="component 0: the input block of the covariance is numerically singular"):
        GmrSkill.from_mixture([1.0], np.zeros((1, 4)), [nearly], input_dim=2)
    with pytest.raises(ValueError, match="weights sum to 0.9"):
        GmrSkill.from_mixture([0.5, 0.4], np.zeros((2, 4)), [np.eye(4)] * 2, input_dim=2)


# ---------------------------------------------------------------- the skill model: file and message


NAMES = ["fx", "fy", "fz", "tx", "ty", "tz", "vx", "vy", "vz", "wx", "wy", "wz"]


@pytest.fixture
def model(rng):
    X = rng.normal(size=(600, 6))
    Y = np.tanh(X @ rng.normal(size=(6, 6))) + 0.05 * rng.normal(size=(600, 6))
    skill = GmrSkill(n_components=4).fit(X, Y)
    return SkillModel.from_skill(skill, name="peg_in_hole", frame="tool", variable_names=NAMES, seq=3)


def test_skill_model_round_trip_file_message_file_is_identical(model, tmp_path, rng):
    first = model.save(tmp_path / "a.skill.yaml")
    loaded = SkillModel.load(first)
    assert loaded == model
    data = loaded.encode()
    received = SkillModel.decode(data)
    second = received.save(tmp_path / "b.skill.yaml")
    assert first.read_bytes() == second.read_bytes()
    X = rng.normal(size=(1000, 6))
    assert np.array_equal(received.predict(X), model.predict(X))
    m = received.to_message()
    assert (m.num_components, m.input_dim, m.output_dim, m.dim) == (4, 6, 6, 12)
    assert m.variable_names == NAMES and m.seq == 3 and m.name == "peg_in_hole"
    assert abs(sum(m.weights) - 1.0) < 1e-12
    assert model.next_version().seq == 4


def test_skill_model_bad_files_and_messages(model, tmp_path):
    path = tmp_path / "m.yaml"
    text = model.to_yaml()
    lines = text.splitlines()

    def at(field, what):
        """The error for `field` of the file, at the line where the field stands."""
        line = next(i + 1 for i, line in enumerate(lines) if line.startswith(field + ":"))
        return f":{line}: field '{field}': {what}"

    # each case: (what to change in the file's text, the error it must give)
    cases = {
        "missing": (("frame: tool\n", ""), r":2: field 'frame': missing"),
        "format": (("workcell-skill-model", "something-else"), at("format", "not a workcell skill model")),
        "version": (("version: 1", "version: 2"), at("version", "this reader")),
        "ragged": (("weights: [", "weights: [[1.0], "), at("weights", "not a regular array")),
        "names": (("fx, ", ""), at("variable_names", "expected 12 non-empty")),
        "misspelt": (("utime:", "u_time:"), r":2: field 'utime': missing"),
        "output_dim": (("output_dim: 6", "output_dim: 5"), at("output_dim", "5")),
        "mixture": (("weights: [", "weights: [0.5, "), at("means", "expected 5 rows \\(one per component\\)")),
        "covariance": (("covariances:\n- - [", "covariances:\n- - [-"), at("covariances", "component 0: covariance is not")),
    }
    appended = {
        "yaml": ("\n  - [unbalanced", r":\d+: malformed YAML"),
        "extra": ("gains: 3\n", f":{len(lines) + 1}: field 'gains': unknown field"),
    }
    contents = {key: (text.replace(*change), message) for key, (change, message) in cases.items()}
    contents.update({key: (text + tail, message) for key, (tail, message) in appended.items()})
    for key, (content, message) in contents.items():
        path.write_text(content)
        with pytest.raises(SkillModelError) as e:
            SkillModel.load(path)
        assert str(e.value).startswith(str(path) + ":"), key
        assert re.search(message, str(e.value)), f"{key}: {e.value}"
    # a misspelt field beside the right one is refused even though nothing is missing
    path.write_text(text + "frmae: tool\n")
    with pytest.raises(SkillModelError, match=f":{len(lines) + 1}: field 'frmae': unknown field"):
        SkillModel.load(path)
    with pytest.raises(SkillModelError, match="cannot read"):
        SkillModel.load(tmp_path / "absent.yaml")

    data = model.encode()
    with pytest.raises(SkillModelError, match="truncated"):
        SkillModel.decode(data[:-5])
    with pytest.raises(SkillModelError, match="expected skill_model_t, got a pose_t"):
        SkillModel.decode(lcmtypes.pose_t().encode())
    m = model.to_message()
    m.covariances[2][1] = m.covariances[2][1][:-1]
    with pytest.raises(SkillModelError, match="do not have the sizes"):
        SkillModel.from_message(m)
    m = model.to_message()
    m.covariances[1] = np.ones((12, 12)).tolist()
    with pytest.raises(SkillModelError, match="'peg_in_hole': component 1: covariance is not positive definite"):
        SkillModel.from_message(m)
    with pytest.raises(ValueError, match="at most 16 components"):   # the loop's own limit, refused at once
        GmrSkill.from_mixture(np.full(17, 1 / 17), np.zeros((17, 2)), [np.eye(2)] * 17, input_dim=1)
    with pytest.raises(SkillModelError, match="at most 16 components") as e:   # the same limit, named as the means'
        SkillModel("big", "tool", ("x", "y"), 1, np.full(17, 1 / 17), np.zeros((17, 2)), np.stack([np.eye(2)] * 17))
    assert e.value.field == "means"
