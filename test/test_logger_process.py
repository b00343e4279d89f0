"""workcell_logger as `tools/workcell log` runs it (python -m workcell.cli.log) on a private bus:
the log starts with a types event for the first type and its nested types, a type first seen later
gets its own event right before its first message, a stranger's fingerprint is recorded and named
at exit, a message forged on WORKCELL_LOG_TYPES is not recorded; the file reads whole with
lcm.EventLog, and lcm-logplayer replays every event of it onto another bus."""
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import lcm
import pytest

from workcell import bus, lcmtypes, logtypes, paths
from workcell.cli import log as cli_log
from workcell.lcm_tools import lcm_executable

LOGGER = paths.binary_path(*cli_log.LOGGER)
pytestmark = pytest.mark.skipif(not LOGGER.exists(), reason="workcell_logger not built")

STRANGER = bytes.fromhex("0123456789abcdef") + b"someone else's type"
FORGED = logtypes.encode_types_event([logtypes.LogType("workcell.pose_t", bytes(8), "package workcell; struct pose_t { int8_t x; }")])


def obstacles(i):
    msg = lcmtypes.obstacle_list_t()
    msg.utime = i
    msg.num_obstacles = 1
    obstacle = lcmtypes.obstacle_t()
    obstacle.id = f"box{i}"
    msg.obstacles = [obstacle]
    return msg.encode()


def wrench(i):
    msg = lcmtypes.wrench_t()
    msg.utime = msg.seq = i
    return msg.encode()


def events_of(path):
    """[(channel, data)] of the whole events in a log that may still be written (its tail cut)."""
    out = []
    if not path.exists():
        return out
    data = path.read_bytes()
    pos = 0
    while pos + 28 <= len(data):
        channel_len = int.from_bytes(data[pos + 20:pos + 24], "big")
        data_len = int.from_bytes(data[pos + 24:pos + 28], "big")
        end = pos + 28 + channel_len + data_len
        if end > len(data):
            break
        out.append((data[pos + 28:pos + 28 + channel_len].decode(), data[pos + 28 + channel_len:end]))
        pos = end
    return out


