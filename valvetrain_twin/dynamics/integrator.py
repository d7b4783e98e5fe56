"""Exact exponential integrator for linear systems with unilateral contacts (numba kernel).

Between contact switches the model is ``ż = A_m z + B_m u(t)`` (mode m). Over a step of length h the
cam input x_c(t) is the cubic Hermite interpolant of the cam lift and its time derivative at both
ends (so ẋ_c is its derivative, exactly consistent), the gas force is linear, and the solution is
exact for these inputs (variation of constants; Hochbruck & Ostermann, "Exponential integrators",
Acta Numerica 19, 2010, eq 2.9 with the φ-functions):

    z(h) = e^{hA} z0 + Σ_j G_j B c_j,   G_j = ∫_0^h e^{A(h−s)} (s/h)^j ds = j!·h·φ_{j+1}(hA)

for the input polynomial u(s) = Σ_j c_j (s/h)^j. The φ-functions are taken from their Taylor series at
h/2^(L+s) (norm ≤ 1/4) and doubled up: e^{2hA} = (e^{hA})², G_j(2h) = 2^{−j}(e^{hA} G_j(h) + Σ_k C(j,k) G_k(h)),
which gives the whole dyadic ladder h, h/2, ..., h/2^L at once.

Contact switches: the contact functions δ_i, F_i of the current mode are cubic-Hermite interpolated
over the step from their exact values and derivatives at both ends (ż from the mode's equations), so
that a brief crossing that returns before the end of the step is also seen; the first switch is
bracketed and bisected to 2^−L of the step, the state is advanced exactly to the first dyadic point
after it with dyadic pieces, the mode is re-evaluated from the exact state there, and the step goes
on. Event times are thus located to h/1024 (L = 10) and no step ever straddles a switch by more.
"""

from __future__ import annotations

import math

import numpy as np

from .cachedir import ensure_cache_dir

ensure_cache_dir()     # before numba: a read-only package caches its kernels in a per-user dir (cachedir.py)

from numba import njit  # noqa: E402

from llvmlite import ir as llvm_ir  # noqa: E402
from numba.core import cgutils, types  # noqa: E402
from numba.core.errors import TypingError  # noqa: E402
from numba.extending import intrinsic  # noqa: E402
from numba.np.arrayobj import make_array, populate_array  # noqa: E402

from .models import CONTACT_CAM, CONTACT_SEAT  # noqa: E402

LMAX = 10               # dyadic levels: events located to h / 2**LMAX
NPOLY = 4               # cubic input polynomial
NSCAN = 8               # interior scan points of the Hermite event functions


def phi_tables(A: np.ndarray, B: np.ndarray, h: float, lmax: int = LMAX) -> tuple[np.ndarray, np.ndarray]:
    """Dyadic ladder of propagators for one mode.

    Returns ``Phi`` (lmax+1, m, m) with Phi[L] = e^{A h/2^L} and ``H`` (lmax+1, NPOLY, m, n_in) with
    H[L, j] = G_j(h/2^L) B (normalised input monomials (s/h_L)^j).
    """
    m = A.shape[0]
    # balance the [q, q̇] structure: A' = S⁻¹ A S with S = diag(1, s), s ~ the largest eigenfrequency,
    # so that the norm that sets the Taylor scaling is ~ ω_max instead of ω_max²
    n = m // 2
    sc = np.ones(m)
    if m % 2 == 0 and n > 0 and np.allclose(A[:n, :n], 0) and np.allclose(A[:n, n:], np.eye(n)):
        sc[n:] = math.sqrt(max(np.abs(A[n:, :n]).sum(axis=1).max(), 1.0))
    A_full, B_full = A, B
    A = A_full * (sc[None, :] / sc[:, None])
    B = B_full / sc[:, None]
    h_f = h / 2.0 ** lmax
    nrm = np.abs(A).sum(axis=1).max() * h_f
    extra = max(0, int(math.ceil(math.log2(nrm / 0.25)))) if nrm > 0.25 else 0
    h0 = h_f / 2.0 ** extra
    X = A * h0
    # φ_4(X) = Σ_p X^p/(p+4)! by Horner (||X|| <= 1/4: 12 terms < 1e-17), then the exact recurrence
    # φ_k(X) = X φ_{k+1}(X) + I/k! down to φ_0 = e^X (stable for small ||X||)
    nterm = 12
    I = np.eye(m)
    acc = I / math.factorial(nterm + NPOLY)
    for p in range(nterm - 1, -1, -1):
        acc = X @ acc + I / math.factorial(p + NPOLY)
    phis: list[np.ndarray] = [I] * (NPOLY + 1)
    phis[NPOLY] = acc
    for k in range(NPOLY - 1, -1, -1):
        phis[k] = X @ phis[k + 1] + I / math.factorial(k)
    Phi = phis[0]
    G = [math.factorial(j) * h0 * phis[j + 1] @ B for j in range(NPOLY)]
    binom = [[math.comb(j, k) for k in range(NPOLY)] for j in range(NPOLY)]
    Phis = np.zeros((lmax + 1, m, m))
    Hs = np.zeros((lmax + 1, NPOLY, m, B.shape[1]))
    total = lmax + extra
    for step in range(total + 1):
        if step >= extra:
            L = lmax - (step - extra)
            Phis[L] = Phi
            for j in range(NPOLY):
                Hs[L, j] = G[j]
        if step == total:
            break
        Gn = []
        for j in range(NPOLY):
            s = Phi @ G[j]
            for k in range(j + 1):
                s = s + binom[j][k] * G[k]
            Gn.append(s / 2.0 ** j)
        G = Gn
        Phi = Phi @ Phi
    # back to the original basis: Φ = S Φ' S⁻¹, H = S H'
    Phis = Phis * (sc[None, :, None] / sc[None, None, :])
    Hs = Hs * sc[None, None, :, None]
    return Phis, Hs


