"""The closed loop in lockstep (thesis 7.4, Fig. 7.10): the emulated Kinect sees the pink box and
the black cylinder -> perception publishes OBSTACLES -> the planner plans each segment of fig7_8 ->
the executor hands the trajectories to rt_controller -> the emulated robot passes every waypoint
without touching anything. launch/planning.yaml runs sim_bridge (kinect_obstacles, lockstep paced
at real time), rt_controller, perception and the planner on a private LCM URL; the executor
(workcell.cli.execute, the loop of workcell.trials.planning) runs as a separate process, as a user would run it."""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import lcm
import numpy as np
import pytest

import workcell
from workcell.bus import private_url
from workcell import _core, paths
from workcell.planning.node import table_obstacle
from workcell.planning.problem import PairSet, load_scenario

ROOT = paths.ROOT
SCENARIO = ROOT / "python" / "workcell" / "planning" / "scenarios" / "fig7_8.yaml"
SCENE = ROOT / "sim_bridge" / "scenes" / "kinect_obstacles.yaml"
ENV = dict(os.environ, WORKCELL_BUILD_DIR=workcell.BUILD_DIR, PYTHONUNBUFFERED="1")
BLOCKED = (3, 4)
pytestmark = pytest.mark.skipif(
    not all(paths.binary_path(p).exists() for p in ("sim_bridge", "rt_controller")), reason="not built")


@pytest.fixture(scope="module")
def robot():
    return _core.Robot()


@pytest.fixture(scope="module")
def cell():
    """launch/planning.yaml in lockstep at real-time pace on a private URL; stopped with SIGINT."""
    url = private_url()
    out = tempfile.TemporaryFile(mode="w+")   # a file, not a pipe: a chatty launch must never block
    launch = subprocess.Popen([sys.executable, "-m", "workcell.launch", str(ROOT / "launch" / "planning.yaml"),
                               "--lcm-url", url, "--set", "mode=lockstep", "--set", "max_speed=1", "--timeout", "85"],
                              stdout=out, stderr=subprocess.STDOUT, text=True, env=ENV)
    yield url, launch
    if launch.poll() is None:
        launch.send_signal(signal.SIGINT)
    code = launch.wait(timeout=30)
    out.seek(0)
    text = out.read()
    assert code == 0, text[-3000:]
    assert "perception stopped (code 0), planner stopped (code 0)" in text, text[-3000:]


def execute(url, scenario, tmp_path, name, *extra):
    """Run the executor on the cell; (exit code, report dict, stdout+stderr)."""
    report = tmp_path / f"{name}.json"
    proc = subprocess.run([sys.executable, "-m", "workcell.cli.execute", "--scenario", str(scenario),
                           "--scene", str(SCENE), "--lcm-url", url, "--report", str(report), "--json", *extra],
                          capture_output=True, text=True, env=ENV, timeout=80)
    assert report.exists(), proc.stdout + proc.stderr
    return proc.returncode, json.loads(report.read_text()), proc.stdout + proc.stderr


def file_obstacle_clearance(robot, knots):
    """Smallest distance of the knots to the scenario FILE's obstacles (the planner's table included)."""
    scenario = load_scenario(SCENARIO, robot)
    named = (table_obstacle(),) + tuple(o for o in scenario.obstacles if o.shape != "plane")
    return float(PairSet(robot, named).distances_many(np.asarray(knots)).min())


