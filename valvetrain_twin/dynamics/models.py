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
``pushrod`` the cam-in-block train of a pushrod engine: camshaft bending, tappet (roller or flat), pushrod
          (E·A/L, mass half at each end), rocker, crosshead (valve bridge) opening two identical valves,
          the spring chain, seats, lash, gas (docs/pushrod.md).

Every model built from the full geometry has a third contact, the coil-bind stop: δ = x_v − L_cb
(L_cb the valve lift at which the first spring of the set goes solid), the solid stack's stiffness and
damping (``coil_bind_stiffness_n_per_mm``). Contact 0 is the cam, 1 the seat, 2 the stop.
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
MODELS = ("1dof", "2dof", "ohc", "pushrod")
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


def valve_side_elements(vt: Valvetrain) -> list[tuple[float, float]]:
    """The Kelvin–Voigt elements (k [N/m], c [N·s/m]) in series between the rocker's valve tip and the
    valve(s), valve-side units: without a crosshead the rocker tip + stem (b3 across); with one, the
    rocker tip (b3) and the bridge in series with the two stems in parallel (crosshead damping)."""
    if vt.crosshead is None:
        return [(_series(vt.rocker.stiffness, vt.stem_stiffness), vt.train_damping)]
    x = vt.crosshead
    return [(vt.rocker.stiffness, vt.train_damping),
            (_series(x.stiffness, vt.n_valves * vt.stem_stiffness), x.damping)]


def reduced_1dof_numbers(vt: Valvetrain) -> dict:
    """m_rv, k_r, k_rv, preload, c_r, c_v, seat k and c of the 1-DOF model (SI).

    Paper eqs 3–7: m_rv by kinetic energy at the valve (valve, retainer, a third of the spring
    (Rayleigh), the rocker I2/l_v², the follower (m_f/i²: tappet + pushrod in a cam-in-block train), the
    crosshead); k_r the train's compliances in series reduced to the valve (cam contact, shaft bending and
    the pushrod E·A/L by i², the rocker tip, the crosshead, the stem(s)). With a crosshead the "valve" is
    the two valves together: masses, spring rate, preload, seat and coil-bind stop count twice.
    """
    if vt.is_reduced:
        r = vt.reduced
        return dict(m_rv=r.mass, k_r=r.train_stiffness, k_rv=r.spring_rate, preload=r.preload,
                    c_r=r.train_damping, c_v=r.spring_damping, k_seat=r.seat_stiffness, c_seat=r.seat_damping,
                    n_valves=1)
    i = vt.rocker_ratio
    lv = vt.rocker.valve_arm
    nv = vt.n_valves
    m_rv = nv * (vt.valve_mass + vt.retainer_mass + vt.spring_mass / 3.0) + vt.rocker.inertia / lv ** 2 \
        + vt.follower_mass / i ** 2 + (vt.crosshead.mass if vt.crosshead is not None else 0.0)
    # the train as in 2dof/ohc/pushrod: contact, shaft bending and pushrod (reduced by i²), then the
    # valve side (rocker tip + stem with b3 across, or rocker tip, crosshead and stems)
    cam_side = [(vt.contact_stiffness / i ** 2, vt.contact_damping / i ** 2),
                (vt.camshaft.bending_stiffness / i ** 2, vt.camshaft.bending_damping / i ** 2)]
    if vt.pushrod is not None:
        cam_side.append((vt.pushrod.stiffness / i ** 2, vt.pushrod.damping / i ** 2))
    k_r, c_r = series_kelvin_voigt(*cam_side, *valve_side_elements(vt))
    return dict(m_rv=m_rv, k_r=k_r, k_rv=nv * vt.spring_rate, preload=nv * vt.preload, c_r=c_r,
                c_v=spring_alpha(vt) * nv * vt.spring_rate, k_seat=nv * vt.seat_stiffness,
                c_seat=nv * vt.seat_damping, n_valves=nv)


def coil_bind_contact(vt: Valvetrain, n: int, iv: int) -> tuple | None:
    """The coil-bind stop as a unilateral contact on the valve coordinate q[iv] (valve-side lift):
    δ = x_v − L_cb with L_cb = min over the spring set of (installed − solid length), the valve lift at
    which the first spring goes solid; stiffness and damping of the solid stack per valve times the
    valves of the train. Returns (a, α, β, k, c), or None: a reduced valvetrain has no solid length, and
    ``coil_bind: flag`` asks for no stop."""
    if vt.is_reduced or not vt.springs or vt.coil_bind != "stop":
        return None
    a = np.zeros(n)
    a[iv] = 1.0
    nv = vt.n_valves
    return a, 0.0, -vt.coil_bind_lift, nv * vt.coil_bind_stiffness, nv * vt.coil_bind_damping


