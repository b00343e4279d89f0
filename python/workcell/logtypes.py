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

    parse_struct(source)     a one-struct .lcm text read strictly (LcmStruct); TypesEventError
    classes_for(types)       {fingerprint: class}: lcm-gen's Python classes of a log's own types,
                             generated from their text into a cache keyed by fingerprint
    decode_message(b, cls)   one message decoded as `cls`, strictly (ValueError)
    jar_for(types)           a jar of lcm-gen's Java classes of a log's types (lcm-spy), cached

The classes of a log's types live beside the build's: each type is generated under a private
package of its own, `_wclog_<digest>.workcell.pose_t` (lcm-gen --package-prefix; the package is
no part of a fingerprint), imported from its cache folder by path, so a log's `workcell.pose_t`
and the build's never meet. lcm-gen is only given a text this module wrote itself from the
parsed definition (identifiers, known type names, sizes, numeric constants, no comments: lcm-gen
copies comments into docstrings, where three quotes would end them), and a generated class is used
only if its fingerprint is the one the log claims for it.
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import io
import json
import keyword
import os
import re
import secrets
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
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
_STRUCT = re.compile(r"\bstruct\s+([A-Za-z_]\w*)\s*\{(.*?)\}", re.S)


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


_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_QUALIFIED = r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*"
_WHOLE = re.compile(r"\s*(?:package\s+(%s)\s*;)?\s*struct\s+([A-Za-z_]\w*)\s*\{([^{}]*)\}\s*\Z" % _QUALIFIED,
                    re.S | re.A)
_FIELD = re.compile(r"(%s)\s+([A-Za-z_]\w*)\s*((?:\[\s*\w+\s*\]\s*)*)\Z" % _QUALIFIED, re.A)
_CONST = re.compile(r"const\s+(\w+)\s+(.*)\Z", re.S | re.A)
_CONST_ITEM = re.compile(r"\s*([A-Za-z_]\w*)\s*=\s*(\S+)\s*\Z", re.A)
_INT_LITERAL = re.compile(r"[-+]?(?:0[xX][0-9a-fA-F]+|[0-9]+)\Z")
_FLOAT_LITERAL = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z")
_INTEGERS = {"int8_t": 8, "int16_t": 16, "int32_t": 32, "int64_t": 64, "byte": 8}
# Names the generated Python module or class already uses: a struct, member or constant named so
# would shadow them (`class struct`, a member `encode`), and a keyword would not compile.
_RESERVED = frozenset({"struct", "BytesIO", "encode", "decode", "get_hash"})


@dataclass(frozen=True)
class LcmStruct:
    """One .lcm struct as parse_struct reads it: members [(type, name, dims)] in order (a dim is
    an int or the name of an earlier integer member), consts [(type, name, literal)]."""
    package: str
    name: str
    members: tuple
    consts: tuple

    @property
    def full_name(self):
        return f"{self.package}.{self.name}" if self.package else self.name

    def member_type(self, typename):
        """The package-qualified name of a member type (primitives as they are)."""
        if typename in PRIMITIVES or "." in typename or not self.package:
            return typename
        return f"{self.package}.{typename}"

    def text(self):
        """The struct as an .lcm text of this module's own writing: what lcm-gen is given."""
        lines = [f"package {self.package};"] if self.package else []
        lines.append(f"struct {self.name}")
        lines.append("{")
        for typename, name, value in self.consts:
            lines.append(f"  const {typename} {name} = {value};")
        for typename, name, dims in self.members:
            lines.append(f"  {self.member_type(typename)} {name}{''.join('[%s]' % d for d in dims)};")
        lines.append("}")
        return "\n".join(lines) + "\n"


def _identifier(name, what):
    """`name` if it is a plain identifier that generated Python code can carry; TypesEventError."""
    if (not _IDENTIFIER.match(name) or keyword.iskeyword(name) or name.startswith("__")
            or name in _RESERVED or name in PRIMITIVES):
        raise TypesEventError(f"{what} {name!r} is not a plain identifier (letters, digits, _; no Python "
                              "keyword, no leading __, none of " + ", ".join(sorted(_RESERVED)) + ")")
    return name


