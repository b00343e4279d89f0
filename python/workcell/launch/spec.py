"""Start the processes of a launch file and supervise them: `tools/workcell launch FILE`.

A launch file (YAML; the format is docs/launch.md) lists processes in start order. The launcher
reads and checks the whole file first and starts nothing if anything is wrong. Then it starts each
process in a process group of its own, waits for the process's readiness condition (the first LCM
message on a channel, a line of its output, or a delay) before it starts the next one, prefixes
every line the processes print with their name, and supervises them:

- a process with `restart: on-failure` is started again when it exits non-zero, up to
  `max_restarts` times;
- when a required process fails, or an `exit_ends_launch` process ends, the others are stopped;
- Ctrl-C, SIGTERM and SIGHUP are forwarded as SIGINT to every process group in reverse start
  order, one process at a time; a process still running `stop_timeout` seconds later gets
  SIGKILL. A second Ctrl-C kills everything at once.

Exit codes: 0 a clean end; 1 a required process failed, or a requested stop was not clean;
2 bad command line or launch file (nothing started); 3 a process could not be started or was not
ready in time; 124 --timeout expired; otherwise the exit code of the `exit_ends_launch` process
that ended the launch (128 + N when signal N killed it).
"""
from __future__ import annotations

import argparse
import difflib
import math
import os
import re
import select
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

import workcell
from workcell.bus import DEFAULT_LCM_URL
from workcell.cli import positive_number

ROOT = Path(workcell.__file__).resolve().parents[2]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_STARTUP = 3
EXIT_TIMEOUT = 124

BUILTIN_VARIABLES = ("WORKCELL_ROOT", "WORKCELL_BUILD_DIR", "PYTHON", "LCM_URL")
TOP_LEVEL_KEYS = ("description", "lcm_url", "variables", "processes")
PROCESS_KEYS = ("name", "command", "args", "environment", "required", "restart", "max_restarts",
                "restart_delay", "ready", "ready_timeout", "stop_timeout", "exit_ends_launch")
READY_KINDS = ("channel", "output", "delay")
RESTART_POLICIES = ("never", "on-failure")

# Exit statuses that count as "stopped cleanly" after the launcher's SIGINT: exit 0, death by
# that SIGINT, or a shell's 128 + SIGINT.
CLEAN_STOP_CODES = (0, -signal.SIGINT, 128 + signal.SIGINT)

_NAME = re.compile(r"[A-Za-z0-9_.-]+\Z")
_VARIABLE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_CHANNEL = re.compile(r"[A-Za-z0-9_./-]+\Z")
_REFERENCE = re.compile(r"\$(\$|\{([^{}]*)\})")  # $$ or ${NAME}


class LaunchFileError(Exception):
    """The launch file or the command line is wrong; `problems` lists every mistake found."""

    def __init__(self, problems):
        super().__init__("\n".join(problems))
        self.problems = list(problems)


# ---------------------------------------------------------------------------------------------
# The launch file: what it says, once read and checked
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Readiness:
    """When a started process counts as ready, so that the next one may start."""
    kind: str        # "channel", "output" or "delay"
    value: object    # channel name, text to look for in a line, or seconds
    timeout: float   # s, for "channel" and "output"

    def waiting_for(self, lcm_url):
        """What the launcher waits for, as words: 'the first message on channel X at URL'."""
        if self.kind == "channel":
            return f"the first message on channel '{self.value}' at {lcm_url}"
        if self.kind == "output":
            return f"a line containing {self.value!r}"
        return f"a delay of {self.value:g} s"

    def met(self):
        """What happened, as words: 'a message on DSA_STATUS'."""
        if self.kind == "channel":
            return f"a message on {self.value}"
        if self.kind == "output":
            return f"it printed {self.value!r}"
        return f"the delay of {self.value:g} s passed"


@dataclass(frozen=True)
class ProcessSpec:
    name: str
    argv: tuple                  # the resolved executable, then the arguments
    environment: dict            # added to the launcher's environment
    required: bool = True
    restart: str = "never"
    max_restarts: int = 3
    restart_delay: float = 1.0
    ready: Readiness | None = None
    stop_timeout: float = 5.0
    exit_ends_launch: bool = False


