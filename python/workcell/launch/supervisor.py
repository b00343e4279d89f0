"""The one place that starts and supervises a launch's processes: `Launch(spec)`, non-blocking.

    with Launch(load_launch(path, lcm_url=url), output_dir=workdir) as launch:   # start(): each ready
        ...
        launch.poll()          # exits and restarts since the last call; launch.end once it ended
    # stop(): SIGINT in reverse start order, SIGKILL after stop_timeout

Each process runs in a process group of its own; the next one starts only once the previous one's
readiness condition (a first LCM message on a channel, a line of its output, a delay) is met.
Output goes to the terminal prefixed with the process's name, or with `output_dir` to
`output_dir/<name>.out` (notes of the launch itself to `launch.out`); the last lines of each
process are kept for error messages (`tail`). The signal handling of `tools/workcell launch` is
in `workcell.launch.__main__`; the format and the exit codes are in docs/launch.md.
"""
from __future__ import annotations

import collections
import dataclasses
import os
import select
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from workcell import paths

from .spec import LaunchFileError, LaunchSpec

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_STARTUP = 3
EXIT_TIMEOUT = 124

# Exit statuses that count as "stopped cleanly" after the launcher's SIGINT: exit 0, death by
# that SIGINT, or a shell's 128 + SIGINT.
CLEAN_STOP_CODES = (0, -signal.SIGINT, 128 + signal.SIGINT)
TAIL_LINES = 20


class LaunchError(RuntimeError):
    """The launch ended while it was starting (a process could not start, was not ready in time,
    or failed); `code` is the launcher's exit code for it. The other processes are stopped."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


@dataclasses.dataclass(frozen=True)
class End:
    """Why the launch ended: the launcher's exit code and a sentence."""
    code: int
    message: str


@dataclasses.dataclass(frozen=True)
class Event:
    """Something that happened to a process: 'exited', 'restarting' or 'restarted'."""
    process: str
    what: str
    returncode: int | None
    text: str


def describe_exit(returncode):
    """'code 3', or 'code -11 (SIGSEGV)' for a process that a signal killed."""
    if returncode < 0:
        try:
            return f"code {returncode} ({signal.Signals(-returncode).name})"
        except ValueError:
            return f"code {returncode} (signal {-returncode})"
    return f"code {returncode}"


def shell_exit_code(returncode):
    """The launcher's own exit code for a child's: 128 + N for death by signal N, as a shell."""
    return 128 - returncode if returncode < 0 else returncode


class _Output:
    """Whole lines only: each process's with its name in a column of equal width on the terminal,
    or into a file per process; the last TAIL_LINES of each process kept."""

    def __init__(self, width, directory=None):
        self._lock = threading.Lock()
        self._width = width
        self._directory = Path(directory) if directory is not None else None
        self._files = {}
        self._tails = collections.defaultdict(lambda: collections.deque(maxlen=TAIL_LINES))

    def line(self, sink, name, text):
        self._tails[name].append(text.rstrip("\n"))
        if self._directory is not None:
            self._write(self._file(name), text)
        else:
            self._write(sink, f"[{name:<{self._width}}] {text}")

    def note(self, text):
        self._write(self._file("launch") if self._directory is not None else sys.stderr, f"launch: {text}\n")

    def tail(self, name, lines):
        with self._lock:
            return list(self._tails[name])[-lines:]

    def _file(self, name):
        with self._lock:
            if name not in self._files:
                self._directory.mkdir(parents=True, exist_ok=True)
                self._files[name] = open(self._directory / f"{name}.out", "a", encoding="utf-8")
            return self._files[name]

    def _write(self, sink, text):
        with self._lock:
            try:
                sink.write(text)
                sink.flush()
            except (BrokenPipeError, ValueError):
                pass  # our own output was closed; keep supervising

    def close(self):
        with self._lock:
            for f in self._files.values():
                f.close()
            self._files = {}


