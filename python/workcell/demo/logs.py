"""The demo's logs part: the run's record kept readable for years — every log carries its message
types, decodes by them, and opens in the tools the field uses (docs/tools.md, "log" and "Logs in
other tools").

1. The log. The cell part's log (RUN_DIR/demo-*.lcmlog, recorded by tools/workcell log through
   launch/demo.yaml); with `--only logs`, a log of its own: a lockstep cell recorded while the arm
   makes one joint move. Rows: the log starts with a types event and its types describe every
   channel's fingerprint (workcell.logfile.LogDecoder); every message decodes by the log's own
   definitions, none by the build's.
2. MCAP (workcell.logexport.mcap): the export's speed and size against the log, the `mcap`
   reader's view of it (a `workcell.<type>` schema with encoding "lcm" per channel, the message
   count per channel equal to the log's), Foxglove's schemas in the viewable layer, and the log
   imported back byte for byte.
3. numpy (workcell.logexport.tables): CONTROLLER_STATUS's joints in the npz equal to
   `logfile.read_columns` of the log.
4. LeRobot (workcell.logexport.lerobot): the learning part's demonstrations (RUN_DIR/learning/demos)
   as a LeRobot v3.0 dataset, read back with pyarrow; without them (`--only logs`) the row says so
   and is not counted as a figure.

The export's speed is counted in events per second, against half the bench's pace: the cell's
log holds small messages only, while the issue's 50 MB/s is for a log with the Kinect's cloud,
which `tools/workcell bench log-export` measures.
"""
from __future__ import annotations

import filecmp
import json
import time
from collections import Counter
from pathlib import Path

from workcell.demo.part import Row

# The export's pace is set by its events, not its bytes (the Writer's work per message in Python):
# the bench's 10-minute log with a 30 Hz cloud exports 2.5 M events at 24k/s, which is 53 MB/s.
# The demo's cell log has no camera: its figure is events per second, against half the bench's.
DEMO_RATE_GOAL_EVENTS = 12_000
FOXGLOVE_SCHEMAS = ("foxglove.FrameTransforms", "foxglove.SceneUpdate")
MOVE_RAD = 0.3
CELL_OVERRIDES = {"max_speed": 1, "lockstep_timeout_ms": 200}


def the_log(ctx, workdir: Path):
    """(path, what it is): the cell part's log, else one recorded here."""
    found = sorted(ctx.run_dir.glob("demo-*.lcmlog"))
    if found:
        return found[-1], "the cell part's log"
    from workcell import lcmtypes, paths
    from workcell.cell import LockstepCell

    CMD = lcmtypes.controller_command_t
    overrides = dict(CELL_OVERRIDES, scene_file=paths.scene("empty_cell"))
    with LockstepCell(overrides=overrides, workdir=workdir / "cell", name="logs_demo", record_dir=workdir) as cell:
        c = cell.controller
        c.wait_ready(settle=0.3)
        goal = c.joints()
        goal[0] += MOVE_RAD
        c.run_to_done(c.command(CMD.MODE_JOINT_TARGET, joint_target=list(goal)), sim_timeout=10.0)
        c.wait_sim(0.3)
        path = cell.log_path
    return path, "a joint move recorded here"


def types_rows(log: Path):
    """Step 1: the types event first, every channel described, every message decoded by the log's
    own types."""
    import warnings

    from workcell import logtypes
    from workcell.logfile import EventReader, LogDecoder

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        decoder = LogDecoder(log)
        first, fingerprints, decoded, by_build, failed = None, {}, 0, 0, 0
        with EventReader(log) as reader:
            for event in reader.events():
                if first is None:
                    first = event.channel
                if event.channel in (logtypes.TYPES_CHANNEL, "LCM_SELF_TEST"):
                    continue                 # the types themselves; LCM's own socket check
                fp = bytes(event.data[:8])
                fingerprints.setdefault(fp, set()).add(event.channel)
                cls = decoder.cls(fp)
                if cls is None:
                    failed += 1
                    continue
                try:
                    cls.decode(event.data)
                    decoded += 1
                except Exception:
                    failed += 1
                if fp not in decoder.types:
                    by_build += 1
    described = fingerprints
    missing = [fp.hex() for fp in described if fp not in decoder.types]
    channels = sorted({c for chans in described.values() for c in chans})
    return [
        ("logs: the log starts with its types event", first or "an empty log", logtypes.TYPES_CHANNEL,
         first == logtypes.TYPES_CHANNEL),
        (f"logs: {len(channels)} channels' types carried by the log", f"{len(described) - len(missing)}/{len(described)} types",
         "all", not missing and bool(described)),
        ("logs: messages decoded by the log's own types", f"{decoded} ({by_build} by the build's, {failed} failed)",
         "all, 0 by the build's", failed == 0 and by_build == 0 and decoded > 0),
    ], len(caught)


