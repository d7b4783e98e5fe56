"""sim_node and monitor_node in camshaft mode over real DDS between processes (issue 16 §2).

crank_publisher → sim_node (``camshaft_config``: a 3-lobe camshaft at 1° spacing) → monitor_node
(``camshaft_mode``): every lobe's samples arrive in one stream, contiguous; the lift of every lobe is the
ROS-free camshaft's run offline on the same crank; a lobe with a weakened spring (per-lobe override)
floats and is reported with its name, the others are not. A camshaft file with an unknown lobe reference
stops sim_node with one line.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from _ros_helpers import Collector, output, spawn, stop
from valvetrain_twin.contract import CAMSHAFT_CHANNELS, CAMSHAFT_SAMPLES, CHANNEL_INDEX
from valvetrain_twin.units import DEG

pytestmark = pytest.mark.ros
TH, LIFT = CHANNEL_INDEX["cam_angle"], CHANNEL_INDEX["valve_lift"]
REPO = Path(__file__).resolve().parent.parent
SPACING = 1.0
RPM_RUN = 2100.0
WEAK = "c5_exhaust"
_OFF0 = 0.0       # cylinder 1's phase (the first lobe's): its cam angle is the drive angle

CAMSHAFT_YAML = """\
base_config: {base}
camshaft:
  model: 1dof
  drive: {{position_mm: 0.0}}
  shaft: {{shear_modulus_gpa: 80.0, density_kg_m3: 7850.0, diameter_mm: 60.0, damping_ratio: 0.02}}
  lobe_defaults: {{inertia_kg_m2: 3.5e-4}}
  lobes:
    c1_exhaust: {{cylinder: 1, valvetrain: {vt1}, position_mm: 110.0}}
    c1_intake:  {{cylinder: 1, valvetrain: intake,  position_mm: 190.0}}
    # the weakened lobe: preload 150 N instead of 550 N (quasi-static separation far below 2100 rpm)
    c5_exhaust: {{cylinder: 5, valvetrain: exhaust, position_mm: 930.0,
                 overrides: {{springs: [{{rate_n_per_mm: 29.0, preload_n: 150.0, free_length_mm: 85.0,
                                        solid_length_mm: 41.0, mass_kg: 0.114}}]}}}}
