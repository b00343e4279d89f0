"""Tests of the scripted RLTT demonstrations (workcell.demonstration): the scripts on their own
(deterministic per seed, varied across seeds, phases in order), one real insertion through
sim_bridge recorded by the logger and read back with workcell.logfile, the log checks, the
generator (a small set end to end, retries, its index) and clear errors for bad arguments."""
import math
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import workcell
from workcell import paths
from workcell.demonstration import generate, scripts

ROOT = Path(workcell.__file__).resolve().parents[2]
SCENES = ROOT / "sim_bridge" / "scenes"
SIM_BRIDGE = paths.binary_path("sim_bridge")
needs_sim = pytest.mark.skipif(not SIM_BRIDGE.exists(), reason="sim_bridge is not built")


def private_url():
    return f"udpm://239.255.76.67:{random.randint(20000, 60000)}?ttl=0"


def samples(script, step=0.01):
    times = np.arange(0.0, script.duration, step)
    out = [script.sample(t) for t in times]
    return times, np.array([s.position for s in out]), np.array([s.orientation for s in out]), \
        np.array([s.phase for s in out])


def tip_of(position, orientation, setup=scripts.INSERTION):
    return position + setup.tip_offset * scripts.quat_to_matrix(orientation)[:, 2]


# ---- the scripts -------------------------------------------------------------------------------

@pytest.mark.parametrize("make", [scripts.insertion_script, scripts.grinding_script])
def test_a_script_is_the_same_for_the_same_seed_and_differs_for_another(make):
    a, b, c = make(11), make(11), make(12)
    assert a.duration == b.duration and a.phase_changes == b.phase_changes
    for left, right in zip(samples(a), samples(b)):
        np.testing.assert_array_equal(left, right)
    assert a.duration != c.duration
    assert not np.allclose(samples(a)[1][:100], samples(c)[1][:100])


def test_insertion_scripts_vary_like_a_person():
    made = [scripts.insertion_script(seed) for seed in range(40)]
    durations = [s.duration for s in made]
    assert max(durations) - min(durations) > 2.0          # speed per demonstration
    tilts = [s.info["tilt_deg"] for s in made]
    assert 12 <= min(tilts) and max(tilts) <= 20 and np.std(tilts) > 1.5
    assert len({round(s.info["tilt_azimuth_deg"]) for s in made}) > 30
    hesitations = [s.info["hesitations"] for s in made]
    assert min(hesitations) == 0 and max(hesitations) == 2
    offsets = [s.info["approach_offset_mm"] for s in made]
    assert 10 <= min(offsets) and max(offsets) <= 30


def test_hand_tremor_is_a_few_hertz_and_under_a_millimetre():
    tremor = scripts.Tremor(np.random.default_rng(3), position_amplitude=1e-4,
                            angle_amplitude=math.radians(0.03), drift_amplitude=1e-4)
    t = np.arange(0, 20, 0.001)
    shake = np.array([tremor.offset(x)[0] for x in t])
    assert 2e-5 < np.abs(shake).max() < 1e-3
    spectrum = np.abs(np.fft.rfft(shake[:, 0] * np.hanning(len(t)))) ** 2
    freqs = np.fft.rfftfreq(len(t), 0.001)
    above_drift = freqs > 1.0
    peak = freqs[above_drift][np.argmax(spectrum[above_drift])]
    assert 3.0 <= peak <= 9.0
    assert spectrum[freqs > 10.0].sum() < 1e-4 * spectrum.sum()


def test_insertion_phases_in_order_from_rest_to_the_bottom():
    g = scripts.INSERTION
    for seed in range(20):
        script = scripts.insertion_script(seed)
        names = [name for _, _, name in script.phase_changes]
        assert names == list(scripts.INSERTION_PHASES)
        intervals = script.phase_intervals()
        assert intervals[0][1] == 0.0 and intervals[-1][2] == script.duration
        assert all(end - start > 0.3 for _, start, end in intervals), intervals
        times, position, orientation, phase = samples(script)
        assert np.all(np.diff(phase) >= 0)
        # Starts where the scene puts the device; the tilt is largest while approaching.
        assert np.linalg.norm(position[0] - g.rest_position) < 1e-3
        tilt = np.degrees(np.arccos(-np.array([scripts.quat_to_matrix(q)[2, 2] for q in orientation])))
        # Inserting, the hand aims upright but for its aiming error (which it corrects by feel,
        # demonstration.reaction; the script alone does not).
        assert tilt[phase == 0].max() > 11.5 and tilt[phase == 2].max() < script.info["aim_tilt_deg"] + 0.2
        # The hand ends pushing the tip onto the bottom, on the axis but for its aiming error.
        tip = tip_of(position[-1], orientation[-1])
        assert abs(tip[2] - g.bottom_z) < 1e-3
        off_axis = math.hypot(tip[0] - g.hole_axis[0], tip[1] - g.hole_axis[1])
        assert off_axis < 1e-3 * script.info["aim_offset_mm"] + 5e-4


