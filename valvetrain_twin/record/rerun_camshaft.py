"""Rerun view of the whole camshaft (sim_node's camshaft mode, ``camshaft/samples``; issue 16 §2).

:class:`CamshaftRerun` takes camshaft blocks (L lobes × N samples × C channels, :data:`CAMSHAFT_CHANNELS`
order) and logs them batched with ``send_columns`` as :class:`~.rerun_log.TwinRerun` does for one valve
(one call per entity per batch; the same timelines ``time`` — the main one — and ``cam_deg``, the drive's
cam angle in whole degrees, on which only the 3D frames and the events live; the same decimation: one
series sample per ~4° of cam unless ``keep`` forces full resolution):

* a 3D camshaft (``camshaft/...``): the shaft along +x from the drive (x = 0) to the last lobe, every lobe
  at its axial position (``position_mm``), its outline (the lobe's lift law from the recorded kinematic
  lift) turning about the shaft axis at the lobe's twisted angle θ_j − φ_j, the follower riding on it and
  the valve moving by its *dynamic* lift, its spring compressing with it — one frame per ``frame_deg`` of
  drive angle, every lobe in the same ``send_columns`` batch;
* time series per lobe, one entity each (the blueprint's entity tree selects a subset): ``lift/<lobe>``
  valve and kinematic lift [mm], ``contact_force/<lobe>`` [N], ``twist/<lobe>`` shaft twist at the lobe
  [deg], ``load_torque/<lobe>`` the lobe's load torque on the shaft [N·m]; for the shaft
  ``drive_torque`` (the torque the drive delivers to the whole shaft [N·m]) and ``speed`` engine speed [rpm];
* monitor events (each tagged with its lobe) as ``TextLog`` (``events``) and markers ``lift_events/<lobe>``.

The single-valve view (:mod:`.rerun_log`) is unchanged.
"""

from __future__ import annotations

import math
import uuid
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ..contract import CAMSHAFT_CHANNELS
from ..monitor.events import severity_of
from .rerun_log import EVENT_COLORS, SERIES_DEG, SPEED_EVERY, WINDOW_S, Geometry, TwinRerun, keep_mask

TWO_PI = 2.0 * math.pi
CC = {n: i for i, (n, _u) in enumerate(CAMSHAFT_CHANNELS)}
#: per lobe panel prefix -> (view title, [(channel, series name with unit, scale from SI)])
LOBE_PANELS = {
    "lift": ("valve lift per lobe [mm]", [("valve_lift", "valve lift [mm]", 1e3),
                                          ("kinematic_lift", "kinematic lift [mm]", 1e3)]),
    "contact_force": ("contact force per lobe [N]", [("contact_force", "contact force [N]", 1.0)]),
    "twist": ("shaft twist at each lobe [deg]", [("shaft_twist", "shaft twist [deg]", 180.0 / math.pi)]),
    "load_torque": ("lobe load torque on the shaft [N·m]", [("drive_torque", "lobe load torque [N·m]", 1.0)]),
}
#: drawn (installed) length of each valve spring [m]
SPRING_LEN = 0.035
#: a colour per lobe (cycled), the same in every panel and in the 3D view
LOBE_COLORS = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                        [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
                        [255, 187, 120], [152, 223, 138]], np.uint8)


