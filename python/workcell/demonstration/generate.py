"""Generate the RLTT demonstration set (the command is `tools/workcell demonstrate --out DIR`,
workcell.cli.demonstrate): `generate(out, counts, ...)`.

Each demonstration is one run of launch/demonstration.yaml (workcell.launch) on a private LCM URL:
the logger (tools/workcell log), the scripted demonstrator (workcell.demonstration.demonstrator) and sim_bridge
free-running the demonstration scene. When the demonstrator has played its script the launch
stops the others; the log is then checked (it is complete, the phases are the script's, motion
capture has no big gaps, the task was really done: the peg at the bottom of the hole, the pad
pressing harder in the press regions) and moved to DIR/<task>-<NNN>.lcmlog. A demonstration
that fails is tried again with another seed and reported, never dropped silently; its launch
output is kept under DIR/failed/. DIR/index.yaml lists every demonstration (file, task, seed,
number, duration, labelled, the checks and their figures) and every failed attempt; it is
rewritten after each demonstration, so an interrupted run leaves a correct index of what it made.

Seeds: demonstration k of a task first uses seed S + k; its a-th retry uses S + a N + k, where N
is the number of demonstrations of that task, so no two attempts share a seed and the set does
not depend on --jobs. The first --labelled insertion demonstrations (default 20) are the
learner's labelled training set (`labelled: true`). docs/demonstration.md.
"""
import concurrent.futures
import dataclasses
import datetime
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import yaml

from workcell.bus import private_url
from workcell.demonstration import scripts
from workcell.paths import launch_file
from workcell.files import write_atomically

LAUNCH_FILE = launch_file("demonstration")
SCENES = {"insertion": "demonstration", "grinding": "demonstration_grinding"}
CHANNELS = "HDD_.*|DEMO_PHASE|SIM_CLOCK"
MAX_COUNT = 1000
# Motion capture at 960 Hz: frames are 1.04 ms apart. A gap above this is "big" (24 frames):
# lcm-logger's receive queue overflows when the host starves it for a few ms of wall time, which
# at --max-speed X loses X times that in simulated time. Lost frames overall stay below 1 %.
MAX_MOCAP_GAP_S = 0.025
MAX_DROPPED_FRACTION = 0.01
# Insertion done: the peg's tip within this of the bottom, of the axis, and upright within this.
MAX_TIP_DEPTH_ERROR = 0.0015
MAX_TIP_AXIS_ERROR = 0.0008
MAX_FINAL_TILT_DEG = 2.0
# Grinding done: in contact (upward force above this) for this share of the grinding, and the
# press regions pressed this many times harder than the rest.
CONTACT_FORCE_N = 1.0
# Retries after lost data slow the emulator down, to no less than this.
MIN_RETRY_SPEED = 0.5
MIN_CONTACT_SHARE = 0.9
MIN_PRESS_RATIO = 2.0


class GenerateError(Exception):
    """A bad argument or output folder: nothing was generated."""


class CheckFailed(Exception):
    """A recorded demonstration is not usable; the message says why."""


class RecordingFailed(CheckFailed):
    """The log lost data (a starved logger), not the demonstration: retried more slowly."""


# ---- checking one log --------------------------------------------------------------------------

def _logfile():
    from workcell import logfile  # needs the built message types; imported where used
    return logfile


def _read(path, channel):
    logfile = _logfile()
    with warnings.catch_warnings():
        warnings.simplefilter("error", logfile.LogTruncatedWarning)
        try:
            return logfile.read_channel(path, channel)
        except logfile.LogTruncatedWarning as warning:
            raise RecordingFailed(f"the log is truncated: {warning}") from None
        except logfile.LogError as error:
            raise CheckFailed(str(error)) from None


def _frame_gaps(seq, utime):
    """(frames lost by their seq, largest gap between frames in s)."""
    if len(seq) < 2:
        return 0, math.inf
    lost = int(np.sum(np.maximum(np.diff(seq) - 1, 0)))
    return lost, float(np.max(np.diff(utime)) * 1e-6)


