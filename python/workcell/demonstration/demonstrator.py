"""The scripted human demonstrator: a thin node that plays a demonstration script on the HDD.

    python -m workcell.demonstration.demonstrator insertion|grinding --seed N --demonstration K \
        [--lcm-url URL] [--rate HZ] [--wait-clock S] [--no-reaction]

It waits for sim_bridge's SIM_CLOCK (a demonstration scene: sim_bridge/scenes/demonstration.yaml
or demonstration_grinding.yaml), takes the first tick it hears as the script's t = 0, and then, on
simulated time, streams HDD_COMMAND (`hdd_command_t`: the hand's target pose and stiffness) at
--rate (default 200 Hz) and DEMO_PHASE (`phase_label_t`: the ground-truth phase, stamped with the
simulated time from which it holds) on each phase change and once a second. In the phases in
which the script's hand goes by feel (the insertion's align and insert) it reads the device's
HDD_WRENCH and gives way to the contact (workcell.demonstration.reaction): the correction is laid
over the script's target. It exits 0 when the script has ended. It exits 1 when no SIM_CLOCK comes within --wait-clock seconds or simulated time
stops for --stall seconds (a dead emulator), and 2 for a bad argument.

The script itself (where the hand goes, with its variability) is workcell.demonstration.scripts
and the hand's reaction workcell.demonstration.reaction, both free of any transport; this module
only wires them to LCM, so they are tested without a bus. docs/demonstration.md.
"""
import argparse
import dataclasses
import logging
import math
import sys
import time

import numpy as np

from workcell.demonstration import reaction, scripts
from workcell.node import Node, NodeError, add_node_arguments
from workcell.bus import message_types

HDD_COMMAND = "HDD_COMMAND"
HDD_WRENCH = "HDD_WRENCH"
DEMO_PHASE = "DEMO_PHASE"
# A reading older than this (simulated s) is not felt: the hand holds its correction.
WRENCH_STALE_S = 0.02
PHASE_REPEAT_S = 1.0
MIN_RATE_HZ = 100.0  # docs/channels.md: 100 Hz or more while demonstrating


class DemonstratorError(RuntimeError):
    """The demonstration could not be played (no emulator, time stopped)."""


def hand_for(script):
    """The reactive hand for a script whose hand goes by feel in some phase, else None."""
    if not script.reacts_in:
        return None
    g = scripts.INSERTION
    return reaction.ReactiveHand(reaction.DeviceGeometry(mass=g.mass, com=(0.0, 0.0, g.com_offset),
                                                         tcp_offset=(0.0, 0.0, g.tcp_offset)))


