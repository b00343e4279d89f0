#!/usr/bin/env python3
"""The robot model core through Python: workcell._core side by side with pinocchio's bindings.

Times the operations of bench_core (C++) through Python, on the same configurations (same
generator, same seed), and subtracts the C++ time bench_core measured for the same operation
(it writes $WORKCELL_BUILD_DIR/bench/bench_core_results.json; `tools/workcell bench` runs it
first): what is left is the cost of calling from Python — argument conversion and checks, the
numpy results, the dispatch. See bench/README.md.

Run: WORKCELL_BUILD_DIR=<build dir> .venv/bin/python bench/bench_core_python.py [--repeats N]
"""
import argparse
import datetime
import functools
import json
import os
import platform
import statistics
import sys
import timeit

import numpy as np

import workcell

try:
    from workcell import _core
except ImportError as exc:  # the module is built by CMake into the build folder
    sys.exit(f"bench_core_python: cannot import workcell._core from {workcell.BUILD_DIR}/python/workcell "
             f"({exc}); build first (tools/workcell build) or set WORKCELL_BUILD_DIR")

try:
    import pinocchio as pin
    PIN_MISSING = ""
except ImportError as exc:
    pin, PIN_MISSING = None, str(exc)

CONFIGS = 256
SEED = 20240611          # the same as bench_core.cpp
SEED_PERTURBATION = 0.1  # rad
REPEAT_SECONDS = 1e-3    # one timed repeat: short, so a preemption by another process spoils few
OVERHEAD_GOAL_NS = 2000.0
DLS_MAX_ITERATIONS, DLS_TOLERANCE, DLS_DAMPING = 50, 1e-10, 1e-6

MASK64 = (1 << 64) - 1


class SplitMix64:
    """The generator of bench_core.cpp, bit for bit, so both benchmarks use the same inputs."""

    def __init__(self, seed):
        self.s = seed

    def next(self):
        self.s = (self.s + 0x9E3779B97F4A7C15) & MASK64
        z = self.s
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
        return z ^ (z >> 31)

    def uniform(self, lo, hi):
        return lo + (hi - lo) * float(self.next() >> 11) * 2.0 ** -53


def make_inputs(model, robot, tool):
    lo, hi = model.lower_limits, model.upper_limits
    rng = SplitMix64(SEED)
    qs, qds, qdds, seeds, targets = [], [], [], [], []
    n = model.dof
    for _ in range(CONFIGS):
        q, qd, qdd, seed = (np.empty(n) for _ in range(4))
        for i in range(n):
            margin = 0.05 * (hi[i] - lo[i])
            q[i] = rng.uniform(lo[i] + margin, hi[i] - margin)
            qd[i] = rng.uniform(-1.0, 1.0)
            qdd[i] = rng.uniform(-2.0, 2.0)
            seed[i] = q[i] + rng.uniform(-SEED_PERTURBATION, SEED_PERTURBATION)
        qs.append(q)
        qds.append(qd)
        qdds.append(qdd)
        seeds.append(seed)
        targets.append(robot.frame_pose(q, tool))
    return qs, qds, qdds, seeds, targets


class CallTimer:
    """Timing of fn over its argument tuples: each repeat runs a chunk of consecutive arguments
    (the chunk sized so that a repeat lasts about REPEAT_SECONDS), the next repeat the next chunk."""

    def __init__(self, fn, args):
        arity = len(args[0])
        names = ", ".join(f"a{i}" for i in range(arity)) + ("," if arity == 1 else "")
        self.globals = {"A": args[:16], "f": fn}
        self.call = timeit.Timer(f"for {names} in A: f({names.rstrip(',')})", globals=self.globals)
        self.empty = timeit.Timer(f"for {names} in A: pass", globals=self.globals)
        self.call.timeit(1)  # warm-up
        per_call = min(self.call.repeat(repeat=5, number=1)) / 16
        chunk = max(1, min(len(args), int(REPEAT_SECONDS / per_call)))
        self.number = max(1, int(REPEAT_SECONDS / (chunk * per_call)))
        self.chunks = [args[i:i + chunk] for i in range(0, len(args) - chunk + 1, chunk)]
        self.next = 0
        self.samples, self.baselines = [], []

    def repeat(self):
        A = self.chunks[self.next]
        self.next = (self.next + 1) % len(self.chunks)
        self.globals["A"] = A
        calls = self.number * len(A)
        self.samples.append(self.call.timeit(self.number) / calls * 1e9)
        self.baselines.append(self.empty.timeit(self.number) / calls * 1e9)

    def median_ns(self):
        return statistics.median(self.samples) - statistics.median(self.baselines)


