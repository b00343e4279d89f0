"""Tests of the batch collision queries of workcell._core (Contract 2): pair_distances on the batch
kernel against the scalar per-configuration path, step_minima against a scan of check_path's
samples, pair_distances_at at the minima, the lever arms of the core against the formula the
check had in Python, check_path on step_minima against the check's former sample loop, and the
errors that name the bad argument."""
import math
from pathlib import Path

import numpy as np
import pytest

from workcell import _core, planning
from workcell.planning.check import CheckResult, check_path
from workcell.planning.problem import NamedObstacle, PairSet, load_scenario

SCENARIO = Path(planning.__file__).parent / "scenarios" / "fig7_8.yaml"


@pytest.fixture(scope="module")
def scenario(robot):
    return load_scenario(SCENARIO, robot)


@pytest.fixture(scope="module")
def pairs(robot, scenario):
    return PairSet(robot, scenario.obstacles)


def python_lever_arms(robot):
    """The check's lever arms as they were computed in Python before the core had them."""
    model = robot.model
    origins = [T[:3, 3] for T in robot.link_poses(np.zeros(model.dof))]
    links = [float(np.linalg.norm(origins[i + 1] - origins[i])) for i in range(model.dof)]
    arms = np.zeros(model.dof)
    for j in range(1, model.dof + 1):
        for capsule in model.capsules:
            if capsule.link < j:
                continue
            extent = max(np.linalg.norm(capsule.a), np.linalg.norm(capsule.b)) + capsule.radius
            arms[j - 1] = max(arms[j - 1], sum(links[j:capsule.link]) + extent)
    return arms


def former_check_path(robot, obstacles, knots, resolution_m=0.005):
    """check_path's former loop: the samples of each step through pair_distances, one call a step."""
    knots = np.asarray(knots, dtype=float)
    pairs = PairSet(robot, obstacles)
    arms = python_lever_arms(robot)
    best, best_step, best_pair, samples = math.inf, 0, 0, 0
    for k in range(len(knots) - 1):
        a, b = knots[k], knots[k + 1]
        count = max(1, math.ceil(float(arms @ np.abs(b - a)) / resolution_m))
        last = count + 1 if k == len(knots) - 2 else count
        D = pairs.distances_many(a + np.outer(np.arange(last) / count, b - a))
        samples += last
        i, j = np.unravel_index(int(np.argmin(D)), D.shape)
        if D[i, j] < best:
            best, best_step, best_pair = float(D[i, j]), k, int(j)
    name = f"{pairs.capsule_name(best_pair)}/{pairs.obstacle_name(best_pair)}"
    certified = best - resolution_m / 2
    return CheckResult(best, certified, certified > 0, True, samples, best_step, name, resolution_m)


def scalar_distances(robot, obstacles, index_pairs, Q):
    """The scalar path: one FK and capsule_distance_gradient per configuration and pair."""
    D = np.zeros((len(Q), len(index_pairs)))
    G = np.zeros((len(Q), len(index_pairs), robot.model.dof))
    for t, q in enumerate(Q):
        for k, (c, o) in enumerate(index_pairs):
            result, grad = robot.distance_gradient(q, int(c), obstacles[o])
            D[t, k], G[t, k] = result.distance, grad
    return D, G


def test_core_lever_arms_are_the_checks_numbers(robot):
    np.testing.assert_allclose(robot.lever_arms(), python_lever_arms(robot), rtol=1e-15, atol=0)


