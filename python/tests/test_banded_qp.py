"""The banded QP solver (workcell.planning.qp "banded", workcell._kernels.BandedQp) held to OSQP,
the reference, on the QPs it exists for: CFS's QPs (7.4) of fig7_8's blocked paths 3 and 4, the
temporal QPs (7.9), random banded QPs; the temporal layer gives the same step durations with
either solver; and bad input is refused by name. The QPs come from bench/bench_qp.py's capture
helpers, so the bench times the very QPs held to OSQP here."""
import importlib.util
import math

import numpy as np
import pytest
import scipy.sparse as sp

from workcell import paths
from workcell.planning.problem import load_scenario
from workcell.planning.qp import QpResult, make_qp_solver
from workcell.planning.temporal import CfsTemporalOptimizer, TemporalProblem

SCENARIO = paths.ROOT / "python" / "workcell" / "planning" / "scenarios" / "fig7_8.yaml"


def _load_bench():
    spec = importlib.util.spec_from_file_location("bench_qp", paths.ROOT / "bench" / "bench_qp.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


bench_qp = _load_bench()


@pytest.fixture(scope="module")
def scenario(robot):
    return load_scenario(SCENARIO, robot)


@pytest.fixture(scope="module")
def cfs_qps(scenario, robot):
    """The CFS QP sequences of paths 3 and 4 (each starts with CFS's first-iteration QP)."""
    return {path: bench_qp.cfs_qps(scenario.segment(robot, path - 1), scenario.settings) for path in (3, 4)}


@pytest.fixture(scope="module")
def temporal_problems(scenario, robot):
    from workcell.planning.planner import plan_scenario
    plans = plan_scenario(scenario, robot, "cfs", temporal=False)
    return [TemporalProblem(p.trajectory.knots, scenario.limits, scenario.weights, scenario.settings.min_step_s)
            for p in plans]


def solve(name, qp, eps):
    solver = make_qp_solver(name, eps=eps)
    solver.setup(*qp)
    return solver.solve()


def kkt_residuals(qp, result):
    """(stationarity, infeasibility, complementarity, wrong-sign dual) of a result, each the largest
    over the rows, relative to the problem's scale."""
    P_upper, q, A, l, u = qp
    P = P_upper + sp.triu(P_upper, k=1).T
    x, y = result.x, result.y
    ax = A @ x
    scale = 1.0 + np.max(np.abs(q)) + np.max(np.abs(A.T @ y))
    stationarity = np.max(np.abs(P @ x + q + A.T @ y)) / scale
    room = 1.0 + np.abs(ax)
    infeasibility = np.max(np.maximum(np.maximum(l - ax, ax - u), 0.0) / room)
    lower_gap = np.where(np.isfinite(l), ax - l, np.inf)
    upper_gap = np.where(np.isfinite(u), u - ax, np.inf)
    # y < 0 only at the lower bound, y > 0 only at the upper one: |y| times the gap of its side.
    complementarity = np.max(np.where(y < 0, -y * np.minimum(lower_gap, 1e6), y * np.minimum(upper_gap, 1e6)))
    wrong_sign = max(np.max(np.where(np.isinf(l), np.maximum(-y, 0), 0.0)), np.max(np.where(np.isinf(u), np.maximum(y, 0), 0.0)))
    return stationarity, infeasibility, complementarity / scale, wrong_sign / scale


def assert_same_solution(qp, banded, osqp, tolerance):
    assert banded.solved and banded.status == "solved", banded.status
    assert osqp.solved, osqp.status
    # The banded solver is exact at its active set: the KKT conditions to rounding.
    for what, value in zip(("stationarity", "infeasibility", "complementarity", "dual sign"), kkt_residuals(qp, banded)):
        assert value <= 1e-8, f"banded: {what} {value:.2e}"
    # OSQP agrees to its own tolerance.
    scale = 1.0 + np.max(np.abs(banded.x))
    assert np.max(np.abs(banded.x - osqp.x)) <= tolerance * scale
    P_upper, q = qp[0], qp[1]
    P = P_upper + sp.triu(P_upper, k=1).T
    cost = lambda x: 0.5 * x @ (P @ x) + q @ x  # noqa: E731
    assert cost(banded.x) <= cost(osqp.x) + tolerance * (1.0 + abs(cost(osqp.x)))


# ---------------------------------------------------------------------------------------------
# Against OSQP
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("path", [3, 4])
def test_cfs_qps_of_the_blocked_paths_match_osqp(cfs_qps, path):
    qps = cfs_qps[path]
    assert len(qps) >= 3
    for qp in qps:
        banded, osqp = solve("banded", qp, 1e-6), solve("osqp", qp, 1e-6)
        assert_same_solution(qp, banded, osqp, 1e-4)
        # Distance rows bind (the path is blocked), and both solvers find the same ones.
        distance_rows = np.isinf(qp[4])          # the rows without an upper bound
        assert np.count_nonzero(banded.y[distance_rows]) > 0
        strong = np.abs(osqp.y) > 1e-3 * np.max(np.abs(osqp.y))
        assert np.all(np.sign(banded.y[strong]) == np.sign(osqp.y[strong]))


def test_cfs_qp_sequence_by_updates_matches_fresh_solves(cfs_qps):
    """One solver set up once and updated (l, Ax) along the sequence, as CFS uses it, with warm
    starts from the previous active set: the same x as a fresh solve of each QP."""
    qps = cfs_qps[3]
    solver = make_qp_solver("banded")
    solver.setup(*qps[0])
    for qp in qps:
        solver.update(q=qp[1], l=qp[3], u=qp[4], Ax=qp[2].data)
        result = solver.solve()
        fresh = solve("banded", qp, 1e-6)
        assert result.solved
        assert np.max(np.abs(result.x - fresh.x)) <= 1e-10


def test_temporal_qps_match_osqp(scenario, temporal_problems):
    optimiser = CfsTemporalOptimizer(scenario.settings)
    checked = 0
    for problem in temporal_problems:
        for qp in bench_qp.temporal_qps(problem, optimiser, np.full(problem.steps, scenario.dt), iterations=4):
            banded, osqp = solve("banded", qp, 1e-8), solve("osqp", qp, 1e-8)
            assert_same_solution(qp, banded, osqp, 1e-6)
            checked += 1
    assert checked >= 10
    # Acceleration rows bind in the temporal QPs (the layer runs into the acceleration bound).
    assert np.count_nonzero(banded.y[problem.steps:]) > 0


def test_random_banded_qps_match_osqp():
    rng = np.random.default_rng(3)
    for _ in range(6):
        qp = bench_qp.random_banded_qp(rng, n=60, b=8, rows=300, width=5, equality_share=0.05)
        banded, osqp = solve("banded", qp, 1e-9), solve("osqp", qp, 1e-9)
        assert_same_solution(qp, banded, osqp, 1e-5)
        assert np.count_nonzero(banded.y) >= 5


def test_both_solvers_give_osqps_dual_signs():
    # min 1/2 |x|^2 - x1 - x2 with x1 + x2 <= 1 (upper active: y > 0) and x1 >= 0.6 (lower: y < 0).
    P = sp.csc_matrix(np.eye(2))
    A = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 0.0]]))
    qp = (P, np.array([-1.0, -1.0]), A, np.array([-math.inf, 0.6]), np.array([1.0, math.inf]))
    for name in ("banded", "osqp"):
        result = solve(name, qp, 1e-9)
        assert isinstance(result, QpResult) and result.solved and result.status == "solved"
        np.testing.assert_allclose(result.x, [0.6, 0.4], atol=1e-6)
        assert result.y[0] > 0.5 and result.y[1] < -0.1, (name, result.y)


