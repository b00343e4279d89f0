"""Tests of the chapter-7 planner: CFS trajectory planning and temporal optimisation, the SQP
baselines on the same problems, the independent collision check, scenario validation and the CLI."""
import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from workcell import _core, planning
from workcell.cli import plan
from workcell.planning import sqp
from workcell.planning.planner import plan_scenario
from workcell.planning.cfs import CfsTrajectoryPlanner
from workcell.planning.check import check_path, lever_arms
from workcell.planning.problem import NamedObstacle, ScenarioError, load_scenario
from workcell.planning.temporal import CfsTemporalOptimizer, TemporalProblem

SCENARIO = Path(planning.__file__).parent / "scenarios" / "fig7_8.yaml"
BLOCKED = (2, 3)        # 0-based: paths 3 and 4
FREE = (0, 1, 4)


@pytest.fixture(scope="module")
def scenario(robot):
    return load_scenario(SCENARIO, robot)


@pytest.fixture(scope="module")
def cfs_plans(scenario, robot):
    return plan_scenario(scenario, robot, "cfs")


# ---------------------------------------------------------------------------------------------
# The shipped scenario and CFS
# ---------------------------------------------------------------------------------------------

def test_shipped_scenario_has_the_structure_of_fig_7_8(scenario, robot):
    assert scenario.num_segments == 5
    assert sum(scenario.segment_steps) == 95
    for i in range(5):
        reference = scenario.segment(robot, i).reference
        check = check_path(robot, scenario.obstacles, reference, scenario.limits)
        assert check.collision_free == (i in FREE), f"path {i + 1}: reference min distance {check.min_distance_m}"


def test_cfs_converges_on_the_shipped_scenario_and_every_segment_is_collision_free(cfs_plans, scenario):
    assert [p.status for p in cfs_plans] == ["success"] * 5
    for p in cfs_plans:
        assert p.trajectory.converged and p.check.collision_free and p.check.within_limits
        assert p.trajectory.min_distance_m >= scenario.d_min - scenario.settings.violation_tolerance
        np.testing.assert_allclose(p.trajectory.knots[[0, -1]], scenario.waypoints[[p.segment - 1, p.segment]])
    for i in BLOCKED:
        assert cfs_plans[i].trajectory.iterations > 1      # the blocked paths needed CFS iterations


@pytest.mark.parametrize("qp_solver", ["banded", "osqp"])
def test_cfs_iterates_stay_feasible_after_the_first(scenario, robot, qp_solver):
    # The thesis's knots-only problem: after the first iterate every knot keeps d_min (its
    # between-knot counterpart: test_cfs_clearance.py).
    d_min = scenario.d_min
    settings = dataclasses.replace(scenario.settings, between_knots=False, qp_solver=qp_solver)
    for i in BLOCKED:
        problem = scenario.segment(robot, i)
        assert problem.min_distance(problem.initial_guess()) < 0      # the reference collides
        result = CfsTrajectoryPlanner(settings).solve(problem)
        assert result.converged and len(result.history) >= 2
        for k, it in enumerate(result.history):
            # The QP keeps its linearised constraints (OSQP to its tolerance, ~10 um).
            assert it.linearised_residual_m >= -1e-4, f"iteration {k + 1} broke its linearised constraints"
            if k >= 1:
                assert it.min_distance_m >= d_min - 1e-3, f"iteration {k + 1}: exact distance {it.min_distance_m}"


def test_cfs_reports_when_it_does_not_converge(scenario, robot):
    settings = dataclasses.replace(scenario.settings, max_iterations=1)
    result = CfsTrajectoryPlanner(settings).solve(scenario.segment(robot, 2))
    assert not result.converged
    assert "not converged" in result.message
    # The planner then plans again with OMPL's path as the reference (test_ompl.py), and says why.
    limited = dataclasses.replace(scenario, settings=settings)
    p = plan_scenario(limited, robot, "cfs", temporal=False, segments=[2])[0]
    assert p.trajectory.reference == "ompl" and "not converged in 1 iterations" in p.trajectory.message


def test_cost_gradient_and_linear_rows_of_the_trajectory_problem(scenario, robot, rng):
    problem = scenario.segment(robot, 2)
    z = problem.initial_guess() + 0.01 * rng.standard_normal(problem.num_vars)
    h, e = 1e-6, np.zeros(problem.num_vars)
    e[7] = h
    fd = (problem.cost(z + e) - problem.cost(z - e)) / (2 * h)
    assert fd == pytest.approx(problem.cost_gradient(z)[7], rel=1e-5, abs=1e-8)
    # The acceleration rows are the second differences of the knots (ends from rest).
    knots, dt = problem.knots(z), problem.dt
    u = problem.accelerations(z)
    np.testing.assert_allclose(u[5], (knots[6] - 2 * knots[5] + knots[4]) / dt**2)
    np.testing.assert_allclose(u[0], 2 * (knots[1] - knots[0]) / dt**2)


