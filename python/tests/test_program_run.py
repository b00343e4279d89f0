"""workcell.programming.run without a cell: the blended Cartesian path and its joint trajectory,
the Cartesian path's segment times."""
import math

import numpy as np
import pytest

from workcell import _core
from workcell.programming import keypoints as K
from workcell.programming import run as R

ROBOT = _core.Robot()
HOME = np.array([0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0])
T0 = ROBOT.frame_pose(HOME)


def at(dx, dy, dz, turn_z=0.0):
    T = T0.copy()
    c, s = math.cos(turn_z), math.sin(turn_z)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T[:3, :3]
    T[:3, 3] += [dx, dy, dz]
    return T


SQUARE = [at(0.1, 0, 0), at(0.1, 0.1, 0), at(0, 0.1, 0), at(0, 0, 0)]


def tcp_of(path):
    return np.array([ROBOT.frame_pose(q)[:3, 3] for q in path.q])


def test_the_blended_path_starts_at_the_joints_given_and_ends_at_the_last_pose():
    path = R.blended_joint_path(ROBOT, HOME, SQUARE, 0.1, 0.01)
    np.testing.assert_array_equal(path.q[0], HOME)
    np.testing.assert_allclose(ROBOT.frame_pose(path.q[-1]), SQUARE[-1], atol=1e-6)
    assert np.all(path.qd[0] == 0) and np.all(path.qd[-1] == 0)
    assert path.time[0] == 0 and np.all(np.diff(path.time) > 0)
    assert len(path.time) <= R.MAX_KNOTS


def test_corners_are_cut_by_at_most_the_blend_bound_and_lines_are_followed():
    poly = np.vstack([T0[:3, 3]] + [T[:3, 3] for T in SQUARE])
    for blend in (0.005, 0.02):
        path = R.blended_joint_path(ROBOT, HOME, SQUARE, 0.1, blend)
        off = K.distance_to_polyline(tcp_of(path), poly)
        bound = blend * math.sin(math.pi / 4) / 2  # a right-angle corner: d sin(90 / 2) / 2
        assert off.max() <= bound + 2e-4, (blend, off.max(), bound)
        assert off.max() >= 0.5 * bound      # the corner really is cut (a blend, not a stop)
    # blend 0 on this path: the lines exactly.
    sharp = R.blended_joint_path(ROBOT, HOME, SQUARE, 0.1, 1e-9)
    assert K.distance_to_polyline(tcp_of(sharp), poly).max() < 2e-4


