"""The monitor's detector protocol and registry (monitor/detector.py): the built-in detectors are
registered in precedence order, each event type carries its own severity, and a detector registered
later runs in every StreamMonitor (events, counts, level, status message) and in the consumers that
read severities (the Rerun view) without touching them (issue 12: a detector touched ~10 places)."""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

import _monitor_synth as syn
from valvetrain_twin.contract import CHANNELS
from valvetrain_twin.errors import InputError
from valvetrain_twin.monitor import (EVENT_TYPES, BounceEvent, DetectorSpec, DetectorStatus, Event, FloatEvent,
                                     MonitorConfig, OmegaRatioEvent, ResonanceEvent, StreamMonitor, detector_names,
                                     event_from_dict, monitor_recording, register_detector, severity_of)
from valvetrain_twin.monitor.detector import REGISTRY, Segment, held
from valvetrain_twin.monitor.events import speed_rpm

REPO = Path(__file__).resolve().parent.parent


@dataclass
class SlowCamEvent(Event):
    """Test plug-in event: a stretch of samples whose cam speed is below a threshold."""

    kind: ClassVar[str] = "slow_cam"
    severity: ClassVar[str] = "ERROR"
    min_speed_rad_s: float = math.nan

    def describe(self) -> str:
        return f"slow cam at {self._where()}"


class SlowCamDetector:
    """Test plug-in detector: an event per segment in which ω < 2π·12 rad/s somewhere (ERROR, held
    for event_hold), the simplest thing that follows the protocol."""

    event_types: ClassVar[tuple[type[Event], ...]] = (SlowCamEvent,)
    LIMIT = 2 * math.pi * 12.0

    def __init__(self, cfg: MonitorConfig):
        self.cfg = cfg
        self.last_end = -math.inf
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def feed(self, seg: Segment) -> list[Event]:
        slow = seg.omega < self.LIMIT
        if not slow.any():
            return []
        i = np.flatnonzero(slow)
        ev = SlowCamEvent(time_start_s=float(seg.time[i[0]]), time_end_s=float(seg.time[i[-1]]),
                          cam_start_rad=float(seg.theta[i[0]]), cam_end_rad=float(seg.theta[i[-1]]),
                          speed_rpm=speed_rpm(float(seg.omega[i].mean())), min_speed_rad_s=float(seg.omega[i].min()))
        self.last_end = ev.time_end_s
        return [ev]

    def finish(self) -> list[Event]:
        return []

    def level(self, t_last: float) -> str:
        return "ERROR" if held(t_last, self.last_end, self.cfg.event_hold) else "OK"

    def status(self, t_last: float) -> DetectorStatus:
        lv = self.level(t_last)
        return DetectorStatus(lv, ["cam too slow"] if lv != "OK" else [], {"slow cam": lv})


@pytest.fixture()
def slow_cam():
    spec = register_detector(DetectorSpec("slow_cam", SlowCamDetector, 5, "test plug-in"))
    yield spec
    del REGISTRY["slow_cam"]


def _float_recording():
    """A 10 Hz cam (1200 rpm) recording with one float in cam revolution 3."""
    rec = syn.recording(8, 2 * math.pi * 10.0, spacing_deg=0.5)
    syn.add_float(rec, 3, 140.0, 160.0, slope_n_per_deg=50.0)
    return rec


def test_builtins_are_registered_with_their_severities():
    assert detector_names() == ("float", "bounce", "cycles")
    assert [type(d).__name__ for d in StreamMonitor().detectors] == ["FloatDetector", "BounceDetector", "CycleTracker"]
    assert {k: c.severity for k, c in EVENT_TYPES.items() if c.__module__.endswith("monitor.events")} == {
        "float": "ERROR", "bounce": "ERROR", "resonance": "WARN", "omega_ratio": "WARN"}
    assert (FloatEvent.severity, BounceEvent.severity, ResonanceEvent.severity, OmegaRatioEvent.severity) == (
        "ERROR", "ERROR", "WARN", "WARN")
    assert severity_of("float") == "ERROR" and severity_of("no such kind") == "WARN"
    with pytest.raises(ValueError, match="registered already"):
        register_detector(DetectorSpec("float", REGISTRY["float"].build, 1, "again"))
    with pytest.raises(InputError, match="unknown detector 'flaot'.*float"):
        StreamMonitor(detectors=["flaot", "cycles"])
    with pytest.raises(InputError, match="exactly one 'cycles' detector"):
        StreamMonitor(detectors=["float"])


def test_a_monitor_without_the_bounce_detector_still_sees_the_float():
    ev, st = monitor_recording(_float_recording(), CHANNELS, MonitorConfig())
    mon = StreamMonitor(detectors=["float", "cycles"], clock=None)
    ev2 = mon.feed(_float_recording(), CHANNELS) + mon.finish()
    assert [e.to_dict() for e in ev2] == [e.to_dict() for e in ev] and len(ev) == 1
    assert "bounce events" not in mon.status().values and mon.status().level == st.level == "ERROR"


def test_a_registered_detector_runs_in_every_monitor(slow_cam):
    rec = _float_recording()                                   # 10 Hz cam: below the plug-in's 12 Hz
    mon = StreamMonitor(MonitorConfig(), clock=None)
    assert type(mon.detectors[0]).__name__ == "SlowCamDetector"   # precedence 5: before float (10)
    events = mon.feed(rec, CHANNELS)
    kinds = [e.kind for e in events]
    assert "slow_cam" in kinds and "float" in kinds
    st = mon.status()
    assert st.values["slow_cam events"] == str(kinds.count("slow_cam")) and st.values["slow cam"] == "ERROR"
    assert st.level == mon.level() == "ERROR"
    assert st.message.startswith("cam too slow")              # the first ERROR cause in precedence order
    d = next(e for e in events if e.kind == "slow_cam").to_dict()
    # the findings and the Rerun view read the severity of its events from the type (severity_of)
    assert d["summary"].startswith("slow cam at cam") and severity_of(d["kind"]) == "ERROR"
    assert event_from_dict(d).min_speed_rad_s == pytest.approx(2 * math.pi * 10.0, rel=1e-6)
    # a discontinuity resets it like every detector
    mon.feed(rec[:10], CHANNELS)
    assert mon.detectors[0].resets == 1


def test_keep_events_false_keeps_none_and_returns_the_same_events():
    rec = _float_recording()
    a, b = StreamMonitor(clock=None), StreamMonitor(clock=None, keep_events=False)
    ea = [e.to_dict() for blk in np.array_split(rec, 7) for e in a.feed(blk, CHANNELS)]
    eb = [e.to_dict() for blk in np.array_split(rec, 7) for e in b.feed(blk, CHANNELS)]
    assert ea == eb and len(ea) >= 1 and len(a.events) == len(ea) and b.events == []
    assert a.status().values == b.status().values


def test_monitor_node_uses_only_the_monitors_public_interface():
    """monitor_node reaches into no monitor internals (detectors, their state, private names)."""
    tree = ast.parse((REPO / "valvetrain_twin/ros/monitor_node.py").read_text())
    used = set()
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute)
                and node.value.attr == "mon" and isinstance(node.value.value, ast.Name) and node.value.value.id == "self"):
            used.add(node.attr)
    assert used and "feed" in used
    inner = {a for a in used if a.startswith("_")} | (used & {"floats", "bounces", "cycles", "detectors", "events"})
    assert not inner, f"monitor_node reaches into the monitor: {sorted(inner)}"
