"""The imitation on the bus and its trial (thesis section 3.2, Figs. 3.3, 3.5, 3.8).

`ImitationNode`: KINECT_SKELETON in, TELEOP_TARGET out (TARGET_JOINTS with the predictor's
velocity, through cell.stream.TargetStream: the controller's session, seq, MAC), one target per
skeleton frame, stamped with the frame's time, and with `tick_channel` (the kinematic scheme) the
prediction for each CONTROLLER_STATUS's time between frames. A frame that cannot be read is counted and
skipped; one whose joints are low-confidence holds the last good target (imitation.Imitator); when
the skeletons stop, the targets stop and the controller ends the motion in a smooth stop (its
stream_timeout).

`run_trial(scheme, compensate, duration, workdir)`: a lockstep cell (launch/imitation.yaml:
rt_controller and sim_bridge's imitation scene, at real-time pace so that this node keeps up
with the 30 Hz skeleton), the scheme streamed in its controller mode (kinematic: MODE_STREAM,
dynamic: MODE_LQ_TRACKING), CONTROLLER_STATUS and KINECT_SKELETON_TRUTH recorded, and the
figures against the person's true, undelayed motion mapped the same way: `trial_figures`.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path

import numpy as np
import yaml

from . import imitation as im

log = logging.getLogger("workcell.imitation")

SKELETON_CHANNEL = "KINECT_SKELETON"
TRUTH_CHANNEL = "KINECT_SKELETON_TRUTH"
LAUNCH = "imitation"
SCENE = "imitation"
SETTLE_S = 2.0          # s of each run left out of the figures: the arm's move from home onto the person
JOINT_NAMES = [f"J{i + 1}" for i in range(6)]


class ImitationNode:
    """The imitation on `node`: skeletons to targets on `stream` (a cell.stream.TargetStream)."""

    def __init__(self, node, stream, imitator: im.Imitator, channel=SKELETON_CHANNEL, tick_channel=None):
        self.node = node
        self.stream = stream
        self.imitator = imitator
        self.unreadable = 0
        self.last_error = ""
        self.targets = []          # Target per frame sent
        self.sending = True
        self.sub = node.subscribe(channel, _skeleton_type(), self._on_skeleton)
        # Between frames, on each message of `tick_channel` (CONTROLLER_STATUS, 100 Hz: the
        # controller's own clock), the prediction for that time (Imitator.target_at).
        self.tick_sub = (node.subscribe(tick_channel, _status_type(), self._on_tick)
                         if tick_channel else None)

    def _on_skeleton(self, msg):
        try:
            skeleton = im.skeleton_from_message(msg)
        except im.SkeletonError as error:
            self.unreadable += 1
            if self.unreadable == 1 or str(error) != self.last_error:
                log.warning("imitation: %s (skipped)", error)
            self.last_error = str(error)
            return
        self._send(self.imitator.update(skeleton), msg.utime)   # stamped with the frame's time: the prediction is for it

    def _on_tick(self, msg):
        utime = int(getattr(msg, "utime", -1))
        if utime > 0:
            self._send(self.imitator.target_at(utime * 1e-6), utime)

    def _send(self, target, utime):
        if target is None or not self.sending:
            return
        from workcell.cell.stream import joint_target
        m = joint_target(target.joints, target.velocities)
        m.utime = int(utime)
        self.stream.send(m)
        self.targets.append(target)

    def close(self):
        self.node.unsubscribe(self.sub)
        if self.tick_sub is not None:
            self.node.unsubscribe(self.tick_sub)


def _status_type():
    from workcell import lcmtypes
    return lcmtypes.controller_status_t


def _skeleton_type():
    from workcell import lcmtypes
    return lcmtypes.skeleton_t


# ---- the trial -------------------------------------------------------------------------------------

@dataclasses.dataclass
class Run:
    """What one cell recorded."""
    scheme: str
    compensate: bool
    statuses: list
    truth: list
    targets: list
    held: int = 0
    clipped: int = 0
    unreachable: int = 0
    unreadable: int = 0
    stream_refused: int = 0
    error: str = ""


def scene_with_noise(workdir: Path, noise) -> Path:
    """The imitation scene, with skeleton_noise `noise` (m) when given (a copy in workdir)."""
    from workcell import paths
    scene = paths.scene(SCENE)
    if noise is None:
        return scene
    doc = yaml.safe_load(Path(scene).read_text())
    doc["human"]["skeleton_noise"] = float(noise)
    out = Path(workdir) / "imitation_scene.yaml"
    from workcell.files import write_atomically
    write_atomically(out, yaml.safe_dump(doc, sort_keys=False))
    return out


# MODE_STREAM's profile for following a person (the kinematic scheme), CHOSEN by measurement: the
# shipped stream section (a quarter of the URDF speeds, 0.25 s to reach them: 6.5, 5.4, 7.2 rad/s^2
# on J1-J3) is a teleoperation jog's and saturates at the hand's turns (TCP error p50/p99 22.5 /
# 84.7 mm over 20 s); half the URDF speeds reached in 0.08 s follows the person (see
# docs/programming.md for the figures), still within the URDF limits (speed_fraction <= 1).
STREAM_PROFILE = {"speed_fraction": 0.5, "acceleration_time": 0.08}


# Whether the node streams the prediction on every CONTROLLER_STATUS between the 30 Hz frames
# (Imitator.target_at), per scheme. Dynamic: no, measured offline against a model of the LQ law on
# two recorded 30 s traces: the targets are further ahead of the frame between frames (0.1-0.133 s
# instead of 0.1), and their noisier velocity, fed forward, costs more than the 30 Hz staircase
# (robot RMS 0.0177 / 0.0441 rad instead of 0.0150 / 0.0372); in the cell (20 s, seed 1) 0.0184 /
# 0.0437 instead of 0.0170 / 0.0370. Kinematic: yes, MODE_STREAM's generator chases the latest
# target's position, and a 100 Hz prediction leaves it less to catch up than a 30 Hz step (TCP
# error p50/p99 16.6 / 61.2 mm -> 13.1 / 49.0 mm, 20 s, with STREAM_PROFILE).
TICK = {"dynamic": False, "kinematic": True}


def imitation_controller_config(workdir: Path) -> Path:
    """The shipped controller configuration with the stream section's STREAM_PROFILE (a copy in
    workdir)."""
    from workcell import paths
    from workcell.files import write_atomically
    doc = yaml.safe_load(paths.CONTROLLER_CONFIG.read_text())
    doc.setdefault("stream", {}).update(STREAM_PROFILE)
    out = Path(workdir) / "imitation_controller.yaml"
    write_atomically(out, yaml.safe_dump(doc, sort_keys=False))
    return out


def run_cell(scheme, compensate, duration, workdir, *, skeleton_noise=None, seed=1, latency=0.1,
             settings=None, controller_config=None, tick=None) -> Run:
    """One lockstep cell imitating for `duration` s of simulated time (rt_controller with
    `controller_config`, default the shipped one, for the kinematic scheme with STREAM_PROFILE);
    never raises for what the cell did (Run.error
    says it)."""
    from workcell import _core
    from workcell.cell import CMD, CellError, LockstepCell
    from workcell.cell.stream import TargetStream

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    run = Run(scheme, compensate, [], [], [])
    robot = _core.Robot()
    imitator = im.Imitator(scheme, compensate=compensate, robot=robot,
                           settings=settings or (im.PredictorSettings(latency=latency) if skeleton_noise is None
                                                 else im.PredictorSettings.for_noise(skeleton_noise, latency)))
    overrides = {"scene_file": scene_with_noise(workdir, skeleton_noise), "seed": seed}
    if controller_config is None and scheme == "kinematic":
        controller_config = imitation_controller_config(workdir)
    if controller_config is not None:
        overrides["controller_config"] = controller_config
    try:
        with LockstepCell(LAUNCH, overrides=overrides, workdir=workdir, name="imitation") as cell:
            controller = cell.controller
            cell.node.subscribe(TRUTH_CHANNEL, _skeleton_type(), lambda m: _keep_truth(run, m))
            controller.wait_ready()
            stream = TargetStream(cell.node, controller)
            node = ImitationNode(cell.node, stream, imitator,
                                 tick_channel="CONTROLLER_STATUS" if (TICK[scheme] if tick is None else tick) else None)
            # A target on the stream before the mode is entered: the mode then never starts
            # without one (it would hold and say the stream is stale).
            controller.wait(lambda: bool(node.targets), f"a first target from {SKELETON_CHANNEL} (is the person seen?)")
            stream.enter(CMD.MODE_LQ_TRACKING if scheme == "dynamic" else CMD.MODE_STREAM)
            controller.statuses, controller.recording = run.statuses, True
            controller.wait_sim(duration)
            controller.recording = False
            node.sending = False
            run.targets = node.targets
            run.unreadable = node.unreadable
            run.stream_refused = int(controller.status.stream_refused)
            node.close()
    except CellError as error:
        run.error = str(error)
    run.held, run.clipped, run.unreachable = imitator.held, imitator.clipped, imitator.unreachable
    return run


def _keep_truth(run, msg):
    try:
        run.truth.append(im.skeleton_from_message(msg))
    except im.SkeletonError:
        pass


# The limits whose bit means the motion went beyond what the arm may do; the others (a stale
# stream, the deadman, a refused command, ...) say how the controller answered the stream.
VIOLATIONS = ("LIMIT_JOINT_POSITION", "LIMIT_JOINT_VELOCITY", "LIMIT_JOINT_TORQUE", "LIMIT_TCP_SPEED",
              "LIMIT_WORKSPACE", "LIMIT_FORCE", "LIMIT_CLEARANCE")


def violation_bits() -> int:
    from workcell import lcmtypes
    bits = 0
    for name in VIOLATIONS:
        bits |= getattr(lcmtypes.controller_status_t, name)
    return bits


def limit_names(bits) -> list:
    from workcell import lcmtypes
    S = lcmtypes.controller_status_t
    names = [n for n in dir(S) if n.startswith("LIMIT_") and n != "LIMIT_NONE"]
    return sorted(n[len("LIMIT_"):].lower() for n in names if bits & getattr(S, n))


def trial_figures(run: Run, settle=SETTLE_S, lowpass_hz=3.0) -> dict:
    """The figures of one run against the true motion: per-joint RMS (rad) of the robot's joints
    against the true mapped human (dynamic: (3.2)-(3.3) mapped to J2-J3; kinematic: the IK of the
    true hand mapped by (3.1) and low-passed like the scheme), the TCP error (kinematic), peak
    torques, velocities, accelerations, the safety limits seen. Samples: the statuses after
    `settle` s within the truth's span."""
    from workcell import _core
    if not run.statuses or len(run.truth) < 2:
        return {"error": run.error or "no statuses or no true skeletons recorded", "samples": 0}
    t0 = run.statuses[0].utime * 1e-6
    t = np.array([s.utime * 1e-6 for s in run.statuses])
    q = np.array([s.joint_position for s in run.statuses])
    qd = np.array([s.joint_velocity for s in run.statuses])
    tau = np.array([s.joint_torque for s in run.statuses])
    tcp = np.array([s.tcp_pose.position for s in run.statuses])
    bits, stale = 0, 0
    for s in run.statuses:
        bits |= s.safety_limits
        stale += bool(s.safety_limits & s.LIMIT_COMMAND_TIMEOUT)
    stopped = any(s.state == s.STATE_STOPPED for s in run.statuses)
    if run.scheme == "dynamic":
        tt, a = im.true_sagittal(run.truth)
        ref = im.SagittalMapping().robot_joints(a)
        p_ref = None
    else:
        mapping = im.KinematicMapping()
        tt, p_ref = im.true_hand(run.truth, mapping, lowpass_hz)
        robot = _core.Robot()
        tool = robot.frame_pose(im.HOME)[:3, :3]
        ref, seed = [], im.HOME.copy()
        for p in p_ref:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = tool, p
            sol = robot.ik_nearest(T, seed)
            seed = np.asarray(sol, float) if sol is not None else seed
            ref.append(seed)
        ref = np.array(ref)
    ref_at = im.interpolate(tt, ref, t)
    use = (t - t0 >= settle) & np.all(np.isfinite(ref_at), axis=1)
    err = q[use] - ref_at[use]
    qdd = np.gradient(qd, t, axis=0) if len(t) > 2 else np.zeros_like(qd)
    out = {
        "scheme": run.scheme, "compensated": run.compensate, "samples": int(use.sum()),
        "rms_rad": [float(x) for x in im.rms(err)],
        "peak_torque_nm": [float(x) for x in np.abs(tau[use]).max(axis=0)] if use.any() else [],
        "peak_velocity_rad_s": [float(x) for x in np.abs(qd[use]).max(axis=0)] if use.any() else [],
        "peak_acceleration_rad_s2": [float(x) for x in np.abs(qdd[use]).max(axis=0)] if use.any() else [],
        "limits": limit_names(bits), "violations": limit_names(bits & violation_bits()),
        "stale_statuses": int(stale), "stopped": bool(stopped),
        "held": run.held, "clipped": run.clipped, "unreachable": run.unreachable, "unreadable": run.unreadable,
        "stream_refused": run.stream_refused, "targets": len(run.targets), "error": run.error,
    }
    if p_ref is not None:
        e = np.linalg.norm(tcp[use] - im.interpolate(tt, p_ref, t)[use], axis=1)
        out["tcp_error_p50_m"] = float(np.median(e)) if e.size else math.nan
        out["tcp_error_p99_m"] = float(np.percentile(e, 99)) if e.size else math.nan
    # The targets themselves against the truth at their time: what the estimation leaves, before
    # the controller's own tracking adds its part.
    sent = [x for x in run.targets if x.t - t0 >= settle and not x.held]
    if sent:
        ts = np.array([x.t for x in sent])
        if p_ref is not None:
            e = np.linalg.norm(np.array([x.tcp for x in sent]) - im.interpolate(tt, p_ref, ts), axis=1)
            e = e[np.isfinite(e)]
            out["target_tcp_error_p50_m"] = float(np.median(e)) if e.size else math.nan
            out["target_tcp_error_p99_m"] = float(np.percentile(e, 99)) if e.size else math.nan
        d = np.array([x.joints for x in sent]) - im.interpolate(tt, ref, ts)
        out["target_rms_rad"] = [float(x) for x in im.rms(d[np.all(np.isfinite(d), axis=1)])]
    out["series"] = {"t": t - t0, "q": q, "ref": ref_at, "qd": qd, "qdd": qdd, "tau": tau, "tcp": tcp,
                     "tcp_ref": im.interpolate(tt, p_ref, t) if p_ref is not None else None, "use": use}
    return out


