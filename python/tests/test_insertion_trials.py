"""workcell.trials.insertion and workcell.cli.reproduce without a cell: the task's geometry from the
scene (the H7/h7 hole and the loose one), the peg's penetration into the hole block through the
emulator's own contacts against hand-computed cases, the true pose from SIM_TRUTH (waited for, and
a clear error without it), the failure reasons, the JSON summary's keys and the insertion options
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


def _truth_message(T=None, utime=1000, has_robot=True, frame="world"):
    """A sim_truth_t as sim_bridge publishes it in peg_hole (the H7/h7 hole), the robot's TCP at T."""
    m = lcmtypes.sim_truth_t()
    m.utime, m.frame, m.has_peg_hole, m.hole_diameter, m.peg_diameter = utime, frame, True, 0.0254, 0.02537
    m.has_robot = has_robot
    if T is not None:
        m.tool_pose = pose_msg(T)
    return m


def _truth_on_a_bus():
    node = types.SimpleNamespace(subscribe=lambda channel, kind, handler: setattr(node, "handler", handler))
    return insertion._TrueTool(node, insertion.peg_task()), node


class _Controller:
    """The controller client's time and wait as a lockstep cell advances them: 10 ms of simulated
    time per spin, SIM_TRUTH messages delivered at the times given."""

    def __init__(self, node, utime=500_000, deliveries=()):
        self.node, self.utime, self.deliveries, self.waits = node, utime, dict(deliveries), []

    def wait(self, done, what, timeout=30.0):
        self.waits.append(what)
        for _ in range(10_000):
            if done():
                return
            self.utime += 10_000
            if self.utime in self.deliveries:
                self.node.handler(self.deliveries.pop(self.utime))
        raise AssertionError("the wait did not end")


def test_the_true_tool_pose_comes_from_sim_truth():
    truth, node = _truth_on_a_bus()
    T = tcp_for_tip(0.000005)
    node.handler(_truth_message(T, utime=1000))
    assert truth.clearance == pytest.approx(0.00003, abs=1e-12)
    np.testing.assert_allclose(truth.tcp, T, atol=1e-12)     # peg_hole's base_link is the world
    assert truth.utime == 1000
    # A scene without a robot, or another frame than the world's, is not taken for it.
    node.handler(_truth_message(tcp_for_tip(0.0001), utime=2000, has_robot=False))
    node.handler(_truth_message(tcp_for_tip(0.0001), utime=3000, frame="base_link"))
    assert truth.utime == 1000
    np.testing.assert_allclose(truth.tcp, T, atol=1e-12)
    # Fresh at the controller's time: taken without waiting.
    controller = _Controller(node, utime=1000 + 100_000)
    np.testing.assert_allclose(truth.tcp_at(controller), T, atol=1e-12)
    assert controller.waits == []


def test_a_stale_or_missing_true_pose_is_waited_for_then_named():
    truth, node = _truth_on_a_bus()
    # None yet: waited for until it comes (here 0.2 s of simulated time later).
    T = tcp_for_tip(0.000010)
    controller = _Controller(node, utime=500_000, deliveries={700_000: _truth_message(T, utime=700_000)})
    np.testing.assert_allclose(truth.tcp_at(controller), T, atol=1e-12)
    assert controller.utime == 700_000 and "SIM_TRUTH" in controller.waits[0]
    # Older than 0.1 s and nothing newer comes: TrialError after TRUTH_WAIT_S of simulated time.
    controller = _Controller(node, utime=700_000 + 100_000 + 10_000)
    with pytest.raises(TrialError, match=r"no SIM_TRUTH with the robot's tool pose \(has_robot\) within 0.5 s "
                                         r"of simulated time \(the latest is 0.6[0-9]* s old\)"):
        truth.tcp_at(controller)
    assert controller.utime == 810_000 + round(1e6 * insertion.TRUTH_WAIT_S)
    # Only messages without the robot: none came.
    truth, node = _truth_on_a_bus()
    node.handler(_truth_message(utime=500_000, has_robot=False))
    with pytest.raises(TrialError, match=r"SIM_TRUTH .*\(none came\)"):
        truth.tcp_at(_Controller(node, utime=500_000))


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


def _run(index, success, penetration, reason="at the bottom", clearance=0.030):
    start = insertion.InsertionStart(0.0001, 0.0, 0.0, 0.0, 0.0, 0.002)
    return insertion.InsertionRun(index, start, success, reason, 3.0, 1.0, 0.01, 0.005, 0.01,
                                  penetration_mm=penetration, clearance_mm=clearance)


def test_the_json_summary_has_the_clearance_tolerances_and_the_deepest_penetration():
    args = _args("--scene", "peg_hole_loose", "--axis-tolerance-mm", "0.2", "--max-penetration-mm", "0.02")
    results = [_run(0, True, 0.004), _run(1, False, 0.031, "wall penetration: ..."), _run(2, True, 0.0)]
    summary = reproduce.insertion_summary(args, results, 12.3, "m.yaml")
    assert summary["clearance_mm"] == 0.030               # what SIM_TRUTH said
    assert summary["axis_tolerance_mm"] == 0.2 and summary["penetration_limit_mm"] == 0.02
    assert summary["max_wall_penetration_mm"] == 0.031 and summary["depth_tolerance_mm"] == 0.5
    assert "pose_source" not in summary and "penetration_judged" not in summary
    assert summary["scene"].endswith("peg_hole_loose.yaml") and summary["successes"] == 2
    assert summary["failures"] == [{"trial": 1, "reason": "wall penetration: ...", "start": results[1].start.describe(),
                                    "penetration_mm": 0.031}]
    # A trial that ended before SIM_TRUTH said the clearance (a cell that did not start): the scene's.
    summary = reproduce.insertion_summary(args, [_run(0, False, 0.0, "cell: ...", clearance=math.nan)], 1.0, None)
    assert summary["clearance_mm"] == pytest.approx(0.515)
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
