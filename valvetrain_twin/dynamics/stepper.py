"""Incremental stepper: keeps the valvetrain state and advances it to the next crank angle.

``Stepper(vt, model, spacing_deg)`` outputs one sample row (columns of
:data:`valvetrain_twin.contract.CHANNELS`) at every cam angle k·spacing crossed. Internally the
model is stepped on a finer grid of ``n_sub`` nodes per output sample (node spacing ≤ ``max_step_deg``)
with the exact exponential integrator of :mod:`.integrator`; contact switches are located inside
the steps. Within one :meth:`Stepper.advance` call the speed is constant (the ``cam_speed`` given),
so the physics is piecewise-constant in speed between calls (the ω̇·x' term is neglected).
"""

from __future__ import annotations

import math
import sys
from collections import OrderedDict
from typing import Any

import numpy as np

from ..contract import CHANNEL_INDEX, N_CHANNELS
from ..errors import SimulationError
from .integrator import LMAX, NPOLY, balance_modes, build_tables, hermite_maps_into, run_pieces
from .models import CONTACT_CAM, build_model, model_names

TWO_PI = 2.0 * math.pi
_C = CHANNEL_INDEX
MAX_REVS_PER_CALL = 200
#: quantised speeds whose torsion step coefficients are kept (8 floats each)
TOR_CACHE = 4096
#: columns of the kernel's sample rows (run_block writes all 14 channels)
_OUT_COLS = np.array([CHANNEL_INDEX[c] for c in ("time", "cam_angle", "cam_speed", "valve_lift", "valve_velocity",
                                                 "valve_acceleration", "kinematic_lift", "contact_force",
                                                 "seat_force", "spring_force_retainer", "spring_force_seat",
                                                 "drive_torque", "contact_lost", "seated")], dtype=np.int64)
#: default bound of the propagator cache [bytes] (1dof table ≈ 13 kB, 2dof ≈ 40 kB, ohc (N = 8) ≈ 0.3 MB)
CACHE_BYTES = 64 * 2 ** 20


class _TablePool:
    """The propagator tables of every cached speed bin in one set of arrays (a slot a bin), so that one
    numba call can step pieces at different speeds (:func:`~.integrator.run_pieces` takes a slot a
    piece): the firing-order ripple puts nearly every 3° piece of a crank message in a bin of its own.

    Arrays (slot first): Phi (S, LMAX+1, modes, m, m), H (S, LMAX+1, modes, NPOLY, m, inputs), E0
    (S, modes, m, 7), PE (S, modes, m, m+7) = [Φ(h) | E0], h (S,) [s], omq (S,) [rad/s], tor (S, 10)
    (the torsion cascade's step coefficients at omq, then k_t, c_t). Capacity doubles when full (the
    live tables are re-bound to the new arrays); a freed slot is reused only after :meth:`unpin`
    (a batch being assembled keeps the slots of its pieces). The slots freed by the cache's LRU are
    reused, so the pool holds at most the next power of two above the cache's largest entry count:
    up to twice the ``cache_bytes`` bound in the worst case (a long sweep through ohc's bins).
    """

    def __init__(self, bal):
        As, Bs, _ = bal
        self.nm, self.m, self.nb = As.shape[0], As.shape[1], Bs.shape[2]
        self.cap = 0
        self.free: list[int] = []
        self.held: list[int] = []          # freed while pinned
        self.pinned = False
        self.live: dict[int, "_SpeedTables"] = {}
        self.Phi = self.H = self.E0 = self.PE = self.h = self.omq = self.tor = None
        self._grow()

    def _grow(self) -> None:
        cap = max(4, 2 * self.cap)
        nm, m, nb = self.nm, self.m, self.nb
        new = dict(Phi=np.zeros((cap, LMAX + 1, nm, m, m)), H=np.zeros((cap, LMAX + 1, nm, NPOLY, m, nb)),
                   E0=np.zeros((cap, nm, m, 7)), PE=np.zeros((cap, nm, m, m + 7)), h=np.ones(cap),
                   omq=np.ones(cap), tor=np.zeros((cap, 10)))
        for k, a in new.items():
            old = getattr(self, k)
            if old is not None:
                a[:self.cap] = old
            setattr(self, k, a)
        self.free.extend(range(cap - 1, self.cap - 1, -1))
        self.cap = cap
        for tab in self.live.values():
            tab.bind(self)

    def take(self) -> int:
        if not self.free:
            self._grow()
        return self.free.pop()

    def release(self, slot: int) -> None:
        self.live.pop(slot, None)
        (self.held if self.pinned else self.free).append(slot)

    def unpin(self) -> None:
        self.pinned = False
        self.free.extend(self.held)
        self.held.clear()


