"""workcell.bus: the default LCM URL, $LCM_DEFAULT_URL, and the URL parser's errors."""
import pytest

from workcell import bus


def test_default_url_is_this_host_only():
    parsed = bus.parse_lcm_url(bus.DEFAULT_LCM_URL)
    assert (parsed.provider, parsed.group, parsed.port, parsed.ttl) == ("udpm", "239.255.76.67", 7667, 0)


def test_lcm_default_url_environment_wins_unless_empty():
    other = "udpm://239.255.76.68:7668?ttl=1"
    assert bus.default_url({"LCM_DEFAULT_URL": other}) == other
    assert bus.default_url({"LCM_DEFAULT_URL": ""}) == bus.DEFAULT_LCM_URL
    assert bus.default_url({}) == bus.DEFAULT_LCM_URL


def test_udpm_defaults_and_options():
    parsed = bus.parse_lcm_url("udpm://?ttl=1&recv_buf_size=2097152")
    assert (parsed.group, parsed.port, parsed.ttl, parsed.recv_buf_size) == ("239.255.76.67", 7667, 1, 2097152)
    assert parsed.is_multicast
    memq = bus.parse_lcm_url("memq://")
    assert memq.provider == "memq" and not memq.is_multicast


def test_unknown_udpm_options_are_kept_for_the_doctor():
    assert bus.parse_lcm_url("udpm://239.255.76.68:7668?ttl=0&recvbuf=5").unknown_options == ("recvbuf",)


@pytest.mark.parametrize("text, words", [
    ("239.255.76.67:7667", "not an LCM URL"),
    ("udp://239.255.76.67:7667", "unknown LCM provider"),
    ("udpm://192.168.1.4:7667", "not a multicast group"),
    ("udpm://239.255.76.300:7667", "not an IPv4 address"),
    ("udpm://239.255.76.67:70000", "port"),
    ("udpm://239.255.76.67:76x7", "port"),
    ("udpm://239.255.76.67:7667?ttl=256", "ttl="),
    ("udpm://239.255.76.67:7667?ttl=-1", "ttl="),
    ("udpm://239.255.76.67:7667?ttl", "malformed options"),
])
def test_bad_urls_say_what_is_wrong(text, words):
    with pytest.raises(ValueError, match=words):
        bus.parse_lcm_url(text)


def test_with_receive_buffer_adds_the_option_once_and_only_to_udpm():
    assert bus.with_receive_buffer("udpm://239.255.76.67:7667?ttl=0", 4096) == "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4096"
    assert bus.with_receive_buffer("udpm://239.255.76.67:7667", 4096) == "udpm://239.255.76.67:7667?recv_buf_size=4096"
    kept = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=100"
    assert bus.with_receive_buffer(kept, 4096) == kept
    assert bus.with_receive_buffer("memq://", 4096) == "memq://"
    assert bus.parse_lcm_url(bus.with_receive_buffer("udpm://239.255.76.67:7667?ttl=1", 4096)).recv_buf_size == 4096


def test_private_url_is_a_free_port_below_the_ephemeral_range():
    import socket
    seen = set()
    for _ in range(20):
        url = bus.parse_lcm_url(bus.private_url())
        assert url.provider == "udpm" and url.ttl == 0 and 20000 <= url.port <= 32767
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("", url.port))  # free when it was handed out
        seen.add(url.port)
    assert len(seen) > 10  # drawn at random: two cells started together do not meet