def run_trial(scheme, compensate=True, duration=20.0, workdir=".", *, skeleton_noise=None, seed=1,
              latency=0.1) -> dict:
    """One imitation cell and its figures (trial_figures without the series): the function the
    demo calls."""
    run = run_cell(scheme, compensate, duration, Path(workdir), skeleton_noise=skeleton_noise, seed=seed,
                   latency=latency)
    figures = trial_figures(run)
    figures.pop("series", None)
    return figures


def run_both(scheme, duration, workdir, *, compensate_only=False, uncompensated_only=False,
             skeleton_noise=None, seed=1, latency=0.1) -> dict:
    """The compensated and the uncompensated run (fresh cells, same seed: the same person and
    noise), figures with series: {"compensated": ..., "uncompensated": ...}."""
    out = {}
    plan = [(True, "compensated"), (False, "uncompensated")]
    if uncompensated_only:
        plan = plan[1:]
    if compensate_only:
        plan = plan[:1]
    for compensate, name in plan:
        run = run_cell(scheme, compensate, duration, Path(workdir) / f"{scheme}_{name}",
                       skeleton_noise=skeleton_noise, seed=seed, latency=latency)
        out[name] = trial_figures(run)
    return out


# ---- plots like Fig. 3.8 -------------------------------------------------------------------------

