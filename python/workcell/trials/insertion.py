"""The robot reproduction phase of remote lead-through teaching (thesis 5.2, 5.4): the learned skill
model inside rt_controller's hybrid position/force loop (Fig. 5.6), in the emulator.

    payload = Payload.load(identify_payload(SCENES / "peg_hole.yaml", workdir))   # ft_calibrate, once
    trial = insertion_trial(0, model.encode(), model.seq, InsertionStart.draw(rng), payload, workdir)
    run = grinding_run(model, payload, workdir)

Each run is sim_bridge in lockstep on a private LCM URL with rt_controller (its configuration plus
the identified payload, so that the peg's or the pad's weight is not taken for a contact), the
skill model published on SKILL_MODEL and a MODE_HYBRID_FORCE command:

* **Insertion** (peg_hole.yaml): the robot starts where its own approach would leave the peg —
  over the hole, the tip 2 mm above the entrance — with an offset of the tip from the hole's axis,
  a tilt, their directions and a yaw drawn at random (a scene copy with the robot's initial joints
  by IK). The force axis is the tool's z (the peg's axis, pushing `push_force` into the work); on
  the other five axes the model's corrective twist (wrench -> twist, tool frame) moves the held
  pose every cycle. A trial succeeds when the peg's tip rests at the bottom of the hole (within
  1.5 mm of it and 1 mm of the axis, for 0.2 s) within the time limit, without a safety stop;
  every failure says what happened. Without a model (`model_message=None`) the same trial is the
  baseline of the force-controlled push alone.
* **Grinding** (grinding_plate.yaml): the pad follows the plate's diagonal through both press
  regions under MODE_HYBRID_FORCE with the force axis z, whose reference the controller takes each
  cycle from the pose -> force model (x, y -> fz). The measured pressing force along the path is
  compared with the model's reference map (Fig. 5.13).
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import yaml

import workcell
from workcell.bus import private_url, with_receive_buffer

ROOT = Path(workcell.__file__).resolve().parents[2]
SCENES = ROOT / "sim_bridge" / "scenes"
CONTROLLER_CONFIG = ROOT / "rt_controller" / "config" / "controller.yaml"

# peg_hole.yaml: the hole's axis, entrance and bottom; the peg (radius, its tip along the TCP's z).
HOLE_AXIS = np.array([0.45, 0.0])
ENTRANCE_Z = 0.040
BOTTOM_Z = 0.005
HOLE_RADIUS = 0.0129425
PEG_RADIUS = 0.0126925
TIP_OFFSET = 0.065


class ReproductionError(Exception):
    """The cell could not be set up (missing build, a process that died at start, bad model)."""


def _binary(*parts) -> str:
    path = os.path.join(workcell.BUILD_DIR, *parts)
    if not os.path.exists(path):
        raise ReproductionError(f"{path} is not built: run tools/workcell build (or set WORKCELL_BUILD_DIR)")
    return path


# ---- the cell -----------------------------------------------------------------------------------

class Cell:
    """sim_bridge (lockstep) and rt_controller on a private LCM URL, and a listener of their status.

    Their output goes to files (a full pipe would block them); a process that dies is reported with
    the last lines it wrote."""

    def __init__(self, scene: Path, controller_config: Path, workdir: Path, seed: int = 1, wrench: bool = False,
                 max_speed: float | None = None):
        import lcm
        from workcell import lcmtypes
        self.lcmtypes = lcmtypes
        self.url = private_url()
        self.workdir = Path(workdir)
        # 4 MiB: object clouds and camera frames are large; the default buffer drops them (and
        # liblcm says so on every start).
        self.bus = lcm.LCM(with_receive_buffer(self.url, 4 << 20))
        self.status = None
        self.wrench = None   # the latest FT_WRENCH
        self.sim_utime = 0
        self.wrenches = []   # (utime, force, torque) while recording
        self.recording = False
        # The controller's status (100 Hz) carries the emulator's time: decoding every DSA_STATUS
        # at lockstep speed would leave this process behind.
        self.bus.subscribe("CONTROLLER_STATUS", self._on_status)
        if wrench:
            self.bus.subscribe("FT_WRENCH", self._on_wrench)
        self._procs = []
        self.controller = self._start("rt_controller", [_binary("rt_controller", "rt_controller"), "--config",
                                                        str(controller_config), "--lcm-url", self.url])
        time.sleep(0.2)  # subscribed before the emulator's first status
        self.sim = self._start("sim_bridge", [_binary("sim_bridge", "sim_bridge"), "--scene", str(scene), "--mode",
                                              "lockstep", "--lcm-url", self.url, "--seed", str(seed),
                                              "--lockstep-timeout-ms", "500",
                                              *(["--max-speed", f"{max_speed:g}"] if max_speed else [])])
        self.seq = 0

    def _start(self, name, args):
        out = open(self.workdir / f"{name}.out", "w+")
        proc = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self._procs.append((name, proc, out))
        return proc

    def _on_status(self, _, data):
        try:
            self.status = self.lcmtypes.decode(data, self.lcmtypes.controller_status_t)
        except ValueError:
            return
        self.sim_utime = self.status.utime

    def _on_wrench(self, _, data):
        try:
            self.wrench = self.lcmtypes.decode(data, self.lcmtypes.wrench_t)
        except ValueError:
            return
        if self.recording:
            self.wrenches.append((self.wrench.utime, self.wrench.force, self.wrench.torque))

    @property
    def sim_time(self) -> float:
        return self.sim_utime * 1e-6

    def check_alive(self):
        for name, proc, out in self._procs:
            if proc.poll() is not None:
                raise ReproductionError(f"{name} exited with code {proc.returncode}: {self.tail(name)}")

    def tail(self, name, lines=4) -> str:
        for n, _, out in self._procs:
            if n == name:
                out.flush()
                out.seek(0)
                return " | ".join(line.strip() for line in out.read().splitlines()[-lines:])
        return ""

    def spin(self, until, wall_timeout: float = 60.0):
        """Handle messages until until() is true; ReproductionError if a process dies or the
        emulator stops advancing for wall_timeout s."""
        deadline = time.monotonic() + wall_timeout
        last = self.sim_utime
        while not until():
            self.bus.handle_timeout(20)
            if self.sim_utime != last:
                last, deadline = self.sim_utime, time.monotonic() + wall_timeout
            elif time.monotonic() > deadline:
                self.check_alive()
                raise ReproductionError(f"the emulator did not advance for {wall_timeout:.0f} s")

    def run_for(self, seconds: float):
        end = self.sim_utime + int(seconds * 1e6)
        self.spin(lambda: self.sim_utime >= end)

    def wait_ready(self):
        """Until the controller reports on a servoed arm (its first statuses)."""
        self.spin(lambda: self.status is not None and self.sim_time > 0.3)

    def send(self, command):
        """Publish a command and spin until the controller has taken or refused it."""
        self.seq += 1
        command.seq = self.seq
        self.bus.publish("CONTROLLER_COMMAND", command.encode())
        taken = lambda: self.status is not None and command.seq in (self.status.command_seq, self.status.rejected_seq)
        self.spin(taken)
        if self.status.rejected_seq == command.seq:
            raise ReproductionError(f"rt_controller refused the command: {self.status.rejection}")

    def publish_model(self, encoded: bytes, seq: int):
        """The skill model on SKILL_MODEL; a refusal comes back as a rejection of its seq."""
        self.bus.publish("SKILL_MODEL", encoded)
        self.run_for(0.05)
        if self.status is not None and self.status.rejected_seq == seq and "skill model" in self.status.rejection:
            raise ReproductionError(f"rt_controller refused the skill model: {self.status.rejection}")

    def close(self):
        for _, proc, _ in self._procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for name, proc, out in self._procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            out.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def command(**fields):
    from workcell import lcmtypes
    c = lcmtypes.controller_command_t()
    c.speed_scale = 1.0
    for key, value in fields.items():
        setattr(c, key, value)
    return c


def tcp_pose(status) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), rotation (3, 3)) of a controller status."""
    from .pipeline import quaternions_to_matrices
    p = np.array(status.tcp_pose.position)
    R = quaternions_to_matrices(np.array([status.tcp_pose.orientation]))[0]
    return p, R


