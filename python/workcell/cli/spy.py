"""`tools/workcell spy`: lcm-spy with every workcell type decoded (workcell.lcm_tools; docs/tools.md).

    python -m workcell.cli.spy [--lcm-url URL] [--print-classpath | --check]
    python -m workcell.cli.spy --log LOG [--lcm-url URL] [--print-classpath | --check]

On the bus, lcm-spy gets the build's types jar. With --log, the log's view: a jar of the log's own
types (lcm-gen --java from the definitions the log carries, workcell.logtypes.jar_for, cached beside
the Python classes) goes on the class path of lcm-logplayer-gui and lcm-spy, which run together on a
private bus (or --lcm-url): every channel of an old log decodes although the build's types changed.
A log without types is shown with the build's jar, and a line says so.
"""
import argparse
import os
import shlex
import subprocess
import sys
import warnings

from workcell.lcm_tools import (URL_HELP, ToolError, checked_log_file, checked_url, discover_spy_types,
                                expected_type_names, has_display, java_executable, run_command,
                                run_forwarding_signals, spy_classpath, spy_command, types_jar)

LOG_PLAYER_CLASS = "lcm.logging.LogPlayer"


def build_parser():
    parser = argparse.ArgumentParser(prog="workcell spy",
                                     description="Run lcm-spy with the workcell types jar on its class path; with "
                                     "--log, lcm-logplayer-gui and lcm-spy with a jar of the log's own types.")
    parser.add_argument("--lcm-url", metavar="URL",
                        help=URL_HELP + "; with --log: default a private bus of this host (ttl=0)")
    parser.add_argument("--log", metavar="LOG",
                        help="the log's view: play LOG with lcm-logplayer-gui and decode it in lcm-spy by the "
                             "types the log carries (a jar generated from them, cached)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--print-classpath", action="store_true",
                      help="print the class path and the java command instead of running it (no display needed)")
    mode.add_argument("--check", action="store_true",
                      help="check headless that lcm-spy finds and loads every workcell type (with --log: every "
                           "type of the log)")
    return parser


def spy(args):
    if args.log:
        return spy_log(args)
    url = checked_url(args.lcm_url)
    java = java_executable()
    classpath = spy_classpath()
    if args.print_classpath:
        print(classpath)
        print(shlex.join(spy_command("java", classpath, url)))
        return 0
    if args.check:
        return report_check(java, classpath)
    if not has_display():
        raise ToolError("no display ($DISPLAY is not set): lcm-spy is a window. On a desktop, run it there "
                        "(ssh -X also works), or print the class path and command with "
                        "`tools/workcell spy --print-classpath`; `--check` tests the types headless")
    command = spy_command(java, classpath, url)
    print(f"lcm-spy on {url} with {len(expected_type_names())} workcell types", flush=True)
    os.execv(java, command)


def report_check(java, classpath):
    """--check: every workcell type loads in lcm-spy's own class discovery."""
    from workcell.lcm_tools import BUILD_HINT

    expected = set(expected_type_names())
    loaded, errors = discover_spy_types(java, classpath)
    for error in errors:
        print(f"  {error}", file=sys.stderr)
    missing = sorted(expected - loaded)
    if missing:
        raise ToolError(f"lcm-spy cannot load {', '.join(missing)} from {types_jar()}: {BUILD_HINT}")
    print(f"lcm-spy loads all {len(expected)} workcell types: {', '.join(sorted(expected))}")
    return 0


# ----------------------------------------------------------------------------- the log's view

def log_jar(path):
    """(jar, the log's types {fingerprint: LogType}, notes) for the log's view: the jar of the
    log's own types, or the build's jar for a log without types (a note says so)."""
    from workcell import logfile, logtypes
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", logfile.LogTypesWarning)    # decoder.notes, printed by the caller
        try:
            decoder = logfile.LogDecoder(path)
        except logfile.LogError as error:
            raise ToolError(str(error))
    notes = [note for note in decoder.notes]
    if not decoder.from_log:
        notes.append(f"{path} carries no types: lcm-spy decodes it with this build's jar")
        return types_jar(), {}, notes
    left_out = {}
    try:
        jar = logtypes.jar_for(decoder.types, left_out)
    except logtypes.TypesEventError as error:
        raise ToolError(f"cannot make a jar of the types of {path}: {error}")
    for fingerprint, why in left_out.items():
        notes.append(f"{decoder.types[fingerprint].name} ({fingerprint.hex()}) is not in the jar: {why}")
    return jar, {fp: t for fp, t in decoder.types.items() if fp not in left_out}, notes


def player_command(java, classpath, url, log):
    """The java command line of lcm-logplayer-gui playing `log` onto `url`."""
    command = spy_command(java, classpath, url)
    return command[:command.index("lcm.spy.Spy")] + [LOG_PLAYER_CLASS, f"--lcm-url={url}", str(log)]


def spy_log(args):
    from workcell.bus import private_url
    path = checked_log_file(args.log)
    url = checked_url(args.lcm_url) if args.lcm_url else private_url()
    java = java_executable()
    jar, types, notes = log_jar(path)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    classpath = spy_classpath(jar)
    if args.print_classpath:
        print(classpath)
        print(shlex.join(player_command("java", classpath, url, path)))
        print(shlex.join(spy_command("java", classpath, url)))
        return 0
    if args.check:
        return report_log_check(java, classpath, jar, types, path)
    if not has_display():
        raise ToolError("no display ($DISPLAY is not set): lcm-logplayer-gui and lcm-spy are windows; "
                        "`--print-classpath` prints their commands, `--check` tests the log's jar headless")
    print(f"lcm-logplayer-gui and lcm-spy on {url}, {path} decoded by "
          + (f"its own {len(types)} types ({jar})" if types else "this build's types"), flush=True)
    player = subprocess.Popen(player_command(java, classpath, url, path))
    try:
        status, _ = run_forwarding_signals(spy_command(java, classpath, url))
    finally:
        if player.poll() is None:
            player.terminate()
        player.wait()
    return status


def report_log_check(java, classpath, jar, types, path):
    """--check --log: lcm-spy's own class discovery loads every type the log describes."""
    expected = {t.short_name for t in types.values() if t.name.startswith("workcell.")} or set(expected_type_names())
    loaded, errors = discover_spy_types(java, classpath)
    for error in errors:
        print(f"  {error}", file=sys.stderr)
    missing = sorted(expected - loaded)
    if missing:
        raise ToolError(f"lcm-spy cannot load {', '.join(missing)} of {path} from {jar}")
    print(f"lcm-spy loads all {len(expected)} types of {path} from {jar}: {', '.join(sorted(expected))}")
    return 0


def main(argv=None):
    return run_command("spy", spy, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
