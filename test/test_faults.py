"""Fault injection through the running cell (sim_bridge --faults, docs/faults.md): rt_controller and
sim_bridge in lockstep, each test with one fault file, and what must happen stated with it. The
faults are seeded and counted on servo cycles, so each run is the same run."""
import os
import re

import numpy as np
import pytest

from workcell import lcmtypes, paths
from workcell.cell import LockstepCell
from workcell.cell.clients import Waiting

SIM = str(paths.binary_path("sim_bridge"))
CONTROLLER = str(paths.binary_path("rt_controller"))
pytestmark = pytest.mark.skipif(not (os.path.exists(SIM) and os.path.exists(CONTROLLER)), reason="not built")

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t
DSA = lcmtypes.dsa_status_t


class FaultCell:
    """The lockstep cell with a fault file; every DSA_STATUS and CONTROLLER_STATUS kept, and on
    request every FT_WRENCH or a camera's frames."""

    def __init__(self, tmp_path, faults, scene="empty_cell", controller_config=None, also=(), lockstep_timeout_ms=200,
                 max_speed=0):
        tmp_path.mkdir(parents=True, exist_ok=True)
        path = tmp_path / "faults.yaml"
        path.write_text(faults)
        overrides = {"scene_file": paths.scene(scene), "lockstep_timeout_ms": lockstep_timeout_ms, "faults": path,
                     "max_speed": max_speed}
        if controller_config:
            overrides["controller_config"] = controller_config
        self.dsa, self.extra = [], {}
        self.cell = LockstepCell(overrides=overrides, workdir=tmp_path / "cell", keep_statuses=True)
        self.cell.node.subscribe("DSA_STATUS", DSA, self.dsa.append)
        for channel, kind in also:
            self.extra[channel] = []
            self.cell.node.subscribe(channel, kind, self.extra[channel].append)
        self.controller = self.cell.controller
        self.statuses = self.controller.statuses
        self.waiting = Waiting(self.cell.node, self.cell.check_alive, self.sim_time)
        self.sim_err = None

    def sim_time(self):
        return self.dsa[-1].utime * 1e-6 if self.dsa else 0.0

    def run_until(self, t):
        self.waiting.wait(lambda: self.sim_time() >= t, f"the emulator did not reach {t} s")

    def tcp(self):
        return np.array(self.statuses[-1].tcp_pose.position)

    def close(self):
        """Stops the cell; sim_bridge's output (its fault counts are in its last lines)."""
        self.cell.close()
        self.sim_err = self.cell.output("sim_bridge")
        return self.sim_err

    def watchdog_cycles(self):
        """The amplifier's watchdog as sim_bridge states it at start (after close(): the output
        file is complete only then)."""
        m = re.search(r"amplifier watchdog: trips after more than (\d+) cycles", self.sim_err or "")
        assert m, (self.sim_err or "")[-2000:]
        return int(m.group(1))


def bus_counts(sim_err, channel):
    """sim_bridge's closing count of the faults on `channel`."""
    m = re.search(rf"bus faults on {channel} \(\w+\): (\d+) messages, (\d+) lost \((\d+) at random, (\d+) in bursts\), "
                  rf"(\d+) duplicated, (\d+) delayed, (\d+) reordered", sim_err)
    assert m, sim_err[-2000:]
    keys = ("messages", "lost", "random", "burst", "duplicated", "delayed", "reordered")
    return dict(zip(keys, map(int, m.groups())))


@pytest.fixture
def cells():
    opened = []
    yield opened.append
    for c in opened:
        c.close()


