"""Unit conversions used at the edges (CLI, config, plots). SI inside (REP 103).

Names say the unit: ``DEG`` converts degrees to radians (``x_deg * DEG``), ``MM`` millimetres to
metres, ``rpm_to_rad_s`` revolutions per minute to rad/s.
"""

from __future__ import annotations

import math

DEG = math.pi / 180.0          # rad per degree
MM = 1.0e-3                    # m per mm
RPM = 2.0 * math.pi / 60.0     # rad/s per rpm
BAR = 1.0e5                    # Pa per bar
G_ACC = 9.80665                # m/s^2, standard gravity (for "g" displays only)

#: crank revolutions per cam revolution in a four-stroke engine
CRANK_PER_CAM = 2.0


def rpm_to_rad_s(rpm):
    """Engine or shaft speed [rpm] -> angular speed [rad/s]."""
    return rpm * RPM


def rad_s_to_rpm(omega):
    """Angular speed [rad/s] -> [rpm]."""
    return omega / RPM


def engine_rpm_to_cam_rad_s(engine_rpm):
    """Engine (crank) speed [rpm] -> camshaft angular speed ω [rad/s] (4-stroke, 2:1)."""
    return engine_rpm * RPM / CRANK_PER_CAM


def cam_rad_s_to_engine_rpm(omega_cam):
    """Camshaft angular speed ω [rad/s] -> engine (crank) speed [rpm] (4-stroke, 2:1)."""
    return omega_cam * CRANK_PER_CAM / RPM


# ------------------------------------------------------------------------------ units of config keys
#: config key suffix -> its unit as written in the YAML (longest suffix first; the config's own naming,
#: docs/usage.md): what sim_node's parameter descriptors and a study's factors show
UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_j_per_kg_k", "J/(kg·K)"), ("_k", "K"),
    ("_n_m_s_per_rad", "N·m·s/rad"), ("_n_m_per_rad", "N·m/rad"), ("_n_s_per_m", "N·s/m"),
    ("_n_per_mm", "N/mm"), ("_kg_m2", "kg·m²"), ("_crank_deg", "deg crank"), ("_cam_deg", "deg cam"),
    ("_kg", "kg"), ("_deg", "deg"), ("_mm", "mm"), ("_bar", "bar (absolute)"), ("_gpa", "GPa"),
    ("_rpm", "rpm"), ("_hz", "Hz"), ("_n", "N"), ("_ratio", "-"), ("_fraction", "-"), ("_coils", "coils"),
)
#: whole keys without a unit suffix
UNIT_KEYS = {"spring_elements": "count", "rocker_ratio": "-", "poisson_ratio": "-", "carry_fraction": "-",
             "blend_fraction": "-"}


def unit_of(key: str) -> str:
    """Unit of a config key (``rate_n_per_mm`` -> ``N/mm``) or of the last key of a dotted path
    (``valvetrains.exhaust.springs.0.rate_n_per_mm``); '' when it names none."""
    key = key.rsplit(".", 1)[-1]
    if key in UNIT_KEYS:
        return UNIT_KEYS[key]
    for suffix, unit in UNIT_SUFFIXES:
        if key.endswith(suffix):
            return unit
    return ""
