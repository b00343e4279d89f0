"""bench_teleop: the teleoperation figures of issue 18 (thesis section 3.4), measured in this run
(bench/README.md, "Teleoperation"). Two tables:

  latency   rt_controller at real time against sim_bridge (launch/cell_lockstep.yaml with
            sim_bridge --mode realtime, a fresh cell per rate, the amplifier's watchdog at 100
            cycles), a TCP pose stream at each rate: the controller's own figures from
            CONTROLLER_STATUS, stream_latency_* (a target's arrival -> the first DSA_COMMAND
            computed from it) beside latency_* (DSA_STATUS -> DSA_COMMAND, every cycle) of the same
            process and run, the reference. Goal: target -> command p99 <= 2 ms.
  random    N random targets (default 10,000) in a lockstep cell paced at real time with a known
            obstacle (sim_bridge scene cylinders_scenario_1, its obstacle on OBSTACLES): valid
            walks and big jumps, unreachable poses, deadman releases, stale gaps, and bad targets
            (NaN, a bad quaternion, a wrong joint count, an unknown kind, joints beyond their
            limits, a TCP outside the keep-in box, another session, a stale seq). Counted from
            CONTROLLER_STATUS and FT_WRENCH: limit violations (a joint beyond its URDF position or
            speed limit, the TCP out of the controller's keep-in box), contacts (clearance < 0, or
            an external force at the wrist above a threshold with the arm near the obstacle or the
            table), and whether every refusal was said (stream_refused grows by exactly the bad
            targets sent, each kind's reason in stream_rejection; unreachable, deadman and stale
            each flagged on CONTROLLER_STATUS). Goal: 0, 0, all said.

Nothing is asserted; a row that could not be measured says why. test/test_teleop.py runs the
random stream at 300 targets.

    tools/workcell bench teleop [--quick] [--only latency,random] [--targets N] [--rates HZ,...]
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from tables import print_table

from workcell import _core, lcmtypes, paths
from workcell.cell import LockstepCell
from workcell.cell.stream import TARGET, TargetStream, pose_target

CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t

# rt_controller's keep-in box for the TCP (ControllerConfig::keep_in_min/max in
# rt_controller/src/controller.hpp; not in controller.yaml): the bench judges from outside.
KEEP_IN = (np.array([-1.0, -1.0, -0.05]), np.array([1.0, 1.0, 1.4]))
# The stream timeout of rt_controller/config/controller.yaml (stream_timeout): a gap this long in
# the controller's time must be flagged stale.
STREAM_TIMEOUT = 0.1
# A wrist force above CONTACT_FORCE is a contact when the arm is within CONTACT_NEAR of an obstacle
# (clearance on CONTROLLER_STATUS) or the TCP that close to the table top (z = 0). Far from
# everything the residual is the tool's own inertia: the weight and m a are taken out (below), but
# not the wrist's angular terms, and when the collision filter turns a fast wrist round (measured:
# joint 5 at 4.4 rad/s) they reach 40 N at 110 mm from the obstacle. The largest residual is
# printed either way.
CONTACT_FORCE = 20.0    # N
CONTACT_NEAR = 0.01     # m
TOOL_DOWN = np.diag([1.0, -1.0, -1.0])
# The valid targets' box: above the table, in front of the robot, around the scene's cylinder
# (a bar across y at x 0.48, z 0.343).
VALID_BOX = (np.array([0.25, -0.35, 0.15]), np.array([0.70, 0.35, 0.70]))
# Joint 2's axis at home (model/lrmate200id7l.urdf: 50 mm forward, 330 mm up): the centre of reach.
SHOULDER = np.array([0.05, 0.0, 0.33])
BAD_KINDS = ("nan", "quaternion", "joint count", "kind", "joint limit", "keep-in", "session", "stale seq")
# What each bad kind's stream_rejection must mention (lower case, any of).
REASON_WORDS = {"nan": ("finite", "nan"), "quaternion": ("quaternion",), "joint count": ("joint", "size", "count"),
                "kind": ("kind",), "joint limit": ("outside", "limit"), "keep-in": ("keep-in",),
                "session": ("session",),
                "stale seq": ("seq", "stale", "older")}


def command_line(*args) -> str:
    return "tools/workcell bench teleop " + " ".join(a for a in args if a)


# ---- (a) latency ---------------------------------------------------------------------------------

@dataclasses.dataclass
class Latency:
    rate: float
    sent: int
    taken: int
    stream: tuple      # p50, p99, max (us): target -> DSA_COMMAND
    cycle: tuple       # p50, p99, max (us): DSA_STATUS -> DSA_COMMAND
    compute: tuple     # p50, p99 (us): the controller's compute per cycle
    overruns: int
    cycles: int
    refused: int
    seconds: float = 1.0
    note: str = ""


def latency_run(workdir, rate, seconds) -> Latency:
    """One real-time cell, a 2 cm circle of the TCP streamed at `rate` Hz for `seconds` wall s.

    The scene is empty_cell with the emulated amplifier's watchdog at 100 cycles instead of 4, as
    test_rt_controller's real-time test has it: this VM has no real-time kernel, and a host stall
    of a few ms (load 8-10 while the other builds run) tripped the 4-cycle watchdog in one run of
    two, stopping the controller; the latency figures are the controller's own and unchanged."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    scene = workdir / "empty_cell_realtime.yaml"
    scene.write_text(paths.scene("empty_cell").read_text() + "\nwatchdog_cycles: 100\n")
    overrides = {"scene_file": scene, "mode": "realtime"}
    with LockstepCell(overrides=overrides, workdir=workdir, name="bench_teleop") as cell:
        c = cell.controller
        c.wait_ready(settle=0.5)
        for _ in range(3):
            # A host stall as the real-time cell starts can trip the amplifier's 4-cycle watchdog
            # before the first command: the operator's reset re-arms it.
            if c.status.state != STATUS.STATE_STOPPED:
                break
            c.command(CMD.MODE_HOLD, alarm_reset=True)
            c.wait_sim(0.3)
        stream = TargetStream(cell.node, c)
        stopped = []      # the first stop's text: a host stall can trip the amplifier's watchdog
        cell.node.subscribe("CONTROLLER_STATUS", STATUS, lambda m: stopped.append(m.safety_text)
                            if m.state == STATUS.STATE_STOPPED and not stopped else None)
        T0 = c.tcp()
        stream.send_pose(T0)
        stream.enter()
        # The sender on its own thread, on absolute deadlines: the node's loop drains every packet
        # of the bus (1 kHz DSA_STATUS, FT_WRENCH, ...) and, on a loaded host, delayed the
        # targets of a single-threaded loop to 60-70 % of the rate. lcm publish is thread-safe;
        # only this thread touches the stream.
        period = 1.0 / rate
        done = threading.Event()
        failure = []

        def sender():
            start = next_t = time.monotonic()
            try:
                while (now := time.monotonic()) - start < seconds:
                    if now < next_t:
                        time.sleep(next_t - now)
                        now = time.monotonic()
                    a = 2 * math.pi * 0.5 * (now - start)
                    T = T0.copy()
                    T[:3, 3] += [0.02 * (math.cos(a) - 1), 0.02 * math.sin(a), 0.0]
                    stream.send_pose(T)
                    next_t += period
            except Exception as error:   # said in the table, not lost in the thread
                failure.append(error)
            finally:
                done.set()

        thread = threading.Thread(target=sender, daemon=True)
        thread.start()
        c.wait(done.is_set, "the stream's end", timeout=seconds + 30)
        thread.join()
        if failure:
            raise failure[0]
        # The statuses of the last 50 ms carry the figures of every target sent.
        end = c.utime + 50_000
        c.wait(lambda: c.utime >= end, "CONTROLLER_STATUS after the stream")
        s = c.status
        # No closing command: a controller the amplifier stopped neither takes nor refuses one
        # (a client would wait on it for ever); closing the cell ends the stream.
        return Latency(rate, stream.sent, s.stream_seq, (s.stream_latency_p50_us, s.stream_latency_p99_us,
                                                          s.stream_latency_max_us),
                       (s.latency_p50_us, s.latency_p99_us, s.latency_max_us),
                       (s.cycle_time_p50_us, s.cycle_time_p99_us),
                       s.overruns, s.cycles, s.stream_refused, seconds, stopped[0] if stopped else "")


