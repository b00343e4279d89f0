"""The short fuzz run of `tools/workcell test` (fuzz/README.md): every target, a fixed number of
inputs from a fixed seed, must find nothing; and every message type has its decoder target.

The long runs toward 10^7 executions per decoder are `tools/workcell fuzz --seconds S` (their
figures: fuzz/README.md). This one builds the fuzz build if needed (build-fuzz/, clang) and runs
each target for RUNS inputs, which start with its seed corpus (the real messages and the shipped
files): what is checked is the targets' properties on the seeds and a hundred mutations of
them, not a rate (a hundred: the entry-point targets run a controller or a scene per input under
the sanitizers at -O0, 10-25 inputs a second).
"""
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
WORKCELL = ROOT / "tools" / "workcell"
RUNS = 100


def _workcell_fuzz(*args):
    env = dict(os.environ)
    return subprocess.run([str(WORKCELL), "fuzz", *args], capture_output=True, text=True, env=env, cwd=ROOT)


@pytest.fixture(scope="module")
def listing():
    done = _workcell_fuzz("--list")
    assert done.returncode == 0, done.stderr[-3000:]
    return dict(line.split("\t") for line in done.stdout.splitlines() if line.strip())


def test_every_message_type_has_a_decoder_target_seeded_with_its_own_messages(listing):
    types = sorted(p.stem for p in (ROOT / "lcmtypes").glob("*.lcm"))
    assert types, "no lcmtypes/*.lcm"
    for name in types:
        assert listing.get(f"decode_{name}") == f"message:{name}"
    decoders = sorted(t for t in listing if t.startswith("decode_"))
    assert decoders == [f"decode_{name}" for name in types]


def test_every_entry_point_and_reader_has_a_target(listing):
    expected = {"controller_command", "skill_model", "obstacle_list", "teleop_target", "dsa_command", "point_cloud", "frame_list",
                "controller_config_file", "scene_file", "payload_file", "urdf_file", "drivetrain_file",
                "collision_file", "py_lcm_log", "py_decode", "py_skill_model_file", "py_skill_model_message",
                "py_launch", "py_config", "py_scene", "py_scenario", "py_frame_list"}
    assert expected <= set(listing)


def test_a_short_run_of_every_target_finds_nothing():
    done = _workcell_fuzz("--runs", str(RUNS), "--seed", "1")
    table = done.stdout
    assert done.returncode == 0, table + done.stderr[-3000:]
    rows = [line.split() for line in table.splitlines()[2:] if line and not line.startswith(("(", "-"))]
    rows = [r for r in rows if len(r) >= 7 and r[1].isdigit()]
    assert len(rows) >= 40
    for name, executions, _, crashes, sanitizer, _, artifacts in (r[:7] for r in rows):
        assert int(executions) >= RUNS, name  # seeds first, then RUNS mutations... at least RUNS
        assert (crashes, sanitizer, artifacts) == ("0", "0", "-"), name