def parse_struct(source):
    """The LcmStruct of a one-struct .lcm text, read strictly: comments, one optional `package`,
    one `struct NAME { ... }` and nothing else; members `TYPE NAME[dim]...;` with plain
    identifiers, dims integers or earlier integer members; constants of a numeric primitive type
    with a numeric literal. TypesEventError naming what is not so."""
    text = _COMMENT.sub(" ", source)
    whole = _WHOLE.match(text)
    if not whole:
        count = len(_STRUCT.findall(text))
        if count != 1:
            raise TypesEventError(f"an .lcm source must define one struct; this one defines {count}")
        raise TypesEventError("an .lcm source must hold `package NAME;` and one `struct NAME { ... }` "
                              "and nothing else but comments")
    package, name, body = whole.groups()
    package = package or ""
    for part in package.split(".") if package else ():
        _identifier(part, "the package name part")
    _identifier(name, "the struct name")
    statements = body.split(";")
    if statements[-1].strip():
        raise TypesEventError(f"struct {name}: {statements[-1].strip()[:60]!r} does not end with ';'")
    members, consts, seen, integers = [], [], set(), set()
    for statement in statements[:-1]:
        statement = " ".join(statement.split())
        if not statement:
            continue
        const = _CONST.match(statement)
        if const:
            typename, items = const.groups()
            if typename not in _INTEGERS and typename not in ("float", "double"):
                raise TypesEventError(f"struct {name}: a constant of type {typename!r} (numeric types only)")
            for item in items.split(","):
                m = _CONST_ITEM.match(item)
                if not m:
                    raise TypesEventError(f"struct {name}: cannot read the constant {item.strip()[:60]!r}")
                const_name, value = m.groups()
                _identifier(const_name, f"struct {name}: the constant")
                literal = _INT_LITERAL if typename in _INTEGERS else _FLOAT_LITERAL
                if not literal.match(value):
                    raise TypesEventError(f"struct {name}: constant {const_name} = {value[:40]!r} is not a "
                                          f"{typename} literal")
                if const_name in seen:
                    raise TypesEventError(f"struct {name}: {const_name} is declared twice")
                seen.add(const_name)
                consts.append((typename, const_name, value))
            continue
        m = _FIELD.match(statement)
        if not m:
            raise TypesEventError(f"struct {name}: cannot read the member {statement[:60]!r}")
        typename, member, dims_text = m.groups()
        for part in typename.split("."):
            if part not in PRIMITIVES:
                _identifier(part, f"struct {name}: the member type name part")
        _identifier(member, f"struct {name}: the member name")
        if member in seen:
            raise TypesEventError(f"struct {name}: {member} is declared twice")
        dims = []
        for dim in re.findall(r"\[\s*(\w+)\s*\]", dims_text):
            if dim.isdigit():
                dims.append(int(dim))
            elif dim in integers:
                dims.append(dim)
            else:
                raise TypesEventError(f"struct {name}: {member}[{dim}]: the size must be a number or an "
                                      "integer member declared before it")
        seen.add(member)
        if typename in _INTEGERS and typename != "byte" and not dims:
            integers.add(member)
        members.append((typename, member, tuple(dims)))
    return LcmStruct(package, name, tuple(members), tuple(consts))


def parse_source(source):
    """(package, struct name, [member type names]) of a one-struct .lcm text; TypesEventError
    when it is not one (parse_struct's rules)."""
    parsed = parse_struct(source)
    return parsed.package, parsed.name, [typename for typename, _, _ in parsed.members]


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


# ---- the classes of a log's own types ------------------------------------------------------------

CACHE_ENV = "WORKCELL_LOG_TYPES_CACHE"
CACHE_FORMAT = 1
PRIVATE_PREFIX = "_wclog_"
MANIFEST = "manifest.json"
LCM_GEN_TIMEOUT_S = 60

_loaded = {}                 # digest -> {full name: class}, this process's imports
_lock = threading.Lock()


