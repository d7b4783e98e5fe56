"""Torsional chain of a camshaft: the shaft sections between the drive and the lobes as a lumped chain.

Coordinates: the twist φ_j [rad] of lobe node j behind the drive, ψ_j = θ_d − φ_j (ψ_j the absolute
angle of the node, θ_d the prescribed drive angle = crank angle / 2). The drive is a prescribed point of
the chain (φ = 0 there); it may sit at one end of the shaft or between lobes. With the sections
between neighbouring points (stiffness k_s = G·J_p/L_s [N·m/rad], J_p = π(d⁴ − d_i⁴)/32 [m⁴]) and
the lumped node inertias J_j [kg·m²], the equations of motion are (Rao, *Mechanical Vibrations*,
5th ed., §6.3: torsional systems, lumped-parameter chain)::

    J φ̈ + C φ̇ + K φ = T(t) + J·1·θ̈_d            [N·m]

with T_j ≥ 0 the load torque of lobe j (resisting the rotation: it twists the shaft behind the drive),
K the tridiagonal stiffness of the chain with the drive point grounded (K_jj = Σ k of the sections at
j, K_jb = −k_s of the section between j and b) and C = β·K the stiffness-proportional section damping
(β = 2ζ_1/ω_1: the first mode has the damping ratio ζ_1, mode i has ζ_i = β·ω_i/2). Derivation:
J_j ψ̈_j = Σ_b k_s(ψ_b − ψ_j) + c_s(ψ̇_b − ψ̇_j) − T_j, ψ = θ_d − φ. The drive delivers the torque
T_drive = Σ over the sections at the drive of k_s·φ_j + c_s·φ̇_j [N·m].

Time stepping: exact for a torque that is linear in time over the step (first-order hold), the
exponential integrator y(t+h) = Φ y(t) + Γ0 T(t) + Γ1 T(t+h), y = [φ, φ̇], from the block exponential
of the augmented matrix (Van Loan 1978, "Computing integrals involving the matrix exponential").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import ConfigError

#: step lengths whose (Φ, Γ0, Γ1) a chain keeps (live: one per speed bin the crank ripple visits)
STEP_CACHE = 256
#: the modal steps are used when they reproduce the block exponential's within this share of each matrix's
#: largest entry (at the first step; measured 1e-14–1e-13 for the shipped chains, test/test_camshaft_fastpath.py)
MODAL_RTOL = 1e-11


@dataclass
class TorsionChain:
    """Lumped torsional chain. ``k`` [N·m/rad] and ``c`` [N·m·s/rad] per section, ``ends`` the section's
    two points (node index 0..n-1 or -1 = the drive), ``J`` [kg·m²] per node."""

    J: np.ndarray
    k: np.ndarray
    c: np.ndarray
    ends: list

    def __post_init__(self):
        self.J = np.asarray(self.J, dtype=float)
        self.k = np.asarray(self.k, dtype=float)
        self.c = np.asarray(self.c, dtype=float)
        if np.any(~np.isfinite(self.J)) or np.any(self.J <= 0):
            raise ConfigError(f"camshaft: every node inertia must be > 0 kg·m² (got {self.J.tolist()})")
        if np.any(~np.isfinite(self.k)) or np.any(self.k <= 0):
            raise ConfigError(f"camshaft: every section stiffness must be > 0 N·m/rad (got {self.k.tolist()})")
        if np.any(~np.isfinite(self.c)) or np.any(self.c < 0):
            raise ConfigError(f"camshaft: section damping must be >= 0 N·m·s/rad (got {self.c.tolist()})")
        n = self.n
        self.K = self._assemble(self.k)
        self.C = self._assemble(self.c)
        self.drive_rows = [(i, j) for i, (a, b) in enumerate(self.ends) for j in (a, b) if -1 in (a, b) and j != -1]
        self._steps: dict = {}
        self._modal = None            # None: not decided yet; False: the block exponential; else (λ, V, V⁻¹, V⁻¹B)
        self.Jinv = 1.0 / self.J
        self.A = np.zeros((2 * n, 2 * n))
        self.A[:n, n:] = np.eye(n)
        self.A[n:, :n] = -self.K * self.Jinv[:, None]
        self.A[n:, n:] = -self.C * self.Jinv[:, None]
        self.B = np.zeros((2 * n, n))
        self.B[n:, :] = np.diag(self.Jinv)

    @property
    def n(self) -> int:
        return self.J.size

    def _assemble(self, vals: np.ndarray) -> np.ndarray:
        n = self.n
        M = np.zeros((n, n))
        for v, (a, b) in zip(vals, self.ends):
            for p in (a, b):
                if p >= 0:
                    M[p, p] += v
            if a >= 0 and b >= 0:
                M[a, b] -= v
                M[b, a] -= v
        return M

    # ------------------------------------------------------------------ modal
    def eigenfrequencies_hz(self) -> np.ndarray:
        """Undamped natural frequencies [Hz]: det(K − ω² J) = 0 (generalised symmetric eigenproblem)."""
        w2 = scipy.linalg.eigh(self.K, np.diag(self.J), eigvals_only=True)
        return np.sqrt(np.maximum(w2, 0.0)) / (2.0 * math.pi)

    def static_twist(self, T: np.ndarray) -> np.ndarray:
        """φ = K⁻¹ T [rad] under constant lobe torques T [N·m]."""
        return np.linalg.solve(self.K, np.asarray(T, dtype=float))

    def drive_torque(self, y: np.ndarray) -> float:
        """Torque the drive delivers to the shaft [N·m] in state y = [φ, φ̇]."""
        n = self.n
        return float(sum(self.k[i] * y[j] + self.c[i] * y[n + j] for i, j in self.drive_rows))

    # ------------------------------------------------------------------ stepping
    def step_matrices(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Φ, Γ0, Γ1) of the exact first-order-hold step of length h [s] (cached per h).

        From the chain's eigendecomposition (:meth:`_modal_steps`, done once: a step is then a few 2n × 2n
        products, ~0.05 ms at 12 lobes) when it reproduces the block exponential to :data:`MODAL_RTOL`
        at the first step asked for, else the block exponential itself (:meth:`_expm_steps`). Live, every
        speed bin of the crank needs its own step: the 4n × 4n expm took 0.2 ms on a free core and 5–27 ms
        with OpenBLAS's threads on a loaded 2-core machine (docs/benchmarks.md §7j)."""
        key = round(h * 1e15)
        hit = self._steps.pop(key, None)
        if hit is not None:
            self._steps[key] = hit               # to the end: the least recently used goes first
            return hit
        if self._modal is None:                  # first step: decide (and check) the way
            self._modal = self._modal_setup(h)
        out = self._modal_steps(h) if self._modal else self._expm_steps(h)
        while len(self._steps) >= STEP_CACHE:     # least recently used first (dicts keep insertion order)
            del self._steps[next(iter(self._steps))]
        self._steps[key] = out
        return out

    def _expm_steps(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Φ, Γ0, Γ1) from the block exponential of the augmented matrix (Van Loan 1978)."""
        n = self.n
        m = 2 * n
        M = np.zeros((m + 2 * n, m + 2 * n))
        M[:m, :m] = self.A * h
        M[:m, m:m + n] = self.B * h
        M[m:m + n, m + n:] = np.eye(n)
        E = scipy.linalg.expm(M)
        Phi = E[:m, :m]
        Ga = E[:m, m:m + n]          # response to a constant T over the step
        Gb = E[:m, m + n:]           # response to a ramp T·τ/h
        return np.ascontiguousarray(Phi), np.ascontiguousarray(Ga - Gb), np.ascontiguousarray(Gb)

    def _modal_setup(self, h: float):
        """A = V Λ V⁻¹ (complex eigendecomposition, any damping) as (λ, V, V⁻¹, V⁻¹B), kept when its steps
        at ``h`` agree with :meth:`_expm_steps` within :data:`MODAL_RTOL` of each matrix's largest entry;
        False otherwise (e.g. a critically damped mode: a defective A, ill-conditioned V)."""
        try:
            lam, V = np.linalg.eig(self.A)
            if not np.all(np.isfinite(lam)) or np.linalg.cond(V) > 1e10:
                return False
            Vi = np.linalg.inv(V)
        except np.linalg.LinAlgError:
            return False
        self._modal = (lam, V, Vi, Vi @ self.B)
        got, ref = self._modal_steps(h), self._expm_steps(h)
        ok = all(np.abs(a - b).max() <= MODAL_RTOL * np.abs(b).max() for a, b in zip(got, ref))
        return self._modal if ok else False

    def _modal_steps(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Φ, Γ0, Γ1) in the chain's modes: Φ = V e^{Λh} V⁻¹, Γ_a = V h φ1(Λh) V⁻¹B (constant torque over
        the step), Γ_b = V h φ2(Λh) V⁻¹B (the ramp T·τ/h), Γ0 = Γ_a − Γ_b, Γ1 = Γ_b; φ1(z) = (e^z − 1)/z,
        φ2(z) = (e^z − 1 − z)/z² (Hochbruck & Ostermann 2010, "Exponential integrators", §2), from expm1
        (relative error ~ε/|z| in φ2) and by their Taylor series where |z| < 0.01."""
        lam, V, Vi, VB = self._modal
        z = lam * h
        ez = np.exp(z)
        em1 = np.expm1(z)
        small = np.abs(z) < 0.01
        zs = np.where(small, 1.0, z)
        p1 = em1 / zs
        p2 = (em1 - z) / (zs * zs)
        if small.any():
            zz = z[small]
            s1 = np.zeros_like(zz)
            s2 = np.zeros_like(zz)
            term = np.ones_like(zz)          # z^k / k!
            for k in range(10):              # |z| < 0.01: 0.01^10 / 10! is far below the double's epsilon
                s1 += term / (k + 1)         # Σ z^k / (k+1)!
                s2 += term / ((k + 1) * (k + 2))   # Σ z^k / (k+2)!
                term = term * zz / (k + 1)
            p1[small], p2[small] = s1, s2
        Phi = ((V * ez) @ Vi).real
        Ga = ((V * (h * p1)) @ VB).real
        Gb = ((V * (h * p2)) @ VB).real
        return np.ascontiguousarray(Phi), np.ascontiguousarray(Ga - Gb), np.ascontiguousarray(Gb)

    def acceleration(self, y: np.ndarray, T: np.ndarray) -> np.ndarray:
        """φ̈ [rad/s²] at state y under lobe torques T (constant drive speed)."""
        n = self.n
        return self.Jinv * (T - self.K @ y[:n] - self.C @ y[n:])


