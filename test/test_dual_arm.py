"""The two-arm cell (launch/cell_dual.yaml: two rt_controllers, LEFT_ and RIGHT_, and sim_bridge with
the dual_arm scene) in lockstep: each arm on its own prefixed channels and amplifier, one arm moving
while the other holds, the collision filter keeping a streamed arm off the other arm (and without
it, the arms meeting in the emulator), and the other arm's hostile statuses refused."""
import os

import numpy as np
import pytest

from workcell import _core, lcmtypes, paths
from workcell.cell import LockstepCell
from workcell.cell.stream import TargetStream
from workcell.trials.handover import arm_distance as distance_between

SIM = str(paths.binary_path("sim_bridge"))
CONTROLLER = str(paths.binary_path("rt_controller"))
pytestmark = pytest.mark.skipif(not (os.path.exists(SIM) and os.path.exists(CONTROLLER)), reason="not built")

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t
HOME = np.array([0.0, 0.0, 0.0, 0.0, -np.pi / 2, 0.0])
# The right arm turned 45 degrees towards the left one: its tool over the table's middle.
RIGHT_REACHING = HOME + np.array([np.pi / 4, 0, 0, 0, 0, 0])
LEFT_BASE = np.eye(4)
LEFT_BASE[1, 3] = 0.45
RIGHT_BASE = np.eye(4)
RIGHT_BASE[1, 3] = -0.45


class DualCell:
    """The cell with the clients of both arms, every SIM_TRUTH and FRAMES kept."""

    def __init__(self, workdir, overrides=None):
        self.truth, self.frames, self.plain = [], [], []
        self.cell = LockstepCell("cell_dual", overrides=dict({"lockstep_timeout_ms": 200}, **(overrides or {})),
                                 workdir=workdir, keep_statuses=True, prefix="LEFT_")
        self.left = self.cell.robot("LEFT_")
        self.right = self.cell.robot("RIGHT_")
        node = self.cell.node
        node.subscribe("SIM_TRUTH", lcmtypes.sim_truth_t, self.truth.append)
        node.subscribe("FRAMES", lcmtypes.frame_list_t, self.frames.append)
        # A two-arm cell publishes no robot channel without its prefix.
        node.lc.subscribe("^(DSA_STATUS|CONTROLLER_STATUS|FT_WRENCH|GRIPPER_STATUS)$", lambda channel, data: self.plain.append(channel))
        self.left.controller.wait_ready()
        self.right.controller.wait_ready()

    def close(self):
        self.cell.close()


@pytest.fixture(scope="module")
def robot():
    return _core.Robot()


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    c = DualCell(tmp_path_factory.mktemp("dual"))
    yield c
    c.close()


def arm_distance(robot, q_left, q_right):
    """The smallest distance between the two arms' capsules (the core's geometry), m."""
    return distance_between(robot, LEFT_BASE, q_left, RIGHT_BASE, q_right)


def test_each_arm_has_its_own_channels_session_frames_and_truth(cell):
    left, right = cell.left.controller, cell.right.controller
    assert left.status is not None and right.status is not None
    assert left.session != right.session, "two controllers, two sessions"
    cell.left.controller.wait_sim(0.5)
    assert not cell.plain, "a two-arm cell keeps every robot channel prefixed"
    frames = {f.child: f for f in cell.frames[-1].frames}
    assert np.allclose(frames["left_base_link"].pose.position, [0.0, 0.45, 0.0])
    assert np.allclose(frames["right_base_link"].pose.position, [0.0, -0.45, 0.0])
    assert frames["left_tcp"].parent == "left_flange" and frames["right_tcp"].parent == "right_flange"
    truth = cell.truth[-1]
    assert truth.num_robots == 2 and list(truth.robot_names) == ["left", "right"]
    # Both at home: the tools 0.9 m apart along y, as the bases are.
    tools = np.array([p.position for p in truth.robot_tool_poses])
    assert abs((tools[0] - tools[1])[1] - 0.9) < 0.01
    for status in (left.status, right.status):
        assert np.allclose(status.joint_position, HOME, atol=0.01)
        # Each sees the other arm's statuses (the filter's distance is measured in the modes that
        # run it: see the stream test).
        assert not status.safety_limits & STATUS.LIMIT_CLEARANCE, status.safety_text


def test_one_arm_moves_while_the_other_holds(cell):
    right_before = np.array(cell.right.controller.status.joint_position)
    target = HOME + np.array([0.3, 0.2, -0.2, 0.0, 0.0, 0.0])
    ack = cell.left.controller.command(CMD.MODE_JOINT_TARGET, joint_target=target)
    cell.left.controller.run_to_done(ack, sim_timeout=10)
    assert np.allclose(cell.left.controller.status.joint_position, target, atol=2e-3)
    right_after = np.array(cell.right.controller.status.joint_position)
    assert np.abs(right_after - right_before).max() < 1e-3, "the right arm held while the left moved"
    ack = cell.left.controller.command(CMD.MODE_JOINT_TARGET, joint_target=HOME)
    cell.left.controller.run_to_done(ack, sim_timeout=10)