def mcap_rows(log: Path, workdir: Path):
    """Step 2: export, read with the mcap reader, import back."""
    from mcap.reader import make_reader

    from workcell.logexport.mcap import export_mcap, import_mcap
    from workcell.logfile import EventReader

    out = workdir / (log.stem + ".mcap")
    start = time.monotonic()
    export_mcap(log, out)
    seconds = time.monotonic() - start
    size, exported = log.stat().st_size, out.stat().st_size
    with EventReader(log) as reader:
        logged = Counter(e.channel for e in reader.events())
    events = sum(logged.values())
    rate = events / max(seconds, 1e-9)
    rows = [("logs: MCAP export, both layers (zstd, indexed)",
             f"{rate / 1e3:.0f}k events/s ({size / 1e6 / max(seconds, 1e-9):.0f} MB/s)", f">= {DEMO_RATE_GOAL_EVENTS / 1e3:.0f}k events/s",
             rate >= DEMO_RATE_GOAL_EVENTS),
            ("logs: MCAP file size / the log's", f"{exported / size:.2f}", "<= 1", exported <= size)]

    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = summary.statistics.channel_message_counts
    raw, foxglove = Counter(), set()
    schemas_ok = True
    for cid, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        if channel.message_encoding == "lcm":
            raw[channel.topic] += counts.get(cid, 0)
            if channel.metadata.get("lcm_type", "unknown") != "unknown":
                schemas_ok &= bool(schema and schema.name.startswith("workcell.") and schema.encoding == "lcm")
        elif schema is not None and schema.name.startswith("foxglove."):
            foxglove.add(schema.name)
    same = raw == logged
    rows.append(("logs: mcap reader: lcm schemas, messages per channel", f"{len(raw)} channels, {sum(raw.values())} msgs"
                 + ("" if same else " (differ)"), f"{len(logged)}, {sum(logged.values())}, workcell.<type>",
                 same and schemas_ok))
    rows.append(("logs: viewable layer in Foxglove's schemas", ", ".join(sorted(s.split('.')[1] for s in foxglove)) or "none",
                 " + ".join(s.split(".")[1] for s in FOXGLOVE_SCHEMAS), all(s in foxglove for s in FOXGLOVE_SCHEMAS)))

    back = workdir / (log.stem + ".imported.lcmlog")
    import_mcap(out, back)
    identical = filecmp.cmp(log, back, shallow=False)
    rows.append(("logs: MCAP -> LCM log, against the original", "byte-identical" if identical else "differs",
                 "byte-identical", identical))
    return rows, out


def npz_rows(log: Path, workdir: Path):
    """Step 3: the npz's joints against read_columns."""
    import numpy as np

    from workcell import logfile
    from workcell.logexport.tables import export_npz

    out = workdir / (log.stem + ".npz")
    export_npz(log, out)
    with np.load(out) as npz:
        exported = npz["CONTROLLER_STATUS/joint_position"]
        times = npz["CONTROLLER_STATUS/log_time_s"]
    direct = logfile.read_columns(log, "CONTROLLER_STATUS", ["joint_position"])["joint_position"]
    same = exported.shape == direct.shape and np.array_equal(exported, direct)
    return [("logs: npz CONTROLLER_STATUS joints = read_columns", f"{len(exported)} rows, {times[-1] - times[0]:.1f} s"
             + ("" if same else " (differ)"), "equal", same and len(exported) > 0)]


def lerobot_rows(ctx, workdir: Path):
    """Step 4: the learning part's demonstrations as a LeRobot dataset, read back."""
    demos = ctx.run_dir / "learning" / "demos"
    if not (demos / "index.yaml").exists():
        ctx.notes.append("logs: no demonstration set in this run (the learning part makes one): "
                         "the LeRobot export was not shown")
        return []
    import pyarrow.parquet as pq

    from workcell.logexport.lerobot import export_lerobot

    out = workdir / "demos.lerobot"
    export_lerobot([demos], out)
    info = json.loads((out / "meta" / "info.json").read_text())
    frames = sum(pq.read_metadata(p).num_rows for p in sorted((out / "data").rglob("*.parquet")))
    episodes = sum(pq.read_metadata(p).num_rows for p in sorted((out / "meta" / "episodes").rglob("*.parquet")))
    ok = (info.get("codebase_version") == "v3.0" and episodes == info.get("total_episodes") > 0
          and frames == info.get("total_frames") > 0)
    return [("logs: demonstrations as a LeRobot v3.0 dataset (pyarrow)", f"{episodes} episodes, {frames} frames",
             "= info.json", ok)]


def run(ctx) -> list[Row]:
    workdir = ctx.run_dir / "logs"
    workdir.mkdir(parents=True, exist_ok=True)
    log, what = the_log(ctx, workdir)
    rows, _ = types_rows(log)
    more, mcap_path = mcap_rows(log, workdir)
    rows += more
    rows += npz_rows(log, workdir)
    rows += lerobot_rows(ctx, workdir)
    ctx.notes.append(f"logs: {what}: {log}; its MCAP export {mcap_path} opens in Foxglove or Lichtblick "
                     "(open local file; the /view/ topics in the 3D panel)")
    return rows
