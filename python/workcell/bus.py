"""workcell.bus: what every workcell process needs to join the bus: the URL and the message types.

    DEFAULT_LCM_URL          udpm://239.255.76.67:7667?ttl=0 (ttl=0: nothing leaves the host)
    default_url()            $LCM_DEFAULT_URL if set and not empty, else DEFAULT_LCM_URL
    parse_lcm_url(text)      an LcmUrl (provider, group, port, ttl, recv_buf_size), or a
                             ValueError that says what is wrong with the text
    with_receive_buffer(url, size)   the URL asking for a bigger socket receive buffer
    message_size_limit(url)  the largest message the bus carries reliably (a BusLimit), and
    check_message_size(channel, size, limit)   MessageTooLarge naming the size, the limit and the fix
    private_url()            a udpm URL on a port of its own, for a cell that must not meet
                             another (tests, trials, demonstration runs)
    message_types(Error)     workcell.lcmtypes, or Error("... not built ...; run tools/workcell
                             build ...") before the first build

The order of default_url() is liblcm's own (`lcm_create(NULL)`) and the `lcm` module's; the C++
processes follow it too (lcmtypes/include/workcell/lcm_url.hpp), so a process started without
--lcm-url joins the same bus whichever language it is written in. docs/many_machines.md says
when to change the URL.
"""
import dataclasses
import ipaddress
import os
import random
import socket
import urllib.parse

import workcell

DEFAULT_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
# What LCM itself fills in when a udpm URL leaves the group or the port out.
LCM_DEFAULT_GROUP = "239.255.76.67"
LCM_DEFAULT_PORT = 7667
KNOWN_PROVIDERS = ("udpm", "memq", "file", "tcpq")
UDPM_OPTIONS = ("ttl", "recv_buf_size")
# liblcm's own bound on one message (LCM_MAX_MESSAGE_SIZE in lcm.h); publish refuses larger ones.
LCM_MAX_MESSAGE_SIZE = 1 << 28
# Where Linux keeps the socket buffer sizes (net.core.rmem_default / rmem_max).
SYSCTL_ROOT = "/proc/sys"


def private_url() -> str:
    """A multicast URL of its own (ttl=0: this host only) on a port below Linux's ephemeral range
    (32768-60999), where some socket's own port could already hold it ("bind: Address already in
    use" stalled a grasp run), and that this host can bind now."""
    for _ in range(50):
        port = random.randint(20000, 32767)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind(("", port))
            except OSError:
                continue
        return f"udpm://{LCM_DEFAULT_GROUP}:{port}?ttl=0"
    raise RuntimeError("no free UDP port in 20000-32767 for a private LCM URL")


@dataclasses.dataclass
class LcmUrl:
    """A parsed LCM URL. For udpm: group, port, ttl and the receive buffer LCM requests (0 = none)."""
    text: str
    provider: str
    group: str = ""
    port: int = 0
    ttl: int = 0
    recv_buf_size: int = 0
    unknown_options: tuple = ()

    @property
    def is_multicast(self):
        return self.provider == "udpm"


def default_url(environ=os.environ):
    """The URL to use without --lcm-url: $LCM_DEFAULT_URL if set and not empty, else DEFAULT_LCM_URL."""
    return environ.get("LCM_DEFAULT_URL") or DEFAULT_LCM_URL


def message_types(error_class=RuntimeError):
    """The generated message types (workcell.lcmtypes); `error_class` says how to get them if absent.

    Modules call this where they need the types, not at import, so that their --help answers and
    their errors read well before the first build.
    """
    try:
        from workcell import lcmtypes
    except ImportError:
        raise error_class("the workcell message types are not built (no lcmtypes.py in %s/python/"
                          "workcell); run tools/workcell build or set WORKCELL_BUILD_DIR"
                          % workcell.BUILD_DIR) from None
    return lcmtypes


def parse_lcm_url(text):
    """Parse an LCM URL (`provider://network?option=value&...`); ValueError says what is wrong."""
    if "://" not in text:
        raise ValueError(f"not an LCM URL: {text!r} (expected e.g. {DEFAULT_LCM_URL})")
    provider, rest = text.split("://", 1)
    if provider not in KNOWN_PROVIDERS:
        raise ValueError(f"unknown LCM provider {provider!r} in {text!r} "
                         f"(LCM knows {', '.join(KNOWN_PROVIDERS)})")
    network, _, query = rest.partition("?")
    try:
        options = dict(urllib.parse.parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)))
    except ValueError:
        raise ValueError(f"malformed options {query!r} in {text!r} (expected name=value&name=value)")
    if provider != "udpm":
        return LcmUrl(text, provider, unknown_options=tuple(options))
    group, port = _parse_udpm_network(network, text)
    return LcmUrl(text, provider, group, port,
                  ttl=_int_option(options, "ttl", 0, 0, 255, text),
                  recv_buf_size=_int_option(options, "recv_buf_size", 0, 1, 2**31 - 1, text),
                  unknown_options=tuple(o for o in options if o not in UDPM_OPTIONS))


def with_receive_buffer(url, size):
    """`url` asking for a `size`-byte receive buffer, unless it is not udpm or already asks for one.

    The kernel caps the request at net.core.rmem_max (tools/workcell doctor shows both)."""
    parsed = parse_lcm_url(url)
    if not parsed.is_multicast or parsed.recv_buf_size:
        return url
    return f"{url}{'&' if '?' in url else '?'}recv_buf_size={int(size)}"


