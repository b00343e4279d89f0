"""rt_controller against sim_bridge in lockstep (deterministic, faster than real time): holding,
tracking, refusing bad commands, stopping on an amplifier alarm. Each test has its own LCM port;
the cell is launch/cell_lockstep.yaml through workcell.cell.LockstepCell."""
import os
import signal
import subprocess
import threading

import numpy as np
import pytest

from workcell import lcmtypes, paths
from workcell.cell import LockstepCell
from workcell.cell.clients import Waiting
from workcell.geometry import quaternion_matrix

SIM = str(paths.binary_path("sim_bridge"))
CONTROLLER = str(paths.binary_path("rt_controller"))
pytestmark = pytest.mark.skipif(not (os.path.exists(SIM) and os.path.exists(CONTROLLER)), reason="not built")

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t


class RecordingCell:
    """The lockstep cell with every CONTROLLER_STATUS and DSA_STATUS kept, timed on the emulator's
    DSA_STATUS (which goes on when the controller is gone). Only the emulator's own ticks are kept
    (each newer than the last of its boot): a test may replay old statuses onto the bus."""

    def __init__(self, workdir, scene="empty_cell", controller_config=None, mode="lockstep", max_speed=None):
        overrides = {"scene_file": paths.scene(scene), "mode": mode, "lockstep_timeout_ms": 200}
        if controller_config is not None:
            overrides["controller_config"] = controller_config
        if max_speed:
            overrides["max_speed"] = max_speed
        self.dsa = []
        self.cell = LockstepCell(overrides=overrides, workdir=workdir, keep_statuses=True)
        self.cell.node.subscribe("DSA_STATUS", lcmtypes.dsa_status_t, self._on_dsa)
        self.controller = self.cell.controller
        self.statuses = self.controller.statuses
        self.url = self.cell.url
        self.waiting = Waiting(self.cell.node, self.cell.check_alive, self.sim_time)

    def _on_dsa(self, msg):
        last = self.dsa[-1] if self.dsa else None
        if last is None or msg.boot_id != last.boot_id or msg.seq > last.seq:
            self.dsa.append(msg)

    def sim_time(self):
        return self.dsa[-1].utime * 1e-6 if self.dsa else 0.0

    def wait(self, done, what):
        self.waiting.wait(done, what)

    def run_for(self, seconds):
        """Until `seconds` more simulated seconds have passed."""
        end = self.sim_time() + seconds
        self.wait(lambda: self.sim_time() >= end, "the emulator did not advance")

    def send(self, c):
        """Publish a controller command and wait until the controller has taken or refused it: in
        lockstep the emulator runs many times faster than the wall clock, so "run for a while"
        after publishing is not enough (the packet may still be in flight)."""
        return self.controller.send(c)

    def command(self, mode, **fields):
        return self.controller.command(mode, **fields).seq

    def push(self, wrench):
        self.cell.operator.push(wrench.force)

    def q(self):
        return np.array(self.statuses[-1].joint_position)

    def tcp(self):
        return np.array(self.statuses[-1].tcp_pose.position)

    def drift_over(self, seconds):
        """How far the TCP moves (m) in `seconds` of simulated time."""
        start = self.tcp()
        self.run_for(seconds)
        return float(np.linalg.norm(self.tcp() - start))

    def kill_controller(self, signum):
        """Ends rt_controller (the cell stays up); its output."""
        self.cell.expect_exit("rt_controller")
        child = self.cell.child("rt_controller")
        child.popen.send_signal(signum)
        child.popen.wait(timeout=30)
        return self.cell.output("rt_controller")

    def start_controller(self, controller_config=None):
        """A new rt_controller on the same cell, once it reports (its own session on
        CONTROLLER_STATUS): statuses of the old one may still be queued from a time this node did
        not spin (e.g. while ft_calibrate ran), and a command for the old session is refused."""
        old = self.controller.session
        self.cell.start_again("rt_controller", {"controller_config": controller_config or paths.CONTROLLER_CONFIG})
        self.wait(lambda: self.controller.session not in (None, old), "a CONTROLLER_STATUS of the new rt_controller")

    def close(self):
        """Stops the cell; (the emulator's output, the controller's output)."""
        self.cell.close()
        return self.cell.output("sim_bridge"), self.cell.output("rt_controller")


def _speeds(statuses):
    """|TCP velocity| between consecutive statuses (m/s), timed by their utime."""
    positions = np.array([s.tcp_pose.position for s in statuses])
    dt = np.diff([s.utime for s in statuses]) * 1e-6
    return np.linalg.norm(np.diff(positions, axis=0), axis=1) / dt, dt


@pytest.fixture
def cell(tmp_path):
    c = RecordingCell(tmp_path)
    yield c
    c.close()


def test_gravity_hold_drifts_less_than_a_tenth_of_a_millimetre(cell):
    cell.run_for(2.0)  # servo on, brakes released, settled
    assert cell.statuses[-1].state != STATUS.STATE_STOPPED
    drift = cell.drift_over(10.0)
    assert drift < 1e-4, f"drift {drift * 1e3:.3f} mm"


