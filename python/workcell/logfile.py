"""workcell.logfile: read lcm-logger files offline, without the network.

One place for turning a log into arrays: it reads LCM's event-log framing itself, because
`lcm.EventLog` stops silently on a cut last event, so a log cut short by a killed logger would
look complete; here a cut tail is reported (`LogChannel.truncated`, `LogTruncatedWarning`).
Details: docs/python_nodes.md, "Reading logs".

    ch = read_channel("logs/run.lcm", "CONTROLLER_STATUS")   # type found from the fingerprint
    ch.times                     # s since the first event of the log (numpy)
    ch.field("joint_position")   # (N, 6) array; dotted paths and indices: "tcp_pose.position[2]"
    ch.to_csv("out.csv", ["joint_position", "tcp_pose.position"])

    with LogIndex("logs/run.lcm") as index:       # times and byte offsets only, data on demand
        index.message("CONTROLLER_STATUS", index.latest("CONTROLLER_STATUS", 12.5))

Each message is decoded with the definition the log carries of its type (its types events,
workcell.logtypes; `LogDecoder`), not with this build's: an old log still decodes after a field
was added. A log without types events is decoded with this build's types, and says so once
(LogTypesWarning); a fingerprint described neither by the log nor by the build is an error
naming the channel, the fingerprint and the event.

`python -m workcell.logfile LOG` prints the summary; with `--channel C --csv OUT` it writes CSV.
"""
import argparse
import array
import collections
import contextlib
import csv
import dataclasses
import mmap
import os
import re
import struct
import sys
import time
import warnings

import numpy as np

from workcell import logtypes
from workcell.bus import message_types
from workcell.files import atomic_path
from workcell.logtypes import TYPES_CHANNEL

SYNC_WORD = 0xEDA1DA01
SYNC_BYTES = struct.pack(">I", SYNC_WORD)
# sync word, event number, timestamp [µs], channel length, data length
_HEADER = struct.Struct(">Iqqii")
# LCM allows 63 characters; anything much longer is a corrupt header, not a channel name.
MAX_CHANNEL_LENGTH = 1024
# Undecodable events whose reasons are kept (the count is always complete).
MAX_REASONS = 5

_PRIMITIVE_TYPES = {"int8_t", "int16_t", "int32_t", "int64_t", "float", "double", "boolean",
                    "byte", "string"}


class LogError(Exception):
    """The log, the channel or the field asked for is not there or cannot be read."""


class LogTruncatedWarning(UserWarning):
    """The log ends inside an event (the complete events before it were read)."""


class LogCorruptWarning(UserWarning):
    """Bytes between events were not a valid event and were skipped."""


class LogTypesWarning(UserWarning):
    """A note on how a log's messages were decoded when not by the log's own types (it carries
    none, a types event does not parse, a type's definition was refused); said once per reading."""


def _require_lcmtypes():
    """workcell.lcmtypes, or a LogError saying how to build it (--help answers before a build)."""
    return message_types(LogError)


# ---- the event-log framing ---------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class LogEvent:
    eventnum: int
    utime: int  # the logger's receive time, µs
    channel: str
    data: bytes
    offset: int  # byte offset of the event's header in the file


class EventReader:
    """One pass over an lcm-logger file. Use as a context manager; iterate with `events()`.

    After the pass: `truncated_offset` (None, or where the cut last event starts),
    `skipped_bytes` (garbage between events), `damage` (the first of either: its byte offset and
    what was wrong, or None), `channel_counts`, `first_utime`, `last_utime`.
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        if not os.path.exists(self.path):
            raise LogError("no such log file: %s" % self.path)
        if os.path.isdir(self.path):
            raise LogError("%s is a folder, not an lcm-logger file" % self.path)
        try:
            self._file = open(self.path, "rb")
        except OSError as error:
            raise LogError("cannot read the log %s: %s" % (self.path, error.strerror)) from None
        self.size = os.fstat(self._file.fileno()).st_size
        self._buf = (mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
                     if self.size else b"")
        if self.size and self._buf[:4] != SYNC_BYTES:
            self.close()
            raise LogError("%s is not an lcm-logger file (it does not start with the sync word "
                           "0x%08X)" % (self.path, SYNC_WORD))
        self.truncated_offset = None
        self.truncated_detail = ""
        self.skipped_bytes = 0
        self.damage = None  # (byte offset, what was wrong) of the first bad header or cut tail
        self.channel_counts = collections.Counter()
        self.first_utime = None
        self.last_utime = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        if isinstance(self._buf, mmap.mmap):
            self._buf.close()
        self._buf = b""
        self._file.close()

    @property
    def truncated(self):
        return self.truncated_offset is not None

    def events(self, wanted=None, resync=True):
        """Yield each complete LogEvent; `wanted(channel)` selects whose data is read.

        A bad event header is skipped to the next sync word (a warning); with `resync` False the
        pass ends there instead (`damage` says where): a replay onto the bus must not send what a
        sync word found by chance inside a message would frame."""
        buf, size, pos = self._buf, self.size, 0
        while pos < size:
            if size - pos < _HEADER.size:
                self._cut(pos, "%d bytes of a %d-byte event header" % (size - pos, _HEADER.size))
                return
            sync, eventnum, utime, channel_len, data_len = _HEADER.unpack_from(buf, pos)
            if sync != SYNC_WORD or not 0 <= channel_len <= MAX_CHANNEL_LENGTH or data_len < 0:
                self._bad_header(pos, sync, channel_len, data_len)
                if not resync:
                    return
                pos = self._resync(pos)
                continue
            start = pos + _HEADER.size
            end = start + channel_len + data_len
            if end > size:
                self._cut_event(pos, eventnum, channel_len, end)
                return
            channel = bytes(buf[start:start + channel_len]).decode("utf-8", "replace")
            self.channel_counts[channel] += 1
            if self.first_utime is None:
                self.first_utime = utime
            self.last_utime = utime
            if wanted is None or wanted(channel):
                yield LogEvent(eventnum, utime, channel,
                               bytes(buf[start + channel_len:end]), pos)
            pos = end

    def _bad_header(self, pos, sync, channel_len, data_len):
        """Note the first bad header as the damage (what was wrong with it)."""
        if sync != SYNC_WORD:
            what = "a bad sync word 0x%08X" % sync
        elif not 0 <= channel_len <= MAX_CHANNEL_LENGTH:
            what = "a channel name length of %d" % channel_len
        else:
            what = "a negative data length %d" % data_len
        if self.damage is None:
            self.damage = (pos, "no valid event header (%s)" % what)

    def _cut_event(self, pos, eventnum, channel_len, end, complete=None):
        """The event at `pos` needs the file up to `end`, which is past its end: a cut tail."""
        start = pos + _HEADER.size
        name = (bytes(self._buf[start:start + channel_len]).decode("utf-8", "replace")
                if start + channel_len <= self.size else "a channel whose name is cut")
        self._cut(pos, "event %d on %s needs %d bytes, %d left"
                  % (eventnum, name, end - pos, self.size - pos), complete)

    def _cut(self, offset, detail, complete=None):
        """Note a cut tail at `offset`; `complete`: the events before it (default: those counted)."""
        self.truncated_offset = offset
        self.truncated_detail = detail
        if self.damage is None:
            self.damage = (offset, "the last event is cut short (%s)" % detail)
        warnings.warn(LogTruncatedWarning(
            "%s: the last event, at byte %d of %d, is truncated (%s); read the %d complete "
            "events before it" % (self.path, offset, self.size, detail,
                                  sum(self.channel_counts.values()) if complete is None
                                  else complete)), stacklevel=3)

    def _resync(self, pos):
        """Skip to the next sync word after a bad header at `pos`; returns the new position."""
        found = self._buf.find(SYNC_BYTES, pos + 1)
        new_pos = found if found >= 0 else self.size
        self.skipped_bytes += new_pos - pos
        warnings.warn(LogCorruptWarning(
            "%s: no valid event at byte %d; skipped %d bytes to %s"
            % (self.path, pos, new_pos - pos,
               "the next sync word" if found >= 0 else "the end of the file")), stacklevel=3)
        return new_pos


# ---- the index: where each event is, its data left in the file ---------------------------------

# the two lengths of an event header (its bytes 20..28), unsigned: a step can only go forward
_LENGTHS = struct.Struct(">20xII")
# the event header as numpy reads many at once (the fields of _HEADER)
_HEADER_DTYPE = np.dtype([("sync", ">u4"), ("eventnum", ">i8"), ("utime", ">i8"), ("channel_len", ">i4"),
                          ("data_len", ">i4")])


def _header_steps_python(buf, size, pos):
    """The header walk of LogIndex in Python: the offsets (int64 array) of the headers reached
    from `pos` by the two lengths of each (unsigned), while a whole header is left, and where it
    stopped. workcell._kernels.event_log_steps is the same walk in C++ (a few ms, not 1-1.5 s,
    for ten minutes of the cell); this one serves where the build is not there and as its test's
    reference."""
    lengths, header = _LENGTHS.unpack_from, _HEADER.size
    steps = array.array("q")
    add = steps.append
    try:
        while pos < size:
            channel_len, data_len = lengths(buf, pos)
            add(pos)
            pos += header + channel_len + data_len
    except struct.error:   # fewer bytes than a header at pos
        pass
    return (np.frombuffer(steps, np.int64) if len(steps) else np.empty(0, np.int64)), pos


def _header_steps(buf, size, pos):
    """_header_steps_python's walk, in C++ when the build is there."""
    try:
        from workcell import _kernels
    except ImportError:
        return _header_steps_python(buf, size, pos)
    if not size:
        return np.empty(0, np.int64), pos
    steps, end = _kernels.event_log_steps(buf, pos)
    return steps, int(end)


