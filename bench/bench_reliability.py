"""bench_reliability: the reliability figures of the running cell, each measured in this run
(bench/README.md, "Reliability"). One table, a row per figure of the reliability goals:

  fuzzing          the latest statistics of `tools/workcell fuzz` (fuzz/README.md), read, not rerun
  flood            bad packets (random, truncated, scrambled, inflated-length, hostile-count) on
                   every channel of docs/channels.md while a cell runs, in real time and in
                   lockstep: every process alive, each channel's rate (from the senders' seq and
                   utime) during the flood against before, the refusals each process reports
  foreign stream   a second session's 1 N·m on motor 1 for 0.5 s while the cell holds
  overspeed        cycles from crossing the joint speed limit to the amplifier's alarm
  kill -9          rt_controller, sim_bridge, the planner node, the logger (workcell_logger) and the tools' file
                   writers killed at seeded random moments
  loss             5 % loss over 10^6 lockstep cycles, a trip at exactly N lost
  oversize         a controller command larger than the bus carries, refused at the sender

A row whose feature is not in the build says "not built" and what was looked for; nothing is
asserted in advance. test/test_reliability.py runs the same machinery at small sizes.

    tools/workcell bench reliability [--quick] [--seed N] [--kills N] [--flood-seconds S]
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import random
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from workcell import _core
from workcell import lcmtypes, paths
from workcell.bus import private_url
from workcell.cell import LockstepCell
from workcell.cell.clients import CellError, Waiting
from workcell.launch import load_launch

import lcm

ROOT = paths.ROOT
THIS = Path(__file__).resolve()
CMD = lcmtypes.controller_command_t
STATUS = lcmtypes.controller_status_t
DSA = lcmtypes.dsa_status_t
DSA_CMD = lcmtypes.dsa_command_t
# Hostile counts: the ones that overflowed lcm-gen's size check, the largest, negative ones.
# A channel's rate ratio is a figure only with this many messages before (one lost 10 Hz message
# in a 3 s phase would be 3 %).
MIN_MESSAGES = 100
HOSTILE_COUNTS = (1 << 28, (1 << 31) - 1, -1, -(1 << 31))
PACKET_KINDS = ("random", "truncated", "scrambled", "inflated", "hostile")


def command_line(*args) -> str:
    return "tools/workcell bench reliability " + " ".join(args)


# ---- the channels of the cell -------------------------------------------------------------------

def cell_channels() -> dict:
    """{channel: message class} from the channel table of docs/channels.md (the one place that
    names every channel of the cell)."""
    table = {}
    row = re.compile(r"^\| `([A-Z_]+)` \| `([a-z_0-9]+_t)` \|")
    for line in (ROOT / "docs" / "channels.md").read_text().splitlines():
        m = row.match(line)
        if m:
            table[m.group(1)] = getattr(lcmtypes, m.group(2))
    if not table:
        raise RuntimeError("docs/channels.md: no channel table found")
    return table


# ---- bad packets --------------------------------------------------------------------------------

class BadPackets:
    """Seeded bad packets for the channels given; every one is refused by workcell.lcmtypes.decode
    for its channel's type (the same exact-length rule as the C++ workcell::PacketDecoder), so the
    flood holds no message any process could take as valid.

      random     random bytes, 0..1500 long
      truncated  a real message cut short
      scrambled  the type's fingerprint, then a random payload
      inflated   a real message with random bytes after its end (longer than it says)
      hostile    a real message with one 4-byte window set to a hostile count (2^28, 2^31-1, -1)
    """

    def __init__(self, channels: dict, seed: int):
        self.rng = random.Random(seed)
        self.channels = sorted(channels)
        self.types = channels
        self.samples = {name: self._sample(cls) for name, cls in channels.items()}

    @staticmethod
    def _sample(cls) -> bytes:
        """The type's default message (its counts are 0 and sit where a hostile window hits them)."""
        return cls().encode()

    def _undecodable(self, data, cls) -> bool:
        try:
            lcmtypes.decode(data, cls)
        except ValueError:
            return True
        return False

    def packet(self):
        """(channel, kind, bytes)."""
        rng = self.rng
        channel = rng.choice(self.channels)
        cls, sample = self.types[channel], self.samples[channel]
        for _ in range(20):
            kind = rng.choice(PACKET_KINDS)
            if kind == "random":
                data = rng.randbytes(rng.randint(0, 1500))
            elif kind == "truncated":
                data = sample[:rng.randint(0, len(sample) - 1)]
            elif kind == "scrambled":
                data = sample[:8] + rng.randbytes(rng.randint(0, max(64, 2 * len(sample))))
            elif kind == "inflated":
                data = sample + rng.randbytes(rng.randint(1, 1024))
            else:
                data = bytearray(sample)
                at = rng.randrange(8, max(9, len(data) - 3))
                data[at:at + 4] = rng.choice(HOSTILE_COUNTS).to_bytes(4, "big", signed=True)
                data = bytes(data)
            if self._undecodable(data, cls):
                return channel, kind, data
        raise RuntimeError(f"no undecodable packet for {channel} in 20 tries")


def flood_worker(url, seconds, rate, seed):
    """Publish `rate` bad packets per second for `seconds` (wall clock: the flood is load, not a
    measurement), spread over every channel; print what was sent as JSON."""
    packets = BadPackets(cell_channels(), seed)
    # Made (and checked undecodable) before the clock starts: on a loaded host the checks would
    # hold the rate below `rate`.
    pool = [packets.packet() for _ in range(int(seconds * rate))]
    bus = lcm.LCM(url)
    per_channel, kinds = {}, dict.fromkeys(PACKET_KINDS, 0)
    n = 0
    print("flooding", flush=True)
    start = time.monotonic()
    while n < len(pool):
        now = time.monotonic()
        if now - start >= seconds:
            break
        due = min(len(pool), int((now - start) * rate))
        while n < due:
            channel, kind, data = pool[n]
            bus.publish(channel, data)
            per_channel[channel] = per_channel.get(channel, 0) + 1
            kinds[kind] += 1
            n += 1
        time.sleep(0.002)
    print(json.dumps({"sent": n, "seconds": time.monotonic() - start, "kinds": kinds,
                      "channels": per_channel}), flush=True)


# ---- a cell whose processes die one at a time ---------------------------------------------------

class Kept(list):
    """Every message, or (record False: a run of 10^6 cycles) only the latest and, of DSA_STATUS,
    the first that carried each alarm bit."""

    def __init__(self, record=True):
        super().__init__()
        self.record = record
        self.first_alarm = {}

    def append(self, msg):
        for bit in (DSA.ALARM_WATCHDOG,):
            if getattr(msg, "alarm", 0) & bit and bit not in self.first_alarm:
                self.first_alarm[bit] = msg
        if self.record or not self:
            super().append(msg)
        else:
            self[-1] = msg


class SplitCell(LockstepCell):
    """LockstepCell with every process in a launch of its own, so that one killed (even the
    emulator, whose exit ends the launch file's launch) leaves the others running; `start_again`
    restarts it. Every DSA_STATUS and DSA_COMMAND is kept (the amplifier's view)."""

    def __init__(self, *args, extra=(), record=True, **kwargs):
        self._extra = list(extra)   # (launch file, process, overrides) started after the cell
        super().__init__(*args, keep_statuses=record, **kwargs)
        self.dsa, self.dsa_commands = Kept(record), Kept(record)
        self.node.subscribe("DSA_STATUS", DSA, self.dsa.append)
        self.node.subscribe("DSA_COMMAND", DSA_CMD, self.dsa_commands.append)
        self.waiting = Waiting(self.node, self.check_alive, lambda: self.dsa[-1].seq if self.dsa else 0)
        for launch_file, process, overrides in self._extra:
            self.start_other(launch_file, process, overrides)

    def _start(self, spec):
        if len(spec.processes) == 1:
            return super()._start(spec)
        for process in spec.processes:
            super()._start(load_launch(self.launch_file, lcm_url=self.url, overrides=self.overrides,
                                       only=[process.name]))

    def start_other(self, launch_file, process, overrides=None):
        """`process` of another launch file on this bus (e.g. the planner of planning.yaml)."""
        spec = load_launch(paths.launch_file(launch_file), lcm_url=self.url,
                           overrides={k: str(v) for k, v in (overrides or {}).items()}, only=[process])
        self.processes.append(process)
        self._others = getattr(self, "_others", {})
        self._others[process] = (launch_file, overrides)
        self._expected_exits.discard(process)
        self._start(spec)

    def restart(self, process):
        """`process` once more (after kill), on the same bus, once it is ready."""
        self.check_alive()   # its end is noted while it was expected
        for launch in self._launches:
            if [c.spec.name for c in launch.children] == [process]:
                launch.requested_stop = True   # that launch ended as asked: no error of check_alive
        if process in getattr(self, "_others", {}):
            launch_file, overrides = self._others[process]
            self.start_other(launch_file, process, overrides)
        else:
            self.start_again(process)

    def wait(self, done, what, timeout=30.0):
        self.waiting.wait(done, what, timeout)

    def dsa_time(self):
        return self.dsa[-1].utime * 1e-6 if self.dsa else 0.0

    def run_for(self, seconds):
        """Until `seconds` more of the emulator's time (its DSA_STATUS) have passed."""
        end = self.dsa_time() + seconds
        self.wait(lambda: self.dsa_time() >= end, "the emulator did not advance")

    def kill(self, process):
        """kill -9 `process` (the cell stays up); its exit code."""
        self.expect_exit(process)
        child = self.child(process)
        child.popen.send_signal(signal.SIGKILL)
        return child.popen.wait(timeout=30)

    def alive(self) -> dict:
        """{process: running?} of the latest run of each process."""
        out = {}
        for name in self.processes:
            try:
                out[name] = self.child(name).popen.poll() is None
            except KeyError:
                out[name] = False
        return out


