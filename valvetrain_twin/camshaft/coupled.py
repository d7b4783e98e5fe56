"""Every lobe of a camshaft on one torsional chain, coupled both ways (docs/camshaft.md).

Lobe j (a valvetrain of the model registry, advanced by the exact exponential integrator of
:class:`valvetrain_twin.dynamics.Stepper`) sees the cam angle

    θ_j(t) = θ_d(t) − δ_j − φ_j(t)            [rad]

(θ_d the drive angle = crank / 2, δ_j the lobe's phase = its cylinder's crank offset / 2, φ_j the shaft
twist at the lobe), so its cam input is x_c = x(θ_j) [m] and ẋ_c = x'(θ_j)·(ω − φ̇_j) [m/s]. Its load
torque on the shaft is T_j = F_c·x'(θ_j) [N·m] (F_c the cam-side contact force [N]; power F_c·ẋ_c =
T_j·ψ̇_j). The twist follows from the chain (:mod:`.chain`) loaded by every T_j.

Coupling scheme (staggered, per coupling interval of ``coupling_samples`` output samples, h = spacing/ω):

1. predictor: the chain is advanced (exactly, first-order hold) from its state at t_n under the lobe
   torques extrapolated linearly from the last two samples, T(t_n + i h) ≈ T_n + i (T_n − T_{n−1});
2. the twist φ_j and its rate at every integrator node inside the interval are the cubic Hermite
   interpolants of the predicted chain states; each lobe is advanced over the interval with its cam
   input evaluated at θ_j (cubic Hermite of the cam table in angle, at the lobe's node spacing);
3. corrector: the chain is advanced again from t_n under the lobe torques the lobes produced (first-order
   hold between samples), which is the state carried on.

The lobes see a twist from extrapolated torques; the error of that is O(h²) in the torque, and the chain
answer to it is small when h ≪ the chain's periods (measured in test/test_camshaft.py and
docs/camshaft.md against a monolithic solve_ivp of the coupled equations).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from ..contract import CHANNEL_INDEX as C
from ..contract import N_CHANNELS
from ..dynamics.integrator import LMAX
from ..dynamics.models import CONTACT_CAM
from ..dynamics.stepper import _OUT_COLS, Stepper
from ..errors import InputError, SimulationError
from . import kernels
from .chain import TorsionChain

TWO_PI = 2.0 * math.pi
#: speed bins whose typed table lists a Camshaft keeps (live: the ripple visits a few dozen)
FAST_LISTS_CACHE = 256


@dataclass
class Lobe:
    """One lobe on the camshaft: its valvetrain (``vt``), model, phase ``offset`` [cam rad] behind
    cylinder 1's cam angle, axial ``position`` [m] and own ``inertia`` [kg·m²] (lobe + follower-side parts
    that turn with the shaft)."""
    name: str
    vt: object
    model: str = "1dof"
    offset: float = 0.0
    cylinder: int = 1
    valve: str = ""
    position: float = 0.0
    inertia: float = 0.0


class _Feed:
    """The cam input table a :class:`_LobeStepper` reads: the twisted one set for the next call, or the
    untwisted cam at the lobe's phase (``default``) for a reset."""

    def __init__(self, default):
        self.default = default
        self.k0 = None
        self.tab = None

    def at_nodes(self, k0: int, k1: int):
        t = self.tab
        if t is not None and self.k0 == k0 and t.shape[1] == k1 - k0 + 1:
            return t[0], t[1], t[2], t[3]
        t = self.default(k0, k1)
        return t[0], t[1], t[2], t[3]


class _LobeStepper(Stepper):
    """A Stepper whose cam input comes from a :class:`_Feed` (the twisted cam angle of its lobe) and whose
    own one-way torsion cascade (ohc) is off: the camshaft chain replaces it."""

    def __init__(self, vt, model, spacing_deg, max_step_deg, feed):
        self._feed = feed
        super().__init__(vt, model, spacing_deg, max_step_deg=max_step_deg, speed_quantum=0.0)

    def _configure(self, vt, model, spacing_deg):
        super()._configure(vt, model, spacing_deg)
        self.tables = self._feed
        self._table_all = None
        self._has_tor = False


@dataclass
class CamBlock:
    """Samples of one :meth:`Camshaft.advance`: ``theta`` drive angle [rad] (n,), ``lobes`` (L, n,
    N_CHANNELS) per-lobe channels (cam_angle = the lobe's own untwisted angle θ_d − δ_j, drive_torque =
    the lobe torque T_j), ``twist`` (L, n) [rad], ``twist_rate`` (L, n) [rad/s], ``drive_torque`` (n,)
    [N·m] delivered by the drive to the whole shaft."""
    theta: np.ndarray
    lobes: np.ndarray
    twist: np.ndarray
    twist_rate: np.ndarray
    drive_torque: np.ndarray