def plot_runs(runs: dict, scheme, outdir) -> list:
    """Fig. 3.8a (the human's and the robot's joints and the error) and 3.8b (torque, velocity,
    acceleration) for the dynamic scheme's J2-J3; for the kinematic one the TCP against the mapped
    hand and its error. Returns the files written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from workcell.files import save_figure

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    files = []
    have = {k: v for k, v in runs.items() if "series" in v}
    if not have:
        return files
    if scheme == "dynamic":
        joints = [1, 2]
        fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
        for col, j in enumerate(joints):
            for name, r in have.items():
                s = r["series"]
                if name == "compensated" or len(have) == 1:
                    axes[0, col].plot(s["t"], s["ref"][:, j], "k-", lw=1.2, label="human (true, mapped)")
                axes[0, col].plot(s["t"], s["q"][:, j], lw=1, label=f"robot, {name}")
                axes[1, col].plot(s["t"], s["q"][:, j] - s["ref"][:, j], lw=1, label=name)
            axes[0, col].set_ylabel(f"{JOINT_NAMES[j]} (rad)")
            axes[1, col].set_ylabel(f"{JOINT_NAMES[j]} error (rad)")
            axes[1, col].set_xlabel("t (s)")
            axes[0, col].legend(fontsize=7)
            axes[1, col].legend(fontsize=7)
        fig.suptitle("Imitation, dynamic scheme: joint position and tracking error (cf. Fig. 3.8)")
        files.append(outdir / "imitation_dynamic_joints.png")
        save_figure(fig, files[-1])
        plt.close(fig)
        fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
        for col, j in enumerate(joints):
            for name, r in have.items():
                s = r["series"]
                for row, (key, unit) in enumerate((("tau", "torque (N m)"), ("qd", "velocity (rad/s)"),
                                                    ("qdd", "acceleration (rad/s^2)"))):
                    axes[row, col].plot(s["t"], s[key][:, j], lw=1, label=name)
                    axes[row, col].set_ylabel(f"{JOINT_NAMES[j]} {unit}")
            axes[0, col].legend(fontsize=7)
            axes[2, col].set_xlabel("t (s)")
        fig.suptitle("Imitation, dynamic scheme: joint torque, velocity, acceleration (cf. Fig. 3.8)")
        files.append(outdir / "imitation_dynamic_torque.png")
        save_figure(fig, files[-1])
        plt.close(fig)
    else:
        fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
        for name, r in have.items():
            s = r["series"]
            for k, axis in enumerate("xyz"):
                if name == "compensated" or len(have) == 1:
                    axes[k].plot(s["t"], s["tcp_ref"][:, k], "k-", lw=1.2, label="hand (true, mapped, filtered)")
                axes[k].plot(s["t"], s["tcp"][:, k], lw=1, label=f"TCP, {name}")
                axes[k].set_ylabel(f"{axis} (m)")
            axes[3].plot(s["t"], 1e3 * np.linalg.norm(s["tcp"] - s["tcp_ref"], axis=1), lw=1, label=name)
        axes[3].set_ylabel("TCP error (mm)")
        axes[3].set_xlabel("t (s)")
        for a in axes:
            a.legend(fontsize=7)
        fig.suptitle("Imitation, kinematic scheme: TCP against the mapped hand (cf. Fig. 3.3)")
        files.append(outdir / "imitation_kinematic_tcp.png")
        save_figure(fig, files[-1])
        plt.close(fig)
    return files


__all__ = ["ImitationNode", "Run", "plot_runs", "run_both", "run_cell", "run_trial", "trial_figures"]