def cell_overrides(scene="empty_cell", **more):
    values = {"scene_file": paths.scene(scene), "lockstep_timeout_ms": 5}
    values.update(more)
    return values


def joint_motion(cell, seed):
    """A joint target a random distance away, started now; the motion takes about a second."""
    rng = np.random.default_rng(seed)
    q0 = np.array(cell.controller.status.joint_position)
    target = q0 + rng.uniform(-0.4, 0.4, 6)
    return cell.controller.command(CMD.MODE_JOINT_TARGET, joint_target=[float(x) for x in target], speed_scale=0.5)


# ---- the flood ----------------------------------------------------------------------------------

class Recorder:
    """The bus recorded by `tools/workcell log` (workcell_logger, C++: a Python observer dropped a tenth
    of the 1 kHz channels on this host before any flood), read back with workcell.logfile. The
    logger's receive time only splits the run into phases; rates come from the senders' fields."""

    def __init__(self, url, folder):
        self.folder = Path(folder)
        self.tool = subprocess.Popen([sys.executable, "-m", "workcell.cli.log", "flood", "--dir", str(self.folder),
                                      "--lcm-url", url], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=dict(os.environ, WORKCELL_BUILD_DIR=str(paths.build_dir())))
        self.path = Path(self.tool.stdout.readline().strip())
        self.marks = {}   # phase -> wall time (µs) it began

    def mark(self, phase):
        self.marks[phase] = int(time.time() * 1e6)

    def stop(self):
        self.tool.send_signal(signal.SIGINT)
        self.tool.communicate(timeout=30)

    def decoded(self, channels):
        """[(phase, channel, message)] of the logged events that decode as their channel's type."""
        import warnings
        from workcell.logfile import EventReader
        bounds = sorted((t, phase) for phase, t in self.marks.items())
        out = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with EventReader(self.path) as reader:
                for event in reader.events(lambda c: c in channels):
                    phase = None
                    for t, name in bounds:
                        if event.utime >= t:
                            phase = name
                    if phase is None:
                        continue
                    try:
                        out.append((phase, event.channel, lcmtypes.decode(event.data, channels[event.channel])))
                    except ValueError:
                        pass
        return out


@dataclasses.dataclass
class ChannelRate:
    channel: str
    before_hz: float    # messages received per second of the sender's utime
    during_hz: float
    before_seq: float   # fraction of the sender's seq range received
    during_seq: float
    count_before: int

    @property
    def ratio(self):
        return self.during_hz / self.before_hz if self.before_hz else float("nan")


@dataclasses.dataclass
class FloodResult:
    mode: str
    processes: dict          # name -> alive after the flood
    exit_codes: dict         # name -> code on the SIGTERM stop
    rates: list              # ChannelRate per channel as the logger received it (an observer)
    receivers: dict          # "process <- CHANNEL" -> (fraction received before, during), by its own count
    sent: dict               # the flooder's JSON
    refusals: dict           # process -> {channel: n} (stderr) or {"packets_refused": n}
    controller_undecodable: int
    cycles_per_s: tuple      # lockstep: controller cycles per simulated second, before and during
    ticks_without_command: tuple   # SIM_CLOCK.missed_commands during each phase
    late_ticks: tuple        # SIM_CLOCK.late_cycles during each phase (real time: the wall-clock schedule)
    workdir: Path

    @property
    def worst(self):
        """The channel of the lowest during/before rate among those with MIN_MESSAGES before."""
        good = [r for r in self.rates if r.ratio == r.ratio and r.count_before >= MIN_MESSAGES]
        return min(good, key=lambda r: r.ratio) if good else None

    @property
    def worst_receiver(self):
        good = {k: v[1] / v[0] for k, v in self.receivers.items() if v[0] == v[0] and v[0] > 0 and v[1] == v[1]}
        return min(good.items(), key=lambda kv: kv[1]) if good else None

    @property
    def all_alive(self):
        return all(self.processes.values()) and all(c == 0 for c in self.exit_codes.values())


def _rate(messages, seq_step=1):
    """(messages per second of utime, fraction of the seq range received) of one channel's phase."""
    if len(messages) < 3:
        return float("nan"), float("nan")
    utimes = [m.utime for m in messages]
    span = (max(utimes) - min(utimes)) * 1e-6
    seqs = [m.seq for m in messages]
    expected = (max(seqs) - min(seqs)) / seq_step + 1
    return ((len(messages) - 1) / span if span > 0 else float("nan"),
            len(messages) / expected if expected > 0 else float("nan"))


def _stderr_refusals(text):
    return {m.group(2): int(m.group(1)) for m in re.finditer(r"rejected (\d+) packets on (\S+)", text)}