"""


def _camshaft_file(tmp_path: Path, vt1: str = "exhaust") -> Path:
    p = tmp_path / "cam3.yaml"
    p.write_text(CAMSHAFT_YAML.format(base=REPO / "config" / "dmu_engine.yaml", vt1=vt1))
    return p


@pytest.mark.slow      # ~35 s on the shared 2-core machine (three nodes, numba cache load)
def test_camshaft_live_every_lobe_contiguous_matches_offline_and_weak_lobe_floats(ros_env, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    from valvetrain_twin.contract import unpack_camshaft_block
    from valvetrain_twin.ros.common import level_name, stamp_to_sec

    cam_file = _camshaft_file(tmp_path)
    col = Collector()
    sim = mon = crank = None
    try:
        blocks = col.sub(CAMSHAFT_SAMPLES, Float64MultiArray, "samples", unpack_camshaft_block)
        cr = col.sub("crank_angle", JointState, "sensor",
                     lambda m: (stamp_to_sec(m.header.stamp), m.position[0], m.velocity[0] if len(m.velocity) else None))
        events = col.sub("valvetrain/events", String, "events", lambda m: json.loads(m.data))
        derived = col.sub("valvetrain/derived", String, "latched", lambda m: json.loads(m.data))
        js = col.sub("valvetrain/joint_states", JointState, "sensor", lambda m: list(m.name))
        diag = col.sub("diagnostics", DiagnosticArray, "diagnostics",
                       lambda m: {**{s.name: level_name(s.level) for s in m.status},
                                  **{f"{s.name} message": s.message for s in m.status if s.name.endswith(": camshaft")}})
        sim = spawn("sim", ros_env, {"camshaft_config": str(cam_file), "spacing_deg": SPACING})
        mon = spawn("monitor", ros_env, {"camshaft_mode": True})
        # both up: sim publishes the camshaft stream, the monitor (and we) subscribe it
        ok = col.spin(120, until=lambda: (col.node.count_publishers(CAMSHAFT_SAMPLES) >= 1
                                          and col.node.count_subscribers(CAMSHAFT_SAMPLES) >= 2)
                      or sim.poll() is not None or mon.poll() is not None)
        assert ok and sim.poll() is None and mon.poll() is None, output(sim) + output(mon)
        crank = spawn("crank", ros_env, {"profile": "constant", "rpm": RPM_RUN, "duration": 3.0,
                                         "fluctuation_orders": [3.0], "fluctuation_amplitudes_deg": [0.0],
                                         "wait_for_subscribers": 2})
        col.spin(60, until=lambda: crank.poll() is not None)
        # a loaded machine: sim_node may run seconds behind the crank; wait until it caught up
        col.spin(90, until=lambda: bool(cr and blocks) and (blocks[-1][1][0][0, -1, TH] + _OFF0) / (SPACING * DEG)
                 >= math.floor(cr[-1][1][1] / 2 / (SPACING * DEG) + 1e-9) - 0.5)
        col.spin(1.0)
        assert crank.returncode == 0, output(crank)
        assert sim.poll() is None and mon.poll() is None
    finally:
        stop(crank, sim, mon)
        col.close()
    assert blocks, "no camshaft block arrived"
    names = blocks[0][1][1]
    assert names == ["c1_exhaust", "c1_intake", WEAK]
    assert [n for n, _ in blocks[0][1][2]] == [n for n, _ in CAMSHAFT_CHANNELS]
    a = np.concatenate([b for _, (b, lobes, _) in blocks if lobes == names], axis=1)     # (L, n, C)
    assert a.shape[0] == 3 and np.isfinite(a).all()
    d = next(x for _, x in derived if x.get("mode") == "camshaft")
    offsets = np.array([lb["offset_cam_deg"] for lb in d["lobes"]]) * DEG
    # every lobe contiguous: one sample per degree, no gap, no repeat, in order; one drive angle for all
    for j in range(3):
        np.testing.assert_allclose(np.diff(a[j, :, TH]), SPACING * DEG, rtol=1e-9)
        np.testing.assert_allclose(a[j, :, TH] + offsets[j], a[0, :, TH] + offsets[0], atol=1e-9)
    # every sample between the first and the last crank reading (drive angle = crank / 2)
    sp = SPACING * DEG
    th0, th1 = cr[0][1][1] / 2, cr[-1][1][1] / 2
    assert a.shape[1] == math.floor(th1 / sp + 1e-9) - math.floor(th0 / sp + 1e-9) > 10000
    # the lift of every lobe = the ROS-free camshaft run offline, (1) through LiveSim on the crank readings
    # this process received, (2) straight, one call from the same settled start at the constant speed.
    # Tolerance: what the crank over DDS changes. Its stamps carry the publisher's timing and, on a loaded
    # machine, a reader may miss readings from its history, so the pieces (and their speed bins, 1e-3 of ω,
    # and the drive acceleration) differ a little: measured 0 (< 1e-10 m, a quiet run) to 9 / 18 nm on the
    # regular lobes, 0.23–0.26 µm on the floating one; bounds 0.1 / 0.1 / 2 µm, below the coupling error at
    # 1° (0.3 µm). A lobe out of place, a phase or a channel mixed up would show mm; a lost or repeated
    # sample is caught above.
    restarts = [e for _, e in events if e.get("kind") == "restart"]
    assert len(restarts) == 1, restarts
    r = restarts[0]
    from valvetrain_twin.live_camshaft import CamshaftConfig, CamshaftStepper
    from valvetrain_twin.live_sim import LiveSim

    drive = a[0, :, TH] + offsets[0]
    k_live = np.rint(drive / sp).astype(int)
    live = LiveSim(CamshaftStepper(CamshaftConfig(str(cam_file), [], SPACING, 0).camshaft))
    got = []
    for _, (t, phi, w) in cr:
        fr = live.feed(t, phi, w)
        assert not fr.error, fr.error
        got += fr.blocks
    b1 = np.vstack(got)
    b1 = b1.reshape(len(b1), 3, -1).transpose(1, 0, 2)
    assert b1.shape == a.shape
    err1 = np.abs(b1[:, :, LIFT] - a[:, :, LIFT]).max(axis=1)
    assert err1[0] < 1e-7 and err1[1] < 1e-7 and err1[2] < 2e-6, err1
    off = CamshaftStepper(CamshaftConfig(str(cam_file), [], SPACING, 0).camshaft)
    off.reset_settled(r["cam_angle_rad"], r["cam_speed_rad_s"], r["time_s"])
    rows = off.advance(drive[-1] + 0.5 * sp, r["cam_speed_rad_s"])
    b = rows.reshape(len(rows), 3, -1).transpose(1, 0, 2)
    k_off = np.rint((b[0, :, TH] + offsets[0]) / sp).astype(int)
    assert k_off[0] == k_live[0] and k_off[-1] == k_live[-1]               # the same samples, first to last
    err = np.abs(b[:, :, LIFT] - a[:, :, LIFT]).max(axis=1)
    speeds = np.array([w for _, (_, _, w) in cr])
    assert err[0] < 1e-7 and err[1] < 1e-7 and err[2] < 2e-6, (err, speeds.min(), speeds.max())
    assert a[:, :, LIFT].max() > 0.012                                     # the valves did open (~15 mm)
    # the weakened lobe floats, is reported with its name; the others do not
    floats = [e for _, e in events if e.get("kind") == "float"]
    assert floats and {e["lobe"] for e in floats} == {WEAK}, {e.get("lobe") for e in floats}
    assert all(e["summary"].startswith(WEAK + ":") and e["cylinder"] == 5 for e in floats)
    assert a[2, :, CHANNEL_INDEX["contact_lost"]].sum() > 0 and a[:2, :, CHANNEL_INDEX["contact_lost"]].sum() == 0
    levels = {}
    for _, st in diag:
        for k, v in st.items():
            levels.setdefault(k, set()).add(v)
    assert "ERROR" in levels[f"monitor_node: {WEAK}"]
    assert "ERROR" not in levels["monitor_node: c1_exhaust"] | levels["monitor_node: c1_intake"]
    assert "ERROR" in levels["monitor_node: camshaft"]
    # the head's one-line message lists the lobes not OK worst first (a cut list keeps the ERROR lobes)
    sev = {"WARN": 1, "STALE": 2, "ERROR": 3}
    for msg in levels["monitor_node: camshaft message"]:
        if "lobes, " in msg and "all OK" not in msg:
            lv = [sev[p.split()[-1]] for p in msg.split("lobes, ", 1)[1].split(", ") if p.split()[-1] in sev]
            assert lv == sorted(lv, reverse=True), msg
    assert js and js[-1][1] == ["camshaft", *names]


def test_camshaft_file_with_an_unknown_lobe_reference_stops_sim_node_with_one_line(ros_env, tmp_path):
    import subprocess

    cam_file = _camshaft_file(tmp_path, vt1="exaust")
    p = spawn("sim", ros_env, {"camshaft_config": str(cam_file), "spacing_deg": SPACING})
    try:
        p.wait(120)
    except subprocess.TimeoutExpired:
        stop(p)
        pytest.fail("sim_node did not stop on a bad camshaft file")
    out = output(p)
    assert p.returncode == 2, out
    assert "Traceback" not in out
    err = [ln for ln in out.splitlines() if "exaust" in ln]
    assert len(err) == 1 and "c1_exhaust" in err[0], out


@pytest.mark.parametrize("params", [{"camshaft_mode": True},                       # the monitor's, sim_node's missing
                                    {"camshaft_config": "config/camshaft/dmu_qsk19.yaml"}])  # the other way round
def test_twin_node_with_half_a_camshaft_setup_exits_2_with_one_line_not_an_abort(ros_env, params):
    """twin_node refuses a camshaft set up for one of its two nodes after both were made: the clear error and
    exit code 2. (sim_node's parameter-service thread, left running, aborted the interpreter's exit:
    ``terminate called without an active exception``, code 134, every time.)"""
    import subprocess
    import sys

    from valvetrain_twin.demo import ros_value

    cmd = [sys.executable, "-m", "valvetrain_twin.ros.twin_node", "--ros-args"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={ros_value(v)}"]
    r = subprocess.run(cmd, env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=180)
    err = r.stdout + r.stderr
    assert r.returncode == 2, err[-2000:]
    assert "[twin_node] error: twin_node:" in err and "camshaft" in err
    assert "terminate called" not in err and "Traceback" not in err, err[-2000:]