@dataclass(frozen=True)
class LaunchSpec:
    path: str
    lcm_url: str
    description: str
    processes: tuple             # the processes to start, in start order


class _Mapping(dict):
    """A YAML mapping that remembers its line and the line of each key (1-based)."""
    line = 0
    key_lines: dict = {}


class _Loader(yaml.SafeLoader):
    """SafeLoader that keeps line numbers and refuses repeated keys."""


def _construct_mapping(loader, node):
    mapping = _Mapping()
    mapping.line = node.start_mark.line + 1
    mapping.key_lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, (str, int, float, bool)) or key is None:
            raise yaml.constructor.ConstructorError(
                None, None, "a mapping key must be a plain word", key_node.start_mark)
        if key in mapping:
            raise yaml.constructor.ConstructorError(
                None, None, f"repeated key '{key}'", key_node.start_mark)
        mapping[key] = loader.construct_object(value_node, deep=True)
        mapping.key_lines[key] = key_node.start_mark.line + 1
    return mapping


_Loader.add_constructor("tag:yaml.org,2002:map", _construct_mapping)


class _Problems:
    """Collects every mistake in a launch file as 'file:line: where: what', in line order."""

    def __init__(self, path):
        self.path = path
        self._found = []  # (line, text); command-line problems (no line) come last

    def add(self, line, where, what):
        place = f"{self.path}:{line}" if line else self.path
        text = f"{place}: {where}: {what}" if where else f"{place}: {what}"
        self._found.append((line or math.inf, text))

    @property
    def items(self):
        return [text for _, text in sorted(self._found, key=lambda found: found[0])]


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_text(value):
    """A string, or a number that YAML read from unquoted digits (`--duration 2`)."""
    return isinstance(value, str) or _is_number(value)


def _unknown_keys(mapping, known, where, problems):
    for key in mapping:
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (known: {', '.join(known)})"
            problems.add(mapping.key_lines.get(key, mapping.line), where,
                         f"unknown key '{key}'{hint}")


class _Substitution:
    """Replaces ${NAME} (and $$ by $) from a table of variables; records which names are used."""

    def __init__(self, values):
        self.values = dict(values)
        self.used = set()

    def apply(self, text):
        """The text with its references replaced; raises ValueError naming what is wrong."""
        if "${" in _REFERENCE.sub("", text):
            raise ValueError(f"unterminated '${{' in {text!r}")

        def replace(match):
            if match.group(1) == "$":
                return "$"
            name = match.group(2)
            if name not in self.values:
                known = ", ".join(sorted(self.values))
                raise ValueError(f"unknown variable ${{{name}}} (known: {known}; define it under "
                                 f"'variables:' or with --set {name or 'NAME'}=VALUE)")
            self.used.add(name)
            return self.values[name]

        return _REFERENCE.sub(replace, text)


def _builtin_variables(lcm_url):
    return {
        "WORKCELL_ROOT": str(ROOT),
        "WORKCELL_BUILD_DIR": str(Path(workcell.BUILD_DIR).resolve()),
        "PYTHON": sys.executable,
        "LCM_URL": lcm_url,
    }


def _read_variables(top, substitution, overrides, problems):
    """Adds the file's `variables:` to the substitution, in order; --set replaces a value."""
    variables = top.get("variables", _Mapping())
    line = top.key_lines.get("variables", top.line)
    if not isinstance(variables, _Mapping):
        problems.add(line, "key 'variables'", "must be a mapping of NAME: value")
        return
    for name, raw in variables.items():
        where = f"variable '{name}'"
        key_line = variables.key_lines.get(name, line)
        if not isinstance(name, str) or not _VARIABLE_NAME.match(name):
            problems.add(key_line, where, "a name is letters, digits and _, not starting with a digit")
        elif name in BUILTIN_VARIABLES:
            problems.add(key_line, where, "is built in and cannot be redefined")
        elif name in overrides:
            substitution.values[name] = overrides[name]
        elif not _is_text(raw):
            problems.add(key_line, where, "must be a string or a number")
        else:
            try:
                substitution.values[name] = substitution.apply(str(raw))
            except ValueError as error:
                problems.add(key_line, where, str(error))
    for name, value in overrides.items():
        substitution.values.setdefault(name, value)


