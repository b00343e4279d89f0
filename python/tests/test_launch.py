"""Tests of the launcher (workcell.launch): each runs `python -m workcell.launch` on a small
launch file whose processes are short Python scripts, and checks what the launcher printed, its
exit code and that no process it started is left running. One test runs the shipped
launch/cell_realtime.yaml with the real sim_bridge and rt_controller on a private LCM URL."""
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time

import lcm
import pytest
import yaml

from workcell import paths
from workcell.launch import LaunchFileError, load_launch

ROOT = paths.ROOT

# A process that prints its pid and sleeps until SIGINT, which it answers with exit 0.
SLEEPER = """
import os, signal, sys, time
signal.signal(signal.SIGINT, lambda *_: sys.exit(0))
print("pid", os.getpid(), flush=True)
time.sleep(60)
"""


def private_url():
    return f"udpm://239.255.76.67:{random.randint(20000, 60000)}?ttl=0"


def python_process(name, script, **keys):
    return {"name": name, "command": "${PYTHON}", "args": ["-c", script], **keys}


class LaunchRun:
    """The launcher as a child process, its output collected line by line as it comes."""

    def __init__(self, path, *options):
        self.lines = {"stdout": [], "stderr": []}
        self._changed = threading.Condition()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "workcell.launch", str(path), *options],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self._readers = [threading.Thread(target=self._read, args=(pipe, self.lines[key]), daemon=True)
                         for key, pipe in (("stdout", self.process.stdout), ("stderr", self.process.stderr))]
        for reader in self._readers:
            reader.start()

    def _read(self, pipe, lines):
        for line in pipe:
            with self._changed:
                lines.append(line.rstrip("\n"))
                self._changed.notify_all()

    def wait_for(self, stream, pattern, timeout=20.0):
        """The first line of stream matching the regular expression; fails after timeout."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for line in self.lines[stream]:
                    if regex.search(line):
                        return line
                left = deadline - time.monotonic()
                if left <= 0 or (self.process.poll() is not None and not any(r.is_alive() for r in self._readers)):
                    raise AssertionError(f"no line matching {pattern!r} on {stream}:\n" + self.text())
                self._changed.wait(min(left, 0.1))

    def interrupt(self):
        self.process.send_signal(signal.SIGINT)

    def finish(self, timeout=30.0):
        """The launcher's exit code, once it and its output are done."""
        try:
            code = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            raise AssertionError("the launcher did not end:\n" + self.text())
        for reader in self._readers:
            reader.join(5)
        return code

    def text(self, stream=None):
        streams = [stream] if stream else ["stdout", "stderr"]
        return "\n".join(line for s in streams for line in self.lines[s])


@pytest.fixture
def launch():
    """Starts LaunchRun(path, *options); a launcher a failed test leaves running is stopped."""
    runs = []

    def start(path, *options):
        runs.append(LaunchRun(path, *options))
        return runs[-1]

    yield start
    for run in runs:
        if run.process.poll() is None:
            run.interrupt()
            try:
                run.process.wait(15)
            except subprocess.TimeoutExpired:
                run.process.kill()


def write_launch(tmp_path, processes, **top):
    path = tmp_path / "test.yaml"
    path.write_text(yaml.safe_dump({**top, "processes": processes}, sort_keys=False))
    return path


def pids_in(run):
    return [int(m.group(1)) for m in re.finditer(r"\] pid (\d+)", run.text("stdout"))]


def assert_gone(pids):
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_start_and_stop_prefixes_output_and_stops_in_reverse_order(tmp_path, launch):
    path = write_launch(tmp_path, [python_process("a", SLEEPER), python_process("longer_name", SLEEPER)])
    run = launch(path)
    run.wait_for("stdout", r"^\[a          \] pid \d+$")
    run.wait_for("stdout", r"^\[longer_name\] pid \d+$")
    run.interrupt()
    assert run.finish() == 0, run.text()
    notes = [line for line in run.lines["stderr"] if line.startswith("launch: stopping")]
    assert notes == ["launch: stopping 'longer_name' (SIGINT)", "launch: stopping 'a' (SIGINT)"]
    assert run.lines["stderr"][-1] == ("launch: summary: a stopped (code 0), "
                                       "longer_name stopped (code 0); exit 0")
    assert_gone(pids_in(run))


