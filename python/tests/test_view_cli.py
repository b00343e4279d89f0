"""tools/workcell view's command line (workcell.cli.view): the options refused in one line, the
warning of a view served beyond this machine, and a screenshot that needs its log."""
import pytest

from workcell.cli import view


def test_a_host_beyond_this_machine_is_warned_about_and_loopback_is_not(capsys):
    view._warn_if_wide("127.0.0.1")
    view._warn_if_wide("localhost")
    assert capsys.readouterr().err == ""
    view._warn_if_wide("0.0.0.0")
    err = capsys.readouterr().err
    assert "no authentication" in err and "command the" in err and "ssh -L" in err


@pytest.mark.parametrize("argv, what", [
    (["--screenshot", "x.png"], "give the LOG"),
    (["--port", "70000"], "0..65535"),
    (["--size", "12x12"], "between 64x64"),
    (["--size", "wide"], "WIDTHxHEIGHT"),
    (["log.lcm", "--look-from", "1,nan,2"], "X,Y,Z"),
    (["log.lcm", "--at", "-1"], ">= 0"),
    (["--robots", "Left,right"], "lower-case letters and digits"),
    (["--robots", "LEFT_"], "lower-case letters and digits"),
    (["--robots", ","], "robots by name"),
])
def test_bad_options_are_refused_in_one_line(argv, what, capsys):
    with pytest.raises(SystemExit) as exit_:
        view.main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert what in err and "Traceback" not in err


def test_robots_are_named_by_their_lower_case_names_once_each():
    assert view.build_parser().parse_args(["--robots", "left,right,left"]).robots == ("left", "right")
    assert view.build_parser().parse_args([]).robots is None
