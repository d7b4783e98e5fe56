"""numba kernels of the whole-cycle cylinder model (:mod:`.cylinder`): the quasi-steady orifice flow
(Heywood App. C eqs C.8–C.9), the open cylinder's mass and energy balance and its fixed-step RK4 in
crank angle. Kept apart from :mod:`.cylinder` so that numba's on-disk cache of them survives edits
there; cached like the integrator's kernels (:mod:`.warmup`)."""

from __future__ import annotations

import math

import numpy as np

from .cachedir import ensure_cache_dir

ensure_cache_dir()     # before numba (cachedir.py): a read-only package caches its kernels in a per-user dir

from numba import njit  # noqa: E402


@njit(cache=True, error_model="numpy")
def _orifice_k(area, p0, rho0, pt, g, band):
    """:func:`orifice_flow` (compiled)."""
    if area <= 0.0 or pt >= p0:
        return 0.0
    r = pt / p0
    rc = (2.0 / (g + 1.0)) ** (g / (g - 1.0))
    base = area * math.sqrt(p0 * rho0)
    if r <= rc:
        return base * math.sqrt(g) * (2.0 / (g + 1.0)) ** ((g + 1.0) / (2.0 * (g - 1.0)))
    if 1.0 - r < band:
        rb = 1.0 - band
        fb = rb ** (1.0 / g) * math.sqrt(2.0 * g / (g - 1.0) * (1.0 - rb ** ((g - 1.0) / g)))
        return base * fb * (1.0 - r) / band
    return base * r ** (1.0 / g) * math.sqrt(2.0 * g / (g - 1.0) * (1.0 - r ** ((g - 1.0) / g)))


@njit(cache=True, error_model="numpy")
def _rhs_k(m, p, v, dv, a_ex, a_in, g, R, w, p_ex, t_ex, p_in, t_in, band):
    """(dm/dφ, dp/dφ, ṁ_ex, ṁ_in) of the open cylinder (ṁ into the cylinder, kg/s): module docstring."""
    cp = g * R / (g - 1.0)
    rho = m / v
    t = p / (rho * R)
    hsum = 0.0
    q_ex = 0.0
    if a_ex > 0.0:
        if p_ex > p:
            q_ex = _orifice_k(a_ex, p_ex, p_ex / (R * t_ex), p, g, band)
            hsum += q_ex * cp * t_ex
        else:
            q_ex = -_orifice_k(a_ex, p, rho, p_ex, g, band)
            hsum += q_ex * cp * t
    q_in = 0.0
    if a_in > 0.0:
        if p_in > p:
            q_in = _orifice_k(a_in, p_in, p_in / (R * t_in), p, g, band)
            hsum += q_in * cp * t_in
        else:
            q_in = -_orifice_k(a_in, p, rho, p_in, g, band)
            hsum += q_in * cp * t
    return (q_ex + q_in) / w, ((g - 1.0) * hsum / w - g * p * dv) / v, q_ex, q_in


@njit(cache=True, error_model="numpy")
def exchange_kernel(m0, p0, v, dv, a_ex, a_in, h, g, R, w, p_ex, t_ex, p_in, t_in, band):
    """Fixed-step RK4 in crank angle; stage inputs at the node, the midpoint (twice) and the next node."""
    kk = (v.size - 1) // 2
    p = np.empty(kk + 1)
    m = np.empty(kk + 1)
    fe = np.zeros(kk + 1)
    fi = np.zeros(kk + 1)
    mm = m0
    pp = p0
    p[0] = pp
    m[0] = mm
    for i in range(kk):
        j = 2 * i
        d1m, d1p, f1e, f1i = _rhs_k(mm, pp, v[j], dv[j], a_ex[j], a_in[j], g, R, w, p_ex, t_ex, p_in, t_in, band)
        d2m, d2p, _, _ = _rhs_k(mm + 0.5 * h * d1m, pp + 0.5 * h * d1p, v[j + 1], dv[j + 1], a_ex[j + 1],
                                a_in[j + 1], g, R, w, p_ex, t_ex, p_in, t_in, band)
        d3m, d3p, _, _ = _rhs_k(mm + 0.5 * h * d2m, pp + 0.5 * h * d2p, v[j + 1], dv[j + 1], a_ex[j + 1],
                                a_in[j + 1], g, R, w, p_ex, t_ex, p_in, t_in, band)
        d4m, d4p, _, _ = _rhs_k(mm + h * d3m, pp + h * d3p, v[j + 2], dv[j + 2], a_ex[j + 2], a_in[j + 2],
                                g, R, w, p_ex, t_ex, p_in, t_in, band)
        fe[i] = f1e
        fi[i] = f1i
        mm += h / 6.0 * (d1m + 2.0 * d2m + 2.0 * d3m + d4m)
        pp += h / 6.0 * (d1p + 2.0 * d2p + 2.0 * d3p + d4p)
        p[i + 1] = pp
        m[i + 1] = mm
        if not (mm > 0.0 and pp > 0.0 and math.isfinite(pp)):
            return p, m, fe, fi, i + 1
    _, _, fe[kk], fi[kk] = _rhs_k(mm, pp, v[2 * kk], dv[2 * kk], a_ex[2 * kk], a_in[2 * kk], g, R, w, p_ex, t_ex,
                                  p_in, t_in, band)
    return p, m, fe, fi, -1