# ---- scenes and configuration --------------------------------------------------------------------

def scene_with_joints(base: Path, joints, out: Path) -> Path:
    """A copy of a scene file with the robot's initial joints replaced (everything else verbatim)."""
    text = base.read_text()
    pattern = re.compile(r"^(\s*initial_joints:\s*)\[[^\]]*\]", re.M)
    if len(pattern.findall(text)) != 1:
        raise ReproductionError(f"{base}: expected one 'initial_joints: [...]' line")
    out.write_text(pattern.sub(lambda m: m.group(1) + "[" + ", ".join(f"{q:.9f}" for q in joints) + "]", text))
    return out


def scene_without_work(base: Path, out: Path) -> Path:
    """The scene with only its table: room for the identification poses, the same payload."""
    doc = yaml.safe_load(base.read_text())
    doc["objects"] = [o for o in doc.get("objects", []) if o.get("name") == "table"]
    doc["name"] = doc["name"] + "_calibration"
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


@dataclasses.dataclass(frozen=True)
class Payload:
    """The identified payload (rt_controller's payload file), to read contact wrenches as it does."""
    path: Path
    gravity_force: np.ndarray   # base frame, N
    com: np.ndarray             # sensor frame, m
    force_bias: np.ndarray
    torque_bias: np.ndarray

    @classmethod
    def load(cls, path) -> "Payload":
        try:
            doc = yaml.safe_load(Path(path).read_text())
            return cls(Path(path), *(np.array(doc[k], dtype=float) for k in
                                     ("gravity_force", "com", "force_bias", "torque_bias")))
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as e:
            raise ReproductionError(f"{path}: not a payload file of ft_calibrate ({e})") from None

    def contact_wrench_tool(self, R_tool, force, torque, sensor_to_tcp: float = 0.15) -> np.ndarray:
        """What the environment exerts on the tool, at the TCP, in tool axes: (3.14) as
        rt_controller's external_wrench, moved from the sensor to the TCP (same axes)."""
        f_p = R_tool.T @ self.gravity_force
        f = np.asarray(force) - f_p - self.force_bias
        t = np.asarray(torque) - np.cross(self.com, f_p) - self.torque_bias
        return np.concatenate([f, t + np.cross([0.0, 0.0, -sensor_to_tcp], f)])