def _check_number(entry, key, default, problems, where, minimum=0.0, allow_zero=True):
    value = entry.get(key, default)
    line = entry.key_lines.get(key, entry.line)
    if not _is_number(value) or value < minimum or (value == minimum and not allow_zero):
        bound = f"≥ {minimum:g}" if allow_zero else f"> {minimum:g}"
        problems.add(line, f"{where}, key '{key}'", f"must be a number {bound}, not {value!r}")
        return default
    return float(value)


def _check_bool(entry, key, default, problems, where):
    value = entry.get(key, default)
    if not isinstance(value, bool):
        problems.add(entry.key_lines.get(key, entry.line), f"{where}, key '{key}'",
                     f"must be true or false, not {value!r}")
        return default
    return value


def _substituted(text, substitution, problems, line, where):
    try:
        return substitution.apply(text)
    except ValueError as error:
        problems.add(line, where, str(error))
        return text


def _read_readiness(entry, substitution, problems, where):
    if "ready" not in entry:
        if "ready_timeout" in entry:
            problems.add(entry.key_lines["ready_timeout"], f"{where}, key 'ready_timeout'",
                         "needs a 'ready' condition")
        return None
    ready = entry["ready"]
    line = entry.key_lines["ready"]
    if not isinstance(ready, _Mapping) or len(ready) != 1 or next(iter(ready)) not in READY_KINDS:
        problems.add(line, f"{where}, key 'ready'", "must be exactly one of {channel: NAME}, "
                     "{output: TEXT} or {delay: SECONDS}")
        return None
    kind, value = next(iter(ready.items()))
    timeout = _check_number(entry, "ready_timeout", 10.0, problems, where, allow_zero=False)
    if kind == "delay":
        if "ready_timeout" in entry:
            problems.add(entry.key_lines["ready_timeout"], f"{where}, key 'ready_timeout'",
                         "does not apply to a delay")
        if not _is_number(value) or value < 0:
            problems.add(line, f"{where}, key 'ready.delay'", f"must be seconds ≥ 0, not {value!r}")
            return None
        return Readiness("delay", float(value), timeout)
    if not isinstance(value, str) or not value:
        problems.add(line, f"{where}, key 'ready.{kind}'", f"must be a non-empty string, not {value!r}")
        return None
    value = _substituted(value, substitution, problems, line, f"{where}, key 'ready.{kind}'")
    if kind == "channel" and not _CHANNEL.match(value):
        problems.add(line, f"{where}, key 'ready.channel'",
                     f"{value!r} is not a channel name (letters, digits, _ . - /)")
    return Readiness(kind, value, timeout)


def _read_text_list(entry, key, substitution, problems, where):
    values = entry.get(key, [])
    line = entry.key_lines.get(key, entry.line)
    if not isinstance(values, list) or not all(_is_text(v) for v in values):
        problems.add(line, f"{where}, key '{key}'", "must be a list of strings (or numbers)")
        return []
    return [_substituted(str(v), substitution, problems, line, f"{where}, key '{key}'") for v in values]


def _read_environment(entry, substitution, problems, where):
    environment = entry.get("environment", _Mapping())
    line = entry.key_lines.get("environment", entry.line)
    if not isinstance(environment, _Mapping):
        problems.add(line, f"{where}, key 'environment'", "must be a mapping of NAME: value")
        return {}
    result = {}
    for name, value in environment.items():
        key_line = environment.key_lines.get(name, line)
        here = f"{where}, key 'environment.{name}'"
        if not isinstance(name, str) or not name or "=" in name:
            problems.add(key_line, here, "is not an environment variable name")
        elif not _is_text(value):
            problems.add(key_line, here, f"must be a string or a number, not {value!r}")
        else:
            result[name] = _substituted(str(value), substitution, problems, key_line, here)
    return result


