#!/usr/bin/env python3
"""The banded QP solver (workcell.planning.qp "banded") beside OSQP on the same QPs, in one run.

One place for timing the QP solves of trajectory optimisation against their reference: the CFS
QPs (7.4) of fig7_8's blocked paths 3 and 4 (the sequence CFS meets: the first iteration's QP,
then the QP linearised at each solution), the temporal QPs (7.9) of every path, random banded QPs
of CFS's shape, and the temporal layer per path with either solver. Each QP sequence goes to one
solver set up once and then updated, as CFS and the temporal layer use it; both solvers time the
same sequence back to back in each repeat. Columns: the median number of rows active at the
banded solver's solutions; median µs per solve (update + solve; setup excluded) of the banded
solver, of the banded solver without its warm start ("cold") and of OSQP (warm-started, as CFS
sets it up); the ratio; the largest |x_banded - x_osqp| (OSQP stops at eps = 1e-6 for CFS,
1e-8 for the temporal layer; the banded solver is exact to rounding).

The capture helpers (cfs_qps, temporal_qps, random_banded_qp) are the tests' too
(python/tests/test_banded_qp.py), so the bench and the tests hold the solvers to the same QPs.

Run: WORKCELL_BUILD_DIR=<build dir> OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_qp.py [--repeats N]
"""
import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")   # before numpy: every candidate on one core, as CFS runs

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tables import print_table  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / "python" / "workcell" / "planning" / "scenarios" / "fig7_8.yaml"


# ---------------------------------------------------------------------------------------------
# QPs to solve
# ---------------------------------------------------------------------------------------------

def csc_pattern(rows, cols, shape):
    """(indices, indptr, order): the CSC pattern of entries (rows[i], cols[i]) and the permutation
    taking values in that entry order to CSC data order (so a sequence keeps one pattern)."""
    markers = sp.csc_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=shape)
    markers.sort_indices()
    return markers.indices.copy(), markers.indptr.copy(), markers.data.astype(np.int64) - 1


def cfs_qps(problem, settings, iterations=8, solver="banded"):
    """The QPs (7.4) of a CFS run on `problem`, as (P upper CSC, q, A CSC, l, u), all with one
    pattern of A: rows [identity bounds; velocity and acceleration rows; one distance row per
    interior knot and pair, touching that knot's dof columns]. The first is CFS's first iteration
    (linearised at the reference); each next one is linearised (7.5) at the previous QP's solution
    by `solver`, far pairs (beyond d_min + activation_distance) keeping a zero row without bound,
    as cfs.py builds them. Stops early when the solution moves less than 1e-6 rad."""
    from workcell.planning.qp import make_qp_solver
    n, K, Pn = problem.dof, problem.num_knots, len(problem.pairs)
    nv = problem.num_vars
    lin = problem.A_linear.tocoo()
    base = nv + problem.A_linear.shape[0]
    t, k, j = np.meshgrid(np.arange(K), np.arange(Pn), np.arange(n), indexing="ij")
    rows = np.concatenate([np.arange(nv), nv + lin.row, (base + t * Pn + k).ravel()])
    cols = np.concatenate([np.arange(nv), lin.col, (t * n + j).ravel()])
    shape = (base + K * Pn, nv)
    indices, indptr, order = csc_pattern(rows, cols, shape)
    fixed_values = np.concatenate([np.ones(nv), lin.data])
    fixed_lower = np.concatenate([problem.lower_bounds, problem.linear_lower])
    fixed_upper = np.concatenate([problem.upper_bounds, problem.linear_upper])
    upper = np.concatenate([fixed_upper, np.full(K * Pn, math.inf)])
    P = sp.triu(problem.P, format="csc")
    z = problem.initial_guess()
    qps, qp = [], make_qp_solver(solver)
    for _ in range(iterations):
        D, G = problem.distance_jacobian(z)
        X = z.reshape(K, n)
        active = D < problem.d_min + settings.activation_distance
        G = np.where(active[:, :, None], G, 0.0)
        dist_lower = np.where(active, problem.d_min - D + np.einsum("tkj,tj->tk", G, X), -math.inf)
        Ax = np.concatenate([fixed_values, G.ravel()])[order]
        A = sp.csc_matrix((Ax, indices, indptr), shape=shape)
        l = np.concatenate([fixed_lower, dist_lower.ravel()])
        qps.append((P, problem.q.copy(), A, l, upper.copy()))
        qp.setup(*qps[-1])
        result = qp.solve()
        if not result.solved:
            break
        step = np.max(np.abs(result.x - z))
        z = result.x
        if step < 1e-6:
            break
    return qps


