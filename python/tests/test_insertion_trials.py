"""workcell.trials.insertion and workcell.cli.reproduce without a cell: the task's geometry from the
scene (the H7/h7 hole and the loose one), the peg's penetration into the hole block through the
emulator's own contacts against hand-computed cases, the true pose from SIM_TRUTH, the link side
from the encoders, the failure reasons, the JSON summary's keys and the insertion options
(docs/learning.md, section 6). The trials themselves run in test/test_reproduction.py."""
import argparse
import math
import types

import numpy as np
import pytest

from workcell import lcmtypes, scene
from workcell.cell import pose_msg
from workcell.cli import reproduce
from workcell.trials import TrialError, insertion

R_PEG = 0.012685          # peg_hole's peg (Ø25.370 mm)
R_BORE = 0.0127           # its hole (Ø25.400 mm)


def tcp_for_tip(x_off=0.0, tip_above_bottom=0.010, task=None, R=insertion.UPRIGHT):
    """The TCP pose (base_link) that puts the peg's tip `x_off` (m) off the hole's axis along base x,
    `tip_above_bottom` (m) above the bottom, the peg along R's z."""
    task = task or insertion.peg_task()
    tip = np.array([task.hole_axis[0] + x_off, task.hole_axis[1], task.bottom_z + tip_above_bottom])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = tip - task.tip_offset * R[:, 2]
    return T


def test_the_task_is_the_scenes_hole_block_and_peg():
    tight, loose = insertion.peg_task(), insertion.peg_task("peg_hole_loose")
    assert tight.clearance == pytest.approx(0.000030, abs=1e-12) and loose.clearance == pytest.approx(0.000515, abs=1e-12)
    assert (tight.hole_radius, tight.peg_radius, tight.depth) == pytest.approx((R_BORE, R_PEG, 0.035))
    assert tight.block.kind == "hole" and tight.block.radius == pytest.approx(tight.hole_radius)
    np.testing.assert_allclose(tight.block_in_base[:3, 3], [0.45, 0.0, 0.040], atol=1e-12)
    assert tight.peg_half_length == pytest.approx(0.040) and tight.tip_offset == pytest.approx(0.065)
    assert tight.joint_stiffness.shape == (6,) and tight.joint_stiffness[1] == pytest.approx(6.0e4)
    # A scene file's path names the same task as the shipped scene's name.
    assert insertion.peg_task(scene.load("peg_hole").file) is tight
    with pytest.raises(TrialError, match="not a peg-hole task"):
        insertion.peg_task("grinding_plate")


def test_a_peg_hole_entry_that_is_not_the_blocks_bore_is_refused(tmp_path):
    v = scene.Variant("peg_hole")
    v.data["peg_hole"]["diameter"] = 0.0260
    with pytest.raises(TrialError, match="not the bore of the hole block 'hole_block'"):
        insertion.peg_task(v.write(tmp_path / "wider_task.yaml"))
    v = scene.Variant("peg_hole").keep_objects(["table"])
    with pytest.raises(TrialError, match="no object with a hole shape"):
        insertion.peg_task(v.write(tmp_path / "no_block.yaml"))


