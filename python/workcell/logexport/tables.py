"""workcell.logexport.tables: a log as columns — one numpy array (npz) or one CSV table per
channel and field, every row a message, on the log's time axis in seconds.

    export_npz("run.lcm", "run.npz")     keys "CHANNEL/field.path": np.load("run.npz")["HDD_WRENCH/force"]
    export_csv("run.lcm", "run_csv/")    run_csv/HDD_WRENCH.csv: a column per field element ("force[0]")

Each channel's columns are its time columns, then every leaf field of its type (nested messages
expanded as "tcp_pose.position", arrays kept whole in the npz and one column per element in the CSV):

    log_time_s   when the logger recorded the message, s since the log's first event (one axis
                 for every channel; `_log/start_utime` in the npz, the summary line, is its origin)
    log_utime    the same, µs as logged (int64, exact)
    utime_s      the message's own `utime` in s, where its type has one (the sender's clock:
                 simulated time under emulation); the `utime` field itself stays as int64 µs

The columns come from workcell.logfile (LogIndex.columns: the messages sliced many at a time by their
generated layout). What that reader cannot give as one column is read message by message with the
generated decoder:
- a variable-length array whose length changes between messages (the markers of mocap_t) and
  the fields of arrays of messages ("obstacles.radius"): padded to the channel's longest with NaN
  (numbers, then float64) or "" (text); the message's own count field (num_markers,
  num_obstacles) says how many are real. Named in the summary;
- the channels of big flat messages (16 kB and more: clouds, depth images), by decode_flat;
- strings are text: str arrays in the npz, text cells in the CSV.
Not exported, named in the summary: channels of a type neither the log describes nor this build
knows (by fingerprint), the types event channel (workcell.logtypes: the .lcm texts, not a table),
binary payloads (variable-length byte arrays: an encoded image's data, a command's mac), and on
channels of big messages (clouds, images, depth images) every variable-length array (xyz, rgb,
data); their other fields are exported.
A damaged log (a cut tail, a bad header) is exported up to the damage, which the summary names.
Untrusted bytes: a message that does not decode is left out of its channel's table and counted.
"""
from __future__ import annotations

import collections
import csv
import dataclasses
import os
import re
import warnings
from pathlib import Path

import numpy as np

from workcell import logfile, logtypes
from workcell.files import atomic_path
from workcell.lcm_tools import ToolError
from workcell.logtypes import PRIMITIVES, TYPES_CHANNEL

TIME_COLUMNS = ("log_time_s", "log_utime", "utime_s")
# A channel whose messages are this big is a binary stream (clouds, images): its payload stays out.
BIG_MESSAGE_BYTES = logfile.FLAT_DECODE_BYTES
_WIRE = {"int8_t": np.int8, "int16_t": np.int16, "int32_t": np.int32, "int64_t": np.int64,
         "float": np.float32, "double": np.float64, "boolean": np.bool_, "byte": np.uint8}
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")


@dataclasses.dataclass
class ChannelTable:
    """The columns of one channel: {name: array with a row per exported message}, in order."""
    channel: str
    type_name: str
    columns: dict
    notes: list = dataclasses.field(default_factory=list)

    @property
    def rows(self):
        return len(self.columns["log_utime"])

    @property
    def fields(self):
        return [name for name in self.columns if name not in TIME_COLUMNS]


@dataclasses.dataclass
class LogTables:
    """A whole log as ChannelTables, with what was left out (channel -> why) and the damage."""
    path: str
    start_utime: int
    tables: dict
    skipped: dict
    notes: list
    damage: str | None = None


# ---- the types ---------------------------------------------------------------------------------

def _nested(typename):
    """The generated class of a nested message type as a class names it ("workcell.pose_t", or
    a log's own), None for a primitive."""
    return None if typename in PRIMITIVES else logtypes.nested_class(typename)


@dataclasses.dataclass(frozen=True)
class _Field:
    name: str        # "tcp_pose.position", "positions", "obstacles.radius"
    typename: str    # its primitive type
    variable: bool   # its shape depends on a count in the message (its own or an enclosing array's)
    mapped: bool     # inside an array of messages (or an array of strings): read message by message
    own_count: bool  # its own array's length is a count in the message

    @property
    def payload(self):
        """A variable-length byte array: a binary blob (an encoded image, a MAC), not a column."""
        return self.typename == "byte" and self.own_count


def _plan(cls, prefix="", in_array=False, variable=False):
    """Every leaf field of `cls`, nested messages expanded."""
    out = []
    for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        dims = tuple(dims or ())
        own = any(isinstance(d, str) for d in dims)
        nested = _nested(typename)
        if nested is not None:
            out += _plan(nested, f"{prefix}{name}.", in_array or bool(dims), variable or own)
        else:
            out.append(_Field(prefix + name, typename, variable or own,
                              in_array or (typename == "string" and bool(dims)), own))
    return out


