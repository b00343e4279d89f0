"""workcell.doctor: the checks of this host's set-up and of what LCM needs on it, each with how
to fix what is wrong (the command is `tools/workcell doctor`, workcell.cli.doctor). The checks:

* the set-up (workcell.environment): the Debian packages of tools/debian-packages.txt, and the
  running .venv/ against requirements.lock, every missing, extra or other-version package named;

* the LCM URL in use (parsed: provider, group, port, ttl; ttl=0 keeps packets on this host,
  ttl=1 sends them on the LAN, more than 1 lets them cross routers) and $LCM_DEFAULT_URL;
* the multicast route: the group must route to an interface that is UP and has MULTICAST
  (from `ip -j route get GROUP` and `ip -j link`, else /proc/net/route and /sys/class/net);
* the interface given with --interface (the one that should carry LCM between machines);
* the kernel's receive buffers (net.core.rmem_max, rmem_default) against what a 640x480 Kinect
  at 30 Hz sends;
* a self-test on the URL: small messages and one 1 MB message on a random channel, counted and
  timed on the way back.

The parsers are plain
functions of text, so they are unit-tested on canned command output (python/tests/test_doctor.py).
"""
import contextlib
import dataclasses
import ipaddress
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

from workcell.bus import (DEFAULT_LCM_URL, UDPM_OPTIONS, effective_receive_buffer,
                          parse_lcm_url, read_sysctl)

ALL_MULTICAST = "224.0.0.0/4"

