"""workcell.logfile: reading lcm-logger files offline — round trip through lcm.EventLog, fields
and CSV, a truncated tail, garbage between events, undecodable events, replay and the CLI.
"""
import csv
import subprocess
import sys
import time
import warnings

import lcm
import numpy as np
import pytest

from workcell import lcmtypes, logfile
from workcell.logfile import LogError, LogTruncatedWarning

START_UTIME = 1_700_000_000_000_000


def controller_status(i):
    msg = lcmtypes.controller_status_t()
    msg.utime = 1000 * i
    msg.seq = i
    msg.num_joints = 6
    msg.joint_position = [0.1 * i + j for j in range(6)]
    msg.joint_velocity = [-0.5 * i] * 6
    msg.joint_reference = [0.0] * 6
    msg.joint_torque = [float(j) for j in range(6)]
    msg.tcp_pose.position = [0.4 + 0.001 * i, 0.0, 0.3]
    msg.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
    msg.filter_active = i % 2 == 1
    msg.safety_text = "status %d" % i
    return msg


def wrench(i):
    msg = lcmtypes.wrench_t()
    msg.utime = 1000 * i
    msg.force = [0.0, 0.0, -9.81 - i]
    msg.torque = [0.01 * i, 0.0, 0.0]
    return msg


def write_log(path, n=20, extra=None):
    """A log of n CONTROLLER_STATUS at 100 Hz and n FT_WRENCH between them (+ extra events)."""
    log = lcm.EventLog(str(path), "w")
    for i in range(n):
        log.write_event(START_UTIME + 10_000 * i, "CONTROLLER_STATUS",
                        controller_status(i).encode())
        log.write_event(START_UTIME + 10_000 * i + 500, "FT_WRENCH", wrench(i).encode())
    for utime, channel, data in extra or ():
        log.write_event(utime, channel, data)
    log.close()
    return path


@pytest.fixture
def log_path(tmp_path):
    return write_log(tmp_path / "run.lcm")


def test_round_trip_reads_back_identical_fields(log_path):
    ch = logfile.read_channel(log_path, "CONTROLLER_STATUS")
    assert ch.msg_cls is lcmtypes.controller_status_t  # found from the fingerprint
    assert len(ch) == 20 and not ch.truncated and ch.refused == 0
    np.testing.assert_array_equal(ch.utime, START_UTIME + 10_000 * np.arange(20))
    np.testing.assert_allclose(ch.times, 0.01 * np.arange(20))
    expected = [controller_status(i) for i in range(20)]
    np.testing.assert_array_equal(ch.field("joint_position"),
                                  [m.joint_position for m in expected])
    assert ch.field("joint_position").shape == (20, 6)
    np.testing.assert_array_equal(ch.field("tcp_pose.position"),
                                  [m.tcp_pose.position for m in expected])
    np.testing.assert_array_equal(ch.field("joint_position[2]"),
                                  [m.joint_position[2] for m in expected])
    np.testing.assert_array_equal(ch.field("seq"), np.arange(20))
    assert ch.field("filter_active").tolist() == [i % 2 == 1 for i in range(20)]
    assert ch.field("safety_text")[3] == "status 3"
    np.testing.assert_allclose(ch.message_times(), 0.001 * np.arange(20))
    assert [m.encode() for m in ch.messages] == [m.encode() for m in expected]

    ft = logfile.read_channel(log_path, "FT_WRENCH", lcmtypes.wrench_t)
    np.testing.assert_allclose(ft.times, 0.01 * np.arange(20) + 0.0005)  # same time axis
    np.testing.assert_array_equal(ft.field("force")[:, 2], [-9.81 - i for i in range(20)])


def test_own_framing_reader_agrees_with_lcm_eventlog(log_path):
    with logfile.EventReader(log_path) as reader:
        ours = [(e.eventnum, e.utime, e.channel, e.data) for e in reader.events()]
    theirs = [(e.eventnum, e.timestamp, e.channel, e.data) for e in lcm.EventLog(str(log_path))]
    assert ours == theirs and len(ours) == 40


