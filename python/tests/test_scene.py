"""Tests of workcell.scene: scenes read through sim_bridge's own loader (workcell._scene) and
variants written through it (docs/scenes.md)."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from workcell import paths, scene


def test_a_shipped_scene_reads_as_the_emulator_reads_it():
    s = scene.load("peg_hole")
    assert s.name == "peg_hole" and s.has_robot and Path(s.file) == paths.scene("peg_hole")
    assert np.allclose(s.robot.initial_joints, [0.0, 0.4012, -0.6807, 0.0, -0.4889, 0.0])
    assert s.robot.tool_frame == "tcp" and np.allclose(s.robot.base_pose, np.eye(4))
    walls = [b for b in s.bodies if b.name.startswith("hole_wall_")]
    assert len(walls) == 36 and all(b.shape.kind == "box" and not b.movable for b in walls)
    # The task: the hole's entrance at (0.45, 0, 0.040), 35 mm deep, 0.25 mm of play per side.
    hole, peg = s.peg_hole, s.peg
    assert np.allclose(hole.axis_xy, [0.45, 0.0]) and hole.entrance_z == pytest.approx(0.040)
    assert hole.bottom_z == pytest.approx(0.005) and hole.radius - peg.radius == pytest.approx(0.00025)
    assert peg.length == pytest.approx(0.08) and np.allclose(peg.tip_in_tool, [0, 0, 0.065])
    # The walls are tangent to the hole's circle (their inner faces 10 mm in from their centres).
    for b in walls:
        assert np.linalg.norm(b.pose[:2, 3] - hole.axis_xy) - b.shape.half_extents[0] == pytest.approx(
            hole.radius, abs=1e-6)


def test_camera_poses_in_base_link_follow_the_robot_base(tmp_path):
    v = scene.Variant("kinect_obstacles")
    v.data["robot"]["base_pose"] = {"position": [0.1, 0.0, 0.0], "rpy_deg": [0, 0, 90]}
    s = scene.load(v.write(tmp_path / "moved.yaml"))
    # World (1.9, -0.9, 1.1) seen from a base at (0.1, 0, 0) turned by +90 deg about z.
    assert np.allclose(s.camera_pose("KINECT")[:3, 3], [-0.9, -1.8, 1.1])
    assert np.allclose(s.camera_pose("KINECT", frame="world")[:3, 3], [1.9, -0.9, 1.1])
    k = s.camera("KINECT").intrinsics
    assert (k.width, k.height, k.cx, k.cy) == (320, 240, 159.5, 119.5) and k.fx > 0
    with pytest.raises(scene.SceneError, match="no camera named 'STEREO' .*KINECT"):
        s.camera("STEREO")


def test_a_variant_moves_the_hole_and_keeps_its_paths(tmp_path):
    T = np.eye(4)
    T[:3, 3] = [0.02, -0.01, 0.0]
    v = scene.Variant("peg_hole")
    v.name = "moved_hole"
    v.set_initial_joints([0.0, 0.4, -0.68, 0.0, -0.49, 0.0])
    v.move_objects(lambda o: o["name"].startswith("hole_"), T, peg_hole=True)
    (tmp_path / "sub").mkdir()
    out = v.write(tmp_path / "sub" / "scene.yaml")
    s, base = scene.load(out), scene.load("peg_hole")
    assert s.name == "moved_hole" and np.allclose(s.robot.initial_joints, [0.0, 0.4, -0.68, 0.0, -0.49, 0.0])
    assert np.allclose(s.peg_hole.axis_xy, [0.47, -0.01])
    assert np.allclose(s.body("hole_wall_07").pose, T @ base.body("hole_wall_07").pose, atol=1e-9)
    assert np.allclose(s.body("table").pose, base.body("table").pose)
    # The mesh of grasping_table's cup still resolves from another folder.
    g = scene.Variant("grasping_table").keep_cameras(["STEREO"], rate_hz=5)
    g.keep_objects(lambda o: not o.get("movable") or o["name"] == "cup")
    written = scene.load(g.write(tmp_path / "cup.yaml"))
    assert [c.name for c in written.cameras] == ["STEREO"] and written.cameras[0].rate_hz == 5
    assert Path(written.body("cup").shape.mesh_file).is_file()
    assert {b.name for b in written.bodies} == {"floor", "table", "cup"}


def test_an_added_object_and_a_bad_variant(tmp_path):
    v = scene.Variant("grasping_table_empty")
    pose = np.eye(4)
    pose[:3, 3] = [0.5, 0.0, 0.03]
    v.add_object("block", {"box": {"size": [0.03, 0.03, 0.06]}}, pose, movable=True, mass=0.1)
    s = scene.load(v.write(tmp_path / "block.yaml"))
    assert s.body("block").movable and np.allclose(s.body("block").pose, pose)
    bad = scene.Variant("grasping_table_empty")
    bad.add_object("block", {"box": {"size": [0.03, 0.03, 0.06]}}, pose, movable=True)   # no mass
    with pytest.raises(scene.SceneError, match=r"field 'objects\[\d+\]\.mass': missing"):
        bad.write(tmp_path / "bad.yaml")
    with pytest.raises(scene.SceneError, match="initial joints"):
        scene.Variant("peg_hole").set_initial_joints([0.0] * 5)


def test_errors_are_the_loaders(tmp_path):
    path = tmp_path / "typo.yaml"
    path.write_text(yaml.safe_dump({"name": "t", "robot": "none", "phyiscs": {"time_step": 0.001}}))
    with pytest.raises(scene.SceneError, match=r"typo.yaml:\d+: field 'phyiscs': unknown field"):
        scene.load(path)
    with pytest.raises(scene.SceneError, match="cannot open the scene file"):
        scene.load(tmp_path / "missing.yaml")
