"""``analyze`` of a bag of sim_node's camshaft mode (``camshaft/samples``, issue 16 §2) and its Rerun view.

The bag is written without ROS from sim_node's own ``CamshaftStepper`` (benchmarks/_synthetic_bags.py
``camshaft_messages``): 3 lobes at 1°, a settled start at 1200 rpm, a ramp to 2100 rpm in 1 s, 0.3 s held;
c5_exhaust's spring weakened (preload 150 N instead of 550 N) so that it floats; the live monitor's events
(a StreamMonitor per lobe, tagged as monitor_node ``camshaft_mode`` tags them) recorded beside.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks._synthetic_bags import camshaft_file, camshaft_messages, write_synthetic_bag
from valvetrain_twin.analysis.bag_analysis import CAM_CI
from valvetrain_twin.analysis.recording import analyze_bag, summary_text
from valvetrain_twin.contract import CAMSHAFT_SAMPLES, N_CHANNELS, unpack_camshaft_block

#: the module: 26 s on the 2-core machine at load ~6 (the fixture, bag + analysis, 13 s), 2.5 min at load ~11
pytestmark = pytest.mark.slow
LOBES = ["c1_exhaust", "c1_intake", "c5_exhaust"]
WEAK = "c5_exhaust"


@pytest.fixture(scope="module")
def cam_bag(tmp_path_factory):
    d = tmp_path_factory.mktemp("cambag")
    msgs = camshaft_messages(camshaft_file(d), rpm_start=1200.0, rpm_end=2100.0, duration=1.0, hold_s=0.3)
    write_synthetic_bag(d / "bag", msgs)
    blocks = [unpack_camshaft_block(m) for t, _, m in msgs if t == CAMSHAFT_SAMPLES]
    raw = np.concatenate([b for b, _l, _c in blocks], axis=1)        # (L, N, 17), what was published
    return d / "bag", msgs, raw


@pytest.fixture(scope="module")
def cam_analysis(cam_bag):
    return analyze_bag(cam_bag[0])


def test_camshaft_bag_float_in_the_weak_lobe_only(cam_bag, cam_analysis):
    _path, _msgs, raw = cam_bag
    s = cam_analysis.summary
    assert s["mode"] == "camshaft" and s["lobes"] == LOBES
    assert s["samples"] == raw.shape[1]
    np.testing.assert_array_equal(cam_analysis.bag.camshaft.samples, raw)   # every lobe's stream read back whole
    per = s["lobe_summaries"]
    assert (per[WEAK]["cylinder"], per[WEAK]["valvetrain"]) == (5, "exhaust")
    assert (per["c1_intake"]["cylinder"], per["c1_intake"]["valvetrain"]) == (1, "intake")
    assert s["lobes_with_events"].get("float") == [WEAK]
    floats = [e for e in s["events"] if e["kind"] == "float"]
    assert len(floats) >= 3 and all(e["lobe"] == WEAK and e["cylinder"] == 5 for e in floats)
    assert per[WEAK]["status"]["level"] == "ERROR" and s["status"]["level"] == "ERROR"
    for name in ("c1_exhaust", "c1_intake"):
        assert not any(e["kind"] == "float" for e in per[name]["events"]), name
        assert per[name]["separation"]["float_seen"] is False
    # independent of the detector: the weak lobe's cam-side contact force in the samples of each float event
    # falls to the monitor's threshold; the other lobes' never comes near it while their valve is open
    thr = s["monitor"]["params"]["float_force_threshold_n"]
    j = LOBES.index(WEAK)
    th, fc = raw[j, :, CAM_CI["cam_angle"]], raw[j, :, CAM_CI["contact_force"]]
    for e in floats:
        sel = (th >= e["cam_start_rad"] - 1e-9) & (th <= e["cam_end_rad"] + 1e-9)
        assert sel.any() and fc[sel].min() <= thr + 1e-9, e
    for k, name in enumerate(LOBES):
        if name != WEAK:
            open_ = raw[k, :, CAM_CI["kinematic_lift"]] > 1e-4
            assert raw[k, open_, CAM_CI["contact_force"]].min() > 10 * max(thr, 1.0), name
    # the weak lobe's quasi-static separation speed (its derived quantities) is below where it floated
    qs = per[WEAK]["derived"]["qs_separation_speed_rpm"]
    assert qs < min(e["speed_rpm"] for e in floats) + 50.0
    # the live monitor's events (per lobe) are found again offline
    for name in LOBES:
        c = per[name]["live_vs_offline"]
        assert c["matched"] == c["live"], (name, c.get("unmatched_live", [])[:2])
    assert per[WEAK]["live_vs_offline"]["live"] >= 3
    # one stream, no hole in the drive angle
    assert s["completeness"]["samples"]["holes"] == 0


def test_camshaft_drive_torque_summary_against_the_lobes(cam_bag, cam_analysis):
    """Peak / mean of the drive torque are the stream's; over the last (held, settled) revolution the
    drive's mean torque equals the sum of the lobes' mean load torques (the shaft's inertia and damping
    torques average out over a period: K·mean φ = mean T, docs/camshaft.md)."""
    raw = cam_bag[2]
    dt = cam_analysis.summary["drive_torque"]
    T = raw[0, :, CAM_CI["shaft_drive_torque"]]
    np.testing.assert_array_equal(raw[:, :, CAM_CI["shaft_drive_torque"]], np.broadcast_to(T, raw.shape[:2]))
    assert dt["peak_n_m"] == pytest.approx(T.max()) and dt["mean_n_m"] == pytest.approx(T.mean())
    assert dt["last_rev_speed_rpm"] == pytest.approx(2100.0, rel=1e-3)
    assert abs(dt["last_rev_sum_lobe_mean_load_n_m"]) > 0.1      # (measured 0.47 N·m against a peak of 43)
    assert dt["last_rev_mean_n_m"] == pytest.approx(dt["last_rev_sum_lobe_mean_load_n_m"], rel=1e-6)
    # the far lobe twists the shaft most
    tw = cam_analysis.summary["lobe_summaries"]
    assert tw["c5_exhaust"]["max_twist_deg"] > tw["c1_exhaust"]["max_twist_deg"] > 0


def test_camshaft_summary_text_names_every_lobe(cam_analysis):
    txt = summary_text(cam_analysis)
    assert "camshaft: 3 lobes" in txt
    for lab in ("c1_exhaust (cylinder 1, exhaust)", "c1_intake (cylinder 1, intake)", "c5_exhaust (cylinder 5, exhaust)"):
        assert lab in txt, lab
    assert "drive torque on the shaft: peak" in txt and "; float in c5_exhaust;" in txt
    line = next(x for x in txt.splitlines() if x.startswith("  c5_exhaust"))
    assert line.split(": ", 1)[1].startswith("ERROR")


def test_camshaft_figure_reads(cam_analysis):
    """camshaft.png: a line per lobe in the lift / contact force panels, the twist per lobe and the drive
    torque over the last revolution; every axis labelled, every line in a legend (figure_checks)."""
    from valvetrain_twin.analysis.figure_checks import figure_problems
    from valvetrain_twin.analysis.report import _mpl, camshaft_figure

    fig = camshaft_figure(cam_analysis)
    try:
        assert figure_problems(fig) == []
        ax = fig.axes
        assert [len(a.get_lines()) for a in ax[:3]] == [3, 4, 3]      # + the zero line of the contact force
        x, y = ax[3].get_lines()[0].get_data()
        assert np.all(np.diff(x) > 0) and x[0] >= 0 and x[-1] < 360           # one drive revolution, in order
        assert y.max() == pytest.approx(np.max(cam_analysis.bag.camshaft.samples[0, -len(x):, CAM_CI["shaft_drive_torque"]]))
    finally:
        _mpl().close(fig)


def test_camshaft_rrd_every_lobe_moves(cam_bag, cam_analysis, tmp_path):
    """The .rrd of a camshaft bag verifies; it holds, for every lobe, the lift / twist / contact force / load
    torque series and the 3D lobe, follower and valve; the valve's 3D translation is −(its recorded lift)
    at the frame times; the drive torque series is the recorded one, decimated as the single valve's."""
    from rerun.chunk import RrdReader

    from test_rerun import _entity
    from valvetrain_twin.record.rerun_camshaft import log_camshaft_analysis
    from valvetrain_twin.record.rerun_log import keep_mask, rrd_verify

    raw = cam_bag[2]
    rrd = log_camshaft_analysis(cam_analysis, tmp_path / "cam.rrd")
    ok, text = rrd_verify(rrd)
    assert ok, text
    ents = {c.entity_path for c in RrdReader(rrd).stream()}
    t_ns = np.rint((raw[0, :, CAM_CI["time"]] - raw[0, 0, CAM_CI["time"]]) * 1e9).astype(np.int64)
    for j, name in enumerate(LOBES):
        for e in (f"/lift/{name}", f"/twist/{name}", f"/contact_force/{name}", f"/load_torque/{name}",
                  f"/camshaft/{name}/cam", f"/camshaft/{name}/cam/lobe", f"/camshaft/{name}/valve",
                  f"/camshaft/{name}/follower"):
            assert e in ents, e
        t, v, tls = _entity(rrd, f"/camshaft/{name}/valve")
        assert tls == {"time", "cam_deg"} and len(t) > 20
        i = np.searchsorted(t_ns, t - 2)
        assert np.abs(t_ns[i] - t).max() <= 2
        np.testing.assert_allclose([row[0][1] for row in v], -raw[j, i, CAM_CI["valve_lift"]], atol=1e-12)
        t, v, _ = _entity(rrd, f"/twist/{name}")
        i = np.searchsorted(t_ns, t - 2)
        np.testing.assert_allclose([r[0] for r in v], np.degrees(raw[j, i, CAM_CI["shaft_twist"]]), rtol=1e-12)
    evs = cam_analysis.summary["events"]
    t, v, _ = _entity(rrd, "/lift_events/c5_exhaust")
    assert len(v) == sum(1 for e in evs if e["lobe"] == WEAK) > 0
    t, v, _ = _entity(rrd, "/drive_torque")
    i = np.searchsorted(t_ns, t - 2)
    np.testing.assert_allclose([r[0] for r in v], raw[0, i, CAM_CI["shaft_drive_torque"]], rtol=1e-12)
    # decimated as the single valve's: every 4th sample (4° at 1°) and, at full resolution, each lobe's
    # event onsets ±1 revolution and the last 3 revolutions
    keep = np.zeros(raw.shape[1], bool)
    for j, name in enumerate(LOBES):
        keep |= keep_mask(raw[j, :, :N_CHANNELS], [e for e in evs if e["lobe"] == name])
    n_exp = int(((np.arange(raw.shape[1]) % 4 == 0) | keep).sum())
    assert len(t) == n_exp < raw.shape[1]
    t, v, _ = _entity(rrd, "/events")       # one line per event, each naming its lobe
    assert sorted(str(x[0]).split(":", 1)[0] for x in v) == sorted(e["lobe"] for e in evs)


