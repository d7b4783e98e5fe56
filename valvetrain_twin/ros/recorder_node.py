"""``recorder`` — writes the twin's topics to a rosbag2 bag (what ``ros2 bag record`` does, without ros2cli).

Subscribes to every topic of the contract (or ``topics``) with ``raw=True``: the CDR bytes that
arrive are written as they are (no deserialise/serialise), stamped with the receive time of the
node's clock, through :class:`valvetrain_twin.record.bag.BagWriter` (MCAP or sqlite3, version 9,
definitions and the publishers' offered QoS embedded, optional zstd, split by size/duration).

Nothing lost without a word (measured on 2 cores with two CPU burners, ``docs/reliability.md``):

* The subscriptions are KEEP_LAST with the recorder's own depths (:data:`valvetrain_twin.contract.RECORD_DEPTH`,
  about 10 s of each topic at the demo's rates; ``queue_depth`` overrides), not the contract's 200:
  Fast DDS's reader thread keeps filling that history while the Python callback is starved, and
  with depth 200 a starved recorder lost crank messages after 0.2 s. KEEP_LAST (not KEEP_ALL)
  so that a slow recorder never blocks the twin's publishers. The history costs memory only
  while it is full.
* The executor thread only appends the bytes to a queue; a writer thread serialises them to the
  bag (chunk compression, file I/O and the Rerun view happen there), so the take from DDS never
  waits on the disk. The queue is bounded (``max_queue_mb``): a message that does not fit is
  counted as dropped by the recorder, never silently lost.
* On SIGINT/SIGTERM the recorder first drains what DDS still holds (until it waited
  ``drain_quiet_s`` without a message, at most ``drain_max_s``), then the writer thread empties the
  queue, then the bag is closed.
* Per topic it counts what it received, what it dropped (queue full) and what the middleware
  reported lost (``message_lost`` events); ``metadata.yaml`` carries them as ``custom_data``
  ``recorder_stats`` (JSON), and the closing line prints them. ``analyze`` compares them and the
  bag with what the publishers say they published.

Stopping: SIGINT / SIGTERM end the spin loop (``common.run_node``), ``on_shutdown`` closes the bag
(summary + metadata.yaml). A SIGKILL loses at most ``flush_period_s`` (0.5 s) of messages: a timer
flushes the pending chunk to the file (see ``record/bag.py``). A full disk logs one error line,
keeps what was written and exits with code 1.

Run: ``recorder --ros-args -p output:=bags/run1 -p compression:=zstd``
(``ros2 run valvetrain_twin recorder ...`` on a distro; ``valvetrain-twin record`` wraps it).
"""

from __future__ import annotations

import collections
import importlib
import json
import sys
import threading
import time

from rclpy.node import Node

from ..contract import RECORD_DEPTH, TOPIC_BY_NAME, TOPICS
from ..errors import BagError, TwinError
from ..record.bag import COMPRESSIONS, STORAGES, BagWriter, contract_qos, default_bag_path
from .common import declare, qos_profile, run_node
from .ticks import create_tick


