"""workcell.node: typed subscriptions that survive bad packets, heartbeats, the node clock, timers
and a clean stop on SIGTERM.

In-process tests use the memq:// transport (one lcm.LCM shared by the node and the test); the
subprocess test uses a private udpm URL so parallel tests do not hear each other.
"""
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import lcm
import pytest

import workcell
from workcell import lcmtypes, node as node_module
from workcell.node import Node, NodeClock, NodeError

ROOT = pathlib.Path(__file__).resolve().parents[2]
STATUS = lcmtypes.node_status_t


def private_url():
    return "udpm://239.255.76.67:%d?ttl=0" % random.randint(20000, 60000)


def wrench(utime=1, fz=-9.81):
    msg = lcmtypes.wrench_t()
    msg.utime = utime
    msg.force = [0.0, 0.0, fz]
    msg.torque = [0.0, 0.0, 0.0]
    return msg


def sim_clock(utime, seq=0):
    msg = lcmtypes.sim_clock_t()
    msg.utime = utime
    msg.seq = seq
    msg.mode = msg.MODE_LOCKSTEP
    return msg


class Bus:
    """A memq bus with a recorder of the node's heartbeats."""

    def __init__(self):
        self.lc = lcm.LCM("memq://")
        self.heartbeats = []
        self.lc.subscribe("NODE_STATUS", lambda ch, data: self.heartbeats.append(
            lcmtypes.decode(data, STATUS)))

    def node(self, name="test_node", **kwargs):
        return Node(name, lcm_instance=self.lc, handle_signals=False, **kwargs)

    def publish(self, channel, msg_or_bytes):
        data = msg_or_bytes if isinstance(msg_or_bytes, bytes) else msg_or_bytes.encode()
        self.lc.publish(channel, data)

    def deliver_pending(self):
        """Hand queued packets to the test's own subscribers (after the node has stopped)."""
        while self.lc.handle_timeout(0) > 0:
            pass


@pytest.fixture
def bus():
    return Bus()


def test_typed_messages_are_decoded_and_bad_packets_counted_not_fatal(bus):
    received = []
    with bus.node() as node:
        node.subscribe("FT_WRENCH", lcmtypes.wrench_t, received.append)
        good = wrench(utime=42, fz=-3.5).encode()
        bus.publish("FT_WRENCH", good)
        bus.publish("FT_WRENCH", good[:-5])                  # truncated
        bus.publish("FT_WRENCH", sim_clock(7))               # a foreign type on the channel
        bus.publish("FT_WRENCH", b"\x00" * 3)                # not even a fingerprint
        bus.publish("FT_WRENCH", wrench(utime=43).encode())  # the node still listens
        node.spin(timeout=0.2)
        stats = node.stats()["FT_WRENCH"]
    assert [msg.utime for msg in received] == [42, 43]
    assert list(received[0].force) == [0.0, 0.0, -3.5]
    assert (stats.handled, stats.refused, stats.handler_errors) == (2, 3, 0)
    assert "FT_WRENCH" in stats.last_error


def test_a_subscription_may_bring_its_own_decoder_and_its_refusals_count_the_same(bus):
    received = []

    def decode_small(data):
        msg = lcmtypes.decode(data, lcmtypes.wrench_t)
        if abs(msg.force[2]) > 100:
            raise ValueError("a force over 100 N")
        return msg

    with bus.node() as node:
        node.subscribe("FT_WRENCH", lcmtypes.wrench_t, received.append, decoder=decode_small)
        bus.publish("FT_WRENCH", wrench(utime=1, fz=-3.5))
        bus.publish("FT_WRENCH", wrench(utime=2, fz=-300.0))   # refused by the decoder
        bus.publish("FT_WRENCH", b"\x00" * 3)                  # refused by the generated rules
        bus.publish("FT_WRENCH", wrench(utime=3))
        node.spin(timeout=0.2)
        stats = node.stats()["FT_WRENCH"]
    assert [msg.utime for msg in received] == [1, 3]
    assert (stats.handled, stats.refused) == (2, 2)


