"""The three valvetrain models as linear systems with unilateral contacts.

Each model is ``M q̈ + C q̇ + K q = f(u) + Σ_i Q_i`` with the input ``u = [x_c, ẋ_c, F_gas, 1]``
(cam lift at the follower x_c [m], its time derivative [m/s], exhaust gas force [N, closing], 1) and
unilateral contacts i (cam–follower, valve seat) of compression ``δ_i = a_i·q + α_i x_c + β_i`` and
force ``F_i = k_i δ_i + c_i δ̇_i``, active (Q_i = −F_i a_i) only while ``δ_i > 0`` and ``F_i > 0``
(a contact never pulls). Between contact switches each model is linear time-invariant, which the
exponential integrator (:mod:`.integrator`) exploits.

Coordinates are positive in the valve-opening direction. Models:

``1dof``  the paper's Fig 2b: reduced mass m_rv (eqs 3–4) on the train stiffness k_r driven by the
          cam (valve side: i·x_c − lash), valve spring k_rv + preload to ground, seat contact.
``2dof``  follower-side mass (rocker I2/l_v² + follower m_f/i²) and valve-side mass (valve + retainer +
          m_spring/3), cam-side contact + shaft bending (reduced by i²) on the follower mass, rocker tip
          + stem stiffness between the two.
``ohc``   Fig 2a/3/4: camshaft bending (m1, k_b) at the lobe, cam–follower contact (k_c, physical,
          cam side), rocker about its shaft (coordinate y_r = l_v·φ2, inertia I2), rocker tip + valve
          stem compliance, valve mass, valve spring as a chain of N masses with preload (spring surge),
          seat contact, lash at the cam contact, damping, gas force. Camshaft torsion (I1, k_t1) is a
          cascade driven by the contact torque (see docs/deviations_dynamics.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..config import did_you_mean
from ..errors import SimulationError
from .params import Valvetrain

#: the built-in models' names, in help order (the registry below holds them and any registered later:
#: check a name with :func:`model_names`, which sees both)
MODELS = ("1dof", "2dof", "ohc")
N_IN = 4        # inputs: x_c, xdot_c, gas, 1
# output functionals (rows of LinearModel.out): valve lift, valve velocity, spring force retainer end, seat end
OUT_LIFT, OUT_VEL, OUT_SPR_RET, OUT_SPR_SEAT = range(4)


@dataclass
class LinearModel:
    name: str
    dof_names: list
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    F: np.ndarray            # (n, N_IN) generalised force per input (bilateral part)
    ca: np.ndarray           # (nc, n) contact position functionals a_i
    calpha: np.ndarray       # (nc,) coefficient of x_c in δ_i
    cbeta: np.ndarray        # (nc,) constant in δ_i
    ck: np.ndarray           # (nc,) contact stiffness
    cc: np.ndarray           # (nc,) contact damping
    out: np.ndarray          # (4, 2n + N_IN) output functionals over [q, q̇, u]
    valve_dof: int
    contact_scale: float     # cam-side force = scale · F_0 (F_0 in the model's coordinates)
    torsion: tuple | None = None   # (I1, c_t, k_t) for the ohc torsion cascade

    @property
    def n(self) -> int:
        return self.M.shape[0]

    @property
    def n_modes(self) -> int:
        return 2 ** len(self.ck)

    def mode_system(self, mode: int) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of ż = A z + B u for contact mode ``mode`` (bit i set = contact i active), z = [q, q̇]."""
        n = self.n
        K = self.K.copy()
        C = self.C.copy()
        F = self.F.copy()
        for i in range(len(self.ck)):
            if mode >> i & 1:
                a = self.ca[i]
                K += self.ck[i] * np.outer(a, a)
                C += self.cc[i] * np.outer(a, a)
                F[:, 0] += -self.ck[i] * self.calpha[i] * a
                F[:, 1] += -self.cc[i] * self.calpha[i] * a
                F[:, 3] += -self.ck[i] * self.cbeta[i] * a
        Minv = np.linalg.inv(self.M)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -Minv @ K
        A[n:, n:] = -Minv @ C
        B = np.zeros((2 * n, N_IN))
        B[n:, :] = Minv @ F
        return A, B

    def all_modes(self) -> tuple[np.ndarray, np.ndarray]:
        As, Bs = zip(*(self.mode_system(m) for m in range(self.n_modes)))
        return np.ascontiguousarray(np.array(As)), np.ascontiguousarray(np.array(Bs))

    def contact_values(self, z: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(δ, F_i unclipped) of every contact at state z, input u."""
        n = self.n
        d = self.ca @ z[:n] + self.calpha * u[0] + self.cbeta
        dd = self.ca @ z[n:] + self.calpha * u[1]
        return d, self.ck * d + self.cc * dd

    def indicator(self, z: np.ndarray, u: np.ndarray) -> int:
        d, f = self.contact_values(z, u)
        return int(sum(1 << i for i in range(len(d)) if d[i] > 0 and f[i] > 0))

    def static_state(self, u: np.ndarray) -> tuple[np.ndarray, int]:
        """Static equilibrium z = [q, 0] and its contact mode for a constant input u (active-set search)."""
        best = None
        for mode in range(self.n_modes):
            A, B = self.mode_system(mode)
            n = self.n
            K = -A[n:, :n]
            f = B[n:, :] @ u
            try:
                q = np.linalg.solve(K, f)
            except np.linalg.LinAlgError:
                continue
            z = np.concatenate([q, np.zeros(n)])
            if self.indicator(z, u) == mode:
                return z, mode
            if best is None:
                best = (z, mode)
        if best is None:
            raise SimulationError(f"model {self.name}: no static equilibrium found")
        return best


def _series(*ks: float) -> float:
    return 1.0 / sum(1.0 / k for k in ks)


def series_kelvin_voigt(*kc: tuple[float, float]) -> tuple[float, float]:
    """Kelvin–Voigt elements (k_j [N/m], c_j [N·s/m]) in series as one element (k_eq, c_eq).

    k_eq = 1/Σ(1/k_j); c_eq = k_eq²·Σ c_j/k_j²: the complex stiffness of the chain,
    1/k* = Σ 1/(k_j + iωc_j), is k_eq + iω·c_eq + O(c²). Equivalently, at the common force amplitude F
    element j dissipates π·c_j·ω·(F/k_j)² per cycle and the sum equals π·c_eq·ω·(F/k_eq)² (equivalent
    viscous damping by the energy dissipated per cycle, Rao, Mechanical Vibrations, ch. 3). Exact for
    the modal damping ratio to first order in the damping (docs/deviations_dynamics.md).
    """
    k = _series(*(k for k, _ in kc))
    return k, k * k * sum(c / (kj * kj) for kj, c in kc)


def chain_surge_omega(k: float, m_s: float, n_el: int) -> float:
    """First fixed–fixed eigen-frequency [rad/s] of the spring chain used by ``ohc``.

    N interior masses m_s/(N+1), N+1 segments of rate (N+1)·k (ends carry half a mass each):
    ω1 = 2 (N+1) sqrt(k/m_s) sin(π / (2(N+1))) → π sqrt(k/m_s) (the helical-spring value) as N → ∞.
    """
    return 2.0 * (n_el + 1) * math.sqrt(k / m_s) * math.sin(math.pi / (2.0 * (n_el + 1)))


def spring_alpha(vt: Valvetrain) -> float:
    """Stiffness-proportional (Kelvin–Voigt) damping factor [s] giving the spring's surge mode ζ_s."""
    if vt.is_reduced or vt.spring_mass <= 0:
        return 0.0
    w1 = math.pi * math.sqrt(vt.spring_rate / vt.spring_mass)
    return 2.0 * vt.spring_damping_ratio / w1


def reduced_1dof_numbers(vt: Valvetrain) -> dict:
    """m_rv, k_r, k_rv, preload, c_r, c_v, seat k and c of the 1-DOF model (SI)."""
    if vt.is_reduced:
        r = vt.reduced
        return dict(m_rv=r.mass, k_r=r.train_stiffness, k_rv=r.spring_rate, preload=r.preload,
                    c_r=r.train_damping, c_v=r.spring_damping, k_seat=r.seat_stiffness, c_seat=r.seat_damping)
    i = vt.rocker_ratio
    lv = vt.rocker.valve_arm
    m_rv = vt.valve_mass + vt.retainer_mass + vt.spring_mass / 3.0 + vt.rocker.inertia / lv ** 2 \
        + vt.follower_mass / i ** 2
    # the train as in 2dof/ohc: contact and shaft bending (reduced by i²), rocker tip + stem with b3 across
    k_r, c_r = series_kelvin_voigt((vt.contact_stiffness / i ** 2, vt.contact_damping / i ** 2),
                                   (vt.camshaft.bending_stiffness / i ** 2, vt.camshaft.bending_damping / i ** 2),
                                   (_series(vt.rocker.stiffness, vt.stem_stiffness), vt.train_damping))
    return dict(m_rv=m_rv, k_r=k_r, k_rv=vt.spring_rate, preload=vt.preload, c_r=c_r,
                c_v=spring_alpha(vt) * vt.spring_rate, k_seat=vt.seat_stiffness, c_seat=vt.seat_damping)


@dataclass(frozen=True)
class ModelSpec:
    """One valvetrain model of the registry: ``build(vt) -> LinearModel`` assembles its linear system
    (M, C, K, the input and contact functionals, the outputs); ``full_geometry``: it needs the full
    valvetrain (not the reduced form of ``valvetrains.<v>.reduced``); ``description`` for help texts.
    Everything downstream (Stepper, kernels, sweep, sim_node, the monitor) works on the LinearModel,
    so a new model is one builder and one :func:`register_model` call."""

    name: str
    build: Callable[[Valvetrain], "LinearModel"]
    full_geometry: bool
    description: str


REGISTRY: dict[str, ModelSpec] = {}


def register_model(spec: ModelSpec) -> ModelSpec:
    """Add a model to the registry (a name may be registered once)."""
    if spec.name in REGISTRY:
        raise ValueError(f"model {spec.name!r} is registered already")
    REGISTRY[spec.name] = spec
    return spec


def model_names() -> tuple[str, ...]:
    """Every registered model's name, in registration order."""
    return tuple(REGISTRY)


def build_model(vt: Valvetrain, model: str) -> LinearModel:
    """Assemble the linear system of ``model`` (a registered name: "1dof", "2dof", "ohc", ...) for
    valvetrain ``vt``."""
    spec = REGISTRY.get(model)
    if spec is None:
        names = model_names()
        raise SimulationError(f"unknown model {model!r}{did_you_mean(model, names)}",
                              f"choose one of: {', '.join(names)}")
    if vt.is_reduced and spec.full_geometry:
        raise SimulationError(f"model {model!r} needs the full valvetrain geometry, but valvetrains.{vt.name} "
                              f"is a reduced model", "use --model 1dof or give the full geometry")
    return spec.build(vt)


def _build_1dof(vt: Valvetrain) -> LinearModel:
    """The reduced single-mass model (paper eqs 1–7: reduced mass and stiffness, Fig. 2b)."""
    i = vt.rocker_ratio
    lash = vt.lash
    r = reduced_1dof_numbers(vt)
    n = 1
    M = np.array([[r["m_rv"]]])
    K = np.array([[r["k_rv"]]])
    C = np.array([[r["c_v"]]])
    F = np.zeros((n, N_IN))
    F[0, 2] = -1.0
    F[0, 3] = -r["preload"]
    ca = np.array([[-1.0], [-1.0]])
    calpha = np.array([i, 0.0])
    cbeta = np.array([-lash, 0.0])
    ck = np.array([r["k_r"], r["k_seat"]])
    cc = np.array([r["c_r"], r["c_seat"]])
    out = np.zeros((4, 2 * n + N_IN))
    out[OUT_LIFT, 0] = 1.0
    out[OUT_VEL, 1] = 1.0
    for row in (OUT_SPR_RET, OUT_SPR_SEAT):
        out[row, 0] = r["k_rv"]
        out[row, 1] = r["c_v"]
        out[row, 2 * n + 3] = r["preload"]
    return LinearModel("1dof", ["valve"], M, C, K, F, ca, calpha, cbeta, ck, cc, out, 0, i)


def _build_2dof(vt: Valvetrain) -> LinearModel:
    """Follower side and valve side joined by the rocker/stem stiffness (two masses)."""
    i = vt.rocker_ratio
    lv = vt.rocker.valve_arm
    lash = vt.lash
    alpha_s = spring_alpha(vt)
    k_s = vt.spring_rate
    F0 = vt.preload
    n = 2
    m1 = vt.rocker.inertia / lv ** 2 + vt.follower_mass / i ** 2
    m2 = vt.valve_mass + vt.retainer_mass + vt.spring_mass / 3.0
    kc, ccam = series_kelvin_voigt((vt.contact_stiffness / i ** 2, vt.contact_damping / i ** 2),
                                   (vt.camshaft.bending_stiffness / i ** 2, vt.camshaft.bending_damping / i ** 2))
    k12 = _series(vt.rocker.stiffness, vt.stem_stiffness)
    c12 = vt.train_damping
    cv = alpha_s * k_s
    M = np.diag([m1, m2])
    K = np.array([[k12, -k12], [-k12, k12 + k_s]])
    C = np.array([[c12, -c12], [-c12, c12 + cv]])
    F = np.zeros((n, N_IN))
    F[1, 2] = -1.0
    F[1, 3] = -F0
    ca = np.array([[-1.0, 0.0], [0.0, -1.0]])
    calpha = np.array([i, 0.0])
    cbeta = np.array([-lash, 0.0])
    ck = np.array([kc, vt.seat_stiffness])
    cc = np.array([ccam, vt.seat_damping])
    out = np.zeros((4, 2 * n + N_IN))
    out[OUT_LIFT, 1] = 1.0
    out[OUT_VEL, 3] = 1.0
    for row in (OUT_SPR_RET, OUT_SPR_SEAT):
        out[row, 1] = k_s
        out[row, 3] = cv
        out[row, 2 * n + 3] = F0
    return LinearModel("2dof", ["follower", "valve"], M, C, K, F, ca, calpha, cbeta, ck, cc, out, 1, i)


def _build_ohc(vt: Valvetrain) -> LinearModel:
    """The OHC train: camshaft bending, rocker tip, valve and the spring as a chain of masses (surge)."""
    i = vt.rocker_ratio
    lash = vt.lash
    lv = vt.rocker.valve_arm
    alpha_s = spring_alpha(vt)
    k_s = vt.spring_rate
    F0 = vt.preload
    N = vt.spring_elements
    n = 3 + N
    ib, ir, iv = 0, 1, 2
    m_s = vt.spring_mass
    m_node = m_s / (N + 1)
    kseg = (N + 1) * k_s
    cseg = alpha_s * kseg
    masses = np.zeros(n)
    masses[ib] = vt.camshaft.bending_mass
    masses[ir] = vt.rocker.inertia / lv ** 2 + vt.follower_mass / i ** 2
    masses[iv] = vt.valve_mass + vt.retainer_mass + 0.5 * m_node
    masses[3:] = m_node
    M = np.diag(masses)
    K = np.zeros((n, n))
    C = np.zeros((n, n))

    def link(a, b, k, c):  # spring-damper between dofs a and b (b = None: ground)
        for (p, q, s) in ((a, a, 1.0), (b, b, 1.0), (a, b, -1.0), (b, a, -1.0)):
            if p is None or q is None:
                continue
            K[p, q] += s * k
            C[p, q] += s * c

    link(ib, None, vt.camshaft.bending_stiffness, vt.camshaft.bending_damping)
    link(ir, iv, _series(vt.rocker.stiffness, vt.stem_stiffness), vt.train_damping)
    nodes = [iv] + list(range(3, n)) + [None]
    for a, b in zip(nodes[:-1], nodes[1:]):
        link(a, b, kseg, cseg)
    F = np.zeros((n, N_IN))
    F[iv, 2] = -1.0
    F[iv, 3] = -F0
    ca = np.zeros((2, n))
    ca[0, ib] = -1.0
    ca[0, ir] = -1.0 / i
    ca[1, iv] = -1.0
    calpha = np.array([1.0, 0.0])
    cbeta = np.array([-lash / i, 0.0])
    ck = np.array([vt.contact_stiffness, vt.seat_stiffness])
    cc = np.array([vt.contact_damping, vt.seat_damping])
    out = np.zeros((4, 2 * n + N_IN))
    out[OUT_LIFT, iv] = 1.0
    out[OUT_VEL, n + iv] = 1.0
    first, last = 3, n - 1
    out[OUT_SPR_RET, iv] = kseg
    out[OUT_SPR_RET, first] = -kseg
    out[OUT_SPR_RET, n + iv] = cseg
    out[OUT_SPR_RET, n + first] = -cseg
    out[OUT_SPR_SEAT, last] = kseg
    out[OUT_SPR_SEAT, n + last] = cseg
    out[OUT_SPR_RET, 2 * n + 3] = F0
    out[OUT_SPR_SEAT, 2 * n + 3] = F0
    names = ["cam_bending", "rocker_tip", "valve"] + [f"spring_{j + 1}" for j in range(N)]
    cam = vt.camshaft
    return LinearModel("ohc", names, M, C, K, F, ca, calpha, cbeta, ck, cc, out, iv, 1.0,
                       torsion=(cam.inertia, cam.torsional_damping, cam.torsional_stiffness))


register_model(ModelSpec("1dof", _build_1dof, False, "reduced single mass (paper eqs 1-7)"))
register_model(ModelSpec("2dof", _build_2dof, True, "follower and valve, two masses"))
register_model(ModelSpec("ohc", _build_ohc, True, "OHC train with the spring as a chain of masses"))
assert model_names() == MODELS
