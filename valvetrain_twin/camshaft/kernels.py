"""numba kernels of the coupled camshaft (:mod:`.coupled`): the twisted cam input of every lobe and the
chain's predictor / corrector steps. Same arithmetic as the numpy forms they replace (the tests compare
the coupled result with a monolithic solve_ivp and with the single-lobe Stepper)."""

from __future__ import annotations

import math

import numpy as np

from ..dynamics.cachedir import ensure_cache_dir

ensure_cache_dir()

from numba import njit  # noqa: E402

from ..dynamics.integrator import run_block  # noqa: E402


@njit(cache=True, error_model="numpy")
def twisted_table(tabs, vidx, offsets, ratio, lash, k0, dtheta, ngrid, phi, phid, omega, out):
    """out[j] = [x(θ), x'(θ)·(1 − φ̇/ω), gas(θ_l), kinematic lift] at the nodes k0 + i, θ_l = node·dθ − δ_j,
    θ = θ_l − φ_j (cubic Hermite in angle of the node table ``tabs[v] = [x, x', x'', gas]``, gas linear)."""
    L = out.shape[0]
    n = out.shape[2]
    for j in range(L):
        v = vidx[j]
        for i in range(n):
            thl = (k0 + i) * dtheta - offsets[j]
            for w in range(2):
                th = thl - phi[j, i] if w == 0 else thl
                s = th / dtheta
                fi = math.floor(s)
                f = s - fi
                a = int(fi) % ngrid
                b = a + 1
                if b == ngrid:
                    b = 0
                if w == 0:
                    g = 1.0 - f
                    g2 = g * g
                    f2 = f * f
                    h00 = (1.0 + 2.0 * f) * g2
                    h10 = f * g2 * dtheta
                    h01 = f2 * (3.0 - 2.0 * f)
                    h11 = f2 * (f - 1.0) * dtheta
                    x = h00 * tabs[v, 0, a] + h10 * tabs[v, 1, a] + h01 * tabs[v, 0, b] + h11 * tabs[v, 1, b]
                    xp = h00 * tabs[v, 1, a] + h10 * tabs[v, 2, a] + h01 * tabs[v, 1, b] + h11 * tabs[v, 2, b]
                    out[j, 0, i] = x
                    out[j, 1, i] = xp * (1.0 - phid[j, i] / omega)
                    kin = ratio[j] * x - lash[j]
                    out[j, 3, i] = kin if kin > 0.0 else 0.0
                else:
                    out[j, 2, i] = (1.0 - f) * tabs[v, 3, a] + f * tabs[v, 3, b]


@njit(cache=True, error_model="numpy")
def _step(Phi, G0, G1, y, Ta, Tb, e, out):
    """One exact first-order-hold step of the chain under the lobe torques Ta → Tb plus the constant
    torque e = J·θ̈_d (drive acceleration)."""
    m = y.shape[0]
    L = Ta.shape[0]
    for r in range(m):
        s = 0.0
        for c in range(m):
            s += Phi[r, c] * y[c]
        for c in range(L):
            s += G0[r, c] * (Ta[c] + e[c]) + G1[r, c] * (Tb[c] + e[c])
        out[r] = s


@njit(cache=True, error_model="numpy")
def predict(Phi, G0, G1, y0, T, Tprev, e, m, ns, h, Y, phi, phid):
    """Predictor: chain states Y[0..m] under T_n + i(T_n − T_{n−1}); twist φ and rate φ̇ at the ns·m + 1
    integrator nodes (cubic Hermite of the states between samples)."""
    L = T.shape[0]
    Ta = T.copy()
    Tb = T.copy()
    for r in range(y0.shape[0]):
        Y[0, r] = y0[r]
    for i in range(m):
        for c in range(L):
            Tb[c] = T[c] + (i + 1) * (T[c] - Tprev[c])
        _step(Phi, G0, G1, Y[i], Ta, Tb, e, Y[i + 1])
        for c in range(L):
            Ta[c] = Tb[c]
    for q in range(m * ns + 1):
        seg = q // ns
        if seg >= m:
            seg = m - 1
        tau = (q - seg * ns) / ns
        t2 = tau * tau
        h00 = (1 + 2 * tau) * (1 - tau) ** 2
        h10 = tau * (1 - tau) ** 2 * h
        h01 = t2 * (3 - 2 * tau)
        h11 = t2 * (tau - 1) * h
        d00 = 6 * (t2 - tau) / h
        d10 = 1 - 4 * tau + 3 * t2
        d11 = 3 * t2 - 2 * tau
        for j in range(L):
            pa, va, pb, vb = Y[seg, j], Y[seg, L + j], Y[seg + 1, j], Y[seg + 1, L + j]
            phi[j, q] = h00 * pa + h10 * va + h01 * pb + h11 * vb
            phid[j, q] = d00 * pa + d10 * va - d00 * pb + d11 * vb


