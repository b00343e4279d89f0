"""workcell.perception.node: the obstacle detection process (thesis 7.4).

One place for wiring `ObstacleDetector` to the bus: KINECT_RGB and KINECT_DEPTH paired by exposure
time in, the complete inflated set of obstacles it sees on OBSTACLES (`obstacle_list_t`,
base_link, the images' utime) out, once per camera frame; what was seen whole is held while the
arm hides it (`ObstacleMemory`, --hold). The camera pose comes from FRAMES; the node waits for it
at start. An unusable frame is skipped with its reason, and the newest pair wins when frames
arrive faster than they are processed. Details: docs/perception.md.

    python -m workcell.perception.node --lcm-url URL
"""
import argparse
import logging
import math
import os
import sys
import time
from collections import Counter, OrderedDict

import numpy as np

from workcell import bus, frames
from workcell.node import Node, NodeError, add_node_arguments
from workcell.perception import camera as camera_model
from workcell.perception.obstacles import DetectorConfig, ObstacleDetector

IMAGE_RECEIVE_BUFFER = 4 * 1024 * 1024  # bytes asked for the image subscriptions' socket

DEFAULT_CAMERA = "KINECT"
OUTPUT_CHANNEL = "OBSTACLES"
# Unpaired frames kept per channel: a partner later than this many frames is not coming.
PAIRING_DEPTH = 4


class FramePairer:
    """Colour and depth messages of the same exposure (equal utime), the newest pair first.

    Transport-free: `add(kind, msg, arrival_s)` with kind "rgb" or "depth"; `pop_newest()`
    returns (rgb, depth, depth_arrival_s) of the newest complete pair and drops everything
    older, counting the older complete pairs in `superseded` and lone frames in `unpaired`.
    """

    def __init__(self, depth=PAIRING_DEPTH):
        self.depth = depth
        self._pending = {"rgb": OrderedDict(), "depth": OrderedDict()}
        self.superseded = 0
        self.unpaired = 0

    def add(self, kind, msg, arrival_s):
        frames = self._pending[kind]
        frames[msg.utime] = (msg, arrival_s)
        frames.move_to_end(msg.utime)
        while len(frames) > self.depth:
            frames.popitem(last=False)
            self.unpaired += 1

    def pop_newest(self):
        rgb, depth = self._pending["rgb"], self._pending["depth"]
        common = sorted(set(rgb) & set(depth))
        if not common:
            return None
        newest = common[-1]
        self.superseded += len(common) - 1
        pair = (rgb[newest][0], depth[newest][0], depth[newest][1])
        for frames in (rgb, depth):
            for utime in [u for u in frames if u <= newest]:
                if utime not in common:
                    self.unpaired += 1
                del frames[utime]
        return pair


class ObstacleMemory:
    """The obstacles of the cell stand still while the arm moves in front of them, so what was
    seen whole is kept through occlusions (transport-free):

    * a partial detection (an end or the top hidden) whose centre lies inside the footprint of
      the last complete detection of the same id is replaced by that complete one;
    * an id missing from a frame (hidden altogether, or rejected) stays for `hold_s` seconds of
      image time after it was last seen.

    `hold_s` = 0 keeps nothing: every list is exactly what its frame shows. Time going back (a
    new emulator) forgets everything.
    """

    def __init__(self, hold_s=2.0, slack_m=0.01):
        self.hold_us = int(round(hold_s * 1e6))
        self.slack_m = slack_m
        self._complete = {}   # id -> (Detection, utime last seen)
        self._last_utime = None
        self.held = 0         # obstacles published from memory, over all frames

    def update(self, utime, detections):
        """The detections to publish for the frame at `utime`: list of (Detection, held)."""
        if self.hold_us <= 0:
            return [(d, False) for d in detections]
        if self._last_utime is not None and utime < self._last_utime:
            self._complete.clear()
        self._last_utime = utime
        out = []
        for d in detections:
            known = self._complete.get(d.id)
            if not d.partial:
                self._complete[d.id] = (d, utime)
                out.append((d, False))
            elif known is not None and self._inside(known[0], d.centre):
                self._complete[d.id] = (known[0], utime)
                out.append((known[0], True))
            else:
                out.append((d, False))
        seen = {d.id for d in detections}
        for ident, (d, last) in list(self._complete.items()):
            if ident in seen:
                continue
            if utime - last <= self.hold_us:
                out.append((d, True))
            else:
                del self._complete[ident]
        self.held += sum(held for _, held in out)
        return out

    def _inside(self, known, point):
        offset = np.asarray(point[:2]) - known.centre[:2]
        if known.shape == "cylinder":
            return np.linalg.norm(offset) <= known.radius + self.slack_m
        c, s = math.cos(known.yaw), math.sin(known.yaw)
        local = np.array([c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1]])
        return bool(np.all(np.abs(local) <= 0.5 * known.size[:2] + self.slack_m))


