#!/usr/bin/env python3
"""The two-arm planning benchmark (`tools/workcell bench plan --dual`): coupled plans of seeded
crossing scenarios, CFS beside scipy's SLSQP on the same coupled problem, in one run.

Each scenario is `workcell.planning.dual.crossing_tasks(robot, seed)`: the left and the right
LR Mate on the table at (0, +-0.45, 0), each with the table top, their straight joint-space
motions over fig7_8's 19 steps of 0.158 s bringing them at least 2 cm into each other. Both
solvers plan the same coupled problem by `dual.plan_pair` (prioritised: the left arm against the
right standing at its start, then the right against the left's trajectory), both arms at the fixed
step (the first arm not retimed, so that both solvers' second problems are alike), fig7_8's
weights, limits, d_min and solver settings. CFS is timed as the median of `--repeats` plans of
each scenario (a fresh planner each time); SLSQP once per scenario (it takes seconds). The
arm-arm distance of every plan is measured on a 1 ms grid over the whole motion
(`dual.arm_clearance`), against d_min. CFS keeps d_min between the knots (also against the moving
arm); SLSQP constrains the knots only, as in Table 7.1.

Run: WORKCELL_BUILD_DIR=<build dir> .venv/bin/python bench/bench_planning.py --dual [N] [--seed S]
     (tools/workcell bench plan --dual)
"""
import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import statistics  # noqa: E402
import sys  # noqa: E402

import workcell  # noqa: E402
from workcell import paths  # noqa: E402

try:
    from workcell import _core
    from workcell.planning import dual
    from workcell.planning.node import table_obstacle
    from workcell.planning.planner import Planner
    from workcell.planning.problem import load_scenario
except ImportError as exc:
    sys.exit(f"bench_dual_planning: cannot import the planner from {workcell.BUILD_DIR}/python/workcell ({exc}); "
             f"build first (tools/workcell build) or set WORKCELL_BUILD_DIR")

DEFAULT_SCENARIO = paths.ROOT / "python" / "workcell" / "planning" / "scenarios" / "fig7_8.yaml"
STEPS = 19


def with_table(task):
    return dual.ArmTask(task.name, task.base_pose, task.start, task.goal, (table_obstacle(),))


def plan(robot, scenario, left, right, solver):
    """One coupled plan with a fresh planner: (PairPlan, wall-clock s of the two plans with their
    checks, the end points' tests and the 1 ms arm-arm check not counted)."""
    planner = Planner(solver, scenario.settings)
    result = dual.plan_pair(robot, left, right, STEPS, scenario.dt, scenario.d_min, scenario.weights,
                            scenario.limits, scenario.settings, solver=solver, temporal=False, planner=planner)
    return result, result.computation_s


def ok(result):
    return result.converged and result.collision_free


def row(seed, cfs_times, cfs, sqp_time, sqp, straight):
    mm = lambda m: f"{m * 1e3:6.1f}"  # noqa: E731
    sqp_cells = (f"{sqp_time * 1e3:8.0f} {sqp.second.plan.trajectory.iterations:4d} {mm(sqp.clearance.min_distance_m)}"
                 f"{'' if ok(sqp) and sqp.clearance.min_distance_m >= sqp.d_min - 1e-3 else '!'}"
                 if sqp is not None else f"{'-':>8} {'-':>4} {'-':>6}")
    ratio = f"{sqp_time / statistics.median(cfs_times):6.0f}x" if sqp is not None else f"{'-':>7}"
    iterations = f"{cfs.first.plan.trajectory.iterations:2d}+{cfs.second.plan.trajectory.iterations:<3d}"
    return (f"  {seed:4d} | {mm(straight)} | {statistics.median(cfs_times) * 1e3:7.1f} {iterations} "
            f"{mm(cfs.clearance.min_distance_m)}{'' if ok(cfs) else '!'} {cfs.clearance.time_s:5.2f} s "
            f"{cfs.clearance.pair:<22} | {sqp_cells} | {ratio}")