@njit(cache=True, error_model="numpy")
def correct(Phi, G0, G1, y0, T, Ts, e, kd, cd, jd, Yc, dq):
    """Corrector: chain from y0 under the lobes' sample torques Ts (L, m) (first-order hold from T);
    Yc[i] the states, dq[i] the drive torque Σ k_d φ_j + c_d φ̇_j over the sections at the drive."""
    L = T.shape[0]
    m = Ts.shape[1]
    Ta = T.copy()
    Tb = T.copy()
    y = y0.copy()
    for i in range(m):
        for c in range(L):
            Tb[c] = Ts[c, i]
        _step(Phi, G0, G1, y, Ta, Tb, e, Yc[i])
        for r in range(y.shape[0]):
            y[r] = Yc[i, r]
        s = 0.0
        for q in range(jd.shape[0]):
            s += kd[q] * y[jd[q]] + cd[q] * y[L + jd[q]]
        dq[i] = s
        for c in range(L):
            Ta[c] = Tb[c]


@njit(cache=True, error_model="numpy")
def run_coupled(Z, TY, PHI, HH, E0S, PES, MRS, CVS, CAS, OUTFS, tor, modes, landed, cscale, switches, lmax,
                tabs, vidx, offs, ratio, lash, dth, ngrid, Phi, G0, G1, y, T, Tprev, e, kd, cd, jd, chain, feedback,
                kstart, nsamp, cs, ns, om, t0, cols, c_fc, c_tq, c_th, lobes_out, tw_out, twd_out, dq_out, th_out):
    """The coupled loop of :meth:`.coupled.Camshaft.advance` in one kernel (the same steps: predictor,
    twisted cam table, each lobe's :func:`~valvetrain_twin.dynamics.integrator.run_block`, corrector) for
    ``nsamp`` output samples from integrator node ``kstart``. Lobe states, modes, landed flags, the chain
    state y and the torques T, Tprev are updated in place. Returns 0, or 1 + lobe index of a lobe whose
    state went non-finite."""
    L = T.shape[0]
    nmax = cs * ns + 1
    phi = np.zeros((L, nmax))
    phid = np.zeros((L, nmax))
    Yp = np.empty((cs + 1, 2 * L))
    tab = np.empty((L, 4, nmax))
    Ts = np.empty((L, cs))
    Yc = np.empty((cs, 2 * L))
    dq = np.empty(cs)
    h = dth / om
    hs = ns * h
    done = 0
    k0 = kstart
    while done < nsamp:
        m = cs if nsamp - done >= cs else nsamp - done
        nn = m * ns + 1
        if chain and feedback:
            predict(Phi, G0, G1, y, T, Tprev, e, m, ns, hs, Yp, phi, phid)
        else:
            for j in range(L):
                for q in range(nn):
                    phi[j, q] = 0.0
                    phid[j, q] = 0.0
        twisted_table(tabs, vidx, offs, ratio, lash, k0, dth, ngrid, phi[:, :nn], phid[:, :nn], om, tab[:, :, :nn])
        tp = t0 + (k0 - kstart) * h
        for j in range(L):
            md, rows, nsw, ld, tl, tlok = run_block(
                Z[j], TY[j], PHI[j], HH[j], E0S[j], PES[j], MRS[j], CVS[j], CAS[j], OUTFS[j], tor, tab[j, :, :nn],
                cols, lobes_out[j, done:done + m], modes[j], 0, nn, m * ns, ns, 0, k0, lmax, h, om, om, dth,
                tp, k0 * dth, 1.0 / om, cscale[j], False, landed[j] != 0, 0.0, False, True)
            if rows != m:
                return 1 + j
            modes[j] = md
            landed[j] = 1 if ld else 0
            switches[j] += nsw
            for i in range(m):
                q = ns * (i + 1)
                Ts[j, i] = lobes_out[j, done + i, c_fc] * (tab[j, 1, q] / (1.0 - phid[j, q] / om))
        if chain:
            correct(Phi, G0, G1, y, T, Ts[:, :m], e, kd, cd, jd, Yc[:m], dq[:m])
            for r in range(2 * L):
                y[r] = Yc[m - 1, r]
        else:
            for i in range(m):
                s = 0.0
                for j in range(L):
                    s += Ts[j, i]
                dq[i] = s
        for j in range(L):
            Tprev[j] = T[j] if m == 1 else Ts[j, m - 2]
            T[j] = Ts[j, m - 1]
        for i in range(m):
            th_out[done + i] = (k0 + ns * (i + 1)) * dth
            dq_out[done + i] = dq[i]
            for j in range(L):
                lobes_out[j, done + i, c_tq] = Ts[j, i]
                lobes_out[j, done + i, c_th] -= offs[j]
                tw_out[j, done + i] = Yc[i, j] if chain else 0.0
                twd_out[j, done + i] = Yc[i, L + j] if chain else 0.0
        done += m
        k0 += m * ns
    return 0



