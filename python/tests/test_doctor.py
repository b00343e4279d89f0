"""workcell.doctor: the host-state parsers on canned output, the judgements (URL, route, buffers,
self-test), and the whole doctor on this machine (it must pass here: no FAIL). The URL parser
itself is workcell.bus's (test_bus.py)."""
import os
import random
import subprocess
import sys

from workcell import bus, doctor
from workcell.doctor import FAIL, OK, WARN

ROUTE_GET_ETH0 = ('[{"type":"multicast","dst":"239.255.76.67","dev":"eth0","prefsrc":"192.0.2.2",'
                  '"flags":[],"uid":0,"cache":["mc"]}]')
ROUTE_GET_LO = '[{"type":"multicast","dst":"239.255.76.67","dev":"lo","prefsrc":"127.0.0.1","flags":[]}]'

LINKS_ETH0_NO_MULTICAST = """[
 {"ifindex":1,"ifname":"lo","flags":["LOOPBACK","UP","LOWER_UP"],"mtu":65536},
 {"ifindex":2,"ifname":"eth0","flags":["BROADCAST","UP","LOWER_UP"],"mtu":1500}]"""
LINKS_GOOD = """[
 {"ifindex":1,"ifname":"lo","flags":["LOOPBACK","MULTICAST","UP","LOWER_UP"],"mtu":65536},
 {"ifindex":2,"ifname":"eth0","flags":["BROADCAST","MULTICAST","UP","LOWER_UP"],"mtu":1500},
 {"ifindex":3,"ifname":"eth1","flags":["BROADCAST","MULTICAST","UP","LOWER_UP"],"mtu":1500}]"""

PROC_ROUTE_HEADER = ("Iface\tDestination\tGateway \tFlags\tRefCnt\tUse\tMetric\tMask\t\tMTU\tWindow\tIRTT\n")
PROC_ROUTE_DEFAULT_ETH0 = PROC_ROUTE_HEADER + (
    "eth0\t00000000\t010200C0\t0003\t0\t0\t0\t00000000\t0\t0\t0\n"
    "eth0\t000200C0\t00000000\t0001\t0\t0\t0\t00FFFFFF\t0\t0\t0\n")
# 224.0.0.0/4 via lo: the route the doctor recommends for LCM without a network.
PROC_ROUTE_MULTICAST_LO = PROC_ROUTE_DEFAULT_ETH0 + "lo\t000000E0\t00000000\t0001\t0\t0\t0\t000000F0\t0\t0\t0\n"
PROC_ROUTE_LAN_ONLY = PROC_ROUTE_HEADER + "eth0\t000200C0\t00000000\t0001\t0\t0\t0\t00FFFFFF\t0\t0\t0\n"


def private_url():
    return f"udpm://239.255.76.67:{random.randint(20000, 60000)}?ttl=0"


def url(text):
    return bus.parse_lcm_url(text)


# ----------------------------------------------------------------------------- URL

def test_default_url_is_judged_this_host_only():
    parsed = url(bus.DEFAULT_LCM_URL)
    assert doctor.check_url(parsed).status == OK
    assert "this host only" in doctor.check_url(parsed).detail


def test_ttl_scope():
    assert doctor.check_url(url("udpm://239.255.76.68:7668?ttl=1")).status == OK
    assert "LAN" in doctor.check_url(url("udpm://239.255.76.68:7668?ttl=1")).detail
    far = doctor.check_url(url("udpm://239.255.76.68:7668?ttl=4"))
    assert far.status == WARN and "ttl=1" in far.fix
    odd = doctor.check_url(url("udpm://239.255.76.68:7668?ttl=0&recvbuf=5"))
    assert odd.status == WARN and "recvbuf" in odd.detail


def test_lcm_default_url_environment():
    assert doctor.check_default_url_env({}, bus.DEFAULT_LCM_URL).status == OK
    other = "udpm://239.255.76.68:7668?ttl=1"
    # The C++ processes read the variable too, so a non-default value is fine on its own ...
    agreed = doctor.check_default_url_env({"LCM_DEFAULT_URL": other}, other)
    assert agreed.status == OK and other in agreed.detail
    # ... but not when the doctor was told to check another URL.
    check = doctor.check_default_url_env({"LCM_DEFAULT_URL": other}, bus.DEFAULT_LCM_URL)
    assert check.status == WARN
    assert bus.DEFAULT_LCM_URL in check.detail and f"--lcm-url '{bus.DEFAULT_LCM_URL}'" in check.fix
    broken = doctor.check_default_url_env({"LCM_DEFAULT_URL": "udpm://1.2.3.4:5"}, bus.DEFAULT_LCM_URL)
    assert broken.status == FAIL


