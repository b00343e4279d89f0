"""Benchmark: workcell_logger against lcm-logger (the reference, in the same run), both recording
one private bus at once, under the cell's load and under a burst; what each recorded of what was
sent. `tools/workcell bench logger`.

    python bench/bench_logger.py [--seconds S] [--cloud-bytes N] [--burst N] [--quick]

Loads (a Python publisher, paced by a busy wait on the monotonic clock):
  cell    DSA_STATUS, DSA_COMMAND, CONTROLLER_STATUS and FT_WRENCH at 1 kHz each, and a
          KINECT_POINTS frame of --cloud-bytes (default 300 kB: a 10-minute view log was 5.8 GB)
          at 30 Hz, for --seconds
  burst   --burst wrench_t messages on FT_WRENCH as fast as Python publishes them
Each load runs twice, the two loggers started in one order and then the other. The types events
of workcell_logger's log and LCM's own LCM_SELF_TEST packets are not counted.
"""
import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import lcm

from workcell import bus, lcmtypes, logtypes, paths
from workcell.lcm_tools import LOGGER_RECEIVE_BUFFER, lcm_executable
from workcell.logfile import EventReader

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tables import print_table  # noqa: E402


def messages_in(path):
    with EventReader(path) as reader:
        return sum(1 for e in reader.events() if e.channel not in (logtypes.TYPES_CHANNEL, "LCM_SELF_TEST"))


def started(command, path):
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20
    while not path.exists():  # both loggers create the file once subscribed
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"{command[0]} did not start: {proc.stderr.read()}")
        time.sleep(0.01)
    return proc


def run_load(publish, ours_first, folder):
    url = bus.with_receive_buffer(bus.private_url(), LOGGER_RECEIVE_BUFFER)
    registry = logtypes.write_registry(folder / "types.wctypes")
    ours_log, theirs_log = folder / "ours.lcmlog", folder / "theirs.lcmlog"
    ours = [str(paths.binary("logger", "workcell_logger")), "--lcm-url", url, "--types", str(registry), str(ours_log)]
    theirs = [lcm_executable("lcm-logger"), "--quiet", "--lcm-url", url, str(theirs_log)]
    order = [(ours, ours_log), (theirs, theirs_log)]
    procs = [started(c, p) for c, p in (order if ours_first else order[::-1])]
    publisher = lcm.LCM(url)
    sent, sent_bytes, seconds = publish(publisher)
    # Let both write out what they hold, then stop them (each drains before it exits).
    time.sleep(1.0)
    for proc in procs:
        proc.send_signal(signal.SIGINT)
    for proc in procs:
        proc.communicate(timeout=60)
    result = (sent, sent_bytes, seconds, messages_in(ours_log), messages_in(theirs_log))
    for f in (ours_log, theirs_log, registry):
        f.unlink()
    return result


def cell_load(seconds, cloud_bytes):
    def publish(lc):
        small = [("DSA_STATUS", lcmtypes.dsa_status_t().encode()), ("DSA_COMMAND", lcmtypes.dsa_command_t().encode()),
                 ("CONTROLLER_STATUS", lcmtypes.controller_status_t().encode()),
                 ("FT_WRENCH", lcmtypes.wrench_t().encode())]
        frame = bytes(cloud_bytes)
        sent = sent_bytes = 0
        start = time.monotonic()
        for tick in range(int(seconds * 1000)):
            due = start + tick / 1000
            while time.monotonic() < due:
                pass
            for channel, data in small:
                lc.publish(channel, data)
                sent, sent_bytes = sent + 1, sent_bytes + len(data)
            if tick % 33 == 0:
                lc.publish("KINECT_POINTS", frame)
                sent, sent_bytes = sent + 1, sent_bytes + len(frame)
        return sent, sent_bytes, time.monotonic() - start
    return publish


def burst_load(count):
    def publish(lc):
        data = lcmtypes.wrench_t().encode()
        start = time.monotonic()
        for _ in range(count):
            lc.publish("FT_WRENCH", data)
        return count, count * len(data), time.monotonic() - start
    return publish


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the cell load (default 10)")
    parser.add_argument("--cloud-bytes", type=int, default=300_000, help="bytes of a KINECT_POINTS frame (default 300 kB)")
    parser.add_argument("--burst", type=int, default=50_000, help="messages of the burst (default 50000)")
    parser.add_argument("--quick", action="store_true", help="3 s and 10000 messages")
    args = parser.parse_args(argv)
    if args.quick:
        args.seconds, args.burst = 3.0, 10_000
    loads = [(f"cell {args.seconds:g} s: 4 x 1 kHz + {args.cloud_bytes // 1000} kB at 30 Hz",
              cell_load(args.seconds, args.cloud_bytes)),
             (f"burst: {args.burst} wrench_t", burst_load(args.burst))]
    rows = [("load", "first", "sent", "MB/s sent", "workcell_logger", "lcm-logger (reference)")]
    with tempfile.TemporaryDirectory(prefix="bench-logger-") as folder:
        for name, publish in loads:
            for ours_first in (True, False):
                sent, sent_bytes, seconds, ours, theirs = run_load(publish, ours_first, Path(folder))
                rows.append((name, "workcell_logger" if ours_first else "lcm-logger", sent,
                             f"{sent_bytes / 1e6 / seconds:.1f}", f"{ours} ({100 * ours / sent:.2f} %)",
                             f"{theirs} ({100 * theirs / sent:.2f} %)"))
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