def test_lcm_eventlog_does_not_report_a_truncated_tail(log_path, tmp_path):
    """Why logfile parses the framing itself: lcm.EventLog stops silently on a cut event."""
    cut = tmp_path / "cut.lcm"
    cut.write_bytes(log_path.read_bytes()[:-7])
    events = list(lcm.EventLog(str(cut)))  # no exception
    assert len(events) == 39


def test_a_truncated_last_event_yields_the_complete_ones_and_is_reported(log_path, tmp_path):
    data = log_path.read_bytes()
    with logfile.EventReader(log_path) as reader:
        offsets = [e.offset for e in reader.events()]
    last_start = offsets[-1]  # the last event is an FT_WRENCH
    for cut_at in (last_start + 10, last_start + 35, len(data) - 1):  # in header, channel, data
        cut = tmp_path / ("cut_%d.lcm" % cut_at)
        cut.write_bytes(data[:cut_at])
        with pytest.warns(LogTruncatedWarning) as caught:
            ft = logfile.read_channel(cut, "FT_WRENCH")
        message = str(caught[0].message)
        assert str(cut) in message and "at byte %d" % last_start in message
        assert ft.truncated and ft.truncated_offset == last_start
        assert len(ft) == 19
        with pytest.warns(LogTruncatedWarning):
            status = logfile.read_channel(cut, "CONTROLLER_STATUS")
        assert len(status) == 20 and status.truncated


def test_garbage_between_events_is_skipped_and_reported(log_path, tmp_path):
    data = log_path.read_bytes()
    with logfile.EventReader(log_path) as reader:
        offsets = [e.offset for e in reader.events()]
    spliced = tmp_path / "spliced.lcm"
    spliced.write_bytes(data[:offsets[10]] + b"\x00garbage!" + data[offsets[10]:])
    with pytest.warns(logfile.LogCorruptWarning, match="skipped 9 bytes"):
        ch = logfile.read_channel(spliced, "CONTROLLER_STATUS")
    assert len(ch) == 20


def test_undecodable_events_are_counted_and_skipped(tmp_path):
    good = wrench(0).encode()
    path = write_log(tmp_path / "bad.lcm", n=5, extra=[
        (START_UTIME + 100_000, "FT_WRENCH", good[:-4]),                  # truncated packet
        (START_UTIME + 110_000, "FT_WRENCH", controller_status(0).encode()),  # foreign type
        (START_UTIME + 120_000, "FT_WRENCH", good),
    ])
    with pytest.warns(UserWarning, match="2 of 8 events on FT_WRENCH"):
        ft = logfile.read_channel(path, "FT_WRENCH")
    assert (len(ft), ft.refused) == (6, 2)
    assert "truncated" in ft.refusals[0] and "controller_status_t" in ft.refusals[1]


def test_missing_channel_and_wrong_or_unknown_types_are_clear_errors(log_path, tmp_path):
    with pytest.raises(LogError, match="no channel DSA_STATUS in the log; channels present: "
                                       "CONTROLLER_STATUS, FT_WRENCH"):
        logfile.read_channel(log_path, "DSA_STATUS")
    with pytest.raises(LogError, match="carries controller_status_t x20, not wrench_t"):
        logfile.read_channel(log_path, "CONTROLLER_STATUS", lcmtypes.wrench_t)
    foreign = write_log(tmp_path / "foreign.lcm", n=1,
                        extra=[(START_UTIME, "OTHER", b"\x12\x34\x56\x78\x9a\xbc\xde\xf0rest")])
    with pytest.raises(LogError, match=r"event 0 \(byte \d+\) on OTHER carries fingerprint 123456789abcdef0, "
                                       "a type described neither by the log's types nor by this build's"):
        logfile.read_channel(foreign, "OTHER")


