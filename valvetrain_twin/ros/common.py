"""Shared rclpy helpers of the twin's nodes (the only ros/ module every node imports).

Stable API (monitor_node and recorder_node use it; keep these signatures):

* :func:`qos_profile` — a ``QoSProfile`` from a key of :data:`valvetrain_twin.contract.QOS`.
* :func:`pack_block` / :func:`unpack_block` — sample blocks (N x C float64) <-> ``Float64MultiArray``
  in the layout of :mod:`valvetrain_twin.contract` (``data`` filled from bytes, never element-wise).
* :func:`stamp_to_sec` / :func:`sec_to_stamp` — ``builtin_interfaces/Time`` <-> float seconds.
* :func:`diag_status` / :func:`diag_array` — ``diagnostic_msgs`` messages from plain Python values.
* :func:`json_msg` / :func:`parse_json_msg` — ``std_msgs/String`` carrying JSON.
* :func:`make_executor` — the executor every node uses (``EventsExecutor`` when present, else
  ``SingleThreadedExecutor``), :func:`spin_until` — the loop that drives it with ``spin_once``
  (``EventsExecutor.spin()`` busy-loops at 100 % CPU without running callbacks in rclpy 9.1.2).
* :func:`declare` — declare one parameter with a ``ParameterDescriptor`` (description, range,
  read-only), typed from its default (an empty list needs ``array_type``).
* :func:`use_twin_dds_profile` — point Fast DDS at ``config/fastdds_profile.xml`` (8 MiB
  shared-memory segment) before ``rclpy.init``, unless a profile file is already chosen.
* :class:`Shutdown` + :func:`run_node` — ``main()`` of a node: init without rclpy's signal handlers,
  SIGINT/SIGTERM set a flag, the loop ends, the node is destroyed and ``rclpy`` shut down; a
  :class:`~valvetrain_twin.errors.TwinError` raised while building the node is logged on one line
  and gives exit code 2 (no traceback).

Why these executors: measured on rclpy 9.1.2 between two processes, the SingleThreadedExecutor
delivers at most ~3-4k messages/s, the MultiThreadedExecutor loses messages even at 1 kHz, the
EventsExecutor delivers 10 kHz reliable (docs/architecture.md, "Executors").
"""

from __future__ import annotations

import array
import json
import math
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..contract import CHANNELS, QOS, channel_label, parse_channel_label, unpack_block  # noqa: F401 - re-exported
from ..errors import ConfigError, InputError, TwinError
from .ticks import create_tick, run_due, soft_ticks, ticks_of  # noqa: F401 - create_tick re-exported

__all__ = [
    "qos_profile", "pack_block", "unpack_block", "stamp_to_sec", "sec_to_stamp", "diag_status",
    "diag_array", "json_msg", "parse_json_msg", "make_executor", "spin_until", "Shutdown", "run_node",
    "LEVELS", "declare", "level_name", "use_twin_dds_profile", "DDS_PROFILE_FILE", "dds_exposure",
    "events_executor_available",
]

# ------------------------------------------------------------------------------------ middleware

#: the twin's Fast DDS participant profile (shipped in config/, installed to share/valvetrain_twin/config)
DDS_PROFILE_FILE = "fastdds_profile.xml"               # loopback only (the default)
DDS_NETWORK_PROFILE_FILE = "fastdds_profile_network.xml"  # every interface (a bench network)
_PROFILE_VARS = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")