def test_grinding_presses_in_the_two_regions_and_glides_elsewhere():
    g = scripts.GRINDING
    for seed in range(10):
        script = scripts.grinding_script(seed)
        names = [name for _, _, name in script.phase_changes]
        assert names[0] == "approach" and names[-1] == "lift"
        assert {"press", "glide"} <= set(names)
        times, position, orientation, phase = samples(script)
        face = position - np.array([0, 0, g.face_offset])
        pressed = face[phase == scripts.GRINDING_PHASES.index("press")]
        for region in g.regions:   # both regions are visited
            assert np.min(np.hypot(pressed[:, 0] - region[0], pressed[:, 1] - region[1])) < 0.01
        # The phase is where the hand means to be; its target runs ahead of that by the spring's
        # lag (scripts.hand_leads: 63 ms, 6 mm at 0.1 m/s), so allow 10 mm.
        near = [min(math.dist(p[:2], r) for r in g.regions) for p in pressed]
        assert max(near) <= g.region_radius + 0.010
        # Pressing means aiming deeper below the plate: force / stiffness.
        depth = g.plate_top_z - face[:, 2]
        glide = phase == scripts.GRINDING_PHASES.index("glide")
        assert np.median(depth[phase == 2]) > 4 * np.median(depth[glide]) > 0
        # The pad stays on the plate.
        inner = np.array(g.plate_half_size) - g.pad_radius
        assert np.all(np.abs(face[glide | (phase == 2), :2] - g.plate_center) <= inner + 1e-3)


def test_the_scripts_geometry_is_the_scene_files():
    demo = yaml.safe_load((SCENES / "demonstration.yaml").read_text())
    g = scripts.INSERTION
    # Read through workcell.scene, the same numbers the scripts were written with.
    # The thesis's H7/h7 fit: a Ø25.400 mm hole, a Ø25.370 mm peg.
    assert (g.hole_axis, g.entrance_z, g.hole_radius, g.peg_radius, g.tip_offset) == (
        (0.45, 0.0), 0.040, 0.0127, 0.012685, 0.215)
    assert g.bottom_z == pytest.approx(0.005, abs=1e-12)
    assert (g.rest_position, g.mass, g.com_offset) == ((0.45, 0.0, 0.305), 0.8, 0.04)
    with pytest.raises(scripts.ScriptError, match="not an insertion demonstration"):
        scripts.InsertionSetup.from_scene("grinding_plate")
    peg = demo["hdd"]["tool_shape"]["cylinder"]
    assert peg["radius"] == g.peg_radius
    assert demo["hdd"]["tool_pose"]["position"][2] + peg["half_length"] == pytest.approx(g.tip_offset)
    assert demo["hdd"]["initial_pose"]["position"] == list(g.rest_position)
    assert (demo["hdd"]["mass"], demo["hdd"]["com"][2]) == (g.mass, g.com_offset)
    # One hole block, its frame at the entrance centre: the bore is the task's hole.
    blocks = [o for o in demo["objects"] if "hole" in o["shape"]]
    assert len(blocks) == 1 and not any(o["name"].startswith(("hole_wall", "hole_base")) for o in demo["objects"])
    x, y, z = blocks[0]["pose"]["position"]
    bore = blocks[0]["shape"]["hole"]
    assert (x, y) == g.hole_axis and z == pytest.approx(g.entrance_z, abs=1e-12)
    assert bore["diameter"] / 2 == g.hole_radius and z - bore["depth"] == pytest.approx(g.bottom_z, abs=1e-12)
    assert bore["depth"] == demo["peg_hole"]["depth"] and bore["diameter"] == demo["peg_hole"]["diameter"]

    grind_text = (SCENES / "demonstration_grinding.yaml").read_text()
    grind = yaml.safe_load(grind_text)
    robot_side = yaml.safe_load((SCENES / "grinding_plate.yaml").read_text())
    G = scripts.GRINDING
    pad = grind["hdd"]["tool_shape"]["cylinder"]
    assert pad == robot_side["payload"]["shape"]["cylinder"] and pad["radius"] == G.pad_radius
    # tcp 0.150 beyond the sensing frame, as on the robot
    assert grind["hdd"]["tool_pose"]["position"][2] == pytest.approx(
        0.150 + robot_side["payload"]["shape_pose"]["position"][2])
    assert grind["hdd"]["tool_pose"]["position"][2] + pad["half_length"] == pytest.approx(G.face_offset)
    assert grind["hdd"]["initial_pose"]["position"] == list(G.rest_position)
    plate = next(o for o in grind["objects"] if o["name"] == "plate")
    assert plate == next(o for o in robot_side["objects"] if o["name"] == "plate")
    assert plate["pose"]["position"][:2] == list(G.plate_center)
    assert [s / 2 for s in plate["shape"]["box"]["size"][:2]] == list(G.plate_half_size)
    assert plate["pose"]["position"][2] + plate["shape"]["box"]["size"][2] / 2 == pytest.approx(G.plate_top_z)
    regions = re.findall(r"region [AB]: world \(([-\d.]+), ([-\d.]+)[,)]", grind_text)
    assert [tuple(map(float, r)) for r in regions] == list(G.regions)
    assert "radius 0.03" in grind_text and G.region_radius == 0.03


