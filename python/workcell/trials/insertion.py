"""Insertion trials (thesis 5.2, 5.4, Table 5.2): the learned skill model inside rt_controller's
hybrid position/force loop (Fig. 5.6) on peg_hole.yaml, in the emulator.

    payload = Payload.load(identify_payload("peg_hole", workdir))       # workcell.trials.payload
    trial = insertion_trial(0, model.to_message(), InsertionStart.draw(rng), payload, workdir)

The robot starts where its own approach would leave the peg — over the hole, the tip 2 mm above
the entrance — with an offset of the tip from the hole's axis, a tilt, their directions and a yaw
drawn at random (a scene variant with the robot's initial joints by IK). The force axis is the
tool's z (pushing `push_force` into the work); on the other five axes the model's corrective twist
moves the held pose every cycle. A trial succeeds when the peg's tip rests at the bottom of the
hole (SUCCESS_DEPTH, SUCCESS_AXIS, for SETTLED_S) within the time limit, without a safety stop;
every failure says what happened. Without a model the same trial is the baseline of the
force-controlled push alone. The hole and the peg are the scene's (workcell.scene). docs/learning.md.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import shutil
import time
from pathlib import Path

import numpy as np

from workcell import paths, scene
from workcell.cell import CMD, STATUS, CellError, LockstepCell
from workcell.files import atomic_path

from . import TrialError, cell_overrides
from .payload import Payload, controller_config

SCENE = "peg_hole"
PEG_HOLE_JOINTS = [0.0, 0.4012, -0.6807, 0.0, -0.4889, 0.0]
SUCCESS_DEPTH = 0.0015      # m: the tip within this of the bottom ...
# ... and of the axis. The hole leaves 0.25 mm, but the emulator's wall contacts yield: a peg
# pushed down tilted by the clearance's 0.8 deg sinks up to ~1.5 mm into a wall and still reaches
# the bottom (a tip at the bottom's depth is in the hole: the ring around it is 35 mm tall).
SUCCESS_AXIS = 0.002
SETTLED_S = 0.2             # s: for this long
# The robot's TCP upright over the work (tool z down, x along -x of base_link: peg_hole's start).
UPRIGHT = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


@dataclasses.dataclass(frozen=True)
class PegTask:
    """The task's geometry in base_link, from the scene: the hole's axis, entrance and bottom, and
    the peg (its radius, its tip along the TCP's z)."""
    hole_axis: np.ndarray
    entrance_z: float
    bottom_z: float
    hole_radius: float
    peg_radius: float
    tip_offset: float

    @property
    def depth(self) -> float:
        return self.entrance_z - self.bottom_z


@functools.lru_cache(maxsize=None)
def peg_task(scene_name: str = SCENE) -> PegTask:
    """The peg-hole task of a scene (workcell.scene reads it through sim_bridge's own loader)."""
    s = scene.load(scene_name)
    if s.peg_hole is None or s.peg is None:
        raise TrialError(f"{paths.scene(scene_name)}: not a peg-hole task (no peg_hole, or the payload is no peg)")
    hole = scene.PegHole(s.in_base(s.peg_hole.pose), s.peg_hole.diameter, s.peg_hole.depth)
    return PegTask(hole.axis_xy, hole.entrance_z, hole.bottom_z, hole.radius, s.peg.radius, float(s.peg.tip_in_tool[2]))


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

    def tcp(self, task: PegTask | None = None) -> np.ndarray:
        """The TCP pose (4x4, base_link) of this start."""
        task = task or peg_task()
        u = np.array([math.cos(self.azimuth), math.sin(self.azimuth), 0.0])
        R = rotation_about(np.cross(u, [0, 0, 1.0]), self.tilt) @ rotation_about([0, 0, 1.0], self.yaw) @ UPRIGHT
        d = np.array([math.cos(self.offset_direction), math.sin(self.offset_direction), 0.0])
        # The tip's centre; its lowest rim point lies r sin(tilt) below it.
        tip = np.array([*task.hole_axis, task.entrance_z + self.height + task.peg_radius * math.sin(self.tilt)]) \
            + self.offset * d
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = tip - task.tip_offset * R[:, 2]
        return T

    def describe(self) -> str:
        return (f"offset {1e3 * self.offset:.2f} mm towards {math.degrees(self.offset_direction):.0f} deg, tilt "
                f"{math.degrees(self.tilt):.1f} deg towards {math.degrees(self.azimuth):.0f} deg, yaw "
                f"{math.degrees(self.yaw):.0f} deg")


@dataclasses.dataclass
class InsertionRun:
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


def peg_state(T_tcp, task: PegTask | None = None) -> tuple[float, float, float]:
    """(tip above the bottom m, tip off the axis m, tilt rad) for a TCP pose (4x4)."""
    task = task or peg_task()
    R = T_tcp[:3, :3]
    tip = T_tcp[:3, 3] + task.tip_offset * R[:, 2]
    tilt = math.acos(max(-1.0, min(1.0, -R[2, 2])))
    return tip[2] - task.bottom_z, float(np.hypot(*(tip[:2] - task.hole_axis))), tilt


def joints_for(T: np.ndarray, seed_joints) -> np.ndarray:
    from workcell import _core
    q = _core.Robot().ik_nearest(T, np.asarray(seed_joints, float))
    if q is None:
        raise TrialError("the trial's start pose is out of the robot's reach")
    return np.asarray(q)


def insertion_trial(index: int, model_message, start: InsertionStart, payload: Payload, workdir: Path, *,
                    push_force: float = 5.0, time_limit: float = 12.0, seed: int = 1, overrides: dict | None = None,
                    keep: bool = False) -> InsertionRun:
    """One reproduction of the insertion (module docstring); never raises for what the trial did.
    model_message: the skill_model_t to publish, or None for the push alone."""
    began = time.monotonic()
    trial_dir = Path(workdir) / f"trial-{index:03d}"
    trial_dir.mkdir(parents=True, exist_ok=True)
    trace = []

    def result(success, reason, t=0.0, state=(math.nan, math.nan, math.nan)):
        return InsertionRun(index, start, success, reason, t, time.monotonic() - began, 1e3 * state[0],
                               1e3 * state[1], math.degrees(state[2]), np.array(trace) if trace else None)
    try:
        task = peg_task()
        joints = joints_for(start.tcp(task), PEG_HOLE_JOINTS)
        scene_file = scene.Variant(SCENE).set_initial_joints(joints).write(trial_dir / "scene.yaml")
        config = controller_config(payload.path, trial_dir / "controller.yaml", overrides)
        with LockstepCell(overrides=cell_overrides(scene_file, config, seed), workdir=trial_dir) as cell:
            controller = cell.controller
            controller.wait_ready()
            controller.wait_sim(0.3)
            if model_message is not None:
                controller.publish_skill_model(model_message)
            ack = controller.command(CMD.MODE_HYBRID_FORCE, force_axes=[False, False, True, False, False, False],
                                     force_reference=[0.0, 0.0, push_force, 0.0, 0.0, 0.0])
            if not ack.taken:
                raise CellError(f"rt_controller refused the command: {ack.rejection}")
            t0 = controller.sim_time
            settled_since = None
            state = peg_state(controller.tcp(), task)
            robot = _robot()
            start_reference = robot.frame_pose(controller.joint_reference(), "tcp")
            while controller.sim_time - t0 < time_limit:
                controller.wait_sim(0.01)
                s, now = controller.status, controller.sim_time
                state = peg_state(controller.tcp(), task)
                trace.append((now - t0, 1e3 * state[0], 1e3 * state[1], math.degrees(state[2])))
                if s.state == STATUS.STATE_STOPPED or s.safety_limits & STATUS.LIMIT_WORKSPACE:
                    outcome = result(False, f"safety stop: {s.safety_text or 'controller stopped'}", now - t0, state)
                    break
                inside = state[0] < SUCCESS_DEPTH and state[1] < SUCCESS_AXIS
                settled_since = (settled_since if settled_since is not None else now) if inside else None
                if settled_since is not None and now - settled_since >= SETTLED_S:
                    outcome = result(True, "at the bottom", now - t0, state)
                    break
            else:
                moved = robot.frame_pose(controller.joint_reference(), "tcp")
                shift = moved[:3, 3] - start_reference[:3, 3]
                sideways = float(np.linalg.norm(shift - (shift @ moved[:3, 2]) * moved[:3, 2]))
                outcome = result(False, explain_failure(state, start.tilt, sideways, task), time_limit, state)
    except (CellError, TrialError, scene.SceneError) as e:
        outcome = result(False, f"cell: {e}")
    if outcome.success and not keep:
        shutil.rmtree(trial_dir, ignore_errors=True)   # a failure's scene, configuration and process output stay
    elif outcome.trace is not None:
        with atomic_path(trial_dir / "trace.csv") as tmp:
            np.savetxt(tmp, outcome.trace, delimiter=",", fmt="%.6g",
                       header="t_s,tip_above_bottom_mm,tip_off_axis_mm,tilt_deg")
    return outcome


def _robot():
    from workcell import _core
    return _core.Robot()


def explain_failure(state, start_tilt: float, sideways: float = 0.0, task: PegTask | None = None) -> str:
    """Why a trial that ran out of time failed, from where the peg ended and how far the reference
    moved across the tool axis (only the skill model's correction moves it so)."""
    task = task or peg_task()
    depth, axis, tilt = state
    into = task.depth - depth
    where = (f"tip {1e3 * depth:.1f} mm above the bottom, {1e3 * axis:.1f} mm off the axis, "
             f"tilted {math.degrees(tilt):.1f} deg")
    if into < 0.0005:
        what = "the peg never entered the hole: it rests on the entrance face"
    elif axis > task.hole_radius - task.peg_radius + 0.0005:
        what = f"the peg went {1e3 * into:.1f} mm in and sank into the wall (the emulator's wall contacts yield)"
    else:
        what = f"the peg jammed {1e3 * into:.1f} mm deep"
    if tilt > start_tilt + math.radians(3.0):
        what += f"; the correction tilted it from {math.degrees(start_tilt):.1f} deg"
    if sideways > 0.001:
        what += f"; the skill model's correction moved the reference {1e3 * sideways:.1f} mm sideways"
    return f"time limit: {what} ({where})"