def use_twin_dds_profile(environ=None) -> str | None:
    """Make Fast DDS load the twin's participant profile; return its path (None: left alone).

    Sets ``FASTDDS_DEFAULT_PROFILES_FILE`` to ``config/fastdds_profile.xml`` in ``environ``
    (default ``os.environ``, read by Fast DDS when this process creates its first participant, i.e.
    call it before ``rclpy.init``; child processes inherit it). The profile keeps Fast DDS's
    transports (shared memory + UDPv4) with an 8 MiB shared-memory segment instead of 512 KiB:
    large sample blocks (fine spacing or high speed) otherwise stall at the segment (see the XML
    file's header for the measurement). It also sets ``RMW_FASTRTPS_USE_QOS_FROM_XML=1`` (unless set)
    so that rmw_fastrtps takes the profile's endpoint defaults: rmw's own, except that readers free
    a sample's payload once it is taken (``DYNAMIC`` history memory; with rmw's
    ``PREALLOCATED_WITH_REALLOC`` a reader kept every buffer at the largest message it ever got).
    Left alone when the user already names a profile file
    (``FASTDDS_DEFAULT_PROFILES_FILE`` / ``FASTRTPS_DEFAULT_PROFILES_FILE``, even empty), when
    ``RMW_IMPLEMENTATION`` is not a Fast DDS one, or when the file is missing.
    """
    import os

    env = os.environ if environ is None else environ
    if any(v in env for v in _PROFILE_VARS):
        return None
    rmw = env.get("RMW_IMPLEMENTATION", "")
    if rmw and "fastrtps" not in rmw and "fastdds" not in rmw:
        return None
    try:
        from ..config import default_config_path

        path = str(default_config_path(DDS_PROFILE_FILE))
    except ConfigError:
        return None
    env["FASTDDS_DEFAULT_PROFILES_FILE"] = path
    # the profile's endpoint defaults (readers free a payload once taken: memory per message bounded)
    # are read only with this; an explicit choice of the user is kept
    env.setdefault("RMW_FASTRTPS_USE_QOS_FROM_XML", "1")
    return path


def dds_exposure(environ=None) -> str:
    """One line saying where this process's DDS participant can be reached (logged by every node at
    start): the twin's loopback-only profile, the bench-network profile, the user's own profile, or
    another RMW's defaults; with the domain and the discovery range."""
    import os

    env = os.environ if environ is None else environ
    dom = f"ROS_DOMAIN_ID {env.get('ROS_DOMAIN_ID', '0') or '0'}, discovery range " \
          f"{env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') or 'SUBNET (default)'}"
    rmw = env.get("RMW_IMPLEMENTATION", "")
    if rmw and "fastrtps" not in rmw and "fastdds" not in rmw:
        return f"DDS: {rmw} with its own transports and interfaces ({dom})"
    path = env.get("FASTDDS_DEFAULT_PROFILES_FILE") or env.get("FASTRTPS_DEFAULT_PROFILES_FILE") or ""
    name = os.path.basename(path)
    if name == DDS_PROFILE_FILE:
        return f"DDS: reachable from this host only (loopback; {path}; {dom})"
    if name == DDS_NETWORK_PROFILE_FILE:
        return (f"DDS: reachable on every interface ({path}): any host on the domain can subscribe and set "
                f"parameters ({dom})")
    if path:
        return f"DDS: the Fast DDS profile {path} decides the interfaces ({dom})"
    return f"DDS: Fast DDS defaults, reachable on every interface ({dom})"


# --------------------------------------------------------------------------------------------- QoS

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def qos_profile(key: str, depth: int | None = None) -> QoSProfile:
    """``QoSProfile`` for a key of ``contract.QOS`` (``"sensor"``, ``"samples"``, ``"latched"``, ...).

    ``depth`` overrides the history depth (KEEP_LAST). An unknown key raises KeyError (a bug, not
    a user error).
    """
    rel, dur, dep = QOS[key]
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth if depth is not None else dep),
                      reliability=_RELIABILITY[rel], durability=_DURABILITY[dur])


# ------------------------------------------------------------------------------------ sample blocks

