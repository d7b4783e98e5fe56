"""From a bench file's time base to the twin's cam-angle grid.

1. **Angle against time.** Either an angle channel (crank or cam, wrapped at ``wrap_deg`` or already
   unwrapped): unwrapped by adding one period at every drop of more than half a period, the offset
   added, crank angle halved (4-stroke: cam = crank / 2). Or an encoder: the rising edges of the
   tooth pulse train (the crossing instant of ``threshold`` interpolated linearly between the two
   samples around it), each tooth interval counted as round(Δt / local median Δt) pitches (so a
   missing tooth, a wheel's gap, counts 2 or more pitches), the angle anchored at each reference
   (a rising edge of the once-per-revolution index pulse, or the first tooth after the wheel's gap)
   to ``reference_crank_deg`` + 360° per revolution; between the edges the angle is linear in time.
2. **Monotonic check.** The unwrapped cam angle must increase: samples that repeat or step back by
   at most ``jitter_deg`` (encoder quantisation / timing jitter) are dropped; a larger step back
   ends the usable part there (:func:`monotonic_part`), an error when less than one cam revolution
   is left before it.
3. **Grid.** Cam angles θ_k = k·Δθ inside the measured range; the instant t_k at which the
   unwrapped angle crosses θ_k is interpolated linearly in (θ, t); every channel is interpolated
   linearly in time at the t_k (its own time base: channels of other rates are fine). No low-pass
   filter is applied: a channel with content above the grid's rate (ω/Δθ) is point-sampled, so
   choose Δθ no coarser than what the channel resolves. A grid point falling in a hole of a channel
   (NaN values, or a step of its time base over 3 median steps) is NaN.
4. **Speed.** A mapped speed channel is interpolated like any channel (crank speed halved);
   without one, ω_k = (θ_{k+m} − θ_{k−m}) / (t_{k+m} − t_{k−m}) over ``speed_window_cam_deg`` = 2m·Δθ.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import BenchDataError

TWO_PI = 2.0 * math.pi


def unwrap(phi: np.ndarray, period: float) -> np.ndarray:
    """Add ``period`` at every drop of more than period/2 (a counter wrapping from ~period to ~0)."""
    if period <= 0 or phi.size < 2:
        return phi
    d = np.diff(phi)
    k = np.concatenate([[0], np.cumsum(d < -0.5 * period)])
    return phi + period * k


def monotonic_part(t: np.ndarray, theta: np.ndarray, jitter: float, channel: str):
    """(t, θ, warning or None): the samples of strictly increasing θ up to the first step back larger
    than ``jitter`` [rad]; smaller steps back and repeats are dropped. BenchDataError naming
    ``channel`` when what is left spans less than one cam revolution."""
    ok = np.isfinite(t) & np.isfinite(theta)
    t, theta = t[ok], theta[ok]
    if theta.size < 2:
        raise BenchDataError(f"angle channel {channel!r}: fewer than 2 finite samples", channel=channel)
    # running maximum: a sample below it by more than jitter is a real reversal
    run = np.maximum.accumulate(theta)
    back = np.flatnonzero(run - theta > jitter)
    warn = None
    if back.size:
        i = int(back[0])
        warn = (f"angle channel {channel!r} goes back by {math.degrees(run[i] - theta[i]):.3g} cam deg at "
                f"t = {t[i]:.6g} s (cam angle {math.degrees(theta[i]):.1f} deg): imported up to there")
        if run[i] - theta[0] < TWO_PI:
            raise BenchDataError(f"angle channel {channel!r} is not monotonic: it goes back by "
                                 f"{math.degrees(run[i] - theta[i]):.3g} cam deg at t = {t[i]:.6g} s, less than one "
                                 "cam revolution after the start", "check the angle channel (wrap_deg, shaft, a "
                                 "reversed encoder) or cut the file to a run in one direction", channel=channel)
        t, theta = t[:i], theta[:i]
    keep = np.concatenate([[True], theta[1:] > np.maximum.accumulate(theta)[:-1]])
    return t[keep], theta[keep], warn


def rising_edges(t: np.ndarray, v: np.ndarray, threshold: float | None) -> tuple[np.ndarray, float]:
    """Instants [s] at which ``v`` rises through ``threshold`` (default: half-way between its 1st and
    99th percentile), linearly interpolated between the samples around each crossing."""
    ok = np.isfinite(v) & np.isfinite(t)
    t, v = t[ok], v[ok]
    if threshold is None:
        lo, hi = np.percentile(v, [1, 99]) if v.size else (0.0, 0.0)
        threshold = 0.5 * (lo + hi)
    above = v >= threshold
    i = np.flatnonzero(~above[:-1] & above[1:])
    dv = v[i + 1] - v[i]
    frac = np.where(dv != 0, (threshold - v[i]) / np.where(dv != 0, dv, 1.0), 0.0)
    return t[i] + frac * (t[i + 1] - t[i]), float(threshold)


def _local_median(x: np.ndarray, half: int = 4) -> np.ndarray:
    """Median of x over a window of 2·half+1 (edges: the window shrinks)."""
    n = x.size
    if n == 0:
        return x
    from numpy.lib.stride_tricks import sliding_window_view

    pad = np.concatenate([np.full(half, np.nan), x, np.full(half, np.nan)])
    return np.nanmedian(sliding_window_view(pad, 2 * half + 1), axis=1)[:n]


def encoder_angle(te: np.ndarray, teeth: int, ref_times: np.ndarray | None, missing: int,
                  reference_crank_deg: float, teeth_channel: str, index_channel: str | None):
    """Crank angle [rad] at the tooth edges ``te`` (see module docstring). Returns (t, crank angle, warnings)."""
    warns: list[str] = []
    if te.size < 3:
        raise BenchDataError(f"encoder channel {teeth_channel!r}: {te.size} rising edges, too few for an angle",
                             "check the channel and angle.encoder.threshold", channel=teeth_channel)
    dt = np.diff(te)
    med = _local_median(dt)
    # pitches per interval; the median of a window holding the gap is still a tooth interval
    n = np.maximum(1, np.rint(dt / med)).astype(np.int64)
    P = np.concatenate([[0], np.cumsum(n)]).astype(np.float64)
    pitch = TWO_PI / teeth
    if ref_times is None:
        gap = np.flatnonzero(n >= missing + 1)
        if gap.size == 0:
            raise BenchDataError(f"encoder channel {teeth_channel!r}: no gap of {missing} missing teeth found",
                                 "check angle.encoder.missing_teeth or name the index_channel", channel=teeth_channel)
        pref = P[gap + 1]
    else:
        if ref_times.size == 0:
            raise BenchDataError(f"index channel {index_channel!r}: no rising edge (no once-per-revolution pulse)",
                                 "check the channel and angle.encoder.threshold", channel=index_channel)
        inside = (ref_times >= te[0]) & (ref_times <= te[-1])
        ref_times = ref_times[inside]
        if ref_times.size == 0:
            raise BenchDataError(f"index channel {index_channel!r}: no pulse within the tooth pulses' time span",
                                 channel=index_channel)
        pref = np.interp(ref_times, te, P)
    glitches = int(((n > 1) & (n != missing + 1)).sum()) if missing else int((n > 1).sum())
    per_rev = np.diff(pref)
    off = np.flatnonzero(np.abs(per_rev - teeth) > 0.5)
    if off.size:
        warns.append(f"encoder: {off.size} revolution(s) with a tooth count other than {teeth} between references "
                     f"(first: {per_rev[off[0]]:.0f} after t = {np.interp(pref[off[0]], P, te):.6g} s): the angle is "
                     "re-anchored at every reference")
    if glitches > 0:
        warns.append(f"encoder: {glitches} missing tooth pulse(s) outside the wheel's gap bridged "
                     f"({teeth_channel!r})")
    # anchor each edge at the last reference at or before it (edges before the first: at the first)
    k = np.clip(np.searchsorted(pref, P, side="right") - 1, 0, pref.size - 1)
    ang = math.radians(reference_crank_deg) + TWO_PI * k + (P - pref[k]) * pitch
    return te, ang, warns


def grid(t: np.ndarray, theta: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Cam angles θ_k = k·spacing inside [θ_0, θ_end] and the instants t_k at which θ(t) crosses them."""
    k0 = int(math.ceil(theta[0] / spacing - 1e-9))
    k1 = int(math.floor(theta[-1] / spacing + 1e-9))
    if k1 - k0 < 1:
        raise BenchDataError("the measured angle spans less than one grid step")
    th = np.arange(k0, k1 + 1) * spacing
    return th, np.interp(th, theta, t)


