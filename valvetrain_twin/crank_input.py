"""Health check of the crank-angle input of ``sim_node`` (ROS-free, numpy only).

A bench encoder or a network can deliver readings that the dynamics must not integrate blindly:
non-finite values, duplicates, out-of-order stamps, the angle going back, a stalled angle, a
skipped stretch of angle, a long silence. :class:`CrankInputGuard` classifies every reading
(stamp t [s], crank angle φ [rad, unwrapped], crank speed φ̇ [rad/s]) into one :class:`Decision`:

* ``advance`` — integrate the dynamics to the new cam angle θ = φ/2 (4-stroke) with speed ω;
* ``resync``  — restart the dynamics at the new angle (after a jump back, a skip, a long gap or
  the first reading): samples are not interpolated across a discontinuity;
* ``hold``    — a stalled angle: nothing to integrate, the stall is reported;
* ``drop``    — the reading is unusable (NaN/inf, duplicate, older than the last one).

Every kind of fault is counted; :meth:`CrankInputGuard.status` gives an OK/WARN/ERROR/STALE
verdict with key-values for ``diagnostics``. The guard never raises on input data.

Jump/skip test: the angle step Δφ is compared with the step expected from the speeds,
Δφ_exp = ½ (φ̇_prev + φ̇) Δt; a reading is a skip when |Δφ − Δφ_exp| > max(jump_tol_rad,
rel_tol · Δφ_exp), a jump back when Δφ < −jump_tol_rad. A reported speed that is not finite or
negative falls back to Δφ/Δt. A speed spike — a reported speed off the step's mean speed Δφ/Δt by more
than rel_tol·Δφ/Δt + jump_tol_rad/Δt while the angle moved as the last speed says — is counted
(``speed_spike``) and replaced by Δφ/Δt: the angle is the measurement the dynamics follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .units import CRANK_PER_CAM, DEG

FAULTS = ("nonfinite", "duplicate", "out_of_order", "jump_back", "skip", "stall", "gap", "speed_spike", "sim_error",
          "implausible")

#: largest |crank angle| accepted [rad]: beyond, float64 cannot tell 0.001° cam steps apart (the ulp of
#: 1e9 rad is 1.2e-7 rad); 1e9 rad is 37 days of unwrapped angle at 3000 rpm
MAX_ANGLE_RAD = 1.0e9


@dataclass
class Decision:
    """What to do with one reading: ``action`` in advance | resync | hold | drop, ``cam_angle`` [rad],
    ``cam_speed`` [rad/s], ``time`` [s]; ``fault`` names the fault ('' when clean)."""

    action: str
    cam_angle: float = math.nan
    cam_speed: float = math.nan
    time: float = math.nan
    fault: str = ""
    detail: str = ""


@dataclass
class CrankInputGuard:
    """Stateful classifier of crank readings (see module docstring).

    jump_tol_rad:  absolute tolerance on the crank-angle step [rad crank] (default 10° crank)
    rel_tol:       relative tolerance on the step [-]
    stall_s:       angle unchanged for this long while moving before = stall [s]
    gap_s:         a silence longer than this restarts the dynamics [s]
    stale_s:       no reading for this long = STALE (checked by :meth:`status`) [s]
    max_speed_rad_s: a reported speed, or an angle step's mean speed, above this [rad/s crank] is not an
                   engine: the reading is dropped and counted ``implausible`` (sim_node: 2 x the engine's
                   overspeed, as the CLI's limit); a |crank angle| above MAX_ANGLE_RAD likewise
    warn_hold_s:   live (readings with a ``wall`` time), WARN lasts this long [s wall] after the last
                   fault, then the level is OK again with the counts still shown: a gap an hour ago
                   does not keep a bench's status yellow for good. Offline (no wall), WARN once any
                   fault was handled.
    """

    jump_tol_rad: float = 10.0 * DEG
    rel_tol: float = 0.5
    stall_s: float = 0.05
    gap_s: float = 2.0
    stale_s: float = 1.0
    max_speed_rad_s: float = math.inf
    warn_hold_s: float = 10.0
    counts: dict = field(default_factory=lambda: {f: 0 for f in FAULTS})
    readings: int = 0
    last_fault: str = ""
    last_fault_detail: str = ""

    def __post_init__(self):
        self._t: float | None = None     # last accepted stamp [s]
        self._phi: float | None = None   # last accepted crank angle [rad]
        self._w: float = 0.0             # last accepted crank speed [rad/s]
        self._stall_since: float | None = None
        self._stalled = False
        self.last_input_wall: float | None = None
        self.last_fault_wall: float | None = None   # wall time of the reading of the last fault

    # ---------------------------------------------------------------------------------------------
    def _fault(self, kind: str, detail: str) -> None:
        self.counts[kind] += 1
        self.last_fault, self.last_fault_detail = kind, detail
        self.last_fault_wall = self.last_input_wall

    def reset(self) -> None:
        """Forget the last reading: the next one resyncs (after a model change or a sim error)."""
        self._t = self._phi = None

    def sim_error(self, detail: str) -> None:
        """Record that the dynamics failed on the last reading (it resyncs on the next one)."""
        self._fault("sim_error", detail)
        self.reset()

    def check(self, t: float, phi: float, w: float, wall: float | None = None) -> Decision:
        """Classify one reading: stamp ``t`` [s], crank angle ``phi`` [rad], crank speed ``w`` [rad/s].
        (:meth:`valvetrain_twin.live_sim.LiveSim.feed_run` repeats the tests of the ``advance`` path for a
        crank message's readings: change both; test_live_sim compares them over every fault kind.)"""
        self.readings += 1
        if wall is not None:
            self.last_input_wall = wall
        if not (math.isfinite(t) and math.isfinite(phi)) or (w is not None and not math.isfinite(w)):
            self._fault("nonfinite", f"t={t!r} angle={phi!r} speed={w!r}")
            return Decision("drop", fault="nonfinite")
        if abs(phi) > MAX_ANGLE_RAD:
            self._fault("implausible", f"crank angle {phi:.6g} rad beyond the plausible (|angle| <= {MAX_ANGLE_RAD:g} rad)")
            return Decision("drop", fault="implausible")
        if self._t is None:
            return self._resync(t, phi, w, "", "first reading")
        dt = t - self._t
        dphi = phi - self._phi
        if dt == 0.0 and dphi == 0.0:
            self._fault("duplicate", f"t={t:.6f}")
            return Decision("drop", fault="duplicate")
        if dt <= 0.0:
            self._fault("out_of_order", f"stamp {t:.6f} s not after {self._t:.6f} s")
            return Decision("drop", fault="out_of_order")
        if dphi < -self.jump_tol_rad:
            self._fault("jump_back", f"crank angle went back by {-dphi / DEG:.1f} deg")
            return self._resync(t, phi, w, "jump_back", "")
        if dt > self.gap_s:
            self._fault("gap", f"no reading for {dt:.3f} s")
            return self._resync(t, phi, w, "gap", "")
        w_rep = w if (w is not None and math.isfinite(w) and w >= 0.0) else max(dphi / dt, 0.0)
        w_ang = dphi / dt                     # mean speed of the step, from the angles
        floor = self.jump_tol_rad / dt        # speed resolution of the angle tolerance
        if (w_rep > 0.0 and self._w > 0.0 and dphi > 0.0 and abs(w_rep - w_ang) > self.rel_tol * w_ang + floor
                and abs(w_ang - self._w) <= self.rel_tol * self._w + floor):
            # the angle moved as the last speed says, the speed reading did not: trust the angle
            self._fault("speed_spike", f"reported speed {w_rep:.1f} rad/s, the angle steps give {w_ang:.1f} rad/s")
            w_rep, spike = w_ang, "speed_spike"
        else:
            spike = ""
        expected = 0.5 * (self._w + w_rep) * dt
        dev = dphi - expected
        tol = max(self.jump_tol_rad, self.rel_tol * expected)
        stopped = w_rep <= 0.0 and abs(dphi) <= self.jump_tol_rad   # reported standstill (+ noise)
        if dev < -tol and not stopped:
            # the angle is behind where the speeds put it: it jumped back
            self._fault("jump_back", f"crank angle {-dev / DEG:.1f} deg behind the expected "
                        f"{expected / DEG:.1f} deg step")
            return self._resync(t, phi, w_rep, "jump_back", "")
        if dev > tol and dphi > 0.0:
            # a stretch of angle was skipped (or the speed readings are inconsistent with the angle)
            self._fault("skip", f"angle step {dphi / DEG:.1f} deg, expected {expected / DEG:.1f} deg")
            return self._resync(t, phi, w_rep, "skip", "")
        if abs(dphi) <= 1e-12 or stopped or (dphi <= 0.0 and w_rep > 0.0):
            # angle not moving (or moving back within tolerance, e.g. noise): hold, detect stalls
            if self._stall_since is None:
                self._stall_since = self._t
            if not self._stalled and t - self._stall_since >= self.stall_s:
                self._stalled = True
                self._fault("stall", f"crank angle frozen at {phi / DEG:.1f} deg for {t - self._stall_since:.3f} s")
            if abs(dphi) <= 1e-12 or stopped:
                self._t = t
            return Decision("hold", phi / CRANK_PER_CAM, w_rep / CRANK_PER_CAM, t,
                            "stall" if self._stalled else "")
        self._stall_since = None
        if self._stalled:
            self._stalled = False
            return self._resync(t, phi, w_rep, "", "stall ended")
        if w_rep > self.max_speed_rad_s or dphi / dt > 2.0 * self.max_speed_rad_s:
            # consistent angle and speed, but no engine turns this fast (a skip or jump resynced above)
            self._fault("implausible", f"speed {w_rep:.6g} rad/s (angle steps: {dphi / dt:.6g} rad/s) above "
                        f"{self.max_speed_rad_s:.6g} rad/s")
            return Decision("drop", fault="implausible")
        self._t, self._phi, self._w = t, phi, w_rep
        if w_rep <= 0.0:  # moving while reported stopped: the mean speed of the step
            w_rep = dphi / dt
        return Decision("advance", phi / CRANK_PER_CAM, w_rep / CRANK_PER_CAM, t, spike)

    def _resync(self, t, phi, w, fault, detail) -> Decision:
        w = w if (w is not None and math.isfinite(w) and w >= 0.0) else 0.0
        if w > self.max_speed_rad_s:   # never restart the dynamics at a speed no engine turns
            self._fault("implausible", f"speed {w:.6g} rad/s above {self.max_speed_rad_s:.6g} rad/s")
            return Decision("drop", fault="implausible")
        self._t, self._phi, self._w = t, phi, w
        self._stall_since = None
        self._stalled = False
        return Decision("resync", phi / CRANK_PER_CAM, w / CRANK_PER_CAM, t, fault, detail)

    @property
    def stalled(self) -> bool:
        return self._stalled

    def level(self, wall_now: float | None = None) -> str:
        """The level of :meth:`status` alone (cheap: called once per crank message)."""
        if self.readings == 0:
            return "STALE"
        if wall_now is not None and self.last_input_wall is not None and wall_now - self.last_input_wall > self.stale_s:
            return "STALE"
        if self._stalled:
            return "WARN"
        return "WARN" if self._fault_recent(wall_now) else "OK"

    def _fault_recent(self, wall_now: float | None) -> bool:
        """A fault counts toward WARN: offline any fault; live one within ``warn_hold_s``."""
        if not any(self.counts.values()):
            return False
        if wall_now is None or self.last_fault_wall is None:
            return True
        return wall_now - self.last_fault_wall <= self.warn_hold_s

    def status(self, wall_now: float | None = None) -> tuple[str, str, dict]:
        """(level, message, key-values) of the input: STALE when silent for ``stale_s`` (needs
        ``wall_now`` and the ``wall`` of readings), WARN while stalled or after faults, else OK."""
        values = {f"{k}_count": str(v) for k, v in self.counts.items()}
        values["readings"] = str(self.readings)
        if self.last_fault:
            values["last_fault"] = f"{self.last_fault}: {self.last_fault_detail}"
        if self.readings == 0:
            return "STALE", "no crank reading yet", values
        if wall_now is not None and self.last_input_wall is not None and wall_now - self.last_input_wall > self.stale_s:
            return "STALE", f"no crank reading for {wall_now - self.last_input_wall:.1f} s", values
        if self._stalled:
            return "WARN", "crank angle stalled", values
        bad = ", ".join(f"{k} {v}" for k, v in self.counts.items() if v)
        if self._fault_recent(wall_now):
            return "WARN", f"crank input faults handled: {bad}", values
        if bad:
            return "OK", (f"crank input healthy (faults handled earlier: {bad}; the last "
                          f"{wall_now - self.last_fault_wall:.0f} s ago)"), values
        return "OK", "crank input healthy", values


@dataclass
class AngleTracker:
    """Tracking filter of the cam angle between the guard and the dynamics (a second-order α-β
    tracker, as a phase-locked loop of an encoder interface does it).

    An encoder's angle carries noise (quantisation, tooth-pitch error, a noisy time base); the
    dynamics integrate the cam at the speed that consecutive readings give, so 0.02° crank of angle
    noise between 1 ms readings is a speed step of ~0.2 % every millisecond: each is a velocity step
    h'(θ)·Δω of the follower that excites the valve spring, and on the demo's sweep with noise and
    timing jitter the valve floated 2.4 % below the separation speed (2543 rpm against 2626 clean).

    The tracker predicts the angle from the reported speeds (the trapezoid with its Euler–Maclaurin
    end correction: θ_p = θ̂ + ½(ω̂₀ + ω₁)Δt + Δt²/12 (a₀ − a₁), the accelerations a from the reported
    speeds' differences; ω₁ = reported speed + estimated bias b) and corrects by the innovation e = θ_m − θ_p:
    θ̂ = θ_p + α e, b ← b + β e/Δt, with α = 1 − exp(−Δt/τ) and β = α²/(2 − α) (critically damped
    α-β filter: Kalata, "The tracking index", IEEE Trans. AES 20 (1984) 174–182). Because the reported
    speed drives the prediction, the firing-order ripple that the speed carries is followed at every
    reading; only the angle's disagreement with ∫ω dt is low-passed with time constant τ. The bias
    state makes the loop type 2: a constant speed error leaves no angle lag in the steady state.

    A reading without a usable reported speed (none, or a speed spike the guard replaced) cannot be
    told from ripple, so it passes unfiltered and the tracker restarts at it; so does a reading after a
    span longer than τ (a late or dropped stretch: nothing to smooth over).

    tau_s: time constant of the angle correction [s]; 0 turns the filter off (angles as read).
    Angles [rad cam], speeds [rad/s cam], times [s].
    """

    tau_s: float = 0.01
    innovation_max: float = 0.0      # largest |e| seen [rad cam] (diagnostics)
    updates: int = 0

    def __post_init__(self) -> None:
        self._state: tuple[float, float, float, float] | None = None   # (t, θ̂, ω̂ at t, bias)
        self._wm: tuple[float, float, float, float] = (math.nan, math.nan, math.nan, math.nan)

    def reset(self, t: float, th: float, w: float) -> None:
        """Start at a reading taken as it is (first reading, restart)."""
        self._state = (t, th, w, 0.0) if (self.tau_s > 0.0 and math.isfinite(w) and w > 0.0) else None
        self._wm = (t, w, math.nan, math.nan)   # (t, reported speed, the last step's acceleration and length)

    def update(self, t: float, th_m: float, w_m: float, measured: bool) -> tuple[float, float]:
        """The tracked (cam angle [rad], cam speed [rad/s]) at reading (t, θ_m, ω_m)."""
        s = self._state
        # a span longer than the time constant: nothing to smooth over, and the prediction over it (its
        # end correction from the ripple's accelerations, the bias update e/Δt) is not to be trusted: a
        # 344 ms gap of a starved encoder left a bias of ~20 rad/s that floated the valve 9 % early.
        # The reading is taken as it is and the tracker starts again at it.
        if s is None or not measured or not (math.isfinite(w_m) and w_m > 0.0) or t <= s[0] \
                or t - s[0] > self.tau_s:
            self.reset(t, th_m, w_m)
            return th_m, w_m
        t0, th0, w0, b = s
        dt = t - t0
        a = -math.expm1(-dt / self.tau_s)
        beta = a * a / (2.0 - a)
        w1 = w_m + b
        th_p = th0 + 0.5 * (w0 + w1) * dt
        tm, wm0, acc0, _ = self._wm
        acc1 = (w_m - wm0) / dt if tm == t0 else math.nan
        if math.isfinite(acc0) and math.isfinite(acc1):
            th_p += dt * dt / 12.0 * (acc0 - acc1)
        self._wm = (t, w_m, acc1, dt)
        e = th_m - th_p
        th = th_p + a * e
        b += beta * e / dt
        w1 = max(w_m + b, 0.0)
        if th <= th0:               # never backwards: the measured angle moved forward (the guard says so)
            th, w1, b = th_m, w_m, 0.0
            self._wm = (t, w_m, math.nan, math.nan)
        self._state = (t, th, w1, b)
        self.updates += 1
        self.innovation_max = max(self.innovation_max, abs(e))
        return th, w1


@dataclass
class InputLag:
    """How far the twin runs behind its input: the age of the newest reading taken, now − its stamp [s],
    both on the clock the stamps are on (sim_node: its ROS clock, which follows ``/clock`` with
    ``use_sim_time``). A node that cannot keep up (a busy machine, a stall) takes its readings late
    and its alarms come that much later; the twin says so instead of running behind in silence.

    The age is meaningful only while the stamps follow that clock: an age outside
    [−``ahead_s``, ``valid_s``] (a replayed old recording, a time-scaled encoder, another PC's clock)
    is reported as not applicable rather than as a lag. ``warn_s``: the age above which the level is
    WARN (the alarms are that late). The maximum is kept since the last :meth:`take_max` (one
    diagnostics period)."""

    warn_s: float = 0.5
    valid_s: float = 60.0
    ahead_s: float = 1.0
    last_s: float = math.nan
    max_s: float = math.nan
    worst_s: float = 0.0                     # the largest valid age since the start [s]

    def update(self, stamp: float, now: float) -> None:
        age = now - stamp
        if not (math.isfinite(age) and -self.ahead_s <= age <= self.valid_s):
            self.last_s = math.nan
            return
        self.last_s = age
        if not age <= self.max_s:            # NaN-safe: the first valid age sets it
            self.max_s = age
        if age > self.worst_s:
            self.worst_s = age

    def take_max(self) -> float:
        """The largest valid age since the previous call (NaN: none), and start a new period."""
        m, self.max_s = self.max_s, math.nan
        return m

    def level(self, period_max: float) -> str:
        return "WARN" if math.isfinite(period_max) and period_max > self.warn_s else "OK"
