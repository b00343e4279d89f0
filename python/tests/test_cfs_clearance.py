"""CFS keeps d_min between the knots, not only at them: the step rows of cfs.py on the dense
check's samples, their linearisation, and the banded QP solver against OSQP on whole CFS runs."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from workcell import planning
from workcell.planning.cfs import STEP_SAMPLES, CfsTrajectoryPlanner
from workcell.planning.check import check_path
from workcell.planning.problem import ScenarioError, load_scenario

SCENARIO = Path(planning.__file__).parent / "scenarios" / "fig7_8.yaml"
BLOCKED = (2, 3)        # 0-based: paths 3 and 4


@pytest.fixture(scope="module")
def scenario(robot):
    return load_scenario(SCENARIO, robot)


def _plan(scenario, robot, i, **settings):
    problem = scenario.segment(robot, i)
    result = CfsTrajectoryPlanner(dataclasses.replace(scenario.settings, **settings)).solve(problem)
    return problem, result, check_path(robot, scenario.obstacles, result.knots, scenario.limits)


@pytest.mark.parametrize("i", BLOCKED)
def test_the_dense_check_keeps_d_min_between_the_knots(scenario, robot, i):
    _, result, check = _plan(scenario, robot, i)
    assert result.converged, result.message
    assert check.min_distance_m >= scenario.d_min - 1e-3, f"path {i + 1}: {check.min_distance_m * 1e3:.2f} mm"
    assert result.history[-1].min_distance_m == pytest.approx(check.min_distance_m, abs=1e-9)


@pytest.mark.parametrize("i", BLOCKED)
def test_the_knots_only_problem_of_the_thesis_cuts_between_knots(scenario, robot, i):
    # What the step rows are for: without them the knots meet d_min and the lines between do not.
    _, result, check = _plan(scenario, robot, i, between_knots=False)
    assert result.converged
    assert result.min_distance_m >= scenario.d_min - 1e-3
    assert check.min_distance_m < scenario.d_min - 2e-3


def test_a_step_row_is_the_first_order_model_of_its_sample(scenario, robot, rng):
    # Row (i, k) predicts the distance at its sample as the knots move: error O(|delta|^2).
    problem = scenario.segment(robot, 2)
    planner = CfsTrajectoryPlanner(scenario.settings)
    planner._structure(problem)
    planner._arms = robot.lever_arms()
    # At the knots-only optimum the path sags towards the box between its knots: interior minima.
    knots_only = CfsTrajectoryPlanner(dataclasses.replace(scenario.settings, between_knots=False)).solve(problem)
    z = knots_only.knots[1:-1].ravel()
    ends = problem.pairs.distances_many(np.vstack([problem.x_start, problem.x_goal]))
    dist = planner._distances(problem, z, ends)
    A, lower = planner._linearise(problem, z, dist)
    base, knot_rows = planner._num_fixed_rows, problem.num_knots * len(problem.pairs)
    step_lower = lower[knot_rows:].reshape(problem.steps, len(problem.pairs) * STEP_SAMPLES)
    rows = np.argwhere(np.isfinite(step_lower))
    assert len(rows) >= 5
    delta = 1e-3 * rng.standard_normal(problem.num_vars)
    moved = problem.knots(z + delta)
    change = (A @ (z + delta) - A @ z)[base + knot_rows:].reshape(step_lower.shape)
    errors = []
    for i, k in rows:
        d_moved, _ = problem.pairs.distances_at(moved, [i], [dist.S[i, k]], [k // STEP_SAMPLES])
        errors.append(abs(d_moved[0] - (dist.Ds[i, k] + change[i, k])))
    assert max(errors) < 1e-4
    # The bound is d_min less what the row's model says the sample has to spare at z.
    at_z = (A @ z)[base + knot_rows:].reshape(step_lower.shape)
    spare = at_z - step_lower
    np.testing.assert_allclose(spare[tuple(rows.T)], dist.Ds[tuple(rows.T)] - scenario.d_min, atol=1e-12)


@pytest.mark.parametrize("between_knots", [True, False])
def test_the_banded_solver_and_osqp_plan_the_same_trajectory(scenario, robot, between_knots):
    for i in BLOCKED:
        _, banded, _ = _plan(scenario, robot, i, qp_solver="banded", between_knots=between_knots)
        _, reference, _ = _plan(scenario, robot, i, qp_solver="osqp", between_knots=between_knots)
        assert banded.converged and reference.converged
        assert banded.cost == pytest.approx(reference.cost, rel=1e-3)
        assert np.max(np.abs(banded.knots - reference.knots)) < 5e-3


def test_the_settings_choose_the_qp_solver_and_the_clearance(tmp_path, robot):
    text = SCENARIO.read_text().replace("solver:\n  max_iterations: 30",
                                        "solver:\n  max_iterations: 30\n  qp_solver: osqp\n  between_knots: false")
    path = tmp_path / "s.yaml"
    path.write_text(text)
    settings = load_scenario(path, robot).settings
    assert settings.qp_solver == "osqp" and settings.between_knots is False
    path.write_text(text.replace("qp_solver: osqp", "qp_solver: cplex"))
    with pytest.raises(ScenarioError, match="qp_solver.*banded, osqp"):
        load_scenario(path, robot)
