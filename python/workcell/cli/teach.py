"""`tools/workcell teach record`: kinesthetic teaching (thesis section 3.3) into a program file
(workcell.programming.teach; docs/programming.md).

    tools/workcell teach record --script FILE --out PROGRAM [--workdir DIR] [--reproduce] [--json]
    tools/workcell teach record --out PROGRAM [--lcm-url URL] [--key-file FILE] [--no-lead]

With --script the command starts a lockstep cell of its own (the script's scene, the payload
identified first), the scripted operator leads the arm on OPERATOR_WRENCH, and the program is
written when the script ends; --reproduce then runs it in the same cell and prints the deviation.

Without --script it records from a running cell (e.g. `tools/workcell launch
launch/cell_realtime.yaml`): it puts rt_controller in lead-through (not with --no-lead: another
tool did), records while the operator leads the arm, and stores a waypoint on Enter (type a name
first to name it), on a gripper toggle, or on the teleop trigger. Ctrl-C ends the recording; the
program and the raw recording (PROGRAM.recording.csv) are written however it ends — Ctrl-C, a
failure of the cell — and the controller is put back to hold.

Both print the samples, the key points and the reduction. Exit codes: 0 written, 1 the cell
failed or nothing could be written, 2 a usage error (a bad option, script or output folder).
"""
from __future__ import annotations

import argparse
import json
import math
import select
import sys
from pathlib import Path

from workcell.cli import positive_number

WHO = "tools/workcell teach"


def build_parser():
    parser = argparse.ArgumentParser(prog=WHO, description="Kinesthetic teaching: record a lead-through path "
                                                           "into a program file.")
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("record", help="record a lead-through path into a program file")
    r.add_argument("--out", required=True, metavar="PROGRAM", help="the program file to write (YAML)")
    r.add_argument("--script", metavar="FILE",
                   help="an operator script: start a lockstep cell and let the scripted operator lead the arm")
    r.add_argument("--name", help="the program's name (default: the file's stem)")
    r.add_argument("--speed", type=positive_number, default=0.1, metavar="M_S",
                   help="the taught path's reproduction speed, m/s (default 0.1)")
    r.add_argument("--blend", type=float, default=0.004, metavar="M",
                   help="corner blend of the taught path, m (default 0.004; 0 = stop at every key point)")
    r.add_argument("--position-tolerance", type=positive_number, default=2.0, metavar="MM",
                   help="key points: the lines stay within this of the recorded path, mm (default 2)")
    r.add_argument("--angle-tolerance", type=positive_number, default=1.0, metavar="DEG",
                   help="key points: and within this of its orientation, degrees (default 1)")
    r.add_argument("--dwell", type=positive_number, default=0.3, metavar="S",
                   help="a pause at least this long is a key point, s (default 0.3)")
    r.add_argument("--workdir", metavar="DIR", help="with --script: the cell's files (default: beside --out)")
    r.add_argument("--reproduce", action="store_true",
                   help="with --script: run the program in the same cell and print its deviation from the recording")
    r.add_argument("--json", action="store_true", help="the last line is one JSON object with the figures")
    r.add_argument("--lcm-url", metavar="URL", help="live: the cell's LCM URL (default $LCM_DEFAULT_URL)")
    r.add_argument("--key-file", metavar="FILE", help="live: the cell's command key (rt_controller --command-key)")
    r.add_argument("--no-lead", action="store_true",
                   help="live: do not command lead-through (another tool did); record while the controller leads")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if not out.parent.is_dir():
        print(f"{WHO}: --out {args.out}: the folder {out.parent} does not exist", file=sys.stderr)
        return 2
    if out.is_dir():
        print(f"{WHO}: --out {args.out}: is a folder, not a file", file=sys.stderr)
        return 2
    if not (0.0 <= args.blend <= 0.2) or not math.isfinite(args.blend):
        print(f"{WHO}: --blend: expected metres in [0, 0.2], not {args.blend}", file=sys.stderr)
        return 2
    from workcell.programming import keypoints
    tolerances = keypoints.Tolerances(position=args.position_tolerance * 1e-3,
                                      angle=math.radians(args.angle_tolerance), dwell_time=args.dwell)
    if args.script:
        return scripted(args, out, tolerances)
    if args.reproduce:
        print(f"{WHO}: --reproduce needs --script (live, run `tools/workcell program run {args.out}`)", file=sys.stderr)
        return 2
    return live(args, out, tolerances)


def _figures(summary):
    keep = ("samples", "key_points", "reduction", "max_deviation_m", "max_deviation_programmed_m",
            "program", "recording", "waypoints", "steps", "recording_s", "reproduction_s")
    return {k: summary[k] for k in keep if k in summary}