def flood(workdir, mode="lockstep", seconds=10.0, rate=2000, seed=1, before=3.0, with_planner=True):
    """A lockstep or real-time cell (rt_controller, sim_bridge, with_planner: the planner node of
    launch/planning.yaml) holding the arm, `before` s recorded, then `seconds` of bad packets at
    `rate`/s on every channel of docs/channels.md from another process; the figures of FloodResult."""
    channels = cell_channels()
    workdir = Path(workdir)
    extra = [("planning", "planner", {})] if with_planner else []
    overrides = cell_overrides(mode=mode, lockstep_timeout_ms=100 if mode == "lockstep" else 5,
                               max_speed=1 if mode == "lockstep" else 0)
    with SplitCell(overrides=overrides, workdir=workdir, extra=extra) as cell:
        cell.controller.wait_ready()
        recorder = Recorder(cell.url, workdir)
        cell.run_for(0.5)   # the logger listens
        recorder.mark("before")
        cell.run_for(before)
        worker = subprocess.Popen([sys.executable, str(THIS), "--flood-worker", cell.url, str(seconds), str(rate),
                                   str(seed)], stdout=subprocess.PIPE, text=True,
                                  env=dict(os.environ, WORKCELL_BUILD_DIR=str(paths.build_dir())))
        worker.stdout.readline()   # "flooding"
        recorder.mark("during")
        sent = json.loads(worker.stdout.readline())
        recorder.mark("after")
        worker.wait(timeout=30)
        cell.run_for(0.3)
        recorder.stop()
        alive = cell.alive()
        messages = recorder.decoded(channels)
        statuses = [m for p, c, m in messages if c == "NODE_STATUS"]
        cell.close()
        exit_codes = {name: cell.child(name).popen.returncode for name in cell.processes}
        refusals = {name: _stderr_refusals(cell.output(name)) for name in ("rt_controller", "sim_bridge")}
        for s in statuses:
            if s.name != "cell":
                refusals[s.name] = {"packets_refused": s.packets_refused}
    by = {}
    for phase, channel, msg in messages:
        by.setdefault((phase, channel), []).append(msg)
    rates = []
    for channel in sorted(channels):
        if channel in ("NODE_STATUS",):   # several senders on one channel: per-sender seq
            continue
        step = 10 if channel == "CONTROLLER_STATUS" else 1
        b = by.get(("before", channel), [])
        d = by.get(("during", channel), [])
        if len(b) < 3 or not hasattr(b[0], "seq") or not hasattr(b[0], "utime"):
            continue
        (bh, bs), (dh, ds) = _rate(b, step), _rate(d, step)
        rates.append(ChannelRate(channel, bh, dh, bs, ds, len(b)))
    receivers = {}

    def fraction(msgs, got, of):
        """Δgot / Δof between the first and last message of a phase."""
        if len(msgs) < 2 or of(msgs[-1]) == of(msgs[0]):
            return float("nan")
        return (got(msgs[-1]) - got(msgs[0])) / (of(msgs[-1]) - of(msgs[0]))

    for name, channel, got, of in (
            ("rt_controller <- DSA_STATUS", "CONTROLLER_STATUS", lambda m: m.cycles, lambda m: m.seq),
            ("sim_bridge <- DSA_COMMAND", "SIM_CLOCK", lambda m: m.seq - m.missed_commands, lambda m: m.seq)):
        receivers[name] = tuple(fraction(by.get((phase, channel), []), got, of) for phase in ("before", "during"))
    for node in sorted({m.name for p, c, m in messages if c == "NODE_STATUS"} - {"cell"}):
        per = {phase: [m for p, c, m in messages if c == "NODE_STATUS" and p == phase and m.name == node]
               for phase in ("before", "during")}
        if any(m.messages_lost for v in per.values() for m in v):
            receivers[f"{node} <- its inputs"] = tuple(
                fraction(per[ph], lambda m: m.messages_handled, lambda m: m.messages_handled + m.messages_lost)
                for ph in ("before", "during"))
    cycles, missed, late = [], [], []
    for phase in ("before", "during"):
        cs = by.get((phase, "CONTROLLER_STATUS"), [])
        span = (cs[-1].utime - cs[0].utime) * 1e-6 if len(cs) > 1 else 0.0
        cycles.append((cs[-1].cycles - cs[0].cycles) / span if span > 0 else float("nan"))
        clocks = by.get((phase, "SIM_CLOCK"), [])
        missed.append(clocks[-1].missed_commands - clocks[0].missed_commands if len(clocks) > 1 else 0)
        late.append(clocks[-1].late_cycles - clocks[0].late_cycles if len(clocks) > 1 else 0)
    undecodable = [m.undecodable_packets for p, c, m in messages if c == "CONTROLLER_STATUS"]
    return FloodResult(mode, alive, exit_codes, rates, receivers, sent, refusals, max(undecodable or [0]),
                       tuple(cycles), tuple(missed), tuple(late), workdir)


def flood_text(r: FloodResult) -> str:
    parts = ["every process alive" if r.all_alive else
             "DEAD: " + ", ".join(f"{n} (exit {r.exit_codes.get(n)})" for n, a in r.processes.items()
                                  if not a or r.exit_codes.get(n))]
    for name, (b, d) in r.receivers.items():
        parts.append(f"{name}: {d * 100:.2f} % received (before {b * 100:.2f} %)")
    if r.mode == "lockstep" and r.cycles_per_s[0] == r.cycles_per_s[0]:
        parts.append(f"controller {r.cycles_per_s[1]:.0f} cycles/sim s (before {r.cycles_per_s[0]:.0f}), "
                     f"{r.ticks_without_command[1]} ticks without a command")
    if r.late_ticks != (0, 0):
        parts.append(f"sim_bridge late ticks {r.late_ticks[1]} (before {r.late_ticks[0]})")
    worst = r.worst
    if worst:
        parts.append(f"an observer's (the logger's) view: lowest rate {worst.ratio * 100:.1f} % of before ({worst.channel}, of "
                     f"{sum(x.count_before >= MIN_MESSAGES for x in r.rates)} channels)")
    parts.append(f"{r.sent['sent']} bad packets sent ({r.sent['sent'] / r.sent['seconds']:.0f}/s), refusals reported: " + ", ".join(
        f"{name} {sum(per.values())}" for name, per in r.refusals.items())
        + (f" (CONTROLLER_STATUS.undecodable_packets {r.controller_undecodable})" if r.controller_undecodable else ""))
    return "; ".join(parts)


def flood_ok(r: FloodResult) -> bool:
    """Every process alive and stopped cleanly, and each receiver's own count (of its sender's seq)
    during the flood >= 99 % of before. The logger's per-channel view is printed, not judged: on
    this shared host it drops 5-20 % of the 1 kHz channels with no flood at all, so it measures
    the observer, not the cell."""
    receivers = [d >= 0.99 * b for b, d in r.receivers.values() if b == b]
    return bool(r.all_alive and receivers and all(receivers))


# ---- kill -9: the controller --------------------------------------------------------------------

@dataclasses.dataclass
class ControllerKill:
    stop_cycles: int         # cycles without a command from the controller's death to SERVO_ALARM, brakes on
    moved_before_rearm: float  # rad (motor side / gear: joint), after the restart, before the re-arm
    stayed_stopped: bool     # the new controller's state STOPPED until the re-arm
    rearmed: bool            # servo on again after the explicit alarm_reset
    sessions: tuple          # (armed session before, after the re-arm); 0: no sessions in the build


def kill_controller(cell, rng, gear):
    """One kill -9 of rt_controller at a random moment of a motion; the amplifier's view."""
    joint_motion(cell, rng.randrange(1 << 30))
    cell.run_for(rng.uniform(0.02, 0.6))
    armed_before, missed_before = cell.dsa[-1].armed_session, cell.dsa[-1].missed_commands
    since = len(cell.dsa)
    cell.kill("rt_controller")
    cell.wait(lambda: cell.dsa[-1].servo_state == DSA.SERVO_ALARM and not any(cell.dsa[-1].brake_released),
              "the amplifier's stop after the controller died")
    stopped = next(s for s in cell.dsa[since:] if s.servo_state == DSA.SERVO_ALARM and not any(s.brake_released))
    # The amplifier's own count of cycles without a command (DSA_STATUS.missed_commands) from the
    # controller's death to the stop: a packet this observer dropped does not stretch it. Without
    # that count (an older amplifier), the seq from the last DSA_COMMAND this observer saw.
    if stopped.armed_session:
        stop_cycles = stopped.missed_commands - missed_before
    else:
        stop_cycles = stopped.seq - cell.dsa_commands[-1].status_seq
    cell.restart("rt_controller")
    first = len(cell.dsa)
    cell.controller.status = None
    cell.controller.wait_ready(settle=0.0)
    cell.run_for(0.3)
    at_restart = np.array(cell.dsa[first].motor_position) / gear
    moved = float(max(np.max(np.abs(np.array(s.motor_position) / gear - at_restart)) for s in cell.dsa[first:]))
    still = cell.controller.status.state == STATUS.STATE_STOPPED and cell.dsa[-1].servo_state != DSA.SERVO_ON
    cell.controller.command(CMD.MODE_HOLD, alarm_reset=True)
    cell.run_for(0.3)
    rearmed = cell.dsa[-1].servo_state == DSA.SERVO_ON and cell.controller.status.state != STATUS.STATE_STOPPED
    return ControllerKill(stop_cycles, moved, still, rearmed, (armed_before, cell.dsa[-1].armed_session))


# ---- kill -9: the emulator ----------------------------------------------------------------------

@dataclasses.dataclass
class EmulatorKill:
    controller_alive: bool
    reference_jump: float    # rad: |reference - measured| at the new emulator's first statuses
    peak_speed: float        # rad/s, joints, in the 0.5 s after the restart
    stopped_for_reset: bool  # the controller stopped and says why (boot_id handling), reset needed
    safety_text: str
    rearmed: bool            # after the operator's alarm_reset: servo on, the controller holds
    moved_after_reset: float  # rad, joints, in the 0.3 s after the reset (a jump would show here)


