"""The skill learning process of remote lead-through teaching (thesis 5.3, Fig. 5.2): from the
logged demonstrations to the skill model rt_controller evaluates.

    demos = read_demonstration_set("demos", "insertion")          # index.yaml + the logs
    result = learn_insertion(demos, reference=0)                   # DTW, SVM + Algorithm 1, GMR
    result.model.save("peg.skill.yaml")

Stages, each a function of arrays: reading (motion capture and wrench binned onto one grid of
simulated time, the device's weight and inertia taken out, the contact wrench and the twist at
the TCP in tool axes), synchronisation (DTW, (5.1)-(5.6)), decomposition (the SVM classifier and
Algorithm 1, scored against the ground truth), regression (GMM/GMR with BIC, (5.14)-(5.17)).
`tools/workcell learn` (workcell.cli.learn) wires them to files, a progress bar and LCM; each
stage and why it is so: docs/learning.md. Bad input raises LearnError naming the file; nothing
is written until the model is complete.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from scipy.signal import savgol_filter

from workcell import paths

from .decomposition import ActionDecomposer, labels_from_splits
from .dtw import Synchronisation, synchronise
from .gmr import GmrSkill
from .skill_model import SkillModel, SkillModelError

TASKS = ("insertion", "grinding")
RATE_HZ = 100.0
INSERTION_ACTIONS = ("approach", "align", "insert", "complete")
# The target action whose samples train the insertion skill: pushing the peg down the hole ("the
# action segments of the insertion", thesis 5.4). Approaching and resting are the robot's own
# business. In the align action the demonstrator's hand reacts too, but its motion is the script's
# large turn upright (12-20 deg at up to 20 deg/s) with the hand eased off, almost no contact
# force: learned with it, models turned the robot's peg whenever it felt a small wrench and tilted
# it further (docs/learning.md). In the insert action the lateral and angular velocity is the hand
# giving way to the walls (demonstration.reaction): wrench -> corrective twist.
SKILL_ACTIONS = ("insert",)
WRENCH_NAMES = ("fx", "fy", "fz", "tx", "ty", "tz")
TWIST_NAMES = ("vx", "vy", "vz", "wx", "wy", "wz")
GRINDING_NAMES = ("x", "y", "fz")
SYNC_CHANNELS = ("x", "y", "z", "angle_x", "angle_y", "angle_z", "fx", "fy", "fz", "tx", "ty", "tz")
GRAVITY = 9.81
DECOMPOSITION_WINDOW_S = 0.5
# The classifier reads the synchronised channels that do not depend on the directions a
# demonstration happens to take (the lean of the peg, the approach, the yaw): the TCP's height,
# the tool axis' angle to the vertical and the axial force. The actions differ in these; with few
# labelled demonstrations the direction-dependent channels mislead it (3 labelled: mean split
# error 75 samples with all 12 channels, 5 with these three).
DECOMPOSITION_CHANNELS = tuple(SYNC_CHANNELS.index(c) for c in ("z", "angle_z", "fz"))
EM_SAMPLE_STEP = 2
BIC_PATIENCE = 2
GRINDING_REG_COVAR = 3e-3
EM_TOLERANCE = 1e-3   # scikit-learn's default: the change of the mean log-likelihood per sample
# Grinding samples count as "in contact" above this pressing force (N).
CONTACT_FORCE_N = 1.0


class LearnError(Exception):
    """Bad input: the message names the file or the demonstration and what is wrong with it."""


# ---- the demonstration device ------------------------------------------------------------------

# The emulator's device is a rod-like body of 0.3 m and 30 mm radius (sim_bridge/src/physics.cpp,
# add_hdd); a real one's inertia would come from its CAD model, like its mass.
HDD_ROD_LENGTH = 0.3
HDD_ROD_RADIUS = 0.03


@dataclasses.dataclass(frozen=True)
class Device:
    """What the learner must know of the HDD: its weight and inertia (in every HDD_WRENCH reading,
    with the contact) and where the tool centre point is in the device (= F/T sensing) frame."""
    mass: float                  # kg
    com: np.ndarray              # (3,) m, device frame
    tcp_offset: np.ndarray       # (3,) m, the TCP in the device frame
    inertia: np.ndarray          # (3,) kg m^2, principal moments about the centre of mass, device axes

    @staticmethod
    def rod_inertia(mass: float) -> np.ndarray:
        lateral = mass * (3 * HDD_ROD_RADIUS ** 2 + HDD_ROD_LENGTH ** 2) / 12
        return np.array([lateral, lateral, mass * HDD_ROD_RADIUS ** 2 / 2])


def robot_tcp_offset() -> np.ndarray:
    """The TCP in the F/T sensing frame of the robot (URDF ft_sensor -> tcp): the device's TCP."""
    from workcell import _core
    robot = _core.Robot()
    q = np.zeros(6)
    T = np.linalg.inv(robot.frame_pose(q, "ft_sensor")) @ robot.frame_pose(q, "tcp")
    if not np.allclose(T[:3, :3], np.eye(3), atol=1e-9):
        raise LearnError("the robot's TCP frame is turned against its F/T sensing frame: the demonstration "
                         "device's frame no longer matches the robot's tool frame")
    return T[:3, 3].copy()


