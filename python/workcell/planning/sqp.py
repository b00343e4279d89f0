"""SQP baselines: SLSQP with exact gradients on the same problem objects as CFS.

Two implementations of the same method, scipy's `minimize(method="SLSQP")` and NLopt's
`LD_SLSQP`, for both layers:

- trajectory planning: TrajectoryProblem's quadratic cost (7.1a) and its gradient, the joint
  limits as bounds, the velocity and acceleration rows of (7.1b), and every distance constraint
  (7.1d) d(x_t) - d_min >= 0 of every checked pair at every interior knot, with the exact
  Jacobian from the core's distance gradients;
- temporal optimisation: TemporalProblem's cost (7.8a) and acceleration bounds, with the exact
  Jacobian of (7.7), and the velocity bound as lower bounds on tau.

Both start from the same point as CFS (the straight reference; tau = dt). The results carry the
same fields as CFS's, so the CLI and the check treat every solver alike.
"""
from __future__ import annotations

import math
import time

import numpy as np
from scipy.optimize import minimize

from .cfs import TrajectoryResult
from .problem import SolverSettings
from .temporal import timed_trajectory

SLSQP_FTOL = 1e-9        # scipy: the objective's precision goal
NLOPT_FTOL_REL = 1e-9    # NLopt: relative change of the objective
MAX_ITERATIONS = 1000


class _TimeUp(Exception):
    """Raised from inside an objective when the time limit is over."""


class _DistanceCache:
    """Distances and their Jacobian at the last z: the solvers ask for the constraint values and
    the Jacobian at the same point in separate calls."""

    def __init__(self, problem):
        self.problem, self._z, self.evaluations = problem, None, 0

    def _update(self, z):
        if self._z is None or not np.array_equal(z, self._z):
            D, G = self.problem.distance_jacobian(z)
            self._z, self._D, self._G = np.array(z), D, G
            self.evaluations += 1

    def values(self, z):
        self._update(z)
        return (self._D - self.problem.d_min).ravel()

    def jacobian(self, z):
        """Dense (num_knots * pairs) x num_vars: row (t, k) holds the gradient at knot t's block."""
        self._update(z)
        p = self.problem
        m, P, n = p.num_knots, len(p.pairs), p.dof
        J = np.zeros((m, P, m, n))
        J[np.arange(m), :, np.arange(m), :] = self._G
        return J.reshape(m * P, m * n)


def _clock(settings, started):
    def check():
        if settings.time_limit_s and time.perf_counter() - started > settings.time_limit_s:
            raise _TimeUp()
    return check


# ---------------------------------------------------------------------------------------------
# Trajectory planning
# ---------------------------------------------------------------------------------------------

def _trajectory_result(solver, problem, z, converged, iterations, evaluations, message, started):
    return TrajectoryResult(solver=solver, knots=problem.knots(z), converged=converged, iterations=iterations,
                            cost=problem.cost(z), min_distance_m=problem.min_distance(z),
                            computation_s=time.perf_counter() - started, message=message, evaluations=evaluations)


def _feasible(problem, z, settings):
    """Distances within violation_tolerance of d_min and the linear rows within 1e-6."""
    lin = problem.A_linear @ z
    linear_ok = np.all(lin >= problem.linear_lower - 1e-6) and np.all(lin <= problem.linear_upper + 1e-6)
    return bool(linear_ok and problem.min_distance(z) >= problem.d_min - settings.violation_tolerance)