def test_the_blended_path_runs_at_the_speed_asked_between_its_ends():
    path = R.blended_joint_path(ROBOT, HOME, SQUARE, 0.1, 0.01)
    p = tcp_of(path)
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(path.time)
    assert v.max() == pytest.approx(0.1, rel=0.03)
    middle = v[len(v) // 4: 3 * len(v) // 4]
    assert middle.min() > 0.09  # no stop at the corners
    # The time: the length at 0.1 m/s and the raised-cosine ramps (each costs half its time).
    length = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
    assert length < 0.4   # the blends are shorter than the corners
    ramp = math.pi / 2 * 0.1 / R.ACCELERATION
    assert path.time[-1] == pytest.approx(length / 0.1 + ramp, abs=0.03)


def test_a_fast_path_is_slowed_to_the_joint_speed_limits():
    path = R.blended_joint_path(ROBOT, HOME, SQUARE, 1.0, 0.01)
    limit = R.JOINT_SPEED_FRACTION * np.asarray(ROBOT.model.velocity_limits)
    assert path.slowed >= 1.0
    assert np.all(np.abs(path.qd) <= limit * 1.0001)


def test_a_turn_on_the_spot_is_a_path_too():
    path = R.blended_joint_path(ROBOT, HOME, [at(0, 0, 0, math.radians(20))], 0.1, 0.01)
    assert np.linalg.norm(tcp_of(path) - T0[:3, 3], axis=1).max() < 2e-4
    turned = math.radians(20) / R.ANGULAR_SPEED
    assert path.time[-1] >= turned
    assert abs(path.q[-1][5] - path.q[0][5]) == pytest.approx(math.radians(20), abs=1e-3)


def test_a_pose_out_of_reach_is_refused_before_anything_moves():
    with pytest.raises(R.RunError, match="out of reach"):
        R.blended_joint_path(ROBOT, HOME, [at(2.0, 0, 0)], 0.1, 0.0)


def test_segment_times_keep_the_quintic_peak_within_the_speed():
    poses = [T0, at(0.1, 0, 0), at(0.1, 0.05, 0), at(0.1, 0.05, 0, math.radians(30))]
    times = R.segment_times(poses, 0.1)
    h = np.diff([0.0] + times)
    assert h[0] == pytest.approx(1.875 * 0.1 / 0.1)
    assert h[1] == pytest.approx(1.875 * 0.05 / 0.1)
    assert h[2] == pytest.approx(1.875 * math.radians(30) / R.ANGULAR_SPEED)


def test_a_long_path_is_run_in_parts_that_fit_one_trajectory():
    zigzag = [at(0.1 * (k % 2), 0.01 * k, 0) for k in range(1, 40)]   # ~4 m at 0.1 m/s: 40 s
    parts = R.chunks(T0, zigzag, 0.1)
    assert len(parts) >= 4 and sum(len(p) for p in parts) == len(zigzag)
    assert all(a is b for a, b in zip([T for p in parts for T in p], zigzag))  # in order, none lost
    start = HOME
    for part in parts:
        path = R.blended_joint_path(ROBOT, start, part, 0.1, 0.004)
        assert len(path.time) <= R.MAX_KNOTS and np.diff(path.time).max() <= R.MAX_SAMPLE_DT + 1e-9
        start = path.q[-1]
    # A short path is one part.
    assert len(R.chunks(T0, SQUARE, 0.1)) == 1


# ---- run_program's flow, against a controller that executes at once --------------------------

class FakeController:
    """What run_program uses of ControllerClient: each command is taken (or refused, by mode) and
    done at once; while recording, one status at the command's end pose."""

    def __init__(self, refuse=()):
        from workcell import lcmtypes
        self.lcm = lcmtypes
        self.sent, self.refuse = [], set(refuse)
        self.statuses, self.recording, self.utime, self.seq = [], False, 0, 0
        self.q = HOME.copy()
        self.status = self._status()

    def _status(self):
        s = self.lcm.controller_status_t()
        s.utime, s.joint_position, s.joint_reference, s.joint_velocity = self.utime, list(self.q), list(self.q), [0.0] * 6
        T = ROBOT.frame_pose(self.q)
        s.tcp_pose = self.lcm.pose_t()
        s.tcp_pose.position = list(T[:3, 3])
        from workcell.geometry import matrix_quaternion
        s.tcp_pose.orientation = list(matrix_quaternion(T[:3, :3]))
        return s

    @property
    def sim_time(self):
        return self.utime * 1e-6

    def wait_ready(self, settle=0.3):
        pass

    def next_seq(self):
        self.seq += 1
        return self.seq

    def tcp(self):
        return ROBOT.frame_pose(self.q)

    def command(self, mode, **fields):
        from workcell.cell import Ack
        self.sent.append((mode, fields))
        if mode in self.refuse:
            return Ack(self.next_seq(), "refused by the test")
        ends = []
        if "joint_target" in fields:
            ends = [np.array(fields["joint_target"])]
        elif "trajectory" in fields:
            ends = [np.array(k) for k in fields["trajectory"].positions]
        elif "path" in fields:
            for pose in fields["path"]:
                from workcell.cell import pose_matrix
                ends.append(np.asarray(ROBOT.ik_nearest(pose_matrix(pose), ends[-1] if ends else self.q)))
        if ends and self.recording:
            self.statuses.append(self._status())  # the motion starts where the arm is
        for q in ends:
            self.q = q
            self.utime += 10000
            self.status = self._status()
            if self.recording:
                self.statuses.append(self.status)
        return Ack(self.next_seq())

    def run_to_done(self, ack, sim_timeout=None):
        return []

    def wait_sim(self, seconds):
        self.utime += int(seconds * 1e6)


def program_of(steps):
    from workcell.programming import program as P
    prog = P.Program("flow")
    for name, (dx, dy, dz) in (("a", (0, 0, 0)), ("b", (0.1, 0, 0)), ("c", (0.1, 0.1, 0))):
        T = at(dx, dy, dz)
        prog.add_waypoint(name, ROBOT.ik_nearest(T, HOME), T)
    prog.steps = steps
    return prog


def test_run_program_sends_each_step_as_its_mode():
    from workcell.cell import CMD
    from workcell.programming import program as P
    prog = program_of([P.Move("b", 0.3), P.PathStep(["c", "a"], 0.1, 0.0), P.Wait(0.5),
                       P.PathStep(["b", "c"], 0.1, 0.01)])
    c = FakeController()
    report = R.run_program(prog, c, log=None)
    assert report.ok, report.error
    modes = [m for m, _ in c.sent]
    assert modes == [CMD.MODE_JOINT_TARGET, CMD.MODE_CARTESIAN_PATH, CMD.MODE_JOINT_TRAJECTORY]
    move, cart, traj = (f for _, f in c.sent)
    np.testing.assert_allclose(move["joint_target"], prog.waypoint("b").joints)
    assert move["speed_scale"] == 0.3
    assert [list(p.position) for p in cart["path"]] == [list(prog.waypoint(n).position) for n in ("c", "a")]
    assert len(cart["path_time"]) == 2 and 0 < cart["path_time"][0] < cart["path_time"][1]
    t = traj["trajectory"]
    np.testing.assert_allclose(t.positions[0], prog.waypoint("a").joints, atol=1e-9)  # from where the arm is
    assert list(t.joint_names) == list(ROBOT.model.joint_names)
    assert [s.kind for s in report.steps] == ["move", "path", "wait", "path"]
    assert report.steps[2].duration_s == pytest.approx(0.5)
    # The paths' deviation from their lines is measured on the statuses of the step.
    assert report.steps[3].deviation_m < 0.005 and report.steps[1].deviation_m < 1e-6


def test_a_refused_step_ends_the_run_saying_which_and_why():
    from workcell.cell import CMD
    from workcell.programming import program as P
    steps = [P.Move("b"), P.PathStep(["c"], blend=0.0), P.Move("a")]
    for s, line in zip(steps, (7, 9, 12)):
        s.line = line
    c = FakeController(refuse={CMD.MODE_CARTESIAN_PATH})
    report = R.run_program(program_of(steps), c, log=None)
    assert not report.ok
    assert report.error.startswith("step 2 (path through 1 points, line 9): rt_controller refused the Cartesian path")
    assert len(report.steps) == 2 and len(c.sent) == 2   # the third step never ran


def test_a_gripper_step_needs_a_gripper_and_a_move_can_go_through_the_planner():
    from workcell.cell import CMD
    from workcell.programming import program as P
    report = R.run_program(program_of([P.Gripper("open")]), FakeController(), log=None)
    assert "no gripper" in report.error

    class Planner:
        def __init__(self, ok):
            self.ok, self.asked = ok, []

        def plan_joints(self, start, goal, steps, d_min, seq, timeout):
            from workcell import lcmtypes
            self.asked.append((np.array(start), np.array(goal)))
            r = lcmtypes.plan_result_t()
            r.status = r.STATUS_SUCCESS if self.ok else r.STATUS_INFEASIBLE
            r.message = "" if self.ok else "no way round the box"
            r.trajectory = lcmtypes.joint_trajectory_t()
            if self.ok:
                r.trajectory.num_knots, r.trajectory.num_joints = 2, 6
                r.trajectory.positions = [list(start), list(goal)]
                r.trajectory.time_from_start = [0.0, 1.0]
            return r, 0.01

    prog = program_of([P.Move("b")])
    c, planner = FakeController(), Planner(True)
    assert R.run_program(prog, c, planner=planner, log=None).ok
    assert c.sent[0][0] == CMD.MODE_JOINT_TRAJECTORY
    np.testing.assert_allclose(planner.asked[0][1], prog.waypoint("b").joints)
    report = R.run_program(prog, FakeController(), planner=Planner(False), log=None)
    assert "the planner found no way to b: no way round the box" in report.error
