"""Decoding a log by the types it carries (workcell.logtypes.classes_for, workcell.logfile.LogDecoder):
an old log after a type change, a type the build does not know, a log without types, a fingerprint
nobody describes, types events that do not parse, hostile sources, and the cache of generated classes.

The logs are written here as the project's logger writes them: a types event (the closure of a type)
before the first message of each type not described yet (`write_typed_log`).
"""
import importlib
import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import lcm
import numpy as np
import pytest

import workcell
from workcell import lcmtypes, logfile, logtypes
from workcell.lcm_tools import lcm_executable
from workcell.logfile import LogError, LogTypesWarning
from workcell.logtypes import TYPES_CHANNEL, LogType

START_UTIME = 1_700_000_000_000_000
N = 12
# The changed wrench_t: one field more, as a later build might have it.
ADDED_FIELD = "  // [degC] sensor temperature\n  double temperature;\n}"


# ---- writing logs the way the logger does -------------------------------------------------------

def build_by_name():
    return {t.name: t for t in logtypes.build_types().values()}


def write_typed_log(path, events, by_name=None, describe=True, raw_types_events=()):
    """Write `events` [(utime, channel, encoded message, type name)] to an lcm log; with
    `describe`, a types event (the type's closure in `by_name`, default the build's types) goes
    before the first message of each type. `raw_types_events`: [(position in events, bytes)]
    written as types events before that event as they are. Returns {name: byte offset of its
    types event}."""
    by_name = by_name or build_by_name()
    raw = dict(raw_types_events)
    described, offsets = set(), {}
    log = lcm.EventLog(str(path), "w")
    for i, (utime, channel, data, name) in enumerate(events):
        if i in raw:
            log.write_event(utime, TYPES_CHANNEL, raw[i])
        if describe and name not in described:
            closure = [t for t in logtypes.closure(by_name, name) if t.name not in described]
            offsets[name] = os.path.getsize(path) if os.path.exists(path) else 0
            log.write_event(utime, TYPES_CHANNEL, logtypes.encode_types_event(closure))
            described.update(t.name for t in closure)
        log.write_event(utime, channel, data)
    log.close()
    return offsets


def status(i):
    msg = lcmtypes.controller_status_t()
    msg.utime, msg.seq, msg.num_joints = 1000 * i, i, 6
    msg.joint_position = [0.1 * i + j for j in range(6)]
    msg.joint_velocity = [-0.5 * i] * 6
    msg.joint_reference = [0.0] * 6
    msg.joint_torque = [float(j) for j in range(6)]
    msg.tcp_pose.position = [0.4 + 0.001 * i, 0.0, 0.3]
    msg.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
    msg.filter_active = i % 2 == 1
    msg.safety_text = "status %d" % i
    return msg


def wrench(i, cls=None):
    msg = (cls or lcmtypes.wrench_t)()
    msg.utime, msg.seq, msg.frame = 1000 * i, i, "ft_sensor"
    msg.force = [0.0, 0.0, -9.81 - i]
    msg.torque = [0.01 * i, 0.0, 0.0]
    msg.saturated = [i == 3] + [False] * 5
    if hasattr(msg, "temperature"):
        msg.temperature = 20.0 + 0.5 * i
    return msg


def cell_events(wrench_of=wrench, wrench_name="workcell.wrench_t"):
    events = []
    for i in range(N):
        events.append((START_UTIME + 10_000 * i, "CONTROLLER_STATUS", status(i).encode(),
                       "workcell.controller_status_t"))
        events.append((START_UTIME + 10_000 * i + 500, "FT_WRENCH", wrench_of(i).encode(), wrench_name))
    return events


def fields_of(msg):
    """Every field of a decoded message, nested messages as dicts: what 'field for field' compares."""
    out = {}
    for name in msg.__slots__:
        value = getattr(msg, name)
        if hasattr(value, "__slots__"):
            value = fields_of(value)
        elif isinstance(value, (list, tuple)):
            value = [fields_of(v) if hasattr(v, "__slots__") else v for v in value]
        out[name] = value
    return out


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    """A private cache of generated classes per test, and no imports kept from another test."""
    folder = tmp_path / "log-types-cache"
    monkeypatch.setenv(logtypes.CACHE_ENV, str(folder))
    logtypes.forget_loaded()
    yield folder
    logtypes.forget_loaded()


