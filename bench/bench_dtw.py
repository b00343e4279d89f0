#!/usr/bin/env python3
"""DTW and GMR of workcell.learning, beside dtaidistance's C implementation in the same run.

DTW: workcell._kernels (C++, kernels/) against dtaidistance's `dtw.distance_fast` (1-D) and
`dtw_ndim.distance_fast` (n-D) on the same random-walk series, like with like:
  - "squared": dtaidistance's default cost, sqrt(sum of squared differences along the path); ours
    returns the sum, and the table checks sqrt(ours) against it;
  - "euclidean": the thesis's (5.1), sum of ||a_i - b_j|| — dtaidistance's inner_dist="euclidean";
  - windows: ours is r of (5.6), |i - j| <= r; dtaidistance's `window` w allows |i - j| < w, so a
    10 % window is r = 99 here and w = 100 there (equal lengths, where the two bands coincide).
dtaidistance runs with its defaults otherwise (distance_fast prunes with an Euclidean upper bound).
Each repeat times ours and theirs back to back, so both see the same load; the figures are medians.

GMR: GmrSkill.predict per query, 10 components, 6 -> 6 variables, in batches of 1000 and one query
at a time. It runs the 1 kHz loop's own C++ GmrModel (kernels/) through workcell._kernels; the
table's title names the class that answered, so a numpy restatement would show. The loop's own
cost per cycle is bench_rt's.
Fit: GmrSkill.fit on 60 x 500 samples of 12 variables (a full insertion set's size), 5 and 10 components.

Run: WORKCELL_BUILD_DIR=<build dir> .venv/bin/python bench/bench_dtw.py [--repeats N] [--no-fit]
"""
import argparse
import math
import statistics
import sys
import time

import numpy as np

import workcell

try:
    from workcell import _kernels
    from workcell.learning import GmrSkill
except ImportError as exc:
    sys.exit(f"bench_dtw: cannot import workcell._kernels from {workcell.BUILD_DIR}/python/workcell ({exc}); "
             f"build first (tools/workcell build) or set WORKCELL_BUILD_DIR")

try:
    from dtaidistance import dtw as dtai_dtw, dtw_ndim as dtai_ndim
    DTAI_MISSING = "" if dtai_dtw.try_import_c() else "its C extension does not load"
    if DTAI_MISSING:
        dtai_dtw = None
except ImportError as exc:
    dtai_dtw = dtai_ndim = None
    DTAI_MISSING = str(exc)

SEED = 20240611
LENGTH = 1000


def timed(f):
    t0 = time.perf_counter()
    value = f()
    return time.perf_counter() - t0, value


def compare(ours, theirs, repeats):
    """Median seconds of ours and theirs, timed back to back in each repeat, and their last values."""
    t_ours, t_theirs = [], []
    v_ours = v_theirs = None
    for _ in range(repeats):
        t, v_ours = timed(ours)
        t_ours.append(t)
        if theirs is not None:
            t, v_theirs = timed(theirs)
            t_theirs.append(t)
    return statistics.median(t_ours), (statistics.median(t_theirs) if t_theirs else None), v_ours, v_theirs


def dtw_cases(rng):
    a1, b1 = np.cumsum(rng.normal(size=LENGTH)), np.cumsum(rng.normal(size=LENGTH))
    a12, b12 = np.cumsum(rng.normal(size=(LENGTH, 12)), axis=0), np.cumsum(rng.normal(size=(LENGTH, 12)), axis=0)
    r = LENGTH // 10 - 1
    sq = "squared_euclidean"
    have = dtai_dtw is not None
    # (name, ours, theirs, ours -> their units)
    return [
        ("1-D, squared, no window", lambda: _kernels.dtw_cost(a1, b1, local_cost=sq),
         have and (lambda: dtai_dtw.distance_fast(a1, b1)), math.sqrt),
        ("1-D, squared, 10 % window", lambda: _kernels.dtw_cost(a1, b1, window=r, local_cost=sq),
         have and (lambda: dtai_dtw.distance_fast(a1, b1, window=r + 1)), math.sqrt),
        ("1-D, euclidean (5.1), no window", lambda: _kernels.dtw_cost(a1, b1),
         have and (lambda: dtai_dtw.distance_fast(a1, b1, inner_dist="euclidean")), float),
        ("1-D, euclidean (5.1), 10 % window", lambda: _kernels.dtw_cost(a1, b1, window=r),
         have and (lambda: dtai_dtw.distance_fast(a1, b1, window=r + 1, inner_dist="euclidean")), float),
        ("12-D, squared, no window", lambda: _kernels.dtw_cost(a12, b12, local_cost=sq),
         have and (lambda: dtai_ndim.distance_fast(a12, b12)), math.sqrt),
        ("12-D, euclidean (5.1), no window", lambda: _kernels.dtw_cost(a12, b12),
         have and (lambda: dtai_ndim.distance_fast(a12, b12, inner_dist="euclidean")), float),
        ("12-D, euclidean (5.1), 10 % window", lambda: _kernels.dtw_cost(a12, b12, window=r),
         have and (lambda: dtai_ndim.distance_fast(a12, b12, window=r + 1, inner_dist="euclidean")), float),
        ("1-D, squared, with the path", lambda: _kernels.dtw(a1, b1, local_cost=sq)[0],
         have and (lambda: dtai_dtw.warping_path_fast(a1, b1, include_distance=True)[1]), math.sqrt),
    ]