def contact_forces(mocap_utime, rotations, wrench_utime, forces, mass):
    """The contact force on the device in base_link (N, per wrench sample): the F/T reading turned
    into base_link with the nearest motion-capture pose, the device's weight taken out.

    HDD_WRENCH is what the tool side exerts on the sensor, weight included (docs/channels.md);
    away from contacts this is ~0 up to the device's inertia (m a, a few tenths of a newton)."""
    index = np.clip(np.searchsorted(mocap_utime, wrench_utime), 0, len(mocap_utime) - 1)
    world = np.einsum("nij,nj->ni", rotations[index], forces)
    return world + np.array([0.0, 0.0, mass * scripts.GRAVITY])


def check_log(path, script, demonstration):
    """Check one demonstration log against its script; returns the figures, raises CheckFailed."""
    mocap = _read(path, "HDD_MOCAP")
    wrench = _read(path, "HDD_WRENCH")
    phases = _read(path, "DEMO_PHASE")
    if mocap.refused or wrench.refused or phases.refused:
        raise CheckFailed("undecodable events: %d HDD_MOCAP, %d HDD_WRENCH, %d DEMO_PHASE"
                          % (mocap.refused, wrench.refused, phases.refused))
    labels = _check_phases(phases.messages, script, demonstration)
    start_utime = labels[0][0]
    mocap_utime = mocap.field("utime")
    lost, gap = _frame_gaps(mocap.field("seq"), mocap_utime)
    frames = len(mocap_utime)
    covered = (mocap_utime[-1] - start_utime) * 1e-6 if frames else 0.0
    if covered < script.duration - 0.01:
        raise RecordingFailed(f"motion capture covers {covered:.3f} s of the {script.duration:.3f} s script")
    if gap > MAX_MOCAP_GAP_S:
        raise RecordingFailed(f"motion capture has a gap of {gap * 1e3:.1f} ms (more than "
                          f"{MAX_MOCAP_GAP_S * 1e3:.0f} ms)")
    if lost > MAX_DROPPED_FRACTION * (frames + lost):
        raise RecordingFailed(f"{lost} of {frames + lost} motion-capture frames were lost")
    wrench_lost, wrench_gap = _frame_gaps(wrench.field("seq"), wrench.field("utime"))
    figures = {"phases": [name for _, name in labels], "mocap_frames": frames,
               "mocap_lost": lost, "mocap_max_gap_ms": round(gap * 1e3, 2),
               "wrench_samples": len(wrench.messages), "wrench_lost": wrench_lost,
               "wrench_max_gap_ms": round(wrench_gap * 1e3, 2)}
    rotations = np.array([scripts.quat_to_matrix(q) for q in mocap.field("body_pose.orientation")])
    positions = mocap.field("body_pose.position")
    forces = contact_forces(mocap_utime, rotations, wrench.field("utime"), wrench.field("force"),
                            _setup(script).mass)
    times = (wrench.field("utime") - start_utime) * 1e-6
    mocap_times = (mocap_utime - start_utime) * 1e-6
    if script.task == "insertion":
        figures.update(_check_insertion(script, mocap_times, positions, rotations, times, forces))
    else:
        figures.update(_check_grinding(script, mocap_times, positions, rotations, times, forces))
    return figures


def _setup(script):
    return scripts.INSERTION if script.task == "insertion" else scripts.GRINDING


def _check_phases(messages, script, demonstration):
    """The phases as labelled [(start utime, name)], checked against the script."""
    if not messages:
        raise CheckFailed("no DEMO_PHASE label in the log")
    for msg in messages:
        if msg.task != script.task_code or msg.demonstration != demonstration:
            raise CheckFailed(f"a DEMO_PHASE label of task {msg.task}, demonstration "
                              f"{msg.demonstration}, not {script.task_code}, {demonstration}")
    labels = []
    for msg in sorted(messages, key=lambda m: m.seq):
        if not labels or labels[-1][0] != msg.utime:
            labels.append((msg.utime, msg.phase_name))
    expected = [name for _, _, name in script.phase_changes]
    if [name for _, name in labels] != expected:
        raise CheckFailed("phases %s, the script's are %s"
                          % (" > ".join(n for _, n in labels), " > ".join(expected)))
    starts = [(utime - labels[0][0]) * 1e-6 for utime, _ in labels]
    for got, (want, _, name) in zip(starts, script.phase_changes):
        if abs(got - want) > 0.0015:
            raise CheckFailed(f"phase {name} labelled from {got:.4f} s, the script enters it at {want:.4f} s")
    return labels


def _window(times, start, end):
    return (times >= start) & (times < end)


