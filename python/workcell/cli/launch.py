"""`tools/workcell launch FILE` (also `python -m workcell.launch FILE`): start the processes of a
launch file, prefix their output with their names, supervise them until they end or a signal
comes. The one signal-handling loop around workcell.launch.Launch; format and exit codes in
docs/launch.md.

Ctrl-C, SIGTERM and SIGHUP stop every process (SIGINT to each process group in reverse start
order, SIGKILL after its stop_timeout); a second signal kills everything at once.
"""
from __future__ import annotations

import argparse
import re
import shlex
import signal
import sys
import time

from workcell.bus import DEFAULT_LCM_URL
from workcell.cli import positive_number
from workcell.launch import (EXIT_OK, EXIT_TIMEOUT, EXIT_USAGE, Launch, LaunchError, LaunchFileError,
                             load_launch)

_VARIABLE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _variable_assignment(text):
    name, equals, value = text.partition("=")
    if not equals or not _VARIABLE_NAME.match(name):
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, not {text!r}")
    return name, value


def build_parser():
    parser = argparse.ArgumentParser(
        prog="tools/workcell launch",
        description="Start the processes of a launch file (launch/*.yaml; format in docs/launch.md), "
                    "prefix their output with their names, and supervise them. Ctrl-C stops them all.",
        epilog="exit codes: 0 clean end; 1 a required process failed or did not stop cleanly; "
               "2 bad command line or launch file, nothing started; 3 a process could not start or "
               "was not ready in time; 124 --timeout expired; otherwise the exit code of the "
               "exit_ends_launch process that ended the launch")
    parser.add_argument("file", help="the launch file (YAML)")
    parser.add_argument("--lcm-url", help=f"LCM URL for every process, instead of the file's lcm_url "
                                          f"(which defaults to {DEFAULT_LCM_URL})")
    parser.add_argument("--set", dest="overrides", metavar="NAME=VALUE", action="append",
                        type=_variable_assignment, default=[],
                        help="set a variable used as ${NAME} in the file (repeatable)")
    parser.add_argument("--only", metavar="NAME,...", action="append", default=[],
                        help="start only these processes (comma-separated; repeatable)")
    parser.add_argument("--timeout", metavar="S", type=positive_number,
                        help="stop everything after S seconds and exit 124")
    parser.add_argument("--check", action="store_true",
                        help="check the file and print what would run, start nothing")
    return parser


def _print_plan(spec):
    print(f"{spec.path}: {len(spec.processes)} process(es) on {spec.lcm_url}")
    for process in spec.processes:
        extras = [] if process.required else ["required: false"]
        if process.ready:
            extras.append(f"then waits for {process.ready.waiting_for(spec.lcm_url)}")
        if process.restart != "never":
            extras.append(f"restart on failure up to {process.max_restarts}x")
        if process.exit_ends_launch:
            extras.append("its exit ends the launch")
        suffix = f"  [{'; '.join(extras)}]" if extras else ""
        print(f"  {process.name}: {shlex.join(process.argv)}{suffix}")


class _Signals:
    """The first of SIGINT/SIGTERM/SIGHUP asks for a stop; a second one kills at once."""

    HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self, launch):
        self.launch = launch
        self.received = None
        self._previous = {}

    def __enter__(self):
        self._previous = {s: signal.signal(s, self._on_signal) for s in self.HANDLED}
        return self

    def __exit__(self, *exc):
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _on_signal(self, signum, _frame):
        if self.received is None and self.launch.end is None:
            self.received = signum
        else:
            self.launch.kill_now = True


def run(launch, timeout=None):
    """Runs the launch to its end (or a signal, or `timeout` s); the launcher's exit code."""
    begin = time.monotonic()
    with _Signals(launch) as signals:
        def interrupted():
            return signals.received is not None or (timeout is not None and time.monotonic() - begin >= timeout)

        try:
            if launch.start(interrupted):
                while launch.end is None and not interrupted():
                    launch.poll(Launch.TICK)
        except LaunchError:
            pass  # launch.end says why; the others are stopped
        if launch.end is None:
            if signals.received is not None:
                name = signal.Signals(signals.received).name
                launch.output.note(f"{name} received; stopping every process (again to kill them at once)")
                code = launch.stop()
            else:
                launch.output.note(f"--timeout {timeout:g} s reached; stopping every process")
                launch.stop()
                code = EXIT_TIMEOUT
        else:
            code = launch.stop()
    launch.output.note(f"summary: {launch.summary()}; exit {code}")
    return code


def main(argv=None):
    args = build_parser().parse_args(argv)
    only = [name.strip() for group in args.only for name in group.split(",") if name.strip()]
    try:
        spec = load_launch(args.file, lcm_url=args.lcm_url, overrides=dict(args.overrides), only=only or None)
        if args.check:
            _print_plan(spec)
            return EXIT_OK
        launch = Launch(spec)
    except LaunchFileError as error:
        for problem in error.problems:
            print(f"launch: error: {problem}", file=sys.stderr)
        print("launch: nothing was started", file=sys.stderr)
        return EXIT_USAGE
    return run(launch, args.timeout)


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C before anything was started
        sys.exit(128 + signal.SIGINT)