def kill_emulator(cell, rng):
    joint_motion(cell, rng.randrange(1 << 30))
    cell.run_for(rng.uniform(0.02, 0.6))
    cell.kill("sim_bridge")
    cell.dsa.clear()
    cell.restart("sim_bridge")
    first = len(cell.controller.statuses)
    cell.run_for(0.5)
    alive = cell.child("rt_controller").popen.poll() is None
    def new_run():
        """The statuses of the new emulator's cycles: those after the seq went back (statuses of
        the old run may still have been on their way when `first` was taken)."""
        tail = cell.controller.statuses[first - 1:] if first else cell.controller.statuses
        for i in range(1, len(tail)):
            if tail[i].seq < tail[i - 1].seq:
                return tail[i:]
        return []

    cell.wait(lambda: len(new_run()) > 3, "CONTROLLER_STATUS after the emulator's restart")
    after = new_run()
    jump = max(float(np.max(np.abs(np.array(s.joint_reference) - np.array(s.joint_position)))) for s in after[:5])
    speed = max(float(np.max(np.abs(s.joint_velocity))) for s in after)
    stopped = after[-1].state == STATUS.STATE_STOPPED
    text = after[-1].safety_text
    at_reset = np.array(after[-1].joint_position)
    mark = len(cell.controller.statuses)
    cell.controller.command(CMD.MODE_HOLD, alarm_reset=True)
    cell.run_for(0.3)
    moved = max(float(np.max(np.abs(np.array(s.joint_position) - at_reset))) for s in cell.controller.statuses[mark:])
    rearmed = cell.dsa[-1].servo_state == DSA.SERVO_ON and cell.controller.status.state != STATUS.STATE_STOPPED
    return EmulatorKill(alive, jump, speed, stopped, text, rearmed, moved)


# ---- kill -9: a Python node ---------------------------------------------------------------------

def plan_request(seq, start, goal):
    r = lcmtypes.plan_request_t()
    r.utime, r.seq, r.num_joints = 0, seq, len(start)
    r.start_position, r.start_velocity = [float(x) for x in start], [0.0] * len(start)
    r.goal_type, r.goal_position = lcmtypes.plan_request_t.GOAL_JOINT, [float(x) for x in goal]
    r.goal_pose = lcmtypes.pose_t()
    r.goal_pose.orientation = [1.0, 0.0, 0.0, 0.0]
    r.num_waypoints, r.waypoints, r.planner = 0, [], "cfs"
    r.horizon_steps, r.duration, r.d_min, r.time_limit, r.max_iterations = 20, 0.0, 0.0, 0.0, 0
    return r


@dataclasses.dataclass
class NodeKill:
    cell_held: bool          # the amplifier stayed on and the controller did not stop
    answered_after: bool     # the restarted planner answered a request


def kill_planner(cell, rng, seq):
    """kill -9 the planner while it plans (or just after), restart it, ask it again."""
    results = {}
    sub = cell.node.subscribe("PLAN_RESULT", lcmtypes.plan_result_t, lambda m: results.__setitem__(m.request_seq, m))
    try:
        q = np.array(cell.controller.status.joint_position)
        cell.node.publish("PLAN_REQUEST", plan_request(seq, q, q + 0.3))
        cell.run_for(rng.uniform(0.0, 0.3))
        cell.kill("planner")
        first = len(cell.dsa)
        cell.restart("planner")
        cell.node.publish("PLAN_REQUEST", plan_request(seq + 1, q, q + 0.2))
        cell.wait(lambda: seq + 1 in results, "the restarted planner's PLAN_RESULT", timeout=60)
        held = all(s.servo_state == DSA.SERVO_ON for s in cell.dsa[first:]) and \
            cell.controller.status.state != STATUS.STATE_STOPPED
        return NodeKill(held, True)
    finally:
        cell.node.unsubscribe(sub)


# ---- kill -9: the logger (workcell_logger) ------------------------------------------------------

@dataclasses.dataclass
class LoggerKill:
    events: int
    truncated: bool          # a cut last event, reported by workcell.logfile
    skipped_bytes: int       # bytes between events that were no event (corruption): must be 0
    seq_gaps: int            # DSA_STATUS seq missing inside the log (lost, not cut): must be 0
    undecodable: int         # whole events that do not decode as their channel's type
    unwritten: int           # DSA_STATUS cycles after the last one in the file, up to the kill:
                             # what sat in the logger's write queue and died with it


def _children(pid):
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def kill_logger(cell, rng, folder):
    """`tools/workcell log` (python -m workcell.cli.log) on the cell's bus; at a random moment
    the logger itself (workcell_logger) gets kill -9; the file is read back with workcell.logfile,
    its types events too."""
    from workcell import logtypes
    from workcell.logfile import EventReader
    import warnings
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tool = subprocess.Popen([sys.executable, "-m", "workcell.cli.log", "kill", "--dir", str(folder),
                             "--lcm-url", cell.url, "--channels", "DSA_STATUS|CONTROLLER_STATUS|FT_WRENCH"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, WORKCELL_BUILD_DIR=str(paths.build_dir())))
    log = Path(tool.stdout.readline().strip())
    try:
        cell.wait(lambda: log.exists() and log.stat().st_size > 0, "the logger's first event")
        cell.run_for(rng.uniform(0.05, 1.0))
        logger = next(iter(_children(tool.pid)), None)
        if logger is None:
            raise CellError("no workcell_logger under workcell log")
        at_kill = cell.dsa[-1].seq
        os.kill(logger, signal.SIGKILL)
        tool.communicate(timeout=30)
    finally:
        if tool.poll() is None:
            tool.kill()
            tool.wait()
    channels = cell_channels()
    seqs, undecodable = [], 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with EventReader(log) as reader:
            events = 0
            for event in reader.events():
                events += 1
                try:
                    if event.channel == logtypes.TYPES_CHANNEL:
                        logtypes.decode_types_event(event.data)
                        continue
                    msg = lcmtypes.decode(event.data, channels[event.channel])
                except ValueError:
                    undecodable += 1
                    continue
                if event.channel == "DSA_STATUS":
                    seqs.append(msg.seq)
            truncated, skipped = reader.truncated, reader.skipped_bytes
    gaps = sum(b - a - 1 for a, b in zip(seqs, seqs[1:]) if b > a + 1)
    return LoggerKill(events, truncated, skipped, gaps, undecodable, max(0, at_kill - (seqs[-1] if seqs else 0)))


# ---- kill -9: the tools' file writers -----------------------------------------------------------

# Each writer: Python run in a child that writes one file the way the tool does (FILE in DIR).
# The file is written twice: once whole (the old file), then again with other content while the
# child is killed: at a random byte of what it writes (RLIMIT_FSIZE: the kernel ends it with
# SIGXFSZ at that byte, in the middle of whatever file it is writing — the worst moment for a
# kill), or by SIGKILL at a random moment. Either way the file must then be the old one or the new.
WRITERS = {
    "skill model (tools/workcell learn)": ("model.yaml", """
import numpy as np
from pathlib import Path
from workcell.learning.skill_model import SkillModel
k, dim = 8, 6
rng = np.random.default_rng(VERSION)
a = rng.normal(size=(k, dim, dim))
SkillModel(name="insertion", frame="tcp", variable_names=tuple(f"v{i}" for i in range(dim)), input_dim=3,
           weights=np.full(k, 1.0 / k), means=rng.normal(size=(k, dim)),
           covariances=a @ a.transpose(0, 2, 1) + np.eye(dim), seq=VERSION).save(Path(DIR) / "model.yaml")
"""),
    "demonstration index (tools/workcell demonstrate)": ("index.yaml", """
from pathlib import Path
from workcell.demonstration.generate import IndexWriter
w = IndexWriter(Path(DIR), {"format": "workcell demonstration set", "seed": VERSION})
w.entries = {("insertion", i): {"file": f"insertion-{i:03d}.lcmlog", "task": "insertion", "seed": VERSION * 1000 + i,
                                "demonstration": i} for i in range(300)}
w.write()
"""),
    "grasp templates (tools/workcell grasp templates)": ("templates.yaml", """
from pathlib import Path
from workcell.grasping.templates import default_library
lib = default_library()
lib.save(Path(DIR) / "templates.yaml")
"""),
}


def check_file(path):
    """'' if `path` reads back as YAML, else why not (what a reader of the file would meet)."""
    import yaml
    try:
        yaml.safe_load(Path(path).read_text())
    except Exception as error:   # any failure to read it back is the finding
        return f"{type(error).__name__}: {str(error).splitlines()[0]}"
    return "reads as YAML"


