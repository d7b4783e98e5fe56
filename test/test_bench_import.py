"""`valvetrain-twin import` on real bench files: MDF4 written by asammdf's own writer, TDMS by npTDMS's
TdmsWriter, CSV as an export, each made from the twin's 1dof model output (config/paper_fig2b.yaml)
plus sensor noise, encoder jitter and a missing tooth (valvetrain_twin.bench.synthetic). Read back
through the CLI; lift, force and speed checked against the model's truth; `analyze` and `compare`
run on the bags through their real code paths; bad files give one error line naming the channel.

Stated tolerances (noise: lift σ = 2 µm, acceleration σ = 5 g, force σ = 2 N; encoder edges σ = 0.02
crank deg; angle channel LSB 0.01 crank deg): lift RMS error against the truth ≤ 4 µm and largest ≤ 15
µm; spring force RMS ≤ 4 N; grid instants within 20 µs of the truth's; cam speed within 0.5 %.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from valvetrain_twin.cli import main

REPO = Path(__file__).resolve().parent.parent
CFG = str(REPO / "config" / "paper_fig2b.yaml")
BENCH = REPO / "config" / "bench"
def _ci():
    from valvetrain_twin.contract import CHANNEL_INDEX

    return CHANNEL_INDEX


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from valvetrain_twin.bench import synthetic as sy

    d = tmp_path_factory.mktemp("bench")
    rec = sy.make_recording(CFG, "paper", rpm=lambda t: 2000.0 + 2000.0 * t, duration=0.3, fs=50e3, seed=7,
                            angle_lsb_deg=0.01, missing=(17,), jitter_deg=0.02)
    sy.write_mdf4(rec, d / "run.mf4")
    sy.write_tdms(rec, d / "run.tdms", segment=5000)
    sy.write_csv(rec, d / "run.csv")
    maps = {}
    for name in ("mdf4_angle_channel", "tdms_encoder", "csv_export"):
        m = yaml.safe_load((BENCH / f"{name}.yaml").read_text())
        m["valve"] = "paper"
        if "encoder" in m["angle"]:
            m["angle"]["encoder"]["reference_crank_deg"] = rec.first_index_crank_deg
        maps[name] = d / f"{name}.yaml"
        maps[name].write_text(yaml.safe_dump(m))
    return d, rec, maps


def _import(capsys, src, mapping, out, *extra):
    rc = main(["import", str(src), "--map", str(mapping), "--out", str(out), *extra])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _truth_at(rec, th, ch):
    return np.interp(th, rec.truth["cam_angle"], rec.truth[ch])


def _one_error_line(rc, err):
    lines = [x for x in err.splitlines() if x.strip()]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("valvetrain-twin: error: "), err
    assert "Traceback" not in err and "Exception ignored" not in err
    return lines[0]


def test_mdf4_angle_channel_import_matches_the_model(files, capsys):
    from valvetrain_twin.analysis.bag_analysis import load_bag
    from valvetrain_twin.record.bag import BagReader

    d, rec, maps = files
    assert main(["import", str(d / "run.mf4"), "--list"]) == 0
    assert {"CrankAngle", "Lift", "n_Mot"} <= set(capsys.readouterr().out.split())
    rc, out, err = _import(capsys, d / "run.mf4", maps["mdf4_angle_channel"], d / "mdf.bag")
    assert rc == 0, err
    assert "valve_lift <- Lift" in out and "cylinder_pressure <- p_Cyl" in out
    bag = load_bag(d / "mdf.bag")
    C = _ci()
    s = bag.samples
    th = s[:, C["cam_angle"]]
    assert np.allclose(np.diff(th), math.radians(0.5))                    # the grid
    assert np.allclose(np.rint(th / math.radians(0.5)) * math.radians(0.5), th)
    e = (s[:, C["valve_lift"]] - _truth_at(rec, th, "valve_lift")) * 1e3   # mm
    assert np.sqrt(np.mean(e ** 2)) <= 0.004 and np.max(np.abs(e)) <= 0.015
    ef = s[:, C["spring_force_seat"]] - _truth_at(rec, th, "spring_force_seat")
    assert np.sqrt(np.nanmean(ef ** 2)) <= 4.0
    # instants: start time of the file + the truth's time of the grid angle
    tt = np.interp(th, rec.truth["cam_angle"], rec.t) + rec.start_time_s
    assert np.max(np.abs(s[:, C["time"]] - tt)) < 20e-6
    w = s[:, C["cam_speed"]]
    wt = _truth_at(rec, th, "cam_speed")
    assert np.nanmax(np.abs(w / wt - 1)) < 0.005
    # not measured: NaN, as documented
    for ch in ("kinematic_lift", "contact_force", "contact_lost", "seated", "drive_torque", "valve_velocity"):
        assert np.isnan(s[:, C[ch]]).all(), ch
    # the extra column (cylinder pressure, Pa) rides in the block after the contract's 14
    with BagReader(d / "mdf.bag") as r:
        msg = next(m for t, _ty, _ts, m in r.messages(["valvetrain/samples"]))
        from valvetrain_twin.contract import unpack_block

        blk, chans = unpack_block(msg)
        assert chans[-1] == ("cylinder_pressure", "Pa") and len(chans) == 15
        crank = [m for t, _ty, _ts, m in r.messages(["crank_readings"])]
        assert crank, "no crank readings"
    assert 100e5 < np.nanmax(blk[:, -1]) or np.nanmin(blk[:, -1]) >= 0.9e5


def test_tdms_encoder_with_jitter_and_a_missing_tooth(files, capsys):
    from valvetrain_twin.analysis.bag_analysis import load_bag

    d, rec, maps = files
    rc, out, err = _import(capsys, d / "run.tdms", maps["tdms_encoder"], d / "tdms.bag", "--config", CFG)
    assert rc == 0, err
    assert "missing tooth pulse(s) outside the wheel's gap bridged" in out
    bag = load_bag(d / "tdms.bag")
    # --config: the valvetrain's derived quantities ride along (the offline monitor's Ω and cam orders)
    assert bag.derived["source"] == "bench" and bag.derived["valve"] == "paper"
    assert bag.derived["f_n_hz"] == pytest.approx(873.2, abs=0.5) and bag.derived["config_file"].endswith("paper_fig2b.yaml")
    s = bag.samples
    C = _ci()
    th = s[:, C["cam_angle"]]
    e = (s[:, C["valve_lift"]] - _truth_at(rec, th, "valve_lift")) * 1e3
    assert np.sqrt(np.mean(e ** 2)) <= 0.004 and np.max(np.abs(e)) <= 0.015
    tt = np.interp(th, rec.truth["cam_angle"], rec.t) + rec.start_time_s
    assert np.max(np.abs(s[:, C["time"]] - tt)) < 20e-6


def test_mdf4_encoder_pulses_and_a_follower_accelerometer(files, capsys, tmp_path):
    """The MDF4 file's own tooth and index pulses (jitter, a missing tooth) instead of its angle channel,
    and the accelerometer mapped as a follower's: an extra column in m/s^2, beside the contract's 14."""
    from valvetrain_twin.analysis.bag_analysis import load_bag
    from valvetrain_twin.contract import unpack_block
    from valvetrain_twin.record.bag import BagReader

    d, rec, maps = files
    m = yaml.safe_load(maps["tdms_encoder"].read_text())
    m["format"] = "mdf4"
    for k in ("teeth_channel", "index_channel"):
        m["angle"]["encoder"][k] = m["angle"]["encoder"][k].split("/", 1)[1]
    m["channels"] = {"valve_lift": {"channel": "Lift", "unit": "mm"}, "crank_speed": {"channel": "n_Mot", "unit": "rpm"},
                     "follower_acceleration": {"channel": "Acc", "unit": "g"}}
    mp = tmp_path / "m.yaml"
    mp.write_text(yaml.safe_dump(m))
    rc, out, err = _import(capsys, d / "run.mf4", mp, tmp_path / "b")
    assert rc == 0, err
    assert "missing tooth pulse(s) outside the wheel's gap bridged" in out and "follower_acceleration <- Acc" in out
    s = load_bag(tmp_path / "b").samples
    C = _ci()
    th = s[:, C["cam_angle"]]
    e = (s[:, C["valve_lift"]] - _truth_at(rec, th, "valve_lift")) * 1e3
    assert np.sqrt(np.mean(e ** 2)) <= 0.004 and np.max(np.abs(e)) <= 0.015
    assert np.isnan(s[:, C["valve_acceleration"]]).all()          # mapped to the follower, not the valve
    with BagReader(tmp_path / "b") as r:
        blk, chans = unpack_block(next(m for _t, _ty, _ts, m in r.messages(["valvetrain/samples"])))
    assert chans[-1] == ("follower_acceleration", "m/s^2") and len(chans) == 15
    a = blk[:, -1]
    at = _truth_at(rec, blk[:, C["cam_angle"]], "valve_acceleration")
    ratio = np.sqrt(np.mean(a ** 2) / np.mean(at ** 2))
    assert 0.8 < ratio < 1.25 and np.corrcoef(a, at)[0, 1] > 0.9     # in m/s^2 (in g the ratio would be 0.1)


def test_csv_with_text_cells_names_the_column_and_keeps_the_rest(files, capsys, tmp_path):
    """A text cell in the first data row and another further down: the first row is not taken for a
    row of units, each bad column is named with its first bad cell, the rest is imported."""
    d, rec, maps = files
    lines = (d / "run.csv").read_text().splitlines()
    head, rows = lines[0], lines[1:]
    r0 = rows[0].split(",")
    r0[2] = "#N/A"                                   # Lift of the first data row
    rows[0] = ",".join(r0)
    r9 = rows[999].split(",")
    r9[3] = "overflow"                               # Acc of data row 1000
    rows[999] = ",".join(r9)
    (tmp_path / "t.csv").write_text("\n".join([head] + rows) + "\n")
    rc, out, err = _import(capsys, tmp_path / "t.csv", maps["csv_export"], tmp_path / "b")
    assert rc == 0, err
    assert "column 'Lift': 1 cell(s) not a number" in out and "data row 1, '#N/A'" in out
    assert "column 'Acc': 1 cell(s) not a number" in out and "data row 1000, 'overflow'" in out
    from valvetrain_twin.analysis.bag_analysis import load_bag

    s = load_bag(tmp_path / "b").samples
    C = _ci()
    assert np.isfinite(s[:, C["valve_lift"]]).mean() > 0.99 and np.isfinite(s[:, C["valve_acceleration"]]).mean() > 0.99


def test_60_minus_2_wheel_without_index_pulse(tmp_path, capsys):
    """A 60-2 crank wheel, no index channel: the first tooth after the gap is the reference (crank 0
    or 360: the file starts at crank 30 deg, so the first one is at 360), plus a dropped tooth."""
    from valvetrain_twin.analysis.bag_analysis import load_bag
    from valvetrain_twin.bench import synthetic as sy

    rec = sy.make_recording(CFG, "paper", rpm=2400.0, duration=0.25, fs=50e3, seed=5, gap=(58, 59), missing=(100,),
                            angle_lsb_deg=0.01)
    sy.write_tdms(rec, tmp_path / "w.tdms")
    m = yaml.safe_load((BENCH / "tdms_encoder.yaml").read_text())
    m["valve"] = "paper"
    del m["angle"]["encoder"]["index_channel"]
    m["angle"]["encoder"].update(missing_teeth=2, reference_crank_deg=360.0)
    mp = tmp_path / "m.yaml"
    mp.write_text(yaml.safe_dump(m))
    rc, out, err = _import(capsys, tmp_path / "w.tdms", mp, tmp_path / "b")
    assert rc == 0, err
    assert "1 missing tooth pulse(s) outside the wheel's gap bridged" in out
    s = load_bag(tmp_path / "b").samples
    C = _ci()
    th = s[:, C["cam_angle"]]
    e = (s[:, C["valve_lift"]] - _truth_at(rec, th, "valve_lift")) * 1e3
    assert np.sqrt(np.mean(e ** 2)) <= 0.004 and np.max(np.abs(e)) <= 0.015
    # samples before the first gap are anchored to it too (angles below 180 cam deg exist)
    assert th[0] < math.radians(180.0)


def test_tdms_with_the_wrong_reference_phase_is_seen_by_compare(files, capsys, tmp_path):
    """The reference angle told 4 crank deg too low: every angle reads 2 cam deg low, so the measured lift
    comes 2 cam deg early against the model, and compare's phase says so."""
    d, rec, maps = files
    m = yaml.safe_load(maps["tdms_encoder"].read_text())
    m["angle"]["encoder"]["reference_crank_deg"] = rec.first_index_crank_deg - 4.0
    mp = tmp_path / "m.yaml"
    mp.write_text(yaml.safe_dump(m))
    rc, _out, err = _import(capsys, d / "run.tdms", mp, tmp_path / "b")
    assert rc == 0, err
    assert main(["compare", str(tmp_path / "b"), "--config", CFG, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["phase"]["mean_cam_deg"] == pytest.approx(-2.0, abs=0.05)


def test_csv_import_and_analyze_and_compare_on_the_bag(files, capsys):
    d, rec, maps = files
    rc, out, err = _import(capsys, d / "run.csv", maps["csv_export"], d / "csv.bag")
    assert rc == 0, err
    assert "cam_speed <- d(angle)/dt" in out
    # analyze reads it through its own bag readers, runs the monitor and the model comparison
    rc = main(["analyze", str(d / "csv.bag"), "--out", str(d / "an"), "--json", "--no-plots", "--no-rrd",
               "--model", CFG])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    summ = json.loads(cap.out)
    assert summ["samples"] > 2000 and "valve_lift" in summ["channels_present"]
    assert summ["model_comparison"]["valve_lift"]["rms_diff"] < 0.02          # mm
    assert summ["complete_cycles"] >= 4
    # compare: error per channel, phase, float (none: 2000-2600 rpm is far below this train's separation)
    assert main(["compare", str(d / "csv.bag"), "--config", CFG, "--json", "--plot", str(d / "cmp.png")]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["channels"]["valve_lift"]["rms"] < 0.006                      # mm, first cycle skipped
    assert abs(res["phase"]["mean_cam_deg"]) < 0.05
    assert res["float"]["measured_onset_rpm"] is None and res["float"]["predicted_onset_rpm"] is None
    assert (d / "cmp.png").stat().st_size > 10000


def test_compare_plot_shows_the_last_complete_cycle_and_the_error_against_speed(files, capsys):
    """The plot a person reads: the last cycle with all its samples (the bag ends mid-cycle), model −
    measured on its own axis, the per-cycle error against the cycle's speed, phase and float in the title."""
    from valvetrain_twin.bench.compare import compare_bench, compare_figure

    d, rec, maps = files
    if not (d / "mdf.bag").exists():
        assert _import(capsys, d / "run.mf4", maps["mdf4_angle_channel"], d / "mdf.bag")[0] == 0
    res = compare_bench(d / "mdf.bag", CFG)
    s, _m = res["_rows"]
    cyc = np.floor(s[:, _ci()["cam_angle"]] / (2 * math.pi) + 1e-9).astype(int)
    ids, n = np.unique(cyc, return_counts=True)
    assert n[-1] < 0.9 * 720 and n[-2] >= 0.9 * 720            # the last one is a part-cycle
    import matplotlib.pyplot as plt

    fig = compare_figure(res)
    try:
        title = fig.axes[0].get_title()
        assert f"cycle {ids[-2]} (" in title and "phase" in title and "float onset" in title
        bottom = [a for a in fig.axes if "RMS error" in a.get_ylabel()][0]
        x = bottom.lines[0].get_xdata()
        assert np.allclose(x, [p["speed_rpm"] for p in res["channels"]["valve_lift"]["per_cycle"]]) and "rpm" in bottom.get_xlabel()
        assert any("model − meas. [µm]" in a.get_ylabel() for a in fig.axes)
    finally:
        plt.close(fig)     # an open figure would leak into later tests of the session


def test_compare_float_onset_measured_vs_predicted(tmp_path, capsys):
    """A heavy train (mass 1.3 kg) floats within a 2600 -> 3400 rpm ramp: both onsets found, close together."""
    from valvetrain_twin.bench import synthetic as sy
    from valvetrain_twin.bench.importer import import_bench
    from valvetrain_twin.bench.mapping import mapping_from_dict

    ov = ["valvetrains.paper.reduced.mass_kg=1.3"]
    rec = sy.make_recording(CFG, "paper", rpm=lambda t: 2600.0 + 2000.0 * t, duration=0.4, fs=50e3,
                            overrides=ov, angle_lsb_deg=0.01, seed=3)
    sy.write_mdf4(rec, tmp_path / "f.mf4")
    m = yaml.safe_load((BENCH / "mdf4_angle_channel.yaml").read_text())
    m["valve"] = "paper"
    import_bench(tmp_path / "f.mf4", mapping_from_dict(m), tmp_path / "b")
    assert main(["compare", str(tmp_path / "b"), "--config", CFG, "--json", "--set", ov[0]]) == 0
    fl = json.loads(capsys.readouterr().out)["float"]
    assert fl["predicted_onset_rpm"] is not None and fl["measured_onset_rpm"] is not None
    assert fl["speed_range_rpm"][0] < fl["predicted_onset_rpm"]
    assert abs(fl["measured_onset_rpm"] - fl["predicted_onset_rpm"]) <= 100.0     # one cycle's speed step: ~85 rpm


# ------------------------------------------------------------------------------------- bad files
def test_missing_measurement_channel_is_named_and_the_rest_imported(files, capsys, tmp_path):
    d, rec, maps = files
    m = yaml.safe_load(maps["mdf4_angle_channel"].read_text())
    m["channels"]["valve_lift"]["channel"] = "Lift_EX1"
    mp = tmp_path / "m.yaml"
    mp.write_text(yaml.safe_dump(m))
    rc, out, err = _import(capsys, d / "run.mf4", mp, tmp_path / "b")
    assert rc == 0, err
    assert "channels.valve_lift" in out and "no channel 'Lift_EX1'" in out and "did you mean 'Lift'" in out
    assert "valve_acceleration <- Acc" in out


def test_missing_angle_channel_is_one_line(files, capsys, tmp_path):
    d, rec, maps = files
    m = yaml.safe_load(maps["mdf4_angle_channel"].read_text())
    m["angle"]["channel"] = "KW_Winkel"
    mp = tmp_path / "m.yaml"
    mp.write_text(yaml.safe_dump(m))
    rc, _out, err = _import(capsys, d / "run.mf4", mp, tmp_path / "b")
    assert "no channel 'KW_Winkel'" in _one_error_line(rc, err)
    assert not (tmp_path / "b").exists()


def test_unknown_units(files, capsys, tmp_path):
    d, rec, maps = files
    # a unit in the mapping that is no unit of the quantity: the mapping's key is named
    m = yaml.safe_load(maps["mdf4_angle_channel"].read_text())
    m["channels"]["valve_lift"]["unit"] = "furlong"
    mp = tmp_path / "m.yaml"
    mp.write_text(yaml.safe_dump(m))
    rc, _out, err = _import(capsys, d / "run.mf4", mp, tmp_path / "b")
    line = _one_error_line(rc, err)
    assert "channels.valve_lift.unit = 'furlong'" in line and "mm" in line
    # a unit in the file that is unknown, the mapping giving none: that channel left out, named
    from asammdf import MDF, Signal

    t = rec.t
    mdf = MDF(version="4.10")
    mdf.append([Signal(rec.channels["CrankAngle"], t, name="CrankAngle", unit="°"),
                Signal(rec.channels["Lift"], t, name="Lift", unit="mm"),
                Signal(rec.channels["Acc"], t, name="Acc", unit="furlong/fortnight^2")])
    mdf.save(str(tmp_path / "u.mf4"), overwrite=True)
    mdf.close()
    m = yaml.safe_load(maps["mdf4_angle_channel"].read_text())
    m["channels"] = {"valve_lift": {"channel": "Lift"}, "valve_acceleration": {"channel": "Acc"}}
    mp.write_text(yaml.safe_dump(m))
    rc, out, err = _import(capsys, tmp_path / "u.mf4", mp, tmp_path / "b2")
    assert rc == 0, err
    assert "channel (channels.valve_acceleration) 'Acc' has the unit 'furlong/fortnight^2'" in out
    assert "valve_lift <- Lift" in out


def test_non_monotonic_angle(files, capsys, tmp_path):
    d, rec, maps = files
    n = rec.t.size
    ang = rec.channels["CrankAngle"].copy()
    # reversal early (0.2 cam cycles in): nothing usable -> one line naming the channel
    early = ang.copy()
    i = n // 40
    early[i:] = early[i] - (early[i:] - early[i])       # runs backwards from sample i
    _csv(tmp_path / "early.csv", rec.t, early, rec.channels["Lift"])
    m = yaml.safe_load(maps["csv_export"].read_text())
    mp = tmp_path / "m.yaml"
    mp.write_text(yaml.safe_dump(m))
    rc, _out, err = _import(capsys, tmp_path / "early.csv", mp, tmp_path / "b")
    line = _one_error_line(rc, err)
    assert "angle channel 'CrankAngle' is not monotonic" in line and "goes back" in line
    # reversal late: imported up to there, warned
    late = ang.copy()
    j = int(0.8 * n)
    late[j:] = np.mod(late[j] - 5.0, 720.0)
    _csv(tmp_path / "late.csv", rec.t, late, rec.channels["Lift"])
    rc, out, err = _import(capsys, tmp_path / "late.csv", mp, tmp_path / "b2")
    assert rc == 0, err
    assert "angle channel 'CrankAngle' goes back by" in out and "imported up to there" in out


def _csv(path, t, ang, lift):
    np.savetxt(str(path), np.column_stack([t, ang, lift]), delimiter=",", header="t [s],CrankAngle [deg],Lift [mm]",
               comments="", fmt="%.9g")


def test_truncated_mdf4_is_one_line_and_truncated_tdms_is_imported_with_a_warning(files, capsys, tmp_path):
    d, rec, maps = files
    raw = (d / "run.mf4").read_bytes()
    (tmp_path / "cut.mf4").write_bytes(raw[: len(raw) // 2])
    rc, _out, err = _import(capsys, tmp_path / "cut.mf4", maps["mdf4_angle_channel"], tmp_path / "b")
    assert "truncated" in _one_error_line(rc, err)
    (tmp_path / "empty.mf4").write_bytes(b"")
    rc, _out, err = _import(capsys, tmp_path / "empty.mf4", maps["mdf4_angle_channel"], tmp_path / "b")
    assert "empty" in _one_error_line(rc, err)
    raw = (d / "run.tdms").read_bytes()
    (tmp_path / "cut.tdms").write_bytes(raw[: int(len(raw) * 0.6)])
    rc, out, err = _import(capsys, tmp_path / "cut.tdms", maps["tdms_encoder"], tmp_path / "b3")
    assert rc == 0, err
    assert "TDMS:" in out                 # npTDMS's own word on the short last segment, as a warning


def test_mapping_errors_are_one_line(tmp_path, capsys):
    (tmp_path / "x.csv").write_text("t,a\n0,1\n")
    for bad, want in (({"angle": {"channel": "a"}, "channels": {"valve_lfit": "x"}}, "did you mean 'valve_lift'"),
                      ({"angle": {"channel": "a", "encoder": {}}, "channels": {"valve_lift": "x"}}, "either 'channel'"),
                      ({"angle": {"encoder": {"teeth_channel": "A", "teeth": 60}}, "channels": {"valve_lift": "x"}},
                       "nothing marks the reference tooth")):
        mp = tmp_path / "m.yaml"
        mp.write_text(yaml.safe_dump(bad))
        rc, _o, err = _import(capsys, tmp_path / "x.csv", mp, tmp_path / "b")
        assert want in _one_error_line(rc, err)


def test_angle_unwrap_and_edges_units():
    """The resampling pieces on exact numbers."""
    from valvetrain_twin.bench import resample as rs
    from valvetrain_twin.bench.units import factor

    phi = np.mod(np.arange(0, 2000, 7.0), 720.0)
    assert np.allclose(rs.unwrap(phi, 720.0), np.arange(0, 2000, 7.0))
    t = np.arange(0, 1, 1e-3)
    v = np.where(np.mod(t, 0.1) < 0.05, 0.0, 5.0)
    te, thr = rs.rising_edges(t, v, 2.5)
    assert thr == 2.5 and te.size == 10 and np.allclose(np.diff(te), 0.1, atol=2e-3)
    assert factor("angular_speed", "1/min") == pytest.approx(2 * math.pi / 60)
    assert factor("acceleration", "g") == pytest.approx(9.80665)
    assert factor("force", "kN") == 1e3 and factor("length", "furlong") is None
    # lower case would make milli- and mega- one spelling: the case decides, another case is refused
    assert factor("force", "mN") == pytest.approx(1e-3) and factor("force", "MN") == 1e6
    assert factor("force", "mn") is None and factor("force", "Mn") is None
    assert factor("pressure", "mPa") == pytest.approx(1e-3) and factor("pressure", "MPa") == 1e6
    assert factor("pressure", "bar") == 1e5


def test_the_importers_cdr_is_rosbags_byte_for_byte():
    """import writes its blocks with its own Float64MultiArray encoder: the same bytes as rosbags'
    serialize_cdr, for labels of every length mod 4 and blocks of 1..301 rows; and they decode back."""
    from valvetrain_twin.bench.importer import f64_multiarray_cdr
    from valvetrain_twin.contract import CHANNELS, block_from_cdr, channel_label
    from valvetrain_twin.record.bag import typestore

    ts = typestore()
    T = ts.types
    rng = np.random.default_rng(0)
    for label in ("a", "ab", "abc", "abcd", "sample", channel_label(CHANNELS)):
        for n, c in ((1, 1), (2, 3), (300, 14), (301, 15)):
            data = rng.normal(size=(n, c))
            data[0, 0] = np.nan
            dims = [("sample", n, n * c), (label, c, c)]
            ref = ts.serialize_cdr(T["std_msgs/msg/Float64MultiArray"](
                layout=T["std_msgs/msg/MultiArrayLayout"](
                    dim=[T["std_msgs/msg/MultiArrayDimension"](label=a, size=b, stride=d) for a, b, d in dims],
                    data_offset=0), data=data.ravel()), "std_msgs/msg/Float64MultiArray")
            assert f64_multiarray_cdr(dims, data) == bytes(ref), (label, n, c)
    blk, chans = block_from_cdr(f64_multiarray_cdr([("sample", 5, 70), (channel_label(CHANNELS), 14, 14)],
                                                   np.arange(70.0).reshape(5, 14)))
    assert chans == list(CHANNELS) and np.array_equal(blk, np.arange(70.0).reshape(5, 14))


def test_live_bench_compare_matches_compare_cycle_by_cycle(files, capsys):
    """monitor_node's bench-mode core, fed the imported bag's blocks, gives compare's per-cycle lift
    deviation (the same model run and pairing; from the second reported cycle on, where both leave out
    the same start-up), and restarts the model when the cam angle steps back."""
    from valvetrain_twin.analysis.bag_analysis import load_bag
    from valvetrain_twin.bench.compare import compare_bench
    from valvetrain_twin.bench.live import LiveBenchCompare
    from valvetrain_twin.config import load_config
    from valvetrain_twin.contract import CHANNELS
    from valvetrain_twin.dynamics import load_valvetrain

    d, rec, maps = files
    if not (d / "tdms.bag").exists():
        assert _import(capsys, d / "run.tdms", maps["tdms_encoder"], d / "tdms.bag")[0] == 0
    bag = load_bag(d / "tdms.bag")
    cfg, _ = load_config(CFG)
    live = LiveBenchCompare(load_valvetrain(cfg, "paper"))
    got = []
    for b in bag.block_arrays():
        got += live.feed(b, CHANNELS)
    got += live.finish()
    off = {p["cycle"]: p for p in compare_bench(bag, CFG)["channels"]["valve_lift"]["per_cycle"]}
    assert len(got) >= 4
    for c in got[1:]:
        assert c.lift_rms_m * 1e3 == pytest.approx(off[c.cycle]["rms"], rel=1e-9)
        assert c.lift_max_m * 1e3 == pytest.approx(off[c.cycle]["max_abs"], rel=1e-9)
    assert max(c.lift_max_m for c in got) < 15e-6
    # the stream replayed from its start: a step back restarts the model (and skips its first cycle)
    n0 = len(live.cycles)
    for b in list(bag.block_arrays())[:40]:
        live.feed(b, CHANNELS)
    assert live.restarts == 2 and len(live.cycles) > n0
