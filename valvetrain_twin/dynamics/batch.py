"""Batch simulation (one or many cycles, one or many speeds), per-speed results and speed sweeps.

``simulate`` runs a valvetrain at a constant engine speed until the cam cycle is periodic (settled)
and returns the samples of the last ``cycles`` cam revolutions with a summary; ``sweep`` does it
for a range of speeds (in parallel over processes) and adds the dynamic separation speed and the
harmonic-order table (cam acceleration orders against Ω and the spring surge).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..contract import CHANNEL_INDEX as C
from ..contract import CHANNELS
from ..errors import InputError, SimulationError
from ..units import engine_rpm_to_cam_rad_s
from .derived import derived_quantities
from .stepper import Stepper

TWO_PI = 2.0 * math.pi


@dataclass
class SimResult:
    """Result of :func:`simulate` at one speed. ``samples`` columns are contract.CHANNELS (SI)."""
    rpm: float
    model: str
    spacing_deg: float
    samples: np.ndarray
    cycles_run: int
    settled: bool
    settle_change_m: float
    derived: dict = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        return self.samples[:, C[name]]

    def summary(self) -> dict:
        """Per-speed results over the returned cycles (SI, angles in crank degrees at the edge)."""
        return summarize(self.samples, self.derived, rpm=self.rpm, model=self.model, settled=self.settled,
                         cycles_run=self.cycles_run)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [i0, i1] of consecutive True values."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0] - 1
    return list(zip(starts.tolist(), ends.tolist()))


#: lowest lift-off after the closing seating counted as a bounce [m]: the monitor's default
#: ``bounce_min_height_mm`` (0.005 mm, :class:`valvetrain_twin.monitor.MonitorConfig`; a test keeps
#: the two equal). Lower rebounds are the seat's micro-rebound of a compliant train (<= 3.5 µm in the
#: shipped 1dof) and are reported as ``max_rebound_height_m`` only.
BOUNCE_MIN_HEIGHT_M = 5.0e-6
#: valve lift up to which the valve counts as on its seat for the open-event metrics [m]: the
#: monitor's default ``seat_lift_eps_mm`` (0.005 mm). The samples (0.5° apart) can miss the closing
#: seating and show its sub-µm rebound as the valve still off its seat.
SEAT_LIFT_EPS_M = 5.0e-6


def open_events(kin: np.ndarray, seated: np.ndarray, lift: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Where the cam holds the valve open: (valve-open samples, event spans, closing indices).

    Per cam lobe (a run of kinematic lift > 0): the samples with the valve off its seat (``seated``
    0 and lift > :data:`SEAT_LIFT_EPS_M`) from the lobe's start up to the closing: the first sample
    after the kinematic peak with the valve on its seat (seated, or lift <= SEAT_LIFT_EPS_M). The
    compliant train seats the valve a little before the kinematic lift reaches 0 and hands its load
    to the seat; lift-offs after that landing are seat rebounds (bounces), where the seat, not the
    cam, carries the valve and the cam contact force legitimately falls to 0 -- they are not part of
    the open event (the same split as the ``contact_lost`` flag, docs/interfaces.md). The span of an
    event runs from the lobe's start to its closing sample (inclusive); outside the spans a lift-off
    from the seat is a rebound.
    """
    n = len(kin)
    mask = np.zeros(n, dtype=bool)
    span = np.zeros(n, dtype=bool)
    closes: list[int] = []
    on_seat = seated | (lift <= SEAT_LIFT_EPS_M)
    lobes = _runs(kin > 0.0)
    for j, (a, b) in enumerate(lobes):
        nxt = lobes[j + 1][0] if j + 1 < len(lobes) else n
        pk = a + int(np.argmax(kin[a:b + 1]))
        after = np.flatnonzero(on_seat[pk:nxt])
        end = pk + int(after[0]) if after.size else nxt
        if after.size:
            closes.append(end)
        mask[a:end] = ~on_seat[a:end]
        span[a:end + 1] = True
    return mask, span, closes