# ----------------------------------------------------------------------------- parsers of host state

def test_route_get_parser():
    assert doctor.parse_route_get_json(ROUTE_GET_ETH0) == "eth0"
    assert doctor.parse_route_get_json(ROUTE_GET_LO) == "lo"
    assert doctor.parse_route_get_json("") is None
    assert doctor.parse_route_get_json("not json") is None
    assert doctor.parse_route_get_json('[{"type":"unreachable","dst":"239.255.76.67","dev":"lo"}]') is None


def test_proc_net_route_parser_takes_the_longest_prefix():
    assert doctor.parse_proc_net_route(PROC_ROUTE_DEFAULT_ETH0, "239.255.76.67") == "eth0"
    assert doctor.parse_proc_net_route(PROC_ROUTE_MULTICAST_LO, "239.255.76.67") == "lo"
    assert doctor.parse_proc_net_route(PROC_ROUTE_MULTICAST_LO, "192.0.2.7") == "eth0"
    assert doctor.parse_proc_net_route(PROC_ROUTE_LAN_ONLY, "239.255.76.67") is None


def test_link_parsers():
    links = doctor.parse_ip_link_json(LINKS_ETH0_NO_MULTICAST)
    assert links["eth0"] == {"BROADCAST", "UP", "LOWER_UP"}
    assert doctor.flags_from_sysfs("0x1009\n") == {"UP", "LOOPBACK", "MULTICAST"}
    assert doctor.flags_from_sysfs("0x9") == {"UP", "LOOPBACK"}


# ----------------------------------------------------------------------------- multicast route

def test_route_to_an_interface_without_multicast_fails_with_the_fix():
    links = doctor.parse_ip_link_json(LINKS_ETH0_NO_MULTICAST)
    check = doctor.check_multicast_route(url(bus.DEFAULT_LCM_URL), doctor.parse_route_get_json(ROUTE_GET_ETH0),
                                         links)
    assert check.status == FAIL
    assert "eth0" in check.detail and "MULTICAST" in check.detail
    assert check.fix == "sudo ip link set lo multicast on; sudo ip route add 224.0.0.0/4 dev lo"


def test_no_route_at_all_fails_with_the_loopback_fix():
    links = doctor.parse_ip_link_json(LINKS_ETH0_NO_MULTICAST)
    route = doctor.parse_proc_net_route(PROC_ROUTE_LAN_ONLY, "239.255.76.67")
    check = doctor.check_multicast_route(url(bus.DEFAULT_LCM_URL), route, links, source="/proc/net/route")
    assert check.status == FAIL and "no route" in check.detail
    assert "ip link set lo multicast on" in check.fix and "ip route add 224.0.0.0/4 dev lo" in check.fix


def test_loopback_route_without_multicast_flag_needs_only_the_flag():
    links = doctor.parse_ip_link_json(LINKS_ETH0_NO_MULTICAST)
    check = doctor.check_multicast_route(url(bus.DEFAULT_LCM_URL), "lo", links)
    assert check.status == FAIL and check.fix == "sudo ip link set lo multicast on"


def test_good_routes_pass():
    links = doctor.parse_ip_link_json(LINKS_GOOD)
    assert doctor.check_multicast_route(url(bus.DEFAULT_LCM_URL), "lo", links).status == OK
    assert doctor.check_multicast_route(url(bus.DEFAULT_LCM_URL), "eth0", links).status == OK
    lan = url("udpm://239.255.76.68:7668?ttl=1")
    assert doctor.check_multicast_route(lan, "eth0", links, interface="eth0").status == OK


def test_lan_url_must_not_route_to_loopback_or_the_wrong_interface():
    links = doctor.parse_ip_link_json(LINKS_GOOD)
    lan = url("udpm://239.255.76.68:7668?ttl=1")
    to_lo = doctor.check_multicast_route(lan, "lo", links)
    assert to_lo.status == FAIL and to_lo.fix == "sudo ip route replace 224.0.0.0/4 dev eth0"
    wrong = doctor.check_multicast_route(lan, "eth0", links, interface="eth1")
    assert wrong.status == FAIL and wrong.fix == "sudo ip route replace 224.0.0.0/4 dev eth1"
    none = doctor.check_multicast_route(lan, None, links, interface="eth1")
    assert none.status == FAIL and none.fix == "sudo ip route add 224.0.0.0/4 dev eth1"


