"""Rerun view of the twin (rerun-sdk 0.41): live (spawn a viewer / serve gRPC) and ``.rrd`` files.

:class:`TwinRerun` takes sample blocks (contract layout) and logs them **batched** with
``send_columns`` (one call per entity per block: millions of samples/s, against ~25k/s for one
``rr.log`` per sample):

* timelines ``time`` (duration, s since the first sample; the **main** timeline, the one the
  blueprint opens on) and ``cam_deg`` (sequence, the unwrapped cam angle in **whole degrees**:
  Rerun sequence timelines are integers; on it only the 3D frames and the events);
* one entity per panel, its channels as named series with units (``signals/lift`` "valve lift [mm]"
  + "kinematic lift [mm]", ``signals/forces`` contact/seat/spring forces [N], ``signals/torque``
  [N·m], ``signals/speed`` engine speed [rpm], ``signals/flags/*`` contact lost / seated [0/1]);
  every panel opens on the last ``window_s`` seconds of the run (a few whole cam revolutions), not
  on the viewer's default zoom;
* **size**: a person cannot see 0.25° detail over minutes of run, so the series keep every
  ``decimate``-th sample (default: one sample per ~4° of cam, :data:`SERIES_DEG`), and the 3D one
  frame per ``frame_deg`` (default 15°, 24 per revolution); ``keep`` masks (``log_block(b, keep=)``)
  hold full resolution where it matters (:func:`log_analysis`: every flagged event ±1 cycle and the
  last cycles). ``decimate=1, frame_deg=2`` is the full-resolution file (~10x larger);
* monitor events as ``TextLog`` entries (``events``) and markers on the lift plot
  (``signals/lift_events``), on both timelines;
* a 3D view of the valvetrain at the simulated state (``valvetrain/...``): the cam lobe drawn from the
  lift law (the cam event of the config; else the recorded kinematic lift) rotating, the follower
  riding on it, the rocker tilting about its pivot, the valve moving by its *dynamic* lift and the
  spring between head and retainer compressing with it — all as batched ``Transform3D`` columns;
  the camera looks at the whole drawing (cam to valve head) from the front;
* a blueprint (3D view, events, speed, torque | lift, velocity, acceleration, forces, flags) sent
  as default.

``close()`` flushes and disconnects, so that the file has its footer and passes ``rerun rrd verify``.
"""

from __future__ import annotations

import math
import uuid
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ..contract import CHANNEL_INDEX, CHANNEL_NAMES
from ..monitor.events import event_from_dict, severity_of

CI = CHANNEL_INDEX
TWO_PI = 2.0 * math.pi

#: panel entity -> (view title, [(channel, series name with unit, scale from SI)])
PANELS = {
    "signals/lift": ("valve lift [mm]", [("valve_lift", "valve lift [mm]", 1e3),
                                          ("kinematic_lift", "kinematic lift [mm]", 1e3)]),
    "signals/velocity": ("valve velocity [m/s]", [("valve_velocity", "valve velocity [m/s]", 1.0)]),
    "signals/acceleration": ("valve acceleration [m/s²]",
                             [("valve_acceleration", "valve acceleration [m/s²]", 1.0)]),
    "signals/forces": ("forces [N]", [("contact_force", "contact force [N]", 1.0),
                                      ("seat_force", "seat force [N]", 1.0),
                                      ("spring_force_retainer", "spring force, retainer [N]", 1.0),
                                      ("spring_force_seat", "spring force, head [N]", 1.0)]),
    "signals/torque": ("cam drive torque [N·m]", [("drive_torque", "cam drive torque [N·m]", 1.0)]),
    # cam rad/s -> engine rpm (the cam turns at half the crank speed)
    "signals/speed": ("engine speed [rpm]", [("cam_speed", "engine speed [rpm]", 60.0 / math.pi)]),
    "signals/flags/contact_lost": ("contact lost [0/1]", [("contact_lost", "contact lost [0/1]", 1.0)]),
    "signals/flags/seated": ("valve seated [0/1]", [("seated", "valve seated [0/1]", 1.0)]),
}
#: channel -> (entity, series name with unit, scale from SI), one row per channel
SERIES = {ch: (ent, name, scale) for ent, (_t, chans) in PANELS.items() for ch, name, scale in chans}
FLAG_COLORS = {"signals/flags/contact_lost": [230, 40, 40], "signals/flags/seated": [60, 120, 230]}
#: default cam degrees between logged series samples (decimation; 1 = every sample)
SERIES_DEG = 4.0
#: engine speed is logged every SPEED_EVERY-th decimated sample (it changes slowly: ~every 10°)
SPEED_EVERY = 3
#: default view window [s] of the time-series panels (cursor-relative)
WINDOW_S = 0.5
EVENT_COLORS = {"float": [230, 40, 40], "bounce": [255, 150, 0], "resonance": [160, 60, 220],
                "omega_ratio": [60, 120, 230]}