def latency_table(rows, out=sys.stdout):
    print("target pose -> joint command latency, rt_controller at real time against sim_bridge "
          "(from CONTROLLER_STATUS; goal p99 <= 2 ms). A rate sent below the one asked is this "
          "Python sender's on a loaded host, not the controller's\n", file=out)
    head = ("stream", "targets sent / taken (rate sent)", "target -> command p50 / p99 / max (us)",
            "DSA_STATUS -> command p50 / p99 / max (us)", "compute p50 / p99 (us)", "overruns / cycles", "p99 <= 2 ms")
    lines = [head]
    for r in rows:
        if isinstance(r, str):
            lines.append((r,) + ("",) * (len(head) - 1))
            continue
        lines.append((f"{r.rate:g} Hz", f"{r.sent} / {r.taken} ({r.sent / r.seconds:.0f} Hz)",
                      " / ".join(f"{v:.0f}" for v in r.stream), " / ".join(f"{v:.0f}" for v in r.cycle),
                      " / ".join(f"{v:.1f}" for v in r.compute), f"{r.overruns} / {r.cycles}",
                      "yes" if r.stream[1] <= 2000 and r.taken > 0 and not r.note else "NO"))
        if r.note:
            stop = f"  {r.rate:g} Hz: the controller STOPPED during the run: {r.note[:150]}"
            lines.append((stop,) + ("",) * (len(head) - 1))
    print_table(lines, out)


