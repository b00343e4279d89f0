"""The generated Python LCM types of package workcell, the index module workcell.lcmtypes, the Java
jar for lcm-spy, and the channel table docs/channels.md.

Run against a build folder: WORKCELL_BUILD_DIR=<build> python -m pytest python/tests/test_lcmtypes.py
"""
import importlib
import os
import pathlib
import re
import shutil
import struct
import subprocess
import sys
import zipfile

import lcm
import numpy as np
import pytest

import workcell

ROOT = pathlib.Path(__file__).resolve().parents[2]
LCM_DIR = ROOT / "lcmtypes"
BUILD_DIR = pathlib.Path(workcell.BUILD_DIR)

try:
    import workcell.lcmtypes as lcmtypes
except ImportError as error:  # not built: say so instead of failing in every test
    pytest.fail(f"workcell.lcmtypes is not in {BUILD_DIR}/python/workcell ({error}); "
                "build the target workcell_lcmtypes_python", pytrace=False)

TYPE_NAMES = sorted(p.stem for p in LCM_DIR.glob("*.lcm"))
# Carried inside other messages only; every other type has a channel (docs/channels.md).
NESTED_HELPERS = {"pose_t", "joint_trajectory_t", "obstacle_t", "grasp_candidate_t", "segmented_object_t",
                  "frame_transform_t", "truth_body_t", "log_type_t"}
# A log's own records, not messages of the cell: the types event's time is its event's time in the
# file, and its layout is frozen (workcell.logtypes), so it has no utime or seq of its own.
LOG_RECORDS = {"log_types_t", "log_type_t"}


# ---- a sample of any type, built from the type's own description -------------------------------

def _count_fields(cls):
    return {d for dims in cls.__dimensions__ if dims for d in dims if isinstance(d, str)}


def sample(cls, salt=0):
    """A message with every field set to a distinct non-default value, arrays 2..4 long."""
    msg = cls()
    counts = _count_fields(cls)
    for index, (name, typename, dims) in enumerate(
            zip(cls.__slots__, cls.__typenames__, cls.__dimensions__)):
        k = index + 3 * salt + 1
        if name in counts:
            setattr(msg, name, 2 + (index + salt) % 3)
            continue
        shape = [d if isinstance(d, int) else getattr(msg, d) for d in (dims or [])]
        if typename == "byte":
            if shape:
                *outer, inner = shape
                setattr(msg, name, _nest(outer, lambda i: bytes((k * 31 + i * 7 + j) % 256
                                                                for j in range(inner))))
            else:
                setattr(msg, name, (k * 37) % 256)
            continue
        setattr(msg, name, _nest(shape, lambda i: _scalar(typename, k + i, salt)))
    return msg


def _nest(shape, leaf, offset=0):
    if not shape:
        return leaf(offset)
    return [_nest(shape[1:], leaf, offset * 10 + i) for i in range(shape[0])]


def _scalar(typename, k, salt):
    if typename == "int8_t":
        return k % 100 + 1
    if typename == "int16_t":
        return 1000 + k
    if typename == "int32_t":
        return 100000 + k
    if typename == "int64_t":
        return (1 << 40) + k           # needs more than 32 bits
    if typename == "float":
        return 0.25 * k - 1.5          # exact in float32
    if typename == "double":
        return 0.1 * k - 3.7
    if typename == "boolean":
        return k % 2 == 0
    if typename == "string":
        return f"s{k}-N·m"             # not ASCII: UTF-8 must survive
    nested = typename.split(".")[-1]
    return sample(lcmtypes.TYPES[nested], salt + k)


def as_data(value):
    """Plain nested data (dicts, lists) of a message, for comparison."""
    if hasattr(value, "__slots__"):
        return {name: as_data(getattr(value, name)) for name in value.__slots__}
    if isinstance(value, (list, tuple)):
        return [as_data(v) for v in value]
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    return value


ALL_TYPES = [pytest.param(name, id=name) for name in TYPE_NAMES]


# ---- the set of types --------------------------------------------------------------------------

def test_every_lcm_file_is_built_and_indexed():
    assert len(TYPE_NAMES) >= 20
    assert sorted(lcmtypes.TYPE_NAMES) == TYPE_NAMES


