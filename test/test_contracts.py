"""Contract tests across processes: the demo end to end, and messages between two processes on
the live LCM bus (UDP multicast, ttl=0, so nothing leaves this host)."""
import os
import subprocess
import sys
import textwrap
import time
import uuid

import lcm
import pytest

import workcell
from workcell.bus import private_url
from workcell import lcmtypes

ENV = dict(os.environ, WORKCELL_BUILD_DIR=workcell.BUILD_DIR)


def failure_first(stdout, stderr):
    """The demo's output for an assertion message, the lines that say what failed first: a CI
    report keeps the message's start and cuts its middle, where the table is."""
    lines = (stdout + stderr).splitlines()
    failed = [l for l in lines if l.rstrip().endswith("  NO") or l.startswith("FAILED")]
    errors = [l for l in stderr.splitlines() if l.startswith(("Traceback", "  File", "    ")) or "Error" in l][-30:]
    return "\n".join(["what failed:"] + failed + ["the errors on stderr:"] + errors + ["the whole output:"] + lines)


def test_demo_runs_and_meets_every_figure(tmp_path):
    """The quick demo, every part of it, end to end on a private bus."""
    url = private_url()
    out = subprocess.run([sys.executable, "-m", "workcell.demo", "--quick", "--lcm-url", url, "--logs", str(tmp_path)],
                         capture_output=True, text=True, env=ENV, timeout=900)
    assert out.returncode == 0, failure_first(out.stdout, out.stderr)
    assert "all steps met their figures" in out.stdout
    # It leaves the cell's log, the scenario's results, the plots and the view part's frame in its
    # run folder.
    (run,) = tmp_path.iterdir()
    assert len(list(run.glob("*.lcmlog"))) == 1
    assert {p.name for p in run.glob("*.png")} == {"joints.png", "ft.png", "view_drive.png"}
    assert (run / "results.json").exists()


def test_demo_refuses_an_unknown_part():
    out = subprocess.run([sys.executable, "-m", "workcell.demo", "--only", "cell,juggling"],
                         capture_output=True, text=True, env=ENV, timeout=60)
    assert out.returncode == 2
    assert "unknown part(s) juggling" in out.stderr and "lead_through" in out.stderr


def test_status_from_another_process_decodes_and_bad_packets_are_refused():
    channel = "TEST_DSA_STATUS_" + uuid.uuid4().hex[:8]
    url = private_url()
    publisher = textwrap.dedent(f"""
        import time, lcm
        import workcell
        from workcell import lcmtypes
        bus = lcm.LCM("{url}")
        for seq in range(20):
            s = lcmtypes.dsa_status_t()
            s.utime, s.seq = int(time.time() * 1e6), seq
            bus.publish("{channel}", s.encode())
            bus.publish("{channel}", b"\\x00" * 5)              # truncated garbage
            bus.publish("{channel}", lcmtypes.wrench_t().encode())  # a foreign type
            time.sleep(0.01)
    """)
    bus = lcm.LCM(url)
    good, refused = [], []

    def handle(_, data):
        try:
            good.append(lcmtypes.decode(data, lcmtypes.dsa_status_t))
        except ValueError as error:
            refused.append(str(error))

    bus.subscribe(channel, handle)
    proc = subprocess.Popen([sys.executable, "-c", publisher], env=ENV)
    deadline = time.monotonic() + 20
    while (len(good) < 20 or len(refused) < 40) and time.monotonic() < deadline:
        bus.handle_timeout(50)
    proc.wait(timeout=20)
    assert proc.returncode == 0
    assert [s.seq for s in good] == list(range(20))
    assert any("unknown fingerprint" in r for r in refused)
    assert any("expected dsa_status_t, got a wrench_t" in r for r in refused)
