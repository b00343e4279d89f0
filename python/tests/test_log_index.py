"""workcell.logfile.LogIndex: where each event of a log is (times, byte offsets) without its data —
agreement with EventReader, on-demand decoding, channel names of every length, and a cut or
corrupt log indexed up to the damage with the damage named.
"""
import warnings

import lcm
import numpy as np
import pytest

from workcell import lcmtypes, logfile
from workcell.logfile import LogError, LogIndex, LogTruncatedWarning

START_UTIME = 1_700_000_000_000_000
# Names of one length that differ only in their last byte, names over 8 and 16 bytes (read as
# several 8-byte words), and a one-letter one.
ODD_NAMES = ("SIM_CLOCK", "FT_WRENCH", "KINECT_SKELETON_TRUTH", "KINECT_SKELETON_TRUTX", "A")


def status(i):
    msg = lcmtypes.controller_status_t()
    msg.utime, msg.seq, msg.num_joints = 1000 * i, i, 6
    msg.joint_position = [0.01 * i + j for j in range(6)]
    msg.joint_velocity = msg.joint_reference = msg.joint_torque = [0.0] * 6
    msg.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
    msg.mode = i // 10
    return msg


def clock(i):
    msg = lcmtypes.sim_clock_t()
    msg.utime, msg.seq = 1000 * i, i
    return msg


def write_log(path, n=30):
    """n CONTROLLER_STATUS at 100 Hz and, between them, an event on each of ODD_NAMES."""
    log = lcm.EventLog(str(path), "w")
    for i in range(n):
        log.write_event(START_UTIME + 10_000 * i, "CONTROLLER_STATUS", status(i).encode())
        for k, name in enumerate(ODD_NAMES):
            log.write_event(START_UTIME + 10_000 * i + 100 * (k + 1), name, clock(i).encode())
    log.close()
    return path


@pytest.fixture
def log_path(tmp_path):
    return write_log(tmp_path / "run.lcm")


