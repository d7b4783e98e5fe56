"""Monolithic reference of the coupled camshaft for the tests: every lobe's model and the torsional chain
in one state vector, integrated by ``scipy.integrate.solve_ivp`` at tight tolerance.

It shares with :class:`~.coupled.Camshaft` only the model assembly (:class:`~valvetrain_twin.dynamics.models.
LinearModel`: M, C, K, contact functionals) and the chain matrices; the cam is evaluated from the
ValveEvent at every right-hand-side call at the twisted angle θ_j = ω t − δ_j − φ_j (no tables, no
Hermite input, no staggering), the contacts are the piecewise forces k·δ + c·δ̇ while δ > 0 and the force
compresses (decided from the state at each call), the lobe torque F_c·x'(θ_j) loads the chain::

    M_j q̈_j + C_j q̇_j + K_j q_j = F_j u_j − Σ_i F_ij a_ij,   u_j = [x(θ_j), x'(θ_j)(ω − φ̇_j), F_gas, 1]
    J φ̈ + C_t φ̇ + K_t φ = T,                                   T_j = s_j F_0j x'(θ_j)
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import SimulationError

#: node spacing of the reference's cam table [rad] (0.005 cam deg)
REF_CAM_STEP = np.radians(0.005)


class _FineCam:
    """x(θ) [m], x'(θ) [m/rad] of a ValveEvent from the quintic Hermite interpolant of its exact lift,
    velocity and acceleration on a 0.005° grid (checked against the event to < 1e-10 m in the tests): the
    event's own evaluation costs ~0.3 ms a call, which made the reference take minutes. Independent of
    the Stepper's cubic Hermite input at its node spacing."""

    def __init__(self, event):
        n = int(round(2 * np.pi / REF_CAM_STEP))
        self.h = 2 * np.pi / n
        self.n = n
        k = event.cam(np.arange(n + 1) * self.h)
        self.x = np.asarray(k.lift, float).tolist()
        self.v = np.asarray(k.velocity, float).tolist()
        self.a = np.asarray(k.acceleration, float).tolist()

    def __call__(self, th: float) -> tuple[float, float]:
        h = self.h
        s = (th % (2 * np.pi)) / h
        i = min(int(s), self.n - 1)
        t = s - i
        x0, x1 = self.x[i], self.x[i + 1]
        v0, v1 = self.v[i] * h, self.v[i + 1] * h
        a0, a1 = self.a[i] * h * h, self.a[i + 1] * h * h
        t2 = t * t
        t3 = t2 * t
        t4 = t3 * t
        t5 = t4 * t
        h0 = 1 - 10 * t3 + 15 * t4 - 6 * t5
        h1 = t - 6 * t3 + 8 * t4 - 3 * t5
        h2 = 0.5 * (t2 - 3 * t3 + 3 * t4 - t5)
        h3 = 0.5 * (t3 - 2 * t4 + t5)
        h4 = -4 * t3 + 7 * t4 - 3 * t5
        h5 = 10 * t3 - 15 * t4 + 6 * t5
        d0 = -30 * t2 + 60 * t3 - 30 * t4
        d1 = 1 - 18 * t2 + 32 * t3 - 15 * t4
        d2 = 0.5 * (2 * t - 9 * t2 + 12 * t3 - 5 * t4)
        d3 = 0.5 * (3 * t2 - 8 * t3 + 5 * t4)
        d4 = -12 * t2 + 28 * t3 - 15 * t4
        x = h0 * x0 + h1 * v0 + h2 * a0 + h3 * a1 + h4 * v1 + h5 * x1
        xp = (d0 * x0 + d1 * v0 + d2 * a0 + d3 * a1 + d4 * v1 - d0 * x1) / h
        return x, xp


def coupled_reference(cam, omega: float, z0: list, y0: np.ndarray, theta0: float, theta_out: np.ndarray,
                      rtol: float = 1e-10, atol: float = 1e-13, max_step: float | None = None,
                      feedback: bool = True):
    """Valve lift (L, n) and twist (L, n) of ``cam`` (a :class:`~.coupled.Camshaft`) at drive angles
    ``theta_out`` from lobe states ``z0`` and chain state ``y0`` at drive angle ``theta0``, speed ω [rad/s]."""
    lobes = cam.lobes
    L = len(lobes)
    lms = [st.model for st in cam.steppers]
    sizes = [2 * lm.n for lm in lms]
    offs = np.cumsum([0] + sizes)
    nz = offs[-1]
    ch = cam.chain
    Minv = [np.linalg.inv(lm.M) for lm in lms]
    gases = [lb.vt.gas for lb in lobes]
    cams: dict = {}
    for lb in lobes:
        if id(lb.vt.event) not in cams:
            cams[id(lb.vt.event)] = _FineCam(lb.vt.event)
    fcam = [cams[id(lb.vt.event)] for lb in lobes]

    def rhs(t, s):
        th_d = theta0 + omega * t
        phi = s[nz:nz + L] if feedback else np.zeros(L)
        phid = s[nz + L:] if feedback else np.zeros(L)
        out = np.empty_like(s)
        T = np.zeros(L)
        for j, lm in enumerate(lms):
            n = lm.n
            z = s[offs[j]:offs[j + 1]]
            q, qd = z[:n], z[n:]
            thl = th_d - lobes[j].offset
            x, xp = fcam[j](thl - phi[j])
            g = float(gases[j].force(thl, lobes[j].vt.event.open_angle)) if gases[j] is not None else 0.0
            u = np.array([x, xp * (omega - phid[j]), g, 1.0])
            f = lm.F @ u - lm.K @ q - lm.C @ qd
            for i in range(len(lm.ck)):
                d = lm.ca[i] @ q + lm.calpha[i] * u[0] + lm.cbeta[i]
                dd = lm.ca[i] @ qd + lm.calpha[i] * u[1]
                F = lm.ck[i] * d + lm.cc[i] * dd
                if d > 0 and F > 0:
                    f -= F * lm.ca[i]
                    if i == 0:
                        T[j] = lm.contact_scale * F * xp
            out[offs[j]:offs[j] + n] = qd
            out[offs[j] + n:offs[j + 1]] = Minv[j] @ f
        if ch is not None:
            y = s[nz:]
            out[nz:nz + L] = y[L:]
            out[nz + L:] = ch.acceleration(y, T)
        return out

    s0 = np.concatenate(list(z0) + ([np.asarray(y0, float)] if ch is not None else []))
    t_out = (np.asarray(theta_out, float) - theta0) / omega
    if max_step is None:
        max_step = np.inf
    sol = solve_ivp(rhs, (0.0, float(t_out[-1])), s0, method="DOP853", rtol=rtol, atol=atol, t_eval=t_out,
                    max_step=max_step)
    if sol.status != 0:
        raise SimulationError(f"coupled_reference: solve_ivp failed: {sol.message}")
    lift = np.empty((L, t_out.size))
    for j, lm in enumerate(lms):
        n = lm.n
        Z = sol.y[offs[j]:offs[j + 1]]
        lift[j] = lm.out[0, :2 * n] @ Z     # valve lift row (no input terms in any model's lift row)
    twist = sol.y[nz:nz + L] if ch is not None else np.zeros((L, t_out.size))
    return lift, twist, sol