def cache_dir():
    """Where classes_for keeps the generated classes: $WORKCELL_LOG_TYPES_CACHE, else
    $XDG_CACHE_HOME/workcell/log-types, else ~/.cache/workcell/log-types."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "workcell" / "log-types"


def _lcm_version():
    try:
        import importlib.metadata
        return importlib.metadata.version("lcm")
    except Exception:           # a system-wide lcm without metadata: the cache is keyed without it
        return "unknown"


def _closure_of(types, fingerprint):
    """[(LogType, LcmStruct)] of the type `fingerprint` and the types it nests (nested first),
    resolved by name among `types`; TypesEventError naming what is missing or unreadable."""
    root = types[fingerprint]
    by_name = {}
    for t in types.values():
        by_name.setdefault(t.name, t)
    by_name[root.name] = root
    out, seen = [], set()

    def visit(t, path):
        if t.name in seen:
            return
        if t.name in path:
            raise TypesEventError(f"type {t.name} nests itself ({' -> '.join(path + (t.name,))})")
        try:
            parsed = parse_struct(t.source)
        except TypesEventError as error:
            raise TypesEventError(f"{t.name}: {error}") from None
        if parsed.full_name != t.name:
            raise TypesEventError(f"{t.name}: its source defines {parsed.full_name}")
        for typename, _, _ in parsed.members:
            if typename in PRIMITIVES:
                continue
            child = parsed.member_type(typename)
            if child not in by_name:
                raise TypesEventError(f"{t.name} nests {child}, which the log does not describe")
            visit(by_name[child], path + (t.name,))
        seen.add(t.name)
        out.append((t, parsed))

    visit(root, ())
    return out


def _digest(closure):
    text = json.dumps([CACHE_FORMAT, _lcm_version()] + [[t.name, t.fingerprint.hex(), parsed.text()]
                                                        for t, parsed in closure])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _files_of(folder):
    """{relative path: sha256} of the generated Python files under `folder`."""
    out = {}
    for path in sorted(folder.rglob("*.py")):
        out[path.relative_to(folder).as_posix()] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def _valid(folder, digest, closure):
    """Whether a cache folder holds what this module generated for `closure` (its manifest
    names the same digest and types, and every file has the hash written there)."""
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
        return (manifest.get("format") == CACHE_FORMAT and manifest.get("digest") == digest
                and manifest.get("types") == [[t.name, t.fingerprint.hex()] for t, _ in closure]
                and manifest.get("files") and manifest["files"] == _files_of(folder))
    except (OSError, ValueError, AttributeError, TypeError):
        return False


def _run_lcm_gen(sources, out, prefix):
    """lcm-gen --python of the .lcm files `sources` into `out` under the package prefix."""
    from workcell.lcm_tools import ToolError, lcm_executable
    try:
        lcm_gen = lcm_executable("lcm-gen")
    except ToolError as error:
        raise TypesEventError(f"cannot generate a log's types: {error}") from None
    try:
        done = subprocess.run([lcm_gen, "--python", "--ppath", str(out), "--package-prefix", prefix,
                               *map(str, sources)], capture_output=True, text=True, timeout=LCM_GEN_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as error:
        raise TypesEventError(f"lcm-gen did not run: {error}") from None
    return done.returncode, (done.stderr or done.stdout).strip()


def _generate(root, closure, digest, prefix):
    """Generate `closure` into a fresh folder beside the cache's `root` and rename it into place
    (so that a reader never sees half of it and two processes may fill the cache at once)."""
    parent = root.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(dir=parent, prefix=f".{root.name}.", suffix=".tmp"))
    except OSError as error:
        raise TypesEventError(f"cannot write the cache of generated log types {parent}: {error.strerror} "
                              f"(set {CACHE_ENV} to a writable folder)") from None
    try:
        sources = []
        for t, parsed in closure:
            source = work / "lcm" / f"{parsed.name}-{len(sources)}.lcm"
            source.parent.mkdir(exist_ok=True)
            source.write_text(parsed.text())
            sources.append(source)
        status, output = _run_lcm_gen(sources, work / "py", prefix)
        if status != 0:
            raise TypesEventError(f"lcm-gen refuses the log's definition of {closure[-1][0].name}: "
                                  + " ".join(output.split())[:400])
        manifest = {"format": CACHE_FORMAT, "digest": digest,
                    "types": [[t.name, t.fingerprint.hex()] for t, _ in closure],
                    "files": _files_of(work / "py")}
        (work / "py" / MANIFEST).write_text(json.dumps(manifest, indent=1))
        for attempt in range(3):
            try:
                os.rename(work / "py", root)
                return
            except OSError:
                if _valid(root, digest, closure):     # another process was first
                    return
                trash = parent / f".{root.name}.{secrets.token_hex(4)}.trash"
                try:
                    os.rename(root, trash)            # a corrupt folder: out of the way, then gone
                except OSError:
                    pass
                shutil.rmtree(trash, ignore_errors=True)
        raise TypesEventError(f"cannot place the generated classes of {closure[-1][0].name} in {root}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _import(root, prefix, closure):
    """{full name: class} of a generated folder, imported from its files: the private package is
    registered by its path, so nothing on sys.path and no module of the build is involved."""
    init = root / prefix / "__init__.py"
    spec = importlib.util.spec_from_file_location(prefix, init, submodule_search_locations=[str(root / prefix)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[prefix] = module
    try:
        spec.loader.exec_module(module)
        classes = {}
        for t, parsed in closure:
            generated = importlib.import_module(f"{prefix}.{t.name}")
            classes[t.name] = getattr(generated, parsed.name)
        return classes
    except Exception as error:
        for name in [n for n in sys.modules if n == prefix or n.startswith(prefix + ".")]:
            del sys.modules[name]
        raise TypesEventError(f"the classes generated for {closure[-1][0].name} do not import "
                              f"({type(error).__name__}: {error})") from None


def _classes_of(types, fingerprint):
    """The generated class of `types[fingerprint]` (its closure generated and imported once per
    process, from the cache when it is there and intact); TypesEventError naming the type."""
    closure = _closure_of(types, fingerprint)
    digest = _digest(closure)
    with _lock:
        classes = _loaded.get(digest)
        if classes is None:
            prefix = PRIVATE_PREFIX + digest
            root = cache_dir() / f"{fingerprint.hex()}-{digest}"
            if not _valid(root, digest, closure):
                _generate(root, closure, digest, prefix)
            classes = _import(root, prefix, closure)
            for t, _ in closure:                       # every class must be what the log says
                got = classes[t.name]._get_packed_fingerprint()
                if got != t.fingerprint:
                    for name in [n for n in sys.modules if n == prefix or n.startswith(prefix + ".")]:
                        del sys.modules[name]
                    raise TypesEventError(
                        f"{t.name}: the log claims fingerprint {t.fingerprint.hex()}, but its source "
                        f"generates {got.hex()} (the definition does not match the messages it describes)")
            _loaded[digest] = classes
    return classes[types[fingerprint].name]


def classes_for(types, fingerprints=None, errors=None):
    """{fingerprint: generated class} of `types` ({fingerprint: LogType}, e.g. a log's), or of
    those `fingerprints` among them: lcm-gen's Python classes made from the types' own text.

    Each type is generated with the types it nests (found by name among `types`) into the cache
    (cache_dir(), a folder per fingerprint and definition, checked against its manifest before
    use and regenerated when damaged) and imported under a private package, so two versions of
    `workcell.pose_t` coexist. A type whose source does not parse, nests an undescribed type, is
    refused by lcm-gen or generates another fingerprint than it claims raises TypesEventError
    naming it, or with `errors` (a dict) is left out and its message put in errors[fingerprint]."""
    out = {}
    for fingerprint in (types if fingerprints is None else fingerprints):
        try:
            if fingerprint not in types:
                raise TypesEventError(f"fingerprint {bytes(fingerprint).hex()} is not among the types given")
            out[fingerprint] = _classes_of(types, fingerprint)
        except TypesEventError as error:
            if errors is None:
                raise
            errors[fingerprint] = str(error)
    return out


def forget_loaded():
    """Forget this process's imports of generated classes (the next classes_for reads the cache
    again): for tests of the cache."""
    with _lock:
        for digest in list(_loaded):
            prefix = PRIVATE_PREFIX + digest
            for name in [n for n in sys.modules if n == prefix or n.startswith(prefix + ".")]:
                del sys.modules[name]
        _loaded.clear()
    _nested_class_cached.cache_clear()


@functools.lru_cache(maxsize=None)
def _nested_class_cached(typename):
    if typename.startswith(PRIVATE_PREFIX):
        module = sys.modules.get(typename)
        return getattr(module, typename.rsplit(".", 1)[-1], None) if module else None
    from workcell import lcmtypes
    return lcmtypes.TYPES.get(typename.rsplit(".", 1)[-1])


def nested_class(typename):
    """The class a generated type's __typenames__ entry names: a log's own
    ('_wclog_<digest>.workcell.pose_t') or the build's ('workcell.pose_t'); None for a primitive."""
    if typename in PRIMITIVES:
        return None
    return _nested_class_cached(typename)


