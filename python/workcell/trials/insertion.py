"""Insertion trials (thesis 5.2, 5.4, Table 5.2): the learned skill model inside rt_controller's
hybrid position/force loop (Fig. 5.6) on peg_hole.yaml, in the emulator.

    payload = Payload.load(identify_payload("peg_hole", workdir))       # workcell.trials.payload
    trial = insertion_trial(0, model.to_message(), InsertionStart.draw(rng), payload, workdir)

The robot starts where its own approach would leave the peg — over the hole, the tip 2 mm above
the entrance — with an offset of the tip from the hole's axis, a tilt, their directions and a yaw
drawn at random (a scene variant with the robot's initial joints by IK). The force axis is the
tool's z (pushing `push_force` into the work). COMPLIANCE says which other axes are
force-controlled at zero, as a soft wrist would leave them: "full" (the default) the forces along
and the moments about tool x and y, "attitude" the moments only, "none" nothing (the protocol of
the 0.5 mm hole). At the H7/h7 fit a peg held at a fixed attitude jams as deep as the play over its
tilt (0.03 mm over 0.3 deg: 6 mm) and nothing turns it, since the moments a stiff hold builds lie
outside what the demonstrator's soft hand ever felt; with its attitude free but its TCP held, a
peg started 0.2 mm off the axis pivots about the TCP into a tilt of that offset over 65 mm and
jams near the bottom. On the remaining axes the model's corrective twist moves the held pose
every cycle. A trial succeeds as the thesis's would: the peg's tip rests at the
bottom of the hole (within SUCCESS_DEPTH of it, within `axis_tolerance` of the axis, for SETTLED_S)
within the time limit, without a safety stop, and the peg never went into the hole block deeper
than `max_penetration` (its pose at every sample against the block through the emulator's own
exact contacts, workcell.scene.cylinder_hole_contacts); every failure says what happened. Without
a model the same trial is the baseline of the force-controlled push alone. The hole, its block and
the peg are the scene's (workcell.scene; peg_hole.yaml by default, any scene with a peg_hole entry,
one hole block and a peg). docs/learning.md, section 6.

The peg's pose at every sample is the robot's true TCP that sim_bridge publishes on SIM_TRUTH at
100 Hz (tool_pose: from the links' angles, the gears' sag included, which the status's motor-side
joints do not see). The trials run in the emulator only (a real cell has no SIM_TRUTH): a trial
that gets no such pose within TRUTH_WAIT_S of simulated time ends failed, naming SIM_TRUTH.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import shutil
import time
from pathlib import Path

import numpy as np

from workcell import lcmtypes, paths, scene
from workcell.cell import CMD, STATUS, CellError, LockstepCell, pose_matrix
from workcell.files import atomic_path

from . import TrialError, cell_overrides
from .payload import Payload, controller_config

SCENE = "peg_hole"
PEG_HOLE_JOINTS = [0.0, 0.4012, -0.6807, 0.0, -0.4889, 0.0]
# The tip within this of the bottom. The bottom is rigid to micrometres (the tool's contacts are
# springs of 5e6 N/m: 1 um at the 5 N push), so a peg that reached it reads 0-0.02 mm above it
# (its tip's centre lies r sin(tilt) above its lowest rim point: 13 um at the 0.06 deg a 0.030 mm
# fit allows 30 mm deep); 0.5 mm leaves room for the pose's error and nothing else (a peg that
# stopped 0.5 mm short is not at the bottom).
SUCCESS_DEPTH = 0.0005
AXIS_TOLERANCE = 0.0001     # m: the tip this close to the hole's axis (--axis-tolerance-mm) ...
MAX_PENETRATION = 0.00005   # m: ... and the peg never deeper in the block (--max-penetration-mm)
SETTLED_S = 0.2             # s: for this long
TRUTH_MAX_AGE_S = 0.1       # s (simulated): a SIM_TRUTH older than this is waited on (it comes at 100 Hz) ...
TRUTH_WAIT_S = 0.5          # s (simulated): ... for this long, then TrialError
# The robot's TCP upright over the work (tool z down, x along -x of base_link: peg_hole's start).
UPRIGHT = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


@dataclasses.dataclass(frozen=True, eq=False)
class PegTask:
    """The task's geometry in base_link, from the scene: the hole's axis, entrance and bottom, the
    peg (its radius, its tip along the TCP's z, the cylinder in the TCP frame), the hole block the
    peg must not go into (its frame in base_link and its shape), and the world's frame in base_link
    (SIM_TRUTH's poses are the world's)."""
    hole_axis: np.ndarray
    entrance_z: float
    bottom_z: float
    hole_radius: float
    peg_radius: float
    tip_offset: float
    scene_file: str = ""
    peg_half_length: float = 0.0
    peg_in_tool: np.ndarray | None = None      # 4x4: the peg's centre frame (axis z) in the TCP frame
    block_in_base: np.ndarray | None = None    # 4x4: the hole block's frame (entrance centre, z up)
    block: scene.Shape | None = None           # its shape, kind "hole"
    world_to_base: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))

    @property
    def depth(self) -> float:
        return self.entrance_z - self.bottom_z

    @property
    def clearance(self) -> float:
        """The diametral clearance (m): the hole's diameter minus the peg's."""
        return 2.0 * (self.hole_radius - self.peg_radius)


@functools.lru_cache(maxsize=None)
def _peg_task(file: str) -> PegTask:
    s = scene.load(file)
    if s.peg_hole is None or s.peg is None:
        raise TrialError(f"{file}: not a peg-hole task (no peg_hole, or the payload is no peg)")
    block = s.hole_block()
    hole = scene.PegHole(s.in_base(s.peg_hole.pose), s.peg_hole.diameter, s.peg_hole.depth)
    block_in_base = s.in_base(block.pose)
    # The task's hole is the block's bore: the same axis, entrance and size (what is judged is
    # what the peg meets).
    if (abs(block.shape.radius - hole.radius) > 1e-7 or abs(block.shape.depth - hole.depth) > 1e-7
            or np.linalg.norm(block_in_base[:3, 3] - hole.pose[:3, 3]) > 1e-7
            or block_in_base[:3, 2] @ hole.pose[:3, 2] < 1.0 - 1e-9):
        raise TrialError(f"{file}: the peg_hole entry (diameter {1e3 * hole.diameter:.3f} mm, depth "
                         f"{1e3 * hole.depth:.1f} mm) is not the bore of the hole block {block.name!r} "
                         f"(diameter {1e3 * block.shape.diameter:.3f} mm, depth {1e3 * block.shape.depth:.1f} mm) "
                         "at its entrance")
    return PegTask(hole.axis_xy, hole.entrance_z, hole.bottom_z, hole.radius, s.peg.radius,
                   float(s.peg.tip_in_tool[2]), scene_file=str(s.file), peg_half_length=0.5 * s.peg.length,
                   peg_in_tool=s.peg.pose_in_tool, block_in_base=block_in_base, block=block.shape,
                   world_to_base=np.linalg.inv(s.robot.base_pose))


def peg_task(scene_name=SCENE) -> PegTask:
    """The peg-hole task of a scene, a shipped scene's name or a file (workcell.scene reads it
    through sim_bridge's own loader); TrialError when it is no peg-hole task with one hole block."""
    try:
        return _peg_task(str(paths.scene(str(scene_name)).resolve()))
    except scene.SceneError as e:
        raise TrialError(str(e)) from None


# Which tool axes besides z are force-controlled at zero: (x and y forces, x and y moments).
COMPLIANCE = {"full": (True, True), "attitude": (False, True), "none": (False, False)}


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
    trace: np.ndarray | None = None   # (n, 5): t s, tip above the bottom mm, off the axis mm, tilt deg, penetration mm
    penetration_mm: float = 0.0   # the deepest the peg went into the hole block over the trial
    clearance_mm: float = math.nan  # the hole's diameter minus the peg's, from SIM_TRUTH (nan: none came)


def peg_state(T_tcp, task: PegTask | None = None) -> tuple[float, float, float]:
    """(tip above the bottom m, tip off the axis m, tilt rad) for a TCP pose (4x4)."""
    task = task or peg_task()
    R = T_tcp[:3, :3]
    tip = T_tcp[:3, 3] + task.tip_offset * R[:, 2]
    tilt = math.acos(max(-1.0, min(1.0, -R[2, 2])))
    return tip[2] - task.bottom_z, float(np.hypot(*(tip[:2] - task.hole_axis))), tilt


def peg_in_block(T_tcp, task: PegTask | None = None) -> np.ndarray:
    """The peg's centre frame (axis z) in the hole block's frame, for a TCP pose (4x4, base_link)."""
    task = task or peg_task()
    return np.linalg.inv(task.block_in_base) @ np.asarray(T_tcp, dtype=float) @ task.peg_in_tool


def block_penetration(T_tcp, task: PegTask | None = None) -> tuple[float, str]:
    """How deep the peg at the TCP pose `T_tcp` (4x4, base_link) is inside the hole block (m, 0
    when it is not) and where: the most negative distance among the emulator's exact contacts of
    the peg with the block (workcell.scene.cylinder_hole_contacts), as a positive number."""
    task = task or peg_task()
    contacts = scene.cylinder_hole_contacts(task.peg_radius, task.peg_half_length, peg_in_block(T_tcp, task),
                                            task.block, reach=0.0)
    if not contacts:
        return 0.0, ""
    deepest = min(contacts, key=lambda c: c["distance"])
    if deepest["distance"] >= 0.0:
        return 0.0, ""
    return -float(deepest["distance"]), _where(deepest, task)


def _where(contact, task: PegTask) -> str:
    """Which part of the block a contact of the peg is on (the block's frame: entrance at z = 0)."""
    feature, normal, z = contact["feature"], np.asarray(contact["normal"]), float(contact["point"][2])
    if feature in (2, 3):
        return "the entrance edge"
    if feature == 4:
        return "the block's outer edge"
    if abs(normal[2]) < 0.5:
        return "the bore's wall" if math.hypot(*contact["point"][:2]) < task.block.outer_radius - 1e-4 \
            else "the block's side"
    if z < -0.5 * task.block.depth:
        return "the bottom"
    if abs(normal[2]) < 0.9:
        return "the chamfer"
    return "the entrance face"


class _TrueTool:
    """SIM_TRUTH on the cell's bus: the task's clearance and the robot's true TCP (tool_pose, in
    base_link) with its time (utime, us of simulated time; -1 before the first)."""

    def __init__(self, node, task: PegTask):
        self.task, self.clearance, self.tcp, self.utime = task, math.nan, None, -1
        node.subscribe("SIM_TRUTH", lcmtypes.sim_truth_t, self._on_truth)

    def _on_truth(self, msg):
        if msg.has_peg_hole and msg.peg_diameter > 0:
            self.clearance = msg.hole_diameter - msg.peg_diameter
        if msg.has_robot and msg.frame == "world":
            self.tcp, self.utime = self.task.world_to_base @ pose_matrix(msg.tool_pose), msg.utime

    def tcp_at(self, controller, max_age: float = TRUTH_MAX_AGE_S, wait: float = TRUTH_WAIT_S) -> np.ndarray:
        """The true TCP (4x4, base_link) at the controller's (simulated) time: the latest SIM_TRUTH's,
        waited for as long as none came or it is more than `max_age` s older than the controller's
        latest status, up to `wait` s of simulated time; TrialError naming SIM_TRUTH when none comes."""
        def fresh():
            return self.tcp is not None and controller.utime - self.utime <= round(max_age * 1e6)

        if not fresh():
            end = controller.utime + round(wait * 1e6)
            controller.wait(lambda: fresh() or controller.utime >= end,
                            "the robot's true tool pose on SIM_TRUTH (is sim_bridge running?)")
            if not fresh():
                latest = ("none came" if self.tcp is None else
                          f"the latest is {1e-6 * (controller.utime - self.utime):.3f} s old")
                raise TrialError(f"no SIM_TRUTH with the robot's tool pose (has_robot) within {wait:g} s of "
                                 f"simulated time ({latest}): the insertion trials judge the peg on the "
                                 "emulator's true pose")
        return self.tcp


def joints_for(T: np.ndarray, seed_joints) -> np.ndarray:
    """The initial joints that leave the peg at T once the arm has settled: the IK solution, wound
    on by the gears' deflection under the arm's weight (g(q) / K_J, eq. 2.2 at rest), which would
    otherwise sag the tip by 0.4 mm and tilt the peg by 0.06 degrees, as much as the H7/h7 fit lets
    a peg lean at full depth."""
    robot = _robot()
    q = robot.ik_nearest(T, np.asarray(seed_joints, float))
    if q is None:
        raise TrialError("the trial's start pose is out of the robot's reach")
    q = np.asarray(q)
    return q + np.asarray(robot.gravity_torque(q)) / np.asarray(robot.model.joint_stiffness)


def insertion_trial(index: int, model_message, start: InsertionStart, payload: Payload, workdir: Path, *,
                    push_force: float = 5.0, time_limit: float = 12.0, seed: int = 1, overrides: dict | None = None,
                    keep: bool = False, scene_name=SCENE, axis_tolerance: float = AXIS_TOLERANCE,
                    max_penetration: float = MAX_PENETRATION, compliance: str = "full") -> InsertionRun:
    """One reproduction of the insertion (module docstring) in the scene `scene_name` (a shipped
    scene's name or a file); never raises for what the trial did. model_message: the skill_model_t
    to publish, or None for the push alone. axis_tolerance, max_penetration: m."""
    began = time.monotonic()
    trial_dir = Path(workdir) / f"trial-{index:03d}"
    trial_dir.mkdir(parents=True, exist_ok=True)
    trace = []
    deepest = [0.0, "", 0.0]      # m, where, when (s since the hybrid command)
    truth = None

    def result(success, reason, t=0.0, state=(math.nan, math.nan, math.nan)):
        return InsertionRun(index, start, success, reason, t, time.monotonic() - began, 1e3 * state[0],
                            1e3 * state[1], math.degrees(state[2]), np.array(trace) if trace else None,
                            1e3 * deepest[0], 1e3 * truth.clearance if truth is not None else math.nan)
    try:
        task = peg_task(scene_name)
        joints = joints_for(start.tcp(task), PEG_HOLE_JOINTS)
        scene_file = scene.Variant(task.scene_file).set_initial_joints(joints).write(trial_dir / "scene.yaml")
        config = controller_config(payload.path, trial_dir / "controller.yaml", overrides)
        with LockstepCell(overrides=cell_overrides(scene_file, config, seed), workdir=trial_dir) as cell:
            truth = _TrueTool(cell.node, task)
            controller = cell.controller

            def tcp_now():
                """The peg's pose: the robot's true TCP from SIM_TRUTH (waited for when stale)."""
                return truth.tcp_at(controller)

            controller.wait_ready()
            controller.wait_sim(0.3)
            if model_message is not None:
                controller.publish_skill_model(model_message)
            across, turn = COMPLIANCE[compliance]
            ack = controller.command(CMD.MODE_HYBRID_FORCE, force_axes=[across, across, True, turn, turn, False],
                                     force_reference=[0.0, 0.0, push_force, 0.0, 0.0, 0.0])
            if not ack.taken:
                raise CellError(f"rt_controller refused the command: {ack.rejection}")
            t0 = controller.sim_time
            settled_since = None
            state = peg_state(tcp_now(), task)
            robot = _robot()
            start_reference = robot.frame_pose(controller.joint_reference(), "tcp")
            while controller.sim_time - t0 < time_limit:
                controller.wait_sim(0.01)
                T = tcp_now()
                s, now = controller.status, controller.sim_time
                state = peg_state(T, task)
                depth, where = block_penetration(T, task)
                if depth > deepest[0]:
                    deepest[:] = [depth, where, now - t0]
                trace.append((now - t0, 1e3 * state[0], 1e3 * state[1], math.degrees(state[2]), 1e3 * depth))
                if s.state == STATUS.STATE_STOPPED or s.safety_limits & STATUS.LIMIT_WORKSPACE:
                    outcome = result(False, f"safety stop: {s.safety_text or 'controller stopped'}", now - t0, state)
                    break
                if depth > max_penetration:
                    outcome = result(False, explain_penetration(depth, where, now - t0, max_penetration, state, task),
                                     now - t0, state)
                    break
                inside = state[0] < SUCCESS_DEPTH and state[1] < axis_tolerance
                settled_since = (settled_since if settled_since is not None else now) if inside else None
                if settled_since is not None and now - settled_since >= SETTLED_S:
                    outcome = result(True, "at the bottom", now - t0, state)
                    break
            else:
                moved = robot.frame_pose(controller.joint_reference(), "tcp")
                shift = moved[:3, 3] - start_reference[:3, 3]
                sideways = float(np.linalg.norm(shift - (shift @ moved[:3, 2]) * moved[:3, 2]))
                outcome = result(False, explain_failure(state, start.tilt, sideways, task, axis_tolerance),
                                 time_limit, state)
    except (CellError, TrialError, scene.SceneError) as e:
        outcome = result(False, f"cell: {e}")
    if outcome.success and not keep:
        shutil.rmtree(trial_dir, ignore_errors=True)   # a failure's scene, configuration and process output stay
    elif outcome.trace is not None:
        with atomic_path(trial_dir / "trace.csv") as tmp:
            np.savetxt(tmp, outcome.trace, delimiter=",", fmt="%.6g",
                       header="t_s,tip_above_bottom_mm,tip_off_axis_mm,tilt_deg,penetration_mm")
    return outcome


def _robot():
    from workcell import _core
    return _core.Robot()


def _where_the_tip_is(state) -> str:
    depth, axis, tilt = state
    return (f"tip {1e3 * depth:.2f} mm above the bottom, {1e3 * axis:.3f} mm off the axis, "
            f"tilted {math.degrees(tilt):.2f} deg")


def explain_penetration(depth: float, where: str, t: float, limit: float, state, task: PegTask | None = None) -> str:
    """Why a trial whose peg went into the hole block failed."""
    task = task or peg_task()
    into = task.depth - state[0]
    return (f"wall penetration: the peg went {1e3 * depth:.3f} mm into {where or 'the block'} at {t:.2f} s, "
            f"{1e3 * into:.1f} mm deep in the hole (limit {1e3 * limit:.3f} mm; {_where_the_tip_is(state)})")


def explain_failure(state, start_tilt: float, sideways: float = 0.0, task: PegTask | None = None,
                    axis_tolerance: float = AXIS_TOLERANCE) -> str:
    """Why a trial that ran out of time failed, from where the peg ended and how far the reference
    moved across the tool axis (the force-controlled axes' admittance and the skill model's
    correction move it; the hold alone does not)."""
    task = task or peg_task()
    depth, axis, tilt = state
    into = task.depth - depth
    if into < 0.0005:
        what = "the peg never entered the hole: it rests on the entrance face"
    elif depth < SUCCESS_DEPTH:
        what = f"the peg reached the bottom {1e3 * axis:.3f} mm off the axis (tolerance {1e3 * axis_tolerance:.3f} mm)"
    else:
        what = f"the peg jammed {1e3 * into:.1f} mm deep"
    if tilt > start_tilt + math.radians(3.0):
        what += f"; the correction tilted it from {math.degrees(start_tilt):.1f} deg"
    if sideways > 0.001:
        what += f"; the compliance and correction moved the reference {1e3 * sideways:.1f} mm sideways"
    return f"time limit: {what} ({_where_the_tip_is(state)})"
