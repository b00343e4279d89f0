"""tools/workcell program and teach record given bad input: one line on stderr naming the file,
a non-zero exit, no traceback (main() raising fails the test); `program show` of a good file."""
import numpy as np
import pytest

from workcell import _core
from workcell.cli import program as program_cli
from workcell.cli import teach as teach_cli
from workcell.programming import program as P

ROBOT = _core.Robot()
HOME = [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]


def bad_file(folder, kind):
    path = folder / f"{kind}.yaml"
    if kind == "folder":
        path.mkdir()
    elif kind == "binary":
        path.write_bytes(bytes(range(256)) * 3)
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "wrong_type":
        path.write_text("- a list\n- where a mapping belongs\n")
    elif kind == "truncated":
        path.write_text("format: workcell-program/1\nname: x\nwaypoints:\n  - {name: p1, joints: [0, 0")
    return path


KINDS = ("missing", "folder", "binary", "empty", "wrong_type", "truncated")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("argv", [["show", "{f}"], ["run", "{f}"], ["run", "{f}", "--cell"]])
def test_program_refuses_a_bad_file_in_one_line(tmp_path, capsys, kind, argv):
    path = bad_file(tmp_path, kind)
    code = program_cli.main([a.replace("{f}", str(path)) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and str(path) in err[0] and "Traceback" not in err[0], err


@pytest.mark.parametrize("kind", KINDS)
def test_teach_refuses_a_bad_script_in_one_line(tmp_path, capsys, kind):
    path = bad_file(tmp_path, kind)
    code = teach_cli.main(["record", "--script", str(path), "--out", str(tmp_path / "out.yaml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and str(path) in err[0], err
    assert not (tmp_path / "out.yaml").exists()


def test_teach_refuses_an_output_it_cannot_write(tmp_path, capsys):
    assert teach_cli.main(["record", "--out", str(tmp_path / "no" / "such" / "p.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert teach_cli.main(["record", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert teach_cli.main(["record", "--out", str(tmp_path / "p.yaml"), "--reproduce"]) == 2
    assert "--reproduce needs --script" in capsys.readouterr().err


def test_program_show_prints_the_table_and_writes_the_plot(tmp_path, capsys):
    prog = P.Program("shown")
    for q in (HOME, [0.3, 0.1, 0.0, 0.0, -1.4, 0.0], [0.3, 0.2, 0.1, 0.0, -1.4, 0.2]):
        prog.add_waypoint(prog.next_name(), q, ROBOT.frame_pose(q))
    prog.steps += [P.Move("p1", 0.5), P.PathStep(["p2", "p3"], 0.05, 0.01), P.Gripper("close"), P.Wait(0.5)]
    path = P.save(prog, tmp_path / "shown.yaml")
    assert program_cli.main(["show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "program shown: 3 waypoints, 4 steps" in out
    assert "path through 2 points: p2, p3; 0.05 m/s; blend 10 mm" in out and "gripper close" in out
    png = tmp_path / "shown.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    parts = program_cli.planned_path(prog, ROBOT)
    assert [k for k, _ in parts] == ["move", "path"]
    np.testing.assert_allclose(parts[1][1][-1], prog.waypoint("p3").position)
