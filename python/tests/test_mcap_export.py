"""tools/workcell log export --mcap / log import (workcell.logexport.mcap) on small logs framed
here by hand: the raw layer (schemas with the .lcm text, fingerprints, counts, times) and the log
rebuilt from it byte for byte — with a types event, a gap and out-of-range event numbers, an
unknown fingerprint, a zero-length message, a non-UTF-8 channel name and a big point cloud; the
viewable layer's Foxglove schemas and JSON that fits its schema; a damaged log, a cut, garbage
and a foreign MCAP file."""
import json
import struct

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from workcell import lcmtypes, logtypes
from workcell.cli import log_import
from workcell.logexport import mcap as export
from workcell.logexport._jsonschema import JsonPlan, check

START = 1_700_000_000_000_000
SYNC = 0xEDA1DA01
ALIEN = b"\x13\x37" * 4 + b"not a workcell message"
CLOUD_POINTS = 200_000


def event(eventnum, utime, channel, data):
    channel = channel if isinstance(channel, bytes) else channel.encode()
    return struct.pack(">Iqqii", SYNC, eventnum, utime, len(channel), len(data)) + channel + data


def status(i):
    s = lcmtypes.controller_status_t()
    s.utime, s.seq, s.num_joints = 9_000_000 + 1000 * i, i, 6
    s.joint_position = s.joint_reference = [0.1 * i, -0.5, 0.3, 0.0, -1.2, 0.05 * i]
    s.joint_velocity = s.joint_torque = [0.0] * 6
    s.tcp_pose.position, s.tcp_pose.orientation = [0.4, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0]
    s.clearance = float("inf") if i == 1 else 0.25    # JSON has no infinity: null
    s.safety_text = "tcp speed limited" if i == 2 else ""
    return s.encode()


def big_cloud():
    """A point_cloud_t of CLOUD_POINTS points with colours, encoded with numpy (lcm-gen's encoder
    would take seconds)."""
    c = lcmtypes.point_cloud_t()
    c.utime, c.seq, c.frame = 9_500_000, 3, "kinect_rgb_optical"
    head = c.encode()[:-8]
    rng = np.random.default_rng(4)
    xyz = rng.uniform(-1, 1, (CLOUD_POINTS, 3)).astype(">f4")
    rgb = rng.integers(0, 255, (CLOUD_POINTS, 3), dtype=np.uint8)
    n = struct.pack(">i", CLOUD_POINTS)
    return head + n + xyz.tobytes() + n + rgb.tobytes()


def plan():
    p = lcmtypes.plan_result_t()
    p.utime, p.seq = 9_100_000, 1
    t = p.trajectory
    t.num_joints, t.num_knots = 6, 4
    t.joint_names = ["joint_%d" % (j + 1) for j in range(6)]
    t.time_from_start = [0.0, 0.1, 0.2, 0.3]
    t.positions = [[0.1 * k, -0.5, 0.3, 0.0, -1.2, 0.0] for k in range(4)]
    t.velocities = t.accelerations = [[0.0] * 6 for _ in range(4)]
    return p.encode()


def obstacles():
    m = lcmtypes.obstacle_list_t()
    m.frame = "base_link"
    for k, shape in enumerate((0, 1, 2, 3, 4)):
        o = lcmtypes.obstacle_t()
        o.id, o.shape, o.radius, o.half_length, o.half_extents = f"o{k}", shape, 0.05, 0.2, [0.1, 0.1, 0.1]
        o.pose.position, o.pose.orientation = [0.5, 0.1 * k, 0.2], [1.0, 0.0, 0.0, 0.0]
        m.obstacles.append(o)
    m.num_obstacles = len(m.obstacles)
    return m.encode()


def wrench(i):
    w = lcmtypes.wrench_t()
    w.utime, w.seq, w.frame, w.force, w.torque = 9_000_000 + 1000 * i, i, "ft_sensor", [1.0, 2.0, -5.0], [0, 0, 0.1]
    return w.encode()