def stream_left_into_the_right(cell, seconds=6.0):
    """The right arm reaching over the middle, the left arm streamed straight at its tool; the
    statuses of the left arm and the SIM_TRUTH messages over the stream."""
    ack = cell.right.controller.command(CMD.MODE_JOINT_TARGET, joint_target=RIGHT_REACHING)
    cell.right.controller.run_to_done(ack, sim_timeout=10)
    start = len(cell.truth)
    left = cell.left.controller
    first = len(left.statuses)
    stream = TargetStream(cell.cell.node, left)
    stream.enter()
    # The right tool's position in the left base: aim the left tool 2 cm beyond its centre.
    right_tool = np.array(cell.truth[-1].robot_tool_poses[1].position) - LEFT_BASE[:3, 3]
    T = left.tcp()
    T[:3, 3] = right_tool + np.array([0.0, -0.02, 0.0])
    end = left.utime + int(seconds * 1e6)
    while left.utime < end:
        stream.send_pose(T)
        left.wait_sim(0.02)
    return left.statuses[first:], cell.truth[start:]


def test_the_collision_filter_keeps_a_streamed_arm_off_the_other_arm(cell, robot):
    statuses, truth = stream_left_into_the_right(cell)
    assert any(s.filter_active for s in statuses), "the filter acted against the other arm"
    assert any(s.safety_limits & STATUS.LIMIT_CLEARANCE for s in statuses)
    assert max(t.deepest_arm_contact for t in truth) == 0.0, "the arms never touched"
    distances = [arm_distance(robot, t.robot_joint_positions[0], t.robot_joint_positions[1]) for t in truth[::5]]
    print(f"filter on: arm-arm capsule distance at least {min(distances) * 1e3:.1f} mm, the filter's least clearance "
          f"{min(s.clearance for s in statuses) * 1e3:.1f} mm")
    assert min(distances) > 0.0, f"the arms' capsules overlapped ({min(distances) * 1e3:.1f} mm)"
    # The left tool stopped short of its target, held off by the filter rather than the stream.
    assert min(s.clearance for s in statuses) < 0.15


def test_a_hostile_other_arm_status_is_refused_with_its_reason(cell):
    left = cell.left.controller
    bad = lcmtypes.controller_status_t()
    bad.utime = left.utime + 1000
    bad.num_joints = 6
    bad.joint_position = [0.0, float("nan"), 0.0, 0.0, 0.0, 0.0]
    bad.joint_velocity = bad.joint_reference = bad.joint_torque = [0.0] * 6
    bad.tcp_pose = lcmtypes.pose_t()
    cell.cell.node.publish("RIGHT_CONTROLLER_STATUS", bad)
    left.wait(lambda: "non-finite joint" in left.status.rejection, "the left controller refusing the NaN status")
    ahead = lcmtypes.controller_status_t()
    ahead.utime = left.utime + 10 ** 9
    ahead.num_joints = 6
    ahead.joint_position = ahead.joint_velocity = ahead.joint_reference = ahead.joint_torque = [0.0] * 6
    ahead.tcp_pose = lcmtypes.pose_t()
    cell.cell.node.publish("RIGHT_CONTROLLER_STATUS", ahead)
    left.wait(lambda: "ahead of this controller's clock" in left.status.rejection, "the future status refused")
    # The true statuses are still taken: the other arm stays seen (no 'unseen' flag).
    left.wait_sim(0.3)
    assert not left.status.safety_limits & STATUS.LIMIT_CLEARANCE, left.status.safety_text


def test_without_the_filter_against_it_the_streamed_arm_meets_the_other_in_the_emulator(tmp_path, robot):
    c = DualCell(tmp_path, {"left_other_arm": ""})
    try:
        statuses, truth = stream_left_into_the_right(c)
        assert not any(s.filter_active for s in statuses)
        deepest = max(t.deepest_arm_contact for t in truth)
        distances = [arm_distance(robot, t.robot_joint_positions[0], t.robot_joint_positions[1]) for t in truth[::5]]
        print(f"filter off: arm-arm capsule distance down to {min(distances) * 1e3:.1f} mm, the arms' bodies "
              f"{deepest * 1e3:.2f} mm into each other")
        assert deepest > 0.0 or min(distances) <= 0.0, "the emulated arms touch each other"
    finally:
        c.close()
