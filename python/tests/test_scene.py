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
    # The task: the hole's entrance at (0.45, 0, 0.040), 35 mm deep, the thesis's H7/h7 fit: a
    # Ø25.400 mm hole, a Ø25.370 mm peg, 0.030 mm of diametral play.
    hole, peg = s.peg_hole, s.peg
    assert np.allclose(hole.axis_xy, [0.45, 0.0]) and hole.entrance_z == pytest.approx(0.040)
    assert hole.bottom_z == pytest.approx(0.005) and hole.diameter - peg.diameter == pytest.approx(0.000030, abs=1e-12)
    assert peg.length == pytest.approx(0.08) and np.allclose(peg.tip_in_tool, [0, 0, 0.065])
    # One static hole block realises it: its frame at the entrance centre, its bore the hole.
    block = s.hole_block()
    assert block.name == "hole_block" and not block.movable and block.shape.kind == "hole"
    assert np.allclose(block.pose, hole.pose) and block.shape.diameter == pytest.approx(hole.diameter, abs=1e-12)
    assert (block.shape.depth, block.shape.outer_radius, block.shape.height) == pytest.approx((0.035, 0.033, 0.040))
    assert not [b for b in s.bodies if b.name.startswith(("hole_wall", "hole_base"))]
    # Every other kind carries zeros for the hole's fields.
    table = s.body("table").shape
    assert table.kind == "box" and (table.depth, table.outer_radius, table.height) == (0.0, 0.0, 0.0)
    # The loose cell: the same block and peg, a Ø25.885 mm hole (0.515 mm of play).
    loose = scene.load("peg_hole_loose")
    assert loose.hole_block().shape.diameter - loose.peg.diameter == pytest.approx(0.000515, abs=1e-12)
    assert loose.peg_hole.diameter == pytest.approx(loose.hole_block().shape.diameter, abs=1e-12)
    with pytest.raises(scene.SceneError, match="no object with a hole shape"):
        scene.load("grinding_plate").hole_block()


def test_a_second_hole_block_is_named(tmp_path):
    v = scene.Variant("peg_hole")
    v.add_object("spare_block", {"hole": {"diameter": 0.0254, "depth": 0.035, "outer_diameter": 0.066, "height": 0.04}},
                 {"position": [0.3, 0.3, 0.04]})
    s = scene.load(v.write(tmp_path / "two.yaml"))
    assert s.body("spare_block").shape.kind == "hole"
    with pytest.raises(scene.SceneError, match=r"2 objects with a hole shape \(hole_block, spare_block\)"):
        s.hole_block()


def test_the_emulators_contacts_of_a_peg_in_its_hole():
    """workcell.scene.cylinder_hole_contacts against hand-computed cases in peg_hole's block
    (bore radius 12.700 mm, 35 mm deep) with its Ø25.370 mm peg (radius 12.685 mm)."""
    block = scene.load("peg_hole").hole_block().shape
    r, half = 0.012685, 0.040

    def contacts(x=0.0, lower_end=-0.030, reach=0.0):
        """The peg upright, `x` off the axis, its lower end at z = `lower_end` (its upper end out
        of the hole): the contacts, the deepest first."""
        T = np.eye(4)
        T[:3, 3] = [x, 0.0, lower_end + half]
        return sorted(scene.cylinder_hole_contacts(r, half, T, block, reach), key=lambda c: c["distance"])

    # Coaxial, 5 mm short of the bottom: 15 um from the wall all round, nothing touches.
    assert contacts() == []
    # Offset sideways by 0.020 mm: 0.005 mm into the wall at its lower rim and at the entrance
    # edge, the normal pushing it back (-x).
    deep = contacts(x=0.000020)
    assert {c["feature"] for c in deep if c["distance"] < 0} == {1, 2}
    for c in deep[:2]:
        assert c["distance"] == pytest.approx(-0.000005, abs=1e-9) and c["normal"][0] == pytest.approx(-1.0, abs=1e-6)
    # Offset 0.010 mm: 5 um clear of the wall; a contact only within reach.
    assert contacts(x=0.000010) == []
    assert contacts(x=0.000010, reach=0.00001)[0]["distance"] == pytest.approx(0.000005, abs=1e-9)
    # Pressed 0.002 mm into the bottom: its lower rim, the normal up.
    c = contacts(lower_end=-0.035002)[0]
    assert c["feature"] == 1 and c["distance"] == pytest.approx(-0.000002, abs=1e-9)
    assert c["normal"][2] == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ValueError, match="not a hole"):
        scene.cylinder_hole_contacts(r, half, np.eye(4), scene.load("peg_hole").body("table").shape)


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
    assert np.allclose(s.body("hole_block").pose, T @ base.body("hole_block").pose, atol=1e-9)
    assert s.body("hole_block").shape.diameter == base.body("hole_block").shape.diameter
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
