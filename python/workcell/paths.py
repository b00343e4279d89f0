"""One place for where things are: the checkout, the build folder, and the files the tools start
from (scenes, launch files, the controller's configuration, the built processes)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import workcell

ROOT = Path(workcell.__file__).resolve().parents[2]   # python/workcell/__init__.py -> the checkout
SCENES = ROOT / "sim_bridge" / "scenes"
LAUNCH_FILES = ROOT / "launch"
CONTROLLER_CONFIG = ROOT / "rt_controller" / "config" / "controller.yaml"


class NotBuiltError(RuntimeError):
    """A built file that is not there; the message says how to build it."""


def build_dir() -> Path:
    """$WORKCELL_BUILD_DIR, or build/ at the top of the checkout."""
    return Path(workcell.BUILD_DIR).resolve()


def scene(name: str) -> Path:
    """The emulator scene `name` (a file name without .yaml, or a path)."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml") or path.is_absolute():
        return path
    return SCENES / f"{name}.yaml"


def launch_file(name: str) -> Path:
    """The launch file `name` (a file name without .yaml, or a path)."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml") or path.is_absolute():
        return path
    return LAUNCH_FILES / f"{name}.yaml"


def binary_path(process: str, executable: Optional[str] = None) -> Path:
    """Where the build puts `executable` of a C++ process's folder (rt_controller, sim_bridge,
    perception_pcl; default: the process itself, e.g. binary_path("rt_controller", "ft_calibrate")),
    built or not: for a test's skip condition."""
    return build_dir() / process / (executable or process)


def binary(process: str, executable: Optional[str] = None) -> str:
    """binary_path(process, executable) to run; NotBuiltError says how to build it."""
    path = binary_path(process, executable)
    if not os.access(path, os.X_OK):
        raise NotBuiltError(f"{path} is not built: run tools/workcell build (or set WORKCELL_BUILD_DIR)")
    return str(path)