# ---------------------------------------------------------------------------------------------
# Baselines
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("baseline", [sqp.scipy_trajectory, sqp.nlopt_trajectory])
def test_sqp_and_cfs_agree_on_a_collision_free_segment(scenario, robot, baseline):
    problem = scenario.segment(robot, 0)
    cfs = CfsTrajectoryPlanner(scenario.settings).solve(problem)
    base = baseline(problem, scenario.settings)
    assert cfs.converged and base.converged
    assert base.cost == pytest.approx(cfs.cost, rel=0.02)
    assert np.max(np.abs(base.knots - cfs.knots)) < 1e-3


def test_sqp_temporal_matches_cfs_temporal(cfs_plans, scenario):
    knots = cfs_plans[0].trajectory.knots
    problem = TemporalProblem(knots, scenario.limits, scenario.weights, scenario.settings.min_step_s)
    tau0 = np.full(problem.steps, scenario.dt)
    cfs = CfsTemporalOptimizer(scenario.settings).solve(problem, tau0)
    base = sqp.scipy_temporal(problem, tau0, scenario.settings)
    assert cfs.converged and base.converged
    assert base.cost == pytest.approx(cfs.cost, rel=0.02)


# ---------------------------------------------------------------------------------------------
# Temporal optimisation
# ---------------------------------------------------------------------------------------------

def test_temporal_optimisation_shortens_the_time_within_the_limits(cfs_plans, scenario):
    limits = scenario.limits
    for p in cfs_plans:
        timed = p.timed
        assert timed.converged
        assert timed.operational_time_s < 0.8 * p.fixed_step_time_s
        # Velocities and accelerations recomputed here from the knots and times, not by the solver.
        tau = np.diff(timed.times)
        v = np.diff(timed.knots, axis=0) / tau[:, None]
        v_ext = np.vstack([np.zeros(6), v, np.zeros(6)])
        span = 0.5 * (np.r_[0.0, tau] + np.r_[tau, 0.0])
        a = np.diff(v_ext, axis=0) / span[:, None]
        assert np.all(np.abs(v) <= limits.velocity * (1 + 1e-6))
        assert np.all(np.abs(a) <= limits.acceleration * (1 + 1e-6))
        assert np.max(np.abs(a) / limits.acceleration) > 0.5    # the limits are what bounds the time
        # Every temporal iterate met the acceleration bounds (convex feasible set, Case 2).
        assert all(violation <= 1e-6 for _, violation, _ in timed.history)
    total_before = sum(p.fixed_step_time_s for p in cfs_plans)
    total_after = sum(p.operational_time_s for p in cfs_plans)
    assert total_after < 0.45 * total_before


def test_temporal_jacobian_matches_finite_differences(cfs_plans, scenario, rng):
    problem = TemporalProblem(cfs_plans[2].trajectory.knots, scenario.limits, scenario.weights)
    tau = rng.uniform(0.05, 0.2, problem.steps)
    _, J = problem.jacobian_dense(tau)
    h = 1e-7
    for i in (0, 7, problem.steps - 1):
        e = np.zeros(problem.steps)
        e[i] = h
        fd = (problem.accelerations(tau + e) - problem.accelerations(tau - e)).ravel() / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-5, atol=1e-4)
    e = np.zeros(problem.steps)
    e[3] = h
    fd = (problem.cost(tau + e) - problem.cost(tau - e)) / (2 * h)
    assert fd == pytest.approx(problem.cost_gradient(tau)[3], rel=1e-5)


# ---------------------------------------------------------------------------------------------
# The independent check
# ---------------------------------------------------------------------------------------------

def test_check_finds_a_collision_between_two_clear_knots(robot):
    a = np.array([0.5, 0.3, 0.0, 0.0, -1.2, 0.0])
    b = np.array([-0.5, 0.3, 0.0, 0.0, -1.2, 0.0])
    tcp_middle = robot.frame_pose(np.array([0.0, 0.3, 0.0, 0.0, -1.2, 0.0]))[:3, 3]
    sphere = NamedObstacle("ball", "sphere", _core.Obstacle.sphere(tcp_middle, 0.05))
    knots_only = [min(d.distance for d in robot.distances(q, [sphere.obstacle])) for q in (a, b)]
    assert min(knots_only) > 0.05
    result = check_path(robot, [sphere], np.array([a, b]))
    assert not result.collision_free and result.min_distance_m < 0
    assert result.samples > 10 and result.worst_pair.endswith("/ball")