def types_event():
    by_name = {t.name: t for t in logtypes.build_types().values()}
    described = []
    for name in ("controller_status_t", "point_cloud_t", "plan_result_t", "obstacle_list_t", "wrench_t"):
        for t in logtypes.closure(by_name, "workcell." + name):
            if t not in described:
                described.append(t)
    return logtypes.encode_types_event(described)


def sample_events():
    """The events of the sample log: a types event, statuses and wrenches, a gap in the event
    numbers, an unknown type, an empty message, a channel name that is not UTF-8, a big cloud, a
    plan, obstacles, an event number beyond 2^32 and a negative one with a negative time."""
    events = [event(0, START, logtypes.TYPES_CHANNEL, types_event())]
    n = 1
    for i in range(4):
        events.append(event(n, START + 20_000 * i, "CONTROLLER_STATUS", status(i)))   # 50 Hz: all viewed
        events.append(event(n + 1, START + 20_000 * i + 100, "FT_WRENCH", wrench(i)))
        n += 2
    n += 3                                                            # a gap in the event numbers
    events.append(event(n, START + 100_000, "SOMEONE_ELSE", ALIEN))      # an unknown fingerprint
    events.append(event(n + 1, START + 100_100, "EMPTY", b""))           # a zero-length message
    events.append(event(n + 2, START + 100_200, "CAF\ufffd", status(7)))  # U+FFFD in a name, then
    events.append(event(n + 3, START + 100_300, b"CAF\xc9", status(7)))   # a name not UTF-8 that reads so
    events.append(event(n + 4, START + 120_000, "KINECT_POINTS", big_cloud()))
    events.append(event(n + 5, START + 140_000, "PLAN_RESULT", plan()))
    events.append(event(n + 6, START + 140_100, "OBSTACLES", obstacles()))
    events.append(event(1 << 40, START + 160_000, "CONTROLLER_STATUS", status(5)))  # beyond MCAP's uint32
    events.append(event(-3, -5, "CONTROLLER_STATUS", status(6)))     # negative number and time
    return events


def write_log(path, events=None):
    events = sample_events() if events is None else events
    path.write_bytes(b"".join(events))
    return path


@pytest.fixture
def log(tmp_path):
    return write_log(tmp_path / "cell.lcm")