def hermite_maps(h: float) -> np.ndarray:
    """(NPOLY, 4, 7): normalised input-polynomial coefficients Cf[j, col] as linear maps of
    p = (x0, x1, v0, v1, g0, g1, 1) (cubic Hermite cam lift, its derivative, linear gas, constant)."""
    T = np.zeros((NPOLY, 4, 7))
    # x_c
    T[0, 0, 0] = 1.0
    T[1, 0, 2] = h
    T[2, 0, [0, 1, 2, 3]] = [-3.0, 3.0, -2.0 * h, -h]
    T[3, 0, [0, 1, 2, 3]] = [2.0, -2.0, h, h]
    # ẋ_c = (1/h) d/dτ
    T[0, 1] = T[1, 0] / h
    T[1, 1] = 2.0 * T[2, 0] / h
    T[2, 1] = 3.0 * T[3, 0] / h
    # gas, constant
    T[0, 2, 4] = 1.0
    T[1, 2, [4, 5]] = [-1.0, 1.0]
    T[0, 3, 6] = 1.0
    return T


@njit(cache=True, error_model="numpy")
def hermite_maps_into(h, T):
    """numba :func:`hermite_maps` into T (NPOLY, 4, 7) (the same entries; no numpy fancy indexing)."""
    T[:, :, :] = 0.0
    T[0, 0, 0] = 1.0
    T[1, 0, 2] = h
    T[2, 0, 0], T[2, 0, 1], T[2, 0, 2], T[2, 0, 3] = -3.0, 3.0, -2.0 * h, -h
    T[3, 0, 0], T[3, 0, 1], T[3, 0, 2], T[3, 0, 3] = 2.0, -2.0, h, h
    for q in range(7):
        T[0, 1, q] = T[1, 0, q] / h
        T[1, 1, q] = 2.0 * T[2, 0, q] / h
        T[2, 1, q] = 3.0 * T[3, 0, q] / h
    T[0, 2, 4] = 1.0
    T[1, 2, 4], T[1, 2, 5] = -1.0, 1.0
    T[0, 3, 6] = 1.0


class ModeTables:
    """Propagator ladders for every contact mode at one step length h (numpy reference of the numba
    :func:`build_tables` the Stepper uses; tests and the benchmark compare the two)."""

    def __init__(self, A_modes: np.ndarray, B_modes: np.ndarray, h: float, lmax: int = LMAX):
        self.h = h
        P, H = zip(*(phi_tables(A, B, h, lmax) for A, B in zip(A_modes, B_modes)))
        # layout for the kernel: [L, mode, ...]
        self.Phi = np.ascontiguousarray(np.stack(P, axis=1))
        self.H = np.ascontiguousarray(np.stack(H, axis=1))
        T = hermite_maps(h)
        # E0[mode] = Σ_j H[0, mode, j] @ T[j]   (m, 7)
        self.E0 = np.ascontiguousarray(np.einsum("kjrc,jcq->krq", self.H[0], T))


# ----------------------------------------------------------------------------------------------
# numba kernel
# ----------------------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _input_poly(x0, x1, v0, v1, g0, g1, h, Cf):
    """Normalised input polynomial coefficients Cf[j, col] over one step (cols x_c, ẋ_c, gas, 1)."""
    c1 = h * v0
    c2 = 3.0 * (x1 - x0) - h * (2.0 * v0 + v1)
    c3 = 2.0 * (x0 - x1) + h * (v0 + v1)
    Cf[0, 0] = x0
    Cf[1, 0] = c1
    Cf[2, 0] = c2
    Cf[3, 0] = c3
    Cf[0, 1] = c1 / h
    Cf[1, 1] = 2.0 * c2 / h
    Cf[2, 1] = 3.0 * c3 / h
    Cf[3, 1] = 0.0
    Cf[0, 2] = g0
    Cf[1, 2] = g1 - g0
    Cf[2, 2] = 0.0
    Cf[3, 2] = 0.0
    Cf[0, 3] = 1.0
    Cf[1, 3] = 0.0
    Cf[2, 3] = 0.0
    Cf[3, 3] = 0.0


@njit(cache=True, error_model="numpy")
def _eval_u(Cf, tau, h, u):
    """Input vector u(τ) and returns ẍ_c(τ) [m/s²]."""
    for c in range(4):
        u[c] = Cf[0, c] + tau * (Cf[1, c] + tau * (Cf[2, c] + tau * Cf[3, c]))
    return (2.0 * Cf[2, 0] + 6.0 * Cf[3, 0] * tau) / (h * h)


@njit(cache=True, error_model="numpy")
def _piece(z, znew, mode, L, tau_a, Cf, Phi, H, D):
    """Advance z over the dyadic piece [τa, τa + 2^-L] of the step in mode ``mode`` -> znew."""
    m = z.shape[0]
    w = 1.0 / (1 << L)
    # re-centre the input polynomial on the piece: D[j, c] = Σ_{k>=j} C(k,j) Cf[k,c] τa^(k-j) w^j
    for c in range(4):
        c0 = Cf[0, c]
        c1 = Cf[1, c]
        c2 = Cf[2, c]
        c3 = Cf[3, c]
        t = tau_a
        D[0, c] = c0 + t * (c1 + t * (c2 + t * c3))
        D[1, c] = (c1 + t * (2.0 * c2 + 3.0 * t * c3)) * w
        D[2, c] = (c2 + 3.0 * t * c3) * w * w
        D[3, c] = c3 * w * w * w
    P = Phi[L, mode]
    for r in range(m):
        s = 0.0
        for k in range(m):
            s += P[r, k] * z[k]
        for j in range(4):
            Hj = H[L, mode, j]
            for c in range(4):
                s += Hj[r, c] * D[j, c]
        znew[r] = s


