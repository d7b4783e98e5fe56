"""A valve event: opening ramp, rise, dwell, return, closing ramp, on a 2:1 camshaft.

Cam-side lift profile (base circle = 0 lift), in the order the follower meets it::

    opening ramp  0 -> h_ro          over beta_ro   (lash take-up; constant-velocity or any law)
    rise          h_ro -> h_ro + h   over beta_r    (rise law)
    dwell         at full lift       over beta_d    (optional, may be 0)
    return        -> h_rc            over beta_f    (return law, the mirrored law; may differ)
    closing ramp  h_rc -> 0          over beta_rc   (constant-velocity or any law)
    base circle   0                  rest of the revolution

Angles are cam angles θ [rad]; the crank turns twice per cam turn (4-stroke, crank = 2θ) and
θ = 0 is crank 0° = firing TDC of the cylinder (docs/interfaces.md). The opening ramp starts at
crank angle ``open_crank_deg``. The valve lift is the rigid-train (kinematic) lift
``rocker_ratio * cam_lift - lash`` where positive, else 0 (valve on its seat).

Ramps (Norton, *Cam Design and Manufacturing Handbook*, 2nd ed., ch. on valve-cam ramps;
Rothbart, *Cam Design Handbook*, ch. 9). A ``constant-velocity`` ramp takes up the lash at a constant
follower velocity V [m/rad]. Two ways of joining it to the main flank (``end:`` in the ramp config):

``carry`` (default, as production valve cams do)
    The opening ramp is a half-cosine velocity blend 0 -> V over ``blend_fraction`` of the ramp angle
    followed by constant velocity V up to its end (no deceleration at the ramp/flank joint). The
    rise then starts at velocity V: its lift is ``law(θ; h - L_c) + C(θ)`` with the carry term
    ``C'(θ) = V (1 - S(θ/β_c))``, S(u) = 10u³ - 15u⁴ + 6u⁵ the 3-4-5 smooth step (S' = S'' = 0 at
    both ends), β_c = ``carry_fraction``·β (default the whole flank) and ``L_c = V β_c / 2`` the lift
    the carry term contributes. So at the joint lift, velocity V and acceleration (= the law's
    acceleration at u = 0, zero for all continuous laws) are continuous, the jerk finite, and the
    flank still reaches full lift at rest. This is the superposition form of Norton's rise segment
    with a non-zero initial-velocity boundary condition. The return is the time reversal: it ends
    at velocity -V_c into the closing ramp, which runs at -V_c and blends to rest on the base circle.
``rest`` (the previous behaviour)
    The ramp is a unit-rise law with half-cosine blends at *both* ends (0 -> V -> 0), so any rise law,
    which starts at zero velocity, joins it continuously. The deceleration at the ramp end
    (π/2·V/(b·β_ramp)) acts at low lift where the spring holds the train with little more than its
    preload, which makes the ramp end the first place the train leaves the cam.

Any other ramp law (e.g. ``cycloidal``) ends at rest (``end: rest``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..config import PACKAGE_CONFIG_DIR, brepr, did_you_mean, get_named_section, get_section
from ..errors import CompositionError, ConfigError, LawError
from ..units import CRANK_PER_CAM, DEG, MM
from . import schema
from .laws import TWO_PI, Law, _mirror_half, get_law, law_names
from .schema import CONSTANT_VELOCITY, RAMP_ENDS  # noqa: F401 - re-exported
from .segments import Segment, ValveEvent, carry_term  # noqa: F401 - re-exported (the documented API)
from .table import table_event

#: blend fraction of a constant-velocity ramp when none is given (the schema's default)
DEFAULT_BLEND = schema.OPENING_RAMP.si_default("blend_fraction")


def _check_blend(blend_fraction: float) -> float:
    b = float(blend_fraction)
    if not (0.0 < b <= 0.5) or not math.isfinite(b):
        raise LawError(f"constant-velocity ramp: blend_fraction = {b:g} must be > 0 and <= 0.5")
    return b


def _cv_blend(u, b: float, V: float):
    """Unit ramp running at velocity ``V`` after a half-cosine velocity blend 0 -> V over u in [0, b].

    Blend: f' = V (1 - cos(pi u/b)) / 2; after it f' = V. Returns f and its first three derivatives in u.
    """
    u = np.asarray(u, dtype=float)
    blend = u <= b
    w = math.pi * np.minimum(u, b) / b
    f = np.where(blend, 0.5 * V * (u - b / math.pi * np.sin(w)), V * b / 2.0 + V * (u - b))
    f1 = np.where(blend, 0.5 * V * (1.0 - np.cos(w)), V)
    f2 = np.where(blend, 0.5 * V * math.pi / b * np.sin(w), 0.0)
    f3 = np.where(blend, 0.5 * V * (math.pi / b) ** 2 * np.cos(w), 0.0)
    return f, f1, f2, f3


def constant_velocity_law(blend_fraction: float = DEFAULT_BLEND) -> Law:
    """Unit-rise law of a constant-velocity ramp with half-cosine velocity blends at both ends.

    ``blend_fraction`` b in (0, 0.5]: each blend takes b of the ramp angle; the plateau velocity is
    f' = 1/(1-b) (so Cv = 1/(1-b)); peak acceleration f'' = π/(2 b (1-b)).
    """
    b = _check_blend(blend_fraction)
    V = 1.0 / (1.0 - b)

    def half(u):
        return _cv_blend(u, b, V)

    return Law(f"{CONSTANT_VELOCITY}(b={b:g})", _mirror_half(half), 2, V, 0.5 * V * math.pi / b,
               0.5 * V * (math.pi / b) ** 2, "constant-velocity ramp with half-cosine blends",
               "Norton 2009 ch. 9 (valve-cam ramps)")


def constant_velocity_carry_law(blend_fraction: float = DEFAULT_BLEND) -> Law:
    """Unit-rise law of a constant-velocity ramp that *ends at its velocity* (``end: carry``).

    A half-cosine velocity blend 0 -> V over the first ``blend_fraction`` b of the ramp, then
    constant velocity V = 1/(1 - b/2) to the end (f(1) = 1, f'(1) = V, f''(1) = 0). Cv = V,
    Ca = π V/(2b), Cj = π² V/(2b²). The flank that follows must start at velocity V
    (see :func:`carry_term`).
    """
    b = _check_blend(blend_fraction)
    V = 1.0 / (1.0 - 0.5 * b)

    def unit(u):
        return _cv_blend(u, b, V)

    return Law(f"{CONSTANT_VELOCITY}-carry(b={b:g})", unit, 2, V, 0.5 * V * math.pi / b,
               0.5 * V * (math.pi / b) ** 2, "constant-velocity ramp, blend at the start, ends at velocity V",
               "Norton 2009 (valve-cam ramps)")


# --------------------------------------------------------------------------------------------
# config (the tables of valvetrain_twin.cam.schema)
# --------------------------------------------------------------------------------------------
def _law_from_config(value: Any, path: str, ramp: bool = False, blend: float | None = None,
                     base_dir=None, carry: bool = False) -> Law:
    """A Law from a config value: a law name, ``constant-velocity`` (ramps), or ``{segments: [...]}``."""
    if isinstance(value, Mapping):
        from .compose import law_from_config  # composition from acceleration segments (eqs 10-11)

        return law_from_config(value, path)
    if not isinstance(value, str):
        raise ConfigError(f"{path} = {brepr(value)}: expected a law name or a mapping with 'segments'", path=path)
    if ramp and value == CONSTANT_VELOCITY:
        b = DEFAULT_BLEND if blend is None else blend
        return constant_velocity_carry_law(b) if carry else constant_velocity_law(b)
    try:
        return get_law(value)
    except LawError:
        choices = law_names() + ([CONSTANT_VELOCITY] if ramp else [])
        raise ConfigError(f"{path} = {brepr(value)}: unknown cam law{did_you_mean(value, choices)}",
                          f"choose one of: {', '.join(choices)}", path=path) from None


@dataclass(frozen=True)
class _RampSpec:
    law: Law
    height: float          # [m]
    angle: float           # [rad]
    end_velocity: float    # |velocity| [m/rad] at the ramp/flank joint (0 for end: rest)
    carry_fraction: float  # fraction of the flank over which the carried velocity decays


def _ramp(section: Mapping | None, path: str, S: schema.Section) -> _RampSpec | None:
    if section is None:
        return None
    S.check_keys(section, path)
    h = S.read(section, "height_mm", path)
    beta = S.read(section, "angle_cam_deg", path)
    if h == 0.0 or beta == 0.0:
        if (h == 0.0) != (beta == 0.0):
            raise ConfigError(f"{path}: height_mm and angle_cam_deg must both be > 0 (or both 0 for no ramp)",
                              path=path)
        return None
    blend = S.read(section, "blend_fraction", path)
    law_value = S.read(section, "law", path)
    cv = law_value == CONSTANT_VELOCITY
    end = S.read(section, "end", path)
    if end == "carry" and not cv:
        raise ConfigError(f"{path}.end = carry needs law: {CONSTANT_VELOCITY} (the {brepr(law_value)} ramp ends at rest)",
                          f"set {path}.end: rest or {path}.law: {CONSTANT_VELOCITY}", path=f"{path}.end")
    cf = S.read(section, "carry_fraction", path)
    law = _law_from_config(law_value, f"{path}.law", ramp=True, blend=blend, carry=end == "carry")
    v_end = float(law.unit_rise(1.0)[1]) * h / beta if end == "carry" else 0.0
    return _RampSpec(law, h, beta, v_end, cf)


def load_event(config: Mapping, valve: str) -> ValveEvent:
    """Build the ValveEvent ``valve`` (e.g. 'intake', 'exhaust') from the ``events:`` section of a config.

    Every value is checked against :mod:`valvetrain_twin.cam.schema` (ConfigError naming the YAML path
    and the allowed range); an event that does not return to the base circle raises CompositionError.
    """
    path = f"events.{valve}"
    sec = get_named_section(config, "events", valve, what="valve event")
    if "lift_table" in sec:
        return _table_event_from_config(sec, valve, path)
    E = schema.EVENT
    E.check_keys(sec, path)
    open_crank = E.read(sec, "open_crank_deg", path)
    rocker = E.read(sec, "rocker_ratio", path)
    lash = E.read(sec, "lash_mm", path)
    dwell = E.read(sec, "dwell_cam_deg", path)

    rise = get_section(sec, "rise", path)
    schema.RISE.check_keys(rise, f"{path}.rise")
    h = schema.RISE.read(rise, "lift_mm", f"{path}.rise")
    beta_r = schema.RISE.read(rise, "angle_cam_deg", f"{path}.rise")
    law_r = _law_from_config(rise["law"], f"{path}.rise.law")

    ret = get_section(sec, "return", path)
    schema.RETURN.check_keys(ret, f"{path}.return")
    beta_f = schema.RETURN.read(ret, "angle_cam_deg", f"{path}.return")
    law_f = _law_from_config(ret["law"], f"{path}.return.law")

    ro = _ramp(sec.get("opening_ramp"), f"{path}.opening_ramp", schema.OPENING_RAMP)
    rc = _ramp(sec.get("closing_ramp"), f"{path}.closing_ramp", schema.CLOSING_RAMP)
    h_ro = ro.height if ro else 0.0
    h_rc = rc.height if rc else 0.0
    # the return falls to the closing-ramp height unless a return lift is given explicitly
    h_f = schema.RETURN.read(ret, "lift_mm", f"{path}.return", default=h_ro + h - h_rc)
    residual = h_ro + h - h_f - h_rc
    if abs(residual) > 1e-9 or h_f <= 0.0:
        raise CompositionError(
            f"{path}: the event does not close: lift after the closing ramp is {residual / MM:+.4g} mm, not 0 "
            f"(opening ramp {h_ro / MM:g} + rise {h / MM:g} - return {h_f / MM:g} - closing ramp {h_rc / MM:g} mm)",
            "make rise + opening ramp = return + closing ramp, or omit return.lift_mm",
            joint=None, quantity="lift", jump=residual)

    lash_lift = lash / rocker
    for name, ramp in (("opening_ramp", ro), ("closing_ramp", rc)):
        if ramp is not None and ramp.height < lash_lift:
            raise ConfigError(f"{path}.{name}.height_mm = {ramp.height / MM:g} mm is below the lash at the cam "
                              f"(lash_mm / rocker_ratio = {lash_lift / MM:.4g} mm): the valve would open or close "
                              f"on the main flank", "raise the ramp height or reduce the lash", path=f"{path}.{name}")

    segments: list[Segment] = []
    phi = 0.0
    lift = 0.0

    def add(name, width, dh, law, **kw):
        nonlocal phi, lift
        seg = Segment(name, phi, width, lift, dh, law, **kw)
        if seg.carry > 0.0 and not seg.law_lift > 0.05 * abs(dh):
            ramp = "opening_ramp" if dh > 0 else "closing_ramp"
            raise CompositionError(
                f"{path}.{name}: the ramp velocity carried into the flank ({seg.carry * DEG / MM:.4g} mm/cam deg) "
                f"alone would move {seg.carry_lift / MM:.4g} mm of the {abs(dh) / MM:.4g} mm {name}, leaving "
                f"{seg.law_lift / MM:.4g} mm for the {law.name} law",
                f"lower the ramp velocity (height_mm / angle_cam_deg), lengthen the {name}, or set "
                f"{path}.{ramp}.carry_fraction < 1", joint=None, quantity="lift", jump=seg.law_lift)
        segments.append(seg)
        phi += width
        lift += dh

    if ro:
        add("opening_ramp", ro.angle, ro.height, ro.law)
    add("rise", beta_r, h, law_r, carry=ro.end_velocity if ro else 0.0,
        carry_fraction=ro.carry_fraction if ro else 1.0)
    if dwell > 0:
        add("dwell", dwell, 0.0, None)
    add("return", beta_f, -h_f, law_f, carry=rc.end_velocity if rc else 0.0,
        carry_fraction=rc.carry_fraction if rc else 1.0)
    if rc:
        add("closing_ramp", rc.angle, -rc.height, rc.law, reverse=True)
    if phi >= TWO_PI:
        raise ConfigError(f"{path}: ramps + rise + dwell + return = {math.degrees(phi):g} cam deg must be < 360 cam deg",
                          "shorten the event", path=path)
    open_angle = open_crank * DEG / CRANK_PER_CAM
    return ValveEvent(valve, open_angle, segments, rocker_ratio=rocker, lash=lash,
                      source=E.read(sec, "description", path))


def _table_event_from_config(sec: Mapping, valve: str, path: str) -> ValveEvent:
    """``events.<valve>: {lift_table: FILE, rocker_ratio, lash_mm, noise_mm}`` (see cam.table)."""
    T = schema.TABLE_EVENT
    T.check_keys(sec, path)
    rocker = T.read(sec, "rocker_ratio", path)
    lash = T.read(sec, "lash_mm", path)
    noise = T.read(sec, "noise_mm", path)
    raw = sec["lift_table"]
    if not isinstance(raw, str) or not raw:
        raise ConfigError(f"{path}.lift_table = {brepr(raw)}: expected a CSV file name", path=f"{path}.lift_table")
    p = Path(raw)
    if not p.is_absolute() and not p.is_file() and (PACKAGE_CONFIG_DIR / p).is_file():
        p = PACKAGE_CONFIG_DIR / p  # relative names also resolve against the shipped config folder
    return table_event(p, valve, rocker_ratio=rocker, lash=lash, noise_mm=noise)
