"""Rerun logging: batched series with units on both timelines, events, the 3D valvetrain, the blueprint,
and files that pass `rerun rrd verify`."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from benchmarks._synthetic_bags import sample_blocks
from valvetrain_twin.contract import CHANNEL_INDEX as CI, N_CHANNELS
from valvetrain_twin.record.rerun_log import FLAG_COLORS, PANELS, Geometry, TwinRerun, keep_mask, rrd_verify

TWO = 2 * np.pi


def _entity(path, entity):
    """(time [ns], values rows x k, timelines) of one entity, read back with rerun.chunk.RrdReader."""
    from rerun.chunk import RrdReader

    ts, vals, tls = [], [], set()
    for c in RrdReader(path).stream():
        if c.entity_path != entity or c.is_static:
            continue
        rb = c.to_record_batch()
        tls |= set(c.timeline_names)
        ts.append(np.asarray(rb.column("time").cast("int64")))
        col = [n for n in rb.schema.names if n.endswith(":scalars") or n.endswith(":quaternion")
               or n.endswith(":translation") or n.endswith(":scale") or n.endswith(":text")][0]
        vals.extend(rb.column(col).to_pylist())
    order = np.argsort(np.concatenate(ts), kind="stable") if ts else np.array([], int)
    return (np.concatenate(ts)[order] if ts else np.array([]), [vals[i] for i in order], tls)


def _cli(*args) -> str:
    exe = str(__import__("pathlib").Path(sys.executable).with_name("rerun"))
    p = subprocess.run([exe, *args], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    return p.stdout


def test_twin_rerun_file_verifies_and_holds_everything(tmp_path):
    from valvetrain_twin.config import load_config
    from valvetrain_twin.monitor import FloatEvent

    cfg, _ = load_config(None)
    geom = Geometry.from_config(cfg, "exhaust")
    assert geom.lift.max() > 5e-3  # the cam lobe is the event's lift law (m), not a placeholder
    blocks = list(sample_blocks(rpm_start=1500, duration=0.5, spacing_deg=0.5, block_samples=288, float_rpm=1400))
    s = np.vstack(blocks)
    n = s.shape[0]
    rrd = tmp_path / "twin.rrd"
    with TwinRerun(rrd, geometry=geom) as tr:
        for b in blocks:
            tr.log_block(b)
        ev = FloatEvent(time_start_s=0.1, time_end_s=0.101, cam_start_rad=3.0, cam_end_rad=3.1, speed_rpm=1500.0)
        tr.log_events([ev, ev.to_dict()])
    assert tr.decimate == 8  # 0.5° spacing -> one logged sample per 4° (SERIES_DEG)
    ok, text = rrd_verify(rrd)
    assert ok, text
    t_ns = np.rint((s[:, CI["time"]] - s[0, CI["time"]]) * 1e9).astype(np.int64)
    for ent, (_title, chans) in PANELS.items():
        t, v, tls = _entity(rrd, "/" + ent)
        assert tls == {"time"}, (ent, tls)  # the series live on the time timeline
        assert all(len(row) == len(chans) for row in v), ent  # one row holds the panel's channels
        if ent in FLAG_COLORS:  # flags: only the samples around changes, the step read back is exact
            assert 2 <= len(t) < n / 4, (ent, len(t))
            vals = np.array([r[0] for r in v])
            latest = vals[np.searchsorted(t, t_ns + 2, side="right") - 1]  # latest-at, ±2 ns of float->ns rounding
            np.testing.assert_array_equal(latest, s[:, CI[chans[0][0]]])
        elif ent == "signals/speed":
            assert n / 8 / 3 <= len(t) <= n / 8 / 3 + 4
        else:
            assert len(t) == -(-n // 8), (ent, len(t))
            got = np.array([r[0] for r in v])
            np.testing.assert_allclose(got, s[::8, CI[chans[0][0]]] * chans[0][2])
    span = np.degrees(s[-1, CI["cam_angle"]] - s[0, CI["cam_angle"]])
    for ent in ("/valvetrain/cam", "/valvetrain/follower", "/valvetrain/valve", "/valvetrain/rocker_pivot/rocker",
                "/valvetrain/spring_base/spring"):
        t, v, tls = _entity(rrd, ent)
        assert tls == {"time", "cam_deg"} and abs(len(t) - span / 15.0) <= 2  # one 3D frame per 15 cam degrees
    t, v, tls = _entity(rrd, "/events")
    assert len(v) == 2 and tls == {"time", "cam_deg"}
    t, v, _ = _entity(rrd, "/signals/lift_events")
    assert len(v) == 2
    out = _cli("rrd", "print", "-vvv", str(rrd))
    assert "valve lift [mm]" in out and "contact force [N]" in out and "engine speed [rpm]" in out
    assert "cam drive torque [N·m]" in out and "contact lost [0/1]" in out
    assert "cam_angle" not in out  # no millidegree timeline any more
    # the blueprint: the time panel on `time`, every time-series view on a cursor-relative window, the 3D framed
    assert out.count("TimeAxis:view_range") >= 7 and "TimePanelBlueprint:timeline" in out
    assert "EyeControls3D:position" in out
    stats = _cli("rrd", "stats", str(rrd))
    assert "cam_deg:" in stats and "time:" in stats


def test_full_resolution_and_keep_mask(tmp_path):
    """decimate=1 logs every sample; keep= forces samples through the decimation; keep_mask keeps the
    onset of an event episode and the last cycles, not the whole episode."""
    blocks = list(sample_blocks(rpm_start=1500, duration=0.3, spacing_deg=0.5, block_samples=500))
    s = np.vstack(blocks)
    with TwinRerun(tmp_path / "full.rrd", decimate=1) as tr:
        for b in blocks:
            tr.log_block(b)
    assert len(_entity(tmp_path / "full.rrd", "/signals/acceleration")[0]) == s.shape[0]
    keep = np.zeros(s.shape[0], bool)
    keep[100:150] = True
    with TwinRerun(tmp_path / "keep.rrd") as tr:
        tr.log_block(s, keep=keep)
    t = _entity(tmp_path / "keep.rrd", "/signals/acceleration")[0]
    t_ns = np.rint((s[:, CI["time"]] - s[0, CI["time"]]) * 1e9).astype(np.int64)
    idx = np.arange(s.shape[0])
    assert len(t) == int(((idx % 8 == 0) | keep).sum())
    assert np.abs(t[np.searchsorted(t, t_ns[100:150] - 2)] - t_ns[100:150]).max() <= 2  # every kept sample, ±2 ns
    th = np.arange(0, 100 * TWO, 0.01)
    samples = np.zeros((th.size, N_CHANNELS))
    samples[:, CI["cam_angle"]] = th
    ev = [{"kind": "float", "cam_start_rad": (10 + k) * TWO + 3.0, "cam_end_rad": (10 + k) * TWO + 3.2}
          for k in range(30)]  # a 30-cycle float episode
    m = keep_mask(samples, ev, last_cycles=3)
    kept = th[m]
    assert kept.min() == pytest.approx(9 * TWO + 3.0, abs=0.02)  # one revolution before the onset
    assert not m[(th > 12 * TWO) & (th < 90 * TWO)].any()  # the rest of the episode is decimated
    assert m[th >= 97 * TWO + 0.05].all()  # the last 3 revolutions


def test_size_per_second_of_run(tmp_path):
    """A 0.5° run at 2100 rpm: <= 0.3 MB per second of run by default, the full-resolution file >= 5x that."""
    import os

    from valvetrain_twin.config import load_config

    geom = Geometry.from_config(load_config(None)[0], "exhaust")
    sizes = {}
    for name, kw in {"default": {}, "full": {"decimate": 1, "frame_deg": 2.0}}.items():
        with TwinRerun(tmp_path / f"{name}.rrd", geometry=geom, **kw) as tr:
            for b in sample_blocks(rpm_start=2100, duration=3.0, spacing_deg=0.5, block_samples=2000):
                tr.log_block(b)
        sizes[name] = os.path.getsize(tmp_path / f"{name}.rrd") / 3.0
    assert sizes["default"] <= 0.3e6, sizes
    assert sizes["full"] >= 5 * sizes["default"], sizes


def test_geometry_from_samples_matches_the_law():
    """Without a config the lobe comes from the recorded kinematic lift / rocker ratio."""
    blocks = np.vstack(list(sample_blocks(rpm_start=1000, duration=0.3, spacing_deg=0.5)))
    g = Geometry.from_samples(blocks, n=720, rocker_ratio=1.5)
    from benchmarks._synthetic_bags import lift_law

    x, _, _ = lift_law(g.phi)
    np.testing.assert_allclose(g.lift * 1.5, x, atol=2e-5)
    lobe = g.lobe()
    r = np.hypot(lobe[:, 0], lobe[:, 1])
    assert r.min() == pytest.approx(g.r0) and r.max() == pytest.approx(g.r0 + x.max() / 1.5, rel=1e-3)


def test_serve_grpc_sink_and_clean_close(tmp_path):
    """Serving gRPC for a viewer elsewhere and writing the file at once; close() ends the file."""
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    tr = TwinRerun(tmp_path / "x.rrd", serve=True, grpc_port=port)
    assert tr.url.endswith(f":{port}/proxy")
    for b in sample_blocks(rpm_start=1200, duration=0.1):
        tr.log_block(b)
    tr.close()
    ok, text = rrd_verify(tmp_path / "x.rrd")
    assert ok, text


def test_only_the_run_timelines(tmp_path):
    """No wall-clock log_time/log_tick timelines (status lines are columns too): the recording's time
    range is the run's, from `time`."""
    from rerun.chunk import RrdReader

    blocks = list(sample_blocks(rpm_start=1200, duration=0.2, spacing_deg=0.5, block_samples=300))
    with TwinRerun(tmp_path / "s.rrd") as tr:
        for b in blocks:
            tr.log_block(b)
        tr.log_status(0.1, "OK", "running")
    names = set()
    for c in RrdReader(tmp_path / "s.rrd").stream():
        if not c.is_static:
            names |= set(c.timeline_names)
    assert names == {"time", "cam_deg"}, names
    t, v, _ = _entity(tmp_path / "s.rrd", "/events/status")
    assert v == [["running"]]