def test_joint_target_is_reached_and_trajectories_are_tracked(cell):
    cell.run_for(1.0)
    q0 = cell.q()
    target = q0 + np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.5])
    cell.command(CMD.MODE_JOINT_TARGET, joint_target=list(target), speed_scale=1.0)
    cell.run_for(3.0)
    assert cell.statuses[-1].state == STATUS.STATE_DONE
    assert np.max(np.abs(cell.q() - target)) < 2e-3
    # A timed trajectory: a sine on joint 1 and joint 5, knots every 50 ms; the measured path stays
    # within 0.01 rad of the interpolated reference.
    q_start = cell.q()
    t = np.arange(0, 2.0001, 0.05)
    traj = lcmtypes.joint_trajectory_t()
    traj.num_joints, traj.num_knots = 6, len(t)
    traj.joint_names = [f"joint_{i}" for i in range(1, 7)]
    traj.time_from_start = list(t)
    pos = np.tile(q_start, (len(t), 1))
    pos[:, 0] += 0.2 * np.sin(np.pi * t)
    pos[:, 4] += 0.15 * np.sin(np.pi * t)
    vel = np.zeros_like(pos)
    vel[:, 0] = 0.2 * np.pi * np.cos(np.pi * t)
    vel[:, 4] = 0.15 * np.pi * np.cos(np.pi * t)
    traj.positions, traj.velocities = pos.tolist(), vel.tolist()
    traj.accelerations = np.zeros_like(pos).tolist()
    first = len(cell.statuses)
    start_time = cell.sim_time()
    cell.command(CMD.MODE_JOINT_TRAJECTORY, trajectory=traj)
    cell.run_for(2.5)
    worst, shape = 0.0, 0.0
    moving = [s for s in cell.statuses[first:] if s.mode == CMD.MODE_JOINT_TRAJECTORY]
    start = moving[0].utime * 1e-6 - 0.01  # the mode began within the status period before
    for s in moving:
        local = s.utime * 1e-6 - start
        if local < 2.0:
            worst = max(worst, float(np.max(np.abs(np.array(s.joint_position) - np.array(s.joint_reference)))))
            # The reference is the interpolated trajectory (up to the 10 ms status period).
            ref = np.array([np.interp(local, t, pos[:, i]) for i in range(6)])
            shape = max(shape, float(np.max(np.abs(np.array(s.joint_reference) - ref))))
    assert worst < 0.005, f"tracking error {worst:.4f} rad"
    assert shape < 0.01, f"reference off the trajectory by {shape:.4f} rad"


@pytest.mark.parametrize("field, value, reason", [
    ("joint_target", [0.0, float("nan"), 0.0, 0.0, 0.0, 0.0], "non-finite"),
    ("joint_target", [0.0, 0.0, 0.0], "expected 6"),
    ("joint_target", [0.0, 0.0, 9.0, 0.0, 0.0, 0.0], "joint_3"),
])
def test_bad_commands_are_rejected_with_a_reason_and_the_robot_holds(cell, field, value, reason):
    cell.run_for(1.0)
    q0 = cell.q()
    seq = cell.command(CMD.MODE_JOINT_TARGET, **{field: value})
    cell.run_for(0.5)
    last = cell.statuses[-1]
    assert last.rejected_seq == seq and reason in last.rejection, last.rejection
    assert np.max(np.abs(cell.q() - q0)) < 1e-3


def test_unknown_mode_and_foreign_packets_are_refused(cell):
    cell.run_for(0.5)
    seq = cell.command(42)
    cell.cell.node.lc.publish("CONTROLLER_COMMAND", b"\x00\x01garbage")
    # Said on the status too (the sender learns it there), with no seq to name.
    cell.wait(lambda: cell.statuses[-1].undecodable_packets == 1, "the undecodable packet counted on CONTROLLER_STATUS")
    assert cell.statuses[-1].rejection == "undecodable CONTROLLER_COMMAND (9 bytes)"
    assert cell.statuses[-1].rejected_seq == -1
    cell.cell.node.lc.publish("DSA_STATUS", lcmtypes.wrench_t().encode())  # a foreign type on the clock channel
    # A command claiming 2^28 joint targets in a packet of 100-odd bytes: lcm-gen's decoder sized
    # the array from the count and overflowed its byte count; now refused before anything is sized.
    hostile = bytearray(CMD().encode())
    num_joints_at = 8 + 8 + 8 + 8 + 1 + 8      # fingerprint, utime, seq, session, mode, speed_scale
    hostile[num_joints_at:num_joints_at + 4] = (1 << 28).to_bytes(4, "big")
    cell.cell.node.lc.publish("CONTROLLER_COMMAND", bytes(hostile))
    cell.run_for(0.5)
    assert cell.statuses[-1].undecodable_packets == 3  # the garbage, the wrench on DSA_STATUS, the 2^28 count
    assert cell.statuses[-1].rejection == f"undecodable CONTROLLER_COMMAND ({len(hostile)} bytes)"
    assert cell.statuses[-1].refused_commands == 1  # the unknown mode
    _, controller_err = cell.close()
    assert "rejected 2 packets on CONTROLLER_COMMAND" in controller_err
    assert "rejected 1 packets on DSA_STATUS" in controller_err