def _parse_udpm_network(network, text):
    group, _, port_text = network.partition(":")
    group = group or LCM_DEFAULT_GROUP
    try:
        address = ipaddress.IPv4Address(group)
    except ValueError:
        raise ValueError(f"{group!r} in {text!r} is not an IPv4 address")
    if not address.is_multicast:
        raise ValueError(f"{group} in {text!r} is not a multicast group (224.0.0.0 - 239.255.255.255)")
    if not port_text:
        return group, LCM_DEFAULT_PORT
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise ValueError(f"port {port_text!r} in {text!r} is not a number 1-65535")
    return group, int(port_text)


def _int_option(options, name, default, low, high, text):
    if name not in options:
        return default
    value = options[name]
    if not value.isdigit() or not low <= int(value) <= high:
        raise ValueError(f"{name}={value!r} in {text!r} must be a whole number {low}-{high}")
    return int(value)


# ---- what the bus carries reliably -------------------------------------------------------------

class MessageTooLarge(ValueError):
    """A message larger than the bus reliably carries; refused before it is sent, because udpm
    would lose it without a word (its fragments overflow the receiver's socket buffer)."""


@dataclasses.dataclass(frozen=True)
class BusLimit:
    """The largest message the bus carries reliably, in bytes, and what sets it (for messages)."""
    size: int
    source: str
    fix: str = ""


def read_sysctl(name, root=SYSCTL_ROOT):
    """An integer under /proc/sys (net.core.rmem_max -> /proc/sys/net/core/rmem_max), or None."""
    try:
        with open(os.path.join(root, *name.split("."))) as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def effective_receive_buffer(url, rmem_default, rmem_max):
    """The receive buffer the kernel gives an LCM socket on this URL (a parsed LcmUrl).

    LCM asks for recv_buf_size with SO_RCVBUF; Linux caps the request at rmem_max and doubles it
    (socket(7): the other half pays for its own bookkeeping). Without the option the socket keeps
    rmem_default. None when a value it needs is unknown."""
    if url.recv_buf_size:
        return None if rmem_max is None else 2 * min(url.recv_buf_size, rmem_max)
    return rmem_default


def message_size_limit(url, sysctl=None):
    """The largest message (encoded bytes) the bus of `url` carries reliably, as a BusLimit.

    udpm sends a large message as ~64 KB fragments that all have to sit in the receiver's socket
    buffer until LCM's thread reassembles them; a message larger than that buffer loses
    fragments, and the receiver drops the whole message without a word (the issue's 5000-knot
    trajectory, ~230 KB against the default 212,992 B: 0 of 3 arrived). So the limit derives from
    the receive buffer, taken from the sender's own URL: the cell's processes share one URL. It is
    half of the buffer, because the buffer is not the message's alone: the kernel charges each
    fragment its whole allocation (more than its payload), and one socket per LCM instance takes
    every message on the group, so the 1 kHz servo traffic and camera frames queue beside the
    fragments (a 208,788 B command under the 212,992 B buffer was lost 1 time in 3 with the cell
    running). Other providers (memq, file, tcpq) have no such buffer: only LCM's own maximum applies.
    `url`: text, a parsed LcmUrl, or None (an in-process bus)."""
    maximum = BusLimit(LCM_MAX_MESSAGE_SIZE, "LCM's maximum message size")
    if url is None:
        return maximum
    parsed = url if isinstance(url, LcmUrl) else parse_lcm_url(url)
    if not parsed.is_multicast:
        return maximum
    sysctl = sysctl or read_sysctl
    rmem_default, rmem_max = sysctl("net.core.rmem_default"), sysctl("net.core.rmem_max")
    have = effective_receive_buffer(parsed, rmem_default, rmem_max)
    if have is None:
        return maximum  # not Linux, or /proc hidden: nothing known to check against
    if parsed.recv_buf_size:
        source = (f"the receive buffer of {parsed.text} (2 x min(recv_buf_size {parsed.recv_buf_size}, "
                  f"net.core.rmem_max {rmem_max}))")
        fix = ("a larger recv_buf_size on the receiver's URL needs a larger net.core.rmem_max "
               "(sudo sysctl -w net.core.rmem_max=BYTES)" if parsed.recv_buf_size >= rmem_max
               else "a larger recv_buf_size on the receiver's URL")
    else:
        source = f"the receive buffer of {parsed.text} (net.core.rmem_default {rmem_default}; the URL sets no recv_buf_size)"
        fix = f"add &recv_buf_size=BYTES to the receiver's URL (up to net.core.rmem_max {rmem_max})"
    if have // 2 >= LCM_MAX_MESSAGE_SIZE:
        return maximum
    return BusLimit(have // 2, f"half of {have} bytes, {source},", fix)


def check_message_size(channel, size, limit, fewer=""):
    """MessageTooLarge when `size` encoded bytes exceed `limit` (a BusLimit); `fewer` names what
    the sender could send less of (e.g. "fewer trajectory knots")."""
    if size <= limit.size:
        return
    fixes = [f for f in (fewer, limit.fix) if f]
    raise MessageTooLarge(f"{channel}: the message is {size} bytes, above the {limit.size} bytes {limit.source} "
                          f"carries reliably; it would be lost, so it was not sent"
                          + (f"; fix: {', or '.join(fixes)}" if fixes else ""))
