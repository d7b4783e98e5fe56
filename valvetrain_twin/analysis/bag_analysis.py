"""Offline analysis of a recording of the twin's topics (its own bag, or a bench bag with the same topics).

Pipeline (:func:`analyze_bag`):

1. :func:`load_bag` reads the bag with :class:`~valvetrain_twin.record.bag.BagReader` (recovering a
   killed or cut one): sample blocks -> one (N, C) array in cam-angle order, the sim's derived
   quantities, the events the live monitor published, the crank speed trace.
2. :func:`per_cycle` folds the samples into per-cycle arrays against cam angle mod 2π
   (cycle k = floor(θ / 2π), bin = round((θ − 2πk) / Δθ)), one row per cam revolution.
3. The same :class:`~valvetrain_twin.monitor.StreamMonitor` as the live ``monitor_node`` is fed the
   blocks one by one (``clock=None``: no STALE offline), then ``finish()`` closes an open float.
4. Peaks per cycle, the separation (float) speed if crossed, cam-harmonic orders of the acceleration
   (FFT over each complete cycle against cam angle: order n = n per cam revolution), and the
   comparison with the live events.

Everything here is ROS-free (numpy; rosbags for reading).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..contract import (CAMSHAFT_CHANNELS, CAMSHAFT_SAMPLES, CHANNEL_INDEX, CHANNEL_NAMES, CHANNELS, CRANK_TOPICS,
                        DIAGNOSTICS_TOPIC, TOPICS, parse_channel_label, parse_crank_batch)
from ..errors import BagError
from ..units import cam_rad_s_to_engine_rpm

TWO_PI = 2.0 * math.pi
CI = CHANNEL_INDEX


def _match(name: str, topic: str) -> bool:
    """Bag topic ``name`` is the contract topic ``topic`` (any namespace: '/bench1/crank_angle')."""
    n, topic = name.lstrip("/"), topic.lstrip("/")
    return n == topic or n.endswith("/" + topic)


@dataclass
class BagData:
    """What :func:`load_bag` read. ``samples``: (N, len(CHANNELS)) in contract column order, NaN for
    channels the bag does not carry; ``blocks``: row ranges of the original blocks."""

    path: Path
    samples: np.ndarray
    blocks: list[tuple[int, int]]
    derived: dict
    live_events: list[dict]
    diagnostics: list[tuple[float, str, str]]     # (t [s], level, message) of the twin's monitor
    crank: np.ndarray                             # (M, 3): t [s], crank angle [rad], crank speed [rad/s]
    topics: dict[str, tuple[str, int]]            # bag topic -> (type, count)
    channels_present: list[str]
    warnings: list[str] = field(default_factory=list)
    recovered: bool = False
    start_ns: int = 0
    #: (index of the first sample block after it, JSON) of each ``valvetrain/monitor_params`` message:
    #: the live monitor's effective configuration, in recorded order
    monitor_params: list[tuple[int, dict]] = field(default_factory=list)
    #: the last key-values of each ``diagnostics`` status in the bag, by status name, with its bag
    #: time [s]: the publishers' own counts (crank_publisher ``published``, sim_node ``blocks_published``,
    #: the monitor's ``events published``), compared with the bag by :func:`completeness`
    status_values: dict[str, tuple[float, dict]] = field(default_factory=dict)
    #: ``custom_data`` of the bag's metadata (the recorder's ``recorder_stats``)
    custom_data: dict[str, str] = field(default_factory=dict)
    #: the ``camshaft/samples`` of sim_node's camshaft mode, when the bag holds them (None: not)
    camshaft: "CamshaftSamples | None" = None

    def block_arrays(self):
        for a, b in self.blocks:
            yield self.samples[a:b]


@dataclass
class CamshaftSamples:
    """The ``camshaft/samples`` blocks of a bag: ``samples`` (L, N, len(CAMSHAFT_CHANNELS)) in contract
    column order (NaN for channels the bag does not carry), lobe j's rows in cam-angle order; ``blocks``:
    row ranges of the recorded messages (the same for every lobe)."""

    lobes: list[str]
    samples: np.ndarray
    blocks: list[tuple[int, int]]
    channels_present: list[str]


#: column of each camshaft channel in :attr:`CamshaftSamples.samples`
CAM_CI = {n: i for i, (n, _u) in enumerate(CAMSHAFT_CHANNELS)}


def load_bag(path: str | Path) -> BagData:
    """Read the twin's topics from a bag (see module docstring). Raises BagError when the bag holds
    nothing the analysis can use; otherwise missing/unknown topics are warnings."""
    from ..record.bag import BagReader

    reader = BagReader(path)
    want = {t.name: t for t in TOPICS}
    topics = {n: (ti.msgtype, ti.count) for n, ti in reader.topics.items()}
    warnings = list(reader.warnings)
    role: dict[str, str] = {}
    for tname, (typ, _cnt) in topics.items():
        for t in TOPICS:
            if _match(tname, t.name):
                if typ != t.type:
                    warnings.append(f"topic {tname!r} has type {typ!r}, expected {t.type!r}: skipped")
                else:
                    role[tname] = t.name
                break
    found = set(role.values())
    if "valvetrain/samples" not in found and CAMSHAFT_SAMPLES not in found:
        warnings.append(f"topic 'valvetrain/samples' ({want['valvetrain/samples'].type}) is missing from the bag")
    if not found & set(CRANK_TOPICS):
        warnings.append("no crank readings in the bag (topic 'crank_angle', sensor_msgs/msg/JointState, or "
                        "'crank_readings', std_msgs/msg/Float64MultiArray)")
    if not role:
        typed = [w for w in warnings if " has type " in w]
        raise BagError(f"bag {str(path)!r} has none of the twin's topics (it has: {', '.join(topics) or 'none'}"
                       + (f"; {'; '.join(typed)}" if typed else "") + ")",
                       "record the twin with `valvetrain-twin record`, or a bench with the same topic names")
    rows: list[np.ndarray] = []
    blocks: list[tuple[int, int]] = []
    present: set[str] = set()
    derived: dict = {}
    live: list[dict] = []
    mparams: list[tuple[int, dict]] = []
    diags: list[tuple[float, str, str]] = []
    status_values: dict[str, tuple[float, dict]] = {}
    crank: list[tuple[float, float, float]] = []
    crank_bad, crank_why = 0, ""
    n = 0
    layouts_bad = 0
    colmaps: dict[str, list[tuple[int, int]]] = {}
    cam_rows: list[np.ndarray] = []
    cam_blocks: list[tuple[int, int]] = []
    cam_lobes: list[str] | None = None
    cam_present: set[str] = set()
    cam_bad, cam_n = 0, 0
    start_ns = None
    for topic, _typ, t_ns, msg in reader.messages(list(role)):
        start_ns = t_ns if start_ns is None else start_ns
        r = role[topic]
        if r == "valvetrain/samples":
            dims = list(msg.layout.dim)
            if len(dims) != 2:
                layouts_bad += 1
                continue
            nn, c = int(dims[0].size), int(dims[1].size)
            label = dims[1].label
            cm = colmaps.get(label)
            if cm is None:
                names = [x for x, _ in parse_channel_label(label)]
                cm = [(j, CI[nm]) for j, nm in enumerate(names) if nm in CI]
                colmaps[label] = cm
                present.update(CHANNEL_NAMES[k] for _, k in cm)
            data = np.asarray(msg.data, dtype=np.float64)
            off = int(msg.layout.data_offset)
            if data.size < off + nn * c or len(parse_channel_label(label)) != c:
                layouts_bad += 1
                continue
            a = data[off:off + nn * c].reshape(nn, c)
            if [k for _, k in cm] == list(range(len(CHANNELS))) and c == len(CHANNELS):
                b = a.copy()
            else:
                b = np.full((nn, len(CHANNELS)), np.nan)
                for j, k in cm:
                    b[:, k] = a[:, j]
            rows.append(b)
            blocks.append((n, n + nn))
            n += nn
        elif r == CAMSHAFT_SAMPLES:
            dims = list(msg.layout.dim)
            if len(dims) != 3:
                cam_bad += 1
                continue
            L, nn, c = int(dims[0].size), int(dims[1].size), int(dims[2].size)
            names_l = [x.strip() for x in dims[0].label.split(",") if x.strip()]
            label = dims[2].label
            chans = [x for x, _ in parse_channel_label(label)]
            data = np.asarray(msg.data, dtype=np.float64)
            off = int(msg.layout.data_offset)
            if len(names_l) != L or len(chans) != c or data.size < off + L * nn * c:
                cam_bad += 1
                continue
            if cam_lobes is None:
                cam_lobes = names_l
            if names_l != cam_lobes:   # the same camshaft throughout (sim_node cannot change it at runtime)
                cam_bad += 1
                continue
            a3 = data[off:off + L * nn * c].reshape(L, nn, c)
            cm = [(j, CAM_CI[nm]) for j, nm in enumerate(chans) if nm in CAM_CI]
            cam_present.update(nm for nm in chans if nm in CAM_CI)
            b = np.full((L, nn, len(CAMSHAFT_CHANNELS)), np.nan)
            for j, k in cm:
                b[:, :, k] = a3[:, :, j]
            cam_rows.append(b)
            cam_blocks.append((cam_n, cam_n + nn))
            cam_n += nn
        elif r == "valvetrain/derived":
            try:
                derived = json.loads(msg.data)
            except ValueError:
                warnings.append("valvetrain/derived holds malformed JSON: ignored")
        elif r == "valvetrain/monitor_params":
            try:
                mp = json.loads(msg.data)
                if not isinstance(mp, dict) or not isinstance(mp.get("params"), dict):
                    raise ValueError("no 'params' mapping")
                mparams.append((len(blocks), mp))
            except ValueError as exc:
                warnings.append(f"a valvetrain/monitor_params message is not usable ({exc}): ignored")
        elif r == "valvetrain/events":
            try:
                live.append(json.loads(msg.data))
            except ValueError:
                warnings.append("a valvetrain/events message holds malformed JSON: ignored")
        elif r == DIAGNOSTICS_TOPIC:
            for st in msg.status:
                lv = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                diags.append((t_ns * 1e-9, {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}.get(lv, str(lv)),
                              f"{st.name}: {st.message}"))
                if len(st.values):
                    status_values[st.name] = (t_ns * 1e-9, {kv.key: kv.value for kv in st.values})
        elif r == "crank_angle":
            try:
                i = list(msg.name).index("crankshaft") if len(msg.name) else 0
                st = msg.header.stamp
                crank.append((st.sec + 1e-9 * st.nanosec, float(msg.position[i]),
                              float(msg.velocity[i]) if len(msg.velocity) > i else math.nan))
            except (ValueError, IndexError):
                pass
        elif r == "crank_readings":
            try:
                crank.extend(map(tuple, parse_crank_batch(msg).tolist()))
            except ValueError as exc:
                crank_bad += 1
                crank_why = str(exc)
    if crank_bad:
        warnings.append(f"{crank_bad} crank_readings message(s) with a layout that does not match their data "
                        f"({crank_why}): skipped")
    warnings.extend(w for w in reader.warnings if w not in warnings)
    if layouts_bad:
        warnings.append(f"{layouts_bad} sample blocks with a layout that does not match their data: skipped")
    if cam_bad:
        warnings.append(f"{cam_bad} camshaft blocks with a layout that does not match their data (or other lobes "
                        "than the first block's): skipped")
    cams = None
    if cam_rows and cam_lobes is not None:
        cams = CamshaftSamples(cam_lobes, np.concatenate(cam_rows, axis=1), cam_blocks,
                               [n for n, _u in CAMSHAFT_CHANNELS if n in cam_present])
        th = cams.samples[0, :, CAM_CI["cam_angle"]]
        back = np.flatnonzero(np.diff(th) <= 0)
        if back.size:
            warnings.append(f"{back.size} steps back or repeats in cam angle of the camshaft blocks (replayed / "
                            "restarted stream); the monitors treat them as discontinuities")
    samples = np.vstack(rows) if rows else np.zeros((0, len(CHANNELS)))
    if samples.size:
        th = samples[:, CI["cam_angle"]]
        back = np.flatnonzero(np.diff(th) <= 0)
        if back.size:
            warnings.append(f"{back.size} steps back or repeats in cam angle (replayed / restarted stream); "
                            "the monitor treats them as discontinuities")
    reader.close()
    return BagData(Path(path), samples, blocks, derived, live, diags,
                   np.array(crank, dtype=float).reshape(-1, 3), topics, sorted(present), warnings,
                   reader.recovered, start_ns or 0, mparams, status_values, dict(reader.custom_data), cams)


# --------------------------------------------------------------------------- per-cycle arrays

@dataclass
class Cycles:
    """Samples folded per cam revolution: ``data[name]`` is (n_cycles, n_bins) against ``angle``
    [rad, 0..2π) (NaN where a cycle has no sample); ``index``: cycle numbers floor(θ/2π);
    ``speed_rpm``: mean engine speed per cycle; ``complete``: ≥ 95 % of the bins filled."""

    angle: np.ndarray
    spacing: float
    index: np.ndarray
    speed_rpm: np.ndarray
    complete: np.ndarray
    data: dict[str, np.ndarray]


def per_cycle(samples: np.ndarray, channels: Sequence[str] = CHANNEL_NAMES) -> Cycles:
    """Fold (N, C) samples into per-cycle arrays (see :class:`Cycles`). The spacing Δθ is the median
    step of the cam angle; samples of a replayed stream (θ going back) land in their own cycle bins."""
    if samples.shape[0] < 2:
        raise BagError("too few samples to fold into cam cycles (need at least 2)")
    th = samples[:, CI["cam_angle"]]
    d = np.diff(th)
    d = d[d > 0]
    if d.size == 0:
        raise BagError("cam angle never increases in the recording: cannot fold into cycles")
    spacing = float(np.median(d))
    n_bins = max(1, int(round(TWO_PI / spacing)))
    spacing = TWO_PI / n_bins
    cyc = np.floor(th / TWO_PI + 1e-12).astype(np.int64)
    b = np.rint((th - cyc * TWO_PI) / spacing).astype(np.int64)
    wrap = b >= n_bins
    cyc[wrap] += 1
    b[wrap] -= n_bins
    uniq, row = np.unique(cyc, return_inverse=True)
    out = {}
    for name in channels:
        arr = np.full((uniq.size, n_bins), np.nan)
        arr[row, b] = samples[:, CI[name]]
        out[name] = arr
    filled = np.isfinite(out["cam_angle"]).sum(axis=1)
    with np.errstate(invalid="ignore"):
        w = np.nanmean(out["cam_speed"], axis=1) if np.isfinite(out["cam_speed"]).any() else np.full(uniq.size, np.nan)
    return Cycles(np.arange(n_bins) * spacing, spacing, uniq, cam_rad_s_to_engine_rpm(w), filled >= 0.95 * n_bins, out)


def _nanmax(a, axis=1):
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(a).any(axis=axis)
        r = np.full(a.shape[0], np.nan)
        r[ok] = np.nanmax(a[ok], axis=axis)
        return r


def _nanmin(a, axis=1):
    return -_nanmax(-a, axis)


def cycle_peaks(c: Cycles) -> list[dict]:
    """Per cycle: speed, max lift [mm], max |velocity| [m/s], min/max acceleration [m/s²], min/max
    contact force [N], max seat force [N], samples with contact lost, and completeness."""
    d = c.data
    cols = {
        "max_lift_mm": _nanmax(d["valve_lift"]) * 1e3,
        "max_velocity_m_s": _nanmax(np.abs(d["valve_velocity"])),
        "max_acceleration_m_s2": _nanmax(d["valve_acceleration"]),
        "min_acceleration_m_s2": _nanmin(d["valve_acceleration"]),
        "max_contact_force_n": _nanmax(d["contact_force"]),
        "min_contact_force_open_n": _nanmin(np.where(d["kinematic_lift"] > 1e-5, d["contact_force"], np.nan)),
        "max_seat_force_n": _nanmax(d["seat_force"]),
        "contact_lost_samples": np.nansum(d["contact_lost"] > 0.5, axis=1),
    }
    out = []
    for i, k in enumerate(c.index):
        row: dict[str, Any] = {"cycle": int(k), "speed_rpm": float(c.speed_rpm[i]), "complete": bool(c.complete[i])}
        for key, v in cols.items():
            x = float(v[i])
            row[key] = int(x) if key == "contact_lost_samples" else (x if math.isfinite(x) else None)
        out.append(row)
    return out


def harmonic_orders(c: Cycles, channel: str = "valve_acceleration", n_orders: int = 40) -> dict:
    """Cam-harmonic content of ``channel`` per complete cycle: amplitude of order n (n per cam
    revolution) from the FFT over the cycle against cam angle (a uniform angle grid, so the orders
    are exact whatever the speed). Acceleration is divided by ω² (-> m/rad², the cam-law derivative
    x'', comparable across speeds). Returns orders, per-cycle amplitudes and the speeds."""
    ok = c.complete & np.isfinite(c.data[channel]).any(axis=1)
    if not ok.any():
        return {"orders": [], "amplitude": [], "speed_rpm": [], "unit": ""}
    x = c.data[channel][ok].copy()
    unit = "m/rad^2" if channel == "valve_acceleration" else ""
    if channel == "valve_acceleration":
        w = np.nanmean(c.data["cam_speed"][ok], axis=1)
        x = x / (w[:, None] ** 2)
    # fill the few missing bins by interpolation along the cycle
    for r in x:
        bad = ~np.isfinite(r)
        if bad.any():
            idx = np.arange(r.size)
            r[bad] = np.interp(idx[bad], idx[~bad], r[~bad], period=r.size)
    spec = np.abs(np.fft.rfft(x, axis=1)) * 2.0 / x.shape[1]
    n = min(n_orders, spec.shape[1] - 1)
    return {"orders": list(range(1, n + 1)), "amplitude": spec[:, 1:n + 1], "speed_rpm": c.speed_rpm[ok], "unit": unit}


def separation_speed(peaks: list[dict], events: list[dict]) -> dict:
    """The engine speed at which the follower separates from the cam while it lifts (valve float):
    the lowest speed of a cycle with a float event of the monitor, and the highest speed of a complete
    cycle below it without one; ``crossed`` when both are in the recording. (The raw ``contact_lost``
    channel is not used: it is also set while the valve bounces on its seat with the cam closed.)"""
    float_cycles = {e["cycle"] for e in events if e.get("kind") == "float" and e.get("cycle") is not None}
    sp_float = [p["speed_rpm"] for p in peaks if p["cycle"] in float_cycles and math.isfinite(p["speed_rpm"])]
    if not sp_float:
        clean = [p["speed_rpm"] for p in peaks if math.isfinite(p["speed_rpm"])]
        return {"crossed": False, "float_seen": False, "max_speed_without_float_rpm": max(clean) if clean else None}
    lo = min(sp_float)
    below = [p["speed_rpm"] for p in peaks if p["complete"] and p["cycle"] not in float_cycles
             and math.isfinite(p["speed_rpm"]) and p["speed_rpm"] < lo]
    return {"crossed": bool(below), "float_seen": True, "first_float_rpm": lo,
            "max_speed_without_float_below_rpm": max(below) if below else None,
            "separation_speed_rpm": (0.5 * (lo + max(below))) if below else None}


# --------------------------------------------------------------------------------- the monitor

def _recorded_config(mp: dict, path: str):
    from ..monitor import PARAMS, MonitorConfig

    params = {k: v for k, v in mp["params"].items() if k in PARAMS}   # keys of a newer/older build: dropped
    return MonitorConfig.from_params(params, path=path)


def _cam_orders_of(mp: dict | None) -> tuple[list[float] | None, str]:
    co = (mp or {}).get("cam_orders") or {}
    amps = co.get("amplitude_m_rad2")
    return (list(map(float, amps)), str(co.get("source", "?"))) if amps else (None, "")


def monitor_setup(bag: BagData, config=None, orders_cache: dict | None = None, recorded_orders: bool = True) -> dict:
    """How :func:`run_monitor` configures the monitor before the first block: ``source`` 'recorded'
    (the live monitor's ``valvetrain/monitor_params`` recorded before the first sample block, the
    last one winning), 'override' (``config`` given, e.g. ``--monitor-params``) or 'defaults'; the
    thresholds in edge units; the cam-order amplitudes and where they come from (recorded, else
    computed from the bag's derived quantities, else unknown = orders unweighted); ``later``: the
    recorded messages to apply at their block index (runtime changes of the live monitor).
    ``recorded_orders`` False: the recorded cam orders are not used (a camshaft lobe's are its own
    valvetrain's, from its derived quantities); ``orders_cache``: (config, valve, overrides) -> the
    computed orders, shared between calls (the lobes of a camshaft share few valvetrains)."""
    from ..monitor import MonitorConfig

    early = [mp for i, mp in bag.monitor_params if i <= 0]
    later = [(i, mp) for i, mp in bag.monitor_params if i > 0]
    rec = early[-1] if early else (later[0][1] if later else None)
    if config is not None:
        src, cfg, later = "override", config, []
    elif rec is not None:
        src, cfg = "recorded", _recorded_config(rec, "valvetrain/monitor_params")
    else:
        src, cfg = "defaults", MonitorConfig()
    amps: Any = None
    co_src = ""
    for mp in (early or ([rec] if rec else [])) if recorded_orders else ():
        a, s_ = _cam_orders_of(mp)
        if a is not None:
            amps, co_src = a, f"recorded ({s_})"
    if amps is None:
        from ..monitor import cam_orders_from_derived

        d = bag.derived or {}
        key = (str(d.get("config_file")), str(d.get("valve")), str(d.get("overrides")))
        if orders_cache is not None and key in orders_cache:
            spec, why = orders_cache[key]
        else:
            spec, why = cam_orders_from_derived(bag.derived) if bag.derived else (None, "no derived quantities")
            if orders_cache is not None:
                orders_cache[key] = (spec, why)
        amps = None if spec is None else [float(x) for x in spec]
        co_src = (f"from the bag's derived quantities ({why})" if spec is not None
                  else f"unknown ({why}): orders unweighted")
    return {"source": src, "config": cfg, "params": cfg.to_params(), "runtime_changes": len(later), "later": later,
            "cam_orders": amps, "cam_orders_source": co_src}


def run_monitor(bag: BagData, config=None, setup: dict | None = None) -> tuple[list, Any]:
    """Feed the bag's blocks to a fresh StreamMonitor (the live monitor's code), in recorded order.

    Configuration (:func:`monitor_setup`): ``config`` when given, else the live monitor's recorded
    ``valvetrain/monitor_params`` (a later message applied from the block recorded after it, as the
    live node applied a runtime change), else the defaults. ``setup``: a :func:`monitor_setup` result to
    use instead."""
    from ..monitor import StreamMonitor

    setup = setup or monitor_setup(bag, config)
    mon = StreamMonitor(setup["config"], derived=bag.derived or None, clock=None)
    mon.set_cam_orders(setup["cam_orders"], setup["cam_orders_source"])
    later = list(setup["later"])
    events = []
    for i, blk in enumerate(bag.block_arrays()):
        while later and later[0][0] <= i:
            mp = later.pop(0)[1]
            mon.reconfigure(_recorded_config(mp, "valvetrain/monitor_params"))
            a, s_ = _cam_orders_of(mp)
            if a is not None:
                mon.set_cam_orders(a, f"recorded ({s_})")
        events.extend(mon.feed(blk, CHANNELS))
    events.extend(mon.finish())
    return events, mon.status()


def compare_events(live: list[dict], offline: list[dict], tol_rad: float = math.radians(0.5),
                   speed_tol_rpm: float = 1.0) -> dict:
    """Match each live event to an offline one: same kind, unwrapped cam-angle start and end each
    within ``tol_rad`` (one sample spacing), engine speed within ``speed_tol_rpm`` (and, for a
    resonance, the same order and target). Returns counts and the unmatched live events.
    sim_node's restart events (``kind: restart``) share the topic but are not monitor verdicts: they
    are counted apart (``restarts``), not matched."""
    restarts = [e for e in live if e.get("kind") == "restart"]
    live = [e for e in live if e.get("kind") != "restart"]
    used = set()
    unmatched = []
    by_kind: dict[Any, list[int]] = {}
    for j, o in enumerate(offline):
        by_kind.setdefault(o.get("kind"), []).append(j)
    for e in live:
        hit = None
        a0, a1, sp = e.get("cam_start_rad"), e.get("cam_end_rad"), e.get("speed_rpm")
        for j in by_kind.get(e.get("kind"), []):
            if j in used:
                continue
            o = offline[j]
            b0, b1, so = o.get("cam_start_rad"), o.get("cam_end_rad"), o.get("speed_rpm")
            if a0 is None or a1 is None or b0 is None or b1 is None:
                continue
            if abs(a0 - b0) > tol_rad or abs(a1 - b1) > tol_rad:
                continue
            if sp is not None and so is not None and abs(sp - so) > speed_tol_rpm:
                continue
            if e.get("kind") == "resonance" and (e.get("order"), e.get("target")) != (o.get("order"), o.get("target")):
                continue
            hit = j
            break
        if hit is None:
            unmatched.append(e)
        else:
            used.add(hit)
    return {"live": len(live), "offline": len(offline), "matched": len(live) - len(unmatched),
            "unmatched_live": unmatched, "offline_only": len(offline) - len(used), "restarts": len(restarts),
            "tolerance": {"cam_angle_deg": math.degrees(tol_rad), "speed_rpm": speed_tol_rpm}}


# --------------------------------------------------------------------------------- completeness

#: a stamp step longer than this many stamp periods is a gap in the crank stream (stamps on the
#: publisher's grid; stamps of an unknown publisher: 3 median steps, and no count of readings)
CRANK_GAP_PERIODS = 1.5
#: a cam-angle step between two blocks longer than this many spacings is a hole in the samples
HOLE_SPACINGS = 1.5


def _num(values: dict, key: str) -> float | None:
    try:
        v = float(values[key])
    except (KeyError, TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def publisher_counts(statuses: dict) -> dict:
    """What the twin's publishers say they published, from their own ``diagnostics`` key-values:
    ``crank`` (crank_publisher ``published``), ``crank_skipped`` / ``crank_dropped_on_purpose`` (readings it
    did not send: late beyond its catch-up / imperfections), ``crank_period_s`` (its stamp grid),
    ``crank_rate_hz`` / ``crank_achieved_hz``, ``blocks`` / ``samples`` (sim_node), ``restarts``
    (sim_node) and ``events`` (the monitor's ``events published``, its verdicts without sim_node's
    restarts). None where no status said it. ``statuses``: {name: (t, values)} (a bag's
    :attr:`BagData.status_values`) or {name: {"values": {...}}} (what the demo heard live)."""
    out: dict[str, float | None] = dict.fromkeys(
        ("crank", "crank_skipped", "crank_dropped_on_purpose", "crank_period_s", "crank_rate_hz", "crank_achieved_hz",
         "blocks", "samples", "restarts", "events"))
    for name, st in (statuses or {}).items():
        values = st[1] if isinstance(st, tuple) else (st or {}).get("values", {})
        if name.endswith("crank_publisher: output"):
            for k, key in (("crank", "published"), ("crank_skipped", "skipped_late"),
                           ("crank_dropped_on_purpose", "dropped_on_purpose"), ("crank_period_s", "stamp_period_s"),
                           ("crank_rate_hz", "rate_hz"), ("crank_achieved_hz", "achieved_rate_hz")):
                out[k] = _num(values, key)
        elif name.endswith("sim_node: dynamics"):
            out["blocks"], out["samples"] = _num(values, "blocks_published"), _num(values, "samples_published")
            out["restarts"] = _num(values, "restarts")
        elif "valvetrain monitor" in name or (name.endswith(": camshaft") and "lobes not OK" in values):
            # the single valve's status, or monitor_node's camshaft status (camshaft_mode: every lobe's events)
            out["events"] = _num(values, "events published")
    return {k: (int(v) if v is not None and k not in ("crank_period_s", "crank_rate_hz", "crank_achieved_hz") else v)
            for k, v in out.items()}


def _missing(published, recorded) -> int | None:
    """published − recorded; None when unknown, or when the count is older than the recording (a
    publisher's last report came before its last messages: fewer published than recorded)."""
    if published is None or int(published) < int(recorded):
        return None
    return int(published) - int(recorded)


def completeness(bag: BagData, spacing_rad: float | None = None, published: dict | None = None,
                 max_listed: int = 8) -> dict:
    """What of the published stream is in the bag, and where the rest is missing.

    * crank: stamp gaps longer than :data:`CRANK_GAP_PERIODS` stamp periods (crank_publisher stamps
      on a grid of ``stamp_period_s``, so a gap of n periods is n − 1 readings not recorded, unless
      the publisher itself counts them ``skipped_late`` / ``dropped_on_purpose``);
    * samples: holes in cam angle between consecutive blocks (samples are at uniform cam-angle
      spacing Δθ: a step of n Δθ is n − 1 samples missing), a hole that holds one of sim_node's
      restart events (``valvetrain/events``, ``kind: restart``, at ``cam_angle_rad``) being the
      restart's deliberate break, not a loss; also the samples between the first restart (the
      dynamics' start) and the first recorded block;
    * counts: recorded against what the publishers say they published (:func:`publisher_counts`,
      from the bag's diagnostics, or ``published`` — e.g. what the demo heard live — where given),
      the monitor's verdict events and sim_node's restarts apart; the recorder's own counts of
      messages it dropped or the middleware reported lost (``recorder_stats`` in the metadata).

    ``spacing_rad``: Δθ (default: the bag's derived ``spacing_rad``, else the median step).
    Returns a JSON-able dict with ``complete`` (nothing known to be missing) and ``lines`` (text)."""
    pub = publisher_counts(bag.status_values)
    for k, v in (published or {}).items():
        if v is not None:
            pub[k] = v
    out: dict[str, Any] = {"published": pub}

    # ---- crank readings: stamp gaps against the publisher's grid
    ct = bag.crank[:, 0] if bag.crank.size else np.zeros(0)
    n_crank = int(bag.crank.shape[0])   # readings, whether one (crank_angle) or several (crank_readings) a message
    d = np.diff(ct)
    grid = pub.get("crank_period_s")
    period = grid or (float(np.median(d[d > 0])) if (d > 0).any() else None)
    gaps = []
    if period and d.size:
        idx = np.flatnonzero(d > (CRANK_GAP_PERIODS if grid else 3.0) * period)
        n_miss = np.rint(d[idx] / period).astype(np.int64) - 1
        order = np.argsort(d[idx])[::-1]
        gaps = [{"at_s": float(ct[idx[j]] - ct[0]), "gap_ms": float(d[idx[j]] * 1e3),
                 "readings": int(n_miss[j]) if grid else None} for j in order]
    in_gaps = int(sum(g["readings"] or 0 for g in gaps))
    not_sent = int((pub.get("crank_skipped") or 0) + (pub.get("crank_dropped_on_purpose") or 0))
    out["crank"] = {"recorded": n_crank, "published": pub.get("crank"), "missing": _missing(pub.get("crank"), n_crank),
                    "stamp_period_s": period, "stamps_on_grid": bool(grid), "gaps": len(gaps),
                    "readings_in_gaps": in_gaps if grid else None,
                    "not_sent_by_publisher": not_sent, "largest_gaps": gaps[:max_listed]}

    # ---- sample blocks: holes in cam angle, restarts apart
    th = bag.samples[:, CI["cam_angle"]] if bag.samples.size else np.zeros(0)
    tt = bag.samples[:, CI["time"]] if bag.samples.size else np.zeros(0)
    sp = spacing_rad or float((bag.derived or {}).get("spacing_rad") or 0.0) or None
    if sp is None and th.size > 1:
        dd = np.diff(th)
        sp = float(np.median(dd[dd > 0])) if (dd > 0).any() else None
    restarts = [e for e in bag.live_events if e.get("kind") == "restart"]
    r_ang = np.array([float(e["cam_angle_rad"]) for e in restarts if e.get("cam_angle_rad") is not None])
    holes, breaks, backs = [], 0, 0
    before_first = 0
    if sp and bag.blocks:
        starts = np.array([th[a] for a, b in bag.blocks if b > a])
        ends = np.array([th[b - 1] for a, b in bag.blocks if b > a])
        t0s = np.array([tt[a] for a, b in bag.blocks if b > a])
        t_ref = float(tt[0])
        step = starts[1:] - ends[:-1]
        for i in np.flatnonzero((step > HOLE_SPACINGS * sp) | (step < -0.5 * sp)):
            a, b = float(ends[i]), float(starts[i + 1])
            lo_, hi_ = min(a, b) - 0.5 * sp, max(a, b) + 0.5 * sp
            if r_ang.size and np.any((r_ang >= lo_) & (r_ang <= hi_)):
                breaks += 1
            elif b < a:
                backs += 1
            else:
                holes.append({"cam_from_deg": math.degrees(a), "cam_to_deg": math.degrees(b),
                              "samples": int(round((b - a) / sp)) - 1, "at_s": float(t0s[i + 1] - t_ref)})
        if r_ang.size:  # the dynamics started at the first restart at or before the first block
            first = r_ang[r_ang <= starts[0] + 0.5 * sp]
            if first.size and starts[0] - first.max() > HOLE_SPACINGS * sp:
                before_first = int(round((starts[0] - first.max()) / sp)) - 1
    n_blocks, n_samples = len(bag.blocks), int(bag.samples.shape[0])
    miss_s = _missing(pub.get("samples"), n_samples)
    located = int(sum(h["samples"] for h in holes)) + before_first
    out["samples"] = {"blocks_recorded": n_blocks, "blocks_published": pub.get("blocks"),
                      "blocks_missing": _missing(pub.get("blocks"), n_blocks), "samples_recorded": n_samples,
                      "samples_published": pub.get("samples"), "samples_missing": miss_s, "spacing_deg":
                      math.degrees(sp) if sp else None, "holes": len(holes), "samples_in_holes": located - before_first,
                      "missing_before_first_block": before_first, "restart_breaks": breaks, "steps_back": backs,
                      "not_located": (max(0, miss_s - located) if miss_s is not None else None),
                      "largest_holes": sorted(holes, key=lambda h: -h["samples"])[:max_listed]}

    # ---- events: the monitor's verdicts and sim_node's restarts
    n_ev = sum(1 for e in bag.live_events if e.get("kind") != "restart")
    out["events"] = {"recorded": n_ev, "published": pub.get("events"), "missing": _missing(pub.get("events"), n_ev),
                     "restarts_recorded": len(restarts), "restarts_published": pub.get("restarts")}
    out["events"]["restarts_missing"] = _missing(pub.get("restarts"), out["events"]["restarts_recorded"])

    # ---- what the recorder itself counted
    rs = {}
    try:
        rs = json.loads(bag.custom_data.get("recorder_stats", "") or "{}")
    except ValueError:
        rs = {}
    out["recorder"] = {"dropped": int(sum((rs.get("dropped_queue_full") or {}).values())),
                       "lost_in_middleware": int(sum((rs.get("lost_in_middleware") or {}).values())),
                       "stats": rs or None}

    known = [out["crank"]["missing"], miss_s, out["samples"]["blocks_missing"], out["events"]["missing"],
             out["events"]["restarts_missing"]]
    problems = (bool(holes) or bool(before_first) or any(bool(m) for m in known)
                or bool(out["recorder"]["dropped"]) or bool(out["recorder"]["lost_in_middleware"]))
    # a count the bag cannot check: the topic was recorded but its publisher's count is not in the bag
    unchecked = [name for name, n, p in (("crank", n_crank, pub.get("crank")), ("samples", n_blocks, pub.get("blocks")),
                                         ("events", n_ev, pub.get("events"))) if n and p is None]
    out["unchecked"] = unchecked
    #: True: every published message is in the bag; False: some are missing (see lines); None: no hole
    #: found, but the publishers' counts to check against are not all in the bag
    out["complete"] = False if problems else (None if unchecked else True)
    out["lines"] = completeness_lines(out)
    return out


def _of(rec: int, pub) -> str:
    if pub is None:
        return f"{rec:,} (published: not reported)"
    if int(pub) < rec:
        return f"{rec:,} (the publisher's last count in the bag, {int(pub):,}, came before its last messages)"
    return f"{rec:,} of {int(pub):,}"


def completeness_lines(c: dict) -> list[str]:
    """The text of :func:`completeness` (shared by ``analyze`` and the demo's report)."""
    cr, sm, ev, rc = c["crank"], c["samples"], c["events"], c["recorder"]
    if c["complete"] is not False:
        parts = [f"crank readings {_of(cr['recorded'], cr['published'])}",
                 f"sample blocks {_of(sm['blocks_recorded'], sm['blocks_published'])}"
                 + (f" ({sm['samples_recorded']:,} samples)" if sm["samples_recorded"] else ""),
                 f"monitor events {_of(ev['recorded'], ev['published'])}"]
        if ev["restarts_recorded"] or ev["restarts_published"]:
            parts.append(f"restarts {_of(ev['restarts_recorded'], ev['restarts_published'])}")
        if c["complete"]:
            return ["recording: complete, nothing published is missing: " + "; ".join(parts)]
        return ["recording: no hole found, but not checked against the publishers' counts of "
                + ", ".join(c.get("unchecked") or []) + " (not in the bag): " + "; ".join(parts)
                + (f"; {cr['gaps']} crank stamp gap(s), the largest {cr['largest_gaps'][0]['gap_ms']:.0f} ms"
                   if cr["gaps"] else "")]
    L = ["recording: INCOMPLETE: what was published and is not in the bag:"]
    per = f"{cr['stamp_period_s'] * 1e3:.3g} ms" if cr.get("stamp_period_s") else "?"
    unexplained = (cr["readings_in_gaps"] or 0) > cr["not_sent_by_publisher"] if cr.get("stamps_on_grid") else cr["gaps"]
    if cr["missing"] or unexplained:
        txt = f"  crank: {_of(cr['recorded'], cr['published'])} readings recorded"
        if cr["missing"]:
            txt += f", {cr['missing']:,} missing"
        if cr["gaps"]:
            txt += (f"; {cr['gaps']} gap(s) in the stamps "
                    + (f"({per} grid, {cr['readings_in_gaps']:,} readings)" if cr.get("stamps_on_grid")
                       else f"(> 3 x the median step {per}; the publisher's grid is unknown)")
                    + ", the largest " + ", ".join(f"{g['gap_ms']:.0f} ms at {g['at_s']:.2f} s"
                                                   for g in cr["largest_gaps"][:4]))
        if cr["not_sent_by_publisher"]:
            txt += f"; {cr['not_sent_by_publisher']:,} not sent by the publisher itself (late or imperfections)"
        L.append(txt)
    elif cr["gaps"]:
        L.append(f"  crank: all {cr['recorded']:,} published readings recorded (its {cr['gaps']} stamp gap(s) are "
                 f"the {cr['not_sent_by_publisher']:,} readings the publisher did not send: late or imperfections)")
    if sm["samples_missing"] or sm["holes"] or sm["missing_before_first_block"] or sm["blocks_missing"]:
        txt = (f"  samples: {_of(sm['samples_recorded'], sm['samples_published'])} recorded"
               + (f" ({sm['blocks_missing']:,} of {sm['blocks_published']:,} blocks missing)" if sm["blocks_missing"] else ""))
        if sm["holes"]:
            txt += (f"; {sm['holes']} hole(s) in cam angle ({sm['samples_in_holes']:,} samples): "
                    + ", ".join(f"cam {h['cam_from_deg']:.1f}–{h['cam_to_deg']:.1f}° ({h['samples']:,}, at {h['at_s']:.2f} s)"
                                for h in sm["largest_holes"][:4]))
        if sm["missing_before_first_block"]:
            txt += f"; {sm['missing_before_first_block']:,} before the first recorded block (from the dynamics' start)"
        if sm["not_located"]:
            txt += f"; {sm['not_located']:,} after the last recorded block or not located"
        L.append(txt)
    if ev["missing"] or ev["restarts_missing"]:
        L.append(f"  events: {_of(ev['recorded'], ev['published'])} monitor events recorded"
                 + (f", {ev['missing']:,} missing" if ev["missing"] else "")
                 + (f"; restarts {_of(ev['restarts_recorded'], ev['restarts_published'])}" if ev["restarts_missing"] else ""))
    if rc["dropped"] or rc["lost_in_middleware"]:
        L.append(f"  recorder: {rc['dropped']:,} messages dropped by it (writer behind), {rc['lost_in_middleware']:,} "
                 "reported lost by the middleware")
    if sm["restart_breaks"]:
        L.append(f"  (not losses: {sm['restart_breaks']} cam-angle break(s) at sim_node restarts)")
    return L


# --------------------------------------------------------------------------------- the analysis

@dataclass
class Analysis:
    """Result of :func:`analyze_bag` (``summary`` is the JSON written by ``analyze --json``)."""

    bag: BagData
    cycles: Cycles | None
    peaks: list[dict]
    events: list            # monitor Event objects (offline)
    status: Any
    harmonics: dict
    summary: dict
    #: a camshaft bag (``summary["mode"] == "camshaft"``): each lobe's own analysis, by lobe name
    lobes: dict = field(default_factory=dict)


def analyze_bag(path: str | Path, monitor_config=None, model_config: str | None = None,
                model_overrides=None, model: str | None = None) -> Analysis:
    """Analyse a bag (see module docstring). ``monitor_config``: a MonitorConfig (defaults when None).
    ``model_config``: a twin config file -> run the model on the bag's speed trace (``model_compare``).
    The single valve (``valvetrain/samples``); a bag of sim_node's camshaft mode (``camshaft/samples``) is
    analysed per lobe by :func:`valvetrain_twin.analysis.recording.analyze_bag` (``valvetrain-twin analyze``)."""
    bag = load_bag(path)
    if bag.camshaft is not None:
        bag.warnings.append(f"the bag holds {CAMSHAFT_SAMPLES}: the camshaft is analysed per lobe by "
                            "analysis.recording.analyze_bag (`valvetrain-twin analyze`), not here"
                            if bag.samples.shape[0] == 0 else
                            f"the bag holds both valvetrain/samples and {CAMSHAFT_SAMPLES}: only the single valve "
                            "(valvetrain/samples) is analysed")
    return analyze_data(bag, monitor_config, model_config, model_overrides, model)


def analyze_data(bag: BagData, monitor_config=None, model_config: str | None = None, model_overrides=None,
                 model: str | None = None, *, with_completeness: bool = True, setup: dict | None = None) -> Analysis:
    """The analysis of :func:`analyze_bag` on loaded data (one valve: ``bag.samples``). ``with_completeness``
    False: no completeness check (a camshaft lobe: the stream is checked once for all lobes);
    ``setup``: the monitor's :func:`monitor_setup` (default: from ``bag`` and ``monitor_config``)."""
    s = bag.samples
    summary: dict[str, Any] = {
        "bag": str(bag.path), "recovered": bag.recovered, "warnings": bag.warnings,
        "topics": {k: {"type": t, "messages": n} for k, (t, n) in bag.topics.items()},
        "samples": int(s.shape[0]), "blocks": len(bag.blocks), "channels_present": bag.channels_present,
        "derived": bag.derived,
    }
    if s.shape[0] == 0:
        summary["note"] = "no sample blocks: only the speed trace and recorded events are reported"
        summary["live_events"] = bag.live_events
        summary["completeness"] = completeness(bag)
        if bag.crank.size:
            summary["speed_rpm"] = {"min": float(np.nanmin(bag.crank[:, 2]) * 60 / TWO_PI),
                                    "max": float(np.nanmax(bag.crank[:, 2]) * 60 / TWO_PI)}
        return Analysis(bag, None, [], [], None, {}, summary)
    th, w, t = s[:, CI["cam_angle"]], s[:, CI["cam_speed"]], s[:, CI["time"]]
    cyc = per_cycle(s)
    peaks = cycle_peaks(cyc)
    setup = setup or monitor_setup(bag, monitor_config)
    events, status = run_monitor(bag, monitor_config, setup)
    ev = [e.to_dict() for e in events]
    harm = harmonic_orders(cyc)
    with np.errstate(invalid="ignore"):
        rpm = cam_rad_s_to_engine_rpm(w)
    summary.update({
        "spacing_deg": math.degrees(cyc.spacing),
        "cam_angle_deg": [math.degrees(float(th[0])), math.degrees(float(th[-1]))],
        "time_s": [float(t[0]), float(t[-1])],
        "duration_s": float(t[-1] - t[0]),
        "speed_rpm": {"min": float(np.nanmin(rpm)), "max": float(np.nanmax(rpm)), "mean": float(np.nanmean(rpm))},
        "cycles": int(cyc.index.size), "complete_cycles": int(cyc.complete.sum()),
        "events": ev,
        "event_counts": {k: sum(1 for e in ev if e["kind"] == k) for k in sorted({e["kind"] for e in ev})},
        "status": status.to_dict() if hasattr(status, "to_dict") else None,
        "live_events": bag.live_events,
        "live_vs_offline": compare_events(bag.live_events, ev, tol_rad=cyc.spacing * 1.000001),
        "completeness": completeness(bag, cyc.spacing) if with_completeness else None,
        "monitor": {"source": setup["source"], "params": setup["params"], "runtime_changes": setup["runtime_changes"],
                    "cam_orders_source": setup["cam_orders_source"],
                    "cam_orders_relative": (None if not setup["cam_orders"] else
                                            [float(x) / max(setup["cam_orders"]) for x in setup["cam_orders"][:40]])},
        "live_diagnostics": live_verdicts(bag.diagnostics),
        "separation": separation_speed(peaks, ev),
        "peaks_per_cycle": peaks,
    })
    if harm["orders"]:
        amp = np.asarray(harm["amplitude"])
        mean = amp.mean(axis=0)
        top = np.argsort(mean)[::-1][:5]
        summary["harmonics"] = {"channel": "valve_acceleration / omega^2", "unit": harm["unit"],
                                "orders": harm["orders"], "mean_amplitude": mean.tolist(),
                                "dominant_orders": [int(harm["orders"][i]) for i in top]}
    if model_config:
        from .model_compare import compare_with_model

        summary["model_comparison"] = compare_with_model(bag, cyc, model_config, model_overrides, model=model)
    return Analysis(bag, cyc, peaks, events, status, harm, summary)


def live_verdicts(diags: list[tuple[float, str, str]]) -> dict:
    """The live monitor's verdicts recorded on ``diagnostics``: the last one before its input stopped
    (the run's final verdict; a STALE after the crank stopped is expected and not the verdict) and
    the worst one, each with its message."""
    from .findings import verdict_rank

    mine = [(t, lv, m) for t, lv, m in diags if "valvetrain monitor" in m]
    final = next(((lv, m) for _t, lv, m in reversed(mine) if lv != "STALE"), None)
    worst = None
    for _t, lv, m in mine:
        if verdict_rank(lv) >= 0 and (worst is None or verdict_rank(lv, m) > verdict_rank(*worst)):
            worst = (lv, m)
    strip = lambda x: None if x is None else {"level": x[0], "message": x[1].split("valvetrain monitor: ", 1)[-1]}  # noqa: E731
    return {"final": strip(final), "worst": strip(worst), "ended_stale": bool(mine) and mine[-1][1] == "STALE"}


def summary_head_lines(s: dict) -> list[str]:
    """The first lines of a summary text (the single valve's and the camshaft's): the bag, whether it was
    recovered, and its first 8 warnings."""
    L = [f"bag: {s['bag']}" + (" (recovered: not closed cleanly)" if s["recovered"] else "")]
    for w in s["warnings"][:8]:
        L.append(f"warning: {w}")
    if len(s["warnings"]) > 8:
        L.append(f"... {len(s['warnings']) - 8} more warnings in summary.json")
    return L


def summary_text(a: Analysis) -> str:
    """The human summary printed by ``analyze`` (and written to summary.txt); the findings are grouped
    by kind with the same formatter as the demo's report (:mod:`valvetrain_twin.analysis.findings`)."""
    from .findings import findings_lines, valvetrain_line, verdict_lines

    s = a.summary
    L = summary_head_lines(s)
    L += valvetrain_line(s.get("derived"))
    comp = (s.get("completeness") or {}).get("lines") or []
    if not s["samples"]:
        L.append(f"samples: none; {s.get('note', '')}")
        return "\n".join(L + comp)
    sp = s["speed_rpm"]
    L.append(f"samples: {s['samples']:,} in {s['blocks']:,} blocks, spacing {s['spacing_deg']:.3g} cam°, "
             f"{s['cycles']} cycles ({s['complete_cycles']} complete), {s['duration_s']:.1f} s, "
             f"{sp['min']:.0f}–{sp['max']:.0f} rpm")
    L += comp
    m = s.get("monitor") or {}
    src: dict[Any, str] = {"recorded": "the live monitor's recorded settings (valvetrain/monitor_params)",
           "override": "--monitor-params", "defaults": "the defaults (no valvetrain/monitor_params in the bag)"}
    L.append(f"monitor (offline, {src.get(m.get('source'), m.get('source'))}"
             + (f", {m['runtime_changes']} runtime change(s) applied" if m.get("runtime_changes") else "") + "):")
    L += ["  " + x for x in findings_lines(s["events"], s.get("derived"), m.get("params"), sp["max"])]
    c = s["live_vs_offline"]
    pub_ev = ((s.get("completeness") or {}).get("events") or {}).get("published")
    if c["live"] or pub_ev:
        L.append(f"live monitor: {pub_ev if pub_ev is not None else '?'} events published (its own count), "
                 f"{c['live']} recorded, {c['matched']} found again offline "
                 f"(kind, cam range within {c['tolerance']['cam_angle_deg']:.2g}°, speed within "
                 f"{c['tolerance']['speed_rpm']:g} rpm); {c['offline_only']} offline only")
    sep = s["separation"]
    if sep.get("crossed"):
        L.append(f"separation (float) speed crossed: ~{sep['separation_speed_rpm']:.0f} rpm "
                 f"(float from {sep['first_float_rpm']:.0f} rpm, none at {sep['max_speed_without_float_below_rpm']:.0f} rpm)")
    elif sep.get("float_seen"):
        L.append(f"float at every recorded speed (from {sep['first_float_rpm']:.0f} rpm): separation speed below the range")
    else:
        L.append("no float: separation speed not reached"
                 + (f" (up to {sep['max_speed_without_float_rpm']:.0f} rpm)" if sep.get("max_speed_without_float_rpm") else ""))
    pk = [p for p in s["peaks_per_cycle"] if p["complete"]]
    if pk:
        L.append("peaks over complete cycles: max lift {:.3f} mm, acceleration {:.0f}..{:.0f} m/s², "
                 "max contact force {:.0f} N".format(
                     max(p["max_lift_mm"] or 0 for p in pk), min(p["min_acceleration_m_s2"] or 0 for p in pk),
                     max(p["max_acceleration_m_s2"] or 0 for p in pk), max(p["max_contact_force_n"] or 0 for p in pk)))
    if "harmonics" in s:
        L.append("dominant cam orders of the recorded acceleration: " + ", ".join(map(str, s["harmonics"]["dominant_orders"])))
    if "model_comparison" in s:
        L.append(f"model vs bag: {s['model_comparison'].get('text', '')}")
    lv = s.get("live_diagnostics") or {}
    if lv.get("final") or lv.get("worst"):
        L += verdict_lines(lv.get("final"), lv.get("worst"), "live verdict")
    st = s.get("status")
    if st:
        L.append(f"offline verdict at the end: {st.get('level')} ({st.get('message')})")
    return "\n".join(L)
