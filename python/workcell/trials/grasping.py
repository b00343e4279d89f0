"""Executed grasps in the emulator (thesis 6.5, Table 6.2).

One place for a grasp trial: per test object the whole chain of Fig. 6.4 on the bus — the object
on the table in a scene of its own, perception_pcl's cloud (against the background snapshot of
`take_background`), classify, transfer, rate and orient the grasp, approach, close, lift
LIFT_HEIGHT and hold through rt_controller, and the verdict from the object's true pose on
SIM_TRUTH (Table 6.2's "lifted up at least 10 cm without slipping"). Every failure says which step
failed and why. The steps, their figures and the measured run: docs/grasping.md, section 9.

    background = take_background(workdir)
    result = grasp_trial(placed_object, library, background, workdir / "trial-000")   # + result.json there

`tools/workcell grasp run` (workcell.cli.grasp) runs the test set and prints the table.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workcell import lcmtypes, paths, scene
from workcell.cell import CMD, GRIPPER, CellError, LockstepCell, MotionError, controller_command, pose_matrix, pose_msg
from workcell.grasping import objects
from workcell.grasping.classify import classify
from workcell.grasping.orientation import APPROACH_DISTANCE, approach_opening, choose_grasp
from workcell.grasping.quality import grasp_quality
from workcell.grasping.templates import TOOL_OFFSET, tcp_pose
from workcell.grasping.transfer import transfer_grasps
from workcell.launch import Launch, LaunchError, LaunchFileError, load_launch
from workcell.bus import private_url
from workcell.files import atomic_path, write_atomically

from . import TrialError

EMPTY_SCENE = "grasping_table_empty"
CAMERA = "STEREO"
CAMERA_RATE_HZ = 5.0        # enough for the one cloud a trial uses; each frame costs the emulator
HOME_JOINTS = np.array([0.0, 0.0, 0.0, 0.0, -math.pi / 2, 0.0])
PRE_GRASP_EXTRA = 0.03      # m, the pre-grasp stands this much further back than the approach check
LIFT_HEIGHT = 0.10          # m (section 6.5: lifted 10 cm)
LIFT_TOLERANCE = 0.02       # m
SLIP_LIMIT = 0.005          # m, the grasped point's drift in the TCP frame during lift and hold
HOLD_TIME = 1.0             # s
GRASP_FORCE = 20.0          # N, within the LEHF20K2's 11..28 N
FINGER_SPEED = 0.02         # m/s
OBJECT_FRICTION = 0.8       # rubber-padded fingers on plastic (Bullet multiplies the two coefficients)
# kg/m^3 of what each category is made of (CHOSEN: ceramic cup, steel tools, a PVC adapter with its
# copper cable, solid ABS toys); masses are clipped to MASS_RANGE. Realistic masses matter in the
# emulator too: a 20 g object squeezed with 20 N jitters in the pads and is thrown out.
DENSITY = {"cup": 2300.0, "pliers": 7850.0, "wrench": 7850.0, "adapter": 1600.0, "manipulator": 1050.0,
           "humanoid": 1050.0}
DEFAULT_DENSITY = 1000.0
MASS_RANGE = (0.02, 0.4)    # kg
SETTLE_TIME = 0.5           # s of simulated time for the object to settle before the first cloud
TEMPLATE_POSE = objects.table_pose(0.0, [0.52, 0.0, 0.0])  # where a source object is taught
# The source object is shown at these headings (each a view of its template): a cable adapter
# taught at one heading was taken for a wrench at others (docs/grasping.md, section 9).
TEMPLATE_HEADINGS_DEG = (0, 90, 180, 270)


@dataclass
class GraspResult:
    name: str
    category: str
    success: bool
    reason: str
    predicted: str = ""
    grasp: str = ""                 # the template grasp executed
    quality: float = math.nan       # its isotropy index (6.20)
    cpd_ms: float = math.nan        # mean time of one CPD registration (a template's view)
    points: int = 0                 # points of the perceived object cloud
    lift: float = math.nan          # m, the object's height gain
    slip: float = math.nan          # m, the drift of its grasped point in the TCP frame
    turn: float = math.nan          # rad, how far it turned in the gripper
    sim_time: float = 0.0           # s of simulated time the trial took
    details: dict = field(default_factory=dict)

    def record(self):
        out = {k: getattr(self, k) for k in ("name", "category", "success", "reason", "predicted", "grasp", "points",
                                               "sim_time")}
        for k in ("quality", "cpd_ms", "lift", "slip", "turn"):
            v = getattr(self, k)
            out[k] = None if not math.isfinite(v) else float(v)
        return out


# ---- scenes ---------------------------------------------------------------------------------------

def object_mass(model):
    """The category's DENSITY times the volume of the object's parts (overlaps counted twice),
    clipped to MASS_RANGE."""
    return float(np.clip(DENSITY.get(model.category, DEFAULT_DENSITY) * model.volume(), *MASS_RANGE))


def empty_scene(out: Path, camera=CAMERA) -> Path:
    """The empty workspace with only `camera`, at the trials' camera rate."""
    variant = scene.Variant(EMPTY_SCENE).keep_cameras([camera], CAMERA_RATE_HZ)
    variant.name = "grasp_trial_empty"
    return variant.write(out)