class Demonstrator:
    """Plays `script` onto a node: commands at `rate_hz`, phase labels on change and at 1 Hz; with
    a `hand` (reaction.ReactiveHand), it subscribes to HDD_WRENCH and gives way to the contact in
    the script's reactive phases."""

    def __init__(self, node, script, demonstration, rate_hz=200.0, hand=None):
        self.node = node
        self.script = script
        self.demonstration = demonstration
        self.period_s = 1.0 / rate_hz
        types = message_types(DemonstratorError)
        self._command_cls = types.hdd_command_t
        self._pose_cls = types.pose_t
        self._phase_cls = types.phase_label_t
        self.start_utime = None
        self.commands_sent = 0
        self.phase_labels_sent = 0
        self._phase = None
        self._phase_start_utime = None
        self.finished = False
        self.hand = hand
        self._wrench = None          # the latest HDD_WRENCH
        self._commanded_R = None     # the orientation last commanded: the device's, near enough
        self.reactive_steps = 0      # steps in which the hand felt a fresh reading and reacted
        if hand is not None:
            node.subscribe(HDD_WRENCH, types.wrench_t, self._on_wrench, keep_latest=True)

    def _on_wrench(self, msg):
        self._wrench = msg

    def elapsed(self):
        return (self.node.clock.utime() - self.start_utime) * 1e-6

    def start(self):
        """t = 0 now (the node must be on simulated time); the first command and label go out."""
        self.start_utime = self.node.clock.utime()
        self.step()
        self.node.every(self.period_s, self.step)
        self.node.every(PHASE_REPEAT_S, self.repeat_phase)

    def step(self):
        if self.finished:
            return
        t = self.elapsed()
        target = self.script.sample(t)
        if self.hand is not None:
            target = self.react(target)
        self.publish_command(target)
        if target.phase != self._phase:
            self._phase = target.phase
            # The phase holds from the tick at which the script entered it.
            start = max(s for s, p, _ in self.script.phase_changes if p == target.phase and s <= t + 1e-9)
            self._phase_start_utime = self.start_utime + int(round(start * 1e6))
            self.publish_phase()
        if t >= self.script.duration:
            self.finished = True

    def react(self, target):
        """The target with the hand's correction, after it felt the latest fresh reading."""
        R = self._commanded_R if self._commanded_R is not None else scripts.quat_to_matrix(target.orientation)
        fresh = self._wrench is not None and \
            self.node.clock.utime() - self._wrench.utime <= WRENCH_STALE_S * 1e6
        felt = self.hand.contact_wrench(self._wrench.force, self._wrench.torque, R) if fresh else None
        active = self.script.reacts(target.phase)
        if active and felt is not None:
            self.reactive_steps += 1
        self.hand.update(self.period_s, felt, R, active)
        position, orientation = self.hand.apply(target.position, target.orientation)
        self._commanded_R = scripts.quat_to_matrix(orientation)
        return dataclasses.replace(target, position=np.asarray(position), orientation=np.asarray(orientation))

    def repeat_phase(self):
        if not self.finished and self._phase is not None:
            self.publish_phase()

    def publish_command(self, target):
        pose = self._pose_cls()
        pose.utime = 0
        pose.position = [float(v) for v in target.position]
        pose.orientation = [float(v) for v in target.orientation]
        msg = self._command_cls()
        msg.utime = self.node.clock.utime()
        msg.seq = self.commands_sent
        msg.target = pose
        msg.stiffness_linear = float(target.stiffness_linear)
        msg.stiffness_angular = float(target.stiffness_angular)
        self.node.publish(HDD_COMMAND, msg)
        self.commands_sent += 1

    def publish_phase(self):
        msg = self._phase_cls()
        msg.utime = self._phase_start_utime
        msg.seq = self.phase_labels_sent
        msg.task = self.script.task_code
        msg.demonstration = self.demonstration
        msg.phase = self._phase
        msg.phase_name = self.script.phases[self._phase]
        self.node.publish(DEMO_PHASE, msg)
        self.phase_labels_sent += 1


class StallWatch:
    """True once simulated time has not moved for `stall_s` seconds of wall time."""

    def __init__(self, clock, stall_s):
        self._clock = clock
        self._stall_s = stall_s
        self._last = (clock.utime(), time.monotonic())

    def stalled(self):
        now = self._clock.utime()
        if now != self._last[0]:
            self._last = (now, time.monotonic())
            return False
        return time.monotonic() - self._last[1] > self._stall_s


