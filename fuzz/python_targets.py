"""The atheris (libFuzzer for Python) targets of the Python readers: `tools/workcell fuzz` runs them.

    python fuzz/python_targets.py --list          # NAME<TAB>seed kind, one line each
    python fuzz/python_targets.py NAME [libFuzzer flags] [corpus folders]

Each target hands the fuzz input to one reader, as its callers do (a file's whole content through a
temporary file, or a packet). A reader may refuse the input only with its documented error, listed
beside it in TARGETS; any other exception escapes the target, and atheris reports it as a crash
with the traceback and the input. Warnings the readers give for damaged input (a cut log) are
expected and silenced. The workcell package is imported uninstrumented, then the modules under
test are instrumented (atheris.instrument_func on their functions is what coverage needs).
"""
from __future__ import annotations

import atexit
import os
import sys
import tempfile
import warnings

# The generated message types come from $WORKCELL_BUILD_DIR (the main build): set by the caller.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "python"))

_PATH = None  # one temporary file per process, rewritten per input


def _as_file(data: bytes) -> str:
    with open(_PATH, "wb") as f:
        f.write(data)
    return _PATH


def lcm_log(data):
    from workcell import logfile
    path = _as_file(data)
    try:
        summary = logfile.summarize(path)
        for channel in list(summary.channels)[:3]:
            logfile.read_channel(path, channel)
        with logfile.EventReader(path) as reader:
            for _ in reader.events(resync=False):
                pass
    except logfile.LogError:
        pass


def py_decode(data):
    from workcell import lcmtypes
    try:
        msg = lcmtypes.decode(data)
    except ValueError:
        return
    again = lcmtypes.decode(msg.encode())
    if again.encode() != msg.encode():
        raise AssertionError("a decoded %s does not re-encode to the same bytes" % type(msg).__name__)


def skill_model_file(data):
    from workcell.learning.skill_model import SkillModel, SkillModelError
    try:
        SkillModel.load(_as_file(data))
    except SkillModelError:
        pass


def skill_model_message(data):
    from workcell.learning.skill_model import SkillModel, SkillModelError
    try:
        SkillModel.decode(data)
    except SkillModelError:
        pass


def launch(data):
    from workcell.launch.spec import LaunchFileError, load_launch
    try:
        load_launch(_as_file(data))
    except LaunchFileError:
        pass


def config_yaml(data):
    from workcell import config
    try:
        config.parse(data.decode("utf-8"), "fuzz.yaml")
    except UnicodeDecodeError:
        pass  # config.load reads text: a file that is not UTF-8 never reaches parse
    except config.ConfigError:
        pass


def scene(data):
    from workcell import config
    from workcell import scene as scene_module
    try:
        scene_module.load(_as_file(data))
    except (scene_module.SceneError, config.ConfigError):
        pass


def scenario(data):
    from workcell.planning import problem
    try:
        problem.load_scenario(_as_file(data), _robot())
    except problem.ScenarioError:
        pass


def frame_list(data):
    from workcell import frames, lcmtypes
    try:
        msg = lcmtypes.decode(data, lcmtypes.frame_list_t)
    except ValueError:
        return
    try:
        frames.FrameTree.from_message(msg)
    except frames.FrameError:
        pass


_ROBOT = []


def _robot():
    if not _ROBOT:
        from workcell import _core
        _ROBOT.append(_core.Robot())
    return _ROBOT[0]


# name: (function, seed kind, the modules whose code is instrumented for coverage)
TARGETS = {
    "py_lcm_log": (lcm_log, "file:lcm_log", ["workcell.logfile"]),
    "py_decode": (py_decode, "message:all", ["workcell.lcmtypes"]),
    "py_skill_model_file": (skill_model_file, "file:skill_model_file", ["workcell.learning.skill_model", "workcell.config"]),
    "py_skill_model_message": (skill_model_message, "message:skill_model_t", ["workcell.learning.skill_model"]),
    "py_launch": (launch, "file:launch", ["workcell.launch.spec", "workcell.config"]),
    "py_config": (config_yaml, "file:config_yaml", ["workcell.config"]),
    "py_scene": (scene, "file:scene", ["workcell.scene", "workcell.config"]),
    "py_scenario": (scenario, "file:scenario", ["workcell.planning.problem", "workcell.config"]),
    "py_frame_list": (frame_list, "message:frame_list_t", ["workcell.frames"]),
}


def _instrument(module_names):
    import importlib
    import inspect

    import atheris
    for name in module_names:
        module = importlib.import_module(name)
        for _, obj in inspect.getmembers(module):
            if inspect.isfunction(obj) and obj.__module__ == name:
                setattr(module, obj.__name__, atheris.instrument_func(obj))
            elif inspect.isclass(obj) and obj.__module__ == name:
                for attr, member in list(vars(obj).items()):
                    if inspect.isfunction(member):
                        setattr(obj, attr, atheris.instrument_func(member))
                    elif isinstance(member, (classmethod, staticmethod)) and inspect.isfunction(member.__func__):
                        setattr(obj, attr, type(member)(atheris.instrument_func(member.__func__)))


def main(argv):
    global _PATH
    if len(argv) > 1 and argv[1] == "--list":
        for name, (_, seeds, _) in TARGETS.items():
            print(f"{name}\t{seeds}")
        return 0
    if len(argv) < 2 or argv[1] not in TARGETS:
        sys.exit(f"usage: {argv[0]} --list | NAME [libFuzzer flags] [corpus...]; NAME one of {', '.join(TARGETS)}")
    import atheris
    function, _, modules = TARGETS[argv[1]]
    _instrument(modules)
    fd, _PATH = tempfile.mkstemp(prefix="workcell-fuzz-", suffix=".yaml")
    os.close(fd)
    atexit.register(os.unlink, _PATH)  # atheris.Fuzz() ends the process itself
    warnings.simplefilter("ignore")
    atheris.Setup([argv[0]] + argv[2:], function)
    atheris.Fuzz()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