def trial_scene(placed: objects.PlacedObject, workdir: Path, camera=CAMERA) -> Path:
    """The empty workspace plus the placed object (mesh written beside the scene)."""
    mesh = workdir / f"{placed.name}.obj"
    objects.write_obj(placed.model, mesh)
    variant = scene.Variant(EMPTY_SCENE).keep_cameras([camera], CAMERA_RATE_HZ)
    variant.name = f"grasp_trial_{placed.name}"
    R, p = placed.pose[:3, :3], placed.pose[:3, 3]
    yaw = math.degrees(math.atan2(R[1, 0], R[0, 0]))
    variant.add_object(placed.name, {"mesh": mesh.name},
                       {"position": [float(x) for x in p], "rpy_deg": [0.0, 0.0, yaw]},
                       movable=True, mass=object_mass(placed.model), friction=OBJECT_FRICTION,
                       color=[0.85, 0.35, 0.2])
    return variant.write(workdir / "scene.yaml")


def take_background(workdir: Path, camera=CAMERA, timeout_s=120.0) -> Path:
    """perception_pcl's snapshot of the empty workspace (the robot at home), written to a file:
    the snapshot and empty_cell of launch/grasping_perception.yaml on a private bus."""
    workdir.mkdir(parents=True, exist_ok=True)
    background = workdir / f"background_{camera}.lcm"
    overrides = {"empty_scene_file": empty_scene(workdir / "empty_scene.yaml", camera), "camera": camera,
                 "background": background, "snapshot_frames": 3}
    try:
        spec = load_launch(paths.launch_file("grasping_perception"), lcm_url=private_url(),
                           overrides={k: str(v) for k, v in overrides.items()}, only=["snapshot", "empty_cell"])
    except LaunchFileError as e:
        raise TrialError(f"the background snapshot's launch file: {e}") from None
    launch = Launch(spec, output_dir=workdir / "background")
    snapshot = launch.child("snapshot")
    ended = lambda: snapshot.state == "ended"  # noqa: E731
    launch_error = None
    try:
        launch.start(interrupted=ended)
        deadline = time.monotonic() + timeout_s
        while not ended() and launch.end is None and time.monotonic() < deadline:
            launch.poll(0.05)
    except LaunchError as e:
        launch_error = e  # reported below, with the snapshot's last lines
    finally:
        launch.stop()
    if snapshot.returncode != 0 or not background.exists():
        what = "timed out" if snapshot.returncode is None else f"exit {snapshot.returncode}"
        why = f"; {launch_error}" if launch_error else ""
        raise TrialError(f"the background snapshot failed ({what}{why}): {launch.tail('snapshot', 3)}")
    return background


# ---- the cell -------------------------------------------------------------------------------------