@njit(cache=True, error_model="numpy")
def run_coupled_many(Z, TY, PHIL, HHL, E0L, PEL, MRS, CVS, CAS, OUTFS, tor, modes, landed, cscale, switches, lmax,
                     tabs, vidx, offs, ratio, lash, dth, ngrid, PhiL, G0L, G1L, slots, y, T, Tprev, E, kd, cd, jd,
                     chain, feedback, kstart, NS, OM, cs, ns, t0, cols, c_fc, c_tq, c_th, lobes_out, tw_out,
                     twd_out, dq_out, th_out):
    """Consecutive :func:`run_coupled` calls in one kernel (a crank message's pieces): piece p runs ``NS[p]``
    output samples at speed ``OM[p]`` with its speed bin's tables (``PHIL[slots[p]]`` …, the chain's step
    ``PhiL[slots[p]]`` …: the pool of :meth:`.coupled.Camshaft._pool_slot`) under the drive's inertia
    torque ``E[p]``, from where piece p − 1 ended (integrator node; time ``+ nodes · dθ/ω``: the arithmetic
    of :meth:`.coupled.Camshaft._run_fast` between two calls), its samples after those of p − 1. The same
    arithmetic as one :func:`run_coupled` call a piece (the coupling intervals restart at every piece, as at
    every call), so the samples are the same to the bit (tests). Returns 0, or 1 + lobe index of a lobe
    whose state went non-finite."""
    done = 0
    k = kstart
    t = t0
    for p in range(NS.shape[0]):
        m = NS[p]
        if m <= 0:
            continue
        s = slots[p]
        om = OM[p]
        err = run_coupled(Z, TY, PHIL[s], HHL[s], E0L[s], PEL[s], MRS, CVS, CAS, OUTFS, tor, modes, landed, cscale,
                          switches, lmax, tabs, vidx, offs, ratio, lash, dth, ngrid, PhiL[s], G0L[s], G1L[s], y, T,
                          Tprev, E[p], kd, cd, jd, chain, feedback, k, m, cs, ns, om, t, cols, c_fc, c_tq, c_th,
                          lobes_out[:, done:done + m], tw_out[:, done:done + m], twd_out[:, done:done + m],
                          dq_out[done:done + m], th_out[done:done + m])
        if err:
            return err
        t = t + (m * ns) * dth / om
        k += m * ns
        done += m
    return 0
