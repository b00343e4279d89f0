"""The demo's learning part (thesis chapter 5, remote lead-through teaching): demonstrations, the
skill learned from them, the skill reproduced by the robot — at a size that fits the demo's two
minutes.

One place for the learning demo: demonstrations through the emulated device
(`workcell.demonstration.generate`), the skill learned (`workcell.learning.pipeline`), insertion
trials (`workcell.trials.insertion`) — 5 demonstrations (3 labelled) and 12 trials, 3 and 2 with
--quick. Why that size, the baseline measured separately, and the files in RUN_DIR/learning/:
docs/demo.md, "learning".
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from workcell.demo.part import Row

# (insertion demonstrations, of them labelled, insertion trials)
FULL_SIZE = (5, 3, 12)
QUICK_SIZE = (3, 2, 2)
# sim_bridge at most this times real time while recording. The generator's default is 2, but on
# this 2-core host, busy with other simulations, lcm-logger then lost 2-3 % of the motion-capture
# frames in every attempt, each retried at 1x: starting there costs less than the retries.
DEMO_SPEED = 1.0
SEED = 1                      # the generator's and the trials' (docs/learning.md measured with seed 1)
MAX_OFFSET_MM, MAX_TILT_DEG = 0.2, 0.05   # the default starts of tools/workcell reproduce
PUSH_N, TIME_LIMIT_S = 5.0, 20.0
# Table 5.2: 48 of 50 insertions, "the 96% success rate in the H7/h7 peg-hole testbed".
THESIS_SUCCESS = 0.96
# docs/learning.md (python/tests/test_learn_pipeline.py): the SVM trained on 3 labelled
# demonstrations still finds the actions, mean split error under 0.2 s.
MAX_MEAN_SPLIT_S = 0.2
PAYLOAD_TOLERANCE = 0.02      # of the emulator's true mass (the identification's 2 %, docs/rt_controller.md)


def size(quick: bool) -> tuple[int, int, int]:
    """(demonstrations, labelled, trials) the part runs."""
    return QUICK_SIZE if quick else FULL_SIZE


# A dozen trials cannot show a rate of 96 %: a skill exactly as good as the thesis's inserts all
# 12 only 61 % of the time. So the row asks whether the count is consistent with Table 5.2's
# rate: a one-sided binomial test at this level rejects "the success rate is 96 % or more" below
# the count successes_needed() gives.
SIGNIFICANCE = 0.05


def successes_needed(trials: int, rate: float = THESIS_SUCCESS, alpha: float = SIGNIFICANCE) -> int:
    """The fewest successes of `trials` not significantly below `rate`: the largest k such that a
    process at `rate` has fewer than k successes with probability <= alpha (one-sided binomial
    test). 12 trials at 96 %: 10; 50 trials: 46 (the thesis had 48)."""
    from scipy.stats import binom
    return max(k for k in range(trials + 1) if binom.cdf(k - 1, trials, rate) <= alpha)


def emulator_payload_mass(sim_output: str) -> float | None:
    """The mass sim_bridge says hangs beyond the F/T sensor (its start-up line), or None."""
    for line in sim_output.splitlines():
        if "beyond the F/T sensor" in line and "mass " in line:
            return float(line.split("mass ")[1].split(" kg")[0])
    return None


def failure_kind(reason: str) -> str:
    """The short kind of a failed trial's reason (workcell.trials.insertion.explain_failure)."""
    for words, kind in (("wall penetration", "into the wall"), ("entrance face", "on the face"),
                        ("reached the bottom", "off the axis"), ("jammed", "jammed"),
                        ("safety stop", "safety stop"), ("cell:", "cell error")):
        if words in reason:
            return kind
    return "other"


def sideways_mm(reason: str) -> float | None:
    """How far the reference moved sideways (mm), if the reason says."""
    marker = "correction moved the reference "
    if marker not in reason:
        return None
    return float(reason.split(marker)[1].split(" mm")[0])


# ---- the three stages ------------------------------------------------------------------------------

def record(out: Path, count: int, labelled: int) -> tuple[list[Row], bool]:
    """Stage 1: the demonstration set in `out`; (rows, usable)."""
    from workcell.demonstration import generate as gen
    out.mkdir(parents=True, exist_ok=True)
    gen.clear_previous(out)
    began = time.monotonic()
    index, lost = gen.generate(out, {"insertion": count}, SEED, jobs=1, labelled=labelled,
                               max_speed=DEMO_SPEED, max_attempts=3)
    wall = time.monotonic() - began
    entries = list(index.entries.values())
    checks = [e["checks"] for e in entries]
    axis = max((c["tip_axis_error_mm"] for c in checks), default=math.nan)
    rows = [(f"demonstrations recorded and checked ({labelled} labelled)",
             f"{len(entries)}/{count} ({len(index.failures)} retried)", f"{count}/{count}", not lost),
            ("demonstrations: peg at the bottom, worst off the axis (mm)",
             f"{axis:.2f} ({sum(e['duration'] for e in entries):.0f} s sim, {wall:.0f} s)",
             f"<= {1e3 * gen.MAX_TIP_AXIS_ERROR:.1f}", bool(checks) and axis <= 1e3 * gen.MAX_TIP_AXIS_ERROR)]
    return rows, len(entries) >= 2 and any(e["labelled"] for e in entries) and not lost


