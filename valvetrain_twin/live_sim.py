"""The live simulation behind ``sim_node``: crank readings in, sample blocks and restarts out (ROS-free).

:class:`LiveSim` joins the crank-input guard (:class:`valvetrain_twin.crank_input.CrankInputGuard`)
and the dynamics (:class:`valvetrain_twin.dynamics.stepper.Stepper`) under two rules that make an
alarm trustworthy (an engine does not stop because a message came late):

* **Continuity.** A reading that the guard accepts is integrated through, however late it comes.
  Each span between two readings runs at the speeds its readings give: the angle follows the cubic
  Hermite curve through both readings (angle and speed at each end) in pieces, each piece at its
  own mean speed, so that angle, speed and time agree with the stamps (holding a span at the
  reported end speed put the firing-order ripple in the wrong place when readings came irregularly:
  a demo bag floated 2.6 % below the separation speed). A span on time (≤ ``late_s``) is cut by
  cam angle (``piece_rad``: the ripple needs it, see there); a late span by the speed change along
  its smooth curve (``speed_tol``). Every sample of the span comes out, in cam-angle order, with no
  hole; late spans are counted.
* **Restart from the settled cycle.** Only what the guard calls a discontinuity (first reading, jump
  back, a skip that disagrees with the speed, a silence longer than its ``gap_s``, the end of a
  stall, a failed step) or a change of model restarts the dynamics, and then on the periodic steady
  state at the current speed (:meth:`Stepper.reset_settled`), not from rest: the first revolution
  after a restart is what a running engine does. Each restart is returned as a :class:`Restart`
  (``sim_node`` publishes it on ``valvetrain/events`` and counts it in diagnostics).

Units: SI inside; crank angle φ [rad] and speed φ̇ [rad/s] in, cam angle θ = φ/2 (4-stroke).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from .crank_input import MAX_ANGLE_RAD, AngleTracker, CrankInputGuard, Decision
from .errors import SimulationError, TwinError
from .units import CRANK_PER_CAM, DEG, cam_rad_s_to_engine_rpm

#: largest piece of a late span [rad cam] (bounds the rows of one Stepper call: 360 000 at 0.001°)
LONG_PIECE_RAD = 2.0 * math.pi

#: time constant of the crank-angle tracking filter [s] (:class:`~valvetrain_twin.crank_input.AngleTracker`;
#: sim_node's ``angle_filter_s``): see its docstring and docs/benchmarks.md for the measurement
TRACK_TAU_S = 0.01

#: restart reasons (``Restart.reason``)
REASONS = ("first_reading", "jump_back", "skip", "gap", "stall_ended", "sim_error", "model_change", "stopped")


@dataclass
class Restart:
    """One restart of the dynamics: where (cam angle [rad], stamp [s]), at what speed [rad/s cam],
    why, and how the start state was found (settled cycle: revolutions run, last change [m])."""

    reason: str
    detail: str
    time_s: float
    cam_angle_rad: float
    cam_speed_rad_s: float
    settled: bool
    settle_revs: int = 0
    settle_change_m: float = math.nan

    def to_event(self) -> dict:
        """The JSON event of ``valvetrain/events`` (``"kind": "restart"``, ``"source": "sim_node"``)."""
        d = asdict(self)
        d.update(kind="restart", source="sim_node", cam_start_deg=self.cam_angle_rad / DEG,
                 engine_rpm=cam_rad_s_to_engine_rpm(self.cam_speed_rad_s),
                 start_state="settled cycle" if self.settled else "rest (quasi-static)")
        if not math.isfinite(d["settle_change_m"]):
            d["settle_change_m"] = None
        return d


@dataclass
class FeedResult:
    """What one reading produced: the guard's ``decision``, sample ``blocks`` (each n × C, in cam-angle
    order), a ``restart`` (or None) that happened before the blocks, and ``error`` text of a failed step;
    ``before``: the deferred samples of earlier readings that had to be stepped first (they come before
    the restart)."""

    decision: Decision
    blocks: list = field(default_factory=list)
    restart: Restart | None = None
    error: str = ""
    #: samples of earlier readings fed with ``defer=True``, stepped at this reading before its restart
    before: list = field(default_factory=list)


class LiveSim:
    """Guard + stepper with continuity and settled restarts (see module docstring).

    stepper:    :class:`~valvetrain_twin.dynamics.stepper.Stepper` (its spacing and model in force)
    guard:      :class:`~valvetrain_twin.crank_input.CrankInputGuard` (its ``gap_s`` is the silence
                that restarts; every other late reading is integrated through)
    settle:     restart on the settled cycle (False: from rest, the behaviour before; for comparison)
    late_s:     a span longer than this [s] is counted ``late`` (diagnostics)
    piece_rad:  a span on time (≤ ``late_s``) is cut into pieces of at most this cam angle [rad]. The
                firing-order ripple needs it: on the demo's sweep with the ripple (ohc, 1 kHz
                readings) one piece per 1 ms reading at its mean speed floated from 2511 rpm; pieces
                of 5.6° / 2.8° / 1.4° / 0.7° from 2625 / 2624 / 2629 / 2629 rpm (separation speed at
                constant speed 2605 rpm). At constant speed every piece count gives the same samples.
    track_tau_s: time constant [s] of the crank-angle tracking filter (:class:`AngleTracker`) between
                the guard and the dynamics; 0 = angles as read. On the demo's sweep with 0.02° angle
                noise and 0.2 ms jitter (5 seeds) the valve floated from 2561–2617 rpm unfiltered,
                2615–2627 rpm at 10 ms; clean readings 2626 rpm either way.
    speed_tol:  a late span follows the smooth Hermite curve in pieces within which its speed changes
                by at most this fraction of the mean speed [-] (and of at most ``LONG_PIECE_RAD``:
                memory); the readings say nothing of the ripple inside it. Each piece at a new speed
                can cost a propagator build (ohc ~0.5 ms): an accelerated soak (x50, 0.1 s spans, 1°)
                took 1.7 cores at 3e-3 (4.5 pieces a span), 0.6 at 1e-2 (2.2), 0.5 with one piece.
    """

    def __init__(self, stepper, guard: CrankInputGuard | None = None, settle: bool = True,
                 late_s: float = 0.02, piece_rad: float = math.pi / 32, speed_tol: float = 1e-2,
                 track_tau_s: float = TRACK_TAU_S):
        self.stepper = stepper
        self.guard = guard if guard is not None else CrankInputGuard()
        self.tracker = AngleTracker(float(track_tau_s))
        self.settle = bool(settle)
        self.late_s = float(late_s)
        self.piece_rad = float(piece_rad)
        self.speed_tol = float(speed_tol)
        self.started = False
        self.restarts: list[Restart] = []
        self.counts = {"restarts": 0, "late": 0}
        self.late_max_s = 0.0
        self._prev: tuple[float, float, float] | None = None     # (t [s], θ [rad], ω [rad/s]) advanced to
        self._why = ""                                           # reason for the next restart if forced
        self._model = getattr(stepper, "model_name", None)
        self._pend: tuple[list, list, list] = ([], [], [])     # deferred stepper targets (θ, ω, t), in order

    # ------------------------------------------------------------------ configuration
    def reconfigure(self, valvetrain=None, model=None, spacing_deg=None) -> None:
        """Change the valvetrain, model or spacing from the next reading (see :meth:`Stepper.reconfigure`).
        A new model has other coordinates: it restarts on its own settled cycle at the next reading."""
        if self._pend[0]:
            raise SimulationError("LiveSim.reconfigure with deferred readings: call flush() first")
        self.stepper.reconfigure(valvetrain=valvetrain, model=model, spacing_deg=spacing_deg)
        if model is not None and model != self._model and self.started:
            self._why = "model_change"
        if model is not None:
            self._model = model

    # ------------------------------------------------------------------ input
    def feed(self, t: float, phi: float, w: float | None, wall: float | None = None,
             defer: bool = False) -> FeedResult:
        """One crank reading: stamp ``t`` [s], crank angle ``phi`` [rad], crank speed ``w`` [rad/s] (None:
        from the angle steps). Never raises on input data; a failed step is reported in ``error``.

        ``defer``: the reading's pieces wait, and the stepper runs them with those of the next readings
        in one :meth:`Stepper.advance_many` call at :meth:`flush` (a crank message's readings: one call
        instead of ~40, issue 17); the samples are the same. A reading that restarts steps the waiting
        pieces first (their samples in ``before``)."""
        d = self.guard.check(t, phi, w, wall=wall)
        out = FeedResult(d)
        if d.action == "advance" and self.started and not self._why:
            measured = w is not None and d.fault != "speed_spike"
            d.cam_angle, d.cam_speed = self.tracker.update(d.time, d.cam_angle, d.cam_speed, measured)
        elif self._pend[0] and (d.action == "resync" or d.action == "advance"):
            out.before, out.error = self._step_pending()     # the stepper restarts: what waits goes first
            if out.error:
                self._failed(out.error)
                return out
        try:
            if d.action == "resync":
                if self.settle and not (math.isfinite(d.cam_speed) and d.cam_speed > 0.0):
                    # no speed yet (an encoder without velocity, or stopped): the settled cycle needs one;
                    # start at the next reading, whose speed the angle step gives
                    self._why = self._why or _reason(d)
                    self.started = False
                    self._prev = None
                else:
                    out.restart = self._restart(d, self._why or _reason(d))
                    self._why = ""
            elif d.action == "advance" and not self.started and self._why:
                out.restart = self._restart(d, self._why)
                self._why = ""
            elif d.action == "advance" and self.started:
                if self._why:           # a forced restart (model change) at this reading
                    out.restart = self._restart(d, self._why)
                    self._why = ""
                else:
                    self._advance(d)
        except TwinError as exc:
            out.error = str(exc)
        except Exception as exc:  # noqa: BLE001 - never crash on input
            out.error = f"{type(exc).__name__}: {exc}"
        if not defer and not out.error and self._pend[0]:
            out.blocks, out.error = self._step_pending()
        if out.error:
            self._failed(out.error)
        return out

    def feed_run(self, readings: list, start: int = 0, wall: float | None = None) -> int:
        """Feed ``readings[start:]`` (each (t [s], φ [rad], φ̇ [rad/s]), a crank message's ``tolist()``) as
        :meth:`feed` with ``defer=True`` does, while each is one the guard passes as it comes (finite, a
        speed > 0, on from the last one as the speeds say, the stream started); stop at the first that
        is not, unconsumed, and return its index (``len(readings)``: all consumed). The guard, the tracker
        and the waiting pieces end exactly as after :meth:`feed` of each (bit for bit; tested), so the
        caller feeds the reading at the returned index through :meth:`feed` and calls this again.

        Why: :meth:`feed` builds a :class:`Decision` and a :class:`FeedResult` and goes through the guard's
        every branch for each 1 kHz reading; this loop saved ~80 µs of a message of 20 in process (issue 17,
        docs/benchmarks.md §7m). The guard's tests are the same expressions as
        :meth:`CrankInputGuard.check`'s, kept beside them: a change there must be made here too (the test
        of feed_run against feed over every fault kind says so)."""
        g = self.guard
        n = len(readings)
        if start >= n or not self.started or self._why or self._prev is None or g._t is None or g._stalled:
            return start
        jt, rel, gap, vmax = g.jump_tol_rad, g.rel_tol, g.gap_s, g.max_speed_rad_s
        gt, gphi, gw = g._t, g._phi, g._w
        update, advance, isfinite = self.tracker.update, self._advance_to, math.isfinite
        i = start
        while i < n:
            t, phi, w = readings[i]
            # CrankInputGuard.check's faults, none of which may apply: nonfinite, implausible angle,
            # duplicate / out_of_order (dt <= 0), gap, hold (no forward step: the stall test), speed spike,
            # jump back or skip against the expected step, implausible speed; w > 0 leaves out every
            # branch of a reported standstill or a missing speed
            if not (isfinite(t) and isfinite(phi) and isfinite(w)) or w <= 0.0 or abs(phi) > MAX_ANGLE_RAD:
                break
            dt = t - gt
            dphi = phi - gphi
            if not dt > 0.0 or dt > gap or dphi <= 1e-12:
                break
            w_ang = dphi / dt
            floor = jt / dt
            if gw > 0.0 and abs(w - w_ang) > rel * w_ang + floor and abs(w_ang - gw) <= rel * gw + floor:
                break
            expected = 0.5 * (gw + w) * dt
            dev = dphi - expected
            tol = max(jt, rel * expected)
            if dev < -tol or dev > tol or w > vmax or w_ang > 2.0 * vmax:
                break
            g.readings += 1                 # accepted: the guard's state as check() leaves it
            if wall is not None:
                g.last_input_wall = wall
            g._stall_since = None
            g._t = gt = t
            g._phi = gphi = phi
            g._w = gw = w
            th, om = update(t, phi / CRANK_PER_CAM, w / CRANK_PER_CAM, True)   # measured: no spike
            advance(t, th, om)
            i += 1
        return i

    def flush(self) -> tuple[list, str]:
        """Step the readings fed with ``defer=True`` so far: (sample blocks in order, error text or "").
        After an error the next reading restarts (as after a failed step in :meth:`feed`)."""
        if not self._pend[0]:
            return [], ""
        blocks, err = self._step_pending()
        if err:
            self._failed(err)
        return blocks, err

    def _step_pending(self) -> tuple[list, str]:
        ths, oms, ts = self._pend
        self._pend = ([], [], [])
        st = self.stepper
        try:
            many = getattr(st, "advance_many", None)
            if many is not None:
                b = many(ths, oms, ts)
                return ([b] if len(b) else []), ""
            blocks = [st.advance(cam_angle=a, cam_speed=w, time=t) for a, w, t in zip(ths, oms, ts)]
            return [b for b in blocks if len(b)], ""
        except TwinError as exc:
            return [], str(exc)
        except Exception as exc:  # noqa: BLE001 - never crash on input
            return [], f"{type(exc).__name__}: {exc}"

    def _failed(self, error: str) -> None:
        self.guard.sim_error(error)
        self._why = "sim_error"
        self._prev = None
        self._pend = ([], [], [])

    def _restart(self, d: Decision, reason: str) -> Restart:
        st = self.stepper
        th, om, t = d.cam_angle, d.cam_speed, d.time
        if self.settle and math.isfinite(om) and om > 0.0:
            info = st.reset_settled(cam_angle=th, cam_speed=om, time=t)
            detail = d.detail if reason == "first_reading" else (d.detail or self.guard.last_fault_detail)
            r = Restart(reason, detail, t, th, om, True, int(info["revs"]), float(info["change_m"]))
        else:
            st.reset(cam_angle=th, cam_speed=om if (math.isfinite(om) and om > 0.0) else None, time=t)
            r = Restart(reason if om > 0.0 or not self.settle else "stopped",
                        d.detail, t, th, om if math.isfinite(om) else 0.0, False)
        self.started = True
        self._prev = (t, th, om)
        self.tracker.reset(t, th, om)
        self.restarts.append(r)
        if len(self.restarts) > 1000:
            del self.restarts[:500]
        self.counts["restarts"] += 1
        return r

    def _advance(self, d: Decision) -> None:
        """The reading's stepper targets (pieces), queued for :meth:`_step_pending`."""
        self._advance_to(d.time, d.cam_angle, d.cam_speed)

    def _advance_to(self, t1: float, th1: float, om1: float) -> None:
        """The pieces to the reading at stamp ``t1`` [s], cam angle ``th1`` [rad], speed ``om1`` [rad/s]."""
        ths, oms, ts = self._pend
        prev = self._prev
        self._prev = (t1, th1, om1)
        if prev is None:
            ths.append(th1)
            oms.append(om1)
            ts.append(t1)
            return
        t0, th0, om0 = prev
        dt, dth = t1 - t0, th1 - th0
        if dt <= 0.0 or dth <= 0.0:
            ths.append(th1)
            oms.append(om1)
            ts.append(t1)
            return
        if dt > self.late_s:
            self.counts["late"] += 1
            self.late_max_s = max(self.late_max_s, dt)
        mean = dth / dt
        om0 = om0 if (math.isfinite(om0) and om0 > 0.0) else mean
        om1v = om1 if (math.isfinite(om1) and om1 > 0.0) else mean
        # pieces: the speed along the Hermite curve changes by at most speed_tol·mean within one,
        # and no piece is longer than piece_rad (memory)
        if dt <= self.late_s:   # a span on time: the readings resolve the ripple; pieces by angle
            n = max(1, int(math.ceil(dth / self.piece_rad)))
        else:                   # a late span: the smooth Hermite curve, pieces by its speed change
            var = _hermite_speed_range(om0, om1v, mean)
            n = max(1, int(math.ceil(var / (self.speed_tol * mean))), int(math.ceil(dth / LONG_PIECE_RAD)))
        if n == 1:  # one piece: at the mean speed of the step (the physics takes the time the stamps give)
            ths.append(th1)
            oms.append(mean)
            ts.append(t1)
            return
        # the angle on the cubic Hermite of the two readings (angle and speed at both ends), each piece
        # at its own mean speed, so that angle, speed and time agree with both readings
        n = min(n, 1_000_000)
        th_prev = th0
        for k in range(1, n + 1):
            s = k / n
            th = th1 if k == n else th0 + dt * _hermite(s, om0, om1v, mean)
            if th <= th_prev:          # a non-monotonic cubic (inconsistent speeds): the straight line
                th = th0 + dth * s
            om = (th - th_prev) / (dt / n)
            ths.append(th)
            oms.append(om if om > 0.0 else mean)
            ts.append(t0 + s * dt)
            th_prev = th

    # ------------------------------------------------------------------ status
    def status_values(self) -> dict:
        """Key-values for diagnostics: restarts (by reason), late spans and the longest [s]."""
        by = {}
        for r in self.restarts:
            by[r.reason] = by.get(r.reason, 0) + 1
        v = {"restarts": str(self.counts["restarts"]), "late_spans": str(self.counts["late"]),
             "late_max_s": f"{self.late_max_s:.3f}",
             "restart_state": "settled cycle" if self.settle else "rest",
             "angle_filter_s": f"{self.tracker.tau_s:g}",
             "angle_innovation_max_deg": f"{self.tracker.innovation_max / DEG:.4f}"}
        if by:
            v["restarts_by_reason"] = ", ".join(f"{k} {n}" for k, n in sorted(by.items()))
        if self.restarts:
            r = self.restarts[-1]
            v["last_restart"] = (f"{r.reason} at cam {r.cam_angle_rad / DEG:.1f} deg, "
                                 f"{cam_rad_s_to_engine_rpm(r.cam_speed_rad_s):.0f} rpm")
        return v