def blueprint(window_s: float = WINDOW_S, eye: tuple | None = None):
    """Default layout: the time cursor follows the newest data (the end of a file), every time-series
    panel opens on the last ``window_s`` s behind it (whole cam revolutions with data), the 3D view
    from ``eye`` = (position, look target) [m]."""
    import rerun as rr
    import rerun.blueprint as rrb

    def ts(origin, name, contents=None):
        axis = rrb.TimeAxis(view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.cursor_relative(seconds=-window_s),
                                                    end=rrb.TimeRangeBoundary.cursor_relative()))
        return rrb.TimeSeriesView(origin=origin, name=name, contents=contents or "$origin/**", axis_x=axis,
                                  plot_legend=rrb.PlotLegend(corner="RightTop", visible=True))

    view3d = {}
    if eye is not None:
        view3d["eye_controls"] = rrb.EyeControls3D(position=eye[0], look_target=eye[1], eye_up=(0.0, 1.0, 0.0))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="valvetrain", name="valvetrain (3D)", **view3d),
                         rrb.TextLogView(origin="events", name="monitor events"),
                         ts("signals/speed", "engine speed [rpm]"),
                         ts("signals/torque", "cam drive torque [N·m]"), row_shares=[4, 2, 1.3, 1.3]),
            rrb.Vertical(ts("signals", "valve lift [mm]", ["/signals/lift/**", "/signals/lift_events/**"]),
                         ts("signals/velocity", "valve velocity [m/s]"),
                         ts("signals/acceleration", "valve acceleration [m/s²]"),
                         ts("signals/forces", "forces [N]"),
                         ts("signals/flags", "contact lost / seated [0/1]"), row_shares=[2, 1.3, 1.5, 1.5, 1]),
            column_shares=[2, 3]),
        rrb.TimePanel(timeline="time", play_state="following"),  # cursor at the newest data
        collapse_panels=False,
    )


