"""workcell.view.live: LiveView on an in-process bus (memq://) and a real viser server — messages
reach the state and the drawn scene, a malformed packet is refused without stopping the view,
posted actions run on the bus thread in order and a failing one is kept, not raised, and the
render thread draws on its own."""
import threading
import time

import lcm
import numpy as np
import pytest

viser = pytest.importorskip("viser")
pytest.importorskip("yourdfpy")

from test_view_state import status  # noqa: E402
from workcell.cell.clients import CellError  # noqa: E402
from workcell.node import Node  # noqa: E402
from workcell.view.live import LiveView  # noqa: E402
from workcell.view.playback import free_port  # noqa: E402

Q = np.array([0.2, 0.3, -0.2, 0.1, -0.6, 0.3])



@pytest.fixture
def live(robot):
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    node = Node("view_test", lcm_instance=lcm.LCM("memq://"), follow_sim_clock=False, handle_signals=False)
    # A slow render thread: the tests draw when they want to (draw_now), except the one that
    # checks that the thread draws by itself.
    view = LiveView(node, server, robot, render_hz=2.0)
    yield view
    view.close()
    node.shutdown()
    server.stop()


def spin_until(view, done, seconds=5.0):
    end = time.monotonic() + seconds
    while not done() and time.monotonic() < end:
        view.spin_once(0.01)
    return done()


def test_a_status_on_the_bus_is_drawn_as_the_robot_at_its_joints(live, robot):
    live.node.publish("CONTROLLER_STATUS", status(robot, Q, seq=41))
    assert spin_until(live, lambda: live.state.status is not None and live.state.status.seq == 41)
    live.draw_now()
    np.testing.assert_allclose(live.scene.robot_joints_shown(), Q)
    assert "cycle 41" in live.scene.panel_text()
    assert live.controller.status.seq == 41, "the drive panel's client sees the same status"


def test_a_malformed_packet_is_refused_and_the_view_goes_on(live, robot):
    live.node.lc.publish("CONTROLLER_STATUS", b"\x00" * 7)
    live.node.publish("CONTROLLER_STATUS", status(robot, Q, seq=42))
    assert spin_until(live, lambda: live.state.status is not None and live.state.status.seq == 42)
    refused = sum(sub.stats.refused for sub in live.node._subscriptions if sub.channel == "CONTROLLER_STATUS")
    assert refused >= 1, "the 7-byte packet was not counted as refused"


def test_posted_actions_run_in_order_on_the_bus_thread_and_a_failure_is_kept(live):
    ran = []

    def fails():
        ran.append("fails")
        raise CellError("the controller refused it: for the test")

    live.post(lambda: ran.append(threading.current_thread().name))
    live.post(fails)
    live.post(lambda: ran.append("after"))
    # Posted from another thread, as viser's callbacks do.
    poster = threading.Thread(target=lambda: live.post(lambda: ran.append("from a thread")))
    poster.start()
    poster.join()
    assert spin_until(live, lambda: len(ran) == 4)
    assert ran == [threading.current_thread().name, "fails", "after", "from a thread"]
    assert live.action_errors == 1 and "for the test" in live.last_action_error


def test_the_render_thread_draws_by_itself(live, robot):
    live.node.publish("CONTROLLER_STATUS", status(robot, Q, seq=43))
    assert spin_until(live, lambda: live.state.status is not None)
    before = live.draws
    assert spin_until(live, lambda: live.draws >= before + 2, seconds=10.0), "no draws from the render thread"
    assert live.draw_errors == 0