def test_a_raising_handler_is_counted_and_reported_and_the_node_goes_on(bus):
    seen = []

    def fragile(msg):
        seen.append(msg.utime)
        if msg.utime == 2:
            raise ValueError("cannot use utime 2")

    with bus.node() as node:
        node.subscribe("FT_WRENCH", lcmtypes.wrench_t, fragile)
        for utime in (1, 2, 3):
            bus.publish("FT_WRENCH", wrench(utime))
        node.spin(timeout=0.2)
        stats = node.stats()["FT_WRENCH"]
        assert seen == [1, 2, 3]
        assert (stats.handled, stats.refused, stats.handler_errors) == (2, 1, 1)
        assert "fragile raised ValueError: cannot use utime 2" in node.status().message


def test_refusals_are_logged_once_per_channel_not_per_packet(bus, caplog):
    with bus.node() as node:
        node.subscribe("FT_WRENCH", lcmtypes.wrench_t, lambda msg: None)
        node.subscribe("DSA_STATUS", lcmtypes.dsa_status_t, lambda msg: None)
        for _ in range(50):
            bus.publish("FT_WRENCH", b"short")
        bus.publish("DSA_STATUS", wrench(1))
        with caplog.at_level("WARNING", logger="workcell.node"):
            node.spin(timeout=0.2)
        assert node.packets_refused == 51
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 2
    assert warnings[0].startswith("FT_WRENCH: not a workcell message")
    assert warnings[1] == "DSA_STATUS: expected dsa_status_t, got a wrench_t packet"


def test_a_regex_subscription_can_pass_the_channel(bus):
    seen = []
    with bus.node() as node:
        node.subscribe("CAM_.*", lcmtypes.wrench_t, lambda ch, msg: seen.append((ch, msg.utime)),
                       pass_channel=True)
        bus.publish("CAM_A", wrench(1))
        bus.publish("CAM_B", wrench(2))
        bus.publish("OTHER", wrench(3))
        node.spin(timeout=0.1)
    assert seen == [("CAM_A", 1), ("CAM_B", 2)]


def test_heartbeats_carry_the_counts_and_a_final_stopping(bus):
    with bus.node("beater", heartbeat_period_s=0.05) as node:
        node.subscribe("FT_WRENCH", lcmtypes.wrench_t, lambda msg: None)
        bus.publish("FT_WRENCH", wrench(1))
        bus.publish("FT_WRENCH", wrench(2).encode()[:20])
        node.spin(timeout=0.3)
    bus.deliver_pending()
    beats = bus.heartbeats
    assert beats[0].state == STATUS.STATE_STARTING
    assert any(b.state == STATUS.STATE_RUNNING for b in beats)
    assert len(beats) >= 4  # starting, running, at least one periodic, the last one
    assert [b.seq for b in beats] == list(range(len(beats)))
    last = beats[-1]
    assert last.state == STATUS.STATE_STOPPING
    assert (last.name, last.pid) == ("beater", os.getpid())
    assert (last.messages_handled, last.packets_refused) == (1, 1)
    assert last.message.startswith("FT_WRENCH: truncated or corrupt wrench_t packet")


def dsa_status(seq):
    msg = lcmtypes.dsa_status_t()
    msg.seq = seq
    return msg


def heartbeat(name, seq):
    msg = STATUS()
    msg.name, msg.seq = name, seq
    return msg


def test_lost_and_stale_messages_are_counted_exactly_by_seq(bus):
    seen = []
    # 10..13, 13 again (duplicate), 16 (14, 15 lost), 15 late (stale: behind the last), 16 again,
    # 17, then a jump back to 0 (a new run of the sender: neither stale nor lost), 1, 3 (2 lost).
    sequence = [10, 11, 12, 13, 13, 16, 15, 16, 17, 0, 1, 3]
    with bus.node(heartbeat_period_s=0.05) as node:
        node.subscribe("DSA_STATUS", lcmtypes.dsa_status_t, lambda msg: seen.append(msg.seq))
        for seq in sequence:
            bus.publish("DSA_STATUS", dsa_status(seq))
        node.spin(timeout=0.2)
        stats = node.stats()["DSA_STATUS"]
        assert (stats.lost, stats.stale, stats.restarts) == (3, 3, 1)
        assert (node.messages_lost, node.messages_stale) == (3, 3)
        assert seen == sequence            # stale ones are still handled: counted, not hidden
    bus.deliver_pending()
    assert (bus.heartbeats[-1].messages_lost, bus.heartbeats[-1].messages_stale) == (3, 3)


