"""The demo's grasping part (thesis chapter 6): grasps taught on one source object per category,
carried over to new objects by CPD, executed and lifted in the emulator.

One place for the grasping demo: it runs `workcell.trials.grasping` the way `tools/workcell grasp
run` does, on a smaller set — the background snapshot, the templates taught at four headings, one
test object per category (two categories with --quick), each cell on an LCM URL of its own. The
steps, sizes, measured times and files in RUN_DIR/grasping/: docs/demo.md, "grasping".
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from workcell.files import write_atomically

# The pair the quick run keeps: the categories the views were added to tell apart.
QUICK_CATEGORIES = ("adapter", "wrench")
TEST_COUNT, TEST_SEED, TEST_INDEX = 20, 8, 0  # the first object of `grasp run`'s test set, per category
THESIS_CPD_MS = 549.0  # Table 6.2's average CPD time (its clouds: 933 points on average)


def size_label(categories, all_categories):
    """How much ran, for the rows' step names: '1 per category' or 'quick: adapter, wrench'."""
    if tuple(categories) == tuple(all_categories):
        return "1 per category"
    return "quick: " + ", ".join(categories)


def template_row(library, categories, headings):
    """The row of step 2: every category taught, each with one cloud per heading (views included).

    A template whose teaching failed raises before this; the row also fails when a category is
    missing or has fewer views than headings."""
    views = {c: 1 + len(library.templates[c].views) if c in library.templates else 0 for c in categories}
    points = [len(library.templates[c].cloud) for c in categories if c in library.templates]
    ok = all(v == len(headings) for v in views.values())
    measured = f"{sum(v > 0 for v in views.values())} x {min(views.values())} views"
    if points:
        measured += f", {min(points)}-{max(points)} pts"
    return f"templates taught via perception_pcl ({len(headings)} headings)", measured, f"{len(categories)} x {len(headings)} views", ok


def trial_rows(results, templates, registrations_per_object, label):
    """The rows of step 3 from the trials' GraspResults (workcell.trials.grasping).

    templates: how many templates each object was classified against; registrations_per_object:
    the CPD registrations one classification makes (every template's cloud and views).

    Goals: every object classified and lifted — with one object per category the project's 97 %
    and 19/20 per category both mean all of them; the rise and the slide are Table 6.2's criterion
    as execute judges it (LIFT_HEIGHT - LIFT_TOLERANCE, SLIP_LIMIT); the CPD time is compared with
    the thesis's Table 6.2 average (its clouds were larger: this is no benchmark, bench cpd is)."""
    from workcell.trials.grasping import LIFT_HEIGHT, LIFT_TOLERANCE, SLIP_LIMIT
    n = len(results)
    right = sum(r.predicted == r.category for r in results)
    lifted = sum(r.success for r in results)
    rows = [(f"classified right (6.19), {label}",
             f"{right}/{n} ({100 * right / max(n, 1):.0f} %), {templates} templates", f"{n}/{n} (goal 97 %)",
             n > 0 and right == n),
            (f"grasped, lifted 10 cm (Table 6.2), {label}", f"{lifted}/{n}", f"{n}/{n} (goal 19/20 each)",
             n > 0 and lifted == n)]
    cpd = [r.cpd_ms for r in results if math.isfinite(r.cpd_ms)]
    points = [r.points for r in results if r.points]
    if cpd:
        mean = float(np.mean(cpd))
        rows.append(("CPD per registration, mean (ms)",
                     f"{mean:.0f} ({len(cpd) * registrations_per_object} reg, {np.mean(points):.0f} pts)",
                     f"< {THESIS_CPD_MS:.0f} (thesis avg)", mean < THESIS_CPD_MS))
    else:
        rows.append(("CPD per registration, mean (ms)", "no object classified", f"< {THESIS_CPD_MS:.0f}", False))
    rises = [r.lift for r in results if math.isfinite(r.lift)]
    slides = [r.slip for r in results if math.isfinite(r.slip)]
    turns = [r.turn for r in results if math.isfinite(r.turn)]
    floor = LIFT_HEIGHT - LIFT_TOLERANCE
    if rises:
        rows.append(("grasped point's rise, smallest (mm)", f"{min(rises) * 1e3:.1f} of {len(rises)} lifts",
                     f">= {floor * 1e3:.0f} (lift {LIFT_HEIGHT * 1e3:.0f})", min(rises) >= floor))
        # The turn about the grasp is said, not judged (an object held off its centre of mass swings).
        rows.append(("grasped point's slide in the pads, max (mm)",
                     f"{max(slides) * 1e3:.2f} (turn <= {math.degrees(max(turns)):.0f} deg)",
                     f"< {SLIP_LIMIT * 1e3:.0f}", max(slides) < SLIP_LIMIT))
    else:
        rows.append(("grasped point's rise, smallest (mm)", "no object lifted", f">= {floor * 1e3:.0f}", False))
    return rows