def summary_of(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = [(schema, channel, message) for schema, channel, message in reader.iter_messages()]
    return summary, messages


def test_round_trip_is_byte_identical(log, tmp_path):
    text = export.export_mcap(log, tmp_path / "cell.mcap")
    assert "raw layer" in text and "viewable layer" in text
    back = tmp_path / "back.lcm"
    result = export.import_mcap(tmp_path / "cell.mcap", back)
    assert back.read_bytes() == log.read_bytes()
    assert "byte-identical" in result


def test_round_trip_of_the_raw_layer_alone(log, tmp_path):
    export.export_mcap(log, tmp_path / "raw.mcap", viewable=False)
    summary, _ = summary_of(tmp_path / "raw.mcap")
    assert all(c.message_encoding == "lcm" for c in summary.channels.values())
    export.import_mcap(tmp_path / "raw.mcap", tmp_path / "back.lcm")
    assert (tmp_path / "back.lcm").read_bytes() == log.read_bytes()


def test_raw_layer_schemas_channels_counts_and_times(log, tmp_path):
    export.export_mcap(log, tmp_path / "cell.mcap")
    summary, messages = summary_of(tmp_path / "cell.mcap")
    raw = {cid: c for cid, c in summary.channels.items() if c.message_encoding == "lcm"}
    by_topic = {}
    for cid, c in raw.items():
        by_topic.setdefault(c.topic, []).append(c)
    status_channel = by_topic["CONTROLLER_STATUS"][0]
    schema = summary.schemas[status_channel.schema_id]
    assert (schema.name, schema.encoding) == ("workcell.controller_status_t", "lcm")
    text = schema.data.decode()
    assert "struct controller_status_t" in text and "struct pose_t" in text   # the nested type too
    assert status_channel.metadata["lcm_fingerprint"] == lcmtypes.controller_status_t._get_packed_fingerprint().hex()
    assert status_channel.metadata["types_from"] == "log"
    counts = summary.statistics.channel_message_counts
    assert counts[status_channel.id] == 6
    assert counts[by_topic["KINECT_POINTS"][0].id] == 1
    types_channel = by_topic[logtypes.TYPES_CHANNEL][0]
    assert summary.schemas[types_channel.schema_id].name == "workcell.log_types_t"
    # unknown type and empty message: no schema, said so
    for topic in ("SOMEONE_ELSE", "EMPTY"):
        (c,) = by_topic[topic]
        assert c.schema_id == 0 and c.metadata["lcm_type"] == "unknown"
    (odd,) = [c for c in raw.values() if "lcm_channel_hex" in c.metadata]
    assert bytes.fromhex(odd.metadata["lcm_channel_hex"]) == b"CAF\xc9"
    # times: log time = the event's, publish time = the message's own utime; sequence = event number
    first = next(m for s, c, m in messages if c.id == status_channel.id and m.sequence == 1)
    assert first.log_time == START * 1000 and first.publish_time == 9_000_000 * 1000
    data = [m.data for s, c, m in messages if c.topic == "KINECT_POINTS" and c.message_encoding == "lcm"]
    assert data == [big_cloud()]
    assert summary.chunk_indexes and all(ci.compression == "zstd" for ci in summary.chunk_indexes)


def test_the_viewable_layer_uses_foxglove_schemas_and_valid_json(log, tmp_path):
    export.export_mcap(log, tmp_path / "cell.mcap")
    summary, messages = summary_of(tmp_path / "cell.mcap")
    view = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values() if c.message_encoding != "lcm"}
    assert all(topic.startswith(export.VIEW_PREFIX) for topic in view)
    assert view["/view/KINECT_POINTS"].name == "foxglove.PointCloud"
    assert view["/view/OBSTACLES/scene"].name == "foxglove.SceneUpdate"
    assert view["/view/PLAN_RESULT/scene"].name == "foxglove.SceneUpdate"
    assert view["/view/FT_WRENCH/scene"].name == "foxglove.SceneUpdate"
    assert view["/view/CONTROLLER_STATUS/frames"].name == "foxglove.FrameTransforms"
    assert view["/view/robot/capsules"].name == "foxglove.SceneUpdate"
    assert {s.encoding for s in view.values() if s.name.startswith("foxglove.")} == {"protobuf"}
    checked = 0
    for schema, channel, message in messages:
        if channel.message_encoding != "json":
            continue
        assert schema.encoding == "jsonschema"
        body = json.loads(message.data)
        problems = check(body, json.loads(schema.data))
        assert not problems, (channel.topic, problems[:3])
        checked += 1
    assert checked >= 10
    plans = [json.loads(m.data) for s, c, m in messages if c.topic == "/view/PLAN_RESULT"]
    assert plans[0]["trajectory"]["positions"][:6] == [0.0, -0.5, 0.3, 0.0, -1.2, 0.0]   # flat, row-major
    statuses = {b["seq"]: b for b in (json.loads(m.data) for s, c, m in messages
                                      if c.topic == "/view/CONTROLLER_STATUS")}
    assert statuses[1]["clearance"] is None and statuses[0]["clearance"] == 0.25         # infinity: null
    (cloud,) = [m for s, c, m in messages if c.topic == "/view/KINECT_POINTS"]
    assert len(cloud.data) >= 16 * CLOUD_POINTS                                         # x y z rgba per point


def test_json_plan_flattens_and_encodes_bytes_as_base64():
    plan_ = JsonPlan(lcmtypes.point_cloud_t, logtypes.nested_class)
    c = lcmtypes.point_cloud_t()
    c.num_points = c.num_colors = 2
    c.xyz, c.rgb = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [b"\x01\x02\x03", b"\x04\x05\x06"]
    body = json.loads(plan_.encode(lcmtypes.point_cloud_t.decode(c.encode())))
    assert body["xyz"] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert body["rgb"] == "AQIDBAUG"
    schema = plan_.schema()
    assert "[num_points][3]" in schema["properties"]["xyz"]["description"]
    assert not check(body, schema)
    assert check({**body, "xyz": [[1.0]]}, schema)                  # a list in a list is refused


