"""`tools/workcell log`: record LCM traffic into logs/ (workcell.lcm_tools; docs/tools.md), and
turn a log into the formats other tools read or back (cli/log_export.py, cli/log_import.py).

    python -m workcell.cli.log [NAME] [--channels REGEX] [--lcm-url URL] [--dir DIR]
    python -m workcell.cli.log export LOG (--mcap OUT.mcap | --npz OUT.npz | --csv DIR | --lerobot DIR)
    python -m workcell.cli.log import IN.mcap --out LOG
"""
import argparse
import datetime
import sys
from pathlib import Path

from workcell import bus
from workcell.paths import ROOT
from workcell.lcm_tools import (CHANNELS_HELP, LOG_NAME, LOGGER_RECEIVE_BUFFER, URL_HELP, ToolError, checked_regex,
                                checked_url, lcm_executable, new_log_path, run_command,
                                run_forwarding_signals)


def build_parser():
    parser = argparse.ArgumentParser(prog="workcell log",
                                     description="Record LCM traffic with lcm-logger into "
                                     "logs/<NAME>-YYYYmmdd-HHMMSS.lcmlog (the path is printed first). Ctrl-C stops.")
    parser.add_argument("name", nargs="?", default="workcell", metavar="NAME",
                        help="first part of the file name (default: workcell)")
    parser.add_argument("--channels", metavar="REGEX", help=CHANNELS_HELP)
    parser.add_argument("--lcm-url", metavar="URL", help=URL_HELP)
    parser.add_argument("--dir", metavar="DIR", help="folder for the log (default: logs/ at the top of the checkout)")
    return parser


def record(args):
    url = checked_url(args.lcm_url)
    channels = checked_regex(args.channels)
    if not LOG_NAME.fullmatch(args.name):
        raise ToolError(f"log name {args.name!r}: use letters, digits, '_', '-' and '.' "
                        "(it becomes part of the file name)")
    folder = Path(args.dir) if args.dir else ROOT / "logs"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ToolError(f"cannot create the log folder {folder}: {error.strerror}")
    path = new_log_path(folder, args.name, datetime.datetime.now())
    # A logger must keep up with bursts (lockstep runs, camera frames) while it waits for the
    # disk or the CPU: ask for a big socket buffer unless the URL sets one.
    url = bus.with_receive_buffer(url, LOGGER_RECEIVE_BUFFER)
    command = [lcm_executable("lcm-logger"), "--quiet", "--lcm-url", url]
    if channels:
        command += ["--channel", channels]
    command.append(str(path))
    print(path, flush=True)
    print(f"logging {channels or 'every channel'} on {url}; Ctrl-C stops", file=sys.stderr, flush=True)
    code, interrupted = run_forwarding_signals(command)
    if code != 0 and not (interrupted and path.exists()):
        raise ToolError(f"lcm-logger stopped with exit code {code} (its message is above)")
    size = path.stat().st_size if path.exists() else 0
    print(f"wrote {path} ({size} bytes)", file=sys.stderr)
    return 0


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    # The verbs are not log names: a log name is a free word, so they are taken first.
    if argv and argv[0] == "export":
        from workcell.cli import log_export
        return log_export.main(argv[1:])
    if argv and argv[0] == "import":
        from workcell.cli import log_import
        return log_import.main(argv[1:])
    return run_command("log", record, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
