"""Periodic callbacks of the twin's nodes, run by the nodes' own loop instead of rclpy timers.

Why: with rclpy 9.1.2 every rclpy timer call costs about 0.3 ms of CPU in the EventsExecutor (its
Python side inspects the callback's signature on every call, then the call goes through the C++
event queue) and about 0.8 ms in the SingleThreadedExecutor (measured: one 200 Hz timer, nothing
else, 6.6 % / 16 % of one core). twin_node had five of them (the parameter service's 100 Hz apply
tick, sim_node's 50 Hz tail flush, the monitor's 20 Hz level check, diagnostics, heap trim):
about 170 calls a second, ~5 % of a core, on a twin whose whole budget on a slow bench PC is a
quarter of this machine's core (issue 17).

A *tick* is a plain ``(period, callback)`` that :func:`valvetrain_twin.ros.common.spin_until` calls
between the executor's ``spin_once`` calls when it is due (a monotonic clock, a few µs a check). A
backlog of messages never starves it: ``spin_once`` runs one callback at a time and the loop looks at
the ticks after each. :meth:`Tick.poke` makes a tick due at once (the parameter service's worker
thread after a checked change): the loop runs it at its next turn, at the latest after spin_until's
``period`` (50 ms) without input (``EventsExecutor.wake()`` does not end a ``spin_once`` in rclpy
9.1.2; the SingleThreadedExecutor's does, and is called).

Only nodes built while :func:`soft_ticks` is on get ticks (``run_node`` / ``run_nodes``, which also
run the loop); a node built elsewhere and spun by another executor (``rclpy.spin(node)``, a test's own
loop) gets a real rclpy timer from :func:`create_tick`, so it behaves the same either way.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any, Callable

__all__ = ["Tick", "create_tick", "soft_ticks", "soft_ticks_on", "ticks_of", "run_due"]

_SOFT = [False]


class Tick:
    """A periodic callback run by the node's loop (see module docstring); ``period`` [s wall]."""

    __slots__ = ("period", "callback", "next", "executor", "timer")

    def __init__(self, period: float, callback: Callable[[], Any], timer=None):
        self.period = float(period)
        self.callback = callback
        self.next = time.monotonic() + self.period
        self.executor = None        # set by the loop that runs it (spin_until): poke() wakes it
        self.timer = timer          # the rclpy timer instead, outside soft_ticks()

    def at(self, when: float) -> None:
        """Run next at ``when`` [s monotonic] (not before), instead of one period after the last run: a tick
        that is only needed when something becomes due (sim_node's tail flush) wakes the loop then and
        not at every period (a wake-up of the EventsExecutor's ``spin_once`` costs ~0.1 ms of CPU here).
        An rclpy timer keeps its period."""
        if self.timer is None:
            self.next = when

    def poke(self) -> None:
        """Make the tick due now and wake the loop running it where its executor can be woken (any thread)."""
        if self.timer is not None:
            return                  # an rclpy timer: it runs at its period anyway
        self.next = 0.0
        ex = self.executor
        if ex is not None:
            try:
                ex.wake()
            except Exception:  # noqa: BLE001 - the executor is shutting down: nothing to wake
                pass


@contextlib.contextmanager
def soft_ticks():
    """While on, :func:`create_tick` gives ticks run by spin_until rather than rclpy timers."""
    old = _SOFT[0]
    _SOFT[0] = True
    try:
        yield
    finally:
        _SOFT[0] = old


def soft_ticks_on() -> bool:
    """True inside :func:`soft_ticks` (a tick made now is run by spin_until, and :meth:`Tick.poke` works)."""
    return _SOFT[0]


def create_tick(node, period: float, callback: Callable[[], Any]) -> Tick:
    """A periodic ``callback()`` of ``node`` every ``period`` [s]: a tick of the node's loop inside
    :func:`soft_ticks`, else an rclpy timer (``node.create_timer``)."""
    if not _SOFT[0]:
        return Tick(period, callback, timer=node.create_timer(period, callback))
    tick = Tick(period, callback)
    ticks = node.__dict__.setdefault("_vt_ticks", [])
    ticks.append(tick)
    return tick


def ticks_of(executor) -> list[Tick]:
    """The ticks of every node of ``executor`` (bound to it, so that :meth:`Tick.poke` wakes it)."""
    out = []
    for node in executor.get_nodes():
        for tick in node.__dict__.get("_vt_ticks", ()):
            tick.executor = executor
            out.append(tick)
    return out


def run_due(ticks: list[Tick], now: float) -> float:
    """Call every due tick (its next time one period on, or now if it fell further behind); returns
    the earliest next time [s monotonic] (``inf`` without ticks). A callback's exception propagates,
    as an rclpy timer callback's does from ``spin_once``."""
    nxt = float("inf")
    for tick in ticks:
        if now >= tick.next:
            t = tick.next + tick.period
            tick.next = t if t > now else now + tick.period
            tick.callback()
        if tick.next < nxt:
            nxt = tick.next
    return nxt
