"""workcell.logexport.mcap: an LCM log as an MCAP file with two layers, and the log back from it
byte for byte (docs/tools.md, "Logs in Foxglove").

The raw layer is the log itself: one MCAP channel per LCM channel and type, topic = the LCM
channel's name, message_encoding "lcm", a schema named `workcell.<type>` (encoding "lcm") holding
the type's .lcm text and the texts of the types it nests (the log's own definitions when it carries
them, else this build's), the message bytes exactly as logged. Channel metadata: `lcm_fingerprint`
(hex), `lcm_type`, `types_from` (log or build); a channel whose messages have no known type has
schema id 0 and `lcm_type` "unknown". Times: log_time = the event's time (µs → ns), publish_time =
the message's own leading `utime` when its type has one. Everything else lcm-logger framed is kept
too, so that `import_mcap` rebuilds the file: the event number is each message's `sequence`, the
types events are messages of their own channel (WORKCELL_LOG_TYPES), a channel name that is not
UTF-8 is in `lcm_channel_hex`, and the metadata record `workcell.lcm_log` at the end holds the
event count, the CRC-32 of the log's bytes and any event number or time that does not fit MCAP's
fields (a negative one, say).

The viewable layer is derived from the raw one (export again to regenerate it) and lives under
VIEW_PREFIX: `/view/<CHANNEL>` as JSON with a JSON schema generated from the type (no lists in
lists, bytes as base64; _jsonschema), or for the big types as Foxglove's own schemas: point
clouds as foxglove.PointCloud, camera images as RawImage/CompressedImage; beside them
`/view/<CHANNEL>/scene` (foxglove.SceneUpdate: obstacles, the planned TCP path, the F/T arrows),
`/view/<CHANNEL>/frames` (foxglove.FrameTransforms: the robot's frames from CONTROLLER_STATUS by
the core's forward kinematics, the calibrated frames of FRAMES) and `/view/robot/capsules` (the
collision capsules, locked to the links). It is decimated per topic (VIEW_RATES_HZ), so the file
stays smaller than the log; the raw layer has every message.

    export_mcap(log, out, viewable=True) -> summary     the MCAP file, written atomically
    import_mcap(mcap, out) -> summary                   the LCM log back; refuses to overwrite

Both read untrusted files: a damaged LCM log is exported up to the damage (the summary names its
byte offset); an MCAP file cut short (no summary section, a record cut in the middle) is imported
up to the cut and the error says where it stopped and what was missing; a file that is not an
export of an LCM log is refused naming what it lacks.
"""
from __future__ import annotations

import array
import contextlib
import json
import mmap
import os
import re
import struct
import time
import warnings
import zlib
from pathlib import Path

from workcell import logtypes
from workcell.files import atomic_path
from workcell.lcm_tools import ToolError
from workcell.logfile import (EventReader, LogCorruptWarning, LogDecoder, LogError, LogTruncatedWarning,
                              LogTypesWarning, SYNC_WORD)

RAW_ENCODING = "lcm"               # message and schema encoding of the raw layer
VIEW_PREFIX = "/view/"
EXPORT_METADATA = "workcell.lcm_export"
LOG_METADATA = "workcell.lcm_log"
FORMAT = "1"
PROFILE = "workcell-lcm"
CHUNK_SIZE = 4 << 20               # bytes of messages per zstd chunk (indexed: a viewer seeks by chunk)
ZSTD_LEVEL = 1                     # the chunks' zstd level (_Zstd says why not the library's 3)
# Highest rate of a viewable topic, by kind [Hz]: JSON copies, big things (clouds, images),
# FrameTransforms and the wrench arrows.
VIEW_RATES_HZ = {"json": 100.0, "big": 10.0, "frames": 50.0, "arrows": 50.0, "scene": 100.0}
MAX_JSON_BYTES = 256 * 1024        # a message bigger than this gets no JSON copy
BIG_TYPES = frozenset({"workcell.point_cloud_t", "workcell.object_cloud_list_t", "workcell.image_t",
                       "workcell.depth_image_t"})
NO_VIEW_TYPES = frozenset({"workcell.log_types_t"})   # the types events: nothing to look at

_HEADER = struct.Struct(">Iqqii")
_U32, _U64 = 1 << 32, 1 << 64
_COMMENT = re.compile(r"//[^\n]*|/\*.*?\*/", re.S)
_FIRST_MEMBER = re.compile(r"\bstruct\s+\w+\s*\{\s*(?:const\s[^;]*;\s*)*([\w.]+)\s+(\w+)\s*;")


