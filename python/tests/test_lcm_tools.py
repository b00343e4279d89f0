"""workcell.lcm_tools: lcm-spy's class path and the types it loads, logging and replay through the
the logger (tools/workcell log) and lcm-logplayer on private URLs, offline replay into Python, and sim_bridge on a
non-default URL with ttl=1 (docs/many_machines.md)."""
import importlib
import json
import os
import random
import select
import shutil
import signal
import subprocess
import sys
import time
import warnings
import zipfile
from pathlib import Path

import lcm
import numpy as np
import pytest

import workcell
from workcell import bus, doctor, lcm_tools, lcmtypes, logfile, paths

ROOT = Path(workcell.__file__).resolve().parents[2]
SIM_BRIDGE = paths.binary_path("sim_bridge")
SCENE = ROOT / "sim_bridge" / "scenes" / "empty_cell.yaml"
JAVA = shutil.which("java")
needs_java = pytest.mark.skipif(JAVA is None, reason="no java on this host (lcm-spy is a Java program)")

LOGGED_CHANNELS = ("FT_WRENCH", "NODE_STATUS")
PROBE = "LOG_PROBE"          # published until the logger is seen writing
NOT_LOGGED = "NOT_LOGGED"    # outside the logger's --channels
KNOWN_COUNT = 50


def private_url(group="239.255.76.67", ttl=0):
    return f"udpm://{group}:{random.randint(20000, 60000)}?ttl={ttl}"