def pack_block(block: np.ndarray, channels: Sequence[tuple[str, str]] = CHANNELS, msg=None):
    """A ``std_msgs/Float64MultiArray`` holding ``block`` (N x C float64, row-major) per the contract.

    ``layout.dim[0]`` = ("sample", N, N*C), ``layout.dim[1]`` = (channel label, C, C); ``data`` is
    an ``array.array('d')`` filled straight from the array's buffer (``frombytes(memoryview)``): for
    7723 x 14 doubles 12.5 µs, against 324 µs through ``array.array('d', a.tobytes())`` (a fresh
    865 kB bytes object per block, its pages faulted in each time) and far more for a numpy
    assignment. ``msg`` may be a message to reuse.
    """
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    a = np.ascontiguousarray(block, dtype=np.float64)
    if a.ndim == 1:
        a = a.reshape(-1, len(channels)) if a.size else a.reshape(0, len(channels))
    if a.ndim != 2 or a.shape[1] != len(channels):
        raise ValueError(f"block of shape {a.shape} does not match {len(channels)} channels")
    n, c = a.shape
    m = msg if msg is not None else Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label="sample", size=n, stride=n * c),
                    MultiArrayDimension(label=channel_label(channels), size=c, stride=c)]
    m.layout.data_offset = 0
    data = array.array("d")
    if a.size:
        data.frombytes(memoryview(a).cast("B"))   # one copy, no bytes object in between (see above)
    m.data = data
    return m


def pack_camshaft_block(block: np.ndarray, lobes: Sequence[str], channels: Sequence[tuple[str, str]], msg=None):
    """A ``std_msgs/Float64MultiArray`` of a ``camshaft/samples`` block (L x N x C, lobe-major): dims
    (lobe names, L, L*N*C), ("sample", N, N*C), (channel label, C, C) (:mod:`valvetrain_twin.contract`)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    a = np.ascontiguousarray(block, dtype=np.float64)
    if a.ndim != 3 or a.shape[0] != len(lobes) or a.shape[2] != len(channels):
        raise ValueError(f"camshaft block of shape {a.shape} does not match {len(lobes)} lobes x {len(channels)} channels")
    L, n, c = a.shape
    m = msg if msg is not None else Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=",".join(lobes), size=L, stride=L * n * c),
                    MultiArrayDimension(label="sample", size=n, stride=n * c),
                    MultiArrayDimension(label=channel_label(channels), size=c, stride=c)]
    m.layout.data_offset = 0
    data = array.array("d")
    if a.size:
        data.frombytes(memoryview(a).cast("B"))
    m.data = data
    return m


# ------------------------------------------------------------------------------------------- time

def stamp_to_sec(stamp) -> float:
    """``builtin_interfaces/Time`` -> seconds (float)."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def clock_now_s(node) -> float:
    """The node's clock now [s]: ``time.time()`` while it is system time (what rclpy's ROS clock reads
    without ``use_sim_time``), its ``now()`` while ``/clock`` drives it. A message path reads it once a
    message: rclpy's ``Clock.now()`` builds a Time object each call (7 µs against 2.4 µs here, 1.5 % of twin_node's
    profile samples)."""
    clock = node.get_clock()
    try:
        sim = clock.ros_time_is_active
    except AttributeError:          # a steady or system clock: not ROS time
        sim = False
    return clock.now().nanoseconds * 1e-9 if sim else time.time()


def sec_to_stamp(t: float, stamp=None):
    """Seconds -> ``builtin_interfaces/Time`` (``stamp`` reused when given). Negative t clamps to 0."""
    from builtin_interfaces.msg import Time

    s = stamp if stamp is not None else Time()
    t = max(0.0, float(t)) if math.isfinite(t) else 0.0
    sec = int(math.floor(t))
    ns = int(round((t - sec) * 1e9))
    if ns >= 1_000_000_000:
        sec, ns = sec + 1, ns - 1_000_000_000
    s.sec, s.nanosec = sec, ns
    return s


# ------------------------------------------------------------------------------------- parameters