def wait_for(condition, what, process, timeout=30):
    deadline = time.monotonic() + timeout
    while not condition():
        assert process.poll() is None, f"the logger ended while waiting for {what}: {process.stderr.read()}"
        assert time.monotonic() < deadline, f"no {what} within {timeout} s"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A log of: obstacle_list_t on OBSTACLES (until the logger is seen writing, then 5 more), a
    stranger's message, a forged types event, then wrench_t on FT_WRENCH (the second type, only
    now), then one more obstacle list. Returns (path, the logger's stderr)."""
    folder = tmp_path_factory.mktemp("logs")
    url = bus.private_url()
    # Its own process group: a failed test kills cli.log and the logger under it together.
    tool = subprocess.Popen([sys.executable, "-m", "workcell.cli.log", "typed", "--dir", str(folder), "--lcm-url", url],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        path = Path(tool.stdout.readline().strip())
        assert tool.stderr.readline().startswith("logging every channel on "), "cli.log's ready line"
        assert path.exists()  # "logging" comes once the logger has subscribed and created the file
        publisher = lcm.LCM(url)
        i = 0

        def probe():  # the first type, until the logger has written (it flushes every 100 ms)
            nonlocal i
            publisher.publish("OBSTACLES", obstacles(i))
            i += 1
            return any(ch == "OBSTACLES" for ch, _ in events_of(path))
        wait_for(probe, "first event in the file", tool)
        sent = [("OBSTACLES", obstacles(i + k)) for k in range(5)] + [("STRANGER", STRANGER)]
        sent += [(logtypes.TYPES_CHANNEL, FORGED)] + [("FT_WRENCH", wrench(k)) for k in range(5)]
        sent += [("OBSTACLES", obstacles(i + 5))]
        for channel, data in sent:
            publisher.publish(channel, data)
        wait_for(lambda: sent[-1] in events_of(path), "the last message in the file", tool)
        tool.send_signal(signal.SIGINT)
        _, err = tool.communicate(timeout=30)
    finally:
        if tool.poll() is None:
            os.killpg(tool.pid, signal.SIGKILL)
            tool.wait()
    assert tool.returncode == 0, err
    # Every message after the probes is in the log, in order (the forged one excepted).
    kept = [event for event in events_of(path) if event in sent]
    assert kept == [m for m in sent if m[0] != logtypes.TYPES_CHANNEL]
    return path, err


def test_the_log_starts_with_the_first_types_event_and_nested_types(recorded):
    path, _ = recorded
    first = next(iter(lcm.EventLog(str(path))))
    assert first.channel == logtypes.TYPES_CHANNEL
    build = logtypes.build_types()
    by_name = {t.name: t for t in build.values()}
    described = logtypes.decode_types_event(first.data)
    assert [t.name for t in described] == ["workcell.pose_t", "workcell.obstacle_t", "workcell.obstacle_list_t"]
    assert described == logtypes.closure(by_name, "workcell.obstacle_list_t")
    assert described[-1].fingerprint == lcmtypes.obstacle_list_t._get_packed_fingerprint()


def test_a_type_seen_later_is_described_right_before_its_first_message(recorded):
    path, _ = recorded
    events = list(lcm.EventLog(str(path)))
    first_wrench = next(k for k, e in enumerate(events) if e.channel == "FT_WRENCH")
    before = events[first_wrench - 1]
    assert before.channel == logtypes.TYPES_CHANNEL
    assert [t.name for t in logtypes.decode_types_event(before.data)] == ["workcell.wrench_t"]
    assert before.timestamp == events[first_wrench].timestamp  # the message's receive time
    # Two types, two events: the forged one is not among them, and nothing is described twice.
    types_events = [e for e in events if e.channel == logtypes.TYPES_CHANNEL]
    assert len(types_events) == 2 and all(e.data != FORGED for e in types_events)
    assert [e.eventnum for e in events] == list(range(len(events)))
    assert all(a.timestamp <= b.timestamp for a, b in zip(events, events[1:]))


def test_unknown_and_forged_messages_are_reported_at_exit(recorded):
    path, err = recorded
    events = list(lcm.EventLog(str(path)))
    assert [e.data for e in events if e.channel == "STRANGER"] == [STRANGER]
    lines = err.splitlines()
    summary = next(line for line in lines if line.startswith(f"workcell_logger: {path}: "))
    assert f"{len(events)} events, {path.stat().st_size} bytes, 2 of {len(logtypes.build_types())} types described, " \
           "1 unknown, 0 dropped" in summary, err
    assert any("STRANGER (0123456789abcdef) x1" in line for line in lines), err
    assert any(f"1 messages published on {logtypes.TYPES_CHANNEL} were not recorded" in line for line in lines), err
    assert lines[-1] == f"wrote {path} ({path.stat().st_size} bytes)"


def test_lcm_eventlog_reads_the_whole_file(recorded):
    path, _ = recorded
    events = list(lcm.EventLog(str(path)))
    assert sum(28 + len(e.channel) + len(e.data) for e in events) == path.stat().st_size
    assert [(e.channel, e.data) for e in events] == events_of(path)


def test_lcm_logplayer_replays_every_event(recorded):
    path, _ = recorded
    expected = events_of(path)
    url = bus.private_url()
    subscriber = lcm.LCM(url)
    received = []
    subscriber.subscribe(".*", lambda channel, data: received.append((channel, bytes(data))))
    player = subprocess.Popen([lcm_executable("lcm-logplayer"), "--lcm-url", url, "--speed", "4", str(path)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while len(received) < len(expected) and time.monotonic() < deadline:
            ready, _, _ = select.select([subscriber], [], [], 0.1)
            if ready:
                subscriber.handle()
            elif player.poll() is not None and not select.select([subscriber], [], [], 1.0)[0]:
                break  # played to the end and nothing more arrives
        player.wait(timeout=30)
    finally:
        if player.poll() is None:
            player.kill()
            player.wait()
    assert player.returncode == 0, player.stderr.read()
    assert received == expected
