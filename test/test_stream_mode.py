"""rt_controller's MODE_STREAM in a lockstep cell, fed by a raw TELEOP_TARGET publisher (no client
library between the test and the message): the arm follows a joint target stream, a malformed
target is refused and said, a released deadman holds, and the latency figure of the running
process (a target's arrival to the first DSA_COMMAND computed from it) is on CONTROLLER_STATUS —
printed, not asserted (timings live in bench/). Real-time pace (--max-speed 1) so that the stream
period is the controller's."""
import math
import os

import numpy as np
import pytest

from workcell import lcmtypes, paths
from workcell.cell import LockstepCell

SIM = str(paths.binary_path("sim_bridge"))
CONTROLLER = str(paths.binary_path("rt_controller"))
pytestmark = pytest.mark.skipif(not (os.path.exists(SIM) and os.path.exists(CONTROLLER)), reason="not built")

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t
TARGET = lcmtypes.teleop_target_t


class RawStream:
    """teleop_target_t built and published by hand, seq +1 each."""

    def __init__(self, cell):
        self.cell, self.seq = cell, 0

    def send(self, q, deadman=True, nan=False):
        m = TARGET()
        self.seq += 1
        m.seq, m.session, m.utime = self.seq, self.cell.controller.session, self.cell.controller.utime
        m.deadman, m.kind, m.waypoint = deadman, TARGET.TARGET_JOINTS, False
        m.pose = lcmtypes.pose_t()
        m.pose.orientation = [1.0, 0.0, 0.0, 0.0]
        m.num_joints = 6
        m.joints = [math.nan if nan and i == 2 else float(x) for i, x in enumerate(q)]
        m.joint_velocities = [0.0] * 6
        m.mac_length, m.mac = 0, b""
        self.cell.node.publish("TELEOP_TARGET", m)

    def hold(self, q, seconds, deadman=True, period=0.01):
        """Streams q every `period` s of the controller's time for `seconds`."""
        end = self.cell.controller.sim_time + seconds
        while self.cell.controller.sim_time < end:
            self.send(q, deadman)
            self.cell.controller.wait_sim(period)


def test_rt_controller_follows_a_raw_target_stream_refuses_a_bad_one_and_holds_on_the_deadman(tmp_path):
    overrides = {"scene_file": paths.scene("empty_cell"), "max_speed": 1}
    with LockstepCell(overrides=overrides, workdir=tmp_path, keep_statuses=True, name="stream_mode_test") as cell:
        cell.controller.wait_ready(settle=0.5)
        ack = cell.controller.command(CMD.MODE_STREAM)
        assert ack.taken, ack.rejection
        stream = RawStream(cell)
        q0 = np.array(cell.controller.status.joint_position)
        goal = q0 + np.array([0.3, 0.15, -0.1, 0.2, 0.2, -0.3])
        stream.hold(goal, 3.0)
        # The last target's arrival may trail the status of the wait that followed it on a loaded
        # host (the controller's receive thread, the bus): wait for it to be taken, bounded.
        cell.controller.wait(lambda: cell.controller.status.stream_seq == stream.seq, "the last target taken", 10.0)
        s = cell.controller.status
        assert s.mode == CMD.MODE_STREAM
        assert np.abs(np.array(s.joint_reference) - goal).max() < 1e-9, s.safety_text
        assert np.abs(np.array(s.joint_position) - goal).max() < 2e-3
        assert s.stream_seq == stream.seq
        assert s.stream_refused == 0

        # A NaN joint: refused, said, and the last good target stays in force.
        stream.send(goal, nan=True)
        cell.controller.wait(lambda: cell.controller.status.stream_refused == 1, "the NaN target's refusal", 5.0)
        s = cell.controller.status
        assert f"teleop target seq {stream.seq}: joints has a non-finite entry" in s.stream_rejection
        assert s.stream_seq == stream.seq - 1

        # Deadman released while a new target is streamed: the arm stops and holds short of it.
        other = goal - np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0])
        stream.hold(other, 0.1)
        stream.hold(other, 1.0, deadman=False)
        s = cell.controller.status
        assert s.safety_limits & STATUS.LIMIT_DEADMAN and "deadman released" in s.safety_text, s.safety_text
        held = np.array(s.joint_reference)
        stream.hold(other, 0.3, deadman=False)
        assert np.abs(np.array(cell.controller.status.joint_reference) - held).max() == 0.0
        assert np.abs(held - other).max() > 0.1

        s = cell.controller.status
        print(f"\nstream latency in the running process (arrival to the first DSA_COMMAND computed from it): "
              f"p50 {s.stream_latency_p50_us:.0f} us, p99 {s.stream_latency_p99_us:.0f} us, max {s.stream_latency_max_us:.0f} us "
              f"over ~{stream.seq} targets")
        assert 0 < s.stream_latency_p50_us <= s.stream_latency_p99_us
