"""`tools/workcell teleop --keys`: jog the TCP from the terminal on the TELEOP_TARGET stream
(thesis section 3.4), recording waypoints into a program file (workcell.programming.teleop;
docs/programming.md).

    tools/workcell teleop --keys [--out PROGRAM] [--step MM] [--rot-step DEG] [--rate HZ]
                          [--lcm-url URL] [--key-file FILE]

Needs a running cell (rt_controller with the emulator or the robot, e.g. `tools/workcell launch
launch/cell_realtime.yaml`). The terminal is put in cbreak mode (keys one by one, no echo; Ctrl-C
still a signal) and restored however the command ends. Exit codes: 0 done, 1 the cell failed or
the program could not be written, 2 a usage error (not a terminal, a bad option).
"""
from __future__ import annotations

import argparse
import contextlib
import math
import os
import select
import sys
import termios
import tty

from workcell.cli import positive_number


def build_parser():
    parser = argparse.ArgumentParser(prog="tools/workcell teleop",
                                     description="Teleoperate the TCP on TELEOP_TARGET from the keyboard; "
                                                 "record waypoints into a program file.")
    parser.add_argument("--keys", action="store_true", required=True,
                        help="the keyboard jog (the only input device of this command for now)")
    parser.add_argument("--out", metavar="PROGRAM", help="write the recorded waypoints here on quit (YAML program)")
    parser.add_argument("--name", default=None, help="the program's name (default: the file's stem)")
    parser.add_argument("--step", type=positive_number, default=5.0, metavar="MM",
                        help="translation per key press, mm (default 5; +/- halve or double it)")
    parser.add_argument("--rot-step", type=positive_number, default=2.0, metavar="DEG",
                        help="rotation per key press, degrees (default 2)")
    parser.add_argument("--rate", type=positive_number, default=50.0, metavar="HZ",
                        help="targets per second (default 50; the controller stops a stream silent for 0.1 s)")
    parser.add_argument("--lcm-url", metavar="URL", help="the cell's LCM URL (default $LCM_DEFAULT_URL)")
    parser.add_argument("--key-file", metavar="FILE", help="the cell's command key (rt_controller --command-key)")
    return parser


@contextlib.contextmanager
def cbreak(stream):
    """The terminal in cbreak mode (no line buffering, no echo) for the block; restored on any exit."""
    fd = stream.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def key_reader(stream):
    fd = stream.fileno()

    def read(timeout):
        ready, _, _ = select.select([fd], [], [], timeout)
        if not ready:
            return ""
        data = os.read(fd, 64)
        if not data:                       # end of input: as a quit key
            return "q"
        return data.decode("utf-8", errors="replace")
    return read


def main(argv=None):
    args = build_parser().parse_args(argv)
    if not sys.stdin.isatty():
        print("tools/workcell teleop --keys: standard input is not a terminal (the jog reads keys one by one)",
              file=sys.stderr)
        return 2
    if args.out:
        out_dir = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(out_dir):
            print(f"tools/workcell teleop: --out {args.out}: the folder {out_dir} does not exist", file=sys.stderr)
            return 2
    from workcell.cell.clients import CellError, ControllerClient
    from workcell.cell.stream import TargetStream
    from workcell.node import Node, NodeError
    from workcell.programming import teleop

    try:
        node = Node("teleop", args.lcm_url, follow_sim_clock=False)
    except NodeError as error:
        print(f"tools/workcell teleop: {error}", file=sys.stderr)
        return 1
    shown = {"width": 0}

    def show(line):
        columns = os.get_terminal_size(sys.stdout.fileno()).columns if sys.stdout.isatty() else 0
        width = columns - 1 if columns >= 40 else 200      # a terminal that says no size: do not cut
        line = line[:width]
        sys.stdout.write("\r" + line + " " * max(0, shown["width"] - len(line)))
        sys.stdout.flush()
        shown["width"] = len(line)

    def recorded(w):
        sys.stdout.write("\r\n" + f"{w.name}: joints [{', '.join(f'{q:+.4f}' for q in w.joints)}] rad"
                         + ("" if w.settled else " (recorded while the arm still moved)") + "\n")
        shown["width"] = 0

    code, recorder = 0, None
    with node:
        try:
            controller = ControllerClient(node, key_file=args.key_file)
            stream = TargetStream(node, controller)
            recorder = teleop.WaypointRecorder(node, controller, on_record=recorded)
            print("waiting for CONTROLLER_STATUS ...", flush=True)
            controller.wait_ready(settle=0.0)
            state = teleop.JogState(controller.tcp(), step=args.step * 1e-3, rot_step=math.radians(args.rot_step))
            with cbreak(sys.stdin):
                # The help once keys are read one by one: what is typed after it is not echoed
                # or held back for a line.
                print(teleop.KEY_HELP, flush=True)
                teleop.run_keyboard(node, controller, stream, recorder, key_reader(sys.stdin), show,
                                    state=state, rate=args.rate)
            print()
        except CellError as error:
            print(f"\ntools/workcell teleop: {error}", file=sys.stderr)
            code = 1
        if args.out:
            waypoints = recorder.waypoints if recorder is not None else []
            if not waypoints:
                print(f"no waypoints recorded: {args.out} not written")
            else:
                from workcell.programming import program
                name = args.name or os.path.splitext(os.path.basename(args.out))[0]
                try:
                    prog = teleop.teleop_program(waypoints, name=name)
                    program.save(prog, args.out)
                except (program.ProgramError, OSError) as error:
                    print(f"tools/workcell teleop: the program was not written: {error}", file=sys.stderr)
                    return 1
                print(f"{len(waypoints)} waypoints written to {args.out} (tools/workcell program run {args.out})")
    return code


if __name__ == "__main__":
    sys.exit(main())
