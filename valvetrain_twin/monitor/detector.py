"""The detector protocol of the monitor and the detector registry (numpy only).

A detector watches one phenomenon (valve float, valve bounce, the cam revolution's resonances) in
the stream of sample *segments* that :class:`~valvetrain_twin.monitor.stream.StreamMonitor` cuts
from the blocks it is fed (contiguous samples, uniform cam-angle spacing, increasing angle). It keeps
whatever it needs from the previous segment so that any split of a recording gives the same events.
:class:`StreamMonitor` holds its detectors as a list, one of each registered :class:`DetectorSpec`
(in ``precedence`` order), and asks each the same five things:

``reset()``             a discontinuity (a step back or a gap in cam angle): drop the open tracking
                        (an open event, the last sample); counters and the last event are kept
``feed(seg)``           a segment; returns the events it completed (instances of ``event_types``)
``finish()``            end of a recording: close what is still open (offline analysis)
``level(t_last)``       its part of the verdict, OK / WARN / ERROR, ``t_last`` = the time [s] of the
                        monitor's last sample (cheap: the monitor asks it after every block)
``status(t_last)``      the same with its reasons and key-values (:class:`DetectorStatus`)

Each event type carries its own severity (``Event.severity``); a detector's level is that severity
while its event is open or for ``event_hold`` after it (float, bounce) or while its condition holds
(a resonance band). Adding a detector is one module: an :class:`~valvetrain_twin.monitor.events.Event`
subclass with its ``kind`` and ``severity``, a class with the five methods above, and one
:func:`register_detector` call at import (docs/architecture.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, ClassVar, Protocol, Sequence

import numpy as np

from ..config import did_you_mean
from ..errors import InputError
from .config import MonitorConfig
from .events import Event

#: Segment field -> the channel of a sample block it is read from (valvetrain_twin.contract.CHANNELS)
SEGMENT_CHANNELS = {
    "time": "time", "theta": "cam_angle", "omega": "cam_speed", "lift": "valve_lift",
    "velocity": "valve_velocity", "acceleration": "valve_acceleration", "kinematic": "kinematic_lift",
    "force": "contact_force", "seated": "seated",
}


@dataclass
class Segment:
    """Column arrays of one contiguous stretch of samples (NaN where a channel is absent).

    ``present``: the fields whose channel the block's layout has (a channel of NaN is still present)."""

    time: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    lift: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    kinematic: np.ndarray
    force: np.ndarray
    seated: np.ndarray
    present: frozenset[str] = frozenset()

    COLUMNS: ClassVar[tuple[str, ...]] = tuple(SEGMENT_CHANNELS)

    def __len__(self) -> int:
        return len(self.theta)

    def slice(self, a: int, b: int) -> "Segment":
        return Segment(**{f: getattr(self, f)[a:b] for f in self.COLUMNS}, present=self.present)


@dataclass
class DetectorStatus:
    """A detector's part of the verdict: ``level`` (OK / WARN / ERROR), ``reasons`` (clauses of the
    status message while the level is not OK) and its key-values (text, units in the key)."""

    level: str = "OK"
    reasons: list[str] = field(default_factory=list)
    values: dict[str, str] = field(default_factory=dict)


class Detector(Protocol):
    """What :class:`~valvetrain_twin.monitor.stream.StreamMonitor` asks of each of its detectors."""

    #: the event types it emits (their ``kind`` counts appear in the status)
    event_types: ClassVar[tuple[type[Event], ...]]
    cfg: MonitorConfig

    def reset(self) -> None: ...

    def feed(self, seg: Segment) -> Sequence[Event]: ...

    def finish(self) -> Sequence[Event]: ...

    def level(self, t_last: float) -> str: ...

    def status(self, t_last: float) -> DetectorStatus: ...


def fmt_value(v: float, f: str) -> str:
    """``v`` formatted with ``f`` for a status key-value, or 'n/a' when it is not a finite number."""
    try:
        return f.format(v) if math.isfinite(v) else "n/a"
    except (TypeError, ValueError):
        return "n/a"


def held(t_last: float, t_end: float, hold: float) -> bool:
    """An event that ended at ``t_end`` [s] still holds the level at ``t_last`` [s] (``hold`` [s] after it)."""
    return math.isfinite(t_last) and t_last - t_end <= hold


@dataclass(frozen=True)
class DetectorSpec:
    """One detector of the registry: ``build(cfg) -> Detector``; ``precedence``: lower first in the
    monitor's list, i.e. in the status key-values and for the ERROR cause the message names (a float
    outranks a bounce); ``description`` for help texts."""

    name: str
    build: Callable[[MonitorConfig], Detector]
    precedence: int
    description: str


REGISTRY: dict[str, DetectorSpec] = {}


def register_detector(spec: DetectorSpec) -> DetectorSpec:
    """Add a detector to the registry (a name may be registered once); every StreamMonitor made
    afterwards (without its own ``detectors``) holds one."""
    if spec.name in REGISTRY:
        raise ValueError(f"detector {spec.name!r} is registered already")
    REGISTRY[spec.name] = spec
    return spec


def detector_names() -> tuple[str, ...]:
    """Registered detectors' names in precedence order."""
    return tuple(s.name for s in sorted(REGISTRY.values(), key=lambda s: s.precedence))


def build_detectors(cfg: MonitorConfig, names: Sequence[str] | None = None) -> list[Detector]:
    """One detector of each registered spec (or of ``names``), in precedence order."""
    known = detector_names()
    for n in names or ():
        if n not in REGISTRY:
            raise InputError(f"unknown detector {n!r}{did_you_mean(n, known)}", f"choose from: {', '.join(known)}")
    specs = [REGISTRY[n] for n in (known if names is None else names)]
    return [s.build(cfg) for s in sorted(specs, key=lambda s: s.precedence)]
