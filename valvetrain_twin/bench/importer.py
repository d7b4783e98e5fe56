"""``import``: a bench measurement file (MDF4, TDMS, CSV) + its channel mapping -> a bag of the twin's topics.

The bag holds (docs/bench_data.md):

* ``valvetrain/samples``: blocks of samples on the uniform cam-angle grid (:mod:`.resample`), each
  block ``block_cam_deg`` of cam angle (blocks start at multiples of it). Columns: the contract's
  14 (:data:`valvetrain_twin.contract.CHANNELS`) in their order, ``time`` (epoch seconds: the
  file's start time plus the instant of the grid angle), ``cam_angle``, ``cam_speed`` (mapped, else
  from the angle), the mapped channels in SI, and NaN in every channel the bench did not measure
  (the model states ``contact_lost`` and ``seated`` always); after them the measured channels the
  contract has no column for (``cylinder_pressure[Pa]``), named in the layout label as usual.
  Readers that map columns by name (``analyze``, ``monitor_node``, ``unpack_block``) take them as they are.
* ``crank_readings``: the measured angle points (tooth edges of an encoder, or the samples of the
  angle channel, decimated to at most ``crank_rate_hz``) as (time, crank angle, crank speed), one
  batch per block, so that ``replay`` drives a live ``sim_node`` with the bench's own speed trace.
* ``valvetrain/derived`` (latched, once): ``source: bench``, the valve, the grid, the measured
  channels, the file; with ``--config`` also the valvetrain's derived quantities (Ω, surge, the
  config file) so that the offline monitor weights cam orders as live.

Metadata ``custom_data.bench_import``: the file, the mapping and every warning of the import.
"""

from __future__ import annotations

import json
import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import load_config
from ..contract import CHANNEL_INDEX, CHANNELS, CRANK_READING_CHANNELS, MAX_CRANK_BATCH, channel_label
from ..errors import BenchDataError
from ..units import DEG
from . import resample as rs
from .mapping import EXTRA_ROLES, BenchMapping, describe, load_mapping
from .readers import BenchFile, open_bench_file
from .units import factor, known_units

CI = CHANNEL_INDEX


@dataclass
class ImportResult:
    bag: Path
    file: Path
    format: str
    samples: int
    blocks: int
    crank_readings: int
    spacing_deg: float
    cam_range_deg: tuple[float, float]
    duration_s: float
    speed_rpm: tuple[float, float]
    filled: dict[str, str]                 # contract/extra channel -> file channel
    skipped: dict[str, str]                # mapped role -> why it is not in the bag
    warnings: list[str] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    columns: list[tuple[str, str]] = field(default_factory=list)

    def lines(self) -> list[str]:
        L = [f"imported {self.file} ({self.format}) -> {self.bag}",
             f"  {self.samples:,} samples every {self.spacing_deg:g} cam deg in {self.blocks:,} blocks, "
             f"cam {self.cam_range_deg[0]:.1f}..{self.cam_range_deg[1]:.1f} deg "
             f"({(self.cam_range_deg[1] - self.cam_range_deg[0]) / 360:.1f} cycles), {self.duration_s:.3g} s, "
             f"{self.speed_rpm[0]:.0f}-{self.speed_rpm[1]:.0f} rpm; {self.crank_readings:,} crank readings",
             "  measured: " + ", ".join(f"{k} <- {v}" for k, v in self.filled.items())]
        if self.skipped:
            L.append("  not imported: " + "; ".join(f"{k} ({v})" for k, v in self.skipped.items()))
        L += [f"warning: {w}" for w in self.warnings]
        return L

    def to_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "columns"}
        d["bag"], d["file"] = str(self.bag), str(self.file)
        return d


def _time_factor(m: BenchMapping, bf: BenchFile) -> float:
    unit = m.time_unit
    if unit is None and m.time_channel and hasattr(bf, "unit_of"):
        unit = bf.unit_of(m.time_channel) or "s"
    if unit is None:
        return 1.0
    f = factor("time", unit)
    if f is None:
        raise BenchDataError(f"{bf.path}: time channel {m.time_channel!r} has unit {unit!r}, not a unit of time",
                             f"give time.unit in the mapping ({known_units('time')})", channel=m.time_channel)
    return f


