"""Streaming detectors of valve float, valve bounce and spring resonance (numpy only).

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
from dataclasses import dataclass

import numpy as np

from .config import MonitorConfig
from .events import BounceEvent, FloatEvent, OmegaRatioEvent, ResonanceEvent, TWO_PI, speed_rpm

#: scales that make the float criterion dimensionless (only its sign and zero crossing matter)
FORCE_SCALE = 1.0        # N
LIFT_SCALE = 1.0e-5      # m


@dataclass
class Segment:
    """Column arrays of one contiguous stretch of samples (NaN where a channel is absent)."""

    time: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    lift: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    kinematic: np.ndarray
    force: np.ndarray
    seated: np.ndarray

    def __len__(self) -> int:
        return len(self.theta)

    def slice(self, a: int, b: int) -> "Segment":
        return Segment(*(getattr(self, f)[a:b] for f in self.__dataclass_fields__))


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
    """Valve float runs (q >= 0) joined across blocks; events of span >= ``float_min_span``."""

    def __init__(self, cfg: MonitorConfig):
        self.cfg = cfg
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
        q, use_f = float_criterion(seg, self.cfg)
        with np.errstate(invalid="ignore"):
            m = q >= 0.0
        was_in = self._open is not None
        dm = np.diff(np.concatenate(([was_in], m)).astype(np.int8))
        starts = list(np.flatnonzero(dm == 1))
        ends = list(np.flatnonzero(dm == -1))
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
        return FloatEvent(time_start_s=o["t0"], time_end_s=float(t1), cam_start_rad=o["th0"],
                          cam_end_rad=float(th1), speed_rpm=speed_rpm(w),
                          min_contact_force_n=o["fmin"] if o["nforce"] else math.nan,
                          max_separation_m=max(o["smax"], 0.0) if math.isfinite(o["smax"]) else math.nan,
                          source="force" if o["nforce"] else "lift", n_samples=int(o["n"]))

    def finish(self) -> list[FloatEvent]:
        """Close a float still open at the end of a recording (at its last sample)."""
        if self._open is None or self._prev is None:
            self._open = None
            return []
        ev = self._close(self._prev[0], self._prev[1])
        return [ev] if ev is not None else []


# --------------------------------------------------------------------------------------------- bounce
class BounceDetector:
    """Seatings (with impact speed) and bounces: lift-offs from the seat while the cam is closed."""

    def __init__(self, cfg: MonitorConfig):
        self.cfg = cfg
        self.n_seatings = 0
        self.last_seating_velocity = math.nan
        self.max_seating_velocity = math.nan
        self.reset()

    def reset(self) -> None:
        self._prev: dict | None = None      # last sample: theta, time, velocity, lift, seated
        self._seat_v: float | None = None   # impact speed of the latest seating (since the cam closed)
        self._count = 0                     # bounces since the valve closed
        self._bounce: dict | None = None

    def seated_mask(self, seg: Segment) -> np.ndarray:
        s = seg.seated
        with np.errstate(invalid="ignore"):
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
        flips = np.flatnonzero(np.diff(np.concatenate(([prev_s], S)).astype(np.int8)) != 0)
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
        self._seat_v = v_imp
        return ev

    def _on_liftoff(self, prv: dict, cur: dict) -> None:
        closed = not (cur["kin"] > self.cfg.kinematic_lift_eps) and math.isfinite(cur["kin"])
        if closed and self._seat_v is not None:
            self._bounce = dict(th0=self._lift_cross(prv, cur, "theta"), t0=self._lift_cross(prv, cur, "time"),
                                hmax=-math.inf, wsum=0.0, nw=0, seat_v=self._seat_v, index=self._count + 1)
        else:  # a normal opening (or no seating seen yet)
            self._bounce = None
            self._count = 0
            self._seat_v = None


# ----------------------------------------------------------------------------- resonance and Ω/ω
def resonance_orders(omega_cam: float, omega_target: float, harmonic_max: int) -> tuple[int, float]:
    """Nearest cam harmonic order k (1..harmonic_max) to Ω_target / ω and its detuning k ω / Ω_target − 1.

    Returns (0, nan) when ω or the target is not positive or the nearest order is above harmonic_max.
    """
    if not (omega_cam > 0 and omega_target > 0):
        return 0, math.nan
    k = int(round(omega_target / omega_cam))
    k = max(k, 1)
    if k > harmonic_max:
        return 0, math.nan
    return k, k * omega_cam / omega_target - 1.0


#: highest cam order checked when the cam spectrum is unknown (resonances unweighted): with the 3 %
#: band the bands of neighbouring orders k, k+1 leave less than a quarter of the speed range between
#: them clear above order 12 and overlap from order 17 (1/(2·band)), so an unweighted check of the
#: high orders would WARN at nearly every speed. Weighed by the spectrum, ``harmonic_max`` applies.
UNWEIGHTED_HARMONIC_MAX = 12


def checked_harmonic_max(harmonic_max: int, relative: np.ndarray | None) -> int:
    """Highest order the resonance check looks at: ``harmonic_max``, capped at
    :data:`UNWEIGHTED_HARMONIC_MAX` while the cam spectrum (``relative``) is unknown."""
    return int(harmonic_max) if relative is not None else min(int(harmonic_max), UNWEIGHTED_HARMONIC_MAX)


def weighted_resonance_order(omega_cam: float, omega_target: float, harmonic_max: int, band: float,
                             relative: np.ndarray | None = None, min_fraction: float = 0.0) -> tuple[int, float]:
    """The cam order k (1..harmonic_max) with |k ω / Ω_target − 1| <= ``band`` whose relative cam
    acceleration amplitude ``relative[k-1]`` (A_k / A_max, :mod:`.harmonics`) is >= ``min_fraction``;
    of several such orders (bands overlap above k ≈ 1/(2·band)) the one nearest in frequency.
    ``relative`` None (spectrum unknown): every order counts (the unweighted :func:`resonance_orders`).
    Orders beyond ``len(relative)`` count as unknown, i.e. are flagged. Returns (0, nan) for none.
    """
    if relative is None or min_fraction <= 0.0:
        k, det = resonance_orders(omega_cam, omega_target, harmonic_max)
        return (k, det) if k and abs(det) <= band else (0, math.nan)
    if not (omega_cam > 0 and omega_target > 0):
        return 0, math.nan
    r = omega_target / omega_cam
    best = (0, math.nan)
    for k in range(max(1, int(math.floor(r * (1.0 - band)))), min(harmonic_max, int(math.ceil(r * (1.0 + band)))) + 1):
        det = k / r - 1.0
        if abs(det) > band:
            continue
        if k <= len(relative) and not (relative[k - 1] >= min_fraction):
            continue
        if best[0] == 0 or abs(det) < abs(best[1]):
            best = (k, det)
    return best


def delta_d(omega_cam: float, omega_n: float) -> float:
    """Dynamic factor δ_d = (ω / Ω)² (paper eq. 9, with the ratio the right way up) [-]."""
    if not (omega_n > 0):
        return math.nan
    return (omega_cam / omega_n) ** 2


def kinematic_acceleration(theta: np.ndarray, omega: np.ndarray, kin: np.ndarray) -> np.ndarray:
    """Time acceleration of the kinematic lift, a = ω² x'' + ω̇ x' with ω̇ = ω dω/dθ [m/s²].

    x' and x'' are central differences of the kinematic lift over cam angle (2nd order).
    """
    x1 = np.gradient(kin, theta)
    x2 = np.gradient(x1, theta)
    wdot = omega * np.gradient(omega, theta)
    return omega ** 2 * x2 + wdot * x1


def estimate_omega_spectrum(theta: np.ndarray, omega: np.ndarray, acceleration: np.ndarray,
                            kinematic: np.ndarray, min_order: float = 3.0,
                            min_prominence: float = 5.0) -> tuple[float, float] | None:
    """Valvetrain eigenfrequency Ω [rad/s] from the residual acceleration spectrum of measured data.

    The residual r = a_measured − a_kinematic (cam-imposed acceleration, see
    :func:`kinematic_acceleration`) holds the free vibration of the train at its eigenfrequency
    (excited at every cam event) and the amplified cam harmonics near it. Samples are uniform in cam
    angle, so the FFT over them is an *order* spectrum (cycles per cam revolution); its peak above
    ``min_order`` (Hann window, parabolic interpolation of the log magnitude) is Ω/ω, and
    Ω = order × mean ω. At steady speed the response is periodic and the spectrum has lines at
    whole orders only; the peak is then interpolated over the envelope of the harmonics k−1, k, k+1
    (a resolution finer than one order, but only as good as that envelope is a resonance peak). Returns (Ω, order), or None when the peak is less than ``min_prominence``
    times the median magnitude of the searched band (no clear resonance in the data).
    """
    ok = np.isfinite(theta) & np.isfinite(omega) & np.isfinite(acceleration) & np.isfinite(kinematic)
    if ok.sum() < 64 or not ok.all():
        return None
    r = acceleration - kinematic_acceleration(theta, omega, kinematic)
    r = r - r.mean()
    n = len(r)
    dth = (theta[-1] - theta[0]) / (n - 1)
    if not dth > 0:
        return None
    spec = np.abs(np.fft.rfft(r * np.hanning(n)))
    orders = np.fft.rfftfreq(n, d=dth / TWO_PI)
    band = (orders >= min_order) & (orders <= 0.8 * orders[-1])
    idx = np.flatnonzero(band)
    if idx.size < 5:
        return None
    i = int(idx[np.argmax(spec[idx])])
    med = float(np.median(spec[idx]))
    if not spec[i] > min_prominence * med:
        return None
    order = float(orders[i])
    df = float(orders[1] - orders[0])          # = 1 / (window length in revolutions)
    per = int(round(1.0 / df))                 # bins per cam order
    k = int(round(order))
    if per >= 2 and abs(order - k) <= 1.01 * df and k - 1 >= 1 and (k + 1) * per < len(spec):
        # periodic (steady-speed) data: the spectrum is a line spectrum at whole orders and the
        # resonance shows as the envelope of the harmonics around Ω: interpolate over k-1, k, k+1
        h = [spec[int(round(j * per))] for j in (k - 1, k, k + 1)]
        if min(h) > 0 and h[1] >= max(h[0], h[2]):
            ym, y0, yp = np.log(h[0]), np.log(h[1]), np.log(h[2])
            den = ym - 2 * y0 + yp
            order = float(k) + (0.5 * (ym - yp) / den if den < 0 else 0.0)
            return order * float(np.mean(omega)), order
    if 0 < i < len(spec) - 1 and spec[i - 1] > 0 and spec[i + 1] > 0:
        ym, y0, yp = np.log(spec[i - 1]), np.log(spec[i]), np.log(spec[i + 1])
        den = ym - 2 * y0 + yp
        if den < 0:
            order += 0.5 * (ym - yp) / den * df
    return order * float(np.mean(omega)), order


#: above this many samples per cam revolution (spacing finer than 0.0625°) the Ω estimator's data are
#: averaged over whole groups of samples down to between half of it and it (see CycleTracker._buffer)
ESTIMATE_MAX_POINTS_PER_REV = 5760


class CycleTracker:
    """Per cam revolution: mean ω, Ω/ω, δ_d, resonance bands (with hysteresis) and the Ω estimate."""

    TARGETS = ("eigenfrequency", "surge")

    def __init__(self, cfg: MonitorConfig):
        self.cfg = cfg
        self.omega_n: float = math.nan      # Ω in use [rad/s]
        self.surge_rad_s: float = math.nan  # 2π f_surge [rad/s]
        self.omega_estimate: float = math.nan
        self.estimate_order: float = math.nan
        self.run_estimator = True
        #: cam-order amplitudes A_k [m/rad²] (k = 1..), None when unknown (orders unweighted)
        self.cam_orders: np.ndarray | None = None
        self.cam_relative: np.ndarray | None = None
        #: returns the Ω in use [rad/s]; called once per completed revolution (after the estimate)
        self.omega_provider = lambda: self.omega_n
        self.last: dict = {}
        self.n_cycles = 0
        self.reset()

    def reset(self) -> None:
        self._cyc: dict | None = None
        self.active: dict[str, int] = {t: 0 for t in self.TARGETS}
        self.low_ratio = False
        self._buf: list[tuple[np.ndarray, ...]] = []
        self._buf_cycles = 0
        self._dec_q = 0                      # decimation factor of the estimator's data (0: not known yet)
        self._dec_dth = math.nan             # input spacing the factor was chosen for [rad]
        self._carry: tuple[np.ndarray, ...] | None = None   # < q input samples not yet averaged

    def feed(self, seg: Segment) -> list:
        n = len(seg)
        if n == 0:
            return []
        out: list = []
        c = np.floor(seg.theta / TWO_PI).astype(np.int64)
        cuts = np.flatnonzero(np.diff(c)) + 1
        bounds = [0, *[int(i) for i in cuts], n]
        for a, b in zip(bounds[:-1], bounds[1:]):
            ci = int(c[a])
            if self._cyc is not None and self._cyc["index"] != ci:
                out.extend(self._complete())
            if self._cyc is None:
                self._cyc = dict(index=ci, th0=float(seg.theta[a]), t0=float(seg.time[a]), wsum=0.0, nw=0)
            w = seg.omega[a:b]
            w = w[np.isfinite(w)]
            self._cyc["wsum"] += float(w.sum())
            self._cyc["nw"] += int(w.size)
            self._cyc["th1"] = float(seg.theta[b - 1])
            self._cyc["t1"] = float(seg.time[b - 1])
            if self.run_estimator:
                self._buffer((seg.theta[a:b], seg.omega[a:b], seg.acceleration[a:b], seg.kinematic[a:b]))
        return out

    def _buffer(self, cols: tuple[np.ndarray, ...]) -> None:
        """Keep the estimator's data, averaged over groups of q samples when the spacing is fine.

        The spectrum needs orders up to a few hundred; above ``ESTIMATE_MAX_POINTS_PER_REV`` samples
        per revolution the data are decimated by a whole factor q (mean of q consecutive samples,
        a boxcar whose gain at order k is sinc(k q Δθ / 2π): ≥ 0.98 up to order 300) so that the
        estimate costs the same at 0.001° as at 0.0625° and never stalls the stream. Spacings of
        0.0625° and coarser (≤ 5760 samples per revolution) are kept sample by sample.
        """
        th = cols[0]
        if len(th) >= 2:
            dth = float(th[1] - th[0])
            # a new spacing (not the jitter of measured angles: 1 %) may need another factor; the
            # window starts afresh only when the factor changes
            if dth > 0 and not (abs(dth - self._dec_dth) <= 0.01 * dth):
                self._dec_dth = dth
                per_rev = TWO_PI / dth
                q = 1 if per_rev <= ESTIMATE_MAX_POINTS_PER_REV else int(per_rev // (ESTIMATE_MAX_POINTS_PER_REV / 2))
                if q != self._dec_q:
                    self._buf, self._buf_cycles, self._carry = [], 0, None
                    self._dec_q = q
        q = self._dec_q or 1
        if q == 1:
            self._buf.append(cols)
            return
        if self._carry is not None:
            cols = tuple(np.concatenate((c0, c1)) for c0, c1 in zip(self._carry, cols))
        m = (len(cols[0]) // q) * q
        self._carry = tuple(c[m:] for c in cols) if m < len(cols[0]) else None
        if m:
            self._buf.append(tuple(c[:m].reshape(-1, q).mean(axis=1) for c in cols))

    def _complete(self) -> list:
        cyc, self._cyc = self._cyc, None
        if cyc is None or cyc["nw"] == 0:
            return []
        self.n_cycles += 1
        w = cyc["wsum"] / cyc["nw"]
        out: list = []
        cfg = self.cfg
        if self.run_estimator:
            self._buf_cycles += 1
            if self._buf_cycles >= cfg.estimate_window_cycles:
                cols = [np.concatenate([p[k] for p in self._buf]) for k in range(4)]
                self._buf, self._buf_cycles = [], 0
                est = estimate_omega_spectrum(*cols, min_order=cfg.estimate_min_order)
                if est is not None:
                    self.omega_estimate, self.estimate_order = est
        else:
            self._buf, self._buf_cycles, self._carry = [], 0, None
        Om = self.omega_n = self.omega_provider()
        ratio = Om / w if (Om > 0 and w > 0) else math.nan
        dd = delta_d(w, Om)
        self.last = dict(omega=w, omega_ratio=ratio, delta_d=dd, cycle=cyc["index"], time=cyc["t1"])
        common = dict(time_start_s=cyc["t0"], time_end_s=cyc["t1"], cam_start_rad=cyc["th0"],
                      cam_end_rad=cyc["th1"], speed_rpm=speed_rpm(w))
        for target, Wt in (("eigenfrequency", Om), ("surge", self.surge_rad_s)):
            k_act = self.active[target]
            if k_act:
                det = k_act * w / Wt - 1.0 if Wt > 0 else math.inf
                if abs(det) <= cfg.resonance_band * (1.0 + cfg.resonance_hysteresis):
                    continue
                self.active[target] = 0
            k, det = weighted_resonance_order(w, Wt, checked_harmonic_max(cfg.harmonic_max, self.cam_relative),
                                              cfg.resonance_band, self.cam_relative, cfg.harmonic_min_fraction)
            if k:
                self.active[target] = k
                amp = rel = math.nan
                if self.cam_orders is not None and k <= len(self.cam_orders):
                    amp, rel = float(self.cam_orders[k - 1]), float(self.cam_relative[k - 1])
                out.append(ResonanceEvent(**common, order=k, target=target, target_hz=Wt / TWO_PI,
                                          excitation_hz=k * w / TWO_PI, detuning=det,
                                          omega_ratio=ratio, delta_d=dd, amplitude_m_rad2=amp,
                                          relative_amplitude=rel))
        if math.isfinite(ratio):
            if self.low_ratio:
                if ratio >= cfg.omega_ratio_min * 1.01:
                    self.low_ratio = False
            elif ratio < cfg.omega_ratio_min:
                self.low_ratio = True
                out.append(OmegaRatioEvent(**common, omega_ratio=ratio, threshold=cfg.omega_ratio_min,
                                           delta_d=dd, omega_n_rad_s=Om))
        else:
            self.low_ratio = False
        return out