def _hermite(s: float, w0: float, w1: float, mean: float) -> float:
    """∫0^s of the speed of the cubic Hermite angle curve through two readings, per unit time span:
    θ(s)/Δt with θ(0) = 0, θ(1) = mean, θ'(0) = w0, θ'(1) = w1 (s = time fraction, speeds [rad/s])."""
    h10 = s ** 3 - 2 * s * s + s
    h01 = -2 * s ** 3 + 3 * s * s
    h11 = s ** 3 - s * s
    return h10 * w0 + h01 * mean + h11 * w1


def _hermite_speed_range(w0: float, w1: float, mean: float) -> float:
    """max − min of the speed along the Hermite curve of :func:`_hermite` over the span [rad/s]:
    ω(s) = (3s² − 4s + 1) w0 + (6s − 6s²) mean + (3s² − 2s) w1, a quadratic in s."""
    a = 3.0 * (w0 + w1) - 6.0 * mean
    b = -4.0 * w0 + 6.0 * mean - 2.0 * w1
    vals = [w0, w1]
    if a != 0.0:
        s = -b / (2.0 * a)
        if 0.0 < s < 1.0:
            vals.append(a * s * s + b * s + w0)
    return max(vals) - min(vals)


def _reason(d: Decision) -> str:
    if d.fault in ("jump_back", "skip", "gap"):
        return d.fault
    if d.detail == "stall ended":
        return "stall_ended"
    return "first_reading"


__all__ = ["LiveSim", "Restart", "FeedResult", "REASONS"]