# What a 640x480 Kinect at 30 Hz puts on the bus per frame (docs/channels.md): RGB (rgb8),
# depth (mono16) and the point cloud of every 2nd pixel (xyz float32 + rgb bytes).
KINECT_WIDTH, KINECT_HEIGHT, KINECT_RATE_HZ = 640, 480, 30
KINECT_RGB_BYTES = KINECT_WIDTH * KINECT_HEIGHT * 3
KINECT_DEPTH_BYTES = KINECT_WIDTH * KINECT_HEIGHT * 2
KINECT_POINTS_BYTES = (KINECT_WIDTH // 2) * (KINECT_HEIGHT // 2) * (3 * 4 + 3)
KINECT_FRAME_BYTES = KINECT_RGB_BYTES + KINECT_DEPTH_BYTES + KINECT_POINTS_BYTES
# A receiver must queue one whole frame set while it decodes the previous one. The kernel charges
# each packet's bookkeeping to the buffer too (Linux doubles a requested SO_RCVBUF for that), so
# the buffer needs about twice the payload; rounded up to whole MiB.
MIB = 1 << 20
RECOMMENDED_RMEM = -(-2 * KINECT_FRAME_BYTES // MIB) * MIB

SELF_TEST_SMALL_COUNT = 20
SELF_TEST_SMALL_BYTES = 64
SELF_TEST_LARGE_BYTES = 1 << 20
SELF_TEST_SMALL_TIMEOUT_S = 0.5
SELF_TEST_LARGE_TIMEOUT_S = 2.0

OK, WARN, FAIL = "OK", "WARN", "FAIL"


@dataclasses.dataclass
class Check:
    """One line of the report: what was checked, how it went, and the fix when it did not."""
    name: str
    status: str
    detail: str
    fix: str = ""


# ----------------------------------------------------------------------------- parsers of host state

_NO_ROUTE_TYPES = ("unreachable", "prohibit", "blackhole")


def parse_route_get_json(text):
    """The device of `ip -j route get GROUP`, or None when the output names no route."""
    try:
        routes = json.loads(text) if text.strip() else []
    except json.JSONDecodeError:
        return None
    for route in routes if isinstance(routes, list) else []:
        if isinstance(route, dict) and route.get("dev") and route.get("type") not in _NO_ROUTE_TYPES:
            return route["dev"]
    return None


def parse_proc_net_route(text, destination):
    """The device /proc/net/route sends `destination` to (longest prefix), or None."""
    target = int(ipaddress.IPv4Address(destination))
    best = None
    for line in text.splitlines()[1:]:
        fields = line.split()
        if len(fields) < 8:
            continue
        try:
            # Addresses are hex in host byte order (little endian on the machines we run on).
            net = int.from_bytes(bytes.fromhex(fields[1]), "little")
            mask = int.from_bytes(bytes.fromhex(fields[7]), "little")
            flags = int(fields[3], 16)
        except ValueError:
            continue
        if not flags & 0x1 or target & mask != net:  # RTF_UP
            continue
        prefix = bin(mask).count("1")
        if best is None or prefix > best[0]:
            best = (prefix, fields[0])
    return best[1] if best else None


def parse_ip_link_json(text):
    """{interface: set of flags} from `ip -j link`."""
    links = json.loads(text)
    return {link["ifname"]: set(link.get("flags", [])) for link in links if "ifname" in link}


# Interface flags of <linux/if.h>, as /sys/class/net/IF/flags shows them.
_IFF_NAMES = {0x1: "UP", 0x8: "LOOPBACK", 0x1000: "MULTICAST"}


def flags_from_sysfs(value):
    """The flag names of a /sys/class/net/IF/flags value ("0x1009")."""
    bits = int(value.strip(), 16)
    return {name for bit, name in _IFF_NAMES.items() if bits & bit}


# ----------------------------------------------------------------------------- reading the host

def _run(command):
    """(return code, stdout, stderr) of a command, or None when it is not installed."""
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=10)
    except (FileNotFoundError, PermissionError):
        return None
    return done.returncode, done.stdout, done.stderr


def read_route(group):
    """(device or None, where it was read) for the multicast group."""
    result = _run(["ip", "-j", "route", "get", group])
    if result is not None:
        code, out, err = result
        if code == 0:
            return parse_route_get_json(out), f"ip route get {group}"
        if "unreachable" in err.lower():
            return None, f"ip route get {group}"
    # No iproute2, or one too old for -j: the kernel's main routing table.
    with open("/proc/net/route") as f:
        return parse_proc_net_route(f.read(), group), "/proc/net/route"


def read_links():
    """{interface: flags} from `ip -j link`, else /sys/class/net."""
    result = _run(["ip", "-j", "link"])
    if result is not None and result[0] == 0:
        return parse_ip_link_json(result[1])
    links = {}
    for name in sorted(os.listdir("/sys/class/net")):
        try:
            with open(os.path.join("/sys/class/net", name, "flags")) as f:
                links[name] = flags_from_sysfs(f.read())
        except (OSError, ValueError):  # not an interface (bonding_masters) or unreadable
            continue
    return links


# ----------------------------------------------------------------------------- the checks

def check_url(url):
    """What the URL means: where its packets go."""
    if not url.is_multicast:
        scope = {"memq": "in this process only", "file": "a log file, no network",
                 "tcpq": "through an lcm TCP hub (lcm-tcpq server)"}[url.provider]
        return Check("LCM URL", OK, f"{url.provider}: {scope}")
    where = f"udpm, group {url.group}, port {url.port}, ttl={url.ttl}"
    if url.unknown_options:
        return Check("LCM URL", WARN, f"{where}; LCM ignores option(s) {', '.join(url.unknown_options)}",
                     f"use only {' and '.join(UDPM_OPTIONS)}, e.g. {DEFAULT_LCM_URL}")
    if url.ttl == 0:
        return Check("LCM URL", OK, f"{where}: this host only")
    if url.ttl == 1:
        return Check("LCM URL", OK, f"{where}: this host and its LAN (other machines on the same link)")
    return Check("LCM URL", WARN, f"{where}: packets may cross {url.ttl - 1} router(s) beyond the LAN",
                 "use ttl=1 for a cell on one LAN (udpm://%s:%d?ttl=1)" % (url.group, url.port))


def check_default_url_env(environ, url_in_use):
    """$LCM_DEFAULT_URL: valid, and the same URL as the one checked?

    Every workcell process started without --lcm-url reads it (the Python tools and nodes through
    workcell.bus, sim_bridge, rt_controller and ft_calibrate through workcell/lcm_url.hpp, lcm-spy
    through liblcm). A launch does not: it uses its file's lcm_url or its --lcm-url.
    """
    value = environ.get("LCM_DEFAULT_URL")
    if not value:
        return Check("$LCM_DEFAULT_URL", OK, f"not set: every workcell process uses {DEFAULT_LCM_URL} "
                     "unless given --lcm-url")
    try:
        parse_lcm_url(value)
    except ValueError as error:
        return Check("$LCM_DEFAULT_URL", FAIL, str(error), "unset LCM_DEFAULT_URL or give it a valid URL")
    if value != url_in_use:
        return Check("$LCM_DEFAULT_URL", WARN,
                     f"set to {value}, not the URL checked ({url_in_use}): processes started without "
                     "--lcm-url use the variable's", f"check that one (tools/workcell doctor without "
                     f"--lcm-url), or give every process --lcm-url '{url_in_use}'")
    return Check("$LCM_DEFAULT_URL", OK, f"set to {value}: every workcell process uses it unless given "
                 "--lcm-url (a launch uses its file's lcm_url or --lcm-url)")


def check_multicast_route(url, route_dev, links, interface=None, source="ip route get"):
    """Does the group route to an interface that can carry multicast for this ttl?"""
    name = "multicast route"
    group = url.group
    if route_dev is None:
        if url.ttl == 0:
            return Check(name, FAIL, f"no route for {group} ({source}): LCM cannot open its socket",
                         _lo_fix(links))
        return Check(name, FAIL, f"no route for {group} ({source})",
                     f"sudo ip route add {ALL_MULTICAST} dev {interface or _lan_guess(links)}")
    flags = links.get(route_dev, set())
    facts = f"{group} routes to {route_dev} ({', '.join(sorted(flags)) or 'no flags'})"
    if url.ttl == 0:
        if "UP" not in flags or "MULTICAST" not in flags:
            fix = "sudo ip link set lo multicast on" if route_dev == "lo" else _lo_fix(links)
            return Check(name, FAIL, f"{facts}: it must be UP with MULTICAST", fix)
        return Check(name, OK, f"{facts}; ttl=0 keeps the packets on this host")
    lan = interface or _lan_guess(links)
    if "LOOPBACK" in flags:
        return Check(name, FAIL, f"{facts}: with ttl={url.ttl} the packets must leave the host, "
                     "but this route keeps them on it", f"sudo ip route replace {ALL_MULTICAST} dev {lan}")
    if "UP" not in flags or "MULTICAST" not in flags:
        return Check(name, FAIL, f"{facts}: it must be UP with MULTICAST",
                     f"sudo ip link set {route_dev} up multicast on")
    if interface and route_dev != interface:
        return Check(name, FAIL, f"{facts}, not to {interface}: other machines on {interface} "
                     "will not hear this host", f"sudo ip route replace {ALL_MULTICAST} dev {interface}")
    return Check(name, OK, f"{facts}; ttl={url.ttl} reaches the machines on that link")


def _lo_fix(links):
    """The fix that makes one-host LCM work with no network at all: multicast over loopback."""
    steps = []
    if "MULTICAST" not in links.get("lo", set()):
        steps.append("sudo ip link set lo multicast on")
    steps.append(f"sudo ip route add {ALL_MULTICAST} dev lo")
    return "; ".join(steps)


def _lan_guess(links):
    """The first UP, MULTICAST, non-loopback interface: the likely LAN (a placeholder if none)."""
    for name, flags in links.items():
        if {"UP", "MULTICAST"} <= flags and "LOOPBACK" not in flags:
            return name
    return "<LAN interface>"


def check_interface(interface, links, ttl):
    """The interface named with --interface exists, is up and carries multicast (off the host if ttl>0)."""
    name = f"interface {interface}"
    if interface not in links:
        return Check(name, FAIL, f"no such interface (this host has {', '.join(links) or 'none'})",
                     "name one of those with --interface (ip -br link lists them)")
    flags = links[interface]
    if "LOOPBACK" in flags and ttl > 0:
        return Check(name, FAIL, f"{interface} is the loopback: it never reaches another machine",
                     f"name the LAN interface, e.g. --interface {_lan_guess(links)}")
    missing = [f for f in ("UP", "MULTICAST") if f not in flags]
    if missing:
        return Check(name, FAIL, f"{', '.join(sorted(flags)) or 'no flags'}: not {' and '.join(missing)}",
                     f"sudo ip link set {interface} up multicast on")
    return Check(name, OK, ", ".join(sorted(flags)))


def check_receive_buffers(url, rmem_default, rmem_max):
    """Kernel receive buffers against a 640x480 Kinect stream at 30 Hz."""
    name = "receive buffer"
    if rmem_default is None or rmem_max is None:
        return Check(name, WARN, "cannot read /proc/sys/net/core/rmem_max and rmem_default",
                     "check them with: sysctl net.core.rmem_max net.core.rmem_default")
    stream = (f"a {KINECT_WIDTH}x{KINECT_HEIGHT} Kinect at {KINECT_RATE_HZ} Hz sends "
              f"{KINECT_FRAME_BYTES / 1e6:.2f} MB per frame (RGB, depth, points; "
              f"{KINECT_FRAME_BYTES * KINECT_RATE_HZ / 1e6:.0f} MB/s): needs {RECOMMENDED_RMEM} B")
    fix = f"sudo sysctl -w net.core.rmem_max={RECOMMENDED_RMEM} net.core.rmem_default={RECOMMENDED_RMEM}"
    if not url.is_multicast:
        return Check(name, OK, f"rmem_max {rmem_max} B, rmem_default {rmem_default} B (unused by {url.provider})")
    have = effective_receive_buffer(url, rmem_default, rmem_max)
    source = (f"2 x min(recv_buf_size {url.recv_buf_size}, rmem_max {rmem_max})" if url.recv_buf_size
              else f"rmem_default; the URL sets no recv_buf_size")
    if have < RECOMMENDED_RMEM:
        hint = ""
        if not url.recv_buf_size and 2 * rmem_max >= RECOMMENDED_RMEM:
            hint = f" (or, without root, add &recv_buf_size={RECOMMENDED_RMEM // 2} to the URL)"
        return Check(name, WARN, f"LCM sockets get {have} B ({source}); {stream}; large frames will be lost",
                     fix + hint)
    return Check(name, OK, f"LCM sockets get {have} B ({source}); {stream}")


# ----------------------------------------------------------------------------- the self-test

@dataclasses.dataclass
class SelfTestResult:
    small_sent: int
    small_received: int
    round_trips_s: list
    large_received: bool
    lcm_warnings: str = ""


def run_self_test(url_text, small_count=SELF_TEST_SMALL_COUNT):
    """Publish small messages one at a time and one 1 MB message on a random channel; count them back.

    Over udpm, sender and receiver are separate LCM instances (separate sockets), as two processes
    would be; memq:// is one process's bus, so there they are one instance. Raises
    OSError/RuntimeError when LCM cannot open the URL.
    """
    import lcm

    channel = "WORKCELL_DOCTOR_" + uuid.uuid4().hex[:12].upper()
    with _captured_stderr() as captured:
        sender = lcm.LCM(url_text)
        receiver = sender if url_text.startswith("memq://") else lcm.LCM(url_text)
        inbox = []
        subscription = receiver.subscribe(channel, lambda _channel, data: inbox.append(data))
        try:
            round_trips = []
            for i in range(small_count):
                payload = i.to_bytes(4, "big") + os.urandom(SELF_TEST_SMALL_BYTES - 4)
                started = time.perf_counter()
                sender.publish(channel, payload)
                if _wait_for(receiver, inbox, payload, SELF_TEST_SMALL_TIMEOUT_S):
                    round_trips.append(time.perf_counter() - started)
            large = os.urandom(SELF_TEST_LARGE_BYTES)
            sender.publish(channel, large)
            large_received = _wait_for(receiver, inbox, large, SELF_TEST_LARGE_TIMEOUT_S)
        finally:
            receiver.unsubscribe(subscription)
    return SelfTestResult(small_count, len(round_trips), round_trips, large_received, captured.text)


def _wait_for(receiver, inbox, payload, timeout_s):
    """Handle messages until `payload` arrives (True) or the timeout passes (False)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if payload in inbox:
            inbox.clear()
            return True
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        receiver.handle_timeout(max(1, int(left * 1000)))


class _Captured:
    text = ""


@contextlib.contextmanager
def _captured_stderr():
    """Collect what the LCM C library writes to file descriptor 2 (its buffer warnings)."""
    captured = _Captured()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            captured.text = sink.read().decode(errors="replace")


def check_self_test(url, result, large_retry=None):
    """Judge a self-test. `large_retry` is whether the 1 MB message arrived with recv_buf_size set."""
    name = "self-test"
    if result.small_received == 0:
        fix = ("fix the multicast route above" if url.is_multicast else "check the LCM URL")
        if url.is_multicast and url.ttl > 0:
            fix += f"; a firewall must let UDP to {url.group} port {url.port} in " \
                   f"(sudo iptables -I INPUT -p udp -d {url.group} --dport {url.port} -j ACCEPT)"
        return Check(name, FAIL, f"0/{result.small_sent} messages came back on {url.text}", fix)
    rtt = sorted(result.round_trips_s)
    timing = f"round trip median {statistics.median(rtt) * 1e3:.2f} ms, max {rtt[-1] * 1e3:.2f} ms"
    small = f"{result.small_received}/{result.small_sent} small messages back, {timing}"
    if result.small_received < result.small_sent:
        return Check(name, WARN, f"{small}: some were lost on a quiet bus",
                     "check the receive buffers above and what else loads this host")
    if not result.large_received:
        detail = f"{small}; the 1 MB message was lost (receive buffer too small for it)"
        fix = f"sudo sysctl -w net.core.rmem_max={RECOMMENDED_RMEM} net.core.rmem_default={RECOMMENDED_RMEM}"
        if large_retry:
            detail += f"; with recv_buf_size={large_retry} in the URL it arrives"
            fix += f" (or add &recv_buf_size={large_retry} to the URL of the receivers of images)"
        return Check(name, WARN, detail, fix)
    return Check(name, OK, f"{small}; the 1 MB message came back intact")


def self_test_check(url, rmem_max):
    """Run the self-test on the URL and judge it; a URL LCM cannot open FAILs."""
    try:
        result = run_self_test(url.text)
    except (OSError, RuntimeError) as error:
        return Check("self-test", FAIL, f"LCM cannot open {url.text}: {error}",
                     "fix the checks above (the multicast route first)")
    retry = None
    only_large_lost = result.small_received and not result.large_received
    if url.is_multicast and only_large_lost and not url.recv_buf_size and rmem_max:
        retry = _large_with_recv_buf(url, rmem_max)
    return check_self_test(url, result, retry)


def _large_with_recv_buf(url, rmem_max):
    """The recv_buf_size with which a 1 MB message does arrive on this host, or None."""
    size = min(RECOMMENDED_RMEM // 2, rmem_max)
    separator = "&" if "?" in url.text else "?"
    try:
        retry = run_self_test(f"{url.text}{separator}recv_buf_size={size}", small_count=1)
    except (OSError, RuntimeError):
        return None
    return size if retry.large_received else None


# ----------------------------------------------------------------------------- report

def run_checks(url, interface=None, environ=os.environ):
    """Every check, in the order a person would fix them."""
    checks = [check_url(url), check_default_url_env(environ, url.text)]
    links = {}
    if url.is_multicast or interface:
        links = read_links()
    if interface:
        checks.append(check_interface(interface, links, url.ttl))
    if url.is_multicast:
        route_dev, source = read_route(url.group)
        checks.append(check_multicast_route(url, route_dev, links, interface, source))
    rmem_max = read_sysctl("net.core.rmem_max")
    checks.append(check_receive_buffers(url, read_sysctl("net.core.rmem_default"), rmem_max))
    if url.provider in ("udpm", "memq"):
        checks.append(self_test_check(url, rmem_max))
    return checks


def format_report(checks):
    """The table: status, check, detail; a `fix:` line under each WARN and FAIL."""
    width = max(len(c.name) for c in checks)
    lines = []
    for check in checks:
        lines.append(f"{check.status:<5} {check.name:<{width}}  {check.detail}")
        if check.status != OK and check.fix:
            lines.append(f"{'':<5} {'':<{width}}  fix: {check.fix}")
    failures = sum(c.status == FAIL for c in checks)
    warnings = sum(c.status == WARN for c in checks)
    lines.append("")
    lines.append(f"{failures} failure(s), {warnings} warning(s)"
                 + ("" if failures else ": this host is set up, and LCM works on it"))
    return "\n".join(lines)


def setup_checks():
    """The set-up's own lines first (workcell.environment): Debian packages and .venv/ against the
    lock; the environment checked is the one running the doctor."""
    from workcell import environment
    rows, _ = environment.report(venv=Path(sys.prefix))
    checks, fix = [], "tools/workcell setup"
    for status, what, detail in rows:
        if status:
            checks.append(Check(what, status, detail, fix if status != OK else ""))
        else:  # a drift line under the row above it
            checks[-1].detail += f"\n    {detail}"
    return checks
