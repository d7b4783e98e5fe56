"""Streaming detectors of valve float and valve bounce (numpy only); the cam revolution's resonance
and Ω/ω checks are in :mod:`.resonance`, the protocol they all follow in :mod:`.detector`.

Each detector is fed contiguous *segments* of samples (uniform cam-angle spacing, increasing angle)
as column arrays and keeps whatever it needs from the previous segment (the last sample, an open
event, the running cam revolution), so that any split of a recording into blocks gives the same
events as the whole recording at once. Work inside a segment is vectorised; Python loops run only
over the few run boundaries / seatings / completed cam revolutions a segment contains.

Event boundaries are located between samples by linear interpolation of the criterion (contact
force against its threshold, kinematic lift against its ε, valve lift against the seat ε), so they
are accurate to a small fraction of the sample spacing for smooth signals and to within one
spacing when the signal is clipped (contact force held at 0 N while contact is open).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from .config import MonitorConfig
from .detector import DetectorSpec, DetectorStatus, Segment, fmt_value, held, register_detector
from .events import BounceEvent, Event, FloatEvent, speed_rpm
# the resonance / Ω names were defined here before .resonance: kept importable from this module
from .resonance import (ESTIMATE_MAX_POINTS_PER_REV, UNWEIGHTED_HARMONIC_MAX, CycleTracker,  # noqa: F401
                        checked_harmonic_max, delta_d, estimate_omega_spectrum, kinematic_acceleration,
                        resonance_orders, weighted_resonance_order)

#: scales that make the float criterion dimensionless (only its sign and zero crossing matter)
FORCE_SCALE = 1.0        # N
LIFT_SCALE = 1.0e-5      # m


def _cross(xa: float, qa: float, xb: float, qb: float) -> float:
    """Where the linear interpolant of q between (xa, qa) and (xb, qb) crosses 0 (xb when undefined)."""
    if not (math.isfinite(qa) and math.isfinite(qb)) or qa == qb:
        return xb
    f = qa / (qa - qb)
    f = min(max(f, 0.0), 1.0)
    return xa + f * (xb - xa)


# ---------------------------------------------------------------------------------------------- float
def float_criterion(seg: Segment, cfg: MonitorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Dimensionless float criterion q (>= 0: contact lost) and whether each sample used the force.

    Force form: q_F = (F_thr − F) / 1 N; bench (lift) form: q_L = (x_v − x_kin − Δ_thr) / 10 µm; both
    gated by the cam event: q = min(q_crit, (x_kin − ε_kin) / 10 µm) (or, without a kinematic lift,
    by the valve being off its seat). NaN where nothing can be said.
    """
    F = seg.force
    have_f = np.isfinite(F)
    q_force = (cfg.float_force_threshold - F) / FORCE_SCALE
    q_lift = (seg.lift - seg.kinematic - cfg.lift_deviation_threshold) / LIFT_SCALE
    if cfg.float_source == "force":
        use_f = have_f
        q = q_force
    elif cfg.float_source == "lift":
        use_f = np.zeros(len(F), dtype=bool)
        q = q_lift
    else:
        use_f = have_f
        q = np.where(have_f, q_force, q_lift)
    gate = np.where(np.isfinite(seg.kinematic), (seg.kinematic - cfg.kinematic_lift_eps) / LIFT_SCALE,
                    (seg.lift - cfg.seat_lift_eps) / LIFT_SCALE)
    with np.errstate(invalid="ignore"):
        q = np.minimum(q, gate)  # NaN propagates: unknown -> not float
    return q, use_f


