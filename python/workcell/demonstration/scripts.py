"""Scripted human demonstrations for RLTT (thesis ch. 5): where the hand holds the HDD over time.

One place for what the demonstrator plays: a script is a pure function of time since the
demonstration started, `script.sample(t) -> HandTarget` (the device-frame pose the hand pulls
towards, its stiffness and the ground-truth phase), for the insertion (Fig. 5.8) and grinding
(Figs. 5.12-5.13) in the geometry of the demonstration scenes, with human-like variability drawn
from the seed (the same seed, the same script bit for bit). Transport-free; the demonstrator
streams it to sim_bridge as HDD_COMMAND. The phases, the variability and the conventions (base_link,
metres, quaternions w x y z, the device frame): docs/demonstration.md.

    script = insertion_script(seed=7)        # or grinding_script(seed), make_script(task, seed)
    script.duration                          # s
    script.sample(1.25)                      # HandTarget(position, orientation, ..., phase)
    script.phase_changes                     # [(t, phase index, name), ...]
"""
import dataclasses
import math

import numpy as np

from workcell import scene

TASKS = ("insertion", "grinding")
INSERTION_PHASES = ("approach", "align", "insert", "complete")
GRINDING_PHASES = ("approach", "glide", "press", "lift")
TASK_CODES = {"insertion": 0, "grinding": 1}  # phase_label_t.TASK_INSERTION / TASK_GRINDING
# Seeds go to numpy and, for the emulator's noise, to sim_bridge --seed (an unsigned 32-bit int).
MAX_SEED = 2**32 - 1
# Phases are resolved on the emulator's 1 ms tick.
TICK_S = 0.001
GRAVITY = 9.81


class ScriptError(ValueError):
    """A script cannot be made from the arguments given (unknown task, bad seed)."""


# ---- geometry of the demonstration scenes ------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class InsertionSetup:
    """The HDD with the peg over the peg-hole block. The geometry is the scene's (from_scene: the
    person sees the world it acts in); the hand's numbers are chosen."""
    hole_axis: tuple                 # m, x y of the hole's axis
    entrance_z: float                # m, the hole's entrance (the hole block's top face)
    bottom_z: float                  # m, the bore's bottom
    hole_radius: float               # m, the hole (Ø25.400 mm: 0.015 mm play per side)
    peg_radius: float                # m, the Ø25.370 mm peg
    tip_offset: float                # m, the peg's tip along device z
    rest_position: tuple             # the device's initial position: upright, tip 50 mm up
    mass: float                      # kg, the whole device (its weight is in HDD_WRENCH)
    com_offset: float                # m, its centre of mass along device z
    tcp_offset: float = 0.150        # m, the TCP along device z (the robot's ft_sensor -> tcp)
    stiffness_linear: float = 800.0  # N/m, the hand (the emulator's default)
    stiffness_angular: float = 20.0  # N m/rad

    @classmethod
    def from_scene(cls, name="demonstration"):
        """The hole (peg_hole, and the bottom of the hole block's bore) and the device (hdd: its
        peg, initial pose, mass) of a demonstration scene, read by sim_bridge's own loader. The
        scene has no robot, so its world is the scripts' frame."""
        s = scene.load(name)
        hdd = s.raw.get("hdd") or {}
        if s.peg_hole is None or not hdd.get("present") or hdd["tool_shape"]["kind"] != "cylinder":
            raise ScriptError(f"{s.file}: not an insertion demonstration (no peg_hole, or no HDD with a peg)")
        try:
            block = s.hole_block()
        except scene.SceneError as e:
            raise ScriptError(str(e)) from None
        # The bore's bottom: `depth` below the block's frame (its entrance centre), along its axis.
        bottom = block.pose[:3, 3] - block.shape.depth * block.pose[:3, 2]
        peg = hdd["tool_shape"]
        return cls(hole_axis=tuple(float(v) for v in s.peg_hole.axis_xy),
                   entrance_z=float(s.peg_hole.entrance_z),
                   bottom_z=float(bottom[2]),
                   hole_radius=float(s.peg_hole.radius), peg_radius=float(peg["radius"]),
                   tip_offset=float(hdd["tool_pose"][2, 3] + peg["half_length"]),
                   rest_position=tuple(float(v) for v in hdd["initial_pose"][:3, 3]),
                   mass=float(hdd["mass"]), com_offset=float(hdd["com"][2]))

    @property
    def depth(self):
        return self.entrance_z - self.bottom_z


