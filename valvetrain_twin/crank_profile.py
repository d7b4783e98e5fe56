"""Crank-encoder signal of the mock bench: speed profiles, torsional fluctuation, imperfections.

ROS-free (numpy only): ``crank_publisher`` is a thin adapter that samples a :class:`CrankSignal` at
its publication instants. Everything here is SI: time [s], crank angle [rad] (unwrapped), crank
(engine) speed [rad/s]; rpm only in the constructors' ``*_rpm`` arguments.

Speed profiles are piecewise linear in time, ω(t) through breakpoints (tᵢ, ωᵢ), so that the mean
crank angle is their exact integral (piecewise quadratic):
``φ̄(t) = φ̄(tᵢ) + ωᵢ (t − tᵢ) + ½ (ωᵢ₊₁ − ωᵢ)/(tᵢ₊₁ − tᵢ) (t − tᵢ)²``. Beyond the last breakpoint the
last speed holds.

Torsional fluctuation at the firing orders (a crankshaft's speed ripple, e.g. Heywood, *Internal
Combustion Engine Fundamentals*, 2nd ed., §13.6): the measured angle is
``φ(t) = φ̄(t) + Σₖ aₖ sin(nₖ φ̄(t))`` with order nₖ [per crank revolution] and amplitude aₖ [rad],
so ``φ̇ = ω̄ (1 + Σₖ aₖ nₖ cos(nₖ φ̄))``. For a four-stroke engine with z evenly fired cylinders the
main firing order is z/2 (its multiples follow). ``aₖ nₖ`` must stay below 1 (the shaft never turns
backwards); the constructor checks it.

Imperfections (:class:`Imperfections`) turn the ideal signal into what a bad encoder or link
delivers: Gaussian angle noise, timing jitter of the sample instants, dropped messages, a stall
(angle frozen, or messages absent), a permanent angle jump, NaN samples.
"""

from __future__ import annotations

import csv
import bisect
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from .config import check_choice, check_number
from .crank_params import PROFILE_NAMES, crank_defaults
from .errors import ConfigError, InputError
from .units import DEG, RPM

#: crank_publisher's parameter defaults (valvetrain_twin.crank_params): build_profile's defaults
_D = crank_defaults()


@dataclass(frozen=True)
class SpeedProfile:
    """Piecewise-linear engine (crank) speed ω(t): breakpoints ``times`` [s] (increasing, from 0)
    and ``speeds`` [rad/s] (≥ 0). ``name`` says which profile built it."""

    times: np.ndarray
    speeds: np.ndarray
    name: str = "custom"

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float)
        w = np.asarray(self.speeds, dtype=float)
        if t.ndim != 1 or t.shape != w.shape or t.size < 1:
            raise ConfigError("speed profile: times and speeds must be 1-D arrays of the same length >= 1")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w))):
            raise ConfigError("speed profile: times and speeds must be finite")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise ConfigError("speed profile: times must start at 0 s and strictly increase",
                              "check the CSV trace or the profile parameters")
        if np.any(w < 0):
            raise ConfigError("speed profile: speeds must be >= 0 (the engine does not run backwards)")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "speeds", w)
        # mean angle at each breakpoint (trapezoid of a piecewise-linear speed is exact)
        ang = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))))
        object.__setattr__(self, "_angles", ang)
        object.__setattr__(self, "_lists", (t.tolist(), w.tolist(), ang.tolist()))

    def at(self, t: float) -> tuple[float, float]:
        """(φ̄(t) [rad], ω̄(t) [rad/s]) at one instant, as :meth:`angle` and :meth:`speed` give them, in
        plain floats (the encoder's per-reading path: ~10x cheaper than the array calls)."""
        tt, w, a = self._lists
        n = len(tt)
        i = min(max(bisect.bisect_right(tt, t) - 1, 0), n - 1)
        dt = t - tt[i]
        if t < 0.0 or i == n - 1:
            return a[i] + w[i] * dt, (w[0] if t <= tt[0] else w[i])
        slope = (w[i + 1] - w[i]) / (tt[i + 1] - tt[i])
        return a[i] + w[i] * dt + 0.5 * slope * dt * dt, w[i] + slope * dt

    @property
    def end_time(self) -> float:
        """Time of the last breakpoint [s] (the profile's natural length)."""
        return float(self.times[-1])

    def speed(self, t) -> np.ndarray:
        """Mean engine speed ω̄(t) [rad/s]; t [s] (array-like; t < 0 gives ω(0))."""
        return np.interp(np.asarray(t, dtype=float), self.times, self.speeds)

    def angle(self, t) -> np.ndarray:
        """Mean crank angle φ̄(t) = ∫₀ᵗ ω̄ dt [rad] (exact for the piecewise-linear ω̄; φ̄(t<0) = ω(0)·t)."""
        t = np.asarray(t, dtype=float)
        tt, w, a = self.times, self.speeds, self._angles
        i = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, tt.size - 1)
        dt = t - tt[i]
        nxt = np.minimum(i + 1, tt.size - 1)
        span = tt[nxt] - tt[i]
        slope = np.where(span > 0, (w[nxt] - w[i]) / np.where(span > 0, span, 1.0), 0.0)
        # before 0 and after the end: constant speed (slope 0)
        slope = np.where((t < 0) | (i == tt.size - 1), 0.0, slope)
        return a[i] + w[i] * dt + 0.5 * slope * dt * dt


