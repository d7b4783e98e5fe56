"""Units of bench channels: the names a DAQ writes (INCA, CANape, PUMA, LabVIEW, CSV headers) and
their factor to SI. ``si = (raw * scale + offset) * factor`` (:func:`to_si`); every quantity a
mapping may name is here with the units it accepts. A unit not in the table is an error naming
the channel (never a silent factor 1).
"""

from __future__ import annotations

import math

from ..units import BAR, DEG, G_ACC, MM, RPM

#: quantity -> SI unit shown in messages
SI_UNIT = {"angle": "rad", "angular_speed": "rad/s", "length": "m", "velocity": "m/s", "acceleration": "m/s^2",
           "force": "N", "torque": "N*m", "pressure": "Pa", "time": "s", "level": "1"}

_LBF = 4.4482216152605
_PSI = 6894.757293168

#: quantity -> {unit spelling (lower case, spaces removed): factor to SI}
UNITS: dict[str, dict[str, float]] = {
    "angle": {"deg": DEG, "°": DEG, "degree": DEG, "degrees": DEG, "°ca": DEG, "degca": DEG, "°kw": DEG,
              "°crank": DEG, "°cam": DEG, "rad": 1.0, "rev": 2 * math.pi, "u": 2 * math.pi},
    "angular_speed": {"rpm": RPM, "1/min": RPM, "min^-1": RPM, "min-1": RPM, "u/min": RPM, "rev/min": RPM,
                      "r/min": RPM, "rad/s": 1.0, "deg/s": DEG, "°/s": DEG, "hz": 2 * math.pi, "rev/s": 2 * math.pi,
                      "rps": 2 * math.pi, "1/s": 2 * math.pi},
    "length": {"m": 1.0, "mm": MM, "µm": 1e-6, "um": 1e-6, "μm": 1e-6, "cm": 1e-2, "in": 0.0254},
    "velocity": {"m/s": 1.0, "mm/s": MM, "mm/ms": 1.0},
    "acceleration": {"m/s^2": 1.0, "m/s²": 1.0, "m/s2": 1.0, "m/s/s": 1.0, "mm/s^2": MM, "mm/s²": MM,
                     "g": G_ACC, "g0": G_ACC, "gn": G_ACC},
    "force": {"n": 1.0, "kn": 1e3, "dan": 10.0, "lbf": _LBF, "kgf": 9.80665},
    "torque": {"n*m": 1.0, "nm": 1.0, "n.m": 1.0, "n·m": 1.0, "knm": 1e3, "kn*m": 1e3},
    "pressure": {"pa": 1.0, "kpa": 1e3, "mpa": 1e6, "bar": BAR, "mbar": 100.0, "hpa": 100.0, "psi": _PSI},
    "time": {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "ns": 1e-9, "min": 60.0},
    "level": {"": 1.0, "1": 1.0, "v": 1.0, "mv": 1.0, "-": 1.0, "bit": 1.0, "counts": 1.0, "ttl": 1.0},
}


def norm_unit(unit) -> str:
    """Spelling used as a key of :data:`UNITS` (lower case, spaces and brackets dropped)."""
    u = "" if unit is None else str(unit)
    return u.strip().strip("[]").replace(" ", "").lower()


#: spellings that lower case makes ambiguous (milli- or mega-): the exact spelling decides; any other
#: case of them is refused (None) rather than guessed, except ``mpa`` / ``Mpa`` (MPa: nobody writes mPa
#: for a cylinder pressure)
CASED: dict[str, dict[str, dict[str, float]]] = {
    "force": {"mn": {"mN": 1e-3, "MN": 1e6}},
    "pressure": {"mpa": {"mPa": 1e-3, "MPa": 1e6, "Mpa": 1e6, "mpa": 1e6}},
}


def factor(quantity: str, unit) -> float | None:
    """Factor of ``unit`` to SI for ``quantity``, or None when the unit is not one of that quantity."""
    key = norm_unit(unit)
    cased = CASED.get(quantity, {}).get(key)
    if cased is not None:
        return cased.get(str(unit).strip().strip("[]").replace(" ", ""))
    return UNITS[quantity].get(key)


def known_units(quantity: str) -> str:
    """Comma-separated spellings accepted for ``quantity`` (for an error's hint)."""
    seen = []
    for k in list(UNITS[quantity]) + [c for v in CASED.get(quantity, {}).values() for c in v]:
        if k and k not in seen and k.lower() not in seen:
            seen.append(k)
    return ", ".join(seen[:14])