class FloatDetector:
    """Valve float runs (q >= 0) joined across blocks; events of span >= ``float_min_span``.

    Level ERROR while a float is open and for ``event_hold`` after the last one ended."""

    event_types: ClassVar[tuple[type[Event], ...]] = (FloatEvent,)

    def __init__(self, cfg: MonitorConfig):
        self.cfg = cfg
        self.last_event: FloatEvent | None = None
        self._last_end = -math.inf            # latest end of a float event [s]
        self._force_channel = False           # the latest segment's block had a contact-force channel
        self.reset()

    def reset(self) -> None:
        self._prev: tuple[float, float, float] | None = None   # theta, time, q of the last sample
        self._open: dict | None = None

    @property
    def active(self) -> bool:
        return self._open is not None

    def feed(self, seg: Segment) -> list[FloatEvent]:
        n = len(seg)
        if n == 0:
            return []
        self._force_channel = "force" in seg.present
        q, use_f = float_criterion(seg, self.cfg)
        with np.errstate(invalid="ignore"):
            m = q >= 0.0
        was_in = self._open is not None
        mm = np.concatenate(([was_in], m)).astype(np.int8)
        dm = mm[1:] - mm[:-1]                     # np.diff's arithmetic, without its wrapper
        starts = list((dm == 1).nonzero()[0])
        ends = list((dm == -1).nonzero()[0])
        if was_in:
            starts.insert(0, 0)
        if len(ends) < len(starts):
            ends.append(n)
        out: list[FloatEvent] = []
        th, t = seg.theta, seg.time
        sep = seg.lift - seg.kinematic
        for s, e in zip(starts, ends):
            s, e = int(s), int(e)
            if self._open is None:
                pa: tuple[float, float, float] | None
                if s > 0:
                    pa = (th[s - 1], t[s - 1], q[s - 1])
                else:
                    pa = self._prev
                if pa is None:
                    th0, t0 = th[s], t[s]
                else:
                    th0 = _cross(pa[0], pa[2], th[s], q[s])
                    t0 = _cross(pa[1], pa[2], t[s], q[s])
                self._open = dict(th0=float(th0), t0=float(t0), fmin=math.inf, smax=-math.inf,
                                  wsum=0.0, n=0, nforce=0)
            o = self._open
            fs = seg.force[s:e][use_f[s:e]]
            if fs.size:
                o["fmin"] = min(o["fmin"], float(fs.min()))
                o["nforce"] += int(fs.size)
            ss = sep[s:e]
            ss = ss[np.isfinite(ss)]
            if ss.size:
                o["smax"] = max(o["smax"], float(ss.max()))
            ws = seg.omega[s:e]
            ws = ws[np.isfinite(ws)]
            o["wsum"] += float(ws.sum())
            o["n"] += e - s
            o["nw"] = o.get("nw", 0) + int(ws.size)
            if e < n:  # the run ends inside this segment: sample e is the first one out
                if e > 0:
                    pb = (th[e - 1], t[e - 1], q[e - 1])
                else:  # the last sample in the run was the previous segment's last one
                    pb = self._prev if self._prev is not None else (th[0], t[0], math.nan)
                th1 = _cross(pb[0], pb[2], th[e], q[e])
                t1 = _cross(pb[1], pb[2], t[e], q[e])
                ev = self._close(th1, t1)
                if ev is not None:
                    out.append(ev)
        self._prev = (float(th[-1]), float(t[-1]), float(q[-1]))
        return out

    def _close(self, th1: float, t1: float) -> FloatEvent | None:
        o, self._open = self._open, None
        if o is None or th1 - o["th0"] < self.cfg.float_min_span:
            return None
        w = o["wsum"] / o["nw"] if o.get("nw") else math.nan
        ev = FloatEvent(time_start_s=o["t0"], time_end_s=float(t1), cam_start_rad=o["th0"],
                        cam_end_rad=float(th1), speed_rpm=speed_rpm(w),
                        min_contact_force_n=o["fmin"] if o["nforce"] else math.nan,
                        max_separation_m=max(o["smax"], 0.0) if math.isfinite(o["smax"]) else math.nan,
                        source="force" if o["nforce"] else "lift", n_samples=int(o["n"]))
        self.last_event = ev
        self._last_end = max(self._last_end, ev.time_end_s)
        return ev

    def finish(self) -> list[FloatEvent]:
        """Close a float still open at the end of a recording (at its last sample)."""
        if self._open is None or self._prev is None:
            self._open = None
            return []
        ev = self._close(self._prev[0], self._prev[1])
        return [ev] if ev is not None else []

    # ------------------------------------------------------------------ verdict
    def level(self, t_last: float) -> str:
        return "ERROR" if self._open is not None or held(t_last, self._last_end, self.cfg.event_hold) else "OK"

    def status(self, t_last: float) -> DetectorStatus:
        cfg = self.cfg
        lf = self.last_event
        src = "contact force" if self._force_channel and cfg.float_source != "lift" else "lift deviation"
        values = {"last float": (f"cam {lf.cam_start_deg:.2f}-{lf.cam_end_deg:.2f} deg at {lf.speed_rpm:.0f} rpm"
                                 if lf is not None else "none"),
                  "float active": "yes" if self.active else "no",
                  "float criterion": src if cfg.float_source != "force" else "contact force"}
        if self.active:
            return DetectorStatus("ERROR", ["valve float in progress"], values)
        if lf is not None and held(t_last, self._last_end, cfg.event_hold):
            return DetectorStatus("ERROR", [f"valve float at cam {lf.cam_start_deg:.2f}-{lf.cam_end_deg:.2f} deg, "
                                            f"{lf.speed_rpm:.0f} rpm"], values)
        return DetectorStatus("OK", [], values)


