"""The logger's registry through cli.log's helpers: the --types file it hands workcell_logger (the
build's types, each with its nested ones; no name left on disk), the command line, a missing
build, and the logger's refusals (a damaged registry named by its byte offset, an existing log,
a bad argument) — on LCM's in-process memq:// transport, no network."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import workcell
from workcell import logtypes, paths
from workcell.cli import log as cli_log
from workcell.lcm_tools import ToolError

LOGGER = paths.binary_path(*cli_log.LOGGER)
needs_logger = pytest.mark.skipif(not os.access(LOGGER, os.X_OK), reason="workcell_logger not built")


def test_registry_file_holds_the_builds_types_and_leaves_no_name_on_disk():
    with cli_log.registry_file() as (fd, path):
        assert path == f"/dev/fd/{fd}"
        # The folder it was written in is gone already: nothing outlives the run.
        target = os.readlink(f"/proc/self/fd/{fd}")
        assert target.endswith("(deleted)"), target
        assert not Path(target.removesuffix(" (deleted)")).parent.exists()
        data = Path(path).read_bytes()
    with pytest.raises(OSError):
        os.fstat(fd)  # closed with the block
    assert data == logtypes.registry_bytes()
    events = logtypes.read_registry(data)
    build = logtypes.build_types()
    assert set(events) == set(build)
    by_name = {t.name: t for t in build.values()}
    for fingerprint, event in events.items():
        described = logtypes.decode_types_event(event)
        assert described == logtypes.closure(by_name, build[fingerprint].name)
        assert described[-1].fingerprint == fingerprint  # the type itself last, after what it nests


def test_registry_file_of_chosen_types():
    build = logtypes.build_types()
    pose = next(t for t in build.values() if t.name == "workcell.pose_t")
    with cli_log.registry_file({pose.fingerprint: pose}) as (_, path):
        assert logtypes.read_registry(Path(path).read_bytes()) == {
            pose.fingerprint: logtypes.encode_types_event([pose])}


def test_logger_command_puts_the_log_last_and_the_channel_only_when_given():
    assert cli_log.logger_command("/b/workcell_logger", "udpm://x", None, "/dev/fd/5", Path("/l/a.lcmlog")) == [
        "/b/workcell_logger", "--lcm-url", "udpm://x", "--types", "/dev/fd/5", "--stop-with-parent", "/l/a.lcmlog"]
    assert cli_log.logger_command("L", "u", "A|B", "R", "P")[-3:] == ["--channel", "A|B", "P"]


def test_a_missing_logger_says_run_build_and_writes_no_log(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(workcell, "BUILD_DIR", str(tmp_path / "no-build"))
    with pytest.raises(ToolError, match=r"workcell_logger is not built: run tools/workcell build"):
        cli_log.logger_binary()
    assert cli_log.main(["--dir", str(tmp_path / "logs"), "--lcm-url", "memq://"]) == 1
    err = capsys.readouterr().err
    assert "not built: run tools/workcell build" in err
    assert not list(tmp_path.glob("logs/*.lcmlog"))


def test_wait_for_file_ends_with_the_file_or_with_the_child(tmp_path):
    target = tmp_path / "made.lcmlog"
    maker = subprocess.Popen([sys.executable, "-c", f"import time; time.sleep(0.2); open({str(target)!r}, 'w'); "
                              "time.sleep(60)"])
    try:
        assert cli_log.wait_for_file(target, maker) and target.exists()
    finally:
        maker.kill()
        maker.wait()
    quitter = subprocess.Popen([sys.executable, "-c", "pass"])
    assert not cli_log.wait_for_file(tmp_path / "never.lcmlog", quitter)


def run_logger(*args, pass_fds=(), timeout=30):
    done = subprocess.run([str(LOGGER), *args], capture_output=True, text=True, timeout=timeout, pass_fds=pass_fds)
    return done.returncode, done.stderr


@needs_logger
def test_the_logger_takes_the_registry_as_cli_log_hands_it(tmp_path):
    out = tmp_path / "a.lcmlog"
    with cli_log.registry_file() as (fd, registry):
        logger = subprocess.Popen([str(LOGGER), "--lcm-url", "memq://", "--types", registry, str(out)],
                                  stderr=subprocess.PIPE, text=True, pass_fds=(fd,))
    try:
        # It creates the file once the registry is read and LCM is open; then a signal stops it.
        while not out.exists():
            assert logger.poll() is None, logger.stderr.read()
            time.sleep(0.01)
        logger.send_signal(signal.SIGTERM)
        _, err = logger.communicate(timeout=30)
    finally:
        if logger.poll() is None:
            logger.kill()
    assert logger.returncode == 0, err
    n = len(logtypes.build_types())
    assert f"0 events, 0 bytes, 0 of {n} types described, 0 unknown, 0 dropped" in err
    assert out.stat().st_size == 0


@needs_logger
def test_with_stop_with_parent_a_killed_parent_still_closes_the_log(tmp_path):
    """cli.log passes --stop-with-parent: a kill -9 of it leaves no logger behind, and the logger
    ends as on SIGTERM (file closed, summary printed)."""
    registry = logtypes.write_registry(tmp_path / "types")
    out = tmp_path / "a.lcmlog"
    command = [str(LOGGER), "--lcm-url", "memq://", "--types", str(registry), "--stop-with-parent", str(out)]
    parent = subprocess.Popen([sys.executable, "-c", f"import subprocess, time; print(subprocess.Popen({command!r}).pid, "
                               "flush=True); time.sleep(600)"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    logger_pid = int(parent.stdout.readline())
    try:
        while not out.exists():
            assert parent.poll() is None, parent.stderr.read()
            time.sleep(0.01)
        parent.kill()
        # The logger shares the parent's pipes: they reach their end once the logger has exited.
        _, err = parent.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        os.kill(logger_pid, signal.SIGKILL)
        pytest.fail("the logger outlived its killed parent")
    finally:
        if parent.poll() is None:
            parent.kill()
        parent.wait()
    assert f"workcell_logger: {out}: 0 events, 0 bytes" in err, err


def cut_registries():
    good = logtypes.registry_bytes()
    first = 8 + 12 + int.from_bytes(good[16:20], "big")
    yield "no magic", b"WCTYPES2" + good[8:], 0, "no WCTYPES1"
    yield "cut header", good[:first + 5], first, "inside a record's header"
    yield "cut event", good[:first - 3], 16, "runs past the end"
    wrong = bytearray(good)
    wrong[20] ^= 0xFF
    yield "not a types event", bytes(wrong), 20, "no types event"
    yield "twice", good[:first] + good[8:first], first, "second record"


@needs_logger
@pytest.mark.parametrize("name, data, offset, words", list(cut_registries()), ids=[c[0] for c in cut_registries()])
def test_a_damaged_registry_is_refused_naming_its_byte_offset(tmp_path, name, data, offset, words):
    registry = tmp_path / "types"
    registry.write_bytes(data)
    code, err = run_logger("--lcm-url", "memq://", "--types", str(registry), str(tmp_path / "a.lcmlog"))
    assert code == 2
    assert words in err and err.rstrip().endswith(f"at byte {offset}"), err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "a.lcmlog").exists()


@needs_logger
def test_the_logger_never_overwrites_and_refuses_bad_arguments(tmp_path):
    registry = logtypes.write_registry(tmp_path / "types")
    existing = tmp_path / "old.lcmlog"
    existing.write_bytes(b"an older log")
    code, err = run_logger("--lcm-url", "memq://", "--types", str(registry), str(existing))
    assert code == 2 and "exists; the logger never overwrites a log" in err
    assert existing.read_bytes() == b"an older log"
    for args, words in [((str(tmp_path / "b.lcmlog"),), "--types REGISTRY is required"),
                        (("--types", str(registry)), "give the output file"),
                        (("--types", str(tmp_path / "missing"), str(tmp_path / "c.lcmlog")),
                         "cannot read the types registry"),
                        (("--types", str(registry), "--max-unwritten-mb", "0", str(tmp_path / "d.lcmlog")),
                         "--max-unwritten-mb '0'"),
                        (("--types", str(registry), str(tmp_path / "e"), str(tmp_path / "f")), "one output file")]:
        code, err = run_logger("--lcm-url", "memq://", *args)
        assert code == 2 and words in err.splitlines()[0], (args, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.lcmlog", "types"]
