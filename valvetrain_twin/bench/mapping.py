"""The channel mapping of a bench file (YAML, ``--map``): which channel of the file is what.

Format (docs/bench_data.md has the reference; config/bench/ ships one for each file format)::

    format: mdf4                 # mdf4 | tdms | csv (default: from the file suffix)
    valve: exhaust               # the valvetrain (valvetrains.<valve> of the twin config) the channels belong to
    spacing_cam_deg: 0.5         # cam-angle grid of the bag's samples
    time: {channel: t, unit: s}  # CSV: the time column (required); MDF4/TDMS: default master / waveform time
    angle:                       # either an angle channel ...
      channel: CrankAngle
      unit: deg
      shaft: crank               # crank | cam
      wrap_deg: 720              # the channel counts 0..wrap (0: already unwrapped)
      offset_deg: 0.0            # added (shaft deg) so that 0 = firing TDC of the valve's cylinder
    # ... or an encoder: a time base plus a tooth pulse train and a once-per-rev (TDC) pulse
    # angle: {encoder: {teeth_channel: EncA, index_channel: EncZ, teeth: 60, missing_teeth: 0,
    #                   threshold: 2.5, reference_crank_deg: 0.0}}
    channels:
      valve_lift: {channel: Lift, unit: mm, scale: 1.0, offset: 0.0}
      cam_speed: {channel: n_eng, unit: rpm, shaft: crank}
      valve_acceleration: {channel: Acc, unit: g}
      spring_force_seat: {channel: F_spring, unit: kN}
      cylinder_pressure: {channel: p_cyl, unit: bar}

Every fault is a :class:`~valvetrain_twin.errors.ConfigError` naming the mapping file and key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from ..config import brepr, check_keys, check_number, did_you_mean, load_yaml
from ..contract import CHANNELS
from ..errors import ConfigError
from .units import known_units, factor

FORMATS = ("mdf4", "tdms", "csv")
SUFFIXES = {".mf4": "mdf4", ".mdf": "mdf4", ".mf4z": "mdf4", ".tdms": "tdms", ".csv": "csv", ".txt": "csv"}
SHAFTS = ("crank", "cam")

#: channel roles a mapping may fill: contract channel -> quantity (time and cam_angle come from
#: ``time`` / ``angle``; contact_lost and seated are model states, not measurements)
ROLES: dict[str, str] = {
    "cam_speed": "angular_speed", "valve_lift": "length", "valve_velocity": "velocity",
    "valve_acceleration": "acceleration", "kinematic_lift": "length", "contact_force": "force",
    "seat_force": "force", "spring_force_retainer": "force", "spring_force_seat": "force",
    "drive_torque": "torque",
}
#: roles that are no contract column: written after the contract's columns of a sample block (name, SI unit)
#: (a follower's accelerometer: the twin's contract has the valve's acceleration only; kept, not compared)
EXTRA_ROLES: dict[str, tuple[str, str]] = {"cylinder_pressure": ("pressure", "Pa"),
                                           "follower_acceleration": ("acceleration", "m/s^2")}
#: spellings that stand for a role: crank_speed -> cam_speed (x 1/2), spring_force -> spring_force_seat
ALIASES = {"crank_speed": "cam_speed", "spring_force": "spring_force_seat"}
ALL_ROLES = tuple(ROLES) + tuple(EXTRA_ROLES) + tuple(ALIASES)
assert all(r in dict(CHANNELS) for r in ROLES)


@dataclass(frozen=True)
class ChannelMap:
    """One mapped channel: file channel ``channel`` (TDMS: ``group/channel``), its unit (None: the
    file's), ``scale`` and ``offset`` applied in that unit, ``shaft`` of a speed, MDF4 ``group``."""
    role: str
    channel: str
    quantity: str
    unit: str | None = None
    scale: float = 1.0
    offset: float = 0.0
    shaft: str = "cam"
    group: int | None = None
    key: str = ""                 # mapping path, e.g. channels.valve_lift


@dataclass(frozen=True)
class EncoderMap:
    """Angle from pulses: rising edges of ``teeth_channel`` (``teeth`` pitches a crank revolution,
    ``missing_teeth`` of them absent at the gap), reference = rising edges of ``index_channel`` (once
    a revolution) or, without one, the gap; ``reference_crank_deg`` = crank angle of the first
    reference in the file, 0..720 (it fixes the engine-cycle phase: a once-per-rev pulse cannot)."""
    teeth_channel: str
    teeth: int
    index_channel: str | None = None
    missing_teeth: int = 0
    threshold: float | None = None
    reference_crank_deg: float = 0.0
    group: int | None = None


@dataclass(frozen=True)
class AngleMap:
    channel: str | None = None
    unit: str | None = None
    shaft: str = "crank"
    wrap_deg: float = 0.0
    offset_deg: float = 0.0
    group: int | None = None
    encoder: EncoderMap | None = None
    #: steps back up to this many shaft degrees are encoder jitter (dropped), larger ones end the import
    jitter_deg: float = 0.05


@dataclass(frozen=True)
class BenchMapping:
    path: str
    format: str | None
    valve: str
    spacing_cam_deg: float
    time_channel: str | None
    time_unit: str | None
    angle: AngleMap
    channels: tuple[ChannelMap, ...]
    block_cam_deg: float = 30.0
    speed_window_cam_deg: float = 30.0
    start_time_s: float | None = None
    extra: dict = field(default_factory=dict)

    def file_format(self, file: str | Path) -> str:
        """``format`` of the mapping, else the one of the file's suffix."""
        if self.format:
            return self.format
        suf = Path(file).suffix.lower()
        if suf in SUFFIXES:
            return SUFFIXES[suf]
        raise ConfigError(f"{self.path}: no 'format' and the file suffix {suf or '(none)'!r} is not one of "
                          f"{', '.join(SUFFIXES)}", f"add 'format: {' | '.join(FORMATS)}' to the mapping")


def _str(sec: Mapping, key: str, where: str, required: bool = False) -> str | None:
    if key not in sec or sec[key] is None:
        if required:
            raise ConfigError(f"{where}.{key}: required value is missing", path=f"{where}.{key}")
        return None
    v = sec[key]
    if isinstance(v, bool) or not isinstance(v, (str, int, float)) or not str(v).strip():
        raise ConfigError(f"{where}.{key} = {brepr(v)}: expected a channel name (text)", path=f"{where}.{key}")
    return str(v)


def _group(sec, where):
    if "group" not in sec:
        return None
    return int(check_number(sec["group"], f"{where}.group", lo=0, hi=1e6, integer=True))


def _unit(sec, where, quantity):
    u = _str(sec, "unit", where)
    if u is not None and factor(quantity, u) is None:
        raise ConfigError(f"{where}.unit = {u!r}: not a unit of {quantity.replace('_', ' ')}",
                          f"use one of: {known_units(quantity)}", path=f"{where}.unit")
    return u


def _shaft(sec, where, default):
    s = sec.get("shaft", default)
    if s not in SHAFTS:
        raise ConfigError(f"{where}.shaft = {brepr(s)}: expected crank or cam", path=f"{where}.shaft")
    return s


def load_mapping(path: str | Path) -> BenchMapping:
    """Read and check a mapping file (see module docstring); ConfigError names the file and key."""
    p = str(path)
    data = load_yaml(path)
    W = p
    check_keys(data, ("format", "valve", "spacing_cam_deg", "block_cam_deg", "speed_window_cam_deg", "time",
                      "angle", "channels", "start_time_s", "description", "source"), W,
               required=("angle", "channels"))
    fmt = data.get("format")
    if fmt is not None and fmt not in FORMATS:
        raise ConfigError(f"{W}: format = {brepr(fmt)}: expected one of {', '.join(FORMATS)}", path="format")
    valve = str(data.get("valve") or "exhaust")
    sp = check_number(data.get("spacing_cam_deg", 0.5), f"{W}: spacing_cam_deg", lo=0.001, hi=5.0, unit="cam deg")
    blk = check_number(data.get("block_cam_deg", 30.0), f"{W}: block_cam_deg", lo=sp, hi=720.0, unit="cam deg")
    win = check_number(data.get("speed_window_cam_deg", 30.0), f"{W}: speed_window_cam_deg", lo=0.0, lo_open=True,
                       hi=360.0, unit="cam deg")
    t0 = data.get("start_time_s")
    if t0 is not None:
        t0 = check_number(t0, f"{W}: start_time_s", lo=0.0, unit="s")
    tsec = data.get("time") or {}
    if not isinstance(tsec, Mapping):
        raise ConfigError(f"{W}: time: expected a mapping {{channel, unit}}", path="time")
    check_keys(tsec, ("channel", "unit", "group"), f"{W}: time")
    t_unit = _unit(tsec, f"{W}: time", "time")

    a = data["angle"]
    if not isinstance(a, Mapping):
        raise ConfigError(f"{W}: angle: expected a mapping (channel ... or encoder: ...)", path="angle")
    check_keys(a, ("channel", "unit", "shaft", "wrap_deg", "offset_deg", "group", "encoder", "jitter_deg"), f"{W}: angle")
    jit = check_number(a.get("jitter_deg", 0.05), f"{W}: angle.jitter_deg", lo=0.0, hi=10.0, unit="deg")
    if ("channel" in a) == ("encoder" in a):
        raise ConfigError(f"{W}: angle: give either 'channel' (an angle channel) or 'encoder' (tooth and index "
                          "pulses), not both or neither", path="angle")
    if "encoder" in a:
        e = a["encoder"]
        we = f"{W}: angle.encoder"
        if not isinstance(e, Mapping):
            raise ConfigError(f"{we}: expected a mapping", path="angle.encoder")
        check_keys(e, ("teeth_channel", "index_channel", "teeth", "missing_teeth", "threshold",
                       "reference_crank_deg", "group"), we, required=("teeth_channel", "teeth"))
        teeth = int(check_number(e["teeth"], f"{we}.teeth", lo=1, hi=100000, integer=True))
        miss = int(check_number(e.get("missing_teeth", 0), f"{we}.missing_teeth", lo=0, hi=max(0, teeth // 2),
                                integer=True))
        idx = _str(e, "index_channel", we)
        if idx is None and miss == 0:
            raise ConfigError(f"{we}: no index_channel and no missing_teeth: nothing marks the reference tooth",
                              "name the once-per-revolution (TDC) pulse channel, or the wheel's gap (e.g. 60-2: "
                              "teeth 60, missing_teeth 2)", path="angle.encoder")
        thr = e.get("threshold")
        enc = EncoderMap(_str(e, "teeth_channel", we, True), teeth, idx, miss,
                         None if thr is None else check_number(thr, f"{we}.threshold"),
                         check_number(e.get("reference_crank_deg", 0.0), f"{we}.reference_crank_deg", lo=0.0,
                                      hi=720.0, hi_open=True, unit="crank deg"), _group(e, we))
        if _shaft(a, f"{W}: angle", "crank") != "crank":
            raise ConfigError(f"{W}: angle.shaft: an encoder is read as a crank wheel", "drop shaft or set crank",
                              path="angle.shaft")
        ang = AngleMap(encoder=enc, jitter_deg=jit)
    else:
        ang = AngleMap(channel=_str(a, "channel", f"{W}: angle", True), unit=_unit(a, f"{W}: angle", "angle"),
                       shaft=_shaft(a, f"{W}: angle", "crank"),
                       wrap_deg=check_number(a.get("wrap_deg", 0.0), f"{W}: angle.wrap_deg", lo=0.0, hi=1e6, unit="deg"),
                       offset_deg=check_number(a.get("offset_deg", 0.0), f"{W}: angle.offset_deg", lo=-1e6, hi=1e6,
                                               unit="deg"),
                       group=_group(a, f"{W}: angle"), jitter_deg=jit)

    ch = data["channels"]
    if not isinstance(ch, Mapping) or not ch:
        raise ConfigError(f"{W}: channels: expected a mapping of at least one role to its channel",
                          f"roles: {', '.join(ALL_ROLES)}", path="channels")
    out = []
    seen = set()
    for role, spec in ch.items():
        where = f"{W}: channels.{role}"
        if role not in ALL_ROLES:
            raise ConfigError(f"{where}: unknown role{did_you_mean(role, ALL_ROLES)}",
                              f"roles: {', '.join(ALL_ROLES)}", path=f"channels.{role}")
        target = ALIASES.get(role, role)
        if target in seen:
            raise ConfigError(f"{where}: {target} is mapped twice", path=f"channels.{role}")
        seen.add(target)
        if isinstance(spec, str):
            spec = {"channel": spec}
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{where}: expected a channel name or a mapping {{channel, unit, scale, offset}}",
                              path=f"channels.{role}")
        check_keys(spec, ("channel", "unit", "scale", "offset", "shaft", "group", "at"), where, required=("channel",))
        q = ROLES.get(target) or EXTRA_ROLES[target][0]
        shaft = _shaft(spec, where, "crank" if role == "crank_speed" else "cam") if q == "angular_speed" else "cam"
        if role == "crank_speed" and shaft != "crank":
            raise ConfigError(f"{where}.shaft: crank_speed is the crank's speed", path=f"channels.{role}.shaft")
        sc = check_number(spec.get("scale", 1.0), f"{where}.scale")
        if sc == 0:
            raise ConfigError(f"{where}.scale = 0: the channel would read 0 everywhere", path=f"channels.{role}.scale")
        if role == "spring_force" and "at" in spec:
            at = spec["at"]
            if at not in ("seat", "retainer"):
                raise ConfigError(f"{where}.at = {brepr(at)}: expected seat or retainer", path=f"channels.{role}.at")
            target = f"spring_force_{at}"
        out.append(ChannelMap(target, _str(spec, "channel", where, True), q, _unit(spec, where, q), sc,
                              check_number(spec.get("offset", 0.0), f"{where}.offset"), shaft, _group(spec, where),
                              f"channels.{role}"))
    if not math.isfinite(sp):
        raise ConfigError(f"{W}: spacing_cam_deg")  # pragma: no cover - check_number guards
    return BenchMapping(p, fmt, valve, sp, _str(tsec, "channel", f"{W}: time"), t_unit, ang, tuple(out), blk, win, t0,
                    {k: data[k] for k in ("description", "source") if k in data})


def mapping_from_dict(data: dict, path: str = "<mapping>") -> BenchMapping:
    """:func:`load_mapping` of a dict (tests, scripts): written to nothing, checked the same way."""
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        yaml.safe_dump(data, f)
        name = f.name
    try:
        m = load_mapping(name)
    finally:
        Path(name).unlink(missing_ok=True)
    return BenchMapping(**{**m.__dict__, "path": path})


def describe(m: BenchMapping) -> dict[str, Any]:
    """JSON-able summary of the mapping (stored in the bag's metadata)."""
    a = m.angle
    return {"mapping": m.path, "valve": m.valve, "spacing_cam_deg": m.spacing_cam_deg,
            "angle": ({"encoder": a.encoder.__dict__} if a.encoder else
                      {"channel": a.channel, "unit": a.unit, "shaft": a.shaft, "wrap_deg": a.wrap_deg,
                       "offset_deg": a.offset_deg}),
            "channels": {c.role: {"channel": c.channel, "unit": c.unit, "scale": c.scale, "offset": c.offset}
                         for c in m.channels}}
