"""tools/workcell demonstrate --export-lerobot (workcell.logexport.lerobot) on a demonstration set
synthesised here with the recorder's channels and types (HDD_MOCAP, HDD_WRENCH, DEMO_PHASE,
SIM_CLOCK; index.yaml as the generator writes it), read back with pyarrow: the episode and frame
counts, the features and their shapes, the tasks with their phases, info.json against the parquet
files, the frames equal to what the learner reads; a damaged log left out and named."""
import json

import lcm
import numpy as np
import pytest
import yaml

pa = pytest.importorskip("pyarrow")
import pyarrow.parquet as pq  # noqa: E402

from workcell import lcmtypes  # noqa: E402

try:
    from workcell import _core  # noqa: F401  (the learner's TCP offset comes from the robot model)
except ImportError:
    pytest.skip("the core is not built", allow_module_level=True)

from workcell.cli import demonstrate, log_export  # noqa: E402
from workcell.learning import pipeline  # noqa: E402
from workcell.lcm_tools import ToolError  # noqa: E402
from workcell.logexport import lerobot  # noqa: E402

START_US = 10_000_000           # simulated time of the first motion-capture frame
LOG_US = 1_700_000_000_000_000  # the logger's clock
PHASES = {"insertion": [(0.0, 0, "approach"), (0.5, 1, "align"), (1.0, 2, "insert"), (1.5, 3, "complete")],
          "grinding": [(0.0, 0, "approach"), (0.4, 1, "glide"), (0.7, 2, "press"), (1.0, 1, "glide"),
                       (1.3, 3, "lift")]}
DURATION_S = {"insertion": 2.0, "grinding": 1.5}
DOWN = [0.0, 1.0, 0.0, 0.0]     # the device's z axis pointing down, as over the hole


def write_demonstration(path, task, number, seed):
    """One demonstration log as the recorder writes it: mocap at 250 Hz, the wrench at 500 Hz
    (frame hdd, the device's weight in it), the phase labels on change and every 0.25 s, the clock."""
    rng = np.random.default_rng(seed)
    events = []
    span = int(DURATION_S[task] * 1e6)
    for k, t in enumerate(range(0, span + 1, 4000)):
        m = lcmtypes.mocap_t()
        m.utime, m.seq, m.body, m.num_markers = START_US + t, k, "hdd", 3
        m.positions, m.visible = [[0.45, 0.0, 0.2]] * 3, [True] * 3
        m.body_pose.utime = m.utime
        m.body_pose.position = [0.45 + 0.01 * t * 1e-6, 0.002 * np.sin(t * 1e-6), 0.25 - 0.02 * t * 1e-6]
        m.body_pose.orientation = DOWN
        events.append((m.utime, "HDD_MOCAP", m.encode()))
    for k, t in enumerate(range(0, span + 1, 2000)):
        w = lcmtypes.wrench_t()
        w.utime, w.seq, w.frame = START_US + t, k, "hdd"
        w.force = [float(v) for v in rng.normal(0, 0.1, 3) + [0.0, 0.0, 0.8 * 9.81]]
        w.torque = [float(v) for v in rng.normal(0, 0.01, 3)]
        w.saturated = [False] * 6
        events.append((w.utime, "HDD_WRENCH", w.encode()))
        c = lcmtypes.sim_clock_t()
        c.utime, c.seq, c.mode = START_US + t, k, lcmtypes.sim_clock_t.MODE_FREERUN
        events.append((c.utime, "SIM_CLOCK", c.encode()))
    labels = PHASES[task]
    for k, t in enumerate(range(0, span + 1, 250_000)):   # a label on each change and in between
        current = [p for p in labels if p[0] * 1e6 <= t][-1]
        for start, phase, name in ([p for p in labels if t - 250_000 < p[0] * 1e6 <= t] or [current]):
            p = lcmtypes.phase_label_t()
            p.utime, p.seq, p.task = START_US + int(start * 1e6), k, 0 if task == "insertion" else 1
            p.demonstration, p.phase, p.phase_name = number, phase, name
            events.append((START_US + t, "DEMO_PHASE", p.encode()))
    events.sort(key=lambda e: e[0])
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for utime, channel, data in events:
        log.write_event(LOG_US + utime - START_US, channel, data)
    log.close()
    return path


def write_set(folder, counts, labelled=2):
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for task, n in counts.items():
        for k in range(n):
            name = f"{task}-{k:03d}.lcmlog"
            write_demonstration(folder / name, task, k, seed=len(entries))
            entries.append({"file": name, "task": task, "seed": k, "demonstration": k,
                            "duration": DURATION_S[task], "labelled": task == "insertion" and k < labelled})
    index = {"generator": "test_lerobot", "channels": "HDD_.*|DEMO_PHASE|SIM_CLOCK",
             "scenes": {"insertion": "sim_bridge/scenes/demonstration.yaml",
                        "grinding": "sim_bridge/scenes/demonstration_grinding.yaml"},
             "demonstrations": entries}
    (folder / "index.yaml").write_text(yaml.safe_dump(index, sort_keys=False))
    return folder


