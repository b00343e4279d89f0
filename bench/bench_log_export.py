"""bench_log_export: the MCAP export's figures of issue 20 (bench/README.md, "Log export"),
measured in this run on one core (the export is one Python thread; zstd runs in it).

The log: a synthetic lcm-logger file of the cell written into a temporary folder, `--seconds`
long (default 600): a types event first (as `tools/workcell log` writes), DSA_STATUS,
DSA_COMMAND, SIM_CLOCK and FT_WRENCH at 1 kHz, CONTROLLER_STATUS (the arm on sines) and
GRIPPER_STATUS at 100 Hz, a Kinect cloud on KINECT_POINTS at 30 Hz (`--cloud-points`, default
20,000: a depth image's grid of a table and two boxes, every frame with its own depth noise
quantised to 1 mm, so that zstd sees what a camera gives and not one cloud repeated), OBSTACLES
at 10 Hz, FRAMES and NODE_STATUS at 1 Hz, a PLAN_RESULT every 30 s.

Rows, each over the same log (its pages cached by the pass before):
  read       reference: lcm.EventLog (LCM's C reader) reading every event
  copy       reference: the `mcap` Writer (zstd chunks, index) copying every event's bytes to one
             channel per LCM channel, without schemas, types or anything else of ours
  raw        export_mcap(..., viewable=False): the raw layer only
  raw+view   export_mcap(...): both layers (the viewable one decimated: VIEW_RATES_HZ)
  import     import_mcap of the raw+view file, compared byte for byte with the log

Goals (issue 20): export >= 50 MB/s of input, the file <= the log's size, the round trip
byte-identical. Nothing is asserted.

    tools/workcell bench log-export [--seconds S] [--cloud-points N] [--quick] [--keep DIR]
"""
from __future__ import annotations

import argparse
import filecmp
import math
import os
import struct
import sys
import tempfile
import time
from pathlib import Path

import lcm
import numpy as np

from tables import print_table

from workcell import _core, lcmtypes, logtypes

GOAL_MB_S = 50.0
HOME = np.array([0.0, 0.0, 0.0, 0.0, -1.5708, 0.0])
T0 = 1_800_000_000_000_000


def _template(msg):
    """Encoded bytes whose utime and seq (the 16 bytes after the fingerprint) are patched per event."""
    return bytearray(msg.encode())


def _stamp(template, utime, seq):
    struct.pack_into(">qq", template, 8, utime, seq)
    return bytes(template)