def test_bad_files_are_clear_errors(tmp_path):
    with pytest.raises(LogError, match="no such log file"):
        logfile.read_channel(tmp_path / "absent.lcm", "X")
    text = tmp_path / "notes.txt"
    text.write_text("not a log\n")
    with pytest.raises(LogError, match="not an lcm-logger file"):
        logfile.summarize(text)
    empty = tmp_path / "empty.lcm"
    empty.write_bytes(b"")
    assert logfile.summarize(empty).events == 0
    with pytest.raises(LogError, match="channels present: none, the log is empty"):
        logfile.read_channel(empty, "X")


def test_field_errors_name_the_field_and_list_the_fields(log_path):
    ch = logfile.read_channel(log_path, "CONTROLLER_STATUS")
    with pytest.raises(LogError, match=r"controller_status_t has no field 'nope'; its fields: "
                                       r"utime, seq, .*tcp_pose.position"):
        ch.field("nope")
    with pytest.raises(LogError, match=r"tcp_pose is a pose_t: name one of its fields "
                                       r"\(tcp_pose.utime, tcp_pose.position"):
        ch.field("tcp_pose")
    with pytest.raises(LogError, match="index 6 is out of range"):
        ch.field("joint_position[6]")
    with pytest.raises(LogError, match="utime is not a message"):
        ch.field("utime.x")


def test_a_field_whose_length_changes_is_a_clear_error(tmp_path):
    short = controller_status(1)
    short.num_joints = 3
    for name in ("joint_position", "joint_velocity", "joint_reference", "joint_torque"):
        setattr(short, name, getattr(short, name)[:3])
    path = write_log(tmp_path / "ragged.lcm", n=2,
                     extra=[(START_UTIME + 50_000, "CONTROLLER_STATUS", short.encode())])
    ch = logfile.read_channel(path, "CONTROLLER_STATUS")
    with pytest.raises(LogError, match=r"joint_position on CONTROLLER_STATUS changes shape: "
                                       r"\(6,\) in message 0, \(3,\) in message 2"):
        ch.field("joint_position")
    assert ch.field("seq").tolist() == [0, 1, 1]


def test_csv_has_a_column_per_element(log_path, tmp_path):
    ch = logfile.read_channel(log_path, "CONTROLLER_STATUS")
    out = ch.to_csv(tmp_path / "out" / "status.csv", ["seq", "joint_position", "tcp_pose.position"])
    rows = list(csv.reader(open(out)))
    assert rows[0] == (["time_s", "utime", "seq"] + ["joint_position[%d]" % j for j in range(6)]
                       + ["tcp_pose.position[%d]" % j for j in range(3)])
    assert len(rows) == 21
    row = rows[1 + 4]  # after the header: message 4
    assert float(row[0]) == pytest.approx(0.04) and int(row[1]) == START_UTIME + 40_000
    assert int(row[2]) == 4
    assert [float(v) for v in row[3:9]] == controller_status(4).joint_position
    assert float(row[9]) == controller_status(4).tcp_pose.position[0]


def test_csv_default_fields_cover_the_type(log_path, tmp_path):
    ch = logfile.read_channel(log_path, "CONTROLLER_STATUS")
    header = next(csv.reader(open(ch.to_csv(tmp_path / "all.csv"))))
    assert "tcp_pose.orientation[3]" in header and "safety_text" in header
    assert "cycles" in header


def test_summary_counts_types_and_times(log_path):
    summary = logfile.summarize(log_path)
    assert summary.events == 40 and summary.truncated_offset is None
    assert list(summary.channels) == ["CONTROLLER_STATUS", "FT_WRENCH"]
    status = logfile.channels(log_path)["CONTROLLER_STATUS"]
    assert (status.count, status.type_name) == (20, "controller_status_t")
    assert status.last_s == pytest.approx(0.19)
    assert status.rate_hz == pytest.approx(100.0)