def declare(node, name: str, default: Any, description: str, lo: float | None = None, hi: float | None = None,
            read_only: bool = False, array_type: str | None = None, constraints: str = ""):
    """Declare parameter ``name`` on ``node`` with a descriptor; returns its (possibly overridden) value.

    ``lo``/``hi`` give a ``FloatingPointRange`` for floats, an ``IntegerRange`` for ints (rclpy
    enforces them on every set). ``array_type`` ('double' | 'string' | 'integer') types an empty
    list default. Doubles must be written ``1.0`` in YAML params files. An override (``-p`` or a
    params file) out of range or of the wrong type raises :class:`~valvetrain_twin.errors.ConfigError`
    naming the parameter (one line and exit 2 through :func:`run_node`, not rclpy's traceback).
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    try:
        return _declare(node, name, default, description, lo, hi, read_only, array_type, constraints)
    except InvalidParameterValueException as exc:
        reason = str(exc).split("Reason: ", 1)[-1].removesuffix(f": {name}")
        raise ConfigError(f"{node.get_name()} parameter {name}: {reason}",
                          "give a value inside the range (see the node's params file)", path=name) from None
    except InvalidParameterTypeException as exc:
        raise ConfigError(f"{node.get_name()} parameter {name}: {str(exc).removesuffix(f': {name}')}",
                          f"write it like the default {default!r}; doubles as 1.0", path=name) from None


def declare_all(node, params, read_only: bool = False) -> dict[str, Any]:
    """Declare every :class:`~valvetrain_twin.schema.NodeParam` of ``params`` (a node's parameter table,
    its one source of defaults, ranges and descriptions) with :func:`declare`; returns {name: value}."""
    return {k: declare(node, k, p.default, p.description, lo=p.lo, hi=p.hi, read_only=read_only,
                       array_type=p.array_type, constraints=p.constraints) for k, p in params.items()}


def _declare(node, name, default, description, lo, hi, read_only, array_type, constraints):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

    d = ParameterDescriptor(name=name, description=description, read_only=read_only,
                            additional_constraints=constraints)
    if isinstance(default, bool):
        d.type = ParameterType.PARAMETER_BOOL
    elif isinstance(default, int):
        d.type = ParameterType.PARAMETER_INTEGER
        if lo is not None or hi is not None:
            d.integer_range = [IntegerRange(from_value=int(lo if lo is not None else -2**62),
                                            to_value=int(hi if hi is not None else 2**62), step=0)]
    elif isinstance(default, float):
        d.type = ParameterType.PARAMETER_DOUBLE
        if lo is not None or hi is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo if lo is not None else -1e300),
                                                         to_value=float(hi if hi is not None else 1e300), step=0.0)]
    elif isinstance(default, str):
        d.type = ParameterType.PARAMETER_STRING
    elif isinstance(default, (list, tuple)):
        kind = array_type or ("double" if all(isinstance(v, float) for v in default) and default else
                              "string" if default and all(isinstance(v, str) for v in default) else
                              "integer" if default else "double")
        d.type = {"double": ParameterType.PARAMETER_DOUBLE_ARRAY, "string": ParameterType.PARAMETER_STRING_ARRAY,
                  "integer": ParameterType.PARAMETER_INTEGER_ARRAY}[kind]
        default = list(default)
        if not default:
            # rclpy types an empty list as a byte array: declare typed-but-unset, then set [] typed
            from rclpy.parameter import Parameter

            ptype = {ParameterType.PARAMETER_DOUBLE_ARRAY: Parameter.Type.DOUBLE_ARRAY,
                     ParameterType.PARAMETER_STRING_ARRAY: Parameter.Type.STRING_ARRAY,
                     ParameterType.PARAMETER_INTEGER_ARRAY: Parameter.Type.INTEGER_ARRAY}[d.type]
            p = node.declare_parameter(name, ptype, d)
            if p.type_ == Parameter.Type.NOT_SET:
                if read_only:   # a read-only parameter cannot be set after its declaration: it stays unset = []
                    return []
                node.set_parameters([Parameter(name, ptype, [])])
            return list(node.get_parameter(name).value)
    return node.declare_parameter(name, default, d).value


# ------------------------------------------------------------------------------------ diagnostics

#: level name -> diagnostic_msgs/DiagnosticStatus level byte value
LEVELS = {"OK": 0, "WARN": 1, "ERROR": 2, "STALE": 3}


def diag_status(name: str, level: str, message: str, values: Mapping[str, Any] | None = None,
                hardware_id: str = "valvetrain_twin"):
    """A ``diagnostic_msgs/DiagnosticStatus``; ``level`` is 'OK' | 'WARN' | 'ERROR' | 'STALE'.

    Values are rendered with ``str`` (floats with ``%.6g``) so that a person can read them.
    """
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    st = DiagnosticStatus()
    st.level = bytes([LEVELS[level]])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    kv = []
    for k, v in (values or {}).items():
        if isinstance(v, float):
            v = f"{v:.6g}"
        kv.append(KeyValue(key=str(k), value=str(v)))
    st.values = kv
    return st


def diag_array(statuses: Iterable, stamp=None):
    """A ``diagnostic_msgs/DiagnosticArray`` of ``statuses`` (``stamp``: builtin Time or None)."""
    from diagnostic_msgs.msg import DiagnosticArray

    arr = DiagnosticArray()
    if stamp is not None:
        arr.header.stamp = stamp
    arr.status = list(statuses)
    return arr


def level_name(level) -> str:
    """Level name of a DiagnosticStatus level (bytes or int)."""
    v = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
    for k, n in LEVELS.items():
        if n == v:
            return k
    return str(v)


# ------------------------------------------------------------------------------------------- JSON

def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def json_msg(obj: Any):
    """``std_msgs/String`` with ``obj`` as JSON (non-finite floats become null)."""
    from std_msgs.msg import String

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, np.generic):
            return clean(x.item())
        return x

    return String(data=json.dumps(clean(obj), default=_json_default, allow_nan=False))


def parse_json_msg(msg) -> Any:
    """Inverse of :func:`json_msg`; malformed JSON raises InputError."""
    try:
        return json.loads(msg.data)
    except (ValueError, TypeError) as exc:
        raise InputError(f"malformed JSON in std_msgs/String: {exc}") from None


# ------------------------------------------------------------------------- executor and shutdown

def events_executor_available() -> bool:
    """True when :func:`make_executor` gives the EventsExecutor (``rclpy.experimental``). Coroutine
    callbacks that await a future set by another thread (:mod:`.param_service`) need it: rclpy's
    SingleThreadedExecutor re-runs a pending task at every turn and starves the node's timers."""
    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401
    except Exception:  # noqa: BLE001 - not in every distro
        return False
    return True