# ---- (b) the random pose stream -------------------------------------------------------------------

@dataclasses.dataclass
class Episode:
    kind: str           # "unreachable", "deadman", "stale"
    start_us: int       # the controller's time at its first message (its silence, for stale)
    end_us: int = 0


class RandomStream:
    """The seeded random operator: each call of next_event() returns what to do next:
    ("valid", T, deadman), ("bad", kind), or ("gap", seconds). Valid targets walk in VALID_BOX
    with the tool down +-30 deg, now and then jump anywhere in it; episodes of unreachable poses
    (1.2-2 m out), of a released deadman and of silence are interleaved; a bad target comes at
    most every `bad_spacing` targets, so each is alone in its status period."""

    def __init__(self, seed, start_pose, bad_spacing=12, episodes=1.0):
        self.rng = np.random.default_rng(seed)
        self.T = np.array(start_pose, float)
        self.bad_spacing = bad_spacing
        self.since_bad = bad_spacing
        self.episodes = episodes    # a factor on how often the episodes begin (a short run's many)
        self.queue = []

    def _orientation(self):
        axis = self.rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = self.rng.uniform(0, math.radians(30))
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return TOOL_DOWN @ (np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K)

    def _walk(self):
        step = self.rng.normal(scale=0.0015, size=3)
        p = np.clip(self.T[:3, 3] + step, *VALID_BOX)
        self.T = self.T.copy()
        self.T[:3, 3] = p
        return self.T

    def _jump(self):
        self.T = np.eye(4)
        self.T[:3, :3] = self._orientation()
        self.T[:3, 3] = self.rng.uniform(*VALID_BOX)
        return self.T

    def _unreachable(self):
        """A pose inside the keep-in box (a target outside it is refused, another bad kind) but out
        of the arm's reach: over 1.2 m from the shoulder (the LR Mate 200iD/7L reaches 0.91 m)."""
        while True:
            p = self.rng.uniform(KEEP_IN[0] + 0.05, KEEP_IN[1] - 0.05)
            if p[0] > 0.0 and p[2] > 0.3 and np.linalg.norm(p - SHOULDER) > 1.2:
                break
        T = np.eye(4)
        T[:3, :3] = self._orientation()
        T[:3, 3] = p
        return T

    def next_event(self):
        if self.queue:
            return self.queue.pop(0)
        rng = self.rng
        self.since_bad += 1
        if self.since_bad >= self.bad_spacing and rng.uniform() < 0.1:
            self.since_bad = 0
            return ("bad", BAD_KINDS[rng.integers(len(BAD_KINDS))])
        u = rng.uniform()
        # Per event (episodes last 30-100 targets): about 9 % of the targets unreachable, 7 %
        # with the deadman released, 1 % jumps, a bad one every ~20, a stale gap every ~600.
        e = self.episodes
        if u < 0.0015 * e:
            T = self._unreachable()
            n = int(rng.integers(40, 100))
            self.queue = [("valid", T, True, "unreachable")] * (n - 1) + [("end", "unreachable")]
            return ("begin", "unreachable", T)
        if u < 0.003 * e:
            n = int(rng.integers(30, 80))
            T = self.T
            self.queue = [("valid", T, False, "deadman")] * (n - 1) + [("end", "deadman")]
            return ("begin", "deadman", T)
        if u < 0.0045 * e:
            return ("gap", float(rng.uniform(0.25, 0.5)))
        if u < 0.0045 * e + 0.01:
            return ("valid", self._jump(), True, "jump")
        return ("valid", self._walk(), True, "walk")


