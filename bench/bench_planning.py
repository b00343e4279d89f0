#!/usr/bin/env python3
"""The planning benchmark: thesis Tables 7.1-7.3 and Fig. 7.9, every solver in the same run.

One place for timing the planner against its baselines: on a scenario (default fig7_8, paths 3
and 4 blocked) CFS, scipy's SLSQP, NLopt's LD_SLSQP and OMPL plan every path on the same
TrajectoryProblem objects, each with its own stopping rule (Table 7.1; CFS twice: on the thesis's
problem, d_min at the knots as the baselines solve it, and on the default one, d_min between the
knots too, "CFS+gap"), the temporal layers time CFS+gap's knots (Table 7.2), the operational time before and after (Table 7.3), and a PNG like Fig.
7.9. Each repeat runs every solver one after the other, so all see the same load; BLAS on one
thread. The columns and the method: docs/planning.md, "Benchmark"; measured figures:
bench/README.md, "bench plan".

With `--random N --seed S` it runs the random suite instead (issue 21): N scenarios of
workcell.planning.random_scenarios, every segment planned by CFS through planner.plan_segment (the
dense check and the OMPL fallback included) and, on every K-th scenario, by scipy SLSQP and OMPL;
one table of time percentiles, iterations, success, failure reasons, cost ratio to SQP and the
dense check's clearance against d_min, and the failing scenarios written as scenario files.

With `--dual [N]` it plans two arms sharing the table instead: N seeded crossing scenarios, the
coupled plan (workcell.planning.dual.plan_pair) by CFS and by scipy's SLSQP in the same run, the
arm-arm distance on a 1 ms grid (bench/bench_dual_planning.py).

Run: WORKCELL_BUILD_DIR=<build dir> .venv/bin/python bench/bench_planning.py [--repeats N] [--figure PNG]
     WORKCELL_BUILD_DIR=<build dir> .venv/bin/python bench/bench_planning.py --random N --seed S
     WORKCELL_BUILD_DIR=<build dir> .venv/bin/python bench/bench_planning.py --dual [N] [--seed S] [--repeats R]
     (tools/workcell bench plan)
"""
import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import workcell  # noqa: E402
from workcell import paths  # noqa: E402

try:
    from workcell import _core
    from workcell.planning import planner as plan
    from workcell.planning import problem as problem_module, sqp
    from workcell.cli import scenario_or_none
    from workcell.planning.temporal import CfsTemporalOptimizer, TemporalProblem
    from workcell.planning.check import check_path
    from workcell.planning.ompl_baseline import OmplError, ompl_module
    from workcell.planning import random_scenarios
except ImportError as exc:
    sys.exit(f"bench_planning: cannot import the planner from {workcell.BUILD_DIR}/python/workcell ({exc}); "
             f"build first (tools/workcell build) or set WORKCELL_BUILD_DIR")

DEFAULT_SCENARIO = paths.ROOT / "python" / "workcell" / "planning" / "scenarios" / "fig7_8.yaml"
# Table 7.1's two CFS columns: "cfs" the thesis's problem (d_min at the knots only, as the SQP baselines
# solve it: its cost and time are compared with theirs) and "cfs-gap" the default one, d_min kept between
# the knots too (SolverSettings.between_knots).
TABLE_SOLVERS = ("cfs", "cfs-gap", "sqp", "sqp-nlopt", "ompl")
LABELS = {"cfs": "CFS", "cfs-gap": "CFS+gap", "sqp": "SQP scipy", "sqp-nlopt": "SQP NLopt", "ompl": "OMPL",
          "cfs-blocked": "CFS blocked", "cfs-free": "CFS free"}
THESIS_71 = {1: (0.0033, 0.0043), 2: (0.0033, 0.0031), 3: (0.8938, 46.8098), 4: (0.8397, 48.8767), 5: (0.0031, 0.0032)}
THESIS_72 = {1: 0.0279, 2: 0.0272, 3: 0.0272, 4: 0.0485, 5: 0.0252}


def median(values):
    return statistics.median(values) if values else float("nan")


def ms(seconds):
    return f"{seconds * 1e3:.1f}" if seconds == seconds else "-"


# ---------------------------------------------------------------------------------------------
# Measuring
# ---------------------------------------------------------------------------------------------

def knots_only(scenario):
    """The scenario with CFS constraining d_min at the knots only (the thesis's problem, the SQP baselines')."""
    return dataclasses.replace(scenario, settings=dataclasses.replace(scenario.settings, between_knots=False))


