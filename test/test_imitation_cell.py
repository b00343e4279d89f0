"""Imitation end to end (thesis section 3.2): sim_bridge's imitation scene in lockstep at real-time
pace, the imitation node on KINECT_SKELETON streaming TELEOP_TARGET into rt_controller, measured
against KINECT_SKELETON_TRUTH. Each scheme runs with and without the 0.1 s delay compensation
(8 s of simulated time each, fresh cells, one seed): the compensation must lower the error, and no
safety limit may be raised."""
import os

import numpy as np
import pytest

from workcell import lcmtypes, paths
from workcell.cell import LockstepCell
from workcell.programming import imitation as im
from workcell.programming import imitation_node

SIM = str(paths.binary_path("sim_bridge"))
CONTROLLER = str(paths.binary_path("rt_controller"))
pytestmark = pytest.mark.skipif(not (os.path.exists(SIM) and os.path.exists(CONTROLLER)), reason="not built")

DURATION = 8.0


def check_clean(figures):
    assert not figures["error"], figures["error"]
    assert figures["samples"] > 500            # 100 Hz statuses over 6 s after the settle
    assert figures["violations"] == [], f"limits violated: {figures['violations']}"
    # A stale stream is no violation (the controller stops smoothly) but a sign the node fell
    # behind: a loaded host may stall it for a while (a fresh-clone run of the whole suite stalled
    # it 0.21 s, 21 of 593 statuses); a node that falls behind all along would be its fault.
    assert figures["stale_statuses"] <= 0.05 * figures["samples"], figures["limits"]
    assert not figures["stopped"]
    assert figures["stream_refused"] == 0
    assert figures["targets"] > 0.9 * 30 * DURATION   # at least one target per 30 Hz skeleton frame
    assert figures["unreadable"] == 0


def test_truth_is_the_undelayed_skeleton(tmp_path):
    """KINECT_SKELETON_TRUTH comes with every KINECT_SKELETON (same seq and time); the tracker's
    frame is the truth of 0.1 s (3 frames at 30 Hz) before, within its noise."""
    seen, truth = {}, {}
    with LockstepCell(imitation_node.LAUNCH, workdir=tmp_path, name="imitation_truth") as cell:
        cell.node.subscribe("KINECT_SKELETON", lcmtypes.skeleton_t, lambda m: seen.__setitem__(m.seq, m))
        cell.node.subscribe("KINECT_SKELETON_TRUTH", lcmtypes.skeleton_t, lambda m: truth.__setitem__(m.seq, m))
        cell.controller.wait_ready()
        cell.controller.wait_sim(2.0)
    common = sorted(set(seen) & set(truth))
    assert len(common) > 50
    for k in common:
        assert seen[k].utime == truth[k].utime and seen[k].frame == truth[k].frame
        assert all(c == 1.0 for c in truth[k].confidence)
    errors = [np.array(seen[k].positions) - np.array(truth[k - 3].positions) for k in common if k - 3 in truth]
    lag_free = np.std(np.concatenate(errors))
    moved = np.std(np.concatenate([np.array(seen[k].positions) - np.array(truth[k].positions) for k in common]))
    print(f"seen - truth 3 frames before: std {lag_free * 1e3:.2f} mm; seen - truth now: {moved * 1e3:.2f} mm")
    assert lag_free < 0.003            # the scene's 2 mm noise, nothing else
    assert moved > 2 * lag_free        # the latency is visible against the truth of the same frame


def test_kinematic_scheme_compensation_and_no_limits(tmp_path):
    runs = imitation_node.run_both("kinematic", DURATION, tmp_path)
    c, u = runs["compensated"], runs["uncompensated"]
    for r in (c, u):
        check_clean(r)
    print(f"kinematic TCP error p50/p99: compensated {c['tcp_error_p50_m'] * 1e3:.1f}/{c['tcp_error_p99_m'] * 1e3:.1f} mm, "
          f"uncompensated {u['tcp_error_p50_m'] * 1e3:.1f}/{u['tcp_error_p99_m'] * 1e3:.1f} mm")
    assert c["tcp_error_p50_m"] * 1.3 < u["tcp_error_p50_m"]
    # 20 s runs measure p50 14.5 mm (22.5 before the 100 Hz prediction and the stream profile)
    assert c["tcp_error_p50_m"] < 0.020
    assert all(cj <= uj for cj, uj in zip(c["rms_rad"][:3], u["rms_rad"][:3]))


def test_dynamic_scheme_compensation_and_no_limits(tmp_path):
    runs = imitation_node.run_both("dynamic", DURATION, tmp_path)
    c, u = runs["compensated"], runs["uncompensated"]
    if "refused the stream mode" in (c["error"] or ""):
        pytest.skip(f"rt_controller has no MODE_LQ_TRACKING yet: {c['error']}")
    for r in (c, u):
        check_clean(r)
    ratio = [u["rms_rad"][j] / c["rms_rad"][j] for j in (1, 2)]
    print(f"dynamic RMS J2/J3: compensated {c['rms_rad'][1]:.4f}/{c['rms_rad'][2]:.4f} rad, uncompensated "
          f"{u['rms_rad'][1]:.4f}/{u['rms_rad'][2]:.4f} rad, ratio {ratio[0]:.1f}/{ratio[1]:.1f}")
    # 20 s runs measure 0.0138 / 0.0310 rad and 5.0x / 2.75x (tools/workcell imitate; 8 s here:
    # 0.0134 / 0.0263, 5.3x / 3.4x); the bounds leave room for the seed's luck.
    assert ratio[0] > 3.5 and ratio[1] > 2.0
    assert c["rms_rad"][1] < 0.020 and c["rms_rad"][2] < 0.040
    # The joints the scheme does not drive stay at home.
    assert max(c["rms_rad"][j] for j in (0, 3, 4, 5)) < 0.01
