"""What every part of the demo is: a name, the thesis chapter it shows, and a function from the
run's context to rows of figures.

A row is (step, measured, goal, ok): what was done, the figure measured, the figure it had to
meet, and whether it did. A part measures for real — processes on the bus, in the emulator — and
says in its rows what it ran; it never reports a figure it did not measure. A part that cannot
run (a process died, a file is missing) returns a row that is not ok and says why, so the demo
goes on with the next part and the table shows every failure at once.
"""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Callable

import workcell
from workcell import _core, paths
from workcell.files import write_atomically

Row = tuple  # (step: str, measured: str, goal: str, ok: bool)


@dataclasses.dataclass
class Context:
    """What a part gets: the bus, the run's folder (logs, results, plots; shared by the parts, so a
    later part may reuse what an earlier one made, such as the identified payload), and whether
    the demo runs --quick (each part at its smallest size that still measures its figures)."""
    lcm_url: str
    run_dir: Path
    quick: bool = False
    linger: float = 0.0
    robot: _core.Robot = dataclasses.field(default_factory=_core.Robot)
    notes: list[str] = dataclasses.field(default_factory=list)  # lines printed after the table


@dataclasses.dataclass
class Part:
    name: str                      # for --only
    chapter: str                   # the thesis's chapter and what the part shows, for the table
    run: Callable[[Context], list[Row]]
    ran: str                       # the processes and tools it runs, for the summary
    in_quick: bool = True          # part of --quick


def launch(ctx: Context, launch_file: str, results: Path, label: str, timeout: float, **variables) -> list[Row]:
    """Run launch/LAUNCH_FILE with workcell.launch on the demo's bus; the rows its scenario wrote to
    `results` (JSON list of rows), then one row for the launch's own exit."""
    command = [sys.executable, "-m", "workcell.launch", str(paths.LAUNCH_FILES / launch_file), "--lcm-url", ctx.lcm_url,
               "--set", f"run_dir={ctx.run_dir}", "--timeout", str(timeout)]
    for key, value in variables.items():
        command += ["--set", f"{key}={value}"]
    print(f"\n$ {' '.join(command[1:])}", flush=True)
    code = subprocess.call(command, env=dict(os.environ, WORKCELL_BUILD_DIR=workcell.BUILD_DIR))
    rows = read_rows(results)
    rows.append((f"launch ({label}): every process ended cleanly", f"exit {code}", "exit 0", code == 0))
    return rows


def read_rows(path: Path) -> list[Row]:
    """The rows a scenario process wrote (a JSON list of [step, measured, goal, ok]); a missing or
    unreadable file is one failed row naming it, not an exception."""
    try:
        rows = [tuple(r) for r in json.loads(Path(path).read_text())]
    except FileNotFoundError:
        return [(f"results: {Path(path).name}", "not written", "written", False)]
    except (OSError, ValueError) as e:
        return [(f"results: {Path(path).name}", f"unreadable ({e})"[:40], "a JSON list of rows", False)]
    if not all(len(r) == 4 for r in rows):
        return [(f"results: {Path(path).name}", "malformed rows", "[step, measured, goal, ok]", False)]
    return rows


def write_rows(path: Path, rows: list[Row]):
    """The other side of read_rows, for scenario processes: rewritten after every row, so a
    scenario that dies leaves what it measured."""
    write_atomically(path, json.dumps([list(r[:3]) + [bool(r[3])] for r in rows], indent=1))