def trajectory_runs(scenario, robot, repeats, solvers):
    """{solver: [[SegmentPlan per path] per repeat]}, trajectory layer only, solvers interleaved;
    "cfs" plans the knots-only problem, "cfs-gap" the scenario's own (between the knots too)."""
    runs = {s: [] for s in solvers}
    for r in range(repeats):
        for solver in solvers:
            print(f"  repeat {r + 1}/{repeats}: {LABELS[solver]}", file=sys.stderr, flush=True)
            if solver == "cfs":
                runs[solver].append(plan.plan_scenario(knots_only(scenario), robot, "cfs", temporal=False))
            elif solver == "cfs-gap":
                runs[solver].append(plan.plan_scenario(scenario, robot, "cfs", temporal=False))
            else:
                runs[solver].append(plan.plan_scenario(scenario, robot, solver, temporal=False))
    return runs


def cold_runs(scenario, robot, repeats, segments):
    """CFS (the scenario's own problem, between the knots too) on each blocked path alone: a fresh
    planner and empty matrix caches each time."""
    times = {i: [] for i in segments}
    for _ in range(repeats):
        for i in segments:
            problem_module._SegmentMatrices._cache.clear()
            started = time.perf_counter()
            plan.Planner("cfs", scenario.settings).trajectory(scenario.segment(robot, i - 1))
            times[i].append(time.perf_counter() - started)
    return times


def temporal_runs(scenario, cfs_plans, repeats):
    """Temporal optimisation of CFS's knots per path: {solver: {path: [TimedTrajectory per repeat]}}."""
    solvers = {"cfs": None, "sqp": sqp.scipy_temporal, "sqp-nlopt": sqp.nlopt_temporal}
    out = {s: {p.segment: [] for p in cfs_plans} for s in solvers}
    for _ in range(repeats):
        optimiser = CfsTemporalOptimizer(scenario.settings)
        for p in cfs_plans:
            problem = TemporalProblem(p.trajectory.knots, scenario.limits, scenario.weights,
                                      scenario.settings.min_step_s)
            tau0 = np.full(problem.steps, scenario.dt)
            out["cfs"][p.segment].append(optimiser.solve(problem, tau0))
            for name in ("sqp", "sqp-nlopt"):
                out[name][p.segment].append(solvers[name](problem, tau0, scenario.settings))
    return out


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------

def table_7_1(runs, cold, tolerance):
    solvers = list(runs)
    paths = [p.segment for p in runs[solvers[0]][0]]
    rows = []
    print("\nTable 7.1  trajectory planning (median ms over the repeats; it = iterations; cost J (7.1a); "
          "min mm by the dense check). CFS: d_min at the knots (the thesis's and the SQP baselines' problem); "
          "CFS+gap: d_min between the knots too (the default)")
    print("  goal (issue 21): blocked paths <= 2 ms, >= 200x scipy SLSQP, cost <= SQP's + 0.1 %; CFS+gap >= d_min - 1 mm")
    header = (f"{'path':>5}" + "".join(f" | {LABELS[s]:>28}" for s in solvers) + " | SQP/CFS | CFS cost vs SQP"
              + (" | CFS+gap cost vs CFS" if "cfs-gap" in solvers and "cfs" in solvers else ""))
    print(header)
    print(f"{'':>5}" + "".join(f" | {'ms':>7} {'it':>4} {'cost':>8} {'mm':>5} " for _ in solvers) + " |")
    for k, path in enumerate(paths):
        row = {"path": path}
        line = f"{path:>5}"
        for s in solvers:
            plans = [run[k] for run in runs[s]]
            last = plans[-1]
            t = median([p.computation_s for p in plans])
            row[s] = {"computation_s": t, "iterations": last.trajectory.iterations, "cost": last.trajectory.cost,
                      "min_distance_m": last.check.min_distance_m, "status": last.status,
                      "reference": last.trajectory.reference}
            flag = " " if last.status == "success" else "!"
            line += (f" | {ms(t):>7} {last.trajectory.iterations:>4} {last.trajectory.cost:>8.5f} "
                     f"{last.check.min_distance_m * 1e3:>5.1f}{flag}")
        sqp_names = [s for s in ("sqp", "sqp-nlopt") if s in row]
        if "cfs" in row and sqp_names:
            faster = min(sqp_names, key=lambda s: row[s]["computation_s"])
            best_cost = min(row[s]["cost"] for s in sqp_names)
            ratio = row[faster]["computation_s"] / row["cfs"]["computation_s"]
            c = row["cfs"]["cost"]
            relation = "=" if abs(c - best_cost) <= tolerance * abs(best_cost) else ("<" if c < best_cost else ">")
            row["ratio"], row["faster_sqp"] = ratio, faster
            row["cost_relation"] = relation
            line += f" | {ratio:>6.0f}x | {relation} ({(c - best_cost) / best_cost * 100:+.4f} %)"
        if "cfs" in row and "cfs-gap" in row:
            gap = (row["cfs-gap"]["cost"] - row["cfs"]["cost"]) / row["cfs"]["cost"]
            row["gap_cost_vs_cfs"] = gap
            line += f" | {gap * 100:+.3f} %"
        rows.append(row)
        print(line)
    for s in solvers:
        total = sum(r[s]["computation_s"] for r in rows)
        verdict = ("all collision-free and converged" if all(r[s]["status"] == "success" for r in rows)
                   else "NOT all successful (! marks)")
        print(f"  total {LABELS[s]}: {ms(total)} ms, {sum(r[s]['iterations'] for r in rows)} iterations, "
              f"cost {sum(r[s]['cost'] for r in rows):.5f}, {verdict}")
    print(f"  CFS cost vs the better SQP cost: '=' within {tolerance:g} relative, '<' lower, '>' higher; "
          "! marks a result that is not a success")
    print("  NLopt's iterations are objective evaluations; OMPL's are RRTConnect tree states; OMPL's cost is "
          "J (7.1a) of its path, which it does not minimise")
    for path, times in cold.items():
        print(f"  cold: CFS+gap on path {path} alone (fresh planner, empty caches): {ms(median(times))} ms")
    print("  thesis (Table 7.1, CFS / SQP s): "
          + ", ".join(f"path {p} {c:.4f} / {s:.4f}" for p, (c, s) in THESIS_71.items()))
    return rows


