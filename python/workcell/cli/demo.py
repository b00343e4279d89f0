"""`tools/workcell demo` (also `python -m workcell.demo`): the main demo's command line; the parts,
the run and the table are workcell.demo. README.md, "The demo"."""
import argparse
import datetime
import os
import sys
from pathlib import Path

from workcell import paths
from workcell.bus import DEFAULT_LCM_URL
from workcell.demo import PART_NAMES, Context, report, run, select


def main(argv=None):
    parser = argparse.ArgumentParser(prog="tools/workcell demo", description="Every capability of the stack, for real, "
                                     "in the emulator, one part per thesis chapter, ending with one table of figures.")
    parser.add_argument("--only", metavar="PART[,PART]", help=f"run only these parts ({', '.join(PART_NAMES)})")
    parser.add_argument("--quick", action="store_true", help="the fastest subset: each part at its smallest size")
    parser.add_argument("--lcm-url", default=os.environ.get("LCM_DEFAULT_URL") or DEFAULT_LCM_URL,
                        help="LCM URL (default: $LCM_DEFAULT_URL, else %(default)s)")
    parser.add_argument("--linger", type=float, default=0.0, metavar="S",
                        help="keep the first cell running S more seconds at the end, to watch it in lcm-spy")
    parser.add_argument("--logs", metavar="DIR", help="folder for the run's folder (default: logs/)")
    args = parser.parse_args(argv)
    try:
        parts = select(args.only, args.quick)
    except ValueError as e:
        parser.error(str(e))
    run_dir = Path(args.logs or paths.ROOT / "logs") / f"demo-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    run_dir.mkdir(parents=True, exist_ok=True)
    ctx = Context(args.lcm_url, run_dir, quick=args.quick, linger=args.linger)
    return report(run(parts, ctx), ctx)


if __name__ == "__main__":
    sys.exit(main())