#: the contacts of every model by name: contact i is bit i of the contact mode (``mode >> i & 1``: active).
#: The kernels (:func:`.integrator.run_block`) write the cam force, the seat force and the float and
#: seated flags from the cam's and the seat's bits and values; the coil-bind stop is the optional third.
CONTACT_CAM, CONTACT_SEAT, CONTACT_COIL_BIND = 0, 1, 2


def _contacts(cam: tuple, seat: tuple, coil_bind: tuple | None = None) -> tuple[np.ndarray, ...]:
    """(ca, calpha, cbeta, ck, cc) of the named contacts (a, α, β, k, c), contact i at its ``CONTACT_*``
    index; ``coil_bind`` None: no stop (the model has two contacts)."""
    named = {CONTACT_CAM: cam, CONTACT_SEAT: seat, CONTACT_COIL_BIND: coil_bind}
    rows: list[tuple] = [r for _i, r in sorted(named.items()) if r is not None]
    return (np.array([r[0] for r in rows], dtype=float), np.array([r[1] for r in rows], dtype=float),
            np.array([r[2] for r in rows], dtype=float), np.array([r[3] for r in rows], dtype=float),
            np.array([r[4] for r in rows], dtype=float))


def _one_valve(vt: Valvetrain, model: str) -> None:
    if vt.crosshead is not None:
        raise SimulationError(f"model {model!r} has one valve per train, but valvetrains.{vt.name} opens "
                              f"{vt.n_valves} valves through a crosshead", "use --model pushrod or 1dof")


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
    F[0, 2] = -float(r["n_valves"])      # the gas acts on every valve head of the train
    F[0, 3] = -r["preload"]
    ca, calpha, cbeta, ck, cc = _contacts(cam=(np.array([-1.0]), i, -lash, r["k_r"], r["c_r"]),
                                           seat=(np.array([-1.0]), 0.0, 0.0, r["k_seat"], r["c_seat"]),
                                           coil_bind=coil_bind_contact(vt, n, 0))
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
    _one_valve(vt, "2dof")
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
    ca, calpha, cbeta, ck, cc = _contacts(cam=(np.array([-1.0, 0.0]), i, -lash, kc, ccam),
                                           seat=(np.array([0.0, -1.0]), 0.0, 0.0, vt.seat_stiffness, vt.seat_damping),
                                           coil_bind=coil_bind_contact(vt, n, 1))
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
    _one_valve(vt, "ohc")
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
    a_cam = np.zeros(n)
    a_cam[ib] = -1.0
    a_cam[ir] = -1.0 / i
    a_seat = np.zeros(n)
    a_seat[iv] = -1.0
    ca, calpha, cbeta, ck, cc = _contacts(cam=(a_cam, 1.0, -lash / i, vt.contact_stiffness, vt.contact_damping),
                                           seat=(a_seat, 0.0, 0.0, vt.seat_stiffness, vt.seat_damping),
                                           coil_bind=coil_bind_contact(vt, n, iv))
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


