"""The planner process serving two arms (`--robots left,right`) over an in-memory LCM bus: a
request for each arm is planned against the other's latest plan (aligned by utime) or its
position from its status, with the bases from FRAMES; what is missing, stale or malformed on the
bus gets a refusal that names it, and the node goes on answering. The node's clock is the bus's
SIM_CLOCK, so ages are the test's to set."""
from pathlib import Path

import lcm
import numpy as np
import pytest

import workcell
from workcell import controller_status_t, lcmtypes, obstacle_list_t, plan_request_t, plan_result_t, pose_t, \
    sim_clock_t
from workcell.frames import frame_list
from workcell.node import Node
from workcell.planning import dual
from workcell.planning.check import check_path
from workcell.planning.moving import standing_obstacles
from workcell.planning.node import MotionPlanner, PlannerDefaults, PlannerNode, robot_names, table_obstacle
from workcell.planning.problem import load_scenario

SCENARIO = Path(workcell.__file__).resolve().parent / "planning" / "scenarios" / "fig7_8.yaml"
R = plan_result_t
LEAD_S = 0.5
T0 = 1_000_000_000          # µs: the bus's time at the start


class Cell:
    """The planner node and a client on one memq:// bus; time moves only when the test says."""

    def __init__(self, robot, robots=("left", "right")):
        self.lc = lcm.LCM("memq://")
        self.node = Node("planner", lcm_instance=self.lc, handle_signals=False)
        defaults = PlannerDefaults.from_scenario(load_scenario(SCENARIO, robot))
        self.server = PlannerNode(self.node, MotionPlanner(robot, defaults, 0.005), allow_no_obstacles=True,
                                  robots=robots, max_status_age_s=1.0, max_frames_age_s=3.0, start_lead_s=LEAD_S)
        self.results = {}
        self.lc.subscribe("PLAN_RESULT", self._on_result)
        self.utime, self.seq = T0, 0
        self.tick(0)

    def _on_result(self, channel, data):
        msg = lcmtypes.decode(data, plan_result_t)
        self.results[msg.request_seq] = msg

    def pump(self):
        for _ in range(3):
            self.node.spin_once(0.0)
        self.server.serve_pending()
        for _ in range(3):
            self.lc.handle_timeout(0)

    def tick(self, seconds):
        self.utime += int(seconds * 1e6)
        msg = sim_clock_t()
        msg.utime, msg.seq, msg.mode = self.utime, self.utime // 1000, sim_clock_t.MODE_LOCKSTEP
        self.lc.publish("SIM_CLOCK", msg.encode())
        self.pump()

    def frames(self, transforms=None):
        self.lc.publish("FRAMES", frame_list(transforms or [("world", "left_base_link", dual.LEFT_BASE),
                                                            ("world", "right_base_link", dual.RIGHT_BASE)],
                                             "test", self.utime).encode())
        self.pump()

    def status(self, robot, q, num_joints=6):
        s = controller_status_t()
        s.utime, s.seq, s.num_joints = self.utime, self.utime // 1000, num_joints
        q = list(q)[:num_joints] + [0.0] * max(0, num_joints - len(q))
        s.joint_position, s.joint_velocity, s.joint_reference, s.joint_torque = q, [0.0] * num_joints, q, \
            [0.0] * num_joints
        s.tcp_pose = pose_t()
        s.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
        self.lc.publish(robot.upper() + "_CONTROLLER_STATUS", s.encode())
        self.pump()

    def obstacles(self, frame):
        msg = obstacle_list_t()
        msg.utime, msg.seq, msg.frame, msg.num_obstacles, msg.obstacles = self.utime, 1, frame, 0, []
        self.lc.publish("OBSTACLES", msg.encode())
        self.pump()

    def ask(self, robot, start, goal, **fields):
        self.seq += 1
        msg = plan_request_t()
        msg.utime, msg.seq, msg.robot = self.utime, self.seq, robot
        msg.num_joints = len(start)
        msg.start_position, msg.start_velocity = list(start), [0.0] * len(start)
        msg.goal_type, msg.goal_position = plan_request_t.GOAL_JOINT, list(goal)
        msg.goal_pose = pose_t()
        msg.goal_pose.orientation = [1.0, 0.0, 0.0, 0.0]
        msg.num_waypoints, msg.waypoints, msg.planner = 0, [], ""
        for key, value in fields.items():
            setattr(msg, key, value)
        self.lc.publish("PLAN_REQUEST", msg.encode())
        self.pump()
        assert self.seq in self.results, f"no answer to request {self.seq}"
        return self.results.pop(self.seq)


