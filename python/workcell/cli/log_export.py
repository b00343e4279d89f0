"""`tools/workcell log export`: a log in the formats other tools read (workcell.logexport;
docs/tools.md).

    python -m workcell.cli.log export LOG --mcap OUT.mcap
    python -m workcell.cli.log export LOG --npz OUT.npz
    python -m workcell.cli.log export LOG --csv DIR
    python -m workcell.cli.log export LOG [LOG ...] --lerobot DIR
"""
import argparse
import sys

from workcell.lcm_tools import ToolError, checked_log_file, run_command


def build_parser():
    parser = argparse.ArgumentParser(prog="workcell log export",
                                     description="Export an LCM log: to MCAP (Foxglove, Lichtblick, the mcap "
                                     "tools), to numpy or CSV, or a set of demonstration logs to a LeRobot dataset.")
    parser.add_argument("logs", nargs="+", metavar="LOG", help="the log (several only with --lerobot)")
    out = parser.add_mutually_exclusive_group(required=True)
    out.add_argument("--mcap", metavar="OUT.mcap", help="an MCAP file: the raw layer and the viewable one")
    out.add_argument("--npz", metavar="OUT.npz", help="a numpy archive: one array per channel and field")
    out.add_argument("--csv", metavar="DIR", help="a folder with one CSV table per channel")
    out.add_argument("--lerobot", metavar="DIR", help="demonstration logs as a LeRobot (v3) dataset")
    parser.add_argument("--no-viewable", action="store_true",
                        help="with --mcap: the raw layer only (the viewable one can be made again from it)")
    return parser


def export(args):
    if len(args.logs) > 1 and not args.lerobot:
        raise ToolError("give one LOG (several are for --lerobot)")
    logs = [checked_log_file(p) for p in args.logs]
    if args.mcap:
        from workcell.logexport.mcap import export_mcap
        summary = export_mcap(logs[0], args.mcap, viewable=not args.no_viewable)
    elif args.npz:
        from workcell.logexport.tables import export_npz
        summary = export_npz(logs[0], args.npz)
    elif args.csv:
        from workcell.logexport.tables import export_csv
        summary = export_csv(logs[0], args.csv)
    else:
        from workcell.logexport.lerobot import export_lerobot
        summary = export_lerobot(logs, args.lerobot)
    print(summary)
    return 0


def main(argv=None):
    return run_command("log export", export, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