@pytest.fixture(scope="module")
def demo_set(tmp_path_factory):
    return write_set(tmp_path_factory.mktemp("demos") / "set", {"insertion": 3, "grinding": 1})


def read_dataset(root):
    info = json.loads((root / "meta" / "info.json").read_text())
    data = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
    episodes = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    tasks = pq.read_table(root / "meta" / "tasks.parquet")
    stats = json.loads((root / "meta" / "stats.json").read_text())
    return info, data, episodes, tasks, stats


def test_a_set_becomes_a_lerobot_dataset(demo_set, tmp_path):
    out = tmp_path / "dataset"
    assert demonstrate.main(["--export-lerobot", str(out), str(demo_set)]) == 0
    info, data, episodes, tasks, stats = read_dataset(out)
    # info.json: the v3.0 layout, consistent with the parquet files.
    assert info["codebase_version"] == "v3.0" and info["fps"] == 100
    assert info["total_episodes"] == episodes.num_rows == 4
    assert info["total_frames"] == data.num_rows
    assert info["total_tasks"] == tasks.num_rows
    assert info["data_path"].format(chunk_index=0, file_index=0) == "data/chunk-000/file-000.parquet"
    assert info["splits"] == {"train": "0:4"}
    assert set(info["features"]) == set(data.column_names)
    for name, feature in info["features"].items():
        column = data.schema.field(name).type
        if feature["shape"] == [1]:
            assert not pa.types.is_fixed_size_list(column), name
        else:
            assert column.list_size == feature["shape"][0] and len(feature["names"]) == feature["shape"][0], name
        assert str(column.value_type if pa.types.is_fixed_size_list(column) else column) == \
            {"float32": "float", "int64": "int64"}[feature["dtype"]], name
    assert info["features"]["observation.state"]["shape"] == [13]
    assert info["features"]["action"]["shape"] == [6]
    # Episodes: frame counts (2.0 s and 1.5 s at 100 Hz, both ends), contiguous ranges, the tasks.
    rows = episodes.to_pylist()
    assert [r["length"] for r in rows] == [201, 201, 201, 151]
    assert [r["demonstration_task"] for r in rows] == ["insertion"] * 3 + ["grinding"]
    assert [r["labelled"] for r in rows] == [True, True, False, False]
    assert [(r["dataset_from_index"], r["dataset_to_index"]) for r in rows] == [(0, 201), (201, 402), (402, 603),
                                                                                (603, 754)]
    assert rows[0]["tasks"] == ["insertion: approach", "insertion: align", "insertion: insert", "insertion: complete"]
    assert rows[3]["tasks"] == ["grinding: approach", "grinding: glide", "grinding: press", "grinding: lift"]
    names = ["insertion: approach", "insertion: align", "insertion: insert", "insertion: complete",
             "grinding: approach", "grinding: glide", "grinding: press", "grinding: lift"]
    assert tasks.select(["task_index", "task"]).to_pylist() == [{"task_index": k, "task": t}
                                                                 for k, t in enumerate(names)]
    # The task as the index pandas (LeRobot) reads, in the column rerun reads.
    assert tasks.column("__index_level_0__").to_pylist() == names
    pandas_meta = json.loads(pq.read_schema(out / "meta" / "tasks.parquet").metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["__index_level_0__"]
    # Frames: indices, timestamps at 1/fps, the phase and its task.
    frames = data.to_pydict()
    assert frames["index"] == list(range(data.num_rows))
    episode = np.array(frames["episode_index"])
    assert np.bincount(episode).tolist() == [201, 201, 201, 151]
    first = episode == 0
    np.testing.assert_allclose(np.array(frames["timestamp"])[first], np.arange(201) / 100, atol=1e-6)
    assert np.array(frames["frame_index"])[first].tolist() == list(range(201))
    phase = np.array(frames["phase"])[first]
    assert [int(np.argmax(phase == p)) for p in range(4)] == [0, 50, 100, 150]
    assert (np.array(frames["task_index"])[first] == phase).all()
    grinding = np.array(frames["task_index"])[episode == 3]
    assert grinding[0] == 4 and (grinding[40:70] == 5).all() and (grinding[70:100] == 6).all()
    assert (grinding[100:130] == 5).all() and (grinding[130:] == 7).all()   # glide, press, glide again
    assert stats["observation.state"]["count"] == [data.num_rows]
    assert len(stats["action"]["mean"]) == 6 and len(stats["observation.state"]["q99"]) == 13
    assert rows[0]["stats/action/count"] == [201]


def test_the_frames_are_what_the_learner_reads(demo_set, tmp_path):
    out = tmp_path / "dataset"
    lerobot.export_lerobot([demo_set], out)
    _, data, _, _, _ = read_dataset(out)
    header, entries = pipeline.read_index(demo_set)
    device = pipeline.device_from_scene(pipeline.scene_of(header, "insertion", demo_set / "index.yaml"))
    demo = pipeline.read_demonstration(entries[1], device)
    frames = data.filter(pa.compute.equal(data["episode_index"], 1))
    state = np.array(frames["observation.state"].to_pylist())
    np.testing.assert_allclose(state[:, :3], demo.tcp_position, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(state[:, 7:], demo.wrench_tool, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.array(frames["action"].to_pylist()), demo.twist_tool, rtol=1e-5, atol=1e-6)
    # The orientation: tool z pointing down, a unit quaternion with w >= 0.
    np.testing.assert_allclose(np.abs(state[:, 3:7]), np.tile(DOWN, (len(state), 1)), atol=1e-6)


def test_logs_a_damaged_one_left_out_and_named(demo_set, tmp_path):
    broken = tmp_path / "insertion-cut.lcmlog"
    data = (demo_set / "insertion-000.lcmlog").read_bytes()
    broken.write_bytes(data[:len(data) // 2 + 7])
    summary = lerobot.export_lerobot([demo_set / "insertion-002.lcmlog", broken, demo_set / "grinding-000.lcmlog"],
                                     tmp_path / "dataset")
    assert "2 episode(s) (1 insertion, 1 grinding)" in summary
    assert "left out:" in summary and "insertion-cut.lcmlog" in summary and "truncated" in summary
    info, _, episodes, _, _ = read_dataset(tmp_path / "dataset")
    assert info["total_episodes"] == 2
    # A log beside its index.yaml keeps its entry; the cut one, alone, is read by its DEMO_PHASE.
    assert episodes.column("log").to_pylist() == ["insertion-002.lcmlog", "grinding-000.lcmlog"]
    assert episodes.column("demonstration").to_pylist() == [2, 0]


def test_bad_inputs_are_clear_errors(demo_set, tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(ToolError, match="not an empty folder"):
        lerobot.export_lerobot([demo_set], tmp_path / "full")
    junk = tmp_path / "junk.lcmlog"
    lcmlog = lcm.EventLog(str(junk), "w", overwrite=True)
    lcmlog.write_event(1, "OTHER", lcmtypes.sim_clock_t().encode())
    lcmlog.close()
    with pytest.raises(ToolError, match="no demonstration could be exported.*DEMO_PHASE"):
        lerobot.export_lerobot([junk], tmp_path / "none")
    assert not (tmp_path / "none").exists()
    assert demonstrate.main(["--export-lerobot", str(tmp_path / "none"), str(junk)]) == 1
    with pytest.raises(SystemExit):
        demonstrate.main([str(demo_set)])              # SET_OR_LOGs without --export-lerobot


def test_log_export_lerobot_with_several_logs(demo_set, tmp_path, capsys):
    logs = [str(demo_set / "insertion-000.lcmlog"), str(demo_set / "insertion-001.lcmlog")]
    assert log_export.main(logs + ["--lerobot", str(tmp_path / "ds")]) == 0
    assert "2 episode(s) (2 insertion)" in capsys.readouterr().out
    info, data, _, _, _ = read_dataset(tmp_path / "ds")
    assert info["total_frames"] == data.num_rows == 402


def test_each_episode_is_a_row_group(demo_set, tmp_path):
    lerobot.export_lerobot([demo_set], tmp_path / "ds")
    meta = pq.ParquetFile(tmp_path / "ds" / "data" / "chunk-000" / "file-000.parquet").metadata
    assert [meta.row_group(i).num_rows for i in range(meta.num_row_groups)] == [201, 201, 201, 151]


def test_a_big_set_spans_data_files(demo_set, tmp_path, monkeypatch):
    monkeypatch.setattr(lerobot, "DATA_FILE_MB", 0.03)      # ~300 frames a file: episodes are not split
    lerobot.export_lerobot([demo_set], tmp_path / "ds")
    info, _, episodes, _, _ = read_dataset(tmp_path / "ds")
    files = sorted(p.name for p in (tmp_path / "ds" / "data" / "chunk-000").iterdir())
    assert len(files) > 1 and files[0] == "file-000.parquet"
    total = 0
    for row in episodes.to_pylist():
        path = tmp_path / "ds" / info["data_path"].format(chunk_index=row["data/chunk_index"],
                                                          file_index=row["data/file_index"])
        table = pq.read_table(path)
        mine = table.filter(pa.compute.equal(table["episode_index"], row["episode_index"]))
        assert mine.num_rows == row["length"]
        assert mine["index"].to_pylist() == list(range(row["dataset_from_index"], row["dataset_to_index"]))
        total += mine.num_rows
    assert total == info["total_frames"]


def test_a_log_given_twice_is_one_episode(demo_set, tmp_path):
    summary = lerobot.export_lerobot([demo_set, demo_set / "insertion-001.lcmlog"], tmp_path / "ds")
    assert "4 episode(s)" in summary and "insertion-001.lcmlog: given twice, exported once" in summary