def test_penetration_against_hand_computed_cases():
    task = insertion.peg_task()
    # Coaxial, the tip 10 mm above the bottom: 15 um clear all round.
    assert insertion.block_penetration(tcp_for_tip(), task) == (0.0, "")
    # 0.020 mm off the axis in the 0.030 mm hole: 0.020 - 0.015 = 0.005 mm into the bore's wall
    # (at the peg's lower rim and at the entrance edge alike).
    depth, where = insertion.block_penetration(tcp_for_tip(0.000020), task)
    assert depth == pytest.approx(0.000005, abs=1e-9) and where in ("the bore's wall", "the entrance edge")
    # 0.010 mm off: still 5 um clear.
    assert insertion.block_penetration(tcp_for_tip(0.000010), task)[0] == 0.0
    # The tip pressed 0.003 mm into the bottom.
    depth, where = insertion.block_penetration(tcp_for_tip(tip_above_bottom=-0.000003), task)
    assert depth == pytest.approx(0.000003, abs=1e-9) and where == "the bottom"
    # Tilted: upright in the hole the peg may lean by atan(0.030 / 35) while its tip sits on the
    # axis at the bottom; leaning 0.1 deg, its upper part (from the tip at the bottom up to the
    # bore's top edge under the 1 mm chamfer, 34 mm) swings sideways by 34 mm x tan(0.1 deg) =
    # 0.059 mm there: that edge cuts it by 0.059 - 0.015 = 0.044 mm less the ellipse's share.
    lean = insertion.rotation_about([0.0, 1.0, 0.0], math.radians(0.1)) @ insertion.UPRIGHT
    depth, where = insertion.block_penetration(tcp_for_tip(tip_above_bottom=0.0001, R=lean), task)
    expected = (0.035 - 0.0001 - task.block.chamfer) * math.tan(math.radians(0.1)) - 0.000015
    assert depth == pytest.approx(expected, abs=1e-6) and where == "the entrance edge"
    # In the loose hole the same 0.020 mm off the axis touches nothing.
    loose = insertion.peg_task("peg_hole_loose")
    assert insertion.block_penetration(tcp_for_tip(0.000020, task=loose), loose)[0] == 0.0


def test_the_true_tool_pose_comes_from_sim_truth_when_the_emulator_publishes_it():
    task = insertion.peg_task()
    node = types.SimpleNamespace(subscribe=lambda channel, kind, handler: setattr(node, "handler", handler))
    truth = insertion._TrueTool(node, task)
    m = lcmtypes.sim_truth_t()
    m.frame, m.has_peg_hole, m.hole_diameter, m.peg_diameter = "world", True, 0.0254, 0.02537
    node.handler(m)
    assert truth.clearance == pytest.approx(0.00003, abs=1e-12)
    assert truth.tcp is None        # this build's sim_truth_t carries no tool pose: the encoders' estimate
    # A message with the robot's true TCP (the fields sim_bridge is asked to add).
    T = tcp_for_tip(0.000005)
    fake = types.SimpleNamespace(frame="world", has_peg_hole=True, hole_diameter=0.0254, peg_diameter=0.02537,
                                 has_robot=True, tool_pose=pose_msg(T), utime=1000)
    node.handler(fake)
    np.testing.assert_allclose(truth.tcp, T, atol=1e-12)     # peg_hole's base_link is the world
    assert truth.utime == 1000
    # Another frame than the world's is not taken for it.
    node.handler(types.SimpleNamespace(**{**vars(fake), "frame": "base_link", "utime": 2000}))
    assert truth.utime == 1000


def test_the_link_side_tcp_takes_the_gears_sag_under_the_arms_weight_away():
    from workcell import _core
    task = insertion.peg_task()
    q = np.array(insertion.PEG_HOLE_JOINTS)
    raw = np.asarray(_core.Robot().frame_pose(q, "tcp"))
    sagged = insertion.link_side_tcp(q, task)
    tip = lambda T: T[:3, 3] + task.tip_offset * T[:3, 2]   # noqa: E731
    shift = tip(sagged) - tip(raw)
    # The weight's torques on J2 and J3 over their gears' stiffness: the tip 0.40 mm towards the
    # base and 0.27 mm down (the status's pose is the motors': it does not see this).
    assert 0.0003 < np.linalg.norm(shift) < 0.0006 and shift[2] < 0


def test_failure_reasons_name_what_happened():
    task = insertion.peg_task()
    assert "wall penetration: the peg went 0.081 mm into the bore's wall at 1.20 s" in insertion.explain_penetration(
        0.000081, "the bore's wall", 1.2, 0.00005, (0.023, 0.00009, 0.003), task)
    assert "(limit 0.050 mm;" in insertion.explain_penetration(0.000081, "", 1.2, 0.00005, (0.023, 0.0, 0.0), task)
    assert "rests on the entrance face" in insertion.explain_failure((0.0352, 0.00044, 0.0), 0.0, 0.0, task)
    assert "jammed 20.0 mm deep" in insertion.explain_failure((0.015, 0.00001, 0.0), 0.0, 0.0, task)
    off = insertion.explain_failure((0.0001, 0.00012, 0.0), 0.0, 0.0, task, axis_tolerance=0.0001)
    assert "reached the bottom 0.120 mm off the axis (tolerance 0.100 mm)" in off