def test_five_percent_command_loss_trips_no_watchdog_while_holding_and_moving(tmp_path, cells):
    """5 % of the controller's DSA_COMMANDs lost at random over 5*10^4 lockstep cycles: the
    amplifier holds the last command through each gap, so no watchdog trip, and the arm still
    reaches its targets. (With watchdog_cycles 4 a trip needs 5 consecutive losses: p = 0.05^5
    per cycle, 0.016 expected trips in this run; the seed gives none. Over 10^6 cycles 0.3 would be
    expected, and each would be a true 5-cycle silence: the bench states that figure.)"""
    cell = FaultCell(tmp_path, "seed: 3\nbus:\n  DSA_COMMAND: {loss: 0.05}\n")
    cells(cell)
    cell.run_until(1.0)
    q0 = np.array(cell.statuses[-1].joint_position)
    offsets = [np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.5]), np.zeros(6)]
    t = 1.0
    while t < 49.0:  # back and forth, 4 s per leg
        target = q0 + offsets[int(t // 4) % 2]
        cell.controller.command(CMD.MODE_JOINT_TARGET, joint_target=list(target), speed_scale=1.0)
        t += 4.0
        cell.run_until(t)
        assert cell.statuses[-1].state == STATUS.STATE_DONE, cell.statuses[-1].safety_text
        assert np.max(np.abs(np.array(cell.statuses[-1].joint_position) - target)) < 2e-3
    cell.run_until(50.0)
    sim_err = cell.close()
    assert not any(d.alarm & DSA.ALARM_WATCHDOG for d in cell.dsa), next(d.alarm_text for d in cell.dsa if d.alarm)
    assert all(d.servo_state == DSA.SERVO_ON for d in cell.dsa[-1000:])
    n = bus_counts(sim_err, "DSA_COMMAND")
    print(f"\n5 % command loss: {n['random']} of {n['messages']} commands lost, 0 watchdog trips")
    assert n["messages"] >= 50000
    assert abs(n["random"] - 0.05 * n["messages"]) < 5 * np.sqrt(0.05 * 0.95 * n["messages"]), n
    # Lockstep did not wait for the lost commands: waiting, each would have run into the lockstep
    # timeout (a tick "without a command"); a loaded host may still stall the controller now and then.
    timeouts = int(re.search(r"ticks without a command (\d+)", sim_err).group(1))
    assert timeouts < 0.01 * n["random"], f"{timeouts} lockstep timeouts for {n['random']} lost commands"


def test_a_burst_of_lost_commands_trips_the_watchdog_at_exactly_the_configured_count(tmp_path, cells):
    """Bursts of consecutive lost DSA_COMMANDs, nothing else lost: the amplifier tolerates
    watchdog_cycles cycles without a command (its configuration, as sim_bridge states it) and
    trips on the next one: a burst of watchdog_cycles - 1 and of watchdog_cycles holds, one of
    watchdog_cycles + 1 trips, in the status of the cycle after the last lost command."""
    w = 4  # the scene's watchdog_cycles (default); checked against sim_bridge's statement below
    # A lockstep tick advances without a command when none comes within the timeout; a host that
    # stalls the controller that long inside a burst adds a cycle to it (one fresh-machine run
    # tripped on the burst of w). Lost commands end the wait at once, so a long timeout costs nothing.
    cell = FaultCell(tmp_path, f"bus:\n  DSA_COMMAND:\n    bursts: [{{at: 1.0, count: {w - 1}}}, {{at: 1.5, count: {w}}}, "
                               f"{{at: 2.0, count: {w + 1}}}]\n", lockstep_timeout_ms=5000, max_speed=1)
    cells(cell)
    cell.run_until(1.9)
    # At real-time pace (max_speed=1): unpaced, a loaded host let this node fall behind the 1 kHz
    # statuses and drop hundreds, and run_until overshot the third burst. The emulator still runs
    # on while this process looks, so the first two bursts are judged on the statuses before the
    # third one, at 2.0 s.
    before = [d for d in cell.dsa if d.utime < 1_950_000]
    early = [(d.seq, d.alarm_text) for d in before if d.alarm & DSA.ALARM_WATCHDOG][:1]
    assert not early, f"a burst of up to watchdog_cycles tripped: {early}"
    assert before[-1].servo_state == DSA.SERVO_ON
    cell.run_until(2.3)
    tripped = [d for d in cell.dsa if d.alarm & DSA.ALARM_WATCHDOG]
    assert tripped, "a burst of watchdog_cycles + 1 did not trip"
    # Commands answering statuses 2000 .. 2000 + w are lost; the update of cycle 2000 + w is the
    # (w + 1)-th without one and trips: the status of cycle 2000 + w + 1 shows it.
    by_seq = {d.seq: d for d in cell.dsa}
    assert 2000 + w in by_seq and 2000 + w + 1 in by_seq, "the test's node missed the statuses around the trip"
    assert not by_seq[2000 + w].alarm & DSA.ALARM_WATCHDOG and by_seq[2000 + w + 1].alarm & DSA.ALARM_WATCHDOG, tripped[0].seq
    assert f"no command for {w + 1} cycles" in tripped[0].alarm_text
    assert tripped[-1].servo_state == DSA.SERVO_ALARM
    assert cell.statuses[-1].state == STATUS.STATE_STOPPED
    n = bus_counts(cell.close(), "DSA_COMMAND")
    assert cell.watchdog_cycles() == w  # read once sim_bridge's output is complete
    assert n["burst"] == 3 * w and n["random"] == 0


def test_duplicated_and_reordered_statuses_are_not_acted_on(tmp_path, cells):
    """5 % of DSA_STATUS duplicated and 5 % held back behind the next one (a reordering): every
    such copy is older than or as old as one the controller had, and it must not run a servo cycle
    on it (rt_controller ignores a DSA_STATUS whose seq is not newer and counts it in
    stale_dsa_status). The arm holds, the amplifier sees no late or bad command, and the
    controller's statuses never go back in seq."""
    cell = FaultCell(tmp_path, "seed: 5\nbus:\n  DSA_STATUS: {duplicate: 0.05, reorder: 0.05}\n")
    cells(cell)
    cell.run_until(1.0)
    start = cell.tcp()
    cell.run_until(4.0)
    drift = float(np.linalg.norm(cell.tcp() - start))
    last = cell.statuses[-1]
    n = bus_counts(cell.close(), "DSA_STATUS")
    stale = n["duplicated"] + n["reordered"]
    print(f"\nstatus faults: {n['duplicated']} duplicated, {n['reordered']} reordered; controller's stale_dsa_status "
          f"{getattr(last, 'stale_dsa_status', None)}")
    assert stale > 200, n
    assert hasattr(last, "stale_dsa_status"), "controller_status_t has no stale_dsa_status"
    # Never more than the bus made. Fewer by what came after the last status this node received
    # (on a loaded host it lags the cell by up to tens of cycles: 313 of 386 seen once).
    assert 0.5 * stale <= last.stale_dsa_status <= stale, f"controller counted {last.stale_dsa_status} stale, bus made {stale}"
    seqs = [s.seq for s in cell.statuses]
    assert all(b >= a for a, b in zip(seqs, seqs[1:])), "a controller status went back in seq"
    assert not any(d.alarm for d in cell.dsa), {d.alarm_text for d in cell.dsa if d.alarm}
    assert drift < 1e-4, f"hold drift {drift * 1e3:.3f} mm"


def _payload_file(tmp_path, sim_err):
    """The tool's payload as the emulator states it (what ft_calibrate identifies), no bias."""
    line = next(l for l in sim_err.splitlines() if "beyond the F/T sensor" in l)
    mass = float(line.split("mass ")[1].split(" kg")[0])
    com = [float(x) for x in line.split("(")[1].split(")")[0].split(",")]
    path = tmp_path / "payload.yaml"
    path.write_text(f"gravity_force: [0, 0, {-mass * 9.81}]\nmass: {mass}\ncom: {com}\nforce_bias: [0, 0, 0]\n"
                    "torque_bias: [0, 0, 0]\nforce_residual_rms: 0\ntorque_residual_rms: 0\nposes: 3\n")
    config = tmp_path / "controller.yaml"
    config.write_text(open(paths.CONTROLLER_CONFIG).read() + f"\npayload_file: {path}\n")
    return config


@pytest.fixture(scope="module")
def compensated(tmp_path_factory):
    """The controller's configuration with the tool's payload, from one short run of the cell."""
    tmp_path = tmp_path_factory.mktemp("payload")
    probe = FaultCell(tmp_path / "probe", "{}\n")
    try:
        probe.run_until(0.1)
    finally:
        sim_err = probe.close()
    return _payload_file(tmp_path, sim_err)


def _lead_through_cell(tmp_path, faults, config):
    """A cell in lead-through from 1.5 s with the tool's weight compensated, and the fault file. At
    real-time pace: the tests read every FT_WRENCH, and a Python node behind an unpaced lockstep
    cell loses whole stretches of the 1 kHz channels (once all 200 samples of a 0.2 s window)."""
    cell = FaultCell(tmp_path, faults, controller_config=config, also=[("FT_WRENCH", lcmtypes.wrench_t)], max_speed=1)
    cell.run_until(1.0)
    cell.controller.command(CMD.MODE_LEAD_THROUGH)
    cell.run_until(1.5)
    return cell


def _path(cell, t0, t1):
    return np.array([s.tcp_pose.position for s in cell.statuses if t0 <= s.utime * 1e-6 < t1])


def test_ft_bias_step_and_noise_burst_in_lead_through_do_not_run_away(tmp_path, cells, compensated):
    """Lead-through with the tool's weight compensated. An F/T bias step of 1.5 N (inside the 2 N
    deadband) moves nothing: under 1 mm in 1 s. A second step to 4 N reads as an operator's
    push: the arm follows at no more than the admittance speed, 0.07 m/(N s) x (4 - 2) N = 0.14
    m/s (+10 %), and stops within 0.5 s when the bias goes back (a step of -4 N). A noise burst
    of sigma 3 N per axis for 0.3 s (beyond the deadband most samples) moves the arm less than
    5 mm and it is still afterwards."""
    faults = """ft_sensor:
  - {kind: bias_step, at: 2.0, force: [0, 1.5, 0]}
  - {kind: bias_step, at: 3.0, force: [0, 2.5, 0]}
  - {kind: bias_step, at: 4.0, force: [0, -4.0, 0]}
  - {kind: noise_burst, at: 5.0, duration: 0.3, force_sigma: 3.0}
"""
    cell = _lead_through_cell(tmp_path, faults, compensated)
    cells(cell)
    cell.run_until(7.0)
    cell.close()
    assert all(s.state != STATUS.STATE_STOPPED for s in cell.statuses if s.utime * 1e-6 > 1.5)
    still = _path(cell, 2.0, 3.0)
    inside = float(np.max(np.linalg.norm(still - still[0], axis=1)))
    assert inside < 1e-3, f"a bias inside the deadband moved the TCP {inside * 1e3:.2f} mm"
    pushed = [s for s in cell.statuses if 3.0 <= s.utime * 1e-6 < 4.0]
    p = np.array([s.tcp_pose.position for s in pushed])
    speeds = np.linalg.norm(np.diff(p, axis=0), axis=1) / (np.diff([s.utime for s in pushed]) * 1e-6)
    print(f"\nbias: inside the deadband {inside * 1e3:.3f} mm; 4 N: peak {speeds.max():.3f} m/s")
    assert 0.1 < speeds.max() < 0.14 * 1.1, f"peak {speeds.max():.3f} m/s for a 4 N bias"
    after = _path(cell, 4.5, 5.0)
    assert np.linalg.norm(after[-1] - after[0]) < 1e-3, "the arm did not stop when the bias went back"
    noisy = _path(cell, 5.0, 7.0)
    moved = float(np.max(np.linalg.norm(noisy - noisy[0], axis=1)))
    print(f"noise burst: moved {moved * 1e3:.2f} mm")
    assert moved < 5e-3, f"the noise burst moved the TCP {moved * 1e3:.1f} mm"
    settled = _path(cell, 6.0, 7.0)
    assert np.linalg.norm(settled[-1] - settled[0]) < 1e-3
    noisy_samples = [w for w in cell.extra["FT_WRENCH"] if 5.0 <= w.utime * 1e-6 < 5.3]
    assert np.std([w.force[0] for w in noisy_samples]) > 2.0  # the burst was there
    assert "F/T samples biased" in cell.sim_err


def test_ft_saturation_reaches_the_controller_with_its_flags(tmp_path, cells, compensated):
    """The sensor's z axis saturates for 0.2 s during lead-through: FT_WRENCH reads Fz at the range
    limit (Mini45: 290 N) with saturated[2] set and no other flag, as the gauge does. rt_controller
    takes a saturated sample for no measurement: lead-through stops smoothly instead of yielding
    to 290 N (taken as a push, it moved the tool 4 cm at 0.19 m/s), and its status says
    LIMIT_FORCE "F/T sensor saturated (fz ...)" while it lasts."""
    faults = "ft_sensor:\n  - {kind: saturation, at: 2.0, duration: 0.2, axes: [fz]}\n"
    cell = _lead_through_cell(tmp_path, faults, compensated)
    cells(cell)
    cell.run_until(3.0)
    cell.close()
    during = [w for w in cell.extra["FT_WRENCH"] if 2_000_000 <= w.utime < 2_200_000]  # cycles 2000 .. 2199
    # This test's own node may drop some of the 1 kHz samples on a loaded host (101 of 200 seen in
    # one CI run); what matters is that every one it sees in the window is saturated.
    assert len(during) >= 20
    assert all(abs(w.force[2]) == 290.0 and list(w.saturated) == [False, False, True, False, False, False] for w in during)
    assert not any(any(w.saturated) for w in cell.extra["FT_WRENCH"] if w.utime >= 2_200_000)
    path = _path(cell, 2.0, 3.0)
    moved = float(np.max(np.linalg.norm(path - path[0], axis=1)))
    window = [s for s in cell.statuses if 2.0 <= s.utime * 1e-6 < 3.0]
    p = np.array([s.tcp_pose.position for s in window])
    speeds = np.linalg.norm(np.diff(p, axis=0), axis=1) / (np.diff([s.utime for s in window]) * 1e-6)
    print(f"\nsaturation: TCP moved {moved * 1e3:.1f} mm, peak {speeds.max():.3f} m/s, "
          f"states {sorted({s.state for s in window})}, limits {sorted({s.safety_limits for s in window})}")
    assert moved < 3e-3, f"the saturated samples moved the TCP {moved * 1e3:.1f} mm"
    flagged = [s for s in window if s.utime < 2_200_000 and s.safety_limits & lcmtypes.controller_status_t.LIMIT_FORCE]
    assert flagged and all("F/T sensor saturated (fz" in s.safety_text for s in flagged)
    assert not any(s.safety_limits & lcmtypes.controller_status_t.LIMIT_FORCE for s in window if s.utime >= 2_300_000)


def test_encoder_jump_trips_the_amplifier_and_stops_the_controller(tmp_path, cells):
    """A one-cycle jump of 2^18 counts (a quarter turn of the 2^20-count encoder, a flipped count
    bit) on motor 2 while holding; the arm itself does not move. The amplifier measures speed from
    the count difference: 1650 rad/s at the motor, 13.7 rad/s at the joint, above its trip level,
    so it latches ALARM_OVERSPEED in the status of that very cycle and brakes; the controller sees
    the alarm and stops (STATE_STOPPED, LIMIT_DSA_ALARM). The arm moves less than 1 mm."""
    jump = 1 << 18
    # No command is lost here, so the lockstep tick may wait long for the controller: a host that
    # stalls it past 200 ms for five ticks would trip the watchdog before the jump.
    cell = FaultCell(tmp_path, f"encoder:\n  - {{kind: jump, at: 2.0, axis: 2, counts: {jump}}}\n",
                     lockstep_timeout_ms=2000)
    cells(cell)
    cell.run_until(1.9)
    before = cell.tcp()
    assert not any(d.alarm for d in cell.dsa)
    cell.run_until(2.5)
    cell.close()
    glitch = next(d for d in cell.dsa if d.seq == 2000)
    assert glitch.motor_position_counts[1] - next(d for d in cell.dsa if d.seq == 1999).motor_position_counts[1] == jump
    alarmed = [d for d in cell.dsa if d.alarm]
    assert alarmed and alarmed[0].seq <= 2001, f"first alarm at {alarmed[0].seq if alarmed else None}"
    print(f"\nencoder jump: alarm {alarmed[0].alarm} at cycle {alarmed[0].seq}: {alarmed[0].alarm_text}")
    assert alarmed[0].alarm & (DSA.ALARM_OVERSPEED | DSA.ALARM_FOLLOWING_ERROR)
    assert cell.dsa[-1].servo_state == DSA.SERVO_ALARM
    assert cell.statuses[-1].state == STATUS.STATE_STOPPED
    assert cell.statuses[-1].safety_limits & STATUS.LIMIT_DSA_ALARM
    assert np.linalg.norm(cell.tcp() - before) < 1e-3


def test_encoder_freeze_mid_move_trips_the_amplifier_by_the_end_of_the_freeze(tmp_path, cells):
    """Motor 1's encoder frozen for 50 ms while joint 1 moves at its speed limit (3.2 rad/s): the
    controller sees the joint stand still and pushes on; the amplifier reads the truth again when
    the freeze ends, a catch-up of the whole 50 ms of motion in one cycle, far above its overspeed
    level. Its alarm (ALARM_OVERSPEED, or ALARM_FOLLOWING_ERROR earlier where the amplifier has a
    following-error limit below the error the freeze builds up) latches no later than the status
    of the first cycle after the freeze, the brakes close and the controller stops."""
    # Paced at real time: the move must be under way 150 ms of simulated time after the command is
    # sent, which an unpaced lockstep can outrun while a loaded host delays this process.
    cell = FaultCell(tmp_path, "encoder:\n  - {kind: freeze, at: 1.2, duration: 0.05, axis: 1}\n", max_speed=1)
    cells(cell)
    cell.run_until(1.0)
    q0 = np.array(cell.statuses[-1].joint_position)
    cell.controller.command(CMD.MODE_JOINT_TARGET, joint_target=list(q0 + [1.5, 0, 0, 0, 0, 0]), speed_scale=1.0)
    cell.run_until(2.0)
    cell.close()
    moving = [d for d in cell.dsa if 1150 <= d.seq < 1200]
    assert moving and min(abs(d.motor_velocity[0]) for d in moving) > 100, "joint 1 was not moving when the freeze began"
    alarmed = [d for d in cell.dsa if d.alarm]
    assert alarmed, "no alarm"
    first = alarmed[0]
    print(f"\nencoder freeze: alarm {first.alarm} at cycle {first.seq}: {first.alarm_text}")
    assert first.seq <= 1250, f"first alarm at cycle {first.seq}"
    assert first.alarm & (DSA.ALARM_OVERSPEED | DSA.ALARM_FOLLOWING_ERROR)
    assert cell.dsa[-1].servo_state == DSA.SERVO_ALARM
    assert cell.statuses[-1].state == STATUS.STATE_STOPPED


def test_camera_frame_drops_are_gaps_and_the_cell_goes_on(tmp_path, cells):
    """The Kinect's frames dropped for 0.5 s: no frame is published in the window, the frames
    after it carry on with seq advanced by the frames lost (a gap the receiver counts), sim_bridge
    counts the same number, and the controller holds throughout."""
    cell = FaultCell(tmp_path, "cameras:\n  - {at: 1.0, duration: 0.5, camera: KINECT}\n", scene="kinect_obstacles",
                     also=[("KINECT_RGB", lcmtypes.image_t)])
    cells(cell)
    cell.run_until(0.5)
    start = cell.tcp()
    cell.run_until(2.5)
    drift = float(np.linalg.norm(cell.tcp() - start))
    sim_err = cell.close()
    frames = cell.extra["KINECT_RGB"]
    assert not [f for f in frames if 1.0 <= f.utime * 1e-6 < 1.5]
    assert any(f.utime * 1e-6 > 2.0 for f in frames), "frames did not resume"
    seqs = [f.seq for f in frames]
    gaps = sum(b - a - 1 for a, b in zip(seqs, seqs[1:]))
    dropped = int(re.search(r"camera KINECT: .* (\d+) frames dropped by the fault plan", sim_err).group(1))
    assert dropped == 15  # 30 Hz for 0.5 s
    assert gaps >= dropped
    assert drift < 1e-4