def make_executor(kind: str = "auto"):
    """Executor for a node: ``"events"`` (rclpy.experimental.EventsExecutor), ``"single"`` or
    ``"auto"`` (events when importable). Drive it with :func:`spin_until`, never ``spin()``."""
    if kind in ("auto", "events"):
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except Exception:  # noqa: BLE001 - not in every distro
            if kind == "events":
                raise
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


class Shutdown:
    """A stop flag set by SIGINT / SIGTERM (or by code: ``request()``), read by :func:`spin_until`.

    ``install()`` registers the handlers (main thread only); the previous ones are restored by
    ``restore()``. A second SIGINT while stopping raises KeyboardInterrupt (escape hatch).
    """

    def __init__(self):
        self._event = threading.Event()
        self.signal: int | None = None
        self._old: dict[int, Any] = {}

    def request(self, signum: int | None = None) -> None:
        self.signal = signum
        self._event.set()

    @property
    def requested(self) -> bool:
        return self._event.is_set()

    def _handler(self, signum, frame):  # noqa: ARG002
        if self._event.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.request(signum)

    def install(self) -> "Shutdown":
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
        return self

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()


def spin_until(executor, stop: Callable[[], bool] | Shutdown | None = None, timeout: float | None = None,
               period: float = 0.05, context=None) -> bool:
    """Run ``executor.spin_once(period)`` until ``stop()`` is true, ``timeout`` [s] passes, or the
    rclpy context shuts down. Returns True when stopped by ``stop``/context, False on timeout.

    This is the only loop the nodes use: with the EventsExecutor it is the ``spin_once`` path that
    runs callbacks (its ``spin()`` spins without running them in rclpy 9.1.2). It also runs the
    nodes' ticks (:mod:`valvetrain_twin.ros.ticks`: periodic callbacks without rclpy timers) between
    the ``spin_once`` calls, and waits no longer than the next tick.
    """
    if isinstance(stop, Shutdown):
        flag = stop
        stop = lambda: flag.requested  # noqa: E731
    end = None if timeout is None else time.monotonic() + timeout
    from rclpy.executors import ExternalShutdownException

    ticks = ticks_of(executor)
    while True:
        if stop is not None and stop():
            return True
        if not rclpy.ok(context=context):
            return True
        now = time.monotonic()
        if end is not None and now >= end:
            return False
        wait = period if end is None else max(0.0, min(period, end - now))
        if ticks:
            wait = max(0.0, min(wait, run_due(ticks, now) - now))
        try:
            executor.spin_once(timeout_sec=wait)
        except (ExternalShutdownException, KeyboardInterrupt):
            return True