@pytest.mark.parametrize("name", ALL_TYPES)
def test_type_importable_as_workcell_attribute(name):
    module = importlib.import_module(f"workcell.{name}")
    cls = getattr(module, name)
    assert getattr(workcell, name) is cls          # `from workcell import <type>` gives the class
    assert lcmtypes.TYPES[name] is cls
    assert pathlib.Path(module.__file__).resolve().parent == (BUILD_DIR / "python" / "workcell").resolve()


def test_plain_package_import_gives_usable_classes():
    # A fresh interpreter, no explicit `import workcell.lcmtypes`: `import workcell` must bind the
    # classes, or types with nested members fail (lcm-gen's code calls `workcell.pose_t()`).
    code = ("from workcell import obstacle_list_t, obstacle_t\n"
            "m = obstacle_list_t(); m.obstacles = [obstacle_t()]; m.num_obstacles = 1\n"
            "m.obstacles[0].pose.orientation = [1.0, 0.0, 0.0, 0.0]\n"
            "back = obstacle_list_t.decode(m.encode())\n"
            "assert list(back.obstacles[0].pose.orientation) == [1.0, 0.0, 0.0, 0.0]\n")
    env = dict(os.environ, WORKCELL_BUILD_DIR=str(BUILD_DIR), PYTHONPATH=str(ROOT / "python"))
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


@pytest.mark.parametrize("name", ALL_TYPES)
def test_utime_and_seq_fields(name):
    if name in LOG_RECORDS:
        pytest.skip(f"{name} is a log's record, without a time or sequence of its own")
    cls = lcmtypes.TYPES[name]
    fields = dict(zip(cls.__slots__, cls.__typenames__))
    assert fields.get("utime") == "int64_t"
    if name not in NESTED_HELPERS:
        assert fields.get("seq") == "int64_t"


def test_fingerprints_are_unique():
    assert len(lcmtypes.BY_FINGERPRINT) == len(TYPE_NAMES)


@pytest.mark.parametrize("name", ALL_TYPES)
def test_constants_are_distinct(name):
    cls = lcmtypes.TYPES[name]
    groups = {}
    for attr, value in vars(cls).items():
        if re.fullmatch(r"[A-Z][A-Z0-9]*_[A-Z0-9_]+", attr) and isinstance(value, int):
            groups.setdefault(attr.split("_")[0], {})[attr] = value
    for prefix, members in groups.items():
        values = list(members.values())
        assert len(set(values)) == len(values), f"{name}: duplicate {prefix}_* values {members}"
        if prefix in ("ALARM", "LIMIT"):        # bitmasks: NONE = 0, the rest single bits
            for attr, value in members.items():
                assert value == 0 if attr.endswith("_NONE") else value > 0 and value & (value - 1) == 0, attr


# ---- encoding ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL_TYPES)
def test_round_trip(name):
    cls = lcmtypes.TYPES[name]
    msg = sample(cls)
    data = msg.encode()
    assert as_data(msg) != as_data(cls())                 # the sample is not all defaults
    assert as_data(cls.decode(data)) == as_data(msg)
    assert as_data(lcmtypes.decode(data)) == as_data(msg)
    assert type(lcmtypes.decode(data, cls)) is cls


@pytest.mark.parametrize("name", ALL_TYPES)
def test_truncated_packet_raises_value_error(name):
    cls = lcmtypes.TYPES[name]
    data = sample(cls).encode()
    for length in range(len(data)):
        with pytest.raises(ValueError):
            lcmtypes.decode(data[:length])
        with pytest.raises(ValueError):
            lcmtypes.decode(data[:length], cls)


@pytest.mark.parametrize("name", ALL_TYPES)
def test_a_hostile_count_anywhere_is_refused_or_harmless(name):
    # Any four bytes overwritten with a count no packet holds, or a negative one: a ValueError
    # (refused) or a message, never another exception and never a loop sized by the count.
    data = sample(lcmtypes.TYPES[name]).encode()
    for count in (1 << 28, (1 << 31) - 1, -1, -(1 << 31)):
        for at in range(8, len(data) - 3):
            hostile = data[:at] + count.to_bytes(4, "big", signed=True) + data[at + 4:]
            try:
                lcmtypes.decode(hostile)
            except ValueError:
                pass