def scripted(args, out, tolerances):
    from workcell.programming import teach
    try:
        teach.load_script(args.script)
    except teach.TeachError as error:
        print(f"{WHO}: {error}", file=sys.stderr)
        return 2
    workdir = Path(args.workdir) if args.workdir else out.parent / (out.stem + ".teach")
    try:
        summary = teach.record_script(args.script, out, workdir, tolerances=tolerances, speed=args.speed,
                                      blend=args.blend, reproduce=args.reproduce)
    except teach.TeachError as error:
        print(f"{WHO}: {error}", file=sys.stderr)
        return 1
    except OSError as error:
        print(f"{WHO}: cannot write {out}: {error.strerror or error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{WHO}: interrupted; what was recorded is in {out} (if anything was)", file=sys.stderr)
        return 1
    print(f"samples {summary['samples']} -> key points {summary['key_points']}: {summary['reduction']:.1f}x fewer")
    if "max_deviation_m" in summary:
        print(f"reproduced path: max deviation from the recorded one {summary['max_deviation_m'] * 1e3:.2f} mm")
    print(f"program: {out} (recording {summary['recording']})")
    if args.json:
        print(json.dumps(_figures(summary)))
    return 0


def live(args, out, tolerances):
    from workcell.cell.clients import CMD, CellError, ControllerClient, controller_command
    from workcell.node import Node, NodeError
    from workcell.programming import program, teach

    try:
        node = Node("teach", args.lcm_url, follow_sim_clock=False)
    except NodeError as error:
        print(f"{WHO}: {error}", file=sys.stderr)
        return 1
    code, commanded = 0, False
    with node:
        recorder = teach.Recorder(node, tolerances, args.speed, args.blend, log=lambda text: print(text, flush=True))
        try:
            controller = ControllerClient(node, key_file=args.key_file)
            print("waiting for CONTROLLER_STATUS ...", flush=True)
            controller.wait_ready(settle=0.0)
            if not args.no_lead:
                ack = controller.command(CMD.MODE_LEAD_THROUGH)
                if not ack.taken:
                    raise CellError(f"rt_controller refused lead-through: {ack.rejection}")
                commanded = True
            print("recording: lead the arm by the handle; Enter stores a waypoint (type a name first to name it); "
                  "Ctrl-C ends", flush=True)
            stdin_open = sys.stdin is not None and not sys.stdin.closed

            def poll_keys():
                nonlocal stdin_open
                if not stdin_open:
                    return
                ready, _, _ = select.select([sys.stdin], [], [], 0)
                if ready:
                    line = sys.stdin.readline()
                    if not line:          # end of input: no more marks, the recording goes on
                        stdin_open = False
                        return
                    try:
                        recorder.mark(line.strip())
                    except program.ProgramError as error:
                        print(f"not stored: {error}", flush=True)

            node.every(0.05, poll_keys)
            last = [0]

            def progress():
                if recorder.samples - last[0] >= 500:
                    last[0] = recorder.samples
                    print(f"{recorder.samples} samples", flush=True)
            node.every(1.0, progress)
            node.spin()  # until Ctrl-C (the node's signal handler requests the stop)
        except CellError as error:
            print(f"{WHO}: {error}", file=sys.stderr)
            code = 1
        except KeyboardInterrupt:
            pass
        finally:
            recorder.close()
            if commanded:
                # Published without waiting for the answer: after Ctrl-C the node spins no more.
                try:
                    hold = controller_command(CMD.MODE_HOLD)
                    controller.prepare(hold)
                    node.publish("CONTROLLER_COMMAND", hold)
                    print("the controller is told to hold (lead-through ends)", flush=True)
                except (CellError, ValueError, OSError):
                    print(f"{WHO}: could not tell the controller to hold: it may still be in lead-through",
                          file=sys.stderr)
        try:
            if recorder.samples < 2:
                if recorder.samples:
                    teach.save_recording(recorder, teach.recording_path(out))
                print(f"{WHO}: nothing to teach: {recorder.samples} samples recorded in lead-through; "
                      f"{out} not written", file=sys.stderr)
                return 1
            summary = recorder.save(out, args.name)
        except (program.ProgramError, teach.TeachError, OSError, ValueError) as error:
            print(f"{WHO}: the program was not written: {error}", file=sys.stderr)
            return 1
    print(f"samples {summary['samples']} -> key points {summary['key_points']}: {summary['reduction']:.1f}x fewer")
    print(f"program: {out} (recording {summary['recording']}); run it: tools/workcell program run {out}")
    if args.json:
        print(json.dumps(_figures(summary)))
    return code


if __name__ == "__main__":
    sys.exit(main())
