"""workcell.logtypes: the message types a log carries with it — one place for what a types event
holds, how it is written and how it is read.

An LCM log holds bytes, not types: after a field is added, or on a machine with another build,
its messages no longer decode. So every log the project writes carries its types. Before the first
message of a type it has not described yet, the logger (`tools/workcell log`) writes a *types
event* on TYPES_CHANNEL: a `workcell.log_types_t` with, for that type and every type it nests,

    name          "workcell.controller_status_t"
    fingerprint   the packed fingerprint: the 8 bytes each of its messages starts with
    source        the type's .lcm file, whole

A log therefore starts with a types event, and a type first seen later gets its own event then.
The file stays an ordinary LCM log (lcm-logplayer replays it; the types event is one more
channel).

Readers decode the types event by hand (`decode_types_event`), not with generated code: it is what
everything else in the log is decoded with, so its layout is frozen (FORMAT_VERSION, fingerprint
TYPES_FINGERPRINT). Its contents are untrusted like any other bytes in a file: a malformed event
raises TypesEventError naming what is wrong.

    build_types()            {fingerprint: LogType} of this build (lcmtypes/*.lcm)
    closure(types, name)     the type and the types it nests, nested first
    encode_types_event(ts)   the bytes of a types event
    decode_types_event(b)    [LogType]; TypesEventError when malformed
    registry_bytes()         the logger's --types file: per type, the event that describes it
    write_registry(path)     that file, written atomically
"""
from __future__ import annotations

import functools
import os
import re
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path

from workcell.paths import ROOT

TYPES_CHANNEL = "WORKCELL_LOG_TYPES"
FORMAT_VERSION = 1
# log_types_t's packed fingerprint; frozen with its layout (test_logtypes checks it against lcm-gen).
TYPES_FINGERPRINT = bytes.fromhex("36d2cb9e2c5ab99b")
LCMTYPES_DIR = ROOT / "lcmtypes"
PACKAGE = "workcell"

# Bounds on what a types event may claim, so that a corrupt count or length is refused before it
# is believed (the largest .lcm file of the project is a few kB).
MAX_TYPES = 4096
MAX_NAME = 256
MAX_SOURCE = 1 << 20

PRIMITIVES = frozenset({"int8_t", "int16_t", "int32_t", "int64_t", "byte", "float", "double", "string",
                        "boolean"})
_COMMENT = re.compile(r"//[^\n]*|/\*.*?\*/", re.S)
_PACKAGE = re.compile(r"\bpackage\s+([A-Za-z_][\w.]*)\s*;")
_STRUCT = re.compile(r"\bstruct\s+([A-Za-z_]\w*)\s*\{(.*?)\}", re.S)
_MEMBER = re.compile(r"^\s*([A-Za-z_][\w.]*)\s+[A-Za-z_]\w*\s*(\[[^;]*\])?\s*$")


class TypesEventError(ValueError):
    """A types event (or an .lcm source in it) that cannot be read; the message says what is wrong."""


@dataclass(frozen=True)
class LogType:
    name: str            # package-qualified: "workcell.pose_t"
    fingerprint: bytes   # 8 bytes, as the messages start
    source: str          # the .lcm text

    @property
    def short_name(self):
        return self.name.rsplit(".", 1)[-1]

    @property
    def nested(self):
        """The package-qualified names of the non-primitive types this one's members use."""
        return nested_names(self.source, self.name)


def parse_source(source):
    """(package, struct name, [member type names]) of a one-struct .lcm text; TypesEventError
    when it is not one."""
    text = _COMMENT.sub("", source)
    package = _PACKAGE.search(text)
    structs = _STRUCT.findall(text)
    if len(structs) != 1:
        raise TypesEventError(f"an .lcm source must define one struct; this one defines {len(structs)}")
    name, body = structs[0]
    members = []
    for statement in body.split(";"):
        statement = statement.strip()
        if not statement or statement.startswith("const "):
            continue
        m = _MEMBER.match(statement)
        if not m:
            raise TypesEventError(f"struct {name}: cannot read the member {statement[:60]!r}")
        members.append(m.group(1))
    return (package.group(1) if package else ""), name, members


def nested_names(source, name=None):
    """The package-qualified names of the non-primitive member types of `source` (an .lcm text),
    each once, in order of appearance."""
    package, _, members = parse_source(source)
    out = []
    for member in members:
        if member in PRIMITIVES:
            continue
        full = member if "." in member else f"{package}.{member}" if package else member
        if full not in out:
            out.append(full)
    return tuple(out)


@functools.lru_cache(maxsize=None)
def _build_types_cached():
    from workcell import lcmtypes
    types = {}
    for short in lcmtypes.TYPE_NAMES:
        cls = lcmtypes.TYPES[short]
        path = LCMTYPES_DIR / f"{short}.lcm"
        types[cls._get_packed_fingerprint()] = LogType(f"{PACKAGE}.{short}", cls._get_packed_fingerprint(),
                                                       path.read_text())
    return types


def build_types():
    """{fingerprint: LogType} of every message type of this build (the .lcm files of lcmtypes/
    and the classes lcm-gen made of them)."""
    return dict(_build_types_cached())


