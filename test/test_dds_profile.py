"""The twin's Fast DDS profile (config/fastdds_profile.xml): chosen only when the user chose none,
shipped with the package, and really used by a node process (its shared-memory segment is 8 MiB,
not Fast DDS's 512 KiB); it keeps the twin reachable from this host only (issue 11 §3), which a
participant on another interface checks over real DDS, with the bench-network profile beside it
as the control that reaches the nodes."""

from __future__ import annotations

import os
import re
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from _ros_helpers import output, spawn, stop

pytestmark = pytest.mark.ros

SEGMENT = 8 << 20


def test_profile_file_parses_and_sets_an_8_mib_segment(repo):
    root = ET.parse(repo / "config" / "fastdds_profile.xml").getroot()
    ns = {"d": "http://www.eprosima.com"}
    seg = root.findall(".//d:transport_descriptor[d:type='SHM']/d:segment_size", ns)
    assert [int(s.text) for s in seg] == [SEGMENT]
    part = root.find(".//d:participant", ns)
    assert part.get("is_default_profile") == "true"
    # the profile keeps both of Fast DDS's built-in transports (SHM and UDPv4), declared by hand
    assert part.find(".//d:useBuiltinTransports", ns).text == "false"
    ids = [t.text for t in part.findall(".//d:userTransports/d:transport_id", ns)]
    types = {d.find("d:transport_id", ns).text: d.find("d:type", ns).text
             for d in root.findall(".//d:transport_descriptor", ns)}
    assert sorted(types[i] for i in ids) == ["SHM", "UDPv4"]


def test_default_profile_is_loopback_only_and_the_network_profile_is_not(repo):
    ns = {"d": "http://www.eprosima.com"}
    for name, allow in (("fastdds_profile.xml", ["lo"]), ("fastdds_profile_network.xml", [])):
        root = ET.parse(repo / "config" / name).getroot()
        udp = root.findall(".//d:transport_descriptor[d:type='UDPv4']", ns)
        assert len(udp) == 1, name
        assert [i.get("name") for i in udp[0].findall("d:interfaces/d:allowlist/d:interface", ns)] == allow, name
        assert [int(x.text) for x in root.findall(".//d:transport_descriptor[d:type='SHM']/d:segment_size", ns)] \
            == [SEGMENT], name