def table_7_2(temporal, cfs_plans, rows_71):
    print("\nTable 7.2  FRMP: CFS+gap path planning (Table 7.1) and temporal optimisation of its knots "
          "(median ms, iterations, operational time)")
    print(f"{'path':>5} | {'CFS+gap ms':>11} | {'CFS temporal':>20} | {'SQP scipy':>20} | {'SQP NLopt':>20} | SQP/CFS")
    rows = []
    for p, row_71 in zip(cfs_plans, rows_71):
        row = {"path": p.segment}
        line = f"{p.segment:>5} | {ms(row_71['cfs-gap']['computation_s']):>11} |"
        for s in ("cfs", "sqp", "sqp-nlopt"):
            results = temporal[s][p.segment]
            t = median([r.computation_s for r in results])
            last = results[-1]
            row[s] = {"computation_s": t, "iterations": last.iterations, "operational_time_s": last.operational_time_s,
                      "converged": last.converged}
            line += f" {ms(t):>7} {last.iterations:>4} {last.operational_time_s:>6.3f}s |"
        ratio = min(row["sqp"]["computation_s"], row["sqp-nlopt"]["computation_s"]) / row["cfs"]["computation_s"]
        row["ratio"] = ratio
        rows.append(row)
        print(line + f" {ratio:>5.1f}x")
    print(f"  total CFS temporal {ms(sum(r['cfs']['computation_s'] for r in rows))} ms; "
          f"thesis {', '.join(f'{v * 1e3:.1f}' for v in THESIS_72.values())} ms (total 156.1 ms)")
    return rows


def table_7_3(rows_71, rows_72, scenario, cfs_plans):
    before = sum(p.fixed_step_time_s for p in cfs_plans)
    after = sum(r["cfs"]["operational_time_s"] for r in rows_72)
    cfs = sum(r["cfs-gap"]["computation_s"] for r in rows_71)
    frmp = cfs + sum(r["cfs"]["computation_s"] for r in rows_72)
    print("\nTable 7.3  CFS+gap (fixed step) against FRMP (CFS+gap + temporal optimisation)")
    print(f"{'':>18} | {'CFS+gap':>8} | {'FRMP':>8}")
    print(f"{'operational s':>18} | {before:>8.2f} | {after:>8.2f}   ({(after - before) / before * 100:+.1f} %)")
    print(f"{'computation s':>18} | {cfs:>8.4f} | {frmp:>8.4f}")
    print("  thesis: operational 15.00 -> 6.63 s, computation 1.74 -> 1.90 s")
    return {"operational_before_s": before, "operational_after_s": after, "computation_cfs_s": cfs,
            "computation_frmp_s": frmp}


# ---------------------------------------------------------------------------------------------
# The figure (like Fig. 7.9)
# ---------------------------------------------------------------------------------------------