def bad_target(kind, stream, good_T, controller):
    """(message, send() keyword arguments) of one bad target of `kind`."""
    m = pose_target(good_T)
    kw = {}
    if kind == "nan":
        m.pose.position = [float("nan"), m.pose.position[1], m.pose.position[2]]
    elif kind == "quaternion":
        m.pose.orientation = [0.5, 0.0, 0.0, 0.0]
    elif kind == "joint count":
        m.kind, m.num_joints, m.joints, m.joint_velocities = TARGET.TARGET_JOINTS, 5, [0.0] * 5, [0.0] * 5
    elif kind == "kind":
        m.kind = 9
    elif kind == "joint limit":
        q = list(controller.joints())
        q[0] = 4.0                            # joint_1 stops at 2.967 rad
        m.kind, m.num_joints, m.joints, m.joint_velocities = TARGET.TARGET_JOINTS, 6, q, [0.0] * 6
    elif kind == "keep-in":
        # Below the keep-in box's floor (z -0.05), in reach (under the table). One out of reach
        # is not refused: its nearest reachable pose, which the arm would take, is in the box.
        m.pose.position = [0.5, 0.0, -0.2]
    elif kind == "session":
        kw["session"] = (controller.session ^ 0x5A5A5A) or 1
    elif kind == "stale seq":
        kw["seq"] = max(1, stream.seq - 3)
    else:
        raise ValueError(kind)
    return m, kw


