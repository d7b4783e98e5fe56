"""Independent reference solution of the same model equations with ``scipy.integrate.solve_ivp``.

Used by the tests (tight tolerances) and the benchmark (Radau / LSODA at matched accuracy). It shares
only the model assembly (:class:`~.models.LinearModel`: M, C, K, contacts) with the Stepper; the cam
input is evaluated from the ValveEvent at every right-hand-side call (no Hermite interpolation), the
time integration is scipy's, and the contact switches are solve_ivp terminal events on
min(δ_i, F_i) (direction −1 for an active contact, +1 for an open one), restarted in the new mode.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import SimulationError


def reference_solution(vt, lm, omega: float, z0: np.ndarray, mode0: int, theta0: float, theta_out: np.ndarray,
                       method: str = "DOP853", rtol: float = 1e-10, atol: float = 1e-13,
                       max_events: int = 100000, max_step: float | None = None):
    """Valve lift, velocity and contact mode at cam angles ``theta_out`` (> theta0) at constant ω [rad/s].

    ``max_step`` [s] bounds the solver step (default: a quarter period of the fastest mode) so that
    a brief contact excursion between two solver steps cannot go unseen by the event detection.
    Returns (lift [m], velocity [m/s], modes (int), z at the end, number of switches).
    """
    ev = vt.event
    n = lm.n
    AB = [lm.mode_system(m) for m in range(lm.n_modes)]
    if max_step is None:
        wmax = max(np.abs(np.linalg.eigvals(A)).max() for A, _ in AB)
        max_step = 0.25 * 2 * math.pi / wmax
    gas = vt.gas

    def u_of(t):
        th = theta0 + omega * t
        k = ev.cam(th)
        g = gas.force(th, ev.open_angle) if gas is not None else 0.0
        return np.array([float(k.lift), omega * float(k.velocity), float(g), 1.0])

    t_out = (np.asarray(theta_out, dtype=float) - theta0) / omega
    t_end = float(t_out[-1])
    lift = np.empty(t_out.size)
    vel = np.empty(t_out.size)
    modes = np.empty(t_out.size, dtype=int)
    z = np.asarray(z0, dtype=float).copy()
    mode = int(mode0)
    t = 0.0
    nsw = 0
    iv = lm.valve_dof
    while True:
        A, B = AB[mode]

        def rhs(tt, zz, A=A, B=B):
            return A @ zz + B @ u_of(tt)

        def g0(tt, zz, i):
            u = u_of(tt)
            d = lm.ca[i] @ zz[:n] + lm.calpha[i] * u[0] + lm.cbeta[i]
            dd = lm.ca[i] @ zz[n:] + lm.calpha[i] * u[1]
            return min(d, lm.ck[i] * d + lm.cc[i] * dd)

        events = []
        for i in range(len(lm.ck)):
            sign = -1.0 if (mode >> i & 1) else 1.0
            # restart bias: the event function starts on its untriggered side, so that an excursion
            # to the other side and back within the first solver step is still seen as a crossing
            gs = abs(g0(t, z, i))
            eps = max(1e-12, 10.0 * gs) if gs < 1e-9 else 1e-12

            def g(tt, zz, i=i, sign=sign, eps=eps):
                return g0(tt, zz, i) - sign * eps
            g.terminal = True       # type: ignore[attr-defined]  # solve_ivp's event attributes
            g.direction = sign      # type: ignore[attr-defined]
            events.append(g)
        sel = (t_out > t) & (t_out <= t_end)
        sol = solve_ivp(rhs, (t, t_end), z, method=method, rtol=rtol, atol=atol, events=events,
                        dense_output=True, max_step=max_step)
        if sol.status < 0:
            raise SimulationError(f"solve_ivp failed: {sol.message}")
        t_stop = sol.t[-1]
        m_out = sel & (t_out <= t_stop)
        if m_out.any():
            zz = sol.sol(t_out[m_out])
            lift[m_out] = zz[iv]
            vel[m_out] = zz[n + iv]
            modes[m_out] = mode
        z = sol.y[:, -1].copy()
        if sol.status == 0 or t_stop >= t_end:
            break
        # which contact switched
        hit = [i for i, te in enumerate(sol.t_events) if len(te)]
        for i in hit:
            mode ^= 1 << i
        nsw += 1
        t = t_stop
        if nsw > max_events:
            raise SimulationError("reference_solution: too many contact switches (chatter)")
    return lift, vel, modes, z, nsw