def test_pair_distances_equal_the_scalar_path(robot, pairs, rng):
    Q = rng.uniform(-2, 2, (37, robot.model.dof))          # 9 blocks and a short one
    D, G = pairs.gradients_many(Q)
    D_ref, G_ref = scalar_distances(robot, pairs.obstacles, pairs.index_pairs, Q)
    np.testing.assert_allclose(D, D_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(G, G_ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(pairs.distances_many(Q), D)
    assert (D < 0).any() and (D > 0).any()


def test_pair_distances_equal_the_scalar_reference_for_every_obstacle_type(robot, rng):
    tilted = np.eye(4)
    tilted[:3, :3] = [[0.36, -0.48, 0.8], [0.8, 0.6, 0.0], [-0.48, 0.64, 0.6]]
    tilted[:3, 3] = [0.45, 0.0, 0.1]
    wall = np.eye(4)
    wall[:3, 3] = [0.0, 0.0, -0.05]
    obstacles = [_core.Obstacle.sphere([0.4, 0.1, 0.3], 0.08), _core.Obstacle.capsule(tilted, 0.25, 0.05),
                 _core.Obstacle.box(tilted, [0.1, 0.15, 0.08]), _core.Obstacle.plane(wall)]
    index = np.array([(c, o) for c in range(len(robot.model.capsules)) for o in range(4)], dtype=np.int32)
    Q = rng.uniform(-2.5, 2.5, (1001, robot.model.dof))
    D, G = robot.pair_distances(Q, obstacles, index, True)
    D_ref, G_ref = robot.pair_distances_scalar(Q, obstacles, index, True)
    np.testing.assert_allclose(D, D_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(G, G_ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(robot.pair_distances_scalar(Q, obstacles, index), D_ref)
    assert all((D[:, index[:, 1] == o] < 0).any() for o in range(4))   # every obstacle penetrated somewhere


def test_step_minima_are_the_minima_of_check_paths_samples(robot, scenario, pairs):
    knots = scenario.segment(robot, 2).reference          # the blocked path 3
    D, S, G = robot.step_minima(knots, pairs.obstacles, pairs.index_pairs, 0.005)
    K, P = len(knots) - 1, len(pairs)
    assert D.shape == S.shape == (K, P) and G.shape == (K, P, robot.model.dof)
    arms = robot.lever_arms()
    for k in range(K):
        a, b = knots[k], knots[k + 1]
        count = max(1, math.ceil(float(arms @ np.abs(b - a)) / 0.005))
        s = np.arange(count + 1) / count
        Ds, Gs = pairs.gradients_many(a + np.outer(s, b - a))
        i = np.argmin(Ds, axis=0)
        np.testing.assert_allclose(D[k], Ds.min(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(S[k], s[i])
        np.testing.assert_allclose(G[k], Gs[i, np.arange(P)], rtol=0, atol=1e-12)
    assert D.min() < -0.05                                  # 6 cm into the pink box on this path
    # The distances and gradients at the minima again, from pair_distances_at.
    steps, index = np.divmod(np.arange(K * P), P)
    Da, Ga = robot.pair_distances_at(knots, pairs.obstacles, pairs.index_pairs, steps, S.ravel(), index)
    np.testing.assert_allclose(Da, D.ravel(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(Ga, G.reshape(K * P, -1), rtol=0, atol=1e-12)


def test_the_steps_mask_samples_only_the_marked_steps(robot, scenario, pairs):
    knots = scenario.segment(robot, 3).reference
    D, S, G = robot.step_minima(knots, pairs.obstacles, pairs.index_pairs, 0.005)
    mask = np.zeros(len(knots) - 1, dtype=bool)
    mask[[2, 5]] = True
    Dm, Sm, Gm = robot.step_minima(knots, pairs.obstacles, pairs.index_pairs, 0.005, mask)
    np.testing.assert_array_equal(Dm[mask], D[mask])
    np.testing.assert_array_equal(Sm[mask], S[mask])
    assert np.all(Dm[~mask] == np.inf) and np.all(Sm[~mask] == -1) and np.all(Gm[~mask] == 0)


def test_above_leaves_out_only_what_provably_stays_above(robot, scenario, pairs):
    knots = scenario.segment(robot, 2).reference
    D, S, G = robot.step_minima(knots, pairs.obstacles, pairs.index_pairs, 0.005)
    Da, Sa, Ga = robot.step_minima(knots, pairs.obstacles, pairs.index_pairs, 0.005, above=0.1)
    skipped = Sa == -1
    assert 0 < skipped.sum() < skipped.size
    np.testing.assert_array_equal(Da[~skipped], D[~skipped])
    np.testing.assert_array_equal(Ga[~skipped], G[~skipped])
    assert np.all(Da[skipped] > 0.1) and np.all(Da[skipped] <= D[skipped] + 1e-15) and np.all(Ga[skipped] == 0)
    assert not np.any(skipped & (D <= 0.1))


def test_check_path_is_the_former_loops_result(robot, scenario, rng):
    paths = [scenario.segment(robot, i).reference for i in range(scenario.num_segments)]
    paths += [rng.uniform(-1.5, 1.5, (n, robot.model.dof)) for n in (2, 3, 9)]
    start = scenario.segment(robot, 0).reference[0]
    paths.append(np.array([start, start, start + 0.2, start + 0.2]))   # zero steps: minima on shared knots
    for knots in paths:
        for resolution in (0.005, 0.03):
            new = check_path(robot, scenario.obstacles, knots, resolution_m=resolution)
            old = former_check_path(robot, scenario.obstacles, knots, resolution)
            assert new.min_distance_m == pytest.approx(old.min_distance_m, abs=1e-12)
            assert (new.samples, new.worst_step, new.worst_pair, new.collision_free) == \
                   (old.samples, old.worst_step, old.worst_pair, old.collision_free)


def test_check_path_of_one_knot_and_of_no_pairs(robot, scenario):
    q = scenario.segment(robot, 0).reference[0]
    assert check_path(robot, scenario.obstacles, q[None, :]).min_distance_m == math.inf
    ball = NamedObstacle("ball", "sphere", _core.Obstacle.sphere([0.4, 0.0, 0.3], 0.05),
                         ignore_capsules=tuple(c.name for c in robot.model.capsules))
    result = check_path(robot, [ball], np.array([q, q + 0.1]))
    assert result.collision_free and result.samples == 0


def test_bad_input_names_the_argument(robot, scenario, pairs):
    knots = scenario.segment(robot, 0).reference
    obstacles, index = pairs.obstacles, pairs.index_pairs
    cases = [
        (lambda: robot.step_minima(knots[:, :4], obstacles, index, 0.005), "knots: expected 6 columns, got 4"),
        (lambda: robot.step_minima(np.where(np.arange(6) == 2, np.nan, knots), obstacles, index, 0.005),
         "knots: row 0 is not finite"),
        (lambda: robot.step_minima(knots, obstacles, index, 0.0), "resolution_m: must be finite and > 0"),
        (lambda: robot.step_minima(knots, obstacles, index, math.nan), "resolution_m: must be finite and > 0"),
        (lambda: robot.step_minima(knots, obstacles, np.array([[0, 9]], dtype=np.int32), 0.005),
         "pairs: row 0 (0, 9) is not a (capsule, obstacle) index pair"),
        (lambda: robot.step_minima(knots, obstacles, index, 0.005, np.ones(3, dtype=bool)), "steps: expected a"),
        (lambda: robot.step_minima(knots, obstacles, index, 0.005, above=math.nan), "above: must not be NaN"),
        (lambda: robot.pair_distances(knots[:, :5], obstacles, index), "configurations: expected 6 columns"),
        (lambda: robot.pair_distances_at(knots, obstacles, index, [len(knots) - 1], [0.5], [0]),
         "steps: entry 0 is"),
        (lambda: robot.pair_distances_at(knots, obstacles, index, [0], [-0.1], [0]), "s: entry 0 is"),
        (lambda: robot.pair_distances_at(knots, obstacles, index, [0], [0.5], [len(index)]), "pair_index: entry 0"),
        (lambda: robot.pair_distances_at(knots, obstacles, index, [0, 1], [0.5], [0]), "the same length"),
    ]
    for call, words in cases:
        with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
            call()
