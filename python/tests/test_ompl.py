"""The OMPL baseline (workcell._ompl, planning.ompl_baseline): RRTConnect finds collision-free paths
on fig7_8's blocked segments, reproducibly with a seed; an invalid start or goal raises; a query
with no path times out; the path becomes knots without cutting corners; CFS falls back on OMPL."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from workcell import _core, _ompl, planning
from workcell.cli import plan
from workcell.planning import ompl_baseline
from workcell.planning.check import check_path, lever_arms
from workcell.planning.cfs import CfsTrajectoryPlanner
from workcell.planning.ompl_baseline import CfsWithFallback, OmplError, ompl_trajectory, path_to_knots, plan_path
from workcell.planning.problem import NamedObstacle, TrajectoryProblem, load_scenario

SCENARIO = Path(planning.__file__).parent / "scenarios" / "fig7_8.yaml"
BLOCKED = (2, 3)        # 0-based: paths 3 and 4


@pytest.fixture(scope="module")
def scenario(robot):
    return load_scenario(SCENARIO, robot)


@pytest.mark.parametrize("index", BLOCKED)
def test_rrtconnect_finds_a_collision_free_path_on_a_blocked_segment(scenario, robot, index):
    problem = scenario.segment(robot, index)
    assert not check_path(robot, scenario.obstacles, problem.reference).collision_free
    path = plan_path(problem, scenario.settings)
    assert path.solved and path.message == ""
    np.testing.assert_allclose(path.vertices[[0, -1]], [problem.x_start, problem.x_goal])
    check = check_path(robot, scenario.obstacles, path.vertices, scenario.limits)
    # The motion validator keeps d_min at samples 5 mm of robot travel apart: everywhere at least
    # d_min - 2.5 mm by the dense check's own sampling.
    assert check.collision_free and check.within_limits
    assert check.min_distance_m >= scenario.d_min - 0.0025 - 0.0025
    assert path.validity_checks > 0 and path.tree_states >= 2


def test_the_same_seed_gives_the_same_path(scenario, robot):
    problem = scenario.segment(robot, 2)
    first = plan_path(problem, scenario.settings)
    again = plan_path(problem, scenario.settings)
    np.testing.assert_array_equal(first.vertices, again.vertices)
    assert first.validity_checks == again.validity_checks
    other = plan_path(problem, dataclasses.replace(scenario.settings, ompl_seed=7))
    assert other.solved
    assert other.vertices.shape != first.vertices.shape or not np.array_equal(other.vertices, first.vertices)


def test_an_invalid_start_or_goal_raises_naming_the_pair(scenario, robot):
    problem = scenario.segment(robot, 2)
    inside = problem.reference[len(problem.reference) // 2]          # the straight line's middle: in the box
    bad_start = TrajectoryProblem(robot, inside, problem.x_goal, problem.steps, problem.dt, scenario.obstacles,
                                  scenario.weights, scenario.limits, scenario.d_min)
    with pytest.raises(_ompl.InvalidStateError, match=r"start: in collision: capsule '\w+' is .* 'pink_box'"):
        plan_path(bad_start, scenario.settings)
    assert issubclass(ompl_baseline.invalid_state_error(), ValueError)
    bad_goal = TrajectoryProblem(robot, problem.x_start, inside, problem.steps, problem.dt, scenario.obstacles,
                                 scenario.weights, scenario.limits, scenario.d_min)
    with pytest.raises(_ompl.InvalidStateError, match="goal: in collision"):
        ompl_trajectory(bad_goal, scenario.settings)
    outside = problem.x_start.copy()
    outside[0] = 3.5
    with pytest.raises(_ompl.InvalidStateError, match=r"start: joint_1 = 3.5 rad is outside its bounds"):
        _ompl.plan(robot.model, [], [], [], outside, problem.x_goal, scenario.limits.lower, scenario.limits.upper,
                   0.03, lever_arms(robot))


def test_bad_arguments_are_value_errors(scenario, robot):
    problem = scenario.segment(robot, 0)
    args = dict(model=robot.model, obstacles=problem.pairs.obstacles,
                obstacle_names=[o.name for o in problem.pairs.named], pairs=problem.pairs.pairs,
                start=problem.x_start, goal=problem.x_goal, lower=scenario.limits.lower,
                upper=scenario.limits.upper, d_min=0.03, lever_arms=lever_arms(robot))
    for change, words in [({"seed": 0}, "seed"), ({"lever_arms": np.ones(5)}, "lever_arms"),
                          ({"obstacle_names": ["x"]}, "obstacle_names"), ({"pairs": [(9, 0)]}, "pairs"),
                          ({"time_limit_s": -1.0}, "time_limit_s"),
                          ({"start": np.array([0, np.nan, 0, 0, 0, 0])}, "start")]:
        with pytest.raises(ValueError, match=words):
            _ompl.plan(**{**args, **change})


def test_a_query_without_a_path_times_out(robot):
    """Joint 1 alone may move (the others pinned by their bounds) and a sphere stands across the
    tool's arc between start and goal: no path exists."""
    start = np.array([-0.6, 0.0, 0.0, 0.0, -1.5707963, 0.0])
    goal = start.copy()
    goal[0] = 0.6
    lower, upper = start - 1e-3, start + 1e-3
    lower[0], upper[0] = -1.0, 1.0
    tcp = robot.frame_pose(np.array([0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]))[:3, 3]
    ball = _core.Obstacle.sphere(tcp, 0.05)
    pairs = [(c, 0) for c in range(len(robot.model.capsules))]
    result = _ompl.plan(robot.model, [ball], ["ball"], pairs, start, goal, lower, upper, 0.02, lever_arms(robot),
                        0.005, 0.3, 1, True, 0.25)
    assert not result.solved and result.status == "timeout"
    assert "no collision-free path within the time limit of 0.3 s" in result.message
    assert result.path.shape == (0, 6) and result.tree_states > 2     # it searched, then said why it stopped


