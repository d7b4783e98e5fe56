"""``replay`` — publishes a bag back onto its topics with the original timing scaled by ``rate``
(what ``ros2 bag play`` does), so that a live monitor (or RViz / PlotJuggler) can run over a recording.

The CDR bytes of the bag are published as they are (``publish(bytes)``: no deserialisation), on the
bag's topic names made relative (``/valvetrain/samples`` -> ``valvetrain/samples``, resolved in this
node's namespace), with the contract QoS of each topic (latched topics stay transient-local). Message
i goes out at wall time ``start + (t_i − t_0) / rate``; topics of the bag that are not the twin's are
published too when their type is importable, else skipped with a warning.

Run: ``valvetrain-twin replay BAG --rate 2.0`` (or ``python -m valvetrain_twin.ros.replay_node BAG``).
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node

from ..contract import TOPICS
from ..errors import BagError, TwinError
from ..record.bag import BagReader
from .common import qos_profile, run_node
from .ticks import create_tick
from .recorder_node import msg_class


class Replay(Node):
    """Publishes the bag's messages on a 1 ms timer as their scaled time comes; ``done`` at the end."""

    def __init__(self, bag: str, rate: float = 1.0, wait_subscribers: int = 0, wait_timeout: float = 10.0,
                 topics=None, settle: float = 0.5, **kwargs):
        super().__init__("replay", **kwargs)
        if not rate > 0:
            raise TwinError(f"--rate {rate!r} must be > 0")
        self.rate = float(rate)
        self.reader = BagReader(bag)
        for w in self.reader.warnings:
            self.get_logger().warning(w)
        spec = {t.name.lstrip("/"): t for t in TOPICS}
        self.pubs = {}
        skipped: dict[str, str] = {}
        for name, ti in self.reader.topics.items():
            rel = name.lstrip("/")
            if topics and rel not in topics and name not in topics:
                skipped[name] = "not in --topics"
                continue
            short = next((k for k in spec if rel == k or rel.endswith("/" + k)), None)
            try:
                cls = msg_class(ti.msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f"topic {name!r}: type {ti.msgtype!r} not importable: skipped")
                skipped[name] = f"type {ti.msgtype} not importable"
                continue
            qos = qos_profile(spec[short].qos) if short else qos_profile("sensor")
            # relative names are replayed into the replay's namespace; an absolute contract topic stays absolute
            absolute = short is not None and spec[short].name.startswith("/")
            self.pubs[name] = self.create_publisher(cls, spec[short].name if absolute else rel, qos)
        if not self.pubs:
            raise BagError(f"nothing to publish from {bag!r}", "no topic of the bag is selected by --topics and importable")
        self._it = self.reader.raw_messages(list(self.pubs))
        self._next = next(self._it, None)
        self.t0_bag = self._next[2] if self._next else 0
        self.wait_subscribers = int(wait_subscribers)
        self._wait_timeout = float(wait_timeout)
        self._wait_end = time.monotonic() + wait_timeout
        self._named = bool(topics)          # --topics given: every one of them must be listened to
        self.settle = float(settle)
        self._start_at: float | None = None
        self.t0_wall = None
        self.count = 0
        self.done = self._next is None
        self.exit_code = 0
        create_tick(self, 0.001, self._tick)
        from ..record.bag_meta import replay_plan

        counts = {n: int(getattr(ti, "count", 0) or 0) for n, ti in self.reader.topics.items()}
        self.planned = sum(counts[n] for n in self.pubs)
        print(f"[replay] {bag}: {replay_plan(counts, list(self.pubs), skipped)}, at rate {self.rate:g}", flush=True)

    def waiting_for(self) -> list[str]:
        """The topics whose publisher still lacks the subscribers ``--wait-subscribers`` asks for: the
        samples topic N, and with ``--topics`` every named topic at least one (without ``--topics`` and
        without a samples topic: any one topic N)."""
        n = self.wait_subscribers
        counts = {k: p.get_subscription_count() for k, p in self.pubs.items()}
        short = [k for k in counts if k.endswith("valvetrain/samples")]
        lacking = [k for k in short if counts[k] < n]
        if self._named:
            lacking += [k for k in counts if k not in short and counts[k] < min(n, 1)]
        elif not short and max(counts.values()) < n:
            lacking += list(counts)
        return lacking

    def _ready(self) -> bool:
        """Hold the start until :meth:`waiting_for` is empty, then ``settle`` seconds more: a publisher
        counts a subscriber as soon as it has matched it, while the subscriber may not have matched the
        publisher yet (discovery runs both ways, seconds apart on a loaded machine) and would miss the first
        messages. At ``wait_timeout`` it starts anyway, naming what nobody listened to."""
        if not self.wait_subscribers:
            return True
        now = time.monotonic()
        if self._start_at is None:
            lacking = self.waiting_for()
            if lacking and now < self._wait_end:
                return False
            if lacking:
                self.get_logger().warning(f"starting without the subscribers asked for on {', '.join(lacking)} "
                                          f"(waited {self._wait_timeout:g} s): their first messages may go unheard")
                return True
            self._start_at = now + self.settle
        return now >= self._start_at

    def _tick(self):
        if self.done:
            return
        if self.t0_wall is None:
            if not self._ready():
                return
            self.t0_wall = time.monotonic()
        now = time.monotonic()
        while self._next is not None:
            topic, _typ, t, data = self._next
            due = self.t0_wall + (t - self.t0_bag) * 1e-9 / self.rate
            if due > now:
                break
            self.pubs[topic].publish(data)
            self.count += 1
            self._next = next(self._it, None)
        if self._next is None:
            from ..record.bag_meta import replay_done

            print(f"[replay] {replay_done(self.count, self.planned)} in {time.monotonic() - self.t0_wall:.2f} s",
                  flush=True)
            self.done = True


def main(args=None) -> int:
    import argparse

    argv = list(sys.argv[1:] if args is None else args)
    ros = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros = argv[:i], argv[i:]
    p = argparse.ArgumentParser(prog="replay")
    p.add_argument("bag")
    p.add_argument("--rate", type=float, default=1.0)
    p.add_argument("--wait-subscribers", type=int, default=0)
    p.add_argument("--topics", nargs="+")
    a = p.parse_args(argv)
    return run_node(lambda: Replay(a.bag, a.rate, a.wait_subscribers, topics=a.topics), args=["replay", *ros],
                    name="replay")


if __name__ == "__main__":
    sys.exit(main())
