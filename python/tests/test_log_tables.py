"""tools/workcell log export --npz / --csv (workcell.logexport.tables) on a small log written here with
lcm.EventLog: every channel and field present with the messages' values, times in seconds, varying
lengths padded, a big binary payload and an unknown type left out and named, a damaged log exported
up to the damage, and the command line."""
import csv

import lcm
import numpy as np
import pytest

from workcell import lcmtypes
from workcell.cli import log_export
from workcell.lcm_tools import ToolError
from workcell.logexport import tables

START = 1_700_000_000_000_000   # the logger's clock, µs
ALIEN = b"\x13\x37" * 4 + b"not a workcell message"


def wrench(i):
    w = lcmtypes.wrench_t()
    w.utime, w.seq, w.frame = 5_000_000 + 1000 * i, i, "hdd" if i % 2 else "sensor"
    w.force, w.torque = [0.5 * i, -1.0, 9.81], [0.0, 0.25 * i, -0.125]
    w.saturated = [i % 3 == 0] * 6
    return w


def mocap(i):
    m = lcmtypes.mocap_t()
    m.utime, m.seq, m.body = 5_000_300 + 1000 * i, i, "hdd"
    m.num_markers = 3 + i % 2          # a marker comes and goes: positions change length
    m.positions = [[i + 0.1 * k, 0.2, 0.3] for k in range(m.num_markers)]
    m.visible = [True] * m.num_markers
    m.body_pose.position, m.body_pose.orientation = [0.45, 0.0, 0.1 + 0.001 * i], [1.0, 0.0, 0.0, 0.0]
    return m


def cloud(i):
    c = lcmtypes.point_cloud_t()
    c.utime, c.frame, c.num_points, c.num_colors = 7_000_000 + i, "kinect", 2000, 0
    c.xyz, c.rgb = [[0.1, 0.2, 0.3]] * 2000, []
    return c


def write_log(path):
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for i in range(12):
        log.write_event(START + 1000 * i, "HDD_WRENCH", wrench(i).encode())
        log.write_event(START + 1000 * i + 400, "HDD_MOCAP", mocap(i).encode())
        if i % 4 == 0:
            log.write_event(START + 1000 * i + 500, "KINECT_CLOUD", cloud(i).encode())
    log.write_event(START + 20_000, "SOMEONE_ELSE", ALIEN)
    log.close()
    return path


@pytest.fixture
def log(tmp_path):
    return write_log(tmp_path / "cell.lcm")


def test_npz_has_every_channel_and_field_with_the_messages_values(log, tmp_path):
    summary = tables.export_npz(log, tmp_path / "cell.npz")
    data = np.load(tmp_path / "cell.npz")        # no pickles: strings are str arrays
    assert int(data["_log/start_utime"]) == START
    for field in ("utime", "seq", "frame", "force", "torque", "saturated"):
        assert f"HDD_WRENCH/{field}" in data, field
    messages = [wrench(i) for i in range(12)]
    np.testing.assert_array_equal(data["HDD_WRENCH/force"], [m.force for m in messages])
    np.testing.assert_array_equal(data["HDD_WRENCH/torque"], [m.torque for m in messages])
    assert data["HDD_WRENCH/frame"].tolist() == [m.frame for m in messages]
    assert data["HDD_WRENCH/saturated"].dtype == bool
    np.testing.assert_array_equal(data["HDD_WRENCH/utime"], [m.utime for m in messages])
    # Times: the logger's in s since the log's first event, the message's own in s.
    np.testing.assert_allclose(data["HDD_WRENCH/log_time_s"], np.arange(12) * 1e-3)
    np.testing.assert_array_equal(data["HDD_WRENCH/log_utime"], START + 1000 * np.arange(12))
    np.testing.assert_allclose(data["HDD_WRENCH/utime_s"], 5.0 + np.arange(12) * 1e-3)
    np.testing.assert_allclose(data["HDD_MOCAP/log_time_s"], np.arange(12) * 1e-3 + 4e-4)
    # Nested messages by dotted path; the varying marker count padded with NaN to the longest.
    np.testing.assert_allclose(data["HDD_MOCAP/body_pose.position"][:, 2], 0.1 + 0.001 * np.arange(12))
    positions = data["HDD_MOCAP/positions"]
    assert positions.shape == (12, 4, 3)
    assert np.isnan(positions[0, 3]).all() and positions[1, 3, 0] == pytest.approx(1.3)
    assert data["HDD_MOCAP/num_markers"].tolist() == [3 + i % 2 for i in range(12)]
    assert "positions (3-4)" in summary
    # The cloud: its scalars, not its payload; the alien channel named.
    assert data["KINECT_CLOUD/num_points"].tolist() == [2000] * 3
    assert "KINECT_CLOUD/xyz" not in data
    assert "payload not exported" in summary and "xyz" in summary
    assert not any(key.startswith("SOMEONE_ELSE") for key in data)
    assert "skipped SOMEONE_ELSE" in summary and ALIEN[:8].hex() in summary