class _SpeedTables:
    """Propagator ladders of every contact mode at one step h (built by the numba kernel build_tables),
    in slot ``slot`` of the Stepper's :class:`_TablePool` (the attributes are views of it)."""

    __slots__ = ("h", "Phi", "H", "E0", "PE", "nbytes", "slot", "omq")

    def __init__(self, bal, h: float, pool: _TablePool | None = None, omq: float = math.nan):
        As, Bs, sc = bal
        if pool is None:                   # a table of its own (a pool of one)
            pool = _TablePool(bal)
        self.slot = pool.take()
        self.h = h
        self.omq = omq
        pool.h[self.slot] = h
        pool.omq[self.slot] = omq
        self.bind(pool)
        T = np.empty((NPOLY, 4, 7))
        hermite_maps_into(h, T)
        build_tables(As, Bs, sc, h, LMAX, T, self.Phi, self.H, self.E0)
        self.PE[...] = np.concatenate([self.Phi[0], self.E0], axis=2)   # [Φ(h) | E0]
        self.nbytes = self.Phi.nbytes + self.H.nbytes + self.E0.nbytes + self.PE.nbytes
        pool.live[self.slot] = self

    def bind(self, pool: _TablePool) -> None:
        k = self.slot
        self.Phi, self.H, self.E0, self.PE = pool.Phi[k], pool.H[k], pool.E0[k], pool.PE[k]

    def detach(self) -> None:
        """Own copies of the arrays (the slot is about to be reused; a holder keeps valid tables)."""
        self.Phi, self.H, self.E0, self.PE = self.Phi.copy(), self.H.copy(), self.E0.copy(), self.PE.copy()


#: output spacing range [cam deg] (sim_node's spacing_deg parameter uses the same)
SPACING_RANGE_DEG = (0.001, 5.0)
_RANGE_TEXT = f"must be >= {SPACING_RANGE_DEG[0]:g} and <= {SPACING_RANGE_DEG[1]:g} cam deg"

#: a node grid that repeats only after several revolutions gets a table over that many, up to this
#: many revolutions and this many nodes (4 doubles each: 64 MiB); beyond, the cam is evaluated per call
MAX_TABLE_REVS = 1000
MAX_TABLE_NODES = 2_000_000


def _table_period(nrev: float) -> int:
    """Smallest L (revolutions) for which L·nrev node steps make a whole number, or 0 when none within
    MAX_TABLE_REVS / MAX_TABLE_NODES. nrev = 2π/Δθ (0.7°: 3600/7 -> 7 revolutions, 3600 nodes)."""
    for L in range(1, MAX_TABLE_REVS + 1):
        n = L * nrev
        if n > MAX_TABLE_NODES:
            return 0
        if abs(n - round(n)) < 1e-8 * max(1.0, n / 1e6) and round(n) >= 1:
            return L
    return 0


class _Tables:
    """Periodic cam / gas tables at the node spacing: over one cam revolution, or over the L
    revolutions after which the node grid repeats (a spacing that does not divide 360°, e.g. 0.7°:
    L = 7) so that every grid is read from a table (evaluating the cam per call costs ~8× more)."""

    def __init__(self, vt, dtheta: float):
        self.dtheta = dtheta
        nrev = TWO_PI / dtheta
        self.revs = _table_period(nrev)
        self.periodic = self.revs > 0
        self.n = int(round(self.revs * nrev)) if self.periodic else 0
        self.vt = vt
        if self.periodic:
            th = np.arange(self.n) * dtheta
            self.x, self.xp, self.g, self.kin = self._eval(th)
            self.all = np.ascontiguousarray(np.stack([self.x, self.xp, self.g, self.kin]))

    def _eval(self, th):
        ev = self.vt.event
        k = ev.cam(th)
        kin = ev.valve(th).lift
        g = self.vt.gas.force(th, ev.open_angle) if (self.vt.gas is not None) else np.zeros_like(th)
        return (np.ascontiguousarray(k.lift, dtype=float), np.ascontiguousarray(k.velocity, dtype=float),
                np.ascontiguousarray(g, dtype=float), np.ascontiguousarray(kin, dtype=float))

    def at_nodes(self, k0: int, k1: int):
        """(x, x', gas, kinematic lift) at nodes k0..k1 inclusive."""
        if self.periodic:
            k0m = k0 % self.n
            if k0m + (k1 - k0) < self.n:              # no wrap: contiguous slices
                t = self.all[:, k0m:k0m + (k1 - k0) + 1]
            else:                                     # wrap: pieces of whole slices (np.take is slow)
                cnt = k1 - k0 + 1
                parts = [self.all[:, k0m:]]
                got = self.n - k0m
                while got + self.n <= cnt:
                    parts.append(self.all)
                    got += self.n
                if got < cnt:
                    parts.append(self.all[:, :cnt - got])
                t = np.concatenate(parts, axis=1)
            return t[0], t[1], t[2], t[3]
        th = np.arange(k0, k1 + 1) * self.dtheta
        return self._eval(th)