def _si(bf, s, unit, quantity, what) -> float:
    """Factor of the channel's unit (the mapping's, else the file's) to SI, or BenchDataError naming it."""
    u = unit if unit is not None else s.unit
    if u is None or str(u).strip() == "":
        raise BenchDataError(f"{bf.path}: {what} {s.name!r} has no unit in the file",
                             f"give its unit in the mapping ({known_units(quantity)})", channel=s.name)
    f = factor(quantity, u)
    if f is None:
        raise BenchDataError(f"{bf.path}: {what} {s.name!r} has the unit {u!r}, not a unit of "
                             f"{quantity.replace('_', ' ')}", f"give its unit in the mapping ({known_units(quantity)})",
                             channel=s.name)
    return f


def measured_angle(bf: BenchFile, m: BenchMapping, tf: float):
    """(t [s], unwrapped cam angle [rad], crank points (t, crank angle), warnings) of the file."""
    a = m.angle
    warns: list[str] = []
    if a.encoder is not None:
        e = a.encoder
        s = bf.get(e.teeth_channel, e.group, m.time_channel, tf)
        te, thr = rs.rising_edges(s.t, s.v, e.threshold)
        ref = None
        if e.index_channel:
            si = bf.get(e.index_channel, e.group, m.time_channel, tf)
            ref, _ = rs.rising_edges(si.t, si.v, e.threshold)
        t, crank, w = rs.encoder_angle(te, e.teeth, ref, e.missing_teeth, e.reference_crank_deg,
                                       e.teeth_channel, e.index_channel)
        warns += w
        theta, name, jitter = 0.5 * crank, e.teeth_channel, 0.5 * a.jitter_deg * DEG
    else:
        s = bf.get(a.channel, a.group, m.time_channel, tf)
        f = _si(bf, s, a.unit, "angle", "angle channel")
        phi = rs.unwrap(s.v * f, a.wrap_deg * DEG) + a.offset_deg * DEG
        half = 0.5 if a.shaft == "crank" else 1.0
        theta, t, name, jitter = phi * half, s.t, a.channel, half * a.jitter_deg * DEG
        if a.wrap_deg == 0:
            d = np.diff(theta[np.isfinite(theta)])
            if d.size and (d < -math.pi / 2).sum() >= 1 and (d > 0).mean() > 0.9:
                warns.append(f"angle channel {name!r} drops by more than 90 cam deg: it looks wrapped; "
                             "set angle.wrap_deg (360 or 720)")
    t, theta, w = rs.monotonic_part(t, theta, jitter, name)
    if w:
        warns.append(w)
    return t, theta, name, warns


def f64_multiarray_cdr(dims, data: np.ndarray) -> bytes:
    """The CDR bytes (little endian, as rosbags' ``serialize_cdr``) of a ``std_msgs/Float64MultiArray``
    with layout ``dims`` = [(label, size, stride), ...], ``data_offset`` 0 and ``data`` (float64):
    OMG CDR, XCDR1 — a 4-byte encapsulation header, then every primitive aligned to its size counted
    from the end of that header; a string is u32 length (with its NUL), the bytes, the NUL. Written
    here because rosbags' generic serialiser costs 4 times more than the data copy for a 300 x 14
    block, and import writes one a block (test_bench_import: byte for byte equal to rosbags')."""
    out = bytearray(b"\x00\x01\x00\x00")
    out += len(dims).to_bytes(4, "little")
    for label, size, stride in dims:
        b = str(label).encode("utf-8") + b"\x00"
        out += len(b).to_bytes(4, "little") + b
        out += bytes(-(len(out) - 4) % 4)
        out += int(size).to_bytes(4, "little") + int(stride).to_bytes(4, "little")
    out += (0).to_bytes(4, "little")                         # data_offset
    v = np.ascontiguousarray(data, dtype="<f8").ravel()
    out += v.size.to_bytes(4, "little")
    out += bytes(-(len(out) - 4) % 8)
    out += v.tobytes()
    return bytes(out)