def test_replay_to_python_calls_handlers_in_log_order(log_path):
    order = []
    result = logfile.replay_to_python(log_path, {
        "CONTROLLER_STATUS": lambda msg: order.append(("status", msg.seq)),
        "FT_WRENCH": lambda msg: order.append(("ft", msg.utime // 1000)),
    })
    assert order == [(kind, i) for i in range(20) for kind in ("status", "ft")]
    assert result.handled == {"CONTROLLER_STATUS": 20, "FT_WRENCH": 20}
    assert not result.refused

    seen = []
    only = logfile.replay_to_python(log_path, {}, channels_regex="FT_.*",
                                    default_handler=lambda ch, msg: seen.append(ch))
    assert seen == ["FT_WRENCH"] * 20 and only.handled == {"FT_WRENCH": 20}


def test_replay_to_python_passes_the_log_time_when_asked(log_path):
    statuses, others = [], []
    logfile.replay_to_python(log_path, {"CONTROLLER_STATUS": lambda msg, t: statuses.append((msg.utime, t))},
                             default_handler=lambda ch, msg, t: others.append((ch, t)), with_log_time=True)
    # The logger's timestamps (write_log), not the messages' own utime (1000 * i).
    assert statuses == [(1000 * i, START_UTIME + 10_000 * i) for i in range(20)]
    assert others == [("FT_WRENCH", START_UTIME + 10_000 * i + 500) for i in range(20)]


def test_replay_counts_undecodable_events(tmp_path):
    path = write_log(tmp_path / "r.lcm", n=3,
                     extra=[(START_UTIME + 30_000, "FT_WRENCH", b"\x01\x02")])
    result = logfile.replay_to_python(path, {"FT_WRENCH": lambda msg: None}, speed=100.0)
    assert result.handled == {"FT_WRENCH": 3} and result.refused == {"FT_WRENCH": 1}
    with pytest.raises(ValueError, match="speed"):
        logfile.replay_to_python(path, {}, speed=0)


def test_replay_keeps_the_logs_pace_at_each_speed(tmp_path):
    """Handler calls spread as the log's timestamps say, divided by the speed; judged by the median
    slope between events half the log apart, which a late call or a late start barely moves."""
    path = tmp_path / "paced.lcm"
    log = lcm.EventLog(str(path), "w")
    log_s = np.arange(26) * 0.04  # 26 events over 1 s
    for i, t in enumerate(log_s):
        log.write_event(START_UTIME + int(t * 1e6), "FT_WRENCH", wrench(i).encode())
    log.close()
    half = len(log_s) // 2
    for speed in (1.0, 4.0):
        calls = []
        logfile.replay_to_python(path, {"FT_WRENCH": lambda msg: calls.append(time.monotonic())}, speed=speed)
        wall = np.array(calls)
        assert len(wall) == len(log_s)
        slope = np.median((wall[half:] - wall[:-half]) / (log_s[half:] - log_s[:-half]))
        assert 0.8 < slope * speed < 1.25, (speed, slope)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "workcell.logfile", *map(str, args)],
                          capture_output=True, text=True, timeout=60)