class McapError(ToolError):
    """An export or import that could not be done (whole); the message says what was wrong and
    what was written anyway."""


# ---- types: the log's own, else the build's ---------------------------------------------------

class _Types:
    """Fingerprint -> LogType and generated class, by workcell.logfile.LogDecoder: the log's own
    types (its types events), else the build's; the decoder's notes say where it fell back."""

    def __init__(self, path):
        self.decoder = LogDecoder(path)
        self.log = self.decoder.types          # the types events are read once, up front
        self.build = logtypes.build_types()

    @property
    def notes(self):
        return list(self.decoder.notes)

    def type(self, fingerprint):
        return self.decoder.type(fingerprint)

    def from_log(self, fingerprint):
        """Whether the log's own types events describe `fingerprint`."""
        return fingerprint in self.log

    def cls(self, fingerprint):
        return self.decoder.cls(fingerprint)

    @staticmethod
    def cls_by_name(name):
        """The class a generated class's __typenames__ entry names (a log's own, e.g.
        '_wclog_<digest>.workcell.pose_t', or the build's), or None."""
        return logtypes.nested_class(name)

    def schema_text(self, t):
        """The .lcm text of `t`, then those of the types it nests, from where `t` came from (the
        log, else the build)."""
        first, second = (self.build, self.log) if t.fingerprint in self.log else (self.log, self.build)
        by_name = {x.name: x for x in list(first.values()) + list(second.values())}
        by_name[t.name] = t
        try:
            parts = [t] + [x for x in logtypes.closure(by_name, t.name) if x.name != t.name]
        except (KeyError, logtypes.TypesEventError):
            parts = [t]
        return "\n".join(p.source.rstrip("\n") + "\n" for p in parts)


def _leading_utime(source):
    """Whether an .lcm struct's first member is `int64_t utime`."""
    m = _FIRST_MEMBER.search(_COMMENT.sub("", source))
    return bool(m and m.group(1) == "int64_t" and m.group(2) == "utime")


# ---- export ------------------------------------------------------------------------------------

class _Zstd:
    """What mcap.writer calls `zstandard` while an export writes: the same module, but compress()
    at ZSTD_LEVEL. The Writer compresses each chunk with `zstandard.compress(data)` at the
    library's default level 3, which alone takes half the time of an export's pass; level 1
    compresses a Kinect cloud about twice as fast for a file 1.3x the size (bench log-export)."""

    def __init__(self, module, level):
        self._module, self._compressor = module, module.ZstdCompressor(level=level)

    def compress(self, data):
        return self._compressor.compress(data)

    def __getattr__(self, name):
        return getattr(self._module, name)


@contextlib.contextmanager
def _zstd_level(level):
    """mcap.writer's chunks compressed at `level` inside the block (nothing changes when the
    pinned mcap no longer looks its compressor up as mcap.writer.zstandard)."""
    import mcap.writer as module
    original = getattr(module, "zstandard", None)
    if original is None or level is None:
        yield
        return
    module.zstandard = _Zstd(original, level)
    try:
        yield
    finally:
        module.zstandard = original


def _writer(stream):
    from mcap.writer import CompressionType, Writer
    return Writer(stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)


class _Raw:
    """The raw layer's channels and schemas, registered as they are first met."""

    def __init__(self, writer, types):
        self.writer, self.types = writer, types
        self.by_channel = {}     # (raw name, fingerprint or None) -> (channel id, utime flag)
        self.schemas = {}        # fingerprint -> schema id
        self.topics = {}         # channel id -> (topic, LogType or None)

    def channel(self, name, raw_name, data):
        fingerprint = bytes(data[:8])
        t = self.types.type(fingerprint) if len(fingerprint) == 8 else None
        key = (raw_name, fingerprint if t is not None else None)
        found = self.by_channel.get(key)
        if found is None:
            metadata = {"lcm_channel": name}
            if raw_name != name.encode("utf-8"):
                metadata["lcm_channel_hex"] = raw_name.hex()
            if t is None:
                schema_id = 0
                metadata.update(lcm_type="unknown", lcm_fingerprint="",
                                note="messages of no type known to the log or this build; bytes as logged")
            else:
                schema_id = self.schemas.get(fingerprint)
                if schema_id is None:
                    schema_id = self.schemas[fingerprint] = self.writer.register_schema(
                        t.name, RAW_ENCODING, self.types.schema_text(t).encode("utf-8"))
                metadata.update(lcm_type=t.name, lcm_fingerprint=fingerprint.hex(),
                                types_from="log" if self.types.from_log(fingerprint) else "build")
            channel_id = self.writer.register_channel(name, RAW_ENCODING, schema_id, metadata)
            found = self.by_channel[key] = (channel_id, t is not None and _leading_utime(t.source))
            self.topics[channel_id] = (name, t)
        return found


