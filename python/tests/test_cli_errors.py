"""Every command of tools/workcell that reads a file, given a bad one: a missing file, a folder in its
place, binary garbage, an empty file, YAML of the wrong type (a list where a mapping belongs), or
a file where a folder belongs. Each must exit non-zero with one line on stderr that names the file
and no traceback; a traceback here is an exception out of main(), which fails the test.

The commands run in this process (main(argv)), as tools/workcell runs them with `python -m`; the
one subprocess case checks that path end to end for the reproduce case the issue reported.
"""
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "python" / "workcell" / "planning" / "scenarios" / "fig7_8.yaml"
# Lines a command prints after its error by design (documented in docs/launch.md).
EPILOGUES = {"launch: nothing was started"}


def bad_file(folder: Path, kind: str) -> Path:
    path = folder / f"{kind}.yaml"
    if kind == "folder":
        path.mkdir()
    elif kind == "binary":
        path.write_bytes(bytes(range(256)) * 3)
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "wrong_type":
        path.write_text("- a list\n- where a mapping belongs\n")
    return path


def bad_folder(folder: Path, kind: str) -> Path:
    """A set folder (learn --demos) whose index.yaml is bad, a file in its place, or none at all."""
    path = folder / f"set_{kind}"
    if kind == "folder":          # here: a file where the folder belongs
        path.write_text("not a folder\n")
    elif kind != "missing":
        path.mkdir()
        index = bad_file(folder, kind)
        if kind != "folder":
            os.replace(index, path / "index.yaml")
    return path


FILE_KINDS = ("missing", "folder", "binary", "empty", "wrong_type")
# (command, argv with {f} for the bad input, the bad input's maker, the kinds that apply)
COMMANDS = [
    ("replay", ["{f}"], bad_file, FILE_KINDS),
    ("replay", ["{f}", "--to-python", "json:dumps"], bad_file, FILE_KINDS),
    ("plot", ["{f}", "CONTROLLER_STATUS", "utime", "-o", "{tmp}/plot.png"], bad_file, FILE_KINDS),
    ("launch", ["{f}", "--check"], bad_file, FILE_KINDS),
    ("plan", ["--scenario", "{f}"], bad_file, FILE_KINDS),
    ("execute", ["--scenario", "{f}"], bad_file, FILE_KINDS),
    ("execute", ["--scenario", str(SCENARIO), "--scene", "{f}"], bad_file, FILE_KINDS),
    ("reproduce", ["insertion", "--model", "{f}"], bad_file, FILE_KINDS),
    ("reproduce", ["grinding", "--model", "{f}"], bad_file, FILE_KINDS),
    ("learn", ["insertion", "--demos", "{f}", "--out", "{tmp}/model.yaml", "--no-plots"], bad_folder, FILE_KINDS),
    ("grasp", ["classify", "--templates", "{f}", "--count", "1"], bad_file, FILE_KINDS),
    ("grasp", ["templates", "--check", "{f}"], bad_file, FILE_KINDS),
    # Output folders below a file: refused before anything runs.
    ("demonstrate", ["--out", "{f}/set"], bad_file, ("binary", "empty")),
    ("log", ["--dir", "{f}/logs"], bad_file, ("binary", "empty")),
    ("learn", ["insertion", "--demos", "{tmp}", "--out", "{f}/model.yaml"], bad_file, ("binary",)),
    ("view", ["{f}", "--screenshot", "{tmp}/frame.png"], bad_file, FILE_KINDS),
    ("view", ["{f}", "--port", "0"], bad_file, FILE_KINDS),
    # Not a tools/workcell command, but the log reader's own command line.
    ("workcell.logfile", ["{f}"], bad_file, FILE_KINDS),
    ("workcell.logfile", ["{f}", "--channel", "X", "--csv", "{tmp}/out.csv"], bad_file, FILE_KINDS),
]
CASES = [pytest.param(command, argv, maker, kind, id=f"{command} {' '.join(argv[:2])} [{kind}]")
         for command, argv, maker, kinds in COMMANDS for kind in kinds]


def run_main(command, argv, capsys):
    module = importlib.import_module(command if "." in command else f"workcell.cli.{command}")
    try:
        code = module.main(argv)
    except SystemExit as exit_:          # argparse and some commands exit this way
        code = exit_.code
    return code, capsys.readouterr().err


def assert_one_line_naming(code, err, name):
    lines = [line for line in err.strip().splitlines() if line not in EPILOGUES]
    assert code not in (0, None), err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert name in lines[0], lines[0]


@pytest.mark.parametrize("command, argv, maker, kind", CASES)
def test_a_bad_input_is_one_line_naming_it_and_a_failure(tmp_path, capsys, command, argv, maker, kind):
    bad = maker(tmp_path, kind)
    args = [a.replace("{f}", str(bad)).replace("{tmp}", str(tmp_path)) for a in argv]
    code, err = run_main(command, args, capsys)
    assert_one_line_naming(code, err, str(bad))


def test_plan_with_a_broken_urdf_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    model = ROOT / "model"
    for source in model.iterdir():
        (tmp_path / source.name).write_bytes(source.read_bytes())
    urdf = tmp_path / "lrmate200id7l.urdf"
    urdf.write_text("<robot><link")
    monkeypatch.setenv("WORKCELL_MODEL_DIR", str(tmp_path))
    code, err = run_main("plan", ["--scenario", str(SCENARIO)], capsys)
    assert_one_line_naming(code, err, str(urdf))


def test_a_binary_skill_model_through_python_m_is_one_line(tmp_path):
    """The issue's case end to end: `reproduce` with a binary model file gave a UnicodeDecodeError."""
    model = bad_file(tmp_path, "binary")
    done = subprocess.run([sys.executable, "-m", "workcell.cli.reproduce", "insertion", "--model", str(model)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert_one_line_naming(done.returncode, done.stderr, str(model))
    assert "not UTF-8 text" in done.stderr
