"""Robot imitation from human motion (thesis section 3.2): the estimators, transport-free.

The Kinect's skeleton (skeleton_t, KINECT_SKELETON) arrives late (the thesis measured 0.1 s) and
jittery. Two schemes turn it into a joint target for rt_controller's stream (TELEOP_TARGET):

- kinematic (Fig. 3.3): the left hand relative to the hip centre, p_d = p_h - p_c (3.1), in the
  person's own body frame, scaled, offset and clipped to a workspace box (`KinematicMapping`),
  predicted ahead by the latency, low-pass filtered (`LowPass`), held at a fixed tool
  orientation and solved by the analytic IK nearest the last target: with the orientation fixed
  the wrist centre is fixed by the position, so J1-J3 are the IK's position ("half") solution
  and J4-J6 follow from the orientation. Streamed in MODE_STREAM (the controller's jerk-limited
  generator keeps it within the speed and acceleration limits).
- dynamic (Fig. 3.5): the arm mapping (3.2)-(3.3) on the person's sagittal plane
  (`SagittalMapping`), predicted ahead by the latency, applied to the LR Mate's J2 and J3 with the
  other joints held at home, streamed in MODE_LQ_TRACKING (LQ (3.8) + computed torque (3.9) in
  rt_controller). The thesis ran this on a two-link direct-drive SCARA; the core models one
  robot, so (3.2)-(3.3) drive J2-J3 in the arm's vertical plane instead (said in
  docs/programming.md).

The delay compensation (`KalmanPredictor`): a Kalman filter per channel (kinematic: constant
acceleration, white jerk; dynamic: constant jerk, white snap, on the channels q1d and q1d + q2d), predicting the person's motion `latency` seconds ahead of the measurement. A
dropped or low-confidence joint holds the last good target (`Imitator`); a stream of skeletons
that stops makes the target stale, and the node stops sending, so the controller stops smoothly.

The node and the trial (`run_trial`) are in imitation_node.py; `tools/workcell imitate` in
workcell.cli.imitate.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

# Kinect v1 joint names the mappings use (skeleton_t.joint_names).
HIP_CENTER, SHOULDER_CENTER = "hip_center", "shoulder_center"
SHOULDER_LEFT, ELBOW_LEFT, WRIST_LEFT, HAND_LEFT = "shoulder_left", "elbow_left", "wrist_left", "hand_left"
HIP_LEFT, HIP_RIGHT = "hip_left", "hip_right"
FRAME_JOINTS = (HIP_CENTER, SHOULDER_CENTER, HIP_LEFT, HIP_RIGHT)
ARM_JOINTS = (SHOULDER_LEFT, ELBOW_LEFT, WRIST_LEFT, HAND_LEFT)
USED_JOINTS = FRAME_JOINTS + ARM_JOINTS

# The LR Mate's home (the scenes' initial joints): the joints the dynamic scheme does not drive.
HOME = np.array([0.0, 0.0, 0.0, 0.0, -math.pi / 2, 0.0])


class SkeletonError(ValueError):
    """A skeleton message that cannot be used (a joint missing, sizes, non-finite values)."""


@dataclasses.dataclass
class Skeleton:
    """One skeleton frame as the estimators read it: time (s), the used joints' positions (m,
    any frame) and confidences, by name."""
    t: float
    positions: dict
    confidence: dict


def skeleton_from_message(msg) -> Skeleton:
    """The joints of USED_JOINTS from a skeleton_t; SkeletonError naming what is wrong (it came
    from the bus: counts, names, shapes, non-finite numbers are checked)."""
    n = msg.num_joints
    if not (len(msg.joint_names) == n and len(msg.positions) == n and len(msg.confidence) == n):
        raise SkeletonError(f"skeleton seq {msg.seq}: num_joints {n} but {len(msg.joint_names)} names, "
                            f"{len(msg.positions)} positions, {len(msg.confidence)} confidences")
    index = {name: i for i, name in enumerate(msg.joint_names)}
    missing = [name for name in USED_JOINTS if name not in index]
    if missing:
        raise SkeletonError(f"skeleton seq {msg.seq}: no joint {', '.join(missing)}")
    positions, confidence = {}, {}
    for name in USED_JOINTS:
        p = np.asarray(msg.positions[index[name]], dtype=float)
        c = float(msg.confidence[index[name]])
        if p.shape != (3,) or not np.all(np.isfinite(p)) or not math.isfinite(c):
            raise SkeletonError(f"skeleton seq {msg.seq}: joint {name} is not a finite position and confidence")
        positions[name], confidence[name] = p, c
    return Skeleton(msg.utime * 1e-6, positions, confidence)


# ---- the person's body frame ---------------------------------------------------------------------

def body_axes(positions: dict) -> np.ndarray:
    """The person's body frame in the skeleton's frame: columns forward, left, up (rotation
    matrix). Up from the hip centre to the shoulder centre, left from the right hip to the left
    one (made normal to up), forward = left x up. Taken from the trunk, which the demonstration
    does not move, so it holds in whatever frame the tracker reports (camera or base)."""
    up = positions[SHOULDER_CENTER] - positions[HIP_CENTER]
    up = up / np.linalg.norm(up)
    left = positions[HIP_LEFT] - positions[HIP_RIGHT]
    left = left - (left @ up) * up
    left = left / np.linalg.norm(left)
    return np.column_stack([np.cross(left, up), left, up])


class BodyFrame:
    """The body frame averaged over time: a person stands still while demonstrating, and the
    trunk's few centimetres between the hips would otherwise turn every noisy frame by degrees
    (4 mm of noise across the hips' 0.2 m: 0.03 rad). An exponential average of the axes with time
    constant `tau` (s); tau 0 takes each frame as it is (the truth's evaluation)."""

    def __init__(self, tau=2.0):
        self.tau = float(tau)
        self.R = None
        self.origin = None   # the hip centre, averaged alike: p - p_c of one frame has the noise twice
        self.t = None

    def update(self, t, positions) -> np.ndarray:
        R = body_axes(positions)
        if self.R is None or self.tau <= 0:
            self.R, self.origin = R, np.array(positions[HIP_CENTER], float)
        else:
            k = 1.0 - math.exp(-max(t - self.t, 0.0) / self.tau)
            self.origin = self.origin + k * (positions[HIP_CENTER] - self.origin)
            up = self.R[:, 2] + k * (R[:, 2] - self.R[:, 2])
            left = self.R[:, 1] + k * (R[:, 1] - self.R[:, 1])
            up /= np.linalg.norm(up)
            left -= (left @ up) * up
            left /= np.linalg.norm(left)
            self.R = np.column_stack([np.cross(left, up), left, up])
        self.t = t
        return self.R


def in_body(R, origin, point) -> np.ndarray:
    """`point` in the body frame (rotation R, origin the hip centre)."""
    return R.T @ (np.asarray(point, float) - np.asarray(origin, float))


# ---- the kinematic mapping (3.1) -----------------------------------------------------------------

@dataclasses.dataclass
class KinematicMapping:
    """p_d = offset + scale * (p_h - p_c) (3.1) in the person's body frame (forward, left, up)
    mapped onto base_link's (x, y, z), clipped to the workspace box [box_min, box_max].

    Defaults CHOSEN for the imitation scene's person: scale 0.7 and an offset that puts the
    person's mean hand (0.50, 0.23, 0.32) m from the hip centre at (0.45, 0.0, 0.40) in base_link,
    in front of the robot; the box keeps the tool above the table and inside the reach with the
    tool pointing down."""
    scale: float = 0.7
    offset: tuple = (0.10, -0.16, 0.18)
    box_min: tuple = (0.25, -0.40, 0.20)
    box_max: tuple = (0.70, 0.40, 0.75)

    def __post_init__(self):
        self.offset = np.asarray(self.offset, float)
        self.box_min, self.box_max = np.asarray(self.box_min, float), np.asarray(self.box_max, float)
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"kinematic mapping: scale must be positive, is {self.scale}")
        if not (np.all(np.isfinite(self.offset)) and np.all(self.box_min < self.box_max)):
            raise ValueError("kinematic mapping: offset must be finite and box_min < box_max on every axis")

    def fit(self, hand_rel, centre) -> "KinematicMapping":
        """Choose the offset that puts the mean of the hand positions `hand_rel` (N x 3, body
        frame, from the hip centre) at `centre` (base_link); returns self."""
        self.offset = np.asarray(centre, float) - self.scale * np.mean(np.asarray(hand_rel, float), axis=0)
        return self

    def unclipped(self, hand_rel) -> np.ndarray:
        return self.offset + self.scale * np.asarray(hand_rel, float)

    def clip(self, p):
        """(p clipped to the box, which axes were clipped)."""
        p = np.asarray(p, float)
        q = np.clip(p, self.box_min, self.box_max)
        return q, q != p

    def map(self, hand_rel):
        """(the TCP target in base_link, which axes were clipped)."""
        return self.clip(self.unclipped(hand_rel))


def hand_relative(R, positions, origin=None) -> np.ndarray:
    """p_h - p_c of (3.1) in the body frame R (p_c: `origin` when given, else this frame's)."""
    return in_body(R, positions[HIP_CENTER] if origin is None else origin, positions[HAND_LEFT])


# ---- the arm mapping (3.2)-(3.3) -----------------------------------------------------------------

def wrap(a):
    """Angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, float), 2 * np.pi)


def sagittal_angles(R, positions, shoulder=None, origin=None) -> np.ndarray:
    """(q1d, q2d) of (3.2)-(3.3) with the shoulder, elbow and hand projected on the person's
    sagittal plane (forward x, up z of the body frame R): q1d the upper arm's angle from forward
    (hanging down: -pi/2), q2d the forearm's relative to it (straight arm: 0, flexed: > 0).

    The elbow, wrist and hand lie on the forearm's line: the line fitted to the three (least
    squares, each at its distance from the elbow) gives the forearm's direction and a better
    elbow than the elbow's own point (three noisy points instead of one), for both angles.
    `shoulder`, `origin`: the shoulder in the body frame and the frame's origin (the hip centre)
    when known better than this frame's (Imitator averages both: they do not move while the
    person demonstrates)."""
    o = positions[HIP_CENTER] if origin is None else origin
    s = in_body(R, o, positions[SHOULDER_LEFT]) if shoulder is None else np.asarray(shoulder, float)
    points = np.array([in_body(R, o, positions[name]) for name in (ELBOW_LEFT, WRIST_LEFT, HAND_LEFT)])
    along = np.linalg.norm(points - points[0], axis=1)          # 0, |w - e|, |h - e|
    mean_along, mean_point = along.mean(), points.mean(axis=0)
    f = (along - mean_along) @ (points - mean_point)             # the fitted line's direction
    e = mean_point - mean_along * f / np.linalg.norm(f)          # the fitted elbow
    q1 = math.atan2(e[2] - s[2], e[0] - s[0])
    q2 = float(wrap(math.atan2(f[2], f[0]) - q1))
    return np.array([q1, q2])


@dataclasses.dataclass
class SagittalMapping:
    """The person's (q1d, q2d) onto the LR Mate: J2 = home + sign * scale * (q1d - reference[0]),
    J3 likewise from q2d; the other joints at `home`.

    Defaults CHOSEN: scale 1 (the thesis's direct mapping), signs +1 (raising the arm forward
    leans the robot's upper arm forward, flexing the elbow raises its forearm), references at the
    demonstration's mean pose (-0.8, 0.95) rad, so the robot moves about its home pose."""
    reference: tuple = (-0.8, 0.95)
    scale: tuple = (1.0, 1.0)
    sign: tuple = (1.0, 1.0)
    home: tuple = tuple(HOME)
    joints: tuple = (1, 2)   # J2, J3 (0-based)

    def __post_init__(self):
        self.reference = np.asarray(self.reference, float)
        self.gain = np.asarray(self.sign, float) * np.asarray(self.scale, float)
        self.home = np.asarray(self.home, float)
        if self.home.shape != (6,) or not np.all(np.isfinite(self.gain)) or np.any(self.gain == 0):
            raise ValueError("sagittal mapping: 6 home joints and non-zero finite scales and signs")

    def robot_joints(self, angles) -> np.ndarray:
        """The 6 joints for the person's (q1d, q2d) (or N x 2 -> N x 6)."""
        a = np.asarray(angles, float)
        q = np.broadcast_to(self.home, a.shape[:-1] + (6,)).copy()
        q[..., list(self.joints)] = self.home[list(self.joints)] + self.gain * (a - self.reference)
        return q

    def robot_velocities(self, rates) -> np.ndarray:
        r = np.asarray(rates, float)
        qd = np.zeros(r.shape[:-1] + (6,))
        qd[..., list(self.joints)] = self.gain * r
        return qd


# ---- filters -------------------------------------------------------------------------------------

class LowPass:
    """A first-order low-pass with cutoff `cutoff_hz` on irregularly timed samples (exact
    discretisation of dx/dt = (u - x) / tau, the new sample held over its interval). Its delay on
    a slow signal is tau = 1 / (2 pi fc), less half a sample interval."""

    def __init__(self, cutoff_hz=3.0):
        if not (cutoff_hz > 0):
            raise ValueError(f"low-pass: cutoff must be positive, is {cutoff_hz}")
        self.tau = 1.0 / (2 * math.pi * cutoff_hz)
        self.x = None
        self.t = None

    @property
    def delay(self) -> float:
        return self.tau

    def update(self, t, u) -> np.ndarray:
        u = np.asarray(u, float)
        if self.x is None:
            self.x = u.copy()
        else:
            k = 1.0 - math.exp(-max(t - self.t, 0.0) / self.tau)
            self.x = self.x + k * (u - self.x)
        self.t = t
        return self.x.copy()

    def filter(self, t, u) -> np.ndarray:
        """The whole series at once (N samples at times t, N x D) -> N x D."""
        return np.array([self.update(ti, ui) for ti, ui in zip(t, u)])


class KalmanPredictor:
    """Kalman filter per channel on a chain of integrators of `order` (2: constant acceleration,
    white jerk; 3: constant jerk, white snap) driven by white noise of spectral density
    `noise_psd` on the highest derivative, measurement noise std `measurement_std` (each a number
    or one per channel), on irregular sample times. predict(horizon) extrapolates the estimate
    `horizon` s ahead: the delay compensation. A gap longer than `reset_after` s starts it afresh
    (the motion it knew is no guide)."""

    # The prior of a fresh filter's derivatives: a person's ~2 rad/s, 20 rad/s^2, 200 rad/s^3.
    _PRIOR = (4.0, 400.0, 4e4)

    def __init__(self, channels, measurement_std, noise_psd, reset_after=0.5, order=2):
        self.n = int(channels)
        self.order = int(order)
        if self.order not in (1, 2, 3):
            raise ValueError(f"Kalman predictor: order must be 1, 2 or 3, is {order}")
        self.r = np.broadcast_to(np.asarray(measurement_std, float) ** 2, (self.n,)).copy()
        self.q = np.broadcast_to(np.asarray(noise_psd, float), (self.n,)).copy()
        self.reset_after = float(reset_after)
        if not (np.all(self.r > 0) and np.all(self.q > 0)):
            raise ValueError("Kalman predictor: measurement_std and noise_psd must be positive")
        m = self.order + 1
        self._power = np.subtract.outer(np.arange(m), np.arange(m)).T          # j - i
        # Process noise of white noise on derivative `order` over dt (the integrals of the chain):
        # Q_ij = q dt^(2 order + 1 - i - j) / ((2 order + 1 - i - j) (order - i)! (order - j)!).
        i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
        self._q_power = 2 * self.order + 1 - i - j
        fact = np.array([math.factorial(self.order - k) for k in range(m)], float)
        self._q_scale = 1.0 / (self._q_power * np.outer(fact, fact))
        self.reset()

    def reset(self):
        self.x = None            # channels x (order + 1)
        self.P = None            # channels x (order + 1) x (order + 1)
        self.t = None

    def _transition(self, dt):
        k = self._power
        fact = np.array([math.factorial(max(int(v), 0)) for v in k.ravel()], float).reshape(k.shape)
        return np.where(k >= 0, float(dt) ** np.maximum(k, 0) / fact, 0.0)

    def _process(self, dt):
        return self.q[:, None, None] * (self._q_scale * float(dt) ** self._q_power)

    def update(self, t, z):
        """Take the measurement z (channels) taken at time t (s)."""
        z = np.asarray(z, float).reshape(self.n)
        if self.x is not None and (t - self.t > self.reset_after or t < self.t):
            self.reset()
        if self.x is None:
            self.x = np.column_stack([z] + [np.zeros(self.n)] * self.order)
            # Position known to the measurement; the derivatives those of a person's motion.
            self.P = np.array([np.diag((r,) + self._PRIOR[:self.order]) for r in self.r])
            self.t = t
            return
        dt = t - self.t
        F = self._transition(dt)
        x = self.x @ F.T
        P = F @ self.P @ F.T + self._process(dt)
        K = P[:, :, 0] / (P[:, 0, 0] + self.r)[:, None]          # channels x (order + 1)
        self.x = x + (z - x[:, 0])[:, None] * K
        self.P = P - K[:, :, None] * P[:, None, 0, :]
        self.t = t

    @property
    def ready(self) -> bool:
        return self.x is not None

    def predict(self, horizon):
        """(position, velocity) per channel `horizon` s after the last measurement."""
        x = self.x @ self._transition(horizon).T
        return x[:, 0].copy(), x[:, 1].copy()


# ---- one scheme, frame by frame ------------------------------------------------------------------

@dataclasses.dataclass
class Target:
    """What the imitation streams for one skeleton frame: the robot joints (6) or for the kinematic
    scheme the TCP position too, the joints' velocity, and whether it is held (a joint of the
    person dropped or was low-confidence) and which axes of the TCP were clipped."""
    t: float
    joints: np.ndarray
    velocities: np.ndarray
    held: bool = False
    tcp: np.ndarray | None = None
    clipped: np.ndarray | None = None
    human: np.ndarray | None = None   # the mapped human value before prediction ((q1d, q2d) or p_d)


@dataclasses.dataclass
class PredictorSettings:
    """The compensation: `latency` s ahead (0: no compensation, the filtered estimate itself).
    Noise and jerk CHOSEN for the imitation scene (4 mm skeleton noise, demonstration speeds):
    see docs/programming.md."""
    latency: float = 0.1
    # The angles are filtered as the upper arm's q1d and the forearm's absolute angle q1d + q2d:
    # their noises are independent (q2d's is q1d's with the sign turned, correlation -0.84 at 2 mm,
    # which two independent channels on (q1d, q2d) ignore). Measured at 2 mm on two recorded 30 s
    # traces of the imitation scene: 0.0070 and 0.0080 rad per frame; the jerk densities chosen by
    # the LQ law's tracking on them (offline, a model of lq_tracking_mode's update at 1 kHz): J3
    # 0.0372 / 0.0336 rad with (q1d, q2d) at 0.01 rad and (10, 30), 0.0341 / 0.0306 with these; J2
    # the same (0.0150 / 0.0145). A constant-jerk model (order 3, white snap) then lowers both
    # (same traces and model): 0.0137 / 0.0314 and 0.0146 / 0.0284 rad (constant acceleration at
    # its best jerk densities (5, 60): 0.0150 / 0.0341 and 0.0145 / 0.0306; constant velocity
    # 0.030 / 0.054).
    angle_std: tuple = (0.007, 0.009)     # rad: q1d, q1d + q2d
    angle_order: int = 3                  # constant jerk
    angle_noise_psd: tuple = (15.0, 500.0)  # rad^2/s^7 (white snap): q1d, q1d + q2d (the forearm moves the faster)
    position_std: float = 0.002    # m, the skeleton's noise (times the mapping's scale)
    position_jerk_psd: float = 3.0 # m^2/s^5

    @classmethod
    def for_noise(cls, skeleton_noise, latency=0.1) -> "PredictorSettings":
        """The settings for another skeleton noise (m): the measurement noises scaled with it
        (2 mm -> the defaults), floored at a tenth of the defaults (a noise-free skeleton
        still has its 30 Hz sampling)."""
        k = max(float(skeleton_noise) / 0.002, 0.1)
        return cls(latency=latency, angle_std=tuple(k * np.asarray(cls.angle_std)), position_std=0.002 * k)


class Imitator:
    """Skeleton frames in, robot targets out, for one scheme ("kinematic" or "dynamic").

    update(skeleton) -> Target, or None until a first good frame. A frame whose used joints are
    below `min_confidence` (default 0.5: the Kinect's "inferred" joints are used, "not tracked"
    ones are not) holds the last good target (held=True, velocity 0). `robot` (workcell._core.Robot)
    and `tool` (the fixed TCP orientation, 3x3) are needed for the kinematic scheme's IK.
    `compensate` False: no prediction (the thesis's uncompensated case)."""

    def __init__(self, scheme, *, compensate=True, settings=None, kinematic=None, sagittal=None,
                 robot=None, tool=None, lowpass_hz=3.0, min_confidence=0.5, frame_tau=2.0, max_age=0.1):
        if scheme not in ("kinematic", "dynamic"):
            raise ValueError(f"imitation scheme must be kinematic or dynamic, not {scheme!r}")
        self.scheme = scheme
        self.compensate = bool(compensate)
        self.settings = settings or PredictorSettings()
        self.kinematic = kinematic or KinematicMapping()
        self.sagittal = sagittal or SagittalMapping()
        self.min_confidence = float(min_confidence)
        self.max_age = float(max_age)
        self.frame_t = None   # the latest frame's time, good or not
        self._human = None
        self.frame = BodyFrame(frame_tau)
        self.shoulder = LowPass(1.0 / (2 * math.pi * frame_tau)) if frame_tau > 0 else None
        s = self.settings
        if scheme == "kinematic":
            if robot is None:
                raise ValueError("the kinematic scheme needs the robot model for its IK")
            self.robot = robot
            self.tool = np.asarray(tool if tool is not None else robot.frame_pose(HOME)[:3, :3], float)
            self.predictor = KalmanPredictor(3, s.position_std * self.kinematic.scale, s.position_jerk_psd)
            self.lowpass = LowPass(lowpass_hz)
        else:
            self.predictor = KalmanPredictor(2, s.angle_std, s.angle_noise_psd, order=s.angle_order)
            self.lowpass = None
        self.last = None
        self.held = 0          # frames held so far
        self.clipped = 0       # frames whose TCP target was clipped to the box
        self.unreachable = 0   # frames whose target the IK could not reach (held)
        self._q_seed = HOME.copy()

    @property
    def horizon(self) -> float:
        return self.settings.latency if self.compensate else 0.0

    def good(self, skeleton) -> bool:
        return all(skeleton.confidence[name] >= self.min_confidence for name in USED_JOINTS)

    def _hold(self, t):
        self.held += 1
        if self.last is None:
            return None
        self.last = dataclasses.replace(self.last, t=t, velocities=np.zeros(6), held=True)
        return self.last

    def update(self, skeleton: Skeleton):
        """Take one frame; the target for the frame's time (the prediction `latency` ahead of
        what it shows), or the held one."""
        t = skeleton.t
        self.frame_t = t
        if not self.good(skeleton):
            return self._hold(t)
        R = self.frame.update(t, skeleton.positions)
        if self.scheme == "dynamic":
            shoulder = None
            if self.shoulder is not None:
                shoulder = self.shoulder.update(t, in_body(R, self.frame.origin, skeleton.positions[SHOULDER_LEFT]))
            human = sagittal_angles(R, skeleton.positions, shoulder, self.frame.origin)
            z = np.array([human[0], human[0] + human[1]])   # q1d and the forearm's absolute angle
            if self.predictor.ready:   # unwrapped against the estimate (no jump at +-pi)
                z = self.predictor.x[:, 0] + wrap(z - self.predictor.x[:, 0])
            human = np.array([z[0], z[1] - z[0]])
        else:
            z = human = self.kinematic.unclipped(hand_relative(R, skeleton.positions, self.frame.origin))
        self.predictor.update(t, z)
        self._human = human
        target = self._target(t, frame=True)
        if target is None:
            return self._hold(t)
        self.last = target
        return target

    def target_at(self, t):
        """The target for time t (s, the frame's clock) between frames: the last frame's estimate
        predicted to t (`latency` + the time since the frame), so that a stream faster than the
        30 Hz skeleton follows the person's predicted motion instead of a staircase (the
        follower of 30 Hz steps alone adds 0.002-0.01 rad RMS). The held target while held;
        None before a first frame or when the last frame is more than `max_age` s old (the
        skeletons stopped: the stream stops, and the controller stops smoothly)."""
        if self.last is None or self.predictor.t is None or not (t - self.frame_t <= self.max_age):
            return None
        if self.last.held:
            return dataclasses.replace(self.last, t=t)
        target = self._target(t, frame=False)
        if target is None:     # unreachable between frames: hold what was last sent
            return dataclasses.replace(self.last, t=t, velocities=np.zeros(6), held=True)
        self.last = target
        return target

    def _target(self, t, frame):
        """The prediction for time t from the filter's last frame (without compensation: the
        estimate at the frame itself); None if the IK cannot reach it."""
        horizon = self.horizon + max(t - self.predictor.t, 0.0) if self.compensate else 0.0
        if self.scheme == "dynamic":
            b, bd = self.predictor.predict(horizon)   # (q1d, q1d + q2d) -> (q1d, q2d)
            a, ad = np.array([b[0], b[1] - b[0]]), np.array([bd[0], bd[1] - bd[0]])
            return Target(t, self.sagittal.robot_joints(a), self.sagittal.robot_velocities(ad), human=self._human)
        p, pd = self.predictor.predict(horizon)
        p = self.lowpass.update(t, p)
        p, clipped = self.kinematic.clip(p)
        if clipped.any() and frame:
            self.clipped += 1
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.tool, p
        q = self.robot.ik_nearest(T, self._q_seed)
        if q is None:
            if frame:
                self.unreachable += 1
            return None
        q = np.asarray(q, float)
        # The joint velocity of the TCP's: J^+ v (position rows; the orientation is fixed).
        J = np.asarray(self.robot.frame_jacobian(q), float)
        qd = np.linalg.lstsq(J, np.concatenate([np.where(clipped, 0.0, pd), np.zeros(3)]), rcond=None)[0]
        self._q_seed = q
        return Target(t, q, qd, tcp=p, clipped=clipped, human=self._human)


# ---- the evaluation against the person's true motion ---------------------------------------------

def true_sagittal(skeletons) -> tuple[np.ndarray, np.ndarray]:
    """(times, N x 2 (q1d, q2d)) of the true skeletons (KINECT_SKELETON_TRUTH), each in its own
    exact body frame."""
    t = np.array([s.t for s in skeletons])
    a = np.array([sagittal_angles(body_axes(s.positions), s.positions) for s in skeletons])
    return t, a


def true_hand(skeletons, mapping: KinematicMapping, lowpass_hz=None) -> tuple[np.ndarray, np.ndarray]:
    """(times, N x 3) the true hand mapped by (3.1) and clipped; with `lowpass_hz` through the
    scheme's low-pass first (the reference "after the filter's delay")."""
    t = np.array([s.t for s in skeletons])
    p = np.array([mapping.unclipped(hand_relative(body_axes(s.positions), s.positions)) for s in skeletons])
    if lowpass_hz:
        p = LowPass(lowpass_hz).filter(t, p)
    return t, np.clip(p, mapping.box_min, mapping.box_max)


def interpolate(t_ref, values, t):
    """values (N x D at times t_ref) at times t, linearly; NaN outside [t_ref[0], t_ref[-1]]."""
    v = np.asarray(values, float)
    out = np.column_stack([np.interp(t, t_ref, v[:, k], left=np.nan, right=np.nan) for k in range(v.shape[1])])
    return out


def rms(errors, axis=0) -> np.ndarray:
    e = np.asarray(errors, float)
    return np.sqrt(np.nanmean(e ** 2, axis=axis))


__all__ = ["BodyFrame", "Imitator", "KalmanPredictor", "KinematicMapping", "LowPass", "PredictorSettings",
           "SagittalMapping", "Skeleton", "SkeletonError", "Target", "body_axes", "hand_relative",
           "interpolate", "rms", "sagittal_angles", "skeleton_from_message", "true_hand", "true_sagittal",
           "wrap", "HOME"]
