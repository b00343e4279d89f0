#!/usr/bin/env python3
"""The batch collision kernel of the core beside the scalar per-configuration path, in the same run.

One place for timing the collision queries of the planner (Contract 2 of issue 21):
- `robot.pair_distances` (the batch kernel: blocks of 4 configurations, SIMD across them) against
  `robot.pair_distances_scalar` (one FK and one capsule_distance call per configuration and pair,
  what pair_distances was before) on the same configurations: 18, 100 and 1000 random
  configurations x the 17 checked pairs of fig7_8, with and without gradients;
- `robot.step_minima` on the fig7_8 reference paths against the Python loop check_path had before
  (one call of the scalar path per step, minimum taken in numpy), check_path itself now, and
  step_minima with `above` = 0.1 m (a CFS-like threshold: the (step, pair) entries whose distance
  provably stays above it are not sampled);
- coal (the successor of HPP-FCL, from the pinocchio wheel in .venv) when importable, on the same
  configurations and pairs: its distance calls through its Python binding, one call per pair, so
  its row includes Python's per-call overhead (coal has no batch call); the agreement column
  compares its distances with the core's where both say the shapes are apart.

Every row alternates its candidates in short rounds so both see the same machine state; the
figure is the median over rounds of the time per call. BLAS on one thread.

Run: WORKCELL_BUILD_DIR=<build dir> OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_collision.py
     [--rounds N] [--sizes 18 100 1000]
"""
import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")   # before numpy: every candidate on one core, as CFS runs

import argparse
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tables import print_table  # noqa: E402

try:
    from workcell import _core, planning
    from workcell.planning.check import check_path
    from workcell.planning.problem import PairSet, load_scenario
except ImportError as exc:
    sys.exit(f"bench_collision: cannot import workcell._core ({exc}); build first (tools/workcell build) or set "
             "WORKCELL_BUILD_DIR")

try:
    import coal
    COAL_MISSING = ""
except ImportError as exc:
    coal, COAL_MISSING = None, str(exc)

SEED = 20261224
ABOVE_M = 0.1   # step_minima's `above` in its row: the (step, pair) entries provably farther are not sampled
SCENARIO = Path(planning.__file__).parent / "scenarios" / "fig7_8.yaml"


def median_per_call(candidates, rounds, target_s=0.002):
    """{name: median seconds per call}: each candidate called in rounds of about target_s, the
    candidates alternating round by round."""
    counts = {}
    for name, f in candidates.items():
        f()
        t0 = time.perf_counter()
        f()
        counts[name] = max(1, int(target_s / max(time.perf_counter() - t0, 1e-7)))
    times = {name: [] for name in candidates}
    for _ in range(rounds):
        for name, f in candidates.items():
            t0 = time.perf_counter()
            for _ in range(counts[name]):
                f()
            times[name].append((time.perf_counter() - t0) / counts[name])
    return {name: statistics.median(t) for name, t in times.items()}


def former_check_loop(robot, pairs, knots, resolution_m=0.005):
    """check_path's sampling before step_minima, as it was: per step one call of the scalar path on
    its samples (pair_distances before the batch kernel), the minimum taken in numpy."""
    arms = robot.lever_arms()
    best = math.inf
    for k in range(len(knots) - 1):
        a, b = knots[k], knots[k + 1]
        count = max(1, math.ceil(float(arms @ np.abs(b - a)) / resolution_m))
        last = count + 1 if k == len(knots) - 2 else count
        D = robot.pair_distances_scalar(a + np.outer(np.arange(last) / count, b - a), pairs.obstacles,
                                        pairs.index_pairs)
        best = min(best, float(D.min()))
    return best


class CoalCell:
    """The robot's capsules and the scenario's obstacles as coal shapes; distances of the pairs at
    one configuration, one coal call per pair."""

    def __init__(self, robot, pairs):
        self.robot, self.index = robot, pairs.index_pairs
        self.capsules = []
        for c in robot.model.capsules:
            a, b = np.asarray(c.a), np.asarray(c.b)
            length = float(np.linalg.norm(b - a))
            z = (b - a) / length if length > 0 else np.array([0.0, 0.0, 1.0])
            x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            frame = np.eye(4)
            frame[:3, :3] = np.column_stack([x, np.cross(z, x), z])
            frame[:3, 3] = (a + b) / 2
            self.capsules.append((c.link, coal.Capsule(c.radius, length), frame))
        self.obstacles = []
        for o in pairs.obstacles:
            T = np.asarray(o.pose)
            if o.type == _core.ShapeType.SPHERE:
                shape = coal.Sphere(o.radius)
            elif o.type == _core.ShapeType.CAPSULE:
                shape = coal.Capsule(o.radius, 2 * o.half_length)
            elif o.type == _core.ShapeType.BOX:
                shape = coal.Box(*(2 * np.asarray(o.half_extents)))
            else:  # the plane: the half-space below it is solid
                up = T[:3, 2]
                shape, T = coal.Halfspace(up, float(up @ T[:3, 3])), np.eye(4)
            self.obstacles.append((shape, coal.Transform3s(T[:3, :3], T[:3, 3])))
        self.request, self.result = coal.DistanceRequest(), coal.DistanceResult()

    def distances(self, q):
        poses = self.robot.link_poses(q)
        placed = []
        for link, shape, frame in self.capsules:
            T = poses[link] @ frame
            placed.append((shape, coal.Transform3s(T[:3, :3], T[:3, 3])))
        out = np.empty(len(self.index))
        for k, (c, o) in enumerate(self.index):
            self.result.clear()
            out[k] = coal.distance(*placed[c], *self.obstacles[o], self.request, self.result)
        return out

    def distances_many(self, Q):
        return np.array([self.distances(q) for q in Q])


