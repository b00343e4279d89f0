"""Kinesthetic teaching end to end (thesis section 3.3, Figs. 3.11-3.12): the scripted operator leads
the emulated arm in lead-through (the payload identified first), the recorder writes the program,
the program is reproduced in the same cell, and again from its file by `program run --cell` with
the blends set to 0 (MODE_CARTESIAN_PATH, at rest at every key point).

The issue's figures: key points >= 50x fewer than the recorded samples, and the reproduced path
within 5 mm of the recorded one."""
import os

import numpy as np
import pytest

from workcell import _core, paths
from workcell.programming import keypoints as K
from workcell.programming import program as P
from workcell.programming import teach

SIM = str(paths.binary_path("sim_bridge"))
CONTROLLER = str(paths.binary_path("rt_controller"))
pytestmark = pytest.mark.skipif(not (os.path.exists(SIM) and os.path.exists(CONTROLLER)), reason="not built")


def test_record_reduce_reproduce_and_run_the_file_again(tmp_path, capsys):
    result = teach.record_and_reproduce(workdir=tmp_path / "teach")
    samples, keys = result["samples"], result["key_points"]
    # The script leads for 7.9 s of operator time with rests around it: about 13 s at 100 Hz.
    assert samples > 1000
    assert samples / keys >= 50, f"{samples} samples -> {keys} key points: only {samples / keys:.1f}x fewer"
    assert result["max_deviation_m"] <= 0.005, f"reproduced path {result['max_deviation_m'] * 1e3:.2f} mm off"
    report = result["report"]
    assert report.ok and [s.kind for s in report.steps] == ["move", "path", "gripper", "path", "gripper", "path"]
    assert all(s.mode.startswith("JOINT_TRAJECTORY") for s in report.steps if s.kind == "path")

    prog = P.load(result["program"], robot=_core.Robot())
    assert "front_left" in prog.names()                       # the script's mark
    assert [s.action for s in prog.steps if isinstance(s, P.Gripper)] == ["close", "open"]
    # The orientation-only part of the script (a wrist turn on the spot) is kept: two waypoints
    # at one position, turned by the script's 8 degrees or so.
    turned = [(a, b) for a, b in zip(prog.waypoints, prog.waypoints[1:])
              if np.linalg.norm(a.position - b.position) < 0.002 and
              P.rotation_angle(a.tcp[:3, :3].T @ b.tcp[:3, :3]) > np.radians(5)]
    assert turned, "the wrist turn on the spot is no key point"
    t, recorded, _, _ = teach.load_recording(result["recording"])
    assert len(t) == samples

    # The same file, blends 0: MODE_CARTESIAN_PATH stops at each key point; in a fresh cell.
    for step in prog.steps:
        if isinstance(step, P.PathStep):
            step.blend = 0.0
    sharp = P.save(prog, tmp_path / "sharp.yaml")
    from workcell.cli import program as program_cli
    capsys.readouterr()
    code = program_cli.main(["run", str(sharp), "--cell", "--workdir", str(tmp_path / "run"), "--json"])
    out = capsys.readouterr().out
    assert code == 0, out
    import json
    run = json.loads(out.strip().splitlines()[-1])
    assert run["ok"] and all(s["mode"] == "CARTESIAN_PATH" for s in run["steps"] if s["kind"] == "path")
    worst = max(s["deviation_m"] for s in run["steps"] if s["kind"] == "path")
    assert worst <= 0.005, f"the Cartesian path {worst * 1e3:.2f} mm off its lines"
