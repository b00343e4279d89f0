"""`tools/workcell spy`: lcm-spy with every workcell type decoded (workcell.lcm_tools; docs/tools.md).

    python -m workcell.cli.spy [--lcm-url URL] [--print-classpath | --check]
"""
import argparse
import os
import shlex
import sys

from workcell.lcm_tools import (URL_HELP, ToolError, checked_url, discover_spy_types, expected_type_names,
                                has_display, java_executable, run_command, spy_classpath, spy_command)


def build_parser():
    parser = argparse.ArgumentParser(prog="workcell spy",
                                     description="Run lcm-spy with the workcell types jar on its class path.")
    parser.add_argument("--lcm-url", metavar="URL", help=URL_HELP)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--print-classpath", action="store_true",
                      help="print the class path and the java command instead of running it (no display needed)")
    mode.add_argument("--check", action="store_true",
                      help="check headless that lcm-spy finds and loads every workcell type")
    return parser


def spy(args):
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
    from workcell.lcm_tools import BUILD_HINT, types_jar

    expected = set(expected_type_names())
    loaded, errors = discover_spy_types(java, classpath)
    for error in errors:
        print(f"  {error}", file=sys.stderr)
    missing = sorted(expected - loaded)
    if missing:
        raise ToolError(f"lcm-spy cannot load {', '.join(missing)} from {types_jar()}: {BUILD_HINT}")
    print(f"lcm-spy loads all {len(expected)} workcell types: {', '.join(sorted(expected))}")
    return 0


def main(argv=None):
    return run_command("spy", spy, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