class GraspCell:
    """launch/cell_grasping.yaml on a private bus (workcell.cell.LockstepCell): the controller,
    the gripper, the object clouds and the objects' true poses (SIM_TRUTH, in base_link)."""

    def __init__(self, scene_file: Path, background: Path, workdir: Path, seed: int = 1, camera=CAMERA):
        self.workdir = Path(workdir)
        self.cell = LockstepCell("cell_grasping", {"scene_file": scene_file, "background": background,
                                                   "seed": seed, "camera": camera}, workdir)
        self.controller, self.gripper = self.cell.controller, self.cell.gripper
        self.object_clouds = None
        self.truth = {}
        self.truth_first = {}
        node = self.cell.node
        node.subscribe("OBJECT_CLOUDS", lcmtypes.object_cloud_list_t, self._on_clouds)
        self._world_to_base = np.linalg.inv(scene.load(scene_file).robot.base_pose)
        node.subscribe("SIM_TRUTH", lcmtypes.sim_truth_t, self._on_truth)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.cell.close()
        return False

    def _on_clouds(self, msg):
        if msg.num_objects > 0:
            self.object_clouds = msg

    def _on_truth(self, msg):
        for body in msg.bodies:
            if body.movable:
                T = self._world_to_base @ pose_matrix(body.pose)
                self.truth[body.name] = (msg.utime, T)
                self.truth_first.setdefault(body.name, T)

    @property
    def sim_time(self):
        return self.controller.sim_time

    def wait(self, done, what, timeout=30.0):
        self.controller.wait(done, what, timeout)

    def grip(self, width, force=GRASP_FORCE, speed=FINGER_SPEED, action=GRIPPER.ACTION_EXECUTE):
        """One GRIPPER_COMMAND; returns once the gripper has accepted it and stopped moving."""
        self.gripper.send(width, force, speed, action)
        self.controller.wait_sim(0.05)
        # A full stroke at this speed and time to settle: a part that keeps turning between the
        # closing fingers (squeezed out of them) keeps them moving, and the trial must end.
        limit = objects.GRIPPER_MAX_WIDTH / max(speed, 1e-3) + 2.0
        status = self.gripper.wait_still(lambda: self.sim_time, limit)
        if status.moving:
            raise TrialFailure(f"the gripper was still moving {limit:.1f} s after the command "
                               f"(fingers at {status.width * 1e3:.1f} mm, {status.force:.1f} N)")
        return status

    def move(self, cmd, what, sim_timeout_s=15.0, target=None):
        """Send a motion command and wait until it is done; TrialFailure if it was refused, stopped
        or not done in time. target: the TCP pose it goes to, for the failure's text."""
        ack = self.controller.send(cmd)
        if not ack.taken:
            raise TrialFailure(f"{what}: rt_controller refused it ({ack.rejection})")
        try:
            self.controller.run_to_done(ack, sim_timeout_s)
        except MotionError as e:
            status = e.status
            if status.state == status.STATE_STOPPED:
                raise TrialFailure(f"{what}: the controller stopped ({status.safety_text})") from None
            where = ""
            if target is not None:
                gap = target[:3, 3] - self.tcp()[:3, 3]
                where = (f", the TCP {np.linalg.norm(gap) * 1e3:.1f} mm short of its goal "
                         f"(gap {np.round(gap * 1e3, 1).tolist()} mm)")
            if self.gripper.status is not None:
                where += f", fingers at {self.gripper.status.width * 1e3:.1f} mm"
            if status.safety_limits:
                where += f", limits {status.safety_limits:#x} ({status.safety_text})"
            raise TrialFailure(f"{what}: not done after {sim_timeout_s:.0f} s of simulated time{where}") from None

    def tcp(self):
        return self.controller.tcp()


class TrialFailure(Exception):
    """The trial ran but the grasp failed at a named step."""


def cartesian_line(T, speed_scale=0.3):
    return controller_command(CMD.MODE_CARTESIAN_PATH, speed_scale=speed_scale, path=[pose_msg(T)], path_time=[0.0])


# ---- one trial ------------------------------------------------------------------------------------

@dataclass
class GraspPlan:
    """Step 3 on one object cloud: the classification, the transferred grasps and their qualities,
    and the chosen grasp (None when no transferred grasp has a feasible orientation)."""
    classification: object          # classify.Classification
    moved: list                     # objects.Grasp, transferred from the winning template
    qualities: list                 # their isotropy indices (6.20)
    choice: object = None           # orientation.OrientationChoice
    index: int = None               # which of `moved` was chosen
    opening: float = None           # m, the fingers' opening on its approach
    openings: list = field(default_factory=list)   # m, each transferred grasp's approach opening

    @property
    def category(self):
        return self.classification.category

    def why_none(self):
        good = sum(q >= 0 for q in self.qualities)
        return (f"no feasible grasp: {good} of {len(self.moved)} transferred grasps rated good, none reachable "
                "without collision")


