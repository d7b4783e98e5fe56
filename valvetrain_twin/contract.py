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
    name: str           # relative name (resolved in the node's namespace)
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
    Topic("diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "diagnostics",
          "monitor and sim_node verdicts: OK / WARN / ERROR / STALE with key-values"),
)
TOPIC_BY_NAME = {t.name: t for t in TOPICS}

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