class _ExactReader(io.BytesIO):
    """A packet buffer whose read(n) refuses to return fewer than n bytes."""

    def read(self, size=-1):
        chunk = super().read(size)
        if size is not None and size >= 0 and len(chunk) != size:
            raise ValueError("packet ends early")
        return chunk


def decode_message(data, cls):
    """One encoded message decoded as `cls` (a generated class, the build's or a log's), refusing
    anything but a complete, exact packet of that type (as workcell.lcmtypes.decode does for the
    build's): ValueError for another fingerprint, a cut packet or trailing bytes."""
    data = bytes(data)
    if data[:8] != cls._get_packed_fingerprint():
        raise ValueError("expected %s (fingerprint %s), got fingerprint %s"
                         % (cls.__name__, cls._get_packed_fingerprint().hex(), data[:8].hex()))
    buf = _ExactReader(data)
    buf.seek(8)
    try:
        msg = cls._decode_one(buf)
    except (ValueError, struct.error) as error:
        raise ValueError("truncated or corrupt %s packet of %d bytes: %s" % (cls.__name__, len(data), error)) from None
    if buf.tell() != len(data):
        raise ValueError("%d bytes after the end of a %s packet" % (len(data) - buf.tell(), cls.__name__))
    return msg


# ---- a jar of a log's own types, for lcm-spy ------------------------------------------------------