def msg_class(msgtype: str):
    """``'std_msgs/msg/String'`` -> the rclpy message class."""
    pkg, _, name = msgtype.partition("/msg/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _to_bag_qos(q):
    """rclpy QoSProfile (a publisher's offered profile) -> rosbags Qos."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def t(d):
        ns = int(d.nanoseconds)
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000) if ns > 0 else QosTime(9223372036, 854775807)

    def e(enum, v):
        try:
            return enum[v.name]
        except (KeyError, AttributeError):
            return enum.UNKNOWN

    return Qos(e(QosHistory, q.history), int(q.depth), e(QosReliability, q.reliability),
               e(QosDurability, q.durability), t(q.deadline), t(q.lifespan), e(QosLiveliness, q.liveliness),
               t(q.liveliness_lease_duration), bool(q.avoid_ros_namespace_conventions))


#: the writer thread wakes every WRITER_TICK_S to drain the queue, or at once when this much waits:
#: woken per message (~450/s in the demo) it contended for the GIL with the executor thread (a py-spy
#: profile of the recorder: Event.set + Condition.wait ~40 % of its samples)
WAKE_BACKLOG_BYTES = 2_000_000
WRITER_TICK_S = 0.05

class Recorder(Node):
    """The recorder node (see module docstring). ``done`` turns True after ``duration_s`` or a write error."""

    def __init__(self, in_process: tuple[str, ...] = (), writer_default: str = "thread", **kwargs):
        """``in_process``: contract topics not subscribed over DDS; their bytes come by :meth:`feed_raw`
        from a node in the same process (``twin_node --record``: the crank batches sim_node took and the
        blocks it published). ``writer_default``: the ``writer`` parameter's default (``twin_node`` asks
        for ``process``: no second Python thread beside the dynamics)."""
        super().__init__("recorder", **kwargs)
        ro = dict(read_only=True)
        g = lambda *a, **k: declare(self, *a, **{**ro, **k})  # noqa: E731
        out = g("output", "", "bag folder to create ('' -> bags/<timestamp>)")
        storage = g("storage", "mcap", "storage plugin: mcap | sqlite3", constraints="one of mcap, sqlite3")
        compression = g("compression", "none", "none | zstd (MCAP chunks / sqlite3 messages)")
        split_mb = g("split_size_mb", 0.0, "start a new file at this size [MB] (0: never)", lo=0.0, hi=1e6)
        split_s = g("split_duration_s", 0.0, "start a new file after this long [s] (0: never)", lo=0.0, hi=1e9)
        flush_s = g("flush_period_s", 0.5, "flush to the file every ... [s] (bounds the loss on a kill)",
                    lo=0.01, hi=10.0)
        topics = g("topics", [t.name for t in TOPICS], "topics to record (relative names resolve in the namespace)",
                   array_type="string")
        self.duration = g("duration_s", 0.0, "stop after this long [s wall] (0: until SIGINT/SIGTERM)", lo=0.0, hi=1e9)
        rerun_mode = g("rerun", "off", "live Rerun view of what is recorded: off | spawn | serve | file")
        rerun_rrd = g("rerun_rrd", "", "with rerun=file (or also with spawn/serve): .rrd file to write")
        rerun_port = g("rerun_port", 9876, "gRPC port of the spawned / served viewer", lo=1, hi=65535)
        depth = g("queue_depth", 0, "history depth of every subscription (0: contract.RECORD_DEPTH per topic)",
                  lo=0, hi=1_000_000)
        max_queue_mb = g("max_queue_mb", 512.0, "largest backlog between DDS and the bag writer [MB]; "
                         "beyond it messages are dropped and counted", lo=1.0, hi=65536.0)
        self.drain_quiet = g("drain_quiet_s", 0.25, "on stop: drain DDS until no message came for this long [s]",
                             lo=0.0, hi=10.0)
        self.drain_max = g("drain_max_s", 2.0, "on stop: drain DDS for at most this long [s]", lo=0.0, hi=60.0)
        writer_mode = g("writer", writer_default, "where the bag is written: thread (a writer thread in this "
                        "process) | process (a child process fed through a pipe: no thread beside the node's work)",
                        constraints="one of thread, process")
        if writer_mode not in ("thread", "process"):
            raise TwinError(f"recorder: writer {writer_mode!r} unknown", "choose thread or process")
        if storage not in STORAGES:
            raise TwinError(f"recorder: storage {storage!r} unknown", f"choose one of: {', '.join(STORAGES)}")
        if compression not in COMPRESSIONS:
            raise TwinError(f"recorder: compression {compression!r} unknown", f"choose one of: {', '.join(COMPRESSIONS)}")
        spec = TOPIC_BY_NAME
        self.rerun = None
        if rerun_mode not in ("off", "spawn", "serve", "file"):
            raise TwinError(f"recorder: rerun {rerun_mode!r} unknown", "choose one of: off, spawn, serve, file")
        custom = {"recorded_by": "valvetrain_twin recorder", "namespace": self.get_namespace()}
        path = out or default_bag_path()
        if rerun_mode == "file" and not rerun_rrd:
            rerun_rrd = str(path) + ".rrd"
        rerun_kw = None if rerun_mode == "off" else dict(
            rrd=rerun_rrd or None, spawn=rerun_mode == "spawn", serve=rerun_mode == "serve",
            grpc_port=int(rerun_port), app_id="valvetrain_twin_live")
        self.in_child = writer_mode == "process"
        if self.in_child:
            from ..record.writer_proc import WriterProcess

            self.writer = WriterProcess(path, storage=storage, compression=compression, split_size=int(split_mb * 1e6),
                                        split_duration=split_s, flush_period=flush_s, custom_data=custom,
                                        rerun=rerun_kw, max_pending=int(max_queue_mb * 1e6))
            rerun_url = self.writer.rerun_url
        else:
            self.writer = BagWriter(path, storage=storage, compression=compression, split_size=int(split_mb * 1e6),
                                    split_duration=split_s, flush_period=flush_s, custom_data=custom)
            self.writer.open()
            rerun_url = None
            if rerun_kw is not None:
                from ..record.rerun_log import TwinRerun

                self.rerun = TwinRerun(rerun_kw.pop("rrd"), **rerun_kw)
                rerun_url = self.rerun.url
        if rerun_url:
            print(f"[recorder] Rerun: connect a viewer with `rerun {rerun_url}`", flush=True)
        self.done = False
        self.exit_code = 0
        self._subs = []
        self._direct: dict = {}       # contract topic name -> callback(bytes), fed in process
        self._types: dict[str, str] = {}
        # executor thread -> writer thread: (key, t_ns, bytes, topic declaration or None)
        self._q: collections.deque = collections.deque()
        self._q_in = 0            # bytes appended (executor thread only)
        self._q_out = 0           # bytes written (writer thread only)
        self._q_max = int(max_queue_mb * 1e6)
        self.queue_peak_bytes = 0
        self._wake = threading.Event()
        self._stop_writer = False
        self._writer_error: Exception | None = None
        self.received: dict[str, int] = {}
        self.dropped: dict[str, int] = {}      # queue full: counted, not written
        self.lost: dict[str, int] = {}         # reported lost by the middleware (message_lost events)
        self.depths: dict[str, int] = {}
        for name in topics:
            t = spec.get(name.lstrip("/"))
            if t is None:
                raise TwinError(f"recorder: topic {name!r} is not a topic of the twin",
                                f"record the contract topics: {', '.join(spec)}")
            cls = msg_class(t.type)
            key = self.resolve_topic_name(t.name)
            d = int(depth) or RECORD_DEPTH[t.qos]
            self.depths[key] = d
            self.received[key] = self.dropped[key] = self.lost[key] = 0
            if t.name in in_process:
                self.depths[key] = 0
                self._direct[t.name] = self._make_cb(t)
                continue
            # an absolute contract topic (/diagnostics) is subscribed as such, in any namespace
            sub = self.create_subscription(cls, t.name if t.name.startswith("/") else name, self._make_cb(t),
                                           qos_profile(t.qos, depth=d), raw=True,
                                           event_callbacks=self._events(key))
            self._subs.append(sub)
        self._t0 = time.monotonic()
        self._thread = None
        if not self.in_child:
            self._thread = threading.Thread(target=self._write_loop, name="bag_writer", daemon=True)
            self._thread.start()
        create_tick(self, min(0.05 if self.in_child else 0.25, flush_s / 2), self._tick)
        self.get_logger().info(f"recording {len(self._subs) + len(self._direct)} topics to {self.writer.path} "
                               f"({storage}, compression {compression}"
                               + (", written by a child process" if self.in_child else "") + ")"
                               + (f"; {', '.join(self._direct)} in process" if self._direct else ""))
        print(f"[recorder] bag: {self.writer.path}", flush=True)

    def _events(self, key):
        """Subscription event callbacks: count what the middleware reports lost on ``key``."""
        from rclpy.event_handler import SubscriptionEventCallbacks

        def lost(info):
            n = int(getattr(info, "total_count_change", 0) or 0)
            self.lost[key] += n
            self.get_logger().warning(f"{key}: {n} message(s) lost in the middleware "
                                      f"({self.lost[key]} so far)", throttle_duration_sec=5.0)

        try:
            return SubscriptionEventCallbacks(message_lost=lost)
        except TypeError:  # an rclpy without message_lost
            return None

    def _make_cb(self, t):
        clock = self.get_clock()
        key = self.resolve_topic_name(t.name)  # stored as ros2 bag record stores it: fully qualified
        q = self._q

        def cb(data: bytes):
            if self.done:
                return
            self.received[key] += 1
            if self.in_child:
                return to_child(data)
            n = len(data)
            if self._q_in - self._q_out + n > self._q_max:
                self._dropped_one(key)
                return
            decl = None
            if key not in self._types:
                decl = self._declaration(key, t)
            q.append((key, clock.now().nanoseconds, data, decl, t))
            self._q_in += n
            backlog = self._q_in - self._q_out
            if backlog > self.queue_peak_bytes:
                self.queue_peak_bytes = backlog
            if backlog > WAKE_BACKLOG_BYTES:   # else the writer drains the queue at its next 50 ms tick
                self._wake.set()

        def to_child(data: bytes):
            w = self.writer
            try:
                if key not in self._types:
                    decl = self._declaration(key, t)
                    w.add_topic(key, decl[0], decl[1], t.name)
                if not w.write(key, clock.now().nanoseconds, data):
                    self._dropped_one(key)
            except BagError as exc:
                if self._writer_error is None:
                    self._writer_error = exc

        return cb

    def _dropped_one(self, key) -> None:
        self.dropped[key] += 1
        self.get_logger().error(f"bag writer {self._q_max / 1e6:.0f} MB behind: messages dropped "
                                f"({sum(self.dropped.values())} so far, counted in the bag's metadata)",
                                throttle_duration_sec=5.0)

    def feed_raw(self, name: str, data: bytes) -> None:
        """One message of in-process topic ``name`` (its CDR bytes), recorded as if received."""
        self._direct[name](data)

    def _declaration(self, key, t):
        """(type, offered QoS) of a topic at its first message (graph query on the executor thread)."""
        qos = []
        try:
            qos = [_to_bag_qos(i.qos_profile) for i in self.get_publishers_info_by_topic(key)]
        except Exception:  # noqa: BLE001 - graph query unavailable: offer the contract profile
            pass
        self._types[key] = t.type
        return t.type, (qos or [contract_qos(t.qos)])

    # ------------------------------------------------------------------------------ writer thread
    def _write_loop(self):
        """The only thread that touches the BagWriter (and the Rerun view) after ``__init__``."""
        q, w = self._q, self.writer
        try:
            while True:
                try:
                    key, t_ns, data, decl, t = q.popleft()
                except IndexError:
                    if self._stop_writer:
                        return
                    w.maybe_flush()
                    self._wake.wait(WRITER_TICK_S)
                    self._wake.clear()
                    continue
                if decl is not None:
                    w.add_topic(key, decl[0], decl[1])
                w.write(key, t_ns, data)
                self._q_out += len(data)
                if self.rerun is not None and t.name in ("valvetrain/samples", "valvetrain/events"):
                    self._to_rerun(t, data)
        except BagError as exc:
            self._writer_error = exc
        except Exception as exc:  # noqa: BLE001 - report, never hang the node
            self._writer_error = BagError(f"bag writer failed: {type(exc).__name__}: {exc}")

    def _stop_writer_thread(self, timeout: float = 60.0) -> None:
        if self._thread is None:
            return
        self._stop_writer = True
        self._wake.set()
        self._thread.join(timeout)
        if self._thread.is_alive():
            self.get_logger().error(f"bag writer still busy after {timeout:g} s: closing without the rest")

    def _to_rerun(self, t, data: bytes):
        """Live Rerun view: decode the block / event from the same bytes (rosbags typestore)."""
        from ..record.writer_proc import log_rerun

        log_rerun(self.rerun, t.name, t.type, data)

    def _fail(self, exc: TwinError):
        self.get_logger().error(str(exc))
        print(f"[recorder] error: {exc}", file=sys.stderr, flush=True)
        self.done = True
        self.exit_code = 1

    def _tick(self):
        if self.done:
            return
        if self.in_child and self._writer_error is None:
            try:
                self.writer.pump()          # what a full pipe kept back
                self.writer.check()
            except BagError as exc:
                self._writer_error = exc
        if self._writer_error is not None:
            self._fail(self._writer_error)
            return
        if self.duration and time.monotonic() - self._t0 >= self.duration:
            self.done = True

    def stats(self) -> dict:
        """What the recorder saw per topic: received, dropped (queue full), lost (middleware), depth."""
        return {"received": dict(self.received), "dropped_queue_full": dict(self.dropped),
                "lost_in_middleware": dict(self.lost), "history_depth": dict(self.depths),
                "queue_peak_mb": round((self.writer.pending_peak_bytes if self.in_child else self.queue_peak_bytes) / 1e6, 3)}

    def _drain(self) -> int:
        """Take what DDS still holds (the twin may have published faster than we took): until the
        executor waited ``drain_quiet_s`` in all without a message coming, or ``drain_max_s`` passed
        (a descheduled process does not count as quiet: only time spent waiting in ``spin_once``
        does). Returns the messages taken."""
        ex = self.executor
        if ex is None or self.drain_max <= 0 or self._writer_error is not None:
            return 0
        n0 = total = sum(self.received.values())
        idle = 0.0
        end = time.monotonic() + self.drain_max
        while idle < self.drain_quiet and time.monotonic() < end:
            t0 = time.monotonic()
            ex.spin_once(timeout_sec=0.05)
            n = sum(self.received.values())
            idle = idle + (time.monotonic() - t0) if n == total else 0.0
            total = n
        return total - n0

    def on_shutdown(self):
        drained = 0
        if not self.done:
            try:
                drained = self._drain()
            except Exception:  # noqa: BLE001 - best effort at exit
                pass
        self.done = True
        self._stop_writer_thread()
        if self.rerun is not None:
            try:
                self.rerun.close()
            except Exception:  # noqa: BLE001
                pass
        w = self.writer
        if self._writer_error is not None and self.exit_code == 0:
            self._fail(self._writer_error)
        if self.in_child and self._writer_error is not None:
            w.kill()                        # the child keeps what reached it; nothing more can be sent
        st = self.stats()
        st["drained_at_stop"] = drained
        try:
            if not w.closed:
                w.close(custom_data={"recorder_stats": json.dumps(st, sort_keys=True)})
                from ..record.bag_meta import set_ros_distro

                try:
                    set_ros_distro(w.path)  # the distro in use, not rosbags' "rosbags"
                except OSError as exc:
                    print(f"[recorder] metadata.yaml keeps ros_distro 'rosbags': {exc}", file=sys.stderr, flush=True)
        except BagError as exc:
            self._fail(exc)
            return
        counts = ", ".join(f"{k} {v}" for k, v in w.topic_counts.items())
        print(f"[recorder] closed {w.path}: {w.message_count} messages ({counts})", flush=True)
        lossy = {k: (self.dropped[k], self.lost[k]) for k in self.received if self.dropped[k] or self.lost[k]}
        if lossy:
            print("[recorder] NOT recorded: " + ", ".join(f"{k} {d} dropped (writer behind), {m} lost in DDS"
                                                         for k, (d, m) in lossy.items()), file=sys.stderr, flush=True)
        print(f"[recorder] received {sum(self.received.values())} messages ({drained} while draining at stop), "
              f"backlog peak {st['queue_peak_mb']:g} MB", flush=True)


def main(args=None) -> int:
    return run_node(lambda: Recorder(), args=args, name="recorder")


if __name__ == "__main__":
    sys.exit(main())
