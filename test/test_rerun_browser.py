"""The Rerun view in a real browser: the web viewer of the pinned rerun-sdk serves a demo ``.rrd`` on
localhost, headless Chromium renders it (WebGL on SwiftShader, no GPU), and the screenshot is checked
for what is drawn — coloured series lines in the plot panels, not only that the file verifies.

Skipped with the reason when no Chromium is installed (the README's test command runs on machines with
only Python and pip; Debian: ``apt-get install chromium``)."""

from __future__ import annotations

import asyncio
import base64
import io
import json
import shutil
import socket
import subprocess
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from benchmarks._synthetic_bags import sample_blocks

CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (Debian: apt-get install chromium): "
                                                             "the Rerun web-viewer screenshot test needs a browser")
#: the screenshot's size in CSS pixels (the viewer lays its panels out in it)
WINDOW = (1600, 1000)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rerun_binary() -> Path:
    """The rerun viewer binary itself: the ``rerun`` console script is a Python wrapper whose PID, when
    killed, leaves the binary holding the ports."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).with_name("rerun")
    if not exe.is_file():
        pytest.skip(f"the rerun-sdk wheel has no viewer binary at {exe}")
    return exe


def _demo_rrd(path: Path) -> int:
    """A demo recording: 1.5 s of the synthetic valvetrain, 1500 -> 2200 rpm, float above 1900 rpm, one
    float event, the 3D geometry of the shipped exhaust valvetrain. Returns the samples logged."""
    from valvetrain_twin.config import load_config
    from valvetrain_twin.monitor import FloatEvent
    from valvetrain_twin.record.rerun_log import Geometry, TwinRerun

    cfg, _ = load_config(None)
    blocks = list(sample_blocks(rpm_start=1500, rpm_end=2200, duration=1.5, spacing_deg=0.5, block_samples=288,
                                float_rpm=1900))
    with TwinRerun(path, geometry=Geometry.from_config(cfg, "exhaust")) as tr:
        for b in blocks:
            tr.log_block(b)
        tr.log_events([FloatEvent(time_start_s=1.2, time_end_s=1.201, cam_start_rad=3.0, cam_end_rad=3.1,
                                  speed_rpm=2000.0)])
    return sum(b.shape[0] for b in blocks)


def chromatic_mask(img: np.ndarray) -> np.ndarray:
    """Pixels of a saturated colour (series lines, markers); the viewer's own chrome is grey on near-black."""
    rgb = img[..., :3].astype(float)
    if rgb.max() <= 1.0:
        rgb *= 255.0
    mx, mn = rgb.max(axis=2), rgb.min(axis=2)
    return (mx > 90) & ((mx - mn) > 0.45 * mx)


