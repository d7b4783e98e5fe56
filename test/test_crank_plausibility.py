"""Physical plausibility of crank readings (issue 11 item 2): no engine turns at 954,930 rpm.

Before, consistent angle and speed at 954,930 rpm were accepted (the monitor reported a 78 mm
"float"), two readings at 2.5e6 rad/s took sim_node from 215 MB to 1,075 MB, and a 1e15 rad skip
published repeated cam angles (float64 cannot resolve 0.001° steps there).
"""

from __future__ import annotations

import math

from valvetrain_twin.crank_input import MAX_ANGLE_RAD, CrankInputGuard
from valvetrain_twin.units import RPM

MAX = 4600.0 * RPM          # 2 x the shipped engine's overspeed (2300 rpm), sim_node's default


def _stream(g, rpm, n=50, t0=0.0, phi0=0.0, speed=True):
    w = rpm * RPM
    return [g.check(t0 + k * 1e-3, phi0 + w * k * 1e-3, w if speed else None) for k in range(n)]


def test_implausible_speed_is_dropped_and_counted():
    g = CrankInputGuard(max_speed_rad_s=MAX)
    d = _stream(g, 954_930.0)
    assert all(x.action == "drop" and x.fault == "implausible" for x in d)
    assert g.counts["implausible"] == 50 and g.status()[0] == "WARN"
    assert "above" in g.last_fault_detail


def test_consistent_implausible_angles_without_speed_never_start_the_dynamics():
    g = CrankInputGuard(max_speed_rad_s=MAX)
    d = _stream(g, 954_930.0, speed=False)
    # no reading advances; a resync carries no speed (LiveSim waits for one), so nothing is integrated
    assert all(x.action == "drop" or (x.action == "resync" and x.cam_speed == 0.0) for x in d)
    assert g.counts["implausible"] >= 20


def test_huge_angle_is_dropped():
    g = CrankInputGuard(max_speed_rad_s=MAX)
    _stream(g, 2000.0, n=10)
    d = g.check(0.011, 1e15, 2000 * RPM)
    assert d.action == "drop" and d.fault == "implausible"
    assert g.check(0.011, 2000 * RPM * 0.011, 2000 * RPM).action == "advance"   # the stream goes on
    assert MAX_ANGLE_RAD == 1e9


def test_plausible_speeds_and_skips_behave_as_before():
    g = CrankInputGuard(max_speed_rad_s=MAX)
    assert all(x.action == "advance" for x in _stream(g, 4500.0)[1:])
    g = CrankInputGuard(max_speed_rad_s=MAX)
    _stream(g, 2000.0, n=10)
    w = 2000 * RPM
    d = g.check(0.010, w * 0.010 + math.radians(200.0), w)              # a skip of 200° crank
    assert d.action == "resync" and d.fault == "skip"
    assert g.check(0.011, w * 0.011 + math.radians(200.0), w).action == "advance"
    assert g.counts["implausible"] == 0
