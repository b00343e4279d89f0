"""workcell.node: the base of every Python process of the cell, the thin layer between its code and LCM.

One place for what every node does the same way: strictly typed subscriptions whose bad packets
and failing handlers are counted and reported but never stop the node, typed publishing, one
handle loop with timers on the node clock (SIM_CLOCK in lockstep, else the wall clock),
heartbeats on NODE_STATUS and a clean stop on SIGINT/SIGTERM. The transport is swappable, so unit
tests need no network (`lcm_instance=lcm.LCM("memq://")`). Details: docs/python_nodes.md.

    parser = argparse.ArgumentParser()
    add_node_arguments(parser, default_name="watcher")
    args = parser.parse_args()
    with Node(args.name, args.lcm_url) as node:
        node.subscribe("DSA_STATUS", dsa_status_t, on_status, keep_latest=True)
        node.every(0.1, report)
        node.spin()                   # until SIGINT/SIGTERM or node.request_stop()

`python -m workcell.node` runs a node that only sends heartbeats: a check of the bus and of a
launch file.
"""
import argparse
import dataclasses
import logging
import math
import os
import signal
import sys
import threading
import time

import lcm

from workcell.bus import (DEFAULT_LCM_URL, check_message_size, default_url, message_size_limit,
                          message_types)

# The launcher (workcell.launch) gives each process its name in this variable.
PROCESS_NAME_VARIABLE = "WORKCELL_PROCESS_NAME"
NODE_STATUS_CHANNEL = "NODE_STATUS"
SIM_CLOCK_CHANNEL = "SIM_CLOCK"
HEARTBEAT_PERIOD_S = 1.0
# A failure on one channel is logged at once, then at most this often (with the count between).
REPORT_INTERVAL_S = 10.0
# The longest single wait inside the loop, so a stop request is seen promptly.
MAX_WAIT_S = 0.1
# Messages handled in one spin_once after the first (keeps timers and heartbeats going in a flood).
MAX_DRAIN = 1000
MAX_MESSAGE_CHARS = 240
# Sequence numbers (SeqTracker): a seq at most this far behind the sender's last is a duplicate or
# a late or replayed message (stale); further behind, or a jump ahead by more than
# SEQ_RESTART_AHEAD, is a new run of the sender counting afresh.
SEQ_STALE_WINDOW = 1000
SEQ_RESTART_AHEAD = 1 << 20
# Types whose messages name their sender, so that one channel's senders are told apart; at most
# MAX_SENDERS of them per subscription (the names come from the bus: a flood of invented ones
# must not grow the table without bound; later ones are not counted).
SENDER_FIELDS = {"node_status_t": "name"}
MAX_SENDERS = 256

log = logging.getLogger("workcell.node")


class NodeError(RuntimeError):
    """A node cannot start or keep running (bad LCM URL, transport failure, no build)."""


def launched_name(environ=os.environ):
    """The name a launch file gave this process ($WORKCELL_PROCESS_NAME), or None."""
    return environ.get(PROCESS_NAME_VARIABLE) or None


def add_node_arguments(parser, default_name=None):
    """Add the options every node takes: --lcm-url and --name.

    --name defaults to $WORKCELL_PROCESS_NAME (so a launched node reports its launch-file name),
    else to `default_name`; with neither it is required.
    """
    parser.add_argument("--lcm-url", default=None, metavar="URL",
                        help="LCM URL (default: $LCM_DEFAULT_URL, else %s)" % DEFAULT_LCM_URL)
    name = launched_name() or default_name
    fallback = " (default: $%s, else %s)" % (PROCESS_NAME_VARIABLE, default_name) if default_name \
        else " (default: $%s)" % PROCESS_NAME_VARIABLE
    parser.add_argument("--name", default=name, required=name is None,
                        help="the node's name in its heartbeats" + fallback)
    return parser


# ---- the clock ---------------------------------------------------------------------------------