class _Child:
    """One process of the launch, over its restarts."""

    def __init__(self, spec, lcm_url, output):
        self.spec = spec
        self.output = output
        self.env = self._environment(spec, lcm_url)
        self.state = "pending"          # pending, running, restarting, ended
        self.popen = None
        self.runs = 0
        self.restarts = 0
        self.returncode = None
        self.started_at = 0.0
        self.restart_at = 0.0
        self.stopping = False           # the launcher sent it SIGINT
        self.killed = False             # the launcher sent it SIGKILL
        self.cancelled = False          # stopped while waiting to be restarted
        self.output_matched = threading.Event()
        self._pumps = []

    @staticmethod
    def _environment(spec, lcm_url):
        env = dict(os.environ)
        env["LCM_DEFAULT_URL"] = lcm_url          # liblcm and the lcm module read it
        env["WORKCELL_BUILD_DIR"] = str(paths.build_dir())
        env["WORKCELL_PROCESS_NAME"] = spec.name  # the name a node reports on NODE_STATUS
        env["PYTHONUNBUFFERED"] = "1"             # Python children: lines appear as printed
        env.update(spec.environment)
        return env

    def start(self):
        """Starts a run in a new session (its own process group); raises OSError."""
        self.output_matched.clear()
        self.popen = subprocess.Popen(self.spec.argv, env=self.env, stdin=subprocess.DEVNULL,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      start_new_session=True)
        self.state = "running"
        self.runs += 1
        self.returncode = None
        self.started_at = time.monotonic()
        for pipe, sink in ((self.popen.stdout, sys.stdout), (self.popen.stderr, sys.stderr)):
            pump = threading.Thread(target=self._pump, args=(pipe, sink), daemon=True)
            pump.start()
            self._pumps.append(pump)

    def _pump(self, pipe, sink):
        looking_for = self.spec.ready.value if self.spec.ready and self.spec.ready.kind == "output" else None
        with pipe:
            for raw in iter(pipe.readline, b""):
                text = raw.decode("utf-8", errors="replace")
                if looking_for is not None and looking_for in text:
                    self.output_matched.set()
                self.output.line(sink, self.spec.name, text if text.endswith("\n") else text + "\n")

    def poll(self):
        """The exit status of the current run once it has ended, else None."""
        if self.state != "running":
            return None
        returncode = self.popen.poll()
        if returncode is not None:
            self.returncode = returncode
            self.signal_group(signal.SIGKILL)  # what the process left behind in its group
        return returncode

    def signal_group(self, signum):
        try:
            os.killpg(self.popen.pid, signum)
        except (ProcessLookupError, PermissionError):
            pass

    def join_output(self, deadline):
        for pump in self._pumps:
            pump.join(max(0.0, deadline - time.monotonic()))

    def outcome(self):
        """How this process ended, for the summary line."""
        if self.runs == 0:
            return "not started"
        if self.killed:
            text = "killed (SIGKILL)"
        elif self.cancelled:
            text = f"exited with {describe_exit(self.returncode)}, restart cancelled"
        elif self.stopping:
            text = f"stopped ({describe_exit(self.returncode)})"
        else:
            text = f"exited with {describe_exit(self.returncode)}"
        if self.restarts:
            text += f" after {self.restarts} restart{'s' if self.restarts > 1 else ''}"
        return text


class _ChannelWatch:
    """Notes the first LCM message on each watched channel of the launch's URL."""

    def __init__(self, url):
        import lcm  # only launches that wait for a channel need LCM
        try:
            self._lcm = lcm.LCM(url)
        except RuntimeError:
            raise LaunchFileError([f"cannot open LCM at {url} (check --lcm-url or lcm_url)"]) from None
        self.seen = set()
        self._subscriptions = {}

    def watch(self, channel):
        if channel not in self._subscriptions:
            # LCM's subscribe takes a regular expression; '.' is the only special character left
            # in a checked channel name.
            pattern = channel.replace(".", r"\.")
            self._subscriptions[channel] = self._lcm.subscribe(pattern, self._on_message)

    def _on_message(self, channel, _data):
        self.seen.add(channel)

    def unwatch(self, channel):
        subscription = self._subscriptions.pop(channel, None)
        if subscription is not None:
            self._lcm.unsubscribe(subscription)

    def pump(self, timeout):
        """Handles what has arrived, waiting at most timeout seconds for the first packet."""
        readable, _, _ = select.select([self._lcm.fileno()], [], [], timeout)
        if readable:
            for _ in range(200):  # bounded: a 1 kHz channel must not starve the supervisor
                if self._lcm.handle_timeout(0) <= 0:
                    break