def _read_process(entry, index, substitution, problems):
    """One entry of `processes:` as a dict of checked fields (command not resolved yet)."""
    where = f"processes[{index}]"
    if not isinstance(entry, _Mapping):
        problems.add(None, where, "must be a mapping with at least 'name' and 'command'")
        return None
    name = entry.get("name")
    if isinstance(name, str) and _NAME.match(name):
        where = f"process '{name}'"
    else:
        problems.add(entry.key_lines.get("name", entry.line), f"{where}, key 'name'",
                     "is required: letters, digits, _ . - (no spaces)")
        name = None
    _unknown_keys(entry, PROCESS_KEYS, where, problems)

    command = entry.get("command")
    command_line = entry.key_lines.get("command", entry.line)
    if not isinstance(command, str) or not command.strip():
        problems.add(command_line, f"{where}, key 'command'", "is required: the program to run")
        command = None
    else:
        command = _substituted(command, substitution, problems, command_line, f"{where}, key 'command'")

    restart = entry.get("restart", "never")
    if restart not in RESTART_POLICIES:
        problems.add(entry.key_lines.get("restart", entry.line), f"{where}, key 'restart'",
                     f"must be never or on-failure, not {restart!r}")
        restart = "never"
    for key in ("max_restarts", "restart_delay"):
        if key in entry and restart != "on-failure":
            problems.add(entry.key_lines[key], f"{where}, key '{key}'", "needs restart: on-failure")
    max_restarts = entry.get("max_restarts", 3)
    if not isinstance(max_restarts, int) or isinstance(max_restarts, bool) or max_restarts < 0:
        problems.add(entry.key_lines.get("max_restarts", entry.line), f"{where}, key 'max_restarts'",
                     f"must be a whole number ≥ 0, not {max_restarts!r}")
        max_restarts = 3

    return {
        "name": name, "where": where, "line": entry.line, "command": command,
        "command_line": command_line,
        "args": _read_text_list(entry, "args", substitution, problems, where),
        "environment": _read_environment(entry, substitution, problems, where),
        "required": _check_bool(entry, "required", True, problems, where),
        "restart": restart,
        "max_restarts": max_restarts,
        "restart_delay": _check_number(entry, "restart_delay", 1.0, problems, where),
        "ready": _read_readiness(entry, substitution, problems, where),
        "stop_timeout": _check_number(entry, "stop_timeout", 5.0, problems, where, allow_zero=False),
        "exit_ends_launch": _check_bool(entry, "exit_ends_launch", False, problems, where),
    }


def _resolve_executable(command, search_path):
    """The absolute path of the program, or raises ValueError saying why there is none."""
    if "/" in command:
        path = os.path.abspath(command)
        if not os.path.isfile(path):
            hint = ""
            if path.startswith(str(Path(workcell.BUILD_DIR).resolve()) + os.sep):
                hint = " (is the build done? tools/workcell build)"
            raise ValueError(f"no executable '{command}'{hint}")
        if not os.access(path, os.X_OK):
            raise ValueError(f"'{command}' is not executable")
        return path
    found = shutil.which(command, path=search_path)
    if found is None:
        raise ValueError(f"no program '{command}' on PATH")
    return found


def _parse_yaml(path):
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise LaunchFileError([f"{path}: cannot read the launch file ({error})"]) from None
    try:
        top = yaml.load(text, Loader=_Loader)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        line = f":{mark.line + 1}" if mark else ""
        raise LaunchFileError([f"{path}{line}: malformed YAML: {error.problem or error}"]) from None
    except yaml.YAMLError as error:
        raise LaunchFileError([f"{path}: malformed YAML: {error}"]) from None
    if not isinstance(top, _Mapping):
        raise LaunchFileError([f"{path}: a launch file is a mapping with a 'processes' list"])
    return top