def summarize(s: np.ndarray, derived: dict, **extra) -> dict:
    """Float ranges, bounces, seating velocity, peak forces, surge amplitude, drive torque of a block.

    ``min_contact_force_n``: lowest cam contact force over the valve-open event (:func:`open_events`:
    kinematic lift > 0 and the valve off its seat, from the opening lift-off to the closing seating).
    ``bounces_per_cycle``: lift-offs from the seat after the closing that rise at least
    :data:`BOUNCE_MIN_HEIGHT_M` (as the monitor's bounces); ``max_rebound_height_m``: the highest
    valve lift between a closing and the next opening, counted as a bounce or not.
    ``seatings_per_cycle``: closings plus the landings of counted bounces; ``seating_velocity_m_s``:
    the fastest of their impact speeds (descent since the valve was last SEAT_LIFT_EPS_M up).
    """
    th = s[:, C["cam_angle"]]
    crank = np.degrees(2.0 * np.mod(th, TWO_PI))
    kin = s[:, C["kinematic_lift"]]
    lost = s[:, C["contact_lost"]] > 0.5
    seated = s[:, C["seated"]] > 0.5
    lift = s[:, C["valve_lift"]]
    vel = s[:, C["valve_velocity"]]
    is_open, span, closes = open_events(kin, seated, lift)
    floats = [(float(crank[a]), float(crank[b])) for a, b in _runs(lost)]
    n_cyc = max(1, int(round((th[-1] - th[0]) / TWO_PI))) if len(th) > 1 else 1
    down = np.maximum(-vel, 0.0)
    # closings: the samples can straddle the impact (0.5° apart) and show its sub-µm rebound instead,
    # so the impact speed is the fastest descent from the last sample up to the first seated one
    impacts = []
    for c in closes:
        sat = np.flatnonzero(seated[c:])
        c1 = c + int(sat[0]) if sat.size else c + 1
        impacts.append(float(down[max(c - 1, 0):max(c1, c + 1)].max()))
    # rebounds: unseated runs outside the events' spans, not cut by the block start
    cand = ~seated & ~span
    bounces = 0
    rebound = 0.0
    for a, b in _runs(cand):
        if a == 0:
            continue
        h = float(lift[a:b + 1].max())
        rebound = max(rebound, h)
        if h >= BOUNCE_MIN_HEIGHT_M:
            bounces += 1
            if b + 1 < len(s):
                impacts.append(float(down[a:b + 2].max()))
    seat_v = max(impacts) if impacts else 0.0
    k_rv = derived.get("k_rv_n_m", 0.0)
    f0 = derived.get("preload_n", 0.0)
    surge = float(np.abs(s[:, C["spring_force_seat"]] - (f0 + k_rv * lift)).max()) if len(s) else 0.0
    fc_open = s[is_open & (kin > 0.0), C["contact_force"]]
    out = {
        **extra,
        "peak_lift_mm": float(lift.max() * 1e3),
        "peak_acceleration_m_s2": float(np.abs(s[:, C["valve_acceleration"]]).max()),
        "min_contact_force_n": float(fc_open.min()) if fc_open.size else math.nan,
        "float": bool(lost.any()),
        "float_ranges_crank_deg": floats,
        "float_total_cam_deg": float(lost.sum() * np.degrees(np.median(np.diff(th))) / n_cyc) if len(th) > 1 else 0.0,
        "seatings_per_cycle": len(impacts) / n_cyc,
        "bounces_per_cycle": bounces / n_cyc,
        "max_rebound_height_m": rebound,
        "seating_velocity_m_s": seat_v,
        "peak_spring_force_n": float(s[:, C["spring_force_retainer"]].max()),
        "surge_amplitude_n": surge,
        "peak_drive_torque_n_m": float(np.abs(s[:, C["drive_torque"]]).max()),
        "max_seat_force_n": float(s[:, C["seat_force"]].max()),
        # the valve reached the solid length of a spring: the coil-bind stop engaged (full-geometry models)
        "coil_bind": bool(lift.max() >= derived.get("coil_bind_lift_m", math.inf)),
    }
    return out