def test_infeasible_and_indefinite_qps_are_reported():
    P = sp.csc_matrix(np.eye(2))
    A = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]))
    infeasible = (P, np.zeros(2), A, np.array([2.0, -math.inf, -math.inf]), np.array([math.inf, 0.5, 0.5]))
    for name in ("banded", "osqp"):
        result = solve(name, infeasible, 1e-6)
        assert not result.solved and "infeasible" in result.status
    indefinite = sp.csc_matrix(np.array([[1.0, 2.0], [0.0, 1.0]]))
    result = solve("banded", (indefinite, np.zeros(2), A, -np.ones(3), np.ones(3)), 1e-6)
    assert not result.solved and result.status == "not positive definite"


def test_bad_input_is_refused_by_name():
    P = sp.csc_matrix(np.eye(3))
    A = sp.csc_matrix(np.ones((2, 3)))
    q, l, u = np.zeros(3), -np.ones(2), np.ones(2)
    solver = make_qp_solver("banded")
    with pytest.raises(ValueError, match="update: setup"):
        solver.update(q=q)
    with pytest.raises(ValueError, match=r"q: expected shape \(3,\), got \(2,\)"):
        solver.setup(P, np.zeros(2), A, l, u)
    with pytest.raises(ValueError, match=r"l\[1\] is NaN"):
        solver.setup(P, q, A, np.array([0.0, math.nan]), u)
    with pytest.raises(ValueError, match=r"l\[0\] = 2.000000 > u\[0\]"):
        solver.setup(P, q, A, np.array([2.0, 0.0]), u)
    with pytest.raises(ValueError, match="below the diagonal"):
        solver.setup(sp.csc_matrix(np.ones((3, 3))), q, A, l, u)
    with pytest.raises(ValueError, match="expected CSC format"):
        solver.setup(P, q, sp.csr_matrix(A), l, u)
    with pytest.raises(ValueError, match="A: has 2 columns"):
        solver.setup(P, q, sp.csc_matrix(np.ones((2, 2))), l, u)
    with pytest.raises(TypeError, match="A: expected a scipy.sparse CSC matrix"):
        solver.setup(P, q, np.ones((2, 3)), l, u)
    with pytest.raises(ValueError, match=r"q\[2\] is not finite"):
        solver.setup(P, np.array([0.0, 0.0, math.inf]), A, l, u)
    solver.setup(P, q, A, l, u)
    with pytest.raises(ValueError, match=r"Ax: expected shape \(6,\)"):
        solver.update(Ax=np.ones(5))
    with pytest.raises(ValueError, match="QP solver: 'qpoases', expected one of banded, osqp"):
        make_qp_solver("qpoases")
    with pytest.raises(ValueError, match="eps: must be a number > 0"):
        make_qp_solver("banded", eps=0.0)