def export_mcap(log, out, viewable=True, *, view_rates=None):
    """Write `log` (an lcm-logger file) as the MCAP file `out` (replaced atomically) with the raw
    layer and, unless `viewable` is False, the viewable one; returns a few lines of summary. A
    damaged log is exported up to its damage (named in the summary); McapError for a log that
    cannot be read at all."""
    log, out = Path(log), Path(out)
    if out.exists() and log.exists() and os.path.samefile(log, out):
        raise McapError(f"{out} is the log itself; give the MCAP file another name")
    started = time.perf_counter()
    try:
        reader = EventReader(log)
    except LogError as error:
        raise McapError(str(error)) from None
    rates = dict(VIEW_RATES_HZ, **(view_rates or {}))
    with reader, atomic_path(out) as tmp, open(tmp, "wb") as stream, _zstd_level(ZSTD_LEVEL), \
            warnings.catch_warnings():
        # the damage and the decoder's notes go into the summary, once, rather than as warnings
        for category in (LogTruncatedWarning, LogCorruptWarning, LogTypesWarning):
            warnings.simplefilter("ignore", category)
        types = _Types(log)
        writer = _writer(stream)
        writer.start(profile=PROFILE, library="workcell.logexport.mcap (mcap-python)")
        writer.add_metadata(EXPORT_METADATA, {
            "format": FORMAT, "source": log.name, "raw_encoding": RAW_ENCODING,
            "view_prefix": VIEW_PREFIX if viewable else "", "view_rates_hz": json.dumps(rates)})
        raw = _Raw(writer, types)
        view = None
        if viewable:
            from workcell.logexport._view import ViewLayer
            view = ViewLayer(writer, types, VIEW_PREFIX, rates)
        stats = _export_events(reader, writer, raw, types, view, log)
        metadata = {"events": str(stats["events"]), "bytes": str(stats["bytes"]),
                    "crc32": "%08x" % stats["crc"], "source_size": str(reader.size),
                    "complete": "false" if reader.damage else "true",
                    "damage": "" if reader.damage is None else "byte %d: %s" % reader.damage,
                    "sequence_exceptions": json.dumps(stats["sequence_exceptions"]),
                    "log_time_exceptions": json.dumps(stats["log_time_exceptions"])}
        writer.add_metadata(LOG_METADATA, metadata)
        writer.finish()
        stream.flush()
    seconds = time.perf_counter() - started
    size = out.stat().st_size
    lines = ["%s: %d events of %s (%.1f MB) in %.1f s, %.0f MB/s; %.1f MB, %.2f of the log"
             % (out, stats["events"], log, stats["bytes"] / 1e6, seconds, stats["bytes"] / 1e6 / max(seconds, 1e-9),
                size / 1e6, size / max(reader.size, 1)),
             "  raw layer: %d channels, %d schemas (%s), message encoding lcm"
             % (len(raw.topics), len(raw.schemas), _types_source(types, raw))]
    if view is not None:
        lines.append("  viewable layer: %s" % view.summary())
        lines += ["  " + note for note in view.notes()]
    lines += ["  " + note for note in types.notes]
    if reader.damage is not None:
        lines.append("  the log is damaged at byte %d (%s): exported the %d events before it"
                     % (reader.damage[0], reader.damage[1], stats["events"]))
    return "\n".join(lines)


def _types_source(types, raw):
    # the types events' own type is the build's by design (its layout is frozen): not counted
    sources = {"log" if types.from_log(fp) else "build" for fp in raw.schemas if fp != logtypes.TYPES_FINGERPRINT}
    unknown = sum(1 for _, t in raw.topics.values() if t is None)
    text = {"log": "the log's own types", "build": "this build's types"}
    out = " and ".join(text[s] for s in sorted(sources)) or "no known types"
    return out + (", %d channels of unknown type" % unknown if unknown else "")