def simulate(vt, model: str = "1dof", rpm: float | Sequence[float] = 2100.0, cycles: int = 1,
             spacing_deg: float = 0.5, settle: bool = True, max_settle_cycles: int = 40,
             settle_tol: float = 1e-4, processes: int = 1, max_step_deg: float = 0.25,
             progress: Callable[[int, int], None] | None = None):
    """Run ``model`` at constant engine speed ``rpm`` [rpm]; one :class:`SimResult` (a list if ``rpm`` is a sequence).

    The state starts at rest at cam angle 0; with ``settle`` the cam revolutions are repeated until the
    valve lift of two consecutive revolutions differs by less than ``settle_tol`` × peak kinematic
    lift (or ``max_settle_cycles``), and the last ``cycles`` revolutions are returned. Speeds given
    as a sequence run in ``processes`` processes (see :func:`sweep`).
    """
    if isinstance(rpm, (list, tuple, np.ndarray)):
        return _many(vt, model, list(map(float, rpm)), dict(cycles=cycles, spacing_deg=spacing_deg, settle=settle,
                     max_settle_cycles=max_settle_cycles, settle_tol=settle_tol, max_step_deg=max_step_deg),
                     processes, progress)
    rpm = float(rpm)  # type: ignore[arg-type]  # one number here (a sequence returned above)
    st = Stepper(vt, model, spacing_deg, max_step_deg=max_step_deg, speed_quantum=0.0)
    return _settled_run(st, vt, model, rpm, cycles, spacing_deg, settle, max_settle_cycles, settle_tol)


def _settled_run(st, vt, model: str, rpm: float, cycles: int, spacing_deg: float, settle: bool,
                 max_settle_cycles: int, settle_tol: float):
    """:func:`simulate` at one speed on the stepper ``st`` (of ``vt``, ``model``, ``spacing_deg``; exact
    speeds): reset to rest at cam angle 0, so a stepper serves one speed after another with the
    same result as a new one (its speed-independent set-up, the modes and their balancing, built once)."""
    if not (math.isfinite(rpm) and rpm > 0):
        raise InputError(f"rpm = {rpm!r}: engine speed must be > 0 rpm")
    cycles = int(cycles)
    if cycles < 1:
        raise InputError(f"cycles = {cycles}: must be >= 1")
    w = engine_rpm_to_cam_rad_s(rpm)
    st.reset(0.0, w, 0.0)
    peak = max(float(vt.event.peak_valve_lift), 1e-6)
    prev = None
    change = math.inf
    k = 0
    settled = not settle
    n_settle = max_settle_cycles if settle else 0
    while k < n_settle:
        b = st.advance(TWO_PI * (k + 1), w)
        k += 1
        lift = b[:, C["valve_lift"]]
        if prev is not None and len(prev) == len(lift):
            change = float(np.abs(lift - prev).max())
            if change < settle_tol * peak:
                settled = True
                break
        prev = lift
    blocks = [st.advance(TWO_PI * (k + j + 1), w) for j in range(cycles)]
    s = np.concatenate(blocks) if blocks else np.zeros((0, len(CHANNELS)))
    if settle and not settled and prev is not None:
        change = float(np.abs(blocks[0][:, C["valve_lift"]] - prev).max()) if len(prev) == len(blocks[0]) else change
        settled = change < settle_tol * peak
    return SimResult(rpm, model, float(spacing_deg), s, k + cycles, settled, change, derived_quantities(vt))


# ----------------------------------------------------------------------------------------------
# many speeds (processes)
# ----------------------------------------------------------------------------------------------
_CTX: dict = {}


def _worker(rpm: float):
    c = _CTX
    kw = c["kw"]
    st = c.get("stepper")      # one stepper a pool process (made there, after the fork), for all its speeds
    if st is None:
        st = c["stepper"] = Stepper(c["vt"], c["model"], kw.get("spacing_deg", 0.5),
                                    max_step_deg=kw.get("max_step_deg", 0.25), speed_quantum=0.0)
    r = _settled_run(st, c["vt"], c["model"], float(rpm), kw.get("cycles", 1), kw.get("spacing_deg", 0.5),
                     kw.get("settle", True), kw.get("max_settle_cycles", 40), kw.get("settle_tol", 1e-4))
    if c.get("summary_only"):
        return r.summary()
    return r


