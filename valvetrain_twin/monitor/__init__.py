"""Valvetrain monitor (numpy only, no ROS): valve float, valve bounce, spring resonance.

The same :class:`StreamMonitor` runs live in ``monitor_node`` and offline over a recording::

    from valvetrain_twin.monitor import MonitorConfig, StreamMonitor
    mon = StreamMonitor(MonitorConfig(), derived=d)      # d: derived quantities (Ω, surge) or None
    events = mon.feed(block, channels=CHANNELS)           # events completed in this block
    mon.status()                                          # Status(level, message, values)

The detectors (float, bounce, the cam revolution's resonances) follow one protocol and sit in a
registry (:mod:`.detector`); a new one is a module and a :func:`register_detector` call.
"""

from .config import FLOAT_SOURCES, OMEGA_SOURCES, PARAMS, MonitorConfig
from .detector import Detector, DetectorSpec, DetectorStatus, detector_names, register_detector
from .harmonics import cam_order_amplitudes, cam_orders_from_derived
from .events import (EVENT_TYPES, BounceEvent, Event, FloatEvent, OmegaRatioEvent, ResonanceEvent, event_from_dict,
                     severity_of)
from .resonance import (UNWEIGHTED_HARMONIC_MAX, checked_harmonic_max, delta_d, estimate_omega_spectrum,
                        kinematic_acceleration, resonance_orders, weighted_resonance_order)
from .stream import LEVELS, ChannelNames, Status, StreamMonitor, channel_names, feed_blocks, monitor_recording

__all__ = [
    "MonitorConfig", "PARAMS", "FLOAT_SOURCES", "OMEGA_SOURCES",
    "StreamMonitor", "Status", "LEVELS", "monitor_recording", "feed_blocks", "ChannelNames", "channel_names",
    "Event", "FloatEvent", "BounceEvent", "ResonanceEvent", "OmegaRatioEvent", "event_from_dict",
    "EVENT_TYPES", "severity_of", "Detector", "DetectorSpec", "DetectorStatus", "detector_names", "register_detector",
    "delta_d", "resonance_orders", "estimate_omega_spectrum", "kinematic_acceleration",
    "weighted_resonance_order", "checked_harmonic_max", "UNWEIGHTED_HARMONIC_MAX",
    "cam_order_amplitudes", "cam_orders_from_derived",
]