def test_analyze_cli_on_a_camshaft_bag(cam_bag, tmp_path, capsys):
    """The CLI writes summary.txt/json, camshaft.png and analysis.rrd; --model with a single-valve config
    says in one warning line why the model is left out, and the analysis still runs."""
    import json

    from valvetrain_twin.cli import main as cli_main

    out = tmp_path / "out"
    rc = cli_main(["analyze", str(cam_bag[0]), "--out", str(out), "--model", "config/dmu_engine.yaml"])
    assert rc == 0
    txt = capsys.readouterr().out
    warn = [ln for ln in txt.splitlines() if ln.startswith("warning: --model config/dmu_engine.yaml")]
    assert len(warn) == 1 and "no camshaft: section" in warn[0] and "without the model" in warn[0], txt
    for f in ("summary.txt", "summary.json", "camshaft.png", "analysis.rrd"):
        assert (out / f).stat().st_size > 1000, f
    assert not (out / "cycles.png").exists()
    d = json.loads((out / "summary.json").read_text())
    assert d["mode"] == "camshaft" and d["model_comparison"]["skipped"] is True
    assert d["lobes_with_events"]["float"] == [WEAK]
    assert math.isfinite(d["drive_torque"]["peak_n_m"])


def test_analyze_model_resimulates_the_camshaft_per_lobe(cam_bag, tmp_path, capsys):
    """``analyze --model CAMSHAFT.yaml``: the whole camshaft re-simulated on the bag's drive trace and
    compared per lobe. The camshaft that made the bag gives it back to a fraction of a micrometre (the
    bag was made at another speed quantum); every lobe as 2dof differs by micrometres and its
    acceleration decorrelates (the second mass's train mode); the CLI prints a line per lobe."""
    import json

    from valvetrain_twin.analysis.recording import analyze_bag
    from valvetrain_twin.cli import main as cli_main
    from valvetrain_twin.live_camshaft import run_camshaft_on_trace

    cam_file = cam_bag[0].parent / "cam3.yaml"
    same = analyze_bag(cam_bag[0], model_config=str(cam_file), camshaft_runner=run_camshaft_on_trace)
    other = analyze_bag(cam_bag[0], model_config=str(cam_file), model="2dof", camshaft_runner=run_camshaft_on_trace)
    n = same.summary["samples"]
    for name in LOBES:
        a, b = same.summary["model_comparison"]["lobes"][name], other.summary["model_comparison"]["lobes"][name]
        assert a["compared_samples"] == b["compared_samples"] and a["compared_samples"] >= 0.99 * n
        assert a["valve_lift"]["rms_diff"] < 1e-3                       # mm: < 1 µm
        assert a["valve_acceleration"]["correlation"] > 0.99
        assert b["valve_lift"]["rms_diff"] > 3 * a["valve_lift"]["rms_diff"] and b["valve_lift"]["rms_diff"] > 1e-3
        assert b["valve_acceleration"]["correlation"] < a["valve_acceleration"]["correlation"]
    out = tmp_path / "out"
    assert cli_main(["analyze", str(cam_bag[0]), "--out", str(out), "--model", str(cam_file), "--no-rrd",
                     "--no-plots"]) == 0
    txt = capsys.readouterr().out
    assert "model vs bag: camshaft model of" in txt and all(f"  {name}: valve_lift rms" in txt for name in LOBES)
    d = json.loads((out / "summary.json").read_text())
    assert set(d["model_comparison"]["lobes"]) == set(LOBES)