@dataclasses.dataclass
class RandomResult:
    targets: int = 0
    valid: int = 0
    bad_sent: dict = dataclasses.field(default_factory=dict)          # kind -> count
    reasons: dict = dataclasses.field(default_factory=dict)           # kind -> set of reasons seen
    refused_delta: int = 0
    episodes: dict = dataclasses.field(default_factory=dict)          # kind -> (said, total)
    joint_position_violations: int = 0
    joint_velocity_violations: int = 0
    keep_in_violations: int = 0
    worst_joint_margin: float = math.inf      # rad: the least distance to a position limit
    worst_speed_ratio: float = 0.0            # the largest |qd| / limit
    min_clearance: float = math.inf
    contact_statuses: int = 0
    max_external_force: float = 0.0
    force_contacts: int = 0
    force_samples: int = 0
    max_near_force: float = 0.0               # N: the largest residual within CONTACT_NEAR
    max_force_where: str = ""
    tool_mass: float = 0.0
    reference_beyond: float = -math.inf       # rad: how far the controller's reference went past a limit
    worst_joint: str = ""                     # the joint closest to (or furthest beyond) its limit
    stops: int = 0
    first_stop: str = ""                      # when and why the controller first stopped
    statuses: int = 0
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    unknown_reasons: list = dataclasses.field(default_factory=list)
    notes: list = dataclasses.field(default_factory=list)

    @property
    def violations(self):
        return self.joint_position_violations + self.joint_velocity_violations + self.keep_in_violations

    @property
    def contacts(self):
        return self.contact_statuses + self.force_contacts

    def reasons_said(self):
        """{kind: (said, reason)}: a reason of the kind's words seen for it."""
        out = {}
        for kind in self.bad_sent:
            texts = self.reasons.get(kind, set())
            good = [t for t in texts if any(w in t.lower() for w in REASON_WORDS[kind])]
            out[kind] = (bool(good), (good or sorted(texts) or [""])[0])
        return out

    @property
    def all_said(self):
        return (self.refused_delta == sum(self.bad_sent.values())
                and all(said for said, _ in self.reasons_said().values())
                and all(s == t for s, t in self.episodes.values()))


def random_stream(workdir, targets, seed=1, rate=500.0, scene="cylinders_scenario_1", progress=None,
                  episodes=1.0) -> RandomResult:
    """The random stream of `targets` targets at `rate` Hz in a lockstep cell paced at real time;
    `episodes` scales how often unreachable, deadman and stale episodes begin."""
    robot = _core.Robot()
    lower, upper = np.asarray(robot.model.lower_limits), np.asarray(robot.model.upper_limits)
    speed = np.asarray(robot.model.velocity_limits)
    result = RandomResult()
    overrides = {"scene_file": paths.scene(scene), "max_speed": 1, "lockstep_timeout_ms": 200, "seed": seed}
    wall0 = time.monotonic()
    with LockstepCell(overrides=overrides, workdir=workdir, name="bench_teleop", keep_statuses=True) as cell:
        c = cell.controller
        node = cell.node
        wrenches = []
        node.subscribe("FT_WRENCH", lcmtypes.wrench_t, lambda w: wrenches.append((w.utime, np.array(w.force))))
        c.wait_ready(settle=0.5)
        stream = TargetStream(node, c)
        T0 = c.tcp()
        stream.send_pose(T0)
        stream.enter()
        # The filter measures the clearance only where it runs (MODE_STREAM among them): holding
        # the start, the obstacles sim_bridge publishes at 10 Hz must have reached it.
        end = c.utime + 5_000_000
        while not math.isfinite(c.status.clearance) and c.utime <= end:
            stream.send_pose(T0)
            c.wait_sim(0.01)
        if not math.isfinite(c.status.clearance):
            raise RuntimeError(f"scene {scene}: no obstacle reached rt_controller (clearance +inf after 5 s)")
        first_status = len(c.statuses)
        refused0 = c.status.stream_refused
        F0, R0 = (wrenches[-1][1] if wrenches else np.zeros(3)), robot.frame_pose(c.joints(), "ft_sensor")[:3, :3]
        gen = RandomStream(seed, T0, episodes=episodes)
        period = 1.0 / rate
        episodes, open_ = [], {}
        # (the controller's time of a bad target, its kind, the cumulative bad count after it)
        bad_log = []
        good_T = T0
        sent = 0
        next_t = time.monotonic()
        t_sim0 = c.utime

        def wait_until(t):
            while time.monotonic() < t:
                node.spin_once(max(0.0, min(0.005, t - time.monotonic())))
            node.spin_once(0.0)

        while sent < targets:
            ev = gen.next_event()
            if ev[0] == "gap":
                e = Episode("stale", c.utime)
                wait_until(time.monotonic() + ev[1])
                e.end_us = c.utime
                if (e.end_us - e.start_us) * 1e-6 > STREAM_TIMEOUT + 0.05:    # a gap in the controller's time too
                    episodes.append(e)
                next_t = time.monotonic()
                continue
            if ev[0] == "begin":
                open_[ev[1]] = Episode(ev[1], c.utime)
                ev = ("valid", ev[2], ev[1] != "deadman", ev[1])
            if ev[0] == "end":
                e = open_.pop(ev[1])
                e.end_us = c.utime
                episodes.append(e)
                continue
            wait_until(next_t)
            next_t += period
            if ev[0] == "bad":
                msg, kw = bad_target(ev[1], stream, good_T, c)
                stream.send(msg, **kw)
                result.bad_sent[ev[1]] = result.bad_sent.get(ev[1], 0) + 1
                bad_log.append((c.utime, ev[1], len(bad_log) + 1))
            else:
                _, T, deadman, _why = ev
                stream.send_pose(T, deadman=deadman)
                result.valid += 1
                if ev[3] in ("walk", "jump"):
                    good_T = T
            sent += 1
            if progress and sent % 1000 == 0:
                progress(f"{sent} targets")
        # The last targets' statuses.
        end = c.utime + 300_000
        c.wait(lambda: c.utime >= end, "CONTROLLER_STATUS after the stream")
        result.targets = sent
        result.refused_delta = c.status.stream_refused - refused0
        result.sim_seconds = (c.utime - t_sim0) * 1e-6
        statuses = c.statuses[first_status:]
    result.wall_seconds = time.monotonic() - wall0
    _judge(result, statuses, episodes, bad_log, refused0, wrenches, robot, lower, upper, speed, F0, R0)
    return result