@pytest.fixture
def lcm_gen_runs(monkeypatch):
    """The lcm-gen runs classes_for makes (a list that grows by one per run)."""
    runs, real = [], logtypes._run_lcm_gen

    def counted(*args):
        runs.append(args)
        return real(*args)
    monkeypatch.setattr(logtypes, "_run_lcm_gen", counted)
    return runs


# ---- the changed type: a copy of wrench_t with a field more, rebuilt with lcm-gen -----------------

def changed_wrench_source():
    source = (logtypes.LCMTYPES_DIR / "wrench_t.lcm").read_text()
    assert source.rstrip().endswith("}")
    return source.rstrip()[:-1] + ADDED_FIELD + "\n"


@pytest.fixture
def changed_class(tmp_path, monkeypatch):
    """lcm-gen's class of the changed copy of wrench_t (package workcell_rebuilt in a tmp folder)."""
    folder = tmp_path / "rebuilt"
    folder.mkdir()
    source = changed_wrench_source().replace("package workcell;", "package workcell_rebuilt;")
    (folder / "wrench_t.lcm").write_text(source)
    subprocess.run([lcm_executable("lcm-gen"), "--python", "--ppath", str(folder), str(folder / "wrench_t.lcm")],
                   check=True, capture_output=True)
    monkeypatch.syspath_prepend(str(folder))
    yield importlib.import_module("workcell_rebuilt.wrench_t").wrench_t
    sys.modules.pop("workcell_rebuilt.wrench_t", None)
    sys.modules.pop("workcell_rebuilt", None)


@pytest.fixture
def rebuilt(changed_class, monkeypatch):
    """A "rebuilt" build whose wrench_t has the field more: the changed class put in place of
    the build's wrench_t in workcell.lcmtypes and logtypes.build_types() for the test."""
    cls = changed_class
    logtypes.build_types()          # the real build's types, cached before the build is changed
    old = lcmtypes.wrench_t._get_packed_fingerprint()
    assert cls._get_packed_fingerprint() != old
    by_fingerprint = {fp: c for fp, c in lcmtypes.BY_FINGERPRINT.items() if fp != old}
    by_fingerprint[cls._get_packed_fingerprint()] = cls
    monkeypatch.setattr(lcmtypes, "BY_FINGERPRINT", by_fingerprint)
    monkeypatch.setitem(lcmtypes.TYPES, "wrench_t", cls)
    build = {fp: t for fp, t in logtypes.build_types().items() if fp != old}
    build[cls._get_packed_fingerprint()] = LogType("workcell.wrench_t", cls._get_packed_fingerprint(),
                                                   changed_wrench_source())
    monkeypatch.setattr(logtypes, "build_types", lambda: dict(build))
    return cls