class ObstaclePipeline:
    """Image messages in, an obstacle_list_t out. Transport-free; raises FrameError for a pair
    that cannot be used, with the reason."""

    def __init__(self, camera_pose, config=None, frame="base_link", hold_s=2.0):
        from workcell import obstacle_list_t, obstacle_t, pose_t  # the generated message types
        self._types = (obstacle_list_t, obstacle_t, pose_t)
        self.camera_pose = np.asarray(camera_pose, dtype=float)
        self.config = (config or DetectorConfig()).check()
        self.frame = frame
        self.memory = ObstacleMemory(hold_s)
        self.detector = None
        self.seq = 0

    def process(self, rgb_msg, depth_msg):
        """(obstacle_list_t, DetectionResult, [(Detection, held)]) of one registered pair."""
        intrinsics = self._intrinsics(rgb_msg, depth_msg)
        rgb = camera_model.decode_rgb(rgb_msg)
        depth = camera_model.decode_depth(depth_msg)
        if self.detector is None or not self.detector.camera.k.matches(intrinsics):
            model = camera_model.CameraModel(intrinsics, self.camera_pose)
            self.detector = ObstacleDetector(model, self.config)
        result = self.detector.detect(rgb, depth)
        published = self.memory.update(rgb_msg.utime, result.detections)
        return self.message(rgb_msg.utime, [d for d, _ in published]), result, published

    @staticmethod
    def _intrinsics(rgb_msg, depth_msg):
        try:
            rgb_k = camera_model.Intrinsics.from_message(rgb_msg)
        except camera_model.FrameError as error:
            raise camera_model.FrameError("colour image: %s" % error) from None
        try:
            depth_k = camera_model.Intrinsics.from_message(depth_msg)
        except camera_model.FrameError as error:
            raise camera_model.FrameError("depth image: %s" % error) from None
        if (rgb_k.width, rgb_k.height) != (depth_k.width, depth_k.height):
            raise camera_model.FrameError(
                "colour %dx%d and depth %dx%d differ in size (registered images needed)"
                % (rgb_k.width, rgb_k.height, depth_k.width, depth_k.height))
        if not rgb_k.matches(depth_k, tolerance_px=1e-3):
            raise camera_model.FrameError("colour and depth intrinsics differ (registered "
                                          "images needed)")
        return depth_k

    def message(self, utime, detections):
        obstacle_list_t, _, _ = self._types
        msg = obstacle_list_t()
        msg.utime = int(utime)
        msg.seq = self.seq
        self.seq += 1
        msg.frame = self.frame
        msg.obstacles = [self.obstacle(d) for d in detections]
        msg.num_obstacles = len(msg.obstacles)
        return msg

    def obstacle(self, detection):
        """The obstacle_t of a detection, inflated by config.inflation on every side."""
        _, obstacle_t, pose_t = self._types
        grow = self.config.inflation
        o = obstacle_t()
        o.utime = 0
        o.id = detection.id
        o.pose = pose_t()
        o.pose.utime = 0
        o.pose.position = [float(x) for x in detection.centre]
        o.pose.orientation = [math.cos(0.5 * detection.yaw), 0.0, 0.0, math.sin(0.5 * detection.yaw)]
        o.radius, o.half_length, o.half_extents = 0.0, 0.0, [0.0, 0.0, 0.0]
        if detection.shape == "box":
            o.shape = obstacle_t.SHAPE_BOX
            o.half_extents = [float(0.5 * s + grow) for s in detection.size]
        else:
            # Upright along base_link z; rt_controller and the planner take a cylinder as its
            # enclosing capsule.
            o.shape = obstacle_t.SHAPE_CYLINDER
            o.radius = float(detection.radius + grow)
            o.half_length = float(0.5 * detection.height + grow)
        return o