def test_required_process_that_dies_stops_the_launch(tmp_path, launch):
    crash = "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)"
    path = write_launch(tmp_path, [
        python_process("steady", SLEEPER, ready={"output": "pid"}),
        python_process("crasher", crash),
    ])
    run = launch(path)
    assert run.finish() == 1, run.text()
    stderr = run.text("stderr")
    assert ("launch: required process 'crasher' exited with code -11 (SIGSEGV); stopping the others"
            in stderr)
    assert "launch: stopping 'steady' (SIGINT)" in stderr
    assert "summary: steady stopped (code 0), crasher exited with code -11 (SIGSEGV); exit 1" in stderr
    assert_gone(pids_in(run))


def test_process_not_required_may_die_and_launch_ends_with_the_required_ones(tmp_path, launch):
    pid_file = tmp_path / "helper.pid"
    helper = f"import os, sys; open({str(pid_file)!r}, 'w').write(str(os.getpid())); sys.exit(3)"
    # The worker ends only once the launcher has reaped the helper (a zombie still takes kill 0).
    worker = f"""
import os, time
while not os.path.exists({str(pid_file)!r}) or not open({str(pid_file)!r}).read():
    time.sleep(0.05)
pid = int(open({str(pid_file)!r}).read())
while True:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        break
    time.sleep(0.05)
print("worker done", flush=True)
"""
    path = write_launch(tmp_path, [python_process("helper", helper, required=False),
                                   python_process("worker", worker)])
    run = launch(path)
    assert run.finish() == 0, run.text()
    stderr = run.text("stderr")
    assert "launch: process 'helper' (required: false) exited with code 3; the launch goes on" in stderr
    assert "[worker] worker done" in run.lines["stdout"]
    assert "launch: every required process has ended with code 0" in stderr
    assert run.lines["stderr"][-1] == ("launch: summary: helper exited with code 3, "
                                       "worker exited with code 0; exit 0")


def test_exit_ends_launch_returns_that_exit_code(tmp_path, launch):
    path = write_launch(tmp_path, [
        python_process("cell", SLEEPER, ready={"output": "pid"}),
        python_process("scenario", "import sys; print('scenario over'); sys.exit(7)", exit_ends_launch=True),
    ])
    run = launch(path)
    assert run.finish() == 7, run.text()
    assert ("launch: process 'scenario' exited with code 7; it ends the launch; stopping the others"
            in run.text("stderr"))
    assert "launch: stopping 'cell' (SIGINT)" in run.text("stderr")
    assert_gone(pids_in(run))


def test_straggler_ignoring_sigint_is_killed_after_stop_timeout(tmp_path, launch):
    stubborn = """
import os, signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
print("pid", os.getpid(), "ignores SIGINT", flush=True)
time.sleep(60)
"""
    path = write_launch(tmp_path, [python_process("polite", SLEEPER),
                                   python_process("stubborn", stubborn, stop_timeout=1)])
    run = launch(path)
    run.wait_for("stdout", r"^\[polite  \] pid")
    run.wait_for("stdout", r"ignores SIGINT")
    run.interrupt()
    assert run.finish() == 1, run.text()
    stderr = run.text("stderr")
    assert "launch: process 'stubborn' did not stop within 1 s of SIGINT; sending SIGKILL" in stderr
    assert "summary: polite stopped (code 0), stubborn killed (SIGKILL); exit 1" in stderr
    assert_gone(pids_in(run))


@pytest.mark.parametrize("kind", ["channel", "output"])
def test_next_process_starts_only_once_the_previous_is_ready(tmp_path, kind, launch):
    marker = tmp_path / "ready.marker"
    # The first process makes the marker after 1 s and only then becomes ready: by publishing on
    # LCM (at the URL the launcher exports as LCM_DEFAULT_URL) or by printing a line.
    signal_ready = ("import lcm\nbus = lcm.LCM()\nfor _ in range(20):\n"
                    "    bus.publish('TEST_READY', b'x'); time.sleep(0.1)\n"
                    if kind == "channel" else "print('listening now', flush=True)\n")
    first = (f"import os, signal, sys, time\nsignal.signal(signal.SIGINT, lambda *_: sys.exit(0))\n"
             f"time.sleep(1.0)\nopen({str(marker)!r}, 'w').close()\n{signal_ready}time.sleep(60)\n")
    second = f"import os, time\nprint('marker seen:', os.path.exists({str(marker)!r}), flush=True)\n" + SLEEPER
    ready = {"channel": "TEST_READY"} if kind == "channel" else {"output": "listening now"}
    path = write_launch(tmp_path, [python_process("first", first, ready=ready, ready_timeout=20),
                                   python_process("second", second)])
    run = launch(path, "--lcm-url", private_url())
    assert run.wait_for("stdout", r"marker seen:") == "[second] marker seen: True"
    run.wait_for("stdout", r"^\[second\] pid")
    run.interrupt()
    assert run.finish() == 0, run.text()
    assert "launch: 'first' is ready" in run.text("stderr")