def device_from_scene(scene_file: Path) -> Device:
    """The HDD of a demonstration scene (its `hdd:` block, docs/scenes.md), read by the emulator's
    own scene loader (workcell.scene)."""
    from workcell import scene
    try:
        hdd = scene.load(scene_file).raw.get("hdd") or {}
    except scene.SceneError as e:
        raise LearnError(f"{scene_file}: {e}") from None
    if not hdd.get("present"):
        raise LearnError(f"{scene_file}: no 'hdd' block with the device's mass: not a demonstration scene")
    mass = float(hdd["mass"])
    com = np.array(hdd["com"], dtype=float)
    return Device(mass=mass, com=com, tcp_offset=robot_tcp_offset(), inertia=Device.rod_inertia(mass))


# ---- the demonstration set ---------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class DemoEntry:
    path: Path
    task: str
    number: int
    labelled: bool


# What index.yaml says for people (workcell.demonstration.generate writes it), beside what the
# learner reads: known, so that a misspelt field of either is refused.
INDEX_NOTES = ("generator", "created", "base_seed", "channels", "phases", "labelled", "max_speed", "checked",
               "failed_attempts")
ENTRY_NOTES = ("seed", "duration", "attempts", "wall_time", "max_speed", "checks")


def read_index(folder) -> tuple[dict, list[DemoEntry]]:
    """index.yaml of a demonstration set (tools/workcell demonstrate): {"scenes": {task: path}} and
    the entries; strictly (workcell.config), errors as LearnError naming file, line and field."""
    from workcell import config
    folder = Path(folder)
    index = folder / "index.yaml"
    if not folder.is_dir():
        raise LearnError(f"--demos {folder}: no such folder")
    if not index.exists():
        raise LearnError(f"{index}: missing: {folder} is not a demonstration set "
                         "(make one with tools/workcell demonstrate --out DIR)")
    try:
        doc = config.load(index)
        if not doc.has("demonstrations"):
            raise LearnError(f"{index}: no 'demonstrations' list: not a demonstration set index")
        for key in INDEX_NOTES:
            doc.raw(key, None)
        scenes = doc.section("scenes", None)
        header = {"scenes": {} if scenes is None else {task: scenes.text(task) for task in scenes.keys()}}
        entries = []
        for k, e in enumerate(doc.sections("demonstrations")):
            for key in ENTRY_NOTES:
                e.raw(key, None)
            entries.append(DemoEntry(path=folder / e.text("file"), task=e.text("task"),
                                     number=e.integer("demonstration", k), labelled=e.boolean("labelled", False)))
        doc.finish()
    except config.ConfigError as e:
        raise LearnError(str(e)) from None
    return header, entries


def scene_of(header: dict, task: str, index_path: Path) -> Path:
    scenes = header.get("scenes") or {}
    if task not in scenes:
        raise LearnError(f"{index_path}: no scene listed for task {task} (scenes: {dict(scenes)})")
    return paths.ROOT / scenes[task]


# ---- one demonstration ---------------------------------------------------------------------------

