"""`tools/workcell view`: the cell in a browser — live on the bus, or played back from a log
(workcell.view; docs/view.md).

    tools/workcell view [--port P] [--host H] [--no-drive] [--key-file FILE] [--lcm-url URL]
    tools/workcell view LOG [--port P] [--host H]
    tools/workcell view LOG --screenshot FILE [--at T] [--size WxH] [--look-from X,Y,Z] [--look-at X,Y,Z]

Live, the view is a node like any other: it draws what the bus says and, unless --no-drive, sends
the operator's gizmo, buttons and sliders through the same channels and checks as every client.
It serves on 127.0.0.1 (open http://127.0.0.1:PORT); from another machine use an SSH tunnel
(`ssh -L 8080:127.0.0.1:8080 cell-host`). --host serves wider, with a warning: LCM has no
authentication and the page can command the robot.

Exit codes: 0 done (Ctrl-C), 1 the view failed (the log unreadable, the port taken, no
chromium for a screenshot), 2 a usage error.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from workcell.cli import built_robot, nonnegative_number

DEFAULT_PORT = 8080
LOOPBACK = "127.0.0.1"


def _size(text):
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels like 1280x800, not {text!r}") from None
    if not (64 <= width <= 8192 and 64 <= height <= 8192):
        raise argparse.ArgumentTypeError(f"a size between 64x64 and 8192x8192 pixels, not {text!r}")
    return width, height


def _point(text):
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected a point X,Y,Z in metres like 1.7,-1.5,1.25, not {text!r}")
    return tuple(values)


def _robots(text):
    from workcell.view.state import robot_names
    names = [name.strip() for name in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"robots by name, comma-separated like left,right, not {text!r}")
    try:
        return robot_names(names)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"robots by name, comma-separated like left,right: {error}") from None


def _port(text):
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, not {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0..65535 (0: any free one), not {text!r}")
    return port


def build_parser():
    parser = argparse.ArgumentParser(prog="tools/workcell view",
                                     description="See and drive the cell in a browser: live on the bus, or a log "
                                                 "played back (time slider, play, speed, events).")
    parser.add_argument("log", nargs="?", metavar="LOG", help="an lcm-logger file to play back (default: live)")
    parser.add_argument("--port", type=_port, default=DEFAULT_PORT, help=f"HTTP port (default {DEFAULT_PORT})")
    parser.add_argument("--host", default=LOOPBACK,
                        help="address to serve on (default 127.0.0.1, this machine only; anything wider lets "
                             "whoever reaches it command the robot)")
    parser.add_argument("--no-drive", action="store_true", help="live: show only, no gizmo, buttons or sliders")
    parser.add_argument("--camera", metavar="NAME", default=None,
                        help="the camera whose cloud, skeleton and frustum are shown: the prefix of its channels "
                             "(default KINECT live; in a log, KINECT if logged, else the first camera logged)")
    parser.add_argument("--robots", type=_robots, metavar="NAME,...", default=None,
                        help="show these robots of a cell of several arms (their channels' prefixes: left is "
                             "LEFT_CONTROLLER_STATUS, ...) and no other; default: every robot on the bus or in the log")
    parser.add_argument("--key-file", metavar="FILE", help="the cell's command key (rt_controller --command-key)")
    parser.add_argument("--lcm-url", metavar="URL", help="the cell's LCM URL (default $LCM_DEFAULT_URL)")
    parser.add_argument("--program-dir", metavar="DIR", default=None,
                        help="where replayed programs are written (default logs/programs)")
    parser.add_argument("--screenshot", metavar="FILE", help="with LOG: render one frame headless into this PNG and exit")
    parser.add_argument("--at", type=nonnegative_number, default=0.0, metavar="T",
                        help="with --screenshot: the time in the log, s from its start (default 0)")
    parser.add_argument("--size", type=_size, default=(1280, 800), metavar="WxH",
                        help="with --screenshot: the image size in pixels (default 1280x800)")
    parser.add_argument("--look-from", type=_point, metavar="X,Y,Z",
                        help="with --screenshot: the viewpoint in base_link, m (default front right, above the table)")
    parser.add_argument("--look-at", type=_point, metavar="X,Y,Z",
                        help="with --screenshot: the point looked at, base_link, m (default the robot's reach)")
    return parser


def _warn_if_wide(host):
    if host not in (LOOPBACK, "localhost", "::1"):
        print(f"warning: serving the view on {host}: LCM has no authentication and this page can command the "
              "robot; anyone who reaches the port can. Prefer 127.0.0.1 and an SSH tunnel "
              "(ssh -L PORT:127.0.0.1:PORT this-host).", file=sys.stderr)


def _server(host, port):
    import viser
    try:
        return viser.ViserServer(host=host, port=port, verbose=False)
    except OSError as error:
        raise SystemExit(f"tools/workcell view: cannot serve on {host}:{port}: {error.strerror or error}")


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.screenshot and not args.log:
        parser.error("--screenshot renders a frame of a log: give the LOG")
    if args.log and not os.path.isfile(args.log):
        what = "a folder, not an lcm-logger file" if os.path.isdir(args.log) else "no such file"
        print(f"tools/workcell view: {args.log}: {what}", file=sys.stderr)
        return 1
    if args.log and os.path.getsize(args.log) == 0:
        print(f"tools/workcell view: {args.log}: the log is empty (no events to play)", file=sys.stderr)
        return 1
    robot = built_robot("tools/workcell view")
    if robot is None:
        return 1
    if args.screenshot:
        return _screenshot(args, robot)
    _warn_if_wide(args.host)
    if args.log:
        return _playback(args, robot)
    return _live(args, robot)


def _screenshot(args, robot):
    from workcell.logfile import LogError
    from workcell.view.browser import BrowserError
    from workcell.view.playback import render_log_frame
    try:
        camera = None
        if args.look_from or args.look_at:
            from workcell.view.playback import DEFAULT_CAMERA
            camera = (args.look_from or DEFAULT_CAMERA[0], args.look_at or DEFAULT_CAMERA[1])
        render_log_frame(args.log, args.screenshot, args.at, size=args.size, camera=camera, robots=args.robots)
    except (LogError, BrowserError, OSError, ValueError) as error:
        print(f"tools/workcell view: {error}", file=sys.stderr)
        return 1
    print(f"wrote {args.screenshot} ({args.log} at {args.at:g} s)")
    return 0


def _playback(args, robot):
    import time

    from workcell.logfile import LogError
    from workcell.view.playback import Playback
    from workcell.view.scene import SceneView
    server = _server(args.host, args.port)
    try:
        options = {"camera": args.camera} if args.camera else {}
        if args.robots:
            options["robots"] = args.robots
        playback = Playback(server, SceneView(server, robot), args.log, robot, state_options=options)
    except LogError as error:
        server.stop()
        print(f"tools/workcell view: {error}", file=sys.stderr)
        return 1
    print(f"playing back {args.log}: open http://{_shown_host(args.host)}:{server.get_port()}  (Ctrl-C ends)",
          flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        playback.close()
        server.stop()
    return 0


def _live(args, robot):
    from workcell import paths
    from workcell.bus import default_url, with_receive_buffer
    from workcell.cell.clients import CellError
    from workcell.node import Node, NodeError
    from workcell.view.live import RECEIVE_BUFFER, LiveView
    from workcell.view.state import DEFAULT_CAMERA_NAME

    url = args.lcm_url or default_url()
    try:
        # The wall clock: the view draws and streams at wall rates; following SIM_CLOCK would
        # cost it a thousand messages a second for nothing it shows.
        node = Node("view", with_receive_buffer(url, RECEIVE_BUFFER), follow_sim_clock=False)
    except NodeError as error:
        print(f"tools/workcell view: {error}", file=sys.stderr)
        return 1
    server = _server(args.host, args.port)
    code = 0
    with node:
        try:
            with LiveView(node, server, robot, key_file=args.key_file, controller_url=url,
                          camera=args.camera or DEFAULT_CAMERA_NAME, robots=args.robots) as live:
                if not args.no_drive:
                    from workcell.view.drive import DrivePanel
                    program_dir = Path(args.program_dir) if args.program_dir else paths.ROOT / "logs" / "programs"
                    DrivePanel(live, key_file=args.key_file, program_dir=program_dir)
                print(f"view of {url}: open http://{_shown_host(args.host)}:{server.get_port()}  (Ctrl-C ends)",
                      flush=True)
                live.run()
        except CellError as error:
            print(f"tools/workcell view: {error}", file=sys.stderr)
            code = 1
        finally:
            server.stop()
    return code


def _shown_host(host):
    return LOOPBACK if host in ("0.0.0.0", "::") else host


if __name__ == "__main__":
    sys.exit(main())