def print_dtw_table(repeats, rng):
    print(f"DTW, two {LENGTH}-sample random walks; medians of {repeats} repeats")
    print(f"| case | workcell._kernels (ms) | dtaidistance C (ms) | ratio ours/theirs | same cost |")
    print("|---|---:|---:|---:|---|")
    for name, ours, theirs, to_their_units in dtw_cases(rng):
        print(f"  {name} ...", file=sys.stderr)
        t_ours, t_theirs, v_ours, v_theirs = compare(ours, theirs or None, repeats)
        if t_theirs is None:
            print(f"| {name} | {t_ours * 1e3:.3f} | (dtaidistance not installed) | | |")
            continue
        same = math.isclose(to_their_units(v_ours), v_theirs, rel_tol=1e-12)
        print(f"| {name} | {t_ours * 1e3:.3f} | {t_theirs * 1e3:.3f} | {t_ours / t_theirs:.2f} | "
              f"{'yes' if same else f'NO: {to_their_units(v_ours)!r} vs {v_theirs!r}'} |")


def gmr_model(rng, components=10, dx=6, dy=6):
    means = rng.normal(size=(components, dx + dy))
    covariances = []
    for _ in range(components):
        a = rng.normal(size=(dx + dy, dx + dy))
        covariances.append(a @ a.T / (dx + dy) + 0.1 * np.eye(dx + dy))
    return GmrSkill.from_mixture(np.full(components, 1.0 / components), means, covariances, input_dim=dx)


def print_gmr_table(repeats, rng, fit):
    skill = gmr_model(rng)
    batch = rng.normal(size=(1000, 6))
    one = batch[0]
    t_batch = statistics.median(timed(lambda: skill.predict(batch))[0] for _ in range(repeats))
    t_one = statistics.median(timed(lambda: skill.predict(one))[0] for _ in range(repeats * 20))
    print()
    engine = type(skill._model)   # what GmrSkill evaluates with: the kernel, not numpy
    print(f"GMR (5.17), GmrSkill.predict through {engine.__module__}.{engine.__name__} (C++, kernels/), "
          f"10 components, 6 -> 6; medians of {repeats} repeats")
    print("| what | time |")
    print("|---|---:|")
    print(f"| 1000 queries in one call | {t_batch * 1e3:.2f} ms ({t_batch * 1e6 / 1000:.2f} us per query) |")
    print(f"| one query per call | {t_one * 1e6:.1f} us |")
    if not fit:
        return
    Z = np.concatenate([rng.normal(size=(500, 12)) + rng.normal(scale=3, size=12) for _ in range(60)])
    for k in (5, 10):
        print(f"  fitting {k} components ...", file=sys.stderr)
        t, _ = timed(lambda: GmrSkill(n_components=k).fit(Z[:, :6], Z[:, 6:]))
        print(f"| fit, 60 x 500 samples of 12 variables, {k} components (EM, k-means init) | {t:.2f} s |")


def main():
    parser = argparse.ArgumentParser(description="DTW of workcell._kernels beside dtaidistance's C implementation, "
                                                 "and GMR predict/fit times of workcell.learning (tables on stdout).")
    parser.add_argument("--repeats", type=int, default=21, help="timed repeats per case (median; default 21)")
    parser.add_argument("--no-fit", action="store_true", help="skip the GaussianMixture fit timings (about 10 s)")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if dtai_dtw is None:
        print(f"bench_dtw: the dtaidistance column is missing ({DTAI_MISSING}): timing ours alone; it is pinned "
              "in requirements.lock: tools/workcell setup installs it", file=sys.stderr)
    rng = np.random.default_rng(SEED)
    print_dtw_table(args.repeats, rng)
    print_gmr_table(args.repeats, rng, fit=not args.no_fit)


if __name__ == "__main__":
    main()