class LatencyRecord:
    """Wall-time latencies (s) of the published frames; percentiles on demand."""

    def __init__(self):
        self.samples = []

    def add(self, seconds):
        self.samples.append(seconds)

    def percentile(self, q):
        return float(np.percentile(self.samples, q)) if self.samples else float("nan")

    def summary(self, label):
        if not self.samples:
            return "%s: no frames" % label
        return "%s p50 %.1f ms, p99 %.1f ms, max %.1f ms over %d frames" % (
            label, 1e3 * self.percentile(50), 1e3 * self.percentile(99),
            1e3 * max(self.samples), len(self.samples))


class PerceptionNode:
    """The process: a workcell Node, the pairer and the pipeline."""

    def __init__(self, node, pipeline, camera=DEFAULT_CAMERA, output_channel=OUTPUT_CHANNEL,
                 print_detections=False, clock=time.monotonic):
        from workcell import depth_image_t, image_t
        self.node = node
        self.pipeline = pipeline
        self.output_channel = output_channel
        self.print_detections = print_detections
        self.clock = clock
        self.pairer = FramePairer()
        self.latency = LatencyRecord()   # wall: depth arrival -> published
        self.compute = LatencyRecord()   # CPU time of this thread for the same span: own cost
        self.skipped = Counter()
        self.published = 0
        self.rgb_channel, self.depth_channel = camera + "_RGB", camera + "_DEPTH"
        node.subscribe(self.rgb_channel, image_t, lambda m: self.pairer.add("rgb", m, self.clock()))
        node.subscribe(self.depth_channel, depth_image_t,
                       lambda m: self.pairer.add("depth", m, self.clock()))

    def run(self, duration_s=None):
        """Until a signal, node.request_stop() or `duration_s` of wall time."""
        deadline = None if duration_s is None else self.clock() + duration_s
        while not self.node.stop_requested:
            if deadline is not None and self.clock() >= deadline:
                break
            self.node.spin_once(0.05)
            self.process_pending()

    def process_pending(self):
        pair = self.pairer.pop_newest()
        if pair is None:
            return False
        rgb, depth, arrival = pair
        cpu_started = time.thread_time()
        try:
            msg, result, published = self.pipeline.process(rgb, depth)
        except camera_model.FrameError as error:
            self._skip(str(error), depth.utime)
            return False
        self.node.publish(self.output_channel, msg)
        self.latency.add(self.clock() - arrival)
        self.compute.add(time.thread_time() - cpu_started)
        self.published += 1
        if self.print_detections:
            self._print(msg.utime, result, published)
        return True

    def _skip(self, reason, utime):
        first = reason not in self.skipped
        self.skipped[reason] += 1
        self.node.last_message = "frame %d skipped: %s" % (utime, reason)
        if first:  # each reason once; the counts come at the end
            self.node.log.warning("frame at utime %d skipped: %s", utime, reason)

    def _print(self, utime, result, published):
        seen = {d.id for d in result.detections}
        parts = ["%s %s at (%.3f, %.3f, %.3f) size (%.3f, %.3f, %.3f) yaw %.1f deg%s"
                 % (d.id, d.shape, *d.centre, *d.size, math.degrees(d.yaw), _note(d, held, seen))
                 for d, held in published]
        parts += ["rejected %s" % r for r in result.rejected]
        print("perception: %d: %s" % (utime, "; ".join(parts) or "nothing"), flush=True)

    def summary_lines(self):
        lines = ["perception: %d obstacle lists published on %s (%d obstacles held through "
                 "occlusion); %d frame pairs superseded, %d frames without a partner, %d refused "
                 "packets" % (self.published, self.output_channel, self.pipeline.memory.held,
                              self.pairer.superseded, self.pairer.unpaired,
                              self.node.packets_refused),
                 "perception: " + self.latency.summary("latency image -> obstacles"),
                 "perception: " + self.compute.summary("processing as thread CPU time")]
        for reason, count in self.skipped.most_common():
            lines.append("perception: skipped %d frames: %s" % (count, reason))
        return lines


