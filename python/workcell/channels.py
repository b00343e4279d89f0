"""The names a robot's channels and frames take on the bus: one place for the prefix rule.

A cell with one robot keeps the plain names (`DSA_STATUS`, `CONTROLLER_COMMAND`, frame
`base_link`). A cell with several robots gives each a name (`left`, `right`); every channel of that
robot's devices then carries the upper-case name and an underscore before it (`LEFT_DSA_STATUS`),
and its frames the lower-case name (`left_base_link`, `left_tcp`). Channels the cell shares
(cameras, `OBSTACLES`, `SIM_CLOCK`, `SIM_TRUTH`, `FRAMES`, `PLAN_*`, `SKILL_MODEL`, `NODE_STATUS`)
never take a prefix. The C++ side is `lcmtypes/include/workcell/robot_channels.hpp`; the two must
agree, and test_channels.py checks them against each other.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

# The channels of one robot's devices and of its controller, unprefixed.
ROBOT_CHANNELS = (
    "DSA_STATUS", "DSA_COMMAND", "FT_WRENCH", "GRIPPER_COMMAND", "GRIPPER_STATUS",
    "CONTROLLER_COMMAND", "CONTROLLER_STATUS", "TELEOP_TARGET", "OPERATOR_WRENCH",
)

_PREFIX = re.compile(r"([A-Z][A-Z0-9]*_)?")   # whole strings only (fullmatch: "$" lets a newline through)
_NAME = re.compile(r"[a-z][a-z0-9]*")


def check_prefix(prefix):
    """`prefix` if it is "" or upper-case letters and digits ending in one "_" ("LEFT_"); else ValueError."""
    if not isinstance(prefix, str) or not _PREFIX.fullmatch(prefix):
        raise ValueError("a channel prefix is empty or upper-case letters and digits with one '_' at the "
                         "end, like LEFT_; got %r" % (prefix,))
    return prefix


def prefix_of(robot):
    """The channel prefix of the robot named `robot` ("left" -> "LEFT_"; "" -> "")."""
    if robot == "":
        return ""
    if not isinstance(robot, str) or not _NAME.fullmatch(robot):
        raise ValueError("a robot's name is lower-case letters and digits, like left; got %r" % (robot,))
    return robot.upper() + "_"


def robot_of(prefix):
    """The robot name a channel prefix stands for ("LEFT_" -> "left"; "" -> "")."""
    return check_prefix(prefix)[:-1].lower()


@dataclass(frozen=True)
class RobotChannels:
    """The channel and frame names of one robot: `RobotChannels("LEFT_").controller_status`."""

    prefix: str = ""

    def __post_init__(self):
        check_prefix(self.prefix)

    @property
    def robot(self):
        return robot_of(self.prefix)

    def channel(self, name):
        """`name` (one of ROBOT_CHANNELS) with this robot's prefix."""
        if name not in ROBOT_CHANNELS:
            raise ValueError("%r is not a robot's channel; they are %s" % (name, ", ".join(ROBOT_CHANNELS)))
        return self.prefix + name

    def frame(self, name):
        """A frame of this robot ("base_link" -> "left_base_link")."""
        return (self.robot + "_" + name) if self.prefix else name

    dsa_status = property(lambda self: self.prefix + "DSA_STATUS")
    dsa_command = property(lambda self: self.prefix + "DSA_COMMAND")
    ft_wrench = property(lambda self: self.prefix + "FT_WRENCH")
    gripper_command = property(lambda self: self.prefix + "GRIPPER_COMMAND")
    gripper_status = property(lambda self: self.prefix + "GRIPPER_STATUS")
    controller_command = property(lambda self: self.prefix + "CONTROLLER_COMMAND")
    controller_status = property(lambda self: self.prefix + "CONTROLLER_STATUS")
    teleop_target = property(lambda self: self.prefix + "TELEOP_TARGET")
    operator_wrench = property(lambda self: self.prefix + "OPERATOR_WRENCH")
    base_frame = property(lambda self: self.frame("base_link"))


def split_channel(channel):
    """(prefix, unprefixed name) of a robot's channel, or ("", channel) for a shared one.

    `split_channel("LEFT_CONTROLLER_STATUS") == ("LEFT_", "CONTROLLER_STATUS")`; the log tools and the
    view use it to group a two-arm cell's channels by robot.
    """
    for name in ROBOT_CHANNELS:
        if channel == name:
            return "", name
        if channel.endswith("_" + name):
            prefix = channel[: -len(name)]
            if _PREFIX.fullmatch(prefix):
                return prefix, name
    return "", channel
