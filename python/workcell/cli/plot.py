"""`tools/workcell plot`: plot fields of a logged channel over time into a PNG (workcell.plot).

    python -m workcell.cli.plot logs/run.lcm CONTROLLER_STATUS joint_position joint_torque[0]

The figure goes to `--output`, by default `logs/<log name>_<channel>.png` at the top of the
checkout; the path is printed. Exit code 1 for a log, channel or field that is not there. The
channel is decoded by the log's own types (workcell.logfile.read_channel): an old log plots after
its type changed; a log without types is plotted with this build's, and a warning line says so.
"""
import argparse
import os
import sys
from pathlib import Path

from workcell import logfile, plot


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="tools/workcell plot",
        description="Plot fields of one channel of an lcm-logger file over time into a PNG "
                    "(one subplot per field, one line per array element).")
    parser.add_argument("log", help="the lcm-logger file")
    parser.add_argument("channel", help="the channel, e.g. CONTROLLER_STATUS")
    parser.add_argument("fields", nargs="+", metavar="FIELD",
                        help="fields of the channel's type: joint_position, joint_position[2], "
                             "tcp_pose.position, ...")
    parser.add_argument("--output", "-o", metavar="PNG",
                        help="where to write the figure (default: logs/<log name>_<channel>.png)")
    parser.add_argument("--title", help="figure title (default: log, channel and type)")
    parser.add_argument("--xlim", nargs=2, type=float, metavar=("T0", "T1"),
                        help="time range to show, in seconds")
    parser.add_argument("--time", dest="time_base", choices=("message", "log"), default="message",
                        help="x axis: the messages' utime (default; simulated time under "
                             "emulation) or the logger's receive time")
    args = parser.parse_args(argv)
    output = Path(args.output) if args.output else plot.default_output(args.log, args.channel)
    with logfile.printed_warnings():
        try:
            channel = logfile.read_channel(args.log, args.channel)
            plot.plot_channel(channel, args.fields, output, args.title, args.xlim, args.time_base)
        except (logfile.LogError, plot.PlotError) as error:
            print("error: %s" % error, file=sys.stderr)
            return 1
    print(os.fspath(output))
    return 0


if __name__ == "__main__":
    sys.exit(main())