class NodeClock:
    """The node's time: simulated time from SIM_CLOCK once it is heard, the wall clock before.

    Simulated time only moves when a SIM_CLOCK message is handled, so everything timed on it
    (periodic callbacks, sleeps, heartbeat stamps) depends on the emulator's ticks alone.
    `epoch` grows whenever time stops being continuous (the switch to simulated time, or time going
    backwards when a new emulator starts); timers and waits re-base on it.
    """

    def __init__(self, wall_time=time.time):
        self._wall_time = wall_time
        self._sim_utime = None
        self.epoch = 0

    @property
    def is_sim_time(self):
        return self._sim_utime is not None

    def utime(self):
        """Now, in microseconds since the Unix epoch (or the emulator's start time)."""
        if self._sim_utime is not None:
            return self._sim_utime
        return int(self._wall_time() * 1e6)

    def now(self):
        """Now, in seconds (float)."""
        if self._sim_utime is not None:
            return self._sim_utime * 1e-6
        return self._wall_time()

    def set_sim_time(self, utime):
        """Take simulated time `utime` (µs); called for each SIM_CLOCK message."""
        utime = int(utime)
        if self._sim_utime is None or utime < self._sim_utime:
            self.epoch += 1
        self._sim_utime = utime


# ---- subscriptions, timers and their counts ----------------------------------------------------

@dataclasses.dataclass
class ChannelStats:
    """What one subscription saw. `refused` counts undecodable packets and handler failures."""
    handled: int = 0
    refused: int = 0
    handler_errors: int = 0
    superseded: int = 0  # keep_latest: decoded, then replaced by a newer one before handling
    lost: int = 0        # missing from a sender's seq (gaps)
    stale: int = 0       # seq not newer than the sender's last (duplicated, replayed, late)
    restarts: int = 0    # a sender's seq starting over (a new run of it)
    last_error: str = ""


class SeqTracker:
    """Gaps and repeats in one sender's seq, for types that have one.

    LCM says nothing about who sent a packet, so a sender is a channel (and, for types that name
    their sender, that name), and a new run of it is told from a stale message by how far its seq
    moves: counters start at 0 or 1 in every process, so a seq back at 0, more than
    SEQ_STALE_WINDOW behind the last, or more than SEQ_RESTART_AHEAD ahead of it (a process that
    counts from elsewhere) begins a new run instead of counting as stale or lost. A sender
    restarted before it had sent SEQ_STALE_WINDOW messages shows as stale until it passes its old
    count; a sender that leaves seq at 0 is not counted at all.
    """

    def __init__(self):
        self.last = None

    def update(self, seq, stats):
        """Count `seq` into `stats` (lost, stale, restarts); True when it is stale."""
        last = self.last
        if last is None or (seq == 0 and last == 0):
            self.last = seq
            return False
        if seq > last:
            if seq - last > SEQ_RESTART_AHEAD:
                stats.restarts += 1
            else:
                stats.lost += seq - last - 1
            self.last = seq
            return False
        if seq == 0 or last - seq > SEQ_STALE_WINDOW:
            stats.restarts += 1
            self.last = seq
            return False
        stats.stale += 1
        return True


class Subscription:
    """One typed subscription of a node; `node.unsubscribe(sub)` ends it."""

    def __init__(self, channel, msg_cls, handler, keep_latest, pass_channel, decoder=None):
        self.channel = channel
        self.msg_cls = msg_cls
        self.decoder = decoder
        self.handler = handler
        self.keep_latest = keep_latest
        self.pass_channel = pass_channel
        self.stats = ChannelStats()
        self.latest = None  # keep_latest: (channel, message) waiting for its handler
        self.lcm_subscription = None
        self.counts_seq = "seq" in msg_cls.__slots__
        self.sender_field = SENDER_FIELDS.get(msg_cls.__name__)
        self.senders = {}  # (channel, sender name or None) -> SeqTracker


