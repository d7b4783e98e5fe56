"""The topic contract of the twin, free of ROS imports (used by nodes, recorder and analysis).

Only standard interfaces are used, so that live topics work on a PyPI-only machine where no custom
.msg can be built. The README's topic table is generated from / kept true with this module.

Sample blocks (``valvetrain/samples``, ``std_msgs/msg/Float64MultiArray``):
  * ``layout.dim[0]`` = (label ``"sample"``, size N, stride N*C)
  * ``layout.dim[1]`` = (label = comma-separated ``name[unit]`` of the C channels, size C, stride C)
  * ``data`` row-major N x C, samples at uniform cam-angle spacing, in cam-angle order.
"""

from __future__ import annotations

from dataclasses import dataclass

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
          "joint 'crankshaft': position = unwrapped crank angle [rad], velocity [rad/s]; header.stamp"),
    Topic("valvetrain/samples", "std_msgs/msg/Float64MultiArray", "samples",
          "block of N samples x C channels at uniform cam-angle spacing (see CHANNELS)"),
    Topic("valvetrain/joint_states", "sensor_msgs/msg/JointState", "sensor",
          "latest state, at most 50 Hz: camshaft [rad, rad/s, N*m], valve [m, m/s, N]"),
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
