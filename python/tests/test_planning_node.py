"""The planner process (workcell.planning.node) over a private LCM bus: a valid request gets a
trajectory that passes the independent dense check; every bad request gets an error result with a
reason, and the process still answers the next good one."""
import math
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import lcm
import numpy as np
import pytest

import workcell
from workcell import _core, obstacle_list_t, obstacle_t, plan_request_t, plan_result_t, pose_t
from workcell.planning.check import check_path
from workcell.planning.node import table_obstacle
from workcell.planning.problem import NamedObstacle, load_scenario

ROOT = Path(workcell.__file__).resolve().parents[2]
SCENARIO = ROOT / "python" / "workcell" / "planning" / "scenarios" / "fig7_8.yaml"
R = plan_result_t
ANSWER_TIMEOUT_S = 20.0


@pytest.fixture(scope="module")
def scenario(robot):
    return load_scenario(SCENARIO, robot)


@pytest.fixture(scope="module")
def url():
    return f"udpm://239.255.76.67:{random.randint(20000, 60000)}?ttl=0"


@pytest.fixture(scope="module")
def planner(url):
    """The planner process on the private bus; stopped (SIGTERM) after the module's tests."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    process = subprocess.Popen([sys.executable, "-m", "workcell.planning.node", "--lcm-url", url,
                                "--max-obstacle-age", "60"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = process.stdout.readline()
    assert "planner: listening" in line, line + process.stderr.read()
    yield process
    process.terminate()
    out, err = process.communicate(timeout=10)
    assert process.returncode == 0, err
    assert "answered" in out


class Client:
    """Publishes obstacles and requests, waits for the answer to a request."""

    def __init__(self, url):
        self.lc = lcm.LCM(url)
        self.results = {}
        self.lc.subscribe("PLAN_RESULT", self._on_result)
        self.seq = 1000

    def _on_result(self, channel, data):
        msg = workcell.lcmtypes.decode(data, plan_result_t)
        self.results[msg.request_seq] = msg

    def obstacles(self, entries, seq=1, frame="base_link"):
        msg = obstacle_list_t()
        msg.utime, msg.seq, msg.frame = int(time.time() * 1e6), seq, frame
        msg.obstacles = entries
        msg.num_obstacles = len(entries)
        self.lc.publish("OBSTACLES", msg.encode())

    def request(self, start, goal=None, waypoints=(), goal_pose=None, **fields):
        self.seq += 1
        msg = plan_request_t()
        msg.utime, msg.seq = int(time.time() * 1e6), self.seq
        msg.num_joints = len(start)
        msg.start_position = list(start)
        msg.start_velocity = [0.0] * len(start)
        msg.goal_type = plan_request_t.GOAL_POSE if goal_pose is not None else plan_request_t.GOAL_JOINT
        msg.goal_position = list(goal) if goal is not None else [0.0] * len(start)
        msg.goal_pose = goal_pose or _pose([0, 0, 0])
        msg.num_waypoints = len(waypoints)
        msg.waypoints = [list(w) for w in waypoints]
        msg.planner = ""
        for key, value in fields.items():
            setattr(msg, key, value)
        return msg

    def send(self, msg, raw=None):
        self.lc.publish("PLAN_REQUEST", raw if raw is not None else msg.encode())
        return msg.seq

    def answer(self, seq, timeout=ANSWER_TIMEOUT_S):
        deadline = time.monotonic() + timeout
        while seq not in self.results and time.monotonic() < deadline:
            self.lc.handle_timeout(100)
        assert seq in self.results, f"no PLAN_RESULT for request {seq} within {timeout} s"
        return self.results.pop(seq)

    def ask(self, msg):
        return self.answer(self.send(msg))


def _pose(position, quaternion=(1.0, 0.0, 0.0, 0.0)):
    p = pose_t()
    p.utime, p.position, p.orientation = 0, list(position), list(quaternion)
    return p


def obstacle(oid, shape, position, radius=0.0, half_length=0.0, half_extents=(0.0, 0.0, 0.0)):
    o = obstacle_t()
    o.utime, o.id, o.shape, o.pose = 0, oid, shape, _pose(position)
    o.radius, o.half_length, o.half_extents = radius, half_length, list(half_extents)
    return o


def fig7_8_obstacles():
    """The pink box and the black cylinder of fig7_8 as perception would publish them."""
    return [obstacle("pink_box", obstacle_t.SHAPE_BOX, [0.50, 0.25, 0.15], half_extents=[0.05, 0.05, 0.15]),
            obstacle("black_cylinder", obstacle_t.SHAPE_CYLINDER, [0.50, -0.25, 0.15], radius=0.05, half_length=0.15)]


@pytest.fixture(scope="module")
def client(planner, url):
    c = Client(url)
    c.obstacles(fig7_8_obstacles())
    time.sleep(0.2)
    return c


def assert_good_trajectory(result, scenario, robot, start, goal):
    assert result.status == R.STATUS_SUCCESS, result.message
    assert result.message == ""
    traj = result.trajectory
    assert traj.num_knots > 2 and traj.num_joints == 6 and traj.joint_names == robot.model.joint_names
    times = np.array(traj.time_from_start)
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    positions = np.array(traj.positions)
    np.testing.assert_allclose(positions[0], start, atol=1e-9)
    np.testing.assert_allclose(positions[-1], goal, atol=1e-9)
    np.testing.assert_allclose(np.array(traj.velocities)[[0, -1]], 0.0, atol=1e-9)
    # The independent check, here in the test, against the exact geometry and the table.
    check = check_path(robot, scenario.obstacles, positions, scenario.limits)
    assert check.collision_free and check.within_limits
    assert result.min_distance == pytest.approx(check.min_distance_m, abs=2e-3)
    assert result.planning_time > 0 and result.iterations >= 1
    # The trajectory keeps the velocity limits (the temporal layer's bounds).
    v = np.diff(positions, axis=0) / np.diff(times)[:, None]
    assert np.all(np.abs(v) <= scenario.limits.velocity * (1 + 1e-6))


def test_a_blocked_segment_is_planned_around_the_obstacle(client, scenario, robot):
    start, goal = scenario.waypoints[2], scenario.waypoints[3]          # fig7_8's path 3, through the pink box
    reference = check_path(robot, scenario.obstacles, np.array([start, goal]))
    assert not reference.collision_free
    result = client.ask(client.request(start, goal))
    assert_good_trajectory(result, scenario, robot, start, goal)


def test_waypoints_and_a_goal_pose(client, scenario, robot):
    start, via, goal = scenario.waypoints[1], scenario.waypoints[2], scenario.waypoints[3]
    T = robot.frame_pose(goal)
    w, x, y, z = _quaternion(T[:3, :3])
    result = client.ask(client.request(start, waypoints=[via], goal_pose=_pose(T[:3, 3], (w, x, y, z))))
    assert result.status == R.STATUS_SUCCESS, result.message
    positions = np.array(result.trajectory.positions)
    np.testing.assert_allclose(robot.frame_pose(positions[-1])[:3, 3], T[:3, 3], atol=1e-6)
    assert np.min(np.max(np.abs(positions - via), axis=1)) < 1e-9      # it passes (stops at) the waypoint
    assert check_path(robot, scenario.obstacles, positions, scenario.limits).collision_free


def test_a_duration_gives_equal_steps_of_that_length(client, scenario, robot):
    start, goal = scenario.waypoints[0], scenario.waypoints[1]
    result = client.ask(client.request(start, goal, duration=4.0, horizon_steps=20))
    assert result.status == R.STATUS_SUCCESS, result.message
    times = np.array(result.trajectory.time_from_start)
    assert len(times) == 21 and times[-1] == pytest.approx(4.0)
    np.testing.assert_allclose(np.diff(times), 0.2)


def _quaternion(Rm):
    w = math.sqrt(max(0.0, 1 + Rm[0, 0] + Rm[1, 1] + Rm[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + Rm[0, 0] - Rm[1, 1] - Rm[2, 2])) / 2, Rm[2, 1] - Rm[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - Rm[0, 0] + Rm[1, 1] - Rm[2, 2])) / 2, Rm[0, 2] - Rm[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - Rm[0, 0] - Rm[1, 1] + Rm[2, 2])) / 2, Rm[1, 0] - Rm[0, 1])
    return w, x, y, z


# Each bad request: (label, how to make it from a good (start, goal), status, words of the message).
def _in_collision_start(client, s):
    # The straight line's middle on path 3 is inside the pink box.
    middle = 0.5 * (s.waypoints[2] + s.waypoints[3])
    return client.request(middle, s.waypoints[3])


BAD_REQUESTS = [
    ("infeasible start", _in_collision_start, R.STATUS_IN_COLLISION, ["start", "capsule", "pink_box", "d_min"]),
    ("NaN in the goal", lambda c, s: c.request(s.waypoints[2], [0.1, float("nan"), 0, 0, -1.5, 0]),
     R.STATUS_BAD_REQUEST, ["goal_position", "not finite"]),
    ("NaN in d_min", lambda c, s: c.request(s.waypoints[2], s.waypoints[3], d_min=float("nan")),
     R.STATUS_BAD_REQUEST, ["d_min", "finite"]),
    ("empty waypoints", lambda c, s: c.request(s.waypoints[2], s.waypoints[2]),
     R.STATUS_BAD_REQUEST, ["empty path", "nothing to plan"]),
    ("no joints", lambda c, s: c.request([]), R.STATUS_BAD_REQUEST, ["num_joints 0"]),
    ("goal outside the limits", lambda c, s: c.request(s.waypoints[2], [0.0, 0.0, 0.0, 0.0, -1.5, 9.0]),
     R.STATUS_INFEASIBLE, ["goal_position", "joint_6", "limits"]),
    ("unreachable pose", lambda c, s: c.request(s.waypoints[2], goal_pose=_pose([2.0, 0.0, 0.3])),
     R.STATUS_INFEASIBLE, ["goal_pose", "not reachable"]),
    ("moving start", lambda c, s: c.request(s.waypoints[2], s.waypoints[3], start_velocity=[0.5, 0, 0, 0, 0, 0]),
     R.STATUS_BAD_REQUEST, ["start_velocity", "from rest"]),
    ("unknown goal type", lambda c, s: c.request(s.waypoints[2], s.waypoints[3], goal_type=7),
     R.STATUS_BAD_REQUEST, ["goal_type 7"]),
    ("unknown planner", lambda c, s: c.request(s.waypoints[2], s.waypoints[3], planner="rrt*"),
     R.STATUS_BAD_REQUEST, ["planner 'rrt*'", "cfs"]),
    ("duration too short", lambda c, s: c.request(s.waypoints[2], s.waypoints[3], duration=0.05),
     R.STATUS_INFEASIBLE, ["duration", "too short"]),
    ("no convergence in the time", lambda c, s: c.request(s.waypoints[2], s.waypoints[3], time_limit=1e-6),
     R.STATUS_TIMED_OUT, ["time limit"]),
]


@pytest.mark.parametrize("label,make,status,words", BAD_REQUESTS, ids=[b[0] for b in BAD_REQUESTS])
def test_a_bad_request_gets_an_error_result_and_the_next_good_one_is_planned(client, scenario, robot,
                                                                            label, make, status, words):
    result = client.ask(make(client, scenario))
    assert result.status == status, f"{label}: {result.status} {result.message!r}"
    for word in words:
        assert word in result.message, f"{label}: {result.message!r} lacks {word!r}"
    # Never a colliding trajectory: whatever is attached passes the dense check.
    if result.trajectory.num_knots:
        assert check_path(robot, scenario.obstacles, np.array(result.trajectory.positions)).collision_free
    good = client.ask(client.request(scenario.waypoints[3], scenario.waypoints[4]))
    assert_good_trajectory(good, scenario, robot, scenario.waypoints[3], scenario.waypoints[4])


def test_unknown_obstacle_shape_is_an_error_until_a_good_list_comes(client, scenario, robot):
    start, goal = scenario.waypoints[3], scenario.waypoints[4]
    client.obstacles(fig7_8_obstacles() + [obstacle("cone", 9, [0.3, 0.0, 0.1], radius=0.05)], seq=2)
    time.sleep(0.2)
    result = client.ask(client.request(start, goal))
    assert result.status == R.STATUS_BAD_REQUEST
    assert "unknown shape 9" in result.message and "'cone'" in result.message
    assert result.trajectory.num_knots == 0
    client.obstacles(fig7_8_obstacles() + [obstacle("ball", obstacle_t.SHAPE_SPHERE, [0.2, 0.0, 0.1], radius=-1.0)],
                     seq=3)
    time.sleep(0.2)
    result = client.ask(client.request(start, goal))
    assert result.status == R.STATUS_BAD_REQUEST and "'ball'" in result.message
    client.obstacles(fig7_8_obstacles(), seq=4, frame="camera")
    time.sleep(0.2)
    result = client.ask(client.request(start, goal))
    assert result.status == R.STATUS_BAD_REQUEST and "frame 'camera'" in result.message
    client.obstacles(fig7_8_obstacles(), seq=5)
    time.sleep(0.2)
    assert_good_trajectory(client.ask(client.request(start, goal)), scenario, robot, start, goal)


def test_new_obstacles_are_planned_around(client, scenario, robot):
    """A sphere the latest list adds in the way is avoided; the list replaces the previous one."""
    start, goal = scenario.waypoints[3], scenario.waypoints[4]
    middle_tcp = robot.frame_pose(0.5 * (start + goal))[:3, 3]
    ball = obstacle("ball", obstacle_t.SHAPE_SPHERE, list(middle_tcp), radius=0.04)
    client.obstacles([ball], seq=6)
    time.sleep(0.2)
    result = client.ask(client.request(start, goal))
    assert result.status == R.STATUS_SUCCESS, result.message
    here = (table_obstacle(), NamedObstacle("ball", "sphere", _core.Obstacle.sphere(middle_tcp, 0.04)))
    positions = np.array(result.trajectory.positions)
    assert check_path(robot, here, positions).collision_free
    assert not check_path(robot, here, np.array([start, goal])).collision_free
    client.obstacles(fig7_8_obstacles(), seq=7)
    time.sleep(0.2)


def test_a_malformed_packet_is_not_answered_and_the_node_goes_on(client, scenario, robot):
    good = client.request(scenario.waypoints[3], scenario.waypoints[4])
    client.send(good, raw=good.encode()[:-7])                # truncated: the node refuses it
    client.lc.publish("PLAN_REQUEST", b"\x00" * 5)                 # not a plan_request_t at all
    time.sleep(0.3)
    client.lc.handle_timeout(100)
    assert good.seq not in client.results
    assert_good_trajectory(client.ask(client.request(scenario.waypoints[3], scenario.waypoints[4])),
                           scenario, robot, scenario.waypoints[3], scenario.waypoints[4])


def test_help():
    out = subprocess.run([sys.executable, "-m", "workcell.planning.node", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--lcm-url" in out.stdout and "--defaults" in out.stdout