def load_launch(path, lcm_url=None, overrides=None, only=None):
    """Reads and checks a launch file; returns the LaunchSpec or raises LaunchFileError.

    lcm_url replaces the file's `lcm_url`, overrides (--set) replace or add variables, and only
    (a list of names) restricts the processes to start. Every mistake is reported, not the first.
    """
    overrides = dict(overrides or {})
    path = str(path)
    top = _parse_yaml(path)
    problems = _Problems(path)
    _unknown_keys(top, TOP_LEVEL_KEYS, "", problems)

    description = top.get("description", "")
    if not isinstance(description, str):
        problems.add(top.key_lines["description"], "key 'description'", "must be a string")
    file_url = top.get("lcm_url", DEFAULT_LCM_URL)
    if not isinstance(file_url, str) or not file_url:
        problems.add(top.key_lines.get("lcm_url"), "key 'lcm_url'", "must be an LCM URL string")
        file_url = DEFAULT_LCM_URL
    url = lcm_url or file_url

    for name in overrides:
        if name in BUILTIN_VARIABLES:
            problems.add(None, f"--set {name}", "is built in"
                         + (" (use --lcm-url)" if name == "LCM_URL" else ""))
    substitution = _Substitution(_builtin_variables(url))
    _read_variables(top, substitution, overrides, problems)

    entries = top.get("processes")
    if not isinstance(entries, list) or not entries:
        problems.add(top.key_lines.get("processes", top.line), "key 'processes'",
                     "is required: a non-empty list of processes")
        entries = []
    processes = [_read_process(entry, i, substitution, problems) for i, entry in enumerate(entries)]
    processes = [p for p in processes if p is not None]

    seen = {}
    for process in processes:
        name = process["name"]
        if name in seen:
            problems.add(process["line"], process["where"],
                         f"repeated name (first at line {seen[name]})")
        elif name:
            seen[name] = process["line"]

    for name in overrides:
        if name not in BUILTIN_VARIABLES and name not in substitution.used:
            problems.add(None, f"--set {name}", "the launch file uses no such variable")

    selected = processes
    if only:
        unknown = [n for n in only if n not in seen]
        if unknown:
            problems.add(None, "--only", f"no process named {', '.join(unknown)} "
                         f"(the file has: {', '.join(seen)})")
        selected = [p for p in processes if p["name"] in only]

    specs = []
    for process in selected:
        spec = _finish_process(process, url, problems)
        if spec:
            specs.append(spec)
    if problems.items:
        raise LaunchFileError(problems.items)
    return LaunchSpec(path=path, lcm_url=url, description=description, processes=tuple(specs))


def _finish_process(process, url, problems):
    """Resolves the program of one checked process; None if that fails."""
    if process["command"] is None:
        return None
    search_path = process["environment"].get("PATH", os.environ.get("PATH", os.defpath))
    try:
        executable = _resolve_executable(process["command"], search_path)
    except ValueError as error:
        problems.add(process["command_line"], f"{process['where']}, key 'command'", str(error))
        return None
    fields = {k: process[k] for k in ("name", "environment", "required", "restart", "max_restarts",
                                      "restart_delay", "ready", "stop_timeout", "exit_ends_launch")}
    return ProcessSpec(argv=(executable, *process["args"]), **fields)


# ---------------------------------------------------------------------------------------------
# Running: children, their output, readiness, supervision
# ---------------------------------------------------------------------------------------------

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
    """Prints whole lines only, each process's with its name in a column of equal width."""

    def __init__(self, width):
        self._lock = threading.Lock()
        self._width = width

    def line(self, sink, name, text):
        self._write(sink, f"[{name:<{self._width}}] {text}")

    def note(self, text):
        self._write(sys.stderr, f"launch: {text}\n")

    def _write(self, sink, text):
        with self._lock:
            try:
                sink.write(text)
                sink.flush()
            except (BrokenPipeError, ValueError):
                pass  # our own output was closed; keep supervising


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
        env["WORKCELL_BUILD_DIR"] = str(Path(workcell.BUILD_DIR).resolve())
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