def test_readiness_timeout_stops_the_launch_before_the_next_start(tmp_path, launch):
    marker = tmp_path / "second.marker"
    path = write_launch(tmp_path, [
        python_process("quiet", SLEEPER, ready={"channel": "NEVER_PUBLISHED"}, ready_timeout=0.5),
        python_process("second", f"open({str(marker)!r}, 'w').close()"),
    ])
    run = launch(path, "--lcm-url", private_url())
    assert run.finish() == 3, run.text()
    assert ("launch: required process 'quiet' not ready after 0.5 s (waited for the first message "
            "on channel 'NEVER_PUBLISHED'") in run.text("stderr")
    assert "second not started" in run.lines["stderr"][-1]
    assert not marker.exists()


@pytest.mark.parametrize("fails", [1, 5])
def test_restart_on_failure_up_to_max_restarts(tmp_path, fails, launch):
    runs = tmp_path / "runs.txt"
    # Each run appends a line; the first `fails` runs exit 1, later ones exit 0.
    flaky = (f"import sys\nwith open({str(runs)!r}, 'a') as f: f.write('run\\n')\n"
             f"sys.exit(1 if len(open({str(runs)!r}).readlines()) <= {fails} else 0)")
    path = write_launch(tmp_path, [python_process("flaky", flaky, restart="on-failure",
                                                  max_restarts=2, restart_delay=0.1)])
    run = launch(path)
    code = run.finish()
    stderr = run.text("stderr")
    assert "launch: process 'flaky' exited with code 1; restarting in 0.1 s (restart 1 of 2)" in stderr
    if fails == 1:
        assert code == 0, run.text()
        assert runs.read_text().count("run") == 2
        assert run.lines["stderr"][-1] == "launch: summary: flaky exited with code 0 after 1 restart; exit 0"
    else:
        assert code == 1, run.text()
        assert runs.read_text().count("run") == 3  # the first run and two restarts
        assert "launch: required process 'flaky' exited with code 1 after 2 restarts" in stderr


def test_variables_and_environment_reach_the_process(tmp_path, launch):
    show = ("import os\nfor k in ('LCM_DEFAULT_URL', 'WORKCELL_PROCESS_NAME', 'GREETING'):\n"
            "    print(k, '=', os.environ[k])\nimport sys; print('args', sys.argv[1:])")
    path = write_launch(tmp_path, [{"name": "show", "command": "${PYTHON}",
                                    "args": ["-c", show, "${who}", "${LCM_URL}", "$${literal}"],
                                    "environment": {"GREETING": "hello ${who}"}}],
                        variables={"who": "nobody"})
    url = private_url()
    run = launch(path, "--lcm-url", url, "--set", "who=operator")
    assert run.finish() == 0, run.text()
    out = run.lines["stdout"]
    assert f"[show] LCM_DEFAULT_URL = {url}" in out
    assert "[show] WORKCELL_PROCESS_NAME = show" in out
    assert "[show] GREETING = hello operator" in out
    assert f"[show] args ['operator', '{url}', '${{literal}}']" in out


def test_timeout_stops_everything_with_exit_124(tmp_path, launch):
    path = write_launch(tmp_path, [python_process("sleeper", SLEEPER)])
    run = launch(path, "--timeout", "1")
    assert run.finish() == 124, run.text()
    assert "launch: --timeout 1 s reached; stopping every process" in run.text("stderr")
    assert_gone(pids_in(run))


