"""tools/workcell handover: the two-arm handover in the emulator (workcell.trials.handover).

    tools/workcell handover [--out DIR] [--mode lockstep|realtime] [--json]

Starts launch/dual_handover.yaml (two rt_controllers, sim_bridge with the dual_arm scene, the
planner for both arms) on a private bus; the left arm picks the baton it sees, meets the right arm,
hands it over, the right sets it down. Prints the steps and the figures (arm-arm minimum distance,
contact, place error, the plans' times, both controllers' timing); with --json one last JSON line of
the result. The processes' output and result.json stay in DIR (default a new folder under /tmp).
"""
import argparse
import json
import sys
import tempfile
from pathlib import Path


def main(argv=None):
    parser = argparse.ArgumentParser(prog="tools/workcell handover", description=__doc__.split("\n\n")[1])
    parser.add_argument("--out", type=Path, default=None, help="folder for result.json and the processes' output")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="sim_bridge's time: lockstep (default, deterministic) or realtime (1 kHz on the wall clock)")
    parser.add_argument("--json", action="store_true", help="end with the result as one JSON line")
    args = parser.parse_args(argv)
    from workcell.cli import built_robot
    robot = built_robot("the handover")
    if robot is None:
        return 2
    from workcell.trials import TrialError
    from workcell.trials.handover import D_MIN, run_handover
    out = args.out or Path(tempfile.mkdtemp(prefix="workcell-handover-"))
    try:
        result = run_handover(out, robot, {"mode": args.mode})
    except TrialError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"{'handed over' if result.success else 'FAILED'}: {result.reason}")
    print(f"arm-arm minimum distance {result.arm_min_distance_m * 1e3:.1f} mm over the run "
          f"({result.arm_min_distance_planned_m * 1e3:.1f} mm in the planned moves; d_min {D_MIN * 1e3:.0f} mm); "
          f"the arms' bodies touched {result.arms_touched_mm:.2f} mm")
    for p in result.plans:
        print(f"  plan {p['move']}: {p['planning_ms']:.0f} ms planning, {p['knots']} knots, {p['duration_s']:.2f} s, "
              f"clearance {p['min_distance_m'] * 1e3:.0f} mm")
    for arm, t in result.timing.items():
        print(f"  {arm} controller: compute p50 {t['compute_p50_us']:.0f} us, p99 {t['compute_p99_us']:.0f} us; "
              f"status-to-command p50 {t['latency_p50_us']:.0f} us, p99 {t['latency_p99_us']:.0f} us; "
              f"{t['overruns']} overruns in {t['cycles']} cycles")
    print(f"{result.sim_s:.1f} s simulated in {result.wall_s:.0f} s wall; files in {out}")
    if args.json:
        print(json.dumps(result.record(), default=float))
    return 0 if result.success else 1


if __name__ == "__main__":
    sys.exit(main())