_TABLES: dict = {}


def _shared_tables(vt, dtheta: float) -> "_Tables":
    """Cam/gas tables shared by the steppers of one valvetrain object (angle-based: speed-independent)."""
    key = (id(vt), round(dtheta * 1e15))
    hit = _TABLES.get(key)
    if hit is not None and hit.vt is vt:
        return hit
    t = _Tables(vt, dtheta)
    if len(_TABLES) > 16:
        _TABLES.clear()
    _TABLES[key] = t
    return t


def _whole_nodes(n: float) -> int:
    """round(n) when n is a whole number (to 1e-9), else 0."""
    r = int(round(n))
    return r if r >= 1 and abs(n - r) < 1e-9 * max(1.0, n) else 0


def _settle_loop(st: "Stepper", j0: int, omega: float, peak: float, tol: float, max_revs: int,
                 min_revs: int) -> dict:
    """Run ``st`` from rest at node ``j0`` at constant ``omega`` revolution by revolution until the valve
    lift of two consecutive revolutions agrees within ``tol`` × ``peak`` at equal cam angle (or
    ``max_revs``); the criterion of :func:`valvetrain_twin.dynamics.batch.simulate`."""
    th0 = j0 * st.dtheta
    st.reset(th0, omega, 0.0)
    prev_th: np.ndarray | None = None
    prev_lift: np.ndarray | None = None
    change, revs, settled = math.inf, 0, False
    ci, li = _C["cam_angle"], _C["valve_lift"]
    while revs < max_revs:
        revs += 1
        b = st.advance(th0 + revs * TWO_PI, omega)
        if prev_lift is not None and prev_th is not None and len(b):
            back = b[:, ci] - TWO_PI
            inside = back >= prev_th[0] - 1e-12
            if inside.any():
                ref = np.interp(back[inside], prev_th, prev_lift)
                change = float(np.abs(b[inside, li] - ref).max())
            if revs >= min_revs and change < tol * peak:
                settled = True
                break
        prev_th, prev_lift = b[:, ci], b[:, li]
    return {"revs": revs, "change_m": change, "settled": settled}


