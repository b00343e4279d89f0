"""workcell.logexport._view: the viewable layer of an MCAP export — what each raw message becomes
for Foxglove/Lichtblick (topics under the prefix, decimated per topic; workcell.logexport.mcap).

    JSON (+ jsonschema)           /view/<CHANNEL>             every small type
    foxglove.PointCloud           /view/<CHANNEL>             point_cloud_t, object_cloud_list_t
    foxglove.RawImage/Compressed  /view/<CHANNEL>             image_t, depth_image_t
    foxglove.SceneUpdate          /view/<CHANNEL>/scene       obstacle_list_t, plan_result_t (the TCP
                                                              path), wrench_t (arrows)
    foxglove.FrameTransforms      /view/<CHANNEL>/frames      controller_status_t (the robot's frames),
                                                              frame_list_t
    foxglove.SceneUpdate          /view/robot/capsules        the collision capsules, once

A robot's channels under a prefix (a cell of two arms: LEFT_CONTROLLER_STATUS, LEFT_FT_WRENCH;
workcell.channels) give that robot's frames (left_tcp in left_base_link, which FRAMES places in the
world), its wrench arrows at left_ft_sensor, and its capsules once on /view/robot_left/capsules.

A message that does not decode or convert gets no copy; it is counted per channel (notes()).
Times: every viewable message is stamped with the event's log time, one clock for all of them
(the messages' own utime may be simulated time), so the 3D panel finds the frames it needs.
"""
from __future__ import annotations

import collections
import json

from workcell.channels import robot_of, split_channel

from workcell.logexport import _foxglove as fx
from workcell.logtypes import decode_message
from workcell.logexport._jsonschema import JsonPlan

# type -> (the suffix of its derived topic, the kind whose rate that topic keeps; VIEW_RATES_HZ)
_DERIVED = {"workcell.obstacle_list_t": ("scene", "scene"), "workcell.plan_result_t": ("scene", "scene"),
            "workcell.wrench_t": ("scene", "arrows"), "workcell.controller_status_t": ("frames", "frames"),
            "workcell.frame_list_t": ("frames", "frames")}