class Geometry:
    """Drawing of the valvetrain for the 3D view [m], laid out in the x-y plane (z toward the viewer).

    ``cam_lift(φ)`` [m] is the follower (cam-side) lift against cam angle φ (mod 2π) on ``n`` points,
    from the cam event's lift law; the valve side is ``rocker_ratio`` × the cam side.
    """

    def __init__(self, cam_lift: np.ndarray, rocker_ratio: float = 1.5, base_radius: float = 0.02,
                 source: str = "law"):
        self.phi = np.linspace(0.0, TWO_PI, cam_lift.size, endpoint=False)
        self.lift = np.asarray(cam_lift, float)
        self.ratio = float(rocker_ratio)
        self.r0 = base_radius
        self.source = source
        self.arm_cam = 0.030                                  # pivot to follower end [m]
        self.arm_valve = self.arm_cam * self.ratio            # pivot to valve end [m]
        self.follower_h = 0.012
        self.y_rocker = self.r0 + self.follower_h
        self.x_valve = self.arm_cam + self.arm_valve
        self.spring_len = 0.045                               # installed length [m]
        self.y_head = self.y_rocker - 0.010 - self.spring_len - 0.005

    @classmethod
    def from_config(cls, config: dict, valve: str = "exhaust", n: int = 720) -> "Geometry":
        from ..cam.event import load_event

        ev = load_event(config, valve)
        phi = np.linspace(0.0, TWO_PI, n, endpoint=False)
        return cls(np.asarray(ev.cam(phi).lift, float), ev.rocker_ratio, source=f"cam law of events.{valve}")

    @classmethod
    def from_samples(cls, samples: np.ndarray, n: int = 720, rocker_ratio: float = 1.5) -> "Geometry":
        """From the recorded kinematic (valve-side) lift folded over cam angle, / rocker ratio."""
        th = np.mod(samples[:, CI["cam_angle"]], TWO_PI)
        x = samples[:, CI["kinematic_lift"]]
        ok = np.isfinite(x)
        if not ok.any():
            x, ok = samples[:, CI["valve_lift"]], np.isfinite(samples[:, CI["valve_lift"]])
        bins = np.rint(th[ok] / TWO_PI * n).astype(int) % n
        s = np.bincount(bins, weights=x[ok], minlength=n)
        c = np.bincount(bins, minlength=n)
        lift = np.where(c > 0, s / np.maximum(c, 1), np.nan)
        idx = np.arange(n)
        good = np.isfinite(lift)
        lift = np.interp(idx, idx[good], lift[good], period=n) if good.any() else np.zeros(n)
        return cls(np.maximum(lift, 0.0) / rocker_ratio, rocker_ratio, source="recorded kinematic lift")

    def cam_lift_at(self, theta: np.ndarray) -> np.ndarray:
        return np.interp(np.mod(theta, TWO_PI), self.phi, self.lift, period=TWO_PI)

    def eye(self) -> tuple[tuple, tuple]:
        """Camera (position, look target) [m] of the 3D view: in front (+z) of the drawing's centre, far
        enough for the whole of it (cam lobe at full lift to valve head, and the labels) in view."""
        r = self.r0 + float(self.lift.max())
        x0, x1 = -r - 0.01, self.x_valve + 0.03
        y0, y1 = self.y_head - 0.040, max(r, self.y_rocker) + 0.01
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        dist = 1.4 * max(x1 - x0, y1 - y0)
        return (cx, cy, dist), (cx, cy, 0.0)

    def lobe(self) -> np.ndarray:
        """Cam outline in the cam's body frame: radius r0 + lift(ψ) at body angle ψ from +y."""
        r = self.r0 + self.lift
        pts = np.stack([-r * np.sin(self.phi), r * np.cos(self.phi), np.zeros_like(r)], axis=1)
        return np.vstack([pts, pts[:1]])

    def spring_helix(self, turns: int = 7, radius: float = 0.012, n: int = 400) -> np.ndarray:
        s = np.linspace(0.0, 1.0, n)
        a = TWO_PI * turns * s
        return np.stack([radius * np.cos(a), s * self.spring_len, radius * np.sin(a)], axis=1)