@pytest.fixture(scope="module")
def tasks(robot):
    return dual.crossing_tasks(robot, 2)


@pytest.fixture
def cell(robot):
    c = Cell(robot)
    yield c
    c.node.shutdown()


def timed(result):
    traj = result.trajectory
    return np.array(traj.time_from_start), np.array(traj.positions)


def test_each_arm_is_planned_against_the_other(cell, robot, tasks):
    left, right = tasks
    cell.frames()
    cell.status("right", right.start)
    # The left arm on a fixed step (a duration: not retimed), slow enough to meet the right one.
    first = cell.ask("left", left.start, left.goal, duration=3.0, horizon_steps=19)
    assert first.status == R.STATUS_SUCCESS, first.message
    assert first.robot == "left"
    assert first.trajectory.utime == cell.utime + int(LEAD_S * 1e6)
    t1, q1 = timed(first)
    # The left arm was planned against the right one standing where its status says.
    still = standing_obstacles(robot, dual.relative_pose(dual.LEFT_BASE, dual.RIGHT_BASE), right.start, "right")
    assert check_path(robot, still, q1).min_distance_m >= 0.03 - 1e-3
    cell.tick(0.1)
    second = cell.ask("right", right.start, right.goal)
    assert second.status == R.STATUS_SUCCESS, second.message
    assert second.robot == "right"
    t2, q2 = timed(second)
    # On one clock (their utimes) the two trajectories keep d_min on a 1 ms grid.
    offset = (second.trajectory.utime - first.trajectory.utime) * 1e-6
    assert offset == pytest.approx(0.1)
    clearance = dual.arm_clearance(robot, left, t1, q1, right, t2 + offset, q2)
    assert clearance.min_distance_m >= 0.03 - 1e-3, clearance
    # Against a moving arm the trajectory keeps its fixed step (it is not retimed) and lasts while
    # the left arm moves.
    np.testing.assert_allclose(np.diff(t2), t2[1] - t2[0])
    assert t2[-1] + offset >= t1[-1] - 1e-9
    # The right arm's straight motion, had the planner ignored the left one's plan, would meet it.
    s = np.linspace(0, 1, len(t2))[:, None]
    straight = (1 - s) * right.start + s * right.goal
    assert dual.arm_clearance(robot, left, t1, q1, right, t2 + offset, straight).min_distance_m < 0


def test_segments_through_a_waypoint_meet_the_moving_arm_at_their_own_times(cell, robot, tasks):
    left, right = tasks
    cell.frames()
    cell.status("right", right.start)
    first = cell.ask("left", left.start, left.goal, duration=3.0, horizon_steps=19)
    assert first.status == R.STATUS_SUCCESS, first.message
    via = 0.5 * (right.start + right.goal) + np.array([0.0, -0.3, 0.0, 0.0, 0.0, 0.0])
    second = cell.ask("right", right.start, right.goal, waypoints=[list(via)], num_waypoints=1)
    assert second.status == R.STATUS_SUCCESS, second.message
    t1, q1 = timed(first)
    t2, q2 = timed(second)
    assert np.min(np.max(np.abs(q2 - via), axis=1)) < 1e-9          # it stops at the waypoint
    offset = (second.trajectory.utime - first.trajectory.utime) * 1e-6
    assert dual.arm_clearance(robot, left, t1, q1, right, t2 + offset, q2).min_distance_m >= 0.03 - 1e-3


