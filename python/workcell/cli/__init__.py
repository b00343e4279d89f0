"""workcell.cli: the commands of tools/workcell, one module per subcommand (cli/<command>.py, each
with a main(argv)), and the argument types they share (argparse `type=` callables, below).

Commands parse options, call a library (workcell.planning, .learning, .grasping, ...) and print;
nothing here is imported by a library or a process. docs/tools.md lists the commands.

A bad value becomes argparse's usual one-line error naming the option, e.g.
`--settle: expected a number > 0, not '-1'`.
"""
import argparse
import math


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