class _Supervisor:
    TICK = 0.05  # s between checks of the children

    def __init__(self, launch, timeout=None):
        self.launch = launch
        self.timeout = timeout
        width = max(len(p.name) for p in launch.processes)
        self.output = _Output(width)
        self.children = [_Child(p, launch.lcm_url, self.output) for p in launch.processes]
        self.started = []             # children in the order they were first started
        self.stop_signal = None       # the signal that asked the launch to stop
        self.kill_now = False         # a second signal: kill everything at once
        self.stopping_all = False
        needs_lcm = any(p.ready and p.ready.kind == "channel" for p in launch.processes)
        self.watch = _ChannelWatch(launch.lcm_url) if needs_lcm else None

    # -- signals --

    def _on_signal(self, signum, _frame):
        if self.stop_signal is None and not self.stopping_all:
            self.stop_signal = signum
        else:
            self.kill_now = True

    def run(self):
        """Runs the launch to its end; returns the launcher's exit code."""
        handled = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
        previous = {s: signal.signal(s, self._on_signal) for s in handled}
        try:
            code = self._supervise()
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
        deadline = time.monotonic() + 2.0
        for child in self.children:
            child.join_output(deadline)
        summary = ", ".join(f"{c.spec.name} {c.outcome()}" for c in self.children)
        self.output.note(f"summary: {summary}; exit {code}")
        return code

    # -- the main loop --

    def _supervise(self):
        begin = time.monotonic()
        queue = list(self.children)
        gate = None  # the started child whose readiness the next start waits for
        while True:
            self._tick()
            if self.stop_signal is not None:
                name = signal.Signals(self.stop_signal).name
                self.output.note(f"{name} received; stopping every process (again to kill them at once)")
                return self._stop_all(self._requested_stop_code)
            if self.timeout is not None and time.monotonic() - begin >= self.timeout:
                self.output.note(f"--timeout {self.timeout:g} s reached; stopping every process")
                return self._stop_all(lambda: EXIT_TIMEOUT)
            end = self._reap()
            if end is None and gate is not None:
                end, gate = self._check_gate(gate)
            if end is None:
                end, gate = self._start_until_gate(queue, gate)
            if end is None and not queue and gate is None and self._all_done():
                end = EXIT_OK, self._done_message()
            if end is not None:
                code, message = end
                running = any(c.state in ("running", "restarting") for c in self.children)
                self.output.note(message + ("; stopping the others" if running else ""))
                return self._stop_all(lambda: code)

    def _tick(self):
        if self.watch is not None:
            self.watch.pump(self.TICK)
        else:
            time.sleep(self.TICK)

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
        return None

    def _on_exit(self, child, returncode, now):
        spec = child.spec
        if returncode != 0 and spec.restart == "on-failure" and child.restarts < spec.max_restarts:
            child.restarts += 1
            child.state = "restarting"
            child.restart_at = now + spec.restart_delay
            self.output.note(f"process '{spec.name}' exited with {describe_exit(returncode)}; "
                             f"restarting in {spec.restart_delay:g} s "
                             f"(restart {child.restarts} of {spec.max_restarts})")
            return None
        child.state = "ended"
        after = ""
        if child.restarts:
            after = f" after {child.restarts} restart{'s' if child.restarts > 1 else ''}"
        ended = f"exited with {describe_exit(returncode)}{after}"
        if spec.exit_ends_launch:
            return shell_exit_code(returncode), f"process '{spec.name}' {ended}; it ends the launch"
        if returncode != 0 and spec.required:
            return EXIT_FAILED, f"required process '{spec.name}' {ended}"
        if returncode != 0:
            self.output.note(f"process '{spec.name}' (required: false) {ended}; the launch goes on")
        else:
            self.output.note(f"process '{spec.name}' {ended}")
        return None

    def _start_until_gate(self, queue, gate):
        """Starts queued children until one has a readiness condition to wait for."""
        while gate is None and queue:
            child = queue.pop(0)
            ready = child.spec.ready
            if ready and ready.kind == "channel":
                self.watch.watch(ready.value)  # before the start, so no first message is missed
            try:
                child.start()
            except OSError as error:
                return (EXIT_STARTUP, f"cannot start '{child.spec.name}': {error}"), None
            self.started.append(child)
            self.output.note(f"started '{child.spec.name}' (pid {child.popen.pid}): "
                             f"{shlex.join(child.spec.argv)}")
            if ready:
                gate = child
        return None, gate

    def _check_gate(self, child):
        """Whether the gating child is ready; returns (end or None, the gate still to wait for)."""
        spec, ready = child.spec, child.spec.ready
        if child.state == "restarting":
            return None, child
        if child.state == "ended":
            self._release(child)
            self.output.note(f"process '{spec.name}' ended before it was ready; starting the next")
            return None, None
        elapsed = time.monotonic() - child.started_at
        if self._is_ready(child, elapsed):
            self._release(child)
            self.output.note(f"'{spec.name}' is ready: {ready.met()} after {elapsed:.1f} s")
            return None, None
        if ready.kind == "delay" or elapsed <= ready.timeout:
            return None, child
        self._release(child)
        late = (f"process '{spec.name}' not ready after {ready.timeout:g} s "
                f"(waited for {ready.waiting_for(self.launch.lcm_url)})")
        if spec.required:
            return (EXIT_STARTUP, "required " + late), None
        self.output.note(late + "; it is not required, so the launch goes on")
        return None, None

    def _is_ready(self, child, elapsed):
        ready = child.spec.ready
        if ready.kind == "channel":
            return ready.value in self.watch.seen
        if ready.kind == "output":
            return child.output_matched.is_set()
        return elapsed >= ready.value

    def _release(self, child):
        """Ends the wait for a child's readiness; closes LCM when no channel is left to watch."""
        if child.spec.ready.kind == "channel":
            self.watch.unwatch(child.spec.ready.value)
            pending = [c for c in self.children if c.state == "pending"
                       and c.spec.ready and c.spec.ready.kind == "channel"]
            if not pending:
                self.watch = None  # dropping the LCM object closes its socket

    # -- stopping --

    def _requested_stop_code(self):
        """After Ctrl-C or SIGTERM: 0 when every process stopped by itself after the SIGINT."""
        unclean = [c for c in self.children if c.stopping
                   and (c.killed or c.returncode not in CLEAN_STOP_CODES)]
        return EXIT_FAILED if unclean else EXIT_OK

    def _stop_all(self, exit_code):
        """Stops every child in reverse start order; returns exit_code() once all have ended."""
        self.stopping_all = True
        for child in self.children:
            if child.state in ("restarting", "pending"):
                child.cancelled = child.state == "restarting"
                child.state = "ended"  # nothing to stop
        for child in reversed(self.started):
            if child.state == "running":
                self._stop_one(child)
        return exit_code()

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


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------

