"""The whole camshaft behind ``sim_node`` in camshaft mode (issue 16 §2), without ROS.

:class:`CamshaftStepper` gives the coupled :class:`valvetrain_twin.camshaft.Camshaft` the interface of
:class:`valvetrain_twin.dynamics.Stepper` that :class:`valvetrain_twin.live_sim.LiveSim` drives
(``reset``, ``reset_settled``, ``advance(cam_angle, cam_speed, time)``, ``reconfigure``), so the crank
input guard, the angle tracking, the continuity rule (every accepted reading integrated through, in
pieces along the Hermite curve) and the settled restarts are LiveSim's own, not a copy.

Its rows are *flat*: one row per sample, L lobes × C channels (:data:`CAMSHAFT_CHANNELS`) side by side,
so that LiveSim and :class:`valvetrain_twin.sim_config.BlockBatcher` handle them unchanged (a row with a
non-finite value anywhere is dropped whole). :func:`lobe_major` turns a block of such rows into the
(L, n, C) array of the ``camshaft/samples`` contract (lobe, sample, channel; docs/interfaces.md).

Per lobe channel conventions (those of :class:`~valvetrain_twin.camshaft.CamBlock`): ``cam_angle`` is the
lobe's own untwisted cam angle θ_d − δ_j [rad] (0 = its cylinder's firing TDC, so a monitor event's cam
angle is in that cylinder's cycle), ``drive_torque`` the lobe's load torque T_j on the shaft [N·m];
added: ``shaft_twist`` φ_j [rad], ``shaft_twist_rate`` φ̇_j [rad/s] and ``shaft_drive_torque`` [N·m], the
torque the drive delivers to the whole shaft (the same in every lobe's row).

Speed: the lobes' propagators are built per speed; the firing-order ripple makes every crank reading a new
speed, so ω is rounded to the relative grid ``speed_quantum`` (as :class:`Stepper`'s, log-spaced,
default 1e-3) before it reaches the camshaft; sample times are then re-interpolated by angle between the
calls (the Stepper's convention), and the ``cam_speed`` channel is the speed given. The drive's angular
acceleration θ̈_d [rad/s²] for the chain's inertia term J·θ̈_d is the change of the given speed between two
calls over their time step (0 after a reset).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .contract import CAMSHAFT_CHANNELS, CHANNEL_INDEX, N_CHANNELS
from .errors import ConfigError, SimulationError
from .units import DEG

TWO_PI = 2.0 * math.pi
#: the three shaft channels appended to every lobe's CHANNELS
_TW, _TWR, _SDT = N_CHANNELS, N_CHANNELS + 1, N_CHANNELS + 2
N_CAM_CHANNELS = len(CAMSHAFT_CHANNELS)


def auto_coupling_samples(spacing_deg: float, interval_deg: float = 1.0) -> int:
    """Output samples per coupling interval so that the interval is at most ``interval_deg`` cam degrees
    (≥ 1). 1° = 4 samples at 0.25°: 55 nm lift error against the monolithic reference at 2100 rpm
    (docs/camshaft.md, 15 nm at every sample) for half the cost."""
    return max(1, int(math.floor(interval_deg / spacing_deg + 1e-9)))


class CamshaftStepper:
    """A :class:`~valvetrain_twin.camshaft.Camshaft` with the Stepper interface LiveSim drives (module doc)."""

    model_name = "camshaft"

    def __init__(self, cam, speed_quantum: float = 1e-3, direct_rows: bool = True):
        self.cam = cam
        #: the kernel writes the flat rows itself (Camshaft.advance_rows); False: the per-lobe block
        #: transposed into them (the form before; the same samples, test/test_camshaft.py)
        self.direct_rows = bool(direct_rows)
        self.speed_quantum = float(speed_quantum)
        self.lobe_names = [lb.name for lb in cam.lobes]
        self.n_lobes = len(self.lobe_names)
        self.width = self.n_lobes * N_CAM_CHANNELS
        self.spacing_deg = cam.spacing / DEG
        self._theta_prev = None
        self._t_prev = 0.0
        self._om_prev = None

    def warm_up(self, cam_speed: float = 100.0) -> None:
        """Run a few steps at ``cam_speed`` [rad/s] from rest: numba compiles the coupled kernel and the
        lobes' kernels (or loads them from its on-disk cache) and the lobes build their tables, so that the
        first real call is not late (sim_node at start; ``demo --camshaft`` before the nodes start). The
        next reset starts afresh."""
        w = float(cam_speed)
        self.reset(cam_angle=0.0, cam_speed=w, time=0.0)
        for k in range(1, 4):
            self.advance(cam_angle=k * 0.02, cam_speed=w, time=k * 0.02 / w)

    # ------------------------------------------------------------------ Stepper interface
    def reconfigure(self, valvetrain=None, model=None, spacing_deg=None) -> None:
        if valvetrain is not None or model is not None or spacing_deg is not None:
            raise ConfigError("camshaft mode: the camshaft is fixed at start",
                              "restart sim_node with another camshaft_config / set / spacing_deg")

    def _quantise(self, omega: float) -> float:
        q = self.speed_quantum
        return omega if q <= 0 else math.exp(round(math.log(omega) / q) * q)

    def reset(self, cam_angle: float = 0.0, cam_speed: float | None = None, time: float = 0.0) -> None:
        """Start at rest (quasi-static, static twist) at the sample at or before drive angle ``cam_angle`` [rad]."""
        om = float(cam_speed) if cam_speed is not None else 1.0
        if not (math.isfinite(om) and om > 0.0) or not math.isfinite(cam_angle):
            raise SimulationError(f"camshaft reset: angle {cam_angle!r} rad, speed {cam_speed!r} rad/s")
        self.cam.reset(float(cam_angle), self._quantise(om))
        self._theta_prev, self._t_prev, self._om_prev = float(cam_angle), float(time), None

    def reset_settled(self, cam_angle: float, cam_speed: float, time: float = 0.0, settle_tol: float = 1e-4,
                      max_revs: int = 40, min_revs: int = 2) -> dict:
        """Start at ``cam_angle`` [rad] on the settled cycle of the whole camshaft at ``cam_speed`` [rad/s]:
        run from rest one revolution at a time until every lobe's lift repeats within ``settle_tol`` × its
        peak kinematic lift (:func:`~valvetrain_twin.camshaft.simulate_camshaft`'s criterion), then carry the
        state back by the whole revolutions run (everything is periodic in the cam angle)."""
        om = float(cam_speed)
        self.reset(cam_angle, om, time)
        cam = self.cam
        omq = self._quantise(om)
        peak = np.array([max(float(lb.vt.event.peak_valve_lift), 1e-6) for lb in cam.lobes])
        k0 = cam._node
        li = CHANNEL_INDEX["valve_lift"]
        prev, change, settled, revs = None, math.inf, False, 0
        while revs < max_revs:
            revs += 1
            b = cam.advance((k0 + revs * cam.ngrid) * cam.dtheta, omq)
            lift = b.lobes[:, :, li]
            if prev is not None and prev.shape == lift.shape:
                d = np.abs(lift - prev).max(axis=1)
                change = float(d.max())
                if revs >= min_revs and float((d / peak).max()) < settle_tol:
                    settled = True
                    break
            prev = lift
        shift = revs * cam.ngrid
        cam._node -= shift
        for st in cam.steppers:
            st._node -= shift
            st._theta_prev -= revs * TWO_PI
        self._theta_prev, self._t_prev, self._om_prev = float(cam_angle), float(time), None
        return {"revs": revs, "change_m": change, "settled": settled}

    def advance(self, cam_angle: float, cam_speed: float, time: float | None = None) -> np.ndarray:
        """Advance to drive angle ``cam_angle`` [rad] at ``cam_speed`` [rad/s]; the samples crossed as flat
        rows (n, L·C), time interpolated by angle between this call and the last (``time`` None: from ω)."""
        if self._theta_prev is None:
            raise SimulationError("camshaft: advance before reset")
        th1, om = float(cam_angle), float(cam_speed)
        if not (math.isfinite(th1) and math.isfinite(om) and om > 0.0):
            raise SimulationError(f"camshaft advance: angle {cam_angle!r} rad, speed {cam_speed!r} rad/s")
        th0, t0 = self._theta_prev, self._t_prev
        t1 = float(time) if time is not None else t0 + (th1 - th0) / om
        if th1 <= th0:
            return np.zeros((0, self.width))
        alpha = 0.0
        if self._om_prev is not None and t1 > t0:
            alpha = (om - self._om_prev) / (t1 - t0)
        # the kernel writes every lobe's channels and twist into the flat rows themselves (Camshaft.advance_rows)
        rows, b = self.cam.advance_rows(th1, self._quantise(om), alpha, N_CAM_CHANNELS, self.direct_rows)
        self._theta_prev, self._t_prev, self._om_prev = th1, t1, om
        n = b.theta.size
        if n == 0:
            return rows.reshape(0, self.width)
        rows[:, :, _SDT] = b.drive_torque[:, None]
        rows[:, :, CHANNEL_INDEX["time"]] = (t0 + (b.theta - th0) * ((t1 - t0) / (th1 - th0)))[:, None]
        rows[:, :, CHANNEL_INDEX["cam_speed"]] = om
        return rows.reshape(n, self.width)

    def advance_many(self, cam_angles, cam_speeds, times) -> np.ndarray:
        """Consecutive :meth:`advance` calls in one (LiveSim's deferred pieces of a crank message): the
        targets ``cam_angles`` [rad], ``cam_speeds`` [rad/s], ``times`` [s]; the rows of all of them in
        order, from one call of the coupled kernel for all of them
        (:meth:`~valvetrain_twin.camshaft.Camshaft.advance_rows_many`: each piece with its speed bin's
        tables, ~20 pieces a 10-reading message at 2100 rpm). The rows, the state and the caches are those
        of calling :meth:`advance` for each target in turn, to the bit (test/test_camshaft_fastpath.py).
        Where that path does not apply (``direct_rows`` off, lobes of different models, a target
        :meth:`advance` would refuse) the targets go through :meth:`advance` one by one."""
        ths, oms, ts = [float(a) for a in cam_angles], [float(w) for w in cam_speeds], [float(t) for t in times]
        if not (len(ths) == len(oms) == len(ts)):
            raise SimulationError(f"advance_many: {len(ths)} cam angles, {len(oms)} speeds and {len(ts)} times")
        res = None
        if self.direct_rows and self._theta_prev is not None and all(
                math.isfinite(a) and math.isfinite(w) and w > 0.0 and math.isfinite(t)
                for a, w, t in zip(ths, oms, ts)):
            # each target as advance() takes it: skipped when it does not move on; its time, ω_q and θ̈_d
            th0, t0, om_prev = self._theta_prev, self._t_prev, self._om_prev
            pieces = []     # (θ0, t0, θ1, t1, ω)
            alphas, omq = [], []
            for th1, om, t in zip(ths, oms, ts):
                if th1 <= th0:
                    continue
                alphas.append((om - om_prev) / (t - t0) if (om_prev is not None and t > t0) else 0.0)
                omq.append(self._quantise(om))
                pieces.append((th0, t0, th1, t, om))
                th0, t0, om_prev = th1, t, om
            if not pieces:
                return np.zeros((0, self.width))
            res = self.cam.advance_rows_many([p[2] for p in pieces], omq, alphas, N_CAM_CHANNELS)
        if res is None:
            out = [self.advance(a, w, t) for a, w, t in zip(ths, oms, ts)]
            out = [r for r in out if r.shape[0]]
            return np.concatenate(out) if len(out) > 1 else (out[0] if out else np.zeros((0, self.width)))
        rows, b = res
        last = pieces[-1]
        self._theta_prev, self._t_prev, self._om_prev = last[2], last[3], last[4]
        n = b.theta.size
        if n == 0:
            return rows.reshape(0, self.width)
        rows[:, :, _SDT] = b.drive_torque[:, None]
        # time by angle within each piece and the speed given: advance()'s arithmetic, a piece's rows at a time
        ci, cw = CHANNEL_INDEX["time"], CHANNEL_INDEX["cam_speed"]
        a = 0
        for (p0, q0, p1, q1, om), m in zip(pieces, self.cam.last_run_counts.tolist()):
            if m:
                rows[a:a + m, :, ci] = (q0 + (b.theta[a:a + m] - p0) * ((q1 - q0) / (p1 - p0)))[:, None]
                rows[a:a + m, :, cw] = om
                a += m
        return rows.reshape(n, self.width)

def lobe_major(rows: np.ndarray, n_lobes: int) -> np.ndarray:
    """Flat rows (n, L·C) of :class:`CamshaftStepper` -> the contract's (L, n, C) array (a copy, C-contiguous)."""
    n = rows.shape[0]
    return np.ascontiguousarray(rows.reshape(n, n_lobes, -1).transpose(1, 0, 2))


def run_camshaft_on_trace(drive: np.ndarray, blocks, config_path: str, overrides=(), model: str | None = None,
                          speed_quantum: float = 1e-3) -> tuple[np.ndarray, list[str]]:
    """``analyze --model`` of a camshaft bag: the whole camshaft of ``config_path`` (a camshaft file, its
    ``overrides``; ``model`` replaces every lobe's) driven by a recording's drive trace, as sim_node drives
    it: started on its settled cycle at the first sample's speed (half a spacing before it), then advanced
    to the last sample of every recorded block at that sample's drive angle, speed and time (ω constant
    within a call). ``drive``: (N, 14) rows on the drive's angle (``camshaft_analysis.drive_samples``),
    ``blocks``: the recorded blocks' row ranges [(a, b)]. Returns ((L, M, 17) rows in the contract's
    layout, lobe names)."""
    ci = CHANNEL_INDEX
    th = drive[:, ci["cam_angle"]]
    if th.size < 2:
        raise SimulationError("the recording has fewer than 2 samples: nothing to re-simulate")
    spacing = float(np.median(np.diff(th)))
    cc = CamshaftConfig(config_path, overrides, spacing_deg=math.degrees(spacing), model=model)
    st = CamshaftStepper(cc.camshaft, speed_quantum=speed_quantum)
    w0, t0 = float(drive[0, ci["cam_speed"]]), float(drive[0, ci["time"]])
    if not (math.isfinite(w0) and w0 > 0):
        raise SimulationError("the recording's first sample has no positive drive speed: cannot drive the model")
    st.reset_settled(float(th[0]) - 0.5 * spacing, w0, t0)
    out = []
    for _a, b in blocks:
        r = drive[b - 1]
        w = float(r[ci["cam_speed"]])
        if not (math.isfinite(w) and w > 0):
            continue
        rows = st.advance(float(r[ci["cam_angle"]]), w, float(r[ci["time"]]))
        if rows.size:
            out.append(rows)
    flat = np.vstack(out) if out else np.zeros((0, st.width))
    return lobe_major(flat, st.n_lobes), list(st.lobe_names)


class CamshaftConfig:
    """sim_node's configuration in camshaft mode: the camshaft file (+ ``set`` overrides of its merged
    document), spacing and coupling; the same attributes sim_node reads of a
    :class:`~valvetrain_twin.sim_config.SimConfig` (``cfg``, ``path``, ``valvetrain`` (None), ``typed``,
    ``leaves``), and :meth:`propose` refuses every runtime change (the camshaft is built at start).
    Raises ConfigError (one line, naming the lobe or key) for a bad file."""

    def __init__(self, path: str, overrides=(), spacing_deg: float = 0.5, coupling_samples: int = 0,
                 max_step_deg: float = 0.25, model: str | None = None):
        from .camshaft import build_camshaft, load_camshaft_config
        from .config import load_yaml
        from .sim_config import check_spacing

        check_spacing(spacing_deg)
        over = [o for o in overrides if str(o).strip()]
        self.doc, self.path = load_camshaft_config(path, over)
        cs = int(coupling_samples) or auto_coupling_samples(spacing_deg)
        self.coupling_samples = cs
        self.camshaft = build_camshaft(self.doc, spacing_deg=spacing_deg, max_step_deg=min(max_step_deg, spacing_deg),
                                       coupling_samples=cs, model=model)
        base = load_yaml(self.path).get("base_config")
        self.base_config = str((Path(self.path).parent / base).resolve()) if isinstance(base, str) else str(self.path)
        self.cfg = {"config_file": str(self.path), "valve": "camshaft", "model": "per lobe",
                    "spacing_deg": float(spacing_deg), "set": list(over)}
        self.valvetrain = None
        self.typed: dict = {}
        self.leaves: dict = {}

    def propose(self, changes: dict, typed: dict):
        if not changes and not typed:
            return None
        raise ConfigError(f"camshaft mode: {', '.join(sorted({**changes, **typed}))} cannot change at runtime",
                          "restart sim_node with the new camshaft_config / set / spacing_deg")

    def engine(self) -> dict:
        e = self.doc.get("engine")
        return e if isinstance(e, dict) else {}

    def derived(self) -> dict:
        """``valvetrain/derived`` in camshaft mode: the shaft and, per lobe, its identity and the derived
        quantities of its valvetrain (plus the config/valve the monitor reads the cam spectrum from)."""
        from .dynamics.derived import derived_quantities

        cam = self.camshaft
        lobes = []
        for lb, st in zip(cam.lobes, cam.steppers):
            try:
                dq = derived_quantities(lb.vt)
            except Exception:  # noqa: BLE001 - the stepper's own
                dq = dict(st.derived)
            valve = lb.valve or ""
            lobes.append({**dq, "lobe": lb.name, "cylinder": int(lb.cylinder), "valvetrain": valve,
                          "valve": valve, "model": lb.model, "offset_cam_deg": lb.offset / DEG,
                          "position_mm": lb.position * 1e3, "config_file": self.base_config, "overrides": []})
        eig = cam.chain.eigenfrequencies_hz().tolist() if cam.chain is not None else []
        return {"mode": "camshaft", "camshaft_config": str(self.path), "lobes": lobes,
                "lobe_names": [lb.name for lb in cam.lobes], "coupling_samples": self.coupling_samples,
                "shaft_eigenfrequencies_hz": eig[:6]}


__all__ = ["CamshaftStepper", "CamshaftConfig", "lobe_major", "auto_coupling_samples", "N_CAM_CHANNELS"]
