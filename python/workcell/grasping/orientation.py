"""workcell.grasping.orientation: the orientation search of a transferred grasp, thesis (6.21).

One place for turning a grasp into one the robot can execute: among orientations about (and
slightly tilted from) the grasp axis it takes the one nearest the template's,

    min_i  dxi(R_0, R_i) + C [f_IK(t, R_i) + f_col(t, R_i, Y)]               (6.21)

with f_IK from the core's IK and f_col the open gripper (sim_bridge's LEHF20K2) against the cloud
and the table, and the arm against the table. A score >= C: no feasible orientation, the caller
tries the next grasp. The candidates, the gripper's geometry and the table clearance:
docs/grasping.md, section 7.
"""
from dataclasses import dataclass

import numpy as np

from workcell.geometry import matrix_quaternion

from .objects import GRIPPER_MAX_WIDTH, PAD_HALF_LENGTH, Grasp
from .templates import tcp_pose

PAD_SIZE = np.array([0.008, 0.010, 0.024])      # m, x (width), y (thickness), z (length)
BODY_HALF = np.array([0.020, 0.030])            # m, the body's half extents across (x, y)
BODY_START = 0.026 - PAD_HALF_LENGTH            # m, the body's front face behind the grasp centre
BODY_LENGTH = 0.10                              # m, of the body checked behind its front face
APPROACH_DISTANCE = 0.05                        # m, the straight approach before the grasp
APPROACH_CLEARANCE = 0.008                      # m, each pad's room beside the object on the approach
PENALTY = 10.0                                  # C of (6.21)
ARM_CLEARANCE = 0.005                           # m, the arm's capsules above the table
# Capsules not held to the table: the turret stands on it, and the gripper ("tool", a 45 mm
# capsule round the real 40 x 60 mm body) is checked as pads and body boxes instead.
TABLE_EXEMPT = ("turret", "tool")


class OrientationError(ValueError):
    """Bad input to the orientation search (the text says what)."""


@dataclass
class OrientationChoice:
    grasp: Grasp                 # the grasp with the chosen orientation
    score: float                 # the value of (6.21)
    deviation: float             # dxi(R_0, R)
    ik_feasible: bool
    collision_free: bool
    joints: np.ndarray = None    # an IK solution for the tool pose (the one nearest `seed`), or None
    candidates: int = 0          # orientations tried

    @property
    def feasible(self):
        return self.ik_feasible and self.collision_free


def quaternion(R):
    """The unit quaternion (w, x, y, z) of a rotation matrix, w >= 0 (workcell.geometry)."""
    return matrix_quaternion(R)


def quaternion_deviation(R0, R):
    """dxi of (6.21): 1 - |xi(R0) . xi(R)|, 0 for the same rotation, 1 for a half turn apart."""
    return float(1.0 - abs(quaternion(R0) @ quaternion(R)))


