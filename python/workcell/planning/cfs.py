"""Trajectory planning by the convex feasible set algorithm: thesis (7.1)-(7.6), Algorithm 2,
with the distance constraint kept between the knots too.

Each iteration k takes the current trajectory z^(k), linearises every distance constraint (7.1d)
there (the convex feasible set (7.5): d(x^k_t) + grad d(x^k_t) (x_t - x^k_t) >= d_min), keeps the
exact linear constraints of (7.1b), and solves the QP (7.4) min J(z) over that set.

The thesis constrains the knots only, so the robot may cut a corner of an obstacle between two
knots. Here every step (knot t -> t+1, a line in joint space) is also sampled exactly where the
independent dense check samples it (check.py, `robot.step_minima`), and for every pair whose
smallest distance on the step lies strictly between the knots, at s in (0, 1), that sample gets a
row of its own: the sample moves with the knots as x_s = (1-s) x_t + s x_{t+1}, so (7.5) becomes
d(x^k_s) + grad d(x^k_s) ((1-s)(x_t - x^k_t) + s (x_{t+1} - x^k_{t+1})) >= d_min, a row on two
neighbouring knots that keeps the QP banded. Feasibility is then judged on every sample, so a
converged result meets d_min - violation_tolerance on the dense check's samples
(`SolverSettings.between_knots`; off, the thesis's knots-only problem).

The QP's structure never changes: the cost Hessian and the bound, velocity and acceleration rows
are constant, and the distance rows keep one fixed sparsity pattern (one block per knot, or per
step, and robot-obstacle pair), so the QP (qp.py: the banded solver, or OSQP as the reference) is
set up once per shape and each iteration only updates the values of A and the bounds. Pairs
farther than d_min + activation_distance get a row with no lower bound and zero gradient.

When an iterate's linearised rows contradict each other or the limits (a reference deep in an
obstacle, typically), the QP is infeasible; the iteration then takes the step of the elastic QP
(the bounded distance rows softened by penalised slacks, the step within a trust region) and
linearises again, rather than giving up (`_solve_elastic`); after ELASTIC_LIMIT such iterations in
a row it gives up to the caller's OMPL fallback.

Every step is solved within a trust region (the position-bound rows narrowed to `trust` rad per
joint around the iterate) and taken only when the merit J + mu V (V the summed shortfall of the
exact distances below d_min - violation_tolerance) falls by at least RATIO_REJECT of what the
linearised rows predict; otherwise the iterate stays and the region halves (as in SCP/TrajOpt).
Plain sequential linearisation flip-flops on some segments, each step reversing the last.

The iteration stops (converged) when the exact distances are within violation_tolerance of
d_min and either the relative cost change is below cost_tolerance, two feasible steps in a row
changed it by less than SLOW_CHANGE, the largest joint step is below step_tolerance, or no
distance row binds at all (then the iterate is the optimum of the problem without (7.1d) and
satisfies (7.1d), so it is optimal).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .check import DEFAULT_RESOLUTION_M
from .problem import SolverSettings
from .qp import make_qp_solver

STEP_SAMPLES = 2    # rows per step and pair: its smallest sample now, and the one smallest before
STEP_ACTIVATION_M = 0.05   # steps are sampled (and get rows) only where a pair may come this near
                           # d_min: an iterate moves centimetres, and a step left out is provably
                           # farther, so feasibility judged on the sampled steps holds for all
ELASTIC_PRICE = 1e4        # per m^2 of a slack in the elastic QP (the rows' multipliers are ~1, so
                           # a row the QP could meet is missed by ~0.1 mm at most)
ELASTIC_TRUST_RAD = 0.2    # the elastic step's reach per joint
TRUST_INITIAL_RAD = 1.0    # the trust region's first reach per joint (a blocked reference's first
                           # feasible step can be a few tenths of a radian; the ratio test cuts more)
TRUST_MIN_RAD = 1e-3       # below this the region stops shrinking: the step is accepted as it is
RATIO_REJECT = 0.1         # actual / predicted merit decrease below this: the step is refused
RATIO_GROW = 0.75          # above this, with the step on the region's edge: the region doubles
SLOW_CHANGE = 1e-3         # two feasible steps in a row each changing J by less than this (relative):
                           # settled (sequential linearisation creeps along a curved constraint at a
                           # linear rate; its last per-mille costs a dozen iterations)
ELASTIC_LIMIT = 6          # consecutive elastic iterations before CFS gives up (to the OMPL fallback):
                           # the elastic phase either leaves within a few or wanders in the obstacle
PENALTY_MIN = 10.0         # the merit's price per m of summed violation, at least (J is O(1))


class FixedPattern:
    """A sparse matrix whose sparsity pattern is fixed and whose values change: entries are given
    in our own order (rows[i], cols[i]) and mapped once onto the CSC data order, so that an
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
        """Our-order values -> CSC data order (for the QP's update(Ax=...) / (Px=...))."""
        return np.asarray(v)[self.order]

    def matrix(self, data):
        """The CSC matrix with CSC-ordered `data`."""
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)


