"""The streaming valvetrain monitor: :class:`StreamMonitor` (live in monitor_node, offline over bags).

Feed it sample blocks (rows = samples at uniform cam-angle spacing, columns = channels named as in
:data:`valvetrain_twin.contract.CHANNELS`) in any split: the events are the same as for the whole
recording in one block (the detectors carry their state across blocks). The monitor holds a list of
detectors (:mod:`.detector`: float, bounce, the cam revolution's resonances, and any registered later),
cuts the blocks into segments for them and joins their verdicts. :meth:`StreamMonitor.status`
gives the verdict (OK / WARN / ERROR / STALE) with human-readable key-values; what each level means
and what to do about it: docs/alarms.md.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..contract import CHANNELS, parse_channel_label
from ..errors import InputError
from ..units import cam_rad_s_to_engine_rpm
from .config import MonitorConfig
from .detector import SEGMENT_CHANNELS, Detector, Segment, build_detectors, fmt_value
from .detectors import BounceDetector, FloatDetector
from .events import Event, TWO_PI
from .resonance import CycleTracker, delta_d

LEVELS = ("OK", "WARN", "ERROR", "STALE")

@dataclass
class Status:
    """Monitor verdict: ``level`` in OK / WARN / ERROR / STALE, a one-line ``message`` and key-values."""

    level: str
    message: str
    values: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"level": self.level, "message": self.message, "values": dict(self.values)}


class ChannelNames(tuple):
    """Channel names already parsed (:func:`channel_names`): :meth:`StreamMonitor.feed` takes them as they
    are (monitor_node in camshaft mode feeds one block's names to 12 lobes' monitors)."""


def channel_names(channels: Any) -> ChannelNames:
    """The channel names of ``channels`` ((name, unit) pairs, names, or a ``layout.dim`` label), parsed once."""
    return channels if isinstance(channels, ChannelNames) else ChannelNames(_names(channels))


def _names(channels: Any) -> tuple[str, ...]:
    if isinstance(channels, ChannelNames):
        return channels
    if isinstance(channels, str):
        return tuple(n for n, _ in parse_channel_label(channels))
    return tuple(c[0] if isinstance(c, (tuple, list)) else str(c) for c in channels)


_EMPTY = np.empty(0)     # the NaN column's stand-in when every channel is there (never read)


class StreamMonitor:
    """Valve float / bounce / spring resonance monitor over a stream of sample blocks.

    Parameters
    ----------
    config:
        :class:`MonitorConfig` (defaults when None).
    derived:
        derived quantities of the simulated valvetrain (``omega_n_rad_s``, ``surge_hz``, ...), or None
        (bench data: Ω from ``config.omega_n`` or estimated from the acceleration spectrum).
    clock:
        wall clock for STALE (seconds, monotonic); ``None`` disables STALE (offline analysis).
    detectors:
        names of registered detectors (:func:`~valvetrain_twin.monitor.detector.detector_names`) to hold;
        None: every registered one. The ``cycles`` detector (cam speed, Ω/ω) is always needed.
    keep_events:
        keep every event in :attr:`events` (offline analysis); False for a live monitor that takes
        the events :meth:`feed` returns and must not grow over hours.
    """

    def __init__(self, config: MonitorConfig | None = None, derived: Mapping[str, Any] | None = None,
                 clock: Callable[[], float] | None = _time.monotonic, detectors: Sequence[str] | None = None,
                 keep_events: bool = True):
        self.config = config or MonitorConfig()
        self.clock = clock
        self.derived: dict[str, Any] = {}
        #: the detectors, in precedence order (``detectors``: names of registered ones; None = all)
        self.detectors: list[Detector] = build_detectors(self.config, detectors)
        cycles = [d for d in self.detectors if isinstance(d, CycleTracker)]
        if len(cycles) != 1:
            raise InputError("the monitor needs exactly one 'cycles' detector (its cam speed and Ω/ω)",
                             f"detectors given: {', '.join(type(d).__name__ for d in self.detectors)}")
        self.cycles: CycleTracker = cycles[0]
        self.cycles.omega_provider = lambda: self.omega_source()[0]
        self.floats = next((d for d in self.detectors if isinstance(d, FloatDetector)), None)
        self.bounces = next((d for d in self.detectors if isinstance(d, BounceDetector)), None)
        #: every event fed so far (``keep_events`` False: none kept, the caller takes feed()'s return)
        self.events: list[Event] = []
        self.keep_events = keep_events
        self.counts: dict[str, int] = {c.kind: 0 for d in self.detectors for c in d.event_types}
        self.n_samples = 0
        self.n_blocks = 0
        self.n_bad_samples = 0
        self.n_discontinuities = 0
        self._last_feed_wall: float | None = None
        self._last: dict[str, float] = {}
        self._last_theta: float | None = None
        self._colmap_cache: dict[tuple[str, ...], dict[str, int | None]] = {}
        self._present: dict[tuple[str, ...], frozenset[str]] = {}
        self.cam_orders_source = "unknown"
        self.set_derived(derived)

    # ------------------------------------------------------------------ configuration
    def set_derived(self, derived: Mapping[str, Any] | None) -> None:
        """Take Ω / surge from the sim's derived quantities (JSON of ``valvetrain/derived``)."""
        d = dict(derived or {})
        if isinstance(d.get("derived"), Mapping):  # tolerate {"derived": {...}, ...}
            d = {**d, **d["derived"]}
        self.derived = d
        self._update_targets()

    def set_cam_orders(self, amplitudes: Sequence[float] | np.ndarray | None, source: str = "") -> None:
        """Cam-order amplitudes A_k [m/rad²] of the kinematic valve acceleration (k = 1..len), see
        :mod:`valvetrain_twin.monitor.harmonics`; resonances are then flagged only for orders with
        A_k >= ``harmonic_min_fraction`` · max A. ``None``: unknown, every order is flagged."""
        cyc = self.cycles
        if amplitudes is None:
            cyc.cam_orders = cyc.cam_relative = None
            self.cam_orders_source = source or "unknown"
            return
        a = np.asarray(amplitudes, dtype=np.float64).ravel()
        if a.size == 0 or not np.all(np.isfinite(a)) or np.any(a < 0) or not a.max() > 0:
            raise InputError("cam-order amplitudes must be finite, >= 0 and not all 0",
                             f"got {a.size} values")
        cyc.cam_orders = a.copy()
        cyc.cam_relative = a / a.max()
        self.cam_orders_source = source or "given"

    def effective(self) -> dict[str, Any]:
        """The configuration in effect, JSON-able: what monitor_node latches on
        ``valvetrain/monitor_params`` so that ``analyze`` reruns the recording with exactly it."""
        Om, src = self.omega_source()
        co = self.cycles.cam_orders
        return {
            "params": self.config.to_params(),
            "omega_n_rad_s": Om if math.isfinite(Om) else None, "omega_source": src,
            "surge_hz": (self.cycles.surge_rad_s / TWO_PI) if math.isfinite(self.cycles.surge_rad_s) else None,
            "cam_orders": {"amplitude_m_rad2": [float(x) for x in co] if co is not None else None,
                           "source": self.cam_orders_source},
        }

    def reconfigure(self, config: MonitorConfig) -> None:
        """New thresholds from the next block on; tracking state (open events, cycle) is kept."""
        self.config = config
        for det in self.detectors:
            det.cfg = config
        self._update_targets()

    def _num(self, key: str) -> float:
        try:
            v = float(self.derived.get(key, math.nan))
        except (TypeError, ValueError):
            return math.nan
        return v if math.isfinite(v) and v > 0 else math.nan

    @property
    def last_time(self) -> float:
        """Stamp of the newest sample fed [s] (NaN before the first)."""
        return float(self._last.get("time", math.nan))

    @property
    def surge_hz(self) -> float:
        """Spring surge frequency in use [Hz] (NaN when unknown)."""
        return self.cycles.surge_rad_s / TWO_PI

    def omega_source(self) -> tuple[float, str]:
        """(Ω [rad/s], where it came from: 'param' | 'derived' | 'estimate' | 'none')."""
        cfg = self.config
        param = cfg.omega_n if cfg.omega_n > 0 else math.nan
        der = self._num("omega_n_rad_s")
        est = self.cycles.omega_estimate
        src = cfg.omega_source
        if src == "param":
            return param, "param" if math.isfinite(param) else "none"
        if src == "derived":
            return der, "derived" if math.isfinite(der) else "none"
        if src == "estimate":
            return est, "estimate" if math.isfinite(est) else "none"
        for v, name in ((param, "param"), (der, "derived"), (est, "estimate")):
            if math.isfinite(v):
                return v, name
        return math.nan, "none"

    def _update_targets(self) -> None:
        cfg = self.config
        self.cycles.omega_n = self.omega_source()[0]
        fs = cfg.surge_hz if cfg.surge_hz > 0 else self._num("surge_hz")
        self.cycles.surge_rad_s = TWO_PI * fs if math.isfinite(fs) else math.nan
        src = cfg.omega_source
        self.cycles.run_estimator = src == "estimate" or src == "auto"

    # ------------------------------------------------------------------ input
    def _colmap(self, names: tuple[str, ...]) -> dict[str, int | None]:
        m = self._colmap_cache.get(names)
        if m is None:
            idx = {n: i for i, n in enumerate(names)}
            m = {f: idx.get(ch) for f, ch in SEGMENT_CHANNELS.items()}
            if m["theta"] is None:
                raise InputError("sample block has no 'cam_angle' channel",
                                 f"channels given: {', '.join(names) or '(none)'}")
            self._colmap_cache[names] = m
            self._present[names] = frozenset(f for f, i in m.items() if i is not None)
        return m

    def feed(self, block: np.ndarray | Sequence[Sequence[float]], channels: Any = CHANNELS) -> list[Event]:
        """Process one block (n × C array, columns named by ``channels``); return the events it completed.

        ``channels``: (name, unit) pairs, names, or a ``layout.dim[1]`` label. Rows with a non-finite cam
        angle are dropped; a step back in cam angle or a gap > ``max_gap`` restarts the tracking.
        """
        names = _names(channels)
        a = np.asarray(block, dtype=np.float64)
        if a.ndim == 1 and a.size == 0:
            a = a.reshape(0, len(names))
        if a.ndim != 2 or a.shape[1] != len(names):
            raise InputError(f"sample block of shape {a.shape} does not match {len(names)} channels",
                             "rows = samples, columns = the channels of the block's layout")
        if self.clock is not None:
            self._last_feed_wall = self.clock()
        self.n_blocks += 1
        m = self._colmap(names)
        n = a.shape[0]
        nan = np.full(n, np.nan) if None in m.values() else _EMPTY   # (only a block missing a channel needs it)
        cols: dict[str, np.ndarray] = {f: (a[:, i] if i is not None else nan) for f, i in m.items()}
        if m["time"] is None:
            cols["time"] = np.zeros(n)
        good = np.isfinite(cols["theta"])
        if not good.all():
            self.n_bad_samples += int((~good).sum())
            cols = {f: v[good] for f, v in cols.items()}
        seg = Segment(**cols, present=self._present[names])
        n = len(seg)
        if n == 0:
            return []
        self.n_samples += n
        # split at discontinuities (step back or a gap), including against the previous block
        th = seg.theta
        prev = self._last_theta
        # (a[1:] - a[:-1], np.diff's own arithmetic, and .nonzero() for flatnonzero: the same numbers without
        # their Python wrappers, ~2 µs each; monitor_node in camshaft mode runs this 12 times a block)
        if prev is not None:
            x = np.concatenate(([prev], th))
            steps = x[1:] - x[:-1]
        else:
            steps = np.concatenate(([0.0], th[1:] - th[:-1]))
        bad = (steps <= 0.0) | (steps > self.config.max_gap)
        if prev is None:
            bad[0] = False
        cuts = bad.nonzero()[0]
        out: list[Event] = []
        bounds = [0, *[int(c) for c in cuts if c > 0], n]
        if cuts.size and cuts[0] == 0:
            self._discontinuity()
        for k, (s, e) in enumerate(zip(bounds[:-1], bounds[1:])):
            if k > 0:
                self._discontinuity()
            out.extend(self._process(seg.slice(s, e)))
        self._last_theta = float(th[-1])
        return out

    def _discontinuity(self) -> None:
        self.n_discontinuities += 1
        for det in self.detectors:
            det.reset()

    def _process(self, seg: Segment) -> list[Event]:
        if len(seg) == 0:
            return []
        evs: list[Event] = []
        for det in self.detectors:
            evs.extend(det.feed(seg))
        if len(evs) > 1:
            evs.sort(key=lambda e: (e.time_start_s, e.cam_start_rad))
        self._take(evs)
        i = -1
        self._last = dict(time=float(seg.time[i]), theta=float(seg.theta[i]), omega=float(seg.omega[i]))
        return evs

    def _take(self, evs: list[Event]) -> None:
        for e in evs:
            self.counts[e.kind] = self.counts.get(e.kind, 0) + 1
        if self.keep_events:
            self.events.extend(evs)

    def finish(self) -> list[Event]:
        """End of a recording: close what is still open (a float; offline analysis)."""
        evs: list[Event] = []
        for det in self.detectors:
            evs.extend(det.finish())
        self._take(evs)
        return evs

    # ------------------------------------------------------------------ verdict
    def level(self, now: float | None = None) -> str:
        """The level of :meth:`status` (OK / WARN / ERROR / STALE) without building its key-values and
        message: what monitor_node asks after every block (status() costs ~50 µs of formatting)."""
        cfg = self.config
        if self.clock is not None:
            t_now = self.clock() if now is None else now
            if self._last_feed_wall is None or t_now - self._last_feed_wall > cfg.stale_timeout:
                return "STALE"
        t_last = self._last.get("time", math.nan)
        worst = "OK"
        for det in self.detectors:
            lv = det.level(t_last)
            if lv == "ERROR":
                return "ERROR"
            if lv == "WARN":
                worst = lv
        if worst == "WARN":
            return worst
        _w, _Om, _src, ratio = self._speed_ratio()
        return "WARN" if math.isfinite(ratio) and ratio < cfg.omega_ratio_min else "OK"

    def _speed_ratio(self) -> tuple[float, float, str, float]:
        """(cam speed ω of the last cycle, else of the last sample [rad/s], Ω [rad/s], Ω's source, Ω/ω)."""
        cyc = self.cycles.last
        w = cyc.get("omega", math.nan) if cyc else math.nan
        if not math.isfinite(w):
            w = self._last.get("omega", math.nan)
        Om, src = self.omega_source()
        return w, Om, src, (Om / w if (Om > 0 and w > 0) else math.nan)

    def _speed_values(self, w: float, Om: float, src: str, ratio: float) -> tuple[dict[str, str], str]:
        """The status key-values of the speeds (ω, Ω, surge, Ω/ω, δ_d) and the δ_d note ('' when none)."""
        cfg = self.config
        dd = delta_d(w, Om)
        vals = {"engine speed [rpm]": fmt_value(cam_rad_s_to_engine_rpm(w), "{:.1f}"),
                "cam speed [rad/s]": fmt_value(w, "{:.2f}"),
                "Omega [rad/s]": fmt_value(Om, "{:.1f}") + f" ({src})",
                "f_n [Hz]": fmt_value(Om / TWO_PI if math.isfinite(Om) else math.nan, "{:.1f}"),
                "surge [Hz]": fmt_value(self.surge_hz, "{:.1f}"),
                "Omega/omega": fmt_value(ratio, "{:.2f}") + f" (min {cfg.omega_ratio_min:g})",
                "delta_d = (omega/Omega)^2": fmt_value(dd, "{:.3e}") + f" (note above {cfg.delta_d_limit:g})"}
        note = (f"note: delta_d = {dd:.2e} above {cfg.delta_d_limit:g} (cam law adequacy, not an alarm)"
                if math.isfinite(dd) and dd > cfg.delta_d_limit else "")
        vals["note"] = note[len("note: "):] if note else "none"
        if self.cycles.run_estimator:
            vals["Omega estimate [rad/s]"] = fmt_value(self.cycles.omega_estimate, "{:.1f}")
        return vals, note

    def status(self, now: float | None = None) -> Status:
        """Current verdict. ``now``: wall-clock time (defaults to ``clock()``) for the STALE check.

        Levels (docs/alarms.md): ERROR while a float is open or for ``event_hold`` after a float or
        bounce; WARN while a spring resonance band is active or Ω/ω < ``omega_ratio_min``; STALE when
        the input stopped; else OK. δ_d > ``delta_d_limit`` is a note (key ``note`` and the OK
        message), never a level of its own.
        """
        cfg = self.config
        w, Om, src, ratio = self._speed_ratio()
        vals, note = self._speed_values(w, Om, src, ratio)
        for k, n in self.counts.items():
            vals[f"{k} events"] = str(n)
        t_last = self._last.get("time", math.nan)
        parts = [det.status(t_last) for det in self.detectors]
        for p in parts:
            vals.update(p.values)
        vals["samples"] = str(self.n_samples)
        vals["blocks"] = str(self.n_blocks)
        if self.n_bad_samples or self.n_discontinuities:
            vals["dropped samples"] = str(self.n_bad_samples)
            vals["discontinuities"] = str(self.n_discontinuities)
        # STALE
        if self.clock is not None:
            t_now = self.clock() if now is None else now
            if self._last_feed_wall is None:
                vals["input age [s]"] = "never"
                return Status("STALE", "no sample blocks received yet", vals)
            age = t_now - self._last_feed_wall
            vals["input age [s]"] = f"{age:.2f}"
            if age > cfg.stale_timeout:
                return Status("STALE", f"no sample blocks for {age:.2f} s (timeout {cfg.stale_timeout:g} s)", vals)
        # ERROR names its first cause in precedence order (a float outranks a bounce); WARN every cause
        errors = next(([r for r in p.reasons[:1]] for p in parts if p.level == "ERROR"), [])
        warns = [r for p in parts if p.level == "WARN" for r in p.reasons]
        if math.isfinite(ratio) and ratio < cfg.omega_ratio_min:
            warns.append(f"Omega/omega = {ratio:.2f} below {cfg.omega_ratio_min:g}")
        # delta_d above its limit is a note on the cam law's adequacy (paper eq. 9: the kinematic law no
        # longer describes the motion well; the dynamic response matters), not a state to act on: it
        # stays OK (docs/alarms.md)
        if errors:
            return Status("ERROR", "; ".join(errors + warns), vals)
        if warns:
            return Status("WARN", "; ".join(warns), vals)
        tail = f"; {note}" if note else ""
        if not math.isfinite(Om):
            return Status("OK", "no float or bounce; Omega unknown (resonance check off)" + tail, vals)
        return Status("OK", "no float, bounce or resonance" + tail, vals)


def monitor_recording(samples: np.ndarray, channels: Any = CHANNELS, config: MonitorConfig | None = None,
                      derived: Mapping[str, Any] | None = None) -> tuple[list[Event], Status]:
    """Run the monitor over a whole recording at once (offline): (events incl. a final open float, status)."""
    mon = StreamMonitor(config, derived=derived, clock=None)
    events = mon.feed(samples, channels)
    events += mon.finish()
    return events, mon.status()


def feed_blocks(mon: StreamMonitor, blocks: Iterable[np.ndarray], channels: Any = CHANNELS) -> list[Event]:
    """Feed many blocks; return all events in order."""
    out: list[Event] = []
    for b in blocks:
        out.extend(mon.feed(b, channels))
    return out
