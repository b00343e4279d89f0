"""workcell.logtypes, the contract: the types event's frozen layout against lcm-gen's own log_types_t,
its refusals, the strict reading of .lcm texts, and the logger's registry."""
import struct

import pytest

from workcell import lcmtypes, logtypes
from workcell.logtypes import LogType, TypesEventError


def build_by_name():
    return {t.name: t for t in logtypes.build_types().values()}


def test_the_frozen_fingerprint_and_layout_are_lcm_gen_s():
    assert logtypes.TYPES_FINGERPRINT == lcmtypes.log_types_t._get_packed_fingerprint()
    types = logtypes.closure(build_by_name(), "workcell.controller_status_t")
    generated = lcmtypes.log_types_t()
    generated.version, generated.count = logtypes.FORMAT_VERSION, len(types)
    for t in types:
        entry = lcmtypes.log_type_t()
        entry.name, entry.source = t.name, t.source
        entry.fingerprint = struct.unpack(">q", t.fingerprint)[0]
        generated.types.append(entry)
    assert logtypes.encode_types_event(types) == generated.encode()
    assert logtypes.decode_types_event(generated.encode()) == types


def test_every_type_of_the_build_is_described_and_its_closure_comes_nested_first():
    by_name = build_by_name()
    assert len(by_name) == len(lcmtypes.TYPE_NAMES)
    names = [t.name for t in logtypes.closure(by_name, "workcell.obstacle_list_t")]
    assert names[-1] == "workcell.obstacle_list_t" and names.index("workcell.pose_t") < names.index("workcell.obstacle_t")
    with pytest.raises(KeyError, match="nests workcell.pose_t, which is not described"):
        logtypes.closure({"workcell.obstacle_t": by_name["workcell.obstacle_t"]}, "workcell.obstacle_t")


def event(types):
    return bytearray(logtypes.encode_types_event(types))


@pytest.mark.parametrize("damage, reason", [
    (lambda e: e[:5], "ends inside the fingerprint"),
    (lambda e: bytes(8) + e[8:], "not a types event"),
    (lambda e: e[:8] + struct.pack(">i", 2) + e[12:], "version 2"),
    (lambda e: e[:12] + struct.pack(">i", 10 ** 6) + e[16:], "count 1000000"),
    (lambda e: e[:12] + struct.pack(">i", 2) + e[16:], "ends inside"),
    (lambda e: e[:16] + struct.pack(">i", 10 ** 7) + e[20:], "length 10000000"),
    (lambda e: e + b"x", "1 bytes after its 1 types"),
    (lambda e: e[:20] + b"\xff" + e[21:], "not UTF-8"),
])
def test_a_malformed_types_event_says_what_is_wrong(damage, reason):
    pose = build_by_name()["workcell.pose_t"]
    with pytest.raises(TypesEventError, match=reason):
        logtypes.decode_types_event(bytes(damage(event([pose]))))


def test_every_project_source_reads_strictly_and_its_own_text_reads_back_the_same():
    for t in logtypes.build_types().values():
        parsed = logtypes.parse_struct(t.source)
        assert parsed.full_name == t.name
        assert logtypes.parse_struct(parsed.text()).text() == parsed.text()
        assert "//" not in parsed.text() and "/*" not in parsed.text()
        assert logtypes.parse_source(t.source)[1] == t.short_name


def test_the_strict_reading_of_members_and_constants():
    parsed = logtypes.parse_struct("""
        package a.b;  // comment
        /* a block
           comment */
        struct s_t {
            const int32_t A = 0x10, B = -2;
            const double PI = 3.25e0;
            int16_t n;
            double xs[n][3];
            c_t inner;
            x.y_t other[2];
        }
    """)
    assert (parsed.package, parsed.name) == ("a.b", "s_t")
    assert parsed.consts == (("int32_t", "A", "0x10"), ("int32_t", "B", "-2"), ("double", "PI", "3.25e0"))
    assert parsed.members == (("int16_t", "n", ()), ("double", "xs", ("n", 3)), ("c_t", "inner", ()),
                              ("x.y_t", "other", (2,)))
    assert parsed.member_type("c_t") == "a.b.c_t" and parsed.member_type("x.y_t") == "x.y_t"
    assert logtypes.nested_names(parsed.text()) == ("a.b.c_t", "x.y_t")


def test_a_source_naming_another_type_is_refused_in_the_event():
    pose = build_by_name()["workcell.pose_t"]
    liar = LogType("workcell.wrench_t", pose.fingerprint, pose.source)
    with pytest.raises(TypesEventError, match="named workcell.wrench_t but its source defines workcell.pose_t"):
        logtypes.decode_types_event(logtypes.encode_types_event([liar]))


def test_the_registry_holds_one_event_per_type_with_its_closure(tmp_path):
    path = logtypes.write_registry(tmp_path / "types.bin")
    records = logtypes.read_registry(path.read_bytes())
    assert set(records) == set(logtypes.build_types())
    status = lcmtypes.controller_status_t._get_packed_fingerprint()
    assert [t.name for t in logtypes.decode_types_event(records[status])][-1] == "workcell.controller_status_t"
    with pytest.raises(TypesEventError, match="not a workcell types registry"):
        logtypes.read_registry(b"nope" + path.read_bytes())
    with pytest.raises(TypesEventError, match="claims"):
        logtypes.read_registry(path.read_bytes()[:40])