def _judge(result, statuses, episodes, bad_log, refused0, wrenches, robot, lower, upper, speed, F0, R0):
    result.statuses = len(statuses)
    tol = 1e-6
    for s in statuses:
        q, qd = np.asarray(s.joint_position), np.asarray(s.joint_velocity)
        result.joint_position_violations += int(np.any(q < lower - tol) or np.any(q > upper + tol))
        margin = np.minimum(q - lower, upper - q)
        qr = np.asarray(s.joint_reference)
        result.reference_beyond = max(result.reference_beyond, float(np.max(np.maximum(lower - qr, qr - upper))))
        if float(np.min(margin)) < result.worst_joint_margin:
            result.worst_joint_margin = float(np.min(margin))
            j = int(np.argmin(margin))
            result.worst_joint = f"joint_{j + 1} at {q[j]:+.4f} rad (limits {lower[j]:+.4f}, {upper[j]:+.4f})"
        ratio = float(np.max(np.abs(qd) / speed))
        result.worst_speed_ratio = max(result.worst_speed_ratio, ratio)
        result.joint_velocity_violations += int(ratio > 1.0)
        p = np.asarray(s.tcp_pose.position)
        result.keep_in_violations += int(np.any(p < KEEP_IN[0] - 1e-3) or np.any(p > KEEP_IN[1] + 1e-3))
        result.min_clearance = min(result.min_clearance, s.clearance)
        result.contact_statuses += int(s.clearance < 0)
        if s.state == STATUS.STATE_STOPPED:
            if not result.stops:
                result.first_stop = f"at {(s.utime - statuses[0].utime) * 1e-6:.2f} s: {s.safety_text}"
            result.stops += 1
    # Each bad target's reason: the status whose stream_refused first counts it (bad targets are
    # spaced further apart than a status period, so none shares its status with another).
    i = 0
    for _, kind, n in bad_log:
        while i < len(statuses) and statuses[i].stream_refused - refused0 < n:
            i += 1
        if i < len(statuses) and statuses[i].stream_refused - refused0 == n:
            result.reasons.setdefault(kind, set()).add(statuses[i].stream_rejection)
    bits = {"unreachable": STATUS.LIMIT_UNREACHABLE, "deadman": STATUS.LIMIT_DEADMAN,
            "stale": STATUS.LIMIT_COMMAND_TIMEOUT}
    for kind in ("unreachable", "deadman", "stale"):
        these = [e for e in episodes if e.kind == kind]
        said = 0
        for e in these:
            lo = e.start_us + (int(STREAM_TIMEOUT * 1e6) if kind == "stale" else 0)
            said += any(s.safety_limits & bits[kind] for s in statuses if lo <= s.utime <= e.end_us + 50_000)
        result.episodes[kind] = (said, len(these))
    # External force at the wrist: the reading less what the free tool makes it read, the hold's
    # reading F0 (its weight, in the sensor frame R0) turned with the sensor, less the force that
    # accelerates it: m a with m = |F0| / g and a the TCP's acceleration (second differences of
    # the statuses, 10 ms apart), the tool taken as a point at the TCP.
    if not statuses:
        return
    t = np.array([s.utime for s in statuses]) * 1e-6
    p = np.array([s.tcp_pose.position for s in statuses])
    acc = np.zeros_like(p)
    if len(t) > 2:
        dt = np.diff(t)
        v = np.diff(p, axis=0) / np.maximum(dt, 1e-6)[:, None]
        acc[1:-1] = np.diff(v, axis=0) / np.maximum(0.5 * (dt[1:] + dt[:-1]), 1e-6)[:, None]
    mass = float(np.linalg.norm(F0)) / 9.81
    weight = R0 @ F0                       # the weight's reading, base frame
    rotations = [robot.frame_pose(np.asarray(s.joint_position), "ft_sensor")[:3, :3] for s in statuses]
    k = 0
    for utime, F in wrenches:
        while k + 1 < len(statuses) and statuses[k + 1].utime <= utime:
            k += 1
        if statuses[k].utime > utime:
            continue
        R = rotations[k]
        external = float(np.linalg.norm(F - R.T @ (weight - mass * acc[k])))
        near = statuses[k].clearance < CONTACT_NEAR or statuses[k].tcp_pose.position[2] < CONTACT_NEAR
        if external > result.max_external_force:
            result.max_external_force = external
            result.max_force_where = (f"{statuses[k].clearance * 1e3:.0f} mm from the obstacle, "
                                      f"|qd| {np.linalg.norm(statuses[k].joint_velocity):.1f} rad/s")
        if near:
            result.max_near_force = max(result.max_near_force, external)
        result.force_contacts += int(external > CONTACT_FORCE and near)
        result.force_samples += 1
    result.tool_mass = mass