def play(node, script, demonstration, rate_hz, wait_clock_s, stall_s, hand=None):
    """Run one demonstration on `node`; DemonstratorError if the emulator is absent or stops."""
    if not node.spin(until=lambda: node.clock.is_sim_time, timeout=wait_clock_s):
        if node.stop_requested:
            return None
        raise DemonstratorError("no SIM_CLOCK within %g s on %s: is sim_bridge running a "
                                "demonstration scene on this URL?" % (wait_clock_s, node.lcm_url))
    demonstrator = Demonstrator(node, script, demonstration, rate_hz, hand)
    demonstrator.start()
    watch = StallWatch(node.clock, stall_s)
    stalled = []

    def done():
        if watch.stalled():
            stalled.append(True)
            return True
        return demonstrator.finished

    node.spin(until=done)
    if stalled:
        raise DemonstratorError("simulated time stopped for %g s at t = %.3f s of %.3f s: the "
                                "emulator is gone" % (stall_s, demonstrator.elapsed(), script.duration))
    return demonstrator


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m workcell.demonstration.demonstrator",
        description="Play one scripted human demonstration on the emulated HDD: HDD_COMMAND at "
                    "--rate on simulated time, DEMO_PHASE on each phase change and at 1 Hz. Needs "
                    "sim_bridge running a demonstration scene on the same LCM URL.")
    parser.add_argument("task", choices=scripts.TASKS, help="which task to demonstrate")
    parser.add_argument("--seed", type=int, required=True,
                        help="seed of the demonstration's variability (0-%d)" % scripts.MAX_SEED)
    parser.add_argument("--demonstration", type=int, required=True, metavar="K",
                        help="the demonstration's number in its set (from 0), carried on DEMO_PHASE")
    parser.add_argument("--rate", type=float, default=200.0, metavar="HZ",
                        help="HDD_COMMAND rate on simulated time (default 200, at least %g)" % MIN_RATE_HZ)
    parser.add_argument("--wait-clock", type=float, default=30.0, metavar="S",
                        help="seconds to wait for SIM_CLOCK before giving up (default 30)")
    parser.add_argument("--stall", type=float, default=5.0, metavar="S",
                        help="give up when simulated time stops for S wall seconds (default 5)")
    parser.add_argument("--no-reaction", action="store_true",
                        help="play the script open-loop: the hand does not give way to what it feels "
                             "(for comparison; the insertion's hand reacts by default)")
    add_node_arguments(parser, default_name="demonstrator")
    return parser


def parse_arguments(argv):
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.demonstration < 0:
        parser.error("--demonstration %d: give a number from 0" % args.demonstration)
    if not args.rate >= MIN_RATE_HZ or args.rate > 1000:
        parser.error("--rate %g: give %g-1000 Hz (the emulator ticks at 1 kHz)" % (args.rate, MIN_RATE_HZ))
    for name in ("wait_clock", "stall"):
        if not getattr(args, name) > 0:
            parser.error("--%s %g: give a positive number of seconds" % (name.replace("_", "-"),
                                                                          getattr(args, name)))
    try:
        args.script = scripts.make_script(args.task, args.seed)
    except scripts.ScriptError as error:
        parser.error("--seed: %s" % error)
    return args


def main(argv=None):
    args = parse_arguments(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    script = args.script
    try:
        node = Node(args.name, args.lcm_url)
    except NodeError as error:
        print("demonstrator: error: %s" % error, file=sys.stderr)
        return 2
    with node:
        print("demonstrator: %s demonstration %d, seed %d, %.2f s; waiting for SIM_CLOCK on %s"
              % (script.task, args.demonstration, script.seed, script.duration, node.lcm_url),
              file=sys.stderr, flush=True)
        try:
            hand = None if args.no_reaction else hand_for(script)
            demonstrator = play(node, script, args.demonstration, args.rate, args.wait_clock, args.stall, hand)
        except DemonstratorError as error:
            print("demonstrator: error: %s" % error, file=sys.stderr)
            node.shutdown(failure=str(error))
            return 1
        if demonstrator is None or not demonstrator.finished:
            print("demonstrator: stopped before the end of the script", file=sys.stderr)
            return 1
        felt = ""
        if demonstrator.hand is not None:
            offset = demonstrator.hand.offset
            angle = reaction.rotation_vector(demonstrator.hand.rotation)
            felt = "; reacted in %d steps, correction at the end %.2f mm, %.2f deg" % (
                demonstrator.reactive_steps, 1e3 * float(np.linalg.norm(offset)),
                math.degrees(float(np.linalg.norm(angle))))
        print("demonstrator: done: %d commands, %d phase labels, phases %s%s"
              % (demonstrator.commands_sent, demonstrator.phase_labels_sent,
                 " > ".join(name for _, _, name in script.phase_changes), felt), file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