@njit(cache=True, error_model="numpy")
def _advance(z, tmp, mode, ia, ib, Cf, Phi, H, D, lmax):
    """Advance z in place from grid point ia to ib (units of 2^-lmax of the step), dyadic pieces."""
    while ia < ib:
        # largest piece that starts at ia (alignment) and fits
        L = 0
        while True:
            size = 1 << (lmax - L)
            if ia % size == 0 and ia + size <= ib:
                break
            L += 1
        _piece(z, tmp, mode, L, ia / float(1 << lmax), Cf, Phi, H, D)
        for r in range(z.shape[0]):
            z[r] = tmp[r]
        ia += 1 << (lmax - L)


@njit(cache=True, error_model="numpy")
def _indicator(vals):
    mode = 0
    for i in range(vals.shape[0]):
        if vals[i, 0] > 0.0 and vals[i, 2] > 0.0:
            mode |= 1 << i
    return mode


@njit(cache=True, error_model="numpy")
def _herm(p0, m0, p1, m1, s):
    s2 = s * s
    s3 = s2 * s
    return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1


@njit(cache=True, error_model="numpy")
def _herm_mode(va, vb, W, s):
    """Contact mode predicted by the Hermite interpolants at local fraction s of a sub-interval."""
    mode = 0
    for i in range(va.shape[0]):
        d = _herm(va[i, 0], W * va[i, 1], vb[i, 0], W * vb[i, 1], s)
        f = _herm(va[i, 2], W * va[i, 3], vb[i, 2], W * vb[i, 3], s)
        if d > 0.0 and f > 0.0:
            mode |= 1 << i
    return mode


@njit(cache=True, error_model="numpy")
def _surely_same(va, vb, W, mode):
    """True when the Hermite event functions provably keep the contact mode over the interval.

    On [0, 1] the Hermite basis gives H(s) >= min(p0, p1) - 4/27 (|m0| + |m1|) and
    H(s) <= max(p0, p1) + 4/27 (|m0| + |m1|) (h00 + h01 = 1, |h10|, |h11| <= 4/27).
    """
    for i in range(va.shape[0]):
        sd = 4.0 / 27.0 * W * (abs(va[i, 1]) + abs(vb[i, 1]))
        sf = 4.0 / 27.0 * W * (abs(va[i, 3]) + abs(vb[i, 3]))
        if mode >> i & 1:
            if min(va[i, 0], vb[i, 0]) - sd <= 0.0 or min(va[i, 2], vb[i, 2]) - sf <= 0.0:
                return False
        else:
            if not (max(va[i, 0], vb[i, 0]) + sd < 0.0 or max(va[i, 2], vb[i, 2]) + sf < 0.0):
                return False
    return True


@njit(cache=True)
def float_flags(kin, kin_vel, seated, cam_open, landed):
    """Valve-float flag per sample and the carried ``landed`` state.

    Float = cam contact open while the kinematic lift is > 0 and the valve is off its seat, unless the
    valve has already landed on its seat on the closing side of the event (kinematic velocity < 0):
    lift-offs after that landing are seat bounces, not float. ``landed`` is cleared on the opening side
    (kinematic velocity > 0) of the next event.
    """
    n = kin.shape[0]
    out = np.zeros(n)
    for i in range(n):
        if kin_vel[i] > 0.0:
            landed = False
        if seated[i] > 0.5 and kin[i] > 0.0 and kin_vel[i] < 0.0:
            landed = True
        if cam_open[i] > 0.5 and kin[i] > 0.0 and seated[i] < 0.5 and not landed:
            out[i] = 1.0
    return out, landed