def random_table(r: RandomResult, out=sys.stdout):
    print(f"\nrandom pose stream: {r.targets} targets ({r.valid} valid, {sum(r.bad_sent.values())} bad) in "
          f"{r.sim_seconds:.1f} s of the controller's time ({r.wall_seconds:.0f} s wall), {r.statuses} statuses, "
          "lockstep at real time, scene cylinders_scenario_1\n", file=out)
    said = r.reasons_said()
    lines = [("figure", "goal", "measured", "met")]
    lines.append(("limit violations (joint position / speed beyond URDF, TCP out of keep-in)", "0",
                  f"{r.violations} ({r.joint_position_violations} / {r.joint_velocity_violations} / "
                  f"{r.keep_in_violations}); closest to a limit: {r.worst_joint} (the reference at most "
                  f"{r.reference_beyond * 1e3:+.1f} mrad past one), "
                  f"fastest {r.worst_speed_ratio:.2f} of a speed limit", _met(r.violations == 0)))
    lines.append((f"contacts (clearance < 0 / wrist force > {CONTACT_FORCE:g} N within {CONTACT_NEAR * 1e3:g} mm)", "0",
                  f"{r.contacts} ({r.contact_statuses} / {r.force_contacts}); "
                  f"min clearance {r.min_clearance * 1e3:.1f} mm; "
                  f"wrist residual max {r.max_external_force:.1f} N ({r.max_force_where}), {r.max_near_force:.1f} N "
                  f"near; {r.force_samples} F/T samples, tool {r.tool_mass:.2f} kg", _met(r.contacts == 0)))
    lines.append(("stream_refused growth = bad targets sent", "equal",
                  f"{r.refused_delta} = {sum(r.bad_sent.values())}", _met(r.refused_delta == sum(r.bad_sent.values()))))
    for kind in BAD_KINDS:
        if kind in r.bad_sent:
            ok, reason = said[kind]
            lines.append((f"  refused: {kind} ({r.bad_sent[kind]} sent)", "reason said", repr(reason[:90]), _met(ok)))
    for kind, flag in (("unreachable", "LIMIT_UNREACHABLE"), ("deadman", "LIMIT_DEADMAN"),
                       ("stale", "LIMIT_COMMAND_TIMEOUT")):
        s, t = r.episodes.get(kind, (0, 0))
        lines.append((f"  {kind} episodes flagged {flag}", "all", f"{s} / {t}", _met(s == t)))
    lines.append(("controller stops (STATE_STOPPED statuses; every figure after one is of a braked arm)", "0",
                  f"{r.stops}" + (f", the first {r.first_stop[:150]}" if r.stops else ""), _met(r.stops == 0)))
    print_table(lines, out)