def temporal_qps(problem, optimiser, tau0, iterations=8):
    """The temporal QPs (7.9) of `optimiser` (a CfsTemporalOptimizer) on `problem`, from tau0
    scaled into the bounds, each next one at the previous QP's solution clipped into the rate
    bounds (the temporal layer's step without its line search)."""
    from workcell.planning.temporal import MIN_RATE
    from workcell.planning.qp import make_qp_solver
    tau = tau0 * problem.feasible_scale(tau0)
    rate = 1.0 / tau
    qps, qp = [], make_qp_solver("banded")
    for _ in range(iterations):
        qps.append(optimiser.qp(problem, rate))
        qp.setup(*qps[-1])
        result = qp.solve()
        if not result.solved:
            break
        new_rate = np.clip(result.x, MIN_RATE, 1.0 / problem.tau_lower)
        if np.max(np.abs(new_rate - rate)) < 1e-9 * np.max(rate):
            break
        rate = new_rate
    return qps


def random_banded_qp(rng, n=108, b=12, rows=800, width=6, equality_share=0.0):
    """A random QP of CFS's shape: P = B B' + I/10 with half-bandwidth b (upper CSC), rows touching
    `width` consecutive columns, bounds around a feasible point with some rows tight there (so
    some bind)."""
    B = np.zeros((n, n))
    for i in range(n):
        lo = max(0, i - b)
        B[i, lo:i + 1] = rng.normal(size=i + 1 - lo)
    P = B @ B.T + 0.1 * np.eye(n)
    q = 5.0 * rng.normal(size=n)
    A = np.zeros((rows, n))
    start = rng.integers(0, n - width + 1, size=rows)
    for i, c in enumerate(start):
        A[i, c:c + width] = rng.normal(size=width)
    x_feasible = 0.3 * rng.normal(size=n)
    at = A @ x_feasible
    kind = rng.random(rows)
    l = np.where(kind < 0.6, at - rng.random(rows), -math.inf)
    u = np.where(kind >= 0.3, at + rng.random(rows), math.inf)
    eq = kind < equality_share
    l[eq] = u[eq] = at[eq]
    return sp.triu(sp.csc_matrix(P), format="csc"), q, sp.csc_matrix(A), l, u


# ---------------------------------------------------------------------------------------------
# Timing
# ---------------------------------------------------------------------------------------------

def run_sequence(name, qps, eps):
    """Set a `name` solver ("banded", "banded cold": without the warm start, "osqp") up with qps[0],
    then update it to each QP in turn and solve: (per-solve seconds, solutions). A QP of another
    pattern than the first gets a new setup (untimed); also the solutions' duals."""
    from workcell.planning.qp import BandedQpSolver, make_qp_solver
    solver = BandedQpSolver(eps, warm_start=False) if name == "banded cold" else make_qp_solver(name, eps=eps)
    times, xs, ys = [], [], []
    P0, _, A0, _, _ = qps[0]
    for i, (P, q, A, l, u) in enumerate(qps):
        same = i > 0 and all(np.array_equal(a, b) for a, b in ((P.indptr, P0.indptr), (P.indices, P0.indices),
                                                                (A.indptr, A0.indptr), (A.indices, A0.indices)))
        if not same:
            solver.setup(P, q, A, l, u)
        started = time.perf_counter()
        if same:   # what changed (CFS: l and A; the temporal layer: all), as its users update
            previous = qps[i - 1]
            solver.update(q=q, l=l, u=u, Px=None if P is previous[0] else P.data, Ax=A.data)
        result = solver.solve()
        times.append(time.perf_counter() - started)
        if not result.solved:
            raise RuntimeError(f"{name}: QP {i} of the sequence: {result.status}")
        xs.append(result.x)
        ys.append(result.y)
    return times, xs, ys


def compare(label, qps, eps, repeats):
    per = {"banded": [], "banded cold": [], "osqp": []}
    solutions = {}
    for _ in range(repeats):
        for name in per:
            times, solutions[name], duals = run_sequence(name, qps, eps)
            if name == "banded":
                solutions["banded duals"] = duals
            per[name].extend(times)
    diff = max(float(np.max(np.abs(a - b))) for a, b in zip(solutions["banded"], solutions["osqp"]))
    b, c, o = (statistics.median(per[name]) * 1e6 for name in per)
    n, m = qps[0][2].shape[1], qps[0][2].shape[0]
    active = statistics.median(np.count_nonzero(y) for y in solutions["banded duals"])
    return [label, f"{n} x {m}", len(qps), f"{active:g}", f"{b:.1f}", f"{c:.1f}", f"{o:.1f}", f"{o / b:.1f}x", f"{diff:.1e}"]