def test_path_to_knots_keeps_every_vertex_and_shares_the_steps_by_length(robot):
    arms = lever_arms(robot)
    vertices = np.array([[0, 0, 0, 0, 0, 0], [0.3, 0, 0, 0, 0, 0], [0.3, 0.1, 0, 0, 0, 0],
                         [0.3, 0.1, 0, 0, 0, 0]], float)                   # the last one repeated
    knots = path_to_knots(vertices, 19, arms)
    assert knots.shape == (20, 6)
    for v in vertices:
        assert np.min(np.max(np.abs(knots - v), axis=1)) < 1e-12
    # The knots lie on the path's pieces: consecutive differences are parallel to one piece each.
    steps = np.diff(knots, axis=0)
    assert np.all(np.count_nonzero(np.abs(steps) > 1e-12, axis=1) == 1)
    assert len(path_to_knots(vertices, 2, arms)) == 3               # two pieces, one step each
    with pytest.raises(OmplError, match="2 pieces, more than the 1 steps"):
        path_to_knots(vertices, 1, arms)
    np.testing.assert_allclose(path_to_knots(vertices[:1], 4, arms), np.zeros((5, 6)))


def test_ompl_trajectory_is_timed_by_the_temporal_layer_through_the_cli(scenario, robot, capsys):
    assert plan.main(["--scenario", str(SCENARIO), "--solver", "ompl", "--segments", "3,4", "--json"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    for record in lines[:2]:
        assert record["solver"] == "ompl" and record["status"] == "success" and record["collision_free"]
        assert record["operational_time_s"] < record["fixed_step_time_s"]
        assert "tree states" in record["iterations_are"]
    assert lines[2]["total"]["success"]


def test_the_cli_says_when_the_ompl_module_is_missing(scenario, monkeypatch, capsys):
    def missing():
        raise OmplError("the OMPL baseline needs workcell._ompl, which is not built (test)")
    monkeypatch.setattr(ompl_baseline, "ompl_module", missing)
    assert plan.main(["--scenario", str(SCENARIO), "--solver", "ompl", "--segments", "1"]) == 2
    assert "not built" in capsys.readouterr().err


def _walled_segment(scenario, robot):
    """fig7_8's path 3 with a tall thin wall across the middle of the straight line: CFS from the
    straight reference finds its first QP infeasible."""
    problem = scenario.segment(robot, 2)
    tcp = robot.frame_pose(problem.reference[len(problem.reference) // 2])[:3, 3]
    T = np.eye(4)
    T[:3, 3] = [tcp[0], tcp[1], 0.3]
    wall = NamedObstacle("wall", "box", _core.Obstacle.box(T, np.array([0.02, 0.05, 0.3])))
    obstacles = (scenario.obstacles[0], wall)
    return TrajectoryProblem(robot, problem.x_start, problem.x_goal, problem.steps, problem.dt, obstacles,
                             scenario.weights, scenario.limits, scenario.d_min), obstacles


def test_cfs_steps_out_of_an_infeasible_linearisation_by_its_elastic_qp(scenario, robot):
    problem, obstacles = _walled_segment(scenario, robot)
    result = CfsTrajectoryPlanner(scenario.settings).solve(problem)
    assert result.history[0].elastic                    # the first QP was infeasible
    assert result.converged and not result.history[-1].elastic
    check = check_path(robot, obstacles, result.knots, scenario.limits)
    assert check.collision_free and check.min_distance_m >= scenario.d_min - 1e-3


def test_cfs_falls_back_on_an_ompl_reference_when_the_straight_one_fails(scenario, robot):
    problem, obstacles = _walled_segment(scenario, robot)
    settings = dataclasses.replace(scenario.settings, max_iterations=2)
    plain = CfsTrajectoryPlanner(settings).solve(problem)
    assert not plain.converged
    result = CfsWithFallback(settings).solve(problem)
    assert result.converged and result.reference == "ompl"
    assert "CFS from the straight reference failed" in result.message and "OMPL path" in result.message
    check = check_path(robot, obstacles, result.knots, scenario.limits)
    assert check.collision_free and check.within_limits
    assert result.cost == pytest.approx(problem.cost(result.knots[1:-1].ravel()))   # J with the straight x^r
    assert result.iterations > plain.iterations


def test_the_fallback_is_not_used_when_cfs_succeeds(scenario, robot):
    problem = scenario.segment(robot, 2)
    result = CfsWithFallback(scenario.settings).solve(problem)
    assert result.converged and result.reference == "straight" and result.message == ""