def test_interface_check():
    links = doctor.parse_ip_link_json(LINKS_ETH0_NO_MULTICAST)
    assert doctor.check_interface("eth7", links, 1).status == FAIL
    no_multicast = doctor.check_interface("eth0", links, 1)
    assert no_multicast.status == FAIL and no_multicast.fix == "sudo ip link set eth0 up multicast on"
    assert doctor.check_interface("lo", doctor.parse_ip_link_json(LINKS_GOOD), 1).status == FAIL
    assert doctor.check_interface("eth1", doctor.parse_ip_link_json(LINKS_GOOD), 1).status == OK


# ----------------------------------------------------------------------------- receive buffers

def test_kinect_stream_needs_megabytes():
    # RGB 921600 + depth 614400 + points 76800 x 15 bytes, doubled for the kernel's bookkeeping.
    assert doctor.KINECT_FRAME_BYTES == 921600 + 614400 + 1152000
    assert doctor.RECOMMENDED_RMEM == 6 * 1024 * 1024


def test_small_default_buffer_warns_with_the_sysctl_fix():
    check = doctor.check_receive_buffers(url(bus.DEFAULT_LCM_URL), rmem_default=212992, rmem_max=212992)
    assert check.status == WARN and "212992" in check.detail and "6291456" in check.detail
    assert check.fix == "sudo sysctl -w net.core.rmem_max=6291456 net.core.rmem_default=6291456"
    roomy_max = doctor.check_receive_buffers(url(bus.DEFAULT_LCM_URL), rmem_default=212992, rmem_max=4194304)
    assert "recv_buf_size=3145728" in roomy_max.fix


def test_recv_buf_size_in_the_url_is_what_counts():
    assert doctor.check_receive_buffers(url(bus.DEFAULT_LCM_URL), 8388608, 8388608).status == OK
    asked = url("udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4000000")
    assert doctor.effective_receive_buffer(asked, 212992, 4194304) == 8000000
    assert doctor.check_receive_buffers(asked, 212992, 4194304).status == OK
    capped = doctor.check_receive_buffers(asked, 212992, 1048576)
    assert capped.status == WARN and "2097152" in capped.detail


# ----------------------------------------------------------------------------- self-test judgement

def test_self_test_judgement():
    lan = url("udpm://239.255.76.68:7668?ttl=1")
    lost = doctor.check_self_test(lan, doctor.SelfTestResult(20, 0, [], False))
    assert lost.status == FAIL and "iptables" in lost.fix
    some = doctor.check_self_test(lan, doctor.SelfTestResult(20, 17, [1e-4] * 17, True))
    assert some.status == WARN
    no_large = doctor.check_self_test(lan, doctor.SelfTestResult(20, 20, [1e-4] * 20, False), large_retry=3145728)
    assert no_large.status == WARN and "rmem_max" in no_large.fix and "recv_buf_size=3145728" in no_large.fix
    good = doctor.check_self_test(lan, doctor.SelfTestResult(20, 20, [1e-4] * 20, True))
    assert good.status == OK and "0.10 ms" in good.detail


def test_report_shows_fix_lines_only_for_problems():
    text = doctor.format_report([doctor.Check("a", OK, "fine", "never shown"),
                                 doctor.Check("b", FAIL, "broken", "do this")])
    assert "never shown" not in text and "fix: do this" in text and "1 failure(s)" in text


# ----------------------------------------------------------------------------- on this machine

def test_self_test_round_trip_on_a_private_url():
    result = doctor.run_self_test(private_url(), small_count=5)
    assert result.small_received == 5 and len(result.round_trips_s) == 5


def test_memq_self_test():
    assert doctor.self_test_check(url("memq://"), rmem_max=None).status == OK


def run_doctor(*args):
    return subprocess.run([sys.executable, "-m", "workcell.cli.doctor", *args], capture_output=True, text=True,
                          timeout=60, env={k: v for k, v in os.environ.items() if k != "LCM_DEFAULT_URL"})


def test_doctor_passes_on_this_host():
    done = run_doctor("--lcm-url", private_url())
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    for name in ("LCM URL", "$LCM_DEFAULT_URL", "multicast route", "receive buffer", "self-test"):
        assert any(name in line for line in lines), name
    assert not any(line.startswith(FAIL) for line in lines)
    assert "0 failure(s)" in done.stdout


def test_doctor_fails_for_a_missing_interface():
    done = run_doctor("--lcm-url", private_url(), "--interface", "no_such_if0")
    assert done.returncode == 1
    assert "FAIL  interface no_such_if0" in done.stdout


def test_doctor_refuses_a_bad_url_without_a_traceback():
    done = run_doctor("--lcm-url", "udpm://10.0.0.1:7667")
    assert done.returncode == 2 and "not a multicast group" in done.stderr
    assert "Traceback" not in done.stderr