def temporal_layer(scenario, plans, repeats):
    from workcell.planning.temporal import CfsTemporalOptimizer, TemporalProblem
    lines = [["path", "banded ms", "it", "osqp ms", "it", "osqp/banded", "max |tau diff| s", "T s (from)", "cut"]]
    totals = {"banded": 0.0, "osqp": 0.0, "T": 0.0, "T0": 0.0}
    for p in plans:
        problem = TemporalProblem(p.trajectory.knots, scenario.limits, scenario.weights, scenario.settings.min_step_s)
        tau0 = np.full(problem.steps, scenario.dt)
        row = {}
        for name in ("banded", "osqp"):
            optimiser = CfsTemporalOptimizer(scenario.settings, qp_solver=name)
            optimiser.solve(problem, tau0)                       # set up for this shape (as a warm planner)
            times, result = [], None
            for _ in range(repeats):
                started = time.perf_counter()
                result = optimiser.solve(problem, tau0)
                times.append(time.perf_counter() - started)
            row[name] = (statistics.median(times), result)
        (tb, rb), (to, ro) = row["banded"], row["osqp"]
        T, T0 = rb.operational_time_s, scenario.dt * problem.steps
        totals["banded"] += tb
        totals["osqp"] += to
        totals["T"] += T
        totals["T0"] += T0
        lines.append([p.segment, f"{tb * 1e3:.2f}", rb.iterations, f"{to * 1e3:.2f}", ro.iterations, f"{to / tb:.1f}x",
                      f"{np.max(np.abs(rb.tau - ro.tau)):.1e}", f"{T:.3f} ({T0:.2f})", f"{100 * (1 - T / T0):.1f} %"])
    lines.append(["all", f"{totals['banded'] * 1e3:.2f}", "", f"{totals['osqp'] * 1e3:.2f}", "",
                  f"{totals['osqp'] / totals['banded']:.1f}x", "", f"{totals['T']:.3f} ({totals['T0']:.2f})",
                  f"{100 * (1 - totals['T'] / totals['T0']):.1f} %"])
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="repeats of every sequence (default 20)")
    parser.add_argument("--random", type=int, default=20, help="random banded QPs (default 20)")
    args = parser.parse_args(argv)
    try:
        from workcell import _core
        from workcell.planning import planner as plan
        from workcell.planning.problem import load_scenario
        from workcell.planning.temporal import CfsTemporalOptimizer, TemporalProblem
    except ImportError as exc:
        sys.exit(f"bench_qp: cannot import workcell ({exc}); build first or set WORKCELL_BUILD_DIR")
    print(f"bench_qp: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}, load average {os.getloadavg()[0]:.2f}, {args.repeats} repeats",
          flush=True)
    robot = _core.Robot()
    scenario = load_scenario(SCENARIO, robot)
    lines = [["QPs", "n x m", "QPs/seq", "active rows", "banded µs", "banded cold µs", "osqp µs", "osqp/banded", "max |x diff|"]]
    for i in (3, 4):
        qps = cfs_qps(scenario.segment(robot, i - 1), scenario.settings)
        lines.append(compare(f"CFS fig7_8 path {i}", qps, 1e-6, args.repeats))
    plans = plan.plan_scenario(scenario, robot, "cfs", temporal=False)
    optimiser = CfsTemporalOptimizer(scenario.settings)
    temporal = []
    for p in plans:
        problem = TemporalProblem(p.trajectory.knots, scenario.limits, scenario.weights, scenario.settings.min_step_s)
        temporal.extend(temporal_qps(problem, optimiser, np.full(problem.steps, scenario.dt)))
    lines.append(compare("temporal fig7_8 paths 1-5", temporal, 1e-8, args.repeats))
    rng = np.random.default_rng(7)
    randoms = [random_banded_qp(rng) for _ in range(args.random)]
    lines.append(compare("random banded (b = 12)", randoms, 1e-6, max(1, args.repeats // 4)))
    print("\nQP solves (median per solve, update + solve; setup excluded)")
    print_table(lines)
    print("\nTemporal layer per fig7_8 path (CFS's knots; median per solve with a set-up optimiser)")
    print_table(temporal_layer(scenario, plans, args.repeats))
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