def scipy_trajectory(problem, settings: SolverSettings | None = None) -> TrajectoryResult:
    """scipy SLSQP on TrajectoryProblem."""
    settings = settings or SolverSettings()
    started = time.perf_counter()
    check_time = _clock(settings, started)
    distances = _DistanceCache(problem)
    A = problem.A_linear.toarray()

    def cost(z):
        check_time()
        return problem.cost(z)

    constraints = [
        {"type": "ineq", "fun": lambda z: A @ z - problem.linear_lower, "jac": lambda z: A},
        {"type": "ineq", "fun": lambda z: problem.linear_upper - A @ z, "jac": lambda z: -A},
    ]
    if len(problem.pairs):
        constraints.append({"type": "ineq", "fun": distances.values, "jac": distances.jacobian})
    bounds = list(zip(problem.lower_bounds, problem.upper_bounds))
    best = {"z": problem.initial_guess(), "nit": 0}

    def remember(xk):
        best["z"], best["nit"] = np.array(xk), best["nit"] + 1

    try:
        result = minimize(cost, problem.initial_guess(), jac=problem.cost_gradient, method="SLSQP", bounds=bounds,
                          constraints=constraints, callback=remember,
                          options={"maxiter": MAX_ITERATIONS, "ftol": SLSQP_FTOL})
    except _TimeUp:
        return _trajectory_result("sqp", problem, best["z"], False, best["nit"], distances.evaluations,
                                  f"time limit {settings.time_limit_s} s reached", started)
    converged = bool(result.success) and _feasible(problem, result.x, settings)
    message = "" if converged else f"SLSQP: {result.message}"
    return _trajectory_result("sqp", problem, result.x, converged, int(result.nit), distances.evaluations,
                              message, started)


def nlopt_trajectory(problem, settings: SolverSettings | None = None) -> TrajectoryResult:
    """NLopt LD_SLSQP on TrajectoryProblem. NLopt counts no iterations: `iterations` is the number
    of objective evaluations."""
    import nlopt

    settings = settings or SolverSettings()
    started = time.perf_counter()
    check_time = _clock(settings, started)
    distances = _DistanceCache(problem)
    A = problem.A_linear.toarray()
    state = {"evaluations": 0, "z": problem.initial_guess()}

    def objective(z, grad):
        check_time()
        state["evaluations"] += 1
        state["z"] = np.array(z)
        if grad.size:
            grad[:] = problem.cost_gradient(z)
        return problem.cost(z)

    def linear(result, z, grad):          # NLopt's form: c(z) <= 0
        result[:] = np.r_[problem.linear_lower - A @ z, A @ z - problem.linear_upper]
        if grad.size:
            grad[:] = np.vstack([-A, A])

    def distance(result, z, grad):
        result[:] = -distances.values(z)
        if grad.size:
            grad[:] = -distances.jacobian(z)

    opt = nlopt.opt(nlopt.LD_SLSQP, problem.num_vars)
    opt.set_lower_bounds(problem.lower_bounds)
    opt.set_upper_bounds(problem.upper_bounds)
    opt.set_min_objective(objective)
    opt.add_inequality_mconstraint(linear, np.full(2 * A.shape[0], 1e-9))
    if len(problem.pairs):
        opt.add_inequality_mconstraint(distance, np.full(problem.num_knots * len(problem.pairs), 1e-9))
    opt.set_ftol_rel(NLOPT_FTOL_REL)
    opt.set_maxeval(MAX_ITERATIONS * 10)
    message = ""
    try:
        z = opt.optimize(problem.initial_guess())
        code = opt.last_optimize_result()
        converged = code in (nlopt.SUCCESS, nlopt.FTOL_REACHED, nlopt.XTOL_REACHED) and _feasible(problem, z, settings)
        if not converged:
            message = f"NLopt result {code}"
    except _TimeUp:
        z, converged, message = state["z"], False, f"time limit {settings.time_limit_s} s reached"
    except (nlopt.RoundoffLimited, RuntimeError, ValueError) as error:
        z = state["z"]
        converged = _feasible(problem, z, settings)
        message = f"NLopt stopped: {type(error).__name__} {error}".strip()
    return _trajectory_result("sqp-nlopt", problem, z, converged, state["evaluations"], distances.evaluations,
                              message, started)


# ---------------------------------------------------------------------------------------------
# Temporal optimisation
# ---------------------------------------------------------------------------------------------

