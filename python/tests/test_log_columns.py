"""workcell.logfile.read_columns: fields of many messages as numpy columns, checked against the
generated decoder (read_channel) for every workcell type, and the errors for a log it cannot read.
"""
import struct

import lcm
import numpy as np
import pytest

from workcell import lcmtypes, logfile
from workcell.logfile import LogError, LogTruncatedWarning

PRIMITIVES = {"int8_t", "int16_t", "int32_t", "int64_t", "float", "double", "boolean", "byte", "string"}
INTEGER_RANGES = {"int8_t": 2 ** 7, "int16_t": 2 ** 15, "int32_t": 2 ** 31, "int64_t": 2 ** 63}


def nested(typename):
    return None if typename in PRIMITIVES else lcmtypes.TYPES[typename.split(".")[-1]]


def random_value(typename, rng, text_length):
    if typename == "string":
        return "".join(rng.choice(list("abcxyz_ü")) for _ in range(text_length))
    if typename == "boolean":
        return bool(rng.integers(2))
    if typename == "byte":
        return int(rng.integers(256))
    if typename in INTEGER_RANGES:
        limit = INTEGER_RANGES[typename]
        return int(rng.integers(-limit, limit, dtype=np.int64))
    if typename == "float":
        return float(np.float32(rng.normal(0, 100)))
    return float(rng.normal(0, 1e3))


def random_message(cls, rng, sizes, text_length):
    """A message of `cls` with random contents; variable array sizes from `sizes` (field -> n)."""
    msg = cls()
    sized_by = {d for dims in cls.__dimensions__ if dims for d in dims if isinstance(d, str)}
    for name in sized_by:
        setattr(msg, name, sizes.get(name, 2))

    def filled(typename, shape):
        if not shape:
            inner = nested(typename)
            if inner is not None:
                return random_message(inner, rng, sizes, text_length)
            return random_value(typename, rng, text_length)
        values = [filled(typename, shape[1:]) for _ in range(shape[0])]
        return bytes(values) if typename == "byte" and len(shape) == 1 else values

    for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        if name in sized_by:
            continue
        shape = [getattr(msg, d) if isinstance(d, str) else int(d) for d in (dims or ())]
        setattr(msg, name, filled(typename, shape))
    return msg


def leaf_fields(cls, prefix=""):
    """Every field read_columns reads as a column: primitives and their arrays, single strings,
    the fields of nested messages that are not in arrays."""
    fields = []
    for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        inner = nested(typename)
        if inner is not None:
            if not dims:
                fields += leaf_fields(inner, prefix + name + ".")
        elif typename != "string" or not dims:
            fields.append(prefix + name)
    return fields


def write_log(path, events):
    log = lcm.EventLog(str(path), "w")
    for utime, channel, data in events:
        log.write_event(utime, channel, data)
    log.close()
    return path


def expected_column(channel, field):
    """The field of each message, as read_channel (the generated decoder) gives it."""
    return [logfile._as_array(logfile._value(m, logfile._parse_path(field), field)) for m in channel.messages]


@pytest.mark.parametrize("name", sorted(lcmtypes.TYPES))
def test_every_type_reads_as_the_generated_decoder_does(tmp_path, name):
    cls = lcmtypes.TYPES[name]
    rng = np.random.default_rng(sum(map(ord, name)))
    # One size per variable array (a column has one shape), strings of changing lengths: several
    # byte layouts in one channel, interleaved with another channel.
    messages = [random_message(cls, rng, {}, text_length=int(rng.integers(0, 4))) for _ in range(12)]
    events = []
    for i, msg in enumerate(messages):
        events.append((1000 + 10 * i, "UNDER_TEST", msg.encode()))
        events.append((1005 + 10 * i, "OTHER", lcmtypes.sim_clock_t().encode()))
    path = write_log(tmp_path / "log.lcm", events)
    fields = leaf_fields(cls)
    columns = logfile.read_columns(path, {"UNDER_TEST": fields})["UNDER_TEST"]
    reference = logfile.read_channel(path, "UNDER_TEST")
    assert set(columns) == set(fields)
    for field in fields:
        expected = expected_column(reference, field)
        assert len(columns[field]) == len(messages), field
        for row, value in zip(columns[field], expected):
            assert np.array_equal(row, value), (field, row, value)