def tcp_path(robot, knots, per_step=6):
    """TCP positions along the joint-space lines between knots."""
    points = []
    for a, b in zip(knots[:-1], knots[1:]):
        for s in np.linspace(0.0, 1.0, per_step, endpoint=False):
            points.append(robot.frame_pose(a + (b - a) * s)[:3, 3])
    points.append(robot.frame_pose(knots[-1])[:3, 3])
    return np.array(points)


def draw_obstacles(ax, scenario, axes):
    import matplotlib.patches as patches

    for o in scenario.obstacles:
        if o.shape == "plane":
            continue
        T = o.obstacle.pose
        c = T[:3, 3]
        if o.shape == "box":
            # Axis-aligned footprint of the box (the scenario's boxes are not rotated about x/y).
            extent = np.abs(T[:3, :3]) @ o.obstacle.half_extents
        else:
            r, h = o.obstacle.radius, o.obstacle.half_length
            extent = np.abs(T[:3, 2]) * h + r
        i, j = axes
        colour = "#e070b0" if "pink" in o.name else "#303030"
        if o.shape == "sphere" or (o.shape in ("capsule", "cylinder") and i in (0, 1) and j in (0, 1)):
            ax.add_patch(patches.Circle((c[i], c[j]), extent[i], color=colour, alpha=0.5))
        else:
            ax.add_patch(patches.Rectangle((c[i] - extent[i], c[j] - extent[j]), 2 * extent[i], 2 * extent[j],
                                           color=colour, alpha=0.5))
        label = f"{o.name} (as its capsule)" if o.shape == "cylinder" else o.name
        ax.annotate(label, (c[i], c[j]), fontsize=7, ha="center")


