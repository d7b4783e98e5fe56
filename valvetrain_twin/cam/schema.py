"""Schema of the ``events:`` section (cam layer): one :class:`~valvetrain_twin.schema.Field` per YAML key.

:func:`valvetrain_twin.cam.event.load_event` validates with these tables, the dataclass defaults of
:class:`~valvetrain_twin.cam.event.ValveEvent` and :class:`~valvetrain_twin.cam.event.Segment` come
from them, and ``docs/config_schema.md`` is generated from them. Units: the key's suffix (``_mm``,
``_cam_deg``, ``_crank_deg``); ``scale`` gives SI (m, rad). Ramps: Norton, *Cam Design and
Manufacturing Handbook* (2009), ch. 9; the event geometry is described in :mod:`valvetrain_twin.cam.event`.
"""

from __future__ import annotations

from ..schema import Derived, Field, Section
from ..units import DEG, MM

#: ramp law name in the config
CONSTANT_VELOCITY = "constant-velocity"
#: ways a ramp joins the flank (``end:`` key of a ramp)
RAMP_ENDS = ("carry", "rest")

DESCRIPTION = Field("description", kind="text", default="", description="free text (shown in reports)")
ROCKER_RATIO = Field("rocker_ratio", lo=0.0, lo_open=True, hi=5.0, default=1.0, attr="rocker_ratio",
                     description="valve lift / cam lift (rocker arm ratio, 1 for a direct-acting follower)")
LASH_MM = Field("lash_mm", "mm", lo=0.0, hi=5.0, default=0.0, scale=MM, attr="lash",
                description="valve-side lash (cold clearance), taken up by the opening ramp")


def _ramp_end(v) -> str:
    return "carry" if v["law"] == CONSTANT_VELOCITY else "rest"


def _ramp(key: str, what: str) -> Section:
    return Section(key, f"events.<valve>.{key}", (
        Field("law", kind="law", default=CONSTANT_VELOCITY,
              description=f"ramp law: {CONSTANT_VELOCITY} or any cam law name, or a mapping with 'segments'"),
        Field("height_mm", "mm", lo=0.0, hi=5.0, scale=MM,
              description=f"cam lift of the {what} ramp (0 with angle 0: no ramp; must exceed lash / rocker_ratio)"),
        Field("angle_cam_deg", "deg", lo=0.0, hi=90.0, scale=DEG,
              description=f"cam angle of the {what} ramp (0 with height 0: no ramp)"),
        Field("blend_fraction", lo=0.0, lo_open=True, hi=0.5, default=0.25,
              description="share of the ramp angle taken by the half-cosine velocity blend (constant-velocity ramps)"),
        Field("end", kind="choice", choices=RAMP_ENDS,
              default=Derived("carry for a constant-velocity ramp, else rest", _ramp_end),
              description="carry: the ramp's velocity is carried into the flank; rest: the ramp ends at rest"),
        Field("carry_fraction", lo=0.05, hi=1.0, default=1.0, attr="carry_fraction",
              description="share of the flank over which the carried ramp velocity decays to 0"),
    ), description=f"The {what} ramp (optional).", optional=True)


OPENING_RAMP = _ramp("opening_ramp", "opening")
CLOSING_RAMP = _ramp("closing_ramp", "closing")

RISE = Section("rise", "events.<valve>.rise", (
    Field("law", kind="law", description="cam law name (cycloidal, modified-trapezoidal, ...) or {segments: [...]}"),
    Field("lift_mm", "mm", lo=0.0, lo_open=True, hi=50.0, scale=MM, description="cam lift of the rise"),
    Field("angle_cam_deg", "deg", lo=0.0, lo_open=True, hi=360.0, hi_open=True, scale=DEG,
          description="cam angle of the rise"),
), description="The rise (opening flank).")

RETURN = Section("return", "events.<valve>.return", (
    Field("law", kind="law", description="cam law name or {segments: [...]}; the mirrored law is run"),
    Field("lift_mm", "mm", lo=0.0, lo_open=True, hi=50.0, scale=MM,
          default=Derived("opening ramp + rise - closing ramp (the event closes)"),
          description="cam lift of the return; given, it must close the event"),
    Field("angle_cam_deg", "deg", lo=0.0, lo_open=True, hi=360.0, hi_open=True, scale=DEG,
          description="cam angle of the return"),
), description="The return (closing flank).")

EVENT = Section("<valve>", "events.<valve>", (
    DESCRIPTION,
    Field("open_crank_deg", "deg", lo=-720.0, hi=720.0,
          description="crank angle where the opening ramp starts (crank 0 = firing TDC)"),
    ROCKER_RATIO,
    LASH_MM,
    OPENING_RAMP,
    RISE,
    Field("dwell_cam_deg", "deg", lo=0.0, hi=180.0, default=0.0, scale=DEG, description="dwell at full lift"),
    RETURN,
    CLOSING_RAMP,
), description="A valve event built of laws (cam layer): opening ramp, rise, dwell, return, closing ramp.",
   title="built of laws")

TABLE_EVENT = Section("<valve>", "events.<valve>", (
    DESCRIPTION,
    Field("lift_table", kind="file", description="CSV file of measured cam lift against cam angle (cam.table)"),
    ROCKER_RATIO,
    LASH_MM,
    Field("noise_mm", "mm", lo=0.0, hi=1.0, default=None,
          description="measurement noise of the table (smoothing spline); not given: estimated"),
), description="A valve event from a measured lift table (`lift_table:` given) instead of laws.",
   title="measured lift table")

#: every events section form, for docs and ROS descriptors
SECTIONS = (EVENT, TABLE_EVENT)