def _export_events(reader, writer, raw, types, view, log):
    """The pass over the log: every event into the raw layer (and the viewable one)."""
    add = writer.add_message
    channel_of = raw.channel
    by_name = {}                  # (channel, fingerprint) -> (channel id, utime flag, header + name bytes)
    sequence_exceptions, log_time_exceptions = {}, {}
    crc = index = total = 0
    header = _HEADER
    with open(log, "rb") as f:
        buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if reader.size else b""
        view_buf = memoryview(buf)
        try:
            for ev in reader.events(resync=False):
                data, name = ev.data, ev.channel
                key = (name, data[:8])
                found = by_name.get(key)
                if found is None:
                    start = ev.offset + header.size
                    channel_len = header.unpack_from(buf, ev.offset)[3]
                    raw_name = bytes(buf[start:start + channel_len])
                    found = channel_of(name, raw_name, data) + (header.size + channel_len,)
                    # a name that was not UTF-8 reads with U+FFFD; it is looked up by its bytes
                    if "\ufffd" not in name:
                        by_name[key] = found
                channel_id, has_utime, head_size = found
                log_time = ev.utime * 1000
                if not 0 <= log_time < _U64:
                    log_time_exceptions[index] = ev.utime
                    log_time = 0
                sequence = ev.eventnum
                if not 0 <= sequence < _U32:
                    sequence_exceptions[index] = sequence
                    sequence = 0
                publish = log_time
                if has_utime and len(data) >= 16:
                    utime = int.from_bytes(data[8:16], "big", signed=True) * 1000
                    if 0 <= utime < _U64:
                        publish = utime
                add(channel_id, log_time, data, publish, sequence)
                event_end = ev.offset + head_size + len(data)
                crc = zlib.crc32(view_buf[ev.offset:event_end], crc)
                total += event_end - ev.offset
                if view is not None:
                    view.add(name, data, log_time, channel_id, raw)
                index += 1
        finally:
            view_buf.release()
            if isinstance(buf, mmap.mmap):
                buf.close()
    return {"events": index, "bytes": total, "crc": crc, "sequence_exceptions": sequence_exceptions,
            "log_time_exceptions": log_time_exceptions}


# ---- import ------------------------------------------------------------------------------------

def import_mcap(mcap, out):
    """Write the LCM log the raw layer of `mcap` holds to `out` (never replaced: McapError when
    it exists); returns a summary that says whether it is byte-identical to the exported log.
    An MCAP file cut short: the events read before the cut are written, then McapError says where
    it stopped and what was missing. A file that is no export of an LCM log: McapError, nothing
    written."""
    mcap, out = Path(mcap), Path(out)
    if not mcap.is_file():
        raise McapError(f"no such MCAP file: {mcap}")
    if out.exists():
        raise McapError(f"{out} exists; give a new name (an import never overwrites a log)")
    from mcap.records import Channel, Chunk, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader, breakup_chunk

    size = mcap.stat().st_size
    channels, raw_channels, names = {}, {}, {}
    log_meta = None
    offsets = array.array("q")
    problem = None            # (byte offset, what was wrong)
    events = written = crc = 0
    seen_footer = False
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        with open(mcap, "rb") as f, open(tmp, "wb") as sink:
            write = sink.write

            def take(record):
                nonlocal events, written, crc, log_meta
                if isinstance(record, Channel):
                    channels[record.id] = record
                    if record.message_encoding == RAW_ENCODING:
                        raw_channels[record.id] = record
                        hexname = record.metadata.get("lcm_channel_hex")
                        try:
                            names[record.id] = bytes.fromhex(hexname) if hexname else record.topic.encode("utf-8")
                        except ValueError:
                            raise McapError(f"channel {record.id} ({record.topic}): lcm_channel_hex is not "
                                            f"hex") from None
                elif isinstance(record, Message):
                    name = names.get(record.channel_id)
                    if name is None:
                        if record.channel_id not in channels:
                            raise McapError(f"a message on channel {record.channel_id}, which no Channel record "
                                            f"defined before it")
                        return            # the viewable layer
                    head = _HEADER.pack(SYNC_WORD, record.sequence, record.log_time // 1000, len(name),
                                        len(record.data))
                    offsets.append(written)
                    for part in (head, name, record.data):
                        write(part)
                        crc = zlib.crc32(part, crc)
                    written += len(head) + len(name) + len(record.data)
                    events += 1
                elif isinstance(record, Metadata) and record.name == LOG_METADATA:
                    log_meta = dict(record.metadata)

            # read in file order (the log's order), chunk by chunk: no summary section needed
            records = StreamReader(f, emit_chunks=True, record_size_limit=size).records
            position = 0          # where the last whole record ended
            try:
                for record in records:
                    if isinstance(record, Chunk):
                        for inner in breakup_chunk(record, validate_crc=True):
                            take(inner)
                    elif isinstance(record, Footer):
                        seen_footer = True
                    else:
                        take(record)
                    position = f.tell()
            except McapError:
                raise
            except Exception as error:   # the reader's own errors, zstd's, struct's: a cut or damage
                problem = (position, _reader_problem(error, position, size))
            if problem is None and not seen_footer:
                problem = (position, "no footer")
            if not raw_channels:
                if problem is not None and position <= 8:
                    raise McapError(f"{mcap} is not an MCAP file ({problem[1]})")
                if problem is not None and not channels:
                    raise McapError(f"{mcap} is cut or damaged at byte {problem[0]} of {size}: {problem[1]}; "
                                    f"no channel was read before it, nothing to import")
                what = ", ".join(sorted({c.message_encoding or "none" for c in channels.values()})) or "none"
                detail = f"; {problem[1]} at byte {problem[0]}" if problem else ""
                raise McapError(f"{mcap} holds no lcm-encoded channels (its message encodings: {what}{detail}): "
                                f"it is not an export of an LCM log (tools/workcell log export --mcap)")
            sink.flush()
            patched = _patch(sink, offsets, log_meta)
        if patched:
            crc = _file_crc(tmp)
        try:
            os.link(tmp, out)      # fails rather than replace a log that appeared meanwhile
        except FileExistsError:
            raise McapError(f"{out} exists; give a new name (an import never overwrites a log)") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return _import_summary(mcap, out, events, written, crc, log_meta, problem, size)


