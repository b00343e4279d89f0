"""Temporal optimisation by CFS: thesis (7.7)-(7.9).

One place for timing a planned path: the knots stay and the step durations tau_k become the
variables of (7.8), min w3 ||tau||_1 + w4 ||a||^2_R under the acceleration bound, solved in the
step rates s_k = 1 / tau_k, where the bound's infeasible set is convex (Case 2 of Fig. 7.5) and
its tangent gives the convex feasible set as linear rows, so every iterate meets the bounds
exactly and the cost falls monotonically. The acceleration (7.7) at the ends, the QP and its
start: docs/planning.md, "Temporal optimisation by CFS".
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .problem import SolverSettings
from .qp import make_qp_solver

MIN_RATE = 1e-3     # 1/s: the slowest step rate the QP may choose (tau <= 1000 s)


class TemporalProblem:
    """(7.8) on fixed knots ((N+1) x dof): step durations tau (N,) as the variables."""

    def __init__(self, knots, limits, weights, min_step_s=0.004, v_start=None, v_end=None):
        self.knots = np.asarray(knots, dtype=float)
        self.deltas = np.diff(self.knots, axis=0)              # N x dof
        self.steps, self.dof = self.deltas.shape
        self.limits = limits
        self.weights = weights
        self.v_start = np.zeros(self.dof) if v_start is None else np.asarray(v_start, dtype=float)
        self.v_end = np.zeros(self.dof) if v_end is None else np.asarray(v_end, dtype=float)
        # The velocity bound as a lower bound on each step, and never below min_step_s.
        self.tau_lower = np.maximum(min_step_s, np.max(np.abs(self.deltas) / limits.velocity, axis=1))

    def velocity_terms(self, tau):
        """Extended velocities and time spans around each knot: v_ext (N+2) x dof, span (N+1,)."""
        v = self.deltas / tau[:, None]
        v_ext = np.vstack([self.v_start, v, self.v_end])
        tau_ext = np.concatenate([[0.0], tau, [0.0]])
        span = 0.5 * (tau_ext[:-1] + tau_ext[1:])
        return v, v_ext, span

    def _change_and_span(self, tau):
        """v_{k+1} - v_k ((N+1) x dof, the end velocities outside) and the half-spans (N+1,):
        velocity_terms without the stacking, the temporal layer's inner loop."""
        N = self.steps
        v = self.deltas / tau[:, None]
        dv = np.empty((N + 1, self.dof))
        dv[0] = v[0] - self.v_start
        np.subtract(v[1:], v[:-1], out=dv[1:N])
        dv[N] = self.v_end - v[N - 1]
        span = np.empty(N + 1)
        span[0], span[N] = 0.5 * tau[0], 0.5 * tau[N - 1]
        np.add(tau[:-1], tau[1:], out=span[1:N])
        span[1:N] *= 0.5
        return dv, span

    def accelerations(self, tau):
        """a_k of (7.7), (N+1) x dof."""
        dv, span = self._change_and_span(tau)
        return dv / span[:, None]

    def acceleration_jacobian(self, tau):
        """(a, d a_k / d tau_k, d a_k / d tau_{k+1}): the Jacobian is banded, knot k depends on the
        steps before (column k-1) and after it (column k). Each (N+1) x dof; zero where there is
        no such step."""
        dv, span = self._change_and_span(tau)
        a = dv / span[:, None]
        before = np.zeros_like(a)
        after = np.zeros_like(a)
        # d v_i / d tau_i = -v_i / tau_i = -delta_i / tau_i^2; d span / d tau = 1/2 for both
        # neighbouring steps.
        dv_dtau = self.deltas / (tau**2)[:, None]
        before[1:] = (dv_dtau - 0.5 * a[1:]) / span[1:, None]
        after[:-1] = (-dv_dtau - 0.5 * a[:-1]) / span[:-1, None]
        return a, before, after

    def jacobian_dense(self, tau):
        """d a / d tau as a dense ((N+1) dof) x N matrix (for the SQP baselines)."""
        a, before, after = self.acceleration_jacobian(tau)
        J = np.zeros((self.steps + 1, self.dof, self.steps))
        steps = np.arange(self.steps)
        J[steps + 1, :, steps] = before[1:]
        J[steps, :, steps] = after[:-1]
        return a, J.reshape((self.steps + 1) * self.dof, self.steps)

    @staticmethod
    def jacobian_transpose_times(before, after, v):
        """J' v for the banded J of acceleration_jacobian ((N+1) x dof each) and v (N+1) x dof:
        column i of J holds knot i's after[i] and knot i+1's before[i+1]."""
        return np.einsum("ij,ij->i", after[:-1], v[:-1]) + np.einsum("ij,ij->i", before[1:], v[1:])

    def cost(self, tau):
        """J_T of (7.8a)."""
        a = self.accelerations(tau)
        return float(self.weights.w3 * tau.sum() + self.weights.w4 * ((a * a) @ self.weights.R).sum())

    def cost_gradient(self, tau):
        a, before, after = self.acceleration_jacobian(tau)
        return self.weights.w3 + 2.0 * self.weights.w4 * self.jacobian_transpose_times(before, after, a * self.weights.R)

    def acceleration_violation(self, tau):
        """max over knots and joints of |a| / a_max - 1 (<= 0 when the bounds hold)."""
        return float(np.max(np.abs(self.accelerations(tau)) / self.limits.acceleration) - 1.0)

    def feasible_scale(self, tau):
        """The smallest lambda >= 1 with lambda * tau within every bound."""
        ratio = np.max(np.abs(self.accelerations(tau)) / self.limits.acceleration)
        return max(1.0, math.sqrt(ratio), float(np.max(self.tau_lower / tau)))