def test_indexed_fields_strings_and_native_dtypes(tmp_path):
    events = []
    for i in range(30):
        w = lcmtypes.wrench_t()
        w.utime, w.frame = 1000 * i, "hdd" if i % 3 else "sensor_frame"
        w.force, w.torque = [i, -i, 9.81 + i], [0.5 * i, 0.0, -0.5 * i]
        w.saturated = [i % 2 == 0] * 6
        events.append((1000 * i, "HDD_WRENCH", w.encode()))
    path = write_log(tmp_path / "w.lcm", events)
    wanted = {"HDD_WRENCH": ["utime", "force", "force[2]", "frame", "saturated[1]"]}
    c = logfile.read_columns(path, wanted)["HDD_WRENCH"]
    assert c["utime"].dtype == np.int64 and c["force"].dtype == np.float64 and c["force"].dtype.isnative
    np.testing.assert_array_equal(c["force"][:, 0], np.arange(30))
    np.testing.assert_array_equal(c["force[2]"], 9.81 + np.arange(30))
    assert c["frame"].tolist() == ["hdd" if i % 3 else "sensor_frame" for i in range(30)]
    assert c["saturated[1]"].dtype == bool and c["saturated[1]"].tolist() == [i % 2 == 0 for i in range(30)]


def wrench_log(path, n=20, extra=()):
    events = []
    for i in range(n):
        w = lcmtypes.wrench_t()
        w.utime, w.frame, w.force = 1000 * i, "hdd", [0.0, 0.0, float(i)]
        events.append((1000 * i, "HDD_WRENCH", w.encode()))
    return write_log(path, list(events) + list(extra))


def test_a_cut_log_is_an_error_naming_the_event_and_channel(tmp_path):
    path = wrench_log(tmp_path / "w.lcm")
    cut = tmp_path / "cut.lcm"
    cut.write_bytes(path.read_bytes()[:-7])
    with pytest.raises(LogError, match=r"truncated \(event 19 on HDD_WRENCH needs"):
        logfile.read_columns(cut, {"HDD_WRENCH": ["utime"]})
    with pytest.warns(LogTruncatedWarning):
        columns = logfile.read_columns(cut, {"HDD_WRENCH": ["force[2]"]}, allow_truncated=True)
    np.testing.assert_array_equal(columns["HDD_WRENCH"]["force[2]"], np.arange(19))