def _note(detection, held, seen_ids):
    if held:
        return " (held: %s)" % ("partly hidden" if detection.id in seen_ids else "not seen")
    return " (partly hidden)" if detection.partial else ""


def _positive(text):
    value = float(text)
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError("must be a positive number, not %r" % text)
    return value


def _nonnegative(text):
    value = float(text)
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError("must be a number >= 0, not %r" % text)
    return value


def _finite(text):
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError("must be a finite number, not %r" % text)
    return value


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m workcell.perception.node",
        description="Obstacle detection: pink and black obstacles in the Kinect's RGB-D images "
                    "(CAMERA_RGB + CAMERA_DEPTH) as upright boxes and cylinders on OBSTACLES "
                    "(docs/perception.md).")
    parser.add_argument("--camera", default=DEFAULT_CAMERA,
                        help="camera name and channel prefix (default %s); its pose is frame "
                             "<camera>_depth_optical on FRAMES" % DEFAULT_CAMERA)
    parser.add_argument("--frame", default="base_link",
                        help="the frame the obstacles are published in (default base_link; world in a cell of "
                             "several robots, whose controllers place it by FRAMES)")
    parser.add_argument("--output-channel", default=OUTPUT_CHANNEL,
                        help="channel of the obstacle lists (default %s)" % OUTPUT_CHANNEL)
    defaults = DetectorConfig()
    parser.add_argument("--inflation", type=_nonnegative, default=defaults.inflation, metavar="M",
                        help="safety margin added to every side of a primitive (default %g m)"
                             % defaults.inflation)
    parser.add_argument("--support-height", type=_finite, default=defaults.support_height,
                        metavar="M", help="z of the table top in base_link; obstacles stand on it "
                                          "(default %g m)" % defaults.support_height)
    parser.add_argument("--min-points", type=int, default=defaults.min_valid_points, metavar="N",
                        help="depth readings a blob needs to count (default %d)"
                             % defaults.min_valid_points)
    parser.add_argument("--hold", type=_nonnegative, default=2.0, metavar="S",
                        help="keep an obstacle seen whole through occlusions, and for S seconds "
                             "after it was last seen (default 2; 0: publish each frame as seen)")
    parser.add_argument("--max-per-colour", type=int, default=defaults.max_per_class, metavar="N",
                        help="obstacles per colour, the largest first (default %d)"
                             % defaults.max_per_class)
    parser.add_argument("--duration", type=_positive, default=None, metavar="S",
                        help="stop after S seconds of wall time (default: until SIGINT/SIGTERM)")
    parser.add_argument("--print-detections", action="store_true",
                        help="print every frame's detections and rejections")
    add_node_arguments(parser, default_name="perception")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        config = DetectorConfig(inflation=args.inflation, support_height=args.support_height,
                                min_valid_points=args.min_points,
                                max_per_class=args.max_per_colour).check()
    except ValueError as error:
        print("error: %s" % error, file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    try:
        # Image frames arrive in bursts of UDP fragments: a big socket buffer keeps them whole while
        # the detector works (the kernel caps it at net.core.rmem_max; tools/workcell doctor).
        node = Node(args.name, bus.with_receive_buffer(args.lcm_url or bus.default_url(), IMAGE_RECEIVE_BUFFER))
    except NodeError as error:
        print("error: %s" % error, file=sys.stderr)
        return 2
    with node:
        pose = frames.wait_for_frame(node, args.frame, frames.depth_optical_frame(args.camera),
                                     timeout_s=args.duration,
                                     say=lambda text: print("perception: " + text, flush=True))
        if pose is None:
            print("perception: stopped before FRAMES placed camera %s" % args.camera, flush=True)
            return 1
        pipeline = ObstaclePipeline(pose, config, frame=args.frame, hold_s=args.hold)
        perception = PerceptionNode(node, pipeline, args.camera, args.output_channel,
                                    args.print_detections)
        print("perception: camera %s at (%.3f, %.3f, %.3f) in %s from FRAMES; listening on "
              "%s + %s, publishing %s (pid %d)"
              % (args.camera, *pose[:3, 3], args.frame,
                 perception.rgb_channel, perception.depth_channel, args.output_channel,
                 os.getpid()), flush=True)
        perception.run(args.duration)
        for line in perception.summary_lines():
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