def _build_pushrod(vt: Valvetrain) -> LinearModel:
    """The cam-in-block (pushrod) train: camshaft bending, tappet, pushrod, rocker, crosshead, two valves.

    Coordinates (positive opening): y_b cam bending at the lobe and x_t tappet lift (cam side, m); y_r
    rocker valve-tip travel l_v·φ (valve side); x_x the crosshead; x_v the valves (both: identical and
    symmetric, they move as one, so their masses, springs, seats and stops count ``n_valves`` times);
    the spring chain s_1..s_N (surge) of the valve springs. Masses by kinetic energy: tappet + half the
    pushrod on x_t, I2/l_v² + (half the pushrod)/i² on y_r (the pushrod's ends move x_t and y_r/i; the
    two-node lumped bar), crosshead, valves + retainers + half a chain node. Elements (Kelvin–Voigt):
    shaft bending to ground; the cam contact between cam surface and tappet, δ = x_c − y_b − x_t − lash/i;
    the pushrod k_p = E·A/L on (x_t − y_r/i); rocker tip (b3) on (y_r − x_x); bridge + stems on (x_x − x_v)
    (no crosshead: rocker tip + stem on (y_r − x_v)); the spring chain; seats; the coil-bind stop.
    The valve lash (set at the rocker's screw) is lumped at the cam contact (lash/i on the cam side)
    so that the train between stays bilateral (docs/pushrod.md). Camshaft torsion is the ohc cascade.
    """
    if vt.tappet is None or vt.pushrod is None:
        raise SimulationError(f"model 'pushrod' needs valvetrains.{vt.name}.tappet and .pushrod",
                              "add the tappet and pushrod sections (docs/pushrod.md) or use another model")
    i = vt.rocker_ratio
    lash = vt.lash
    lv = vt.rocker.valve_arm
    nv = vt.n_valves
    pr = vt.pushrod
    alpha_s = spring_alpha(vt)
    N = vt.spring_elements
    has_x = vt.crosshead is not None
    ib, it, ir = 0, 1, 2
    ix = 3 if has_x else None
    iv = 4 if has_x else 3
    n = iv + 1 + N
    m_node = vt.spring_mass / (N + 1)
    kseg = nv * (N + 1) * vt.spring_rate
    cseg = alpha_s * kseg
    masses = np.zeros(n)
    masses[ib] = vt.camshaft.bending_mass
    masses[it] = vt.tappet.mass + 0.5 * pr.mass
    masses[ir] = vt.rocker.inertia / lv ** 2 + 0.5 * pr.mass / i ** 2
    if has_x:
        masses[ix] = vt.crosshead.mass
    masses[iv] = nv * (vt.valve_mass + vt.retainer_mass + 0.5 * m_node)
    masses[iv + 1:] = nv * m_node
    M = np.diag(masses)
    K = np.zeros((n, n))
    C = np.zeros((n, n))

    def element(coef: dict, k: float, c: float):   # k·(Σ coef_j q_j)² / 2: K += k a aᵀ
        a = np.zeros(n)
        for j, v in coef.items():
            a[j] = v
        K[:, :] += k * np.outer(a, a)
        C[:, :] += c * np.outer(a, a)

    element({ib: 1.0}, vt.camshaft.bending_stiffness, vt.camshaft.bending_damping)
    element({it: 1.0, ir: -1.0 / i}, pr.stiffness, pr.damping)
    valve_side = valve_side_elements(vt)
    if has_x:
        element({ir: 1.0, ix: -1.0}, *valve_side[0])
        element({ix: 1.0, iv: -1.0}, *valve_side[1])
    else:
        element({ir: 1.0, iv: -1.0}, *valve_side[0])
    nodes = [iv] + list(range(iv + 1, n))
    for a, b in zip(nodes[:-1], nodes[1:]):
        element({a: 1.0, b: -1.0}, kseg, cseg)
    element({nodes[-1]: 1.0}, kseg, cseg)
    F = np.zeros((n, N_IN))
    F[iv, 2] = -float(nv)
    F[iv, 3] = -nv * vt.preload
    a_cam = np.zeros(n)
    a_cam[ib] = -1.0
    a_cam[it] = -1.0
    a_seat = np.zeros(n)
    a_seat[iv] = -1.0
    ca, calpha, cbeta, ck, cc = _contacts(cam=(a_cam, 1.0, -lash / i, vt.contact_stiffness, vt.contact_damping),
                                           seat=(a_seat, 0.0, 0.0, nv * vt.seat_stiffness, nv * vt.seat_damping),
                                           coil_bind=coil_bind_contact(vt, n, iv))
    out = np.zeros((4, 2 * n + N_IN))
    out[OUT_LIFT, iv] = 1.0
    out[OUT_VEL, n + iv] = 1.0
    first, last = iv + 1, n - 1
    out[OUT_SPR_RET, iv] = kseg
    out[OUT_SPR_RET, first] = -kseg
    out[OUT_SPR_RET, n + iv] = cseg
    out[OUT_SPR_RET, n + first] = -cseg
    out[OUT_SPR_SEAT, last] = kseg
    out[OUT_SPR_SEAT, n + last] = cseg
    out[OUT_SPR_RET, 2 * n + 3] = nv * vt.preload
    out[OUT_SPR_SEAT, 2 * n + 3] = nv * vt.preload
    names = ["cam_bending", "tappet", "rocker_tip"] + (["crosshead"] if has_x else []) + ["valve"] \
        + [f"spring_{j + 1}" for j in range(N)]
    cam = vt.camshaft
    return LinearModel("pushrod", names, M, C, K, F, ca, calpha, cbeta, ck, cc, out, iv, 1.0,
                       torsion=(cam.inertia, cam.torsional_damping, cam.torsional_stiffness))


register_model(ModelSpec("1dof", _build_1dof, False, "reduced single mass (paper eqs 1-7)"))
register_model(ModelSpec("2dof", _build_2dof, True, "follower and valve, two masses"))
register_model(ModelSpec("ohc", _build_ohc, True, "OHC train with the spring as a chain of masses"))
register_model(ModelSpec("pushrod", _build_pushrod, True,
                         "cam-in-block train: tappet, pushrod, rocker, crosshead and two valves, spring chains"))
assert model_names() == MODELS
