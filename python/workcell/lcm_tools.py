"""workcell.lcm_tools: lcm-spy set up for the workcell types, the logger's frame, and replay.

LCM's tools are the ones the lcm wheel ships (site-packages/bin and share/java); this module finds
them, puts the project's types jar (<build>/lcmtypes/workcell_lcmtypes.jar) on lcm-spy's class
path so that every channel decodes, names log files, forwards Ctrl-C so the logger (the project's
workcell_logger, cli/log.py) closes its file cleanly, and says plainly what is missing. Replay
reads the log with workcell.logfile (not lcm-logplayer, which crashes on a corrupt length and
stops quietly at a bad sync word): what comes before damage is played, then the damage is named
with its byte offset and the command fails. The commands `tools/workcell spy|log|replay` are
workcell.cli.spy, .log and .replay; docs/tools.md.
"""
import contextlib
import importlib
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import traceback
import warnings
import zipfile
from pathlib import Path

import workcell
from workcell.bus import DEFAULT_LCM_URL, default_url, message_types, parse_lcm_url
from workcell.logfile import SYNC_BYTES  # every lcm-logger event starts with it

TYPES_JAR = Path("lcmtypes") / "workcell_lcmtypes.jar"
LOGGER_RECEIVE_BUFFER = 4 * 1024 * 1024  # bytes asked for the logger's socket
# Besides lcm.jar, lcm-spy's charts need these (the wheel's lcm-spy script lists the same).
SPY_SUPPORT_JARS = ("jchart2d-*.jar", "xmlgraphics-commons-*.jar", "jide-oss-*.jar")
SPY_MAIN_CLASS = "lcm.spy.Spy"
# lcm.jar's class discovery, the one lcm-spy's type database runs at start-up.
CLASS_DISCOVERER = "lcm.util.ClassDiscoverer"
JAVA_OPTIONS = ("-server", "-Djava.net.preferIPv4Stack=true", "-ea")
DEFAULT_JVM_MEMORY = "-Xmx128m -Xms64m"
LOG_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
BUILD_HINT = "run tools/workcell build"
SETUP_HINT = "run tools/workcell setup (it installs the lcm wheel into .venv)"


class ToolError(Exception):
    """A user-facing problem: the message says what is wrong and what to do."""


# ----------------------------------------------------------------------------- finding LCM's tools

def lcm_install_prefix():
    """The folder holding the lcm wheel's bin/ and share/java/ (site-packages)."""
    try:
        import lcm
    except ImportError:
        raise ToolError(f"the lcm Python package is not installed: {SETUP_HINT}")
    return Path(lcm.__file__).resolve().parents[1]


def lcm_executable(name):
    """Path of an LCM command-line tool: the wheel's, else one on PATH."""
    candidate = lcm_install_prefix() / "bin" / name
    if candidate.is_file() and os.access(candidate, os.X_OK):
        return str(candidate)
    on_path = shutil.which(name)
    if on_path:
        return on_path
    raise ToolError(f"{name} not found (not in {candidate.parent}, not on PATH): {SETUP_HINT}")


def lcm_java_dir():
    """The folder with lcm.jar: the wheel's share/java, else a system-wide one."""
    for folder in (lcm_install_prefix() / "share" / "java", Path("/usr/local/share/java"),
                   Path("/usr/share/java")):
        if (folder / "lcm.jar").is_file():
            return folder
    raise ToolError(f"lcm.jar not found (looked in {lcm_install_prefix() / 'share' / 'java'}): {SETUP_HINT}")


def types_jar():
    """The project's jar of generated Java message classes; ToolError if missing or out of date."""
    jar = Path(workcell.BUILD_DIR) / TYPES_JAR
    if not jar.is_file():
        raise ToolError(f"the message types jar {jar} does not exist: {BUILD_HINT}")
    missing = sorted(set(expected_type_names()) - jar_type_names(jar))
    if missing:
        raise ToolError(f"{jar} lacks {', '.join(missing)} (it is older than the message types): {BUILD_HINT}")
    return jar


