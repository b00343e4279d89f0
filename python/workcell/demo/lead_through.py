"""The demo's lead_through part (thesis chapter 4): lead-through with the collision filter on the
Table 4.1 scenario I (sim_bridge scene `cylinders_scenario_1`: a 70 mm bar low across the front of
the robot, published on OBSTACLES as known geometry).

One place for the lead-through demo: a scripted operator pushes the handle 5 N down onto the bar
and pulls back, three times, each a fresh cell — the relaxed filter (4.11), the equality filter
(4.9), no filter — with the identified payload. What each run shows and how the clearance is
measured without the filter: docs/demo.md, "lead_through".
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import yaml

from workcell.demo.part import Row
from workcell.demo.scenario import TOOL_MASS_KG
from workcell.files import write_atomically

SCENE = "cylinders_scenario_1"
PUSH_FORCE = (0.0, 0.0, -5.0)   # N at the handle: down onto the bar (the test's scenario I)
PUSH_S, TURN_S, PULL_S = 1.5, 0.5, 0.4  # the push; the lead velocity turning round; the pull measured
SPEED_TOLERANCE = 0.05          # the designed admittance within 5 % (docs/rt_controller.md)
FULL_SPEED_AFTER_S = 0.3        # s: the lead velocity at full speed (0.21 m/s at 1 m/s^2 takes 0.21 s)
NEAR_BAR = 0.02                 # m: the free push measured while the arm is farther from the bar
VARIANTS = {  # name: (collision_filter.enabled, .relaxed)
    "relaxed": (True, True),
    "equality": (True, False),
    "disabled": (False, True),
}


def designed_speed(config: dict, force) -> float:
    """The lead-through speed (m/s) the compliance (3.13) gives a steady push `force` (N): the
    linear damping gain times the force beyond the deadband."""
    lt = config["lead_through"]
    beyond = max(0.0, float(np.linalg.norm(force)) - lt["force_deadband"])
    return lt["linear_damping"] * beyond


def lead_config(base: dict, payload: Path, enabled: bool, relaxed: bool) -> dict:
    """The controller configuration `base` with the payload file and the collision filter set."""
    doc = yaml.safe_load(yaml.safe_dump(base))  # a deep copy
    doc["payload_file"] = str(payload)
    doc.setdefault("collision_filter", {}).update(enabled=enabled, relaxed=relaxed)
    return doc


def integral_of(utime_us, values) -> float:
    """The time integral (trapezoids) of values sampled at utime_us (microseconds)."""
    t = np.asarray(utime_us, float) * 1e-6
    v = np.asarray(values, float)
    return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t))) if len(t) > 1 else 0.0


def mean_speed_along(utime_us, positions, direction) -> float:
    """The mean speed (m/s) of a point along `direction` between the first and last sample."""
    p = np.asarray(positions, float)
    t = np.asarray(utime_us, float) * 1e-6
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    return float((p[-1] - p[0]) @ u / (t[-1] - t[0]))


def core_obstacles(msg) -> list:
    """The OBSTACLES list as the planner reads it (workcell.planning.node: a cylinder as its
    enclosing capsule, spheres, boxes and planes as they are), as core obstacles; RequestError
    naming the entry for a malformed one."""
    from workcell.planning.node import obstacles_from_message as read
    return [named.obstacle for named in read(msg, BAD_REQUEST=None)]


def min_clearance(robot, joints, obstacles) -> float:
    """The smallest distance (m) between the robot's capsules and the obstacles over the joint rows."""
    return min(r.distance for q in joints for r in robot.distances(np.asarray(q, float), obstacles))


# ---- one lead-through run --------------------------------------------------------------------------

class Run:
    """What one run recorded: the statuses of the push and of the pull, the obstacles seen."""

    def __init__(self):
        self.push, self.pull, self.obstacles, self.error = [], [], None, None


