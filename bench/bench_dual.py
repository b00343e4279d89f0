"""bench_dual: the two-arm cell's loops beside the single arm's, on this machine in one run
(bench/README.md, "Two arms").

Alternating rounds of the single-arm cell (launch/cell_lockstep.yaml, empty_cell) and the two-arm
cell (launch/cell_dual.yaml, dual_arm without its camera, so that the difference is the second
arm), both with sim_bridge paced by the wall clock at 1 kHz and the arms holding. Per controller
it reads the figures rt_controller keeps on CONTROLLER_STATUS since its start: compute time per
cycle (p50, p99) and status-to-command latency (p50, p99), overruns; per cell sim_bridge's late
ticks and real-time factor (SIM_CLOCK). The table gives the medians over the rounds and the
two-arm figures' ratio to the single arm's. Both cells get a 100-cycle watchdog (this VM has no
real-time kernel; a stall must hold the last command, not trip: the figures are what is measured).

    tools/workcell bench dual [--seconds 20] [--rounds 3]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from workcell import lcmtypes
from workcell.cell import LockstepCell
from workcell.scene import Variant

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tables import print_table  # noqa: E402

FIGURES = ("cycle_time_p50_us", "cycle_time_p99_us", "latency_p50_us", "latency_p99_us")


def scene_copy(name, folder, keep_cameras=False):
    v = Variant(name)
    v.data["watchdog_cycles"] = 100
    if not keep_cameras:
        v.keep_cameras([])
    return str(v.write(Path(folder) / f"{name}_bench.yaml"))


def one_round(launch, scene, prefixes, seconds, folder):
    """{robot: {figure: value}} and the emulator's (late ticks per 1000, real-time factor)."""
    clock = {}
    cell = LockstepCell(launch, {"scene_file": scene, "mode": "realtime"}, folder, prefix=prefixes[0])
    try:
        cell.node.subscribe("SIM_CLOCK", lcmtypes.sim_clock_t, lambda m: clock.update(last=m))
        clients = [cell.robot(p).controller for p in prefixes]
        for c in clients:
            c.wait_ready()
        start = clock["last"]
        clients[0].wait_sim(seconds)
        end = clock["last"]
        out = {}
        for p, c in zip(prefixes, clients):
            s = c.status
            out[p or "single"] = dict({f: getattr(s, f) for f in FIGURES}, overruns=s.overruns, cycles=s.cycles)
        ticks = max(1, end.seq - start.seq)
        return out, (1000.0 * (end.late_cycles - start.late_cycles) / ticks, end.real_time_factor)
    finally:
        cell.close()


def main(argv=None):
    parser = argparse.ArgumentParser(prog="tools/workcell bench dual", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds each cell holds per round (default 20)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds of the two cells (default 3)")
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="workcell-bench-dual-"))
    single_scene, dual_scene = scene_copy("empty_cell", folder), scene_copy("dual_arm", folder)
    rows = {"single": [], "LEFT_": [], "RIGHT_": []}
    emulator = {"single": [], "dual": []}
    for r in range(args.rounds):
        figures, sim = one_round("cell_lockstep", single_scene, [""], args.seconds, folder / f"single-{r}")
        rows["single"].append(figures["single"])
        emulator["single"].append(sim)
        figures, sim = one_round("cell_dual", dual_scene, ["LEFT_", "RIGHT_"], args.seconds, folder / f"dual-{r}")
        rows["LEFT_"].append(figures["LEFT_"])
        rows["RIGHT_"].append(figures["RIGHT_"])
        emulator["dual"].append(sim)
        print(f"round {r + 1}/{args.rounds} done", file=sys.stderr, flush=True)

    def median(name, figure):
        return statistics.median(x[figure] for x in rows[name])

    table = [("controller", "compute p50 (us)", "compute p99 (us)", "status->command p50 (us)",
              "status->command p99 (us)", "overruns / 10^4 cycles", "p99 latency / single's")]
    base = median("single", "latency_p99_us")
    for name, label in (("single", "single arm (empty_cell)"), ("LEFT_", "two arms: left"), ("RIGHT_", "two arms: right")):
        overruns = statistics.median(1e4 * x["overruns"] / max(1, x["cycles"]) for x in rows[name])
        table.append((label, f"{median(name, 'cycle_time_p50_us'):.0f}", f"{median(name, 'cycle_time_p99_us'):.0f}",
                      f"{median(name, 'latency_p50_us'):.0f}", f"{median(name, 'latency_p99_us'):.0f}",
                      f"{overruns:.1f}", f"{median(name, 'latency_p99_us') / base:.2f}"))
    print(f"bench_dual: {args.rounds} alternating rounds of {args.seconds:g} s, sim_bridge at 1 kHz on the wall clock, "
          "medians over the rounds")
    print_table(table)
    print()
    print_table([("emulator", "late ticks / 1000", "real-time factor")] +
                [(name, f"{statistics.median(s[0] for s in emulator[name]):.1f}",
                  f"{statistics.median(s[1] for s in emulator[name]):.2f}") for name in ("single", "dual")])
    return 0


if __name__ == "__main__":
    sys.exit(main())