def expected_type_names():
    """The generated message types, from the Python side of the same build."""
    return tuple(message_types(ToolError).TYPES)


def jar_type_names(jar):
    """Names of the classes workcell/<name>.class in a jar (inner classes left out)."""
    try:
        with zipfile.ZipFile(jar) as archive:
            entries = archive.namelist()
    except (zipfile.BadZipFile, OSError) as error:
        raise ToolError(f"{jar} is not a readable jar ({error}): {BUILD_HINT}")
    names = set()
    for entry in entries:
        folder, _, file = entry.rpartition("/")
        if folder == "workcell" and file.endswith(".class") and "$" not in file:
            names.add(file[:-len(".class")])
    return names


def spy_classpath(types=None):
    """lcm-spy's class path: lcm.jar, the jars its charts need, then the workcell types (`types`,
    a jar; default the build's)."""
    java_dir = lcm_java_dir()
    jars = [java_dir / "lcm.jar"]
    for pattern in SPY_SUPPORT_JARS:
        found = sorted(java_dir.glob(pattern))
        if not found:
            raise ToolError(f"lcm-spy needs {pattern} beside {java_dir / 'lcm.jar'}, and it is missing: {SETUP_HINT}")
        jars.append(found[-1])
    jars.append(types_jar() if types is None else types)
    return os.pathsep.join(str(jar) for jar in jars)


def java_executable():
    java = shutil.which("java")
    if not java:
        raise ToolError("java not found: lcm-spy is a Java program; install a Java runtime "
                        "(sudo apt-get install default-jre)")
    return java


def spy_command(java, classpath, lcm_url):
    """The java command line that runs lcm-spy (as the wheel's lcm-spy script does)."""
    memory = shlex.split(os.environ.get("LCM_JVM_OPT") or DEFAULT_JVM_MEMORY)
    return [java, *JAVA_OPTIONS, *memory, "-cp", classpath, SPY_MAIN_CLASS, "--lcm-url", lcm_url]


def discover_spy_types(java, classpath):
    """The workcell types lcm-spy finds and loads on this class path, headless.

    Runs lcm.jar's ClassDiscoverer, the scan lcm-spy's type database does at start-up: it loads
    every class of every jar on the class path. Returns (names loaded, load errors).
    """
    environment = dict(os.environ)
    environment.pop("CLASSPATH", None)  # the scan adds $CLASSPATH; test the class path alone
    try:
        done = subprocess.run([java, "-Djava.awt.headless=true", "-cp", classpath, CLASS_DISCOVERER],
                              capture_output=True, text=True, timeout=60, env=environment)
    except subprocess.TimeoutExpired:
        raise ToolError("java did not finish scanning the class path within 60 s")
    loaded, errors = set(), []
    lines = done.stdout.splitlines()
    for i, line in enumerate(lines):
        fields = line.split()
        if len(fields) >= 3 and fields[-2] == "class" and fields[-1].startswith("workcell."):
            loaded.add(fields[-1][len("workcell."):])
        # A class that fails to load is reported on three lines: the error, "jar: ...", "class: ...".
        # Only ours matter (lcm-spy's chart jars hold classes for other platforms' look and feel).
        elif line.startswith("ClassDiscoverer:") and "class: workcell/" in " ".join(lines[i + 1:i + 3]):
            errors.append(line.strip())
    if done.returncode != 0:
        errors.append(f"java exited with {done.returncode}: {done.stderr.strip()[-500:]}")
    return loaded, errors


def has_display(environ=os.environ):
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


# ----------------------------------------------------------------------------- log and replay

def checked_url(text):
    """The URL to use (default: $LCM_DEFAULT_URL, else the workcell default), validated."""
    url = text or default_url()
    try:
        parse_lcm_url(url)
    except ValueError as error:
        raise ToolError(str(error))
    return url


def checked_regex(text):
    if text is None:
        return None
    try:
        re.compile(text)
    except re.error as error:
        raise ToolError(f"--channels {text!r} is not a valid regular expression ({error})")
    return text


