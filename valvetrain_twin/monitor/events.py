"""Monitor events: one dataclass per finding, JSON-able through :meth:`Event.to_dict`.

Field names carry their unit: SI (``_s``, ``_m``, ``_n``, ``_m_s``, ``_hz``, ``_rad_s``) plus cam / crank
degrees and engine rpm for people. Cam angles in events are taken modulo one cam revolution
(``cam_*_deg`` in [0, 360) cam degrees, 0 = firing TDC of the cylinder) and also given on the
720° crank cycle (``crank_*_deg`` = 2 × cam, in [0, 720)). ``cycle`` is the cam revolution index
floor(θ / 2π) of the event start, ``cam_start_rad`` the unwrapped start angle.

Each event type names its ``kind`` and its ``severity`` (the verdict level it stands for: ERROR for a
float or a bounce, WARN for a resonance or a low Ω/ω); every subclass with a ``kind`` of its own is
entered in :data:`EVENT_TYPES` when it is defined, so that the findings, the Rerun view and
:func:`event_from_dict` know a new detector's events without a table of their own.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, ClassVar

from ..units import cam_rad_s_to_engine_rpm

TWO_PI = 2.0 * math.pi


def cam_deg(theta: float) -> float:
    """Unwrapped cam angle [rad] -> cam degrees in [0, 360)."""
    return math.degrees(theta % TWO_PI) % 360.0


def crank_deg(theta: float) -> float:
    """Unwrapped cam angle [rad] -> crank degrees in [0, 720) of the 4-stroke cycle."""
    return math.degrees((2.0 * theta) % (2.0 * TWO_PI)) % 720.0


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


#: event kind -> event type, filled by :meth:`Event.__init_subclass__` (definition order)
EVENT_TYPES: dict[str, type["Event"]] = {}
#: the severities an event type may have, least severe first
SEVERITIES = ("WARN", "ERROR")


@dataclass
class Event:
    """Common part of all events (an angle range [start, end] in cam angle and time)."""

    kind: ClassVar[str] = "event"
    #: the verdict level this kind of event stands for (WARN or ERROR)
    severity: ClassVar[str] = "WARN"

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        if "kind" in cls.__dict__:
            if cls.severity not in SEVERITIES:
                raise ValueError(f"event {cls.kind!r}: severity {cls.severity!r} is not one of {SEVERITIES}")
            EVENT_TYPES[cls.kind] = cls

    time_start_s: float
    time_end_s: float
    cam_start_rad: float          # unwrapped
    cam_end_rad: float            # unwrapped
    speed_rpm: float              # engine (crank) speed, mean over the event
    cam_start_deg: float = field(init=False)
    cam_end_deg: float = field(init=False)
    crank_start_deg: float = field(init=False)
    crank_end_deg: float = field(init=False)
    span_cam_deg: float = field(init=False)
    cycle: int = field(init=False)

    def __post_init__(self):
        self.cam_start_deg = cam_deg(self.cam_start_rad)
        self.cam_end_deg = cam_deg(self.cam_end_rad)
        self.crank_start_deg = crank_deg(self.cam_start_rad)
        self.crank_end_deg = crank_deg(self.cam_end_rad)
        self.span_cam_deg = math.degrees(self.cam_end_rad - self.cam_start_rad)
        self.cycle = int(math.floor(self.cam_start_rad / TWO_PI))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (NaN -> None): ``kind`` first, the fields, and ``summary`` (one readable line)."""
        d = {"kind": self.kind}
        d.update({k: _clean(v) for k, v in asdict(self).items()})
        d["summary"] = self.describe()
        return d

    def describe(self) -> str:  # pragma: no cover - overridden
        return f"{self.kind} at cam {self.cam_start_deg:.1f}-{self.cam_end_deg:.1f} deg"

    def _where(self) -> str:
        return (f"cam {self.cam_start_deg:.1f}-{self.cam_end_deg:.1f} deg (crank {self.crank_start_deg:.1f}-"
                f"{self.crank_end_deg:.1f} deg, span {self.span_cam_deg:.1f} cam deg), "
                f"{self.speed_rpm:.0f} rpm")


