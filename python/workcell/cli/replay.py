"""`tools/workcell replay`: play an lcm-logger file back onto LCM, or through a Python function
offline (workcell.lcm_tools, workcell.logfile; docs/tools.md). A log cut short or corrupt is
played up to the damage, which is then named with its byte offset; the exit code is then 1.
The log's types events (WORKCELL_LOG_TYPES) describe the file, not the cell: they are not published
unless --with-types; --to-python decodes every message by the log's own types (workcell.logfile).

    python -m workcell.cli.replay FILE [--speed X] [--channels REGEX] [--lcm-url URL] [--loop]
    python -m workcell.cli.replay FILE --to-python MODULE:FUNCTION [--speed X] [--channels REGEX]
"""
import argparse
import sys

from workcell.lcm_tools import (CHANNELS_HELP, URL_HELP, ToolError, checked_log_file, checked_regex, checked_url,
                                replay_to_lcm, replay_to_python, run_command)


def build_parser():
    parser = argparse.ArgumentParser(prog="workcell replay",
                                     description="Play an lcm-logger file back onto LCM, or with --to-python "
                                     "through a Python function offline. A log cut short or corrupt is played "
                                     "up to the damage, which is named; the exit code is then 1.")
    parser.add_argument("file", metavar="FILE", help="the lcm-logger file")
    parser.add_argument("--speed", type=float, metavar="X",
                        help="playback speed factor (default: 1 on LCM, as fast as possible with --to-python)")
    parser.add_argument("--channels", metavar="REGEX", help=CHANNELS_HELP)
    parser.add_argument("--lcm-url", metavar="URL", help=URL_HELP)
    parser.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    parser.add_argument("--with-types", action="store_true",
                        help="also publish the log's types events (channel WORKCELL_LOG_TYPES); by default "
                        "they are not published: they describe the file, not the cell")
    parser.add_argument("--to-python", metavar="MODULE:FUNCTION",
                        help="no network: call FUNCTION(channel, msg, log_utime) for each message, "
                        "msg decoded by the log's own types (this build's for a log without them), "
                        "log_utime when the logger received it (µs; the message's own time is msg.utime)")
    return parser


def replay(args):
    path = checked_log_file(args.file)
    channels = checked_regex(args.channels)
    if args.speed is not None and not args.speed > 0:
        raise ToolError(f"--speed {args.speed:g}: give a positive factor (1 = as logged, 2 = twice as fast)")
    if args.to_python:
        if args.lcm_url:
            raise ToolError("--to-python replays offline, without the network: drop --lcm-url")
        if args.with_types:
            raise ToolError("--with-types publishes the types events on LCM; --to-python reads them itself")
        return replay_to_python(path, args.to_python, channels, args.speed, args.loop)
    url = checked_url(args.lcm_url)
    speed = 1.0 if args.speed is None else args.speed
    return replay_to_lcm(path, url, channels, speed, args.loop, with_types=args.with_types,
                         announce=f"replaying {path} ({channels or 'every channel'}) on {url} at speed {speed:g}"
                         + (", looping; Ctrl-C stops" if args.loop else ""))


def main(argv=None):
    return run_command("replay", replay, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