def controller_config(payload: Path, out: Path, overrides: dict | None = None) -> Path:
    """The shipped controller configuration with the payload file (and any `hybrid:` overrides)."""
    doc = yaml.safe_load(CONTROLLER_CONFIG.read_text())
    doc["payload_file"] = str(payload)
    for key, value in (overrides or {}).items():
        doc.setdefault("hybrid", {})[key] = value
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def identify_payload(scene: Path, workdir: Path) -> Path:
    """ft_calibrate on the scene's robot (its tool and payload, without the work): the payload file."""
    workdir.mkdir(parents=True, exist_ok=True)
    calibration_scene = scene_without_work(scene, workdir / "calibration_scene.yaml")
    payload = workdir / "payload.yaml"
    with Cell(calibration_scene, CONTROLLER_CONFIG, workdir) as cell:
        cell.wait_ready()
        cell.run_for(0.7)
        out = subprocess.run([_binary("rt_controller", "ft_calibrate"), "--output", str(payload), "--lcm-url",
                              cell.url, "--settle", "0.5", "--average", "0.3"],
                             capture_output=True, text=True, timeout=600)
        if out.returncode != 0:
            raise ReproductionError(f"ft_calibrate failed: {(out.stdout + out.stderr).strip()}")
    return payload


# ---- insertion ------------------------------------------------------------------------------------