def _check_insertion(script, mocap_times, positions, rotations, times, forces):
    g = scripts.INSERTION
    intervals = {name: (start, end) for name, start, end in script.phase_intervals()}
    last = mocap_times >= script.duration - 0.2
    tips = positions[last] + g.tip_offset * rotations[last][:, :, 2]
    tip = tips.mean(axis=0)
    depth_error = float(tip[2] - g.bottom_z)
    axis_error = float(np.hypot(tip[0] - g.hole_axis[0], tip[1] - g.hole_axis[1]))
    tilt = float(np.degrees(np.arccos(np.clip(-rotations[last][:, 2, 2].mean(), -1, 1))))
    start, end = intervals["approach"]
    free = np.linalg.norm(forces[_window(times, start, start + 0.6 * (end - start))], axis=1)
    insert = np.linalg.norm(forces[_window(times, *intervals["insert"])], axis=1)
    figures = {"tip_depth_error_mm": round(1e3 * depth_error, 3),
               "tip_axis_error_mm": round(1e3 * axis_error, 3), "final_tilt_deg": round(tilt, 3),
               "approach_force_median_n": round(float(np.median(free)), 3),
               "insert_force_peak_n": round(float(insert.max()), 3)}
    if abs(depth_error) > MAX_TIP_DEPTH_ERROR or axis_error > MAX_TIP_AXIS_ERROR \
            or tilt > MAX_FINAL_TILT_DEG:
        raise CheckFailed("the peg did not end at the bottom of the hole: its tip is %.2f mm above "
                          "the bottom and %.2f mm off the axis, tilted %.1f deg"
                          % (1e3 * depth_error, 1e3 * axis_error, tilt))
    return figures


def _check_grinding(script, mocap_times, positions, rotations, times, forces):
    intervals = script.phase_intervals()
    press = np.zeros(len(times), bool)
    glide = np.zeros(len(times), bool)
    for name, start, end in intervals:
        if name == "press":
            press |= _window(times, start + 0.1, end)  # after the hand has settled into it
        elif name == "glide":
            glide |= _window(times, start + 0.1, end)
    up = forces[:, 2]
    grinding = press | glide
    share = float(np.mean(up[grinding] > CONTACT_FORCE_N)) if grinding.any() else 0.0
    press_mean = float(up[press].mean()) if press.any() else 0.0
    glide_mean = float(up[glide].mean()) if glide.any() else 0.0
    figures = {"contact_share": round(share, 4), "press_force_mean_n": round(press_mean, 3),
               "glide_force_mean_n": round(glide_mean, 3)}
    if share < MIN_CONTACT_SHARE:
        raise CheckFailed(f"the pad touched the plate for only {100 * share:.0f} % of the grinding")
    if not press.any() or press_mean < MIN_PRESS_RATIO * glide_mean:
        raise CheckFailed(f"pressing {press_mean:.1f} N in the press regions and {glide_mean:.1f} N "
                          f"elsewhere: not {MIN_PRESS_RATIO:g} times harder")
    return figures


# ---- running one demonstration -----------------------------------------------------------------

@dataclasses.dataclass
class Job:
    task: str
    number: int       # the demonstration's number in its task's set
    count: int        # how many the task has (for the seeds of retries)
    labelled: bool


@dataclasses.dataclass
class Attempt:
    seed: int
    ok: bool
    reason: str = ""
    figures: dict = None
    wall_s: float = 0.0
    duration: float = 0.0
    kept: str = ""    # where a failed attempt's output went
    max_speed: float = 0.0
    recording: bool = False  # the failure was lost data, not the demonstration


def seed_for(base, job, attempt):
    return base + attempt * job.count + job.number


def log_name(job):
    return f"{job.task}-{job.number:03d}"


def launch_command(job, seed, work, max_speed, duration):
    return [sys.executable, "-m", "workcell.launch", str(LAUNCH_FILE), "--lcm-url", private_url(),
            "--set", f"task={job.task}", "--set", f"scene={SCENES[job.task]}",
            "--set", f"seed={seed}", "--set", f"demonstration={job.number}",
            "--set", f"run_dir={work}", "--set", f"log_name={log_name(job)}",
            "--set", f"max_speed={max_speed:g}", "--set", f"duration={duration:.3f}",
            "--timeout", f"{30 + 4 * duration / max_speed:.0f}"]