class Launch:
    """The processes of one LaunchSpec: start() brings them up one by one, each ready before the
    next; poll() supervises (restarts, ends); stop() stops them. See the module docstring."""

    TICK = 0.05  # s between checks of the children while starting and stopping

    def __init__(self, spec: LaunchSpec, output_dir=None):
        self.spec = spec
        width = max(len(p.name) for p in spec.processes)
        self.output = _Output(width, output_dir)
        self.children = [_Child(p, spec.lcm_url, self.output) for p in spec.processes]
        self.started = []             # children in the order they were first started
        self.end = None               # End, once the launch has ended
        self.kill_now = False         # set (by a second signal) to kill everything at once
        self.requested_stop = False   # stop() was called before the launch ended by itself
        self._events = []
        self._queue = list(self.children)
        self._gate = None             # the started child whose readiness the next start waits for
        self._stopped = False
        needs_lcm = any(p.ready and p.ready.kind == "channel" for p in spec.processes)
        self._watch = _ChannelWatch(spec.lcm_url) if needs_lcm else None

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
        return False

    @property
    def lcm_url(self):
        return self.spec.lcm_url

    @property
    def starting(self):
        """True while processes are left to start or a readiness is awaited."""
        return self.end is None and (bool(self._queue) or self._gate is not None)

    # -- the public steps --

    def start(self, interrupted=lambda: False):
        """Starts every process, each once the one before is ready. Returns True when all are up,
        False when interrupted() became true first (nothing stopped: call stop()). Raises
        LaunchError (after stopping the others) when the launch ended meanwhile."""
        while self.starting:
            if interrupted():
                return False
            self._step(self.TICK)
        if self.end is not None:
            raise LaunchError(self.end.code, self.end.message)
        return True

    def poll(self, timeout=0.0):
        """Supervises once (waiting up to `timeout` s for a channel's message): reaps exits,
        restarts what is due, starts what is next. The events since the last call; `end` is set
        once the launch has ended (the others are then already stopped)."""
        if self.end is None:
            self._step(timeout)
        events, self._events = self._events, []
        return events

    def stop(self):
        """Stops every process in reverse start order (SIGINT, SIGKILL after stop_timeout). The
        launcher's exit code: that of the end, or after a requested stop 0 when every process
        stopped cleanly. Safe to call more than once."""
        if self.end is None:
            self.requested_stop = True
            self._stop_all()
            self.end = End(self._requested_stop_code(), "stopped on request")
        self._close()
        return self.end.code

    def tail(self, name, lines=4) -> str:
        """The last lines a process printed, joined by ' | ' (for error messages)."""
        return " | ".join(line.strip() for line in self.output.tail(name, lines) if line.strip())

    def summary(self):
        """'name stopped (code 0), ...': how each process ended."""
        return ", ".join(f"{c.spec.name} {c.outcome()}" for c in self.children)

    def child(self, name):
        return next(c for c in self.children if c.spec.name == name)

    # -- supervision --

    def _step(self, wait):
        self._tick(wait)
        end = self._reap()
        if end is None and self._gate is not None:
            end = self._check_gate()
        if end is None:
            end = self._start_until_gate()
        if end is None and not self.starting and self._all_done():
            end = EXIT_OK, self._done_message()
        if end is not None:
            code, message = end
            running = any(c.state in ("running", "restarting") for c in self.children)
            self.output.note(message + ("; stopping the others" if running else ""))
            self._stop_all()
            self.end = End(code, message)

    def _tick(self, wait):
        if self._watch is not None:
            self._watch.pump(wait)
        elif wait > 0:
            time.sleep(wait)

    def _event(self, child, what, text):
        self._events.append(Event(child.spec.name, what, child.returncode, text))

    def _all_done(self):
        """True when the launch has nothing left to wait for."""
        if any(c.spec.exit_ends_launch for c in self.children):
            return False  # such a process ends the launch itself
        required = [c for c in self.children if c.spec.required]
        return all(c.state == "ended" for c in (required or self.children))

    def _done_message(self):
        if any(c.spec.required for c in self.children):
            return "every required process has ended with code 0"
        return "every process has ended"

    def _reap(self):
        """Notes ended runs, restarts what is due; returns (exit code, message) to end the launch."""
        now = time.monotonic()
        for child in self.children:
            returncode = child.poll()
            if returncode is not None:
                end = self._on_exit(child, returncode, now)
                if end is not None:
                    return end
        for child in self.children:
            if child.state == "restarting" and now >= child.restart_at:
                try:
                    child.start()
                except OSError as error:
                    return EXIT_STARTUP, f"cannot restart '{child.spec.name}': {error}"
                self.output.note(f"restarted '{child.spec.name}' (pid {child.popen.pid})")
                self._event(child, "restarted", f"restarted (pid {child.popen.pid})")
        return None

    def _on_exit(self, child, returncode, now):
        spec = child.spec
        if returncode != 0 and spec.restart == "on-failure" and child.restarts < spec.max_restarts:
            child.restarts += 1
            child.state = "restarting"
            child.restart_at = now + spec.restart_delay
            text = (f"process '{spec.name}' exited with {describe_exit(returncode)}; "
                    f"restarting in {spec.restart_delay:g} s (restart {child.restarts} of {spec.max_restarts})")
            self.output.note(text)
            self._event(child, "restarting", text)
            return None
        child.state = "ended"
        after = ""
        if child.restarts:
            after = f" after {child.restarts} restart{'s' if child.restarts > 1 else ''}"
        ended = f"exited with {describe_exit(returncode)}{after}"
        self._event(child, "exited", f"process '{spec.name}' {ended}")
        if spec.exit_ends_launch:
            return shell_exit_code(returncode), f"process '{spec.name}' {ended}; it ends the launch"
        if returncode != 0 and spec.required:
            return EXIT_FAILED, f"required process '{spec.name}' {ended}"
        if returncode != 0:
            self.output.note(f"process '{spec.name}' (required: false) {ended}; the launch goes on")
        else:
            self.output.note(f"process '{spec.name}' {ended}")
        return None

    def _start_until_gate(self):
        """Starts queued children until one has a readiness condition to wait for."""
        while self._gate is None and self._queue:
            child = self._queue.pop(0)
            ready = child.spec.ready
            if ready and ready.kind == "channel":
                self._watch.watch(ready.value)  # before the start, so no first message is missed
            try:
                child.start()
            except OSError as error:
                return EXIT_STARTUP, f"cannot start '{child.spec.name}': {error}"
            self.started.append(child)
            self.output.note(f"started '{child.spec.name}' (pid {child.popen.pid}): "
                             f"{shlex.join(child.spec.argv)}")
            if ready:
                self._gate = child
        return None

    def _check_gate(self):
        """Whether the gating child is ready; (exit code, message) to end the launch, or None."""
        child = self._gate
        spec, ready = child.spec, child.spec.ready
        if child.state == "restarting":
            return None
        if child.state == "ended":
            self._release(child)
            self.output.note(f"process '{spec.name}' ended before it was ready; starting the next")
            return None
        elapsed = time.monotonic() - child.started_at
        if self._is_ready(child, elapsed):
            self._release(child)
            self.output.note(f"'{spec.name}' is ready: {ready.met()} after {elapsed:.1f} s")
            return None
        if ready.kind == "delay" or elapsed <= ready.timeout:
            return None
        self._release(child)
        late = (f"process '{spec.name}' not ready after {ready.timeout:g} s "
                f"(waited for {ready.waiting_for(self.spec.lcm_url)})")
        if spec.required:
            return EXIT_STARTUP, "required " + late
        self.output.note(late + "; it is not required, so the launch goes on")
        return None

    def _is_ready(self, child, elapsed):
        ready = child.spec.ready
        if ready.kind == "channel":
            return ready.value in self._watch.seen
        if ready.kind == "output":
            return child.output_matched.is_set()
        return elapsed >= ready.value

    def _release(self, child):
        """Ends the wait for a child's readiness; closes LCM when no channel is left to watch."""
        self._gate = None
        if child.spec.ready.kind == "channel":
            self._watch.unwatch(child.spec.ready.value)
            pending = [c for c in self.children if c.state == "pending"
                       and c.spec.ready and c.spec.ready.kind == "channel"]
            if not pending:
                self._watch = None  # dropping the LCM object closes its socket

    # -- stopping --

    def _requested_stop_code(self):
        """After a requested stop: 0 when every process stopped by itself after the SIGINT."""
        unclean = [c for c in self.children if c.stopping
                   and (c.killed or c.returncode not in CLEAN_STOP_CODES)]
        return EXIT_FAILED if unclean else EXIT_OK

    def _stop_all(self):
        """Stops every child in reverse start order."""
        if self._stopped:
            return
        self._stopped = True
        self._queue, self._gate = [], None
        for child in self.children:
            if child.state in ("restarting", "pending"):
                child.cancelled = child.state == "restarting"
                child.state = "ended"  # nothing to stop
        for child in reversed(self.started):
            if child.state == "running":
                self._stop_one(child)

    def _stop_one(self, child):
        spec = child.spec
        self.output.note(f"stopping '{spec.name}' (SIGINT)")
        child.stopping = True
        child.signal_group(signal.SIGINT)
        deadline = time.monotonic() + spec.stop_timeout
        while child.state == "running":
            self._reap_quietly()
            if child.state != "running":
                break
            if self.kill_now:
                self._kill_all()
                break
            if time.monotonic() >= deadline:
                self.output.note(f"process '{spec.name}' did not stop within {spec.stop_timeout:g} s "
                                 "of SIGINT; sending SIGKILL")
                self._kill(child)
                break
            time.sleep(0.02)

    def _reap_quietly(self):
        """Notes ended runs while stopping: no restarts, no decisions."""
        for child in self.children:
            if child.poll() is not None:
                child.state = "ended"

    def _kill(self, child):
        child.killed = True
        child.signal_group(signal.SIGKILL)
        try:
            child.returncode = child.popen.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.output.note(f"process '{child.spec.name}' (pid {child.popen.pid}) survives SIGKILL")
        child.state = "ended"

    def _kill_all(self):
        self.output.note("second signal: killing every process (SIGKILL)")
        for child in self.children:
            if child.state == "running":
                child.stopping = True
                self._kill(child)

    def _close(self):
        """Waits (briefly) for the last output, then closes the output files."""
        deadline = time.monotonic() + 2.0
        for child in self.children:
            child.join_output(deadline)
        self._watch = None
        self.output.close()
