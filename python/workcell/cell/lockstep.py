"""The one harness that starts a cell for a program: `LockstepCell`, a launch file (by default
launch/cell_lockstep.yaml: rt_controller, then sim_bridge in lockstep) run by workcell.launch on
a private LCM URL, with a node and the clients on it.

    with LockstepCell(overrides={"scene_file": scene}, workdir=trial_dir) as cell:
        cell.controller.wait_ready()
        ack = cell.controller.command(CMD.MODE_JOINT_TARGET, joint_target=q)
        cell.controller.run_to_done(ack)

Every process's output goes to `workdir/<name>.out` (a full pipe would block it); every wait of
the clients checks that the processes live, and one that died is a CellError with the last lines
it wrote. With `record_dir` (default $WORKCELL_RECORD_DIR) the logger records the cell's whole
traffic there first (launch/recorder.yaml), for a later look in `tools/workcell view LOG`.

A launch file's variables (`overrides`, as `--set NAME=VALUE`) go through unchanged, a robot's
`--prefix` among them for a file that takes one; `prefix` puts the clients on that robot's
channels, and `robot(prefix)` gives the clients of another arm of the same cell on the same node.
docs/python_nodes.md.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import NamedTuple

from workcell import paths
from workcell.bus import private_url, with_receive_buffer
from workcell.launch import Launch, LaunchError, LaunchFileError, load_launch
from workcell.node import Node, NodeError

from .clients import CellError, ControllerClient, GripperClient, OperatorClient, robot_channels

# Object clouds and camera frames are large; the default receive buffer drops them.
RECEIVE_BUFFER = 4 << 20
# Where cells record their traffic when the caller does not say (unset: no recording).
RECORD_DIR_VARIABLE = "WORKCELL_RECORD_DIR"


class RobotClients(NamedTuple):
    """One robot's clients in a cell: its controller, gripper and operator, on its channels."""
    controller: ControllerClient
    gripper: GripperClient
    operator: OperatorClient