def _tail(path, lines=6):
    try:
        text = Path(path).read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return " | ".join(line.strip() for line in text[-lines:])


_launches = set()  # the launches running now, to be stopped on Ctrl-C or SIGTERM
_launches_lock = threading.Lock()


def run_launch(command, sink):
    launch = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    with _launches_lock:
        _launches.add(launch)
    try:
        return launch.wait()
    finally:
        with _launches_lock:
            _launches.discard(launch)


def stop_launches():
    """SIGINT to every running launch: each stops its processes in order (docs/launch.md)."""
    with _launches_lock:
        for launch in _launches:
            if launch.poll() is None:
                launch.send_signal(signal.SIGINT)


def run_attempt(job, seed, out, max_speed):
    """Record and check one demonstration; on success its log is out/<task>-<NNN>.lcmlog."""
    script = scripts.make_script(job.task, seed)
    work = out / ".work" / f"{log_name(job)}-seed{seed}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    began = time.monotonic()
    output = work / "launch.out"
    with open(output, "wb") as sink:
        code = run_launch(launch_command(job, seed, work, max_speed, script.duration + 5.0), sink)
    attempt = Attempt(seed, False, wall_s=time.monotonic() - began, duration=script.duration,
                      max_speed=max_speed)
    logs = sorted(work.glob("*.lcmlog"))
    try:
        if code != 0:
            raise CheckFailed(f"the launch exited with code {code}: {_tail(output)}")
        if len(logs) != 1:
            raise CheckFailed(f"expected one log in {work}, found {len(logs)}")
        attempt.figures = check_log(logs[0], script, job.number)
    except CheckFailed as failure:
        attempt.reason = str(failure)
        attempt.recording = isinstance(failure, RecordingFailed)
        kept = out / "failed" / work.name
        shutil.rmtree(kept, ignore_errors=True)
        kept.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(work), str(kept))
        attempt.kept = str(kept.relative_to(out))
        return attempt
    os.replace(logs[0], out / f"{log_name(job)}.lcmlog")
    shutil.rmtree(work, ignore_errors=True)
    attempt.ok = True
    return attempt


# ---- the set -----------------------------------------------------------------------------------

class IndexWriter:
    """DIR/index.yaml, rewritten (atomically) after each demonstration."""

    def __init__(self, out, header):
        self.path = out / "index.yaml"
        self.header = header
        self.entries = {}
        self.failures = []
        self._lock = threading.Lock()

    def record(self, job, attempts):
        with self._lock:
            for a in attempts:
                if not a.ok:
                    self.failures.append({"task": job.task, "demonstration": job.number,
                                          "seed": a.seed, "max_speed": a.max_speed,
                                          "reason": a.reason, "output": a.kept})
            done = attempts[-1]
            if done.ok:
                self.entries[(job.task, job.number)] = {
                    "file": f"{log_name(job)}.lcmlog", "task": job.task, "seed": done.seed,
                    "demonstration": job.number, "duration": round(done.duration, 3),
                    "labelled": job.labelled, "attempts": len(attempts),
                    "wall_time": round(done.wall_s, 2), "max_speed": done.max_speed,
                    "checks": done.figures}
            self.write()

    def write(self):
        order = sorted(self.entries, key=lambda key: (scripts.TASKS.index(key[0]), key[1]))
        body = dict(self.header)
        body["demonstrations"] = [self.entries[key] for key in order]
        body["failed_attempts"] = self.failures
        write_atomically(self.path, yaml.safe_dump(body, sort_keys=False, width=100))


def run_job(job, base_seed, out, max_speed, max_attempts, report, stopping=None):
    """Try until one attempt is usable. After lost data the next try runs the same demonstration
    (its seed) at half the speed: the demonstration was sound, the host busy, and a slower emulator
    gives the logger more wall time per simulated second; keeping the seed keeps the set the same
    on a busy host as on a quiet one. A demonstration that failed itself is tried with a fresh seed."""
    attempts = []
    speed = max_speed
    fresh = 0  # how many fresh seeds this demonstration has used
    for a in range(max_attempts):
        if stopping is not None and stopping.is_set():
            break
        attempt = run_attempt(job, seed_for(base_seed, job, fresh), out, speed)
        attempts.append(attempt)
        if not attempt.ok and stopping is not None and stopping.is_set():
            attempt.reason = "interrupted (Ctrl-C or SIGTERM)"
            report(job, attempt, None)
            break
        if not attempt.ok:
            if attempt.recording:
                speed = max(MIN_RETRY_SPEED, speed / 2)
            else:
                fresh += 1
        report(job, attempt, (seed_for(base_seed, job, fresh), speed) if a + 1 < max_attempts else None)
        if attempt.ok:
            break
    return attempts


