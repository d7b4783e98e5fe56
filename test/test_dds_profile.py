"""The twin's Fast DDS profile (config/fastdds_profile.xml): chosen only when the user chose none,
shipped with the package, and really used by a node process (its shared-memory segment is 8 MiB,
not Fast DDS's 512 KiB)."""

from __future__ import annotations

import os
import re
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from _ros_helpers import spawn, stop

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
