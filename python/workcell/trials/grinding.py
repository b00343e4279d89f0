"""Grinding runs (thesis 5.4, Fig. 5.13): the pad follows grinding_plate.yaml's diagonal through
both press regions under MODE_HYBRID_FORCE with the force axis z, whose reference rt_controller
takes each cycle from the pose -> force skill model (x, y -> fz). The measured pressing force along
the path is compared with the model's reference map. docs/learning.md.

    run = grinding_run(model, payload, workdir)        # payload: workcell.trials.payload
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from workcell import lcmtypes, paths, scene
from workcell.cell import CMD, STATUS, CellError, LockstepCell, MotionError, pose_msg

from . import TrialError, cell_overrides
from .payload import Payload, controller_config

SCENE = "grinding_plate"
# The pad stays this far in from the plate's edges (m), as the demonstrator's does.
EDGE_MARGIN = 0.005
# The run is judged on single F/T samples, as a sensor on a real stiff part reads them; the force
# averaged over this (s) is reported beside (0.2 s is 4 mm of the path at GRINDING_SPEED, against
# press regions of 60 mm), the figure of the emulator whose rigid pad-plate contact was impulsive.
FORCE_WINDOW_S = 0.2
GRINDING_SPEED = 0.02        # m/s along the diagonal
# The hybrid admittance for grinding (m/(N s)): half the shipped 0.001, as the grinding runs were
# measured with (at 0.002, before the emulator's contacts were damped, the pad bounced on the plate).
GRINDING_FORCE_GAIN = 0.0005


@dataclasses.dataclass(frozen=True)
class Plate:
    """The grinding task's geometry in base_link, from the scene: the plate's top face, the pad's
    face along the TCP's z, and the plate's diagonal (through both press regions)."""
    top_z: float
    pad_face: float
    center: np.ndarray          # (2,) x y of the plate's centre
    diagonal_half: np.ndarray   # (2,) from the centre to one end of the diagonal the pad can follow

    @property
    def diagonal(self) -> tuple:
        """The diagonal's two ends (x y), EDGE_MARGIN in from the edges at the pad's rim."""
        return self.center - self.diagonal_half, self.center + self.diagonal_half


def plate(scene_name: str = SCENE) -> Plate:
    """The plate (body "plate", a box) and the pad (the payload's cylinder) of a grinding scene,
    read by workcell.scene through sim_bridge's own loader."""
    s = scene.load(scene_name)
    payload = s.raw.get("payload") or {}
    pad = payload.get("shape") or {}
    body = next((b for b in s.bodies if b.name == "plate"), None)
    if body is None or body.shape.kind != "box" or pad.get("kind") != "cylinder":
        raise TrialError(f"{paths.scene(scene_name)}: not a grinding task (no box 'plate', or the payload is no pad)")
    pose = s.in_base(body.pose)
    half = body.shape.half_extents
    top_z = float(pose[2, 3] + half[2])
    pad_face = float(payload["shape_pose"][2, 3] + pad["half_length"])
    # Along the plate's own diagonal, as far as the tighter side lets the pad's rim go.
    scale = float(np.min((half[:2] - pad["radius"] - EDGE_MARGIN) / half[:2]))
    return Plate(top_z, pad_face, pose[:2, 3].copy(), half[:2] * scale)


@dataclasses.dataclass
class GrindingRun:
    along: np.ndarray        # (n,) m along the diagonal
    xy: np.ndarray           # (n, 2) the TCP
    reference: np.ndarray    # (n,) the model's force at xy
    measured: np.ndarray     # (n,) the pressing force, one F/T reading each
    averaged: np.ndarray     # (n,) the same averaged over FORCE_WINDOW_S
    raw_samples: int         # F/T readings used
    expected_samples: int    # F/T readings the emulator published meanwhile
    safety: str              # "" or what stopped the robot

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(np.mean((self.measured - self.reference) ** 2)))

    @property
    def averaged_rms_error(self) -> float:
        return float(np.sqrt(np.mean((self.averaged - self.reference) ** 2)))

    @property
    def peak_sample(self) -> float:
        """The largest single reading, N."""
        return float(np.max(self.measured))

    @property
    def peak(self) -> float:
        return float(np.max(self.reference))

    @property
    def rms_error_ratio(self) -> float:
        return self.rms_error / self.peak


def _at(xy, z, R):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [*xy, z]
    return pose_msg(T)


