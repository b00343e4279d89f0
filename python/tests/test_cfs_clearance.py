"""CFS keeps d_min between the knots, not only at them: the step rows of cfs.py on the dense
check's samples, their linearisation, and the banded QP solver against OSQP on whole CFS runs."""
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from workcell import planning
from workcell.planning import cfs
from workcell.planning.cfs import STEP_SAMPLES, CfsTrajectoryPlanner
from workcell.planning.check import check_path
from workcell.planning.planner import plan_scenario
from workcell.planning.problem import ScenarioError, load_scenario, parse_scenario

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


# Two segments of the random suite (workcell.planning.random_scenarios, seed 1), kept here as
# scenario dicts so that a change of the generator does not change what these tests see.
_CELL = {
    "horizon": 19, "dt": 0.158, "d_min": 0.03,
    "weights": {"w1": 1.0, "w2": 0.001, "w3": 1.0, "w4": 0.001, "Q": [1.0] * 6, "R": [1.0] * 6},
    "limits": {"velocity_scale": 0.5, "acceleration": [5.0, 5.0, 6.0, 8.0, 8.0, 10.0]},
    "solver": {"max_iterations": 30},
}
_TABLE = {"name": "table", "type": "plane", "position": [0.0, 0.0, 0.0], "ignore_capsules": ["turret"]}
# Index 15, segment 1: plain sequential linearisation flip-flops here (each step reverses the last).
FLIP_FLOP = dict(_CELL, name="random_s1_i15_segment1",
                 start=[1.057277, 0.204492, 0.164106, 0.186612, -1.651194, 0.092395],
                 waypoints=[[2.006278, 0.239274, -0.256571, -0.157205, -1.292396, 0.46296]],
                 obstacles=[_TABLE,
                            {"name": "block_1", "type": "cylinder", "position": [-0.004572, 0.551484, 0.490038],
                             "radius": 0.076086, "half_length": 0.07072},
                            {"name": "block_3", "type": "box", "position": [0.408394, 0.183676, 0.451824],
                             "rpy": [0.0, 0.0, -0.142907], "half_extents": [0.071432, 0.055257, 0.04518]},
                            {"name": "clutter_1", "type": "capsule", "position": [-0.37176, -0.466123, 0.501976],
                             "rpy": [-2.649203, -2.998049, -2.967806], "radius": 0.030557, "half_length": 0.181626},
                            {"name": "clutter_2", "type": "box", "position": [-0.669982, -0.577166, 0.414402],
                             "rpy": [0.0, 0.0, -1.340604], "half_extents": [0.034661, 0.067955, 0.055752]}])
# Index 176, segment 3: the straight reference runs deep through a pillar; the elastic phase wanders.
DEEP = dict(_CELL, name="random_s1_i176_segment3",
            start=[-2.078426, 0.556619, -0.213628, -0.036292, -0.692822, 0.345254],
            waypoints=[[-1.022374, -0.097909, -0.605057, 0.274096, -1.085478, -0.685434]],
            obstacles=[_TABLE,
                       {"name": "block_1", "type": "capsule", "position": [-0.146409, -0.586985, 0.629113],
                        "rpy": [1.764335, -1.473893, -0.907018], "radius": 0.02505, "half_length": 0.091566},
                       {"name": "block_3", "type": "cylinder", "position": [0.010748, -0.479282, 0.298507],
                        "radius": 0.056119, "half_length": 0.298507},
                       {"name": "clutter_1", "type": "sphere", "position": [0.387545, 0.513741, 0.376538],
                        "radius": 0.049177}])


def test_the_trust_region_refuses_a_bad_step_and_damps_a_flip_flop(robot, monkeypatch):
    scenario = parse_scenario(FLIP_FLOP, "flip_flop", robot)
    problem = scenario.segment(robot, 0)
    result = CfsTrajectoryPlanner(scenario.settings).solve(problem)
    assert result.converged, result.message
    check = check_path(robot, scenario.obstacles, result.knots, scenario.limits)
    assert check.min_distance_m >= scenario.d_min - 1e-3
    history = result.history
    refused = [k for k, it in enumerate(history[:-1]) if it.rejected]
    assert refused, "no step was refused"
    for k in refused:
        # A refused step's merit fell by less than RATIO_REJECT of the prediction; the next QP is
        # solved from the same iterate in at most half the refused step's reach.
        assert history[k].ratio < cfs.RATIO_REJECT
        assert history[k + 1].trust_rad <= 0.5 * history[k].step_rad + 1e-12
    # Without the trust region (an infinite reach that never shrinks) the same linearisations
    # flip-flop: consecutive steps reverse, and 30 iterations do not converge.
    monkeypatch.setattr(cfs, "TRUST_INITIAL_RAD", math.inf)
    monkeypatch.setattr(cfs, "TRUST_MIN_RAD", math.inf)
    plain = CfsTrajectoryPlanner(scenario.settings).solve(problem)
    assert not plain.converged and not any(it.rejected for it in plain.history)
    assert plain.history[-1].min_distance_m < scenario.d_min - 5e-3


def test_a_wandering_elastic_phase_gives_up_to_the_ompl_fallback(robot):
    scenario = parse_scenario(DEEP, "deep", robot)
    result = CfsTrajectoryPlanner(scenario.settings).solve(scenario.segment(robot, 0))
    assert not result.converged
    assert result.iterations == cfs.ELASTIC_LIMIT and all(it.elastic for it in result.history)
    assert f"infeasible for {cfs.ELASTIC_LIMIT} iterations" in result.message
    # The planner plans it again from OMPL's path, and that converges with d_min kept throughout.
    plan = plan_scenario(scenario, robot, "cfs", temporal=False)[0]
    assert plan.status == "success" and plan.trajectory.reference == "ompl"
    assert plan.check.min_distance_m >= scenario.d_min - 1e-3


def test_two_slow_feasible_steps_settle(scenario, robot):
    # The stopping rule for the linear creep along a curved constraint: converged once two
    # feasible steps in a row each change J by less than SLOW_CHANGE (or one by cost_tolerance).
    by_the_rule = 0
    for i in BLOCKED:
        _, result, _ = _plan(scenario, robot, i)
        assert result.converged
        costs = [it.cost for it in result.history if not it.rejected]
        changes = [abs(b - a) / abs(b) for a, b in zip(costs, costs[1:])]
        if changes[-1] > scenario.settings.cost_tolerance:
            by_the_rule += 1
            assert changes[-2] <= cfs.SLOW_CHANGE and changes[-1] <= cfs.SLOW_CHANGE
        # It stopped at the first chance: no earlier pair of slow steps.
        assert not any(a <= cfs.SLOW_CHANGE and b <= cfs.SLOW_CHANGE for a, b in zip(changes[:-2], changes[1:-1]))
    assert by_the_rule >= 1, "the rule did not decide on either blocked path"