def test_cli_summary_csv_and_errors(log_path, tmp_path):
    summary = run_cli(log_path)
    assert summary.returncode == 0, summary.stderr
    assert "40 events" in summary.stdout
    assert "CONTROLLER_STATUS" in summary.stdout and "controller_status_t" in summary.stdout

    out = tmp_path / "ft.csv"
    written = run_cli(log_path, "--channel", "FT_WRENCH", "--csv", out,
                      "--fields", "force,torque[0]")
    assert written.returncode == 0, written.stderr
    assert next(csv.reader(open(out))) == ["time_s", "utime", "force[0]", "force[1]", "force[2]",
                                           "torque[0]"]

    info = run_cli(log_path, "--channel", "FT_WRENCH")
    assert "20 messages of wrench_t" in info.stdout
    assert "fields: utime, seq, frame, force, torque" in info.stdout

    missing = run_cli(log_path, "--channel", "NOPE")
    assert missing.returncode == 1
    assert "error:" in missing.stderr and "channels present" in missing.stderr
    assert "Traceback" not in missing.stderr

    bad_field = run_cli(log_path, "--channel", "FT_WRENCH", "--csv", out, "--fields", "forse")
    assert bad_field.returncode == 1 and "wrench_t has no field 'forse'" in bad_field.stderr

    cut = tmp_path / "cut.lcm"
    cut.write_bytes(log_path.read_bytes()[:-3])
    truncated = run_cli(cut)
    assert truncated.returncode == 0 and "warning:" in truncated.stderr
    assert "truncated" in truncated.stderr and "39 events" in truncated.stdout


def test_a_clean_log_without_types_warns_only_that_it_carries_none(log_path):
    for read in (lambda: logfile.read_channel(log_path, "CONTROLLER_STATUS"), lambda: logfile.summarize(log_path)):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = read()
        assert [type(w.message) for w in caught] == [logfile.LogTypesWarning]
        assert result.notes == [str(caught[0].message)]
        assert "the log carries no types" in result.notes[0] and str(log_path) in result.notes[0]


def test_printed_warnings_reach_the_stream_even_when_the_block_fails(log_path, tmp_path):
    import io
    cut = tmp_path / "cut.lcm"
    cut.write_bytes(log_path.read_bytes()[:-3])
    stream = io.StringIO()
    with pytest.raises(logfile.LogError, match="NOPE"):
        with logfile.printed_warnings(stream):
            logfile.read_channel(cut, "FT_WRENCH")
            logfile.read_channel(cut, "NOPE")
    lines = stream.getvalue().splitlines()
    assert lines and all(line.startswith("warning: ") for line in lines)
    assert "truncated" in lines[0]


@pytest.mark.filterwarnings("ignore:.*the log carries no types")
def test_the_summary_of_a_two_arm_log_labels_and_groups_channels_by_robot(tmp_path, capsys):
    from workcell.logfile import _print_summary
    status = controller_status(1).encode()
    path = write_log(tmp_path / "two.lcm", n=2, extra=[
        (START_UTIME + 30_000, "RIGHT_CONTROLLER_STATUS", status),
        (START_UTIME + 31_000, "LEFT_CONTROLLER_STATUS", status),
        (START_UTIME + 32_000, "RIGHT_FT_WRENCH", wrench(1).encode()),
        (START_UTIME + 33_000, "left_CONTROLLER_STATUS", status)])    # a malformed prefix: no robot's
    summary = logfile.summarize(path)
    assert summary.channels["LEFT_CONTROLLER_STATUS"].robot == "left"
    assert summary.channels["RIGHT_FT_WRENCH"].robot == "right"
    assert summary.channels["CONTROLLER_STATUS"].robot == "" == summary.channels["left_CONTROLLER_STATUS"].robot
    _print_summary(summary)
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[:2] == ["robot", "channel"]
    rows = [line.split()[:2] for line in lines[2:]]
    assert rows == [["-", "CONTROLLER_STATUS"], ["-", "FT_WRENCH"], ["-", "left_CONTROLLER_STATUS"],
                    ["left", "LEFT_CONTROLLER_STATUS"], ["right", "RIGHT_CONTROLLER_STATUS"],
                    ["right", "RIGHT_FT_WRENCH"]]


@pytest.mark.filterwarnings("ignore:.*the log carries no types")
def test_the_summary_of_a_single_arm_log_has_no_robot_column(log_path, capsys):
    from workcell.logfile import _print_summary
    _print_summary(logfile.summarize(log_path))
    assert capsys.readouterr().out.splitlines()[1].split()[0] == "channel"