class ViewLayer:
    """The viewable copies of one export: `add` each raw message as it is written; `summary` and
    `notes` for the export's printout. Channels and schemas are registered on first use."""

    def __init__(self, writer, types, prefix, rates, big_types=None, no_view_types=None, max_json_bytes=None):
        from workcell.logexport.mcap import BIG_TYPES, MAX_JSON_BYTES, NO_VIEW_TYPES
        self.writer, self.types, self.prefix = writer, types, prefix
        # ns between two messages of one topic; None: the kind is left out (a rate of 0)
        self.periods = {kind: (1e9 / hz if hz and hz > 0 else None) for kind, hz in rates.items()}
        self.big = big_types or BIG_TYPES
        self.skip = no_view_types or NO_VIEW_TYPES
        self.max_json = max_json_bytes or MAX_JSON_BYTES
        self.handlers = {}              # raw channel id -> handler or None
        self.topics = {}                # (topic, schema name) -> channel id
        self.foxglove_schemas = {}      # (schema name, data) -> schema id
        self.last = {}                  # viewable channel id (or topic) -> log time of its last message
        self.counts = collections.Counter()   # viewable topic -> messages
        self.refused = collections.Counter()  # raw channel -> messages without a copy
        self.reasons = {}
        self.robot = None
        self.robot_problem = None
        self.capsules_sent = set()     # the robots (channel prefixes) whose capsules went out

    # -- what the export prints -------------------------------------------------------------------
    def summary(self):
        names = {topic: name for topic, name in self.topics}
        json_topics = sum(1 for topic in self.counts if not names.get(topic, "").startswith("foxglove."))
        foxglove = sorted({names[t].split(".", 1)[1] for t in self.counts if names.get(t, "").startswith("foxglove.")})
        return "%d topics under %s (%d JSON; Foxglove's %s), %d messages" % (
            len(self.counts), self.prefix, json_topics, ", ".join(foxglove) or "none", sum(self.counts.values()))

    def notes(self):
        out = [f"{channel}: {n} messages got no viewable copy ({self.reasons[channel]})"
               for channel, n in sorted(self.refused.items())]
        if self.robot_problem:
            out.append(f"no robot frames: {self.robot_problem}")
        return out

    # -- the pass ---------------------------------------------------------------------------------
    def add(self, name, data, log_time, raw_channel_id, raw):
        handler = self.handlers.get(raw_channel_id, False)
        if handler is False:
            try:
                handler = self._handler(name, raw_channel_id, raw, data)
            except Exception as error:   # a type the mapping cannot take: raw layer only, said so
                reason = f"{type(error).__name__}: {error}"[:200]
                handler = lambda data, log_time: self._refuse(name, reason)  # noqa: E731
            self.handlers[raw_channel_id] = handler
        if handler is not None:
            try:
                handler(data, log_time)
            except Exception as error:   # untrusted bytes: a copy that cannot be made is skipped
                self._refuse(name, f"{type(error).__name__}: {error}"[:200])

    def _refuse(self, name, reason):
        self.refused[name] += 1
        self.reasons.setdefault(name, reason)

    def _due(self, channel_id, log_time, kind):
        """Whether a message of the viewable channel (or topic) at `log_time` is kept: the first, then one
        at least 0.95 periods after the last kept (so 1 kHz -> 100 Hz keeps every 10th)."""
        period = self.periods[kind]
        if period is None:
            return False
        last = self.last.get(channel_id)
        if last is not None and 0 <= log_time - last < 0.95 * period:
            return False
        self.last[channel_id] = log_time
        return True

    def _channel(self, topic, schema_name, encoding, schema_encoding, schema_data):
        key = (topic, schema_name)
        cid = self.topics.get(key)
        if cid is None:
            sid = self.foxglove_schemas.get((schema_name, schema_data))
            if sid is None:
                sid = self.foxglove_schemas[(schema_name, schema_data)] = self.writer.register_schema(
                    schema_name, schema_encoding, schema_data)
            cid = self.topics[key] = self.writer.register_channel(topic, encoding, sid, {"layer": "viewable"})
        return cid

    def _foxglove_channel(self, topic, cls):
        schema = cls.get_schema()
        return self._channel(topic, schema.name, "protobuf", schema.encoding, bytes(schema.data))

    def _emit(self, cid, topic, log_time, payload):
        self.writer.add_message(cid, log_time, payload, log_time)
        self.counts[topic] += 1

    def _handler(self, name, raw_channel_id, raw, data):
        """The function that makes the viewable copies of one raw channel's messages, or None."""
        _, t = raw.topics[raw_channel_id]
        if t is None or t.name in self.skip:
            return None
        fingerprint = bytes(data[:8])
        cls = self.types.cls(fingerprint)
        if cls is None:
            reason = f"no generated class for {t.name}"
            return lambda data, log_time: self._refuse(name, reason)
        topic = self.prefix + name
        parts = []
        type_name = t.name
        if type_name == "workcell.point_cloud_t":
            parts.append(self._cloud_part(topic))
        elif type_name == "workcell.object_cloud_list_t":
            parts.append(self._decoded_part(topic, cls, "big", fx.PointCloud, fx.object_clouds))
        elif type_name in ("workcell.image_t", "workcell.depth_image_t"):
            parts.append(self._image_part(topic, cls))
        elif type_name not in self.big:
            parts.append(self._json_part(topic, cls, type_name))
        derived = _DERIVED.get(type_name)
        if derived:
            suffix, kind = derived
            parts.append(self._derived_part(f"{topic}/{suffix}", cls, type_name, kind, name))
        parts = [p for p in parts if p is not None]
        if not parts:
            return None

        def handle(data, log_time):
            msg = None
            for part in parts:
                msg = part(data, log_time, msg)
        return handle

    # -- the copies -------------------------------------------------------------------------------
    def _decode(self, cls, data, msg):
        """`msg` if an earlier copy decoded it, else the message, strictly: a cut packet or bytes
        after its end raise (lcm-gen's own decode may return a shorter string instead)."""
        return msg if msg is not None else decode_message(data, cls)

    def _json_part(self, topic, cls, type_name):
        plan = JsonPlan(cls, self.types.cls_by_name)
        schema = json.dumps(plan.schema(title=type_name)).encode("utf-8")
        cid = self._channel(topic, type_name, "json", "jsonschema", schema)

        def part(data, log_time, msg):
            if not self._due(cid, log_time, "json"):
                return msg
            if len(data) > self.max_json:     # a JSON copy of it would be unreadable in a panel
                self._refuse(topic[len(self.prefix):], f"messages over {self.max_json} bytes get no JSON copy")
                return msg
            msg = self._decode(cls, data, msg)
            self._emit(cid, topic, log_time, plan.encode(msg))
            return msg
        return part

    def _cloud_part(self, topic):
        cid = self._foxglove_channel(topic, fx.PointCloud)

        def part(data, log_time, msg):
            if self._due(cid, log_time, "big"):
                self._emit(cid, topic, log_time, fx.point_cloud(data, fx.timestamp(log_time)).encode())
            return msg
        return part

    def _decoded_part(self, topic, cls, kind, out_cls, convert):
        cid = self._foxglove_channel(topic, out_cls)

        def part(data, log_time, msg):
            if self._due(cid, log_time, kind):
                msg = self._decode(cls, data, msg)
                self._emit(cid, topic, log_time, convert(msg, fx.timestamp(log_time)).encode())
            return msg
        return part

    def _image_part(self, topic, cls):
        channels = {}                    # RawImage or CompressedImage -> channel (an encoding may change)

        def part(data, log_time, msg):
            if not self._due(topic, log_time, "big"):
                return msg
            msg = self._decode(cls, data, msg)
            image = fx.raw_image(msg, fx.timestamp(log_time))
            if image is None:
                raise ValueError(f"image encoding {msg.encoding!r} ({msg.width}x{msg.height}, {len(msg.data)} "
                                 f"bytes) is not one Foxglove reads")
            kind = type(image)
            if kind not in channels:
                channels[kind] = self._foxglove_channel(topic, kind)
            self._emit(channels[kind], topic, log_time, image.encode())
            return msg
        return part

    def _robot(self):
        if self.robot is None and self.robot_problem is None:
            try:
                from workcell import _core
                self.robot = _core.Robot()
            except Exception as error:   # no build of the core: the frames are left out, said so
                self.robot_problem = f"workcell._core is not there ({error})"
        return self.robot

    def _derived_part(self, topic, cls, type_name, kind, channel=""):
        if type_name in ("workcell.controller_status_t", "workcell.plan_result_t") and self._robot() is None:
            return None
        out_cls = fx.FrameTransforms if kind == "frames" else fx.SceneUpdate
        cid = self._foxglove_channel(topic, out_cls)
        # a robot's channel under its prefix: its frames carry the robot's name (left_tcp)
        prefix, _ = split_channel(channel) if isinstance(channel, str) else ("", channel)
        robot = robot_of(prefix)
        frame_prefix = robot + "_" if robot else ""

        def convert(msg, stamp):
            if type_name == "workcell.obstacle_list_t":
                return fx.obstacles(msg, stamp)
            if type_name == "workcell.plan_result_t":
                return fx.plan_path(msg, self.robot, stamp)
            if type_name == "workcell.wrench_t":
                return fx.wrench_arrows(msg, stamp, frame_prefix=frame_prefix)
            if type_name == "workcell.frame_list_t":
                return fx.frame_list(msg, stamp)
            return fx.robot_frames(msg.joint_position, self.robot, stamp, frame_prefix=frame_prefix)

        def part(data, log_time, msg):
            if not self._due(cid, log_time, kind):
                return msg
            msg = self._decode(cls, data, msg)
            stamp = fx.timestamp(log_time)
            self._emit(cid, topic, log_time, convert(msg, stamp).encode())
            if type_name == "workcell.controller_status_t" and prefix not in self.capsules_sent:
                self.capsules_sent.add(prefix)
                capsules = self.prefix + ("robot_%s/capsules" % robot if robot else "robot/capsules")
                self._emit(self._foxglove_channel(capsules, fx.SceneUpdate), capsules, log_time,
                           fx.capsules(self.robot, stamp, frame_prefix=frame_prefix).encode())
            return msg
        return part