class Camshaft:
    """The coupled camshaft: lobes + torsional chain (or a rigid shaft when ``chain`` is None).

    ``feedback`` False: the twist is computed but the lobes see the drive angle (one-way cascade, the
    single-lobe twin's behaviour), for comparison. ``coupling_samples``: output samples per coupling
    interval (1 = couple at every sample).
    """

    def __init__(self, lobes: list[Lobe], chain: TorsionChain | None, spacing_deg: float = 0.25,
                 max_step_deg: float = 0.25, coupling_samples: int = 1, feedback: bool = True, fast: bool = True,
                 stacked: bool | None = None):
        self.fast = bool(fast)
        #: the kernel's lobe inputs as stacked arrays when the lobes allow it (None / True), or as numba typed
        #: lists (False: the form before; the same samples, test/test_camshaft.py)
        self.stacked = stacked
        self._fl_cache: OrderedDict = OrderedDict()
        self._fl_last: tuple = (None, None)
        self._pool_clear()
        self._zs = None
        if not lobes:
            raise InputError("camshaft: no lobes given")
        if chain is not None and chain.n != len(lobes):
            raise SimulationError(f"camshaft: chain has {chain.n} nodes for {len(lobes)} lobes")
        self.lobes = list(lobes)
        self.chain = chain
        self.feedback = bool(feedback) and chain is not None
        self.coupling_samples = int(coupling_samples)
        if self.coupling_samples < 1:
            raise InputError(f"coupling_samples = {coupling_samples}: must be >= 1")
        L = len(lobes)
        self.n_lobes = L
        self.offsets = np.array([lb.offset for lb in lobes], dtype=float)
        # per distinct valvetrain: periodic cam table at the node spacing (x, x', x'', gas)
        self.steppers: list[_LobeStepper] = []
        vts, vidx = [], []
        for lb in lobes:
            for i, v in enumerate(vts):
                if v is lb.vt:
                    vidx.append(i)
                    break
            else:
                vts.append(lb.vt)
                vidx.append(len(vts) - 1)
        self.vidx = np.array(vidx)
        for j, lb in enumerate(lobes):
            feed = _Feed(lambda k0, k1, j=j: self._untwisted(j, k0, k1))
            self.steppers.append(_LobeStepper(lb.vt, lb.model, spacing_deg, max_step_deg, feed))
        st0 = self.steppers[0]
        self.dtheta = st0.dtheta
        self.n_sub = st0.n_sub
        self.spacing = math.radians(st0.spacing_deg)
        ngrid = TWO_PI / self.dtheta
        self.ngrid = int(round(ngrid))
        if abs(ngrid - self.ngrid) > 1e-6 * ngrid:
            raise InputError(f"camshaft: spacing {st0.spacing_deg:g} cam deg (integrator nodes every "
                             f"{math.degrees(self.dtheta):g} deg) does not divide 360 deg",
                             "choose a spacing that divides 360 (e.g. 0.1, 0.25, 0.5)")
        th = np.arange(self.ngrid) * self.dtheta
        tabs = []
        for v in vts:
            k = v.event.cam(th)
            g = v.gas.force(th, v.event.open_angle) if v.gas is not None else np.zeros_like(th)
            tabs.append(np.stack([k.lift, k.velocity, k.acceleration, g]))
        self.tabs = np.ascontiguousarray(np.array(tabs))           # (V, 4, ngrid)
        self.ratio = np.array([v.event.rocker_ratio for v in vts])[self.vidx]
        self.lash = np.array([v.event.lash for v in vts])[self.vidx]
        self._y = None
        if chain is not None:
            dr = chain.drive_rows
            self._kd = np.array([chain.k[i] for i, _ in dr], dtype=float)
            self._cd = np.array([chain.c[i] for i, _ in dr], dtype=float)
            self._jd = np.array([j for _, j in dr], dtype=np.int64)

    # ------------------------------------------------------------------ cam lookup
    def _cam(self, theta: np.ndarray, sel=None):
        """(x, x') [m, m/rad] of the lobes ``sel`` (all) at cam angles ``theta`` (L, n): cubic Hermite in
        angle of the node tables (exact at the nodes)."""
        vv, i, i1, f = self._grid(theta, sel)
        T = self.tabs
        x0, x1 = T[vv, 0, i], T[vv, 0, i1]
        p0, p1 = T[vv, 1, i], T[vv, 1, i1]
        a0, a1 = T[vv, 2, i], T[vv, 2, i1]
        f2 = f * f
        g = 1.0 - f
        g2 = g * g
        h00 = (1.0 + 2.0 * f) * g2
        h10 = f * g2 * self.dtheta
        h01 = f2 * (3.0 - 2.0 * f)
        h11 = f2 * (f - 1.0) * self.dtheta
        return h00 * x0 + h10 * p0 + h01 * x1 + h11 * p1, h00 * p0 + h10 * a0 + h01 * p1 + h11 * a1

    def _gas(self, theta: np.ndarray, sel=None):
        """Gas force [N] of the lobes ``sel`` (all) at cam angles ``theta``: linear between the nodes."""
        vv, i, i1, f = self._grid(theta, sel)
        T = self.tabs
        return (1.0 - f) * T[vv, 3, i] + f * T[vv, 3, i1]

    def _grid(self, theta: np.ndarray, sel=None):
        """(valvetrain rows, node index, next node index (wrapped), fraction) of cam angles ``theta``."""
        v = self.vidx if sel is None else self.vidx[sel]
        s = theta / self.dtheta
        i = np.floor(s)
        f = s - i
        i = i.astype(np.int64) % self.ngrid
        i1 = i + 1
        i1[i1 == self.ngrid] = 0
        return (v[:, None] if theta.ndim == 2 else v), i, i1, f

    def _table(self, nodes: np.ndarray, phi: np.ndarray, phid: np.ndarray, omega: float) -> np.ndarray:
        """(L, 4, n) cam input rows [x, x'(1 − φ̇/ω), gas, kinematic lift] at drive-angle nodes."""
        th_local = nodes[None, :] - self.offsets[:, None]
        x, xp = self._cam(th_local - phi)
        g = self._gas(th_local)
        kin = np.maximum(self.ratio[:, None] * x - self.lash[:, None], 0.0)
        out = np.empty((self.n_lobes, 4, nodes.size))
        out[:, 0] = x
        out[:, 1] = xp * (1.0 - phid / omega)
        out[:, 2] = g
        out[:, 3] = kin
        return out

    def _untwisted(self, j: int, k0: int, k1: int) -> np.ndarray:
        nodes = np.arange(k0, k1 + 1) * self.dtheta
        phi = np.zeros((1, nodes.size)) + (self._phi_reset[j] if self._y is not None and self.feedback else 0.0)
        th_local = nodes[None, :] - self.offsets[j]
        x, xp = self._cam(th_local - phi, sel=[j])
        g = self._gas(th_local, sel=[j])
        kin = np.maximum(self.ratio[j] * x - self.lash[j], 0.0)
        return np.concatenate([x, xp, g, kin], axis=0)

    # ------------------------------------------------------------------ state
    def _lobe_torques_static(self, omega: float) -> np.ndarray:
        T = np.zeros(self.n_lobes)
        for j, st in enumerate(self.steppers):
            m = st.model
            u = st._u_at(st._node, omega)
            _, f = m.contact_values(st._z, u)
            if st._mode >> CONTACT_CAM & 1 and f[CONTACT_CAM] > 0:
                nodes = np.array([st._node * self.dtheta])
                _, xp = self._cam(nodes[None, :] - self.offsets[j] - self._phi_reset[j], sel=[j])
                T[j] = m.contact_scale * f[CONTACT_CAM] * float(xp[0, 0])
        return T

    def reset(self, theta: float, omega: float) -> None:
        """Start at rest (quasi-static, twist under the static lobe torques) at the sample node at or before
        drive angle ``theta`` [rad], drive speed ``omega`` [rad/s]."""
        k = int(math.floor(theta / self.spacing + 1e-9)) * self.n_sub
        th = k * self.dtheta
        self._omega = float(omega)
        L = self.n_lobes
        self._phi_reset = np.zeros(L)
        self._y = np.zeros(2 * L) if self.chain is not None else None
        for _ in range(4 if self.chain is not None else 1):   # static twist under static torques (fixed point)
            for st in self.steppers:
                st._feed.tab = None
                st.reset(th, omega, 0.0)
            T = self._lobe_torques_static(omega)
            if self.chain is None:
                break
            phi = self.chain.static_twist(T)
            self._y[:L] = phi
            if self.feedback:
                self._phi_reset = phi.copy()
        self._T = T.copy()
        self._Tprev = T.copy()
        self._node = k
        self._theta = th

    @property
    def state(self) -> dict:
        return {"node": self._node, "chain": None if self._y is None else self._y.copy(),
                "lobes": [st.state for st in self.steppers]}

    # ------------------------------------------------------------------ stepping
    def _begin(self, theta: float, omega: float, alpha: float) -> tuple[int, float]:
        """Check a call's input; (the last integrator node to reach, ω); the drive's inertia torque set."""
        if self._y is None and self.chain is not None:
            raise SimulationError("camshaft: advance before reset")
        om = float(omega)
        if not (math.isfinite(om) and om > 0):
            raise SimulationError(f"camshaft: drive speed {omega!r} rad/s must be > 0")
        k_end = int(math.floor(theta / self.spacing + 1e-9)) * self.n_sub
        if not math.isfinite(alpha):
            raise SimulationError(f"camshaft: drive acceleration {alpha!r} rad/s² is not finite")
        self._e = self.chain.J * float(alpha) if self.chain is not None else np.zeros(self.n_lobes)
        return k_end, om

    def advance_rows(self, theta: float, omega: float, alpha: float, width: int,
                     direct: bool = True) -> tuple[np.ndarray, CamBlock]:
        """:meth:`advance`, the samples written straight into flat rows: ``(rows (n, L, width), block)``,
        rows[:, j, :N_CHANNELS] lobe j's channels and the next two columns its twist [rad] and twist rate
        [rad/s] (the rest zeros, for the caller), ``block`` the drive angles and drive torque (its lobe arrays
        views of ``rows``). The same numbers as :meth:`advance`: the kernel writes them where they go instead
        of into per-lobe arrays transposed after (~20 µs a live call of 12 lobes); ``direct`` False, or
        ``fast`` False: built from :meth:`advance` (the form before, kept as the reference)."""
        if width < N_CHANNELS + 2:
            raise InputError(f"advance_rows: width {width} < {N_CHANNELS + 2}")
        if not (self.fast and direct):
            b = self.advance(theta, omega, alpha)
            rows = np.zeros((b.theta.size, self.n_lobes, width))
            rows[:, :, :N_CHANNELS] = b.lobes.transpose(1, 0, 2)
            rows[:, :, N_CHANNELS] = b.twist.T
            rows[:, :, N_CHANNELS + 1] = b.twist_rate.T
            return rows, b
        k_end, om = self._begin(theta, omega, alpha)
        rows = np.zeros((max(0, (k_end - self._node) // self.n_sub), self.n_lobes, width))
        return rows, self._advance_fast(k_end, om, rows)

    def advance(self, theta: float, omega: float, alpha: float = 0.0) -> CamBlock:
        """Advance to drive angle ``theta`` [rad] at drive speed ``omega`` [rad/s]; the samples crossed (at
        every spacing of drive angle). ``alpha`` [rad/s²]: the drive's angular acceleration θ̈_d over the
        call; the chain feels its inertia torque J·θ̈_d (a crank speed ripple), the lobes run at the
        constant ``omega`` within the call (the Stepper's convention)."""
        k_end, om = self._begin(theta, omega, alpha)
        if self.fast:
            return self._advance_fast(k_end, om)
        L = self.n_lobes
        blocks, thetas, tw, twd, tq = [], [], [], [], []
        h = self.spacing / om
        chain = self.chain
        if chain is not None:   # at the lobes' quantised speed, as the kernel path (_advance_fast)
            Phi, G0, G1 = chain.step_matrices(self.spacing / self.steppers[0]._tables_for(om)[1])
        ns = self.n_sub
        tabs, vidx, offs, ratio, lash = self.tabs, self.vidx, self.offsets, self.ratio, self.lash
        cf = C["contact_force"]
        while self._node < k_end:
            m = min(self.coupling_samples, (k_end - self._node) // ns)
            k0 = self._node
            k1 = k0 + m * ns
            nn = m * ns + 1
            y0 = self._y
            phi = np.zeros((L, nn))
            phid = np.zeros((L, nn))
            if chain is not None and self.feedback:
                # 1.-2. predictor and the twist at the integrator nodes
                kernels.predict(Phi, G0, G1, y0, self._T, self._Tprev, self._e, m, ns, h, np.empty((m + 1, 2 * L)), phi,
                                phid)
            tab = np.empty((L, 4, nn))
            kernels.twisted_table(tabs, vidx, offs, ratio, lash, k0, self.dtheta, self.ngrid, phi, phid, om, tab)
            th_end = k1 * self.dtheta
            rows = np.empty((L, m, N_CHANNELS))
            for j, st in enumerate(self.steppers):
                fd = st._feed
                fd.k0 = k0
                fd.tab = tab[j]
                b = st.advance(th_end, om)
                fd.tab = None
                if b.shape[0] != m:
                    raise SimulationError(f"camshaft: lobe {self.lobes[j].name} returned {b.shape[0]} samples, "
                                          f"expected {m}")
                rows[j] = b
            # lobe torques at the samples: F_c · x'(θ_j) (the lever without the speed factor)
            samp = ns * np.arange(1, m + 1)
            Ts = np.ascontiguousarray(rows[:, :, cf] * (tab[:, 1, samp] / (1.0 - phid[:, samp] / om)))   # (L, m)
            # 3. corrector: the chain under the lobes' torques
            Yc = np.zeros((m, 2 * L))
            dq = np.empty(m)
            if chain is not None:
                kernels.correct(Phi, G0, G1, y0, self._T, Ts, self._e, self._kd, self._cd, self._jd, Yc, dq)
                self._y = Yc[-1].copy()
            else:
                dq[:] = Ts.sum(axis=0)
            self._Tprev = self._T if m == 1 else Ts[:, -2].copy()
            self._T = Ts[:, -1].copy()
            rows[:, :, C["drive_torque"]] = Ts
            rows[:, :, C["cam_angle"]] -= offs[:, None]
            blocks.append(rows)
            thetas.append((k0 + samp) * self.dtheta)
            tw.append(Yc[:, :L].T)
            twd.append(Yc[:, L:].T)
            tq.append(dq)
            self._node = k1
        if not blocks:
            e = np.zeros((L, 0))
            return CamBlock(np.zeros(0), np.zeros((L, 0, N_CHANNELS)), e, e, np.zeros(0))
        return CamBlock(np.concatenate(thetas), np.concatenate(blocks, axis=1), np.concatenate(tw, axis=1),
                        np.concatenate(twd, axis=1), np.concatenate(tq))


    def _fast_setup(self) -> None:
        """Once per camshaft: the speed-independent kernel inputs of every lobe and whether they can be
        handed to the kernel as stacked arrays (every lobe's arrays of the same shapes: one model of one
        state dimension, as in the shipped files) instead of numba typed lists; ``stacked`` False (mixed
        models) keeps the typed lists. The same kernel source runs either way (numba compiles one instance
        per argument types; a lobe's ``PHI[j]`` is a C-contiguous array in both), so the samples are the same
        to the bit (test/test_camshaft.py)."""
        S = self.steppers
        shapes = {tuple(getattr(st, a).shape for a in ("_MR", "_CV", "_ca", "_outf", "_z", "_ty")) for st in S}
        self._stacked = self.stacked is not False and len(shapes) == 1 and all(st._z is not None for st in S)
        if self._stacked:
            self._fl_const = [np.ascontiguousarray(np.stack([getattr(st, a) for st in S]))
                              for a in ("_MR", "_CV", "_ca", "_outf")]
        else:
            List = _typed_list()
            const = [List() for _ in range(4)]
            for st in S:
                for lst, a in zip(const, (st._MR, st._CV, st._ca, st._outf)):
                    lst.append(a)
            self._fl_const = const
        self._cscale = np.array([st.model.contact_scale for st in S], dtype=float)
        L = self.n_lobes
        if self.chain is None:
            self._kd = self._cd = np.zeros(0)
            self._jd = np.zeros(0, dtype=np.int64)
            self._nochain = (np.zeros((2 * L, 2 * L)), np.zeros((2 * L, L)), np.zeros((2 * L, L)))
        self._tor0 = np.zeros(10)       # the lobes' own torsion cascade is off: read, never written
        self._zs = None
        # lobes whose propagator tables are the same (one valvetrain object, one model, the same node step and
        # the same speed-independent matrices): a new speed bin builds each once (12 lobes: 2 builds, not 12)
        src: list[int] = []
        for j, st in enumerate(S):
            for i in range(j):
                o = S[i]
                if (self.lobes[i].vt is self.lobes[j].vt and o.model_name == st.model_name and o.dtheta == st.dtheta
                        and all(np.array_equal(a, b) for a, b in zip(o._bal, st._bal))):
                    src.append(src[i])
                    break
            else:
                src.append(j)
        self._tab_src = src

    def _fast_lists(self, om: float):
        """The kernel inputs at speed ω [rad/s] (the lobes' quantised speed): (PHI, HH, E0S, PES) of every lobe's
        propagator tables (stacked arrays, or typed lists, see :meth:`_fast_setup`), ω_q the speed they are
        for [rad/s], and the chain's step (Φ, Γ0, Γ1) at h = spacing/ω_q (as the single valve's torsion
        cascade, Stepper._torsion_table; an expm of the 4L × 4L augmented matrix, ~0.4 ms at 12 lobes).

        Kept per speed (an LRU of ``FAST_LISTS_CACHE`` in ``_fl_cache``): live, the crank's firing-order
        ripple moves ω across a few dozen speed bins every revolution, and asking 12 lobes' caches for their
        tables and building the lists anew at each bin change was a third of sim_node's time; a hit is one
        dict lookup. The arrays are copies of the tables (stacked) or hold them (lists), so what a lobe's own
        cache evicts does not matter (it would build the same table again)."""
        if om == self._fl_last[0]:
            return self._fl_last[1]
        cache = self._fl_cache
        hit = cache.get(om)
        if hit is not None:
            cache.move_to_end(om)
        else:
            built: dict = {}
            for i in self._tab_src:        # each distinct table set once (the lobes' steppers: speed_quantum 0)
                if i not in built:
                    built[i] = self.steppers[i]._tables_for(om)
            tabs = [built[i][0] for i in self._tab_src]
            omq = built[self._tab_src[0]][1]
            names = ("Phi", "H", "E0", "PE")
            if self._stacked and len({tuple(getattr(t, a).shape for a in names) for t in tabs}) == 1:
                arrs = [np.ascontiguousarray(np.stack([getattr(t, a) for t in tabs])) for a in names]
            else:
                if self._stacked:     # tables of different shapes: the typed lists of everything (not expected)
                    self.stacked = False
                    self._fast_setup()
                    self._fl_cache.clear()
                    self._pool_clear()
                    return self._fast_lists(om)
                List = _typed_list()
                arrs = [List() for _ in range(4)]
                for t in tabs:
                    for lst, a in zip(arrs, names):
                        lst.append(getattr(t, a))
            step = self.chain.step_matrices(self.spacing / omq) if self.chain is not None else self._nochain
            hit = (tuple(arrs), omq, step, tabs)      # the tables held: a list refers to them
            cache[om] = hit
            while len(cache) > FAST_LISTS_CACHE:
                gone, _ = cache.popitem(last=False)
                slot = self._slots.pop(gone, None)     # its slot in the one-call pool: free after this call
                if slot is not None:
                    self._freed_slots.append(slot)
        self._fl_last = (om, hit)
        return hit

    def _fast_state(self):
        """The lobe states (z, torsion state) as the kernel takes them, sharing the steppers' memory (the
        kernel updates them in place): stacked (L, m) arrays whose rows become the steppers' ``_z`` / ``_ty``,
        or typed lists of the steppers' arrays. Rebuilt when a stepper holds other arrays than these (a reset
        or set_state replaces them)."""
        zs = self._zs
        S = self.steppers
        if zs is not None and all(st._z is z and st._ty is ty for st, z, ty in zip(S, zs[2], zs[3])):
            return zs[0], zs[1]
        if self._stacked:
            Z = np.ascontiguousarray(np.stack([st._z for st in S]))
            TY = np.ascontiguousarray(np.stack([st._ty for st in S]))
            zv, tv = list(Z), list(TY)
            for st, z, ty in zip(S, zv, tv):
                st._z, st._ty = z, ty
        else:
            List = _typed_list()
            Z, TY = List(), List()
            for st in S:
                Z.append(st._z)
                TY.append(st._ty)
            zv, tv = [st._z for st in S], [st._ty for st in S]
        self._zs = (Z, TY, zv, tv)       # the arrays held: their ids stay theirs
        return Z, TY

    def _advance_fast(self, k_end: int, om: float, out: np.ndarray | None = None) -> CamBlock | None:
        """The samples up to node ``k_end`` at speed ``om`` through the coupled kernel. ``out`` None: a
        :class:`CamBlock`; else ``out`` (nsamp, L, C ≥ N_CHANNELS + 2) gets the lobes' channels in its first
        N_CHANNELS columns and the twist and its rate in the next two, written by the kernel in place (the
        flat rows of :class:`valvetrain_twin.live_camshaft.CamshaftStepper`), and the drive torque and the
        sample angles are returned in a CamBlock whose ``lobes``, ``twist``, ``twist_rate`` are views of
        ``out``."""
        nsamp = max(0, (k_end - self._node) // self.n_sub)
        return self._run_fast(np.array([nsamp], dtype=np.int64), None, om, out)

    def advance_rows_many(self, thetas, omegas, alphas, width: int) -> tuple[np.ndarray, CamBlock] | None:
        """:meth:`advance_rows` for consecutive targets in one kernel call (:func:`.kernels.run_coupled_many`):
        piece p to drive angle ``thetas[p]`` [rad] at ``omegas[p]`` [rad/s] under the drive acceleration
        ``alphas[p]`` [rad/s²]. The rows, the block and the state are those of calling
        ``advance_rows(thetas[p], omegas[p], alphas[p], width)`` for each p in turn, to the bit (tested);
        returns (rows of all pieces, block), the samples of each piece in ``self.last_run_counts``. None
        (nothing run) when the one-call path does not apply: the fast path off, or lobes of different
        models (typed lists)."""
        if width < N_CHANNELS + 2:
            raise InputError(f"advance_rows: width {width} < {N_CHANNELS + 2}")
        P = len(thetas)
        if not self.fast:
            return None
        if not hasattr(self, "_stacked"):
            self._fast_setup()
        if not self._stacked:
            return None
        ns = self.n_sub
        L = self.n_lobes
        node = self._node
        self._free_slots.extend(self._freed_slots)
        self._freed_slots.clear()
        NS = np.zeros(P, dtype=np.int64)
        E = np.zeros((P, L))
        OM = np.zeros(P)
        SL = np.zeros(P, dtype=np.int64)
        for p in range(P):
            k_end, om = self._begin(thetas[p], omegas[p], alphas[p])   # a call's checks, its J·θ̈_d in self._e
            m = max(0, (k_end - node) // ns)
            NS[p], OM[p] = m, om
            E[p] = self._e
            if m:
                SL[p] = self._pool_slot(om)
            node += m * ns
        if not self._stacked:        # a bin's tables of another shape turned the typed lists on (not expected)
            return None
        self.last_run_counts = NS
        rows = np.zeros((int(NS.sum()), L, width))
        return rows, self._run_fast(NS, E, 0.0, rows, OM, SL)

    def _pool_clear(self) -> None:
        self._slots: dict = {}
        self._free_slots: list = []
        #: slots of bins the LRU dropped: taken again from the next one-call only, never within the call that
        #: dropped them (an earlier piece of that call may read the bin; :meth:`_fast_lists`'s repeat hit does
        #: not move a bin to the LRU's end)
        self._freed_slots: list = []
        self._pool: list | None = None

    def _pool_slot(self, om: float) -> int:
        """The slot of speed ``om``'s kernel inputs (:meth:`_fast_lists`) in the pool the one-call kernel
        reads (typed lists of the stacked tables and chain steps, one slot a cached speed bin; a bin the LRU
        drops frees its slot for a new bin of a later call): no table is copied, a hit is two dict lookups."""
        (PHI, HH, E0S, PES), _omq, step, _ = self._fast_lists(om)
        slot = self._slots.get(om)
        if slot is not None:
            return slot
        arrs = (PHI, HH, E0S, PES) + tuple(step)
        if self._pool is None:
            List = _typed_list()
            self._pool = [List() for _ in arrs]
        if self._free_slots:
            slot = self._free_slots.pop()
            for lst, a in zip(self._pool, arrs):
                lst[slot] = a
        else:
            slot = len(self._pool[0])
            for lst, a in zip(self._pool, arrs):
                lst.append(a)
        self._slots[om] = slot
        return slot

    def _run_fast(self, NS: np.ndarray, E: np.ndarray | None, om: float, out: np.ndarray | None = None,
                  OM: np.ndarray | None = None, SL: np.ndarray | None = None) -> CamBlock:
        """The kernel call of :meth:`_advance_fast` (``E`` None: one piece of ``NS[0]`` samples at ``om``
        under ``self._e``, :func:`.kernels.run_coupled`) or of :meth:`advance_rows_many` (pieces ``NS`` at
        speeds ``OM`` with the pool's slots ``SL``, under the inertia torques ``E``,
        :func:`.kernels.run_coupled_many`), and the lobes' state written back."""
        L = self.n_lobes
        ns = self.n_sub
        nsamp = int(NS.sum())
        if out is None:
            lobes_out = np.zeros((L, nsamp, N_CHANNELS))
            tw, twd = np.zeros((L, nsamp)), np.zeros((L, nsamp))
        else:
            lobes_out = out[:nsamp, :, :N_CHANNELS].transpose(1, 0, 2)
            tw, twd = out[:nsamp, :, N_CHANNELS].T, out[:nsamp, :, N_CHANNELS + 1].T
        dq, th = np.zeros(nsamp), np.zeros(nsamp)
        if nsamp == 0:
            return CamBlock(th, lobes_out, tw, twd, dq)
        if not hasattr(self, "_stacked"):
            self._fast_setup()
        MRS, CVS, CAS, OUTFS = self._fl_const
        Z, TY = self._fast_state()
        S = self.steppers
        modes = np.array([st._mode for st in S], dtype=np.int64)
        landed = np.array([1 if st._landed else 0 for st in S], dtype=np.int64)
        sw = np.zeros(L, dtype=np.int64)
        y = self._y if self.chain is not None else np.zeros(2 * L)
        t0 = S[0]._t_prev
        if E is None:
            (PHI, HH, E0S, PES), omq, (Phi, G0, G1), _ = self._fast_lists(om)
            err = kernels.run_coupled(
                Z, TY, PHI, HH, E0S, PES, MRS, CVS, CAS, OUTFS, self._tor0, modes, landed, self._cscale, sw, LMAX,
                self.tabs, self.vidx, self.offsets, self.ratio, self.lash, self.dtheta, self.ngrid, Phi, G0, G1, y,
                self._T, self._Tprev, self._e, self._kd, self._cd, self._jd, self.chain is not None, self.feedback,
                self._node, nsamp, self.coupling_samples, ns, om, t0, _OUT_COLS, C["contact_force"],
                C["drive_torque"], C["cam_angle"], lobes_out, tw, twd, dq, th)
        else:
            PHIL, HHL, E0L, PEL, PhiL, G0L, G1L = self._pool
            err = kernels.run_coupled_many(
                Z, TY, PHIL, HHL, E0L, PEL, MRS, CVS, CAS, OUTFS, self._tor0, modes, landed, self._cscale, sw,
                LMAX, self.tabs, self.vidx, self.offsets, self.ratio, self.lash, self.dtheta, self.ngrid, PhiL, G0L,
                G1L, SL, y, self._T, self._Tprev, E, self._kd, self._cd, self._jd, self.chain is not None,
                self.feedback, self._node, NS, OM, self.coupling_samples, ns, t0, _OUT_COLS, C["contact_force"],
                C["drive_torque"], C["cam_angle"], lobes_out, tw, twd, dq, th)
        if err:
            raise SimulationError(f"camshaft: lobe {self.lobes[err - 1].name}: non-finite state",
                                  "check the parameters (stiffness, masses)")
        # the node and time where the last piece ended, by the arithmetic of one call after another
        k1, t1 = self._node, t0
        for m, w in zip(NS.tolist(), [om] if OM is None else OM.tolist()):
            if m > 0:
                t1 = t1 + (m * ns) * self.dtheta / w
                k1 += m * ns
                om = w
        th1 = k1 * self.dtheta
        for st, md, ld, s in zip(S, modes.tolist(), landed.tolist(), sw.tolist()):
            # st._z: updated in place (the same memory)
            st._mode = md
            st._landed = ld != 0
            if s:
                st.switches += s
            st._node = k1
            st._theta_prev = th1
            st._t_prev = t1
            st._omega = om
        self._node = k1
        return CamBlock(th, lobes_out, tw, twd, dq)

_LIST = None


def _typed_list():
    """numba.typed.List, looked up once: ``from numba.typed import List`` goes through numba.typed's module
    ``__getattr__`` and importlib at every execution (~25 µs; twice per live call of :meth:`Camshaft.advance`)."""
    global _LIST
    if _LIST is None:
        from numba.typed import List

        _LIST = List
    return _LIST


def concat_blocks(blocks: list[CamBlock]) -> CamBlock:
    return CamBlock(np.concatenate([b.theta for b in blocks]), np.concatenate([b.lobes for b in blocks], axis=1),
                    np.concatenate([b.twist for b in blocks], axis=1),
                    np.concatenate([b.twist_rate for b in blocks], axis=1),
                    np.concatenate([b.drive_torque for b in blocks]))


@dataclass
class CamshaftResult:
    rpm: float
    block: CamBlock
    lobes: list
    cycles_run: int
    settled: bool
    settle_change_m: float     # relative: largest lift change / peak kinematic lift of the last settling revolution
    eigenfrequencies_hz: list = field(default_factory=list)


def simulate_camshaft(cam: Camshaft, rpm: float, cycles: int = 1, max_settle_cycles: int = 40,
                      settle_tol: float = 1e-4) -> CamshaftResult:
    """Run the camshaft at constant engine speed ``rpm`` from rest at drive angle 0 until every lobe's
    valve lift repeats from one cam revolution to the next within ``settle_tol`` × its peak kinematic lift
    (the criterion of :func:`valvetrain_twin.dynamics.simulate`), then return ``cycles`` revolutions."""
    from ..units import engine_rpm_to_cam_rad_s

    w = engine_rpm_to_cam_rad_s(rpm)
    cam.reset(0.0, w)
    peak = np.array([max(float(lb.vt.event.peak_valve_lift), 1e-6) for lb in cam.lobes])
    prev = None
    change = math.inf
    settled = False
    k = 0
    li = C["valve_lift"]
    while k < max_settle_cycles:
        b = cam.advance(TWO_PI * (k + 1), w)
        k += 1
        lift = b.lobes[:, :, li]
        if prev is not None and prev.shape == lift.shape:
            rel = (np.abs(lift - prev).max(axis=1) / peak).max()
            change = float(rel)
            if rel < settle_tol:
                settled = True
                break
        prev = lift
    out = concat_blocks([cam.advance(TWO_PI * (k + j + 1), w) for j in range(cycles)])
    eig = cam.chain.eigenfrequencies_hz().tolist() if cam.chain is not None else []
    return CamshaftResult(float(rpm), out, cam.lobes, k + cycles, settled, change, eig)