def _many(vt, model, rpms: list, kw: dict, processes: int, progress, summary_only: bool = False):
    processes = max(1, int(processes or 1))
    out = []
    if processes == 1 or len(rpms) < 2 or "fork" not in mp.get_all_start_methods():
        # one stepper for all the speeds: its set-up (the model's modes, their balancing) is
        # speed-independent, a third of a 1dof design's CPU when it was built per speed
        st = Stepper(vt, model, kw.get("spacing_deg", 0.5), max_step_deg=kw.get("max_step_deg", 0.25),
                     speed_quantum=0.0)
        for i, r in enumerate(rpms):
            res = _settled_run(st, vt, model, float(r), kw.get("cycles", 1), kw.get("spacing_deg", 0.5),
                               kw.get("settle", True), kw.get("max_settle_cycles", 40), kw.get("settle_tol", 1e-4))
            out.append(res.summary() if summary_only else res)
            if progress:
                progress(i + 1, len(rpms))
        return out
    # compile / load the numba kernels once in the parent, so the forked workers inherit them
    simulate(vt, model, rpms[0], cycles=1, spacing_deg=kw.get("spacing_deg", 0.5), settle=False)
    _CTX.clear()
    _CTX.update(vt=vt, model=model, kw=kw, summary_only=summary_only)
    ctx = mp.get_context("fork")      # the valvetrain (with its cam-law closures) is inherited, not pickled
    with ctx.Pool(min(processes, len(rpms))) as pool:
        for i, res in enumerate(pool.imap(_worker, rpms, chunksize=1)):
            out.append(res)
            if progress:
                progress(i + 1, len(rpms))
    return out