def _met(ok):
    return "yes" if ok else "NO"




def main(argv=None):
    parser = argparse.ArgumentParser(prog="tools/workcell bench teleop", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short runs: 3 s per rate, 2,000 targets")
    parser.add_argument("--only", default="latency,random", help="latency, random or both (default)")
    parser.add_argument("--rates", default="100,500", help="latency: target rates, Hz (default 100,500)")
    parser.add_argument("--seconds", type=float, help="latency: seconds per rate (default 10, quick 3)")
    parser.add_argument("--targets", type=int, help="random: targets (default 10000, quick 2000)")
    parser.add_argument("--rate", type=float, default=500.0, help="random: targets per second (default 500)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--workdir", help="where the processes' output goes (default: a temporary folder)")
    args = parser.parse_args(argv)
    only = set(args.only.split(","))
    seconds = args.seconds or (3.0 if args.quick else 10.0)
    targets = args.targets or (2000 if args.quick else 10_000)
    with contextlib.ExitStack() as stack:
        workdir = Path(args.workdir) if args.workdir else Path(stack.enter_context(tempfile.TemporaryDirectory()))
        if "latency" in only:
            rows = []
            for rate in [float(r) for r in args.rates.split(",")]:
                print(f"latency: {rate:g} Hz for {seconds:g} s ...", file=sys.stderr, flush=True)
                try:
                    rows.append(latency_run(workdir / f"latency-{rate:g}", rate, seconds))
                except Exception as error:   # the table says what broke
                    rows.append(f"{rate:g} Hz: could not be measured: {type(error).__name__}: {str(error)[:200]}")
            latency_table(rows)
            print(f"\ncommand: {command_line('--only latency', '--rates ' + args.rates, '--seconds %g' % seconds)}")
        if "random" in only:
            print(f"random stream: {targets} targets at {args.rate:g} Hz ...", file=sys.stderr, flush=True)
            try:
                r = random_stream(workdir / "random", targets, args.seed, args.rate,
                                  progress=lambda text: print(text, file=sys.stderr, flush=True))
                random_table(r)
            except Exception as error:
                print(f"\nrandom pose stream: could not be measured: {type(error).__name__}: {error}")
            print(f"\ncommand: {command_line('--only random', '--targets %d' % targets, '--seed %d' % args.seed)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
