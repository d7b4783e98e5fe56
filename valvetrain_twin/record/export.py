"""Per-sample views of a bag's sample blocks, for PlotJuggler, Foxglove and spreadsheets (no ROS).

The live twin publishes ``valvetrain/samples`` as blocks (``Float64MultiArray``, N samples x 14
channels, see :mod:`valvetrain_twin.contract`): one DDS message per sample would cost more than the
dynamics (docs/benchmarks.md §7f). Plotting tools, though, want one message per sample with named
fields. :func:`export_bag` rewrites a recorded bag offline:

* ``mcap``: a new rosbag2 bag (MCAP storage, zstd chunks by default) with, per exported sample,
    * ``/valvetrain/export/joint_states`` (``sensor_msgs/msg/JointState``): joint ``camshaft``
      (position = cam angle [rad], velocity = cam speed [rad/s], effort = drive torque [N·m]) and
      joint ``valve`` (position = valve lift [m], velocity [m/s], effort = contact force [N]), the
      meaning of the live ``valvetrain/joint_states``;
    * ``/valvetrain/export/channels`` (``sensor_msgs/msg/JointState``): one "joint" per remaining
      channel (:data:`EXTRA_CHANNELS`: valve acceleration [m/s²], kinematic lift [m], seat and spring
      forces [N], the contact_lost / seated flags), value in ``position`` (SI, the contract's unit);
  both stamped with the sample time (``header.stamp`` and the bag's log time are the same instant),
  so that PlotJuggler (its JointState parser names series ``<topic>/<joint>/position``) and Foxglove
  (``<topic>.position[i]``) plot them against time. Every other topic of the source bag (events,
  diagnostics, derived, crank, ...) is copied unchanged, with its original log time, under its absolute
  name (``/valvetrain/events``); the blocks are not (they stay in the source bag).
* ``csv``: one row per exported sample, first column ``time[s]``, then every contract channel as
  ``name[unit]`` (SI), values with 17 significant digits (read back bit for bit).

``every``: export every N-th sample, counted over the whole bag from its first sample.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..contract import CHANNEL_INDEX, CHANNEL_NAMES, CHANNELS, unpack_block
from ..errors import BagError, InputError
from .bag import BagReader, BagWriter, typestore

SAMPLES_TOPIC = "valvetrain/samples"
JOINTS_TOPIC = "/valvetrain/export/joint_states"
CHANNELS_TOPIC = "/valvetrain/export/channels"
JOINT_STATE = "sensor_msgs/msg/JointState"
#: (joint, position channel, velocity channel, effort channel) of JOINTS_TOPIC
JOINTS: tuple[tuple[str, str, str, str], ...] = (
    ("camshaft", "cam_angle", "cam_speed", "drive_torque"),
    ("valve", "valve_lift", "valve_velocity", "contact_force"),
)
_IN_JOINTS = {c for j in JOINTS for c in j[1:]}
#: channels of CHANNELS_TOPIC, in "joint" order (their value in ``position``)
EXTRA_CHANNELS: tuple[str, ...] = tuple(n for n in CHANNEL_NAMES if n != "time" and n not in _IN_JOINTS)
FORMATS = ("mcap", "csv")


@dataclass
class ExportResult:
    path: Path              # the bag folder (mcap) or the CSV file written
    fmt: str
    blocks: int = 0         # sample blocks read
    samples_read: int = 0
    samples_written: int = 0
    passthrough: dict[str, int] = field(default_factory=dict)   # topic -> messages copied
    warnings: list[str] = field(default_factory=list)
    t_first: float = math.nan
    t_last: float = math.nan


def stamp_parts(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sec int64, nanosec int64)`` of sample times ``t`` [s] (builtin_interfaces/Time: nanosec in
    [0, 1e9), rounded to the nearest ns)."""
    t = np.asarray(t, dtype=np.float64)
    sec = np.floor(t)
    ns = np.rint((t - sec) * 1e9)
    carry = ns >= 1e9
    sec = sec.astype(np.int64) + carry
    ns = np.where(carry, ns - 1e9, ns).astype(np.int64)
    return sec, ns


