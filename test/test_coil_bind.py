"""Coil bind as a real stop (issue 16 §1): a unilateral contact at the spring's solid length in every
full-geometry model. Checked against closed forms: the static force balance with the stop, the
piecewise equation of motion on either side of the solid length, and energy conservation of an
undamped valve thrown against the stop."""

from __future__ import annotations

import copy
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dyn_helpers import ZeroEvent
from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNEL_INDEX as C
from valvetrain_twin.dynamics import Stepper, build_model, load_valvetrain, simulate
from valvetrain_twin.dynamics.models import CONTACT_COIL_BIND, reduced_1dof_numbers


@pytest.fixture(scope="module")
def vt():
    cfg, _ = load_config(None)
    c = copy.deepcopy(cfg)
    c["valvetrains"]["exhaust"]["coil_bind"] = "stop"
    return load_valvetrain(c, "exhaust")


def test_every_full_geometry_model_has_the_stop_at_the_solid_length(vt):
    L = vt.coil_bind_lift
    s = vt.springs[0]
    assert L == pytest.approx(s.free_length - s.preload / s.rate - s.solid_length)     # installed − solid
    for model in ("1dof", "2dof", "ohc"):
        lm = build_model(vt, model)
        assert len(lm.ck) == 3 and lm.n_modes == 8
        a = lm.ca[CONTACT_COIL_BIND]
        assert a[lm.valve_dof] == 1.0 and np.count_nonzero(a) == 1
        assert lm.cbeta[CONTACT_COIL_BIND] == pytest.approx(-L) and lm.calpha[CONTACT_COIL_BIND] == 0.0
        assert lm.ck[CONTACT_COIL_BIND] == vt.coil_bind_stiffness
    flag = vt.replace(coil_bind="flag")
    assert all(len(build_model(flag, m).ck) == 2 for m in ("1dof", "2dof", "ohc"))


def test_static_force_balance_with_the_stop(vt):
    """1dof pushed by the cam past the solid length: k_r(i·x_c − lash − x) = F0 + k_s·x + k_cb·(x − L)
    once x > L (the stop carries k_cb·(x − L)), and without the k_cb term below L."""
    lm = build_model(vt, "1dof")
    r = reduced_1dof_numbers(vt)
    i, lash, L, kcb = vt.rocker_ratio, vt.lash, vt.coil_bind_lift, vt.coil_bind_stiffness
    kr, ks, F0 = r["k_r"], r["k_rv"], r["preload"]
    for target in (0.5 * L, 0.99 * L, 1.01 * L, 1.2 * L):
        # the cam lift that would put the valve at `target` without the stop
        xc = ((kr + ks) * target + F0) / kr / i + lash / i
        z, mode = lm.static_state(np.array([xc, 0.0, 0.0, 1.0]))
        x = z[0]
        if target < L:
            assert not mode >> CONTACT_COIL_BIND & 1
            assert x == pytest.approx(target, rel=1e-9)
        else:
            assert mode >> CONTACT_COIL_BIND & 1
            x_ref = (kr * (i * xc - lash) - F0 + kcb * L) / (kr + ks + kcb)
            assert x == pytest.approx(x_ref, rel=1e-9)
            assert L < x < target                       # the stop holds it, it penetrates a little
            d, f = lm.contact_values(z, np.array([xc, 0.0, 0.0, 1.0]))
            assert d[CONTACT_COIL_BIND] == pytest.approx(x - L, rel=1e-9)
            assert f[CONTACT_COIL_BIND] == pytest.approx(kcb * (x - L), rel=1e-9)
            # the force the stop takes is what the cam pushes beyond the spring
            assert f[CONTACT_COIL_BIND] == pytest.approx(kr * (i * xc - lash - x) - F0 - ks * x, rel=1e-6)


def test_valve_thrown_against_the_stop_engages_at_the_solid_length_and_conserves_energy(vt):
    """Undamped 1dof valve, cam clear (lash 40 mm), launched from the seat with the speed that carries
    it 0.3 mm into the stop: the acceleration is −(F0 + k_s x)/m below L and −(F0 + k_s x + k_cb(x − L))/m
    above it (the stop engages at the solid length, not before, not after), and
    ½mv² + F0 x + ½k_s x² + ½k_cb (x − L)₊² stays constant."""
    und = vt.replace(event=ZeroEvent(lash=40e-3), gas=None, spring_damping_ratio=0.0, coil_bind_damping=0.0,
                     seat_damping=0.0)
    r = reduced_1dof_numbers(und)
    m, ks, F0, kcb, L = r["m_rv"], r["k_rv"], r["preload"], und.coil_bind_stiffness, und.coil_bind_lift
    pen = 0.3e-3
    x_top = L + pen
    E = F0 * x_top + 0.5 * ks * x_top ** 2 + 0.5 * kcb * pen ** 2
    v0 = math.sqrt(2 * E / m)
    w = 50.0                                              # slow cam: fine time resolution of the samples
    st = Stepper(und, "1dof", 0.005, speed_quantum=0)
    st.reset(0.0, w, 0.0)
    st.set_state([0.0, v0])
    b = st.advance(math.radians(30), w)
    x, v, a = b[:, C["valve_lift"]], b[:, C["valve_velocity"]], b[:, C["valve_acceleration"]]
    assert x.max() == pytest.approx(x_top, rel=1e-5)     # penetration from the energy balance
    into = x > L
    assert into.sum() > 3 and (~into & (x > 0)).sum() > 3
    a_free = -(F0 + ks * x) / m
    a_stop = a_free - kcb * (x - L) / m
    np.testing.assert_allclose(a[into], a_stop[into], rtol=1e-6, atol=1e-6 * abs(a_stop).max())
    free = ~into & (x > 0)
    np.testing.assert_allclose(a[free], a_free[free], rtol=1e-6, atol=1e-6)
    En = 0.5 * m * v ** 2 + F0 * x + 0.5 * ks * x ** 2 + 0.5 * kcb * np.maximum(x - L, 0) ** 2 \
        + 0.5 * r["k_seat"] * np.minimum(x, 0) ** 2
    assert np.abs(En - E).max() < 1e-6 * E


def test_coil_bind_engages_in_the_pushrod_model_and_is_reported():
    """The pushrod train with its springs shortened to bind 1 mm below the kinematic peak lift: the valve stops
    at the solid length (+ the stop's compression), the summary flags coil bind."""
    cfg, _ = load_config(Path(__file__).resolve().parent.parent / "config" / "qsk19_pushrod.yaml")
    vt = load_valvetrain(cfg, "exhaust")
    peak = vt.event.peak_valve_lift
    s = vt.springs[0]
    short = vt.replace(springs=(replace(s, solid_length=s.installed_length - (peak - 1.0e-3)),))
    assert short.coil_bind_lift == pytest.approx(peak - 1.0e-3)
    r = simulate(short, "pushrod", 1000.0, spacing_deg=0.25)
    lift = r.column("valve_lift")
    assert r.summary()["coil_bind"]
    # held at the solid length: the stop (k_cb per valve, two valves) takes the cam's excess force
    assert short.coil_bind_lift < lift.max() < short.coil_bind_lift + 0.1e-3
    free = simulate(vt, "pushrod", 1000.0, spacing_deg=0.25).column("valve_lift").max()
    assert free > lift.max() + 0.5e-3
