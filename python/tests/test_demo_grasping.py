"""The demo's grasping part (workcell.demo.grasping) without processes: the rows' arithmetic from
trial results and the templates' row."""
import math

import numpy as np

from workcell.demo import PARTS, grasping
from workcell.grasping import objects
from workcell.trials.grasping import GraspResult
from workcell.grasping.templates import GraspTemplate, TemplateLibrary

HEADINGS = (0, 90, 180, 270)


def _template(category, views, points=40, seed=0):
    rng = np.random.default_rng(seed)
    grasp = objects.Grasp("g0", np.zeros(3), np.eye(3))
    return GraspTemplate(category, rng.normal(size=(points, 3)), [grasp],
                         views=[rng.normal(size=(points, 3)) for _ in range(views)])


def _library(views_by_category):
    return TemplateLibrary({c: _template(c, v, points=30 + i) for i, (c, v) in enumerate(views_by_category.items())})


def _lifted(name, category, predicted=None, lift=0.0996, slip=0.0004, turn=0.09, cpd_ms=200.0, points=300):
    return GraspResult(name, category, True, "lifted", predicted or category, cpd_ms=cpd_ms, points=points, lift=lift,
                       slip=slip, turn=turn)


def test_the_part_is_registered_and_sizes_are_said():
    assert [p.name for p in PARTS].count("grasping") == 1
    assert grasping.size_label(objects.CATEGORIES, objects.CATEGORIES) == "1 per category"
    assert grasping.size_label(grasping.QUICK_CATEGORIES, objects.CATEGORIES) == "quick: adapter, wrench"
    assert set(grasping.QUICK_CATEGORIES) <= set(objects.CATEGORIES)


def test_template_row_needs_every_category_seen_at_every_heading():
    step, measured, goal, ok = grasping.template_row(_library({"cup": 3, "wrench": 3}), ["cup", "wrench"], HEADINGS)
    assert ok and measured == "2 x 4 views, 30-31 pts" and goal == "2 x 4 views" and "4 headings" in step
    assert not grasping.template_row(_library({"cup": 3, "wrench": 2}), ["cup", "wrench"], HEADINGS)[3]
    missing = grasping.template_row(_library({"cup": 3}), ["cup", "wrench"], HEADINGS)
    assert not missing[3] and missing[1].startswith("1 x 0 views")


def test_trial_rows_count_classified_and_lifted_and_report_what_was_measured():
    results = [_lifted("cup_00", "cup", lift=0.0996, slip=0.0004, turn=math.radians(5), cpd_ms=100.0, points=350),
               _lifted("wrench_00", "wrench", lift=0.0999, slip=0.0001, turn=0.0, cpd_ms=300.0, points=150)]
    rows = grasping.trial_rows(results, 6, 24, "quick: cup, wrench")
    assert all(r[3] for r in rows) and len(rows) == 5
    classified, lifted, cpd, rise, slide = rows
    assert classified[1] == "2/2 (100 %), 6 templates" and classified[2] == "2/2 (goal 97 %)"
    assert "quick: cup, wrench" in classified[0] and "quick: cup, wrench" in lifted[0]
    assert lifted[1] == "2/2"
    assert cpd[1] == "200 (48 reg, 250 pts)" and cpd[2] == "< 549 (thesis avg)"
    assert rise[1] == "99.6 of 2 lifts" and rise[2] == ">= 80 (lift 100)"
    assert slide[1] == "0.40 (turn <= 5 deg)"


def test_a_wrong_class_a_drop_or_a_slide_fails_its_row_only():
    wrong = grasping.trial_rows([_lifted("pliers_00", "pliers", predicted="humanoid"), _lifted("cup_00", "cup")],
                                6, 24, "x")
    assert [r[3] for r in wrong] == [False, True, True, True, True] and wrong[0][1].startswith("1/2 (50 %)")
    dropped = GraspResult("cup_00", "cup", False, "the grasped point rose 40 mm", "cup", cpd_ms=150.0, points=300,
                          lift=0.040, slip=0.002, turn=0.1)
    rows = grasping.trial_rows([dropped], 6, 24, "x")
    assert [r[3] for r in rows] == [True, False, True, False, True]
    slid = grasping.trial_rows([_lifted("cup_00", "cup", slip=0.006)], 6, 24, "x")
    assert [r[3] for r in slid] == [True, True, True, True, False]


def test_trials_that_never_lifted_or_classified_fail_without_figures():
    never = GraspResult("cup_00", "cup", False, "the trial could not run: sim_bridge exited")
    rows = grasping.trial_rows([never], 6, 24, "x")
    assert not any(r[3] for r in rows)
    assert rows[2][1] == "no object classified" and rows[3][1] == "no object lifted"
    assert not any(r[3] for r in grasping.trial_rows([], 6, 24, "x"))