@dataclasses.dataclass(frozen=True)
class GrindingSetup:
    """sim_bridge/scenes/demonstration_grinding.yaml: the HDD with the pad over the plate."""
    plate_center: tuple = (0.50, 0.0)    # m, x y
    plate_half_size: tuple = (0.15, 0.10)
    plate_top_z: float = 0.010
    pad_radius: float = 0.030
    face_offset: float = 0.185           # m, the pad's face along device z (0.180 + 0.005)
    mass: float = 0.8                    # kg, the whole device
    rest_position: tuple = (0.50, 0.0, 0.215)  # upright, the face 20 mm above the plate
    # The two press regions of grinding_plate.yaml (centres x y, radius), on the plate's diagonal.
    regions: tuple = ((0.425, -0.050), (0.575, 0.050))
    region_radius: float = 0.030
    press_force: float = 20.0            # N inside the regions (grinding_plate.yaml's suggestion)
    glide_force: float = 3.0             # N elsewhere on the plate
    # CHOSEN: a firmer hand than the default; friction would otherwise drag the pad 10+ mm behind.
    stiffness_linear: float = 2000.0
    stiffness_angular: float = 60.0


INSERTION = InsertionSetup.from_scene()
GRINDING = GrindingSetup()


# ---- small rotation helpers (w x y z quaternions) ----------------------------------------------

def quat_from_rotvec(v):
    v = np.asarray(v, float)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]]) / math.sqrt(1 + 0.25 * angle**2)
    axis = v / angle
    return np.concatenate(([math.cos(angle / 2)], math.sin(angle / 2) * axis))