def test_garbage_between_events_is_an_error(tmp_path):
    path = wrench_log(tmp_path / "w.lcm")
    data = path.read_bytes()
    middle = data.index(b"\xed\xa1\xda\x01", len(data) // 2)
    (tmp_path / "bad.lcm").write_bytes(data[:middle] + b"garbage!" + data[middle:])
    with pytest.raises(LogError, match="no valid event"):
        logfile.read_columns(tmp_path / "bad.lcm", {"HDD_WRENCH": ["utime"]})


def test_a_message_that_does_not_decode_names_its_event(tmp_path):
    good = lcmtypes.wrench_t()
    good.frame = "hdd"
    broken = good.encode()[:-9]                         # the right fingerprint, the body cut short
    path = wrench_log(tmp_path / "w.lcm", n=3, extra=[(5000, "HDD_WRENCH", broken)])
    with pytest.raises(LogError, match=r"event 3 \(byte \d+\) on HDD_WRENCH does not decode as wrench_t"):
        logfile.read_columns(path, {"HDD_WRENCH": ["force"]})
    longer = bytearray(good.encode())
    longer[24:28] = struct.pack(">I", 1000)             # the frame's length beyond the message
    path = wrench_log(tmp_path / "x.lcm", n=3, extra=[(5000, "HDD_WRENCH", bytes(longer))])
    with pytest.raises(LogError, match=r"event 3 .* on HDD_WRENCH does not decode as wrench_t: frame"):
        logfile.read_columns(path, {"HDD_WRENCH": ["force"]})


def test_another_type_on_the_channel(tmp_path):
    path = wrench_log(tmp_path / "w.lcm", n=3, extra=[(5000, "HDD_WRENCH", lcmtypes.sim_clock_t().encode())])
    with pytest.raises(LogError, match=r"event 3 .* on HDD_WRENCH is sim_clock_t, not wrench_t: the messages on "
                                       r"HDD_WRENCH are not all wrench_t"):
        logfile.read_columns(path, {"HDD_WRENCH": ["force"]})
    clocks = write_log(tmp_path / "c.lcm", [(1, "HDD_WRENCH", lcmtypes.sim_clock_t().encode())])
    with pytest.raises(LogError, match="not all wrench_t"):
        logfile.read_columns(clocks, {"HDD_WRENCH": ["utime"]}, types={"HDD_WRENCH": lcmtypes.wrench_t})


def test_a_type_given_by_name_is_checked_not_forced(tmp_path):
    """types={channel: "wrench_t"}: the messages must be of a type of that name (decoded by the
    log's own definition, which need not be this build's); another type is an error naming both."""
    path = wrench_log(tmp_path / "w.lcm", n=3)
    by_name = logfile.read_columns(path, "HDD_WRENCH", ["force"], types={"HDD_WRENCH": "workcell.wrench_t"})
    forced = logfile.read_columns(path, "HDD_WRENCH", ["force"], types={"HDD_WRENCH": lcmtypes.wrench_t})
    np.testing.assert_array_equal(by_name["force"], forced["force"])
    clocks = write_log(tmp_path / "c.lcm", [(1, "HDD_WRENCH", lcmtypes.sim_clock_t().encode())] * 2)
    with pytest.raises(LogError, match=r"event 0 \(byte 0\) on HDD_WRENCH is sim_clock_t, not wrench_t: the messages on HDD_WRENCH are not all wrench_t"):
        logfile.read_columns(clocks, "HDD_WRENCH", ["utime"], types={"HDD_WRENCH": "wrench_t"})


def test_missing_channel_unknown_field_and_changing_shape(tmp_path):
    path = wrench_log(tmp_path / "w.lcm")
    with pytest.raises(LogError, match="0 message\\(s\\) on HDD_MOCAP; channels present: HDD_WRENCH"):
        logfile.read_columns(path, {"HDD_MOCAP": ["utime"]})
    with pytest.raises(LogError, match="no numeric or text field 'forse'.*force"):
        logfile.read_columns(path, {"HDD_WRENCH": ["forse"]})
    events = []
    for i, markers in enumerate([4, 4, 5]):
        m = lcmtypes.mocap_t()
        m.num_markers, m.positions, m.visible = markers, [[0.0] * 3] * markers, [True] * markers
        events.append((i, "HDD_MOCAP", m.encode()))
    mocap = write_log(tmp_path / "m.lcm", events)
    with pytest.raises(LogError, match=r"positions on HDD_MOCAP changes shape between messages \(\(4, 3\), \(5, 3\)\)"):
        logfile.read_columns(mocap, {"HDD_MOCAP": ["positions"]})
    # What does not depend on the marker count stays one column, in log order.
    assert logfile.read_columns(mocap, {"HDD_MOCAP": ["num_markers"]})["HDD_MOCAP"]["num_markers"].tolist() == [4, 4, 5]


def test_an_empty_array_of_arrays_reads_as_a_column(tmp_path):
    """controller_command_t.trajectory.positions with no points: (0, 0) in the column, [] in the
    generated decoder; both are empty, and that is no disagreement."""
    commands = []
    for i in range(3):
        msg = lcmtypes.controller_command_t()
        msg.seq = i
        commands.append((1000 + i, "CONTROLLER_COMMAND", msg.encode()))
    path = write_log(tmp_path / "log.lcm", commands)
    columns = logfile.read_columns(path, "CONTROLLER_COMMAND", ["seq", "trajectory.positions"])
    assert columns["seq"].tolist() == [0, 1, 2] and columns["trajectory.positions"].size == 0
    with logfile.LogIndex(path) as index:
        assert index.columns("CONTROLLER_COMMAND", ["trajectory.positions"])["trajectory.positions"].size == 0


def test_big_flat_messages_are_checked_by_decode_flat_not_the_generated_code(tmp_path, monkeypatch):
    """A cloud channel has a layout per message (the point count varies): each is checked, by
    decode_flat, which reads the same bytes a thousand times faster."""
    clouds = []
    for i, n in enumerate((3000, 3100, 2900)):
        msg = lcmtypes.point_cloud_t()
        msg.num_points = msg.num_colors = n
        msg.xyz = [(float(i), float(j), 0.5) for j in range(n)]
        msg.rgb = [b"\x01\x02\x03"] * n
        clouds.append((1000 + i, "CLOUD", msg.encode()))
    path = write_log(tmp_path / "clouds.lcm", clouds)
    generated = []
    real = logfile.logtypes.decode_message
    monkeypatch.setattr(logfile.logtypes, "decode_message", lambda data, cls: generated.append(cls) or real(data, cls))
    columns = logfile.read_columns(path, "CLOUD", ["num_points"])
    assert columns["num_points"].tolist() == [3000, 3100, 2900]
    assert generated == []
