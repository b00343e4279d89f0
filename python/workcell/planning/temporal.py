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
import osqp

from .cfs import FixedPattern, SOLVED
from .problem import SolverSettings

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

    def accelerations(self, tau):
        """a_k of (7.7), (N+1) x dof."""
        _, v_ext, span = self.velocity_terms(tau)
        return np.diff(v_ext, axis=0) / span[:, None]

    def acceleration_jacobian(self, tau):
        """(a, d a_k / d tau_k, d a_k / d tau_{k+1}): the Jacobian is banded, knot k depends on the
        steps before (column k-1) and after it (column k). Each (N+1) x dof; zero where there is
        no such step."""
        v, v_ext, span = self.velocity_terms(tau)
        a = np.diff(v_ext, axis=0) / span[:, None]
        before = np.zeros_like(a)
        after = np.zeros_like(a)
        # d v_i / d tau_i = -v_i / tau_i; d span / d tau = 1/2 for both neighbouring steps.
        dv = -v / tau[:, None]
        before[1:] = (-dv) / span[1:, None] - 0.5 * a[1:] / span[1:, None]
        after[:-1] = dv / span[:-1, None] - 0.5 * a[:-1] / span[:-1, None]
        return a, before, after

    def jacobian_dense(self, tau):
        """d a / d tau as a dense ((N+1) dof) x N matrix (for the SQP baselines)."""
        a, before, after = self.acceleration_jacobian(tau)
        J = np.zeros((self.steps + 1, self.dof, self.steps))
        for k in range(self.steps + 1):
            if k >= 1:
                J[k, :, k - 1] = before[k]
            if k < self.steps:
                J[k, :, k] = after[k]
        return a, J.reshape((self.steps + 1) * self.dof, self.steps)

    def cost(self, tau):
        """J_T of (7.8a)."""
        a = self.accelerations(tau)
        return float(self.weights.w3 * np.sum(tau) + self.weights.w4 * np.sum(a * a * self.weights.R))

    def cost_gradient(self, tau):
        a, J = self.jacobian_dense(tau)
        return self.weights.w3 + 2.0 * self.weights.w4 * J.T @ (a * self.weights.R).ravel()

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
    """CFS for TemporalProblem in the step rates s = 1/tau; OSQP set up once per problem shape
    (steps, dof) and only updated between iterations and problems."""

    def __init__(self, settings: SolverSettings | None = None):
        self.settings = settings or SolverSettings()
        self._osqp = None
        self._shape = None

    def _structure(self, steps, dof):
        """P: upper triangle of a tridiagonal N x N. A: [identity (bounds on s); the rows
        L - a_max c_lin <= 0; the rows L + a_max c_lin >= 0], each acceleration row touching the
        step before (column k-1) and after (column k) its knot."""
        N = steps
        self._P_pattern = FixedPattern(np.r_[np.arange(N), np.arange(N - 1)],
                                       np.r_[np.arange(N), np.arange(1, N)], (N, N))
        k, j = np.meshgrid(np.arange(N + 1), np.arange(dof), indexing="ij")
        row = k * dof + j
        has_before, has_after = k >= 1, k < N
        self._J_rows = np.r_[row[has_before], row[has_after]]      # entries of a Jacobian of a
        self._J_cols = np.r_[(k - 1)[has_before], k[has_after]]
        M = (N + 1) * dof
        self._A_pattern = FixedPattern(np.r_[np.arange(N), N + self._J_rows, N + M + self._J_rows],
                                       np.r_[np.arange(N), self._J_cols, self._J_cols], (N + 2 * M, N))
        self._shape, self._osqp = (steps, dof), None

    @staticmethod
    def _velocity_change(problem):
        """v_{k+1} - v_k = Lmat s + L0: Lmat ((N+1) dof x N, banded, constant) and L0 (the end
        velocities)."""
        N, n = problem.steps, problem.dof
        L = np.zeros((N + 1, n, N))
        for k in range(N + 1):
            if k >= 1:
                L[k, :, k - 1] = -problem.deltas[k - 1]
            if k < N:
                L[k, :, k] = problem.deltas[k]
        L0 = np.zeros((N + 1, n))
        L0[0], L0[N] = -problem.v_start, problem.v_end
        return L.reshape((N + 1) * n, N), L0.ravel()

    def _qp(self, problem, rate, L, L0):
        """P, q, A values and bounds of the QP at the rates `rate`."""
        w, N, n = problem.weights, problem.steps, problem.dof
        tau = 1.0 / rate
        a, J_tau = problem.jacobian_dense(tau)
        J = J_tau * (-tau**2)                               # d a / d s = d a / d tau * d tau / d s
        R = np.tile(w.R, N + 1)
        r0 = a.ravel() - J @ rate
        P_dense = 2.0 * w.w4 * J.T @ (J * R[:, None]) + np.diag(2.0 * w.w3 / rate**3)
        q = -3.0 * w.w3 / rate**2 + 2.0 * w.w4 * J.T @ (R * r0)
        # c_k(s) >= c_k(s0) + grad (s - s0): the tangent of the half-spans, per knot.
        tau_ext = np.r_[0.0, tau, 0.0]
        span = 0.5 * (tau_ext[:-1] + tau_ext[1:])                  # c_k at s0
        grad = np.zeros((N + 1, N))
        ks = np.arange(N)
        grad[ks + 1, ks] = -0.5 / rate**2                            # knot after step i
        grad[ks, ks] = -0.5 / rate**2                                # knot before step i
        c0 = span - grad @ rate                                      # c_lin = c0 + grad s
        a_max = np.tile(problem.limits.acceleration, N + 1)
        G = np.repeat(grad, n, axis=0) * a_max[:, None]              # a_max * grad, per row
        c_term = a_max * np.repeat(c0, n)
        plus, minus = L - G, L + G
        A_values = np.r_[np.ones(N), plus[self._J_rows, self._J_cols], minus[self._J_rows, self._J_cols]]
        inf = np.full(len(a_max), math.inf)
        lower = np.r_[np.full(N, MIN_RATE), -inf, -c_term - L0]
        upper = np.r_[1.0 / problem.tau_lower, c_term - L0, inf]
        P_values = P_dense[self._P_pattern.rows, self._P_pattern.cols]
        return self._P_pattern.values(P_values), q, self._A_pattern.values(A_values), lower, upper

    def _solve_qp(self, Px, q, Ax, lower, upper):
        if self._osqp is None:
            self._osqp = osqp.OSQP()
            self._osqp.setup(P=self._P_pattern.matrix(Px), q=q, A=self._A_pattern.matrix(Ax), l=lower, u=upper,
                             verbose=False, warm_starting=True, polishing=False,
                             eps_abs=1e-8, eps_rel=1e-8, max_iter=20000)
        else:
            self._osqp.update(Px=Px, q=q, Ax=Ax, l=lower, u=upper)
        return self._osqp.solve(raise_error=False)

    def solve(self, problem, tau0=None) -> TimedTrajectory:
        s = self.settings
        started = time.perf_counter()
        if (problem.steps, problem.dof) != self._shape:
            self._structure(problem.steps, problem.dof)
        tau = np.full(problem.steps, 0.1) if tau0 is None else np.array(tau0, dtype=float)
        tau = tau * problem.feasible_scale(tau)               # start inside the feasible set
        rate, cost = 1.0 / tau, problem.cost(tau)
        L, L0 = self._velocity_change(problem)
        history, converged, message = [], False, ""
        for iteration in range(1, s.temporal_max_iterations + 1):
            result = self._solve_qp(*self._qp(problem, rate, L, L0))
            if result.info.status_val not in SOLVED:
                message = f"QP {result.info.status} at iteration {iteration}"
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
