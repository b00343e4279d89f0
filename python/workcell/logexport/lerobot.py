"""workcell.logexport.lerobot: a demonstration set as a LeRobot dataset (its v3.0 layout), the
form in which the robot-learning community shares demonstrations (LeRobot, rerun, the Hub).

    export_lerobot(["demos"], "demos.lerobot")     # a set folder (index.yaml) and/or its logs

Each demonstration log is one episode, read by the learner's own reader
(workcell.learning.pipeline.read_demonstration), so the dataset holds exactly what `tools/workcell
learn` sees: motion capture (960 Hz) and the F/T wrench (1 kHz) binned onto one grid of simulated
time at pipeline.RATE_HZ (100 Hz, the dataset's fps; the logs are not uniform, this grid is), the
device's weight and inertia taken out. Per frame:

    observation.state  float32 (13,)  TCP position (base_link, m), orientation (quaternion w x y z),
                                      the contact wrench at the TCP in tool axes (N, N m)
    action             float32 (6,)   the demonstrated twist of the TCP in tool axes (m/s, rad/s)
    phase              int64 (1,)     the DEMO_PHASE label (ground truth) of the frame
    timestamp, frame_index, episode_index, index, task_index    LeRobot's own columns

The demonstration device has no joints, so there are no joint positions in the state. Tasks are the
task with its phase, "insertion: approach" ... "grinding: lift" (meta/tasks.parquet), one per frame
by its phase label; every episode lists the tasks it passes through. The episodes table carries
beside LeRobot's columns the log's file name, the task, the demonstration's number and whether it is
one of the learner's labelled training demonstrations (`labelled`). The phase labels are exported for
every demonstration: the learner itself reads those of the others only to score its decomposition.

Layout (LeRobot's v3.0, written with pyarrow):
    meta/info.json                              codebase_version, fps, features, totals, path templates
    meta/stats.json                             min, max, mean, std, count, quantiles per feature
    meta/tasks.parquet                          task (the index, as pandas writes it) -> task_index
    meta/episodes/chunk-000/file-000.parquet    an episode per row: length, tasks, its frame range
    data/chunk-000/file-000.parquet             the frames (a new file past DATA_FILE_MB)

A log that cannot be read is left out and named in the summary; the dataset is written into a
temporary folder beside DIR and renamed to DIR once complete.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import warnings
from pathlib import Path

import numpy as np

from workcell import logfile, paths
from workcell.lcm_tools import ToolError

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000          # files per chunk folder (LeRobot's default)
DATA_FILE_MB = 100          # a data file is closed past this size (LeRobot's default)
VIDEO_FILE_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
ROBOT_TYPE = "workcell_hdd"  # the human demonstration device
STATE_NAMES = ["x", "y", "z", "qw", "qx", "qy", "qz", "fx", "fy", "fz", "tx", "ty", "tz"]
ACTION_NAMES = ["vx", "vy", "vz", "wx", "wy", "wz"]
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
TASK_CODES = {0: "insertion", 1: "grinding"}   # phase_label_t.task


def _pyarrow():
    import pyarrow
    import pyarrow.parquet
    return pyarrow, pyarrow.parquet


def _pipeline():
    from workcell.learning import pipeline
    return pipeline


# ---- the demonstrations ------------------------------------------------------------------------

def _set_entries(folder, pipeline):
    """[(DemoEntry, scene file)] of a set folder's index.yaml."""
    header, entries = pipeline.read_index(folder)
    index = Path(folder) / "index.yaml"
    return [(e, pipeline.scene_of(header, e.task, index)) for e in entries]


def _log_entry(path, pipeline):
    """(DemoEntry, scene file) of one log: its entry in the index.yaml beside it, else task and
    number from its DEMO_PHASE (and the generator's scene for that task), not labelled."""
    path = Path(path)
    if (path.parent / "index.yaml").exists():
        try:
            for entry, scene in _set_entries(path.parent, pipeline):
                if entry.path.resolve() == path.resolve():
                    return entry, scene
        except pipeline.LearnError:
            pass                         # a bad index beside it: read the log on its own
    try:
        phases = logfile.read_columns(path, {"DEMO_PHASE": ["task", "demonstration"]})["DEMO_PHASE"]
    except logfile.LogError as error:
        raise pipeline.LearnError(str(error)) from None
    code = int(phases["task"][0])
    if code not in TASK_CODES:
        raise pipeline.LearnError(f"{path}: DEMO_PHASE names task {code}, neither insertion (0) nor grinding (1)")
    from workcell.demonstration.generate import SCENES
    task = TASK_CODES[code]
    entry = pipeline.DemoEntry(path=path, task=task, number=int(phases["demonstration"][0]), labelled=False)
    return entry, paths.ROOT / "sim_bridge" / "scenes" / f"{SCENES[task]}.yaml"