class Timer:
    """A periodic callback on the node clock; `cancel()` stops it.

    Kept in integer microseconds, so on simulated time it fires on exactly the tick that
    reaches its due time (no rounding of float seconds).
    """

    def __init__(self, period_s, fn):
        self.period_s = period_s
        self.period_us = max(1, int(round(period_s * 1e6)))
        self.fn = fn
        self.next_due_us = None
        self.epoch = None
        self.calls = 0
        self.skipped = 0  # periods missed and not caught up (skip ahead, do not burst)
        self.cancelled = False

    def cancel(self):
        self.cancelled = True


class _RateLimitedReporter:
    """Logs the first failure of each key at once, later ones at most every REPORT_INTERVAL_S."""

    def __init__(self, logger, interval_s=REPORT_INTERVAL_S):
        self._log = logger
        self._interval_s = interval_s
        self._last = {}  # key -> (monotonic time of last log, failures suppressed since)

    def report(self, key, text, exc_info=None):
        now = time.monotonic()
        last = self._last.get(key)
        if last is None:
            self._log.warning("%s", text, exc_info=exc_info)
            self._last[key] = (now, 0)
        elif now - last[0] >= self._interval_s:
            self._log.warning("%s (%d more on %s since the last report)", text, last[1], key,
                              exc_info=exc_info)
            self._last[key] = (now, 0)
        else:
            self._last[key] = (last[0], last[1] + 1)


def _open_lcm(url):
    try:
        return lcm.LCM(url)
    except RuntimeError as error:
        raise NodeError("cannot open the LCM URL %r (%s); expected e.g. %s"
                        % (url, error, DEFAULT_LCM_URL)) from None


def _short(text):
    text = " ".join(str(text).split())
    return text if len(text) <= MAX_MESSAGE_CHARS else text[:MAX_MESSAGE_CHARS - 3] + "..."


def _describe(exc):
    return "%s: %s" % (type(exc).__name__, exc) if str(exc) else type(exc).__name__


class _ElapsedTime:
    """Node-clock time passed since creation; jumps (a new clock epoch) do not count."""

    def __init__(self, clock):
        self._clock = clock
        self.us = 0
        self._last, self._epoch = clock.utime(), clock.epoch

    def update(self):
        now, epoch = self._clock.utime(), self._clock.epoch
        if epoch == self._epoch:
            self.us += max(0, now - self._last)
        self._last, self._epoch = now, epoch
        return self.us


# ---- the node ----------------------------------------------------------------------------------