@dataclass
class Iteration:
    """What one CFS iteration produced (for reports and the feasibility test)."""
    cost: float
    min_distance_m: float          # exact, over the knots (and between them) of the new iterate
    linearised_residual_m: float   # min over the active rows of (linearised distance - d_min)
    step_rad: float                # largest joint change from the previous iterate
    active_rows: int               # distance rows with a lower bound
    elastic: bool = False          # the linearised rows were infeasible: the elastic QP's step
    rejected: bool = False         # the trust-region test refused this step (the iterate stayed)
    trust_rad: float = math.inf    # the trust region's reach per joint this step was solved in
    ratio: float = math.nan        # actual / predicted decrease of the merit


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


@dataclass
class _Distances:
    """The exact distances at an iterate: at the interior knots (D, G: knots x pairs [x dof]) and,
    with between_knots, the smallest on each step (Ds, S, Gs: steps x pairs [x dof]; S the sample's
    s, -1 where the step was not sampled)."""
    D: np.ndarray
    G: np.ndarray
    Ds: np.ndarray | None = None
    S: np.ndarray | None = None
    Gs: np.ndarray | None = None

    def minimum(self):
        low = float(self.D.min()) if self.D.size else math.inf
        if self.Ds is not None and self.Ds.size:
            low = min(low, float(self.Ds.min()))
        return low