def reader_events(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with logfile.EventReader(path) as reader:
            return list(reader.events(resync=False))


def test_offsets_times_and_sizes_agree_with_the_event_reader(log_path):
    events = reader_events(log_path)
    with LogIndex(log_path) as index:
        assert len(index) == len(events) == 30 * (1 + len(ODD_NAMES))
        assert list(index.channels) == ["CONTROLLER_STATUS", *ODD_NAMES]  # order of first appearance
        assert index.damage is None and index.indexed_bytes == log_path.stat().st_size
        assert index.duration_s == pytest.approx(0.29 + 0.0005)
        for name, channel in index.channels.items():
            mine = [e for e in events if e.channel == name]
            assert len(channel) == len(mine) == 30
            np.testing.assert_array_equal(channel.offsets, [e.offset for e in mine])
            np.testing.assert_array_equal(channel.utime, [e.utime for e in mine])
            np.testing.assert_allclose(channel.times, [(e.utime - START_UTIME) * 1e-6 for e in mine])
            np.testing.assert_array_equal(channel.sizes, [len(e.data) for e in mine])
            assert [index.data(name, i) for i in range(30)] == [e.data for e in mine]


def test_latest_and_between_pick_events_by_log_time(log_path):
    with LogIndex(log_path) as index:
        assert index.latest("CONTROLLER_STATUS", -0.001) is None
        assert index.latest("CONTROLLER_STATUS", 0.0) == 0          # at or before: the same time counts
        assert index.latest("CONTROLLER_STATUS", 0.0999) == 9
        assert index.latest("CONTROLLER_STATUS", 0.1) == 10
        assert index.latest("CONTROLLER_STATUS", 99.0) == 29
        assert index.latest("NOT_LOGGED", 1.0) is None
        assert index.between("CONTROLLER_STATUS", 0.05, 0.1) == range(6, 11)
        assert index.between("NOT_LOGGED", 0.0, 1.0) == range(0)


def test_messages_decode_on_demand_and_columns_match_read_columns(log_path):
    with LogIndex(log_path) as index:
        msg = index.message("CONTROLLER_STATUS", 17)
        assert msg.encode() == status(17).encode()
        assert isinstance(index.message("FT_WRENCH", 3), lcmtypes.sim_clock_t)
        columns = index.columns("CONTROLLER_STATUS", ["mode", "joint_position"])
    expected = logfile.read_columns(log_path, {"CONTROLLER_STATUS": ["mode", "joint_position"]})
    np.testing.assert_array_equal(columns["mode"], expected["CONTROLLER_STATUS"]["mode"])
    np.testing.assert_array_equal(columns["joint_position"], expected["CONTROLLER_STATUS"]["joint_position"])


def test_an_undecodable_event_is_named_with_its_byte_offset(tmp_path):
    path = tmp_path / "bad.lcm"
    log = lcm.EventLog(str(path), "w")
    log.write_event(START_UTIME, "CONTROLLER_STATUS", status(0).encode())
    log.write_event(START_UTIME + 10, "CONTROLLER_STATUS", status(1).encode()[:-5])
    log.close()
    with LogIndex(path) as index:
        offset = int(index.channel("CONTROLLER_STATUS").offsets[1])
        with pytest.raises(LogError, match="event 1 \\(byte %d\\) on CONTROLLER_STATUS does not decode" % offset):
            index.message("CONTROLLER_STATUS", 1)
        with pytest.raises(LogError, match="no channel DSA_STATUS in the log; channels present: CONTROLLER_STATUS"):
            index.channel("DSA_STATUS")


def test_a_cut_log_is_indexed_up_to_the_cut_and_the_cut_named(log_path, tmp_path):
    data = log_path.read_bytes()
    last = reader_events(log_path)[-1]
    for cut_at in (last.offset + 3, last.offset + 30, len(data) - 1):   # in the header, name, data
        cut = tmp_path / ("cut_%d.lcm" % cut_at)
        cut.write_bytes(data[:cut_at])
        with pytest.warns(LogTruncatedWarning, match="at byte %d of %d, is truncated" % (last.offset, cut_at)):
            index = LogIndex(cut)
        with index:
            assert index.truncated_offset == last.offset
            assert index.damage[0] == last.offset and "cut short" in index.damage[1]
            assert len(index) == len(reader_events(log_path)) - 1
            assert len(index.channel(last.channel)) == 29
            assert index.data(ODD_NAMES[-2], 29) == reader_events(log_path)[-2].data


def test_corrupt_bytes_end_the_index_there_unless_resync(log_path, tmp_path):
    events = reader_events(log_path)
    at = events[60].offset
    spliced = tmp_path / "spliced.lcm"
    spliced.write_bytes(log_path.read_bytes()[:at] + b"\x00garbage!" + log_path.read_bytes()[at:])
    with LogIndex(spliced) as index:   # no warning: the index says it
        assert index.damage == (at, "no valid event header (a bad sync word 0x00676172)")
        assert len(index) == 60 and index.indexed_bytes == at
        np.testing.assert_array_equal(index.channel("CONTROLLER_STATUS").offsets,
                                      [e.offset for e in events[:60] if e.channel == "CONTROLLER_STATUS"])
    with pytest.warns(logfile.LogCorruptWarning, match="skipped 9 bytes"):
        index = LogIndex(spliced, resync=True)
    with index:
        assert len(index) == len(events) and index.skipped_bytes == 9 and index.damage[0] == at
        assert index.channel("CONTROLLER_STATUS").offsets[-1] == events[-1 - len(ODD_NAMES)].offset + 9


def test_a_header_with_impossible_lengths_is_damage_not_a_jump(log_path, tmp_path):
    data = bytearray(log_path.read_bytes())
    at = reader_events(log_path)[7].offset
    data[at + 24:at + 28] = (-5).to_bytes(4, "big", signed=True)          # a negative data length
    broken = tmp_path / "negative.lcm"
    broken.write_bytes(bytes(data))
    with LogIndex(broken) as index:
        assert index.damage == (at, "no valid event header (a negative data length -5)")
        assert len(index) == 7
    data = bytearray(log_path.read_bytes())
    data[at + 20:at + 24] = (5000).to_bytes(4, "big")                      # a channel name of 5000 bytes
    broken.write_bytes(bytes(data))
    with LogIndex(broken) as index:
        assert index.damage == (at, "no valid event header (a channel name length of 5000)")
        assert len(index) == 7


def test_a_short_name_at_the_very_end_and_empty_or_foreign_files(tmp_path):
    path = tmp_path / "tail.lcm"
    log = lcm.EventLog(str(path), "w")
    log.write_event(START_UTIME, "KINECT_SKELETON_TRUTH", b"")   # the name's last word passes the end
    log.close()
    with LogIndex(path) as index:
        assert list(index.channels) == ["KINECT_SKELETON_TRUTH"] and index.data("KINECT_SKELETON_TRUTH", 0) == b""
    empty = tmp_path / "empty.lcm"
    empty.write_bytes(b"")
    with LogIndex(empty) as index:
        assert len(index) == 0 and index.channels == {} and index.damage is None and index.duration_s == 0.0
    foreign = tmp_path / "notes.txt"
    foreign.write_text("not a log")
    with pytest.raises(LogError, match="is not an lcm-logger file"):
        LogIndex(foreign)
    with pytest.raises(LogError, match="no such log file"):
        LogIndex(tmp_path / "missing.lcm")


def cloud(n, seed=0):
    rng = np.random.default_rng(seed)
    msg = lcmtypes.point_cloud_t()
    msg.utime, msg.seq, msg.frame = 123, 4, "kinect_rgb_optical"
    msg.num_points, msg.xyz = n, [tuple(p) for p in rng.uniform(-1, 1, (n, 3)).astype(np.float32).tolist()]
    msg.num_colors, msg.rgb = n, [bytes(c) for c in rng.integers(0, 255, (n, 3), np.uint8)]
    return msg


def test_decode_flat_agrees_with_the_generated_decoder():
    msg = cloud(500)
    data = msg.encode()
    flat = logfile.decode_flat(data, lcmtypes.point_cloud_t)
    generated = lcmtypes.decode(data)
    assert (flat.utime, flat.seq, flat.frame, flat.num_points, flat.num_colors) == (123, 4, "kinect_rgb_optical", 500, 500)
    np.testing.assert_array_equal(flat.xyz, np.array(generated.xyz, np.float32))
    assert flat.xyz.dtype == np.float32 and flat.xyz.shape == (500, 3)
    np.testing.assert_array_equal(flat.rgb, np.frombuffer(b"".join(generated.rgb), np.uint8).reshape(500, 3))
    depth = lcmtypes.depth_image_t()
    depth.frame, depth.encoding, depth.width, depth.height, depth.row_stride = "kinect_depth_optical", "16UC1", 4, 2, 8
    depth.fx, depth.size, depth.data = 525.0, 16, bytes(range(16))
    flat = logfile.decode_flat(depth.encode(), lcmtypes.depth_image_t)
    assert flat.data == depth.data and flat.fx == 525.0 and flat.encoding == "16UC1" and flat.width == 4
    assert logfile.flat_type(lcmtypes.point_cloud_t) and not logfile.flat_type(lcmtypes.obstacle_list_t)
    assert not logfile.flat_type(lcmtypes.skeleton_t)   # an array of strings


def test_decode_flat_refuses_what_the_generated_decoder_refuses():
    data = cloud(50).encode()
    for bad, reason in ((data[:-4], "ends inside rgb"), (data + b"\0", "1 bytes follow the message"),
                        (status(0).encode(), "fingerprint")):
        with pytest.raises(ValueError, match=reason):
            logfile.decode_flat(bad, lcmtypes.point_cloud_t)
    hostile = bytearray(data)
    offset = 8 + 16 + 4 + len("kinect_rgb_optical") + 1      # num_points
    hostile[offset:offset + 4] = (2 ** 28).to_bytes(4, "big")
    with pytest.raises(ValueError, match="ends inside xyz"):
        logfile.decode_flat(bytes(hostile), lcmtypes.point_cloud_t)


def test_big_flat_messages_come_from_the_index_with_arrays(tmp_path):
    path = tmp_path / "clouds.lcm"
    log = lcm.EventLog(str(path), "w")
    small, big = cloud(10, 1), cloud(5000, 2)           # 150 bytes, 75 kB
    log.write_event(START_UTIME, "KINECT_POINTS", small.encode())
    log.write_event(START_UTIME + 1, "KINECT_POINTS", big.encode())
    log.close()
    with LogIndex(path) as index:
        assert isinstance(index.message("KINECT_POINTS", 0).xyz, list)      # the generated decoder
        shown = index.message("KINECT_POINTS", 1)
        assert isinstance(shown.xyz, np.ndarray)
        np.testing.assert_array_equal(shown.xyz, np.array(big.xyz, np.float32))


def test_the_c_header_walk_and_the_python_one_agree_on_whole_cut_and_garbage_logs(tmp_path):
    _kernels = pytest.importorskip("workcell._kernels")
    path = tmp_path / "run.lcm"
    write_log(path, n=40)
    whole = path.read_bytes()
    rng = np.random.default_rng(5)
    cases = [whole, whole[:-7], whole[:len(whole) // 2], whole + b"\x00" * 13, b"", whole[:20],
             bytes(rng.integers(0, 256, 4000, dtype=np.uint8)), b"\xff" * 64]
    for data in cases:
        for start in (0, 3):
            if start > len(data):
                continue
            expected, expected_end = logfile._header_steps_python(data, len(data), start)
            steps, end = _kernels.event_log_steps(data, start)
            np.testing.assert_array_equal(steps, expected)
            assert end == expected_end
    with pytest.raises(ValueError, match="start"):
        _kernels.event_log_steps(whole, -1)