def test_bad_script_arguments_are_refused():
    with pytest.raises(scripts.ScriptError, match="seed -1"):
        scripts.insertion_script(-1)
    with pytest.raises(scripts.ScriptError, match="seed 1.5"):
        scripts.grinding_script(1.5)
    with pytest.raises(scripts.ScriptError, match="unknown task 'polishing'"):
        scripts.make_script("polishing", 1)


# ---- the command lines: bad arguments ----------------------------------------------------------

def run_module(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args, message", [
    (["polishing", "--seed", "1", "--demonstration", "0"], "invalid choice: 'polishing'"),
    (["insertion", "--seed", "-3", "--demonstration", "0"], "seed -3: give a whole number"),
    (["insertion", "--seed", "1", "--demonstration", "-1"], "--demonstration -1"),
    (["insertion", "--seed", "1", "--demonstration", "0", "--rate", "50"], "--rate 50"),
    (["insertion", "--demonstration", "0"], "the following arguments are required: --seed"),
])
def test_demonstrator_refuses_bad_arguments(args, message):
    result = run_module("workcell.demonstration.demonstrator", *args)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr


def test_demonstrator_without_an_emulator_says_so():
    url = private_url()
    result = run_module("workcell.demonstration.demonstrator", "insertion", "--seed", "1",
                        "--demonstration", "0", "--wait-clock", "1", "--lcm-url", url)
    assert result.returncode == 1
    assert f"no SIM_CLOCK within 1 s on {url}" in result.stderr
    assert "Traceback" not in result.stderr


def test_generator_refuses_bad_arguments(tmp_path):
    afile = tmp_path / "file"
    afile.write_text("x")
    cases = [(["--out", str(tmp_path / "a"), "--insertion", "-1"], "give 0-1000"),
             (["--out", str(tmp_path / "a"), "--insertion", "many"], "'many' is not a whole number"),
             (["--out", str(afile)], "exists and is not a folder"),
             (["--out", str(tmp_path / "a"), "--jobs", "0"], "--jobs 0: give 1-16"),
             (["--out", str(tmp_path / "a"), "--insertion", "0", "--grinding", "0"], "nothing to generate"),
             (["--out", str(tmp_path / "a"), "--seed", "-5"], "--seed -5")]
    for args, message in cases:
        result = run_module("workcell.cli.demonstrate", *args)
        assert result.returncode == 2, (args, result.stderr)
        assert message in result.stderr and "Traceback" not in result.stderr, (args, result.stderr)
    assert not (tmp_path / "a" / "index.yaml").exists()


