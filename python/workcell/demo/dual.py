"""The demo's dual part (thesis section 2.2, the two-arm cell): the handover of
workcell.trials.handover — two rt_controllers on prefixed channels, sim_bridge with both robots in
one Bullet world, the planner serving both arms — in lockstep, with its figures: the handover
done, the arm-arm minimum distance against d_min, the arms' bodies never touching, the coupled
plan's time and both controllers' loop timing. Files in RUN_DIR/dual/.
"""
from __future__ import annotations

import math


def rows_of(result, d_min):
    """The part's rows from a HandoverResult."""
    from workcell.trials.handover import PLACE_TOLERANCE
    rows = [("handover: left picks, meets the right, right places", result.reason[:60], "handed over and placed",
             result.success)]
    rows.append(("arm-arm minimum distance over the run (mm)", f"{result.arm_min_distance_m * 1e3:.1f}",
                 f">= d_min {d_min * 1e3:.0f}", result.arm_min_distance_m >= d_min))
    rows.append(("the arms' bodies touched (SIM_TRUTH, mm)", f"{result.arms_touched_mm:.2f}", "0",
                 result.arms_touched_mm == 0.0))
    if math.isfinite(result.place_error_m):
        rows.append(("baton placed, distance from its place (mm)", f"{result.place_error_m * 1e3:.1f}",
                     f"<= {PLACE_TOLERANCE * 1e3:.0f}", result.place_error_m <= PLACE_TOLERANCE))
    if math.isfinite(result.coupled_plan_ms):
        rows.append(("coupled plan: the right against the left's (ms)", f"{result.coupled_plan_ms:.0f}", "measured", True))
    for arm in ("left", "right"):
        t = result.timing.get(arm)
        if t:
            rows.append((f"{arm} controller: compute p50 / p99 (us)", f"{t['compute_p50_us']:.0f} / {t['compute_p99_us']:.0f}",
                         "p99 < 1000", t["compute_p99_us"] < 1000))
    return rows


def run(ctx):
    from workcell.trials import TrialError
    from workcell.trials.handover import D_MIN, run_handover
    out = ctx.run_dir / "dual"
    try:
        result = run_handover(out, ctx.robot)
    except TrialError as error:
        return [("handover: the two-arm cell", str(error)[:60], "runs", False)]
    ctx.notes.append(f"dual: {result.reason} in {result.sim_s:.1f} s of simulated time ({result.wall_s:.0f} s wall); "
                     f"steps and figures in {out / 'result.json'}")
    return rows_of(result, D_MIN)