def test_every_node_says_where_it_is_reachable():
    from valvetrain_twin.ros.common import dds_exposure, use_twin_dds_profile

    env = {"ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    use_twin_dds_profile(env)
    assert dds_exposure(env).startswith("DDS: reachable from this host only (loopback; ")
    assert "ROS_DOMAIN_ID 42, discovery range LOCALHOST" in dds_exposure(env)
    net = dds_exposure({"FASTDDS_DEFAULT_PROFILES_FILE": "/x/fastdds_profile_network.xml"})
    assert "every interface" in net and "set parameters" in net and "SUBNET (default)" in net
    assert "the Fast DDS profile /my.xml decides" in dds_exposure({"FASTDDS_DEFAULT_PROFILES_FILE": "/my.xml"})
    assert dds_exposure({}).startswith("DDS: Fast DDS defaults, reachable on every interface")
    assert "rmw_cyclonedds_cpp" in dds_exposure({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"})


def _other_ipv4() -> str | None:
    """An IPv4 address of this host on an interface other than loopback (None: there is none)."""
    import psutil

    for name, addrs in psutil.net_if_addrs().items():
        for a in addrs:
            if a.family.name == "AF_INET" and not a.address.startswith("127."):
                return a.address
    return None


PROBE = """
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
rclpy.init()
n = rclpy.create_node("probe")
got = [0]
n.create_subscription(Float64MultiArray, "valvetrain/samples", lambda m: got.__setitem__(0, got[0] + 1),
                      QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.1)
print("PROBE", ",".join(sorted(set(n.get_node_names()) - {"probe"})), got[0], flush=True)
"""

PROBE_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com"><profiles>
  <transport_descriptors><transport_descriptor>
    <transport_id>probe_udp</transport_id><type>UDPv4</type>
    <interfaces><allowlist><interface name="{ip}"/></allowlist></interfaces>
  </transport_descriptor></transport_descriptors>
  <participant profile_name="probe" is_default_profile="true"><rtps>
    <builtin><initialPeersList><locator><udpv4><address>{ip}</address></udpv4></locator></initialPeersList></builtin>
    <userTransports><transport_id>probe_udp</transport_id></userTransports>
    <useBuiltinTransports>false</useBuiltinTransports>
  </rtps></participant>
</profiles></dds>
"""


@pytest.mark.skipif("fastrtps" not in os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
                    reason="the profiles are for Fast DDS (RMW_IMPLEMENTATION names another RMW)")
@pytest.mark.parametrize("profile, reachable", [("fastdds_profile.xml", False), ("fastdds_profile_network.xml", True)])
def test_a_participant_on_another_interface_reaches_the_twin_only_with_the_network_profile(
        ros_env, repo, tmp_path, profile, reachable):
    """sim_node + crank_publisher with the profile, discovery range SUBNET (a standalone node's
    default); a probe process on this host's non-loopback address only (UDP, that address as its
    initial peer: what a host on the bench network sends) subscribes to the samples for 12 s."""
    import subprocess
    import sys

    ip = _other_ipv4()
    if ip is None:
        pytest.skip("this host has no non-loopback IPv4 interface")
    (tmp_path / "probe.xml").write_text(PROBE_PROFILE.format(ip=ip))
    env = {**ros_env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
           "FASTDDS_DEFAULT_PROFILES_FILE": str(repo / "config" / profile)}
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    sim = spawn("sim", env, {"spacing_deg": 0.5})
    crank = spawn("crank", env, {"profile": "constant", "rpm": 1500.0, "duration": 60.0})
    try:
        penv = {**env, "FASTDDS_DEFAULT_PROFILES_FILE": str(tmp_path / "probe.xml")}
        out = subprocess.run([sys.executable, "-c", PROBE, "12"], env=penv, capture_output=True, text=True,
                             timeout=90).stdout
        assert sim.poll() is None and crank.poll() is None
    finally:
        stop(crank, sim)
    line = [ln for ln in out.splitlines() if ln.startswith("PROBE")]
    assert line, out
    _, nodes, blocks = line[0].split(" ")
    if reachable:      # the control: the probe works, the open profile lets it in
        assert int(blocks) > 10, line
    else:
        assert nodes == "" and int(blocks) == 0, line
    assert "reachable from this host only" in output(sim) if not reachable else "every interface" in output(sim)


def test_profile_is_chosen_only_when_the_user_chose_none():
    from valvetrain_twin.ros.common import use_twin_dds_profile

    env: dict = {}
    path = use_twin_dds_profile(env)
    assert path and Path(path).is_file() and env["FASTDDS_DEFAULT_PROFILES_FILE"] == path
    for mine in ({"FASTDDS_DEFAULT_PROFILES_FILE": "/my/profile.xml"}, {"FASTRTPS_DEFAULT_PROFILES_FILE": ""}):
        env = dict(mine)
        assert use_twin_dds_profile(env) is None and env == mine
    env = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert use_twin_dds_profile(env) is None and "FASTDDS_DEFAULT_PROFILES_FILE" not in env
    env = {"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
    assert use_twin_dds_profile(env) == path


def _own_segments(pid: int) -> dict[str, int]:
    """Fast DDS participant segments (/dev/shm/fastdds_<16 hex>) mapped by process ``pid``: sizes."""
    out = {}
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return out
    for name in set(re.findall(r"/dev/shm/(fastdds_[0-9a-f]{16})\b", maps)):
        try:
            out[name] = (Path("/dev/shm") / name).stat().st_size
        except OSError:
            pass
    return out


@pytest.mark.skipif(not Path("/proc/self/maps").exists() or not Path("/dev/shm").is_dir(),
                    reason="needs Linux /proc and /dev/shm")
@pytest.mark.skipif("fastrtps" not in os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
                    reason="the profile is for Fast DDS (RMW_IMPLEMENTATION names another RMW)")
def test_a_node_process_runs_with_the_8_mib_segment(ros_env):
    """sim_node alone on a fresh domain: the only participant segment it maps is its own."""
    env = {k: v for k, v in ros_env.items() if k not in ("FASTDDS_DEFAULT_PROFILES_FILE",
                                                          "FASTRTPS_DEFAULT_PROFILES_FILE")}
    p = spawn("sim", env, {"spacing_deg": 0.5})
    try:
        segs: dict = {}
        end = time.monotonic() + 60
        while time.monotonic() < end and p.poll() is None and not segs:
            time.sleep(0.2)
            segs = _own_segments(p.pid)
        assert p.poll() is None, "sim_node exited"
        assert segs, "sim_node mapped no Fast DDS segment (is the shared-memory transport off?)"
        assert max(segs.values()) >= SEGMENT, segs
    finally:
        stop(p)