# ---- one real insertion through sim_bridge -----------------------------------------------------

# Its hand aims 0.11 deg and 0.5 mm off: well inside what the H7/h7 fit lets the hand free (scripts.MAX_AIM_TILT).
INSERTION_SEED = 4


@pytest.fixture(scope="module")
def insertion_log(tmp_path_factory):
    """The logger, the demonstrator and sim_bridge (free-running, at real-time pace so that a busy
    host does not starve the logger) on a private URL."""
    if not SIM_BRIDGE.exists():
        pytest.skip("sim_bridge is not built")
    folder = tmp_path_factory.mktemp("insertion")
    url = private_url()
    script = scripts.insertion_script(INSERTION_SEED)
    out = open(folder / "processes.out", "w")
    logger = subprocess.Popen([sys.executable, "-m", "workcell.cli.log", "ins", "--dir", str(folder),
                               "--channels", generate.CHANNELS, "--lcm-url", url], stdout=out, stderr=out)
    demonstrator = subprocess.Popen([sys.executable, "-m", "workcell.demonstration.demonstrator", "insertion",
                                     "--seed", str(INSERTION_SEED), "--demonstration", "4", "--lcm-url", url],
                                    stdout=out, stderr=subprocess.PIPE, text=True)
    try:
        line = demonstrator.stderr.readline()  # it has subscribed once it says so
        assert "waiting for SIM_CLOCK" in line, line
        sim = subprocess.Popen([str(SIM_BRIDGE), "--scene", str(SCENES / "demonstration.yaml"), "--mode", "freerun",
                                "--max-speed", "1", "--duration", str(script.duration + 3), "--seed", "7",
                                "--lcm-url", url], stdout=out, stderr=out)
        assert demonstrator.wait(timeout=60) == 0, demonstrator.stderr.read()
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=10)
    finally:
        for process in (demonstrator, logger):
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
                process.wait(timeout=10)
        out.close()
    logs = list(folder.glob("*.lcmlog"))
    assert len(logs) == 1, (folder / "processes.out").read_text()
    return logs[0], script


def test_real_insertion_goes_to_the_bottom_with_contact_forces(insertion_log):
    from workcell import logfile
    path, script = insertion_log
    g = scripts.INSERTION
    mocap = logfile.read_channel(path, "HDD_MOCAP")
    wrench = logfile.read_channel(path, "HDD_WRENCH")
    labels = logfile.read_channel(path, "DEMO_PHASE")
    commands = logfile.read_channel(path, "HDD_COMMAND")
    start = labels.messages[0].utime

    # DEMO_PHASE: the four phases in order, on change and repeated about once a second.
    distinct = []
    for msg in labels.messages:
        assert (msg.task, msg.demonstration) == (0, 4)
        if not distinct or distinct[-1] != (msg.utime, msg.phase, msg.phase_name):
            distinct.append((msg.utime, msg.phase, msg.phase_name))
    assert [d[2] for d in distinct] == ["approach", "align", "insert", "complete"]
    assert [d[1] for d in distinct] == [0, 1, 2, 3]
    assert [(u - start) * 1e-6 for u, _, _ in distinct] == pytest.approx([c[0] for c in script.phase_changes], abs=1e-6)
    # Labels sent, by their seq (what the demonstrator sent, whatever a starved logger lost of it).
    assert labels.messages[-1].seq - labels.messages[0].seq + 1 >= 4 + int(script.duration) - 1

    # HDD_COMMAND at 100 Hz or more on simulated time, counted by the commands' own seq and utime:
    # what the demonstrator sent, whatever a starved logger lost of it.
    seq, utime = commands.field("seq"), commands.field("utime")
    assert np.all(np.diff(seq) > 0) and np.all(np.diff(utime) > 0)
    assert (seq[-1] - seq[0]) / ((utime[-1] - utime[0]) * 1e-6) >= 100.0

    # Motion capture: the peg's tip ends at the bottom of the hole, on its axis.
    times = (mocap.field("utime") - start) * 1e-6
    rotations = np.array([scripts.quat_to_matrix(q) for q in mocap.field("body_pose.orientation")])
    tips = mocap.field("body_pose.position") + g.tip_offset * rotations[:, :, 2]
    end = times > script.duration - 0.2
    tip = tips[end].mean(axis=0)
    assert abs(tip[2] - g.bottom_z) < 1e-3
    assert math.hypot(tip[0] - g.hole_axis[0], tip[1] - g.hole_axis[1]) < 5e-4
    assert tips[times < 0.2, 2].mean() > g.entrance_z + 0.04   # and it started well above it

    # The F/T sensor: ~0 in free air while approaching, contact forces while inserting.
    forces = generate.contact_forces(mocap.field("utime"), rotations, wrench.field("utime"),
                                     wrench.field("force"), g.mass)
    wrench_times = (wrench.field("utime") - start) * 1e-6
    phases = {name: (s, e) for name, s, e in script.phase_intervals()}
    a0, a1 = phases["approach"]
    free = np.linalg.norm(forces[(wrench_times > a0 + 0.05) & (wrench_times < a0 + 0.6 * (a1 - a0))], axis=1)
    assert np.median(free) < 0.7
    inserting = np.linalg.norm(forces[(wrench_times >= phases["insert"][0]) & (wrench_times < phases["insert"][1])], axis=1)
    assert inserting.max() > 3.0
    # The raw reading carries the device's weight (0.8 kg) when nothing touches it.
    raw = np.linalg.norm(wrench.field("force")[(wrench_times > a0 + 0.05) & (wrench_times < a0 + 0.3)], axis=1)
    assert np.median(raw) == pytest.approx(g.mass * scripts.GRAVITY, abs=0.5)