# The robot's TCP upright over the work (tool z down, x along -x of base_link: peg_hole's start).
UPRIGHT = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


def rotation_about(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


@dataclasses.dataclass(frozen=True)
class InsertionStart:
    """Where a trial starts, as the robot's own approach would leave the peg over the hole: its tip
    `offset` (m) off the hole's axis towards `offset_direction` (rad), tilted by `tilt` (rad) with
    the tip leaning towards `azimuth`, turned by `yaw` about the vertical, the lowest point of its
    tip `height` (m) above the entrance."""
    offset: float
    offset_direction: float
    tilt: float
    azimuth: float
    yaw: float
    height: float

    @classmethod
    def draw(cls, rng: np.random.Generator, max_offset_mm: float = 1.0, max_tilt_deg: float = 3.0,
             height_mm: float = 2.0):
        return cls(offset=1e-3 * max_offset_mm * math.sqrt(rng.uniform()), offset_direction=rng.uniform(0, 2 * math.pi),
                   tilt=math.radians(rng.uniform(0.0, max_tilt_deg)), azimuth=rng.uniform(0, 2 * math.pi),
                   yaw=math.radians(rng.uniform(-30.0, 30.0)), height=1e-3 * height_mm)

    def tcp(self) -> np.ndarray:
        """The TCP pose (4x4, base_link) of this start."""
        u = np.array([math.cos(self.azimuth), math.sin(self.azimuth), 0.0])
        R = rotation_about(np.cross(u, [0, 0, 1.0]), self.tilt) @ rotation_about([0, 0, 1.0], self.yaw) @ UPRIGHT
        d = np.array([math.cos(self.offset_direction), math.sin(self.offset_direction), 0.0])
        # The tip's centre; its lowest rim point lies r sin(tilt) below it.
        tip = np.array([*HOLE_AXIS, ENTRANCE_Z + self.height + PEG_RADIUS * math.sin(self.tilt)]) + self.offset * d
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = tip - TIP_OFFSET * R[:, 2]
        return T

    def describe(self) -> str:
        return (f"offset {1e3 * self.offset:.2f} mm towards {math.degrees(self.offset_direction):.0f} deg, tilt "
                f"{math.degrees(self.tilt):.1f} deg towards {math.degrees(self.azimuth):.0f} deg, yaw "
                f"{math.degrees(self.yaw):.0f} deg")


@dataclasses.dataclass
class TrialResult:
    index: int
    start: InsertionStart
    success: bool
    reason: str
    time_s: float                 # simulated time from the hybrid command to success or the end
    wall_s: float
    depth_mm: float               # the tip above the bottom at the end
    axis_mm: float                # the tip off the hole's axis at the end
    tilt_deg: float               # the peg's tilt at the end
    trace: np.ndarray | None = None   # (n, 4): t s, tip above the bottom mm, off the axis mm, tilt deg


def peg_state(status) -> tuple[float, float, float]:
    """(tip above the bottom m, tip off the axis m, tilt rad) from a controller status."""
    p, R = tcp_pose(status)
    tip = p + TIP_OFFSET * R[:, 2]
    tilt = math.acos(max(-1.0, min(1.0, -R[2, 2])))
    return tip[2] - BOTTOM_Z, float(np.hypot(*(tip[:2] - HOLE_AXIS))), tilt


def joints_for(T: np.ndarray, seed_joints) -> np.ndarray:
    from workcell import _core
    q = _core.Robot().ik_nearest(T, np.asarray(seed_joints, float))
    if q is None:
        raise ReproductionError("the trial's start pose is out of the robot's reach")
    return np.asarray(q)


PEG_HOLE_JOINTS = [0.0, 0.4012, -0.6807, 0.0, -0.4889, 0.0]
SUCCESS_DEPTH = 0.0015      # m: the tip within this of the bottom ...
# ... and of the axis. The hole leaves 0.25 mm, but the emulator's wall contacts yield: a peg
# pushed down tilted by the clearance's 0.8 deg sinks up to ~1.5 mm into a wall and still reaches
# the bottom (a tip at the bottom's depth is in the hole: the ring around it is 35 mm tall).
SUCCESS_AXIS = 0.002
SETTLED_S = 0.2             # s: for this long


def insertion_trial(index: int, model_message: bytes | None, model_seq: int, start: InsertionStart,
                    payload: Payload, workdir: Path, *, push_force: float = 5.0, time_limit: float = 12.0,
                    seed: int = 1, overrides: dict | None = None, keep: bool = False) -> TrialResult:
    """One reproduction of the insertion (module docstring); never raises for what the trial did."""
    began = time.monotonic()
    trial_dir = Path(workdir) / f"trial-{index:03d}"
    trial_dir.mkdir(parents=True, exist_ok=True)
    trace = []

    def result(success, reason, t=0.0, state=(math.nan, math.nan, math.nan)):
        return TrialResult(index, start, success, reason, t, time.monotonic() - began, 1e3 * state[0],
                           1e3 * state[1], math.degrees(state[2]), np.array(trace) if trace else None)
    try:
        joints = joints_for(start.tcp(), PEG_HOLE_JOINTS)
        scene = scene_with_joints(SCENES / "peg_hole.yaml", joints, trial_dir / "scene.yaml")
        config = controller_config(payload.path, trial_dir / "controller.yaml", overrides)
        with Cell(scene, config, trial_dir, seed=seed) as cell:
            cell.wait_ready()
            cell.run_for(0.3)
            if model_message is not None:
                cell.publish_model(model_message, model_seq)
            CMD = cell.lcmtypes.controller_command_t
            cell.send(command(mode=CMD.MODE_HYBRID_FORCE, force_axes=[False, False, True, False, False, False],
                              force_reference=[0.0, 0.0, push_force, 0.0, 0.0, 0.0]))
            t0 = cell.sim_time
            settled_since = None
            state = peg_state(cell.status)
            robot = _robot()
            start_reference = robot.frame_pose(np.array(cell.status.joint_reference), "tcp")
            while cell.sim_time - t0 < time_limit:
                cell.run_for(0.01)
                s = cell.status
                state = peg_state(s)
                trace.append((cell.sim_time - t0, 1e3 * state[0], 1e3 * state[1], math.degrees(state[2])))
                if s.state == cell.lcmtypes.controller_status_t.STATE_STOPPED or s.safety_limits & s.LIMIT_WORKSPACE:
                    outcome = result(False, f"safety stop: {s.safety_text or 'controller stopped'}", cell.sim_time - t0, state)
                    break
                inside = state[0] < SUCCESS_DEPTH and state[1] < SUCCESS_AXIS
                settled_since = (settled_since if settled_since is not None else cell.sim_time) if inside else None
                if settled_since is not None and cell.sim_time - settled_since >= SETTLED_S:
                    outcome = result(True, "at the bottom", cell.sim_time - t0, state)
                    break
            else:
                moved = robot.frame_pose(np.array(cell.status.joint_reference), "tcp")
                shift = moved[:3, 3] - start_reference[:3, 3]
                sideways = float(np.linalg.norm(shift - (shift @ moved[:3, 2]) * moved[:3, 2]))
                outcome = result(False, explain_failure(state, start.tilt, sideways), time_limit, state)
    except ReproductionError as e:
        outcome = result(False, f"cell: {e}")
    if outcome.success and not keep:
        shutil.rmtree(trial_dir, ignore_errors=True)   # a failure's scene, configuration and process output stay
    elif outcome.trace is not None:
        np.savetxt(trial_dir / "trace.csv", outcome.trace, delimiter=",", fmt="%.6g",
                   header="t_s,tip_above_bottom_mm,tip_off_axis_mm,tilt_deg")
    return outcome


def _robot():
    from workcell import _core
    return _core.Robot()


def explain_failure(state, start_tilt: float, sideways: float = 0.0) -> str:
    """Why a trial that ran out of time failed, from where the peg ended and how far the reference
    moved across the tool axis (only the skill model's correction moves it so)."""
    depth, axis, tilt = state
    into = ENTRANCE_Z - BOTTOM_Z - depth
    where = f"tip {1e3 * depth:.1f} mm above the bottom, {1e3 * axis:.1f} mm off the axis, tilted {math.degrees(tilt):.1f} deg"
    if into < 0.0005:
        what = "the peg never entered the hole: it rests on the entrance face"
    elif axis > HOLE_RADIUS - PEG_RADIUS + 0.0005:
        what = f"the peg went {1e3 * into:.1f} mm in and sank into the wall (the emulator's wall contacts yield)"
    else:
        what = f"the peg jammed {1e3 * into:.1f} mm deep"
    if tilt > start_tilt + math.radians(3.0):
        what += f"; the correction tilted it from {math.degrees(start_tilt):.1f} deg"
    if sideways > 0.001:
        what += f"; the skill model's correction moved the reference {1e3 * sideways:.1f} mm sideways"
    return f"time limit: {what} ({where})"


# ---- grinding -------------------------------------------------------------------------------------

# grinding_plate.yaml: the plate's top, the pad's face along the TCP's z, the plate and its diagonal
# (through both press regions) where the pad stays 5 mm in from the edges, as the demonstrator's.
PLATE_TOP_Z = 0.010
PAD_FACE = 0.035
PLATE_CENTER = np.array([0.50, 0.0])
DIAGONAL_HALF = np.array([0.0975, 0.065])   # from the centre to one end of the reachable diagonal
GRINDING_JOINTS = [0.0, 0.6278, -0.5543, 0.0, -0.3887, 0.0]
# The measured force is averaged over this (s): the emulator's rigid pad-plate contact is
# impulsive — the pad touches in single-step impacts of hundreds of newtons some 50-100 ms apart
# (docs/rt_controller.md: single F/T samples spike by tens of newtons), and the loop regulates
# the mean. 0.2 s is 4 mm of the path at GRINDING_SPEED, against press regions of 60 mm.
FORCE_WINDOW_S = 0.2
GRINDING_SPEED = 0.02        # m/s along the diagonal
# The hybrid admittance for grinding (m/(N s)): at the shipped 0.002 the rigid pad bounces on the
# plate (contact, impact, lift-off, ~10 Hz), at 0.0005 it stays down.
GRINDING_FORCE_GAIN = 0.0005


@dataclasses.dataclass
class GrindingRun:
    along: np.ndarray        # (n,) m along the diagonal
    xy: np.ndarray           # (n, 2) the TCP
    reference: np.ndarray    # (n,) the model's force at xy
    measured: np.ndarray     # (n,) the pressing force, averaged over FORCE_WINDOW_S
    raw_samples: int         # F/T readings used
    expected_samples: int    # F/T readings the emulator published meanwhile
    safety: str              # "" or what stopped the robot

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(np.mean((self.measured - self.reference) ** 2)))

    @property
    def peak(self) -> float:
        return float(np.max(self.reference))

    @property
    def rms_error_ratio(self) -> float:
        return self.rms_error / self.peak