def damping_beta(K: np.ndarray, J: np.ndarray, zeta1: float) -> float:
    """β [s] of C = β·K giving the first mode the damping ratio ζ_1 (ζ_i = β ω_i / 2)."""
    w2 = scipy.linalg.eigh(K, np.diag(J), eigvals_only=True)
    w1 = math.sqrt(max(w2.min(), 0.0))
    return 2.0 * zeta1 / w1 if w1 > 0 else 0.0


def build_chain(positions: np.ndarray, drive_position: float, lobe_inertia: np.ndarray, shear_modulus: float,
                density: float, diameter: float, bore: float = 0.0, damping_ratio: float = 0.0,
                drive_stiffness: float | None = None) -> TorsionChain:
    """The chain of a uniform shaft (solid or hollow, SI) with lobes at axial ``positions`` [m].

    Section stiffness G·J_p/L [N·m/rad] between neighbouring points (lobes and the drive); node inertia =
    the lobe's own ``lobe_inertia`` + half the shaft inertia ρ·J_p·L of each adjacent section (the half
    next to the drive belongs to the prescribed drive). ``drive_stiffness`` [N·m/rad]: a further
    compliance (gear train, hub) in series with the section(s) at the drive. Damping: C = β·K with the
    first mode's damping ratio ``damping_ratio``.
    """
    pos = np.asarray(positions, dtype=float)
    n = pos.size
    Jp = math.pi * (diameter ** 4 - bore ** 4) / 32.0
    pts = sorted([(float(pos[i]), int(i)) for i in range(n)] + [(float(drive_position), -1)])
    ks, ends, J = [], [], np.asarray(lobe_inertia, dtype=float).copy()
    for (pa, a), (pb, b) in zip(pts[:-1], pts[1:]):
        L = pb - pa
        if L <= 0:
            raise ConfigError(f"camshaft: two points of the shaft at the same axial position {pa * 1e3:g} mm "
                              "(lobes and the drive need distinct positions)")
        k = shear_modulus * Jp / L
        if drive_stiffness is not None and -1 in (a, b):
            k = 1.0 / (1.0 / k + 1.0 / drive_stiffness)
        ks.append(k)
        ends.append((a, b))
        for p in (a, b):
            if p >= 0:
                J[p] += 0.5 * density * Jp * L
    ks = np.array(ks)
    ch = TorsionChain(J, ks, np.zeros_like(ks), ends)
    if damping_ratio > 0:
        beta = damping_beta(ch.K, ch.J, damping_ratio)
        ch = TorsionChain(J, ks, beta * ks, ends)
    return ch