class _JointStateTemplate:
    """Fast CDR of a JointState whose names (and so every offset) are fixed: the bytes of one message
    serialised by the rosbags typestore, with the stamp and the float values patched in per sample
    (their offsets found by serialising marker values). Each row of :meth:`encode` is a complete
    message, the same bytes the typestore would write."""

    def __init__(self, names, n_pos: int, n_vel: int, n_eff: int):
        T = typestore().types
        self.sizes = (n_pos, n_vel, n_eff)
        marks = [np.array([1.0e-300 * (k + 3 + 10 * g) for k in range(n)]) for g, n in enumerate(self.sizes)]
        hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0x1A2B3C4D, nanosec=0x5E6F7081),
                                       frame_id="")
        msg = T[JOINT_STATE](header=hdr, name=list(names), position=marks[0], velocity=marks[1], effort=marks[2])
        raw = bytes(typestore().serialize_cdr(msg, JOINT_STATE))
        self.template = np.frombuffer(raw, dtype=np.uint8)
        self.sec_off = raw.index(np.int32(0x1A2B3C4D).tobytes())
        self.ns_off = raw.index(np.uint32(0x5E6F7081).tobytes())
        self.offs = [[raw.index(np.float64(v).tobytes()) for v in m] for m in marks]
        self.check = msg

    def encode(self, sec, ns, pos=(), vel=(), eff=()) -> np.ndarray:
        """(n, len) uint8: row i = the CDR message of sample i; ``pos`` etc. are lists of (n,) arrays."""
        n = len(sec)
        buf = np.tile(self.template, (n, 1))
        buf[:, self.sec_off:self.sec_off + 4] = np.asarray(sec, "<i4").reshape(n, 1).view(np.uint8)
        buf[:, self.ns_off:self.ns_off + 4] = np.asarray(ns, "<u4").reshape(n, 1).view(np.uint8)
        for offs, cols in zip(self.offs, (pos, vel, eff)):
            for o, col in zip(offs, cols):
                buf[:, o:o + 8] = np.ascontiguousarray(col, "<f8").reshape(n, 1).view(np.uint8)
        return buf


def _columns(block: np.ndarray, channels, warned: set, warnings: list) -> np.ndarray:
    """The block's columns in contract order (a channel the block lacks is NaN, named once)."""
    names = [c for c, _ in channels]
    if names == list(CHANNEL_NAMES):
        return block
    out = np.full((block.shape[0], len(CHANNEL_NAMES)), np.nan)
    for j, n in enumerate(CHANNEL_NAMES):
        if n in names:
            out[:, j] = block[:, names.index(n)]
        elif n not in warned:
            warned.add(n)
            warnings.append(f"channel {n!r} is not in the bag's sample blocks: exported as NaN")
    if "time" not in names:
        raise BagError("the bag's sample blocks have no 'time' channel: nothing to stamp the samples with",
                       "export a bag recorded by the twin (`valvetrain-twin record` or the demo)")
    return out


def _blocks(reader: BagReader, every: int, res: ExportResult):
    """Yield the exported rows (m, 14) of each block in the bag, in contract channel order, plus the
    non-sample messages ``(topic, msgtype, t_ns, raw)`` as they come (the raw stream, in time order)."""
    warned: set = set()
    ts = reader._typestore
    k0 = 0
    for topic, msgtype, t_ns, data in reader.raw_messages():
        if topic.lstrip("/") != SAMPLES_TOPIC:
            yield "raw", (topic, msgtype, t_ns, data)
            continue
        try:
            block, channels = unpack_block(ts.deserialize_cdr(data, msgtype))
        except Exception as exc:  # noqa: BLE001 - a corrupt block is skipped alone, counted
            res.warnings.append(f"a sample block at {t_ns * 1e-9:.3f} s cannot be decoded "
                                f"({type(exc).__name__}: {exc}); skipped")
            continue
        block = _columns(block, channels, warned, res.warnings)
        res.blocks += 1
        n = block.shape[0]
        idx = np.arange(k0, k0 + n)
        k0 += n
        res.samples_read += n
        keep = block[idx % every == 0]
        if keep.shape[0]:
            yield "rows", keep


def _absolute(name: str) -> str:
    """``/name``: the exported bag names every topic absolutely, as ``ros2 bag record`` does (a shipped layout
    can then name them whether the source bag spelled them ``valvetrain/events`` or ``/valvetrain/events``)."""
    return "/" + name.lstrip("/")


def _check_out(out: Path, fmt: str) -> None:
    if out.exists():
        raise InputError(f"--out {str(out)!r} exists already", "choose a new name (exports are never overwritten)")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"--out {str(out)!r}: the folder {str(parent)!r} does not exist", "create it or choose another --out")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"--out {str(out)!r}: the folder {str(parent)!r} is not writable", "choose a writable --out")


