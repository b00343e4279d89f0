"""Trajectory planning by the convex feasible set algorithm: thesis (7.1)-(7.6), Algorithm 2.

Each iteration k takes the current trajectory z^(k), linearises every distance constraint (7.1d)
there (the convex feasible set (7.5): d(x^k_t) + grad d(x^k_t) (x_t - x^k_t) >= d_min), keeps the
exact linear constraints of (7.1b), and solves the QP (7.4) min J(z) over that set with OSQP. The
cost Hessian and the bound, velocity and acceleration rows never change; the distance rows keep
one fixed sparsity pattern (one block of dof entries per knot and robot-obstacle pair), so the
OSQP problem is set up once and each iteration only updates the values of A and the bounds, warm
started from the previous solution. Pairs farther than d_min + activation_distance from each
other get a row with no lower bound (and zero gradient), which keeps the pattern. The exact
distances and gradients at an iterate come from one core call over all knots and pairs.

The iteration stops (converged) when the exact distances at the knots are within
violation_tolerance of d_min and either the relative cost change or the largest joint step is
below its tolerance, or no distance row binds at all (then the iterate is the optimum of the
problem without (7.1d) and satisfies (7.1d), so it is optimal).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp

from .problem import SolverSettings

SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


class FixedPattern:
    """A sparse matrix whose sparsity pattern is fixed and whose values change: entries are given
    in our own order (rows[i], cols[i]) and mapped once onto OSQP's CSC data order, so that an
    update is one gather, `values(v)`, and never rebuilds the matrix."""

    def __init__(self, rows, cols, shape):
        self.rows, self.cols, self.shape = np.asarray(rows), np.asarray(cols), shape
        markers = sp.csc_matrix((np.arange(1, len(self.rows) + 1, dtype=float), (self.rows, self.cols)), shape=shape)
        markers.sort_indices()
        if markers.nnz != len(self.rows):
            raise ValueError("FixedPattern: repeated entries")
        self.order = markers.data.astype(np.int64) - 1
        self.indices, self.indptr = markers.indices.copy(), markers.indptr.copy()

    def values(self, v):
        """Our-order values -> CSC data order (for OSQP's update(Ax=...) / (Px=...))."""
        return np.asarray(v)[self.order]

    def matrix(self, data):
        """The CSC matrix with CSC-ordered `data`."""
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)


@dataclass
class Iteration:
    """What one CFS iteration produced (for reports and the feasibility test)."""
    cost: float
    min_distance_m: float          # exact, over the knots of the new iterate
    linearised_residual_m: float   # min over the active rows of (linearised distance - d_min)
    step_rad: float                # largest joint change from the previous iterate
    active_rows: int               # distance rows with a lower bound


@dataclass
class TrajectoryResult:
    """A planned segment: knots (N+1) x dof at the problem's dt, and how the solver got there."""
    solver: str
    knots: np.ndarray
    converged: bool
    iterations: int
    cost: float
    min_distance_m: float
    computation_s: float
    message: str = ""
    history: list = field(default_factory=list)
    evaluations: int = 0
    reference: str = "straight"    # x^r: "straight" (the joint-space line) or "ompl" (the fallback's path)


