"""The main demo (`tools/workcell demo`): every capability of the stack, done for real in the
emulator, one part per thesis chapter, ending with one table of figures.

    python -m workcell.demo [--only PART[,PART...]] [--quick] [--linger S] [--logs DIR] [--lcm-url URL]

One place for the parts, in order, each a module of this package (`--only` takes their names):
cell (ch. 2-3), programming (ch. 3), view (ch. 3.4), lead_through (ch. 4), learning (ch. 5), grasping (ch. 6), planning (ch. 7), dual (ch. 2.2: two arms), logs (the
record of the run). The
command line is workcell.cli.demo; what each part runs and measures: docs/demo.md and the
README's "The demo".
"""
import time
import traceback

from workcell.demo import cell, dual, grasping, lead_through, learning, logs, planning, programming, view
from workcell.demo.part import Context, Part

PARTS = [
    Part("cell", "ch. 2-3: model, controller modes, safety, F/T identification", cell.run,
         "the logger (workcell_logger), rt_controller, sim_bridge (empty_cell, lockstep), demo.scenario, ft_calibrate"),
    Part("programming", "ch. 3: imitation from the skeleton (dynamic, kinematic), a taught program", programming.run,
         "per imitation run rt_controller + sim_bridge (imitation, lockstep) and the imitation node on TELEOP_TARGET; "
         "ft_calibrate, rt_controller + sim_bridge (empty_cell, lockstep), the scripted operator, the recorder, "
         "run_program"),
    Part("view", "ch. 3.4: the cell seen and driven in a browser (Fig. 3.15)", view.run,
         "rt_controller + sim_bridge (empty_cell, lockstep) recorded by workcell_logger, the live view and drive panel, "
         "headless chromium dragging the gizmo; the log's playback and one frame rendered headless"),
    Part("lead_through", "ch. 4: lead-through with the collision filter (Table 4.1 scenario I)", lead_through.run,
         "ft_calibrate (unless the cell part ran), 3 x rt_controller + sim_bridge (cylinders_scenario_1, lockstep) "
         "with the filter relaxed (4.11), equality (4.9), disabled; the scripted operator"),
    Part("learning", "ch. 5: demonstrations, the skill learned (RLTT), insertions reproduced", learning.run,
         "demonstrate (the logger, demonstrator, sim_bridge demonstration); learn (DTW, SVM, GMR); ft_calibrate; "
         "per trial rt_controller + sim_bridge (peg_hole, lockstep)"),
    Part("grasping", "ch. 6: templates taught; objects perceived, classified, grasped and lifted", grasping.run,
         "per template view and per object sim_bridge (grasping table, lockstep), rt_controller and perception_pcl "
         "on a private LCM URL; CPD classification, transfer and orientation search in the demo"),
    Part("planning", "ch. 7: the closed planning loop (Fig. 7.8 scenario, Kinect obstacles)", planning.run,
         "rt_controller, sim_bridge (kinect_obstacles, lockstep), perception, planner, executor"),
    Part("dual", "ch. 2.2: the two-arm cell, a baton handed over", dual.run,
         "2 x rt_controller (LEFT_, RIGHT_) + sim_bridge (dual_arm, lockstep) and the planner for both arms "
         "(launch/dual_handover.yaml); the Kinect detector; the handover program"),
    Part("logs", "the record: logs that carry their types; MCAP (Foxglove), numpy, LeRobot", logs.run,
         "the cell part's log (else a lockstep cell recorded by workcell_logger); log export to MCAP, import, npz; "
         "the learning part's demonstrations as a LeRobot dataset"),
]
PART_NAMES = [p.name for p in PARTS]


def select(only, quick):
    """The parts to run, in the demo's order; raises ValueError naming an unknown part."""
    if only:
        wanted = [name.strip() for name in only.split(",") if name.strip()]
        unknown = [name for name in wanted if name not in PART_NAMES]
        if unknown:
            raise ValueError(f"unknown part(s) {', '.join(unknown)}; the parts are {', '.join(PART_NAMES)}")
        return [p for p in PARTS if p.name in wanted]
    return [p for p in PARTS if p.in_quick or not quick]


def run(parts, ctx):
    """Run the parts one after another; returns [(part, rows, seconds)]."""
    m = ctx.robot.model
    print(f"workcell demo: robot '{m.name}', {m.dof} joints, tool frame '{m.tool_frame}'; "
          f"parts: {', '.join(p.name for p in parts)}{' (quick)' if ctx.quick else ''}; run folder {ctx.run_dir}")
    done = []
    for part in parts:
        print(f"\n=== {part.name}: {part.chapter}", flush=True)
        start = time.monotonic()
        try:
            rows = part.run(ctx)
        except Exception as e:  # a part's bug must not hide the other parts' figures
            traceback.print_exc()  # the row has room for the message's start only
            rows = [(f"{part.name}: ran to the end", f"{type(e).__name__}: {e}"[:60], "no error", False)]
        done.append((part, rows or [(f"{part.name}: measured something", "no rows", "rows", False)],
                     time.monotonic() - start))
    return done


def report(done, ctx):
    """The one table of the run, part by part; returns the exit code."""
    rows = [r for _, part_rows, _ in done for r in part_rows]
    width = max(len(r[0]) for r in rows)
    print(f"\n{'step'.ljust(width)}  {'measured':>26}  {'goal':>22}  ok")
    for part, part_rows, seconds in done:
        print(f"-- {part.name}: {part.chapter} ({seconds:.0f} s)")
        for step, figure, goal, ok in part_rows:
            print(f"{step.ljust(width)}  {figure:>26}  {goal:>22}  {'yes' if ok else 'NO'}")
    print("\nran: " + "; ".join(f"{part.name}: {part.ran}" for part, _, _ in done))
    for note in ctx.notes:
        print(note)
    failed = [r[0] for r in rows if not r[3]]
    total = sum(seconds for _, _, seconds in done)
    print(f"\nall steps met their figures ({total:.0f} s)" if not failed else f"\nFAILED: {', '.join(failed)}")
    return 0 if not failed else 1