def _reader_problem(error, position, size):
    """What the mcap reader's `error` after byte `position` means, in words."""
    name = type(error).__name__
    if position == 0 and size < 8:
        return f"it has {size} bytes, fewer than the MCAP magic's 8"
    if name == "EndOfFile" or isinstance(error, EOFError):
        return f"the file ends inside the record after byte {max(position, 8)} ({size} bytes in all)"
    if name == "InvalidMagic":
        return "it does not start with the MCAP magic" if position <= 8 else f"no MCAP magic at byte {position}"
    if name == "RecordLengthLimitExceeded":
        return (f"the record at byte {max(position, 8)} claims more bytes than the file has after it "
                f"({size} bytes in all): the file is cut")
    if name == "CRCValidationError":
        return f"a chunk after byte {max(position, 8)} fails its CRC ({error})"
    return f"the record after byte {max(position, 8)} cannot be read ({name}: {error})"


def _patch(sink, offsets, log_meta):
    """Put the event numbers and times that did not fit MCAP's fields back (workcell.lcm_log);
    returns whether anything was patched."""
    if not log_meta:
        return False
    patched = False
    for field, at, fmt in (("sequence_exceptions", 4, ">q"), ("log_time_exceptions", 12, ">q")):
        try:
            exceptions = json.loads(log_meta.get(field) or "{}")
        except ValueError:
            raise McapError(f"the {LOG_METADATA} metadata's {field} is not JSON")
        for index, value in exceptions.items():
            i = int(index)
            if 0 <= i < len(offsets):
                sink.seek(offsets[i] + at)
                sink.write(struct.pack(fmt, int(value)))
                patched = True
    sink.flush()
    return patched


def _file_crc(path):
    crc = 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            crc = zlib.crc32(chunk, crc)
    return crc


def _import_summary(mcap, out, events, written, crc, log_meta, problem, size):
    """The import's summary; McapError (the log written all the same) when the file was cut
    before the export's closing record, or when what was read differs from what was exported."""
    lines = [f"{out}: {events} events, {written} bytes, from the raw layer of {mcap}"]
    same = None
    if log_meta is not None:
        try:
            expected = int(log_meta.get("events", "")), int(log_meta.get("bytes", "")), log_meta.get("crc32")
        except ValueError:
            expected = None
        same = (events, written, "%08x" % crc) == expected
        lines.append("  byte-identical to the exported log (%d events, CRC-32 %08x)" % (events, crc) if same else
                     "  NOT identical to the exported log: %d events, %d bytes, CRC-32 %08x here; its %s record "
                     "says %s" % (events, written, crc, LOG_METADATA, expected or "nothing readable"))
        if log_meta.get("damage"):
            lines.append("  the exported log was damaged (%s): these are the events before the damage"
                         % log_meta["damage"])
    if problem is not None:
        where = "%s is cut or damaged at byte %d of %d: %s" % (mcap, problem[0], size, problem[1])
        if same:                 # only the summary section (the index) is missing: nothing lost
            lines.append(f"  note: {where}, after the whole data section: every event was read")
            return "\n".join(lines)
        raise McapError("%s%s; wrote the %d events read before it (%d bytes of log) to %s"
                        % (where, "" if log_meta is not None else " (no summary section, no workcell.lcm_log "
                           "record: the log's end is not known)", events, written, out))
    if same is False:
        raise McapError("\n".join(lines))
    return "\n".join(lines)