def _args(*argv):
    args = reproduce.build_parser().parse_args(["insertion", "--model", "m.yaml", *argv])
    assert reproduce.check_arguments(args) == []
    return args


def _run(index, success, penetration, reason="at the bottom", clearance=0.030, source="truth"):
    start = insertion.InsertionStart(0.0001, 0.0, 0.0, 0.0, 0.0, 0.002)
    return insertion.InsertionRun(index, start, success, reason, 3.0, 1.0, 0.01, 0.005, 0.01,
                                  penetration_mm=penetration, clearance_mm=clearance, pose_source=source,
                                  penetration_judged=source == "truth")


def test_the_json_summary_has_the_clearance_tolerances_and_the_deepest_penetration():
    args = _args("--scene", "peg_hole_loose", "--axis-tolerance-mm", "0.2", "--max-penetration-mm", "0.02")
    results = [_run(0, True, 0.004), _run(1, False, 0.031, "wall penetration: ..."), _run(2, True, 0.0)]
    summary = reproduce.insertion_summary(args, results, 12.3, "m.yaml")
    assert summary["clearance_mm"] == 0.030               # what SIM_TRUTH said
    assert summary["axis_tolerance_mm"] == 0.2 and summary["penetration_limit_mm"] == 0.02
    assert summary["max_wall_penetration_mm"] == 0.031 and summary["depth_tolerance_mm"] == 0.5
    assert summary["pose_source"] == "truth" and summary["penetration_judged"] is True
    assert summary["scene"].endswith("peg_hole_loose.yaml") and summary["successes"] == 2
    assert summary["failures"] == [{"trial": 1, "reason": "wall penetration: ...", "start": results[1].start.describe(),
                                    "penetration_mm": 0.031}]
    # Without SIM_TRUTH's figures: the scene's clearance, and the encoders' pose named.
    summary = reproduce.insertion_summary(args, [_run(0, True, 0.0, clearance=math.nan, source="encoders")], 1.0, None)
    assert summary["clearance_mm"] == pytest.approx(0.515) and summary["pose_source"] == "encoders"
    assert summary["penetration_judged"] is False
    # The defaults.
    summary = reproduce.insertion_summary(_args(), [], 0.0, None)
    assert (summary["axis_tolerance_mm"], summary["penetration_limit_mm"]) == (0.1, 0.05)
    assert summary["clearance_mm"] == pytest.approx(0.030) and summary["max_wall_penetration_mm"] == 0.0
    assert summary["scene"].endswith("peg_hole.yaml")


@pytest.mark.parametrize("argv, expected", [
    (["insertion", "--axis-tolerance-mm", "0"], "--axis-tolerance-mm 0: give 0.001-10"),
    (["insertion", "--max-penetration-mm", "-1"], "--max-penetration-mm -1: give 0-10"),
    (["insertion", "--max-penetration-mm", "nan"], "--max-penetration-mm nan"),
    (["insertion", "--scene", "grinding_plate"], "--scene grinding_plate: "),
    (["insertion", "--scene", "no_such_scene.yaml"], "--scene no_such_scene.yaml: "),
    (["grinding", "--scene", "peg_hole"], "--scene is for the insertion"),
])
def test_the_insertion_options_are_checked_before_anything_runs(argv, expected, tmp_path, capsys):
    code = reproduce.main([*argv, "--model", str(tmp_path / "model.yaml"), "--out", str(tmp_path / "out")])
    assert code == 2 and expected in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_scene_option_defaults_to_peg_hole_and_takes_a_file(tmp_path):
    assert _args().scene == "peg_hole"
    path = scene.Variant("peg_hole_loose").write(tmp_path / "copy.yaml")
    args = _args("--scene", str(path))
    assert insertion.peg_task(args.scene).clearance == pytest.approx(0.000515, abs=1e-12)
    assert isinstance(args, argparse.Namespace)