def test_a_log_cut_in_an_event_is_exported_up_to_the_cut(log, tmp_path):
    data = log.read_bytes()
    cut = data.index(b"KINECT_POINTS") - 28 + 1000               # inside the cloud's event
    damaged = tmp_path / "cut.lcm"
    damaged.write_bytes(data[:cut])
    text = export.export_mcap(damaged, tmp_path / "cut.mcap")   # the damage in the summary, not as warnings
    assert f"damaged at byte {cut - 1000}" in text
    export.import_mcap(tmp_path / "cut.mcap", tmp_path / "back.lcm")
    assert (tmp_path / "back.lcm").read_bytes() == data[:cut - 1000]


def test_an_mcap_cut_in_the_middle_imports_what_comes_before(log, tmp_path):
    # many small chunks, so that a cut leaves several whole ones
    events = [event(i, START + 1000 * i, "FT_WRENCH", wrench(i)) for i in range(3000)]
    long_log = write_log(tmp_path / "long.lcm", events)
    original = export.CHUNK_SIZE
    export.CHUNK_SIZE = 16 << 10
    try:
        export.export_mcap(long_log, tmp_path / "long.mcap")
    finally:
        export.CHUNK_SIZE = original
    whole = (tmp_path / "long.mcap").read_bytes()
    cut = len(whole) // 2
    (tmp_path / "cut.mcap").write_bytes(whole[:cut])
    with pytest.raises(export.McapError) as error:
        export.import_mcap(tmp_path / "cut.mcap", tmp_path / "back.lcm")
    message = str(error.value)
    assert "cut or damaged at byte" in message and "no summary section" in message
    back = (tmp_path / "back.lcm").read_bytes()
    assert 0 < len(back) < len(long_log.read_bytes())
    assert long_log.read_bytes().startswith(back)                  # whole events, in order
    assert f"wrote the {len(back) // len(events[0])} events" in message