def _run_writer(script, folder, version, limit=None, kill_after=None):
    # Python ignores SIGXFSZ (a write past the limit then fails with EFBIG); the default action
    # back makes the kernel kill the writer at that byte, as kill -9 would.
    code = "import signal; signal.signal(signal.SIGXFSZ, signal.SIG_DFL)\n" + \
        script.replace("DIR", repr(str(folder))).replace("VERSION", str(int(version)))

    def limit_size():
        if limit is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=limit_size,
                            env=dict(os.environ, PYTHONDONTWRITEBYTECODE="1",
                                     WORKCELL_BUILD_DIR=str(paths.build_dir())))
    if kill_after is not None:
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=kill_after)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err.decode(errors="replace")


@dataclasses.dataclass
class WriterKill:
    writer: str
    how: str                 # "SIGXFSZ at byte N" or "SIGKILL after T s"
    killed: bool             # the child died of the signal (not finished first)
    outcome: str             # "old", "new" or the corruption found
    corrupt: bool


_WRITTEN = {}


def written(name, folder, version):
    """The bytes writer `name` writes for `version` (each writer is deterministic), written once."""
    key = (name, version)
    if key not in _WRITTEN:
        filename, script = WRITERS[name]
        d = Path(folder) / f"{_slug(name)}-v{version}"
        d.mkdir(parents=True, exist_ok=True)
        code, err = _run_writer(script, d, version)
        if code != 0:
            raise RuntimeError(f"{name}: the writer failed: {(err.strip().splitlines() or [code])[-1]}")
        _WRITTEN[key] = (d / filename).read_bytes()
    return _WRITTEN[key]


def _slug(name):
    return re.sub(r"[^a-z]+", "_", name.split(" (")[0])


def kill_writer(name, folder, rng, index):
    """Writer `name`'s file in place (version 1), then written again (version 2) by a child that is
    killed at a random byte of what it writes (odd runs) or at a random moment (even runs)."""
    filename, script = WRITERS[name]
    old, new = written(name, folder, 1), written(name, folder, 2)
    here = Path(folder) / f"{_slug(name)}-{index}"
    here.mkdir(parents=True, exist_ok=True)
    path = here / filename
    path.write_bytes(old)
    if index % 2:
        limit = rng.randint(1, max(1, len(new) - 1))
        how = f"SIGXFSZ at byte {limit} of {len(new)}"
        code, _ = _run_writer(script, here, 2, limit=limit)
        killed = code == -signal.SIGXFSZ
    else:
        after = rng.uniform(0.0, 1.5)
        how = f"SIGKILL after {after:.2f} s"
        code, _ = _run_writer(script, here, 2, kill_after=after)
        killed = code == -signal.SIGKILL
    now = path.read_bytes() if path.exists() else None
    if now == old:
        outcome = "old"
    elif now == new:
        outcome = "new"
    elif now is None:
        outcome = "no file at all"
    else:
        outcome = f"partial file of {len(now)} of {len(new)} bytes ({check_file(path)})"
    return WriterKill(name, how, killed, outcome, outcome not in ("old", "new"))


def _payload_reason(path):
    """'' when `path` is a whole payload file of ft_calibrate (every key, the last one too)."""
    from workcell.trials.payload import Payload
    try:
        Payload.load(path)
        text = Path(path).read_text()
    except Exception as error:   # what the next force trial would meet
        return f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
    return "" if re.search(r"^poses: \d+\n\Z", text, re.M) else "cut before its last line (poses)"