def test_a_negative_count_is_refused_not_read_as_an_empty_array():
    # lcm-gen's Python loops over range(count): -1 obstacles decoded as none, a list quietly emptied.
    msg = lcmtypes.obstacle_list_t()
    msg.frame = "base_link"
    data = bytearray(msg.encode())
    num_obstacles_at = 8 + 16 + 4 + len("base_link") + 1     # fingerprint, utime, seq, frame
    data[num_obstacles_at:num_obstacles_at + 4] = (-1).to_bytes(4, "big", signed=True)
    with pytest.raises(ValueError, match="num_obstacles = -1: not a count this packet can hold"):
        lcmtypes.decode(bytes(data))


@pytest.mark.parametrize("name", ALL_TYPES)
def test_trailing_bytes_raise_value_error(name):
    with pytest.raises(ValueError):
        lcmtypes.decode(sample(lcmtypes.TYPES[name]).encode() + b"\0")


@pytest.mark.parametrize("name", ALL_TYPES)
def test_foreign_packet_raises_value_error(name):
    cls = lcmtypes.TYPES[name]
    other = lcmtypes.TYPES[TYPE_NAMES[(TYPE_NAMES.index(name) + 1) % len(TYPE_NAMES)]]
    foreign = sample(other).encode()
    with pytest.raises(ValueError):
        cls.decode(foreign)                   # lcm-gen's own decode checks the fingerprint
    with pytest.raises(ValueError):
        lcmtypes.decode(foreign, cls)


def test_unknown_fingerprint_raises_value_error():
    with pytest.raises(ValueError):
        lcmtypes.decode(b"\x01\x02\x03\x04\x05\x06\x07\x08" + bytes(64))


