"""Executed grasps (workcell.trials.grasping) and `tools/workcell grasp` (workcell.cli.grasp)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from workcell.geometry import matrix_quaternion, quaternion_matrix
from workcell.grasping import objects
from workcell.trials import grasping as execute
from workcell.grasping.classify import dissimilarity
from workcell.grasping.orientation import quaternion_deviation


def test_matrix_quaternion_round_trips_half_turns_and_random_rotations():
    # A gripper pointing down, turned about the vertical: a half turn about a horizontal axis,
    # where reading the signs off R - R^T fails (it did, in the orientation search).
    down = np.array([[0.88, -0.48, 0.0], [-0.48, -0.88, 0.0], [0.0, 0.0, -1.0]])
    u, _, vt = np.linalg.svd(down)
    rotations = [u @ vt] + list(Rotation.random(200, random_state=3).as_matrix())
    for R in rotations:
        q = matrix_quaternion(R)
        assert q[0] >= 0.0
        assert np.abs(quaternion_matrix(*q) - R).max() < 1e-12
    assert quaternion_deviation(rotations[0], rotations[0]) == pytest.approx(0.0, abs=1e-12)


def test_object_mass_follows_the_volume_and_is_clipped():
    cube = objects.ObjectModel("c", "humanoid", {}, [objects.box([0, 0, 0.025], [0.05, 0.05, 0.05])])
    assert execute.object_mass(cube) == pytest.approx(execute.DENSITY["humanoid"] * 0.05 ** 3)
    steel = objects.ObjectModel("s", "wrench", {}, [objects.box([0, 0, 0.025], [0.05, 0.05, 0.05])])
    assert execute.object_mass(steel) == execute.MASS_RANGE[1]
    tiny = objects.ObjectModel("t", "humanoid", {}, [objects.box([0, 0, 0.005], [0.01, 0.01, 0.01])])
    assert execute.object_mass(tiny) == execute.MASS_RANGE[0]


def test_trial_scene_places_the_object_mesh(tmp_path):
    placed = objects.placed_test_set(count=1, indices=[0])[1]  # pliers, index 0
    scene = execute.trial_scene(placed, tmp_path)
    doc = yaml.safe_load(scene.read_text())
    assert [c["name"] for c in doc["cameras"]] == [execute.CAMERA]
    assert doc["cameras"][0]["rate_hz"] == execute.CAMERA_RATE_HZ
    obj = doc["objects"][-1]
    assert obj["name"] == placed.name and obj["movable"]
    assert (tmp_path / obj["shape"]["mesh"]).read_text().count("\no part") == len(placed.model.parts)
    np.testing.assert_allclose(obj["pose"]["position"], placed.pose[:3, 3])
    yaw = math.radians(obj["pose"]["rpy_deg"][2])
    np.testing.assert_allclose([math.cos(yaw), math.sin(yaw)], placed.pose[:2, 0], atol=1e-12)
    assert execute.MASS_RANGE[0] <= obj["mass"] <= execute.MASS_RANGE[1]


def _grasp(*args):
    return subprocess.run([sys.executable, "-m", "workcell.cli.grasp", *args], capture_output=True, text=True, timeout=300)


def test_grasp_command_refuses_unknown_commands_and_categories():
    bad = _grasp("lift")
    assert bad.returncode == 2 and "unknown command 'lift'" in bad.stderr
    bad = _grasp("run", "--categories", "cup,teapot")
    assert bad.returncode == 2 and "teapot" in bad.stderr
    bad = _grasp("run", "--count", "0")
    assert bad.returncode == 2 and "--count" in bad.stderr


def test_grasp_classify_ends_with_the_json_figures(tmp_path):
    done = _grasp("classify", "--count", "1", "--json", "--plots", str(tmp_path))
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "confusion.png").read_bytes()[:4] == b"\x89PNG"
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert figures["total"] == len(objects.CATEGORIES)
    # The accuracy is the confusion matrix's diagonal, and one object per category is classified
    # right at least five times in six (docs/grasping.md: 119 of 120 on perceived clouds).
    confusion = np.array(figures["confusion"])
    assert confusion.sum() == figures["total"] and np.trace(confusion) == figures["correct"]
    assert figures["accuracy"] == pytest.approx(figures["correct"] / figures["total"])
    assert figures["correct"] >= figures["total"] - 1, figures["misclassified"]
    assert figures["cpd_ms_mean"] > 0.0


@pytest.fixture(scope="module")
def taught(tmp_path_factory):
    work = tmp_path_factory.mktemp("grasp")
    background = execute.take_background(work)
    library = execute.teach_templates(background, work, categories=("humanoid", "wrench"))
    return work, background, library


def test_taught_templates_are_the_perceived_source_objects(taught):
    _, _, library = taught
    for category in ("humanoid", "wrench"):
        template = library[category]
        model = objects.source_object(category)
        lo, hi = model.bounds()
        centre = execute.TEMPLATE_POSE[:3, :3] @ ((lo + hi) / 2) + execute.TEMPLATE_POSE[:3, 3]
        # The cloud is the object (no table: everything 3 mm above it), around where it was put.
        assert len(template.cloud) > 50
        assert template.cloud[:, 2].min() > 0.002
        assert np.linalg.norm(template.cloud.mean(axis=0)[:2] - centre[:2]) < 0.02
        assert len(template.grasps) == len(model.grasps)
        # One view per further heading, each turned back into the first one's frame: the same
        # object seen from other sides, lying where the first cloud lies.
        assert len(template.views) == len(execute.TEMPLATE_HEADINGS_DEG) - 1
        for view in template.views:
            assert np.linalg.norm(view.mean(axis=0)[:2] - centre[:2]) < 0.02
            assert dissimilarity(view, template.cloud) < 0.006


def test_a_grasp_runs_through_the_cell_to_a_verdict(taught):
    work, background, library = taught
    placed = [p for p in objects.placed_test_set(count=1, indices=[0]) if p.category == "humanoid"][0]
    figure = work / "transfer.png"
    result = execute.grasp_trial(placed, library, background, work / placed.name, figure=figure)
    assert figure.stat().st_size > 10_000 and figure.read_bytes()[:4] == b"\x89PNG"  # Fig. 6.1's panels
    # Perceived, classified between the two templates, a grasp chosen and executed to the lift,
    # and the verdict read from the object's true pose.
    assert result.points > 100
    assert result.predicted == "humanoid"
    assert result.grasp and result.quality >= 0.0
    assert result.details["approach_error_mm"] < 2.0
    assert np.linalg.norm(result.details["object_offset_mm"]) < 20.0  # where it was put, settled
    assert math.isfinite(result.lift), result.reason
    # Lifted: the verdict, and the object itself risen with the gripper by the emulator's truth
    # (its frame's height on SIM_TRUTH from the closed grasp to the end of the hold).
    assert result.success, result.reason
    rise = result.details["object_rise_mm"] * 1e-3
    assert rise >= execute.LIFT_HEIGHT - execute.LIFT_TOLERANCE, f"the object rose {rise * 1e3:.0f} mm"
    assert abs(rise - result.details["tcp_rise_mm"] * 1e-3) < execute.LIFT_TOLERANCE
    kept = json.loads((work / placed.name / "result.json").read_text())
    assert kept["name"] == placed.name and kept["reason"] == result.reason
    assert kept["details"]["approach_opening_mm"] <= objects.GRIPPER_MAX_WIDTH * 1e3
    assert np.loadtxt(work / placed.name / "cloud.xyz").shape == (result.points, 3)  # the cloud it saw


def test_grasp_slip_separates_sliding_from_turning_about_the_grasp():
    from workcell.grasping.templates import TOOL_OFFSET
    rel0 = np.eye(4)
    rel0[:3, 3] = [0.03, 0.0, 0.01]                      # the object's frame, seen from the TCP
    centre = np.array([0.0, 0.0, -TOOL_OFFSET])
    turn = np.eye(4)                                     # 20 deg about the grasp axis (y) through the centre
    turn[:3, :3] = Rotation.from_euler("y", 20, degrees=True).as_matrix()
    turn[:3, 3] = centre - turn[:3, :3] @ centre
    drift, angle = execute.grasp_slip(rel0, turn @ rel0)
    assert drift == pytest.approx(0.0, abs=1e-12) and angle == pytest.approx(math.radians(20))
    slide = np.eye(4)
    slide[:3, 3] = [0.0, 0.0, 0.007]
    drift, angle = execute.grasp_slip(rel0, slide @ rel0)
    assert drift == pytest.approx(0.007) and angle == pytest.approx(0.0, abs=1e-7)


def test_confusion_figure_refuses_a_matrix_of_the_wrong_size(tmp_path):
    from workcell.grasping.plots import confusion_figure
    confusion_figure(np.eye(3, dtype=int) * 2, ["a", "b", "c"], tmp_path / "c.png")
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="shape"):
        confusion_figure(np.eye(2), ["a", "b", "c"], tmp_path / "bad.png")


def test_the_trials_grasps_are_said_as_grasp_candidates_the_chosen_first():
    from types import SimpleNamespace

    from workcell import lcmtypes
    from workcell.grasping.templates import tcp_pose
    down = np.diag([1.0, -1.0, -1.0])
    moved = [objects.Grasp(f"g{i}", np.array([0.5, 0.02 * i, 0.05]), down) for i in range(3)]
    plan = execute.GraspPlan(SimpleNamespace(category="wrench"), moved, [0.4, -1.0, 0.7], choice=object(), index=0,
                             opening=0.03, openings=[0.03, 0.02, 0.04])
    msg = execute.candidate_list(plan, utime=5, cloud_seq=9)
    again = lcmtypes.decode(msg.encode(), lcmtypes.grasp_candidate_list_t)   # a valid packet
    assert (again.num_candidates, again.cloud_seq, again.frame) == (3, 9, "base_link")
    scores = [c.score for c in again.candidates]
    assert scores == [1.0, 0.7, 0.0], "the chosen grasp first, then by quality; a bad one at 0"
    assert [c.width for c in again.candidates] == [0.03, 0.04, 0.02]
    first = again.candidates[0]
    assert np.allclose(first.pose.position, tcp_pose(moved[0])[:3, 3])
    assert first.category == "wrench" and first.quality == pytest.approx(0.4)