class _Kinect:
    """A depth camera's cloud of a table with two boxes: a w x h grid of pixels, every frame with
    its own noise (1 mm steps, as a Kinect's depth), colours from a fixed texture."""

    def __init__(self, points, rng):
        self.rng = rng
        w = int(round(math.sqrt(points * 4 / 3)))
        h = max(1, points // w)
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        f = 0.9 * w
        depth = np.full((h, w), 1.4)
        depth[h // 4:h // 2, w // 5:w // 2] = 1.25         # a box
        depth[h // 2:3 * h // 4, w // 2:4 * w // 5] = 1.15  # another
        depth += 0.1 * v / h                                 # the table slopes away
        self.depth, self.u, self.v, self.f = depth.ravel(), (u.ravel() - w / 2), (v.ravel() - h / 2), f
        self.rgb = np.stack([(u * 7) % 256, (v * 5) % 256, ((u + v) * 3) % 256], -1).reshape(-1, 3).astype(np.uint8)
        msg = lcmtypes.point_cloud_t()
        msg.frame = "kinect_rgb_optical"
        head = bytearray(msg.encode())
        self.head = head[:len(head) - 8]                     # up to num_points
        self.n = len(self.depth)

    def message(self, utime, seq):
        z = np.round((self.depth + self.rng.normal(0.0, 0.002, self.n)) * 1000.0) / 1000.0
        xyz = np.stack([self.u * z / self.f, self.v * z / self.f, z], -1).astype(">f4")
        struct.pack_into(">qq", self.head, 8, utime, seq)
        return b"".join((self.head, struct.pack(">i", self.n), xyz.tobytes(), struct.pack(">i", self.n),
                         self.rgb.tobytes()))


def _status(robot, t, seq):
    msg = lcmtypes.controller_status_t()
    msg.utime, msg.seq, msg.mode, msg.state = int(T0 + t * 1e6), seq, 1, 1
    q = HOME + 0.4 * np.sin(2 * math.pi * t / 20.0 + np.arange(6))
    msg.num_joints = 6
    msg.joint_position = msg.joint_reference = q.tolist()
    msg.joint_velocity = (0.4 * 2 * math.pi / 20.0 * np.cos(2 * math.pi * t / 20.0 + np.arange(6))).tolist()
    msg.joint_torque = [0.0] * 6
    msg.tcp_pose.position = robot.frame_pose(q, "tcp")[:3, 3].tolist()
    msg.tcp_pose.orientation = [1.0, 0.0, 0.0, 0.0]
    msg.clearance, msg.cycle_time_mean_us, msg.cycle_time_p99_us = 0.2, 12.0, 30.0
    return msg


def write_log(path, seconds, cloud_points, seed=1):
    """The synthetic cell log (module docstring); returns its number of events."""
    rng = np.random.default_rng(seed)
    robot = _core.Robot()
    used = ["dsa_status_t", "dsa_command_t", "sim_clock_t", "wrench_t", "controller_status_t", "gripper_status_t",
            "point_cloud_t", "obstacle_list_t", "frame_list_t", "node_status_t", "plan_result_t"]
    by_name = {t.name: t for t in logtypes.build_types().values()}
    described = []
    for short in used:
        for t in logtypes.closure(by_name, f"workcell.{short}"):
            if t not in described:
                described.append(t)
    dsa, dsa_cmd, clock = (_template(lcmtypes.TYPES[n]()) for n in ("dsa_status_t", "dsa_command_t", "sim_clock_t"))
    wrench = lcmtypes.wrench_t()
    wrench.frame, wrench.force, wrench.torque = "ft_sensor", [0.1, -0.2, -5.6], [0.01, 0.0, 0.02]
    wrench = _template(wrench)
    gripper = lcmtypes.gripper_status_t()
    gripper.width, gripper.homed = 0.04, True
    gripper = _template(gripper)
    obstacles = lcmtypes.obstacle_list_t()
    obstacles.frame = "base_link"
    for k in range(3):
        o = lcmtypes.obstacle_t()
        o.id, o.shape, o.radius, o.half_length = "obstacle_%d" % k, o.SHAPE_CYLINDER, 0.035, 0.3
        o.pose.position, o.pose.orientation = [0.45, -0.2 + 0.2 * k, 0.3], [1.0, 0.0, 0.0, 0.0]
        obstacles.obstacles.append(o)
    obstacles.num_obstacles = 3
    obstacles = _template(obstacles)
    frames = lcmtypes.frame_list_t()
    camera = lcmtypes.frame_transform_t()
    camera.parent, camera.child = "base_link", "kinect_rgb_optical"
    camera.pose.position, camera.pose.orientation = [0.5, 0.0, 1.5], [0.0, 1.0, 0.0, 0.0]
    frames.frames, frames.num_frames = [camera], 1
    frames = _template(frames)
    node = lcmtypes.node_status_t()
    node.name, node.state = "planner", node.STATE_RUNNING
    node = _template(node)
    kinect = _Kinect(cloud_points, rng)

    log = lcm.EventLog(os.fspath(path), "w", overwrite=True)
    write = log.write_event
    write(T0, logtypes.TYPES_CHANNEL, logtypes.encode_types_event(described))
    events = 1
    for ms in range(int(seconds * 1000)):
        t, utime = ms / 1000.0, T0 + ms * 1000
        write(utime, "DSA_STATUS", _stamp(dsa, utime, ms))
        write(utime + 60, "DSA_COMMAND", _stamp(dsa_cmd, utime, ms))
        write(utime + 80, "SIM_CLOCK", _stamp(clock, utime, ms))
        write(utime + 100, "FT_WRENCH", _stamp(wrench, utime, ms))
        events += 4
        if ms % 10 == 0:
            write(utime + 150, "CONTROLLER_STATUS", _status(robot, t, ms).encode())
            write(utime + 170, "GRIPPER_STATUS", _stamp(gripper, utime, ms // 10))
            events += 2
        if ms % 33 == 0:
            write(utime + 400, "KINECT_POINTS", kinect.message(utime, ms // 33))
            events += 1
        if ms % 100 == 0:
            write(utime + 200, "OBSTACLES", _stamp(obstacles, utime, ms // 100))
            events += 1
        if ms % 1000 == 0:
            write(utime + 300, "FRAMES", _stamp(frames, utime, ms // 1000))
            write(utime + 310, "NODE_STATUS", _stamp(node, utime, ms // 1000))
            events += 2
        if ms % 30000 == 100:
            result = lcmtypes.plan_result_t()
            result.utime, result.seq, result.request_seq = utime, ms // 30000, ms // 30000
            traj = result.trajectory
            traj.num_joints, traj.num_knots = 6, 20
            traj.joint_names = ["joint_%d" % (j + 1) for j in range(6)]
            traj.time_from_start = [0.1 * k for k in range(20)]
            traj.positions = [(HOME + 0.02 * k).tolist() for k in range(20)]
            traj.velocities = traj.accelerations = [[0.0] * 6 for _ in range(20)]
            write(utime + 500, "PLAN_RESULT", result.encode())
            events += 1
    log.close()
    return events


# ---- rows -----------------------------------------------------------------------------------------

def _timed(function):
    started, cpu = time.perf_counter(), time.process_time()
    result = function()
    return result, time.perf_counter() - started, time.process_time() - cpu


def reference_read(log):
    def run():
        n = 0
        for _ in lcm.EventLog(os.fspath(log), "r"):
            n += 1
        return n
    return _timed(run)


def reference_copy(log, out):
    """The mcap Writer alone: every event's bytes to one channel per LCM channel, no schema."""
    from mcap.writer import CompressionType, Writer

    def run():
        with open(out, "wb") as stream:
            writer = Writer(stream, chunk_size=4 << 20, compression=CompressionType.ZSTD)
            writer.start()
            channels = {}
            for event in lcm.EventLog(os.fspath(log), "r"):
                cid = channels.get(event.channel)
                if cid is None:
                    cid = channels[event.channel] = writer.register_channel(event.channel, "lcm", 0)
                writer.add_message(cid, event.timestamp * 1000, event.data, event.timestamp * 1000, event.eventnum)
            writer.finish()
    return _timed(run)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="tools/workcell bench log-export", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=600.0, help="the synthetic log's length (default 600)")
    parser.add_argument("--cloud-points", type=int, default=20_000, help="points per KINECT_POINTS (default 20000)")
    parser.add_argument("--quick", action="store_true", help="a 20 s log (a check that the bench runs)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--keep", metavar="DIR", help="write the files here (the log is reused if it is there) "
                                                      "instead of a temporary folder")
    args = parser.parse_args(argv)
    if args.quick:
        args.seconds = min(args.seconds, 20.0)
    from workcell.logexport.mcap import export_mcap, import_mcap

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep) if args.keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        log = folder / ("cell-%gs.lcm" % args.seconds)
        if not log.exists():
            print("writing a %g s synthetic log (%d-point clouds) into %s ..."
                  % (args.seconds, args.cloud_points, folder),
                  file=sys.stderr, flush=True)
            started = time.perf_counter()
            events = write_log(log, args.seconds, args.cloud_points, args.seed)
            print("  %d events, %.2f GB, in %.0f s" % (events, log.stat().st_size / 1e9, time.perf_counter() - started),
                  file=sys.stderr)
        size = log.stat().st_size
        mb = size / 1e6
        lines = [("row", "input MB", "seconds", "CPU s", "MB/s", "MB/CPU s", "output / log", "goal", "detail")]

        def row(name, seconds, cpu, out=None, goal="", detail=""):
            ratio = "%.3f" % (out.stat().st_size / size) if out is not None else ""
            lines.append((name, "%.0f" % mb, "%.1f" % seconds, "%.1f" % cpu, "%.0f" % (mb / seconds),
                          "%.0f" % (mb / max(cpu, 1e-9)), ratio, goal, detail))

        def met(seconds, cpu, out):
            """The goal on one core: by the wall clock, or by CPU time where other work shares the
            machine (the pass is one thread: its CPU time is what one core of its own would take)."""
            fast = mb / seconds >= GOAL_MB_S or mb / max(cpu, 1e-9) >= GOAL_MB_S
            return ">= %g MB/s, <= 1: %s" % (GOAL_MB_S, "met" if fast and out.stat().st_size <= size else "NOT met")

        print("read (lcm.EventLog) ...", file=sys.stderr, flush=True)
        n, seconds, cpu = reference_read(log)
        row("reference: lcm.EventLog reads every event", seconds, cpu, detail="%d events" % n)
        print("copy (mcap Writer) ...", file=sys.stderr, flush=True)
        copy = folder / "copy.mcap"
        _, seconds, cpu = reference_copy(log, copy)
        row("reference: mcap Writer copies the bytes", seconds, cpu, copy,
            detail="zstd level 3 (its default), 4 MiB chunks, no schemas")
        copy.unlink()
        print("raw ...", file=sys.stderr, flush=True)
        raw = folder / "raw.mcap"
        _, seconds, cpu = _timed(lambda: export_mcap(log, raw, viewable=False))
        row("export_mcap, raw layer", seconds, cpu, raw, met(seconds, cpu, raw))
        raw.unlink()
        print("raw+view ...", file=sys.stderr, flush=True)
        both = folder / "both.mcap"
        summary, seconds, cpu = _timed(lambda: export_mcap(log, both))
        view_line = next((line.strip() for line in summary.splitlines() if "viewable layer" in line), "")
        row("export_mcap, raw + viewable layers", seconds, cpu, both, met(seconds, cpu, both),
            view_line.split(" (")[0])
        print("import ...", file=sys.stderr, flush=True)
        back = folder / "back.lcm"
        if back.exists():
            back.unlink()
        _, seconds, cpu = _timed(lambda: import_mcap(both, back))
        same = filecmp.cmp(log, back, shallow=False)
        row("import_mcap (round trip)", seconds, cpu, back, "byte-identical: %s" % ("yes" if same else "NO"),
            "compared with filecmp")
        back.unlink()
        both.unlink()
    print_table(lines)
    print("\nload average at the end (1, 5, 15 min): %.1f %.1f %.1f on %d cores"
          % (os.getloadavg() + (os.cpu_count(),)))
    print("\ncommand: tools/workcell bench log-export --seconds %g --cloud-points %d --seed %d"
          % (args.seconds, args.cloud_points, args.seed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