def test_far_jumps_are_new_runs_of_the_sender_not_losses(bus):
    far_back = 5000 - node_module.SEQ_STALE_WINDOW - 1
    with bus.node() as node:
        node.subscribe("DSA_STATUS", lcmtypes.dsa_status_t, lambda msg: None)
        for seq in (5000, 5000 - node_module.SEQ_STALE_WINDOW, far_back, far_back + 1,
                    far_back + 2 + node_module.SEQ_RESTART_AHEAD, 7):
            bus.publish("DSA_STATUS", dsa_status(seq))
        node.spin(timeout=0.2)
        stats = node.stats()["DSA_STATUS"]
    # the edge of the window is stale; one further back, a forged seq far ahead and the return
    # from it are new runs
    assert (stats.lost, stats.stale, stats.restarts) == (0, 1, 3)


def test_senders_on_one_channel_are_told_apart_by_name_and_a_channel_counts_once(bus):
    with bus.node("counter") as node:
        node.subscribe("NODE_STATUS", STATUS, lambda msg: None)
        node.subscribe("NODE_STATUS", STATUS, lambda msg: None)     # a second client, same channel
        for seq in range(5):
            bus.publish("NODE_STATUS", heartbeat("planner", 100 + seq))
            bus.publish("NODE_STATUS", heartbeat("perception", seq))
        bus.publish("NODE_STATUS", heartbeat("planner", 106))        # 105 lost
        node.spin(timeout=0.2)
        assert (node.messages_lost, node.messages_stale) == (1, 0)
        assert node.stats()["NODE_STATUS"].lost == 1


def test_invented_sender_names_do_not_grow_the_table_without_bound(bus):
    with bus.node() as node:
        sub = node.subscribe("NODE_STATUS", STATUS, lambda msg: None)
        for i in range(node_module.MAX_SENDERS + 50):
            bus.publish("NODE_STATUS", heartbeat(f"forged-{i}", 7))
        node.spin(timeout=0.5)
        assert len(sub.senders) == node_module.MAX_SENDERS
        assert sub.stats.handled >= node_module.MAX_SENDERS + 50   # still handled, only not tracked


def test_unnumbered_senders_and_coalesced_messages_are_not_losses(bus):
    with bus.node() as node:
        node.subscribe("FT_WRENCH", lcmtypes.wrench_t, lambda msg: None)       # seq left at 0
        node.subscribe("DSA_STATUS", lcmtypes.dsa_status_t, lambda msg: None, keep_latest=True)
        for seq in range(1, 6):
            bus.publish("FT_WRENCH", wrench(seq))
            bus.publish("DSA_STATUS", dsa_status(seq))
        node.spin(timeout=0.2)
        assert node.stats()["DSA_STATUS"].superseded > 0
        assert (node.messages_lost, node.messages_stale) == (0, 0)


def test_an_exception_in_the_node_block_ends_with_a_failed_heartbeat(bus):
    with pytest.raises(RuntimeError):
        with bus.node():
            raise RuntimeError("model file missing")
    bus.deliver_pending()
    assert bus.heartbeats[-1].state == STATUS.STATE_FAILED
    assert bus.heartbeats[-1].message == "RuntimeError: model file missing"


def test_shutdown_hooks_run_before_the_last_heartbeat(bus):
    order = []
    node = bus.node()
    node.on_shutdown(lambda: order.append(("hook", len(bus.heartbeats))))
    node.request_stop("done")
    assert node.spin() is False  # returns at once: a stop was requested
    node.shutdown()
    node.shutdown()  # idempotent
    bus.deliver_pending()
    assert order == [("hook", 0)]
    assert [b.state for b in bus.heartbeats][-1] == STATUS.STATE_STOPPING
    assert sum(b.state == STATUS.STATE_STOPPING for b in bus.heartbeats) == 1