def main(argv=None):
    parser = argparse.ArgumentParser(description="The core's batch collision kernel beside the scalar path.")
    parser.add_argument("--sizes", type=int, nargs="+", default=[18, 100, 1000], help="configurations per call")
    parser.add_argument("--rounds", type=int, default=101, help="timed rounds (~2 ms) per row, median taken (default 101)")
    args = parser.parse_args(argv)

    robot = _core.Robot()
    scenario = load_scenario(SCENARIO, robot)
    pairs = PairSet(robot, scenario.obstacles)
    obstacles, index = pairs.obstacles, pairs.index_pairs
    rng = np.random.default_rng(SEED)
    lo = np.maximum(robot.model.lower_limits, -math.pi)
    hi = np.minimum(robot.model.upper_limits, math.pi)
    print(f"bench_collision: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}, {time.strftime('%Y-%m-%d %H:%M')}; fig7_8: {len(pairs)} pairs "
          f"({', '.join(sorted({str(o.type).split('.')[-1].lower() for o in obstacles}))}); "
          f"{args.rounds} rounds per row")
    if coal is None:
        print(f"bench_collision: coal is not importable ({COAL_MISSING}): no reference library column")

    lines = [("query", "configurations", "batch us/call", "scalar us/call", "batch ns/config", "scalar / batch",
              "max |batch - scalar|")]
    for m in args.sizes:
        Q = rng.uniform(lo, hi, (m, robot.model.dof))
        for gradients in (False, True):
            t = median_per_call({
                "batch": lambda: robot.pair_distances(Q, obstacles, index, gradients),
                "scalar": lambda: robot.pair_distances_scalar(Q, obstacles, index, gradients),
            }, args.rounds)
            batch, scalar = robot.pair_distances(Q, obstacles, index, gradients), \
                robot.pair_distances_scalar(Q, obstacles, index, gradients)
            if gradients:
                err = max(np.abs(batch[0] - scalar[0]).max(), np.abs(batch[1] - scalar[1]).max())
            else:
                err = np.abs(batch - scalar).max()
            lines.append(("pair_distances" + (" + gradients" if gradients else ""), m, f"{t['batch'] * 1e6:.1f}",
                          f"{t['scalar'] * 1e6:.1f}", f"{t['batch'] * 1e9 / m:.0f}",
                          f"{t['scalar'] / t['batch']:.2f}x", f"{err:.1e}"))
    print()
    print_table(lines)

    # step_minima on the fig7_8 references (the blocked paths 3 and 4 and a free one).
    lines = [("path (fig7_8)", "steps", "samples", "step_minima us", "former check loop us", "check_path us",
              "former loop / step_minima", f"step_minima above={ABOVE_M} us", "(step, pair) sampled", "min distance m")]
    for i in (0, 2, 3):
        knots = scenario.segment(robot, i).reference
        check = check_path(robot, scenario.obstacles, knots)
        t = median_per_call({
            "minima": lambda: robot.step_minima(knots, obstacles, index, 0.005),
            "loop": lambda: former_check_loop(robot, pairs, knots),
            "check": lambda: check_path(robot, scenario.obstacles, knots),
            "above": lambda: robot.step_minima(knots, obstacles, index, 0.005, above=ABOVE_M),
        }, args.rounds)
        sampled = robot.step_minima(knots, obstacles, index, 0.005, above=ABOVE_M)[1] != -1
        D = robot.step_minima(knots, obstacles, index, 0.005)[0]
        assert abs(D.min() - former_check_loop(robot, pairs, knots)) < 1e-12
        lines.append((f"segment {i + 1}", len(knots) - 1, check.samples, f"{t['minima'] * 1e6:.0f}",
                      f"{t['loop'] * 1e6:.0f}", f"{t['check'] * 1e6:.0f}", f"{t['loop'] / t['minima']:.1f}x",
                      f"{t['above'] * 1e6:.0f}", f"{sampled.sum()} of {sampled.size}", f"{D.min():.4f}"))
    print()
    print_table(lines)

    if coal is not None:
        cell = CoalCell(robot, pairs)
        m = min(args.sizes[0], 100)
        Q = rng.uniform(lo, hi, (m, robot.model.dof))
        t = median_per_call({
            "batch": lambda: robot.pair_distances(Q, obstacles, index),
            "coal": lambda: cell.distances_many(Q),
        }, max(3, args.rounds // 3))
        ours, theirs = robot.pair_distances(Q, obstacles, index), cell.distances_many(Q)
        apart = (ours > 1e-3) & (theirs > 1e-3)
        lines = [("query", "configurations", "batch us/call", "coal us/call", "coal / batch",
                  "max |coal - core| (apart)", "pairs apart")]
        lines.append(("distances, no gradients", m, f"{t['batch'] * 1e6:.1f}", f"{t['coal'] * 1e6:.0f}",
                      f"{t['coal'] / t['batch']:.0f}x", f"{np.abs(ours - theirs)[apart].max():.1e}",
                      f"{apart.sum()} of {apart.size}"))
        print()
        print(f"reference: coal {getattr(coal, '__version__', '?')} through its Python binding, one distance call "
              "per pair (GJK/EPA and its closed forms; includes Python's per-call overhead)")
        print_table(lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
