"""Rerun logging: batched series with units on both timelines, events, the 3D valvetrain, the blueprint,
and files that pass `rerun rrd verify`."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

from valvetrain_twin.contract import CHANNEL_INDEX as CI
from valvetrain_twin.record.rerun_log import SERIES, Geometry, TwinRerun, rrd_verify
from benchmarks._synthetic_bags import sample_blocks


def _rrd_rows(path) -> dict[str, int]:
    """entity path -> rows, from `rerun rrd print` (the CLI of the installed SDK)."""
    exe = [str(__import__("pathlib").Path(sys.executable).with_name("rerun")), "rrd", "print", str(path)]
    out = subprocess.run(exe, capture_output=True, text=True, timeout=120).stdout
    rows: dict[str, int] = {}
    for m in re.finditer(r"with (\d+) rows .*? - (/\S+) - data columns: \[([^\]]*)\]", out):
        rows[m.group(2)] = rows.get(m.group(2), 0) + int(m.group(1))
    return rows


def test_twin_rerun_file_verifies_and_holds_everything(tmp_path):
    from valvetrain_twin.config import load_config
    from valvetrain_twin.monitor import FloatEvent

    cfg, _ = load_config(None)
    geom = Geometry.from_config(cfg, "exhaust")
    assert geom.lift.max() > 5e-3  # the cam lobe is the event's lift law (m), not a placeholder
    blocks = list(sample_blocks(rpm_start=1500, duration=0.5, spacing_deg=0.25, block_samples=288))
    n = sum(len(b) for b in blocks)
    rrd = tmp_path / "twin.rrd"
    with TwinRerun(rrd, geometry=geom, frame_deg=2.0) as tr:
        for b in blocks:
            tr.log_block(b)
        ev = FloatEvent(time_start_s=0.1, time_end_s=0.101, cam_start_rad=3.0, cam_end_rad=3.1, speed_rpm=1500.0)
        tr.log_events([ev, ev.to_dict()])
    ok, text = rrd_verify(rrd)
    assert ok, text
    rows = _rrd_rows(rrd)
    for ch, (path, _name, _s) in SERIES.items():
        assert rows.get("/" + path, 0) >= n, (path, rows.get("/" + path))  # every sample of every channel
    span = np.degrees(blocks[-1][-1, CI["cam_angle"]] - blocks[0][0, CI["cam_angle"]])
    for ent in ("/valvetrain/cam", "/valvetrain/follower", "/valvetrain/valve", "/valvetrain/rocker_pivot/rocker",
                "/valvetrain/spring_base/spring"):
        assert abs(rows.get(ent, 0) - span / 2.0) <= 2  # one 3D frame per 2 cam degrees
    assert rows.get("/events", 0) == 3 and rows.get("/signals/lift/events", 0) == 3  # static text/style + 2
    assert any(k.startswith("/view/") for k in rows)  # the blueprint travels with the file
    out = subprocess.run([str(__import__("pathlib").Path(sys.executable).with_name("rerun")), "rrd", "print", "-vvv",
                          str(rrd)], capture_output=True, text=True, timeout=120).stdout
    assert "valve lift [mm]" in out and "contact force [N]" in out  # series named with units
    assert "cam_angle" in out and "time" in out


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