def learn(demos: Path, model_path: Path):
    """Stage 2: (rows, the skill model or None, plot paths)."""
    from workcell.learning import plots as learn_plots
    from workcell.learning import pipeline
    began = time.monotonic()
    demonstrations = pipeline.read_demonstration_set(demos, "insertion")
    result = pipeline.learn_insertion(demonstrations, reference=0, max_components=10)
    result.model.save(model_path)
    plots = []
    prefix = model_path.with_name(model_path.name.split(".")[0])
    for plot, suffix in ((learn_plots.plot_synchronisation, "synchronised"),
                         (learn_plots.plot_decomposition, "decomposition"), (learn_plots.plot_regression, "regression")):
        target = prefix.with_name(f"{prefix.name}-{suffix}.png")
        plot(result, target)
        plots.append(target)
    wall = time.monotonic() - began  # what docs/learning.md times: read, DTW, SVM, GMR, save, plots
    rows = []
    sc = result.score
    if sc is not None:
        rows.append((f"SVM decomposition of {len(result.predicted)} vs ground truth (s)",
                     f"mean {sc.mean_s:.3f}, max {sc.max_s:.2f}", f"mean < {MAX_MEAN_SPLIT_S}",
                     sc.mean_s < MAX_MEAN_SPLIT_S))
    else:
        rows.append(("SVM decomposition vs ground truth", "no unlabelled demonstration", "one or more", False))
    rows.append(("skill: GMM/GMR components (BIC), samples",
                 f"{result.model.num_components} from {result.training_samples}",
                 "1-16 (rt_controller)", 1 <= result.model.num_components <= 16))
    rows.append((f"learning {len(demonstrations)}: read .. GMR, 3 plots (s)", f"{wall:.1f}", "<= 30 (docs)", wall <= 30.0))
    r2 = ", ".join(f"{n} {r:.2f}" for n, r in zip(pipeline.TWIST_NAMES, result.r2))
    note = f"learning: R^2 of the skill's twist on its {result.training_samples} training samples: {r2}"
    return rows, result.model, plots, note


def reproduce(model, workdir: Path, trials: int, notes: list[str]) -> list[Row]:
    """Stage 3: the payload, then the insertion trials; how any trial failed goes to `notes`."""
    from workcell.trials import insertion
    from workcell.trials.payload import Payload, identify_payload
    payload = Payload.load(identify_payload(insertion.SCENE, workdir / "payload"))
    mass = float(np.linalg.norm(payload.gravity_force)) / 9.81
    truth = emulator_payload_mass((workdir / "payload" / "sim_bridge.out").read_text(errors="replace"))
    rows = [("payload with the peg (ft_calibrate): mass (kg)", f"{mass:.3f}",
             f"{truth:.3f} +- 2 % (emulator)" if truth else "the emulator's",
             truth is not None and abs(mass - truth) < PAYLOAD_TOLERANCE * truth)]
    rng = np.random.default_rng(SEED)
    message = model.to_message()
    results = []
    for k in range(trials):
        start = insertion.InsertionStart.draw(rng, MAX_OFFSET_MM, MAX_TILT_DEG)
        r = insertion.insertion_trial(k, message, start, payload, workdir / "trials", push_force=PUSH_N,
                                      time_limit=TIME_LIMIT_S, seed=SEED + k)
        results.append(r)
        print(f"[{k + 1:3d}/{trials}] {start.describe()}: {'ok' if r.success else 'FAILED'}, {r.reason} "
              f"({r.time_s:.2f} s simulated, {r.wall_s:.1f} s)", file=sys.stderr, flush=True)
    done = sum(r.success for r in results)
    times = [r.time_s for r in results if r.success]
    need = successes_needed(trials)
    rows.append((f"insertions reproduced, {trials} starts <= {MAX_OFFSET_MM} mm, {MAX_TILT_DEG:g} deg",
                 f"{done}/{trials} = {100 * done / trials:.0f} %",
                 f">= {need}: Tab. 5.2's {100 * THESIS_SUCCESS:.0f} % (binom. 5 %)", done >= need))
    if times:
        rows.append(("insertions: simulated time to the bottom (s)",
                     f"mean {np.mean(times):.2f}, max {np.max(times):.2f}",
                     f"<= {TIME_LIMIT_S:g} (limit)", max(times) <= TIME_LIMIT_S))
    failed = [r for r in results if not r.success]
    if failed:
        kinds = {}
        for r in failed:
            kinds[failure_kind(r.reason)] = kinds.get(failure_kind(r.reason), 0) + 1
        moved = [m for m in (sideways_mm(r.reason) for r in failed) if m is not None]
        notes.append(f"learning: {len(failed)} of {trials} insertions failed: "
                     + ", ".join(f"{n} {kind}" for kind, n in kinds.items())
                     + (f"; the reference moved up to {max(moved):.1f} mm sideways" if moved else "")
                     + f" (each trial's output in {workdir / 'trials'})")
    return rows


def run(ctx) -> list[Row]:
    from workcell.learning.pipeline import LearnError
    from workcell.trials import TrialError

    count, labelled, trials = size(ctx.quick)
    workdir = Path(ctx.run_dir) / "learning"
    workdir.mkdir(parents=True, exist_ok=True)
    print(f"learning: {count} insertion demonstrations ({labelled} labelled), {trials} reproduced insertions"
          f"{' (quick)' if ctx.quick else ''}", flush=True)
    rows, usable = record(workdir / "demos", count, labelled)
    if not usable:
        return rows
    try:
        learned, model, plots, note = learn(workdir / "demos", workdir / "peg.skill.yaml")
    except LearnError as e:
        return rows + [("learning: the skill model", str(e)[:40], "learned", False)]
    rows += learned
    ctx.notes.append(f"learning: model {workdir / 'peg.skill.yaml'}; plots {', '.join(str(p) for p in plots)}")
    ctx.notes.append(note)
    try:
        rows += reproduce(model, workdir, trials, ctx.notes)
    except (TrialError, OSError) as e:
        rows.append(("reproduction: the cell ran", str(e)[:40], "ran", False))
    return rows
