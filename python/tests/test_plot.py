"""workcell.plot and tools/workcell plot (workcell.cli.plot): figures of logged fields over time, and
clear errors for what is not there."""
import subprocess
import sys

import lcm
import matplotlib.image
import pytest

from workcell import lcmtypes, logfile, plot
from workcell.cli import plot as plot_command

START_UTIME = 1_700_000_000_000_000


def write_log(path, n=50):
    log = lcm.EventLog(str(path), "w")
    for i in range(n):
        msg = lcmtypes.controller_status_t()
        msg.utime = 2_000_000 + 10_000 * i  # simulated time: 2.0 s on
        msg.seq = i
        msg.num_joints = 6
        msg.joint_position = [0.01 * i * (j + 1) for j in range(6)]
        msg.joint_velocity = [0.01 * (j + 1) for j in range(6)]
        msg.joint_reference = [0.0] * 6
        msg.joint_torque = [0.0] * 6
        msg.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
        msg.clearance = float("inf")
        msg.safety_text = "ok"
        log.write_event(START_UTIME + 3_000 * i, "CONTROLLER_STATUS", msg.encode())
    log.close()
    return path


@pytest.fixture
def log_path(tmp_path):
    return write_log(tmp_path / "hold.lcm")


def test_one_subplot_per_field_and_one_line_per_element(log_path):
    channel = logfile.read_channel(log_path, "CONTROLLER_STATUS")
    figure = plot.make_figure(channel, ["joint_position", "clearance", "tcp_pose.position[2]"])
    axes = figure.axes
    assert len(axes) == 3
    assert [len(ax.get_lines()) for ax in axes] == [6, 1, 1]
    assert [t.get_text() for t in axes[0].get_legend().get_texts()] == \
        ["joint_position[%d]" % j for j in range(6)]
    assert axes[0].get_ylabel() == "joint_position [rad]"  # the unit from the .lcm comment
    assert axes[2].get_ylabel() == "tcp_pose.position[2] [m]"
    assert axes[-1].get_xlabel().startswith("time [s]")
    # Message time by default: the messages' utime, 10 ms apart, from the first message.
    x = axes[0].get_lines()[0].get_xdata()
    assert x[0] == 0.0 and x[-1] == pytest.approx(0.49)
    log_time = plot.make_figure(channel, ["seq"], time_base="log")
    assert log_time.axes[0].get_lines()[0].get_xdata()[-1] == pytest.approx(0.147)


def test_cli_writes_a_png_with_the_right_axes(log_path, tmp_path):
    out = tmp_path / "figs" / "hold.png"
    run = subprocess.run([sys.executable, "-m", "workcell.cli.plot", str(log_path), "CONTROLLER_STATUS",
                          "joint_position", "joint_velocity", "--output", str(out),
                          "--title", "hold test", "--xlim", "0", "0.3"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == str(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    height, width = matplotlib.image.imread(out).shape[:2]
    expected_height = (0.8 + plot.SUBPLOT_HEIGHT_IN * 2) * plot.DPI  # two subplots
    assert (width, height) == (round(plot.FIGURE_WIDTH_IN * plot.DPI), round(expected_height))


def test_default_output_is_logs_name_channel(log_path, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(plot, "DEFAULT_OUTPUT_DIR", tmp_path / "logs")
    assert plot_command.main([str(log_path), "CONTROLLER_STATUS", "seq"]) == 0
    expected = tmp_path / "logs" / "hold_CONTROLLER_STATUS.png"
    assert capsys.readouterr().out.strip() == str(expected)
    assert expected.stat().st_size > 0


def test_missing_channel_or_field_is_a_clear_error(log_path, tmp_path, capsys):
    out = tmp_path / "x.png"
    assert plot_command.main([str(log_path), "DSA_STATUS", "motor_position", "-o", str(out)]) == 1
    error = capsys.readouterr().err
    assert "no channel DSA_STATUS" in error and "channels present: CONTROLLER_STATUS" in error

    assert plot_command.main([str(log_path), "CONTROLLER_STATUS", "joint_pos", "-o", str(out)]) == 1
    error = capsys.readouterr().err
    assert "controller_status_t has no field 'joint_pos'" in error
    assert "joint_position" in error and "tcp_pose.orientation" in error

    assert plot_command.main([str(log_path), "CONTROLLER_STATUS", "safety_text", "-o", str(out)]) == 1
    assert "is text, not numbers" in capsys.readouterr().err
    assert not out.exists()

    assert plot_command.main([str(tmp_path / "none.lcm"), "CONTROLLER_STATUS", "seq"]) == 1
    assert "no such log file" in capsys.readouterr().err


def test_a_truncated_log_still_plots_and_warns(log_path, tmp_path, capsys):
    cut = tmp_path / "cut.lcm"
    cut.write_bytes(log_path.read_bytes()[:-20])
    assert plot_command.main([str(cut), "CONTROLLER_STATUS", "seq", "-o", str(tmp_path / "c.png")]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "truncated" in err


def test_help_answers():
    run = subprocess.run([sys.executable, "-m", "workcell.cli.plot", "--help"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "--xlim" in run.stdout