def test_lever_arms_bound_the_motion_of_the_capsules(robot, rng):
    arms = lever_arms(robot)
    assert np.all(arms > 0) and np.all(np.diff(arms) <= 1e-12)   # later joints move less
    q = rng.uniform(-1, 1, 6)
    dq = np.zeros(6)
    dq[1] = 1e-3
    for pose_a, pose_b, capsule in zip(robot.link_poses(q)[1:], robot.link_poses(q + dq)[1:], robot.model.capsules):
        for point in (capsule.a, capsule.b):
            moved = np.linalg.norm(pose_b[:3, :3] @ point + pose_b[:3, 3] - pose_a[:3, :3] @ point - pose_a[:3, 3])
            assert moved <= arms[1] * 1e-3 + 1e-12


# ---------------------------------------------------------------------------------------------
# Scenario validation
# ---------------------------------------------------------------------------------------------

def _write(tmp_path, data, name="s.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False) if not isinstance(data, str) else data)
    return path


def _small_scenario():
    """Two short collision-free segments around a sphere, cheap to plan."""
    return {
        "name": "small",
        "start": [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0],
        "waypoints": [[0.3, 0.1, 0.0, 0.0, -1.4, 0.0], [0.5, 0.0, -0.1, 0.0, -1.5, 0.2]],
        "horizon": 20,
        "dt": 0.1,
        "d_min": 0.02,
        "obstacles": [
            {"name": "table", "type": "plane", "position": [0, 0, 0], "ignore_capsules": ["turret"]},
            {"name": "ball", "type": "sphere", "position": [0.6, -0.4, 0.2], "radius": 0.05},
        ],
        "weights": {"w1": 1.0, "w2": 0.001, "w3": 1.0, "w4": 0.001},
        "limits": {"acceleration": [5, 5, 6, 8, 8, 10]},
    }


def _modified(change):
    data = _small_scenario()
    change(data)
    return data


INVALID = [
    ("missing key", lambda d: d.pop("dt"), ["field 'dt': missing"]),
    ("NaN", lambda d: d["start"].__setitem__(2, float("nan")), ["field 'start[2]': must be a finite number"]),
    ("NaN in a weight", lambda d: d["weights"].__setitem__("w2", float("nan")), ["field 'weights.w2': must be finite"]),
    ("unknown obstacle type", lambda d: d["obstacles"][1].__setitem__("type", "cone"),
     ["obstacles[1].type", "unknown obstacle type 'cone'", "sphere"]),
    ("empty waypoints", lambda d: d.__setitem__("waypoints", []), ["waypoints", "non-empty list"]),
    ("start in collision", lambda d: d["obstacles"].append(
        {"name": "post", "type": "capsule", "position": [0.47, 0.0, 0.6], "radius": 0.03, "half_length": 0.1}),
     ["start", "in collision", "capsule 'tool'", "obstacle 'post'"]),
    ("waypoint in collision", lambda d: d["obstacles"].append(
        {"name": "box", "type": "box", "position": [0.41, 0.22, 0.52], "half_extents": [0.02, 0.02, 0.02]}),
     ["waypoints[1]", "in collision", "'box'"]),
    ("short joint vector", lambda d: d["waypoints"].__setitem__(0, [0.1, 0.2]),
     ["field 'waypoints[0]': must be a list of 6 numbers, got 2 entries"]),
    ("joint outside its limits", lambda d: d["waypoints"][0].__setitem__(0, 3.1), ["waypoints[0]", "joint_1", "limits"]),
    ("unreachable pose", lambda d: d["waypoints"].__setitem__(0, {"position": [2.0, 0.0, 0.3], "rpy": [0, 3.14159, 0]}),
     ["waypoints[0]", "not reachable"]),
    ("unknown key", lambda d: d.__setitem__("wieghts", {}), ["field 'wieghts': unknown field"]),
    ("misspelt solver setting", lambda d: d.__setitem__("solver", {"max_iteratons": 5}),
     ["field 'solver.max_iteratons': unknown field"]),
    ("misspelt obstacle field", lambda d: d["obstacles"][0].__setitem__("ignore_capsule", ["turret"]),
     ["field 'obstacles[0].ignore_capsule': unknown field"]),
    ("misspelt pose field", lambda d: d["waypoints"].__setitem__(0, {"position": [0.5, 0.0, 0.5], "rpyy": [0, 3.1, 0]}),
     ["field 'waypoints[0].rpyy': unknown field"]),
    ("unknown capsule", lambda d: d["obstacles"][0].__setitem__("ignore_capsules", ["base"]),
     ["obstacles[0].ignore_capsules[0]", "no robot capsule 'base'"]),
    ("negative radius", lambda d: d["obstacles"][1].__setitem__("radius", -0.1),
     ["field 'obstacles[1].radius': must be positive"]),
    ("missing obstacle size", lambda d: d["obstacles"][1].pop("radius"), ["field 'obstacles[1].radius': missing"]),
    ("horizon too short", lambda d: d.__setitem__("horizon", 3), ["field 'horizon': must be >= 4"]),
    ("text for a number", lambda d: d.__setitem__("d_min", "3 cm"), ["field 'd_min': must be a number"]),
]


@pytest.mark.parametrize("label,change,expected", INVALID, ids=[case[0] for case in INVALID])
def test_invalid_scenarios_name_the_problem(tmp_path, robot, label, change, expected):
    path = _write(tmp_path, _modified(change))
    with pytest.raises(ScenarioError) as error:
        load_scenario(path, robot)
    message = str(error.value)
    assert re.match(re.escape(str(path)) + r":\d+: field '", message), message
    for part in expected:
        assert part in message, f"{label}: {message!r} lacks {part!r}"


def test_yaml_errors_name_the_line(tmp_path, robot):
    path = _write(tmp_path, "start: [0, 0, 0, 0, 0, 0]\nwaypoints: [[0, 0\n")
    with pytest.raises(ScenarioError, match=r"s\.yaml:\d+: malformed YAML"):
        load_scenario(path, robot)
    path = _write(tmp_path, "dt: 0.1\ndt: 0.2\n", "twice.yaml")
    with pytest.raises(ScenarioError, match="repeated key 'dt'"):
        load_scenario(path, robot)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "absent.yaml", robot)


