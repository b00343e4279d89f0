"""Tests of perception_pcl, the C++ point-cloud segmentation process (docs/perception_pcl.md),
against the emulator on private LCM URLs.

A snapshot of the empty workspace is taken from sim_bridge on grasping_table_empty.yaml; then
sim_bridge runs grasping_table.yaml and perception_pcl answers its stereo clouds on
OBJECT_CLOUDS; the camera's pose comes from sim_bridge's FRAMES. The answers are checked against
the loose objects at their true poses of the same instant (SIM_TRUTH: one object each, its points
inside the object's box, its centroid at the centroid of what the camera sees of the object and
within 1 cm of the true position in the table's plane) and against scikit-learn's DBSCAN on the
same down-sampled points (a cross-check; the process itself is PCL). Then malformed and good
FRAMES published by the test, bad packets, a cloud in the camera's optical frame, and
command-line mistakes.

The binary is $WORKCELL_BUILD_DIR/perception_pcl/perception_pcl, or $WORKCELL_PERCEPTION_PCL.
"""
import os
import random
import re
import signal
import subprocess
import time
from pathlib import Path

import lcm
import numpy as np
import pytest
import yaml
from sklearn.cluster import DBSCAN
from sklearn.metrics import adjusted_rand_score

import workcell
from workcell import frames, lcmtypes, paths, scene
from workcell.bus import with_receive_buffer

ROOT = Path(workcell.__file__).resolve().parents[2]
SIM_BRIDGE = paths.binary_path("sim_bridge")
PERCEPTION_PCL = Path(os.environ.get("WORKCELL_PERCEPTION_PCL")
                      or paths.binary_path("perception_pcl"))
SCENES = ROOT / "sim_bridge" / "scenes"
SCENE = SCENES / "grasping_table.yaml"
EMPTY_SCENE = SCENES / "grasping_table_empty.yaml"
EPS, MIN_SAMPLES, VOXEL, BACKGROUND_DISTANCE = 0.0125, 4, 0.005, 0.005  # perception_pcl's defaults
TOLERANCE = 0.01  # m: the bar for the centroids (docs/perception_pcl.md)

pytestmark = pytest.mark.skipif(not (SIM_BRIDGE.exists() and PERCEPTION_PCL.exists()),
                                reason="sim_bridge or perception_pcl is not built")


def private_url():
    return "udpm://239.255.76.67:%d?ttl=0" % random.randint(20000, 60000)


class Bus:
    """Raw packets per channel on a private URL, with a receive buffer large enough for clouds."""

    def __init__(self, channels):
        self.url = private_url()
        self.lc = lcm.LCM(with_receive_buffer(self.url, 4 << 20))
        self.packets = {ch: [] for ch in channels}
        for ch in channels:
            self.lc.subscribe(ch, lambda channel, data: self.packets[channel].append(data))

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.lc.handle_timeout(20)

    def spin_while(self, process, timeout):
        end = time.monotonic() + timeout
        while process.poll() is None and time.monotonic() < end:
            self.lc.handle_timeout(20)

    def decoded(self, channel, cls):
        return [lcmtypes.decode(d, cls) for d in self.packets[channel]]


def wait_for_text(log, text, process, timeout=20):
    end = time.monotonic() + timeout
    while text not in Path(log).read_text():
        assert process.poll() is None and time.monotonic() < end, Path(log).read_text()
        time.sleep(0.02)


def start_perception(bus, args, log):
    """perception_pcl on the bus, its stderr in `log`; returns once it waits for FRAMES (subscribed:
    sim_bridge, started next, gives the camera's pose)."""
    process = subprocess.Popen([str(PERCEPTION_PCL), "--lcm-url", bus.url, *map(str, args)],
                               stdout=subprocess.DEVNULL, stderr=open(log, "w"))
    wait_for_text(log, "waiting for FRAMES (stereo_depth_optical in base_link)", process)
    return process


def scene_frames(path=SCENE):
    """FRAMES as sim_bridge publishes it for the scene's base and cameras."""
    return frames.frame_list(frames.frames_of_scene(path), "test")


