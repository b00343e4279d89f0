"""workcell.bus: what every workcell process needs to join the bus: the URL and the message types.

    DEFAULT_LCM_URL          udpm://239.255.76.67:7667?ttl=0 (ttl=0: nothing leaves the host)
    default_url()            $LCM_DEFAULT_URL if set and not empty, else DEFAULT_LCM_URL
    parse_lcm_url(text)      an LcmUrl (provider, group, port, ttl, recv_buf_size), or a
                             ValueError that says what is wrong with the text
    with_receive_buffer(url, size)   the URL asking for a bigger socket receive buffer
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