def write_figure(path, scenario, robot, runs, temporal, cfs_plans):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(15, 9))
    grid = fig.add_gridspec(2, 2)
    # (a) joints against time: CFS at the fixed step, FRMP after temporal optimisation.
    ax = fig.add_subplot(grid[0, :])
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    t_cfs, t_frmp = 0.0, 0.0
    for p in cfs_plans:
        timed = temporal["cfs"][p.segment][-1]
        knots = p.trajectory.knots
        fixed_t = t_cfs + np.arange(len(knots)) * scenario.dt
        for j in range(knots.shape[1]):
            ax.plot(fixed_t, knots[:, j], "--", color=colours[j], lw=0.9,
                    label=f"joint_{j + 1} CFS (fixed step)" if p.segment == 1 else None)
            ax.plot(t_frmp + timed.times, knots[:, j], "-", color=colours[j], lw=1.6,
                    label=f"joint_{j + 1} FRMP" if p.segment == 1 else None)
        t_cfs, t_frmp = fixed_t[-1], t_frmp + timed.times[-1]
        ax.axvline(t_frmp, color="grey", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint angle (rad)")
    ax.set_title(f"Fig. 7.9: joint trajectories, CFS at dt = {scenario.dt} s ({t_cfs:.2f} s, dashed) and FRMP "
                 f"({t_frmp:.2f} s, solid; grey lines: waypoints)")
    ax.legend(ncol=6, fontsize=7, loc="upper right")
    # (b), (c) the TCP path of each solver among the obstacles.
    styles = {"straight": ("k:", "straight joint-space reference"), "cfs": ("-", "CFS (knots only)"),
              "cfs-gap": ("-", "CFS+gap"), "sqp": ("-.", "SQP scipy"),
              "sqp-nlopt": (":", "SQP NLopt"), "ompl": ("--", "OMPL")}
    paths = {"straight": [scenario.segment(robot, i).reference for i in range(scenario.num_segments)]}
    for s, solver_runs in runs.items():
        paths[s] = [p.trajectory.knots for p in solver_runs[-1]]
    for panel, (axes, title) in enumerate((((0, 1), "TCP from above (x, y)"), ((1, 2), "TCP from the side (y, z)"))):
        ax = fig.add_subplot(grid[1, panel])
        draw_obstacles(ax, scenario, axes)
        for name, segments in paths.items():
            style, label = styles[name]
            xyz = np.vstack([tcp_path(robot, k) for k in segments])
            ax.plot(xyz[:, axes[0]], xyz[:, axes[1]], style, lw=1.2, label=label)
        wp = np.array([robot.frame_pose(q)[:3, 3] for q in scenario.waypoints])
        ax.plot(wp[:, axes[0]], wp[:, axes[1]], "o", color="red", label="waypoints")
        for k, point in enumerate(wp):
            ax.annotate(str(k), (point[axes[0]], point[axes[1]]), fontsize=8, xytext=(3, 3), textcoords="offset points")
        ax.set_aspect("equal")
        ax.set_xlabel("xyz"[axes[0]] + " (m)")
        ax.set_ylabel("xyz"[axes[1]] + " (m)")
        ax.set_title(title)
        if panel == 1:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# The random suite (--random N --seed S)
# ---------------------------------------------------------------------------------------------

RANDOM_SOLVERS = ("cfs", "sqp", "ompl")
CLEARANCE_GOAL_M = -1e-3        # issue 21: the dense check's minimum >= d_min - 1 mm on every segment


def failure_reason(row):
    """A failure's class for counting: the status and the message with its numbers replaced by #
    (a success whose clearance misses the goal: that, with the clearance)."""
    if row["status"] == "success":
        return f"clearance {row['clearance_m'] * 1e3:+.1f} mm below d_min at {row['closest_pair']}"
    message = re.sub(r"-?\d+(\.\d+)?(e-?\d+)?", "#", row["message"]).strip()
    if row["status"] == "in_collision" and not row["within_limits"]:
        message = f"knots outside the joint limits{'; ' + message if message else ''}"
    elif row["status"] == "in_collision" and not message:
        message = f"dense check: contact ({row['closest_pair']})"
    return f"{row['status']}: {message[:110]}" if message else row["status"]


def segment_row(generated, scenario_plan, blocked):
    """One planned segment as a JSON row."""
    p, scenario = scenario_plan, generated.scenario
    return {"seed": generated.seed, "index": generated.index, "scenario": generated.name, "segment": p.segment,
            "solver": p.solver, "blocked": bool(blocked), "status": p.status, "computation_s": p.computation_s,
            "iterations": p.trajectory.iterations, "cost": p.trajectory.cost, "converged": p.trajectory.converged,
            "min_distance_m": p.check.min_distance_m, "clearance_m": p.check.min_distance_m - scenario.d_min,
            "knot_min_distance_m": p.trajectory.min_distance_m, "closest_pair": p.check.worst_pair,
            "collision_free": p.check.collision_free, "within_limits": p.check.within_limits,
            "reference": p.trajectory.reference, "message": p.trajectory.message}


def random_runs(generated, robot, sqp_every, ompl_every):
    """Rows of every segment: CFS on every scenario, SQP / OMPL on those whose index is a multiple of
    K (0: none); the solvers
    of a scenario one after the other, each with a fresh Planner (as tools/workcell plan)."""
    rows = []
    for k, g in enumerate(generated):
        if k % 10 == 0:
            print(f"  scenario {k + 1}/{len(generated)}", file=sys.stderr, flush=True)
        solvers = ["cfs"] + [s for s, every in (("sqp", sqp_every), ("ompl", ompl_every))
                             if every and g.index % every == 0]
        for solver in solvers:
            planner = plan.Planner(solver, g.scenario.settings)
            for i in range(g.scenario.num_segments):
                p = plan.plan_segment(planner, g.scenario, robot, i, temporal=False)
                rows.append(segment_row(g, p, g.blocked[i]))
    return rows


def percentile(values, q):
    return float(np.percentile(values, q)) if values else float("nan")


def random_summary(rows, solvers):
    """Per solver: times, iterations, success, reasons, cost ratio and clearance (the table's row)."""
    sqp = {(r["index"], r["segment"]): r for r in rows if r["solver"] == "sqp"}
    summary = {}
    groups = [(s, s, lambda r: True) for s in solvers]
    if "cfs" in solvers:     # CFS's row again over the blocked and the free segments, right after it
        at = solvers.index("cfs") + 1
        groups[at:at] = [("cfs-blocked", "cfs", lambda r: r["blocked"]), ("cfs-free", "cfs", lambda r: not r["blocked"])]
    for s, solver, keep in groups:
        mine = [r for r in rows if r["solver"] == solver and keep(r)]
        if not mine:
            continue
        times = [r["computation_s"] for r in mine]
        iterations = [r["iterations"] for r in mine]
        ok = [r for r in mine if r["status"] == "success"]
        blocked = [r for r in mine if r["blocked"]]
        where_sqp = [r for r in mine if sqp.get((r["index"], r["segment"]), {}).get("status") == "success"]
        ratios = [r["cost"] / sqp[(r["index"], r["segment"])]["cost"] for r in where_sqp
                  if r["status"] == "success" and sqp[(r["index"], r["segment"])]["cost"] > 0]
        planned = [r for r in mine if r["converged"]]            # a trajectory the solver claims
        clearance = [r["clearance_m"] for r in planned]
        reasons = {}
        for r in mine:
            if r["status"] != "success":
                reasons[failure_reason(r)] = reasons.get(failure_reason(r), 0) + 1
        summary[s] = {
            "segments": len(mine), "time_p50_s": percentile(times, 50), "time_p95_s": percentile(times, 95),
            "time_max_s": max(times), "iterations_p50": percentile(iterations, 50), "iterations_max": max(iterations),
            "success": len(ok), "success_rate": len(ok) / len(mine),
            "blocked": len(blocked), "blocked_success": sum(r["status"] == "success" for r in blocked),
            "where_sqp_succeeds": len(where_sqp), "success_where_sqp_succeeds":
                sum(r["status"] == "success" for r in where_sqp),
            "cost_ratio_median": median(ratios), "cost_ratio_max": max(ratios) if ratios else float("nan"),
            "clearance_min_m": min(clearance) if clearance else float("nan"),
            "clearance_below_goal": sum(c < CLEARANCE_GOAL_M for c in clearance), "converged": len(planned),
            "ompl_reference": sum(r["reference"] == "ompl" for r in mine), "failure_reasons": reasons,
        }
    return summary


def pct(part, whole):
    return f"{part}/{whole} {100 * part / whole:.1f} %" if whole else "-"


def number(value, digits):
    return f"{value:.{digits}f}" if value == value else "-"


def subset(every):
    return f"1 in {every} scenarios (0, {every}, {2 * every}, ...)" if every else "none"


def random_table(summary, rows, generated, args):
    segments = [b for g in generated for b in g.blocked]
    blocked = sum(segments)
    which = f"the scenarios {', '.join(map(str, args.only))}" if args.only else f"{len(generated)} scenarios"
    print(f"\nRandom suite: {which} of seed {args.seed} (workcell.planning.random_scenarios), "
          f"{len(segments)} segments, {pct(blocked, len(segments))} blocked on the straight joint-space line; "
          f"SQP on {subset(args.sqp_subset)}, OMPL on {subset(args.ompl_subset)}; trajectory layer only")
    print(f"{'solver':>11} | {'segs':>4} | {'ms p50':>6} {'p95':>6} {'max':>7} | {'it p50':>6} {'max':>4} | "
          f"{'success':>16} | {'where SQP succeeds':>18} | {'blocked success':>16} | {'cost/SQP med':>12} {'max':>7} | "
          f"{'clear-dmin mm min':>17} {'< -1mm':>6} | {'ompl ref':>8}")
    for s, m in summary.items():
        print(f"{LABELS[s]:>11} | {m['segments']:>4} | {ms(m['time_p50_s']):>6} {ms(m['time_p95_s']):>6} "
              f"{ms(m['time_max_s']):>7} | {m['iterations_p50']:>6.0f} {m['iterations_max']:>4} | "
              f"{pct(m['success'], m['segments']):>16} | "
              f"{pct(m['success_where_sqp_succeeds'], m['where_sqp_succeeds']):>18} | "
              f"{pct(m['blocked_success'], m['blocked']):>16} | {number(m['cost_ratio_median'], 5):>12} "
              f"{number(m['cost_ratio_max'], 4):>7} | {number(m['clearance_min_m'] * 1e3, 1):>17} "
              f"{m['clearance_below_goal']:>6} | {m['ompl_reference']:>8}")
    print("  ms: trajectory layer per segment (plan_segment: set-up, solver, CFS's OMPL fallback when it runs); "
          "it: iterations (OMPL: tree states); success: status success (converged, collision-free by the dense "
          "check, within limits); cost/SQP: J (7.1a) over SQP's J where both succeed; clear-dmin: the dense "
          "check's minimum distance minus d_min over the converged results (goal >= -1 mm); ompl ref: segments "
          "CFS planned with its OMPL fallback reference; 'blocked' and 'free': CFS's row over the segments whose straight "
          "line is blocked or free")
    cfs = summary.get("cfs")
    if cfs:
        print(f"  goals (issue 21): CFS success where SQP succeeds {pct(cfs['success_where_sqp_succeeds'], cfs['where_sqp_succeeds'])} "
              f"(>= 99 %), p95 {ms(cfs['time_p95_s'])} ms (<= 10 ms), clearance below d_min - 1 mm on "
              f"{cfs['clearance_below_goal']} of {cfs['converged']} (0)")
    triggers = {}
    for r in rows:                   # why CFS from the straight reference failed, when it fell back
        found = re.search(r"CFS from the straight reference failed \((.*?)\); planned again", r["message"])
        if r["solver"] == "cfs" and found:
            why = re.sub(r"\(.*", "(...)", re.sub(r"-?\d+(\.\d+)?", "#", found.group(1)))
            triggers[why] = triggers.get(why, 0) + 1
    if triggers:
        print(f"  CFS fell back to an OMPL reference on {sum(triggers.values())} segments; why the first attempt failed:")
        for why, count in sorted(triggers.items(), key=lambda item: -item[1]):
            print(f"    {count:>4} x {why}")
    slowest = sorted((r for r in rows if r["solver"] == "cfs"), key=lambda r: -r["computation_s"])[:10]
    print("  slowest CFS segments: " + ", ".join(
        f"{r['index']}/{r['segment']} {ms(r['computation_s'])} ms ({r['iterations']} it, {r['reference']})" for r in slowest)
        + "  (index/segment)")
    for s, m in summary.items():
        if m["failure_reasons"] and s in RANDOM_SOLVERS:
            print(f"  {LABELS[s]} failures:")
            for reason, count in sorted(m["failure_reasons"].items(), key=lambda item: -item[1]):
                print(f"    {count:>4} x {reason}")


def failing(rows):
    """Rows that failed, and CFS's whose dense clearance misses the goal though it converged (the
    goal is CFS's: SQP constrains the knots only, as CFS did in the thesis)."""
    return [r for r in rows if r["status"] != "success"
            or (r["solver"] == "cfs" and r["converged"] and r["clearance_m"] < CLEARANCE_GOAL_M)]


def write_failing(rows, generated, directory):
    """Each scenario with a failing row as a scenario file; prints the list with replay commands."""
    bad = failing(rows)
    if not bad:
        print("\nno failing segment")
        return []
    directory.mkdir(parents=True, exist_ok=True)
    by_index = {g.index: g for g in generated}
    written = {}
    print(f"\nfailing segments ({len(bad)}; scenario files in {directory}; replay: tools/workcell plan --scenario FILE "
          "--solver SOLVER --segments K --no-temporal):")
    for r in sorted(bad, key=lambda r: (r["index"], r["segment"], r["solver"])):
        if r["index"] not in written:
            path = directory / f"{r['scenario']}.yaml"
            path.write_text(random_scenarios.to_yaml(by_index[r["index"]].data))
            written[r["index"]] = path
        print(f"  seed {r['seed']} index {r['index']:>3} segment {r['segment']} {r['solver']:>4} "
              f"{'blocked' if r['blocked'] else 'free   '} {r['status']:>13} {ms(r['computation_s']):>7} ms "
              f"it {r['iterations']:>3} clearance {r['clearance_m'] * 1e3:+6.1f} mm  {failure_reason(r)}")
    return [str(p) for p in written.values()]


def random_main(args, robot):
    started = time.perf_counter()
    print(f"random suite: generating {len(args.only) if args.only else args.random} scenarios of seed {args.seed}; BLAS threads "
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}; load average {os.getloadavg()[0]:.2f}", flush=True)
    try:
        if args.only:
            generated = [random_scenarios.random_scenario(args.seed, i, robot) for i in args.only]
        else:
            generated = random_scenarios.random_scenarios(args.random, args.seed, robot)
    except random_scenarios.GeneratorError as error:
        print(f"bench_planning: {error}", file=sys.stderr)
        return 2
    print(f"  generated in {time.perf_counter() - started:.1f} s", flush=True)
    rows = random_runs(generated, robot, args.sqp_subset, args.ompl_subset)
    summary = random_summary(rows, RANDOM_SOLVERS)
    random_table(summary, rows, generated, args)
    directory = args.failing_dir or Path(workcell.BUILD_DIR) / "bench" / f"random_failing_s{args.seed}"
    files = write_failing(rows, generated, directory)
    print(f"load average at the end {os.getloadavg()[0]:.2f}; {time.perf_counter() - started:.0f} s in all")
    if args.json:
        args.json.write_text(json.dumps({"random": args.random, "seed": args.seed, "sqp_subset": args.sqp_subset,
                                         "ompl_subset": args.ompl_subset, "summary": summary, "rows": rows,
                                         "failing_files": files}, indent=1))
        print(f"rows: {args.json}")
    return 0


# ---------------------------------------------------------------------------------------------

def index_list(text):
    """Scenario indices, comma-separated: "31,154" -> [31, 154] (argparse type)."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be scenario indices separated by commas, got {text!r}") from None
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"must be non-negative scenario indices, got {text!r}")
    return values


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog="bench/bench_planning.py",
        description="Thesis Tables 7.1-7.3 and Fig. 7.9: CFS, scipy SLSQP, NLopt SLSQP and OMPL on one scenario, "
                    "side by side in one run.")
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, metavar="FILE",
                        help="scenario YAML (default: fig7_8)")
    parser.add_argument("--repeats", type=int, default=5, metavar="N", help="repeats per solver (>= 1; default 5)")
    parser.add_argument("--figure", type=Path, default=None, metavar="PNG",
                        help="where the Fig. 7.9 plot goes (default: <build>/bench/planning_fig7_9.png)")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the rows as JSON")
    parser.add_argument("--no-nlopt", action="store_true", help="leave NLopt out (it takes most of the run)")
    parser.add_argument("--cost-tolerance", type=float, default=1e-3, metavar="R",
                        help="relative gap under which CFS's cost counts as equal to the better SQP cost "
                             "(default 1e-3)")
    random = parser.add_argument_group("random suite (instead of the scenario's tables)")
    random.add_argument("--random", type=int, default=None, metavar="N",
                        help="plan N random scenarios (workcell.planning.random_scenarios) instead")
    random.add_argument("--seed", type=int, default=1, metavar="S", help="their seed (>= 0; default 1)")
    random.add_argument("--sqp-subset", type=int, default=10, metavar="K",
                        help="scipy SLSQP on every K-th scenario (0: none; default 10)")
    random.add_argument("--ompl-subset", type=int, default=10, metavar="K",
                        help="OMPL on every K-th scenario (0: none; default 10)")
    random.add_argument("--only", type=index_list, default=None, metavar="LIST",
                        help="only these scenario indices of the seed, e.g. 31,154 (to replay failures)")
    random.add_argument("--failing-dir", type=Path, default=None, metavar="DIR",
                        help="where the failing scenarios go as files (default: <build>/bench/random_failing_s<S>)")
    two = parser.add_argument_group("two arms (instead of the scenario's tables)")
    two.add_argument("--dual", type=int, nargs="?", const=5, default=None, metavar="N",
                     help="coupled plans of N seeded two-arm crossing scenarios (default 5; seeds from --seed), CFS "
                          "(median of --repeats) beside scipy SLSQP")
    two.add_argument("--no-sqp", action="store_true", help="with --dual: CFS only")
    args = parser.parse_args(argv)
    if args.dual is not None and args.dual < 1:
        parser.error(f"--dual must be >= 1, got {args.dual}")
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if args.only and args.random is None:
        args.random = len(args.only)
    if args.random is not None and args.random < 1:
        parser.error(f"--random must be >= 1, got {args.random}")
    for name in ("seed", "sqp_subset", "ompl_subset"):
        if getattr(args, name) < 0:
            parser.error(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    return args


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    robot = _core.Robot()
    if args.dual is not None:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_dual_planning import dual_main
        return dual_main(args.dual, args.seed, args.repeats, not args.no_sqp, args.scenario)
    if args.random is not None:
        try:
            ompl_module()
        except OmplError as error:
            print(f"bench_planning: {error}", file=sys.stderr)
            return 2
        return random_main(args, robot)
    scenario = scenario_or_none(args.scenario, robot, "bench_planning")
    if scenario is None:
        return 2
    solvers = [s for s in TABLE_SOLVERS if not (args.no_nlopt and s == "sqp-nlopt")]
    try:
        ompl_module()
    except OmplError as error:
        print(f"bench_planning: {error}", file=sys.stderr)
        return 2
    print(f"scenario {scenario.name}: {scenario.num_segments} paths, {sum(scenario.segment_steps)} steps, "
          f"dt {scenario.dt} s, d_min {scenario.d_min} m; {args.repeats} repeats; BLAS threads "
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}; load average {os.getloadavg()[0]:.2f}")
    runs = trajectory_runs(scenario, robot, args.repeats, solvers)
    blocked = [i + 1 for i in range(scenario.num_segments)           # the straight reference collides
               if not check_path(robot, scenario.obstacles, scenario.segment(robot, i).reference).collision_free]
    cold = cold_runs(scenario, robot, args.repeats, blocked)
    rows_71 = table_7_1(runs, cold, args.cost_tolerance)
    cfs_plans = runs["cfs-gap"][-1]        # Tables 7.2 and 7.3 and the figure's (a): the default CFS
    temporal = temporal_runs(scenario, cfs_plans, args.repeats)
    rows_72 = table_7_2(temporal, cfs_plans, rows_71)
    totals = table_7_3(rows_71, rows_72, scenario, cfs_plans)
    figure = args.figure or Path(workcell.BUILD_DIR) / "bench" / "planning_fig7_9.png"
    write_figure(figure, scenario, robot, runs, temporal, cfs_plans)
    print(f"\nfigure (like Fig. 7.9): {figure}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"table_7_1": rows_71, "table_7_2": rows_72, "table_7_3": totals}, indent=1))
        print(f"rows: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