# ---------------------------------------------------------------------------------------------
# The temporal layer on either solver
# ---------------------------------------------------------------------------------------------

def test_temporal_layer_gives_the_same_tau_with_either_solver(scenario, temporal_problems):
    banded = CfsTemporalOptimizer(scenario.settings)
    osqp = CfsTemporalOptimizer(scenario.settings, qp_solver="osqp")
    assert banded.qp_solver == "banded"
    for problem in temporal_problems:
        tau0 = np.full(problem.steps, scenario.dt)
        a, b = banded.solve(problem, tau0), osqp.solve(problem, tau0)
        assert a.converged and b.converged and not a.message
        assert a.iterations == b.iterations
        np.testing.assert_allclose(a.tau, b.tau, rtol=1e-6, atol=1e-8)
        assert a.operational_time_s < 0.6 * problem.steps * scenario.dt
    with pytest.raises(ValueError, match="QP solver"):
        CfsTemporalOptimizer(scenario.settings, qp_solver="cvxopt")


def test_temporal_qp_values_match_the_dense_construction(scenario, temporal_problems):
    """The banded, vectorised QP of the temporal layer against the dense Jacobians it replaced:
    P = 2 w4 J'RJ + diag(2 w3 / s^3) and q = -3 w3 / s^2 + 2 w4 J'R(a - J s), J = d a / d s."""
    problem = temporal_problems[2]
    optimiser = CfsTemporalOptimizer(scenario.settings)
    rate = 1.0 / np.linspace(0.08, 0.2, problem.steps)
    P, q, A, lower, upper = optimiser.qp(problem, rate)
    tau = 1.0 / rate
    a, J_tau = problem.jacobian_dense(tau)
    J = J_tau * (-tau**2)
    w = problem.weights
    R = np.tile(w.R, problem.steps + 1)
    P_dense = 2.0 * w.w4 * J.T @ (J * R[:, None]) + np.diag(2.0 * w.w3 / rate**3)
    q_dense = -3.0 * w.w3 / rate**2 + 2.0 * w.w4 * J.T @ (R * (a.ravel() - J @ rate))
    np.testing.assert_allclose(P.toarray(), np.triu(P_dense), rtol=1e-12, atol=1e-12 * np.max(np.abs(P_dense)))
    np.testing.assert_allclose(q, q_dense, rtol=1e-12, atol=1e-12 * np.max(np.abs(q_dense)))
    # At s itself the linearised rows are the bound: plus row (k, j) minus its upper bound is
    # v_{k+1} - v_k - a_max c_k = (a_k - a_max) c_k, the minus row minus its lower bound (a_k + a_max) c_k.
    rows = A @ rate
    N, M = problem.steps, (problem.steps + 1) * problem.dof
    tau_ext = np.r_[0.0, tau, 0.0]
    span = 0.5 * (tau_ext[:-1] + tau_ext[1:])[:, None]
    accel, a_max = problem.accelerations(tau), problem.limits.acceleration
    scale = np.max(np.abs(accel * span))
    np.testing.assert_allclose((rows - upper)[N:N + M], ((accel - a_max) * span).ravel(), atol=1e-12 * scale)
    np.testing.assert_allclose((rows - lower)[N + M:], ((accel + a_max) * span).ravel(), atol=1e-12 * scale)
    np.testing.assert_allclose(rows[:N], rate)