@dataclass
class TimedTrajectory:
    """The temporal layer's result: knots at times, with knot velocities for the controller."""
    solver: str
    tau: np.ndarray               # N step durations (s)
    times: np.ndarray             # N+1 knot times from 0 (s)
    knots: np.ndarray             # (N+1) x dof (rad)
    velocities: np.ndarray        # (N+1) x dof at the knots (rad/s)
    accelerations: np.ndarray     # (N+1) x dof, (7.7) (rad/s^2)
    converged: bool
    iterations: int
    cost: float
    computation_s: float
    time_scale: float = 1.0       # the final feasibility scaling lambda
    message: str = ""
    history: list = field(default_factory=list)

    @property
    def operational_time_s(self):
        return float(self.times[-1])


def timed_trajectory(problem, tau, solver, converged, iterations, computation_s, scale=1.0, message="", history=()):
    """Assemble the TimedTrajectory of step durations tau on the problem's knots."""
    v, _, _ = problem.velocity_terms(tau)
    velocities = np.zeros_like(problem.knots)
    velocities[0], velocities[-1] = problem.v_start, problem.v_end
    # Inside: the slope of the parabola through three knots, at the middle one.
    velocities[1:-1] = (v[:-1] * tau[1:, None] + v[1:] * tau[:-1, None]) / (tau[:-1, None] + tau[1:, None])
    return TimedTrajectory(solver, tau, np.concatenate([[0.0], np.cumsum(tau)]), problem.knots, velocities,
                           problem.accelerations(tau), converged, iterations, problem.cost(tau), computation_s,
                           scale, message, list(history))