# ---- the columns -------------------------------------------------------------------------------

def _get(obj, parts):
    """The value at a dotted path, mapped over arrays of messages."""
    if isinstance(obj, (list, tuple)):
        return [_get(element, parts) for element in obj]
    value = getattr(obj, parts[0])
    return value if len(parts) == 1 else _get(value, parts[1:])


def _as_array(value, typename):
    if isinstance(value, (bytes, bytearray)):
        return np.frombuffer(bytes(value), np.uint8)
    if typename == "byte" and isinstance(value, (list, tuple)) and value and isinstance(value[0], (bytes, bytearray)):
        return np.stack([np.frombuffer(bytes(v), np.uint8) for v in value])
    if typename == "string":
        return np.asarray(value, dtype=str)
    return np.asarray(value, dtype=_WIRE[typename])


def _stack(values, typename, field, padded):
    """One column from per-message arrays: stacked, or padded to the longest (NaN / ""; the field
    and its range of lengths then added to `padded`)."""
    shapes = {v.shape for v in values}
    if len(shapes) <= 1:
        return np.stack(values) if values else np.empty((0,), _WIRE.get(typename, str))
    ndim = max(len(s) for s in shapes)
    full = tuple(max((s[i] if i < len(s) else 0) for s in shapes) for i in range(ndim))
    text = typename == "string"
    column = np.full((len(values),) + full, "" if text else np.nan, dtype=object if text else np.float64)
    for row, v in enumerate(values):
        if v.ndim != ndim:
            continue                     # an empty array of messages: all padding
        column[(row,) + tuple(slice(0, n) for n in v.shape)] = v
    sizes = sorted({s[0] if s else 0 for s in shapes})
    padded.append(f"{field} ({sizes[0]}-{sizes[-1]})")
    return column.astype(str) if text else column


def _by_message(index, channel, cls, fields, notes):
    """(rows kept, {field: column}) decoded message by message; a message that does not decode
    is left out and counted."""
    rows, messages, refused = [], [], []
    for i in range(len(index.channel(channel))):
        try:
            messages.append(index.message(channel, i, cls))
            rows.append(i)
        except logfile.LogError as error:
            refused.append(str(error))
    if refused:
        notes.append(f"{len(refused)} message(s) did not decode and were left out (first: {refused[0]})")
    columns, padded = {}, []
    for f in fields:
        parts = f.name.split(".")
        values = [_as_array(_get(m, parts), f.typename) for m in messages]
        columns[f.name] = _stack(values, f.typename, f.name, padded)
    if padded:
        notes.append("lengths vary, padded to the longest with NaN or empty text: " + ", ".join(padded))
    return np.array(rows, dtype=np.int64), columns


def _channel_table(index, channel, cls):
    """The ChannelTable of one channel of type `cls`."""
    found = index.channel(channel)
    notes = []
    plan = _plan(cls)
    big = len(found) and float(np.median(found.sizes)) >= BIG_MESSAGE_BYTES
    # Binary blobs always, and on a big channel (clouds, images) every array whose length is a
    # count in the message: the payload, not columns.
    payload = [f for f in plan if f.payload or (big and (f.own_count or f.typename == "byte"))]
    if payload:
        size = f" (messages of {int(np.median(found.sizes)):,} bytes)" if big else ""
        notes.append(f"payload not exported{size}: " + ", ".join(f.name for f in payload))
        plan = [f for f in plan if f not in payload]
    sliced = [f for f in plan if not f.mapped]
    mapped = [f for f in plan if f.mapped]
    rows, one_by_one = np.arange(len(found)), False
    if big and logfile.flat_type(cls):
        # A cloud or an image: its layout changes with every message, and the column reader
        # checks each layout with the generated decoder (tens of ms a cloud); decode_flat
        # (LogIndex.message) reads one in a fraction of a millisecond.
        one_by_one = True
    else:
        try:
            columns = index.columns(channel, [f.name for f in sliced], cls) if sliced else {}
        except logfile.LogError as error:
            # Lengths that change, or messages that do not decode: the generated decoder, one by one.
            reason = str(error).split(": ", 1)[-1]
            notes.append("read message by message (%s)" % (reason if len(reason) <= 120 else reason[:117] + "..."))
            one_by_one = True
    if one_by_one:
        rows, columns = _by_message(index, channel, cls, plan, notes)
        mapped = []
    if mapped:
        kept, more = _by_message(index, channel, cls, mapped, notes)
        if len(kept) != len(rows):   # some did not decode: keep only the rows both readings have
            keep = np.isin(rows, kept)
            columns = {name: values[keep] for name, values in columns.items()}
            rows = rows[keep]
            more = {name: values[np.isin(kept, rows)] for name, values in more.items()}
        columns.update(more)
    ordered = {"log_time_s": found.times[rows], "log_utime": found.utime[rows]}
    if "utime" in columns:
        ordered["utime_s"] = columns["utime"].astype(np.int64) * 1e-6
    for f in plan:
        ordered[f.name] = columns[f.name]
    return ChannelTable(channel, cls.__name__, ordered, notes)