def test_csv_has_a_table_per_channel_a_column_per_element(log, tmp_path):
    summary = tables.export_csv(log, tmp_path / "csv")
    assert sorted(p.name for p in (tmp_path / "csv").iterdir()) == ["HDD_MOCAP.csv", "HDD_WRENCH.csv",
                                                                    "KINECT_CLOUD.csv"]
    with open(tmp_path / "csv" / "HDD_WRENCH.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12
    assert list(rows[0])[:3] == ["log_time_s", "log_utime", "utime_s"]
    assert {"force[0]", "force[2]", "torque[1]", "saturated[5]", "frame"} <= set(rows[0])
    for i, row in enumerate(rows):
        m = wrench(i)
        assert float(row["force[0]"]) == m.force[0] and float(row["torque[1]"]) == m.torque[1]
        assert row["frame"] == m.frame
        assert float(row["log_time_s"]) == pytest.approx(i * 1e-3)
        assert float(row["utime_s"]) == pytest.approx(m.utime * 1e-6)
    with open(tmp_path / "csv" / "HDD_MOCAP.csv", newline="") as f:
        mocap_rows = list(csv.DictReader(f))
    assert mocap_rows[0]["positions[3][0]"] == "nan" and float(mocap_rows[1]["positions[3][0]"]) == pytest.approx(1.3)
    assert "skipped SOMEONE_ELSE" in summary


def test_a_damaged_log_is_exported_up_to_the_damage(log, tmp_path):
    data = log.read_bytes()
    middle = data.index(b"\xed\xa1\xda\x01", len(data) // 2)
    cut = tmp_path / "cut.lcm"
    cut.write_bytes(data[:middle + 30])                 # inside the event that starts at `middle`
    summary = tables.export_npz(cut, tmp_path / "cut.npz")
    assert f"damaged at byte {middle} " in summary and "cut short" in summary
    exported = np.load(tmp_path / "cut.npz")
    assert 0 < len(exported["HDD_WRENCH/force"]) < 12
    np.testing.assert_array_equal(exported["HDD_WRENCH/force"],
                                  [wrench(i).force for i in range(len(exported["HDD_WRENCH/force"]))])
    # Garbage in the middle: the events before it, and the byte named.
    bad = tmp_path / "bad.lcm"
    bad.write_bytes(data[:middle] + b"garbage!" + data[middle:])
    summary = tables.export_csv(bad, tmp_path / "bad")
    assert f"damaged at byte {middle}" in summary
    with open(tmp_path / "bad" / "HDD_WRENCH.csv", newline="") as f:
        assert 0 < len(list(csv.DictReader(f))) < 12


def test_not_a_log_is_a_clear_error(tmp_path):
    junk = tmp_path / "junk.lcm"
    junk.write_bytes(b"hello, not a log")
    with pytest.raises(ToolError, match="not an lcm-logger file"):
        tables.export_npz(junk, tmp_path / "x.npz")
    assert not (tmp_path / "x.npz").exists()


def test_the_command_line(log, tmp_path, capsys):
    assert log_export.main([str(log), "--npz", str(tmp_path / "out.npz")]) == 0
    out = capsys.readouterr().out
    assert "HDD_WRENCH (wrench_t): 12 row(s)" in out and "skipped SOMEONE_ELSE" in out
    assert log_export.main([str(log), "--csv", str(tmp_path / "tables")]) == 0
    assert (tmp_path / "tables" / "HDD_MOCAP.csv").exists()


def test_a_log_that_carries_its_types(tmp_path):
    from workcell import logtypes
    by_name = {t.name: t for t in logtypes.build_types().values()}
    path = tmp_path / "typed.lcm"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    log.write_event(START, logtypes.TYPES_CHANNEL,
                    logtypes.encode_types_event(logtypes.closure(by_name, "workcell.wrench_t")))
    for i in range(5):
        log.write_event(START + 1000 * (i + 1), "HDD_WRENCH", wrench(i).encode())
    log.close()
    summary = tables.export_npz(path, tmp_path / "typed.npz")
    data = np.load(tmp_path / "typed.npz")
    np.testing.assert_array_equal(data["HDD_WRENCH/force"], [wrench(i).force for i in range(5)])
    np.testing.assert_allclose(data["HDD_WRENCH/log_time_s"], (np.arange(5) + 1) * 1e-3)
    assert not any(key.startswith(logtypes.TYPES_CHANNEL) for key in data)
    assert f"skipped {logtypes.TYPES_CHANNEL}: the log's types" in summary
    assert "carries no types" not in summary


def test_a_message_that_does_not_decode_is_left_out_and_counted(tmp_path):
    broken = wrench(3).encode()[:-9]           # the right fingerprint, the body cut short
    image = lcmtypes.image_t()
    image.frame, image.encoding, image.width, image.height = "stereo", "png", 2, 1
    image.size, image.data = 5, b"\x89PNG!"
    path = tmp_path / "bad.lcm"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for i in range(6):
        log.write_event(START + 1000 * i, "HDD_WRENCH", broken if i == 3 else wrench(i).encode())
    log.write_event(START + 9000, "STEREO_RGB", image.encode())
    log.close()
    summary = tables.export_npz(path, tmp_path / "bad.npz")
    data = np.load(tmp_path / "bad.npz")
    kept = [0, 1, 2, 4, 5]
    np.testing.assert_array_equal(data["HDD_WRENCH/force"], [wrench(i).force for i in kept])
    np.testing.assert_array_equal(data["HDD_WRENCH/log_utime"], START + 1000 * np.array(kept))
    assert "1 message(s) did not decode and were left out" in summary and "event 3" in summary
    # An encoded image's bytes are a payload, not columns; its other fields are.
    assert "STEREO_RGB/data" not in data and data["STEREO_RGB/encoding"].tolist() == ["png"]
    assert "payload not exported: data" in summary


def test_a_type_this_build_lacks_exports_by_the_logs_own_definition(tmp_path, monkeypatch):
    """A later build's wrench_t (a field more) described in the log: exported field for field,
    the new field among them, though this build has no such type."""
    import importlib
    import subprocess
    import sys
    from workcell import logtypes
    from workcell.lcm_tools import lcm_executable
    monkeypatch.setenv(logtypes.CACHE_ENV, str(tmp_path / "cache"))
    logtypes.forget_loaded()
    source = (logtypes.LCMTYPES_DIR / "wrench_t.lcm").read_text().rstrip()[:-1] + "  double temperature;\n}\n"
    folder = tmp_path / "later"
    folder.mkdir()
    (folder / "wrench_t.lcm").write_text(source.replace("package workcell;", "package workcell_later;"))
    subprocess.run([lcm_executable("lcm-gen"), "--python", "--ppath", str(folder), str(folder / "wrench_t.lcm")],
                   check=True, capture_output=True)
    monkeypatch.syspath_prepend(str(folder))
    later = importlib.import_module("workcell_later.wrench_t").wrench_t
    try:
        fingerprint = later._get_packed_fingerprint()
        assert fingerprint not in lcmtypes.BY_FINGERPRINT
        path = tmp_path / "later.lcm"
        log = lcm.EventLog(str(path), "w", overwrite=True)
        log.write_event(START, logtypes.TYPES_CHANNEL,
                        logtypes.encode_types_event([logtypes.LogType("workcell.wrench_t", fingerprint, source)]))
        for i in range(4):
            w = later()
            w.utime, w.frame, w.force, w.temperature = 1000 * i, "ft", [float(i), 0.0, 1.0], 20.0 + i
            log.write_event(START + 1000 * (i + 1), "FT_WRENCH", w.encode())
        log.close()
        summary = tables.export_csv(path, tmp_path / "csv")
        with open(tmp_path / "csv" / "FT_WRENCH.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        assert [float(r["temperature"]) for r in rows] == [20.0, 21.0, 22.0, 23.0]
        assert [float(r["force[0]"]) for r in rows] == [0.0, 1.0, 2.0, 3.0]
        assert "FT_WRENCH (wrench_t): 4 row(s)" in summary
    finally:
        sys.modules.pop("workcell_later.wrench_t", None)
        sys.modules.pop("workcell_later", None)
        logtypes.forget_loaded()
