"""The cam revolution's checks (numpy only): spring resonance (a cam harmonic k·ω near the valvetrain
eigenfrequency Ω or the spring surge), Ω/ω, δ_d and the estimate of Ω from measured data.

:class:`CycleTracker` is the monitor's detector of them (the protocol: :mod:`.detector`); it is also
the monitor's speed reference, the mean cam speed ω of the last completed revolution.
"""

from __future__ import annotations

import functools
import math
from typing import ClassVar

import numpy as np

from .config import MonitorConfig
from .detector import DetectorSpec, DetectorStatus, Segment, register_detector
from .events import Event, OmegaRatioEvent, ResonanceEvent, TWO_PI, speed_rpm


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

    x' and x'' are central differences of the kinematic lift over cam angle (2nd order). Samples at a
    uniform spacing (within 1e-9 of it, as the twin's k·Δθ) are differenced with that spacing: the same
    formula, 12× cheaper than numpy's non-uniform one (28 800 points: 45 against 530 µs a gradient).
    """
    spacing: np.ndarray | float = theta
    if len(theta) >= 3:
        d = np.diff(theta)
        h = (float(theta[-1]) - float(theta[0])) / (len(theta) - 1)
        if h > 0 and float(np.abs(d - h).max()) <= 1e-9 * h:
            spacing = h
    x1 = np.gradient(kin, spacing)
    x2 = np.gradient(x1, spacing)
    wdot = omega * np.gradient(omega, spacing)
    return omega ** 2 * x2 + wdot * x1


@functools.lru_cache(maxsize=8)
def _hann(n: int) -> np.ndarray:
    """np.hanning(n), kept (the estimator's window length repeats every call; ~0.4 ms to compute)."""
    w = np.hanning(n)
    w.setflags(write=False)
    return w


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
    spec = np.abs(np.fft.rfft(r * _hann(n)))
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
    """Per cam revolution: mean ω, Ω/ω, δ_d, resonance bands (with hysteresis) and the Ω estimate.

    Level WARN while a resonance band is active. Ω (``omega_n``, ``omega_provider``), the surge and the
    cam spectrum are set by the monitor, which also judges Ω/ω (its source of Ω is the monitor's)."""

    TARGETS = ("eigenfrequency", "surge")
    event_types: ClassVar[tuple[type[Event], ...]] = (ResonanceEvent, OmegaRatioEvent)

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
        #: revolutions the estimator's first window (after a reset) is longer by: monitor_node's camshaft
        #: head staggers its lobes' windows (:meth:`set_estimate_phase`) so their spectra fall into different blocks
        self.estimate_phase = 0
        self.reset()

    def reset(self) -> None:
        self._cyc: dict | None = None
        self.active: dict[str, int] = {t: 0 for t in self.TARGETS}
        self.low_ratio = False
        self._buf: list[tuple[np.ndarray, ...]] = []
        self._buf_cycles = -self.estimate_phase
        self._dec_q = 0                      # decimation factor of the estimator's data (0: not known yet)
        self._dec_dth = math.nan             # input spacing the factor was chosen for [rad]
        self._carry: tuple[np.ndarray, ...] | None = None   # < q input samples not yet averaged

    def set_estimate_phase(self, cycles: int) -> None:
        """Shift the Ω estimator's windows by ``cycles`` revolutions (≥ 0): the window under way ends that
        many revolutions later than it would have (at once, and after every reset); each estimate is still
        over ``estimate_window_cycles`` revolutions of its own except the first (longer by the shift)."""
        c = max(0, int(cycles))
        self._buf_cycles -= c - self.estimate_phase
        self.estimate_phase = c

    def feed(self, seg: Segment) -> list:
        n = len(seg)
        if n == 0:
            return []
        out: list = []
        c = np.floor(seg.theta / TWO_PI).astype(np.int64)
        cuts = (c[1:] != c[:-1]).nonzero()[0] + 1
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
                    self._buf, self._buf_cycles, self._carry = [], -self.estimate_phase, None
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
                est = estimate_omega_spectrum(cols[0], cols[1], cols[2], cols[3], min_order=cfg.estimate_min_order)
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
                orders, relative = self.cam_orders, self.cam_relative
                if orders is not None and relative is not None and k <= len(orders):
                    amp, rel = float(orders[k - 1]), float(relative[k - 1])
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

    def finish(self) -> list:
        """An incomplete last revolution is not judged."""
        return []

    def level(self, t_last: float) -> str:
        return "WARN" if any(self.active.values()) else "OK"

    def status(self, t_last: float) -> DetectorStatus:
        cfg = self.cfg
        rel = self.cam_relative
        kmax = checked_harmonic_max(cfg.harmonic_max, rel)
        values = {"resonance orders checked": (
            f"1-{kmax}, weighed: >= {cfg.harmonic_min_fraction * 100:g} % of the strongest cam order"
            if rel is not None and cfg.harmonic_min_fraction > 0 else
            f"1-{kmax}, every order" if rel is not None else
            f"1-{kmax}, unweighted (cam spectrum unknown; harmonic_max {cfg.harmonic_max})")}
        act = [(t, k) for t, k in self.active.items() if k]
        values["resonance"] = ", ".join(f"order {k} x omega ~ {t}" for t, k in act) if act else "none"
        reasons = [f"spring resonance: order {k} x omega within {cfg.resonance_band * 100:g}% of the {t}"
                   for t, k in act]
        return DetectorStatus("WARN" if act else "OK", reasons, values)


register_detector(DetectorSpec("cycles", CycleTracker, 30, "per cam revolution: spring resonance and Ω/ω"))
