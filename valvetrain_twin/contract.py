"""The topic contract of the twin, free of ROS imports (used by nodes, recorder and analysis).

Only standard interfaces are used, so that live topics work on a PyPI-only machine where no custom
.msg can be built. The README's topic table is generated from / kept true with this module.

Sample blocks (``valvetrain/samples``, ``std_msgs/msg/Float64MultiArray``):
  * ``layout.dim[0]`` = (label ``"sample"``, size N, stride N*C)
  * ``layout.dim[1]`` = (label = comma-separated ``name[unit]`` of the C channels, size C, stride C)
  * ``data`` row-major N x C, samples at uniform cam-angle spacing, in cam-angle order.

Camshaft blocks (``camshaft/samples``, the same type; sim_node in camshaft mode, every lobe in one message):
  * ``layout.dim[0]`` = (label = comma-separated lobe names, size L, stride L*N*C)
  * ``layout.dim[1]`` = (label ``"sample"``, size N, stride N*C)
  * ``layout.dim[2]`` = (label = the C channels of :data:`CAMSHAFT_CHANNELS`, size C, stride C)
  * ``data`` row-major L x N x C: lobe j's N x C block is contiguous (``data[j*N*C:(j+1)*N*C]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

#: channel (name, SI unit) of one valvetrain sample, in column order of a sample block
CHANNELS: tuple[tuple[str, str], ...] = (
    ("time", "s"),                       # sample time (crank stamps interpolated by angle), s since epoch or sim start
    ("cam_angle", "rad"),                # unwrapped camshaft angle = crank angle / 2
    ("cam_speed", "rad/s"),              # camshaft angular speed ω
    ("valve_lift", "m"),                 # valve lift off its seat (dynamic)
    ("valve_velocity", "m/s"),
    ("valve_acceleration", "m/s^2"),
    ("kinematic_lift", "m"),             # cam-imposed (rigid train) valve lift, lash taken off
    ("contact_force", "N"),              # cam-follower contact force (>= 0)
    ("seat_force", "N"),                 # valve seat force (>= 0)
    ("spring_force_retainer", "N"),      # valve-spring force at the retainer (valve) end
    ("spring_force_seat", "N"),          # valve-spring force at the cylinder-head end
    ("drive_torque", "N*m"),             # camshaft drive torque of this cam
    ("contact_lost", "1"),               # 1.0 when the cam-follower contact is open (float), else 0.0
    ("seated", "1"),                     # 1.0 when the valve rests on its seat, else 0.0
)
CHANNEL_NAMES: tuple[str, ...] = tuple(n for n, _ in CHANNELS)
#: channels of one lobe in a ``camshaft/samples`` block: :data:`CHANNELS` (``cam_angle`` = the lobe's own
#: untwisted cam angle, 0 = its cylinder's firing TDC; ``drive_torque`` = the lobe's load torque on the
#: shaft) and the shaft at the lobe
CAMSHAFT_CHANNELS: tuple[tuple[str, str], ...] = CHANNELS + (
    ("shaft_twist", "rad"),              # twist φ_j of the shaft at the lobe behind the drive
    ("shaft_twist_rate", "rad/s"),       # its rate φ̇_j
    ("shaft_drive_torque", "N*m"),       # torque the drive delivers to the whole shaft (the same for every lobe)
)
#: the topic of the whole camshaft's samples (sim_node's camshaft mode)
CAMSHAFT_SAMPLES = "camshaft/samples"
CHANNEL_INDEX: dict[str, int] = {n: i for i, n in enumerate(CHANNEL_NAMES)}
N_CHANNELS = len(CHANNELS)


def channel_label(channels=CHANNELS) -> str:
    """``layout.dim[1].label`` of a sample block: ``"time[s],cam_angle[rad],..."``."""
    return ",".join(f"{n}[{u}]" for n, u in channels)


def parse_channel_label(label: str) -> list[tuple[str, str]]:
    """Inverse of :func:`channel_label`; tolerates names without ``[unit]``."""
    out = []
    for item in label.split(","):
        item = item.strip()
        if not item:
            continue
        if item.endswith("]") and "[" in item:
            name, _, unit = item[:-1].partition("[")
            out.append((name, unit))
        else:
            out.append((item, ""))
    return out


@dataclass(frozen=True)
class Topic:
    name: str           # relative name (resolved in the node's namespace); absolute: /diagnostics
    type: str           # ROS 2 type name as rosbags spells it
    qos: str            # key into QOS
    content: str


QOS = {
    # reliability, durability, history depth
    # sensor: 2 s of crank at 1 kHz = sim_node's gap_s, so that a reader stalled for less than the
    # silence that restarts the dynamics still gets every reading (with 200, sim_node stalled ~2 s on a
    # busy machine, lost 1.8 s of readings from its history and restarted on a "gap" the stamps did not have)
    "sensor": ("reliable", "volatile", 2000),
    # samples: ~5 s of blocks at the ~200 blocks/s of 5 ms blocks, so that a monitor stalled for seconds on a
    # busy machine still gets every block (a writer holds only unacknowledged ones: memory only while a reader lags)
    "samples": ("reliable", "volatile", 1000),
    "latched": ("reliable", "transient_local", 1),
    "diagnostics": ("reliable", "volatile", 50),
    "events": ("reliable", "transient_local", 100),
    "clock": ("best_effort", "volatile", 10),
}

#: history depth of the recorder's subscriptions per QOS key: about 10 s of each topic at the demo's
#: rates (crank 1 kHz, blocks and joint states ~200 Hz), so that a recorder whose Python thread is
#: starved on a busy machine loses nothing (Fast DDS's own thread keeps filling the history; the
#: contract's 200 was 0.2 s of crank). KEEP_LAST: a slow recorder never blocks the publishers; the
#: history holds memory only while it is full.
RECORD_DEPTH = {"sensor": 10000, "samples": 2000, "latched": 100, "diagnostics": 1000, "events": 1000,
                "clock": 1000}

#: the statuses go to the absolute /diagnostics whatever the node's namespace (the ROS convention, REP 107:
#: one aggregator reads every node's statuses); every other topic is relative
DIAGNOSTICS_TOPIC = "/diagnostics"

TOPICS: tuple[Topic, ...] = (
    Topic("crank_angle", "sensor_msgs/msg/JointState", "sensor",
          "one encoder reading a message: joint 'crankshaft': position = unwrapped crank angle [rad], "
          "velocity [rad/s]; header.stamp = the reading's instant"),
    Topic("crank_readings", "std_msgs/msg/Float64MultiArray", "sensor",
          "several encoder readings a message (the same content as crank_angle, in time order): N x 3 "
          "time [s], crank_angle [rad], crank_speed [rad/s] (NaN: unknown); an encoder publishes one of the two"),
    Topic("valvetrain/samples", "std_msgs/msg/Float64MultiArray", "samples",
          "block of N samples x C channels at uniform cam-angle spacing (see CHANNELS)"),
    Topic(CAMSHAFT_SAMPLES, "std_msgs/msg/Float64MultiArray", "samples",
          "sim_node camshaft mode: block of L lobes x N samples x C channels (dim[0] label = the lobe names, "
          "see CAMSHAFT_CHANNELS), every lobe of the camshaft in one message"),
    Topic("valvetrain/joint_states", "sensor_msgs/msg/JointState", "sensor",
          "latest state, at most 50 Hz: camshaft [rad, rad/s, N*m], valve [m, m/s, N] (camshaft mode: one "
          "joint per lobe, named as the lobe)"),
    Topic("valvetrain/derived", "std_msgs/msg/String", "latched",
          "JSON: Ω [rad/s], f [Hz], surge [Hz], quasi-static separation speed [rpm], channels, model"),
    Topic("valvetrain/events", "std_msgs/msg/String", "events",
          "JSON: one monitor event (float / bounce / resonance) with cam-angle range, speed, depth"),
    Topic("valvetrain/monitor_params", "std_msgs/msg/String", "latched",
          "JSON: monitor_node's effective configuration (parameters in edge units, Ω and surge in use, "
          "cam-order amplitudes), re-latched on every change; `analyze` reruns a bag with it"),
    Topic(DIAGNOSTICS_TOPIC, "diagnostic_msgs/msg/DiagnosticArray", "diagnostics",
          "monitor and sim_node verdicts: OK / WARN / ERROR / STALE with key-values"),
)
#: contract topics by name without a leading "/" (as bags and ``--topics`` may spell them either way)
TOPIC_BY_NAME = {t.name.lstrip("/"): t for t in TOPICS}

#: joint names in crank_angle and valvetrain/joint_states
CRANK_JOINT = "crankshaft"

#: the two topics a crank reading arrives on (sim_node, the recorder, ``analyze`` and ``replay`` take both)
CRANK_TOPICS: tuple[str, ...] = ("crank_angle", "crank_readings")
#: columns of one reading in a ``crank_readings`` batch (``layout`` as a sample block: dim[0] "reading")
CRANK_READING_CHANNELS: tuple[tuple[str, str], ...] = (("time", "s"), ("crank_angle", "rad"),
                                                       ("crank_speed", "rad/s"))
#: most readings one ``crank_readings`` message may carry (10 s at 1 kHz): a larger one would hold
#: sim_node's executor for seconds, so it is refused whole
MAX_CRANK_BATCH = 10000


def crank_batch_label() -> str:
    """``layout.dim[1].label`` of a ``crank_readings`` message: ``"time[s],crank_angle[rad],crank_speed[rad/s]"``."""
    return channel_label(CRANK_READING_CHANNELS)


def parse_crank_batch(msg):
    """The (N, 3) float64 array (time [s], crank angle [rad], crank speed [rad/s]) of a ``crank_readings``
    message (an rclpy or a rosbags ``Float64MultiArray``). Raises ``ValueError`` naming what is wrong
    when the layout does not describe the data or the columns are not the contract's (checked by name,
    so that the columns may come in any order)."""
    dims = list(msg.layout.dim)
    if len(dims) != 2:
        raise ValueError(f"layout has {len(dims)} dims, expected 2 (reading, channel)")
    n, c = int(dims[0].size), int(dims[1].size)
    if n > MAX_CRANK_BATCH:
        raise ValueError(f"{n:,} readings in one message: more than the {MAX_CRANK_BATCH:,} a batch may carry")
    names = [x for x, _ in parse_channel_label(dims[1].label)]
    if len(names) != c:
        raise ValueError(f"channel label {dims[1].label[:80]!r} names {len(names)} columns, dim[1].size is {c}")
    want = [x for x, _ in CRANK_READING_CHANNELS]
    missing = [x for x in want if x not in names]
    if missing:
        raise ValueError(f"no column {missing[0]!r} (label {dims[1].label[:80]!r})")
    off = int(msg.layout.data_offset)
    data = np.asarray(msg.data, dtype=np.float64)
    if n < 0 or c <= 0 or data.size < off + n * c:
        raise ValueError(f"layout {n} x {c} at offset {off} needs {off + n * c} values, data has {data.size}")
    a = data[off:off + n * c].reshape(n, c)
    return a if names[:3] == want else a[:, [names.index(x) for x in want]]


def unpack_block(msg) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """Inverse of ``ros.common.pack_block``: ``(block N x C float64, [(name, unit), ...])`` of a sample
    block (an rclpy or a rosbags ``Float64MultiArray``; ROS-free, re-exported by ``ros.common``).

    The returned array is a copy (safe to keep). A message whose layout does not match its data
    raises :class:`~valvetrain_twin.errors.InputError`.
    """
    dims = list(msg.layout.dim)
    if len(dims) != 2:
        raise InputError(f"sample block has {len(dims)} layout dims, expected 2 (sample, channels)")
    n, c = int(dims[0].size), int(dims[1].size)
    channels = parse_channel_label(dims[1].label)
    off = int(msg.layout.data_offset)
    data = np.frombuffer(msg.data, dtype=np.float64) if len(msg.data) else np.zeros(0)
    if len(channels) != c or data.size < off + n * c:
        raise InputError(f"sample block layout ({n} x {c}, {len(channels)} channel names) does not match "
                         f"its {data.size} values")
    return data[off:off + n * c].reshape(n, c).copy(), channels


# ------------------------------------------------------------------------------------------------
# Bounded decoders of the serialized (CDR) messages a node takes with ``raw=True`` (issue 11 §6)
#
# rclpy turns a message into Python objects before the callback runs: a 112 MB sample block became
# an array.array, then a numpy copy, then the monitor's history, before any check could look at its
# size (20 of them took monitor_node to 2.6 GB, and it kept 2.4 GB). The twin's nodes take their
# inputs as the CDR bytes instead and read the sizes in the header first: a message over its limit
# is refused before anything proportional to it is allocated; the data of an accepted one is read
# in place (numpy views of the bytes, read-only).

#: largest sample block a reader takes [samples]: 65,536 x 14 channels = 7.3 MB, and at most 16.8 MB with
#: :data:`MAX_BLOCK_CHANNELS` (sim_node sends at most
#: ``block_max_samples``, 16,384 by default; the shared-memory segment of the DDS profile is 8 MiB)
MAX_BLOCK_SAMPLES = 65536
#: most channels (columns) a block may carry: the contract has 14; a reader takes extra ones by name
MAX_BLOCK_CHANNELS = 32
#: largest JSON text a node reads from a ``std_msgs/String`` (``valvetrain/derived``) [bytes]: its
#: overrides are at most 1,000 of 4,096 characters (``config.MAX_OVERRIDES``); a sim_node's is ~3 kB
MAX_JSON_BYTES = 5 * 2 ** 20
#: most joints a ``crank_angle`` JointState may name (the contract's has one: ``crankshaft``)
MAX_JOINTS = 64
_MAX_LABEL = 4096           # longest dimension label [bytes]: the contract's is 220


class _Cdr:
    """Reader of one CDR-encapsulated message (``rmw_fastrtps``: XCDR1 plain, little or big endian;
    XCDR2 plain, whose 8-byte values align to 4). Every read is bounds-checked; a fault is InputError."""

    def __init__(self, buf, what: str):
        self.b = memoryview(buf).cast("B") if not isinstance(buf, (bytes, bytearray)) else buf
        self.what = what
        if len(self.b) < 4:
            raise InputError(f"{what}: {len(self.b)} bytes, not a serialized message")
        kind = self.b[1] | (self.b[0] << 8)
        if kind not in (0x0000, 0x0001, 0x0006, 0x0007):
            raise InputError(f"{what}: CDR encapsulation 0x{kind:04x} not supported (plain XCDR1/XCDR2 only)")
        self.e = "<" if kind & 1 else ">"
        self.align8 = 8 if kind < 0x0006 else 4
        self.p = 4

    def _align(self, n: int) -> None:
        self.p += (-(self.p - 4)) % n

    def _need(self, n: int) -> None:
        if n < 0 or self.p + n > len(self.b):
            raise InputError(f"{self.what}: truncated ({len(self.b)} bytes, {self.p + n} needed)")

    def u32(self) -> int:
        import struct

        self._align(4)
        self._need(4)
        v = struct.unpack_from(self.e + "I", self.b, self.p)[0]
        self.p += 4
        return v

    def string(self, limit: int) -> str:
        n = self.u32()
        if n > limit:
            raise InputError(f"{self.what}: a string of {n:,} bytes (at most {limit:,})")
        self._need(n)
        raw = bytes(self.b[self.p:self.p + n])
        self.p += n
        return raw[:-1].decode("utf-8", "replace") if raw.endswith(b"\0") else raw.decode("utf-8", "replace")

    def f64s(self, limit: int, what: str) -> np.ndarray:
        """A float64 sequence of at most ``limit`` values: a read-only view of the bytes."""
        n = self.u32()
        if n > limit:
            raise InputError(f"{self.what}: {n:,} {what} in one message (at most {limit:,})")
        if n == 0:
            return np.zeros(0)
        self._align(self.align8)
        self._need(8 * n)
        a = np.frombuffer(self.b, dtype=self.e + "f8", count=n, offset=self.p)
        self.p += 8 * n
        return a if self.e == "<" else a.astype("<f8")


def _layout(r: _Cdr, max_dims: int = 8) -> tuple[list[tuple[str, int, int]], int]:
    n = r.u32()
    if n > max_dims:
        raise InputError(f"{r.what}: {n:,} layout dims (at most {max_dims})")
    dims = []
    for _ in range(n):
        label = r.string(_MAX_LABEL)
        dims.append((label, r.u32(), r.u32()))
    return dims, r.u32()


def block_from_cdr(buf, max_samples: int = MAX_BLOCK_SAMPLES) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """:func:`unpack_block` of the serialized bytes of a ``Float64MultiArray`` sample block (the
    callback argument of a ``raw=True`` subscription): ``(block N x C, channels)``, the block a
    read-only view of ``buf``. A block of more than ``max_samples`` samples or
    :data:`MAX_BLOCK_CHANNELS` channels is refused (InputError) from its header, before its data is
    touched; so is a layout that does not match the data."""
    limit = max_samples * MAX_BLOCK_CHANNELS            # values
    if len(buf) > 8 * limit + 65536:
        raise InputError(f"sample block of {len(buf):,} bytes: larger than the {max_samples:,} samples x "
                         f"{MAX_BLOCK_CHANNELS} channels a block may be")
    r = _Cdr(buf, "sample block")
    dims, off = _layout(r)
    if len(dims) != 2:
        raise InputError(f"sample block has {len(dims)} layout dims, expected 2 (sample, channels)")
    n, c = dims[0][1], dims[1][1]
    if n > max_samples or c > MAX_BLOCK_CHANNELS or off > limit:
        raise InputError(f"sample block of {n:,} samples x {c:,} channels (offset {off:,}): larger than the "
                         f"{max_samples:,} x {MAX_BLOCK_CHANNELS} a block may be")
    channels = parse_channel_label(dims[1][0])
    data = r.f64s(2 * limit, "values")
    if len(channels) != c or data.size < off + n * c:
        raise InputError(f"sample block layout ({n} x {c}, {len(channels)} channel names) does not match "
                         f"its {data.size} values")
    return data[off:off + n * c].reshape(n, c), channels


def multiarray_to_cdr(a: np.ndarray, labels: tuple[str, ...]) -> bytes:
    """The serialized bytes (CDR little endian, as rmw_fastrtps writes them) of a ``std_msgs/Float64MultiArray``
    holding the C-contiguous float64 array ``a`` (row-major) with one layout dim per axis: label
    ``labels[i]``, size ``a.shape[i]``, stride the product of the sizes from axis i on; data_offset 0.

    What :func:`valvetrain_twin.ros.common.pack_block` + ``rclpy.serialization.serialize_message`` give (the
    same length and message; the alignment padding, which rclpy leaves uninitialised, is zeros here;
    test/test_contract_cdr.py), without a message object: the header in a few hundred bytes and the data
    in one copy. A 2520 x 14 block: ~20 µs against ~300 µs through the message (1-2 % of
    twin_node's CPU at 2100 rpm and 0.1°, where the blocks are published and recorded as bytes)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != len(labels):
        raise ValueError(f"array of {a.ndim} axes for {len(labels)} labels")
    head = bytearray(b"\x00\x01\x00\x00")                   # encapsulation: CDR_LE, options 0
    head += len(labels).to_bytes(4, "little")
    for i, (lb, size) in enumerate(zip(labels, a.shape)):
        raw = lb.encode("utf-8") + b"\x00"
        head += len(raw).to_bytes(4, "little") + raw
        head += b"\x00" * (-(len(head) - 4) % 4)              # align the sizes to 4 (payload offsets)
        stride = int(np.prod(a.shape[i:], dtype=np.int64))
        head += int(size).to_bytes(4, "little") + stride.to_bytes(4, "little")
    head += (0).to_bytes(4, "little")                          # data_offset
    head += int(a.size).to_bytes(4, "little")                  # sequence length
    head += b"\x00" * (-(len(head) - 4) % 8)                  # float64 data aligned to 8 (also when empty)
    return b"".join((head, memoryview(a.reshape(-1)).cast("B"))) if a.size else bytes(head)   # one copy of the data


def crank_batch_from_cdr(buf) -> np.ndarray:
    """:func:`parse_crank_batch` of the serialized bytes of a ``crank_readings`` message: more than
    :data:`MAX_CRANK_BATCH` readings are refused from the header (ValueError, as parse_crank_batch)."""
    try:
        r = _Cdr(buf, "crank_readings message")
        dims, off = _layout(r)
        if len(dims) != 2:
            raise ValueError(f"layout has {len(dims)} dims, expected 2 (reading, channel)")
        n, c = dims[0][1], dims[1][1]
        if n > MAX_CRANK_BATCH or c > MAX_BLOCK_CHANNELS:
            raise ValueError(f"{n:,} readings of {c:,} columns in one message: more than the {MAX_CRANK_BATCH:,} "
                             f"x {MAX_BLOCK_CHANNELS} a batch may carry")
        data = r.f64s((MAX_CRANK_BATCH + 1) * MAX_BLOCK_CHANNELS, "values")
    except InputError as exc:
        raise ValueError(str(exc)) from None
    return parse_crank_batch(_Raw(dims, off, data))


class _RawDim:
    __slots__ = ("label", "size", "stride")

    def __init__(self, label, size, stride):
        self.label, self.size, self.stride = label, size, stride


class _RawLayout:
    __slots__ = ("dim", "data_offset")

    def __init__(self, dim, data_offset):
        self.dim, self.data_offset = dim, data_offset


class _Raw:
    """A Float64MultiArray-like view (``layout.dim[i].label/size``, ``layout.data_offset``, ``data``).
    (Plain slotted objects: it made three classes a crank message with ``type()``, ~20 µs and three
    reference cycles for the garbage collector every 20 ms.)"""

    __slots__ = ("layout", "data")

    def __init__(self, dims, off, data):
        self.layout = _RawLayout([_RawDim(lb, s, st) for lb, s, st in dims], off)
        self.data = data


def joint_state_from_cdr(buf) -> tuple[float, list[str], np.ndarray, np.ndarray]:
    """(stamp [s], names, positions, velocities) of the serialized bytes of a ``sensor_msgs/JointState``;
    more than :data:`MAX_JOINTS` names or values are refused from their counts (InputError)."""
    r = _Cdr(buf, "JointState")
    sec = r.u32()
    sec = sec - 2 ** 32 if sec >= 2 ** 31 else sec          # int32
    nsec = r.u32()
    r.string(_MAX_LABEL)                                     # frame_id
    n = r.u32()
    if n > MAX_JOINTS:
        raise InputError(f"JointState: {n:,} joint names (at most {MAX_JOINTS})")
    names = [r.string(_MAX_LABEL) for _ in range(n)]
    pos = r.f64s(MAX_JOINTS, "positions")
    vel = r.f64s(MAX_JOINTS, "velocities")
    return sec + 1e-9 * nsec, names, pos, vel


def string_from_cdr(buf, max_bytes: int = MAX_JSON_BYTES) -> str:
    """The text of the serialized bytes of a ``std_msgs/String``; longer than ``max_bytes`` is refused
    (InputError) from the message size, before it is decoded."""
    if len(buf) > max_bytes + 16:
        raise InputError(f"String message of {len(buf):,} bytes: more than the {max_bytes:,} a node reads")
    return _Cdr(buf, "String message").string(max_bytes + 1)


def unpack_camshaft_block(msg) -> tuple[np.ndarray, list[str], list[tuple[str, str]]]:
    """``(array L x N x C float64, lobe names, [(name, unit), ...])`` of a ``camshaft/samples`` message
    (an rclpy or a rosbags ``Float64MultiArray``; a copy). A layout that does not match its data raises
    :class:`~valvetrain_twin.errors.InputError`."""
    dims = list(msg.layout.dim)
    if len(dims) != 3:
        raise InputError(f"camshaft block has {len(dims)} layout dims, expected 3 (lobe, sample, channel)")
    L, n, c = int(dims[0].size), int(dims[1].size), int(dims[2].size)
    lobes = [x.strip() for x in dims[0].label.split(",") if x.strip()]
    channels = parse_channel_label(dims[2].label)
    off = int(msg.layout.data_offset)
    data = np.frombuffer(msg.data, dtype=np.float64) if len(msg.data) else np.zeros(0)
    if len(lobes) != L or len(channels) != c or data.size < off + L * n * c:
        raise InputError(f"camshaft block layout ({L} lobes named {len(lobes)}, {n} x {c}, {len(channels)} channel "
                         f"names) does not match its {data.size} values")
    return data[off:off + L * n * c].reshape(L, n, c).copy(), lobes, channels