def drawn_summary(img: np.ndarray, grid: int = 8) -> dict:
    """What is drawn, layout-free: chromatic pixels overall, the grid cells (grid x grid) holding more
    than 0.5 % chromatic pixels, and the hue bins (12 of 30°) with more than 300 chromatic pixels."""
    import colorsys

    m = chromatic_mask(img)
    h, w = m.shape
    cells = 0
    for i in range(grid):
        for j in range(grid):
            c = m[i * h // grid:(i + 1) * h // grid, j * w // grid:(j + 1) * w // grid]
            cells += int(c.mean() > 0.005)
    rgb = img[..., :3].astype(float)
    rgb = rgb / 255.0 if rgb.max() > 1.0 else rgb
    px = rgb[m]
    hues = np.array([colorsys.rgb_to_hsv(*p)[0] for p in px[:: max(1, len(px) // 20000)]])
    scale = len(px) / max(1, len(hues))
    counts = np.bincount((hues * 12).astype(int) % 12, minlength=12) * scale
    return {"chromatic": int(m.sum()), "cells": cells, "hues": int((counts > 300).sum())}


class Chromium:
    """Headless Chromium driven over the DevTools protocol (tornado's websocket client: tornado comes with
    dask.distributed), so that the screenshot is taken when the viewer has drawn, not after a guessed wait:
    the wasm viewer compiles for seconds to tens of seconds on a loaded machine."""

    def __init__(self, profile: Path):
        self.proc = subprocess.Popen(
            [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--no-first-run", "--remote-debugging-port=0",
             f"--user-data-dir={profile}", f"--window-size={WINDOW[0]},{WINDOW[1]}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        self.port = None
        for line in self.proc.stderr:   # "DevTools listening on ws://127.0.0.1:PORT/devtools/browser/..."
            if "DevTools listening on ws://" in line:
                self.port = int(line.split("ws://", 1)[1].split("/", 1)[0].rsplit(":", 1)[1])
                break
            if time.monotonic() > deadline:
                break
        assert self.port, "chromium did not open its DevTools port"
        threading.Thread(target=self.proc.stderr.read, daemon=True).start()   # keep its stderr drained

    def page_ws(self) -> str:
        with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list", timeout=10) as r:
            pages = [t for t in json.loads(r.read()) if t.get("type") == "page"]
        assert pages, "chromium has no page target"
        return pages[0]["webSocketDebuggerUrl"]

    def capture_when(self, url: str, drawn, timeout_s: float = 120.0, settle_s: float = 3.0):
        """Open ``url``; screenshot every 2 s until ``drawn(summary)`` holds, then once more after
        ``settle_s`` (the final frame). Returns (image, summary, seconds until drawn or None)."""
        return asyncio.run(self._capture(url, drawn, timeout_s, settle_s))

    async def _capture(self, url, drawn, timeout_s, settle_s):
        import matplotlib.image as mpimg
        from tornado.websocket import websocket_connect

        conn = await websocket_connect(self.page_ws(), max_message_size=64 << 20)
        seq = 0

        async def call(method, **params):
            nonlocal seq
            seq += 1
            await conn.write_message(json.dumps({"id": seq, "method": method, "params": params}))
            while True:
                msg = await conn.read_message()
                assert msg is not None, "the DevTools connection closed"
                d = json.loads(msg)
                if d.get("id") == seq:
                    assert "error" not in d, d["error"]
                    return d["result"]

        async def shot():
            r = await call("Page.captureScreenshot", format="png")
            img = mpimg.imread(io.BytesIO(base64.b64decode(r["data"])), format="png")
            return img, drawn_summary(img)

        await call("Emulation.setDeviceMetricsOverride", width=WINDOW[0], height=WINDOW[1], deviceScaleFactor=1,
                   mobile=False)
        await call("Page.navigate", url=url)
        t0 = time.monotonic()
        img, summ, t_drawn = None, None, None
        while time.monotonic() - t0 < timeout_s:
            await asyncio.sleep(2.0)
            img, summ = await shot()
            if drawn(summ):
                t_drawn = time.monotonic() - t0
                await asyncio.sleep(settle_s)
                img, summ = await shot()
                break
        conn.close()
        return img, summ, t_drawn

    def close(self):
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)


@pytest.fixture
def served(tmp_path):
    """(viewer URL, samples) of the demo .rrd served by `rerun --serve-web` on 127.0.0.1 only."""
    rrd = tmp_path / "demo.rrd"
    n = _demo_rrd(rrd)
    grpc, web = _free_port(), _free_port()
    log = open(tmp_path / "rerun_serve.log", "w")
    proc = subprocess.Popen([str(_rerun_binary()), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc),
                             "--web-viewer-port", str(web), str(rrd)], stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            assert proc.poll() is None, (tmp_path / "rerun_serve.log").read_text()[-2000:]
            assert time.monotonic() < deadline, "the web viewer did not answer within 60 s"
            time.sleep(0.3)
        proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        yield f"http://127.0.0.1:{web}/?url={proxy}", n
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        log.close()
    # the binary itself was stopped: its ports are free again
    for port in (grpc, web):
        with socket.socket() as s:
            s.bind(("127.0.0.1", port))


@needs_chromium
@pytest.mark.slow   # ~70 s on 2 loaded cores: the wasm viewer compiles in a software-rendered browser
def test_web_viewer_draws_the_series(served, tmp_path):
    """What the viewer draws of the demo: coloured lines in every band of the plot column, many cells and
    hues of the window. Measured on 2 loaded cores (Chromium 150, SwiftShader): ~25 000 chromatic pixels
    in ~35 of 64 cells, 8 hues; the viewer's loading screen: 0."""
    url, _n = served
    browser = Chromium(tmp_path / "chromium_profile")
    try:
        img, got, t_drawn = browser.capture_when(url, lambda s: s["chromatic"] > 6000 and s["cells"] >= 12)
    finally:
        browser.close()
    shot = tmp_path / "rerun_web.png"
    import matplotlib.image as mpimg

    mpimg.imsave(shot, img)
    assert t_drawn is not None, f"the viewer drew no series within 120 s: {got} (screenshot {shot})"
    assert img.shape[:2] == (WINDOW[1], WINDOW[0])
    assert got["chromatic"] > 6000 and got["cells"] >= 12 and got["hues"] >= 5, got
    # the plot column (right of the 3D view, left of the selection panel): lines in each of its six bands
    # (lift, velocity, acceleration, forces, flags: every panel of the blueprint's right column)
    h, w = img.shape[:2]
    col = chromatic_mask(img)[int(0.04 * h):int(0.78 * h), int(0.41 * w):int(0.80 * w)]
    bands = [round(float(b.mean()), 4) for b in np.array_split(col, 6, axis=0)]
    assert all(b > 0.002 for b in bands), (bands, str(shot))


def test_flags_are_drawn_as_steps(tmp_path):
    """What the browser showed before: the contact-lost / seated flags (kept only either side of each
    change) averaged into ramps at 0.5 by the viewer's default aggregation. Their series style now says
    step-after and no aggregation (MinMax reorders a fall into a rise); read back from the .rrd."""
    import rerun as rr
    from rerun.chunk import RrdReader

    from valvetrain_twin.record.rerun_log import FLAG_COLORS

    rrd = tmp_path / "demo.rrd"
    _demo_rrd(rrd)
    style = {}
    for c in RrdReader(rrd).stream():
        if c.is_static and c.entity_path.lstrip("/") in FLAG_COLORS:
            rb = c.to_record_batch()
            style[c.entity_path.lstrip("/")] = (rb.column("SeriesLines:interpolation_mode").to_pylist()[0][0],
                                                rb.column("SeriesLines:aggregation_policy").to_pylist()[0][0])
    want = (rr.components.InterpolationMode.StepAfter.value, rr.components.AggregationPolicy.Off.value)
    assert style == {ent: want for ent in FLAG_COLORS}, style