class Node:
    """A process on the workcell bus. See the module docstring."""

    def __init__(self, name=None, lcm_url=None, *, lcm_instance=None, follow_sim_clock=True,
                 handle_signals=True, heartbeat_period_s=HEARTBEAT_PERIOD_S):
        name = name or launched_name()
        if not name:
            raise ValueError("a node needs a name: pass one, or start it from a launch file "
                             "(which sets $%s)" % PROCESS_NAME_VARIABLE)
        self._types = message_types(NodeError)  # not built yet: --help still answers
        self._status_cls = self._types.node_status_t
        self._workcell_types = tuple(self._types.TYPES.values())
        self.name = str(name)
        # With lcm_instance, lcm_url (if given) is the URL it was opened on: it sets the size limit.
        self.lcm_url = lcm_url if lcm_instance is not None else (lcm_url or default_url())
        self.lc = lcm_instance if lcm_instance is not None else _open_lcm(self.lcm_url)
        try:
            self.message_limit = message_size_limit(self.lcm_url)
        except ValueError as error:
            raise NodeError("the LCM URL %r: %s" % (self.lcm_url, error)) from None
        self.clock = NodeClock()
        self.log = log.getChild(self.name)
        self._reporter = _RateLimitedReporter(self.log)
        self._subscriptions = []
        self._timers = []
        self._shutdown_hooks = []
        self._heartbeat_period_s = heartbeat_period_s
        self._next_heartbeat = 0.0  # monotonic; 0 = due now
        self._heartbeat_seq = 0
        self._state = self._status_cls.STATE_STARTING
        self._stop_requested = False
        self._stop_reason = ""
        self._shut_down = False
        self._in_handler = False
        self._signals_seen = 0
        self._transport_failures = 0
        self.last_message = ""
        self.callback_errors = 0  # timers and shutdown hooks that raised
        self._previous_signal_handlers = {}
        if handle_signals:
            self._install_signal_handlers()
        if follow_sim_clock:
            self.subscribe(SIM_CLOCK_CHANNEL, self._types.sim_clock_t,
                           lambda msg: self.clock.set_sim_time(msg.utime))
        self._publish_heartbeat()

    # -- context manager: `with Node(...) as node:` shuts down however the block ends ---------

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc is None or isinstance(exc, (KeyboardInterrupt, SystemExit)):
            self.shutdown()
        else:
            self.shutdown(failure=_describe(exc))
        return False

    # -- subscribing and publishing ------------------------------------------------------------

    def subscribe(self, channel, msg_cls, handler, keep_latest=False, pass_channel=False, decoder=None):
        """Call `handler(msg)` (or `handler(channel, msg)`) with each decoded `msg_cls` message.

        `channel` is an LCM channel regex. Packets that are not a complete `msg_cls` are counted
        and reported, not handled. With `keep_latest`, messages that arrive together are
        coalesced and the handler sees only the newest (command streams: no backlog builds).
        `decoder(data) -> msg` replaces the generated one (a faster decoder of a large type); it
        must refuse what `workcell.lcmtypes.decode` refuses, with ValueError.
        """
        if msg_cls not in self._workcell_types:
            raise TypeError("subscribe(%r): %r is not a workcell message type" % (channel, msg_cls))
        if not callable(handler):
            raise TypeError("subscribe(%r): the handler is not callable" % channel)
        sub = Subscription(channel, msg_cls, handler, keep_latest, pass_channel, decoder)
        sub.lcm_subscription = self.lc.subscribe(
            channel, lambda ch, data: self._on_packet(sub, ch, data))
        self._subscriptions.append(sub)
        return sub

    def unsubscribe(self, sub):
        if sub in self._subscriptions:
            self.lc.unsubscribe(sub.lcm_subscription)
            self._subscriptions.remove(sub)

    def publish(self, channel, msg):
        """Encode and publish a workcell message; TypeError for anything else, and a
        workcell.bus.MessageTooLarge (a ValueError) for one larger than the bus reliably carries
        (`message_limit`: the URL's receive buffer), which would be lost without a word."""
        if not isinstance(channel, str) or not channel:
            raise ValueError("publish: the channel must be a non-empty string, not %r" % (channel,))
        if not isinstance(msg, self._workcell_types):
            raise TypeError("publish(%r): %s is not a workcell message type"
                            % (channel, type(msg).__name__))
        try:
            data = msg.encode()
        except Exception as error:  # lcm-gen raises struct.error, TypeError, ... on bad fields
            raise ValueError("publish(%r): cannot encode the %s: %s"
                             % (channel, type(msg).__name__, _describe(error))) from None
        check_message_size(channel, len(data), self.message_limit)
        self.lc.publish(channel, data)

    def stats(self):
        """{channel pattern: ChannelStats} over this node's subscriptions."""
        totals, counted = {}, set(map(id, self._seq_counted()))
        for sub in self._subscriptions:
            total = totals.setdefault(sub.channel, ChannelStats())
            fields = ("handled", "refused", "handler_errors", "superseded")
            if id(sub) in counted:  # a channel's senders once, however often it is subscribed
                fields += ("lost", "stale", "restarts")
            for field in fields:
                setattr(total, field, getattr(total, field) + getattr(sub.stats, field))
            total.last_error = sub.stats.last_error or total.last_error
        return totals

    @property
    def messages_handled(self):
        return sum(sub.stats.handled for sub in self._subscriptions)

    @property
    def packets_refused(self):
        return sum(sub.stats.refused for sub in self._subscriptions)

    def _seq_counted(self):
        """The subscriptions whose seq counts are the node's: one per channel pattern, so that a
        channel subscribed twice (two clients on CONTROLLER_STATUS) is not counted twice."""
        first = {}
        for sub in self._subscriptions:
            if sub.counts_seq:
                first.setdefault((sub.channel, sub.msg_cls), sub)
        return first.values()

    @property
    def messages_lost(self):
        return sum(sub.stats.lost for sub in self._seq_counted())

    @property
    def messages_stale(self):
        return sum(sub.stats.stale for sub in self._seq_counted())

    def _on_packet(self, sub, channel, data):
        try:
            msg = sub.decoder(data) if sub.decoder else self._types.decode(data, sub.msg_cls)
        except ValueError as error:
            self._refuse(sub, channel, "%s: %s" % (channel, error))
            return
        if sub.counts_seq:
            self._count_seq(sub, channel, msg)
        if sub.keep_latest:
            if sub.latest is not None:
                sub.stats.superseded += 1
            sub.latest = (channel, msg)
        else:
            self._call_handler(sub, channel, msg)

    def _count_seq(self, sub, channel, msg):
        """Lost, stale and restarted senders by seq (SeqTracker); a stale message is still
        handled: whether it is usable is the handler's call (it may know the sender better)."""
        sender = getattr(msg, sub.sender_field) if sub.sender_field else None
        tracker = sub.senders.get((channel, sender))
        if tracker is None:
            if len(sub.senders) >= MAX_SENDERS:
                return
            tracker = sub.senders[(channel, sender)] = SeqTracker()
        restarts, previous = sub.stats.restarts, tracker.last
        tracker.update(int(msg.seq), sub.stats)
        if sub.stats.restarts != restarts:
            self.log.info("%s%s: seq %d after %d: a new run of the sender, counted afresh",
                          channel, " from %s" % sender if sender else "", msg.seq, previous)

    def _call_handler(self, sub, channel, msg):
        self._in_handler = True
        try:
            if sub.pass_channel:
                sub.handler(channel, msg)
            else:
                sub.handler(msg)
        except Exception as error:
            sub.stats.handler_errors += 1
            name = getattr(sub.handler, "__name__", "handler")
            self._refuse(sub, channel,
                         "%s: handler %s raised %s" % (channel, name, _describe(error)),
                         exc_info=True)
        else:
            sub.stats.handled += 1
        finally:
            self._in_handler = False

    def _refuse(self, sub, channel, text, exc_info=None):
        sub.stats.refused += 1
        sub.stats.last_error = text
        self.last_message = _short(text)
        self._reporter.report(channel, text, exc_info=exc_info)

    def _dispatch_latest(self):
        for sub in list(self._subscriptions):
            if sub.latest is not None:
                channel, msg = sub.latest
                sub.latest = None
                self._call_handler(sub, channel, msg)

    # -- timers --------------------------------------------------------------------------------

    def every(self, period_s, fn):
        """Call `fn()` every `period_s` seconds of the node clock, first after one period.

        Late calls skip ahead (no burst of catch-up calls). A callback that raises is counted and
        reported; the timer keeps running.
        """
        if not (period_s > 0 and math.isfinite(period_s)):
            raise ValueError("every(): the period must be a positive number of seconds, not %r"
                             % (period_s,))
        timer = Timer(float(period_s), fn)
        self._schedule(timer, self.clock.utime())
        self._timers.append(timer)
        return timer

    def _schedule(self, timer, now):
        timer.next_due_us = now + timer.period_us
        timer.epoch = self.clock.epoch

    def _run_due_timers(self):
        self._timers = [t for t in self._timers if not t.cancelled]
        for timer in list(self._timers):
            now = self.clock.utime()
            if timer.epoch != self.clock.epoch:  # time jumped: restart the period from now
                self._schedule(timer, now)
                continue
            if timer.cancelled or now < timer.next_due_us:
                continue
            timer.next_due_us += timer.period_us  # before the call: a nested spin must not re-fire
            if timer.next_due_us <= now:
                missed = (now - timer.next_due_us) // timer.period_us + 1
                timer.skipped += missed
                timer.next_due_us += missed * timer.period_us
            timer.calls += 1
            try:
                timer.fn()
            except Exception as error:
                self.callback_errors += 1
                name = getattr(timer.fn, "__name__", "callback")
                text = "timer %s raised %s" % (name, _describe(error))
                self.last_message = _short(text)
                self._reporter.report("timer " + name, text, exc_info=True)

    def _seconds_to_next_timer(self):
        """Wall seconds until a timer is due; None on simulated time (only a tick moves it)."""
        if self.clock.is_sim_time or not self._timers:
            return None
        now = self.clock.utime()
        return max(0.0, (min(t.next_due_us for t in self._timers) - now) * 1e-6)

    # -- the loop ------------------------------------------------------------------------------

    def spin_once(self, timeout_s=MAX_WAIT_S, _done=None):
        """Wait up to `timeout_s` (wall) for traffic, handle what is pending, run due timers.

        Returns the number of packets handled (0 after a quiet wait).
        """
        if self._in_handler:
            raise RuntimeError("spin/sleep called from inside a message handler; "
                               "a handler must return quickly (use every() or keep state)")
        self._set_running()
        wait_s = max(0.0, float(timeout_s))
        next_timer = self._seconds_to_next_timer()
        if next_timer is not None:
            wait_s = min(wait_s, next_timer)
        wait_s = min(wait_s, max(0.0, self._next_heartbeat - time.monotonic()))
        packets = 0
        if self._handle(wait_s):
            packets = 1
            while packets < MAX_DRAIN and not (_done and _done()) and self._handle(0.0):
                packets += 1
        self._dispatch_latest()
        self._run_due_timers()
        self._maybe_heartbeat()
        return packets

    def _handle(self, wait_s):
        """One lcm.handle_timeout; True when a packet was handled."""
        try:
            handled = self.lc.handle_timeout(int(math.ceil(wait_s * 1000.0))) > 0
        except OSError as error:
            # A signal interrupts the wait (EINTR) and LCM reports -1: not a failure unless it
            # keeps happening with no stop in sight.
            if self._stop_requested:
                return False
            self._transport_failures += 1
            if self._transport_failures > 100:
                raise NodeError("LCM keeps failing to receive (%s)" % error) from None
            return False
        self._transport_failures = 0
        if handled:
            self._run_due_timers()  # after each packet: a SIM_CLOCK tick may have made one due
        return handled

    def spin(self, until=None, timeout=None):
        """Run the loop until `until()` is true, `timeout` seconds of node clock pass, or a stop.

        Both are checked after every packet, so on simulated time a wait ends on exactly the
        tick that reaches it. Returns True when `until()` became true, False on timeout or stop.
        Without arguments it runs until SIGINT/SIGTERM or `request_stop()`.
        """
        elapsed = _ElapsedTime(self.clock)
        timeout_us = None if timeout is None else int(round(timeout * 1e6))

        def timed_out():
            return timeout_us is not None and elapsed.update() >= timeout_us

        def done():
            return (self._stop_requested or (until is not None and until())) or timed_out()

        while not done():
            wait = MAX_WAIT_S
            if timeout_us is not None and not self.clock.is_sim_time:
                wait = min(wait, (timeout_us - elapsed.us) * 1e-6)
            self.spin_once(wait, _done=done)
        return until is not None and bool(until())

    def sleep(self, duration_s):
        """Wait `duration_s` seconds of node clock, handling traffic. False if stopped early."""
        self.spin(timeout=duration_s)
        return not self._stop_requested

    # -- stopping ------------------------------------------------------------------------------

    @property
    def stop_requested(self):
        return self._stop_requested

    def request_stop(self, reason=""):
        """Make the loop return (what SIGINT/SIGTERM do)."""
        self._stop_requested = True
        self._stop_reason = reason or self._stop_reason

    def on_shutdown(self, fn):
        """Run `fn()` at shutdown, before the last heartbeat. Returns fn (usable as decorator)."""
        self._shutdown_hooks.append(fn)
        return fn

    def shutdown(self, failure=None):
        """Stop: run the on_shutdown hooks, send the last heartbeat, release the subscriptions.

        With `failure` (a reason) the last heartbeat says STATE_FAILED with it; else
        STATE_STOPPING. Safe to call more than once.
        """
        if self._shut_down:
            return
        self._shut_down = True
        self._stop_requested = True
        self._state = (self._status_cls.STATE_FAILED if failure
                       else self._status_cls.STATE_STOPPING)
        if failure:
            self.last_message = _short(failure)
            self.log.error("failed: %s", failure)
        for hook in self._shutdown_hooks:
            try:
                hook()
            except Exception as error:
                self.callback_errors += 1
                self.last_message = _short("on_shutdown %s raised %s"
                                           % (getattr(hook, "__name__", "hook"), _describe(error)))
                self.log.warning("%s", self.last_message, exc_info=True)
        if failure:
            self.last_message = _short(failure)
        elif self._stop_reason and not self.last_message:
            self.last_message = _short(self._stop_reason)
        self._publish_heartbeat()
        for sub in list(self._subscriptions):
            self.lc.unsubscribe(sub.lcm_subscription)
        self._restore_signal_handlers()

    def close(self):
        self.shutdown()

    def _install_signal_handlers(self):
        if threading.current_thread() is not threading.main_thread():
            return  # Python allows signal handlers only in the main thread
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous_signal_handlers[signum] = signal.signal(signum, self._on_signal)

    def _restore_signal_handlers(self):
        for signum, previous in self._previous_signal_handlers.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous_signal_handlers = {}

    def _on_signal(self, signum, frame):
        self._signals_seen += 1
        if self._stop_requested and self._signals_seen > 1:
            raise KeyboardInterrupt  # a second signal: stop waiting for a stuck callback
        self.request_stop("stopped by %s" % signal.Signals(signum).name)

    # -- heartbeats ----------------------------------------------------------------------------

    def _set_running(self):
        if self._state == self._status_cls.STATE_STARTING:
            self._state = self._status_cls.STATE_RUNNING
            self._next_heartbeat = 0.0  # announce the change at once

    def _maybe_heartbeat(self):
        if time.monotonic() >= self._next_heartbeat:
            self._publish_heartbeat()

    def status(self):
        """The node_status_t the next heartbeat would carry."""
        msg = self._status_cls()
        msg.utime = self.clock.utime()
        msg.seq = self._heartbeat_seq
        msg.name = self.name
        msg.pid = os.getpid()
        msg.state = self._state
        msg.sim_time = self.clock.is_sim_time
        msg.messages_handled = self.messages_handled
        msg.packets_refused = self.packets_refused
        msg.messages_lost = self.messages_lost
        msg.messages_stale = self.messages_stale
        msg.message = self.last_message
        return msg

    def _publish_heartbeat(self):
        self._next_heartbeat = time.monotonic() + self._heartbeat_period_s
        try:
            self.publish(NODE_STATUS_CHANNEL, self.status())
        except OSError as error:  # the bus is gone; a heartbeat must not take the node down
            self._reporter.report(NODE_STATUS_CHANNEL, "cannot send a heartbeat: %s" % error)
        self._heartbeat_seq += 1


# ---- python -m workcell.node: a node that only heartbeats ---------------------------------------

def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m workcell.node",
        description="Run a workcell node that only sends heartbeats on NODE_STATUS, until "
                    "SIGINT/SIGTERM or --duration: a check of the bus or of a launch file.")
    add_node_arguments(parser, default_name="idle_node")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds of node clock (default: run until a signal)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    try:
        node = Node(args.name, args.lcm_url)
    except NodeError as error:
        print("error: %s" % error, file=sys.stderr)
        return 2
    with node:
        node.log.info("running on %s (pid %d)", node.lcm_url, os.getpid())
        node.spin(timeout=args.duration)
        node.log.info("stopping: handled %d, refused %d", node.messages_handled,
                      node.packets_refused)
    return 0


if __name__ == "__main__":
    sys.exit(main())