def lead_through_run(config: dict, workdir: Path) -> Run:
    """One cell (the scene, rt_controller with `config`), the operator's push and pull; never
    raises for what the cell did (a process that died is Run.error)."""
    from workcell import lcmtypes, paths
    from workcell.cell import CMD, CellError, LockstepCell
    from workcell.trials import cell_overrides

    workdir.mkdir(parents=True, exist_ok=True)
    config_file = workdir / "controller.yaml"
    write_atomically(config_file, yaml.safe_dump(config, sort_keys=False))
    run = Run()
    try:
        # Paced at real time: the operator's packets then take effect within a tick or two of
        # being sent; unpaced, the emulator runs tens of ticks ahead meanwhile (the test's reason).
        with LockstepCell(overrides=cell_overrides(paths.scene(SCENE), config_file, max_speed=1),
                          workdir=workdir) as cell:
            controller = cell.controller
            cell.node.subscribe("OBSTACLES", lcmtypes.obstacle_list_t, lambda m: setattr(run, "obstacles", m))
            controller.wait_ready()
            controller.wait_sim(0.7)
            ack = controller.command(CMD.MODE_LEAD_THROUGH)
            if not ack.taken:
                raise CellError(f"rt_controller refused lead-through: {ack.rejection}")
            controller.wait_sim(0.5)
            for force, seconds, keep, settle in ((PUSH_FORCE, PUSH_S, run.push, 0.0),
                                                 (tuple(-f for f in PUSH_FORCE), PULL_S, run.pull, TURN_S)):
                cell.operator.push(force)
                controller.wait_sim(settle)
                controller.statuses, controller.recording = keep, True
                controller.wait_sim(seconds)
                controller.recording = False
    except CellError as e:
        run.error = str(e)
    return run


# ---- the part --------------------------------------------------------------------------------------

def payload_file(ctx, workdir: Path) -> tuple[Path, str]:
    """The identified payload: the cell part's RUN_DIR/payload.yaml, else ft_calibrate now."""
    from workcell.trials.payload import identify_payload
    shared = Path(ctx.run_dir) / "payload.yaml"
    if shared.is_file():
        return shared, "cell part's"
    return identify_payload(SCENE, workdir / "payload"), "ft_calibrate here"


def run(ctx) -> list[Row]:
    from workcell import _core, paths
    from workcell.trials import TrialError

    workdir = Path(ctx.run_dir) / "lead_through"
    workdir.mkdir(parents=True, exist_ok=True)
    rows = []
    try:
        payload, source = payload_file(ctx, workdir)
        mass = float(yaml.safe_load(payload.read_text())["mass"])
    except (TrialError, OSError, KeyError, TypeError, ValueError) as e:
        return [("payload: identified (ft_calibrate)", str(e)[:40], "a payload file", False)]
    rows.append((f"payload ({source}): mass (kg)", f"{mass:.3f}", f"{TOOL_MASS_KG} +- 2 %",
                 abs(mass - TOOL_MASS_KG) < 0.02 * TOOL_MASS_KG))
    base = yaml.safe_load(paths.CONTROLLER_CONFIG.read_text())
    runs = {}
    for name, (enabled, relaxed) in VARIANTS.items():
        began = time.monotonic()
        runs[name] = lead_through_run(lead_config(base, payload, enabled, relaxed), workdir / name)
        r = runs[name]
        print(f"lead_through: {name}: {len(r.push)} + {len(r.pull)} statuses in {time.monotonic() - began:.1f} s"
              f"{'; ' + r.error if r.error else ''}", flush=True)
        if r.error or not r.push or not r.pull:
            rows.append((f"lead-through cell ({name}): ran", (r.error or "no statuses")[:40], "ran", False))
            return rows
    return rows + figures(runs, base, _core.Robot())