def quat_multiply(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def quat_to_matrix(q):
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


# The device upright over the work, its z axis (towards the tool) pointing down: rpy (pi, 0, 0).
UPRIGHT = np.array([0.0, 1.0, 0.0, 0.0])


def device_orientation(tilt, azimuth, yaw):
    """Upright, turned by `yaw` about world z, then tilted by `tilt` so the tool axis leans
    towards the horizontal direction `azimuth` (the tool's tip moves that way)."""
    u = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    tilt_axis = np.cross(u, [0.0, 0.0, 1.0])
    q = quat_multiply(quat_from_rotvec([0.0, 0.0, yaw]), UPRIGHT)
    return quat_multiply(quat_from_rotvec(tilt * tilt_axis), q)


# ---- timing: segments, hesitations, tremor -----------------------------------------------------

def minimum_jerk(s):
    """0 -> 1 with zero velocity and acceleration at both ends (a hand's point-to-point motion)."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


@dataclasses.dataclass(frozen=True)
class Segment:
    """A rest-to-rest motion between two hand states (numpy vectors) over `duration` s."""
    start: np.ndarray
    end: np.ndarray
    duration: float
    phase: int


def split_for_hesitation(segment, fraction, pause):
    """A hesitation: the motion stops at `fraction` of the way, waits `pause` s, goes on."""
    middle = segment.start + fraction * (segment.end - segment.start)
    first = Segment(segment.start, middle, segment.duration * max(fraction, 0.3), segment.phase)
    hold = Segment(middle, middle, pause, segment.phase)
    rest = Segment(middle, segment.end, segment.duration * max(1 - fraction, 0.3), segment.phase)
    return [first, hold, rest]


class Timeline:
    """Segments one after another; `state(t)` interpolates with minimum jerk."""

    def __init__(self, segments):
        self.segments = list(segments)
        self.starts = np.cumsum([0.0] + [s.duration for s in self.segments])
        self.duration = float(self.starts[-1])

    def locate(self, t):
        i = int(np.searchsorted(self.starts, t, side="right")) - 1
        return min(max(i, 0), len(self.segments) - 1)

    def state(self, t):
        i = self.locate(t)
        seg = self.segments[i]
        s = (t - self.starts[i]) / seg.duration if seg.duration > 0 else 1.0
        return seg.start + minimum_jerk(s) * (seg.end - seg.start)

    def phase(self, t):
        return self.segments[self.locate(t)].phase


class Tremor:
    """Physiological hand tremor and drift: sums of sinusoids with random directions and phases."""

    def __init__(self, rng, position_amplitude, angle_amplitude, drift_amplitude):
        def components(count, low_hz, high_hz, amplitude):
            freqs = rng.uniform(low_hz, high_hz, count)
            phases = rng.uniform(0, 2 * math.pi, count)
            dirs = rng.normal(size=(count, 3))
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            amps = amplitude * rng.uniform(0.5, 1.0, count)
            return freqs, phases, dirs * amps[:, None]

        self._position = components(3, 3.0, 9.0, position_amplitude)
        self._angle = components(3, 3.0, 9.0, angle_amplitude)
        self._drift = components(2, 0.15, 0.5, drift_amplitude)

    @staticmethod
    def _eval(parts, t):
        freqs, phases, vectors = parts
        return np.sin(2 * math.pi * freqs * t + phases) @ vectors

    def offset(self, t):
        """(position offset in m, small rotation vector in rad) at time t."""
        return self._eval(self._position, t) + self._eval(self._drift, t), self._eval(self._angle, t)


# ---- the script --------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class HandTarget:
    """What the hand does at one instant: HDD_COMMAND's fields, and the ground-truth phase."""
    position: np.ndarray      # m, device frame origin in base_link
    orientation: np.ndarray   # w x y z
    stiffness_linear: float   # N/m
    stiffness_angular: float  # N m/rad
    phase: int
    phase_name: str


class DemonstrationScript:
    """One scripted demonstration: a timeline of hand states, a mapping of a state to a hand pose
    and phase, and tremor. Built by insertion_script / grinding_script."""

    def __init__(self, task, seed, timeline, to_pose, phase_of, phases, stiffness, tremor, info,
                 leads=(0.0, 0.0), reacts_in=()):
        self.task = task
        self.task_code = TASK_CODES[task]
        self.seed = seed
        self.phases = phases
        self.duration = timeline.duration
        self.info = info  # the random choices, for the record (index.yaml, docs)
        # The phases (indices) in which the hand gives way to what it feels (demonstration.reaction).
        self.reacts_in = frozenset(reacts_in)
        self._timeline = timeline
        self._to_pose = to_pose
        self._phase_of = phase_of
        self._stiffness = stiffness
        self._tremor = tremor
        self._leads = leads
        self.phase_changes = self._find_phase_changes()

    def phase(self, t):
        """The phase index at time t (s since the start; clamped to the script)."""
        t = min(max(t, 0.0), self.duration)
        return self._phase_of(t, self._timeline.state(t), self._timeline.phase(t))

    def sample(self, t):
        """The hand at time t: target pose (with tremor), stiffness and phase."""
        t = min(max(t, 0.0), self.duration)
        state = self._timeline.state(t)
        # The hand aims ahead of where it wants the device by the spring's lag (see hand_leads).
        position = self._to_pose(self._timeline.state(t + self._leads[0]))[0]
        orientation = self._to_pose(self._timeline.state(t + self._leads[1]))[1]
        shake, turn = self._tremor.offset(t)
        orientation = quat_multiply(quat_from_rotvec(turn), orientation)
        phase = self._phase_of(t, state, self._timeline.phase(t))
        return HandTarget(position + shake, orientation / np.linalg.norm(orientation),
                          self._stiffness[0], self._stiffness[1], phase, self.phases[phase])

    def _find_phase_changes(self):
        changes, current = [], None
        for tick in range(int(math.floor(self.duration / TICK_S)) + 1):
            t = tick * TICK_S
            phase = self.phase(t)
            if phase != current:
                changes.append((round(t, 6), phase, self.phases[phase]))
                current = phase
        return changes

    def reacts(self, phase):
        """Whether the hand reacts to the contact wrench in `phase` (an index)."""
        return phase in self.reacts_in

    def phase_intervals(self):
        """[(name, start s, end s)] in order."""
        ends = [c[0] for c in self.phase_changes[1:]] + [self.duration]
        return [(name, start, end) for (start, _, name), end in zip(self.phase_changes, ends)]


def hand_leads(mass, stiffness_linear, stiffness_angular):
    """How far ahead (s) a practised hand aims, in translation and rotation.

    The emulator pulls the device with a spring damped on the device's own velocity, critically
    (sim_bridge/src/physics.cpp, apply_hand): a target moving at speed v is followed v 2 sqrt(m/k)
    behind, and likewise in rotation with the device's inertia. Rotating the peg upright at
    0.4 rad/s would swing its tip 3 mm off at the end of the 0.2 m tool; aiming the target that
    much ahead in time removes the lag. The inertia is the emulator's: a rod of 0.3 m and 30 mm
    radius of the device's mass, about its largest axis.
    """
    inertia = mass * (3 * 0.03**2 + 0.3**2) / 12
    return (2 * math.sqrt(mass / stiffness_linear), 2 * math.sqrt(inertia / stiffness_angular))


def _check_seed(seed):
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
        raise ScriptError("seed %r: give a whole number 0-%d" % (seed, MAX_SEED))
    return int(seed)


def _durations(rng, nominal, speed):
    """Per-segment durations: the demonstration's speed, and each segment jittered by +-15 %."""
    return [d / speed * rng.uniform(0.85, 1.15) for d in nominal]


def _add_hesitations(rng, segments, candidates, max_count):
    """Split up to `max_count` of the segments at indices `candidates` with a pause."""
    count = int(rng.integers(0, max_count + 1))
    chosen = set(int(i) for i in rng.choice(candidates, size=count, replace=False)) if count else set()
    out = []
    for i, seg in enumerate(segments):
        if i in chosen:
            out.extend(split_for_hesitation(seg, rng.uniform(0.3, 0.7), rng.uniform(0.15, 0.5)))
        else:
            out.append(seg)
    return out, sorted(chosen)


# ---- peg-hole insertion (Fig. 5.8) -------------------------------------------------------------
# Hand state: [corner x, y, z, tilt, yaw, aim]. The "corner" is the peg tip's lowest rim point, on
# the side away from which the tool leans; the approach sets it down on the entrance face and the
# alignment turns the peg upright about it, so it is the natural coordinate of a human's motion.
# `aim` (0..1) is how much of the hand's aiming error is in: none while the eye guides the peg
# onto the entrance, all of it once the peg is in the hole and the hand goes by feel.

# A person straightening a 25 mm peg in its hole aims off by a fraction of a millimetre and a
# degree or so; the hand feels the contact this makes and gives way to it (demonstration.reaction).
# CHOSEN to cover the robot's default reproduction starts (tools/workcell reproduce: up to 0.2 mm
# and 1 deg). At the H7/h7 fit an aim beyond about 1.3 deg off jams the peg where the reaction
# does not free it: of the first set's failed attempts, aiming up to 2 deg, 37 of 38 aimed
# 1.3-2.0 deg off, and none of the 56 that went in more than 1.47 deg.
MAX_AIM_OFFSET = 0.0006             # m, the tip off the hole's axis
MAX_AIM_TILT = math.radians(1.2)    # rad, the peg's axis off the vertical
# The hand reacts to what it feels while it aligns and inserts the peg (not while it approaches
# by eye, nor at rest at the end).
INSERTION_REACTS_IN = (INSERTION_PHASES.index("align"), INSERTION_PHASES.index("insert"))

# How deep the tip is when the hand has turned the peg upright, before it goes in by feel.
UPRIGHT_DEPTH = 0.0003  # m

def insertion_script(seed, setup=INSERTION):
    seed = _check_seed(seed)
    rng = np.random.default_rng([seed, 0])
    g = setup
    axis = np.array([g.hole_axis[0], g.hole_axis[1], 0.0])
    azimuth = rng.uniform(0, 2 * math.pi)       # the direction the tool leans
    u = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    tilt = math.radians(rng.uniform(12.0, 20.0))
    yaw = math.radians(rng.uniform(-25.0, 25.0))
    speed = rng.uniform(0.75, 1.35)
    offset_angle = rng.uniform(0, 2 * math.pi)
    offset = rng.uniform(0.010, 0.030) * np.array([math.cos(offset_angle), math.sin(offset_angle), 0])
    via_height = rng.uniform(0.020, 0.040)      # the corner above the entrance, on the way
    hover_height = rng.uniform(0.002, 0.005)    # ... and just before it goes down to touch
    # Where the corner touches down: on the entrance face, just beyond the hole's edge, so the
    # tilted tip hangs over the hole (its footprint, 2 r cos(tilt) wide, fits inside it). Not
    # closer than 1 mm: the emulator misses rim-on-edge contacts within about 0.5 mm of the edge.
    beyond = rng.uniform(0.0010, 0.0020)
    touch_push = rng.uniform(1.0, 3.0)          # N pressed on the entrance edge
    align_depth = rng.uniform(0.002, 0.004)     # tip below the entrance when upright
    slide_tilt = tilt * rng.uniform(0.3, 0.45)  # the tilt left when the corner passes the edge
    insert_push = rng.uniform(4.0, 8.0)         # N pushed at the bottom
    k = g.stiffness_linear

    def corner_for_tip(tip, tilt_now):
        """The lowest rim point of a tip centred at `tip` with the tool leaning by `tilt_now`."""
        e1 = math.cos(tilt_now) * u + math.sin(tilt_now) * np.array([0, 0, 1.0])
        return tip - g.peg_radius * e1

    rest_tip = np.array(g.rest_position) - np.array([0, 0, g.tip_offset])
    on_axis = axis
    wall_point = axis - (g.hole_radius + beyond) * u
    by_eye, by_feel = 0.0, 1.0   # the aim component of the state
    states = {
        "rest": np.concatenate((corner_for_tip(rest_tip, 0.0), [0.0, 0.0, by_eye])),
        "via": np.concatenate((wall_point + offset + [0, 0, g.entrance_z + via_height], [tilt, yaw, by_eye])),
        # Over the hole first, then straight down: coming in sideways would land on the rim.
        "hover": np.concatenate((wall_point + [0, 0, g.entrance_z + hover_height], [tilt, yaw, by_eye])),
        "touch": np.concatenate((wall_point + [0, 0, g.entrance_z - touch_push / k], [tilt, yaw, by_eye])),
        # Rotating upright, the hand first eases off (no push, so no friction on the face) and
        # slides the corner over the edge into the hole, then straightens the peg into it.
        "sliding": np.concatenate((axis - (g.hole_radius - 0.0006) * u + [0, 0, g.entrance_z + 0.0003],
                                   [slide_tilt, yaw, by_eye])),
        # Upright while the tip is barely in: at the H7/h7 fit a peg 1 mm deep can lean by
        # about 2 degrees (0.03 mm of play over the depth), so the hand straightens it first.
        "upright": np.concatenate((corner_for_tip(on_axis + [0, 0, g.entrance_z - UPRIGHT_DEPTH], 0.0),
                                   [0.0, yaw, by_eye])),
        "aligned": np.concatenate((corner_for_tip(on_axis + [0, 0, g.entrance_z - align_depth], 0.0),
                                   [0.0, yaw, by_feel])),
        "pushed": np.concatenate((corner_for_tip(on_axis + [0, 0, g.bottom_z - insert_push / k], 0.0),
                                  [0.0, yaw, by_feel])),
        "resting": np.concatenate((corner_for_tip(on_axis + [0, 0, g.bottom_z - 0.5 / k], 0.0),
                                   [0.0, yaw, by_feel])),
    }
    # Nominal durations at speed 1: Fig. 5.8's approach 2 s, rotation 1.5 s, insertion 1.7 s.
    plan = [("rest", "rest", 0.3, 0), ("rest", "via", 0.8, 0), ("via", "hover", 0.5, 0),
            ("hover", "touch", 0.5, 0), ("touch", "sliding", 0.8, 1), ("sliding", "upright", 0.5, 1),
            ("upright", "aligned", 0.3, 1), ("aligned", "pushed", 1.7, 2),
            ("pushed", "resting", 0.4, 3), ("resting", "resting", 0.8, 3)]
    durations = _durations(rng, [p[2] for p in plan], speed)
    segments = [Segment(states[a], states[b], d, phase) for (a, b, _, phase), d in zip(plan, durations)]
    segments, hesitant = _add_hesitations(rng, segments, candidates=[1, 2, 3, 7], max_count=2)
    tremor = Tremor(rng, position_amplitude=rng.uniform(0.05e-3, 0.12e-3),
                    angle_amplitude=math.radians(0.03), drift_amplitude=rng.uniform(0.05e-3, 0.15e-3))
    # Drawn after everything else, so that a seed's other choices are what they were before the
    # hand aimed imperfectly. Offsets uniform over the disc, tilts uniform in angle.
    aim_direction = rng.uniform(0, 2 * math.pi)
    aim_offset = MAX_AIM_OFFSET * math.sqrt(rng.uniform()) * np.array([math.cos(aim_direction),
                                                                        math.sin(aim_direction), 0.0])
    aim_tilt = rng.uniform(0.0, MAX_AIM_TILT)
    aim_tilt_direction = rng.uniform(0, 2 * math.pi)
    # The rotation that leans the tool axis (pointing down) by aim_tilt towards aim_tilt_direction.
    aim_axis = np.cross([math.cos(aim_tilt_direction), math.sin(aim_tilt_direction), 0.0], [0.0, 0.0, 1.0])

    def to_pose(state):
        corner, tilt_now, yaw_now, aim = state[:3], state[3], state[4], state[5]
        # The device's centre of mass hangs below the hand on the tool axis and pulls the tilt back
        # by m g c sin(tilt) / k_rot (0.2 deg at 14 deg); the hand leans that much more, as a
        # person who watches the peg would.
        sag = g.mass * GRAVITY * g.com_offset * math.sin(tilt_now) / g.stiffness_angular
        tip = corner + g.peg_radius * (math.cos(tilt_now) * u + math.sin(tilt_now) * np.array([0, 0, 1.0]))
        orientation = device_orientation(tilt_now + sag, azimuth, yaw_now)
        tool_axis = quat_to_matrix(device_orientation(tilt_now, azimuth, yaw_now))[:, 2]
        if aim > 0:  # the aiming error turns the peg about its tip and moves the tip
            turn = quat_from_rotvec(aim * aim_tilt * aim_axis)
            tool_axis = quat_to_matrix(turn) @ tool_axis
            orientation = quat_multiply(turn, orientation)
            tip = tip + aim * aim_offset
        return tip - g.tip_offset * tool_axis, orientation

    info = {"speed": speed, "tilt_deg": math.degrees(tilt), "tilt_azimuth_deg": math.degrees(azimuth),
            "yaw_deg": math.degrees(yaw), "approach_offset_mm": 1e3 * float(np.linalg.norm(offset)),
            "touch_push_n": touch_push, "insert_push_n": insert_push,
            "hesitations": len(hesitant), "aim_offset_mm": 1e3 * float(np.linalg.norm(aim_offset)),
            "aim_tilt_deg": math.degrees(aim_tilt)}
    return DemonstrationScript("insertion", seed, Timeline(segments), to_pose,
                               lambda t, state, phase: phase, INSERTION_PHASES,
                               (g.stiffness_linear, g.stiffness_angular), tremor, info,
                               hand_leads(g.mass, g.stiffness_linear, g.stiffness_angular),
                               reacts_in=INSERTION_REACTS_IN)


# ---- grinding (Figs. 5.12-5.13) ----------------------------------------------------------------
# Hand state: [pad x, y, clearance above the plate, contact 0..1, yaw]. In contact the hand aims
# below the surface by force / stiffness, the force it means to press with at that place.

def press_weight(xy, setup=GRINDING):
    """1 inside a press region, 0 away from both, a smooth 10 mm ramp at the rim."""
    d = min(math.dist(xy, c) for c in setup.regions)
    ramp = 0.005
    s = min(max((setup.region_radius + ramp - d) / (2 * ramp), 0.0), 1.0)
    return s * s * (3 - 2 * s)


def grinding_script(seed, setup=GRINDING):
    seed = _check_seed(seed)
    rng = np.random.default_rng([seed, 1])
    g = setup
    center = np.array(g.plate_center)
    # Keep the whole pad on the plate, 5 mm in from the edges.
    reach = np.array(g.plate_half_size) - g.pad_radius - 0.005
    speed = rng.uniform(0.75, 1.3)
    yaw = math.radians(rng.uniform(-30.0, 30.0))
    press = g.press_force * rng.uniform(0.9, 1.1)
    glide = g.glide_force * rng.uniform(0.8, 1.2)
    k = g.stiffness_linear
    diagonal = np.array([g.regions[1][0] - g.regions[0][0], g.regions[1][1] - g.regions[0][1]])
    diagonal /= np.linalg.norm(diagonal)
    extent = min(reach / np.abs(diagonal))  # along the diagonal, within reach
    ends = [center - extent * rng.uniform(0.9, 1.0) * diagonal,
            center + extent * rng.uniform(0.9, 1.0) * diagonal]
    if rng.random() < 0.5:
        ends.reverse()
    # After the diagonal: strokes along x at spread-out y values, back and forth.
    strokes = int(rng.integers(2, 4))
    ys = np.sort(rng.uniform(-reach[1], reach[1], strokes) * 0.9)
    if ends[1][1] > 0:
        ys = ys[::-1]
    path = [ends[0], ends[1]]
    x_side = 1 if ends[1][0] > center[0] else -1
    for y in ys:
        path.append(np.array([center[0] + x_side * reach[0] * rng.uniform(0.85, 1.0), y]))
        x_side = -x_side
        path.append(np.array([center[0] + x_side * reach[0] * rng.uniform(0.85, 1.0), y]))

    def state(xy, clearance, contact):
        return np.array([xy[0], xy[1], clearance, contact, yaw])

    rest_xy = np.array(g.rest_position[:2])
    rest_clearance = g.rest_position[2] - g.face_offset - g.plate_top_z
    hover = rng.uniform(0.010, 0.020)
    plan = [(state(rest_xy, rest_clearance, 0.0), state(rest_xy, rest_clearance, 0.0), 0.3),
            (state(rest_xy, rest_clearance, 0.0), state(path[0], hover, 0.0), 1.0),
            (state(path[0], hover, 0.0), state(path[0], 0.0, 1.0), 0.8)]
    approach_count = len(plan)
    stroke_speed = rng.uniform(0.08, 0.11)  # m/s, mean over a stroke at speed 1
    for a, b in zip(path[:-1], path[1:]):
        plan.append((state(a, 0.0, 1.0), state(b, 0.0, 1.0), max(0.4, np.linalg.norm(b - a) / stroke_speed)))
    grind_count = len(plan) - approach_count
    lift_height = rng.uniform(0.020, 0.035)
    plan += [(state(path[-1], 0.0, 1.0), state(path[-1], lift_height, 0.0), 0.6),
             (state(path[-1], lift_height, 0.0), state(path[-1], lift_height, 0.0), 0.5)]
    durations = _durations(rng, [p[2] for p in plan], speed)
    phase_of_segment = [0] * approach_count + [1] * grind_count + [3, 3]
    segments = [Segment(a, b, d, p) for (a, b, _), d, p in zip(plan, durations, phase_of_segment)]
    grind_indices = list(range(approach_count, approach_count + grind_count))
    segments, hesitant = _add_hesitations(rng, segments, candidates=[1] + grind_indices, max_count=2)
    tremor = Tremor(rng, position_amplitude=rng.uniform(0.05e-3, 0.15e-3),
                    angle_amplitude=math.radians(0.03), drift_amplitude=rng.uniform(0.1e-3, 0.3e-3))
    q_yaw = device_orientation(0.0, 0.0, yaw)

    def intended_force(xy):
        return glide + (press - glide) * press_weight(xy, g)

    def to_pose(st):
        xy, clearance, contact = st[:2], st[2], st[3]
        face_z = g.plate_top_z + clearance - contact * intended_force(xy) / k
        return np.array([xy[0], xy[1], face_z + g.face_offset]), q_yaw

    def phase_of(t, st, segment_phase):
        if segment_phase != 1:
            return segment_phase
        return 2 if press_weight(st[:2], g) >= 0.5 else 1

    info = {"speed": speed, "yaw_deg": math.degrees(yaw), "press_force_n": press,
            "glide_force_n": glide, "strokes": strokes + 1, "hesitations": len(hesitant),
            "diagonal_from": [round(float(v), 4) for v in ends[0]]}
    return DemonstrationScript("grinding", seed, Timeline(segments), to_pose, phase_of,
                               GRINDING_PHASES, (g.stiffness_linear, g.stiffness_angular), tremor, info,
                               hand_leads(g.mass, g.stiffness_linear, g.stiffness_angular))


def make_script(task, seed):
    """The script of `task` ('insertion' or 'grinding') for `seed`."""
    if task == "insertion":
        return insertion_script(seed)
    if task == "grinding":
        return grinding_script(seed)
    raise ScriptError("unknown task %r (the tasks: %s)" % (task, ", ".join(TASKS)))