def test_only_starts_the_named_processes(tmp_path, launch):
    marker = tmp_path / "skipped.marker"
    path = write_launch(tmp_path, [python_process("wanted", "print('here')"),
                                   python_process("skipped", f"open({str(marker)!r}, 'w').close()")])
    run = launch(path, "--only", "wanted")
    assert run.finish() == 0, run.text()
    assert "[wanted] here" in run.lines["stdout"]
    assert not marker.exists()


# A launch file whose first process would leave a marker if anything were started; each case
# adds one mistake after it.
VALID_FIRST = """processes:
  - name: first
    command: ${{PYTHON}}
    args: [-c, "open('{marker}', 'w').close()"]
"""
MISTAKES = {
    "unknown key": ("  - name: second\n    comand: /bin/true\n",
                    r":6: process 'second': unknown key 'comand' \(did you mean 'command'\?\)"),
    "duplicate name": ("  - name: first\n    command: /bin/true\n",
                       r":5: process 'first': repeated name \(first at line 2\)"),
    "unknown variable": ("  - name: second\n    command: /bin/true\n    args: [\"${SCENE}\"]\n",
                         r":7: process 'second', key 'args': unknown variable \$\{SCENE\}"),
    "missing executable": ("  - name: second\n    command: /no/such/dir/program\n",
                           r":6: process 'second', key 'command': no executable '/no/such/dir/program'"),
}


@pytest.mark.parametrize("mistake", sorted(MISTAKES))
def test_a_mistake_in_the_file_is_named_and_nothing_starts(tmp_path, mistake, launch):
    marker = tmp_path / "started.marker"
    extra, expected = MISTAKES[mistake]
    path = tmp_path / "bad.yaml"
    path.write_text(VALID_FIRST.format(marker=marker) + extra)
    run = launch(path)
    assert run.finish() == 2, run.text()
    assert re.search(r"^launch: error: .*bad\.yaml" + expected, run.text("stderr"), re.M), run.text()
    assert run.lines["stderr"][-1] == "launch: nothing was started"
    assert not marker.exists()


@pytest.mark.parametrize("text, options, expected", [
    # libyaml (workcell.config's parser) places an unterminated list at the end of the input
    ("processes: [", {}, r"bad.yaml:[12]: malformed YAML"),
    ("processes:\n  - name: a\n    name: b\n", {}, r"bad.yaml:3: malformed YAML: repeated key 'name'"),
    ("processes: []\n", {}, r"key 'processes': is required"),
    ("processes:\n  - name: a\n    command: /bin/true\n    args: --x\n", {}, r"key 'args': must be a list"),
    ("processes:\n  - name: a\n    command: /bin/true\n    required: maybe\n", {}, r"key 'required': must be true or false"),
    ("processes:\n  - name: a\n    command: /bin/true\n    ready: {delay: 1, channel: X}\n", {}, r"key 'ready': must be exactly one of"),
    ("processes:\n  - name: a\n    command: /bin/true\n    max_restarts: 2\n", {}, r"key 'max_restarts': needs restart: on-failure"),
    ("processes:\n  - name: a b\n    command: /bin/true\n", {}, r"key 'name': is required"),
    ("processes:\n  - name: a\n    command: NOT_EXECUTABLE\n", {}, r"is not executable"),
    ("variables: {LCM_URL: x}\nprocesses:\n  - name: a\n    command: /bin/true\n", {}, r"variable 'LCM_URL': is built in"),
    ("processes:\n  - name: a\n    command: /bin/true\n", {"overrides": {"scene": "x"}}, r"--set scene: the launch file uses no such variable"),
    ("processes:\n  - name: a\n    command: /bin/true\n", {"only": ["b"]}, r"--only: no process named b"),
])
def test_file_errors_name_the_problem(tmp_path, text, options, expected):
    not_executable = tmp_path / "data.txt"
    not_executable.write_text("")
    not_executable.chmod(0o644)
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace("NOT_EXECUTABLE", str(not_executable)))
    with pytest.raises(LaunchFileError) as error:
        load_launch(path, **options)
    assert re.search(expected, str(error.value)), str(error.value)


SIM_BRIDGE = paths.binary_path("sim_bridge")
RT_CONTROLLER = paths.binary_path("rt_controller")
needs_build = pytest.mark.skipif(not (SIM_BRIDGE.exists() and RT_CONTROLLER.exists()),
                                 reason="sim_bridge and rt_controller are not built")


