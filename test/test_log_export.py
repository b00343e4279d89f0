"""`tools/workcell log export LOG --mcap OUT` and `log import OUT --out LOG2` end to end, as
processes: the `mcap` reader shows the schemas and the message counts per channel, the log comes
back byte for byte (cmp), a cut MCAP file fails naming the byte and keeps what was before it; and
bench_log_export prints its table on a tiny log."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python" / "tests"))
import test_mcap_export as sample  # noqa: E402  (the small logs framed by hand)

ROOT = Path(__file__).resolve().parents[1]


def run(*args, check=True):
    done = subprocess.run([sys.executable, "-m", "workcell.cli.log", *map(str, args)], capture_output=True, text=True,
                          timeout=300)
    if check:
        assert done.returncode == 0, done.stderr
    return done


def test_export_shows_schemas_and_counts_and_imports_byte_for_byte(tmp_path):
    log = sample.write_log(tmp_path / "cell.lcm")
    out = run("export", log, "--mcap", tmp_path / "cell.mcap")
    assert "raw layer" in out.stdout and "viewable layer" in out.stdout
    with open(tmp_path / "cell.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    counts = summary.statistics.channel_message_counts
    per_topic = {}
    for cid, channel in summary.channels.items():
        if channel.message_encoding == "lcm":
            schema = summary.schemas.get(channel.schema_id)
            per_topic[channel.topic] = (schema.name if schema else None, per_topic.get(channel.topic, (0, 0))[1]
                                        + counts[cid])
    assert per_topic["CONTROLLER_STATUS"] == ("workcell.controller_status_t", 6)
    assert per_topic["FT_WRENCH"] == ("workcell.wrench_t", 4)
    assert per_topic["KINECT_POINTS"] == ("workcell.point_cloud_t", 1)
    assert per_topic["WORKCELL_LOG_TYPES"] == ("workcell.log_types_t", 1)
    assert per_topic["SOMEONE_ELSE"] == (None, 1)
    names = {s.name for s in summary.schemas.values()}
    assert {"foxglove.PointCloud", "foxglove.SceneUpdate", "foxglove.FrameTransforms"} <= names

    back = run("import", tmp_path / "cell.mcap", "--out", tmp_path / "back.lcm")
    assert "byte-identical" in back.stdout
    if shutil.which("cmp"):
        assert subprocess.run(["cmp", log, tmp_path / "back.lcm"]).returncode == 0
    assert (tmp_path / "back.lcm").read_bytes() == log.read_bytes()
    again = run("import", tmp_path / "cell.mcap", "--out", tmp_path / "back.lcm", check=False)
    assert again.returncode == 1 and "exists" in again.stderr


def test_a_cut_mcap_file_fails_naming_the_byte_and_keeps_the_events_before(tmp_path):
    # three big clouds: more than one 4 MiB chunk, so that a cut leaves whole ones before it
    events = sample.sample_events()
    events += [sample.event(100 + k, sample.START + 200_000 + k, "KINECT_POINTS", sample.big_cloud()) for k in range(2)]
    log = sample.write_log(tmp_path / "cell.lcm", events)
    run("export", log, "--mcap", tmp_path / "cell.mcap", "--no-viewable")
    whole = (tmp_path / "cell.mcap").read_bytes()
    with open(tmp_path / "cell.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    big = summary.chunk_indexes[-1]
    assert len(summary.chunk_indexes) > 1
    cut = big.chunk_start_offset + big.chunk_length // 2               # in the middle of the last chunk
    (tmp_path / "cut.mcap").write_bytes(whole[:cut])
    done = run("import", tmp_path / "cut.mcap", "--out", tmp_path / "back.lcm", check=False)
    assert done.returncode == 1
    assert f"cut or damaged at byte {big.chunk_start_offset}" in done.stderr and "wrote the" in done.stderr
    back = (tmp_path / "back.lcm").read_bytes()
    assert log.read_bytes().startswith(back) and len(back) < len(log.read_bytes())

    # only the summary section cut: every event is there, checked against the export's record
    footer = len(whole) - 8 - 29                 # the footer record: opcode, length, summary_start, ...
    summary_start = int.from_bytes(whole[footer + 9:footer + 17], "little")
    assert 0 < summary_start < footer
    (tmp_path / "no-summary.mcap").write_bytes(whole[:summary_start])
    done = run("import", tmp_path / "no-summary.mcap", "--out", tmp_path / "whole.lcm")
    assert "byte-identical" in done.stdout and "every event was read" in done.stdout
    assert (tmp_path / "whole.lcm").read_bytes() == log.read_bytes()


def test_bench_prints_its_table_on_a_tiny_log(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "bench"), os.environ.get("PYTHONPATH", "")]))
    done = subprocess.run([sys.executable, str(ROOT / "bench" / "bench_log_export.py"), "--seconds", "1",
                           "--cloud-points", "500", "--keep", str(tmp_path)], capture_output=True, text=True,
                          timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    for row in ("reference: lcm.EventLog", "reference: mcap Writer", "export_mcap, raw layer",
                "export_mcap, raw + viewable layers", "import_mcap (round trip)"):
        assert row in done.stdout
    assert "byte-identical: yes" in done.stdout
