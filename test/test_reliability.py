"""Reliability of the running cell, at small seeded sizes (the full sizes and the figures:
`tools/workcell bench reliability`, whose machinery this is — bench/bench_reliability.py):

- a flood of bad packets on every channel of docs/channels.md leaves every process alive, each
  receiver gets its sender's messages as before (its own count, by seq), and every process
  reports what it refused;
- kill -9 of rt_controller: the amplifier's watchdog stops the arm within 20 cycles of the last
  command, a new controller does not move it until an explicit re-arm (alarm_reset), which arms
  the amplifier to the new session;
- kill -9 of sim_bridge: the controller lives on, stops on the new amplifier's boot id until an
  explicit reset, and holds without a jump;
- kill -9 of a Python node (the planner): the cell holds, a restarted planner answers;
- kill -9 of the logger (workcell_logger) under `tools/workcell log`: every whole event reads back, a cut last event
  is reported as truncation, no seq gap inside;
- the tools' file writers (skill model, demonstration index, grasp templates, and ft_calibrate's
  payload file in C++) killed at a random byte of the write or a random moment leave the old file
  or the new one, never a partial one.

Each cell has its own private LCM URL (ttl=0)."""
import random
import sys

import numpy as np
import pytest

from workcell import _core, paths

sys.path.insert(0, str(paths.ROOT / "bench"))
import bench_reliability as rel  # noqa: E402

pytestmark = pytest.mark.skipif(not (paths.binary_path("sim_bridge").exists()
                                     and paths.binary_path("rt_controller").exists()), reason="not built")

GEAR = np.array(_core.RobotModel.load_default().gear_ratio)


def test_a_flood_of_bad_packets_on_every_channel_leaves_the_cell_running(tmp_path):
    r = rel.flood(tmp_path, mode="lockstep", seconds=3.0, rate=2000, seed=3, before=1.5, with_planner=True)
    assert r.processes == {"rt_controller": True, "sim_bridge": True, "planner": True}, rel.flood_text(r)
    assert r.exit_codes == {"rt_controller": 0, "sim_bridge": 0, "planner": 0}, rel.flood_text(r)
    assert sum(r.sent["kinds"].values()) == r.sent["sent"] > 4000
    assert all(r.sent["kinds"][kind] > 0 for kind in rel.PACKET_KINDS), r.sent["kinds"]
    assert set(r.sent["channels"]) == set(rel.cell_channels())
    # Each receiver's own count of its sender's seq: what it got during the flood, against before.
    assert {"rt_controller <- DSA_STATUS", "sim_bridge <- DSA_COMMAND"} <= set(r.receivers)
    for name, (before, during) in r.receivers.items():
        assert during >= 0.99 * before, f"{name}: {during:.4f} of its sender's messages, {before:.4f} before"
    assert r.cycles_per_s[1] >= 0.99 * r.cycles_per_s[0] and r.ticks_without_command[1] == 0
    # Every process says what it refused, on the channels it listens to: what was sent there, less
    # what a busy host's socket buffer may have dropped before the process saw it (here: none).
    sent = r.sent["channels"]
    for process, channel in (("rt_controller", "CONTROLLER_COMMAND"), ("rt_controller", "DSA_STATUS"),
                             ("rt_controller", "OBSTACLES"), ("sim_bridge", "DSA_COMMAND"),
                             ("sim_bridge", "OPERATOR_WRENCH")):
        assert 0.9 * sent[channel] <= r.refusals[process].get(channel, 0) <= sent[channel], (process, channel, r.refusals)
    assert r.refusals["planner"]["packets_refused"] > 0
    assert r.controller_undecodable > 0


def test_kill_controller_stops_the_arm_and_a_new_one_needs_an_explicit_rearm(tmp_path):
    rng = random.Random(5)
    with rel.SplitCell(overrides=rel.cell_overrides(), workdir=tmp_path) as cell:
        cell.controller.wait_ready()
        runs = [rel.kill_controller(cell, rng, GEAR) for _ in range(2)]
    for r in runs:
        assert 0 < r.stop_cycles <= 20, r
        assert r.stayed_stopped and r.moved_before_rearm < 1e-3, r
        assert r.rearmed, r
        before, after = r.sessions
        assert before and after and before != after, r   # armed to the new controller's session


def test_kill_emulator_leaves_the_controller_alive_until_an_explicit_reset_without_a_jump(tmp_path):
    rng = random.Random(6)
    with rel.SplitCell(overrides=rel.cell_overrides(), workdir=tmp_path) as cell:
        cell.controller.wait_ready()
        runs = [rel.kill_emulator(cell, rng) for _ in range(2)]
    for r in runs:
        assert r.controller_alive, r
        assert r.stopped_for_reset and "amplifier restarted" in r.safety_text, r
        assert r.reference_jump < 1e-2 and r.peak_speed < 1e-2, r
        assert r.rearmed and r.moved_after_reset < 1e-3, r


def test_kill_planner_node_the_cell_holds_and_a_restarted_one_answers(tmp_path):
    rng = random.Random(7)
    with rel.SplitCell(overrides=rel.cell_overrides(max_speed=1), workdir=tmp_path,
                       extra=[("planning", "planner", {})]) as cell:
        cell.controller.wait_ready()
        r = rel.kill_planner(cell, rng, 10)
    assert r.cell_held and r.answered_after, r


def test_kill_logger_leaves_a_log_of_whole_events(tmp_path):
    rng = random.Random(8)
    with rel.SplitCell(overrides=rel.cell_overrides(max_speed=1), workdir=tmp_path) as cell:
        cell.controller.wait_ready()
        runs = [rel.kill_logger(cell, rng, tmp_path / "logs") for _ in range(2)]
    for r in runs:
        assert r.events > 0 and r.skipped_bytes == 0 and r.undecodable == 0 and r.seq_gaps == 0, r


@pytest.mark.parametrize("writer", list(rel.WRITERS))
def test_a_killed_writer_leaves_the_old_file_or_the_new_one(tmp_path, writer):
    rng = random.Random(9)
    runs = [rel.kill_writer(writer, tmp_path, rng, index) for index in (1, 2)]   # SIGXFSZ at a byte, SIGKILL
    assert runs[0].killed, runs[0]   # the byte limit lies inside the new file: the writer died in it
    for r in runs:
        assert not r.corrupt, f"{r.how}: {r.outcome}"


def test_a_killed_ft_calibrate_leaves_the_old_payload_file(tmp_path):
    """The C++ writer: killed by the kernel at a random byte of the payload file it writes."""
    rng = random.Random(10)
    with rel.SplitCell(overrides=rel.cell_overrides(lockstep_timeout_ms=100), workdir=tmp_path) as cell:
        cell.controller.wait_ready()
        r = rel.kill_ft_calibrate(cell, tmp_path / "payload", rng, 0)
    assert r.killed and not r.corrupt, f"{r.how}: {r.outcome}"