def test_a_valid_small_scenario_loads_with_its_defaults(tmp_path, robot):
    scenario = load_scenario(_write(tmp_path, _small_scenario()), robot)
    assert scenario.segment_steps == (10, 10)
    np.testing.assert_allclose(scenario.limits.velocity, robot.model.velocity_limits)
    assert scenario.obstacles[0].ignore_capsules == ("turret",)
    assert scenario.settings.max_iterations == 30


# ---------------------------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------------------------

REQUIRED_FIELDS = ("segment", "solver", "computation_s", "iterations", "converged", "min_distance_m", "cost",
                   "operational_time_s")


def test_cli_prints_one_json_object_per_segment_and_a_total(tmp_path, capsys):
    path = _write(tmp_path, _small_scenario())
    assert plan.main(["--scenario", str(path), "--json", "--knots"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(lines) == 3
    for i, record in enumerate(lines[:2]):
        assert all(key in record for key in REQUIRED_FIELDS)
        assert record["segment"] == i + 1 and record["solver"] == "cfs" and record["status"] == "success"
        assert record["operational_time_s"] < record["fixed_step_time_s"]
        assert len(record["knots_rad"]) == 11 and len(record["times_s"]) == 11
    total = lines[2]["total"]
    assert total["segments"] == 2 and total["success"]
    assert total["operational_time_s"] == pytest.approx(sum(r["operational_time_s"] for r in lines[:2]))


def test_cli_without_temporal_keeps_the_time_step(tmp_path, capsys):
    path = _write(tmp_path, _small_scenario())
    assert plan.main(["--scenario", str(path), "--json", "--no-temporal", "--solver", "sqp", "--segments", "2"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert lines[0]["segment"] == 2 and lines[0]["solver"] == "sqp" and lines[0]["temporal"] is None
    assert lines[0]["operational_time_s"] == pytest.approx(1.0)


def test_cli_table_output(tmp_path, capsys):
    assert plan.main(["--scenario", str(_write(tmp_path, _small_scenario()))]) == 0
    out = capsys.readouterr().out
    assert "compute ms" in out and "all segments planned" in out


@pytest.mark.parametrize("argv,expected", [
    (["--segments", "7"], "no segment 7"),
])
def test_cli_refusals(tmp_path, capsys, argv, expected):
    path = _write(tmp_path, _small_scenario())
    assert plan.main(["--scenario", str(path)] + argv) == 2
    assert expected in capsys.readouterr().err


def test_cli_bad_scenario_is_a_message_not_a_traceback(tmp_path, capsys):
    path = _write(tmp_path, _modified(lambda d: d["obstacles"][1].__setitem__("type", "cone")))
    assert plan.main(["--scenario", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    assert "unknown obstacle type 'cone'" in captured.err and "Traceback" not in captured.err
    assert captured.out == ""


def test_cli_help(capsys):
    with pytest.raises(SystemExit) as done:
        plan.parse_args(["--help"])
    assert done.value.code == 0
    assert "--no-temporal" in capsys.readouterr().out