@dataclasses.dataclass(eq=False)
class Demonstration:
    """One demonstration on a uniform grid of simulated time, in the robot's terms."""
    name: str                     # the log's file name
    task: str
    labelled: bool
    times: np.ndarray             # (n,) s since the first motion-capture frame
    tcp_position: np.ndarray      # (n, 3) base_link
    tcp_rotation: np.ndarray      # (n, 3, 3) tool axes in base_link
    wrench_tool: np.ndarray       # (n, 6) contact wrench at the TCP, tool axes: what the environment exerts
    twist_tool: np.ndarray        # (n, 6) TCP velocity [v; w], tool axes
    contact_wrench_base: np.ndarray  # (n, 6) the same contact wrench in base axes (at the TCP)
    entry: DemoEntry
    start_s: float                # simulated time of the first sample
    device: str                   # what recorded it: the tracked body and its marker count
    phase_starts: np.ndarray | None = None  # (k,) s since start_s, ground truth; read by load_labels()

    def __len__(self):
        return len(self.times)

    @property
    def rate(self) -> float:
        return 1.0 / (self.times[1] - self.times[0])

    def sync_channels(self) -> np.ndarray:
        """Motion and force for DTW and the classifier: TCP position, the tool axis' direction
        angles to the base axes (Fig. 5.8), contact force and torque in base axes. (n, 12)."""
        angles = np.arccos(np.clip(self.tcp_rotation[:, :, 2], -1.0, 1.0))
        return np.hstack([self.tcp_position, angles, self.contact_wrench_base])

    def load_labels(self) -> "Demonstration":
        """Read the ground truth (DEMO_PHASE): for the labelled training demonstrations, and for the
        others only once they have been decomposed, to score the split points."""
        self.phase_starts = read_phase_starts(self.entry, self.start_s)
        return self

    def split_samples(self) -> np.ndarray:
        """The ground-truth split points as sample indices: the first sample of each phase after
        the first."""
        if self.phase_starts is None:
            raise LearnError(f"{self.name}: no phase labels read")
        return np.searchsorted(self.times, self.phase_starts[1:] - 0.5 / self.rate)


def _columns(path: Path, wanted: dict) -> dict:
    """Fields of the demonstration channels as numpy columns (workcell.logfile.read_columns, by the
    types the log carries, checked by name: a demonstration recorded before a type changed still
    reads); a truncated, corrupt or foreign log and missing channels as LearnError."""
    from workcell import logfile
    types = {"HDD_MOCAP": "mocap_t", "HDD_WRENCH": "wrench_t", "DEMO_PHASE": "phase_label_t"}
    try:
        columns = logfile.read_columns(path, wanted, types={c: types[c] for c in wanted})
    except logfile.LogError as e:
        again = ": record the demonstration again" if "truncated" in str(e) or "no valid event" in str(e) else ""
        raise LearnError(f"{e}{again}") from None
    for channel, fields in columns.items():
        if len(fields["utime"]) < 2:
            raise LearnError(f"{path}: {len(fields['utime'])} message(s) on {channel}; the demonstrator's log has "
                             "thousands")
    return columns


def _bins(stamps: np.ndarray, grid: np.ndarray, rate: float) -> np.ndarray:
    """For each sample time, the bin [t - 0.5/rate, t + 0.5/rate) it falls in (-1 outside)."""
    index = np.floor((stamps - grid[0]) * rate + 0.5).astype(np.int64)
    index[(index < 0) | (index >= len(grid))] = -1
    return index


def _bin_mean(values: np.ndarray, index: np.ndarray, n: int, what: str, path: Path) -> np.ndarray:
    """Mean of the values in each bin; empty bins (lost data) interpolated from their neighbours."""
    keep = index >= 0
    flat = values.reshape(len(values), -1)[keep]
    counts = np.bincount(index[keep], minlength=n).astype(float)
    sums = np.zeros((n, flat.shape[1]))
    np.add.at(sums, index[keep], flat)
    have = counts > 0
    if have.sum() < 0.9 * n:
        raise LearnError(f"{path}: {what} covers only {100 * have.mean():.0f} % of the demonstration: data lost")
    out = sums[have] / counts[have][:, None]
    samples = np.flatnonzero(have)
    full = np.stack([np.interp(np.arange(n), samples, out[:, j]) for j in range(out.shape[1])], axis=1)
    return full.reshape((n,) + values.shape[1:])