def closure(types_by_name, name):
    """[LogType] of `name` and every type it nests, each once, nested types before their users.
    `types_by_name`: {full name: LogType}; KeyError naming a nested type that is missing."""
    out, seen = [], set()

    def visit(n, path):
        if n in seen:
            return
        if n in path:
            raise TypesEventError(f"type {n} nests itself ({' -> '.join(path + (n,))})")
        if n not in types_by_name:
            raise KeyError(f"{path[-1] if path else n} nests {n}, which is not described")
        for child in types_by_name[n].nested:
            visit(child, path + (n,))
        seen.add(n)
        out.append(types_by_name[n])

    visit(name, ())
    return out


# The wire layout of log_types_t version 1, by hand (LCM: big-endian; a string is an int32 length
# that counts its terminating NUL, the bytes, the NUL).
_I32 = struct.Struct(">i")
_I64 = struct.Struct(">q")


def _put_string(out, text):
    raw = text.encode("utf-8")
    out += _I32.pack(len(raw) + 1) + raw + b"\0"


def encode_types_event(types):
    """The bytes of a types event (log_types_t) listing `types` ([LogType])."""
    out = bytearray(TYPES_FINGERPRINT)
    out += _I32.pack(FORMAT_VERSION) + _I32.pack(len(types))
    for t in types:
        _put_string(out, t.name)
        out += t.fingerprint
        _put_string(out, t.source)
    return bytes(out)


class _Cursor:
    def __init__(self, data):
        self.data, self.pos = memoryview(data), 0

    def take(self, n, what):
        if n < 0 or self.pos + n > len(self.data):
            raise TypesEventError(f"the types event ends inside {what} (byte {self.pos} of {len(self.data)})")
        chunk = bytes(self.data[self.pos:self.pos + n])
        self.pos += n
        return chunk

    def i32(self, what):
        return _I32.unpack(self.take(4, what))[0]

    def string(self, what, limit):
        n = self.i32(f"the length of {what}")
        if n < 1 or n - 1 > limit:
            raise TypesEventError(f"{what}: length {n} at byte {self.pos - 4} (1 to {limit + 1} allowed)")
        raw = self.take(n, what)
        if raw[-1] != 0:
            raise TypesEventError(f"{what}: not NUL-terminated (byte {self.pos - 1})")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError as e:
            raise TypesEventError(f"{what}: not UTF-8 ({e.reason} at byte {self.pos - n + e.start})") from None


def decode_types_event(data):
    """[LogType] of a types event's bytes; TypesEventError naming what is wrong (the fingerprint,
    the version, a count or length out of bounds, a cut, bad UTF-8, a source that is no struct or
    that names another type, trailing bytes)."""
    c = _Cursor(data)
    head = c.take(8, "the fingerprint")
    if head != TYPES_FINGERPRINT:
        raise TypesEventError(f"not a types event: fingerprint {head.hex()} (log_types_t is {TYPES_FINGERPRINT.hex()})")
    version = c.i32("the version")
    if version != FORMAT_VERSION:
        raise TypesEventError(f"types event version {version}; this reader knows version {FORMAT_VERSION}")
    count = c.i32("the count")
    if not 0 <= count <= MAX_TYPES:
        raise TypesEventError(f"types event count {count} (0 to {MAX_TYPES} allowed)")
    types = []
    for i in range(count):
        name = c.string(f"type {i}'s name", MAX_NAME)
        fingerprint = c.take(8, f"{name}'s fingerprint")
        source = c.string(f"{name}'s source", MAX_SOURCE)
        package, struct_name, _ = parse_source(source)
        if f"{package}.{struct_name}" != name and struct_name != name:
            raise TypesEventError(f"type {i} is named {name} but its source defines {package}.{struct_name}")
        types.append(LogType(name, fingerprint, source))
    if c.pos != len(c.data):
        raise TypesEventError(f"the types event has {len(c.data) - c.pos} bytes after its {count} types")
    return types


REGISTRY_MAGIC = b"WCTYPES1"


def registry_bytes(types=None):
    """The logger's --types file: REGISTRY_MAGIC, then for each type (default: the build's) one
    record — its 8-byte fingerprint, an int32 length, and the types event that describes it with
    the types it nests (`closure`). The logger writes a record's event before the first message
    with that fingerprint, as it is: it needs no .lcm parser of its own."""
    types = build_types() if types is None else types
    by_name = {t.name: t for t in types.values()}
    out = bytearray(REGISTRY_MAGIC)
    for fingerprint, t in sorted(types.items(), key=lambda kv: kv[1].name):
        event = encode_types_event(closure(by_name, t.name))
        out += fingerprint + _I32.pack(len(event)) + event
    return bytes(out)


def read_registry(data):
    """{fingerprint: types event bytes} of a registry_bytes() file; TypesEventError when it is not one."""
    if data[:8] != REGISTRY_MAGIC:
        raise TypesEventError("not a workcell types registry (no WCTYPES1 at its start)")
    pos, out = 8, {}
    while pos < len(data):
        if pos + 12 > len(data):
            raise TypesEventError(f"the registry ends inside a record's header at byte {pos}")
        fingerprint, (n,) = data[pos:pos + 8], _I32.unpack(data[pos + 8:pos + 12])
        if n < 0 or pos + 12 + n > len(data):
            raise TypesEventError(f"the registry's record at byte {pos} claims {n} bytes")
        out[bytes(fingerprint)] = bytes(data[pos + 12:pos + 12 + n])
        pos += 12 + n
    return out


def write_registry(path, types=None):
    """Write registry_bytes(types) to `path` atomically; returns the path."""
    path = Path(path)
    data = registry_bytes(types)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return path
