"""The fast paths of the dynamics kernel against their references (docs/deviations_dynamics.md, Performance).

* the numba propagator builder against the numpy phi_tables (itself checked against expm and
  quadrature in test_dyn_validation);
* the scalar 1dof kernel against the generic kernel: the same equations (the generic product is
  summed in SIMD order), so the same switches and numbers to rounding;
* the in-kernel float flag against :func:`float_flags`, the in-kernel drive torque against F·x' (1dof)
  and against scipy.signal.lsim (first-order hold) of the torsion cascade driven by F·x' (ohc);
* the byte-bounded propagator cache: bounded, and a cache miss gives the same numbers as a hit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNEL_INDEX as C
from valvetrain_twin.dynamics import Stepper, build_model, load_valvetrain
from valvetrain_twin.dynamics.integrator import LMAX, ModeTables, float_flags, hermite_maps, hermite_maps_into
from valvetrain_twin.dynamics.stepper import _SpeedTables
from valvetrain_twin.units import engine_rpm_to_cam_rad_s


@pytest.fixture(scope="module")
def vt():
    return load_valvetrain(load_config(None)[0], "exhaust")


@pytest.mark.parametrize("model", ["1dof", "2dof", "ohc"])
def test_numba_tables_match_numpy_phi_tables(vt, model):
    st = Stepper(vt, model, 0.1, max_step_deg=0.1)
    for rpm in (600.0, 2100.0, 3000.0):
        h = st.dtheta / engine_rpm_to_cam_rad_s(rpm)
        ref = ModeTables(st.A, st.B, h)
        new = _SpeedTables(st._bal, h)
        for a, b in ((new.Phi, ref.Phi), (new.H, ref.H), (new.E0, ref.E0)):
            assert a.shape == b.shape
            assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
        assert np.array_equal(new.PE[:, :, :st.A.shape[1]], new.Phi[0]) and new.Phi.shape[0] == LMAX + 1
        T = np.empty((4, 4, 7))
        hermite_maps_into(h, T)
        assert np.array_equal(T, hermite_maps(h))


def _run(vt, model, special, rpm=2700.0, sp=0.25, revs=3, ripple=0.01, **kw):
    w = engine_rpm_to_cam_rad_s(rpm)
    st = Stepper(vt, model, sp, **kw)
    st._special = special
    st.reset(0.3, w, 0.0)
    rng = np.random.default_rng(7)
    cuts = np.sort(rng.uniform(0.3, 0.3 + revs * 2 * math.pi, 60))
    return np.concatenate([st.advance(c, w * (1 + ripple * math.sin(i))) for i, c in enumerate(cuts)]), st


def test_scalar_1dof_kernel_is_the_generic_kernel(vt):
    a, sa = _run(vt, "1dof", True)
    b, sb = _run(vt, "1dof", False)
    assert a.shape == b.shape and len(a) > 1000
    scale = np.maximum(np.abs(b).max(axis=0), 1e-30)
    assert (np.abs(a - b).max(axis=0) <= 1e-11 * scale).all()    # measured 6e-13
    assert np.allclose(sa.state, sb.state, rtol=1e-11, atol=0) and sa.switches == sb.switches > 10
    assert a[:, C["contact_lost"]].any()                         # 2700 rpm floats: the switch path ran


@pytest.mark.parametrize("model", ["1dof", "ohc"])
def test_in_kernel_flags_and_torque_against_references(vt, model):
    b, st = _run(vt, model, True, ripple=0.0)
    th = b[:, C["cam_angle"]]
    xp = vt.event.cam(th).velocity
    seated = b[:, C["seated"]]
    cam_open = (b[:, C["contact_force"]] == 0.0).astype(float)
    f, _ = float_flags(b[:, C["kinematic_lift"]], xp, seated, cam_open, False)
    assert np.array_equal(f, b[:, C["contact_lost"]]) and f.any()
    assert np.allclose(b[:, C["kinematic_lift"]], vt.event.valve(th).lift, rtol=0, atol=1e-12)
    tq = b[:, C["contact_force"]] * xp
    if model == "1dof":                                          # rigid shaft: F·x'
        assert np.allclose(b[:, C["drive_torque"]], tq, rtol=1e-12, atol=1e-9)
    else:   # torsion cascade I1 φ̈ + c_t φ̇ + k_t φ = −F·x', torque k_t φ + c_t φ̇, from rest at the start
        from scipy.signal import lsim
        I1, ct, kt = st.model.torsion
        # the torsion steps at the speed of the physics (the propagators' quantised speed, ≤ 0.05 % off)
        t = (th - th[0]) / st._quantise(engine_rpm_to_cam_rad_s(2700.0))
        T = np.concatenate([[tq[0]], tq])
        tt = np.concatenate([[0.0], t + (t[1] - t[0])])
        y0 = [0.0, 0.0]                                          # reset on the base circle: no load
        _, y, _ = lsim(([[0.0, 1.0], [-kt / I1, -ct / I1]], [[0.0], [-1.0 / I1]], [[kt, ct]], [[0.0]]), T, tt, y0)
        ref = -y[1:]
        assert np.abs(tq).max() > 10.0
        assert np.allclose(b[:, C["drive_torque"]], ref, rtol=0, atol=1e-6 * np.abs(ref).max())


def test_cache_bounded_by_bytes_and_misses_reproduce_hits(vt):
    tiny, st_tiny = _run(vt, "ohc", True, revs=1, cache_bytes=1)       # every new bin evicts the last
    big, st_big = _run(vt, "ohc", True, revs=1)
    assert len(st_tiny._cache) == 1 and st_tiny.builds > len(st_big._cache) - 1
    assert st_big._cache_nbytes == sum(t.nbytes for t in st_big._cache.values())
    assert np.array_equal(tiny, big)
    # a speed inside the same quantum bin reuses the table
    w = engine_rpm_to_cam_rad_s(2100.0)
    st = Stepper(vt, "1dof", 0.5)
    st.reset(0.0, w, 0.0)
    st.advance(1.0, w)
    n = st.builds
    st.advance(2.0, w * (1 + 0.2 * st.speed_quantum))
    assert st.builds == n
    st.advance(3.0, w * (1 + 2.0 * st.speed_quantum))
    assert st.builds == n + 1
    assert build_model(vt, "1dof").n == 1
