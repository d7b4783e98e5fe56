"""monitor_node's bench mode over real DDS (isolated localhost domain, ``ros_env``): the measured blocks
of an imported bench file (TDMS written by npTDMS from the 1dof paper model + noise, encoder with jitter
and a missing tooth) are published on valvetrain/samples; a real ``monitor_node`` process started with
``bench_config_file`` runs the model beside them and reports the lift deviation per cycle as a second
diagnostics status (OK under ``bench_lift_warn_mm``, WARN above it)."""

from __future__ import annotations

import contextlib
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
def bench_bag(tmp_path_factory):
    """A bag made by the bench import of a TDMS file (npTDMS writer, the 1dof paper model + noise,
    encoder with jitter and a missing tooth)."""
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
    return d / "bag"


@pytest.fixture(scope="module")
def bench_blocks(bench_bag):
    from valvetrain_twin.analysis.bag_analysis import load_bag

    return list(load_bag(bench_bag).block_arrays())


@contextlib.contextmanager
def _bench_monitor(ros_env, repo, log_path, warn_mm):
    """A real monitor_node in bench mode (paper 1dof model, ``bench_lift_warn_mm``) and a harness node
    collecting its "bench vs model" statuses: yields (node, executor, seen [(level, message, values)])."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from valvetrain_twin.ros.common import level_name, make_executor, qos_profile

    log = open(log_path, "w")  # noqa: SIM115
    proc = subprocess.Popen([sys.executable, "-m", "valvetrain_twin.ros.monitor_node", "--ros-args",
                             "-p", f"bench_config_file:={repo / 'config' / 'paper_fig2b.yaml'}",
                             "-p", f"bench_lift_warn_mm:={warn_mm}"], env=ros_env, stdout=log,
                            stderr=subprocess.STDOUT, cwd=str(repo))
    seen = []
    rclpy.init()
    try:
        node = rclpy.create_node("bench_test_harness")

        def on_diag(msg):
            for st in msg.status:
                if st.name.endswith("bench vs model"):
                    seen.append((level_name(st.level), st.message, {kv.key: kv.value for kv in st.values}))

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos_profile("diagnostics"))
        ex = make_executor()
        ex.add_node(node)
        yield node, ex, seen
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


def _run(ros_env, repo, tmp_path, blocks, warn_mm):
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import pack_block, qos_profile, spin_until

    log_path = tmp_path / f"monitor_{warn_mm}.log"
    with _bench_monitor(ros_env, repo, log_path, warn_mm) as (node, ex, seen):
        pub = node.create_publisher(Float64MultiArray, "valvetrain/samples", qos_profile("samples"))
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0 and bool(seen), timeout=30.0, period=0.01), \
            log_path.read_text()
        assert seen[-1][2]["cycles compared"] == "0"
        for b in blocks:
            pub.publish(pack_block(b))
            spin_until(ex, None, timeout=0.003, period=0.001)
        want = len(blocks) // 12 - 2                       # 12 blocks of 30 cam deg a cycle; first one skipped
        ok = spin_until(ex, lambda: seen and int(seen[-1][2]["cycles compared"]) >= want, timeout=10.0, period=0.01)
        assert ok, (seen[-1:], log_path.read_text())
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


def test_replay_of_an_imported_bench_bag_into_a_live_bench_monitor(ros_env, repo, tmp_path, bench_bag, bench_blocks):
    """End to end, the way a bench engineer does it: `valvetrain-twin import` made the bag (fixture),
    `valvetrain-twin replay` publishes it (a real process), a real monitor_node in bench mode compares
    the measured lift with the model per cycle: OK within the noise, cycles counted."""
    from valvetrain_twin.ros.common import spin_until

    log_path = tmp_path / "monitor_replay.log"
    with _bench_monitor(ros_env, repo, log_path, 0.05) as (_node, ex, seen):
        assert spin_until(ex, lambda: bool(seen), timeout=60.0, period=0.02), log_path.read_text()
        rep = subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", "replay", str(bench_bag), "--rate", "0.5",
                              "--wait-subscribers", "1", "--topics", "valvetrain/samples"],
                             env=ros_env, capture_output=True, text=True, timeout=120, cwd=str(repo))
        assert rep.returncode == 0, rep.stdout + rep.stderr
        want = len(bench_blocks) // 12 - 2
        ok = spin_until(ex, lambda: seen and int(seen[-1][2]["cycles compared"]) >= want, timeout=20.0, period=0.02)
        assert ok, (seen[-1:], rep.stdout, log_path.read_text())
        level, msg, values = seen[-1]
        assert level == "OK", msg
        assert float(values["last cycle lift max [mm]"]) < 0.02


@pytest.mark.slow                      # 20-35 s here: three ROS processes and a replay at half speed
def test_sim_node_beside_a_bench_in_its_own_namespace(ros_env, repo, tmp_path, bench_bag, bench_blocks):
    """sim_node beside the bench (docs/bench_data.md): the bench (here `replay` of the imported bag)
    publishes its measured blocks and crank readings on the twin's topics; a sim_node in the namespace
    /model, its crank input remapped to the bench's /crank_readings, runs the twin on the bench's own
    crank and publishes /model/valvetrain/samples; the bench monitor sees only the measured blocks."""
    import numpy as np
    import rclpy  # noqa: F401 - the harness of _bench_monitor
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.contract import CHANNEL_INDEX, unpack_block
    from valvetrain_twin.ros.common import qos_profile, spin_until

    log_path = tmp_path / "monitor_beside.log"
    sim_log = open(tmp_path / "sim.log", "w")  # noqa: SIM115
    sim = subprocess.Popen([sys.executable, "-m", "valvetrain_twin.ros.sim_node", "--ros-args", "-r", "__ns:=/model",
                            "-r", "crank_readings:=/crank_readings", "-r", "crank_angle:=/crank_angle",
                            "-p", f"config_file:={repo / 'config' / 'paper_fig2b.yaml'}", "-p", "valve:=paper"],
                           env=ros_env, stdout=sim_log, stderr=subprocess.STDOUT, cwd=str(repo))
    try:
        with _bench_monitor(ros_env, repo, log_path, 0.05) as (node, ex, seen):
            model = []
            node.create_subscription(Float64MultiArray, "/model/valvetrain/samples",
                                     lambda m: model.append(unpack_block(m)[0]), qos_profile("samples"))
            assert spin_until(ex, lambda: bool(seen), timeout=60.0, period=0.02), log_path.read_text()
            # the bench's crank must reach sim_node from its first reading: wait for it (replay waits for one
            # subscriber, which the monitor already is)
            assert spin_until(ex, lambda: node.count_subscribers("/crank_readings") >= 1 and
                              node.count_publishers("/model/valvetrain/samples") >= 1, timeout=60.0, period=0.05), \
                (tmp_path / "sim.log").read_text()[-1500:]
            rep = subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", "replay", str(bench_bag), "--rate", "0.5",
                                  "--wait-subscribers", "1", "--topics", "valvetrain/samples", "crank_readings"],
                                 env=ros_env, capture_output=True, text=True, timeout=120, cwd=str(repo))
            assert rep.returncode == 0, rep.stdout + rep.stderr
            want = len(bench_blocks) // 12 - 2
            ok = spin_until(ex, lambda: bool(seen and int(seen[-1][2]["cycles compared"]) >= want and model
                                             and "last cycle lift max [mm]" in seen[-1][2]), timeout=30.0, period=0.02)
            assert ok, f"cycles {seen[-1][2]['cycles compared']} of {want}; {len(model)} model blocks; sim_node: " + \
                (tmp_path / "sim.log").read_text()[-1500:]
            level, msg, values = seen[-1]
            assert level == "OK" and float(values["last cycle lift max [mm]"]) < 0.02, msg
            m = np.vstack(model)
            lift = m[:, CHANNEL_INDEX["valve_lift"]]
            assert np.nanmax(lift) == pytest.approx(15e-3, rel=0.02)     # the paper cam's 15 mm, on the bench's crank
            # ... and in phase with the bench: the measured lift at the twin's cam angles (after its first cycle)
            meas = np.vstack(bench_blocks)
            th_m, th = meas[:, CHANNEL_INDEX["cam_angle"]], m[:, CHANNEL_INDEX["cam_angle"]]
            sel = (th > th[0] + 2 * math.pi) & (th < th_m[-1])
            d = np.interp(th[sel], th_m, meas[:, CHANNEL_INDEX["valve_lift"]]) - lift[sel]
            assert sel.sum() > 500 and np.sqrt(np.mean(d ** 2)) < 0.05e-3, (sel.sum(), np.sqrt(np.mean(d ** 2)))
    finally:
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
        sim_log.close()
