#!/usr/bin/env python3
"""Non-rigid CPD of workcell.grasping beside pycpd (and probreg, when installed) in the same run.

One place for timing the grasping code's registration against the libraries it is held to: pycpd,
the exact mode (the same EM step for step), the fast mode (low-rank kernel, E-step cutoff, the EM
loop in one C++ call; above 5000 points through samples of 1500, see NonRigidCpd's downsample), the
fast mode on every core, the fast mode on the full clouds where it samples, and probreg, on the same
synthetic clouds, each repeat timing the rows back to back with BLAS on one thread. The column
"D vs exact" is |D - D_exact| / D_exact, D = D(T(X), Y) of (6.18). Rows, parameters and figures:
bench/README.md, "bench cpd".

Run: WORKCELL_BUILD_DIR=<build dir> .venv/bin/python bench/bench_cpd.py [--sizes 300 1000 3000 10000]
     [--repeats N] [--pycpd-max N] [--exact-max N]
"""
import argparse
import statistics
import sys
import time

import numpy as np

import workcell

try:
    from workcell.grasping.classify import dissimilarity
    from workcell.grasping.cpd import NonRigidCpd, normalization
except ImportError as exc:
    sys.exit(f"bench_cpd: cannot import workcell.grasping ({exc}); build first (tools/workcell build) or set "
             f"WORKCELL_BUILD_DIR (now {workcell.BUILD_DIR})")

# The references: a missing one leaves its column out, and the table's preamble says why.
try:
    from pycpd import DeformableRegistration
    PYCPD_MISSING = ""
except ImportError as exc:
    DeformableRegistration, PYCPD_MISSING = None, str(exc)
try:
    from probreg import cpd as probreg_cpd
    PROBREG_MISSING = ""
except ImportError as exc:
    probreg_cpd, PROBREG_MISSING = None, str(exc)
try:
    from threadpoolctl import threadpool_limits
except ImportError:
    threadpool_limits = None

SEED = 20240611
SETTINGS = dict(beta=2.0, lam=50.0, w=0.0, tolerance=1e-3, max_iterations=100, normalize=False)


def smooth_shape(rng, n, bend=0.0):
    t, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-1, 1, n)
    r = 1 + 0.3 * z
    return np.c_[r * np.cos(t) + bend * z * z, r * np.sin(t), 2 * z]


def clouds(n):
    rng = np.random.default_rng([SEED, n])
    source = smooth_shape(rng, n)
    target = 1.1 * smooth_shape(rng, n + 30, bend=0.4) + 0.05 * np.sin(smooth_shape(rng, n + 30))
    return normalization(source).apply(source), normalization(target).apply(target)


def timed(f):
    t0 = time.perf_counter()
    value = f()
    return (time.perf_counter() - t0) * 1e3, value


def rows_for(n, include_pycpd, include_exact=True):
    source, target = clouds(n)
    rows = {}
    if include_pycpd and DeformableRegistration is not None:
        def run_pycpd():
            reg = DeformableRegistration(X=target, Y=source, alpha=50.0, beta=2.0, w=0.0, tolerance=1e-3,
                                         max_iterations=100)
            TY, _ = reg.register()
            return TY, reg.iteration
        rows["pycpd"] = run_pycpd
    if include_exact:
        rows["exact"] = lambda: _ours(source, target)
    rows["fast"] = lambda: _ours(source, target, mode="fast")
    rows["fast, 2 t"] = lambda: _ours(source, target, mode="fast", threads=0)
    if NonRigidCpd(mode="fast").downsample_above < max(n, n + 30):
        rows["fast, all points"] = lambda: _ours(source, target, mode="fast", downsample=None, downsample_above=None,
                                                 low_rank="auto", threads=0)
    if probreg_cpd is not None and include_pycpd:
        def run_probreg():
            tf, _, _ = probreg_cpd.registration_cpd(source, target, tf_type_name="nonrigid", beta=4.0, lmd=50.0,
                                                    w=0.0, maxiter=100, tol=1e-3)
            return tf.transform(source), None
        rows["probreg"] = run_probreg
    return source, target, rows


def _ours(source, target, **extra):
    if extra.get("downsample", 0) is None:  # the fast mode without its sampling
        extra = {**extra, "mode": "exact", "cutoff": NonRigidCpd.FAST["cutoff"], "precision": "single"}
    reg = NonRigidCpd(**SETTINGS, **extra).fit(source, target)
    return reg.transformed_source, reg.iterations


def bench(n, repeats, include_pycpd, include_exact=True):
    """Medians of `repeats` runs of each row (rows slower than 20 s: one run)."""
    source, target, rows = rows_for(n, include_pycpd, include_exact)
    times = {name: [] for name in rows}
    results = {}
    for k in range(repeats):
        for name, run in rows.items():
            if k > 0 and times[name][0] > 20e3:
                continue
            ms, results[name] = timed(run)
            times[name].append(ms)
    return source, target, {name: statistics.median(t) for name, t in times.items()}, results


def main(argv=None):
    parser = argparse.ArgumentParser(description="CPD of workcell.grasping beside pycpd (and probreg) on the same clouds.")
    parser.add_argument("--sizes", type=int, nargs="+", default=[300, 1000, 3000],
                        help="source points (the target has 30 more); default 300 1000 3000")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per row (default 5; pycpd once above 1000)")
    parser.add_argument("--pycpd-max", type=int, default=3000,
                        help="largest size pycpd (and probreg) run at (default 3000, about 25 s a run)")
    parser.add_argument("--exact-max", type=int, default=10000,
                        help="largest size the exact mode runs at (default 10000: several minutes, run once)")
    args = parser.parse_args(argv)
    if DeformableRegistration is None:
        print(f"bench_cpd: the pycpd column is missing ({PYCPD_MISSING}); it is pinned in requirements.lock: "
              "tools/workcell setup installs it", file=sys.stderr)
    if probreg_cpd is None:
        print(f"bench_cpd: the probreg column is missing ({PROBREG_MISSING}); it is optional (it builds from "
              "source and pulls in open3d): tools/workcell setup --bench-references installs it", file=sys.stderr)
    limits = threadpool_limits(limits=1, user_api="blas") if threadpool_limits else None
    print("| points (source x target) | row | median ms | EM iterations | vs pycpd | max |T(X) - pycpd| | "
          "D(T(X), Y) | D vs exact |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for n in args.sizes:
        include = n <= args.pycpd_max
        repeats = args.repeats if n <= 1000 else max(1, min(args.repeats, 2))
        print(f"bench_cpd: {n} x {n + 30} points, {repeats} repeat(s)...", file=sys.stderr, flush=True)
        source, target, medians, results = bench(n, repeats, include, n <= args.exact_max)
        reference = results.get("pycpd", (None, None))[0]
        d_exact = dissimilarity(results["exact"][0], target) if "exact" in results else None
        for name, ms in medians.items():
            TY, iterations = results[name]
            ratio = f"{medians['pycpd'] / ms:.1f}x" if "pycpd" in medians else "-"
            diff = f"{np.abs(TY - reference).max():.1e}" if reference is not None and name != "pycpd" else "-"
            d = dissimilarity(TY, target)
            gap = f"{abs(d - d_exact) / d_exact:.1e}" if d_exact is not None and name != "exact" else "-"
            print(f"| {n} x {n + 30} | {name} | {ms:.1f} | {iterations if iterations is not None else '-'} | "
                  f"{ratio} | {diff} | {d:.5f} | {gap} |", flush=True)
    if limits is not None:
        limits.unregister() if hasattr(limits, "unregister") else None
    return 0


if __name__ == "__main__":
    sys.exit(main())