def plan_grasp(cloud, library, robot, mode="fast"):
    """Step 3 of the module docstring on an object cloud (n, 3) in base_link: a GraspPlan."""
    result = classify(cloud, library, mode=mode)
    template = library[result.category]
    moved = [m.grasp for m in transfer_grasps(result.registrations[result.category], template.grasps)]
    ratings = [grasp_quality(g, cloud) for g in moved]
    qualities = [r.index for r in ratings]
    openings = [approach_opening(g, r) for g, r in zip(moved, ratings)]
    choice, index = choose_grasp(moved, qualities, cloud, robot=robot, seed=HOME_JOINTS, table_height=0.0,
                                 approach_from=APPROACH_DISTANCE + PRE_GRASP_EXTRA, openings=openings)
    return GraspPlan(result, moved, qualities, choice, index, None if index is None else openings[index], openings)


def candidate_list(plan: GraspPlan, utime=0, cloud_seq=-1) -> "lcmtypes.grasp_candidate_list_t":
    """The transferred grasps of `plan` as GRASP_CANDIDATES says them (docs/channels.md): the TCP
    pose at each grasp in base_link, its approach opening, the category and the isotropy index
    (6.20) as quality (0 for a grasp rated bad). The score is the quality, with the grasp chosen
    (rated good and reachable without collision) first at 1: reachability is known of it alone."""
    out = lcmtypes.grasp_candidate_list_t()
    out.utime, out.cloud_seq, out.frame = int(utime), int(cloud_seq), "base_link"
    order = sorted(range(len(plan.moved)), key=lambda i: (i != plan.index, -plan.qualities[i]))
    for i in order:
        c = lcmtypes.grasp_candidate_t()
        c.utime, c.pose, c.category = int(utime), pose_msg(tcp_pose(plan.moved[i])), plan.category
        c.quality = float(min(1.0, max(0.0, plan.qualities[i])))
        c.score = 1.0 if i == plan.index else c.quality
        c.width = float(plan.openings[i]) if i < len(plan.openings) else objects.GRIPPER_MAX_WIDTH
        out.candidates.append(c)
    out.num_candidates = len(out.candidates)
    return out


def publish_candidates(cell, plan: GraspPlan):
    """Say the trial's grasps on the cell's bus, as the grasping process of the channel table
    does, so the view and a log of the trial show them."""
    clouds = cell.object_clouds
    msg = candidate_list(plan, cell.controller.utime, clouds.cloud_seq if clouds is not None else -1)
    cell.cell.node.publish("GRASP_CANDIDATES", msg)


def grasp_trial(placed: objects.PlacedObject, library, background: Path, workdir: Path, robot=None, seed=1,
                mode="fast", figure=None) -> GraspResult:
    """One executed grasp (module docstring). Process failures raise TrialError; a failed grasp
    is a GraspResult with success False and a reason. figure: a PNG path for Fig. 6.1's panels."""
    from workcell import _core
    robot = robot or _core.Robot()
    workdir.mkdir(parents=True, exist_ok=True)
    scene_file = trial_scene(placed, workdir)
    out = GraspResult(placed.name, placed.category, False, "")
    try:
        with GraspCell(scene_file, background, workdir, seed=seed) as cell:
            try:
                _run(cell, placed, library, robot, mode, out, figure)
            except TrialFailure as e:
                out.reason = str(e)
            out.sim_time = cell.sim_time
    except CellError as e:
        raise TrialError(f"{placed.name}: {e}") from None
    # The verdict and its diagnostics stay beside the trial's scene and process output.
    write_atomically(workdir / "result.json", json.dumps({**out.record(), "details": out.details}, indent=1) + "\n")
    return out


def perceived_cloud(cell: GraspCell):
    """The object of the first OBJECT_CLOUDS after it settled, (n, 3) base_link. A trial has one
    object on the table (as section 6.5's did), so every cluster is part of it: seen from above, a
    toy arm's upright links are a few sparse points and its base and forearm come apart."""
    cell.controller.wait_ready()
    cell.controller.wait_sim(SETTLE_TIME)
    cell.object_clouds = None
    cell.wait(lambda: cell.object_clouds is not None, "OBJECT_CLOUDS with an object (is perception_pcl running?)", 60.0)
    return np.concatenate([np.asarray(o.xyz, dtype=float).reshape(-1, 3) for o in cell.object_clouds.objects])


