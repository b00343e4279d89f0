"""The identified payload every force trial starts from: ft_calibrate (thesis 3.15-3.20) on a
scene's robot without its work, the payload file it writes, and the controller configuration
that uses it (so that the peg's or the pad's weight is not taken for a contact).

    payload = Payload.load(identify_payload("peg_hole", workdir))
    config = controller_config(payload.path, trial_dir / "controller.yaml", {"force_gain": 0.0005})
"""
from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import yaml

from workcell import config, paths, scene
from workcell.cell import CellError, LockstepCell
from workcell.files import write_atomically

from . import TrialError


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
            doc = config.load(path)
            return cls(Path(path), *(np.array(doc.numbers(k, 3)) for k in
                                     ("gravity_force", "com", "force_bias", "torque_bias")))
        except config.ConfigError as e:
            raise TrialError(f"not a payload file of ft_calibrate: {e}") from None

    def contact_wrench_tool(self, R_tool, force, torque, sensor_to_tcp: float = 0.15) -> np.ndarray:
        """What the environment exerts on the tool, at the TCP, in tool axes: (3.14) as
        rt_controller's external_wrench, moved from the sensor to the TCP (same axes)."""
        f_p = R_tool.T @ self.gravity_force
        f = np.asarray(force) - f_p - self.force_bias
        t = np.asarray(torque) - np.cross(self.com, f_p) - self.torque_bias
        return np.concatenate([f, t + np.cross([0.0, 0.0, -sensor_to_tcp], f)])


def controller_config(payload: Path, out: Path, overrides: dict | None = None) -> Path:
    """The shipped controller configuration with the payload file (and any `hybrid:` overrides)."""
    doc = yaml.safe_load(paths.CONTROLLER_CONFIG.read_text())
    doc["payload_file"] = str(payload)
    for key, value in (overrides or {}).items():
        doc.setdefault("hybrid", {})[key] = value
    write_atomically(out, yaml.safe_dump(doc, sort_keys=False))
    return out


def calibrate(cell: LockstepCell, out: Path, timeout_s: float = 600.0) -> str:
    """ft_calibrate through the cell's running controller (it moves the wrist and commands the
    controller itself); its report. TrialError with its output when it fails."""
    try:
        done = subprocess.run([paths.binary("rt_controller", "ft_calibrate"), "--output", str(out), "--lcm-url", cell.url, "--settle", "0.5",
                               "--average", "0.3"], capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise TrialError(f"ft_calibrate did not finish within {timeout_s:g} s") from None
    if done.returncode != 0:
        raise TrialError(f"ft_calibrate failed: {(done.stdout + done.stderr).strip()}")
    return done.stdout


def identify_payload(scene_name, workdir: Path) -> Path:
    """ft_calibrate on the scene's robot (its tool and payload, without the work): the payload file."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    variant = scene.Variant(scene_name).keep_objects(["table"])
    variant.name = variant.name + "_calibration"
    calibration_scene = variant.write(workdir / "calibration_scene.yaml")
    payload = workdir / "payload.yaml"
    try:
        with LockstepCell(overrides={"scene_file": calibration_scene}, workdir=workdir) as cell:
            cell.controller.wait_ready()
            cell.controller.wait_sim(0.7)
            calibrate(cell, payload)
    except CellError as e:
        raise TrialError(f"the payload's identification: {e}") from None
    return payload