#: every node returns the heap memory it freed to the system this often [s wall] (:func:`trim_heap`)
TRIM_PERIOD_S = 10.0
_TRIM: list = []


def trim_heap() -> bool:
    """``malloc_trim(0)`` of glibc: give the free parts of the heap back to the system. After a
    backlog (a starved node, DDS histories full, then taken and freed) glibc keeps the freed memory
    in its arenas: over a soak on a busy machine each node's RSS rose by tens of MB with every
    overload and never came down (``docs/reliability.md``, "Recorder memory"). False where there is
    no glibc (the call is skipped)."""
    if not _TRIM:
        try:
            import ctypes

            fn = ctypes.CDLL("libc.so.6").malloc_trim
            fn.argtypes, fn.restype = [ctypes.c_size_t], ctypes.c_int
            _TRIM.append(fn)
        except (OSError, AttributeError):
            _TRIM.append(None)
    fn = _TRIM[0]
    if fn is None:
        return False
    fn(0)
    return True


#: glibc malloc of the nodes' processes (:func:`tune_malloc`): allocations below this come from the heap [bytes]
MMAP_THRESHOLD_BYTES = 4 << 20
#: and freed heap memory is given back at once only above this (else by :func:`trim_heap`, every 10 s) [bytes]
TRIM_THRESHOLD_BYTES = 64 << 20