def test_without_a_plan_the_other_arm_is_where_its_status_says(cell, robot, tasks):
    left, right = tasks
    cell.frames()
    cell.status("left", left.goal)           # the left arm stands at its goal, reaching into the right's half
    result = cell.ask("right", _reaching(robot, left.goal), right.goal)
    assert result.status == R.STATUS_IN_COLLISION, result.message
    assert "left:" in result.message and "start" in result.message


def _reaching(robot, q_left):
    """A right-arm configuration whose TCP is where the left TCP is at q_left."""
    target = dual.relative_pose(dual.RIGHT_BASE, dual.LEFT_BASE) @ robot.frame_pose(q_left)
    q = robot.ik_nearest(target, np.array([0.0, 0.0, 0.0, 0.0, -1.57, 0.0]))
    assert q is not None
    return q


def test_a_plan_that_has_ended_gives_way_to_the_status(cell, robot, tasks):
    left, right = tasks
    cell.frames()
    cell.status("right", right.start)
    assert cell.ask("left", left.start, left.goal).status == R.STATUS_SUCCESS
    cell.tick(30.0)                           # long after the left plan's end: its status is needed now
    cell.frames()
    result = cell.ask("right", right.start, right.goal)
    assert result.status == R.STATUS_INFEASIBLE
    assert "LEFT_CONTROLLER_STATUS" in result.message and "old" not in result.message
    cell.status("left", left.goal)
    result = cell.ask("right", right.start, right.goal)
    assert result.status == R.STATUS_SUCCESS, result.message
    # Planned against a standing arm, the trajectory is timed by the temporal layer (unequal steps).
    t, q = timed(result)
    assert np.ptp(np.diff(t)) > 1e-6
    still = standing_obstacles(robot, dual.relative_pose(dual.RIGHT_BASE, dual.LEFT_BASE), left.goal, "left")
    assert check_path(robot, still, q).min_distance_m >= 0.03 - 1e-3


# Each refusal: (label, what the bus holds before the request, the request's arm, status, words).
def _no_frames(cell, tasks):
    cell.status("left", tasks[0].start)


def _stale_frames(cell, tasks):
    cell.frames()
    cell.tick(5.0)
    cell.status("left", tasks[0].start)


def _bad_frames(cell, tasks):
    msg = frame_list([("world", "left_base_link", dual.LEFT_BASE), ("world", "right_base_link", dual.RIGHT_BASE)],
                     "test")
    msg.frames[1].pose.orientation = [2.0, 0.0, 0.0, 0.0]          # not unit
    cell.lc.publish("FRAMES", msg.encode())
    cell.pump()
    cell.status("left", tasks[0].start)


def _frames_without_the_arm(cell, tasks):
    cell.frames([("world", "left_base_link", dual.LEFT_BASE)])
    cell.status("left", tasks[0].start)


def _no_status(cell, tasks):
    cell.frames()


def _stale_status(cell, tasks):
    cell.status("left", tasks[0].start)
    cell.tick(2.0)
    cell.frames()


def _nan_status(cell, tasks):
    cell.frames()
    cell.status("left", [0.0, float("nan"), 0, 0, 0, 0])


def _short_status(cell, tasks):
    cell.frames()
    cell.status("left", tasks[0].start, num_joints=4)


def _obstacles_in_base_link(cell, tasks):
    cell.frames()
    cell.status("left", tasks[0].start)
    cell.obstacles("base_link")


def _obstacles_in_an_unknown_frame(cell, tasks):
    cell.frames()
    cell.status("left", tasks[0].start)
    cell.obstacles("camera")


