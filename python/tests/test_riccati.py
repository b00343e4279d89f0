"""The DARE solver of rt_controller's LQ tracking mode (thesis (3.7)-(3.8), kernels/riccati.hpp)
against scipy.linalg.solve_discrete_are: random stabilisable systems, the thesis's double
integrator at T_s = 1 ms, and the arguments it must refuse."""
import numpy as np
import pytest
import scipy.linalg

from workcell import _kernels


def double_integrator(T, joints=1):
    """(3.4) for `joints` decoupled joints, x = [q1, qd1, q2, qd2, ...], u = [qdd1, qdd2, ...]."""
    a = np.array([[1.0, T], [0.0, 1.0]])
    b = np.array([[0.5 * T * T], [T]])
    return np.kron(np.eye(joints), a), np.kron(np.eye(joints), b)


def residual(a, b, q, r, p):
    s = r + b.T @ p @ b
    return np.abs(q + a.T @ p @ a - a.T @ p @ b @ np.linalg.solve(s, b.T @ p @ a) - p).max() / np.abs(p).max()


def test_random_stabilisable_systems_match_scipy():
    rng = np.random.default_rng(18)
    for trial in range(40):
        n, m = 1 + trial % 7, 1 + trial % 3
        a = rng.normal(scale=0.7, size=(n, n))  # often unstable
        b = rng.normal(size=(n, m))
        L, M = rng.normal(size=(n, n)), rng.normal(size=(m, m))
        q = L @ L.T + 1e-3 * np.eye(n)
        r = M @ M.T + 0.1 * np.eye(m)
        p = _kernels.solve_discrete_are(a, b, q, r)
        expected = scipy.linalg.solve_discrete_are(a, b, q, r)
        np.testing.assert_allclose(p, expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max(), err_msg=f"trial {trial}")
        k, p2, iterations, res = _kernels.dlqr(a, b, q, r)
        np.testing.assert_array_equal(p, p2)
        assert res < 1e-10 and iterations < 60
        np.testing.assert_allclose(k, np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a), rtol=1e-9, atol=1e-12)
        assert np.abs(np.linalg.eigvals(a - b @ k)).max() < 1.0


def test_thesis_double_integrator_at_one_millisecond():
    # Two joints as in the thesis's 4-state model, Q on position and velocity error, R on qdd.
    a, b = double_integrator(1e-3, joints=2)
    q = np.diag([2.0e6, 10.0, 1.0e6, 0.0])
    r = np.diag([1.0, 1.0])
    p = _kernels.solve_discrete_are(a, b, q, r)
    expected = scipy.linalg.solve_discrete_are(a, b, q, r)
    # (scipy's zero blocks are rounding noise of its Schur vectors, ~1e-16 of P.)
    np.testing.assert_allclose(p, expected, rtol=1e-8, atol=1e-14 * np.abs(expected).max())
    assert residual(a, b, q, r, p) < 1e-12
    k, _, iterations, _ = _kernels.dlqr(a, b, q, r)
    assert iterations < 30
    # Decoupled joints: K is block diagonal, and each block is the single joint's gain.
    assert abs(k[0, 2]) < 1e-9 * abs(k[0, 0]) and abs(k[1, 0]) < 1e-9 * abs(k[1, 2])
    a1, b1 = double_integrator(1e-3)
    k1, *_ = _kernels.dlqr(a1, b1, np.diag([1.0e6, 0.0]), [[1.0]])
    np.testing.assert_allclose(k[1, 2:], k1[0], rtol=1e-9)
    # The continuous-time limit: K -> [w^2, sqrt(2) w], w = (q/r)^(1/4) = 31.6 rad/s (within the
    # discretisation's few per cent at w T = 0.03).
    w = 1.0e6 ** 0.25
    np.testing.assert_allclose(k1[0], [w * w, np.sqrt(2.0) * w], rtol=0.05)


def test_single_input_b_as_a_vector_and_scalar_r():
    a, b = double_integrator(1e-3)
    p = _kernels.solve_discrete_are(a, b[:, 0], np.diag([1e4, 1.0]), 2.0)
    np.testing.assert_allclose(p, scipy.linalg.solve_discrete_are(a, b, np.diag([1e4, 1.0]), [[2.0]]), rtol=1e-8)


def test_bad_arguments_are_value_errors_naming_them():
    a, b = double_integrator(1e-3)
    q, r = np.eye(2), np.eye(1)
    with pytest.raises(ValueError, match="A must be square"):
        _kernels.solve_discrete_are(np.ones((2, 3)), b, q, r)
    with pytest.raises(ValueError, match="B must have 2 rows"):
        _kernels.solve_discrete_are(a, np.ones((3, 1)), q, r)
    with pytest.raises(ValueError, match="Q must be 2 x 2"):
        _kernels.solve_discrete_are(a, b, np.eye(3), r)
    with pytest.raises(ValueError, match="R must be 1 x 1"):
        _kernels.solve_discrete_are(a, b, q, np.eye(2))
    with pytest.raises(ValueError, match="A has a non-finite entry"):
        _kernels.solve_discrete_are(np.array([[np.nan, 0], [0, 1]]), b, q, r)
    with pytest.raises(ValueError, match="Q is not symmetric"):
        _kernels.solve_discrete_are(a, b, np.array([[1.0, 0.5], [0.0, 1.0]]), r)
    with pytest.raises(ValueError, match="Q must be positive semi-definite"):
        _kernels.solve_discrete_are(a, b, -q, r)
    with pytest.raises(ValueError, match="R must be positive definite"):
        _kernels.solve_discrete_are(a, b, q, [[0.0]])
    with pytest.raises(ValueError, match="expected a matrix"):
        _kernels.solve_discrete_are(a, b, q, np.ones((1, 1, 1)))
    with pytest.raises(TypeError):
        _kernels.solve_discrete_are(a, b, q, "r")


def test_no_stabilising_solution_is_a_linalg_error():
    # An unstable mode the input cannot reach.
    with pytest.raises(np.linalg.LinAlgError, match="stabilis"):
        _kernels.solve_discrete_are(np.diag([1.5, 0.5]), [[0.0], [1.0]], np.eye(2), [[1.0]])
    # The double integrator with no state weight: its modes stay on the unit circle.
    a, b = double_integrator(1e-3)
    with pytest.raises(np.linalg.LinAlgError, match="stabilis"):
        _kernels.dlqr(a, b, np.zeros((2, 2)), [[1.0]])