def test_garbage_and_foreign_files_are_refused(tmp_path):
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is no mcap file at all" * 10)
    with pytest.raises(export.McapError, match="not an MCAP file|no lcm-encoded"):
        export.import_mcap(garbage, tmp_path / "a.lcm")
    assert not (tmp_path / "a.lcm").exists()
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("thing", "jsonschema", b"{}")
        cid = w.register_channel("/thing", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    with pytest.raises(export.McapError, match="no lcm-encoded channels .*json"):
        export.import_mcap(foreign, tmp_path / "b.lcm")
    assert not (tmp_path / "b.lcm").exists()


def test_export_never_writes_over_its_log(log, tmp_path):
    before = log.read_bytes()
    with pytest.raises(export.McapError, match="the log itself"):
        export.export_mcap(log, log)
    assert log.read_bytes() == before


def test_import_never_overwrites(log, tmp_path):
    export.export_mcap(log, tmp_path / "cell.mcap", viewable=False)
    existing = tmp_path / "there.lcm"
    existing.write_bytes(b"keep me")
    assert log_import.main([str(tmp_path / "cell.mcap"), "--out", str(existing)]) == 1
    assert existing.read_bytes() == b"keep me"


def test_a_type_the_log_describes_differently_keeps_the_logs_text(tmp_path):
    own = logtypes.build_types()[lcmtypes.wrench_t._get_packed_fingerprint()]
    changed = logtypes.LogType(own.name, b"\x01" * 8, own.source.replace("boolean saturated[6];",
                                                                         "boolean saturated[6];\n  int32_t extra;"))
    data = b"\x01" * 8 + wrench(0)[8:] + b"\0\0\0\0"
    types = logtypes.encode_types_event([changed])
    path = write_log(tmp_path / "own.lcm", [event(0, START, logtypes.TYPES_CHANNEL, types),
                                             event(1, START + 10, "FT_WRENCH", data)])
    export.export_mcap(path, tmp_path / "own.mcap")
    summary, _ = summary_of(tmp_path / "own.mcap")
    (c,) = [c for c in summary.channels.values() if c.topic == "FT_WRENCH" and c.message_encoding == "lcm"]
    assert c.metadata["types_from"] == "log" and c.metadata["lcm_fingerprint"] == "01" * 8
    assert "int32_t extra;" in summary.schemas[c.schema_id].data.decode()
    export.import_mcap(tmp_path / "own.mcap", tmp_path / "back.lcm")
    assert (tmp_path / "back.lcm").read_bytes() == path.read_bytes()


def test_every_type_of_the_build_maps_to_json_that_fits_its_schema():
    for name, cls in lcmtypes.TYPES.items():
        plan_ = JsonPlan(cls, logtypes.nested_class)
        schema = plan_.schema(title="workcell." + name)
        body = json.loads(plan_.encode(cls.decode(cls().encode())))
        assert not check(body, schema), name


def test_images_become_foxglove_images(tmp_path):
    rgb = lcmtypes.image_t()
    rgb.frame, rgb.width, rgb.height, rgb.encoding, rgb.row_stride = "kinect_rgb_optical", 4, 2, "rgb8", 12
    rgb.data = bytes(range(24))
    rgb.size = 24
    jpeg = lcmtypes.image_t()
    jpeg.frame, jpeg.width, jpeg.height, jpeg.encoding, jpeg.data = "kinect_rgb_optical", 4, 2, "jpeg", b"\xff\xd8..."
    jpeg.size = len(jpeg.data)
    path = write_log(tmp_path / "images.lcm", [event(0, START, "KINECT_RGB", rgb.encode()),
                                               event(1, START + 200_000, "KINECT_RGB", jpeg.encode())])
    export.export_mcap(path, tmp_path / "images.mcap")
    summary, messages = summary_of(tmp_path / "images.mcap")
    names = sorted(summary.schemas[c.schema_id].name for c in summary.channels.values()
                   if c.topic == "/view/KINECT_RGB")
    assert names == ["foxglove.CompressedImage", "foxglove.RawImage"]
    assert sum(1 for s, c, m in messages if c.topic == "/view/KINECT_RGB") == 2


def test_object_clouds_frames_and_a_corrupt_message(tmp_path):
    objects = lcmtypes.object_cloud_list_t()
    objects.frame = "base_link"
    for k in range(2):
        o = lcmtypes.segmented_object_t()
        o.id, o.num_points = f"part_{k}", 3
        o.xyz = o.normals = [[0.1 * k, 0.2, 0.3]] * 3
        objects.objects.append(o)
    objects.num_objects = 2
    frames = lcmtypes.frame_list_t()
    camera = lcmtypes.frame_transform_t()
    camera.parent, camera.child = "base_link", "kinect_rgb_optical"
    camera.pose.position, camera.pose.orientation = [0.5, 0.0, 1.5], [0.0, 1.0, 0.0, 0.0]
    frames.frames, frames.num_frames = [camera], 1
    cut_status = status(0)[:-7]                                   # the right fingerprint, cut short
    path = write_log(tmp_path / "more.lcm", [event(0, START, "OBJECT_CLOUDS", objects.encode()),
                                             event(1, START + 10, "FRAMES", frames.encode()),
                                             event(2, START + 20, "CONTROLLER_STATUS", cut_status)])
    text = export.export_mcap(path, tmp_path / "more.mcap")
    assert "CONTROLLER_STATUS: 1 messages got no viewable copy" in text
    summary, messages = summary_of(tmp_path / "more.mcap")
    view = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()
            if c.message_encoding != "lcm"}
    assert view["/view/OBJECT_CLOUDS"] == "foxglove.PointCloud"
    assert view["/view/FRAMES/frames"] == "foxglove.FrameTransforms"
    (cloud,) = [m for s, c, m in messages if c.topic == "/view/OBJECT_CLOUDS"]
    assert len(cloud.data) >= 16 * 6
    export.import_mcap(tmp_path / "more.mcap", tmp_path / "back.lcm")
    assert (tmp_path / "back.lcm").read_bytes() == path.read_bytes()     # the cut message kept as logged