def test_keep_latest_hands_only_the_newest_of_a_burst(bus):
    seen = []
    with bus.node() as node:
        sub = node.subscribe("CMD", lcmtypes.wrench_t, lambda msg: seen.append(msg.utime),
                             keep_latest=True)
        for utime in range(1, 6):
            bus.publish("CMD", wrench(utime))
        node.spin_once(0.05)
        assert seen == [5]
        assert (sub.stats.handled, sub.stats.superseded) == (1, 4)


def test_the_clock_is_the_wall_clock_without_sim_clock(bus):
    with bus.node() as node:
        before = time.time()
        now = node.clock.now()
        assert before - 1.0 <= now <= time.time() + 1.0
        assert node.clock.is_sim_time is False
        assert abs(node.clock.utime() * 1e-6 - now) < 1.0
        assert node.status().sim_time is False


def test_the_clock_follows_sim_clock_and_timers_run_on_it(bus):
    fired = []
    with bus.node(heartbeat_period_s=10.0) as node:
        bus.publish("SIM_CLOCK", sim_clock(5_000_000))
        node.spin_once(0.05)
        assert node.clock.is_sim_time
        assert node.clock.now() == 5.0 and node.clock.utime() == 5_000_000

        node.every(0.010, lambda: fired.append(node.clock.utime()))
        for tick in range(1, 101):  # 100 ms of simulated time in 1 ms ticks
            bus.publish("SIM_CLOCK", sim_clock(5_000_000 + 1000 * tick, tick))
        node.spin(timeout=0.1)
        status = node.status()
    # Exactly every 10 ms of simulated time, however fast the ticks were handled.
    assert fired == [5_000_000 + 10_000 * k for k in range(1, 11)]
    assert status.sim_time is True and status.utime == 5_100_000


def test_sleep_waits_on_the_node_clock(bus):
    with bus.node() as node:
        bus.publish("SIM_CLOCK", sim_clock(0))
        node.spin_once(0.05)
        for tick in range(1, 21):
            bus.publish("SIM_CLOCK", sim_clock(1000 * tick, tick))
        assert node.sleep(0.005) is True
        # It returned once 5 ms of simulated time had passed; later ticks are still queued.
        assert node.clock.utime() == 5000
        node.spin(until=lambda: node.clock.utime() >= 20_000, timeout=1.0)
        assert node.clock.utime() == 20_000


def test_a_raising_timer_is_counted_and_keeps_running(bus):
    calls = []

    def flaky():
        calls.append(1)
        raise KeyError("x")

    with bus.node() as node:
        node.every(0.01, flaky)
        node.spin(timeout=0.1)
        assert len(calls) >= 3
        assert node.callback_errors == len(calls)
        assert "timer flaky raised KeyError" in node.status().message


def test_spin_until_and_timeout(bus):
    got = []
    with bus.node() as node:
        node.subscribe("FT_WRENCH", lcmtypes.wrench_t, got.append)
        assert node.spin(until=lambda: bool(got), timeout=0.05) is False
        bus.publish("FT_WRENCH", wrench(9))
        assert node.spin(until=lambda: bool(got), timeout=1.0) is True


def test_publish_and_subscribe_refuse_foreign_types(bus):
    with bus.node() as node:
        with pytest.raises(TypeError, match="not a workcell message type"):
            node.publish("X", object())
        with pytest.raises(TypeError, match="not a workcell message type"):
            node.subscribe("X", dict, print)
        bad = wrench()
        bad.force = [1.0]  # three expected
        with pytest.raises(ValueError, match="cannot encode the wrench_t"):
            node.publish("FT_WRENCH", bad)
        with pytest.raises(ValueError, match="period"):
            node.every(0, print)