def new_log_path(folder, name, now):
    """logs/<name>-YYYYmmdd-HHMMSS.lcmlog, with -2, -3 ... if that exists (the logger never overwrites)."""
    stem = f"{name}-{now:%Y%m%d-%H%M%S}"
    path = folder / f"{stem}.lcmlog"
    counter = 2
    while path.exists():
        path = folder / f"{stem}-{counter}.lcmlog"
        counter += 1
    return path


def run_forwarding_signals(command, quiet=False, pass_fds=(), started=None):
    """Run a child to its end, handing SIGINT/SIGTERM on to it so that it closes its file.

    A Ctrl-C in a terminal reaches the child directly (same process group) and once more through
    here; LCM's tools and workcell_logger take a second SIGINT like the first. `quiet` drops the
    child's stdout (its errors go to stderr); `pass_fds`: descriptors the child inherits (the
    logger's registry); `started(child)` runs once the child does, signals already forwarded
    (the logger's readiness). Returns (exit code, interrupted).
    """
    interrupted, children = [], []

    def forward(signum, _frame):
        interrupted.append(signum)
        for child in children:
            if child.poll() is None:
                child.send_signal(signal.SIGINT)

    # The handlers go in before the child starts, so no signal falls between the two.
    previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        child = subprocess.Popen(command, stdout=subprocess.DEVNULL if quiet else None, pass_fds=tuple(pass_fds))
        children.append(child)
        if interrupted:
            child.send_signal(signal.SIGINT)
        if started is not None:
            started(child)
        while True:
            try:
                return child.wait(), bool(interrupted)
            except InterruptedError:
                continue
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def checked_log_file(text):
    """A readable lcm-logger file; ToolError naming what is wrong otherwise."""
    path = Path(text)
    if not path.exists():
        raise ToolError(f"no such log file: {path}")
    if not path.is_file():
        raise ToolError(f"{path} is not a file")
    try:
        with path.open("rb") as f:
            head = f.read(len(SYNC_BYTES))
    except OSError as error:
        raise ToolError(f"cannot read {path}: {error.strerror}")
    if not head:
        raise ToolError(f"{path} is empty: the logger recorded no message")
    if head != SYNC_BYTES:
        raise ToolError(f"{path} is not an lcm-logger file (it does not start with the sync word "
                        f"0x{SYNC_BYTES.hex().upper()})")
    return path


def load_handler(spec):
    """MODULE:FUNCTION -> the function (the current folder is importable, as with python -m)."""
    module_name, _, function_name = spec.partition(":")
    if not module_name or not function_name:
        raise ToolError(f"--to-python {spec!r}: give MODULE:FUNCTION, e.g. my_analysis:on_message")
    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        raise ToolError(f"--to-python: cannot import {module_name!r} ({error})")
    function = getattr(module, function_name, None)
    if not callable(function):
        raise ToolError(f"--to-python: {module_name} has no function {function_name!r}")
    return function


def damage_error(path, damage, played):
    """The ToolError for a log damaged at `damage` (EventReader.damage) after `played` events."""
    offset, what = damage
    return ToolError(f"{path}: {what} at byte {offset}; replayed the {played} events before it, "
                     "nothing after it")