def _phases(entry, demo):
    """(phase index, phase name) per frame of `demo` from its DEMO_PHASE, as the learner splits a
    demonstration (Demonstration.split_samples): a phase's first frame is the one nearest its start,
    within half a frame; frames before the first start are in the first phase."""
    try:
        labels = logfile.read_columns(entry.path, {"DEMO_PHASE": ["utime", "phase", "phase_name"]})["DEMO_PHASE"]
    except logfile.LogError as error:
        raise _pipeline().LearnError(str(error)) from None
    starts = sorted({(int(u), int(p), str(n)) for u, p, n in
                     zip(labels["utime"], labels["phase"], labels["phase_name"])})
    begins = np.array([u * 1e-6 for u, _, _ in starts]) - demo.start_s - 0.5 / demo.rate
    which = np.clip(np.searchsorted(begins, demo.times, side="right") - 1, 0, len(starts) - 1)
    return np.array([starts[k][1] for k in which], dtype=np.int64), [starts[k][2] for k in which]


def _episode(entry, scene, devices, pipeline):
    """The frames of one demonstration: {"state", "action", "phase", "phase_name"}, or LearnError."""
    if scene not in devices:
        devices[scene] = pipeline.device_from_scene(scene)
    demo = pipeline.read_demonstration(entry, devices[scene])
    state = np.hstack([demo.tcp_position, _quaternions(demo.tcp_rotation), demo.wrench_tool]).astype(np.float32)
    phase, names = _phases(entry, demo)
    return {"state": state, "action": demo.twist_tool.astype(np.float32), "phase": phase, "phase_name": names}


def _quaternions(R):
    """(n, 3, 3) rotations -> (n, 4) unit quaternions w x y z with w >= 0 (as workcell.geometry's
    matrix_quaternion, scipy's conversion, for many at once)."""
    from scipy.spatial.transform import Rotation
    xyzw = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    q = np.hstack([xyzw[:, 3:], xyzw[:, :3]])
    q[q[:, 0] < 0] *= -1
    return q


# ---- the dataset ---------------------------------------------------------------------------------

def _features():
    return {
        "observation.state": {"dtype": "float32", "shape": [len(STATE_NAMES)], "names": STATE_NAMES},
        "action": {"dtype": "float32", "shape": [len(ACTION_NAMES)], "names": ACTION_NAMES},
        "phase": {"dtype": "int64", "shape": [1], "names": None},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }


def _stats(values):
    """LeRobot's statistics of one feature over frames: (n,) or (n, k) values -> {stat: list}."""
    values = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    out = {"min": values.min(axis=0), "max": values.max(axis=0), "mean": values.mean(axis=0),
           "std": values.std(axis=0), "count": np.array([len(values)])}
    for name, q in QUANTILES.items():
        out[name] = np.quantile(values, q, axis=0)
    return {name: v.tolist() for name, v in out.items()}


def _frame_columns(frames):
    """{feature: (n, ...) array} of a block of frames."""
    return {"observation.state": frames["state"], "action": frames["action"], "phase": frames["phase"],
            "timestamp": frames["timestamp"], "frame_index": frames["frame_index"],
            "episode_index": frames["episode_index"], "index": frames["index"], "task_index": frames["task_index"]}


def _table(pa, columns, features):
    arrays, names = [], []
    for name, values in columns.items():
        feature = features[name]
        dtype = pa.float32() if feature["dtype"] == "float32" else pa.int64()
        values = np.ascontiguousarray(values)
        if feature["shape"] == [1]:
            arrays.append(pa.array(values.reshape(-1), type=dtype))
        else:
            flat = pa.array(values.reshape(-1), type=dtype)
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, feature["shape"][0]))
        names.append(name)
    return pa.Table.from_arrays(arrays, names=names)


