"""monitor_node's bench mode over real DDS (isolated localhost domain, ``ros_env``): the measured blocks
of an imported bench file (TDMS written by npTDMS from the 1dof paper model + noise, encoder with jitter
and a missing tooth) are published on valvetrain/samples; a real ``monitor_node`` process started with
``bench_config_file`` runs the model beside them and reports the lift deviation per cycle as a second
diagnostics status (OK under ``bench_lift_warn_mm``, WARN above it)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.ros
REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def bench_blocks(tmp_path_factory):
    from valvetrain_twin.analysis.bag_analysis import load_bag
    from valvetrain_twin.bench import synthetic as sy
    from valvetrain_twin.bench.importer import import_bench
    from valvetrain_twin.bench.mapping import mapping_from_dict

    d = tmp_path_factory.mktemp("rosbench")
    rec = sy.make_recording(str(REPO / "config" / "paper_fig2b.yaml"), "paper", rpm=2000.0, duration=0.4, fs=50e3,
                            seed=2)
    sy.write_tdms(rec, d / "run.tdms")
    m = yaml.safe_load((REPO / "config" / "bench" / "tdms_encoder.yaml").read_text())
    m["valve"] = "paper"
    m["angle"]["encoder"]["reference_crank_deg"] = rec.first_index_crank_deg
    import_bench(d / "run.tdms", mapping_from_dict(m), d / "bag")
    return list(load_bag(d / "bag").block_arrays())


def _run(ros_env, repo, tmp_path, blocks, warn_mm):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import level_name, make_executor, pack_block, qos_profile, spin_until

    log = open(tmp_path / f"monitor_{warn_mm}.log", "w")  # noqa: SIM115
    proc = subprocess.Popen([sys.executable, "-m", "valvetrain_twin.ros.monitor_node", "--ros-args",
                             "-p", f"bench_config_file:={repo / 'config' / 'paper_fig2b.yaml'}",
                             "-p", f"bench_lift_warn_mm:={warn_mm}"], env=ros_env, stdout=log,
                            stderr=subprocess.STDOUT, cwd=str(repo))
    seen = []
    rclpy.init()
    try:
        node = rclpy.create_node("bench_test_harness")
        pub = node.create_publisher(Float64MultiArray, "valvetrain/samples", qos_profile("samples"))

        def on_diag(msg):
            for st in msg.status:
                if st.name.endswith("bench vs model"):
                    seen.append((level_name(st.level), st.message, {kv.key: kv.value for kv in st.values}))

        node.create_subscription(DiagnosticArray, "diagnostics", on_diag, qos_profile("diagnostics"))
        ex = make_executor()
        ex.add_node(node)
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0 and bool(seen), timeout=30.0, period=0.01), \
            (tmp_path / f"monitor_{warn_mm}.log").read_text()
        assert seen[-1][2]["cycles compared"] == "0"
        for b in blocks:
            pub.publish(pack_block(b))
            spin_until(ex, None, timeout=0.003, period=0.001)
        want = len(blocks) // 12 - 2                       # 12 blocks of 30 cam deg a cycle; first one skipped
        ok = spin_until(ex, lambda: seen and int(seen[-1][2]["cycles compared"]) >= want, timeout=10.0, period=0.01)
        assert ok, (seen[-1:], (tmp_path / f"monitor_{warn_mm}.log").read_text())
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
    finally:
        if rclpy.ok():
            rclpy.shutdown()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()
    return seen


def test_monitor_node_bench_mode_reports_the_lift_deviation_per_cycle(ros_env, repo, tmp_path, bench_blocks):
    seen = _run(ros_env, repo, tmp_path, bench_blocks, 0.05)
    level, msg, values = seen[-1]
    assert level == "OK", msg
    assert float(values["last cycle lift max [mm]"]) < 0.02          # noise 2 µm: the model matches
    assert 0.0005 < float(values["last cycle lift rms [mm]"]) < 0.005
    assert "1dof model of the paper valve" in values["model"] and values["model restarts"] == "1"
    # the same stream against a tolerance below the noise: WARN, naming the cycle
    seen = _run(ros_env, repo, tmp_path, bench_blocks, 0.001)
    level, msg, _values = seen[-1]
    assert level == "WARN" and "> 0.001 mm" in msg and math.isfinite(float(msg.split("max ")[1].split(" mm")[0]))
