"""workcell: the Python side of the teachable robot cell.

The package joins two folders: this source folder, and the build folder's python/workcell, where
CMake puts what it generates — the robot model core `workcell._core` (pybind11) and the LCM
message types (`workcell.lcmtypes`, see docs/channels.md). The build folder is $WORKCELL_BUILD_DIR,
or build/ at the top of the checkout.
"""
import os as _os

_ROOT = _os.path.dirname(_os.path.dirname(_os.path.dirname(_os.path.abspath(__file__))))
BUILD_DIR = _os.environ.get("WORKCELL_BUILD_DIR") or _os.path.join(_ROOT, "build")
MODEL_DIR = _os.environ.get("WORKCELL_MODEL_DIR") or _os.path.join(_ROOT, "model")

_generated = _os.path.join(BUILD_DIR, "python", "workcell")
if _os.path.isdir(_generated) and _generated not in __path__:
    __path__.append(_generated)

# Bind every generated message class onto the package (workcell.dsa_status_t, ...): lcm-gen's
# code for nested types needs it. Absent before the first build, when only the sources exist.
if _os.path.exists(_os.path.join(_generated, "lcmtypes.py")):
    from . import lcmtypes  # noqa: E402,F401