def _tasks_table(pa, tasks):
    """meta/tasks.parquet as its readers read it: LeRobot through pandas (the task text is the
    index, pandas' own metadata says so), rerun by the column pandas names an unnamed index
    (__index_level_0__); the text also as a plain `task` column for everyone else."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), type=pa.int64()),
                      "task": pa.array(tasks, type=pa.string()),
                      "__index_level_0__": pa.array(tasks, type=pa.string())})
    column = {"metadata": None}
    pandas_meta = {"index_columns": ["__index_level_0__"],
                   "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                                       "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
                   "columns": [dict(column, name="task_index", field_name="task_index", pandas_type="int64",
                                    numpy_type="int64"),
                               dict(column, name="task", field_name="task", pandas_type="unicode", numpy_type="object"),
                               dict(column, name=None, field_name="__index_level_0__", pandas_type="unicode",
                                    numpy_type="object")],
                   "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.0"}
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _sources(logs, pipeline):
    """([(DemoEntry, scene)], [why left out]) of the inputs: set folders (their index.yaml) and
    single logs, in order, each log once."""
    found, skipped = [], []
    for source in logs:
        source = Path(source)
        try:
            if source.is_dir():
                found += _set_entries(source, pipeline)
            elif source.is_file():
                found.append(_log_entry(source, pipeline))
            else:
                skipped.append(f"{source}: no such file or folder")
        except pipeline.LearnError as error:
            skipped.append(str(error))
    once, seen = [], set()
    for entry, scene in found:
        where = entry.path.resolve()
        if where in seen:
            skipped.append(f"{entry.path}: given twice, exported once")
            continue
        seen.add(where)
        once.append((entry, scene))
    return once, skipped


def export_lerobot(logs, folder):
    """Write the demonstrations of `logs` (set folders with index.yaml and/or demonstration logs)
    as a LeRobot v3.0 dataset in `folder`, which must not exist or be empty. Returns the summary:
    episodes, frames, fps, tasks, and the logs left out with why. ToolError when nothing can be
    exported or the folder cannot be written."""
    pa, pq = _pyarrow()
    pipeline = _pipeline()
    folder = Path(folder)
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise ToolError(f"{folder} exists and is not an empty folder: give a new one for the dataset")
    with warnings.catch_warnings(record=True) as caught:
        # How the logs decoded (their own types, or the build's): once in the summary, not per log.
        warnings.simplefilter("always", logfile.LogTypesWarning)
        sources, skipped = _sources(logs, pipeline)
        episodes, devices = [], {}
        for entry, scene in sources:
            try:
                episodes.append((entry, _episode(entry, scene, devices, pipeline)))
            except pipeline.LearnError as error:
                skipped.append(str(error))
    decoding = _decoding_notes(caught)
    if not episodes:
        raise ToolError("no demonstration could be exported" + (": " + "; ".join(skipped) if skipped else ""))
    # Tasks: each task's phases in their order, insertion first.
    seen = {(e.task, int(p), n) for e, frames in episodes for p, n in zip(frames["phase"], frames["phase_name"])}
    order = {task: k for k, task in enumerate(pipeline.TASKS)}
    keys = sorted(seen, key=lambda key: (order.get(key[0], len(order)), key[0], key[1], key[2]))
    tasks = [f"{task}: {name}" for task, _, name in keys]
    task_index = {key: k for k, key in enumerate(keys)}
    fps = pipeline.RATE_HZ
    features = _features()

    tmp = folder.with_name(f".{folder.name}.{secrets.token_hex(4)}.partial")
    try:
        summary = _write(pa, pq, tmp, episodes, tasks, task_index, fps, features)
        if folder.exists():
            folder.rmdir()               # empty (checked above)
        os.replace(tmp, folder)
    except OSError as error:
        raise ToolError(f"cannot write the dataset {folder}: {error.strerror or error}") from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    counts = {}
    for entry, _ in episodes:
        counts[entry.task] = counts.get(entry.task, 0) + 1
    lines = [f"wrote {folder}: a LeRobot {CODEBASE_VERSION} dataset, {len(episodes)} episode(s) ("
             + ", ".join(f"{n} {t}" for t, n in counts.items()) + f"), {summary['frames']} frames at {fps:g} fps "
             f"(motion capture and wrench binned onto the learner's {fps:g} Hz grid), {len(tasks)} task(s): "
             + ", ".join(tasks),
             "  observation.state: TCP position, quaternion w x y z, contact wrench at the TCP (tool axes); "
             "action: the TCP twist (tool axes); phase: DEMO_PHASE"]
    lines += [f"  note: {note}" for note in decoding]
    lines += [f"  left out: {why}" for why in skipped]
    return "\n".join(lines)


def _decoding_notes(caught):
    """The decoding warnings of many logs as a few lines: each text once, its log named or counted."""
    by_text = {}
    for warning in caught:
        text = str(warning.message)
        path, _, rest = text.partition(": ")
        by_text.setdefault(rest or text, []).append(path)
    return [(f"{paths_[0]}: {text}" if len(set(paths_)) == 1 else f"{len(set(paths_))} logs: {text}")
            for text, paths_ in by_text.items()]


def _write(pa, pq, root, episodes, tasks, task_index, fps, features):
    """The dataset's files under `root`; returns {"frames": total}."""
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    total = 0
    rows_per_file = max(1, int(DATA_FILE_MB * 1024 * 1024 // (4 * (len(STATE_NAMES) + len(ACTION_NAMES) + 1) + 8 * 5)))
    file_index, rows_in_file, writer = 0, 0, None
    episode_rows, all_columns = [], {name: [] for name in features}

    def data_file(table):
        """The writer of the current data file (opened on its first episode)."""
        nonlocal writer
        if writer is None:
            chunk, number = divmod(file_index, CHUNKS_SIZE)
            path = root / DATA_PATH.format(chunk_index=chunk, file_index=number)
            path.parent.mkdir(parents=True, exist_ok=True)
            writer = pq.ParquetWriter(path, table.schema, compression="snappy")
        return writer

    try:
        for k, (entry, frames) in enumerate(episodes):
            n = len(frames["state"])
            if rows_in_file and rows_in_file + n > rows_per_file:   # episodes are not split across files
                writer.close()
                writer, file_index, rows_in_file = None, file_index + 1, 0
            task_of = np.array([task_index[(entry.task, int(p), name)]
                                for p, name in zip(frames["phase"], frames["phase_name"])], dtype=np.int64)
            frames.update(timestamp=(np.arange(n) / fps).astype(np.float32), frame_index=np.arange(n, dtype=np.int64),
                          episode_index=np.full(n, k, dtype=np.int64), index=total + np.arange(n, dtype=np.int64),
                          task_index=task_of)
            columns = _frame_columns(frames)
            table = _table(pa, columns, features)
            data_file(table).write_table(table, row_group_size=n)   # a row group per episode: random access
            for name, values in columns.items():
                all_columns[name].append(values)
            chunk, number = divmod(file_index, CHUNKS_SIZE)
            row = {"episode_index": k, "tasks": [tasks[i] for i in dict.fromkeys(task_of.tolist())], "length": n,
                   "data/chunk_index": chunk, "data/file_index": number,
                   "dataset_from_index": total, "dataset_to_index": total + n,
                   "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                   "log": entry.path.name, "demonstration_task": entry.task, "demonstration": entry.number,
                   "labelled": bool(entry.labelled)}
            for name, values in columns.items():
                for stat, value in _stats(values).items():
                    row[f"stats/{name}/{stat}"] = value
            episode_rows.append(row)
            total += n
            rows_in_file += n
    finally:
        if writer is not None:
            writer.close()
    pq.write_table(pa.Table.from_pylist(episode_rows), root / EPISODES_PATH.format(chunk_index=0, file_index=0),
                   compression="snappy")
    pq.write_table(_tasks_table(pa, tasks), root / "meta" / "tasks.parquet")
    stats = {name: _stats(np.concatenate(parts)) for name, parts in all_columns.items()}
    (root / "meta" / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE, "total_episodes": len(episodes),
            "total_frames": total, "total_tasks": len(tasks), "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_MB, "video_files_size_in_mb": VIDEO_FILE_MB,
            "fps": int(fps) if float(fps).is_integer() else fps, "splits": {"train": f"0:{len(episodes)}"},
            "data_path": DATA_PATH, "video_path": None, "features": features}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2) + "\n")
    return {"frames": total}