def teach_templates(background: Path, workdir: Path, categories=objects.CATEGORIES, seed=1,
                    headings_deg=TEMPLATE_HEADINGS_DEG):
    """A template library taught in the emulator: each source object on the table at
    TEMPLATE_POSE, its cloud as perception_pcl sees it, its own grasps at that pose. Templates
    seen like the test objects are seen (same camera, same segmentation) keep the dissimilarity
    (6.18) about shape, not about sampling density. The object is shown at each of headings_deg
    about its vertical: the first view is the template's cloud, the others its views, each moved
    back into the first one's frame (workcell.grasping.templates: why views)."""
    from workcell.grasping.templates import GraspTemplate, TemplateLibrary
    library = TemplateLibrary()
    for category in categories:
        model = objects.source_object(category)
        clouds = []
        for heading in headings_deg:
            pose = TEMPLATE_POSE @ objects.table_pose(math.radians(heading))
            placed = objects.PlacedObject(model, pose, np.zeros((0, 3)))
            where = workdir / f"template-{category}" / f"heading-{heading:g}"
            where.mkdir(parents=True, exist_ok=True)
            try:
                with GraspCell(trial_scene(placed, where), background, where, seed=seed) as cell:
                    seen = perceived_cloud(cell)
            except CellError as e:
                raise TrialError(f"teaching the {category} template at {heading:g} deg: {e}") from None
            clouds.append(objects.transform_points(TEMPLATE_POSE @ np.linalg.inv(pose), seen))
        grasps = objects.PlacedObject(model, TEMPLATE_POSE, np.zeros((0, 3))).grasps()
        library.templates[category] = GraspTemplate(
            category, clouds[0], grasps,
            f"source object {model.name} taught in the emulator: perception_pcl on the stereo camera, "
            f"the object at x {TEMPLATE_POSE[0, 3]:.2f} m, y {TEMPLATE_POSE[1, 3]:.2f} m, seen at headings "
            + ", ".join(f"{h:g}" for h in headings_deg) + " deg", clouds[1:])
    return library