def test_depth_image_is_unsigned_little_endian_millimetres():
    depth_mm = np.array([[1234, 65535, 0], [800, 801, 4000]], dtype="<u2")
    msg = workcell.depth_image_t()
    msg.height, msg.width = depth_mm.shape
    msg.row_stride = 2 * msg.width
    msg.data = depth_mm.tobytes()
    msg.size = len(msg.data)
    back = lcmtypes.decode(msg.encode(), workcell.depth_image_t)
    assert back.data[2:4] == b"\xff\xff" and back.data[0:2] == (1234).to_bytes(2, "little")
    image = np.frombuffer(back.data, dtype="<u2").reshape(back.height, back.row_stride // 2)
    np.testing.assert_array_equal(image, depth_mm)


def test_nested_trajectory_keeps_its_shape():
    cmd = workcell.controller_command_t()
    cmd.mode = workcell.controller_command_t.MODE_JOINT_TRAJECTORY
    traj = cmd.trajectory
    traj.num_joints, traj.num_knots = 6, 3
    traj.joint_names = [f"joint_{i}" for i in range(1, 7)]
    traj.time_from_start = [0.0, 0.5, 1.0]
    traj.positions = [[0.1 * k + j for j in range(6)] for k in range(3)]
    traj.velocities = [[0.0] * 6 for _ in range(3)]
    traj.accelerations = [[0.0] * 6 for _ in range(3)]
    back = lcmtypes.decode(cmd.encode(), workcell.controller_command_t)
    assert back.mode == workcell.controller_command_t.MODE_JOINT_TRAJECTORY
    assert back.trajectory.positions[2][5] == pytest.approx(5.2)
    assert back.trajectory.joint_names[5] == "joint_6"


# ---- publish / subscribe ----------------------------------------------------------------------

def test_publish_subscribe_through_memq():
    bus = lcm.LCM("memq://")
    received = {}

    def on_message(channel, data):
        received[channel] = data

    sent = {}
    for name in TYPE_NAMES:
        channel = "TEST_" + name.upper()
        bus.subscribe(channel, on_message)
        sent[channel] = sample(lcmtypes.TYPES[name], salt=1)
        bus.publish(channel, sent[channel].encode())
    for _ in sent:
        assert bus.handle_timeout(1000) > 0
    assert received.keys() == sent.keys()
    for channel, msg in sent.items():
        assert as_data(lcmtypes.decode(received[channel], type(msg))) == as_data(msg)


# ---- Java jar ---------------------------------------------------------------------------------

def test_jar_holds_every_type():
    jar = BUILD_DIR / "lcmtypes" / "workcell_lcmtypes.jar"
    assert jar.is_file(), f"{jar} missing: build workcell_lcmtypes_java (needs javac)"
    names = set(zipfile.ZipFile(jar).namelist())
    assert "workcell/dsa_command_t.class" in names
    assert {f"workcell/{name}.class" for name in TYPE_NAMES} <= names


HOSTILE_DECODE_JAVA = r"""
import java.io.*;
import java.nio.file.*;

// Decodes each packet of a file (4-byte big-endian length, then the packet) with the class its
// fingerprint names, as lcm-spy does, and prints one line per packet that ends in anything but a
// message or an IOException.
public class HostileDecode {
    public static void main(String[] args) throws Exception {
        DataInputStream in = new DataInputStream(new ByteArrayInputStream(Files.readAllBytes(Paths.get(args[0]))));
        int decoded = 0, refused = 0;
        while (in.available() > 0) {
            String name = in.readUTF();
            byte[] packet = new byte[in.readInt()];
            in.readFully(packet);
            try {
                Class.forName("workcell." + name).getConstructor(byte[].class).newInstance((Object) packet);
                decoded++;
            } catch (java.lang.reflect.InvocationTargetException e) {
                if (e.getCause() instanceof IOException) refused++;
                else System.out.println("FINDING " + name + ": " + e.getCause());
            }
        }
        System.out.println("decoded " + decoded + " refused " + refused);
    }
}
"""


def test_lcm_spy_decoders_refuse_hostile_counts(tmp_path):
    # lcm-spy's generated Java decoders allocate from the counts in the packet: with a heap of
    # 64 MB, a count of 2^28 would end in OutOfMemoryError and a negative one in
    # NegativeArraySizeException, were the counts not bounded by the bytes left.
    java = shutil.which("java")
    if java is None:
        pytest.skip("no java on this host (lcm-spy is a Java program)")
    from workcell import lcm_tools
    packets = bytearray()
    count_of = 0
    for name in TYPE_NAMES:
        data = sample(lcmtypes.TYPES[name]).encode()
        for count in (1 << 28, (1 << 31) - 1, -1, -(1 << 31)):
            for at in range(8, len(data) - 3):
                hostile = data[:at] + count.to_bytes(4, "big", signed=True) + data[at + 4:]
                packets += struct.pack(">H", len(name)) + name.encode() + struct.pack(">i", len(hostile)) + hostile
                count_of += 1
    (tmp_path / "packets").write_bytes(bytes(packets))
    source = tmp_path / "HostileDecode.java"
    source.write_text(HOSTILE_DECODE_JAVA)
    done = subprocess.run([java, "-Xmx64m", "-Djava.awt.headless=true", "-cp", lcm_tools.spy_classpath(),
                           str(source), str(tmp_path / "packets")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "FINDING" not in done.stdout, done.stdout[:2000]
    decoded, refused = (int(x) for x in done.stdout.split()[-3::2])
    assert decoded + refused == count_of and refused > len(TYPE_NAMES)


# ---- docs/channels.md -------------------------------------------------------------------------

def _channel_rows():
    rows = []
    for line in (ROOT / "docs" / "channels.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 5 and re.fullmatch(r"`[A-Z][A-Z0-9_]*`", cells[0]):
            rows.append((cells[0].strip("`"), cells[1].strip("`")))
    return rows


def test_channel_table_matches_the_types():
    rows = _channel_rows()
    channels = [channel for channel, _ in rows]
    assert len(channels) == len(set(channels)), "a channel is listed twice"
    assert {t for _, t in rows} <= set(TYPE_NAMES), "the table names a type that does not exist"
    assert {t for _, t in rows} == set(TYPE_NAMES) - NESTED_HELPERS
    for channel in ("DSA_COMMAND", "DSA_STATUS", "FT_WRENCH", "CONTROLLER_COMMAND",
                    "CONTROLLER_STATUS", "OBSTACLES", "PLAN_REQUEST", "PLAN_RESULT"):
        assert channel in channels