def test_an_old_log_decodes_field_for_field_after_the_type_changed(tmp_path, rebuilt):
    """The issue's test: recorded before wrench_t got a field; the build now has the new wrench_t
    only, and the log still decodes, every field of every message, wrench_t by its old definition."""
    path = tmp_path / "old.lcm"
    # written by the old build: the real lcmtypes classes, described by their .lcm files
    events = [(u, c, d, n) for u, c, d, n in cell_events()]
    old_types = {t.name: t for t in logtypes._build_types_cached().values()}
    write_typed_log(path, events, by_name=old_types)
    assert lcmtypes.BY_FINGERPRINT.get(lcmtypes.wrench_t._get_packed_fingerprint()) is None  # the build forgot it

    with warnings.catch_warnings():
        warnings.simplefilter("error")             # no fallback, no note: all from the log
        ft = logfile.read_channel(path, "FT_WRENCH")
        cs = logfile.read_channel(path, "CONTROLLER_STATUS")
    assert len(ft) == len(cs) == N and ft.refused == cs.refused == 0 and not ft.notes
    assert ft.msg_cls is not rebuilt and ft.msg_cls is not lcmtypes.TYPES["wrench_t"]
    assert ft.msg_cls._get_packed_fingerprint() == bytes.fromhex("3a149939e80d9419")   # the old one
    assert "temperature" not in ft.msg_cls.__slots__
    assert [fields_of(m) for m in ft.messages] == [fields_of(wrench(i)) for i in range(N)]
    assert [fields_of(m) for m in cs.messages] == [fields_of(status(i)) for i in range(N)]
    assert [m.encode() for m in ft.messages] == [wrench(i).encode() for i in range(N)]   # byte for byte
    np.testing.assert_array_equal(ft.field("force[2]"), [-9.81 - i for i in range(N)])
    np.testing.assert_array_equal(cs.field("tcp_pose.position"), [status(i).tcp_pose.position for i in range(N)])

    columns = logfile.read_columns(path, "FT_WRENCH", ["force", "frame", "saturated[0]"])
    np.testing.assert_array_equal(columns["force"], [wrench(i).force for i in range(N)])
    assert columns["frame"].tolist() == ["ft_sensor"] * N
    assert columns["saturated[0]"].tolist() == [i == 3 for i in range(N)]
    with logfile.LogIndex(path) as index:
        assert index.decoder.from_log
        assert fields_of(index.message("FT_WRENCH", 5)) == fields_of(wrench(5))
        x = index.columns("CONTROLLER_STATUS", ["tcp_pose.position[0]"])["tcp_pose.position[0]"]
        np.testing.assert_array_equal(x, [0.4 + 0.001 * i for i in range(N)])
    seen = []
    logfile.replay_to_python(path, {}, default_handler=lambda channel, msg: seen.append((channel, fields_of(msg))))
    assert seen == [(c, fields_of(status(i) if c == "CONTROLLER_STATUS" else wrench(i)))
                    for i in range(N) for c in ("CONTROLLER_STATUS", "FT_WRENCH")]   # no types events among them
    summary = logfile.summarize(path)
    assert summary.from_log and summary.channels["FT_WRENCH"].type_name == "wrench_t"
    assert summary.channels[TYPES_CHANNEL].count == 2    # controller_status_t with pose_t, then wrench_t


def test_a_log_of_the_changed_type_decodes_by_its_own_definition_where_the_build_lacks_it(tmp_path, changed_class):
    """Written by the rebuilt build (its changed wrench_t described in the log), read by this one."""
    path = tmp_path / "new.lcm"
    changed = LogType("workcell.wrench_t", changed_class._get_packed_fingerprint(), changed_wrench_source())
    write_typed_log(path, cell_events(lambda i: wrench(i, changed_class)),
                    by_name={**build_by_name(), "workcell.wrench_t": changed})
    assert "temperature" not in lcmtypes.wrench_t.__slots__ and changed.fingerprint not in lcmtypes.BY_FINGERPRINT
    ft = logfile.read_channel(path, "FT_WRENCH")
    assert "temperature" in ft.msg_cls.__slots__ and ft.msg_cls is not lcmtypes.wrench_t
    np.testing.assert_array_equal(ft.field("temperature"), [20.0 + 0.5 * i for i in range(N)])
    assert [fields_of(m)["force"] for m in ft.messages] == [wrench(i).force for i in range(N)]
    np.testing.assert_array_equal(logfile.read_columns(path, "FT_WRENCH", ["temperature"])["temperature"],
                                  [20.0 + 0.5 * i for i in range(N)])
    assert logfile.LogDecoder(path).type(ft.msg_cls._get_packed_fingerprint()).source == changed_wrench_source()


def test_the_log_classes_live_beside_the_build_without_touching_it(tmp_path):
    path = tmp_path / "run.lcm"
    write_typed_log(path, cell_events())
    before = (workcell.wrench_t, sys.modules["workcell.wrench_t"], workcell.pose_t)
    ft = logfile.read_channel(path, "FT_WRENCH")
    cs = logfile.read_channel(path, "CONTROLLER_STATUS")
    assert (workcell.wrench_t, sys.modules["workcell.wrench_t"], workcell.pose_t) == before
    assert ft.msg_cls is not lcmtypes.wrench_t and ft.msg_cls.__module__.startswith(logtypes.PRIVATE_PREFIX)
    assert type(cs.messages[0].tcp_pose) is not lcmtypes.pose_t         # the log's pose_t, nested
    assert cs.messages[0].encode() == status(0).encode()


