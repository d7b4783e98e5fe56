"""``crank_publisher`` — the mock crank encoder of the bench.

Publishes ``crank_angle`` (``sensor_msgs/JointState``, joint ``crankshaft``: position = unwrapped
crank angle [rad], velocity = crank speed [rad/s], ``header.stamp`` = sample instant) at ``rate_hz``
— or, with ``readings_per_message`` N > 1, the same readings N at a time on ``crank_readings``
(``std_msgs/Float64MultiArray``, N x 3: time [s], angle [rad], speed [rad/s]; the layout of
:func:`valvetrain_twin.contract.parse_crank_batch`), one message when the N-th reading's instant
has come: the encoder's rate with 1/N of the messages (each DDS message costs every process on the
path about as much as its content; the first reading of a batch waits (N-1)/``rate_hz``) — and,
when ``publish_clock``, ``/clock`` (``rosgraph_msgs/Clock``) so that other nodes may run with
``use_sim_time``. The signal (speed profile, firing-order fluctuation, imperfections) is the ROS-free
:class:`valvetrain_twin.crank_profile.CrankSignal`; this node only samples it on a timer.

Time: profile time t = ``time_scale`` x (wall time since start); stamps and ``/clock`` are
``start epoch + t``, so with ``time_scale = 1.0`` stamps are wall-clock time (latency can be
measured against them). ``duration`` > 0 [s of profile time] makes the node exit by itself.
``wait_for_subscribers`` > 0 holds the profile at t = 0 (publishing nothing) until that many
subscribers are matched on ``crank_angle`` (or ``wait_timeout_s`` passes), so a run starts with
its receivers connected.

Rate and stamps (a busy machine): the sample instants are the grid t_k = k · time_scale / rate_hz
of profile time, like an encoder sampled by hardware. A thread of its own sleeps to each instant's
wall time and publishes the reading *of that instant*: ``header.stamp`` = start epoch + t_k and the
angle and speed of the profile at t_k, always the same instant. When the process wakes late (the
CPU was taken), the instants that passed meanwhile are published at once, each with its own stamp
and angle (a late, consistent reading, never a wrong angle), up to ``catch_up_s`` [s wall, 0.5]
back (a burst of at most 500 readings at 1 kHz: a quarter of the 2000-deep crank history); older
ones are skipped and counted. (An rclpy timer dropped such ticks silently: 600-780 Hz instead
of 1 kHz under two CPU burners on 2 cores.) So the stamps are on the grid and a stamp gap in a
recording is a lost message unless the node reports a skip.

Counts: ``/diagnostics`` (``crank_publisher: output``, about once a second and once at the end,
waiting for the acknowledgements before exiting) carries ``published``, ``dropped_on_purpose``
(imperfections), ``skipped_late``, ``late_wakeups``, ``late_max_ms``, ``rate_hz``,
``achieved_rate_hz`` (readings per profile second, published + dropped on purpose) and ``stamps``
("grid"); the end-of-run log line gives the same.

All parameters are read-only (set them with ``--ros-args -p`` or a params file,
``config/crank_publisher.yaml``): changing a profile mid-run would break the angle's continuity.

Run: ``crank_publisher --ros-args --params-file config/crank_publisher.yaml``
(``ros2 run valvetrain_twin crank_publisher ...`` on a distro).
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np

from rclpy.duration import Duration
from rclpy.node import Node
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .. import crank_profile as cp
from ..contract import CRANK_JOINT, DIAGNOSTICS_TOPIC, crank_batch_label, multiarray_to_cdr
from ..crank_params import CRANK_PARAMS, IMPERFECTION_KEYS, PROFILE_KEYS
from ..errors import ConfigError
from .common import declare_all, diag_array, diag_status, qos_profile, run_node


class CrankPublisher(Node):
    """The mock encoder node (see module docstring). ``done`` turns True after ``duration``."""

    def __init__(self, **kwargs):
        super().__init__("crank_publisher", **kwargs)
        # every parameter read-only, declared from its one table (valvetrain_twin.crank_params)
        v = declare_all(self, CRANK_PARAMS, read_only=True)
        rate = v["rate_hz"]
        self.batch = int(v["readings_per_message"])
        profile = v["profile"]
        kw = {k: v[k] for k in PROFILE_KEYS}
        orders, amps = v["fluctuation_orders"], v["fluctuation_amplitudes_deg"]
        imp = cp.Imperfections(**{k: v[k] for k in IMPERFECTION_KEYS})
        self.time_scale = v["time_scale"]
        self.duration = v["duration"]
        self.publish_clock = v["publish_clock"]
        clock_rate = v["clock_rate_hz"]
        self.wait_for = v["wait_for_subscribers"]
        self.wait_timeout = v["wait_timeout_s"]
        seed = v["seed"]
        self.catch_up = v["catch_up_s"]
        if self.get_parameter("use_sim_time").value:
            raise ConfigError("crank_publisher is the time source: use_sim_time must be false")
        if profile not in cp.PROFILE_NAMES:
            cp.build_profile(profile)  # raises ConfigError with did-you-mean
        self.signal = cp.CrankSignal(cp.build_profile(profile, **kw), orders, amps, imp, seed=seed)

        self.topic = "crank_angle" if self.batch == 1 else "crank_readings"
        self.pub = self.create_publisher(JointState if self.batch == 1 else Float64MultiArray, self.topic,
                                         qos_profile("sensor"))
        self._buf: list[tuple[float, float, float]] = []       # readings of the batch being filled
        # crank_readings is published as its bytes (contract.multiarray_to_cdr): dims ("reading", N, 3N),
        # (crank_batch_label(), 3, 3), as a Float64MultiArray built field by field would serialise
        self._batch_labels = ("reading", crank_batch_label())
        self.messages = 0         # DDS messages sent (= readings published when readings_per_message is 1)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, qos_profile("diagnostics"))
        if self.publish_clock:
            from rosgraph_msgs.msg import Clock

            self._Clock = Clock
            self.clock_pub = self.create_publisher(Clock, "/clock", qos_profile("clock"))
        self.rate = float(rate)
        self._clock_period = 1.0 / clock_rate
        self._next_clock = 0.0
        self.done = False
        self.published = 0
        self.dropped = 0
        self.skipped = 0          # grid instants older than catch_up_s when the thread woke
        self.late_wakeups = 0     # wake-ups that published more than one instant
        self.late_max = 0.0       # largest lateness of a published reading [s wall]
        self.late_readings = 0    # readings published more than one period after their instant
        self._k = 1               # next grid instant to publish (t_k = k * dt)
        self._t_last = 0.0        # profile time of the last instant handled
        self._wall0: float | None = None
        self._epoch0_ns = 0
        self._wait_start = time.monotonic()
        self._next_diag = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="crank_encoder", daemon=True)
        self._thread.start()
        p = self.signal.profile
        self.get_logger().info(
            f"profile {profile}: {p.speeds.min() * 30 / 3.141592653589793:.0f}-"
            f"{p.speeds.max() * 30 / 3.141592653589793:.0f} rpm over {p.end_time:g} s, {rate:g} Hz, "
            f"time_scale {self.time_scale:g}, duration {self.duration:g} s, on {self.topic}"
            + (f" ({self.batch} readings a message)" if self.batch > 1 else "")
            + (f", waiting for {self.wait_for} subscriber(s)" if self.wait_for else ""))

    def _start(self) -> None:
        self._wall0 = time.monotonic()
        self._epoch0_ns = time.time_ns()

    def _stamp(self, t: float, stamp) -> None:
        """stamp = start epoch + t, in integer nanoseconds (no float64 rounding of epoch seconds)."""
        ns = self._epoch0_ns + int(round(t * 1e9))
        stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000

    # ------------------------------------------------------------------------------ encoder thread
    def _run(self) -> None:
        """The encoder: wait for the subscribers, then sleep to each grid instant and publish it."""
        try:
            while not self._stop.is_set() and not self.done:
                if self._wall0 is None:
                    self._tick()
                    self._stop.wait(0.01)
                    continue
                wake = self._wall0 + self._k_wake() / self.rate   # wall time of the next instant to send
                d = wake - time.monotonic()
                if d > 0 and self._stop.wait(d):
                    return
                self._tick()
        except Exception as exc:  # noqa: BLE001 - report and end the node, never hang it
            self.get_logger().error(f"encoder thread failed: {type(exc).__name__}: {exc}")
            self.exit_code = 1
            self.done = True

    def _k_wake(self) -> int:
        """The grid instant of the next wake-up: the next one, or with batches the one that fills the batch
        (the thread sleeps through the others: one wake-up a message, not a reading)."""
        return self._k + max(0, self.batch - 1 - len(self._buf))

    def _tick(self) -> None:
        """Publish every grid instant that has passed (the latest ``catch_up_s`` of them)."""
        if self.done:
            return
        if self._wall0 is None:
            n = self.pub.get_subscription_count()
            if n >= self.wait_for or time.monotonic() - self._wait_start > self.wait_timeout:
                if self.wait_for and n < self.wait_for:
                    self.get_logger().warning(f"only {n} of {self.wait_for} subscribers after "
                                              f"{self.wait_timeout:g} s; starting anyway")
                self._start()
            return
        dt = self.time_scale / self.rate                      # profile seconds between instants
        now_wall = time.monotonic() - self._wall0
        now = self.time_scale * now_wall
        k_due = int(now_wall * self.rate + 1e-9)               # last instant whose wall time has come
        if k_due < self._k:
            return
        k_wake = self._k_wake()                                 # the instant this wake-up was for
        oldest = max(self._k, k_due - int(self.catch_up * self.rate))
        if oldest > self._k:
            self.skipped += oldest - self._k
        if k_due > max(oldest, k_wake):
            self.late_wakeups += 1
        for k in range(oldest, k_due + 1):
            t = k * dt
            if self.duration > 0 and t >= self.duration:
                self._finish()
                return
            self._publish(t)
            late = now_wall - max(k, k_wake) / self.rate    # a batch's readings wait for its last by design
            if late > 1.0 / self.rate:
                self.late_readings += 1
                if late > self.late_max:
                    self.late_max = late
        self._k = k_due + 1
        if self.publish_clock and now >= self._next_clock:
            self._next_clock = now + self._clock_period * self.time_scale
            c = self._Clock()
            self._stamp(self._t_last, c.clock)
            self.clock_pub.publish(c)
        if now_wall >= self._next_diag:
            self._next_diag = now_wall + 1.0
            self._publish_diagnostics()

    def _publish(self, t: float) -> None:
        """The reading of profile instant ``t``: stamp, angle and speed all of ``t`` (jitter included)."""
        self._t_last = t
        s = self.signal.sample(t)
        if s is None:
            self.dropped += 1
            return
        self.published += 1
        if self.batch > 1:
            ns = self._epoch0_ns + int(round(s.time * 1e9))   # as _stamp, in float seconds like stamp_to_sec
            self._buf.append((ns // 1_000_000_000 + 1e-9 * (ns % 1_000_000_000), s.angle, s.speed))
            if len(self._buf) >= self.batch:
                self._send_batch()
            return
        m = JointState()
        self._stamp(s.time, m.header.stamp)
        m.header.frame_id = "crank"
        m.name = [CRANK_JOINT]
        m.position = [s.angle]
        m.velocity = [s.speed]
        self.pub.publish(m)
        self.messages += 1

    def _send_batch(self) -> None:
        """Publish the readings gathered so far as one ``crank_readings`` message (nothing when none)."""
        if not self._buf:
            return
        data = multiarray_to_cdr(np.array(self._buf, dtype=np.float64), self._batch_labels)   # the message's bytes
        self._buf = []
        self.pub.publish(data)
        self.messages += 1

    def status_values(self) -> dict:
        """Key-values of the ``crank_publisher: output`` diagnostics (see module docstring)."""
        t = self._t_last
        wall = t / self.time_scale
        return {"published": self.published, "messages": self.messages, "readings_per_message": self.batch,
                "topic": self.topic, "dropped_on_purpose": self.dropped, "skipped_late": self.skipped,
                "late_readings": self.late_readings, "late_wakeups": self.late_wakeups,
                "late_max_ms": round(self.late_max * 1e3, 3), "rate_hz": self.rate,
                "achieved_rate_hz": round((self.published + self.dropped) / wall, 3) if wall > 0 else 0.0,
                "stamp_period_s": self.time_scale / self.rate, "stamps": "grid", "time_scale": self.time_scale,
                "profile_time_s": round(t, 6)}

    def _publish_diagnostics(self, final: bool = False) -> None:
        v = self.status_values()
        level = "WARN" if self.skipped else "OK"
        msg = (f"{'finished' if final else 'running'}: "
               + (f"{self.skipped} of {self.published + self.dropped + self.skipped} readings skipped "
                  f"(late > {self.catch_up:g} s)" if self.skipped else f"{self.published} readings published"))
        self.pub_diag.publish(diag_array([diag_status("crank_publisher: output", level, msg, v)],
                                         stamp=self.get_clock().now().to_msg()))

    def _finish(self) -> None:
        self._send_batch()
        v = self.status_values()
        self._publish_diagnostics(final=True)
        self.done = True
        self.get_logger().info(
            f"duration {self.duration:g} s reached: {self.published} readings published ({self.messages} messages), "
            f"{self.dropped} dropped on purpose, {self.skipped} skipped late; achieved {v['achieved_rate_hz']:.1f} Hz "
            f"of {self.rate:g} Hz (stamps on the {v['stamp_period_s'] * 1e3:g} ms grid); {v['late_readings']} "
            f"readings published late in {self.late_wakeups} late wake-ups, the latest {v['late_max_ms']:.1f} ms; "
            "exiting")
        # the last readings and diagnostics (the run's counts) reach the subscribers before the process
        # ends. Up to 10 s (it returns as soon as every reader acknowledged): with 1 s, a run on a loaded
        # machine lost its last 1,423 readings to sim_node and the recorder alike (the publisher had
        # caught up 0.5 s late in one burst and exited before they were delivered)
        try:
            self.pub.wait_for_all_acked(Duration(seconds=10.0))
            self.pub_diag.wait_for_all_acked(Duration(seconds=2.0))
        except Exception:  # noqa: BLE001 - best effort
            pass

    def on_shutdown(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(5.0)
        if not self._thread.is_alive():
            self._send_batch()   # the readings of a batch not yet full are published, not lost
        if not self.done and self._wall0 is not None:
            self.get_logger().info(f"stopping: {self.published} readings published ({self.messages} messages), "
                                   f"{self.dropped} dropped on purpose, {self.skipped} skipped late, "
                                   f"{self.late_wakeups} late wake-ups")


def main(args: list[str] | None = None) -> int:
    return run_node(CrankPublisher, args, name="crank_publisher")


if __name__ == "__main__":
    sys.exit(main())