@contextlib.contextmanager
def _stop_on_sigterm():
    """SIGTERM ends the block as Ctrl-C does (KeyboardInterrupt), so a stopped replay exits 0."""
    def stop(_signum, _frame):
        raise KeyboardInterrupt
    if threading.current_thread() is not threading.main_thread():  # only it may take signals
        yield
        return
    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def replay_to_lcm(path, url, channels, speed, loop, announce="", with_types=False):
    """Publish the log's events onto `url`, byte for byte, at the logged pace / `speed`;
    `announce` goes to stderr once a signal stops the replay cleanly. The log's types events
    (TYPES_CHANNEL) describe the file, not the cell: they are published only `with_types`."""
    import lcm
    from workcell import logfile
    from workcell.logtypes import TYPES_CHANNEL
    try:
        bus = lcm.LCM(url)
    except RuntimeError as error:
        raise ToolError(f"cannot open the LCM URL {url} ({error})")
    pattern = re.compile(channels) if channels else None
    with _stop_on_sigterm():
        try:
            if announce:
                print(announce, file=sys.stderr, flush=True)
            while True:
                played = 0
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", logfile.LogTruncatedWarning)  # reported below, once
                    with logfile.EventReader(path) as reader:
                        def wanted(channel):
                            if channel == TYPES_CHANNEL and not with_types:
                                return False
                            return pattern is None or pattern.fullmatch(channel) is not None
                        for event in logfile.paced(reader.events(wanted, resync=False), speed):
                            bus.publish(event.channel, event.data)
                            played += 1
                        damage = reader.damage
                if damage is not None:
                    raise damage_error(path, damage, played)
                if not loop:
                    return 0
        except KeyboardInterrupt:
            return 0
        except logfile.LogError as error:
            raise ToolError(str(error))


def replay_to_python(path, spec, channels, speed, loop):
    """Run the log through handler(channel, msg, log_utime) offline; log_utime is the logger's time."""
    handler = load_handler(spec)
    try:
        from workcell import logfile
    except ImportError as error:
        raise ToolError(f"--to-python needs workcell.logfile, which does not import here ({error})")
    while True:
        with warnings.catch_warnings():
            # A cut tail or skipped bytes end the command with one line, below.
            warnings.simplefilter("ignore", logfile.LogTruncatedWarning)
            warnings.simplefilter("ignore", logfile.LogCorruptWarning)
            warnings.simplefilter("ignore", logfile.LogTypesWarning)   # result.notes, below
            try:
                result = logfile.replay_to_python(path, {}, channels_regex=channels, speed=speed,
                                                  default_handler=handler, with_log_time=True)
            except logfile.LogError as error:
                raise ToolError(str(error))
            except KeyboardInterrupt:
                return 0
            except Exception:
                traceback.print_exc()
                raise ToolError(f"the handler {spec} raised (traceback above); the replay stopped")
        handled = sum(result.handled.values())
        refused = sum(result.refused.values())
        for note in result.notes:
            print(f"note: {note}", file=sys.stderr)
        print(f"{handled} messages to {spec}" + robot_counts(result.handled)
              + (f", {refused} did not decode and were skipped (first: {result.refusals[0]})" if refused else ""),
              file=sys.stderr)
        if result.damage is not None:
            offset, what = result.damage
            raise ToolError(f"{path}: {what} at byte {offset}"
                            + ("" if result.truncated_offset == offset else "; skipped to the next sync word"))
        if not loop:
            return 0


def robot_counts(per_channel) -> str:
    """" (left 400, right 400, shared 200)": counts by robot of {channel: count} when some channel
    is a prefixed robot's (workcell.channels.split_channel); "" for a single arm's log."""
    from workcell.channels import robot_of, split_channel
    by_robot = {}
    for channel, n in per_channel.items():
        robot = robot_of(split_channel(channel)[0])
        by_robot[robot] = by_robot.get(robot, 0) + n
    if not any(by_robot):
        return ""
    parts = [f"{robot} {by_robot[robot]}" for robot in sorted(r for r in by_robot if r)]
    if "" in by_robot:
        parts.append(f"shared {by_robot['']}")
    return " (" + ", ".join(parts) + ")"


# ----------------------------------------------------------------------------- the commands' frame

URL_HELP = f"LCM URL (default: $LCM_DEFAULT_URL, else {DEFAULT_LCM_URL})"
CHANNELS_HELP = "only channels whose whole name matches this regular expression"


def run_command(name, function, args):
    """Run a command's body: a ToolError is one line `workcell NAME: what` and exit code 1; a
    Ctrl-C outside a child's run (between two --loop passes) is a stop, exit code 0."""
    try:
        return function(args)
    except ToolError as error:
        print(f"workcell {name}: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