JAVA_TIMEOUT_S = 300
# The types event's own types: frozen, always in the jar, so lcm-spy shows WORKCELL_LOG_TYPES too.
FROZEN_TYPES = ("log_type_t", "log_types_t")


def _java_tool(name):
    found = shutil.which(name)
    if not found:
        raise TypesEventError(f"{name} not found: a jar of a log's types needs a Java compiler "
                              "(sudo apt-get install default-jdk)")
    return found


def jar_for(types, errors=None):
    """The path of a jar of lcm-gen's Java classes of `types` ({fingerprint: LogType}, a log's), for
    lcm-spy and lcm-logplayer-gui: cached by the definitions (cache_dir()/java/<digest>.jar, written
    atomically, its hash checked before use). Only types whose Python classes classes_for() makes
    and checks are in it (their text is the one the jar is made from); one definition per name,
    the first. The others are left out and named in `errors` ({fingerprint: why}) if given;
    TypesEventError when lcm-gen, javac or jar fail."""
    errors = {} if errors is None else errors
    classes_for(types, errors=errors)
    chosen = {}
    for fingerprint, t in types.items():
        if fingerprint in errors:
            continue
        if t.name in chosen:
            errors[fingerprint] = (f"a second definition of {t.name} (the jar holds the first, "
                                   f"{chosen[t.name][0].hex()})")
            continue
        chosen[t.name] = (fingerprint, parse_struct(t.source))
    for short in FROZEN_TYPES:
        chosen.setdefault(f"{PACKAGE}.{short}", (None, parse_struct((LCMTYPES_DIR / f"{short}.lcm").read_text())))
    listing = sorted((name, fp.hex() if fp else "", parsed.text()) for name, (fp, parsed) in chosen.items())
    digest = hashlib.sha256(json.dumps([CACHE_FORMAT, "java", _lcm_version()] + listing).encode()).hexdigest()[:20]
    folder = cache_dir() / "java"
    jar = folder / f"{digest}.jar"
    check = folder / f"{digest}.jar.sha256"
    try:
        if check.read_text().strip() == hashlib.sha256(jar.read_bytes()).hexdigest():
            return jar
    except OSError:
        pass
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise TypesEventError(f"cannot write the cache of generated log types {folder}: {error.strerror} "
                              f"(set {CACHE_ENV} to a writable folder)") from None
    from workcell.lcm_tools import ToolError, lcm_executable, lcm_java_dir
    try:
        lcm_gen, lcm_jar = lcm_executable("lcm-gen"), lcm_java_dir() / "lcm.jar"
    except ToolError as error:
        raise TypesEventError(f"cannot make a jar of a log's types: {error}") from None
    javac, jar_tool = _java_tool("javac"), _java_tool("jar")
    work = Path(tempfile.mkdtemp(dir=folder, prefix=f".{digest}.", suffix=".tmp"))
    try:
        sources = []
        for i, (name, (_, parsed)) in enumerate(sorted(chosen.items())):
            source = work / "lcm" / f"{parsed.name}-{i}.lcm"
            source.parent.mkdir(exist_ok=True)
            source.write_text(parsed.text())
            sources.append(str(source))

        def run(command, what):
            try:
                done = subprocess.run(command, capture_output=True, text=True, timeout=JAVA_TIMEOUT_S)
            except (OSError, subprocess.TimeoutExpired) as error:
                raise TypesEventError(f"{what} did not run: {error}") from None
            if done.returncode != 0:
                raise TypesEventError(f"{what} failed on the log's types: "
                                      + " ".join((done.stderr or done.stdout).split())[:400])

        run([lcm_gen, "--java", "--jpath", str(work / "java"), *sources], "lcm-gen --java")
        java_files = [str(p) for p in sorted((work / "java").rglob("*.java"))]
        run([javac, "-nowarn", "-encoding", "UTF-8", "-cp", str(lcm_jar), "-d", str(work / "classes"), *java_files],
            "javac")
        run([jar_tool, "cf", str(work / "types.jar"), "-C", str(work / "classes"), "."], "jar")
        os.replace(work / "types.jar", jar)
        write_text = hashlib.sha256(jar.read_bytes()).hexdigest()
        tmp = work / "sha256"
        tmp.write_text(write_text + "\n")
        os.replace(tmp, check)
        return jar
    finally:
        shutil.rmtree(work, ignore_errors=True)
