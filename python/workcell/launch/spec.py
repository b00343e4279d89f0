"""The launch-file reader: a launch file (YAML, docs/launch.md) read and checked as a whole into a
LaunchSpec, or LaunchFileError listing every mistake as `file:line: where: what`; nothing is
started when anything is wrong. The YAML itself is read by workcell.config (line numbers,
repeated keys refused); workcell.launch.supervisor runs the result.
"""
from __future__ import annotations

import difflib
import math
import os
import re
import shutil
import sys
from dataclasses import dataclass

from workcell import config, paths
from workcell.bus import DEFAULT_LCM_URL

BUILTIN_VARIABLES = ("WORKCELL_ROOT", "WORKCELL_BUILD_DIR", "PYTHON", "LCM_URL")
TOP_LEVEL_KEYS = ("description", "lcm_url", "variables", "processes")
PROCESS_KEYS = ("name", "command", "args", "environment", "required", "restart", "max_restarts",
                "restart_delay", "ready", "ready_timeout", "stop_timeout", "exit_ends_launch")
READY_KINDS = ("channel", "output", "delay")
RESTART_POLICIES = ("never", "on-failure")

_NAME = re.compile(r"[A-Za-z0-9_.-]+\Z")
_VARIABLE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_CHANNEL = re.compile(r"[A-Za-z0-9_./-]+\Z")
_REFERENCE = re.compile(r"\$(\$|\{([^{}]*)\})")  # $$ or ${NAME}
_Mapping = config._Mapping  # a YAML mapping with its line and the line of each key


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
        "WORKCELL_ROOT": str(paths.ROOT),
        "WORKCELL_BUILD_DIR": str(paths.build_dir()),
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
            if path.startswith(str(paths.build_dir()) + os.sep):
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
        text = config.read_text(path)
    except config.ConfigError as error:
        raise LaunchFileError([str(error)]) from None
    try:
        top = config.parse(text, str(path))
    except config.ConfigError as error:
        raise LaunchFileError([str(error)]) from None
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