def constant(rpm: float) -> SpeedProfile:
    """Constant engine speed [rpm]."""
    w = check_number(rpm, "profile.rpm", lo=0, unit="rpm") * RPM
    return SpeedProfile(np.array([0.0]), np.array([w]), "constant")


def ramp(start_rpm: float, end_rpm: float, ramp_s: float, hold_s: float = 0.0) -> SpeedProfile:
    """Hold ``start_rpm`` for ``hold_s``, ramp linearly to ``end_rpm`` in ``ramp_s``, then hold."""
    a = check_number(start_rpm, "profile.start_rpm", lo=0, unit="rpm") * RPM
    b = check_number(end_rpm, "profile.end_rpm", lo=0, unit="rpm") * RPM
    r = check_number(ramp_s, "profile.ramp_s", lo=0, lo_open=True, unit="s")
    h = check_number(hold_s, "profile.hold_s", lo=0, unit="s")
    if h > 0:
        return SpeedProfile(np.array([0.0, h, h + r]), np.array([a, a, b]), "ramp")
    return SpeedProfile(np.array([0.0, r]), np.array([a, b]), "ramp")


def sweep(low_rpm: float, high_rpm: float, period_s: float, cycles: int = 1, hold_s: float = 0.0) -> SpeedProfile:
    """Up/down sweep: ``low`` → ``high`` → ``low`` over ``period_s`` (``cycles`` times), with an
    optional ``hold_s`` at ``high`` (at the top of each cycle)."""
    lo = check_number(low_rpm, "profile.low_rpm", lo=0, unit="rpm") * RPM
    hi = check_number(high_rpm, "profile.high_rpm", lo=0, unit="rpm") * RPM
    p = check_number(period_s, "profile.period_s", lo=0, lo_open=True, unit="s")
    h = check_number(hold_s, "profile.hold_s", lo=0, unit="s")
    n = int(check_number(cycles, "profile.cycles", lo=1, integer=True))
    ts, ws, t = [0.0], [lo], 0.0
    for _ in range(n):
        t += p / 2
        ts.append(t), ws.append(hi)
        if h > 0:
            t += h
            ts.append(t), ws.append(hi)
        t += p / 2
        ts.append(t), ws.append(lo)
    return SpeedProfile(np.array(ts), np.array(ws), "sweep")


def steps(rpms: Sequence[float], step_s: float, transition_s: float = 0.5) -> SpeedProfile:
    """Speed steps: each of ``rpms`` held ``step_s``, changing linearly over ``transition_s``
    (a finite crank acceleration; 0 < transition_s < step_s)."""
    if len(rpms) < 1:
        raise ConfigError("profile.steps_rpm: give at least one speed")
    ws = [check_number(r, f"profile.steps_rpm[{i}]", lo=0, unit="rpm") * RPM for i, r in enumerate(rpms)]
    s = check_number(step_s, "profile.step_s", lo=0, lo_open=True, unit="s")
    tr = check_number(transition_s, "profile.transition_s", lo=0, lo_open=True, hi=s, hi_open=True, unit="s")
    ts, out = [0.0], [ws[0]]
    for i, w in enumerate(ws):
        t_end = (i + 1) * s
        ts.append(t_end - (tr if i + 1 < len(ws) else 0.0))
        out.append(w)
        if i + 1 < len(ws):
            ts.append(t_end)
            out.append(ws[i + 1])
    return SpeedProfile(np.array(ts), np.array(out), "steps")


