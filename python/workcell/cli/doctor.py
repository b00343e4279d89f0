"""`tools/workcell doctor`: check this host's set-up and what LCM needs on it (workcell.doctor).

    python -m workcell.cli.doctor [--lcm-url URL] [--interface IF]

One line per check, OK / WARN / FAIL, and under each WARN or FAIL the command that fixes it. The
exit code is 1 when a check FAILs, else 0 (warnings do not fail); 2 for a URL that does not parse.
"""
import argparse
import os
import shlex
import sys

from workcell.bus import DEFAULT_LCM_URL, default_url, parse_lcm_url
from workcell.doctor import FAIL, format_report, run_checks, setup_checks


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="workcell doctor", description="Check what LCM needs on this host (multicast route, receive "
        "buffers, URL, a publish/receive self-test) and print how to fix what is wrong. Exit code 1 when "
        "a check fails.")
    parser.add_argument("--lcm-url", metavar="URL", default=None,
                        help=f"the URL to check (default: $LCM_DEFAULT_URL, else {DEFAULT_LCM_URL})")
    parser.add_argument("--interface", metavar="IF", default=None,
                        help="the interface that should carry LCM to other machines (e.g. eth0)")
    args = parser.parse_args(argv)
    url_text = args.lcm_url or default_url()
    try:
        url = parse_lcm_url(url_text)
    except ValueError as error:
        print(f"workcell doctor: {error}", file=sys.stderr)
        return 2
    print(f"workcell doctor: LCM on {os.uname().nodename}, URL {shlex.quote(url.text)}\n")
    checks = setup_checks() + run_checks(url, args.interface)
    print(format_report(checks))
    return 1 if any(c.status == FAIL for c in checks) else 0


if __name__ == "__main__":
    sys.exit(main())
