"""tools/workcell learn (workcell.cli.learn, workcell.learning.pipeline) on a small demonstration set it
generates itself: 5 insertions (3 labelled) and a grinding through sim_bridge and the scripted
demonstrator. The learned models, the split-point report, the plots, the labels read only for the
labelled demonstrations, publishing, and bad input: an empty, truncated, foreign or wrong-channel
log and a demonstration of another device each give an error naming the file and leave the model
learned before as it was."""
import os
import random
import struct
import subprocess
import sys

import numpy as np
import pytest
import yaml

from workcell import paths

SIM = str(paths.binary_path("sim_bridge"))
pytestmark = pytest.mark.skipif(not os.path.exists(SIM), reason="not built")

from workcell.cli import learn  # noqa: E402
from workcell.learning import SkillModel, pipeline  # noqa: E402


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    done = subprocess.run([sys.executable, "-m", "workcell.cli.demonstrate", "--out", str(out),
                           "--insertion", "5", "--labelled", "3", "--grinding", "1", "--seed", "11",
                           "--attempts", "6"],  # a loaded host starves lcm-logger now and then
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def insertion(demos, tmp_path_factory):
    """The insertion model learned once by the command, its printed summary and its folder."""
    folder = tmp_path_factory.mktemp("insertion")
    model = folder / "peg.skill.yaml"
    done = subprocess.run([sys.executable, "-m", "workcell.cli.learn", "insertion", "--demos", str(demos), "--out",
                           str(model)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return model, done.stdout, done.stderr


def test_insertion_model_summary_and_plots(insertion):
    model_path, stdout, stderr = insertion
    model = SkillModel.load(model_path)
    assert (model.input_dim, model.output_dim, model.frame) == (6, 6, "tool")
    assert model.variable_names == pipeline.WRENCH_NAMES + pipeline.TWIST_NAMES
    assert 1 <= model.num_components <= 10
    assert "split points of the 2 decomposed demonstrations" in stdout
    mean = float(stdout.split("vs their ground truth: mean ")[1].split(" samples")[0])
    assert mean < 20, stdout  # 0.2 s: the SVM trained on 3 demonstrations still finds the actions
    assert "time per stage: reading 5 demonstrations" in stdout
    # How much of each twist axis the wrench explains (the reactive hand's correction, or none).
    r2 = dict(part.split() for part in stdout.split("R^2 of the model's twist on those samples: ")[1]
              .split(" (")[0].split(", "))
    assert list(r2) == list(pipeline.TWIST_NAMES)
    # The axial twist follows the axial force (vz 0.17 and 0.22 in two runs of this set), and no axis is
    # predicted clearly worse than by its mean (-0.02 at worst; the plain GMR answer once took one to -2).
    r2 = {name: float(value) for name, value in r2.items()}
    assert r2["vz"] > 0.05 and min(r2.values()) > -0.1, r2
    for stage in ("synchronising (DTW)", "training the SVM decomposition", "regression (GMM/GMR, BIC)"):
        assert stage in stdout  # the summary's times (the progress bar is drawn on a terminal only)
    for suffix in ("synchronised", "decomposition", "regression"):
        png = model_path.with_name(f"peg-{suffix}.png")
        assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    # Pushing down the hole: no force, the peg moves down the tool axis; pressed against the bottom it
    # no longer drives on (on a set with the seeds a loaded host retries it backs off: -0.019 m/s
    # against 0.017 free, so the check is one-sided).
    free, pushed = model.predict(np.zeros(6)), model.predict(np.array([0, 0, -6.0, 0, 0, 0]))
    assert free[2] > 0.005 and pushed[2] < 0.5 * free[2], (free, pushed)


def test_grinding_model_presses_in_the_regions(demos, tmp_path):
    out = tmp_path / "grind.skill.yaml"
    assert learn.main(["grinding", "--demos", str(demos), "--out", str(out), "--no-progress"]) == 0
    model = SkillModel.load(out)
    assert model.variable_names == ("x", "y", "fz") and model.frame == "base_link"
    regions = model.predict(np.array([[0.425, -0.05], [0.575, 0.05]]))[:, 0]
    elsewhere = model.predict(np.array([[0.5, 0.0]]))[0, 0]
    # One demonstration's map: 2x in a quiet run, 1.9x once under heavy load (its strokes recorded
    # slightly differently), so the test asks for a clear 1.5x.
    assert np.all(regions > 1.5 * elsewhere), (regions, elsewhere)
    assert (tmp_path / "grind-force-map.png").exists()


def test_phases_are_read_only_for_the_labelled_demonstrations(demos, monkeypatch):
    header, entries = pipeline.read_index(demos)
    entries = [e for e in entries if e.task == "insertion"]
    read = []
    real = pipeline.read_phase_starts
    monkeypatch.setattr(pipeline, "read_phase_starts", lambda entry, start: read.append(entry.path.name) or real(entry, start))
    device = pipeline.device_from_scene(pipeline.scene_of(header, "insertion", demos / "index.yaml"))
    demonstrations = [pipeline.read_demonstration(e, device) for e in entries]
    result = pipeline.learn_insertion(demonstrations, score=False)
    assert sorted(read) == sorted(e.path.name for e in entries if e.labelled)
    assert len(result.predicted) == 2 and all(len(result.splits[k]) == 3 for k in result.predicted)


def test_publish_sends_the_saved_model(demos, insertion, tmp_path):
    import lcm
    url = f"udpm://239.255.76.67:{random.randint(20000, 60000)}?ttl=0"
    bus = lcm.LCM(url)
    received = []
    bus.subscribe("SKILL_MODEL", lambda _, data: received.append(data))
    out = tmp_path / "published.skill.yaml"
    assert learn.main(["grinding", "--demos", str(demos), "--out", str(out), "--publish", "--lcm-url", url,
                       "--no-plots", "--no-progress"]) == 0
    for _ in range(20):
        if received:
            break
        bus.handle_timeout(100)
    assert received and SkillModel.decode(received[0]) == SkillModel.load(out)


# ---- bad input ------------------------------------------------------------------------------------

def _copy_set(demos, target, replace):
    """The demonstration set in `target`, its logs linked, with replace[name](source, dest) writing
    the named ones instead."""
    target.mkdir()
    (target / "index.yaml").write_text((demos / "index.yaml").read_text())
    for log in demos.glob("*.lcmlog"):
        if log.name in replace:
            replace[log.name](log, target / log.name)
        else:
            os.symlink(log, target / log.name)
    return target


def _events(path):
    from workcell import logfile
    with logfile.EventReader(path) as reader:
        return list(reader.events())


def _write_log(path, events):
    with open(path, "wb") as out:
        for number, (utime, channel, data) in enumerate(events):
            name = channel.encode()
            out.write(struct.pack(">Iqqii", 0xEDA1DA01, number, utime, len(name), len(data)) + name + data)


def _without_one_marker(source, dest):
    from workcell import lcmtypes
    events = []
    for e in _events(source):
        data = e.data
        if e.channel == "HDD_MOCAP":
            m = lcmtypes.decode(data, lcmtypes.mocap_t)
            m.num_markers, m.positions, m.visible = m.num_markers - 1, m.positions[1:], m.visible[1:]
            data = m.encode()
        events.append((e.utime, e.channel, data))
    _write_log(dest, events)


def _only_the_clock(source, dest):
    _write_log(dest, [(e.utime, e.channel, e.data) for e in _events(source) if e.channel == "SIM_CLOCK"])


def _clock_on_the_wrench_channel(source, dest):
    _write_log(dest, [(e.utime, "HDD_WRENCH" if e.channel == "SIM_CLOCK" else e.channel, e.data)
                      for e in _events(source) if e.channel != "HDD_WRENCH"])


BAD_LOGS = {
    "empty": (lambda s, d: d.write_bytes(b""), "empty log"),
    "truncated": (lambda s, d: d.write_bytes(s.read_bytes()[: s.stat().st_size // 2]), "truncated"),
    "not a log": (lambda s, d: d.write_text("no events here\n"), "not an lcm-logger file"),
    "missing channel": (_only_the_clock, "0 message(s) on HDD_"),
    "foreign type on the channel": (_clock_on_the_wrench_channel, "are not all wrench_t"),
    "another device": (_without_one_marker, "different devices"),
}


@pytest.mark.parametrize("case", list(BAD_LOGS))
def test_bad_demonstration_names_the_file_and_keeps_the_model(demos, insertion, tmp_path, capsys, case):
    write, expected = BAD_LOGS[case]
    victim = "insertion-004.lcmlog"
    bad = _copy_set(demos, tmp_path / "set", {victim: write})
    model = tmp_path / "peg.skill.yaml"
    model.write_bytes(insertion[0].read_bytes())
    before = model.read_bytes()
    code = learn.main(["insertion", "--demos", str(bad), "--out", str(model), "--no-progress", "--no-plots"])
    err = capsys.readouterr().err
    assert code == 1
    assert victim in err and expected in err, err
    assert "left as it was" in err and model.read_bytes() == before
    if case == "empty":  # --skip-bad learns from the others and names the one left out
        assert learn.main(["insertion", "--demos", str(bad), "--out", str(model), "--no-progress", "--no-plots",
                           "--skip-bad"]) == 0
        err = capsys.readouterr().err
        assert f"left out: {bad / victim}: empty log" in err
        assert SkillModel.load(model).seq == SkillModel.load(insertion[0]).seq + 1  # the same skill, relearned


def test_bad_arguments_and_folders(tmp_path, capsys):
    assert learn.main(["insertion", "--demos", str(tmp_path / "none"), "--out", str(tmp_path / "m.yaml")]) == 1
    assert "no such folder" in capsys.readouterr().err
    (tmp_path / "set").mkdir()
    assert learn.main(["insertion", "--demos", str(tmp_path / "set"), "--out", str(tmp_path / "m.yaml")]) == 1
    assert "not a demonstration set" in capsys.readouterr().err
    (tmp_path / "set" / "index.yaml").write_text(yaml.safe_dump({"demonstrations": []}))
    assert learn.main(["insertion", "--demos", str(tmp_path / "set"), "--out", str(tmp_path / "m.yaml")]) == 1
    assert "lists no insertion demonstrations" in capsys.readouterr().err
    assert learn.main(["grinding", "--demos", str(tmp_path), "--out", str(tmp_path / "no" / "m.yaml")]) == 2
    assert learn.main(["grinding", "--demos", str(tmp_path), "--out", str(tmp_path / "m.yaml"),
                       "--max-components", "17"]) == 2
    with pytest.raises(SystemExit):
        learn.main(["stacking", "--demos", str(tmp_path), "--out", "m.yaml"])