# ---- logs without types, fingerprints nobody describes ----------------------------------------------

def test_a_log_without_types_decodes_with_the_build_and_says_so_once(tmp_path):
    path = tmp_path / "plain.lcm"
    write_typed_log(path, cell_events(), describe=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        columns = logfile.read_columns(path, {"FT_WRENCH": ["force"], "CONTROLLER_STATUS": ["seq"]})
        ft = logfile.read_channel(path, "FT_WRENCH")
    notes = [str(w.message) for w in caught if isinstance(w.message, LogTypesWarning)]
    assert len(notes) == 2 and len(caught) == 2                        # once per reading, not per channel
    assert all(str(path) in n and "carries no types" in n and "this build's types" in n for n in notes)
    assert ft.msg_cls is lcmtypes.wrench_t and ft.notes == notes[1:]
    np.testing.assert_array_equal(columns["CONTROLLER_STATUS"]["seq"], np.arange(N))
    decoder = logfile.LogDecoder(path)
    assert not decoder.from_log and decoder.types == {} and logfile.log_types(path) == {}
    assert decoder.type(lcmtypes.wrench_t._get_packed_fingerprint()).name == "workcell.wrench_t"   # the build's


def test_a_fingerprint_neither_the_log_nor_the_build_describes_names_channel_fingerprint_and_event(tmp_path):
    path = tmp_path / "foreign.lcm"
    events = cell_events()[:4] + [(START_UTIME + 90_000, "OTHER", bytes.fromhex("123456789abcdef0") + b"rest",
                                   "workcell.wrench_t")]
    write_typed_log(path, events)
    offset = os.path.getsize(path) - len(_event_bytes(START_UTIME, "OTHER", b"x" * 12))
    for read in (lambda: logfile.read_channel(path, "OTHER"), lambda: logfile.read_columns(path, "OTHER", ["utime"])):
        with pytest.raises(LogError, match=r"on OTHER carries fingerprint 123456789abcdef0, a type described neither "
                                           r"by the log's types nor by this build's") as error:
            read()
        assert "(byte %d)" % offset in str(error.value) and str(path) in str(error.value)
    result = logfile.replay_to_python(path, {}, default_handler=lambda channel, msg: None)
    assert result.refused["OTHER"] == 1 and "123456789abcdef0" in result.refusals[0]
    assert result.handled["FT_WRENCH"] == 2
    assert logfile.summarize(path).channels["OTHER"].type_name == "unknown type (fingerprint 123456789abcdef0)"


def _event_bytes(utime, channel, data):
    """The bytes one lcm log event takes (header, channel name, data)."""
    return bytes(28) + channel.encode() + data


# ---- types events that do not parse -------------------------------------------------------------

def changed_types():
    """The LogType of the changed wrench_t with its true fingerprint (lcm-gen's, in a probe package)."""
    source = changed_wrench_source()
    parsed = logtypes.parse_struct(source)
    folder = Path(os.environ[logtypes.CACHE_ENV]).parent / "probe"
    # the changed type's true fingerprint, from lcm-gen (not from the code under test)
    folder.mkdir(exist_ok=True)
    (folder / "w.lcm").write_text(parsed.text().replace("package workcell;", "package probe_pkg;"))
    subprocess.run([lcm_executable("lcm-gen"), "--python", "--ppath", str(folder), str(folder / "w.lcm")],
                   check=True, capture_output=True)
    sys.path.insert(0, str(folder))
    try:
        cls = importlib.import_module("probe_pkg.wrench_t").wrench_t
        fingerprint = cls._get_packed_fingerprint()
    finally:
        sys.path.remove(str(folder))
        sys.modules.pop("probe_pkg.wrench_t", None)
        sys.modules.pop("probe_pkg", None)
    return LogType("workcell.wrench_t", fingerprint, source)


def good_event():
    by_name = build_by_name()
    return logtypes.encode_types_event(logtypes.closure(by_name, "workcell.controller_status_t"))


def bad_events():
    wrench_type = changed_types()
    good = logtypes.encode_types_event([wrench_type])
    pose_source = (logtypes.LCMTYPES_DIR / "pose_t.lcm").read_text()
    return {
        "garbage": (b"\x00\x01garbage, not a types event" * 3, "not a types event"),
        "cut": (good[:len(good) // 2], "ends inside"),
        "bad version": (good[:8] + (7).to_bytes(4, "big") + good[12:], "version 7"),
        "source naming another type": (logtypes.encode_types_event(
            [LogType("workcell.wrench_t", wrench_type.fingerprint, pose_source)]), "its source defines workcell.pose_t"),
    }


@pytest.mark.parametrize("kind", ["garbage", "cut", "bad version", "source naming another type"])
def test_a_types_event_that_does_not_parse_is_named_by_offset_and_nothing_before_it_is_lost(tmp_path, kind):
    data, reason = bad_events()[kind]
    changed = changed_types()
    # the controller's messages are described by a good event; the changed wrench_t only by the bad one
    events = []
    for i in range(N):
        events.append((START_UTIME + 10_000 * i, "CONTROLLER_STATUS", status(i).encode(), "workcell.controller_status_t"))
    encoded = bytearray(wrench(0).encode())
    encoded[:8] = changed.fingerprint
    events.append((START_UTIME + 200_000, "FT_WRENCH", bytes(encoded) + bytes(8), "workcell.wrench_t"))  # + temperature
    path = tmp_path / "bad.lcm"
    write_typed_log(path, events, by_name={**build_by_name(), "workcell.wrench_t": changed}, describe=False,
                    raw_types_events=[(0, good_event()), (N, data)])
    with logfile.LogIndex(path) as index:
        offsets = index.channel(TYPES_CHANNEL).offsets.tolist()
    assert len(offsets) == 2

    with pytest.raises(LogError, match="the types event at byte %d does not parse: .*%s" % (offsets[1], reason)):
        logfile.log_types(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        decoder = logfile.LogDecoder(path)
    assert decoder.from_log and [offset for offset, _ in decoder.problems] == [offsets[1]]
    assert any("byte %d does not parse" % offsets[1] in str(w.message) for w in caught)
    assert {t.name for t in decoder.types.values()} == {"workcell.controller_status_t", "workcell.pose_t"}

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogTypesWarning)
        cs = logfile.read_channel(path, "CONTROLLER_STATUS")     # described before the damage: all there
        assert [fields_of(m) for m in cs.messages] == [fields_of(status(i)) for i in range(N)]
        assert cs.msg_cls.__module__.startswith(logtypes.PRIVATE_PREFIX)
        with pytest.raises(LogError, match="on FT_WRENCH carries fingerprint %s.*the types event at byte %d does not "
                                           "parse" % (changed.fingerprint.hex(), offsets[1])):
            logfile.read_channel(path, "FT_WRENCH")


def test_a_source_lying_about_its_fingerprint_is_refused_by_name(tmp_path, cache):
    changed = changed_types()
    liar = LogType("workcell.wrench_t", bytes.fromhex("0badf00d0badf00d"), changed.source)
    with pytest.raises(logtypes.TypesEventError, match="workcell.wrench_t: the log claims fingerprint 0badf00d0badf00d, "
                                                       "but its source generates %s" % changed.fingerprint.hex()):
        logtypes.classes_for({liar.fingerprint: liar})
    path = tmp_path / "liar.lcm"
    data = bytearray(wrench(0).encode())
    data[:8] = liar.fingerprint
    write_typed_log(path, [(START_UTIME, "FT_WRENCH", bytes(data), liar.name)], by_name={liar.name: liar})
    with pytest.raises(LogError, match="event 0 .*on FT_WRENCH is workcell.wrench_t, whose definition in the types "
                                       "event at byte 0 is refused: .*claims fingerprint 0badf00d0badf00d"):
        logfile.read_channel(path, "FT_WRENCH")
    # a lie about a fingerprint the build knows: the build's class decodes it, and the note says why
    build_liar = LogType("workcell.wrench_t", lcmtypes.wrench_t._get_packed_fingerprint(), changed.source)
    path = tmp_path / "build-liar.lcm"
    write_typed_log(path, [(START_UTIME, "FT_WRENCH", wrench(0).encode(), liar.name)], by_name={liar.name: build_liar})
    with pytest.warns(LogTypesWarning, match="the log's definition of workcell.wrench_t is refused"):
        ft = logfile.read_channel(path, "FT_WRENCH")
    assert ft.msg_cls is lcmtypes.wrench_t and fields_of(ft.messages[0]) == fields_of(wrench(0))


# ---- untrusted sources: nothing but lcm-gen's code of a parsed .lcm runs -----------------------------

def source_with(body, package="package workcell;"):
    return "%s\nstruct probe_t\n{\n%s\n}\n" % (package, body)


def test_code_in_a_comment_never_runs(tmp_path, cache):
    marker = tmp_path / "ran"
    payload = '/** """\nimport pathlib; pathlib.Path(%r).write_text("x")\n""" */' % str(marker)
    source = source_with("  %s\n  int32_t x;\n  // \"\"\"; import os; os.system('touch %s')" % (payload, marker))
    fingerprint = _true_fingerprint(source)
    cls = logtypes.classes_for({fingerprint: LogType("workcell.probe_t", fingerprint, source)})[fingerprint]
    msg = cls()
    msg.x = 7
    assert logtypes.decode_message(msg.encode(), cls).x == 7
    assert not marker.exists()
    generated = "".join(p.read_text() for p in cache.rglob("*.py"))
    assert "pathlib" not in generated and "os.system" not in generated


def _true_fingerprint(source):
    """The fingerprint lcm-gen gives `source`'s struct (computed outside the code under test)."""
    folder = Path(os.environ[logtypes.CACHE_ENV]).parent / "probe-fp"
    folder.mkdir(exist_ok=True)
    (folder / "p.lcm").write_text(logtypes.parse_struct(source).text().replace("package workcell;", "package fp_probe;"))
    subprocess.run([lcm_executable("lcm-gen"), "--python", "--ppath", str(folder), str(folder / "p.lcm")],
                   check=True, capture_output=True)
    probe = "import importlib; m = importlib.import_module('fp_probe.probe_t'); " \
            "print(m.probe_t._get_packed_fingerprint().hex())"
    done = subprocess.run([sys.executable, "-c", probe],
                          cwd=folder, check=True, capture_output=True, text=True)
    return bytes.fromhex(done.stdout.strip())


@pytest.mark.parametrize("body, reason", [
    ("  int32_t class;", "not a plain identifier"),
    ("  int32_t __init__;", "not a plain identifier"),
    ("  int32_t encode;", "not a plain identifier"),
    ("  os.system x;", "nests os.system, which the log does not describe"),
    ("  int32_t x[n];", "the size must be a number or an integer member declared before it"),
    ("  const int32_t K = 1; import os;", "the member type name part 'import' is not a plain identifier"),
    ("  const double K = __import__('os');", "is not a double literal"),
    ("  const string S = \"x\";", "numeric types only"),
    ("  int32_t x", "does not end with ';'"),
])
def test_a_source_that_is_not_plain_lcm_is_refused_naming_the_type(body, reason):
    source = source_with(body)
    fingerprint = bytes(8)
    with pytest.raises(logtypes.TypesEventError, match=r"workcell.probe_t.*%s" % reason.replace("(", r"\(")):
        logtypes.classes_for({fingerprint: LogType("workcell.probe_t", fingerprint, source)})


def test_text_beside_the_struct_and_lcm_gen_s_own_refusals_are_clear_errors():
    for source, reason in [
            (source_with("  int32_t x;") + "\nimport os\n", "nothing else but comments"),
            ("package workcell; struct probe_t { int32_t x; } struct other_t { int32_t y; }", "defines 2"),
            (source_with("  int32_t x;", package="package os.path;"), "its source defines os.path.probe_t"),
            (source_with("  const int8_t K = 300;\n  int8_t x;"), "lcm-gen refuses the log's definition of "
                                                                 "workcell.probe_t: .*out of bounds")]:
        with pytest.raises(logtypes.TypesEventError, match=reason):
            logtypes.classes_for({bytes(8): LogType("workcell.probe_t", bytes(8), source)})


# ---- the cache ------------------------------------------------------------------------------------

def test_the_cache_is_reused_across_calls_and_processes(tmp_path, cache, lcm_gen_runs):
    types = {t.fingerprint: t for t in logtypes.closure(build_by_name(), "workcell.controller_status_t")}
    first = logtypes.classes_for(types)
    assert len(lcm_gen_runs) == 2 and set(first) == set(types)       # controller_status_t (with pose_t), pose_t
    assert logtypes.classes_for(types) == first and len(lcm_gen_runs) == 2    # this process: the same classes
    logtypes.forget_loaded()
    again = logtypes.classes_for(types)
    assert len(lcm_gen_runs) == 2                                   # read from the cache, no lcm-gen
    assert {fp: c._get_packed_fingerprint() for fp, c in again.items()} == {fp: fp for fp in types}
    folders = sorted(p.name for p in cache.iterdir())
    assert len(folders) == 2 and all(name.split("-")[0] in {fp.hex() for fp in types} for name in folders)


def test_a_damaged_cache_is_regenerated_not_trusted(tmp_path, cache, lcm_gen_runs):
    pose = build_by_name()["workcell.pose_t"]
    types = {pose.fingerprint: pose}
    logtypes.classes_for(types)
    [folder] = list(cache.iterdir())
    [module] = [p for p in folder.rglob("pose_t.py")]
    pristine = module.read_text()
    marker = tmp_path / "ran"
    for damage in (lambda: module.write_text(pristine + "\nopen(%r, 'w').close()\n" % str(marker)),
                   lambda: (folder / logtypes.MANIFEST).write_text("{not json"),
                   lambda: module.unlink()):
        damage()
        logtypes.forget_loaded()
        runs = len(lcm_gen_runs)
        cls = logtypes.classes_for(types)[pose.fingerprint]
        assert len(lcm_gen_runs) == runs + 1 and not marker.exists()
        assert module.read_text() == pristine and cls._get_packed_fingerprint() == pose.fingerprint
    assert [p.name for p in cache.iterdir()] == [folder.name]        # no temporary folder left behind


def test_two_processes_fill_the_cache_at_once(tmp_path, cache):
    script = textwrap.dedent("""
        from workcell import logtypes
        types = logtypes.build_types()
        classes = logtypes.classes_for(types)
        assert all(c._get_packed_fingerprint() == fp for fp, c in classes.items())
        print(len(classes))
    """)
    env = dict(os.environ, **{logtypes.CACHE_ENV: str(cache)})
    children = [subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True) for _ in range(2)]
    outputs = [child.communicate(timeout=300) for child in children]
    assert [child.returncode for child in children] == [0, 0], outputs
    assert [out.strip() for out, _ in outputs] == [str(len(logtypes.build_types()))] * 2
    assert sorted(p.name for p in cache.iterdir() if p.name.startswith(".")) == []


# ---- the tools that decode: replay, --to-python, plot -----------------------------------------------

class FakeBus:
    """lcm.LCM as replay_to_lcm uses it: what was published, in order."""
    published = []

    def __init__(self, url):
        FakeBus.published = []

    def publish(self, channel, data):
        FakeBus.published.append((channel, bytes(data)))


def test_replay_onto_lcm_leaves_the_types_events_out_unless_asked(tmp_path, monkeypatch):
    from workcell import lcm_tools
    path = tmp_path / "run.lcm"
    write_typed_log(path, cell_events())
    monkeypatch.setattr(lcm, "LCM", FakeBus)
    assert lcm_tools.replay_to_lcm(path, "udpm://239.255.76.67:7667?ttl=0", None, None, False) == 0
    assert [c for c, _ in FakeBus.published] == [c for _, c, _, _ in cell_events()]
    assert [d for _, d in FakeBus.published] == [d for _, _, d, _ in cell_events()]          # byte for byte
    lcm_tools.replay_to_lcm(path, "udpm://239.255.76.67:7667?ttl=0", None, None, False, with_types=True)
    assert [c for c, _ in FakeBus.published].count(TYPES_CHANNEL) == 2 and len(FakeBus.published) == 2 * N + 2
    from workcell.cli import replay
    assert "--with-types" in replay.build_parser().format_help()


def test_to_python_and_plot_decode_a_type_the_build_does_not_know(tmp_path, monkeypatch, changed_class, capsys):
    from workcell import lcm_tools
    from workcell.cli import plot as plot_cli
    path = tmp_path / "new.lcm"
    changed = LogType("workcell.wrench_t", changed_class._get_packed_fingerprint(), changed_wrench_source())
    write_typed_log(path, cell_events(lambda i: wrench(i, changed_class)),
                    by_name={**build_by_name(), "workcell.wrench_t": changed})
    (tmp_path / "temperature_probe.py").write_text(textwrap.dedent("""
        seen = []
        def on_message(channel, msg, log_utime):
            if channel == "FT_WRENCH":
                seen.append(msg.temperature)
    """))
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert lcm_tools.replay_to_python(path, "temperature_probe:on_message", None, None, False) == 0
    assert sys.modules["temperature_probe"].seen == [20.0 + 0.5 * i for i in range(N)]
    assert "%d messages to temperature_probe:on_message" % (2 * N) in capsys.readouterr().err
    png = tmp_path / "temperature.png"
    assert plot_cli.main([str(path), "FT_WRENCH", "temperature", "force[2]", "--output", str(png)]) == 0
    assert png.stat().st_size > 0
    sys.modules.pop("temperature_probe", None)
    capsys.readouterr()
    assert logfile.main([str(path), "--channel", "FT_WRENCH", "--type", "wrench_t"]) == 0   # the log's wrench_t
    assert "temperature" in capsys.readouterr().out
    with pytest.raises(LogError, match="carries wrench_t x%d, not wrench_t \\(fingerprint %s\\): another version"
                                       % (N, lcmtypes.wrench_t._get_packed_fingerprint().hex())):
        logfile.read_channel(path, "FT_WRENCH", lcmtypes.wrench_t)


def test_the_summary_command_says_which_types_decode_the_log(tmp_path):
    typed, plain = tmp_path / "typed.lcm", tmp_path / "plain.lcm"
    write_typed_log(typed, cell_events())
    write_typed_log(plain, cell_events(), describe=False)
    for path, expected, note in ((typed, "decoded by the log's own types", None),
                                 (plain, "decoded by this build's types", "carries no types")):
        done = subprocess.run([sys.executable, "-m", "workcell.logfile", str(path)], capture_output=True, text=True,
                              env=dict(os.environ))
        assert done.returncode == 0, done.stderr
        assert expected in done.stdout.splitlines()[0]
        assert (note in done.stderr) if note else "warning" not in done.stderr


def test_spy_s_log_view_has_a_jar_of_the_log_s_own_types(tmp_path, changed_class, capsys):
    import zipfile
    from workcell.cli import spy
    path = tmp_path / "new.lcm"
    changed = LogType("workcell.wrench_t", changed_class._get_packed_fingerprint(), changed_wrench_source())
    write_typed_log(path, cell_events(lambda i: wrench(i, changed_class)),
                    by_name={**build_by_name(), "workcell.wrench_t": changed})
    assert spy.main(["--log", str(path), "--check"]) == 0
    out = capsys.readouterr().out
    assert "lcm-spy loads all 3 types of %s" % path in out and "wrench_t" in out
    jar, types, notes = spy.log_jar(path)
    assert not notes and len(types) == 3 and jar.parent.parent == Path(os.environ[logtypes.CACHE_ENV])
    with zipfile.ZipFile(jar) as archive:
        assert b"temperature" in archive.read("workcell/wrench_t.class")     # the log's wrench_t, not the build's
        assert "workcell/log_types_t.class" in archive.namelist()             # the types channel decodes too
    assert spy.log_jar(path)[0] == jar                                        # cached
    plain = tmp_path / "plain.lcm"
    write_typed_log(plain, cell_events(), describe=False)
    assert spy.main(["--log", str(plain), "--print-classpath"]) == 0
    captured = capsys.readouterr()
    assert "carries no types: lcm-spy decodes it with this build's jar" in captured.err
    assert "lcm.logging.LogPlayer" in captured.out and "workcell_lcmtypes.jar" in captured.out