def _run(cell: GraspCell, placed, library, robot, mode, out: GraspResult, figure=None):
    cloud = perceived_cloud(cell)
    out.points = len(cloud)
    with atomic_path(cell.workdir / "cloud.xyz") as tmp:
        np.savetxt(tmp, cloud, fmt="%.6f", header="the perceived object cloud, base_link, m")
    expected = placed.pose[:3, 3]
    seen = _object_pose(cell, placed.name)
    out.details["object_offset_mm"] = np.round((seen[:3, 3] - expected) * 1e3, 2).tolist()
    cell.grip(objects.GRIPPER_MAX_WIDTH, action=GRIPPER.ACTION_HOME)

    plan = plan_grasp(cloud, library, robot, mode)
    publish_candidates(cell, plan)
    out.predicted = plan.category
    out.cpd_ms = float(np.mean(list(plan.classification.cpd_ms.values())))
    if figure is not None:
        from workcell.grasping.plots import transfer_figure
        transfer_figure(library[plan.category], plan.classification.registrations[plan.category], plan.moved, cloud,
                        figure, f"{placed.name}: classified as {plan.category}")
    if plan.choice is None:
        raise TrialFailure(plan.why_none())
    choice = plan.choice
    out.grasp, out.quality = plan.moved[plan.index].name, plan.qualities[plan.index]
    out.details["grasp_position"] = [float(x) for x in choice.grasp.position]

    T_grasp = tcp_pose(choice.grasp)
    T_pre = T_grasp.copy()
    T_pre[:3, 3] -= (APPROACH_DISTANCE + PRE_GRASP_EXTRA) * T_grasp[:3, 2]
    q_pre = robot.ik_nearest(T_pre, np.asarray(choice.joints, dtype=float))
    if q_pre is None:
        raise TrialFailure("the pre-grasp pose has no IK solution")

    c = controller_command(CMD.MODE_JOINT_TARGET, speed_scale=0.5, joint_target=[float(q) for q in q_pre])
    cell.move(c, "move to the pre-grasp")
    cell.grip(plan.opening, force=0.0)  # a positioning step: narrower than the stroke, clear of neighbours
    out.details["approach_opening_mm"] = float(plan.opening * 1e3)
    cell.move(cartesian_line(T_grasp, 0.1), "approach", target=T_grasp)
    T_at = cell.tcp()
    out.details["approach_error_mm"] = float(np.linalg.norm(T_at[:3, 3] - T_grasp[:3, 3]) * 1e3)
    T_before = _object_pose(cell, placed.name)
    out.details["pushed_mm"] = float(np.linalg.norm(T_before[:3, 3] - cell.truth_first[placed.name][:3, 3]) * 1e3)
    status = cell.grip(0.0)
    if status.width < 0.001:
        raise TrialFailure("the fingers closed on nothing")
    cell.controller.wait_sim(0.2)
    T_obj0 = _object_pose(cell, placed.name)
    out.details["moved_by_closing_mm"] = float(np.linalg.norm(T_obj0[:3, 3] - T_before[:3, 3]) * 1e3)
    out.details["width_closed_mm"] = float(status.width * 1e3)
    T_tcp0 = cell.tcp()
    rel0 = np.linalg.inv(T_tcp0) @ T_obj0
    T_lift = cell.tcp()
    T_lift[:3, 3] += [0.0, 0.0, LIFT_HEIGHT]
    cell.move(cartesian_line(T_lift, 0.2), "lift", target=T_lift)
    cell.controller.wait_sim(HOLD_TIME)
    T_obj1, T_tcp1 = _object_pose(cell, placed.name), cell.tcp()
    # The object's own height from the emulator's truth, beside the verdict's grasped point.
    out.details["object_rise_mm"] = float((T_obj1[2, 3] - T_obj0[2, 3]) * 1e3)
    rel1 = np.linalg.inv(T_tcp1) @ T_obj1
    # The grasped point: the object's point between the pad centres when they closed. An object
    # held off its centre of mass may swing about it (a cable from its plug); it is lifted when
    # that point rises with the gripper and does not slide out from between the pads.
    held = np.linalg.inv(T_obj0) @ (T_tcp0 @ np.array([0.0, 0.0, -TOOL_OFFSET, 1.0]))
    out.lift = float((T_obj1 @ held)[2] - (T_obj0 @ held)[2])
    out.slip, out.turn = grasp_slip(rel0, rel1)
    out.details["tcp_rise_mm"] = float((T_tcp1[2, 3] - T_tcp0[2, 3]) * 1e3)
    out.details["held_point_drift_mm"] = np.round((T_obj1 @ held - T_tcp1 @ rel0 @ held)[:3] * 1e3, 2).tolist()
    width = cell.gripper.status.width
    turned = f"turned {math.degrees(out.turn):.0f} deg in the gripper"
    if out.lift < LIFT_HEIGHT - LIFT_TOLERANCE:
        raise TrialFailure(f"the grasped point rose {out.lift * 1e3:.0f} mm of the {LIFT_HEIGHT * 1e3:.0f} mm lift "
                           f"(fingers at {width * 1e3:.1f} mm)")
    if out.slip > SLIP_LIMIT:
        raise TrialFailure(f"the object slid {out.slip * 1e3:.1f} mm between the pads ({turned})")
    out.success, out.reason = True, f"lifted ({turned})"


def grasp_slip(rel0, rel1):
    """How far the object moved in the gripper between two poses of it in the TCP frame: (m, rad)
    — the drift of the object's point that sat between the pad centres, and its turn."""
    M = rel1 @ np.linalg.inv(rel0)
    centre = np.array([0.0, 0.0, -TOOL_OFFSET, 1.0])
    drift = float(np.linalg.norm((M @ centre - centre)[:3]))
    turn = float(np.arccos(np.clip((np.trace(M[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
    return drift, turn


def _object_pose(cell: GraspCell, name):
    """The object's true pose (its frame in base_link, from SIM_TRUTH at 10 Hz) published from now on."""
    now = cell.controller.utime
    cell.wait(lambda: name in cell.truth and cell.truth[name][0] >= now, f"the true pose of {name} on SIM_TRUTH")
    return cell.truth[name][1]