class CfsTrajectoryPlanner:
    """CFS for TrajectoryProblem. Keeps its QP between segments of the same shape (horizon, dof,
    pairs, weights, dt, limits): a new segment then only updates vectors. `resolution_m` is the
    dense check's (check.check_path), whose samples the between-knot rows use."""

    def __init__(self, settings: SolverSettings | None = None, resolution_m=DEFAULT_RESOLUTION_M):
        self.settings = settings or SolverSettings()
        self.resolution_m = float(resolution_m)
        self._qp = None
        self._key = None
        self._shape = None

    # -- the QP structure -----------------------------------------------------------------
    def _structure(self, problem):
        """Rows: [bounds (identity); velocity and acceleration; knot distances; step distances].
        Knot row (t, k) touches the dof columns of interior knot t, its entries in (t, k, joint)
        order. Step row (i, k) touches the interior knots among i and i+1 (steps 0 and N-1 start or
        end at a fixed waypoint): (i, k, left joints, right joints) order."""
        n, m, P, N = problem.dof, problem.num_knots, len(problem.pairs), problem.steps
        nv = problem.num_vars
        lin = problem.A_linear.tocoo()
        base = nv + problem.A_linear.shape[0]
        t, k, j = np.meshgrid(np.arange(m), np.arange(P), np.arange(n), indexing="ij")
        rows = [np.arange(nv), nv + lin.row, (base + t * P + k).ravel()]
        cols = [np.arange(nv), lin.col, (t * n + j).ravel()]
        total = base + m * P
        if self.settings.between_knots:
            R = P * STEP_SAMPLES                      # rows per step
            joints = np.arange(n)
            # Step 0: its right knot only (interior knot 0); step N-1: its left only (knot m-1).
            first = (total + np.repeat(np.arange(R), n), np.tile(joints, R))
            last = (total + (N - 1) * R + np.repeat(np.arange(R), n), np.tile((m - 1) * n + joints, R))
            i, r, side, j = np.meshgrid(np.arange(1, N - 1), np.arange(R), np.arange(2), joints, indexing="ij")
            inner = (total + i * R + r, (i - 1 + side) * n + j)
            rows += [first[0], inner[0].ravel(), last[0]]
            cols += [first[1], inner[1].ravel(), last[1]]
            total += N * R
        self._pattern = FixedPattern(np.concatenate(rows), np.concatenate(cols), (total, nv))
        self._fixed_values = np.concatenate([np.ones(nv), lin.data])
        self._num_fixed_rows = base
        self._matrix = self._pattern.matrix(np.zeros(len(self._pattern.rows)))

    @staticmethod
    def _step_entries(left, right):
        """Step rows' entries in pattern order: step 0 has only its right knot, step N-1 only its
        left one, the others both (left then right)."""
        inner = np.concatenate([left[1:-1], right[1:-1]], axis=2)        # (N-2) x P x 2 dof
        return np.concatenate([right[0].ravel(), inner.ravel(), left[-1].ravel()])

    def _setup(self, problem, Ax, lower, upper):
        key = (problem.steps, problem.dof, len(problem.pairs), problem.dt, problem.P.nnz,
               problem.P.data.tobytes(), problem.A_linear.data.tobytes())
        if self._qp is not None and key == self._key:
            self._qp.update(q=problem.q, l=lower, u=upper, Ax=Ax)
            return
        self._qp = make_qp_solver(self.settings.qp_solver, eps=1e-6)
        self._upper_P = sp.triu(problem.P, format="csc")       # the elastic QP's too
        self._qp.setup(self._upper_P, problem.q, self._pattern.matrix(Ax), lower, upper)
        self._key = key

    def _solve_elastic(self, problem, z, Ax, lower, upper, trust=ELASTIC_TRUST_RAD):
        """The QP with each distance row that has a bound softened by a free slack t at the price
        ELASTIC_PRICE t^2: a row that cannot be met is missed by as little as the others allow,
        and a row that can costs nothing (t = 0; a negative t would only tighten it). For an
        iterate whose linearised rows contradict each other or the limits (typically the first,
        on a reference deep in an obstacle): CFS then steps to the least-violating point and
        linearises again. The step stays within ELASTIC_TRUST_RAD of z per joint (on the
        position-bound rows): a linearisation says little a radian away, and unbounded elastic
        steps were seen to jump from one side of an obstacle to the other and back. Set up anew
        each time (the slacks follow the bounded rows), its arrays concatenated from the main
        QP's CSC arrays: the matrix as it is (the unbounded rows stay, inert) with one slack
        column per bounded row, and P (its upper triangle, kept per shape) with the slacks'
        diagonal after it."""
        nv, base = problem.num_vars, self._num_fixed_rows
        bounded = base + np.flatnonzero(np.isfinite(lower[base:]))
        T = len(bounded)
        A0 = self._pattern.matrix(Ax)
        A = sp.csc_matrix((np.concatenate([A0.data, np.ones(T)]), np.concatenate([A0.indices, bounded]),
                           np.concatenate([A0.indptr, A0.indptr[-1] + 1 + np.arange(T)])),
                          shape=(A0.shape[0], nv + T))
        Pu = self._upper_P          # _setup's, of this problem's P (the main QP is always tried first)
        P = sp.csc_matrix((np.concatenate([Pu.data, np.full(T, 2.0 * ELASTIC_PRICE)]),
                           np.concatenate([Pu.indices, nv + np.arange(T)]),
                           np.concatenate([Pu.indptr, Pu.indptr[-1] + 1 + np.arange(T)])), shape=(nv + T, nv + T))
        l, u = lower.copy(), upper.copy()
        reach = min(trust, ELASTIC_TRUST_RAD)
        l[:nv] = np.maximum(l[:nv], z - reach)
        u[:nv] = np.minimum(u[:nv], z + reach)
        solver = make_qp_solver(self.settings.qp_solver, eps=1e-6)
        solver.setup(P, np.concatenate([problem.q, np.zeros(T)]), A, l, u)
        result = solver.solve()
        y = result.y
        result.x, result.y = result.x[:nv], y
        return result

    # -- exact distances and one linearisation (7.5) ---------------------------------------
    def _distances(self, problem, z, ends, previous=None):
        """The exact distances at z: the knots' from one core call; with between_knots, per step
        and pair the smallest sample's (slot 0) and the sample that was smallest at the previous
        iterate (slot 1: without it the smallest sample hops between two neighbours from one
        iteration to the next, each row undoing the other). Only the steps that may come within
        the activation distance are sampled: a point of the robot moves at most `sweep` along a
        step, so no sample is closer than (D_t + D_{t+1} - sweep) / 2."""
        D, G = problem.distance_jacobian(z)
        if not self.settings.between_knots:
            return _Distances(D, G)
        K, P, n = problem.steps, len(problem.pairs), problem.dof
        Ds, S, Gs = np.full((K, P, STEP_SAMPLES), math.inf), np.full((K, P, STEP_SAMPLES), -1.0), \
            np.zeros((K, P, STEP_SAMPLES, n))
        knots = problem.knots(z)
        around = np.vstack([ends[0], D, ends[1]])
        # Per step and pair; against a moving arm the sweep adds how far that arm moves meanwhile.
        bound = 0.5 * (around[:-1] + around[1:] - problem.step_sweeps(knots))
        reach = problem.d_min + min(self.settings.activation_distance, STEP_ACTIVATION_M)
        near = bound < reach
        steps, pairs = np.any(near, axis=1), np.flatnonzero(np.any(near, axis=0))
        if pairs.size:       # only the pairs that come near on some step: far ones cost samples for nothing
            Ds[:, pairs, 0], S[:, pairs, 0], Gs[:, pairs, 0] = problem.step_minima(
                knots, self.resolution_m, steps, pairs, above=reach)
        if previous is not None:
            s_prev = previous[:, :, 0]
            again = (s_prev > 0.0) & (s_prev < 1.0) & (np.abs(s_prev - S[:, :, 0]) > 1e-12) & steps[:, None]
            i, k = np.nonzero(again)
            if i.size:
                Ds[i, k, 1], Gs[i, k, 1] = problem.distances_at(knots, i, s_prev[i, k], k)
                S[i, k, 1] = s_prev[i, k]
        return _Distances(D, G, Ds.reshape(K, P * STEP_SAMPLES), S.reshape(K, P * STEP_SAMPLES),
                          Gs.reshape(K, P * STEP_SAMPLES, n))

    def _linearise(self, problem, z, dist):
        """The distance rows at z: (A, lower) with A the whole constraint matrix (CSC, the
        pattern's) and `lower` the distance rows' bounds. A row is the gradient of its distance
        at its sample, which moves with the knots: row . z = g . x_s(z) less the fixed waypoints'
        part, so (7.5) reads row . z >= d_min - D + row . z^k. Far pairs (and step minima at a
        knot, which the knot rows cover) get a zero row and no bound."""
        reach = problem.d_min + self.settings.activation_distance
        active = dist.D < reach
        G = np.where(active[:, :, None], dist.G, 0.0)
        parts, distances, bounded = [self._fixed_values, G.ravel()], [dist.D.ravel()], [active.ravel()]
        if dist.Ds is not None:
            on_step = (dist.Ds < problem.d_min + min(self.settings.activation_distance, STEP_ACTIVATION_M)) \
            & (dist.S > 0.0) & (dist.S < 1.0)
            s = np.where(on_step, dist.S, 0.0)[:, :, None]
            Gs = np.where(on_step[:, :, None], dist.Gs, 0.0)
            parts.append(self._step_entries((1.0 - s) * Gs, s * Gs))   # d row / d x_t, d row / d x_{t+1}
            distances.append(dist.Ds.ravel())
            bounded.append(on_step.ravel())
        A = self._matrix
        A.data[:] = self._pattern.values(np.concatenate(parts))    # the values change, the pattern never
        at_z = (A @ z)[self._num_fixed_rows:]
        lower = np.where(np.concatenate(bounded), problem.d_min - np.concatenate(distances) + at_z, -math.inf)
        return A, lower

    def _violation(self, problem, dist):
        """V of the merit: the summed shortfall below d_min - violation_tolerance of the exact
        distances at the interior knots and of each step's smallest sample between its knots (m).
        A shortfall within the tolerance is free, as in the convergence test: otherwise the last
        steps, a few microns below d_min for a cost gain as small, are refused for nothing."""
        floor = problem.d_min - self.settings.violation_tolerance
        v = float(np.sum(np.maximum(floor - dist.D, 0.0)))
        if dist.Ds is not None:
            K, P = problem.steps, len(problem.pairs)
            Ds, S = dist.Ds.reshape(K, P, STEP_SAMPLES)[:, :, 0], dist.S.reshape(K, P, STEP_SAMPLES)[:, :, 0]
            v += float(np.sum(np.where((S > 0.0) & (S < 1.0), np.maximum(floor - Ds, 0.0), 0.0)))
        return v

    def _merit_rows(self, problem):
        """The distance rows that V's model sums: the knot rows and each step's slot-0 row (its
        smallest sample), as _violation sums the exact distances."""
        knots = np.ones(problem.num_knots * len(problem.pairs), dtype=bool)
        if not self.settings.between_knots:
            return knots
        slots = np.tile(np.arange(STEP_SAMPLES) == 0, problem.steps * len(problem.pairs))
        return np.concatenate([knots, slots])

    def solve(self, problem) -> TrajectoryResult:
        """Algorithm 2 with a trust region: each QP's step is kept within `trust` rad per joint of
        the iterate (the position-bound rows narrowed), and a step is taken only when the merit
        J + mu V (V: _violation) falls by at least RATIO_REJECT of what the linearised rows
        predict; otherwise the iterate stays, the region halves around the refused step and the
        same linearisation is solved again (one more iteration). A good step on the region's
        edge doubles it. mu is twice the largest multiplier of the last QP that was not elastic (an
        exact penalty), at least PENALTY_MIN. This damps the flip-flop of sequential linearisation (the step reversing
        from one iteration to the next, each linearisation undoing the other's move), which is
        what kept most of the random suite's slow segments from converging."""
        s = self.settings
        started = time.perf_counter()
        shape = (problem.steps, problem.dof, len(problem.pairs), s.between_knots)
        if shape != self._shape:
            self._structure(problem)
            self._shape, self._qp = shape, None
        # The waypoints' distances (fixed knots) bound the first and last steps' samples.
        ends = problem.end_distances()
        z = problem.initial_guess()
        dist = self._distances(problem, z, ends)
        cost, violation = problem.cost(z), self._violation(problem, dist)
        nv, base = problem.num_vars, self._num_fixed_rows
        fixed_lower = np.concatenate([problem.lower_bounds, problem.linear_lower])
        fixed_upper = np.concatenate([problem.upper_bounds, problem.linear_upper])
        rows = self._pattern.shape[0] - base
        upper = np.concatenate([fixed_upper, np.full(rows, math.inf)])
        merit_rows = self._merit_rows(problem)
        trust, penalty = TRUST_INITIAL_RAD, PENALTY_MIN
        history, message, converged = [], "", False
        linearised = False          # A and dist_lower hold the linearisation at z
        elastic_run = 0             # consecutive iterations on the elastic QP
        slow = False                # the last step was feasible and changed J by < SLOW_CHANGE
        for iteration in range(1, s.max_iterations + 1):
            if s.time_limit_s and time.perf_counter() - started > s.time_limit_s:
                message = f"time limit {s.time_limit_s} s reached"
                break
            if not linearised:
                A, dist_lower = self._linearise(problem, z, dist)
                Ax, infeasible = A.data, False
                linearised = True
            lower = np.concatenate([fixed_lower, dist_lower])
            lower[:nv] = np.maximum(problem.lower_bounds, z - trust)
            upper[:nv] = np.minimum(problem.upper_bounds, z + trust)
            result = None
            if not infeasible:      # a narrower region cannot make an infeasible linearisation feasible
                if self._qp is None or iteration == 1:
                    self._setup(problem, Ax, lower, upper)
                else:
                    self._qp.update(l=lower, u=upper, Ax=Ax)
                result = self._qp.solve()
                infeasible = not result.solved and result.status == "primal infeasible"
            elastic = infeasible
            elastic_run = elastic_run + 1 if elastic else 0
            if elastic_run > ELASTIC_LIMIT:
                message = (f"the linearised rows stayed infeasible for {ELASTIC_LIMIT} iterations "
                           f"(elastic steps; {violation * 1e3:.1f} mm summed below d_min)")
                break
            if elastic:
                result = self._solve_elastic(problem, z, Ax, lower, upper, trust)
            if not result.solved:
                message = f"QP {result.status} at iteration {iteration}"
                return self._result(problem, z, False, len(history), history, message, started)
            # Into the position bounds: a QP solved to a tolerance (OSQP's eps) may leave a knot a
            # few microradians outside, which the dense check would call a limit violation.
            z_new = np.clip(result.x, problem.lower_bounds, problem.upper_bounds)
            previous = None if dist.S is None else dist.S.reshape(problem.steps, len(problem.pairs), STEP_SAMPLES)
            dist_new = self._distances(problem, z_new, ends, previous)   # for the tests below and the next linearisation
            new_cost, new_violation = problem.cost(z_new), self._violation(problem, dist_new)
            active = np.isfinite(dist_lower)
            model = (A @ z_new)[base:] - dist_lower          # linearised distance - d_min per row
            residual = float(np.min(model[active])) if active.any() else math.inf   # >= 0 when the QP kept its rows
            duals = result.y[base:]
            if active.any() and not elastic:     # the elastic QP's duals price its slacks, not J
                penalty = max(PENALTY_MIN, 2.0 * float(np.max(np.abs(duals[active]))))
            # Merit J + mu V: exact at z_new (actual) and with V from the linearised rows (predicted).
            predicted_violation = float(np.sum(np.maximum(-s.violation_tolerance - model[active & merit_rows], 0.0)))
            merit = cost + penalty * violation
            predicted = merit - (new_cost + penalty * predicted_violation)
            actual = merit - (new_cost + penalty * new_violation)
            ratio = actual / predicted if predicted > 1e-12 * max(1.0, abs(merit)) else 1.0
            step = float(np.max(np.abs(z_new - z))) if z.size else 0.0
            min_d = dist_new.minimum()
            rejected = ratio < RATIO_REJECT and trust > TRUST_MIN_RAD
            history.append(Iteration(new_cost, min_d, residual, step, int(active.sum()), elastic, rejected, trust, ratio))
            if rejected:            # keep z and its linearisation; solve again in a smaller region
                trust = max(TRUST_MIN_RAD, 0.5 * min(trust, step))
                continue
            if ratio < 0.25:
                trust = max(TRUST_MIN_RAD, 0.5 * min(trust, step))
            elif ratio > RATIO_GROW and step >= 0.99 * trust:
                trust = min(TRUST_INITIAL_RAD, 2.0 * trust)
            binding = bool(np.any(np.abs(duals[active]) > 1e-7)) if active.any() else False
            feasible = min_d >= problem.d_min - s.violation_tolerance
            change = abs(new_cost - cost) / max(abs(new_cost), 1e-12)
            settled = not elastic and (change <= s.cost_tolerance or step <= s.step_tolerance or not binding
                                       or (change <= SLOW_CHANGE and slow))
            slow = not elastic and feasible and change <= SLOW_CHANGE
            z, cost, violation, dist, linearised = z_new, new_cost, new_violation, dist_new, False
            if feasible and settled:
                converged = True
                break
        else:
            message = f"not converged in {s.max_iterations} iterations"
        return self._result(problem, z, converged, len(history), history, message, started)

    @staticmethod
    def _result(problem, z, converged, iterations, history, message, started):
        knots = problem.knots(z)
        return TrajectoryResult(
            solver="cfs", knots=knots, converged=converged, iterations=iterations,
            cost=problem.cost(z), min_distance_m=problem.min_distance(z),
            computation_s=time.perf_counter() - started, message=message, history=history)