def kill_ft_calibrate(cell, folder, rng, index):
    """The C++ writer: ft_calibrate (the payload file rt_controller loads) through the running
    cell, its output file in place from a whole run, then a run killed by the kernel at a random
    byte of what it writes (RLIMIT_FSIZE, SIGXFSZ's default action). Its numbers differ a little
    from run to run (the sensor noise), so "new" is a payload file that reads back whole."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"payload-{index}.yaml"
    command = [str(paths.binary_path("rt_controller", "ft_calibrate")), "--output", str(path), "--lcm-url", cell.url,
               "--settle", "0.5", "--average", "0.3"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        raise RuntimeError(f"ft_calibrate failed: {(done.stderr or done.stdout).strip()[-200:]}")
    old = path.read_bytes()
    limit = rng.randint(1, len(old) - 1)

    def limit_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    done = subprocess.run(command, capture_output=True, text=True, timeout=300, preexec_fn=limit_size)
    killed = done.returncode == -signal.SIGXFSZ
    now = path.read_bytes() if path.exists() else None
    if now == old:
        outcome = "old"
    elif now is None:
        outcome = "no file at all"
    else:
        reason = _payload_reason(path)
        outcome = "new" if not reason else f"partial file of {len(now)} bytes ({reason})"
    return WriterKill("payload (ft_calibrate, C++)", f"SIGXFSZ at byte {limit} of {len(old)}", killed, outcome,
                      outcome not in ("old", "new"))


# ---- the rows whose features other parts of the build bring -------------------------------------

FUZZ_BUILD = ROOT / "build-fuzz"


def fuzz_row():
    """(measured, note, met) from the latest run of each target of `tools/workcell fuzz`: its
    output, which the fuzz runner keeps in build-fuzz/logs/NAME.log, read by the runner's own
    parser (workcell.cli.fuzz.parse: libFuzzer's final statistics, artifacts, sanitizer reports)."""
    if not (ROOT / "fuzz").is_dir():
        return ("not built", "no fuzz/ targets in the checkout", None)
    logs = sorted((FUZZ_BUILD / "logs").glob("*.log")) if (FUZZ_BUILD / "logs").is_dir() else []
    if not logs:
        return ("no run to read", "run tools/workcell fuzz [--seconds S] first", None)
    from workcell.cli.fuzz import parse
    outcomes = [parse(log.stem, log.read_text(errors="replace"), 0, 0.0) for log in logs]
    decoders = [o for o in outcomes if o.name.startswith("decode_")] or outcomes
    fewest = min(decoders, key=lambda o: o.executions)
    crashes = sum(o.crashes for o in outcomes)
    reports = sum(o.sanitizer_reports for o in outcomes)
    newest = max(log.stat().st_mtime for log in logs)
    age = (time.time() - newest) / 3600
    return (f"{len(outcomes)} targets ({len(decoders)} message decoders): fewest executions per decoder "
            f"{fewest.executions:.2e} ({fewest.name}), {crashes} crashes, {reports} sanitizer reports"
            + "".join(f"; {o.name}: {o.crashes} crash(es), {o.sanitizer_reports} report(s)"
                      for o in outcomes if o.crashes or o.sanitizer_reports),
            f"build-fuzz/logs/, the newest {age:.1f} h old", fewest.executions >= 1e7 and crashes == 0 and reports == 0)


def sim_help() -> str:
    return subprocess.run([str(paths.binary_path("sim_bridge")), "--help"], capture_output=True, text=True).stdout


def amplifier_has(alarm_name) -> bool:
    """Whether the emulated amplifier raises an alarm bit (by its source: the bit is defined in the
    message type whether or not anything raises it)."""
    sources = (ROOT / "sim_bridge" / "src").rglob("*.[ch]pp")
    return any(alarm_name in p.read_text(errors="replace") for p in sources)


def foreign_stream(workdir, seconds=0.5):
    """While the cell holds, a second session's 1 N·m on motor 1 for `seconds` of the emulator's
    time, one command per DSA_STATUS; (foreign_commands counted, joint 1 moved rad, armed session)."""
    model = _core.RobotModel.load_default()
    gear = np.array(model.gear_ratio)
    with SplitCell(overrides=cell_overrides(), workdir=workdir) as cell:
        cell.controller.wait_ready(settle=0.5)
        start = cell.dsa[-1]
        own = cell.controller.status.session
        session = random.Random(7).randrange(1, 1 << 63)
        while session == own:
            session += 1
        end = start.utime + int(seconds * 1e6)
        answered = set()

        def answer(msg):
            if msg.utime <= end and msg.seq not in answered:
                answered.add(msg.seq)
                c = DSA_CMD()
                c.utime, c.seq, c.status_seq, c.session = msg.utime, msg.seq, msg.seq, session
                c.num_axes, c.mode = 6, DSA_CMD.MODE_TORQUE
                c.motor_torque = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
                c.motor_current = [0.0] * 6
                c.motor_position_reference = list(msg.motor_position)
                c.servo_on, c.brake_release, c.alarm_reset = True, [True] * 6, False
                cell.node.publish("DSA_COMMAND", c)

        sub = cell.node.subscribe("DSA_STATUS", DSA, answer)
        cell.run_for(seconds + 0.5)
        cell.node.unsubscribe(sub)
        after = [s for s in cell.dsa if s.seq >= start.seq]
        q1 = [s.motor_position[0] / gear[0] for s in after]
        moved = max(abs(q - q1[0]) for q in q1)
        counted = after[-1].foreign_commands - start.foreign_commands
        return len(answered), counted, moved, after[-1].armed_session


def drive_amplifier(torque, hold_reference, seconds=2.0):
    """sim_bridge alone in lockstep, armed by this master (a session of its own): `torque` N·m on
    motor 1 from cycle 50 on; the reference in each command is where the motor will be (overspeed
    run) or, with `hold_reference`, where it was at cycle 50 (following-error run). Every
    DSA_STATUS and the reference each answered with."""
    url = private_url()
    bus = lcm.LCM(url)
    session = random.Random(11).randrange(1, 1 << 63)
    statuses, references = [], {}
    held = []

    def on_status(_, data):
        s = lcmtypes.decode(data, DSA)
        statuses.append(s)
        if s.seq == 50:
            held.append(list(s.motor_position))
        reference = held[0] if hold_reference and held else \
            [p + v * 0.001 for p, v in zip(s.motor_position, s.motor_velocity)]
        references[s.seq] = reference
        c = DSA_CMD()
        c.utime, c.seq, c.status_seq, c.session = s.utime, s.seq, s.seq, session
        c.num_axes, c.mode = 6, DSA_CMD.MODE_TORQUE
        c.motor_torque = [torque if s.seq >= 50 else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        c.motor_current = [0.0] * 6
        c.motor_position_reference = [float(x) for x in reference]
        c.servo_on, c.brake_release, c.alarm_reset = True, [True] * 6, False
        bus.publish("DSA_COMMAND", c.encode())

    bus.subscribe("DSA_STATUS", on_status)
    proc = subprocess.Popen([str(paths.binary_path("sim_bridge")), "--scene", str(paths.scene("empty_cell")),
                             "--mode", "lockstep", "--duration", str(seconds), "--lcm-url", url,
                             "--lockstep-timeout-ms", "2000"], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        bus.handle_timeout(50)
    if proc.poll() is None:
        proc.kill()
    proc.communicate()
    return statuses, references


@dataclasses.dataclass
class Protection:
    alarm: str               # the alarm's name
    level: float             # the trip level the amplifier states in its alarm_text (nan: no alarm)
    crossed: object          # the cycle whose status first shows the quantity beyond the level
    tripped: object          # the cycle whose status carries the alarm
    peak: float
    text: str

    @property
    def cycles(self):
        return None if self.crossed is None or self.tripped is None else self.tripped - self.crossed


def overspeed():
    """Full torque on motor 1, nothing holding it back: joint 1 speeds up through the
    amplifier's overspeed level; the level is the one its alarm_text states."""
    model = _core.RobotModel.load_default()
    gear = float(model.gear_ratio[0])
    statuses, _ = drive_amplifier(float(model.motor_torque_limit[0]), hold_reference=False)
    alarmed = next((s for s in statuses if s.alarm & DSA.ALARM_OVERSPEED), None)
    speed = lambda s: abs(s.motor_velocity[0]) / gear   # noqa: E731
    m = re.search(r"trips above ([-+0-9.e]+)", alarmed.alarm_text) if alarmed else None
    level = float(m.group(1)) if m else float("nan")
    crossed = next((s.seq for s in statuses if speed(s) > level), None) if m else None
    return Protection("ALARM_OVERSPEED", level, crossed, alarmed.seq if alarmed else None,
                      max(map(speed, statuses), default=0.0), alarmed.alarm_text if alarmed else "")


def following_error():
    """A small torque on motor 1 while the reference stays where the motor was: the error grows
    through the amplifier's following-error limit (motor rad, as its alarm_text states)."""
    statuses, references = drive_amplifier(2.0, hold_reference=True)
    alarmed = next((s for s in statuses if s.alarm & DSA.ALARM_FOLLOWING_ERROR), None)
    error = lambda s: abs(s.motor_position[0] - references[s.seq][0]) if s.seq in references else 0.0   # noqa: E731
    m = re.search(r"limit ([-+0-9.e]+) rad", alarmed.alarm_text) if alarmed else None
    level = float(m.group(1)) if m else float("nan")
    # The amplifier compares a status's position with the reference of the command applied in
    # that cycle: the one answering the status before.
    crossed = None
    for prev, s in zip(statuses, statuses[1:]):
        if m and prev.seq in references and abs(s.motor_position[0] - references[prev.seq][0]) > level:
            crossed = s.seq
            break
    return Protection("ALARM_FOLLOWING_ERROR", level, crossed, alarmed.seq if alarmed else None,
                      max(map(error, statuses), default=0.0), alarmed.alarm_text if alarmed else "")


def trajectory_command(knots):
    traj = lcmtypes.joint_trajectory_t()
    traj.num_joints, traj.num_knots = 6, knots
    traj.joint_names = [f"joint_{i}" for i in range(1, 7)]
    traj.time_from_start = [0.01 * (i + 1) for i in range(knots)]
    traj.positions = traj.velocities = traj.accelerations = [[0.0] * 6] * knots
    c = CMD()
    c.mode, c.speed_scale, c.trajectory = CMD.MODE_JOINT_TRAJECTORY, 1.0, traj
    return c


def knots_for(size):
    """The trajectory knots whose command encodes to about `size` bytes."""
    base, per = len(trajectory_command(1).encode()), len(trajectory_command(2).encode()) - len(trajectory_command(1).encode())
    return max(1, (size - base) // per + 1)


@dataclasses.dataclass
class Oversize:
    client_limit: int        # bytes: what ControllerClient refuses above
    controller_limit: int    # bytes: what the controller's own URL carries (bus.message_size_limit)
    outcomes: list           # (bytes, "refused: reason" | "answered: taken/refused" | "LOST without a word")


def oversize(workdir, repeats=3):
    """Commands around the limits through the cell's ControllerClient: each is refused at the
    sender, or reaches the controller and is answered; one that is neither is a silent loss. The
    one just below the limit goes `repeats` times (it is the one a loaded receiver may lose)."""
    from workcell.bus import message_size_limit
    with SplitCell(overrides=cell_overrides(), workdir=workdir) as cell:
        cell.controller.wait_ready()
        client = cell.controller
        if not hasattr(client, "message_limit"):
            return None
        client_limit = client.message_limit.size
        controller_limit = message_size_limit(cell.url).size
        outcomes = []
        sizes = sorted({controller_limit // 2, controller_limit + 4096, client_limit + 4096, 5000 * 152}
                       | {controller_limit - 4096}) + [controller_limit - 4096] * (repeats - 1)
        for size in sizes:
            c = trajectory_command(knots_for(size))
            try:
                data = client.prepare(c)
            except CellError as error:
                outcomes.append((len(c.encode()), f"refused at the sender: {error}"))
                continue
            cell.node.lc.publish("CONTROLLER_COMMAND", data)
            # An answer within 2 s of the controller's time and 3 s of the wall clock (a big
            # trajectory is decoded and checked off the servo thread), else it was lost.
            wall = time.monotonic() + 3.0
            end = cell.dsa_time() + 2.0
            cell.wait(lambda: c.seq in (client.status.command_seq, client.status.rejected_seq)
                      or (cell.dsa_time() >= end and time.monotonic() >= wall), "the controller's answer")
            s = client.status
            if c.seq == s.command_seq:
                outcomes.append((len(data), "answered: taken"))
            elif c.seq == s.rejected_seq:
                outcomes.append((len(data), f"answered: refused ({s.rejection[:60]})"))
            else:
                outcomes.append((len(data), "LOST without a word"))
            cell.controller.command(CMD.MODE_HOLD)
        return Oversize(client_limit, controller_limit, outcomes)


# ---- the table ----------------------------------------------------------------------------------

@dataclasses.dataclass
class Row:
    figure: str
    goal: str
    measured: str
    met: object              # True, False, or None (not built / not measured)
    command: str


def table(rows, out=sys.stdout):
    widths = [max(len(r[i]) for r in [("figure", "goal", "measured", "met")] + [
        (r.figure, r.goal, r.measured, _met(r.met)) for r in rows]) for i in range(4)]
    widths[2] = min(widths[2], 110)
    line = "| " + " | ".join("{:<%d}" % w for w in widths) + " |"
    print(line.format("figure", "goal", "measured", "met"), file=out)
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|", file=out)
    for r in rows:
        print(line.format(r.figure, r.goal, r.measured, _met(r.met)), file=out)
    print("\nthe command of each row:", file=out)
    for r in rows:
        print(f"  {r.figure}: {r.command}", file=out)


def _met(met):
    return {True: "yes", False: "NO", None: "-"}[met]


def main(argv=None):
    parser = argparse.ArgumentParser(prog="tools/workcell bench reliability", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (the default of `bench all`)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--kills", type=int, help="kills per process (default 30, quick 3)")
    parser.add_argument("--flood-seconds", type=float, help="seconds of flood per cell (default 10, quick 3)")
    parser.add_argument("--flood-rate", type=int, default=2000, help="bad packets per second (default 2000)")
    parser.add_argument("--loss-cycles", type=int, help="lockstep cycles of the 5 %% loss run (default 10^6, quick 2*10^4)")
    parser.add_argument("--only", help="comma-separated rows: fuzz,flood,foreign,overspeed,kill,loss,oversize")
    parser.add_argument("--workdir", help="where the processes' output goes (default: a temporary folder)")
    parser.add_argument("--flood-worker", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.flood_worker:
        url, seconds, rate, seed = args.flood_worker
        flood_worker(url, float(seconds), int(rate), int(seed))
        return 0
    kills = args.kills if args.kills is not None else (3 if args.quick else 30)
    seconds = args.flood_seconds if args.flood_seconds is not None else (3.0 if args.quick else 10.0)
    loss_cycles = args.loss_cycles or (20_000 if args.quick else 1_000_000)
    only = set((args.only or "fuzz,flood,foreign,overspeed,kill,loss,oversize").split(","))
    size_args = ("--quick",) if args.quick else ()
    with contextlib.ExitStack() as stack:
        workdir = Path(args.workdir) if args.workdir else Path(stack.enter_context(tempfile.TemporaryDirectory()))
        rows = []
        run = lambda name, fn: rows.extend(_guarded(name, fn))   # noqa: E731
        if "fuzz" in only:
            run("fuzzing", lambda: [_fuzz()])
        if "flood" in only:
            run("flood", lambda: _flood_rows(workdir, seconds, args.flood_rate, args.seed, size_args))
        if "foreign" in only:
            run("foreign DSA_COMMAND stream", lambda: [_foreign(workdir)])
        if "overspeed" in only:
            run("overspeed / following error", _protection_rows)
        if "kill" in only:
            run("kill -9", lambda: _kill_rows(workdir, kills, args.seed, size_args))
        if "loss" in only:
            run("5 % loss", lambda: [_loss(workdir, loss_cycles, args.seed)])
        if "oversize" in only:
            run("oversize command", lambda: [_oversize(workdir, 3 if args.quick else 10)])
        print(f"\nreliability ({'quick' if args.quick else 'full'} sizes: {kills} kills per process, "
              f"{seconds:g} s floods at {args.flood_rate}/s, seed {args.seed})\n")
        table(rows)
    return 0


def _guarded(name, fn):
    """A row that failed to measure is a row that says why (the table still prints)."""
    try:
        return fn()
    except Exception as error:   # the table must say what broke, not end the run
        return [Row(name, "", f"could not be measured: {type(error).__name__}: {str(error)[:300]}", False, "")]


def _fuzz():
    measured, note, met = fuzz_row()
    return Row("fuzzing: executions per decoder, crashes, sanitizer reports", ">= 10^7, 0, 0",
               measured + (f" ({note})" if note else ""), met, "tools/workcell fuzz (statistics read)")


def _flood_rows(workdir, seconds, rate, seed, size_args):
    rows = []
    for mode in ("realtime", "lockstep"):
        r = flood(workdir / f"flood-{mode}", mode=mode, seconds=seconds, rate=rate, seed=seed)
        rows.append(Row(f"flood, {mode} (rt_controller, sim_bridge, planner)",
                        f"alive, rates >= 99 % ({seconds:g} s at {rate}/s)", flood_text(r), flood_ok(r),
                        command_line("--only", "flood", *size_args)))
    return rows


def _foreign(workdir):
    sent, counted, moved, armed = foreign_stream(workdir / "foreign")
    if not armed:
        return Row("foreign DSA_COMMAND stream", "0 applied, counted and reported",
                   f"not built (the amplifier arms to no session: armed_session 0); measured anyway: "
                   f"{sent} foreign commands sent, joint 1 moved {moved:.3f} rad, {counted} counted", None,
                   command_line("--only", "foreign"))
    return Row("foreign DSA_COMMAND stream", "0 applied, counted and reported",
               f"{sent} sent, {counted} counted, joint 1 moved {moved:.2e} rad", counted == sent and moved < 1e-3,
               command_line("--only", "foreign"))


def _protection_rows():
    rows = []
    for run, unit in ((overspeed, "rad/s at the joint"), (following_error, "rad at the motor")):
        r = run()
        name = "overspeed" if r.alarm == "ALARM_OVERSPEED" else "following error"
        cmd = command_line("--only", "overspeed")
        if r.tripped is None:
            rows.append(Row(name, "alarm within 2 cycles of the limit",
                            f"no {r.alarm} (peak {r.peak:.3g} {unit}); "
                            + ("not built (sim_bridge raises none)" if not amplifier_has(r.alarm) else "not tripped"),
                            None if not amplifier_has(r.alarm) else False, cmd))
            continue
        rows.append(Row(name, "alarm within 2 cycles of the limit",
                        f"{r.alarm} {r.cycles} cycles after crossing its level {r.level:.4g} {unit} "
                        f"(cycle {r.crossed} -> {r.tripped}): \"{r.text[:90]}\"",
                        r.cycles is not None and 0 <= r.cycles <= 2, cmd))
    return rows


def _kill_rows(workdir, kills, seed, size_args):
    rng = random.Random(seed)
    gear = np.array(_core.RobotModel.load_default().gear_ratio)
    cmd = command_line("--only", "kill", *size_args)
    rows = []
    with SplitCell(overrides=cell_overrides(), workdir=workdir / "kill-controller") as cell:
        cell.controller.wait_ready()
        runs = [kill_controller(cell, rng, gear) for _ in range(kills)]
    worst = max(r.stop_cycles for r in runs)
    held = sum(r.moved_before_rearm < 1e-3 and r.stayed_stopped for r in runs)
    rearmed = sum(r.rearmed for r in runs)
    sessions = any(r.sessions[1] for r in runs)
    new_session = sum(bool(r.sessions[0] and r.sessions[1] and r.sessions[0] != r.sessions[1]) for r in runs)
    rows.append(Row("kill -9 rt_controller", "stopped <= 20 cycles, explicit re-arm",
                    f"stopped within {worst} cycles (max of {kills}); {held}/{kills} still until the re-arm, "
                    f"{rearmed}/{kills} re-armed by alarm_reset"
                    + (f", {new_session}/{kills} to the new controller's session" if sessions else
                       " (no sessions in the build: re-arm = clearing the watchdog alarm)"),
                    worst <= 20 and held == kills and rearmed == kills and (not sessions or new_session == kills), cmd))
    with SplitCell(overrides=cell_overrides(), workdir=workdir / "kill-emulator") as cell:
        cell.controller.wait_ready()
        runs = [kill_emulator(cell, rng) for _ in range(kills)]
    jump = max(r.reference_jump for r in runs)
    stopped = sum(r.stopped_for_reset for r in runs)
    alive = sum(r.controller_alive for r in runs)
    rearmed = sum(r.rearmed for r in runs)
    moved = max(r.moved_after_reset for r in runs)
    rows.append(Row("kill -9 sim_bridge", "controller alive, no jump, explicit reset",
                    f"controller alive {alive}/{kills}; reference within {jump:.1e} rad of the arm after the restart, "
                    f"peak {max(r.peak_speed for r in runs):.3f} rad/s; stopped for a reset {stopped}/{kills}"
                    + ("" if stopped else " (no boot_id handling in the build: it re-bases and holds)")
                    + f"; holding after the reset {rearmed}/{kills}, moved {moved:.1e} rad",
                    alive == kills and jump < 1e-2 and rearmed == kills and moved < 1e-3, cmd))
    planner = [("planning", "planner", {})]
    with SplitCell(overrides=cell_overrides(max_speed=1), workdir=workdir / "kill-planner", extra=planner) as cell:
        cell.controller.wait_ready()
        runs = [kill_planner(cell, rng, 10 * (i + 1)) for i in range(kills)]
    rows.append(Row("kill -9 planner (Python node)", "cell holds, restart answers",
                    f"cell held {sum(r.cell_held for r in runs)}/{kills}, restarted planner answered "
                    f"{sum(r.answered_after for r in runs)}/{kills}", all(r.cell_held and r.answered_after for r in runs),
                    cmd))
    with SplitCell(overrides=cell_overrides(max_speed=1), workdir=workdir / "kill-logger") as cell:
        cell.controller.wait_ready()
        runs = [kill_logger(cell, rng, workdir / "logs") for _ in range(kills)]
    bad = sum(r.skipped_bytes > 0 or r.seq_gaps > 0 or r.undecodable > 0 for r in runs)
    rows.append(Row("kill -9 workcell_logger (tools/workcell log)", "whole events readable, cut reported",
                    f"{kills - bad}/{kills} logs read back whole ({sum(r.truncated for r in runs)} with a reported cut "
                    f"last event; {sum(r.seq_gaps for r in runs)} seq gaps, {sum(r.skipped_bytes for r in runs)} bytes "
                    f"skipped, {sum(r.undecodable for r in runs)} undecodable events; up to {max(r.unwritten for r in runs)} "
                    f"cycles still in the logger's write queue at the kill)", bad == 0, cmd))
    with SplitCell(overrides=cell_overrides(lockstep_timeout_ms=100), workdir=workdir / "kill-ft-calibrate") as cell:
        cell.controller.wait_ready()
        runs = [kill_ft_calibrate(cell, workdir / "payload", rng, i) for i in range(kills)]
    corrupt = [r for r in runs if r.corrupt]
    rows.append(Row("kill -9 payload file (ft_calibrate, C++)", "old or new file, never partial",
                    f"{len(corrupt)}/{kills} corrupt ({sum(r.killed for r in runs)} killed in the write; old "
                    f"{sum(r.outcome == 'old' for r in runs)}, new {sum(r.outcome == 'new' for r in runs)})"
                    + (f"; e.g. {corrupt[0].how}: {corrupt[0].outcome}" if corrupt else ""), not corrupt, cmd))
    for name in WRITERS:
        runs = [kill_writer(name, workdir / "files", rng, i) for i in range(kills)]
        corrupt = [r for r in runs if r.corrupt]
        rows.append(Row(f"kill -9 {name}", "old or new file, never partial",
                        f"{len(corrupt)}/{kills} corrupt ({sum(r.killed for r in runs)} killed mid-run; old "
                        f"{sum(r.outcome == 'old' for r in runs)}, new {sum(r.outcome == 'new' for r in runs)})"
                        + (f"; e.g. {corrupt[0].how}: {corrupt[0].outcome}" if corrupt else ""), not corrupt, cmd))
    return rows


def _fault_counts(sim_output, channel):
    m = re.search(rf"bus faults on {channel} \(\w+\): (\d+) messages, (\d+) lost \((\d+) at random, (\d+) in bursts\)",
                  sim_output)
    return tuple(int(x) for x in m.groups()) if m else None


def _longest_loss_run(sim_output, channel):
    m = re.search(rf"bus faults on {channel} \(\w+\): .*; at most (\d+) lost in a row", sim_output)
    return int(m.group(1)) if m else None


def _watchdog_cycles(sim_output):
    m = re.search(r"amplifier watchdog: trips after more than (\d+) cycles", sim_output)
    return int(m.group(1)) if m else None


def loss(workdir, cycles, seed):
    """5 % random loss of DSA_COMMAND (sim_bridge --faults) for `cycles` lockstep cycles while
    the cell holds: (watchdog trips, the counts sim_bridge states, its watchdog_cycles w); then
    bursts of w and w + 1 lost commands: (trip after the w burst?, trip seq, first cycle of the
    w + 1 burst)."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    faults = workdir / "loss.yaml"
    faults.write_text(f"seed: {seed}\nbus:\n  DSA_COMMAND: {{loss: 0.05}}\n")
    with SplitCell(overrides=cell_overrides(faults=faults, lockstep_timeout_ms=100), workdir=workdir / "random",
                   record=False) as cell:
        cell.controller.wait_ready()
        cell.run_for(cycles / 1000.0)
        tripped = DSA.ALARM_WATCHDOG in cell.dsa.first_alarm
        cell.close()
        out = cell.output("sim_bridge")
    counts, w = _fault_counts(out, "DSA_COMMAND"), _watchdog_cycles(out)
    run = _longest_loss_run(out, "DSA_COMMAND")
    # A trip is false when no run of lost commands was longer than the watchdog rides through;
    # with w = 4 and 5 % loss a run of 5 has p = 3e-7 per cycle: a true trip is possible in 10^6.
    tripped = (tripped, run)
    if w is None:
        return tripped, counts, None, None
    faults.write_text(f"bus:\n  DSA_COMMAND:\n    bursts: [{{at: 1.0, count: {w}}}, {{at: 2.0, count: {w + 1}}}]\n")
    with SplitCell(overrides=cell_overrides(faults=faults, lockstep_timeout_ms=100), workdir=workdir / "bursts") as cell:
        cell.controller.wait_ready()
        cell.run_for(2.5)
        trip = cell.dsa.first_alarm.get(DSA.ALARM_WATCHDOG)
        burst = next((c.status_seq for c in cell.dsa_commands if c.utime >= 2_000_000), None)
    early = trip is not None and trip.utime < 2_000_000
    return tripped, counts, w, (early, trip.seq if trip else None, burst)


def _loss(workdir, cycles, seed):
    goal = "0 false trips; trips at exactly N lost"
    cmd = command_line("--only", "loss") + ("" if cycles >= 10 ** 6 else f" --loss-cycles {cycles}")
    if "--faults" not in sim_help():
        return Row(f"5 % loss, {cycles:.0e} lockstep cycles", goal, "not built (sim_bridge has no --faults)", None, cmd)
    (tripped, run), counts, w, bursts = loss(workdir / "loss", cycles, seed)
    false_trip = tripped and (run is None or w is None or run <= w)
    text = (f"{'a watchdog trip' if tripped else '0 watchdog trips'} over {counts[0]} commands, {counts[1]} lost "
            f"({counts[1] / max(1, counts[0]) * 100:.2f} %), at most {run} in a row"
            + (" (a false trip)" if false_trip else " (a true trip: more lost in a row than it rides through)"
               if tripped else "") if counts else "sim_bridge stated no fault counts")
    ok = not false_trip and counts is not None
    if bursts:
        early, trip, first = bursts
        text += (f"; watchdog {w} cycles: a burst of {w} lost " + ("TRIPPED" if early else "held")
                 + f", a burst of {w + 1} " + (f"tripped at cycle {trip} (first lost command answered {first})"
                                                if trip and not early else "did not trip"))
        ok = ok and not early and trip is not None
    return Row(f"5 % loss, {cycles:.0e} lockstep cycles", goal, text, ok, cmd)


def _oversize(workdir, repeats):
    goal = "refused at the sender with a reason, 0 silent losses"
    r = oversize(workdir / "oversize", repeats)
    if r is None:
        return Row("oversize command", goal, "not built (ControllerClient has no message_limit)", None,
                   command_line("--only", "oversize"))
    lost = [b for b, what in r.outcomes if what.startswith("LOST")]
    refused = [(b, what) for b, what in r.outcomes if what.startswith("refused")]
    summary = {}
    for b, what in r.outcomes:
        summary.setdefault((b, what.split(":")[0]), 0)
        summary[(b, what.split(":")[0])] += 1
    text = (f"client refuses above {r.client_limit} B, the controller's URL carries {r.controller_limit} B; "
            + ", ".join(f"{b} B {what}" + (f" x{n}" if n > 1 else "") for (b, what), n in sorted(summary.items()))
            + (f"; e.g. \"{refused[0][1][:140]}\"" if refused else ""))
    return Row("oversize command", goal, text, not lost and bool(refused), command_line("--only", "oversize"))


if __name__ == "__main__":
    sys.exit(main())