def _pose_msg(position, R):
    from workcell import lcmtypes
    from scipy.spatial.transform import Rotation
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    p = lcmtypes.pose_t()
    p.position, p.orientation = [float(v) for v in position], [float(w), float(x), float(y), float(z)]
    return p


def grinding_run(model, payload: Payload, workdir: Path, *, speed: float = GRINDING_SPEED,
                 fallback_force: float = 3.0, max_speed: float = 1.5, seed: int = 1) -> GrindingRun:
    """The pad along the plate's diagonal under the pose -> force skill (module docstring).
    max_speed paces the emulator so that this process receives every F/T reading."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    config = controller_config(payload.path, workdir / "controller.yaml", {"force_gain": GRINDING_FORCE_GAIN})
    start_xy, end_xy = PLATE_CENTER - DIAGONAL_HALF, PLATE_CENTER + DIAGONAL_HALF
    hover = PLATE_TOP_Z + PAD_FACE + 0.003
    with Cell(SCENES / "grinding_plate.yaml", config, workdir, seed=seed, wrench=True, max_speed=max_speed) as cell:
        CMD, STATUS = cell.lcmtypes.controller_command_t, cell.lcmtypes.controller_status_t
        cell.wait_ready()
        cell.publish_model(model.encode(), model.seq)
        _, R0 = tcp_pose(cell.status)
        cell.send(command(mode=CMD.MODE_CARTESIAN_PATH, speed_scale=0.5, num_path_points=1,
                          path=[_pose_msg([*start_xy, hover], R0)], path_time=[0.0]))
        cell.spin(lambda: cell.status.state in (STATUS.STATE_DONE, STATUS.STATE_STOPPED))
        if cell.status.state == STATUS.STATE_STOPPED:
            raise ReproductionError(f"the robot stopped on its way to the plate: {cell.status.safety_text}")
        settle = 1.0
        duration = float(np.linalg.norm(end_xy - start_xy)) / speed
        statuses, cell.wrenches, cell.recording = [], [], True
        cell.send(command(mode=CMD.MODE_HYBRID_FORCE, force_axes=[False, False, True, False, False, False],
                          force_reference=[0.0, 0.0, fallback_force, 0.0, 0.0, 0.0], num_path_points=2,
                          path=[_pose_msg([*start_xy, hover], R0), _pose_msg([*end_xy, hover], R0)],
                          path_time=[settle, settle + duration]))
        t0, safety = cell.sim_utime, ""
        last = None
        while cell.sim_utime - t0 < (settle + duration + 0.2) * 1e6:
            cell.spin(lambda: cell.status is not last)
            last = cell.status
            statuses.append((last.utime, *tcp_pose(last)))
            if last.state == STATUS.STATE_STOPPED or last.safety_limits & STATUS.LIMIT_WORKSPACE:
                safety = last.safety_text or "controller stopped"
                break
        cell.recording = False
        wrenches = list(cell.wrenches)
    return _grinding_result(model, payload, statuses, wrenches, t0, settle, start_xy, end_xy, safety)


def _grinding_result(model, payload, statuses, wrenches, t0, settle, start_xy, end_xy, safety) -> GrindingRun:
    """The pressing force along the path (each F/T reading with the pose of its status), averaged,
    beside the model's reference at the same place; from when the pad starts along the diagonal."""
    if len(statuses) < 10 or len(wrenches) < 100:
        raise ReproductionError(f"too little data: {len(statuses)} statuses, {len(wrenches)} F/T readings")
    s_utime = np.array([s[0] for s in statuses])
    w_utime = np.array([w[0] for w in wrenches])
    index = np.clip(np.searchsorted(s_utime, w_utime), 0, len(statuses) - 1)
    force = np.array([-payload.contact_wrench_tool(statuses[i][2], w[1], w[2])[2] for i, w in zip(index, wrenches)])
    xy = np.array([statuses[i][1][:2] for i in index])
    moving = w_utime >= t0 + settle * 1e6
    window = max(1, int(round(FORCE_WINDOW_S * 1e3)))
    smoothed = np.convolve(force, np.ones(window) / window, mode="same")
    keep = moving & (np.arange(len(force)) >= window) & (np.arange(len(force)) < len(force) - window)
    direction = (end_xy - start_xy) / np.linalg.norm(end_xy - start_xy)
    along = (xy[keep] - start_xy) @ direction
    reference = model.predict(xy[keep])[:, 0]
    expected = int((w_utime[-1] - w_utime[0]) / 1000) + 1
    return GrindingRun(along, xy[keep], reference, smoothed[keep], len(wrenches), expected, safety)