# --------------------------------------------------------------------------------------------- bounce
class BounceDetector:
    """Seatings (with impact speed) and bounces: lift-offs from the seat while the cam is closed.

    Level ERROR for ``event_hold`` after the last bounce ended."""

    event_types: ClassVar[tuple[type[Event], ...]] = (BounceEvent,)

    def __init__(self, cfg: MonitorConfig):
        self.cfg = cfg
        self.n_seatings = 0
        self.last_seating_velocity = math.nan
        self.max_seating_velocity = math.nan
        self._last_end = -math.inf            # latest end of a bounce event [s]
        self.reset()

    def reset(self) -> None:
        self._prev: dict | None = None      # last sample: theta, time, velocity, lift, seated
        self._seat_v: float | None = None   # impact speed of the latest seating (since the cam closed)
        self._count = 0                     # bounces since the valve closed
        self._bounce: dict | None = None

    def seated_mask(self, seg: Segment) -> np.ndarray:
        s = seg.seated
        # (comparisons with NaN are False without a warning: no errstate, which cost more than the rest)
        if np.isfinite(s).all():          # the twin's blocks: every sample has the flag
            return s > 0.5
        by_lift = np.where(np.isfinite(seg.lift), seg.lift <= self.cfg.seat_lift_eps, True)
        return np.where(np.isfinite(s), s > 0.5, by_lift)

    def _lift_cross(self, a: dict, b: dict, key: str) -> float:
        eps = self.cfg.seat_lift_eps
        return _cross(a[key], a["lift"] - eps, b[key], b["lift"] - eps)

    def feed(self, seg: Segment) -> list[BounceEvent]:
        n = len(seg)
        if n == 0:
            return []
        S = self.seated_mask(seg)
        prev_s = self._prev["seated"] if self._prev is not None else bool(S[0])
        ss = np.concatenate(([prev_s], S)).astype(np.int8)
        flips = (ss[1:] != ss[:-1]).nonzero()[0]
        out: list[BounceEvent] = []

        def row(i: int) -> dict:
            if i < 0:
                return self._prev  # type: ignore[return-value]
            return dict(theta=float(seg.theta[i]), time=float(seg.time[i]), velocity=float(seg.velocity[i]),
                        lift=float(seg.lift[i]), seated=bool(S[i]), kin=float(seg.kinematic[i]))

        pts = [int(i) for i in flips]
        self._stretch(seg, S, 0, pts[0] if pts else n)
        for k, i in enumerate(pts):
            prv, cur = row(i - 1), row(i)
            if cur["seated"]:
                ev = self._on_seat(prv, cur)
                if ev is not None:
                    out.append(ev)
            else:
                self._on_liftoff(prv, cur)
            self._stretch(seg, S, i, pts[k + 1] if k + 1 < len(pts) else n)
        self._prev = row(n - 1)
        return out

    def _stretch(self, seg: Segment, S: np.ndarray, a: int, b: int) -> None:
        """Samples [a, b) share one seated state: grow an open bounce (height, speed)."""
        if a >= b or self._bounce is None or S[a]:
            return
        with np.errstate(invalid="ignore"):
            if np.any(seg.kinematic[a:b] > self.cfg.kinematic_lift_eps):
                # the cam opened before the valve came down: a late closing, not a bounce
                self._bounce = None
                self._count = 0
                self._seat_v = None
                return
        lf = seg.lift[a:b]
        lf = lf[np.isfinite(lf)]
        if lf.size:
            self._bounce["hmax"] = max(self._bounce["hmax"], float(lf.max()))
        w = seg.omega[a:b]
        w = w[np.isfinite(w)]
        self._bounce["wsum"] += float(w.sum())
        self._bounce["nw"] += int(w.size)

    def _impact_speed(self, prv: dict, cur: dict) -> float:
        """Downward speed at seating [m/s]: the larger of −v at the last unseated sample and −v
        interpolated where the lift crosses the seat ε (a compliant seat: v is continuous and the
        contact starts between the samples; a rigid one: v has dropped to 0 at the seated sample)."""
        v_prv = -prv["velocity"] if math.isfinite(prv["velocity"]) else math.nan
        eps = self.cfg.seat_lift_eps
        qa, qb = prv["lift"] - eps, cur["lift"] - eps
        v_x = math.nan
        if math.isfinite(qa) and math.isfinite(qb) and qa != qb and math.isfinite(cur["velocity"]):
            f = min(max(qa / (qa - qb), 0.0), 1.0)
            v_x = -(prv["velocity"] + f * (cur["velocity"] - prv["velocity"]))
        cands = [v for v in (v_prv, v_x) if math.isfinite(v)]
        return max(cands) if cands else math.nan

    def _on_seat(self, prv: dict, cur: dict) -> BounceEvent | None:
        v_imp = self._impact_speed(prv, cur)
        self.n_seatings += 1
        self.last_seating_velocity = v_imp
        if not (self.max_seating_velocity >= v_imp):
            self.max_seating_velocity = v_imp
        ev = None
        b = self._bounce
        if b is not None:
            self._bounce = None
            if b["hmax"] >= self.cfg.bounce_min_height:
                th1 = self._lift_cross(prv, cur, "theta")
                t1 = self._lift_cross(prv, cur, "time")
                w = b["wsum"] / b["nw"] if b["nw"] else math.nan
                ev = BounceEvent(time_start_s=b["t0"], time_end_s=t1, cam_start_rad=b["th0"], cam_end_rad=th1,
                                 speed_rpm=speed_rpm(w), seating_velocity_m_s=b["seat_v"],
                                 bounce_height_m=b["hmax"], reseat_velocity_m_s=v_imp, bounce_index=b["index"])
                self._count = b["index"]
                self._last_end = max(self._last_end, ev.time_end_s)
        self._seat_v = v_imp
        return ev

    def finish(self) -> list[BounceEvent]:
        """A bounce still in the air at the end of a recording is not reported (its height is unknown)."""
        return []

    def level(self, t_last: float) -> str:
        return "ERROR" if held(t_last, self._last_end, self.cfg.event_hold) else "OK"

    def status(self, t_last: float) -> DetectorStatus:
        values = {"last seating velocity [m/s]": fmt_value(self.last_seating_velocity, "{:.3f}"),
                  "max seating velocity [m/s]": fmt_value(self.max_seating_velocity, "{:.3f}")}
        if held(t_last, self._last_end, self.cfg.event_hold):
            return DetectorStatus("ERROR", ["valve bounce"], values)
        return DetectorStatus("OK", [], values)

    def _on_liftoff(self, prv: dict, cur: dict) -> None:
        closed = not (cur["kin"] > self.cfg.kinematic_lift_eps) and math.isfinite(cur["kin"])
        if closed and self._seat_v is not None:
            self._bounce = dict(th0=self._lift_cross(prv, cur, "theta"), t0=self._lift_cross(prv, cur, "time"),
                                hmax=-math.inf, wsum=0.0, nw=0, seat_v=self._seat_v, index=self._count + 1)
        else:  # a normal opening (or no seating seen yet)
            self._bounce = None
            self._count = 0
            self._seat_v = None


register_detector(DetectorSpec("float", FloatDetector, 10, "valve float: cam-follower contact lost"))
register_detector(DetectorSpec("bounce", BounceDetector, 20, "valve bounce: the valve lifts off its seat again"))