def read_tables(log):
    """Every channel of `log` as a ChannelTable (module docstring); LogError when the file is not
    a log. A damaged log gives the tables of the events before the damage, and says where."""
    with warnings.catch_warnings():
        # The damage is in the summary; the index's warnings would say it again, less clearly.
        warnings.simplefilter("ignore", logfile.LogTruncatedWarning)
        warnings.simplefilter("ignore", logfile.LogCorruptWarning)
        warnings.simplefilter("ignore", logfile.LogTypesWarning)   # how it decoded: in the summary too
        return _read_tables(log)


def _read_tables(log):
    with logfile.LogIndex(log) as index:
        decoder = index.decoder      # the log's own types, else the build's (LogDecoder)
        tables, skipped = {}, {}
        for channel in index.channels:
            if channel == TYPES_CHANNEL:
                skipped[channel] = "the log's types (workcell.logtypes), not a table"
                continue
            found = index.channels[channel]
            first, last = index.data(channel, 0)[:8], index.data(channel, len(found) - 1)[:8]
            cls = decoder.cls(last) or decoder.cls(first)
            if cls is None:
                skipped[channel] = (f"a type neither the log describes nor this build knows "
                                    f"(fingerprint {last.hex()})")
                continue
            try:
                tables[channel] = _channel_table(index, channel, cls)
            except logfile.LogError as error:
                skipped[channel] = str(error)
        damage = None
        if index.damage:
            offset, what = index.damage
            damage = (f"the log is damaged at byte {offset} of {index.size} ({what}): exported the "
                      f"{index.events} complete events before it")
        return LogTables(os.fspath(log), int(index.start_utime or 0), tables, skipped, list(decoder.notes), damage)


def _read(log):
    try:
        return read_tables(log)
    except logfile.LogError as error:
        raise ToolError(str(error)) from None


# ---- the files -----------------------------------------------------------------------------------

def _summary(kind, out, tables):
    lines = [f"{kind} {out}: {len(tables.tables)} channel(s), "
             f"{sum(len(t.fields) for t in tables.tables.values())} field(s); times in s: log_time_s "
             f"(since the log's first event, utime {tables.start_utime}), utime_s (each message's own)"]
    for table in tables.tables.values():
        line = f"  {table.channel} ({table.type_name}): {table.rows} row(s), {len(table.fields)} field(s)"
        lines.append(line + ("; " + "; ".join(table.notes) if table.notes else ""))
    for channel, why in tables.skipped.items():
        lines.append(f"  skipped {channel}: {why}")
    lines += [f"  note: {n}" for n in tables.notes]
    if tables.damage:
        lines.append(f"  {tables.damage}")
    return "\n".join(lines)


def export_npz(log, out):
    """Write `log` as a numpy archive: one array per channel and field, key "CHANNEL/field"
    (and "CHANNEL/log_time_s", "CHANNEL/log_utime", "CHANNEL/utime_s"), "_log/start_utime" the
    log's first event (µs). Returns the summary (what was written, skipped, the damage)."""
    tables = _read(log)
    arrays = {"_log/start_utime": np.int64(tables.start_utime)}
    for table in tables.tables.values():
        for name, values in table.columns.items():
            arrays[f"{table.channel}/{name}"] = values
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(out) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
    except OSError as error:
        raise ToolError(f"cannot write {out}: {error.strerror}") from None
    return _summary("wrote", out, tables)


def csv_name(channel):
    """The file name of a channel's table: the channel with characters unsafe in file names as _."""
    return _UNSAFE.sub("_", channel) + ".csv"


def _write_csv(path, table):
    labels, columns = [], []
    for name, values in table.columns.items():
        labels += logfile._column_labels(name, values.shape[1:])
        columns.append(values.reshape(len(values), -1))
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(labels)
        for row in range(table.rows):
            cells = []
            for values in columns:
                cells.extend(logfile._cell(v) for v in values[row])
            writer.writerow(cells)


def export_csv(log, folder):
    """Write `log` as CSV tables in `folder` (made if missing): CHANNEL.csv per channel (csv_name),
    a column per time and field element. Returns the summary."""
    tables = _read(log)
    folder = Path(folder)
    names = collections.Counter(csv_name(c) for c in tables.tables)
    clash = [n for n, k in names.items() if k > 1]
    if clash:
        raise ToolError(f"channels {', '.join(clash)} would share a file name in {folder}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for table in tables.tables.values():
            _write_csv(folder / csv_name(table.channel), table)
    except OSError as error:
        raise ToolError(f"cannot write into {folder}: {error.strerror}") from None
    return _summary("wrote", folder, tables)