@needs_build
@pytest.mark.parametrize("path", sorted((ROOT / "launch").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_launch_files_are_valid(path):
    spec = load_launch(path)
    assert spec.processes


@needs_build
def test_cell_realtime_runs_and_stops_on_sigint(launch):
    url = private_url()
    run = launch(ROOT / "launch" / "cell_realtime.yaml", "--lcm-url", url)
    run.wait_for("stderr", r"^launch: 'sim_bridge' is ready: a message on DSA_STATUS")
    run.wait_for("stderr", r"^\[rt_controller\] rt_controller: waiting for DSA_STATUS on " + re.escape(url))
    run.wait_for("stderr", r"^\[sim_bridge   \] sim_bridge: scene 'empty_cell', mode realtime")
    # The cell runs: the controller answers the emulator (a status on the bus), then it is stopped.
    bus, statuses = lcm.LCM(url), []
    bus.subscribe("CONTROLLER_STATUS", lambda channel, data: statuses.append(data))
    deadline = time.monotonic() + 20
    while not statuses and time.monotonic() < deadline:
        bus.handle_timeout(100)
    assert statuses, "no CONTROLLER_STATUS within 20 s:\n" + run.text()
    run.interrupt()
    assert run.finish() == 0, run.text()
    cycles = run.wait_for("stderr", r"^\[rt_controller\] rt_controller: \d+ cycles")
    assert int(re.search(r"(\d+) cycles", cycles).group(1)) > 0  # it answered the emulator
    run.wait_for("stderr", r"^\[sim_bridge   \] sim_bridge: stopped after")
    assert run.lines["stderr"][-1] == ("launch: summary: sim_bridge stopped (code 0), "
                                       "rt_controller stopped (code 0); exit 0")


def test_binaries_are_found_in_their_process_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "build_dir", lambda: tmp_path)
    tool = tmp_path / "rt_controller" / "ft_calibrate"
    assert paths.binary_path("rt_controller", "ft_calibrate") == tool
    assert paths.binary_path("sim_bridge") == tmp_path / "sim_bridge" / "sim_bridge"
    with pytest.raises(paths.NotBuiltError, match="ft_calibrate is not built: run tools/workcell build"):
        paths.binary("rt_controller", "ft_calibrate")
    tool.parent.mkdir()
    tool.write_text("#!/bin/sh\n")
    tool.chmod(0o755)
    assert paths.binary("rt_controller", "ft_calibrate") == str(tool)


# -- a robot's prefix through variables (two arms on one bus; workcell.channels) -------------------

TWO_ARMS = """\
variables:
  left: LEFT_
  right: RIGHT_
processes:
  - name: left_bridge
    command: /bin/true
    args: [--prefix, "${left}", --lcm-url, "${LCM_URL}"]
    ready: {channel: "${left}DSA_STATUS"}
  - name: right_bridge
    command: /bin/true
    args: [--prefix, "${right}"]
    ready: {channel: "${right}DSA_STATUS"}
"""


def test_each_process_gets_its_robots_prefix_and_waits_on_its_prefixed_channel(tmp_path):
    path = tmp_path / "two_arms.yaml"
    path.write_text(TWO_ARMS)
    left, right = load_launch(path).processes
    assert left.argv[1:3] == ("--prefix", "LEFT_") and right.argv[1:] == ("--prefix", "RIGHT_")
    assert (left.ready.value, right.ready.value) == ("LEFT_DSA_STATUS", "RIGHT_DSA_STATUS")
    # a single-arm cell: the empty prefix leaves today's plain channel names, and an empty argument
    single = load_launch(path, overrides={"left": "", "right": "ARM2_"}).processes
    assert single[0].argv[1:3] == ("--prefix", "") and single[0].ready.value == "DSA_STATUS"
    assert single[1].ready.value == "ARM2_DSA_STATUS"


def test_a_prefix_that_makes_no_channel_name_is_refused_naming_the_process(tmp_path):
    path = tmp_path / "two_arms.yaml"
    path.write_text(TWO_ARMS)
    with pytest.raises(LaunchFileError) as error:
        load_launch(path, overrides={"right": "RIGHT ARM_"})
    text = str(error.value)
    assert "process 'right_bridge', key 'ready.channel'" in text
    assert "'RIGHT ARM_DSA_STATUS' is not a channel name" in text