def test_fig7_8_closed_loop_then_an_error_result_stops_the_run(cell, robot, tmp_path):
    url, launch = cell
    code, report, output = execute(url, SCENARIO, tmp_path, "fig7_8")
    assert code == 0, output
    assert report["error"] is None

    # Perception found both obstacles where the scene has them (centre and size within 1 cm).
    matches = {m["object"]: m for m in report["perception"]["matches"]}
    assert set(matches) == {"pink_obstacle", "black_obstacle"}, matches
    assert matches["pink_obstacle"]["shape"] == "box" and matches["black_obstacle"]["shape"] == "cylinder"
    assert all(m["centre_error_m"] < 0.01 and m["size_error_m"] < 0.01 for m in matches.values()), matches

    segments = report["segments"]
    assert [s["segment"] for s in segments] == [1, 2, 3, 4, 5]
    for s in segments:
        where = f"segment {s['segment']}: {s}"
        assert s["planner_status"] == "SUCCESS" and s["status"] == "executed", where
        assert s["reached"] and s["tcp_error_m"] < 2e-3 and s["joint_error_rad"] < 2e-3, where
        # No contact: the executed joint positions (every CONTROLLER_STATUS) against the scene's
        # true box, cylinder and table stay apart, also between the samples. sim_bridge does not
        # publish its contacts; a contact would also push the arm off its reference.
        assert s["certified_clearance_m"] > 0, where
        assert set(s["clearance_by_object"]) >= {"table", "pink_obstacle", "black_obstacle"}, where
        assert s["tracking_error_rad"] < 5e-3, where
    # The blocked paths (their straight reference runs 6 cm deep into the obstacle) really needed
    # the planner: CFS iterated, and the tool passed the obstacle in its way within 6 cm.
    for number, obstacle in zip(BLOCKED, ("pink_obstacle", "black_obstacle")):
        s = segments[number - 1]
        assert s["iterations"] > 1, s
        passed = s["clearance_by_object"][obstacle]
        assert passed["capsule"] == "tool" and passed["min_m"] < 0.06, passed

    # The planner used the perceived obstacles, not the file's: on the blocked paths its distance
    # constraint binds at d_min (3 cm) to the perceived, inflated obstacles (the planner's own dense
    # check says so, on the obstacles it planned with: the test's copy of the perceived list may be
    # a later estimate, the arm occluding part of a box), which is 2 cm (perception's inflation)
    # more from the obstacles of the scenario file.
    for number in BLOCKED:
        s = segments[number - 1]
        assert abs(s["planner_min_distance_m"] - 0.03) < 0.002, s
        assert s["knot_clearance_perceived_m"] > 0.03 - 0.006, s
        excess = file_obstacle_clearance(robot, s["trajectory"]["positions"]) - s["knot_clearance_perceived_m"]
        assert 0.012 < excess < 0.025, excess
    assert report["total"]["success"] and report["total"]["reached"] == 5

    # A scenario file WITHOUT obstacles whose waypoint is inside the pink box: the planner refuses
    # it (IN_COLLISION, from perception's list), the executor stops and executes nothing. It
    # starts at fig7_8's waypoint 4, so the executor first moves there from waypoint 5.
    start = load_scenario(SCENARIO, robot).waypoints[4]
    bad = tmp_path / "into_the_box.yaml"
    bad.write_text(f"""name: into_the_box
start: {[round(float(x), 6) for x in start]}
waypoints:
  - {{position: [0.50, 0.25, 0.20], rpy: [0.0, 3.141592654, 0.0]}}
horizon: 19
dt: 0.158
d_min: 0.03
obstacles: []
weights: {{w1: 1.0, w2: 0.001, w3: 1.0, w4: 0.001}}
limits: {{acceleration: [5.0, 5.0, 6.0, 8.0, 8.0, 10.0]}}
""")
    code, report, output = execute(url, bad, tmp_path, "into_the_box")
    assert code == 1, output
    assert report["move_to_start"] is not None and report["move_to_start"]["joint_error_rad"] < 2e-3
    (s,) = report["segments"]
    assert s["status"] == "planner error" and s["planner_status"] == "IN_COLLISION", s
    assert "pink" in s["message"], s["message"]
    assert "trajectory" not in s and "tracking_error_rad" not in s
    assert "nothing executed" in output
    # and the robot stays at the start.
    q = controller_position(url)
    assert np.max(np.abs(q - start)) < 2e-3, q - start
    assert launch.poll() is None, "the cell stopped during the run"


def controller_position(url, timeout_s=10.0):
    """The joint position in the next CONTROLLER_STATUS."""
    bus = lcm.LCM(url)
    statuses = []
    sub = bus.subscribe("CONTROLLER_STATUS", lambda _, data: statuses.append(
        workcell.lcmtypes.decode(data, workcell.controller_status_t)))
    deadline = time.monotonic() + timeout_s
    while not statuses and time.monotonic() < deadline:
        bus.handle_timeout(50)
    bus.unsubscribe(sub)
    assert statuses, "no CONTROLLER_STATUS"
    return np.array(statuses[-1].joint_position)


def test_the_total_of_a_run_cut_short_is_no_success():
    from workcell.trials.planning import report_total
    segment = {"status": "executed", "planner_status": "SUCCESS", "reached": True, "min_clearance_m": 0.05,
               "certified_clearance_m": 0.04, "tracking_error_rad": 0.002,
               "clearance_by_object": {"box": {"min_m": 0.05, "bound_m": 0.04}}}
    start = {"min_clearance_m": 0.03, "certified_clearance_m": 0.02}
    report = {"segments": [segment], "move_to_start": start}
    total = report_total(report, 1)
    assert total["success"] and total["executed"] == total["reached"] == 1
    assert (total["min_clearance_m"], total["certified_clearance_m"]) == (0.03, 0.02)   # the start's move counts
    assert total["clearance_by_object"] == {"box": {"min_m": 0.05, "bound_m": 0.04}}
    assert not report_total(report, 2)["success"]                  # a segment of two never ran
    assert not report_total({"segments": [dict(segment, reached=False)]}, 1)["success"]
    assert not report_total({"segments": [dict(segment, certified_clearance_m=0.0)]}, 1)["success"]  # contact
    empty = report_total({"segments": []}, 3)
    assert not empty["success"] and empty["executed"] == 0 and empty["max_tracking_error_rad"] == 0.0