def _temporal_constraints(problem):
    """Acceleration bounds as g(tau) >= 0 with the exact Jacobian of (7.7)."""
    a_max = np.tile(problem.limits.acceleration, problem.steps + 1)

    def upper(tau):
        return a_max - problem.accelerations(tau).ravel()

    def lower(tau):
        return problem.accelerations(tau).ravel() + a_max

    def upper_jac(tau):
        return -problem.jacobian_dense(tau)[1]

    def lower_jac(tau):
        return problem.jacobian_dense(tau)[1]

    return upper, upper_jac, lower, lower_jac


def scipy_temporal(problem, tau0, settings: SolverSettings | None = None):
    """scipy SLSQP on TemporalProblem, from tau0 (scaled into the bounds first, as CFS does)."""
    settings = settings or SolverSettings()
    started = time.perf_counter()
    tau0 = np.asarray(tau0, dtype=float) * problem.feasible_scale(np.asarray(tau0, dtype=float))
    upper, upper_jac, lower, lower_jac = _temporal_constraints(problem)
    result = minimize(problem.cost, tau0, jac=problem.cost_gradient, method="SLSQP",
                      bounds=[(lo, None) for lo in problem.tau_lower],
                      constraints=[{"type": "ineq", "fun": upper, "jac": upper_jac},
                                   {"type": "ineq", "fun": lower, "jac": lower_jac}],
                      options={"maxiter": MAX_ITERATIONS, "ftol": SLSQP_FTOL})
    tau = np.maximum(result.x, problem.tau_lower)
    scale = problem.feasible_scale(tau)
    converged = bool(result.success) and scale < 1.0 + 1e-3
    return timed_trajectory(problem, tau * scale, "sqp", converged, int(result.nit), time.perf_counter() - started,
                            scale, "" if converged else f"SLSQP: {result.message}")


def nlopt_temporal(problem, tau0, settings: SolverSettings | None = None):
    """NLopt LD_SLSQP on TemporalProblem (iterations: objective evaluations)."""
    import nlopt

    settings = settings or SolverSettings()
    started = time.perf_counter()
    tau0 = np.asarray(tau0, dtype=float) * problem.feasible_scale(np.asarray(tau0, dtype=float))
    state = {"evaluations": 0, "tau": tau0}
    upper, upper_jac, lower, lower_jac = _temporal_constraints(problem)

    def objective(tau, grad):
        state["evaluations"] += 1
        state["tau"] = np.array(tau)
        if grad.size:
            grad[:] = problem.cost_gradient(tau)
        return problem.cost(tau)

    def bounds(result, tau, grad):        # c(tau) <= 0
        result[:] = np.r_[-upper(tau), -lower(tau)]
        if grad.size:
            grad[:] = np.vstack([-upper_jac(tau), -lower_jac(tau)])

    opt = nlopt.opt(nlopt.LD_SLSQP, problem.steps)
    opt.set_lower_bounds(problem.tau_lower)
    opt.set_upper_bounds(np.full(problem.steps, math.inf))
    opt.set_min_objective(objective)
    opt.add_inequality_mconstraint(bounds, np.full(2 * (problem.steps + 1) * problem.dof, 1e-9))
    opt.set_ftol_rel(NLOPT_FTOL_REL)
    opt.set_maxeval(MAX_ITERATIONS * 10)
    message = ""
    try:
        tau = opt.optimize(tau0)
        ok = opt.last_optimize_result() in (nlopt.SUCCESS, nlopt.FTOL_REACHED, nlopt.XTOL_REACHED)
    except (nlopt.RoundoffLimited, RuntimeError, ValueError) as error:
        tau, ok, message = state["tau"], False, f"NLopt stopped: {type(error).__name__}"
    tau = np.maximum(tau, problem.tau_lower)
    scale = problem.feasible_scale(tau)
    converged = ok and scale < 1.0 + 1e-3
    return timed_trajectory(problem, tau * scale, "sqp-nlopt", converged, state["evaluations"],
                            time.perf_counter() - started, scale, message)
