"""Monitor settings: :class:`MonitorConfig` (SI inside) and its edge form (``_deg``, ``_mm``, ``_pct`` keys).

The edge form is what ``config/monitor_node.yaml``, the node's ROS parameters and the CLI use; the
dataclass holds SI values (N, rad, m, s, rad/s, fractions). :meth:`MonitorConfig.from_params`
validates every value and raises :class:`~valvetrain_twin.errors.ConfigError` naming the key, the
value and the allowed range; :meth:`MonitorConfig.to_params` is its inverse.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Mapping

from ..config import check_choice, check_keys, check_number
from ..units import DEG, MM

FLOAT_SOURCES = ("auto", "force", "lift")
OMEGA_SOURCES = ("auto", "param", "derived", "estimate")


@dataclass(frozen=True)
class MonitorConfig:
    """Thresholds of the valvetrain monitor (all SI).

    Valve float
        ``float_force_threshold`` [N]: cam-follower contact force at or below which contact counts as
        lost; ``float_min_span`` [rad cam]: shortest cam-angle span reported as a float event;
        ``float_source``: ``"force"`` (contact force channel), ``"lift"`` (bench data: measured valve
        lift ahead of the kinematic lift by more than ``lift_deviation_threshold`` [m]) or ``"auto"``
        (force where the force channel is finite, lift deviation where it is NaN or missing).
        Float is only considered while the cam holds the valve open: kinematic lift >
        ``kinematic_lift_eps`` [m].
    Valve bounce
        The valve counts as seated by the ``seated`` channel, or (when that is missing/NaN) by valve
        lift <= ``seat_lift_eps`` [m]. A lift-off from the seat while the kinematic lift is <=
        ``kinematic_lift_eps`` (cam closed) is a bounce; bounces lower than ``bounce_min_height`` [m]
        are ignored.
    Spring resonance (per completed cam revolution, mean cam speed ω)
        A cam harmonic order k in 1..``harmonic_max`` with |k ω / Ω − 1| <= ``resonance_band``
        (fraction) against the valvetrain eigenfrequency Ω (paper eq. 1) or the spring surge
        frequency 2π f_s; left when the detuning exceeds ``resonance_band·(1 + resonance_hysteresis)``.
        Orders are weighed by the cam's acceleration spectrum when the monitor knows it
        (:meth:`StreamMonitor.set_cam_orders`): an order whose amplitude is below
        ``harmonic_min_fraction`` of the largest order's is not flagged (see
        :mod:`valvetrain_twin.monitor.harmonics` for the 6 % default: 2ζ for the surge damping ratio
        ζ = 3 % of the shipped springs); 0 flags every order. The default ``harmonic_max`` 40 reaches
        the surge resonances of orders 13-21 between idle and overspeed of the shipped exhaust train.
        Without the cam spectrum (unweighted) orders above
        :data:`~valvetrain_twin.monitor.detectors.UNWEIGHTED_HARMONIC_MAX` (12) are not checked: the
        3 % bands of neighbouring orders overlap from order 17 and would hold the WARN at every speed.
        The defaults are those of config/monitor_node.yaml and config/twin.yaml (a test keeps the
        three equal).
        WARN when Ω/ω < ``omega_ratio_min``. δ_d = (ω/Ω)² > ``delta_d_limit`` (paper eq. 9; the
        paper prints the ratio inverted, and its δ_d < 1e-4 marks the low-speed regime in which the
        kinematic cam law describes the motion) is a note on the cam law's adequacy in the status
        key-values, not a WARN: for the shipped exhaust train it holds from 983 rpm up (docs/alarms.md).
    Ω source (``omega_source``)
        ``"param"``: ``omega_n`` [rad/s]; ``"derived"``: ``omega_n_rad_s`` of the derived quantities;
        ``"estimate"``: the peak of the residual acceleration spectrum (measured − kinematic) above
        cam order ``estimate_min_order``, over ``estimate_window_cycles`` cam revolutions;
        ``"auto"``: param when > 0, else derived, else estimate. ``surge_hz`` > 0 overrides the
        derived surge frequency.
    Status
        ERROR while a float is open or for ``event_hold`` [s of sample time] after a float/bounce;
        STALE when no block arrived for ``stale_timeout`` [s wall clock, <= 1 s].
        ``max_gap`` [rad cam]: a larger step (or any step back) between consecutive samples is a
        discontinuity: open float/bounce tracking is dropped and restarted.
    """

    float_force_threshold: float = 1.0
    float_min_span: float = 1.0 * DEG
    float_source: str = "auto"
    lift_deviation_threshold: float = 0.05 * MM
    kinematic_lift_eps: float = 0.01 * MM
    seat_lift_eps: float = 0.005 * MM
    bounce_min_height: float = 0.005 * MM
    resonance_band: float = 0.03
    resonance_hysteresis: float = 0.25
    harmonic_max: int = 40
    harmonic_min_fraction: float = 0.06
    omega_ratio_min: float = 10.0
    delta_d_limit: float = 1.0e-4
    omega_source: str = "auto"
    omega_n: float = 0.0
    surge_hz: float = 0.0
    estimate_window_cycles: int = 8
    estimate_min_order: float = 3.0
    event_hold: float = 2.0
    stale_timeout: float = 0.5
    max_gap: float = 5.0 * DEG

    def __post_init__(self):
        # validate through the edge form so that messages name the user-facing key
        MonitorConfig.from_params(self.to_params())

    # ------------------------------------------------------------------ edge form
    @classmethod
    def from_params(cls, params: Mapping[str, Any], path: str = "monitor",
                    base: "MonitorConfig | None" = None) -> "MonitorConfig":
        """Build from edge-unit keys (see :data:`PARAMS`); keys not given keep ``base`` (or defaults).

        Raises ConfigError for unknown keys (did-you-mean), wrong types and out-of-range values.
        """
        check_keys(params, PARAMS.keys(), path)
        cur = (base if base is not None else _DEFAULT).to_params()
        cur.update(params)
        kw: dict[str, Any] = {}
        for key, spec in PARAMS.items():
            value = cur[key]
            full = f"{path}.{key}"
            if spec.kind == "choice":
                kw[spec.field] = check_choice(value, full, spec.choices)
                continue
            v = check_number(value, full, lo=spec.lo, hi=spec.hi, lo_open=spec.lo_open,
                             unit=spec.unit, integer=spec.kind == "int")
            kw[spec.field] = int(v) if spec.kind == "int" else v * spec.scale
        return _construct(kw)

    def to_params(self) -> dict[str, Any]:
        """Edge-unit dict (the keys of config/monitor_node.yaml and of the node's ROS parameters)."""
        out: dict[str, Any] = {}
        for key, spec in PARAMS.items():
            v = getattr(self, spec.field)
            if spec.kind == "choice":
                out[key] = v
            elif spec.kind == "int":
                out[key] = int(v)
            else:
                out[key] = float(v) / spec.scale
        return out

    def replace(self, **changes) -> "MonitorConfig":
        """A copy with SI fields changed (validated)."""
        return replace(self, **changes)

    def as_si_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ParamSpec:
    field: str
    kind: str               # "float" | "int" | "choice"
    scale: float = 1.0      # SI value = edge value * scale
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    unit: str = ""
    choices: tuple[str, ...] = ()
    description: str = ""


#: edge-unit parameter name -> spec (also the ROS parameter names of monitor_node)
PARAMS: dict[str, ParamSpec] = {
    "float_force_threshold_n": ParamSpec("float_force_threshold", "float", 1.0, 0.0, 1.0e4, unit="N",
                                         description="contact force at or below which cam-follower contact counts as lost [N]"),
    "float_min_span_deg": ParamSpec("float_min_span", "float", DEG, 0.0, 90.0, unit="deg",
                                    description="shortest float reported, in cam degrees"),
    "float_source": ParamSpec("float_source", "choice", choices=FLOAT_SOURCES,
                              description="float criterion: force | lift (bench: measured vs kinematic lift) | auto"),
    "lift_deviation_threshold_mm": ParamSpec("lift_deviation_threshold", "float", MM, 0.0, 10.0, lo_open=True, unit="mm",
                                             description="bench float: valve lift ahead of kinematic lift by more than this [mm]"),
    "kinematic_lift_eps_mm": ParamSpec("kinematic_lift_eps", "float", MM, 0.0, 5.0, unit="mm",
                                       description="kinematic lift above which the cam holds the valve open [mm]"),
    "seat_lift_eps_mm": ParamSpec("seat_lift_eps", "float", MM, 0.0, 5.0, unit="mm",
                                  description="valve lift at or below which the valve counts as seated (no seated channel) [mm]"),
    "bounce_min_height_mm": ParamSpec("bounce_min_height", "float", MM, 0.0, 10.0, unit="mm",
                                      description="lowest bounce reported [mm]"),
    "resonance_band_pct": ParamSpec("resonance_band", "float", 0.01, 0.0, 25.0, lo_open=True, unit="%",
                                    description="half width of the resonance band around Ω or the surge frequency [%]"),
    "resonance_hysteresis_pct": ParamSpec("resonance_hysteresis", "float", 0.01, 0.0, 200.0, unit="%",
                                          description="extra band (in % of the band) before a resonance counts as left"),
    "harmonic_max": ParamSpec("harmonic_max", "int", 1.0, 1, 200,
                              description="highest cam harmonic order checked"),
    "harmonic_min_pct": ParamSpec("harmonic_min_fraction", "float", 0.01, 0.0, 100.0, unit="%",
                                  description="flag an order only if its cam acceleration amplitude is at least this "
                                              "share of the largest order's (0: every order) [%]"),
    "omega_ratio_min": ParamSpec("omega_ratio_min", "float", 1.0, 0.0, 1.0e4,
                                 description="WARN when Ω/ω falls below this"),
    "delta_d_limit": ParamSpec("delta_d_limit", "float", 1.0, 0.0, 1.0, lo_open=True,
                               description="note (level stays OK) when δ_d = (ω/Ω)² exceeds this: cam law adequacy "
                                           "(paper eq. 9: 1e-4)"),
    "omega_source": ParamSpec("omega_source", "choice", choices=OMEGA_SOURCES,
                              description="where Ω comes from: auto | param | derived | estimate"),
    "omega_n_rad_s": ParamSpec("omega_n", "float", 1.0, 0.0, 1.0e6, unit="rad/s",
                               description="valvetrain eigenfrequency Ω (0: from derived quantities or estimate) [rad/s]"),
    "surge_hz": ParamSpec("surge_hz", "float", 1.0, 0.0, 1.0e5, unit="Hz",
                          description="spring surge frequency (0: from derived quantities) [Hz]"),
    "estimate_window_cycles": ParamSpec("estimate_window_cycles", "int", 1.0, 2, 1000,
                                        description="cam revolutions per spectral estimate of Ω"),
    "estimate_min_order": ParamSpec("estimate_min_order", "float", 1.0, 0.5, 1000.0,
                                    description="lowest cam order searched for the Ω peak"),
    "event_hold_s": ParamSpec("event_hold", "float", 1.0, 0.0, 3600.0, unit="s",
                              description="status stays ERROR this long after a float or bounce [s]"),
    "stale_timeout_s": ParamSpec("stale_timeout", "float", 1.0, 0.0, 1.0, lo_open=True, unit="s",
                                 description="STALE when no sample block arrived for this long (<= 1 s) [s]"),
    "max_gap_deg": ParamSpec("max_gap", "float", DEG, 0.0, 360.0, lo_open=True, unit="deg",
                             description="larger cam-angle step between samples is a discontinuity [deg]"),
}

_FIELD_NAMES = {f.name for f in fields(MonitorConfig)}
assert {s.field for s in PARAMS.values()} == _FIELD_NAMES, "PARAMS must cover MonitorConfig"

def _construct(kw: dict[str, Any]) -> MonitorConfig:
    obj = object.__new__(MonitorConfig)
    for k, v in kw.items():
        object.__setattr__(obj, k, v)
    return obj


def _make_default() -> MonitorConfig:
    kw = {f.name: f.default for f in fields(MonitorConfig)}
    return _construct(kw)


#: the defaults, built without validation (MonitorConfig's own validation goes through from_params, which reads it)
_DEFAULT: MonitorConfig = _make_default()

