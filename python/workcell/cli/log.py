"""`tools/workcell log`: record LCM traffic into logs/ with the project's logger, workcell_logger
(logger/; every log carries its message types, workcell.logtypes; docs/tools.md), and turn a log
into the formats other tools read or back (cli/log_export.py, cli/log_import.py).

    python -m workcell.cli.log [NAME] [--channels REGEX] [--lcm-url URL] [--dir DIR]
    python -m workcell.cli.log export LOG (--mcap OUT.mcap | --npz OUT.npz | --csv DIR | --lerobot DIR)
    python -m workcell.cli.log import IN.mcap --out LOG
"""
import argparse
import contextlib
import datetime
import os
import sys
import tempfile
import time
from pathlib import Path

from workcell import bus, logtypes, paths
from workcell.paths import ROOT
from workcell.lcm_tools import (BUILD_HINT, CHANNELS_HELP, LOG_NAME, LOGGER_RECEIVE_BUFFER, URL_HELP, ToolError,
                                checked_regex, checked_url, new_log_path, run_command, run_forwarding_signals)

LOGGER = ("logger", "workcell_logger")  # its folder of the build and its executable


def build_parser():
    parser = argparse.ArgumentParser(prog="workcell log",
                                     description="Record LCM traffic with workcell_logger into "
                                     "logs/<NAME>-YYYYmmdd-HHMMSS.lcmlog (the path is printed first); the log "
                                     "carries its message types (a types event on "
                                     f"{logtypes.TYPES_CHANNEL}). Ctrl-C stops.")
    parser.add_argument("name", nargs="?", default="workcell", metavar="NAME",
                        help="first part of the file name (default: workcell)")
    parser.add_argument("--channels", metavar="REGEX", help=CHANNELS_HELP)
    parser.add_argument("--lcm-url", metavar="URL", help=URL_HELP)
    parser.add_argument("--dir", metavar="DIR", help="folder for the log (default: logs/ at the top of the checkout)")
    return parser


def logger_binary():
    """The built workcell_logger; ToolError saying how to build it otherwise."""
    try:
        return paths.binary(*LOGGER)
    except paths.NotBuiltError:
        raise ToolError(f"the logger {paths.binary_path(*LOGGER)} is not built: {BUILD_HINT}") from None


@contextlib.contextmanager
def registry_file(types=None):
    """The logger's --types file (workcell.logtypes.write_registry of `types`, default the
    build's) as an open descriptor with no name left on disk: yields (fd, path to hand the child,
    /dev/fd/N). The file is written in a private temporary folder that is removed before the
    logger starts, so it outlives the run in no case (not even a kill -9 of this process)."""
    with tempfile.TemporaryDirectory(prefix="workcell-log-") as folder:
        registry = logtypes.write_registry(Path(folder) / "types.wctypes", types)
        fd = os.open(registry, os.O_RDONLY)
    try:
        yield fd, f"/dev/fd/{fd}"
    finally:
        os.close(fd)


def logger_command(binary, url, channels, registry, path):
    """The workcell_logger command line: every channel (or `channels`, a regex) of `url` into the
    new file `path`, types from `registry`; the logger stops if this process dies."""
    # --stop-with-parent: a kill -9 of this process still closes the log and ends the logger.
    command = [str(binary), "--lcm-url", url, "--types", str(registry), "--stop-with-parent"]
    if channels:
        command += ["--channel", channels]
    return command + [str(path)]


def wait_for_file(path, child, poll_s=0.005):
    """True once `path` exists, False if `child` ends first."""
    while not path.exists():
        if child.poll() is not None:
            return False
        time.sleep(poll_s)
    return True


def record(args):
    url = checked_url(args.lcm_url)
    channels = checked_regex(args.channels)
    if not LOG_NAME.fullmatch(args.name):
        raise ToolError(f"log name {args.name!r}: use letters, digits, '_', '-' and '.' "
                        "(it becomes part of the file name)")
    binary = logger_binary()
    folder = Path(args.dir) if args.dir else ROOT / "logs"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ToolError(f"cannot create the log folder {folder}: {error.strerror}")
    path = new_log_path(folder, args.name, datetime.datetime.now())
    # A logger must keep up with bursts (lockstep runs, camera frames) while it waits for the
    # disk or the CPU: ask for a big socket buffer unless the URL sets one.
    url = bus.with_receive_buffer(url, LOGGER_RECEIVE_BUFFER)
    def announce(logger):
        # "logging" is what launch files wait for: say it once the logger has subscribed (it
        # creates the file right after), so that what starts next is recorded from its first message.
        if wait_for_file(path, logger):
            print(f"logging {channels or 'every channel'} on {url}; Ctrl-C stops", file=sys.stderr, flush=True)

    with registry_file() as (fd, registry):
        command = logger_command(binary, url, channels, registry, path)
        print(path, flush=True)
        code, interrupted = run_forwarding_signals(command, pass_fds=(fd,), started=announce)
    if code != 0 and not (interrupted and path.exists()):
        raise ToolError(f"workcell_logger stopped with exit code {code} (its message is above)")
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