# ----------------------------------------------------------------------------------------------
# the Stepper's kernels: propagator builder in numba, one kernel that writes whole sample rows
# ----------------------------------------------------------------------------------------------
def balance_modes(A_modes: np.ndarray, B_modes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed-independent part of :func:`phi_tables`: the balanced A' = S⁻¹AS, B' = S⁻¹B and the scale S.

    Returns (As, Bs, sc) with sc (modes, m) the diagonal of S per mode (same rule as phi_tables).
    """
    nm, m = A_modes.shape[0], A_modes.shape[1]
    n = m // 2
    sc = np.ones((nm, m))
    As = np.empty_like(A_modes, dtype=float)
    Bs = np.empty_like(B_modes, dtype=float)
    for md in range(nm):
        A, B = A_modes[md], B_modes[md]
        if m % 2 == 0 and n > 0 and np.allclose(A[:n, :n], 0) and np.allclose(A[:n, n:], np.eye(n)):
            sc[md, n:] = math.sqrt(max(np.abs(A[n:, :n]).sum(axis=1).max(), 1.0))
        As[md] = A * (sc[md][None, :] / sc[md][:, None])
        Bs[md] = B / sc[md][:, None]
    return np.ascontiguousarray(As), np.ascontiguousarray(Bs), np.ascontiguousarray(sc)


@njit(cache=True, error_model="numpy")
def _mm(A, B, C):
    """C = A @ B (small dense matrices, row-major loops)."""
    ra, ka = A.shape
    kb = B.shape[1]
    for r in range(ra):
        for c in range(kb):
            C[r, c] = 0.0
        for k in range(ka):
            a = A[r, k]
            for c in range(kb):
                C[r, c] += a * B[k, c]


@njit(cache=True, error_model="numpy")
def build_tables(As, Bs, sc, h, lmax, T, Phis, Hs, E0):
    """numba version of :func:`phi_tables` for every mode at once, plus the fast-path input map E0.

    Same algorithm and constants as phi_tables (balanced basis, 12-term Horner of φ_4 at h/2^(lmax+s)
    with norm <= 1/4, recurrence down to φ_0, dyadic doubling up to h). Fills Phis (lmax+1, modes, m, m),
    Hs (lmax+1, modes, NPOLY, m, n_in) and E0 (modes, m, 7) = Σ_j H[0, mode, j] @ T[j].
    """
    nm = As.shape[0]
    m = As.shape[1]
    ni = Bs.shape[2]
    nterm = 12
    fact = np.ones(nterm + NPOLY + 1)
    for i in range(1, nterm + NPOLY + 1):
        fact[i] = fact[i - 1] * i
    X = np.empty((m, m))
    acc = np.empty((m, m))
    t1 = np.empty((m, m))
    phis = np.empty((NPOLY + 1, m, m))
    G = np.empty((NPOLY, m, ni))
    Gn = np.empty((NPOLY, m, ni))
    Phi = np.empty((m, m))
    tg = np.empty((m, ni))
    for md in range(nm):
        A = As[md]
        nrm = 0.0
        for r in range(m):
            s = 0.0
            for k in range(m):
                s += abs(A[r, k])
            nrm = max(nrm, s)
        h_f = h / 2.0 ** lmax
        nrm *= h_f
        extra = 0
        if nrm > 0.25:
            extra = max(0, int(math.ceil(math.log2(nrm / 0.25))))
        h0 = h_f / 2.0 ** extra
        for r in range(m):
            for k in range(m):
                X[r, k] = A[r, k] * h0
                acc[r, k] = 0.0
            acc[r, r] = 1.0 / fact[nterm + NPOLY]
        for p in range(nterm - 1, -1, -1):
            _mm(X, acc, t1)
            for r in range(m):
                t1[r, r] += 1.0 / fact[p + NPOLY]
            acc[:, :] = t1
        phis[NPOLY] = acc
        for k in range(NPOLY - 1, -1, -1):
            _mm(X, phis[k + 1], t1)
            for r in range(m):
                t1[r, r] += 1.0 / fact[k]
            phis[k] = t1
        Phi[:, :] = phis[0]
        for j in range(NPOLY):
            _mm(phis[j + 1], Bs[md], tg)
            for r in range(m):
                for c in range(ni):
                    G[j, r, c] = fact[j] * h0 * tg[r, c]
        total = lmax + extra
        for step in range(total + 1):
            if step >= extra:
                L = lmax - (step - extra)
                for r in range(m):
                    for k in range(m):
                        Phis[L, md, r, k] = Phi[r, k] * (sc[md, r] / sc[md, k])
                    for j in range(NPOLY):
                        for c in range(ni):
                            Hs[L, md, j, r, c] = G[j, r, c] * sc[md, r]
            if step == total:
                break
            for j in range(NPOLY):
                _mm(Phi, G[j], tg)
                for k in range(j + 1):
                    b = fact[j] / (fact[k] * fact[j - k])
                    for r in range(m):
                        for c in range(ni):
                            tg[r, c] = tg[r, c] + b * G[k, r, c]
                sj = 2.0 ** j
                for r in range(m):
                    for c in range(ni):
                        Gn[j, r, c] = tg[r, c] / sj
            G[:, :, :] = Gn
            _mm(Phi, Phi, t1)
            Phi[:, :] = t1
        # E0[md] = Σ_j H[0, md, j] @ T[j]
        for r in range(m):
            for q in range(T.shape[2]):
                s = 0.0
                for j in range(NPOLY):
                    for c in range(ni):
                        s += Hs[0, md, j, r, c] * T[j, c, q]
                E0[md, r, q] = s


@njit(cache=True, error_model="numpy")
def _contacts2(z, u, xdd, mode, ca, CV, MR, vals):
    """vals[i] = (δ, δ̇, F, Ḟ) of contact i at state z, input u = (x_c, ẋ_c, gas, 1) and ẍ_c = xdd.

    CV rows (α, β, k, c) per contact; MR[mode, i] = [Rz | Ru] gives a_i·q̈ of the mode, so that
    δ̈ = a_i·q̈ + α ẍ_c and Ḟ = k δ̇ + c δ̈.
    """
    nc = CV.shape[1]
    m = z.shape[0]
    n = m // 2
    for i in range(nc):
        al = CV[0, i]
        d = al * u[0] + CV[1, i]
        dd = al * u[1]
        ddd = al * xdd
        for k in range(n):
            a = ca[i, k]
            d += a * z[k]
            dd += a * z[n + k]
        for k in range(m):
            ddd += MR[mode, i, k] * z[k]
        for c in range(4):
            ddd += MR[mode, i, m + c] * u[c]
        vals[i, 0] = d
        vals[i, 1] = dd
        vals[i, 2] = CV[2, i] * d + CV[3, i] * dd
        vals[i, 3] = CV[2, i] * dd + CV[3, i] * ddd


@njit(cache=True, error_model="numpy")
def _slow_step(z, zb, tmp, mode, va, vb, Cf, D, u, h, Phi, H, ca, CV, MR, lmax):
    """Locate and cross the contact switches inside one step (z at its start, zb/vb the fast-path end
    state and contact values in ``mode``). Returns (mode at the end, switches); z, va at the end."""
    full = 1 << lmax
    m = z.shape[0]
    ia = 0
    nsw = 0
    first_pass = True
    while ia < full:
        if not first_pass:
            for r in range(m):
                zb[r] = z[r]
            _advance(zb, tmp, mode, ia, full, Cf, Phi, H, D, lmax)
            xdd = _eval_u(Cf, 1.0, h, u)
            _contacts2(zb, u, xdd, mode, ca, CV, MR, vb)
        first_pass = False
        W = (full - ia) / float(full) * h      # duration of the sub-interval [s]
        hit = -1
        if _surely_same(va, vb, W, mode):
            hit = 0
        else:
            for k in range(1, NSCAN + 1):
                if _herm_mode(va, vb, W, k / float(NSCAN)) != mode:
                    hit = k
                    break
        if hit <= 0 and _indicator(vb) == mode:
            for r in range(m):
                z[r] = zb[r]
            va[:, :] = vb
            break
        if hit <= 0:
            hit = NSCAN
        lo = (hit - 1) / float(NSCAN)
        hi = hit / float(NSCAN)
        ngrid = full - ia
        while (hi - lo) * ngrid > 0.5:
            mid = 0.5 * (lo + hi)
            if _herm_mode(va, vb, W, mid) != mode:
                hi = mid
            else:
                lo = mid
        ib = ia + int(math.ceil(hi * ngrid - 1e-9))
        if ib <= ia:
            ib = ia + 1
        if ib > full:
            ib = full
        _advance(z, tmp, mode, ia, ib, Cf, Phi, H, D, lmax)
        ia = ib
        xdd = _eval_u(Cf, ia / float(full), h, u)
        _contacts2(z, u, xdd, mode, ca, CV, MR, va)
        newmode = _indicator(va)
        if newmode != mode:
            mode = newmode
            nsw += 1
            _contacts2(z, u, xdd, mode, ca, CV, MR, va)
    return mode, nsw


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})
def _matvec(P, z, out):
    """out = P @ z (the full-step product [Φ | E0]·[z, p] of the generic fast path; reassociated for SIMD)."""
    m = P.shape[0]
    q = P.shape[1]
    for r in range(m):
        s = 0.0
        for k in range(q):
            s += P[r, k] * z[k]
        out[r] = s


def _stack_array(context, builder, shape):
    """A zeroed C-contiguous float64 array of constant ``shape`` on the caller's stack (no meminfo)."""
    size = max(math.prod(shape), 1)
    fty = context.get_value_type(types.float64)
    ptr = cgutils.alloca_once(builder, fty, size=size)
    aty = llvm_ir.ArrayType(fty, size)
    builder.store(cgutils.get_null_value(aty), builder.bitcast(ptr, aty.as_pointer()))
    ary = make_array(types.Array(types.float64, len(shape), "C"))(context, builder)
    intp = context.get_value_type(types.intp)
    strides = [8 * math.prod(shape[i + 1:]) for i in range(len(shape))]
    populate_array(ary, data=ptr, shape=[intp(n) for n in shape], strides=[intp(st) for st in strides],
                   itemsize=intp(8), meminfo=None)
    return ary._getvalue()


def _literal_shape(*dims):
    if not all(isinstance(d, types.IntegerLiteral) for d in dims):
        raise TypingError("a stack array's shape must be compile-time constants")
    return tuple(d.literal_value for d in dims)


@intrinsic
def _stack_zeros1(typingctx, n):
    """np.zeros(n) on the stack for a compile-time constant n: a small kernel's scratch that LLVM keeps in
    registers once the loops over it are unrolled (it must not be passed to a function that is not inlined)."""
    shape = _literal_shape(n)
    return types.Array(types.float64, 1, "C")(n), lambda ctx, b, sig, args: _stack_array(ctx, b, shape)


@intrinsic
def _stack_zeros2(typingctx, n, k):
    """np.zeros((n, k)) on the stack for compile-time constants n, k (see :func:`_stack_zeros1`)."""
    shape = _literal_shape(n, k)
    return types.Array(types.float64, 2, "C")(n, k), lambda ctx, b, sig, args: _stack_array(ctx, b, shape)


@njit(inline="always")
def _load_mode(PE, MR, mode, PEm, MRm):
    """The coefficients of contact mode ``mode`` into the kernel's copies: PEm = PE[mode], MRm[0] = MR[mode]
    (inlined, so that the copies could be stack arrays)."""
    for r in range(PEm.shape[0]):
        for k in range(PEm.shape[1]):
            PEm[r, k] = PE[mode, r, k]
    for i in range(MRm.shape[1]):
        for k in range(MRm.shape[2]):
            MRm[0, i, k] = MR[mode, i, k]


def _kernel(M: int, NC: int, TOR: bool, ORDERED: bool, name: str):
    """The Stepper's kernel, one source for every model: numba compiles one instance per set of constants.

    ``M``, ``NC``: the state dimension and the number of contacts as compile-time constants (0: read from
    the arrays), so that an instance for a small model has its loops unrolled and its state in registers.
    ``TOR``: the torsion cascade is compiled in. ``ORDERED``: the full-step product [Φ(h) | E0]·[z, p] is
    summed in a fixed order, (Φ z) + (E0 p) (strict IEEE; else reassociated for SIMD by :func:`_matvec`).
    The function is named ``name`` for numba's cache (its closure constants are part of the cache key).
    """
    M4, N2 = M + 4, M // 2   # the shapes of the stack copies (compile-time constants)

    def kernel(z, ty, Phi, H, E0, PE, MR, CV, ca, outf, tor, tab, cols, out,
               mode, idx, N, K, n_sub, cnt, k0, lmax, h, omq, om, dth, t_prev, th_prev, slope, cscale,
               has_tor, landed, t_last, t_last_ok):
        m = M if M else z.shape[0]
        nc = NC if NC else CV.shape[1]
        tor_on = has_tor if TOR else False
        # the fast path's state zl, end state zb, input u and contact values va, vb: on the stack when the sizes
        # are constants (in registers once the loops are unrolled), the state array itself otherwise; the
        # slow path works on heap copies (zs, ...: a stack array must not reach a function not inlined)
        if M:
            zl = _stack_zeros1(M)
            zb = _stack_zeros1(M)
            u = _stack_zeros1(4)
            va = _stack_zeros2(NC, 4)
            vb = _stack_zeros2(NC, 4)
            for r in range(m):
                zl[r] = z[r]
        else:
            zl = z
            zb = np.zeros(m)
            u = np.zeros(4)
            va = np.zeros((nc, 4))
            vb = np.zeros((nc, 4))
        # the current mode's coefficients [Φ(h) | E0] and MR rows, copied into heap arrays at each switch (in
        # memory for every instance: as stack arrays of the 1dof instance they became 36 loop-carried values
        # that LLVM spilled at every step, ~5-7 % of its time); the contact and output functionals, copied
        # once, on the stack for constant sizes (loop invariants: the output rows written to ``out`` cannot
        # alias them)
        n = m // 2
        PEm = np.zeros((m, m + 7))
        MRm = np.zeros((1, nc + 1, m + 4))
        if M:
            CVl = _stack_zeros2(4, NC)
            cal = _stack_zeros2(NC, N2)
            outl = _stack_zeros2(4, M4)
        else:
            CVl = np.zeros((4, nc))
            cal = np.zeros((nc, n))
            outl = np.zeros((4, m + 4))
        for i in range(nc):
            for c in range(4):
                CVl[c, i] = CV[c, i]
            for k in range(n):
                cal[i, k] = ca[i, k]
        for r in range(4):
            for k in range(m + 4):
                outl[r, k] = outf[r, k]
        zs = np.zeros(m)
        zbs = np.zeros(m)
        us = np.zeros(4)
        vas = np.zeros((nc, 4))
        vbs = np.zeros((nc, 4))
        Cf = np.zeros((4, 4))
        D = np.zeros((4, 4))
        zp = np.zeros(m + 7)
        zp[m + 6] = 1.0
        tmp = np.zeros(m)
        ih2 = 1.0 / (h * h)
        row = 0
        nsw = 0
        ia = idx
        x_a = tab[0, ia]
        v_a = omq * tab[1, ia]
        g_a = tab[2, ia]
        ib = ia + 1
        if ib == N:
            ib = 0
        # contact values at the start (ẍ_c at τ = 0 of the first step's Hermite cubic)
        u[0] = x_a
        u[1] = v_a
        u[2] = g_a
        u[3] = 1.0
        xdd = 2.0 * (3.0 * (tab[0, ib] - x_a) - h * (2.0 * v_a + omq * tab[1, ib])) * ih2
        _load_mode(PE, MR, mode, PEm, MRm)
        _contacts2(zl, u, xdd, 0, cal, CVl, MRm, va)
        c_t, c_th, c_om, c_lift, c_vel, c_acc, c_kin, c_fc, c_fs, c_sr, c_ss, c_tq, c_lost, c_seat = (
            cols[0], cols[1], cols[2], cols[3], cols[4], cols[5], cols[6], cols[7], cols[8], cols[9], cols[10],
            cols[11], cols[12], cols[13])
        if tor_on:
            P00, P01, P10, P11 = tor[0], tor[1], tor[2], tor[3]
            G00, G01, G10, G11 = tor[4], tor[5], tor[6], tor[7]
            kt, ct = tor[8], tor[9]
        else:
            P00 = P01 = P10 = P11 = G00 = G01 = G10 = G11 = kt = ct = 0.0
        y0 = ty[0]
        y1 = ty[1]
        for j in range(K):
            ib = ia + 1
            if ib == N:
                ib = 0
            x_b = tab[0, ib]
            xp_b = tab[1, ib]
            v_b = omq * xp_b
            g_b = tab[2, ib]
            # ---- fast path: one full step in the current mode
            if ORDERED:
                for r in range(m):
                    # Φz summed from its first term (not 0.0 + ...: the z → z recurrence is the loop's
                    # critical path, and an addition of 0.0 is not folded under strict IEEE)
                    s = PEm[r, 0] * zl[0]
                    for k in range(1, m):
                        s += PEm[r, k] * zl[k]
                    zb[r] = s + (PEm[r, m] * x_a + PEm[r, m + 1] * x_b + PEm[r, m + 2] * v_a
                                 + PEm[r, m + 3] * v_b + PEm[r, m + 4] * g_a + PEm[r, m + 5] * g_b
                                 + PEm[r, m + 6])
            else:
                for r in range(m):
                    zp[r] = zl[r]
                zp[m] = x_a
                zp[m + 1] = x_b
                zp[m + 2] = v_a
                zp[m + 3] = v_b
                zp[m + 4] = g_a
                zp[m + 5] = g_b
                _matvec(PEm, zp, zb)
            u[0] = x_b
            u[1] = v_b
            u[2] = g_b
            u[3] = 1.0
            xdd = (6.0 * (x_a - x_b) + h * (2.0 * v_a + 4.0 * v_b)) * ih2   # ẍ_c(τ=1) of the Hermite cubic
            _contacts2(zb, u, xdd, 0, cal, CVl, MRm, vb)
            if _surely_same(va, vb, h, mode):
                for r in range(m):
                    zl[r] = zb[r]
                for i in range(nc):
                    for c in range(4):
                        va[i, c] = vb[i, c]
            else:
                # ---- slow path: locate the switches inside the step
                for r in range(m):
                    zs[r] = zl[r]
                    zbs[r] = zb[r]
                for i in range(nc):
                    for c in range(4):
                        vas[i, c] = va[i, c]
                        vbs[i, c] = vb[i, c]
                _input_poly(x_a, x_b, v_a, v_b, g_a, g_b, h, Cf)
                mode, sw = _slow_step(zs, zbs, tmp, mode, vas, vbs, Cf, D, us, h, Phi, H, ca, CV, MR, lmax)
                nsw += sw
                if sw:
                    _load_mode(PE, MR, mode, PEm, MRm)
                for r in range(m):
                    zl[r] = zs[r]
                for i in range(nc):
                    for c in range(4):
                        va[i, c] = vas[i, c]
                u[0] = x_b
                u[1] = v_b
                u[2] = g_b
                u[3] = 1.0
            cnt += 1
            if cnt == n_sub:
                cnt = 0
                s = 0.0
                for r in range(m):
                    s += zl[r]
                if not math.isfinite(s):
                    ty[0] = y0
                    ty[1] = y1
                    if M:
                        for r in range(m):
                            z[r] = zl[r]
                    return mode, -1 - row, nsw, landed, t_last, t_last_ok
                theta = (k0 + j + 1) * dth
                out[row, c_t] = t_prev + (theta - th_prev) * slope
                out[row, c_th] = theta
                out[row, c_om] = om
                kin = tab[3, ib]
                out[row, c_kin] = kin
                r0 = 0.0
                r1 = 0.0
                r2 = 0.0
                r3 = 0.0
                ra = 0.0
                for k in range(m):
                    zk = zl[k]
                    r0 += outl[0, k] * zk
                    r1 += outl[1, k] * zk
                    r2 += outl[2, k] * zk
                    r3 += outl[3, k] * zk
                    ra += MRm[0, nc, k] * zk
                for c in range(4):
                    uc = u[c]
                    r0 += outl[0, m + c] * uc
                    r1 += outl[1, m + c] * uc
                    r2 += outl[2, m + c] * uc
                    r3 += outl[3, m + c] * uc
                    ra += MRm[0, nc, m + c] * uc
                out[row, c_lift] = r0
                out[row, c_vel] = r1
                out[row, c_sr] = r2
                out[row, c_ss] = r3
                out[row, c_acc] = ra
                cam_on = (mode >> CONTACT_CAM & 1) != 0
                seated = (mode >> CONTACT_SEAT & 1) != 0
                fc = va[CONTACT_CAM, 2] * cscale if cam_on else 0.0
                out[row, c_fc] = fc
                out[row, c_fs] = va[CONTACT_SEAT, 2] if seated else 0.0
                tl = fc * xp_b
                if tor_on:
                    if not t_last_ok:
                        t_last = tl
                        t_last_ok = True
                    a0 = P00 * y0 + P01 * y1 + G00 * t_last + G01 * tl
                    a1 = P10 * y0 + P11 * y1 + G10 * t_last + G11 * tl
                    y0 = a0
                    y1 = a1
                    out[row, c_tq] = -(kt * y0 + ct * y1)
                    t_last = tl
                else:
                    out[row, c_tq] = tl
                # float flag (float_flags): cam contact open on the lobe, valve in the air, not yet landed
                if xp_b > 0.0:
                    landed = False
                if seated and kin > 0.0 and xp_b < 0.0:
                    landed = True
                out[row, c_lost] = 1.0 if (not cam_on and kin > 0.0 and not seated and not landed) else 0.0
                out[row, c_seat] = 1.0 if seated else 0.0
                row += 1
            x_a = x_b
            v_a = v_b
            g_a = g_b
            ia = ib
        ty[0] = y0
        ty[1] = y1
        if M:
            for r in range(m):
                z[r] = zl[r]
        s = 0.0
        for r in range(m):
            s += z[r]
        if not math.isfinite(s):
            return mode, -1 - row, nsw, landed, t_last, t_last_ok
        return mode, row, nsw, landed, t_last, t_last_ok

    kernel.__name__ = kernel.__qualname__ = name
    return njit(cache=True, error_model="numpy")(kernel)


#: every model (2dof, ohc, pushrod, a 1dof with the coil-bind stop): dimensions from the arrays
_run_block_any = _kernel(0, 0, True, False, "_run_block_any")
#: the 1dof model (2 states, cam and seat contacts, no torsion): the same kernel with those constants
_run_block_2 = _kernel(2, 2, False, True, "_run_block_2")


@njit(cache=True, error_model="numpy")
def run_block(z, ty, Phi, H, E0, PE, MR, CV, ca, outf, tor, tab, cols, out,
              mode, idx, N, K, n_sub, cnt, k0, lmax, h, omq, om, dth, t_prev, th_prev, slope, cscale,
              has_tor, landed, t_last, t_last_ok, special=True):
    """Integrate K steps from node k0 and write whole sample rows (the Stepper's kernel).

    ``PE`` (modes, m, m + 7) = [Φ(h) | E0] per mode (the generic fast path's one matrix-vector product).
    ``tab`` (4, N): cam lift x [m], x' [m/rad], gas force [N], kinematic valve lift [m] per node, node k0
    at column ``idx``, wrapping at N (periodic table; a non-periodic slice uses idx 0, N = K + 1). The
    cam speed of the physics is ``omq`` (ẋ_c = omq·x'), step h = dth/omq; ``om`` is written to the speed
    column. State z (and the torsion state ty, when ``has_tor``) are updated in place; rows of ``out``
    are written at every n_sub-th node (phase ``cnt``), all 14 channels (column order ``cols``):
    time = t_prev + (θ − th_prev)·slope, θ = node·dth, lift, velocity, acceleration, kinematic lift,
    contact force (× cscale, cam side), seat force, spring forces, drive torque (F·x' or the torsion
    cascade), float flag (see :func:`float_flags`), seated.
    Fast path: one full step in the current mode, accepted when the Hermite bound proves the mode holds.
    One kernel source (:func:`_kernel`): a state of dimension 2 with two contacts and no torsion (1dof)
    runs in its instance with those dimensions as constants (:data:`_run_block_2`) unless ``special``
    is False; every other model in the instance that reads them from the arrays.
    Returns (mode, rows written or −1 − row on a non-finite state, switches, landed, t_last, t_last_ok).
    """
    if special and z.shape[0] == 2 and CV.shape[1] == 2 and not has_tor:
        return _run_block_2(z, ty, Phi, H, E0, PE, MR, CV, ca, outf, tor, tab, cols, out,
                            mode, idx, N, K, n_sub, cnt, k0, lmax, h, omq, om, dth, t_prev, th_prev, slope,
                            cscale, has_tor, landed, t_last, t_last_ok)
    return _run_block_any(z, ty, Phi, H, E0, PE, MR, CV, ca, outf, tor, tab, cols, out,
                          mode, idx, N, K, n_sub, cnt, k0, lmax, h, omq, om, dth, t_prev, th_prev, slope,
                          cscale, has_tor, landed, t_last, t_last_ok)


@njit(cache=True, error_model="numpy")
def run_pieces(z, ty, Phis, Hs, E0s, PEs, hs, omqs, tors, slots, MR, CV, ca, outf, tab, cols, out, row,
               mode, N, n_sub, lmax, dth, cscale, has_tor, landed, t_last, t_last_ok, special,
               ths, oms, ts, p0, p1, node, th_prev, t_prev, periodic):
    """Pieces ``p0 … p1−1`` of consecutive :meth:`Stepper.advance` calls (targets: cam angle ``ths`` [rad],
    speed ``oms`` [rad/s], stamp ``ts`` [s]) in one call: for each, exactly the :func:`run_block` call that
    ``Stepper.advance`` made before, with the tables of its quantised speed from slot ``slots[p]`` of the
    Stepper's table pool (``Phis``, ``Hs``, ``E0s``, ``PEs``, step ``hs`` [s], speed ``omqs`` [rad/s], torsion
    coefficients ``tors``); a target that crosses no node only moves θ_prev, t_prev on. The rows are written
    from ``row`` on in ``out``. Periodic cam table (idx = node mod N) or, ``periodic`` False, the slice of the
    one target (idx 0). Saves the Python and dispatch cost of one call a piece (~8 µs here).
    Returns (mode, row, switches, landed, t_last, t_last_ok, node, th_prev, t_prev, failed piece or −1,
    last piece run or −1)."""
    nsw = 0
    last = -1
    for p in range(p0, p1):
        th1 = ths[p]
        t1 = ts[p]
        k1 = int(math.floor(th1 / dth + 1e-9))
        if th1 <= th_prev or k1 <= node:
            if th1 > th_prev:
                th_prev = th1
                t_prev = t1
            continue
        n_out = k1 // n_sub - node // n_sub
        seg = out[row:row + n_out]
        ia = 0
        if periodic:
            ia = node % N
        cnt = node % n_sub
        K = k1 - node
        om = oms[p]
        slope = (t1 - t_prev) / (th1 - th_prev)
        tl_in = t_last
        if not t_last_ok:
            tl_in = 0.0
        k = slots[p]
        Phi = Phis[k]
        H = Hs[k]
        E0 = E0s[k]
        PE = PEs[k]
        tor = tors[k]
        h = hs[k]
        omq = omqs[k]
        mode, rows, s, landed, tl, tl_ok = run_block(
            z, ty, Phi, H, E0, PE, MR, CV, ca, outf, tor, tab, cols, seg, mode,
            ia, N, K, n_sub, cnt, node, lmax, h, omq, om, dth,
            t_prev, th_prev, slope, cscale, has_tor, landed, tl_in, t_last_ok, special)
        if rows < 0 or rows != n_out:
            return mode, row, nsw, landed, t_last, t_last_ok, node, th_prev, t_prev, p, last
        nsw += s
        t_last = tl
        t_last_ok = tl_ok
        row += n_out
        node = k1
        th_prev = th1
        t_prev = t1
        last = p
    return mode, row, nsw, landed, t_last, t_last_ok, node, th_prev, t_prev, -1, last