def grinding_run(model, payload: Payload, workdir: Path, *, speed: float = GRINDING_SPEED,
                 fallback_force: float = 3.0, max_speed: float = 1.5, seed: int = 1) -> GrindingRun:
    """The pad along the plate's diagonal under the pose -> force skill (module docstring).
    max_speed paces the emulator so that this process receives every F/T reading."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    config = controller_config(payload.path, workdir / "controller.yaml", {"force_gain": GRINDING_FORCE_GAIN})
    task = plate(SCENE)
    start_xy, end_xy = task.diagonal
    hover = task.top_z + task.pad_face + 0.003
    overrides = cell_overrides(paths.scene(SCENE), config, seed, max_speed)
    try:
        with LockstepCell(overrides=overrides, workdir=workdir) as cell:
            controller = cell.controller
            controller.wait_ready()
            controller.publish_skill_model(model.to_message())
            R0 = controller.tcp()[:3, :3]
            ack = controller.command(CMD.MODE_CARTESIAN_PATH, speed_scale=0.5, path=[_at(start_xy, hover, R0)],
                                     path_time=[0.0])
            try:
                controller.run_to_done(ack)
            except MotionError as e:
                raise TrialError(f"the robot did not reach the plate: {e}") from None
            settle = 1.0
            duration = float(np.linalg.norm(end_xy - start_xy)) / speed
            statuses, wrenches = [], []
            # Subscribed only now: at 1 kHz, decoding every reading all the run would slow the cell.
            cell.node.subscribe("FT_WRENCH", lcmtypes.wrench_t, lambda w: wrenches.append((w.utime, w.force, w.torque)))
            ack = controller.command(CMD.MODE_HYBRID_FORCE, force_axes=[False, False, True, False, False, False],
                                     force_reference=[0.0, 0.0, fallback_force, 0.0, 0.0, 0.0],
                                     path=[_at(start_xy, hover, R0), _at(end_xy, hover, R0)],
                                     path_time=[settle, settle + duration])
            if not ack.taken:
                raise TrialError(f"rt_controller refused the hybrid command: {ack.rejection}")
            t0, safety = controller.utime, ""
            last = None
            while controller.utime - t0 < (settle + duration + 0.2) * 1e6:
                controller.wait(lambda: controller.status is not last, "CONTROLLER_STATUS during the run")
                last = controller.status
                statuses.append((last.utime, controller.tcp()))
                if last.state == STATUS.STATE_STOPPED or last.safety_limits & STATUS.LIMIT_WORKSPACE:
                    safety = last.safety_text or "controller stopped"
                    break
            wrenches = list(wrenches)
    except CellError as e:
        raise TrialError(f"grinding: {e}") from None
    return _grinding_result(model, payload, statuses, wrenches, t0, settle, start_xy, end_xy, safety)


def _grinding_result(model, payload, statuses, wrenches, t0, settle, start_xy, end_xy, safety) -> GrindingRun:
    """The pressing force along the path (each F/T reading with the pose of its status), averaged,
    beside the model's reference at the same place; from when the pad starts along the diagonal."""
    if len(statuses) < 10 or len(wrenches) < 100:
        raise TrialError(f"too little data: {len(statuses)} statuses, {len(wrenches)} F/T readings")
    s_utime = np.array([s[0] for s in statuses])
    w_utime = np.array([w[0] for w in wrenches])
    index = np.clip(np.searchsorted(s_utime, w_utime), 0, len(statuses) - 1)
    force = np.array([-payload.contact_wrench_tool(statuses[i][1][:3, :3], w[1], w[2])[2]
                      for i, w in zip(index, wrenches)])
    xy = np.array([statuses[i][1][:2, 3] for i in index])
    moving = w_utime >= t0 + settle * 1e6
    window = max(1, int(round(FORCE_WINDOW_S * 1e3)))
    smoothed = np.convolve(force, np.ones(window) / window, mode="same")
    keep = moving & (np.arange(len(force)) >= window) & (np.arange(len(force)) < len(force) - window)
    direction = (end_xy - start_xy) / np.linalg.norm(end_xy - start_xy)
    along = (xy[keep] - start_xy) @ direction
    reference = model.predict(xy[keep])[:, 0]
    expected = int((w_utime[-1] - w_utime[0]) / 1000) + 1
    return GrindingRun(along, xy[keep], reference, force[keep], smoothed[keep], len(wrenches), expected, safety)