def _protobuf_fields(data):
    """(field number, value) of one protobuf message: varints as ints, length-delimited as bytes
    (a reader of the wire format enough to read frame names; the project has no protobuf)."""
    out, at = [], 0

    def varint():
        nonlocal at
        value = shift = 0
        while True:
            byte = data[at]
            at += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                return value

    while at < len(data):
        key = varint()
        field, wire = key >> 3, key & 7
        if wire == 0:
            out.append((field, varint()))
        elif wire == 1:
            out.append((field, data[at:at + 8]))
            at += 8
        elif wire == 2:
            n = varint()
            out.append((field, data[at:at + n]))
            at += n
        elif wire == 5:
            out.append((field, data[at:at + 4]))
            at += 4
        else:
            raise ValueError(f"wire type {wire}")
    return out


def _frame_edges(data):
    """(parent, child) of each FrameTransform of a foxglove.FrameTransforms message."""
    edges = []
    for field, value in _protobuf_fields(data):
        if field == 1:
            names = dict((f, v) for f, v in _protobuf_fields(value) if f in (2, 3))
            edges.append((names[2].decode(), names[3].decode()))
    return edges


def test_a_prefixed_robots_frames_wrench_and_capsules_carry_its_name(tmp_path):
    events = [event(0, START, logtypes.TYPES_CHANNEL, types_event())]
    for i in range(2):
        events.append(event(1 + 3 * i, START + 20_000 * i, "CONTROLLER_STATUS", status(i)))
        events.append(event(2 + 3 * i, START + 20_000 * i + 10, "LEFT_CONTROLLER_STATUS", status(i)))
        events.append(event(3 + 3 * i, START + 20_000 * i + 20, "LEFT_FT_WRENCH", wrench(i)))
    right_plan = lcmtypes.plan_result_t.decode(plan())
    right_plan.robot = "right"
    malformed = lcmtypes.plan_result_t.decode(plan())
    malformed.robot = "Right Arm"
    events.append(event(7, START + 50_000, "PLAN_RESULT", right_plan.encode()))
    events.append(event(8, START + 70_000, "PLAN_RESULT", malformed.encode()))
    path = write_log(tmp_path / "two.lcm", events)
    text = export.export_mcap(path, tmp_path / "two.mcap")
    assert "PLAN_RESULT: 1 messages got no viewable copy" in text and "lower-case letters" in text
    summary, messages = summary_of(tmp_path / "two.mcap")
    topics = {c.topic for c in summary.channels.values()}
    assert {"/view/LEFT_CONTROLLER_STATUS/frames", "/view/LEFT_FT_WRENCH/scene", "/view/robot_left/capsules",
            "/view/robot/capsules", "/view/CONTROLLER_STATUS/frames"} <= topics

    def first(topic):
        return next(m.data for s, c, m in messages if c.topic == topic)

    left = _frame_edges(first("/view/LEFT_CONTROLLER_STATUS/frames"))
    plain = _frame_edges(first("/view/CONTROLLER_STATUS/frames"))
    assert ("left_base_link", "left_tcp") in left and all(p == "left_base_link" for p, _ in left)
    assert ("base_link", "tcp") in plain and all(not c.startswith("left_") for _, c in plain)
    assert len(left) == len(plain)
    assert b"left_ft_sensor" in first("/view/LEFT_FT_WRENCH/scene")
    assert b"right_base_link" in first("/view/PLAN_RESULT/scene")          # the plan's arm, by name
    left_capsules, capsules = first("/view/robot_left/capsules"), first("/view/robot/capsules")
    assert b"left_link_1" in left_capsules and b"left_" not in capsules
    export.import_mcap(tmp_path / "two.mcap", tmp_path / "back.lcm")
    assert (tmp_path / "back.lcm").read_bytes() == path.read_bytes()
