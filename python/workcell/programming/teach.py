"""Kinesthetic teaching (thesis section 3.3, Figs. 3.11-3.12): record the path the operator leads
the arm along, reduce it to key points, write the program; and the scripted operator that leads
the emulated arm in tests and the demo.

The recorder (`Recorder`, on a workcell.node.Node) keeps every CONTROLLER_STATUS while the
controller is in MODE_LEAD_THROUGH (the compliance (3.13) with the chapter-4 collision filter as
the controller's configuration has it): the TCP pose (FK of the measured joints) and the joints.
Waypoints the operator means explicitly come from
- a marker: `Recorder.mark(name)` (the CLI's Enter key, a script's `mark` entry);
- a gripper toggle: GRIPPER_STATUS's width changing by more than 2 mm between two rests of the
  fingers (the fingers' motion start is the waypoint, and the program gets the gripper step);
- the teleop trigger: a TELEOP_TARGET with waypoint = true (its rising edge).
At the end (`Recorder.program()`), keypoints.key_points picks the key points (the explicit ones,
the operator's pauses, Douglas-Peucker in position and orientation) and the program is:
`move` to the first key point, then `path` steps through the rest with the taught speed and
blend, split by `gripper` steps where the operator toggled the gripper. `Recorder.save(out)`
writes it (program.save), and the raw samples beside it (OUT.recording.csv), so nothing recorded
is lost even if the key points are to be chosen again.

The operator script (`load_script`, `play`): YAML read strictly, a list of entries each one of

    - {force: [fx, fy, fz], torque: [tx, ty, tz], duration: s}   # N and N m at the handle, base axes
    - {rest: s}                     # no wrench: the arm stops (a pause: a dwell key point)
    - {mark: name}                  # an explicit waypoint named `name` where the arm is
    - {gripper: open | close}       # toggle the gripper (the recorder sees it on GRIPPER_STATUS)

(force or torque may be left out: zero). Played on OPERATOR_WRENCH as the emulator's operator
(workcell.cell.OperatorClient's channel); every duration is the controller's (simulated) time.
`record_script` starts a lockstep cell for it (the payload identified first, as the lead-through
demo does); `record_and_reproduce` also runs the program it wrote and measures the reproduction.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from workcell import config, lcmtypes
from workcell.files import write_atomically
from workcell.geometry import quaternion_matrix

from . import keypoints as K
from . import program as P

STATUS = lcmtypes.controller_status_t
CMD = lcmtypes.controller_command_t
GRIPPER_TOGGLE = 0.002          # m: a width change between rests larger than this is a toggle
DEFAULT_SPEED = 0.1             # m/s: the taught path's reproduction speed
DEFAULT_BLEND = 0.004           # m: corner blends of the taught path (a 90 deg corner cut by 1.4 mm)
SCRIPT_SCENE = "empty_cell"
SCRIPTS = Path(__file__).resolve().parent / "scripts"
RECORDING_COLUMNS = ("t_s x y z qw qx qy qz " + " ".join(f"q{i}" for i in range(1, 7))).split()


class TeachError(RuntimeError):
    """Teaching could not go on (nothing recorded, a script that cannot be used, a cell that
    failed); the message says why."""


# ---- the recorder ---------------------------------------------------------------------------------

@dataclasses.dataclass
class Event:
    index: int            # the sample the event belongs to
    kind: str             # "mark", "gripper", "trigger"
    name: str = ""        # the waypoint's name (a mark's own), "" = automatic
    action: str = ""      # gripper: "open" or "close"


class Recorder:
    """Records the lead-through path from CONTROLLER_STATUS on `node` (module docstring)."""

    def __init__(self, node, tolerances: K.Tolerances | None = None, speed=DEFAULT_SPEED, blend=DEFAULT_BLEND,
                 log=None):
        self.tolerances = tolerances or K.Tolerances()
        self.speed, self.blend = float(speed), float(blend)
        self.log = log or (lambda text: None)
        self.t, self.p, self.q, self.joints = [], [], [], []
        self.events: list[Event] = []
        self.refused = 0              # statuses with non-finite or missing values: not kept
        self.status = None
        self.gripper_width = None     # the width at the fingers' last rest
        self._gripper_moving = False
        self._gripper_start = None
        self._trigger = False
        self.subscriptions = [
            node.subscribe("CONTROLLER_STATUS", STATUS, self.on_status),
            node.subscribe("GRIPPER_STATUS", lcmtypes.gripper_status_t, self.on_gripper),
            node.subscribe("TELEOP_TARGET", lcmtypes.teleop_target_t, self.on_teleop),
        ]
        self.node = node

    def close(self):
        for sub in self.subscriptions:
            self.node.unsubscribe(sub)
        self.subscriptions = []

    @property
    def samples(self) -> int:
        return len(self.t)

    @property
    def recording(self) -> bool:
        """The controller is leading (the latest status is MODE_LEAD_THROUGH, not stopped)."""
        s = self.status
        return s is not None and s.mode == CMD.MODE_LEAD_THROUGH and s.state != STATUS.STATE_STOPPED

    def on_status(self, msg):
        self.status = msg
        if not self.recording:
            return
        pose = msg.tcp_pose
        values = [*pose.position, *pose.orientation, *msg.joint_position]
        if (msg.num_joints != P.NUM_JOINTS or len(msg.joint_position) != P.NUM_JOINTS
                or not all(math.isfinite(v) for v in values) or np.linalg.norm(pose.orientation) < 0.5):
            self.refused += 1
            return
        if self.t and msg.utime * 1e-6 <= self.t[-1]:
            return  # a repeated or older status (a replay): the path goes forward in time
        self.t.append(msg.utime * 1e-6)
        self.p.append(list(pose.position))
        self.q.append(list(pose.orientation))
        self.joints.append(list(msg.joint_position))

    def on_gripper(self, msg):
        if not math.isfinite(msg.width):
            return
        if msg.moving and not self._gripper_moving:
            self._gripper_start = self.samples - 1
        if not msg.moving:
            if (self.gripper_width is not None and abs(msg.width - self.gripper_width) > GRIPPER_TOGGLE
                    and self.recording):
                index = self._gripper_start if self._gripper_start is not None else self.samples - 1
                if index >= 0 and self.samples:
                    action = "close" if msg.width < self.gripper_width else "open"
                    self.events.append(Event(index, "gripper", action=action))
                    self.log(f"gripper {action}: a waypoint at sample {index}")
            self.gripper_width = msg.width
            self._gripper_start = None
        self._gripper_moving = bool(msg.moving)

    def on_teleop(self, msg):
        if msg.waypoint and not self._trigger:
            self.mark(kind="trigger")
        self._trigger = bool(msg.waypoint)

    def mark(self, name="", kind="mark"):
        """An explicit waypoint at the latest sample; its name, or None when nothing is recorded
        yet (said in the log). ValueError for a name that is no plain word or taken already."""
        if name:
            P.check_name(name)
            if any(e.name == name for e in self.events):
                raise P.ProgramError(f"waypoint name {name!r} is taken already")
        if not self.samples:
            self.log("no waypoint stored: nothing recorded yet (is the controller in lead-through?)")
            return None
        self.events.append(Event(self.samples - 1, kind, name))
        self.log(f"waypoint {name or '#' + str(len(self.events))} stored at sample {self.samples - 1}")
        return name or f"#{len(self.events)}"

    # -- the result --

    def arrays(self):
        """(t (n,), positions (n, 3), quaternions (n, 4), joints (n, 6))."""
        return (np.array(self.t), np.array(self.p).reshape(-1, 3), np.array(self.q).reshape(-1, 4),
                np.array(self.joints).reshape(-1, P.NUM_JOINTS))

    def key_indices(self) -> list:
        t, p, q, _ = self.arrays()
        return K.key_points(p, q, t, self.tolerances, explicit=[e.index for e in self.events])

    def program(self, name="taught_path"):
        """(Program, key indices). TeachError when fewer than 2 samples were recorded."""
        if self.samples < 2:
            raise TeachError(f"nothing to teach: {self.samples} samples recorded in lead-through "
                             "(was the controller in MODE_LEAD_THROUGH, and did the arm move?)")
        t, p, q, joints = self.arrays()
        keys = self.key_indices()
        prog = P.Program(name)
        named = {}
        for e in self.events:
            if e.name:
                named.setdefault(e.index, e.name)
        taken = set(named.values())
        names, counter = {}, 0
        for k in keys:
            if k in named:
                names[k] = named[k]
                continue
            counter += 1
            while f"p{counter}" in taken:
                counter += 1
            names[k] = f"p{counter}"
        for k in keys:
            T = np.eye(4)
            T[:3, :3] = quaternion_matrix(*(q[k] / np.linalg.norm(q[k])))
            T[:3, 3] = p[k]
            prog.add_waypoint(names[k], joints[k], T)
        grips = {}
        for e in self.events:
            if e.kind == "gripper":
                grips.setdefault(e.index, []).append(e.action)
        prog.steps.append(P.Move(names[keys[0]], 0.5))
        for action in grips.get(keys[0], []):
            prog.steps.append(P.Gripper(action))
        path = []
        for k in keys[1:]:
            path.append(names[k])
            if k in grips or k == keys[-1]:
                prog.steps.append(P.PathStep(path, self.speed, self.blend))
                path = []
                for action in grips.get(k, []):
                    prog.steps.append(P.Gripper(action))
        return prog, keys

    def save(self, out, name=None) -> dict:
        """Write the recording (OUT.recording.csv) and, when at least 2 samples were recorded, the
        program (OUT). The summary: samples, key_points, reduction, program, recording."""
        out = Path(out)
        recording = recording_path(out)
        save_recording(self, recording)
        summary = {"samples": self.samples, "recording": str(recording), "refused_statuses": self.refused}
        prog, keys = self.program(name or out.stem)
        P.save(prog, out)
        summary.update(key_points=len(keys), reduction=self.samples / len(keys), program=str(out),
                       waypoints=len(prog.waypoints), steps=len(prog.steps), key_indices=keys)
        return summary


def recording_path(program_path) -> Path:
    program_path = Path(program_path)
    return program_path.with_name(program_path.name + ".recording.csv")


def save_recording(recorder: Recorder, path) -> Path:
    """The recorded samples as CSV (RECORDING_COLUMNS; t in the controller's seconds)."""
    t, p, q, joints = recorder.arrays()
    lines = [",".join(RECORDING_COLUMNS)]
    for row in np.column_stack([t, p, q, joints]) if len(t) else []:
        lines.append(",".join(f"{v:.9g}" for v in row))
    return write_atomically(path, "\n".join(lines) + "\n")


def load_recording(path):
    """(t, positions, quaternions, joints) of a recording CSV; TeachError for a file that is not one."""
    text = config.read_text(path, error=TeachError)
    rows = text.strip().splitlines()
    if not rows or rows[0].split(",") != RECORDING_COLUMNS:
        raise TeachError(f"{path}:1: not a recording (the header must be {','.join(RECORDING_COLUMNS)})")
    data = []
    for i, row in enumerate(rows[1:], start=2):
        try:
            values = [float(v) for v in row.split(",")]
        except ValueError:
            raise TeachError(f"{path}:{i}: not a row of numbers") from None
        if len(values) != len(RECORDING_COLUMNS) or not all(math.isfinite(v) for v in values):
            raise TeachError(f"{path}:{i}: needs {len(RECORDING_COLUMNS)} finite numbers")
        data.append(values)
    a = np.array(data).reshape(-1, len(RECORDING_COLUMNS))
    return a[:, 0], a[:, 1:4], a[:, 4:8], a[:, 8:14]


# ---- the operator script ---------------------------------------------------------------------------

@dataclasses.dataclass
class Push:
    force: tuple
    torque: tuple
    duration: float
    line: int = 0


@dataclasses.dataclass
class Rest:
    duration: float
    line: int = 0


@dataclasses.dataclass
class Mark:
    name: str
    line: int = 0


@dataclasses.dataclass
class Toggle:
    action: str
    line: int = 0


@dataclasses.dataclass
class Script:
    name: str
    scene: str
    entries: list
    file: str = ""

    @property
    def duration(self) -> float:
        return sum(getattr(e, "duration", 0.0) for e in self.entries)

    @property
    def uses_gripper(self) -> bool:
        return any(isinstance(e, Toggle) for e in self.entries)


MAX_FORCE = 30.0     # N: an operator's push on the handle, not a crash
MAX_TORQUE = 5.0     # N m
MAX_DURATION = 120.0  # s per entry


def load_script(path) -> Script:
    """The operator script in `path` (module docstring); TeachError `FILE:LINE: what`.

        name: square                 # optional
        scene: empty_cell            # optional: the sim_bridge scene to teach in
        script:
          - {rest: 0.5}
          - {force: [0, 5, 0], duration: 0.6}
          ...
    """
    try:
        root = config.load(path)
        name = root.text("name", Path(path).stem)
        scene = root.text("scene", SCRIPT_SCENE)
        entries, marks = [], {}
        for e in root.sections("script"):
            kinds = [k for k in ("force", "torque", "rest", "mark", "gripper") if k in e.data]
            pushing = bool(set(kinds) & {"force", "torque"})
            other = [k for k in kinds if k not in ("force", "torque")]
            if (pushing and other) or len(other) > 1 or not kinds:
                e.fail(None, "an entry is one of {force, torque, duration}, {rest: s}, {mark: name}, "
                             f"{{gripper: open|close}}; got {', '.join(kinds) or ', '.join(map(str, e.keys())) or 'nothing'}")
            line = e.line
            if pushing:
                force = e.numbers("force", 3, [0.0, 0.0, 0.0])
                torque = e.numbers("torque", 3, [0.0, 0.0, 0.0])
                if np.linalg.norm(force) > MAX_FORCE:
                    e.fail("force", f"{np.linalg.norm(force):.1f} N is more than an operator's push ({MAX_FORCE:g} N)")
                if np.linalg.norm(torque) > MAX_TORQUE:
                    e.fail("torque", f"{np.linalg.norm(torque):.1f} N m is more than an operator's twist ({MAX_TORQUE:g} N m)")
                duration = e.number("duration", low=0.0, high=MAX_DURATION)
                entries.append(Push(tuple(force), tuple(torque), duration, line))
            elif other[0] == "rest":
                entries.append(Rest(e.number("rest", low=0.0, high=MAX_DURATION), line))
            elif other[0] == "mark":
                name_ = e.text("mark")
                try:
                    P.check_name(name_)
                except P.ProgramError as err:
                    e.fail("mark", str(err).split(": ", 1)[1])
                if name_ in marks:
                    e.fail("mark", f"{name_!r} is marked twice (first at line {marks[name_]})")
                marks[name_] = line
                entries.append(Mark(name_, line))
            else:
                entries.append(Toggle(e.choice("gripper", ("open", "close")), line))
        root.finish()
    except config.ConfigError as err:
        raise TeachError(str(err)) from None
    if not any(isinstance(e, Push) for e in entries):
        raise TeachError(f"{path}: the script never pushes the handle: nothing would be taught")
    return Script(name, scene, entries, str(path))


def apply_wrench(node, controller, force, torque):
    """The operator's wrench on OPERATOR_WRENCH (until replaced), and until the emulator applies
    it: the F/T reading moves by half a force change (a torque alone: the next 5 ms)."""
    readings = []
    sub = node.subscribe("FT_WRENCH", lcmtypes.wrench_t, lambda w: readings.append(np.array(w.force)))
    try:
        controller.wait(lambda: bool(readings), "FT_WRENCH (is the emulator running?)")
        before = readings[-1]
        w = lcmtypes.external_wrench_t()
        w.utime = node.clock.utime()
        w.frame, w.force, w.torque, w.duration = "handle", [float(f) for f in force], [float(t) for t in torque], 0.0
        node.publish("OPERATOR_WRENCH", w)
        change = 0.5 * np.linalg.norm(np.asarray(force, float) - getattr(node, "_operator_force", np.zeros(3)))
        if change >= 0.5:
            controller.wait(lambda: np.linalg.norm(readings[-1] - before) >= change,
                            "the emulator did not apply the operator wrench")
        else:
            controller.wait_sim(0.005)
    finally:
        node.unsubscribe(sub)
    node._operator_force = np.asarray(force, float)


def play(script: Script, node, controller, recorder: Recorder, gripper=None, log=print):
    """Play the script's entries (the controller must be in lead-through already); the wrench is
    taken off however it ends."""
    try:
        for e in script.entries:
            if isinstance(e, Push):
                apply_wrench(node, controller, e.force, e.torque)
                controller.wait_sim(e.duration)
            elif isinstance(e, Rest):
                apply_wrench(node, controller, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
                controller.wait_sim(e.duration)
            elif isinstance(e, Mark):
                recorder.mark(e.name)
            elif isinstance(e, Toggle):
                if gripper is None:
                    raise TeachError(f"{script.file}:{e.line}: a gripper entry, but no gripper")
                width, force, speed = P.Gripper(e.action).command()
                gripper.send(width, force, speed)
                controller.wait_sim(0.05)
                gripper.wait_still(lambda: controller.sim_time, P.GRIPPER_MAX_WIDTH / speed + 2.0)
                controller.wait_sim(0.05)  # the recorder sees the fingers at rest
    finally:
        try:
            apply_wrench(node, controller, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        except Exception:  # the cell is gone: nothing pushes any more either
            pass


# ---- a lockstep cell for the scripted operator -----------------------------------------------------

def teaching_cell(scene_name, workdir: Path, max_speed=1.0):
    """A LockstepCell on the scene with the identified payload (ft_calibrate in a cell of its
    own, as the lead-through demo does) and the shipped controller configuration: lead-through
    with the chapter-4 filter as configured. Paced at `max_speed` times real time: the operator's
    wrench then takes effect within a tick or two of being sent (docs: the lead-through demo)."""
    from workcell import paths
    from workcell.cell import LockstepCell
    from workcell.trials import TrialError, cell_overrides
    from workcell.trials.payload import controller_config, identify_payload

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        scene_file = paths.scene(scene_name)
    except Exception as e:
        raise TeachError(f"scene {scene_name!r}: {e}") from None
    try:
        payload = identify_payload(scene_name, workdir / "payload")
    except TrialError as e:
        raise TeachError(str(e)) from None
    config_file = controller_config(payload, workdir / "controller.yaml")
    return LockstepCell(overrides=cell_overrides(scene_file, config_file, max_speed=max_speed), workdir=workdir / "cell")


def _lead(cell, log):
    from workcell.cell import CellError
    controller = cell.controller
    controller.wait_ready()
    controller.wait_sim(0.5)
    ack = controller.command(CMD.MODE_LEAD_THROUGH)
    if not ack.taken:
        raise CellError(f"rt_controller refused lead-through: {ack.rejection}")
    controller.wait_sim(0.3)


def record_script(script_path, out, workdir, *, tolerances=None, speed=DEFAULT_SPEED, blend=DEFAULT_BLEND,
                  log=print, reproduce=False) -> dict:
    """Teach by the operator script in a lockstep cell of its own: record, write the program to
    `out` (and its recording beside it). With `reproduce`, run the program in the same cell and
    measure the reproduction (record_and_reproduce). The summary dict."""
    from workcell.cell import CellError

    script = load_script(script_path)
    workdir = Path(workdir)
    summary = {"script": str(script_path), "scene": script.scene}
    recorder = None
    try:
        with teaching_cell(script.scene, workdir) as cell:
            recorder = Recorder(cell.node, tolerances, speed, blend, log=log)
            if script.uses_gripper:
                cell.controller.wait_ready()
                cell.gripper.home()
            _lead(cell, log)
            log(f"teach: playing {script.file} ({script.duration:.1f} s of operator) in lead-through")
            play(script, cell.node, cell.controller, recorder, cell.gripper, log)
            cell.controller.wait_sim(0.1)
            ack = cell.controller.command(CMD.MODE_HOLD)
            if not ack.taken:
                raise CellError(f"rt_controller refused to hold: {ack.rejection}")
            recorder.close()
            summary.update(recorder.save(out))
            log(f"teach: {summary['samples']} samples -> {summary['key_points']} key points "
                f"({summary['reduction']:.1f}x fewer); program {out}")
            if reproduce:
                summary.update(reproduce_in(cell, out, recorder, log))
    except CellError as e:
        raise TeachError(f"the teaching cell: {e}") from None
    finally:
        # However the run ended (a cell that failed, Ctrl-C): what was recorded is written.
        if recorder is not None and "program" not in summary and recorder.samples:
            try:
                if recorder.samples >= 2:
                    summary.update(recorder.save(out))
                    log(f"teach: the run ended early; the {recorder.samples} samples recorded so far are in {out}")
                else:
                    save_recording(recorder, recording_path(out))
            except (OSError, P.ProgramError, TeachError, ValueError) as error:
                log(f"teach: the recording could not be written: {error}")
    return summary


def reproduce_in(cell, program_file, recorder: Recorder, log=print) -> dict:
    """Run the program file in the cell; the deviation of the executed path from the recorded
    one (both one-sided distances, keypoints.path_deviation) and from the programmed polyline."""
    from . import run
    prog = P.load(program_file)
    report = run.run_program(prog, cell.controller, cell.gripper, log=log)
    if not report.ok:
        raise TeachError(f"the reproduction failed: {report.error}")
    _, recorded, _, _ = recorder.arrays()
    executed = report.executed_tcp()
    path_steps = [s for s in report.steps if s.kind == "path"]
    result = {
        "max_deviation_m": K.path_deviation(executed, recorded),
        "max_deviation_programmed_m": max(s.deviation_m for s in path_steps),
        "reproduction_s": sum(s.duration_s for s in path_steps),
        "recording_s": recorder.t[-1] - recorder.t[0],
        "report": report,
    }
    log(f"reproduce: the executed path within {result['max_deviation_m'] * 1e3:.2f} mm of the recorded one "
        f"({result['max_deviation_programmed_m'] * 1e3:.2f} mm of the programmed lines)")
    return result


def record_and_reproduce(script=None, workdir=".", **options) -> dict:
    """The demo's call: teach by `script` (default: the shipped scripts/teach_square.yaml) in a
    lockstep cell, write workdir/taught.yaml, reproduce it in the same cell. Returns samples,
    key_points, reduction, max_deviation_m (executed vs recorded path), program, recording,
    and report (run.RunReport: the executed TCP path and joint velocities per step)."""
    script = Path(script) if script is not None else SCRIPTS / "teach_square.yaml"
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    return record_script(script, workdir / "taught.yaml", workdir, reproduce=True, **options)


def plot_reproduction(result: dict, png) -> Path:
    """Figs. 3.11 and 3.12 from a record_and_reproduce result: the recorded path, the key points and
    the reproduced path (3D), and the joint velocity reference of the reproduction."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from workcell.files import save_figure

    t, recorded, _, _ = load_recording(result["recording"])
    keys = result["key_indices"]
    report = result["report"]
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(*recorded.T, color="tab:blue", label=f"recorded ({len(recorded)} samples)")
    ax.plot(*recorded[keys].T, "o", color="black", ms=4, label=f"key points ({len(keys)})")
    executed = report.executed_tcp()
    ax.plot(*executed.T, color="tab:orange", label="reproduced")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    span = np.ptp(recorded, axis=0)
    ax.set_box_aspect(np.maximum(span, 0.1 * span.max() + 1e-3))  # metres alike on every axis
    ax.set_title(f"kinesthetic path (max deviation {result['max_deviation_m'] * 1e3:.1f} mm)")
    ax.legend(fontsize=8)
    ax2 = fig.add_subplot(1, 2, 2)
    steps = [s for s in report.steps if s.kind == "path" and s.time is not None]
    if steps:
        t0 = steps[0].time[0]
        for j in range(P.NUM_JOINTS):
            ax2.plot(np.concatenate([s.time for s in steps]) - t0,
                     np.concatenate([s.joint_velocity[:, j] for s in steps]), label=f"joint {j + 1}")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("joint velocity (rad/s)")
    ax2.set_title("reproduction: joint velocities")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    out = save_figure(fig, png, dpi=110)
    plt.close(fig)
    return out