class CfsTemporalOptimizer:
    """CFS for TemporalProblem in the step rates s = 1/tau. The QP (banded: P tridiagonal, every
    row touching one or two neighbouring steps) goes to workcell.planning.qp's solver `qp_solver`
    ("banded" by default, "osqp" the reference), set up once per problem shape (steps, dof) and
    only updated between iterations and problems."""

    def __init__(self, settings: SolverSettings | None = None, qp_solver="banded"):
        self.settings = settings or SolverSettings()
        self.qp_solver = qp_solver
        make_qp_solver(qp_solver)                   # an unknown name fails here, not at the first solve
        self._solver = None
        self._shape = None

    def _structure(self, steps, dof):
        """The CSC patterns. P: the upper triangle of a tridiagonal N x N, column i holding
        (i-1, i) and (i, i). A ((N + 2M) x N, M = (N+1) dof): [identity (bounds on s); the rows
        L - a_max c_lin <= 0 (knot k, joint j: row N + k dof + j); the rows L + a_max c_lin >= 0
        (row N + M + k dof + j)], column i (step i) touching its knots i and i+1, so each column
        holds, in row order, [1, plus rows of knot i, of knot i+1, minus rows of knot i, of knot i+1]."""
        N, n = steps, dof
        M = (N + 1) * n
        cols = np.arange(N)
        self._P_indptr = np.r_[0, np.arange(1, 2 * N, 2)].astype(np.int32)
        self._P_indices = np.r_[0, np.c_[cols[:-1], cols[1:]].ravel()].astype(np.int32)
        joints = np.arange(n)
        knot_rows = N + cols[:, None] * n + joints                      # plus rows of knot i, N x dof
        self._A_indices = np.hstack([cols[:, None], knot_rows, knot_rows + n, knot_rows + M, knot_rows + M + n]
                                    ).ravel().astype(np.int32)
        self._A_indptr = (np.arange(N + 1) * (1 + 4 * n)).astype(np.int32)
        self._A_shape = (N + 2 * M, N)
        self._ones = np.ones((N, 1))
        # The bounds' constant parts: s >= MIN_RATE, plus rows without a lower, minus rows without an upper bound.
        self._lower = np.r_[np.full(N, MIN_RATE), np.full(2 * M, -math.inf)]
        self._upper = np.full(N + 2 * M, math.inf)
        self._shape, self._solver = (steps, dof), None

    def qp(self, problem, rate):
        """The QP of one CFS iteration at the rates `rate` (N,), as (P upper-triangular CSC, q, A
        CSC, l, u): the cost (7.8a) to second order in s, the acceleration rows linearised in s
        with the half-spans' tangent (the convex feasible set). For tests and benches; solve()
        uses the same values through update()."""
        if (problem.steps, problem.dof) != self._shape:
            self._structure(problem.steps, problem.dof)
        Px, q, Ax, lower, upper = self._qp(problem, np.asarray(rate, dtype=float))
        N = problem.steps
        P = sp.csc_matrix((Px, self._P_indices, self._P_indptr), shape=(N, N))
        A = sp.csc_matrix((Ax, self._A_indices, self._A_indptr), shape=self._A_shape)
        return P, q, A, lower, upper

    def _qp(self, problem, rate):
        """P, q, A values (in the CSC data order of _structure) and bounds of the QP at `rate`.

        With J = d a / d s (banded: knot k's rows depend on s_{k-1} and s_k) and a(s) ~ a0 + J (s - s0),
        the cost w3 sum 1/s + w4 |a|^2_R has the Hessian 2 w4 J'RJ + diag(2 w3 / s^3) and the
        gradient term -3 w3 / s^2 + 2 w4 J'R (a0 - J s0). The acceleration bound |v_{k+1} - v_k| <=
        a_max c_k (c_k the half-span around knot k, convex in s) becomes linear with c_k's tangent:
        c_lin = c0 + grad s, where grad s0 = -c_k(s0), so c0 = 2 c_k(s0)."""
        w, N = problem.weights, problem.steps
        tau = 1.0 / rate
        dv, span = problem._change_and_span(tau)
        a = dv / span[:, None]
        # d a / d s = d a / d tau * (-tau^2): column i holds Ja[i] (knot i) and Jb[i] (knot i+1);
        # with delta_i = v_i tau_i, Ja[i] = (delta_i + a_i tau_i^2 / 2) / c_i and
        # Jb[i] = (-delta_i + a_{i+1} tau_i^2 / 2) / c_{i+1}.
        deltas, half_tau2 = problem.deltas, (0.5 * tau * tau)[:, None]
        Ja = (deltas + a[:-1] * half_tau2) / span[:-1, None]
        Jb = (a[1:] * half_tau2 - deltas) / span[1:, None]
        R = w.R
        # r0 = R (a0 - J s0); J s0 at knot k = Ja[k] s_k + Jb[k-1] s_{k-1}.
        r0 = a.copy()
        r0[:-1] -= Ja * rate[:, None]
        r0[1:] -= Jb * rate[:, None]
        r0 *= R
        JaR, JbR = Ja * R, Jb * R
        Px = np.empty(2 * N - 1)
        Px[0::2] = 2.0 * w.w4 * ((JaR * Ja).sum(axis=1) + (JbR * Jb).sum(axis=1)) + 2.0 * w.w3 / rate**3
        Px[1::2] = 2.0 * w.w4 * (JbR[:-1] * Ja[1:]).sum(axis=1)       # (i, i+1): knot i+1 touches both
        q = 2.0 * w.w4 * ((Ja * r0[:-1]).sum(axis=1) + (Jb * r0[1:]).sum(axis=1)) - 3.0 * w.w3 / rate**2
        # Rows: v_{k+1} - v_k = L s + L0 (column i: +delta_i at knot i, -delta_i at knot i+1), and
        # a_max grad: -a_max / (2 s_i^2) at both knots of step i.
        G = (-0.5 / rate**2)[:, None] * problem.limits.acceleration
        Ax = np.hstack([self._ones, deltas - G, -deltas - G, deltas + G, -deltas + G]).ravel()
        c_term = (2.0 * span[:, None] * problem.limits.acceleration).ravel()
        lower, upper, M = self._lower, self._upper, len(c_term)
        L0 = self._end_velocities(problem)
        upper[:N] = 1.0 / problem.tau_lower
        np.subtract(c_term, L0, out=upper[N:N + M])
        np.subtract(-c_term, L0, out=lower[N + M:])
        return Px, q, Ax, lower.copy(), upper.copy()

    @staticmethod
    def _end_velocities(problem):
        """L0: v_{k+1} - v_k = L s + L0, the end velocities' part ((N+1) dof,)."""
        L0 = np.zeros((problem.steps + 1, problem.dof))
        L0[0], L0[-1] = -problem.v_start, problem.v_end
        return L0.ravel()

    def _solve_qp(self, problem, Px, q, Ax, lower, upper):
        if self._solver is None:
            N = problem.steps
            self._solver = make_qp_solver(self.qp_solver, eps=1e-8)
            self._solver.setup(sp.csc_matrix((Px, self._P_indices, self._P_indptr), shape=(N, N)), q,
                               sp.csc_matrix((Ax, self._A_indices, self._A_indptr), shape=self._A_shape), lower, upper)
        else:
            self._solver.update(Px=Px, q=q, Ax=Ax, l=lower, u=upper)
        return self._solver.solve()

    def solve(self, problem, tau0=None) -> TimedTrajectory:
        s = self.settings
        started = time.perf_counter()
        if (problem.steps, problem.dof) != self._shape:
            self._structure(problem.steps, problem.dof)
        tau = np.full(problem.steps, 0.1) if tau0 is None else np.array(tau0, dtype=float)
        tau = tau * problem.feasible_scale(tau)               # start inside the feasible set
        rate, cost = 1.0 / tau, problem.cost(tau)
        history, converged, message = [], False, ""
        for iteration in range(1, s.temporal_max_iterations + 1):
            result = self._solve_qp(problem, *self._qp(problem, rate))
            if not result.solved:
                message = f"QP {result.status} at iteration {iteration}"
                break
            target = np.clip(result.x, MIN_RATE, 1.0 / problem.tau_lower)
            step, new_rate, new_cost = 1.0, target, problem.cost(1.0 / target)
            while new_cost > cost and step > 1e-3:         # stay in the convex feasible set
                step *= 0.5
                new_rate = rate + step * (target - rate)
                new_cost = problem.cost(1.0 / new_rate)
            if new_cost > cost:                             # no descent along the QP step: stationary
                converged = True
                break
            history.append((new_cost, problem.acceleration_violation(1.0 / new_rate), step))
            settled = cost - new_cost <= s.cost_tolerance * 0.1 * abs(new_cost)
            rate, cost = new_rate, new_cost
            if settled:
                converged = True
                break
        else:
            message = f"not converged in {s.temporal_max_iterations} iterations"
        tau = 1.0 / rate
        scale = problem.feasible_scale(tau)                 # 1 up to the QP's tolerance
        return timed_trajectory(problem, tau * scale, "cfs", converged, len(history),
                                time.perf_counter() - started, scale, message, history)
