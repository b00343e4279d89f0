"""workcell.trials: the experiments run on the emulated cell through workcell.cell — insertion
and grinding with a learned skill (thesis 5.4), executed grasps (6.5), the planning loop (7.4) —
and the payload identification they start from. The libraries they use (workcell.learning,
.grasping, .planning) hold no transport. docs/learning.md, docs/grasping.md, docs/planning.md.

A trial that ran returns its result, failures included (each says why); TrialError is for a trial
that could not run (a missing build, a process that died, a file that cannot be used).
"""


class TrialError(RuntimeError):
    """A trial could not be set up or run; the message says which step and why."""


# The trials' cells: a tick waits at most this long for the controller (a loaded host must slow a
# lockstep run down, not let the emulator run on without its controller).
LOCKSTEP_TIMEOUT_MS = 500


def cell_overrides(scene_file, controller_config=None, seed=1, max_speed=None) -> dict:
    """The variables of launch/cell_lockstep.yaml for one trial's cell."""
    values = {"scene_file": scene_file, "seed": seed, "lockstep_timeout_ms": LOCKSTEP_TIMEOUT_MS}
    if controller_config is not None:
        values["controller_config"] = controller_config
    if max_speed:
        values["max_speed"] = f"{max_speed:g}"
    return values
