"""workcell.cli: the commands of tools/workcell, one module per subcommand (cli/<command>.py, each
with a main(argv)), and the argument types they share (argparse `type=` callables, below).

Commands parse options, call a library (workcell.planning, .learning, .grasping, ...) and print;
no library or process imports a command module. The argument types are shared by the commands
and the processes' own option parsers. docs/tools.md lists the commands.

A bad value becomes argparse's usual one-line error naming the option, e.g.
`--settle: expected a number > 0, not '-1'`.
"""
import argparse
import math
import sys


def _number(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, not {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, not {text!r}")
    return value


def positive_number(text):
    """A finite float > 0."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, not {text!r}")
    return value


def nonnegative_number(text):
    """A finite float >= 0."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, not {text!r}")
    return value


def built_robot(who):
    """The default robot model of the build (workcell._core.Robot()), or None after saying on
    stderr in one line that `who` needs the build, or why the model files were refused
    (file:line: what; the caller exits)."""
    try:
        from workcell import _core
    except ImportError as error:
        print(f"error: {who} needs the build ({error}); run tools/workcell build", file=sys.stderr)
        return None
    try:
        return _core.Robot()
    except _core.ModelError as error:  # a broken URDF or drive-train file ($WORKCELL_MODEL_DIR)
        print(f"error: {who}: the robot model: {error}", file=sys.stderr)
        return None


def scenario_or_none(path, robot, who):
    """The planning scenario at `path` for `robot`, or None after saying on stderr why it was
    refused (the caller exits with its usage code)."""
    from workcell.planning.problem import ScenarioError, load_scenario
    try:
        return load_scenario(path, robot)
    except ScenarioError as error:
        print(f"{who}: {error}", file=sys.stderr)
        return None


def segment_list(text):
    """Path segment numbers as the thesis counts them (from 1), comma-separated: "3,4" -> [3, 4]."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected segment numbers like 3,4, not {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"segment numbers start at 1, got {text!r}")
    return values