class CfsTrajectoryPlanner:
    """CFS for TrajectoryProblem. Keeps its OSQP problem between segments of the same shape
    (horizon, dof, pairs, weights, dt, limits): a new segment then only updates vectors."""

    def __init__(self, settings: SolverSettings | None = None):
        self.settings = settings or SolverSettings()
        self._osqp = None
        self._key = None
        self._shape = None

    # -- the QP structure -----------------------------------------------------------------
    def _structure(self, problem):
        """Rows: [bounds (identity); velocity and acceleration; distances]. Distance row (t, k)
        touches the dof columns of knot t, its entries in (t, k, joint) order."""
        n, m, P = problem.dof, problem.num_knots, len(problem.pairs)
        nv = problem.num_vars
        lin = problem.A_linear.tocoo()
        base = nv + problem.A_linear.shape[0]
        t, k, j = np.meshgrid(np.arange(m), np.arange(P), np.arange(n), indexing="ij")
        rows = np.concatenate([np.arange(nv), nv + lin.row, (base + t * P + k).ravel()])
        cols = np.concatenate([np.arange(nv), lin.col, (t * n + j).ravel()])
        self._pattern = FixedPattern(rows, cols, (base + m * P, nv))
        self._fixed_values = np.concatenate([np.ones(nv), lin.data])
        self._num_fixed_rows = base

    def _values(self, gradients):
        return self._pattern.values(np.concatenate([self._fixed_values, gradients.ravel()]))

    def _setup(self, problem, Ax, lower, upper):
        key = (problem.steps, problem.dof, len(problem.pairs), problem.dt, problem.P.nnz,
               problem.P.data.tobytes(), problem.A_linear.data.tobytes())
        if self._osqp is not None and key == self._key:
            self._osqp.update(q=problem.q, l=lower, u=upper, Ax=Ax)
            return
        self._osqp = osqp.OSQP()
        self._osqp.setup(P=sp.triu(problem.P, format="csc"), q=problem.q, A=self._pattern.matrix(Ax),
                         l=lower, u=upper, verbose=False, warm_starting=True, polishing=False,
                         eps_abs=1e-6, eps_rel=1e-6, max_iter=20000)
        self._key = key

    # -- one linearisation (7.5) ----------------------------------------------------------
    def _linearise(self, problem, z, D, G):
        """Gradients and lower bounds of the distance rows at z, from the exact distances D and
        gradients G at z (one core call for all knots and pairs); far pairs get a zero row and
        no bound."""
        X = np.reshape(z, (problem.num_knots, problem.dof))
        active = D < problem.d_min + self.settings.activation_distance
        G = np.where(active[:, :, None], G, 0.0)
        lower = np.where(active, problem.d_min - D + np.einsum("tkj,tj->tk", G, X), -math.inf)
        return G, lower

    def solve(self, problem) -> TrajectoryResult:
        s = self.settings
        started = time.perf_counter()
        shape = (problem.steps, problem.dof, len(problem.pairs))
        if shape != self._shape:
            self._structure(problem)
            self._shape, self._osqp = shape, None
        z = problem.initial_guess()
        D, G_exact = problem.distance_jacobian(z)
        cost = problem.cost(z)
        fixed_lower = np.concatenate([problem.lower_bounds, problem.linear_lower])
        fixed_upper = np.concatenate([problem.upper_bounds, problem.linear_upper])
        upper = np.concatenate([fixed_upper, np.full(D.size, math.inf)])
        history, message, converged = [], "", False
        for iteration in range(1, s.max_iterations + 1):
            if s.time_limit_s and time.perf_counter() - started > s.time_limit_s:
                message = f"time limit {s.time_limit_s} s reached"
                break
            G, dist_lower = self._linearise(problem, z, D, G_exact)
            lower = np.concatenate([fixed_lower, dist_lower.ravel()])
            if iteration == 1:
                self._setup(problem, self._values(G), lower, upper)
            else:
                self._osqp.update(l=lower, Ax=self._values(G))
            result = self._osqp.solve(raise_error=False)
            if result.info.status_val not in SOLVED:
                message = f"QP {result.info.status} at iteration {iteration}"
                return self._result(problem, z, False, len(history), history, message, started)
            z_new = result.x
            D, G_exact = problem.distance_jacobian(z_new)     # for the test below and the next linearisation
            new_cost = problem.cost(z_new)
            active = np.isfinite(dist_lower.ravel())
            residual = self._linearised_residual(problem, z_new, G, dist_lower)
            step = float(np.max(np.abs(z_new - z))) if z.size else 0.0
            min_d = float(D.min()) if D.size else math.inf
            history.append(Iteration(new_cost, min_d, residual, step, int(active.sum())))
            duals = result.y[self._num_fixed_rows:]
            binding = bool(np.any(np.abs(duals[active]) > 1e-7)) if active.any() else False
            feasible = min_d >= problem.d_min - s.violation_tolerance
            settled = (abs(new_cost - cost) <= s.cost_tolerance * max(abs(new_cost), 1e-12)
                       or step <= s.step_tolerance or not binding)
            z, cost = z_new, new_cost
            if feasible and settled:
                converged = True
                break
        else:
            message = f"not converged in {s.max_iterations} iterations"
        return self._result(problem, z, converged, len(history), history, message, started)

    @staticmethod
    def _linearised_residual(problem, z_new, G, dist_lower):
        """min over active rows of grad . x_new - lower (>= 0 when the QP kept the row)."""
        active = np.isfinite(dist_lower)
        if not active.any():
            return math.inf
        X = np.reshape(z_new, (problem.num_knots, problem.dof))
        values = np.einsum("tkj,tj->tk", G, X)
        return float(np.min((values - dist_lower)[active]))

    @staticmethod
    def _result(problem, z, converged, iterations, history, message, started):
        knots = problem.knots(z)
        return TrajectoryResult(
            solver="cfs", knots=knots, converged=converged, iterations=iterations,
            cost=problem.cost(z), min_distance_m=problem.min_distance(z),
            computation_s=time.perf_counter() - started, message=message, history=history)