def test_a_bad_url_is_a_clear_error():
    with pytest.raises(NodeError, match="cannot open the LCM URL 'nosuch://x'"):
        Node("n", "nosuch://x", handle_signals=False)


def test_url_defaults_and_common_arguments(monkeypatch):
    import argparse
    monkeypatch.setenv("LCM_DEFAULT_URL", "memq://")
    monkeypatch.delenv("WORKCELL_PROCESS_NAME", raising=False)
    parser = node_module.add_node_arguments(argparse.ArgumentParser(), default_name="planner")
    args = parser.parse_args(["--lcm-url", "udpm://239.255.76.67:7700?ttl=0"])
    assert (args.name, args.lcm_url) == ("planner", "udpm://239.255.76.67:7700?ttl=0")
    assert parser.parse_args([]).lcm_url is None
    node = Node("from_env", parser.parse_args([]).lcm_url, handle_signals=False)
    assert node.lcm_url == "memq://"
    node.shutdown()


def test_the_name_a_launch_file_gives(monkeypatch):
    import argparse
    monkeypatch.setenv("WORKCELL_PROCESS_NAME", "left_camera")
    bus = lcm.LCM("memq://")
    node = Node(lcm_instance=bus, handle_signals=False)
    assert node.name == "left_camera" and node.status().name == "left_camera"
    node.shutdown()
    assert Node("explicit", lcm_instance=bus, handle_signals=False).name == "explicit"
    parser = node_module.add_node_arguments(argparse.ArgumentParser(), default_name="planner")
    assert parser.parse_args([]).name == "left_camera"      # the launcher's name beats the default
    assert parser.parse_args(["--name", "mine"]).name == "mine"
    assert node_module.add_node_arguments(argparse.ArgumentParser()).parse_args([]).name == "left_camera"


def test_a_node_without_any_name_says_how_to_give_one(monkeypatch, capsys):
    import argparse
    monkeypatch.delenv("WORKCELL_PROCESS_NAME", raising=False)
    with pytest.raises(ValueError, match="WORKCELL_PROCESS_NAME"):
        Node(lcm_instance=lcm.LCM("memq://"), handle_signals=False)
    with pytest.raises(SystemExit):
        node_module.add_node_arguments(argparse.ArgumentParser()).parse_args([])
    assert "--name" in capsys.readouterr().err


def test_node_clock_epochs():
    wall = [100.0]
    clock = NodeClock(wall_time=lambda: wall[0])
    assert (clock.now(), clock.epoch, clock.is_sim_time) == (100.0, 0, False)
    clock.set_sim_time(2_000_000)
    assert (clock.now(), clock.epoch) == (2.0, 1)
    clock.set_sim_time(2_001_000)
    assert clock.epoch == 1
    clock.set_sim_time(0)  # a new emulator: time went back
    assert (clock.now(), clock.epoch) == (0.0, 2)


def test_sigterm_stops_a_node_process_cleanly_with_a_last_heartbeat():
    url = private_url()
    listener = lcm.LCM(url)
    beats = []
    listener.subscribe("NODE_STATUS", lambda ch, data: beats.append(lcmtypes.decode(data, STATUS)))
    env = dict(os.environ, WORKCELL_BUILD_DIR=str(workcell.BUILD_DIR),
               PYTHONPATH=str(ROOT / "python"))
    process = subprocess.Popen(
        [sys.executable, "-m", "workcell.node", "--lcm-url", url, "--name", "sigterm_test"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20.0
        while not any(b.state == STATUS.STATE_RUNNING for b in beats):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no RUNNING heartbeat from the node"
            listener.handle_timeout(100)
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    end = time.monotonic() + 1.0
    while time.monotonic() < end and beats[-1].state == STATUS.STATE_RUNNING:
        listener.handle_timeout(50)
    assert process.returncode == 0, stderr
    assert "Traceback" not in stderr
    last = beats[-1]
    assert (last.name, last.pid, last.state) == ("sigterm_test", process.pid,
                                                 STATUS.STATE_STOPPING)
    assert last.message == "stopped by SIGTERM"
