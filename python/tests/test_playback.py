"""workcell.view.playback without a browser: seek(T) builds the state the log knew at T (joints, the
executed path's window, heartbeats), playing forward equals seeking, the jump-to list, the GUI's
callbacks on a viser server, and damaged logs played up to the damage with the damage named.
(The browser side: test/test_view_playback.py.)
"""
import math
import sys
import time

import numpy as np
import pytest

from workcell import lcmtypes, logfile, paths
from workcell.logfile import LogTruncatedWarning
from workcell.view import playback as playback_module
from workcell.view.playback import Playback

sys.path.insert(0, str(paths.ROOT / "bench"))
import bench_view  # noqa: E402  (the synthetic cell log)

SECONDS = 6.0


class StandInScene:
    """What Playback needs of a SceneView: draw(state), and what it drew."""

    def __init__(self):
        self.drawn = []

    def draw(self, state):
        self.drawn.append((state, dict(state.versions)))

    def robot_joints_shown(self):
        return None if not self.drawn or self.drawn[-1][0].joints is None else self.drawn[-1][0].joints.copy()


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("playback") / "cell.lcm"
    bench_view.write_cell_log(path, seconds=SECONDS, cloud_points=300, event_period_s=2.0)
    return path


@pytest.fixture(scope="module")
def statuses(log_path):
    return logfile.read_channel(log_path, "CONTROLLER_STATUS")


@pytest.fixture
def playback(log_path, robot):
    with Playback(None, StandInScene(), log_path, robot, gui=False) as p:
        yield p


def logged_joints(statuses, t):
    i = int(np.searchsorted(statuses.times, t, side="right")) - 1
    return np.array(statuses.messages[i].joint_position), statuses.messages[i]


@pytest.mark.parametrize("t", [0.00015, 0.005, 1.234, 3.0, 5.999])
def test_seek_shows_the_latest_status_at_or_before_t(playback, statuses, t):
    state = playback.seek(t)
    expected, msg = logged_joints(statuses, t)
    np.testing.assert_array_equal(state.joints, expected)
    np.testing.assert_array_equal(playback.scene.robot_joints_shown(), expected)
    assert state.status.seq == msg.seq and playback.time == t
    assert playback.scene.drawn[-1][0] is state


def test_seek_clamps_to_the_log_and_keeps_the_paths_window(playback, statuses, robot):
    state = playback.seek(-3.0)
    assert state is playback.state and playback.time == 0.0
    assert state.joints is None and playback.scene.robot_joints_shown() is None   # 150 µs before the first status
    state = playback.seek(1e9)
    assert playback.time == playback.duration == pytest.approx(SECONDS - 0.001, abs=1e-3)
    np.testing.assert_array_equal(state.joints, statuses.messages[-1].joint_position)
    path = state.executed_tcp                       # the window from the start of the log here
    step = math.ceil(len(statuses) / playback_module.PATH_STATUSES)   # every step-th status, the last kept
    first = (len(statuses) - 1) % step
    np.testing.assert_allclose(path[0], statuses.messages[first].tcp_pose.position, atol=1e-9)
    np.testing.assert_allclose(path[-1], statuses.messages[-1].tcp_pose.position, atol=1e-9)
    short = Playback(None, StandInScene(), playback.index.path, robot, gui=False,
                     state_options={"path_seconds": 1.0})
    with short:
        path = short.seek(5.0).executed_tcp
        tcp_4 = statuses.messages[int(np.searchsorted(statuses.times, 4.0))].tcp_pose.position
        assert np.linalg.norm(path[0] - tcp_4) < 0.01   # starts 1 s back, not at the log's start


def test_heartbeats_of_every_node_and_the_frames_placed_cloud(playback):
    state = playback.seek(5.5)
    assert set(state.heartbeats) == {"planner", "perception", "grasping", "learner"}
    assert state.heartbeats["planner"][1].state == lcmtypes.node_status_t.STATE_STOPPING
    assert state.camera_cloud is not None and len(state.camera_cloud.xyz) == 300
    assert state.obstacles is not None and len(state.obstacles) == 3
    assert state.plan is not None and state.grasps is not None
    assert state.refused == {} and playback.undecodable == {}


def test_a_fresh_state_is_drawn_whole(playback):
    playback.seek(3.0)
    before = playback.scene.drawn[-1][1]
    playback.seek(1.0)   # back in time: unchanged items too must move above what was drawn
    after = playback.scene.drawn[-1][1]
    assert all(after[item] > before[item] for item in after)


def test_playing_forward_equals_seeking(playback, log_path, robot, statuses):
    playback.seek(1.0)
    for t in np.arange(1.05, 3.0, 0.05):
        stepped = playback._step(t)
    with Playback(None, StandInScene(), log_path, robot, gui=False) as other:
        sought = other.seek(playback.time)
    np.testing.assert_array_equal(stepped.joints, sought.joints)
    assert stepped.status.seq == sought.status.seq
    assert stepped.plan.request_seq == sought.plan.request_seq
    assert np.linalg.norm(stepped.executed_tcp[-1] - sought.executed_tcp[-1]) == 0.0