def _quat_z(angle: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations by ``angle`` [rad] about +z."""
    h = 0.5 * np.asarray(angle, float)
    q = np.zeros((h.size, 4))
    q[:, 2] = np.sin(h)
    q[:, 3] = np.cos(h)
    return q


class TwinRerun:
    """Log the twin to Rerun (see module docstring).

    Parameters
    ----------
    rrd:
        ``.rrd`` file to write (``None``: none).
    spawn:
        start a viewer on this machine and stream to it.
    serve:
        serve gRPC (``rerun+http://<host>:<port>/proxy``) for a viewer elsewhere; ``grpc_port``.
    geometry:
        :class:`Geometry` of the 3D view (``None``: built from the first blocks' kinematic lift).
    frame_deg:
        cam degrees between 3D frames (default 15: 24 per revolution).
    decimate:
        log every ``decimate``-th sample of the series (``None``: one per :data:`SERIES_DEG` cam
        degrees at the spacing of the first block; 1: every sample).
    window_s:
        seconds of run the time-series panels show (behind the time cursor).
    """

    def __init__(self, rrd: str | Path | None = None, *, spawn: bool = False, serve: bool = False,
                 grpc_port: int = 9876, app_id: str = "valvetrain_twin", geometry: Geometry | None = None,
                 frame_deg: float = 15.0, recording_id: str | None = None, connect_url: str | None = None,
                 batch_samples: int = 2048, decimate: int | None = None, window_s: float = WINDOW_S):
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id or str(uuid.uuid4()))
        sinks = []
        if rrd is not None:
            self.rrd = Path(rrd)
            self.rrd.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.rrd)))
        else:
            self.rrd = None
        self.url = None
        if spawn:
            rr.spawn(port=grpc_port, connect=False, recording=self.rec)
            sinks.append(rr.GrpcSink(connect_url or f"rerun+http://127.0.0.1:{grpc_port}/proxy"))
        elif connect_url:
            sinks.append(rr.GrpcSink(connect_url))
        if serve:
            sinks.append(rr.GrpcServerSink(port=grpc_port))
            self.url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        if not sinks:
            raise ValueError("TwinRerun needs an .rrd path, spawn=True, serve=True or connect_url")
        self.rec.set_sinks(*sinks, default_blueprint=blueprint(window_s, geometry.eye() if geometry else None))
        self.geometry = geometry
        self.window_s = float(window_s)
        self._eye_sent = geometry is not None
        self.frame_step = max(1e-6, math.radians(frame_deg))
        self.decimate = None if decimate is None else max(1, int(decimate))
        self._count = 0                      # samples sent so far (decimation phase across blocks)
        self._flag_last: dict[str, float] = {}
        self._next_frame = None
        self._t0: float | None = None
        self._static_done = False
        self._geom_static = False
        self._pending: list[np.ndarray] = []
        self._buf: list[np.ndarray] = []
        self._keep: list[np.ndarray] = []
        self._buf_n = 0
        self.batch_samples = int(batch_samples)
        self.n_samples = 0                   # samples received
        self.n_logged = 0                    # samples logged to the series
        self.n_frames = 0
        self._closed = False
        self._log_static_series()

    # ------------------------------------------------------------------ static parts
    def _log_static_series(self):
        rr = self.rr
        for ent, (_title, chans) in PANELS.items():
            # flags: a step held until the next change, and no averaging of the 0 and the 1 either side of a
            # change into one pixel (the default aggregation drew ramps at 0.5; MinMax reorders a fall into a rise)
            kw = ({"colors": FLAG_COLORS[ent], "interpolation_mode": "StepAfter", "aggregation_policy": "Off"}
                  if ent in FLAG_COLORS else {})
            self.rec.log(ent, rr.SeriesLines(names=[c[1] for c in chans], widths=[1.5] * len(chans), **kw), static=True)
        self.rec.log("signals/lift_events", rr.SeriesPoints(names="monitor events", markers="cross", marker_sizes=6.0,
                                                            colors=[230, 40, 40]), static=True)
        self.rec.log("events", rr.TextDocument("Monitor events of the twin (float, bounce, resonance) with cam-angle "
                                               "range and speed."), static=True)

    def _log_static_geometry(self):
        rr, g = self.rr, self.geometry
        log = lambda p, a: self.rec.log(p, a, static=True)  # noqa: E731
        log("valvetrain", rr.ViewCoordinates.RIGHT_HAND_Y_UP)
        log("valvetrain/cam/lobe", rr.LineStrips3D([g.lobe()], colors=[200, 200, 60], radii=0.0006,
                                                   labels=f"cam lobe ({g.source})"))
        log("valvetrain/cam/shaft", rr.Points3D([[0, 0, 0]], radii=0.004, colors=[120, 120, 120]))
        log("valvetrain/follower/body", rr.Boxes3D(centers=[[0, g.r0 + g.follower_h / 2, 0]],
                                                   half_sizes=[[0.008, g.follower_h / 2, 0.008]],
                                                   colors=[80, 160, 220], labels="follower"))
        log("valvetrain/rocker_pivot", rr.Transform3D(translation=[g.arm_cam, g.y_rocker, 0.0]))
        log("valvetrain/rocker_pivot/pin", rr.Points3D([[0, 0, 0]], radii=0.003, colors=[120, 120, 120]))
        log("valvetrain/rocker_pivot/rocker/arm", rr.LineStrips3D([[[-g.arm_cam, 0, 0], [g.arm_valve, 0, 0]]],
                                                                  radii=0.003, colors=[180, 120, 80], labels="rocker"))
        stem_top = g.y_rocker - 0.002
        head = g.y_head - 0.030
        log("valvetrain/valve/stem", rr.LineStrips3D([[[g.x_valve, stem_top, 0], [g.x_valve, head, 0]]], radii=0.0035,
                                                     colors=[200, 200, 200], labels="valve"))
        log("valvetrain/valve/head", rr.Ellipsoids3D(centers=[[g.x_valve, head, 0]], half_sizes=[[0.018, 0.002, 0.018]],
                                                     colors=[200, 200, 200]))
        log("valvetrain/valve/retainer", rr.Ellipsoids3D(centers=[[g.x_valve, g.y_head + g.spring_len, 0]],
                                                         half_sizes=[[0.014, 0.0015, 0.014]], colors=[160, 160, 160]))
        log("valvetrain/seat", rr.Ellipsoids3D(centers=[[g.x_valve, head - 0.003, 0]], half_sizes=[[0.02, 0.001, 0.02]],
                                               colors=[90, 90, 90], labels="seat"))
        log("valvetrain/spring_base", rr.Transform3D(translation=[g.x_valve, g.y_head, 0.0]))
        log("valvetrain/spring_base/spring/coil", rr.LineStrips3D([g.spring_helix()], radii=0.0008,
                                                                  colors=[90, 200, 90], labels="valve spring"))
        self._geom_static = True
        if not self._eye_sent:  # geometry known only now (built from the first blocks): frame the 3D view
            self.rec.send_blueprint(blueprint(self.window_s, g.eye()), make_active=False, make_default=True)
            self._eye_sent = True

    # ------------------------------------------------------------------ logging
    def _index(self, th: np.ndarray, t: np.ndarray, cam: bool = True) -> list:
        rr = self.rr
        idx = [rr.TimeColumn("time", duration=t - self._t0)]
        if cam and th is not None:
            idx.append(rr.TimeColumn("cam_deg", sequence=np.rint(np.degrees(th)).astype(np.int64)))
        return idx

    def log_block(self, block: np.ndarray, channels: Sequence[str] = CHANNEL_NAMES,
                  keep: np.ndarray | None = None) -> None:
        """Log one sample block (n x C, contract columns unless ``channels`` says otherwise).

        ``keep`` (n booleans): samples logged whatever the decimation (full resolution there).
        Blocks are gathered until ``batch_samples`` samples are waiting (~80 ms of the twin at 2100 rpm
        and 0.25°) and then sent in one ``send_columns`` per entity: the per-call cost dominates for
        small blocks. ``flush()`` / ``close()`` send what waits."""
        b = np.asarray(block, float)
        if b.ndim != 2 or b.shape[0] == 0:
            return
        if list(channels) != list(CHANNEL_NAMES):
            full = np.full((b.shape[0], len(CHANNEL_NAMES)), np.nan)
            for j, n in enumerate(channels):
                if n in CI:
                    full[:, CI[n]] = b[:, j]
            b = full
        self._buf.append(b)
        self._keep.append(np.zeros(b.shape[0], bool) if keep is None else np.asarray(keep, bool))
        self._buf_n += b.shape[0]
        if self._buf_n >= self.batch_samples:
            self._send_buffer()

    def _send_buffer(self) -> None:
        if not self._buf:
            return
        b = self._buf[0] if len(self._buf) == 1 else np.vstack(self._buf)
        k = self._keep[0] if len(self._keep) == 1 else np.concatenate(self._keep)
        self._buf, self._keep, self._buf_n = [], [], 0
        self._send(b, k)

    def _decimation(self, th: np.ndarray) -> int:
        if self.decimate is None:
            d = np.abs(np.diff(th))
            d = d[np.isfinite(d) & (d > 0)]
            spacing = float(np.median(d)) if d.size else math.radians(SERIES_DEG)
            self.decimate = max(1, int(round(math.radians(SERIES_DEG) / spacing)))
        return self.decimate

    def _send(self, b: np.ndarray, keep: np.ndarray) -> None:
        rr = self.rr
        th = b[:, CI["cam_angle"]]
        t = b[:, CI["time"]]
        if self._t0 is None:
            self._t0 = float(t[0]) if np.isfinite(t[0]) else 0.0
        n = self._decimation(th)
        gidx = np.arange(b.shape[0]) + self._count
        self._count += b.shape[0]
        pick = (gidx % n == 0) | keep
        last = np.zeros(b.shape[0], bool)
        last[-1] = True
        sparse = (gidx % (n * SPEED_EVERY) == 0) | last
        s = b[pick]
        idx_dense = self._index(s[:, CI["cam_angle"]], s[:, CI["time"]], cam=False)
        for ent, (_title, chans) in PANELS.items():
            if ent in FLAG_COLORS:   # 0/1 flags: the samples either side of every change (an exact step)
                v = b[:, CI[chans[0][0]]]
                if not np.isfinite(v).any():
                    continue
                v = np.where(np.isfinite(v), v, -1.0)
                prev = np.concatenate([[self._flag_last.get(ent, np.nan)], v[:-1]])
                ch = v != prev
                rows = ch | np.concatenate([ch[1:], [False]]) | last
                self._flag_last[ent] = v[-1]
                f = b[rows]
                self.rec.send_columns(ent, indexes=self._index(None, f[:, CI["time"]], cam=False),
                                      columns=rr.Scalars.columns(scalars=f[:, CI[chans[0][0]]] * chans[0][2]))
                continue
            rows_b, idx = (b[sparse], None) if ent == "signals/speed" else (s, idx_dense)
            cols = np.stack([rows_b[:, CI[c]] * scale for c, _name, scale in chans], axis=1)
            if not np.isfinite(cols).any():
                continue
            idx = idx or self._index(None, rows_b[:, CI["time"]], cam=False)
            self.rec.send_columns(ent, indexes=idx, columns=rr.Scalars.columns(scalars=cols))
        self.n_samples += b.shape[0]
        self.n_logged += s.shape[0]
        self._log_frames(b)

    def _log_frames(self, b: np.ndarray) -> None:
        rr = self.rr
        if self.geometry is None:
            self._pending.append(b)
            if sum(x.shape[0] for x in self._pending) < 2 * 720 and not self._closed:
                return
            self.geometry = Geometry.from_samples(np.vstack(self._pending))
            pend, self._pending = self._pending, []
            for x in pend:
                self._log_frames(x)
            return
        if not self._geom_static:
            self._log_static_geometry()
        th = b[:, CI["cam_angle"]]
        if self._next_frame is None:
            self._next_frame = math.ceil(th[0] / self.frame_step) * self.frame_step
        k = np.floor((th - self._next_frame) / self.frame_step)
        pick = np.flatnonzero(np.diff(np.concatenate([[-1.0], k])) > 0) if th.size else np.array([], int)
        pick = pick[th[pick] >= self._next_frame - 1e-12]
        if pick.size == 0:
            return
        self._next_frame = (math.floor((th[pick[-1]] - self._next_frame) / self.frame_step) + 1) * self.frame_step + self._next_frame
        g = self.geometry
        f = b[pick]
        thf = f[:, CI["cam_angle"]]
        idx = self._index(thf, f[:, CI["time"]])
        cam = g.cam_lift_at(thf)
        lift = f[:, CI["valve_lift"]]
        lift = np.where(np.isfinite(lift), lift, g.ratio * cam)
        n = thf.size
        send = self.rec.send_columns
        send("valvetrain/cam", indexes=idx, columns=rr.Transform3D.columns(quaternion=_quat_z(-thf)))
        send("valvetrain/follower", indexes=idx,
             columns=rr.Transform3D.columns(translation=np.stack([np.zeros(n), cam, np.zeros(n)], axis=1)))
        send("valvetrain/rocker_pivot/rocker", indexes=idx,
             columns=rr.Transform3D.columns(quaternion=_quat_z(-np.arctan2(cam, g.arm_cam))))
        send("valvetrain/valve", indexes=idx,
             columns=rr.Transform3D.columns(translation=np.stack([np.zeros(n), -lift, np.zeros(n)], axis=1)))
        scale = np.clip((g.spring_len - lift) / g.spring_len, 0.05, 2.0)
        send("valvetrain/spring_base/spring", indexes=idx,
             columns=rr.Transform3D.columns(scale=np.stack([np.ones(n), scale, np.ones(n)], axis=1)))
        self.n_frames += n

    def log_events(self, events: Iterable[Any]) -> None:
        """Monitor events (Event objects or their dicts) as text log entries + markers on the lift plot."""
        rr = self.rr
        self._send_buffer()
        rows = []
        for e in events:
            d = e.to_dict() if hasattr(e, "to_dict") else dict(e)
            rows.append(d)
        if not rows:
            return
        th = np.array([d.get("cam_start_rad") or 0.0 for d in rows], float)
        t = np.array([d.get("time_start_s") or 0.0 for d in rows], float)
        t0 = self._t0 if self._t0 is not None else float(t.min())
        idx = [rr.TimeColumn("time", duration=t - t0),
               rr.TimeColumn("cam_deg", sequence=np.rint(np.degrees(th)).astype(np.int64))]
        text = [self._describe(d) for d in rows]
        level = [severity_of(d.get("kind")) for d in rows]     # each event type's own severity
        colors = np.array([EVENT_COLORS.get(d["kind"], [200, 200, 200]) for d in rows], np.uint8)
        self.rec.send_columns("events", indexes=idx, columns=rr.TextLog.columns(text=text, level=level, color=colors))
        mark = np.array([(d.get("max_separation_m") or 0.0) * 0 + self._lift_at(d) for d in rows], float)
        self.rec.send_columns("signals/lift_events", indexes=idx, columns=rr.Scalars.columns(scalars=mark))

    def _lift_at(self, d) -> float:
        if self.geometry is None or d.get("cam_start_rad") is None:
            return 0.0
        return float(self.geometry.ratio * self.geometry.cam_lift_at(np.array([d["cam_start_rad"]]))[0] * 1e3)

    @staticmethod
    def _describe(d: dict) -> str:
        try:
            return event_from_dict(d).describe()
        except Exception:  # noqa: BLE001 - foreign event dict
            return (f"{d.get('kind')} at cam {d.get('cam_start_deg', float('nan')):.1f}-"
                    f"{d.get('cam_end_deg', float('nan')):.1f} deg, {d.get('speed_rpm', float('nan')):.0f} rpm")

    def log_status(self, t: float, level: str, message: str) -> None:
        """A diagnostics status line at time ``t`` [s] (sent as a column: no wall-clock ``log_time``
        timeline, whose span — the milliseconds of writing the file — the viewer would show)."""
        rr = self.rr
        self.rec.send_columns("events/status", indexes=[rr.TimeColumn("time", duration=[t - (self._t0 or t)])],
                              columns=rr.TextLog.columns(text=[message],
                                                         level=[{"OK": "INFO", "STALE": "WARN"}.get(level, level)]))

    def flush(self) -> None:
        self._send_buffer()
        self.rec.flush()

    def close(self) -> None:
        """Flush and disconnect (the .rrd gets its footer)."""
        if self._closed:
            return
        self._closed = True
        self._send_buffer()
        if self._pending:
            pend, self._pending = self._pending, []
            self.geometry = Geometry.from_samples(np.vstack(pend))
            for x in pend:
                self._log_frames(x)
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def keep_mask(samples: np.ndarray, events: Iterable[Any] = (), last_cycles: int = 3,
              margin_rad: float = TWO_PI, gap_rad: float = 20 * TWO_PI) -> np.ndarray:
    """Samples kept at full resolution by :func:`log_analysis`: the last ``last_cycles`` cam revolutions
    and ``margin_rad`` (one cam revolution) either side of every event *onset* — an event of a kind
    that none of that kind precedes within ``gap_rad`` (20 cam revolutions; a float episode of 300 cycles keeps its
    first cycles, not all 300: a person reads where it began; the rest is at the decimated rate)."""
    th = samples[:, CI["cam_angle"]]
    keep = np.zeros(th.size, bool)
    if th.size == 0:
        return keep
    keep |= th >= np.nanmax(th) - last_cycles * TWO_PI
    last_end: dict[str, float] = {}
    rows = [e.to_dict() if hasattr(e, "to_dict") else dict(e) for e in events]
    for d in sorted((d for d in rows if d.get("cam_start_rad") is not None), key=lambda d: d["cam_start_rad"]):
        a, b = d["cam_start_rad"], d.get("cam_end_rad")
        b = a if b is None else b
        kind = str(d.get("kind"))
        onset = a - last_end.get(kind, -math.inf) > gap_rad
        last_end[kind] = max(b, last_end.get(kind, -math.inf))
        if not onset:
            continue
        lo, hi = np.searchsorted(th, [a - margin_rad, b + margin_rad])  # th is the unwrapped (rising) angle
        keep[lo:hi] = True
    return keep


def log_analysis(a, rrd: str | Path, config: dict | None = None, batch: int = 50_000,
                 full_resolution: bool = False) -> Path:
    """The ``.rrd`` of ``analyze``: the blocks of the bag (decimated, full resolution around every event
    and over the last cycles; ``full_resolution``: every sample, a 3D frame per 2°), the offline monitor
    events, the live ones. The panels open on the last 3 cam revolutions."""
    geom = None
    valve = (a.bag.derived or {}).get("valve", "exhaust")
    if config is not None:
        try:
            geom = Geometry.from_config(config, valve=valve)
        except Exception:  # noqa: BLE001 - config without this event: draw from the recording
            geom = None
    if geom is None:
        geom = Geometry.from_samples(a.bag.samples)
    s = a.bag.samples
    window = WINDOW_S
    w_end = s[-1, CI["cam_speed"]] if s.shape[0] else float("nan")
    if np.isfinite(w_end) and w_end > 0:
        window = float(np.clip(3 * TWO_PI / w_end, 0.05, 5.0))  # 3 cam revolutions at the final speed
    keep = keep_mask(s, a.events) if not full_resolution else np.ones(s.shape[0], bool)
    kw = {"decimate": 1, "frame_deg": 2.0} if full_resolution else {}
    with TwinRerun(rrd, geometry=geom, app_id="valvetrain_twin_analyze", window_s=window, **kw) as tr:
        for i in range(0, s.shape[0], batch):  # offline: big batches (fewer, larger chunks)
            tr.log_block(s[i:i + batch], keep=keep[i:i + batch])
        tr.log_events(a.events)
        for t, level, msg in a.bag.diagnostics[:: max(1, len(a.bag.diagnostics) // 500)]:
            tr.log_status(t, level, msg)
    return Path(rrd)


def rrd_verify(path: str | Path) -> tuple[bool, str]:
    """Run ``rerun rrd verify`` (the CLI of the installed rerun-sdk) on ``path``: (ok, output)."""
    import shutil
    import subprocess
    import sys

    import os
    import tempfile

    exe = Path(sys.executable).with_name("rerun")
    cmd = [str(exe)] if exe.exists() else ([shutil.which("rerun")] if shutil.which("rerun") else [sys.executable, "-m", "rerun"])
    # keep the twin to itself: the rerun CLI's usage analytics (posthog, tel.rerun.io) are off on CI
    # (re_analytics: env CI set) and its analytics.json / session files go to a throw-away folder, not ~
    with tempfile.TemporaryDirectory(prefix="vt_rerun_") as tmp:
        env = {**os.environ, "CI": os.environ.get("CI", "1"), "XDG_CONFIG_HOME": tmp, "XDG_DATA_HOME": tmp}
        p = subprocess.run([*cmd, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=300, env=env)
    return p.returncode == 0, (p.stdout + p.stderr).strip()