def dual_main(count=5, seed=0, repeats=3, with_sqp=True, scenario_path=DEFAULT_SCENARIO):
    robot = _core.Robot()
    scenario = load_scenario(scenario_path, robot)
    print(f"two arms: {count} crossing scenarios (seeds {seed}..{seed + count - 1}), bases at (0, +-0.45, 0), "
          f"{STEPS} steps of {scenario.dt} s, d_min {scenario.d_min} m; CFS median of {repeats} plans, SLSQP one; "
          f"BLAS threads {os.environ.get('OPENBLAS_NUM_THREADS')}; load average {os.getloadavg()[0]:.2f}")
    print("  coupled plan: left against the right standing at its start, then right against the left's trajectory; "
          "arm-arm mm on a 1 ms grid over the whole motion")
    print("  seed | alone mm | CFS ms    it     mm    at    closest pair           | SLSQP ms   it     mm | "
          "SLSQP/CFS")
    cfs_all, sqp_all, cfs_mm, sqp_mm, sqp_ok, failures = [], [], [], [], [], []
    for s in range(seed, seed + count):
        left, right = (with_table(t) for t in dual.crossing_tasks(robot, s, scenario.d_min, STEPS, scenario.dt))
        times = []
        for _ in range(repeats):
            cfs, elapsed = plan(robot, scenario, left, right, "cfs")
            times.append(elapsed)
        # The right arm's straight motion against the left's plan: what ignoring the left arm would give.
        straight = dual.arm_clearance(robot, left, cfs.first.times, cfs.first.knots, right, cfs.second.times,
                                      _straight(right, len(cfs.second.times))).min_distance_m
        sqp, sqp_time = plan(robot, scenario, left, right, "sqp") if with_sqp else (None, 0.0)
        print(row(s, times, cfs, sqp_time, sqp, straight), flush=True)
        cfs_all.append(statistics.median(times))
        cfs_mm.append(cfs.clearance.min_distance_m)
        if not ok(cfs):
            failures.append(f"seed {s}: CFS {'; '.join(cfs.messages) or 'not collision-free'}")
        if sqp is not None:
            sqp_all.append(sqp_time)
            sqp_mm.append(sqp.clearance.min_distance_m)
            sqp_ok.append(sqp.converged)
    d = scenario.d_min
    print(f"  CFS: median {statistics.median(cfs_all) * 1e3:.1f} ms per coupled plan (max {max(cfs_all) * 1e3:.1f}), "
          f"arm-arm min {min(cfs_mm) * 1e3:.2f} mm (d_min {d * 1e3:.0f} mm: "
          f"{'kept' if min(cfs_mm) >= d - 1e-3 else 'NOT kept'} within 1 mm in {sum(m >= d - 1e-3 for m in cfs_mm)}"
          f"/{len(cfs_mm)})")
    if sqp_all:
        print(f"  SLSQP: median {statistics.median(sqp_all) * 1e3:.0f} ms, converged {sum(sqp_ok)}/{len(sqp_ok)}, "
              f"arm-arm min {min(sqp_mm) * 1e3:.1f} mm "
              f"({sum(m >= d - 1e-3 for m in sqp_mm)}/{len(sqp_mm)} within 1 mm of d_min; it constrains the knots "
              f"only); SLSQP/CFS {statistics.median(sqp_all) / statistics.median(cfs_all):.0f}x (medians)")
    print("  alone mm: the right arm's straight motion against the left's plan (as if planned without it); "
          "! marks a plan that did not converge, is not collision-free or is below d_min - 1 mm")
    for failure in failures:
        print(f"  {failure}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    return 0 if not failures else 1


def _straight(task, knots):
    import numpy as np

    s = np.linspace(0.0, 1.0, knots)[:, None]
    return (1 - s) * task.start + s * task.goal


if __name__ == "__main__":
    sys.exit(dual_main())