def test_a_command_for_another_session_is_refused_and_counted(cell):
    cell.run_for(0.5)
    session = cell.statuses[-1].session
    assert session != 0
    q0 = cell.q()
    c = lcmtypes.controller_command_t()
    c.mode, c.speed_scale, c.num_joints, c.joint_target = CMD.MODE_JOINT_TARGET, 1.0, 6, list(q0 + 0.2)
    ack = cell.controller.send(c, session=session ^ 1)  # a client of an earlier run, a replayed log
    assert not ack.taken
    assert ack.rejection == f"command for controller session {session ^ 1}; this controller is session {session} (restarted?)"
    cell.run_for(0.5)
    assert cell.statuses[-1].refused_commands == 1
    assert np.max(np.abs(cell.q() - q0)) < 1e-3
    # Each DSA_COMMAND carries the session the status announces.
    commands = []
    cell.cell.node.subscribe("DSA_COMMAND", lcmtypes.dsa_command_t, commands.append)
    cell.run_for(0.1)
    assert commands and {m.session for m in commands} == {session}


def test_replayed_amplifier_status_does_not_clock_the_controller(cell):
    """Case 4 of the reliability issue: with duplicated and replayed DSA_STATUS on the bus the
    controller ran more cycles than the emulator ticked and its overrun count read 9,922,488. Now
    a status not newer than the last of its boot is not answered: cycles follow the ticks."""
    cell.run_for(0.5)
    captured = []
    sub = cell.cell.node.lc.subscribe("DSA_STATUS", lambda channel, data: captured.append(data))
    cell.run_for(0.3)
    cell.cell.node.lc.unsubscribe(sub)
    assert len(captured) > 200
    before = cell.statuses[-1]
    replayed = 0
    for k in range(10):  # 10 bursts of the whole capture, the emulator ticking in between
        for data in captured:
            cell.cell.node.lc.publish("DSA_STATUS", data)
        replayed += len(captured)
        cell.run_for(0.05)
    cell.run_for(0.2)
    after = cell.statuses[-1]
    ticks, cycles = after.seq - before.seq, after.cycles - before.cycles
    missed = after.overruns - before.overruns
    assert cycles + missed == ticks, f"{cycles} cycles and {missed} missed for {ticks} emulator ticks"
    assert missed <= 3, f"{missed} missed cycles"
    stale = after.stale_dsa_status - before.stale_dsa_status
    assert 0.9 * replayed <= stale <= replayed, f"{stale} stale statuses counted of {replayed} replayed"
    late = lcmtypes.dsa_status_t.ALARM_LATE_COMMAND
    assert not any(d.alarm & late for d in cell.dsa if d.seq > before.seq), "the amplifier saw late commands"
    assert after.state != STATUS.STATE_STOPPED, after.safety_text


def test_amplifier_alarm_stops_the_servo_until_reset(cell):
    cell.run_for(1.0)
    first = cell.statuses[-1].session
    assert cell.dsa[-1].armed_session == first  # armed by the first servo-on command
    # The controller dies: the amplifier's watchdog trips and latches.
    cell.kill_controller(signal.SIGKILL)
    cell.wait(lambda: cell.dsa[-1].alarm & lcmtypes.dsa_status_t.ALARM_WATCHDOG, "the amplifier's watchdog alarm")
    assert cell.dsa[-1].servo_state == lcmtypes.dsa_status_t.SERVO_ALARM
    # A new controller sees the alarm and stays stopped...
    cell.start_controller()
    cell.run_for(0.5)
    assert cell.statuses[-1].state == STATUS.STATE_STOPPED
    assert cell.statuses[-1].safety_limits & STATUS.LIMIT_DSA_ALARM
    # The amplifier still obeys the dead controller's session; the new one's commands are foreign.
    second = cell.statuses[-1].session
    assert second != first and cell.dsa[-1].armed_session == first
    assert cell.dsa[-1].foreign_commands > 0
    # ...until an explicit reset, which the controller passes on as the re-arm; then it holds again.
    ack = cell.controller.command(CMD.MODE_HOLD, alarm_reset=True)
    assert ack.taken, ack.rejection
    cell.run_for(1.0)
    assert cell.dsa[-1].servo_state == lcmtypes.dsa_status_t.SERVO_ON
    assert cell.dsa[-1].armed_session == second
    assert cell.statuses[-1].state != STATUS.STATE_STOPPED


FT_CALIBRATE = str(paths.binary_path("rt_controller", "ft_calibrate"))
CONFIG = paths.CONTROLLER_CONFIG


def _truth(sim_stderr):
    """The emulator's own statement of what the F/T sensor carries."""
    line = next(l for l in sim_stderr.splitlines() if "beyond the F/T sensor" in l)
    mass = float(line.split("mass ")[1].split(" kg")[0])
    com = np.array([float(x) for x in line.split("(")[1].split(")")[0].split(",")])
    return mass, com


