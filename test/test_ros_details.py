"""ROS details a ROS user checks (issue 13): rosdep keys in package.xml, test-only dependencies, no
absolute paths in the shipped bags, a meaningful ros_distro, replay's counts that add up, statuses on the
absolute /diagnostics from nodes in a namespace."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ABS = re.compile(rb"/work/|/home/|/root/")


def test_package_xml_rosdep_keys_and_test_only_psutil():
    catkin_pkg = pytest.importorskip("catkin_pkg.package")
    pkg = catkin_pkg.parse_package(str(REPO / "package.xml"))
    execs = {d.name for d in pkg.exec_depends}
    tests = {d.name for d in pkg.test_depends}
    # keys of rosdistro's rosdep/python.yaml (python3-rosbags-pip installs rosbags by pip)
    assert {"python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib", "python3-numba",
            "python3-rosbags-pip"} <= execs
    assert "python3-psutil" in tests and "python3-psutil" not in execs
    # ament_copyright only with a copyright test that would run it
    if "ament_copyright" in tests:
        assert (REPO / "test" / "test_copyright.py").is_file()
    xml = (REPO / "package.xml").read_text()
    assert "rerun-sdk" in xml  # the pip-only dependency is named where the ROS user looks
    setup = (REPO / "setup.py").read_text()
    install = setup.split("install_requires=")[1].split("extras_require=")[0]
    assert "psutil" not in install and '"psutil' in setup.split("extras_require=")[1]


def _messages(bag: Path):
    from valvetrain_twin.record.bag import BagReader

    for _topic, _type, _t, raw in BagReader(bag).raw_messages():
        yield raw


def test_shipped_bags_hold_no_absolute_path_and_name_the_distro():
    import yaml

    bags = [p.parent for p in (REPO / "bags").rglob("metadata.yaml")]
    assert bags, "no bag under bags/"
    for f in (REPO / "bags").rglob("*"):
        if f.is_file():
            assert not ABS.search(f.read_bytes()), f"{f} holds an absolute path"
    for b in bags:
        for raw in _messages(b):  # inside the (zstd-compressed) MCAP chunks too
            assert not ABS.search(raw), f"{b}: a message holds an absolute path"
        meta = yaml.safe_load((b / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["ros_distro"] not in ("", "rosbags"), meta["ros_distro"]


def test_relocate_paths_and_ros_distro(tmp_path, monkeypatch):
    """relocate_paths cuts absolute paths out of String messages and leaves the rest byte for byte."""
    import yaml

    from valvetrain_twin.record.bag import BagReader, BagWriter, typestore
    from valvetrain_twin.record.bag_meta import relocate_paths, ros_distro

    ts = typestore()
    String = ts.types["std_msgs/msg/String"]
    src = tmp_path / "src"
    with BagWriter(src) as w:
        w.write_msg("/valvetrain/derived", 1_000, String(data='{"config_file": "/home/ann/twin/config/dmu_engine.yaml"}'))
        w.write_msg("/valvetrain/events", 2_000, String(data='{"kind": "float"}'))
    monkeypatch.setenv("ROS_DISTRO", "jazzy")
    assert ros_distro() == "jazzy"
    dst = tmp_path / "dst"
    assert relocate_paths(src, dst) == 1
    a = list(BagReader(src).raw_messages())
    b = list(BagReader(dst).raw_messages())
    assert [m[:3] for m in a] == [m[:3] for m in b]  # topics, types, times
    assert b"dmu_engine.yaml" in b[0][3] and not ABS.search(b[0][3])
    assert a[1][3] == b[1][3]
    assert yaml.safe_load((dst / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["ros_distro"] == "jazzy"


def test_replay_counts_add_up():
    from valvetrain_twin.record.bag_meta import replay_done, replay_plan

    counts = {"/crank_angle": 2501, "/valvetrain/samples": 440, "/diagnostics": 17}
    line = replay_plan(counts, ["/crank_angle", "/valvetrain/samples"], {"/diagnostics": "not in --topics"})
    assert line.startswith("2941 of the bag's 2958 messages on 2 of 3 topics")
    assert "/diagnostics (17: not in --topics)" in line
    assert "not published" not in replay_plan(counts, list(counts), {})
    assert replay_done(2941, 2941) == "done: 2941 of 2941 planned messages published"
    assert "fewer readable messages" in replay_done(2900, 2941)


def test_every_node_publishes_the_absolute_diagnostics_topic():
    """The nodes' publishers name contract.DIAGNOSTICS_TOPIC, which is /diagnostics (static: every node)."""
    import ast

    from valvetrain_twin.contract import DIAGNOSTICS_TOPIC, TOPIC_BY_NAME

    assert DIAGNOSTICS_TOPIC == "/diagnostics" and TOPIC_BY_NAME["diagnostics"].name == "/diagnostics"
    found = {}
    for f in sorted((REPO / "valvetrain_twin" / "ros").glob("*.py")):
        for n in ast.walk(ast.parse(f.read_text())):
            if (isinstance(n, ast.Call) and getattr(n.func, "attr", "") in ("create_publisher", "create_subscription")
                    and n.args and isinstance(n.args[0], ast.Name) and n.args[0].id == "DiagnosticArray"):
                found.setdefault(f.stem, []).append(ast.unparse(n.args[1]))
    assert set(found) >= {"crank_publisher", "sim_node", "monitor_node"}, found
    assert all(a == "DIAGNOSTICS_TOPIC" for args in found.values() for a in args), found


@pytest.mark.ros
def test_nodes_in_a_namespace_report_on_the_root_diagnostics(ros_env):
    from diagnostic_msgs.msg import DiagnosticArray

    from _ros_helpers import Collector, output, spawn, stop

    ns = ["-r", "__ns:=/bench1"]
    col = Collector()
    procs = []
    try:
        root = col.sub("/diagnostics", DiagnosticArray, "diagnostics", lambda m: [s.name for s in m.status])
        inner = col.sub("/bench1/diagnostics", DiagnosticArray, "diagnostics", lambda m: [s.name for s in m.status])
        procs = [spawn("crank", ros_env, {"profile": "constant", "rpm": 600.0}, ros_args=ns),
                 spawn("monitor", ros_env, ros_args=ns)]
        want = {"crank_publisher: output", "monitor_node: valvetrain monitor"}
        seen = lambda: want <= {n for _, names in root for n in names}  # noqa: E731
        assert col.spin(40.0, until=seen), (root[-3:], [output(p) for p in procs])
        col.spin(1.0)
        assert inner == []
    finally:
        stop(*procs)
        col.close()