class Stepper:
    """Incremental valvetrain simulation for a node (see docs/interfaces.md).

    Parameters
    ----------
    vt : Valvetrain
        from :func:`valvetrain_twin.dynamics.load_valvetrain`.
    model : {"1dof", "2dof", "ohc"}
    spacing_deg : float
        output cam-angle spacing [cam deg] (0.001 … 5).
    max_step_deg : float
        largest internal step [cam deg]; the output spacing is split into ``n_sub`` equal steps.
    speed_quantum : float
        relative resolution of the speed for the propagator cache: ω is rounded to a log-spaced grid of
        this step (1e-3: the physics runs ≤ 0.05 % off the requested speed, an order below the speed
        change within one 1 kHz crank message under the firing-order ripple); 0 = exact speed (a table
        build per new speed: ~20 µs for 1dof, ~0.5 ms for ohc).
    cache_size, cache_bytes : int
        bounds of the LRU propagator cache (entries, bytes; 1dof ≈ 13 kB, ohc N = 8 ≈ 0.3 MB an entry).
    """

    def __init__(self, vt, model: str = "1dof", spacing_deg: float = 0.5, max_step_deg: float = 0.25,
                 speed_quantum: float = 1e-3, cache_size: int = 4096, cache_bytes: int = CACHE_BYTES):
        self.speed_quantum = float(speed_quantum)
        self.cache_size = int(cache_size)
        self.cache_bytes = int(cache_bytes)
        self._pending: dict[str, Any] | None = None
        self._one = np.zeros((3, 1))       # advance()'s one target (cam angle, speed, time) for run_pieces
        self._slot1 = np.zeros(1, dtype=np.int64)   # and its table slot
        self._special = True           # 1dof: the kernel's 2-state instance (False: the generic one, same arithmetic; tests)
        self.max_step_deg = float(max_step_deg)
        self._configure(vt, model, spacing_deg)
        self._z: np.ndarray | None = None

    # ------------------------------------------------------------------ configuration
    def _configure(self, vt, model, spacing_deg):
        if model not in model_names():
            build_model(vt, model)  # raises with did-you-mean
        sp = float(spacing_deg)
        if not (math.isfinite(sp) and SPACING_RANGE_DEG[0] <= sp <= SPACING_RANGE_DEG[1]):
            raise SimulationError(f"spacing_deg = {spacing_deg!r} is out of range: {_RANGE_TEXT}")
        self.vt = vt
        self.model_name = model
        self.model = build_model(vt, model)
        self.spacing_deg = sp
        self.n_sub = max(1, int(math.ceil(sp / self.max_step_deg - 1e-9)))
        self.dtheta = math.radians(sp) / self.n_sub
        self.tables = _shared_tables(vt, self.dtheta)
        self.A, self.B = self.model.all_modes()
        self._bal = balance_modes(self.A, self.B)      # speed-independent part of the propagator build
        self._cache: OrderedDict = OrderedDict()
        self._cache_nbytes = 0
        self._pool = _TablePool(self._bal)             # the cached tables' arrays (one slot a speed bin)
        self._last = (None, None, None)                # (key, tables, ω_q) of the previous call
        self.builds = 0                                # propagator tables built (cache misses)
        self._derived: dict[str, Any] | None = None
        m = self.model
        n = m.n
        # per mode: rows [a_i·q̈ over (z, u)] for each contact i, then the valve acceleration row
        Rz = np.einsum("ik,mkr->mir", m.ca, self.A[:, n:, :])
        Ru = np.einsum("ik,mkr->mir", m.ca, self.B[:, n:, :])
        Av = self.A[:, n + m.valve_dof, :][:, None, :]
        Bv = self.B[:, n + m.valve_dof, :][:, None, :]
        self._MR = np.ascontiguousarray(np.concatenate([np.concatenate([Rz, Ru], axis=2),
                                                        np.concatenate([Av, Bv], axis=2)], axis=1))
        self._CV = np.ascontiguousarray(np.stack([m.calpha, m.cbeta, m.ck, m.cc]).astype(float))
        self._ca = np.ascontiguousarray(m.ca, dtype=float)
        self._outf = np.ascontiguousarray(m.out, dtype=float)
        self._has_tor = m.torsion is not None
        self._tor = np.zeros(10)
        self._tor_om = None
        self._tor_cache: OrderedDict = OrderedDict()   # ω_q -> the 8 step coefficients (LRU, TOR_CACHE entries)
        if self._has_tor:
            I1, ct, kt = m.torsion
            At = np.array([[[0.0, 1.0], [-kt / I1, -ct / I1]]])
            Bt = np.array([[[0.0], [-1.0 / I1]]])
            self._tor_bal = balance_modes(At, Bt)
            self._tor_work = (np.empty((1, 1, 2, 2)), np.empty((1, 1, NPOLY, 2, 1)), np.empty((1, 2, 7)),
                              np.zeros((NPOLY, 4, 7)))
            self._tor[8], self._tor[9] = kt, ct
        self._table_all = self.tables.all if self.tables.periodic else None

    @property
    def derived(self) -> dict:
        if self._derived is None:
            from .derived import derived_quantities
            self._derived = derived_quantities(self.vt)
        return self._derived

    def reconfigure(self, valvetrain=None, model=None, spacing_deg=None) -> None:
        """Change parameters, model or spacing from the next :meth:`advance`, keeping the state.

        Same model: the state vector is kept as it is (parameters act from the next step). A new
        model (different coordinates) starts from the quasi-static state of the new model at the
        current cam angle. A new spacing keeps the state and moves to the nearest node of the new grid.
        """
        vt = valvetrain if valvetrain is not None else (self._pending or {}).get("vt", self.vt)
        md = model if model is not None else (self._pending or {}).get("model", self.model_name)
        sp = spacing_deg if spacing_deg is not None else (self._pending or {}).get("spacing", self.spacing_deg)
        build_model(vt, md)            # validate now, so the caller sees the error
        if not (isinstance(sp, (int, float)) and math.isfinite(sp) and SPACING_RANGE_DEG[0] <= sp <= SPACING_RANGE_DEG[1]):
            raise SimulationError(f"spacing_deg = {sp!r} is out of range: {_RANGE_TEXT}")
        self._pending = {"vt": vt, "model": md, "spacing": sp}

    def _apply_pending(self):
        p = self._pending
        self._pending: dict[str, Any] | None = None
        old_model, old_theta = self.model_name, self._node * self.dtheta if self._z is not None else None
        self._configure(p["vt"], p["model"], p["spacing"])
        if self._z is None:
            return
        self._node = int(round(old_theta / self.dtheta))
        if p["model"] != old_model or self._z.shape[0] != 2 * self.model.n:
            self._static_at_node(self._omega)
        else:
            self._mode = self._indicator_now()

    # ------------------------------------------------------------------ state
    def _u_at(self, k: int, omega: float) -> np.ndarray:
        x, xp, g, _ = self.tables.at_nodes(k, k)
        return np.array([x[0], omega * xp[0], g[0], 1.0])

    def _indicator_now(self) -> int:
        return self.model.indicator(self._z, self._u_at(self._node, self._omega))

    def _static_at_node(self, omega: float):
        u = self._u_at(self._node, omega)
        u_static = u.copy()
        u_static[1] = 0.0
        self._z, self._mode = self.model.static_state(u_static)
        self._z = np.ascontiguousarray(self._z, dtype=float)
        self._mode = self.model.indicator(self._z, u)
        m = self.model
        self._ty = np.zeros(2)
        if m.torsion is not None:
            d, f = m.contact_values(self._z, u)
            fc = max(f[CONTACT_CAM], 0.0) if (self._mode >> CONTACT_CAM & 1) else 0.0
            _, xp, _, _ = self.tables.at_nodes(self._node, self._node)
            self._ty[0] = -(m.contact_scale * fc * xp[0]) / m.torsion[2]

    def reset(self, cam_angle: float = 0.0, cam_speed: float | None = None, time: float = 0.0) -> None:
        """Start at rest (quasi-static equilibrium) at the node at or before ``cam_angle`` [rad]."""
        if self._pending:
            self._apply_pending()
        th = float(cam_angle)
        if not math.isfinite(th):
            raise SimulationError(f"reset: cam_angle = {cam_angle!r} is not finite")
        omega = float(cam_speed) if cam_speed is not None else 1.0
        if not (math.isfinite(omega) and omega > 0):
            raise SimulationError(f"reset: cam_speed = {cam_speed!r} rad/s must be > 0")
        self._omega = omega
        self._node = int(math.floor(th / self.dtheta + 1e-9))
        self._theta_prev = th
        self._t_prev = float(time)
        self._static_at_node(omega)
        self.switches = 0
        self._landed = False
        self._t_last = None

    def reset_settled(self, cam_angle: float, cam_speed: float, time: float = 0.0, settle_tol: float = 1e-4,
                      max_revs: int = 40, min_revs: int = 2) -> dict:
        """Start at ``cam_angle`` [rad] on the periodic steady state (settled cycle) at ``cam_speed`` [rad/s].

        A running engine's valvetrain is on its settled cycle, not at rest: this is the state that
        :func:`valvetrain_twin.dynamics.batch.simulate` reaches, at the node at or before ``cam_angle``.
        The cycle is run from rest, one revolution at a time at constant speed, until the valve lift of
        two consecutive revolutions differs by less than ``settle_tol`` × peak kinematic lift
        (simulate's criterion, compared at equal cam angle) or ``max_revs`` revolutions.

        It runs on a node grid m·Δθ (a whole multiple of this stepper's node step, ≤ ``max_step_deg``:
        the step of the validated integrator) with a whole number of nodes per revolution, so that a
        fine output spacing settles at the cost of a ~0.25° grid; the settled state is periodic in cam
        angle, so it is carried to the target node modulo whole revolutions, then over the last < m
        nodes on this stepper's grid. A grid without a whole number of nodes per revolution (e.g.
        0.7° spacing) settles on the coarse grid to learn the revolutions needed, then runs that many
        on its own grid up to the target.

        Returns {"revs": revolutions run, "change_m": last revolution-to-revolution lift change [m],
        "settled": bool}. Afterwards the state, contact mode, torsion state and node are as after
        :meth:`reset`, with ``time`` [s] the stamp of ``cam_angle``.
        """
        if self._pending:
            self._apply_pending()
        th = float(cam_angle)
        om = float(cam_speed)
        if not math.isfinite(th):
            raise SimulationError(f"reset: cam_angle = {cam_angle!r} is not finite")
        if not (math.isfinite(om) and om > 0):
            raise SimulationError(f"reset: cam_speed = {cam_speed!r} rad/s must be > 0")
        k_end = int(math.floor(th / self.dtheta + 1e-9))
        step = math.radians(self.max_step_deg)
        m = max(1, int(math.floor(step / self.dtheta + 1e-9)))
        whole = _whole_nodes(TWO_PI / (m * self.dtheta))
        if whole:
            helper = self._settle_helper(m)
        else:  # a grid without whole nodes per revolution: learn the revolutions on a 0.25°-class grid
            mm = int(math.ceil(360.0 / self.max_step_deg - 1e-9))
            helper = self._settle_helper(0, TWO_PI / mm)
        nrev = _whole_nodes(TWO_PI / helper.dtheta)
        j_end = (k_end // m) if whole else 0
        info = _settle_loop(helper, j_end - max_revs * nrev, om, max(float(self.vt.event.peak_valve_lift), 1e-6),
                            settle_tol, max_revs, min_revs)
        if whole:
            j_now = helper._node
            j_goal = j_end - ((j_end - j_now) // nrev) * nrev          # ≡ j_end (mod nrev), at or after j_now
            if j_goal > j_now:
                helper.advance(j_goal * helper.dtheta, om)
            self.reset(k_end * self.dtheta, om, 0.0)
            self._node = j_end * m                                    # same cam angle modulo whole revolutions
            self._theta_prev = self._node * self.dtheta
            self._z = np.ascontiguousarray(helper.state)
            self._ty = helper._ty.copy()
            self._mode = self._indicator_now()
            if k_end > self._node:
                self.advance(k_end * self.dtheta, om)
        else:
            revs = info["revs"] + 1
            self.reset(th - revs * TWO_PI, om, 0.0)
            self.advance(th, om)
        self._omega = om
        self._theta_prev = th
        self._t_prev = float(time)
        self._t_last = None
        self._landed = False
        return info

    def _settle_helper(self, m: int, dtheta: float | None = None) -> "Stepper":
        """A stepper of the same valvetrain and model on the node grid m·Δθ (or ``dtheta``), one row a node."""
        dth = m * self.dtheta if dtheta is None else dtheta
        key = (id(self.vt), self.model_name, round(dth * 1e15))
        h = getattr(self, "_settle_cache", None)
        if h is not None and h[0] == key and h[1].vt is self.vt:
            return h[1]
        sp = math.degrees(dth)
        st = Stepper(self.vt, self.model_name, spacing_deg=sp, max_step_deg=sp * (1.0 + 1e-9),
                     speed_quantum=self.speed_quantum)
        st._special = self._special
        self._settle_cache = (key, st)
        return st

    def set_state(self, z) -> None:
        """Replace the state vector z = [q, q̇] (model coordinates, SI); the contact mode follows from it."""
        if self._z is None:
            raise SimulationError("set_state before reset: call reset() first")
        z = np.asarray(z, dtype=float)
        if z.shape != self._z.shape or not np.all(np.isfinite(z)):
            raise SimulationError(f"set_state: expected {self._z.shape[0]} finite values, got shape {z.shape}")
        self._z = np.ascontiguousarray(z.copy())
        self._mode = self._indicator_now()

    @property
    def state(self) -> np.ndarray | None:
        return None if self._z is None else self._z.copy()

    @property
    def cam_angle(self) -> float:
        """Cam angle [rad] of the internal state (last node reached)."""
        return self._node * self.dtheta

    # ------------------------------------------------------------------ stepping
    def _tables_for(self, omega: float) -> tuple:
        """(tables, ω_q) for the speed ω: ω rounded to the relative grid ``speed_quantum`` (log-spaced,
        exact when 0), tables from the LRU cache or built (numba, µs for 1dof … ~1 ms for ohc)."""
        q = self.speed_quantum
        key: float
        if q > 0:
            key = round(math.log(omega) / q)
            if key == self._last[0]:
                return self._last[1], self._last[2]
            omq = math.exp(key * q)
        else:
            key = omega
            if key == self._last[0]:
                return self._last[1], self._last[2]
            omq = omega
        cache = self._cache
        tab = cache.get(key)
        if tab is None:
            pool = self._pool
            tab = _SpeedTables(self._bal, self.dtheta / omq, pool, omq)
            if self._has_tor:                      # the torsion step at ω_q, kept with the propagators
                self._torsion_table(omq)
                pool.tor[tab.slot] = self._tor
            self.builds += 1
            cache[key] = tab
            self._cache_nbytes += tab.nbytes
            while len(cache) > 1 and (len(cache) > self.cache_size or self._cache_nbytes > self.cache_bytes):
                old = cache.popitem(last=False)[1]
                self._cache_nbytes -= old.nbytes
                pool.release(old.slot)
                if sys.getrefcount(old) > 2:       # held elsewhere (a caller's list): give it its own arrays
                    old.detach()
        else:
            cache.move_to_end(key)
        self._last = (key, tab, omq)
        return tab, omq

    def _quantise(self, omega: float) -> float:
        if self.speed_quantum <= 0:
            return omega
        q = self.speed_quantum
        return math.exp(round(math.log(omega) / q) * q)

    def advance(self, cam_angle: float, cam_speed: float, time: float | None = None) -> np.ndarray:
        """Advance to ``cam_angle`` [rad, unwrapped] at ``cam_speed`` ω [rad/s]; return the samples crossed.

        Rows: one per sample angle k·spacing in (θ_prev, θ1], columns of contract.CHANNELS, time
        linearly interpolated by angle between the previous and this call (``time`` None: from ω).
        """
        if self._z is None:
            raise SimulationError("advance before reset: call reset(cam_angle, cam_speed, time) first")
        if self._pending:
            self._apply_pending()
        th1 = float(cam_angle)
        om = float(cam_speed)
        if not math.isfinite(th1):
            raise SimulationError(f"advance: cam_angle = {cam_angle!r} is not finite")
        if not (om > 0 and math.isfinite(om)):
            raise SimulationError(f"advance: cam_speed = {cam_speed!r} rad/s must be > 0 (engine stopped? reset when it restarts)")
        th0, t0 = self._theta_prev, self._t_prev
        t1 = float(time) if time is not None else t0 + (th1 - th0) / om
        k0 = self._node
        dtheta = self.dtheta
        k1 = int(math.floor(th1 / dtheta + 1e-9))
        if th1 <= th0 or k1 <= k0:
            if th1 > th0:
                self._theta_prev, self._t_prev = th1, t1
            return np.zeros((0, N_CHANNELS))
        nsteps = k1 - k0
        if nsteps * dtheta > MAX_REVS_PER_CALL * TWO_PI:
            raise SimulationError(f"advance: cam angle jumped by {(th1 - th0) / TWO_PI:.0f} revolutions "
                                  f"in one call (> {MAX_REVS_PER_CALL})", "call reset() after a gap")
        self._omega = om
        tab, omq = self._tables_for(om)
        n_sub = self.n_sub
        n_out = k1 // n_sub - k0 // n_sub
        block = np.empty((n_out, N_CHANNELS))
        if self._table_all is not None:
            T = self._table_all
            N = T.shape[1]
        else:
            T = np.ascontiguousarray(np.stack(self.tables.at_nodes(k0, k1)))
            N = nsteps + 1
        tl = self._t_last
        one = self._one
        one[0, 0], one[1, 0], one[2, 0] = th1, om, t1
        slot = self._slot1
        slot[0] = tab.slot
        pool = self._pool
        (mode, row, nsw, landed, tl, tl_ok, node, _, _, failed, _) = run_pieces(
            self._z, self._ty, pool.Phi, pool.H, pool.E0, pool.PE, pool.h, pool.omq, pool.tor, slot,
            self._MR, self._CV, self._ca, self._outf, T, _OUT_COLS, block, 0, self._mode, N, n_sub, LMAX, dtheta,
            self.model.contact_scale, self._has_tor, self._landed, 0.0 if tl is None else tl, tl is not None,
            self._special, one[0], one[1], one[2], 0, 1, k0, th0, t0, self._table_all is not None)
        if failed >= 0 or row != n_out:
            raise SimulationError(f"model {self.model_name}: non-finite state at cam angle "
                                  f"{math.degrees(th1):.2f} deg", "check the parameters (stiffness, masses)")
        self._landed = landed
        self._t_last = tl if tl_ok else None
        self._mode = mode
        self.switches += nsw
        self._node = k1
        self._theta_prev, self._t_prev = th1, t1
        return block

    def advance_many(self, cam_angles, cam_speeds, times) -> np.ndarray:
        """Consecutive :meth:`advance` calls in one: the targets ``cam_angles`` [rad, unwrapped],
        ``cam_speeds`` [rad/s] and ``times`` [s] (equal lengths; times required), the samples of all of
        them in order. The result, the state and the propagator cache are exactly those of calling
        ``advance(cam_angles[i], cam_speeds[i], times[i])`` for each i in turn (bit for bit; tested):
        the same kernel calls, made from one numba loop over the targets
        (:func:`~valvetrain_twin.dynamics.integrator.run_pieces`, each target with its speed bin's slot of
        the table pool) instead of one Python call each.

        LiveSim feeds a crank message's pieces (2 a 1 kHz reading at 2100 rpm, 0.1°) through this:
        ~8 µs of Python and dispatch a piece saved (issue 17). Anything the loop does not cover (a
        non-periodic cam table, a non-finite or non-positive value, a jump near the per-call limit)
        goes through :meth:`advance` one by one, which raises as it does.
        """
        ths = np.asarray(cam_angles, dtype=float).ravel()
        oms = np.asarray(cam_speeds, dtype=float).ravel()
        ts = np.asarray(times, dtype=float).ravel()
        n = len(ths)
        if not (len(oms) == n and len(ts) == n):
            raise SimulationError(f"advance_many: {n} cam angles, {len(oms)} speeds and {len(ts)} times: "
                                  "give one of each per target")
        if n == 0:
            return np.zeros((0, N_CHANNELS))
        if self._z is None:
            raise SimulationError("advance before reset: call reset(cam_angle, cam_speed, time) first")
        if self._pending:
            self._apply_pending()
        th0 = self._theta_prev
        if (self._table_all is None or not (np.isfinite(ths).all() and np.isfinite(ts).all()
                                            and np.isfinite(oms).all() and (oms > 0.0).all())
                or (float(ths.max()) - th0) > 0.5 * MAX_REVS_PER_CALL * TWO_PI):
            return self._advance_each(ths, oms, ts)
        dtheta = self.dtheta
        # which targets cross a node (the others only move θ_prev on): θ_prev is the running maximum
        # and its node the highest reached (advance's test: θ1 > θ_prev and k1 > node)
        prev = np.maximum.accumulate(np.concatenate(([th0], ths)))[:-1]
        k1 = np.floor(ths / dtheta + 1e-9)
        run_it = (ths > prev) & (k1 > np.maximum.accumulate(np.concatenate(([float(self._node)], k1)))[:-1])
        if not run_it.any():
            for a, t in zip(ths.tolist(), ts.tolist()):
                if a > self._theta_prev:
                    self._theta_prev, self._t_prev = a, t
            return np.zeros((0, N_CHANNELS))
        n_sub = self.n_sub
        k_end = int(k1[run_it].max())
        block = np.empty((k_end // n_sub - self._node // n_sub, N_CHANNELS))
        # the table slot of every target: its quantised speed's (a target that crosses no node: any valid one)
        q = self.speed_quantum
        idx = np.flatnonzero(run_it).tolist()
        om_list = oms.tolist()
        slots = np.zeros(n, dtype=np.int64)   # a target that crosses no node: slot 0, never read
        pool = self._pool
        pool.pinned = True                 # no slot of this batch is reused before its kernel call
        try:
            last_key, slot = None, -1
            for i in idx:
                om = om_list[i]
                key = round(math.log(om) / q) if q > 0 else om
                if key != last_key:        # as _tables_for's own test of the previous call's key
                    slot = self._tables_for(om)[0].slot
                    last_key = key
                slots[i] = slot
            T = self._table_all
            tl = self._t_last
            (mode, row, nsw, landed, tl, tl_ok, node, th_prev, t_prev, failed, last) = run_pieces(
                self._z, self._ty, pool.Phi, pool.H, pool.E0, pool.PE, pool.h, pool.omq, pool.tor, slots,
                self._MR, self._CV, self._ca, self._outf, T, _OUT_COLS, block, 0, self._mode, T.shape[1], n_sub,
                LMAX, dtheta, self.model.contact_scale, self._has_tor, self._landed, 0.0 if tl is None else tl,
                tl is not None, self._special, ths, oms, ts, 0, n, self._node, self._theta_prev, self._t_prev, True)
        finally:
            pool.unpin()
        self.switches += nsw
        if last >= 0:
            self._omega = om_list[last]
        if failed >= 0:
            raise SimulationError(f"model {self.model_name}: non-finite state at cam angle "
                                  f"{math.degrees(ths[failed]):.2f} deg", "check the parameters (stiffness, masses)")
        self._mode, self._landed = mode, landed
        self._t_last = tl if tl_ok else None
        self._node, self._theta_prev, self._t_prev = node, th_prev, t_prev
        if row != len(block):
            raise SimulationError(f"advance_many: {row} rows written of {len(block)} (internal error)",
                                  "report it; advance() one target at a time avoids it")
        return block

    def _advance_each(self, ths, oms, ts) -> np.ndarray:
        """:meth:`advance_many` one target at a time (the general path)."""
        blocks = [self.advance(cam_angle=a, cam_speed=w, time=t) for a, w, t in zip(ths.tolist(), oms.tolist(), ts.tolist())]
        blocks = [b for b in blocks if len(b)]
        if not blocks:
            return np.zeros((0, N_CHANNELS))
        return blocks[0] if len(blocks) == 1 else np.concatenate(blocks)

    def _torsion_table(self, omega: float) -> None:
        """Exact first-order-hold step of the torsion cascade I1 φ̈ + c_t φ̇ + k_t φ = −T_load at the
        output sample step hs = spacing/ω (the shaft torque k_t·φ + c_t·φ̇ is the drive-torque channel).
        Kept per quantised speed (LRU): a crank ripple moves ω across a few bins every revolution, and a
        rebuild (~25 µs) cost more than the step of a 1 ms reading's samples."""
        hit = self._tor_cache.get(omega)
        if hit is not None:
            self._tor_cache.move_to_end(omega)
            self._tor[:8] = hit
            self._tor_om = omega
            return
        hs = math.radians(self.spacing_deg) / omega
        As, Bs, sc = self._tor_bal
        P, H, E0, T = self._tor_work           # T unused here (E0 is not needed): zeros
        build_tables(As, Bs, sc, hs, 0, T, P, H, E0)
        G1 = H[0, 0, 1, :, 0]
        G0 = H[0, 0, 0, :, 0] - G1
        t = self._tor
        t[0], t[1], t[2], t[3] = P[0, 0, 0, 0], P[0, 0, 0, 1], P[0, 0, 1, 0], P[0, 0, 1, 1]
        t[4], t[5], t[6], t[7] = G0[0], G1[0], G0[1], G1[1]
        self._tor_om = omega
        self._tor_cache[omega] = t[:8].copy()
        if len(self._tor_cache) > TOR_CACHE:
            self._tor_cache.popitem(last=False)