def run_sim_bridge(bus, scene, duration, log):
    """sim_bridge free-running `scene` at real-time pace (no controller: the brakes hold the arm)."""
    with open(log, "w") as out:
        sim = subprocess.Popen([str(SIM_BRIDGE), "--scene", str(scene), "--mode", "freerun",
                                "--max-speed", "1", "--duration", str(duration), "--lcm-url", bus.url],
                               stdout=out, stderr=subprocess.STDOUT)
        bus.spin_while(sim, 60)
        if sim.poll() is None:
            sim.kill()
    assert sim.wait() == 0, Path(log).read_text()


def stop(process, log):
    """SIGINT, and the stderr text once it has exited."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail("perception_pcl did not stop on SIGINT")
    return Path(log).read_text()


def summary_counts(text):
    """received, segmented, stale, refused from the exit summary."""
    m = re.search(r"(\d+) clouds received, (\d+) segmented, (\d+) dropped as stale, (\d+) refused", text)
    assert m, text
    return tuple(int(g) for g in m.groups())


# ---- the scene's truth -------------------------------------------------------------------------

def loose_objects(poses=None):
    """Each movable object of grasping_table.yaml: name, position, rotation, and its bounding box
    in its own frame (centre offset, half sizes); at `poses` ({name: 4x4}, e.g. SIM_TRUTH's) or
    where the scene puts them."""
    out = []
    for body in scene.load(SCENE).bodies:
        if not body.movable:
            continue
        shape, offset = body.shape, np.zeros(3)
        if shape.kind == "box":
            half = shape.half_extents
        elif shape.kind == "cylinder":
            half = np.array([shape.radius, shape.radius, shape.half_length])
        elif shape.kind == "capsule":
            half = np.array([shape.radius, shape.radius, shape.half_length + shape.radius])
        elif shape.kind == "mesh":
            vertices = np.array([[float(v) for v in line.split()[1:4]] for line in
                                 Path(shape.mesh_file).read_text().splitlines() if line.startswith("v ")])
            lo, hi = vertices.min(axis=0), vertices.max(axis=0)
            offset, half = (lo + hi) / 2, (hi - lo) / 2
        else:
            raise AssertionError("shape %s is not handled by the test" % shape.kind)
        pose = body.pose if poses is None else poses[body.name]
        rotation, position = pose[:3, :3], pose[:3, 3]
        out.append(dict(name=body.name, position=position, rotation=rotation,
                        centre=position + rotation @ offset, half=half))
    return out


def truth_at(truths, utime):
    """{name: 4x4} of the SIM_TRUTH message nearest `utime`: both come every 100 ms, at most a
    tick apart, in which a rolling object moves well under a tenth of a millimetre."""
    nearest = min(truths, key=lambda t: abs(t - utime))
    assert abs(nearest - utime) <= 1000, "no SIM_TRUTH within a tick of %d" % utime
    return {b.name: frames.pose_matrix(b.pose) for b in truths[nearest].bodies}


def inside(points, obj, margin):
    local = (np.asarray(points) - obj["centre"]) @ obj["rotation"]
    return np.all(np.abs(local) <= obj["half"] + margin, axis=1)


def cloud_points(msg):
    return np.asarray(msg.xyz, dtype=float).reshape(-1, 3)


def visible_centroid(cloud, obj):
    """The mean of the raw camera points on the object (inside its box + 3 mm) that are not within
    the background distance of the table top: what the camera sees of it, without PCL."""
    points = cloud[inside(cloud, obj, 0.003) & (cloud[:, 2] > BACKGROUND_DISTANCE)]
    assert len(points) > 20, obj["name"]
    return points.mean(axis=0)


# ---- the runs -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def background(tmp_path_factory):
    """A snapshot of grasping_table_empty.yaml's stereo clouds, written by --save-background."""
    tmp = tmp_path_factory.mktemp("perception_pcl")
    path = tmp / "empty.lcm"
    bus = Bus(["STEREO_POINTS"])
    process = start_perception(bus, ["--snapshot-frames", 5,
                                     "--save-background", path], tmp / "snapshot.err")
    run_sim_bridge(bus, EMPTY_SCENE, 1.0, tmp / "sim_empty.out")
    text = stop(process, tmp / "snapshot.err")
    assert process.returncode == 0, text
    assert "wrote the snapshot" in text and path.stat().st_size > 100000, text
    return path


@pytest.fixture(scope="module")
def cell(background, tmp_path_factory):
    """One second of grasping_table.yaml: the stereo clouds, OBJECT_CLOUDS and the summary."""
    tmp = tmp_path_factory.mktemp("perception_pcl_cell")
    bus = Bus(["STEREO_POINTS", "OBJECT_CLOUDS", "SIM_TRUTH"])
    process = start_perception(bus, ["--background", background], tmp / "perception.err")
    run_sim_bridge(bus, SCENE, 1.0, tmp / "sim.out")
    bus.spin(0.5)  # the answer to the last cloud
    text = stop(process, tmp / "perception.err")
    assert process.returncode == 0, text
    clouds = {m.seq: m for m in bus.decoded("STEREO_POINTS", workcell.point_cloud_t)}
    answers = bus.decoded("OBJECT_CLOUDS", workcell.object_cloud_list_t)
    truths = {m.utime: m for m in bus.decoded("SIM_TRUTH", workcell.sim_truth_t)}
    print("\nperception_pcl on grasping_table:", text.strip().splitlines()[-1])
    return dict(clouds=clouds, answers=answers, truths=truths, summary=text,
                raw_clouds=bus.packets["STEREO_POINTS"])


def test_empty_scene_is_grasping_table_without_its_loose_objects():
    full, empty = (yaml.safe_load(p.read_text()) for p in (SCENE, EMPTY_SCENE))
    assert empty["robot"] == full["robot"]
    assert empty["cameras"] == full["cameras"]
    assert empty["objects"] == [o for o in full["objects"] if not o.get("movable")]
    assert {o["name"] for o in empty["objects"]} == {"floor", "table"}


def test_sim_bridge_publishes_stereo_clouds_in_base_link(cell):
    assert len(cell["clouds"]) >= 5
    for msg in cell["clouds"].values():
        assert msg.frame == "base_link"
        assert msg.num_points > 50000 and np.all(np.isfinite(cloud_points(msg)))


def test_one_object_per_loose_object_at_its_centroid(cell):
    """Every answered cloud: each loose object is one OBJECT_CLOUDS entry, where SIM_TRUTH puts it
    at the cloud's instant (the emulator lets the rod and the capsule roll a few centimetres a
    second)."""
    checked = 0
    for answer in cell["answers"]:
        cloud = cell["clouds"].get(answer.cloud_seq)
        if cloud is None:   # the test's own socket lost it
            continue
        objects = loose_objects(truth_at(cell["truths"], cloud.utime))
        raw = cloud_points(cloud)
        assert answer.frame == "base_link" and answer.num_objects == len(objects), \
            [(o.id, o.num_points) for o in answer.objects]
        matched = set()
        for found in answer.objects:
            points = np.asarray(found.xyz).reshape(-1, 3)
            owners = [o for o in objects if inside(points, o, 0.003 + VOXEL).mean() > 0.98]
            assert len(owners) == 1, (found.id, [o["name"] for o in owners])
            truth = owners[0]
            matched.add(truth["name"])
            centroid = np.array(found.centroid)
            error = np.linalg.norm(centroid - visible_centroid(raw, truth))
            plane_error = np.linalg.norm(centroid[:2] - truth["position"][:2])
            print("%-14s %4d points, centroid error %.1f mm (seen part), %.1f mm in x-y to the "
                  "true position, %.1f mm in 3-D" % (truth["name"], found.num_points, 1e3 * error,
                                                      1e3 * plane_error,
                                                      1e3 * np.linalg.norm(centroid - truth["position"])))
            assert error < TOLERANCE, truth["name"]
            assert plane_error < TOLERANCE, truth["name"]
            np.testing.assert_allclose(found.extent, np.ptp(points, axis=0), atol=1e-6)
            np.testing.assert_allclose(found.centroid, points.mean(axis=0), atol=1e-5)
        assert matched == {o["name"] for o in objects}
        checked += 1
    assert checked >= 1, "no answered cloud"


def test_clusters_agree_with_scikit_learn_dbscan(cell):
    """scikit-learn's DBSCAN on the published (down-sampled, foreground) points finds the same
    clusters. Running it on these points alone is exact: removing noise and other clusters'
    points changes no core point's status."""
    assert cell["answers"]
    worst = 1.0
    for answer in cell["answers"]:
        points = np.concatenate([np.asarray(o.xyz).reshape(-1, 3) for o in answer.objects])
        ours = np.concatenate([np.full(o.num_points, k) for k, o in enumerate(answer.objects)])
        theirs = DBSCAN(eps=EPS, min_samples=MIN_SAMPLES).fit(points).labels_
        assert set(theirs) == set(range(answer.num_objects)), "noise or a different cluster count"
        worst = min(worst, adjusted_rand_score(ours, theirs))
    print("\nDBSCAN cross-check over %d answers: adjusted Rand index >= %.6f" % (len(cell["answers"]), worst))
    assert worst > 0.99


def test_normals_ids_and_keeping_up(cell):
    eye = scene.load(SCENE).camera_pose("STEREO")[:3, 3]
    for answer in cell["answers"]:
        for o in answer.objects:
            points, normals = np.asarray(o.xyz).reshape(-1, 3), np.asarray(o.normals).reshape(-1, 3)
            np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
            assert np.all(np.einsum("ij,ij->i", normals, eye - points) >= 0), o.id
    # The objects that stay put keep their ids from the first answer to the last.
    first, last = cell["answers"][0], cell["answers"][-1]
    ids = lambda answer: {o.id: np.array(o.centroid) for o in answer.objects}
    kept = [i for i, c in ids(first).items() if i in ids(last) and np.linalg.norm(ids(last)[i] - c) < 0.005]
    assert len(kept) >= 4, (ids(first), ids(last))
    # Every cloud is answered, dropped as stale or refused; nothing is queued or lost.
    received, segmented, stale, refused = summary_counts(cell["summary"])
    assert received == segmented + stale + refused and refused == 0
    assert len(cell["answers"]) == segmented
    assert [a.seq for a in cell["answers"]] == list(range(segmented))
    assert all(b.cloud_seq > a.cloud_seq for a, b in zip(cell["answers"], cell["answers"][1:]))
    assert "processing ms per cloud p50" in cell["summary"]


def test_malformed_frames_are_refused_then_a_good_list_places_the_camera(tmp_path):
    """A FRAMES list whose camera quaternion is not unit, and one with a NaN in another entry,
    are refused whole with the reason, once each; the process keeps waiting and takes the good
    list published next."""
    bus = Bus(["OBJECT_CLOUDS"])
    log = tmp_path / "perception.err"
    process = start_perception(bus, ["--max-rate", 0], log)
    good = scene_frames()
    scaled = scene_frames()
    camera = [i for i, f in enumerate(scaled.frames) if f.child == "stereo_depth_optical"][0]
    scaled.frames[camera].pose.orientation = [2.0 * q for q in scaled.frames[camera].pose.orientation]
    nan = scene_frames()
    nan.frames[0].pose.orientation = [float("nan"), 0.0, 0.0, 0.0]
    for msg in (scaled, scaled, nan):
        bus.lc.publish("FRAMES", msg.encode())
    wait_for_text(log, "a quaternion that is not finite", process)
    assert "OBJECT_CLOUDS on" not in log.read_text()
    bus.lc.publish("FRAMES", good.encode())
    wait_for_text(log, "OBJECT_CLOUDS on", process)
    text = stop(process, log)
    assert process.returncode == 0, text
    assert text.count("a quaternion that is not unit (|q| = 2)") == 1, text
    assert "FRAMES entry %d (world -> stereo_depth_optical)" % camera in text
    eye = scene.load(SCENE).camera_pose("STEREO")[:3, 3]
    assert "camera STEREO at (%g, %g, %g) in base_link (FRAMES)" % tuple(eye) in text, text


def test_bad_packets_are_refused_and_an_optical_frame_cloud_is_placed(cell, background, tmp_path):
    """Garbage, a truncated cloud, another type, an empty cloud, a NaN cloud and a cloud in an
    unknown frame are refused and counted; then the same cloud in base_link and in the camera's
    optical frame (placed by the FRAMES the test publishes) give the same objects."""
    pose = scene.load(SCENE).camera_pose("STEREO")
    bus = Bus(["OBJECT_CLOUDS"])
    log = tmp_path / "perception.err"
    process = start_perception(bus, ["--background", background, "--max-rate", 0], log)
    bus.lc.publish("FRAMES", scene_frames().encode())
    wait_for_text(log, "OBJECT_CLOUDS on", process)
    base = lcmtypes.decode(cell["raw_clouds"][0], workcell.point_cloud_t)

    def cloud(seq, xyz, frame="base_link"):
        msg = workcell.point_cloud_t()
        msg.utime, msg.seq, msg.frame = base.utime, seq, frame
        msg.num_points, msg.xyz = len(xyz), [list(map(float, p)) for p in xyz]
        msg.num_colors, msg.rgb = 0, []
        return msg.encode()

    wrench = workcell.wrench_t()
    wrench.frame = "ft_sensor"
    # The garbage first and alone, until it is reported: the others may supersede each other.
    bus.lc.publish("STEREO_POINTS", b"\x01\x02\x03")
    wait_for_text(log, "dropped an undecodable packet (3 bytes) on STEREO_POINTS", process)
    bad = [cell["raw_clouds"][0][:5000], wrench.encode(), cloud(101, []),
           cloud(102, np.full((100, 3), np.nan)), cloud(103, cloud_points(base)[:1000], "world")]
    optical = (cloud_points(base) - pose[:3, 3]) @ pose[:3, :3]
    good = [cloud(200, cloud_points(base)), cloud(201, optical, "stereo_depth_optical")]
    for packet in bad:
        bus.lc.publish("STEREO_POINTS", packet)
        bus.spin(0.15)
    for packet in good:   # each answered before the next: neither is superseded
        answered = len(bus.packets["OBJECT_CLOUDS"])
        bus.lc.publish("STEREO_POINTS", packet)
        end = time.monotonic() + 20
        while len(bus.packets["OBJECT_CLOUDS"]) == answered and time.monotonic() < end:
            bus.spin(0.05)
    text = stop(process, log)
    assert process.returncode == 0, text
    answers = bus.decoded("OBJECT_CLOUDS", workcell.object_cloud_list_t)
    assert [a.cloud_seq for a in answers] == [200, 201], text
    a, b = answers
    assert a.num_objects == b.num_objects == len(loose_objects())
    for x, y in zip(a.objects, b.objects):
        assert abs(x.num_points - y.num_points) <= 2
        np.testing.assert_allclose(x.centroid, y.centroid, atol=5e-4)
    received, segmented, stale, refused = summary_counts(text)
    assert received == 1 + len(bad) + len(good) and segmented == 2, text
    assert refused >= 1 and refused + stale == 1 + len(bad), text
    assert re.search(r"rejected %d packets on STEREO_POINTS" % refused, text), text


def run_cli(*args, timeout=20):
    result = subprocess.run([str(PERCEPTION_PCL), *map(str, args)], capture_output=True, text=True, timeout=timeout)
    return result.returncode, result.stdout + result.stderr


def test_command_line_mistakes_are_named(tmp_path):
    code, text = run_cli("--help")
    assert code == 0 and "usage: perception_pcl" in text
    code, text = run_cli("--voxel", "0")
    assert code == 2 and "--voxel '0': must lie in [0.0001, 1]" in text
    code, text = run_cli("--eps", "abc")
    assert code == 2 and "--eps 'abc': must be a number" in text
    code, text = run_cli("--bogus", "1")
    assert code == 2 and "unknown argument '--bogus'" in text
    for option in ("--calibration", "--scene"):   # the pose comes from FRAMES only
        code, text = run_cli(option, tmp_path / "cal.yaml")
        assert code == 2 and "unknown argument '%s'" % option in text
    code, text = run_cli("--region", "0,0,0,1,1")
    assert code == 2 and "--region needs six numbers" in text
    code, text = run_cli("--min-samples", "4.5")
    assert code == 2 and "--min-samples '4.5': must be an integer" in text
    code, text = run_cli("--duration", "0.3", "--lcm-url", private_url())
    assert code == 1 and "stopped before FRAMES placed camera STEREO" in text
    (tmp_path / "junk.lcm").write_bytes(b"not a cloud" * 100)
    url = private_url()
    process = subprocess.Popen([str(PERCEPTION_PCL), "--background", tmp_path / "junk.lcm", "--lcm-url", url],
                               stdout=subprocess.DEVNULL, stderr=open(tmp_path / "junk.err", "w"))
    wait_for_text(tmp_path / "junk.err", "waiting for FRAMES", process)
    lcm.LCM(url).publish("FRAMES", scene_frames().encode())
    assert process.wait(timeout=20) == 1
    assert "not a background snapshot" in (tmp_path / "junk.err").read_text()