def export_bag(bag, out, fmt: str = "mcap", every: int = 1, compression: str = "zstd") -> ExportResult:
    """Write the per-sample view of ``bag`` to ``out`` (see the module docstring). Raises
    :class:`~valvetrain_twin.errors.BagError` / :class:`~valvetrain_twin.errors.InputError` naming the
    fault (no such bag, no sample blocks, an unwritable or existing ``out``, a write failure)."""
    if fmt not in FORMATS:
        raise InputError(f"--format {fmt!r} is not supported", f"choose one of: {', '.join(FORMATS)}")
    every = int(every)
    if every < 1:
        raise InputError(f"--every {every}: must be >= 1", "1 exports every sample, 10 every 10th")
    out = Path(out)
    _check_out(out, fmt)
    reader = BagReader(bag)
    try:
        blocks = [ti for t, ti in reader.topics.items() if t.lstrip("/") == SAMPLES_TOPIC]
        if not blocks or not sum(ti.count for ti in blocks):
            others = [f"{t.lstrip('/')} ({ti.count})" for t, ti in reader.topics.items() if ti.count]
            raise BagError(f"bag {str(bag)!r} has no {SAMPLES_TOPIC!r} messages: no samples to export",
                           f"the bag has: {', '.join(others) or 'no messages'}")
        res = ExportResult(out, fmt)
        if fmt == "csv":
            _write_csv(reader, out, every, res)
        else:
            _write_mcap(reader, out, every, compression, res)
    finally:
        reader.close()
    res.warnings[:0] = reader.warnings
    if res.samples_read == 0:
        res.warnings.append(f"the bag's {SAMPLES_TOPIC!r} topic holds no readable samples: the export is empty")
    return res


def _note_times(res: ExportResult, rows: np.ndarray) -> None:
    t = rows[:, CHANNEL_INDEX["time"]]
    if math.isnan(res.t_first):
        res.t_first = float(t[0])
    res.t_last = float(t[-1])


def _write_csv(reader: BagReader, out: Path, every: int, res: ExportResult) -> None:
    header = ",".join(f"{n}[{u}]" for n, u in CHANNELS)
    try:
        with open(out, "w", encoding="utf-8", newline="") as f:
            f.write(header + "\n")
            for kind, item in _blocks(reader, every, res):
                if kind != "rows":
                    continue
                np.savetxt(f, item, fmt="%.17g", delimiter=",")
                res.samples_written += item.shape[0]
                _note_times(res, item)
    except OSError as exc:
        raise InputError(f"--out {str(out)!r}: cannot write the CSV file ({exc.strerror or exc}); "
                         f"{res.samples_written} samples were written before",
                         "free space or choose another --out") from None


def _write_mcap(reader: BagReader, out: Path, every: int, compression: str, res: ExportResult) -> None:
    joints = _JointStateTemplate([j[0] for j in JOINTS], len(JOINTS), len(JOINTS), len(JOINTS))
    extra = _JointStateTemplate(list(EXTRA_CHANNELS), len(EXTRA_CHANNELS), 0, 0)
    ci = CHANNEL_INDEX
    w = BagWriter(out, storage="mcap", compression=compression, flush_period=5.0,
                  custom_data={"valvetrain_twin.export_of": Path(str(reader.path)).name,
                               "valvetrain_twin.export_every": str(every)})
    with w:
        w.add_topic(JOINTS_TOPIC, JOINT_STATE, qos="sensor")
        w.add_topic(CHANNELS_TOPIC, JOINT_STATE, qos="sensor")
        skipped = set()
        for name, ti in reader.topics.items():
            if name.lstrip("/") == SAMPLES_TOPIC:
                continue
            try:
                w.add_topic(_absolute(name), ti.msgtype, qos=ti.qos if isinstance(ti.qos, list) else None)
            except InputError:
                skipped.add(name)
                res.warnings.append(f"topic {name!r} ({ti.msgtype}): a type the ROS 2 typestore does not know; "
                                    "not copied")
        for kind, item in _blocks(reader, every, res):
            if kind == "raw":
                topic, _msgtype, t_ns, data = item
                if topic in skipped:
                    continue
                w.write(_absolute(topic), t_ns, data)
                res.passthrough[_absolute(topic)] = res.passthrough.get(_absolute(topic), 0) + 1
                continue
            rows = item
            ok = np.isfinite(rows[:, ci["time"]]) & (rows[:, ci["time"]] >= 0) & (rows[:, ci["time"]] < 2**31)
            if not ok.all():   # a ROS stamp holds 0 <= t < 2^31 s; a NaN time cannot be stamped
                res.warnings.append(f"{int((~ok).sum())} sample(s) with a time outside 0 ... 2^31 s or NaN "
                                    f"(first {rows[~ok][0, ci['time']]!r}): not exported as messages")
                rows = rows[ok]
                if not rows.shape[0]:
                    continue
            sec, ns = stamp_parts(rows[:, ci["time"]])
            t_ns = sec * 1_000_000_000 + ns
            a = joints.encode(sec, ns, [rows[:, ci[j[1]]] for j in JOINTS], [rows[:, ci[j[2]]] for j in JOINTS],
                              [rows[:, ci[j[3]]] for j in JOINTS])
            b = extra.encode(sec, ns, [rows[:, ci[c]] for c in EXTRA_CHANNELS])
            for i in range(rows.shape[0]):
                t = int(t_ns[i])
                w.write(JOINTS_TOPIC, t, a[i].tobytes())
                w.write(CHANNELS_TOPIC, t, b[i].tobytes())
            res.samples_written += rows.shape[0]
            _note_times(res, rows)
