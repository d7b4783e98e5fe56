"""Readiness by handshake with a progress-based timeout (ROS-free; used by ``valvetrain-twin demo``).

:func:`wait_ready` waits until nothing is missing, for as long as there is progress: it times out only
after ``timeout_without_progress`` seconds without any sign of it. Signs of progress: what is missing
changed (a subscriber appeared), or ``progress()`` says so (a child process is alive and its log
grew, or it is busy computing: :class:`BusyWatch`). The start counts as progress, so a slow start
has at least that long (and ``grace`` more if given). Everything is passed in as callables (the clock
too), so the logic is tested without ROS.
"""

from __future__ import annotations

import os
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Sequence


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` [s] (Linux ``/proc``; None elsewhere or when gone)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


class BusyWatch:
    """``watch(pid)`` is True while the process used at least ``min_share`` of a core over the last
    ``window`` seconds: a process compiling or importing without writing a log line is making progress;
    an idle node (a timer now and then: ~1 % of a core) is not."""

    def __init__(self, window: float = 5.0, min_share: float = 0.2, clock: Callable[[], float] = time.monotonic,
                 cpu: Callable[[int], float | None] = cpu_seconds):
        self.window, self.min_share, self.clock, self.cpu = float(window), float(min_share), clock, cpu
        self._hist: dict[int, deque] = {}

    def __call__(self, pid: int) -> bool:
        c = self.cpu(pid)
        if c is None:
            return False
        now = self.clock()
        h = self._hist.setdefault(pid, deque())
        h.append((now, c))
        while len(h) > 1 and now - h[1][0] >= self.window:   # keep one sample at or before the window
            h.popleft()
        return c - h[0][1] >= self.min_share * self.window


@dataclass
class ReadyResult:
    ready: bool
    missing: list[str] = field(default_factory=list)  # what was still missing when it returned
    waited: float = 0.0                                 # seconds since the start
    idle: float = 0.0                                   # seconds since the last sign of progress
    stopped: bool = False                               # ``stop()`` asked to end the wait
    timed_out: bool = False                             # no progress for the timeout (or max_wait)


def wait_ready(check: Callable[[], Sequence[str]], progress: Callable[[], bool] = lambda: False, *,
               timeout_without_progress: float = 60.0, grace: float = 0.0, max_wait: float | None = None,
               step: Callable[[], None] | None = None, clock: Callable[[], float] = time.monotonic,
               report: Callable[[list[str], float, float], None] | None = None, report_every: float = 10.0,
               stop: Callable[[], bool] | None = None) -> ReadyResult:
    """Wait until ``check()`` returns nothing missing.

    check : () -> the items still missing (empty: ready)
    progress : () -> True when something moved since the previous call (e.g. a log grew)
    timeout_without_progress : s without a change of ``check()`` nor ``progress()`` before giving up
    grace : s from the start within which it never gives up (on top of the start counting as progress)
    max_wait : s after which it gives up even with progress (None: never)
    step : one wait step (default: sleep 0.2 s); may raise to abort (e.g. a child process died)
    report : (missing, waited, idle) every ``report_every`` s while waiting
    stop : () -> True to end the wait early (result ``stopped``)
    """
    t0 = clock()
    last = t0
    prev: list[str] | None = None
    next_report = t0 + report_every
    while True:
        missing = list(check())
        now = clock()
        if not missing:
            return ReadyResult(True, [], now - t0, now - last)
        if stop is not None and stop():
            return ReadyResult(False, missing, now - t0, now - last, stopped=True)
        if prev is not None and missing != prev:
            last = now
        prev = missing
        if progress():
            last = now
        if ((now - last >= timeout_without_progress and now - t0 >= grace)
                or (max_wait is not None and now - t0 >= max_wait)):
            return ReadyResult(False, missing, now - t0, now - last, timed_out=True)
        if report is not None and now >= next_report:
            report(missing, now - t0, now - last)
            next_report = now + report_every
        if step is None:
            time.sleep(0.2)
        else:
            step()
