"""The demo's programming part (thesis chapter 3): two of the three ways a person programs the cell,
through LCM in the emulator, with the figures of docs/programming.md.

1. Imitation, dynamic scheme (Fig. 3.5): the scripted person of the `imitation` scene moves the
   left arm; the imitation node maps it to J2-J3 by (3.2)-(3.3), predicts the skeleton's 0.1 s
   latency away and streams the joints on TELEOP_TARGET; rt_controller tracks them by the LQ law
   (3.8) and computed torque (3.9). Run twice from the same seed, with and without the prediction,
   and measured against the person's true, undelayed motion (KINECT_SKELETON_TRUTH).
2. Imitation, kinematic scheme (Fig. 3.3): the left hand relative to the hip centre (3.1), low-passed,
   at a fixed tool orientation through the IK, streamed in MODE_STREAM; the TCP error against the
   mapped hand.
3. Kinesthetic teaching (Figs. 3.11-3.12): the scripted operator leads the handle around the shipped
   teach_square script in lead-through; the recorder reduces the path to key points, writes the
   program file, and the program is run in the same cell; the reproduced path against the recorded.

Teleoperation (section 3.4) has its figures in `tools/workcell bench teleop` and its tests.
"""
from __future__ import annotations

from pathlib import Path

from workcell.demo.part import Row

# The thesis's RMS with 0.1 s compensation on its SCARA (section 3.2), per imitated joint, and the
# issue's factor over the uncompensated error. Not reached here at the scene's 2 mm skeleton noise
# (docs/programming.md, "Figures"): the rows hold the floors the stack keeps (the cell test's
# bounds, test/test_imitation_cell.py) and name the thesis's figures beside them.
THESIS_RMS = (0.0103, 0.0305)
FLOOR_RMS = (0.020, 0.040)
THESIS_GAIN = 5.0
FLOOR_GAIN = (3.5, 2.0)
REDUCTION_GOAL = 50.0          # recorded samples per key point
DEVIATION_GOAL_M = 0.005       # the reproduced path's largest deviation from the recorded one
IMITATED = (1, 2)              # J2, J3: the joints (3.2)-(3.3) map the arm to


def _limits_row(label, figures) -> Row:
    # Violations only: the controller's answers to the stream itself (a stale stream on a loaded
    # host, the deadman) are not limits the motion broke.
    violations = list(figures.get("violations", ["unknown"]))
    ok = not violations and not figures.get("stopped") and not figures.get("error")
    measured = ", ".join(violations) or ("stopped" if figures.get("stopped") else "none")
    return (f"{label}: limit violations, stops", measured[:26], "none", ok)


def imitation_rows(ctx, workdir: Path) -> list[Row]:
    from workcell.programming import imitation_node

    duration = 8.0 if ctx.quick else 20.0  # s simulated; the first 2 s (onto the person) are not measured
    rows: list[Row] = []
    runs = imitation_node.run_both("dynamic", duration, workdir)
    comp, uncomp = runs.get("compensated", {}), runs.get("uncompensated", {})
    for name, figures in runs.items():
        if figures.get("error"):
            rows.append((f"imitation dynamic ({name}): ran", figures["error"][:26], "no error", False))
    if comp.get("rms_rad") and uncomp.get("rms_rad"):
        for thesis, floor, gain, j in zip(THESIS_RMS, FLOOR_RMS, FLOOR_GAIN, IMITATED):
            c, u = comp["rms_rad"][j], uncomp["rms_rad"][j]
            rows.append((f"imitation dynamic: J{j + 1} RMS, 0.1 s compensated", f"{c:.4f} rad",
                         f"<{floor} (thesis {thesis})", c < floor))
            rows.append((f"imitation dynamic: J{j + 1} RMS without compensation", f"{u:.4f} rad ({u / c:.1f}x)",
                         f">{gain}x (issue {THESIS_GAIN:.0f}x)", u > gain * c))
        met = [c <= t and u >= THESIS_GAIN * c for t, c, u in
               zip(THESIS_RMS, (comp["rms_rad"][j] for j in IMITATED), (uncomp["rms_rad"][j] for j in IMITATED))]
        if not all(met):
            ctx.notes.append("imitation: the thesis's compensated RMS (0.0103 / 0.0305 rad) with 5x over the "
                             "uncompensated is not reached by both joints at the scene's 2 mm skeleton noise "
                             "(docs/programming.md, Figures)")
    rows.append(_limits_row("imitation dynamic", comp))
    kinematic = imitation_node.run_both("kinematic", duration, workdir, compensate_only=True)["compensated"]
    if kinematic.get("error") or "tcp_error_p50_m" not in kinematic:
        rows.append(("imitation kinematic: ran", (kinematic.get("error") or "no TCP figures")[:26], "no error", False))
    else:
        p50, p99 = kinematic["tcp_error_p50_m"] * 1e3, kinematic["tcp_error_p99_m"] * 1e3
        rows.append(("imitation kinematic: TCP vs mapped hand p50/p99", f"{p50:.1f} / {p99:.1f} mm",
                     "reported", kinematic["samples"] > 0))
    rows.append(_limits_row("imitation kinematic", kinematic))
    try:
        plots = imitation_node.plot_runs(runs, "dynamic", workdir)
        ctx.notes.append(f"imitation plots (Fig. 3.8): {', '.join(str(p) for p in plots)}")
    except Exception as e:  # a plot must not hide the figures
        ctx.notes.append(f"imitation plots not drawn: {e}")
    return rows


def teaching_rows(ctx, workdir: Path) -> list[Row]:
    from workcell.programming import teach

    result = teach.record_and_reproduce(workdir=workdir)
    samples, keys = result["samples"], result["key_points"]
    reduction = samples / keys if keys else 0.0
    deviation = result["max_deviation_m"]
    rows = [
        ("kinesthetic: samples -> key points", f"{samples} -> {keys} ({reduction:.0f}x)",
         f">= {REDUCTION_GOAL:.0f}x fewer", reduction >= REDUCTION_GOAL),
        ("kinesthetic: reproduced path, max deviation", f"{deviation * 1e3:.1f} mm",
         f"<= {DEVIATION_GOAL_M * 1e3:.0f} mm", deviation <= DEVIATION_GOAL_M),
    ]
    ctx.notes.append(f"taught program: {result['program']}   (tools/workcell program show {result['program']}; "
                     f"program run {result['program']} --cell)")
    try:
        png = teach.plot_reproduction(result, workdir / "kinesthetic.png")
        ctx.notes.append(f"kinesthetic plot (Figs. 3.11-3.12): {png}")
    except Exception as e:
        ctx.notes.append(f"kinesthetic plot not drawn: {e}")
    return rows


def run(ctx) -> list[Row]:
    workdir = Path(ctx.run_dir) / "programming"
    workdir.mkdir(parents=True, exist_ok=True)
    rows: list[Row] = []
    for label, part in (("imitation", imitation_rows), ("kinesthetic teaching", teaching_rows)):
        try:
            rows += part(ctx, workdir / label.split()[0])
        except Exception as e:  # one interface failing must not hide the other's figures
            rows.append((f"{label}: ran to the end", f"{type(e).__name__}: {e}"[:26], "no error", False))
    return rows
