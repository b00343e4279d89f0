"""bench_log_decode: reading a big log by the types it carries vs by this build's types.

The same messages are written twice: once as the logger writes them (a types event before the first
message of each type) and once without types (the reference: decoded with the build's classes, as
before logs carried types). Each reading is timed on both, best of --repeats, in the same run; the
cache of generated classes is a fresh temporary folder, so the first typed reading (lcm-gen runs)
is reported on its own row.

    python bench/bench_log_decode.py [--seconds S] [--repeats N]
"""
import argparse
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import lcm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tables import print_table  # noqa: E402

from workcell import lcmtypes, logfile, logtypes  # noqa: E402

START_UTIME = 1_700_000_000_000_000


def write_log(path, seconds, typed):
    """1 kHz CONTROLLER_STATUS and FT_WRENCH for `seconds`; with `typed`, the types events first."""
    by_name = {t.name: t for t in logtypes.build_types().values()}
    log = lcm.EventLog(str(path), "w", overwrite=True)
    if typed:
        for name in ("workcell.controller_status_t", "workcell.wrench_t"):
            log.write_event(START_UTIME, logtypes.TYPES_CHANNEL,
                            logtypes.encode_types_event(logtypes.closure(by_name, name)))
    status, ft = lcmtypes.controller_status_t(), lcmtypes.wrench_t()
    status.num_joints = 6
    status.joint_position = status.joint_velocity = status.joint_reference = status.joint_torque = [0.0] * 6
    ft.frame = "ft_sensor"
    for i in range(int(seconds * 1000)):
        status.utime = ft.utime = 1000 * i
        status.seq = ft.seq = i
        status.joint_position = [1e-4 * i + j for j in range(6)]
        ft.force = [0.0, 0.0, -9.81 - 1e-5 * i]
        log.write_event(START_UTIME + 1000 * i, "CONTROLLER_STATUS", status.encode())
        log.write_event(START_UTIME + 1000 * i + 300, "FT_WRENCH", ft.encode())
    log.close()
    return path


def best(function, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def readings(path):
    def columns():
        logfile.read_columns(path, {"CONTROLLER_STATUS": ["joint_position", "tcp_pose.position"],
                                    "FT_WRENCH": ["force"]})

    def index_columns():
        with logfile.LogIndex(path) as index:
            index.columns("CONTROLLER_STATUS", ["joint_position", "tcp_pose.position"])
            index.columns("FT_WRENCH", ["force"])

    def index_messages():
        with logfile.LogIndex(path) as index:
            for i in range(0, len(index.channel("CONTROLLER_STATUS")), 10):
                index.message("CONTROLLER_STATUS", i)

    def channel():
        logfile.read_channel(path, "FT_WRENCH")

    def replay():
        logfile.replay_to_python(path, {}, default_handler=lambda channel, msg: None)

    return [("read_columns, 2 channels", columns), ("LogIndex + columns", index_columns),
            ("LogIndex.message, every 10th status", index_messages), ("read_channel FT_WRENCH", channel),
            ("replay_to_python, every message", replay)]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds of 1 kHz status + wrench (default 60)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        os.environ[logtypes.CACHE_ENV] = str(Path(folder) / "cache")
        plain = write_log(Path(folder) / "plain.lcm", args.seconds, typed=False)
        typed = write_log(Path(folder) / "typed.lcm", args.seconds, typed=True)
        events = 2 * int(args.seconds * 1000)
        print("%d events (%.1f MB), best of %d; reference: the same log without types (the build's classes)"
              % (events, typed.stat().st_size / 1e6, args.repeats))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", logfile.LogTypesWarning)
            start = time.perf_counter()
            logfile.read_columns(typed, {"CONTROLLER_STATUS": ["seq"], "FT_WRENCH": ["seq"]})
            cold = time.perf_counter() - start
            rows = [("reading", "build's types [s]", "log's types [s]", "log / build")]
            rows.append(("read_columns, first (lcm-gen, cache empty)", "-", "%.3f" % cold, "-"))
            for (name, on_plain), (_, on_typed) in zip(readings(plain), readings(typed)):
                a, b = best(on_plain, args.repeats), best(on_typed, args.repeats)
                rows.append((name, "%.3f" % a, "%.3f" % b, "%.2f" % (b / a)))
        print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