class LockstepCell:
    """A launch file's processes on a private bus, a node on it, and its clients: `controller`
    (ControllerClient; with `key_file` its commands are signed), `gripper` (GripperClient),
    `operator` (OperatorClient). A context manager: the processes are stopped however the block
    ends. `record_dir`: record the bus into an LCM log there (default
    $WORKCELL_RECORD_DIR; None or "" = no recording); `log_path` is then the file. `prefix`: the
    robot the three clients speak for ("" = the plain channel names, a single-arm cell's)."""

    def __init__(self, launch_file="cell_lockstep", overrides=None, workdir=".", *, lcm_url=None,
                 keep_statuses=False, name="cell", key_file=None, record_dir=None, prefix=""):
        channels = robot_channels(prefix)      # a bad prefix is refused before anything starts
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.launch_file = paths.launch_file(launch_file)
        self.overrides = {k: str(v) for k, v in (overrides or {}).items()}
        self.url = lcm_url or private_url()
        self._launches = []
        self._expected_exits = set()
        self._robots = {}
        self._keep_statuses, self._key_file = keep_statuses, key_file
        self.node = None
        try:
            spec = load_launch(self.launch_file, lcm_url=self.url, overrides=self.overrides)
        except LaunchFileError as error:
            raise CellError(f"the cell's launch file: {error}") from None
        self.processes = [p.name for p in spec.processes]
        self.log_path = None
        record_dir = record_dir if record_dir is not None else os.environ.get(RECORD_DIR_VARIABLE)
        try:
            # The node first: subscribed before the emulator's first tick.
            self.node = Node(name, with_receive_buffer(self.url, RECEIVE_BUFFER), follow_sim_clock=False,
                             handle_signals=False)
        except NodeError as error:
            raise CellError(str(error)) from None
        # The controller listens on the cell's URL, without the node's larger buffer.
        try:
            self.controller, self.gripper, self.operator = self.robot(channels)
        except CellError:
            self.node.shutdown()
            raise
        if record_dir:
            self._record(Path(record_dir), name)
        self._start(spec)

    def robot(self, prefix) -> RobotClients:
        """The clients of the robot with channel prefix `prefix` ("LEFT_" or a RobotChannels), on
        the cell's node, made once (they subscribe before the emulator's first tick when asked for
        before it): its controller (signed with the cell's key), gripper and operator."""
        channels = robot_channels(prefix)
        found = self._robots.get(channels.prefix)
        if found is None:
            controller = ControllerClient(self.node, keep_statuses=self._keep_statuses, alive=self.check_alive,
                                          key_file=self._key_file, controller_url=self.url, prefix=channels)
            found = self._robots[channels.prefix] = RobotClients(
                controller, GripperClient(self.node, controller.waiting, prefix=channels),
                OperatorClient(self.node, controller.waiting, prefix=channels))
        return found

    def _record(self, folder, name):
        """Start the logger on the cell's bus before the cell, so the log has its first tick."""
        try:
            spec = load_launch(paths.launch_file("recorder"), lcm_url=self.url,
                               overrides={"dir": str(folder), "name": re.sub(r"[^A-Za-z0-9_.-]", "_", name)})
        except LaunchFileError as error:
            self.close()
            raise CellError(f"the recorder's launch file: {error}") from None
        self._start(spec)
        # cli.log prints the log's path as its first line on stdout; the launcher merges stdout
        # and stderr from two threads, so its "logging ..." line may come first: take the path.
        paths_out = [line for line in self.output("recorder").splitlines() if line.endswith(".lcmlog")]
        self.log_path = Path(paths_out[0]) if paths_out else None

    def _start(self, spec):
        launch = Launch(spec, output_dir=self.workdir)
        self._launches.append(launch)
        try:
            launch.start()
        except LaunchError as error:
            self.close()
            raise CellError(self._with_tails(str(error), launch)) from None

    def start_again(self, process, overrides=None):
        """Start `process` of the launch file once more (after it ended, e.g. a controller with
        another configuration), on the same bus, waiting for its readiness."""
        values = dict(self.overrides, **{k: str(v) for k, v in (overrides or {}).items()})
        try:
            spec = load_launch(self.launch_file, lcm_url=self.url, overrides=values, only=[process])
        except LaunchFileError as error:
            raise CellError(f"the cell's launch file: {error}") from None
        self.check_alive()  # the end of the run before is noted while it was expected
        self._expected_exits.discard(process)
        self._start(spec)

    def expect_exit(self, process):
        """`process` may end from now on (a test kills it); its end is then no error."""
        self._expected_exits.add(process)

    def child(self, process):
        """The supervisor's record of the latest run of `process` (its popen, returncode)."""
        for launch in reversed(self._launches):
            for child in launch.children:
                if child.spec.name == process and child.runs:
                    return child
        raise KeyError(process)

    def check_alive(self):
        """CellError when a process of the cell ended that was not expected to (with its last lines)."""
        for launch in self._launches:
            for event in launch.poll():
                if event.what != "exited" or event.process in self._expected_exits:
                    continue
                raise CellError(self._with_tails(event.text, launch, event.process))
            if launch.end is not None and not launch.requested_stop:
                ended = {c.spec.name for c in launch.children if c.state == "ended"}
                if not ended <= self._expected_exits:
                    raise CellError(self._with_tails(launch.end.message, launch))

    def _with_tails(self, text, launch, process=None):
        names = [process] if process else [c.spec.name for c in launch.children if c.runs]
        tails = [f"{n}: {launch.tail(n)}" for n in names if launch.tail(n)]
        return text + (" — last output: " + "; ".join(tails) if tails else "") + f" (output in {self.workdir})"

    def tail(self, process, lines=4) -> str:
        for launch in reversed(self._launches):
            text = launch.tail(process, lines)
            if text:
                return text
        return ""

    def output(self, process) -> str:
        """Everything `process` printed so far (its file in workdir)."""
        path = self.workdir / f"{process}.out"
        return path.read_text(errors="replace") if path.exists() else ""

    @property
    def sim_time(self) -> float:
        return self.controller.sim_time

    def close(self):
        """Stop every process (reverse start order), then the node. Safe to call twice."""
        for launch in reversed(self._launches):
            launch.stop()
        if self.node is not None:
            self.node.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