def _axis_rotation(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def candidate_rotations(R0, turns=24, tilts_deg=(10.0, 20.0), tilt_directions=4):
    """R0 turned about its grasp axis (its y) in `turns` steps, and the same with the grasp axis
    tilted by each angle of tilts_deg towards `tilt_directions` directions around it."""
    R0 = np.asarray(R0, dtype=float)
    axes = [np.eye(3)]
    for tilt in tilts_deg:
        for k in range(tilt_directions):
            phi = 2 * np.pi * k / tilt_directions
            axes.append(_axis_rotation([np.cos(phi), 0.0, np.sin(phi)], np.radians(tilt)))
    out = []
    for A in axes:
        for k in range(turns):
            out.append(R0 @ A @ _axis_rotation([0, 1, 0], 2 * np.pi * k / turns))
    return out


def _pad_corners(opening=GRIPPER_MAX_WIDTH):
    """The corners of both open pads' tips in the grasp frame."""
    return np.array([[sx * PAD_SIZE[0] / 2, sy * (opening / 2 + thickness), PAD_HALF_LENGTH]
                     for sx in (-1, 1) for sy in (-1, 1) for thickness in (0.0, PAD_SIZE[1])])


def lowest_pad_point(position, rotation, opening=GRIPPER_MAX_WIDTH):
    """z of the lowest point of the open pads (the cloud's frame, z up)."""
    return float((position + _pad_corners(opening) @ np.asarray(rotation).T)[:, 2].min())


def approach_opening(grasp, rating, clearance=APPROACH_CLEARANCE):
    """The finger opening to approach a grasp with: the farther of its two contacts from the grasp
    centre along the grasp axis (rating: the grasp's quality.GraspQuality, whose line search found
    them) plus `clearance` for each pad, at most the gripper's stroke; the stroke when the rating
    has no contacts. Approaching wide open, a pad can come down on a neighbouring part that the
    closing then clamps too, or that the approach pushes aside."""
    if rating.contacts is None:
        return GRIPPER_MAX_WIDTH
    offsets = (np.asarray(rating.contacts) - np.asarray(grasp.position, dtype=float)) @ np.asarray(grasp.rotation)[:, 1]
    return float(min(GRIPPER_MAX_WIDTH, 2 * (np.abs(offsets).max() + clearance)))


def clear_of_table(position, rotation, table_height, margin=0.001, max_shift=PAD_HALF_LENGTH,
                   opening=GRIPPER_MAX_WIDTH):
    """The grasp centre moved back along the approach just enough for the pad tips to clear the
    table by margin, or None when that takes more than max_shift (the pads, 24 mm long, still
    straddle the old centre) or the approach does not point down. Flat objects (5-14 mm thick) are
    grasped from above with pads longer than they are thick, so their grasp centres sit near this
    limit, and a transferred centre a millimetre low would put the fingertips into the table."""
    position = np.asarray(position, dtype=float)
    deficit = table_height + margin - lowest_pad_point(position, rotation, opening)
    if deficit <= 0:
        return position
    down = -rotation[2, 2]  # how much moving back along the approach raises the pads
    if down <= 1e-6 or deficit / down > max_shift:
        return None
    return position - (deficit / down) * rotation[:, 2]


def gripper_collides(position, rotation, cloud, table_height=None, opening=GRIPPER_MAX_WIDTH, margin=0.001):
    """Whether the open gripper, swept along its approach from APPROACH_DISTANCE back to the grasp,
    overlaps any cloud point (the pads and the body as boxes, grown by margin), or its lowest point
    lies below table_height + margin (when given; z of the cloud's frame is up)."""
    local = (np.asarray(cloud, dtype=float) - position) @ rotation  # grasp frame: y the grasp axis, z the approach
    x, y, z = local[:, 0], np.abs(local[:, 1]), local[:, 2]
    in_pads = (np.abs(x) <= PAD_SIZE[0] / 2 + margin) & (y >= opening / 2 - margin) & \
              (y <= opening / 2 + PAD_SIZE[1] + margin) & (z <= PAD_HALF_LENGTH + margin) & \
              (z >= -PAD_HALF_LENGTH - APPROACH_DISTANCE - margin)
    in_body = (np.abs(x) <= BODY_HALF[0] + margin) & (y <= BODY_HALF[1] + margin) & \
              (z <= -BODY_START + margin) & (z >= -BODY_START - BODY_LENGTH - APPROACH_DISTANCE)
    if np.any(in_pads | in_body):
        return True
    return table_height is not None and lowest_pad_point(position, rotation, opening) < table_height + margin - 1e-12


def arm_clear_of_table(robot, joints, table_height, clearance=ARM_CLEARANCE):
    """Whether the arm's capsules (but TABLE_EXEMPT) stay clearance above the table plane at these
    joints; True for a robot without the core's distances (an IK-only stand-in)."""
    if not hasattr(robot, "distances"):
        return True
    from workcell import _core
    plane = np.eye(4)
    plane[2, 3] = table_height
    distances = robot.distances(np.asarray(joints, dtype=float), [_core.Obstacle.plane(plane)])
    return all(d.distance >= clearance for c, d in zip(robot.model.capsules, distances) if c.name not in TABLE_EXEMPT)


def _ik(robot, T, seed):
    if seed is not None:
        q = robot.ik_nearest(T, np.asarray(seed, dtype=float))
        return None if q is None else np.asarray(q)
    solutions = robot.ik_all(T)
    return np.asarray(solutions[0]) if len(solutions) else None


def search_orientation(grasp, cloud, robot=None, seed=None, table_height=None, penalty=PENALTY, approach_from=0.0,
                       opening=GRIPPER_MAX_WIDTH, **sampling):
    """The orientation of (6.21) for a grasp (objects.Grasp, in the robot's base_link frame) on an
    object cloud in the same frame. robot: a workcell._core.Robot for f_IK (None: reachability is
    not checked); seed: joint angles for ik_nearest (None: the first of ik_all's solutions, the
    only one the table check then sees); table_height: z of the table for the gripper's and the
    arm's clearance (None: not checked); approach_from: m, f_IK also needs the
    pose this far back along the approach, where the straight approach starts (0: the grasp only);
    opening: the fingers' opening on the approach, for the collision check. sampling:
    candidate_rotations' options."""
    if penalty <= 1.0:
        raise OrientationError(f"penalty: {penalty}, must exceed 1 (the largest quaternion deviation)")
    cloud = np.asarray(cloud, dtype=float)
    if cloud.ndim != 2 or cloud.shape[1] != 3 or not np.isfinite(cloud).all():
        raise OrientationError("cloud: expected finite points of shape (n, 3)")
    t, R0 = np.asarray(grasp.position, dtype=float), np.asarray(grasp.rotation, dtype=float)
    if t.shape != (3,) or R0.shape != (3, 3) or not (np.isfinite(t).all() and np.isfinite(R0).all()):
        raise OrientationError(f"grasp '{grasp.name}': the pose is not finite")
    flipped = R0 @ _axis_rotation([0, 0, 1], np.pi)  # the same grasp with the fingers swapped
    best = None
    candidates = candidate_rotations(R0, **sampling)
    # Cheapest first: the deviation orders the candidates, so the first feasible one wins and the
    # IK is only solved where it can still change the answer.
    scored = sorted(((min(quaternion_deviation(R0, R), quaternion_deviation(flipped, R)), i, R)
                     for i, R in enumerate(candidates)), key=lambda s: (s[0], s[1]))
    for deviation, _, R in scored:
        if best is not None and deviation >= best.score:
            break
        centre = t if table_height is None else clear_of_table(t, R, table_height, opening=opening)
        collision_free = centre is not None and not gripper_collides(centre, R, cloud, table_height, opening)
        centre = t if centre is None else centre
        joints = None
        if robot is not None:
            T = tcp_pose(Grasp(grasp.name, centre, R))
            joints = _ik(robot, T, seed)
            poses = [joints]
            if joints is not None and approach_from > 0:
                back = T.copy()
                back[:3, 3] -= approach_from * T[:3, 2]
                poses.append(_ik(robot, back, joints))
                joints = joints if poses[-1] is not None else None
            if joints is not None and table_height is not None:
                collision_free = collision_free and all(arm_clear_of_table(robot, q, table_height) for q in poses)
        ik_feasible = robot is None or joints is not None
        score = deviation + penalty * ((not ik_feasible) + (not collision_free))
        if best is None or score < best.score:
            best = OrientationChoice(Grasp(grasp.name, centre, R), score, deviation, ik_feasible, collision_free,
                                     joints)
    best.candidates = len(candidates)
    return best


def choose_grasp(grasps, qualities, cloud, robot=None, seed=None, table_height=None, approach_from=0.0,
                 openings=None, **sampling):
    """The grasp to execute: the candidates in descending isotropy index (6.20), bad ones (index < 0)
    left out, each given the orientation search (6.21) until one is feasible (the text after
    (6.21)). openings: each grasp's finger opening on the approach (None: the full stroke). Returns
    (OrientationChoice, index into grasps), or (None, None) when no candidate has a feasible
    orientation."""
    if len(grasps) != len(qualities):
        raise OrientationError(f"{len(grasps)} grasps but {len(qualities)} qualities")
    order = sorted((i for i, q in enumerate(qualities) if q >= 0), key=lambda i: -qualities[i])
    for i in order:
        opening = GRIPPER_MAX_WIDTH if openings is None else openings[i]
        choice = search_orientation(grasps[i], cloud, robot=robot, seed=seed, table_height=table_height,
                                    approach_from=approach_from, opening=opening, **sampling)
        if choice.feasible:
            return choice, i
    return None, None
