"""The prefix rule of a robot's channels and frames (workcell.channels), and the C++ side
(lcmtypes/include/workcell/robot_channels.hpp, the processes' --prefix) held to the same names."""
import re
import subprocess
from pathlib import Path

import pytest

from workcell import paths
from workcell.channels import ROBOT_CHANNELS, RobotChannels, check_prefix, prefix_of, robot_of, split_channel

HEADER = Path(__file__).resolve().parents[2] / "lcmtypes" / "include" / "workcell" / "robot_channels.hpp"


def test_a_robot_channels_carry_its_prefix_and_its_frames_its_name():
    left = RobotChannels("LEFT_")
    assert left.dsa_status == "LEFT_DSA_STATUS" and left.controller_command == "LEFT_CONTROLLER_COMMAND"
    assert left.frame("base_link") == "left_base_link" and left.base_frame == "left_base_link"
    assert left.robot == "left" and prefix_of("left") == "LEFT_" and robot_of("LEFT_") == "left"
    single = RobotChannels()
    assert single.dsa_status == "DSA_STATUS" and single.base_frame == "base_link" and single.robot == ""
    assert [left.channel(n) for n in ROBOT_CHANNELS] == ["LEFT_" + n for n in ROBOT_CHANNELS]


@pytest.mark.parametrize("prefix", ["left_", "LEFT", "_", "1LEFT_", "LE FT_", "LEFT__", "LEFT_\n", "\nLEFT_", 7, None])
def test_a_malformed_prefix_is_refused_naming_the_rule(prefix):
    with pytest.raises(ValueError, match="upper-case letters and digits"):
        check_prefix(prefix)


@pytest.mark.parametrize("name", ["Left", "left\n", "1arm", "le-ft", "left_"])
def test_a_malformed_robot_name_is_refused(name):
    with pytest.raises(ValueError, match="lower-case"):
        prefix_of(name)


def test_channels_split_into_robot_and_name_and_the_cells_own_stay_whole():
    assert split_channel("RIGHT_GRIPPER_STATUS") == ("RIGHT_", "GRIPPER_STATUS")
    assert split_channel("A2_FT_WRENCH") == ("A2_", "FT_WRENCH")
    assert split_channel("CONTROLLER_STATUS") == ("", "CONTROLLER_STATUS")
    for cells in ("KINECT_RGB", "OBSTACLES", "SIM_TRUTH", "PLAN_REQUEST", "left_DSA_STATUS", "X-_DSA_STATUS"):
        assert split_channel(cells) == ("", cells)
    assert channel_names_of_the_header() == set(ROBOT_CHANNELS)


def channel_names_of_the_header():
    """The unprefixed names the C++ RobotChannels builds (`prefix + "NAME"`)."""
    return set(re.findall(r'prefix \+ "([A-Z_]+)"', HEADER.read_text()))


@pytest.mark.parametrize("binary", ["rt_controller", "sim_bridge"])
def test_the_processes_refuse_a_malformed_prefix_with_the_same_rule(binary, tmp_path):
    exe = paths.binary_path(binary)
    if not exe.exists():
        pytest.skip("not built")
    args = [str(exe), "--prefix", "left_"]
    if binary == "sim_bridge":
        args += ["--scene", str(paths.scene("empty_cell"))]
    out = subprocess.run(args, capture_output=True, text=True, timeout=30)
    assert out.returncode == 2, out.stderr
    assert "upper-case letters and digits" in out.stderr and "left_" in out.stderr


def test_sim_bridge_refuses_a_prefix_for_a_scene_of_several_robots():
    exe = paths.binary_path("sim_bridge")
    if not exe.exists():
        pytest.skip("not built")
    out = subprocess.run([str(exe), "--prefix", "LEFT_", "--scene", str(paths.scene("dual_arm")), "--duration", "0.01"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "names each robot" in out.stderr, out.stderr