def test_the_log_check_passes_the_real_log_and_names_what_is_wrong(insertion_log, tmp_path, monkeypatch):
    path, script = insertion_log
    # What a starved logger loses depends on the host's load; the generator test meets the real
    # limits (with its retries). Here: the rest of the checks.
    monkeypatch.setattr(generate, "MAX_MOCAP_GAP_S", 1.0)
    monkeypatch.setattr(generate, "MAX_DROPPED_FRACTION", 0.5)
    figures = generate.check_log(path, script, 4)
    assert figures["phases"] == list(scripts.INSERTION_PHASES)
    # The frames sim_bridge sent (960 Hz on simulated time), by their seq: the logged ones and those lost.
    assert abs(figures["tip_depth_error_mm"]) < 1.0
    assert figures["mocap_frames"] + figures["mocap_lost"] > 900 * script.duration
    with pytest.raises(generate.CheckFailed, match="a DEMO_PHASE label of task 0, demonstration 4, not 0, 5"):
        generate.check_log(path, script, 5)
    with pytest.raises(generate.CheckFailed, match=r"phase align labelled from [\d.]+ s, the script enters it at"):
        generate.check_log(path, scripts.insertion_script(INSERTION_SEED + 1), 4)
    with pytest.raises(generate.CheckFailed, match="a DEMO_PHASE label of task 0, demonstration 4, not 1, 4"):
        generate.check_log(path, scripts.grinding_script(INSERTION_SEED), 4)
    cut = tmp_path / "cut.lcmlog"
    data = Path(path).read_bytes()
    cut.write_bytes(data[:len(data) // 2 - 7])
    # Cut mid-event, half way: the reader says so, or the check finds what the lost half held
    # (the later phases' labels, or the motion capture's end), whichever the cut reaches first.
    with pytest.raises(generate.CheckFailed, match="truncated|covers|phases approach > align, the script's"):
        generate.check_log(cut, script, 4)
    empty = tmp_path / "empty.lcmlog"
    empty.write_bytes(b"")
    with pytest.raises(generate.CheckFailed, match="not in the log|no channel|HDD_MOCAP"):
        generate.check_log(empty, script, 4)


# ---- the generator -----------------------------------------------------------------------------

@needs_sim
def test_generate_writes_three_checked_logs_and_an_index(tmp_path):
    out = tmp_path / "set"
    result = run_module("workcell.cli.demonstrate", "--out", str(out), "--insertion", "2",
                        "--grinding", "1", "--seed", "1", timeout=240)
    assert result.returncode == 0, result.stderr
    progress = [line for line in result.stderr.splitlines() if re.match(r"\[\s*\d+/3\]", line)]
    assert sum(": ok," in line for line in progress) == 3, result.stderr
    index = yaml.safe_load((out / "index.yaml").read_text())
    entries = index["demonstrations"]
    assert [(e["task"], e["demonstration"]) for e in entries] == [("insertion", 0), ("insertion", 1), ("grinding", 0)]
    assert [e["labelled"] for e in entries] == [True, True, False]
    assert sorted(p.name for p in out.glob("*.lcmlog")) == ["grinding-000.lcmlog", "insertion-000.lcmlog",
                                                           "insertion-001.lcmlog"]
    for entry in entries:
        assert (out / entry["file"]).stat().st_size > 100000
        assert entry["duration"] == pytest.approx(scripts.make_script(entry["task"], entry["seed"]).duration, abs=1e-3)
        assert entry["checks"]["mocap_lost"] <= 0.01 * entry["checks"]["mocap_frames"]
    assert entries[2]["checks"]["press_force_mean_n"] > 2 * entries[2]["checks"]["glide_force_mean_n"]
    # Every attempt that failed (if the host starved the logger) is listed, with its seed.
    assert sum(e["attempts"] - 1 for e in entries) == len(index["failed_attempts"])
    assert not (out / ".work").exists()
    # A second run into the same folder must say so instead of mixing two sets.
    again = run_module("workcell.cli.demonstrate", "--out", str(out), "--insertion", "1")
    assert again.returncode == 2 and "already holds a demonstration set" in again.stderr


def test_a_recording_that_lost_data_is_retried_slower_with_the_same_seed_and_reported(tmp_path, monkeypatch, capsys):
    seeds_tried = []

    def fake_attempt(job, seed, out, max_speed):
        seeds_tried.append((job.task, job.number, seed, max_speed))
        if (job.number, seed, max_speed) == (1, 11, 2):     # the first try of insertion 1 loses data
            return generate.Attempt(seed, False, reason="motion capture has a gap of 40.0 ms", kept="failed/x",
                                    max_speed=max_speed, recording=True)
        (out / f"{generate.log_name(job)}.lcmlog").write_bytes(b"")
        return generate.Attempt(seed, True, figures={"tip_depth_error_mm": 0.1, "tip_axis_error_mm": 0.1,
                                                     "insert_force_peak_n": 5.0}, duration=6.0)

    monkeypatch.setattr(generate, "run_attempt", fake_attempt)
    index, lost = generate.generate(tmp_path, {"insertion": 3}, 10, jobs=1, labelled=2, max_speed=2,
                                    max_attempts=3, stream=sys.stderr)
    assert lost == []
    # insertion k tries seed 10 + k; the data was lost, not the demonstration: the retry runs the
    # same seed (the set stays the one a quiet host records) with the emulator at half the speed.
    assert seeds_tried == [("insertion", 0, 10, 2), ("insertion", 1, 11, 2), ("insertion", 1, 11, 1),
                           ("insertion", 2, 12, 2)]
    written = yaml.safe_load((tmp_path / "index.yaml").read_text())
    assert [e["seed"] for e in written["demonstrations"]] == [10, 11, 12]
    assert [e["labelled"] for e in written["demonstrations"]] == [True, True, False]
    assert written["failed_attempts"] == [{"task": "insertion", "demonstration": 1, "seed": 11, "max_speed": 2,
                                           "reason": "motion capture has a gap of 40.0 ms", "output": "failed/x"}]
    err = capsys.readouterr().err
    assert "insertion   1 seed 11: FAILED (motion capture has a gap of 40.0 ms); retrying with seed 11 at 1x" in err


def test_a_demonstration_that_always_fails_is_reported_not_dropped(tmp_path, monkeypatch):
    monkeypatch.setattr(generate, "run_attempt",
                        lambda job, seed, out, speed: generate.Attempt(seed, False, reason="jammed", kept="",
                                                                       max_speed=speed))
    index, lost = generate.generate(tmp_path, {"grinding": 1}, 1, jobs=1, labelled=0, max_speed=2,
                                    max_attempts=2, stream=sys.stderr)
    assert [(job.task, job.number) for job in lost] == [("grinding", 0)]
    written = yaml.safe_load((tmp_path / "index.yaml").read_text())
    assert written["demonstrations"] == []
    # A demonstration that failed (not the recording) is retried at the same speed.
    assert [(f["seed"], f["max_speed"]) for f in written["failed_attempts"]] == [(1, 2), (2, 2)]