def test_play_advances_and_pause_stops(playback):
    playback.seek(0.0)
    playback.set_speed(4.0)
    playback.play()
    deadline = time.monotonic() + 20.0
    while playback.time < 1.0 and time.monotonic() < deadline:
        time.sleep(0.05)
    playback.pause()
    stopped = playback.time
    assert stopped >= 1.0 and not playback.playing
    time.sleep(3 / playback_module.PLAY_HZ)
    assert playback.time == stopped
    with pytest.raises(ValueError):
        playback.set_speed(0.0)


def test_the_jump_to_list(playback):
    seen = [(round(m.t, 2), m.channel, m.text) for m in playback.events]
    assert (0.0, "CONTROLLER_STATUS", "controller JOINT_TRAJECTORY, MOVING") in seen
    assert (1.33, "CONTROLLER_STATUS", "controller JOINT_TRAJECTORY, DONE") in seen
    assert (2.0, "CONTROLLER_STATUS", "controller HOLD, MOVING") in seen
    assert (3.0, "CONTROLLER_STATUS", "safety limit TCP_SPEED") in seen
    assert (2.1, "PLAN_RESULT", "plan SUCCESS (request 1)") in seen
    assert (0.1, "GRASP_CANDIDATES", "5 grasp candidates") in seen
    assert (4.1, "DEMO_PHASE", "demonstration 0, phase 2 approach") in seen
    assert [text for _, channel, text in seen if channel == "TELEOP_TARGET"] == [
        "waypoint 1 recorded", "waypoint 2 recorded", "waypoint 3 recorded"]
    assert (5.0, "NODE_STATUS", "node planner stopping") in seen
    assert [m.t for m in playback.events] == sorted(m.t for m in playback.events)
    limits = [t for t, channel, text in seen if text.startswith("safety limit")]
    assert limits == [0.0, 3.0]   # 0.2 s of the limit: said once each time it comes on


def test_gui_slider_jump_and_speed_call_back(log_path, robot, statuses):
    import viser
    server = viser.ViserServer(host="127.0.0.1", port=playback_module.free_port(), verbose=False)
    try:
        with Playback(server, StandInScene(), log_path, robot) as p:
            p._slider.value = 2.5      # what the browser's slider does
            assert p.time == 2.5
            np.testing.assert_array_equal(p.state.joints, logged_joints(statuses, 2.5)[0])
            assert p._info.content.startswith("t = 2.500 s of")
            waypoint = next(m for m in p.events if m.text == "waypoint 2 recorded")
            p._jump_menu.value = waypoint.label()
            assert p.time == waypoint.t and p._slider.value == round(waypoint.t, 3)
            assert p._jump_menu.value == p._jump_menu.options[0]   # ready for the next jump
            p._speed_menu.value = "0.25x"
            assert p._speed == 0.25
            p._play_button._impl.update_cb[0](None)       # a click
            assert p.playing and p._play_button.label == "pause"
            p._play_button._impl.update_cb[0](None)
            assert not p.playing and p._play_button.label == "play"
    finally:
        server.stop()


def test_a_cut_log_plays_up_to_the_cut_and_says_where(log_path, tmp_path, robot, statuses):
    index = logfile.LogIndex(log_path)
    i = int(np.searchsorted(index.channel("CONTROLLER_STATUS").times, 4.0))
    at = int(index.channel("CONTROLLER_STATUS").offsets[i])
    index.close()
    cut = tmp_path / "cut.lcm"
    cut.write_bytes(log_path.read_bytes()[:at + 100])       # inside the status at 4.0 s
    with pytest.warns(LogTruncatedWarning):
        p = Playback(None, StandInScene(), cut, robot, gui=False)
    with p:
        assert p.damage[0] == at and p.duration < statuses.times[i]
        state = p.seek(5.0)
        np.testing.assert_array_equal(state.joints, statuses.messages[i - 1].joint_position)
        text = p.info_text(p.time)
        assert "the log is damaged at byte %d" % at in text and "cut short" in text


def test_an_undecodable_event_is_counted_and_named(tmp_path, robot):
    path = tmp_path / "bad.lcm"
    import lcm
    log = lcm.EventLog(str(path), "w")
    good = bench_view._status(robot, 0.0, 0, 0, 0, 0, "")
    log.write_event(1_000_000, "CONTROLLER_STATUS", good.encode())
    log.write_event(1_010_000, "CONTROLLER_STATUS", good.encode()[:-3])
    log.close()
    with Playback(None, StandInScene(), path, robot, gui=False) as p:
        state = p.seek(1.0)
        np.testing.assert_array_equal(state.joints, good.joint_position)   # the good one stays
        assert p.undecodable == {"CONTROLLER_STATUS": 1}
        assert "event 1 (byte" in p.info_text(p.time) and "does not decode" in p.info_text(p.time)


def test_a_log_without_view_channels_opens_empty(tmp_path, robot):
    path = tmp_path / "other.lcm"
    import lcm
    log = lcm.EventLog(str(path), "w")
    log.write_event(1_000_000, "SIM_CLOCK", lcmtypes.sim_clock_t().encode())
    log.close()
    with Playback(None, StandInScene(), path, robot, gui=False) as p:
        assert p.seek(0.0).joints is None and p.events == [] and p.duration == 0.0


def test_after_close_a_late_callback_does_nothing(log_path, robot):
    p = Playback(None, StandInScene(), log_path, robot, gui=False)
    shown = p.seek(2.0)
    p.close()
    assert p.seek(4.0) is shown and p._step(2.5) is shown and p.time == 2.0