def tune_malloc(environ=None) -> bool:
    """glibc ``mallopt``: allocations up to :data:`MMAP_THRESHOLD_BYTES` from the heap, the heap's top
    given back above :data:`TRIM_THRESHOLD_BYTES` (and every ``TRIM_PERIOD_S`` by :func:`trim_heap`).

    Why: Fast DDS's DYNAMIC history memory (config/fastdds_profile.xml) allocates every sample's payload
    when it is written or arrives and frees it when it leaves. A sample block of 2520 x 14 doubles is
    282 kB, above glibc's default 128 kB mmap threshold: each publish was an mmap, ~70 page faults and
    an munmap. Measured (``benchmarks/bench_ros_overheads.py`` with the equivalent
    ``--malloc default|tuned``): 1030-1490 -> 520-830 µs a published block (docs/benchmarks.md §7i).
    Larger allocations (a flooding peer's huge messages) are still mapped and unmapped at once. A
    setting of the user's (the ``MALLOC_*_`` environment variables) is left alone. False where there is
    no glibc."""
    env = environ if environ is not None else os.environ
    if any(k in env for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")):
        return False
    from ..memory import set_malloc_thresholds

    return set_malloc_thresholds(MMAP_THRESHOLD_BYTES, TRIM_THRESHOLD_BYTES)


def settle_heap() -> int:
    """Collect once, then move every object alive now into the collector's permanent generation
    (``gc.freeze``): the modules, numba dispatchers, message types and nodes of a started process are
    never garbage, but every full collection walked them. A full collection of a started twin_node took
    tens of ms here, and several times that on a quarter of a core, where it stalled the stream by up to
    0.3 s once a minute (docs/benchmarks.md §7l). What is created afterwards is collected as usual.

    A frozen object that becomes garbage is still freed by its reference count, but not if it is in a
    reference cycle. sim_node's model, replaced by a parameter change, is freed (tested:
    ``test_message_memory``); a caller that drops cyclic structures built at start can call this again
    (the frozen objects are thawed, collected once, what is alive frozen anew), at the price of one full
    collection on its thread: ~0.1 s on a loaded machine, which is why sim_node does not do it on a
    parameter change (its stream may not pause that long). Returns the objects frozen."""
    import gc

    gc.unfreeze()
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def run_node(factory: Callable[[], Any], args: list[str] | None = None, name: str = "node",
             executor_kind: str = "auto") -> int:
    """``main()`` body of a node: init rclpy (without its signal handlers), build the node with
    ``factory()``, spin it with :func:`spin_until` until SIGINT/SIGTERM or until the node sets
    ``node.done = True`` (finite runs), then destroy it and shut down. Returns the exit code
    (0, or 2 for a TwinError while building; ``node.exit_code`` when the node sets one).

    The node may define ``on_shutdown()`` (called before destruction, e.g. to flush a file).
    """
    return run_nodes(lambda: [factory()], args=args, name=name, executor_kind=executor_kind)


def run_nodes(factory: Callable[[], list], args: list[str] | None = None, name: str = "node",
              executor_kind: str = "auto") -> int:
    """:func:`run_node` for several nodes in one process (``twin_node``): ``factory()`` returns the
    nodes, all spun by one executor; the run ends when any sets ``done``; ``on_shutdown()`` hooks run
    in the list's order, the nodes are destroyed in reverse order."""
    from rclpy.signals import SignalHandlerOptions

    stop = Shutdown().install()
    use_twin_dds_profile()
    tune_malloc()
    argv = list(args if args is not None else sys.argv)
    if "--log-file-name" not in argv:  # rcl's file log <name>_<pid>_<ms>.log, not python3_<pid>_<ms>.log
        argv += ["--ros-args", "--log-file-name", name]
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - RCLError: a malformed --params-file or --ros-args
        why = " ".join(str(exc).split())
        pf = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]
        print(f"[{name}] error: the ROS arguments were refused: {why[:300]}"
              + (f"\n  fix the params file ({', '.join(pf)}: YAML of <node>: ros__parameters: name: value)"
                 if pf else "\n  check --ros-args (-p name:=value, --params-file FILE, -r from:=to)"),
              file=sys.stderr, flush=True)
        stop.restore()
        return 2
    nodes: list = []
    executor = None
    code = 0
    try:
        try:
            with soft_ticks():          # the nodes' periodic callbacks run by spin_until, not rclpy timers
                nodes = list(factory())
                create_tick(nodes[0], TRIM_PERIOD_S, trim_heap)
        except TwinError as exc:
            print(f"[{name}] error: {exc}", file=sys.stderr, flush=True)
            return 2
        nodes[0].get_logger().info(dds_exposure())
        executor = make_executor(executor_kind)
        for node in nodes:
            executor.add_node(node)
        settle_heap()                   # before the stream: full collections no longer walk the start-up's objects
        spin_until(executor, lambda: stop.requested or any(bool(getattr(n, "done", False)) for n in nodes))
        code = max((int(getattr(n, "exit_code", 0) or 0) for n in nodes), default=0)
        for node in nodes:
            hook = getattr(node, "on_shutdown", None)
            if hook is not None:
                hook()
        code = max([code] + [int(getattr(n, "exit_code", 0) or 0) for n in nodes])  # a failed close counts
    except KeyboardInterrupt:
        code = 0
    finally:
        try:
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001 - best effort at exit
            pass
        for node in reversed(nodes):
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        try:
            if rclpy.ok():
                rclpy.shutdown()
        except Exception:  # noqa: BLE001
            pass
        stop.restore()
    return code