def run(ctx):
    """The part's rows (module docstring); a setup that cannot run is one failed row saying why."""
    from workcell.grasping import objects
    from workcell.trials import TrialError
    from workcell.trials import grasping as execute
    from workcell.grasping.templates import TemplateError

    out = ctx.run_dir / "grasping"
    out.mkdir(parents=True, exist_ok=True)
    categories = QUICK_CATEGORIES if ctx.quick else objects.CATEGORIES
    label = size_label(categories, objects.CATEGORIES)
    headings = execute.TEMPLATE_HEADINGS_DEG
    started = time.monotonic()
    try:
        background = execute.take_background(out)
        print(f"grasping: teaching {len(categories)} templates at {len(headings)} headings ...", flush=True)
        library = execute.teach_templates(background, out, categories=categories)
        library.save(out / "templates.yaml")
    except (TrialError, TemplateError) as e:
        return [("templates taught via perception_pcl", str(e)[:60], "taught", False)]
    taught = time.monotonic()
    # Every template of the library is classified against, also those of categories not tried.
    rows = [template_row(library, library.categories, headings)]
    if not rows[0][3]:
        return rows

    placed = [p for p in objects.placed_test_set(TEST_COUNT, TEST_SEED, indices={TEST_INDEX})
              if p.category in categories]
    results, walls = [], []
    for p in placed:
        t0 = time.monotonic()
        trial = lambda: execute.grasp_trial(p, library, background, out / p.name, mode="fast",
                                            figure=out / p.name / f"transfer-{p.name}.png")
        try:
            r = trial()
        except TrialError as e:  # a process failed, not the grasp: once more, fresh processes
            print(f"grasping: {e}; running {p.name} again", flush=True)
            try:
                r = trial()
            except TrialError as e2:
                r = execute.GraspResult(p.name, p.category, False, f"the trial could not run: {e2}")
        walls.append(time.monotonic() - t0)
        results.append(r)
        print(f"grasping: {p.name} classified {r.predicted or '-'}, {r.reason} ({walls[-1]:.0f} s)", flush=True)

    registrations = sum(1 + len(t.views) for t in library.templates.values())
    rows += trial_rows(results, len(library), registrations, label)
    write_atomically(out / "results.json", json.dumps(
        {"categories": list(categories),
         "templates_s": taught - started, "trial_wall_s": walls,
         "results": [{**r.record(), "details": r.details} for r in results]}, indent=1) + "\n")
    ctx.notes.append(f"grasping: templates taught in {taught - started:.0f} s "
                     f"({len(library)} x {len(headings)} views), {len(results)} trials in {sum(walls):.0f} s "
                     f"(mean {np.mean(walls):.0f} s); files in {out}")
    for r in results:
        if not r.success or r.predicted != r.category:
            ctx.notes.append(f"grasping: {r.name} classified {r.predicted or '-'}: {r.reason}")
    return rows