def import_bench(file, mapping, out, *, config: str | None = None, overrides=None, spacing_deg: float | None = None,
                 storage: str = "mcap", crank_rate_hz: float = 1000.0) -> ImportResult:
    """Import ``file`` with ``mapping`` (a path or a loaded mapping) into the new bag ``out`` (see
    module docstring). BenchDataError / ConfigError (one line) when nothing usable can be made;
    channels that cannot be read are left out with a warning naming them."""
    from ..record.bag import BagWriter, typestore

    t_start = _time.perf_counter()
    m = load_mapping(mapping) if not isinstance(mapping, BenchMapping) else mapping
    fmt = m.file_format(file)
    spacing = math.radians(spacing_deg if spacing_deg is not None else m.spacing_cam_deg)
    timings = {}
    with open_bench_file(file, fmt) as bf:
        warnings = list(bf.warnings)
        tf = _time_factor(m, bf)
        t_a, theta, angle_name, w = measured_angle(bf, m, tf)
        warnings += w
        th_k, t_k = rs.grid(t_a, theta, spacing)
        extras = [r for r in EXTRA_ROLES if any(c.role == r for c in m.channels)]
        cols = list(CHANNELS) + [(r, EXTRA_ROLES[r][1]) for r in extras]
        col = {n: i for i, (n, _) in enumerate(cols)}
        # the columns that hold values (the others are NaN): assembled into blocks only when written, so
        # that no N x C array is built (page faults of a fresh 4 GB array cost more than the resampling)
        S: dict[int, np.ndarray] = {}
        start = m.start_time_s if m.start_time_s is not None else (bf.start_time_s or 0.0)
        S[CI["time"]] = start + t_k
        S[CI["cam_angle"]] = th_k
        filled = {"time": f"{angle_name} (instants of the grid angles)", "cam_angle": angle_name}
        skipped: dict[str, str] = {}
        for cm in m.channels:
            try:
                s = bf.get(cm.channel, cm.group, m.time_channel, tf)
                f = _si(bf, s, cm.unit, cm.quantity, f"channel ({cm.key})")
            except BenchDataError as exc:
                skipped[cm.role] = str(exc.message)
                warnings.append(f"{cm.key}: {exc.message}: left out (NaN)")
                continue
            vals = (s.v * cm.scale + cm.offset) * f
            if cm.quantity == "angular_speed" and cm.shaft == "crank":
                vals = 0.5 * vals
            y = rs.at_times(t_k, s.t, vals)
            nbad = int((~np.isfinite(y)).sum())
            if nbad == y.size:
                skipped[cm.role] = f"channel {cm.channel!r} has no value within the angle's time span"
                warnings.append(f"{cm.key}: channel {cm.channel!r} has no value within the angle's time span: left out")
                continue
            if nbad:
                there = ("the speed from the angle there" if cm.role == "cam_speed" else "NaN there")
                warnings.append(f"{cm.key}: channel {cm.channel!r} has no value at {nbad:,} of {y.size:,} grid angles "
                                f"(holes or a shorter record): {there}")
            S[col[cm.role]] = y
            filled[cm.role] = cm.channel
        if len(filled) == 2:
            first = next(iter(skipped.values()), "none mapped")
            raise BenchDataError(f"{file}: none of the mapped channels could be imported ({first})",
                                 "fix the mapping's channel names and units (valvetrain-twin import --list shows the file's)")
        if "cam_speed" not in filled:
            S[CI["cam_speed"]] = rs.speed_from_angle(th_k, t_k, round(0.5 * math.radians(m.speed_window_cam_deg) / spacing))
            filled["cam_speed"] = f"d(angle)/dt over {m.speed_window_cam_deg:g} cam deg"
        else:
            gap = ~np.isfinite(S[CI["cam_speed"]])
            if gap.any():
                S[CI["cam_speed"]][gap] = rs.speed_from_angle(th_k, t_k, round(0.5 * math.radians(m.speed_window_cam_deg)
                                                                               / spacing))[gap]
        # crank points, decimated to crank_rate_hz
        dur = float(t_a[-1] - t_a[0])
        stride = max(1, int(math.ceil(t_a.size / max(1.0, dur * crank_rate_hz))))
        ct = t_a[::stride]
        crank = np.column_stack([start + ct, 2.0 * theta[::stride],
                                 2.0 * np.interp(ct, t_k, S[CI["cam_speed"]])])
        warnings += [x for x in bf.warnings if x not in warnings]
    timings["read_resample"] = _time.perf_counter() - t_start

    # ---- derived quantities
    derived = {"source": "bench", "model": "bench", "valve": m.valve, "file": str(file), "format": fmt,
               "mapping": m.path, "spacing_deg": math.degrees(spacing), "spacing_rad": spacing,
               "channels": [n for n, _ in cols], "measured": sorted(filled)}
    if config:
        from ..dynamics import derived_quantities, load_valvetrain

        cfg, cpath = load_config(config, overrides)
        vt = load_valvetrain(cfg, m.valve)
        dq = derived_quantities(vt)
        derived.update({k: v for k, v in dq.items() if isinstance(v, (int, float, str, list)) and k not in derived})
        derived["config_file"] = str(Path(cpath).resolve())
        derived["overrides"] = list(overrides or [])

    # ---- blocks and bag
    t_w = _time.perf_counter()
    T = typestore().types
    label = channel_label(cols)
    kidx = np.rint(th_k / spacing).astype(np.int64)
    bs = max(1, int(round(math.radians(m.block_cam_deg) / spacing)))
    bid = np.floor_divide(kidx, bs)
    cuts = np.flatnonzero(np.diff(bid)) + 1
    bounds = list(zip(np.concatenate([[0], cuts]).tolist(), np.concatenate([cuts, [th_k.size]]).tolist()))
    info = {**describe(m), "file": str(file), "format": fmt, "warnings": warnings[:50], "filled": filled}
    w = BagWriter(out, storage=storage, custom_data={"bench_import": json.dumps(info, default=str)})
    n_crank = 0
    with w:
        w.add_topic("valvetrain/derived")
        w.add_topic("valvetrain/samples")
        w.add_topic("crank_readings")
        t0_ns = max(0, int(round(S[CI["time"]][0] * 1e9)))
        w.write_msg("valvetrain/derived", t0_ns, T["std_msgs/msg/String"](data=json.dumps(derived, default=str)))
        ci = 0
        last_ns = t0_ns
        crank_label = channel_label(CRANK_READING_CHANNELS)
        nc = len(cols)
        # the crank points up to each block's end, all at once (was a search a block in a strided column)
        t_ends = S[CI["time"]][np.array([b - 1 for _a, b in bounds], dtype=np.int64)]
        cjs = np.searchsorted(np.ascontiguousarray(crank[:, 0]), t_ends, side="right")
        for (a, b), t_end, cj in zip(bounds, t_ends.tolist(), cjs.tolist()):
            blk = np.full((b - a, nc), np.nan)
            for j, arr in S.items():
                blk[:, j] = arr[a:b]
            ns = max(last_ns, int(round(t_end * 1e9)))
            while ci < cj:
                c1 = min(cj, ci + MAX_CRANK_BATCH)
                part = crank[ci:c1]
                w.write("crank_readings", ns, f64_multiarray_cdr(
                    [("reading", len(part), len(part) * 3), (crank_label, 3, 3)], part))
                n_crank += len(part)
                ci = c1
            w.write("valvetrain/samples", ns, f64_multiarray_cdr([("sample", b - a, (b - a) * nc), (label, nc, nc)], blk))
            last_ns = ns
    timings["write"] = _time.perf_counter() - t_w
    w_rpm = S[CI["cam_speed"]] * 2 * 60 / (2 * math.pi)
    return ImportResult(Path(out), Path(file), fmt, int(th_k.size), len(bounds), n_crank, math.degrees(spacing),
                        (math.degrees(th_k[0]), math.degrees(th_k[-1])), float(t_k[-1] - t_k[0]),
                        (float(np.nanmin(w_rpm)), float(np.nanmax(w_rpm))),
                        {k: v for k, v in filled.items()}, skipped, warnings, timings, cols)


def list_channels(file, fmt: str) -> list[str]:
    """``name [unit]`` of every channel of a bench file (``import --list``)."""
    with open_bench_file(file, fmt) as bf:
        out = []
        for n in bf.names:
            u = None
            try:
                u = bf.unit_of(n) if hasattr(bf, "unit_of") else None
            except Exception:  # noqa: BLE001
                u = None
            out.append(n if not u else f"{n} [{u}]")
        return out