def from_csv(path: str | Path) -> SpeedProfile:
    """A recorded speed trace: CSV with header ``time_s,engine_rpm`` (extra columns ignored; ``#``
    comment lines skipped). Times are shifted to start at 0; speed is interpolated linearly."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"speed trace {str(p)!r} does not exist", "give a CSV with columns time_s,engine_rpm")
    rows = []
    with p.open(newline="", encoding="utf-8") as fh:
        lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    reader = csv.DictReader(lines)
    fields = [f.strip() for f in (reader.fieldnames or [])]
    if "time_s" not in fields or "engine_rpm" not in fields:
        raise InputError(f"speed trace {str(p)!r}: header must name columns time_s and engine_rpm, found {fields}")
    for lineno, row in enumerate(reader, start=2):
        row = {k.strip(): v for k, v in row.items() if k is not None}
        try:
            t, r = float(row["time_s"]), float(row["engine_rpm"])
        except (TypeError, ValueError):
            raise InputError(f"speed trace {str(p)!r}, data row {lineno - 1}: not a number "
                             f"(time_s={row.get('time_s')!r}, engine_rpm={row.get('engine_rpm')!r})") from None
        if not (math.isfinite(t) and math.isfinite(r)) or r < 0:
            raise InputError(f"speed trace {str(p)!r}, data row {lineno - 1}: time and speed must be finite, speed >= 0")
        rows.append((t, r))
    if not rows:
        raise InputError(f"speed trace {str(p)!r} has no data rows")
    t = np.array([r[0] for r in rows])
    if np.any(np.diff(t) <= 0):
        raise InputError(f"speed trace {str(p)!r}: time_s must strictly increase")
    return SpeedProfile(t - t[0], np.array([r[1] for r in rows]) * RPM, "csv")


def build_profile(name: str, *, rpm: float = _D["rpm"], low_rpm: float = _D["low_rpm"],
                  high_rpm: float = _D["high_rpm"], period_s: float = _D["period_s"], ramp_s: float = _D["ramp_s"],
                  hold_s: float = _D["hold_s"], cycles: int = _D["cycles"],
                  steps_rpm: Sequence[float] = tuple(_D["steps_rpm"]), step_s: float = _D["step_s"],
                  transition_s: float = _D["transition_s"], csv_path: str = _D["csv_path"]) -> SpeedProfile:
    """Profile by name (the crank_publisher parameters map one to one onto these arguments, and their
    defaults are the node's: :data:`valvetrain_twin.crank_params.CRANK_PARAMS`)."""
    if name == "constant":
        return constant(rpm)
    if name == "ramp":
        return ramp(low_rpm, high_rpm, ramp_s, hold_s)
    if name == "sweep":
        return sweep(low_rpm, high_rpm, period_s, cycles, hold_s)
    if name == "steps":
        return steps(list(steps_rpm), step_s, transition_s)
    if name == "csv":
        if not csv_path:
            raise ConfigError("profile 'csv' needs a trace file", "set csv_path to a CSV with time_s,engine_rpm")
        return from_csv(csv_path)

    check_choice(name, "profile", PROFILE_NAMES)
    raise AssertionError  # pragma: no cover


@dataclass(frozen=True)
class Imperfections:
    """Encoder / link faults to inject (all off by default). Times are profile time [s].

    noise_deg:      standard deviation of Gaussian noise on the crank angle [deg crank]
    jitter_s:       sample instants uniformly jittered by ±jitter_s/2 around the nominal [s]
    drop_prob:      probability that a message is dropped [-]
    stall_at_s, stall_s: from ``stall_at_s`` for ``stall_s`` the angle freezes (``stall_mode``
                    'freeze', reported speed 0) or no message is sent ('silent'); stall_s = 0: none
    jump_at_s, jump_deg: at ``jump_at_s`` the angle jumps by ``jump_deg`` [deg crank] and keeps
                    the offset (negative = jump back); jump_deg = 0: none
    nan_at_s, nan_count: from ``nan_at_s`` the next ``nan_count`` messages carry NaN angle and speed
    """

    noise_deg: float = _D["noise_deg"]
    jitter_s: float = _D["jitter_s"]
    drop_prob: float = _D["drop_prob"]
    stall_at_s: float = _D["stall_at_s"]
    stall_s: float = _D["stall_s"]
    stall_mode: str = _D["stall_mode"]
    jump_at_s: float = _D["jump_at_s"]
    jump_deg: float = _D["jump_deg"]
    nan_at_s: float = _D["nan_at_s"]
    nan_count: int = _D["nan_count"]

    def __post_init__(self):
        check_number(self.noise_deg, "noise_deg", lo=0, unit="deg")
        check_number(self.jitter_s, "jitter_s", lo=0, unit="s")
        check_number(self.drop_prob, "drop_prob", lo=0, hi=1, hi_open=True)
        check_number(self.stall_s, "stall_s", lo=0, unit="s")
        check_number(self.nan_count, "nan_count", lo=0, integer=True)
        for n in ("stall_at_s", "jump_at_s", "nan_at_s", "jump_deg"):
            check_number(getattr(self, n), n)
        if self.stall_mode not in ("freeze", "silent"):
            check_choice(self.stall_mode, "stall_mode", ("freeze", "silent"))


@dataclass
class CrankSample:
    """One encoder reading: ``time`` [s, profile time], ``angle`` [rad crank, unwrapped],
    ``speed`` [rad/s crank]; ``fault`` names the imperfection applied ('' when clean)."""

    time: float
    angle: float
    speed: float
    fault: str = ""


@dataclass
class CrankSignal:
    """The encoder: a speed profile + torsional fluctuation + imperfections, sampled in time order.

    ``orders`` [per crank rev] and ``amplitudes_deg`` [deg crank] of the fluctuation (same length).
    ``sample(t)`` returns the :class:`CrankSample` published for nominal instant ``t`` or None when
    that message is dropped (or silent in a stall). Call it with increasing ``t``.
    """

    profile: SpeedProfile
    orders: Sequence[float] = ()
    amplitudes_deg: Sequence[float] = ()
    imperfections: Imperfections = field(default_factory=Imperfections)
    seed: int = 0
    initial_angle: float = 0.0

    def __post_init__(self):
        if len(self.orders) != len(self.amplitudes_deg):
            raise ConfigError(f"fluctuation: {len(self.orders)} orders but {len(self.amplitudes_deg)} amplitudes",
                              "give one amplitude_deg per order")
        self._n = np.array([check_number(o, f"fluctuation_orders[{i}]", lo=0, lo_open=True)
                            for i, o in enumerate(self.orders)], dtype=float)
        self._a = np.array([check_number(a, f"fluctuation_amplitudes_deg[{i}]", lo=0, unit="deg") * DEG
                            for i, a in enumerate(self.amplitudes_deg)], dtype=float)
        if float(np.sum(self._a * self._n)) >= 1.0:
            raise ConfigError("fluctuation: sum of amplitude_rad x order must stay below 1 "
                              f"(is {float(np.sum(self._a * self._n)):.3g}): the shaft would turn backwards",
                              "use smaller amplitudes")
        self._orders = list(zip(self._n.tolist(), self._a.tolist()))
        self._rng = np.random.default_rng(self.seed)
        self._nan_left = -1
        self._last_t = -math.inf
        self._frozen: tuple[float, float] | None = None

    def ideal(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Clean (angle [rad], speed [rad/s]) at time(s) t: profile + fluctuation, no imperfections."""
        t = np.asarray(t, dtype=float)
        phi = self.profile.angle(t)
        w = self.profile.speed(t)
        if self._n.size:
            arg = np.multiply.outer(phi, self._n)
            phi = phi + np.sin(arg) @ self._a
            w = w * (1.0 + np.cos(arg) @ (self._a * self._n))
        return self.initial_angle + phi, w

    def _ideal_at(self, t: float) -> tuple[float, float]:
        """:meth:`ideal` at one instant, in plain floats (what :meth:`sample` calls per reading)."""
        phi, w = self.profile.at(t)
        if self._orders:
            s_phi, s_w = 0.0, 0.0
            for n, a in self._orders:
                s_phi += a * math.sin(phi * n)
                s_w += a * n * math.cos(phi * n)
            phi, w = phi + s_phi, w * (1.0 + s_w)
        return self.initial_angle + phi, w

    def sample(self, t_nominal: float) -> CrankSample | None:
        imp = self.imperfections
        t = float(t_nominal)
        if imp.jitter_s > 0:
            t += float(self._rng.uniform(-0.5, 0.5)) * imp.jitter_s
            t = max(t, self._last_t + 1e-6)  # jitter never reorders samples (1 µs apart at least)
        self._last_t = t
        if imp.drop_prob > 0 and self._rng.random() < imp.drop_prob:
            return None
        phi, w = self._ideal_at(t)
        fault = ""
        if imp.jump_deg != 0.0 and t >= imp.jump_at_s:
            phi += imp.jump_deg * DEG
            fault = "jump" if not getattr(self, "_jumped", False) else ""
            self._jumped = True
        if imp.stall_s > 0 and imp.stall_at_s <= t < imp.stall_at_s + imp.stall_s:
            if imp.stall_mode == "silent":
                return None
            if self._frozen is None:
                self._frozen = (phi, w)
            phi, w, fault = self._frozen[0], 0.0, "stall"
        if imp.noise_deg > 0:
            phi += float(self._rng.normal(0.0, imp.noise_deg * DEG))
            fault = fault or ""
        if imp.nan_count > 0 and t >= imp.nan_at_s:
            if self._nan_left < 0:
                self._nan_left = int(imp.nan_count)
            if self._nan_left > 0:
                self._nan_left -= 1
                return CrankSample(t, math.nan, math.nan, "nan")
        return CrankSample(t, phi, w, fault)
