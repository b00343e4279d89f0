"""tools/workcell fuzz: runs the fuzz targets of fuzz/ and prints one table (fuzz/README.md).

    tools/workcell fuzz [--seconds S | --runs N] [--target NAME]... [--list]

The shell side (tools/workcell) configures and builds the fuzz build (build-fuzz/, clang, ASan and
UBSan) first. Each target then runs on its own: its corpus folder (build-fuzz/corpus/NAME, kept
between runs, so runs add up) plus its seeds (build-fuzz/seeds/, written anew by
fuzz/make_seeds.py each time) and the inputs of past findings (fuzz/regressions/NAME/), for S
seconds or N inputs. A crash, a sanitizer report, an
allocation beyond --malloc-limit-mb or a slow input leaves its input in build-fuzz/artifacts/NAME/,
named in the table. Exit status 1 when any target found something, 2 for a usage or set-up error.

The C++ targets are listed by the fuzz build (build-fuzz/fuzz/targets.tsv), one per lcmtypes/*.lcm
and one per validating entry point; the Python ones (atheris) are fuzz/python_targets.py's.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
PYTHON_TARGETS = ROOT / "fuzz" / "python_targets.py"


@dataclass
class Target:
    name: str
    command: list[str]
    seeds: str  # the seed kind, e.g. message:pose_t


@dataclass
class Outcome:
    name: str
    executions: int = 0
    exec_per_s: int = 0
    crashes: int = 0
    sanitizer_reports: int = 0
    peak_rss_mb: int = 0
    artifacts: list[str] = field(default_factory=list)
    failure: str = ""  # what went wrong other than a finding (the target did not start, ...)


def python_targets(build_dir: Path) -> list[Target]:
    """The atheris targets: `python fuzz/python_targets.py NAME` each, their names from its TARGETS."""
    listing = subprocess.run([sys.executable, str(PYTHON_TARGETS), "--list"], capture_output=True, text=True,
                             env=python_env(build_dir))
    if listing.returncode != 0:
        raise SystemExit("fuzz: cannot list the Python targets: " + (listing.stderr.strip().splitlines() or ["?"])[-1])
    targets = []
    for line in listing.stdout.splitlines():
        name, seeds = line.split("\t")
        targets.append(Target(name, [sys.executable, str(PYTHON_TARGETS), name], seeds))
    return targets


def python_env(build_dir: Path) -> dict:
    env = dict(os.environ)
    env["WORKCELL_BUILD_DIR"] = str(build_dir)
    env["PYTHONPATH"] = str(ROOT / "python") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def cpp_targets(fuzz_build: Path) -> list[Target]:
    listing = fuzz_build / "fuzz" / "targets.tsv"
    if not listing.exists():
        raise SystemExit(f"fuzz: {listing} is missing: configure and build the fuzz build first (tools/workcell fuzz does)")
    targets = []
    for line in listing.read_text().splitlines():
        if line.strip():
            name, executable, seeds = line.split("\t")
            targets.append(Target(name, [executable], seeds))
    return targets


STAT = re.compile(r"^stat::(\w+):\s+(\d+)", re.M)
ARTIFACT = re.compile(r"Test unit written to (\S+)")
# One line opens each sanitizer report (ASan, LeakSanitizer, UBSan's `file:line:col: runtime error:`).
SANITIZER = re.compile(r"^==\d+==ERROR: (AddressSanitizer|LeakSanitizer)|: runtime error: ", re.M)


def parse(name: str, output: str, returncode: int, seconds: float) -> Outcome:
    out = Outcome(name)
    stats = {k: int(v) for k, v in STAT.findall(output)}
    out.executions = stats.get("number_of_executed_units", 0)
    # libFuzzer divides by whole seconds: a run shorter than one reports 0. Then the run's wall
    # time (start-up included, so a lower bound) gives the rate.
    out.exec_per_s = stats.get("average_exec_per_sec", 0) or int(out.executions / max(seconds, 1e-3))
    out.peak_rss_mb = stats.get("peak_rss_mb", 0)
    out.artifacts = ARTIFACT.findall(output)
    out.crashes = len(out.artifacts)
    out.sanitizer_reports = len(SANITIZER.findall(output))
    if returncode != 0 and not out.artifacts:
        lines = [line for line in output.splitlines() if line.strip()]
        out.failure = f"exit {returncode}: " + (lines[-1] if lines else "no output")
    return out


def run_target(target: Target, args, work: Path) -> tuple[Outcome, str]:
    corpus = work / "corpus" / target.name
    seeds = work / "seeds" / target.seeds.replace(":", "_")
    artifacts = work / "artifacts" / target.name
    corpus.mkdir(parents=True, exist_ok=True)
    artifacts.mkdir(parents=True, exist_ok=True)
    flags = [f"-rss_limit_mb={args.rss_limit_mb}", f"-malloc_limit_mb={args.malloc_limit_mb}",
             f"-timeout={args.timeout}", "-print_final_stats=1", f"-artifact_prefix={artifacts}/",
             f"-seed={args.seed}"]
    flags.append(f"-runs={args.runs}" if args.runs is not None else f"-max_total_time={args.seconds}")
    # fuzz/regressions/NAME/: the inputs of past findings, run first every time.
    regressions = ROOT / "fuzz" / "regressions" / target.name
    command = target.command + flags + [str(corpus), str(seeds)] + ([str(regressions)] if regressions.is_dir() else [])
    env = python_env(args.build_dir) if target.command[0] == sys.executable else dict(os.environ)
    # Symbolised stacks in reports; a UBSan finding is fatal (also compiled so) with its stack.
    env.setdefault("ASAN_OPTIONS", "detect_leaks=1:abort_on_error=0:symbolize=1")
    env.setdefault("UBSAN_OPTIONS", "print_stacktrace=1:halt_on_error=1")
    env.setdefault("ASAN_SYMBOLIZER_PATH", "/usr/bin/llvm-symbolizer-14")
    started = time.monotonic()
    proc = subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          errors="replace", env=env, cwd=artifacts)
    seconds = time.monotonic() - started
    log = work / "logs" / f"{target.name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    log.write_text(proc.stdout)
    return parse(target.name, proc.stdout, proc.returncode, seconds), str(log)


def table(outcomes: list[Outcome]) -> str:
    header = ("target", "executions", "exec/s", "crashes", "sanitizer reports", "max RSS MB", "artifacts")
    rows = [header]
    for o in outcomes:
        found = " ".join(os.path.relpath(a, ROOT) for a in o.artifacts) or o.failure or "-"
        rows.append((o.name, str(o.executions), str(o.exec_per_s), str(o.crashes), str(o.sanitizer_reports),
                     str(o.peak_rss_mb), found))
    widths = [max(len(r[i]) for r in rows) for i in range(len(header) - 1)]
    lines = []
    for r in rows:
        cells = [r[0].ljust(widths[0])] + [r[i].rjust(widths[i]) for i in range(1, len(widths))] + [r[-1]]
        lines.append("  ".join(cells))
    lines.insert(1, "-" * len(lines[0]))
    total = sum(o.executions for o in outcomes)
    lines.append(f"{len(outcomes)} targets, {total} executions, {sum(o.crashes for o in outcomes)} crashes, "
                 f"{sum(o.sanitizer_reports for o in outcomes)} sanitizer reports, "
                 f"{sum(1 for o in outcomes if o.failure)} failed to run")
    return "\n".join(lines)


def parse_args(argv):
    p = argparse.ArgumentParser(prog="tools/workcell fuzz", description=__doc__.split("\n\n")[0])
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--seconds", type=int, default=10, help="fuzzing time per target (default 10)")
    budget.add_argument("--runs", type=int, help="inputs per target instead of a time (a reproducible run with --seed)")
    p.add_argument("--target", action="append", default=[], metavar="NAME",
                   help="run only this target (repeatable; a prefix such as decode_ selects several)")
    p.add_argument("--list", action="store_true", help="list the targets and their seed kinds, run nothing")
    p.add_argument("--no-python", action="store_true", help="only the C++ targets")
    p.add_argument("--seed", type=int, default=0, help="libFuzzer's random seed (0: from the clock)")
    p.add_argument("--malloc-limit-mb", type=int, default=64,
                   help="one allocation above this is a finding (default 64: no packet implies more)")
    p.add_argument("--rss-limit-mb", type=int, default=1024)
    p.add_argument("--timeout", type=int, default=10, help="seconds for one input before it is a finding")
    p.add_argument("--fuzz-build", type=Path, default=ROOT / "build-fuzz", help=argparse.SUPPRESS)
    p.add_argument("--work", type=Path, help="where corpus/, seeds/, artifacts/ and logs/ go (default: the fuzz build)")
    p.add_argument("--build-dir", type=Path, default=Path(os.environ.get("WORKCELL_BUILD_DIR") or ROOT / "build"),
                   help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if (args.runs is not None and args.runs < 1) or args.seconds < 1:
        p.error("--seconds and --runs must be at least 1")
    return args


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    fuzz_build = args.fuzz_build.resolve()
    targets = cpp_targets(fuzz_build) + ([] if args.no_python else python_targets(args.build_dir))
    if args.target:
        chosen = [t for t in targets if any(t.name == n or t.name.startswith(n) for n in args.target)]
        unknown = [n for n in args.target if not any(t.name == n or t.name.startswith(n) for t in targets)]
        if unknown:
            print(f"fuzz: no target {', '.join(unknown)} (tools/workcell fuzz --list)", file=sys.stderr)
            return 2
        targets = chosen
    if args.list:
        for t in targets:
            print(f"{t.name}\t{t.seeds}")
        return 0
    work = (args.work or fuzz_build).resolve()
    seeds = subprocess.run([sys.executable, str(ROOT / "fuzz" / "make_seeds.py"), str(work / "seeds")]
                           + sorted({t.seeds for t in targets}), env=python_env(fuzz_build))
    if seeds.returncode != 0:
        print("fuzz: writing the seed corpora failed (above)", file=sys.stderr)
        return 2
    outcomes = []
    started = time.monotonic()
    for t in targets:
        outcome, log = run_target(t, args, work)
        outcomes.append(outcome)
        if outcome.crashes or outcome.failure:
            print(f"fuzz: {t.name}: {outcome.failure or 'a finding'}; its output: {os.path.relpath(log, ROOT)}",
                  file=sys.stderr)
    print(table(outcomes))
    print(f"({time.monotonic() - started:.0f} s; outputs in {os.path.relpath(work / 'logs', ROOT)}/)")
    return 1 if any(o.crashes or o.sanitizer_reports or o.failure for o in outcomes) else 0


if __name__ == "__main__":
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `fuzz --list | head` ends quietly, as a shell tool does
    sys.exit(main())