REFUSALS = [
    ("unknown robot", _no_status, "middle", R.STATUS_BAD_REQUEST, ["robot 'middle'", "unknown", "left, right"]),
    ("no robot named", _no_status, "", R.STATUS_BAD_REQUEST, ["robot ''", "name the arm"]),
    ("no frames", _no_frames, "right", R.STATUS_INFEASIBLE, ["FRAMES", "nothing heard"]),
    ("stale frames", _stale_frames, "right", R.STATUS_INFEASIBLE, ["FRAMES", "s old", "--max-frames-age"]),
    ("bad frames", _bad_frames, "right", R.STATUS_INFEASIBLE, ["FRAMES", "unusable", "not unit"]),
    ("frames without the arm", _frames_without_the_arm, "right", R.STATUS_INFEASIBLE, ["right_base_link"]),
    ("no status", _no_status, "right", R.STATUS_INFEASIBLE, ["LEFT_CONTROLLER_STATUS", "nothing heard"]),
    ("stale status", _stale_status, "right", R.STATUS_INFEASIBLE, ["LEFT_CONTROLLER_STATUS", "s old"]),
    ("NaN status", _nan_status, "right", R.STATUS_INFEASIBLE, ["LEFT_CONTROLLER_STATUS", "not finite"]),
    ("short status", _short_status, "right", R.STATUS_INFEASIBLE, ["LEFT_CONTROLLER_STATUS", "4 joints"]),
    ("obstacles in base_link", _obstacles_in_base_link, "right", R.STATUS_BAD_REQUEST, ["frame 'base_link'", "world"]),
    ("obstacles in an unknown frame", _obstacles_in_an_unknown_frame, "right", R.STATUS_INFEASIBLE,
     ["OBSTACLES", "camera"]),
]


@pytest.mark.parametrize("label,prepare,arm,status,words", REFUSALS, ids=[r[0] for r in REFUSALS])
def test_what_is_missing_or_malformed_is_named_and_the_node_goes_on(cell, tasks, label, prepare, arm, status, words):
    left, right = tasks
    prepare(cell, tasks)
    result = cell.ask(arm, right.start, right.goal)
    assert result.status == status, f"{label}: {result.status} {result.message!r}"
    for word in words:
        assert word in result.message, f"{label}: {result.message!r} lacks {word!r}"
    assert result.trajectory.num_knots == 0
    # Then a good bus: the next request is planned.
    cell.obstacles("world")
    cell.frames()
    cell.status("left", left.start)
    good = cell.ask("right", right.start, right.goal)
    assert good.status == R.STATUS_SUCCESS, good.message


def test_a_nan_request_is_refused(cell, tasks):
    left, right = tasks
    cell.frames()
    cell.status("left", left.start)
    result = cell.ask("right", [0.0, float("nan"), 0, 0, -1.5, 0], right.goal)
    assert result.status == R.STATUS_BAD_REQUEST and "start_position" in result.message


def test_a_single_arm_planner_refuses_a_named_arm_and_plans_as_before(robot):
    cell = Cell(robot, robots=())
    try:
        start, goal = np.array([0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]), np.array([0.5, 0.2, 0.0, 0.0, -1.4, 0.0])
        refused = cell.ask("left", start, goal)
        assert refused.status == R.STATUS_BAD_REQUEST and "serves one arm" in refused.message
        result = cell.ask("", start, goal)
        assert result.status == R.STATUS_SUCCESS, result.message
        assert result.robot == "" and result.trajectory.utime == 0
        assert check_path(robot, (table_obstacle(),), np.array(result.trajectory.positions)).collision_free
    finally:
        cell.node.shutdown()


def test_robot_names_on_the_command_line():
    from workcell.planning.node import build_parser

    assert robot_names("left,right") == ["left", "right"]
    args = build_parser().parse_args(["--robots", "left,right", "--max-status-age", "0.5"])
    assert args.robots == ["left", "right"] and args.max_status_age == 0.5
    assert build_parser().parse_args([]).robots == ()         # one arm, as before
    for bad in ("left", "left,left", "Left,right", "left,ri-ght"):
        with pytest.raises(Exception):
            robot_names(bad)