def test_identification_then_lead_through_follows_the_designed_admittance(tmp_path):
    cell = RecordingCell(tmp_path / "cell")
    try:
        cell.run_for(1.0)
        payload = tmp_path / "payload.yaml"
        out = subprocess.run([FT_CALIBRATE, "--output", str(payload), "--lcm-url", cell.url, "--settle", "0.5",
                              "--average", "0.3"], capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stdout + out.stderr
        report = out.stdout
        mass = float(report.split("mass ")[1].split(" kg")[0])
        com = np.array([float(x) for x in report.split("centre of mass (")[1].split(")")[0].split()])

        # Restart the controller with the identified payload; the amplifier tripped meanwhile.
        config = _config_with_payload(tmp_path, payload)
        cell.kill_controller(signal.SIGTERM)
        cell.start_controller(config)
        cell.run_for(0.3)
        cell.command(CMD.MODE_HOLD, alarm_reset=True)
        cell.run_for(1.0)
        cell.command(CMD.MODE_LEAD_THROUGH)
        cell.run_for(1.0)
        drift = cell.drift_over(1.0)
        assert drift < 2e-3, f"the compensated tool weight must not move the robot ({drift * 1e3:.1f} mm/s)"

        # The operator pushes the handle with 4 N along +y: 2 N beyond the deadband, so the
        # designed admittance gives 0.07 m/(N s) x 2 N = 0.14 m/s.
        w = lcmtypes.external_wrench_t()
        w.frame, w.force, w.torque = "handle", [0.0, 4.0, 0.0], [0.0, 0.0, 0.0]
        cell.push(w)
        cell.run_for(0.5)
        a = cell.statuses[-1]
        cell.run_for(0.5)
        b = cell.statuses[-1]
        v = (np.array(b.tcp_pose.position) - np.array(a.tcp_pose.position)) / ((b.utime - a.utime) * 1e-6)
        assert abs(v[1] - 0.14) < 0.05 * 0.14, f"lead-through speed {v[1]:.4f} m/s, designed 0.14"
        assert abs(v[0]) < 0.01 and abs(v[2]) < 0.01
    finally:
        sim_err, _ = cell.close()
    true_mass, true_com = _truth(sim_err)
    assert abs(mass - true_mass) < 0.02 * true_mass, f"mass {mass} vs {true_mass}"
    com_error = np.linalg.norm(com - true_com) / np.linalg.norm(true_com)
    assert com_error < 0.02, f"centre of mass {com} vs {true_com}: {100 * com_error:.1f} % off (goal 2 %)"


@pytest.fixture(scope="module")
def payload_file(tmp_path_factory):
    """The F/T identification, run once: the tool's payload and bias for lead-through."""
    path = tmp_path_factory.mktemp("ft") / "payload.yaml"
    cell = RecordingCell(path.parent / "cell")
    try:
        cell.run_for(1.0)
        out = subprocess.run([FT_CALIBRATE, "--output", str(path), "--lcm-url", cell.url, "--settle", "0.5",
                              "--average", "0.3"], capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stdout + out.stderr
    finally:
        cell.close()
    return path


def _config_with_payload(tmp_path, payload, text=None, name="controller.yaml"):
    """The shipped controller configuration (or `text`) with the identified payload file."""
    config = tmp_path / name
    config.write_text((text if text is not None else open(CONFIG).read()) + f"\npayload_file: {payload}\n")
    return config


def _lead_through_past_the_cylinder(payload, tmp_path, scenario, push_force, relaxed):
    """A Table 4.1 scenario: the operator pushes the handle with 5 N towards the cylinder, then
    pulls it back the other way. Returns the statuses of the push and of the pull."""
    text = open(CONFIG).read().replace("relaxed: true", f"relaxed: {'true' if relaxed else 'false'}")
    config = _config_with_payload(tmp_path, payload, text, f"controller_{scenario}_{relaxed}.yaml")
    # Paced at real time: the operator's packets then start the push within a tick or two of when
    # they are sent; unpaced, the emulator runs tens of ticks ahead meanwhile, and the equality
    # filter's run depends on that start.
    cell = RecordingCell(tmp_path / f"cell_{scenario}_{relaxed}", f"cylinders_scenario_{scenario}", config, max_speed=1)
    try:
        cell.run_for(1.0)
        cell.command(CMD.MODE_LEAD_THROUGH)
        cell.run_for(0.5)
        w = lcmtypes.external_wrench_t()
        w.frame, w.torque = "handle", [0.0, 0.0, 0.0]
        w.force = list(push_force)  # 3 N beyond the deadband: 0.21 m/s
        cell.push(w)
        first = len(cell.statuses)
        cell.run_for(1.5)
        push = cell.statuses[first:]
        w.force = [-f for f in push_force]
        cell.push(w)
        cell.run_for(0.5)  # the generator turns the lead velocity round within its acceleration limit
        first = len(cell.statuses)
        cell.run_for(0.4)
        pull = cell.statuses[first:]
    finally:
        cell.close()
    return push, pull


@pytest.mark.parametrize("scenario, push_force", [
    (1, (0.0, 0.0, -5.0)),   # I, lower front: down onto the bar
    (2, (3.0, 0.0, 4.0)),    # II, upper front: forward and up into the bar
    (3, (-1.5, 4.74, 0.0)),  # III, beside: sideways towards the pillar
])
def test_lead_through_around_the_table_4_1_cylinders(payload_file, tmp_path, scenario, push_force):
    results = {}
    pull_direction = -np.array(push_force) / np.linalg.norm(push_force)
    for relaxed in (True, False):
        push, pull = _lead_through_past_the_cylinder(payload_file, tmp_path, scenario, push_force, relaxed)
        clearance = min(s.clearance for s in push)
        assert clearance > 0.0, f"relaxed={relaxed}: the robot reached the cylinder ({clearance:.4f} m)"
        assert any(s.filter_active for s in push), "the filter never acted"
        assert all(s.state != STATUS.STATE_STOPPED for s in push + pull)
        if relaxed:  # trigger condition 2 of section 4.4: moving away, the operator is not resisted
            moved = np.array(pull[-1].tcp_pose.position) - np.array(pull[0].tcp_pose.position)
            assert moved @ pull_direction > 0.02  # it follows the pull (slower near the stretched-out singularity of II)
            if scenario == 1:  # under the bar only the tool is near it; elsewhere, pulling the tool
                # away can still move another link (the elbow in II) towards the cylinder
                assert not any(s.filter_active for s in pull), "the filter acted while the lead velocity pointed away"
        # The integral of |dV| over the push, each status's value over the time to the next.
        dt = np.diff([s.utime for s in push]) * 1e-6
        results[relaxed] = (clearance, float(np.sum([s.velocity_difference for s in push[:-1]] * dt)))
    print(f"\nTable 4.1 scenario {scenario}: relaxed (4.11): clearance {results[True][0]:.3f} m, "
          f"integral |dV| {results[True][1]:.4f} m; equality (4.9): clearance {results[False][0]:.3f} m, "
          f"integral |dV| {results[False][1]:.4f} m")
    assert results[True][1] < results[False][1]


def _pose(position, orientation_wxyz):
    p = lcmtypes.pose_t()
    p.position, p.orientation = list(position), list(orientation_wxyz)
    return p


def _tcp(status):
    return np.array(status.tcp_pose.position), list(status.tcp_pose.orientation)


def test_cartesian_key_point_path(cell):
    cell.run_for(1.0)
    p0, q0 = _tcp(cell.statuses[-1])
    k1, k2 = p0 + [0.08, 0.0, -0.05], p0 + [0.08, 0.10, -0.05]
    c = CMD()
    c.seq, c.mode, c.speed_scale = 7, CMD.MODE_CARTESIAN_PATH, 0.5
    c.num_path_points, c.path, c.path_time = 2, [_pose(k1, q0), _pose(k2, q0)], [0.0, 0.0]
    cell.send(c)
    cell.run_for(3.0)  # 2.9 s nominal
    for _ in range(30):  # a loaded host can make the controller miss amplifier ticks: it ends later
        if cell.statuses[-1].state == STATUS.STATE_DONE:
            break
        cell.run_for(0.1)
    assert cell.statuses[-1].state == STATUS.STATE_DONE, cell.statuses[-1].rejection
    passed = min(np.linalg.norm(np.array(s.tcp_pose.position) - k1) for s in cell.statuses if s.command_seq == 7)
    assert passed < 2e-3, f"passed the first key point {passed * 1e3:.1f} mm away"
    assert np.linalg.norm(_tcp(cell.statuses[-1])[0] - k2) < 1e-3
    # An unreachable key point is refused before the robot moves.
    c.seq, c.path = 8, [_pose([3.0, 0.0, 0.5], q0), _pose(k2, q0)]
    cell.send(c)
    cell.run_for(0.3)
    assert cell.statuses[-1].rejected_seq == 8 and "out of reach" in cell.statuses[-1].rejection


def test_hybrid_force_presses_the_table_with_the_commanded_force(payload_file, tmp_path):
    config = _config_with_payload(tmp_path, payload_file)
    cell = RecordingCell(tmp_path / "cell", "empty_cell", config)
    wrenches = []
    cell.cell.node.subscribe("FT_WRENCH", lcmtypes.wrench_t, wrenches.append)
    try:
        cell.run_for(1.0)
        p0, q0 = _tcp(cell.statuses[-1])
        c = CMD()
        c.seq, c.mode, c.speed_scale = 1, CMD.MODE_CARTESIAN_PATH, 1.0
        c.num_path_points, c.path, c.path_time = 1, [_pose([p0[0], p0[1], 0.01], q0)], [0.0]
        cell.send(c)
        cell.run_for(8.0)  # 0.63 m at 0.25 m/s peak: 4.7 s, and margin
        assert cell.statuses[-1].state == STATUS.STATE_DONE, cell.statuses[-1].rejection
        # Tool z points down: press 10 N along it, hold the other axes.
        c = CMD()
        c.seq, c.mode = 2, CMD.MODE_HYBRID_FORCE
        c.force_axes = [False, False, True, False, False, False]
        c.force_reference = [0.0, 0.0, 10.0, 0.0, 0.0, 0.0]
        cell.send(c)
        cell.run_for(6.0)
        weight = 0.57 * 9.81  # the tool hanging on the sensor, along the sensor's z (down here)
        # Judged on single samples over the last 3 s: the tool stays on the table (the emulator's
        # contacts are stiff, damped springs, docs/sim_bridge.md) and the loop holds the force.
        contact = weight - np.array([w.force[2] for w in wrenches[-3000:]])
        print(f"hybrid force at 10 N on the table: mean {contact.mean():.2f} N, single samples "
              f"{contact.min():.2f}-{contact.max():.2f} N (peak / reference {contact.max() / 10.0:.2f})")
        assert abs(contact.mean() - 10.0) < 1.0, f"contact force {contact.mean():.2f} N, commanded 10 N"
        assert contact.max() < 3 * 10.0, f"a single sample of {contact.max():.1f} N"
        assert contact.min() > 0.0, f"the tool left the table ({contact.min():.1f} N)"
        p1, _ = _tcp(cell.statuses[-1])
        assert np.linalg.norm(p1[:2] - p0[:2]) < 2e-3  # x, y held in position
    finally:
        cell.close()


def test_skill_model_correction_moves_the_tool(payload_file, tmp_path):
    config = _config_with_payload(tmp_path, payload_file)
    cell = RecordingCell(tmp_path / "cell", "empty_cell", config)
    try:
        cell.run_for(1.0)
        # One Gaussian: whatever the wrench, a corrective 0.02 m/s along the tool's x axis.
        m = lcmtypes.skill_model_t()
        m.name, m.seq, m.num_components, m.input_dim, m.output_dim, m.dim = "test", 1, 1, 6, 6, 12
        m.variable_names = ["fx", "fy", "fz", "tx", "ty", "tz", "vx", "vy", "vz", "wx", "wy", "wz"]
        m.weights = [1.0]
        m.means = [[0.0] * 6 + [0.02, 0, 0, 0, 0, 0]]
        m.covariances = [np.eye(12).tolist()]
        cell.controller.publish_skill_model(m)
        bad = lcmtypes.skill_model_t()
        bad.name, bad.seq, bad.num_components, bad.input_dim, bad.output_dim, bad.dim = "bad", 2, 1, 3, 3, 6
        bad.variable_names, bad.weights, bad.means = [""] * 6, [1.0], [[0.0] * 6]
        bad.covariances = [np.eye(6).tolist()]
        c = CMD()
        c.seq, c.mode = 3, CMD.MODE_HYBRID_FORCE
        cell.send(c)
        cell.run_for(0.5)
        a = cell.statuses[-1]
        cell.run_for(1.0)
        b = cell.statuses[-1]
        R = quaternion_matrix(*a.tcp_pose.orientation)
        v = (np.array(b.tcp_pose.position) - np.array(a.tcp_pose.position)) / ((b.utime - a.utime) * 1e-6)
        assert abs(v @ R[:, 0] - 0.02) < 0.002, f"{v @ R[:, 0]:.4f} m/s along tool x"
        cell.cell.node.publish("SKILL_MODEL", bad)
        # A refused model comes back as its seq in rejected_seq: wait for that, not for a while.
        cell.wait(lambda: cell.statuses[-1].rejected_seq == 2, "the refusal of the bad skill model")
        assert "expected 6 inputs" in cell.statuses[-1].rejection
    finally:
        cell.close()


def test_stale_twist_stream_stops_smoothly(cell):
    cell.run_for(1.0)
    c = CMD()
    c.seq, c.mode, c.speed_scale = 1, CMD.MODE_CARTESIAN_VELOCITY, 1.0
    c.twist = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
    cell.send(c)  # once: the stream then goes stale
    cell.run_for(0.5)
    statuses = [s for s in cell.statuses if s.command_seq == 1]
    speeds, dt = _speeds(statuses)
    assert max(speeds) > 0.01  # it started...
    assert speeds[-5:].max() < 1e-3  # ...and stopped
    assert np.max(np.abs(np.diff(speeds)) / dt[1:]) < 1.5  # within the 1 m/s^2 limit (+ sampling)
    assert any(s.safety_limits & STATUS.LIMIT_COMMAND_TIMEOUT for s in statuses)


def test_keep_in_zone_stops_the_reference(cell):
    cell.run_for(1.0)
    c = CMD()
    c.seq, c.mode = 1, CMD.MODE_CARTESIAN_VELOCITY
    c.twist = [0.0, 0.0, -0.2, 0.0, 0.0, 0.0]  # down, through the table, out of the keep-in box
    for _ in range(60):  # a live stream for 6 s of simulated time
        cell.send(c)
        cell.run_for(0.1)
    last = cell.statuses[-1]
    assert last.tcp_pose.position[2] > -0.05 - 1e-3
    assert any(s.safety_limits & STATUS.LIMIT_WORKSPACE for s in cell.statuses)
    assert min(s.tcp_pose.position[2] for s in cell.statuses) < 0.3  # it did go down first


@pytest.mark.realtime
def test_real_time_mode_holds_tracks_leads_around_the_cylinder_and_refuses_bad_input(payload_file, tmp_path):
    """The same cell with sim_bridge paced by the wall clock (1 kHz), not in lockstep.

    This VM has no real-time kernel: a bare 1 kHz timer loop here stalls for tens of milliseconds
    now and then (bench/README.md). The scene copy therefore gives the emulated amplifier a
    100-cycle watchdog instead of 4, so that a host stall holds the last command rather than
    tripping; the figures are the lockstep tests' bounds, loosened for the jitter."""
    scene = tmp_path / "cylinders_realtime.yaml"
    scene.write_text(paths.scene("cylinders_scenario_1").read_text() + "\nwatchdog_cycles: 100\n")
    config = _config_with_payload(tmp_path, payload_file)
    cell = RecordingCell(tmp_path / "cell", str(scene), config, mode="realtime")
    try:
        cell.run_for(1.0)
        # Hold.
        drift = cell.drift_over(2.0)
        assert drift < 5e-4, f"hold drift {drift * 1e3:.2f} mm in 2 s"
        # Track a joint target.
        q0 = cell.q()
        target = q0 + np.array([0.15, 0.0, 0.0, 0.2, 0.0, 0.3])
        cell.command(CMD.MODE_JOINT_TARGET, joint_target=list(target), speed_scale=0.5)
        cell.run_for(3.0)
        assert cell.statuses[-1].state == STATUS.STATE_DONE
        assert np.max(np.abs(cell.q() - target)) < 3e-3
        # Refuse bad input and keep holding.
        q1 = cell.q()
        seq = cell.command(CMD.MODE_JOINT_TARGET, joint_target=[0.0, float("nan"), 0.0, 0.0, 0.0, 0.0])
        assert cell.statuses[-1].rejected_seq == seq and "non-finite" in cell.statuses[-1].rejection
        cell.command(CMD.MODE_JOINT_TARGET, joint_target=list(q0), speed_scale=0.5)
        cell.run_for(3.0)
        assert np.max(np.abs(cell.q() - q0)) < 3e-3
        # Lead-through: the operator pushes the handle down onto the bar of Table 4.1 scenario I.
        cell.command(CMD.MODE_LEAD_THROUGH)
        cell.run_for(0.5)
        w = lcmtypes.external_wrench_t()
        w.frame, w.force, w.torque = "handle", [0.0, 0.0, -5.0], [0.0, 0.0, 0.0]
        cell.push(w)
        first = len(cell.statuses)
        cell.run_for(1.5)
        push = cell.statuses[first:]
        moved = np.array(push[-1].tcp_pose.position) - np.array(push[0].tcp_pose.position)
        assert moved[2] < -0.02, "the robot did not follow the operator's push"
        assert min(s.clearance for s in push) > 0.0, "the robot reached the cylinder"
        assert any(s.filter_active for s in push), "the filter never acted"
        # A command that misses its cycle on this host is flagged (ALARM_LATE_COMMAND, latched but
        # not stopping the servo); nothing else may be raised and the servo must stay on.
        late = lcmtypes.dsa_status_t.ALARM_LATE_COMMAND
        others = {d.alarm & ~late for d in cell.dsa if d.alarm & ~late}
        assert not others, f"the amplifier raised alarms {others}"
        assert all(d.servo_state == lcmtypes.dsa_status_t.SERVO_ON for d in cell.dsa[-3000:])
    finally:
        cell.close()


def _dsa_status(seq, session=0):
    """An amplifier's status at home, servo on, armed to `session`."""
    s = lcmtypes.dsa_status_t()
    s.utime, s.seq, s.boot_id, s.num_axes = seq * 1000, seq, 0xB007, 6
    s.motor_position = [0.0, 0.0, 0.0, 0.0, -1.5707963 * 80.0, 0.0]
    s.motor_position_counts, s.motor_velocity, s.motor_torque_applied = [0] * 6, [0.0] * 6, [0.0] * 6
    s.servo_state, s.brake_released, s.alarm, s.alarm_text = lcmtypes.dsa_status_t.SERVO_ON, [True] * 6, 0, ""
    s.armed_session = session
    return s


def test_with_a_command_key_commands_must_be_signed_and_dsa_commands_are(tmp_path):
    """rt_controller --command-key: Python signs CONTROLLER_COMMAND and C++ checks it; C++ signs
    DSA_COMMAND and Python checks it (one byte rule, workcell.cell.command_key). An unsigned or
    wrongly signed command is refused and counted; a key file others may read is refused at start."""
    import lcm
    from workcell.bus import private_url
    from workcell.cell import command_key
    from workcell.cell.clients import ControllerClient
    from workcell.node import Node

    key_file = tmp_path / "cell.key"
    key_file.write_bytes(os.urandom(32))
    key_file.chmod(0o644)
    refused = subprocess.run([CONTROLLER, "--command-key", str(key_file)], capture_output=True, text=True, timeout=60)
    assert refused.returncode == 1
    assert f"the command key {key_file} has mode 0644: group or others may use it" in refused.stderr
    key_file.chmod(0o600)
    key = command_key.read_key_file(key_file)

    url = private_url()
    controller = subprocess.Popen([CONTROLLER, "--command-key", str(key_file), "--lcm-url", url],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    node = Node("test", url, follow_sim_clock=False, handle_signals=False)
    signed = ControllerClient(node, keep_statuses=True, key_file=key_file)
    plain = ControllerClient(node)
    commands = []
    node.subscribe("DSA_COMMAND", lcmtypes.dsa_command_t, commands.append)
    # The amplifier: a status every millisecond of wall time, from its own LCM instance.
    done = threading.Event()

    def amplifier():
        bus, seq = lcm.LCM(url), 0
        while not done.wait(0.001):
            seq += 1
            session = signed.status.session if signed.status is not None else 0
            bus.publish("DSA_STATUS", _dsa_status(seq, session).encode())

    ticker = threading.Thread(target=amplifier, daemon=True)
    ticker.start()
    try:
        signed.wait_ready(0.0)
        signed.wait_sim(0.05)
        session = signed.status.session
        assert len(commands) > 10
        for d in commands[-10:]:
            assert d.session == session and d.mac_length == 32
            assert command_key.verify(d, key), "a DSA_COMMAND whose MAC does not verify in Python"

        ack = signed.command(CMD.MODE_HOLD)
        assert ack.taken, ack.rejection
        ack = plain.command(CMD.MODE_HOLD, seq=100)  # each client counts from 1: seqs apart
        assert ack.rejection == "unsigned command: this controller takes only commands signed with the cell's command key"
        c = command_key.sign(lcmtypes.controller_command_t(), os.urandom(32))  # another key
        c.seq = 101
        ack = plain.send(c)
        assert ack.rejection == "bad signature: the command's HMAC-SHA256 does not match the cell's command key"
        signed.wait_sim(0.05)
        assert signed.status.refused_commands == 2
    finally:
        done.set()
        ticker.join()
        controller.send_signal(signal.SIGTERM)
        _, err = controller.communicate(timeout=30)
    assert "rejected" not in err, err  # every packet decoded


def test_a_keyed_cell_runs_signed_and_the_amplifier_refuses_unsigned_commands(tmp_path):
    """rt_controller and sim_bridge with one command key (launch/cell_lockstep.yaml with
    --command-key on both): the cell holds and moves as without a key, every DSA_COMMAND signed;
    an unsigned DSA_COMMAND of the right session is refused by the amplifier (refused_commands)
    and does not reach the motors, and the controller says the amplifier refused it."""
    key_file = tmp_path / "cell.key"
    key_file.write_bytes(os.urandom(32))
    key_file.chmod(0o600)
    text = paths.launch_file("cell_lockstep").read_text()
    text = text.replace('args: [--config, "${controller_config}",',
                        f'args: [--command-key, "{key_file}", --config, "${{controller_config}}",')
    text = text.replace('args: [--scene, "${scene_file}",', f'args: [--command-key, "{key_file}", --scene, "${{scene_file}}",')
    assert text.count(str(key_file)) == 2
    launch = tmp_path / "cell_keyed.yaml"
    launch.write_text(text)
    cell = LockstepCell(str(launch), overrides={"scene_file": paths.scene("empty_cell"), "lockstep_timeout_ms": 200},
                        workdir=tmp_path / "cell", keep_statuses=True, key_file=key_file)
    dsa = []
    cell.node.subscribe("DSA_STATUS", lcmtypes.dsa_status_t, dsa.append)
    try:
        cell.controller.wait_ready(0.5)
        assert cell.controller.status.state != STATUS.STATE_STOPPED, cell.controller.status.safety_text
        assert dsa[-1].servo_state == lcmtypes.dsa_status_t.SERVO_ON and dsa[-1].refused_commands == 0
        q0 = np.array(cell.controller.status.joint_position)
        ack = cell.controller.command(CMD.MODE_JOINT_TARGET, joint_target=list(q0 + 0.1))
        assert ack.taken, ack.rejection
        cell.controller.run_to_done(ack, sim_timeout=5.0)
        # A forger who knows the session but not the key: 1 N.m on motor 1, unsigned.
        forged = lcmtypes.dsa_command_t()
        forged.session, forged.num_axes, forged.mode, forged.servo_on = cell.controller.session, 6, 0, True
        forged.motor_torque, forged.motor_current = [1.0, 0, 0, 0, 0, 0], [0.0] * 6
        forged.brake_release, forged.motor_position_reference = [True] * 6, [0.0] * 6
        for _ in range(50):
            forged.status_seq = dsa[-1].seq
            cell.node.publish("DSA_COMMAND", forged)
            cell.controller.wait_sim(0.002)
        cell.controller.wait_sim(0.05)
        assert 40 <= dsa[-1].refused_commands <= 50, dsa[-1].refused_commands
        assert dsa[-1].servo_state == lcmtypes.dsa_status_t.SERVO_ON and dsa[-1].alarm == 0, dsa[-1].alarm_text
        assert np.max(np.abs(np.array(cell.controller.status.joint_position) - (q0 + 0.1))) < 2e-3
        assert any("refused" in s.safety_text for s in cell.controller.statuses[-200:]), "the controller did not say so"
    finally:
        cell.close()