def speed_range(rpm_from: float, rpm_to: float, rpm_step: float) -> np.ndarray:
    """Engine speeds from–to (inclusive) by step [rpm], checked."""
    for name, v in (("rpm-from", rpm_from), ("rpm-to", rpm_to), ("rpm-step", rpm_step)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError(f"--{name} = {v!r}: must be a positive number of rpm")
    if rpm_to < rpm_from:
        raise InputError(f"--rpm-to {rpm_to:g} is below --rpm-from {rpm_from:g}")
    n = int(math.floor((rpm_to - rpm_from) / rpm_step + 1e-9)) + 1
    if n > 100000:
        raise InputError(f"sweep of {n} speeds is too long", "use a larger --rpm-step")
    return rpm_from + rpm_step * np.arange(n)


def harmonic_orders(vt, derived: dict, n_orders: int = 40, n: int = 7200) -> list[dict]:
    """Cam acceleration spectrum by cam order against Ω and the surge frequency.

    Order k of the kinematic valve acceleration x''(θ) (one cam revolution, FFT) excites at
    k·(rpm/120) Hz; it meets the train eigenfrequency f_n at 120·f_n/k rpm and the surge at 120·f_s/k.
    """
    th = np.arange(n) * (TWO_PI / n)
    a = vt.event.valve(th).acceleration
    spec = np.abs(np.fft.rfft(a)) * 2.0 / n
    ref = spec[1:n_orders + 1].max() or 1.0
    fn, fs = derived.get("f_n_hz", math.nan), derived.get("surge_hz", math.nan)
    rows = []
    for k in range(1, n_orders + 1):
        rows.append({"order": k, "amplitude_m_per_rad2": float(spec[k]), "relative": float(spec[k] / ref),
                     "resonance_rpm_train": 120.0 * fn / k if math.isfinite(fn) else math.nan,
                     "resonance_rpm_surge": 120.0 * fs / k if math.isfinite(fs) else math.nan})
    return rows


def sweep(vt, model: str = "1dof", rpm_from: float = 500.0, rpm_to: float = 2500.0, rpm_step: float = 10.0,
          spacing_deg: float = 0.5, processes: int = 2, progress: Callable[[int, int], None] | None = None,
          max_settle_cycles: int = 40, settle_tol: float = 1e-4, cycles: int = 1, max_step_deg: float = 0.25) -> dict:
    """Speed sweep: per speed the settled-cycle summary; dynamic separation speed; harmonic orders.

    Returns a dict: ``rpm`` list, ``results`` (list of :func:`summarize` dicts), ``dynamic_separation_speed_rpm``
    (lowest swept speed with float, None if none), ``qs_separation_speed_rpm``, ``derived``, ``harmonics``.
    """
    rpms = speed_range(rpm_from, rpm_to, rpm_step)
    kw = dict(cycles=cycles, spacing_deg=spacing_deg, settle=True, max_settle_cycles=max_settle_cycles,
              settle_tol=settle_tol, max_step_deg=max_step_deg)
    res = _many(vt, model, rpms.tolist(), kw, processes, progress, summary_only=True)
    d = derived_quantities(vt)
    sep = next((r["rpm"] for r in res if r["float"]), None)
    return {"model": model, "valve": vt.name, "spacing_deg": spacing_deg, "rpm": rpms.tolist(), "results": res,
            "dynamic_separation_speed_rpm": sep, "qs_separation_speed_rpm": d["qs_separation_speed_rpm"],
            "derived": d, "harmonics": harmonic_orders(vt, d)}


def dynamic_separation_speed(vt, model: str = "1dof", rpm_from: float = 500.0, rpm_to: float = 3000.0,
                             rpm_step: float = 50.0, resolution_rpm: float = 2.0, spacing_deg: float = 0.5,
                             processes: int = 2, progress=None) -> float | None:
    """Lowest engine speed [rpm] with valve float in the settled cycle: coarse sweep, then bisection."""
    rpms = speed_range(rpm_from, rpm_to, rpm_step)
    kw: dict[str, Any] = dict(cycles=1, spacing_deg=spacing_deg, settle=True, max_settle_cycles=40, settle_tol=1e-4)
    res = _many(vt, model, rpms.tolist(), kw, processes, progress, summary_only=True)
    idx = next((i for i, r in enumerate(res) if r["float"]), None)
    if idx is None:
        return None
    if idx == 0:
        return float(rpms[0])
    lo, hi = float(rpms[idx - 1]), float(rpms[idx])
    while hi - lo > resolution_rpm:
        mid = 0.5 * (lo + hi)
        if simulate(vt, model, mid, **kw).summary()["float"]:
            hi = mid
        else:
            lo = mid
    return hi


def simulate_trace(vt, model: str, crank_deg: Iterable[float], rpm: Iterable[float], spacing_deg: float = 0.5,
                   max_step_deg: float = 0.25) -> np.ndarray:
    """Follow a speed trace: piecewise-constant speed rpm[i] from crank_deg[i] to crank_deg[i+1].

    Starts at rest at the first crank angle; returns the concatenated sample blocks.
    """
    cd = np.asarray(list(crank_deg), dtype=float)
    rp = np.asarray(list(rpm), dtype=float)
    if cd.ndim != 1 or cd.shape != rp.shape or len(cd) < 2 or np.any(np.diff(cd) <= 0) or np.any(rp <= 0):
        raise InputError("speed trace: need >= 2 increasing crank angles with positive speeds of the same length")
    st = Stepper(vt, model, spacing_deg, max_step_deg=max_step_deg)
    th = np.radians(cd) / 2.0
    st.reset(th[0], engine_rpm_to_cam_rad_s(rp[0]), 0.0)
    blocks = [st.advance(th[i + 1], engine_rpm_to_cam_rad_s(rp[i])) for i in range(len(th) - 1)]
    return np.concatenate(blocks)


def cpu_count() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


__all__ = ["SimResult", "simulate", "sweep", "summarize", "open_events", "BOUNCE_MIN_HEIGHT_M", "SEAT_LIFT_EPS_M", "speed_range", "harmonic_orders",
           "dynamic_separation_speed", "simulate_trace", "SimulationError"]