def figures(runs: dict, base: dict, robot) -> list[Row]:
    """The rows from the three runs (module docstring)."""
    from workcell import lcmtypes
    STOPPED = lcmtypes.controller_status_t.STATE_STOPPED
    rows = []
    relaxed, equality, disabled = runs["relaxed"], runs["equality"], runs["disabled"]
    down = np.array(PUSH_FORCE) / np.linalg.norm(PUSH_FORCE)
    tcp = lambda statuses: [s.tcp_pose.position for s in statuses]
    utime = lambda statuses: [s.utime for s in statuses]

    # The operator leads: without the filter the push moves the TCP at the designed admittance
    # (3.13), from when the lead velocity is at full speed (1 m/s^2 ramp) until the bar is near.
    from workcell.planning.node import RequestError
    try:
        obstacles = core_obstacles(disabled.obstacles) if disabled.obstacles is not None else []
    except RequestError as e:
        return rows + [("filter disabled: OBSTACLES read", e.message[:40], "the bar", False)]
    want = designed_speed(base, PUSH_FORCE)
    if obstacles:
        t0 = disabled.push[0].utime
        free = [s for s in disabled.push if s.utime - t0 >= FULL_SPEED_AFTER_S * 1e6
                and min_clearance(robot, [s.joint_position], obstacles) > NEAR_BAR]
        speed = mean_speed_along(utime(free), tcp(free), down) if len(free) > 1 else math.nan
        rows.append(("operator push 5 N, no filter: TCP speed (m/s)", f"{speed:.3f}", f"{want:.2f} +- 5 %",
                     abs(speed - want) < SPEED_TOLERANCE * want))
    # Pulled away, the filter leaves the operator alone: the designed admittance, undisturbed.
    speed = mean_speed_along(utime(relaxed.pull), tcp(relaxed.pull), -down)
    rows.append(("pull away: TCP speed (m/s)", f"{speed:.3f}", f"{want:.2f} +- 5 %",
                 abs(speed - want) < SPEED_TOLERANCE * want))
    acted_pull = sum(s.filter_active for s in relaxed.pull)
    rows.append(("pull away: filter acted (4.4, condition 2)", f"{acted_pull}/{len(relaxed.pull)} statuses",
                 "0 (not resisted)", acted_pull == 0))

    clearance = min(s.clearance for s in relaxed.push)
    rows.append(("relaxed (4.11): min clearance, controller (m)", f"{clearance:.3f}", "> 0 (no contact)",
                 clearance > 0))
    acted = sum(s.filter_active for s in relaxed.push)
    rows.append(("relaxed (4.11): filter acted on the push", f"{acted}/{len(relaxed.push)} statuses", "> 0", acted > 0))
    stopped = [name for name, r in runs.items() if any(s.state == STOPPED for s in r.push + r.pull)]
    clearance_eq = min(s.clearance for s in equality.push)
    rows.append(("equality (4.9): min clearance, controller (m)", f"{clearance_eq:.3f}", "> 0 (no contact)",
                 clearance_eq > 0))
    resisted = {name: integral_of(utime(r.push), [s.velocity_difference for s in r.push])
                for name, r in (("relaxed", relaxed), ("equality", equality))}
    rows.append(("operator's velocity taken, int |dV| dt (m)",
                 f"{resisted['relaxed']:.3f} (4.11) vs {resisted['equality']:.3f}", "(4.11) < (4.9)",
                 resisted["relaxed"] < resisted["equality"]))
    rows.append(("controller: no safety stop in any run", ", ".join(stopped) or "none", "none", not stopped))

    if not obstacles:
        rows.append(("filter disabled: OBSTACLES received", "none", "the bar", False))
        return rows
    # The same geometry computed here for the filtered run too: the two clearances side by side.
    ours = min_clearance(robot, [s.joint_position for s in relaxed.push], obstacles)
    off = min_clearance(robot, [s.joint_position for s in disabled.push], obstacles)
    rows.append(("filter disabled: min clearance, model (m)", f"{off:.3f} (filtered {ours:.3f})",
                 "<= 0 (hits the bar)", off <= 0.0))
    return rows