def _variable_assignment(text):
    name, equals, value = text.partition("=")
    if not equals or not _VARIABLE_NAME.match(name):
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, not {text!r}")
    return name, value


def build_parser():
    parser = argparse.ArgumentParser(
        prog="tools/workcell launch",
        description="Start the processes of a launch file (launch/*.yaml; format in docs/launch.md), "
                    "prefix their output with their names, and supervise them. Ctrl-C stops them all.",
        epilog="exit codes: 0 clean end; 1 a required process failed or did not stop cleanly; "
               "2 bad command line or launch file, nothing started; 3 a process could not start or "
               "was not ready in time; 124 --timeout expired; otherwise the exit code of the "
               "exit_ends_launch process that ended the launch")
    parser.add_argument("file", help="the launch file (YAML)")
    parser.add_argument("--lcm-url", help=f"LCM URL for every process, instead of the file's lcm_url "
                                          f"(which defaults to {DEFAULT_LCM_URL})")
    parser.add_argument("--set", dest="overrides", metavar="NAME=VALUE", action="append",
                        type=_variable_assignment, default=[],
                        help="set a variable used as ${NAME} in the file (repeatable)")
    parser.add_argument("--only", metavar="NAME,...", action="append", default=[],
                        help="start only these processes (comma-separated; repeatable)")
    parser.add_argument("--timeout", metavar="S", type=positive_number,
                        help="stop everything after S seconds and exit 124")
    parser.add_argument("--check", action="store_true",
                        help="check the file and print what would run, start nothing")
    return parser


def _print_plan(launch):
    print(f"{launch.path}: {len(launch.processes)} process(es) on {launch.lcm_url}")
    for spec in launch.processes:
        extras = [] if spec.required else ["required: false"]
        if spec.ready:
            extras.append(f"then waits for {spec.ready.waiting_for(launch.lcm_url)}")
        if spec.restart != "never":
            extras.append(f"restart on failure up to {spec.max_restarts}x")
        if spec.exit_ends_launch:
            extras.append("its exit ends the launch")
        suffix = f"  [{'; '.join(extras)}]" if extras else ""
        print(f"  {spec.name}: {shlex.join(spec.argv)}{suffix}")


def main(argv=None):
    args = build_parser().parse_args(argv)
    only = [name.strip() for group in args.only for name in group.split(",") if name.strip()]
    try:
        launch = load_launch(args.file, lcm_url=args.lcm_url, overrides=dict(args.overrides),
                             only=only or None)
        if args.check:
            _print_plan(launch)
            return EXIT_OK
        supervisor = _Supervisor(launch, timeout=args.timeout)
    except LaunchFileError as error:
        for problem in error.problems:
            print(f"launch: error: {problem}", file=sys.stderr)
        print("launch: nothing was started", file=sys.stderr)
        return EXIT_USAGE
    return supervisor.run()


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C before anything was started
        sys.exit(128 + signal.SIGINT)