def quaternions_to_matrices(q: np.ndarray) -> np.ndarray:
    """(n, 4) w x y z -> (n, 3, 3)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)], axis=1)


def _orthonormalise(M: np.ndarray) -> np.ndarray:
    """The nearest rotations to averaged rotation matrices (SVD)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.ones((len(M), 3))
    D[:, 2] = np.sign(np.linalg.det(U @ Vt))
    return U @ (D[:, :, None] * Vt)


def angular_velocity(R: np.ndarray, dt: float) -> np.ndarray:
    """World-axes angular velocity of a rotation series, central differences: (n, 3)."""
    n = len(R)
    nxt, prv = np.minimum(np.arange(n) + 1, n - 1), np.maximum(np.arange(n) - 1, 0)
    span = (nxt - prv) * dt
    dR = np.einsum("nij,nkj->nik", R[nxt], R[prv])   # R_next R_prev^T
    # Rotation vector of each (small) relative rotation.
    cos = np.clip((np.trace(dR, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.stack([dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0], dR[:, 1, 0] - dR[:, 0, 1]], axis=1)
    scale = np.where(angle > 1e-9, angle / np.maximum(2 * np.sin(angle), 1e-300), 0.5)
    return axis * scale[:, None] / span[:, None]


def inertial_wrench(device: Device, R: np.ndarray, origin: np.ndarray, omega: np.ndarray, window: int,
                    dt: float) -> np.ndarray:
    """What accelerating the device adds to the reading, in device axes about its origin: the
    reading is m (g - a) - I alpha - c x m a + contact (the hand holds the device above the sensor),
    so m a and I alpha + c x m a are added back. a: the centre of mass's acceleration, alpha the
    angular acceleration, both Savitzky-Golay derivatives of the binned motion capture."""
    com = origin + np.einsum("nij,j->ni", R, device.com)
    a = savgol_filter(com, window, 2, deriv=2, delta=dt, axis=0, mode="interp")
    alpha = savgol_filter(omega, window, 2, deriv=1, delta=dt, axis=0, mode="interp")
    a_dev = np.einsum("nji,nj->ni", R, a)
    alpha_dev = np.einsum("nji,nj->ni", R, alpha)
    omega_dev = np.einsum("nji,nj->ni", R, omega)
    I = device.inertia
    euler = I * alpha_dev + np.cross(omega_dev, I * omega_dev)
    return np.hstack([device.mass * a_dev, euler + np.cross(device.com, device.mass * a_dev)])


def read_demonstration(entry: DemoEntry, device: Device, rate: float = RATE_HZ) -> Demonstration:
    """One demonstration log on a `rate` Hz grid (module docstring, stage 1). DEMO_PHASE is read
    here only for a labelled demonstration."""
    path = entry.path
    if not path.exists():
        raise LearnError(f"{path}: listed in index.yaml but missing")
    if path.stat().st_size == 0:
        raise LearnError(f"{path}: empty log")
    columns = _columns(path, {"HDD_MOCAP": ["utime", "body_pose.position", "body_pose.orientation", "body",
                                            "num_markers"],
                              "HDD_WRENCH": ["utime", "force", "torque", "frame"]})
    mocap, wrench = columns["HDD_MOCAP"], columns["HDD_WRENCH"]
    frames = set(wrench["frame"])
    if frames != {"hdd"}:
        raise LearnError(f"{path}: HDD_WRENCH is in frame(s) {', '.join(sorted(frames))}, not the device's 'hdd'")
    mocap_t = mocap["utime"] * 1e-6
    wrench_t = wrench["utime"] * 1e-6
    start, end = mocap_t[0], min(mocap_t[-1], wrench_t[-1])
    n = int(math.floor((end - start) * rate)) + 1
    if n < 2 * rate * 0.5:
        raise LearnError(f"{path}: only {end - start:.3f} s of motion capture and wrench together")
    grid = start + np.arange(n) / rate
    R_frames = quaternions_to_matrices(mocap["body_pose.orientation"])
    mocap_bins = _bins(mocap_t, grid, rate)
    position = _bin_mean(mocap["body_pose.position"], mocap_bins, n, "motion capture", path)
    R = _orthonormalise(_bin_mean(R_frames, mocap_bins, n, "motion capture", path))
    dt = 1.0 / rate
    window = max(5, int(round(0.09 * rate)) | 1)  # ~90 ms: the binned pose still carries mm/10 noise
    w_base = savgol_filter(angular_velocity(R, dt), window, 2, axis=0, mode="interp")
    inertial = inertial_wrench(device, R, position, w_base, window, dt)   # (n, 6) device axes
    # Per reading: the weight out with the nearest frame's orientation, the inertia of its bin.
    nearest = np.clip(np.searchsorted(mocap_t, wrench_t), 0, len(mocap_t) - 1)
    weight_dev = np.einsum("nji,j->ni", R_frames[nearest], np.array([0.0, 0.0, -device.mass * GRAVITY]))
    wrench_bins = _bins(wrench_t, grid, rate)
    in_bin = np.clip(wrench_bins, 0, n - 1)
    force = wrench["force"] - weight_dev + inertial[in_bin, :3]
    torque = wrench["torque"] - np.cross(device.com, weight_dev) + inertial[in_bin, 3:]
    # What the environment exerts on the tool (the sensor reads what the tool transmits: with the
    # weight and inertia out, the contact), torque about the TCP: tau_tcp = tau_s + (p_s - p_tcp) x f.
    torque_at_tcp = torque + np.cross(-device.tcp_offset, force)
    force = _bin_mean(force, wrench_bins, n, "the wrench", path)
    torque_tcp = _bin_mean(torque_at_tcp, wrench_bins, n, "the wrench", path)
    wrench_tool = np.hstack([force, torque_tcp])
    tcp = position + np.einsum("nij,j->ni", R, device.tcp_offset)
    wrench_base = np.hstack([np.einsum("nij,nj->ni", R, force), np.einsum("nij,nj->ni", R, torque_tcp)])
    v_base = savgol_filter(tcp, window, 2, deriv=1, delta=dt, axis=0, mode="interp")
    twist_tool = np.hstack([np.einsum("nji,nj->ni", R, v_base), np.einsum("nji,nj->ni", R, w_base)])
    demo = Demonstration(name=path.name, task=entry.task, labelled=entry.labelled, times=grid - start,
                         tcp_position=tcp, tcp_rotation=R, wrench_tool=wrench_tool,
                         twist_tool=twist_tool,
                         contact_wrench_base=wrench_base, entry=entry, start_s=float(start),
                         device=", ".join(sorted({f"{body} with {markers} markers" for body, markers in
                                                  zip(mocap["body"], mocap["num_markers"])})))
    if entry.labelled:
        demo.load_labels()
    return demo


def read_demonstration_set(folder, task: str, *, skip_bad: bool = False,
                           stage: Callable[[str], None] = lambda name: None,
                           on_file: Callable[[], None] = lambda: None,
                           on_skip: Callable[[str], None] = lambda reason: None) -> list[Demonstration]:
    """The `task` demonstrations of a set (index.yaml and its logs), read (DEMO_PHASE only for the
    labelled ones). A log that cannot be read raises LearnError, or with `skip_bad` is left out and
    its reason given to `on_skip`; `stage` and `on_file` report progress."""
    folder = Path(folder)
    header, entries = read_index(folder)
    entries = [e for e in entries if e.task == task]
    if not entries:
        raise LearnError(f"{folder / 'index.yaml'} lists no {task} demonstrations")
    device = device_from_scene(scene_of(header, task, folder / "index.yaml"))
    demos = []
    stage(f"reading {len(entries)} demonstrations")
    for entry in entries:
        try:
            demos.append(read_demonstration(entry, device))
        except LearnError as e:
            if not skip_bad:
                raise
            on_skip(str(e))
        on_file()
    if not demos:
        raise LearnError(f"no {task} demonstration in {folder} could be read")
    return demos


def next_seq(model_file: Path, name: str) -> int:
    """The version of a new model of skill `name` to be saved as `model_file`: one more than the
    model it replaces, if that is the same skill, else 0."""
    try:
        old = SkillModel.load(model_file)
    except SkillModelError:
        return 0
    return old.seq + 1 if old.name == name else 0


def read_phase_starts(entry: DemoEntry, start_s: float) -> np.ndarray:
    """The ground truth: the simulated times (s, from start_s) at which each phase began."""
    phases = _columns(entry.path, {"DEMO_PHASE": ["utime", "phase", "phase_name"]})["DEMO_PHASE"]
    starts = sorted({(int(u), int(p), str(name)) for u, p, name in
                     zip(phases["utime"], phases["phase"], phases["phase_name"])})
    names = [name for _, _, name in starts]
    if entry.task == "insertion" and names != list(INSERTION_ACTIONS):
        raise LearnError(f"{entry.path}: DEMO_PHASE gives {' > '.join(names)}, not the insertion's "
                         f"{' > '.join(INSERTION_ACTIONS)}")
    return np.array([u * 1e-6 - start_s for u, _, _ in starts])


# ---- the insertion ------------------------------------------------------------------------------

@dataclasses.dataclass
class SplitScore:
    """Split-point errors of the decomposed demonstrations against their ground truth."""
    errors_samples: np.ndarray   # (demonstrations, k - 1), predicted - true, in samples of rate Hz
    rate: float

    @property
    def mean_samples(self) -> float:
        return float(np.mean(np.abs(self.errors_samples)))

    @property
    def max_samples(self) -> float:
        return float(np.max(np.abs(self.errors_samples)))

    @property
    def mean_s(self) -> float:
        return self.mean_samples / self.rate

    @property
    def max_s(self) -> float:
        return self.max_samples / self.rate

    def per_split(self) -> np.ndarray:
        """Mean |error| per split point, samples."""
        return np.mean(np.abs(self.errors_samples), axis=0)


@dataclasses.dataclass
class InsertionResult:
    demonstrations: list
    sync: Synchronisation
    decomposer: ActionDecomposer
    splits: list                  # per demonstration: its k - 1 split points (own samples)
    predicted: list               # indices of the demonstrations that were decomposed by the SVM
    score: SplitScore | None
    skill: GmrSkill
    model: SkillModel
    training_samples: int
    r2: np.ndarray | None = None  # (6,) per twist axis: how much of the demonstrated twist the model explains


def explained_variance(skill: GmrSkill, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """R^2 per output of the correction rt_controller applies (GmrSkill.correction): 1 - (residual
    variance) / (variance of Y). Near 0 for an output that does not depend on the inputs (the
    scripted hand's tremor), larger where the demonstrator reacted to what it felt. The plain GMR
    answer would be judged on samples the robot never acts on: a training sample 46 standard
    deviations from every component (one in a thousand) got 0.98 rad/s about z where the
    demonstrations never turned faster than 0.08, and alone took that axis's R^2 to -2."""
    residual = ((Y - skill.correction(X)) ** 2).sum(axis=0)
    spread = ((Y - Y.mean(axis=0)) ** 2).sum(axis=0)
    return 1.0 - residual / np.maximum(spread, 1e-300)


def _window_for(demos: Sequence[Demonstration], reference: int) -> int:
    """The DTW band r: the largest length difference to the reference plus 10 % of its length."""
    n_ref = len(demos[reference])
    return max(abs(len(d) - n_ref) for d in demos) + int(0.1 * n_ref)


def reference_to_own(path: np.ndarray, ref_index: int) -> int:
    """The demonstration sample a reference sample maps to: the first one the path matches to it."""
    hits = path[path[:, 0] >= ref_index]
    return int(hits[0, 1]) if len(hits) else int(path[-1, 1])


def own_to_reference(path: np.ndarray, own_index: int) -> int:
    """The reference sample a demonstration sample maps to: the first one matched to it."""
    hits = path[path[:, 1] >= own_index]
    return int(hits[0, 0]) if len(hits) else int(path[-1, 0])


def synchronise_demonstrations(demos: Sequence[Demonstration], reference: int) -> Synchronisation:
    if not 0 <= reference < len(demos):
        raise LearnError(f"--reference {reference}: there are {len(demos)} demonstrations (0..{len(demos) - 1})")
    channels = [d.sync_channels() for d in demos]
    try:
        return synchronise(channels, reference=reference, window=_window_for(demos, reference))
    except ValueError as e:
        raise LearnError(f"synchronisation: {e}") from None


def train_decomposer(demos: Sequence[Demonstration], sync: Synchronisation, labelled: Sequence[int],
                     actions=INSERTION_ACTIONS) -> ActionDecomposer:
    """The SVM classifier on the labelled demonstrations, on the reference's time axis."""
    if len(labelled) < 1:
        raise LearnError("no labelled demonstrations to train the decomposition on (index.yaml marks "
                         "none 'labelled: true')")
    n_ref = len(sync.aligned[0])
    X, Y = [], []
    for k in labelled:
        own = demos[k].split_samples()
        on_ref = [own_to_reference(sync.warps[k].path, int(s)) for s in own]
        on_ref = np.maximum.accumulate(np.clip(on_ref, 1, n_ref - 1))
        if np.any(np.diff(on_ref) <= 0):   # two phase starts warped onto one reference sample
            continue
        X.append(sync.aligned[k][:, DECOMPOSITION_CHANNELS])
        Y.append(labels_from_splits(n_ref, on_ref))
    if not X:
        raise LearnError("the labelled demonstrations' phases do not survive synchronisation (every one "
                         "collapses two phase starts onto one reference sample)")
    # A window of 0.5 s (a third of an action), resampled to 8 samples per channel: chosen on the
    # full set (60 demonstrations) and a small one (6).
    rate = demos[0].rate
    window = int(round(DECOMPOSITION_WINDOW_S * rate)) | 1
    decomposer = ActionDecomposer(actions, window=window, feature_points=8, C=10.0, training_stride=2)
    return decomposer.fit(X, Y)


def decompose(demo_index: int, sync: Synchronisation, decomposer: ActionDecomposer) -> np.ndarray:
    """Algorithm 1 on the synchronised demonstration, the splits mapped back to its own samples."""
    on_ref = decomposer.predict(sync.aligned[demo_index][:, DECOMPOSITION_CHANNELS])
    path = sync.warps[demo_index].path
    return np.array([reference_to_own(path, int(p)) for p in on_ref], dtype=int)


def skill_samples(demo: Demonstration, splits: np.ndarray, actions=INSERTION_ACTIONS,
                  targets=SKILL_ACTIONS) -> tuple[np.ndarray, np.ndarray]:
    """The (wrench, twist) pairs of the target actions of one demonstration."""
    bounds = np.concatenate([[0], splits, [len(demo)]])
    rows = np.concatenate([np.arange(bounds[i], bounds[i + 1]) for i, a in enumerate(actions) if a in targets])
    return demo.wrench_tool[rows], demo.twist_tool[rows]


def fit_skill(X: np.ndarray, Y: np.ndarray, max_components: int, step: int = EM_SAMPLE_STEP,
              reg_covar: float = 1e-6, random_state: int = 0) -> GmrSkill:
    """GMM by EM with k-means initialisation; the number of components by BIC, trying 1, 2, ...
    up to max_components and stopping once BIC has risen BIC_PATIENCE times in a row. EM sees
    every step-th sample: the velocities are ~90 ms Savitzky-Golay estimates, so samples 10 ms
    apart repeat each other (BIC counts samples as independent), and EM takes a fraction of the time."""
    X, Y = X[::step], Y[::step]
    best, bic, rises = None, {}, 0
    for k in range(1, min(max_components, len(X)) + 1):
        try:
            skill = GmrSkill(n_components=k, tol=EM_TOLERANCE, reg_covar=reg_covar,
                             random_state=random_state).fit(X, Y)
        except ValueError as e:
            if best is None:
                raise LearnError(f"the regression failed: {e}") from None
            break  # e.g. a component that collapsed: keep the best so far
        bic[k] = skill.bic_[k]
        if best is None or bic[k] < min(v for j, v in bic.items() if j != k):
            best, rises = skill, 0
        else:
            rises += 1
            if rises >= BIC_PATIENCE:
                break
    best.bic_ = bic
    return best


def learn_insertion(demos: Sequence[Demonstration], *, reference: int = 0, max_components: int = 10,
                    score: bool = True, seq: int = 0,
                    stage: Callable[[str], None] = lambda name: None) -> InsertionResult:
    """Synchronise, decompose, regress (module docstring). The labelled demonstrations carry their
    phases; the others are decomposed, and with `score` their ground truth is read afterwards to
    score the split points. `stage(name)` is called as each stage starts (progress); `seq` is the
    model's version."""
    demos = list(demos)
    check_same_device(demos)
    labelled = [k for k, d in enumerate(demos) if d.labelled]
    others = [k for k, d in enumerate(demos) if not d.labelled]
    stage("synchronising (DTW)")
    sync = synchronise_demonstrations(demos, reference)
    stage("training the SVM decomposition")
    decomposer = train_decomposer(demos, sync, labelled)
    stage("decomposing (Algorithm 1)")
    splits = [None] * len(demos)
    for k in labelled:
        splits[k] = demos[k].split_samples()
    for k in others:
        splits[k] = decompose(k, sync, decomposer)
    split_score = None
    if score and others:
        stage("scoring the split points")
        errors = [splits[k] - demos[k].load_labels().split_samples() for k in others]
        split_score = SplitScore(np.array(errors), demos[0].rate)
    stage("regression (GMM/GMR, BIC)")
    X, Y = zip(*(skill_samples(d, s) for d, s in zip(demos, splits)))
    X, Y = np.concatenate(X), np.concatenate(Y)
    skill = fit_skill(X, Y, max_components)
    model = SkillModel.from_skill(skill, name="peg_in_hole", frame="tool", variable_names=WRENCH_NAMES + TWIST_NAMES,
                                  seq=seq)
    return InsertionResult(demos, sync, decomposer, splits, others, split_score, skill, model, len(X),
                           explained_variance(skill, X, Y))


def check_same_device(demos: Sequence[Demonstration]) -> None:
    """All demonstrations recorded by the same device (tracked body, marker set): the channels of
    one must mean what they mean in the others."""
    first = demos[0]
    for d in demos[1:]:
        if d.device != first.device:
            raise LearnError(f"{d.entry.path}: recorded by {d.device}, {first.entry.path} by {first.device}: "
                             "demonstrations of different devices (different dimensions) cannot be learned together")


# ---- grinding -----------------------------------------------------------------------------------

@dataclasses.dataclass
class GrindingResult:
    demonstrations: list
    skill: GmrSkill
    model: SkillModel
    training_samples: int
    inputs: np.ndarray            # (N, 2) the pad's x, y in contact
    forces: np.ndarray            # (N,) the pressing force there


def pressing_force(demo: Demonstration) -> np.ndarray:
    """The force the pad presses onto the work along the tool axis (N): the opposite of what the
    environment exerts on the tool along tool z."""
    return -demo.wrench_tool[:, 2]


def grinding_samples(demo: Demonstration) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of the TCP and the pressing force, over the samples in contact."""
    force = pressing_force(demo)
    contact = force > CONTACT_FORCE_N
    return demo.tcp_position[contact, :2], force[contact]


def learn_grinding(demos: Sequence[Demonstration], *, max_components: int = 12, seq: int = 0,
                   stage: Callable[[str], None] = lambda name: None) -> GrindingResult:
    """Pose on the plate -> pressing force (module docstring, stage 4)."""
    demos = list(demos)
    check_same_device(demos)
    stage("selecting the contact samples")
    X, Y = [], []
    for d in demos:
        x, y = grinding_samples(d)
        if len(x) < 10:
            raise LearnError(f"{d.entry.path}: the pad pressed on the work in only {len(x)} samples: not a grinding demonstration")
        X.append(x)
        Y.append(y)
    X, Y = np.concatenate(X), np.concatenate(Y)
    stage("regression (GMM/GMR, BIC)")
    # Samples 1 mm apart along the strokes: every 4th is plenty for the map. Every demonstration
    # runs along the same diagonal, so EM makes components a few tenths of a millimetre thin
    # across it, and the map jumps by 10 N a millimetre off the line; a covariance floor of
    # GRINDING_REG_COVAR (standardised: about 3 mm on the plate, 0.4 N) keeps it as smooth as a
    # 60 mm pad's intention can be.
    skill = fit_skill(X, Y[:, None], max_components, step=4, reg_covar=GRINDING_REG_COVAR)
    model = SkillModel.from_skill(skill, name="grinding", frame="base_link", variable_names=GRINDING_NAMES, seq=seq)
    return GrindingResult(demos, skill, model, len(X), X, Y)