def tool(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", f"workcell.cli.{args[0]}", *args[1:]], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def main(argv):
    """tools/workcell spy|log|replay in this process: argv[0] is the command."""
    return importlib.import_module(f"workcell.cli.{argv[0]}").main(argv[1:])


def run_tool(*args, timeout=60, **kwargs):
    proc = tool(*args, **kwargs)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


class Recorder:
    """Subscribes to every channel of one URL and keeps (channel, bytes) in arrival order."""

    def __init__(self, url, channel=".*"):
        self.bus = lcm.LCM(url)
        self.received = []
        self.bus.subscribe(channel, lambda ch, data: self.received.append((ch, bytes(data))))

    def fileno(self):
        return self.bus.fileno()

    def handle_ready(self):
        self.bus.handle()


def pump(recorders, while_running=None, linger_s=0.3, limit_s=30):
    """Handle messages on the recorders until the process ends, then `linger_s` more."""
    deadline = time.monotonic() + limit_s
    stop_at = None if while_running else time.monotonic() + linger_s
    while time.monotonic() < deadline:
        if stop_at is None and while_running.poll() is not None:
            stop_at = time.monotonic() + linger_s
        if stop_at is not None and time.monotonic() > stop_at:
            return
        ready, _, _ = select.select(recorders, [], [], 0.05)
        for recorder in ready:
            recorder.handle_ready()
    raise AssertionError("the process did not end in time")


# ----------------------------------------------------------------------------- spy

def test_types_jar_has_a_class_for_every_generated_type():
    jar = lcm_tools.types_jar()
    assert set(lcmtypes.TYPES) <= lcm_tools.jar_type_names(jar)
    with zipfile.ZipFile(jar) as archive:
        names = set(archive.namelist())
    assert {f"workcell/{name}.class" for name in lcmtypes.TYPES} <= names


def test_spy_classpath_is_lcm_jar_support_jars_and_the_types():
    entries = lcm_tools.spy_classpath().split(os.pathsep)
    assert Path(entries[0]).name == "lcm.jar"
    assert Path(entries[-1]) == Path(workcell.BUILD_DIR) / "lcmtypes" / "workcell_lcmtypes.jar"
    assert any(Path(e).name.startswith("jchart2d") for e in entries)
    assert all(Path(e).is_file() for e in entries)


@needs_java
def test_lcm_spy_class_scan_loads_every_type():
    loaded, errors = lcm_tools.discover_spy_types(JAVA, lcm_tools.spy_classpath())
    assert set(lcmtypes.TYPES) <= loaded
    assert errors == []


SPY_TYPES_JAVA = """
import lcm.spy.LCMTypeDatabase;

/** The class lcm-spy's type database finds for each fingerprint given in hex. */
public class SpyTypes {
    public static void main(String[] args) {
        LCMTypeDatabase database = new LCMTypeDatabase();
        for (String hex : args) {
            Class<?> cls = database.getClassByFingerprint(Long.parseUnsignedLong(hex, 16));
            System.out.println(hex + " " + (cls == null ? "-" : cls.getName()));
        }
    }
}
"""


@needs_java
def test_lcm_spy_type_database_decodes_what_python_publishes(tmp_path):
    """lcm-spy picks the decoder by fingerprint: each Python type's must map to its Java class."""
    modules = subprocess.run([JAVA, "--list-modules"], capture_output=True, text=True).stdout
    if "jdk.compiler" not in modules:
        pytest.skip("this Java runtime cannot run a source file (no jdk.compiler); the class scan test covers loading")
    source = tmp_path / "SpyTypes.java"
    source.write_text(SPY_TYPES_JAVA)
    fingerprints = {cls._get_packed_fingerprint().hex(): name for name, cls in lcmtypes.TYPES.items()}
    done = subprocess.run([JAVA, "-Djava.awt.headless=true", "-cp", lcm_tools.spy_classpath(), str(source),
                           *fingerprints], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    found = dict(line.split() for line in done.stdout.splitlines() if line[:16] in fingerprints)
    assert found == {fp: f"workcell.{name}" for fp, name in fingerprints.items()}


@needs_java
def test_spy_without_display_points_to_print_classpath(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["spy"]) == 1
    err = capsys.readouterr().err
    assert "DISPLAY" in err and "--print-classpath" in err


@needs_java
def test_print_classpath_prints_a_runnable_command(capsys):
    url = private_url()
    assert main(["spy", "--print-classpath", "--lcm-url", url]) == 0
    classpath, command = capsys.readouterr().out.splitlines()
    assert classpath == lcm_tools.spy_classpath()
    assert command.startswith("java ") and "lcm.spy.Spy" in command and url in command


@needs_java
def test_spy_check_reports_every_type(capsys):
    assert main(["spy", "--check"]) == 0
    assert f"all {len(lcmtypes.TYPES)} workcell types" in capsys.readouterr().out


@needs_java
def test_missing_or_stale_types_jar_says_run_build(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(workcell, "BUILD_DIR", str(tmp_path))
    assert main(["spy", "--print-classpath"]) == 1
    assert "does not exist: run tools/workcell build" in capsys.readouterr().err
    (tmp_path / "lcmtypes").mkdir()
    with zipfile.ZipFile(tmp_path / "lcmtypes" / "workcell_lcmtypes.jar", "w") as jar:
        jar.writestr("workcell/pose_t.class", b"\xca\xfe\xba\xbe")
    assert main(["spy", "--print-classpath"]) == 1
    err = capsys.readouterr().err
    assert "lacks" in err and "dsa_status_t" in err and "run tools/workcell build" in err


# ----------------------------------------------------------------------------- log and replay

def known_message(i):
    """Message i of the known set: wrench_t on FT_WRENCH, node_status_t on NODE_STATUS."""
    if i % 2 == 0:
        msg = lcmtypes.TYPES["wrench_t"]()
        msg.frame = "tool0"
        msg.force = [0.5 * i, -1.0, 9.81]
        msg.torque = [0.0, 0.01 * i, 0.0]
        msg.saturated = [False] * 6
        channel = "FT_WRENCH"
    else:
        msg = lcmtypes.TYPES["node_status_t"]()
        msg.name = "log_test"
        msg.pid = 4242
        msg.state = msg.STATE_RUNNING
        msg.messages_handled = i
        msg.message = "message %d" % i
        channel = "NODE_STATUS"
    msg.utime = 1_000_000 + i
    msg.seq = i
    return channel, msg


def logged_count(path, channels):
    """Complete events on `channels` in a log the logger is still writing (its last one may be cut)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", logfile.LogTruncatedWarning)
        with logfile.EventReader(path) as reader:
            return sum(1 for _ in reader.events(lambda channel: channel in channels))


@pytest.fixture(scope="module")
def recorded_log(tmp_path_factory):
    """A log written by `log` (a subprocess, stopped with SIGINT) while 50 known messages went out."""
    folder = tmp_path_factory.mktemp("logs")
    url = private_url()
    logger = tool("log", "roundtrip", "--dir", str(folder), "--lcm-url", url,
                  "--channels", "|".join(LOGGED_CHANNELS + (PROBE,)))
    path = Path(logger.stdout.readline().strip())
    assert path.parent == folder and path.name.startswith("roundtrip-") and path.suffix == ".lcmlog"
    bus = lcm.LCM(url)
    deadline = time.monotonic() + 20
    while not (path.exists() and path.stat().st_size > 0):  # the logger flushes every 100 ms
        assert logger.poll() is None and time.monotonic() < deadline, logger.stderr.read()
        bus.publish(PROBE, b"probe")
        time.sleep(0.05)
    sent = []
    for i in range(KNOWN_COUNT):
        channel, msg = known_message(i)
        data = msg.encode()
        bus.publish(channel, data)
        sent.append((channel, data))
        if i % 10 == 0:
            bus.publish(NOT_LOGGED, b"outside --channels")
        time.sleep(0.002)
    # Stop the logger once the file holds every message sent (or the deadline says some were lost).
    deadline = time.monotonic() + 20
    while logged_count(path, LOGGED_CHANNELS) < KNOWN_COUNT:
        assert logger.poll() is None, logger.stderr.read()
        if time.monotonic() > deadline:
            break
        time.sleep(0.05)
    logger.send_signal(signal.SIGINT)
    _, err = logger.communicate(timeout=20)
    assert logger.returncode == 0, err
    assert f"wrote {path}" in err
    return path, sent


def replay_into(path, *options):
    """Replay `path` with `replay` onto a fresh private URL; returns what a subscriber received."""
    url = private_url()
    recorder = Recorder(url)
    player = tool("replay", str(path), "--lcm-url", url, *options)
    pump([recorder], while_running=player)
    _, err = player.communicate(timeout=10)
    assert player.returncode == 0, err
    return recorder.received


def test_log_then_replay_gives_identical_messages(recorded_log):
    path, sent = recorded_log
    received = replay_into(path)
    assert {channel for channel, _ in received} == set(LOGGED_CHANNELS) | {PROBE}
    assert [m for m in received if m[0] != PROBE] == sent  # byte for byte, in order


def test_replay_honours_the_channel_filter(recorded_log):
    path, sent = recorded_log
    received = replay_into(path, "--channels", "FT_WRENCH", "--speed", "3")
    assert received == [m for m in sent if m[0] == "FT_WRENCH"]


def pacing_slope(log_s, wall_s):
    """Wall seconds per log second: the median slope between events half the log apart (a late
    event moves two of these slopes, a late start none)."""
    half = len(log_s) // 2
    return float(np.median((wall_s[half:] - wall_s[:len(wall_s) - half]) / (log_s[half:] - log_s[:len(log_s) - half])))


def test_replay_keeps_the_logs_pace_at_each_speed(tmp_path):
    """lcm-logplayer through `replay`: the events arrive spread as the log's timestamps say, divided by
    --speed; judged by slopes between events half the log apart, which a loaded host barely moves."""
    path = tmp_path / "paced.lcmlog"
    log = lcm.EventLog(str(path), "w")
    log_s = np.arange(25) * 0.04  # 25 events over 0.96 s
    for i, t in enumerate(log_s):
        log.write_event(1_000_000 + int(t * 1e6), "PACE", b"%d" % i)
    log.close()
    slopes = {}
    for speed in (1, 4):
        url = private_url()
        arrivals = {}
        recorder = Recorder(url, "PACE")
        recorder.bus.subscribe("PACE", lambda _, data: arrivals.setdefault(int(data), time.monotonic()))
        player = tool("replay", str(path), "--lcm-url", url, "--speed", str(speed))
        pump([recorder], while_running=player)
        _, err = player.communicate(timeout=10)
        assert player.returncode == 0, err
        assert len(arrivals) >= 20, f"speed {speed}: {len(arrivals)} of 25 events arrived"
        index = np.array(sorted(arrivals))
        slopes[speed] = pacing_slope(log_s[index], np.array([arrivals[i] for i in index]))
    assert 0.8 < slopes[1] < 1.25, slopes
    assert 0.8 < 4 * slopes[4] < 1.25, slopes


HANDLER_MODULE = '''
import json, os

def on_message(channel, msg, log_utime):
    with open(os.environ["REPLAY_OUT"], "a") as out:
        out.write(json.dumps([channel, type(msg).__name__, msg.seq, log_utime]) + "\\n")
'''


def test_replay_to_python_calls_the_handler_offline(recorded_log, tmp_path):
    path, sent = recorded_log
    (tmp_path / "replay_handler.py").write_text(HANDLER_MODULE)
    out = tmp_path / "calls.jsonl"
    code, _, err = run_tool("replay", str(path), "--to-python", "replay_handler:on_message",
                            "--channels", "|".join(LOGGED_CHANNELS), cwd=tmp_path,
                            env={**os.environ, "REPLAY_OUT": str(out)})
    assert code == 0, err
    calls = [tuple(json.loads(line)) for line in out.read_text().splitlines()]
    # The third argument is the logger's timestamp of each event, read here with lcm's own reader.
    logged = [(event.channel, event.timestamp) for event in lcm.EventLog(str(path), "r")
              if event.channel in LOGGED_CHANNELS]
    expected = []
    for (channel, data), (logged_channel, log_utime) in zip(sent, logged, strict=True):
        assert channel == logged_channel
        msg = lcmtypes.decode(data)
        expected.append((channel, type(msg).__name__, msg.seq, log_utime))
    assert calls == expected  # and not the messages' own utime (1_000_000 + i, known_message)
    assert f"{KNOWN_COUNT} messages" in err


def test_replay_to_python_reads_a_cut_log_with_a_warning(recorded_log, tmp_path):
    path, _ = recorded_log
    cut = tmp_path / "cut.lcmlog"
    cut.write_bytes(path.read_bytes()[:-5])
    (tmp_path / "replay_handler.py").write_text(HANDLER_MODULE)
    code, _, err = run_tool("replay", str(cut), "--to-python", "replay_handler:on_message", cwd=tmp_path,
                            env={**os.environ, "REPLAY_OUT": str(tmp_path / "calls.jsonl")})
    assert code == 1, err
    assert "messages to replay_handler:on_message" in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"workcell replay: {cut}: the last event is cut short") and "at byte" in last
    assert "Traceback" not in err


def test_replay_to_python_reports_a_bad_handler(recorded_log, tmp_path):
    path, _ = recorded_log
    (tmp_path / "broken_handler.py").write_text("def on_message(channel, msg, utime):\n    raise KeyError(channel)\n")
    code, _, err = run_tool("replay", str(path), "--to-python", "broken_handler:on_message", cwd=tmp_path)
    assert code == 1 and "broken_handler:on_message raised" in err and "KeyError" in err
    code, _, err = run_tool("replay", str(path), "--to-python", "no_such_module:f", cwd=tmp_path)
    assert code == 1 and "cannot import 'no_such_module'" in err and "Traceback" not in err


def small_log(path, count=6):
    """`count` events on DAMAGE_TEST (payload b"event i") 1 ms apart; their byte offsets."""
    log = lcm.EventLog(str(path), "w")
    for i in range(count):
        log.write_event(1_000_000 + 1000 * i, "DAMAGE_TEST", b"event %d" % i)
    log.close()
    offsets, pos, data = [], 0, path.read_bytes()
    while pos < len(data):
        offsets.append(pos)
        pos += 28 + len("DAMAGE_TEST") + len(b"event 0")
    return offsets


def damaged(tmp_path, how):
    path = tmp_path / f"{how}.lcmlog"
    offsets = small_log(path)
    data = bytearray(path.read_bytes())
    at = offsets[3]                                    # events 0-2 are whole, the damage is in event 3
    if how == "sync":
        data[at:at + 4] = b"\xde\xad\xbe\xef"
    elif how == "length":                              # the data length made huge (lcm-logplayer: SIGSEGV)
        data[at + 24:at + 28] = (0x7FFFFFF0).to_bytes(4, "big")
    elif how == "negative":
        data[at + 24:at + 28] = (0xFFFFFFF0).to_bytes(4, "big")
    elif how == "truncated":
        del data[at + 30:]
    path.write_bytes(bytes(data))
    return path, at


@pytest.mark.parametrize("how, what", [
    ("sync", "no valid event header (a bad sync word 0xDEADBEEF)"),
    ("length", "the last event is cut short (event 3 on DAMAGE_TEST needs"),
    ("negative", "no valid event header (a negative data length -16)"),
    ("truncated", "the last event is cut short (event 3 on a channel whose name is cut needs"),
])
def test_replay_plays_up_to_damage_then_names_it_and_fails(tmp_path, capsys, how, what):
    path, at = damaged(tmp_path, how)
    url = private_url()
    recorder = Recorder(url)
    assert main(["replay", str(path), "--lcm-url", url, "--speed", "100"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"workcell replay: {path}: {what}")
    assert f"at byte {at}; replayed the 3 events before it, nothing after it" in err[-1]
    assert not any("Traceback" in line for line in err)
    pump([recorder])
    assert [data for _, data in recorder.received] == [b"event 0", b"event 1", b"event 2"]


def test_replay_of_a_whole_log_publishes_every_event_and_succeeds(tmp_path, capsys):
    path = tmp_path / "whole.lcmlog"
    small_log(path)
    url = private_url()
    recorder = Recorder(url)
    assert main(["replay", str(path), "--lcm-url", url, "--speed", "100"]) == 0
    pump([recorder])
    assert [data for _, data in recorder.received] == [b"event %d" % i for i in range(6)]


def test_a_looping_replay_stops_cleanly_on_sigterm_and_ctrl_c(tmp_path):
    path = tmp_path / "loop.lcmlog"
    small_log(path)
    for signum in (signal.SIGTERM, signal.SIGINT):
        player = tool("replay", str(path), "--lcm-url", private_url(), "--loop", "--speed", "0.5")
        assert player.stderr.readline().startswith("replaying")
        time.sleep(0.2)                                   # inside a pass
        player.send_signal(signum)
        _, err = player.communicate(timeout=10)
        assert player.returncode == 0, err
        assert "Traceback" not in err


@pytest.mark.parametrize("content, words", [
    (None, "no such log file"),
    (b"", "is empty"),
    (b"this is not a log file at all", "not an lcm-logger file"),
])
def test_replay_refuses_what_is_not_a_log(tmp_path, capsys, content, words):
    path = tmp_path / "bad.lcmlog"
    if content is not None:
        path.write_bytes(content)
    assert main(["replay", str(path)]) == 1
    assert words in capsys.readouterr().err


def test_replay_and_log_refuse_paths_no_user_can_use(tmp_path, capsys):
    """A folder as the log, a log below a file, a log folder below a file: refused for root too."""
    plain = tmp_path / "plain.lcmlog"
    plain.write_bytes(logfile.SYNC_BYTES + b"\0" * 40)
    assert main(["replay", str(tmp_path)]) == 1
    assert f"{tmp_path} is not a file" in capsys.readouterr().err
    assert main(["replay", str(plain / "inner.lcmlog")]) == 1
    assert "no such log file" in capsys.readouterr().err
    assert main(["log", "--dir", str(plain / "logs"), "--lcm-url", private_url()]) == 1
    assert f"cannot create the log folder {plain / 'logs'}: Not a directory" in capsys.readouterr().err
    if os.geteuid() != 0:  # file permissions stop reads for any user but root
        plain.chmod(0)
        assert main(["replay", str(plain)]) == 1
        assert "cannot read" in capsys.readouterr().err


def test_option_errors_are_plain_messages(tmp_path, capsys):
    assert main(["log", "two words", "--dir", str(tmp_path)]) == 1
    assert main(["log", "--channels", "(", "--dir", str(tmp_path)]) == 1
    assert main(["log", "--lcm-url", "udpm://10.1.1.1:7667", "--dir", str(tmp_path)]) == 1
    log = tmp_path / "x.lcmlog"
    log.write_bytes(logfile.SYNC_BYTES + b"\0" * 40)
    assert main(["replay", str(log), "--speed", "-2"]) == 1
    assert main(["replay", str(log), "--to-python", "m:f", "--lcm-url", private_url()]) == 1
    err = capsys.readouterr().err
    for words in ("log name 'two words'", "not a valid regular expression", "not a multicast group",
                  "--speed -2", "drop --lcm-url"):
        assert words in err


def test_log_names_never_collide(tmp_path):
    import datetime
    now = datetime.datetime(2024, 5, 6, 7, 8, 9)
    first = lcm_tools.new_log_path(tmp_path, "cell", now)
    assert first.name == "cell-20240506-070809.lcmlog"
    first.touch()
    assert lcm_tools.new_log_path(tmp_path, "cell", now).name == "cell-20240506-070809-2.lcmlog"


# ----------------------------------------------------------------------------- many machines

def dsa_status_from_this_run(received, start_utime):
    """The DSA_STATUS packets (decoded) stamped by this run's sim_bridge (its --start-utime)."""
    ours = []
    for channel, data in received:
        if channel == "DSA_STATUS":
            msg = lcmtypes.decode(data, lcmtypes.TYPES["dsa_status_t"])
            if msg.utime >= start_utime:
                ours.append(msg)
    return ours


def multicast_route_problem(group):
    """Why this host cannot send to the group at all (no route, or not to an UP multicast
    interface), or None. A route to a multicast loopback still delivers ttl=1 locally."""
    device, source = doctor.read_route(group)
    if device is None:
        return f"no route for {group} ({source})"
    flags = doctor.read_links().get(device, set())
    if not {"UP", "MULTICAST"} <= flags:
        return f"{group} routes to {device}, which is not UP with MULTICAST ({', '.join(sorted(flags))})"
    return None


@pytest.mark.skipif(not SIM_BRIDGE.exists(), reason="sim_bridge is not built")
def test_non_default_url_with_ttl():
    """sim_bridge on its own group and port with ttl=1: heard there, not on the default URL."""
    problem = multicast_route_problem("239.255.76.68")
    if problem:
        pytest.skip(f"multicast cannot work on this host: {problem} (tools/workcell doctor prints the fix)")
    port = random.randint(20000, 60000)
    url = f"udpm://239.255.76.68:{port}?ttl=1"
    # A start time no other run uses, so traffic of other tests on the default URL cannot count.
    start_utime = 4_000_000_000_000_000 + random.randint(0, 10**12)
    on_url = Recorder(url, "DSA_STATUS")
    on_default = Recorder(bus.DEFAULT_LCM_URL, "DSA_STATUS")
    default_group_same_port = Recorder(f"udpm://239.255.76.67:{port}?ttl=0", "DSA_STATUS")
    sim = subprocess.Popen([str(SIM_BRIDGE), "--scene", str(SCENE), "--mode", "realtime", "--duration", "2",
                            "--lcm-url", url, "--start-utime", str(start_utime)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    pump([on_url, on_default, default_group_same_port], while_running=sim)
    _, err = sim.communicate(timeout=10)
    assert sim.returncode == 0, err
    heard = dsa_status_from_this_run(on_url.received, start_utime)
    assert heard, "no DSA_STATUS on the ttl=1 URL"
    assert [m.seq for m in heard] == sorted(m.seq for m in heard)
    assert dsa_status_from_this_run(on_default.received, start_utime) == []
    assert dsa_status_from_this_run(default_group_same_port.received, start_utime) == []


RT_CONTROLLER = paths.binary_path("rt_controller")


@pytest.mark.skipif(not (SIM_BRIDGE.exists() and RT_CONTROLLER.exists()), reason="the C++ processes are not built")
def test_cpp_processes_take_the_url_from_lcm_default_url(tmp_path):
    """Without --lcm-url, sim_bridge and rt_controller open $LCM_DEFAULT_URL, as liblcm intends."""
    url = private_url()
    environment = {**os.environ, "LCM_DEFAULT_URL": url}
    start_utime = 5_000_000_000_000_000 + random.randint(0, 10**12)
    on_url = Recorder(url, "DSA_STATUS|CONTROLLER_STATUS")
    on_default = Recorder(bus.DEFAULT_LCM_URL, "DSA_STATUS")
    with open(tmp_path / "rt_controller.err", "w") as controller_err, \
            open(tmp_path / "sim_bridge.err", "w") as sim_err:
        controller = subprocess.Popen([str(RT_CONTROLLER)], env=environment,
                                      stdout=subprocess.DEVNULL, stderr=controller_err)
        try:
            sim = subprocess.Popen([str(SIM_BRIDGE), "--scene", str(SCENE), "--mode", "realtime", "--duration", "1",
                                    "--start-utime", str(start_utime)],
                                   env=environment, stdout=subprocess.DEVNULL, stderr=sim_err)
            pump([on_url, on_default], while_running=sim)
            assert sim.wait(timeout=10) == 0, (tmp_path / "sim_bridge.err").read_text()
        finally:
            controller.send_signal(signal.SIGINT)
            controller.wait(timeout=10)
    assert dsa_status_from_this_run(on_url.received, start_utime), "sim_bridge did not publish on $LCM_DEFAULT_URL"
    assert "CONTROLLER_STATUS" in {channel for channel, _ in on_url.received}, \
        "rt_controller did not answer on $LCM_DEFAULT_URL: " + (tmp_path / "rt_controller.err").read_text()
    assert dsa_status_from_this_run(on_default.received, start_utime) == []


@pytest.mark.parametrize("program", ["sim_bridge/sim_bridge", "rt_controller/rt_controller",
                                     "rt_controller/ft_calibrate"])
def test_cpp_help_names_lcm_default_url(program):
    path = paths.binary_path(*program.split("/"))
    if not path.exists():
        pytest.skip(f"{program} is not built")
    done = subprocess.run([str(path), "--help"], capture_output=True, text=True, timeout=30)
    assert done.returncode == 0
    assert f"$LCM_DEFAULT_URL if set, else {bus.DEFAULT_LCM_URL}" in done.stdout


def test_counts_by_robot_label_a_two_arm_log_and_leave_a_single_arms_alone():
    from workcell.lcm_tools import robot_counts
    assert robot_counts({"CONTROLLER_STATUS": 5, "FT_WRENCH": 7, "SIM_CLOCK": 1}) == ""
    assert robot_counts({"RIGHT_CONTROLLER_STATUS": 4, "LEFT_FT_WRENCH": 3, "LEFT_CONTROLLER_STATUS": 2,
                         "SIM_CLOCK": 9, "left_DSA_STATUS": 1}) == " (left 5, right 4, shared 10)"