def _quat_x(angle: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations by ``angle`` [rad] about +x (the shaft axis)."""
    h = 0.5 * np.asarray(angle, float)
    q = np.zeros((h.size, 4))
    q[:, 0] = np.sin(h)
    q[:, 3] = np.cos(h)
    return q


def blueprint(lobes: Sequence[str], window_s: float = WINDOW_S, eye: tuple | None = None):
    """Default layout: 3D camshaft, events, engine speed, drive torque | lift, contact force, twist, lobe
    load torque (every lobe's entity; hide some in the view's entity tree to look at a subset)."""
    import rerun as rr
    import rerun.blueprint as rrb

    def ts(origin, name):
        axis = rrb.TimeAxis(view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.cursor_relative(seconds=-window_s),
                                                    end=rrb.TimeRangeBoundary.cursor_relative()))
        contents = ["$origin/**"] + (["/lift_events/**"] if origin == "lift" else [])
        return rrb.TimeSeriesView(origin=origin, name=name, contents=contents, axis_x=axis,
                                  plot_legend=rrb.PlotLegend(corner="RightTop", visible=True))

    view3d = {}
    if eye is not None:
        view3d["eye_controls"] = rrb.EyeControls3D(position=eye[0], look_target=eye[1], eye_up=(0.0, 1.0, 0.0))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="camshaft", name=f"camshaft, {len(lobes)} lobes (3D)", **view3d),
                         rrb.TextLogView(origin="events", name="monitor events"),
                         ts("speed", "engine speed [rpm]"),
                         ts("drive_torque", "drive torque on the shaft [N·m]"), row_shares=[4, 2, 1.2, 1.6]),
            rrb.Vertical(*[ts(p, title) for p, (title, _c) in LOBE_PANELS.items()], row_shares=[2, 1.3, 1.3, 1.3]),
            column_shares=[2, 3]),
        rrb.TimePanel(timeline="time", play_state="following"),
        collapse_panels=False,
    )


class CamshaftRerun:
    """Log a whole camshaft to Rerun (module docstring).

    ``lobes``: the lobe names in block order; ``positions_m``: their axial positions [m] (None: 0.2 m
    apart); ``geometries``: lobe name -> :class:`~.rerun_log.Geometry` of its outline (missing: built from
    the lobe's first blocks' kinematic lift, as the single view does). The sinks and the other parameters
    are :class:`~.rerun_log.TwinRerun`'s.
    """

    def __init__(self, rrd: str | Path | None, lobes: Sequence[str], positions_m: Sequence[float] | None = None, *,
                 geometries: dict[str, Geometry] | None = None, frame_deg: float = 15.0, decimate: int | None = None,
                 window_s: float = WINDOW_S, batch_samples: int = 2048, app_id: str = "valvetrain_twin_camshaft",
                 recording_id: str | None = None, spawn: bool = False, grpc_port: int = 9876,
                 connect_url: str | None = None):
        import rerun as rr

        self.rr = rr
        self.lobes = [str(x) for x in lobes]
        L = len(self.lobes)
        self.positions = (np.asarray(positions_m, float) if positions_m is not None
                          else 0.1 + 0.2 * np.arange(L))
        self.geometries = dict(geometries or {})
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id or str(uuid.uuid4()))
        sinks: list = []
        self.rrd = Path(rrd) if rrd is not None else None
        if self.rrd is not None:
            self.rrd.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.rrd)))
        if spawn:
            rr.spawn(port=grpc_port, connect=False, recording=self.rec)
            sinks.append(rr.GrpcSink(connect_url or f"rerun+http://127.0.0.1:{grpc_port}/proxy"))
        elif connect_url:
            sinks.append(rr.GrpcSink(connect_url))
        if not sinks:
            raise ValueError("CamshaftRerun needs an .rrd path, spawn=True or connect_url")
        self.window_s = float(window_s)
        self.rec.set_sinks(*sinks, default_blueprint=blueprint(self.lobes, self.window_s, self.eye()))
        self.frame_step = max(1e-6, math.radians(frame_deg))
        self.decimate = None if decimate is None else max(1, int(decimate))
        self.batch_samples = int(batch_samples)
        self._buf: list[np.ndarray] = []
        self._keep: list[np.ndarray] = []
        self._buf_n = 0
        self._count = 0
        self._t0: float | None = None
        self._next_frame: float | None = None
        self._geom_done = False
        self._pending: list[np.ndarray] = []
        self._closed = False
        self.n_samples = self.n_logged = self.n_frames = 0
        self._log_static_series()

    # ------------------------------------------------------------------ static parts
    def eye(self) -> tuple[tuple, tuple]:
        """Camera (position, look target) [m]: in front (+z) of the shaft's middle, the whole shaft in view."""
        x0, x1 = -0.05, float(self.positions.max()) + 0.05 if self.positions.size else 0.3
        cx, cy = 0.5 * (x0 + x1), 0.06
        dist = 0.9 * (x1 - x0) + 0.25
        return (cx, cy + 0.25 * dist, dist), (cx, cy, 0.0)

    def _color(self, j: int) -> list[int]:
        return LOBE_COLORS[j % len(LOBE_COLORS)].tolist()

    def _log_static_series(self) -> None:
        rr = self.rr
        for j, name in enumerate(self.lobes):
            for p, (_title, chans) in LOBE_PANELS.items():
                cols = [self._color(j)] + ([[150, 150, 150]] if len(chans) > 1 else [])
                self.rec.log(f"{p}/{name}", rr.SeriesLines(names=[f"{name}: {c[1]}" for c in chans], colors=cols,
                                                           widths=[1.5] + [1.0] * (len(chans) - 1)), static=True)
            self.rec.log(f"lift_events/{name}", rr.SeriesPoints(names=f"{name}: monitor events", markers="cross",
                                                                 marker_sizes=6.0, colors=[230, 40, 40]), static=True)
        self.rec.log("drive_torque", rr.SeriesLines(names="drive torque on the shaft [N·m]", colors=[20, 20, 20],
                                                    widths=1.8), static=True)
        self.rec.log("speed", rr.SeriesLines(names="engine speed [rpm]", widths=1.5), static=True)
        self.rec.log("events", rr.TextDocument("Monitor events of every lobe (float, bounce, resonance) with the "
                                               "lobe, cam-angle range and speed."), static=True)

    def _log_static_geometry(self) -> None:
        rr = self.rr
        log = lambda p, a: self.rec.log(p, a, static=True)  # noqa: E731
        log("camshaft", rr.ViewCoordinates.RIGHT_HAND_Y_UP)
        x1 = float(self.positions.max()) + 0.03 if self.positions.size else 0.3
        log("camshaft/shaft", rr.LineStrips3D([[[0.0, 0, 0], [x1, 0, 0]]], radii=0.006, colors=[120, 120, 120],
                                              labels="camshaft"))
        log("camshaft/drive", rr.Ellipsoids3D(centers=[[0.0, 0, 0]], half_sizes=[[0.008, 0.045, 0.045]],
                                              colors=[90, 90, 90], labels="drive gear"))
        for j, name in enumerate(self.lobes):
            g = self.geometries[name]
            col = self._color(j)
            root = f"camshaft/{name}"
            log(root, rr.Transform3D(translation=[float(self.positions[j]), 0.0, 0.0]))
            # outline in the lobe's y-z plane: radius r0 + lift(ψ) at body angle ψ from +y (rotation -θ about x
            # brings the point at ψ = θ to the top)
            r = g.r0 + g.lift
            pts = np.stack([np.zeros_like(r), r * np.cos(g.phi), r * np.sin(g.phi)], axis=1)
            log(f"{root}/cam/lobe", rr.LineStrips3D([np.vstack([pts, pts[:1]])], colors=col, radii=0.0012,
                                                    labels=name))
            log(f"{root}/follower/body", rr.Boxes3D(centers=[[0, g.r0 + g.follower_h / 2, 0]],
                                                    half_sizes=[[0.008, g.follower_h / 2, 0.008]], colors=[80, 160, 220]))
            y_ret, y_head = 0.150, 0.095
            log(f"{root}/valve/stem", rr.LineStrips3D([[[0, 0.17, 0], [0, y_head, 0]]], radii=0.0035,
                                                      colors=[200, 200, 200]))
            log(f"{root}/valve/head", rr.Ellipsoids3D(centers=[[0, y_head, 0]], half_sizes=[[0.016, 0.002, 0.016]],
                                                      colors=col))
            log(f"{root}/valve/retainer", rr.Ellipsoids3D(centers=[[0, y_ret, 0]], half_sizes=[[0.012, 0.0015, 0.012]],
                                                          colors=[160, 160, 160]))
            # the valve opens downward, away from its seat just above the head; the spring sits on the head
            # (fixed, SPRING_LEN below the retainer) and is compressed by the retainer as the valve opens
            log(f"{root}/seat", rr.Ellipsoids3D(centers=[[0, y_head + 0.003, 0]], half_sizes=[[0.018, 0.001, 0.018]],
                                                colors=[90, 90, 90]))
            log(f"{root}/spring_base", rr.Transform3D(translation=[0.0, y_ret - SPRING_LEN, 0.0]))
            s = np.linspace(0.0, 1.0, 300)
            a = TWO_PI * 7 * s
            helix = np.stack([0.010 * np.cos(a), s * SPRING_LEN, 0.010 * np.sin(a)], axis=1)
            log(f"{root}/spring_base/spring/coil", rr.LineStrips3D([helix], radii=0.0007, colors=[90, 200, 90]))
        self._geom_done = True

    # ------------------------------------------------------------------ logging
    def log_block(self, block: np.ndarray, channels: Sequence[str] | None = None, keep: np.ndarray | None = None) -> None:
        """One camshaft block (L × n × C; columns :data:`CAMSHAFT_CHANNELS` unless ``channels`` names them).
        ``keep`` (n booleans): samples logged whatever the decimation. Batched as TwinRerun.log_block."""
        b = np.asarray(block, float)
        if b.ndim != 3 or b.shape[1] == 0:
            return
        if b.shape[0] != len(self.lobes):
            raise ValueError(f"camshaft block of {b.shape[0]} lobes, the view has {len(self.lobes)}")
        names = [n for n, _u in CAMSHAFT_CHANNELS] if channels is None else list(channels)
        if names != [n for n, _u in CAMSHAFT_CHANNELS]:
            full = np.full(b.shape[:2] + (len(CAMSHAFT_CHANNELS),), np.nan)
            for j, n in enumerate(names):
                if n in CC:
                    full[:, :, CC[n]] = b[:, :, j]
            b = full
        self._buf.append(b)
        self._keep.append(np.zeros(b.shape[1], bool) if keep is None else np.asarray(keep, bool))
        self._buf_n += b.shape[1]
        if self._buf_n >= self.batch_samples:
            self._send_buffer()

    def _send_buffer(self) -> None:
        if not self._buf:
            return
        b = self._buf[0] if len(self._buf) == 1 else np.concatenate(self._buf, axis=1)
        k = self._keep[0] if len(self._keep) == 1 else np.concatenate(self._keep)
        self._buf, self._keep, self._buf_n = [], [], 0
        self._send(b, k)

    def _time(self, t: np.ndarray):
        return self.rr.TimeColumn("time", duration=t - self._t0)

    def _send(self, b: np.ndarray, keep: np.ndarray) -> None:
        rr = self.rr
        th = b[0, :, CC["cam_angle"]]
        t = b[0, :, CC["time"]]
        if self._t0 is None:
            self._t0 = float(t[0]) if np.isfinite(t[0]) else 0.0
        if self.decimate is None:
            d = np.abs(np.diff(th))
            d = d[np.isfinite(d) & (d > 0)]
            spacing = float(np.median(d)) if d.size else math.radians(SERIES_DEG)
            self.decimate = max(1, int(round(math.radians(SERIES_DEG) / spacing)))
        n = self.decimate
        g = np.arange(b.shape[1]) + self._count
        self._count += b.shape[1]
        pick = (g % n == 0) | keep
        last = np.zeros(b.shape[1], bool)
        last[-1] = True
        sparse = (g % (n * SPEED_EVERY) == 0) | last
        s = b[:, pick]
        idx = [self._time(t[pick])]
        send = self.rec.send_columns
        for j, name in enumerate(self.lobes):
            for p, (_title, chans) in LOBE_PANELS.items():
                cols = np.stack([s[j, :, CC[c]] * sc for c, _nm, sc in chans], axis=1)
                if np.isfinite(cols).any():
                    send(f"{p}/{name}", indexes=idx, columns=rr.Scalars.columns(scalars=cols))
        T = s[0, :, CC["shaft_drive_torque"]]
        if np.isfinite(T).any():
            send("drive_torque", indexes=idx, columns=rr.Scalars.columns(scalars=T[:, None]))
        w = b[0, sparse, CC["cam_speed"]]
        if np.isfinite(w).any():
            send("speed", indexes=[self._time(t[sparse])], columns=rr.Scalars.columns(scalars=(w * 60.0 / math.pi)[:, None]))
        self.n_samples += b.shape[1]
        self.n_logged += int(pick.sum())
        self._log_frames(b)

    def _log_frames(self, b: np.ndarray) -> None:
        rr = self.rr
        missing = [nm for nm in self.lobes if nm not in self.geometries]
        if missing:
            self._pending.append(b)
            if sum(x.shape[1] for x in self._pending) < 2 * 720 and not self._closed:
                return
            allb = np.concatenate(self._pending, axis=1)
            self._pending = []
            for j, nm in enumerate(self.lobes):
                if nm not in self.geometries:
                    self.geometries[nm] = Geometry.from_samples(allb[j, :, :len(CC) - 3])
            self._log_frames(allb)
            return
        if not self._geom_done:
            self._log_static_geometry()
        th = b[0, :, CC["cam_angle"]]
        if self._next_frame is None:
            self._next_frame = math.ceil(th[0] / self.frame_step) * self.frame_step
        k = np.floor((th - self._next_frame) / self.frame_step)
        pick = np.flatnonzero(np.diff(np.concatenate([[-1.0], k])) > 0) if th.size else np.array([], int)
        pick = pick[th[pick] >= self._next_frame - 1e-12]
        if pick.size == 0:
            return
        self._next_frame += (math.floor((th[pick[-1]] - self._next_frame) / self.frame_step) + 1) * self.frame_step
        f = b[:, pick]
        idx = [self._time(f[0, :, CC["time"]]),
               rr.TimeColumn("cam_deg", sequence=np.rint(np.degrees(f[0, :, CC["cam_angle"]])).astype(np.int64))]
        m = pick.size
        send = self.rec.send_columns
        for j, name in enumerate(self.lobes):
            gm = self.geometries[name]
            tw = f[j, :, CC["shaft_twist"]]
            psi = f[j, :, CC["cam_angle"]] - np.where(np.isfinite(tw), tw, 0.0)   # the lobe's twisted angle
            cam = gm.cam_lift_at(psi)
            lift = f[j, :, CC["valve_lift"]]
            lift = np.where(np.isfinite(lift), lift, gm.ratio * cam)
            root = f"camshaft/{name}"
            send(f"{root}/cam", indexes=idx, columns=rr.Transform3D.columns(quaternion=_quat_x(-psi)))
            send(f"{root}/follower", indexes=idx,
                 columns=rr.Transform3D.columns(translation=np.stack([np.zeros(m), cam, np.zeros(m)], axis=1)))
            send(f"{root}/valve", indexes=idx,
                 columns=rr.Transform3D.columns(translation=np.stack([np.zeros(m), -lift, np.zeros(m)], axis=1)))
            scale = np.clip((SPRING_LEN - lift) / SPRING_LEN, 0.05, 2.0)
            send(f"{root}/spring_base/spring", indexes=idx,
                 columns=rr.Transform3D.columns(scale=np.stack([np.ones(m), scale, np.ones(m)], axis=1)))
        self.n_frames += m

    def log_events(self, events: Iterable[Any]) -> None:
        """Monitor events (dicts with ``lobe``, or Event objects) as text log entries + markers on the lobe's lift."""
        rr = self.rr
        self._send_buffer()
        rows = [e.to_dict() if hasattr(e, "to_dict") else dict(e) for e in events]
        rows = [d for d in rows if d.get("kind") != "restart"]
        if not rows:
            return
        th = np.array([d.get("cam_start_rad") or 0.0 for d in rows], float)
        t = np.array([d.get("time_start_s") or 0.0 for d in rows], float)
        t0 = self._t0 if self._t0 is not None else float(t.min())
        idx = [rr.TimeColumn("time", duration=t - t0),
               rr.TimeColumn("cam_deg", sequence=np.rint(np.degrees(th)).astype(np.int64))]
        text = [(f"{d['lobe']}: " if d.get("lobe") else "") + TwinRerun._describe(d) for d in rows]
        level = [severity_of(d.get("kind")) for d in rows]
        colors = np.array([EVENT_COLORS.get(d["kind"], [200, 200, 200]) for d in rows], np.uint8)
        self.rec.send_columns("events", indexes=idx, columns=rr.TextLog.columns(text=text, level=level, color=colors))
        for name in self.lobes:
            sel = [i for i, d in enumerate(rows) if d.get("lobe") == name]
            if not sel:
                continue
            g = self.geometries.get(name)
            mark = [float(g.ratio * g.cam_lift_at(np.array([th[i]]))[0] * 1e3) if g is not None else 0.0 for i in sel]
            self.rec.send_columns(f"lift_events/{name}",
                                  indexes=[rr.TimeColumn("time", duration=t[sel] - t0),
                                           rr.TimeColumn("cam_deg", sequence=np.rint(np.degrees(th[sel])).astype(np.int64))],
                                  columns=rr.Scalars.columns(scalars=np.asarray(mark, float)[:, None]))

    # a status line and a flush: the single valve's own (the same recording fields)
    log_status = TwinRerun.log_status
    flush = TwinRerun.flush

    def close(self) -> None:
        """Flush and disconnect (the .rrd gets its footer)."""
        if self._closed:
            return
        self._closed = True
        self._send_buffer()
        if self._pending:
            pend, self._pending = self._pending, []
            self._log_frames(np.concatenate(pend, axis=1))
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def log_camshaft_analysis(a, rrd: str | Path, batch: int = 50_000, full_resolution: bool = False) -> Path:
    """The ``.rrd`` of ``analyze`` for a camshaft bag: every lobe's blocks (decimated, full resolution
    around every lobe's event onsets and over the last cycles; ``full_resolution``: every sample, a 3D
    frame per 2°), the offline events of every lobe, the diagnostics. Each lobe's outline is its recorded
    kinematic lift; the axial positions are the bag's derived ``position_mm`` (else 0.2 m apart)."""
    cs = a.bag.camshaft
    names = cs.lobes
    info = {d.get("lobe"): d for d in ((a.bag.derived or {}).get("lobes") or []) if isinstance(d, dict)}
    pos = [info.get(n, {}).get("position_mm") for n in names]
    positions = [float(p) * 1e-3 for p in pos] if all(isinstance(p, (int, float)) for p in pos) else None
    nch = len(CAMSHAFT_CHANNELS) - 3
    geoms = {n: Geometry.from_samples(cs.samples[j, :, :nch]) for j, n in enumerate(names)}
    s0 = cs.samples[0]
    window = WINDOW_S
    w_end = s0[-1, CC["cam_speed"]] if s0.shape[0] else float("nan")
    if np.isfinite(w_end) and w_end > 0:
        window = float(np.clip(3 * TWO_PI / w_end, 0.05, 5.0))
    if full_resolution:
        keep = np.ones(s0.shape[0], bool)
    else:
        keep = np.zeros(s0.shape[0], bool)
        evs = a.summary.get("events") or []
        for j, n in enumerate(names):
            keep |= keep_mask(cs.samples[j, :, :nch], [e for e in evs if e.get("lobe") == n])
    kw = {"decimate": 1, "frame_deg": 2.0} if full_resolution else {}
    with CamshaftRerun(rrd, names, positions, geometries=geoms, window_s=window, **kw) as tr:
        for i in range(0, s0.shape[0], batch):
            tr.log_block(cs.samples[:, i:i + batch], keep=keep[i:i + batch])
        tr.log_events(a.summary.get("events") or [])
        for t, level, msg in a.bag.diagnostics[:: max(1, len(a.bag.diagnostics) // 500)]:
            tr.log_status(t, level, msg)
    return Path(rrd)