def compare(a, b, repeats):
    """Median ns per call of a and b ((fn, args) or None), repeats alternating between them."""
    timers = [CallTimer(*side) if side is not None else None for side in (a, b)]
    for _ in range(repeats):
        for timer in timers:
            if timer is not None:
                timer.repeat()
    return [timer.median_ns() if timer is not None else float("nan") for timer in timers]


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def fmt(v, spec="{:.0f}"):
    return "n/a" if v is None or v != v else spec.format(v)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=151, help="timed repeats per operation and side (median taken)")
    args = parser.parse_args()

    model = _core.RobotModel.load_default()
    robot = _core.Robot(model)
    tool = model.frame_id(model.tool_frame)
    n = model.dof
    qs, qds, qdds, seeds, targets = make_inputs(model, robot, tool)

    print("bench_core_python: robot model core through Python, workcell._core vs pinocchio, same URDF, same run")
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores (nproc), "
          f"{datetime.datetime.now().strftime('%Y-%m-%d %H:%M')}")
    print(f"python {platform.python_version()}, numpy {np.__version__}; {CONFIGS} configurations (seed {SEED}), "
          f"{args.repeats} repeats of ~{REPEAT_SECONDS * 1e3:.0f} ms per operation and side, the two sides alternating")

    results_path = os.path.join(workcell.BUILD_DIR, "bench", "bench_core_results.json")
    cxx = {}
    try:
        with open(results_path) as f:
            cxx_file = json.load(f)
        cxx = cxx_file["median_ns"]
        cxx["frame_jacobian_chain"] = {"pinocchio": cxx_file.get("pinocchio_frame_jacobian_chain_ns")}
        print(f"C++ times: bench_core of {cxx_file['date']} ({results_path})")
    except (OSError, ValueError, KeyError):
        print(f"C++ times: none ({results_path} missing; run bench/bench_core first) — overhead columns are n/a")

    # ------------------------------------------------------------------ Pinocchio side
    if pin is not None:
        pm = pin.buildModelFromUrdf(os.path.join(workcell.MODEL_DIR, "lrmate200id7l.urdf"))
        pd = pm.createData()
        fid = pm.getFrameId(model.tool_frame)
        eye6 = np.eye(6)
        LWA, LOCAL = pin.LOCAL_WORLD_ALIGNED, pin.LOCAL
        print(f"reference: pinocchio {pin.__version__} (same URDF: model/lrmate200id7l.urdf)")

        def pin_pose(q):
            pin.forwardKinematics(pm, pd, q)
            return pin.updateFramePlacement(pm, pd, fid).homogeneous

        # One call each, bound without a Python frame (functools.partial), like the workcell methods.
        pin_fk_jacobian = functools.partial(pin.computeFrameJacobian, pm, pd)  # (q, fid, LWA)
        pin_rnea = functools.partial(pin.rnea, pm, pd)
        pin_crba = functools.partial(pin.crba, pm, pd)
        pin_gravity = functools.partial(pin.computeGeneralizedGravity, pm, pd)

        def pin_ik_dls(T, q0):
            """The C++ reference's DLS IK (pinocchio_reference.cpp), written with the Python API."""
            oMdes = pin.SE3(T)
            q = q0.copy()
            for it in range(DLS_MAX_ITERATIONS + 1):
                pin.computeJointJacobians(pm, pd, q)
                iMd = pin.updateFramePlacement(pm, pd, fid).actInv(oMdes)
                err = pin.log6(iMd).vector
                if np.linalg.norm(err) < DLS_TOLERANCE:
                    return q, it
                if it == DLS_MAX_ITERATIONS:
                    break
                Je = -pin.Jlog6(iMd) @ iMd.inverse().action @ pin.getFrameJacobian(pm, pd, fid, LOCAL)
                dq = -Je.T @ np.linalg.solve(Je @ Je.T + DLS_DAMPING * eye6, err)
                q = pin.integrate(pm, q, dq)
            return q, -1

        # The two libraries agree through Python too (else the comparison is not like for like).
        err = {"pose": 0.0, "J": 0.0, "tau": 0.0, "M": 0.0, "G": 0.0}
        for k in range(CONFIGS):
            q = qs[k]
            J = pin_fk_jacobian(q, fid, LWA)
            err["pose"] = max(err["pose"], np.abs(robot.frame_pose(q, tool) - pin_pose(q)).max(),
                              np.abs(robot.frame_pose(q, tool) - pd.oMf[fid].homogeneous).max())
            err["J"] = max(err["J"], np.abs(robot.frame_jacobian(q, tool) - J).max())
            err["tau"] = max(err["tau"], np.abs(robot.rnea(q, qds[k], qdds[k]) - pin.rnea(pm, pd, q, qds[k], qdds[k])).max())
            err["M"] = max(err["M"], np.abs(robot.mass_matrix(q) - pin.crba(pm, pd, q)).max())
            err["G"] = max(err["G"], np.abs(robot.gravity_torque(q) - pin.computeGeneralizedGravity(pm, pd, q)).max())
        dls_unconverged = sum(pin_ik_dls(targets[k], seeds[k])[1] < 0 for k in range(CONFIGS))
        agree = all(v < 1e-9 for v in err.values())
        agreement = ("agreement with pinocchio (max |diff|): " + ", ".join(f"{k} {v:.1e}" for k, v in err.items())
                     + ("" if agree else "  <-- MISMATCH: the comparison is not like for like")
                     + f"; DLS IK did not converge {dls_unconverged} times")
    else:
        print(f"reference: pinocchio MISSING ({PIN_MISSING}) — its columns are n/a; it is pinned in "
              "requirements.lock: tools/workcell setup installs it")
        agreement = None

    # ------------------------------------------------------------------ rows
    Q = [(q,) for q in qs]
    rows = [
        # label, workcell (fn, args), pinocchio (fn, args) or None, C++ key (workcell, pinocchio)
        ("trivial call (RobotModel.dof | Model.nv)",
         (type(model).dof.fget, [(model,)] * CONFIGS),
         (type(pm).nv.fget, [(pm,)] * CONFIGS) if pin else None, None),
        ("FK + tool pose  frame_pose", (robot.frame_pose, [(q, tool) for q in qs]),
         (pin_pose, Q) if pin else None, ("fk_pose", "fk_pose")),
        ("FK + 6xn Jacobian  frame_jacobian", (robot.frame_jacobian, [(q, tool) for q in qs]),
         (pin_fk_jacobian, [(q, fid, LWA) for q in qs]) if pin else None, ("fk_jacobian", "frame_jacobian_chain")),
        ("IK ik_all (ref: DLS IK in Python)", (robot.ik_all, [(T,) for T in targets]),
         (pin_ik_dls, list(zip(targets, seeds))) if pin else None, ("ik_all", "ik_all")),
        ("IK ik_nearest (ref: DLS IK in Python)", (robot.ik_nearest, list(zip(targets, seeds))),
         (pin_ik_dls, list(zip(targets, seeds))) if pin else None, ("ik_nearest", "ik_nearest")),
        ("RNEA  rnea", (robot.rnea, list(zip(qs, qds, qdds))),
         (pin_rnea, list(zip(qs, qds, qdds))) if pin else None,
         ("rnea", "rnea")),
        ("M(q)  mass_matrix | crba", (robot.mass_matrix, Q),
         (pin_crba, Q) if pin else None, ("mass_matrix", "mass_matrix")),
        ("G(q)  gravity_torque", (robot.gravity_torque, Q),
         (pin_gravity, Q) if pin else None, ("gravity", "gravity")),
    ]

    sys.stdout.flush()
    table = []
    for label, a, b, key in rows:
        print(f"  timing {label} ...", file=sys.stderr, flush=True)
        wc_ns, pin_ns = compare(a, b, args.repeats)
        wc_cxx = pin_cxx = float("nan")
        if key is None:
            wc_cxx = pin_cxx = 0.0  # a trivial call: all of it is overhead
        elif cxx:
            wc_cxx = (cxx.get(key[0]) or {}).get("workcell") or float("nan")
            pin_cxx = (cxx.get(key[1]) or {}).get("pinocchio") or float("nan")
        table.append((label, wc_ns, pin_ns, wc_ns - wc_cxx, pin_ns - pin_cxx))

    print()
    head = (f"{'operation':<40} {'workcell ns':>11} {'Pinocchio ns':>12} {'ratio':>6} "
            f"{'wc overhead':>11} {'pin overhead':>12}  {'goal':<16} met?")
    print(head)
    print("-" * len(head))
    for label, wc_ns, pin_ns, wc_over, pin_over in table:
        ratio = wc_ns / pin_ns if pin_ns == pin_ns else float("nan")
        met = "n/a" if wc_over != wc_over else ("yes" if wc_over <= OVERHEAD_GOAL_NS else "NO")
        print(f"{label:<40} {fmt(wc_ns):>11} {fmt(pin_ns):>12} {fmt(ratio, '{:.2f}'):>6} "
              f"{fmt(wc_over):>11} {fmt(pin_over):>12}  {'overhead <= 2 us':<16} {met}")
    print("-" * len(head))
    print("ns per call from Python (median of repeats, the cost of the benchmark's own for-loop subtracted);\n"
          "ratio = workcell / pinocchio; overhead = this time - the C++ time of the same operation in\n"
          "bench_core's last run (machines are noisy: read overheads under ~100 ns as zero).\n"
          "frame_jacobian's C++ time includes the tool pose; pinocchio's FK + J row is computeFrameJacobian\n"
          "(LOCAL_WORLD_ALIGNED), its FK + pose row forwardKinematics + updateFramePlacement(...).homogeneous;\n"
          "pinocchio's IK rows are a Python loop over its calls, so their 'overhead' is that loop, not binding cost.")
    if agreement:
        print(agreement)


if __name__ == "__main__":
    main()