def describe(figures, task):
    if task == "insertion":
        return "tip %.2f mm from the bottom, %.2f mm off the axis, insert peak %.1f N" % (
            figures["tip_depth_error_mm"], figures["tip_axis_error_mm"], figures["insert_force_peak_n"])
    return "pressing %.1f N in the regions, %.1f N elsewhere" % (
        figures["press_force_mean_n"], figures["glide_force_mean_n"])


def generate(out, counts, base_seed, jobs, labelled, max_speed, max_attempts, stream=sys.stderr):
    """Record the set into `out`; returns (index writer, demonstrations that failed every try)."""
    work = [Job(task, k, n, task == "insertion" and k < labelled)
            for task, n in counts.items() for k in range(n)]
    header = {"generator": "workcell.demonstration.generate",
              "created": datetime.datetime.now().isoformat(timespec="seconds"),
              "base_seed": base_seed, "channels": CHANNELS,
              "scenes": {task: f"sim_bridge/scenes/{SCENES[task]}.yaml" for task in counts},
              "phases": {"insertion": list(scripts.INSERTION_PHASES),
                         "grinding": list(scripts.GRINDING_PHASES)},
              "labelled": f"the first {labelled} insertion demonstrations (the learner's training set)",
              "max_speed": max_speed,
              "checked": {"phases": "DEMO_PHASE gives the script's phases in order, at its times",
                          "mocap": f"covers the script; no gap above {MAX_MOCAP_GAP_S * 1e3:.0f} ms, "
                                   f"under {100 * MAX_DROPPED_FRACTION:g} % of frames lost",
                          "insertion": f"the tip within {MAX_TIP_DEPTH_ERROR * 1e3:g} mm of the bottom "
                                       f"and {MAX_TIP_AXIS_ERROR * 1e3:g} mm of the axis, upright within "
                                       f"{MAX_FINAL_TILT_DEG:g} deg, over the last 0.2 s",
                          "grinding": f"in contact (> {CONTACT_FORCE_N:g} N) for {100 * MIN_CONTACT_SHARE:g} % "
                                      f"of the grinding, pressing {MIN_PRESS_RATIO:g}x harder in the regions"}}
    index = IndexWriter(out, header)
    index.write()
    total = len(work)
    done = []
    lock = threading.Lock()

    def report(job, attempt, retry):
        with lock:
            if attempt.ok:
                done.append(job)
                print(f"[{len(done):3d}/{total}] {job.task} {job.number:3d} seed {attempt.seed}: ok, "
                      f"{attempt.duration:.2f} s simulated in {attempt.wall_s:.1f} s; "
                      f"{describe(attempt.figures, job.task)}", file=stream, flush=True)
            else:
                then = f"retrying with seed {retry[0]} at {retry[1]:g}x" if retry else "giving up"
                print(f"[{len(done):3d}/{total}] {job.task} {job.number:3d} seed {attempt.seed}: FAILED "
                      f"({attempt.reason}); {then}; output kept in {attempt.kept}", file=stream, flush=True)

    lost = []
    stopping = threading.Event()

    def one(job):
        if stopping.is_set():
            return
        attempts = run_job(job, base_seed, out, max_speed, max_attempts, report, stopping)
        if attempts:
            index.record(job, attempts)
        if not attempts or not attempts[-1].ok:
            lost.append(job)

    pool = concurrent.futures.ThreadPoolExecutor(max_workers=jobs)
    try:
        for future in [pool.submit(one, job) for job in work]:
            future.result()
    except BaseException:
        # Ctrl-C or SIGTERM: stop the running launches (they stop their processes); start no more.
        stopping.set()
        stop_launches()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown()
    shutil.rmtree(out / ".work", ignore_errors=True)
    return index, lost


def clear_previous(out):
    for stale in list(out.glob("*.lcmlog")) + [out / "index.yaml"]:
        stale.unlink(missing_ok=True)
    for folder in (out / "failed", out / ".work"):
        shutil.rmtree(folder, ignore_errors=True)
