"""The random-scenario suite (workcell.planning.random_scenarios, bench_planning --random): the
same seed gives the same scenarios, every scenario is feasible and a normal scenario file, a good
share of segments is blocked on the straight line, and the bench's random mode prints its table."""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import workcell
from workcell.geometry import rpy_matrix
from workcell.planning import random_scenarios as rs
from workcell.planning.ompl_baseline import plan_path
from workcell.planning.problem import PairSet, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def suite(robot):
    return rs.random_scenarios(8, 3, robot)


def test_the_same_seed_gives_the_same_scenarios_and_another_seed_others(robot, suite):
    again = rs.random_scenarios(8, 3, robot)
    assert [g.data for g in again] == [g.data for g in suite]
    assert [g.blocked for g in again] == [g.blocked for g in suite]
    other = rs.random_scenarios(3, 4, robot)
    assert all(o.data["start"] != g.data["start"] for o, g in zip(other, suite))
    # A scenario depends on (seed, index) only: made alone, it is the one of the list.
    assert rs.random_scenario(3, 5, robot).data == suite[5].data
    assert rs.random_scenarios(2, 3, robot, first=6)[1].data == suite[7].data


def lowest_point(o):
    """The lowest z of an obstacle dict (a cylinder's own body, not its enclosing capsule)."""
    z = o["position"][2]
    if o["type"] == "sphere":
        return z - o["radius"]
    if o["type"] == "cylinder":
        return z - o["half_length"]
    if o["type"] == "capsule":
        axis = rpy_matrix(*o["rpy"])[:, 2]
        return z - abs(axis[2]) * o["half_length"] - o["radius"]
    if o["type"] == "box":
        extent = np.abs(rpy_matrix(*o["rpy"])) @ np.array(o["half_extents"])
        return z - extent[2]
    return z


def test_every_scenario_is_feasible_and_a_scenario_file(robot, suite, tmp_path):
    for g in suite:
        s = g.scenario
        assert 3 <= s.num_segments <= 5 and s.segment_steps == (19,) * s.num_segments
        assert np.all(s.waypoints >= s.limits.lower) and np.all(s.waypoints <= s.limits.upper)
        d = PairSet(robot, s.obstacles).distances_many(s.waypoints)
        assert d.min() >= s.d_min, g.name
        table = s.obstacles[0]
        assert table.shape == "plane" and table.ignore_capsules == ("turret",)
        others = [o for o in g.data["obstacles"] if o["type"] != "plane"]
        assert others and {o["type"] for o in others} <= {"box", "cylinder", "sphere", "capsule"}
        assert all(lowest_point(o) >= -1e-6 for o in others), g.name
        parse_scenario(g.data, g.name, robot)              # the reader's checks, again
        # Written as YAML, the file reads back to the same scenario.
        path = tmp_path / f"{g.name}.yaml"
        path.write_text(rs.to_yaml(g.data))
        loaded = load_scenario(path, robot)
        np.testing.assert_array_equal(loaded.waypoints, s.waypoints)
        assert [o.name for o in loaded.obstacles] == [o.name for o in s.obstacles]
        assert loaded.d_min == s.d_min and loaded.segment_steps == s.segment_steps
    # Every segment has a collision-free path (the generator asked OMPL; ask again for one).
    assert plan_path(suite[0].scenario.segment(robot, 0), suite[0].scenario.settings, 1.0).solved


def test_a_good_share_of_segments_is_blocked_on_the_straight_line(robot, suite):
    blocked = [b for g in suite for b in g.blocked]
    assert 0.3 <= np.mean(blocked) <= 0.9, np.mean(blocked)
    assert rs.blocked_segments(suite[0].scenario, robot) == suite[0].blocked
    # Without blocking obstacles and clutter, hardly anything blocks.
    free = rs.GeneratorSettings(block_probability=0.0, clutter=(0, 0))
    lines = [b for g in rs.random_scenarios(4, 3, robot, free) for b in g.blocked]
    assert np.mean(lines) < np.mean(blocked)


def test_bad_arguments_are_refused_naming_them(robot):
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        rs.random_scenario(-1, 0, robot)
    with pytest.raises(ValueError, match="index must be a non-negative integer"):
        rs.random_scenario(1, 1.5, robot)
    with pytest.raises(ValueError, match="count must be a non-negative integer"):
        rs.random_scenarios(-2, 1, robot)


def test_the_bench_random_mode_prints_its_table(robot, tmp_path):
    env = dict(os.environ, WORKCELL_BUILD_DIR=workcell.BUILD_DIR, OPENBLAS_NUM_THREADS="1")
    rows_file = tmp_path / "rows.json"
    done = subprocess.run([sys.executable, str(ROOT / "bench" / "bench_planning.py"), "--random", "3", "--seed", "2",
                           "--sqp-subset", "3", "--ompl-subset", "2", "--json", str(rows_file),
                           "--failing-dir", str(tmp_path / "failing")],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    out = done.stdout
    assert "Random suite: 3 scenarios of seed 2" in out and "blocked on the straight joint-space line" in out
    header = next(line for line in out.splitlines() if line.strip().startswith("solver |"))
    for column in ("ms p50", "p95", "max", "it p50", "success", "where SQP succeeds", "cost/SQP med",
                   "clear-dmin mm min", "< -1mm"):
        assert column in header
    lines = {line.split("|")[0].strip(): line for line in out.splitlines() if "|" in line}
    assert {"CFS", "SQP scipy", "OMPL"} <= set(lines)
    data = json.loads(rows_file.read_text())
    generated = rs.random_scenarios(3, 2, robot)
    segments = sum(g.scenario.num_segments for g in generated)
    solvers = [r["solver"] for r in data["rows"]]
    assert solvers.count("cfs") == segments                           # every segment by CFS
    assert solvers.count("sqp") == generated[0].scenario.num_segments  # scenario 0 only
    assert solvers.count("ompl") == segments - generated[1].scenario.num_segments  # scenarios 0 and 2
    cfs = data["summary"]["cfs"]
    assert cfs["segments"] == segments and 0 <= cfs["success"] <= segments
    assert all(math.isfinite(r["clearance_m"]) for r in data["rows"])
    for path in data["failing_files"]:                                # replayable scenario files
        load_scenario(path, robot)