def at_times(tk: np.ndarray, t: np.ndarray, v: np.ndarray, hole_steps: float = 3.0) -> np.ndarray:
    """Channel (t, v) linearly interpolated at the instants ``tk``; NaN outside its time span or in a
    hole (NaN values, a time step over ``hole_steps`` median steps)."""
    ok = np.isfinite(t) & np.isfinite(v)
    t, v = t[ok], v[ok]
    out = np.full(tk.shape, np.nan)
    if t.size < 2:
        return out
    if np.any(np.diff(t) <= 0):
        o = np.argsort(t, kind="stable")
        t, v = t[o], v[o]
        keep = np.concatenate([[True], np.diff(t) > 0])
        t, v = t[keep], v[keep]
    d = np.diff(t)
    med = float(np.median(d))
    inside = (tk >= t[0]) & (tk <= t[-1])
    out[inside] = np.interp(tk[inside], t, v)
    j = np.clip(np.searchsorted(t, tk, side="right"), 1, t.size - 1)
    hole = d[j - 1] > hole_steps * med
    out[hole & inside] = np.nan
    return out


def speed_from_angle(th: np.ndarray, tk: np.ndarray, m: int) -> np.ndarray:
    """ω_k [rad/s] = Δθ/Δt over ±m grid steps (one-sided at the ends)."""
    n = th.size
    m = max(1, min(int(m), (n - 1) // 2 if n > 2 else 1))
    i0 = np.clip(np.arange(n) - m, 0, n - 1)
    i1 = np.clip(np.arange(n) + m, 0, n - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (th[i1] - th[i0]) / (tk[i1] - tk[i0])
