"""`tools/workcell log import`: the LCM log back from an MCAP file's raw layer, byte for byte
(workcell.logexport.mcap; docs/tools.md).

    python -m workcell.cli.log import IN.mcap --out LOG
"""
import argparse
import sys

from workcell.lcm_tools import run_command


def build_parser():
    parser = argparse.ArgumentParser(prog="workcell log import",
                                     description="Rebuild the LCM log an MCAP file was exported from "
                                     "(tools/workcell log export --mcap), byte-identical to it.")
    parser.add_argument("mcap", metavar="IN.mcap")
    parser.add_argument("--out", required=True, metavar="LOG", help="the LCM log to write (not overwritten)")
    return parser


def do_import(args):
    from workcell.logexport.mcap import import_mcap
    print(import_mcap(args.mcap, args.out))
    return 0


def main(argv=None):
    return run_command("log import", do_import, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