def _gather(buf, dtype, offsets):
    """The big-endian numbers of `dtype` at the byte `offsets` of `buf`, many at a time, in
    native order: a view of the buffer with a one-byte stride, indexed (no data copied but the
    numbers). Offsets must leave the number's width inside the buffer."""
    dtype = np.dtype(dtype)
    native = dtype.newbyteorder("=") if dtype.fields is None else np.dtype(
        [(name, dtype.fields[name][0].newbyteorder("=")) for name in dtype.names])
    if not len(offsets):
        return np.empty(0, native)
    view = np.ndarray((len(buf) - dtype.itemsize + 1,), dtype, buffer=buf, strides=(1,))
    return view[offsets].astype(native)


def _group_names(buf, starts, length):
    """Group events by their channel name: `starts` are where the names (all `length` bytes)
    begin in `buf`; yields (name bytes, positions in `starts`) per distinct name.

    Each name is read as 8-byte words (the last one cut to the name's bytes); a name of up to
    8 bytes is its own key, a longer one is hashed and each group checked word for word
    against its first member (a hash collision falls back to sorting the words themselves).
    The few distinct names are peeled off one at a time rather than sorted."""
    if length == 0:
        yield b"", np.arange(len(starts))
        return
    size = len(buf)
    words = []
    for word in range((length + 7) // 8):
        offsets = starts + 8 * word
        near_end = offsets + 8 > size          # an 8-byte read would pass the end of the file
        values = _gather(buf, ">u8", np.where(near_end, 0, offsets))
        for row in np.flatnonzero(near_end):
            values[row] = int.from_bytes(bytes(buf[offsets[row]:offsets[row] + 8]).ljust(8, b"\0"), "big")
        valid = min(8, length - 8 * word)
        if valid < 8:
            values >>= np.uint64(8 * (8 - valid))
        words.append(values)
    words = np.stack(words, axis=1)
    if words.shape[1] == 1:
        keys = words[:, 0]
    else:
        weights = np.random.default_rng(length).integers(1, 2 ** 63, words.shape[1], dtype=np.uint64) | np.uint64(1)
        keys = (words * weights).sum(axis=1)
    remaining = np.arange(len(keys))
    for _ in range(16):   # more distinct names than this: sort the rest
        if not remaining.size:
            return
        members = remaining[keys[remaining] == keys[remaining[0]]]
        if not np.array_equal(words[members], np.broadcast_to(words[members[0]], (len(members), words.shape[1]))):
            break   # a hash collision
        yield _name_bytes(words[members[0]], length), members
        remaining = remaining[keys[remaining] != keys[remaining[0]]]
    if remaining.size:
        distinct, first, inverse = np.unique(
            np.ascontiguousarray(words[remaining]).view(np.dtype((np.void, 8 * words.shape[1]))).ravel(),
            return_index=True, return_inverse=True)
        inverse = inverse.ravel()
        for group in range(len(distinct)):
            yield _name_bytes(words[remaining[first[group]]], length), remaining[inverse == group]


def _name_bytes(words, length):
    """The name read back from its words (the last one was shifted to its valid bytes)."""
    out = b""
    for word, value in enumerate(words):
        valid = min(8, length - 8 * word)
        out += int(value).to_bytes(8, "big")[8 - valid:]
    return out


@dataclasses.dataclass(frozen=True)
class ChannelIndex:
    """The events of one channel in a LogIndex: arrays in log order, one entry per event."""
    channel: str
    utime: np.ndarray        # int64, the logger's receive time, µs
    times: np.ndarray        # float64, s since the first event of the log
    offsets: np.ndarray      # int64, byte offset of the event's header in the file
    sizes: np.ndarray        # int64, the data's length in bytes
    data_offsets: np.ndarray  # int64, byte offset of the data (after header and channel name)

    def __len__(self):
        return len(self.utime)


class LogIndex:
    """Where every complete event of an lcm-logger file is, per channel, without reading the data.

    One pass over the event headers (EventReader's framing and damage rules; the data bytes are
    skipped, so the big point clouds cost nothing but their headers), then the data is read from
    the memory-mapped file on demand: `data`, `message`, `columns`. `channels` maps a channel to
    its ChannelIndex; `damage` is (byte offset, what was wrong) of the first bad header or cut
    tail, or None; with `resync` False (the default) the index ends there, so nothing a sync
    word found by chance inside a message frames is taken for an event, and `indexed_bytes` is
    where it ended. Use as a context manager, or close().

        with LogIndex("logs/run.lcm") as index:
            i = index.latest("CONTROLLER_STATUS", 12.5)   # the last event at or before 12.5 s
            status = index.message("CONTROLLER_STATUS", i)
    """

    def __init__(self, path, *, resync=False):
        self._decoder = None
        self._reader = EventReader(path)
        self.path = self._reader.path
        self.size = self._reader.size
        try:
            self._index(resync)
        except BaseException:
            self.close()
            raise
        self.damage = self._reader.damage
        self.truncated_offset = self._reader.truncated_offset
        self.skipped_bytes = self._reader.skipped_bytes
        self.start_utime = self._reader.first_utime
        self.end_utime = self._reader.last_utime
        self.duration_s = ((self.end_utime - self.start_utime) * 1e-6
                           if self.start_utime is not None else 0.0)

    def _index(self, resync):
        reader = self._reader
        positions, headers = self._walk(resync)
        self.events = len(positions)
        self.indexed_bytes = reader.damage[0] if reader.damage and not resync else self.size
        self.channels = {}
        if not self.events:
            return
        buf = reader._buf
        utimes = headers["utime"].astype(np.int64)
        channel_lens = headers["channel_len"].astype(np.int64)
        sizes = headers["data_len"].astype(np.int64)
        del headers
        reader.first_utime, reader.last_utime = int(utimes[0]), int(utimes[-1])
        names = []   # (first event, channel name bytes, event numbers)
        for length in np.unique(channel_lens):
            rows = np.flatnonzero(channel_lens == length)
            for name, members in _group_names(buf, positions[rows] + _HEADER.size, int(length)):
                names.append((rows[members[0]], name, rows[members]))
        for _, name, rows in sorted(names, key=lambda entry: entry[0]):
            channel = name.decode("utf-8", "replace")
            reader.channel_counts[channel] += len(rows)
            self.channels[channel] = ChannelIndex(
                channel=channel, utime=utimes[rows], times=(utimes[rows] - utimes[0]) * 1e-6,
                offsets=positions[rows], sizes=sizes[rows],
                data_offsets=positions[rows] + _HEADER.size + len(name))

    def _walk(self, resync):
        """The byte offsets of the complete events' headers, in file order (int64 array), and
        the headers themselves (_HEADER_DTYPE, native order).

        The loop over the headers is the cost of opening a log (2.5 million events in ten
        minutes of the cell), so it only steps from header to header by the two lengths (read
        unsigned: it can only move forward); the headers are then checked many at a time
        (numpy), and the first bad one ends the walk or, with `resync`, is skipped as
        EventReader skips it. Damage is noted in the EventReader's terms (its _bad_header,
        _resync, _cut: the same messages and warnings)."""
        reader = self._reader
        buf, size, header = reader._buf, self.size, _HEADER.size
        segments, pos = [], 0
        while True:
            steps, pos = _header_steps(buf, size, pos)
            headers = _gather(buf, _HEADER_DTYPE, steps)
            bad = np.flatnonzero((headers["sync"] != SYNC_WORD) | (headers["channel_len"] < 0)
                                 | (headers["channel_len"] > MAX_CHANNEL_LENGTH) | (headers["data_len"] < 0))
            if bad.size:
                first = bad[0]
                segments.append((steps[:first], headers[:first]))
                pos = int(steps[first])
                reader._bad_header(pos, *(int(headers[first][f]) for f in ("sync", "channel_len", "data_len")))
                if not resync:
                    break
                pos = reader._resync(pos)
                continue
            complete = sum(len(segment) for segment, _ in segments) + len(steps)
            if pos > size:         # the last event stepped over ends past the file: cut short
                segments.append((steps[:-1], headers[:-1]))
                last, cut = int(steps[-1]), headers[-1]
                reader._cut_event(last, int(cut["eventnum"]), int(cut["channel_len"]),
                                  last + header + int(cut["channel_len"]) + int(cut["data_len"]), complete - 1)
            else:
                segments.append((steps, headers))
                if pos < size:
                    reader._cut(pos, "%d bytes of a %d-byte event header" % (size - pos, header), complete)
            break
        if not segments:
            return np.empty(0, np.int64), np.empty(0, _HEADER_DTYPE.newbyteorder("="))
        return (np.concatenate([steps for steps, _ in segments]),
                np.concatenate([headers for _, headers in segments]))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self._reader.close()

    def __len__(self):
        return self.events

    def channel(self, channel):
        """The ChannelIndex of `channel`; LogError naming the channels present if absent."""
        found = self.channels.get(channel)
        if found is None:
            listing = ", ".join(sorted(self.channels)) or "none, the log is empty"
            raise LogError("%s: no channel %s in the log; channels present: %s"
                           % (self.path, channel, listing))
        return found

    def latest(self, channel, t):
        """The number of `channel`'s last event at or before `t` (s since the log's first
        event), or None when it has none by then (or is not in the log)."""
        found = self.channels.get(channel)
        if found is None:
            return None
        i = int(np.searchsorted(found.times, t, side="right")) - 1
        return i if i >= 0 else None

    def between(self, channel, t0, t1):
        """The numbers of `channel`'s events with t0 < time <= t1, as a range."""
        found = self.channels.get(channel)
        if found is None:
            return range(0)
        return range(int(np.searchsorted(found.times, t0, side="right")),
                     int(np.searchsorted(found.times, t1, side="right")))

    def data(self, channel, i):
        """The data of `channel`'s event number `i` (a copy: the file may be closed later)."""
        found = self.channel(channel)
        start = int(found.data_offsets[i])
        return bytes(self._reader._buf[start:start + int(found.sizes[i])])

    def where(self, channel, i):
        """'event i (byte B) on CHANNEL': how errors name an event."""
        return "event %d (byte %d) on %s" % (i, int(self.channel(channel).offsets[i]), channel)

    def message(self, channel, i, cls=None):
        """`channel`'s event number `i` decoded (as `cls`, or by its fingerprint); LogError
        naming the event and what was wrong when it does not decode. A big message of a flat
        type (a point cloud) comes with numpy arrays (decode_flat)."""
        data = self.data(channel, i)
        found = cls or self.decoder.cls(data[:8])
        if found is None:
            raise LogError(self.decoder.unknown(data[:8], channel, self.where(channel, i)))
        try:
            if len(data) >= FLAT_DECODE_BYTES and flat_type(found):
                return decode_flat(data, found)
            return logtypes.decode_message(data, found)
        except ValueError as error:
            raise LogError("%s: %s does not decode: %s" % (self.path, self.where(channel, i), error)) from None

    def log_events(self, channel, rows=None):
        """LogEvents (data copied) of `channel`'s events `rows` (default: all)."""
        found = self.channel(channel)
        rows = range(len(found)) if rows is None else rows
        buf = self._reader._buf
        return [LogEvent(i, int(found.utime[i]), channel,
                         bytes(buf[int(found.data_offsets[i]):int(found.data_offsets[i] + found.sizes[i])]),
                         int(found.offsets[i])) for i in rows]

    def columns(self, channel, fields, cls=None):
        """Fields of every event of `channel` as numpy columns (read_columns's reading, from the
        index: {field: array}, the data gathered from the mapped file many events at a time); the
        type is `cls` or the one the channel's last event carries. LogError as there (a message
        of another type on the channel among them). Row i is the ChannelIndex's event i."""
        rows = _IndexedRows(self, channel)
        if cls is None:
            fingerprint = rows[len(rows) - 1].data[:8]   # the type the channel carries now
            cls = self.decoder.cls(fingerprint)
            if cls is None:
                raise LogError(self.decoder.unknown(fingerprint, channel, self.where(channel, len(rows) - 1)))
        return _columns_of(self.path, channel, rows, cls, list(fields), self.decoder)

    @property
    def decoder(self):
        """The LogDecoder of this log, from the types events the index holds (no second pass)."""
        if self._decoder is None:
            decoder = LogDecoder(self.path, _scan=False)
            found = self.channels.get(TYPES_CHANNEL)
            for i in range(len(found) if found is not None else 0):
                decoder.feed(self.data(TYPES_CHANNEL, i), int(found.offsets[i]))
            self._decoder = decoder
        return self._decoder


# ---- decoding by the log's own types -----------------------------------------------------------

class LogDecoder:
    """How the messages of one log decode: by the types its types events describe, else by this
    build's.

        decoder = LogDecoder("logs/run.lcm")
        decoder.cls(fingerprint)    # the generated class, or None: neither the log nor the build
        decoder.type(fingerprint)   # the LogType (name, fingerprint, .lcm text), the log's first
        decoder.from_log            # True when the log carries types
        decoder.notes               # what was not decoded by the log's own types, and why

    The classes of the log's types are generated from their text on first use, per fingerprint
    (workcell.logtypes.classes_for, cached on disk). A types event that does not parse is noted
    with its byte offset (its neighbours still count) and named again by `unknown()` for a
    fingerprint it may have described. Each note is also a LogTypesWarning, once."""

    def __init__(self, path, *, _scan=True):
        self.path = os.fspath(path)
        self.from_log = False
        self.notes = []
        self.problems = []      # (byte offset, reason) of the types events that do not parse
        self._types = {}        # fingerprint -> LogType, the log's
        self._origin = {}       # fingerprint -> byte offset of the event that described it
        self._classes = {}      # fingerprint -> class or None, as decided
        self._refused = {}      # fingerprint -> why the log's definition was not used
        self._build = None
        self._said_build = False
        if _scan:
            with warnings.catch_warnings():
                # the readers of the messages report the damage; here only the types events count
                warnings.simplefilter("ignore", LogTruncatedWarning)
                warnings.simplefilter("ignore", LogCorruptWarning)
                with LogIndex(path, resync=True) as index:
                    found = index.channels.get(TYPES_CHANNEL)
                    for i in range(len(found) if found is not None else 0):
                        self.feed(index.data(TYPES_CHANNEL, i), int(found.offsets[i]))

    @property
    def types(self):
        """{fingerprint: LogType} the log's types events describe."""
        return dict(self._types)

    def feed(self, data, offset):
        """Take in one types event (its data, and the byte offset of its header in the file)."""
        self.from_log = True
        try:
            described = logtypes.decode_types_event(data)
        except logtypes.TypesEventError as error:
            self.problems.append((offset, str(error)))
            self._note("%s: the types event at byte %d does not parse (%s); the types of the other "
                       "types events still count" % (self.path, offset, error))
            return
        for t in described:
            if t.fingerprint not in self._types:
                self._types[t.fingerprint] = t
                self._origin[t.fingerprint] = offset

    def _note(self, text):
        self.notes.append(text)
        warnings.warn(LogTypesWarning(text), stacklevel=4)

    def _registry(self):
        if self._build is None:
            try:
                self._build = _require_lcmtypes()
            except LogError:
                self._build = False
        return self._build or None

    def _by_build(self, fingerprint):
        registry = self._registry()
        return registry.BY_FINGERPRINT.get(fingerprint) if registry is not None else None

    def cls(self, fingerprint):
        """The class to decode messages starting with `fingerprint` with: generated from the
        log's definition, else this build's (noted), else None."""
        fingerprint = bytes(fingerprint)
        try:
            return self._classes[fingerprint]
        except KeyError:
            pass
        found = None
        if fingerprint in self._types:
            errors = {}
            found = logtypes.classes_for(self._types, [fingerprint], errors).get(fingerprint)
            if found is None:
                self._refused[fingerprint] = errors[fingerprint]
        if found is None:
            found = self._by_build(fingerprint)
            if found is not None:
                self._said_of_build(fingerprint)
        self._classes[fingerprint] = found
        return found

    def _said_of_build(self, fingerprint):
        name = "workcell." + self._by_build(fingerprint).__name__
        if fingerprint in self._refused:
            self._note("%s: the log's definition of %s is refused (%s); decoded with this build's, "
                       "which has its fingerprint" % (self.path, name, self._refused[fingerprint]))
        elif not self.from_log:
            if not self._said_build:
                self._said_build = True
                self._note("%s: the log carries no types (no %s event); decoded with this build's types"
                           % (self.path, TYPES_CHANNEL))
        elif fingerprint != logtypes.TYPES_FINGERPRINT:
            damaged = "".join(" (the types event at byte %d, which does not parse, may have)" % offset
                              for offset, _ in self.problems[:1])
            self._note("%s: the log's types do not describe %s (fingerprint %s)%s; decoded with this "
                       "build's definition" % (self.path, name, fingerprint.hex(), damaged))

    def type(self, fingerprint):
        """The LogType of `fingerprint`: the log's own, else the build's, else None."""
        fingerprint = bytes(fingerprint)
        found = self._types.get(fingerprint)
        if found is None and self._registry() is not None:
            found = logtypes.build_types().get(fingerprint)
        return found

    def name(self, fingerprint):
        """'wrench_t', or 'unknown type (fingerprint …)': how summaries and errors name a type."""
        found = self.type(fingerprint)
        return found.short_name if found else "unknown type (fingerprint %s)" % bytes(fingerprint).hex()

    def unknown(self, fingerprint, channel, where):
        """The error text for a message (at `where`, e.g. 'event 3 (byte 120)') on `channel` whose
        `fingerprint` has no class: why, with the types events that did not parse."""
        fingerprint = bytes(fingerprint)
        if fingerprint in self._refused:
            text = "%s: %s on %s is %s, whose definition in the types event at byte %d is refused: %s" % (
                self.path, where, channel, self._types[fingerprint].name, self._origin[fingerprint],
                self._refused[fingerprint])
        else:
            text = ("%s: %s on %s carries fingerprint %s, a type described neither by the log's types "
                    "nor by this build's" % (self.path, where, channel, fingerprint.hex()))
            if not self.from_log:
                text += " (the log carries no types)"
            if self._registry() is None:
                text += " (this build's types are not built: tools/workcell build)"
        for offset, reason in self.problems:
            text += "; the types event at byte %d does not parse: %s" % (offset, reason)
        return text


def log_types(path):
    """{fingerprint: LogType} of every type the log's types events describe (empty when it has
    none). A types event that does not parse: LogError naming its byte offset and the reason."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogTypesWarning)
        decoder = LogDecoder(path)
    if decoder.problems:
        offset, reason = decoder.problems[0]
        raise LogError("%s: the types event at byte %d does not parse: %s" % (decoder.path, offset, reason))
    return decoder.types


# ---- message types and fields ------------------------------------------------------------------

def _type_name(fingerprint, decoder=None):
    if decoder is not None:
        return decoder.name(fingerprint)
    cls = _require_lcmtypes().BY_FINGERPRINT.get(fingerprint)
    return cls.__name__ if cls else "unknown type (fingerprint %s)" % fingerprint.hex()


def _nested_class(typename):
    """The class of a nested type as a generated class names it ('workcell.pose_t' of the build,
    '_wclog_….workcell.pose_t' of a log's own types), or None for a primitive."""
    if typename in _PRIMITIVE_TYPES:
        return None
    return logtypes.nested_class(typename)


_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def _parse_path(path):
    """'tcp_pose.position[2]' -> [('tcp_pose', ()), ('position', (2,))]."""
    segments = []
    for part in path.split("."):
        match = _SEGMENT.match(part.strip())
        if not match:
            raise LogError("cannot read the field name %r (expected e.g. joint_position, "
                           "joint_position[2] or tcp_pose.position)" % path)
        indices = tuple(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
        segments.append((match.group(1), indices))
    return segments


def field_names(cls, prefix=""):
    """Every leaf field of a message type, nested types expanded: 'tcp_pose.position', ..."""
    names = []
    for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        nested = _nested_class(typename)
        if nested is not None and not dims:
            names.extend(field_names(nested, prefix + name + "."))
        else:
            names.append(prefix + name)
    return names


def _check_path(cls, path):
    """Check `path` against the type; returns whether it ends on a byte array."""
    current, shown = cls, ""
    segments = _parse_path(path)
    for position, (name, indices) in enumerate(segments):
        if current is None:
            raise LogError("%s: %s is not a message, it has no field %r"
                           % (path, shown.rstrip("."), name))
        if name not in current.__slots__:
            raise LogError("%s has no field %r; its fields: %s"
                           % (cls.__name__, shown + name, ", ".join(field_names(cls))))
        slot = current.__slots__.index(name)
        typename, dims = current.__typenames__[slot], current.__dimensions__[slot] or []
        if len(indices) > len(dims):
            raise LogError("%s: %s%s has %d array dimension(s), not %d"
                           % (path, shown, name, len(dims), len(indices)))
        shown += name + "".join("[%d]" % i for i in indices)
        current = _nested_class(typename)
        last = position == len(segments) - 1
        if last and current is not None:
            raise LogError("%s is a %s: name one of its fields (%s)"
                           % (shown, current.__name__,
                              ", ".join(shown + "." + f for f in field_names(current))))
        shown += "."
    return typename == "byte"


def _value(obj, segments, path):
    name, indices = segments[0]
    value = getattr(obj, name)
    for i in indices:
        if i >= len(value):
            raise LogError("%s: index %d is out of range (that message has %d)"
                           % (path, i, len(value)))
        value = value[i]
    if len(segments) == 1:
        return value
    if isinstance(value, (list, tuple)):  # an array of messages: the field of each element
        return [_value(element, segments[1:], path) for element in value]
    return _value(value, segments[1:], path)


def _as_array(value):
    if isinstance(value, (bytes, bytearray)):
        return np.frombuffer(bytes(value), np.uint8)
    if isinstance(value, (list, tuple)) and value and isinstance(value[0], (bytes, bytearray)):
        return np.stack([np.frombuffer(bytes(v), np.uint8) for v in value])
    return np.asarray(value)


def _column_labels(name, shape):
    """Labels of one field's columns: name, or name[i], name[i][j] for arrays."""
    if not shape:
        return [name]
    return [name + "".join("[%d]" % i for i in index) for index in np.ndindex(*shape)]


# ---- a channel read into memory ----------------------------------------------------------------

@dataclasses.dataclass
class LogChannel:
    """The messages of one channel of a log, with their times.

    `utime`: the logger's receive time of each message (µs); `times`: the same in seconds since
    the first event of the log (every channel of one log on one time axis). `refused` counts
    events that did not decode (their reasons in `refusals`), `truncated` says the log ends
    inside an event (`truncated_offset` is where). `msg_cls` is the class the messages were
    decoded with (generated from the log's own definition when it carries one); `notes` says
    how the log's types were used when not plainly (LogDecoder.notes).
    """
    path: str
    channel: str
    msg_cls: type
    messages: list
    utime: np.ndarray
    times: np.ndarray
    log_start_utime: int
    refused: int = 0
    refusals: list = dataclasses.field(default_factory=list)
    truncated_offset: int = None
    notes: list = dataclasses.field(default_factory=list)

    @property
    def truncated(self):
        return self.truncated_offset is not None

    def __len__(self):
        return len(self.messages)

    def field(self, path):
        """The values of `path` over the messages as one numpy array, a row per message.

        Scalars give (N,), arrays (N, k) (or (N, k, m)); `joint_position[2]` picks an element,
        `tcp_pose.position` reaches into nested messages, `obstacles.radius` maps over an array
        of messages. Raises LogError naming the field when it does not exist or its length
        changes between messages.
        """
        _check_path(self.msg_cls, path)
        segments = _parse_path(path)
        values = [_as_array(_value(msg, segments, path)) for msg in self.messages]
        if not values:
            return np.empty((0,))
        shapes = collections.Counter(v.shape for v in values)
        if len(shapes) > 1:
            first = values[0].shape
            index = next(i for i, v in enumerate(values) if v.shape != first)
            raise LogError("%s on %s changes shape: %s in message 0, %s in message %d (seen: %s)"
                           % (path, self.channel, first, values[index].shape, index,
                              ", ".join("%s x%d" % kv for kv in shapes.items())))
        return np.stack(values)

    def message_times(self):
        """The messages' own `utime` (simulated time under emulation) in s since the first."""
        if "utime" not in self.msg_cls.__slots__:
            raise LogError("%s has no utime field" % self.msg_cls.__name__)
        stamps = np.array([msg.utime for msg in self.messages], dtype=np.int64)
        return (stamps - stamps[0]) * 1e-6 if len(stamps) else stamps.astype(float)

    def default_fields(self):
        """Fields a CSV takes when none are named: every leaf except bytes and message arrays."""
        chosen = []
        for name in field_names(self.msg_cls):
            try:
                is_bytes = _check_path(self.msg_cls, name)
            except LogError:  # an array of messages (obstacles): no single column
                continue
            if not is_bytes:
                chosen.append(name)
        return chosen

    def to_csv(self, path, fields=None):
        """Write time_s, utime and the fields (default: default_fields()) as CSV; returns path."""
        fields = list(fields) if fields else self.default_fields()
        columns = [self.field(name) for name in fields]
        header = ["time_s", "utime"]
        for name, values in zip(fields, columns):
            header.extend(_column_labels(name, values.shape[1:]))
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "w", newline="") as out:
            writer = csv.writer(out)
            writer.writerow(header)
            for row in range(len(self.messages)):
                cells = [repr(float(self.times[row])), int(self.utime[row])]
                for values in columns:
                    cells.extend(_cell(v) for v in np.ravel(values[row]))
                writer.writerow(cells)
        return path


def _cell(value):
    if isinstance(value, (np.floating, float)):
        return repr(float(value))
    if isinstance(value, (np.bool_, bool)):
        return int(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def _choose_type(path, channel, fingerprints, msg_cls, decoder, first_event):
    """The class of a channel's messages: `msg_cls`, else the class of its most frequent
    fingerprint that decodes (the log's definition, else the build's); LogError naming the channel,
    the fingerprint and its first event (`first_event(fingerprint)`: 'event i (byte b)') if none."""
    seen = ", ".join("%s x%d" % (_type_name(fp, decoder), n) for fp, n in fingerprints.most_common())
    if msg_cls is not None:
        wanted = msg_cls._get_packed_fingerprint()
        if wanted not in fingerprints:
            other = any(decoder.name(fp) == msg_cls.__name__ for fp in fingerprints)
            raise LogError("%s: channel %s carries %s, not %s%s"
                           % (path, channel, seen, msg_cls.__name__,
                              " (fingerprint %s): another version of the type" % wanted.hex() if other else ""))
        return msg_cls
    for fingerprint, _ in fingerprints.most_common():
        found = decoder.cls(fingerprint)
        if found is not None:
            return found
    fingerprint = fingerprints.most_common(1)[0][0]
    raise LogError(decoder.unknown(fingerprint, channel, first_event(fingerprint)))


def read_channel(path, channel, msg_cls=None):
    """Read every message of `channel` from an lcm-logger file into a LogChannel.

    The type is `msg_cls`, or with None the workcell type whose fingerprint the channel's
    messages carry. Events that do not decode as that type are counted and skipped. Raises
    LogError when the file is not a log, the channel is absent (naming those present) or its
    messages are of an unknown or other type (naming the fingerprint).
    """
    decoder = LogDecoder(path, _scan=False)
    events, offsets = [], []
    with EventReader(path) as reader:
        for event in reader.events(lambda name: name == channel or name == TYPES_CHANNEL):
            if event.channel == TYPES_CHANNEL:
                decoder.feed(event.data, event.offset)
            if event.channel == channel:
                events.append((event.utime, event.data))
                offsets.append(event.offset)
        present = reader.channel_counts
        start = reader.first_utime
        truncated_offset = reader.truncated_offset
    if not events:
        listing = ", ".join(sorted(present)) if present else "none, the log is empty"
        raise LogError("%s: no channel %s in the log; channels present: %s"
                       % (path, channel, listing))
    fingerprints = collections.Counter(data[:8] for _, data in events)

    def first_event(fingerprint):
        number = next(i for i, (_, data) in enumerate(events) if data[:8] == fingerprint)
        return "event %d (byte %d)" % (number, offsets[number])

    cls = _choose_type(path, channel, fingerprints, msg_cls, decoder, first_event)
    messages, stamps, refusals, refused = [], [], [], 0
    for number, (utime, data) in enumerate(events):
        try:
            messages.append(logtypes.decode_message(data, cls))
        except ValueError as error:
            refused += 1
            if len(refusals) < MAX_REASONS:
                if data[:8] != cls._get_packed_fingerprint():
                    error = "a %s packet, not %s" % (decoder.name(data[:8]), cls.__name__)
                refusals.append("event %d of %s: %s" % (number, channel, error))
            continue
        stamps.append(utime)
    if refused:
        warnings.warn("%s: %d of %d events on %s did not decode as %s and were skipped (%s)"
                      % (path, refused, len(events), channel, cls.__name__, refusals[0]),
                      stacklevel=2)
    utime = np.array(stamps, dtype=np.int64)
    return LogChannel(path=os.fspath(path), channel=channel, msg_cls=cls, messages=messages,
                      utime=utime, times=(utime - start) * 1e-6, log_start_utime=start,
                      refused=refused, refusals=refusals, truncated_offset=truncated_offset,
                      notes=list(decoder.notes))


# ---- many messages as columns ------------------------------------------------------------------

# LCM encodes every primitive big-endian at its natural size; booleans as one byte.
_WIRE_DTYPES = {"int8_t": ">i1", "int16_t": ">i2", "int32_t": ">i4", "int64_t": ">i8", "float": ">f4",
                "double": ">f8", "boolean": "?", "byte": "u1"}


class _Overrun(ValueError):
    """An encoded message that ends before its layout does."""


@dataclasses.dataclass
class _Layout:
    """Where the fields of one encoded message sit: {dotted name: (byte offset, wire dtype,
    shape)}, and the (offset, width) of every length the offsets depend on (string lengths,
    variable array sizes): a message whose bytes agree there, and in size, has the same layout."""
    size: int
    leaves: dict
    anchors: list


def _walk(cls, data, offset, prefix, layout):
    """Lay out one encoded `cls` from `offset` by its generated description (__slots__,
    __typenames__, __dimensions__); returns the offset after it."""
    sizes = {}                                       # integer fields that size arrays
    sized_by = {d for dims in cls.__dimensions__ if dims for d in dims if isinstance(d, str)}
    for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        shape = tuple(sizes[d] if isinstance(d, str) else int(d) for d in (dims or ()))
        count = int(np.prod(shape, dtype=np.int64))
        key = prefix + name
        if typename == "string":
            for element in np.ndindex(*shape):
                if offset + 4 > len(data):
                    raise _Overrun(f"the message ends inside the length of {key}")
                length = int.from_bytes(data[offset:offset + 4], "big")
                layout.anchors.append((offset, 4))
                if length < 1 or offset + 4 + length > len(data):
                    raise _Overrun(f"{key}: a string of {length} bytes does not fit the message")
                if not shape:
                    layout.leaves[key] = (offset + 4, "S%d" % (length - 1), ())
                offset += 4 + length
            continue
        nested = _nested_class(typename)
        if nested is not None:
            for element in np.ndindex(*shape):
                index = "".join("[%d]" % i for i in element)
                offset = _walk(nested, data, offset, "%s%s." % (key, index), layout)
            continue
        dtype = np.dtype(_WIRE_DTYPES[typename])
        width = dtype.itemsize * count
        if offset + width > len(data):
            raise _Overrun(f"the message ends inside {key}")
        layout.leaves[key] = (offset, _WIRE_DTYPES[typename], shape)
        if name in sized_by:
            value = int(np.frombuffer(data, dtype, 1, offset)[0])
            if value < 0:
                raise _Overrun(f"{key} = {value}: a negative array size")
            sizes[name] = value
            layout.anchors.append((offset, width))
        offset += width
    return offset


def _layout_of(cls, data):
    layout = _Layout(len(data), {}, [])
    end = _walk(cls, data, 8, "", layout)          # after the 8-byte fingerprint
    if end != len(data):
        raise _Overrun(f"{len(data) - end} bytes follow the message")
    return layout


def flat_type(cls):
    """Whether decode_flat can read `cls`: fields of primitives, single strings and arrays of
    primitives only (point_cloud_t, image_t, depth_image_t; no nested messages, no string arrays)."""
    return all(_nested_class(typename) is None and not (typename == "string" and dims)
               for typename, dims in zip(cls.__typenames__, cls.__dimensions__))


def decode_flat(data, cls):
    """Decode one encoded `cls` (a flat_type) with its arrays as numpy arrays (native order,
    writable copies) instead of the generated code's lists of tuples: a 20,000-point cloud in
    about a millisecond instead of a hundred. The same checks as the generated decoder: the
    fingerprint, every count against the bytes left, no trailing bytes (ValueError). A
    `byte x[n][3]` field is an (n, 3) uint8 array where the generated code gives n bytes objects."""
    data = bytes(data)
    if data[:8] != cls._get_packed_fingerprint():
        raise ValueError("the fingerprint is not %s's" % cls.__name__)
    try:
        layout = _layout_of(cls, data)
    except _Overrun as error:
        raise ValueError("does not decode as %s: %s" % (cls.__name__, error)) from None
    msg = cls()
    for name, typename in zip(cls.__slots__, cls.__typenames__):
        offset, wire, shape = layout.leaves.get(name, (None, "S0", ()))
        if typename == "string":
            width = np.dtype(wire).itemsize
            value = data[offset:offset + width].decode("utf-8", "replace") if offset is not None else ""
        elif shape:
            count = int(np.prod(shape, dtype=np.int64))
            value = np.frombuffer(data, wire, count, offset).reshape(shape).astype(np.dtype(wire).newbyteorder("="))
            if typename == "byte" and len(shape) == 1:
                value = value.tobytes()           # as the generated code gives a byte[n]
        else:
            value = np.frombuffer(data, wire, 1, offset)[0].item()
        setattr(msg, name, value)
    return msg


# Messages at least this big are decoded by decode_flat when their type allows it (LogIndex.message).
FLAT_DECODE_BYTES = 16 * 1024


_INDEXED = re.compile(r"^(.*?)((?:\[\d+\])+)$")


def _leaf_of(layout, field):
    """(offset, wire dtype, shape, index into the shape) of a field name; KeyError if none."""
    if field in layout.leaves:
        return layout.leaves[field] + ((),)
    match = _INDEXED.match(field)
    if match and match.group(1) in layout.leaves:
        offset, dtype, shape = layout.leaves[match.group(1)]
        index = tuple(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
        if len(index) <= len(shape) and all(i < n for i, n in zip(index, shape)):
            return offset, dtype, shape, index
        raise KeyError("%s: index out of range (the field has shape %s in this message)" % (field, shape))
    raise KeyError(field)


def _column(raw, leaf):
    """One field of every row of `raw` (rows: messages of one layout) in native byte order."""
    offset, dtype, shape, index = leaf
    dtype = np.dtype(dtype)
    if dtype.kind == "S" and dtype.itemsize == 0:
        return np.full(len(raw), "")
    width = dtype.itemsize * int(np.prod(shape, dtype=np.int64))
    values = np.ascontiguousarray(raw[:, offset:offset + width]).view(dtype).reshape((len(raw),) + shape)
    if index:
        values = values[(slice(None),) + index]
    if dtype.kind == "S":       # few distinct texts (a frame, a body name): decode each once
        texts, inverse = np.unique(values, return_inverse=True)
        return np.char.decode(texts, "utf-8", "replace")[inverse.reshape(values.shape)]
    return values.astype(dtype.newbyteorder("="))


def _where(path, channel, event):
    return "%s: event %d (byte %d) on %s" % (path, event.eventnum, event.offset, channel)


class _EventRows:
    """LogEvents (their data in memory) as _columns_of reads them: the events by number, their
    data sizes and fingerprints, and the data of many of one size as rows of a byte array."""

    def __init__(self, events):
        self.events = events
        self.sizes = np.array([len(e.data) for e in events])

    def __len__(self):
        return len(self.events)

    def __getitem__(self, i):
        return self.events[i]

    def foreign(self, fingerprint):
        """The number of the first event of another type, or None."""
        return next((i for i, e in enumerate(self.events) if e.data[:8] != fingerprint), None)

    def rows(self, numbers, size):
        return np.frombuffer(b"".join(self.events[i].data for i in numbers), np.uint8).reshape(len(numbers), size)


class _IndexedRows:
    """One channel of a LogIndex as _columns_of reads it: the data stays in the mapped file and
    is gathered many events at a time, so a column costs numpy's copy of the rows it reads."""

    def __init__(self, index, channel):
        self.index, self.channel = index, channel
        self.found = index.channel(channel)
        self.sizes = self.found.sizes

    def __len__(self):
        return len(self.found)

    def __getitem__(self, i):
        found = self.found
        return LogEvent(i, int(found.utime[i]), self.channel, self.index.data(self.channel, i), int(found.offsets[i]))

    def foreign(self, fingerprint):
        short = np.flatnonzero(self.sizes < 8)
        if short.size:
            return int(short[0])
        words = _gather(self.index._reader._buf, ">u8", self.found.data_offsets)
        wrong = np.flatnonzero(words != np.uint64(int.from_bytes(fingerprint, "big")))
        return int(wrong[0]) if wrong.size else None

    def rows(self, numbers, size):
        buf = self.index._reader._buf
        view = np.ndarray((len(buf) - size + 1, size), np.uint8, buffer=buf, strides=(1, 1))
        return view[self.found.data_offsets[numbers]]


def _columns_of(path, channel, events, cls, fields, decoder=None):
    """The columns of one channel's events (_EventRows or _IndexedRows), all of type `cls`;
    LogError naming the event for a message of another type, one that does not decode, or a
    field of different shapes."""
    fingerprint = cls._get_packed_fingerprint()
    wrong = events.foreign(fingerprint)
    if wrong is not None:
        event = events[wrong]
        raise LogError("%s is %s, not %s: the messages on %s are not all %s"
                       % (_where(path, channel, event), _type_name(event.data[:8], decoder), cls.__name__,
                          channel, cls.__name__))
    parsed = {field: _parse_path(field) for field in fields}
    sizes = events.sizes
    remaining = np.arange(len(events))
    parts = []                                       # (row indices, {field: values})
    while remaining.size:
        first = events[remaining[0]]
        try:
            layout = _layout_of(cls, first.data)
        except _Overrun as error:
            raise LogError("%s does not decode as %s: %s" % (_where(path, channel, first), cls.__name__,
                                                             error)) from None
        same = remaining[sizes[remaining] == layout.size]
        raw = events.rows(same, layout.size)
        agree = np.ones(len(same), dtype=bool)
        for offset, width in layout.anchors:
            agree &= np.all(raw[:, offset:offset + width] == raw[0, offset:offset + width], axis=1)
        rows, raw = same[agree], raw[agree]
        columns = {}
        for field in fields:
            try:
                columns[field] = _column(raw, _leaf_of(layout, field))
            except KeyError as error:
                raise LogError("%s: %s has no numeric or text field %s in this message (its fields: %s)"
                               % (_where(path, channel, first), cls.__name__, error,
                                  ", ".join(sorted(layout.leaves)))) from None
        # The layout is this module's reading of the generated type: the group's first and last
        # messages, decoded by the generated code, must give the same values, or the reading is wrong.
        # A big message of a flat type (a cloud: a layout per message) is checked by decode_flat,
        # which reads it a thousand times faster than the generated code and checks as much.
        flat = flat_type(cls)
        for row in sorted({0, len(rows) - 1}):
            event = events[rows[row]]
            try:
                message = (decode_flat(event.data, cls) if flat and len(event.data) >= FLAT_DECODE_BYTES
                           else logtypes.decode_message(event.data, cls))
            except ValueError as error:
                raise LogError("%s does not decode as %s: %s" % (_where(path, channel, event), cls.__name__,
                                                                 error)) from None
            for field, values in columns.items():
                expected = _as_array(_value(message, parsed[field], field))
                if values[row].size == 0 and expected.size == 0:
                    continue           # an empty array of arrays: (0, 0) here, [] from the generated code
                if not np.array_equal(values[row], expected.astype(values.dtype)):
                    raise LogError("%s: %s read as %r, the generated %s decodes %r: the column reader does "
                                   "not know this type's layout" % (_where(path, channel, event), field,
                                                                    values[row], cls.__name__, expected))
        parts.append((rows, columns))
        remaining = np.setdiff1d(remaining, rows, assume_unique=True)
    out = {}
    for field in fields:
        shapes = {values[field].shape[1:] for _, values in parts}
        if len(shapes) > 1:
            raise LogError("%s: %s on %s changes shape between messages (%s): not one column"
                           % (path, field, channel, ", ".join(str(s) for s in sorted(shapes))))
        first_values = parts[0][1][field]
        column = np.empty((len(events),) + first_values.shape[1:],
                          dtype=np.result_type(*[values[field] for _, values in parts]))
        for rows, values in parts:
            column[rows] = values[field]
        out[field] = column
    return out


def read_columns(path, wanted, fields=None, *, types=None, allow_truncated=False):
    """Fields of channels of a log as numpy columns, one row per message, in one pass.

        read_columns(log, "FT_WRENCH", ["utime", "force[2]"])       -> {field: array}
        read_columns(log, {"FT_WRENCH": ["force"], "MOCAP": [...]})  -> {channel: {field: array}}

    Field names are read_channel's ("utime", "body_pose.position", "force[2]"; a string field
    gives an array of str). A channel's type is `types[channel]` if given — a class (forced: a
    message of another type on it is an error) or a type's name ("mocap_t": the messages must be
    of a type of that name, decoded by the log's own definition) — else the one its messages'
    fingerprint names, decoded by the log's
    own definition (LogDecoder). The messages are laid out by their generated types and sliced
    many at a time, so the columns cost about what the pass over the file does (a
    demonstration's 17,500 events: 0.2 s, decoded one by one 0.75 s); each layout's first and
    last message is decoded by the generated code and must agree.

    Raises LogError naming the file, the channel and the event for: a channel without messages
    (naming those present), a type neither the log nor the build describes, a message of another
    type or one that does not decode, a field the type does not have, a field whose shape
    changes; and for a log cut short or with bytes skipped between events, unless
    `allow_truncated` (then those are warnings, as in read_channel, and the complete events are
    read).
    """
    if isinstance(wanted, str):
        if fields is None or isinstance(fields, str):
            raise TypeError("read_columns(log, channel, fields): fields is a list of field names")
        return read_columns(path, {wanted: list(fields)}, types=types, allow_truncated=allow_truncated)[wanted]
    if fields is not None:
        raise TypeError("read_columns(log, {channel: fields}) takes no separate fields")
    types = types or {}
    wanted = {channel: list(fields) for channel, fields in wanted.items()}
    found = {channel: [] for channel in wanted}
    decoder = LogDecoder(path, _scan=False)
    with warnings.catch_warnings():
        if not allow_truncated:
            warnings.simplefilter("error", LogTruncatedWarning)
            warnings.simplefilter("error", LogCorruptWarning)
        try:
            with EventReader(path) as reader:
                for event in reader.events(lambda name: name in found or name == TYPES_CHANNEL):
                    if event.channel == TYPES_CHANNEL:
                        decoder.feed(event.data, event.offset)
                        if TYPES_CHANNEL not in found:
                            continue
                    found[event.channel].append(event)
                present = dict(reader.channel_counts)
        except (LogTruncatedWarning, LogCorruptWarning) as warning:
            raise LogError("%s; the log cannot be read as columns (events on %s)"
                           % (warning, ", ".join(wanted))) from None
    out = {}
    for channel, fields in wanted.items():
        events = found[channel]
        if not events:
            listing = ", ".join(sorted(present)) if present else "none, the log is empty"
            raise LogError("%s: 0 message(s) on %s; channels present: %s" % (path, channel, listing))
        counts = collections.Counter(e.data[:8] for e in events)
        fingerprint = counts.most_common(1)[0][0]
        wanted_type = types.get(channel)
        # A type given by name is checked, not forced: the log's own definition of it decodes.
        cls = wanted_type if wanted_type is not None and not isinstance(wanted_type, str) else decoder.cls(fingerprint)
        if cls is None:
            first = next(e for e in events if e.data[:8] == fingerprint)
            raise LogError(decoder.unknown(fingerprint, channel, "event %d (byte %d)" % (first.eventnum, first.offset)))
        if isinstance(wanted_type, str) and cls.__name__ != wanted_type.rsplit(".", 1)[-1]:
            first = next(e for e in events if e.data[:8] == fingerprint)
            short = wanted_type.rsplit(".", 1)[-1]
            raise LogError("%s: event %d (byte %d) on %s is %s, not %s: the messages on %s are not all %s"
                           % (path, first.eventnum, first.offset, channel, cls.__name__, short, channel, short))
        out[channel] = _columns_of(path, channel, _EventRows(events), cls, fields, decoder)
    return out


# ---- the whole log -----------------------------------------------------------------------------

@dataclasses.dataclass
class ChannelSummary:
    channel: str
    count: int
    type_name: str
    bytes: int
    first_s: float  # since the first event of the log
    last_s: float

    @property
    def rate_hz(self):
        span = self.last_s - self.first_s
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0

    @property
    def robot(self):
        """The robot whose channel this is in a cell of several arms ("left" for
        LEFT_CONTROLLER_STATUS, workcell.channels), "" for a shared channel or a single arm's."""
        from workcell.channels import robot_of, split_channel
        return robot_of(split_channel(self.channel)[0])


@dataclasses.dataclass
class LogSummary:
    path: str
    events: int
    duration_s: float
    channels: dict  # name -> ChannelSummary, in order of first appearance
    truncated_offset: int = None
    skipped_bytes: int = 0
    from_log: bool = False  # the types are the log's own (it carries types events)
    notes: list = dataclasses.field(default_factory=list)


def summarize(path):
    """Count the events of each channel with their type (majority fingerprint, named by the
    log's types, else the build's) and times."""
    counts, sizes, first, last = {}, {}, {}, {}
    fingerprints = collections.defaultdict(collections.Counter)
    decoder = LogDecoder(path, _scan=False)
    with EventReader(path) as reader:
        for event in reader.events():
            name = event.channel
            if name == TYPES_CHANNEL:
                decoder.feed(event.data, event.offset)
            counts[name] = counts.get(name, 0) + 1
            sizes[name] = sizes.get(name, 0) + len(event.data)
            first.setdefault(name, event.utime)
            last[name] = event.utime
            fingerprints[name][event.data[:8]] += 1
        start = reader.first_utime or 0
        summary = LogSummary(path=os.fspath(path), events=sum(counts.values()),
                             duration_s=((reader.last_utime or 0) - start) * 1e-6, channels={},
                             truncated_offset=reader.truncated_offset,
                             skipped_bytes=reader.skipped_bytes)
    for name in counts:
        summary.channels[name] = ChannelSummary(
            channel=name, count=counts[name],
            type_name=decoder.name(fingerprints[name].most_common(1)[0][0]), bytes=sizes[name],
            first_s=(first[name] - start) * 1e-6, last_s=(last[name] - start) * 1e-6)
    if not decoder.from_log and summary.channels:
        _require_lcmtypes()            # the names come from the build: say so when it is absent
        decoder.cls(next(iter(fingerprints.values())).most_common(1)[0][0])  # the note, once
    summary.from_log, summary.notes = decoder.from_log, list(decoder.notes)
    return summary


def channels(path):
    """{channel: ChannelSummary} of a log (see summarize)."""
    return summarize(path).channels


@dataclasses.dataclass
class ReplayResult:
    handled: collections.Counter  # channel -> messages passed to a handler
    refused: collections.Counter  # channel -> events that did not decode
    truncated_offset: int = None
    damage: tuple = None  # EventReader.damage: (byte offset, what was wrong) or None
    refusals: list = dataclasses.field(default_factory=list)  # the first few reasons
    notes: list = dataclasses.field(default_factory=list)     # LogDecoder.notes


def paced(events, speed, clock=time.monotonic, sleep=time.sleep):
    """`events` (LogEvents) at the log's pace divided by `speed` (None: as fast as they come), as
    lcm-logplayer plays them: each event is due its logged time after the first one's, divided
    by speed, on the wall clock from the moment the first was yielded; a late event is not
    made up for by hurrying the ones after it past their own due time."""
    wall_start = log_start = None
    for event in events:
        if speed is not None:
            if wall_start is None:
                wall_start, log_start = clock(), event.utime
            ahead = (event.utime - log_start) * 1e-6 / speed - (clock() - wall_start)
            if ahead > 0:
                sleep(ahead)
        yield event


def replay_to_python(path, handlers, channels_regex=None, speed=None, default_handler=None,
                     with_log_time=False):
    """Call `handlers[channel](msg)` for each event of the log, in log order, offline.

    Each event is decoded by its fingerprint, with the definition the log's types events give of
    it (they come before the messages they describe), else this build's; undecodable ones are
    counted in `refused` (the first reasons in `refusals`) and skipped. The types events
    themselves reach only a handler named for TYPES_CHANNEL, never `default_handler`.
    `channels_regex` (a full-match regex) restricts the channels; `default_handler`, if given, is
    called as `default_handler(channel, msg)` for channels without a handler.
    With `with_log_time`, every handler gets the event's log timestamp too, `handler(msg,
    log_utime)` and `default_handler(channel, msg, log_utime)`: when lcm-logger received the
    message (µs, the logger's clock), which is not the message's own `msg.utime` (the sender's,
    simulated time under emulation).
    `speed` None replays as fast as possible, 1.0 at the logged pace, 2.0 twice as fast.
    Exceptions from the handlers propagate (offline, a handler bug should stop the replay).
    """
    if speed is not None and not speed > 0:
        raise ValueError("speed must be a positive factor or None, not %r" % (speed,))
    pattern = re.compile(channels_regex) if channels_regex else None

    def wanted(channel):
        if channel == TYPES_CHANNEL:
            return True
        if pattern is not None and not pattern.fullmatch(channel):
            return False
        return channel in handlers or default_handler is not None

    result = ReplayResult(collections.Counter(), collections.Counter())
    decoder = LogDecoder(path, _scan=False)
    classes = {}                       # fingerprint -> class or None: one lookup per type, not per message

    def refuse(event, reason):
        result.refused[event.channel] += 1
        if len(result.refusals) < MAX_REASONS:
            result.refusals.append(reason)

    with EventReader(path) as reader:
        for event in paced(reader.events(wanted), speed):
            if event.channel == TYPES_CHANNEL:
                decoder.feed(event.data, event.offset)
                classes.clear()        # a type described now decodes by its description from here
                if TYPES_CHANNEL not in handlers or (pattern is not None and not pattern.fullmatch(event.channel)):
                    continue
            fingerprint = event.data[:8]
            try:
                cls = classes[fingerprint]
            except KeyError:
                cls = classes[fingerprint] = decoder.cls(fingerprint)
            if cls is None:
                refuse(event, decoder.unknown(fingerprint, event.channel,
                                              "event %d (byte %d)" % (event.eventnum, event.offset)))
                continue
            try:
                msg = logtypes.decode_message(event.data, cls)
            except ValueError as error:
                refuse(event, "%s: %s" % (_where(path, event.channel, event), error))
                continue
            arguments = (msg, event.utime) if with_log_time else (msg,)
            handler = handlers.get(event.channel)
            if handler is not None:
                handler(*arguments)
            else:
                default_handler(event.channel, *arguments)
            result.handled[event.channel] += 1
        result.truncated_offset = reader.truncated_offset
        result.damage = reader.damage
    result.notes = list(decoder.notes)
    return result


# ---- python -m workcell.logfile ----------------------------------------------------------------

@contextlib.contextmanager
def printed_warnings(stream=None):
    """Print the warnings of the block (a cut log, skipped bytes, undecodable events) at its end.

    For command lines: each becomes a `warning: ...` line on stderr, also when the block fails.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        finally:
            for warning in caught:
                print("warning: %s" % warning.message, file=stream or sys.stderr)


def _print_summary(summary):
    print("%s: %d events over %.3f s, decoded by %s" % (summary.path, summary.events, summary.duration_s,
                                                       "the log's own types" if summary.from_log
                                                       else "this build's types"))
    rows = [("channel", "type", "count", "rate [Hz]", "first [s]", "last [s]", "bytes")]
    channels = list(summary.channels.values())
    robots = any(ch.robot for ch in channels)
    if robots:
        # a cell of several arms: a robot column, the shared channels first, then robot by robot
        rows = [("robot",) + rows[0]]
        channels.sort(key=lambda ch: ch.robot)      # stable: each group in order of appearance
    for ch in channels:
        row = (ch.channel, ch.type_name, str(ch.count), "%.1f" % ch.rate_hz,
               "%.3f" % ch.first_s, "%.3f" % ch.last_s, str(ch.bytes))
        rows.append(((ch.robot or "-",) + row) if robots else row)
    texts = 3 if robots else 2                         # left-aligned columns
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  ".join(cell.ljust(width) if i < texts else cell.rjust(width)
                        for i, (cell, width) in enumerate(zip(row, widths))).rstrip())


def _print_channel(channel):
    print("%s on %s: %d messages of %s over %.3f s"
          % (channel.path, channel.channel, len(channel), channel.msg_cls.__name__,
             (channel.times[-1] - channel.times[0]) if len(channel) else 0.0))
    if channel.refused:
        print("%d events did not decode (first: %s)" % (channel.refused, channel.refusals[0]))
    print("fields: " + ", ".join(field_names(channel.msg_cls)))


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m workcell.logfile",
        description="Summarise an lcm-logger file (channels, types, counts, rates), or write one "
                    "channel's fields as CSV. Reads the file only; no LCM traffic.")
    parser.add_argument("log", help="the lcm-logger file")
    parser.add_argument("--channel", help="one channel: its type and fields, or with --csv its "
                                          "messages")
    parser.add_argument("--type", dest="type_name", metavar="NAME",
                        help="read the channel as this type, the log's own definition of it if it "
                             "has one, else this build's (default: from the fingerprint)")
    parser.add_argument("--csv", metavar="OUT", help="write the channel's messages to this CSV "
                                                     "file (needs --channel)")
    parser.add_argument("--fields", metavar="F1,F2",
                        help="comma-separated fields for --csv, e.g. joint_position,"
                             "tcp_pose.position (default: every numeric and text field)")
    args = parser.parse_args(argv)
    if (args.csv or args.fields) and not args.channel:
        parser.error("--csv and --fields need --channel")
    with printed_warnings():
        try:
            status = _run(args)
        except LogError as error:
            print("error: %s" % error, file=sys.stderr)
            status = 1
    return status


def _named_type(path, name):
    """The class of the type `name` ('wrench_t' or 'workcell.wrench_t'): the log's own definition
    of it if the log has one, else the build's; LogError listing the names known."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogTypesWarning)
        decoder = LogDecoder(path)
    for fingerprint, t in decoder.types.items():
        if name in (t.name, t.short_name) and decoder.cls(fingerprint) is not None:
            return decoder.cls(fingerprint)
    types = _require_lcmtypes().TYPES
    found = types.get(name.rsplit(".", 1)[-1]) if name.startswith("workcell.") or "." not in name else None
    if found is None:
        known = sorted({t.short_name for t in decoder.types.values()} | set(types))
        raise LogError("no type %r in the log or this build; types: %s" % (name, ", ".join(known)))
    return found


def _run(args):
    if os.path.isfile(args.log) and os.path.getsize(args.log) == 0:  # as tools/workcell replay says
        raise LogError("%s is empty: the logger recorded no message" % args.log)
    if not args.channel:
        _print_summary(summarize(args.log))
        return 0
    msg_cls = None
    if args.type_name:
        msg_cls = _named_type(args.log, args.type_name)
    channel = read_channel(args.log, args.channel, msg_cls)
    if not args.csv:
        _print_channel(channel)
        return 0
    fields = [f.strip() for f in args.fields.split(",") if f.strip()] if args.fields else None
    channel.to_csv(args.csv, fields)
    print(args.csv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