@dataclass
class FloatEvent(Event):
    """Valve float: cam-follower contact lost (force <= threshold, or bench: lift ahead of the cam).

    ``min_contact_force_n`` is NaN/None when judged from lift deviation; ``max_separation_m`` is
    max(valve lift − kinematic lift, 0) over the event: how far the valve flew ahead of the
    cam-imposed (rigid-train) lift, never negative. It is 0 when the contact opened while the
    compliant train was still compressed (2dof/ohc near the onset: the valve stays up to ~17 µm
    behind the rigid-train lift although the cam contact is open); the follower–cam gap itself is
    not a channel of the samples. NaN/None only when the lift channels are missing.
    """

    kind: ClassVar[str] = "float"
    severity: ClassVar[str] = "ERROR"

    min_contact_force_n: float = math.nan
    max_separation_m: float = math.nan
    source: str = "force"        # "force" | "lift"
    n_samples: int = 0

    def describe(self) -> str:
        f = (f"min contact force {self.min_contact_force_n:.1f} N, " if math.isfinite(self.min_contact_force_n)
             else "")
        s = (f"max separation {self.max_separation_m * 1e3:.3f} mm" if math.isfinite(self.max_separation_m)
             else "separation n/a")
        return f"valve float at {self._where()}: {f}{s} [{self.source}]"


@dataclass
class BounceEvent(Event):
    """Valve bounce: the valve lifts off its seat again after seating, with the cam closed.

    ``seating_velocity_m_s``: impact speed (> 0, downward) of the seating before the bounce;
    ``bounce_height_m``: highest valve lift during the bounce; ``reseat_velocity_m_s``: impact speed
    when it lands again; ``bounce_index``: 1 for the first bounce after the valve closed, 2, ...
    """

    kind: ClassVar[str] = "bounce"
    severity: ClassVar[str] = "ERROR"

    seating_velocity_m_s: float = math.nan
    bounce_height_m: float = math.nan
    reseat_velocity_m_s: float = math.nan
    bounce_index: int = 1

    def describe(self) -> str:
        return (f"valve bounce #{self.bounce_index} at {self._where()}: seating velocity "
                f"{self.seating_velocity_m_s:.3f} m/s, height {self.bounce_height_m * 1e3:.3f} mm")


@dataclass
class ResonanceEvent(Event):
    """Speed entered a resonance band: cam harmonic ``order`` × ω within the band of ``target``.

    ``target`` is ``"eigenfrequency"`` (valvetrain Ω, paper eq. 1) or ``"surge"`` (spring surge);
    ``detuning`` = k ω / Ω_target − 1. The event spans the cam revolution in which it was entered.
    ``amplitude_m_rad2``: amplitude A_k of order k of the cam's kinematic valve acceleration x''(θ)
    [m/rad²] and ``relative_amplitude`` = A_k / max_j A_j (NaN/None when the spectrum is unknown).
    """

    kind: ClassVar[str] = "resonance"

    order: int = 0
    target: str = "eigenfrequency"
    target_hz: float = math.nan
    excitation_hz: float = math.nan
    detuning: float = math.nan
    omega_ratio: float = math.nan      # Ω/ω
    delta_d: float = math.nan          # (ω/Ω)²
    amplitude_m_rad2: float = math.nan   # A_k of the cam's x''(θ)
    relative_amplitude: float = math.nan  # A_k / A_max

    def describe(self) -> str:
        w = (f", cam order amplitude {self.relative_amplitude * 100:.1f} % of the strongest"
             if math.isfinite(self.relative_amplitude) else "")
        return (f"spring resonance: cam order {self.order} x {self.excitation_hz / self.order:.2f} Hz = "
                f"{self.excitation_hz:.1f} Hz within {self.detuning * 100:+.2f}% of the {self.target} "
                f"{self.target_hz:.1f} Hz at {self.speed_rpm:.0f} rpm{w}")


@dataclass
class OmegaRatioEvent(Event):
    """Ω/ω fell below ``threshold`` (equivalently δ_d = (ω/Ω)² rose above 1/threshold²)."""

    kind: ClassVar[str] = "omega_ratio"

    omega_ratio: float = math.nan
    threshold: float = math.nan
    delta_d: float = math.nan
    omega_n_rad_s: float = math.nan

    def describe(self) -> str:
        return (f"low eigenfrequency ratio: Ω/ω = {self.omega_ratio:.2f} < {self.threshold:g} "
                f"(δ_d = {self.delta_d:.2e}) at {self.speed_rpm:.0f} rpm")


def severity_of(kind: str | None, default: str = "WARN") -> str:
    """Severity of an event kind (``default`` for a kind no event type has, e.g. a foreign dict)."""
    cls = EVENT_TYPES.get(kind or "")
    return cls.severity if cls is not None else default


def event_from_dict(d: dict[str, Any]) -> Event:
    """Inverse of :meth:`Event.to_dict` (for bag analysis / tests)."""
    cls = EVENT_TYPES[d["kind"]]
    names = {f.name for f in fields(cls) if f.init}
    init = {k: (math.nan if v is None else v) for k, v in d.items() if k in names}
    return cls(**init)


def speed_rpm(omega_cam: float) -> float:
    return float(cam_rad_s_to_engine_rpm(omega_cam))
